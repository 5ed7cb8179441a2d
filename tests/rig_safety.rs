//! A real rig's safety, end to end through the `reverso` binary and an external program rig that
//! records every drive it is given: limits on every play, checks before the first play, resume
//! after `kill -9` at any moment without replaying the rig, a controller's half-written response,
//! and the same bytes from the same script.

mod common;
use common::{mock_controller, reverso_in as reverso_args};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// A program rig playing suspension3 (through the example controller) that appends the SHA-256
/// of every drive it has played to `log` once the play is complete.
fn recording_rig(dir: &Path, log: &Path) -> PathBuf {
    let script = dir.join("record_and_play.sh");
    std::fs::write(
        &script,
        format!(
            "#!/bin/sh\n\"{}\" once \"$1\" \"$2\" suspension3 || exit 1\nsha256sum \"$1\" | cut -d' ' -f1 >> \"{}\"\n",
            mock_controller().display(),
            log.display()
        ),
    )
    .unwrap();
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&script, std::fs::Permissions::from_mode(0o755)).unwrap();
    }
    script
}

/// A standard campaign on the recording rig; `limits` is the with_limits map (or "").
fn campaign(program: &Path, limits: &str, extra: &str) -> String {
    let with = if limits.is_empty() {
        String::new()
    } else {
        format!(".with_limits({limits})")
    };
    format!(
        r#"import "reverso/campaign" as campaign;
let bench = rig::command(#{{program: "{}", args: ["{{drive}}", "{{response}}"],
                          inputs: ["wishbone_left [mm]", "wishbone_right [mm]", "gearbox [mm]"],
                          outputs: ["strain_left [µε]", "strain_right [µε]", "gearbox_load [kN]"],
                          fs: 64, timeout: 60, format: "csv"}}){with};
let road = excite::random(#{{channels: 3, fs: 64, duration: 16, band: [0.5, 12], rms: 1.5, fade: 1, seed: 7}});
let desired = rig::suspension3().play(road);
{extra}
let r = campaign::run(bench, desired, #{{duration: 16, orders: [2, 4], rms: 1.0,
                                       iteration: #{{max_iter: 3, target: 0.0}}, report: "",
                                       require_acceptance: false}});
print(`stopped: ${{r.history.stopped}}`);
let eta = r.history.eta();
for i in 0..eta.len() {{ print(`eta ${{i}}: ${{eta[i]}}`); }}
"#,
        program.display()
    )
}

fn run_dirs(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir.join("runs"))
        .map(|rd| rd.flatten().map(|e| e.path()).collect())
        .unwrap_or_default();
    v.sort();
    v
}

fn max_abs_of_csv_drives(run: &Path) -> f64 {
    let mut worst = 0.0f64;
    for e in std::fs::read_dir(run).unwrap().flatten() {
        let n = e.file_name().to_string_lossy().to_string();
        if n.starts_with("rig_drive_") {
            let d = reverso::io::read(&e.path()).unwrap();
            worst = d.max_abs().iter().fold(worst, |a, b| a.max(*b));
        }
    }
    worst
}

#[test]
fn limits_guard_every_play_and_preflight_plays_nothing() {
    let d = tempfile::tempdir().unwrap();
    let log = d.path().join("plays.log");
    let prog = recording_rig(d.path(), &log);
    let exe = prog.to_str().unwrap();
    // the default excitation (RMS 1 mm, peaks near 4 mm) against a 2.5 mm peak limit
    std::fs::write(
        d.path().join("abort.rhai"),
        campaign(&prog, "#{drive: #{peak: 2.5}}", ""),
    )
    .unwrap();
    let (code, text) = reverso_args(d.path(), &["run", "abort.rhai", "--allow-exec", exe]);
    assert_eq!(code, 100, "{text}");
    assert!(
        text.contains("peak limit of 2.5 mm") && text.contains("not played"),
        "{text}"
    );
    assert!(
        !log.exists(),
        "the recording rig played something under abort"
    );
    // under clip: every sample the rig was given is within the limit
    std::fs::write(
        d.path().join("clip.rhai"),
        campaign(&prog, "#{drive: #{peak: 2.5}, policy: \"clip\"}", ""),
    )
    .unwrap();
    let (code, text) = reverso_args(d.path(), &["run", "clip.rhai", "--allow-exec", exe]);
    assert_eq!(code, 0, "{text}");
    let run = run_dirs(d.path()).pop().unwrap();
    let worst = max_abs_of_csv_drives(&run);
    assert!(
        worst <= 2.5 + 1e-12 && worst > 2.4,
        "largest drive sample {worst}"
    );
    // a limit inside the iteration under abort: the history comes back with the event
    std::fs::remove_file(&log).ok();
    std::fs::write(
        d.path().join("iter.rhai"),
        campaign(&prog, "#{drive: #{peak: #{wishbone_left: 4.2}}}", "")
            .replace("rms: 1.0,", "rms: 0.6,"),
    )
    .unwrap();
    let (code, text) = reverso_args(d.path(), &["run", "iter.rhai", "--allow-exec", exe]);
    assert_eq!(code, 0, "{text}");
    assert!(
        text.contains("stopped: iteration") && text.contains("drive `wishbone_left`"),
        "{text}"
    );
    // preflight: a 250 Hz desired against the 64 Hz rig fails before the first play
    std::fs::remove_file(&log).ok();
    std::fs::write(
        d.path().join("rate.rhai"),
        campaign(&prog, "", "let desired = desired.resample(250);"),
    )
    .unwrap();
    let (code, text) = reverso_args(d.path(), &["run", "rate.rhai", "--allow-exec", exe]);
    assert_eq!(code, 100, "{text}");
    assert!(
        text.contains(".resample(64)") && text.contains("nothing was played"),
        "{text}"
    );
    assert!(
        !log.exists(),
        "a play happened before the rate mismatch was found"
    );
    // two iterations in one script, neither with a folder of its own: both succeed
    std::fs::write(
        d.path().join("two.rhai"),
        r#"let m = ss([[0.5]], [[1.0]], [[1.0]], [[1.0]], 10);
let d = m.simulate(excite::random(#{fs: 10, duration: 20, seed: 1}));
let a = iterate(rig::linear(m), invert::auto(m), d);
let b = iterate(rig::linear(m), invert::auto(m), d);
assert(a.iterations == 1 && b.iterations == 1);
"#,
    )
    .unwrap();
    let (code, text) = reverso_args(d.path(), &["run", "two.rhai"]);
    assert_eq!(code, 0, "{text}");
    let run = run_dirs(d.path()).pop().unwrap();
    assert!(run.join("iter_00_drive.drv").is_file());
    assert!(run.join("iterate_2").join("iter_00_drive.drv").is_file());
}

/// The standard campaign on the recording rig in `dir`, uninterrupted: its results, the plays
/// the rig made, and how long it took.
fn uninterrupted(dir: &Path) -> (Results, usize, Duration) {
    let log0 = dir.join("plays_0.log");
    let prog = recording_rig(dir, &log0);
    std::fs::write(dir.join("c.rhai"), campaign(&prog, "", "")).unwrap();
    let exe = prog.to_str().unwrap().to_string();
    let t0 = Instant::now();
    let (code, text) = reverso_args(dir, &["run", "c.rhai", "--allow-exec", &exe]);
    let full = t0.elapsed();
    assert_eq!(code, 0, "{text}");
    let reference = results(&run_dirs(dir).pop().unwrap());
    assert_eq!(reference.0.len(), 4, "{:?}", reference.0);
    assert!(reference.1.len() >= 8);
    let plays0 = std::fs::read_to_string(&log0).unwrap().lines().count();
    (reference, plays0, full)
}

/// A folder `sub` of its own holding the standard campaign on a recording rig that logs to its
/// `plays.log`: the folder, the log, and the program to grant.
fn fresh_campaign(sub: &Path) -> (PathBuf, PathBuf, String) {
    std::fs::create_dir(sub).unwrap();
    let log = sub.join("plays.log");
    let prog = recording_rig(sub, &log);
    std::fs::write(sub.join("c.rhai"), campaign(&prog, "", "")).unwrap();
    let exe = prog.to_str().unwrap().to_string();
    (sub.to_path_buf(), log, exe)
}

/// A run that was killed and resumed ends as the uninterrupted one (`reference`: its η lines
/// and iteration files, `plays0` plays): the same η and files bit for bit, the rig played each
/// drive once (its `log`), and no temporary file is left anywhere in the folder.
fn as_uninterrupted(run: &Path, log: &Path, reference: &Results, plays0: usize, what: &str) {
    let (eta, files) = results(run);
    assert_eq!(eta, reference.0, "{what}: η differs");
    assert_eq!(files.len(), reference.1.len(), "{what}");
    for ((n, a), (_, b)) in files.iter().zip(&reference.1) {
        assert!(a == b, "{what}: {n} differs from the uninterrupted run's");
    }
    let played: Vec<String> = std::fs::read_to_string(log)
        .unwrap_or_default()
        .lines()
        .map(String::from)
        .collect();
    let mut distinct = played.clone();
    distinct.sort();
    distinct.dedup();
    assert_eq!(
        played.len(),
        distinct.len(),
        "{what}: a drive was played twice"
    );
    assert_eq!(
        played.len(),
        plays0,
        "{what}: the plays of the run, once each"
    );
    let mut stack = vec![run.to_path_buf()];
    while let Some(dir) = stack.pop() {
        for e in std::fs::read_dir(&dir).unwrap().flatten() {
            let n = e.file_name().to_string_lossy().to_string();
            assert!(!n.contains(".part"), "{what}: {} left", e.path().display());
            if e.path().is_dir() {
                stack.push(e.path());
            }
        }
    }
}

/// The η lines of a run and its iteration files (name, and names, units and samples held).
type Results = (Vec<String>, Vec<(String, Vec<u8>)>);

/// The lines of the log and of every attempt's output that tell the result.
fn results(run: &Path) -> Results {
    let log = std::fs::read_to_string(run.join("output.log")).unwrap();
    let mut eta: Vec<String> = log
        .lines()
        .filter(|l| l.starts_with("eta "))
        .map(String::from)
        .collect();
    // a resumed run printed its lines again: the last attempt's are the result
    let n = eta.len();
    let last = eta
        .iter()
        .rposition(|l| l.starts_with("eta 0:"))
        .unwrap_or(0);
    eta = eta.split_off(last.min(n));
    let mut files = Vec::new();
    for e in std::fs::read_dir(run).unwrap().flatten() {
        let n = e.file_name().to_string_lossy().to_string();
        if n.starts_with("iter_") {
            // what the file holds — names, units and every sample's bits; its header's DATE is
            // the time the file was written, which a resumed run rewrites
            let (sig, _) =
                reverso::io::read_path(&e.path(), &reverso::io::ReadOptions::default()).unwrap();
            let mut held = Vec::new();
            for (c, name) in sig.names().iter().enumerate() {
                held.extend_from_slice(name.as_bytes());
                held.extend_from_slice(sig.units()[c].as_bytes());
                for v in sig.channel(c) {
                    held.extend_from_slice(&v.to_le_bytes());
                }
            }
            files.push((n, held));
        }
    }
    files.sort();
    (eta, files)
}

#[test]
fn killed_at_any_moment_and_resumed_a_campaign_ends_as_if_never_interrupted() {
    let d = tempfile::tempdir().unwrap();
    let (reference, plays0, full) = uninterrupted(d.path());
    // killed at moments spread over excitation, identification and iteration
    let kills = 10;
    for k in 0..kills {
        let (sub, log, exe) = fresh_campaign(&d.path().join(format!("k{k}")));
        let at = full.mul_f64((k as f64 + 0.5) / kills as f64 * 0.9);
        let mut child = Command::new(env!("CARGO_BIN_EXE_reverso"))
            .args(["run", "c.rhai", "--quiet", "--allow-exec", &exe])
            .current_dir(&sub)
            .env_remove("SOURCE_DATE_EPOCH")
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        std::thread::sleep(at);
        let _ = child.kill(); // SIGKILL
        let _ = child.wait();
        let run = loop {
            if let Some(r) = run_dirs(&sub).pop() {
                break r;
            }
            // killed before the run folder existed: nothing to resume, run again
            let (code, text) = reverso_args(&sub, &["run", "c.rhai", "--allow-exec", &exe]);
            assert_eq!(code, 0, "{text}");
        };
        // run.json is valid after the kill, and says the run is running (or how it ended)
        let mut passed = false;
        if let Ok(j) = std::fs::read(run.join("run.json")) {
            let v: serde_json::Value = serde_json::from_slice(&j)
                .unwrap_or_else(|e| panic!("kill {k}: run.json is not valid JSON: {e}"));
            let outcome = v["outcome"].as_str().unwrap();
            assert!(
                ["running", "passed"].contains(&outcome),
                "kill {k}: {outcome}"
            );
            passed = outcome == "passed";
        }
        let (code, text) = reverso_args(&sub, &["resume", run.to_str().unwrap()]);
        if passed {
            // killed after the end: a run that passed is not run again (nothing is moved)
            assert_eq!(code, 1, "kill {k} at {at:?}: {text}");
            assert!(text.contains("--again"), "{text}");
        } else {
            assert_eq!(code, 0, "kill {k} at {at:?}: {text}");
        }
        let v: serde_json::Value =
            serde_json::from_slice(&std::fs::read(run.join("run.json")).unwrap()).unwrap();
        assert_eq!(v["outcome"], "passed", "kill {k}");
        as_uninterrupted(
            &run,
            &log,
            &reference,
            plays0,
            &format!("kill {k} at {at:?}"),
        );
    }
}

#[test]
fn a_response_written_in_two_parts_is_never_taken_half_written() {
    let d = tempfile::tempdir().unwrap();
    for f in ["out", "in"] {
        std::fs::create_dir(d.path().join(f)).unwrap();
    }
    let out = d.path().join("out");
    let inn = d.path().join("in");
    let ctl = std::thread::spawn(move || {
        let dpath = out.join("drive_000.csv");
        let start = Instant::now();
        while !dpath.exists() && start.elapsed() < Duration::from_secs(30) {
            std::thread::sleep(Duration::from_millis(5));
        }
        let drive = reverso::io::read(&dpath).unwrap();
        let resp = drive.scale(2.0).unwrap();
        let full = out.join(".full.csv");
        reverso::io::write(&resp, &full).unwrap();
        let bytes = std::fs::read(&full).unwrap();
        // the first part stops inside the last number (`…e-05` cut to `…e-0`)
        let cut = bytes.len() - 3;
        let r = inn.join("response_000.csv");
        std::fs::write(&r, &bytes[..cut]).unwrap();
        std::thread::sleep(Duration::from_millis(600));
        let mut f = std::fs::OpenOptions::new().append(true).open(&r).unwrap();
        use std::io::Write;
        f.write_all(&bytes[cut..]).unwrap();
    });
    std::fs::write(
        d.path().join("c.rhai"),
        r#"let r = rig::files(#{outbox: "out", inbox: "in", inputs: 1, outputs: 1, fs: 100,
                     format: "csv", timeout: 30, poll: 0.05});
let d = excite::random(#{fs: 100, duration: 2, rms: 1e-5, seed: 3});
let y = r.play(d);
assert((y - d * 2).max_abs()[0] == 0.0, "the whole response, not its first part");
"#,
    )
    .unwrap();
    let (code, text) = reverso_args(d.path(), &["run", "c.rhai"]);
    ctl.join().unwrap();
    assert_eq!(code, 0, "{text}");
}

#[test]
fn the_same_campaign_gives_the_same_bytes_with_source_date_epoch() {
    let d = tempfile::tempdir().unwrap();
    std::fs::write(
        d.path().join("w.rhai"),
        r#"let s = excite::random(#{channels: 2, fs: 256, duration: 4, seed: 5});
io::write(s, "a.rsp");
io::write(s, "a.drv", #{data_type: "float"});
io::write(s, "a.csv");
io::write(s, "a.wav");
"#,
    )
    .unwrap();
    let mut runs = Vec::new();
    for _ in 0..2 {
        let out = Command::new(env!("CARGO_BIN_EXE_reverso"))
            .args(["run", "w.rhai"])
            .current_dir(d.path())
            .env("SOURCE_DATE_EPOCH", "1700000000")
            .output()
            .unwrap();
        assert!(out.status.success());
        runs.push(run_dirs(d.path()).pop().unwrap());
        std::thread::sleep(Duration::from_millis(1100));
    }
    for f in ["a.rsp", "a.drv", "a.csv", "a.wav"] {
        let a = std::fs::read(runs[0].join(f)).unwrap();
        let b = std::fs::read(runs[1].join(f)).unwrap();
        assert!(a == b, "{f} differs between two runs");
    }
    let head =
        String::from_utf8_lossy(&std::fs::read(runs[0].join("a.rsp")).unwrap()[..4096]).to_string();
    assert!(head.contains("14-Nov-2023 22:13:20"), "{head}");
    // `reverso test` sets it from the script's hash: two test runs agree too
    let mut tested = Vec::new();
    for k in 0..2 {
        let base = d.path().join(format!("t{k}"));
        let (code, text) = reverso_args(
            d.path(),
            &["test", "w.rhai", "--out", base.to_str().unwrap()],
        );
        assert_eq!(code, 0, "{text}");
        let mut v: Vec<PathBuf> = std::fs::read_dir(&base)
            .unwrap()
            .flatten()
            .map(|e| e.path())
            .collect();
        tested.push(v.pop().unwrap());
    }
    let a = std::fs::read(tested[0].join("a.rsp")).unwrap();
    let b = std::fs::read(tested[1].join("a.rsp")).unwrap();
    assert!(a == b, "reverso test: a.rsp differs");
}

#[test]
fn reverso_test_skips_a_crashed_run_folder() {
    let d = tempfile::tempdir().unwrap();
    std::fs::write(d.path().join("ok.rhai"), "let x = 1;\n").unwrap();
    let crashed = d.path().join("runs").join("2026-01-01T00-00-00.000Z-bad");
    std::fs::create_dir_all(&crashed).unwrap();
    std::fs::write(
        crashed.join("bad.rhai"),
        "throw \"a run folder's copy ran\";\n",
    )
    .unwrap();
    std::fs::write(crashed.join("journal.jsonl"), "").unwrap();
    let (code, text) = reverso_args(d.path(), &["test", "."]);
    assert_eq!(code, 0, "{text}");
    assert!(text.contains("1 passed, 0 failed"), "{text}");
}

/// Killed again and again — the run, then each resume of it, at moments drawn from a fixed
/// seed, up to five times in a row — and resumed each time: the final results are the
/// uninterrupted run's byte for byte, every drive was played once, and no temporary file is
/// left in the folder.
#[test]
fn killed_five_times_in_a_row_and_resumed_each_time_a_campaign_ends_as_if_never_interrupted() {
    let d = tempfile::tempdir().unwrap();
    let (reference, plays0, full) = uninterrupted(d.path());
    // a fixed stream of moments (xorshift), each within the part of the run still to go
    let mut state = 0x9e37_79b9_7f4a_7c15u64;
    let mut next = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    for trial in 0..3 {
        let (sub, log, exe) = fresh_campaign(&d.path().join(format!("t{trial}")));
        let mut run: Option<PathBuf> = None;
        for _kill in 0..5 {
            let args: Vec<String> = match &run {
                None => ["run", "c.rhai", "--quiet", "--allow-exec", &exe]
                    .map(String::from)
                    .to_vec(),
                Some(r) => vec!["resume".into(), r.display().to_string(), "--quiet".into()],
            };
            let mut child = Command::new(env!("CARGO_BIN_EXE_reverso"))
                .args(&args)
                .current_dir(&sub)
                .env_remove("SOURCE_DATE_EPOCH")
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .spawn()
                .unwrap();
            std::thread::sleep(full.mul_f64(0.05 + 0.5 * next()));
            let _ = child.kill(); // SIGKILL
            let _ = child.wait();
            if run.is_none() {
                run = run_dirs(&sub).pop();
            }
        }
        let run = match run {
            Some(r) => r,
            None => {
                let (code, text) = reverso_args(&sub, &["run", "c.rhai", "--allow-exec", &exe]);
                assert_eq!(code, 0, "{text}");
                run_dirs(&sub).pop().unwrap()
            }
        };
        let passed = std::fs::read(run.join("run.json"))
            .ok()
            .and_then(|j| serde_json::from_slice::<serde_json::Value>(&j).ok())
            .is_some_and(|v| v["outcome"] == "passed");
        if !passed {
            let (code, text) = reverso_args(&sub, &["resume", run.to_str().unwrap()]);
            assert_eq!(code, 0, "trial {trial}: {text}");
        }
        as_uninterrupted(&run, &log, &reference, plays0, &format!("trial {trial}"));
    }
}

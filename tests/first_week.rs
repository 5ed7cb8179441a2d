//! The first week on a real controller (issue: files the controller can read, truncated files
//! refused, crashes and interruptions survived, units checked): every file format Reverso writes
//! refuses every truncation of itself, files honour the umask and another user reads them, and
//! the run folder's lock, interruption and resume behave as a lab expects — through the
//! `reverso` binary.

mod common;
use common::{mock_controller, reverso_in as reverso};
use reverso::io::{read_path, write_path, ReadOptions, WriteOptions};
use reverso::signal::Signals;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn record(channels: usize, n: usize) -> Signals {
    let data: Vec<Vec<f64>> = (0..channels)
        .map(|c| {
            (0..n)
                .map(|k| ((k as f64) * 0.37 + c as f64).sin() * (1.0 + c as f64) + 0.01)
                .collect()
        })
        .collect();
    Signals::from_channels(128.0, data, None)
        .unwrap()
        .with_units(vec!["mm".into(); channels])
        .unwrap()
}

/// Every format Reverso writes, each file it writes cut at every length (a strided set for the
/// larger ones, always including the last 600 bytes one by one), is refused with an error that
/// names the file — never read as a shorter or zero-filled record.
#[test]
fn every_truncation_of_every_format_reverso_writes_is_refused() {
    let d = tempfile::tempdir().unwrap();
    // 3 channels of 1100 samples: the RPC record is not a whole number of groups, so its last
    // group is padded — the case a controller's half-copied response used to pass as
    let sig = record(3, 1100);
    let mut float_rpc = WriteOptions::default();
    float_rpc.rpc.data = reverso::io::rpc::RpcData::FloatingPoint;
    let binary_uff = WriteOptions {
        uff_binary: true,
        ..WriteOptions::default()
    };
    let cases: Vec<(&str, WriteOptions)> = vec![
        ("x.csv", WriteOptions::default()),
        ("x.wav", WriteOptions::default()),
        ("int.rsp", WriteOptions::default()),
        ("float.rsp", float_rpc),
        ("x.drv", WriteOptions::default()),
        ("x.mat", WriteOptions::default()),
        ("x.uff", WriteOptions::default()),
        ("b.uff", binary_uff),
    ];
    for (name, opts) in cases {
        let full = d.path().join(name);
        write_path(&sig, &full, &opts).unwrap();
        let bytes = std::fs::read(&full).unwrap();
        let whole = read_path(&full, &ReadOptions::default()).unwrap().0;
        assert_eq!(whole.len(), sig.len(), "{name}");
        let n = bytes.len();
        let stride = (n / 1500).max(1);
        let cuts: Vec<usize> = (0..n)
            .step_by(stride)
            .chain(n.saturating_sub(600)..n)
            .collect();
        let cut_path = d.path().join(format!("cut_{name}"));
        for cut in cuts {
            std::fs::write(&cut_path, &bytes[..cut]).unwrap();
            match read_path(&cut_path, &ReadOptions::default()) {
                Ok((s, _)) => panic!(
                    "{name} cut to {cut} of {n} bytes was read: {} channels × {} samples",
                    s.channels(),
                    s.len()
                ),
                Err(e) => assert!(e.to_string().contains("cut_"), "{name} at {cut}: {e}"),
            }
        }
    }
}

/// A program rig that takes `seconds` a play (a controller playing in real time) and logs
/// every drive it finished.
fn slow_rig(dir: &Path, seconds: f64) -> PathBuf {
    let script = dir.join("slow_rig.sh");
    std::fs::write(
        &script,
        format!(
            "#!/bin/sh\nsleep {seconds}\n\"{}\" once \"$1\" \"$2\" suspension3 || exit 1\n\
             sha256sum \"$1\" | cut -d' ' -f1 >> \"{}\"\n",
            mock_controller().display(),
            dir.join("plays.log").display()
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

/// An iteration on the program rig: the zero drive and four more plays.
fn campaign(program: &Path, extra: &str) -> String {
    format!(
        r#"let bench = rig::command(#{{program: "{}", args: ["{{drive}}", "{{response}}"],
                          inputs: ["wishbone_left [mm]", "wishbone_right [mm]", "gearbox [mm]"],
                          outputs: ["strain_left [µε]", "strain_right [µε]", "gearbox_load [kN]"],
                          fs: 64, timeout: 60, format: "csv"{extra}}});
let road = excite::random(#{{channels: 3, fs: 64, duration: 8, band: [0.5, 12], rms: 1.5, fade: 1, seed: 7}});
let desired = rig::suspension3().play(road);
let u = excite::random(#{{channels: 3, fs: 64, duration: 32, band: [0.3, 25], rms: 1, fade: 1, seed: 3}});
let m = ident::arx(u, rig::suspension3().play(u), #{{order: 6, kind: "normal"}});
let h = iterate(bench, invert::auto(m), desired, #{{max_iter: 3, target: 0.0}});
print(`eta: ${{h.eta()}}`);
"#,
        program.display()
    )
}

fn run_dir(dir: &Path) -> PathBuf {
    let runs = dir.join("runs");
    for _ in 0..500 {
        if let Some(p) = std::fs::read_dir(&runs)
            .ok()
            .and_then(|rd| rd.flatten().map(|e| e.path()).next())
        {
            return p;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    panic!("no run folder under {}", runs.display());
}

fn plays_logged(dir: &Path) -> usize {
    std::fs::read_to_string(dir.join("plays.log"))
        .map(|t| t.lines().count())
        .unwrap_or(0)
}

fn outcome(run: &Path) -> String {
    let v: serde_json::Value =
        serde_json::from_slice(&std::fs::read(run.join("run.json")).unwrap()).unwrap();
    v["outcome"].as_str().unwrap().to_string()
}

/// Ctrl-C during a play: the play ends cleanly, run.json says "interrupted", the terminal says
/// how to go on, and `reverso resume` finishes the run without playing a finished play again.
/// Meanwhile a second `reverso resume` of the live run is refused by the folder's lock, naming
/// who holds it; a resume of the run that passed is refused unless --again.
#[test]
fn an_interrupted_run_says_so_and_is_resumed_and_a_live_run_is_locked() {
    let d = tempfile::tempdir().unwrap();
    let prog = slow_rig(d.path(), 0.4);
    std::fs::write(d.path().join("c.rhai"), campaign(&prog, "")).unwrap();
    let exe = prog.to_str().unwrap().to_string();
    let child = Command::new(env!("CARGO_BIN_EXE_reverso"))
        .args(["run", "c.rhai", "--allow-exec", &exe])
        .current_dir(d.path())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let run = run_dir(d.path());
    // while it plays: the folder is locked
    let start = Instant::now();
    while plays_logged(d.path()) < 2 && start.elapsed() < Duration::from_secs(60) {
        std::thread::sleep(Duration::from_millis(20));
    }
    let (code, text) = reverso(d.path(), &["resume", run.to_str().unwrap()]);
    assert_eq!(code, 1, "{text}");
    assert!(
        text.contains("is in use") && text.contains(&format!("pid {}", child.id())),
        "{text}"
    );
    // Ctrl-C in the middle of the third play
    std::thread::sleep(Duration::from_millis(200));
    unsafe {
        libc::kill(child.id() as i32, libc::SIGINT);
    }
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(130), "{err}");
    assert_eq!(outcome(&run), "interrupted");
    // the journal holds the program rig's plays and the two of the virtual rig that made the
    // desired responses and the identification data
    let played = plays_logged(d.path());
    let journaled = played + 2;
    let name = run.file_name().unwrap().to_string_lossy().to_string();
    assert!(
        err.contains(&format!(
            "interrupted after {journaled} plays (SIGINT) — continue with: reverso resume "
        )) && err.trim_end().ends_with(&name),
        "{played} plays logged: {err}"
    );
    assert!(played < 5, "the run went on after Ctrl-C: {played} plays");
    let (code, text) = reverso(d.path(), &["resume", run.to_str().unwrap()]);
    assert_eq!(code, 0, "{text}");
    assert!(
        text.contains(&format!("the journal answered {journaled} of 7 plays")),
        "{text}"
    );
    assert_eq!(outcome(&run), "passed");
    // every drive played once
    let log = std::fs::read_to_string(d.path().join("plays.log")).unwrap();
    let mut drives: Vec<&str> = log.lines().collect();
    assert_eq!(drives.len(), 5, "{log}");
    drives.sort();
    drives.dedup();
    assert_eq!(drives.len(), 5, "a drive was played twice: {log}");
    // no temporary file is left anywhere in the folder
    let mut stack = vec![run.clone()];
    while let Some(dir) = stack.pop() {
        for e in std::fs::read_dir(&dir).unwrap().flatten() {
            let n = e.file_name().to_string_lossy().to_string();
            assert!(!n.contains(".part"), "{} left", e.path().display());
            if e.path().is_dir() {
                stack.push(e.path());
            }
        }
    }
    // done: resume refuses it, and moves nothing
    let before: Vec<_> = std::fs::read_dir(&run)
        .unwrap()
        .flatten()
        .map(|e| e.file_name())
        .collect();
    let (code, text) = reverso(d.path(), &["resume", run.to_str().unwrap()]);
    assert_eq!(code, 1, "{text}");
    assert!(
        text.contains("passed") && text.contains("--again"),
        "{text}"
    );
    let after: Vec<_> = std::fs::read_dir(&run)
        .unwrap()
        .flatten()
        .map(|e| e.file_name())
        .collect();
    assert_eq!(before.len(), after.len());
    let (code, text) = reverso(d.path(), &["resume", "--again", run.to_str().unwrap()]);
    assert_eq!(code, 0, "{text}");
    assert_eq!(
        plays_logged(d.path()),
        5,
        "--again answered every play from the journal"
    );
}

/// Every file of a run — drives, responses, the report's pictures, run.json, the journal — is
/// created as any program's files are: 0666 less the umask (0644 under 022, so the controller's
/// user and colleagues read them; 0600 under 077). Under 022 another user reads the drives.
#[cfg(unix)]
#[test]
fn run_files_honour_the_umask_and_another_user_reads_the_drives() {
    use std::os::unix::fs::PermissionsExt;
    let d = tempfile::tempdir().unwrap();
    std::fs::set_permissions(d.path(), std::fs::Permissions::from_mode(0o755)).unwrap();
    std::fs::write(
        d.path().join("c.rhai"),
        r#"import "reverso/campaign" as campaign;
let road = excite::random(#{channels: 3, fs: 64, duration: 8, band: [0.5, 12], rms: 1.5, fade: 1, seed: 7});
let desired = rig::suspension3().play(road);
let r = campaign::run(rig::suspension3(), desired, #{duration: 8, orders: [2, 4], rms: 1.0,
                      iteration: #{max_iter: 1}, require_acceptance: false});
"#,
    )
    .unwrap();
    for (umask, want) in [("022", 0o644), ("077", 0o600)] {
        let out_base = format!("runs_{umask}");
        let st = Command::new("sh")
            .arg("-c")
            .arg(format!(
                "umask {umask}; exec \"{}\" run c.rhai --quiet --out {out_base}",
                env!("CARGO_BIN_EXE_reverso")
            ))
            .current_dir(d.path())
            .output()
            .unwrap();
        assert!(
            st.status.success(),
            "{}",
            String::from_utf8_lossy(&st.stderr)
        );
        let run = std::fs::read_dir(d.path().join(&out_base))
            .unwrap()
            .flatten()
            .next()
            .unwrap()
            .path();
        let mut files = 0;
        let mut stack = vec![run.clone()];
        while let Some(dir) = stack.pop() {
            for e in std::fs::read_dir(&dir).unwrap().flatten() {
                let meta = e.metadata().unwrap();
                if meta.is_dir() {
                    stack.push(e.path());
                    continue;
                }
                files += 1;
                assert_eq!(
                    meta.permissions().mode() & 0o777,
                    want,
                    "umask {umask}: {}",
                    e.path().display()
                );
            }
        }
        assert!(files > 10, "{files} files");
        if umask == "022" && unsafe { libc::geteuid() } == 0 {
            // the controller's own user: nobody, through runuser where it exists
            let drive = run.join("campaign").join("iter_00_drive.drv");
            let drive = if drive.is_file() {
                drive
            } else {
                find(&run, "iter_00_drive.drv").expect("an iteration drive")
            };
            if let Ok(o) = Command::new("runuser")
                .args(["-u", "nobody", "--", "cat"])
                .arg(&drive)
                .output()
            {
                assert!(
                    o.status.success() && o.stdout == std::fs::read(&drive).unwrap(),
                    "another user cannot read {}: {}",
                    drive.display(),
                    String::from_utf8_lossy(&o.stderr)
                );
            }
        }
    }
}

fn find(dir: &Path, name: &str) -> Option<PathBuf> {
    for e in std::fs::read_dir(dir).ok()?.flatten() {
        if e.file_name() == name {
            return Some(e.path());
        }
        if e.path().is_dir() {
            if let Some(p) = find(&e.path(), name) {
                return Some(p);
            }
        }
    }
    None
}

fn script(dir: &Path, text: &str) -> (i32, String) {
    std::fs::write(dir.join("s.rhai"), text).unwrap();
    reverso(dir, &["run", "s.rhai"])
}

/// Desired responses in compatible units (nε and N against the rig's µε and kN) are converted
/// with a line saying so and iterate to the same η as in the rig's units; units of another
/// dimension are refused before the first play, and so are unknown ones unless accepted.
#[test]
fn units_are_converted_when_compatible_and_refused_when_not() {
    let d = tempfile::tempdir().unwrap();
    let head = r#"let r = rig::suspension3();
let road = excite::random(#{channels: 3, fs: 64, duration: 8, band: [0.5, 12], rms: 1.5, fade: 1, seed: 7});
let desired = r.play(road);
let u = excite::random(#{channels: 3, fs: 64, duration: 32, band: [0.3, 25], rms: 1, fade: 1, seed: 3});
let inv = invert::auto(ident::arx(u, r.play(u), #{order: 6, kind: "normal"}));
let o = #{max_iter: 2, target: 0.0, files: "none", band: "none"};
"#;
    let (code, text) = script(
        d.path(),
        &format!(
            "{head}let a = iterate(rig::suspension3(), inv, desired, o).eta();
let other = (desired * 1000).with_units([\"nε\", \"nε\", \"N\"]);
let b = iterate(rig::suspension3(), inv, other, o).eta();
// the converted responses differ from the originals by the rounding of × 1000 × 0.001 (an ulp),
// which the nonlinear rig and the inverse carry to about 1e-6 of η in two corrections
for i in 0..a.len() {{ for c in 0..3 {{ assert(abs(a[i][c] - b[i][c]) <= 1e-5 * a[i][c]); }} }}
print(\"same\");"
        ),
    );
    assert_eq!(code, 0, "{text}");
    assert!(
        text.contains("desired `gearbox_load` converted from N to the rig's kN (× 0.001)")
            && text.contains("same"),
        "{text}"
    );
    // mm against kN: refused before the first play, at the script's line
    let (code, text) = script(
        d.path(),
        &format!("{head}iterate(r, inv, desired.with_units([\"µε\", \"µε\", \"mm\"]), o);"),
    );
    assert_eq!(code, 100, "{text}");
    assert!(
        text.contains("`gearbox_load` is in mm but the rig measures `gearbox_load` in kN")
            && text.contains("nothing was played")
            && text.contains("s.rhai:7:1"),
        "{text}"
    );
    let (code, text) = script(
        d.path(),
        &format!("{head}preflight(r, desired.with_units([\"µε\", \"µε\", \"counts\"]));"),
    );
    assert_eq!(code, 100, "{text}");
    assert!(
        text.contains("`counts` is not a unit") && text.contains("accept_unknown"),
        "{text}"
    );
    let (code, text) = script(
        d.path(),
        &format!(
            "{head}let o2 = o; o2.units = \"accept_unknown\";
iterate(r, inv, desired.with_units([\"µε\", \"µε\", \"counts\"]), o2);"
        ),
    );
    assert_eq!(code, 0, "{text}");
    assert!(text.contains("taken as the rig's kN"), "{text}");
}

/// `rig.with_limits` gives a new rig: two campaigns of one script play one rig under other
/// limits; two program rigs of one run write their exchange files apart.
#[test]
fn rigs_are_values_and_program_rigs_name_their_files_apart() {
    let d = tempfile::tempdir().unwrap();
    let prog = slow_rig(d.path(), 0.0);
    let exe = prog.to_str().unwrap().to_string();
    let rig = |n: usize| {
        format!(
            "let b{n} = rig::command(#{{program: \"{}\", args: [\"{{drive}}\", \"{{response}}\"], \
             inputs: 3, outputs: 3, fs: 64, format: \"csv\"}});\n",
            prog.display()
        )
    };
    let text = format!(
        "{}{}let road = excite::random(#{{channels: 3, fs: 64, duration: 2, rms: 0.5, fade: 0.5, seed: 1}});
let y1 = b1.play(road);
let y2 = b2.play(road * 0.5);
let tight = b1.with_limits(#{{drive: #{{peak: 0.1}}}});
let e = \"\";
try {{ tight.play(road); }} catch (x) {{ e = `${{x}}`; }}
assert(e.contains(\"peak limit\"));
assert(b1.limits.len() == 0);
let y3 = b1.play(road * 0.25);
",
        rig(1),
        rig(2)
    );
    std::fs::write(d.path().join("two.rhai"), text).unwrap();
    let (code, out) = reverso(d.path(), &["run", "two.rhai", "--allow-exec", &exe]);
    assert_eq!(code, 0, "{out}");
    let run = run_dir(d.path());
    for f in [
        "rig_drive_000.csv",
        "rig_drive_001.csv",
        "rig2_drive_000.csv",
        "rig2_response_000.csv",
    ] {
        assert!(run.join(f).is_file(), "{f} missing in {}", run.display());
    }
    assert_eq!(plays_logged(d.path()), 3);
}

/// The rate limit counts the steps from rest and back: a drive that starts at 2.9 mm at 100 Hz
/// is refused under "abort" at a bare play, and tapered in under "clip".
#[test]
fn limits_hold_from_rest_to_rest_through_the_binary() {
    let d = tempfile::tempdir().unwrap();
    let (code, text) = script(
        d.path(),
        r#"let m = ss([[0.5]], [[1.0]], [[1.0]], [[0.0]], 100);
let off = signals(100, [[2.9, 2.9, 2.9, 2.9, 2.9, 2.9, 2.9, 2.9, 2.9, 2.9, 2.9, 2.9]]);
let strict = rig::linear(m).with_limits(#{drive: #{rate: 100}});
let e = "";
try { strict.play(off); } catch (x) { e = `${x}`; }
print(e);
assert(e.contains("starts at 2.9") && e.contains("290 units/s"));
let soft = rig::linear(m).with_limits(#{drive: #{rate: 100}, policy: "clip"});
let u = soft.within_limits(off);
assert(u.max_abs()[0] <= 2.9);
let a = u.to_array()[0];
print(`first ${a[0]} last ${a[a.len() - 1]}`);
"#,
    );
    assert_eq!(code, 0, "{text}");
    assert!(text.contains("first 0.0 last 0.0"), "{text}");
}

/// A campaign whose identification fails still writes its report: the step that failed, its
/// error with the user's line, the identification data; the error keeps its place.
#[test]
fn a_campaign_that_stops_early_writes_what_it_has() {
    let d = tempfile::tempdir().unwrap();
    let (code, text) = script(
        d.path(),
        r#"import "reverso/campaign" as campaign;
let bench = rig::suspension3();
let y = bench.play(excite::random(#{channels: 3, fs: 64, duration: 8, seed: 1}));
let r = campaign::run(bench, y, #{duration: 8,
    identify: |u, y, s| { ident::arx(u, y, #{order: 4, kind: "bogus"}) }});
"#,
    );
    assert_eq!(code, 100, "{text}");
    assert!(text.contains("--> s.rhai:5:"), "{text}");
    let run = run_dir(d.path());
    let md = std::fs::read_to_string(run.join("report/report.md")).unwrap();
    assert!(
        md.contains("**Stopped at the identification**") && md.contains("s.rhai:5"),
        "{md}"
    );
    for png in ["identification_drives.png", "identification_responses.png"] {
        assert!(run.join("report").join(png).is_file(), "{png}");
        assert!(md.contains(png));
    }
}

/// Whatever --allow grants, a script cannot write into its campaign folder (where the modules
/// later campaigns import live).
#[test]
fn the_campaign_folder_is_never_written() {
    let d = tempfile::tempdir().unwrap();
    let target = d.path().canonicalize().unwrap().join("new_module.rhai");
    std::fs::write(
        d.path().join("w.rhai"),
        format!(
            "io::write_text(\"fn evil() {{}}\", \"{}\");\n",
            target.display()
        ),
    )
    .unwrap();
    let here = d.path().to_str().unwrap().to_string();
    let (code, text) = reverso(d.path(), &["run", "w.rhai", "--allow", &here]);
    assert_eq!(code, 100, "{text}");
    assert!(text.contains("campaign folder"), "{text}");
    assert!(!target.exists());
}

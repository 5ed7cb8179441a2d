//! `rig::files` end to end: a campaign plays drives through a file exchange while a "controller"
//! thread answers them, then resumes from the responses already there, and refuses an exchange
//! folder holding a different drive.

use std::path::Path;
use std::process::Command;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

fn reverso(dir: &Path, script: &str) -> (i32, String) {
    reverso_args(dir, &["run", script])
}

/// Answers every `drive_NNN.csv` in `out` with `response_NNN.csv` = 2 × drive in `inn`.
fn controller(out: std::path::PathBuf, inn: std::path::PathBuf, stop: Arc<AtomicBool>) -> usize {
    let mut answered = 0;
    let start = Instant::now();
    while !stop.load(Ordering::SeqCst) && start.elapsed() < Duration::from_secs(60) {
        for k in 0..10 {
            let d = out.join(format!("drive_{k:03}.csv"));
            let r = inn.join(format!("response_{k:03}.csv"));
            if d.exists() && !r.exists() {
                let drive = reverso::io::read(&d).unwrap();
                let resp = drive
                    .scale(2.0)
                    .unwrap()
                    .with_names(vec!["resp".into()])
                    .unwrap();
                reverso::io::write(&resp, &r).unwrap();
                answered += 1;
            }
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    answered
}

const CAMPAIGN: &str = r#"
let r = rig::files(#{outbox: "out", inbox: "in", inputs: ["force"], outputs: 1, fs: 100,
                     format: "csv", timeout: 30, poll: 0.02});
let d = excite::random(#{fs: 100, duration: 2, seed: params.seed});
let y = r.play(d);
assert((y - d * 2).max_abs()[0] < 1e-12, "the controller's answer comes back");
let y2 = r.play(d * 0.5);
assert((y2 - d).max_abs()[0] < 1e-12, "a second play is a second exchange");
"#;

#[test]
fn drives_go_out_responses_come_back_and_a_run_resumes() {
    let d = tempfile::tempdir().unwrap();
    std::fs::create_dir(d.path().join("out")).unwrap();
    std::fs::create_dir(d.path().join("in")).unwrap();
    std::fs::write(
        d.path().join("c.rhai"),
        CAMPAIGN.replace("params.seed", "1"),
    )
    .unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let (o, i, s) = (d.path().join("out"), d.path().join("in"), stop.clone());
    let ctl = std::thread::spawn(move || controller(o, i, s));
    let (code, text) = reverso(d.path(), "c.rhai");
    stop.store(true, Ordering::SeqCst);
    assert_eq!(ctl.join().unwrap(), 2);
    assert_eq!(code, 0, "{text}");
    // the exchange files are in the run's provenance record
    let folder = text
        .lines()
        .find_map(|l| l.split("run folder: ").nth(1))
        .expect("a run folder line");
    let json = std::fs::read_to_string(d.path().join(folder.trim()).join("run.json")).unwrap();
    assert!(
        json.contains("drive_001.csv") && json.contains("response_001.csv"),
        "{json}"
    );
    // resumed without a controller: the responses are there
    let (code, text) = reverso(d.path(), "c.rhai");
    assert_eq!(code, 0, "{text}");
    // a different drive with the old exchange files still there is refused, nothing overwritten
    std::fs::write(
        d.path().join("c2.rhai"),
        CAMPAIGN.replace("params.seed", "2"),
    )
    .unwrap();
    let before = std::fs::read(d.path().join("out/drive_000.csv")).unwrap();
    let (code, text) = reverso(d.path(), "c2.rhai");
    assert_eq!(code, 100, "{text}");
    assert!(text.contains("is not the drive asked for now"), "{text}");
    assert_eq!(
        std::fs::read(d.path().join("out/drive_000.csv")).unwrap(),
        before
    );
}

#[test]
fn a_silent_controller_times_out_with_the_file_it_waited_for() {
    let d = tempfile::tempdir().unwrap();
    std::fs::create_dir(d.path().join("out")).unwrap();
    std::fs::create_dir(d.path().join("in")).unwrap();
    std::fs::write(
        d.path().join("c.rhai"),
        CAMPAIGN
            .replace("params.seed", "1")
            .replace("timeout: 30", "timeout: 0.2"),
    )
    .unwrap();
    let (code, text) = reverso(d.path(), "c.rhai");
    assert_eq!(code, 100, "{text}");
    assert!(
        text.contains("no complete response")
            && text.contains("response_000.csv")
            && text.contains("it does not exist"),
        "{text}"
    );
    // a missing folder says how to fix it
    std::fs::write(
        d.path().join("m.rhai"),
        "rig::files(#{outbox: \"nowhere\", inbox: \"in\", inputs: 1, outputs: 1, fs: 10});\n",
    )
    .unwrap();
    let (code, text) = reverso(d.path(), "m.rhai");
    assert_eq!(code, 100, "{text}");
    assert!(
        text.contains("outbox `nowhere`") && text.contains("--allow"),
        "{text}"
    );
}

fn reverso_args(dir: &Path, args: &[&str]) -> (i32, String) {
    let o = Command::new(env!("CARGO_BIN_EXE_reverso"))
        .args(args)
        .current_dir(dir)
        .output()
        .expect("the reverso binary runs");
    (
        o.status.code().unwrap_or(-1),
        format!(
            "{}{}",
            String::from_utf8_lossy(&o.stdout),
            String::from_utf8_lossy(&o.stderr)
        ),
    )
}

/// `rig::command` with `reverso convert {drive} {response}` as the "co-simulation": the response
/// is the drive itself.
#[test]
fn a_granted_program_plays_and_an_ungranted_one_is_refused() {
    let exe = env!("CARGO_BIN_EXE_reverso");
    let d = tempfile::tempdir().unwrap();
    let campaign = format!(
        r#"
let r = rig::command(#{{program: "{exe}", args: ["convert", "{{drive}}", "{{response}}"],
                       inputs: ["force"], outputs: 1, fs: 100, timeout: 30}});
let d = excite::random(#{{fs: 100, duration: 2, seed: 3}});
let y = r.play(d);
assert((y - d).max_abs()[0] == 0.0, "the program's response comes back");
let y2 = r.play(d * 2);
assert((y2 - d * 2).max_abs()[0] == 0.0, "every play runs it again");
"#
    );
    std::fs::write(d.path().join("c.rhai"), &campaign).unwrap();
    let (code, text) = reverso_args(d.path(), &["run", "c.rhai", "--allow-exec", exe]);
    assert_eq!(code, 0, "{text}");
    // not granted
    let (code, text) = reverso_args(d.path(), &["run", "c.rhai"]);
    assert_eq!(code, 100, "{text}");
    assert!(
        text.contains("is not allowed") && text.contains("--allow-exec"),
        "{text}"
    );
    // a failing program: its exit status and last words are in the error
    let failing = campaign.replace("{response}", "/nonexistent-folder/r.csv");
    std::fs::write(d.path().join("f.rhai"), failing).unwrap();
    let (code, text) = reverso_args(d.path(), &["run", "f.rhai", "--allow-exec", exe]);
    assert_eq!(code, 100, "{text}");
    assert!(
        text.contains("failed for play 0") && text.contains("last words"),
        "{text}"
    );
}

/// The example controller (examples/mock_controller.rs), built by `cargo test` beside the tests.
fn mock_controller() -> Option<std::path::PathBuf> {
    let exe = std::env::current_exe().ok()?;
    let dir = exe.parent()?.parent()?.join("examples");
    let p = dir.join(format!("mock_controller{}", std::env::consts::EXE_SUFFIX));
    p.is_file().then_some(p)
}

/// The mock controller watching an outbox plays suspension3 for `rig::files`, and in `once` mode
/// serves as the external simulator of `rig::command`: both give the virtual rig's own response.
#[test]
fn the_example_controller_plays_suspension3_through_files_and_as_a_command() {
    let Some(ctl) = mock_controller() else {
        panic!("examples/mock_controller was not built beside the tests");
    };
    let d = tempfile::tempdir().unwrap();
    std::fs::create_dir(d.path().join("out")).unwrap();
    std::fs::create_dir(d.path().join("in")).unwrap();
    let mut child = Command::new(&ctl)
        .args(["watch", "out", "in", "suspension3", "60"])
        .current_dir(d.path())
        .spawn()
        .unwrap();
    let exe = ctl.to_str().unwrap();
    let campaign = format!(
        r#"
let direct = rig::suspension3();
let d = excite::random(#{{channels: 3, fs: 64, duration: 8, band: [0.3, 19], rms: 1, fade: 1, seed: 4}});
let want = direct.play(d);
let lab = rig::files(#{{outbox: "out", inbox: "in", inputs: 3, outputs: 3, fs: 64, timeout: 30, poll: 0.05}});
let got = lab.play(d);
assert((got - want).max_abs().reduce(|a, b| if a > b {{ a }} else {{ b }}) < 0.01, "the controller plays the rig");
let sim = rig::command(#{{program: "{exe}", args: ["once", "{{drive}}", "{{response}}", "suspension3"],
                         inputs: 3, outputs: 3, fs: 64, timeout: 30, format: "rpc"}});
let got2 = sim.play(d);
assert((got2 - want).max_abs().reduce(|a, b| if a > b {{ a }} else {{ b }}) < 0.01, "the simulator plays the rig");
"#
    );
    std::fs::write(d.path().join("c.rhai"), &campaign).unwrap();
    let (code, text) = reverso_args(d.path(), &["run", "c.rhai", "--allow-exec", exe]);
    std::fs::write(d.path().join("out").join("stop"), b"").unwrap();
    let status = child.wait().unwrap();
    assert_eq!(code, 0, "{text}");
    assert!(status.success());
    assert!(d.path().join("in").join("response_000.rsp").is_file());
    // examples/external_simulator.rhai, as its header says to run it
    let example = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/examples/external_simulator.rhai"
    );
    let set = format!("program={exe}");
    let (code, text) = reverso_args(
        d.path(),
        &["run", example, "--allow-exec", exe, "--set", &set],
    );
    assert_eq!(code, 0, "{text}");
    assert!(text.contains("η per iteration"), "{text}");
}

//! The `reverso` command line, end to end: every subcommand, exit codes, run folders and the exact
//! text of the errors a test engineer meets first.

use std::path::{Path, PathBuf};
use std::process::Command;

struct Out {
    code: i32,
    stdout: String,
    stderr: String,
}

fn reverso(dir: &Path, args: &[&str]) -> Out {
    reverso_with(dir, args, &[])
}

/// `reverso` with environment variables set for it.
fn reverso_with(dir: &Path, args: &[&str], envs: &[(&str, &str)]) -> Out {
    let o = Command::new(env!("CARGO_BIN_EXE_reverso"))
        .args(args)
        .current_dir(dir)
        .envs(envs.iter().copied())
        .output()
        .expect("the reverso binary runs");
    Out {
        code: o.status.code().unwrap_or(-1),
        stdout: String::from_utf8_lossy(&o.stdout).to_string(),
        stderr: String::from_utf8_lossy(&o.stderr).to_string(),
    }
}

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    if let Some(parent) = p.parent() {
        std::fs::create_dir_all(parent).unwrap();
    }
    std::fs::write(&p, text).unwrap();
    p
}

/// The run folder named on the closing line of `reverso run`.
fn run_folder(o: &Out, cwd: &Path) -> PathBuf {
    let line = o
        .stdout
        .lines()
        .rev()
        .find(|l| l.contains("run folder: "))
        .unwrap_or_else(|| panic!("no run folder line in {}", o.stdout));
    let p = cwd.join(line.split("run folder: ").nth(1).unwrap().trim());
    p.canonicalize().unwrap()
}

#[test]
fn test_command_reports_pass_and_fail_and_exits_100() {
    let d = tempfile::tempdir().unwrap();
    write(
        d.path(),
        "suite/a_pass.rhai",
        "assert(1 + 1 == 2, \"sum\");\n",
    );
    write(
        d.path(),
        "suite/b_fail.rhai",
        "let eta = 3.5;\ncheck(eta < 1.0, \"eta below 1 %\");\nprint(\"report drawn\");\n",
    );
    write(d.path(), "suite/_helper.rhai", "fn f() { 1 }\n");
    let o = reverso(d.path(), &["test", "suite"]);
    assert_eq!(o.code, 100, "{}{}", o.stdout, o.stderr);
    let lines: Vec<&str> = o.stdout.lines().collect();
    assert!(lines[0].starts_with("    PASS ["), "{}", o.stdout);
    assert!(
        lines[0].ends_with("s] (1/2) suite/a_pass.rhai"),
        "{}",
        o.stdout
    );
    assert!(lines[1].starts_with("    FAIL ["), "{}", o.stdout);
    assert!(
        lines[1].ends_with("s] (2/2) suite/b_fail.rhai"),
        "{}",
        o.stdout
    );
    assert!(
        o.stdout
            .contains("    check failed at suite/b_fail.rhai:2:1: eta below 1 %"),
        "{}",
        o.stdout
    );
    assert_eq!(*lines.last().unwrap(), "1 passed, 1 failed");
    // every campaign got its own run folder with run.json
    let runs: Vec<_> = std::fs::read_dir(d.path().join("runs")).unwrap().collect();
    assert_eq!(runs.len(), 2);
    for r in runs {
        let r = r.unwrap().path();
        let json = std::fs::read_to_string(r.join("run.json")).unwrap();
        assert!(json.contains("\"outcome\""));
    }
    // a second test run does not mistake the run folders for campaigns
    let o2 = reverso(d.path(), &["test", "."]);
    assert_eq!(
        o2.stdout.lines().last(),
        Some("1 passed, 1 failed"),
        "{}",
        o2.stdout
    );
    // `reverso test --set` gives every campaign its params
    write(
        d.path(),
        "p/uses.rhai",
        "assert(params.level == 2, \"level\");\n",
    );
    let o = reverso(d.path(), &["test", "p", "--set", "level=2"]);
    assert_eq!(o.code, 0, "{}{}", o.stdout, o.stderr);
    let o = reverso(d.path(), &["test", "p"]);
    assert_ne!(o.code, 0);
    assert!(o.stdout.contains("--set level="), "{}", o.stdout);
    // --junit: one testcase per campaign, the failure with its message and location, parsed
    // by a strict XML parser; output with XML's special characters stays text
    write(
        d.path(),
        "suite/c_err.rhai",
        "print(\"a < b & \\\"c\\\"\");\nlet x = io::read(\"missing.csv\");\n",
    );
    let o = reverso(d.path(), &["test", "suite", "--junit", "out/junit.xml"]);
    assert_eq!(o.code, 2, "{}{}", o.stdout, o.stderr);
    assert!(
        o.stderr
            .contains("--junit `out/junit.xml`: the folder `out` does not exist")
            && o.stdout.is_empty(),
        "{}{}",
        o.stdout,
        o.stderr
    );
    std::fs::create_dir_all(d.path().join("out")).unwrap();
    let o = reverso(d.path(), &["test", "suite", "--junit", "out/junit.xml"]);
    assert_eq!(o.code, 100, "{}{}", o.stdout, o.stderr);
    let xml = std::fs::read_to_string(d.path().join("out/junit.xml")).unwrap();
    let doc = roxmltree::Document::parse(&xml).unwrap_or_else(|e| panic!("{e}\n{xml}"));
    let root = doc.root_element();
    assert_eq!(root.tag_name().name(), "testsuites");
    assert_eq!(
        (root.attribute("tests"), root.attribute("failures")),
        (Some("3"), Some("2")),
        "{xml}"
    );
    let cases: Vec<_> = root
        .descendants()
        .filter(|n| n.has_tag_name("testcase"))
        .collect();
    assert_eq!(cases.len(), 3, "{xml}");
    let case = |name: &str| {
        cases
            .iter()
            .find(|c| c.attribute("name") == Some(name))
            .unwrap_or_else(|| panic!("no testcase {name}: {xml}"))
    };
    assert!(case("suite/a_pass.rhai")
        .children()
        .all(|c| !c.has_tag_name("failure")));
    assert_eq!(
        case("suite/a_pass.rhai").attribute("classname"),
        Some("suite")
    );
    let failure = |name: &str| {
        case(name)
            .children()
            .find(|c| c.has_tag_name("failure"))
            .unwrap_or_else(|| panic!("{name} has no failure: {xml}"))
    };
    let f = failure("suite/b_fail.rhai");
    assert!(
        f.attribute("message")
            .is_some_and(|m| m.contains("eta below 1 %")),
        "{xml}"
    );
    let f = failure("suite/c_err.rhai");
    assert!(
        f.attribute("message")
            .is_some_and(|m| m.contains("missing.csv") && m.contains("suite/c_err.rhai:2")),
        "{xml}"
    );
    let out = case("suite/c_err.rhai")
        .children()
        .find(|c| c.has_tag_name("system-out"))
        .and_then(|c| c.text())
        .unwrap_or_default();
    assert!(out.contains("a < b & \"c\""), "{xml}");
    // a module named directly is refused, by test and by run, saying how it is used
    for cmd in ["test", "run"] {
        let o = reverso(d.path(), &[cmd, "suite/_helper.rhai"]);
        assert_ne!(o.code, 0, "{cmd}: {}{}", o.stdout, o.stderr);
        assert!(
            o.stderr.contains("is a module, not a campaign")
                && o.stderr.contains("import \"_helper\" as m;"),
            "{cmd}: {}",
            o.stderr
        );
    }
}

#[test]
fn test_command_with_nothing_found_exits_4() {
    let d = tempfile::tempdir().unwrap();
    std::fs::create_dir(d.path().join("empty")).unwrap();
    let o = reverso(d.path(), &["test", "empty"]);
    assert_eq!(o.code, 4);
    assert_eq!(o.stdout.trim(), "0 passed, 0 failed");
    let o = reverso(d.path(), &["test", "nowhere"]);
    assert_eq!(o.code, 2);
}

#[test]
fn unknown_option_key_names_the_valid_keys_and_the_place() {
    let d = tempfile::tempdir().unwrap();
    write(
        d.path(),
        "c.rhai",
        "let s = zeros(100, 1, 10);\nio::write(s, \"x.wav\", #{bitz: 16});\n",
    );
    let o = reverso(d.path(), &["run", "c.rhai"]);
    assert_eq!(o.code, 100);
    assert_eq!(
        o.stderr,
        "error: io::write: unknown option `bitz` (did you mean `bits`?); valid: bits, format, full_scale, time, \
         data_type, time_type, pts_per_frame, pts_per_group, int_full_scale, binary\n  \
         --> c.rhai:2:5\n   |\n 2 | io::write(s, \"x.wav\", #{bitz: 16});\n   |     ^\n"
    );
}

#[test]
fn missing_file_and_missing_campaign() {
    let d = tempfile::tempdir().unwrap();
    write(d.path(), "c.rhai", "let s = io::read(\"nothere.csv\");\n");
    let o = reverso(d.path(), &["run", "c.rhai"]);
    assert_eq!(o.code, 100);
    let root = d.path().canonicalize().unwrap();
    let first = o.stderr.lines().next().unwrap();
    assert_eq!(
        first,
        format!(
            "error: io::read: cannot read `nothere.csv`: no such file or folder (looked for `{}`)",
            root.join("nothere.csv").display()
        )
    );
    assert!(o.stderr.contains("  --> c.rhai:1:13\n"), "{}", o.stderr);
    let o = reverso(d.path(), &["run", "absent.rhai"]);
    assert_eq!(o.code, 2);
    assert_eq!(o.stderr, "error: campaign `absent.rhai`: no such file\n");
}

#[test]
fn sandbox_escapes_name_the_allowed_root() {
    let d = tempfile::tempdir().unwrap();
    let camp = d.path().join("campaign");
    std::fs::create_dir(&camp).unwrap();
    write(d.path(), "x.csv", "# fs: 1\na\n1\n");
    write(&camp, "etc.rhai", "let s = io::read(\"/etc/passwd\");\n");
    write(&camp, "up.rhai", "let s = io::read(\"../x.csv\");\n");
    write(
        &camp,
        "write.rhai",
        "io::write(zeros(1, 1, 1), \"../y.csv\");\n",
    );
    let root = camp.canonicalize().unwrap();
    for (script, given) in [
        ("etc.rhai", "/etc/passwd"),
        ("up.rhai", "../x.csv"),
        ("write.rhai", "../y.csv"),
    ] {
        let o = reverso(&camp, &["run", script]);
        assert_eq!(o.code, 100, "{script}");
        let run = run_folder(&o, &camp);
        let func = if script == "write.rhai" {
            "io::write"
        } else {
            "io::read"
        };
        assert_eq!(
            o.stderr.lines().next().unwrap(),
            format!(
                "error: {func}: `{given}` is outside the folders this campaign may use (the \
                 campaign root `{}`, the run folder `{}`); grant a folder with --allow DIR",
                root.display(),
                run.display()
            )
        );
    }
    assert!(!d.path().join("y.csv").exists());
    // granted with --allow, the same read works
    let o = reverso(&camp, &["run", "up.rhai", "--allow", ".."]);
    assert_eq!(o.code, 0, "{}", o.stderr);
}

#[test]
fn non_finite_sample_names_file_channel_and_row() {
    let d = tempfile::tempdir().unwrap();
    write(
        d.path(),
        "bad.csv",
        "time,front,rear\n0,1,2\n0.5,3,4\n1.0,5,nan\n",
    );
    write(d.path(), "c.rhai", "let s = io::read(\"bad.csv\");\n");
    let o = reverso(d.path(), &["run", "c.rhai"]);
    assert_eq!(o.code, 100);
    let file = d.path().canonicalize().unwrap().join("bad.csv");
    assert_eq!(
        o.stderr.lines().next().unwrap(),
        format!(
            "error: io::read: CSV file `{}`: non-finite value `nan` in channel `rear` at line 4 \
             (sample 2); every sample must be a finite number",
            file.display()
        )
    );
    // `reverso info` says the same
    let o = reverso(d.path(), &["info", "bad.csv"]);
    assert_eq!(o.code, 1);
    assert_eq!(
        o.stderr,
        "error: CSV file `bad.csv`: non-finite value `nan` in channel `rear` at line 4 (sample 2); \
         every sample must be a finite number\n"
    );
}

#[test]
fn syntax_error_has_line_and_column() {
    let d = tempfile::tempdir().unwrap();
    write(d.path(), "c.rhai", "let x = 1;\nlet y = (x + ;\n");
    let expected = "error: syntax error: Unexpected ';'\n  --> c.rhai:2:14\n   |\n 2 | let y = (x + ;\n   |              ^\n";
    let o = reverso(d.path(), &["check", "c.rhai"]);
    assert_eq!(o.code, 100);
    assert_eq!(o.stderr, expected);
    let o = reverso(d.path(), &["run", "c.rhai"]);
    assert_eq!(o.code, 100);
    assert_eq!(o.stderr, expected);
    write(d.path(), "ok.rhai", "let x = params;\n");
    let o = reverso(d.path(), &["check", "ok.rhai"]);
    assert_eq!((o.code, o.stdout.as_str()), (0, "ok.rhai: ok\n"));
}

#[test]
fn runaway_loop_stops_at_the_operation_limit() {
    let d = tempfile::tempdir().unwrap();
    write(d.path(), "c.rhai", "let i = 0;\nloop { i += 1; }\n");
    let o = reverso(d.path(), &["run", "c.rhai"]);
    assert_eq!(o.code, 100);
    assert!(
        o.stderr.starts_with(
            "error: the campaign exceeded its limit of 50000000 script operations (a loop that \
             never ends?); raise the limit with --max-operations N\n  --> c.rhai:2:"
        ),
        "{}",
        o.stderr
    );
}

#[test]
fn run_records_provenance_params_and_output() {
    let d = tempfile::tempdir().unwrap();
    write(d.path(), "in.csv", "# fs: 4\nx\n1\n2\n3\n4\n");
    write(
        d.path(),
        "c.rhai",
        r#"assert(params.gain == 0.5 && params.n == 3 && params.name == "front", "params typed");
assert("gain" in params && !("rate" in params) && params["n"] == 3 && params.len() == 3);
let msg = "";
try { let r = params.rate; } catch (e) { msg = e; }
assert(msg.contains("params has no `rate`") && msg.contains("--set rate=") && msg.contains("given: gain, n, name"), msg);
let s = io::read("in.csv") * params.gain;
io::write(s, "out/scaled.csv");
let t = io::read("out/scaled.csv");
print(`rms ${t.rms()[0]}`);
let u = excite::random(#{fs: 64, duration: 1});
"#,
    );
    let o = reverso(
        d.path(),
        &[
            "run",
            "c.rhai",
            "--set",
            "gain=0.5",
            "--set",
            "n=3",
            "--set",
            "name=front",
        ],
    );
    assert_eq!(o.code, 0, "{}{}", o.stdout, o.stderr);
    assert!(
        o.stdout.starts_with("rms 1.3693063937629153\n"),
        "{}",
        o.stdout
    );
    let run = run_folder(&o, d.path());
    assert!(run.join("c.rhai").is_file(), "the script is copied");
    assert!(run.join("out/scaled.csv").is_file());
    assert_eq!(
        std::fs::read_to_string(run.join("output.log")).unwrap(),
        "rms 1.3693063937629153\n"
    );
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("run.json")).unwrap()).unwrap();
    assert_eq!(json["outcome"], "passed");
    assert_eq!(json["version"], env!("CARGO_PKG_VERSION"));
    assert_eq!(json["params"]["gain"], 0.5);
    assert_eq!(json["params"]["n"], 3);
    assert_eq!(json["params"]["name"], "front");
    let script_sha = reverso::io::sha256_hex(&std::fs::read(d.path().join("c.rhai")).unwrap());
    assert_eq!(json["script"]["sha256"], script_sha.as_str());
    let input_sha = reverso::io::sha256_hex(&std::fs::read(d.path().join("in.csv")).unwrap());
    assert_eq!(json["reads"][0]["given"], "in.csv");
    assert_eq!(json["reads"][0]["sha256"], input_sha.as_str());
    assert_eq!(json["reads"][1]["given"], "out/scaled.csv");
    assert_eq!(json["checks"][0]["passed"], true);
    assert_eq!(json["seeds"][0]["given"], false);
    assert!(json["seeds"][0]["seed"].as_u64().is_some());
    assert!(json["started"].as_str().unwrap().ends_with('Z'));
}

#[test]
fn imports_from_stdlib_and_campaign_folder_with_call_chain() {
    let d = tempfile::tempdir().unwrap();
    write(
        d.path(),
        "_lib.rhai",
        "fn twice(x) { x * 2 }\nfn broken(x) { x - \"a\" }\n",
    );
    write(
        d.path(),
        "c.rhai",
        "import \"_lib\" as lib;\nimport \"reverso/checks\" as checks;\nchecks::near(lib::twice(2), 4, 0, \"twice\");\nlib::broken(1);\n",
    );
    let o = reverso(d.path(), &["run", "c.rhai"]);
    assert_eq!(o.code, 100);
    assert!(
        o.stderr.contains("  --> _lib.rhai:2:18\n"),
        "location inside the module: {}",
        o.stderr
    );
    assert!(
        o.stderr
            .contains("   = in function `broken`, called at c.rhai:4:6\n"),
        "{}",
        o.stderr
    );
    let o = reverso(d.path(), &["check", "c.rhai"]);
    assert_eq!(o.code, 0);
    write(d.path(), "m.rhai", "import \"reverso/nope\" as x;\n");
    let o = reverso(d.path(), &["run", "m.rhai"]);
    assert!(
        o.stderr.starts_with(
            "error: import: no standard module `reverso/nope`; available: reverso/checks"
        ),
        "{}",
        o.stderr
    );
}

#[test]
fn info_and_convert_both_ways() {
    let d = tempfile::tempdir().unwrap();
    write(
        d.path(),
        "a.csv",
        "# fs: 8\ntime,left,right\ns,mm,N\n0,1,-1\n0.125,2,-2\n0.25,3,-3\n0.375,4,-4\n",
    );
    let o = reverso(d.path(), &["info", "a.csv"]);
    assert_eq!(o.code, 0, "{}", o.stderr);
    for needle in [
        "format    CSV",
        "fs        8 Hz",
        "samples   4 per channel",
        "duration  0.5 s",
        "channels  2",
        "    1  left   mm  ",
        "    2  right  N   ",
        "2.500",
    ] {
        assert!(o.stdout.contains(needle), "`{needle}` in\n{}", o.stdout);
    }
    // a name longer than any column (it panicked the column formatting at 65536 characters)
    // is cut, not a crash
    let long = "x".repeat(70_000);
    write(
        d.path(),
        "long.csv",
        &format!("# fs: 8\ntime,{long}\n0,1\n0.125,2\n"),
    );
    let o = reverso(d.path(), &["info", "long.csv"]);
    assert_eq!(o.code, 0, "{}", o.stderr);
    assert!(
        o.stdout.contains(&format!("    1  {}…", "x".repeat(31))),
        "{}",
        &o.stdout[..400]
    );
    let o = reverso(d.path(), &["convert", "a.csv", "a.wav"]);
    assert_eq!(o.code, 0, "{}", o.stderr);
    let o = reverso(d.path(), &["convert", "a.wav", "b.csv"]);
    assert_eq!(o.code, 0, "{}", o.stderr);
    let b = reverso::io::read(&d.path().join("b.csv")).unwrap();
    assert_eq!(b.channel(1), &[-1.0, -2.0, -3.0, -4.0]);
    assert_eq!(b.fs(), 8.0);
    // never over an existing file
    let o = reverso(d.path(), &["convert", "a.csv", "b.csv"]);
    assert_eq!(o.code, 1);
    assert_eq!(
        o.stderr,
        "error: CSV file `b.csv`: already exists; recorded data is never overwritten — choose a new name\n"
    );
    // what the target cannot hold is said, once per kind of loss
    let o = reverso(d.path(), &["convert", "a.csv", "c.wav"]);
    assert_eq!(o.code, 0, "{}", o.stderr);
    assert!(
        o.stderr.contains(
            "warning: WAV holds no channel names or units: the channel names (`left`, `right`) \
             and the units (`mm`, `N`) are not kept"
        ) && o.stderr.contains("rounded to 32-bit floats"),
        "{}",
        o.stderr
    );
    let o = reverso(d.path(), &["convert", "a.csv", "c.rsp"]);
    assert!(
        o.stderr.contains("int16") && o.stderr.contains("--float"),
        "{}",
        o.stderr
    );
    let o = reverso(d.path(), &["convert", "c.rsp", "c.csv"]);
    assert!(
        o.stderr.contains("the RPC III header's ") && o.stderr.contains("TIME_TYPE"),
        "{}",
        o.stderr
    );
    // --float keeps 32-bit floats; --bits/--full-scale write integer WAV; --fs times a bare CSV
    let o = reverso(d.path(), &["convert", "a.csv", "f.drv", "--float"]);
    assert_eq!(o.code, 0, "{}", o.stderr);
    let f = reverso::io::read(&d.path().join("f.drv")).unwrap();
    assert_eq!(f.channel(1), &[-1.0, -2.0, -3.0, -4.0]);
    assert!(f
        .meta()
        .iter()
        .any(|(k, v)| k == "DATA_TYPE" && v == "FLOATING_POINT"));
    let o = reverso(
        d.path(),
        &[
            "convert",
            "a.csv",
            "i.wav",
            "--bits",
            "16",
            "--full-scale",
            "8",
        ],
    );
    assert_eq!(o.code, 0, "{}", o.stderr);
    let o = reverso(
        d.path(),
        &["convert", "i.wav", "i.csv", "--full-scale", "8"],
    );
    assert_eq!(o.code, 0, "{}", o.stderr);
    let i = reverso::io::read(&d.path().join("i.csv")).unwrap();
    assert!(
        (i.channel(0)[3] - 4.0).abs() < 8.0 / 32768.0,
        "{:?}",
        i.channel(0)
    );
    write(d.path(), "bare.csv", "x,y\n1,2\n3,4\n");
    let o = reverso(
        d.path(),
        &["convert", "bare.csv", "bare.rsp", "--fs", "100"],
    );
    assert_eq!(o.code, 0, "{}", o.stderr);
    assert_eq!(
        reverso::io::read(&d.path().join("bare.rsp")).unwrap().fs(),
        100.0
    );
    // options that do not apply, and unknown extensions, are refused before anything is read
    for (args, want) in [
        (
            &["a.csv", "g.csv", "--float"][..],
            "--float is for RPC III output",
        ),
        (
            &["a.csv", "g.rsp", "--bits", "16"][..],
            "--bits is for WAV output",
        ),
        (
            &["a.wav", "g.csv", "--fs", "10"][..],
            "--fs is for a CSV input",
        ),
        (&["a.csv", "g.xyz"][..], "unknown file extension `.xyz`"),
    ] {
        let mut a = vec!["convert"];
        a.extend_from_slice(args);
        let o = reverso(d.path(), &a);
        assert_ne!(o.code, 0);
        assert!(o.stderr.contains(want), "{args:?}: {}", o.stderr);
    }
}

/// TDMS and MDF4 inputs: `info` lists a group's channels or, without `--group`, says which
/// groups there are; `convert` picks a group and channels, writes UFF as binary 58b on request
/// and says what it could not keep; options for other formats and TDMS/MDF4 outputs are refused.
#[test]
fn tdms_and_mdf4_files_are_described_and_converted() {
    let fixtures = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures");
    let d = tempfile::tempdir().unwrap();
    let tdms = fixtures.join("tdms/road.tdms");
    let mdf = fixtures.join("mdf/road.mf4");
    let (tdms, mdf) = (tdms.to_str().unwrap(), mdf.to_str().unwrap());
    // without --group: every group listed, the first with data shown
    let o = reverso(d.path(), &["info", tdms]);
    assert_eq!(o.code, 0, "{}", o.stderr);
    for needle in [
        "groups    2 in the file; shown: 0 `Road` (--group NAME or number for another)",
        "  0 `Road` (3 numeric channels, 100 samples at 256 Hz)",
        "  1 `Rig` (1 numeric channel, 40 samples at 100 Hz)",
        "channels  3",
    ] {
        assert!(o.stdout.contains(needle), "`{needle}` in\n{}", o.stdout);
    }
    let o = reverso(d.path(), &["info", tdms, "--group", "Road", "-v"]);
    assert_eq!(o.code, 0, "{}", o.stderr);
    for needle in [
        "format    TDMS",
        "fs        256 Hz",
        "wheel_fl acc",
        "ustrain",
        "road load",
    ] {
        assert!(o.stdout.contains(needle), "`{needle}` in\n{}", o.stdout);
    }
    let o = reverso(
        d.path(),
        &["info", mdf, "--group", "1", "--channels", "valve,oil temp"],
    );
    assert_eq!(o.code, 0, "{}", o.stderr);
    assert!(
        o.stdout.contains("format    MDF4") && o.stdout.contains("channels  2"),
        "{}",
        o.stdout
    );
    let o = reverso(
        d.path(),
        &["convert", mdf, "road.uff", "--group", "Road", "--binary"],
    );
    assert_eq!(o.code, 0, "{}", o.stderr);
    assert!(
        o.stderr.contains("the MDF4 file's") && o.stderr.contains("not kept in UFF 58"),
        "{}",
        o.stderr
    );
    let back = reverso::io::read(&d.path().join("road.uff")).unwrap();
    let (orig, _) = reverso::io::read_path(
        Path::new(mdf),
        &reverso::io::ReadOptions {
            group: Some("Road".into()),
            ..Default::default()
        },
    )
    .unwrap();
    // binary 58b: the samples bit for bit
    assert_eq!(back.data(), orig.data());
    assert_eq!(back.names(), orig.names());
    let o = reverso(
        d.path(),
        &[
            "convert",
            tdms,
            "strain.mat",
            "--group",
            "Road",
            "--channels",
            "strain",
        ],
    );
    assert_eq!(o.code, 0, "{}", o.stderr);
    assert_eq!(
        reverso::io::read(&d.path().join("strain.mat"))
            .unwrap()
            .names(),
        ["strain"]
    );
    // a file of int8 samples takes 8 × its size as doubles: checked before they are allocated
    let n = 1_500_000usize;
    let mut meta = Vec::new();
    meta.extend_from_slice(&1u32.to_le_bytes());
    let path = b"/'G'/'x'";
    meta.extend_from_slice(&(path.len() as u32).to_le_bytes());
    meta.extend_from_slice(path);
    // raw data index: 20 bytes, int8 (1), dimension 1, n values
    for v in [20u32, 1, 1] {
        meta.extend_from_slice(&v.to_le_bytes());
    }
    meta.extend_from_slice(&(n as u64).to_le_bytes());
    meta.extend_from_slice(&1u32.to_le_bytes());
    meta.extend_from_slice(&12u32.to_le_bytes());
    meta.extend_from_slice(b"wf_increment");
    meta.extend_from_slice(&10u32.to_le_bytes());
    meta.extend_from_slice(&0.001f64.to_le_bytes());
    let mut f = b"TDSm".to_vec();
    for v in [0b1110u32, 4713] {
        f.extend_from_slice(&v.to_le_bytes());
    }
    f.extend_from_slice(&((meta.len() + n) as u64).to_le_bytes());
    f.extend_from_slice(&(meta.len() as u64).to_le_bytes());
    f.extend_from_slice(&meta);
    f.extend((0..n).map(|k| (k % 100) as u8));
    std::fs::write(d.path().join("i8.tdms"), &f).unwrap();
    let o = reverso(d.path(), &["--max-memory", "4M", "info", "i8.tdms"]);
    assert_eq!(o.code, 1, "{}", o.stdout);
    assert!(
        o.stderr
            .contains("decoding this file's samples needs 12.9 MiB")
            && o.stderr.contains("--channels"),
        "{}",
        o.stderr
    );
    let o = reverso(d.path(), &["info", "i8.tdms"]);
    assert!(
        o.stdout.contains("samples   1500000 per channel"),
        "{}",
        o.stdout
    );
    for (args, want) in [
        (&[tdms, "x.csv"][..], "2 groups with data"),
        (
            &[mdf, "x.tdms", "--group", "0"][..],
            "Reverso reads TDMS files but does not write them",
        ),
        (
            &["strain.mat", "x.csv", "--group", "Road"][..],
            "--group names the group of a TDMS input",
        ),
        (
            &[mdf, "x.csv", "--group", "0", "--binary"][..],
            "--binary is for UFF output",
        ),
        (
            &["road.uff", "x.csv", "--fs", "100"][..],
            "--fs is for a CSV input",
        ),
    ] {
        let mut a = vec!["convert"];
        a.extend_from_slice(args);
        let o = reverso(d.path(), &a);
        assert_ne!(o.code, 0, "{args:?}");
        assert!(o.stderr.contains(want), "{args:?}: {}", o.stderr);
    }
}

#[test]
fn demo_writes_a_run_folder_with_plots() {
    let d = tempfile::tempdir().unwrap();
    let o = reverso(d.path(), &["demo", "--out", "demo_runs"]);
    assert_eq!(o.code, 0, "{}{}", o.stdout, o.stderr);
    let run = run_folder(&o, d.path());
    assert!(run.starts_with(d.path().canonicalize().unwrap().join("demo_runs")));
    assert!(run.join("run.json").is_file());
    // the standard campaign's report: pictures and report.md linking them
    let report = run.join("report");
    let md = std::fs::read_to_string(report.join("report.md")).unwrap();
    assert!(md.contains("η per channel per iteration") && md.contains("](convergence.png)"));
    assert!(o.stdout.contains("accepted") && o.stdout.contains("thesis, linear"));
    // one line per iteration as it is played, η at three significant digits, before the summary
    let first = o
        .stdout
        .find("iterate: iteration 0 (the linear solution): η [")
        .unwrap_or_else(|| panic!("{}", o.stdout));
    let second = o.stdout.find("iterate: iteration 1: η [").unwrap();
    let summary = o.stdout.find("\naccepted").unwrap();
    assert!(first < second && second < summary, "{}", o.stdout);
    let line = o.stdout[second..].lines().next().unwrap();
    assert!(line.contains(", gain [1.00, 1.00, 1.00]"), "{line}");
    for v in line
        .split('[')
        .nth(1)
        .unwrap()
        .split(']')
        .next()
        .unwrap()
        .split(", ")
    {
        assert!(v.len() <= 5 && v.parse::<f64>().is_ok(), "{line}");
    }
    // piped: no progress bar, no carriage return or terminal escape anywhere
    assert!(
        !o.stdout.contains('\r') && !o.stderr.contains('\r') && !o.stderr.contains('\x1b'),
        "{:?}",
        o.stderr
    );
    // stderr is no terminal here, so progress went to output.log only, as timestamped lines
    let log = std::fs::read_to_string(run.join("output.log")).unwrap();
    let scan: Vec<&str> = log
        .lines()
        .filter(|l| l.contains("] ident::scan: "))
        .collect();
    assert!(
        scan.first()
            .is_some_and(|l| l.starts_with("[20") && l.ends_with("(0 %)"))
            && scan.last().is_some_and(|l| l.ends_with("(100 %)")),
        "{log}"
    );
    assert!(log.lines().any(|l| l.contains("] iterate: ")), "{log}");
    let pngs: Vec<PathBuf> = std::fs::read_dir(&report)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "png"))
        .collect();
    // every picture of the standard report (overlay, zoom, convergence, PSD, poles, model fit,
    // damage, final drive, identification drives and responses), each linked from report.md
    assert_eq!(pngs.len(), 10, "{pngs:?}");
    // the drive against the iteration's limits (peak 20 mm, rate 2000 mm/s in the demo)
    assert!(
        md.contains("| wishbone_left | ") && md.contains(" 20.0 mm (") && md.contains("% used)"),
        "{md}"
    );
    for p in &pngs {
        let name = p.file_name().unwrap().to_str().unwrap();
        assert!(
            md.contains(&format!("]({name})")),
            "report.md does not link {name}"
        );
    }
    for p in pngs {
        // it decodes, is a readable size, and is no blank page: the share of pixels that are
        // not white paper (text, axes, curves) is well above what a frame alone would give
        let dec = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(&p).unwrap()));
        let mut r = dec.read_info().unwrap();
        let mut buf = vec![0; r.output_buffer_size()];
        let info = r.next_frame(&mut buf).unwrap();
        assert!(info.width >= 1200 && info.height >= 800, "{}", p.display());
        let px = info.color_type.samples();
        let inked = buf[..info.buffer_size()]
            .chunks(px)
            .filter(|c| c.iter().take(3).any(|&v| v < 200))
            .count();
        let share = inked as f64 / (info.width * info.height) as f64;
        assert!(
            share > 0.02,
            "{} looks blank: {share:.4} inked",
            p.display()
        );
    }
}

#[test]
fn an_unaccepted_campaign_fails_unless_asked_not_to_and_settings_maps_merge() {
    let d = tempfile::tempdir().unwrap();
    let body = |extra: &str| {
        format!(
            r#"import "reverso/campaign" as campaign;
let bench = rig::suspension3();
let road = excite::random(#{{channels: 3, fs: 64, duration: 16, band: [0.5, 12], rms: 1.5, fade: 1, seed: 7}});
let r = campaign::run(bench, bench.play(road), #{{duration: 16, orders: [2], report: "",
                      iteration: #{{max_iter: 1, target: 0.01}}{extra}}});
print(`accepted: ${{r.accepted}}`);
"#
        )
    };
    write(d.path(), "strict.rhai", &body(""));
    let o = reverso(d.path(), &["run", "strict.rhai"]);
    assert_ne!(o.code, 0, "{}", o.stdout);
    let all = format!("{}{}", o.stdout, o.stderr);
    assert!(
        all.contains("is NOT accepted: strain_left: η ")
            && all.contains("% > 0.01 %")
            && all.contains("require_acceptance: false"),
        "{all}"
    );
    write(
        d.path(),
        "lenient.rhai",
        &body(", require_acceptance: false"),
    );
    let o = reverso(d.path(), &["run", "lenient.rhai"]);
    assert_eq!(o.code, 0, "{}{}", o.stdout, o.stderr);
    assert!(o.stdout.contains("accepted: false"), "{}", o.stdout);
    // `iteration: #{max_iter: 1}` is merged into the campaign's defaults: its target stays the
    // campaign's 3 % (replacing the map gave iterate's own 1 %)
    let merged = body("").replace("max_iter: 1, target: 0.01", "max_iter: 1");
    write(
        d.path(),
        "merged.rhai",
        &merged.replace("report: \"\"", "report: \"\", require_acceptance: false"),
    );
    let o = reverso(d.path(), &["run", "merged.rhai"]);
    assert_eq!(o.code, 0, "{}{}", o.stdout, o.stderr);
    assert!(
        o.stdout.contains("above the target 3 %") && !o.stdout.contains("iteration 2:"),
        "{}",
        o.stdout
    );
}

#[test]
fn named_policies_take_options_and_the_report_shows_the_model_the_inverse_used() {
    let d = tempfile::tempdir().unwrap();
    let body = |inversion: &str| {
        format!(
            r#"import "reverso/campaign" as campaign;
let bench = rig::suspension3().with_limits(#{{drive: #{{peak: 9.0}}}});
let road = excite::random(#{{channels: 3, fs: 64, duration: 16, band: [0.5, 12], rms: 1.0, fade: 1, seed: 7}});
let r = campaign::run(bench, bench.play(road), #{{duration: 32, orders: [4], inversion: {inversion},
                      iteration: #{{max_iter: 1}}, require_acceptance: false}});
for l in r.summary {{ print(l); }}
print(`model: ${{type_of(r.model)}}`);
"#
        )
    };
    write(
        d.path(),
        "fd.rhai",
        &body(r#"#{policy: "frequency_domain", nfft: 256, min_coherence: 0.7}"#),
    );
    let o = reverso(d.path(), &["run", "fd.rhai"]);
    assert_eq!(o.code, 0, "{}{}", o.stdout, o.stderr);
    // the options reached invert::frf, and no model was identified for the FRF inverse
    assert!(
        o.stdout.contains("FRF inverse (H1, nfft 256"),
        "{}",
        o.stdout
    );
    assert!(
        o.stdout
            .contains("model: none (the frequency-domain inverse uses the FRF")
            && o.stdout.contains("model: ()"),
        "{}",
        o.stdout
    );
    let report = run_folder(&o, d.path()).join("report");
    let md = std::fs::read_to_string(report.join("report.md")).unwrap();
    // the FRF and coherence are shown; no poles or model of a model the inverse never used
    assert!(report.join("frf.png").is_file() && md.contains("](frf.png)"));
    assert!(
        !report.join("poles.png").exists() && !md.contains("\n## Model\n"),
        "{md}"
    );
    // the rig's drive limits are tabulated against the final drive
    assert!(md.contains(" 9.00 mm (") && md.contains("% used)"), "{md}");
    // norm_optimal reports the normal model it re-identified, not the reversed-inverse one
    write(d.path(), "no.rhai", &body(r#""norm_optimal""#));
    let o = reverso(d.path(), &["run", "no.rhai"]);
    assert_eq!(o.code, 0, "{}{}", o.stdout, o.stderr);
    assert!(
        o.stdout.contains("model: Model(normal ARX:") && o.stdout.contains("model: Model"),
        "{}",
        o.stdout
    );
    // a misspelt policy is refused before the first play, with the nearest name
    write(d.path(), "typo.rhai", &body(r#""frequency_domian""#));
    let o = reverso(d.path(), &["run", "typo.rhai"]);
    assert_ne!(o.code, 0);
    assert!(
        o.stderr.contains(
            "no inversion policy \"frequency_domian\" (did you mean \"frequency_domain\"?)"
        ) && o.stderr.contains("(nothing was played)"),
        "{}",
        o.stderr
    );
}

#[test]
fn misspelt_names_are_found_before_anything_runs_with_the_nearest_name() {
    let d = tempfile::tempdir().unwrap();
    write(
        d.path(),
        "typo.rhai",
        r#"import "reverso/campaign" as campaign;
let bench = rig::suspension3();
let y = bench.play(zeros(64, 3, 64));
let u = excite::randm(#{fs: 100, duration: 2});
campaign::runn(bench, y, #{});
fn helper(a) { a.max_abss() }
let f = |x| x + 1;
print(f(1));
"#,
    );
    for cmd in ["check", "run"] {
        let o = reverso(d.path(), &[cmd, "typo.rhai"]);
        assert_eq!(o.code, 100, "{cmd}: {}{}", o.stdout, o.stderr);
        for (want, at) in [
            (
                "unknown function `excite::randm` (did you mean `excite::random`?)",
                "typo.rhai:4:17",
            ),
            (
                "unknown function `campaign::runn` (did you mean `campaign::run`?)",
                "typo.rhai:5:11",
            ),
            (
                "unknown method `.max_abss(..)` (did you mean `max_abs`?)",
                "typo.rhai:6:18",
            ),
        ] {
            assert!(
                o.stderr.contains(want) && o.stderr.contains(&format!("--> {at}\n")),
                "{cmd}: {want} at {at}:\n{}",
                o.stderr
            );
        }
        // a closure called through its variable is no unknown function
        assert!(!o.stderr.contains("`f`"), "{}", o.stderr);
    }
    // run: nothing was played, so the rig's first play never happened
    let o = reverso(d.path(), &["run", "typo.rhai"]);
    assert!(o.stderr.contains("nothing was run"), "{}", o.stderr);
    let run = run_folder(&o, d.path());
    assert!(!run.join("plays").exists(), "a play was made");
    // an error inside the campaign's own closure, called by the stdlib, is shown at the
    // campaign's line, not at a line of stdlib/campaign.rhai
    write(
        d.path(),
        "closure.rhai",
        r#"import "reverso/campaign" as campaign;
let bench = rig::suspension3();
let y = bench.play(excite::random(#{channels: 3, fs: 64, duration: 8, seed: 1}));
let r = campaign::run(bench, y, #{duration: 8, report: "",
    identify: |u, y, s| {
        let m = ident::arx(u, y, #{order: 4, kind: "normal"});
        m.order_of_nothing
    }});
"#,
    );
    let o = reverso(d.path(), &["run", "closure.rhai"]);
    assert!(
        o.stderr.contains("  --> closure.rhai:7:11\n")
            && o.stderr.contains(" 7 |         m.order_of_nothing\n")
            && o.stderr
                .contains("in a closure of closure.rhai, called at stdlib/campaign.rhai:"),
        "{}",
        o.stderr
    );
    // at run time, a known name with the wrong arguments shows how it is called
    write(
        d.path(),
        "args.rhai",
        "let u = zeros(10, 1, 20);
let v = u.slice(\"a\");
",
    );
    let o = reverso(d.path(), &["run", "args.rhai"]);
    assert!(
        o.stderr
            .contains("it is called as `sig.slice(t0, t1) -> Signals`")
            && o.stderr.contains("--> args.rhai:2:11"),
        "{}",
        o.stderr
    );
}

#[test]
fn hostile_inputs_are_refused_early_with_the_reason() {
    let d = tempfile::tempdir().unwrap();
    // a FIFO named like data would block a read forever: refused at once
    #[cfg(unix)]
    {
        let fifo = d.path().join("p.csv");
        let ok = std::process::Command::new("mkfifo")
            .arg(&fifo)
            .status()
            .is_ok_and(|s| s.success());
        if ok {
            let o = reverso(d.path(), &["info", "p.csv"]);
            assert_eq!(o.code, 1, "{}", o.stderr);
            assert!(
                o.stderr.contains("is not a regular file but a FIFO"),
                "{}",
                o.stderr
            );
        }
    }
    // sampling frequencies no acquisition gives are a misread header, not data
    for (name, text) in [
        ("huge.csv", "# fs: 1e308\nx\n1\n2\n"),
        ("tiny.csv", "time,x\n0,1\n1e-300,2\n"),
    ] {
        write(d.path(), name, text);
        let o = reverso(d.path(), &["info", name]);
        assert_eq!(o.code, 1, "{}", o.stderr);
        assert!(
            o.stderr.contains("outside 0.001 Hz … 1.00e7 Hz"),
            "{name}: {}",
            o.stderr
        );
    }
    // `;`-separated with decimal commas reads as the two channels it holds
    write(d.path(), "semi.csv", "# fs: 2\nleft;right\n1,5;2\n3;4\n");
    let o = reverso(d.path(), &["info", "semi.csv"]);
    assert!(o.stdout.contains("channels  2"), "{}{}", o.stdout, o.stderr);
    // --set refuses NaN and infinities before anything runs
    write(d.path(), "p.rhai", "print(params.x);\n");
    for v in ["nan", "inf", "-inf"] {
        let o = reverso(d.path(), &["run", "p.rhai", "--set", &format!("x={v}")]);
        assert_eq!(o.code, 2, "{}", o.stderr);
        assert!(
            o.stderr.contains("is no value a campaign can use"),
            "{}",
            o.stderr
        );
    }
    // a NaN is called NaN
    write(
        d.path(),
        "nan.rhai",
        "let r = rig::suspension3().with_limits(#{drive: #{peak: 0.0 / 0.0}});\n",
    );
    let o = reverso(d.path(), &["run", "nan.rhai"]);
    assert!(
        o.stderr.contains("is NaN") && !o.stderr.contains("not a number"),
        "{}",
        o.stderr
    );
}

#[test]
fn allocations_over_the_memory_budget_are_errors_not_aborts() {
    let d = tempfile::tempdir().unwrap();
    for (name, text, want) in [
        (
            "z.rhai",
            "let z = zeros(1000, 1, 1e10);\n",
            "zeros: the signals need 74.5 GiB of memory, more than the memory budget of 1.00 GiB",
        ),
        (
            "e.rhai",
            "let u = excite::random(#{channels: 4096, fs: 1000, duration: 1000, seed: 1});\n",
            "the excitation needs 30.6 GiB",
        ),
        (
            "m.rhai",
            "let m = excite::multisine(#{channels: 4096, fs: 1000, period: 100, periods: 10, \
             band: [1, 50], rms: 1, seed: 2});\n",
            "the excitation needs 33.6 GiB",
        ),
        (
            "r.rhai",
            "let u = zeros(1, 1, 1000).resample(1e9);\n",
            "the resampled signals need 7.28 TiB",
        ),
        (
            "c.rhai",
            "let u = zeros(1000, 64, 100000);\nlet s = u.csd(u, #{nfft: 100000});\n",
            "csd: the spectra need 6.29 GiB",
        ),
        (
            "f.rhai",
            "let u = zeros(1000, 64, 100000);\nlet inv = invert::frf(u, u, #{nfft: 100000});\n",
            "invert::frf: the spectra need 39.9 GiB",
        ),
    ] {
        write(d.path(), name, text);
        let o = reverso(d.path(), &["--max-memory", "1G", "run", name]);
        assert_eq!(o.code, 100, "{name}: {}", o.stderr);
        assert!(
            o.stderr.contains(want) && o.stderr.contains("(--max-memory;"),
            "{name}: {}",
            o.stderr
        );
    }
    // a sparse 10 GiB file: refused from its size, before anything is allocated or read
    let f = std::fs::File::create(d.path().join("big.rsp")).unwrap();
    f.set_len(10 << 30).unwrap();
    let t0 = std::time::Instant::now();
    let o = reverso(d.path(), &["info", "big.rsp", "--max-memory", "1G"]);
    assert_eq!(o.code, 1, "{}", o.stderr);
    assert!(
        o.stderr
            .contains("reading this file needs 40.0 GiB of memory")
            && o.stderr.contains("it holds 10.0 GiB"),
        "{}",
        o.stderr
    );
    assert!(t0.elapsed().as_secs_f64() < 5.0);
    // the budget a run had is in run.json; a size that is no size is a usage error
    write(d.path(), "ok.rhai", "let z = zeros(10, 1, 10);\n");
    let o = reverso(d.path(), &["run", "ok.rhai", "--max-memory", "2G"]);
    assert_eq!(o.code, 0, "{}", o.stderr);
    let json = std::fs::read_to_string(run_folder(&o, d.path()).join("run.json")).unwrap();
    assert!(json.contains("\"max_memory\": 2147483648"), "{json}");
    let o = reverso(d.path(), &["run", "ok.rhai", "--max-memory", "lots"]);
    assert_eq!(o.code, 2);
    assert!(
        o.stderr.contains("is not a size; give e.g. 512M"),
        "{}",
        o.stderr
    );
}

#[test]
fn a_run_stops_at_its_wall_clock_limit_and_says_so() {
    let d = tempfile::tempdir().unwrap();
    // native calls in a loop, and a loop of script code alone
    write(
        d.path(),
        "calls.rhai",
        "let z = zeros(100, 1, 10);\nloop { z = z + 1.0; }\n",
    );
    write(d.path(), "spin.rhai", "let i = 0;\nloop { i += 1; }\n");
    for name in ["calls.rhai", "spin.rhai"] {
        let t0 = std::time::Instant::now();
        let o = reverso(
            d.path(),
            &["run", name, "--max-seconds", "0.5", "--max-operations", "0"],
        );
        assert_eq!(o.code, 100, "{name}: {}", o.stderr);
        assert!(
            o.stderr
                .contains("more than its limit of 0.500 s (--max-seconds)")
                && o.stderr.contains("reverso resume"),
            "{name}: {}",
            o.stderr
        );
        assert!(t0.elapsed().as_secs_f64() < 10.0);
        let json = std::fs::read_to_string(run_folder(&o, d.path()).join("run.json")).unwrap();
        assert!(json.contains("\"max_seconds\": 0.5"), "{json}");
    }
    let o = reverso(d.path(), &["run", "spin.rhai", "--max-seconds", "-1"]);
    assert_eq!(o.code, 2);
}

#[test]
fn a_panic_is_reported_as_an_internal_error_with_exit_code_3() {
    let d = tempfile::tempdir().unwrap();
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_reverso"))
        .args(["api"])
        .current_dir(d.path())
        .env("REVERSO_PANIC_FOR_TESTS", "1")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(3), "{stderr}");
    assert!(
        stderr.starts_with("internal error: REVERSO_PANIC_FOR_TESTS is set at src/main.rs:")
            && stderr.contains("this is a bug in reverso")
            && !stderr.contains("thread 'main' panicked"),
        "{stderr}"
    );
}

#[test]
fn api_lists_every_name_with_signature_and_summary() {
    let d = tempfile::tempdir().unwrap();
    let o = reverso(d.path(), &["api"]);
    assert_eq!(o.code, 0);
    for needle in [
        "io::read(path: string",
        "io::write(sig: Signals",
        "sig.slice(t0, t1) -> Signals",
        "sig.fs -> float",
        "excite::random(#{",
        "rig::linear(model: Model) -> Rig",
        "assert(condition: bool",
        "Multichannel signals from one array of samples per channel, sampled at `fs` Hz",
    ] {
        assert!(
            o.stdout.contains(needle),
            "`{needle}` missing from `reverso api`"
        );
    }
    // every one-line summary is a whole sentence: none is cut inside a parenthesis ("The
    // drive iteration (sec")
    for l in o.stdout.lines().filter(|l| l.starts_with("           ")) {
        let open = l.matches('(').count();
        let close = l.matches(')').count();
        assert_eq!(open, close, "a summary cut short: {l}");
    }
    let o = reverso(d.path(), &["api", "--json"]);
    let v: serde_json::Value = serde_json::from_str(&o.stdout).unwrap();
    assert!(v.as_array().unwrap().len() >= 40);
}

#[test]
fn inversion_errors_say_what_and_where() {
    let d = tempfile::tempdir().unwrap();
    // sec. 7.2: the forward inverse is unstable and is refused when applied
    write(
        d.path(),
        "c.rhai",
        "let m = ss([[0.5, 1.0], [-0.2, 0.0]], [[0.0], [0.36]], [[1.0, 0.0]], [[0.2]], 100);\n\
         let inv = invert::forward(m);\n\
         let d = inv.apply(zeros(100, 1, 10));\n",
    );
    let o = reverso(d.path(), &["run", "c.rhai"]);
    assert_eq!(o.code, 100);
    let first = o.stderr.lines().next().unwrap();
    assert_eq!(
        first,
        "error: inv.apply: the forward inverse (eq. 5.22–5.23), relative order m = 0 is unstable \
         (largest |pole| = 1.4142); its drives would diverge. Choose a stable formulation \
         (invert::auto tries them all)"
    );
    assert!(o.stderr.contains("  --> c.rhai:3:13\n"), "{}", o.stderr);
    // wrong channel count
    write(
        d.path(),
        "w.rhai",
        "let inv = invert::auto(ss([[0.5]], [[1.0]], [[1.0]], [[1.0]], 10));\n\
         inv.apply(zeros(10, 2, 5));\n",
    );
    let o = reverso(d.path(), &["run", "w.rhai"]);
    assert_eq!(o.code, 100);
    assert!(
        o.stderr.starts_with(
            "error: inv.apply: the inverse reads 1 response (y1) but the desired signals have 2 \
             channels; select the responses the model was identified on, in its order"
        ),
        "{}",
        o.stderr
    );
    // a bad option names the valid ones
    write(
        d.path(),
        "o.rhai",
        "invert::reversed(ss([[0.5]], [[1.0]], [[1.0]], [[1.0]], 10), #{from: \"arx\"});\n",
    );
    let o = reverso(d.path(), &["run", "o.rhai"]);
    assert!(o.stderr.contains("unknown option `from`"), "{}", o.stderr);
    assert!(o.stderr.contains("form"), "{}", o.stderr);
}

#[test]
fn usage_errors_exit_2() {
    let d = tempfile::tempdir().unwrap();
    let o = reverso(d.path(), &["frobnicate"]);
    assert_eq!(o.code, 2);
    let o = reverso(d.path(), &["run", "x.rhai", "--set", "novalue"]);
    assert_eq!(o.code, 2);
}

#[test]
fn readme_first_campaign_runs() {
    let readme =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/README.md")).unwrap();
    let start = readme.find("```rhai\n").expect("a rhai block in README") + 8;
    let len = readme[start..].find("```").unwrap();
    let example = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/examples/first_campaign.rhai"
    ))
    .unwrap();
    assert_eq!(
        &readme[start..start + len],
        example,
        "README and examples/ agree"
    );
    let d = tempfile::tempdir().unwrap();
    write(d.path(), "first_campaign.rhai", &example);
    let o = reverso(
        d.path(),
        &["run", "first_campaign.rhai", "--set", "gain=0.5"],
    );
    assert_eq!(o.code, 0, "{}{}", o.stdout, o.stderr);
    let run = run_folder(&o, d.path());
    assert!(run.join("response.png").is_file() && run.join("response.csv").is_file());
}

/// Every rhai block of the README is an example file (in order: first_campaign, standard_campaign,
/// road_editing, schedule, inversion, optimal_ilc) that runs and passes.
#[test]
fn readme_examples_are_the_example_files_and_run() {
    let readme =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/README.md")).unwrap();
    let blocks: Vec<&str> = readme
        .split("```rhai\n")
        .skip(1)
        .map(|b| &b[..b.find("```").unwrap()])
        .collect();
    let files = [
        "first_campaign.rhai",
        "standard_campaign.rhai",
        "road_editing.rhai",
        "schedule.rhai",
        "inversion.rhai",
        "optimal_ilc.rhai",
    ];
    assert_eq!(
        blocks.len(),
        files.len(),
        "one example file per README rhai block"
    );
    let d = tempfile::tempdir().unwrap();
    for (block, file) in blocks.iter().zip(files) {
        let path = format!("{}/examples/{file}", env!("CARGO_MANIFEST_DIR"));
        let example = std::fs::read_to_string(path).unwrap();
        assert_eq!(*block, example, "README and examples/{file} agree");
        write(d.path(), file, &example);
        let o = reverso(d.path(), &["run", file]);
        assert_eq!(o.code, 0, "{file}: {}{}", o.stdout, o.stderr);
    }
}

#[test]
fn rpc_files_convert_both_ways_and_show_their_header() {
    let d = tempfile::tempdir().unwrap();
    let mut csv = String::from("# fs: 64\ntime,front,rear\ns,kN,kN\n");
    for i in 0..3000 {
        let t = i as f64 / 64.0;
        csv.push_str(&format!(
            "{t},{},{}\n",
            (t * 3.0).sin(),
            0.5 * (t * 7.0).cos()
        ));
    }
    write(d.path(), "road.csv", &csv);
    let o = reverso(d.path(), &["convert", "road.csv", "road.rsp"]);
    assert_eq!(o.code, 0, "{}", o.stderr);
    let o = reverso(d.path(), &["info", "--verbose", "road.rsp"]);
    assert_eq!(o.code, 0, "{}", o.stderr);
    for needle in [
        "format    RPC III",
        "fs        64 Hz",
        "samples   3000 per channel",
        "front",
        "kN",
    ] {
        assert!(o.stdout.contains(needle), "`{needle}` in\n{}", o.stdout);
    }
    let records: Vec<Vec<&str>> = o
        .stdout
        .lines()
        .map(|l| l.split_whitespace().collect())
        .collect();
    for rec in [
        ["FORMAT", "BINARY_IEEE_LITTLE_END"],
        ["TIME_TYPE", "RESPONSE"],
        ["DESC.CHAN_2", "rear"],
        ["UNITS.CHAN_1", "kN"],
    ] {
        assert!(
            records.iter().any(|r| r[..] == rec[..]),
            "{rec:?} in\n{}",
            o.stdout
        );
    }
    let o = reverso(d.path(), &["convert", "road.rsp", "back.csv"]);
    assert_eq!(o.code, 0, "{}", o.stderr);
    let a = reverso::io::read(&d.path().join("road.csv")).unwrap();
    let b = reverso::io::read(&d.path().join("back.csv")).unwrap();
    let steps = reverso::io::rpc::quantisation_steps(&a, 32752);
    for (c, step) in steps.iter().enumerate() {
        for (x, y) in a.channel(c).iter().zip(b.channel(c)) {
            assert!((x - y).abs() <= step / 2.0 * (1.0 + 1e-12));
        }
    }
    assert_eq!(b.names(), a.names());
    // an option of another format is refused, naming both
    write(
        d.path(),
        "c.rhai",
        "io::write(zeros(10, 1, 10), \"x.drv\", #{bits: 16});\n",
    );
    let o = reverso(d.path(), &["run", "c.rhai"]);
    assert_eq!(
        o.stderr.lines().next().unwrap(),
        "error: io::write: option `bits` applies to WAV files, not to RPC III files like `x.drv`"
    );
}

#[test]
fn progress_bars_stay_off_a_stderr_that_is_not_a_terminal() {
    let d = tempfile::tempdir().unwrap();
    write(
        d.path(),
        "it.rhai",
        r#"let m = ss([[0.5]], [[1.0]], [[1.0]], [[2.0]], 100);
let u = excite::random(#{fs: 100, duration: 10, fade: 1, seed: 1});
let h = iterate(rig::linear(m), invert::forward(m), m.simulate(u), #{max_iter: 3, target: 0, files: "none"});
let rows = ident::scan(u, m.simulate(u), #{orders: [1, 2], kind: "normal"});
print(`done ${h.iterations}`);"#,
    );
    let o = reverso(d.path(), &["run", "it.rhai"]);
    assert_eq!(o.code, 0, "{}", o.stderr);
    assert!(o.stdout.contains("done "), "{}", o.stdout);
    assert!(
        !o.stderr.contains("iterate [") && !o.stderr.contains('\r'),
        "progress drawn on a pipe: {:?}",
        o.stderr
    );
}

#[test]
fn a_closed_stdout_is_not_a_panic() {
    use std::process::Stdio;
    let mut child = Command::new(env!("CARGO_BIN_EXE_reverso"))
        .arg("api")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // the reader goes away at once, as `reverso api | head -1` does
    drop(child.stdout.take());
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!err.contains("panicked"), "{err}");
}

/// A schedule run as three shard jobs and merged: the merge is the whole schedule, checks that
/// every shard is there once and that no drive changed since its job wrote it. `reverso test
/// --shard` splits campaigns alike: the shards together run each campaign once.
#[test]
fn shards_of_a_schedule_merge_into_the_whole_and_test_shards_partition_the_campaigns() {
    let d = tempfile::tempdir().unwrap();
    let script = "import \"reverso/schedule\" as schedule;\n\
        let bench = rig::suspension3();\n\
        let events = [];\n\
        for i in 0..5 {\n\
            let road = excite::random(#{channels: 3, fs: bench.fs, duration: 8, band: [0.5, 20], rms: 0.5, fade: 1, seed: 70 + i});\n\
            events.push(#{name: `event${i}`, desired: bench.play(road), repeats: i + 1});\n\
        }\n\
        let r = schedule::run(bench, events, #{shard: [params.k, 3], require_acceptance: false, duration: 32, iteration: #{max_iter: 2}});\n\
        print(`ran ${r.events.map(|e| e.name)}`);\n";
    write(d.path(), "shard.rhai", script);
    let mut ran = Vec::new();
    for k in 1..=3 {
        let o = reverso(
            d.path(),
            &[
                "run",
                "shard.rhai",
                "--out",
                "jobs",
                "--set",
                &format!("k={k}"),
            ],
        );
        assert_eq!(o.code, 0, "{}{}", o.stdout, o.stderr);
        let line = o
            .stdout
            .lines()
            .find(|l| l.starts_with("ran "))
            .unwrap()
            .to_string();
        ran.push(line);
    }
    let names: Vec<String> = ran
        .iter()
        .flat_map(|l| {
            l.trim_start_matches("ran [")
                .trim_end_matches(']')
                .split(", ")
                .filter(|s| !s.is_empty())
                .map(|s| s.trim_matches('"').to_string())
                .collect::<Vec<_>>()
        })
        .collect();
    let mut sorted = names.clone();
    sorted.sort();
    sorted.dedup();
    assert_eq!(sorted.len(), 5, "every event once: {ran:?}");
    assert_eq!(names.len(), 5, "no event twice: {ran:?}");
    // two shards only: the third is missing
    let mut jobs: Vec<_> = std::fs::read_dir(d.path().join("jobs"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    jobs.sort();
    let two: Vec<String> = jobs[..2].iter().map(|p| p.display().to_string()).collect();
    let o = reverso(d.path(), &["merge", &two[0], &two[1], "--out", "merged"]);
    assert_ne!(o.code, 0);
    assert!(
        o.stderr
            .contains("are missing; merge the manifests of every job"),
        "{}",
        o.stderr
    );
    let o = reverso(d.path(), &["merge", "jobs", "--out", "merged"]);
    assert_eq!(o.code, 0, "{}{}", o.stdout, o.stderr);
    assert!(
        o.stdout.contains("3 shards merged, 5 events"),
        "{}",
        o.stdout
    );
    // the run folder of the merge that passed (the failed one has its own, earlier)
    let mut runs: Vec<_> = std::fs::read_dir(d.path().join("merged"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    runs.sort();
    let merged = runs.last().unwrap().clone();
    let md = std::fs::read_to_string(merged.join("schedule/schedule.md")).unwrap();
    for i in 0..5 {
        assert!(md.contains(&format!("| event{i} | {} |", i + 1)), "{md}");
    }
    // a drive changed after its job wrote it is found
    let drive = jobs.iter().find_map(|job| {
        std::fs::read_dir(job.join("schedule"))
            .ok()?
            .map(|e| e.unwrap().path())
            .find(|p| p.extension().is_some_and(|x| x == "drv"))
    });
    assert!(drive.is_some(), "the jobs wrote drives");
    if let Some(drive) = drive {
        let mut perm = std::fs::metadata(&drive).unwrap().permissions();
        #[allow(clippy::permissions_set_readonly_false)]
        perm.set_readonly(false);
        std::fs::set_permissions(&drive, perm).unwrap();
        let mut bytes = std::fs::read(&drive).unwrap();
        bytes[600] ^= 1;
        std::fs::write(&drive, bytes).unwrap();
        let o = reverso(d.path(), &["merge", "jobs", "--out", "merged"]);
        assert_ne!(o.code, 0);
        assert!(
            o.stderr.contains("changed after its shard wrote it"),
            "{}",
            o.stderr
        );
    }
    // campaigns: the shards of `reverso test` together run each once
    for i in 0..6 {
        write(d.path(), &format!("suite/c{i}.rhai"), "assert(true);\n");
    }
    let mut total = 0;
    for k in 1..=3 {
        let o = reverso(
            d.path(),
            &["test", "suite", "--shard", &format!("{k}/3"), "--out", "t"],
        );
        assert_eq!(o.code, 0, "{}{}", o.stdout, o.stderr);
        let last = o.stdout.lines().last().unwrap();
        total += last.split(' ').next().unwrap().parse::<usize>().unwrap();
    }
    assert_eq!(total, 6);
    let o = reverso(d.path(), &["test", "suite", "--shard", "4/3"]);
    assert_eq!(o.code, 2, "{}", o.stderr);
}

/// Runs `script` (of scripts/) whole, then stopped by --max-seconds at each of `limits` and
/// resumed: every file of `files` is the same bytes as the uninterrupted run's.
fn resumed_runs_match(script: &str, files: &[&str], limits: &[&str]) {
    let d = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(format!("{}/scripts/{script}", env!("CARGO_MANIFEST_DIR")))
        .unwrap();
    write(d.path(), "campaign.rhai", &text);
    // the drives' RPC DATE records, and so their hashes in the manifest, from one fixed time
    let reverso =
        |dir: &Path, args: &[&str]| reverso_with(dir, args, &[("SOURCE_DATE_EPOCH", "1000000000")]);
    let o = reverso(d.path(), &["run", "campaign.rhai", "--out", "whole"]);
    assert_eq!(o.code, 0, "{}{}", o.stdout, o.stderr);
    let whole = run_folder(&o, d.path());
    let read = |run: &Path, f: &str| std::fs::read(run.join(f)).unwrap();
    let mut stopped = 0;
    for (k, limit) in limits.iter().enumerate() {
        let out = format!("part{k}");
        let o = reverso(
            d.path(),
            &[
                "--max-seconds",
                limit,
                "run",
                "campaign.rhai",
                "--out",
                &out,
            ],
        );
        let run = run_folder(&o, d.path());
        if o.code != 0 {
            stopped += 1;
            let r = reverso(d.path(), &["resume", run.to_str().unwrap()]);
            assert_eq!(r.code, 0, "{}{}", r.stdout, r.stderr);
        }
        for f in files {
            assert!(
                read(&run, f) == read(&whole, f),
                "{script} stopped at {limit} s: {f} differs"
            );
        }
    }
    assert!(stopped > 0, "{script}: no run was stopped part way");
}

/// An ageing specimen's state follows the responses it gave: a run stopped part way (by
/// --max-seconds, at several moments) and resumed from its journal plays on a specimen aged
/// exactly as in the uninterrupted run — the same plays, the same η, the same drive updates.
#[test]
fn a_resumed_durability_test_ages_its_specimen_as_the_uninterrupted_one() {
    resumed_runs_match(
        "durability_ageing.rhai",
        &[
            "plain/test.json",
            "adaptive/test.json",
            "schedule/schedule.json",
        ],
        &["0.05", "0.15", "0.3"],
    );
}

/// A schedule's events iterate side by side on rig copies whose plays are not journaled: a
/// resumed run makes them again, bit for bit, so a run stopped part way and resumed ends with
/// the same manifests (drive hashes, η, damage) as the uninterrupted one.
#[test]
fn a_resumed_schedule_makes_its_side_by_side_iterations_again_bit_for_bit() {
    resumed_runs_match(
        "durability_schedule.rhai",
        &[
            "schedule/schedule.json",
            "schedule_one_thread/schedule.json",
            "schedule_two_threads/schedule.json",
            "schedule/schedule.md",
        ],
        &["0.3", "1.5", "3.5"],
    );
}

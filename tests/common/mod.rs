#![allow(dead_code)] // each test binary uses some of these
//! What the integration tests share: corrupting a valid file, and the reader's contract on the
//! result (an error naming the file, or valid signals — never a panic); running the `reverso`
//! binary, and the example controller a program rig plays through.

use proptest::sample::Index;
use reverso::io::{read_path, ReadOptions};

/// `f` with the bytes at `edits` replaced, then cut at `cut` (at least half of it kept).
pub fn corrupt(f: &mut Vec<u8>, edits: Vec<(Index, u8)>, cut: Index) {
    for (at, byte) in edits {
        let i = at.index(f.len());
        f[i] = byte;
    }
    let n = cut.index(f.len() + 1).max(f.len() / 2);
    f.truncate(n);
}

/// `bytes` written as `name` and read: valid signals (no more samples than bytes) or an error
/// naming the file.
pub fn check_read(bytes: &[u8], name: &str) {
    check_read_with(bytes, name, &ReadOptions::default())
}

/// `check_read` with read options (a group to read).
pub fn check_read_with(bytes: &[u8], name: &str, opts: &ReadOptions) {
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join(name);
    std::fs::write(&p, bytes).unwrap();
    match read_path(&p, opts) {
        Ok((s, _)) => {
            assert!(s.fs() > 0.0 && s.channels() > 0);
            assert!(s.len() * s.channels() <= bytes.len());
        }
        Err(e) => assert!(e.to_string().contains(name), "{e}"),
    }
}

/// The header and columns of a CSV of numbers that a fixture script wrote (Python's round-trip
/// repr of each value, so that they parse to the same bits).
pub fn columns(path: &std::path::Path) -> (Vec<String>, Vec<Vec<f64>>) {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let names: Vec<String> = lines
        .next()
        .unwrap()
        .split(',')
        .map(str::to_string)
        .collect();
    let mut cols = vec![Vec::new(); names.len()];
    for l in lines {
        for (c, v) in l.split(',').enumerate() {
            cols[c].push(v.parse::<f64>().unwrap());
        }
    }
    (names, cols)
}

/// The path of fixture `name` in tests/fixtures/`dir`.
pub fn fixture(dir: &str, name: &str) -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(dir)
        .join(name)
}

/// Fixture `name` of tests/fixtures/`dir` read with `opts`; the error as text.
pub fn read_fixture(
    dir: &str,
    name: &str,
    opts: &ReadOptions,
) -> Result<reverso::signal::Signals, String> {
    read_path(&fixture(dir, name), opts)
        .map(|(s, _)| s)
        .map_err(|e| e.to_string())
}

/// Read options naming a group (TDMS, MDF4).
pub fn group(g: &str) -> ReadOptions {
    ReadOptions {
        group: Some(g.into()),
        ..Default::default()
    }
}

/// `reverso ARGS` run in `dir` (SOURCE_DATE_EPOCH unset): its exit code, and stdout then stderr.
pub fn reverso_in(dir: &std::path::Path, args: &[&str]) -> (i32, String) {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_reverso"))
        .args(args)
        .current_dir(dir)
        .env_remove("SOURCE_DATE_EPOCH")
        .output()
        .unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    (out.status.code().unwrap_or(-1), text)
}

/// The example controller (`examples/mock_controller.rs`), built beside the tests.
pub fn mock_controller() -> std::path::PathBuf {
    let exe = std::env::current_exe().unwrap();
    let p = exe
        .parent()
        .unwrap()
        .parent()
        .unwrap()
        .join("examples")
        .join(format!("mock_controller{}", std::env::consts::EXE_SUFFIX));
    assert!(p.is_file(), "examples/mock_controller was not built");
    p
}

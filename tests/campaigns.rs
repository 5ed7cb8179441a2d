//! `reverso test scripts/`: every campaign in scripts/ passes (they are the acceptance tests of the
//! method, with published numbers where the thesis has them).

use std::process::Command;

#[test]
fn every_campaign_in_scripts_passes() {
    let out = tempfile::tempdir().unwrap();
    let root = env!("CARGO_MANIFEST_DIR");
    let o = Command::new(env!("CARGO_BIN_EXE_reverso"))
        .args(["test", "scripts", "--out"])
        .arg(out.path())
        .current_dir(root)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stdout}{stderr}");
    let last = stdout.lines().last().unwrap_or_default();
    assert!(last.ends_with(" passed, 0 failed"), "{stdout}");
    // every campaign in scripts/ ran (files starting with `_` are modules they import)
    let scripts = std::fs::read_dir(std::path::Path::new(root).join("scripts"))
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .filter(|n| n.ends_with(".rhai") && !n.starts_with('_'))
        .count();
    assert!(scripts >= 16, "scripts/ holds {scripts} campaigns");
    assert_eq!(last, format!("{scripts} passed, 0 failed"), "{stdout}");
}

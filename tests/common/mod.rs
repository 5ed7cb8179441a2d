//! What the file-format tests share: corrupting a valid file, and the reader's contract on the
//! result (an error naming the file, or valid signals — never a panic).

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
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join(name);
    std::fs::write(&p, bytes).unwrap();
    match read_path(&p, &ReadOptions::default()) {
        Ok((s, _)) => {
            assert!(s.fs() > 0.0 && s.channels() > 0);
            assert!(s.len() * s.channels() <= bytes.len());
        }
        Err(e) => assert!(e.to_string().contains(name), "{e}"),
    }
}

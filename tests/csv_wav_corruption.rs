//! Property tests of the CSV and WAV readers (and, at the command line, the MAT and UFF readers)
//! against generated and corrupted files, at all three
//! entry points: the reader (`io::read_path`, what scripts' `io::read` calls), `reverso info` and
//! `reverso convert`. Whatever the bytes, the answer is an error or valid `Signals` — never a
//! panic (exit code 3 or 101), never a hang — and an error names the file.

use proptest::prelude::*;
use reverso::io::{read_path, wav, ReadOptions, WriteOptions};
use reverso::signal::Signals;
use std::path::Path;

fn valid_wav(channels: usize, len: usize, bits: Option<u16>) -> Vec<u8> {
    let data: Vec<f64> = (0..channels * len)
        .map(|k| ((k * 37 % 101) as f64) / 101.0 - 0.5)
        .collect();
    let s = Signals::from_channel_major(
        1000.0,
        (0..channels).map(|c| format!("c{c}")).collect(),
        vec![String::new(); channels],
        data,
    )
    .unwrap();
    let o = WriteOptions {
        wav_sample: match bits {
            Some(b) => reverso::io::WavSample::Int(b),
            None => reverso::io::WavSample::Float32,
        },
        ..WriteOptions::default()
    };
    let mut out = Vec::new();
    wav::write(&s, &mut out, &o).unwrap();
    out
}

fn valid_csv(channels: usize, len: usize) -> String {
    let mut t = String::from("# fs: 100\ntime");
    for c in 0..channels {
        t.push_str(&format!(",c{c}"));
    }
    t.push_str("\ns");
    for _ in 0..channels {
        t.push_str(",mm");
    }
    t.push('\n');
    for i in 0..len {
        t.push_str(&format!("{}", i as f64 / 100.0));
        for c in 0..channels {
            t.push_str(&format!(",{}", (i * 7 + c) as f64 * 0.25 - 3.0));
        }
        t.push('\n');
    }
    t
}

/// Reading `path` gives valid signals or an error naming the file.
fn check_read(path: &Path, bytes: usize) {
    match read_path(path, &ReadOptions::default()) {
        Ok((s, _)) => {
            assert!(s.data().iter().all(|v| v.is_finite()));
            assert!(s.fs() > 0.0 && s.channels() > 0);
            // a CSV with no data rows is an error; a WAV may hold an empty record
            let csv = path.extension().is_some_and(|e| e == "csv");
            assert!(!csv || !s.is_empty());
            // every sample came from at least one byte of the file
            assert!(s.len() * s.channels() <= bytes.max(1));
        }
        Err(e) => {
            let name = path.file_name().unwrap().to_str().unwrap();
            assert!(e.to_string().contains(name), "{e}");
        }
    }
}

/// `reverso info` and `reverso convert` on the file end with 0 or 1 — a result or an error —
/// never a panic's 3 or 101.
fn check_cli(dir: &Path, name: &str, to: &str) {
    for args in [vec!["info", name], vec!["convert", name, to]] {
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_reverso"))
            .args(&args)
            .current_dir(dir)
            .output()
            .unwrap();
        let code = o.status.code();
        assert!(
            matches!(code, Some(0) | Some(1)),
            "{args:?}: exit {code:?}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
    }
    let _ = std::fs::remove_file(dir.join(to));
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]

    #[test]
    fn corrupted_wav_never_panics(
        channels in 1usize..4,
        len in 0usize..200,
        bits in prop::sample::select(vec![None, Some(8u16), Some(16), Some(24), Some(32)]),
        edits in prop::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..10),
        cut in any::<prop::sample::Index>(),
    ) {
        let mut f = valid_wav(channels, len, bits);
        for (at, byte) in edits {
            let i = at.index(f.len());
            f[i] = byte;
        }
        let n = cut.index(f.len() + 1).max(f.len() / 2);
        f.truncate(n);
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("x.wav");
        std::fs::write(&p, &f).unwrap();
        check_read(&p, f.len());
    }

    #[test]
    fn corrupted_csv_never_panics(
        channels in 1usize..4,
        len in 0usize..60,
        edits in prop::collection::vec(
            (any::<prop::sample::Index>(), prop::sample::select(
                b",;\t\n\r\"#-.e0x\0 ".to_vec())),
            1..10),
        cut in any::<prop::sample::Index>(),
    ) {
        let mut f = valid_csv(channels, len).into_bytes();
        for (at, byte) in edits {
            let i = at.index(f.len());
            f[i] = byte;
        }
        let n = cut.index(f.len() + 1);
        f.truncate(n);
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("x.csv");
        std::fs::write(&p, &f).unwrap();
        check_read(&p, f.len());
    }

    #[test]
    fn arbitrary_text_as_csv_never_panics(text in "[ -~\t\n;,]{0,400}") {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("x.csv");
        std::fs::write(&p, text.as_bytes()).unwrap();
        check_read(&p, text.len());
    }
}

proptest! {
    // every case starts the binary twice: fewer cases, the same generators
    #![proptest_config(ProptestConfig::with_cases(24))]

    #[test]
    fn info_and_convert_of_corrupted_files_end_with_a_result_or_an_error(
        wav_edits in prop::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..8),
        csv_edits in prop::collection::vec(
            (any::<prop::sample::Index>(), prop::sample::select(b",;\n\"#-.e\0".to_vec())),
            1..8),
        mat_edits in prop::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..8),
        uff_edits in prop::collection::vec(
            (any::<prop::sample::Index>(), prop::sample::select(b"-1 \n.e+9\0".to_vec())),
            1..8),
    ) {
        let d = tempfile::tempdir().unwrap();
        let mut w = valid_wav(2, 100, Some(16));
        for (at, byte) in wav_edits {
            let i = at.index(w.len());
            w[i] = byte;
        }
        std::fs::write(d.path().join("x.wav"), &w).unwrap();
        check_cli(d.path(), "x.wav", "y.csv");
        let mut c = valid_csv(2, 40).into_bytes();
        for (at, byte) in csv_edits {
            let i = at.index(c.len());
            c[i] = byte;
        }
        std::fs::write(d.path().join("x.csv"), &c).unwrap();
        check_cli(d.path(), "x.csv", "y.rsp");
        // a MAT-file (written by Reverso from the valid CSV), corrupted likewise
        let sig = reverso::io::read(&{
            let p = d.path().join("ok.csv");
            std::fs::write(&p, valid_csv(2, 40)).unwrap();
            p
        })
        .unwrap();
        let mp = d.path().join("ok.mat");
        reverso::io::write(&sig, &mp).unwrap();
        let mut m = std::fs::read(&mp).unwrap();
        for (at, byte) in mat_edits {
            let i = at.index(m.len());
            m[i] = byte;
        }
        std::fs::write(d.path().join("x.mat"), &m).unwrap();
        check_cli(d.path(), "x.mat", "y.csv");
        // and a UFF 58 file
        let up = d.path().join("ok.uff");
        reverso::io::write(&sig, &up).unwrap();
        let mut u = std::fs::read(&up).unwrap();
        for (at, byte) in uff_edits {
            let i = at.index(u.len());
            u[i] = byte;
        }
        std::fs::write(d.path().join("x.uff"), &u).unwrap();
        check_cli(d.path(), "x.uff", "y.mat");
    }
}

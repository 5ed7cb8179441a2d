//! Universal File Format dataset 58: fixtures written by pyuff (tests/fixtures/uff, made by
//! make_uff.py there) read back — values within the 12 significant digits of their E20.12
//! fields, names, units and fs; binary 58b sets in both byte orders; Reverso's own files read
//! back within the format's resolution; refusals that say what the file holds; corrupted files
//! an error naming the file or valid signals, never a panic.

use proptest::prelude::*;
use reverso::io::{read_path, write, ReadOptions};
use reverso::signal::Signals;
use std::path::{Path, PathBuf};

mod common;
use common::{check_read, corrupt};

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/uff")
        .join(name)
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 5e-12 * b.abs().max(1e-300) + 1e-300
}

/// pyuff's two time responses: their names (ID line 1), units (the ordinate's label), fs from
/// the step, and the values to the 12 digits written.
#[test]
fn pyuff_time_responses_read_with_names_units_and_rate() {
    let (s, _) = read_path(&fixture("time.uff"), &ReadOptions::default()).unwrap();
    assert_eq!(s.names(), ["wheel_fl acc", "wheel_fr load"]);
    assert_eq!(s.units(), ["m/s^2", "kN"]);
    assert_eq!((s.len(), s.fs()), (50, 256.0));
    for k in 0..50 {
        let t = k as f64 / 256.0;
        let a = (2.0 * std::f64::consts::PI * 8.0 * t).sin();
        let b = 0.25 * (2.0 * std::f64::consts::PI * 4.0 * t).cos() + 1.0;
        assert!(
            (s.channel(0)[k] - a).abs() < 1e-11,
            "{k}: {} vs {a}",
            s.channel(0)[k]
        );
        assert!(close(s.channel(1)[k], b), "{k}: {} vs {b}", s.channel(1)[k]);
    }
}

/// A file of FRFs only says so; a file that is no UFF names the line.
#[test]
fn files_without_time_responses_say_what_they_hold() {
    let e = read_path(&fixture("frf.uff"), &ReadOptions::default())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("no time response") && e.contains("an FRF (function type 4) `H11`"),
        "{e}"
    );
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("text.uff");
    std::fs::write(&p, "hello\n").unwrap();
    let e = read_path(&p, &ReadOptions::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("line 1") && e.contains("not a UFF file"), "{e}");
}

/// `text` (an ASCII dataset 58 of double data, as Reverso writes) as binary 58b in byte order
/// `big`: the same lines, the data as IEEE doubles.
fn binary_of(text: &str, big: bool) -> Vec<u8> {
    let mut out = Vec::new();
    let lines: Vec<&str> = text.lines().collect();
    let mut i = 0;
    while i < lines.len() {
        assert_eq!(lines[i].trim(), "-1");
        let header = &lines[i + 2..i + 13];
        let mut j = i + 13;
        let mut values = Vec::new();
        while lines[j].trim() != "-1" {
            values.extend(
                lines[j]
                    .split_whitespace()
                    .map(|t| t.parse::<f64>().unwrap()),
            );
            j += 1;
        }
        out.extend_from_slice(b"    -1\n");
        out.extend_from_slice(
            format!(
                "{:>6}b{:>6}{:>6}{:>12}{:>12}{:>6}{:>6}{:>12}{:>12}\n",
                58,
                if big { 2 } else { 1 },
                2,
                11,
                values.len() * 8,
                0,
                0,
                0,
                0
            )
            .as_bytes(),
        );
        for h in header {
            out.extend_from_slice(h.as_bytes());
            out.push(b'\n');
        }
        for v in values {
            out.extend_from_slice(&if big {
                v.to_be_bytes()
            } else {
                v.to_le_bytes()
            });
        }
        out.extend_from_slice(b"\n    -1\n");
        i = j + 1;
    }
    out
}

fn record() -> Signals {
    Signals::from_channel_major(
        512.0,
        vec!["strain_left".into(), "gearbox_load".into()],
        vec!["µε".into(), "kN".into()],
        (0..200)
            .map(|k| (k as f64 * 0.21).sin() * 150.0 - 3e-9)
            .collect(),
    )
    .unwrap()
}

/// Reverso's UFF reads back within the 12 digits of E20.12, names, units (µ) and fs exact; its
/// binary twins in both byte orders read as the ASCII file; its own binary 58b bit for bit.
#[test]
fn written_files_and_their_binary_twins_read_back() {
    let d = tempfile::tempdir().unwrap();
    let s = record();
    let p = d.path().join("out.uff");
    write(&s, &p).unwrap();
    let (back, _) = read_path(&p, &ReadOptions::default()).unwrap();
    assert_eq!(
        (back.names(), back.units(), back.fs()),
        (s.names(), s.units(), 512.0)
    );
    for (a, b) in back.data().iter().zip(s.data()) {
        assert!(close(*a, *b), "{a} vs {b}");
    }
    let text = std::fs::read_to_string(&p).unwrap();
    for big in [false, true] {
        let q = d.path().join(format!("bin{big}.uff"));
        std::fs::write(&q, binary_of(&text, big)).unwrap();
        let (b, _) = read_path(&q, &ReadOptions::default()).unwrap();
        assert_eq!(b.data(), back.data(), "big endian {big}");
        assert_eq!(b.names(), back.names());
    }
    // Reverso's own binary 58b: the samples bit for bit
    let b = d.path().join("own.uff");
    reverso::io::write_path(
        &s,
        &b,
        &reverso::io::WriteOptions {
            uff_binary: true,
            ..Default::default()
        },
    )
    .unwrap();
    let (own, _) = read_path(&b, &ReadOptions::default()).unwrap();
    assert_eq!(own.data(), s.data());
    assert_eq!((own.names(), own.units()), (s.names(), s.units()));
    // channels of different lengths are refused with both named
    let short =
        Signals::from_channel_major(512.0, vec!["z".into()], vec![String::new()], vec![1.0; 7])
            .unwrap();
    let r = d.path().join("short.uff");
    write(&short, &r).unwrap();
    let mut both = text.into_bytes();
    both.extend(std::fs::read(&r).unwrap());
    let m = d.path().join("mixed.uff");
    std::fs::write(&m, both).unwrap();
    let e = read_path(&m, &ReadOptions::default())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("`z` has 7 points") && e.contains("`strain_left`"),
        "{e}"
    );
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]

    #[test]
    fn corrupted_uff_files_never_panic(
        binary in any::<bool>(),
        edits in prop::collection::vec(
            (any::<prop::sample::Index>(), prop::sample::select(b"-1 \n.e+9b\0\xff".to_vec())),
            1..10),
        cut in any::<prop::sample::Index>(),
    ) {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("v.uff");
        write(&record(), &p).unwrap();
        let text = std::fs::read_to_string(&p).unwrap();
        let mut f = if binary { binary_of(&text, false) } else { text.into_bytes() };
        corrupt(&mut f, edits, cut);
        check_read(&f, "x.uff");
    }

    /// A corrupted FRF matrix: an error naming the file, or an FRF with finite values.
    #[test]
    fn corrupted_frf_files_never_panic(
        edits in prop::collection::vec(
            (any::<prop::sample::Index>(), prop::sample::select(b"-1 \n.e+9b\0\xff".to_vec())),
            1..10),
        cut in any::<prop::sample::Index>(),
    ) {
        let mut f = std::fs::read(fixture("frf_matrix.uff")).unwrap();
        corrupt(&mut f, edits, cut);
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("h.uff");
        std::fs::write(&p, &f).unwrap();
        match reverso::io::read_frf_path(&p, None) {
            Ok((h, _)) => prop_assert!(h.h.iter().all(|c| c.re.is_finite() && c.im.is_finite())),
            Err(e) => prop_assert!(e.to_string().contains("h.uff"), "{}", e),
        }
    }
}

/// An FRF matrix written as UFF 58: one function-type-4 dataset per response and drive (the
/// reader names each when asked for time responses), its complex values at every line to the 12
/// written digits; another extension is refused.
#[test]
fn an_frf_matrix_is_written_as_one_dataset_per_response_and_drive() {
    use reverso::excite::{random, RandomSpec};
    use reverso::fdomain::{Frf, FrfOptions};
    let u = random(&RandomSpec::flat(2, 100.0, 40.0, (0.0, 50.0), 1.0, 3, 1.0)).unwrap();
    let y = Signals::from_channel_major(
        100.0,
        vec!["y1".into(), "y2".into(), "y3".into()],
        vec![String::new(); 3],
        [
            u.channel(0).iter().map(|v| 2.0 * v).collect::<Vec<_>>(),
            u.channel(0)
                .iter()
                .zip(u.channel(1))
                .map(|(a, b)| a - b)
                .collect(),
            u.channel(1).to_vec(),
        ]
        .concat(),
    )
    .unwrap();
    let mut o = FrfOptions::default();
    o.welch.nfft = 128;
    let frf = Frf::estimate(&u, &y, &o).unwrap();
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("h.uff");
    reverso::io::write_frf_path(&frf, &p, false).unwrap();
    let text = std::fs::read_to_string(&p).unwrap();
    assert_eq!(
        text.matches("\n    58\n").count() + usize::from(text.starts_with("    58")),
        6
    );
    let e = read_path(&p, &ReadOptions::default())
        .unwrap_err()
        .to_string();
    for name in ["H y1/ch1", "H y2/ch2", "H y3/ch1"] {
        assert!(
            e.contains(&format!("an FRF (function type 4) `{name}`")),
            "{e}"
        );
    }
    // the first dataset (y1 over ch1): 13 lines, then re, im per line of the FRF
    let lines: Vec<&str> = text.lines().collect();
    let mut values = Vec::new();
    for l in &lines[13..] {
        if l.trim() == "-1" {
            break;
        }
        values.extend(l.split_whitespace().map(|t| t.parse::<f64>().unwrap()));
    }
    assert_eq!(values.len(), 2 * frf.lines());
    for k in 0..frf.lines() {
        let h = frf.line(k)[0];
        assert!(
            close(values[2 * k], h.re) && close(values[2 * k + 1], h.im),
            "line {k}"
        );
    }
    let q = d.path().join("h.csv");
    let e = reverso::io::write_frf_path(&frf, &q, false)
        .unwrap_err()
        .to_string();
    assert!(e.contains(".uff or .unv"), "{e}");
    // nine FRFs or more are counted, not listed, with where to read them
    let big = Frf::estimate(&y, &y, &o).unwrap();
    let p9 = d.path().join("h9.uff");
    reverso::io::write_frf_path(&big, &p9, false).unwrap();
    let e = read_path(&p9, &ReadOptions::default())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("9 × FRF (function type 4), the first `H y1/y1`")
            && e.contains("invert::frf(path)"),
        "{e}"
    );
    // read back: the names, the lines and rate, every value to the 12 written digits
    let (back, _) = reverso::io::read_frf_path(&p, None).unwrap();
    assert_eq!(
        (back.outputs.clone(), back.inputs.clone()),
        (frf.outputs.clone(), frf.inputs.clone())
    );
    assert_eq!(
        (back.fs, back.nfft, back.lines()),
        (100.0, 128, frf.lines())
    );
    assert!(!back.has_spectra() && frf.has_spectra());
    for (a, b) in back.h.iter().zip(&frf.h) {
        let tol = 5e-12 * b.norm() + 1e-300;
        assert!((a - b).norm() <= 2.0 * tol, "{a} vs {b}");
    }
    // binary 58b: every value bit for bit
    let pb = d.path().join("hb.uff");
    reverso::io::write_frf_path(&frf, &pb, true).unwrap();
    let (bin, _) = reverso::io::read_frf_path(&pb, None).unwrap();
    assert_eq!(bin.h, frf.h);
    assert_eq!(
        (bin.outputs, bin.inputs),
        (frf.outputs.clone(), frf.inputs.clone())
    );
}

/// pyuff's FRFs: a single one (node 1, +Z to node 1, +Z), and a 2 × 2 matrix written drive by
/// drive, assembled by node and direction; values to the 12 written digits; the rate from the
/// last line as Nyquist, or given (lines beyond the file zero); what is not an FRF matrix is
/// refused with what the file holds; without spectra, no coherence and no Wiener λ.
#[test]
fn pyuff_frfs_read_into_an_frf_matrix() {
    use reverso::fdomain::{DriveMode, FrfInverse, InverseOptions, Regularisation};
    use reverso::linalg::C64;
    let (h, _) = reverso::io::read_frf_path(&fixture("frf.uff"), None).unwrap();
    assert_eq!(
        (h.outputs.as_slice(), h.inputs.as_slice()),
        (&["1:3".to_string()][..], &["1:3".to_string()][..])
    );
    assert_eq!((h.lines(), h.df(), h.fs), (11, 10.0, 200.0));
    for k in 0..11 {
        let f = 10.0 * k as f64;
        let want = C64::new(1.0, 0.5) / C64::new(1.0, f);
        assert!((h.line(k)[0] - want).norm() < 1e-11, "{k}");
    }
    let (m, _) = reverso::io::read_frf_path(&fixture("frf_matrix.uff"), None).unwrap();
    assert_eq!(m.outputs, ["1:3", "2:3"]);
    assert_eq!(m.inputs, ["11:3", "12:3"]);
    for k in 0..11 {
        let f = 10.0 * k as f64;
        for (j, a) in [1.0, 2.0].iter().enumerate() {
            for (i, b) in [1.0, 0.5].iter().enumerate() {
                let want = C64::new(a * b, 0.0) / C64::new(1.0, f / (10.0 * (j + 1) as f64));
                assert!((m.line(k)[j * 2 + i] - want).norm() < 1e-11, "{k} {j} {i}");
            }
        }
    }
    // measured at 400 Hz: 20 lines of 10 Hz up to the Nyquist, those past the file's 100 Hz zero
    let (w, _) = reverso::io::read_frf_path(&fixture("frf.uff"), Some(400.0)).unwrap();
    assert_eq!((w.fs, w.nfft, w.lines()), (400.0, 40, 21));
    assert_eq!(w.line(10)[0], h.line(10)[0]);
    assert_eq!(w.line(11)[0], C64::new(0.0, 0.0));
    let e = reverso::io::read_frf_path(&fixture("frf.uff"), Some(256.0))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("not a whole number of the FRF's line spacing"),
        "{e}"
    );
    let e = reverso::io::read_frf_path(&fixture("time.uff"), None)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("holds no FRF")
            && e.contains("a time response (function type 1) `wheel_fl acc`"),
        "{e}"
    );
    // one of the four datasets left out: the matrix is incomplete
    let text = std::fs::read_to_string(fixture("frf_matrix.uff")).unwrap();
    let cut: String = text.lines().take(60).map(|l| format!("{l}\n")).collect();
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("three.uff");
    std::fs::write(&p, cut).unwrap();
    let e = reverso::io::read_frf_path(&p, None)
        .unwrap_err()
        .to_string();
    assert!(e.contains("no FRF of response 2:3 to drive 12:3"), "{e}");
    assert!(m
        .coherence()
        .unwrap_err()
        .to_string()
        .contains("read from a file"));
    let wiener = InverseOptions {
        regularisation: Regularisation::Wiener,
        mode: DriveMode::Frames,
        ..InverseOptions::default()
    };
    let e = FrfInverse::new(m.clone(), &wiener).unwrap_err().to_string();
    assert!(
        e.contains("Wiener") && e.contains("read from a file"),
        "{e}"
    );
    assert!(FrfInverse::new(m, &InverseOptions::default()).is_ok());
}

/// pyuff's PSDs read as one spectrum (names, units, lines, values to the 12 written digits);
/// Reverso's spectra written as UFF read back the same; a file without spectra says what it
/// holds.
#[test]
fn pyuff_psds_read_into_a_spectrum_and_back() {
    let (s, _) = reverso::io::read_spectrum_path(&fixture("psd.uff")).unwrap();
    assert_eq!(s.names, ["seat acc", "hub load"]);
    assert_eq!(s.units, ["g^2/Hz", "N^2/Hz"]);
    assert_eq!(s.f.len(), 51);
    assert_eq!((s.f[0], s.f[50]), (0.0, 100.0));
    for (c, level) in [0.01, 4.0].iter().enumerate() {
        for k in 0..51 {
            let f = 2.0 * k as f64;
            let want = level / (1.0 + (f / 40.0).powi(4));
            assert!(close(s.values[c * 51 + k], want), "{c} {k}");
        }
    }
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("psd.uff");
    reverso::io::write_spectrum_path(&s, &p).unwrap();
    let (back, _) = reverso::io::read_spectrum_path(&p).unwrap();
    assert_eq!(
        (&back.names, &back.units, &back.f),
        (&s.names, &s.units, &s.f)
    );
    for (a, b) in back.values.iter().zip(&s.values) {
        assert!(close(*a, *b), "{a} vs {b}");
    }
    let e = reverso::io::read_spectrum_path(&fixture("frf.uff"))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("no auto spectrum or PSD") && e.contains("an FRF (function type 4) `H11`"),
        "{e}"
    );
}

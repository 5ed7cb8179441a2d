//! MATLAB MAT-files (level 5: v5 / v6 / v7, compressed elements included): fixtures written by
//! scipy.io.savemat (tests/fixtures/mat, made by make_mat.py there) read back exactly — values,
//! names, units, fs — Reverso's own files read back bit for bit, the refusals say what to do,
//! and corrupted files give an error naming the file or valid signals, never a panic.

use proptest::prelude::*;
use reverso::io::{read_path, write, ReadOptions};
use reverso::signal::Signals;
use std::path::{Path, PathBuf};

mod common;
use common::{check_read, corrupt};

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/mat")
        .join(name)
}

fn read(name: &str, o: &ReadOptions) -> Result<Signals, String> {
    read_path(&fixture(name), o)
        .map(|(s, _)| s)
        .map_err(|e| e.to_string())
}

/// A plain double matrix: columns are channels named after the variable, fs from the option
/// (the file has none), the values those make_mat.py computed (to the last bit).
#[test]
fn a_double_matrix_is_read_as_columns_of_channels() {
    let e = read("matrix.mat", &ReadOptions::default()).unwrap_err();
    assert!(
        e.contains("matrix.mat") && e.contains("--fs on the command line"),
        "{e}"
    );
    let s = read(
        "matrix.mat",
        &ReadOptions {
            fs: Some(512.0),
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(s.names(), ["acc1", "acc2", "acc3"]);
    assert_eq!((s.len(), s.fs()), (64, 512.0));
    for k in 0..64 {
        let t = k as f64 / 512.0;
        assert_eq!(
            s.channel(0)[k],
            (2.0 * std::f64::consts::PI * 8.0 * t).sin()
        );
        assert_eq!(
            s.channel(1)[k],
            0.5 * (2.0 * std::f64::consts::PI * 16.0 * t).cos()
        );
        assert_eq!(s.channel(2)[k], t * 3.0);
    }
}

/// A struct with data (single), fs, names and units; a compressed (v7) file with int16 data
/// and a time vector beside it, which gives fs.
#[test]
fn a_struct_and_a_compressed_file_carry_their_names_units_and_rate() {
    let s = read("struct.mat", &ReadOptions::default()).unwrap();
    assert_eq!(s.names(), ["wheel_fl", "wheel_fr"]);
    assert_eq!(s.units(), ["m/s^2", "kN"]);
    assert_eq!((s.len(), s.fs()), (40, 256.0));
    for k in 0..40 {
        let a = -1.0 + 2.0 * k as f64 / 39.0;
        let b = 2.0 + k as f64 / 39.0;
        // stored as f32: read back as the f32 that was written
        assert_eq!(s.channel(0)[k], a as f32 as f64);
        assert_eq!(s.channel(1)[k], b as f32 as f64);
    }
    let c = read("compressed.mat", &ReadOptions::default()).unwrap();
    assert_eq!((c.len(), c.channels(), c.fs()), (15, 2, 100.0));
    assert_eq!(c.names(), ["strain1", "strain2"]);
    for k in 0..15 {
        assert_eq!(c.channel(0)[k], (2 * k * 7) as f64 - 50.0);
        assert_eq!(c.channel(1)[k], ((2 * k + 1) * 7) as f64 - 50.0);
    }
}

/// Two matrices: the variable must be named (the message lists them); a name not in the file
/// is refused with the list; a v7.3 (HDF5) file says how to save a readable one.
#[test]
fn refusals_say_what_the_file_holds_and_what_to_do() {
    let e = read("two.mat", &ReadOptions::default()).unwrap_err();
    assert!(
        e.contains("`a` (4×2 double)") && e.contains("`b` (3×1 double)") && e.contains("variable"),
        "{e}"
    );
    let o = ReadOptions {
        variable: Some("b".into()),
        fs: Some(10.0),
        ..Default::default()
    };
    let b = read("two.mat", &o).unwrap();
    assert_eq!((b.names()[0].as_str(), b.len()), ("b", 3));
    let o = ReadOptions {
        variable: Some("c".into()),
        ..Default::default()
    };
    let e = read("two.mat", &o).unwrap_err();
    assert!(e.contains("no variable `c`") && e.contains("`a`"), "{e}");
    let d = tempfile::tempdir().unwrap();
    let mut h =
        b"MATLAB 7.3 MAT-file, Platform: GLNXA64, Created on: Mon Dec 21 2026 HDF5 schema 1.00 ."
            .to_vec();
    h.resize(124, b' ');
    h.extend_from_slice(&0x0200u16.to_le_bytes());
    h.extend_from_slice(b"IM");
    h.extend_from_slice(&[0u8; 512]);
    let p = d.path().join("v73.mat");
    std::fs::write(&p, &h).unwrap();
    let e = read_path(&p, &ReadOptions::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("v7.3") && e.contains("'-v7'"), "{e}");
}

/// Reverso's own MAT-file (the struct `signals`) reads back bit for bit, names and units
/// (µ included) and fs.
#[test]
fn a_written_file_reads_back_bit_for_bit() {
    let d = tempfile::tempdir().unwrap();
    let data: Vec<f64> = (0..300)
        .map(|k| (k as f64 * 0.37).sin() * 1e3 + 1e-7)
        .collect();
    let s = Signals::from_channel_major(
        2048.0,
        vec!["strain_left".into(), "gearbox_load".into(), "z".into()],
        vec!["µε".into(), "kN".into(), String::new()],
        data,
    )
    .unwrap();
    let p = d.path().join("out.mat");
    write(&s, &p).unwrap();
    let (back, digest) = read_path(&p, &ReadOptions::default()).unwrap();
    assert_eq!(back.data(), s.data());
    assert_eq!(back.names(), s.names());
    assert_eq!(back.units(), s.units());
    assert_eq!(back.fs(), 2048.0);
    assert_eq!(digest.bytes, std::fs::metadata(&p).unwrap().len());
}

fn valid() -> Vec<u8> {
    let s = Signals::from_channel_major(
        100.0,
        vec!["a".into(), "b".into()],
        vec!["mm".into(), "N".into()],
        (0..40).map(|k| k as f64 * 0.5).collect(),
    )
    .unwrap();
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("v.mat");
    write(&s, &p).unwrap();
    std::fs::read(&p).unwrap()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]

    #[test]
    fn corrupted_mat_files_never_panic(
        which in 0usize..4,
        edits in prop::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..10),
        cut in any::<prop::sample::Index>(),
    ) {
        let mut f = match which {
            0 => valid(),
            1 => std::fs::read(fixture("struct.mat")).unwrap(),
            2 => std::fs::read(fixture("compressed.mat")).unwrap(),
            _ => std::fs::read(fixture("matrix.mat")).unwrap(),
        };
        corrupt(&mut f, edits, cut);
        check_read(&f, "x.mat");
    }
}

/// `bytes` (a sequence of little-endian data elements) in big-endian byte order: every tag and
/// every value of its element's width swapped, arrays recursed into.
fn to_big_endian(b: &mut [u8]) {
    let u32_at = |b: &[u8], i: usize| u32::from_le_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]]);
    let width = |ty: u32| match ty {
        1 | 2 | 16 => 1,
        3 | 4 | 17 => 2,
        5 | 6 | 7 | 18 => 4,
        _ => 8,
    };
    let swap = |d: &mut [u8], w: usize| d.chunks_exact_mut(w).for_each(|c| c.reverse());
    let mut at = 0;
    while at + 8 <= b.len() {
        let first = u32_at(b, at);
        if first >> 16 != 0 {
            let (ty, n) = (first & 0xffff, (first >> 16) as usize);
            b[at..at + 4].copy_from_slice(&first.to_be_bytes());
            swap(&mut b[at + 4..at + 4 + n], width(ty));
            at += 8;
            continue;
        }
        let n = u32_at(b, at + 4) as usize;
        b[at..at + 4].copy_from_slice(&first.to_be_bytes());
        b[at + 4..at + 8].copy_from_slice(&(n as u32).to_be_bytes());
        let data = &mut b[at + 8..at + 8 + n];
        if first == 14 {
            to_big_endian(data);
        } else {
            swap(data, width(first));
        }
        at += 8 + n.div_ceil(8) * 8;
    }
}

/// A big-endian file (`MI` mark: a file from a big-endian machine) reads as its little-endian
/// twin, bit for bit.
#[test]
fn a_big_endian_file_reads_as_its_little_endian_twin() {
    let d = tempfile::tempdir().unwrap();
    let s = Signals::from_channel_major(
        50.0,
        vec!["a".into(), "b".into()],
        vec!["mm".into(), "µε".into()],
        (0..20).map(|k| k as f64 * 0.3 - 2.0).collect(),
    )
    .unwrap();
    let p = d.path().join("le.mat");
    write(&s, &p).unwrap();
    let mut b = std::fs::read(&p).unwrap();
    b[124..126].copy_from_slice(&0x0100u16.to_be_bytes());
    b[126..128].copy_from_slice(b"MI");
    to_big_endian(&mut b[128..]);
    let q = d.path().join("be.mat");
    std::fs::write(&q, &b).unwrap();
    let (back, _) = read_path(&q, &ReadOptions::default()).unwrap();
    assert_eq!(back.data(), s.data());
    assert_eq!(
        (back.names(), back.units(), back.fs()),
        (s.names(), s.units(), 50.0)
    );
}

/// A struct that claims 10¹⁸ elements but has no fields holds nothing: read at once (no loop over
/// its claimed elements), and the file is refused for holding no signals.
#[test]
fn a_struct_of_no_fields_and_huge_dimensions_is_read_at_once() {
    let mut f = b"MATLAB 5.0 MAT-file, Platform: test".to_vec();
    f.resize(124, b' ');
    f.extend_from_slice(&0x0100u16.to_le_bytes());
    f.extend_from_slice(b"IM");
    let mut body = Vec::new();
    let tag = |ty: u32, n: u32| [ty.to_le_bytes(), n.to_le_bytes()].concat();
    body.extend(tag(6, 8));
    body.extend([2, 0, 0, 0, 0, 0, 0, 0]);
    body.extend(tag(5, 8));
    body.extend(1_000_000_000i32.to_le_bytes());
    body.extend(1_000_000_000i32.to_le_bytes());
    body.extend(tag(1, 1));
    body.extend(b"s\0\0\0\0\0\0\0");
    body.extend((5u32 | (4 << 16)).to_le_bytes());
    body.extend(8u32.to_le_bytes());
    body.extend(tag(1, 0));
    f.extend(tag(14, body.len() as u32));
    f.extend(body);
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("empty.mat");
    std::fs::write(&p, &f).unwrap();
    // (a loop over the claimed elements would never end: the test would hang)
    let e = read_path(&p, &ReadOptions::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("`s` (1000000000×1000000000 struct)"), "{e}");
}

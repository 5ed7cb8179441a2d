//! NI TDMS: fixtures written by npTDMS (tests/fixtures/tdms, made by make_tdms.py there) read
//! back bit for bit against what npTDMS reads (its NI linear scale applied), with names,
//! `unit_string` units and fs from `wf_increment` or a time channel; multi-segment files,
//! interleaved and big-endian raw data, a segment its writer never closed; group and channel
//! choice; refusals that say what the file holds; corrupted files an error naming the file or
//! valid signals, never a panic.

use proptest::prelude::*;
use reverso::io::{read_path, ReadOptions};
use std::path::PathBuf;

mod common;
use common::{check_read, columns, corrupt, group};

fn fixture(name: &str) -> PathBuf {
    common::fixture("tdms", name)
}

fn read(name: &str, opts: &ReadOptions) -> Result<reverso::signal::Signals, String> {
    common::read_fixture("tdms", name, opts)
}

/// npTDMS's values of group Road (road_expected.csv: Python's round-trip repr of each).
fn expected() -> (Vec<String>, Vec<Vec<f64>>) {
    columns(&fixture("road_expected.csv"))
}

/// Group Road, written in two segments (the second carrying the object list over), with an
/// int16 channel under an NI linear scale: every value equals npTDMS's, bit for bit; names,
/// units, fs and the file's and group's properties.
#[test]
fn nptdms_groups_read_bit_for_bit_with_units_rate_and_scaling() {
    let s = read("road.tdms", &group("Road")).unwrap();
    let (names, cols) = expected();
    assert_eq!(s.names(), names.as_slice());
    assert_eq!(s.units(), ["m/s^2", "kN", "ustrain"]);
    assert_eq!((s.len(), s.fs()), (100, 256.0));
    for (c, col) in cols.iter().enumerate() {
        assert_eq!(s.channel(c), col.as_slice(), "channel {c}");
    }
    let meta = s.meta();
    for (k, v) in [
        ("name", "road load"),
        ("author", "lab 3"),
        ("group", "Road"),
        ("group vehicle", "test car"),
    ] {
        assert!(
            meta.iter().any(|(a, b)| a == k && b == v),
            "{k} = {v} in {meta:?}"
        );
    }
    // the other group by name and by number
    let rig = read("road.tdms", &group("Rig")).unwrap();
    assert_eq!(
        (rig.names(), rig.units()),
        (&["actuator".to_string()][..], &["mm".to_string()][..])
    );
    assert_eq!((rig.len(), rig.fs()), (40, 100.0));
    assert_eq!(rig.channel(0)[0], -1.0);
    assert_eq!(rig.channel(0)[39], 1.0);
    assert_eq!(
        read("road.tdms", &group("1")).unwrap().names(),
        ["actuator"]
    );
}

/// Two groups with data and no choice: the error lists both with their channels and rate and
/// says how to choose; a mistyped group is offered the nearest.
#[test]
fn a_file_of_several_groups_asks_which() {
    let e = read("road.tdms", &ReadOptions::default()).unwrap_err();
    assert!(e.contains("road.tdms"), "{e}");
    assert!(
        e.contains("`Road` (3 numeric channels, 100 samples at 256 Hz)")
            && e.contains("`Rig` (1 numeric channel, 40 samples at 100 Hz)")
            && e.contains("#{group: \"Road\"}")
            && e.contains("--group"),
        "{e}"
    );
    let e = read("road.tdms", &group("Raod")).unwrap_err();
    assert!(e.contains("no group `Raod` (did you mean `Road`?)"), "{e}");
}

/// `channels` picks and orders; an unknown name is refused with the list.
#[test]
fn channels_are_chosen_by_name_in_the_order_given() {
    let o = ReadOptions {
        group: Some("Road".into()),
        channels: Some(vec!["strain".into(), "wheel_fl acc".into()]),
        ..Default::default()
    };
    let s = read("road.tdms", &o).unwrap();
    let (_, cols) = expected();
    assert_eq!(s.names(), ["strain", "wheel_fl acc"]);
    assert_eq!(s.channel(0), cols[2].as_slice());
    assert_eq!(s.channel(1), cols[0].as_slice());
    let o = ReadOptions {
        group: Some("Road".into()),
        channels: Some(vec!["strian".into()]),
        ..Default::default()
    };
    let e = read("road.tdms", &o).unwrap_err();
    assert!(
        e.contains("group `Road` has no channel `strian` (did you mean `strain`?)")
            && e.contains("`wheel_fl acc`, `wheel_fr load`, `strain`"),
        "{e}"
    );
}

/// A time channel gives fs and is not a channel itself; the `fs` option overrides.
#[test]
fn a_time_channel_gives_the_rate() {
    let s = read("time.tdms", &ReadOptions::default()).unwrap();
    assert_eq!(s.names(), ["force"]);
    assert_eq!(s.units(), ["N"]);
    assert_eq!((s.len(), s.fs()), (100, 256.0));
    let o = ReadOptions {
        fs: Some(512.0),
        ..Default::default()
    };
    let s = read("time.tdms", &o).unwrap();
    assert_eq!(s.fs(), 512.0);
}

/// Two chained NI scales (a polynomial, then a linear scale fed by it) applied as npTDMS does,
/// bit for bit; a timestamp channel gives the rate (10 ms steps: 100 Hz).
#[test]
fn chained_scales_and_a_timestamp_time_base() {
    let s = read("scaled.tdms", &ReadOptions::default()).unwrap();
    let (names, cols) = columns(&fixture("scaled_expected.csv"));
    assert_eq!(s.names(), names.as_slice());
    assert_eq!(s.units(), ["bar"]);
    assert_eq!((s.len(), s.fs()), (40, 100.0));
    assert_eq!(s.channel(0), cols[0].as_slice());
}

/// A string channel is skipped and named in the header.
#[test]
fn channels_of_strings_are_skipped_and_said() {
    let s = read("strings.tdms", &ReadOptions::default()).unwrap();
    assert_eq!(s.names(), ["speed"]);
    assert_eq!(s.channel(0), [1.0, 2.0, 3.0]);
    assert_eq!((s.fs(), s.units()[0].as_str()), (2.0, "km/h"));
    assert!(
        s.meta()
            .iter()
            .any(|(k, v)| k == "skipped" && v.contains("`note` (strings)")),
        "{:?}",
        s.meta()
    );
    let o = ReadOptions {
        channels: Some(vec!["note".into()]),
        ..Default::default()
    };
    let e = read("strings.tdms", &o).unwrap_err();
    assert!(
        e.contains("`note`") && e.contains("strings, not numbers"),
        "{e}"
    );
}

/// Raw data interleaved value by value, and a big-endian segment: laid out by hand and checked
/// by npTDMS when made; the same values here.
#[test]
fn interleaved_and_big_endian_segments_read() {
    for f in ["interleaved.tdms", "big_endian.tdms"] {
        let s = read(f, &ReadOptions::default()).unwrap();
        assert_eq!(s.names(), ["a", "b"], "{f}");
        assert_eq!(s.units(), ["V", ""], "{f}");
        assert_eq!(s.fs(), 8.0, "{f}");
        assert_eq!(s.channel(0), [0.5, 1.0, 1.5, 2.0, 2.5, 3.0], "{f}");
        assert_eq!(s.channel(1), [0.0, -7.0, -14.0, -21.0, -28.0, -35.0], "{f}");
    }
}

/// A writer that stopped before closing its last segment (next-segment offset all ones, as
/// LabVIEW leaves a crashed acquisition): the whole chunks are read and the header says so; a
/// truncated file whose segment says it is longer is refused with the byte offsets.
#[test]
fn a_segment_never_closed_is_read_to_its_last_whole_chunk() {
    let mut b = std::fs::read(fixture("interleaved.tdms")).unwrap();
    b[12..20].copy_from_slice(&[0xff; 8]);
    // half a chunk more (a value of `a` without its `b`)
    b.extend_from_slice(&7.0f64.to_le_bytes());
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("crashed.tdms");
    std::fs::write(&p, &b).unwrap();
    let (s, _) = read_path(&p, &ReadOptions::default()).unwrap();
    assert_eq!(s.len(), 6);
    assert!(
        s.meta()
            .iter()
            .any(|(k, v)| k == "note" && v.contains("not closed") && v.contains("8 bytes")),
        "{:?}",
        s.meta()
    );
    let b = std::fs::read(fixture("interleaved.tdms")).unwrap();
    let p = d.path().join("cut.tdms");
    std::fs::write(&p, &b[..b.len() - 5]).unwrap();
    let e = read_path(&p, &ReadOptions::default())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("cut.tdms") && e.contains("byte 12") && e.contains("truncated"),
        "{e}"
    );
}

/// Files that are no TDMS, and a DAQmx raw data index, are refused with what to do.
#[test]
fn what_cannot_be_read_says_why() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("text.tdms");
    std::fs::write(&p, b"hello, this is no TDMS file at all").unwrap();
    let e = read_path(&p, &ReadOptions::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("not a TDMS file"), "{e}");
    // the interleaved fixture's raw data index of channel `a` made a DAQmx one
    let mut b = std::fs::read(fixture("interleaved.tdms")).unwrap();
    let at = b
        .windows(8)
        .position(|w| w == b"/'G'/'a'")
        .map_or(0, |i| i + 8);
    assert!(at > 0);
    b[at..at + 4].copy_from_slice(&0x6912_0000u32.to_le_bytes());
    let p = d.path().join("daqmx.tdms");
    std::fs::write(&p, &b).unwrap();
    let e = read_path(&p, &ReadOptions::default())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("DAQmx raw data") && e.contains("plain TDMS"),
        "{e}"
    );
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]
    /// Bytes of a valid file changed and cut: an error naming the file, or valid signals.
    #[test]
    fn corrupted_files_never_panic(
        which in 0usize..4,
        edits in proptest::collection::vec((any::<proptest::sample::Index>(), any::<u8>()), 1..6),
        cut in any::<proptest::sample::Index>(),
    ) {
        let name = ["road.tdms", "interleaved.tdms", "big_endian.tdms", "time.tdms"][which];
        let mut b = std::fs::read(fixture(name)).unwrap();
        corrupt(&mut b, edits, cut);
        check_read(&b, "corrupt.tdms");
    }
}

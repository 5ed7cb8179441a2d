//! ASAM MDF4: fixtures written by asammdf (tests/fixtures/mdf, made by make_mdf.py there) read
//! back bit for bit against what asammdf reads (conversions applied), with names, units and fs
//! from the time master; one data block, a data list of fragments, deflated and transposed
//! deflated blocks under header lists; an unsorted file laid out by hand and checked by
//! asammdf; group and channel choice; refusals that say what the file holds; corrupted files an
//! error naming the file or valid signals, never a panic.

use proptest::prelude::*;
use reverso::io::{read_path, ReadOptions};
use std::path::PathBuf;

mod common;
use common::{check_read_with, columns, corrupt, group};

fn fixture(name: &str) -> PathBuf {
    common::fixture("mdf", name)
}

fn read(name: &str, opts: &ReadOptions) -> Result<reverso::signal::Signals, String> {
    common::read_fixture("mdf", name, opts)
}

/// asammdf's values (a CSV of Python's round-trip repr of each).
fn expected(file: &str) -> (Vec<String>, Vec<Vec<f64>>) {
    columns(&fixture(file))
}

/// Both channel groups of every storage form (one DT block; a list of DT fragments; deflated
/// and transposed-deflated DZ fragments under HL lists): every value equals asammdf's, bit
/// for bit — a linear conversion of int16 counts, a rational one, value tables with and
/// without interpolation; the value-to-text channel skipped and said.
#[test]
fn asammdf_groups_read_bit_for_bit_in_every_storage_form() {
    let (road_names, road) = expected("road_expected.csv");
    let (rig_names, rig) = expected("rig_expected.csv");
    for f in ["road.mf4", "fragments.mf4", "deflate.mf4", "transposed.mf4"] {
        let s = read(f, &group("Road")).unwrap();
        assert_eq!(s.names(), road_names.as_slice(), "{f}");
        assert_eq!(s.units(), ["m/s^2", "kN", "ustrain"], "{f}");
        assert_eq!((s.len(), s.fs()), (100, 256.0), "{f}");
        for (c, col) in road.iter().enumerate() {
            assert_eq!(s.channel(c), col.as_slice(), "{f} channel {c}");
        }
        let meta = s.meta();
        assert!(
            meta.iter()
                .any(|(k, v)| k == "skipped" && v.contains("`gear` (a conversion to text)")),
            "{f}: {meta:?}"
        );
        assert!(
            meta.iter().any(|(k, v)| k == "group" && v == "0 Road"),
            "{meta:?}"
        );
        assert!(
            meta.iter().any(|(k, v)| k == "start" && v.ends_with('Z')),
            "{meta:?}"
        );
        let o = ReadOptions {
            group: Some("1".into()),
            channels: Some(rig_names.clone()),
            ..Default::default()
        };
        let s = read(f, &o).unwrap();
        assert_eq!(s.names(), rig_names.as_slice(), "{f}");
        assert_eq!(s.units(), ["mm", "degC", "%", "%"], "{f}");
        assert_eq!((s.len(), s.fs()), (40, 100.0), "{f}");
        for (c, col) in rig.iter().enumerate() {
            assert_eq!(s.channel(c), col.as_slice(), "{f} channel {c}");
        }
    }
}

/// The range-to-value channel against the standard's rule (integer raw values: lower ≤ x ≤
/// upper, else the default) — asammdf 8.8 gets it wrong, so it is not in rig_expected.csv.
#[test]
fn range_tables_follow_the_standard() {
    let o = ReadOptions {
        group: Some("Rig".into()),
        channels: Some(vec!["band".into()]),
        ..Default::default()
    };
    let s = read("road.mf4", &o).unwrap();
    // raw 0, 10, … 390: [0, 99] → 1, [100, 249] → 2, else −1
    let want: Vec<f64> = (0..40)
        .map(|k| match k * 10 {
            0..=99 => 1.0,
            100..=249 => 2.0,
            _ => -1.0,
        })
        .collect();
    assert_eq!(s.channel(0), want.as_slice());
}

/// Two groups with data and no choice: the error lists both and says how to choose; a name
/// that is no group is offered the nearest.
#[test]
fn a_file_of_several_groups_asks_which() {
    let e = read("road.mf4", &ReadOptions::default()).unwrap_err();
    assert!(e.contains("road.mf4"), "{e}");
    assert!(
        e.contains("0 `Road` (3 data channels, 100 records)")
            && e.contains("1 `Rig` (5 data channels, 40 records)")
            && e.contains("#{group: \"Road\"}")
            && e.contains("--group"),
        "{e}"
    );
    let e = read("road.mf4", &group("Rgi")).unwrap_err();
    assert!(
        e.contains("no channel group `Rgi` (did you mean `Rig`?)"),
        "{e}"
    );
    let o = ReadOptions {
        group: Some("Road".into()),
        channels: Some(vec!["gear".into()]),
        ..Default::default()
    };
    let e = read("road.mf4", &o).unwrap_err();
    assert!(
        e.contains("`gear`") && e.contains("a conversion to text, not numbers"),
        "{e}"
    );
}

/// An unsorted data group (records of two channel groups interleaved, each led by its id, as
/// loggers write while recording), laid out by hand and checked by asammdf.
#[test]
fn unsorted_records_are_sorted_by_their_ids() {
    let s = read("unsorted.mf4", &group("fast")).unwrap();
    assert_eq!(s.names(), ["speed"]);
    assert_eq!(s.units(), ["km/h"]);
    assert_eq!(s.fs(), 10.0);
    assert_eq!(s.channel(0), [0.0, 1.5, 3.0, 4.5, 6.0, 7.5]);
    let s = read("unsorted.mf4", &group("slow")).unwrap();
    assert_eq!(s.names(), ["load"]);
    assert_eq!((s.fs(), s.channel(0)), (5.0, &[-1.0, -2.0, -3.0][..]));
}

/// Not an MDF file; MDF 3; a truncated file: refused with what is wrong and where.
#[test]
fn what_cannot_be_read_says_why() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("text.mf4");
    std::fs::write(&p, vec![b'x'; 100]).unwrap();
    let e = read_path(&p, &ReadOptions::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("not an MDF file"), "{e}");
    let mut b = std::fs::read(fixture("road.mf4")).unwrap();
    b[28..30].copy_from_slice(&330u16.to_le_bytes());
    let p = d.path().join("v3.mdf");
    std::fs::write(&p, &b).unwrap();
    let e = read_path(&p, &ReadOptions::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("MDF version 3.30") && e.contains("MDF 4"), "{e}");
    let b = std::fs::read(fixture("road.mf4")).unwrap();
    let p = d.path().join("cut.mf4");
    std::fs::write(&p, &b[..b.len() / 2]).unwrap();
    let e = read_path(&p, &group("Road")).unwrap_err().to_string();
    assert!(e.contains("cut.mf4") && e.contains("byte"), "{e}");
}

/// A data list that links to itself (a corrupt file) is refused, not followed without end.
#[test]
fn a_data_list_linked_to_itself_is_refused() {
    let mut b = std::fs::read(fixture("fragments.mf4")).unwrap();
    let dl = b.windows(4).position(|w| w == b"##DL").unwrap();
    // links: next data list, then the data blocks; the first data block made the list itself
    b[dl + 32..dl + 40].copy_from_slice(&(dl as u64).to_le_bytes());
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("loop.mf4");
    std::fs::write(&p, &b).unwrap();
    let e = read_path(&p, &group("Road")).unwrap_err().to_string();
    assert!(e.contains("should be a ##DT or ##DZ block"), "{e}");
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
        let name = ["road.mf4", "fragments.mf4", "transposed.mf4", "unsorted.mf4"][which];
        let mut b = std::fs::read(fixture(name)).unwrap();
        corrupt(&mut b, edits, cut);
        check_read_with(&b, "corrupt.mf4", &group("0"));
    }
}

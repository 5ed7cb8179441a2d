//! Property tests of the RPC III reader against corrupted files: whatever bytes are changed and
//! wherever the file is cut, reading gives an error or valid `Signals` — never a panic — and never
//! more samples than the file's bytes can hold.

use proptest::prelude::*;
use reverso::io::rpc::{read, write, RpcData, RpcOptions};
use reverso::io::{ReadOptions, WriteOptions};
use reverso::signal::Signals;

fn valid_file(channels: usize, len: usize, float: bool, ppf: usize) -> Vec<u8> {
    let data: Vec<f64> = (0..channels * len)
        .map(|k| ((k * 37 % 101) as f64) - 50.0)
        .collect();
    let s = Signals::from_channel_major(
        128.0,
        (0..channels).map(|c| format!("c{c}")).collect(),
        vec!["mm".to_string(); channels],
        data,
    )
    .unwrap();
    let o = WriteOptions {
        rpc: RpcOptions {
            data: if float {
                RpcData::FloatingPoint
            } else {
                RpcData::ShortInteger
            },
            pts_per_frame: ppf,
            pts_per_group: 2 * ppf,
            date: Some("01-Jan-2026 00:00:00".into()),
            ..RpcOptions::default()
        },
        ..WriteOptions::default()
    };
    let mut out = Vec::new();
    write(&s, &mut out, &o, "RESPONSE").unwrap();
    out
}

fn check(bytes: &[u8]) {
    if let Ok(s) = read(bytes, &ReadOptions::default()) {
        // every sample came from at least two bytes of the file
        assert!(s.len() * s.channels() * 2 <= bytes.len());
        assert!(s.data().iter().all(|v| v.is_finite()));
        assert!(s.fs() > 0.0);
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(400))]

    #[test]
    fn corrupted_bytes_never_panic(
        channels in 1usize..5,
        len in 0usize..300,
        float in any::<bool>(),
        ppf in prop::sample::select(vec![4usize, 16, 64]),
        edits in prop::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..12),
    ) {
        let mut f = valid_file(channels, len, float, ppf);
        for (at, byte) in edits {
            let i = at.index(f.len());
            f[i] = byte;
        }
        check(&f);
    }

    #[test]
    fn header_text_garbage_never_panics(
        record in 0usize..12,
        garbage in "[ -~]{0,40}",
    ) {
        let mut f = valid_file(2, 100, false, 16);
        let o = record * 128 + 32;
        let g = garbage.as_bytes();
        let n = g.len().min(96);
        f[o..o + n].copy_from_slice(&g[..n]);
        check(&f);
    }

    #[test]
    fn truncation_never_panics(cut in any::<prop::sample::Index>(), float in any::<bool>()) {
        let f = valid_file(3, 500, float, 16);
        let n = cut.index(f.len() + 1);
        check(&f[..n]);
    }
}

//! Files written by Reverso follow the RPC III layout byte for byte: an independent decoder written
//! here from the specification alone (128-byte records, 512-byte blocks, data group by group with a
//! padded last group, int16 × SCALE.CHAN_n) recovers the same values Reverso's reader does.

use reverso::io::{read, write_path, WriteOptions};
use reverso::signal::Signals;
use std::collections::HashMap;

fn independent_decode(bytes: &[u8]) -> (HashMap<String, String>, Vec<Vec<f64>>) {
    let field = |b: &[u8]| {
        let end = b.iter().position(|x| *x == 0).unwrap_or(b.len());
        // RPC III text is 8-bit (Latin-1 / Windows-1252)
        b[..end]
            .iter()
            .map(|&x| x as char)
            .collect::<String>()
            .trim()
            .to_string()
    };
    let nblocks: usize = field(&bytes[128 + 32..256]).parse().unwrap();
    let nparams: usize = field(&bytes[256 + 32..384]).parse().unwrap();
    let mut h = HashMap::new();
    for i in 0..nparams {
        let r = &bytes[i * 128..(i + 1) * 128];
        h.insert(field(&r[..32]), field(&r[32..]));
    }
    // every slot after NUM_PARAMS up to the end of the header is zero
    assert!(bytes[nparams * 128..nblocks * 512].iter().all(|b| *b == 0));
    let n = |k: &str| -> usize { h[k].parse().unwrap() };
    let (ch, ppf, ppg, frames) = (
        n("CHANNELS"),
        n("PTS_PER_FRAME"),
        n("PTS_PER_GROUP"),
        n("FRAMES"),
    );
    let groups = (frames * ppf).div_ceil(ppg);
    assert_eq!(
        bytes.len(),
        nblocks * 512 + groups * ppg * ch * 2,
        "padded groups"
    );
    let mut out = vec![Vec::new(); ch];
    let mut at = nblocks * 512;
    for _ in 0..groups {
        for (c, o) in out.iter_mut().enumerate() {
            let scale: f64 = h[&format!("SCALE.CHAN_{}", c + 1)].parse().unwrap();
            for k in 0..ppg {
                let b = &bytes[at + 2 * k..at + 2 * k + 2];
                o.push(i16::from_le_bytes([b[0], b[1]]) as f64 * scale);
            }
            at += ppg * 2;
        }
    }
    for o in &mut out {
        o.truncate(frames * ppf);
    }
    (h, out)
}

#[test]
fn an_independent_reader_gets_the_same_values() {
    let d = tempfile::tempdir().unwrap();
    for (ch, len) in [(1usize, 1024usize), (3, 5000), (24, 4096)] {
        let data: Vec<f64> = (0..ch * len)
            .map(|k| ((k as f64) * 0.01).sin() * 4.0)
            .collect();
        let s = Signals::from_channel_major(
            200.0,
            (0..ch).map(|c| format!("strain {c}")).collect(),
            vec!["µm/m".to_string(); ch],
            data,
        )
        .unwrap();
        let p = d.path().join(format!("f{ch}.rsp"));
        write_path(&s, &p, &WriteOptions::default()).unwrap();
        let bytes = std::fs::read(&p).unwrap();
        let (h, values) = independent_decode(&bytes);
        assert_eq!(h["FORMAT"], "BINARY_IEEE_LITTLE_END");
        assert_eq!(h["DATA_TYPE"], "SHORT_INTEGER");
        assert_eq!(h["DESC.CHAN_1"], "strain 0");
        assert_eq!(h["DELTA_T"], "0.005");
        assert_eq!(h["UNITS.CHAN_1"], "µm/m");
        let ours = read(&p).unwrap();
        for (c, v) in values.iter().enumerate() {
            assert_eq!(&v[..len], ours.channel(c), "channel {c}");
            // the padding beyond the record is zero
            assert!(v[len..].iter().all(|x| *x == 0.0));
        }
    }
}

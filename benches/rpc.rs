//! RPC III benchmark: read and write a 32-channel record of 1e6 samples per channel (set
//! `REVERSO_BENCH_SAMPLES` to change the length) as int16 and float32, against a plain reference
//! implementation in the same run: the same layout written and read one sample at a time through
//! buffered I/O (`write_all` / `read_exact` per value), which is how the format is usually coded.
//! Both sides go from channel-major `Signals` to a file synced to disk and back; Reverso also
//! hashes every byte (SHA-256, for run provenance) on a second thread.
//!
//! Run: `cargo bench --bench rpc`.

// The reference is deliberately written the plain, index-by-index way.
#![allow(clippy::needless_range_loop)]

use reverso::io::rpc::{quantisation_steps, RpcData, RpcOptions};
use reverso::io::{read_path, write_path, ReadOptions, WriteOptions};
use reverso::signal::Signals;
use std::io::{BufReader, BufWriter, Read, Write};
use std::path::Path;
use std::time::Instant;

fn record(channels: usize, n: usize) -> Signals {
    let mut data = Vec::with_capacity(channels * n);
    for c in 0..channels {
        let w = 0.0007 * (c + 1) as f64;
        data.extend((0..n).map(|i| (3.0 * ((i as f64) * w).sin()) as f32 as f64));
    }
    Signals::from_channel_major(
        1024.0,
        (0..channels).map(|c| format!("ch{}", c + 1)).collect(),
        vec!["mm".to_string(); channels],
        data,
    )
    .unwrap()
}

fn timed<T>(f: impl FnOnce() -> T) -> (f64, T) {
    let t = Instant::now();
    let v = f();
    (t.elapsed().as_secs_f64(), v)
}

/// The reference writer: identical layout (header copied from Reverso's file so both files are
/// the same bytes), samples one `write_all` each.
fn plain_write(sig: &Signals, header: &[u8], path: &Path, int: bool) {
    let mut w = BufWriter::new(std::fs::File::create(path).unwrap());
    w.write_all(header).unwrap();
    let (ppg, len) = (2048usize, sig.len());
    let steps = quantisation_steps(sig, 32752);
    let groups = len.div_ceil(1024).div_ceil(2);
    for g in 0..groups {
        for c in 0..sig.channels() {
            let x = sig.channel(c);
            for i in g * ppg..(g + 1) * ppg {
                let v = if i < len { x[i] } else { 0.0 };
                if int {
                    let q = (v / steps[c]).round().clamp(-32752.0, 32752.0) as i16;
                    w.write_all(&q.to_le_bytes()).unwrap();
                } else {
                    w.write_all(&(v as f32).to_le_bytes()).unwrap();
                }
            }
        }
    }
    w.into_inner().unwrap().sync_all().unwrap();
}

/// The reference reader: header offset, scales and sizes given, samples one `read_exact` each.
fn plain_read(
    path: &Path,
    hdr: usize,
    ch: usize,
    len: usize,
    scales: &[f64],
    int: bool,
) -> Signals {
    let mut r = BufReader::new(std::fs::File::open(path).unwrap());
    let mut skip = vec![0u8; hdr];
    r.read_exact(&mut skip).unwrap();
    let mut data = vec![0.0; ch * len];
    let groups = len.div_ceil(1024).div_ceil(2);
    for g in 0..groups {
        for c in 0..ch {
            for i in g * 2048..(g + 1) * 2048 {
                let v = if int {
                    let mut b = [0u8; 2];
                    r.read_exact(&mut b).unwrap();
                    i16::from_le_bytes(b) as f64 * scales[c]
                } else {
                    let mut b = [0u8; 4];
                    r.read_exact(&mut b).unwrap();
                    f32::from_le_bytes(b) as f64
                };
                if i < len {
                    data[c * len + i] = v;
                }
            }
        }
    }
    Signals::from_channel_major(
        1024.0,
        (0..ch).map(|c| format!("ch{}", c + 1)).collect(),
        vec!["mm".to_string(); ch],
        data,
    )
    .unwrap()
}

fn main() {
    let n: usize = std::env::var("REVERSO_BENCH_SAMPLES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1_000_000);
    let channels = 32;
    let sig = record(channels, n);
    let dir = tempfile::tempdir().unwrap();
    println!("record: {}", sig.shape());
    for (label, data, int) in [
        ("RPC III int16", RpcData::ShortInteger, true),
        ("RPC III float32", RpcData::FloatingPoint, false),
    ] {
        let o = WriteOptions {
            rpc: RpcOptions {
                data,
                date: Some("14-Dec-2026 00:00:00".into()),
                ..RpcOptions::default()
            },
            ..WriteOptions::default()
        };
        let ours = dir.path().join(format!("{int}.rsp"));
        let (tw, _) = timed(|| write_path(&sig, &ours, &o).unwrap());
        let bytes = std::fs::read(&ours).unwrap();
        let (back, _) = read_path(&ours, &ReadOptions::default()).unwrap();
        let nb: usize = back
            .meta()
            .iter()
            .find(|(k, _)| k == "NUM_HEADER_BLOCKS")
            .unwrap()
            .1
            .parse()
            .unwrap();
        let hdr = nb * 512;
        let refp = dir.path().join(format!("{int}_ref.rsp"));
        let (twr, _) = timed(|| plain_write(&sig, &bytes[..hdr], &refp, int));
        assert_eq!(
            std::fs::read(&refp).unwrap(),
            bytes,
            "reference writes the same bytes"
        );
        let (tr, (mine, _)) = timed(|| read_path(&ours, &ReadOptions::default()).unwrap());
        let scales = quantisation_steps(&sig, 32752);
        let (trr, theirs) = timed(|| plain_read(&refp, hdr, channels, n, &scales, int));
        assert_eq!(mine.data(), theirs.data(), "both readers agree");
        let mb = bytes.len() as f64 / 1e6;
        println!(
            "{label:<16} {mb:>7.1} MB   write {:>6.3} s {:>7.1} MB/s (reference {:>6.3} s {:>7.1} MB/s, ×{:.2})   read {:>6.3} s {:>7.1} MB/s (reference {:>6.3} s {:>7.1} MB/s, ×{:.2})",
            tw, mb / tw, twr, mb / twr, twr / tw,
            tr, mb / tr, trr, mb / trr, trr / tr
        );
    }
}

//! Acquisition-format benchmark: a lab-size record — 64 channels × 1 hour at 512 Hz (1 843 200
//! samples per channel; `REVERSO_BENCH_SAMPLES` changes the length) of float64 — read from NI
//! TDMS as LabVIEW writes it (one segment a second, the metadata only in the first, the later
//! segments repeating its layout) and from ASAM MDF4 as asammdf and loggers write it (sorted
//! records of a time master and the 64 channels, in 4 MiB `##DT` fragments under a `##DL`
//! list), each timed against a plain reference in the same run: the same bytes read with
//! `std::fs::read` and decoded by a loop that knows the layout in advance — the floor a reader
//! that checks nothing would reach. The ratio is printed, with each reader's peak resident
//! memory above what the process held before (`VmHWM`) over the bytes of the record it returns.
//!
//! Run: `cargo bench --bench acquisition`.

mod common;
use common::{peak_rss, reset_peak, rss};
use reverso::io::{read_path, ReadOptions};
use std::io::Write;
use std::path::Path;
use std::time::Instant;

const CHANNELS: usize = 64;
const FS: usize = 512;

fn value(c: usize, i: usize) -> f64 {
    (0.5 * (i as f64 * 0.001 * (c + 1) as f64).sin()) as f32 as f64
}

fn tdms_string(out: &mut Vec<u8>, s: &str) {
    out.extend_from_slice(&(s.len() as u32).to_le_bytes());
    out.extend_from_slice(s.as_bytes());
}

/// A TDMS file of `n` samples per channel, one segment per second.
fn write_tdms(path: &Path, n: usize) {
    let mut f = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    let mut at = 0;
    let mut first = true;
    while at < n {
        let len = FS.min(n - at);
        let mut meta = Vec::new();
        // the first segment lists the objects; so does a shorter last one (its counts differ)
        let listed = first || len != FS;
        if listed {
            meta.extend_from_slice(&(CHANNELS as u32 + 2).to_le_bytes());
            tdms_string(&mut meta, "/");
            meta.extend_from_slice(&0xFFFF_FFFFu32.to_le_bytes());
            meta.extend_from_slice(&0u32.to_le_bytes());
            tdms_string(&mut meta, "/'road'");
            meta.extend_from_slice(&0xFFFF_FFFFu32.to_le_bytes());
            meta.extend_from_slice(&0u32.to_le_bytes());
            for c in 0..CHANNELS {
                tdms_string(&mut meta, &format!("/'road'/'ch{}'", c + 1));
                meta.extend_from_slice(&20u32.to_le_bytes());
                meta.extend_from_slice(&10u32.to_le_bytes());
                meta.extend_from_slice(&1u32.to_le_bytes());
                meta.extend_from_slice(&(len as u64).to_le_bytes());
                if first {
                    meta.extend_from_slice(&2u32.to_le_bytes());
                    tdms_string(&mut meta, "wf_increment");
                    meta.extend_from_slice(&10u32.to_le_bytes());
                    meta.extend_from_slice(&(1.0 / FS as f64).to_le_bytes());
                    tdms_string(&mut meta, "unit_string");
                    meta.extend_from_slice(&0x20u32.to_le_bytes());
                    tdms_string(&mut meta, "m/s^2");
                } else {
                    meta.extend_from_slice(&0u32.to_le_bytes());
                }
            }
        }
        let raw = len * CHANNELS * 8;
        let toc: u32 =
            if listed { (1 << 1) | (1 << 3) } else { 1 << 3 } | if first { 1 << 2 } else { 0 };
        f.write_all(b"TDSm").unwrap();
        f.write_all(&toc.to_le_bytes()).unwrap();
        f.write_all(&4713u32.to_le_bytes()).unwrap();
        f.write_all(&((meta.len() + raw) as u64).to_le_bytes())
            .unwrap();
        f.write_all(&(meta.len() as u64).to_le_bytes()).unwrap();
        f.write_all(&meta).unwrap();
        let mut buf = Vec::with_capacity(raw);
        for c in 0..CHANNELS {
            for i in at..at + len {
                buf.extend_from_slice(&value(c, i).to_le_bytes());
            }
        }
        f.write_all(&buf).unwrap();
        at += len;
        first = false;
    }
    f.into_inner().unwrap().sync_all().unwrap();
}

/// The reference TDMS reader: the file read whole, each segment's lead-in skipped, its channel
/// blocks copied out by a loop that knows the layout.
fn plain_tdms(path: &Path, n: usize) -> Vec<f64> {
    let b = std::fs::read(path).unwrap();
    let mut out = vec![0.0; CHANNELS * n];
    let (mut pos, mut at) = (0, 0);
    while pos < b.len() {
        let next = u64::from_le_bytes(b[pos + 12..pos + 20].try_into().unwrap()) as usize;
        let raw = u64::from_le_bytes(b[pos + 20..pos + 28].try_into().unwrap()) as usize;
        let start = pos + 28 + raw;
        let len = (next - raw) / (CHANNELS * 8);
        for c in 0..CHANNELS {
            let src = &b[start + c * len * 8..start + (c + 1) * len * 8];
            for (k, v) in src.chunks_exact(8).enumerate() {
                out[c * n + at + k] = f64::from_le_bytes(v.try_into().unwrap());
            }
        }
        at += len;
        pos += 28 + next;
    }
    out
}

fn block(out: &mut Vec<u8>, id: &[u8; 4], links: &[u64], data: &[u8]) {
    out.extend_from_slice(id);
    out.extend_from_slice(&[0; 4]);
    out.extend_from_slice(&((24 + 8 * links.len() + data.len()) as u64).to_le_bytes());
    out.extend_from_slice(&(links.len() as u64).to_le_bytes());
    for l in links {
        out.extend_from_slice(&l.to_le_bytes());
    }
    out.extend_from_slice(data);
    while !out.len().is_multiple_of(8) {
        out.push(0);
    }
}

/// Bytes of a TX block of `s`.
fn tx_len(s: &str) -> usize {
    (24 + s.len() + 1).div_ceil(8) * 8
}

/// Bytes of a record: the time master and the channels.
const RECORD: usize = (CHANNELS + 1) * 8;
/// Records per DT fragment (about 4 MiB).
const PER_FRAGMENT: usize = (4 << 20) / RECORD;

/// An MDF4 file of `n` records in DT fragments under one DL; returns where the first DT lies.
fn write_mdf(path: &Path, n: usize) -> usize {
    let names: Vec<String> = std::iter::once("time".to_string())
        .chain((0..CHANNELS).map(|c| format!("ch{}", c + 1)))
        .collect();
    let fragments = n.div_ceil(PER_FRAGMENT);
    // the layout: ID, HD, DG, CG, the CNs with their TXs, the DL, the DTs
    let (hd, dg) = (64u64, 64 + 24 + 6 * 8 + 32);
    let cg = dg + 24 + 4 * 8 + 8;
    let cn0 = cg + 24 + 6 * 8 + 32;
    let cn_len = 24 + 8 * 8 + 72;
    let mut at = cn0;
    let mut cn_at = Vec::new();
    for nm in &names {
        cn_at.push(at);
        at += (cn_len + tx_len(nm)) as u64;
    }
    let dl = at;
    let dl_len = 24 + 8 * (fragments + 1) + 16;
    let mut dt_at = Vec::new();
    let mut a = dl + dl_len as u64;
    for k in 0..fragments {
        dt_at.push(a);
        let recs = PER_FRAGMENT.min(n - k * PER_FRAGMENT);
        a += (24 + recs * RECORD).div_ceil(8) as u64 * 8;
    }
    let mut out = Vec::new();
    out.extend_from_slice(b"MDF     4.10    reverso \0\0\0\0");
    out.extend_from_slice(&410u16.to_le_bytes());
    out.resize(64, 0);
    let mut hd_data = Vec::new();
    hd_data.extend_from_slice(&1_700_000_000_000_000_000u64.to_le_bytes());
    hd_data.extend_from_slice(&[0; 24]);
    block(&mut out, b"##HD", &[dg, 0, 0, 0, 0, 0], &hd_data);
    assert_eq!(out.len() as u64, dg);
    let _ = hd;
    block(&mut out, b"##DG", &[0, cg, dl, 0], &[0; 8]);
    let mut cg_data = Vec::new();
    cg_data.extend_from_slice(&0u64.to_le_bytes());
    cg_data.extend_from_slice(&(n as u64).to_le_bytes());
    cg_data.extend_from_slice(&[0; 8]);
    cg_data.extend_from_slice(&(RECORD as u32).to_le_bytes());
    cg_data.extend_from_slice(&0u32.to_le_bytes());
    block(&mut out, b"##CG", &[0, cn0, 0, 0, 0, 0], &cg_data);
    for (k, nm) in names.iter().enumerate() {
        let next = cn_at.get(k + 1).copied().unwrap_or(0);
        let tx = cn_at[k] + cn_len as u64;
        let mut d = vec![if k == 0 { 2 } else { 0 }, if k == 0 { 1 } else { 0 }, 4, 0];
        d.extend_from_slice(&((k * 8) as u32).to_le_bytes());
        d.extend_from_slice(&64u32.to_le_bytes());
        d.extend_from_slice(&[0; 12]);
        d.extend_from_slice(&[0; 48]);
        block(&mut out, b"##CN", &[next, 0, tx, 0, 0, 0, 0, 0], &d);
        let mut t = nm.as_bytes().to_vec();
        t.push(0);
        block(&mut out, b"##TX", &[], &t);
    }
    assert_eq!(out.len() as u64, dl);
    let mut links = vec![0u64];
    links.extend_from_slice(&dt_at);
    let mut d = vec![1, 0, 0, 0];
    d.extend_from_slice(&(fragments as u32).to_le_bytes());
    d.extend_from_slice(&((PER_FRAGMENT * RECORD) as u64).to_le_bytes());
    block(&mut out, b"##DL", &links, &d);
    let mut f = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    f.write_all(&out).unwrap();
    for k in 0..fragments {
        let (i0, recs) = (k * PER_FRAGMENT, PER_FRAGMENT.min(n - k * PER_FRAGMENT));
        let mut b = Vec::with_capacity(24 + recs * RECORD + 8);
        block(&mut b, b"##DT", &[], &[]);
        b.truncate(24);
        b[8..16].copy_from_slice(&((24 + recs * RECORD) as u64).to_le_bytes());
        for i in i0..i0 + recs {
            b.extend_from_slice(&(i as f64 / FS as f64).to_le_bytes());
            for c in 0..CHANNELS {
                b.extend_from_slice(&value(c, i).to_le_bytes());
            }
        }
        while !b.len().is_multiple_of(8) {
            b.push(0);
        }
        f.write_all(&b).unwrap();
    }
    f.into_inner().unwrap().sync_all().unwrap();
    dt_at[0] as usize
}

/// The reference MDF4 reader: the file read whole, the fragments' records decoded by a loop
/// that knows their offsets.
fn plain_mdf(path: &Path, n: usize, first_dt: usize) -> Vec<f64> {
    let b = std::fs::read(path).unwrap();
    let mut out = vec![0.0; CHANNELS * n];
    let (mut pos, mut i) = (first_dt, 0);
    while i < n {
        let len = u64::from_le_bytes(b[pos + 8..pos + 16].try_into().unwrap()) as usize;
        let recs = (len - 24) / RECORD;
        for r in 0..recs {
            let rec = &b[pos + 24 + r * RECORD..pos + 24 + (r + 1) * RECORD];
            for c in 0..CHANNELS {
                let v = &rec[8 * (c + 1)..8 * (c + 2)];
                out[c * n + i + r] = f64::from_le_bytes(v.try_into().unwrap());
            }
        }
        i += recs;
        pos += len.div_ceil(8) * 8;
    }
    out
}

fn timed<T>(f: impl FnOnce() -> T) -> (f64, u64, T) {
    let before = rss();
    reset_peak();
    let t = Instant::now();
    let v = f();
    let s = t.elapsed().as_secs_f64();
    (s, peak_rss().saturating_sub(before), v)
}

/// One line of the table: (seconds, peak bytes) of ours and of the plain decoder.
fn row(what: &str, ours: (f64, u64), plain: (f64, u64), record: f64) {
    println!(
        "{:<44} {:>9.2} {:>9.2} {:>7.2} {:>13.2} {:>13.2}",
        what,
        ours.0,
        plain.0,
        ours.0 / plain.0,
        ours.1 as f64 / record,
        plain.1 as f64 / record
    );
}

fn main() {
    let n: usize = std::env::var("REVERSO_BENCH_SAMPLES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(3600 * FS);
    let dir = tempfile::tempdir().unwrap();
    let record = (CHANNELS * n * 8) as f64;
    println!(
        "{CHANNELS} channels × {n} samples of float64 ({:.0} MB of record), best of 1",
        record / 1e6
    );
    println!(
        "{:<44} {:>9} {:>9} {:>7} {:>13} {:>13}",
        "format", "ours s", "plain s", "ratio", "ours peak/rec", "plain peak/rec"
    );
    let p = dir.path().join("road.tdms");
    write_tdms(&p, n);
    let bytes = std::fs::metadata(&p).unwrap().len();
    let (tp, mp, plain) = timed(|| plain_tdms(&p, n));
    let (to, mo, ours) = timed(|| read_path(&p, &ReadOptions::default()).unwrap().0);
    assert_eq!(ours.data(), plain.as_slice());
    drop((plain, ours));
    row(
        &format!(
            "TDMS, {} segments, {:.0} MB",
            n.div_ceil(FS),
            bytes as f64 / 1e6
        ),
        (to, mo),
        (tp, mp),
        record,
    );
    std::fs::remove_file(&p).unwrap();
    let p = dir.path().join("road.mf4");
    let first_dt = write_mdf(&p, n);
    let bytes = std::fs::metadata(&p).unwrap().len();
    let (tp, mp, plain) = timed(|| plain_mdf(&p, n, first_dt));
    let (to, mo, ours) = timed(|| read_path(&p, &ReadOptions::default()).unwrap().0);
    assert_eq!(ours.data(), plain.as_slice());
    assert_eq!(ours.fs(), FS as f64);
    row(
        &format!(
            "MDF4, {} DT fragments, {:.0} MB",
            n.div_ceil(PER_FRAGMENT),
            bytes as f64 / 1e6
        ),
        (to, mo),
        (tp, mp),
        record,
    );
}

//! I/O benchmark: read and write a 64-channel record of 1e6 samples per channel (set
//! `REVERSO_BENCH_SAMPLES` to change the length) as CSV and WAV (32-bit float and 16-bit), timed
//! against plain reference implementations in the same run — hound's per-sample writer and reader
//! for WAV, the csv crate's per-record writer and reader for CSV — and the ratio printed.
//!
//! Both sides produce the same thing: a file synced to disk from channel-major `Signals`, and
//! channel-major `Signals` from a file. Reverso also computes the SHA-256 of every file it reads or
//! writes (run provenance), on a second thread; the references do not.
//!
//! Memory: each reader's peak resident memory above what the process held before the read
//! (`VmHWM`, reset before each read), over the bytes of the samples it returns — the record itself
//! is 1.00; the rest is what reading cost beyond it. RPC III (int16) is measured beside CSV and WAV.
//!
//! Run: `cargo bench --bench io`.

mod common;
use common::{peak_rss, reset_peak, rss};
use reverso::io::{read_path, write_path, ReadOptions, WavSample, WriteOptions};
use reverso::signal::Signals;
use std::path::Path;
use std::time::Instant;

fn record(channels: usize, n: usize) -> Signals {
    let mut data = Vec::with_capacity(channels * n);
    for c in 0..channels {
        let w = 0.001 * (c + 1) as f64;
        data.extend((0..n).map(|i| (0.5 * ((i as f64) * w).sin()) as f32 as f64));
    }
    Signals::from_channel_major(
        1024.0,
        (0..channels).map(|c| format!("ch{}", c + 1)).collect(),
        vec![String::new(); channels],
        data,
    )
    .unwrap()
}

fn best_of<T>(runs: usize, mut f: impl FnMut() -> T) -> (f64, T) {
    let mut best = f64::INFINITY;
    let mut last = None;
    for _ in 0..runs {
        let t = Instant::now();
        let v = f();
        best = best.min(t.elapsed().as_secs_f64());
        last = Some(v);
    }
    (best, last.unwrap())
}

fn fresh(dir: &Path, name: &str) -> std::path::PathBuf {
    let p = dir.join(name);
    let _ = std::fs::remove_file(&p);
    p
}

fn hound_write_f32(sig: &Signals, path: &Path) {
    let spec = hound::WavSpec {
        channels: sig.channels() as u16,
        sample_rate: sig.fs() as u32,
        bits_per_sample: 32,
        sample_format: hound::SampleFormat::Float,
    };
    let mut bw = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    {
        let mut w = hound::WavWriter::new(&mut bw, spec).unwrap();
        let chans: Vec<&[f64]> = sig.iter_channels().collect();
        for i in 0..sig.len() {
            for c in &chans {
                w.write_sample(c[i] as f32).unwrap();
            }
        }
        w.finalize().unwrap();
    }
    bw.into_inner().unwrap().sync_all().unwrap();
}

fn channel_major(interleaved: Vec<f64>, ch: usize, fs: f64) -> Signals {
    let frames = interleaved.len() / ch;
    let mut data = vec![0.0; interleaved.len()];
    for (f, frame) in interleaved.chunks_exact(ch).enumerate() {
        for (c, v) in frame.iter().enumerate() {
            data[c * frames + f] = *v;
        }
    }
    Signals::from_channel_major(
        fs,
        (0..ch).map(|c| format!("ch{}", c + 1)).collect(),
        vec![String::new(); ch],
        data,
    )
    .unwrap()
}

fn hound_read_f32(path: &Path) -> Signals {
    let mut r = hound::WavReader::open(path).unwrap();
    let spec = r.spec();
    let v: Vec<f64> = r.samples::<f32>().map(|s| s.unwrap() as f64).collect();
    channel_major(v, spec.channels as usize, spec.sample_rate as f64)
}

fn csv_write_plain(sig: &Signals, path: &Path) {
    let mut w = csv::Writer::from_path(path).unwrap();
    w.write_record(sig.names()).unwrap();
    let chans: Vec<&[f64]> = sig.iter_channels().collect();
    for i in 0..sig.len() {
        let row: Vec<String> = chans.iter().map(|c| c[i].to_string()).collect();
        w.write_record(&row).unwrap();
    }
    w.flush().unwrap();
    std::fs::File::open(path).unwrap().sync_all().unwrap();
}

/// The csv crate's reader over the file Reverso wrote (its `# fs:` line a comment, its time
/// column parsed and dropped), into one interleaved vector, then channel-major.
fn csv_read_plain(path: &Path, fs: f64) -> Signals {
    let mut r = csv::ReaderBuilder::new()
        .comment(Some(b'#'))
        .from_path(path)
        .unwrap();
    let ch = r.headers().unwrap().len() - 1;
    let mut out = Vec::new();
    for rec in r.records() {
        for (i, f) in rec.unwrap().iter().enumerate() {
            let v = f.parse::<f64>().unwrap();
            if i > 0 {
                out.push(v);
            }
        }
    }
    channel_major(out, ch, fs)
}

fn report(what: &str, bytes: u64, ours: f64, reference: f64) {
    let mb = bytes as f64 / 1e6;
    println!(
        "{what:<28} {:>9.1} MB  reverso {:>7.3} s {:>8.1} MB/s   reference {:>7.3} s {:>8.1} MB/s   speed-up ×{:.2}",
        mb,
        ours,
        mb / ours,
        reference,
        mb / reference,
        reference / ours
    );
}

/// Reads `path` once and prints the peak memory above the process's before it, per sample byte
/// (the record returned included), for Reverso's reader and the reference's.
fn memory(what: &str, ours: &dyn Fn() -> Signals, reference: Option<&dyn Fn() -> Signals>) {
    let peak_of = |f: &dyn Fn() -> Signals| {
        reset_peak();
        let before = rss();
        let sig = f();
        let extra = peak_rss().saturating_sub(before) as f64;
        let bytes = (sig.data().len() * 8) as f64;
        drop(sig);
        extra / bytes
    };
    let ratio = peak_of(ours);
    match reference {
        Some(r) => println!(
            "{what:<28} peak memory / samples: reverso {ratio:.2}   reference {:.2}",
            peak_of(r)
        ),
        None => println!("{what:<28} peak memory / samples: reverso {ratio:.2}"),
    }
}

fn main() {
    let n: usize = std::env::var("REVERSO_BENCH_SAMPLES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1_000_000);
    let channels = 64;
    let dir = tempfile::tempdir().unwrap();
    let sig = record(channels, n);
    println!("record: {} ({} samples in all)", sig.shape(), channels * n);

    // WAV, 32-bit float
    let float = WriteOptions::default();
    let (t_w, _) = best_of(3, || {
        write_path(&sig, &fresh(dir.path(), "a.wav"), &float).unwrap()
    });
    let (t_wr, _) = best_of(3, || hound_write_f32(&sig, &fresh(dir.path(), "ref.wav")));
    let bytes = std::fs::metadata(dir.path().join("a.wav")).unwrap().len();
    report("WAV float32 write", bytes, t_w, t_wr);
    let (t_r, back) = best_of(3, || {
        read_path(&dir.path().join("a.wav"), &ReadOptions::default()).unwrap()
    });
    assert_eq!(back.0.data(), sig.data());
    let (t_rr, v) = best_of(3, || hound_read_f32(&dir.path().join("a.wav")));
    assert_eq!(v.data(), sig.data());
    report("WAV float32 read", bytes, t_r, t_rr);
    drop((back, v));
    let a_wav = dir.path().join("a.wav");
    memory(
        "WAV float32 read",
        &|| read_path(&a_wav, &ReadOptions::default()).unwrap().0,
        Some(&|| hound_read_f32(&a_wav)),
    );

    // WAV, 16-bit integer
    let int16 = WriteOptions {
        wav_sample: WavSample::Int(16),
        ..WriteOptions::default()
    };
    let (t_w, _) = best_of(3, || {
        write_path(&sig, &fresh(dir.path(), "b.wav"), &int16).unwrap()
    });
    let bytes16 = std::fs::metadata(dir.path().join("b.wav")).unwrap().len();
    let (t_r, _) = best_of(3, || {
        read_path(&dir.path().join("b.wav"), &ReadOptions::default()).unwrap()
    });
    println!(
        "{:<28} {:>9.1} MB  write {:>7.3} s {:>8.1} MB/s   read {:>7.3} s {:>8.1} MB/s",
        "WAV int16",
        bytes16 as f64 / 1e6,
        t_w,
        bytes16 as f64 / 1e6 / t_w,
        t_r,
        bytes16 as f64 / 1e6 / t_r
    );

    let b_wav = dir.path().join("b.wav");
    memory(
        "WAV int16 read",
        &|| read_path(&b_wav, &ReadOptions::default()).unwrap().0,
        None,
    );

    // RPC III, int16 (the default) and float32
    let (t_w, _) = best_of(1, || {
        write_path(&sig, &fresh(dir.path(), "a.rsp"), &WriteOptions::default()).unwrap()
    });
    let rsp = dir.path().join("a.rsp");
    let rsp_bytes = std::fs::metadata(&rsp).unwrap().len();
    let (t_r, back) = best_of(3, || read_path(&rsp, &ReadOptions::default()).unwrap());
    assert_eq!(back.0.shape(), sig.shape());
    drop(back);
    println!(
        "{:<28} {:>9.1} MB  write {:>7.3} s {:>8.1} MB/s   read {:>7.3} s {:>8.1} MB/s",
        "RPC III int16",
        rsp_bytes as f64 / 1e6,
        t_w,
        rsp_bytes as f64 / 1e6 / t_w,
        t_r,
        rsp_bytes as f64 / 1e6 / t_r
    );
    memory(
        "RPC III int16 read",
        &|| read_path(&rsp, &ReadOptions::default()).unwrap().0,
        None,
    );
    let _ = std::fs::remove_file(&rsp);

    // CSV (one pass each: the files are large)
    let (t_w, _) = best_of(1, || {
        write_path(&sig, &fresh(dir.path(), "a.csv"), &WriteOptions::default()).unwrap()
    });
    let csv_bytes = std::fs::metadata(dir.path().join("a.csv")).unwrap().len();
    let (t_wr, _) = best_of(1, || csv_write_plain(&sig, &fresh(dir.path(), "ref.csv")));
    report("CSV write", csv_bytes, t_w, t_wr);
    let (t_r, back) = best_of(1, || {
        read_path(&dir.path().join("a.csv"), &ReadOptions::default()).unwrap()
    });
    assert_eq!(back.0.data(), sig.data());
    let (t_rr, v) = best_of(1, || csv_read_plain(&dir.path().join("a.csv"), sig.fs()));
    assert_eq!(v.data(), sig.data());
    report("CSV read", csv_bytes, t_r, t_rr);
    drop((back, v));
    let a_csv = dir.path().join("a.csv");
    memory(
        "CSV read",
        &|| read_path(&a_csv, &ReadOptions::default()).unwrap().0,
        Some(&|| csv_read_plain(&a_csv, sig.fs())),
    );
}

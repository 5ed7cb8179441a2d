//! Journal benchmark at lab size: one play of 64 channels × 1 hour at 512 Hz (1 843 200 samples
//! per channel; set `REVERSO_BENCH_SAMPLES` to change it) through `rig::journal::Journaled`,
//! against a plain reference in the same run, with the ratio printed.
//!
//! - **record**: a play journaled as it happens — the drive and the response written bit-exact
//!   (atomically, synced, SHA-256 on the fly) and the journal line appended — against the
//!   reference: both written as raw little-endian f64 with `std::fs::write` and synced.
//! - **replay**: the same play on a resumed run — the drive hashed and compared, the recorded
//!   response read, its SHA-256 checked and decoded — against the reference: both raw files read
//!   back with `std::fs::read`.
//!
//! The rig is an identity (the response is the drive), so only the journal is timed. Peak RSS
//! (VmHWM, reset before each phase) is printed against the record's size.
//!
//! Run: `cargo bench --bench journal`.

use reverso::rig::journal::{Journal, Journaled};
use reverso::rig::{Rig, RigError, SharedRig};
use reverso::signal::Signals;
use std::cell::RefCell;
use std::io::Write;
use std::rc::Rc;
use std::time::Instant;

struct Identity {
    channels: usize,
    fs: f64,
}

impl Rig for Identity {
    fn describe(&self) -> String {
        "identity".into()
    }
    fn inputs(&self) -> usize {
        self.channels
    }
    fn outputs(&self) -> usize {
        self.channels
    }
    fn fs(&self) -> f64 {
        self.fs
    }
    fn play(&mut self, drive: &Signals) -> Result<Signals, RigError> {
        Ok(drive.clone())
    }
}

fn record(channels: usize, n: usize) -> Signals {
    let mut data = Vec::with_capacity(channels * n);
    for c in 0..channels {
        let w = 0.001 * (c + 1) as f64;
        data.extend((0..n).map(|i| 0.5 * ((i as f64) * w).sin()));
    }
    Signals::from_channel_major(
        512.0,
        (0..channels).map(|c| format!("ch{}", c + 1)).collect(),
        vec!["mm".into(); channels],
        data,
    )
    .unwrap()
}

fn peak_rss_mb() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmHWM:"))
                .and_then(|l| l.split_whitespace().nth(1)?.parse::<f64>().ok())
        })
        .map_or(f64::NAN, |kb| kb / 1024.0)
}

/// Resets the peak RSS to the current RSS (Linux: `echo 5 > /proc/self/clear_refs`), so that
/// each phase's peak is its own.
fn reset_peak() {
    let _ = std::fs::write("/proc/self/clear_refs", "5");
}

fn raw_write(sig: &Signals, path: &std::path::Path) {
    let mut f = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    for v in sig.data() {
        f.write_all(&v.to_le_bytes()).unwrap();
    }
    f.into_inner().unwrap().sync_all().unwrap();
}

fn main() {
    let n: usize = std::env::var("REVERSO_BENCH_SAMPLES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1_843_200);
    let channels = 64;
    let sig = record(channels, n);
    let mb = sig.data().len() as f64 * 8.0 / (1024.0 * 1024.0);
    println!(
        "journal: {channels} channels × {n} samples ({mb:.0} MiB a record), peak RSS after \
         making it {:.0} MiB",
        peak_rss_mb()
    );
    let dir = tempfile::tempdir_in(std::env::temp_dir()).unwrap();
    let run = dir.path().join("run");
    std::fs::create_dir(&run).unwrap();
    let rig = || -> SharedRig {
        Rc::new(RefCell::new(Box::new(Identity {
            channels,
            fs: 512.0,
        })))
    };

    // reference: raw f64, drive and response
    let t = Instant::now();
    raw_write(&sig, &dir.path().join("ref_drive.f64"));
    raw_write(&sig, &dir.path().join("ref_response.f64"));
    let ref_write = t.elapsed().as_secs_f64();

    reset_peak();
    let t = Instant::now();
    let j = Rc::new(RefCell::new(Journal::open(&run).unwrap()));
    let mut r = Journaled::new(rig(), j.clone());
    let y = r.play(&sig).unwrap();
    let record_s = t.elapsed().as_secs_f64();
    assert_eq!(y.len(), n);
    drop(y);
    let rss_record = peak_rss_mb();

    let t = Instant::now();
    let a = std::fs::read(dir.path().join("ref_drive.f64")).unwrap();
    let b = std::fs::read(dir.path().join("ref_response.f64")).unwrap();
    let ref_read = t.elapsed().as_secs_f64();
    assert_eq!(a.len(), b.len());
    drop((a, b));

    reset_peak();
    let t = Instant::now();
    let j = Rc::new(RefCell::new(Journal::open(&run).unwrap()));
    let mut r = Journaled::new(rig(), j.clone());
    let y = r.play(&sig).unwrap();
    let replay_s = t.elapsed().as_secs_f64();
    assert_eq!(j.borrow().replayed(), 1);
    assert!(
        y.data() == sig.data(),
        "the recorded response comes back bit-exact"
    );
    let rss_replay = peak_rss_mb();

    println!(
        "record (drive + response, SHA-256, synced, journal line): {record_s:.2} s against raw \
         write {ref_write:.2} s: ×{:.2}",
        record_s / ref_write
    );
    println!(
        "replay (hash the drive, read + check + decode the response): {replay_s:.2} s against raw \
         read {ref_read:.2} s: ×{:.2}",
        replay_s / ref_read
    );
    println!(
        "peak RSS while recording {rss_record:.0} MiB, while replaying {rss_replay:.0} MiB \
         ({:.1} × / {:.1} × the record, which the caller holds; replaying makes the response)",
        rss_record / mb,
        rss_replay / mb
    );
}

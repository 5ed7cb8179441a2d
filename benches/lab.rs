//! The whole chain at lab size, each step's wall time and the peak resident memory over the
//! data size (one record: every drive channel over the whole record, 8 bytes a sample):
//!
//! excitation → play on a virtual rig → order scan (6, 8, 10) → identification (order 10, full
//! order, least squares) →
//! the optimal drive (norm-optimal inverse of the identified difference equations) → 3
//! norm-optimal ILC corrections on the rig (the plays journaled to files, as in a campaign, so
//! that only the latest stays in memory) → the report (report.md and its pictures).
//!
//! The default is the quick case, 16 × 16 over 5 minutes at 512 Hz (1.5e5 samples per
//! channel); `REVERSO_BENCH_LAB_CHANNELS=64 REVERSO_BENCH_LAB_SAMPLES=1843200` runs the lab's
//! largest job (64 channels × 1 hour at 512 Hz). Goals on a 2-core machine at lab size: the
//! whole chain ≤ 15 min, peak RSS ≤ 4 × the data, the memory of the loop flat in the iteration
//! count (the loop's peak after the third correction against its peak after the first, printed).
//!
//! Reference in the same run: the rig's play as its state-space form (the dense kernel, what the
//! rig ran before it played its difference equations) on a tenth of the record, the ratio
//! printed. Run: `cargo bench --bench lab`.

use reverso::excite::{random, RandomSpec};
use reverso::ident::{arx, ArxOptions};
use reverso::invert::optimal::{OptimalInverse, OptimalOptions};
use reverso::invert::Inverse;
use reverso::iterate::{iterate, IterateOptions};
use reverso::model::Kind;
use reverso::report::summary::{write, ModelSummary, ReportInput};
use reverso::rig::{LinearRig, Rig};
use std::time::Instant;

mod common;
use common::{peak_rss, reset_peak, rig_like_set, rss};

fn env(name: &str, default: usize) -> usize {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

/// Times one step and prints its wall time and peak RSS over the data size.
struct Steps {
    data: f64,
    start: Instant,
    rows: Vec<(String, f64, f64)>,
}

impl Steps {
    fn step<T>(&mut self, what: &str, f: impl FnOnce() -> T) -> T {
        reset_peak();
        let t = Instant::now();
        let v = f();
        let secs = t.elapsed().as_secs_f64();
        let peak = peak_rss() as f64 / self.data;
        println!(
            "  {what:<44} {secs:>8.1} s   peak RSS {peak:>5.2} × the data   (resident now {:.2} ×)",
            rss() as f64 / self.data
        );
        self.rows.push((what.to_string(), secs, peak));
        v
    }
}

fn main() {
    // as the reverso binary does (src/main.rs): buffers of 1 MiB and more are mapped and
    // unmapped whole, so that a freed record goes back to the system
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 1 << 20);
    }
    let m = env("REVERSO_BENCH_LAB_CHANNELS", 16);
    let n = env("REVERSO_BENCH_LAB_SAMPLES", 153_600);
    let fs = 512.0;
    let data = (m * n * 8) as f64;
    println!(
        "lab chain: {m} drives × {m} responses, N = {n} samples per channel at {fs} Hz ({:.1} \
         min), one record {:.0} MB",
        n as f64 / fs / 60.0,
        data / 1e6
    );
    let mut s = Steps {
        data,
        start: Instant::now(),
        rows: Vec::new(),
    };
    // the rig: a rig-like set of difference equations of order 4 (each drive mainly on its own
    // response), identified at order 10 as a lab would ("full order", sec. 6.2.3)
    let mut truth = rig_like_set(m, 4, 11);
    truth.fs = fs;
    // transducer noise of 0.2 % of the responses' RMS (about 1 here), as a lab measures
    let noise = reverso::rig::Transducers {
        noise: vec![2e-3],
        quantisation: vec![],
        seed: 5,
    };
    let mut rig = LinearRig::from_arx(truth.clone())
        .unwrap()
        .with_transducers(noise)
        .unwrap();
    // the identification excitation covers the road's band (0.5–100 Hz) with margin, as a lab
    // excites: corrections are band-limited to the desired band widened by half an octave
    let spec = |band, seed| RandomSpec::flat(m, fs, n as f64 / fs, band, 1.0, seed, 1.0);
    let x = s.step("excitation (band-limited random)", || {
        random(&spec((0.2, 200.0), 1)).unwrap()
    });
    let y = s.step("play on the virtual rig", || rig.play(&x).unwrap());
    println!(
        "    response RMS {:.3} (mean over channels)",
        y.rms().iter().sum::<f64>() / m as f64
    );
    // the reference: the same rig in state-space form on a tenth of the record
    {
        let tenth = n / 10;
        let part = x.slice_samples(0, tenth).unwrap();
        let (ss, _) = truth.to_state_space().unwrap();
        let mut dense = LinearRig::new(ss);
        let t = Instant::now();
        let a = dense.play(&part).unwrap();
        let t_dense = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let b = LinearRig::from_arx(truth.clone())
            .unwrap()
            .play(&part)
            .unwrap();
        let t_arx = t.elapsed().as_secs_f64();
        let gap = a
            .data()
            .iter()
            .zip(b.data())
            .fold(0.0f64, |g, (p, q)| g.max((p - q).abs()));
        println!(
            "    reference on a tenth: state-space play {t_dense:.2} s, difference equations \
             {t_arx:.2} s (× {:.2}; they agree to {gap:.1e})",
            t_dense / t_arx
        );
    }
    let rows = s.step("order scan (6, 8, 10; 20 % validation)", || {
        reverso::ident::scan(
            &x,
            &y,
            &ArxOptions::least_squares(Kind::Normal, vec![10]),
            &[6, 8, 10],
            0.2,
        )
        .unwrap()
    });
    for r in &rows {
        println!(
            "    order {:>2}: validation η {:.3} %{}",
            r.order,
            r.mean_fit,
            if r.recommended { " (recommended)" } else { "" }
        );
    }
    let model = s.step("identification (order 10)", || {
        arx(&x, &y, &ArxOptions::least_squares(Kind::Normal, vec![10])).unwrap()
    });
    drop((x, y));
    // the model keeps its estimation data (two records) for its fit, which this chain does not
    // ask for: the difference equations are all the rest needs
    let set = model.equations();
    drop(model);
    let desired = s.step("desired responses (a road drive on the rig)", || {
        rig.play(&random(&spec((0.5, 100.0), 2)).unwrap()).unwrap()
    });
    // λ = 1e-6, tol = 1e-3 and the circulant solve (max_cg 0) unless the environment says
    let digits = |name, default| 10f64.powi(-(env(name, default) as i32));
    let o = OptimalOptions {
        lambda: digits("REVERSO_BENCH_LAB_LAMBDA_DIGITS", 6),
        tol: digits("REVERSO_BENCH_LAB_TOL_DIGITS", 3),
        max_cg: env("REVERSO_BENCH_LAB_MAX_CG", 0),
        ..Default::default()
    };
    // the symbol is computed by the first solve; this is the products and the scale
    let inv = s.step("the optimal inverse (products, scale)", || {
        Inverse::from_optimal(OptimalInverse::from_arx(&set, &o).unwrap(), Vec::new())
    });
    let dir = tempfile::tempdir().unwrap();
    let before_loop = rss() as f64 / data;
    let mut loop_peaks = Vec::new();
    let mut last = Instant::now();
    let io = IterateOptions {
        max_iter: 3,
        target: 0.0,
        ..Default::default()
    };
    let h = s.step("zero drive, optimal drive, 3 ILC corrections", || {
        iterate(&mut rig, &inv, &desired, &io, &mut |k, drive, response| {
            let files = [
                dir.path().join(format!("play_{k:?}_drive.sig")),
                dir.path().join(format!("play_{k:?}_response.sig")),
            ];
            for (f, sig) in files.iter().zip([drive, response]) {
                let mut w = std::io::BufWriter::new(std::fs::File::create(f).unwrap());
                reverso::rig::journal::encode_into(sig, &mut w).unwrap();
            }
            let peak = peak_rss() as f64 / data;
            println!(
                "    {}: {:.1} s, peak RSS so far {peak:.2} × the data",
                k.map_or("the zero drive".to_string(), |k| format!("iteration {k}")),
                last.elapsed().as_secs_f64()
            );
            if k.is_some() {
                loop_peaks.push(peak);
            }
            last = Instant::now();
            Ok(Some(files))
        })
        .unwrap()
    });
    for (k, it) in h.iterations.iter().enumerate() {
        let worst = it.eta.iter().fold(0.0f64, |a, b| a.max(*b));
        println!("    iteration {k}: largest η {worst:.3} %");
    }
    for e in h.events.iter().filter(|e| e.contains("optimal solve")) {
        println!("    {e}");
    }
    // REVERSO_BENCH_LAB_REPORT=DIR keeps the report (in DIR, which must be empty or new)
    let out = tempfile::tempdir().unwrap();
    let report_dir = std::env::var("REVERSO_BENCH_LAB_REPORT")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|_| out.path().to_path_buf());
    std::fs::create_dir_all(&report_dir).unwrap();
    s.step("report (report.md and its pictures)", || {
        let (poles, zeros) = (Vec::<reverso::linalg::Cplx>::new(), Vec::new());
        write(
            &ReportInput {
                title: "lab chain",
                history: &h,
                inverse: Some(&inv),
                model: Some(ModelSummary {
                    description: format!("normal ARX, {m} × {m}, order 10"),
                    poles,
                    zeros,
                }),
                identification: None,
                b: 5.0,
                damage_band: Some((0.5, 2.0)),
                verdict: None,
                drive_limits: vec![reverso::rig::limits::Limits {
                    peak: Some(vec![10.0]),
                    ..Default::default()
                }],
            },
            &report_dir,
        )
        .unwrap()
    });
    let total = s.start.elapsed().as_secs_f64();
    let peak = s.rows.iter().fold(0.0f64, |a, r| a.max(r.2));
    println!(
        "  the whole chain: {:.1} min (goal ≤ 15 min at lab size), peak RSS {peak:.2} × the data \
         (goal ≤ 4 ×)",
        total / 60.0
    );
    if loop_peaks.len() >= 3 {
        println!(
            "  the loop's memory: peak {:.2} × the data after iteration 1, {:.2} × after \
             iteration {} (flat in the iteration count: ratio {:.2}); {:.2} × resident before \
             it (the desired responses and the program), so the loop's own peak is {:.2} × \
             (goal ≤ 4 ×)",
            loop_peaks[1],
            loop_peaks[loop_peaks.len() - 1],
            loop_peaks.len() - 1,
            loop_peaks[loop_peaks.len() - 1] / loop_peaks[1],
            before_loop,
            loop_peaks[loop_peaks.len() - 1] - before_loop
        );
    }
}

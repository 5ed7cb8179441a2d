//! The frequency-domain baseline end to end, against a plain per-pair implementation in the same
//! run, ratio printed (goal ≤ 0.6 s):
//!
//! an 8 × 8 FRF (H1) from N = 1e6 samples of 8 drives and 8 responses, nfft 4096, 50 % overlap,
//! Hann; its inverse per line; and its application to a 1e6-sample desired response by 50 %
//! overlap-add frames. Reference: the per-pair route — every cross-spectrum G_xx ij and G_yx ji
//! by its own Welch pass that transforms both channels of every segment (what a double loop over
//! `scipy.signal.csd` does), the same per-line inverse, and drives formed pair by pair (each
//! response frame transformed again for every drive).
//!
//! Set `REVERSO_BENCH_SAMPLES` to change the record length. Run: `cargo bench --bench fdomain`.

// The reference is deliberately written the plain, index-by-index way.
#![allow(clippy::needless_range_loop)]

use realfft::RealFftPlanner;
use reverso::dsp::{window, Detrend, WelchOptions, Window};
use reverso::excite::{random, RandomSpec};
use reverso::fdomain::{Estimator, Frf, FrfInverse, FrfOptions, InverseOptions};
use reverso::linalg::{complex_pinv, Mat, C64};
use reverso::model::StateSpace;
use reverso::signal::Signals;
use std::time::Instant;

fn timed<T>(f: impl FnOnce() -> T) -> (f64, T) {
    let t = Instant::now();
    let v = f();
    (t.elapsed().as_secs_f64(), v)
}

/// Eight lightly coupled second-order modes (radius 0.9), 8 drives, 8 responses.
fn plant(fs: f64) -> StateSpace {
    let n = 16;
    let mut phi = Mat::zeros(n, n);
    let mut g = Mat::zeros(n, 8);
    let mut c = Mat::zeros(8, n);
    let mut d = Mat::zeros(8, 8);
    for k in 0..8 {
        let th = 0.2 + 0.3 * k as f64;
        let r = 0.9;
        phi.set(2 * k, 2 * k, r * th.cos());
        phi.set(2 * k, 2 * k + 1, -r * th.sin());
        phi.set(2 * k + 1, 2 * k, r * th.sin());
        phi.set(2 * k + 1, 2 * k + 1, r * th.cos());
        for i in 0..8 {
            g.set(2 * k, i, if i == k { 1.0 } else { 0.1 / (1 + i) as f64 });
            c.set(i, 2 * k + 1, if i == k { 1.0 } else { 0.05 });
        }
        d.set(k, k, 0.5);
    }
    StateSpace::new(phi, g, c, d, fs).unwrap()
}

fn reference(u: &Signals, y: &Signals, desired: &Signals, nfft: usize) -> Vec<f64> {
    let (m, p) = (u.channels(), y.channels());
    let step = nfft / 2;
    let nseg = (u.len() - nfft) / step + 1;
    let nf = nfft / 2 + 1;
    let mut planner = RealFftPlanner::<f64>::new();
    let fft = planner.plan_fft_forward(nfft);
    let ifft = planner.plan_fft_inverse(nfft);
    let w = window(Window::Hann, nfft);
    let transform = |ch: &[f64], s: usize| {
        let mut seg: Vec<f64> = ch[s * step..s * step + nfft].to_vec();
        let mean = seg.iter().sum::<f64>() / nfft as f64;
        for (v, wv) in seg.iter_mut().zip(&w) {
            *v = (*v - mean) * wv;
        }
        let mut out = fft.make_output_vec();
        fft.process(&mut seg, &mut out).unwrap();
        out
    };
    // G_xx[a][b] = E[X_a conj(X_b)], G_yx[j][i] = E[Y_j conj(X_i)], pair by pair
    let zero = C64::new(0.0, 0.0);
    let mut gxx = vec![zero; nf * m * m];
    let mut gyx = vec![zero; nf * p * m];
    for a in 0..m {
        for b in 0..m {
            for s in 0..nseg {
                let (xa, xb) = (transform(u.channel(a), s), transform(u.channel(b), s));
                for k in 0..nf {
                    gxx[(k * m + a) * m + b] += xa[k] * xb[k].conj();
                }
            }
        }
    }
    for j in 0..p {
        for i in 0..m {
            for s in 0..nseg {
                let (yj, xi) = (transform(y.channel(j), s), transform(u.channel(i), s));
                for k in 0..nf {
                    gyx[(k * p + j) * m + i] += yj[k] * xi[k].conj();
                }
            }
        }
    }
    // H1 and its inverse per line
    let mut hinv = vec![zero; nf * m * p];
    for k in 1..nf {
        let (gi, _) = complex_pinv(&gxx[k * m * m..(k + 1) * m * m], m, m, 1e-12, 0.0).unwrap();
        let mut h = vec![zero; p * m];
        for j in 0..p {
            for i in 0..m {
                for l in 0..m {
                    h[j * m + i] += gyx[(k * p + j) * m + l] * gi[l * m + i];
                }
            }
        }
        let (hi, _) = complex_pinv(&h, p, m, 1e-3, 0.0).unwrap();
        hinv[k * m * p..(k + 1) * m * p].copy_from_slice(&hi);
    }
    // drives, frame by frame, pair by pair
    let n = desired.len();
    let mut out = vec![0.0; m * n];
    let mut start = -(step as isize);
    while start < n as isize {
        for d in 0..m {
            let mut acc = vec![zero; nf];
            for c in 0..p {
                let mut seg = vec![0.0; nfft];
                for i in 0..nfft {
                    let t = start + i as isize;
                    if t >= 0 && (t as usize) < n {
                        seg[i] = desired.channel(c)[t as usize] * w[i];
                    }
                }
                let mut spec = fft.make_output_vec();
                fft.process(&mut seg, &mut spec).unwrap();
                for k in 0..nf {
                    acc[k] += hinv[(k * m + d) * p + c] * spec[k];
                }
            }
            acc[0].im = 0.0;
            acc[nf - 1].im = 0.0;
            let mut seg = vec![0.0; nfft];
            ifft.process(&mut acc, &mut seg).unwrap();
            for i in 0..nfft {
                let t = start + i as isize;
                if t >= 0 && (t as usize) < n {
                    out[d * n + t as usize] += seg[i] / nfft as f64;
                }
            }
        }
        start += step as isize;
    }
    out
}

fn main() {
    let n: usize = std::env::var("REVERSO_BENCH_SAMPLES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1_000_000);
    let fs = 1024.0;
    let spec = |seed| RandomSpec::flat(8, fs, n as f64 / fs, (1.0, 400.0), 1.0, seed, 1.0);
    let sys = plant(fs);
    let u = random(&spec(1)).unwrap();
    let y = sys.simulate(&u).unwrap();
    let desired = sys.simulate(&random(&spec(2)).unwrap()).unwrap();
    let nfft = 4096;
    let o = FrfOptions {
        welch: WelchOptions {
            nfft,
            overlap: 0.5,
            window: Window::Hann,
            detrend: Detrend::Mean,
        },
        estimator: Estimator::H1,
    };
    println!("fdomain: 8 × 8 FRF from {n} samples, nfft {nfft}, inverse, drives for {n} samples");
    let mut best = f64::INFINITY;
    let mut drives = None;
    for _ in 0..3 {
        let (t, d) = timed(|| {
            let frf = Frf::estimate(&u, &y, &o).unwrap();
            let inv = FrfInverse::new(frf, &InverseOptions::default()).unwrap();
            inv.drives(&desired).unwrap()
        });
        best = best.min(t);
        drives = Some(d);
    }
    if std::env::var("REVERSO_BENCH_STAGES").is_ok() {
        let (t1, frf) = timed(|| Frf::estimate(&u, &y, &o).unwrap());
        let (t2, inv) = timed(|| FrfInverse::new(frf, &InverseOptions::default()).unwrap());
        let (t3, _) = timed(|| inv.drives(&desired).unwrap());
        println!("  stages: FRF {t1:.3} s, inverse {t2:.3} s, drives {t3:.3} s");
    }
    let (tr, dr) = timed(|| reference(&u, &y, &desired, nfft));
    let drives = drives.unwrap();
    let diff = drives
        .data()
        .iter()
        .zip(&dr)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f64, f64::max);
    let scale = dr.iter().map(|v| v.abs()).fold(0.0f64, f64::max);
    println!(
        "  reverso {best:.3} s (best of 3), per-pair reference {tr:.3} s: ×{:.1}; goal ≤ 0.6 s: {}",
        tr / best,
        if best <= 0.6 { "met" } else { "NOT met" }
    );
    println!(
        "  largest drive difference to the reference: {:.2e} of the peak",
        diff / scale
    );
}

//! Excitation and spectral-analysis benchmarks, each against a plain reference implementation in
//! the same run, ratio printed:
//!
//! 1. `excite::random`, 64 channels × 1e6 samples (goal ≤ 2 s). Reference: one full-length complex
//!    inverse FFT per channel on one thread (the textbook synthesis).
//! 2. Welch cross-spectral matrix of 16 channels × 1e6 samples, all 256 cross-spectra, nfft 4096,
//!    50 % overlap, Hann (goal ≤ 0.5 s). Reference: the per-pair method — for every pair, every
//!    segment of both channels is transformed and multiplied (what `scipy.signal.csd` in a double
//!    loop does).
//!
//! Set `REVERSO_BENCH_SAMPLES` to change the record length. Run: `cargo bench --bench dsp`.

// The references are deliberately written the plain, index-by-index way.
#![allow(clippy::needless_range_loop)]

use realfft::RealFftPlanner;
use reverso::dsp::{csd, WelchOptions};
use reverso::excite::{channel_rng, random, unit_f64, Psd, RandomSpec};
use reverso::signal::Signals;
use rustfft::num_complex::Complex;
use std::f64::consts::PI;
use std::time::Instant;

fn timed<T>(f: impl FnOnce() -> T) -> (f64, T) {
    let t = Instant::now();
    let v = f();
    (t.elapsed().as_secs_f64(), v)
}

fn reference_random(spec: &RandomSpec) -> Vec<f64> {
    let n = (spec.duration * spec.fs).round() as usize;
    let ifft = rustfft::FftPlannerScalar::<f64>::new().plan_fft_inverse(n);
    let mut out = Vec::with_capacity(n * spec.channels);
    for c in 0..spec.channels {
        let mut rng = channel_rng(spec.seed, c);
        let mut x = vec![Complex::new(0.0, 0.0); n];
        for k in 0..n / 2 + 1 {
            let phase = 2.0 * PI * unit_f64(&mut rng);
            let f = k as f64 * spec.fs / n as f64;
            if k > 0 && k < n / 2 && f >= spec.band.0 && f <= spec.band.1 {
                x[k] = Complex::from_polar(1.0, phase);
                x[n - k] = x[k].conj();
            }
        }
        ifft.process(&mut x);
        let rms = (x.iter().map(|v| v.re * v.re).sum::<f64>() / n as f64).sqrt();
        out.extend(x.iter().map(|v| v.re * spec.rms[0] / rms));
    }
    out
}

fn reference_csd(x: &Signals, nfft: usize) -> Vec<Complex<f64>> {
    let step = nfft / 2;
    let nseg = (x.len() - nfft) / step + 1;
    let nf = nfft / 2 + 1;
    let fft = RealFftPlanner::<f64>::new().plan_fft_forward(nfft);
    let w: Vec<f64> = (0..nfft)
        .map(|i| 0.5 - 0.5 * (2.0 * PI * i as f64 / nfft as f64).cos())
        .collect();
    let transform = |ch: &[f64], s: usize| {
        let mut seg: Vec<f64> = ch[s * step..s * step + nfft].to_vec();
        let m = seg.iter().sum::<f64>() / nfft as f64;
        for (v, wv) in seg.iter_mut().zip(&w) {
            *v = (*v - m) * wv;
        }
        let mut out = fft.make_output_vec();
        fft.process(&mut seg, &mut out).unwrap();
        out
    };
    let ch = x.channels();
    let mut acc = vec![Complex::new(0.0, 0.0); ch * ch * nf];
    for i in 0..ch {
        for j in 0..ch {
            for s in 0..nseg {
                let a = transform(x.channel(i), s);
                let b = transform(x.channel(j), s);
                let at = (i * ch + j) * nf;
                for k in 0..nf {
                    acc[at + k] += a[k].conj() * b[k];
                }
            }
        }
    }
    acc
}

fn main() {
    let n: usize = std::env::var("REVERSO_BENCH_SAMPLES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1_000_000);
    let spec = RandomSpec {
        channels: 64,
        fs: 1000.0,
        duration: n as f64 / 1000.0,
        band: (1.0, 200.0),
        rms: vec![1.0],
        psd: Psd::Flat,
        seed: 1,
        fade: 0.0,
    };
    let (t, u) = timed(|| random(&spec).unwrap());
    let (tr, r) = timed(|| reference_random(&spec));
    assert_eq!(r.len(), u.data().len());
    println!(
        "excite::random 64 ch × {n}: reverso {t:.3} s, reference {tr:.3} s, speed-up ×{:.2} (goal ≤ 2 s)",
        tr / t
    );

    let x = u.select(&(0..16).collect::<Vec<_>>()).unwrap();
    let o = WelchOptions {
        nfft: 4096,
        ..WelchOptions::default()
    };
    let (t, c) = timed(|| csd(&x, &x, &o).unwrap());
    let (tr, r) = timed(|| reference_csd(&x, 4096));
    // same estimate: compare one pair after the reference's scaling
    let nf = 2049;
    let s2: f64 = (0..4096)
        .map(|i| (0.5 - 0.5 * (2.0 * PI * i as f64 / 4096.0).cos()).powi(2))
        .sum();
    let k = 100;
    let want = r[(3 * 16 + 7) * nf + k] * (2.0 / (1000.0 * s2 * c.segments as f64));
    let got = c.pair(3, 7)[k];
    assert!(
        (want - got).norm() <= 1e-9 * want.norm().max(1e-30),
        "{want} vs {got}"
    );
    println!(
        "Welch CSD 16 ch × {n}, 256 cross-spectra, nfft 4096: reverso {t:.3} s, per-pair reference {tr:.3} s, speed-up ×{:.1} (goal ≤ 0.5 s)",
        tr / t
    );
}

//! Simulation-kernel benchmarks, each against a plain reference in the same run, ratio
//! printed:
//!
//! 1. Dense random stable models, n = 20 states, 2 inputs, 2 outputs (goal ≥ 1.0e7 samples/s), and
//!    n = 60, 6 × 6 (goal ≥ 1.9e6 samples/s). Reference: the plain dense loop — per sample, a
//!    row-by-row dot product of [Φ Γ; C D] with [x; u] (the textbook `dlsim` loop).
//! 2. Structured simulation of identified models (difference equations: 2 outputs of order 10, and
//!    6 outputs of order 10) against the dense loop of their own state-space form (20 and 60
//!    states); goal: structured ≥ 2× dense.
//! 3. `rig::linear` of an identified model at 16 × 16, order 10 (160 states): the rig playing its
//!    difference equations (`LinearRig::from_arx`) against the same rig playing their state-space
//!    form (`LinearRig::new`), on a tenth of the record; goal ≥ 3×.
//!
//! Set `REVERSO_BENCH_SAMPLES` to change the record length. Run: `cargo bench --bench simulate`.

// The reference is deliberately written the plain, index-by-index way.
#![allow(clippy::needless_range_loop)]

use reverso::model::StateSpace;
use reverso::rig::{LinearRig, Rig};
use reverso::signal::Signals;
use std::time::Instant;

mod common;
use common::{arx_set, Lcg};

fn timed<T>(f: impl FnOnce() -> T) -> (f64, T) {
    let t = Instant::now();
    let v = f();
    (t.elapsed().as_secs_f64(), v)
}

/// A random model with spectral radius about 0.9.
fn random_model(n: usize, m: usize, p: usize, seed: u64) -> StateSpace {
    let mut g = Lcg(seed);
    let raw = g.mat(n, n, 1.0);
    let r = raw
        .eigenvalues()
        .unwrap()
        .iter()
        .map(|z| z.abs())
        .fold(0.0, f64::max);
    let phi = raw.scaled(0.9 / r);
    StateSpace::new(
        phi,
        g.mat(n, m, 1.0),
        g.mat(p, n, 1.0),
        g.mat(p, m, 1.0),
        1000.0,
    )
    .unwrap()
}

/// The plain loop: row-by-row dot products.
fn reference(model: &StateSpace, u: &Signals) -> Vec<f64> {
    let (n, m, p, len) = (model.states(), model.inputs(), model.outputs(), u.len());
    let (phi, gamma, c, d) = (model.phi(), model.gamma(), model.c(), model.d());
    let mut x = vec![0.0; n];
    let mut xn = vec![0.0; n];
    let mut uk = vec![0.0; m];
    let mut y = vec![0.0; p * len];
    for k in 0..len {
        for j in 0..m {
            uk[j] = u.channel(j)[k];
        }
        for i in 0..p {
            let mut acc = 0.0;
            for s in 0..n {
                acc += c.get(i, s) * x[s];
            }
            for j in 0..m {
                acc += d.get(i, j) * uk[j];
            }
            y[i * len + k] = acc;
        }
        for i in 0..n {
            let mut acc = 0.0;
            for s in 0..n {
                acc += phi.get(i, s) * x[s];
            }
            for j in 0..m {
                acc += gamma.get(i, j) * uk[j];
            }
            xn[i] = acc;
        }
        std::mem::swap(&mut x, &mut xn);
    }
    y
}

fn input(channels: usize, len: usize, seed: u64) -> Signals {
    let mut g = Lcg(seed);
    let data: Vec<Vec<f64>> = (0..channels)
        .map(|_| (0..len).map(|_| g.next()).collect())
        .collect();
    Signals::from_channels(1000.0, data, None).unwrap()
}

fn max_rel(a: &[f64], b: &[f64]) -> f64 {
    let scale = b.iter().fold(0.0f64, |m, v| m.max(v.abs())).max(1e-300);
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
        / scale
}

fn main() {
    let len: usize = std::env::var("REVERSO_BENCH_SAMPLES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(2_000_000);
    // REVERSO_BENCH_ONLY=dense or =structured runs one half (e.g. under a profiler)
    let only = std::env::var("REVERSO_BENCH_ONLY").unwrap_or_default();
    println!("simulation kernels, {len} samples per run");
    let dense_cases: &[(usize, usize, f64)] = if only == "structured" {
        &[]
    } else {
        &[(20, 2, 1.0e7), (60, 6, 1.9e6)]
    };
    let structured_cases: &[(usize, usize)] = if only == "dense" {
        &[]
    } else {
        &[(2, 10), (6, 10)]
    };
    for &(n, io, goal) in dense_cases {
        let model = random_model(n, io, io, 42 + n as u64);
        let u = input(io, len, 7);
        let _ = model.simulate(&input(io, 1000, 1)).unwrap(); // warm up
        let (t_fast, y) = timed(|| model.simulate(&u).unwrap());
        let (t_ref, yr) = timed(|| reference(&model, &u));
        let flat: Vec<f64> = y.iter_channels().flat_map(|c| c.iter().copied()).collect();
        let rate = len as f64 / t_fast;
        println!(
            "dense n = {n:>2}, {io}×{io}: {:.2e} samples/s ({t_fast:.3} s; goal ≥ {goal:.1e}: {}), \
             plain row-dot loop {:.2e} samples/s ({t_ref:.3} s) → ×{:.2}; max rel. difference {:.1e}",
            rate,
            if rate >= goal { "met" } else { "NOT met" },
            len as f64 / t_ref,
            t_ref / t_fast,
            max_rel(&flat, &yr)
        );
    }
    if only != "dense" {
        let (outputs, na) = (16, 10);
        let set = arx_set(outputs, na, 5);
        let (ss, _) = set.to_state_space().unwrap();
        let mut structured = LinearRig::from_arx(set).unwrap();
        let mut dense = LinearRig::new(ss);
        let n = len / 10;
        let u = input(outputs, n, 11);
        let (t_arx, ya) = timed(|| structured.play(&u).unwrap());
        let (t_ss, ys) = timed(|| dense.play(&u).unwrap());
        let fa: Vec<f64> = ya.iter_channels().flat_map(|c| c.iter().copied()).collect();
        let fs: Vec<f64> = ys.iter_channels().flat_map(|c| c.iter().copied()).collect();
        println!(
            "rig::linear, {outputs} × {outputs} of order {na} ({} states), {n} samples: played as \
             difference equations {t_arx:.3} s, as its state-space form {t_ss:.3} s → ×{:.2} \
             (goal ≥ 3: {}); max rel. difference {:.1e}",
            dense.model().states(),
            t_ss / t_arx,
            if t_ss / t_arx >= 3.0 {
                "met"
            } else {
                "NOT met"
            },
            max_rel(&fa, &fs)
        );
    }
    for &(outputs, na) in structured_cases {
        let set = arx_set(outputs, na, 3);
        let (ss, _) = set.to_state_space().unwrap();
        let u = input(outputs, len, 9);
        let _ = set.simulate(&input(outputs, 1000, 1), None).unwrap();
        let (t_arx, ya) = timed(|| set.simulate(&u, None).unwrap());
        let (t_ss, ys) = timed(|| ss.simulate(&u).unwrap());
        let fa: Vec<f64> = ya.iter_channels().flat_map(|c| c.iter().copied()).collect();
        let fs: Vec<f64> = ys.iter_channels().flat_map(|c| c.iter().copied()).collect();
        println!(
            "structured ARX, {outputs} outputs of order {na} ({} states): {:.2e} samples/s \
             ({t_arx:.3} s); dense loop of its state-space form {:.2e} samples/s ({t_ss:.3} s) → \
             ×{:.2} (goal ≥ 2: {}); max rel. difference {:.1e}",
            ss.states(),
            len as f64 / t_arx,
            len as f64 / t_ss,
            t_ss / t_arx,
            if t_ss / t_arx >= 2.0 {
                "met"
            } else {
                "NOT met"
            },
            max_rel(&fa, &fs)
        );
    }
}

//! The optimal (regularised least-squares) drive over a long record, against a plain reference in
//! the same run, ratio printed (goal ≤ 2 s):
//!
//! the 2 × 2, 4-state two-mass system of thesis sec. 7.5 (both classical inverses unstable),
//! N = 1e5 samples, λ = 1e-6, solved to a relative residual of 1e-6. Reverso applies G and Gᵀ as
//! a forward simulation and a time-reversed adjoint simulation (O(N·n²) per product). Reference:
//! the same conjugate gradients with G and Gᵀ applied as convolutions with the model's Markov
//! parameters, truncated where they have decayed to 1e-12 of the largest (the textbook lifted
//! system, O(N·L) per product).
//!
//! Also timed in the same run: plain CG (the circulant preconditioner off); the solve with drive
//! bounds (70 % of the free drive's peak) against a spectral projected gradient reference; and
//! the solve at ten times the record length.
//!
//! Lab width (the solve at lab size): a rig-like 6 × 6 set of difference
//! equations of order 10 (60 states), N = 1e6 (`REVERSO_BENCH_WIDE_SAMPLES`), λ = 1e-6: the solve
//! with G and Gᵀ run as the difference equations (`OptimalInverse::from_arx`) against the same
//! solve in the model's state-space form (`OptimalInverse::new`, the products the solve used
//! before), each with its peak resident memory over the record's size, and the circulant solve
//! (`max_cg` 0: the preconditioner's solution, no CG) with its distance from the CG drive away
//! from the record's ends; then the iteration count
//! of the difference-equation solve at 2, 6 and 16 drives (N = 1e5), which should not grow with
//! the number of drives.
//!
//! Lightly damped chains (`chains`): m-c-k chains of 6 and 16 masses at 512 Hz with every mode
//! decaying at 1 /s and 0.5 /s (slowest poles |p| = 0.998 and 0.999), a force at every mass and
//! every displacement measured, N = 1e6 — and the 64-mass lab chain at N = 1.8e6 with
//! `REVERSO_BENCH_LAB=1`: the circulant route's drive (time, peak RSS over the record, η on the
//! model, its peak over the record's first and last second against the true drive's) and η
//! after each of three norm-optimal ILC corrections on the model; against it in the same run,
//! the CG solve (default options) of the 6-mass chain at N = 1e5 with its time, iterations and
//! drive difference.
//!
//! Set `REVERSO_BENCH_SAMPLES` to change the record length (`REVERSO_BENCH_WIDE_SAMPLES=0` skips
//! the lab-width part, `REVERSO_BENCH_ONLY=wide` or `chains` runs that part alone). Run:
//! `cargo bench --bench optimal`.

#![allow(clippy::needless_range_loop)]

use reverso::excite::{random, RandomSpec};
use reverso::invert::optimal::{OptimalInverse, OptimalOptions};
use reverso::linalg::Mat;
use reverso::model::StateSpace;
use std::time::Instant;

mod common;
use common::{peak_rss, reset_peak, rig_like_set, rss, Lcg};
use reverso::signal::Signals;

fn plant(fs: f64) -> StateSpace {
    let m =
        |r: &[&[f64]]| Mat::from_rows(&r.iter().map(|x| x.to_vec()).collect::<Vec<_>>()).unwrap();
    let a = m(&[
        &[0.0, 1.0, 0.0, 0.0],
        &[-1100.0, -25.0, 300.0, 10.0],
        &[0.0, 0.0, 0.0, 1.0],
        &[150.0, 5.0, -200.0, -30.0],
    ]);
    let b = m(&[&[0.0, 0.0], &[1.0, 0.0], &[0.0, 0.0], &[0.0, 1.0]]);
    let c = m(&[&[1000.0, 0.0, 0.0, 0.0], &[0.0, 0.0, 1000.0, 0.0]]);
    let d = m(&[&[0.1, 0.2], &[0.3, 0.4]]);
    StateSpace::c2d(&a, &b, &c, &d, fs).unwrap()
}

/// Markov parameters h_0 = D, h_k = C Φ^{k−1} Γ (each 2 × 2, row-major) until they decay.
fn markov(s: &StateSpace) -> Vec<[f64; 4]> {
    let n = s.states();
    let mut out = vec![[
        s.d().get(0, 0),
        s.d().get(0, 1),
        s.d().get(1, 0),
        s.d().get(1, 1),
    ]];
    // x_j = Φ^{k−1} Γ column j
    let mut x: Vec<Vec<f64>> = (0..2)
        .map(|j| (0..n).map(|i| s.gamma().get(i, j)).collect())
        .collect();
    let mut peak = 0.0f64;
    loop {
        let mut h = [0.0; 4];
        for i in 0..2 {
            for j in 0..2 {
                h[i * 2 + j] = (0..n).map(|k| s.c().get(i, k) * x[j][k]).sum();
            }
        }
        let mag = h.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        peak = peak.max(mag);
        out.push(h);
        if (mag < 1e-12 * peak && out.len() > 10) || out.len() > 200_000 {
            return out;
        }
        for j in 0..2 {
            x[j] = (0..n)
                .map(|i| (0..n).map(|k| s.phi().get(i, k) * x[j][k]).sum())
                .collect();
        }
    }
}

fn reference(h: &[[f64; 4]], y: &[f64], len: usize, lambda: f64, tol: f64) -> (Vec<f64>, usize) {
    let g = |u: &[f64]| -> Vec<f64> {
        let mut out = vec![0.0; 2 * len];
        for t in 0..len {
            for (k, hk) in h.iter().enumerate().take(t + 1) {
                for i in 0..2 {
                    out[i * len + t] += hk[i * 2] * u[t - k] + hk[i * 2 + 1] * u[len + t - k];
                }
            }
        }
        out
    };
    let gt = |e: &[f64]| -> Vec<f64> {
        let mut out = vec![0.0; 2 * len];
        for t in 0..len {
            for (k, hk) in h.iter().enumerate() {
                if t + k >= len {
                    break;
                }
                for j in 0..2 {
                    out[j * len + t] += hk[j] * e[t + k] + hk[2 + j] * e[len + t + k];
                }
            }
        }
        out
    };
    let a = |v: &[f64]| -> Vec<f64> {
        let mut r = gt(&g(v));
        r.iter_mut().zip(v).for_each(|(x, y)| *x += lambda * y);
        r
    };
    let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
    let b = gt(y);
    let bn = dot(&b, &b).sqrt();
    let mut u = vec![0.0; 2 * len];
    let mut r = b.clone();
    let mut p = r.clone();
    let mut rr = dot(&r, &r);
    let mut it = 0;
    while rr.sqrt() > tol * bn && it < 5000 {
        let ap = a(&p);
        let alpha = rr / dot(&p, &ap);
        for k in 0..u.len() {
            u[k] += alpha * p[k];
            r[k] -= alpha * ap[k];
        }
        let rr2 = dot(&r, &r);
        for k in 0..p.len() {
            p[k] = r[k] + rr2 / rr * p[k];
        }
        rr = rr2;
        it += 1;
    }
    (u, it)
}

/// The reference for the bounded solve: spectral projected gradient (Barzilai–Borwein steps,
/// projection on the box) on ½uᵀAu − bᵀu from the clipped unbounded solution, A = GᵀG + λI
/// applied by the same simulations, stopped on the same projected-gradient norm.
fn spg(
    inv: &OptimalInverse,
    y: &[f64],
    u0: &[f64],
    len: usize,
    lam: f64,
    bound: f64,
    tol: f64,
) -> (Vec<f64>, usize) {
    let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
    let b = inv.adjoint(y, len);
    let bn = dot(&b, &b).sqrt();
    let grad = |u: &[f64]| -> Vec<f64> {
        let mut g = inv.adjoint(&inv.forward(u, len), len);
        for k in 0..g.len() {
            g[k] += lam * u[k] - b[k];
        }
        g
    };
    let pg = |u: &[f64], g: &[f64]| -> f64 {
        u.iter()
            .zip(g)
            .map(|(a, b)| ((a - b).clamp(-bound, bound) - a).powi(2))
            .sum::<f64>()
            .sqrt()
    };
    let mut u: Vec<f64> = u0.iter().map(|v| v.clamp(-bound, bound)).collect();
    let mut g = grad(&u);
    let mut step = 1.0 / inv.scale;
    let mut it = 0;
    while pg(&u, &g) > tol * bn && it < 100_000 {
        let un: Vec<f64> = u
            .iter()
            .zip(&g)
            .map(|(a, b)| (a - step * b).clamp(-bound, bound))
            .collect();
        let gn = grad(&un);
        let (mut ss, mut sy) = (0.0, 0.0);
        for k in 0..u.len() {
            let (sk, yk) = (un[k] - u[k], gn[k] - g[k]);
            ss += sk * sk;
            sy += sk * yk;
        }
        step = if sy > 0.0 { ss / sy } else { 1.0 / inv.scale };
        u = un;
        g = gn;
        it += 1;
    }
    (u, it)
}

/// A random drive, `m` channels of `len` samples, simulated through `set`: a desired response
/// the model can reproduce.
fn desired_of(set: &reverso::model::arx::ArxSet, len: usize, seed: u64) -> Signals {
    let mut g = Lcg(seed);
    let data: Vec<Vec<f64>> = (0..set.inputs.len())
        .map(|_| (0..len).map(|_| g.next()).collect())
        .collect();
    let u = Signals::from_channels(set.fs, data, Some(set.inputs.clone())).unwrap();
    set.simulate(&u, None).unwrap()
}

/// The lab-width part: the two forms at 6 × 6, N = `n`, and the iterations against the width.
fn wide(n: usize) {
    let o = OptimalOptions {
        lambda: 1e-6,
        tol: 1e-6,
        max_cg: 5000,
        ..Default::default()
    };
    let set = rig_like_set(6, 10, 3);
    let (ss, _) = set.to_state_space().unwrap();
    let desired = desired_of(&set, n, 5);
    let record = (desired.data().len() * 8) as f64;
    let run = |what: &str, inv: OptimalInverse| -> (f64, Vec<f64>) {
        drop(inv.solve(&desired.data()[..6 * 2000], 2000).unwrap()); // warm up
        reset_peak();
        let before = rss() as f64;
        let t = Instant::now();
        let (u, solve) = inv.solve(desired.data(), n).unwrap();
        let secs = t.elapsed().as_secs_f64();
        let peak = peak_rss() as f64;
        println!(
            "  {what}: {secs:.2} s, {} CG iterations (residual {:.1e}), peak RSS {:.2} × the \
             record, {:.2} × the record above what was resident before the solve",
            solve.iterations,
            solve.residual,
            peak / record,
            (peak - before).max(0.0) / record
        );
        (secs, u)
    };
    println!(
        "lab width: 6 × 6, order 10 (60 states), N = {n}, record {:.0} MB",
        record / 1e6
    );
    let (t_arx, u_arx) = run(
        "difference equations",
        OptimalInverse::from_arx(&set, &o).unwrap(),
    );
    let (t_ss, u_ss) = run(
        "state-space form    ",
        OptimalInverse::new(&ss, &o).unwrap(),
    );
    let size = u_ss.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let gap = u_arx
        .iter()
        .zip(&u_ss)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f64, f64::max);
    println!(
        "  difference equations ×{:.2} the state-space form; drives agree to {:.1e} of the peak; \
         goal: ≥ 10 × the solve before (106–112 s measured at this size)",
        t_ss / t_arx,
        gap / size
    );
    // the circulant solve (max_cg 0): one adjoint pass and the preconditioner, no CG
    let circ = OptimalOptions {
        max_cg: 0,
        ..o.clone()
    };
    let (t_circ, u_circ) = run(
        "circulant solve     ",
        OptimalInverse::from_arx(&set, &circ).unwrap(),
    );
    // agreement with the CG drive between the first and last 5 % of the record
    let (lo, hi) = (n / 20, n - n / 20);
    let (mut e, mut size) = (0.0, 0.0);
    for j in 0..6 {
        for t in lo..hi {
            e += (u_circ[j * n + t] - u_arx[j * n + t]).powi(2);
            size += u_arx[j * n + t].powi(2);
        }
    }
    println!(
        "  circulant solve ×{:.1} the CG solve, ×{:.0} the solve before (106 s); its drive \
         differs from CG's by {:.1e} (relative RMS) between the record's first and last 5 %",
        t_arx / t_circ,
        106.0 / t_circ,
        (e / size).sqrt()
    );
    for m in [2, 6, 16] {
        let set = rig_like_set(m, 10, 3 + m as u64);
        let len = 100_000;
        let d = desired_of(&set, len, 7);
        let inv = OptimalInverse::from_arx(&set, &o).unwrap();
        let t = Instant::now();
        let (_, s) = inv.solve(d.data(), len).unwrap();
        println!(
            "  {m:>2} × {m:<2} order 10, N = {len}: {} CG iterations, {:.2} s",
            s.iterations,
            t.elapsed().as_secs_f64()
        );
    }
}

/// `rig::mck_chain`: `n` masses, every mode decaying at `decay` /s.
fn chain(n: usize, fs: f64, decay: f64) -> StateSpace {
    reverso::rig::mck_chain(n, decay, fs).unwrap()
}

fn peak(x: &[f64]) -> f64 {
    x.iter().fold(0.0f64, |a, v| a.max(v.abs()))
}

/// The lightly damped chains (see the header).
fn chains() {
    let fs = 512.0;
    let mut cases = vec![(6, 1.0, 1_000_000usize), (16, 0.5, 1_000_000)];
    if std::env::var("REVERSO_BENCH_LAB").is_ok_and(|v| v == "1") {
        cases.push((64, 1.0, 1_800_000));
    }
    for (n, decay, len) in cases {
        let model = chain(n, fs, decay);
        let radius = model
            .poles()
            .unwrap()
            .iter()
            .map(|p| p.abs())
            .fold(0.0, f64::max);
        let truth = random(&RandomSpec::flat(
            n,
            fs,
            len as f64 / fs,
            (0.5, 40.0),
            1.0,
            3,
            1.0,
        ))
        .unwrap();
        let desired = model.simulate(&truth).unwrap();
        let record = (desired.data().len() * 8) as f64;
        let inv = OptimalInverse::new(
            &model,
            &OptimalOptions {
                max_cg: 0,
                ..Default::default()
            },
        )
        .unwrap();
        reset_peak();
        let before = rss() as f64;
        let t = Instant::now();
        let (u, solve) = match inv.drives_for(&desired) {
            Ok(d) => d,
            Err(e) => {
                println!(
                    "chain of {n} masses, |p| = {radius:.4}, N = {len}: the circulant route \
                     refused after {:.1} s: {e}",
                    t.elapsed().as_secs_f64()
                );
                continue;
            }
        };
        let secs = t.elapsed().as_secs_f64();
        let peak_rss = peak_rss() as f64;
        let y = model.simulate(&u).unwrap();
        let mut eta = reverso::metrics::eta_per_channel(&desired, &y).unwrap();
        let worst = |e: &[f64]| e.iter().fold(0.0f64, |a, v| a.max(*v));
        let sec = fs as usize;
        let (mut ends, mut true_ends) = (0.0f64, 0.0f64);
        for c in 0..n {
            let (a, b) = (u.channel(c), truth.channel(c));
            ends = ends.max(peak(&a[..sec])).max(peak(&a[len - sec..]));
            true_ends = true_ends.max(peak(&b[..sec])).max(peak(&b[len - sec..]));
        }
        println!(
            "chain of {n} masses, |p| = {radius:.4}, N = {len}: circulant drive {secs:.2} s ({} \
             CG iterations on the ends{}), peak RSS {:.2} × the record ({:.2} × above what was \
             resident); η on the model ≤ {:.3} %; the drive's peak over the first and last \
             second {:.3} against the true drive's {:.3}",
            solve.iterations,
            solve
                .grid
                .map(|(k, want)| format!(", symbol held at {k} of {want} lines"))
                .unwrap_or_default(),
            peak_rss / record,
            (peak_rss - before).max(0.0) / record,
            worst(&eta),
            ends,
            true_ends
        );
        drop(y);
        // three norm-optimal ILC corrections on a rig equal to the model
        let mut u = u;
        let mut line = format!("  η per ILC correction: {:.4} %", worst(&eta));
        for _ in 0..3 {
            let y = model.simulate(&u).unwrap();
            let e = desired.sub(&y).unwrap();
            drop(y);
            let t = Instant::now();
            let (du, _) = inv.drives_owned(e).unwrap();
            let dt = t.elapsed().as_secs_f64();
            u = u.add(&du).unwrap();
            eta =
                reverso::metrics::eta_per_channel(&desired, &model.simulate(&u).unwrap()).unwrap();
            line.push_str(&format!(" → {:.4} % ({dt:.1} s)", worst(&eta)));
        }
        println!("{line}");
    }
    // the plain reference: CG on the 6-mass chain at N = 1e5
    let len = 100_000;
    let model = chain(6, fs, 1.0);
    let truth = random(&RandomSpec::flat(
        6,
        fs,
        len as f64 / fs,
        (0.5, 40.0),
        1.0,
        3,
        1.0,
    ))
    .unwrap();
    let desired = model.simulate(&truth).unwrap();
    let t = Instant::now();
    let circ = OptimalInverse::new(
        &model,
        &OptimalOptions {
            max_cg: 0,
            ..Default::default()
        },
    )
    .unwrap();
    let (uc, sc) = circ.drives_for(&desired).unwrap();
    let tc = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let cg = OptimalInverse::new(&model, &OptimalOptions::default()).unwrap();
    let (ug, sg) = cg.drives_for(&desired).unwrap();
    let tg = t.elapsed().as_secs_f64();
    let gap = uc
        .data()
        .iter()
        .zip(ug.data())
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f64, f64::max);
    let eta_of = |u: &Signals| {
        let e = reverso::metrics::eta_per_channel(&desired, &model.simulate(u).unwrap()).unwrap();
        e.iter().fold(0.0f64, |a, v| a.max(*v))
    };
    println!(
        "  reference: CG (default options) on the 6-mass chain, N = {len}: {tg:.2} s, {} \
         iterations (residual {:.1e}), η {:.3} %; the circulant route {tc:.2} s ({} end \
         iterations), η {:.3} %: ×{:.1}; drives differ by {:.1e} of the CG drive's peak",
        sg.iterations,
        sg.residual,
        eta_of(&ug),
        sc.iterations,
        eta_of(&uc),
        tg / tc,
        gap / peak(ug.data())
    );
}

fn main() {
    if std::env::var("REVERSO_BENCH_ONLY").is_ok_and(|v| v == "chains") {
        chains();
        return;
    }
    let wide_n = std::env::var("REVERSO_BENCH_WIDE_SAMPLES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1_000_000);
    // REVERSO_BENCH_ONLY=wide runs the lab-width part alone
    if std::env::var("REVERSO_BENCH_ONLY").is_ok_and(|v| v == "wide") {
        wide(wide_n);
        return;
    }
    let n: usize = std::env::var("REVERSO_BENCH_SAMPLES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(100_000);
    let fs = 100.0;
    let s = plant(fs);
    let f = random(&RandomSpec::flat(
        2,
        fs,
        n as f64 / fs,
        (0.1, 10.0),
        10.0,
        5,
        2.0,
    ))
    .unwrap();
    let desired = s.simulate(&f).unwrap();
    let o = OptimalOptions {
        lambda: 1e-6,
        // unit weights, as the reference uses
        weights: vec![1.0],
        tol: 1e-6,
        max_cg: 5000,
        ..Default::default()
    };
    let t = Instant::now();
    let inv = OptimalInverse::new(&s, &o).unwrap();
    let (u, solve) = inv.solve(desired.data(), n).unwrap();
    let ours = t.elapsed().as_secs_f64();
    println!(
        "optimal: 2 × 2, 4 states, N = {n}: reverso {ours:.3} s ({} CG iterations, residual {:.1e}); goal ≤ 2 s: {}",
        solve.iterations,
        solve.residual,
        if ours <= 2.0 { "met" } else { "NOT met" }
    );
    // plain CG (no preconditioner) on the same record: the gain of the circulant preconditioner
    let plain = OptimalInverse::new(
        &s,
        &OptimalOptions {
            precondition: false,
            ..o.clone()
        },
    )
    .unwrap();
    let t = Instant::now();
    let (up, sp) = plain.solve(desired.data(), n).unwrap();
    let tp = t.elapsed().as_secs_f64();
    // both stop at the same relative residual; what they are judged on is the objective
    let lam = o.lambda * inv.scale;
    let cost = |u: &[f64]| -> f64 {
        let y = inv.forward(u, n);
        let e: f64 = y
            .iter()
            .zip(desired.data())
            .map(|(a, b)| (a - b).powi(2))
            .sum();
        e + lam * u.iter().map(|v| v * v).sum::<f64>()
    };
    let (j, jp) = (cost(&u), cost(&up));
    println!(
        "  plain CG (no preconditioner): {tp:.3} s ({} iterations): ×{:.1}; objective J {j:.6e} (preconditioned) against {jp:.6e} (plain)",
        sp.iterations,
        tp / ours
    );
    // drive limits at 70 % of the free drive's peak
    let bound = 0.7 * u.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let bounded = OptimalInverse::new(
        &s,
        &OptimalOptions {
            bounds: vec![(-bound, bound)],
            max_cg: 100_000,
            ..o.clone()
        },
    )
    .unwrap();
    let t = Instant::now();
    let (ub, sb) = bounded.solve(desired.data(), n).unwrap();
    let tb = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let (us, its) = spg(&inv, desired.data(), &u, n, lam, bound, o.tol);
    let ts = t.elapsed().as_secs_f64() + ours;
    let (jb, js) = (cost(&ub), cost(&us));
    println!(
        "  bounded (|u| ≤ {bound:.1}, 70 % of the free peak): reverso {tb:.3} s ({} products, projected gradient {:.1e}); reference SPG from the same start {ts:.3} s ({its} iterations): ×{:.1}; J {jb:.6e} against {js:.6e}",
        sb.iterations,
        sb.residual,
        ts / tb
    );
    // a long record: ten times the samples
    let long = 10 * n;
    let fl = random(&RandomSpec::flat(
        2,
        fs,
        long as f64 / fs,
        (0.1, 10.0),
        10.0,
        6,
        2.0,
    ))
    .unwrap();
    let dl = s.simulate(&fl).unwrap();
    let t = Instant::now();
    let (_, sl) = inv.solve(dl.data(), long).unwrap();
    println!(
        "  N = {long}: reverso {:.3} s ({} iterations, residual {:.1e})",
        t.elapsed().as_secs_f64(),
        sl.iterations,
        sl.residual
    );
    let h = markov(&s);
    // the reference on a tenth of the record (it is O(N·L) per product), scaled up linearly
    let short = (n / 10).max(1000).min(n);
    let head: Vec<f64> = (0..2)
        .flat_map(|i| desired.channel(i)[..short].to_vec())
        .collect();
    let t = Instant::now();
    let (ur, it) = reference(&h, &head, short, o.lambda * inv.scale, o.tol);
    let tr = t.elapsed().as_secs_f64() * n as f64 / short as f64;
    let (us, _) = inv.solve(&head, short).unwrap();
    let diff = ur
        .iter()
        .zip(&us)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f64, f64::max);
    let scale = us.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    println!(
        "  reference (Markov convolution, L = {}): {tr:.1} s for N = {n} (measured on {short}, {it} iterations): ×{:.0}; drives agree to {:.1e} of the peak",
        h.len(),
        tr / ours,
        diff / scale
    );
    assert_eq!(u.len(), 2 * n);
    if wide_n > 0 {
        wide(wide_n);
    }
    chains();
}

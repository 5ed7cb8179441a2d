//! Identification benchmark: per-channel MISO ARX models of 8 drives × 8 responses, order 10,
//! N = 1e6 samples (set `REVERSO_BENCH_SAMPLES` to change), as reversed inverse models — all eight
//! channel models, normal equations from lagged cross-products (goal ≤ 0.5 s, memory ≤ 1.2 × the
//! data). Reference in the same run: the plain method that builds the N × d regressor matrix of one
//! channel and solves it by Householder QR (faer); its time is multiplied by the eight channels.
//! The two solutions are compared.
//!
//! Then the normal models at orders 2…12, as `ident::scan` identifies them (`arx_orders`: one
//! pass of lagged products for every order) against `arx` at each order (one pass per order);
//! the models are compared bit for bit.
//!
//! Then every order 1…12 of every channel by order-recursive least squares (`ident::orders`:
//! one Cholesky factor of the largest problem, validation by simulation on the last 30 %)
//! against refitting each order on the same rows and simulating it (goal ≥ × 5); the losses
//! are compared.
//!
//! Run: `cargo bench --bench ident`.

use reverso::ident::orders::{order_scan, order_scan_by, Criterion};
use reverso::ident::{arx, arx_orders, ArxOptions, Kind};
use reverso::signal::Signals;
use std::time::Instant;

mod common;
use common::chain_data;

fn timed<T>(f: impl FnOnce() -> T) -> (f64, T) {
    let t = Instant::now();
    let v = f();
    (t.elapsed().as_secs_f64(), v)
}

/// The plain method for output channel `i` of the reversed inverse: regressor matrix and QR.
fn reference(u: &Signals, y: &Signals, i: usize, na: usize) -> Vec<f64> {
    let n = u.len();
    let rev = |s: &Signals, c: usize, t: usize| s.channel(c)[n - 1 - t];
    let (p, q) = (u.channels(), y.channels());
    let d = na + q * (na + 1) + (p - 1) * na;
    let rows = n - na;
    let mut phi = faer::Mat::<f64>::zeros(rows, d);
    let mut rhs = faer::Mat::<f64>::zeros(rows, 1);
    for k in na..n {
        let r = k - na;
        let mut col = 0;
        for l in 1..=na {
            phi[(r, col)] = rev(u, i, k - l);
            col += 1;
        }
        for j in 0..q {
            for l in 0..=na {
                phi[(r, col)] = rev(y, j, k - l);
                col += 1;
            }
        }
        for o in 0..p {
            if o != i {
                for l in 1..=na {
                    phi[(r, col)] = rev(u, o, k - l);
                    col += 1;
                }
            }
        }
        rhs[(r, 0)] = rev(u, i, k);
    }
    use faer::linalg::solvers::SolveLstsq;
    let x = phi.qr().solve_lstsq(&rhs);
    (0..d).map(|j| x[(j, 0)]).collect()
}

fn main() {
    let n: usize = std::env::var("REVERSO_BENCH_SAMPLES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1_000_000);
    // REVERSO_BENCH_CHANNELS=64 runs the large case (64 × 64, order 10; goal ≤ 30 s), without
    // the reference, whose regressor matrix alone would take 11 GB
    let m: usize = std::env::var("REVERSO_BENCH_CHANNELS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(8);
    if m != 8 {
        large(n, m);
        return;
    }
    // 1 % measurement noise keeps the problem well posed, as on a rig
    let (u, y) = chain_data(8, n);
    let na = 10;
    let o = ArxOptions::least_squares(Kind::ReversedInverse, vec![na]);
    let (t, m) = timed(|| arx(&u, &y, &o).unwrap());
    let normal = ArxOptions {
        kind: Kind::Normal,
        ..o.clone()
    };
    let (tn, mn) = timed(|| arx(&u, &y, &normal).unwrap());
    let (tf, fit) = timed(|| mn.fit());
    println!(
        "ident::arx 8 × 8, order 10, N = {n}, normal models: {tn:.3} s; their simulation fit \
         (a full simulation of the record, on first use of model.fit) {tf:.3} s, η {:.3} % on \
         channel 1",
        fit[0]
    );
    let (tr, theta) = timed(|| reference(&u, &y, 0, na));
    let ch = &m.channels[0];
    let ours: Vec<f64> = ch.a[1..]
        .iter()
        .map(|a| -a)
        .chain(ch.b.iter().flatten().copied())
        .chain(ch.c.iter().flatten().copied())
        .collect();
    let scale = theta.iter().map(|v| v.abs()).fold(0.0, f64::max);
    let diff = ours
        .iter()
        .zip(&theta)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    println!(
        "ident::arx 8 × 8, order 10, N = {n}, reversed inverse: reverso {t:.3} s for all 8 channels (fit η {:.2} % on channel 1); \
         regressor+QR reference {tr:.3} s for one channel ≈ {:.1} s for eight, speed-up ×{:.0}; \
         max parameter difference {:.1e} (relative to max |θ| {scale:.2e}); data {:.0} MB, \
         reference regressor matrix {:.0} MB",
        m.fit()[0],
        tr * 8.0,
        tr * 8.0 / t,
        diff / scale,
        (u.data().len() + y.data().len()) as f64 * 8.0 / 1e6,
        (n - na) as f64 * theta.len() as f64 * 8.0 / 1e6
    );
    // the orders of a scan: one pass of products for all of them, against one per order
    let orders: Vec<usize> = (2..=12).collect();
    let (ts, shared) = timed(|| arx_orders(&u, &y, &normal, &orders));
    let (tp, alone) = timed(|| {
        orders
            .iter()
            .map(|&na| {
                let o = ArxOptions {
                    order: vec![na],
                    ..normal.clone()
                };
                arx(&u, &y, &o)
            })
            .collect::<Vec<_>>()
    });
    let same = shared.iter().zip(&alone).all(|(a, b)| match (a, b) {
        (Ok(a), Ok(b)) => a.channels == b.channels,
        (Err(_), Err(_)) => true,
        _ => false,
    });
    println!(
        "ident::arx_orders 8 × 8, orders 2…12 (as ident::scan), N = {n}: one pass of lagged \
         products {ts:.3} s; one pass per order {tp:.3} s → ×{:.2}; models identical to the bit: {}",
        tp / ts,
        if same { "yes" } else { "NO" }
    );
    // order-recursive least squares: every order 1…12 of every channel from one factorisation
    // of the largest problem, validated on the last 30 %, against refitting each order (its own
    // lagged products and solve on the same rows) and simulating it on the same validation part
    let top = 12;
    let cut = (0.7 * n as f64).round() as usize;
    let (to, scan) = timed(|| order_scan(&u, &y, &normal, top, 0.3).unwrap());
    let val = |s: &Signals| s.slice_samples(cut, n).unwrap();
    let (uv, yv) = (val(&u), val(&y));
    // the refit of order na on the rows the scan uses (those of the largest order)
    let refit = |na: usize| {
        let part = |s: &Signals| s.slice_samples(top - na, cut).unwrap();
        let o = ArxOptions {
            order: vec![na],
            ..normal.clone()
        };
        arx(&part(&u), &part(&y), &o).unwrap()
    };
    let (tr, refits) = timed(|| {
        (1..=top)
            .map(|na| {
                let m = refit(na);
                let sim = m.simulate_with_start(&uv, Some(&yv)).unwrap();
                let eta = reverso::metrics::eta(yv.channel(0), sim.channel(0));
                (m, eta)
            })
            .collect::<Vec<_>>()
    });
    let gap = refits
        .iter()
        .enumerate()
        .flat_map(|(k, (m, _))| {
            let scan = &scan;
            m.channels
                .iter()
                .enumerate()
                .map(move |(i, c)| (scan.rows[i][k].loss - c.loss).abs() / c.loss)
        })
        .fold(0.0f64, f64::max);
    // the fits alone (MDL chooses; nothing simulated) against refitting each order
    let (tm, by_mdl) = timed(|| order_scan_by(&u, &y, &normal, top, 0.3, Criterion::Mdl).unwrap());
    let (tf, _) = timed(|| (1..=top).map(refit).collect::<Vec<_>>());
    println!(
        "ident::orders 8 × 8, orders 1…{top}, N = {n}, the fits alone (criterion MDL): \
         order-recursive {tm:.2} s; refitting each order {tf:.2} s → ×{:.1}; MDL chooses {:?}",
        tf / tm,
        by_mdl.chosen
    );
    println!(
        "ident::orders 8 × 8, orders 1…{top}, N = {n}, validation 30 %: order-recursive {to:.2} s; \
         refitting each order (and simulating it) {tr:.2} s → ×{:.1}; losses agree to {gap:.1e} \
         relative; chosen orders {:?} (refit validation η at order 10, channel 1: {:.3} %)",
        tr / to,
        scan.chosen,
        refits[9].1
    );
}

fn large(n: usize, m: usize) {
    let (u, y) = chain_data(m, n);
    let o = ArxOptions::least_squares(Kind::ReversedInverse, vec![10]);
    let (t, model) = timed(|| arx(&u, &y, &o).unwrap());
    println!(
        "ident::arx {m} × {m}, order 10, N = {n}, reversed inverse: {t:.2} s for all {m} channels \
         ({} parameters each; data {:.0} MB)",
        model.channels[0].params,
        (u.data().len() + y.data().len()) as f64 * 8.0 / 1e6
    );
}

//! Subspace identification benchmark: `ident::subspace` of the m × m chain plant (2 × 2 and
//! 8 × 8), N = 1e6 samples (`REVERSO_BENCH_SAMPLES` changes it), 10 past and 10 future block
//! rows — time and peak memory. Its block Hankel data are never formed: one pass of lagged
//! products gives their Gram matrix. Reference in the same run: the plain method, which builds
//! the N × 2·10·2m block Hankel matrix and takes its Householder QR (faer) for the LQ factor;
//! the canonical correlations both give are compared. The reference runs where its matrix fits
//! in `REVERSO_BENCH_REF_GB` (default 6 GB); the largest N it could hold in this machine's
//! memory is printed either way.
//!
//! `REVERSO_BENCH_CHANNELS=64` runs the lab size (64 × 64) alone, without the reference.
//!
//! Run: `cargo bench --bench subspace`.

use reverso::ident::subspace::{subspace, Refine, SubspaceModel, SubspaceOptions};
use reverso::ident::Kind;
use reverso::signal::Signals;
use std::time::Instant;

mod common;
use common::{chain_data, peak_rss, reset_peak, rss};

fn timed<T>(f: impl FnOnce() -> T) -> (f64, T) {
    let t = Instant::now();
    let v = f();
    (t.elapsed().as_secs_f64(), v)
}

/// The plain method: the block Hankel matrix [Uf; Up; Yp; Yf] (one row per time step), its
/// Householder QR, L = Rᵀ, and the canonical correlations of L32 against L32 L32ᵀ + L33 L33ᵀ.
fn reference(u: &Signals, y: &Signals, h: usize) -> Vec<f64> {
    let (m, l, n) = (u.channels(), y.channels(), u.len());
    let d = 2 * h * (m + l);
    let rows = n - 2 * h + 1;
    let mut hk = faer::Mat::<f64>::zeros(rows, d);
    for r in 0..rows {
        let k = r + h; // the present sample of row r
        let mut col = 0;
        for i in 0..h {
            for j in 0..m {
                hk[(r, col)] = u.channel(j)[k + i];
                col += 1;
            }
        }
        for i in 1..=h {
            for j in 0..m {
                hk[(r, col)] = u.channel(j)[k - i];
                col += 1;
            }
        }
        for i in 1..=h {
            for j in 0..l {
                hk[(r, col)] = y.channel(j)[k - i];
                col += 1;
            }
        }
        for i in 0..h {
            for j in 0..l {
                hk[(r, col)] = y.channel(j)[k + i];
                col += 1;
            }
        }
    }
    // Householder QR in place (the matrix and one block of coefficients: the least memory
    // the plain method can take); R is its upper triangle
    use faer::dyn_stack::{MemBuffer, MemStack};
    use faer::linalg::qr::no_pivoting::factor;
    // one thread: the crate builds faer without rayon (ours splits its products over two)
    let par = faer::Par::Seq;
    let bs = factor::recommended_block_size::<f64>(rows, d);
    let mut coeff = faer::Mat::<f64>::zeros(bs, d);
    let mut mem = MemBuffer::new(factor::qr_in_place_scratch::<f64>(
        rows,
        d,
        bs,
        par,
        Default::default(),
    ));
    factor::qr_in_place(
        hk.as_mut(),
        coeff.as_mut(),
        par,
        MemStack::new(&mut mem),
        Default::default(),
    );
    let mut lt = faer::Mat::<f64>::zeros(d, d);
    for i in 0..d {
        for j in i..d {
            lt[(j, i)] = hk[(i, j)];
        }
    }
    drop(hk);
    let (a, b, c) = (h * m, h * (m + l), h * l);
    let l32 = lt.submatrix(a + b, a, c, b).to_owned();
    let l33 = lt.submatrix(a + b, a + b, c, c).to_owned();
    let sff = &l32 * l32.transpose() + &l33 * l33.transpose();
    let e = sff.self_adjoint_eigen(faer::Side::Lower).unwrap();
    let (vals, vecs) = (e.S(), e.U());
    let top = (0..c).map(|i| vals[i]).fold(0.0f64, f64::max);
    let mut w1 = faer::Mat::<f64>::zeros(c, c);
    for k in 0..c {
        if vals[k] > 1e-12 * top {
            let s = 1.0 / vals[k].sqrt();
            for i in 0..c {
                for j in 0..c {
                    w1[(i, j)] += s * vecs[(i, k)] * vecs[(j, k)];
                }
            }
        }
    }
    let sv = (&w1 * &l32).singular_values().unwrap();
    let mut out: Vec<f64> = sv.into_iter().map(|s| s.min(1.0)).collect();
    out.sort_by(|a, b| b.total_cmp(a));
    out
}

fn ours(u: &Signals, y: &Signals, refine: Refine) -> (f64, u64, SubspaceModel) {
    let base = rss();
    reset_peak();
    let mut o = SubspaceOptions::new(Kind::Normal);
    o.refine = refine;
    let (t, m) = timed(|| subspace(u, y, &o).unwrap());
    (t, peak_rss().saturating_sub(base), m)
}

fn mb(b: u64) -> f64 {
    b as f64 / 1e6
}

fn main() {
    let n: usize = std::env::var("REVERSO_BENCH_SAMPLES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1_000_000);
    let cap_gb: f64 = std::env::var("REVERSO_BENCH_REF_GB")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(6.0);
    let sizes: Vec<usize> = match std::env::var("REVERSO_BENCH_CHANNELS") {
        Ok(v) => vec![v.parse().unwrap_or(8)],
        Err(_) => vec![2, 8],
    };
    let memory = std::fs::read_to_string("/proc/meminfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("MemTotal:"))
                .and_then(|l| l.split_whitespace().nth(1)?.parse::<f64>().ok())
        })
        .map_or(0.0, |kb| kb * 1024.0);
    let h = 10;
    for m in sizes {
        let (u, y) = chain_data(m, n);
        let data_mb = (u.data().len() + y.data().len()) as f64 * 8.0 / 1e6;
        let (t, peak, model) = ours(&u, &y, Refine::Auto);
        println!(
            "ident::subspace {m} × {m}, N = {n}, horizon {h}: {t:.2} s, peak memory {} above \
             the data ({data_mb:.0} MB); {}",
            if peak < 1_000_000 {
                "under 1 MB".to_string()
            } else {
                format!("{:.0} MB", mb(peak))
            },
            model.reason
        );
        // the refinement's cost grows as (n m)² m per sample: shown up to 8 × 8
        if m <= 8 && model.reason.contains("output error would") {
            let (tr, peak_r, refined) = ours(&u, &y, Refine::Always);
            println!(
                "    with B and D refined on the output error: {tr:.2} s, peak {:.0} MB; fit η \
                 {:.3} % against {:.3} % (channel 1)",
                mb(peak_r),
                refined.fit()[0],
                model.fit()[0]
            );
        }
        let d = 2 * h * 2 * m;
        let bytes = (n - 2 * h + 1) as f64 * d as f64 * 8.0;
        let largest = memory / (d as f64 * 8.0);
        if m > 8 || bytes > cap_gb * 1e9 {
            println!(
                "    reference (block Hankel matrix + QR): not run — its matrix alone is {:.1} GB \
                 (cap {cap_gb} GB); in this machine's {:.0} GB it could hold N ≤ {:.2e}",
                bytes / 1e9,
                memory / 1e9,
                largest
            );
            continue;
        }
        let base = rss();
        reset_peak();
        let (tr, corr) = timed(|| reference(&u, &y, h));
        let peak_ref = peak_rss().saturating_sub(base);
        let k = (model.states() + 2).min(corr.len());
        let diff = corr[..k]
            .iter()
            .zip(&model.correlations)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0f64, f64::max);
        // below a megabyte the peak is within the measurement's page noise
        let less = if peak < 1_000_000 {
            format!("over ×{:.0} less memory", peak_ref as f64 / 1e6)
        } else {
            format!("×{:.0} less memory", peak_ref as f64 / peak as f64)
        };
        println!(
            "    reference (block Hankel matrix {:.0} MB + Householder QR in place, one thread): \
             {tr:.2} s, peak {:.0} MB above the data → ours ×{:.1} faster, {less}; canonical \
             correlations agree to {diff:.1e} (first {k}); the largest N whose Hankel matrix \
             fits this machine's {:.0} GB: {:.2e}",
            bytes / 1e6,
            mb(peak_ref),
            tr / t,
            memory / 1e9,
            largest
        );
    }
}

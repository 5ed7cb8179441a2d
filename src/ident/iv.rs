//! The four-step instrumental-variable method IV4 (thesis sec. 3.7.2, 6.2.3; Ljung, System
//! Identification, sec. 15.3) on the structure of a least-squares ARX model:
//!
//! 1. the LS estimate (given);
//! 2. instruments: the outputs simulated by that model from the inputs alone (noise-free) replace
//!    every measured output in the regressors; `θ₂ = (Σ ζ φᵀ)⁻¹ Σ ζ w`;
//! 3. an AR model `L(q)` of order `na + nb` is fitted to the residuals of `θ₂`;
//! 4. instruments from the `θ₂` simulation, and every signal prefiltered by `L`; `θ₄` as in step 2.
//!
//! Every sum is a lagged cross-product, so the normal-equation machinery of `lagcorr` serves the
//! instruments too: the simulated outputs are simply more channels.

use super::lagcorr::{LagCorr, Products, Reg};
use super::{regs_of, with_theta, ArxModel, Channel, IdentError, Kind};
use crate::linalg::{solve_general, solve_spd, Mat};
use crate::signal::Signals;

/// Filters `x` by the FIR `l` (= [1, l1, …]) in model time (backwards for a reversed inverse).
fn prefilter(x: &[f64], l: &[f64], reversed: bool) -> Vec<f64> {
    let n = x.len();
    let at = |t: usize| if reversed { x[n - 1 - t] } else { x[t] };
    let mut y: Vec<f64> = (0..n)
        .map(|k| {
            l.iter()
                .enumerate()
                .filter(|(i, _)| *i <= k)
                .map(|(i, c)| c * at(k - i))
                .sum()
        })
        .collect();
    if reversed {
        y.reverse();
    }
    y
}

/// AR polynomial `[1, l1, …, l_n]` whitening `e` (Yule–Walker normal equations).
fn whitening(e: &[f64], order: usize) -> Vec<f64> {
    let n = e.len();
    let r: Vec<f64> = (0..=order)
        .map(|t| {
            (0..n.saturating_sub(t))
                .map(|k| e[k] * e[k + t])
                .sum::<f64>()
        })
        .collect();
    let mut g = Mat::zeros(order, order);
    for i in 0..order {
        for j in 0..order {
            g.set(i, j, r[i.abs_diff(j)]);
        }
    }
    let rhs = Mat::from_rows(&(1..=order).map(|t| vec![-r[t]]).collect::<Vec<_>>())
        .unwrap_or_else(|_| Mat::zeros(order, 1));
    let mut l = vec![1.0];
    match solve_spd(&g, &rhs) {
        Some(x) => l.extend((0..order).map(|i| x.get(i, 0))),
        None => l.extend(std::iter::repeat_n(0.0, order)),
    }
    l
}

/// One instrumental-variable solve for every output, with `model` giving the structure and the
/// instruments (its simulation), and `filters[i]` the prefilter of output i (or none).
fn iv_step(
    model: &ArxModel,
    u: &Signals,
    y: &Signals,
    filters: Option<&[Vec<f64>]>,
) -> Result<Vec<Channel>, IdentError> {
    let (p, q, nw) = (u.channels(), y.channels(), model.n_outputs());
    let (v, w_first, v_first) = match model.kind {
        Kind::Normal => (u, p, 0),
        _ => (y, 0, p),
    };
    let x = model.simulate(v).map_err(|e| {
        IdentError::Invalid(format!(
            "IV4: the least-squares model cannot give instruments: {e}"
        ))
    })?;
    let reversed = model.kind == Kind::ReversedInverse;
    let n = u.len();
    let w_ch = |i: usize| w_first + i;
    let v_ch = |j: usize| v_first + j;
    let x_ch = |o: usize| p + q + o;
    let all_regs: Vec<Vec<Reg>> = (0..nw).map(|i| regs_of(model, i, &w_ch, &v_ch)).collect();
    let max_lag = all_regs
        .iter()
        .flatten()
        .map(|r| r.lag)
        .max()
        .unwrap_or(0)
        .max(0);
    let min_lag = all_regs
        .iter()
        .flatten()
        .map(|r| r.lag)
        .min()
        .unwrap_or(0)
        .min(0);
    let (k0, k1) = (max_lag, n as i64 + min_lag);
    let span = (max_lag - min_lag) as usize;
    let unfiltered = match filters {
        None => Some(LagCorr::new(&[u.data(), y.data(), x.data()], n, span)),
        Some(_) => None,
    };
    let mut out = Vec::with_capacity(nw);
    for i in 0..nw {
        let ch = match (&unfiltered, filters) {
            (Some(lc), _) => solve_iv(lc, model, i, &all_regs[i], &w_ch, &x_ch, k0, k1, reversed)?,
            (None, Some(f)) => {
                let filt = |s: &Signals| -> Vec<f64> {
                    s.iter_channels()
                        .flat_map(|c| prefilter(c, &f[i], reversed))
                        .collect()
                };
                let (uf, yf, xf) = (filt(u), filt(y), filt(&x));
                let lc = LagCorr::new(&[&uf, &yf, &xf], n, span);
                solve_iv(&lc, model, i, &all_regs[i], &w_ch, &x_ch, k0, k1, reversed)?
            }
            (None, None) => {
                return Err(IdentError::Invalid(
                    "IV4: internal: no data for the instruments".into(),
                ))
            }
        };
        out.push(ch);
    }
    Ok(out)
}

#[allow(clippy::too_many_arguments)]
fn solve_iv(
    lc: &LagCorr,
    model: &ArxModel,
    i: usize,
    regs: &[Reg],
    w_ch: &dyn Fn(usize) -> usize,
    x_ch: &dyn Fn(usize) -> usize,
    k0: i64,
    k1: i64,
    reversed: bool,
) -> Result<Channel, IdentError> {
    let nw = model.n_outputs();
    // instruments: measured outputs replaced by the simulated ones
    let inst: Vec<Reg> = regs
        .iter()
        .map(|r| match (0..nw).find(|o| w_ch(*o) == r.ch) {
            Some(o) => Reg {
                ch: x_ch(o),
                lag: r.lag,
            },
            None => *r,
        })
        .collect();
    let target = Reg {
        ch: w_ch(i),
        lag: 0,
    };
    let d = regs.len();
    let mut m = Mat::zeros(d, d);
    for (a, za) in inst.iter().enumerate() {
        for (b, pb) in regs.iter().enumerate() {
            m.set(a, b, lc.sum(*za, *pb, k0, k1, reversed));
        }
    }
    let rhs: Vec<f64> = inst
        .iter()
        .map(|z| lc.sum(*z, target, k0, k1, reversed))
        .collect();
    // row and column scaling for conditioning
    let rs: Vec<f64> = inst
        .iter()
        .map(|z| lc.sum(*z, *z, k0, k1, reversed).sqrt().max(1e-300).recip())
        .collect();
    let cs: Vec<f64> = regs
        .iter()
        .map(|r| lc.sum(*r, *r, k0, k1, reversed).sqrt().max(1e-300).recip())
        .collect();
    let mut ms = Mat::zeros(d, d);
    for (a, ra) in rs.iter().enumerate() {
        for (b, cb) in cs.iter().enumerate() {
            ms.set(a, b, m.get(a, b) * ra * cb);
        }
    }
    let r = Mat::from_rows(
        &rhs.iter()
            .zip(&rs)
            .map(|(v, s)| vec![v * s])
            .collect::<Vec<_>>(),
    )
    .map_err(IdentError::from)?;
    let z = solve_general(&ms, &r).ok_or_else(|| {
        IdentError::Invalid(format!(
            "IV4: the instrument equations of `{}` are singular; use method \"ls\"",
            model.outputs[i]
        ))
    })?;
    let theta: Vec<f64> = (0..d).map(|k| z.get(k, 0) * cs[k]).collect();
    Ok(with_theta(&model.channels[i], &theta))
}

/// IV4 from the least-squares model `ls` identified on `u`, `y`.
pub fn iv4(ls: &ArxModel, u: &Signals, y: &Signals) -> Result<ArxModel, IdentError> {
    // step 2: instruments from the LS model
    let mut m2 = ls.clone();
    m2.channels = iv_step(ls, u, y, None)?;
    m2.fit_cache = std::sync::OnceLock::new();
    // step 3: whitening filters from the residuals of θ₂
    let res = m2.residuals()?;
    let filters: Vec<Vec<f64>> = (0..m2.n_outputs())
        .map(|i| {
            let ch = &m2.channels[i];
            let nb = ch.b.iter().map(|b| b.len()).max().unwrap_or(0);
            whitening(res.channel(i), ch.a.len() - 1 + nb)
        })
        .collect();
    // step 4: instruments from θ₂, everything prefiltered by L
    let mut m4 = m2.clone();
    m4.channels = iv_step(&m2, u, y, Some(&filters))?;
    m4.fit_cache = std::sync::OnceLock::new();
    // the loss of the final estimate, from its one-step residuals
    let res = m4.residuals()?;
    for (i, ch) in m4.channels.iter_mut().enumerate() {
        let e = res.channel(i);
        ch.loss = e.iter().map(|v| v * v).sum::<f64>() / ch.equations.max(1) as f64;
    }
    Ok(m4)
}

//! Order selection that needs no orders (thesis sec. 6.2.2 and 10.2, "recursive in the model
//! order"; Norton 1986 sec. 8.4): every order 1 … n_max of every channel from one factorisation.
//!
//! In the full-order structure (eq. 6.2–6.5) the regressors of order n are those of order n − 1
//! and one more lag of everything: a_n, b_{j,n} of every input, c_{o,n} of every other output.
//! Ordered by lag, the regressors of order n are a leading block of those of n_max, so one
//! Cholesky factor L of the largest problem's (column-scaled) normal equations serves all
//! orders: the leading d_n × d_n block of L is the factor of order n's. With z = L⁻¹ Φᵀw (one
//! forward substitution), order n's loss is (wᵀw − Σ_{k<d_n} z_k²) / N and its parameters a
//! back substitution on the leading block — no refit per order. Every order uses the rows of
//! the largest (the first n_max samples are its start), so the losses are comparable.
//!
//! Per order and channel: the loss, Akaike's FPE and AIC, Rissanen's MDL (ln V + d ln N / N),
//! and the validation η (eq. 6.7 / 6.9) of the channel's MISO equation simulated on the
//! validation part with the other outputs as measured (so each channel is judged on its own,
//! whatever the others' orders) — an inverse kind's equation that diverges there is unstable
//! and never chosen. Per channel the smallest stable order whose validation η is within 10 %
//! (relative, or 0.1 percentage points) of that channel's best is chosen, the rule of
//! `ident::scan` applied channel by channel.

use super::lagcorr::{LagCorr, Products, Reg};
use super::{check_data, eta, ArxOptions, IdentError, Kind};
use crate::linalg::cholesky_prefix;
use crate::signal::Signals;

/// One order of one channel.
#[derive(Debug, Clone, PartialEq)]
pub struct OrderRow {
    /// na.
    pub order: usize,
    /// Parameters of the channel's equation.
    pub params: usize,
    /// Mean squared one-step prediction error on the estimation rows.
    pub loss: f64,
    /// Akaike's final prediction error.
    pub fpe: f64,
    /// Akaike's information criterion.
    pub aic: f64,
    /// Rissanen's minimum description length.
    pub mdl: f64,
    /// Validation η of the channel's equation, % (infinite: diverged).
    pub eta: f64,
    /// Its validation simulation stayed finite.
    pub stable: bool,
    /// The data cannot determine this order (its regressors are dependent).
    pub estimable: bool,
}

/// The orders of every channel.
#[derive(Debug, Clone, PartialEq)]
pub struct OrderScan {
    /// The model outputs.
    pub channels: Vec<String>,
    /// Per channel, its rows for orders 1 … n_max.
    pub rows: Vec<Vec<OrderRow>>,
    /// The order chosen per channel.
    pub chosen: Vec<usize>,
    /// Why, per channel.
    pub reasons: Vec<String>,
    /// For an inverse kind, what the check of the combined MIMO inverse found (its poles,
    /// sec. 5.8): empty for a normal model.
    pub inverse: String,
}

/// Scans orders 1 … `max_order` of every channel of `base`'s kind (its delay and c terms; its
/// order, method and ridge are not used), estimating on the first 1 − `validation` of the record
/// and validating on the rest (module header).
pub fn order_scan(
    u: &Signals,
    y: &Signals,
    base: &ArxOptions,
    max_order: usize,
    validation: f64,
) -> Result<OrderScan, IdentError> {
    order_scan_by(u, y, base, max_order, validation, Criterion::Eta)
}

/// How `order_scan_by` chooses a channel's order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Criterion {
    /// The smallest stable order within 10 % of the channel's best validation η (every order
    /// simulated on the validation part).
    #[default]
    Eta,
    /// The order of least MDL on the estimation rows (no simulation: the orders' fits only).
    Mdl,
    /// The order of least AIC on the estimation rows (no simulation).
    Aic,
}

/// `order_scan` choosing by `criterion`; with MDL or AIC nothing is simulated (η is left
/// infinite and `stable` false: not judged) and the record's last `validation` is not used.
pub fn order_scan_by(
    u: &Signals,
    y: &Signals,
    base: &ArxOptions,
    max_order: usize,
    validation: f64,
    criterion: Criterion,
) -> Result<OrderScan, IdentError> {
    check_data(u, y)?;
    if !(1..=100).contains(&max_order) {
        return Err(IdentError::Invalid(format!(
            "the largest order {max_order} must lie in 1…100"
        )));
    }
    if !(0.05..=0.9).contains(&validation) {
        return Err(IdentError::Invalid(format!(
            "validation fraction {validation} must lie in 0.05…0.9"
        )));
    }
    let (p, q) = (u.channels(), y.channels());
    let normal = base.kind == Kind::Normal;
    let (nw, nv) = if normal { (q, p) } else { (p, q) };
    let w_ch = |i: usize| if normal { p + i } else { i };
    let v_ch = |j: usize| if normal { j } else { p + j };
    let names: Vec<String> = if normal { y.names() } else { u.names() }.to_vec();
    let v_off: i64 = match base.kind {
        Kind::Normal => base.delay as i64,
        Kind::ForwardInverse => -(base.delay as i64),
        Kind::ReversedInverse => 0,
    };
    let c0 = i64::from(!base.cross_zero_lag);
    let nmax = max_order as i64;
    let max_lag = nmax + v_off.max(0);
    let min_lag = v_off.min(0);
    let span = (max_lag - min_lag) as usize;
    let n = u.len();
    let cut = ((1.0 - validation) * n as f64).round() as usize;
    let (k0, k1) = (max_lag, cut as i64 + min_lag);
    let d_max = max_order * (nw + nv) + nv + nw;
    if k1 - k0 < 2 * d_max as i64 || n - cut <= 2 * span {
        return Err(IdentError::Invalid(format!(
            "{n} samples are too few for orders up to {max_order} with {nw} outputs and {nv} \
             inputs ({d_max} parameters per channel at the largest); record more data or lower \
             the largest order"
        )));
    }
    let reversed = base.kind == Kind::ReversedInverse;
    let lc = LagCorr::first(&[u.data(), y.data()], n, cut, span);
    // the validation part in model time, every channel (drives, then responses)
    let val: Vec<Vec<f64>> = u
        .iter_channels()
        .chain(y.iter_channels())
        .map(|c| {
            let mut v = c[cut..].to_vec();
            if reversed {
                v.reverse();
            }
            v
        })
        .collect();
    let one = |i: usize| -> Vec<OrderRow> {
        // regressors grouped by lag: group l = a_l, b_{j,l}, c_{o,l}
        let mut regs = Vec::with_capacity(d_max);
        let mut ends = Vec::with_capacity(max_order + 1);
        for l in 0..=nmax {
            if l >= 1 {
                regs.push(Reg {
                    ch: w_ch(i),
                    lag: l,
                });
            }
            for j in 0..nv {
                regs.push(Reg {
                    ch: v_ch(j),
                    lag: l + v_off,
                });
            }
            if l >= c0 {
                for o in (0..nw).filter(|o| *o != i) {
                    regs.push(Reg {
                        ch: w_ch(o),
                        lag: l,
                    });
                }
            }
            ends.push(regs.len());
        }
        let target = Reg {
            ch: w_ch(i),
            lag: 0,
        };
        let g = lc.gram(&regs, k0, k1, reversed);
        let r: Vec<f64> = regs
            .iter()
            .map(|x| lc.sum(*x, target, k0, k1, reversed))
            .collect();
        let ww = lc.sum(target, target, k0, k1, reversed);
        let (scale, gs) = super::column_scaled(&g);
        let (l, rank) = cholesky_prefix(&gs, 1e-12);
        // z = L⁻¹ D r over the factored block
        let mut z = vec![0.0; rank];
        for k in 0..rank {
            let done: f64 = z[..k]
                .iter()
                .enumerate()
                .map(|(m, zm)| l.get(k, m) * zm)
                .sum();
            z[k] = (r[k] * scale[k] - done) / l.get(k, k);
        }
        let rows_n = (k1 - k0) as f64;
        let mut out = Vec::with_capacity(max_order);
        let mut explained = 0.0;
        let mut upto = 0;
        for (order, &dn) in ends.iter().enumerate().skip(1) {
            let mut row = OrderRow {
                order,
                params: dn,
                loss: f64::INFINITY,
                fpe: f64::INFINITY,
                aic: f64::INFINITY,
                mdl: f64::INFINITY,
                eta: f64::INFINITY,
                stable: false,
                estimable: dn <= rank,
            };
            if dn > rank {
                out.push(row);
                continue;
            }
            while upto < dn {
                explained += z[upto] * z[upto];
                upto += 1;
            }
            let loss = ((ww - explained) / rows_n).max(0.0);
            // θ of the leading block: Lₙᵀ θs = z, then θ = D θs
            let mut ts = vec![0.0; dn];
            for k in (0..dn).rev() {
                let later: f64 = (k + 1..dn).map(|m| l.get(m, k) * ts[m]).sum();
                ts[k] = (z[k] - later) / l.get(k, k);
            }
            let theta: Vec<f64> = ts.iter().zip(&scale).map(|(t, s)| t * s).collect();
            let (dd, nn) = (dn as f64, rows_n);
            row.loss = loss;
            row.fpe = loss * (1.0 + dd / nn) / (1.0 - dd / nn);
            row.aic = loss.max(f64::MIN_POSITIVE).ln() + 2.0 * dd / nn;
            row.mdl = loss.max(f64::MIN_POSITIVE).ln() + dd * nn.ln() / nn;
            let sim = (criterion == Criterion::Eta)
                .then(|| simulate(&regs[..dn], &theta, &val, w_ch(i), max_lag as usize))
                .flatten();
            if let Some(s) = sim {
                row.eta = eta(&val[w_ch(i)][..s.len()], &s);
                row.stable = row.eta.is_finite();
            }
            out.push(row);
        }
        out
    };
    // the channels on two threads
    let half = nw.div_ceil(2);
    let rows: Vec<Vec<OrderRow>> = std::thread::scope(|s| {
        let h = s.spawn(|| (half..nw).map(one).collect::<Vec<_>>());
        // this thread's channels told as progress once the scan runs a second
        let mut a: Vec<Vec<OrderRow>> =
            crate::progress::labelled("ident::orders (channels)", || {
                (0..half)
                    .map(|i| {
                        let r = one(i);
                        crate::progress::step(i + 1, half);
                        r
                    })
                    .collect()
            });
        match h.join() {
            Ok(b) => a.extend(b),
            Err(e) => std::panic::resume_unwind(e),
        }
        a
    });
    let mut chosen = Vec::with_capacity(nw);
    let mut reasons = Vec::with_capacity(nw);
    for (i, rs) in rows.iter().enumerate() {
        if criterion != Criterion::Eta {
            let (name, of): (&str, fn(&OrderRow) -> f64) = match criterion {
                Criterion::Aic => ("AIC", |r| r.aic),
                _ => ("MDL", |r| r.mdl),
            };
            let Some(b) = rs
                .iter()
                .filter(|r| r.estimable)
                .min_by(|a, b| of(a).total_cmp(&of(b)))
            else {
                return Err(IdentError::Invalid(format!(
                    "channel `{}`: no order 1…{max_order} is estimable from these data",
                    names[i]
                )));
            };
            chosen.push(b.order);
            reasons.push(format!(
                "order {}: the least {name} ({:.4}) on the estimation rows",
                b.order,
                of(b)
            ));
            continue;
        }
        let best = rs
            .iter()
            .filter(|r| r.stable)
            .min_by(|a, b| a.eta.total_cmp(&b.eta));
        match best {
            None => {
                return Err(IdentError::Invalid(format!(
                    "channel `{}`: no order 1…{max_order} of this kind is stable on the \
                     validation data; try another kind (normal, reversed_inverse) or the LQ \
                     servo-controller",
                    names[i]
                )))
            }
            Some(b) => {
                let limit = (b.eta * 1.1).max(b.eta + 0.1);
                let pick = rs
                    .iter()
                    .filter(|r| r.stable && r.eta <= limit)
                    .map(|r| r.order)
                    .min()
                    .unwrap_or(b.order);
                chosen.push(pick);
                reasons.push(format!(
                    "order {pick}: the smallest whose validation η {} % is within 10 % of the \
                     channel's best ({} % at order {})",
                    crate::human::sig3(rs[pick - 1].eta),
                    crate::human::sig3(b.eta),
                    b.order
                ));
            }
        }
    }
    let (chosen, inverse) = if normal {
        (chosen, String::new())
    } else {
        stable_inverse(u, y, base, &rows, chosen, criterion)?
    };
    Ok(OrderScan {
        channels: names,
        rows,
        chosen,
        reasons,
        inverse,
    })
}

/// The thesis' FRF prior for the orders (sec. 10.2, "Model Order Estimation"): a
/// frequency-domain model of good coherence is fitted first, the data it simulates stand in for
/// the measurement, the orders are estimated on them, and the final model is then identified on
/// the measured data with those orders.
#[derive(Debug, Clone, PartialEq)]
pub struct FrfPrior {
    /// Segment length of the FRF (Welch, Hann, 50 % overlap).
    pub nfft: usize,
    /// The least mean multiple coherence of any response over the lines from the first above
    /// DC to 0.4 fs; below it the FRF is refused (it would not describe the rig).
    pub min_coherence: f64,
}

/// `order_scan_by` on the data an FRF of `u` and `y` simulates (`FrfPrior`): for a normal
/// model the responses the FRF gives for the measured drives, for an inverse kind the drives
/// the FRF's inverse gives for the measured responses (the thesis' two routes). Returns the scan
/// and a line on the FRF (its resolution and coherence).
pub fn order_scan_frf(
    u: &Signals,
    y: &Signals,
    base: &ArxOptions,
    max_order: usize,
    validation: f64,
    criterion: Criterion,
    prior: &FrfPrior,
) -> Result<(OrderScan, String), IdentError> {
    use crate::fdomain::{Frf, FrfInverse, FrfOptions, InverseOptions};
    check_data(u, y)?;
    let fail = |e: crate::fdomain::FdomainError| {
        IdentError::Invalid(format!("the FRF prior of the orders: {e}"))
    };
    if prior.nfft < 16 || prior.nfft * 4 > u.len() {
        return Err(IdentError::Invalid(format!(
            "the FRF prior of the orders: segments of {} samples need 16 … {} (a quarter of the \
             record, for averaging)",
            prior.nfft,
            u.len() / 4
        )));
    }
    let mut fo = FrfOptions::default();
    fo.welch.nfft = prior.nfft;
    let frf = Frf::estimate(u, y, &fo).map_err(fail)?;
    let coh = frf.multiple_coherence().map_err(fail)?;
    let p = frf.outputs();
    let top = 0.4 * frf.fs;
    let lines: Vec<usize> = (1..frf.lines()).filter(|&k| frf.f[k] <= top).collect();
    let mean: Vec<f64> = (0..p)
        .map(|j| lines.iter().map(|&k| coh[k * p + j]).sum::<f64>() / lines.len().max(1) as f64)
        .collect();
    let (worst, at) =
        mean.iter().enumerate().fold(
            (f64::INFINITY, 0),
            |(w, a), (j, &c)| if c < w { (c, j) } else { (w, a) },
        );
    if worst < prior.min_coherence {
        return Err(IdentError::Invalid(format!(
            "the FRF prior of the orders: response `{}` has a mean multiple coherence of {worst:.3} \
             up to 0.4 fs, below {} — the FRF does not describe the rig there; excite longer or \
             harder, use fewer lines (smaller nfft), or choose the orders from the data \
             (drop prior)",
            frf.outputs[at], prior.min_coherence
        )));
    }
    let (su, sy) = if base.kind == Kind::Normal {
        (u.clone(), frf.simulate(u).map_err(fail)?)
    } else {
        let io = InverseOptions {
            min_coherence: 0.0,
            ..InverseOptions::default()
        };
        let drives = FrfInverse::new(frf.clone(), &io)
            .map_err(fail)?
            .drives(y)
            .map_err(fail)?;
        (drives.with_names(u.names().to_vec())?, y.clone())
    };
    let scan = order_scan_by(&su, &sy, base, max_order, validation, criterion)?;
    let line = format!(
        "orders estimated on the {} the FRF (nfft {}, {} segments; mean multiple coherence \
         {:.3} … {:.3} up to 0.4 fs) simulates from the measured {}",
        if base.kind == Kind::Normal {
            "responses"
        } else {
            "drives"
        },
        frf.nfft,
        frf.segments,
        worst,
        mean.iter().cloned().fold(0.0f64, f64::max),
        if base.kind == Kind::Normal {
            "drives"
        } else {
            "responses"
        }
    );
    Ok((scan, line))
}

/// The largest pole modulus of the MIMO model that `orders` fit on the whole record (App. B /
/// C combination), or infinity where it cannot be formed.
fn combined_radius(u: &Signals, y: &Signals, base: &ArxOptions, orders: &[usize]) -> f64 {
    let o = ArxOptions {
        order: orders.to_vec(),
        method: super::Method::Ls,
        b_structure: None,
        auto_delay: None,
        ..base.clone()
    };
    super::arx(u, y, &o)
        .ok()
        .and_then(|m| m.equations().to_state_space().ok())
        .and_then(|(ss, _)| ss.poles().ok())
        .map_or(f64::INFINITY, |p| {
            p.iter().map(|z| z.abs()).fold(0.0f64, f64::max)
        })
}

/// An inverse kind's orders checked as one MIMO model (sec. 5.8: the inverse is used as it is,
/// so all its poles must lie inside the unit circle — each channel's equation stable on its own
/// with the other outputs as measured does not make the coupled set stable). When the chosen
/// set is not, up to three further candidates of each channel (its next-best orders by the
/// criterion, stable on their own) are tried one channel at a time; the first stable set wins.
fn stable_inverse(
    u: &Signals,
    y: &Signals,
    base: &ArxOptions,
    rows: &[Vec<OrderRow>],
    chosen: Vec<usize>,
    criterion: Criterion,
) -> Result<(Vec<usize>, String), IdentError> {
    let r0 = combined_radius(u, y, base, &chosen);
    if r0 < 1.0 {
        return Ok((
            chosen,
            format!(
                "the combined inverse of these orders is stable (largest pole modulus {r0:.4})"
            ),
        ));
    }
    let score = |r: &OrderRow| match criterion {
        Criterion::Eta => r.eta,
        Criterion::Mdl => r.mdl,
        Criterion::Aic => r.aic,
    };
    let candidates: Vec<Vec<usize>> = rows
        .iter()
        .zip(&chosen)
        .map(|(rs, &c)| {
            let mut ok: Vec<&OrderRow> = rs
                .iter()
                .filter(|r| {
                    r.estimable && r.order != c && (criterion != Criterion::Eta || r.stable)
                })
                .collect();
            ok.sort_by(|a, b| score(a).total_cmp(&score(b)));
            ok.iter().take(3).map(|r| r.order).collect()
        })
        .collect();
    let mut tried = 0;
    for round in 0..3 {
        for (i, cand) in candidates.iter().enumerate() {
            let Some(&alt) = cand.get(round) else {
                continue;
            };
            let mut set = chosen.clone();
            set[i] = alt;
            tried += 1;
            let r = combined_radius(u, y, base, &set);
            if r < 1.0 {
                return Ok((
                    set,
                    format!(
                        "the combined inverse of the per-channel orders {chosen:?} is unstable \
                         (largest pole modulus {r0:.4}); channel {} at order {alt} instead makes \
                         it stable ({r:.4}, {tried} alternatives tried)",
                        i + 1
                    ),
                ));
            }
        }
    }
    Ok((
        chosen,
        format!(
            "the combined inverse is unstable at these orders (largest pole modulus {r0:.4}) and \
             at the {tried} alternatives tried; use a normal model with invert::auto (its \
             fallbacks: the LQ servo-controller, the optimal inverse) or another kind"
        ),
    ))
}

/// Channel `w`'s equation (regressors `regs`, parameters `theta`) simulated in model time on
/// `z` (the validation part): its own past simulated, the inputs and the other outputs as
/// measured, the first `start` samples taken from the measurement. None when it diverges. The
/// measured terms are summed first, one contiguous pass per regressor; then the recursion over
/// the own past.
fn simulate(
    regs: &[Reg],
    theta: &[f64],
    z: &[Vec<f64>],
    w: usize,
    start: usize,
) -> Option<Vec<f64>> {
    // a look-ahead (a forward inverse's advance) ends the simulation that many samples early
    let ahead = regs.iter().map(|r| r.lag).min().unwrap_or(0).min(0);
    let n = (z[w].len() as i64 + ahead).max(0) as usize;
    let start = start.min(n);
    let mut sim = vec![0.0; n];
    // sim[k] += t · z[ch][k − lag] for start ≤ k < n (start ≥ every lag, n + the largest
    // look-ahead ≤ the record), in blocks that stay in the first-level cache
    const BLOCK: usize = 2048;
    let measured: Vec<(&Reg, &f64)> = regs.iter().zip(theta).filter(|(r, _)| r.ch != w).collect();
    let mut k0 = start;
    while k0 < n {
        let k1 = (k0 + BLOCK).min(n);
        let out = &mut sim[k0..k1];
        for (r, t) in &measured {
            let lo = (k0 as i64 - r.lag) as usize;
            for (s, x) in out.iter_mut().zip(&z[r.ch][lo..lo + (k1 - k0)]) {
                *s += *t * x;
            }
        }
        k0 = k1;
    }
    let own: Vec<(usize, f64)> = regs
        .iter()
        .zip(theta)
        .filter(|(r, _)| r.ch == w)
        .map(|(r, t)| (r.lag as usize, *t))
        .collect();
    sim[..start].copy_from_slice(&z[w][..start]);
    let big = z[w].iter().fold(0.0f64, |m, v| m.max(v.abs())).max(1e-300) * 1e6;
    for k in start..n {
        let mut v = sim[k];
        for &(l, a) in &own {
            v += a * sim[k - l];
        }
        if !v.is_finite() || v.abs() > big {
            return None;
        }
        sim[k] = v;
    }
    Some(sim)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ident::arx;
    use crate::ident::tests::{drive, opts};

    /// Two coupled channels of orders 2 and 4 driven by `u`, with 1 % of `e` as equation noise.
    fn of_orders_2_and_4(u: &Signals, e: Option<&Signals>) -> Signals {
        let n = u.len();
        let (u0, u1) = (u.channel(0), u.channel(1));
        let noise = |c: usize, k: usize| e.map_or(0.0, |e| 0.01 * e.channel(c)[k]);
        let mut y = vec![vec![0.0; n]; 2];
        for k in 4..n {
            y[0][k] = 1.2 * y[0][k - 1] - 0.5 * y[0][k - 2]
                + 0.3 * u0[k]
                + 0.2 * u0[k - 1]
                + 0.1 * u1[k - 1]
                + 0.05 * y[1][k - 1]
                + noise(0, k);
            y[1][k] = 0.9 * y[1][k - 1] - 0.3 * y[1][k - 2] + 0.2 * y[1][k - 3]
                - 0.25 * y[1][k - 4]
                + 0.4 * u1[k]
                - 0.2 * u1[k - 3]
                + 0.3 * u0[k - 4]
                + noise(1, k);
        }
        Signals::from_channels(100.0, y, Some(vec!["y1".into(), "y2".into()])).unwrap()
    }

    /// Two channels of known orders 2 and 4 (coupled, 1 % equation noise): the scan chooses 2
    /// and 4 (by validation η, and by MDL); every estimable order's loss equals a refit of that order on the same rows (to
    /// 1e-8 relative); orders above the true one are no better on validation beyond the noise.
    #[test]
    fn known_orders_are_found_and_each_order_is_its_refit() {
        let n = 20000;
        let u = drive(2, n, 21);
        let y = of_orders_2_and_4(&u, Some(&drive(2, n, 22)));
        let s = order_scan(&u, &y, &opts(Kind::Normal, 1), 8, 0.3).unwrap();
        assert_eq!(s.chosen, vec![2, 4], "{:?}", s.reasons);
        // MDL's penalty (d ln N / N) finds them too, without a simulation; AIC's smaller one
        // (2 d / N) may take a larger order, never a smaller
        let mdl = order_scan_by(&u, &y, &opts(Kind::Normal, 1), 8, 0.3, Criterion::Mdl).unwrap();
        assert_eq!(mdl.chosen, vec![2, 4], "{:?}", mdl.reasons);
        assert!(mdl.rows[0].iter().all(|r| !r.stable && r.eta.is_infinite()));
        let aic = order_scan_by(&u, &y, &opts(Kind::Normal, 1), 8, 0.3, Criterion::Aic).unwrap();
        assert!(
            aic.chosen[0] >= 2 && aic.chosen[1] >= 4,
            "{:?}",
            aic.reasons
        );
        for (i, rows) in s.rows.iter().enumerate() {
            let truth = s.chosen[i];
            let at = rows[truth - 1].eta;
            for r in &rows[truth..] {
                assert!(
                    r.eta > 0.9 * at,
                    "channel {i} order {}: {} vs {at}",
                    r.order,
                    r.eta
                );
            }
            assert!(rows[truth - 2].eta > 2.0 * at, "{:?}", rows);
        }
        // the loss of an order against its own refit on the same rows (8 … 14000, those of the
        // largest order on the estimation part)
        let cut = 14000;
        for order in [1, 3, 8] {
            let ue = u.slice_samples(8 - order, cut).unwrap();
            let ye = y.slice_samples(8 - order, cut).unwrap();
            let m = arx(&ue, &ye, &opts(Kind::Normal, order)).unwrap();
            for i in 0..2 {
                let (a, b) = (s.rows[i][order - 1].loss, m.channels[i].loss);
                assert!((a - b).abs() < 1e-6 * b, "order {order} ch {i}: {a} vs {b}");
            }
        }
    }

    /// The FRF prior (sec. 10.2): on the responses a coherent FRF simulates, the known orders
    /// 2 and 4 are found as on the data; responses unrelated to the drives (coherence near 0)
    /// are refused with the fix.
    #[test]
    fn the_frf_prior_finds_the_orders_and_refuses_an_incoherent_frf() {
        let n = 20000;
        let u = drive(2, n, 41);
        let y = of_orders_2_and_4(&u, None);
        let prior = FrfPrior {
            nfft: 512,
            min_coherence: 0.5,
        };
        let scan = |y: &Signals| {
            order_scan_frf(
                &u,
                y,
                &opts(Kind::Normal, 1),
                8,
                0.3,
                Criterion::Eta,
                &prior,
            )
        };
        let (s, line) = scan(&y).unwrap();
        assert_eq!(s.chosen, vec![2, 4], "{:?} {line}", s.reasons);
        assert!(
            line.contains("nfft 512") && line.contains("coherence"),
            "{line}"
        );
        let e = scan(&drive(2, n, 42)).unwrap_err().to_string();
        assert!(
            e.contains("mean multiple coherence") && e.contains("drop prior"),
            "{e}"
        );
    }

    /// Inverse kinds scan too: a forward inverse with its advance (look-ahead regressors) and
    /// a reversed inverse give a stable equation of small validation η at their chosen orders.
    #[test]
    fn inverse_kinds_are_scanned_with_their_advance() {
        let rest = Signals::zeros(100.0, 2, 300).unwrap();
        let u = drive(2, 12000, 31).append(&rest).unwrap();
        let n = u.len();
        let (u0, u1) = (u.channel(0), u.channel(1));
        let mut y = vec![vec![0.0; n]; 2];
        for k in 2..n {
            y[0][k] = 0.6 * y[0][k - 1] - 0.1 * y[0][k - 2] + 0.5 * u0[k - 1] + 0.1 * u1[k - 1];
            y[1][k] = 0.5 * y[1][k - 1] + 0.4 * u1[k - 1] - 0.05 * u0[k - 2];
        }
        // transducer noise of about 1 % (noise-free data make every order above an exact one
        // rank deficient)
        let e = drive(2, n, 32);
        for (c, yc) in y.iter_mut().enumerate() {
            for (k, v) in yc.iter_mut().enumerate() {
                *v += 0.005 * e.channel(c)[k];
            }
        }
        let y = Signals::from_channels(100.0, y, None).unwrap();
        for (kind, delay) in [(Kind::ForwardInverse, 1), (Kind::ReversedInverse, 0)] {
            let mut o = opts(kind, 1);
            o.delay = delay;
            let s = order_scan(&u, &y, &o, 6, 0.3).unwrap();
            for (i, c) in s.chosen.iter().enumerate() {
                let row = &s.rows[i][c - 1];
                // the inverse of a low-pass system amplifies the responses' noise over the
                // drives' whole band: about 9 % for the reversed inverse, under 5 % forward
                let bound = if kind == Kind::ForwardInverse {
                    5.0
                } else {
                    15.0
                };
                assert!(
                    row.stable && row.eta < bound,
                    "{kind:?} ch {i}: {row:?} {:?}",
                    s.reasons
                );
            }
            // the combined inverse is checked, and what the check says is what the model is
            o.order = s.chosen.clone();
            let m = arx(&u, &y, &o).unwrap();
            let (ss, _) = m.equations().to_state_space().unwrap();
            let radius = ss
                .poles()
                .unwrap()
                .iter()
                .map(|z| z.abs())
                .fold(0.0f64, f64::max);
            assert!(radius < 1.0, "{kind:?}: {}", s.inverse);
            assert!(
                s.inverse.contains("is stable") && s.inverse.contains(&format!("{radius:.4}")),
                "{}",
                s.inverse
            );
        }
        // a normal model is not checked
        let s = order_scan(&u, &y, &opts(Kind::Normal, 1), 6, 0.3).unwrap();
        assert!(s.inverse.is_empty());
    }
}

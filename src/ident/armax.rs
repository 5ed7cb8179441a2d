//! ARMAX by prediction-error minimisation (thesis sec. 3.6, 3.7.2, 6.2.3): per output channel the
//! structure of the least-squares ARX model plus a noise polynomial `C(q) = 1 + c₁q⁻¹ + … + c_nc q⁻ⁿᶜ`,
//! `A w = B v + Σ c_o w_o + C e`, fitted by Levenberg–Marquardt-damped Gauss–Newton started from
//! the LS (or IV4) estimate; afterwards `C` is discarded (sec. 3.6.5) and the deterministic ARX
//! part kept.
//!
//! The prediction error is `e = (w − φᵀθ)/C` and its gradient `−(1/C)[φ, e(k−1…k−nc)]`. Filtering
//! commutes with lagging, so the Gauss–Newton normal equations are lagged cross-products of the
//! `1/C`-filtered channels and of `e`: the `lagcorr` machinery again, never a regressor matrix.

use super::lagcorr::{LagCorr, Products, Reg};
use super::{regs_of, with_theta, ArxModel, Channel, IdentError, Kind};
use crate::linalg::{solve_spd, Mat};

/// `x / C(q)` with `c = [1, c1, …]`.
fn inverse_filter(x: &[f64], c: &[f64]) -> Vec<f64> {
    let mut y = vec![0.0; x.len()];
    for k in 0..x.len() {
        let mut v = x[k];
        for (l, cl) in c.iter().enumerate().skip(1) {
            if k >= l {
                v -= cl * y[k - l];
            }
        }
        y[k] = v;
    }
    y
}

fn theta_of(ch: &Channel) -> Vec<f64> {
    ch.a[1..]
        .iter()
        .map(|a| -a)
        .chain(ch.b.iter().flatten().copied())
        .chain(ch.c.iter().flatten().copied())
        .collect()
}

/// Deterministic residual `w_i − φᵀθ` over the model-time series `z` (all channels).
fn residual(z: &[Vec<f64>], r: &[Reg], theta: &[f64], target: usize) -> Vec<f64> {
    let n = z[target].len();
    (0..n)
        .map(|k| {
            let mut v = z[target][k];
            for (reg, t) in r.iter().zip(theta) {
                let s = k as i64 - reg.lag;
                if s >= 0 && (s as usize) < n {
                    v -= t * z[reg.ch][s as usize];
                }
            }
            v
        })
        .collect()
}

/// ARMAX refinement of `start` (an LS or IV4 model), with a noise polynomial of the channel's
/// order `na` on every output.
pub fn armax(start: &ArxModel) -> Result<ArxModel, IdentError> {
    let (u, y) = (&start.estimation.0, &start.estimation.1);
    let rev = start.kind == Kind::ReversedInverse;
    let (p, q) = (u.channels(), y.channels());
    let mut z = super::in_model_time(u, rev);
    z.extend(super::in_model_time(y, rev));
    let n = u.len();
    let (w_first, v_first) = match start.kind {
        Kind::Normal => (p, 0),
        _ => (0, p),
    };
    let w = |i: usize| w_first + i;
    let v = |j: usize| v_first + j;
    let mut model = start.clone();
    for i in 0..start.n_outputs() {
        let nc = start.order[i];
        let r = regs_of(start, i, &w, &v);
        let lags = r.iter().map(|x| x.lag);
        let max_lag = lags.clone().max().unwrap_or(0).max(nc as i64).max(0);
        let min_lag = lags.min().unwrap_or(0).min(0);
        let (k0, k1) = (max_lag, n as i64 + min_lag);
        let span = (max_lag - min_lag) as usize;
        let d = r.len();
        let mut theta = theta_of(&start.channels[i]);
        let mut c = vec![1.0];
        c.extend(std::iter::repeat_n(0.0, nc));
        let loss_of = |theta: &[f64], c: &[f64]| -> (Vec<f64>, f64) {
            let e = inverse_filter(&residual(&z, &r, theta, w(i)), c);
            let v = e[k0 as usize..k1 as usize]
                .iter()
                .map(|x| x * x)
                .sum::<f64>()
                / (k1 - k0) as f64;
            (e, v)
        };
        let (mut e, mut vloss) = loss_of(&theta, &c);
        let mut lambda = 1e-3;
        for _ in 0..50 {
            // gradient channels: every series filtered by 1/C, and the filtered e
            let filt: Vec<f64> = z.iter().flat_map(|x| inverse_filter(x, &c)).collect();
            let ef = inverse_filter(&e, &c);
            let lc = LagCorr::new(&[&filt, &ef, &e], n, span);
            let (e_f, e_raw) = (p + q, p + q + 1);
            let mut psi: Vec<Reg> = r.clone();
            psi.extend((1..=nc).map(|l| Reg {
                ch: e_f,
                lag: l as i64,
            }));
            let dd = psi.len();
            let g = lc.gram(&psi, k0, k1, false);
            let grad: Vec<f64> = psi
                .iter()
                .map(|x| lc.sum(*x, Reg { ch: e_raw, lag: 0 }, k0, k1, false))
                .collect();
            let mut improved = false;
            for _ in 0..12 {
                let mut gd = g.clone();
                for k in 0..dd {
                    gd.set(k, k, g.get(k, k) * (1.0 + lambda));
                }
                let rhs = Mat::from_rows(&grad.iter().map(|x| vec![*x]).collect::<Vec<_>>())
                    .map_err(IdentError::from)?;
                let Some(step) = solve_spd(&gd, &rhs) else {
                    lambda *= 10.0;
                    continue;
                };
                let nt: Vec<f64> = (0..d).map(|k| theta[k] + step.get(k, 0)).collect();
                let mut nc_poly = c.clone();
                for (l, cl) in nc_poly.iter_mut().enumerate().skip(1) {
                    *cl += step.get(d + l - 1, 0);
                }
                // keep C minimum phase (stable 1/C) by refusing steps that blow the filter up
                let (ne, nv) = loss_of(&nt, &nc_poly);
                if nv.is_finite() && nv < vloss {
                    let gain = (vloss - nv) / vloss;
                    theta = nt;
                    c = nc_poly;
                    e = ne;
                    vloss = nv;
                    lambda = (lambda / 10.0).max(1e-9);
                    improved = gain > 1e-10;
                    break;
                }
                lambda *= 10.0;
            }
            if !improved {
                break;
            }
        }
        // C is discarded: the deterministic part is the model (sec. 3.6.5)
        let mut ch = with_theta(&start.channels[i], &theta);
        ch.loss = vloss;
        model.channels[i] = ch;
    }
    model.fit_cache = std::sync::OnceLock::new();
    Ok(model)
}

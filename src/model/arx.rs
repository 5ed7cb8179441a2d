//! Sets of per-channel MISO difference equations (thesis eq. 4.3–4.4, 5.6–5.7) — the form
//! identification produces and the ARX-level inversions of sec. 5.4 rewrite — their structured
//! simulation, and their combination into one MIMO state-space model (App. B and App. C).
//!
//! Equation i of a set, for model output w_i (a response for a normal set, a drive for an inverse
//! one):
//!
//! `w_i(k) + Σ_l a_l w_i(k−l) = Σ_j Σ_l b_{j,l} v_j(k−l) + Σ_{o≠i} Σ_l c_{o,l} w_o(k−l)`
//!
//! where each b and c polynomial carries its own first lag. b lags may be negative (an advance: a
//! forward-inverse model reads y(k+d)); c lags start at 0 (zero-lag cross terms, App. C) or later.

use super::kernel::{Diverged, Feed, Structured};
use super::{check_input, diverged_at, Kind, ModelError, StateSpace};
use crate::linalg::Mat;
use crate::signal::Signals;

/// A polynomial in the delay operator with a first lag: `coef[l]` multiplies lag `first + l`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Lagged {
    /// Lag of `coef[0]`.
    pub first: i64,
    /// The coefficients.
    pub coef: Vec<f64>,
}

impl Lagged {
    /// From `(lag, value)` pairs (summed where a lag repeats), spanning the smallest to the largest
    /// lag given.
    pub fn from_pairs(pairs: &[(i64, f64)]) -> Lagged {
        let Some(lo) = pairs.iter().map(|p| p.0).min() else {
            return Lagged::default();
        };
        let hi = pairs.iter().map(|p| p.0).max().unwrap_or(lo);
        let mut coef = vec![0.0; (hi - lo + 1) as usize];
        for &(l, v) in pairs {
            coef[(l - lo) as usize] += v;
        }
        Lagged { first: lo, coef }
    }
    /// `(lag, value)` of every coefficient.
    pub fn pairs(&self) -> impl Iterator<Item = (i64, f64)> + '_ {
        self.coef
            .iter()
            .enumerate()
            .map(move |(l, v)| (self.first + l as i64, *v))
    }
    /// The coefficient at `lag` (0 outside the span).
    pub fn at(&self, lag: i64) -> f64 {
        let i = lag - self.first;
        if i < 0 {
            0.0
        } else {
            self.coef.get(i as usize).copied().unwrap_or(0.0)
        }
    }
    /// Lags of the first and last non-zero coefficients; `None` when all are zero.
    pub fn span(&self) -> Option<(i64, i64)> {
        let lo = self.coef.iter().position(|v| *v != 0.0)?;
        let hi = self.coef.iter().rposition(|v| *v != 0.0)?;
        Some((self.first + lo as i64, self.first + hi as i64))
    }
}

/// The difference equation of one model output.
#[derive(Debug, Clone, PartialEq)]
pub struct Equation {
    /// `[1, a_1, …, a_na]`.
    pub a: Vec<f64>,
    /// Per model input.
    pub b: Vec<Lagged>,
    /// Per model output (the channel's own entry is empty).
    pub c: Vec<Lagged>,
}

/// A MIMO set of difference equations.
#[derive(Debug, Clone, PartialEq)]
pub struct ArxSet {
    /// The kind.
    pub kind: Kind,
    /// Sampling frequency, Hz.
    pub fs: f64,
    /// Names of the model inputs v.
    pub inputs: Vec<String>,
    /// Names of the model outputs w.
    pub outputs: Vec<String>,
    /// One equation per model output.
    pub eqs: Vec<Equation>,
}

/// Which appendix a state-space combination followed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Appendix {
    /// App. B: observable canonical form (no zero-lag cross-output terms).
    B,
    /// App. C: matrix-fraction form through A0⁻¹ (zero-lag cross-output terms present).
    C,
}

impl Appendix {
    /// A readable name.
    pub fn describe(self) -> &'static str {
        match self {
            Appendix::B => "appendix B (observable canonical form)",
            Appendix::C => "appendix C (matrix fraction through A0⁻¹, zero-lag cross terms)",
        }
    }
}

impl ArxSet {
    /// Checks that the equations fit the names: one per output, a b polynomial per input, a c
    /// polynomial per output with non-negative lags, a normalised `a`.
    pub fn validate(&self) -> Result<(), ModelError> {
        let (ni, no) = (self.inputs.len(), self.outputs.len());
        if self.eqs.len() != no {
            return Err(ModelError::Shape(format!(
                "{} equations for {no} outputs",
                self.eqs.len()
            )));
        }
        for (i, e) in self.eqs.iter().enumerate() {
            let name = &self.outputs[i];
            if e.a.first() != Some(&1.0) {
                return Err(ModelError::Shape(format!(
                    "equation of `{name}`: the a polynomial must start with 1"
                )));
            }
            if e.b.len() != ni || e.c.len() != no {
                return Err(ModelError::Shape(format!(
                    "equation of `{name}`: {} b polynomials for {ni} inputs, {} c polynomials for \
                     {no} outputs",
                    e.b.len(),
                    e.c.len()
                )));
            }
            if !e.c[i].coef.is_empty() {
                return Err(ModelError::Shape(format!(
                    "equation of `{name}`: its own output enters through a, not c"
                )));
            }
            if let Some(o) = e.c.iter().position(|c| !c.coef.is_empty() && c.first < 0) {
                return Err(ModelError::Shape(format!(
                    "equation of `{name}`: output `{}` enters at a negative lag",
                    self.outputs[o]
                )));
            }
            let all =
                e.a.iter()
                    .chain(e.b.iter().chain(&e.c).flat_map(|p| &p.coef));
            if all.clone().any(|v| !v.is_finite()) {
                return Err(ModelError::Shape(format!(
                    "equation of `{name}` has a coefficient that is not finite"
                )));
            }
        }
        Ok(())
    }

    /// The largest advance d of the inputs (b terms at lag −d), 0 for a causal set.
    pub fn advance(&self) -> i64 {
        self.eqs
            .iter()
            .flat_map(|e| e.b.iter().filter(|b| !b.coef.is_empty()).map(|b| b.first))
            .min()
            .map_or(0, |m| (-m).max(0))
    }

    /// The largest lag through which the outputs feed back (own a and c terms).
    fn output_lags(&self) -> usize {
        self.eqs
            .iter()
            .map(|e| {
                let c = e.c.iter().filter_map(|c| c.span()).map(|s| s.1).max();
                (e.a.len() - 1).max(c.unwrap_or(0).max(0) as usize)
            })
            .max()
            .unwrap_or(0)
    }

    /// The equations packed for the structured simulation kernel (inputs read at lag
    /// `advance + lag ≥ 0`).
    pub fn kernel(&self) -> Result<Structured, ModelError> {
        let (nw, nv) = (self.outputs.len(), self.inputs.len());
        let adv = self.advance();
        let lw = self.output_lags();
        let lv = self
            .eqs
            .iter()
            .flat_map(|e| e.b.iter().filter_map(|b| b.span()).map(|s| s.1 + adv))
            .max()
            .unwrap_or(0)
            .max(0) as usize;
        // windows padded (with zero coefficients on older lags) to whole vectors of 4 where a
        // few extra lags do it (for the outputs: lags 2…lw, the lag-1 terms being summed apart)
        let lw = if lw == 0 {
            0
        } else {
            (lw..lw + 4).find(|l| ((l - 1) * nw) % 4 == 0).unwrap_or(lw)
        };
        let lv = (lv..lv + 4).find(|l| ((l + 1) * nv) % 4 == 0).unwrap_or(lv);
        let (rw, rv) = (lw * nw, (lv + 1) * nv);
        let mut cw = vec![0.0; nw * rw];
        let mut cv = vec![0.0; nw * rv];
        for (i, e) in self.eqs.iter().enumerate() {
            for (l, a) in e.a.iter().enumerate().skip(1) {
                cw[i * rw + (lw - l) * nw + i] = -a;
            }
            for (o, c) in e.c.iter().enumerate() {
                for (l, v) in c.pairs() {
                    if l >= 1 && v != 0.0 {
                        cw[i * rw + (lw - l as usize) * nw + o] += v;
                    }
                }
            }
            for (j, b) in e.b.iter().enumerate() {
                for (lag, v) in b.pairs() {
                    let s = lag + adv;
                    if v != 0.0 && (0..=lv as i64).contains(&s) {
                        cv[i * rv + (lv - s as usize) * nv + j] += v;
                    }
                }
            }
        }
        let minv = match self.a0() {
            Some(a0) => Some(
                a0.inverse(1e-13)?
                    .ok_or_else(|| {
                        ModelError::Shape(
                            "the zero-lag cross terms make I − C0 singular: the outputs cannot \
                             be solved for at each step"
                                .into(),
                        )
                    })?
                    .as_slice()
                    .to_vec(),
            ),
            None => None,
        };
        Ok(Structured {
            nw,
            nv,
            lw,
            lv,
            cw,
            cv,
            minv,
        })
    }

    /// The zero-lag coupling `A0 = I − C0` (C0: the lag-0 c terms), or `None` when there are none.
    fn a0(&self) -> Option<Mat> {
        let no = self.outputs.len();
        let mut a0 = Mat::identity(no);
        let mut any = false;
        for (i, e) in self.eqs.iter().enumerate() {
            for (o, c) in e.c.iter().enumerate() {
                let v = c.at(0);
                if v != 0.0 && o != i {
                    a0.set(i, o, -v);
                    any = true;
                }
            }
        }
        any.then_some(a0)
    }

    /// The model's outputs for the inputs `v` (natural time), simulated in the structured form:
    /// per step and output, one dot product over the window of past outputs and one over the
    /// window of inputs (`kernel::Structured`). With `start`, the first samples (in model time) of every output are taken
    /// from it, as a fit on estimation data does.
    pub fn simulate(&self, v: &Signals, start: Option<&Signals>) -> Result<Signals, ModelError> {
        check_input(v, self.inputs.len(), self.fs)?;
        let n = v.len();
        let nw = self.outputs.len();
        if let Some(s) = start {
            if s.channels() != nw || s.len() != n {
                return Err(ModelError::Shape(format!(
                    "the start signals are {}×{} but the outputs are {nw}×{n}",
                    s.channels(),
                    s.len()
                )));
            }
        }
        let channels: Vec<&[f64]> = v.iter_channels().collect();
        let first: Option<Vec<&[f64]>> = start.map(|s| s.iter_channels().collect());
        let w = self.simulate_channels(&channels, n, first.as_deref())?;
        Ok(Signals::from_channel_major(
            self.fs,
            self.outputs.clone(),
            vec![String::new(); nw],
            w,
        )?)
    }

    /// `simulate` of input channels as they lie (`v`: one slice of `n` samples per model input,
    /// natural time; `start`: one per output), the outputs channel-major: any part of a record
    /// is simulated without copying it out (the order scan's validation part). The caller
    /// checks the channel counts.
    pub fn simulate_channels(
        &self,
        v: &[&[f64]],
        n: usize,
        start: Option<&[&[f64]]>,
    ) -> Result<Vec<f64>, ModelError> {
        let rev = self.kind.is_reversed();
        let nw = self.outputs.len();
        // with an advance d (b terms at negative lags) the recursion starts at step −d, so that
        // the first d input samples are used
        let adv = self.advance() as usize;
        let kern = self.kernel()?;
        let mut first = Vec::new();
        if let Some(s) = start {
            let start_len = self.output_lags().min(n);
            first = vec![0.0; start_len * nw];
            for (i, x) in s.iter().enumerate().take(nw) {
                for k in 0..start_len {
                    first[k * nw + i] = if rev { x[n - 1 - k] } else { x[k] };
                }
            }
        }
        let feed = Feed {
            channels: v,
            len: n,
            reversed: rev,
            shift: adv as i64,
        };
        kern.run(&feed, adv, &first)
            .map_err(|Diverged(k)| diverged_at(&self.outputs, k, n, rev))
    }

    /// The set combined into one MIMO state-space model of the same kind (App. B when there are no
    /// zero-lag cross-output terms, App. C otherwise), with per-channel state counts.
    ///
    /// Channel i has ν_i states, ν_i its largest lag (after shifting the inputs by the set's
    /// largest advance d, which becomes the model's input shift). With M_{i,l,q} the coefficient
    /// of w_q at lag l in equation i (−a_l on q = i, c terms elsewhere), B_{i,l} its b terms and
    /// A0 = I − C0 (eq. C.4–C.5), the states follow B.14–B.16:
    /// `s_{i,l}(k+1) = s_{i,l+1}(k) + B_{i,l} v(k) + Σ_q M_{i,l,q} w_q(k)` with
    /// `w(k) = A0⁻¹ (s_1(k) + B_0 v(k))` (eq. B.17 / C.14), so that
    /// `Φ = shift + M·A0⁻¹·S`, `Γ = Λ + Ψ Ω` (eq. B.29, Ω = A0⁻¹B0), `C = A0⁻¹ S`, `D = A0⁻¹ B0`.
    /// With A0 = I this is exactly B.28–B.33; with equal orders it is C.19–C.20 up to a
    /// permutation of the states.
    pub fn to_state_space(&self) -> Result<(StateSpace, Appendix), ModelError> {
        self.validate()?;
        let (ni, no) = (self.inputs.len(), self.outputs.len());
        let adv = self.advance();
        // per channel: the largest lag
        let nu: Vec<usize> = self
            .eqs
            .iter()
            .map(|e| {
                let mut l = e.a.len() as i64 - 1;
                for c in &e.c {
                    if let Some((_, hi)) = c.span() {
                        l = l.max(hi);
                    }
                }
                for b in &e.b {
                    if let Some((_, hi)) = b.span() {
                        l = l.max(hi + adv);
                    }
                }
                l.max(0) as usize
            })
            .collect();
        let off: Vec<usize> = nu
            .iter()
            .scan(0, |acc, &v| {
                let o = *acc;
                *acc += v;
                Some(o)
            })
            .collect();
        let n: usize = nu.iter().sum();
        let (a0inv, appendix) = match self.a0() {
            Some(a0) => (
                a0.inverse(1e-13)?.ok_or_else(|| {
                    ModelError::Shape(
                        "appendix C needs A0 = I − C0 invertible, but the zero-lag cross terms \
                         make it singular"
                            .into(),
                    )
                })?,
                Appendix::C,
            ),
            None => (Mat::identity(no), Appendix::B),
        };
        let mut b0 = Mat::zeros(no, ni);
        for (i, e) in self.eqs.iter().enumerate() {
            for (j, b) in e.b.iter().enumerate() {
                b0.set(i, j, b.at(-adv));
            }
        }
        let omega = a0inv.mul(&b0)?; // w(k) = A0⁻¹ s_1 + Ω v(k)
        let mut phi = Mat::zeros(n, n);
        let mut gamma = Mat::zeros(n, ni);
        let mut c = Mat::zeros(no, n);
        for (i, e) in self.eqs.iter().enumerate() {
            for l in 1..=nu[i] {
                let row = off[i] + l - 1;
                if l < nu[i] {
                    phi.set(row, row + 1, 1.0);
                }
                // M_{i,l,q}
                let mq: Vec<f64> = (0..no)
                    .map(|q| {
                        if q == i {
                            -e.a.get(l).copied().unwrap_or(0.0)
                        } else {
                            e.c[q].at(l as i64)
                        }
                    })
                    .collect();
                for (o, &nuo) in nu.iter().enumerate() {
                    if nuo == 0 {
                        continue;
                    }
                    let v: f64 = (0..no).map(|q| mq[q] * a0inv.get(q, o)).sum();
                    phi.set(row, off[o], phi.get(row, off[o]) + v);
                }
                for j in 0..ni {
                    let lam = e.b[j].at(l as i64 - adv);
                    let psi: f64 = (0..no).map(|q| mq[q] * omega.get(q, j)).sum();
                    gamma.set(row, j, lam + psi);
                }
            }
        }
        for q in 0..no {
            for (o, &nuo) in nu.iter().enumerate() {
                if nuo > 0 {
                    c.set(q, off[o], a0inv.get(q, o));
                }
            }
        }
        let ss = StateSpace::new(phi, gamma, c, omega, self.fs)?
            .with_kind(self.kind, adv)
            .with_names(self.inputs.clone(), self.outputs.clone())?;
        Ok((ss, appendix))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lag(first: i64, coef: &[f64]) -> Lagged {
        Lagged {
            first,
            coef: coef.to_vec(),
        }
    }

    /// The 3 × 3 example of App. B (orders 3, 2, 3 with a lag-4 b term on channel 3), with
    /// arbitrary stable-ish numbers, and a variant with zero-lag cross terms (App. C).
    fn appendix_b_example(zero_lag: bool) -> ArxSet {
        let c0 = if zero_lag { 0.15 } else { 0.0 };
        let e1 = Equation {
            a: vec![1.0, -0.9, 0.3, -0.05],
            b: vec![
                lag(0, &[0.2, 0.1, -0.05, 0.02]),
                lag(0, &[0.1, -0.2, 0.05, 0.01]),
                lag(0, &[-0.1, 0.05, 0.02, 0.03]),
            ],
            c: vec![
                Lagged::default(),
                lag(0, &[c0, 0.1, -0.05, 0.02]),
                lag(0, &[0.0, -0.04, 0.03, 0.01]),
            ],
        };
        let e2 = Equation {
            a: vec![1.0, -0.5, 0.2],
            b: vec![
                lag(0, &[0.3, 0.1, -0.1]),
                lag(0, &[0.05, 0.2, 0.1]),
                lag(0, &[-0.2, 0.1, 0.05]),
            ],
            c: vec![
                lag(0, &[-c0, 0.05, 0.02]),
                Lagged::default(),
                lag(1, &[0.03, -0.02]),
            ],
        };
        let e3 = Equation {
            a: vec![1.0, -0.7, 0.25, -0.1],
            b: vec![
                lag(0, &[0.1, 0.2, -0.1, 0.05, 0.02]),
                lag(0, &[0.2, -0.1, 0.05, 0.02, -0.01]),
                lag(0, &[0.1, 0.1, 0.05, 0.02]),
            ],
            c: vec![
                lag(1, &[0.05, -0.03]),
                lag(1, &[0.02, 0.01]),
                Lagged::default(),
            ],
        };
        ArxSet {
            kind: Kind::Normal,
            fs: 100.0,
            inputs: vec!["u1".into(), "u2".into(), "u3".into()],
            outputs: vec!["y1".into(), "y2".into(), "y3".into()],
            eqs: vec![e1, e2, e3],
        }
    }

    fn input(channels: usize, n: usize, seed: u64) -> Signals {
        let mut s = seed;
        let data: Vec<Vec<f64>> = (0..channels)
            .map(|_| {
                (0..n)
                    .map(|_| {
                        s = s
                            .wrapping_mul(6364136223846793005)
                            .wrapping_add(1442695040888963407);
                        (s >> 11) as f64 / (1u64 << 53) as f64 - 0.5
                    })
                    .collect()
            })
            .collect();
        Signals::from_channels(100.0, data, None).unwrap()
    }

    fn max_diff(a: &Signals, b: &Signals) -> f64 {
        (0..a.channels())
            .flat_map(|c| {
                a.channel(c)
                    .iter()
                    .zip(b.channel(c))
                    .map(|(x, y)| (x - y).abs())
            })
            .fold(0.0, f64::max)
    }

    #[test]
    fn appendix_b_reproduces_the_difference_equations() {
        let set = appendix_b_example(false);
        let (ss, app) = set.to_state_space().unwrap();
        assert_eq!(app, Appendix::B);
        // ν = {3, 2, 4} as in eq. 4.22 / B.28: nine states
        assert_eq!(ss.states(), 9);
        // the structure of B.28: ones on the super-diagonal inside each channel block, −a in the
        // first column of the block, c terms in the other blocks' first columns
        assert_eq!(ss.phi().get(0, 1), 1.0);
        assert_eq!(ss.phi().get(0, 0), 0.9);
        assert_eq!(ss.phi().get(1, 3), -0.05); // c_{12} of y2 at lag 2 in channel 1
        assert_eq!(ss.phi().get(8, 5), 0.0); // lag-4 row of channel 3 only has b terms
        assert_eq!(ss.c().get(1, 3), 1.0);
        let u = input(3, 400, 7);
        let a = set.simulate(&u, None).unwrap();
        let b = ss.simulate(&u).unwrap();
        assert!(max_diff(&a, &b) < 1e-12, "{}", max_diff(&a, &b));
    }

    #[test]
    fn appendix_c_reproduces_the_difference_equations_with_zero_lag_cross_terms() {
        let set = appendix_b_example(true);
        let (ss, app) = set.to_state_space().unwrap();
        assert_eq!(app, Appendix::C);
        let u = input(3, 400, 8);
        let a = set.simulate(&u, None).unwrap();
        let b = ss.simulate(&u).unwrap();
        assert!(max_diff(&a, &b) < 1e-12, "{}", max_diff(&a, &b));
    }

    #[test]
    fn siso_arx_gives_the_companion_form_of_eq_4_17() {
        // thesis sec. 7.2: A = [1, −0.5, 0.2], B = [0.2, −0.1, 0.4]
        let set = ArxSet {
            kind: Kind::Normal,
            fs: 1.0,
            inputs: vec!["u".into()],
            outputs: vec!["y".into()],
            eqs: vec![Equation {
                a: vec![1.0, -0.5, 0.2],
                b: vec![lag(0, &[0.2, -0.1, 0.4])],
                c: vec![Lagged::default()],
            }],
        };
        let (ss, _) = set.to_state_space().unwrap();
        assert_eq!(ss.phi().to_rows(), vec![vec![0.5, 1.0], vec![-0.2, 0.0]]);
        let g = ss.gamma().to_rows();
        assert!((g[0][0] - (-0.1 + 0.5 * 0.2)).abs() < 1e-15);
        assert!((g[1][0] - (0.4 - 0.2 * 0.2)).abs() < 1e-15);
        assert_eq!(ss.d().get(0, 0), 0.2);
    }

    #[test]
    fn advances_and_reversal_survive_the_conversion() {
        // a reversed-time model reading its input one step ahead
        let set = ArxSet {
            kind: Kind::ReversedInverse,
            fs: 100.0,
            inputs: vec!["y1".into(), "y2".into()],
            outputs: vec!["u1".into(), "u2".into()],
            eqs: vec![
                Equation {
                    a: vec![1.0, -0.3],
                    b: vec![lag(-1, &[0.5, 0.2, 0.1]), lag(0, &[0.1, -0.1])],
                    c: vec![Lagged::default(), lag(0, &[0.2, 0.1])],
                },
                Equation {
                    a: vec![1.0, 0.2, 0.1],
                    b: vec![lag(0, &[0.3]), lag(-1, &[0.4, 0.1])],
                    c: vec![lag(1, &[-0.1]), Lagged::default()],
                },
            ],
        };
        let (ss, app) = set.to_state_space().unwrap();
        assert_eq!(
            (app, ss.shift(), ss.kind()),
            (Appendix::C, 1, Kind::ReversedInverse)
        );
        let v = input(2, 300, 9);
        let a = set.simulate(&v, None).unwrap();
        let b = ss.simulate(&v).unwrap();
        assert!(max_diff(&a, &b) < 1e-12, "{}", max_diff(&a, &b));
    }
}

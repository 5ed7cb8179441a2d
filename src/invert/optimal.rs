//! Optimisation-based drives (beyond the thesis): the drive over the whole record that minimises
//!
//!   J(u) = ‖W (y_d − G u)‖² + λ‖u‖² + μ‖Δu‖²,   lo ≤ u ≤ hi (optional),
//!
//! with G the identified normal model run over the record from rest, W per-response weights and Δ
//! the first difference. It needs no stable inverse: non-minimum-phase models, D ≠ 0 and more
//! responses than drives (the least-squares "global simulation") are all solved the same way.
//! Matrix-free: G·v is a forward simulation and Gᵀ·e the adjoint — the transposed system run
//! backwards in time (the thesis' reversal idea, used for the gradient) — so memory is O(N).
//! Unbounded: conjugate gradients on the normal equations (Gᵀ W² G + λI + μΔᵀΔ) u = Gᵀ W² y_d.
//! Bounded: spectral projected gradient (Barzilai–Borwein steps, projection on the box) from the
//! clipped CG solution, stopped on the projected-gradient norm (the KKT conditions).
//! In `iterate` the same solve of the response error gives the correction of norm-optimal
//! iterative learning control: Δu = argmin ‖e_k − G Δu‖²_W + λ‖Δu‖² + μ‖ΔΔu‖², for which
//! ‖e_{k+1}‖_W ≤ ‖e_k‖_W on a rig equal to the model whenever λ > 0 or μ > 0 (the error map
//! I − G (GᵀW²G + R)⁻¹ GᵀW² has W-norm below one).

// The small dense products are written index by index: row i of Φ, column j of Γ.
#![allow(clippy::needless_range_loop)]

use super::InvertError;
use crate::model::StateSpace;
use crate::signal::Signals;

/// Options of the optimal inversion.
#[derive(Debug, Clone, PartialEq)]
pub struct OptimalOptions {
    /// λ relative to the largest eigenvalue of GᵀW²G (drive effort).
    pub lambda: f64,
    /// μ relative to the same (drive smoothness, on the first difference).
    pub mu: f64,
    /// W per response channel (one value: all); empty: 1 / RMS of each channel of the signal
    /// being inverted, so that every response counts alike whatever its unit.
    pub weights: Vec<f64>,
    /// Drive bounds (lo, hi) per drive (one pair: all); none when empty.
    pub bounds: Vec<(f64, f64)>,
    /// Relative residual (unbounded) or projected-gradient norm (bounded) to stop at.
    pub tol: f64,
    /// Most CG (or projected-gradient) iterations.
    pub max_cg: usize,
}

impl Default for OptimalOptions {
    fn default() -> Self {
        OptimalOptions {
            lambda: 1e-6,
            mu: 0.0,
            weights: Vec::new(),
            bounds: Vec::new(),
            tol: 1e-6,
            max_cg: 1000,
        }
    }
}

/// The optimal inverse of a normal model.
#[derive(Debug, Clone)]
pub struct OptimalInverse {
    phi: Vec<f64>,
    gamma: Vec<f64>,
    c: Vec<f64>,
    d: Vec<f64>,
    n: usize,
    m: usize,
    p: usize,
    fs: f64,
    drives: Vec<String>,
    responses: Vec<String>,
    /// The options.
    pub options: OptimalOptions,
    w2: Vec<f64>,
    /// λ and μ in absolute terms (after scaling by the largest eigenvalue of GᵀW²G).
    pub scale: f64,
}

/// What one solve did.
#[derive(Debug, Clone, PartialEq)]
pub struct Solve {
    /// Iterations used.
    pub iterations: usize,
    /// Relative residual (unbounded) or relative projected-gradient norm (bounded).
    pub residual: f64,
}

fn flat(m: &crate::linalg::Mat) -> Vec<f64> {
    let mut v = Vec::with_capacity(m.rows() * m.cols());
    for i in 0..m.rows() {
        for j in 0..m.cols() {
            v.push(m.get(i, j));
        }
    }
    v
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

impl OptimalInverse {
    /// Prepares the inversion of the stable normal model `model` over records at its fs.
    pub fn new(model: &StateSpace, o: &OptimalOptions) -> Result<OptimalInverse, InvertError> {
        if model.kind().is_inverse() {
            return Err(InvertError(
                "the optimal inversion needs a normal model (responses from drives), not an \
                 inverse model"
                    .into(),
            ));
        }
        if !model.is_stable()? {
            return Err(InvertError(
                "the optimal inversion simulates the model over the record; an unstable normal \
                 model cannot be simulated — identify a stable one"
                    .into(),
            ));
        }
        let (m, p) = (model.inputs(), model.outputs());
        let check = |what: &str, v: f64| -> Result<(), InvertError> {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(InvertError(format!(
                    "{what} {v} must be finite and not negative"
                )))
            }
        };
        check("lambda", o.lambda)?;
        check("mu", o.mu)?;
        if !(o.tol > 0.0 && o.tol < 1.0) || o.max_cg == 0 {
            return Err(InvertError(format!(
                "tol {} must lie in (0, 1) and max_cg {} be positive",
                o.tol, o.max_cg
            )));
        }
        let w: Vec<f64> = match o.weights.len() {
            0 => vec![1.0; p],
            1 => vec![o.weights[0]; p],
            k if k == p => o.weights.clone(),
            k => {
                return Err(InvertError(format!(
                    "{k} weights for {p} responses; give one, or one per response"
                )))
            }
        };
        if w.iter().any(|v| !(v.is_finite() && *v >= 0.0)) || w.iter().all(|v| *v == 0.0) {
            return Err(InvertError(
                "response weights must be finite, not negative, and not all zero".into(),
            ));
        }
        match o.bounds.len() {
            0 | 1 => {}
            k if k == m => {}
            k => {
                return Err(InvertError(format!(
                    "{k} bounds for {m} drives; give one [lo, hi], or one per drive"
                )))
            }
        }
        if o.bounds
            .iter()
            .any(|(lo, hi)| lo.is_nan() || hi.is_nan() || lo > hi)
        {
            return Err(InvertError(format!(
                "every bound needs lo ≤ hi: {:?}",
                o.bounds
            )));
        }
        let mut inv = OptimalInverse {
            phi: flat(model.phi()),
            gamma: flat(model.gamma()),
            c: flat(model.c()),
            d: flat(model.d()),
            n: model.states(),
            m,
            p,
            fs: model.fs(),
            drives: model.input_names().to_vec(),
            responses: model.output_names().to_vec(),
            options: o.clone(),
            w2: w.iter().map(|v| v * v).collect(),
            scale: 1.0,
        };
        inv.scale = inv.largest_eigenvalue(&inv.w2, 256);
        Ok(inv)
    }

    /// Names of the drives it produces.
    pub fn drives(&self) -> &[String] {
        &self.drives
    }
    /// Names of the responses it reads.
    pub fn responses(&self) -> &[String] {
        &self.responses
    }

    /// y = G u over `len` samples (channel-major), from rest.
    pub fn forward(&self, u: &[f64], len: usize) -> Vec<f64> {
        let (n, m, p) = (self.n, self.m, self.p);
        let mut x = vec![0.0; n];
        let mut xn = vec![0.0; n];
        let mut y = vec![0.0; p * len];
        let mut ut = vec![0.0; m];
        for t in 0..len {
            for (j, v) in ut.iter_mut().enumerate() {
                *v = u[j * len + t];
            }
            for i in 0..p {
                let mut s = dot(&self.c[i * n..(i + 1) * n], &x);
                s += dot(&self.d[i * m..(i + 1) * m], &ut);
                y[i * len + t] = s;
            }
            for i in 0..n {
                xn[i] = dot(&self.phi[i * n..(i + 1) * n], &x)
                    + dot(&self.gamma[i * m..(i + 1) * m], &ut);
            }
            std::mem::swap(&mut x, &mut xn);
        }
        y
    }

    /// Gᵀ e: the adjoint, the transposed system run backwards in time (λ_k = Φᵀλ_{k+1} + Cᵀe_k,
    /// (Gᵀe)_k = Dᵀe_k + Γᵀλ_{k+1}).
    pub fn adjoint(&self, e: &[f64], len: usize) -> Vec<f64> {
        let (n, m, p) = (self.n, self.m, self.p);
        let mut lam = vec![0.0; n];
        let mut ln = vec![0.0; n];
        let mut out = vec![0.0; m * len];
        let mut et = vec![0.0; p];
        for t in (0..len).rev() {
            for (i, v) in et.iter_mut().enumerate() {
                *v = e[i * len + t];
            }
            for j in 0..m {
                let mut s = 0.0;
                for i in 0..p {
                    s += self.d[i * m + j] * et[i];
                }
                for i in 0..n {
                    s += self.gamma[i * m + j] * lam[i];
                }
                out[j * len + t] = s;
            }
            for k in 0..n {
                let mut s = 0.0;
                for i in 0..n {
                    s += self.phi[i * n + k] * lam[i];
                }
                for i in 0..p {
                    s += self.c[i * n + k] * et[i];
                }
                ln[k] = s;
            }
            std::mem::swap(&mut lam, &mut ln);
        }
        out
    }

    /// Gᵀ W² G v.
    fn gram(&self, w2: &[f64], v: &[f64], len: usize) -> Vec<f64> {
        let mut y = self.forward(v, len);
        for (i, w) in w2.iter().enumerate() {
            y[i * len..(i + 1) * len].iter_mut().for_each(|x| *x *= w);
        }
        self.adjoint(&y, len)
    }

    /// (Gᵀ W² G + λI + μΔᵀΔ) v, λ and μ scaled by `scale`.
    fn apply_a(&self, w2: &[f64], scale: f64, v: &[f64], len: usize) -> Vec<f64> {
        let mut a = self.gram(w2, v, len);
        let (lam, mu) = (self.options.lambda * scale, self.options.mu * scale);
        for j in 0..self.m {
            let (vj, aj) = (&v[j * len..(j + 1) * len], &mut a[j * len..(j + 1) * len]);
            for t in 0..len {
                let mut s = lam * vj[t];
                if mu > 0.0 {
                    // (ΔᵀΔ v)_t with Δv_t = v_t − v_{t−1}, t ≥ 1
                    if t >= 1 {
                        s += mu * (vj[t] - vj[t - 1]);
                    }
                    if t + 1 < len {
                        s -= mu * (vj[t + 1] - vj[t]);
                    }
                }
                aj[t] += s;
            }
        }
        a
    }

    /// The largest eigenvalue of Gᵀ W² G by power iteration on a record of `len` samples.
    fn largest_eigenvalue(&self, w2: &[f64], len: usize) -> f64 {
        let mut v: Vec<f64> = (0..self.m * len)
            .map(|i| 1.0 + ((i * 7919) % 13) as f64 / 13.0)
            .collect();
        let mut lam = 0.0;
        for _ in 0..30 {
            let nv = dot(&v, &v).sqrt();
            if nv == 0.0 {
                return 1.0;
            }
            v.iter_mut().for_each(|x| *x /= nv);
            let a = self.gram(w2, &v, len);
            lam = dot(&v, &a);
            v = a;
        }
        if lam > 0.0 {
            lam
        } else {
            1.0
        }
    }

    /// W² and the eigenvalue scale for inverting `desired`: the fixed weights, or 1 / RMS per
    /// channel when none were given.
    fn weights_for(&self, desired: &[f64], len: usize) -> (Vec<f64>, f64) {
        if !self.options.weights.is_empty() || len == 0 {
            return (self.w2.clone(), self.scale);
        }
        let w2: Vec<f64> = (0..self.p)
            .map(|i| {
                let ms = desired[i * len..(i + 1) * len]
                    .iter()
                    .map(|v| v * v)
                    .sum::<f64>()
                    / len as f64;
                if ms > 0.0 {
                    1.0 / ms
                } else {
                    0.0
                }
            })
            .collect();
        if w2.iter().all(|w| *w == 0.0) {
            return (self.w2.clone(), self.scale);
        }
        let scale = self.largest_eigenvalue(&w2, 256);
        (w2, scale)
    }

    fn bounds_of(&self, j: usize) -> Option<(f64, f64)> {
        match self.options.bounds.len() {
            0 => None,
            1 => Some(self.options.bounds[0]),
            _ => Some(self.options.bounds[j]),
        }
    }

    fn project(&self, u: &mut [f64], len: usize) {
        for j in 0..self.m {
            if let Some((lo, hi)) = self.bounds_of(j) {
                u[j * len..(j + 1) * len]
                    .iter_mut()
                    .for_each(|v| *v = v.clamp(lo, hi));
            }
        }
    }

    /// The optimal drive for `desired` (channel-major p × len), and how the solve went.
    pub fn solve(&self, desired: &[f64], len: usize) -> Result<(Vec<f64>, Solve), InvertError> {
        let (w2, scale) = self.weights_for(desired, len);
        let (w2, scale) = (&w2[..], scale);
        let mut wd = desired.to_vec();
        for (i, w) in w2.iter().enumerate() {
            wd[i * len..(i + 1) * len].iter_mut().for_each(|x| *x *= w);
        }
        let b = self.adjoint(&wd, len);
        let bn = dot(&b, &b).sqrt();
        let mut u = vec![0.0; self.m * len];
        if bn == 0.0 {
            return Ok((
                u,
                Solve {
                    iterations: 0,
                    residual: 0.0,
                },
            ));
        }
        // conjugate gradients on A u = b
        let mut r = b.clone();
        let mut q = r.clone();
        let mut rr = dot(&r, &r);
        let mut it = 0;
        let tol = self.options.tol;
        while it < self.options.max_cg && rr.sqrt() > tol * bn {
            let aq = self.apply_a(w2, scale, &q, len);
            let qaq = dot(&q, &aq);
            if qaq.is_nan() || qaq <= 0.0 {
                break;
            }
            let alpha = rr / qaq;
            for k in 0..u.len() {
                u[k] += alpha * q[k];
                r[k] -= alpha * aq[k];
            }
            let rr2 = dot(&r, &r);
            let beta = rr2 / rr;
            rr = rr2;
            for k in 0..q.len() {
                q[k] = r[k] + beta * q[k];
            }
            it += 1;
        }
        if self.options.bounds.is_empty() {
            return Ok((
                u,
                Solve {
                    iterations: it,
                    residual: rr.sqrt() / bn,
                },
            ));
        }
        // spectral projected gradient on ½uᵀAu − bᵀu over the box, from the clipped solution
        self.project(&mut u, len);
        let grad = |u: &[f64]| -> Vec<f64> {
            let mut g = self.apply_a(w2, scale, u, len);
            g.iter_mut().zip(&b).for_each(|(x, y)| *x -= y);
            g
        };
        // ‖P(u − g) − u‖, the projected gradient, without a temporary
        let pg_norm = |u: &[f64], g: &[f64]| -> f64 {
            let mut sum = 0.0;
            for j in 0..self.m {
                let (lo, hi) = self
                    .bounds_of(j)
                    .unwrap_or((f64::NEG_INFINITY, f64::INFINITY));
                for k in j * len..(j + 1) * len {
                    sum += ((u[k] - g[k]).clamp(lo, hi) - u[k]).powi(2);
                }
            }
            sum.sqrt()
        };
        let mut g = grad(&u);
        let mut step = 1.0 / scale.max(1e-300);
        let mut pit = 0;
        let mut res = pg_norm(&u, &g) / bn;
        let mut un = vec![0.0; u.len()];
        while pit < self.options.max_cg && res > tol {
            for ((x, a), b) in un.iter_mut().zip(&u).zip(&g) {
                *x = a - step * b;
            }
            self.project(&mut un, len);
            let gn = grad(&un);
            // Barzilai–Borwein: s = u_new − u, y = g_new − g, step = sᵀs / sᵀy
            let (mut ss, mut sy) = (0.0, 0.0);
            for k in 0..u.len() {
                let (sk, yk) = (un[k] - u[k], gn[k] - g[k]);
                ss += sk * sk;
                sy += sk * yk;
            }
            step = if sy > 0.0 {
                ss / sy
            } else {
                1.0 / scale.max(1e-300)
            };
            std::mem::swap(&mut u, &mut un);
            g = gn;
            res = pg_norm(&u, &g) / bn;
            pit += 1;
        }
        Ok((
            u,
            Solve {
                iterations: it + pit,
                residual: res,
            },
        ))
    }

    /// The optimal drives for `desired` as Signals.
    pub fn drives_for(&self, desired: &Signals) -> Result<(Signals, Solve), InvertError> {
        if desired.channels() != self.p {
            return Err(InvertError(format!(
                "the optimal inverse reads {} responses but the desired signals have {} channels",
                self.p,
                desired.channels()
            )));
        }
        if (desired.fs() - self.fs).abs() > 1e-9 * self.fs {
            return Err(InvertError(format!(
                "the desired responses are at {} Hz but the model at {} Hz",
                desired.fs(),
                self.fs
            )));
        }
        let (u, s) = self.solve(desired.data(), desired.len())?;
        let sig = Signals::from_channel_major(
            desired.fs(),
            self.drives.clone(),
            vec![String::new(); self.m],
            u,
        )
        .map_err(|e| InvertError(e.to_string()))?;
        Ok((sig, s))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::invert::tests::{forces, two_mass};
    use crate::invert::{forward, reversed, Level, ReversedForm, Source};
    use crate::linalg::{solve_spd, Mat};
    use crate::metrics::eta;

    fn lcg(seed: u64, n: usize) -> Vec<f64> {
        let mut s = seed;
        (0..n)
            .map(|_| {
                s = s
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                ((s >> 11) as f64 / (1u64 << 53) as f64) - 0.5
            })
            .collect()
    }

    /// 2 drives, 6 responses, 4 states, D ≠ 0.
    fn tall() -> StateSpace {
        let m = |r: &[&[f64]]| {
            Mat::from_rows(&r.iter().map(|x| x.to_vec()).collect::<Vec<_>>()).unwrap()
        };
        StateSpace::new(
            m(&[
                &[0.6, 0.3, 0.0, 0.0],
                &[-0.3, 0.6, 0.0, 0.0],
                &[0.0, 0.0, 0.2, 0.5],
                &[0.0, 0.0, -0.4, 0.1],
            ]),
            m(&[&[1.0, 0.0], &[0.0, 0.5], &[0.3, 1.0], &[0.0, -0.7]]),
            m(&[
                &[1.0, 0.0, 0.5, 0.0],
                &[0.0, 1.0, 0.0, 0.2],
                &[0.3, 0.0, 1.0, 0.0],
                &[0.0, -0.4, 0.0, 1.0],
                &[0.5, 0.5, 0.5, 0.5],
                &[-0.2, 0.1, 0.3, -0.6],
            ]),
            m(&[
                &[0.1, 0.0],
                &[0.0, 0.1],
                &[0.2, -0.1],
                &[0.0, 0.0],
                &[0.05, 0.05],
                &[0.0, 0.3],
            ]),
            100.0,
        )
        .unwrap()
    }

    #[test]
    fn the_adjoint_is_exact() {
        let s = tall();
        let inv = OptimalInverse::new(&s, &OptimalOptions::default()).unwrap();
        let len = 500;
        let u = lcg(1, 2 * len);
        let e = lcg(2, 6 * len);
        let gu = inv.forward(&u, len);
        let gte = inv.adjoint(&e, len);
        let (a, b) = (dot(&gu, &e), dot(&u, &gte));
        assert!((a - b).abs() <= 1e-12 * a.abs().max(b.abs()), "{a} vs {b}");
        // and the forward simulation is the model's own
        let sig = Signals::from_channel_major(
            100.0,
            vec!["a".into(), "b".into()],
            vec![String::new(); 2],
            u.clone(),
        )
        .unwrap();
        let y = s.simulate(&sig).unwrap();
        let diff = y
            .data()
            .iter()
            .zip(&gu)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0f64, f64::max);
        assert!(diff < 1e-12, "{diff}");
    }

    #[test]
    fn a_model_with_no_stable_inverse_is_reproduced() {
        // sec. 7.5: both classical inverses of the two-mass system with D are unstable
        let fs = 100.0;
        let s = two_mass(fs);
        assert!(!forward(Source::StateSpace(&s), Level::StateSpace)
            .unwrap()
            .is_stable());
        assert!(!reversed(Source::StateSpace(&s), ReversedForm::Auto)
            .unwrap()
            .is_stable());
        let f = forces(fs, 30.0);
        let desired = s.simulate(&f).unwrap();
        let inv = OptimalInverse::new(
            &s,
            &OptimalOptions {
                lambda: 1e-10,
                tol: 1e-8,
                max_cg: 2000,
                ..Default::default()
            },
        )
        .unwrap();
        let (u, solve) = inv.drives_for(&desired).unwrap();
        let y = s.simulate(&u).unwrap();
        for c in 0..2 {
            let e = eta(desired.channel(c), y.channel(c));
            assert!(e < 1.0, "channel {c}: η {e} % ({solve:?})");
        }
        // bounded: no larger than a few times the forces that made the response
        let peak = |x: &Signals| x.data().iter().fold(0.0f64, |m, v| m.max(v.abs()));
        assert!(peak(&u) < 5.0 * peak(&f), "{} vs {}", peak(&u), peak(&f));
    }

    #[test]
    fn the_weighted_least_squares_drive_matches_the_dense_normal_equations() {
        let s = tall();
        let len = 60;
        let o = OptimalOptions {
            lambda: 1e-3,
            mu: 1e-3,
            weights: vec![1.0, 2.0, 0.5, 1.0, 1.5, 1.0],
            tol: 1e-12,
            max_cg: 5000,
            ..Default::default()
        };
        let inv = OptimalInverse::new(&s, &o).unwrap();
        let desired = lcg(3, 6 * len);
        let (u, _) = inv.solve(&desired, len).unwrap();
        // the dense operator: columns of A are A applied to unit vectors; b = GᵀW²y_d
        let nu = 2 * len;
        let mut a = Mat::zeros(nu, nu);
        for j in 0..nu {
            let mut e = vec![0.0; nu];
            e[j] = 1.0;
            for (i, v) in inv.apply_a(&inv.w2, inv.scale, &e, len).iter().enumerate() {
                a.set(i, j, *v);
            }
        }
        let mut wd = desired.clone();
        for (i, w) in inv.w2.iter().enumerate() {
            wd[i * len..(i + 1) * len].iter_mut().for_each(|x| *x *= w);
        }
        let b = inv.adjoint(&wd, len);
        let bm = Mat::from_rows(&b.iter().map(|v| vec![*v]).collect::<Vec<_>>()).unwrap();
        let x = solve_spd(&a, &bm).unwrap();
        let diff = (0..nu)
            .map(|i| (x.get(i, 0) - u[i]).abs())
            .fold(0.0f64, f64::max);
        let scale = (0..nu).map(|i| x.get(i, 0).abs()).fold(0.0f64, f64::max);
        assert!(diff <= 1e-8 * scale, "{diff} of {scale}");
        // the dense A is the normal-equation matrix: symmetric
        for i in 0..nu {
            for j in 0..i {
                assert!((a.get(i, j) - a.get(j, i)).abs() < 1e-9 * a.max_abs());
            }
        }
    }

    #[test]
    fn bounded_drives_stay_within_and_meet_the_kkt_conditions() {
        let fs = 100.0;
        let s = two_mass(fs);
        let desired = s.simulate(&forces(fs, 10.0)).unwrap();
        let free = OptimalInverse::new(
            &s,
            &OptimalOptions {
                lambda: 1e-8,
                ..Default::default()
            },
        )
        .unwrap();
        let (u0, _) = free.drives_for(&desired).unwrap();
        let peak = u0.data().iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let bound = 0.6 * peak;
        let o = OptimalOptions {
            lambda: 1e-8,
            weights: vec![1.0],
            bounds: vec![(-bound, bound)],
            tol: 1e-7,
            max_cg: 20000,
            ..Default::default()
        };
        let inv = OptimalInverse::new(&s, &o).unwrap();
        let len = desired.len();
        let (u, solve) = inv.solve(desired.data(), len).unwrap();
        assert!(
            u.iter().all(|v| v.abs() <= bound * (1.0 + 1e-12)),
            "a drive beyond its bound"
        );
        assert!(solve.residual <= 1e-7, "{solve:?}");
        // KKT: g = A u − b; free samples g ≈ 0, at the lower bound g ≥ 0, at the upper g ≤ 0
        let mut wd = desired.data().to_vec();
        for (i, w) in inv.w2.iter().enumerate() {
            wd[i * len..(i + 1) * len].iter_mut().for_each(|x| *x *= w);
        }
        let b = inv.adjoint(&wd, len);
        let bn = dot(&b, &b).sqrt();
        let g: Vec<f64> = inv
            .apply_a(&inv.w2, inv.scale, &u, len)
            .iter()
            .zip(&b)
            .map(|(a, b)| a - b)
            .collect();
        let tol = 1e-5 * bn;
        let mut active = 0;
        for (ui, gi) in u.iter().zip(&g) {
            if (*ui - bound).abs() < 1e-12 * bound {
                active += 1;
                assert!(
                    *gi <= tol,
                    "at the upper bound the gradient points out: {gi}"
                );
            } else if (*ui + bound).abs() < 1e-12 * bound {
                active += 1;
                assert!(
                    *gi >= -tol,
                    "at the lower bound the gradient points out: {gi}"
                );
            } else {
                assert!(
                    gi.abs() <= tol,
                    "a free sample with gradient {gi} (tol {tol})"
                );
            }
        }
        assert!(active > 0, "the bound was meant to bind");
    }

    #[test]
    fn bad_requests() {
        let s = tall();
        let e = OptimalInverse::new(
            &s,
            &OptimalOptions {
                weights: vec![1.0, 2.0],
                ..Default::default()
            },
        )
        .unwrap_err()
        .0;
        assert!(e.contains("2 weights for 6 responses"), "{e}");
        let e = OptimalInverse::new(
            &s,
            &OptimalOptions {
                bounds: vec![(1.0, -1.0)],
                ..Default::default()
            },
        )
        .unwrap_err()
        .0;
        assert!(e.contains("lo ≤ hi"), "{e}");
        let e = OptimalInverse::new(
            &s,
            &OptimalOptions {
                lambda: -1.0,
                ..Default::default()
            },
        )
        .unwrap_err()
        .0;
        assert!(e.contains("lambda"), "{e}");
    }
}

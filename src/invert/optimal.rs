//! Optimisation-based drives (beyond the thesis): the drive over the whole record that minimises
//!
//!   J(u) = ‖W (y_d − G u)‖² + λ‖u‖² + μ‖Δu‖²,   lo ≤ u ≤ hi (optional),
//!
//! with G the identified normal model run over the record from rest, W per-response weights and Δ
//! the first difference. It needs no stable inverse: non-minimum-phase models, D ≠ 0 and more
//! responses than drives (the least-squares "global simulation") are all solved the same way.
//! Matrix-free: G·v is a forward simulation and Gᵀ·e the adjoint — the transposed system run
//! backwards in time (the thesis' reversal idea, used for the gradient) — so memory is O(N).
//! Unbounded: conjugate gradients on the normal equations (Gᵀ W² G + λI + μΔᵀΔ) u = Gᵀ W² y_d,
//! preconditioned by the inverse of their circulant symbol H(ω)ᴴW²H(ω) + λ + μ|1 − e^{−jω}|²
//! (`Circulant`): the iterations no longer grow with 1/λ or the record length (7 instead of 261
//! at N = 1e5, λ = 1e-6 in `benches/optimal.rs`).
//! Bounded: an active-set method (preconditioned CG on the free face, projected backtracking
//! search; Moré–Toraldo's GPCG in outline) from the clipped CG solution, stopped on the
//! projected-gradient norm (the KKT conditions).
//! In `iterate` the same solve of the response error gives the correction of norm-optimal
//! iterative learning control: Δu = argmin ‖e_k − G Δu‖²_W + λ‖Δu‖² + μ‖ΔΔu‖², for which
//! ‖e_{k+1}‖_W ≤ ‖e_k‖_W on a rig equal to the model whenever λ > 0 or μ > 0 (the error map
//! I − G (GᵀW²G + R)⁻¹ GᵀW² has W-norm below one). There `iterate` fixes W at 1 / RMS of the
//! desired responses, so that every correction decreases the same norm, and with bounds solves
//! each correction in the box less the drive it corrects.

// The small dense products are written index by index: row i of Φ, column j of Γ.
#![allow(clippy::needless_range_loop)]

use super::InvertError;
use crate::linalg::{hermitian_pd_invert, C64};
use crate::model::StateSpace;
use crate::signal::per_channel;
use crate::signal::Signals;
use realfft::{ComplexToReal, RealFftPlanner, RealToComplex};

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
    /// Precondition the conjugate gradients with the circulant approximation of the normal
    /// equations (see `Circulant`); false gives plain CG (the reference).
    pub precondition: bool,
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
            precondition: true,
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

/// The circulant preconditioner of the normal equations (T. Chan / Strang type, beyond the
/// thesis): away from the record's ends GᵀW²G + λI + μΔᵀΔ is block Toeplitz with the symbol
/// S(ω) = H(ω)ᴴ W² H(ω) + λ + μ|1 − e^{−jω}|² (H the model's frequency response), so its
/// inverse on an L-point circulant grid (L ≥ N, a smooth FFT length) leaves CG only the ends
/// and the regularisation's ill-conditioning to resolve: the iterations no longer grow as λ
/// shrinks or as the record gets longer. Applied as z = Eᵀ F⁻¹ S⁻¹ F E r (E: zero padding to
/// L), which is symmetric positive definite, as PCG requires.
struct Circulant {
    len: usize,
    l: usize,
    m: usize,
    /// S(ω_q)⁻¹, m × m row-major per line q = 0..=L/2.
    inv: Vec<C64>,
    fwd: std::sync::Arc<dyn RealToComplex<f64>>,
    bwd: std::sync::Arc<dyn ComplexToReal<f64>>,
    buf: Vec<f64>,
    spec: Vec<Vec<C64>>,
    scratch: Vec<C64>,
    /// One line's product, m values.
    col: Vec<C64>,
}

impl Circulant {
    /// z = M⁻¹ r for a channel-major m × len vector.
    fn apply_into(&mut self, r: &[f64], z: &mut [f64]) {
        let (len, l, m) = (self.len, self.l, self.m);
        for j in 0..m {
            self.buf[..len].copy_from_slice(&r[j * len..(j + 1) * len]);
            self.buf[len..].iter_mut().for_each(|v| *v = 0.0);
            let _ =
                self.fwd
                    .process_with_scratch(&mut self.buf, &mut self.spec[j], &mut self.scratch);
        }
        let lines = l / 2 + 1;
        for q in 0..lines {
            let s = &self.inv[q * m * m..(q + 1) * m * m];
            let col = &mut self.col;
            for (a, c) in col.iter_mut().enumerate() {
                *c = (0..m).map(|b| s[a * m + b] * self.spec[b][q]).sum();
            }
            for (a, c) in self.col.iter().enumerate() {
                self.spec[a][q] = *c;
            }
        }
        let norm = 1.0 / l as f64;
        for j in 0..m {
            // the DC and Nyquist lines of a real signal's spectrum are real
            self.spec[j][0].im = 0.0;
            if l % 2 == 0 {
                self.spec[j][lines - 1].im = 0.0;
            }
            let _ =
                self.bwd
                    .process_with_scratch(&mut self.spec[j], &mut self.buf, &mut self.scratch);
            for (o, v) in z[j * len..(j + 1) * len].iter_mut().zip(&self.buf[..len]) {
                *o = v * norm;
            }
        }
    }
}

/// z = M⁻¹ r with the preconditioner, or z = r without one.
fn precondition(pre: Option<&mut Circulant>, r: &[f64], z: &mut [f64]) {
    match pre {
        Some(c) => c.apply_into(r, z),
        None => z.copy_from_slice(r),
    }
}

/// The smallest 2^a·3^b·5^c ≥ n (an FFT length rustfft transforms fastest).
fn smooth_length(n: usize) -> usize {
    let mut best = n.max(2).next_power_of_two();
    let mut p5 = 1usize;
    while p5 < best {
        let mut p35 = p5;
        while p35 < best {
            let mut v = p35;
            while v < n.max(2) {
                v *= 2;
            }
            best = best.min(v);
            p35 *= 3;
        }
        p5 *= 5;
    }
    best
}

impl OptimalInverse {
    /// Prepares the inversion of the stable normal model `model` over records at its fs.
    pub fn new(model: &StateSpace, o: &OptimalOptions) -> Result<OptimalInverse, InvertError> {
        if model.kind().is_inverse() {
            return Err(InvertError::Invalid(
                "the optimal inversion needs a normal model (responses from drives), not an \
                 inverse model"
                    .into(),
            ));
        }
        if !model.is_stable()? {
            return Err(InvertError::Invalid(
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
                Err(InvertError::Invalid(format!(
                    "{what} {v} must be finite and not negative"
                )))
            }
        };
        check("lambda", o.lambda)?;
        check("mu", o.mu)?;
        if !(o.tol > 0.0 && o.tol < 1.0) || o.max_cg == 0 {
            return Err(InvertError::Invalid(format!(
                "tol {} must lie in (0, 1) and max_cg {} be positive",
                o.tol, o.max_cg
            )));
        }
        let w: Vec<f64> = if o.weights.is_empty() {
            vec![1.0; p]
        } else {
            per_channel(&o.weights, p, "weights", "response").map_err(InvertError::Invalid)?
        };
        if w.iter().any(|v| !(v.is_finite() && *v >= 0.0)) || w.iter().all(|v| *v == 0.0) {
            return Err(InvertError::Invalid(
                "response weights must be finite, not negative, and not all zero".into(),
            ));
        }
        match o.bounds.len() {
            0 | 1 => {}
            k if k == m => {}
            k => {
                return Err(InvertError::Invalid(format!(
                    "{k} bounds for {m} drives; give one [lo, hi], or one per drive"
                )))
            }
        }
        if o.bounds
            .iter()
            .any(|(lo, hi)| lo.is_nan() || hi.is_nan() || lo > hi)
        {
            return Err(InvertError::Invalid(format!(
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

    /// The same inverse with fixed response weights `weights` (one per response, or one for all).
    pub fn with_weights(&self, weights: Vec<f64>) -> Result<OptimalInverse, InvertError> {
        let w =
            per_channel(&weights, self.p, "weights", "response").map_err(InvertError::Invalid)?;
        if w.iter().any(|v| !(v.is_finite() && *v >= 0.0)) || w.iter().all(|v| *v == 0.0) {
            return Err(InvertError::Invalid(
                "response weights must be finite, not negative, and not all zero".into(),
            ));
        }
        let mut inv = self.clone();
        inv.options.weights = weights;
        inv.w2 = w.iter().map(|v| v * v).collect();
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

    /// The bounds of drive `j`, if any.
    pub fn bounds_of(&self, j: usize) -> Option<(f64, f64)> {
        match self.options.bounds.len() {
            0 => None,
            1 => Some(self.options.bounds[0]),
            _ => Some(self.options.bounds[j]),
        }
    }

    /// Clips `u` into the box; with `shift` (a base drive), into the box less the base, so
    /// that base + u respects the bounds.
    /// Returns how many samples it moved.
    fn project(&self, u: &mut [f64], len: usize, shift: Option<&[f64]>) -> usize {
        let mut moved = 0;
        for j in 0..self.m {
            if let Some((lo, hi)) = self.bounds_of(j) {
                for k in j * len..(j + 1) * len {
                    let s = shift.map_or(0.0, |b| b[k]);
                    let c = u[k].clamp(lo - s, hi - s);
                    if c != u[k] {
                        moved += 1;
                        u[k] = c;
                    }
                }
            }
        }
        moved
    }

    /// `drive` clipped into the bounds, with the number of samples that were beyond them.
    pub fn clip(&self, drive: &Signals) -> Result<(Signals, usize), InvertError> {
        let mut data = drive.data().to_vec();
        let moved = self.project(&mut data, drive.len(), None);
        if moved == 0 {
            return Ok((drive.clone(), 0));
        }
        let sig = Signals::from_channel_major(
            drive.fs(),
            drive.names().to_vec(),
            drive.units().to_vec(),
            data,
        )
        .map_err(InvertError::from)?;
        Ok((sig, moved))
    }

    /// The optimal drive for `desired` (channel-major p × len), and how the solve went.
    pub fn solve(&self, desired: &[f64], len: usize) -> Result<(Vec<f64>, Solve), InvertError> {
        self.solve_within(desired, len, None)
    }

    /// `solve` with the bounds shifted by `base` (channel-major m × len): the drive Δu for which
    /// base + Δu respects them — norm-optimal ILC's correction of the drive `base` under drive
    /// limits.
    pub fn solve_within(
        &self,
        desired: &[f64],
        len: usize,
        base: Option<&[f64]>,
    ) -> Result<(Vec<f64>, Solve), InvertError> {
        if let Some(b) = base {
            if b.len() != self.m * len {
                return Err(InvertError::Invalid(format!(
                    "the base drive has {} values, not {} drives × {len} samples",
                    b.len(),
                    self.m
                )));
            }
        }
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
        // conjugate gradients on A u = b, preconditioned by the circulant symbol's inverse
        let mut pre = if self.options.precondition {
            Some(self.circulant(w2, scale, len))
        } else {
            None
        };
        let mut r = b.clone();
        let mut z = vec![0.0; r.len()];
        precondition(pre.as_mut(), &r, &mut z);
        let mut q = z.clone();
        let mut rz = dot(&r, &z);
        let mut rr = dot(&r, &r);
        let mut it = 0;
        let tol = self.options.tol;
        while it < self.options.max_cg && rr.sqrt() > tol * bn {
            let aq = self.apply_a(w2, scale, &q, len);
            let qaq = dot(&q, &aq);
            if qaq.is_nan() || qaq <= 0.0 || rz <= 0.0 {
                break;
            }
            let alpha = rz / qaq;
            for k in 0..u.len() {
                u[k] += alpha * q[k];
                r[k] -= alpha * aq[k];
            }
            rr = dot(&r, &r);
            precondition(pre.as_mut(), &r, &mut z);
            let rz2 = dot(&r, &z);
            let beta = rz2 / rz;
            rz = rz2;
            for k in 0..q.len() {
                q[k] = z[k] + beta * q[k];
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
        // the box: an active-set method from the clipped unbounded solution
        let _ = self.project(&mut u, len, base);
        let (u, used, res) = self.bounded(w2, scale, &b, bn, u, pre.as_mut(), len, base);
        Ok((
            u,
            Solve {
                iterations: it + used,
                residual: res,
            },
        ))
    }

    /// The lower and upper bound of every sample of drive `j`.
    fn box_of(&self, j: usize) -> (f64, f64) {
        self.bounds_of(j)
            .unwrap_or((f64::NEG_INFINITY, f64::INFINITY))
    }

    /// min q(u) = ½uᵀAu − bᵀu over the box, from the feasible `u`, in the outline of Moré and
    /// Toraldo's GPCG: each outer step fixes the samples held at a bound by a gradient pushing
    /// against it (the binding set), takes an inexact Newton step on the remaining face by
    /// preconditioned CG (the circulant preconditioner masked to the face, still SPD there), and
    /// projects it back onto the box with a backtracking (Armijo) search; where that search
    /// fails, a projected-gradient step of length 1/L (L ≥ ‖A‖) guarantees descent. Stops when
    /// the projected gradient ‖P(u − g) − u‖ ≤ tol·‖b‖ — the KKT conditions — or after
    /// `max_cg` products with A. Returns u, the products used and the relative projected
    /// gradient.
    #[allow(clippy::too_many_arguments)]
    fn bounded(
        &self,
        w2: &[f64],
        scale: f64,
        b: &[f64],
        bn: f64,
        mut u: Vec<f64>,
        mut pre: Option<&mut Circulant>,
        len: usize,
        shift: Option<&[f64]>,
    ) -> (Vec<f64>, usize, f64) {
        let total = u.len();
        let tol = self.options.tol;
        let budget = self.options.max_cg;
        let boxes: Vec<(f64, f64)> = (0..self.m).map(|j| self.box_of(j)).collect();
        let at = |k: usize| {
            let (lo, hi) = boxes[k / len];
            match shift {
                Some(b) => (lo - b[k], hi - b[k]),
                None => (lo, hi),
            }
        };
        let pg_norm = |u: &[f64], g: &[f64]| -> f64 {
            let mut sum = 0.0;
            for k in 0..total {
                let (lo, hi) = at(k);
                sum += ((u[k] - g[k]).clamp(lo, hi) - u[k]).powi(2);
            }
            sum.sqrt()
        };
        let q = |u: &[f64], au: &[f64]| 0.5 * dot(u, au) - dot(b, u);
        let grad = |au: &[f64]| -> Vec<f64> { au.iter().zip(b).map(|(a, y)| a - y).collect() };
        let mut au = self.apply_a(w2, scale, &u, len);
        let mut used = 1;
        let mut g = grad(&au);
        let mut res = pg_norm(&u, &g) / bn;
        // a Lipschitz bound of ∇q: the largest eigenvalue of A
        let lip = scale * (1.0 + self.options.lambda + 4.0 * self.options.mu);
        let mut free = vec![false; total];
        let mut ut = vec![0.0; total];
        let mut z = vec![0.0; total];
        while used < budget && res > tol {
            for k in 0..total {
                let (lo, hi) = at(k);
                free[k] = !((u[k] <= lo && g[k] > 0.0) || (u[k] >= hi && g[k] < 0.0));
            }
            let mask = |v: &mut [f64]| {
                v.iter_mut()
                    .zip(&free)
                    .filter(|(_, f)| !**f)
                    .for_each(|(x, _)| *x = 0.0)
            };
            // inexact Newton step on the face: A_FF d_F = −g_F by PCG
            let mut r: Vec<f64> = g.iter().map(|x| -x).collect();
            mask(&mut r);
            let r0 = dot(&r, &r).sqrt();
            let inner_tol = (0.1 * r0).max(0.5 * tol * bn);
            let mut d = vec![0.0; total];
            precondition(pre.as_deref_mut(), &r, &mut z);
            mask(&mut z);
            let mut p = z.clone();
            let mut rz = dot(&r, &z);
            for _ in 0..50 {
                if used >= budget || rz <= 0.0 {
                    break;
                }
                let mut ap = self.apply_a(w2, scale, &p, len);
                used += 1;
                mask(&mut ap);
                let pap = dot(&p, &ap);
                if pap.is_nan() || pap <= 0.0 {
                    break;
                }
                let alpha = rz / pap;
                for k in 0..total {
                    d[k] += alpha * p[k];
                    r[k] -= alpha * ap[k];
                }
                if dot(&r, &r).sqrt() <= inner_tol {
                    break;
                }
                precondition(pre.as_deref_mut(), &r, &mut z);
                mask(&mut z);
                let rz2 = dot(&r, &z);
                let beta = rz2 / rz;
                rz = rz2;
                for k in 0..total {
                    p[k] = z[k] + beta * p[k];
                }
            }
            // projected search along d
            let q0 = q(&u, &au);
            let mut step = 1.0;
            let mut accepted = false;
            for _ in 0..12 {
                if used >= budget {
                    break;
                }
                for k in 0..total {
                    let (lo, hi) = at(k);
                    ut[k] = (u[k] + step * d[k]).clamp(lo, hi);
                }
                let aut = self.apply_a(w2, scale, &ut, len);
                used += 1;
                let descent: f64 = (0..total).map(|k| g[k] * (ut[k] - u[k])).sum();
                if descent < 0.0 && q(&ut, &aut) <= q0 + 1e-4 * descent {
                    std::mem::swap(&mut u, &mut ut);
                    au = aut;
                    accepted = true;
                    break;
                }
                step *= 0.5;
            }
            if !accepted {
                if used >= budget {
                    break;
                }
                // the projected-gradient step 1/L always descends
                for k in 0..total {
                    let (lo, hi) = at(k);
                    ut[k] = (u[k] - g[k] / lip).clamp(lo, hi);
                }
                let aut = self.apply_a(w2, scale, &ut, len);
                used += 1;
                if q(&ut, &aut) >= q0 {
                    // no progress is possible in floating point
                    break;
                }
                std::mem::swap(&mut u, &mut ut);
                au = aut;
            }
            g = grad(&au);
            res = pg_norm(&u, &g) / bn;
        }
        (u, used, res)
    }

    /// The impulse response h_0 = D, h_k = C Φ^{k−1} Γ, p × m × k (index (i·m + j)·k + t), up
    /// to `cap` samples or until the state has decayed to 1e-13 of its peak.
    fn impulse_response(&self, cap: usize) -> (Vec<f64>, usize) {
        let (n, m, p) = (self.n, self.m, self.p);
        // per input, the outputs' samples as they come (t-major), until the state has decayed
        let mut cols: Vec<Vec<f64>> = Vec::with_capacity(m);
        let mut k = 1;
        for j in 0..m {
            let mut x: Vec<f64> = (0..n).map(|i| self.gamma[i * m + j]).collect();
            let mut xn = vec![0.0; n];
            let mut h: Vec<f64> = (0..p).map(|i| self.d[i * m + j]).collect();
            let mut peak = 0.0f64;
            let mut t = 1;
            while t < cap {
                for i in 0..p {
                    h.push(dot(&self.c[i * n..(i + 1) * n], &x));
                }
                for i in 0..n {
                    xn[i] = dot(&self.phi[i * n..(i + 1) * n], &x);
                }
                std::mem::swap(&mut x, &mut xn);
                t += 1;
                let size = x.iter().fold(0.0f64, |a, v| a.max(v.abs()));
                peak = peak.max(size);
                if size <= 1e-13 * peak || peak == 0.0 {
                    break;
                }
            }
            k = k.max(t);
            cols.push(h);
        }
        let mut out = vec![0.0; p * m * k];
        for (j, h) in cols.iter().enumerate() {
            for (t, row) in h.chunks(p).enumerate() {
                for (i, v) in row.iter().enumerate() {
                    out[(i * m + j) * k + t] = *v;
                }
            }
        }
        (out, k)
    }

    /// The circulant preconditioner for records of `len` samples with weights `w2`.
    fn circulant(&self, w2: &[f64], scale: f64, len: usize) -> Circulant {
        let l = smooth_length(len);
        let m = self.m;
        let (h, k) = self.impulse_response(l);
        let lines = l / 2 + 1;
        let mut planner = RealFftPlanner::<f64>::new();
        let fwd = planner.plan_fft_forward(l);
        let bwd = planner.plan_fft_inverse(l);
        let zero = C64::new(0.0, 0.0);
        let mut sym = vec![zero; lines * m * m];
        let mut buf = vec![0.0; l];
        let mut spec = vec![vec![zero; lines]; m];
        let mut scratch = fwd.make_scratch_vec();
        for (i, &wi) in w2.iter().enumerate() {
            if wi == 0.0 {
                continue;
            }
            for (j, sj) in spec.iter_mut().enumerate() {
                buf.iter_mut().for_each(|v| *v = 0.0);
                buf[..k].copy_from_slice(&h[(i * m + j) * k..(i * m + j + 1) * k]);
                // lengths match the plan by construction
                let _ = fwd.process_with_scratch(&mut buf, sj, &mut scratch);
            }
            for q in 0..lines {
                let s = &mut sym[q * m * m..(q + 1) * m * m];
                for a in 0..m {
                    let ha = spec[a][q].conj() * wi;
                    for b in 0..m {
                        s[a * m + b] += ha * spec[b][q];
                    }
                }
            }
        }
        let (lam, mu) = (self.options.lambda * scale, self.options.mu * scale);
        // a floor keeps the symbol invertible where H vanishes and nothing regularises
        let floor = 1e-12 * scale;
        for q in 0..lines {
            let w = 2.0 * std::f64::consts::PI * q as f64 / l as f64;
            let diag = lam + mu * (2.0 - 2.0 * w.cos()) + floor;
            let s = &mut sym[q * m * m..(q + 1) * m * m];
            for a in 0..m {
                s[a * m + a] += C64::new(diag, 0.0);
            }
            if !hermitian_pd_invert(s, m) {
                // numerically indefinite line: leave it unpreconditioned (scaled identity)
                s.iter_mut().for_each(|v| *v = zero);
                for a in 0..m {
                    s[a * m + a] = C64::new(1.0 / scale.max(1e-300), 0.0);
                }
            }
        }
        Circulant {
            len,
            l,
            m,
            inv: sym,
            fwd,
            bwd,
            buf,
            spec,
            scratch,
            col: vec![zero; m],
        }
    }

    /// The optimal drives for `desired` as Signals.
    pub fn drives_for(&self, desired: &Signals) -> Result<(Signals, Solve), InvertError> {
        self.drives_within(desired, None)
    }

    /// The correction of the drive `base` for the response error `error` under the bounds:
    /// base + Δu stays within them (norm-optimal ILC with drive limits).
    pub fn correction_for(
        &self,
        error: &Signals,
        base: &Signals,
    ) -> Result<(Signals, Solve), InvertError> {
        if base.channels() != self.m || base.len() != error.len() {
            return Err(InvertError::Invalid(format!(
                "the drive to correct has {} channels of {} samples; the optimal inverse makes {} \
                 drives and the error has {} samples",
                base.channels(),
                base.len(),
                self.m,
                error.len()
            )));
        }
        self.drives_within(error, Some(base.data()))
    }

    fn drives_within(
        &self,
        desired: &Signals,
        base: Option<&[f64]>,
    ) -> Result<(Signals, Solve), InvertError> {
        if desired.channels() != self.p {
            return Err(InvertError::Invalid(format!(
                "the optimal inverse reads {} responses but the desired signals have {} channels",
                self.p,
                desired.channels()
            )));
        }
        if (desired.fs() - self.fs).abs() > 1e-9 * self.fs {
            return Err(InvertError::Invalid(format!(
                "the desired responses are at {} Hz but the model at {} Hz",
                desired.fs(),
                self.fs
            )));
        }
        let (u, s) = self.solve_within(desired.data(), desired.len(), base)?;
        let sig = Signals::from_channel_major(
            desired.fs(),
            self.drives.clone(),
            vec![String::new(); self.m],
            u,
        )
        .map_err(InvertError::from)?;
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
    fn the_circulant_preconditioner_cuts_the_iterations_not_the_accuracy() {
        // sec. 7.5's two-mass system, λ = 1e-8: plain CG needs hundreds of iterations, because
        // κ(A) ≈ 1/λ; the circulant symbol's inverse leaves only the record's ends to resolve
        let fs = 100.0;
        let s = two_mass(fs);
        let desired = s.simulate(&forces(fs, 60.0)).unwrap();
        let o = OptimalOptions {
            lambda: 1e-8,
            tol: 1e-10,
            max_cg: 20000,
            ..Default::default()
        };
        let pcg = OptimalInverse::new(&s, &o).unwrap();
        let plain = OptimalInverse::new(
            &s,
            &OptimalOptions {
                precondition: false,
                ..o.clone()
            },
        )
        .unwrap();
        let len = desired.len();
        let (u1, s1) = pcg.solve(desired.data(), len).unwrap();
        let (u2, s2) = plain.solve(desired.data(), len).unwrap();
        assert!(
            s1.residual <= 1e-10 && s2.residual <= 1e-10,
            "{s1:?} {s2:?}"
        );
        assert!(
            10 * s1.iterations < s2.iterations,
            "preconditioned {} against plain {} iterations",
            s1.iterations,
            s2.iterations
        );
        // the same minimiser: J(u) − J(u*) = rᵀA⁻¹r ≤ ‖r‖² / λ for a residual r = b − A u, so
        // the two objectives differ by no more than their residuals allow
        let (w2, scale) = pcg.weights_for(desired.data(), len);
        let mut wd = desired.data().to_vec();
        for (i, w) in w2.iter().enumerate() {
            wd[i * len..(i + 1) * len].iter_mut().for_each(|x| *x *= w);
        }
        let b = pcg.adjoint(&wd, len);
        let bb = dot(&b, &b);
        let gap = (s1.residual.powi(2) + s2.residual.powi(2)) * bb / (o.lambda * scale);
        let cost = |u: &[f64]| -> f64 {
            let y = pcg.forward(u, len);
            let mut e = 0.0;
            for (i, w) in w2.iter().enumerate() {
                for t in 0..len {
                    e += w * (y[i * len + t] - desired.data()[i * len + t]).powi(2);
                }
            }
            e + o.lambda * scale * dot(u, u)
        };
        let (j1, j2) = (cost(&u1), cost(&u2));
        assert!((j1 - j2).abs() <= gap, "J {j1} against {j2}, bound {gap}");
        assert!(gap < 1e-3 * j1, "the bound {gap} is loose against J {j1}");
    }

    #[test]
    fn smooth_fft_lengths() {
        assert_eq!(smooth_length(1), 2);
        assert_eq!(smooth_length(100_000), 100_000);
        assert_eq!(smooth_length(1_000_001), 1_012_500);
        assert_eq!(smooth_length(97), 100);
        for n in [7usize, 1000, 4097, 65_537, 123_457] {
            let l = smooth_length(n);
            let mut r = l;
            for p in [2, 3, 5] {
                while r.is_multiple_of(p) {
                    r /= p;
                }
            }
            assert!(l >= n && r == 1 && l < 2 * n, "{n} → {l}");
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
        .to_string();
        assert!(e.contains("2 weights for 6 responses"), "{e}");
        let e = OptimalInverse::new(
            &s,
            &OptimalOptions {
                bounds: vec![(1.0, -1.0)],
                ..Default::default()
            },
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("lo ≤ hi"), "{e}");
        let e = OptimalInverse::new(
            &s,
            &OptimalOptions {
                lambda: -1.0,
                ..Default::default()
            },
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("lambda"), "{e}");
    }
}

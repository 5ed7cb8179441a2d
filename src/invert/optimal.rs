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
//! The circulant solve alone (`max_cg` 0, the lab-size route) is S⁻¹ b with b the adjoint over
//! the circle of a lead-in at rest and the record, then an exact solve on a window at each end
//! (`end_correction`): the circle knows neither that the drive is zero before the record nor
//! that the responses after it do not count, and at a transmission zero on the unit circle
//! (the sampling zero of a displacement response) S⁻¹ has gain 1/λ — without the two, a
//! lightly damped chain's drive ended in spikes 1e4–3e5 × the true drive.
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
use crate::linalg::{complex_solve, hermitian_pd_invert, Mat, C64};
use crate::model::arx::ArxSet;
use crate::model::kernel::{Dense, Diverged, Feed, Structured};
use crate::model::{analysis::spectral_radius, StateSpace};
use crate::signal::per_channel;
use crate::signal::Signals;
use realfft::{ComplexToReal, RealFftPlanner, RealToComplex};
use std::sync::{Arc, Mutex};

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
    /// Most CG (or projected-gradient) iterations. 0: none over the whole record — the
    /// circulant solve, u = S⁻¹Gᵀ W² y_d with S the preconditioner's symbol (the
    /// frequency-domain optimal drive) and b the adjoint over the circle of the record and a
    /// lead-in at rest, then the exact solve on a window at each end (the slowest pole's decay
    /// to 1e-4, with its reach to 1e-8): one adjoint product, the drives' FFTs and CG on the
    /// ends only — the way to a correction at lab size. Needs the preconditioner and no drive
    /// bounds.
    pub max_cg: usize,
    /// Precondition the conjugate gradients with the circulant approximation of the normal
    /// equations (see `Circulant`); false gives plain CG (the reference).
    pub precondition: bool,
    /// The responses' measurement noise, RMS per response channel (one value: all), in their
    /// units. When given, λ is chosen for every solve by the discrepancy principle
    /// (`discrepancy_lambda`), and `lambda` is the smallest it may choose (0: no floor); empty:
    /// λ as given.
    pub noise: Vec<f64>,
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
            noise: Vec::new(),
        }
    }
}

/// How G v and its adjoint Gᵀ e are computed.
enum Products {
    /// The state-space form: G by the dense kernel; Gᵀ by the dense kernel of the dual system
    /// (Φᵀ, Cᵀ, Γᵀ, Dᵀ) on the time-reversed error — λ_k = Φᵀλ_{k+1} + Cᵀe_k,
    /// (Gᵀe)_k = Dᵀe_k + Γᵀλ_{k+1} — (states + responses)(states + drives) per sample. The
    /// matrices are kept (row-major) for the impulse response.
    Dense {
        fwd: Dense,
        adj: Dense,
        phi: Vec<f64>,
        gamma: Vec<f64>,
        c: Vec<f64>,
        d: Vec<f64>,
        n: usize,
    },
    /// The difference equations the model was identified as: G by the structured kernel, Gᵀ by
    /// its adjoint pair (`Structured::adjoint`, the transposed equations run backwards in time);
    /// cost ∝ the number of coefficients per sample, not states².
    Arx {
        fwd: Structured,
        state: Structured,
        input: Structured,
    },
}

impl std::fmt::Debug for Products {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Products::Dense { n, .. } => write!(f, "Dense {{ states: {n} }}"),
            Products::Arx { fwd, .. } => write!(
                f,
                "Arx {{ outputs: {}, inputs: {}, output lags: {}, input lags: {} }}",
                fwd.nw, fwd.nv, fwd.lw, fwd.lv
            ),
        }
    }
}

/// The optimal inverse of a normal model.
#[derive(Debug, Clone)]
pub struct OptimalInverse {
    products: Arc<Products>,
    /// The largest pole magnitude: how finely the preconditioner's symbol must be sampled.
    radius: f64,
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
    /// The preconditioner's number of coarse lines K, when forced (tests); chosen per record
    /// otherwise.
    coarse: Option<usize>,
    /// The latest solve's preconditioner symbol, shared by the inverse's copies.
    symbols: Arc<SymbolCache>,
}

/// The preconditioner's symbol of the latest solve, kept for the next solve of the same length
/// with the same weights and regularisation: norm-optimal ILC solves every correction with one
/// fixed W (and iteration 0 with the same, 1 / RMS of the desired responses), so the symbol —
/// at 64 drives a few million complex values, the larger part of a lab-size solve's time — is
/// computed once per campaign instead of once per correction.
#[derive(Default)]
struct SymbolCache(Mutex<Option<Symbol>>);

impl std::fmt::Debug for SymbolCache {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("SymbolCache")
    }
}

/// One computed symbol and what it was computed for.
struct Symbol {
    /// W², λ and μ (absolute), the record length, the forced K, and whether it is padded.
    key: (Vec<u64>, u64, u64, usize, Option<usize>, bool),
    k: usize,
    l: usize,
    inv: Arc<Vec<C64>>,
    ends: Arc<Vec<Vec<f64>>>,
    short: Option<usize>,
}

/// What one solve did.
#[derive(Debug, Clone, PartialEq)]
pub struct Solve {
    /// Iterations used.
    pub iterations: usize,
    /// Relative residual (unbounded) or relative projected-gradient norm (bounded); NaN for
    /// the circulant solve (`max_cg` 0), which computes none (it would cost two products).
    pub residual: f64,
    /// The relative λ the solve used (`OptimalOptions::lambda`, or the one the discrepancy
    /// principle chose from `noise`).
    pub lambda: f64,
    /// The circulant symbol's coarse lines (K used, K the slowest pole asks for) when the
    /// memory budget held K below what it asks (`symbol_budget`): the drive between the ends
    /// is then off by up to a few per cent where the resonances are sharpest.
    pub grid: Option<(usize, usize)>,
}

fn flat(m: &Mat) -> Vec<f64> {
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

/// A complex buffer seen as its real and imaginary parts, interleaved: the solve's one scratch
/// buffer holds a simulated response (reals) at one moment and the drives' spectra at another.
fn reals(v: &mut [C64]) -> &mut [f64] {
    // SAFETY: C64 is num-complex's `Complex<f64>`, `#[repr(C)]` with fields `re, im`: two f64
    // with the alignment of f64 and no padding, so `len` complex values are `2·len` f64 in the
    // same memory; the borrow of `v` is carried over to the result.
    unsafe { std::slice::from_raw_parts_mut(v.as_mut_ptr().cast::<f64>(), v.len() * 2) }
}

/// The complex values in `v` (re, im pairs; `v.len()` even), the inverse of `reals`.
fn complexes(v: &mut [f64]) -> &mut [C64] {
    debug_assert!(v.len().is_multiple_of(2));
    // SAFETY: as in `reals`: C64 is `#[repr(C)]` { re: f64, im: f64 } with the alignment of f64
    // and no padding, so 2·n f64 are n complex values in the same memory; the borrow of `v` is
    // carried over to the result.
    unsafe { std::slice::from_raw_parts_mut(v.as_mut_ptr().cast::<C64>(), v.len() / 2) }
}

/// Gᵀy by the dual system's dense kernel: y (channel-major responses) run backwards in time.
fn dense_adjoint(adj: &Dense, y: &[f64], len: usize, out: &mut [f64]) {
    let ch = channels(y, len);
    let feed = Feed {
        channels: &ch,
        len,
        reversed: true,
        shift: 0,
    };
    adj.run_into(&feed, 0, None, out);
}

/// The channels of a channel-major buffer.
fn channels(v: &[f64], len: usize) -> Vec<&[f64]> {
    if len == 0 {
        Vec::new()
    } else {
        v.chunks(len).collect()
    }
}

/// The structured kernel `k` run from rest on the channel-major `input` (`len` samples per
/// channel, time-reversed when `reversed`) into `out`.
fn run_structured(
    k: &Structured,
    input: &[f64],
    len: usize,
    reversed: bool,
    out: &mut [f64],
) -> Result<(), InvertError> {
    let ch = channels(input, len);
    let feed = Feed {
        channels: &ch,
        len,
        reversed,
        shift: 0,
    };
    k.run_into(&feed, 0, &[], out)
        .map_err(|Diverged(k)| OptimalInverse::diverged(k))
}

/// The circulant preconditioner of the normal equations (T. Chan / Strang type, beyond the
/// thesis): away from the record's ends GᵀW²G + λI + μΔᵀΔ is block Toeplitz with the symbol
/// S(ω) = H(ω)ᴴ W² H(ω) + λ + μ|1 − e^{−jω}|² (H the model's frequency response), so its
/// inverse on an L-point circulant grid (L ≥ N, a smooth FFT length) leaves CG only the ends
/// and the regularisation's ill-conditioning to resolve: the iterations no longer grow as λ
/// shrinks, as the record gets longer or as drives are added (the m × m symbol couples them
/// all). Applied as z = Eᵀ F⁻¹ P F E r (E: zero padding to L), which is symmetric positive
/// definite, as PCG requires.
///
/// Memory: S⁻¹ is Hermitian, so each line keeps its upper triangle only (m(m+1)/2 values), and
/// it is kept on a coarse grid of K + 1 lines (frequencies k/2K) — fine enough to resolve the
/// sharpest resonance (spacing a sixteenth of 1 − the largest pole magnitude, the resonance's
/// half-width in rad/sample) and at most a quarter of the drives' size (or 16 MiB) — then interpolated
/// linearly onto the L/2 + 1 lines of the record: a convex combination of positive definite
/// matrices, so P stays positive definite. When K reaches L/2 it is the exact circulant.
struct Circulant {
    len: usize,
    l: usize,
    m: usize,
    /// Coarse lines k = 0…K at frequency k/2K.
    k: usize,
    /// S(ω_k)⁻¹, upper triangle row by row per coarse line.
    inv: Arc<Vec<C64>>,
    fwd: Arc<dyn RealToComplex<f64>>,
    bwd: Arc<dyn ComplexToReal<f64>>,
    buf: Vec<f64>,
    scratch: Vec<C64>,
    /// One line of the m spectra, its product, and the second neighbour's product.
    x: Vec<C64>,
    col: Vec<C64>,
    col2: Vec<C64>,
    /// Per drive, 1/√d_t for the last samples t = len − 1, len − 2, … (nearest the end first):
    /// d_t = diag(A)_t / diag(C), how much less the drive's last samples reach the responses
    /// before the record ends than the circulant assumes.
    ends: Arc<Vec<Vec<f64>>>,
    /// The coarse lines the slowest pole asks for, when the memory budget held K below them.
    short: Option<usize>,
}

/// Index of (a, b), a ≤ b, in an upper triangle stored row by row.
#[inline(always)]
fn upper(m: usize, a: usize, b: usize) -> usize {
    a * m - a * (a + 1) / 2 + b
}

/// y = S x for a Hermitian S stored as its upper triangle.
#[inline(always)]
fn hermitian_mul(s: &[C64], m: usize, x: &[C64], y: &mut [C64]) {
    y.iter_mut().for_each(|v| *v = C64::new(0.0, 0.0));
    for a in 0..m {
        let row = &s[upper(m, a, a)..upper(m, a, a) + (m - a)];
        let mut acc = row[0] * x[a];
        for (o, sab) in row.iter().enumerate().skip(1) {
            let b = a + o;
            acc += *sab * x[b];
            y[b] += sab.conj() * x[a];
        }
        y[a] += acc;
    }
}

impl Circulant {
    /// z = P r for a channel-major m × len vector; `spec` holds the m spectra (m·(L/2+1)).
    fn apply_into(&mut self, r: &[f64], z: &mut [f64], spec: &mut [C64]) {
        self.spectra_of(r, spec);
        self.back_into(spec, z);
    }

    /// The first half of P r: the end-scaled drives' spectra, each line multiplied by the
    /// interpolated S⁻¹, into `spec`.
    fn spectra_of(&mut self, r: &[f64], spec: &mut [C64]) {
        let (len, m) = (self.len, self.m);
        let lines = self.l / 2 + 1;
        let spec = &mut spec[..m * lines];
        for j in 0..m {
            self.spectrum_into(
                j,
                &r[j * len..(j + 1) * len],
                &mut spec[j * lines..(j + 1) * lines],
            );
        }
        self.mix(spec);
    }

    /// The spectrum of drive `j`'s samples `r` (end-scaled, zero-padded to L) into `out`.
    fn spectrum_into(&mut self, j: usize, r: &[f64], out: &mut [C64]) {
        let len = self.len;
        self.buf[..len].copy_from_slice(r);
        for (t, f) in self.ends[j].iter().enumerate().take(len) {
            self.buf[len - 1 - t] *= f;
        }
        self.buf[len..].iter_mut().for_each(|v| *v = 0.0);
        let _ = self
            .fwd
            .process_with_scratch(&mut self.buf, out, &mut self.scratch);
    }

    /// Every line of the m spectra (row j: drive j's L/2 + 1 lines) multiplied by the
    /// interpolated S⁻¹.
    fn mix(&mut self, spec: &mut [C64]) {
        let (l, m, k) = (self.l, self.m, self.k);
        let lines = l / 2 + 1;
        let tri = m * (m + 1) / 2;
        for q in 0..lines {
            for (b, v) in self.x.iter_mut().enumerate() {
                *v = spec[b * lines + q];
            }
            // the coarse neighbours of line q and the weight of the upper one
            let t = (q * 2 * k) as f64 / l as f64;
            let c0 = (t.floor() as usize).min(k);
            let f = if c0 == k { 0.0 } else { t - c0 as f64 };
            hermitian_mul(
                &self.inv[c0 * tri..(c0 + 1) * tri],
                m,
                &self.x,
                &mut self.col,
            );
            if f > 0.0 {
                let c1 = c0 + 1;
                hermitian_mul(
                    &self.inv[c1 * tri..(c1 + 1) * tri],
                    m,
                    &self.x,
                    &mut self.col2,
                );
                for (a, v) in self.col.iter_mut().enumerate() {
                    *v = *v * (1.0 - f) + self.col2[a] * f;
                }
            }
            for (a, c) in self.col.iter().enumerate() {
                spec[a * lines + q] = *c;
            }
        }
    }

    /// The second half of P r: the spectra back to drives, end-scaled, into `z`.
    fn back_into(&mut self, spec: &mut [C64], z: &mut [f64]) {
        let (len, m) = (self.len, self.m);
        let lines = self.l / 2 + 1;
        for j in 0..m {
            self.drive_from(
                j,
                &mut spec[j * lines..(j + 1) * lines],
                &mut z[j * len..(j + 1) * len],
            );
        }
    }

    /// Drive `j`'s samples from its mixed spectrum `sj` (spent as the transform's input) into
    /// `zj`, end-scaled.
    fn drive_from(&mut self, j: usize, sj: &mut [C64], zj: &mut [f64]) {
        let (len, lines) = (self.len, sj.len());
        let norm = 1.0 / self.l as f64;
        // the DC and Nyquist lines of a real signal's spectrum are real
        sj[0].im = 0.0;
        sj[lines - 1].im = 0.0;
        let _ = self
            .bwd
            .process_with_scratch(sj, &mut self.buf, &mut self.scratch);
        for (o, v) in zj.iter_mut().zip(&self.buf[..len]) {
            *o = v * norm;
        }
        for (t, f) in self.ends[j].iter().enumerate().take(len) {
            zj[len - 1 - t] *= f;
        }
    }

    /// x = P x in x's own buffer, which it takes and gives back (channel-major m × len): the
    /// buffer grows to the m spectra (m(L + 2) reals; a mapped buffer grows where it lies) and
    /// shrinks back, so the circulant solve of a lab-size record needs one record and one
    /// drive's spectrum, not a record and the m spectra beside it. Spectrum j is written at
    /// reals j(L + 2)…, at or after drive j's samples (L + 2 > len): the spectra are taken from
    /// the last drive to the first, each drive's samples copied out before its spectrum lands,
    /// and given back from the first to the last, each spectrum copied out before its drive
    /// lands — so nothing is overwritten before it is read. The same bits as `apply_in_place`.
    fn apply_owned(&mut self, mut x: Vec<f64>) -> Vec<f64> {
        let (len, m) = (self.len, self.m);
        let lines = self.l / 2 + 1;
        let stride = 2 * lines;
        if m == 0 || len == 0 {
            return x;
        }
        x.resize(m * stride, 0.0);
        let mut line = vec![C64::new(0.0, 0.0); lines];
        let mut samples = vec![0.0; len];
        for j in (0..m).rev() {
            samples.copy_from_slice(&x[j * len..(j + 1) * len]);
            self.spectrum_into(j, &samples, &mut line);
            complexes(&mut x[j * stride..(j + 1) * stride]).copy_from_slice(&line);
        }
        self.mix(complexes(&mut x[..m * stride]));
        for j in 0..m {
            line.copy_from_slice(complexes(&mut x[j * stride..(j + 1) * stride]));
            self.drive_from(j, &mut line, &mut samples);
            x[j * len..(j + 1) * len].copy_from_slice(&samples);
        }
        x.truncate(m * len);
        x.shrink_to_fit();
        x
    }
}

/// z = P r with the preconditioner, or z = r without one.
fn precondition(pre: Option<&mut Circulant>, r: &[f64], z: &mut [f64], spec: &mut [C64]) {
    match pre {
        Some(c) => c.apply_into(r, z, spec),
        None => z[..r.len()].copy_from_slice(r),
    }
}

/// The most coarse lines of the circulant symbol (m(m + 1)/2 complex values each) for m drives
/// over records of `len` samples: the packed symbol as large as the drives themselves, or
/// 64 MiB for short records — at lab size (64 × 1.8e6) 27 600 lines, enough for poles to
/// |p| = 0.998 at the full 16 lines per resonance half-width.
fn symbol_budget(m: usize, len: usize) -> usize {
    let tri = m * (m + 1) / 2;
    ((m * len * 8).max(64 << 20) / (tri * 16).max(1)).max(64)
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

/// The smallest even smooth length ≥ n.
fn even_smooth_length(n: usize) -> usize {
    2 * smooth_length(n.div_ceil(2).max(1))
}

/// One line of the record's spectrum in the discrepancy principle: its weight in the full
/// spectrum (2 but at DC and Nyquist), |1 − e^{−jω}|², and the part of W ŷ outside H's range;
/// its (σ_i², |c_i|²) of W H and W ŷ lie in one buffer beside the lines, min(m, p) a line.
/// The most lines of the frequency response the discrepancy principle decomposes (an SVD of
/// W H each); the record's spectrum lines share the nearest one's decomposition. At 4096 lines a
/// mode of 1 % damping spans three lines or more above 0.04 × Nyquist.
pub const DISCREPANCY_LINES: usize = 4096;

struct Line {
    weight: f64,
    dd: f64,
    outside: f64,
}

/// The solve's working memory beyond its iterates: `w` (A·v, or P·r) and the scratch buffer
/// that holds a simulated response or the drives' spectra.
struct Work {
    w: Vec<f64>,
    scratch: Vec<C64>,
}

/// Most CG iterations of one end correction, and the residual reduction it stops at.
const END_CG: usize = 400;
const END_TOL: f64 = 1e-6;

/// The most the model's weighted response error over an end window of a circulant drive may
/// be, in RMS, against the weighted desired responses' RMS over the record
/// (`OptimalInverse::check_ends`): a zero drive leaves about 1 there, a right one far less; an
/// end correction that did not converge left 2000 (the 64-mass lab chain).
const END_ERROR_MULTIPLE: f64 = 2.0;

/// Where the circulant drive is corrected exactly (`OptimalInverse::end_correction`): a window
/// of `w` samples at each end of the record (the slowest pole's decay to 1e-4), each solved
/// on itself and `reach` samples beyond (the decay to 1e-8: what lies farther changes the
/// window's responses by less). A record too short for two separate windows with their reach
/// is one window, the whole record: the exact solve from the circulant drive.
struct EndPlan {
    /// (first sample, length) of each window.
    windows: Vec<(usize, usize)>,
    reach: usize,
}

impl EndPlan {
    fn new(len: usize, w: usize, reach: usize) -> EndPlan {
        let windows = if len == 0 {
            Vec::new()
        } else if len < 2 * (w + reach) {
            vec![(0, len)]
        } else {
            vec![(0, w), (len - w, w)]
        };
        EndPlan { windows, reach }
    }

    /// The samples [s0, s1) whose responses the window at `a` of `w` samples needs: its reach
    /// before it (for the state it starts in) and after it (for the adjoint).
    fn segment(&self, a: usize, w: usize, len: usize) -> (usize, usize) {
        (a.saturating_sub(self.reach), (a + w + self.reach).min(len))
    }

    /// The desired responses (p × len) over each window's segment, channel-major.
    fn copy_near_ends(&self, desired: &[f64], p: usize, len: usize) -> Vec<Vec<f64>> {
        self.windows
            .iter()
            .map(|&(a, w)| {
                let (s0, s1) = self.segment(a, w, len);
                (0..p)
                    .flat_map(|i| desired[i * len + s0..i * len + s1].iter().copied())
                    .collect()
            })
            .collect()
    }
}

impl OptimalInverse {
    /// Prepares the inversion of the stable normal model `model` over records at its fs, with
    /// G and Gᵀ applied in its state-space form.
    pub fn new(model: &StateSpace, o: &OptimalOptions) -> Result<OptimalInverse, InvertError> {
        let radius = Self::stable_normal(model)?;
        let transposed = StateSpace::new(
            model.phi().t(),
            model.c().t(),
            model.gamma().t(),
            model.d().t(),
            model.fs(),
        )?;
        let products = Products::Dense {
            fwd: Dense::new(model),
            adj: Dense::new(&transposed),
            phi: flat(model.phi()),
            gamma: flat(model.gamma()),
            c: flat(model.c()),
            d: flat(model.d()),
            n: model.states(),
        };
        Self::build(
            products,
            radius,
            model.fs(),
            model.input_names().to_vec(),
            model.output_names().to_vec(),
            o,
        )
    }

    /// Prepares the inversion of the stable normal difference-equation set `set` (as
    /// identification produces it), with G and Gᵀ applied in that form: per sample, as many
    /// multiplications as the set has coefficients — at 64 × 64, order 10, a fifth of the
    /// state-space form's (640 states). The state-space form is built only for the poles.
    pub fn from_arx(set: &ArxSet, o: &OptimalOptions) -> Result<OptimalInverse, InvertError> {
        if set.kind.is_inverse() || set.advance() != 0 {
            return Err(InvertError::Invalid(
                "the optimal inversion needs a normal model (responses from drives), not an \
                 inverse model: identify one with ident::arx(u, y, #{kind: \"normal\"})"
                    .into(),
            ));
        }
        let (ss, _) = set.to_state_space()?;
        let radius = Self::stable_normal(&ss)?;
        let fwd = set.kernel()?;
        let (state, input) = fwd.adjoint();
        Self::build(
            Products::Arx { fwd, state, input },
            radius,
            set.fs,
            set.inputs.clone(),
            set.outputs.clone(),
            o,
        )
    }

    /// The largest pole magnitude of a normal, stable model.
    fn stable_normal(model: &StateSpace) -> Result<f64, InvertError> {
        if model.kind().is_inverse() {
            return Err(InvertError::Invalid(
                "the optimal inversion needs a normal model (responses from drives), not an \
                 inverse model: identify one with ident::arx(u, y, #{kind: \"normal\"})"
                    .into(),
            ));
        }
        let radius = spectral_radius(&model.poles()?);
        if radius.is_nan() || radius >= 1.0 {
            return Err(InvertError::Invalid(format!(
                "the optimal inversion simulates the model over the record; an unstable normal \
                 model (largest pole magnitude {radius:.6}) cannot be simulated — identify a \
                 stable one"
            )));
        }
        Ok(radius)
    }

    fn build(
        products: Products,
        radius: f64,
        fs: f64,
        drives: Vec<String>,
        responses: Vec<String>,
        o: &OptimalOptions,
    ) -> Result<OptimalInverse, InvertError> {
        let (m, p) = (drives.len(), responses.len());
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
        for v in &o.noise {
            check("noise", *v)?;
        }
        if !o.noise.is_empty() {
            per_channel(&o.noise, p, "noise values", "response").map_err(InvertError::Invalid)?;
        }
        if !(o.tol > 0.0 && o.tol < 1.0) {
            return Err(InvertError::Invalid(format!(
                "tol {} must lie in (0, 1)",
                o.tol
            )));
        }
        if o.max_cg == 0 && (!o.precondition || !o.bounds.is_empty()) {
            return Err(InvertError::Invalid(format!(
                "max_cg 0 (the circulant solve) needs the preconditioner and no drive bounds{}; \
                 give max_cg ≥ 1",
                if o.precondition {
                    " (the bounds need projected-gradient iterations)"
                } else {
                    " (precondition is false)"
                }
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
            products: Arc::new(products),
            radius,
            m,
            p,
            fs,
            drives,
            responses,
            options: o.clone(),
            w2: w.iter().map(|v| v * v).collect(),
            scale: 1.0,
            coarse: None,
            symbols: Arc::default(),
        };
        inv.scale = inv.largest_eigenvalue(&inv.w2, 256)?;
        Ok(inv)
    }

    /// True when G and Gᵀ run the difference equations (`from_arx`), false for the state-space
    /// form.
    pub fn is_structured(&self) -> bool {
        matches!(*self.products, Products::Arx { .. })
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
        inv.scale = inv.largest_eigenvalue(&inv.w2, 256)?;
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
        let mut y = vec![0.0; self.p * len];
        // a stable model from rest on finite drives stays finite; NaN in, NaN out
        let _ = self.forward_into(u, len, &mut y);
        y
    }

    /// Gᵀ e: the adjoint, the transposed system run backwards in time (state space:
    /// λ_k = Φᵀλ_{k+1} + Cᵀe_k, (Gᵀe)_k = Dᵀe_k + Γᵀλ_{k+1}; difference equations: see
    /// `Structured::adjoint`).
    pub fn adjoint(&self, e: &[f64], len: usize) -> Vec<f64> {
        let size = self.m.max(self.p) * len;
        let mut out = vec![0.0; size];
        let mut scratch = vec![C64::new(0.0, 0.0); size.div_ceil(2)];
        reals(&mut scratch)[..self.p * len].copy_from_slice(&e[..self.p * len]);
        let _ = self.adjoint_of_scratch(len, &mut out, &mut scratch);
        out.truncate(self.m * len);
        out
    }

    /// y (p × len) = G u.
    fn forward_into(&self, u: &[f64], len: usize, y: &mut [f64]) -> Result<(), InvertError> {
        match &*self.products {
            Products::Dense { fwd, .. } => {
                let ch = channels(&u[..self.m * len], len);
                let feed = Feed {
                    channels: &ch,
                    len,
                    reversed: false,
                    shift: 0,
                };
                fwd.run_into(&feed, 0, None, y);
                Ok(())
            }
            Products::Arx { fwd, .. } => run_structured(fwd, &u[..self.m * len], len, false, y),
        }
    }

    fn diverged(k: usize) -> InvertError {
        InvertError::Invalid(format!(
            "the model's simulation left the finite numbers at sample {k}: the drives or the \
             desired responses hold values that are not finite, or are beyond ±1e300"
        ))
    }

    /// `out[..m·len]` = Gᵀ e with e = `scratch` (as reals, the first p·len); `out` holds
    /// max(m, p)·len values, and both buffers are overwritten.
    fn adjoint_of_scratch(
        &self,
        len: usize,
        out: &mut [f64],
        scratch: &mut [C64],
    ) -> Result<(), InvertError> {
        let (m, p) = (self.m, self.p);
        let y = reals(scratch);
        match &*self.products {
            Products::Dense { adj, .. } => {
                dense_adjoint(adj, &y[..p * len], len, &mut out[..m * len])
            }
            Products::Arx { state, input, .. } => {
                // z = 𝒜^{-T} e into `out`, then ℬ^T z into the scratch and back
                run_structured(state, &y[..p * len], len, true, &mut out[..p * len])?;
                run_structured(input, &out[..p * len], len, true, &mut y[..m * len])?;
                out[..m * len].copy_from_slice(&y[..m * len]);
            }
        }
        Ok(())
    }

    /// Gᵀ y for y (channel-major p × len, already weighted) taken by value: the result is
    /// written in y's own buffer where the products allow (the difference equations: z = 𝒜^{-T}y
    /// into a second buffer, then ℬ^T z back into y's), so that y and Gᵀy are never two
    /// buffers beside a third.
    fn adjoint_owned(&self, mut y: Vec<f64>, len: usize) -> Result<Vec<f64>, InvertError> {
        let (m, p) = (self.m, self.p);
        match &*self.products {
            Products::Dense { adj, .. } => {
                let mut out = vec![0.0; m * len];
                dense_adjoint(adj, &y[..p * len], len, &mut out);
                Ok(out)
            }
            Products::Arx { state, input, .. } => {
                let mut z = vec![0.0; p * len];
                run_structured(state, &y[..p * len], len, true, &mut z)?;
                y.resize(m * len, 0.0);
                run_structured(input, &z, len, true, &mut y)?;
                Ok(y)
            }
        }
    }

    /// Working memory for records of `len` samples: `w` of max(m, p)·len values and a scratch
    /// buffer for a response or, with the preconditioner of fine length `l`, the m spectra.
    fn work(&self, len: usize, l: Option<usize>) -> Work {
        let size = self.m.max(self.p) * len;
        let spectra = l.map_or(0, |l| self.m * (l / 2 + 1));
        Work {
            w: vec![0.0; size],
            scratch: vec![C64::new(0.0, 0.0); spectra.max(size.div_ceil(2))],
        }
    }

    /// `work.w[..m·len]` = Gᵀ W² y_d, the right-hand side of the normal equations.
    fn normal_rhs(
        &self,
        desired: &[f64],
        w2: &[f64],
        len: usize,
        work: &mut Work,
    ) -> Result<(), InvertError> {
        reals(&mut work.scratch)[..self.p * len].copy_from_slice(desired);
        self.weighted_adjoint(w2, len, work)
    }

    /// `work.w[..m·len]` = Gᵀ W² y with y the first p·len reals of the scratch buffer.
    fn weighted_adjoint(&self, w2: &[f64], len: usize, work: &mut Work) -> Result<(), InvertError> {
        let y = &mut reals(&mut work.scratch)[..self.p * len];
        for (i, w) in w2.iter().enumerate() {
            y[i * len..(i + 1) * len].iter_mut().for_each(|x| *x *= w);
        }
        self.adjoint_of_scratch(len, &mut work.w, &mut work.scratch)
    }

    /// `work.w[..m·len]` = Gᵀ W² G v.
    fn gram_into(
        &self,
        w2: &[f64],
        v: &[f64],
        len: usize,
        work: &mut Work,
    ) -> Result<(), InvertError> {
        self.forward_into(v, len, &mut reals(&mut work.scratch)[..self.p * len])?;
        self.weighted_adjoint(w2, len, work)
    }

    /// `work.w[..m·len]` = (Gᵀ W² G + λI + μΔᵀΔ) v, λ and μ scaled by `scale`.
    fn apply_a_into(
        &self,
        w2: &[f64],
        scale: f64,
        v: &[f64],
        len: usize,
        work: &mut Work,
    ) -> Result<(), InvertError> {
        self.gram_into(w2, v, len, work)?;
        let a = &mut work.w;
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
        Ok(())
    }

    /// `apply_a_into`, as a new vector (for the bounded method, which keeps several).
    fn apply_a(
        &self,
        w2: &[f64],
        scale: f64,
        v: &[f64],
        len: usize,
        work: &mut Work,
    ) -> Result<Vec<f64>, InvertError> {
        self.apply_a_into(w2, scale, v, len, work)?;
        Ok(work.w[..self.m * len].to_vec())
    }

    /// The largest eigenvalue of Gᵀ W² G by power iteration on a record of `len` samples.
    fn largest_eigenvalue(&self, w2: &[f64], len: usize) -> Result<f64, InvertError> {
        let mut v: Vec<f64> = (0..self.m * len)
            .map(|i| 1.0 + ((i * 7919) % 13) as f64 / 13.0)
            .collect();
        let mut work = self.work(len, None);
        let mut lam = 0.0;
        for _ in 0..30 {
            let nv = dot(&v, &v).sqrt();
            if nv == 0.0 {
                return Ok(1.0);
            }
            v.iter_mut().for_each(|x| *x /= nv);
            self.gram_into(w2, &v, len, &mut work)?;
            let a = &work.w[..self.m * len];
            lam = dot(&v, a);
            v.copy_from_slice(a);
        }
        Ok(if lam > 0.0 { lam } else { 1.0 })
    }

    /// W² and the eigenvalue scale for inverting `desired`: the fixed weights, or 1 / RMS per
    /// channel when none were given.
    fn weights_for(&self, desired: &[f64], len: usize) -> Result<(Vec<f64>, f64), InvertError> {
        if !self.options.weights.is_empty() || len == 0 {
            return Ok((self.w2.clone(), self.scale));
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
            return Ok((self.w2.clone(), self.scale));
        }
        let scale = self.largest_eigenvalue(&w2, 256)?;
        Ok((w2, scale))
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
        // a drive within the bounds is handed on as it is, without a copy
        let len = drive.len();
        let within = (0..self.m.min(drive.channels())).all(|j| {
            self.bounds_of(j).is_none_or(|(lo, hi)| {
                drive.data()[j * len..(j + 1) * len]
                    .iter()
                    .all(|v| (lo..=hi).contains(v))
            })
        });
        if within {
            return Ok((drive.clone(), 0));
        }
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
    ///
    /// Memory (unbounded): besides `desired`, the drive, the residual and the search direction
    /// (m × len each), one product buffer (max(m, p) × len) and one scratch buffer that holds a
    /// simulated response or the m drive spectra (≈ one record); the preconditioner's symbol is
    /// capped at a quarter of the drives' size. Progress goes to `crate::progress` as
    /// "invert::optimal", in per cent of the digits of `tol` gained.
    pub fn solve_within(
        &self,
        desired: &[f64],
        len: usize,
        base: Option<&[f64]>,
    ) -> Result<(Vec<f64>, Solve), InvertError> {
        if !self.options.noise.is_empty() {
            let lambda = self
                .discrepancy_lambda(desired, len)?
                .max(self.options.lambda);
            return self.with_lambda(lambda).solve_within(desired, len, base);
        }
        let (m, p) = (self.m, self.p);
        if let Some(b) = base {
            if b.len() != m * len {
                return Err(InvertError::Invalid(format!(
                    "the base drive has {} values, not {m} drives × {len} samples",
                    b.len(),
                )));
            }
        }
        if desired.len() != p * len {
            return Err(InvertError::Invalid(format!(
                "the desired responses have {} values, not {p} responses × {len} samples",
                desired.len()
            )));
        }
        let (w2, scale) = self.weights_for(desired, len)?;
        let (w2, scale) = (&w2[..], scale);
        if self.options.max_cg == 0 && self.options.precondition && len > 0 {
            return self.circulant_drive(desired.to_vec(), len, w2, scale);
        }
        let mut pre = if self.options.precondition && len > 0 {
            Some(self.circulant(w2, scale, len, self.coarse)?)
        } else {
            None
        };
        let mut work = self.work(len, pre.as_ref().map(|c| c.l));
        // b = Gᵀ W² y_d, into the residual
        self.normal_rhs(desired, w2, len, &mut work)?;
        let mut r = work.w[..m * len].to_vec();
        let bn = dot(&r, &r).sqrt();
        let mut u = vec![0.0; m * len];
        if bn == 0.0 || !bn.is_finite() {
            if !bn.is_finite() {
                return Err(Self::diverged(0));
            }
            return Ok((
                u,
                Solve {
                    iterations: 0,
                    residual: 0.0,
                    lambda: self.options.lambda,
                    grid: None,
                },
            ));
        }
        // conjugate gradients on A u = b, preconditioned by the circulant symbol's inverse;
        // `work.w` holds z = P r, then A q, then z again
        let tol = self.options.tol;
        let told = |rr: f64, best: &mut usize| {
            // per cent of the digits from 1 down to tol
            let gained = ((rr.sqrt() / bn).max(1e-300).ln() / tol.ln()).clamp(0.0, 1.0);
            let pc = (100.0 * gained).floor() as usize;
            if pc > *best {
                *best = pc;
            }
            crate::progress::tell("invert::optimal", *best, 100);
        };
        let mut shown = 0;
        precondition(pre.as_mut(), &r, &mut work.w, &mut work.scratch);
        let mut q = work.w[..m * len].to_vec();
        let mut rz = dot(&r, &q);
        let mut rr = dot(&r, &r);
        told(rr, &mut shown);
        let mut it = 0;
        while it < self.options.max_cg && rr.sqrt() > tol * bn {
            self.apply_a_into(w2, scale, &q, len, &mut work)?;
            let aq = &work.w[..m * len];
            let qaq = dot(&q, aq);
            if qaq.is_nan() || qaq <= 0.0 || rz <= 0.0 {
                break;
            }
            let alpha = rz / qaq;
            for k in 0..u.len() {
                u[k] += alpha * q[k];
                r[k] -= alpha * aq[k];
            }
            rr = dot(&r, &r);
            precondition(pre.as_mut(), &r, &mut work.w, &mut work.scratch);
            let z = &work.w[..m * len];
            let rz2 = dot(&r, z);
            let beta = rz2 / rz;
            rz = rz2;
            for k in 0..q.len() {
                q[k] = z[k] + beta * q[k];
            }
            it += 1;
            told(rr, &mut shown);
        }
        drop(q);
        if self.options.bounds.is_empty() {
            crate::progress::tell("invert::optimal", 100, 100);
            return Ok((
                u,
                Solve {
                    iterations: it,
                    residual: rr.sqrt() / bn,
                    lambda: self.options.lambda,
                    grid: None,
                },
            ));
        }
        // the box: an active-set method from the clipped unbounded solution, with b = Gᵀ W² y_d
        // again (the residual was spent on the unbounded solve)
        let _ = self.project(&mut u, len, base);
        self.normal_rhs(desired, w2, len, &mut work)?;
        let b = work.w[..m * len].to_vec();
        drop(r);
        let (u, used, res) = self.bounded(w2, scale, &b, bn, u, pre.as_mut(), len, base, work)?;
        crate::progress::tell("invert::optimal", 100, 100);
        Ok((
            u,
            Solve {
                iterations: it + used,
                residual: res,
                lambda: self.options.lambda,
                grid: None,
            },
        ))
    }

    /// `solve` of a record it takes by value. The circulant solve (max_cg 0, no bounds) then
    /// works in the record's own buffer: W² y_d in place, Gᵀ W² y_d beside it (two records at
    /// most, for the adjoint's first half), then S⁻¹ in that one buffer, then the end
    /// corrections on windows of the record's ends — a lab-size correction in two records
    /// where `solve` needs three. The same bits as `solve`. Every other solve is `solve`'s.
    pub fn solve_owned(
        &self,
        desired: Vec<f64>,
        len: usize,
    ) -> Result<(Vec<f64>, Solve), InvertError> {
        if !self.options.noise.is_empty() {
            let lambda = self
                .discrepancy_lambda(&desired, len)?
                .max(self.options.lambda);
            return self.with_lambda(lambda).solve_owned(desired, len);
        }
        let p = self.p;
        let circulant_solve = self.options.max_cg == 0
            && self.options.precondition
            && self.options.bounds.is_empty()
            && len > 0;
        if !circulant_solve {
            return self.solve_within(&desired, len, None);
        }
        if desired.len() != p * len {
            return Err(InvertError::Invalid(format!(
                "the desired responses have {} values, not {p} responses × {len} samples",
                desired.len()
            )));
        }
        let (w2, scale) = self.weights_for(&desired, len)?;
        self.circulant_drive(desired, len, &w2, scale)
    }

    /// Samples for the model's slowest pole to decay to `level` (at least 16).
    fn decay_to(&self, level: f64) -> usize {
        let r = self.radius.clamp(1e-3, 1.0 - 1e-9);
        ((level.ln() / r.ln()).ceil() as usize).max(16)
    }

    /// The circulant solve of `desired` (channel-major p × len, taken by value), with the
    /// weights `w2`: u = S⁻¹ Gᵀ W² y_d, then the exact end corrections (`end_correction`).
    ///
    /// The record is solved as the circle of the record preceded by `pre` samples of rest (the
    /// slowest pole's decay to 1e-8), and b = Gᵀ W² y_d is the adjoint over that whole circle:
    /// before the record starts b is the adjoint's continuation, not zero. With b zero there
    /// the right-hand side is not the circle's own (T u_true ≠ 0 before the start, T the
    /// Toeplitz normal matrix), and S⁻¹ — of size 1/λ near a transmission zero on the unit
    /// circle, such as the sampling zero at z = −1 of a displacement or force response —
    /// turned that mismatch into drives 1e4–1e6 × the true one in the record's first samples
    /// (a 6-mass chain with |p| = 0.998). The same bits as before for everything else: the
    /// buffer is shifted in place, so the circulant solve still needs two records.
    fn circulant_drive(
        &self,
        desired: Vec<f64>,
        len: usize,
        w2: &[f64],
        scale: f64,
    ) -> Result<(Vec<f64>, Solve), InvertError> {
        let (m, p) = (self.m, self.p);
        if desired.len() != p * len {
            return Err(InvertError::Invalid(format!(
                "the desired responses have {} values, not {p} responses × {len} samples",
                desired.len()
            )));
        }
        let plan = EndPlan::new(len, self.decay_to(1e-4) + 64, self.decay_to(1e-8) + 64);
        // the end corrections need the desired responses near the ends: copied out before the
        // buffer becomes the drives
        let near_ends = plan.copy_near_ends(&desired, p, len);
        // the weighted desired responses' RMS over the record, the scale of the end check
        let size = ((0..p)
            .map(|i| {
                w2[i]
                    * desired[i * len..(i + 1) * len]
                        .iter()
                        .map(|v| v * v)
                        .sum::<f64>()
            })
            .sum::<f64>()
            / (p * len).max(1) as f64)
            .sqrt();
        let pre = plan.reach;
        let lp = len + pre;
        let mut y = desired;
        y.resize(p * lp, 0.0);
        for i in (0..p).rev() {
            y.copy_within(i * len..(i + 1) * len, i * lp + pre);
            y[i * lp..i * lp + pre].iter_mut().for_each(|v| *v = 0.0);
            y[i * lp + pre..(i + 1) * lp]
                .iter_mut()
                .for_each(|v| *v *= w2[i]);
        }
        let b = self.adjoint_owned(y, lp)?;
        if !b[..m * lp].iter().all(|v| v.is_finite()) {
            return Err(Self::diverged(0));
        }
        let circ = self.circulant(w2, scale, lp, self.coarse)?;
        let grid = circ.short.map(|want| (circ.k, want));
        let mut u = { circ }.apply_owned(b);
        for j in 0..m {
            u.copy_within(j * lp + pre..j * lp + pre + len, j * len);
        }
        u.truncate(m * len);
        u.shrink_to_fit();
        crate::progress::tell("invert::optimal", 50, 100);
        let iterations = self.end_correction(&mut u, len, &plan, &near_ends, w2, scale)?;
        self.check_ends(&u, len, &plan, &near_ends, w2, size, iterations)?;
        crate::progress::tell("invert::optimal", 100, 100);
        Ok((
            u,
            Solve {
                iterations,
                residual: f64::NAN,
                lambda: self.options.lambda,
                grid,
            },
        ))
    }

    /// Refuses a circulant drive whose end windows leave the model a weighted response error
    /// (RMS over the window) above `END_ERROR_MULTIPLE` × `size`, the weighted desired
    /// responses' RMS over the record: what an end correction that did not converge leaves (a
    /// 64-mass chain at |p| = 0.998: end peaks of 47 700 against the true drive's 4, η on the
    /// model 2e5 %). A drive of one window (the whole record) is the exact solve and passes.
    #[allow(clippy::too_many_arguments)]
    fn check_ends(
        &self,
        u: &[f64],
        len: usize,
        plan: &EndPlan,
        near_ends: &[Vec<f64>],
        w2: &[f64],
        size: f64,
        iterations: usize,
    ) -> Result<(), InvertError> {
        if plan.windows.len() < 2 {
            return Ok(());
        }
        let m = self.m;
        for (&(a, w), yd) in plan.windows.iter().zip(near_ends) {
            let (s0, s1) = plan.segment(a, w, len);
            let ls = s1 - s0;
            let mut useg = vec![0.0; m * ls];
            for j in 0..m {
                useg[j * ls..(j + 1) * ls].copy_from_slice(&u[j * len + s0..j * len + s1]);
            }
            if let Some(k) = useg.iter().position(|v| !v.is_finite()) {
                return Err(Self::diverged(s0 + k % ls));
            }
            let y = self.forward(&useg, ls);
            let off = a - s0;
            let mut sum = 0.0;
            for (i, wi) in w2.iter().enumerate() {
                for t in off..off + w {
                    sum += wi * (yd[i * ls + t] - y[i * ls + t]).powi(2);
                }
            }
            let rms = (sum / (self.p * w).max(1) as f64).sqrt();
            if rms.is_nan() || rms > END_ERROR_MULTIPLE * size {
                let which = if a == 0 { "first" } else { "last" };
                return Err(InvertError::Invalid(format!(
                    "the circulant solve's drive leaves the model a response error over the \
                     record's {which} {w} samples of {} × the desired responses' RMS (weighted; \
                     at most {END_ERROR_MULTIPLE} ×): the exact solve of the record's ends did \
                     not converge ({iterations} CG iterations; slowest pole |p| = {:.5}), and \
                     such a drive is not handed on — solve with max_cg ≥ 1 (conjugate gradients \
                     over the whole record)",
                    crate::human::sig3(rms / size.max(f64::MIN_POSITIVE)),
                    self.radius
                )));
            }
        }
        Ok(())
    }

    /// The exact end corrections of a circulant drive `u`: the drive is replaced, over a
    /// window at each end of the record (`EndPlan`), by the exact solution of the normal
    /// equations there with the rest of the drive held — A_EE δ = (b − A u)_E, solved by
    /// conjugate gradients preconditioned by the window's own circulant, on records of the
    /// window and the slowest pole's reach only (a lab-size record's ends cost a few per cent
    /// of one product per iteration).
    ///
    /// Why: the circle does not know that the record ends — the normal matrix of a finite
    /// record lacks, in its last rows, the responses after the end (A = T − ΨᵀQΨ, a rank of
    /// the model's states), so S⁻¹ b answers a different problem there, and at the sampling
    /// zero near Nyquist it answers it with gain 1/λ: the drive's last samples were 1e4–1e6 ×
    /// the true drive on a lightly damped chain, and one norm-optimal correction on such a
    /// drive took η from 0.7 % to 800 %. After the correction the drive is the finite
    /// problem's within the interior's circulant accuracy. Returns the CG iterations used.
    fn end_correction(
        &self,
        u: &mut [f64],
        len: usize,
        plan: &EndPlan,
        near_ends: &[Vec<f64>],
        w2: &[f64],
        scale: f64,
    ) -> Result<usize, InvertError> {
        let m = self.m;
        let (lam, mu) = (self.options.lambda * scale, self.options.mu * scale);
        let mut used = 0;
        for (wi, (&(a, w), yd)) in plan.windows.iter().zip(near_ends).enumerate() {
            // the residual over the window: Gᵀ W² (y_d − G u) on the segment around it
            let (s0, s1) = plan.segment(a, w, len);
            let ls = s1 - s0;
            let mut useg = vec![0.0; m * ls];
            for j in 0..m {
                useg[j * ls..(j + 1) * ls].copy_from_slice(&u[j * len + s0..j * len + s1]);
            }
            let mut res = self.forward(&useg, ls);
            for (i, wi2) in w2.iter().enumerate() {
                for t in 0..ls {
                    res[i * ls + t] = wi2 * (yd[i * ls + t] - res[i * ls + t]);
                }
            }
            let g = self.adjoint(&res, ls);
            drop(res);
            let off = a - s0;
            let mut r = vec![0.0; m * w];
            for j in 0..m {
                let uj = &u[j * len..(j + 1) * len];
                for t in 0..w {
                    let at = a + t;
                    let mut v = g[j * ls + off + t] - lam * uj[at];
                    if mu > 0.0 {
                        if at >= 1 {
                            v -= mu * (uj[at] - uj[at - 1]);
                        }
                        if at + 1 < len {
                            v += mu * (uj[at + 1] - uj[at]);
                        }
                    }
                    r[j * w + t] = v;
                }
            }
            drop((g, useg));
            // A_EE δ: δ on the window, zero after it, run over the window and its reach
            let lw = (a + w + plan.reach).min(len) - a;
            let mut work = self.work(lw, None);
            let mut v = vec![0.0; m * lw];
            let mut apply = |d: &[f64], out: &mut [f64]| -> Result<(), InvertError> {
                for j in 0..m {
                    v[j * lw..j * lw + w].copy_from_slice(&d[j * w..(j + 1) * w]);
                }
                self.apply_a_into(w2, scale, &v, lw, &mut work)?;
                for j in 0..m {
                    out[j * w..(j + 1) * w].copy_from_slice(&work.w[j * lw..j * lw + w]);
                    if a > 0 && mu > 0.0 {
                        // the window's first sample has a neighbour before it (δ = 0 there)
                        out[j * w] += mu * d[j * w];
                    }
                }
                Ok(())
            };
            let mut pre = self.fresh_circulant(w2, scale, w, a + w == len)?;
            let mut spec = vec![C64::new(0.0, 0.0); m * (pre.l / 2 + 1)];
            let r0 = dot(&r, &r).sqrt();
            if r0 == 0.0 || !r0.is_finite() {
                if !r0.is_finite() {
                    return Err(Self::diverged(a));
                }
                continue;
            }
            let mut delta = vec![0.0; m * w];
            let mut z = vec![0.0; m * w];
            pre.apply_into(&r, &mut z, &mut spec);
            let mut q = z.clone();
            let mut aq = vec![0.0; m * w];
            let mut rz = dot(&r, &z);
            let mut it = 0;
            while it < END_CG && dot(&r, &r).sqrt() > END_TOL * r0 {
                apply(&q, &mut aq)?;
                let qaq = dot(&q, &aq);
                if qaq.is_nan() || qaq <= 0.0 || rz <= 0.0 {
                    break;
                }
                let alpha = rz / qaq;
                for k in 0..delta.len() {
                    delta[k] += alpha * q[k];
                    r[k] -= alpha * aq[k];
                }
                pre.apply_into(&r, &mut z, &mut spec);
                let rz2 = dot(&r, &z);
                let beta = rz2 / rz;
                rz = rz2;
                for k in 0..q.len() {
                    q[k] = z[k] + beta * q[k];
                }
                it += 1;
                crate::progress::tell(
                    "invert::optimal",
                    50 + (25 * wi + (25 * it) / END_CG).min(49),
                    100,
                );
            }
            used += it;
            for j in 0..m {
                for t in 0..w {
                    u[j * len + a + t] += delta[j * w + t];
                }
            }
        }
        Ok(used)
    }

    /// λ (relative, as `OptimalOptions::lambda`) for `desired` by Morozov's discrepancy
    /// principle: the λ whose drive leaves a weighted misfit ‖W(y_d − G u_λ)‖² equal to what the
    /// noise alone would leave, N Σ_i w_i² σ_i² (σ_i the `noise` RMS of response i) — fitting
    /// closer would invert the noise into the drive, fitting less would leave signal. The misfit
    /// is evaluated on the circulant approximation of the problem, line by line of the record's
    /// spectrum: with W H(ω_q) = U Σ Vᴴ and c = Uᴴ W ŷ_q it is Σ_i (ρ/(σ_i² + ρ))² |c_i|² plus
    /// what lies outside H's range, ρ = λ + μ|1 − e^{−jω_q}|² (scaled), which rises with λ:
    /// bisection in log λ over 1e-14…1. On the two-mass system of sec. 7.5 (both inverses
    /// unstable) at noise of 0.1–10 % of the responses' RMS it lands within a factor 2.1 of the
    /// λ that a sweep finds best for the drive's error. (Generalised cross-validation, which
    /// needs no noise estimate, chose 4–8 × too small a λ there, 4600 × at 0.1 %.)
    pub fn discrepancy_lambda(&self, desired: &[f64], len: usize) -> Result<f64, InvertError> {
        self.discrepancy_lambda_on(desired, len, DISCREPANCY_LINES)
    }

    /// `discrepancy_lambda` with the frequency response decomposed on at most `max_lines`
    /// lines.
    fn discrepancy_lambda_on(
        &self,
        desired: &[f64],
        len: usize,
        max_lines: usize,
    ) -> Result<f64, InvertError> {
        let (m, p) = (self.m, self.p);
        if desired.len() != p * len || len < 4 {
            return Err(InvertError::Invalid(format!(
                "the discrepancy principle needs the desired responses, {p} × at least 4 \
                 samples; got {} values for {len} samples",
                desired.len()
            )));
        }
        let noise = per_channel(&self.options.noise, p, "noise values", "response")
            .map_err(InvertError::Invalid)?;
        let (w2, scale) = self.weights_for(desired, len)?;
        let target = len as f64 * w2.iter().zip(&noise).map(|(w, s)| w * s * s).sum::<f64>();
        let l = even_smooth_length(len);
        let k = l / 2;
        let fft = RealFftPlanner::<f64>::new().plan_fft_forward(l);
        let mut buf = vec![0.0; l];
        let mut spec = vec![vec![C64::new(0.0, 0.0); k + 1]; p];
        for i in 0..p {
            let w = w2[i].sqrt();
            buf.iter_mut().for_each(|v| *v = 0.0);
            for (b, d) in buf.iter_mut().zip(&desired[i * len..(i + 1) * len]) {
                *b = w * d;
            }
            let _ = fft.process(&mut buf, &mut spec[i]);
        }
        let r = m.min(p);
        // the frequency response is decomposed on at most DISCREPANCY_LINES lines; every line
        // of the record's spectrum takes the decomposition of the nearest of them
        let kc = k.min(max_lines.max(1));
        let owner = |q: usize| (2 * q * kc + k) / (2 * k);
        let mu = self.options.mu * scale;
        // with μ = 0, ρ is the same on every line and the projections can be summed per
        // decomposed line (memory ∝ its lines, not the record's); with μ > 0 they are kept per
        // line of the record
        let per_line = mu > 0.0;
        let mut lines: Vec<Line> = Vec::with_capacity(if per_line { k + 1 } else { kc + 1 });
        let mut svs: Vec<(f64, f64)> = Vec::with_capacity(lines.capacity() * r);
        let mut failed = None;
        let mut wh = vec![C64::new(0.0, 0.0); p * m];
        let mut q = 0usize;
        let mut agg = vec![0.0; r];
        self.frequency_response(kc, 1 << 22, &mut |c, h| {
            if failed.is_some() {
                return;
            }
            for i in 0..p {
                let w = w2[i].sqrt();
                for j in 0..m {
                    wh[i * m + j] = h[i * m + j] * w;
                }
            }
            let mat = faer::MatRef::from_row_major_slice(&wh, p, m);
            let Ok(d) = mat.thin_svd() else {
                failed = Some(c);
                return;
            };
            let u = d.U();
            let s2: Vec<f64> = (0..r).map(|i| d.S()[i].re.powi(2)).collect();
            agg.iter_mut().for_each(|v| *v = 0.0);
            let mut outside = 0.0;
            while q <= k && owner(q) == c {
                let total: f64 = (0..p).map(|i| spec[i][q].norm_sqr()).sum();
                let weight = if q == 0 || q == k { 1.0 } else { 2.0 };
                let mut inside = 0.0;
                let mut here = Vec::with_capacity(if per_line { r } else { 0 });
                for (col, a) in agg.iter_mut().enumerate() {
                    let proj: C64 = (0..p).map(|i| u[(i, col)].conj() * spec[i][q]).sum();
                    let c2 = proj.norm_sqr();
                    inside += c2;
                    if per_line {
                        here.push((s2[col], c2));
                    } else {
                        *a += weight * c2;
                    }
                }
                if per_line {
                    svs.extend(here);
                    let w = std::f64::consts::PI * q as f64 / k as f64;
                    lines.push(Line {
                        weight,
                        dd: (C64::new(1.0, 0.0) - C64::new(0.0, -w).exp()).norm_sqr(),
                        outside: (total - inside).max(0.0),
                    });
                } else {
                    outside += weight * (total - inside).max(0.0);
                }
                q += 1;
            }
            if !per_line {
                svs.extend(s2.iter().zip(&agg).map(|(a, b)| (*a, *b)));
                lines.push(Line {
                    weight: 1.0,
                    dd: 0.0,
                    outside,
                });
            }
        })?;
        if let Some(q) = failed {
            return Err(InvertError::Invalid(format!(
                "the discrepancy principle: the SVD of the frequency response failed at line {q} \
                 of {kc}"
            )));
        }
        // ‖W(y_d − G u_λ)‖², by Parseval from the L-point spectrum
        let misfit = |lam_rel: f64| -> f64 {
            let rho0 = lam_rel * scale;
            let mut res = 0.0;
            for (line, sv) in lines.iter().zip(svs.chunks(r.max(1))) {
                let rho = rho0 + mu * line.dd;
                let mut rl = line.outside;
                for (s2, c2) in sv {
                    let f = rho / (s2 + rho);
                    rl += f * f * c2;
                }
                res += line.weight * rl;
            }
            res / l as f64
        };
        let (mut a, mut b) = ((1e-14f64).ln(), 0.0f64);
        if misfit(1.0) <= target {
            return Ok(1.0);
        }
        if misfit(1e-14) >= target {
            return Ok(1e-14);
        }
        for _ in 0..60 {
            let mid = 0.5 * (a + b);
            if misfit(mid.exp()) < target {
                a = mid;
            } else {
                b = mid;
            }
        }
        Ok((0.5 * (a + b)).exp())
    }

    /// A copy with λ fixed to `lambda` (relative) and no noise: what a solve with the
    /// discrepancy principle runs once it has chosen λ.
    fn with_lambda(&self, lambda: f64) -> OptimalInverse {
        let mut inv = self.clone();
        inv.options.lambda = lambda;
        inv.options.noise.clear();
        inv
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
        mut work: Work,
    ) -> Result<(Vec<f64>, usize, f64), InvertError> {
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
        let mut au = self.apply_a(w2, scale, &u, len, &mut work)?;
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
            precondition(pre.as_deref_mut(), &r, &mut z, &mut work.scratch);
            mask(&mut z);
            let mut p = z.clone();
            let mut rz = dot(&r, &z);
            for _ in 0..50 {
                if used >= budget || rz <= 0.0 {
                    break;
                }
                let mut ap = self.apply_a(w2, scale, &p, len, &mut work)?;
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
                precondition(pre.as_deref_mut(), &r, &mut z, &mut work.scratch);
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
                let aut = self.apply_a(w2, scale, &ut, len, &mut work)?;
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
                let aut = self.apply_a(w2, scale, &ut, len, &mut work)?;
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
        Ok((u, used, res))
    }

    /// The frequency response H(ω_k), ω_k = πk/K for k = 0…K, p × m row-major per line (for the
    /// preconditioner's symbol). Difference equations: H = A(ω)⁻¹ B(ω) with
    /// A(ω) = A0 − Σ_l M_l e^{−jωl} and B(ω) = Σ_s B_s e^{−jωs}, exact. State space: the FFT of
    /// the impulse response h_0 = D, h_k = C Φ^{k−1} Γ (run until the state has decayed to
    /// 1e-13 of its peak, at most `cap` samples) folded onto 2K samples — the exact DTFT at
    /// those frequencies of the response so far.
    /// Each line goes to `each(line, H)` in turn.
    fn frequency_response(
        &self,
        k: usize,
        cap: usize,
        each: &mut dyn FnMut(usize, &[C64]),
    ) -> Result<(), InvertError> {
        let (m, p) = (self.m, self.p);
        let zero = C64::new(0.0, 0.0);
        match &*self.products {
            Products::Arx { fwd, .. } => {
                let (ms, bs, minv) = fwd.blocks();
                let a0: Vec<f64> = match minv {
                    Some(mi) => {
                        let mi =
                            Mat::from_rows(&mi.chunks(p).map(|r| r.to_vec()).collect::<Vec<_>>())
                                .map_err(InvertError::from)?;
                        mi.inverse(1e-13)?
                            .ok_or_else(|| {
                                InvertError::Invalid(
                                    "the zero-lag coupling of the outputs is singular".into(),
                                )
                            })?
                            .as_slice()
                            .to_vec()
                    }
                    None => (0..p * p)
                        .map(|i| if i / p == i % p { 1.0 } else { 0.0 })
                        .collect(),
                };
                let mut a = vec![zero; p * p];
                let mut bw = vec![zero; p * m];
                for line in 0..=k {
                    let w = std::f64::consts::PI * line as f64 / k as f64;
                    for (x, v) in a.iter_mut().zip(&a0) {
                        *x = C64::new(*v, 0.0);
                    }
                    for (l, ml) in ms.iter().enumerate() {
                        let e = C64::new(0.0, -w * (l + 1) as f64).exp();
                        for (x, v) in a.iter_mut().zip(ml) {
                            *x -= e * *v;
                        }
                    }
                    bw.iter_mut().for_each(|x| *x = zero);
                    for (s, bsl) in bs.iter().enumerate() {
                        let e = C64::new(0.0, -w * s as f64).exp();
                        for (x, v) in bw.iter_mut().zip(bsl) {
                            *x += e * *v;
                        }
                    }
                    let h = complex_solve(&a, p, &bw, m).ok_or_else(|| {
                        InvertError::Invalid(format!(
                            "the model's frequency response is singular at {:.4} × the Nyquist \
                             frequency (a pole on the unit circle)",
                            line as f64 / k as f64
                        ))
                    })?;
                    each(line, &h);
                }
            }
            Products::Dense {
                phi,
                gamma,
                c,
                d,
                n,
                ..
            } => {
                let n = *n;
                let l = 2 * k;
                let mut out = vec![zero; (k + 1) * p * m];
                let mut planner = RealFftPlanner::<f64>::new();
                let fft = planner.plan_fft_forward(l);
                let mut scratch = fft.make_scratch_vec();
                let mut folded = vec![0.0; p * l];
                let mut spec = vec![zero; k + 1];
                for j in 0..m {
                    // per input, the outputs' samples as they come, folded modulo 2K
                    folded.iter_mut().for_each(|v| *v = 0.0);
                    let mut x: Vec<f64> = (0..n).map(|i| gamma[i * m + j]).collect();
                    let mut xn = vec![0.0; n];
                    for i in 0..p {
                        folded[i * l] += d[i * m + j];
                    }
                    let mut peak = 0.0f64;
                    let mut t = 1;
                    while t < cap {
                        for i in 0..p {
                            folded[i * l + t % l] += dot(&c[i * n..(i + 1) * n], &x);
                        }
                        for i in 0..n {
                            xn[i] = dot(&phi[i * n..(i + 1) * n], &x);
                        }
                        std::mem::swap(&mut x, &mut xn);
                        t += 1;
                        let size = x.iter().fold(0.0f64, |a, v| a.max(v.abs()));
                        peak = peak.max(size);
                        if size <= 1e-13 * peak || peak == 0.0 {
                            break;
                        }
                    }
                    for i in 0..p {
                        // lengths match the plan by construction
                        let _ = fft.process_with_scratch(
                            &mut folded[i * l..(i + 1) * l],
                            &mut spec,
                            &mut scratch,
                        );
                        for (line, v) in spec.iter().enumerate() {
                            out[line * p * m + i * m + j] = *v;
                        }
                    }
                }
                for (line, h) in out.chunks(p * m).enumerate() {
                    each(line, h);
                }
            }
        }
        Ok(())
    }

    /// S(ω_k)⁻¹ on the K + 1 lines ω_k = πk/K, packed (upper triangles), with the weights `w2`.
    fn inverse_symbol(
        &self,
        w2: &[f64],
        scale: f64,
        k: usize,
        cap: usize,
    ) -> Result<Vec<C64>, InvertError> {
        let m = self.m;
        let tri = m * (m + 1) / 2;
        let zero = C64::new(0.0, 0.0);
        let (lam, mu) = (self.options.lambda * scale, self.options.mu * scale);
        // a floor keeps the symbol invertible where H vanishes and nothing regularises
        let floor = 1e-12 * scale;
        let mut inv = vec![zero; (k + 1) * tri];
        let mut s = vec![zero; m * m];
        self.frequency_response(k, cap, &mut |line, hl| {
            s.iter_mut().for_each(|v| *v = zero);
            for (i, &wi) in w2.iter().enumerate() {
                if wi == 0.0 {
                    continue;
                }
                let hi = &hl[i * m..(i + 1) * m];
                for a in 0..m {
                    let ha = hi[a].conj() * wi;
                    for b in a..m {
                        s[a * m + b] += ha * hi[b];
                    }
                }
            }
            let w = std::f64::consts::PI * line as f64 / k as f64;
            let diag = lam + mu * (2.0 - 2.0 * w.cos()) + floor;
            for a in 0..m {
                s[a * m + a] += C64::new(diag, 0.0);
                for b in 0..a {
                    s[a * m + b] = s[b * m + a].conj();
                }
            }
            let packed = &mut inv[line * tri..(line + 1) * tri];
            if hermitian_pd_invert(&mut s, m) {
                for a in 0..m {
                    for b in a..m {
                        packed[upper(m, a, b)] = s[a * m + b];
                    }
                }
            } else {
                // numerically indefinite line: leave it unpreconditioned (scaled identity)
                for a in 0..m {
                    packed[upper(m, a, a)] = C64::new(1.0 / scale.max(1e-300), 0.0);
                }
            }
        })?;
        Ok(inv)
    }

    /// The circulant preconditioner for records of `len` samples with weights `w2`; `coarse`
    /// forces the number K of coarse lines (tests).
    ///
    /// The grid starts where the sharpest resonance asks (spacing π/K a sixteenth of 1 − the
    /// largest pole magnitude, at least 64 lines) and is halved while linear interpolation of
    /// S⁻¹ onto the new midpoints misses them by more than 20 % (Frobenius norm; interpolation
    /// error falls with the square of the spacing, so the kept grid is within about 5 %): S⁻¹
    /// is sharpest at the transmission zeros near the unit circle, which the poles do not show.
    /// It stops at the record's own grid (the exact circulant) or where the packed symbol would
    /// pass the drives' size (or 64 MiB, `symbol_budget`); a grid held below what the slowest
    /// pole asks is said (`Circulant::short`, `Solve::grid`), never silent.
    fn circulant(
        &self,
        w2: &[f64],
        scale: f64,
        len: usize,
        coarse: Option<usize>,
    ) -> Result<Circulant, InvertError> {
        let key = (
            w2.iter().map(|v| v.to_bits()).collect::<Vec<u64>>(),
            (self.options.lambda * scale).to_bits(),
            (self.options.mu * scale).to_bits(),
            len,
            coarse,
            self.options.max_cg == 0,
        );
        let cached = self.symbols.0.lock().ok().and_then(|c| {
            c.as_ref()
                .filter(|s| s.key == key)
                .map(|s| (s.k, s.l, s.inv.clone(), s.ends.clone(), s.short))
        });
        let (k, l, inv, ends, short) = match cached {
            Some(c) => c,
            None => {
                let (k, l, inv, short) = self.symbol(w2, scale, len, coarse)?;
                let (inv, ends) = (Arc::new(inv), Arc::new(self.end_scaling(w2, scale, len)?));
                if let Ok(mut c) = self.symbols.0.lock() {
                    *c = Some(Symbol {
                        key,
                        k,
                        l,
                        inv: inv.clone(),
                        ends: ends.clone(),
                        short,
                    });
                }
                (k, l, inv, ends, short)
            }
        };
        Ok(self.circulant_of(len, k, l, inv, ends, short))
    }

    /// A circulant preconditioner for records of `len` samples computed for this call only
    /// (the cache keeps the record's own: an end correction's window must not evict it).
    /// With `record_end` the records end where the record does (the end scaling); without,
    /// the drive's responses go on past them (a window at the record's start).
    fn fresh_circulant(
        &self,
        w2: &[f64],
        scale: f64,
        len: usize,
        record_end: bool,
    ) -> Result<Circulant, InvertError> {
        let (k, l, inv, short) = self.symbol(w2, scale, len, None)?;
        let ends = if record_end {
            self.end_scaling(w2, scale, len)?
        } else {
            vec![Vec::new(); self.m]
        };
        Ok(self.circulant_of(len, k, l, Arc::new(inv), Arc::new(ends), short))
    }

    fn circulant_of(
        &self,
        len: usize,
        k: usize,
        l: usize,
        inv: Arc<Vec<C64>>,
        ends: Arc<Vec<Vec<f64>>>,
        short: Option<usize>,
    ) -> Circulant {
        let m = self.m;
        let zero = C64::new(0.0, 0.0);
        let mut planner = RealFftPlanner::<f64>::new();
        let fwd = planner.plan_fft_forward(l);
        let bwd = planner.plan_fft_inverse(l);
        let scratch = fwd
            .make_scratch_vec()
            .into_iter()
            .chain(bwd.make_scratch_vec())
            .collect();
        Circulant {
            len,
            l,
            m,
            k,
            inv,
            fwd,
            bwd,
            buf: vec![0.0; l],
            scratch,
            x: vec![zero; m],
            col: vec![zero; m],
            col2: vec![zero; m],
            ends,
            short,
        }
    }

    /// The symbol's coarse lines K, the FFT length L and S(ω_k)⁻¹ packed per coarse line (see
    /// `circulant`).
    fn symbol(
        &self,
        w2: &[f64],
        scale: f64,
        len: usize,
        coarse: Option<usize>,
    ) -> Result<(usize, usize, Vec<C64>, Option<usize>), InvertError> {
        let l = even_smooth_length(len);
        let mut short = None;
        let m = self.m;
        let tri = m * (m + 1) / 2;
        let budget = symbol_budget(m, len);
        let (k, inv) = match coarse {
            Some(k) => {
                let k = k.clamp(1, l / 2);
                (k, self.inverse_symbol(w2, scale, k, l)?)
            }
            None => {
                let needed =
                    (16.0 * std::f64::consts::PI / (1.0 - self.radius).max(1e-9)).ceil() as usize;
                let mut k = needed.max(64).min(budget).min(l / 2);
                let mut inv = self.inverse_symbol(w2, scale, k, l)?;
                while k < l / 2 {
                    let k2 = 2 * k;
                    if k2 > l / 2 {
                        if l / 2 <= budget {
                            k = l / 2;
                            inv = self.inverse_symbol(w2, scale, k, l)?;
                        }
                        break;
                    }
                    if k2 > budget {
                        break;
                    }
                    let finer = self.inverse_symbol(w2, scale, k2, l)?;
                    let line = |c: usize| &finer[c * tri..(c + 1) * tri];
                    let mut worst = 0.0f64;
                    for c in (1..k2).step_by(2) {
                        let (lo, mid, hi) = (line(c - 1), line(c), line(c + 1));
                        let (mut e, mut size) = (0.0, 0.0);
                        for q in 0..tri {
                            e += (mid[q] - (lo[q] + hi[q]) * 0.5).norm_sqr();
                            size += mid[q].norm_sqr();
                        }
                        if size > 0.0 {
                            worst = worst.max((e / size).sqrt());
                        }
                    }
                    k = k2;
                    inv = finer;
                    if worst <= 0.2 {
                        break;
                    }
                }
                if k < needed.min(l / 2) {
                    short = Some(needed.min(l / 2));
                }
                (k, inv)
            }
        };
        // the circulant solve zero-pads: S⁻¹'s kernel, a symbol interpolated on lines π/K apart,
        // reaches about 2K samples either way; padded by four times that, the record's end does
        // not wrap onto its start (at 16 × 16 this halves the solve's error at the ends; as a
        // CG preconditioner the padding saves ≈ 10 % of the iterations, and is left out there)
        let l = if self.options.max_cg == 0 {
            even_smooth_length(len + len.min(8 * k))
        } else {
            l
        };
        Ok((k, l, inv, short))
    }

    /// The end correction of the circulant preconditioner, P = D^{−1/2} C⁻¹ D^{−1/2} with D the
    /// ratio of the normal equations' diagonal to the circulant's: the last samples of a drive
    /// reach the responses only until the record ends, so diag(GᵀW²G) there is the partial
    /// impulse energy Σ_i w_i Σ_{k<N−t} h_ij(k)², where the circulant has the whole. Without it,
    /// those samples are the preconditioned system's smallest eigenvalues, the more of them the
    /// more drives. Per drive, from its impulse response until 1e-6 of the energy is left.
    ///
    /// The correction is diagonal, so it is made only where the end blocks are: where the
    /// last sample's Gram matrix DᵀW²D + λI (the drives' reach through the feed-through alone)
    /// has no off-diagonal coherence |g_ab|/√(g_aa g_bb) above 0.5. Strongly coupled ends (two
    /// drives on one mass) keep the plain circulant, which a diagonal scaling would distort.
    fn end_scaling(
        &self,
        w2: &[f64],
        scale: f64,
        len: usize,
    ) -> Result<Vec<Vec<f64>>, InvertError> {
        let (m, p) = (self.m, self.p);
        let (lam, mu) = (self.options.lambda * scale, self.options.mu * scale);
        // long enough for the slowest pole to decay to 1e-4 (1e-8 of the energy)
        let decay = (1e-4f64.ln() / self.radius.max(1e-3).ln()).ceil() as usize;
        let t = (decay + 16).clamp(16, 20_000).min(len);
        let mut ends = Vec::with_capacity(m);
        let mut u = vec![0.0; m * t];
        let mut y = vec![0.0; p * t];
        // h(0) = D, column by column
        let mut d0 = vec![0.0; p * m];
        for j in 0..m {
            u.iter_mut().for_each(|v| *v = 0.0);
            u[j * t] = 1.0;
            self.forward_into(&u, t, &mut y)?;
            for i in 0..p {
                d0[i * m + j] = y[i * t];
            }
            // cumulative energy over the first τ samples, τ = 1…t
            let mut cum = vec![0.0; t];
            let mut acc = 0.0;
            for (k, c) in cum.iter_mut().enumerate() {
                acc += (0..p).map(|i| w2[i] * y[i * t + k].powi(2)).sum::<f64>();
                *c = acc;
            }
            let full = acc + lam + 2.0 * mu;
            let mut f = Vec::new();
            for (tau, c) in cum.iter().enumerate() {
                // the last sample has one neighbour for Δ, the others two
                let d = (c + lam + if tau == 0 { mu } else { 2.0 * mu }) / full;
                if d >= 1.0 - 1e-6 {
                    break;
                }
                f.push(1.0 / d.max(1e-12).sqrt());
            }
            ends.push(f);
        }
        let g = |a: usize, b: usize| -> f64 {
            (0..p)
                .map(|i| w2[i] * d0[i * m + a] * d0[i * m + b])
                .sum::<f64>()
                + if a == b { lam + mu } else { 0.0 }
        };
        let coupled = (0..m).any(|a| {
            (0..a).any(|b| {
                let n = (g(a, a) * g(b, b)).sqrt();
                n > 0.0 && g(a, b).abs() > 0.5 * n
            })
        });
        if coupled {
            ends.iter_mut().for_each(|e| e.clear());
        }
        Ok(ends)
    }

    /// The optimal drives for `desired` as Signals.
    pub fn drives_for(&self, desired: &Signals) -> Result<(Signals, Solve), InvertError> {
        self.drives_within(desired, None)
    }

    /// `drives_for` of signals it takes by value: with the circulant solve (max_cg 0, no
    /// bounds) in their own buffer when nothing else shares it (see `solve_owned`).
    pub fn drives_owned(&self, desired: Signals) -> Result<(Signals, Solve), InvertError> {
        self.check_desired(&desired)?;
        let (fs, len) = (desired.fs(), desired.len());
        let (u, s) = self.solve_owned(desired.into_data(), len)?;
        let sig =
            Signals::from_channel_major(fs, self.drives.clone(), vec![String::new(); self.m], u)
                .map_err(InvertError::from)?;
        Ok((sig, s))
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
        self.check_desired(desired)?;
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

    /// The desired signals' channel count and rate against the inverse's.
    fn check_desired(&self, desired: &Signals) -> Result<(), InvertError> {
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
        Ok(())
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

    /// Two responses, each from its own drive (no cross terms in b): the end correction is
    /// made for them.
    fn own_drives() -> ArxSet {
        let mut set = equations(false);
        for (i, e) in set.eqs.iter_mut().enumerate() {
            for (j, b) in e.b.iter_mut().enumerate() {
                b.coef = if i == j {
                    vec![1.0, 0.5, 0.25]
                } else {
                    vec![0.0; 3]
                };
            }
        }
        set.eqs.truncate(2);
        set.outputs.truncate(2);
        for e in set.eqs.iter_mut() {
            e.c.truncate(2);
        }
        set
    }

    /// Three responses from two drives as difference equations: own lags 1–2, drives at lags
    /// 0–2, the other responses at lags 1–2 and (with `zero_lag`) at lag 0 (App. C).
    fn equations(zero_lag: bool) -> ArxSet {
        use crate::model::arx::{Equation, Lagged};
        use crate::model::Kind;
        let lag = |first: i64, coef: &[f64]| Lagged {
            first,
            coef: coef.to_vec(),
        };
        let eq = |i: usize| {
            let f = i as f64;
            Equation {
                a: vec![1.0, -0.9 + 0.1 * f, 0.3 - 0.05 * f],
                b: vec![
                    lag(0, &[0.5 - 0.1 * f, 0.2, -0.1]),
                    lag(0, &[0.1 * f, -0.3, 0.15]),
                ],
                c: (0..3)
                    .map(|o| {
                        if o == i {
                            Lagged::default()
                        } else if zero_lag {
                            lag(0, &[0.1 * (o as f64 - f), 0.05, -0.02])
                        } else {
                            lag(1, &[0.05 * (o as f64 - f), -0.02])
                        }
                    })
                    .collect(),
            }
        };
        ArxSet {
            kind: Kind::Normal,
            fs: 100.0,
            inputs: vec!["f1".into(), "f2".into()],
            outputs: vec!["a1".into(), "a2".into(), "a3".into()],
            eqs: (0..3).map(eq).collect(),
        }
    }

    #[test]
    fn the_difference_equations_give_the_state_space_products_and_an_exact_adjoint() {
        let len = 700;
        let u = lcg(11, 2 * len);
        let e = lcg(12, 3 * len);
        for zero_lag in [false, true] {
            let set = equations(zero_lag);
            let (ss, _) = set.to_state_space().unwrap();
            let o = OptimalOptions::default();
            let dense = OptimalInverse::new(&ss, &o).unwrap();
            let arx = OptimalInverse::from_arx(&set, &o).unwrap();
            assert!(arx.is_structured() && !dense.is_structured());
            let (gu, gu_d) = (arx.forward(&u, len), dense.forward(&u, len));
            let (gte, gte_d) = (arx.adjoint(&e, len), dense.adjoint(&e, len));
            let size = |v: &[f64]| v.iter().fold(0.0f64, |a, x| a.max(x.abs()));
            let gap = |a: &[f64], b: &[f64]| {
                a.iter()
                    .zip(b)
                    .map(|(x, y)| (x - y).abs())
                    .fold(0.0f64, f64::max)
            };
            // the two realisations of one G agree to rounding (each step a few dozen products)
            assert!(gap(&gu, &gu_d) <= 1e-12 * size(&gu), "{zero_lag}: G u");
            assert!(gap(&gte, &gte_d) <= 1e-12 * size(&gte), "{zero_lag}: Gᵀ e");
            // ⟨G u, e⟩ = ⟨u, Gᵀ e⟩: the transposed equations run backwards are the adjoint
            let (a, b) = (dot(&gu, &e), dot(&u, &gte));
            assert!((a - b).abs() <= 1e-12 * a.abs().max(b.abs()), "{a} vs {b}");
            // and the forward product is the set's own simulation
            let sig = Signals::from_channel_major(
                100.0,
                set.inputs.clone(),
                vec![String::new(); 2],
                u.clone(),
            )
            .unwrap();
            let y = set.simulate(&sig, None).unwrap();
            assert_eq!(y.data(), &gu[..], "{zero_lag}");
            // the same minimiser whichever form applies G
            let desired = lcg(13, 3 * len);
            let (x1, s1) = arx.solve(&desired, len).unwrap();
            let (x2, s2) = dense.solve(&desired, len).unwrap();
            assert!(s1.residual <= 1e-6 && s2.residual <= 1e-6);
            assert!(gap(&x1, &x2) <= 1e-4 * size(&x2), "{}", gap(&x1, &x2));
        }
    }

    #[test]
    fn a_coarse_symbol_still_preconditions_and_the_solve_tells_its_progress() {
        // the lightly damped two-mass system: sharp resonances, the hardest symbol to sample
        let s = two_mass(100.0);
        let len = 4000;
        // λ = 1e-6 bounds the condition number by 1e6, so a relative residual of 1e-10 bounds
        // the difference of two solutions by about 1e-4 of their size
        let o = OptimalOptions {
            lambda: 1e-6,
            tol: 1e-10,
            ..Default::default()
        };
        let inv = OptimalInverse::new(&s, &o).unwrap();
        let desired = lcg(21, 2 * len);
        let (w2, scale) = inv.weights_for(&desired, len).unwrap();
        let exact = inv.circulant(&w2, scale, len, Some(usize::MAX)).unwrap();
        let chosen = inv.circulant(&w2, scale, len, None).unwrap();
        let coarse = inv.circulant(&w2, scale, len, Some(40)).unwrap();
        assert_eq!(exact.k, exact.l / 2);
        // the sharpest resonance (largest pole 0.93) asks for a sixteenth of its half-width
        assert!(chosen.k >= 600 && chosen.k < exact.k, "{}", chosen.k);
        assert!(coarse.k >= 40 && coarse.k < 64, "{}", coarse.k);
        // the chosen grid preconditions nearly as well as the exact circulant (at most half as
        // many iterations again); even a grid that undersamples the resonances converges
        let with = |k: usize| {
            let mut i = inv.clone();
            i.coarse = Some(k);
            i.solve(&desired, len).unwrap()
        };
        let (x_exact, s_exact) = with(usize::MAX);
        let (x_chosen, s_chosen) = inv.solve(&desired, len).unwrap();
        let (x_coarse, s_coarse) = with(40);
        assert!(
            2 * s_chosen.iterations <= 3 * s_exact.iterations,
            "chosen grid {} iterations, exact {}",
            s_chosen.iterations,
            s_exact.iterations
        );
        assert!(s_coarse.residual <= 1e-10 && s_chosen.residual <= 1e-10);
        let size = x_exact.iter().fold(0.0f64, |a, x| a.max(x.abs()));
        for x in [&x_chosen, &x_coarse] {
            let gap = x
                .iter()
                .zip(&x_exact)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            assert!(gap <= 1e-3 * size, "{gap} against {size}");
        }
        // P is symmetric positive definite on the coarse grid too: rᵀ P r > 0, sᵀ P r = rᵀ P s
        let (r1, r2) = (lcg(22, 2 * len), lcg(23, 2 * len));
        let mut c = coarse;
        let mut spec = vec![C64::new(0.0, 0.0); 2 * (c.l / 2 + 1)];
        let (mut z1, mut z2) = (vec![0.0; 2 * len], vec![0.0; 2 * len]);
        c.apply_into(&r1, &mut z1, &mut spec);
        c.apply_into(&r2, &mut z2, &mut spec);
        assert!(dot(&r1, &z1) > 0.0 && dot(&r2, &z2) > 0.0);
        let (a, b) = (dot(&r2, &z1), dot(&r1, &z2));
        assert!((a - b).abs() <= 1e-10 * a.abs().max(b.abs()), "{a} vs {b}");
        // the progress reaches the sink, ends at 100 % and never goes back
        let seen = std::rc::Rc::new(std::cell::RefCell::new(Vec::new()));
        let to = seen.clone();
        let guard = crate::progress::install(std::rc::Rc::new(move |w: &str, d, t| {
            to.borrow_mut().push((w.to_string(), d, t))
        }));
        let (_, solve) = inv.solve(&desired, len).unwrap();
        drop(guard);
        let seen = seen.borrow();
        assert!(seen.len() >= solve.iterations, "{seen:?}");
        assert!(seen
            .iter()
            .all(|(w, _, t)| w == "invert::optimal" && *t == 100));
        assert!(seen.windows(2).all(|p| p[0].1 <= p[1].1));
        assert_eq!(seen.last().map(|x| x.1), Some(100));
    }

    /// Norm-optimal ILC's solves share one symbol: a second solve of the same length with the
    /// same weights (here through a copy of the inverse, as iterate's fixed-weight inverse is)
    /// uses the symbol the first computed, and gives the same drive to the bit; other weights
    /// or another length compute their own.
    #[test]
    fn solves_with_the_same_weights_share_one_symbol() {
        let s = two_mass(100.0);
        let len = 3000;
        let inv = OptimalInverse::new(&s, &OptimalOptions::default()).unwrap();
        let desired = lcg(5, 2 * len);
        let held = || {
            inv.symbols
                .0
                .lock()
                .unwrap()
                .as_ref()
                .map(|s| s.inv.clone())
                .unwrap()
        };
        let (u1, _) = inv.solve(&desired, len).unwrap();
        let first = held();
        let copy = inv.clone();
        let (u2, _) = copy.solve(&desired, len).unwrap();
        assert!(
            Arc::ptr_eq(&first, &held()),
            "the symbol was computed again"
        );
        assert_eq!(u1, u2);
        let other = inv.with_weights(vec![1.0, 3.0]).unwrap();
        other.solve(&desired, len).unwrap();
        assert!(
            !Arc::ptr_eq(&first, &held()),
            "other weights took the symbol of the first"
        );
        inv.solve(&desired[..2 * 2000], 2000).unwrap();
        assert_ne!(held().len(), 0);
        let (u3, _) = inv.solve(&desired, len).unwrap();
        assert_eq!(u1, u3);
    }

    /// The preconditioner applied in place (the circulant solve's way) gives the bits of the
    /// preconditioner applied into a second vector, and the circulant solve is S⁻¹ of the
    /// normal equations' right-hand side.
    #[test]
    fn the_preconditioner_in_place_gives_the_same_bits() {
        let s = two_mass(100.0);
        let len = 2500;
        let inv = OptimalInverse::new(&s, &OptimalOptions::default()).unwrap();
        let desired = lcg(8, 2 * len);
        let (w2, scale) = inv.weights_for(&desired, len).unwrap();
        let mut c = inv.circulant(&w2, scale, len, None).unwrap();
        let r = lcg(9, 2 * len);
        let mut spec = vec![C64::new(0.0, 0.0); 2 * (c.l / 2 + 1)];
        let mut z = vec![0.0; 2 * len];
        c.apply_into(&r, &mut z, &mut spec);
        let x = c.apply_owned(r.clone());
        assert!(x.iter().zip(&z).all(|(a, b)| a.to_bits() == b.to_bits()));
        assert!(x.iter().zip(&r).any(|(a, b)| a != b));
    }

    /// The circulant solve of a record taken by value (in its own buffer) gives `solve`'s
    /// bits: the state-space products (2 drives, 2 responses), the difference equations with
    /// more responses than drives (3 from 2, so the buffer first shrinks) and with the end
    /// scaling in use (each drive on its own response); and it hands back a buffer of exactly
    /// the drives' size.
    #[test]
    fn the_circulant_solve_in_the_records_own_buffer_gives_the_same_bits() {
        let o = OptimalOptions {
            max_cg: 0,
            ..Default::default()
        };
        let own = own_drives();
        let cases = [
            OptimalInverse::new(&two_mass(100.0), &o).unwrap(),
            OptimalInverse::from_arx(&equations(true), &o).unwrap(),
            OptimalInverse::from_arx(&own, &o).unwrap(),
        ];
        for (n, inv) in cases.iter().enumerate() {
            for len in [1, 7, 2500] {
                let desired = lcg(20 + n as u64, inv.p * len);
                let (want, by_ref) = inv.solve(&desired, len).unwrap();
                let (got, solve) = inv.solve_owned(desired, len).unwrap();
                // the end corrections' CG iterations, the same on both ways
                assert_eq!(solve.iterations, by_ref.iterations);
                assert_eq!(got.len(), inv.m * len);
                assert_eq!(got.capacity(), inv.m * len, "case {n}, len {len}");
                assert!(
                    got.iter()
                        .zip(&want)
                        .all(|(a, b)| a.to_bits() == b.to_bits()),
                    "case {n}, len {len}"
                );
            }
        }
        assert!(!cases[2]
            .end_scaling(&cases[2].w2, cases[2].scale, 2500)
            .unwrap()[0]
            .is_empty());
        // a bounded or CG solve taken by value is `solve`'s
        let cg = OptimalInverse::new(&two_mass(100.0), &OptimalOptions::default()).unwrap();
        let desired = lcg(30, 2 * 400);
        assert_eq!(
            cg.solve_owned(desired.clone(), 400).unwrap().0,
            cg.solve(&desired, 400).unwrap().0
        );
        // and a record of the wrong size is refused as `solve` refuses it
        let e = cases[1]
            .solve_owned(vec![0.0; 5], 4)
            .unwrap_err()
            .to_string();
        assert!(e.contains("not 3 responses × 4 samples"), "{e}");
    }

    /// `rig::mck_chain` (see there).
    pub(crate) fn chain(n: usize, fs: f64, decay: f64) -> StateSpace {
        crate::rig::mck_chain(n, decay, fs).unwrap()
    }

    /// The circulant route on lightly damped chains (6 masses at |p| = 0.998, 16 at 0.999):
    /// the drive's ends were 1e4–3e5 × the true drive's (η on the model 300–1800 %) before the
    /// consistent right-hand side and the end corrections. Now: η on the model within 0.5 %
    /// (0.06–0.1 % and 0.12–0.33 % measured; the exact CG solve leaves 0.03–0.08 %, the rest is
    /// the symbol's interpolation), the drive's peak over the first and last quarter second
    /// within 1.5 × the true drive's there, and one norm-optimal correction on the model
    /// lowers η on every channel. (10 s in release, most of it the 16 × 16 symbol.)
    #[test]
    fn the_circulant_drive_is_right_at_the_ends_of_a_lightly_damped_chain() {
        let fs = 512.0;
        for (n, decay, len) in [(6, 1.0, 40_000), (16, 0.5, 60_000)] {
            let model = chain(n, fs, decay);
            let truth = crate::excite::random(&crate::excite::RandomSpec::flat(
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
            let inv = OptimalInverse::new(
                &model,
                &OptimalOptions {
                    max_cg: 0,
                    ..Default::default()
                },
            )
            .unwrap();
            let (u, solve) = inv.drives_for(&desired).unwrap();
            assert!(solve.iterations > 0, "{solve:?}");
            // the 16 drives' symbol is held at 64 MiB (30 840 of the 39 000 lines asked): said
            assert_eq!(solve.grid.is_some(), n == 16, "{solve:?}");
            let y = model.simulate(&u).unwrap();
            let eta1 = crate::metrics::eta_per_channel(&desired, &y).unwrap();
            assert!(eta1.iter().all(|e| *e < 0.5), "{n} masses: η {eta1:?}");
            let q = (0.25 * fs) as usize;
            let peak = |x: &[f64]| x.iter().fold(0.0f64, |a, v| a.max(v.abs()));
            for c in 0..n {
                let (a, b) = (u.channel(c), truth.channel(c));
                for (got, want) in [
                    (peak(&a[..q]), peak(&b[..q])),
                    (peak(&a[len - q..]), peak(&b[len - q..])),
                ] {
                    assert!(got < 1.5 * want, "{n} masses, drive {c}: {got} vs {want}");
                }
            }
            // one norm-optimal ILC correction on a rig equal to the model
            let e = desired.sub(&y).unwrap();
            let (du, _) = inv.drives_for(&e).unwrap();
            let u2 = u.add(&du).unwrap();
            let eta2 =
                crate::metrics::eta_per_channel(&desired, &model.simulate(&u2).unwrap()).unwrap();
            for c in 0..n {
                assert!(
                    eta2[c] < eta1[c],
                    "{n} masses, response {c}: {eta2:?} vs {eta1:?}"
                );
            }
        }
    }

    /// A drive whose end window leaves the model a response error above twice the desired
    /// responses' RMS is refused, naming the end and the fix; the true drive passes, and a
    /// short record (one window, the exact solve) is not checked.
    #[test]
    fn a_drive_with_wild_ends_is_refused() {
        let fs = 512.0;
        let model = chain(2, fs, 1.0);
        let len = 40_000;
        let truth = crate::excite::random(&crate::excite::RandomSpec::flat(
            2,
            fs,
            len as f64 / fs,
            (0.5, 40.0),
            1.0,
            3,
            1.0,
        ))
        .unwrap();
        let desired = model.simulate(&truth).unwrap();
        let inv = OptimalInverse::new(
            &model,
            &OptimalOptions {
                max_cg: 0,
                ..Default::default()
            },
        )
        .unwrap();
        let (w2, _) = inv.weights_for(desired.data(), len).unwrap();
        let plan = EndPlan::new(len, inv.decay_to(1e-4) + 64, inv.decay_to(1e-8) + 64);
        assert_eq!(plan.windows.len(), 2);
        let near = plan.copy_near_ends(desired.data(), 2, len);
        let check = |u: &[f64]| inv.check_ends(u, len, &plan, &near, &w2, 1.0, 0);
        let mut u = truth.data().to_vec();
        check(&u).unwrap();
        // a burst in the last samples, as an unconverged end correction leaves
        u[2 * len - 400..2 * len - 200]
            .iter_mut()
            .for_each(|v| *v += 300.0);
        let e = check(&u).unwrap_err().to_string();
        assert!(
            e.contains("record's last") && e.contains("max_cg ≥ 1"),
            "{e}"
        );
        u[2 * len - 30] = f64::NAN;
        assert!(check(&u).is_err());
        let one = EndPlan::new(len, len, 10);
        assert!(inv.check_ends(&u, len, &one, &near, &w2, 1.0, 0).is_ok());
    }

    /// The discrepancy principle on the two-mass system of sec. 7.5 (both inverses unstable),
    /// responses with white noise at 0.1, 1, 3 and 10 % of their RMS: the λ it chooses lies
    /// within a factor 3 of the λ a sweep (quarter decades, 1e-12…1e-1) finds best for the
    /// drive's error, and its drive's error is within 10 % of the sweep's best.
    #[test]
    fn the_discrepancy_principle_chooses_lambda_near_the_best_for_the_drive() {
        let fs = 100.0;
        let s = two_mass(fs);
        let u = forces(fs, 60.0);
        let y = s.simulate(&u).unwrap();
        let len = y.len();
        let error = |d: &[f64]| {
            let e: f64 = d.iter().zip(u.data()).map(|(a, b)| (a - b).powi(2)).sum();
            (e / u.data().iter().map(|b| b * b).sum::<f64>()).sqrt()
        };
        let rms = y.rms();
        for (n, level) in [1e-3, 1e-2, 3e-2, 1e-1].into_iter().enumerate() {
            let noise: Vec<f64> = rms.iter().map(|r| level * r).collect();
            let e = lcg(40 + n as u64, 2 * len);
            // uniform noise of RMS σ: (x − ½) √12 σ
            let noisy: Vec<f64> = y
                .data()
                .iter()
                .zip(&e)
                .enumerate()
                .map(|(k, (v, x))| v + x * 12f64.sqrt() * noise[k / len])
                .collect();
            let o = OptimalOptions {
                noise: noise.clone(),
                ..Default::default()
            };
            let auto = OptimalInverse::new(&s, &o).unwrap();
            let chosen = auto.discrepancy_lambda(&noisy, len).unwrap();
            let (d, solve) = auto.solve(&noisy, len).unwrap();
            assert_eq!(solve.lambda, chosen);
            // decomposed on 256 lines instead of every line of the record's spectrum (the lab-size
            // route), λ barely moves
            let coarse = auto.discrepancy_lambda_on(&noisy, len, 256).unwrap();
            assert!((coarse / chosen - 1.0).abs() < 0.05, "{coarse} vs {chosen}");
            let mut best = (f64::INFINITY, 0.0);
            for i in 0..=44 {
                let lambda = 10f64.powf(-12.0 + 0.25 * i as f64);
                let o = OptimalOptions {
                    lambda,
                    ..Default::default()
                };
                let (d, _) = OptimalInverse::new(&s, &o)
                    .unwrap()
                    .solve(&noisy, len)
                    .unwrap();
                let e = error(&d);
                if e < best.0 {
                    best = (e, lambda);
                }
            }
            println!(
                "noise {level}: chosen λ {chosen:.3e} (drive error {:.4}), best of the sweep \
                 {:.3e} ({:.4})",
                error(&d),
                best.1,
                best.0
            );
            assert!(
                chosen / best.1 < 3.0 && best.1 / chosen < 3.0,
                "noise {level}: λ {chosen:e} against the best {:e}",
                best.1
            );
            assert!(
                error(&d) < 1.1 * best.0,
                "noise {level}: {} vs {}",
                error(&d),
                best.0
            );
        }
        // noise for every response or one for all, finite and not negative
        let bad = OptimalOptions {
            noise: vec![0.1, 0.2, 0.3],
            ..Default::default()
        };
        assert!(OptimalInverse::new(&s, &bad).is_err());
    }

    #[test]
    fn the_end_correction_is_made_where_the_end_blocks_are_diagonal() {
        // two drives on one mass: D couples them (coherence 0.99), the correction is left out
        let s = two_mass(100.0);
        let inv = OptimalInverse::new(&s, &OptimalOptions::default()).unwrap();
        let ends = inv.end_scaling(&inv.w2, inv.scale, 3000).unwrap();
        assert!(ends.iter().all(|e| e.is_empty()));
        // each drive on its own response: the last samples reach less than the circulant
        // assumes, so 1/√d > 1 there, falling to 1 as the impulse energy is all in
        let set = own_drives();
        let inv = OptimalInverse::from_arx(&set, &OptimalOptions::default()).unwrap();
        let ends = inv.end_scaling(&inv.w2, inv.scale, 3000).unwrap();
        for e in &ends {
            assert!(e.len() > 5, "{e:?}");
            assert!(e[0] > 1.1 && e.windows(2).all(|w| w[0] >= w[1] && w[1] >= 1.0));
        }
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
        let mut work = inv.work(len, None);
        for j in 0..nu {
            let mut e = vec![0.0; nu];
            e[j] = 1.0;
            let col = inv.apply_a(&inv.w2, inv.scale, &e, len, &mut work).unwrap();
            for (i, v) in col.iter().enumerate() {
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
        let (w2, scale) = pcg.weights_for(desired.data(), len).unwrap();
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
        let mut work = inv.work(len, None);
        let g: Vec<f64> = inv
            .apply_a(&inv.w2, inv.scale, &u, len, &mut work)
            .unwrap()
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

//! Subspace identification of one MIMO state-space model (thesis sec. 10.2: "direct state space
//! identification" for systems that per-channel ARX models fit poorly): the MOESP / N4SID / CVA
//! family (Verhaegen 1994; Van Overschee & De Moor 1996; Larimore 1990), built on the streaming
//! lagged products of `lagcorr`.
//!
//! With `f` future and `p` past block rows, every row k of the block Hankel data is
//! `z(k) = [v(k) … v(k+f−1); v(k−1) … v(k−p); w(k−1) … w(k−p); w(k) … w(k+f−1)]` — future
//! inputs `Uf`, past inputs and outputs `Wp`, future outputs `Yf` — for a model from inputs `v`
//! to outputs `w` (drives to responses for a normal model; responses to drives, reversed in
//! time or advanced, for the inverse kinds, as `ident::arx` does, sec. 5.7). Every entry of the
//! Gram matrix `Σ_k z(k) z(k)ᵀ` is a lagged product of two channels, so one pass over the
//! record (`LagCorr`: C² (p + f) products per sample, never the N × 2(p+f)C data matrix) gives
//! it, and its Cholesky factor is the lower-triangular factor `L` of the data's LQ
//! decomposition, `[Uf; Wp; Yf] = L Q`, blocks `L11 … L33`.
//!
//! - **Order.** The canonical correlations between the future outputs and the past, given the
//!   future inputs — the singular values of `(Yf Π⊥ Yfᵀ)^(−1/2) L32`, between 0 and 1 — show the
//!   state dimension: near 1 for each state the past carries into the future, near 0 for noise.
//!   `States::Auto` takes Bauer's singular-value criterion (Automatica 37, 2001):
//!   n = argmin σ²_(n+1) + 2 n l ln N / N (l outputs, N rows), then the largest n not above it
//!   whose model is stable.
//! - **A, C.** The extended observability matrix Γ_f from the singular value decomposition of
//!   `W1 L32` (`Weighting::Cva`, W1 = (Yf Π⊥ Yfᵀ)^(−1/2)) or of `L32` (`Weighting::Moesp`,
//!   PO-MOESP), Γ = W1⁻¹ U₁ S₁^(1/2); C its first block row, A from its shift invariance by least
//!   squares.
//! - **B, D.** With Γ⊥ the orthogonal complement of Γ, `Γ⊥ᵀ L31 L11⁻¹ = Γ⊥ᵀ T_f` (T_f the block
//!   Toeplitz matrix of the Markov parameters D, CB, CAB, …), linear in B and D: one small least
//!   squares problem (D fixed at zero without feedthrough). Or, A and C kept, B and D by least
//!   squares on the simulation (output) error, as MATLAB's n4sid does: the simulated output is
//!   linear in them (`b_and_d_output_error`); one more pass, where its cost allows
//!   (`Refine`). On short noisy records it fits markedly better (the suspension rig's reversed
//!   inverse: validation η 5.6 / 5.1 / 6.0 % against 6.8 / 5.4 / 7.9 %).
//!
//! Channels are scaled to unit RMS first (the model is scaled back), so units do not weigh the
//! singular values.

use super::lagcorr::{LagCorr, Products, Reg};
use super::{check_data, eta, IdentError, Kind};
use crate::linalg::{cholesky_semidefinite, solve_general, symmetric_eigen, Mat};
use crate::model::StateSpace;
use crate::signal::Signals;

/// How the singular value decomposition that gives Γ is weighted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Weighting {
    /// Canonical variate analysis: the future outputs whitened (Larimore).
    #[default]
    Cva,
    /// PO-MOESP: `L32` as it is (Verhaegen).
    Moesp,
}

impl Weighting {
    /// The script name.
    pub fn name(self) -> &'static str {
        match self {
            Weighting::Cva => "cva",
            Weighting::Moesp => "moesp",
        }
    }
}

/// The state dimension asked for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum States {
    /// Chosen from the canonical correlations (module header).
    Auto,
    /// This many.
    Given(usize),
}

/// Options of `subspace`.
#[derive(Debug, Clone, PartialEq)]
pub struct SubspaceOptions {
    /// The kind (sec. 5.7).
    pub kind: Kind,
    /// The state dimension.
    pub states: States,
    /// Past block rows p.
    pub past: usize,
    /// Future block rows f (at most (f − 1) × outputs states).
    pub future: usize,
    /// The weighting of Γ's decomposition.
    pub weighting: Weighting,
    /// Estimate D (otherwise D = 0).
    pub feedthrough: bool,
    /// The advance of a forward-inverse model (its input is y(k + delay)).
    pub delay: usize,
    /// Whether B and D are refitted on the output error.
    pub refine: Refine,
}

/// Whether `subspace` refits B and D by least squares on the output error (A and C kept).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Refine {
    /// When it costs at most `REFINE_BUDGET` multiply-adds.
    #[default]
    Auto,
    /// Always.
    Always,
    /// Never: B and D from the subspace equations.
    Never,
}

/// The most multiply-adds `Refine::Auto` spends on the output-error refinement (a few seconds).
pub const REFINE_BUDGET: f64 = 2e10;

impl SubspaceOptions {
    /// The defaults for `kind`: states chosen, 10 past and 10 future block rows, CVA, D
    /// estimated for the inverse kinds only (a rig's response does not follow its drive within
    /// the sample; its inverse's drive does follow the response), B and D refined where cheap.
    pub fn new(kind: Kind) -> SubspaceOptions {
        SubspaceOptions {
            kind,
            states: States::Auto,
            past: 10,
            future: 10,
            weighting: Weighting::Cva,
            feedthrough: kind.is_inverse(),
            delay: 0,
            refine: Refine::Auto,
        }
    }
}

/// An identified subspace model.
#[derive(Debug, Clone)]
pub struct SubspaceModel {
    /// The state-space model, of the options' kind.
    pub model: StateSpace,
    /// The options it was identified with (`states` as asked).
    pub options: SubspaceOptions,
    /// The canonical correlations, descending (what the order is read from).
    pub correlations: Vec<f64>,
    /// The singular values of the weighted matrix Γ came from (the correlations for CVA).
    pub singular_values: Vec<f64>,
    /// The most states the horizon allows.
    pub max_states: usize,
    /// Why the state dimension is what it is.
    pub reason: String,
    /// Rows of the block Hankel data (equations).
    pub rows: usize,
    /// The estimation data (drives, responses), shared, for the fit.
    estimation: (Signals, Signals),
    fit_cache: std::sync::OnceLock<Vec<f64>>,
}

impl SubspaceModel {
    /// Simulation fit η per model output on the estimation data, % (eq. 6.7 normal, 6.9
    /// inverse), from rest; infinite where the simulation diverges. Computed once.
    pub fn fit(&self) -> Vec<f64> {
        self.fit_cache
            .get_or_init(|| {
                let (u, y) = &self.estimation;
                let (vin, wref) = match self.model.kind() {
                    Kind::Normal => (u, y),
                    _ => (y, u),
                };
                match self.model.simulate(vin) {
                    Ok(sim) => (0..self.model.outputs())
                        .map(|i| {
                            let e = eta(wref.channel(i), sim.channel(i));
                            if e.is_finite() {
                                e
                            } else {
                                f64::INFINITY
                            }
                        })
                        .collect(),
                    Err(_) => vec![f64::INFINITY; self.model.outputs()],
                }
            })
            .clone()
    }

    /// The output errors on the estimation data: the measured model outputs less the model's
    /// simulation from rest (responses for a normal model, drives for an inverse one) — what
    /// the output-error fit leaves, an estimate of the noise.
    pub fn residuals(&self) -> Result<Signals, IdentError> {
        let (u, y) = &self.estimation;
        let (vin, wref) = match self.model.kind() {
            Kind::Normal => (u, y),
            _ => (y, u),
        };
        let sim = self.model.simulate(vin)?;
        let ch: Vec<Vec<f64>> = (0..wref.channels())
            .map(|i| {
                wref.channel(i)
                    .iter()
                    .zip(sim.channel(i))
                    .map(|(a, b)| a - b)
                    .collect()
            })
            .collect();
        Ok(Signals::from_channels(
            wref.fs(),
            ch,
            Some(wref.names().to_vec()),
        )?)
    }

    /// The estimation data (drives, responses).
    pub fn estimation(&self) -> (&Signals, &Signals) {
        (&self.estimation.0, &self.estimation.1)
    }

    /// The number of states.
    pub fn states(&self) -> usize {
        self.model.states()
    }
}

/// The factor blocks and decompositions one identification shares between its candidate orders.
struct Factors {
    nv: usize,
    nw: usize,
    f: usize,
    /// `L31 L11⁻¹` (Yf × Uf).
    l31_l11: Mat,
    /// Left singular vectors of the weighted matrix, and W1⁻¹ (identity for MOESP).
    u: Mat,
    s: Vec<f64>,
    w1_inv: Mat,
    /// Per model input and output, the RMS the data were scaled by.
    sv: Vec<f64>,
    sw: Vec<f64>,
}

/// Identifies a state-space model of `o.kind` from drives `u` and responses `y` (module
/// header).
pub fn subspace(
    u: &Signals,
    y: &Signals,
    o: &SubspaceOptions,
) -> Result<SubspaceModel, IdentError> {
    check_data(u, y)?;
    let (f, pa) = (o.future, o.past);
    if f < 2 || pa < 1 || f > 200 || pa > 200 {
        return Err(IdentError::Invalid(format!(
            "the horizon must have 2 … 200 future and 1 … 200 past block rows, not {f} and {pa}"
        )));
    }
    if o.delay > 0 && o.kind != Kind::ForwardInverse {
        return Err(IdentError::Invalid(
            "a delay (advance) is for forward-inverse models; a normal model's delay becomes \
             states of its own, a reversed inverse needs none"
                .into(),
        ));
    }
    let (p, q) = (u.channels(), y.channels());
    let (nv, nw, v_first, w_first) = match o.kind {
        Kind::Normal => (p, q, 0, p),
        _ => (q, p, p, 0),
    };
    let (v_names, w_names) = match o.kind {
        Kind::Normal => (u.names(), y.names()),
        _ => (y.names(), u.names()),
    };
    let v_off = -(o.delay as i64);
    let reversed = o.kind == Kind::ReversedInverse;
    let mut regs = Vec::with_capacity(2 * (f + pa) * (nv + nw));
    for i in 0..f as i64 {
        regs.extend((0..nv).map(|j| Reg {
            ch: v_first + j,
            lag: v_off - i,
        }));
    }
    for i in 1..=pa as i64 {
        regs.extend((0..nv).map(|j| Reg {
            ch: v_first + j,
            lag: v_off + i,
        }));
    }
    for i in 1..=pa as i64 {
        regs.extend((0..nw).map(|j| Reg {
            ch: w_first + j,
            lag: i,
        }));
    }
    for i in 0..f as i64 {
        regs.extend((0..nw).map(|j| Reg {
            ch: w_first + j,
            lag: -i,
        }));
    }
    let max_lag = regs.iter().map(|r| r.lag).max().unwrap_or(0);
    let min_lag = regs.iter().map(|r| r.lag).min().unwrap_or(0);
    let n = u.len() as i64;
    let (k0, k1) = (max_lag, n + min_lag);
    let d = regs.len();
    if k1 - k0 < 4 * d as i64 {
        return Err(IdentError::Invalid(format!(
            "{} samples are too few for a horizon of {pa} past and {f} future block rows with \
             {nv} inputs and {nw} outputs (the Hankel data have {d} rows; four times as many \
             samples are needed); record more data or lower `horizon`",
            u.len()
        )));
    }
    let rows = (k1 - k0) as usize;
    let span = (max_lag - min_lag) as usize;
    let lc = LagCorr::new(&[u.data(), y.data()], u.len(), span);
    // unit RMS per channel
    let names: Vec<&String> = u.names().iter().chain(y.names()).collect();
    let mut scale = Vec::with_capacity(p + q);
    for (ch, name) in names.iter().enumerate() {
        let ms = lc.full(0, ch, ch) / u.len() as f64;
        if !(ms > 0.0 && ms.is_finite()) {
            return Err(IdentError::Invalid(format!(
                "channel `{name}` is zero (or not finite) throughout; a subspace model needs \
                 every drive and response to move"
            )));
        }
        scale.push(ms.sqrt());
    }
    let mut g = lc.gram(&regs, k0, k1, reversed);
    for i in 0..d {
        for j in 0..d {
            let s = scale[regs[i].ch] * scale[regs[j].ch] * rows as f64;
            g.set(i, j, g.get(i, j) / s);
        }
    }
    drop(lc);
    let (l, _) = cholesky_semidefinite(&g, 1e-13);
    let (a_rows, b_rows, c_rows) = (f * nv, pa * (nv + nw), f * nw);
    let l11 = l.block(0, 0, a_rows, a_rows);
    if let Some(j) = (0..a_rows).find(|&j| l11.get(j, j) == 0.0) {
        return Err(IdentError::Invalid(format!(
            "the model inputs do not excite every direction over the horizon: `{}` at sample \
             k+{} is (nearly) a combination of the inputs before it — excite every actuator \
             independently with broadband random drives, or lower `horizon`",
            v_names[j % nv],
            j / nv
        )));
    }
    let l31 = l.block(a_rows + b_rows, 0, c_rows, a_rows);
    let l32 = l.block(a_rows + b_rows, a_rows, c_rows, b_rows);
    let l33 = l.block(a_rows + b_rows, a_rows + b_rows, c_rows, c_rows);
    // L31 L11⁻¹ = (L11⁻ᵀ L31ᵀ)ᵀ
    let l31_l11 = solve_general(&l11.t(), &l31.t())
        .ok_or_else(|| {
            IdentError::Invalid("the future inputs' factor is singular (no excitation?)".into())
        })?
        .t();
    // Σff = Yf Π⊥ Yfᵀ = L32 L32ᵀ + L33 L33ᵀ and its inverse square root (its range only)
    let sff = l32.mul(&l32.t())?.add_scaled(&l33.mul(&l33.t())?, 1.0)?;
    let (ev, vecs) = symmetric_eigen(&sff)?;
    let top = ev.iter().cloned().fold(0.0f64, f64::max);
    // W1 = V Λ^(−1/2) Vᵀ and W1⁻¹ = V Λ^(1/2) Vᵀ over the eigenvalues above rounding: two
    // products of V with its columns scaled
    let kept: Vec<usize> = (0..ev.len()).filter(|&k| ev[k] > 1e-12 * top).collect();
    let mut v = Mat::zeros(c_rows, kept.len());
    let (mut va, mut vb) = (v.clone(), v.clone());
    for (col, &k) in kept.iter().enumerate() {
        let (a, b) = (1.0 / ev[k].sqrt(), ev[k].sqrt());
        for i in 0..c_rows {
            let x = vecs.get(i, k);
            v.set(i, col, x);
            va.set(i, col, a * x);
            vb.set(i, col, b * x);
        }
    }
    let vt = v.t();
    let (w1, w1_inv) = (va.mul(&vt)?, vb.mul(&vt)?);
    let cva = w1.mul(&l32)?.svd()?;
    let correlations: Vec<f64> = cva.s.iter().map(|s| s.min(1.0)).collect();
    let (uu, s, w1_inv) = match o.weighting {
        Weighting::Cva => (cva.u, correlations.clone(), w1_inv),
        Weighting::Moesp => {
            let m = l32.svd()?;
            (m.u, m.s, Mat::identity(c_rows))
        }
    };
    let sv: Vec<f64> = (0..nv).map(|j| scale[v_first + j]).collect();
    let sw: Vec<f64> = (0..nw).map(|j| scale[w_first + j]).collect();
    let fac = Factors {
        nv,
        nw,
        f,
        l31_l11,
        u: uu,
        s: s.clone(),
        w1_inv,
        sv,
        sw,
    };
    // the state dimensions the data can carry: Γ's upper part must have full column rank
    let horizon_states = ((f - 1) * nw).min(b_rows);
    let max_states = horizon_states
        .min(correlations.iter().filter(|&&c| c > 1e-10).count())
        .max(1);
    let spectral = |a: &Mat| -> f64 {
        a.eigenvalues()
            .map(|e| e.iter().map(|z| z.abs()).fold(0.0f64, f64::max))
            .unwrap_or(f64::INFINITY)
    };
    // the correlations about the cut: the first three, the last three kept, "|", three more
    let shown = |n: usize| -> String {
        let upto = (n + 3).min(correlations.len());
        let mut t = String::new();
        for (i, c) in correlations[..upto].iter().enumerate() {
            if n > 8 && (3..n - 3).contains(&i) {
                if i == 3 {
                    t.push_str(" …");
                }
                continue;
            }
            if i == n {
                t.push_str(" |");
            }
            t.push_str(&format!(" {c:.3}"));
        }
        if upto < correlations.len() {
            t.push_str(" …");
        }
        t
    };
    let ((a, c, gam), mut reason) = match o.states {
        States::Given(n) => {
            if n == 0 || n > max_states {
                return Err(IdentError::Invalid(if n > horizon_states {
                    format!(
                        "{n} states asked for, but with {f} future block rows and {nw} outputs \
                         the data determine 1 … {max_states}; raise `horizon` (future block \
                         rows × outputs must exceed the states by one block row)"
                    )
                } else {
                    format!(
                        "{n} states asked for, but the data carry {max_states} (canonical \
                         correlations above 1e-10): 1 … {max_states} can be identified"
                    )
                }));
            }
            let acg = a_and_c(&fac, n)?;
            let r = format!(
                "{n} states as given (of at most {max_states}); canonical correlations{}{}",
                shown(n),
                if spectral(&acg.0) < 1.0 {
                    ""
                } else {
                    "; the model is unstable"
                }
            );
            (acg, r)
        }
        States::Auto => {
            let nr = rows as f64;
            let pen = 2.0 * nw as f64 * nr.ln() / nr;
            let svc = |n: usize| -> f64 {
                let next = correlations.get(n).copied().unwrap_or(0.0);
                next * next + pen * n as f64
            };
            let best = (1..=max_states)
                .min_by(|&a, &b| svc(a).total_cmp(&svc(b)))
                .unwrap_or(1);
            let mut chosen = None;
            for k in (1..=best).rev() {
                let acg = a_and_c(&fac, k)?;
                if spectral(&acg.0) < 1.0 {
                    chosen = Some((k, acg));
                    break;
                }
            }
            let rule = format!(
                "the singular-value criterion σ²(n+1) + 2·n·{nw}·ln N / N (Bauer 2001, N = \
                 {rows}) is least at {best} of at most {max_states}"
            );
            match chosen {
                Some((k, acg)) if k == best => (
                    acg,
                    format!("{k} states: {rule}; canonical correlations{}", shown(k)),
                ),
                Some((k, acg)) => (
                    acg,
                    format!(
                        "{k} states: {rule}, but its model is unstable; {k} is the largest \
                         stable one; canonical correlations{}",
                        shown(k)
                    ),
                ),
                None => (
                    a_and_c(&fac, best)?,
                    format!(
                        "{best} states: {rule}; no order up to it gives a stable model; \
                         canonical correlations{}",
                        shown(best)
                    ),
                ),
            }
        }
    };
    let states = a.rows();
    let len = u.len() - o.delay.min(u.len());
    let cost = refine_cost(states, nv, nw, len);
    let refine = match o.refine {
        Refine::Always => true,
        Refine::Never => false,
        Refine::Auto => cost <= REFINE_BUDGET,
    };
    let (b, d) = if refine {
        let pick = |ch: usize, s: f64, off: usize| -> Vec<f64> {
            let x = if ch < p {
                u.channel(ch)
            } else {
                y.channel(ch - p)
            };
            let mut out: Vec<f64> = x[off..off + len].iter().map(|v| v / s).collect();
            if reversed {
                out.reverse();
            }
            out
        };
        let data = ModelTime {
            v: (0..nv)
                .map(|j| pick(v_first + j, fac.sv[j], o.delay))
                .collect(),
            w: (0..nw).map(|j| pick(w_first + j, fac.sw[j], 0)).collect(),
        };
        let bd = crate::progress::labelled("subspace B, D (samples)", || {
            b_and_d_output_error(&a, &c, &data, o.feedthrough)
        });
        match bd {
            Ok(bd) => {
                reason.push_str("; B and D by least squares on the output error");
                bd
            }
            // more states than the input–output map needs (noise-free data): the output
            // error cannot tell their input matrices apart, the subspace equations can
            Err(e) if o.refine == Refine::Auto => {
                reason.push_str(&format!("; B and D from the subspace equations ({e})"));
                b_and_d_subspace(&fac, &a, &c, &gam, o.feedthrough)?
            }
            Err(e) => return Err(e),
        }
    } else {
        let bd = b_and_d_subspace(&fac, &a, &c, &gam, o.feedthrough)?;
        reason.push_str(&format!(
            "; B and D from the subspace equations{}",
            if o.refine == Refine::Auto {
                format!(
                    " (their least squares on the output error would take {:.1e} \
                     multiply-adds: refine: true)",
                    cost
                )
            } else {
                String::new()
            }
        ));
        bd
    };
    let model = unscaled(&fac, a, b, c, d, u.fs())?
        .with_names(v_names.to_vec(), w_names.to_vec())?
        .with_kind(o.kind, o.delay as i64);
    Ok(SubspaceModel {
        model,
        options: o.clone(),
        correlations,
        singular_values: s,
        max_states,
        reason,
        rows,
        estimation: (u.clone(), y.clone()),
        fit_cache: std::sync::OnceLock::new(),
    })
}

/// A and C of `n` states from the shared factors (scaled units): Γ = W1⁻¹ U₁ S₁^(1/2), C its
/// first block row, A from the shift invariance Γ↑ A = Γ↓ by least squares.
fn a_and_c(fac: &Factors, n: usize) -> Result<(Mat, Mat, Mat), IdentError> {
    let (nw, f) = (fac.nw, fac.f);
    let c_rows = f * nw;
    let mut u1 = fac.u.block(0, 0, c_rows, n);
    for j in 0..n {
        let r = fac.s[j].max(0.0).sqrt();
        for i in 0..c_rows {
            u1.set(i, j, u1.get(i, j) * r);
        }
    }
    let gam = fac.w1_inv.mul(&u1)?;
    let c = gam.block(0, 0, nw, n);
    let up = gam.block(0, 0, c_rows - nw, n);
    let down = gam.block(nw, 0, c_rows - nw, n);
    let a = up
        .pinv_checked(1e-12)?
        .ok_or_else(|| {
            IdentError::Invalid(format!(
                "the observability matrix of {n} states is rank deficient: the data carry fewer \
                 states; ask for fewer"
            ))
        })?
        .mul(&down)?;
    Ok((a, c, gam))
}

/// B and D from the subspace equations `Γ⊥ᵀ L31 L11⁻¹ = Γ⊥ᵀ T_f` (scaled units).
fn b_and_d_subspace(
    fac: &Factors,
    a: &Mat,
    c: &Mat,
    gam: &Mat,
    feedthrough: bool,
) -> Result<(Mat, Mat), IdentError> {
    let (nv, nw, f) = (fac.nv, fac.nw, fac.f);
    let n = a.rows();
    let c_rows = f * nw;
    // Γ⊥: the eigenvectors of Γ Γᵀ beyond its n nonzero eigenvalues
    let (_, ev) = symmetric_eigen(&gam.mul(&gam.t())?)?;
    let perp = ev.block(0, 0, c_rows, c_rows - n).t();
    let rhs_all = perp.mul(&fac.l31_l11)?;
    // C Aʲ for j = 0 … f − 2
    let mut ca = Vec::with_capacity(f);
    let mut cur = c.clone();
    for _ in 0..f.saturating_sub(1) {
        let next = cur.mul(a)?;
        ca.push(cur);
        cur = next;
    }
    let unknowns = if feedthrough { nw + n } else { n };
    let pr = c_rows - n;
    let mut k = Mat::zeros(f * pr, unknowns);
    let mut rhs = Mat::zeros(f * pr, nv);
    for col in 0..f {
        for r in col..f {
            let pr_blk = perp.block(0, r * nw, pr, nw);
            if r == col {
                if feedthrough {
                    let prev = k.block(col * pr, 0, pr, nw);
                    k.set_block(col * pr, 0, &prev.add_scaled(&pr_blk, 1.0)?);
                }
            } else {
                let term = pr_blk.mul(&ca[r - col - 1])?;
                let off = unknowns - n;
                let prev = k.block(col * pr, off, pr, n);
                k.set_block(col * pr, off, &prev.add_scaled(&term, 1.0)?);
            }
        }
        rhs.set_block(col * pr, 0, &rhs_all.block(0, col * nv, pr, nv));
    }
    let theta = k
        .pinv_checked(1e-12)?
        .ok_or_else(|| {
            IdentError::Invalid(format!(
                "the input matrices of {n} states cannot be told apart by the data; ask for \
                 fewer states or raise `horizon`"
            ))
        })?
        .mul(&rhs)?;
    Ok(if feedthrough {
        (theta.block(nw, 0, n, nv), theta.block(0, 0, nw, nv))
    } else {
        (theta, Mat::zeros(nw, nv))
    })
}

/// The record in model time, scaled to unit RMS: the model inputs and outputs (reversed for a
/// reversed inverse, the inputs advanced for a forward inverse).
struct ModelTime {
    v: Vec<Vec<f64>>,
    w: Vec<Vec<f64>>,
}

/// The multiply–adds of the output-error refinement of B and D (module header): the Gram of
/// its regressors, P = (n + l) m parameters, on l rows per sample.
fn refine_cost(n: usize, nv: usize, nw: usize, len: usize) -> f64 {
    let p = ((n + nw) * nv) as f64;
    nw as f64 * p * p * len as f64
}

/// B and D by least squares on the output error, A and C given (scaled units): the simulated
/// output is linear in them, `ŵ(k) = Σ_r Y_r(k) B_r + D v(k)` with `Y_r(k) = Σ_j C A^(k−1−j)
/// v_r(j)` — the transposed system `X_r(k+1) = Aᵀ X_r(k) + Cᵀ v_r(k)`, `Y_r = X_rᵀ` — started
/// from rest. One pass; its normal equations are accumulated a block of samples at a time.
fn b_and_d_output_error(
    a: &Mat,
    c: &Mat,
    data: &ModelTime,
    feedthrough: bool,
) -> Result<(Mat, Mat), IdentError> {
    let n = a.rows();
    let (nv, nw) = (data.v.len(), data.w.len());
    let len = data.v.first().map_or(0, |x| x.len());
    let p = n * nv + if feedthrough { nw * nv } else { 0 };
    let at = a.t();
    let ct = c.t();
    // X_r: n × nw per input, row-major
    let mut x = vec![vec![0.0; n * nw]; nv];
    let mut next = vec![0.0; n * nw];
    const BLOCK: usize = 256;
    let mut phi = vec![0.0; BLOCK * nw * p];
    let mut t = vec![0.0; BLOCK * nw];
    let mut g = Mat::zeros(p, p);
    let mut h = vec![0.0; p];
    let mut filled = 0;
    let flush = |g: &mut Mat, h: &mut [f64], phi: &mut [f64], t: &[f64], rows: usize| {
        crate::linalg::accumulate_normal(g, h, phi, t, rows);
        phi[..rows * p].iter_mut().for_each(|v| *v = 0.0);
    };
    for k in 0..len {
        // the regression rows of sample k
        for i in 0..nw {
            let row = &mut phi[(filled * nw + i) * p..(filled * nw + i + 1) * p];
            for (r, xr) in x.iter().enumerate() {
                for s in 0..n {
                    row[r * n + s] = xr[s * nw + i];
                }
            }
            if feedthrough {
                for r in 0..nv {
                    row[n * nv + i * nv + r] = data.v[r][k];
                }
            }
            t[filled * nw + i] = data.w[i][k];
        }
        filled += 1;
        if filled == BLOCK {
            flush(&mut g, &mut h, &mut phi, &t, BLOCK * nw);
            filled = 0;
        }
        // X_r(k+1) = Aᵀ X_r(k) + Cᵀ v_r(k)
        for (r, xr) in x.iter_mut().enumerate() {
            let vr = data.v[r][k];
            for s in 0..n {
                let arow = at.row(s);
                let crow = ct.row(s);
                for i in 0..nw {
                    let mut acc = crow[i] * vr;
                    for (tt, av) in arow.iter().enumerate() {
                        acc += av * xr[tt * nw + i];
                    }
                    next[s * nw + i] = acc;
                }
            }
            xr.copy_from_slice(&next);
        }
        if (k + 1) % 65536 == 0 {
            crate::progress::step(k + 1, len);
        }
    }
    flush(&mut g, &mut h, &mut phi, &t, filled * nw);
    let theta = super::solve_scaled(&g, &h, 0.0).map_err(|_| {
        IdentError::Invalid(format!(
            "the input matrices of {n} states cannot be told apart on the output error; ask for \
             fewer states"
        ))
    })?;
    let mut b = Mat::zeros(n, nv);
    for r in 0..nv {
        for s in 0..n {
            b.set(s, r, theta[r * n + s]);
        }
    }
    let mut d = Mat::zeros(nw, nv);
    if feedthrough {
        for i in 0..nw {
            for r in 0..nv {
                d.set(i, r, theta[n * nv + i * nv + r]);
            }
        }
    }
    Ok((b, d))
}

/// The model in the data's units: v = Sv v', w = Sw w'.
fn unscaled(
    fac: &Factors,
    a: Mat,
    mut b: Mat,
    mut c: Mat,
    mut d: Mat,
    fs: f64,
) -> Result<StateSpace, IdentError> {
    let (nv, nw, n) = (fac.nv, fac.nw, a.rows());
    for j in 0..nv {
        for i in 0..n {
            b.set(i, j, b.get(i, j) / fac.sv[j]);
        }
        for i in 0..nw {
            d.set(i, j, d.get(i, j) * fac.sw[i] / fac.sv[j]);
        }
    }
    for i in 0..nw {
        for j in 0..n {
            c.set(i, j, c.get(i, j) * fac.sw[i]);
        }
    }
    Ok(StateSpace::new(a, b, c, d, fs)?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ident::tests::drive;
    use crate::linalg::Cplx;

    /// Two coupled oscillators (4 states, 2 × 2) at 100 Hz.
    fn plant() -> StateSpace {
        let a = Mat::from_rows(&[
            vec![0.0, 1.0, 0.0, 0.0],
            vec![-400.0, -4.0, 100.0, 0.0],
            vec![0.0, 0.0, 0.0, 1.0],
            vec![100.0, 0.0, -900.0, -6.0],
        ])
        .unwrap();
        let b = Mat::from_rows(&[
            vec![0.0, 0.0],
            vec![400.0, 0.0],
            vec![0.0, 0.0],
            vec![0.0, 900.0],
        ])
        .unwrap();
        let c = Mat::from_rows(&[vec![1.0, 0.0, 0.0, 0.0], vec![0.0, 0.0, 1.0, 0.0]]).unwrap();
        StateSpace::c2d(&a, &b, &c, &Mat::zeros(2, 2), 100.0).unwrap()
    }

    fn pole_error(found: &[Cplx], truth: &[Cplx]) -> f64 {
        // every true pole's distance to the nearest found one
        truth
            .iter()
            .map(|t| {
                found
                    .iter()
                    .map(|f| (f.re - t.re).hypot(f.im - t.im))
                    .fold(f64::INFINITY, f64::min)
            })
            .fold(0.0, f64::max)
    }

    fn with_noise(y: &Signals, level: f64, seed: u64) -> Signals {
        let e = drive(y.channels(), y.len(), seed);
        let mut out = Vec::new();
        for c in 0..y.channels() {
            let rms = (y.channel(c).iter().map(|v| v * v).sum::<f64>() / y.len() as f64).sqrt();
            out.push(
                y.channel(c)
                    .iter()
                    .zip(e.channel(c))
                    .map(|(a, b)| a + level * rms * b)
                    .collect(),
            );
        }
        Signals::from_channels(y.fs(), out, Some(y.names().to_vec())).unwrap()
    }

    /// Noise-free data of a known 4-state 2 × 2 system: 4 states are chosen (the canonical
    /// correlations of a fifth are rounding), the poles are the plant's to 1e-6, and the model
    /// reproduces the data; MOESP weighting and a given state dimension agree.
    #[test]
    fn the_poles_of_a_known_system_are_recovered_noise_free() {
        let sys = plant();
        let truth = sys.poles().unwrap();
        let u = drive(2, 4000, 5);
        let y = sys.simulate(&u).unwrap();
        let m = subspace(&u, &y, &SubspaceOptions::new(Kind::Normal)).unwrap();
        assert_eq!(m.states(), 4, "{}", m.reason);
        assert!(
            m.correlations[3] > 0.999 && m.correlations[4] < 1e-4,
            "{:?}",
            m.correlations
        );
        let err = pole_error(&m.model.poles().unwrap(), &truth);
        assert!(err < 1e-6, "pole error {err:e}: {}", m.reason);
        assert!(m.fit().iter().all(|&e| e < 1e-4), "{:?}", m.fit());
        let mut o = SubspaceOptions::new(Kind::Normal);
        o.weighting = Weighting::Moesp;
        o.states = States::Given(4);
        let mo = subspace(&u, &y, &o).unwrap();
        let err = pole_error(&mo.model.poles().unwrap(), &truth);
        assert!(err < 1e-6, "MOESP pole error {err:e}");
        assert!(mo.model.d().max_abs() == 0.0);
    }

    /// With 10 % output noise the estimate is consistent: over eight noise records the poles'
    /// error falls as 1/√N (sixteen times the data: about four times smaller; asserted: more
    /// than 2.5 times), and at the larger size the largest error is within a few spreads.
    #[test]
    fn the_poles_with_noise_converge_as_the_record_grows() {
        let sys = plant();
        let truth = sys.poles().unwrap();
        let rms_err = |n: usize| -> f64 {
            let mut sq = 0.0;
            for seed in 0..8u64 {
                let u = drive(2, n, 100 + seed);
                let y = with_noise(&sys.simulate(&u).unwrap(), 0.1, 200 + seed);
                let mut o = SubspaceOptions::new(Kind::Normal);
                o.states = States::Given(4);
                let m = subspace(&u, &y, &o).unwrap();
                let e = pole_error(&m.model.poles().unwrap(), &truth);
                sq += e * e;
            }
            (sq / 8.0).sqrt()
        };
        let (small, big) = (rms_err(2500), rms_err(40000));
        assert!(
            small / big > 2.5,
            "error {small:e} at 2500 samples, {big:e} at 40000"
        );
        assert!(big < 2e-3, "{big:e}");
    }

    /// The inverse kinds: a forward inverse on responses advanced by the plant's relative order
    /// has the plant's zeros for poles, and it and a reversed inverse identified on swapped,
    /// time-reversed data reproduce the drives from the responses.
    #[test]
    fn inverse_kinds_give_the_drives_from_the_responses() {
        let sys = plant();
        let u = drive(2, 6000, 8);
        let y = sys.simulate(&u).unwrap();
        let mut o = SubspaceOptions::new(Kind::ForwardInverse);
        o.delay = 1;
        let fi = subspace(&u, &y, &o).unwrap();
        assert_eq!(fi.model.kind(), Kind::ForwardInverse);
        assert_eq!(fi.model.shift(), 1);
        // the forward inverse's poles include the plant's transmission zeros (both near −1:
        // lightly damped at Nyquist, so its fit from rest is below 1 %, not exact)
        let zeros = sys.zeros().unwrap();
        let err = pole_error(&fi.model.poles().unwrap(), &zeros);
        assert!(err < 1e-6, "zeros {zeros:?} against poles {err:e}");
        assert!(
            fi.fit().iter().all(|&e| e < 1.0),
            "{:?} {}",
            fi.fit(),
            fi.reason
        );
        // its zeros inside the unit circle, this plant has no stable reversed inverse
        let ri = subspace(&u, &y, &SubspaceOptions::new(Kind::ReversedInverse)).unwrap();
        assert!(
            ri.reason.contains("no order up to it gives a stable model"),
            "{}",
            ri.reason
        );
        // a non-minimum-phase one (zeros at 2 and −1.6) has: w(k) = 0.5 w(k−1) + v(k−1) −
        // 2 v(k−2) on one channel, 0.3 w(k−1) − v(k−1) − 1.6 v(k−2) + 0.2 v1(k−1) on the other
        let n = 6000;
        let v = drive(2, n, 9);
        let mut w = vec![vec![0.0; n]; 2];
        for k in 2..n {
            let (a, b) = (v.channel(0), v.channel(1));
            w[0][k] = 0.5 * w[0][k - 1] + a[k - 1] - 2.0 * a[k - 2];
            w[1][k] = 0.3 * w[1][k - 1] - b[k - 1] - 1.6 * b[k - 2] + 0.2 * a[k - 1];
        }
        let w = Signals::from_channels(100.0, w, None).unwrap();
        let ri = subspace(&v, &w, &SubspaceOptions::new(Kind::ReversedInverse)).unwrap();
        assert_eq!(ri.model.kind(), Kind::ReversedInverse);
        assert!(ri.reason.starts_with("4 states"), "{}", ri.reason);
        let poles = ri.model.poles().unwrap();
        let expect = [
            Cplx { re: 0.5, im: 0.0 },
            Cplx {
                re: -1.0 / 1.6,
                im: 0.0,
            },
        ];
        assert!(pole_error(&poles, &expect) < 1e-6, "{poles:?}");
        assert!(
            ri.fit().iter().all(|&e| e < 1e-3),
            "{:?} {}",
            ri.fit(),
            ri.reason
        );
    }

    #[test]
    fn bad_requests_say_what_to_change() {
        let sys = plant();
        let u = drive(2, 4000, 5);
        let y = sys.simulate(&u).unwrap();
        let mut o = SubspaceOptions::new(Kind::Normal);
        o.states = States::Given(10);
        let e = subspace(&u, &y, &o).unwrap_err().to_string();
        assert!(e.contains("carry 4") && e.contains("1 … 4"), "{e}");
        o.states = States::Given(30);
        let noisy = with_noise(&y, 0.01, 3);
        let e = subspace(&u, &noisy, &o).unwrap_err().to_string();
        assert!(e.contains("raise `horizon`") && e.contains("1 … 18"), "{e}");
        let short = u.slice_samples(0, 100).unwrap();
        let e = subspace(
            &short,
            &y.slice_samples(0, 100).unwrap(),
            &SubspaceOptions::new(Kind::Normal),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("too few"), "{e}");
        let two = Signals::from_channels(
            100.0,
            vec![u.channel(0).to_vec(), u.channel(0).to_vec()],
            None,
        )
        .unwrap();
        let e = subspace(&two, &y, &SubspaceOptions::new(Kind::Normal))
            .unwrap_err()
            .to_string();
        assert!(e.contains("excite every actuator independently"), "{e}");
    }
}

//! Identification of per-channel multiple-input single-output ARX models (thesis ch. 2–4, 5.7,
//! 6.2), combined into one coupled MIMO description.
//!
//! For model output `w_i` (a response for a normal model, an actuator signal for an inverse one):
//!
//! `w_i(k) + Σ_{l=1}^{na} a_l w_i(k−l) = Σ_j Σ_{l=0}^{na} b_{j,l} v_j(k−nk−l) + Σ_{o≠i} Σ_{l=c0}^{na} c_{o,l} w_o(k−l)`
//!
//! (eq. 4.3–4.4): every model input `v_j` and every other model output `w_o` enters, the latter
//! through the "c" parameters. The structure is the thesis' "full order" one (eq. 6.2–6.5): `nb =
//! na + 1`, `nk = 0` on the inputs, and the c terms from lag `c0 = 1` (App. B, eq. 6.4) or `c0 = 0`
//! (App. C, eq. 6.5, `cross_zero_lag`); the user chooses only `na` per output channel.
//!
//! Kinds (sec. 5.7): `Normal` (w = y, v = u), `ForwardInverse` (w = u, v = y advanced by an equal
//! delay `d` on every channel), `ReversedInverse` (w = u, v = y, both reversed in time — no delay
//! estimation is needed). Inverse kinds accept more responses than actuators: the regression simply
//! includes every response channel.
//!
//! Estimation is least squares from normal equations built by `lagcorr` (lagged cross-products,
//! O(d²) memory, one pass shared by all output channels), with column scaling and a Cholesky
//! solve; a rank-deficient problem is an error naming the collinear regressors, or is solved with
//! ridge regularisation on request.

pub mod armax;
pub mod iv;
pub mod lagcorr;
pub mod orders;
pub mod recursive;
pub mod subspace;

use crate::linalg::{solve_spd, symmetric_eigen, Mat};
use crate::signal::Signals;
use lagcorr::{LagCorr, Products, Reg};

use crate::model::arx::{ArxSet, Equation, Lagged};
pub use crate::model::Kind;

/// Options of `arx`.
#[derive(Debug, Clone, PartialEq)]
pub struct ArxOptions {
    /// `na` per model output (one value: the same for all).
    pub order: Vec<usize>,
    /// The kind.
    pub kind: Kind,
    /// c terms from lag 0 (App. C) instead of lag 1 (App. B).
    pub cross_zero_lag: bool,
    /// Input delay `nk` of normal models; the advance `d` of forward-inverse models.
    pub delay: usize,
    /// Ridge regularisation relative to the mean diagonal of the scaled normal equations (0: none).
    pub ridge: f64,
    /// Delay estimation for normal models (sec. 6.2.2): leading b terms smaller than this ratio
    /// of the largest |b| of their input are removed and the model refitted.
    pub auto_delay: Option<f64>,
    /// The estimator.
    pub method: Method,
    /// An explicit input structure instead of the full-order one: per output, per model input,
    /// `(nk, nb)` — the b terms at lags nk…nk+nb−1 (after the kind's delay or advance).
    pub b_structure: Option<Vec<Vec<(usize, usize)>>>,
}

impl ArxOptions {
    /// The thesis' "full order" structure (sec. 6.2.3) of `kind` with `order` (`na` per model
    /// output, one value: the same for all), fitted by least squares: no delay, ridge or delay
    /// estimation, c terms from lag 1.
    pub fn least_squares(kind: Kind, order: Vec<usize>) -> ArxOptions {
        ArxOptions {
            order,
            kind,
            cross_zero_lag: false,
            delay: 0,
            ridge: 0.0,
            auto_delay: None,
            method: Method::Ls,
            b_structure: None,
        }
    }
}

/// Parameter estimator (sec. 2.5, 3.7).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Method {
    /// Least squares from the normal equations.
    #[default]
    Ls,
    /// The four-step instrumental-variable method (consistent under coloured noise).
    Iv4,
    /// ARMAX by prediction-error minimisation from the IV4 estimate; C is discarded afterwards.
    Armax,
}

/// An identification failure.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum IdentError {
    /// What was wrong and, where it can be said, how to fix it.
    #[error("{0}")]
    Invalid(String),
    /// The normal equations of a channel are (nearly) singular: the data cannot tell the
    /// effects of some regressors apart.
    #[error(
        "channel `{channel}`: the normal equations are rank deficient: {} are (nearly) linearly \
         dependent — excite every actuator independently, drop a duplicate channel, lower the \
         order, or pass #{{ridge: 1e-8}}",
        dependent.join(", ")
    )]
    RankDeficient {
        /// The model output (response channel) whose equations are singular.
        channel: String,
        /// The regressors most involved, largest first ("drive `u1`(k−0)", "response `y2`(k−1)").
        dependent: Vec<String>,
    },
    /// Building or combining signals failed.
    #[error(transparent)]
    Signal(#[from] crate::signal::SignalError),
    /// A linear-algebra step failed.
    #[error(transparent)]
    Linalg(#[from] crate::linalg::LinalgError),
    /// A model could not be built or used.
    #[error(transparent)]
    Model(#[from] crate::model::ModelError),
}

/// The polynomials of one model output.
#[derive(Debug, Clone, PartialEq)]
pub struct Channel {
    /// `[1, a_1, …, a_na]`.
    pub a: Vec<f64>,
    /// Per model input: the b terms, the first at lag `b_first[j]`.
    pub b: Vec<Vec<f64>>,
    /// Per model input: the lag of its first b term (its delay nk; negative: an advance).
    pub b_first: Vec<i64>,
    /// Per model output: the c terms (lags c0…na); empty for the channel itself.
    pub c: Vec<Vec<f64>>,
    /// Mean squared one-step prediction error on the estimation data.
    pub loss: f64,
    /// Number of equations (samples) the estimate used.
    pub equations: usize,
    /// Number of estimated parameters.
    pub params: usize,
}

impl Channel {
    /// Akaike's final prediction error `V (1 + d/N) / (1 − d/N)`.
    pub fn fpe(&self) -> f64 {
        let (d, n) = (self.params as f64, self.equations as f64);
        self.loss * (1.0 + d / n) / (1.0 - d / n)
    }
    /// Akaike's information criterion `ln V + 2 d / N`.
    pub fn aic(&self) -> f64 {
        self.loss.max(f64::MIN_POSITIVE).ln() + 2.0 * self.params as f64 / self.equations as f64
    }
}

/// An identified MIMO ARX model.
#[derive(Debug, Clone)]
pub struct ArxModel {
    /// The kind.
    pub kind: Kind,
    /// Sampling frequency, Hz.
    pub fs: f64,
    /// Names of the model inputs (v).
    pub inputs: Vec<String>,
    /// Names of the model outputs (w).
    pub outputs: Vec<String>,
    /// `na` per output.
    pub order: Vec<usize>,
    /// First lag of the c terms (0 or 1).
    pub c0: usize,
    /// Input delay (normal) or advance (forward inverse).
    pub delay: usize,
    /// Polynomials per output.
    pub channels: Vec<Channel>,
    /// The estimation data (drives, responses), shared, for the fit.
    estimation: (Signals, Signals),
    /// The simulation fit, computed when first asked for.
    fit_cache: std::sync::OnceLock<Vec<f64>>,
    /// What it keeps to take more data (`update`).
    learning: recursive::Learning,
}

/// Every channel of `s` as a vector in model time (reversed for a reversed-inverse model).
pub(crate) fn in_model_time(s: &Signals, reversed: bool) -> Vec<Vec<f64>> {
    s.iter_channels()
        .map(|x| {
            let mut x = x.to_vec();
            if reversed {
                x.reverse();
            }
            x
        })
        .collect()
}

/// The fit parameter η (eq. 6.7, 6.9, 6.11); it lives in `metrics`.
pub use crate::metrics::eta;

fn check_data(u: &Signals, y: &Signals) -> Result<(), IdentError> {
    if u.fs() != y.fs() || u.len() != y.len() {
        return Err(IdentError::Invalid(format!(
            "drives and responses must have the same fs and length: {} vs {}",
            u.shape(),
            y.shape()
        )));
    }
    if u.channels() == 0 || y.channels() == 0 {
        return Err(IdentError::Invalid(
            "identification needs at least one drive and one response channel".into(),
        ));
    }
    Ok(())
}

/// Identifies an ARX model of `kind` from drives `u` and responses `y` (see the module header).
pub fn arx(u: &Signals, y: &Signals, o: &ArxOptions) -> Result<ArxModel, IdentError> {
    arx_with(u, y, o, None)
}

/// As `arx`, with the lagged products of `u` and `y` already computed (`shared`, e.g. for every
/// order of a scan): used when they cover the lags this model needs, computed afresh otherwise.
/// The products of one lag difference do not depend on how many are computed, so the model is
/// the same to the bit either way.
fn arx_with(
    u: &Signals,
    y: &Signals,
    o: &ArxOptions,
    shared: Option<&LagCorr<'_>>,
) -> Result<ArxModel, IdentError> {
    let ls = arx_ls(u, y, o, shared, u.len())?;
    let mut m = match o.method {
        Method::Ls => return Ok(ls),
        Method::Iv4 => iv::iv4(&ls, u, y)?,
        Method::Armax => armax::armax(&iv::iv4(&ls, u, y)?)?,
    };
    // its parameters are not those of the products it would keep
    m.learning = recursive::Learning::None;
    Ok(m)
}

/// Least squares on the first `part` samples of `u` and `y` (all of them but in the order
/// scan, which estimates on the first part of the record as it lies; its models keep the whole
/// record as their estimation data, which the scan never reads).
fn arx_ls(
    u: &Signals,
    y: &Signals,
    o: &ArxOptions,
    shared: Option<&LagCorr<'_>>,
    part: usize,
) -> Result<ArxModel, IdentError> {
    if let Some(bs) = &o.b_structure {
        return arx_skipping(u, y, o, Some(bs), shared, part);
    }
    let first = arx_skipping(u, y, o, None, shared, part)?;
    let Some(ratio) = o.auto_delay.filter(|_| o.kind == Kind::Normal) else {
        return Ok(first);
    };
    // delay estimation: leading b terms below `ratio` of the input's largest |b| are dropped
    let skip: Vec<Vec<(usize, usize)>> = first
        .channels
        .iter()
        .map(|ch| {
            ch.b.iter()
                .map(|b| {
                    let big = b.iter().fold(0.0f64, |m, v| m.max(v.abs()));
                    let lead = b.iter().take_while(|v| v.abs() < ratio * big).count();
                    let lead = lead.min(b.len().saturating_sub(1));
                    (lead, b.len() - lead)
                })
                .collect()
        })
        .collect();
    if skip.iter().flatten().all(|(k, _)| *k == 0) {
        return Ok(first);
    }
    arx_skipping(u, y, o, Some(&skip), shared, part)
}

fn arx_skipping(
    u: &Signals,
    y: &Signals,
    o: &ArxOptions,
    b_lags: Option<&Vec<Vec<(usize, usize)>>>,
    shared: Option<&LagCorr<'_>>,
    part: usize,
) -> Result<ArxModel, IdentError> {
    check_data(u, y)?;
    let (p, q) = (u.channels(), y.channels());
    let (w_names, v_names, w_first, v_first) = match o.kind {
        Kind::Normal => (y.names(), u.names(), p, 0),
        _ => (u.names(), y.names(), 0, p),
    };
    let (nw, nv) = (w_names.len(), v_names.len());
    let order = crate::signal::per_channel(&o.order, nw, "orders", "model output")
        .map_err(IdentError::Invalid)?;
    if let Some(bad) = order.iter().find(|&&na| na > 200) {
        return Err(IdentError::Invalid(format!(
            "order {bad} is beyond 200; is that intended?"
        )));
    }
    let na_max = *order.iter().max().unwrap_or(&0);
    let c0 = usize::from(!o.cross_zero_lag) as i64;
    // input lag offset: a delay for normal models, an advance for forward inverse models
    let v_off: i64 = match o.kind {
        Kind::Normal => o.delay as i64,
        Kind::ForwardInverse => -(o.delay as i64),
        Kind::ReversedInverse => 0,
    };
    let reversed = o.kind == Kind::ReversedInverse;
    let part = part.min(u.len());
    let n = part as i64;
    if let Some(bl) = b_lags {
        if bl.len() != nw || bl.iter().any(|r| r.len() != nv) {
            return Err(IdentError::Invalid(format!(
                "the input structure needs one (nk, nb) per model output ({nw}) and model input \
                 ({nv})"
            )));
        }
        if let Some((i, j)) = (0..nw)
            .flat_map(|i| (0..nv).map(move |j| (i, j)))
            .find(|&(i, j)| bl[i][j].1 == 0 || bl[i][j].0 + bl[i][j].1 > 400)
        {
            return Err(IdentError::Invalid(format!(
                "output `{}`, input `{}`: nb must be at least 1 and nk + nb at most 400",
                w_names[i], v_names[j]
            )));
        }
    }
    let layout = Layout {
        nw,
        nv,
        w_first,
        v_first,
        c0,
        v_off,
        order: &order,
        b_lags,
    };
    let b_reach = (0..nw)
        .flat_map(|i| (0..nv).map(move |j| (i, j)))
        .map(|(i, j)| {
            let (f, c) = layout.b_of(i, j);
            f + c as i64 - 1
        })
        .max()
        .unwrap_or(0);
    let max_lag = (b_reach + v_off.max(0)).max(na_max as i64);
    let min_lag = v_off.min(0);
    let k0 = max_lag;
    let k1 = n + min_lag;
    let d_max = na_max * (nw + nv) + nv + nw;
    if k1 - k0 < (d_max as i64) * 2 {
        return Err(IdentError::Invalid(format!(
            "{} samples are too few for order {na_max} with {nw} outputs and {nv} inputs ({d_max} \
             parameters per channel); record more data or lower the order",
            part
        )));
    }
    let span = (max_lag - min_lag) as usize;
    let own;
    let lc =
        match shared.filter(|l| l.span() >= span && l.samples() == part && l.channels() == p + q) {
            Some(l) => l,
            None => {
                own = LagCorr::first(&[u.data(), y.data()], u.len(), part, span);
                &own
            }
        };
    let mut channels = Vec::with_capacity(nw);
    for (i, name) in w_names.iter().enumerate() {
        let (regs, shapes) = layout.regressors(i);
        let target = Reg {
            ch: w_first + i,
            lag: 0,
        };
        let g = lc.gram(&regs, k0, k1, reversed);
        let rhs: Vec<f64> = regs
            .iter()
            .map(|r| lc.sum(*r, target, k0, k1, reversed))
            .collect();
        let theta = solve_scaled(&g, &rhs, o.ridge)
            .map_err(|e| solve_failure(&e, name, &regs, p, u.names(), y.names()))?;
        // the loss from the normal equations: (wᵀw − 2θᵀΦᵀw + θᵀGθ) / N, no pass over the data
        let ww = lc.sum(target, target, k0, k1, reversed);
        let mut quad = 0.0;
        for (r, tr) in theta.iter().enumerate() {
            let gt: f64 = (0..theta.len()).map(|c| g.get(r, c) * theta[c]).sum();
            quad += tr * (gt - 2.0 * rhs[r]);
        }
        let equations = (k1 - k0) as usize;
        let loss = ((ww + quad) / equations as f64).max(0.0);
        channels.push(layout.channel(i, theta, &shapes, loss, equations));
    }
    let model = ArxModel {
        kind: o.kind,
        fs: u.fs(),
        inputs: v_names.to_vec(),
        outputs: w_names.to_vec(),
        order,
        c0: c0 as usize,
        delay: o.delay,
        channels,
        estimation: (u.clone(), y.clone()),
        fit_cache: std::sync::OnceLock::new(),
        // a fit of the whole record keeps its lagged products, to take more data later
        learning: if part == u.len() {
            recursive::Learning::Batch(std::sync::Arc::new(recursive::BatchState {
                records: vec![lagcorr::Sums::keep(lc, span)],
                ridge: o.ridge,
            }))
        } else {
            recursive::Learning::None
        },
    };
    let _ = q;
    Ok(model)
}

/// The regressor layout of one identification: per model output, its own past (a), every model
/// input's b polynomial (after the kind's delay or advance) and the other outputs' terms (c, from
/// lag 0 or 1) — the "full order" structure of sec. 6.2.3, or an explicit b structure.
struct Layout<'a> {
    /// Model outputs and inputs.
    nw: usize,
    nv: usize,
    /// Their first channel among the lag-correlation inputs (u's channels, then y's).
    w_first: usize,
    v_first: usize,
    /// First lag of the c terms.
    c0: i64,
    /// Input lag offset: a delay for normal models, an advance for forward-inverse models.
    v_off: i64,
    /// `na` per model output.
    order: &'a [usize],
    /// `(nk, nb)` per model output and input, instead of the full order.
    b_lags: Option<&'a Vec<Vec<(usize, usize)>>>,
}

impl Layout<'_> {
    /// (first lag, count) of the b polynomial of output `i`, input `j`.
    fn b_of(&self, i: usize, j: usize) -> (i64, usize) {
        match self.b_lags {
            Some(bl) => (bl[i][j].0 as i64, bl[i][j].1),
            None => (0, self.order[i] + 1),
        }
    }

    /// The regressors of output `i` in parameter order (a, then b per input, then c per other
    /// output), and the (first lag, count) of its b polynomials.
    fn regressors(&self, i: usize) -> (Vec<Reg>, Vec<(i64, usize)>) {
        let na = self.order[i] as i64;
        let mut regs = Vec::new();
        for l in 1..=na {
            regs.push(Reg {
                ch: self.w_first + i,
                lag: l,
            });
        }
        let shapes: Vec<(i64, usize)> = (0..self.nv).map(|j| self.b_of(i, j)).collect();
        for (j, (first, count)) in shapes.iter().enumerate() {
            for l in 0..*count as i64 {
                regs.push(Reg {
                    ch: self.v_first + j,
                    lag: first + l + self.v_off,
                });
            }
        }
        for oo in 0..self.nw {
            if oo != i {
                for l in self.c0..=na {
                    regs.push(Reg {
                        ch: self.w_first + oo,
                        lag: l,
                    });
                }
            }
        }
        (regs, shapes)
    }

    /// Output `i`'s equation from its estimated parameters `theta` (in `regressors` order).
    fn channel(
        &self,
        i: usize,
        theta: Vec<f64>,
        shapes: &[(i64, usize)],
        loss: f64,
        equations: usize,
    ) -> Channel {
        let na = self.order[i];
        let params = theta.len();
        let mut it = theta.into_iter();
        let mut a = vec![1.0];
        for _ in 1..=na {
            a.push(-it.next().unwrap_or(0.0));
        }
        let b: Vec<Vec<f64>> = shapes
            .iter()
            .map(|(_, count)| (0..*count).map(|_| it.next().unwrap_or(0.0)).collect())
            .collect();
        let b_first: Vec<i64> = shapes.iter().map(|(first, _)| first + self.v_off).collect();
        let c: Vec<Vec<f64>> = (0..self.nw)
            .map(|oo| {
                if oo == i {
                    Vec::new()
                } else {
                    (self.c0..=na as i64)
                        .map(|_| it.next().unwrap_or(0.0))
                        .collect()
                }
            })
            .collect();
        Channel {
            a,
            b,
            b_first,
            c,
            loss,
            equations,
            params,
        }
    }
}

/// The identification error of a failed solve of channel `channel`: for a rank deficiency,
/// which regressors are involved, from the eigenvector of the smallest eigenvalue.
fn solve_failure(
    e: &SolveError,
    channel: &str,
    regs: &[Reg],
    p: usize,
    u_names: &[String],
    y_names: &[String],
) -> IdentError {
    match e {
        SolveError::Singular(v) => {
            let mut idx: Vec<usize> = (0..v.len()).collect();
            idx.sort_by(|a, b| v[*b].abs().total_cmp(&v[*a].abs()));
            let name = |r: &Reg| {
                let (what, n) = if r.ch < p {
                    ("drive", &u_names[r.ch])
                } else {
                    ("response", &y_names[r.ch - p])
                };
                format!("{what} `{n}`(k−{})", r.lag)
            };
            let dependent: Vec<String> = idx
                .iter()
                .take_while(|&&i| v[i].abs() > 0.1 * v[idx[0]].abs())
                .take(6)
                .map(|&i| name(&regs[i]))
                .collect();
            IdentError::RankDeficient {
                channel: channel.to_string(),
                dependent,
            }
        }
        SolveError::Other(m) => IdentError::Invalid(format!("channel `{channel}`: {m}")),
    }
}

enum SolveError {
    /// The eigenvector of the smallest eigenvalue of the scaled problem.
    Singular(Vec<f64>),
    Other(String),
}

/// The column scaling of normal equations: D = diag(G)^−½ (0 where a diagonal entry is not
/// positive) and D G D.
pub(crate) fn column_scaled(g: &Mat) -> (Vec<f64>, Mat) {
    let d = g.rows();
    let scale: Vec<f64> = (0..d)
        .map(|i| {
            let v = g.get(i, i);
            if v > 0.0 {
                1.0 / v.sqrt()
            } else {
                0.0
            }
        })
        .collect();
    let mut gs = Mat::zeros(d, d);
    for i in 0..d {
        for j in 0..d {
            gs.set(i, j, g.get(i, j) * scale[i] * scale[j]);
        }
    }
    (scale, gs)
}

/// Solves `G θ = r` with column scaling (`D G D`, D = diag(G)^−½), optional ridge, Cholesky.
fn solve_scaled(g: &Mat, r: &[f64], ridge: f64) -> Result<Vec<f64>, SolveError> {
    let d = r.len();
    let (scale, mut gs) = column_scaled(g);
    if let Some(i) = scale.iter().position(|s| *s == 0.0) {
        let mut v = vec![0.0; d];
        v[i] = 1.0;
        return Err(SolveError::Singular(v));
    }
    if ridge > 0.0 {
        for i in 0..d {
            gs.set(i, i, gs.get(i, i) + ridge);
        }
    }
    let rs = Mat::from_rows(
        &r.iter()
            .zip(&scale)
            .map(|(v, s)| vec![v * s])
            .collect::<Vec<_>>(),
    )
    .map_err(|e| SolveError::Other(e.to_string()))?;
    // condition check on the scaled problem: a singular or near-singular Gram is refused
    let ok = solve_spd(&gs, &rs);
    let needs_check = ok.is_none() || d <= 400;
    if needs_check && ridge == 0.0 {
        let (vals, vecs) = symmetric_eigen(&gs).map_err(|e| SolveError::Other(e.to_string()))?;
        let (lo, hi) = (vals[0], vals[d - 1]);
        if lo.is_nan() || lo <= 1e-12 * hi {
            return Err(SolveError::Singular(
                (0..d).map(|i| vecs.get(i, 0)).collect(),
            ));
        }
    }
    let x = ok.ok_or_else(|| SolveError::Singular(vec![1.0; d]))?;
    Ok((0..d).map(|i| x.get(i, 0) * scale[i]).collect())
}

impl ArxModel {
    /// Simulation fit η per output on the estimation data, in % (eq. 6.7 for normal models, 6.9
    /// for inverse ones), simulated from the measured first samples; infinite for a model whose
    /// simulation diverges (an unstable inverse, sec. 7.2). Computed once, when first asked for.
    pub fn fit(&self) -> Vec<f64> {
        self.fit_cache
            .get_or_init(|| {
                let (u, y) = &self.estimation;
                let (vin, wref) = match self.kind {
                    Kind::Normal => (u, y),
                    _ => (y, u),
                };
                match self.simulate_with_start(vin, Some(wref)) {
                    Ok(sim) => (0..self.n_outputs())
                        .map(|i| eta(wref.channel(i), sim.channel(i)))
                        .collect(),
                    Err(_) => vec![f64::INFINITY; self.n_outputs()],
                }
            })
            .clone()
    }

    /// Number of model inputs.
    pub fn n_inputs(&self) -> usize {
        self.inputs.len()
    }
    /// Number of model outputs.
    pub fn n_outputs(&self) -> usize {
        self.outputs.len()
    }

    /// The model's response to `v` (for inverse kinds: the drives for the responses `v`), from
    /// rest. A reversed-inverse model reverses `v`, runs and reverses the result back.
    pub fn simulate(&self, v: &Signals) -> Result<Signals, IdentError> {
        self.simulate_with_start(v, None)
    }

    /// As `simulate`, but with the first `na` samples of every output taken from `start` (the
    /// measured outputs), as a fit on estimation data does.
    pub fn simulate_with_start(
        &self,
        v: &Signals,
        start: Option<&Signals>,
    ) -> Result<Signals, IdentError> {
        self.equations()
            .simulate(v, start)
            .map_err(IdentError::from)
    }

    /// The model as a set of difference equations (for conversion to state space and the
    /// ARX-level inversions).
    pub fn equations(&self) -> ArxSet {
        let eqs = self
            .channels
            .iter()
            .map(|ch| Equation {
                a: ch.a.clone(),
                b: ch
                    .b
                    .iter()
                    .zip(&ch.b_first)
                    .map(|(b, &first)| Lagged {
                        first,
                        coef: b.clone(),
                    })
                    .collect(),
                c: ch
                    .c
                    .iter()
                    .map(|c| Lagged {
                        first: self.c0 as i64,
                        coef: c.clone(),
                    })
                    .collect(),
            })
            .collect();
        ArxSet {
            kind: self.kind,
            fs: self.fs,
            inputs: self.inputs.clone(),
            outputs: self.outputs.clone(),
            eqs,
        }
    }
}

impl ArxModel {
    /// One-step-ahead prediction errors on the estimation data (measured past outputs and
    /// inputs), in the original time order.
    pub fn residuals(&self) -> Result<Signals, IdentError> {
        let (u, y) = &self.estimation;
        let n = u.len();
        let mut out = Vec::with_capacity(self.n_outputs() * n);
        let (uc, yc): (Vec<&[f64]>, Vec<&[f64]>) =
            (u.iter_channels().collect(), y.iter_channels().collect());
        self.prediction_errors(&uc, &yc, n, |_, e| out.extend_from_slice(e));
        Signals::from_channel_major(
            self.fs,
            self.outputs.clone(),
            vec![String::new(); self.n_outputs()],
            out,
        )
        .map_err(IdentError::from)
    }

    /// The one-step-ahead prediction errors of every model output over drives `u` and
    /// responses `y` (channels of `n` samples, in the original time order; any part of a
    /// record, as it lies): `each(i, e_i)` with e_i in the original time order, zero over the
    /// first `na + delay` samples in model time. One output's errors at a time, no copy of the
    /// data: e_i = w_i − Σ (coefficient × the regressor channel shifted by its lag, zero outside
    /// the record; a reversed model's lags look ahead in the original time), the terms of
    /// A(q)w_i − B(q)v − C(q)w (eq. 4.1) taken over blocks of samples that stay in the cache.
    fn prediction_errors(
        &self,
        u: &[&[f64]],
        y: &[&[f64]],
        n: usize,
        mut each: impl FnMut(usize, &[f64]),
    ) {
        const BLOCK: usize = 2048;
        let (v, w) = match self.kind {
            Kind::Normal => (u, y),
            _ => (y, u),
        };
        // a lag l in model time is sample t − l (normal) or t + l (reversed) of the record
        let sign: i64 = if self.kind == Kind::ReversedInverse {
            -1
        } else {
            1
        };
        let na_max = *self.order.iter().max().unwrap_or(&0);
        let k0 = (na_max + self.delay).min(n);
        // output i's errors into `e`
        let one = |i: usize, e: &mut [f64]| {
            let ch = &self.channels[i];
            // (coefficient on e, channel, shift s: the term is coefficient × x(t − s))
            let mut terms: Vec<(f64, &[f64], i64)> = Vec::new();
            for (l, a) in ch.a.iter().enumerate().skip(1) {
                terms.push((*a, w[i], sign * l as i64));
            }
            for (j, b) in ch.b.iter().enumerate() {
                for (l, bl) in b.iter().enumerate() {
                    terms.push((-bl, v[j], sign * (l as i64 + ch.b_first[j])));
                }
            }
            for (oo, c) in ch.c.iter().enumerate() {
                for (idx, cl) in c.iter().enumerate() {
                    terms.push((-cl, w[oo], sign * (idx + self.c0) as i64));
                }
            }
            e.copy_from_slice(&w[i][..n]);
            for t0 in (0..n).step_by(BLOCK) {
                let t1 = (t0 + BLOCK).min(n);
                for &(coef, x, shift) in &terms {
                    // the samples t of this block with 0 ≤ t − shift < n
                    let lo = (t0 as i64).max(shift).max(0) as usize;
                    let hi = (t1 as i64).min(n as i64 + shift).max(lo as i64) as usize;
                    if lo >= hi {
                        continue;
                    }
                    let src = &x[(lo as i64 - shift) as usize..(hi as i64 - shift) as usize];
                    for (et, xt) in e[lo..hi].iter_mut().zip(src) {
                        *et += coef * xt;
                    }
                }
            }
            // the first samples in model time have no full past: no prediction there
            if sign > 0 {
                e[..k0].iter_mut().for_each(|x| *x = 0.0);
            } else {
                e[n - k0..].iter_mut().for_each(|x| *x = 0.0);
            }
        };
        // two outputs at a time, one on each of two threads (each output alone: the same bits
        // whatever the machine), told in output order
        let outputs = self.channels.len();
        let (mut e, mut f) = (vec![0.0; n], vec![0.0; n]);
        for i in (0..outputs).step_by(2) {
            if i + 1 < outputs {
                std::thread::scope(|sc| {
                    sc.spawn(|| one(i + 1, &mut f));
                    one(i, &mut e);
                });
                each(i, &e);
                each(i + 1, &f);
            } else {
                one(i, &mut e);
                each(i, &e);
            }
        }
    }

    /// Whiteness and independence tests of the residuals (sec. 6.2.2): normalised
    /// autocorrelation for lags 1…`lags` and cross-correlation with every model input for lags
    /// −`lags`…`lags`, against the 99 % bound 2.58/√N.
    pub fn residual_analysis(&self, lags: usize) -> Result<ResidualReport, IdentError> {
        let e = self.residuals()?;
        let (u, y) = &self.estimation;
        let v = if self.kind == Kind::Normal { u } else { y };
        let na_max = *self.order.iter().max().unwrap_or(&0);
        let skip = na_max + self.delay;
        let n = e.len().saturating_sub(2 * skip);
        let bound = 2.58 / (n.max(1) as f64).sqrt();
        let corr = |a: &[f64], b: &[f64], tau: i64| -> f64 {
            let (a, b) = (&a[skip..a.len() - skip], &b[skip..b.len() - skip]);
            let m = a.len() as i64;
            let mut s = 0.0;
            for t in 0..m {
                let t2 = t + tau;
                if t2 >= 0 && t2 < m {
                    s += a[t as usize] * b[t2 as usize];
                }
            }
            s
        };
        let mut report = ResidualReport {
            bound,
            auto: Vec::new(),
            cross: Vec::new(),
            white: Vec::new(),
            independent: Vec::new(),
            lags,
        };
        for i in 0..e.channels() {
            let ei = e.channel(i);
            let r0 = corr(ei, ei, 0).max(f64::MIN_POSITIVE);
            let auto: Vec<f64> = (1..=lags as i64).map(|t| corr(ei, ei, t) / r0).collect();
            let mut cross = Vec::new();
            for j in 0..v.channels() {
                let vj = v.channel(j);
                let s0 = (r0 * corr(vj, vj, 0)).sqrt().max(f64::MIN_POSITIVE);
                cross.push(
                    (-(lags as i64)..=lags as i64)
                        .map(|t| corr(vj, ei, t) / s0)
                        .collect::<Vec<_>>(),
                );
            }
            report.white.push(auto.iter().all(|r| r.abs() < bound));
            report
                .independent
                .push(cross.iter().flatten().all(|r| r.abs() < bound));
            report.auto.push(auto);
            report.cross.push(cross);
        }
        Ok(report)
    }
}

/// Residual tests of a model.
#[derive(Debug, Clone, PartialEq)]
pub struct ResidualReport {
    /// The 99 % confidence bound on a normalised correlation, 2.58/√N.
    pub bound: f64,
    /// Per output: autocorrelation of the residuals, lags 1…`lags`.
    pub auto: Vec<Vec<f64>>,
    /// Per output, per model input: cross-correlation, lags −`lags`…`lags`.
    pub cross: Vec<Vec<Vec<f64>>>,
    /// Per output: all autocorrelations inside the bound.
    pub white: Vec<bool>,
    /// Per output: all cross-correlations inside the bound.
    pub independent: Vec<bool>,
    /// The number of lags.
    pub lags: usize,
}

/// One order of an order scan.
#[derive(Debug, Clone, PartialEq)]
pub struct ScanRow {
    /// The order na (all channels).
    pub order: usize,
    /// Validation fit η per channel, % (simulation on the validation part).
    pub fit: Vec<f64>,
    /// Mean of `fit`.
    pub mean_fit: f64,
    /// The simulation on the validation part stayed finite.
    pub stable: bool,
    /// Mean squared one-step prediction error on the validation part, averaged over channels.
    pub prediction_error: f64,
    /// Mean FPE and AIC over the channels (estimation part).
    pub fpe: f64,
    /// Mean AIC.
    pub aic: f64,
    /// The recommended order.
    pub recommended: bool,
    /// Why (on the recommended row) or why not.
    pub reason: String,
}

/// Order scan (sec. 6.2.2, 8.6): every order fitted on the first `1 − validation` of the record and
/// judged by simulation on the rest; the smallest stable order whose mean validation fit is within
/// 10 % (relative, or 0.1 percentage points) of the best is recommended.
pub fn scan(
    u: &Signals,
    y: &Signals,
    base: &ArxOptions,
    orders: &[usize],
    validation: f64,
) -> Result<Vec<ScanRow>, IdentError> {
    scan_with_progress(u, y, base, orders, validation, &mut |_, _| {})
}

/// The models of `base` at each of `orders` (one `na` for every output), identified from one
/// pass of lagged products over `u` and `y` — the largest order's, with the delay or advance —
/// instead of one pass per order; the same models, to the bit, as `arx` at each order. An order
/// the data cannot determine gives its error in its place.
pub fn arx_orders(
    u: &Signals,
    y: &Signals,
    base: &ArxOptions,
    orders: &[usize],
) -> Vec<Result<ArxModel, IdentError>> {
    let shared = shared_products(u, y, base, orders);
    orders
        .iter()
        .map(|&na| {
            let o = ArxOptions {
                order: vec![na],
                ..base.clone()
            };
            arx_with(u, y, &o, shared.as_ref())
        })
        .collect()
}

/// The lagged products that serve every order of `orders`: the largest order's lags, with the
/// delay or advance (an explicit b structure that reaches further gets its own).
fn shared_products<'a>(
    u: &'a Signals,
    y: &'a Signals,
    base: &ArxOptions,
    orders: &[usize],
) -> Option<LagCorr<'a>> {
    let reach = (orders.iter().max().copied().unwrap_or(0) + base.delay).min(u.len() / 2);
    (u.len() == y.len() && !u.is_empty())
        .then(|| LagCorr::new(&[u.data(), y.data()], u.len(), reach))
}

/// `scan`, telling `progress(done, total)` after every order.
pub fn scan_with_progress(
    u: &Signals,
    y: &Signals,
    base: &ArxOptions,
    orders: &[usize],
    validation: f64,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<Vec<ScanRow>, IdentError> {
    check_data(u, y)?;
    if orders.is_empty() {
        return Err(IdentError::Invalid("no orders to scan".into()));
    }
    if !(0.05..=0.9).contains(&validation) {
        return Err(IdentError::Invalid(format!(
            "validation fraction {validation} must lie in 0.05…0.9"
        )));
    }
    let n = u.len();
    let cut = ((1.0 - validation) * n as f64).round() as usize;
    // least squares estimates on the first part of the record as it lies (lagged products over
    // its first `cut` samples); IV and ARMAX filter their data, so they get the part as a record
    // of its own
    let copies = if base.method == Method::Ls {
        None
    } else {
        let split = |s: &Signals| -> Result<Signals, IdentError> {
            s.slice_samples(0, cut).map_err(IdentError::from)
        };
        Some((split(u)?, split(y)?))
    };
    let mut rows = Vec::with_capacity(orders.len());
    // one pass of lagged products for every order (`arx_orders`)
    let reach = (orders.iter().max().copied().unwrap_or(0) + base.delay).min(cut / 2);
    let shared = match &copies {
        None => (cut > 0).then(|| LagCorr::first(&[u.data(), y.data()], n, cut, reach)),
        Some((ue, ye)) => shared_products(ue, ye, base, orders),
    };
    // the validation part, as it lies
    let nv = n - cut;
    let uv: Vec<&[f64]> = u.iter_channels().map(|c| &c[cut..]).collect();
    let yv: Vec<&[f64]> = y.iter_channels().map(|c| &c[cut..]).collect();
    for (done, &na) in orders.iter().enumerate() {
        progress(done, orders.len());
        // a long scan stops between two orders once the run's wall-clock limit is past
        crate::budget::check_time(&format!("the scan's order {na}"))
            .map_err(IdentError::Invalid)?;
        let o = ArxOptions {
            order: vec![na],
            ..base.clone()
        };
        // an order the data cannot determine (over-parameterised noise-free data) is a row, not
        // the end of the scan
        let fitted = match &copies {
            None => arx_ls(u, y, &o, shared.as_ref(), cut),
            Some((ue, ye)) => arx_with(ue, ye, &o, shared.as_ref()),
        };
        let m = match fitted {
            Ok(m) => m,
            Err(e) => {
                rows.push(ScanRow {
                    order: na,
                    prediction_error: f64::INFINITY,
                    fit: Vec::new(),
                    mean_fit: f64::INFINITY,
                    stable: false,
                    fpe: f64::INFINITY,
                    aic: f64::INFINITY,
                    recommended: false,
                    reason: format!("not estimable: {e}"),
                });
                continue;
            }
        };
        let (vin, wref) = match o.kind {
            Kind::Normal => (&uv, &yv),
            _ => (&yv, &uv),
        };
        let (fit, stable) = match m.equations().simulate_channels(vin, nv, Some(wref)) {
            Ok(sim) => (
                (0..m.n_outputs())
                    .map(|i| eta(wref[i], &sim[i * nv..(i + 1) * nv]))
                    .collect::<Vec<_>>(),
                true,
            ),
            Err(_) => (vec![f64::INFINITY; m.n_outputs()], false),
        };
        let k = m.channels.len() as f64;
        // one-step prediction errors of the same model on the validation data
        let skip = (*m.order.iter().max().unwrap_or(&0) + m.delay).min(nv / 2);
        let len = nv.saturating_sub(2 * skip).max(1);
        let mut sum = 0.0;
        m.prediction_errors(&uv, &yv, nv, |_, e| {
            sum += e[skip..nv - skip].iter().map(|v| v * v).sum::<f64>() / len as f64;
        });
        let prediction_error = sum / k;
        rows.push(ScanRow {
            order: na,
            prediction_error,
            mean_fit: fit.iter().sum::<f64>() / fit.len() as f64,
            fit,
            stable,
            fpe: m.channels.iter().map(|c| c.fpe()).sum::<f64>() / k,
            aic: m.channels.iter().map(|c| c.aic()).sum::<f64>() / k,
            recommended: false,
            reason: String::new(),
        });
    }
    let best = rows
        .iter()
        .filter(|r| r.stable && r.mean_fit.is_finite())
        .map(|r| (r.mean_fit, r.order))
        .min_by(|a, b| a.0.total_cmp(&b.0));
    match best {
        None => {
            for r in rows.iter_mut().filter(|r| r.reason.is_empty()) {
                r.reason = "unstable on the validation data: no order of this kind is usable; try \
                            another kind (reversed_inverse, normal) or the LQ servo-controller"
                    .into();
            }
        }
        Some((best_fit, best_order)) => {
            let limit = (best_fit * 1.1).max(best_fit + 0.1);
            let pick = rows
                .iter()
                .filter(|r| r.stable && r.mean_fit <= limit)
                .map(|r| r.order)
                .min()
                .unwrap_or(best_order);
            for r in &mut rows {
                r.recommended = r.order == pick;
                r.reason = if r.reason.starts_with("not estimable") {
                    std::mem::take(&mut r.reason)
                } else if !r.stable {
                    "unstable: its simulation diverges on the validation data".into()
                } else if r.recommended {
                    format!(
                        "smallest order whose validation η {} % (lower is better) is within 10 % \
                         of the best ({} % at order {best_order})",
                        crate::human::sig3(r.mean_fit),
                        crate::human::sig3(best_fit)
                    )
                } else if r.order < pick {
                    format!(
                        "validation η {} % is more than 10 % above the best",
                        crate::human::sig3(r.mean_fit)
                    )
                } else {
                    "no better than the recommended order, with more parameters".into()
                };
            }
        }
    }
    progress(orders.len(), orders.len());
    Ok(rows)
}

/// The regressors of output `i` of `m`'s structure (own lags, inputs, cross outputs), on
/// channels numbered by `w_ch` (model outputs) and `v_ch` (model inputs), in θ order.
pub(crate) fn regs_of(
    m: &ArxModel,
    i: usize,
    w_ch: &dyn Fn(usize) -> usize,
    v_ch: &dyn Fn(usize) -> usize,
) -> Vec<Reg> {
    let ch = &m.channels[i];
    let mut regs = Vec::new();
    for l in 1..ch.a.len() {
        regs.push(Reg {
            ch: w_ch(i),
            lag: l as i64,
        });
    }
    for (j, b) in ch.b.iter().enumerate() {
        for l in 0..b.len() {
            regs.push(Reg {
                ch: v_ch(j),
                lag: ch.b_first[j] + l as i64,
            });
        }
    }
    for (oo, c) in ch.c.iter().enumerate() {
        for l in 0..c.len() {
            regs.push(Reg {
                ch: w_ch(oo),
                lag: (m.c0 + l) as i64,
            });
        }
    }
    regs
}

/// The channel `old` with new parameters `theta` (in the order of `regs_of`).
pub(crate) fn with_theta(old: &Channel, theta: &[f64]) -> Channel {
    let mut it = theta.iter().copied();
    let mut a = vec![1.0];
    for _ in 1..old.a.len() {
        a.push(-it.next().unwrap_or(0.0));
    }
    let b = old
        .b
        .iter()
        .map(|b| b.iter().map(|_| it.next().unwrap_or(0.0)).collect())
        .collect();
    let c = old
        .c
        .iter()
        .map(|c| c.iter().map(|_| it.next().unwrap_or(0.0)).collect())
        .collect();
    Channel {
        a,
        b,
        b_first: old.b_first.clone(),
        c,
        loss: old.loss,
        equations: old.equations,
        params: old.params,
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::excite::{random, Psd, RandomSpec};

    /// Random drives that start and end at rest (1 s fades), so that simulations from rest in
    /// either direction of time are exact.
    pub(crate) fn drive(ch: usize, n: usize, seed: u64) -> Signals {
        random(&RandomSpec {
            channels: ch,
            fs: 100.0,
            duration: n as f64 / 100.0,
            band: (0.0, 50.0),
            rms: vec![1.0],
            psd: Psd::Flat,
            seed,
            fade: 1.0,
        })
        .unwrap()
    }

    fn spec_like(s: &Signals) -> RandomSpec {
        RandomSpec {
            channels: s.channels(),
            fs: s.fs(),
            duration: s.duration(),
            band: (0.0, s.fs() / 2.0),
            rms: vec![1.0],
            psd: Psd::Flat,
            seed: 0,
            fade: 0.0,
        }
    }

    /// y(k) − 0.5 y(k−1) + 0.2 y(k−2) = 0.2 u(k) − 0.1 u(k−1) + 0.4 u(k−2) (thesis eq. 7.1–7.2).
    fn siso(u: &Signals) -> Signals {
        siso_with(u, &vec![0.0; u.len()])
    }

    /// The same system with an equation error: A(q) y = B(q) u + e (the ARX noise model).
    fn siso_with(u: &Signals, e: &[f64]) -> Signals {
        let x = u.channel(0);
        let mut y = vec![0.0; x.len()];
        for k in 0..x.len() {
            let g = |t: i64, s: &[f64]| if t >= 0 { s[t as usize] } else { 0.0 };
            let k_ = k as i64;
            y[k] = 0.5 * g(k_ - 1, &y) - 0.2 * g(k_ - 2, &y)
                + 0.2 * x[k]
                + -0.1 * g(k_ - 1, x)
                + 0.4 * g(k_ - 2, x)
                + e[k];
        }
        Signals::from_channels(100.0, vec![y], Some(vec!["y".into()])).unwrap()
    }

    pub(crate) fn opts(kind: Kind, na: usize) -> ArxOptions {
        ArxOptions::least_squares(kind, vec![na])
    }

    fn close(a: &[f64], b: &[f64], tol: f64) {
        assert_eq!(a.len(), b.len(), "{a:?} vs {b:?}");
        for (x, y) in a.iter().zip(b) {
            assert!((x - y).abs() < tol, "{a:?} vs {b:?}");
        }
    }

    #[test]
    fn thesis_siso_system_in_all_three_kinds() {
        // the drive is followed by 2 s of rest, so the response has died away by the record's end
        // and a reversed-time simulation from rest is exact
        let rest = Signals::zeros(100.0, 1, 200).unwrap();
        let u = drive(1, 5000, 1).append(&rest).unwrap();
        let u = u.with_names(vec!["u".into()]).unwrap();
        let y = siso(&u);
        // normal: eq. 7.1–7.2
        let m = arx(&u, &y, &opts(Kind::Normal, 2)).unwrap();
        close(&m.channels[0].a, &[1.0, -0.5, 0.2], 1e-9);
        close(&m.channels[0].b[0], &[0.2, -0.1, 0.4], 1e-9);
        assert!(m.fit()[0] < 1e-7, "{:?}", m.fit());
        // forward inverse: eq. 7.3–7.4 (unstable inverse, identified all the same)
        let f = arx(&u, &y, &opts(Kind::ForwardInverse, 2)).unwrap();
        close(&f.channels[0].a, &[1.0, -0.5, 2.0], 1e-8);
        close(&f.channels[0].b[0], &[5.0, -2.5, 1.0], 1e-8);
        assert!(
            f.fit()[0].is_infinite(),
            "an unstable inverse has no finite fit"
        );
        // reversed inverse: eq. 7.5–7.6, and it reproduces the input
        let r = arx(&u, &y, &opts(Kind::ReversedInverse, 2)).unwrap();
        close(&r.channels[0].a, &[1.0, -0.25, 0.5], 1e-9);
        close(&r.channels[0].b[0], &[0.5, -1.25, 2.5], 1e-9);
        assert!(r.fit()[0] < 1e-7, "{:?}", r.fit());
        let back = r.simulate(&y).unwrap();
        assert!(eta(u.channel(0), back.channel(0)) < 1e-7);
    }

    #[test]
    fn coupled_two_by_two_and_non_square_reversed_inverse() {
        // a coupled 2-in/2-out system with cross terms, simulated from its ARX equations
        let u = drive(2, 20000, 2);
        let n = u.len();
        let (u1, u2) = (u.channel(0), u.channel(1));
        let mut y1 = vec![0.0; n];
        let mut y2 = vec![0.0; n];
        for k in 2..n {
            y1[k] = 0.6 * y1[k - 1] - 0.3 * y1[k - 2] + 0.1 * y2[k - 1] - 0.05 * y2[k - 2]
                + 0.5 * u1[k]
                + 0.2 * u1[k - 1]
                + 0.1 * u2[k - 1];
            y2[k] = 0.4 * y2[k - 1] - 0.1 * y2[k - 2] + 0.2 * y1[k - 1] + 0.3 * u2[k]
                - 0.1 * u2[k - 2]
                + 0.05 * u1[k - 1];
        }
        let y = Signals::from_channels(100.0, vec![y1, y2], None).unwrap();
        let m = arx(&u, &y, &opts(Kind::Normal, 2)).unwrap();
        close(&m.channels[0].a, &[1.0, -0.6, 0.3], 1e-9);
        close(&m.channels[0].b[0], &[0.5, 0.2, 0.0], 1e-9);
        close(&m.channels[0].b[1], &[0.0, 0.1, 0.0], 1e-9);
        close(&m.channels[0].c[1], &[0.1, -0.05], 1e-9);
        close(&m.channels[1].c[0], &[0.2, 0.0], 1e-9);
        assert!(m.fit().iter().all(|f| *f < 1e-6), "{:?}", m.fit());
        // with zero-lag cross terms (App. C, eq. 6.5) noise-free outputs are exact linear
        // combinations of each other's regressors: the problem is singular, and says so
        let e = arx(
            &u,
            &y,
            &ArxOptions {
                cross_zero_lag: true,
                ..opts(Kind::Normal, 2)
            },
        )
        .unwrap_err();
        let IdentError::RankDeficient { dependent, .. } = &e else {
            panic!("{e:?}")
        };
        assert!(dependent.iter().any(|d| d == "response `ch2`(k−0)"), "{e}");
        // with measurement noise the problem is regular again (its parameters are one of many
        // equivalent parameterisations of the coupled pair, so only the behaviour is compared):
        // the coupled simulation, solving for both outputs at every step, fits to the noise level
        let noise = random(&RandomSpec {
            rms: vec![0.002],
            seed: 9,
            ..spec_like(&y)
        })
        .unwrap();
        let noisy = y.add(&noise).unwrap();
        let z = arx(
            &u,
            &noisy,
            &ArxOptions {
                cross_zero_lag: true,
                ..opts(Kind::Normal, 2)
            },
        )
        .unwrap();
        assert!(z.fit().iter().all(|f| *f < 2.0), "{:?}", z.fit());
    }

    #[test]
    fn six_responses_of_two_actuators_as_a_reversed_inverse() {
        // two actuators with maximum-phase dynamics (largest b at the largest lag, as in sec. 7.2),
        // so that the reversed inverse is stable; six transducers see mixtures of the two
        let u = drive(2, 20000, 4);
        let n = u.len();
        let (u1, u2) = (u.channel(0), u.channel(1));
        let mut x1 = vec![0.0; n];
        let mut x2 = vec![0.0; n];
        for k in 2..n {
            x1[k] =
                0.5 * x1[k - 1] - 0.2 * x1[k - 2] + 0.2 * u1[k] - 0.1 * u1[k - 1] + 0.4 * u1[k - 2];
            x2[k] = 0.3 * x2[k - 1] - 0.1 * x2[k - 2]
                + 0.1 * u2[k]
                + 0.05 * u2[k - 1]
                + 0.3 * u2[k - 2]
                + 0.05 * u1[k - 2];
        }
        let mix = [
            (1.0, 0.0),
            (0.0, 1.0),
            (0.7, 0.3),
            (-0.4, 0.9),
            (0.2, -0.6),
            (1.1, 0.5),
        ];
        let six: Vec<Vec<f64>> = mix
            .iter()
            .map(|(a, b)| x1.iter().zip(&x2).map(|(p, q)| a * p + b * q).collect())
            .collect();
        let y6 = Signals::from_channels(100.0, six, None).unwrap();
        // noise-free responses of two inputs are linearly related, so the normal equations of
        // the six-response inverse are singular: every solution reproduces the inputs, and a
        // tiny ridge picks one (measured, noisy responses need none)
        let e = arx(&u, &y6, &opts(Kind::ReversedInverse, 2)).unwrap_err();
        assert!(matches!(e, IdentError::RankDeficient { .. }), "{e}");
        let r = arx(
            &u,
            &y6,
            &ArxOptions {
                ridge: 1e-10,
                ..opts(Kind::ReversedInverse, 2)
            },
        )
        .unwrap();
        assert_eq!((r.n_inputs(), r.n_outputs()), (6, 2));
        let back = r.simulate(&y6).unwrap();
        for c in 0..2 {
            assert!(eta(u.channel(c), back.channel(c)) < 0.01, "{:?}", r.fit());
        }
    }

    #[test]
    fn scan_finds_the_true_order_and_residuals_are_white() {
        // the thesis' SISO system (order 2) with a white equation error (the ARX noise model)
        let u = drive(1, 20000, 5);
        let clean = siso(&u);
        let noise = random(&RandomSpec {
            rms: vec![0.01 * clean.rms()[0]],
            seed: 6,
            fade: 0.0,
            ..spec_like(&clean)
        })
        .unwrap();
        let y = siso_with(&u, noise.channel(0));
        let rows = scan(&u, &y, &opts(Kind::Normal, 1), &[1, 2, 3, 4, 5], 0.3).unwrap();
        let rec: Vec<usize> = rows
            .iter()
            .filter(|r| r.recommended)
            .map(|r| r.order)
            .collect();
        assert_eq!(rec, vec![2], "{rows:#?}");
        assert!(
            rows[0].mean_fit > 2.0 * rows[1].mean_fit,
            "order 1 is clearly worse"
        );
        // the validation one-step prediction error reaches the noise variance at the true order
        let var = noise.rms()[0].powi(2);
        assert!(
            (rows[1].prediction_error / var - 1.0).abs() < 0.1,
            "{rows:#?}"
        );
        assert!(rows[0].prediction_error > 1.5 * rows[1].prediction_error);
        // the true structure leaves residuals that are white and independent of the input
        let m = arx(&u, &y, &opts(Kind::Normal, 2)).unwrap();
        let r = m.residual_analysis(20).unwrap();
        assert!(r.white[0] && r.independent[0], "{r:?}");
        // FPE: the loss equals the noise variance (to a few per cent)
        let var = noise.rms()[0].powi(2);
        assert!((m.channels[0].loss / var - 1.0).abs() < 0.05);
        // an order-1 model leaves coloured residuals
        let m1 = arx(&u, &y, &opts(Kind::Normal, 1)).unwrap();
        assert!(!m1.residual_analysis(20).unwrap().white[0]);
        // output (measurement) noise instead of an equation error colours the ARX residuals by
        // A(q): autocorrelation (a1 + a1 a2)/(1 + a1² + a2²) = −0.465 at lag 1 — the reason for
        // IV4 and ARMAX
        let yo = clean.add(&noise).unwrap();
        let mo = arx(&u, &yo, &opts(Kind::Normal, 2)).unwrap();
        let ro = mo.residual_analysis(5).unwrap();
        assert!(
            !ro.white[0] && (ro.auto[0][0] + 0.465).abs() < 0.03,
            "{:?}",
            ro.auto[0]
        );
    }

    #[test]
    fn delays_are_estimated_from_small_leading_b_terms() {
        // y(k) = 0.6 y(k−1) + 0.5 u1(k−2) + 0.3 u2(k−1): delays 2 and 1
        let u = drive(2, 10000, 11);
        let n = u.len();
        let (u1, u2) = (u.channel(0), u.channel(1));
        let mut y = vec![0.0; n];
        for k in 2..n {
            y[k] = 0.6 * y[k - 1] + 0.5 * u1[k - 2] + 0.3 * u2[k - 1];
        }
        let y = Signals::from_channels(100.0, vec![y], None).unwrap();
        let m = arx(
            &u,
            &y,
            &ArxOptions {
                auto_delay: Some(0.05),
                ..opts(Kind::Normal, 2)
            },
        )
        .unwrap();
        assert_eq!(m.channels[0].b_first, vec![2, 1]);
        close(&m.channels[0].b[0], &[0.5], 1e-9);
        close(&m.channels[0].b[1], &[0.3, 0.0], 1e-9);
        assert!(m.fit()[0] < 1e-6);
        // the same structure given explicitly: nk = 2, nb = 1 and nk = 1, nb = 1
        let e = arx(
            &u,
            &y,
            &ArxOptions {
                b_structure: Some(vec![vec![(2, 1), (1, 1)]]),
                ..opts(Kind::Normal, 1)
            },
        )
        .unwrap();
        close(&e.channels[0].a, &[1.0, -0.6], 1e-9);
        close(&e.channels[0].b[0], &[0.5], 1e-9);
        close(&e.channels[0].b[1], &[0.3], 1e-9);
        assert_eq!(e.channels[0].params, 3);
    }

    /// Coloured (output) noise biases least squares; IV4 and ARMAX are consistent. Monte-Carlo
    /// over 12 seeds: the IV4 and ARMAX means of every parameter lie within 4 standard errors of
    /// the truth, while the LS mean of a1 is more than 10 standard errors away.
    #[test]
    fn iv4_removes_the_bias_of_least_squares_under_output_noise() {
        let truth = [-0.5, 0.2, 0.2, -0.1, 0.4]; // a1 a2 b0 b1 b2
        let (mut ls, mut iv, mut pem) = (Vec::new(), Vec::new(), Vec::new());
        for seed in 0..12u64 {
            let u = drive(1, 20000, 100 + seed);
            let clean = siso(&u);
            let noise = random(&RandomSpec {
                rms: vec![0.3 * clean.rms()[0]],
                seed: 200 + seed,
                ..spec_like(&clean)
            })
            .unwrap();
            let y = clean.add(&noise).unwrap();
            let m = arx(&u, &y, &opts(Kind::Normal, 2)).unwrap();
            let m4 = arx(
                &u,
                &y,
                &ArxOptions {
                    method: Method::Iv4,
                    ..opts(Kind::Normal, 2)
                },
            )
            .unwrap();
            let mx = arx(
                &u,
                &y,
                &ArxOptions {
                    method: Method::Armax,
                    ..opts(Kind::Normal, 2)
                },
            )
            .unwrap();
            let flat = |m: &ArxModel| {
                let c = &m.channels[0];
                vec![c.a[1], c.a[2], c.b[0][0], c.b[0][1], c.b[0][2]]
            };
            // the prediction errors of ARMAX are the white output noise itself (C = A), those of
            // the ARX structure the noise coloured by A: variance 1 + a1² + a2² = 1.29 times more
            let var = noise.rms()[0].powi(2);
            assert!(
                (mx.channels[0].loss / var - 1.0).abs() < 0.05,
                "{}",
                mx.channels[0].loss / var
            );
            assert!(m4.channels[0].loss / var > 1.2);
            ls.push(flat(&m));
            iv.push(flat(&m4));
            pem.push(flat(&mx));
        }
        let stats = |v: &[Vec<f64>], k: usize| {
            let n = v.len() as f64;
            let mean = v.iter().map(|x| x[k]).sum::<f64>() / n;
            let sd = (v.iter().map(|x| (x[k] - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
            (mean, sd / n.sqrt())
        };
        for (name, estimates) in [("IV4", &iv), ("ARMAX", &pem)] {
            for (k, t) in truth.iter().enumerate() {
                let (m, se) = stats(estimates, k);
                assert!(
                    (m - t).abs() < 4.0 * se.max(1e-4),
                    "{name} parameter {k}: {m} ± {se} vs {t}"
                );
            }
        }
        let (m, se) = stats(&ls, 0);
        assert!(
            (m - truth[0]).abs() > 10.0 * se,
            "LS a1 {m} ± {se} should be biased"
        );
    }

    /// Two drives, two coupled first-order responses with a little noise (so that every order
    /// is estimable).
    fn coupled_pair() -> (Signals, Signals) {
        let u = drive(2, 3000, 5);
        let (u1, u2) = (u.channel(0), u.channel(1));
        let mut y1 = vec![0.0; u.len()];
        let mut y2 = vec![0.0; u.len()];
        for k in 2..u.len() {
            y1[k] = 0.5 * y1[k - 1] + 0.3 * u1[k] + 0.1 * u2[k - 1];
            y2[k] = 0.2 * y2[k - 1] - 0.4 * u2[k] + 0.2 * u1[k - 2];
        }
        let clean = Signals::from_channels(100.0, vec![y1, y2], None).unwrap();
        let noise = random(&RandomSpec {
            rms: vec![0.01],
            seed: 9,
            ..spec_like(&clean)
        })
        .unwrap();
        let y = clean.add(&noise).unwrap();
        (u, y)
    }

    #[test]
    fn one_pass_of_lagged_products_serves_every_order_to_the_bit() {
        let (u, y) = coupled_pair();
        let lc = LagCorr::new(&[u.data(), y.data()], u.len(), 12);
        for kind in [Kind::Normal, Kind::ReversedInverse] {
            for na in [1, 4, 10] {
                let o = opts(kind, na);
                let alone = arx(&u, &y, &o).unwrap();
                let shared = arx_with(&u, &y, &o, Some(&lc)).unwrap();
                assert_eq!(alone.channels, shared.channels, "{kind:?} order {na}");
            }
        }
        // products that do not reach far enough are not used: the model is computed as alone
        let short = LagCorr::new(&[u.data(), y.data()], u.len(), 2);
        let o = opts(Kind::Normal, 6);
        assert_eq!(
            arx(&u, &y, &o).unwrap().channels,
            arx_with(&u, &y, &o, Some(&short)).unwrap().channels
        );
    }

    /// The scan estimates and validates on the parts of the record as they lie: its rows are
    /// those of the models fitted on a copy of the estimation part, simulated and run one step
    /// ahead on a copy of the validation part — to the bit, for normal and reversed models.
    #[test]
    fn the_scan_on_the_record_as_it_lies_gives_the_rows_of_its_copied_parts() {
        let (u, y) = coupled_pair();
        let n = u.len();
        let cut = 2400; // validation 0.2
        let part = |s: &Signals, a, b| s.slice_samples(a, b).unwrap();
        for kind in [Kind::Normal, Kind::ReversedInverse] {
            let base = opts(kind, 1);
            let rows = scan(&u, &y, &base, &[1, 3, 6], 0.2).unwrap();
            for r in &rows {
                let m = arx(&part(&u, 0, cut), &part(&y, 0, cut), &opts(kind, r.order)).unwrap();
                let (uv, yv) = (part(&u, cut, n), part(&y, cut, n));
                let (vin, wref) = match kind {
                    Kind::Normal => (&uv, &yv),
                    _ => (&yv, &uv),
                };
                let sim = m.simulate_with_start(vin, Some(wref)).unwrap();
                let fit: Vec<f64> = (0..2)
                    .map(|i| eta(wref.channel(i), sim.channel(i)))
                    .collect();
                assert_eq!(r.fit, fit, "{kind:?} order {}", r.order);
                let mut mv = m.clone();
                mv.estimation = (uv.clone(), yv.clone());
                let e = mv.residuals().unwrap();
                let skip = r.order + m.delay;
                let len = (n - cut - 2 * skip) as f64;
                let pe = e
                    .iter_channels()
                    .map(|c| c[skip..c.len() - skip].iter().map(|v| v * v).sum::<f64>() / len)
                    .sum::<f64>()
                    / 2.0;
                assert_eq!(r.prediction_error, pe, "{kind:?} order {}", r.order);
                let fpe = m.channels.iter().map(|c| c.fpe()).sum::<f64>() / 2.0;
                assert_eq!(r.fpe, fpe, "{kind:?} order {}", r.order);
            }
            assert!(rows.iter().any(|r| r.recommended));
        }
    }

    /// The blocked prediction errors against the regression written out sample by sample in
    /// model time (the estimation equations, eq. 4.1): normal, reversed-inverse and
    /// forward-inverse models (b terms that look ahead), to rounding.
    #[test]
    fn the_prediction_errors_are_the_one_step_regression() {
        let u = drive(2, 5000, 7);
        let y = u
            .select(&[1, 0])
            .unwrap()
            .scale(0.7)
            .unwrap()
            .add(&drive(2, 5000, 8).scale(0.1).unwrap())
            .unwrap();
        for (kind, delay) in [
            (Kind::Normal, 1),
            (Kind::ReversedInverse, 0),
            (Kind::ForwardInverse, 2),
        ] {
            let o = ArxOptions {
                delay,
                ..opts(kind, 3)
            };
            let m = arx(&u, &y, &o).unwrap();
            let e = m.residuals().unwrap();
            let (v, w) = match kind {
                Kind::Normal => (&u, &y),
                _ => (&y, &u),
            };
            let n = u.len();
            let rev = kind == Kind::ReversedInverse;
            let (vt, wt) = (in_model_time(v, rev), in_model_time(w, rev));
            let at = |x: &[f64], t: i64| {
                if t >= 0 && (t as usize) < n {
                    x[t as usize]
                } else {
                    0.0
                }
            };
            let k0 = 3 + m.delay;
            for (i, ch) in m.channels.iter().enumerate() {
                let scale = e.channel(i).iter().fold(0.0f64, |a, b| a.max(b.abs()));
                for k in 0..n {
                    let want = if k < k0 {
                        0.0
                    } else {
                        let k_ = k as i64;
                        let mut pred = 0.0;
                        for (l, a) in ch.a.iter().enumerate().skip(1) {
                            pred -= a * at(&wt[i], k_ - l as i64);
                        }
                        for (j, b) in ch.b.iter().enumerate() {
                            for (l, bl) in b.iter().enumerate() {
                                pred += bl * at(&vt[j], k_ - l as i64 - ch.b_first[j]);
                            }
                        }
                        for (oo, c) in ch.c.iter().enumerate() {
                            for (idx, cl) in c.iter().enumerate() {
                                pred += cl * at(&wt[oo], k_ - (idx + m.c0) as i64);
                            }
                        }
                        wt[i][k] - pred
                    };
                    let got = e.channel(i)[if rev { n - 1 - k } else { k }];
                    assert!(
                        (got - want).abs() <= 1e-12 * scale,
                        "{kind:?} output {i} sample {k}: {got} vs {want}"
                    );
                }
            }
        }
    }

    #[test]
    fn collinear_drives_are_named() {
        let a = drive(1, 4000, 3);
        let u = a
            .stack(&a.with_names(vec!["copy".into()]).unwrap())
            .unwrap();
        let y = siso(&a);
        let e = arx(&u, &y, &opts(Kind::Normal, 2)).unwrap_err();
        // the duplicated drive and its original, and nothing else, are named (in the order of
        // the null vector's entries, which a threefold null space leaves to round-off)
        let IdentError::RankDeficient { channel, dependent } = &e else {
            panic!("{e:?}")
        };
        assert_eq!(channel, "y");
        assert!(
            dependent.iter().any(|d| d.starts_with("drive `copy`"))
                && dependent.iter().any(|d| d.starts_with("drive `ch1`"))
                && dependent
                    .iter()
                    .all(|d| d.starts_with("drive `copy`") || d.starts_with("drive `ch1`")),
            "{e}"
        );
        assert!(e
            .to_string()
            .starts_with("channel `y`: the normal equations are rank deficient: drive `"));
        assert!(e.to_string().ends_with(
            " are (nearly) linearly dependent — excite every actuator independently, drop a \
             duplicate channel, lower the order, or pass #{ridge: 1e-8}"
        ));
        // with ridge regularisation it solves
        let m = arx(
            &u,
            &y,
            &ArxOptions {
                ridge: 1e-9,
                ..opts(Kind::Normal, 2)
            },
        )
        .unwrap();
        assert!(m.fit()[0] < 1e-3, "{:?}", m.fit());
    }
}

//! Identification that takes more data (thesis sec. 10.2, "recursive identification": adding
//! input–output data to an already identified model; Ljung & Söderström 1985).
//!
//! Two ways, one structure (the per-channel MISO ARX models of `arx`, every kind):
//!
//! - **Sufficient statistics** (`ArxModel::update` of a least-squares model): the model keeps the
//!   lagged products of its data (`lagcorr::Sums`: C² (span + 1) numbers, not the record), adds
//!   those of the new data — a record that continues the last one (its products across the join
//!   included), or a record of its own (a play of an iteration) — and solves its normal
//!   equations again. The parameters are those of a batch fit of all the data together, to
//!   rounding; the cost is the new data's products and one solve per channel.
//! - **The recursion** (`recursive`): recursive least squares (RLS) or recursive instrumental
//!   variables (RIV), one equation (row) at a time in forward time, with a forgetting factor λ
//!   (each older row weighs λ times less: a memory of about 1 / (1 − λ) rows) or a sliding
//!   window of the latest rows (each row added, and taken out again once it is `window` rows
//!   old). It starts from the batch fit of the first `init` samples (so with λ = 1 it gives the
//!   batch fit of all rows, to rounding) and keeps, per channel, θ and P = (Σ φφᵀ)⁻¹ of the
//!   column-scaled regressors, updated per row as
//!
//!   `k = Pζ / (λ + φᵀPζ)`, `θ ← θ + k (w − φᵀθ)`, `P ← (P − k φᵀP) / λ`
//!
//!   with ζ = φ for RLS, and for RIV the regressors with every measured model output replaced by
//!   the output simulated from the model inputs by the starting fit (the auxiliary model of
//!   IV4's step 2: instruments free of the output noise). The parameter trajectory is kept every
//!   `every` samples, so a rig whose dynamics move (an ageing specimen, a stiffening mount) can
//!   be seen and followed. Cost: about 3 d² per row and channel (d parameters), the channels on
//!   two threads.
//!
//! A reversed-inverse model's equations run backwards in time; the recursion still visits them
//! in forward time (the equation of samples t … t + span at time t), so that λ forgets the
//! earlier data for every kind alike.

use super::lagcorr::{LagCorr, Products, Reg, Sums};
use super::{arx_ls, regs_of, solve_scaled, with_theta, ArxModel, ArxOptions, IdentError, Kind};
use crate::linalg::{solve_general, solve_spd, Mat};
use crate::signal::Signals;
use std::sync::Arc;

/// The recursive estimator.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum RecursiveMethod {
    /// Recursive least squares.
    #[default]
    Rls,
    /// Recursive instrumental variables (instruments from the starting fit's simulation).
    Riv,
}

/// How the recursion forgets.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Memory {
    /// Every older row weighs λ times less (1: nothing is forgotten).
    Forgetting(f64),
    /// Only the latest `n` rows count.
    Window(usize),
}

/// Options of `recursive`.
#[derive(Debug, Clone, PartialEq)]
pub struct RecursiveOptions {
    /// The structure: order, kind, delay, c terms (method, ridge and delay estimation are not
    /// used).
    pub arx: ArxOptions,
    /// RLS or RIV.
    pub method: RecursiveMethod,
    /// Forgetting factor or window.
    pub memory: Memory,
    /// Samples of the starting batch fit (None: enough for ten rows per parameter).
    pub init: Option<usize>,
    /// Samples between the points of the parameter trajectory (None: about 1000 points over the
    /// first record).
    pub every: Option<usize>,
}

/// How a model learns from more data (kept with the model, O(1) to clone).
#[derive(Debug, Clone, Default)]
pub enum Learning {
    /// It does not (an IV4 or ARMAX fit: refit on all the data).
    #[default]
    None,
    /// The lagged products of its records, and the ridge of its solve.
    Batch(Arc<BatchState>),
    /// The recursion's state.
    Recursive(Arc<RecursiveState>),
}

/// The sufficient statistics of a least-squares model.
#[derive(Debug, Clone)]
pub struct BatchState {
    /// One per record (a record that continues the last is merged into it).
    pub records: Vec<Sums>,
    /// Ridge of the solve (see `ArxOptions::ridge`).
    pub ridge: f64,
}

/// One channel of the recursion: θ and P of the column-scaled regressors.
#[derive(Debug, Clone)]
struct ChannelState {
    /// Number of a terms (the first parameters).
    na: usize,
    regs: Vec<Reg>,
    target: Reg,
    scale: Vec<f64>,
    theta: Vec<f64>,
    /// d × d, row-major.
    p: Vec<f64>,
}

/// The recursion's state between records.
#[derive(Debug, Clone)]
pub struct RecursiveState {
    method: RecursiveMethod,
    memory: Memory,
    channels: Vec<ChannelState>,
    /// The latest samples of every drive and response channel (drives first), forward time:
    /// the rows across the next join (and, with a window, the rows still to be taken out).
    tail: Vec<Vec<f64>>,
    /// RIV: the same of the auxiliary model's simulated outputs (model outputs).
    tail_x: Vec<Vec<f64>>,
    /// RIV: the auxiliary model.
    aux: Option<crate::model::arx::ArxSet>,
    /// Samples seen so far (the time of the next one).
    samples: usize,
    /// Rows added so far.
    rows: usize,
    max_lag: i64,
    min_lag: i64,
    reversed: bool,
    drives: usize,
    every: usize,
    /// Per parameter (all channels in order), its value every `every` samples.
    trajectory: Vec<Vec<f64>>,
    names: Vec<String>,
}

impl RecursiveState {
    /// The parameter trajectory: one channel per parameter (`<output>: a1`, `<output>: b
    /// <input> (lag)`, `<output>: c <other> (lag)`), one sample every `every` samples of the
    /// data (fs / every); before the starting fit's end, its estimate.
    pub fn trajectory(&self, fs: f64) -> Result<Signals, IdentError> {
        let data: Vec<f64> = self.trajectory.iter().flatten().copied().collect();
        Signals::from_channel_major(
            fs / self.every as f64,
            self.names.clone(),
            vec![String::new(); self.names.len()],
            data,
        )
        .map_err(IdentError::from)
    }

    /// How it forgets, in words.
    pub fn describe(&self) -> String {
        let memory = match self.memory {
            Memory::Forgetting(1.0) => "no forgetting".to_string(),
            Memory::Forgetting(l) => format!(
                "forgetting factor {l} (a memory of about {} samples)",
                crate::human::sig3(1.0 / (1.0 - l))
            ),
            Memory::Window(n) => format!("a window of the latest {n} rows"),
        };
        format!(
            "{}, {memory}, {} samples, {} rows",
            match self.method {
                RecursiveMethod::Rls => "recursive least squares",
                RecursiveMethod::Riv => "recursive instrumental variables",
            },
            self.samples,
            self.rows
        )
    }
}

/// Per model output `i`, its channel among the drives-then-responses of the data (`w`), and per
/// model input `j` its channel (`v`).
fn channel_maps(kind: Kind, drives: usize) -> (impl Fn(usize) -> usize, impl Fn(usize) -> usize) {
    let normal = kind == Kind::Normal;
    (
        move |i: usize| if normal { drives + i } else { i },
        move |j: usize| if normal { j } else { drives + j },
    )
}

/// The parameters of `ch` in the order of `regs_of`: −a, b, c.
fn theta_of(ch: &super::Channel) -> Vec<f64> {
    let mut t: Vec<f64> = ch.a[1..].iter().map(|a| -a).collect();
    for b in &ch.b {
        t.extend_from_slice(b);
    }
    for c in &ch.c {
        t.extend_from_slice(c);
    }
    t
}

/// The first and last lag of the rows of `m` (as `arx` chose them): a row at model time k
/// uses the samples k − max_lag … k − min_lag.
fn lag_range(m: &ArxModel) -> (i64, i64) {
    let v_off: i64 = match m.kind {
        Kind::Normal => m.delay as i64,
        Kind::ForwardInverse => -(m.delay as i64),
        Kind::ReversedInverse => 0,
    };
    let na_max = m.order.iter().copied().max().unwrap_or(0) as i64;
    let b_reach = m
        .channels
        .iter()
        .flat_map(|ch| {
            ch.b.iter()
                .zip(&ch.b_first)
                .map(|(b, f)| f - v_off + b.len() as i64 - 1)
        })
        .max()
        .unwrap_or(0);
    ((b_reach + v_off.max(0)).max(na_max), v_off.min(0))
}

/// The names of the parameters of `m`, channel after channel.
fn parameter_names(m: &ArxModel) -> Vec<String> {
    let mut out = Vec::new();
    for (i, ch) in m.channels.iter().enumerate() {
        let w = &m.outputs[i];
        for l in 1..ch.a.len() {
            out.push(format!("{w}: a{l}"));
        }
        for (j, b) in ch.b.iter().enumerate() {
            for l in 0..b.len() {
                out.push(format!(
                    "{w}: b {} ({})",
                    m.inputs[j],
                    ch.b_first[j] + l as i64
                ));
            }
        }
        for (o, c) in ch.c.iter().enumerate() {
            for l in 0..c.len() {
                out.push(format!("{w}: c {} ({})", m.outputs[o], m.c0 + l));
            }
        }
    }
    out
}

impl ArxModel {
    /// How this model learns from more data.
    pub fn learning(&self) -> &Learning {
        &self.learning
    }

    /// The model with `u`, `y` added (see the module header): a least-squares model solves
    /// again on the products of all its data (`continues`: the new record continues the last
    /// one, the rows across the join included — as a batch fit of the records joined; else it
    /// is a record of its own, as the plays of an iteration are); a recursive one runs its
    /// recursion on (a record of its own starts with no rows across the join). The fit of the
    /// result is on the new data.
    pub fn update(
        &self,
        u: &Signals,
        y: &Signals,
        continues: bool,
    ) -> Result<ArxModel, IdentError> {
        super::check_data(u, y)?;
        let (p, q) = self.data_channels();
        if u.channels() != p || y.channels() != q || (u.fs() - self.fs).abs() > 1e-9 * self.fs {
            return Err(IdentError::Invalid(format!(
                "update: the model was identified on {p} drives and {q} responses at {} Hz; the \
                 new data are {} and {}",
                self.fs,
                u.shape(),
                y.shape()
            )));
        }
        match &self.learning {
            Learning::None => Err(IdentError::Invalid(
                "update: an IV4 or ARMAX model does not keep what it was fitted on; identify by \
                 least squares (method \"ls\") or with ident::recursive to add data, or refit \
                 on all the data"
                    .into(),
            )),
            Learning::Batch(b) => self.update_batch(b, u, y, continues),
            Learning::Recursive(r) => {
                let mut st = (**r).clone();
                if !continues {
                    st.tail.iter_mut().for_each(Vec::clear);
                    st.tail_x.iter_mut().for_each(Vec::clear);
                }
                let mut m = self.clone();
                run(&mut st, &mut m, u, y, None)?;
                m.learning = Learning::Recursive(Arc::new(st));
                m.estimation = (u.clone(), y.clone());
                m.fit_cache = std::sync::OnceLock::new();
                Ok(m)
            }
        }
    }

    /// Drive and response channels of the data this model is identified on.
    fn data_channels(&self) -> (usize, usize) {
        match self.kind {
            Kind::Normal => (self.inputs.len(), self.outputs.len()),
            _ => (self.outputs.len(), self.inputs.len()),
        }
    }

    fn update_batch(
        &self,
        b: &BatchState,
        u: &Signals,
        y: &Signals,
        continues: bool,
    ) -> Result<ArxModel, IdentError> {
        let (max_lag, min_lag) = lag_range(self);
        let span = (max_lag - min_lag) as usize;
        let lc = LagCorr::new(&[u.data(), y.data()], u.len(), span);
        let new = Sums::keep(&lc, span);
        let mut records = b.records.clone();
        match records.last_mut() {
            Some(last) if continues => *last = last.continued(&new),
            _ => {
                if (u.len() as i64) < span as i64 * 2 + 2 {
                    return Err(IdentError::Invalid(format!(
                        "update: a record of its own of {} samples holds no rows for a model \
                         spanning {span} lags; give a longer record or let it continue the last",
                        u.len()
                    )));
                }
                records.push(new);
            }
        }
        let reversed = self.kind == Kind::ReversedInverse;
        let (w_ch, v_ch) = channel_maps(self.kind, u.channels());
        let mut channels = Vec::with_capacity(self.channels.len());
        for (i, old) in self.channels.iter().enumerate() {
            let regs = regs_of(self, i, &w_ch, &v_ch);
            let target = Reg {
                ch: w_ch(i),
                lag: 0,
            };
            let d = regs.len();
            let mut g = Mat::zeros(d, d);
            let mut rhs = vec![0.0; d];
            let mut ww = 0.0;
            let mut equations = 0usize;
            for rec in &records {
                let (k0, k1) = (max_lag, rec.samples() as i64 + min_lag);
                if k1 <= k0 {
                    continue;
                }
                let gr = rec.gram(&regs, k0, k1, reversed);
                for r in 0..d {
                    for c in 0..d {
                        g.set(r, c, g.get(r, c) + gr.get(r, c));
                    }
                    rhs[r] += rec.sum(regs[r], target, k0, k1, reversed);
                }
                ww += rec.sum(target, target, k0, k1, reversed);
                equations += (k1 - k0) as usize;
            }
            let theta = solve_scaled(&g, &rhs, b.ridge).map_err(|_| {
                IdentError::Invalid(format!(
                    "update: channel `{}`: the normal equations of all the data are singular",
                    self.outputs[i]
                ))
            })?;
            let mut quad = 0.0;
            for (r, tr) in theta.iter().enumerate() {
                let gt: f64 = (0..d).map(|c| g.get(r, c) * theta[c]).sum();
                quad += tr * (gt - 2.0 * rhs[r]);
            }
            let mut ch = with_theta(old, &theta);
            ch.loss = ((ww + quad) / equations.max(1) as f64).max(0.0);
            ch.equations = equations;
            channels.push(ch);
        }
        let mut m = self.clone();
        m.channels = channels;
        m.learning = Learning::Batch(Arc::new(BatchState {
            records,
            ridge: b.ridge,
        }));
        m.estimation = (u.clone(), y.clone());
        m.fit_cache = std::sync::OnceLock::new();
        Ok(m)
    }
}

/// Identifies `u` → `y` recursively (module header): the batch least-squares fit of the first
/// `init` samples, then RLS or RIV row by row over the rest.
pub fn recursive(u: &Signals, y: &Signals, o: &RecursiveOptions) -> Result<ArxModel, IdentError> {
    super::check_data(u, y)?;
    match o.memory {
        Memory::Forgetting(l) if !(l > 0.0 && l <= 1.0) => {
            return Err(IdentError::Invalid(format!(
                "forgetting factor {l} must lie in (0, 1]: 1 forgets nothing, 0.999 remembers \
                 about 1000 samples"
            )))
        }
        _ => {}
    }
    if o.arx.b_structure.is_some() || o.arx.auto_delay.is_some() {
        return Err(IdentError::Invalid(
            "recursive identification takes the full-order structure (order, kind, delay, \
             cross_zero_lag); estimate delays with ident::arx first"
                .into(),
        ));
    }
    if o.method == RecursiveMethod::Riv && o.arx.cross_zero_lag {
        return Err(IdentError::Invalid(
            "method \"riv\" needs the c terms from lag 1 (cross_zero_lag: false): its \
             instruments are simulated one sample ahead"
                .into(),
        ));
    }
    let mut ls = o.arx.clone();
    ls.method = super::Method::Ls;
    ls.ridge = 0.0;
    let n = u.len();
    // the structure and the starting fit: the batch fit of the first `init` samples
    let outputs = if o.arx.kind == Kind::Normal {
        y.channels()
    } else {
        u.channels()
    };
    let inputs = u.channels() + y.channels() - outputs;
    let na_max = crate::signal::per_channel(&o.arx.order, outputs, "orders", "model output")
        .map_err(IdentError::Invalid)?
        .into_iter()
        .max()
        .unwrap_or(0);
    let d_max = na_max * (outputs + inputs) + inputs + outputs;
    let window = match o.memory {
        Memory::Window(w) => Some(w),
        Memory::Forgetting(_) => None,
    };
    if let Some(w) = window {
        if w < 2 * d_max {
            return Err(IdentError::Invalid(format!(
                "a window of {w} rows is too short for {d_max} parameters per channel; give at \
                 least {}",
                2 * d_max
            )));
        }
    }
    let span_guess = if o.arx.kind == Kind::ReversedInverse {
        na_max
    } else {
        na_max + o.arx.delay
    };
    let init = o
        .init
        .unwrap_or_else(|| window.map_or(span_guess + 10 * d_max, |w| w + span_guess))
        .min(n);
    let start = arx_ls(u, y, &ls, None, init)?;
    let (max_lag, min_lag) = lag_range(&start);
    let span = (max_lag - min_lag) as usize;
    let init_rows = init.saturating_sub(span);
    if let Some(w) = window {
        if init_rows != w {
            return Err(IdentError::Invalid(format!(
                "with a window of {w} rows the starting fit takes exactly {} samples (the window \
                 and the model's span of {span}); give init: {} or leave it out",
                w + span,
                w + span
            )));
        }
    }
    let (w_ch, v_ch) = channel_maps(o.arx.kind, u.channels());
    let every = o.every.unwrap_or((n / 1000).max(1)).max(1);
    let mut m = start.clone();
    let channels = start
        .channels
        .iter()
        .enumerate()
        .map(|(i, ch)| ChannelState {
            na: ch.a.len() - 1,
            regs: regs_of(&start, i, &w_ch, &v_ch),
            target: Reg {
                ch: w_ch(i),
                lag: 0,
            },
            scale: Vec::new(),
            theta: theta_of(ch),
            p: Vec::new(),
        })
        .collect();
    let aux = (o.method == RecursiveMethod::Riv).then(|| start.equations());
    let mut st = RecursiveState {
        method: o.method,
        memory: o.memory,
        channels,
        tail: Vec::new(),
        tail_x: Vec::new(),
        aux,
        samples: 0,
        rows: 0,
        max_lag,
        min_lag,
        reversed: o.arx.kind == Kind::ReversedInverse,
        drives: u.channels(),
        every,
        trajectory: Vec::new(),
        names: parameter_names(&start),
    };
    run(&mut st, &mut m, u, y, Some(init_rows))?;
    m.learning = Learning::Recursive(Arc::new(st));
    m.fit_cache = std::sync::OnceLock::new();
    Ok(m)
}

/// The rows of one record for one channel: the regressors φ, the instruments ζ (RIV) and the
/// target w of the row at buffer time t.
struct Rows<'a> {
    z: &'a [Vec<f64>],
    x: &'a [Vec<f64>],
    drives: usize,
    normal_time: bool,
    riv: bool,
    normal_kind: bool,
}

impl Rows<'_> {
    fn value(&self, r: Reg, t: usize, instrument: bool) -> f64 {
        let at = if self.normal_time {
            t as i64 - r.lag
        } else {
            t as i64 + r.lag
        } as usize;
        // a measured model output is replaced by its simulation in the instruments
        let is_output = if self.normal_kind {
            r.ch >= self.drives
        } else {
            r.ch < self.drives
        };
        if instrument && self.riv && is_output {
            let o = if self.normal_kind {
                r.ch - self.drives
            } else {
                r.ch
            };
            self.x[o][at]
        } else {
            self.z[r.ch][at]
        }
    }
    fn fill(&self, c: &ChannelState, t: usize, ws: &mut RowWork) -> f64 {
        for (k, r) in c.regs.iter().enumerate() {
            ws.phi[k] = self.value(*r, t, false) / c.scale[k];
            ws.zeta[k] = if self.riv {
                self.value(*r, t, true) / c.scale[k]
            } else {
                ws.phi[k]
            };
        }
        self.value(c.target, t, false)
    }
}

/// The vectors of one row: φ, ζ (RIV; φ itself for RLS), Pζ and φᵀP.
struct RowWork {
    phi: Vec<f64>,
    zeta: Vec<f64>,
    pz: Vec<f64>,
    pt: Vec<f64>,
    /// P is symmetric (RLS): φᵀP = (Pφ)ᵀ, no second product.
    symmetric: bool,
}

impl RowWork {
    fn new(d: usize, symmetric: bool) -> RowWork {
        RowWork {
            phi: vec![0.0; d],
            zeta: vec![0.0; d],
            pz: vec![0.0; d],
            pt: vec![0.0; d],
            symmetric,
        }
    }
}

/// Row `ws` with target `w` into (sign +1) or out of (sign −1, the window) the estimate of `c`;
/// returns the a-priori error.
fn step(c: &mut ChannelState, ws: &mut RowWork, w: f64, lambda: f64, sign: f64) -> f64 {
    let d = ws.phi.len();
    for (r, v) in ws.pz.iter_mut().enumerate() {
        *v = c.p[r * d..(r + 1) * d]
            .iter()
            .zip(&ws.zeta)
            .map(|(a, b)| a * b)
            .sum();
    }
    if ws.symmetric {
        ws.pt.copy_from_slice(&ws.pz);
    } else {
        ws.pt.iter_mut().for_each(|v| *v = 0.0);
        for (r, f) in ws.phi.iter().enumerate() {
            for (v, p) in ws.pt.iter_mut().zip(&c.p[r * d..(r + 1) * d]) {
                *v += f * p;
            }
        }
    }
    let den = lambda + sign * ws.phi.iter().zip(&ws.pz).map(|(a, b)| a * b).sum::<f64>();
    let e = w - ws.phi.iter().zip(&c.theta).map(|(a, b)| a * b).sum::<f64>();
    if den.abs() < 1e-300 {
        return e;
    }
    let inv = 1.0 / den;
    for (t, pz) in c.theta.iter_mut().zip(&ws.pz) {
        *t += sign * pz * inv * e;
    }
    let l = 1.0 / lambda;
    if ws.symmetric {
        // P stays exactly symmetric: each pair of entries computed once (a rounding asymmetry
        // would otherwise grow by 1 / λ every row)
        for r in 0..d {
            let k = sign * ws.pz[r] * inv;
            for col in r..d {
                let v = (c.p[r * d + col] - k * ws.pz[col]) * l;
                c.p[r * d + col] = v;
                c.p[col * d + r] = v;
            }
        }
    } else {
        for (r, pz) in ws.pz.iter().enumerate() {
            let k = sign * pz * inv;
            for (p, pt) in c.p[r * d..(r + 1) * d].iter_mut().zip(&ws.pt) {
                *p = (*p - k * pt) * l;
            }
        }
    }
    e
}

/// What the recursion over one record gives for one channel: its parameters' trajectory
/// points, and the mean squared a-priori error of its rows.
type ChannelRun = (Vec<Vec<f64>>, f64);

/// Runs the recursion of `st` over the record `u`, `y` (after its tail): the first call with
/// `init_rows` starts from the batch fit of those rows; `m` gets the final parameters.
fn run(
    st: &mut RecursiveState,
    m: &mut ArxModel,
    u: &Signals,
    y: &Signals,
    init_rows: Option<usize>,
) -> Result<(), IdentError> {
    let n = u.len();
    let span = (st.max_lag - st.min_lag) as usize;
    let keep = span
        + match st.memory {
            Memory::Window(w) => w,
            Memory::Forgetting(_) => 0,
        };
    // the buffer: the tail of the last record, then this one (forward time)
    let had = st.tail.first().map_or(0, Vec::len);
    let z: Vec<Vec<f64>> = u
        .iter_channels()
        .chain(y.iter_channels())
        .enumerate()
        .map(|(c, x)| {
            let mut v = st.tail.get(c).cloned().unwrap_or_default();
            v.extend_from_slice(x);
            v
        })
        .collect();
    let len = had + n;
    let normal_kind = m.kind == Kind::Normal;
    let x: Vec<Vec<f64>> = match &st.aux {
        Some(aux) => {
            let v = if normal_kind { u } else { y };
            let sim = aux.simulate(v, None).map_err(IdentError::from)?;
            sim.iter_channels()
                .enumerate()
                .map(|(o, s)| {
                    let mut v = st.tail_x.get(o).cloned().unwrap_or_default();
                    v.extend_from_slice(s);
                    v
                })
                .collect()
        }
        None => Vec::new(),
    };
    let normal_time = !st.reversed;
    // rows in buffer time: every sample they use lies in the buffer
    let (t0, t1) = if normal_time {
        (st.max_lag, len as i64 + st.min_lag)
    } else {
        (-st.min_lag, len as i64 - st.max_lag)
    };
    if t1 <= t0 {
        return Err(IdentError::Invalid(format!(
            "{n} samples hold no equation of a model spanning {span} lags; give a longer record"
        )));
    }
    let (t0, t1) = (t0 as usize, t1 as usize);
    // the rows of the last record already taken: those that use only its samples
    let first_new = if had == 0 {
        t0
    } else if normal_time {
        (had as i64 + st.min_lag).max(t0 as i64) as usize
    } else {
        (had as i64 - st.max_lag).max(t0 as i64) as usize
    };
    let base = st.samples - had;
    let rows = Rows {
        z: &z,
        x: &x,
        drives: st.drives,
        normal_time,
        riv: st.method == RecursiveMethod::Riv,
        normal_kind,
    };
    let (lambda, window) = match st.memory {
        Memory::Forgetting(l) => (l, None),
        Memory::Window(w) => (1.0, Some(w)),
    };
    let every = st.every;
    let points = st.trajectory.first().map_or(0, Vec::len);
    let end_time = st.samples + n;
    let total_rows = (t1 - first_new) * st.channels.len();
    let done_rows = std::sync::atomic::AtomicUsize::new(0);
    // each channel on its own (two threads): its trajectory and mean squared error
    let work = |c: &mut ChannelState| -> Result<ChannelRun, IdentError> {
        let d = c.regs.len();
        let mut ws = RowWork::new(d, !rows.riv);
        let mut from = first_new;
        if let Some(k) = init_rows {
            // the starting fit's rows: scales, P = (Σ ζφᵀ)⁻¹ and θ
            let end = (t0 + k).min(t1);
            c.scale = vec![1.0; d];
            let mut scale = vec![0.0; d];
            for t in t0..end {
                rows.fill(c, t, &mut ws);
                for (s, v) in scale.iter_mut().zip(&ws.phi) {
                    *s += v * v;
                }
            }
            c.scale = scale
                .iter()
                .map(|s| {
                    let r = (s / (end - t0).max(1) as f64).sqrt();
                    if r > 0.0 {
                        r
                    } else {
                        1.0
                    }
                })
                .collect();
            let mut g = Mat::zeros(d, d);
            let mut rhs = Mat::zeros(d, 1);
            for t in t0..end {
                let w = rows.fill(c, t, &mut ws);
                for r in 0..d {
                    for col in 0..d {
                        g.set(r, col, g.get(r, col) + ws.zeta[r] * ws.phi[col]);
                    }
                    rhs.set(r, 0, rhs.get(r, 0) + ws.zeta[r] * w);
                }
            }
            let pinv = if rows.riv {
                solve_general(&g, &Mat::identity(d))
            } else {
                solve_spd(&g, &Mat::identity(d))
            }
            .ok_or_else(|| {
                IdentError::Invalid(format!(
                    "the starting fit of the first {} rows is singular; excite every input, or \
                     give a longer init",
                    end - t0
                ))
            })?;
            c.p = (0..d * d).map(|k| pinv.get(k / d, k % d)).collect();
            if !rows.riv {
                // the inverse of a symmetric matrix, symmetric to the last bit
                for r in 0..d {
                    for col in r + 1..d {
                        let v = 0.5 * (c.p[r * d + col] + c.p[col * d + r]);
                        c.p[r * d + col] = v;
                        c.p[col * d + r] = v;
                    }
                }
            }
            let th = pinv.mul(&rhs).map_err(IdentError::from)?;
            c.theta = (0..d).map(|r| th.get(r, 0)).collect();
            from = end;
        }
        // trajectory point j is the estimate after the rows of time ≤ j · every
        let mut traj: Vec<Vec<f64>> = vec![Vec::new(); d];
        let mut next = points * every;
        let mut advance = |c: &ChannelState, upto: usize, traj: &mut Vec<Vec<f64>>| {
            while next < upto {
                for (k, (t, s)) in c.theta.iter().zip(&c.scale).enumerate() {
                    // the a terms as the polynomial holds them (θ holds −a)
                    traj[k].push(if k < c.na { -t / s } else { t / s });
                }
                next += every;
            }
        };
        advance(c, base + from, &mut traj);
        let mut sq = 0.0;
        for t in from..t1 {
            // a long record tells its rows as progress: every channel's, on both threads,
            // told from the calling thread
            if (t - from + 1) % 65536 == 0 {
                let done = done_rows.fetch_add(65536, std::sync::atomic::Ordering::Relaxed);
                crate::progress::step(done + 65536, total_rows);
            }
            let w = rows.fill(c, t, &mut ws);
            let e = step(c, &mut ws, w, lambda, 1.0);
            sq += e * e;
            if let Some(win) = window {
                if t >= t0 + win {
                    let w_old = rows.fill(c, t - win, &mut ws);
                    step(c, &mut ws, w_old, 1.0, -1.0);
                }
            }
            advance(c, base + t + 1, &mut traj);
        }
        advance(c, end_time, &mut traj);
        Ok((traj, sq / (t1 - from).max(1) as f64))
    };
    let mut results: Vec<Result<ChannelRun, IdentError>> = Vec::new();
    let half = st.channels.len().div_ceil(2);
    let (a, b) = st.channels.split_at_mut(half);
    crate::progress::labelled("ident::recursive (rows)", || {
        std::thread::scope(|s| {
            let h = s.spawn(|| b.iter_mut().map(&work).collect::<Vec<_>>());
            results = a.iter_mut().map(&work).collect();
            match h.join() {
                Ok(r) => results.extend(r),
                Err(p) => std::panic::resume_unwind(p),
            }
        });
        crate::progress::step(total_rows, total_rows);
    });
    let mut k = 0;
    let mut losses = Vec::with_capacity(results.len());
    for r in results {
        let (traj, loss) = r?;
        for series in traj {
            if st.trajectory.len() <= k {
                st.trajectory.push(Vec::new());
            }
            st.trajectory[k].extend(series);
            k += 1;
        }
        losses.push(loss);
    }
    st.rows += t1 - first_new;
    st.samples += n;
    // the tail for the next record
    st.tail = z
        .iter()
        .map(|c| c[c.len() - keep.min(c.len())..].to_vec())
        .collect();
    st.tail_x = x
        .iter()
        .map(|c| c[c.len() - keep.min(c.len())..].to_vec())
        .collect();
    let channels = m
        .channels
        .iter()
        .zip(&st.channels)
        .zip(losses)
        .map(|((old, c), loss)| {
            let theta: Vec<f64> = c.theta.iter().zip(&c.scale).map(|(t, s)| t / s).collect();
            let mut ch = with_theta(old, &theta);
            ch.loss = loss;
            ch.equations = st.rows;
            ch
        })
        .collect();
    m.channels = channels;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ident::tests::{drive, opts};
    use crate::ident::{arx, Method};

    /// A 2 × 2 system of second order with coupling, and noise `sigma` on its responses
    /// (equation error when `equation`, else added to the measured output).
    fn two_by_two(u: &Signals, sigma: f64, equation: bool, seed: u64) -> Signals {
        let n = u.len();
        let (u0, u1) = (u.channel(0), u.channel(1));
        let e = drive(2, n, seed);
        let mut y = vec![vec![0.0; n]; 2];
        for k in 2..n {
            let eq = |c: usize| {
                if equation {
                    sigma * e.channel(c)[k]
                } else {
                    0.0
                }
            };
            y[0][k] = 1.2 * y[0][k - 1] - 0.5 * y[0][k - 2]
                + 0.3 * u0[k]
                + 0.2 * u0[k - 1]
                + 0.1 * u1[k - 1]
                + 0.05 * y[1][k - 1]
                + eq(0);
            y[1][k] = 0.7 * y[1][k - 1] - 0.2 * y[1][k - 2] + 0.4 * u1[k]
                - 0.1 * u0[k - 2]
                - 0.08 * y[0][k - 1]
                + eq(1);
        }
        if !equation {
            for (c, yc) in y.iter_mut().enumerate() {
                for (k, v) in yc.iter_mut().enumerate() {
                    *v += sigma * e.channel(c)[k];
                }
            }
        }
        Signals::from_channels(100.0, y, Some(vec!["y1".into(), "y2".into()])).unwrap()
    }

    fn params(m: &ArxModel) -> Vec<f64> {
        m.channels.iter().flat_map(theta_of).collect()
    }

    fn rel_gap(a: &[f64], b: &[f64]) -> f64 {
        let scale = b.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        a.iter()
            .zip(b)
            .fold(0.0f64, |g, (x, y)| g.max((x - y).abs()))
            / scale
    }

    fn split(s: &Signals, at: usize) -> (Signals, Signals) {
        (
            s.slice_samples(0, at).unwrap(),
            s.slice_samples(at, s.len()).unwrap(),
        )
    }

    /// A least-squares model that takes a record continuing its own is the batch fit of the two
    /// joined (to 1e-9 relative), for every kind; a record of its own counts its rows only:
    /// the same record twice gives the parameters of once.
    #[test]
    fn an_update_is_the_batch_fit_of_all_the_data() {
        let u = drive(2, 6000, 3);
        let y = two_by_two(&u, 0.01, true, 4);
        for kind in [Kind::Normal, Kind::ForwardInverse, Kind::ReversedInverse] {
            let mut o = opts(kind, 3);
            if kind == Kind::ForwardInverse {
                o.delay = 1;
            }
            let whole = arx(&u, &y, &o).unwrap();
            let (u1, u2) = split(&u, 2500);
            let (y1, y2) = split(&y, 2500);
            let first = arx(&u1, &y1, &o).unwrap();
            let joined = first.update(&u2, &y2, true).unwrap();
            let gap = rel_gap(&params(&joined), &params(&whole));
            assert!(gap < 1e-9, "{kind:?}: {gap:e}");
            for (a, b) in joined.channels.iter().zip(&whole.channels) {
                assert_eq!(a.equations, b.equations);
                assert!(
                    (a.loss - b.loss).abs() < 1e-9 * b.loss,
                    "{} {}",
                    a.loss,
                    b.loss
                );
            }
            // three pieces, the last short
            let (u2a, u2b) = split(&u2, 3000);
            let (y2a, y2b) = split(&y2, 3000);
            let three = first
                .update(&u2a, &y2a, true)
                .unwrap()
                .update(&u2b, &y2b, true)
                .unwrap();
            assert!(rel_gap(&params(&three), &params(&whole)) < 1e-9, "{kind:?}");
            let twice = whole.update(&u, &y, false).unwrap();
            assert!(rel_gap(&params(&twice), &params(&whole)) < 1e-9, "{kind:?}");
            assert_eq!(twice.channels[0].equations, 2 * whole.channels[0].equations);
        }
        // an IV4 model keeps nothing to add to
        let mut o = opts(Kind::Normal, 2);
        o.method = Method::Iv4;
        let e = arx(&u, &y, &o).unwrap().update(&u, &y, true).unwrap_err();
        assert!(e.to_string().contains("IV4 or ARMAX"), "{e}");
    }

    fn rls(kind: Kind, na: usize, memory: Memory, method: RecursiveMethod) -> RecursiveOptions {
        RecursiveOptions {
            arx: opts(kind, na),
            method,
            memory,
            init: None,
            every: Some(100),
        }
    }

    /// RLS without forgetting is the batch least-squares fit of every row (to 1e-9 relative),
    /// in forward and in reversed time; run on a record in two parts it gives the same as on
    /// the whole.
    #[test]
    fn recursive_least_squares_without_forgetting_is_the_batch_fit() {
        let u = drive(2, 5000, 5);
        let y = two_by_two(&u, 0.01, true, 6);
        for kind in [Kind::Normal, Kind::ReversedInverse] {
            let batch = arx(&u, &y, &opts(kind, 2)).unwrap();
            let o = rls(kind, 2, Memory::Forgetting(1.0), RecursiveMethod::Rls);
            let rec = recursive(&u, &y, &o).unwrap();
            let gap = rel_gap(&params(&rec), &params(&batch));
            assert!(gap < 1e-9, "{kind:?}: {gap:e}");
            assert_eq!(rec.channels[0].equations, batch.channels[0].equations);
            let (u1, u2) = split(&u, 2000);
            let (y1, y2) = split(&y, 2000);
            let parts = recursive(&u1, &y1, &o)
                .unwrap()
                .update(&u2, &y2, true)
                .unwrap();
            assert!(rel_gap(&params(&parts), &params(&rec)) < 1e-12, "{kind:?}");
            let Learning::Recursive(st) = parts.learning() else {
                panic!("a recursive model keeps its recursion")
            };
            // one point every 100 samples over the 5000; per channel 2 a, 2 × 3 b and 2 c
            let t = st.trajectory(100.0).unwrap();
            assert_eq!((t.len(), t.channels()), (50, 20), "{}", t.shape());
            // the last point (at 4900 of 5000 samples) is near the final estimate, a as the
            // polynomial holds it (the normal model's a1 = −1.2 is well determined)
            assert!(
                kind != Kind::Normal || (t.channel(0)[49] - parts.channels[0].a[1]).abs() < 1e-3,
                "{kind:?}: {} vs {}",
                t.channel(0)[49],
                parts.channels[0].a[1]
            );
            let first = if kind == Kind::Normal {
                "y1"
            } else {
                &u.names()[0]
            };
            assert_eq!(t.names()[0], format!("{first}: a1"));
        }
    }

    /// The system's first channel changes at the record's middle (a1 1.2 → 1.0, a2 −0.5 →
    /// −0.3). With λ the old rows' weight falls as λᵏ: with λ = 0.98 (a memory of 50 samples)
    /// 400 samples after the change the estimate is within 1e-3 of the new parameters; before
    /// the change within 1e-3 of the old. A window of 300 rows holds only new rows 300 samples
    /// later: the exact new parameters (noise-free data) to 1e-7.
    #[test]
    fn forgetting_and_a_window_follow_a_change_of_the_rig() {
        let n = 4000;
        let u = drive(2, n, 8);
        let (u0, u1) = (u.channel(0), u.channel(1));
        let mut y = vec![vec![0.0; n]; 2];
        for k in 2..n {
            let (a1, a2) = if k < n / 2 { (1.2, -0.5) } else { (1.0, -0.3) };
            y[0][k] = a1 * y[0][k - 1]
                + a2 * y[0][k - 2]
                + 0.3 * u0[k]
                + 0.2 * u0[k - 1]
                + 0.1 * u1[k - 1];
            y[1][k] = 0.7 * y[1][k - 1] - 0.2 * y[1][k - 2] + 0.4 * u1[k];
        }
        let y = Signals::from_channels(100.0, y, None).unwrap();
        let a_of = |st: &RecursiveState, at: usize| {
            let t = st.trajectory(100.0).unwrap();
            [t.channel(0)[at / 10], t.channel(1)[at / 10]]
        };
        let mut o = rls(
            Kind::Normal,
            2,
            Memory::Forgetting(0.98),
            RecursiveMethod::Rls,
        );
        o.every = Some(10);
        let m = recursive(&u, &y, &o).unwrap();
        let Learning::Recursive(st) = m.learning() else {
            panic!()
        };
        let before = a_of(st, n / 2 - 10);
        let after = a_of(st, n / 2 + 400);
        assert!(
            (before[0] + 1.2).abs() < 1e-3 && (before[1] - 0.5).abs() < 1e-3,
            "{before:?}"
        );
        assert!(
            (after[0] + 1.0).abs() < 1e-3 && (after[1] - 0.3).abs() < 1e-3,
            "{after:?}"
        );
        // shortly after the change the estimate has not yet followed
        let soon = a_of(st, n / 2 + 5);
        assert!((soon[0] + 1.0).abs() > 1e-2, "{soon:?}");
        let mut o = rls(Kind::Normal, 2, Memory::Window(300), RecursiveMethod::Rls);
        o.every = Some(10);
        let m = recursive(&u, &y, &o).unwrap();
        let Learning::Recursive(st) = m.learning() else {
            panic!()
        };
        let w = a_of(st, n / 2 + 310);
        assert!(
            (w[0] + 1.0).abs() < 1e-7 && (w[1] - 0.3).abs() < 1e-7,
            "{w:?}"
        );
        assert!(st.describe().contains("window of the latest 300 rows"));
    }

    /// Measurement noise on the responses (10 % of the first's RMS) biases least squares: the
    /// regressors hold the noisy past outputs. Recursive IV, its instruments simulated from the
    /// drives, is consistent: its error in a is a small fraction of RLS's (batch IV4 on the same
    /// data, with prefiltering, is within 0.002).
    #[test]
    fn recursive_iv_removes_the_bias_of_output_noise() {
        let u = drive(2, 20000, 11);
        let y = two_by_two(&u, 0.1, false, 12);
        let err = |m: &ArxModel| {
            let a = &m.channels[0].a;
            (a[1] + 1.2).abs().max((a[2] - 0.5).abs())
        };
        let run = |method| {
            recursive(
                &u,
                &y,
                &rls(Kind::Normal, 2, Memory::Forgetting(1.0), method),
            )
            .unwrap()
        };
        let (e_ls, e_iv) = (
            err(&run(RecursiveMethod::Rls)),
            err(&run(RecursiveMethod::Riv)),
        );
        assert!(e_ls > 0.1, "least squares is biased: {e_ls}");
        assert!(e_iv < 0.02 && e_iv < e_ls / 10.0, "IV {e_iv} vs LS {e_ls}");
    }
}

//! Discrete-time MIMO models (thesis ch. 4, App. A–C): the state-space form every identified model
//! is combined into, x(k+1) = Φ x(k) + Γ v(k), w(k) = C x(k) + D v(k) at a sample rate fs, and the
//! per-channel difference-equation sets it is combined from.
//!
//! This module owns the model kinds (normal, forward inverse, reversed inverse — sec. 5.2.2),
//! construction with shape checks, zero-order-hold discretisation of continuous models (App. A),
//! and simulation in model time: a reversed kind runs on time-reversed data and returns its result
//! in natural order, and a model may read its input shifted (`shift`: the forward inverse's
//! y(k+m), eq. 5.22–5.23). Submodules: `arx` (difference-equation sets and their App. B/C
//! conversion), `analysis` (poles, transmission zeros, relative order), `kernel` (the simulation
//! loops).

pub mod analysis;
pub mod arx;
pub mod kernel;

use crate::linalg::{LinalgError, Mat};
use crate::signal::{SignalError, Signals};

/// What a model maps, and in which time direction it runs (sec. 5.2.2).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// Responses from drives.
    Normal,
    /// Drives from responses, in natural time (sec. 5.5, 5.7.1).
    ForwardInverse,
    /// Drives from responses, both reversed in time (sec. 5.6, 5.7.2).
    ReversedInverse,
}

impl Kind {
    /// The script name.
    pub fn name(self) -> &'static str {
        match self {
            Kind::Normal => "normal",
            Kind::ForwardInverse => "forward_inverse",
            Kind::ReversedInverse => "reversed_inverse",
        }
    }
    /// True for the two inverse kinds.
    pub fn is_inverse(self) -> bool {
        self != Kind::Normal
    }
    /// True when the model runs on time-reversed data.
    pub fn is_reversed(self) -> bool {
        self == Kind::ReversedInverse
    }
}

/// Why a model could not be built or used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ModelError {
    /// Matrix dimensions do not fit together.
    #[error("{0}")]
    Shape(String),
    /// A numerical step failed.
    #[error(transparent)]
    Linalg(#[from] LinalgError),
    /// Building the output signals failed.
    #[error(transparent)]
    Signal(#[from] SignalError),
}

/// Where a model's recursion over a record starts (`model.simulate`, `inv.apply`: the `x0`
/// option).
#[derive(Debug, Clone, PartialEq, Default)]
pub enum InitialState {
    /// From rest: every state zero and the signals zero before the record. A rig starts at
    /// rest, so this is the start for drives (a drive that began elsewhere would step the rig
    /// at its first sample), and for models of recordings that begin at rest (faded in).
    #[default]
    Zero,
    /// From the data: the record is extended at both ends by its mirror image
    /// (`Signals::reflected`) over the model's settling time (its slowest pole's decay to 1e-6)
    /// and the part over the record is kept, so that the recursion starts in a state built from
    /// the record's own first samples — and a look-ahead ends on its last ones — instead of
    /// from zero. For a record cut out of a longer one, with non-zero means (load
    /// reconstruction from measured responses): a zero start there is a step that a slow pole
    /// turns into a transient hundreds of samples long.
    Data,
    /// From this state, one value per state of a state-space model, at the first step in model
    /// time (for a reversed kind the record's end).
    Given(Vec<f64>),
    /// From the least-squares state for these measured outputs (`StateSpace::estimate_x0`, as
    /// `compare` tools estimate it): for checking a model or an inverse on a record whose
    /// outputs are known (identification data), where a start from rest would charge the model
    /// with a transient the record does not have.
    Estimate(Signals),
}

impl InitialState {
    /// The samples over which `Estimate` fits: ten per state, and at least the settling time
    /// of the poles, within the record.
    pub fn stretch(states: usize, poles: &[crate::linalg::Cplx], len: usize) -> usize {
        (10 * states)
            .max(analysis::settling_samples(poles))
            .min(len)
    }

    /// The state this start gives `model` for input `u`: None from rest or from the data (the
    /// recursion is run as it is), the given state, or the estimated one.
    pub fn state_for(
        &self,
        model: &StateSpace,
        u: &Signals,
    ) -> Result<Option<Vec<f64>>, ModelError> {
        match self {
            InitialState::Zero | InitialState::Data => Ok(None),
            InitialState::Given(x) => Ok(Some(x.clone())),
            InitialState::Estimate(measured) => {
                let poles = model.poles()?;
                let t = Self::stretch(model.states(), &poles, u.len());
                model.estimate_x0(u, measured, t).map(Some)
            }
        }
    }

    /// `run` over `sig` from this start, for a recursion with poles `poles`: `Zero`, `Given`
    /// and `Estimate` run it as it is (the caller passes a state on), `Data` over the reflected
    /// record, trimmed back to the record. `run` gets the record it runs by value, so that a
    /// recursion working in its input's buffer (the circulant solve) needs no copy of the
    /// reflected one.
    pub fn run<E: From<SignalError>>(
        &self,
        sig: &Signals,
        poles: &[crate::linalg::Cplx],
        run: impl FnOnce(Signals) -> Result<Signals, E>,
    ) -> Result<Signals, E> {
        let n = match self {
            InitialState::Data => {
                analysis::settling_samples(poles).min(sig.len().saturating_sub(1))
            }
            _ => 0,
        };
        if n == 0 {
            return run(sig.clone());
        }
        let out = run(sig.reflected(n)?)?;
        Ok(out.slice_samples(n, n + sig.len())?)
    }
}

/// The most states `StateSpace::estimate_x0` estimates (one free response each).
pub const MAX_ESTIMATED_STATES: usize = 400;

/// A discrete-time state-space model.
#[derive(Debug, Clone, PartialEq)]
pub struct StateSpace {
    phi: Mat,
    gamma: Mat,
    c: Mat,
    d: Mat,
    fs: f64,
    kind: Kind,
    shift: i64,
    input_names: Vec<String>,
    output_names: Vec<String>,
}

fn check_shapes(a: &Mat, b: &Mat, c: &Mat, d: &Mat, what: &str) -> Result<(), ModelError> {
    let n = a.rows();
    if a.cols() != n {
        return Err(ModelError::Shape(format!(
            "{what} must be square, not {}×{}",
            a.rows(),
            a.cols()
        )));
    }
    if b.rows() != n {
        return Err(ModelError::Shape(format!(
            "the input matrix has {} rows but the state matrix has {n} states",
            b.rows()
        )));
    }
    if c.cols() != n {
        return Err(ModelError::Shape(format!(
            "the output matrix has {} columns but there are {n} states",
            c.cols()
        )));
    }
    if d.rows() != c.rows() || d.cols() != b.cols() {
        return Err(ModelError::Shape(format!(
            "the feed-through matrix is {}×{} but must be {}×{} (outputs × inputs)",
            d.rows(),
            d.cols(),
            c.rows(),
            b.cols()
        )));
    }
    Ok(())
}

fn check_fs(fs: f64) -> Result<(), ModelError> {
    if fs.is_finite() && fs > 0.0 {
        Ok(())
    } else {
        Err(ModelError::Shape(format!(
            "sampling frequency {fs} Hz is not a positive finite number"
        )))
    }
}

impl StateSpace {
    /// A discrete model from its matrices Φ, Γ, C, D at `fs` Hz.
    pub fn new(phi: Mat, gamma: Mat, c: Mat, d: Mat, fs: f64) -> Result<Self, ModelError> {
        check_fs(fs)?;
        check_shapes(&phi, &gamma, &c, &d, "Φ")?;
        let input_names = (1..=gamma.cols()).map(|i| format!("u{i}")).collect();
        let output_names = (1..=c.rows()).map(|i| format!("y{i}")).collect();
        Ok(StateSpace {
            phi,
            gamma,
            c,
            d,
            fs,
            kind: Kind::Normal,
            shift: 0,
            input_names,
            output_names,
        })
    }

    /// The same matrices read as a model of `kind` whose input at model step k is v(k + shift)
    /// (in model time, i.e. after the reversal of a reversed kind).
    pub fn with_kind(mut self, kind: Kind, shift: i64) -> Self {
        self.kind = kind;
        self.shift = shift;
        self
    }

    /// Names of the inputs and outputs (counts must match).
    pub fn with_names(
        mut self,
        inputs: Vec<String>,
        outputs: Vec<String>,
    ) -> Result<Self, ModelError> {
        if inputs.len() != self.inputs() || outputs.len() != self.outputs() {
            return Err(ModelError::Shape(format!(
                "{} input and {} output names for a model with {} inputs and {} outputs",
                inputs.len(),
                outputs.len(),
                self.inputs(),
                self.outputs()
            )));
        }
        self.input_names = inputs;
        self.output_names = outputs;
        Ok(self)
    }

    /// The kind.
    pub fn kind(&self) -> Kind {
        self.kind
    }
    /// Input shift in model time: the model reads v(k + shift) at step k.
    pub fn shift(&self) -> i64 {
        self.shift
    }
    /// Input names.
    pub fn input_names(&self) -> &[String] {
        &self.input_names
    }
    /// Output names.
    pub fn output_names(&self) -> &[String] {
        &self.output_names
    }

    /// Zero-order-hold discretisation of ẋ = A x + B u, y = C x + D u at `fs` Hz:
    /// Φ = e^{AT}, Γ = ∫₀ᵀ e^{As} ds B, both from one exponential of the augmented matrix
    /// [[A, B], [0, 0]]·T.
    pub fn c2d(a: &Mat, b: &Mat, c: &Mat, d: &Mat, fs: f64) -> Result<Self, ModelError> {
        check_fs(fs)?;
        check_shapes(a, b, c, d, "A")?;
        let n = a.rows();
        let m = b.cols();
        let t = 1.0 / fs;
        let mut aug = Mat::zeros(n + m, n + m);
        for i in 0..n {
            for j in 0..n {
                aug.set(i, j, a.get(i, j) * t);
            }
            for j in 0..m {
                aug.set(i, n + j, b.get(i, j) * t);
            }
        }
        let e = aug.expm().map_err(|e| {
            ModelError::Linalg(LinalgError::Invalid(format!(
                "the zero-order-hold discretisation at {fs} Hz failed: {e}; [A, B]·T with T = \
                 1/fs must be of moderate size — the model's fastest dynamics are far faster than \
                 the sampling, or A and B are in the wrong units: raise fs, or check the units"
            )))
        })?;
        let mut phi = Mat::zeros(n, n);
        let mut gamma = Mat::zeros(n, m);
        for i in 0..n {
            for j in 0..n {
                phi.set(i, j, e.get(i, j));
            }
            for j in 0..m {
                gamma.set(i, j, e.get(i, n + j));
            }
        }
        StateSpace::new(phi, gamma, c.clone(), d.clone(), fs)
    }

    /// Number of states.
    pub fn states(&self) -> usize {
        self.phi.rows()
    }
    /// Number of inputs.
    pub fn inputs(&self) -> usize {
        self.gamma.cols()
    }
    /// Number of outputs.
    pub fn outputs(&self) -> usize {
        self.c.rows()
    }
    /// Sampling frequency in Hz.
    pub fn fs(&self) -> f64 {
        self.fs
    }
    /// Φ.
    pub fn phi(&self) -> &Mat {
        &self.phi
    }
    /// Γ.
    pub fn gamma(&self) -> &Mat {
        &self.gamma
    }
    /// C.
    pub fn c(&self) -> &Mat {
        &self.c
    }
    /// D.
    pub fn d(&self) -> &Mat {
        &self.d
    }

    /// Response to `u` from a zero initial state, outputs named after the model's outputs.
    pub fn simulate(&self, u: &Signals) -> Result<Signals, ModelError> {
        self.simulate_from(u, None)
    }

    /// The least-squares initial state for input `u` and measured outputs `measured`: the x0
    /// whose free response, added to the response from rest, fits `measured` best over the first
    /// `stretch` samples in model time (for a reversed kind the record's last ones) — linear in
    /// x0, y(x0) = y(0) + O x0 with O's column j the free response of state j. Solved by the
    /// SVD; directions the stretch cannot see (singular values below 1e-10 of the largest) are
    /// left at zero. At most `MAX_ESTIMATED_STATES` states.
    pub fn estimate_x0(
        &self,
        u: &Signals,
        measured: &Signals,
        stretch: usize,
    ) -> Result<Vec<f64>, ModelError> {
        let (n, p, len) = (self.states(), self.outputs(), u.len());
        if measured.channels() != p || measured.len() != len {
            return Err(ModelError::Shape(format!(
                "the measured outputs are {} but the model gives {p} outputs × {len} samples",
                measured.shape()
            )));
        }
        if n > MAX_ESTIMATED_STATES {
            return Err(ModelError::Shape(format!(
                "{n} states are too many to estimate an initial state (at most \
                 {MAX_ESTIMATED_STATES}); start from the data instead"
            )));
        }
        let t = stretch.clamp(1, len.max(1));
        if n == 0 || len == 0 {
            return Ok(vec![0.0; n]);
        }
        // the stretch in natural time: the record's start, or its end for a reversed kind; the
        // response from rest there needs the stretch's inputs and those a look-ahead reads
        let at = if self.kind.is_reversed() { len - t } else { 0 };
        let w = (t + self.shift.max(0) as usize).min(len);
        let (part, from) = if self.kind.is_reversed() {
            (u.slice_samples(len - w, len)?, len - w)
        } else {
            (u.slice_samples(0, w)?, 0)
        };
        let y0 = self.simulate(&part)?;
        let zeros = Signals::zeros(self.fs, self.inputs(), t)?;
        let mut o = crate::linalg::Mat::zeros(p * t, n);
        let mut e = vec![0.0; n];
        for j in 0..n {
            e.iter_mut()
                .enumerate()
                .for_each(|(i, v)| *v = f64::from(u8::from(i == j)));
            let free = self.simulate_from(&zeros, Some(&e))?;
            for i in 0..p {
                for (k, v) in free.channel(i).iter().enumerate() {
                    o.set(i * t + k, j, *v);
                }
            }
        }
        let d: Vec<f64> = (0..p)
            .flat_map(|i| {
                let (m, z) = (measured.channel(i), y0.channel(i));
                (at..at + t).map(move |k| m[k] - z[k - from])
            })
            .collect();
        let svd = o.svd()?;
        let top = svd.s.first().copied().unwrap_or(0.0);
        let mut x = vec![0.0; n];
        for (c, s) in svd.s.iter().enumerate() {
            if *s <= 1e-10 * top || *s == 0.0 {
                continue;
            }
            let proj: f64 = (0..p * t).map(|r| svd.u.get(r, c) * d[r]).sum::<f64>() / s;
            for (j, xj) in x.iter_mut().enumerate() {
                *xj += svd.v.get(j, c) * proj;
            }
        }
        Ok(x)
    }

    /// Response to `u` from the initial state `x0` (zero when `None`) at the first step in model
    /// time — for a reversed kind the end of the record; for a model reading d samples ahead,
    /// step −d, so that no input sample is lost. Inputs read from beyond the record are zero.
    pub fn simulate_from(&self, u: &Signals, x0: Option<&[f64]>) -> Result<Signals, ModelError> {
        check_input(u, self.inputs(), self.fs)?;
        if let Some(x) = x0 {
            if x.len() != self.states() {
                return Err(ModelError::Shape(format!(
                    "the initial state has {} entries but the model's state vector has {}",
                    x.len(),
                    self.states()
                )));
            }
        }
        let len = u.len();
        // a model reading ahead (shift d > 0) starts at step −d, so that the first d input
        // samples are used; a delayed one (d < 0) reads zeros before the record
        let lead = self.shift.max(0) as usize;
        let channels: Vec<&[f64]> = u.iter_channels().collect();
        let feed = kernel::Feed {
            channels: &channels,
            len,
            reversed: self.kind.is_reversed(),
            shift: self.shift,
        };
        let y = kernel::Dense::new(self).run(&feed, lead, x0);
        if let Some(pos) = y.iter().position(|v| !v.is_finite()) {
            return Err(diverged(&self.output_names, pos, len));
        }
        Ok(Signals::from_channel_major(
            self.fs,
            self.output_names.clone(),
            vec![String::new(); self.outputs()],
            y,
        )?)
    }
}

/// Checks a model input's channel count and rate.
pub(crate) fn check_input(u: &Signals, inputs: usize, fs: f64) -> Result<(), ModelError> {
    if u.channels() != inputs {
        return Err(ModelError::Shape(format!(
            "the model has {inputs} inputs but the signal has {} channels",
            u.channels()
        )));
    }
    if u.fs() != fs {
        return Err(ModelError::Shape(format!(
            "the model runs at {fs} Hz but the signal is sampled at {} Hz; resample first",
            u.fs()
        )));
    }
    Ok(())
}

/// The error for a simulation that left the finite numbers; `pos` indexes the channel-major
/// natural-order outputs.
pub(crate) fn diverged(names: &[String], pos: usize, len: usize) -> ModelError {
    let len = len.max(1);
    let (ch, k) = (pos / len, pos % len);
    ModelError::Shape(format!(
        "the simulation diverged: output `{}` is not finite at sample {k}; the model is \
         unstable (check model.poles())",
        names.get(ch).map_or("?", |s| s.as_str()),
    ))
}

/// As `diverged`, for the first non-finite model step `k` (all outputs), counted in natural
/// time.
pub(crate) fn diverged_at(names: &[String], k: usize, len: usize, reversed: bool) -> ModelError {
    let sample = if reversed {
        len.saturating_sub(1 + k)
    } else {
        k
    };
    ModelError::Shape(format!(
        "the simulation diverged: the outputs ({}) are not finite from sample {sample}{}; the \
         model is unstable (check model.poles())",
        names.join(", "),
        if reversed {
            " backwards (the model runs in reversed time)"
        } else {
            ""
        }
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn c2d_of_an_integrator_and_a_first_order_lag() {
        // ẋ = u: Φ = 1, Γ = T
        let one = Mat::identity(1);
        let m = StateSpace::c2d(&Mat::zeros(1, 1), &one, &one, &Mat::zeros(1, 1), 10.0).unwrap();
        assert!((m.gamma().get(0, 0) - 0.1).abs() < 1e-15);
        // ẋ = −a x + a u: Φ = e^{−aT}, Γ = 1 − e^{−aT}
        let a = 3.0;
        let am = Mat::from_rows(&[vec![-a]]).unwrap();
        let bm = Mat::from_rows(&[vec![a]]).unwrap();
        let m = StateSpace::c2d(&am, &bm, &one, &Mat::zeros(1, 1), 100.0).unwrap();
        let e = (-a / 100.0f64).exp();
        assert!((m.phi().get(0, 0) - e).abs() < 1e-14);
        assert!((m.gamma().get(0, 0) - (1.0 - e)).abs() < 1e-14);
        // the step response reaches the closed form at every sample
        let u = Signals::from_channels(100.0, vec![vec![1.0; 50]], None).unwrap();
        let y = m.simulate(&u).unwrap();
        for (k, v) in y.channel(0).iter().enumerate() {
            assert!((v - (1.0 - e.powi(k as i32))).abs() < 1e-12);
        }
    }

    #[test]
    fn shape_errors() {
        let one = Mat::identity(1);
        let e = StateSpace::new(one.clone(), Mat::zeros(2, 1), one.clone(), one.clone(), 1.0)
            .unwrap_err();
        assert!(e.to_string().contains("input matrix has 2 rows"));
        let m = StateSpace::new(one.clone(), one.clone(), one.clone(), one, 1.0).unwrap();
        let u = Signals::zeros(2.0, 1, 3).unwrap();
        assert!(m.simulate(&u).unwrap_err().to_string().contains("resample"));
    }
}

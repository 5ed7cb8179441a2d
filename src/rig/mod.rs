//! Rigs: where drives become responses (thesis sec. 1.4, 6.4). A `Rig` plays a drive and returns the
//! measured response; this module owns the trait, the virtual linear rig that plays a discrete
//! state-space model (with optional transducer noise and ADC quantisation), the n-DOF
//! mass–spring–damper rig built from M, C, K, and the safety limits (`limits`).

pub mod command;
pub mod files;
pub mod hydraulic;
pub mod limits;
pub mod presets;

use crate::excite::{channel_rng, unit_f64};
use crate::linalg::Mat;
use crate::model::{ModelError, StateSpace};
use crate::signal::Signals;
use std::fmt;

/// A failure while playing a drive.
#[derive(Debug, Clone, PartialEq)]
pub struct RigError(pub String);

impl fmt::Display for RigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}
impl std::error::Error for RigError {}
impl From<ModelError> for RigError {
    fn from(e: ModelError) -> Self {
        RigError(e.to_string())
    }
}

/// Something that turns drives into responses.
pub trait Rig {
    /// A one-line description ("linear rig: 2 inputs, 2 outputs, 4 states at 256 Hz").
    fn describe(&self) -> String;
    /// Number of drive channels.
    fn inputs(&self) -> usize;
    /// Number of response channels.
    fn outputs(&self) -> usize;
    /// Sampling frequency, Hz.
    fn fs(&self) -> f64;
    /// Plays `drive` and returns the response (same length and fs).
    fn play(&mut self, drive: &Signals) -> Result<Signals, RigError>;
}

/// Transducer imperfections of a virtual rig.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Transducers {
    /// Gaussian noise RMS per response channel (one value: all); none when empty.
    pub noise: Vec<f64>,
    /// ADC step per response channel (one value: all); none when empty.
    pub quantisation: Vec<f64>,
    /// Seed of the noise (each play draws new noise from seed and play count).
    pub seed: u64,
}

impl Transducers {
    fn value(v: &[f64], c: usize) -> f64 {
        match v.len() {
            0 => 0.0,
            1 => v[0],
            _ => v.get(c).copied().unwrap_or(0.0),
        }
    }

    /// Checks the values against `outputs` response channels.
    pub fn check(&self, outputs: usize) -> Result<(), RigError> {
        for (what, v) in [("noise", &self.noise), ("quantisation", &self.quantisation)] {
            if v.len() > 1 && v.len() != outputs {
                return Err(RigError(format!(
                    "{} {what} values for {outputs} response channels; give one, or one per channel",
                    v.len()
                )));
            }
            if v.iter().any(|x| !(x.is_finite() && *x >= 0.0)) {
                return Err(RigError(format!("{what} must be finite and not negative")));
            }
        }
        Ok(())
    }

    /// The measured response: noise added, then quantised.
    fn measure(&self, y: Signals, play: u64) -> Result<Signals, RigError> {
        if self.noise.iter().all(|v| *v == 0.0) && self.quantisation.iter().all(|v| *v == 0.0) {
            return Ok(y);
        }
        let mut data = Vec::with_capacity(y.channels() * y.len());
        for (c, x) in y.iter_channels().enumerate() {
            let sigma = Self::value(&self.noise, c);
            let q = Self::value(&self.quantisation, c);
            let mut rng = channel_rng(self.seed.wrapping_add(play.wrapping_mul(0x9e37_79b9)), c);
            for v in x {
                let mut m = *v;
                if sigma > 0.0 {
                    // Box–Muller
                    let u1 = unit_f64(&mut rng).max(f64::MIN_POSITIVE);
                    let u2 = unit_f64(&mut rng);
                    m += sigma * (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos();
                }
                if q > 0.0 {
                    m = (m / q).round() * q;
                }
                data.push(m);
            }
        }
        Signals::from_channel_major(y.fs(), y.names().to_vec(), y.units().to_vec(), data)
            .map_err(|e| RigError(e.to_string()))
    }
}

/// A virtual rig that is a discrete linear model, started from rest at every play, measured
/// through `Transducers`.
#[derive(Debug, Clone)]
pub struct LinearRig {
    model: StateSpace,
    transducers: Transducers,
    plays: u64,
}

impl LinearRig {
    /// A rig playing `model` exactly.
    pub fn new(model: StateSpace) -> Self {
        LinearRig {
            model,
            transducers: Transducers::default(),
            plays: 0,
        }
    }
    /// The same rig measured through `t`.
    pub fn with_transducers(mut self, t: Transducers) -> Result<Self, RigError> {
        t.check(self.model.outputs())?;
        self.transducers = t;
        Ok(self)
    }
    /// The model it plays.
    pub fn model(&self) -> &StateSpace {
        &self.model
    }
}

/// What an m-c-k rig measures.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Quantity {
    /// Displacement.
    Displacement,
    /// Velocity.
    Velocity,
    /// Acceleration.
    Acceleration,
}

/// The continuous model of an n-DOF mass–spring–damper, M z̈ + C ż + K z = S f (eq. 7.13), with
/// the forces f at the degrees of freedom `forced`, the state [z; ż], and `quantity` × `scale`
/// measured at every degree of freedom (acceleration has a direct transmission), discretised
/// exactly (zero-order hold, App. A) at `fs`.
pub fn mck(
    m: &Mat,
    c: &Mat,
    k: &Mat,
    forced: &[usize],
    quantity: Quantity,
    scale: f64,
    fs: f64,
) -> Result<StateSpace, RigError> {
    let n = m.rows();
    for (what, x) in [("mass", m), ("damping", c), ("stiffness", k)] {
        if x.rows() != n || x.cols() != n {
            return Err(RigError(format!(
                "the {what} matrix is {}×{} but the mass matrix is {n}×{n}",
                x.rows(),
                x.cols()
            )));
        }
    }
    if n == 0 {
        return Err(RigError(
            "an m-c-k rig needs at least one degree of freedom".into(),
        ));
    }
    if let Some(&bad) = forced.iter().find(|&&i| i >= n) {
        return Err(RigError(format!(
            "force at degree of freedom {bad}, but there are only {n} (0…{})",
            n - 1
        )));
    }
    let minv = m
        .inverse(1e-12)
        .map_err(|e| RigError(e.to_string()))?
        .ok_or_else(|| {
            RigError("the mass matrix is singular; every degree of freedom needs mass".into())
        })?;
    let mk = minv
        .mul(k)
        .map_err(|e| RigError(e.to_string()))?
        .scaled(-1.0);
    let mc = minv
        .mul(c)
        .map_err(|e| RigError(e.to_string()))?
        .scaled(-1.0);
    let mut s = Mat::zeros(n, forced.len());
    for (j, &i) in forced.iter().enumerate() {
        s.set(i, j, 1.0);
    }
    let ms = minv.mul(&s).map_err(|e| RigError(e.to_string()))?;
    let mut a = Mat::zeros(2 * n, 2 * n);
    a.set_block(0, n, &Mat::identity(n));
    a.set_block(n, 0, &mk);
    a.set_block(n, n, &mc);
    let mut b = Mat::zeros(2 * n, forced.len());
    b.set_block(n, 0, &ms);
    let mut cm = Mat::zeros(n, 2 * n);
    let mut d = Mat::zeros(n, forced.len());
    match quantity {
        Quantity::Displacement => cm.set_block(0, 0, &Mat::identity(n)),
        Quantity::Velocity => cm.set_block(0, n, &Mat::identity(n)),
        Quantity::Acceleration => {
            cm.set_block(0, 0, &mk);
            cm.set_block(0, n, &mc);
            d = ms.clone();
        }
    }
    let sys = StateSpace::c2d(&a, &b, &cm.scaled(scale), &d.scaled(scale), fs)?;
    let inputs = forced.iter().map(|i| format!("f{}", i + 1)).collect();
    let prefix = match quantity {
        Quantity::Displacement => "z",
        Quantity::Velocity => "v",
        Quantity::Acceleration => "a",
    };
    let outputs = (1..=n).map(|i| format!("{prefix}{i}")).collect();
    Ok(sys.with_names(inputs, outputs)?)
}

impl Rig for LinearRig {
    fn describe(&self) -> String {
        format!(
            "linear rig: {} inputs, {} outputs, {} states at {} Hz{}",
            self.model.inputs(),
            self.model.outputs(),
            self.model.states(),
            self.model.fs(),
            if self.transducers.noise.iter().any(|v| *v > 0.0) {
                ", with transducer noise"
            } else {
                ""
            }
        )
    }
    fn inputs(&self) -> usize {
        self.model.inputs()
    }
    fn outputs(&self) -> usize {
        self.model.outputs()
    }
    fn fs(&self) -> f64 {
        self.model.fs()
    }
    fn play(&mut self, drive: &Signals) -> Result<Signals, RigError> {
        let y = self.model.simulate(drive)?;
        self.plays += 1;
        self.transducers.measure(y, self.plays)
    }
}

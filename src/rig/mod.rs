//! Rigs: where drives become responses (thesis sec. 1.4, 6.4). A `Rig` plays a drive and returns the
//! measured response; this module owns the trait, the virtual linear rig that plays a discrete
//! state-space model (with optional transducer noise and ADC quantisation), the n-DOF
//! mass–spring–damper rig built from M, C, K, and the safety limits (`limits`).

pub mod ageing;
pub mod command;
pub mod files;
pub mod hydraulic;
pub mod journal;
pub mod limits;
pub mod presets;

use crate::excite::{channel_rng, unit_f64};
use crate::linalg::Mat;
use crate::model::arx::ArxSet;
use crate::model::{ModelError, StateSpace};
use crate::signal::Signals;
use std::cell::RefCell;
use std::fmt;
use std::rc::Rc;

/// A rig shared by everything that plays on it (a rig is one physical thing: its play count,
/// exchange files and noise are one sequence, whatever handle plays).
pub type SharedRig = Rc<RefCell<Box<dyn Rig>>>;

/// Makes, on the thread that will play it, a copy of a virtual rig (`Rig::fork`): built there,
/// so that a copy behind limits (whose wrapper shares its rig) never crosses threads.
pub type Fork = Box<dyn FnOnce() -> Box<dyn Rig> + Send>;

/// A failure while playing a drive: the rig failed, or a limit stopped the play.
#[derive(Debug, Clone, PartialEq)]
pub struct RigError {
    /// What went wrong, and how to fix it.
    pub message: String,
    /// True when a safety limit refused the drive (never played) or stopped at the response.
    pub limit: bool,
}

impl RigError {
    /// A failure of the rig.
    pub fn new(message: impl Into<String>) -> Self {
        RigError {
            message: message.into(),
            limit: false,
        }
    }
    /// A limit violation.
    pub fn limit(message: impl Into<String>) -> Self {
        RigError {
            message: message.into(),
            limit: true,
        }
    }
}

impl fmt::Display for RigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.message)
    }
}
impl std::error::Error for RigError {}
impl From<ModelError> for RigError {
    fn from(e: ModelError) -> Self {
        RigError::new(e.to_string())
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
    /// The drive channels (actuators): names and units. Default `drive1…`, no unit.
    fn input_channels(&self) -> Channels {
        Channels::numbered("drive", self.inputs())
    }
    /// The response channels (transducers): names and units. Default `ch1…`, no unit.
    fn output_channels(&self) -> Channels {
        Channels::numbered("ch", self.outputs())
    }
    /// The safety limits every play is checked against (`limits::Guarded`); none by default.
    fn limits(&self) -> Option<&limits::RigLimits> {
        None
    }
    /// What happened at the last plays besides the plain play (clipped drives, responses found
    /// already there); taken, so each is reported once.
    fn take_events(&mut self) -> Vec<String> {
        Vec::new()
    }
    /// Counts a play as done without playing it (a resumed run whose response is recorded):
    /// play numbers, exchange file names and transducer noise of later plays stay as in the
    /// uninterrupted run.
    fn skip_play(&mut self) {}
    /// Counts a play as done, answered by its recorded `response` (a resumed run): a rig whose
    /// state follows its responses (an ageing specimen) takes it as if played. Default:
    /// `skip_play`.
    fn replayed(&mut self, _drive: &Signals, _response: &Signals) {
        self.skip_play();
    }
    /// The file the last play's response was read from, when the rig keeps it in the run
    /// folder as part of the run's record (a program rig's `rig_response_NNN`): the journal
    /// then references it by hash instead of copying it. None (the default) for a rig whose
    /// responses are not files of the run (virtual rigs; `rig::files`, whose inbox is the
    /// controller's).
    fn recorded_response(&self) -> Option<std::path::PathBuf> {
        None
    }
    /// Whether every play writes its drive, exactly as given, bit for bit into a file of the
    /// run that `recorded_drive` names after the play (a program rig exchanging CSV): the
    /// journal then references it instead of copying it. False by default.
    fn keeps_drives(&self) -> bool {
        false
    }
    /// The file holding the last play's drive bit for bit (see `keeps_drives`).
    fn recorded_drive(&self) -> Option<std::path::PathBuf> {
        None
    }
    /// A copy of this rig for work that runs beside other work (the events of a schedule,
    /// each iterated on a rig of its own): the same structure, limits and transducers, its
    /// plays counted from none and its transducer noise a stream of its own, picked by
    /// `stream` — so what a copy plays depends on the rig and `stream` only, never on which
    /// other copies play at the same time or on how many threads run them. None (the default)
    /// for a rig that is one physical thing (`rig::files`, `rig::command`) or whose state
    /// follows its plays (an ageing specimen): its work runs one play after the other on it.
    fn fork(&self, _stream: u64) -> Option<Fork> {
        None
    }
}

/// The `Rig` methods of a wrapper that hands its channels and counts to the rig it wraps
/// (`inner: SharedRig`): inputs, outputs, fs, channels, skip_play and the recorded files.
macro_rules! delegate_to_inner {
    () => {
        fn inputs(&self) -> usize {
            self.inner.borrow().inputs()
        }
        fn outputs(&self) -> usize {
            self.inner.borrow().outputs()
        }
        fn fs(&self) -> f64 {
            self.inner.borrow().fs()
        }
        fn input_channels(&self) -> $crate::rig::Channels {
            self.inner.borrow().input_channels()
        }
        fn output_channels(&self) -> $crate::rig::Channels {
            self.inner.borrow().output_channels()
        }
        fn skip_play(&mut self) {
            self.inner.borrow_mut().skip_play();
        }
        fn recorded_response(&self) -> Option<std::path::PathBuf> {
            self.inner.borrow().recorded_response()
        }
        fn keeps_drives(&self) -> bool {
            self.inner.borrow().keeps_drives()
        }
        fn recorded_drive(&self) -> Option<std::path::PathBuf> {
            self.inner.borrow().recorded_drive()
        }
        fn replayed(
            &mut self,
            drive: &$crate::signal::Signals,
            response: &$crate::signal::Signals,
        ) {
            self.inner.borrow_mut().replayed(drive, response);
        }
    };
}
pub(crate) use delegate_to_inner;

/// The `Rig` methods of an exchange rig (`inputs`, `outputs: Channels`, `fs`, `events`, and
/// `next`, the next play's number): counts, channels, events and skip_play.
macro_rules! exchange_accessors {
    () => {
        fn inputs(&self) -> usize {
            self.inputs.len()
        }
        fn outputs(&self) -> usize {
            self.outputs.len()
        }
        fn fs(&self) -> f64 {
            self.fs
        }
        fn input_channels(&self) -> $crate::rig::Channels {
            self.inputs.clone()
        }
        fn output_channels(&self) -> $crate::rig::Channels {
            self.outputs.clone()
        }
        fn take_events(&mut self) -> Vec<String> {
            std::mem::take(&mut self.events)
        }
        fn skip_play(&mut self) {
            self.next += 1;
        }
    };
}
pub(crate) use exchange_accessors;

/// Names and units of a rig's channels.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Channels {
    /// Channel names.
    pub names: Vec<String>,
    /// Engineering units ("" where unknown).
    pub units: Vec<String>,
}

impl Channels {
    /// `prefix1`, `prefix2`, … without units.
    pub fn numbered(prefix: &str, n: usize) -> Self {
        Channels {
            names: (1..=n).map(|i| format!("{prefix}{i}")).collect(),
            units: vec![String::new(); n],
        }
    }
    /// Names with one unit for all.
    pub fn named(names: Vec<String>, unit: &str) -> Self {
        let units = vec![unit.to_string(); names.len()];
        Channels { names, units }
    }
    /// Number of channels.
    pub fn len(&self) -> usize {
        self.names.len()
    }
    /// True when there are none.
    pub fn is_empty(&self) -> bool {
        self.names.is_empty()
    }
    /// `name [unit]` of channel `c` (just the name without a unit).
    pub fn label(&self, c: usize) -> String {
        match (self.names.get(c), self.units.get(c)) {
            (Some(n), Some(u)) if !u.is_empty() => format!("{n} [{u}]"),
            (Some(n), _) => n.clone(),
            _ => format!("channel {}", c + 1),
        }
    }
    /// `sig` with these names, and these units where it has none.
    pub fn apply(&self, sig: &Signals) -> Result<Signals, RigError> {
        if sig.channels() != self.len() {
            return Err(RigError::new(format!(
                "{} channels given for the rig's {} ({})",
                sig.channels(),
                self.len(),
                self.names.join(", ")
            )));
        }
        let units: Vec<String> = sig
            .units()
            .iter()
            .zip(&self.units)
            .map(|(have, rig)| {
                if have.is_empty() {
                    rig.clone()
                } else {
                    have.clone()
                }
            })
            .collect();
        sig.with_names(self.names.clone())
            .and_then(|s| s.with_units(units))
            .map_err(|e| RigError::new(e.to_string()))
    }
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
    /// The per-channel values of `v` for `outputs` channels (zeros when `v` is empty).
    fn values(v: &[f64], outputs: usize, what: &str) -> Result<Vec<f64>, RigError> {
        if v.is_empty() {
            return Ok(vec![0.0; outputs]);
        }
        crate::signal::per_channel(v, outputs, what, "response channel").map_err(RigError::new)
    }

    /// Checks the values against `outputs` response channels.
    pub fn check(&self, outputs: usize) -> Result<(), RigError> {
        for (what, v) in [("noise", &self.noise), ("quantisation", &self.quantisation)] {
            Self::values(v, outputs, &format!("{what} values"))?;
            if v.iter().any(|x| !(x.is_finite() && *x >= 0.0)) {
                return Err(RigError::new(format!(
                    "{what} must be finite and not negative"
                )));
            }
        }
        Ok(())
    }

    /// The same transducers drawing their noise from stream `stream` of this seed (`Rig::fork`):
    /// the seed mixed with the stream by SplitMix64's finaliser, so nearby streams give
    /// unrelated noise.
    pub fn forked(&self, stream: u64) -> Transducers {
        let mut z = self.seed ^ stream.wrapping_mul(0x9e37_79b9_7f4a_7c15);
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        Transducers {
            seed: z ^ (z >> 31),
            ..self.clone()
        }
    }

    /// The measured response: noise added, then quantised.
    fn measure(&self, y: Signals, play: u64) -> Result<Signals, RigError> {
        if self.noise.iter().all(|v| *v == 0.0) && self.quantisation.iter().all(|v| *v == 0.0) {
            return Ok(y);
        }
        let noise = Self::values(&self.noise, y.channels(), "noise values")?;
        let quantisation = Self::values(&self.quantisation, y.channels(), "quantisation values")?;
        // in the response's own buffer: a lab-size play makes one record, not two
        let seed = self.seed.wrapping_add(play.wrapping_mul(0x9e37_79b9));
        Ok(y.edit_channels(|c, x| {
            let (sigma, q) = (noise[c], quantisation[c]);
            let mut rng = channel_rng(seed, c);
            for v in x.iter_mut() {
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
                *v = m;
            }
        }))
    }
}

/// A virtual rig that is a discrete linear model, started from rest at every play, measured
/// through `Transducers`.
#[derive(Debug, Clone)]
pub struct LinearRig {
    model: StateSpace,
    /// The difference equations the state-space form was combined from, when there are some:
    /// plays run them (cost ∝ parameters × N) instead of the dense state recursion (∝ states² × N).
    arx: Option<ArxSet>,
    transducers: Transducers,
    plays: u64,
}

impl LinearRig {
    /// A rig playing `model` exactly.
    pub fn new(model: StateSpace) -> Self {
        LinearRig {
            model,
            arx: None,
            transducers: Transducers::default(),
            plays: 0,
        }
    }

    /// A rig playing a normal set of difference equations (an identified MISO ARX model, sec.
    /// 4.2) exactly. Its state-space form (App. B / C) is what `model` shows; the plays run the
    /// equations themselves, which gives the same responses (to round-off) at a cost proportional
    /// to the parameters rather than to the square of the states — 64 channels of order 10 are
    /// 640 states.
    pub fn from_arx(set: ArxSet) -> Result<Self, RigError> {
        if set.kind != crate::model::Kind::Normal {
            return Err(RigError::new(format!(
                "a {} model maps responses to drives; a rig needs a normal model (ident::arx(u, y, #{{kind: \"normal\"}}))",
                set.kind.name().replace('_', " ")
            )));
        }
        let (model, _) = set.to_state_space()?;
        Ok(LinearRig {
            model,
            arx: Some(set),
            transducers: Transducers::default(),
            plays: 0,
        })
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

/// The most degrees of freedom an m-c-k rig takes: its discretisation (a matrix exponential of
/// 2n states) and every play grow as n³ and n², so 500 (1000 states, about a second) is the
/// documented bound; a larger structure is a reduced (modal) model's job.
pub const MAX_MCK_DOF: usize = 500;

/// A hard test rig: a chain of `n` unit masses joined by springs of (2π·15 Hz)² N/m (the first
/// also to the ground), mass-proportional damping with every mode decaying at `decay` 1/s (the
/// slowest pole |p| = e^{−decay/fs}: 0.998 at 1 /s and 512 Hz), a force at every mass and every
/// displacement measured in mm — lightly damped, as many drives as responses, and a sampling
/// zero near z = −1 in every response (`mck`).
pub fn mck_chain(n: usize, decay: f64, fs: f64) -> Result<StateSpace, RigError> {
    let k = (2.0 * std::f64::consts::PI * 15.0f64).powi(2);
    let mut km = Mat::zeros(n, n);
    for i in 0..n {
        km.set(i, i, if i + 1 < n { 2.0 * k } else { k });
        if i + 1 < n {
            km.set(i, i + 1, -k);
            km.set(i + 1, i, -k);
        }
    }
    let forced: Vec<usize> = (0..n).collect();
    mck(
        &Mat::identity(n),
        &Mat::identity(n).scaled(2.0 * decay),
        &km,
        &forced,
        Quantity::Displacement,
        1000.0,
        fs,
    )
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
            return Err(RigError::new(format!(
                "the {what} matrix is {}×{} but the mass matrix is {n}×{n}",
                x.rows(),
                x.cols()
            )));
        }
    }
    if n == 0 {
        return Err(RigError::new(
            "an m-c-k rig needs at least one degree of freedom",
        ));
    }
    if n > MAX_MCK_DOF {
        return Err(RigError::new(format!(
            "{n} degrees of freedom are more than an m-c-k rig takes ({MAX_MCK_DOF}: its \
             discretisation grows as n³); reduce the structure to its modes below the rig's \
             band and give the reduced matrices"
        )));
    }
    if let Some(&bad) = forced.iter().find(|&&i| i >= n) {
        return Err(RigError::new(format!(
            "force at degree of freedom {bad}, but there are only {n} (0…{})",
            n - 1
        )));
    }
    let minv = m
        .inverse(1e-12)
        .map_err(|e| RigError::new(e.to_string()))?
        .ok_or_else(|| {
            RigError::new("the mass matrix is singular; every degree of freedom needs mass")
        })?;
    let mk = minv
        .mul(k)
        .map_err(|e| RigError::new(e.to_string()))?
        .scaled(-1.0);
    let mc = minv
        .mul(c)
        .map_err(|e| RigError::new(e.to_string()))?
        .scaled(-1.0);
    let mut s = Mat::zeros(n, forced.len());
    for (j, &i) in forced.iter().enumerate() {
        s.set(i, j, 1.0);
    }
    let ms = minv.mul(&s).map_err(|e| RigError::new(e.to_string()))?;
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
    let sys = StateSpace::c2d(&a, &b, &cm.scaled(scale), &d.scaled(scale), fs).map_err(|e| {
        RigError::new(format!(
            "the {n}-mass m-c-k rig (fastest mode {:.3e} rad/s by ‖M⁻¹K‖₁^½) at {fs} Hz: {e}",
            mk.norm1().sqrt()
        ))
    })?;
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
            "linear rig: {} inputs, {} outputs, {} states at {} Hz{}{}",
            self.model.inputs(),
            self.model.outputs(),
            self.model.states(),
            self.model.fs(),
            if self.arx.is_some() {
                ", played as difference equations"
            } else {
                ""
            },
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
        let y = crate::progress::labelled("rig::linear play", || match &self.arx {
            Some(set) => set.simulate(drive, None),
            None => self.model.simulate(drive),
        })?;
        self.plays += 1;
        self.transducers.measure(y, self.plays)
    }
    fn input_channels(&self) -> Channels {
        Channels::named(self.model.input_names().to_vec(), "")
    }
    fn output_channels(&self) -> Channels {
        Channels::named(self.model.output_names().to_vec(), "")
    }
    fn skip_play(&mut self) {
        self.plays += 1;
    }
    fn fork(&self, stream: u64) -> Option<Fork> {
        let rig = LinearRig {
            transducers: self.transducers.forked(stream),
            plays: 0,
            ..self.clone()
        };
        Some(Box::new(move || Box::new(rig)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::arx::{Equation, Lagged};
    use crate::model::Kind;

    #[test]
    fn an_mck_rig_larger_than_its_documented_bound_is_refused_at_once() {
        let n = MAX_MCK_DOF + 1;
        let i = Mat::identity(n);
        let t0 = std::time::Instant::now();
        let e = mck(&i, &i, &i, &[0], Quantity::Displacement, 1.0, 100.0).unwrap_err();
        assert!(
            e.to_string()
                .contains("501 degrees of freedom are more than an m-c-k rig takes (500"),
            "{e}"
        );
        assert!(t0.elapsed().as_secs_f64() < 1.0);
    }

    #[test]
    fn an_mck_rig_with_absurd_stiffness_is_refused_at_once_naming_the_fix() {
        // k in N/mm given as if N/µm ×1e12: ‖A·T‖ far beyond what scaling and squaring bounds
        let i = Mat::identity(2);
        let k = Mat::from_rows(&[vec![2e30, -1e30], vec![-1e30, 1e30]]).unwrap();
        let t0 = std::time::Instant::now();
        let e = mck(&i, &i, &k, &[0], Quantity::Displacement, 1.0, 100.0)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("the 2-mass m-c-k rig") && e.contains("squarings"),
            "{e}"
        );
        assert!(e.contains("raise fs, or check the units"), "{e}");
        assert!(t0.elapsed().as_secs_f64() < 1.0);
        // finite matrices whose A·T has an infinite norm
        let k = Mat::from_rows(&[vec![1.7e308, 0.0], vec![1.7e308, 1.0]]).unwrap();
        let e = mck(&i, &i, &k, &[0], Quantity::Displacement, 1.0, 100.0).unwrap_err();
        assert!(e.to_string().contains("squarings"), "{e}");
    }

    /// Two coupled outputs of order 2 (sec. 7.3's structure: b at lags 0–2, c at lags 1–2).
    fn coupled() -> ArxSet {
        let eq = |a1: f64, b: [f64; 3], c: [f64; 2], own: usize| Equation {
            a: vec![1.0, a1, 0.2],
            b: vec![
                Lagged {
                    first: 0,
                    coef: b.to_vec(),
                },
                Lagged {
                    first: 0,
                    coef: b.iter().map(|v| 0.3 * v).collect(),
                },
            ],
            c: (0..2)
                .map(|o| {
                    if o == own {
                        Lagged::default()
                    } else {
                        Lagged {
                            first: 1,
                            coef: c.to_vec(),
                        }
                    }
                })
                .collect(),
        };
        ArxSet {
            kind: Kind::Normal,
            fs: 100.0,
            inputs: vec!["u1".into(), "u2".into()],
            outputs: vec!["y1".into(), "y2".into()],
            eqs: vec![
                eq(-0.5, [0.2, -0.1, 0.4], [0.05, -0.02], 0),
                eq(-0.3, [0.1, 0.3, -0.2], [-0.04, 0.01], 1),
            ],
        }
    }

    #[test]
    fn a_rig_of_difference_equations_plays_as_its_state_space_form() {
        let set = coupled();
        let (ss, _) = set.to_state_space().unwrap();
        let mut structured = LinearRig::from_arx(set).unwrap();
        let mut dense = LinearRig::new(ss);
        assert!(structured
            .describe()
            .ends_with("played as difference equations"));
        let u = crate::excite::random(&crate::excite::RandomSpec::flat(
            2,
            100.0,
            20.0,
            (0.5, 30.0),
            1.0,
            3,
            1.0,
        ))
        .unwrap()
        .with_names(vec!["u1".into(), "u2".into()])
        .unwrap();
        let (a, b) = (structured.play(&u).unwrap(), dense.play(&u).unwrap());
        assert_eq!(a.names(), b.names());
        // two exact realisations of one system: they differ by round-off only
        let scale = b.max_abs().iter().fold(0.0f64, |m, v| m.max(*v));
        for c in 0..2 {
            for (x, y) in a.channel(c).iter().zip(b.channel(c)) {
                assert!((x - y).abs() <= 1e-10 * scale, "{x} vs {y}");
            }
        }
        // an inverse is refused
        let mut inv = coupled();
        inv.kind = Kind::ReversedInverse;
        let e = LinearRig::from_arx(inv).unwrap_err();
        assert!(e.message.contains("a rig needs a normal model"), "{e}");
    }
}

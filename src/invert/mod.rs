//! Model inversion (thesis ch. 5, sec. 6.3–6.4.1): from desired responses to the drives that
//! produce them.
//!
//! This module owns the `Inverse` — an inverse model in whichever realisation is fastest to
//! simulate, with its poles, the formulation it came from and a readable trace of how it was
//! chosen — and the selection of fig. 5.2 / 6.4 (`auto`): a directly identified reversed inverse
//! if it is stable; otherwise the normal model combined into state space, inverted to a forward
//! inverse if its transmission zeros are stable, else to a reversed inverse; otherwise the LQ
//! servo-controller of App. D and the optimal inverse (beyond the thesis), measured against
//! each other on a test record. Submodules: `ss` (state-space inversions, sec. 5.5–5.6), `arx`
//! (difference-equation inversions, sec. 5.4), `lq` (the servo route, sec. 5.8).

pub mod arx;
pub mod lq;
pub mod optimal;
pub mod servo;
pub mod ss;

use crate::fdomain::{DriveMode, FrfInverse};
use crate::linalg::Cplx;
use crate::model::analysis::spectral_radius;
use crate::model::arx::ArxSet;
use crate::model::{InitialState, Kind, StateSpace};
use crate::signal::Signals;

/// Why an inversion failed, or why an inverse cannot be applied.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum InvertError {
    /// What was wrong and, where it can be said, how to fix it.
    #[error("{0}")]
    Invalid(String),
    /// The inverse has a pole on or outside the unit circle: its drives would diverge.
    #[error(
        "the {formulation} is unstable (largest |pole| = {}); its drives would diverge. Choose a \
         stable formulation (invert::auto tries them all)",
        fmt4(*largest_pole)
    )]
    Unstable {
        /// The formulation ("forward inverse, state space (eq. 5.22–5.23)").
        formulation: String,
        /// The largest pole magnitude.
        largest_pole: f64,
    },
    /// A model could not be built or used.
    #[error(transparent)]
    Model(#[from] crate::model::ModelError),
    /// A linear-algebra step failed.
    #[error(transparent)]
    Linalg(#[from] crate::linalg::LinalgError),
    /// The LQ servo-controller could not be designed or run.
    #[error(transparent)]
    Servo(#[from] crate::invert::servo::ServoError),
    /// The frequency-domain method failed.
    #[error(transparent)]
    Fdomain(#[from] crate::fdomain::FdomainError),
    /// Building or combining signals failed.
    #[error(transparent)]
    Signal(#[from] crate::signal::SignalError),
    /// An excitation signal could not be generated.
    #[error(transparent)]
    Excite(#[from] crate::excite::ExciteError),
}

/// How the inverse was obtained.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Method {
    /// Converted from a normal model, natural time (sec. 5.4.1, 5.5).
    ForwardInverse,
    /// Converted from a normal model, reversed time (sec. 5.4.2, 5.6).
    ReversedInverse,
    /// Identified directly as an inverse (sec. 5.7) and used as it is.
    Direct,
    /// The model in closed loop with the LQ optimal servo-controller (sec. 5.8, App. D).
    LqServo,
    /// The frequency-domain baseline: the FRF matrix inverted line by line (sec. 1.2, ch. 9).
    Frf,
    /// The regularised least-squares drive over the whole record (norm-optimal ILC in iterate).
    Optimal,
}

impl Method {
    /// The script name.
    pub fn name(self) -> &'static str {
        match self {
            Method::ForwardInverse => "forward_inverse",
            Method::ReversedInverse => "reversed_inverse",
            Method::Direct => "direct",
            Method::LqServo => "lq_servo",
            Method::Frf => "frf",
            Method::Optimal => "optimal",
        }
    }
}

/// How the inverse is simulated.
#[derive(Debug, Clone)]
pub enum Realisation {
    /// Difference equations (structured, the fastest for identified models).
    Arx(ArxSet),
    /// A dense state-space model.
    StateSpace(StateSpace),
    /// The LQ servo route: closed loop, delay compensation and corrections.
    Servo(Box<lq::LqServo>),
    /// The inverted FRF matrix (shared: it can be large).
    Frf(std::sync::Arc<FrfInverse>),
    /// The optimisation over the record.
    Optimal(std::sync::Arc<optimal::OptimalInverse>),
}

/// A model to invert: difference equations or state space.
#[derive(Debug, Clone, Copy)]
pub enum Source<'a> {
    /// An identified (or ARX-level inverted) set of difference equations.
    Arx(&'a ArxSet),
    /// A state-space model.
    StateSpace(&'a StateSpace),
}

impl Source<'_> {
    fn kind(&self) -> Kind {
        match self {
            Source::Arx(a) => a.kind,
            Source::StateSpace(s) => s.kind(),
        }
    }
    /// The state-space form, with a line for the trace when a conversion was needed.
    fn state_space(&self) -> Result<(StateSpace, Option<String>), InvertError> {
        match self {
            Source::StateSpace(s) => Ok(((*s).clone(), None)),
            Source::Arx(a) => {
                let (ss, app) = a.to_state_space()?;
                let line = format!(
                    "combined the {} ARX equations ({} → {}) into state space by {}: {} states",
                    a.kind.name().replace('_', " "),
                    a.inputs.join(", "),
                    a.outputs.join(", "),
                    app.describe(),
                    ss.states()
                );
                Ok((ss, Some(line)))
            }
        }
    }
    fn describe(&self) -> String {
        match self {
            Source::Arx(a) => format!(
                "{} ARX model ({} → {})",
                a.kind.name().replace('_', " "),
                a.inputs.join(", "),
                a.outputs.join(", ")
            ),
            Source::StateSpace(s) => format!(
                "{} state-space model ({} inputs, {} outputs, {} states)",
                s.kind().name().replace('_', " "),
                s.inputs(),
                s.outputs(),
                s.states()
            ),
        }
    }
}

/// An inverse model: desired responses in, drives out.
#[derive(Debug, Clone)]
pub struct Inverse {
    method: Method,
    formulation: String,
    realisation: Realisation,
    ss: Option<StateSpace>,
    responses: Vec<String>,
    drives: Vec<String>,
    poles: Vec<Cplx>,
    trace: Vec<String>,
}

/// The reversed-inverse formulations (sec. 5.4.2, 5.6).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ReversedForm {
    /// Relative-order independent if Φ is invertible, else the ARX-level conversion for
    /// difference equations, else relative-order dependent.
    #[default]
    Auto,
    /// Eq. 5.49–5.50.
    Independent,
    /// Eq. 5.38–5.41.
    Dependent,
    /// Sec. 5.4.2 (difference equations only).
    Arx,
}

/// Where the forward inverse is formed (sec. 5.4.1 or 5.5).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Level {
    /// State space (eq. 5.22–5.23), the thesis' recommendation (sec. 5.10.1).
    #[default]
    StateSpace,
    /// Difference equations (sec. 5.4.1).
    Arx,
}

/// "0.917±1.038i, 0, 0": conjugate pairs folded, at most 8 shown.
pub fn format_poles(p: &[Cplx]) -> String {
    let mut parts = Vec::new();
    let mut skip_conj: Option<Cplx> = None;
    for z in p {
        if let Some(c) = skip_conj.take() {
            if (c.re - z.re).abs() <= 1e-9 * (1.0 + z.abs())
                && (c.im + z.im).abs() <= 1e-9 * (1.0 + z.abs())
            {
                continue;
            }
        }
        let tiny = 1e-9 * (1.0 + z.abs());
        let re = if z.re.abs() < tiny { 0.0 } else { z.re };
        if z.im.abs() > tiny {
            parts.push(format!("{}±{}i", fmt4(re), fmt4(z.im.abs())));
            skip_conj = Some(*z);
        } else {
            parts.push(fmt4(re));
        }
    }
    let n = parts.len();
    if n > 8 {
        parts.truncate(8);
        parts.push(format!("… ({n} in all)"));
    }
    if parts.is_empty() {
        "none".into()
    } else {
        parts.join(", ")
    }
}

fn fmt4(v: f64) -> String {
    let s = format!("{v:.4}");
    let s = s.trim_end_matches('0').trim_end_matches('.').to_string();
    if s == "-0" {
        "0".into()
    } else {
        s
    }
}

fn verdict(p: &[Cplx]) -> String {
    let r = spectral_radius(p);
    format!(
        "poles {} (largest |λ| = {}): {}",
        format_poles(p),
        fmt4(r),
        if r < 1.0 { "stable" } else { "unstable" }
    )
}

impl Inverse {
    fn new(
        method: Method,
        formulation: String,
        realisation: Realisation,
        ss: StateSpace,
        mut trace: Vec<String>,
    ) -> Result<Inverse, InvertError> {
        let poles = ss.poles()?;
        trace.push(format!("{formulation}: {}", verdict(&poles)));
        Ok(Inverse {
            method,
            formulation,
            realisation,
            responses: ss.input_names().to_vec(),
            drives: ss.output_names().to_vec(),
            ss: Some(ss),
            poles,
            trace,
        })
    }

    /// The optimal inverse `inv` (no poles: every drive is an optimisation over the record).
    pub fn from_optimal(inv: optimal::OptimalInverse, mut trace: Vec<String>) -> Inverse {
        let o = &inv.options;
        let formulation = format!(
            "optimal drive: min ‖W(y_d − G u)‖² + λ‖u‖² + μ‖Δu‖² (λ = {}, μ = {} × the largest \
             eigenvalue of GᵀW²G; {}; CG / projected gradient to {})",
            if o.noise.is_empty() {
                fmt_sig(o.lambda)
            } else {
                "auto (the discrepancy principle)".to_string()
            },
            fmt_sig(o.mu),
            if o.bounds.is_empty() {
                "no drive bounds".to_string()
            } else {
                format!("bounds {:?}", o.bounds)
            },
            fmt_sig(o.tol)
        );
        trace.push(format!(
            "{formulation}: needs no stable inverse; the model only has to be stable"
        ));
        Inverse {
            method: Method::Optimal,
            formulation,
            responses: inv.responses().to_vec(),
            drives: inv.drives().to_vec(),
            realisation: Realisation::Optimal(std::sync::Arc::new(inv)),
            ss: None,
            poles: Vec::new(),
            trace,
        }
    }

    /// This optimal inverse with fixed response weights (see `OptimalInverse::with_weights`);
    /// an error for any other method.
    pub fn with_optimal_weights(&self, weights: Vec<f64>) -> Result<Inverse, InvertError> {
        let Realisation::Optimal(o) = &self.realisation else {
            return Err(InvertError::Invalid(format!(
                "response weights belong to the optimal inverse, not the {}",
                self.method.name()
            )));
        };
        let fixed = o.with_weights(weights)?;
        let mut trace = self.trace.clone();
        trace.push(format!(
            "response weights fixed at {:?}",
            fixed.options.weights
        ));
        Ok(Inverse {
            realisation: Realisation::Optimal(std::sync::Arc::new(fixed)),
            trace,
            ..self.clone()
        })
    }

    /// The frequency-domain inverse of `inv` (no poles: it is applied by transforms).
    pub fn from_frf(inv: FrfInverse, mut trace: Vec<String>) -> Inverse {
        let f = &inv.frf;
        let o = &inv.options;
        let mode = match o.mode {
            DriveMode::Frames => "frames of nfft, 50 % overlap-add".to_string(),
            DriveMode::Whole { taper } => format!("whole record, {taper} s tapers"),
        };
        let cut = if o.rcond > 0.0 {
            format!(", SVD truncation below {} σ_max", o.rcond)
        } else {
            String::new()
        };
        let reg = match o.regularisation {
            crate::fdomain::Regularisation::Wiener => format!("Wiener λ per line{cut}"),
            crate::fdomain::Regularisation::Given if o.lambda > 0.0 => {
                format!("Tikhonov λ = {} σ_max{cut}", o.lambda)
            }
            crate::fdomain::Regularisation::Given => {
                format!("SVD truncation below {} σ_max", o.rcond)
            }
        };
        let formulation = if f.has_spectra() {
            format!(
                "FRF inverse ({}, nfft {}, Δf {} Hz, {}; {reg}; {mode})",
                f.estimator.name().to_uppercase(),
                f.nfft,
                f.df(),
                crate::human::count(f.segments, "segment", "segments")
            )
        } else {
            format!(
                "FRF inverse (FRF read from a file, nfft {}, Δf {} Hz; {reg}; {mode})",
                f.nfft,
                f.df()
            )
        };
        let used = inv.used.iter().filter(|u| **u).count();
        let worst = inv
            .condition
            .iter()
            .zip(&inv.used)
            .filter(|(_, u)| **u)
            .map(|(c, _)| *c)
            .fold(0.0f64, f64::max);
        trace.push(format!(
            "{formulation}: {used} of {} lines used, largest condition number {}",
            f.lines(),
            crate::human::sig3(worst)
        ));
        Inverse {
            method: Method::Frf,
            formulation,
            responses: f.outputs.clone(),
            drives: f.inputs.clone(),
            realisation: Realisation::Frf(std::sync::Arc::new(inv)),
            ss: None,
            poles: Vec::new(),
            trace,
        }
    }

    /// How it was obtained.
    pub fn method(&self) -> Method {
        self.method
    }
    /// The formulation, with its equation numbers.
    pub fn formulation(&self) -> &str {
        &self.formulation
    }
    /// What was tried and why this was chosen.
    pub fn trace(&self) -> &[String] {
        &self.trace
    }
    /// The inverse's poles, by decreasing modulus.
    pub fn poles(&self) -> &[Cplx] {
        &self.poles
    }
    /// True when every pole lies strictly inside the unit circle.
    pub fn is_stable(&self) -> bool {
        spectral_radius(&self.poles) < 1.0
    }
    /// The inverse in state-space form (none for the FRF inverse).
    pub fn state_space(&self) -> Option<&StateSpace> {
        self.ss.as_ref()
    }
    /// The realisation `apply` simulates.
    pub fn realisation(&self) -> &Realisation {
        &self.realisation
    }
    /// Names of the responses the inverse reads.
    pub fn responses(&self) -> &[String] {
        &self.responses
    }
    /// Names of the drives it produces.
    pub fn drives(&self) -> &[String] {
        &self.drives
    }

    /// The drives for the `desired` responses (the linear solution, sec. 6.4.1), aligned in time
    /// with them: a forward inverse's advance and a reversed inverse's reversal are undone. With
    /// `zero_response` — the rig's response to a zero drive, recorded with the identification
    /// data — its per-channel mean (the rig's initial condition) is subtracted from the desired
    /// responses first. A forward inverse reading m samples ahead cannot know the last m drive
    /// samples from inside the record and treats the responses beyond it as zero; a reversed
    /// inverse likewise treats them as zero before the start. Fade the desired responses in
    /// and out (excite fades, `sig.fade`) to make both edges exact.
    pub fn apply(
        &self,
        desired: &Signals,
        zero_response: Option<&Signals>,
    ) -> Result<Signals, InvertError> {
        self.apply_from(desired, zero_response, &InitialState::Zero)
    }

    /// `apply` from the initial state `x0` (see `InitialState`): from rest for drives (the
    /// default: the rig starts at rest), from the data for load reconstruction from a measured
    /// record, or from a given state (state-space realisations only).
    pub fn apply_from(
        &self,
        desired: &Signals,
        zero_response: Option<&Signals>,
        x0: &InitialState,
    ) -> Result<Signals, InvertError> {
        self.check_desired(desired)?;
        let input = match zero_response {
            None => desired.clone(),
            Some(z) => Self::about_zero(desired, z)?,
        };
        match x0 {
            InitialState::Zero => self.drives_of(input),
            InitialState::Data => x0.run(&input, &self.poles, |s| self.drives_of(s)),
            // a given or estimated state is a state of the inverse's state-space form
            // (`inv.model()`; the difference equations it came from give the same drives)
            InitialState::Given(_) | InitialState::Estimate(_) => match &self.ss {
                Some(ss) => {
                    let x = x0.state_for(ss, &input)?;
                    Ok(ss.simulate_from(&input, x.as_deref())?)
                }
                None => Err(InvertError::Invalid(format!(
                    "a given or estimated x0 is a state of the inverse's state-space model, and \
                     this inverse ({}) has none — use x0: \"data\" or \"zero\"",
                    self.formulation
                ))),
            },
        }
    }

    /// `apply` without a zero-drive response, of desired responses it takes by value: an
    /// optimal inverse's circulant solve then works in their own buffer when nothing else
    /// shares it (`OptimalInverse::drives_owned`) — the linear solution of a lab-size record in
    /// two records instead of four. Take the zero-drive response's mean off first with
    /// `about_zero`.
    pub fn apply_owned(&self, desired: Signals) -> Result<Signals, InvertError> {
        self.check_desired(&desired)?;
        self.drives_of(desired)
    }

    /// The desired responses less the per-channel mean of the zero-drive response `zero` (the
    /// rig's initial condition): what `apply` inverts when it is given one.
    pub fn about_zero(desired: &Signals, zero: &Signals) -> Result<Signals, InvertError> {
        if zero.channels() != desired.channels() {
            return Err(InvertError::Invalid(format!(
                "the zero-drive response has {} channels but the desired responses have {}",
                zero.channels(),
                desired.channels()
            )));
        }
        let offsets: Vec<f64> = zero.mean().iter().map(|m| -m).collect();
        desired.offset_channels(&offsets).map_err(InvertError::from)
    }

    /// A stable inverse, and desired responses with its channel count.
    fn check_desired(&self, desired: &Signals) -> Result<(), InvertError> {
        if !self.is_stable() {
            return Err(InvertError::Unstable {
                formulation: self.formulation.clone(),
                largest_pole: spectral_radius(&self.poles),
            });
        }
        let want = self.responses();
        if desired.channels() != want.len() {
            return Err(InvertError::Invalid(format!(
                "the inverse reads {} response{} ({}) but the desired signals have {} channels; \
                 select the responses the model was identified on, in its order",
                want.len(),
                if want.len() == 1 { "" } else { "s" },
                want.join(", "),
                desired.channels()
            )));
        }
        Ok(())
    }

    fn drives_of(&self, input: Signals) -> Result<Signals, InvertError> {
        let drives = match &self.realisation {
            Realisation::Arx(a) => a.simulate(&input, None)?,
            Realisation::StateSpace(s) => s.simulate(&input)?,
            Realisation::Servo(s) => s.drives(&input)?.0,
            Realisation::Frf(f) => f.drives(&input)?,
            Realisation::Optimal(o) => o.drives_owned(input)?.0,
        };
        Ok(drives)
    }
}

fn reversed_from_ss(
    ss: &StateSpace,
    form: ReversedForm,
    trace: &mut Vec<String>,
) -> Result<(StateSpace, String), InvertError> {
    match form {
        ReversedForm::Independent => Ok((
            ss::reversed_independent(ss)?,
            "reversed inverse, relative-order independent (eq. 5.49–5.50)".into(),
        )),
        ReversedForm::Dependent => {
            let (inv, m) = ss::reversed_dependent(ss)?;
            Ok((
                inv,
                format!("reversed inverse, relative-order dependent (eq. 5.38–5.41), m = {m}"),
            ))
        }
        ReversedForm::Auto | ReversedForm::Arx => {
            match ss::reversed_independent(ss) {
                Ok(inv) => {
                    return Ok((
                        inv,
                        "reversed inverse, relative-order independent (eq. 5.49–5.50)".into(),
                    ))
                }
                Err(e) => trace.push(e.to_string()),
            }
            let (inv, m) = ss::reversed_dependent(ss)?;
            Ok((
                inv,
                format!("reversed inverse, relative-order dependent (eq. 5.38–5.41), m = {m}"),
            ))
        }
    }
}

/// The forward inverse of a normal model.
pub fn forward(src: Source<'_>, level: Level) -> Result<Inverse, InvertError> {
    forward_traced(src, level, Vec::new())
}

fn forward_traced(
    src: Source<'_>,
    level: Level,
    mut trace: Vec<String>,
) -> Result<Inverse, InvertError> {
    match (level, src) {
        (Level::Arx, Source::Arx(a)) => {
            let inv = arx::forward_inverse(a)?;
            let (ss, app) = inv.to_state_space()?;
            trace.push(format!(
                "inverted the difference equations (sec. 5.4.1), combined by {}",
                app.describe()
            ));
            Inverse::new(
                Method::ForwardInverse,
                "ARX forward inverse (sec. 5.4.1)".into(),
                Realisation::Arx(inv),
                ss,
                trace,
            )
        }
        (Level::Arx, Source::StateSpace(_)) => Err(InvertError::Invalid(
            "the ARX-level forward inverse needs identified difference equations, not a \
             state-space model"
                .into(),
        )),
        (Level::StateSpace, _) => {
            let (ss, line) = src.state_space()?;
            trace.extend(line);
            let (inv, m) = ss::forward(&ss)?;
            Inverse::new(
                Method::ForwardInverse,
                format!("forward inverse (eq. 5.22–5.23), relative order m = {m}"),
                Realisation::StateSpace(inv.clone()),
                inv,
                trace,
            )
        }
    }
}

/// The ARX-level reversed inverse (sec. 5.4.2).
fn arx_level(a: &ArxSet, mut trace: Vec<String>) -> Result<Inverse, InvertError> {
    let inv = arx::reversed_inverse(a)?;
    let (ss, app) = inv.to_state_space()?;
    trace.push(format!(
        "inverted the difference equations (sec. 5.4.2), combined by {}",
        app.describe()
    ));
    Inverse::new(
        Method::ReversedInverse,
        "ARX reversed inverse (sec. 5.4.2)".into(),
        Realisation::Arx(inv),
        ss,
        trace,
    )
}

/// The reversed inverse of a normal model.
pub fn reversed(src: Source<'_>, form: ReversedForm) -> Result<Inverse, InvertError> {
    reversed_traced(src, form, Vec::new())
}

fn reversed_traced(
    src: Source<'_>,
    form: ReversedForm,
    mut trace: Vec<String>,
) -> Result<Inverse, InvertError> {
    if src.kind() != Kind::Normal {
        return Err(InvertError::Invalid(format!(
            "reversed inverse: the model is already a {} model; use invert::direct",
            src.kind().name().replace('_', " ")
        )));
    }
    if form == ReversedForm::Arx {
        return match src {
            Source::Arx(a) => arx_level(a, trace),
            Source::StateSpace(_) => Err(InvertError::Invalid(
                "the ARX-level reversed inverse needs identified difference equations, not a \
                 state-space model"
                    .into(),
            )),
        };
    }
    let (ss, line) = src.state_space()?;
    trace.extend(line);
    reversed_with(src, &ss, form, trace)
}

/// The reversed inverse of `src`, whose state-space form `ss` is already at hand.
fn reversed_with(
    src: Source<'_>,
    ss: &StateSpace,
    form: ReversedForm,
    mut trace: Vec<String>,
) -> Result<Inverse, InvertError> {
    let ss = ss.clone();
    if form == ReversedForm::Auto {
        if let Source::Arx(a) = src {
            // Φ singular (pure delays): the ARX-level conversion still works
            match ss::reversed_independent(&ss) {
                Ok(inv) => {
                    return Inverse::new(
                        Method::ReversedInverse,
                        "reversed inverse, relative-order independent (eq. 5.49–5.50)".into(),
                        Realisation::StateSpace(inv.clone()),
                        inv,
                        trace,
                    )
                }
                Err(e) => {
                    trace.push(e.to_string());
                    return arx_level(a, trace);
                }
            }
        }
    }
    let (inv, formulation) = reversed_from_ss(&ss, form, &mut trace)?;
    Inverse::new(
        Method::ReversedInverse,
        formulation,
        Realisation::StateSpace(inv.clone()),
        inv,
        trace,
    )
}

/// A directly identified inverse (sec. 5.7), used as it is.
pub fn direct(src: Source<'_>) -> Result<Inverse, InvertError> {
    direct_traced(src, Vec::new())
}

fn direct_traced(src: Source<'_>, mut trace: Vec<String>) -> Result<Inverse, InvertError> {
    let kind = src.kind();
    if !kind.is_inverse() {
        return Err(InvertError::Invalid(
            "invert::direct needs a model identified as an inverse (ident::arx with kind \
             \"reversed_inverse\" or \"forward_inverse\"); this one is normal — use \
             invert::forward, invert::reversed or invert::auto"
                .into(),
        ));
    }
    let (ss, line) = src.state_space()?;
    trace.extend(line);
    let realisation = match src {
        Source::Arx(a) => Realisation::Arx(a.clone()),
        Source::StateSpace(s) => Realisation::StateSpace(s.clone()),
    };
    let formulation = format!(
        "directly identified {} (sec. {})",
        kind.name().replace('_', " "),
        if kind.is_reversed() { "5.7.2" } else { "5.7.1" }
    );
    Inverse::new(Method::Direct, formulation, realisation, ss, trace)
}

/// What `auto` does when no classical inverse is stable (fig. 6.4's last box, widened).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Fallback {
    /// Build both the LQ servo route (App. D) and the optimal inverse, apply each to a test
    /// record against the model, and keep the one with the smaller largest η (default).
    #[default]
    Measure,
    /// The LQ servo-controller only, as in the thesis.
    Lq,
    /// The optimal inverse only.
    Optimal,
}

impl Fallback {
    /// The script name.
    pub fn name(self) -> &'static str {
        match self {
            Fallback::Measure => "measure",
            Fallback::Lq => "lq",
            Fallback::Optimal => "optimal",
        }
    }
}

/// Options of `auto_with`.
#[derive(Debug, Clone, Default)]
pub struct AutoOptions {
    /// What to do when no classical inverse is stable.
    pub fallback: Fallback,
    /// The desired responses: the record the fallbacks are measured on (and the LQ loop delays
    /// estimated on); a test record the model generates from seeded flat random drives when
    /// `None`.
    pub reference: Option<Signals>,
}

/// The selection of fig. 5.2 / 6.4 over `candidates`, in the order given: an inverse-kind model
/// is used directly if stable; a normal one is combined into state space and inverted — to a
/// forward inverse if its transmission zeros lie inside the unit circle, otherwise (or if that is
/// unstable) to a reversed inverse. The first stable inverse wins; its trace tells what was tried.
/// When none is stable, see `auto_with`'s default fallback: the LQ servo-controller and the
/// optimal inverse around the last normal candidate, measured against each other.
pub fn auto(candidates: &[Source<'_>]) -> Result<Inverse, InvertError> {
    auto_with(candidates, &AutoOptions::default())
}

/// `auto` with options. When no candidate has a stable inverse, the fallback works on the last
/// normal candidate: the thesis' LQ servo-controller (App. D, default options), the optimal
/// inverse (`optimal`, default options), or — by default — both, each applied to the reference
/// (or a model-generated test record) and its drive simulated through the model; the smaller
/// largest η (eq. 6.11) wins and the trace gives both measurements. If neither can be built the
/// error carries the whole trace.
pub fn auto_with(candidates: &[Source<'_>], o: &AutoOptions) -> Result<Inverse, InvertError> {
    if candidates.is_empty() {
        return Err(InvertError::Invalid(
            "invert::auto needs at least one model".into(),
        ));
    }
    let mut trace: Vec<String> = Vec::new();
    // the state-space form of the last normal candidate: what the fallback works on
    let mut last_normal: Option<(StateSpace, Option<&ArxSet>)> = None;
    for (idx, src) in candidates.iter().enumerate() {
        trace.push(format!("candidate {}: {}", idx + 1, src.describe()));
        if src.kind().is_inverse() {
            match direct_traced(*src, std::mem::take(&mut trace)) {
                Ok(inv) if inv.is_stable() => return Ok(choose(inv)),
                Ok(inv) => trace = inv.trace,
                Err(e) => {
                    return Err(e);
                }
            }
            continue;
        }
        // normal: to state space, then the zeros decide whether the forward inverse is tried
        let (ss, line) = src.state_space()?;
        trace.extend(line);
        let square = ss.inputs() == ss.outputs();
        let try_forward = if square {
            match ss.zeros() {
                Ok(z) => {
                    let r = spectral_radius(&z);
                    trace.push(format!(
                        "transmission zeros {} (largest |z| = {}): {}",
                        format_poles(&z),
                        fmt4(r),
                        if r < 1.0 {
                            "inside the unit circle, the forward inverse is stable"
                        } else {
                            "outside the unit circle, so the forward inverse would be unstable"
                        }
                    ));
                    r < 1.0
                }
                Err(e) => {
                    trace.push(format!("transmission zeros: {e}"));
                    true
                }
            }
        } else {
            trace.push(format!(
                "{} responses, {} drives: the least-squares forward inverse is tried and its \
                 poles decide",
                ss.outputs(),
                ss.inputs()
            ));
            true
        };
        let ss_src = Source::StateSpace(&ss);
        if try_forward {
            match forward_traced(ss_src, Level::StateSpace, std::mem::take(&mut trace)) {
                Ok(inv) if inv.is_stable() => return Ok(choose(inv)),
                Ok(inv) => trace = inv.trace,
                Err(e) => trace.push(e.to_string()),
            }
        }
        let rev = reversed_with(*src, &ss, ReversedForm::Auto, std::mem::take(&mut trace));
        match rev {
            Ok(inv) if inv.is_stable() => return Ok(choose(inv)),
            Ok(inv) => trace = inv.trace,
            Err(e) => trace.push(e.to_string()),
        }
        let set = match src {
            Source::Arx(a) => Some(*a),
            Source::StateSpace(_) => None,
        };
        last_normal = Some((ss, set));
    }
    let Some((ss, set)) = last_normal else {
        return Err(InvertError::Invalid(format!(
            "no stable inverse, and no normal model to fall back on (the LQ servo-controller \
             and the optimal inverse need one):\n  {}",
            trace.join("\n  ")
        )));
    };
    fallback(&ss, set, o, trace)
}

/// Fig. 6.4's last resort, around the normal model `ss` (the last normal candidate; `set`, its
/// difference equations when it was given as such, for the optimal inverse's products).
fn fallback(
    ss: &StateSpace,
    set: Option<&ArxSet>,
    o: &AutoOptions,
    mut trace: Vec<String>,
) -> Result<Inverse, InvertError> {
    trace.push(format!(
        "no stable inverse: both the forward and the reversed inverse are unstable; fallback \
         \"{}\"",
        o.fallback.name()
    ));
    let lq = if o.fallback == Fallback::Optimal {
        None
    } else {
        let lo = lq::LqOptions {
            reference: o.reference.clone(),
            ..Default::default()
        };
        match lq::lq_traced(Source::StateSpace(ss), &lo, Vec::new()) {
            Ok(inv) => Some(inv),
            Err(e) => {
                trace.push(format!(
                    "the LQ servo-controller could not be designed: {e}"
                ));
                None
            }
        }
    };
    if let Some(r) = &o.reference {
        if r.channels() != ss.outputs() || (r.fs() - ss.fs()).abs() > 1e-9 * ss.fs() {
            return Err(InvertError::Invalid(format!(
                "the reference has {} channels at {} Hz but the model has {} responses at {} Hz; \
                 give the desired responses the model was identified for",
                r.channels(),
                r.fs(),
                ss.outputs(),
                ss.fs()
            )));
        }
    }
    let opt = if o.fallback == Fallback::Lq {
        None
    } else {
        let d = optimal::OptimalOptions::default();
        let made = match set {
            Some(a) => optimal::OptimalInverse::from_arx(a, &d),
            None => optimal::OptimalInverse::new(ss, &d),
        };
        match made {
            Ok(inv) => Some(Inverse::from_optimal(inv, Vec::new())),
            Err(e) => {
                trace.push(format!("the optimal inverse could not be built: {e}"));
                None
            }
        }
    };
    let with_trace = |inv: Inverse, mut head: Vec<String>| -> Inverse {
        head.extend(inv.trace.iter().cloned());
        choose(Inverse { trace: head, ..inv })
    };
    match (lq, opt) {
        (Some(l), Some(p)) => {
            let (test, what) = match &o.reference {
                Some(r) => (
                    r.clone(),
                    "the reference (the desired responses)".to_string(),
                ),
                None => test_record(ss)?,
            };
            let ml = measure(ss, &l, &test);
            let mp = measure(ss, &p, &test);
            let show = |name: &str, m: &Result<(Vec<f64>, Vec<f64>), InvertError>| match m {
                Ok((e, r)) => format!(
                    "{name} η {} %, drive RMS {}",
                    list(e, fmt_sig),
                    list(r, fmt_sig)
                ),
                Err(e) => format!("{name} failed: {e}"),
            };
            trace.push(format!(
                "measured on {what}, {} samples, the drives simulated through the model: {}; {}",
                test.len(),
                show("LQ servo", &ml),
                show("optimal", &mp)
            ));
            let worst = |m: &Result<(Vec<f64>, Vec<f64>), InvertError>| match m {
                Ok((e, _)) => e.iter().fold(0.0f64, |a, b| a.max(*b)),
                Err(_) => f64::INFINITY,
            };
            let (wl, wp) = (worst(&ml), worst(&mp));
            if wp <= wl {
                trace.push(format!(
                    "the optimal drive's largest η is {} % against {} % for the LQ servo: the \
                     optimisation sees the whole record at once and anticipates, where the \
                     servo can only react through its loop delay",
                    fmt_sig(wp),
                    fmt_sig(wl)
                ));
                Ok(with_trace(p, trace))
            } else {
                trace.push(format!(
                    "the LQ servo's largest η is {} % against {} % for the optimal drive (whose \
                     regularisation λ costs more here than the servo's delay): the servo is kept",
                    fmt_sig(wl),
                    fmt_sig(wp)
                ));
                Ok(with_trace(l, trace))
            }
        }
        (Some(l), None) => Ok(with_trace(l, trace)),
        (None, Some(p)) => Ok(with_trace(p, trace)),
        (None, None) => Err(InvertError::Invalid(format!(
            "no stable inverse, and no fallback could be built:\n  {}",
            trace.join("\n  ")
        ))),
    }
}

/// 4096 samples of seeded flat random drives (0.5–25 % of fs, unit RMS, faded) through the
/// model: the test record the fallbacks are measured on when no reference is given.
fn test_record(ss: &StateSpace) -> Result<(Signals, String), InvertError> {
    let fs = ss.fs();
    let n = 4096.0;
    let spec = crate::excite::RandomSpec::flat(
        ss.inputs(),
        fs,
        n / fs,
        (0.005 * fs, 0.25 * fs),
        1.0,
        1,
        0.05 * n / fs,
    );
    let u = crate::excite::random(&spec).map_err(InvertError::from)?;
    let y = ss.simulate(&u)?;
    Ok((
        y,
        "a test record (the model's response to seeded flat random drives, 0.5–25 % of fs)"
            .to_string(),
    ))
}

/// η per channel (eq. 6.11) of the model's response to `inv`'s drives for `test`, against `test`,
/// and the drives' RMS per channel.
fn measure(
    ss: &StateSpace,
    inv: &Inverse,
    test: &Signals,
) -> Result<(Vec<f64>, Vec<f64>), InvertError> {
    let u = inv.apply(test, None)?;
    let y = ss.simulate(&u)?;
    let etas = (0..test.channels())
        .map(|c| crate::metrics::eta(test.channel(c), y.channel(c)))
        .collect();
    Ok((etas, u.rms()))
}

fn list(v: &[f64], f: fn(f64) -> String) -> String {
    v.iter().map(|x| f(*x)).collect::<Vec<_>>().join("/")
}

/// Three significant digits, in exponent form below 0.01.
fn fmt_sig(v: f64) -> String {
    if v == 0.0 || !v.is_finite() {
        format!("{v}")
    } else if v.abs() < 0.01 {
        format!("{v:.2e}")
    } else {
        let digits = (2 - v.abs().log10().floor() as i32).max(0) as usize;
        format!("{v:.digits$}")
    }
}

fn choose(mut inv: Inverse) -> Inverse {
    let line = format!("chose the {}", inv.formulation);
    inv.trace.push(line);
    inv
}

#[cfg(test)]
pub(crate) mod tests;

//! Nonlinear servo-hydraulic virtual rigs, physically based (thesis sec. 1.4, ch. 8): what a
//! laboratory's multi-actuator rig does between the drive file and the response transducers.
//!
//! Per actuator, in displacement control:
//! - a PID loop on the actuator's own LVDT, with ΔP (load pressure) stabilisation,
//!   i = kp·e + ki·∫e − kd·ẏ − kdp·p, saturated to the rated valve current (|i| ≤ 1);
//! - a second-order servo-valve, ẍv = ωv²(i − xv) − 2ζv·ωv·ẋv, its spool limited to |xv| ≤ 1;
//! - turbulent orifice flow Q = Qn·xv·√(1 − sgn(xv)·p/ps): the flow falls with the load pressure;
//! - the oil column of finite stiffness, ṗ = 4β/Vt·(Q − A·ẏ − Cl·p);
//! - the piston, m·ÿ = A·p − c·ẏ + F_link, with its end stops (`stroke`);
//! - an optional bell crank between the piston and the specimen: the actuator turns the input
//!   arm r1 (y = r1·sin θ), the output arm r2 = ratio·r1 sits at a neutral angle θ1 to its line
//!   of action, so the specimen point moves w = r2·(sin(θ + θ1) − sin θ1) — a lever of small-signal
//!   ratio ratio·cos θ1 whose ratio changes with the angle (case study 2's 1:2 cranks, sec. 8.3.3).
//!
//! The specimen is a set of lumped masses joined to each other, to the actuators' specimen points
//! and to the reaction structure by elements: rubber mounts and bushings with progressive
//! stiffness F = k·δ·(1 + s·δ²) and amplitude-dependent damping c·(1 + a·|δ|)·δ̇, or linear
//! springs (torsion bars, load cells) where s = a = 0. Responses are linear combinations of
//! element forces (strain gauges, load cells) and node displacements (LVDTs), measured through
//! transducers with zero offsets, Gaussian noise and ADC quantisation.
//!
//! The equations are integrated by the classical fourth-order Runge–Kutta method at
//! `oversample` × fs (at least 8; the rig refuses a rate too slow for its fastest dynamics), the
//! drive (the displacement command) is held over each sample (zero-order hold, as a controller's
//! DAC), and each response passes a causal Butterworth anti-alias filter before it is sampled at
//! fs. A rig starts at rest at every play.

use super::{Rig, RigError, Transducers};
use crate::dsp::{Band, Filter};
use crate::signal::Signals;
use std::f64::consts::PI;

/// One servo-hydraulic actuator with its servo-valve and displacement loop.
#[derive(Debug, Clone, PartialEq)]
pub struct Actuator {
    /// Drive (and actuator) name.
    pub name: String,
    /// Piston area A, m².
    pub area: f64,
    /// Supply pressure ps, Pa.
    pub supply: f64,
    /// Valve flow Qn at full opening and no load, m³/s.
    pub flow: f64,
    /// Effective bulk modulus β of the oil, hoses included, Pa.
    pub bulk: f64,
    /// Total oil volume Vt of both chambers, m³.
    pub volume: f64,
    /// Moving mass m: piston, rod and crank, kg.
    pub mass: f64,
    /// Viscous seal friction c, Ns/m.
    pub friction: f64,
    /// Leakage across the piston Cl, m³/(s·Pa).
    pub leak: f64,
    /// Valve natural frequency, Hz.
    pub valve_hz: f64,
    /// Valve damping ratio ζv.
    pub valve_zeta: f64,
    /// Proportional gain kp, valve current per metre of error.
    pub kp: f64,
    /// Integral gain ki, per metre-second.
    pub ki: f64,
    /// Velocity feedback kd, per m/s.
    pub kd: f64,
    /// ΔP stabilisation kdp, per Pa of load pressure.
    pub kdp: f64,
    /// Half stroke: the piston's end stops at ±stroke, m.
    pub stroke: f64,
    /// Optional bell crank between the piston and the specimen point.
    pub crank: Option<Crank>,
}

/// A bell crank: input arm `arm` (m), output arm `ratio` × `arm`, the output arm at
/// `angle` (rad) from the perpendicular of its line of action at rest.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Crank {
    /// Input arm r1, m.
    pub arm: f64,
    /// r2 / r1.
    pub ratio: f64,
    /// Neutral angle θ1 of the output arm, rad.
    pub angle: f64,
}

impl Crank {
    /// Specimen-point displacement and dw/dy for the piston displacement `y`, or None beyond
    /// the crank's reach (|y| ≥ r1).
    fn map(&self, y: f64) -> Option<(f64, f64)> {
        let s = y / self.arm;
        if s.is_nan() || s.abs() >= 0.95 {
            return None;
        }
        let th = s.asin();
        let r2 = self.ratio * self.arm;
        let w = r2 * ((th + self.angle).sin() - self.angle.sin());
        let dw = r2 * (th + self.angle).cos() / (self.arm * th.cos());
        Some((w, dw))
    }
}

/// A point of the rig an element joins.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Node {
    /// The reaction structure (the strong floor), fixed.
    Ground,
    /// The specimen point of actuator i (after its crank).
    Actuator(usize),
    /// Specimen mass i.
    Mass(usize),
}

/// A spring–damper between two nodes: F = k·δ·(1 + s·δ²) + c·(1 + a·|δ|)·δ̇, δ = x_from − x_to;
/// F pushes `to` forward and `from` back.
#[derive(Debug, Clone, PartialEq)]
pub struct Element {
    /// Name (used in errors and documentation).
    pub name: String,
    /// One end.
    pub from: Node,
    /// The other end.
    pub to: Node,
    /// Small-deflection stiffness k, N/m.
    pub k: f64,
    /// Progressive stiffening s, 1/m² (the stiffness doubles at δ = 1/√s).
    pub stiffening: f64,
    /// Small-amplitude damping c, Ns/m.
    pub c: f64,
    /// Growth of the damping with the deflection a, 1/m.
    pub damping_growth: f64,
}

impl Element {
    fn force(&self, d: f64, v: f64) -> f64 {
        self.k * d * (1.0 + self.stiffening * d * d)
            + self.c * (1.0 + self.damping_growth * d.abs()) * v
    }
}

/// What a response transducer reads: a sum of gain × term.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Term {
    /// The force of element i, N.
    Force(usize),
    /// The displacement of a node, m.
    Displacement(Node),
}

/// A response transducer.
#[derive(Debug, Clone, PartialEq)]
pub struct Response {
    /// Channel name.
    pub name: String,
    /// Engineering unit.
    pub unit: String,
    /// The reading Σ gain·term.
    pub terms: Vec<(Term, f64)>,
    /// The transducer's zero offset, in its unit.
    pub offset: f64,
}

/// A nonlinear servo-hydraulic rig.
#[derive(Debug, Clone)]
pub struct HydraulicRig {
    /// Preset or rig name.
    pub name: String,
    /// Sampling frequency of drives and responses, Hz.
    pub fs: f64,
    /// Integration steps per sample (at least 8).
    pub oversample: usize,
    /// Metres per drive unit (1e-3: drives in mm).
    pub drive_unit: f64,
    /// The actuators, one per drive channel.
    pub actuators: Vec<Actuator>,
    /// Specimen masses, kg, with their names.
    pub masses: Vec<(String, f64)>,
    /// The elements.
    pub elements: Vec<Element>,
    /// The response transducers.
    pub responses: Vec<Response>,
    /// Anti-alias filter: Butterworth order and cut-off as a fraction of fs.
    pub anti_alias: (usize, f64),
    /// Transducer noise and quantisation.
    pub transducers: Transducers,
    plays: u64,
}

/// States per actuator: valve position, valve velocity, load pressure, piston, piston velocity,
/// error integral.
const ACT: usize = 6;

fn bad(name: &str, what: String) -> RigError {
    RigError::new(format!("{name}: {what}"))
}

impl HydraulicRig {
    /// A rig from its parts; checked by `validate`.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        name: &str,
        fs: f64,
        oversample: usize,
        drive_unit: f64,
        actuators: Vec<Actuator>,
        masses: Vec<(String, f64)>,
        elements: Vec<Element>,
        responses: Vec<Response>,
    ) -> Result<Self, RigError> {
        let rig = HydraulicRig {
            name: name.into(),
            fs,
            oversample,
            drive_unit,
            actuators,
            masses,
            elements,
            responses,
            anti_alias: (4, 0.4),
            transducers: Transducers::default(),
            plays: 0,
        };
        rig.validate()?;
        Ok(rig)
    }

    /// The same rig measured through `t` (noise and quantisation per response channel).
    pub fn with_transducers(mut self, t: Transducers) -> Result<Self, RigError> {
        t.check(self.responses.len())?;
        self.transducers = t;
        Ok(self)
    }

    /// The same rig with every nonlinear term (progressive stiffness, amplitude-dependent
    /// damping, crank angle) scaled by `factor`: 0 gives its linear part, 1 the preset.
    pub fn with_nonlinearity(mut self, factor: f64) -> Result<Self, RigError> {
        if !(factor.is_finite() && factor >= 0.0) {
            return Err(bad(
                &self.name,
                format!("nonlinearity factor {factor} must be finite and not negative"),
            ));
        }
        for e in &mut self.elements {
            e.stiffening *= factor;
            e.damping_growth *= factor;
        }
        for a in &mut self.actuators {
            if let Some(c) = &mut a.crank {
                c.angle *= factor;
            }
        }
        Ok(self)
    }

    /// The same rig with the transducer zero offsets `offsets` (one per response channel).
    pub fn with_offsets(mut self, offsets: &[f64]) -> Result<Self, RigError> {
        if offsets.len() != self.responses.len() || offsets.iter().any(|v| !v.is_finite()) {
            return Err(bad(
                &self.name,
                format!(
                    "{} offsets for {} response channels; give one finite value per channel",
                    offsets.len(),
                    self.responses.len()
                ),
            ));
        }
        for (r, o) in self.responses.iter_mut().zip(offsets) {
            r.offset = *o;
        }
        Ok(self)
    }

    /// The same rig integrated at `oversample` × fs.
    pub fn with_oversample(mut self, oversample: usize) -> Result<Self, RigError> {
        self.oversample = oversample;
        self.validate()?;
        Ok(self)
    }

    /// The rig's response channel names and units.
    pub fn response_names(&self) -> Vec<String> {
        self.responses.iter().map(|r| r.name.clone()).collect()
    }

    /// Checks every index, every physical value, and that the integration rate resolves the
    /// fastest dynamics (ω·h ≤ 0.8 for the valve, the oil column and every element).
    pub fn validate(&self) -> Result<(), RigError> {
        let name = &self.name;
        if !(self.fs.is_finite() && self.fs > 0.0) {
            return Err(bad(name, format!("fs {} Hz must be positive", self.fs)));
        }
        if self.oversample < 8 {
            return Err(bad(
                name,
                format!(
                    "oversample {} is too coarse; the rig integrates at 8 × fs or faster",
                    self.oversample
                ),
            ));
        }
        if self.actuators.is_empty() || self.responses.is_empty() {
            return Err(bad(name, "a rig needs an actuator and a response".into()));
        }
        let pos = |v: f64| v.is_finite() && v > 0.0;
        let nonneg = |v: f64| v.is_finite() && v >= 0.0;
        for a in &self.actuators {
            for (what, v) in [
                ("area", a.area),
                ("supply", a.supply),
                ("flow", a.flow),
                ("bulk", a.bulk),
                ("volume", a.volume),
                ("mass", a.mass),
                ("valve_hz", a.valve_hz),
                ("valve_zeta", a.valve_zeta),
                ("stroke", a.stroke),
            ] {
                if !pos(v) {
                    return Err(bad(
                        name,
                        format!("actuator {}: {what} {v} must be positive", a.name),
                    ));
                }
            }
            for (what, v) in [
                ("friction", a.friction),
                ("leak", a.leak),
                ("kp", a.kp),
                ("ki", a.ki),
                ("kd", a.kd),
                ("kdp", a.kdp),
            ] {
                if !nonneg(v) {
                    return Err(bad(
                        name,
                        format!(
                            "actuator {}: {what} {v} must be finite and not negative",
                            a.name
                        ),
                    ));
                }
            }
            if let Some(c) = a.crank {
                if !(pos(c.arm) && pos(c.ratio) && c.angle.is_finite() && c.angle.abs() < 1.2) {
                    return Err(bad(
                        name,
                        format!("actuator {}: crank {c:?} is not physical", a.name),
                    ));
                }
            }
        }
        for (m, kg) in &self.masses {
            if !pos(*kg) {
                return Err(bad(name, format!("mass {m}: {kg} kg must be positive")));
            }
        }
        let node_ok = |n: Node| match n {
            Node::Ground => true,
            Node::Actuator(i) => i < self.actuators.len(),
            Node::Mass(i) => i < self.masses.len(),
        };
        for e in &self.elements {
            if !node_ok(e.from) || !node_ok(e.to) || e.from == e.to {
                return Err(bad(
                    name,
                    format!("element {} joins {:?} and {:?}", e.name, e.from, e.to),
                ));
            }
            if !(nonneg(e.k) && nonneg(e.stiffening) && nonneg(e.c) && nonneg(e.damping_growth)) {
                return Err(bad(
                    name,
                    format!("element {}: negative or non-finite value", e.name),
                ));
            }
        }
        for r in &self.responses {
            for (t, g) in &r.terms {
                let ok = match t {
                    Term::Force(i) => *i < self.elements.len(),
                    Term::Displacement(n) => node_ok(*n),
                };
                if !ok || !g.is_finite() {
                    return Err(bad(name, format!("response {} reads {t:?} × {g}", r.name)));
                }
            }
        }
        let (order, cut) = self.anti_alias;
        if !((1..=12).contains(&order) && cut > 0.0 && cut < 0.5) {
            return Err(bad(
                name,
                format!("anti-alias filter {order} poles at {cut} fs"),
            ));
        }
        // the fastest dynamics the integration must resolve
        let h = 1.0 / (self.fs * self.oversample as f64);
        let mut fastest: (f64, String) = (0.0, String::new());
        let mut note = |w: f64, what: String| {
            if w > fastest.0 {
                fastest = (w, what);
            }
        };
        for a in &self.actuators {
            note(2.0 * PI * a.valve_hz, format!("the valve of {}", a.name));
            let wh = (4.0 * a.bulk * a.area * a.area / (a.volume * a.mass)).sqrt();
            note(wh, format!("the oil column of {}", a.name));
        }
        let mass_of = |n: Node| match n {
            Node::Ground => f64::INFINITY,
            Node::Actuator(i) => {
                let a = &self.actuators[i];
                let r = a.crank.map_or(1.0, |c| c.ratio);
                a.mass / (r * r)
            }
            Node::Mass(i) => self.masses[i].1,
        };
        for e in &self.elements {
            let m = mass_of(e.from).min(mass_of(e.to));
            note((e.k / m).sqrt(), format!("element {}", e.name));
            note(e.c / m, format!("the damping of element {}", e.name));
        }
        if fastest.0 * h > 0.8 {
            let need = (fastest.0 / (0.8 * self.fs)).ceil() as usize;
            return Err(bad(
                name,
                format!(
                    "{} ({:.0} rad/s) is too fast for {} steps per sample; use oversample ≥ {need}",
                    fastest.1, fastest.0, self.oversample
                ),
            ));
        }
        Ok(())
    }

    fn states(&self) -> usize {
        ACT * self.actuators.len() + 2 * self.masses.len()
    }

    /// Node displacement and velocity.
    fn node(&self, s: &[f64], link: &[(f64, f64)], n: Node) -> (f64, f64) {
        match n {
            Node::Ground => (0.0, 0.0),
            Node::Actuator(i) => {
                let (w, dw) = link[i];
                (w, dw * s[ACT * i + 4])
            }
            Node::Mass(i) => {
                let b = ACT * self.actuators.len() + 2 * i;
                (s[b], s[b + 1])
            }
        }
    }

    /// The crank map of every actuator at state `s`, or the actuator that hit its end stop.
    fn links(&self, s: &[f64], link: &mut [(f64, f64)]) -> Result<(), usize> {
        for (i, a) in self.actuators.iter().enumerate() {
            let y = s[ACT * i + 3];
            if y.is_nan() || y.abs() > a.stroke {
                return Err(i);
            }
            link[i] = match a.crank {
                None => (y, 1.0),
                Some(c) => c.map(y).ok_or(i)?,
            };
        }
        Ok(())
    }

    /// ds/dt at state `s` under the commands `cmd` (m); `w` holds the work buffers.
    fn derivative(
        &self,
        s: &[f64],
        cmd: &[f64],
        w: &mut Work,
        out: &mut [f64],
    ) -> Result<(), usize> {
        self.links(s, &mut w.link)?;
        w.node_force.iter_mut().for_each(|f| *f = 0.0);
        w.mass_force.iter_mut().for_each(|f| *f = 0.0);
        for (e, f_out) in self.elements.iter().zip(w.element_force.iter_mut()) {
            let (xa, va) = self.node(s, &w.link, e.from);
            let (xb, vb) = self.node(s, &w.link, e.to);
            let f = e.force(xa - xb, va - vb);
            *f_out = f;
            for (n, sign) in [(e.from, -1.0), (e.to, 1.0)] {
                match n {
                    Node::Ground => {}
                    Node::Actuator(i) => w.node_force[i] += sign * f,
                    Node::Mass(i) => w.mass_force[i] += sign * f,
                }
            }
        }
        for (i, a) in self.actuators.iter().enumerate() {
            let b = ACT * i;
            let (xv, vv, p, y, yd, eint) = (s[b], s[b + 1], s[b + 2], s[b + 3], s[b + 4], s[b + 5]);
            let e = cmd[i] - y;
            let current = (a.kp * e + a.ki * eint - a.kd * yd - a.kdp * p).clamp(-1.0, 1.0);
            let wv = 2.0 * PI * a.valve_hz;
            let opening = xv.clamp(-1.0, 1.0);
            let drop = (1.0 - opening.signum() * p / a.supply).max(0.0);
            let q = a.flow * opening * drop.sqrt();
            let f_link = w.node_force[i] * w.link[i].1;
            out[b] = vv;
            out[b + 1] = wv * wv * (current - xv) - 2.0 * a.valve_zeta * wv * vv;
            out[b + 2] = 4.0 * a.bulk / a.volume * (q - a.area * yd - a.leak * p);
            out[b + 3] = yd;
            out[b + 4] = (a.area * p - a.friction * yd + f_link) / a.mass;
            out[b + 5] = e;
        }
        let base = ACT * self.actuators.len();
        for (i, (_, kg)) in self.masses.iter().enumerate() {
            out[base + 2 * i] = s[base + 2 * i + 1];
            out[base + 2 * i + 1] = w.mass_force[i] / kg;
        }
        Ok(())
    }

    fn reading(&self, s: &[f64], w: &Work, r: &Response) -> f64 {
        r.terms
            .iter()
            .map(|(t, g)| {
                g * match *t {
                    Term::Force(i) => w.element_force[i],
                    Term::Displacement(n) => self.node(s, &w.link, n).0,
                }
            })
            .sum()
    }
}

/// Work buffers of the integration.
struct Work {
    link: Vec<(f64, f64)>,
    node_force: Vec<f64>,
    mass_force: Vec<f64>,
    element_force: Vec<f64>,
}

impl Rig for HydraulicRig {
    fn input_channels(&self) -> super::Channels {
        let unit = if (self.drive_unit - 1e-3).abs() < 1e-15 {
            "mm"
        } else if self.drive_unit == 1.0 {
            "m"
        } else {
            ""
        };
        super::Channels::named(
            self.actuators.iter().map(|a| a.name.clone()).collect(),
            unit,
        )
    }
    fn output_channels(&self) -> super::Channels {
        super::Channels {
            names: self.response_names(),
            units: self.responses.iter().map(|r| r.unit.clone()).collect(),
        }
    }
    fn skip_play(&mut self) {
        self.plays += 1;
    }
    fn fork(&self, stream: u64) -> Option<super::Fork> {
        let rig = HydraulicRig {
            transducers: self.transducers.forked(stream),
            plays: 0,
            ..self.clone()
        };
        Some(Box::new(move || Box::new(rig)))
    }
    fn describe(&self) -> String {
        format!(
            "{}: nonlinear servo-hydraulic rig, {} ({}), {} ({}) at {} Hz, integrated at {} Hz",
            self.name,
            crate::human::count(self.actuators.len(), "actuator", "actuators"),
            self.actuators
                .iter()
                .map(|a| a.name.as_str())
                .collect::<Vec<_>>()
                .join(", "),
            crate::human::count(self.responses.len(), "response", "responses"),
            self.responses
                .iter()
                .map(|r| format!("{} [{}]", r.name, r.unit))
                .collect::<Vec<_>>()
                .join(", "),
            self.fs,
            self.fs * self.oversample as f64
        )
    }
    fn inputs(&self) -> usize {
        self.actuators.len()
    }
    fn outputs(&self) -> usize {
        self.responses.len()
    }
    fn fs(&self) -> f64 {
        self.fs
    }
    fn play(&mut self, drive: &Signals) -> Result<Signals, RigError> {
        // a long record takes seconds to integrate: its samples are told as the play's progress
        crate::progress::labelled("rig play (samples)", || self.integrate(drive))
    }
}

impl HydraulicRig {
    /// The play: the drive integrated at the oversampled rate, the responses filtered, decimated
    /// and measured by the transducers.
    fn integrate(&mut self, drive: &Signals) -> Result<Signals, RigError> {
        let na = self.actuators.len();
        if drive.channels() != na || (drive.fs() - self.fs).abs() > 1e-9 * self.fs {
            return Err(bad(
                &self.name,
                format!(
                    "the rig takes {na} drives at {} Hz, not {} channels at {} Hz",
                    self.fs,
                    drive.channels(),
                    drive.fs()
                ),
            ));
        }
        let k = self.oversample;
        let h = 1.0 / (self.fs * k as f64);
        let len = drive.len();
        let p = self.responses.len();
        let dim = self.states();
        let mut w = Work {
            link: vec![(0.0, 1.0); na],
            node_force: vec![0.0; na],
            mass_force: vec![0.0; self.masses.len()],
            element_force: vec![0.0; self.elements.len()],
        };
        let mut s = vec![0.0; dim];
        let mut st = [
            vec![0.0; dim],
            vec![0.0; dim],
            vec![0.0; dim],
            vec![0.0; dim],
        ];
        let mut tmp = vec![0.0; dim];
        let mut fine = vec![0.0; p * len * k];
        let mut cmd = vec![0.0; na];
        let chans: Vec<&[f64]> = drive.iter_channels().collect();
        let stop = |i: usize, t: usize| {
            bad(
                &self.name,
                format!(
                    "actuator {} reached its end stop (±{} mm) at sample {t} ({:.3} s); the \
                     drive asks more travel than the rig has — reduce it or set a peak limit",
                    self.actuators[i].name,
                    self.actuators[i].stroke * 1e3,
                    t as f64 / self.fs
                ),
            )
        };
        for t in 0..len {
            if t % 4096 == 0 {
                crate::progress::step(t, len);
            }
            for (c, ch) in cmd.iter_mut().zip(&chans) {
                *c = ch[t] * self.drive_unit;
            }
            for sub in 0..k {
                // the reading at the start of the step: sample t is taken at time t / fs
                let [k1, k2, k3, k4] = &mut st;
                self.derivative(&s, &cmd, &mut w, k1)
                    .map_err(|i| stop(i, t))?;
                let idx = t * k + sub;
                for (r, resp) in self.responses.iter().enumerate() {
                    fine[r * len * k + idx] = self.reading(&s, &w, resp);
                }
                for i in 0..dim {
                    tmp[i] = s[i] + 0.5 * h * k1[i];
                }
                self.derivative(&tmp, &cmd, &mut w, k2)
                    .map_err(|i| stop(i, t))?;
                for i in 0..dim {
                    tmp[i] = s[i] + 0.5 * h * k2[i];
                }
                self.derivative(&tmp, &cmd, &mut w, k3)
                    .map_err(|i| stop(i, t))?;
                for i in 0..dim {
                    tmp[i] = s[i] + h * k3[i];
                }
                self.derivative(&tmp, &cmd, &mut w, k4)
                    .map_err(|i| stop(i, t))?;
                for i in 0..dim {
                    s[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
                }
            }
            if s.iter().any(|v| !v.is_finite()) {
                return Err(bad(
                    &self.name,
                    format!(
                        "the simulation diverged at sample {t} ({:.3} s)",
                        t as f64 / self.fs
                    ),
                ));
            }
        }
        let (order, cut) = self.anti_alias;
        let aa = Filter::butterworth(Band::Low(cut * self.fs), order, self.fs * k as f64, false)
            .map_err(|e| bad(&self.name, e))?;
        let mut data = Vec::with_capacity(p * len);
        for (r, resp) in self.responses.iter().enumerate() {
            let ch = &mut fine[r * len * k..(r + 1) * len * k];
            aa.apply(ch);
            data.extend((0..len).map(|t| ch[t * k] + resp.offset));
        }
        let y = Signals::from_channel_major(
            self.fs,
            self.response_names(),
            self.responses.iter().map(|r| r.unit.clone()).collect(),
            data,
        )
        .map_err(|e| bad(&self.name, e.to_string()))?;
        crate::progress::step(len, len);
        self.plays += 1;
        self.transducers.measure(y, self.plays)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rig::presets::suspension3;

    #[test]
    fn the_crank_is_a_lever_whose_ratio_changes_with_the_angle() {
        let c = Crank {
            arm: 0.12,
            ratio: 2.0,
            angle: 12f64.to_radians(),
        };
        // small-signal ratio r2 cos θ1 / r1
        let (w, dw) = c.map(1e-7).unwrap();
        assert!((dw - 2.0 * c.angle.cos()).abs() < 1e-6, "{dw}");
        assert!((w / 1e-7 - dw).abs() < 1e-5);
        // dw/dy is the derivative of w(y)
        for y in [-0.05, -0.01, 0.02, 0.06] {
            let (w1, _) = c.map(y - 1e-7).unwrap();
            let (w2, _) = c.map(y + 1e-7).unwrap();
            let (_, dw) = c.map(y).unwrap();
            assert!(((w2 - w1) / 2e-7 - dw).abs() < 1e-6, "{y}");
        }
        // up and down strokes are not symmetric: the angle nonlinearity
        let (up, _) = c.map(0.03).unwrap();
        let (down, _) = c.map(-0.03).unwrap();
        assert!((up + down).abs() > 1e-4 * up.abs(), "{up} {down}");
        assert!(c.map(0.12).is_none());
    }

    #[test]
    fn a_too_coarse_integration_and_bad_indices_are_refused() {
        let e = suspension3()
            .unwrap()
            .with_oversample(8)
            .unwrap_err()
            .message;
        assert!(e.contains("use oversample ≥"), "{e}");
        let mut r = suspension3().unwrap();
        r.elements[0].to = Node::Mass(9);
        assert!(r.validate().unwrap_err().message.contains("bushing_left"));
        let mut r = suspension3().unwrap();
        r.actuators[1].area = 0.0;
        let e = r.validate().unwrap_err().message;
        assert!(e.contains("wishbone_right") && e.contains("area"), "{e}");
        let e = suspension3()
            .unwrap()
            .with_offsets(&[1.0])
            .unwrap_err()
            .message;
        assert!(e.contains("one finite value per channel"), "{e}");
    }

    #[test]
    fn end_stops_offsets_and_transducers() {
        // a 100 mm command on a soft specimen drives the gearbox actuator (±50 mm) to its stop;
        // on the real specimen the actuator stalls first (its force is A·ps at most)
        let mut soft = suspension3().unwrap();
        for e in &mut soft.elements {
            e.k *= 0.01;
            e.stiffening = 0.0;
        }
        let mut cmd = vec![vec![0.0; 128]; 3];
        cmd[2] = vec![100.0; 128];
        let big = Signals::from_channels(64.0, cmd, None).unwrap();
        let e = soft.play(&big).unwrap_err().message;
        assert!(e.contains("gearbox reached its end stop (±50 mm)"), "{e}");
        let y = suspension3().unwrap().play(&big).unwrap();
        let peak = y.max_abs()[2];
        assert!(peak < 25.0 * 1.05 && peak > 10.0, "{peak} kN");
        // a zero drive reads the offsets; noise is reproducible from the seed and fresh per play
        let base = suspension3()
            .unwrap()
            .with_offsets(&[5.0, -3.0, 0.2])
            .unwrap();
        let zero = Signals::zeros(64.0, 3, 128).unwrap();
        let y = base.clone().play(&zero).unwrap();
        assert!(y.channel(1).iter().all(|v| (*v + 3.0).abs() < 1e-12));
        let t = Transducers {
            noise: vec![0.5],
            quantisation: vec![0.01],
            seed: 7,
        };
        let mut a = base.clone().with_transducers(t.clone()).unwrap();
        let mut b = base.with_transducers(t).unwrap();
        let (a1, b1) = (a.play(&zero).unwrap(), b.play(&zero).unwrap());
        assert_eq!(a1.channel(0), b1.channel(0));
        let a2 = a.play(&zero).unwrap();
        assert_ne!(a1.channel(0), a2.channel(0));
        let rms = (a1.channel(0).iter().map(|v| (v - 5.0).powi(2)).sum::<f64>() / 128.0).sqrt();
        assert!(rms > 0.35 && rms < 0.65, "{rms}");
        assert!(a1
            .channel(2)
            .iter()
            .all(|v| ((v / 0.01).round() * 0.01 - v).abs() < 1e-9));
    }
}

//! An ageing specimen (thesis sec. 10.2, "Adaptive control for fatigue testing"): a virtual
//! m-c-k rig whose stiffness falls as fatigue damage accumulates, so that the same drive gives
//! responses that drift over a durability test.
//!
//! The rule: after every play, the pseudo-damage D of the measured response channel `channel`
//! (rainflow ranges, Basquin exponent `b`: Σ nᵢ Sᵢᵇ) is added up; the stiffness matrix is
//! K(D) = (1 − `loss` · min(D / `life`, 1)) · K₀ — a specimen that has lost `loss` of its
//! stiffness once it has taken `life` of pseudo-damage (crack growth softens a structure roughly
//! in proportion to the damage taken, until it is replaced) — and the rig is discretised again.
//! A resumed run replays its recorded responses through the same rule, so the specimen ages as
//! in the uninterrupted run.

use super::{mck, Channels, Quantity, Rig, RigError, Transducers};
use crate::linalg::Mat;
use crate::metrics::fatigue;
use crate::model::StateSpace;
use crate::signal::Signals;

/// How a specimen ages.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ageing {
    /// The share of the stiffness lost at the end of life (0 … 0.9).
    pub loss: f64,
    /// The pseudo-damage of `channel` at which `loss` is reached.
    pub life: f64,
    /// The Basquin exponent of the pseudo-damage.
    pub b: f64,
    /// The response channel whose damage ages the specimen.
    pub channel: usize,
}

/// The structure of an m-c-k rig: what is discretised again as the stiffness falls.
#[derive(Debug, Clone)]
pub struct Structure {
    /// Mass matrix.
    pub m: Mat,
    /// Damping matrix.
    pub c: Mat,
    /// Stiffness matrix of the new specimen, K₀.
    pub k: Mat,
    /// The forced degrees of freedom.
    pub forced: Vec<usize>,
    /// What is measured.
    pub quantity: Quantity,
    /// The measured quantity's scale.
    pub scale: f64,
    /// Sampling frequency, Hz.
    pub fs: f64,
}

/// A virtual m-c-k rig whose specimen ages (module header).
#[derive(Debug, Clone)]
pub struct AgeingRig {
    structure: Structure,
    ageing: Ageing,
    transducers: Transducers,
    model: StateSpace,
    /// Pseudo-damage taken so far.
    damage: f64,
    /// The stiffness now, as a share of K₀.
    stiffness: f64,
    plays: u64,
}

impl AgeingRig {
    /// A new specimen on the structure, measured through `t`.
    pub fn new(structure: Structure, ageing: Ageing, t: Transducers) -> Result<Self, RigError> {
        if !(ageing.loss >= 0.0 && ageing.loss <= 0.9) {
            return Err(RigError::new(format!(
                "ageing loss {} must lie in 0 … 0.9 (the share of the stiffness lost at the end \
                 of life)",
                ageing.loss
            )));
        }
        if !(ageing.life.is_finite() && ageing.life > 0.0) {
            return Err(RigError::new(format!(
                "ageing life {} must be a positive pseudo-damage (e.g. 50 × metrics::damage of \
                 an event: the stiffness is lost over 50 plays of it)",
                ageing.life
            )));
        }
        if !(ageing.b.is_finite() && ageing.b > 0.0) {
            return Err(RigError::new(format!(
                "ageing b {} must be a positive Basquin exponent",
                ageing.b
            )));
        }
        let model = Self::discretise(&structure, 1.0)?;
        if ageing.channel >= model.outputs() {
            return Err(RigError::new(format!(
                "ageing channel {} does not exist: the rig has {} response channels (0 … {})",
                ageing.channel,
                model.outputs(),
                model.outputs() - 1
            )));
        }
        t.check(model.outputs())?;
        Ok(AgeingRig {
            structure,
            ageing,
            transducers: t,
            model,
            damage: 0.0,
            stiffness: 1.0,
            plays: 0,
        })
    }

    fn discretise(s: &Structure, stiffness: f64) -> Result<StateSpace, RigError> {
        mck(
            &s.m,
            &s.c,
            &s.k.scaled(stiffness),
            &s.forced,
            s.quantity,
            s.scale,
            s.fs,
        )
    }

    /// The stiffness now, as a share of the new specimen's.
    pub fn stiffness(&self) -> f64 {
        self.stiffness
    }

    /// The pseudo-damage taken so far.
    pub fn damage(&self) -> f64 {
        self.damage
    }

    /// Adds a measured response's damage and softens the specimen by the rule.
    fn age(&mut self, response: &Signals) -> Result<(), RigError> {
        let a = self.ageing;
        let x = response.channel(a.channel);
        self.damage += fatigue::damage(&fatigue::rainflow(x), a.b);
        let s = 1.0 - a.loss * (self.damage / a.life).min(1.0);
        if (s - self.stiffness).abs() > 1e-9 {
            self.model = Self::discretise(&self.structure, s)?;
            self.stiffness = s;
        }
        Ok(())
    }
}

impl Rig for AgeingRig {
    fn describe(&self) -> String {
        format!(
            "ageing m-c-k rig: {} inputs, {} outputs at {} Hz, stiffness {:.1} % of new after \
             {} of a life of {} pseudo-damage (loss {} %, b = {}, on {})",
            self.model.inputs(),
            self.model.outputs(),
            self.model.fs(),
            100.0 * self.stiffness,
            crate::human::sig3(self.damage),
            crate::human::sig3(self.ageing.life),
            100.0 * self.ageing.loss,
            self.ageing.b,
            self.model.output_names()[self.ageing.channel]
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
        let y = crate::progress::labelled("ageing rig play", || self.model.simulate(drive))?;
        self.plays += 1;
        let y = self.transducers.measure(y, self.plays)?;
        self.age(&y)?;
        Ok(y)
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
    fn replayed(&mut self, _drive: &Signals, response: &Signals) {
        self.plays += 1;
        // a recorded response of this rig's shape ages it as the play did
        if response.channels() > self.ageing.channel {
            let _ = self.age(response);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn single(loss: f64, life: f64) -> AgeingRig {
        let one = |v: f64| Mat::from_rows(&[vec![v]]).unwrap();
        AgeingRig::new(
            Structure {
                m: one(1.0),
                c: one(4.0),
                k: one(400.0),
                forced: vec![0],
                quantity: Quantity::Displacement,
                scale: 1000.0,
                fs: 200.0,
            },
            Ageing {
                loss,
                life,
                b: 3.0,
                channel: 0,
            },
            Transducers::default(),
        )
        .unwrap()
    }

    #[test]
    fn the_specimen_softens_with_the_damage_it_takes_and_replays_age_it_alike() {
        // a slow sine force: the static displacement is F / k, so it grows as k falls
        let f: Vec<f64> = (0..2000)
            .map(|i| (2.0 * std::f64::consts::PI * 0.5 * i as f64 / 200.0).sin())
            .collect();
        let drive = Signals::from_channels(200.0, vec![f], None).unwrap();
        let mut rig = single(0.3, 1.0);
        let first = rig.play(&drive).unwrap();
        let d1 = fatigue::damage(&fatigue::rainflow(first.channel(0)), 3.0);
        assert!((rig.damage() - d1).abs() < 1e-9 * d1);
        let life = 10.0 * d1;
        // a specimen that loses 30 % over ten plays
        let mut rig = single(0.3, life);
        let mut peaks = Vec::new();
        for _ in 0..12 {
            peaks.push(rig.play(&drive).unwrap().max_abs()[0]);
        }
        // stiffness 1 − 0.3 · min(D / life, 1): at the end of life 70 %, then no further
        assert!((rig.stiffness() - 0.7).abs() < 1e-12, "{}", rig.stiffness());
        // quasi-static: the response grows about as 1 / stiffness
        let growth = peaks[11] / peaks[0];
        assert!((growth - 1.0 / 0.7).abs() < 0.05, "{growth}");
        // growing while the specimen softens (the damage per play grows with the response, so
        // the end of life comes before the tenth play), then steady
        assert!(peaks.windows(2).take(3).all(|w| w[1] > w[0]), "{peaks:?}");
        assert!(
            peaks.windows(2).all(|w| w[1] >= w[0] * (1.0 - 1e-12)),
            "{peaks:?}"
        );
        assert_eq!(peaks[10], peaks[11]);
        // a resumed run: the recorded responses replayed age a fresh specimen the same way
        let mut again = single(0.3, life);
        let mut fresh = single(0.3, life);
        for _ in 0..5 {
            let y = fresh.play(&drive).unwrap();
            again.replayed(&drive, &y);
        }
        assert_eq!(again.stiffness(), fresh.stiffness());
        assert!(AgeingRig::new(
            single(0.3, 1.0).structure,
            Ageing {
                loss: 0.95,
                life: 1.0,
                b: 3.0,
                channel: 0
            },
            Transducers::default()
        )
        .is_err());
    }
}

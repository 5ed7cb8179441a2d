//! Drives from the LQ optimal servo-controller (thesis sec. 5.8, 6.3.3, 7.5): the model is run in
//! closed loop with the servo of App. D (`invert::servo`), the reference being the desired
//! responses advanced by the loop's delay (sec. 5.8.4), and the extracted drives are corrected
//! iteratively on the model (sec. 5.8.3): the model's response error is fed through the same
//! loop and the result added to the drives.

use super::servo::{design, estimate_delays, Design, Weights};
use super::{Inverse, InvertError, Method, Realisation, Source};
use crate::excite::{random, Psd, RandomSpec};
use crate::linalg::Mat;
use crate::metrics::eta;
use crate::model::StateSpace;
use crate::signal::Signals;

/// Options of the LQ route.
#[derive(Debug, Clone)]
pub struct LqOptions {
    /// The dimensionless drive-effort weight ρ of the default R (`Weights::scaled`): smaller
    /// tracks harder with larger drives.
    pub effort: f64,
    /// Q (n × n) instead of CᵀC.
    pub q: Option<Mat>,
    /// R (m × m) instead of ρ·s·I.
    pub r: Option<Mat>,
    /// The largest loop delay tried, samples.
    pub max_delay: usize,
    /// The delays per channel, instead of estimating them.
    pub delays: Option<Vec<usize>>,
    /// Signals to estimate the delays on (the desired responses); a seeded white probe when
    /// `None`.
    pub reference: Option<Signals>,
    /// Iterative corrections on the model.
    pub corrections: usize,
    /// Stop correcting once η ≤ target (%) on every channel.
    pub target: Option<f64>,
}

/// The largest loop delay, in samples, that is searched (`max_delay`) or accepted (`delays`).
pub const MAX_DELAY: usize = 10_000;

impl Default for LqOptions {
    fn default() -> Self {
        LqOptions {
            effort: 1.0,
            q: None,
            r: None,
            max_delay: 20,
            delays: None,
            reference: None,
            corrections: 2,
            target: None,
        }
    }
}

/// A designed servo route, ready to produce drives.
#[derive(Debug, Clone)]
pub struct LqServo {
    plant: StateSpace,
    design: Design,
    delays: Vec<usize>,
    curves: Vec<Vec<f64>>,
    corrections: usize,
    target: Option<f64>,
}

impl LqServo {
    /// The design (gains, Riccati solution, closed loops).
    pub fn design(&self) -> &Design {
        &self.design
    }
    /// The loop delay per channel, samples.
    pub fn delays(&self) -> &[usize] {
        &self.delays
    }
    /// Per channel, the sum of squared errors for every delay tried (fig. 7.15).
    pub fn delay_curves(&self) -> &[Vec<f64>] {
        &self.curves
    }

    /// The drives the closed loop extracts for the reference `r` (channel i advanced by its
    /// delay).
    fn drives_once(&self, r: &Signals) -> Result<Signals, InvertError> {
        let n = r.len();
        let data: Vec<f64> = r
            .iter_channels()
            .zip(&self.delays)
            .flat_map(|(x, &d)| (0..n).map(move |k| if d < n - k { x[k + d] } else { 0.0 }))
            .collect();
        let adv = Signals::from_channel_major(r.fs(), r.names().to_vec(), r.units().to_vec(), data)
            .map_err(InvertError::from)?;
        Ok(self.design.closed.simulate(&adv)?)
    }

    /// The drives for `desired`, with the corrections; also η (%) per channel of the model's
    /// response after each accepted stage (the LQ drives, then every correction).
    ///
    /// A correction is accepted only if it lowers the model's summed squared response error;
    /// otherwise it is halved, down to 1/8, and when even that does not help the corrections
    /// stop. (Plain corrections, sec. 5.8.3, diverge wherever the loop's phase error exceeds
    /// 60°, which wide-band responses reach.)
    pub fn drives(&self, desired: &Signals) -> Result<(Signals, Vec<Vec<f64>>), InvertError> {
        let sse = |e: &Signals| -> f64 {
            e.iter_channels()
                .map(|c| c.iter().map(|v| v * v).sum::<f64>())
                .sum()
        };
        let etas = |y: &Signals| -> Vec<f64> {
            (0..desired.channels())
                .map(|i| eta(desired.channel(i), y.channel(i)))
                .collect()
        };
        let err = |e: crate::signal::SignalError| InvertError::Invalid(e.to_string());
        let mut u = self.drives_once(desired)?;
        let mut y = self.plant.simulate(&u)?;
        let mut e = desired.sub(&y).map_err(err)?;
        let mut history = vec![etas(&y)];
        for _ in 0..self.corrections {
            if self
                .target
                .is_some_and(|t| history.last().is_some_and(|h| h.iter().all(|v| *v <= t)))
            {
                break;
            }
            let du = self.drives_once(&e)?;
            let now = sse(&e);
            let mut accepted = false;
            for alpha in [1.0, 0.5, 0.25, 0.125] {
                let cand = u.add(&du.scale(alpha).map_err(err)?).map_err(err)?;
                let yc = self.plant.simulate(&cand)?;
                let ec = desired.sub(&yc).map_err(err)?;
                if sse(&ec) < now {
                    (u, y, e) = (cand, yc, ec);
                    accepted = true;
                    break;
                }
            }
            if !accepted {
                break;
            }
            history.push(etas(&y));
        }
        Ok((u, history))
    }
}

fn probe(plant: &StateSpace) -> Result<Signals, InvertError> {
    let fs = plant.fs();
    random(&RandomSpec {
        channels: plant.outputs(),
        fs,
        duration: 8192.0 / fs,
        band: (0.0, fs / 4.0),
        rms: vec![1.0],
        psd: Psd::Flat,
        seed: 0x5e7f0,
        fade: 0.0,
    })
    .map_err(|e| InvertError::Invalid(format!("the delay probe: {e}")))
}

/// The LQ servo route for a normal model (sec. 5.8): design, delay estimate, and an `Inverse`
/// whose `apply` runs the closed loop and the corrections.
pub fn lq(src: Source<'_>, o: &LqOptions) -> Result<Inverse, InvertError> {
    lq_traced(src, o, Vec::new())
}

pub(super) fn lq_traced(
    src: Source<'_>,
    o: &LqOptions,
    mut trace: Vec<String>,
) -> Result<Inverse, InvertError> {
    let (plant, line) = src.state_space()?;
    trace.extend(line);
    if plant.kind().is_inverse() {
        return Err(InvertError::Invalid(
            "invert::lq designs the servo-controller around a normal model of the rig, not an \
             inverse"
                .into(),
        ));
    }
    let mut w = Weights::scaled(&plant, o.effort)?;
    if let Some(q) = &o.q {
        w.q = q.clone();
    }
    if let Some(r) = &o.r {
        w.r = r.clone();
    }
    let d = design(&plant, &w)
        .map_err(|e| InvertError::Invalid(format!("LQ servo-controller: {e}")))?;
    trace.push(format!(
        "LQ servo-controller (App. D): Riccati equation D.52 solved by doubling in {} steps, \
         relative residual {:.1e}",
        d.riccati.iterations, d.riccati.residual
    ));
    if o.max_delay > MAX_DELAY {
        return Err(InvertError::Invalid(format!(
            "max_delay is {} samples; at most {MAX_DELAY} are searched",
            o.max_delay
        )));
    }
    let (delays, curves) = match &o.delays {
        Some(v) => {
            if v.len() != plant.outputs() {
                return Err(InvertError::Invalid(format!(
                    "{} delays given for {} response channels",
                    v.len(),
                    plant.outputs()
                )));
            }
            if let Some((i, d)) = v.iter().enumerate().find(|(_, &d)| d > MAX_DELAY) {
                return Err(InvertError::Invalid(format!(
                    "the loop delay of response channel {} is {d} samples; at most {MAX_DELAY} \
                     are searched or accepted (a delay is a few samples of the plant's relative \
                     order)",
                    i + 1
                )));
            }
            (v.clone(), Vec::new())
        }
        None => {
            let r = match &o.reference {
                Some(r) => r.clone(),
                None => probe(&plant)?,
            };
            if r.channels() != plant.outputs() || r.fs() != plant.fs() {
                return Err(InvertError::Invalid(format!(
                    "the delay reference must have the model's {} responses at {} Hz, not {} \
                     channels at {} Hz",
                    plant.outputs(),
                    plant.fs(),
                    r.channels(),
                    r.fs()
                )));
            }
            estimate_delays(&d.tracking, &r, o.max_delay)?
        }
    };
    trace.push(format!(
        "loop delays {delays:?} samples (sec. 5.8.4, searched 0…{}); {} correction(s) on the \
         model{}",
        o.max_delay,
        o.corrections,
        o.target
            .map_or(String::new(), |t| format!(", stopping at η ≤ {t} %"))
    ));
    let ss = d.closed.clone();
    let servo = LqServo {
        plant,
        design: d,
        delays,
        curves,
        corrections: o.corrections,
        target: o.target,
    };
    Inverse::new(
        Method::LqServo,
        "LQ optimal servo-controller (sec. 5.8, App. D)".into(),
        Realisation::Servo(Box::new(servo)),
        ss,
        trace,
    )
}

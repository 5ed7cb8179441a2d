//! Drives from the LQ optimal servo-controller (thesis sec. 5.8, 6.3.3, 7.5): the model is run in
//! closed loop with the servo of App. D (`invert::servo`), the reference being the desired
//! responses advanced by the loop's delay (sec. 5.8.4), and the extracted drives are corrected
//! iteratively on the model (sec. 5.8.3): the model's response error is fed through the same
//! loop and the result added to the drives.
//!
//! Two refinements of the printed procedure, each measured on sec. 7.5's system at the thesis'
//! 40 Hz (table 7.2) and each switchable back to the thesis:
//! - **fractional delays**: sec. 5.8.4 notes that the loop's delay "may not be a multiple of the
//!   fixed sample interval"; the minimum of the delay curve is interpolated (a parabola through
//!   the three sums of squares around it) and the reference advanced by that many samples with a
//!   windowed-sinc interpolator (`dsp::resample::advance`): the LQ drives' η falls from
//!   19.3 / 7.6 % to 9.2 / 4.8 %.
//! - **minimal-residual corrections** (`Correction::MinimalResidual`): each correction's drives
//!   T(e) are split by drive channel, and the drives are the previous ones plus the combination
//!   of the last two corrections' per-drive parts that minimises Σᵢ ‖eᵢ‖² / ‖desiredᵢ‖² on the
//!   model — the correction's gain per actuator chosen on the model (thesis sec. 10.2's scaled
//!   corrections), so the error never grows. The printed law (`Correction::Thesis`, u ← u + T(e))
//!   contracts the error per line by |1 − T(e^{iω})|, which for an LQ loop is ≈ 0.5 near the top
//!   of the band: its second correction gains a factor 1.8 where the minimal residual gains 2.7.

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
    /// The delays per channel (samples, may be fractional), instead of estimating them.
    pub delays: Option<Vec<f64>>,
    /// Advance the reference by the interpolated (fractional) delay; `false`: by the whole
    /// number of samples at the delay curve's minimum, as sec. 5.8.4 prints it.
    pub fractional: bool,
    /// How the corrections are combined.
    pub correction: Correction,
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
            fractional: true,
            correction: Correction::MinimalResidual,
            reference: None,
            corrections: 2,
            target: None,
        }
    }
}

/// How the drives are corrected on the model (sec. 5.8.3).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Correction {
    /// As printed: u ← u + T(e), T the closed loop from the (advanced) reference to the drives;
    /// a correction that would not lower the model's summed squared error is halved, down to
    /// 1/8, and when even that does not help the corrections stop.
    Thesis,
    /// u ← u_base + Σ c_{j,a} T(e_j)_a over the last two corrections j and every drive a, the
    /// coefficients minimising Σᵢ ‖eᵢ‖² / ‖desiredᵢ‖² on the model (least squares on the
    /// responses to each part; 2m response-sized records are kept), refined for the sum of the
    /// channels' η itself (an L1 ratio, eq. 6.11: reweighted least squares, up to 16 parts).
    /// A combination is taken only if Σ ηᵢ² falls on the model — else the step from the current
    /// drives is halved, up to three times — so η as reported cannot grow; the corrections stop
    /// when it no longer falls. (The squares alone can fall while η grows: 1.42 → 1.47 % on sec.
    /// 7.5's system with a tight loop.)
    MinimalResidual,
}

impl Correction {
    /// The name scripts use.
    pub fn name(self) -> &'static str {
        match self {
            Correction::Thesis => "thesis",
            Correction::MinimalResidual => "minimal_residual",
        }
    }
}

/// The minimum of a sampled curve, interpolated: the vertex of the parabola through the curve at
/// `d − 1`, `d`, `d + 1` (`d` its smallest sample), within `d ± 0.5`; `d` itself at the curve's
/// ends or where the three points are not convex.
pub fn interpolated_minimum(curve: &[f64], d: usize) -> f64 {
    if d == 0 || d + 1 >= curve.len() {
        return d as f64;
    }
    let (a, b, c) = (curve[d - 1], curve[d], curve[d + 1]);
    let den = a - 2.0 * b + c;
    if den.is_nan() || den <= 0.0 {
        return d as f64;
    }
    d as f64 + (0.5 * (a - c) / den).clamp(-0.5, 0.5)
}

/// A designed servo route, ready to produce drives.
#[derive(Debug, Clone)]
pub struct LqServo {
    plant: StateSpace,
    design: Design,
    delays: Vec<f64>,
    curves: Vec<Vec<f64>>,
    corrections: usize,
    target: Option<f64>,
    correction: Correction,
}

impl LqServo {
    /// The design (gains, Riccati solution, closed loops).
    pub fn design(&self) -> &Design {
        &self.design
    }
    /// The loop delay per channel, samples (fractional unless whole delays were asked for).
    pub fn delays(&self) -> &[f64] {
        &self.delays
    }
    /// Per channel, the sum of squared errors for every delay tried (fig. 7.15).
    pub fn delay_curves(&self) -> &[Vec<f64>] {
        &self.curves
    }
    /// How the corrections are combined.
    pub fn correction(&self) -> Correction {
        self.correction
    }

    /// The drives the closed loop extracts for the reference `r` (channel i advanced by its
    /// delay).
    fn drives_once(&self, r: &Signals) -> Result<Signals, InvertError> {
        let data: Vec<f64> = r
            .iter_channels()
            .zip(&self.delays)
            .flat_map(|(x, &d)| crate::dsp::resample::advance(x, d))
            .collect();
        let adv = Signals::from_channel_major(r.fs(), r.names().to_vec(), r.units().to_vec(), data)
            .map_err(InvertError::from)?;
        Ok(self.design.closed.simulate(&adv)?)
    }

    /// The drives for `desired`, with the corrections; also η (%) per channel of the model's
    /// response after each accepted stage (the LQ drives, then every correction).
    pub fn drives(&self, desired: &Signals) -> Result<(Signals, Vec<Vec<f64>>), InvertError> {
        let u = self.drives_once(desired)?;
        let y = self.plant.simulate(&u)?;
        let e = desired.sub(&y).map_err(sig_err)?;
        let history = vec![etas(desired, &y)];
        match self.correction {
            Correction::Thesis => self.thesis_corrections(desired, u, e, history),
            Correction::MinimalResidual => self.minimal_residual(desired, u, e, history),
        }
    }

    fn done(&self, history: &[Vec<f64>]) -> bool {
        self.target
            .is_some_and(|t| history.last().is_some_and(|h| h.iter().all(|v| *v <= t)))
    }

    /// sec. 5.8.3 as printed, with the halving safeguard (`Correction::Thesis`). (Plain
    /// corrections diverge wherever the loop's phase error exceeds 60°, which wide-band responses
    /// reach.)
    fn thesis_corrections(
        &self,
        desired: &Signals,
        mut u: Signals,
        mut e: Signals,
        mut history: Vec<Vec<f64>>,
    ) -> Result<(Signals, Vec<Vec<f64>>), InvertError> {
        let sse = |e: &Signals| -> f64 {
            e.iter_channels()
                .map(|c| c.iter().map(|v| v * v).sum::<f64>())
                .sum()
        };
        for _ in 0..self.corrections {
            if self.done(&history) {
                break;
            }
            let du = self.drives_once(&e)?;
            let now = sse(&e);
            let mut accepted = false;
            for alpha in [1.0, 0.5, 0.25, 0.125] {
                let cand = u.add(&du.scale(alpha).map_err(sig_err)?).map_err(sig_err)?;
                let yc = self.plant.simulate(&cand)?;
                let ec = desired.sub(&yc).map_err(sig_err)?;
                if sse(&ec) < now {
                    history.push(etas(desired, &yc));
                    (u, e) = (cand, ec);
                    accepted = true;
                    break;
                }
            }
            if !accepted {
                break;
            }
        }
        Ok((u, history))
    }

    /// `Correction::MinimalResidual`.
    fn minimal_residual(
        &self,
        desired: &Signals,
        mut u: Signals,
        mut e: Signals,
        mut history: Vec<Vec<f64>>,
    ) -> Result<(Signals, Vec<Vec<f64>>), InvertError> {
        // every response channel weighs by 1/‖desiredᵢ‖², so the objective is Σ ηᵢ²
        let w: Vec<f64> = desired
            .iter_channels()
            .map(|c| {
                let s: f64 = c.iter().map(|v| v * v).sum();
                if s > 0.0 {
                    1.0 / s
                } else {
                    1.0
                }
            })
            .collect();
        let dot = |a: &Signals, b: &Signals| -> f64 {
            a.iter_channels()
                .zip(b.iter_channels())
                .zip(&w)
                .map(|((x, z), wi)| wi * x.iter().zip(z).map(|(p, q)| p * q).sum::<f64>())
                .sum()
        };
        // η (eq. 6.11) is an L1 ratio: per channel 1 / Σ|desiredᵢ|
        let l1w: Vec<f64> = desired
            .iter_channels()
            .map(|c| {
                let s: f64 = c.iter().map(|v| v.abs()).sum();
                if s > 0.0 {
                    1.0 / s
                } else {
                    1.0
                }
            })
            .collect();
        let m = u.channels();
        // the base the window's parts are added to, and the window: per correction, its drives
        // and the model's response to each drive channel of them
        let mut base = u.clone();
        let mut window: Vec<(Signals, Vec<Signals>)> = Vec::new();
        let mut coef: Vec<f64> = Vec::new();
        let mut now = dot(&e, &e);
        for _ in 0..self.corrections {
            if self.done(&history) || now == 0.0 {
                break;
            }
            let du = self.drives_once(&e)?;
            let mut parts = Vec::with_capacity(m);
            for a in 0..m {
                let only = du.clone().edit_channels(|c, x| {
                    if c != a {
                        x.fill(0.0);
                    }
                });
                parts.push(self.plant.simulate(&only)?);
            }
            if window.len() == 2 {
                // the oldest correction joins the base with its coefficients
                let (old, _) = window.remove(0);
                let c0: Vec<f64> = coef.drain(..m).collect();
                base = base.edit_channels(|a, x| {
                    for (v, d) in x.iter_mut().zip(old.channel(a)) {
                        *v += c0[a] * d;
                    }
                });
            }
            window.push((du, parts));
            // the base's error, by linearity from the current one
            let mut e_base = e.clone();
            let mut k = 0;
            for (_, parts) in &window {
                for part in parts {
                    let c = coef.get(k).copied().unwrap_or(0.0);
                    if c != 0.0 {
                        e_base = e_base.edit_channels(|i, x| {
                            for (v, r) in x.iter_mut().zip(part.channel(i)) {
                                *v += c * r;
                            }
                        });
                    }
                    k += 1;
                }
            }
            let cols: Vec<&Signals> = window.iter().flat_map(|(_, p)| p.iter()).collect();
            let nc = cols.len();
            let mut g = Mat::zeros(nc, nc);
            let mut b = Mat::zeros(nc, 1);
            for i in 0..nc {
                for j in 0..=i {
                    let v = dot(cols[i], cols[j]);
                    g.set(i, j, v);
                    g.set(j, i, v);
                }
                b.set(i, 0, dot(cols[i], &e_base));
            }
            // a relative ridge of 1e-12 keeps collinear parts (a drive the error no longer
            // needs) from an ill-posed solve
            let ridge = 1e-12 * (0..nc).map(|i| g.get(i, i)).fold(0.0, f64::max);
            for i in 0..nc {
                g.set(i, i, g.get(i, i) + ridge.max(f64::MIN_POSITIVE));
            }
            let Some(c) = crate::linalg::solve_spd(&g, &b) else {
                break;
            };
            let mut c: Vec<f64> = (0..nc).map(|i| c.get(i, 0)).collect();
            if c.iter().any(|v| !v.is_finite()) {
                break;
            }
            if nc <= IRLS_MAX_PARTS {
                c = l1_coefficients(&cols, &e_base, &l1w, c);
            }
            let mut cand = base.clone();
            for (j, (du, _)) in window.iter().enumerate() {
                cand = cand.edit_channels(|a, x| {
                    let cj = c[j * m + a];
                    for (v, d) in x.iter_mut().zip(du.channel(a)) {
                        *v += cj * d;
                    }
                });
            }
            // taken only if Σ ηᵢ² (η as reported, eq. 6.11) falls on the model: the step from
            // the current drives towards the candidate is halved until it does, three times
            let now_eta = sum_sq(history.last().map(Vec::as_slice).unwrap_or(&[]));
            let mut taken = None;
            for t in [1.0, 0.5, 0.25, 0.125] {
                let (cand_t, c_t) = if t == 1.0 {
                    (cand.clone(), c.clone())
                } else {
                    let blended = cand.clone().edit_channels(|a, x| {
                        for (v, w) in x.iter_mut().zip(u.channel(a)) {
                            *v = w + t * (*v - w);
                        }
                    });
                    // the current drives are base + Σ coef·parts of the window, so the blend's
                    // coefficients are the same blend (a correction new to the window had 0)
                    let c_t = (0..nc)
                        .map(|i| {
                            let old = coef.get(i).copied().unwrap_or(0.0);
                            let old = if window.len() == 2 && i >= m {
                                0.0
                            } else {
                                old
                            };
                            old + t * (c[i] - old)
                        })
                        .collect();
                    (blended, c_t)
                };
                let yc = self.plant.simulate(&cand_t)?;
                let ec = desired.sub(&yc).map_err(sig_err)?;
                let next = dot(&ec, &ec);
                let got = etas(desired, &yc);
                if next.is_finite() && sum_sq(&got) < now_eta * (1.0 - 1e-9) {
                    taken = Some((cand_t, ec, next, c_t, got));
                    break;
                }
            }
            let Some((cand, ec, next, c, got)) = taken else {
                break;
            };
            history.push(got);
            (u, e, now, coef) = (cand, ec, next, c);
        }
        Ok((u, history))
    }
}

/// The most parts (2 corrections × drives) whose coefficients are refined for η itself
/// (`l1_coefficients`); each refinement pass costs parts² × responses × samples.
const IRLS_MAX_PARTS: usize = 16;

fn sum_sq(v: &[f64]) -> f64 {
    if v.is_empty() {
        f64::INFINITY
    } else {
        v.iter().map(|x| x * x).sum()
    }
}

/// The coefficients c of the parts `cols` that minimise Σᵢ wᵢ Σₜ |e_base − Σₖ cₖ colₖ|ᵢₜ — the
/// sum of the channels' η (eq. 6.11 is an L1 ratio, wᵢ = 1 / Σ|desiredᵢ|), where the least
/// squares start `c` minimises the squares: iteratively reweighted least squares (weights
/// wᵢ / max(|rᵢₜ|, δᵢ), δᵢ = 1e-6 of channel i's mean absolute residual), eight passes, each kept
/// only if it lowers the L1 objective.
#[allow(clippy::needless_range_loop)] // the Gram matrix's lower triangle, k and l both index
fn l1_coefficients(cols: &[&Signals], e_base: &Signals, l1w: &[f64], mut c: Vec<f64>) -> Vec<f64> {
    let nc = cols.len();
    let p = e_base.channels();
    let residual = |c: &[f64], i: usize| -> Vec<f64> {
        let mut r = e_base.channel(i).to_vec();
        for (k, col) in cols.iter().enumerate() {
            if c[k] != 0.0 {
                for (v, x) in r.iter_mut().zip(col.channel(i)) {
                    *v -= c[k] * x;
                }
            }
        }
        r
    };
    let objective = |c: &[f64]| -> f64 {
        (0..p)
            .map(|i| l1w[i] * residual(c, i).iter().map(|v| v.abs()).sum::<f64>())
            .sum()
    };
    let mut best = objective(&c);
    for _ in 0..8 {
        let mut g = Mat::zeros(nc, nc);
        let mut b = Mat::zeros(nc, 1);
        for i in 0..p {
            let r = residual(&c, i);
            let mean = r.iter().map(|v| v.abs()).sum::<f64>() / r.len().max(1) as f64;
            let delta = (1e-6 * mean).max(f64::MIN_POSITIVE);
            let om: Vec<f64> = r.iter().map(|v| l1w[i] / v.abs().max(delta)).collect();
            let e = e_base.channel(i);
            for k in 0..nc {
                let ck = cols[k].channel(i);
                for l in 0..=k {
                    let cl = cols[l].channel(i);
                    let v: f64 = om.iter().zip(ck).zip(cl).map(|((o, a), b)| o * a * b).sum();
                    g.set(k, l, g.get(k, l) + v);
                    if l != k {
                        g.set(l, k, g.get(l, k) + v);
                    }
                }
                let v: f64 = om.iter().zip(ck).zip(e).map(|((o, a), b)| o * a * b).sum();
                b.set(k, 0, b.get(k, 0) + v);
            }
        }
        let ridge = 1e-12 * (0..nc).map(|i| g.get(i, i)).fold(0.0, f64::max);
        for i in 0..nc {
            g.set(i, i, g.get(i, i) + ridge.max(f64::MIN_POSITIVE));
        }
        let Some(sol) = crate::linalg::solve_spd(&g, &b) else {
            break;
        };
        let next: Vec<f64> = (0..nc).map(|i| sol.get(i, 0)).collect();
        if next.iter().any(|v| !v.is_finite()) {
            break;
        }
        let obj = objective(&next);
        if obj >= best {
            break;
        }
        (c, best) = (next, obj);
    }
    c
}

fn sig_err(e: crate::signal::SignalError) -> InvertError {
    InvertError::Invalid(e.to_string())
}

/// η (%) per channel of `y` against `desired`.
fn etas(desired: &Signals, y: &Signals) -> Vec<f64> {
    (0..desired.channels())
        .map(|i| eta(desired.channel(i), y.channel(i)))
        .collect()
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
             inverse: identify one with ident::arx(u, y, #{kind: \"normal\"})"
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
            if let Some((i, d)) = v
                .iter()
                .enumerate()
                .find(|(_, &d)| !(0.0..=MAX_DELAY as f64).contains(&d))
            {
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
            let (whole, curves) = estimate_delays(&d.tracking, &r, o.max_delay)?;
            let delays = whole
                .iter()
                .zip(&curves)
                .map(|(&w, c)| {
                    if o.fractional {
                        interpolated_minimum(c, w)
                    } else {
                        w as f64
                    }
                })
                .collect();
            (delays, curves)
        }
    };
    let shown: Vec<String> = delays.iter().map(|d| format!("{d:.2}")).collect();
    trace.push(format!(
        "loop delays [{}] samples (sec. 5.8.4, searched 0…{}{}); {} {} correction(s) on the \
         model{}",
        shown.join(", "),
        o.max_delay,
        if o.fractional {
            ", interpolated between samples"
        } else {
            ""
        },
        o.corrections,
        o.correction.name().replace('_', "-"),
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
        correction: o.correction,
    };
    Inverse::new(
        Method::LqServo,
        "LQ optimal servo-controller (sec. 5.8, App. D)".into(),
        Realisation::Servo(Box::new(servo)),
        ss,
        trace,
    )
}

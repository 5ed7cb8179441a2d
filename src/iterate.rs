//! The drive iteration loop (thesis sec. 1.4.5, 6.4.1–6.4.3, 10.2): the linear solution is played,
//! the response error goes back through the inverse, and the drive is corrected until the rig's
//! response matches the desired one.
//!
//! This module owns the loop and its safeguards: the rig's response to a zero drive is measured
//! first and compensated (sec. 6.4.1); every drive is checked against the drive limits before it
//! is played and every response against the response limits after; corrections are scaled per
//! channel (the "scaled corrections" of sec. 10.2) and band-limited to the band of the desired
//! responses, so that errors where the model is poor cannot grow; when η grows the loop returns
//! to the best drive, halves the gain and retries, a bounded number of times. The history keeps
//! every drive and response; its result is the best drive.
//!
//! Memory is bounded whatever the iteration count: the record step (`on_play`) may say where a
//! play's drive and response can be read back bit-exact (a campaign's journal), and then only the
//! latest play stays in memory besides the desired responses and the zero-drive response — every
//! other iteration is a file, read back when a correction returns to it (the guard) or the script
//! asks for it (`History::drive`). The best drive is in memory again when the loop ends.

use crate::human::sig3;
use std::path::PathBuf;

use crate::dsp::{butterworth_owned, psd, Band, WelchOptions};
use crate::ident::{arx, ArxOptions};
use crate::invert::{auto, Inverse, Source};
use crate::metrics::eta;
use crate::rig::limits::{as_played, Limits, RigLimits};
use crate::rig::Rig;
use crate::signal::{per_channel, Signals};

/// Why the loop stopped with an error.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum IterateError {
    /// What was wrong and, where it can be said, how to fix it.
    #[error("{0}")]
    Invalid(String),
    /// The limits cannot be used with these channels, or the desired responses break them.
    #[error(transparent)]
    Limit(#[from] crate::rig::limits::LimitError),
    /// Building or combining signals failed.
    #[error(transparent)]
    Signal(#[from] crate::signal::SignalError),
    /// Re-identification failed.
    #[error(transparent)]
    Ident(#[from] crate::ident::IdentError),
    /// The inverse could not be formed or applied.
    #[error(transparent)]
    Invert(#[from] crate::invert::InvertError),
}

/// The band corrections are limited to.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum CorrectionBand {
    /// No filter.
    None,
    /// From the desired responses' PSD: the band holding all but 0.2 % of their power, widened
    /// by an octave below and half an octave above.
    #[default]
    Auto,
    /// Explicit cut-offs, Hz.
    Given(f64, f64),
}

/// Options of `iterate`.
#[derive(Debug, Clone)]
pub struct IterateOptions {
    /// Corrections after the linear solution.
    pub max_iter: usize,
    /// Correction gain, one value or one per drive channel.
    pub gain: Vec<f64>,
    /// Stop when η (%) ≤ target on every channel.
    pub target: f64,
    /// The correction filter.
    pub band: CorrectionBand,
    /// Drive limits, checked before every play.
    pub limits: Limits,
    /// Response limits, checked after every play.
    pub response_limits: Limits,
    /// Measure the rig's response to a zero drive first and compensate it (sec. 6.4.1).
    pub zero_drive: bool,
    /// How often the divergence guard may halve the gain.
    pub retries: usize,
    /// Re-identify the model on the latest drive and response before each correction (sec.
    /// 1.4.6, 6.4.4), with these options; the new inverse is kept only if it is stable and
    /// reproduces the latest drive from the latest response better than the current one.
    pub reidentify: Option<Reidentify>,
    /// Re-identify before every `reidentify_every`-th correction only (1: before each).
    pub reidentify_every: usize,
    /// Re-identify on every play so far, not only the latest (sec. 1.4.6, 6.4.4, 10.2): each
    /// play is a record of its own whose lagged products are added to those of the plays
    /// before (`ArxModel::update`) — the model of all the iterations' data, at the cost of the
    /// new plays' products. Least squares only.
    pub accumulate: bool,
    /// The robustness filter Q of ILC: every corrected drive becomes Q(u_k + γ·F(Δu_k)), Q a
    /// zero-phase 4th-order Butterworth filter (−3.01 dB at its edges, no delay). Where the
    /// model is wrong — a phase error beyond 60° makes |1 − G_rig L| exceed 1 — the plain loop
    /// grows the error there every iteration; with |Q| < 1 / |1 − G_rig L| it cannot, at the
    /// price of not learning what lies outside Q's band (e_∞ ≠ 0 there). None: no Q.
    pub q_filter: Option<Band>,
    /// Accept desired responses whose units the unit system does not know (`crate::units`)
    /// when they differ from the rig's; units of different dimensions are refused always.
    pub accept_unknown_units: bool,
    /// The level of the first play, the linear solution (a cautious start: 0.25 plays it at a
    /// quarter of its size, towards a quarter of the desired responses), in (0, 1].
    pub first_scale: f64,
    /// The levels of the plays after the first, until the full level 1 (each in (0, 1], never
    /// lower than the one before): the gain ramp. Empty with `first_scale` < 1: doubling up to
    /// full level (0.25 → 0.5 → 1). The ramp's plays come before `max_iter`'s corrections, all
    /// of which are at full level.
    pub ramp: Vec<f64>,
    /// The largest drive change a correction may make, as a multiple of the error it corrects:
    /// per drive, the change's RMS and peak against the corrected drive's, at most `max_step`
    /// × the largest η (as a fraction) of the play it corrects, and never more than the drive
    /// itself (`MAX_CHANGE`). A larger step is shrunk to that size, and one that would have to
    /// shrink below `MIN_SHRINK` is not played: the loop stops with its best drive (the
    /// inverse's correction is out of proportion to the error — a solve gone wrong, or a model
    /// that is not the rig's). The default 1000 lets through what good inverses ask (an LQ
    /// servo's corrections reach 15–200 × η where the plant's gain is low) and stops what
    /// broken solves gave (4.6e4 × η: the circulant drive's end spikes). ∞: no check at all.
    pub max_step: f64,
}

/// A correction shrunk below this fraction of itself by `max_step` is not played.
pub const MIN_SHRINK: f64 = 0.05;

/// The most a correction may change a drive, relative to the drive (RMS and peak): one play
/// never more than doubles a drive.
pub const MAX_CHANGE: f64 = 1.0;

/// How `iterate` re-identifies (sec. 1.4.6, 6.4.4).
#[derive(Debug, Clone, PartialEq)]
pub enum Reidentify {
    /// Per-channel ARX models (`ident::arx`).
    Arx(ArxOptions),
    /// One subspace state-space model (`ident::subspace`).
    Subspace(crate::ident::subspace::SubspaceOptions),
}

impl Reidentify {
    /// The ARX options, if ARX.
    pub fn arx(&self) -> Option<&ArxOptions> {
        match self {
            Reidentify::Arx(a) => Some(a),
            Reidentify::Subspace(_) => None,
        }
    }
}

impl IterateOptions {
    /// The level of play `k` (0: the linear solution): `first_scale`, then the ramp, then 1.
    pub fn level(&self, k: usize) -> f64 {
        if k == 0 {
            return self.first_scale;
        }
        self.ramp_levels().get(k - 1).copied().unwrap_or(1.0)
    }

    /// The levels below full of the plays after the first (`ramp`, or doubling from
    /// `first_scale`): how many plays the cautious start adds.
    pub fn ramp_levels(&self) -> Vec<f64> {
        if !self.ramp.is_empty() {
            return self.ramp.iter().copied().filter(|l| *l < 1.0).collect();
        }
        let mut out = Vec::new();
        let mut l = self.first_scale * 2.0;
        while self.first_scale < 1.0 && l < 1.0 {
            out.push(l);
            l *= 2.0;
        }
        out
    }
}

impl Default for IterateOptions {
    fn default() -> Self {
        IterateOptions {
            max_iter: 5,
            gain: vec![1.0],
            target: 1.0,
            band: CorrectionBand::Auto,
            limits: Limits::default(),
            response_limits: Limits::default(),
            zero_drive: true,
            retries: 3,
            reidentify: None,
            reidentify_every: 1,
            accumulate: false,
            q_filter: None,
            accept_unknown_units: false,
            first_scale: 1.0,
            ramp: Vec::new(),
            max_step: 1000.0,
        }
    }
}

/// A played drive or response: in memory, or in a file that holds it bit-exact, read back when
/// it is asked for.
#[derive(Debug, Clone)]
pub enum Kept {
    /// In memory.
    Held(Signals),
    /// In a file: a journal signal file (`.sig`) or any file `io::read_path` reads exactly.
    Filed(PathBuf),
}

impl Kept {
    /// The signals, from memory or read back from the file.
    pub fn load(&self) -> Result<Signals, IterateError> {
        match self {
            Kept::Held(s) => Ok(s.clone()),
            Kept::Filed(p) if p.extension().is_some_and(|e| e == "sig" || e == "ref") => {
                crate::rig::journal::read_signal_file(p)
                    .map(|(s, _)| s)
                    .map_err(|e| IterateError::Invalid(format!("reading a play back: {e}")))
            }
            Kept::Filed(p) => crate::io::read_path(p, &crate::io::ReadOptions::default())
                .map(|(s, _)| s)
                .map_err(|e| IterateError::Invalid(format!("reading a play back: {e}"))),
        }
    }

    /// The signals when they are in memory.
    pub fn held(&self) -> Option<&Signals> {
        match self {
            Kept::Held(s) => Some(s),
            Kept::Filed(_) => None,
        }
    }
}

/// What the record step says of a play: where its drive and response can be read back
/// bit-exact (then the loop lets them go from memory when it no longer needs them), or None
/// (they stay in memory).
pub type Readback = Option<[PathBuf; 2]>;

/// One played drive.
#[derive(Debug, Clone)]
pub struct Iteration {
    /// The drive as played (after any clipping).
    pub drive: Kept,
    /// The rig's response.
    pub response: Kept,
    /// η per channel, % (eq. 6.11).
    pub eta: Vec<f64>,
    /// RMS of the response error per channel.
    pub rms_error: Vec<f64>,
    /// The gain per channel of the correction that produced this drive (empty for the linear
    /// solution).
    pub gain: Vec<f64>,
    /// The iteration whose drive this one corrected (None for the linear solution): the one
    /// before it, or an earlier one the divergence guard went back to.
    pub from: Option<usize>,
    /// The level it was played at (1: the full test; below 1 during a cautious start), η and
    /// the RMS error measured against the desired responses at that level.
    pub level: f64,
    /// Drive samples the limits changed under "clip" (0: played as computed).
    pub clipped: usize,
}

/// Everything the loop did.
#[derive(Debug, Clone)]
pub struct History {
    /// Every played drive, iteration 0 the linear solution.
    pub iterations: Vec<Iteration>,
    /// The iteration with the smallest largest-η.
    pub best: usize,
    /// Limit changes, divergence guard actions, the stop reason.
    pub events: Vec<String>,
    /// The rig's response to a zero drive: in memory, or in its file when the record step
    /// said where it can be read back (`zero_response()` reads it).
    pub zero_response: Option<Kept>,
    /// The correction band used, Hz.
    pub band: Option<(f64, f64)>,
    /// The desired responses the drives were iterated towards.
    pub desired: Signals,
    /// Why a limit ended the loop (the play, channel, sample and limit); None when it ran to
    /// its target or its iteration count.
    pub stopped: Option<String>,
    /// The target η, % (0: none).
    pub target: f64,
}

impl History {
    /// The rig's response to a zero drive (read back from its file when it was let go); None
    /// when the loop ran without one.
    pub fn zero_response(&self) -> Result<Option<Signals>, IterateError> {
        self.zero_response.as_ref().map(Kept::load).transpose()
    }

    /// The best drive (read back from its file when the loop let it go); None when a limit
    /// stopped the loop before any drive was played.
    pub fn result(&self) -> Result<Option<Signals>, IterateError> {
        self.iterations
            .get(self.best)
            .map(|i| i.drive.load())
            .transpose()
    }

    /// The rig's response to the best drive; None when nothing was played.
    pub fn best_response(&self) -> Option<&Signals> {
        self.iterations
            .get(self.best)
            .and_then(|i| i.response.held())
    }

    /// The drive of iteration `k` (read back from its file when it is not in memory).
    pub fn drive(&self, k: usize) -> Result<Signals, IterateError> {
        self.nth(k)?.drive.load()
    }

    /// The response of iteration `k` (read back from its file when it is not in memory).
    pub fn response(&self, k: usize) -> Result<Signals, IterateError> {
        self.nth(k)?.response.load()
    }

    fn nth(&self, k: usize) -> Result<&Iteration, IterateError> {
        self.iterations.get(k).ok_or_else(|| {
            IterateError::Invalid(format!(
                "iteration {k} does not exist; there are {}",
                self.iterations.len()
            ))
        })
    }
}

fn worst(v: &[f64]) -> f64 {
    v.iter().fold(0.0, |a, b| a.max(*b))
}

/// The band of `desired` per `CorrectionBand::Auto`.
pub fn auto_band(desired: &Signals) -> Option<(f64, f64)> {
    let n = desired.len();
    let mut nfft = 4096usize;
    while nfft > 64 && nfft * 2 > n {
        nfft /= 2;
    }
    if nfft * 2 > n {
        return None;
    }
    let s = psd(
        desired,
        &WelchOptions {
            nfft,
            ..Default::default()
        },
    )
    .ok()?;
    let nf = s.f.len();
    let total: Vec<f64> = (0..nf)
        .map(|k| (0..desired.channels()).map(|c| s.values[c * nf + k]).sum())
        .collect();
    let sum: f64 = total.iter().sum();
    if sum <= 0.0 {
        return None;
    }
    let mut acc = 0.0;
    let (mut lo, mut hi) = (0.0, s.f[nf - 1]);
    let mut found_lo = false;
    for (k, v) in total.iter().enumerate() {
        acc += v;
        if !found_lo && acc >= 0.001 * sum {
            lo = s.f[k];
            found_lo = true;
        }
        if acc >= 0.999 * sum {
            hi = s.f[k];
            break;
        }
    }
    let fs = desired.fs();
    Some((0.5 * lo, (1.5 * hi).min(0.45 * fs)))
}

fn describe_band(b: Band) -> String {
    match b {
        Band::Low(f) => format!("low-pass {f} Hz"),
        Band::High(f) => format!("high-pass {f} Hz"),
        Band::Pass(lo, hi) => format!("band-pass {lo}–{hi} Hz"),
    }
}

/// The correction `x` through the correction band's zero-phase Butterworth filter (order 4;
/// none when the band is the whole record's), in the correction's own buffer.
fn band_limit_owned(x: Signals, band: Option<(f64, f64)>) -> Result<Signals, IterateError> {
    let Some((lo, hi)) = band else {
        return Ok(x);
    };
    let fs = x.fs();
    let b = if lo > 0.0 && hi < 0.45 * fs {
        Band::Pass(lo, hi)
    } else if hi < 0.45 * fs {
        Band::Low(hi)
    } else if lo > 0.0 {
        Band::High(lo)
    } else {
        return Ok(x);
    };
    butterworth_owned(x, b, 4)
        .map_err(|e| IterateError::Invalid(format!("the correction filter: {e}")))
}

/// How well `inv` reproduces `drive` from `response` (η %, the largest over drive channels, eq.
/// 6.9): the measure by which a re-identified inverse must beat the current one.
fn inverse_fit(inv: &Inverse, drive: &Signals, response: &Signals) -> f64 {
    match inv.apply(response, None) {
        Ok(est) => (0..drive.channels())
            .map(|i| eta(drive.channel(i), est.channel(i)))
            .fold(0.0, f64::max),
        Err(_) => f64::INFINITY,
    }
}

/// The model re-identified on the latest pair, if its inverse is stable and fits better.
/// The response about the rig's static offset (the zero-drive response's mean): that is not
/// dynamics, and the identification takes the response without it.
fn about_offset(response: &Signals, zero: Option<&Signals>) -> Result<Signals, IterateError> {
    match zero {
        Some(z) => {
            let offsets: Vec<f64> = z.mean().iter().map(|m| -m).collect();
            Ok(response.offset_channels(&offsets)?)
        }
        None => Ok(response.clone()),
    }
}

/// The model of the plays so far (`accumulate`): `prior` with `drive`, `response` added as a
/// record of its own, or the fit of that play alone for the first.
fn accumulated(
    o: &ArxOptions,
    prior: Option<&crate::ident::ArxModel>,
    drive: &Signals,
    response: &Signals,
) -> Result<crate::ident::ArxModel, crate::ident::IdentError> {
    match prior {
        Some(m) => m.update(drive, response, false),
        None => arx(drive, response, o),
    }
}

fn reidentified(
    o: &Reidentify,
    current: &Inverse,
    drive: &Signals,
    response: &Signals,
    k: usize,
    zero: Option<&Signals>,
    model: Option<crate::ident::ArxModel>,
) -> (Option<Inverse>, String) {
    let response = match about_offset(response, zero) {
        Ok(r) => r,
        Err(e) => return (None, format!("re-identification at iteration {k}: {e}")),
    };
    // the new model, as difference equations or in state space
    enum Fitted {
        Arx(crate::model::arx::ArxSet),
        Ss(crate::model::StateSpace),
    }
    let fitted = match (o, model) {
        (_, Some(m)) => Ok(Fitted::Arx(m.equations())),
        (Reidentify::Arx(a), None) => arx(drive, &response, a).map(|m| Fitted::Arx(m.equations())),
        (Reidentify::Subspace(so), None) => {
            crate::ident::subspace::subspace(drive, &response, so).map(|m| Fitted::Ss(m.model))
        }
    };
    let fitted = match fitted {
        Ok(m) => m,
        Err(e) => {
            return (
                None,
                format!("re-identification at iteration {k} failed ({e}); the model stays"),
            )
        }
    };
    let source = match &fitted {
        Fitted::Arx(set) => Source::Arx(set),
        Fitted::Ss(ss) => Source::StateSpace(ss),
    };
    let inv = if let crate::invert::Realisation::Optimal(cur) = current.realisation() {
        // an optimal inverse stays optimal: the new normal model with the same options
        let made = match &fitted {
            Fitted::Arx(set) => crate::invert::optimal::OptimalInverse::from_arx(set, &cur.options),
            Fitted::Ss(ss) => crate::invert::optimal::OptimalInverse::new(ss, &cur.options),
        }
        .map_err(|e| e.to_string());
        match made {
            Ok(opt) => Inverse::from_optimal(opt, Vec::new()),
            Err(e) => {
                return (
                    None,
                    format!(
                        "re-identification at iteration {k}: the new model cannot drive the \
                         optimal inversion ({e}); the model stays"
                    ),
                )
            }
        }
    } else {
        match auto(&[source]) {
            Ok(i) if i.is_stable() && i.method() != crate::invert::Method::LqServo => i,
            Ok(_) | Err(_) => {
                return (
                    None,
                    format!(
                        "re-identification at iteration {k}: no stable inverse of the new \
                         model; the model stays"
                    ),
                )
            }
        }
    };
    let (old, new) = (
        inverse_fit(current, drive, &response),
        inverse_fit(&inv, drive, &response),
    );
    if new < old {
        let what = if inv.method() == crate::invert::Method::Optimal {
            "optimal inverse"
        } else {
            "inverse"
        };
        (
            Some(inv),
            format!(
                "re-identified at iteration {k}: the new {what} reproduces the latest drive to η \
                 {new:.4} % (the one it replaces: {old:.4} %)"
            ),
        )
    } else {
        (
            None,
            format!(
                "re-identification at iteration {k} fits the latest data no better (η {new:.4} % \
                 against {old:.4} %); the model stays"
            ),
        )
    }
}

/// True for a name a tool gives when it knows none (`ch3`, `y2`, `drive1`, `response4`, `u1`).
fn generic_name(n: &str) -> bool {
    let stem = n.trim_end_matches(|c: char| c.is_ascii_digit());
    stem.len() < n.len() && ["ch", "y", "u", "drive", "response", "channel"].contains(&stem)
}

/// The desired responses checked against the rig's response channels: count, rate and names
/// (where both sides name their channels), with the fix in the message.
pub fn check_desired(rig: &dyn Rig, desired: &Signals) -> Result<(), IterateError> {
    let out = rig.output_channels();
    if desired.fs() != rig.fs() {
        return Err(IterateError::Invalid(format!(
            "the desired responses are sampled at {} Hz but the rig runs at {} Hz; resample them \
             first: `desired.resample({})` (nothing was played)",
            desired.fs(),
            rig.fs(),
            rig.fs()
        )));
    }
    if desired.channels() != rig.outputs() {
        return Err(IterateError::Invalid(format!(
            "the desired responses have {} channels ({}) but the rig measures {} ({}); select \
             the rig's channels from them, e.g. `desired.select([{}])` (nothing was played)",
            desired.channels(),
            desired.names().join(", "),
            rig.outputs(),
            out.names.join(", "),
            out.names
                .iter()
                .map(|n| format!("\"{n}\""))
                .collect::<Vec<_>>()
                .join(", ")
        )));
    }
    let specific = |v: &[String]| v.iter().all(|n| !generic_name(n));
    if desired.names() != out.names.as_slice() && specific(desired.names()) && specific(&out.names)
    {
        let quoted = |v: &[String]| {
            v.iter()
                .map(|n| format!("\"{n}\""))
                .collect::<Vec<_>>()
                .join(", ")
        };
        let mut a = desired.names().to_vec();
        let mut b = out.names.clone();
        a.sort();
        b.sort();
        return Err(IterateError::Invalid(if a == b {
            format!(
                "the desired responses are in the order {} but the rig measures {}; reorder \
                 them: `desired.select([{}])` (nothing was played)",
                desired.names().join(", "),
                out.names.join(", "),
                quoted(&out.names)
            )
        } else {
            format!(
                "the desired responses are named {} but the rig measures {}; if they are the \
                 same transducers, name them as the rig does: `desired.with_names([{}])` \
                 (nothing was played)",
                desired.names().join(", "),
                out.names.join(", "),
                quoted(&out.names)
            )
        }));
    }
    Ok(())
}

/// The desired responses in the rig's units, channel by channel (`crate::units`): a channel in a
/// compatible unit (N against kN, µε against mε, in against mm) is scaled to the rig's and a line
/// says so; one in a unit of another dimension is refused, and so is one in a unit the system
/// does not know unless `accept_unknown` (the same text, or no unit on either side, passes as
/// it is). Returns the desired responses (unchanged, without a copy, when nothing converts) and
/// the lines.
pub fn in_rig_units(
    rig: &dyn Rig,
    desired: &Signals,
    accept_unknown: bool,
) -> Result<(Signals, Vec<String>), IterateError> {
    let (scales, lines) = unit_scales(rig, desired, accept_unknown)?;
    if scales.is_empty() {
        return Ok((desired.clone(), lines));
    }
    let mut units = desired.units().to_vec();
    for (c, _, u) in &scales {
        units[*c] = u.clone();
    }
    let sig = desired
        .clone()
        .edit_channels(|c, x| {
            if let Some((_, k, _)) = scales.iter().find(|(s, _, _)| *s == c) {
                x.iter_mut().for_each(|v| *v *= k);
            }
        })
        .with_units(units)
        .map_err(IterateError::from)?;
    Ok((sig, lines))
}

/// A desired channel to convert: its index, the factor, the rig's unit.
type UnitScale = (usize, f64, String);

/// `in_rig_units`' checks without the conversion: per channel to convert, its index, factor and
/// the rig's unit; and the lines. What preflight runs, so that no record is copied to check it.
fn unit_scales(
    rig: &dyn Rig,
    desired: &Signals,
    accept_unknown: bool,
) -> Result<(Vec<UnitScale>, Vec<String>), IterateError> {
    use crate::units::{conversion, Conversion};
    let out = rig.output_channels();
    let mut scales = Vec::new();
    let mut lines = Vec::new();
    for (c, (name, unit)) in desired.names().iter().zip(desired.units()).enumerate() {
        let Some(rig_unit) = out.units.get(c) else {
            continue;
        };
        let rig_name = &out.names[c];
        match conversion(unit, rig_unit) {
            Conversion::Same => {}
            Conversion::Scale(k) => {
                scales.push((c, k, rig_unit.clone()));
                lines.push(format!(
                    "desired `{name}` converted from {unit} to the rig's {rig_unit} (× {})",
                    crate::rig::limits::sig5(k)
                ));
            }
            Conversion::Incompatible(why) => {
                return Err(IterateError::Invalid(format!(
                    "the desired response `{name}` is in {unit} but the rig measures `{rig_name}` \
                     in {rig_unit}: {why}; check that the desired channels are the rig's, in \
                     order, and their units (`desired.with_units([...])` if they were read \
                     wrongly) (nothing was played)"
                )))
            }
            Conversion::Unknown(u) if !accept_unknown => {
                return Err(IterateError::Invalid(format!(
                    "the desired response `{name}` is in {unit} and the rig measures \
                     `{rig_name}` in {rig_unit}: `{u}` is not a unit reverso knows, so the two \
                     cannot be compared; give the desired responses the rig's units \
                     (`desired.with_units([...])`), or accept them as they are with #{{units: \
                     \"accept_unknown\"}} (nothing was played)"
                )))
            }
            Conversion::Unknown(_) => lines.push(format!(
                "desired `{name}` in {unit} taken as the rig's {rig_unit} (units: \
                 \"accept_unknown\")"
            )),
        }
    }
    Ok((scales, lines))
}

/// Everything `iterate` can know before its first play, checked: the desired responses against
/// the rig, the gains, the options, the robustness filter, the limits against the rig's channels
/// and the desired responses against the response limits (the rig's and the loop's). Returns the
/// per-channel gains.
pub fn preflight(
    rig: &dyn Rig,
    inv: &Inverse,
    desired: &Signals,
    o: &IterateOptions,
) -> Result<Vec<f64>, IterateError> {
    let gains = preflight_rig(rig, desired, o)?;
    if o.accumulate && matches!(o.reidentify, Some(Reidentify::Subspace(_))) {
        return Err(IterateError::Invalid(
            "reidentify with accumulate adds every play's lagged products to a least-squares \
             ARX model; a subspace model is identified again on the latest play (drop \
             accumulate, or re-identify with method \"ls\")"
                .into(),
        ));
    }
    if o.accumulate
        && o.reidentify
            .as_ref()
            .and_then(Reidentify::arx)
            .is_some_and(|r| r.method != crate::ident::Method::Ls)
    {
        return Err(IterateError::Invalid(
            "reidentify with accumulate adds every play's lagged products to a least-squares \
             model; give method \"ls\" (IV4 and ARMAX refit on the latest play only)"
                .into(),
        ));
    }
    if o.reidentify.is_some() && inv.method() == crate::invert::Method::Frf {
        return Err(IterateError::Invalid(
            "reidentify fits time-domain models; the FRF inverse is kept as measured (measure a \
             new FRF with invert::frf on the latest drive and response instead)"
                .into(),
        ));
    }
    Ok(gains)
}

/// The checks of `preflight` that need no inverse (a campaign runs them before it excites the
/// rig): desired responses against the rig, gains, robustness filter, limits.
pub fn preflight_rig(
    rig: &dyn Rig,
    desired: &Signals,
    o: &IterateOptions,
) -> Result<Vec<f64>, IterateError> {
    check_desired(rig, desired)?;
    unit_scales(rig, desired, o.accept_unknown_units)?;
    if !(o.first_scale > 0.0 && o.first_scale <= 1.0) {
        return Err(IterateError::Invalid(format!(
            "first_scale {} must lie in (0, 1]: the level of the first play (0.25 plays the \
             linear solution at a quarter of its size)",
            o.first_scale
        )));
    }
    let mut prev = o.first_scale;
    for (i, l) in o.ramp.iter().enumerate() {
        if !(*l > 0.0 && *l <= 1.0 && *l >= prev) {
            return Err(IterateError::Invalid(format!(
                "ramp[{i}] = {l}: the levels after the first play must lie in (0, 1] and never \
                 fall (first_scale {}, ramp [{}])",
                o.first_scale,
                o.ramp
                    .iter()
                    .map(|x| sig3(*x))
                    .collect::<Vec<_>>()
                    .join(", ")
            )));
        }
        prev = *l;
    }
    let m = rig.inputs();
    let gain0 = per_channel(&o.gain, m, "gains", "drive channel").map_err(IterateError::Invalid)?;
    if gain0
        .iter()
        .any(|g| !(g.is_finite() && *g > 0.0 && *g <= 2.0))
    {
        return Err(IterateError::Invalid(
            "every correction gain must lie in (0, 2]".into(),
        ));
    }
    if let Some(q) = o.q_filter {
        let fs = desired.fs();
        let (lo, hi) = match q {
            Band::Low(f) => (None, Some(f)),
            Band::High(f) => (Some(f), None),
            Band::Pass(lo, hi) => (Some(lo), Some(hi)),
        };
        let bad = |f: Option<f64>| f.is_some_and(|f| !(f.is_finite() && f > 0.0 && f < fs / 2.0));
        if bad(lo) || bad(hi) || matches!(q, Band::Pass(lo, hi) if lo >= hi) {
            return Err(IterateError::Invalid(format!(
                "the robustness filter q_filter ({}) needs edges between 0 and the Nyquist \
                 frequency {} Hz (and lo < hi); give a low-pass cut-off above the desired \
                 responses' band",
                describe_band(q),
                fs / 2.0
            )));
        }
    }
    let own = RigLimits {
        drive: o.limits.clone(),
        response: o.response_limits.clone(),
    };
    own.check(&rig.input_channels(), &rig.output_channels())
        .map_err(|e| IterateError::Invalid(format!("iterate's limits: {e}")))?;
    own.check_desired(desired)?;
    if let Some(l) = rig.limits() {
        l.check_desired(desired)?;
    }
    Ok(gain0)
}

/// The outcome of one guarded play.
enum Play {
    /// Played: the drive as it reached the rig, the response, why the loop must stop (a
    /// response beyond its limits), if it must, and the drive samples the limits changed.
    Done(Signals, Signals, Option<String>, usize),
    /// A drive limit under "abort": nothing was played.
    Refused(String),
}

/// The loop's state between its steps.
struct Loop<'a> {
    rig: &'a mut dyn Rig,
    o: &'a IterateOptions,
    desired: &'a Signals,
    events: Vec<String>,
    iterations: Vec<Iteration>,
    /// Where each iteration can be read back (None: it stays in memory).
    files: Vec<Readback>,
    stopped: Option<String>,
    /// The zero-drive response's mean per response channel (the transducers' offsets, which do
    /// not scale with the level of a cautious start's plays); empty without a zero drive.
    offsets: Vec<f64>,
}

impl Loop<'_> {
    /// Step "play": `drive` checked against the loop's limits, then the rig's (the stricter
    /// wins), played, and its response checked against both response limits. `what` names the
    /// play in events ("the zero drive", "iteration 3").
    fn play(&mut self, drive: &Signals, what: &str) -> Result<Play, IterateError> {
        // the run's wall-clock limit: no play starts after it (the plays made are journaled)
        crate::budget::check_time(what).map_err(IterateError::Invalid)?;
        let asked = drive;
        let (d, ev) = match self.o.limits.check_drive(drive) {
            Ok(x) => x,
            Err(e) => return Ok(Play::Refused(format!("{what}: {e}{}", self.fits(drive)))),
        };
        self.events
            .extend(ev.into_iter().map(|e| format!("{what}: {e}")));
        let (d, ev) = match as_played(self.rig, &d) {
            Ok(x) => x,
            Err(e) if e.limit => {
                return Ok(Play::Refused(format!("{what}: {e}{}", self.fits(drive))))
            }
            Err(e) => return Err(IterateError::Invalid(format!("{what}: the rig: {e}"))),
        };
        // what the limits changed (a drive within them is handed on in its own buffer)
        let clipped = if d.data().as_ptr() == asked.data().as_ptr() {
            0
        } else {
            d.data()
                .iter()
                .zip(asked.data())
                .filter(|(a, b)| a.to_bits() != b.to_bits())
                .count()
        };
        self.events
            .extend(ev.into_iter().map(|e| format!("{what}: {e}")));
        let played = self.rig.play(&d);
        let ev = self.rig.take_events();
        self.events
            .extend(ev.into_iter().map(|e| format!("{what}: {e}")));
        let r = match played {
            Ok(r) => r,
            Err(e) if e.limit => {
                // the rig's response limit: played, but no response is handed back
                return Ok(Play::Refused(format!("{what}: {e}")));
            }
            Err(e) => return Err(IterateError::Invalid(format!("{what}: the rig: {e}"))),
        };
        let stop = self
            .o
            .response_limits
            .check_response(&r)
            .err()
            .map(|e| format!("{what}: {e}"));
        Ok(Play::Done(d, r, stop, clipped))
    }

    /// For a drive a limit refused: the scale at which it would fit every drive limit (the
    /// loop's and the rig's), offered as a cautious start ("" when none would help).
    fn fits(&self, drive: &Signals) -> String {
        let mut k = self.o.limits.fitting_scale(drive).unwrap_or(1.0);
        if let Some(l) = self.rig.limits() {
            k = k.min(l.drive.fitting_scale(drive).unwrap_or(1.0));
        }
        // a round level a little below the fit (0.6, 0.35), or the fit itself when it is small
        let start = if k >= 0.05 {
            (k * 20.0).floor() / 20.0
        } else {
            k
        };
        if !(k < 1.0 && start > 0.0) {
            return String::new();
        }
        let now = self.iterations.len();
        let level = self.o.level(now);
        format!(
            "; scaled by {} it fits every drive limit: start cautiously with #{{first_scale: {}}} \
             (the ramp then brings it up to full level as the corrections learn the rig)",
            sig3(k),
            crate::rig::limits::sig5(start * level)
        )
    }

    /// Step "measure": η (eq. 6.11) and the RMS error per response channel.
    /// Against the desired responses at `level` (η is the same against the full desired
    /// responses of the response scaled up by 1 / level; the RMS error is at the played level).
    fn measure(&self, r: &Signals, level: f64) -> (Vec<f64>, Vec<f64>) {
        let ch_out = self.desired.channels();
        let mut etas = Vec::with_capacity(ch_out);
        let mut rms = Vec::with_capacity(ch_out);
        for i in 0..ch_out {
            let (d, y) = (self.desired.channel(i), r.channel(i));
            if level == 1.0 {
                let s: f64 = d.iter().zip(y).map(|(a, b)| (a - b).powi(2)).sum();
                etas.push(eta(d, y));
                rms.push((s / d.len().max(1) as f64).sqrt());
            } else {
                // at a lower level the dynamics scale, the transducers' offsets do not
                let z = self.offsets.get(i).copied().unwrap_or(0.0);
                let at: Vec<f64> = d.iter().map(|a| z + level * (a - z)).collect();
                let s: f64 = at.iter().zip(y).map(|(a, b)| (a - b).powi(2)).sum();
                etas.push(eta(&at, y));
                rms.push((s / d.len().max(1) as f64).sqrt());
            }
        }
        (etas, rms)
    }

    /// Steps "play", "measure" and "record" of one iteration: false when the loop must stop
    /// (a limit; the reason is in `stopped` and the events).
    fn iteration(
        &mut self,
        drive: &Signals,
        gain: Vec<f64>,
        from: Option<usize>,
        on_play: &mut OnPlay<'_>,
    ) -> Result<bool, IterateError> {
        let k = self.iterations.len();
        let level = self.o.level(k);
        let at = if level < 1.0 {
            format!(" at {} % of full level", sig3(100.0 * level))
        } else {
            String::new()
        };
        let what = if k == 0 {
            format!("iteration 0 (the linear solution{at})")
        } else {
            format!("iteration {k}{at}")
        };
        let scaled;
        let drive = if level < 1.0 {
            scaled = drive.scale(level).map_err(IterateError::from)?;
            &scaled
        } else {
            drive
        };
        match self.play(drive, &what)? {
            Play::Refused(why) => {
                self.stop(why);
                Ok(false)
            }
            Play::Done(d, r, stop, clipped) => {
                let (etas, rms) = self.measure(&r, level);
                let files = on_play(Some(k), &d, &r).map_err(IterateError::Invalid)?;
                if crate::progress::noted() {
                    let list =
                        |v: &[f64]| v.iter().map(|x| sig3(*x)).collect::<Vec<_>>().join(", ");
                    let mut line = format!("{what}: η [{}] %", list(&etas));
                    if !gain.is_empty() {
                        line.push_str(&format!(", gain [{}]", list(&gain)));
                    }
                    if let Some(f) = from.filter(|f| *f + 1 != k) {
                        line.push_str(&format!(", corrected from iteration {f}'s drive"));
                    }
                    if clipped > 0 {
                        line.push_str(&format!(
                            ", {} clipped",
                            crate::human::count(clipped, "drive sample", "drive samples")
                        ));
                    }
                    crate::progress::note("iterate", &line);
                }
                self.iterations.push(Iteration {
                    drive: Kept::Held(d),
                    response: Kept::Held(r),
                    eta: etas,
                    rms_error: rms,
                    gain,
                    from,
                    level,
                    clipped,
                });
                self.files.push(files);
                self.spill(k);
                match stop {
                    Some(why) => {
                        self.stop(why);
                        Ok(false)
                    }
                    None => Ok(true),
                }
            }
        }
    }

    /// Lets every play but `keep` go from memory when it can be read back.
    fn spill(&mut self, keep: usize) {
        for (k, (it, f)) in self.iterations.iter_mut().zip(&self.files).enumerate() {
            if let (true, Some([d, r])) = (k != keep, f) {
                it.drive = Kept::Filed(d.clone());
                it.response = Kept::Filed(r.clone());
            }
        }
    }

    /// Lets iteration `k`'s response go from memory when it can be read back.
    fn release_response(&mut self, k: usize) {
        if let (Some(it), Some(Some([_, r]))) = (self.iterations.get_mut(k), self.files.get(k)) {
            it.response = Kept::Filed(r.clone());
        }
    }

    /// Lets iteration `k`'s drive go from memory when it can be read back (true when it did).
    fn release_drive(&mut self, k: usize) -> bool {
        if let (Some(it), Some(Some([d, _]))) = (self.iterations.get_mut(k), self.files.get(k)) {
            it.drive = Kept::Filed(d.clone());
            return true;
        }
        false
    }

    /// Iteration `k`'s response in memory (read back if it was let go).
    fn hold_response(&mut self, k: usize) -> Result<(), IterateError> {
        let it = &mut self.iterations[k];
        if it.response.held().is_none() {
            it.response = Kept::Held(it.response.load()?);
        }
        Ok(())
    }

    /// Iteration `k`'s drive in memory (read back if it was let go).
    fn hold_drive(&mut self, k: usize) -> Result<(), IterateError> {
        let it = &mut self.iterations[k];
        if it.drive.held().is_none() {
            it.drive = Kept::Held(it.drive.load()?);
        }
        Ok(())
    }

    /// Iteration `k` with its drive and response in memory (read back if they were let go).
    fn hold(&mut self, k: usize) -> Result<(), IterateError> {
        self.hold_drive(k)?;
        self.hold_response(k)
    }

    /// The drive and response of iteration `k`, which `hold` put in memory.
    fn pair(&self, k: usize) -> Result<(&Signals, &Signals), IterateError> {
        let it = &self.iterations[k];
        match (it.drive.held(), it.response.held()) {
            (Some(d), Some(r)) => Ok((d, r)),
            _ => Err(IterateError::Invalid(format!(
                "iteration {k} is not in memory (the loop reads it back before it uses it)"
            ))),
        }
    }

    /// Ends the loop for a limit: the event names the play, the channel, the sample and the limit.
    fn stop(&mut self, why: String) {
        self.event(format!("stopped by a limit at {why}"));
        self.stopped = Some(why);
    }

    /// Records an event of the loop and tells it as it happens (`progress::note`).
    fn event(&mut self, line: String) {
        crate::progress::note("iterate", &line);
        self.events.push(line);
    }
}

/// Step "correct": the next drive, `Q(drive + gain · F(Δu))` where Δu is the inverse applied to
/// the response error of `cur` (norm-optimal ILC for an optimal inverse: under drive bounds the
/// correction is solved in the box less the drive it corrects), F the correction band filter and
/// Q the robustness filter; an optimal inverse's bounds then clip the result back into the box.
fn correct(
    lp: &mut Loop<'_>,
    current: &Inverse,
    base: usize,
    gain: &[f64],
    band: Option<(f64, f64)>,
) -> Result<Result<Signals, String>, IterateError> {
    let (desired, o, k) = (lp.desired, lp.o, lp.iterations.len());
    let inv_err =
        |e: crate::invert::InvertError| IterateError::Invalid(format!("the inverse: {e}"));
    // the drive is needed only once the correction is added to it (a bounded solve needs it
    // from the start): out of memory first when it can be read back, so that the desired
    // responses, the response and the error are the most the loop holds here
    let bounded = matches!(current.realisation(),
        crate::invert::Realisation::Optimal(opt) if !opt.options.bounds.is_empty());
    let released = !bounded && lp.release_drive(base);
    if released {
        lp.hold_response(base)?;
    } else {
        lp.hold(base)?;
    }
    let it = &lp.iterations[base];
    let missing = || IterateError::Invalid(format!("iteration {base} is not in memory"));
    let cur_response = it.response.held().cloned().ok_or_else(missing)?;
    let cur_drive = if released {
        None
    } else {
        Some(it.drive.held().cloned().ok_or_else(missing)?)
    };
    // a play at a level below full (a cautious start) is taken at full level: the drive and
    // the response scaled up by 1 / level, so that the correction is the full test's
    let level = it.level;
    let cur_response = if level < 1.0 {
        // the dynamics scaled up, the offsets (which do not scale) kept: z + (y − z) / level
        let z = lp.offsets.clone();
        cur_response.edit_channels(|c, x| {
            let o = z.get(c).copied().unwrap_or(0.0);
            x.iter_mut().for_each(|v| *v = o + (*v - o) / level);
        })
    } else {
        cur_response
    };
    let cur_drive = match cur_drive {
        Some(d) if level < 1.0 => Some(d.scale(1.0 / level).map_err(IterateError::from)?),
        d => d,
    };
    let err = desired.sub(&cur_response).map_err(IterateError::from)?;
    // the response is spent: out of memory for the solve when it can be read back
    drop(cur_response);
    lp.release_response(base);
    let raw = match current.realisation() {
        crate::invert::Realisation::Optimal(opt) => {
            let (d, solve) = match &cur_drive {
                Some(base) if bounded => opt.correction_for(&err, base),
                // the error's buffer becomes the correction (see `drives_owned`)
                _ => opt.drives_owned(err),
            }
            .map_err(inv_err)?;
            let chose = if opt.options.noise.is_empty() {
                String::new()
            } else {
                format!(", λ {:.3e} by the discrepancy principle", solve.lambda)
            };
            let grid = match solve.grid {
                Some((k, want)) => format!(
                    "; its symbol held at {k} lines by the memory budget (the slowest pole asks \
                     {want}): the drive between the ends may be off by a few per cent, which \
                     the next correction takes out"
                ),
                None => String::new(),
            };
            lp.events.push(if opt.options.max_cg == 0 {
                format!(
                    "correction {k}: the circulant solve (max_cg 0), its ends solved exactly in \
                     {} CG iterations{chose}{grid}",
                    solve.iterations
                )
            } else {
                format!(
                    "correction {k}: the optimal solve took {} products, relative {} {:.1e}{chose}{}",
                    solve.iterations,
                    if opt.options.bounds.is_empty() {
                        "residual"
                    } else {
                        "projected gradient"
                    },
                    solve.residual,
                    if solve.residual > opt.options.tol {
                        format!(
                            " — above tol {:e}: max_cg {} was reached (raise it, or lambda)",
                            opt.options.tol, opt.options.max_cg
                        )
                    } else {
                        String::new()
                    }
                )
            });
            d
        }
        _ => current.apply(&err, None).map_err(inv_err)?,
    };
    // next = drive + gain · F(Δu), in the correction's own buffer
    let corr = band_limit_owned(raw, band)?;
    // the drive read back for the sum only: it stays in its file (the next play holds the
    // desired responses, the next drive and its response, not this drive too)
    let cur_drive = match cur_drive {
        Some(d) => d,
        None if level < 1.0 => lp.iterations[base]
            .drive
            .load()?
            .scale(1.0 / level)
            .map_err(IterateError::from)?,
        None => lp.iterations[base].drive.load()?,
    };
    // step "proportion": the change against the drive it changes, before it exists
    let shrink = match step_shrink(
        &corr,
        &cur_drive,
        gain,
        &lp.iterations[base].eta,
        o.max_step,
    ) {
        Step::Whole => 1.0,
        Step::Shrunk(f, line) => {
            lp.events.push(format!("correction {k}: {line}"));
            f
        }
        Step::Refused(line) => return Ok(Err(format!("correction {k}: {line}"))),
    };
    let next = corr.edit_channels(|c, x| {
        let (d, g) = (cur_drive.channel(c), gain[c] * shrink);
        x.iter_mut().zip(d).for_each(|(v, a)| *v = a + g * *v);
    });
    let mut next = next
        .with_names(cur_drive.names().to_vec())
        .and_then(|n| n.with_units(cur_drive.units().to_vec()))
        .map_err(IterateError::from)?;
    drop(cur_drive);
    if let Some(q) = o.q_filter {
        next = butterworth_owned(next, q, 4)
            .map_err(|e| IterateError::Invalid(format!("the robustness filter Q: {e}")))?;
    }
    if let crate::invert::Realisation::Optimal(opt) = current.realisation() {
        // the filters may carry a bounded drive past its bounds: back into them
        let (clipped, moved) = opt.clip(&next).map_err(inv_err)?;
        if moved > 0 {
            lp.events.push(format!(
                "correction {k}: {moved} drive samples beyond the optimal inverse's bounds after \
                 the correction filters, clipped back to them"
            ));
            next = clipped;
        }
    }
    Ok(Ok(next))
}

/// What the proportion check made of a correction.
enum Step {
    /// In proportion: played as computed.
    Whole,
    /// Shrunk by the factor, with the line that says why.
    Shrunk(f64, String),
    /// Not played: the line says why.
    Refused(String),
}

/// The proportion check of a correction `corr` (before its gain) to the drive `drive` it
/// changes (`IterateOptions::max_step`): per drive the change γ·corr's RMS and peak against
/// the drive's (a drive at rest on a channel is measured against the largest drive's RMS and
/// peak), the worst of them against `max_step` × the largest η of the play corrected.
fn step_shrink(corr: &Signals, drive: &Signals, gain: &[f64], eta: &[f64], max_step: f64) -> Step {
    let eps = worst(eta) / 100.0;
    if !max_step.is_finite() || !eps.is_finite() {
        return Step::Whole;
    }
    let size = |x: &[f64]| {
        let ms = x.iter().map(|v| v * v).sum::<f64>() / x.len().max(1) as f64;
        (ms.sqrt(), x.iter().fold(0.0f64, |a, v| a.max(v.abs())))
    };
    let sizes: Vec<(f64, f64)> = (0..drive.channels())
        .map(|c| size(drive.channel(c)))
        .collect();
    let (rms_all, peak_all) = sizes
        .iter()
        .fold((0.0f64, 0.0f64), |(r, p), (a, b)| (r.max(*a), p.max(*b)));
    if peak_all == 0.0 {
        return Step::Whole;
    }
    let mut worst_ratio = (0.0f64, 0usize, "RMS", 0.0, 0.0);
    for (c, &(dr, dp)) in sizes.iter().enumerate().take(corr.channels()) {
        let (r, p) = size(corr.channel(c));
        let g = gain.get(c).copied().unwrap_or(1.0).abs();
        let (dr, dp) = (dr.max(1e-3 * rms_all), dp.max(1e-3 * peak_all));
        for (what, change, of) in [("RMS", g * r, dr), ("peak", g * p, dp)] {
            if change / of > worst_ratio.0 {
                worst_ratio = (change / of, c, what, change, of);
            }
        }
    }
    let (ratio, c, what, change, of) = worst_ratio;
    let allowed = (max_step * eps).min(MAX_CHANGE);
    if ratio <= allowed {
        return Step::Whole;
    }
    let f = allowed / ratio;
    let why = if max_step * eps <= MAX_CHANGE {
        format!("max_step {} allows {} ×", sig3(max_step), sig3(allowed))
    } else {
        "no correction may change a drive by more than its own size".to_string()
    };
    let said = format!(
        "the drive change is {} × the drive it corrects ({what} of `{}`: {} against {}) for a \
         largest η of {} % — out of proportion ({why})",
        sig3(ratio),
        drive.names().get(c).map(String::as_str).unwrap_or("?"),
        sig3(change),
        sig3(of),
        sig3(100.0 * eps)
    );
    if f < MIN_SHRINK {
        Step::Refused(format!(
            "{said}; shrinking it to {} % of itself would leave no correction, so it is not \
             played and the loop stops with its best drive — the inverse's correction does not \
             fit the error (check the model against the rig, or the solve's trace)",
            sig3(100.0 * f)
        ))
    } else {
        Step::Shrunk(
            f,
            format!("{said}: shrunk to {} % of itself", sig3(100.0 * f)),
        )
    }
}

/// Norm-optimal ILC decreases one fixed norm ‖e‖_W: without explicit weights, an optimal
/// inverse gets 1 / RMS of the desired responses per channel for every correction (not weights
/// from each error anew).
fn fixed_weights(
    inv: &Inverse,
    desired: &Signals,
    events: &mut Vec<String>,
) -> Result<Inverse, IterateError> {
    if let crate::invert::Realisation::Optimal(o) = inv.realisation() {
        if o.options.weights.is_empty() {
            let w: Vec<f64> = desired
                .rms()
                .iter()
                .map(|r| if *r > 0.0 { 1.0 / r } else { 0.0 })
                .collect();
            if w.iter().any(|v| *v > 0.0) {
                let fixed = inv
                    .with_optimal_weights(w.clone())
                    .map_err(|e| IterateError::Invalid(format!("the inverse: {e}")))?;
                events.push(format!(
                    "norm-optimal ILC: response weights fixed at 1 / RMS of the desired responses \
                     ({}) for every correction",
                    w.iter()
                        .map(|v| format!("{v:.4e}"))
                        .collect::<Vec<_>>()
                        .join(", ")
                ));
                return Ok(fixed);
            }
        }
    }
    Ok(inv.clone())
}

/// The record step: sees the drive (as played) and the response of iteration `k` — `None` for
/// the zero-drive play before iteration 0 — as soon as they are in (to write its files) and
/// says where they can be read back; an error stops the loop.
pub type OnPlay<'a> = dyn FnMut(Option<usize>, &Signals, &Signals) -> Result<Readback, String> + 'a;

/// Runs the loop: iteration 0 plays the linear solution `inv.apply(desired)`, then each
/// correction plays `Q(drive + gain · filter(inv.apply(desired − response)))` (Q only with
/// `q_filter`; an optimal inverse with bounds solves its correction in the box less the drive
/// it corrects, so that drive + correction keeps within them) until every channel's
/// η ≤ target or `max_iter` corrections. `on_play` sees every iteration as soon as it is played
/// (to write its files) and says where it can be read back; an error from it stops the loop.
/// Plays it can read back leave memory as soon as the loop has gone past them (see the module
/// header): the loop holds the desired responses, the zero-drive response, the latest play and
/// the correction's workspace, whatever the iteration count.
///
/// The steps, in order: check (`preflight`: everything knowable before the first play), play
/// (every drive through the loop's limits and the rig's; a violation ends the loop and the
/// history is returned with `stopped` saying why), measure (η, eq. 6.11), correct, guard (η grew:
/// back to the best drive, gain halved), re-identify (sec. 6.4.4) and record (`on_play`).
pub fn iterate(
    rig: &mut dyn Rig,
    inv: &Inverse,
    desired: &Signals,
    o: &IterateOptions,
    on_play: &mut OnPlay<'_>,
) -> Result<History, IterateError> {
    let gain0 = preflight(rig, inv, desired, o)?;
    let m = rig.inputs();
    let mut events = Vec::new();
    let band = match o.band {
        CorrectionBand::None => None,
        CorrectionBand::Given(lo, hi) => Some((lo, hi)),
        CorrectionBand::Auto => {
            let b = auto_band(desired);
            if b.is_none() {
                events.push(
                    "the record is too short to derive a correction band; corrections are not \
                     filtered"
                        .into(),
                );
            }
            b
        }
    };
    if let Some(q) = o.q_filter {
        events.push(format!(
            "robustness filter Q ({}): every corrected drive is Q(u + γ·Δu), zero-phase \
             Butterworth of order 4",
            describe_band(q)
        ));
    }
    let mut lp = Loop {
        rig,
        o,
        desired,
        events,
        iterations: Vec::new(),
        files: Vec::new(),
        stopped: None,
        offsets: Vec::new(),
    };
    // the rig's response to a zero drive, and where it can be read back
    let (zero_response, zero_files) = if o.zero_drive {
        let z = Signals::zeros(desired.fs(), m, desired.len()).map_err(IterateError::from)?;
        match lp.play(&z, "the zero drive")? {
            Play::Done(z, r, None, _) => {
                lp.offsets = r.mean();
                let files = on_play(None, &z, &r).map_err(IterateError::Invalid)?;
                (Some(r), files)
            }
            Play::Done(_, _, Some(why), _) | Play::Refused(why) => {
                lp.stop(why);
                return lp.finish(0, None, band, o.target);
            }
        }
    } else {
        (None, None)
    };
    let inv_err =
        |e: crate::invert::InvertError| IterateError::Invalid(format!("the inverse: {e}"));
    let target = match &zero_response {
        Some(z) => Inverse::about_zero(desired, z).map_err(inv_err)?,
        None => desired.clone(),
    };
    // from here the zero-drive response is needed only to re-identify and at the end: out of
    // memory (before the linear solution's solve) when it can be read back
    let zero = match (zero_response, zero_files) {
        (Some(_), Some([_, r])) => Some(Kept::Filed(r)),
        (z, _) => z.map(Kept::Held),
    };
    let drive0 = inv.apply_owned(target).map_err(inv_err)?;
    if !lp.iteration(&drive0, Vec::new(), None, on_play)? {
        return lp.finish(0, zero, band, o.target);
    }
    drop(drive0);
    let mut current = fixed_weights(inv, desired, &mut lp.events)?;
    let mut best = 0;
    let mut gain = gain0;
    let mut retries = 0;
    // the iteration the next correction starts from
    let mut base = 0;
    // `accumulate`: the model of the plays so far, and how many it has taken
    let mut plays_model: Option<crate::ident::ArxModel> = None;
    let mut learned = 0;
    // a cautious start's plays below full level come before max_iter's corrections
    let ramp = o.ramp_levels().len();
    while lp.iterations.len() <= o.max_iter + ramp {
        let full = lp.iterations[base].level >= 1.0;
        if full && worst(&lp.iterations[base].eta) <= o.target {
            lp.events
                .push(format!("target η ≤ {} % met at iteration {base}", o.target));
            break;
        }
        let k = lp.iterations.len();
        // step "re-identify"
        if let (Some(ro), true) = (
            &o.reidentify,
            (k - 1).is_multiple_of(o.reidentify_every.max(1)),
        ) {
            let z = zero.as_ref().map(Kept::load).transpose()?;
            // with `accumulate`, every play since the last re-identification joins the model
            let mut model = None;
            let mut failed = None;
            if o.accumulate {
                for j in learned..k {
                    lp.hold(j)?;
                    let (drive, response) = lp.pair(j)?;
                    let response = about_offset(response, z.as_ref())?;
                    let Some(ao) = ro.arx() else { break };
                    match accumulated(ao, plays_model.as_ref(), drive, &response) {
                        Ok(m) => plays_model = Some(m),
                        Err(e) => failed = Some(e),
                    }
                    if j != k - 1 {
                        lp.spill(k - 1);
                    }
                }
                learned = k;
                model = plays_model.clone();
            }
            lp.hold(k - 1)?;
            let (drive, response) = lp.pair(k - 1)?;
            let (new, line) = match failed {
                Some(e) => (
                    None,
                    format!(
                        "re-identification at iteration {} failed ({e}); the model stays",
                        k - 1
                    ),
                ),
                None => reidentified(ro, &current, drive, response, k - 1, z.as_ref(), model),
            };
            let line = if o.accumulate {
                format!(
                    "{line} [identified on {} so far, accumulated]",
                    crate::human::count(learned, "play", "plays")
                )
            } else {
                line
            };
            lp.event(line);
            if let Some(n) = new {
                current = n;
            }
        }
        // only the play the correction starts from stays in memory (the guard may have gone
        // back to an earlier one: the latest then leaves, so memory stays flat)
        lp.spill(base);
        let next = match correct(&mut lp, &current, base, &gain, band)? {
            Ok(next) => next,
            Err(why) => {
                lp.event(why);
                break;
            }
        };
        if !lp.iteration(&next, gain.clone(), Some(base), on_play)? {
            break;
        }
        // step "guard" (at full level: the ramp's plays go on up, each from the one before)
        if lp.iterations[k].level < 1.0 || lp.iterations[best].level < 1.0 {
            best = k;
            base = k;
        } else if worst(&lp.iterations[k].eta) > worst(&lp.iterations[best].eta) {
            if retries >= o.retries {
                lp.event(format!(
                    "η grew at iteration {k} and the gain has been halved {retries} times; \
                     stopping with iteration {best}'s drive"
                ));
                break;
            }
            retries += 1;
            gain.iter_mut().for_each(|g| *g *= 0.5);
            lp.event(format!(
                "η grew at iteration {k} (largest {} % against {} % at iteration {best}): \
                 back to iteration {best}'s drive, gain halved to [{}]",
                sig3(worst(&lp.iterations[k].eta)),
                sig3(worst(&lp.iterations[best].eta)),
                gain.iter().map(|g| sig3(*g)).collect::<Vec<_>>().join(", ")
            ));
            base = best;
        } else {
            best = k;
            base = k;
        }
    }
    if let Some(it) = lp.iterations.get(best).filter(|it| it.level < 1.0) {
        lp.event(format!(
            "the loop ended at {} % of full level: its drive is not the full test",
            sig3(100.0 * it.level)
        ));
    }
    if lp.stopped.is_none()
        && lp.iterations.len() > o.max_iter + ramp
        && worst(&lp.iterations[best].eta) > o.target
    {
        lp.event(format!(
            "stopped after {} correction{} with the largest η {} % above the target {} %",
            o.max_iter,
            if o.max_iter == 1 { "" } else { "s" },
            sig3(worst(&lp.iterations[best].eta)),
            o.target
        ));
    }
    lp.finish(best, zero, band, o.target)
}

impl Loop<'_> {
    fn finish(
        mut self,
        best: usize,
        zero_response: Option<Kept>,
        band: Option<(f64, f64)>,
        target: f64,
    ) -> Result<History, IterateError> {
        // the best of what was played (a limit may have ended the loop early)
        let best = if best < self.iterations.len() {
            best
        } else {
            (0..self.iterations.len())
                .min_by(|a, b| {
                    worst(&self.iterations[*a].eta).total_cmp(&worst(&self.iterations[*b].eta))
                })
                .unwrap_or(0)
        };
        // the best response in memory (what a report draws), read back if it was let go; the
        // best drive stays in its file when it has one (`result` reads it)
        if best < self.iterations.len() {
            self.spill(best);
            self.hold_response(best)?;
            self.release_drive(best);
        }
        Ok(History {
            iterations: self.iterations,
            best,
            events: self.events,
            zero_response,
            band,
            desired: self.desired.clone(),
            stopped: self.stopped,
            target,
        })
    }
}

/// One iteration of `iterate_concurrently`: the rig copy it plays (`Rig::fork`) and the desired
/// responses.
pub struct ForkedJob {
    /// Makes the rig copy, on the thread that plays it.
    pub rig: crate::rig::Fork,
    /// The desired responses of this iteration.
    pub desired: Signals,
}

/// What `iterate_concurrently` hands each play to: `(job, iteration, drive, response)` as
/// `OnPlay` does, from the thread that played it.
pub type OnForkedPlay<'a> =
    dyn Fn(usize, Option<usize>, &Signals, &Signals) -> Result<Readback, String> + Sync + 'a;

/// Iterates every job (`iterate`, the same inverse and options) on a rig copy of its own, up to
/// `threads` jobs at a time, each on a thread of its own taking the next job not yet begun.
/// Every job's plays depend on its rig copy and desired responses only, so the histories —
/// returned in the jobs' order — are the same bits whatever `threads` is. `done(j)` is called
/// on the calling thread as job `j` ends (for progress); `on_play` sees every play on the thread
/// that made it. Memory: `threads` iterations' working sets at once (see `iterate`).
pub fn iterate_concurrently(
    jobs: Vec<ForkedJob>,
    inv: &Inverse,
    o: &IterateOptions,
    threads: usize,
    on_play: &OnForkedPlay<'_>,
    done: &mut dyn FnMut(usize),
) -> Vec<Result<History, IterateError>> {
    let n = jobs.len();
    let slots: Vec<std::sync::Mutex<Option<ForkedJob>>> = jobs
        .into_iter()
        .map(|j| std::sync::Mutex::new(Some(j)))
        .collect();
    let next = std::sync::atomic::AtomicUsize::new(0);
    let mut out: Vec<Option<Result<History, IterateError>>> = (0..n).map(|_| None).collect();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::scope(|sc| {
        for _ in 0..threads.clamp(1, n.max(1)) {
            let (tx, slots, next) = (tx.clone(), &slots, &next);
            sc.spawn(move || loop {
                let j = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                if j >= n {
                    break;
                }
                let Some(job) = slots[j].lock().ok().and_then(|mut s| s.take()) else {
                    continue;
                };
                let mut rig = (job.rig)();
                let mut play = |k: Option<usize>, d: &Signals, r: &Signals| on_play(j, k, d, r);
                let h = iterate(rig.as_mut(), inv, &job.desired, o, &mut play);
                if tx.send((j, h)).is_err() {
                    break;
                }
            });
        }
        drop(tx);
        for (j, h) in rx {
            out[j] = Some(h);
            done(j);
        }
    });
    out.into_iter()
        .enumerate()
        .map(|(j, h)| {
            h.unwrap_or_else(|| {
                Err(IterateError::Invalid(format!(
                    "iteration {j} of those run side by side ended without a result"
                )))
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::excite::{random, Psd, RandomSpec};
    use crate::ident::{arx, tests::opts, Kind};
    use crate::invert::{auto, Source};
    use crate::linalg::Mat;
    use crate::model::StateSpace;
    use crate::rig::limits::Policy;
    use crate::rig::{mck, LinearRig, Quantity, RigError};

    fn m(rows: &[&[f64]]) -> Mat {
        Mat::from_rows(&rows.iter().map(|r| r.to_vec()).collect::<Vec<_>>()).unwrap()
    }

    fn forces(fs: f64, duration: f64, bands: [(f64, f64); 2], seed: u64) -> Signals {
        let one = |band, seed, name: &str| {
            random(&RandomSpec {
                channels: 1,
                fs,
                duration,
                band,
                rms: vec![10.0],
                psd: Psd::Flat,
                seed,
                fade: 2.0,
            })
            .unwrap()
            .with_names(vec![name.into()])
            .unwrap()
        };
        one(bands[0], seed, "f1")
            .stack(&one(bands[1], seed + 1, "f2"))
            .unwrap()
    }

    /// The m-c-k systems of eq. 7.14 (the model) and 7.16 (the "test rig"), displacements in mm.
    fn mck_pair(fs: f64) -> (StateSpace, StateSpace) {
        let model = mck(
            &m(&[&[1.0, 0.0], &[0.0, 2.0]]),
            &m(&[&[25.0, -10.0], &[-10.0, 60.0]]),
            &m(&[&[1100.0, -300.0], &[-300.0, 400.0]]),
            &[0, 1],
            Quantity::Displacement,
            1000.0,
            fs,
        )
        .unwrap();
        let rig = mck(
            &m(&[&[1.1, 0.0], &[0.0, 1.9]]),
            &m(&[&[27.0, -12.0], &[-12.0, 52.0]]),
            &m(&[&[1000.0, -250.0], &[-250.0, 370.0]]),
            &[0, 1],
            Quantity::Displacement,
            1000.0,
            fs,
        )
        .unwrap();
        (model, rig)
    }

    fn run(rig: &mut dyn Rig, inv: &Inverse, desired: &Signals, o: &IterateOptions) -> History {
        iterate(rig, inv, desired, o, &mut |_, _, _| Ok(None)).unwrap()
    }

    #[test]
    fn an_exact_model_needs_no_iteration() {
        let (model, _) = mck_pair(50.0);
        let desired = model
            .simulate(&forces(50.0, 40.0, [(0.1, 6.0), (0.05, 2.0)], 3))
            .unwrap();
        let inv = auto(&[Source::StateSpace(&model)]).unwrap();
        let mut rig = LinearRig::new(model.clone());
        let h = run(&mut rig, &inv, &desired, &IterateOptions::default());
        assert!(
            worst(&h.iterations[0].eta) < 1e-6,
            "{:?}",
            h.iterations[0].eta
        );
        assert_eq!(h.iterations.len(), 1, "{:?}", h.events);
        assert!(h.events.iter().any(|e| e.contains("met at iteration 0")));
    }

    /// Sec. 7.4: the inverse of a normal ARX model of order 2 identified on the model (sec.
    /// 7.4.1), the "test rig" and its desired responses (sec. 7.4.3), at 50 Hz.
    /// A rig whose responses carry a tone at the Nyquist frequency (`level` × each response's
    /// RMS): transducer noise where the model has no gain and its inverse a great deal.
    struct Nyquist {
        inner: LinearRig,
        level: f64,
    }
    impl Rig for Nyquist {
        fn describe(&self) -> String {
            "nyquist".into()
        }
        fn inputs(&self) -> usize {
            self.inner.inputs()
        }
        fn outputs(&self) -> usize {
            self.inner.outputs()
        }
        fn fs(&self) -> f64 {
            self.inner.fs()
        }
        fn play(&mut self, drive: &Signals) -> Result<Signals, RigError> {
            let y = self.inner.play(drive)?;
            let (rms, level) = (y.rms(), self.level);
            Ok(y.edit_channels(|c, x| {
                for (t, v) in x.iter_mut().enumerate() {
                    *v += if t % 2 == 0 { level } else { -level } * rms[c];
                }
            }))
        }
    }

    /// The proportion check (`max_step`, here 1): on sec. 7.4's pair with a Nyquist tone in
    /// the responses and no correction band, the inverse turns an error of a few per cent into
    /// a drive change larger than the drive, mostly at Nyquist. The change is shrunk to
    /// max_step × η (RMS and peak per drive, and says so); with max_step ∞ (no check) the
    /// whole change is played; one that would shrink below 5 % of
    /// itself is not played. (The check bounds what a play risks; the correction band — on by
    /// default — is what keeps such content out of a correction.)
    #[test]
    fn a_correction_out_of_proportion_to_the_error_is_shrunk_or_not_played() {
        let (inv, rig, desired) = sec_7_4_setup();
        let o = IterateOptions {
            max_iter: 1,
            target: 0.0,
            band: CorrectionBand::None,
            retries: 0,
            zero_drive: false,
            max_step: 1.0,
            ..Default::default()
        };
        let mut rig = Nyquist {
            inner: rig,
            level: 0.002,
        };
        let h = run(&mut rig, &inv, &desired, &o);
        assert_eq!(h.iterations.len(), 2, "{:?}", h.events);
        let line = h.events.iter().find(|e| e.contains("out of proportion"));
        assert!(
            line.is_some_and(|l| l.contains("shrunk to")),
            "{:?}",
            h.events
        );
        // the change played: within max_step × η of iteration 0 on every drive (RMS and peak)
        let eps = worst(&h.iterations[0].eta) / 100.0;
        let (d0, d1) = (h.drive(0).unwrap(), h.drive(1).unwrap());
        let rms = |x: &[f64]| (x.iter().map(|v| v * v).sum::<f64>() / x.len() as f64).sqrt();
        let peak = |x: &[f64]| x.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        for c in 0..d0.channels() {
            let ch: Vec<f64> = d1
                .channel(c)
                .iter()
                .zip(d0.channel(c))
                .map(|(a, b)| a - b)
                .collect();
            assert!(rms(&ch) <= eps * rms(d0.channel(c)) * (1.0 + 1e-9));
            assert!(peak(&ch) <= eps * peak(d0.channel(c)) * (1.0 + 1e-9));
        }
        // without the check the whole change is played
        let free = run(
            &mut rig,
            &inv,
            &desired,
            &IterateOptions {
                max_step: f64::INFINITY,
                ..o.clone()
            },
        );
        assert!(!free.events.iter().any(|e| e.contains("out of proportion")));
        let f1 = free.drive(1).unwrap();
        let biggest = (0..d0.channels())
            .map(|c| {
                let ch: Vec<f64> = f1
                    .channel(c)
                    .iter()
                    .zip(d0.channel(c))
                    .map(|(a, b)| a - b)
                    .collect();
                peak(&ch) / peak(d0.channel(c))
            })
            .fold(0.0f64, f64::max);
        assert!(biggest > eps, "{biggest} against {eps}");
        // a tone fifty times stronger asks a change that would have to shrink below 5 %
        rig.level = 0.1;
        let h = run(&mut rig, &inv, &desired, &o);
        assert_eq!(h.iterations.len(), 1, "{:?}", h.events);
        assert!(
            h.events.iter().any(|e| e.contains("is not played")),
            "{:?}",
            h.events
        );
    }

    fn sec_7_4_setup() -> (Inverse, LinearRig, Signals) {
        let fs = 50.0;
        let (model, rig_model) = mck_pair(fs);
        let u = forces(fs, 120.0, [(0.2, 20.0), (0.2, 20.0)], 11)
            .with_names(vec!["u1".into(), "u2".into()])
            .unwrap();
        let y = model.simulate(&u).unwrap();
        let set = arx(&u, &y, &opts(Kind::Normal, 2)).unwrap().equations();
        let inv = auto(&[Source::Arx(&set)]).unwrap();
        let mut rig = LinearRig::new(rig_model);
        let desired = rig
            .play(&forces(fs, 60.0, [(0.1, 6.0), (0.05, 2.0)], 21))
            .unwrap();
        (inv, rig, desired)
    }

    #[test]
    fn sec_7_4_the_m_c_k_pair_converges_monotonically() {
        let (inv, mut rig, desired) = sec_7_4_setup();
        assert_eq!(
            inv.method(),
            crate::invert::Method::ForwardInverse,
            "{:?}",
            inv.trace()
        );
        let o = IterateOptions {
            max_iter: 3,
            target: 0.0,
            ..Default::default()
        };
        let h = run(&mut rig, &inv, &desired, &o);
        let etas: Vec<f64> = h.iterations.iter().map(|i| worst(&i.eta)).collect();
        eprintln!(
            "η per iteration {:?}",
            h.iterations
                .iter()
                .map(|i| i.eta.clone())
                .collect::<Vec<_>>()
        );
        assert!(etas.windows(2).all(|w| w[1] < w[0]), "{etas:?}");
        assert!(etas[0] > 5.0, "{etas:?}");
        assert!(*etas.last().unwrap() < 0.5, "{etas:?}");
        assert_eq!(h.best, 3);
        assert_eq!(
            h.result().unwrap().unwrap().channel(0),
            h.drive(3).unwrap().channel(0)
        );
    }

    /// Iterations side by side on rig copies (sec. 7.4's rig with transducer noise): the
    /// histories are the same bits on 1, 2 and 3 threads and whichever jobs run beside one;
    /// copies with other streams draw other noise, and each converges as on the rig itself.
    #[test]
    fn iterations_side_by_side_do_not_depend_on_the_threads_or_their_neighbours() {
        let (inv, rig, _) = sec_7_4_setup();
        let rig = rig
            .with_transducers(crate::rig::Transducers {
                noise: vec![1e-3],
                quantisation: vec![],
                seed: 17,
            })
            .unwrap();
        let desired: Vec<Signals> = (0..4)
            .map(|k| {
                LinearRig::new(rig.model().clone())
                    .play(&forces(50.0, 30.0, [(0.1, 6.0), (0.05, 2.0)], 40 + k))
                    .unwrap()
            })
            .collect();
        let o = IterateOptions {
            max_iter: 2,
            target: 0.0,
            ..Default::default()
        };
        let side_by_side = |streams: &[u64], threads: usize| -> Vec<History> {
            let jobs = streams
                .iter()
                .map(|&k| ForkedJob {
                    rig: rig.fork(k).unwrap(),
                    desired: desired[k as usize].clone(),
                })
                .collect();
            let mut ended = Vec::new();
            let h =
                iterate_concurrently(jobs, &inv, &o, threads, &|_, _, _, _| Ok(None), &mut |j| {
                    ended.push(j)
                });
            ended.sort();
            assert_eq!(ended, (0..streams.len()).collect::<Vec<_>>());
            h.into_iter().map(|h| h.unwrap()).collect()
        };
        let bits = |h: &History| -> Vec<u64> {
            h.iterations
                .iter()
                .flat_map(|i| {
                    let d = i.drive.load().unwrap();
                    let r = i.response.load().unwrap();
                    d.data()
                        .iter()
                        .chain(r.data())
                        .map(|v| v.to_bits())
                        .collect::<Vec<_>>()
                })
                .collect()
        };
        let one = side_by_side(&[0, 1, 2, 3], 1);
        for threads in [2, 3] {
            let other = side_by_side(&[0, 1, 2, 3], threads);
            for (a, b) in one.iter().zip(&other) {
                assert!(bits(a) == bits(b), "{threads} threads differ from one");
            }
        }
        // job 2 alone, and after another job: the same as beside three others
        let alone = side_by_side(&[2], 2);
        let after = side_by_side(&[3, 2], 2);
        assert!(bits(&alone[0]) == bits(&one[2]) && bits(&after[1]) == bits(&one[2]));
        for h in &one {
            let etas: Vec<f64> = h.iterations.iter().map(|i| worst(&i.eta)).collect();
            // as sec. 7.4 on the rig itself: monotone, 18 % to below 1 % in two corrections
            assert!(
                etas.windows(2).all(|w| w[1] < w[0]) && *etas.last().unwrap() < 1.0,
                "{etas:?}"
            );
        }
        // two copies with other streams playing the same drive measure other noise
        let d = one[0].drive(0).unwrap();
        let mut a = (rig.fork(7).unwrap())();
        let mut b = (rig.fork(8).unwrap())();
        let (ya, yb) = (a.play(&d).unwrap(), b.play(&d).unwrap());
        let gap = ya
            .data()
            .iter()
            .zip(yb.data())
            .fold(0.0f64, |g, (p, q)| g.max((p - q).abs()));
        assert!(gap > 1e-4 && gap < 1e-2, "{gap}");
    }

    /// Re-identification on every play so far (`accumulate`): the loop converges as with the
    /// latest play alone, and each re-identification says how many plays it used (1, 2, 3);
    /// IV4 keeps nothing to add to and is refused before the first play.
    #[test]
    fn sec_7_4_reidentified_on_every_play_so_far() {
        let (inv, mut rig, desired) = sec_7_4_setup();
        let o = IterateOptions {
            max_iter: 3,
            target: 0.0,
            reidentify: Some(Reidentify::Arx(opts(Kind::Normal, 2))),
            accumulate: true,
            ..Default::default()
        };
        let h = run(&mut rig, &inv, &desired, &o);
        let etas: Vec<f64> = h.iterations.iter().map(|i| worst(&i.eta)).collect();
        assert!(etas.windows(2).all(|w| w[1] < w[0]), "{etas:?}");
        assert!(*etas.last().unwrap() < 0.05, "{etas:?} {:?}", h.events);
        for n in ["1 play so far", "2 plays so far", "3 plays so far"] {
            assert!(
                h.events.iter().any(|e| e.contains(n)),
                "{n}: {:?}",
                h.events
            );
        }
        let mut iv = o.clone();
        if let Some(Reidentify::Arx(r)) = iv.reidentify.as_mut() {
            r.method = crate::ident::Method::Iv4;
        }
        let e = preflight(&rig, &inv, &desired, &iv).unwrap_err();
        assert!(e.to_string().contains("give method \"ls\""), "{e}");
    }

    #[test]
    fn sec_7_4_with_reidentification() {
        let (inv, mut rig, desired) = sec_7_4_setup();
        let o = IterateOptions {
            max_iter: 3,
            target: 0.0,
            reidentify: Some(Reidentify::Arx(opts(Kind::Normal, 2))),
            ..Default::default()
        };
        let h = run(&mut rig, &inv, &desired, &o);
        let etas: Vec<f64> = h.iterations.iter().map(|i| worst(&i.eta)).collect();
        eprintln!("with re-identification: η {etas:?}");
        assert!(etas.windows(2).all(|w| w[1] < w[0]), "{etas:?}");
        assert!(*etas.last().unwrap() < 0.05, "{etas:?} {:?}", h.events);
        assert!(
            h.events
                .iter()
                .any(|e| e.starts_with("re-identified at iteration 0")),
            "{:?}",
            h.events
        );
    }

    /// Sec. 7.4's m-c-k pair with the optimal inverse of the model (norm-optimal ILC).
    fn optimal_setup() -> (Inverse, LinearRig, Signals) {
        let fs = 50.0;
        let (model, rig_model) = mck_pair(fs);
        let opt = crate::invert::optimal::OptimalInverse::new(
            &model,
            &crate::invert::optimal::OptimalOptions {
                lambda: 1e-4,
                tol: 1e-9,
                max_cg: 3000,
                ..Default::default()
            },
        )
        .unwrap();
        let inv = Inverse::from_optimal(opt, Vec::new());
        let mut rig = LinearRig::new(rig_model);
        let desired = rig
            .play(&forces(fs, 60.0, [(0.1, 6.0), (0.05, 2.0)], 21))
            .unwrap();
        (inv, rig, desired)
    }

    /// `model` with an unmodelled actuator resonance on every drive: the bilinear transform of
    /// ω₀² / (s² + 2ζω₀s + ω₀²) at `f0` Hz, unit gain at DC, in series before the model.
    fn with_resonance(model: &StateSpace, f0: f64, zeta: f64) -> StateSpace {
        let (n, mi, p) = (model.states(), model.inputs(), model.outputs());
        let fs = model.fs();
        // pre-warped bilinear biquad b(z)/a(z), a0 = 1
        let w = 2.0 * fs * (std::f64::consts::PI * f0 / fs).tan();
        let k = 2.0 * fs;
        let a0 = k * k + 2.0 * zeta * w * k + w * w;
        let b = [w * w / a0, 2.0 * w * w / a0, w * w / a0];
        let a = [
            (2.0 * w * w - 2.0 * k * k) / a0,
            (k * k - 2.0 * zeta * w * k + w * w) / a0,
        ];
        // the biquad in direct form II transposed: v = b0 u + s1; s1' = b1 u − a1 v + s2;
        // s2' = b2 u − a2 v, i.e. states s (2 per drive), output v = s1 + b0 u
        let na = n + 2 * mi;
        let mut phi = Mat::zeros(na, na);
        let mut gamma = Mat::zeros(na, mi);
        let mut c = Mat::zeros(p, na);
        let mut d = Mat::zeros(p, mi);
        for j in 0..mi {
            let (s1, s2) = (n + 2 * j, n + 2 * j + 1);
            phi.set(s1, s1, -a[0]);
            phi.set(s1, s2, 1.0);
            phi.set(s2, s1, -a[1]);
            gamma.set(s1, j, b[1] - a[0] * b[0]);
            gamma.set(s2, j, b[2] - a[1] * b[0]);
            // the model sees v_j = s1 + b0 u_j
            for i in 0..n {
                phi.set(i, s1, model.gamma().get(i, j));
                gamma.set(i, j, model.gamma().get(i, j) * b[0]);
            }
            for i in 0..p {
                c.set(i, s1, model.d().get(i, j));
                d.set(i, j, model.d().get(i, j) * b[0]);
            }
        }
        for i in 0..n {
            for j in 0..n {
                phi.set(i, j, model.phi().get(i, j));
            }
        }
        for i in 0..p {
            for j in 0..n {
                c.set(i, j, model.c().get(i, j));
            }
        }
        StateSpace::new(phi, gamma, c, d, fs).unwrap()
    }

    #[test]
    fn a_robustness_filter_keeps_norm_optimal_ilc_from_learning_where_the_model_is_wrong() {
        // the rig is the model behind an unmodelled actuator resonance at 15 Hz (ζ = 0.05):
        // below 8 Hz rig and model agree to a few degrees, but near 15 Hz |1 − G_rig L| ≈ 10 and
        // the plain norm-optimal loop multiplies the (small) error there every iteration; Q, a
        // zero-phase low-pass at 8 Hz above the desired band, keeps |Q (1 − G_rig L)| < 1
        let fs = 50.0;
        let (model, _) = mck_pair(fs);
        let mut rig = LinearRig::new(with_resonance(&model, 15.0, 0.05));
        let opt = crate::invert::optimal::OptimalInverse::new(
            &model,
            &crate::invert::optimal::OptimalOptions {
                lambda: 1e-6,
                tol: 1e-9,
                ..Default::default()
            },
        )
        .unwrap();
        let inv = Inverse::from_optimal(opt, Vec::new());
        // desired: the service load up to 6 Hz, plus 1 % broadband content to 20 Hz
        let broad = forces(fs, 60.0, [(0.1, 20.0), (0.1, 20.0)], 24)
            .scale(0.01)
            .unwrap();
        let f = forces(fs, 60.0, [(0.1, 6.0), (0.05, 2.0)], 23)
            .add(&broad)
            .unwrap();
        let desired = model.simulate(&f).unwrap();
        let plain = IterateOptions {
            max_iter: 10,
            target: 0.0,
            band: CorrectionBand::None,
            retries: 0,
            ..Default::default()
        };
        let h = run(&mut rig, &inv, &desired, &plain);
        let etas: Vec<f64> = h.iterations.iter().map(|i| worst(&i.eta)).collect();
        eprintln!("without Q: η {etas:?}");
        assert!(
            h.events.iter().any(|e| e.contains("η grew")),
            "{etas:?} {:?}",
            h.events
        );
        // the plain loop diverges: the error near 15 Hz multiplies until it dominates
        assert!(etas[etas.len() - 1] > 2.0 * etas[1], "{etas:?}");
        let q = Band::Low(8.0);
        let with_q = IterateOptions {
            q_filter: Some(q),
            ..plain.clone()
        };
        let hq = run(&mut rig, &inv, &desired, &with_q);
        let etas_q: Vec<f64> = hq.iterations.iter().map(|i| worst(&i.eta)).collect();
        eprintln!("with Q: η {etas_q:?}");
        assert!(hq.events.iter().any(|e| e.contains("robustness filter Q")));
        // a Q beyond the Nyquist frequency is refused before anything is played
        let bad = IterateOptions {
            q_filter: Some(Band::Low(30.0)),
            ..plain
        };
        let e = iterate(&mut rig, &inv, &desired, &bad, &mut |_, _, _| Ok(None))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("low-pass 30 Hz") && e.contains("Nyquist frequency 25 Hz"),
            "{e}"
        );
        // it converges where it learns and then settles: no iteration exceeds the best before
        // it by more than 5 % (a plateau where the loop stops, not growth)
        assert!(etas_q[1] < etas_q[0] && etas_q[2] < etas_q[1], "{etas_q:?}");
        for k in 1..etas_q.len() {
            let best = etas_q[..k].iter().fold(f64::INFINITY, |a, b| a.min(*b));
            assert!(etas_q[k] <= 1.05 * best, "iteration {k}: {etas_q:?}");
        }
        // what Q does not pass is not learned: the error floor is the desired content above it,
        // η(desired, Q desired), which the loop reaches
        let qd = crate::dsp::butterworth(&desired, q, 4).unwrap();
        let floor = (0..2)
            .map(|c| eta(desired.channel(c), qd.channel(c)))
            .fold(0.0, f64::max);
        let best = worst(&hq.iterations[hq.best].eta);
        eprintln!("floor {floor}, best {best}");
        assert!(
            best < 1.5 * floor && best > 0.5 * floor,
            "best {best} against floor {floor}"
        );
    }

    #[test]
    fn norm_optimal_ilc_converges_monotonically_on_a_mismatched_rig() {
        let (inv, mut rig, desired) = optimal_setup();
        let o = IterateOptions {
            max_iter: 4,
            target: 0.0,
            band: CorrectionBand::None,
            ..Default::default()
        };
        let h = run(&mut rig, &inv, &desired, &o);
        let etas: Vec<Vec<f64>> = h.iterations.iter().map(|i| i.eta.clone()).collect();
        for c in 0..2 {
            for w in etas.windows(2) {
                assert!(w[1][c] < w[0][c], "channel {c}: {etas:?}");
            }
        }
        assert!(worst(&etas[4]) < 0.5, "{etas:?}");
        // one norm for every correction: W from the desired responses, fixed
        assert!(
            h.events
                .iter()
                .any(|e| e.starts_with("norm-optimal ILC: response weights fixed")),
            "{:?}",
            h.events
        );
    }

    #[test]
    fn norm_optimal_ilc_keeps_every_corrected_drive_within_its_bounds() {
        let (free, mut rig, desired) = optimal_setup();
        let u0 = free.apply(&desired, None).unwrap();
        let peak = u0.data().iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let bound = 0.8 * peak;
        let (model, _) = mck_pair(50.0);
        let opt = crate::invert::optimal::OptimalInverse::new(
            &model,
            &crate::invert::optimal::OptimalOptions {
                lambda: 1e-4,
                bounds: vec![(-bound, bound)],
                tol: 1e-8,
                max_cg: 20000,
                ..Default::default()
            },
        )
        .unwrap();
        let inv = Inverse::from_optimal(opt, Vec::new());
        let o = IterateOptions {
            max_iter: 4,
            target: 0.0,
            band: CorrectionBand::None,
            ..Default::default()
        };
        let h = run(&mut rig, &inv, &desired, &o);
        let etas: Vec<f64> = h.iterations.iter().map(|i| worst(&i.eta)).collect();
        eprintln!("bounded ILC: η {etas:?}");
        let mut active = 0;
        for k in 0..h.iterations.len() {
            for v in h.drive(k).unwrap().data() {
                // the correction is solved in the box less the drive it corrects
                assert!(
                    v.abs() <= bound * (1.0 + 1e-9),
                    "iteration {k}: {v} beyond {bound}"
                );
                if (v.abs() - bound).abs() <= 1e-9 * bound {
                    active += 1;
                }
            }
        }
        assert!(active > 0, "the bounds were meant to bind");
        assert!(etas.windows(2).all(|w| w[1] <= w[0]), "{etas:?}");
        assert!(etas[4] < 0.5 * etas[0], "{etas:?}");
    }

    #[test]
    fn norm_optimal_ilc_keeps_the_optimal_route_when_it_reidentifies() {
        let (inv, mut rig, desired) = optimal_setup();
        let o = IterateOptions {
            max_iter: 3,
            target: 0.0,
            band: CorrectionBand::None,
            reidentify: Some(Reidentify::Arx(opts(Kind::Normal, 2))),
            ..Default::default()
        };
        let h = run(&mut rig, &inv, &desired, &o);
        assert!(
            h.events.iter().any(|e| e.contains("new optimal inverse")),
            "{:?}",
            h.events
        );
        let etas: Vec<f64> = h.iterations.iter().map(|i| worst(&i.eta)).collect();
        assert!(*etas.last().unwrap() < 0.05, "{etas:?}");
    }

    #[test]
    fn reidentification_every_second_correction() {
        let (inv, mut rig, desired) = sec_7_4_setup();
        let o = IterateOptions {
            max_iter: 4,
            target: 0.0,
            reidentify: Some(Reidentify::Arx(opts(Kind::Normal, 2))),
            reidentify_every: 2,
            ..Default::default()
        };
        let h = run(&mut rig, &inv, &desired, &o);
        let at: Vec<&String> = h
            .events
            .iter()
            .filter(|e| e.contains("re-identif"))
            .collect();
        // before corrections 0 and 2 only (the correction starting from iteration 0 and 2)
        assert_eq!(at.len(), 2, "{:?}", h.events);
        assert!(
            at[0].contains("iteration 0") && at[1].contains("iteration 2"),
            "{at:?}"
        );
    }

    /// A rig that records every drive it is asked to play.
    struct Recorder {
        inner: LinearRig,
        played: Vec<Signals>,
    }
    impl Rig for Recorder {
        fn describe(&self) -> String {
            "recorder".into()
        }
        fn inputs(&self) -> usize {
            self.inner.inputs()
        }
        fn outputs(&self) -> usize {
            self.inner.outputs()
        }
        fn fs(&self) -> f64 {
            self.inner.fs()
        }
        fn play(&mut self, drive: &Signals) -> Result<Signals, RigError> {
            self.played.push(drive.clone());
            self.inner.play(drive)
        }
    }

    #[test]
    fn an_over_limit_drive_is_never_played() {
        let (model, _) = mck_pair(50.0);
        let desired = model
            .simulate(&forces(50.0, 20.0, [(0.1, 6.0), (0.05, 2.0)], 3))
            .unwrap();
        let inv = auto(&[Source::StateSpace(&model)]).unwrap();
        let mut rec = Recorder {
            inner: LinearRig::new(model.clone()),
            played: Vec::new(),
        };
        let limit = 5.0; // N, well below the drives the desired responses need
        let o = IterateOptions {
            limits: Limits {
                peak: Some(vec![limit]),
                ..Default::default()
            },
            ..Default::default()
        };
        let h = iterate(&mut rec, &inv, &desired, &o, &mut |_, _, _| Ok(None)).unwrap();
        let why = h.stopped.clone().unwrap();
        assert!(
            why.starts_with("iteration 0 (the linear solution): drive `f")
                && why.contains("peak limit of 5")
                && why.contains("not played")
                && why.contains("at sample"),
            "{why}"
        );
        assert!(h.iterations.is_empty() && h.result().unwrap().is_none());
        assert!(h.events.last().unwrap().contains("stopped by a limit"));
        assert_eq!(rec.played.len(), 1, "only the zero drive was played");
        assert!(rec
            .played
            .iter()
            .all(|d| d.max_abs().iter().all(|v| *v <= limit)));
        // under "clip" the drives are clipped, played, and the events say so
        let o = IterateOptions {
            limits: Limits {
                peak: Some(vec![limit]),
                policy: Policy::Clip,
                ..Default::default()
            },
            max_iter: 1,
            ..Default::default()
        };
        let h = iterate(&mut rec, &inv, &desired, &o, &mut |_, _, _| Ok(None)).unwrap();
        assert!(rec
            .played
            .iter()
            .all(|d| d.max_abs().iter().all(|v| *v <= limit)));
        assert!(
            h.events.iter().any(|e| e.contains("clipped")),
            "{:?}",
            h.events
        );
        // a response limit stops the loop
        let o = IterateOptions {
            response_limits: Limits {
                peak: Some(vec![1e-3]),
                ..Default::default()
            },
            zero_drive: false,
            ..Default::default()
        };
        // desired responses beyond a response limit are found before the first play
        let before = rec.played.len();
        let e = iterate(&mut rec, &inv, &desired, &o, &mut |_, _, _| Ok(None)).unwrap_err();
        assert!(matches!(e, IterateError::Limit(_)), "{e:?}");
        assert!(
            e.to_string().contains("the desired response `z1` reaches")
                && e.to_string().contains("nothing was played"),
            "{e}"
        );
        assert_eq!(rec.played.len(), before);
        // a response limit the desired responses keep to, but the mismatched rig's response to
        // the linear solution does not: played, recorded, and the loop stops there
        let (_, rig_model) = mck_pair(50.0);
        let mut rec = Recorder {
            inner: LinearRig::new(rig_model),
            played: Vec::new(),
        };
        let o = IterateOptions {
            response_limits: Limits {
                peak: Some(desired.max_abs().iter().map(|p| p * 1.001).collect()),
                ..Default::default()
            },
            zero_drive: false,
            ..Default::default()
        };
        let h = iterate(&mut rec, &inv, &desired, &o, &mut |_, _, _| Ok(None)).unwrap();
        let why = h.stopped.clone().unwrap();
        assert!(
            why.contains("stopping") && why.starts_with("iteration 0"),
            "{why}"
        );
        assert_eq!(h.iterations.len(), 1);
        assert_eq!(rec.played.len(), 1);
    }

    /// A model with 0.45 of the rig's input gain: its inverse asks for about 2.2 times the
    /// drive that is needed, so that corrections with gain 2 overshoot about 4.4-fold and the
    /// error grows at the first correction. Returns its inverse, the rig's model and the
    /// desired responses.
    fn weak_model_setup() -> (Inverse, StateSpace, Signals) {
        let (model, rig_model) = mck_pair(50.0);
        let desired = rig_model
            .simulate(&forces(50.0, 20.0, [(0.1, 6.0), (0.05, 2.0)], 5))
            .unwrap();
        let weak = StateSpace::new(
            model.phi().clone(),
            model.gamma().scaled(0.45),
            model.c().clone(),
            model.d().clone(),
            50.0,
        )
        .unwrap();
        (
            auto(&[Source::StateSpace(&weak)]).unwrap(),
            rig_model,
            desired,
        )
    }

    #[test]
    fn a_growing_error_returns_to_the_best_drive_with_half_the_gain() {
        let (inv, rig_model, desired) = weak_model_setup();
        let mut rig = LinearRig::new(rig_model);
        let o = IterateOptions {
            gain: vec![2.0],
            max_iter: 8,
            target: 0.0,
            // the overshoot is what this test needs; the proportion check would shrink it
            max_step: f64::INFINITY,
            ..Default::default()
        };
        let h = run(&mut rig, &inv, &desired, &o);
        assert!(
            h.events.iter().any(|e| e.contains("gain halved")),
            "{:?}",
            h.events
        );
        // the first correction made the error grow (the overshoot the model was built for)
        assert!(worst(&h.iterations[1].eta) > worst(&h.iterations[0].eta));
        let best = worst(&h.iterations[h.best].eta);
        assert!(h.iterations.iter().all(|i| worst(&i.eta) >= best));
        assert!(best < worst(&h.iterations[0].eta));
        // with the proportion check (the default) the overshoot is never played: the first
        // correction, 2.4 × the drive, is shrunk to the drive's own size and η falls
        let checked = run(
            &mut rig,
            &inv,
            &desired,
            &IterateOptions {
                max_step: 1000.0,
                ..o
            },
        );
        assert!(
            checked
                .events
                .iter()
                .take(3)
                .any(|e| e.contains("more than its own size")),
            "{:?}",
            checked.events
        );
        assert!(worst(&checked.iterations[1].eta) < worst(&checked.iterations[0].eta));
    }

    /// With every play readable from a file, the loop keeps only the latest in memory, returns
    /// to a best drive it had let go (the guard) by reading it back, re-identifies on a pair
    /// it reads back, and ends with the same history, to the bit, as when everything stays in
    /// memory: the result and its response held, every other iteration a file.
    #[test]
    fn plays_read_back_from_their_files_give_the_same_history_to_the_bit() {
        let (inv, rig_model, desired) = weak_model_setup();
        let guarded = IterateOptions {
            gain: vec![2.0],
            max_iter: 6,
            target: 0.0,
            ..Default::default()
        };
        let reidentifying = IterateOptions {
            reidentify: Some(Reidentify::Arx(opts(Kind::Normal, 2))),
            reidentify_every: 2,
            gain: vec![0.8],
            ..guarded.clone()
        };
        for (o, event) in [
            (guarded, "gain halved"),
            (reidentifying, "re-identified at"),
        ] {
            same_history_from_files(&inv, &rig_model, &desired, &o, event);
        }
    }

    fn same_history_from_files(
        inv: &Inverse,
        rig_model: &StateSpace,
        desired: &Signals,
        o: &IterateOptions,
        event: &str,
    ) {
        let held = run(&mut LinearRig::new(rig_model.clone()), inv, desired, o);
        let d = tempfile::tempdir().unwrap();
        let mut seen = Vec::new();
        let filed = iterate(
            &mut LinearRig::new(rig_model.clone()),
            inv,
            desired,
            o,
            &mut |k, drive, response| {
                let files = [
                    d.path().join(format!("play_{k:?}_drive.sig")),
                    d.path().join(format!("play_{k:?}_response.sig")),
                ];
                for (f, sig) in files.iter().zip([drive, response]) {
                    std::fs::write(f, crate::rig::journal::encode(sig)).unwrap();
                }
                if k.is_some() {
                    seen.push(drive.clone());
                }
                Ok(Some(files))
            },
        )
        .unwrap();
        assert!(
            held.events.iter().any(|e| e.contains(event)),
            "{:?}",
            held.events
        );
        assert_eq!(filed.events, held.events);
        assert_eq!(filed.best, held.best);
        // the zero-drive response, let go after iteration 0, stays in its file and reads back
        // as it was played
        assert!(matches!(filed.zero_response, Some(Kept::Filed(_))));
        assert!(matches!(held.zero_response, Some(Kept::Held(_))));
        assert_eq!(
            filed.zero_response().unwrap().map(|z| z.data().to_vec()),
            held.zero_response().unwrap().map(|z| z.data().to_vec())
        );
        assert!(filed.zero_response().unwrap().is_some());
        assert_eq!(filed.iterations.len(), held.iterations.len());
        for (k, (a, b)) in filed.iterations.iter().zip(&held.iterations).enumerate() {
            assert_eq!(a.eta, b.eta, "iteration {k}");
            assert!(a.drive.held().is_none(), "iteration {k}");
            assert_eq!(
                a.response.held().is_some(),
                k == filed.best,
                "iteration {k}"
            );
            assert!(b.drive.held().is_some());
            assert_eq!(
                filed.drive(k).unwrap().data(),
                held.drive(k).unwrap().data()
            );
            assert_eq!(filed.drive(k).unwrap().data(), seen[k].data());
            assert_eq!(
                filed.response(k).unwrap().data(),
                held.response(k).unwrap().data()
            );
        }
        assert_eq!(
            filed.result().unwrap().unwrap().data(),
            held.result().unwrap().unwrap().data()
        );
        assert!(filed.best_response().is_some());
        assert!(filed
            .drive(99)
            .unwrap_err()
            .to_string()
            .contains("there are"));
    }
}

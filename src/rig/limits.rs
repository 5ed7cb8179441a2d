//! Safety limits (what a rig operator sets before software may drive hydraulics): per drive
//! channel a peak, an RMS and a rate of change — from rest to rest: the step from the rig's rest
//! position (0) to the first sample and from the last sample back to it count like any other —
//! checked before every play; per response channel a
//! peak and an RMS, checked after every play. Under the "abort" policy a drive that violates a
//! limit is refused and never reaches the rig; under "clip" a drive that starts or ends away from
//! rest is tapered in or out (a raised cosine, `taper_ends`: π·|x|/rate seconds, at least two
//! samples), then slew-rate limited, clamped and scaled to the limits, and every change is
//! reported as an event.
//!
//! `Guarded` puts limits on a rig itself, so that every play — excitation, zero drive, iteration,
//! anything a script plays — is checked; `as_played` gives the drive exactly as a rig's limits
//! would let it be played, so that a caller can record what really reached the actuators.

use super::{Channels, Rig, RigError, SharedRig};
use crate::signal::Signals;

/// What to do with a drive beyond a limit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Policy {
    /// Refuse it (the default).
    #[default]
    Abort,
    /// Bring it within the limits and record what was changed.
    Clip,
}

/// Tapers the start (`start`) or the end of `x` in from rest with a raised cosine,
/// w(k) = ½ (1 − cos(π k / L)) for k = 0 … L (w = 0 at the sample next to rest): L samples, where
/// the taper's own steepest step, π / (2L) of the largest |x| it covers, is half the rate limit's
/// `step` — the other half is left to the drive's own changes, and `slew_limit` takes what is
/// still too steep. L is at least 2 samples and at most half the record. Returns L.
pub fn taper_ends(x: &mut [f64], step: f64, start: bool) -> usize {
    let n = x.len();
    if n < 2 || step <= 0.0 {
        return 0;
    }
    let end = |k: usize| if start { k } else { n - 1 - k };
    let hi = (n / 2).max(2);
    let mut len = 2usize;
    // the largest |x| under the taper decides its length: grown until it covers it
    for _ in 0..8 {
        let peak = (0..len.min(n)).map(|k| x[end(k)].abs()).fold(0.0, f64::max);
        let want = ((std::f64::consts::PI * peak / step).ceil() as usize).clamp(2, hi);
        if want <= len {
            break;
        }
        len = want;
    }
    let len = len.min(hi);
    for k in 0..len {
        let w = 0.5 * (1.0 - (std::f64::consts::PI * k as f64 / len as f64).cos());
        x[end(k)] *= w;
    }
    len
}

/// Limits every step of `x` to `step`, from the rig's rest position (0) before the first sample
/// to it after the last: a forward pass from rest, then a backward pass to rest. Returns the
/// samples changed.
pub fn slew_limit(x: &mut [f64], step: f64) -> usize {
    let mut changed = vec![false; x.len()];
    let mut prev = 0.0;
    for (k, v) in x.iter_mut().enumerate() {
        let d = *v - prev;
        if d.abs() > step {
            *v = prev + step.copysign(d);
            changed[k] = true;
        }
        prev = *v;
    }
    let mut next = 0.0;
    for (k, v) in x.iter_mut().enumerate().rev() {
        let d = *v - next;
        if d.abs() > step {
            *v = next + step.copysign(d);
            changed[k] = true;
        }
        next = *v;
    }
    changed.iter().filter(|c| **c).count()
}

/// A limit was exceeded.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LimitError {
    /// What was wrong and, where it can be said, how to fix it.
    #[error("{0}")]
    Invalid(String),
    /// Building or combining signals failed.
    #[error(transparent)]
    Signal(#[from] crate::signal::SignalError),
}

/// Limits per channel (one value applies to every channel).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Limits {
    /// Largest |x|.
    pub peak: Option<Vec<f64>>,
    /// Largest RMS.
    pub rms: Option<Vec<f64>>,
    /// Largest |dx/dt|, units per second.
    pub rate: Option<Vec<f64>>,
    /// The drive policy (responses always abort).
    pub policy: Policy,
}

fn per_channel(
    v: &Option<Vec<f64>>,
    ch: usize,
    what: &str,
) -> Result<Option<Vec<f64>>, LimitError> {
    v.as_ref()
        .map(|v| crate::signal::per_channel(v, ch, &format!("{what} limits"), "channel"))
        .transpose()
        .map_err(LimitError::Invalid)
}

/// `v` with five significant digits, without trailing zeros (limit messages).
pub fn sig5(v: f64) -> String {
    if v == 0.0 || !v.is_finite() {
        return format!("{v}");
    }
    let mag = v.abs().log10().floor() as i32;
    if !(-4..6).contains(&mag) {
        return format!("{v:.4e}");
    }
    let decimals = (4 - mag).max(0) as usize;
    let t = format!("{v:.decimals$}");
    if t.contains('.') {
        t.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        t
    }
}

fn with_unit(v: f64, unit: &str) -> String {
    if unit.is_empty() {
        sig5(v)
    } else {
        format!("{} {unit}", sig5(v))
    }
}

fn rms(x: &[f64]) -> f64 {
    (x.iter().map(|v| v * v).sum::<f64>() / x.len().max(1) as f64).sqrt()
}

impl Limits {
    /// True when no limit is set.
    pub fn is_empty(&self) -> bool {
        self.peak.is_none() && self.rms.is_none() && self.rate.is_none()
    }

    /// Both sets of limits at once on `channels` channels: per channel the tighter of the two
    /// (the rig's and the iteration's limits both guard a play); the policy of `self`. A set
    /// whose length fits neither one nor `channels` values counts as none.
    pub fn and(&self, other: &Limits, channels: usize) -> Limits {
        let both = |a: &Option<Vec<f64>>, b: &Option<Vec<f64>>| -> Option<Vec<f64>> {
            let spread = |v: &Option<Vec<f64>>| {
                v.as_ref()
                    .and_then(|v| crate::signal::per_channel(v, channels, "", "").ok())
            };
            match (spread(a), spread(b)) {
                (Some(a), Some(b)) => Some(a.iter().zip(&b).map(|(x, y)| x.min(*y)).collect()),
                (a, b) => a.or(b),
            }
        };
        Limits {
            peak: both(&self.peak, &other.peak),
            rms: both(&self.rms, &other.rms),
            rate: both(&self.rate, &other.rate),
            policy: self.policy,
        }
    }

    /// Checks a drive before it is played. Returns the drive to play (changed only under
    /// "clip") and the events; under "abort" the first violation is an error naming the channel,
    /// the sample and the limit.
    pub fn check_drive(&self, drive: &Signals) -> Result<(Signals, Vec<String>), LimitError> {
        if self.is_empty() {
            return Ok((drive.clone(), Vec::new()));
        }
        let ch = drive.channels();
        let peak = per_channel(&self.peak, ch, "peak")?;
        let rmsl = per_channel(&self.rms, ch, "RMS")?;
        let rate = per_channel(&self.rate, ch, "rate")?;
        let fs = drive.fs();
        let mut events = Vec::new();
        // a new record only once a channel is changed: a drive within its limits is handed on
        // as it is (at lab size a play then holds one drive, not two)
        let mut data: Option<Vec<f64>> = None;
        for (c, x) in drive.iter_channels().enumerate() {
            let before = events.len();
            let name = &drive.names()[c];
            let unit = drive.units()[c].as_str();
            let per_s = if unit.is_empty() {
                "units/s".to_string()
            } else {
                format!("{unit}/s")
            };
            let mut y = x.to_vec();
            if let Some(r) = &rate {
                let step = r[c] / fs;
                let tol = step * (1.0 + 1e-12);
                let n = y.len();
                // from rest to rest: the rig stands at its rest position (0) before the first
                // sample and goes back to it after the last
                let first = y.first().copied().unwrap_or(0.0);
                let last = y.last().copied().unwrap_or(0.0);
                let worst = y
                    .windows(2)
                    .enumerate()
                    .map(|(k, w)| (k + 1, (w[1] - w[0]).abs()))
                    .fold((0, 0.0), |a, b| if b.1 > a.1 { b } else { a });
                let fix = "bring it in from rest and back (a fade, as excite::random's `fade`), \
                           or use the \"clip\" policy, which tapers it in and out";
                match self.policy {
                    Policy::Abort if first.abs() > tol => {
                        return Err(LimitError::Invalid(format!(
                            "drive `{name}` starts at {}, away from the rig's rest position 0: \
                             the step to its first sample is {} {per_s}, beyond its rate limit \
                             of {} {per_s}; the drive was not played — {fix}",
                            with_unit(first, unit),
                            sig5(first.abs() * fs),
                            sig5(r[c])
                        )))
                    }
                    Policy::Abort if worst.1 > tol => {
                        return Err(LimitError::Invalid(format!(
                            "drive `{name}` changes at {} {per_s} at sample {} (t = {:.4} s), \
                             beyond its rate limit of {} {per_s}; the drive was not played",
                            sig5(worst.1 * fs),
                            worst.0,
                            worst.0 as f64 / fs,
                            sig5(r[c])
                        )))
                    }
                    Policy::Abort if last.abs() > tol => {
                        return Err(LimitError::Invalid(format!(
                            "drive `{name}` ends at {}, away from the rig's rest position 0: the \
                             step back to rest after its last sample (t = {:.4} s) is {} \
                             {per_s}, beyond its rate limit of {} {per_s}; the drive was not \
                             played — {fix}",
                            with_unit(last, unit),
                            (n - 1) as f64 / fs,
                            sig5(last.abs() * fs),
                            sig5(r[c])
                        )))
                    }
                    Policy::Abort => {}
                    Policy::Clip => {
                        for (start, at, end, way) in
                            [(true, first, "starts", "in"), (false, last, "ends", "out")]
                        {
                            if at.abs() > tol {
                                let t = taper_ends(&mut y, step, start);
                                events.push(format!(
                                    "drive `{name}`: {end} at {} away from rest; tapered {way} \
                                     over {} s (raised cosine) to its rate limit of {} {per_s}",
                                    with_unit(at, unit),
                                    sig5(t as f64 / fs),
                                    sig5(r[c])
                                ));
                            }
                        }
                        let k = slew_limit(&mut y, step);
                        if k > 0 {
                            events.push(format!(
                                "drive `{name}`: {k} samples slew-rate limited to {} {per_s}",
                                sig5(r[c])
                            ));
                        }
                    }
                }
            }
            if let Some(p) = &peak {
                if let Some(k) = y.iter().position(|v| v.abs() > p[c]) {
                    match self.policy {
                        Policy::Abort => {
                            return Err(LimitError::Invalid(format!(
                                "drive `{name}` reaches {} at sample {k} (t = {:.4} s), beyond its \
                                 peak limit of {}; the drive was not played",
                                with_unit(y[k], unit),
                                k as f64 / fs,
                                with_unit(p[c], unit)
                            )))
                        }
                        Policy::Clip => {
                            let n = y.iter().filter(|v| v.abs() > p[c]).count();
                            y.iter_mut().for_each(|v| *v = v.clamp(-p[c], p[c]));
                            events.push(format!(
                                "drive `{name}`: {} clipped to ±{}",
                                crate::human::count(n, "sample", "samples"),
                                with_unit(p[c], unit)
                            ));
                        }
                    }
                }
            }
            if let Some(r) = &rmsl {
                let now = rms(&y);
                if now > r[c] {
                    match self.policy {
                        Policy::Abort => {
                            return Err(LimitError::Invalid(format!(
                                "drive `{name}` has RMS {}, beyond its RMS limit of {}; the \
                                 drive was not played",
                                with_unit(now, unit),
                                with_unit(r[c], unit)
                            )))
                        }
                        Policy::Clip => {
                            let k = r[c] / now;
                            y.iter_mut().for_each(|v| *v *= k);
                            events.push(format!(
                                "drive `{name}`: scaled by {k:.4} to its RMS limit of {}",
                                with_unit(r[c], unit)
                            ));
                        }
                    }
                }
            }
            match (&mut data, events.len() > before) {
                (Some(d), _) => d.extend(y),
                (None, true) => {
                    let mut d = Vec::with_capacity(ch * drive.len());
                    drive
                        .iter_channels()
                        .take(c)
                        .for_each(|u| d.extend_from_slice(u));
                    d.extend(y);
                    data = Some(d);
                }
                (None, false) => {}
            }
        }
        let Some(data) = data else {
            return Ok((drive.clone(), events));
        };
        let out =
            Signals::from_channel_major(fs, drive.names().to_vec(), drive.units().to_vec(), data)
                .map_err(LimitError::from)?;
        Ok((out, events))
    }

    /// The largest factor k ≤ 1 such that k · `drive` is within these limits — peak, RMS and
    /// rate from rest to rest all scale with k (None without limits, or when they cannot be
    /// compared with the drive's channels). What an "abort" refusal offers as a cautious start.
    pub fn fitting_scale(&self, drive: &Signals) -> Option<f64> {
        if self.is_empty() {
            return None;
        }
        let ch = drive.channels();
        let peak = per_channel(&self.peak, ch, "peak").ok()?;
        let rmsl = per_channel(&self.rms, ch, "RMS").ok()?;
        let rate = per_channel(&self.rate, ch, "rate").ok()?;
        let fs = drive.fs();
        let mut k = 1.0f64;
        let mut fit = |limit: f64, value: f64| {
            if value > 0.0 {
                k = k.min(limit / value);
            }
        };
        for (c, x) in drive.iter_channels().enumerate() {
            if let Some(p) = &peak {
                fit(p[c], x.iter().fold(0.0, |a, v| a.max(v.abs())));
            }
            if let Some(r) = &rmsl {
                fit(r[c], rms(x));
            }
            if let Some(r) = &rate {
                let inner = x.windows(2).fold(0.0f64, |a, w| a.max((w[1] - w[0]).abs()));
                let ends = x
                    .first()
                    .map_or(0.0, |v| v.abs())
                    .max(x.last().map_or(0.0, |v| v.abs()));
                fit(r[c], inner.max(ends) * fs);
            }
        }
        Some(k.max(0.0))
    }

    /// Checks a response after a play: peak and RMS limits (the policy does not apply — a
    /// response beyond its limits always stops).
    pub fn check_response(&self, response: &Signals) -> Result<(), LimitError> {
        match self.first_excess(response, "")? {
            None => Ok(()),
            Some(Excess::Peak {
                name,
                at,
                value,
                limit,
            }) => Err(LimitError::Invalid(format!(
                "response `{name}` reached {value} at {at}, beyond its peak limit of {limit}; \
                 stopping"
            ))),
            Some(Excess::Rms { name, value, limit }) => Err(LimitError::Invalid(format!(
                "response `{name}` has RMS {value}, beyond its RMS limit of {limit}; stopping"
            ))),
        }
    }

    /// The first channel of `sig` beyond its peak or RMS limit (peaks first, channel by
    /// channel), with values in the channel's unit; `label` names the limits in a count error.
    fn first_excess(&self, sig: &Signals, label: &str) -> Result<Option<Excess>, LimitError> {
        let ch = sig.channels();
        let peak = per_channel(&self.peak, ch, &format!("{label}peak"))?;
        let rmsl = per_channel(&self.rms, ch, &format!("{label}RMS"))?;
        for (c, x) in sig.iter_channels().enumerate() {
            let name = sig.names()[c].clone();
            let unit = sig.units()[c].as_str();
            if let Some(p) = &peak {
                if let Some(k) = x.iter().position(|v| v.abs() > p[c]) {
                    return Ok(Some(Excess::Peak {
                        name,
                        at: format!("sample {k} (t = {:.4} s)", k as f64 / sig.fs()),
                        value: with_unit(x[k], unit),
                        limit: with_unit(p[c], unit),
                    }));
                }
            }
            if let Some(r) = &rmsl {
                let now = rms(x);
                if now > r[c] {
                    return Ok(Some(Excess::Rms {
                        name,
                        value: with_unit(now, unit),
                        limit: with_unit(r[c], unit),
                    }));
                }
            }
        }
        Ok(None)
    }
}

/// A channel beyond its peak or RMS limit, values formatted in its unit.
enum Excess {
    Peak {
        name: String,
        at: String,
        value: String,
        limit: String,
    },
    Rms {
        name: String,
        value: String,
        limit: String,
    },
}

/// The limits a rig carries: on every drive before it is played, on every response after.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RigLimits {
    /// Peak, RMS and rate per drive channel, and the policy.
    pub drive: Limits,
    /// Peak and RMS per response channel (always abort).
    pub response: Limits,
}

impl RigLimits {
    /// True when no limit is set.
    pub fn is_empty(&self) -> bool {
        self.drive.is_empty() && self.response.is_empty()
    }

    /// Checks the limits against the rig's channels (one value, or one per channel; positive).
    pub fn check(&self, inputs: &Channels, outputs: &Channels) -> Result<(), LimitError> {
        for (l, ch, what) in [
            (&self.drive, inputs, "drive"),
            (&self.response, outputs, "response"),
        ] {
            for (key, v) in [("peak", &l.peak), ("rms", &l.rms), ("rate", &l.rate)] {
                let Some(v) = v else { continue };
                per_channel(&Some(v.clone()), ch.len(), &format!("{what} {key}"))?;
                if let Some(bad) = v.iter().position(|x| x.is_nan() || *x <= 0.0) {
                    return Err(LimitError::Invalid(format!(
                        "the {what} {key} limit of `{}` is {}; limits must be positive (leave a \
                         channel out to set no limit on it)",
                        ch.names.get(bad).map_or("every channel", |n| n.as_str()),
                        v[bad]
                    )));
                }
            }
        }
        Ok(())
    }

    /// Checks that desired responses can be reached within the response limits: a desired peak
    /// or RMS beyond its limit would stop the iteration at the play that reproduces it.
    pub fn check_desired(&self, desired: &Signals) -> Result<(), LimitError> {
        match self.response.first_excess(desired, "response ")? {
            None => Ok(()),
            Some(Excess::Peak {
                name,
                at,
                value,
                limit,
            }) => Err(LimitError::Invalid(format!(
                "the desired response `{name}` reaches {value} at {at}, beyond the rig's \
                 response peak limit of {limit}: the iteration would stop at the play that \
                 reproduces it; raise the limit or scale the desired responses (nothing was \
                 played)"
            ))),
            Some(Excess::Rms { name, value, limit }) => Err(LimitError::Invalid(format!(
                "the desired response `{name}` has RMS {value}, beyond the rig's response RMS \
                 limit of {limit}; raise the limit or scale the desired responses (nothing was \
                 played)"
            ))),
        }
    }

    /// One line per channel with a limit, for the run log and the report.
    pub fn describe(&self, inputs: &Channels, outputs: &Channels) -> Vec<String> {
        let mut out = Vec::new();
        for (l, ch, what) in [
            (&self.drive, inputs, "drive"),
            (&self.response, outputs, "response"),
        ] {
            // limits of another channel count than the rig's are refused by `check`; here
            // they show as none
            let (peak, rms, rate) = (
                per_channel(&l.peak, ch.len(), "").ok().flatten(),
                per_channel(&l.rms, ch.len(), "").ok().flatten(),
                per_channel(&l.rate, ch.len(), "").ok().flatten(),
            );
            for c in 0..ch.len() {
                let unit = ch.units.get(c).map_or("", |u| u.as_str());
                let mut parts = Vec::new();
                let at = |v: &Option<Vec<f64>>| v.as_ref().map(|v| v[c]).filter(|x| x.is_finite());
                if let Some(p) = at(&peak) {
                    parts.push(format!("peak ±{}", with_unit(p, unit)));
                }
                if let Some(r) = at(&rms) {
                    parts.push(format!("RMS {}", with_unit(r, unit)));
                }
                if let Some(r) = at(&rate) {
                    parts.push(format!(
                        "rate {} {}/s",
                        sig5(r),
                        if unit.is_empty() { "units" } else { unit }
                    ));
                }
                if !parts.is_empty() {
                    out.push(format!("{what} `{}`: {}", ch.names[c], parts.join(", ")));
                }
            }
        }
        if !self.drive.is_empty() {
            out.push(format!(
                "drive policy: {}",
                match self.drive.policy {
                    Policy::Abort => "abort (an over-limit drive is never played)",
                    Policy::Clip => "clip (over-limit drives are brought within and played)",
                }
            ));
        }
        out
    }
}

/// The drive exactly as `rig` would play it: named after its actuators (their units where the
/// drive has none) and brought within its drive limits under "clip"; under "abort" a violation
/// is an error (`RigError::limit`) and nothing may be played. Returns the events of clipping.
pub fn as_played(rig: &dyn Rig, drive: &Signals) -> Result<(Signals, Vec<String>), RigError> {
    if drive.channels() != rig.inputs() || drive.fs() != rig.fs() {
        return Err(RigError::new(format!(
            "the rig takes {} drives ({}) at {} Hz, not {} channels at {} Hz{}",
            rig.inputs(),
            rig.input_channels().names.join(", "),
            rig.fs(),
            drive.channels(),
            drive.fs(),
            if drive.fs() != rig.fs() && drive.channels() == rig.inputs() {
                format!("; resample it first: `.resample({})`", rig.fs())
            } else {
                String::new()
            }
        )));
    }
    let named = rig.input_channels().apply(drive)?;
    match rig.limits() {
        None => Ok((named, Vec::new())),
        Some(l) => l
            .drive
            .check_drive(&named)
            .map_err(|e| RigError::limit(e.to_string())),
    }
}

/// A new rig: `rig` behind `limits`. `rig` itself is unchanged (a handle to it still plays
/// without these limits) and both are one physical rig — the plays of either count on the same
/// rig, so exchange files and play numbers follow on. A rig that has limits already is refused.
pub fn guarded(rig: &SharedRig, limits: RigLimits) -> Result<SharedRig, RigError> {
    let g = Guarded::new(rig.clone(), limits)?;
    Ok(std::rc::Rc::new(std::cell::RefCell::new(Box::new(g))))
}

/// A rig with limits: every drive is checked (and under "clip" brought within) before it is
/// played, every response after.
pub struct Guarded {
    inner: SharedRig,
    limits: RigLimits,
    events: Vec<String>,
}

impl Guarded {
    /// `inner` behind `limits`, checked against its channels. A rig that has limits already is
    /// refused: all limits are given at once, so that one set is in force.
    pub fn new(inner: SharedRig, limits: RigLimits) -> Result<Self, RigError> {
        {
            let r = inner.borrow();
            if let Some(old) = r.limits() {
                return Err(RigError::new(format!(
                    "this rig has limits already ({}); give every limit in one with_limits call \
                     on the rig without limits",
                    old.describe(&r.input_channels(), &r.output_channels())
                        .join("; ")
                )));
            }
            limits
                .check(&r.input_channels(), &r.output_channels())
                .map_err(|e| RigError::new(e.to_string()))?;
        }
        Ok(Guarded {
            inner,
            limits,
            events: Vec::new(),
        })
    }
}

impl Rig for Guarded {
    super::delegate_to_inner!();
    fn describe(&self) -> String {
        let r = self.inner.borrow();
        format!("{}, with limits", r.describe())
    }
    fn limits(&self) -> Option<&RigLimits> {
        Some(&self.limits)
    }
    fn play(&mut self, drive: &Signals) -> Result<Signals, RigError> {
        let (d, ev) = as_played(self, drive)?;
        self.events.extend(ev);
        let r = self.inner.borrow_mut().play(&d)?;
        self.limits
            .response
            .check_response(&r)
            .map_err(|e| RigError::limit(e.to_string()))?;
        Ok(r)
    }
    fn take_events(&mut self) -> Vec<String> {
        let mut v = std::mem::take(&mut self.events);
        v.extend(self.inner.borrow_mut().take_events());
        v
    }
    fn fork(&self, stream: u64) -> Option<super::Fork> {
        let inner = self.inner.borrow().fork(stream)?;
        let limits = self.limits.clone();
        Some(Box::new(move || {
            // the limits were checked against these channels when this rig was given them
            Box::new(Guarded {
                inner: std::rc::Rc::new(std::cell::RefCell::new(inner())),
                limits,
                events: Vec::new(),
            })
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sig(x: Vec<f64>) -> Signals {
        Signals::from_channels(100.0, vec![x], None).unwrap()
    }

    #[test]
    fn abort_names_the_sample_and_clip_brings_the_drive_within() {
        let l = Limits {
            peak: Some(vec![1.0]),
            rate: Some(vec![50.0]),
            ..Default::default()
        };
        let ok = sig(vec![0.0, 0.3, 0.6, 0.9, 0.4]);
        assert_eq!(l.check_drive(&ok).unwrap().0.channel(0), ok.channel(0));
        let e = l
            .check_drive(&sig(vec![0.0, 0.4, 0.8, 1.2, 0.8, 0.4, 0.0]))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("sample 3") && e.contains("peak limit of 1"),
            "{e}"
        );
        let e = l.check_drive(&sig(vec![0.0, 0.9])).unwrap_err().to_string();
        assert!(e.contains("rate limit of 50"), "{e}");
        let clip = Limits {
            policy: Policy::Clip,
            rms: Some(vec![0.5]),
            ..l
        };
        let (y, ev) = clip
            .check_drive(&sig(vec![0.0, 2.0, 2.0, 2.0, -2.0]))
            .unwrap();
        assert!(y
            .channel(0)
            .windows(2)
            .all(|w| (w[1] - w[0]).abs() <= 0.5 + 1e-12));
        assert!(y.channel(0).last().unwrap().abs() <= 0.5 + 1e-12);
        assert!(y.channel(0).iter().all(|v| v.abs() <= 1.0));
        assert!(rms(y.channel(0)) <= 0.5 + 1e-12);
        // tapered out (it ended at -2), slew-rate limited (which keeps it within the peak, at
        // most 2 steps of 0.5 from rest), scaled
        assert_eq!(ev.len(), 3, "{ev:?}");
        let resp = Limits {
            peak: Some(vec![1.0]),
            ..Default::default()
        };
        assert!(resp
            .check_response(&sig(vec![0.0, 1.5]))
            .unwrap_err()
            .to_string()
            .contains("stopping"));
        assert!(Limits {
            peak: Some(vec![1.0, 2.0, 3.0]),
            ..Default::default()
        }
        .check_drive(&ok)
        .is_err());
    }

    /// The rate limit holds from rest to rest: the step from 0 to the first sample and from the
    /// last back to 0 count; "abort" names them, "clip" tapers the drive in and out.
    #[test]
    fn the_rate_limit_counts_the_steps_from_and_to_rest() {
        let l = Limits {
            rate: Some(vec![100.0]),
            ..Default::default()
        };
        // at 100 Hz a first sample of 2.9 is a step of 290 /s from rest
        let mut x: Vec<f64> = (0..400)
            .map(|k| 2.9 + 0.5 * (k as f64 * 0.05).sin())
            .collect();
        let e = l.check_drive(&sig(x.clone())).unwrap_err().to_string();
        assert!(
            e.contains("starts at 2.9") && e.contains("290 units/s") && e.contains("rest"),
            "{e}"
        );
        // in from rest, but left away from it
        let ramp = taper_ends(&mut x, 1.0, true);
        assert!(ramp >= 2 && x[0] == 0.0);
        let e = l.check_drive(&sig(x.clone())).unwrap_err().to_string();
        assert!(e.contains("ends at") && e.contains("back to rest"), "{e}");
        let clip = Limits {
            policy: Policy::Clip,
            ..l.clone()
        };
        let raw: Vec<f64> = (0..400)
            .map(|k| 2.9 + 0.5 * (k as f64 * 0.05).sin())
            .collect();
        let (y, ev) = clip.check_drive(&sig(raw.clone())).unwrap();
        let y = y.channel(0);
        let step = 1.0 + 1e-12;
        assert!(y[0].abs() <= step && y[399].abs() <= step);
        assert!(y.windows(2).all(|w| (w[1] - w[0]).abs() <= step));
        assert!(ev.iter().any(|e| e.contains("tapered in over")), "{ev:?}");
        assert!(ev.iter().any(|e| e.contains("tapered out over")), "{ev:?}");
        // a taper, not a cut: the middle is untouched, and the ends follow a smooth ramp (no
        // sample is left by the slew-rate limiter)
        assert_eq!(&y[100..300], &raw[100..300]);
        assert!(
            !ev.iter().any(|e| e.contains("slew-rate limited")),
            "{ev:?}"
        );
        // the taper is π·|x|/rate long: about 0.1 s for 3.4 at 100 /s
        let t: f64 = ev
            .iter()
            .find(|e| e.contains("tapered in"))
            .and_then(|e| e.split("over ").nth(1))
            .and_then(|r| r.split(' ').next())
            .and_then(|v| v.parse().ok())
            .unwrap();
        assert!((0.09..0.12).contains(&t), "{t}");
        // within the limits from rest to rest: handed on as it is
        let fine = sig(vec![0.0, 0.5, 0.9, 0.5, 0.0]);
        assert_eq!(
            clip.check_drive(&fine).unwrap().0.channel(0),
            fine.channel(0)
        );
    }

    /// A drive within its limits is handed on in its own buffer (no second record at lab
    /// size); one channel clipped makes a new record with the other channels as they were.
    #[test]
    fn only_a_changed_drive_is_copied() {
        let l = Limits {
            peak: Some(vec![1.0]),
            policy: Policy::Clip,
            ..Default::default()
        };
        let two = |b: Vec<f64>| {
            Signals::from_channels(100.0, vec![vec![0.5, -0.5, 0.25], b], None).unwrap()
        };
        let ok = two(vec![0.1, 0.2, 0.3]);
        let (y, ev) = l.check_drive(&ok).unwrap();
        assert!(ev.is_empty());
        assert_eq!(y.data().as_ptr(), ok.data().as_ptr());
        for (late, want) in [(true, [0.1, 1.0, -1.0]), (false, [0.1, 0.2, 0.3])] {
            let d = if late {
                two(vec![0.1, 3.0, -2.0])
            } else {
                Signals::from_channels(100.0, vec![vec![0.5, 4.0, 0.25], vec![0.1, 0.2, 0.3]], None)
                    .unwrap()
            };
            let (y, ev) = l.check_drive(&d).unwrap();
            assert_eq!(ev.len(), 1, "{ev:?}");
            assert_ne!(y.data().as_ptr(), d.data().as_ptr());
            assert_eq!(y.channel(1), &want);
            assert_eq!(
                y.channel(0),
                if late {
                    &[0.5, -0.5, 0.25]
                } else {
                    &[0.5, 1.0, 0.25]
                }
            );
            assert_eq!(y.names(), d.names());
        }
    }

    #[test]
    fn guarded_gives_a_new_rig_and_leaves_the_old_one() {
        let m = crate::model::StateSpace::new(
            crate::linalg::Mat::from_rows(&[vec![0.5]]).unwrap(),
            crate::linalg::Mat::from_rows(&[vec![1.0]]).unwrap(),
            crate::linalg::Mat::from_rows(&[vec![1.0]]).unwrap(),
            crate::linalg::Mat::from_rows(&[vec![0.0]]).unwrap(),
            100.0,
        )
        .unwrap();
        let rig: SharedRig = std::rc::Rc::new(std::cell::RefCell::new(Box::new(
            crate::rig::LinearRig::new(m),
        )));
        let limits = |p: f64| RigLimits {
            drive: Limits {
                peak: Some(vec![p]),
                ..Default::default()
            },
            response: Limits::default(),
        };
        let tight = guarded(&rig, limits(1.0)).unwrap();
        let loose = guarded(&rig, limits(10.0)).unwrap();
        // each rig plays through its own limits; the one they were made from has none
        let e = tight.borrow_mut().play(&sig(vec![0.0, 1.5])).unwrap_err();
        assert!(e.limit && e.message.contains("peak limit of 1"), "{e}");
        assert!(loose.borrow_mut().play(&sig(vec![0.0, 1.5])).is_ok());
        assert!(rig.borrow().limits().is_none());
        assert!(rig.borrow_mut().play(&sig(vec![0.0, 1.5])).is_ok());
        // a second set on a guarded rig is refused: one set is in force
        let Err(e) = guarded(&tight, limits(10.0)) else {
            panic!("a second set of limits was taken");
        };
        assert!(e.message.contains("has limits already"), "{e}");
    }
}

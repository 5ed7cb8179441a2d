//! Safety limits (what a rig operator sets before software may drive hydraulics): per drive
//! channel a peak, an RMS and a rate of change, checked before every play; per response channel a
//! peak and an RMS, checked after every play. Under the "abort" policy a drive that violates a
//! limit is refused and never reaches the rig; under "clip" it is slew-rate limited, clamped and
//! scaled to the limits, and every change is reported as an event.

use crate::signal::Signals;
use std::fmt;

/// What to do with a drive beyond a limit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Policy {
    /// Refuse it (the default).
    #[default]
    Abort,
    /// Bring it within the limits and record what was changed.
    Clip,
}

/// A limit was exceeded.
#[derive(Debug, Clone, PartialEq)]
pub struct LimitError(pub String);

impl fmt::Display for LimitError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}
impl std::error::Error for LimitError {}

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
    match v {
        None => Ok(None),
        Some(v) if v.len() == 1 => Ok(Some(vec![v[0]; ch])),
        Some(v) if v.len() == ch => Ok(Some(v.clone())),
        Some(v) => Err(LimitError(format!(
            "{} {what} limits given for {ch} channels; give one value, or one per channel",
            v.len()
        ))),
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
        let mut data = Vec::with_capacity(ch * drive.len());
        for (c, x) in drive.iter_channels().enumerate() {
            let name = &drive.names()[c];
            let mut y = x.to_vec();
            if let Some(r) = &rate {
                let step = r[c] / fs;
                let worst = y
                    .windows(2)
                    .enumerate()
                    .map(|(k, w)| (k + 1, (w[1] - w[0]).abs()))
                    .fold((0, 0.0), |a, b| if b.1 > a.1 { b } else { a });
                if worst.1 > step * (1.0 + 1e-12) {
                    match self.policy {
                        Policy::Abort => {
                            return Err(LimitError(format!(
                                "drive `{name}` changes at {} units/s at sample {} (t = {:.4} s), \
                                 beyond its rate limit of {} units/s; the drive was not played",
                                worst.1 * fs,
                                worst.0,
                                worst.0 as f64 / fs,
                                r[c]
                            )))
                        }
                        Policy::Clip => {
                            let mut n = 0;
                            for k in 1..y.len() {
                                let d = y[k] - y[k - 1];
                                if d.abs() > step {
                                    y[k] = y[k - 1] + step.copysign(d);
                                    n += 1;
                                }
                            }
                            events.push(format!(
                                "drive `{name}`: {n} samples slew-rate limited to {} units/s",
                                r[c]
                            ));
                        }
                    }
                }
            }
            if let Some(p) = &peak {
                if let Some(k) = y.iter().position(|v| v.abs() > p[c]) {
                    match self.policy {
                        Policy::Abort => {
                            return Err(LimitError(format!(
                                "drive `{name}` reaches {} at sample {k} (t = {:.4} s), beyond its \
                                 peak limit of {}; the drive was not played",
                                y[k],
                                k as f64 / fs,
                                p[c]
                            )))
                        }
                        Policy::Clip => {
                            let n = y.iter().filter(|v| v.abs() > p[c]).count();
                            y.iter_mut().for_each(|v| *v = v.clamp(-p[c], p[c]));
                            events
                                .push(format!("drive `{name}`: {n} samples clipped to ±{}", p[c]));
                        }
                    }
                }
            }
            if let Some(r) = &rmsl {
                let now = rms(&y);
                if now > r[c] {
                    match self.policy {
                        Policy::Abort => {
                            return Err(LimitError(format!(
                                "drive `{name}` has RMS {now}, beyond its RMS limit of {}; the \
                                 drive was not played",
                                r[c]
                            )))
                        }
                        Policy::Clip => {
                            let k = r[c] / now;
                            y.iter_mut().for_each(|v| *v *= k);
                            events.push(format!(
                                "drive `{name}`: scaled by {k:.4} to its RMS limit of {}",
                                r[c]
                            ));
                        }
                    }
                }
            }
            data.extend(y);
        }
        let out =
            Signals::from_channel_major(fs, drive.names().to_vec(), drive.units().to_vec(), data)
                .map_err(|e| LimitError(e.to_string()))?;
        Ok((out, events))
    }

    /// Checks a response after a play: peak and RMS limits (the policy does not apply — a
    /// response beyond its limits always stops).
    pub fn check_response(&self, response: &Signals) -> Result<(), LimitError> {
        let ch = response.channels();
        let peak = per_channel(&self.peak, ch, "peak")?;
        let rmsl = per_channel(&self.rms, ch, "RMS")?;
        for (c, x) in response.iter_channels().enumerate() {
            let name = &response.names()[c];
            if let Some(p) = &peak {
                if let Some(k) = x.iter().position(|v| v.abs() > p[c]) {
                    return Err(LimitError(format!(
                        "response `{name}` reached {} at sample {k} (t = {:.4} s), beyond its peak \
                         limit of {}; stopping",
                        x[k],
                        k as f64 / response.fs(),
                        p[c]
                    )));
                }
            }
            if let Some(r) = &rmsl {
                let now = rms(x);
                if now > r[c] {
                    return Err(LimitError(format!(
                        "response `{name}` has RMS {now}, beyond its RMS limit of {}; stopping",
                        r[c]
                    )));
                }
            }
        }
        Ok(())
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
        let ok = sig(vec![0.0, 0.3, 0.6, 0.9, 0.6]);
        assert_eq!(l.check_drive(&ok).unwrap().0.channel(0), ok.channel(0));
        let e = l
            .check_drive(&sig(vec![0.0, 0.4, 0.8, 1.2]))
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
        assert!(y.channel(0).iter().all(|v| v.abs() <= 1.0));
        assert!(rms(y.channel(0)) <= 0.5 + 1e-12);
        assert_eq!(ev.len(), 3, "{ev:?}");
        let resp = Limits {
            peak: Some(vec![1.0]),
            ..Default::default()
        };
        assert!(resp
            .check_response(&sig(vec![0.0, 1.5]))
            .unwrap_err()
            .0
            .contains("stopping"));
        assert!(Limits {
            peak: Some(vec![1.0, 2.0, 3.0]),
            ..Default::default()
        }
        .check_drive(&ok)
        .is_err());
    }
}

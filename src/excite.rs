//! Excitation signals for identification experiments (thesis sec. 1.4.2, 6.2.1): band-limited
//! Gaussian random drives with a prescribed power spectral density, synthesised by one inverse FFT of
//! the whole record with random phases, so the frequency resolution is 1/duration.
//!
//! Randomness comes from ChaCha20 (`rand_chacha`), one stream per channel of the given seed, and
//! uniform variates are formed from raw 64-bit words by a fixed rule, so a seed gives the same bits
//! on every machine and release and channels are mutually independent.

use crate::signal::{default_name, SignalError, Signals};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha20Rng;
use rustfft::num_complex::Complex;
use std::f64::consts::PI;
use std::fmt;

/// Spectral shape of a random drive.
#[derive(Debug, Clone, PartialEq)]
pub enum Psd {
    /// Constant level across the band.
    Flat,
    /// Level ∝ 1/f.
    Pink,
    /// Breakpoints `(f_hz, level)`, interpolated log-log; zero outside the table.
    Table(Vec<(f64, f64)>),
}

/// Parameters of `random`.
#[derive(Debug, Clone, PartialEq)]
pub struct RandomSpec {
    /// Number of channels (uncorrelated).
    pub channels: usize,
    /// Sampling frequency, Hz.
    pub fs: f64,
    /// Record length, s.
    pub duration: f64,
    /// Pass band `(lo, hi)` in Hz; the spectrum is zero outside it.
    pub band: (f64, f64),
    /// RMS per channel (one value for all, or one per channel); met exactly.
    pub rms: Vec<f64>,
    /// Spectral shape.
    pub psd: Psd,
    /// Seed of the generator.
    pub seed: u64,
    /// Cosine fade-in and fade-out length, s.
    pub fade: f64,
}

/// Invalid excitation parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct ExciteError(pub String);

impl fmt::Display for ExciteError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}
impl std::error::Error for ExciteError {}
impl From<SignalError> for ExciteError {
    fn from(e: SignalError) -> Self {
        ExciteError(e.to_string())
    }
}

/// Uniform variate in [0, 1) from the top 53 bits of a 64-bit word (a fixed, documented rule).
pub fn unit_f64(rng: &mut ChaCha20Rng) -> f64 {
    (rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// The generator for `channel` of `seed`: ChaCha20 keyed by the seed, one stream per channel.
pub fn channel_rng(seed: u64, channel: usize) -> ChaCha20Rng {
    let mut rng = ChaCha20Rng::seed_from_u64(seed);
    rng.set_stream(channel as u64);
    rng
}

impl Psd {
    /// Level at `f` Hz.
    pub fn level(&self, f: f64) -> f64 {
        match self {
            Psd::Flat => 1.0,
            Psd::Pink => {
                if f > 0.0 {
                    1.0 / f
                } else {
                    0.0
                }
            }
            Psd::Table(t) => {
                if t.is_empty() || f < t[0].0 || f > t[t.len() - 1].0 {
                    return 0.0;
                }
                for w in t.windows(2) {
                    let ((f0, l0), (f1, l1)) = (w[0], w[1]);
                    if f >= f0 && f <= f1 {
                        if f0 == f1 || l0 <= 0.0 || l1 <= 0.0 || f0 <= 0.0 {
                            // linear where log-log is undefined
                            let r = if f1 > f0 { (f - f0) / (f1 - f0) } else { 0.0 };
                            return l0 + r * (l1 - l0);
                        }
                        let r = (f / f0).ln() / (f1 / f0).ln();
                        return (l0.ln() + r * (l1.ln() - l0.ln())).exp();
                    }
                }
                t[0].1
            }
        }
    }
}

fn validate(spec: &RandomSpec) -> Result<usize, ExciteError> {
    if spec.channels == 0 {
        return Err(ExciteError("channels must be at least 1".into()));
    }
    if !(spec.fs.is_finite() && spec.fs > 0.0) {
        return Err(ExciteError(format!("fs {} Hz is not positive", spec.fs)));
    }
    if !(spec.duration.is_finite() && spec.duration > 0.0) {
        return Err(ExciteError(format!(
            "duration {} s is not positive",
            spec.duration
        )));
    }
    let n = (spec.duration * spec.fs).round();
    if !(4.0..=1e9).contains(&n) {
        return Err(ExciteError(format!(
            "duration × fs gives {n} samples; need between 4 and 1e9"
        )));
    }
    let (lo, hi) = spec.band;
    let nyq = spec.fs / 2.0;
    if !(lo >= 0.0 && hi > lo && hi <= nyq) {
        return Err(ExciteError(format!(
            "band [{lo}, {hi}] Hz is not valid; need 0 ≤ lo < hi ≤ fs/2 = {nyq}"
        )));
    }
    if spec.rms.len() != 1 && spec.rms.len() != spec.channels {
        return Err(ExciteError(format!(
            "{} rms values for {} channels; give one, or one per channel",
            spec.rms.len(),
            spec.channels
        )));
    }
    if let Some(r) = spec.rms.iter().find(|r| !(r.is_finite() && **r > 0.0)) {
        return Err(ExciteError(format!("rms {r} is not positive")));
    }
    if !(spec.fade >= 0.0 && 2.0 * spec.fade < spec.duration) {
        return Err(ExciteError(format!(
            "fade {} s must be ≥ 0 and shorter than half the duration ({} s)",
            spec.fade, spec.duration
        )));
    }
    if let Psd::Table(t) = &spec.psd {
        if t.len() < 2 {
            return Err(ExciteError(
                "a psd table needs at least two [f_hz, level] rows".into(),
            ));
        }
        for (i, w) in t.windows(2).enumerate() {
            if w[1].0 < w[0].0 {
                return Err(ExciteError(format!(
                    "psd table row {} ({} Hz) comes before a lower frequency; sort by frequency",
                    i, w[0].0
                )));
            }
        }
        if let Some(r) = t
            .iter()
            .find(|r| !(r.0 >= 0.0 && r.1 >= 0.0 && r.1.is_finite()))
        {
            return Err(ExciteError(format!(
                "psd table row [{}, {}] must have f ≥ 0 and a level ≥ 0",
                r.0, r.1
            )));
        }
    }
    Ok(n as usize)
}

/// Band-limited random drives (see the module header). Channels are named `ch1…`.
pub fn random(spec: &RandomSpec) -> Result<Signals, ExciteError> {
    let n = validate(spec)?;
    // The scalar planner: SIMD code paths chosen per CPU could round differently, and a seed must
    // give the same bits everywhere.
    let mut planner = rustfft::FftPlannerScalar::<f64>::new();
    let ifft = planner.plan_fft_inverse(n);
    let bins = n / 2 + 1;
    let df = spec.fs / n as f64;
    let amp: Vec<f64> = (0..bins)
        .map(|k| {
            let f = k as f64 * df;
            let nyquist_bin = n % 2 == 0 && k == bins - 1;
            if k == 0 || nyquist_bin || f < spec.band.0 || f > spec.band.1 {
                0.0
            } else {
                spec.psd.level(f).max(0.0).sqrt()
            }
        })
        .collect();
    if amp.iter().all(|a| *a == 0.0) {
        return Err(ExciteError(format!(
            "no spectral line of the {df} Hz grid falls in the band with a non-zero level; \
             widen the band or lengthen the record"
        )));
    }
    let nfade = (spec.fade * spec.fs).round() as usize;
    let mut data = Vec::with_capacity(n * spec.channels);
    let zero = Complex::new(0.0, 0.0);
    let mut spectrum = vec![zero; n];
    let mut scratch = vec![zero; ifft.get_inplace_scratch_len()];
    let mut out = vec![0.0; n];
    for c in 0..spec.channels {
        let mut rng = channel_rng(spec.seed, c);
        spectrum.fill(zero);
        // one random phase per line of the half spectrum, mirrored so the record is real
        for k in 0..bins {
            let phase = 2.0 * PI * unit_f64(&mut rng);
            if amp[k] != 0.0 {
                let x = Complex::from_polar(amp[k], phase);
                spectrum[k] = x;
                spectrum[(n - k) % n] = x.conj();
            }
        }
        ifft.process_with_scratch(&mut spectrum, &mut scratch);
        for (o, s) in out.iter_mut().zip(&spectrum) {
            *o = s.re;
        }
        for i in 0..nfade.min(n / 2) {
            let w = 0.5 * (1.0 - (PI * i as f64 / nfade as f64).cos());
            out[i] *= w;
            out[n - 1 - i] *= w;
        }
        let rms_now = (out.iter().map(|v| v * v).sum::<f64>() / n as f64).sqrt();
        let target = if spec.rms.len() == 1 {
            spec.rms[0]
        } else {
            spec.rms[c]
        };
        let k = target / rms_now;
        data.extend(out.iter().map(|v| v * k));
    }
    Ok(Signals::from_channel_major(
        spec.fs,
        (0..spec.channels).map(default_name).collect(),
        vec![String::new(); spec.channels],
        data,
    )?)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec() -> RandomSpec {
        RandomSpec {
            channels: 3,
            fs: 512.0,
            duration: 16.0,
            band: (2.0, 60.0),
            rms: vec![1.5],
            psd: Psd::Flat,
            seed: 7,
            fade: 0.5,
        }
    }

    #[test]
    fn rms_exact_and_deterministic() {
        let a = random(&spec()).unwrap();
        for r in a.rms() {
            assert!((r - 1.5).abs() < 1e-9 * 1.5);
        }
        let b = random(&spec()).unwrap();
        assert_eq!(a.data(), b.data());
        let c = random(&RandomSpec { seed: 8, ..spec() }).unwrap();
        assert_ne!(a.data(), c.data());
        // faded ends
        assert_eq!(a.channel(0)[0], 0.0);
    }

    #[test]
    fn channels_are_uncorrelated() {
        let a = random(&spec()).unwrap();
        let n = a.len() as f64;
        let (x, y) = (a.channel(0), a.channel(1));
        let r: f64 = x.iter().zip(y).map(|(p, q)| p * q).sum::<f64>() / (n * 1.5 * 1.5);
        // For band-limited noise the correlation estimate has variance ≈ 1/(2·B·T) (2BT independent
        // samples, B = 58 Hz, T = 16 s); four standard deviations.
        let dof = 2.0 * 58.0 * 16.0;
        assert!(r.abs() < 4.0 / f64::sqrt(dof), "correlation {r}");
    }

    #[test]
    fn bad_parameters() {
        assert!(random(&RandomSpec {
            band: (0.0, 300.0),
            ..spec()
        })
        .is_err());
        assert!(random(&RandomSpec {
            rms: vec![1.0, 2.0],
            ..spec()
        })
        .is_err());
        assert!(random(&RandomSpec {
            fade: 9.0,
            ..spec()
        })
        .is_err());
        assert_eq!(
            Psd::Table(vec![(1.0, 1.0), (10.0, 100.0)]).level(3.1622776601683795),
            10.000000000000002
        );
    }
}

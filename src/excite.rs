//! Excitation signals for identification experiments (thesis sec. 1.4.2, 6.2.1): band-limited
//! Gaussian random drives with a prescribed power spectral density, synthesised by one inverse FFT of
//! the whole record with random phases, so the frequency resolution is 1/duration.
//!
//! Randomness comes from ChaCha20 (`rand_chacha`), one stream per channel of the given seed, and
//! uniform variates are formed from raw 64-bit words by a fixed rule, so a seed gives the same bits
//! on every machine and release and channels are mutually independent.

use crate::signal::{default_name, Signals};
use rand_chacha::rand_core::{Rng, SeedableRng};
use rand_chacha::ChaCha20Rng;
use rustfft::num_complex::Complex;
use std::f64::consts::PI;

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

impl RandomSpec {
    /// A flat-spectrum spec: `channels` channels at `fs` Hz for `duration` s, band `(lo, hi)`
    /// Hz, `rms` on every channel, faded in and out over `fade` s.
    pub fn flat(
        channels: usize,
        fs: f64,
        duration: f64,
        band: (f64, f64),
        rms: f64,
        seed: u64,
        fade: f64,
    ) -> Self {
        RandomSpec {
            channels,
            fs,
            duration,
            band,
            rms: vec![rms],
            psd: Psd::Flat,
            seed,
            fade,
        }
    }
}

/// Invalid excitation parameters.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ExciteError {
    /// What was wrong and, where it can be said, how to fix it.
    #[error("{0}")]
    Invalid(String),
    /// Building or combining signals failed.
    #[error(transparent)]
    Signal(#[from] crate::signal::SignalError),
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
        return Err(ExciteError::Invalid("channels must be at least 1".into()));
    }
    if !(spec.fs.is_finite() && spec.fs > 0.0) {
        return Err(ExciteError::Invalid(format!(
            "fs {} Hz is not positive",
            spec.fs
        )));
    }
    if !(spec.duration.is_finite() && spec.duration > 0.0) {
        return Err(ExciteError::Invalid(format!(
            "duration {} s is not positive",
            spec.duration
        )));
    }
    let n = (spec.duration * spec.fs).round();
    if !(4.0..=1e9).contains(&n) {
        return Err(ExciteError::Invalid(format!(
            "duration × fs gives {n} samples; need between 4 and 1e9"
        )));
    }
    let (lo, hi) = spec.band;
    let nyq = spec.fs / 2.0;
    if !(lo >= 0.0 && hi > lo && hi <= nyq) {
        return Err(ExciteError::Invalid(format!(
            "band [{lo}, {hi}] Hz is not valid; need 0 ≤ lo < hi ≤ fs/2 = {nyq}"
        )));
    }
    rms_per_channel(&spec.rms, spec.channels)?;
    if let Some(r) = spec.rms.iter().find(|r| !(r.is_finite() && **r > 0.0)) {
        return Err(ExciteError::Invalid(format!("rms {r} is not positive")));
    }
    if !(spec.fade >= 0.0 && 2.0 * spec.fade < spec.duration) {
        return Err(ExciteError::Invalid(format!(
            "fade {} s must be ≥ 0 and shorter than half the duration ({} s)",
            spec.fade, spec.duration
        )));
    }
    if let Psd::Table(t) = &spec.psd {
        if t.len() < 2 {
            return Err(ExciteError::Invalid(
                "a psd table needs at least two [f_hz, level] rows".into(),
            ));
        }
        for (i, w) in t.windows(2).enumerate() {
            if w[1].0 < w[0].0 {
                return Err(ExciteError::Invalid(format!(
                    "psd table row {} ({} Hz) comes before a lower frequency; sort by frequency",
                    i, w[0].0
                )));
            }
        }
        if let Some(r) = t
            .iter()
            .find(|r| !(r.0 >= 0.0 && r.1 >= 0.0 && r.1.is_finite()))
        {
            return Err(ExciteError::Invalid(format!(
                "psd table row [{}, {}] must have f ≥ 0 and a level ≥ 0",
                r.0, r.1
            )));
        }
    }
    Ok(n as usize)
}

/// The inverse FFT of a Hermitian half spectrum `x[0..=n/2]` into a real record of length `n`
/// (unnormalised: `out[t] = Σ_k X[k] e^{2πjkt/n}` over the full spectrum), computed with rustfft's
/// scalar planner so that the bits do not depend on the CPU. For even `n` one complex FFT of
/// length n/2 does the work (even and odd samples as real and imaginary parts).
pub struct RealInverse {
    n: usize,
    fft: std::sync::Arc<dyn rustfft::Fft<f64>>,
    twiddle: Vec<Complex<f64>>,
}

impl RealInverse {
    /// A transform for records of `n` samples.
    pub fn new(n: usize) -> Self {
        let mut planner = rustfft::FftPlannerScalar::<f64>::new();
        if n.is_multiple_of(2) {
            let m = n / 2;
            RealInverse {
                n,
                fft: planner.plan_fft_inverse(m),
                twiddle: (0..m)
                    .map(|k| Complex::from_polar(1.0, 2.0 * PI * k as f64 / n as f64))
                    .collect(),
            }
        } else {
            RealInverse {
                n,
                fft: planner.plan_fft_inverse(n),
                twiddle: Vec::new(),
            }
        }
    }

    /// `half` has `n/2 + 1` lines; the imaginary parts of DC (and Nyquist, for even n) are ignored.
    pub fn process(&self, half: &[Complex<f64>], out: &mut [f64]) {
        let n = self.n;
        let zero = Complex::new(0.0, 0.0);
        if n.is_multiple_of(2) {
            let m = n / 2;
            let mut z: Vec<Complex<f64>> = (0..m)
                .map(|k| {
                    let (a, b) = (half[k], half[m - k].conj());
                    let (a, b) = if k == 0 {
                        (Complex::new(a.re, 0.0), Complex::new(half[m].re, 0.0))
                    } else {
                        (a, b)
                    };
                    let e = (a + b) * 0.5;
                    let o = (a - b) * self.twiddle[k] * 0.5;
                    e + Complex::new(-o.im, o.re) // e + j·o
                })
                .collect();
            let mut scratch = vec![zero; self.fft.get_inplace_scratch_len()];
            self.fft.process_with_scratch(&mut z, &mut scratch);
            for (t, v) in z.iter().enumerate() {
                out[2 * t] = 2.0 * v.re;
                out[2 * t + 1] = 2.0 * v.im;
            }
        } else {
            let mut full = vec![zero; n];
            for (k, x) in half.iter().enumerate() {
                let x = if k == 0 { Complex::new(x.re, 0.0) } else { *x };
                full[k] = x;
                if k > 0 {
                    full[n - k] = x.conj();
                }
            }
            let mut scratch = vec![zero; self.fft.get_inplace_scratch_len()];
            self.fft.process_with_scratch(&mut full, &mut scratch);
            for (o, v) in out.iter_mut().zip(&full) {
                *o = v.re;
            }
        }
    }
}

/// Fills channel `c` of a channel-major record of `n` samples per channel with `f(c, out)`, on two
/// threads (channels split in two fixed halves, written in place); each channel depends only on
/// `c`, so the result is the same on any machine.
fn per_channel(
    channels: usize,
    n: usize,
    f: impl Fn(usize, &mut [f64]) -> Result<(), ExciteError> + Sync,
) -> Result<Vec<f64>, ExciteError> {
    // the record, and a channel's spectrum on each of the two threads
    let bytes = crate::budget::samples_bytes(channels, n as u128, 1)
        .saturating_add(crate::budget::samples_bytes(2, n as u128, 3));
    crate::budget::check(
        "the excitation",
        bytes,
        &format!(
            "{} × {} is too long; give a shorter duration or fewer channels",
            crate::human::count(channels, "channel", "channels"),
            crate::human::count(n, "sample", "samples")
        ),
    )
    .map_err(ExciteError::Invalid)?;
    let mut data = vec![0.0; channels * n];
    if n == 0 {
        return Ok(data);
    }
    let mid = channels.div_ceil(2);
    let (first, second) = data.split_at_mut(mid * n);
    let f = &f;
    // progress from this thread's half (the other half keeps pace), told once it runs a second
    let (a, b) = crate::progress::labelled("excitation", || {
        std::thread::scope(|s| {
            let h = s.spawn(move || {
                second
                    .chunks_mut(n)
                    .enumerate()
                    .try_for_each(|(i, out)| f(mid + i, out))
            });
            let a: Result<(), ExciteError> =
                first.chunks_mut(n).enumerate().try_for_each(|(c, out)| {
                    f(c, out)?;
                    crate::progress::step(c + 1, mid);
                    Ok(())
                });
            (a, h.join())
        })
    });
    a?;
    b.map_err(|_| ExciteError::Invalid("a synthesis thread failed".into()))??;
    Ok(data)
}

fn fade_in_out(x: &mut [f64], nfade: usize) {
    let n = x.len();
    for i in 0..nfade.min(n / 2) {
        let w = 0.5 * (1.0 - (PI * i as f64 / nfade as f64).cos());
        x[i] *= w;
        x[n - 1 - i] *= w;
    }
}

fn scale_to_rms(x: &mut [f64], target: f64) {
    let now = (x.iter().map(|v| v * v).sum::<f64>() / x.len() as f64).sqrt();
    if now > 0.0 {
        let k = target / now;
        x.iter_mut().for_each(|v| *v *= k);
    }
}

/// The RMS of every channel (one value for all, or one per channel).
fn rms_per_channel(rms: &[f64], channels: usize) -> Result<Vec<f64>, ExciteError> {
    crate::signal::per_channel(rms, channels, "rms values", "channel").map_err(ExciteError::Invalid)
}

fn named(fs: f64, channels: usize, data: Vec<f64>) -> Result<Signals, ExciteError> {
    Ok(Signals::from_channel_major(
        fs,
        (0..channels).map(default_name).collect(),
        vec![String::new(); channels],
        data,
    )?)
}

/// Band-limited random drives (see the module header). Channels are named `ch1…`.
pub fn random(spec: &RandomSpec) -> Result<Signals, ExciteError> {
    let n = validate(spec)?;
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
        return Err(ExciteError::Invalid(format!(
            "no spectral line of the {df} Hz grid falls in the band with a non-zero level; \
             widen the band or lengthen the record"
        )));
    }
    let nfade = (spec.fade * spec.fs).round() as usize;
    let ifft = RealInverse::new(n);
    let rms = rms_per_channel(&spec.rms, spec.channels)?;
    let data = per_channel(spec.channels, n, |c, out| {
        let mut rng = channel_rng(spec.seed, c);
        // one random phase per line of the half spectrum, drawn in order for every line
        let half: Vec<Complex<f64>> = amp
            .iter()
            .map(|&a| {
                let phase = 2.0 * PI * unit_f64(&mut rng);
                if a == 0.0 {
                    Complex::new(0.0, 0.0)
                } else {
                    Complex::from_polar(a, phase)
                }
            })
            .collect();
        ifft.process(&half, out);
        fade_in_out(out, nfade);
        scale_to_rms(out, rms[c]);
        Ok(())
    })?;
    named(spec.fs, spec.channels, data)
}

/// How a sweep's frequency moves from f0 to f1.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SweepKind {
    /// Frequency linear in time.
    Linear,
    /// Frequency exponential in time (constant octaves per second).
    Log,
}

/// Parameters of `sweep`.
#[derive(Debug, Clone, PartialEq)]
pub struct SweepSpec {
    /// Number of (identical) channels.
    pub channels: usize,
    /// Sampling frequency, Hz.
    pub fs: f64,
    /// Length, s.
    pub duration: f64,
    /// Start frequency, Hz.
    pub f0: f64,
    /// End frequency, Hz.
    pub f1: f64,
    /// Amplitude (peak).
    pub amplitude: f64,
    /// Linear or logarithmic.
    pub kind: SweepKind,
    /// Cosine fade-in/out, s.
    pub fade: f64,
}

/// A sine sweep `A·sin φ(t)`: linear `φ = 2π(f0 t + (f1−f0) t²/(2T))`, logarithmic
/// `φ = 2π f0 T/ln(f1/f0) · (e^{t ln(f1/f0)/T} − 1)`.
pub fn sweep(spec: &SweepSpec) -> Result<Signals, ExciteError> {
    let nyq = spec.fs / 2.0;
    if spec.channels == 0 || !(spec.fs > 0.0 && spec.duration > 0.0) {
        return Err(ExciteError::Invalid(
            "a sweep needs channels ≥ 1, fs > 0 and duration > 0".into(),
        ));
    }
    for (name, f) in [("f0", spec.f0), ("f1", spec.f1)] {
        if !(f > 0.0 && f < nyq) {
            return Err(ExciteError::Invalid(format!(
                "{name} {f} Hz must lie between 0 and the Nyquist frequency {nyq} Hz"
            )));
        }
    }
    if !(spec.amplitude.is_finite() && spec.amplitude > 0.0) {
        return Err(ExciteError::Invalid(format!(
            "amplitude {} is not positive",
            spec.amplitude
        )));
    }
    let n = (spec.duration * spec.fs).round() as usize;
    crate::budget::check(
        "the sweep",
        crate::budget::samples_bytes(spec.channels, n as u128, 1),
        "give a shorter duration or fewer channels",
    )
    .map_err(ExciteError::Invalid)?;
    if !(2.0 * spec.fade < spec.duration && spec.fade >= 0.0) {
        return Err(ExciteError::Invalid(format!(
            "fade {} s must be ≥ 0 and shorter than half the duration",
            spec.fade
        )));
    }
    let (t_end, f0, f1) = (spec.duration, spec.f0, spec.f1);
    let mut x: Vec<f64> = (0..n)
        .map(|i| {
            let t = i as f64 / spec.fs;
            let phase = match spec.kind {
                SweepKind::Linear => 2.0 * PI * (f0 * t + (f1 - f0) * t * t / (2.0 * t_end)),
                SweepKind::Log if (f1 - f0).abs() < 1e-12 * f0 => 2.0 * PI * f0 * t,
                SweepKind::Log => {
                    let l = (f1 / f0).ln();
                    2.0 * PI * f0 * t_end / l * ((t * l / t_end).exp() - 1.0)
                }
            };
            spec.amplitude * phase.sin()
        })
        .collect();
    fade_in_out(&mut x, (spec.fade * spec.fs).round() as usize);
    let mut data = Vec::with_capacity(n * spec.channels);
    for _ in 0..spec.channels {
        data.extend_from_slice(&x);
    }
    named(spec.fs, spec.channels, data)
}

/// Parameters of `multisine`.
#[derive(Debug, Clone, PartialEq)]
pub struct MultisineSpec {
    /// Number of channels (independent phases).
    pub channels: usize,
    /// Sampling frequency, Hz.
    pub fs: f64,
    /// Period, s: the lines lie on the 1/period grid.
    pub period: f64,
    /// Number of periods in the record.
    pub periods: usize,
    /// Band `(lo, hi)`, Hz.
    pub band: (f64, f64),
    /// RMS per channel (one, or one per channel).
    pub rms: Vec<f64>,
    /// Spectral shape.
    pub psd: Psd,
    /// Seed of the random phases.
    pub seed: u64,
    /// Schroeder phases (low crest factor, deterministic) instead of random ones.
    pub schroeder: bool,
}

/// A periodic multisine: lines on the 1/period grid inside the band, amplitudes from the PSD,
/// random (or Schroeder) phases, one period synthesised by inverse FFT and repeated — so every
/// period is identical and leakage-free for an analysis over whole periods.
pub fn multisine(spec: &MultisineSpec) -> Result<Signals, ExciteError> {
    if spec.periods == 0 {
        return Err(ExciteError::Invalid("periods must be at least 1".into()));
    }
    let one = RandomSpec {
        channels: spec.channels,
        fs: spec.fs,
        duration: spec.period,
        band: spec.band,
        rms: spec.rms.clone(),
        psd: spec.psd.clone(),
        seed: spec.seed,
        fade: 0.0,
    };
    let n = validate(&one)?;
    // the periods, and the one period they repeat
    let periods = (n as u128).saturating_mul(spec.periods as u128);
    crate::budget::check(
        "the excitation",
        crate::budget::samples_bytes(spec.channels, periods.saturating_add(n as u128), 1),
        &format!(
            "{} × {} periods of {} is too long; give fewer periods, a shorter period or fewer \
             channels",
            crate::human::count(spec.channels, "channel", "channels"),
            spec.periods,
            crate::human::count(n, "sample", "samples")
        ),
    )
    .map_err(ExciteError::Invalid)?;
    let base = if spec.schroeder {
        let bins = n / 2 + 1;
        let df = spec.fs / n as f64;
        let lines: Vec<usize> = (1..bins)
            .filter(|&k| {
                let f = k as f64 * df;
                !(n % 2 == 0 && k == bins - 1) && f >= spec.band.0 && f <= spec.band.1
            })
            .collect();
        let count = lines.len().max(1) as f64;
        let ifft = RealInverse::new(n);
        let rms = rms_per_channel(&spec.rms, spec.channels)?;
        let data = per_channel(spec.channels, n, |c, out| {
            let mut half = vec![Complex::new(0.0, 0.0); bins];
            for (i, &k) in lines.iter().enumerate() {
                let m = (i + 1) as f64;
                // Schroeder: φ_m = −π m(m−1)/M, shifted per channel
                let phase =
                    -PI * m * (m - 1.0) / count + 2.0 * PI * c as f64 / spec.channels as f64;
                half[k] = Complex::from_polar(spec.psd.level(k as f64 * df).max(0.0).sqrt(), phase);
            }
            ifft.process(&half, out);
            scale_to_rms(out, rms[c]);
            Ok(())
        })?;
        named(spec.fs, spec.channels, data)?
    } else {
        random(&one)?
    };
    let mut data = Vec::with_capacity(n * spec.periods * spec.channels);
    for ch in base.iter_channels() {
        for _ in 0..spec.periods {
            data.extend_from_slice(ch);
        }
    }
    named(spec.fs, spec.channels, data)
}

/// Parameters of `burst`.
#[derive(Debug, Clone, PartialEq)]
pub struct BurstSpec {
    /// The random drive the bursts are cut from (its `fade` is the fade of every burst).
    pub random: RandomSpec,
    /// Burst length, s.
    pub on: f64,
    /// Quiet gap after each burst, s.
    pub off: f64,
}

/// Random bursts: the band-limited random drive of `random`, gated on for `on` seconds and off
/// for `off` seconds from the start, each burst faded in and out; `rms` is met over the bursts.
pub fn burst(spec: &BurstSpec) -> Result<Signals, ExciteError> {
    let r = &spec.random;
    if !(spec.on > 0.0 && spec.off > 0.0 && spec.on.is_finite() && spec.off.is_finite()) {
        return Err(ExciteError::Invalid(format!(
            "burst on {} s and off {} s must both be positive",
            spec.on, spec.off
        )));
    }
    if 2.0 * r.fade >= spec.on {
        return Err(ExciteError::Invalid(format!(
            "fade {} s must be shorter than half a burst ({} s)",
            r.fade, spec.on
        )));
    }
    let base = random(&RandomSpec {
        fade: 0.0,
        ..r.clone()
    })?;
    let n = base.len();
    let (on, per) = (
        (spec.on * r.fs).round() as usize,
        ((spec.on + spec.off) * r.fs).round() as usize,
    );
    let nfade = (r.fade * r.fs).round() as usize;
    let gate: Vec<f64> = (0..n)
        .map(|i| {
            let p = i % per;
            if p >= on {
                return 0.0;
            }
            let edge = p.min(on - 1 - p);
            if edge < nfade {
                0.5 * (1.0 - (PI * edge as f64 / nfade as f64).cos())
            } else {
                1.0
            }
        })
        .collect();
    let active = gate.iter().filter(|g| **g > 0.0).count().max(1);
    let mut data = Vec::with_capacity(n * r.channels);
    let rms = rms_per_channel(&r.rms, r.channels)?;
    for (c, x) in base.iter_channels().enumerate() {
        let mut y: Vec<f64> = x.iter().zip(&gate).map(|(v, g)| v * g).collect();
        let ms = y.iter().map(|v| v * v).sum::<f64>() / active as f64;
        if ms > 0.0 {
            let k = rms[c] / ms.sqrt();
            y.iter_mut().for_each(|v| *v *= k);
        }
        data.extend(y);
    }
    named(r.fs, r.channels, data)
}

/// Shape of one pulse of `pulse`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PulseShape {
    /// (1 − cos)/2 over the width: smooth start and end (continuous slope).
    Haversine,
    /// sin(π t / width): a sharp start and end.
    HalfSine,
    /// Linear up, linear down.
    Triangle,
}

/// Parameters of `pulse`.
#[derive(Debug, Clone, PartialEq)]
pub struct PulseSpec {
    /// Sampling frequency, Hz.
    pub fs: f64,
    /// Record length, s.
    pub duration: f64,
    /// Start of the first pulse, s.
    pub start: f64,
    /// Width of each pulse, s.
    pub width: f64,
    /// Peak value.
    pub amplitude: f64,
    /// Number of pulses.
    pub count: usize,
    /// Start-to-start spacing of the pulses, s (at least the width).
    pub period: f64,
    /// Shape.
    pub shape: PulseShape,
}

/// A train of `count` impulsive pulses on one channel (an impact, a jack-hammer cycle, a pothole:
/// the short desired responses of sec. 8.2 and 9.2), zero elsewhere.
pub fn pulse(spec: &PulseSpec) -> Result<Signals, ExciteError> {
    let fs = spec.fs;
    if !(fs.is_finite() && fs > 0.0) {
        return Err(ExciteError::Invalid(format!("fs {fs} Hz must be positive")));
    }
    let n = (spec.duration * fs).round();
    if !(1.0..=1e10).contains(&n) {
        return Err(ExciteError::Invalid(format!(
            "duration {} s gives no samples at {fs} Hz",
            spec.duration
        )));
    }
    if !(spec.width.is_finite() && spec.width * fs >= 2.0) {
        return Err(ExciteError::Invalid(format!(
            "width {} s must span at least two samples ({} s at {fs} Hz)",
            spec.width,
            2.0 / fs
        )));
    }
    if spec.count == 0
        || spec.period.is_nan()
        || spec.period < spec.width
        || !spec.amplitude.is_finite()
    {
        return Err(ExciteError::Invalid(format!(
            "{} pulses every {} s of {} s width and amplitude {}: give at least one pulse, a \
             period no shorter than the width and a finite amplitude",
            spec.count, spec.period, spec.width, spec.amplitude
        )));
    }
    let end = spec.start + spec.period * (spec.count - 1) as f64 + spec.width;
    if spec.start.is_nan() || spec.start < 0.0 || end > spec.duration + 1e-9 {
        return Err(ExciteError::Invalid(format!(
            "the pulses run from {} s to {end} s, outside the record of {} s",
            spec.start, spec.duration
        )));
    }
    let n = n as usize;
    let mut x = vec![0.0; n];
    for p in 0..spec.count {
        let t0 = spec.start + p as f64 * spec.period;
        let i0 = (t0 * fs).ceil() as usize;
        let i1 = (((t0 + spec.width) * fs).floor() as usize).min(n - 1);
        for (i, v) in x.iter_mut().enumerate().take(i1 + 1).skip(i0) {
            let u = ((i as f64 / fs - t0) / spec.width).clamp(0.0, 1.0);
            *v = spec.amplitude
                * match spec.shape {
                    PulseShape::Haversine => 0.5 * (1.0 - (2.0 * PI * u).cos()),
                    PulseShape::HalfSine => (PI * u).sin(),
                    PulseShape::Triangle => 1.0 - (2.0 * u - 1.0).abs(),
                };
        }
    }
    named(fs, 1, x)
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
        // full band: 2BT = N, so the bound is the familiar 4/√N, for every pair of 8 channels
        let w = random(&RandomSpec {
            channels: 8,
            band: (0.0, 256.0),
            ..spec()
        })
        .unwrap();
        let n = w.len() as f64;
        for i in 0..8 {
            for j in 0..i {
                let r: f64 = w
                    .channel(i)
                    .iter()
                    .zip(w.channel(j))
                    .map(|(p, q)| p * q)
                    .sum::<f64>()
                    / (n * 1.5 * 1.5);
                assert!(
                    r.abs() < 4.0 / n.sqrt(),
                    "channels {i},{j}: correlation {r}"
                );
            }
        }
    }

    #[test]
    fn real_inverse_matches_the_full_complex_transform() {
        for n in [16usize, 17, 1000, 1001] {
            let bins = n / 2 + 1;
            let mut rng = channel_rng(1, 0);
            let half: Vec<Complex<f64>> = (0..bins)
                .map(|k| {
                    let im = if k == 0 || (n % 2 == 0 && k == bins - 1) {
                        0.0
                    } else {
                        unit_f64(&mut rng) - 0.5
                    };
                    Complex::new(unit_f64(&mut rng) - 0.5, im)
                })
                .collect();
            let mut fast = vec![0.0; n];
            RealInverse::new(n).process(&half, &mut fast);
            // direct evaluation of the inverse DFT
            for t in [0usize, 1, n / 3, n - 1] {
                let mut acc = half[0].re;
                for (k, h) in half.iter().enumerate().skip(1) {
                    let w = Complex::from_polar(1.0, 2.0 * PI * (k * t) as f64 / n as f64);
                    let mult = if n % 2 == 0 && k == bins - 1 {
                        1.0
                    } else {
                        2.0
                    };
                    acc += mult * (h * w).re;
                }
                assert!(
                    (fast[t] - acc).abs() < 1e-9,
                    "n {n} t {t}: {} vs {acc}",
                    fast[t]
                );
            }
        }
    }

    /// Welch estimates of generated drives follow the target PSD within ±1 dB across the band
    /// and lie ≥ 40 dB below it outside. The record (512 s at 1024 Hz) has lines 1/512 Hz apart
    /// with exact amplitudes and random phases; a Welch estimate with nfft 1024 (1 Hz bins, 1023
    /// Hann segments at 50 % overlap) has a relative standard deviation of about
    /// 1/sqrt(0.95 · 1023) ≈ 3 % per bin, so ±1 dB (−21 % / +26 %) is about seven standard
    /// deviations: a false failure over the ~180 bins tested is below 1e-9. Outside the band the
    /// only content is the fade's and the Hann window's leakage, far below −40 dB five bins away.
    #[test]
    fn generated_psd_follows_the_target() {
        use crate::dsp::{psd, WelchOptions};
        let shapes = [
            Psd::Flat,
            Psd::Pink,
            Psd::Table(vec![
                (10.0, 1e-3),
                (50.0, 1e-2),
                (100.0, 1e-2),
                (300.0, 1e-4),
            ]),
        ];
        for shape in shapes {
            let spec = RandomSpec {
                channels: 1,
                fs: 1024.0,
                duration: 512.0,
                band: (20.0, 200.0),
                rms: vec![2.0],
                psd: shape.clone(),
                seed: 11,
                fade: 1.0,
            };
            let u = random(&spec).unwrap();
            let est = psd(
                &u,
                &WelchOptions {
                    nfft: 1024,
                    ..WelchOptions::default()
                },
            )
            .unwrap();
            // the target density: shape × C with C fixed by the RMS
            let integral: f64 = (20..=200).map(|f| shape.level(f as f64)).sum::<f64>();
            let c = 4.0 / integral;
            let mut in_band = Vec::new();
            for (f, p) in est.f.iter().zip(est.channel(0)) {
                if *f >= 23.0 && *f <= 197.0 {
                    let target = shape.level(*f) * c;
                    let db = 10.0 * (p / target).log10();
                    assert!(db.abs() < 1.0, "{shape:?} at {f} Hz: {db:.2} dB");
                    in_band.push(*p);
                }
            }
            let floor = in_band.iter().cloned().fold(f64::INFINITY, f64::min);
            for (f, p) in est.f.iter().zip(est.channel(0)) {
                if (*f > 1.0 && *f < 15.0) || *f > 205.0 {
                    assert!(
                        10.0 * (p / floor).log10() < -40.0,
                        "{shape:?} at {f} Hz: {p} vs {floor}"
                    );
                }
            }
        }
    }

    #[test]
    fn sweeps_multisines_and_bursts() {
        // a linear sweep crosses zero about twice per cycle of its mean frequency
        let sw = sweep(&SweepSpec {
            channels: 1,
            fs: 2000.0,
            duration: 10.0,
            f0: 5.0,
            f1: 45.0,
            amplitude: 3.0,
            kind: SweepKind::Linear,
            fade: 0.0,
        })
        .unwrap();
        let x = sw.channel(0);
        let crossings = x
            .windows(2)
            .filter(|w| w[0] < 0.0 && w[1] >= 0.0 || w[0] > 0.0 && w[1] <= 0.0)
            .count();
        assert!(
            (crossings as f64 - 2.0 * 25.0 * 10.0).abs() <= 2.0,
            "{crossings}"
        );
        assert!((sw.max_abs()[0] - 3.0).abs() < 1e-3);
        // a multisine repeats exactly, meets its RMS, and Schroeder phases lower its crest factor
        let ms = MultisineSpec {
            channels: 2,
            fs: 512.0,
            period: 4.0,
            periods: 3,
            band: (1.0, 100.0),
            rms: vec![1.0],
            psd: Psd::Flat,
            seed: 5,
            schroeder: false,
        };
        let m = multisine(&ms).unwrap();
        assert_eq!(m.len(), 3 * 2048);
        assert_eq!(&m.channel(1)[..2048], &m.channel(1)[2048..4096]);
        assert!((m.rms()[0] - 1.0).abs() < 1e-9);
        let s = multisine(&MultisineSpec {
            schroeder: true,
            ..ms
        })
        .unwrap();
        let crest = |x: &Signals| x.max_abs()[0] / x.rms()[0];
        assert!(
            crest(&s) < 2.0 && crest(&s) < crest(&m),
            "{} vs {}",
            crest(&s),
            crest(&m)
        );
        // bursts: silent gaps, RMS over the bursts
        let b = burst(&BurstSpec {
            random: RandomSpec {
                channels: 1,
                fs: 256.0,
                duration: 10.0,
                band: (1.0, 50.0),
                rms: vec![0.5],
                psd: Psd::Flat,
                seed: 3,
                fade: 0.1,
            },
            on: 2.0,
            off: 0.5,
        })
        .unwrap();
        let x = b.channel(0);
        assert!(x[512..640].iter().all(|v| *v == 0.0));
        let active: Vec<f64> = x.iter().copied().filter(|v| *v != 0.0).collect();
        let rms = (active.iter().map(|v| v * v).sum::<f64>() / active.len() as f64).sqrt();
        assert!((rms - 0.5).abs() < 0.01, "{rms}");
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

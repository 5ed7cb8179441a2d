//! The frequency-domain inverse (RPC / ITFC style, thesis sec. 1.2, ch. 9): the FRF matrix
//! inverted line by line — a pseudo-inverse with SVD truncation (`rcond`) or Tikhonov
//! regularisation (`lambda`, relative to the largest singular value, or chosen per line from the
//! measurement's own noise: `Regularisation::Wiener`); least squares when there
//! are more responses than drives — and drives computed from desired responses either frame by
//! frame (windowed, 50 % overlap-add: the RPC way) or over the whole record at once (tapered and
//! zero padded, the inverse interpolated between the FRF's lines). Either way the frequency
//! resolution is fs / nfft: the property chapter 9 shows to be the method's weakness.

use super::{FdomainError, Frf};
use crate::dsp::{window, Window};
use crate::linalg::{complex_pinv_with, C64};
use crate::signal::Signals;
use realfft::RealFftPlanner;

/// How drives are computed from desired responses.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum DriveMode {
    /// Periodic-Hann frames of nfft samples, 50 % overlap-add.
    Frames,
    /// The whole record at once: `taper` s cosine tapers at both ends, zero padding to a power
    /// of two of at least length + nfft.
    Whole {
        /// Taper length at each end, s.
        taper: f64,
    },
}

/// Options of the inversion.
#[derive(Debug, Clone, PartialEq)]
pub struct InverseOptions {
    /// Singular values below `rcond` × the largest are dropped.
    pub rcond: f64,
    /// Tikhonov parameter relative to the largest singular value (0: none), when
    /// `regularisation` is `Given`.
    pub lambda: f64,
    /// Where the Tikhonov parameter comes from.
    pub regularisation: Regularisation,
    /// Lines outside `[lo, hi]` Hz give no drive (default: from the first line above DC to
    /// Nyquist).
    pub band: Option<(f64, f64)>,
    /// Lines whose multiple coherence is below this on any response give no drive (0: all
    /// lines are used).
    pub min_coherence: f64,
    /// Frames or whole record.
    pub mode: DriveMode,
}

impl Default for InverseOptions {
    fn default() -> Self {
        InverseOptions {
            rcond: 1e-3,
            lambda: 0.0,
            regularisation: Regularisation::Given,
            band: None,
            min_coherence: 0.0,
            mode: DriveMode::Frames,
        }
    }
}

/// Where the Tikhonov parameter of each line comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Regularisation {
    /// `InverseOptions::lambda` on every line.
    Given,
    /// Per line, the Wiener (minimum mean-square error) inverse (HᴴN⁻¹H + U⁻¹)⁻¹HᴴN⁻¹ with
    /// N = diag of the response noise densities the drives do not explain, (1 − γ²_j) G_yy,j
    /// (the FRF's own measurement of the rig's noise), and U = diag of the drive densities the
    /// FRF was measured with (`wiener_line`): responses count in units of their noise, so mixed
    /// units do not matter; singular values of the whitened H well above 1 are inverted, those
    /// the noise decides are damped, and lines the excitation did not reach give no drive. The
    /// responses to be reproduced are assumed to carry the identification's noise (the same
    /// transducers). Coherence estimated from n_d segments is biased up by about m / n_d, so
    /// the noise is under-estimated where few are averaged; a nonlinear rig's distortion counts
    /// as noise.
    Wiener,
}

/// One line's Wiener inverse (`Regularisation::Wiener`): with N = diag(noise) per response and
/// U = diag(drive) per drive, H̃ = N^(−½) H U^(½) (responses in units of their noise, drives in
/// units of the measured excitation), then H⁺ = U^(½) (H̃ᴴH̃ + I)⁻¹ H̃ᴴ N^(−½) — Tikhonov with
/// λ = 1 on H̃, so the responses' units do not matter. A response without measurable noise
/// keeps a floor of 1e-12 × the line's largest response power; drives the excitation did not
/// reach (U = 0) get nothing. Returns H⁺ (m × p), H's singular values and λ relative to σ_max(H̃)
/// (its inverse is the line's best signal-to-noise ratio).
fn wiener_line(
    h: &[C64],
    noise: &[f64],
    drive: &[f64],
    response_power: impl Fn(usize) -> f64,
    rcond: f64,
) -> Result<(Vec<C64>, Vec<f64>, f64), FdomainError> {
    let (p, m) = (noise.len(), drive.len());
    let top = (0..p).map(&response_power).fold(0.0f64, f64::max);
    let floor = 1e-12 * top + f64::MIN_POSITIVE;
    let ni: Vec<f64> = noise.iter().map(|n| 1.0 / n.max(floor).sqrt()).collect();
    let us: Vec<f64> = drive.iter().map(|u| u.sqrt()).collect();
    let zero = C64::new(0.0, 0.0);
    let s = crate::linalg::complex_pinv(h, p, m, 0.0, 0.0)?.1;
    if us.iter().all(|u| *u == 0.0) {
        return Ok((vec![zero; m * p], s, f64::INFINITY));
    }
    let ht: Vec<C64> = (0..p * m).map(|x| h[x] * (ni[x / m] * us[x % m])).collect();
    let mut lam = f64::INFINITY;
    let (pt, _) = complex_pinv_with(&ht, p, m, rcond, |smax| {
        lam = if smax > 0.0 {
            1.0 / smax
        } else {
            f64::INFINITY
        };
        lam.min(1e150)
    })?;
    // H⁺ = U^½ H̃⁺ N^(−½): row a scaled by √U_a, column j by 1/√N_j
    let pinv: Vec<C64> = (0..m * p)
        .map(|x| pt[x] * (us[x / p] * ni[x % p]))
        .collect();
    Ok((pinv, s, lam))
}

/// The inverted FRF: per line, the m × p matrix from responses to drives.
#[derive(Debug, Clone, PartialEq)]
pub struct FrfInverse {
    /// The FRF it inverts.
    pub frf: Frf,
    /// H⁺ per line, row-major m × p: `hinv[(k · m + d) · p + c]`; zero outside the band.
    pub hinv: Vec<C64>,
    /// How it was made.
    pub options: InverseOptions,
    /// Lines used (inside the band and coherent enough).
    pub used: Vec<bool>,
    /// Condition number σ_max / σ_min of H per line.
    pub condition: Vec<f64>,
    /// The Tikhonov parameter of every line, relative to its σ_max (`lambda` everywhere when
    /// given; with `Regularisation::Wiener` relative to the whitened H̃'s σ_max, 1 / σ_max(H̃)).
    pub lambda: Vec<f64>,
}

/// A per-line matrix applied to signals by overlap-add: the FRF inverse's H⁺ (responses to
/// drives) or the FRF's own H (drives to responses, `Frf::simulate`).
pub(crate) struct LineFilter<'a> {
    /// Per line, row-major `outs × ins`.
    pub lines: &'a [C64],
    /// Lines applied (the others give nothing).
    pub used: &'a [bool],
    /// Output and input channels.
    pub outs: usize,
    pub ins: usize,
    /// Frame length (the FRF's segment length).
    pub nfft: usize,
}

impl LineFilter<'_> {
    /// Overlap-add over periodic-Hann frames at 50 % (Σ w = 1). The frames are shared between
    /// two threads in two fixed halves; each adds into a buffer covering only the samples its
    /// frames touch, and the two are summed where they overlap: the same bits on any machine.
    pub(crate) fn frames(&self, desired: &Signals) -> Vec<f64> {
        let n = desired.len();
        let m = self.outs;
        let nfft = self.nfft as isize;
        let hop = nfft / 2;
        // frames start half a frame before the record so every sample is covered twice
        let starts: Vec<isize> = (0..)
            .map(|t| -hop + t * hop)
            .take_while(|s| *s < n as isize)
            .collect();
        let mid = starts.len() / 2;
        let (a, b) = starts.split_at(mid);
        // sample ranges: a's frames end before `split + nfft`, b's begin at `split`
        let split = b.first().map_or(n, |s| (*s).max(0) as usize).min(n);
        let a_end = (split + nfft as usize).min(n);
        let (first, second) = std::thread::scope(|sc| {
            let h = sc.spawn(|| self.frames_into(desired, b, split, n));
            (self.frames_into(desired, a, 0, a_end), h.join())
        });
        // a panicking worker would be a programming error; its half is then recomputed here
        let second = second.unwrap_or_else(|_| self.frames_into(desired, b, split, n));
        let (la, lb) = (a_end, n - split);
        let mut out = Vec::with_capacity(m * n);
        for d in 0..m {
            let fa = &first[d * la..(d + 1) * la];
            let fb = &second[d * lb..(d + 1) * lb];
            out.extend_from_slice(&fa[..split]);
            out.extend(fa[split..].iter().zip(fb).map(|(x, y)| x + y));
            out.extend_from_slice(&fb[a_end - split..]);
        }
        out
    }

    /// The frames at `starts` added into a buffer of samples `lo..hi` (channel-major).
    fn frames_into(&self, desired: &Signals, starts: &[isize], lo: usize, hi: usize) -> Vec<f64> {
        let (m, p) = (self.outs, self.ins);
        let nfft = self.nfft;
        let nf = nfft / 2 + 1;
        let n = desired.len();
        let w = window(Window::Hann, nfft);
        let mut planner = RealFftPlanner::<f64>::new();
        let fwd = planner.plan_fft_forward(nfft);
        let inv = planner.plan_fft_inverse(nfft);
        let zero = C64::new(0.0, 0.0);
        let mut spec = vec![vec![zero; nf]; p];
        let mut out_spec = vec![vec![zero; nf]; m];
        let mut seg = vec![0.0; nfft];
        let mut col = vec![zero; p];
        let mut scratch = vec![zero; fwd.get_scratch_len().max(inv.get_scratch_len())];
        let len = hi - lo;
        // written, not calloc'ed: the pages are touched once, by this thread
        let mut out = Vec::with_capacity(m * len);
        out.resize(m * len, 0.0);
        let chans: Vec<&[f64]> = desired.iter_channels().collect();
        let scale = 1.0 / nfft as f64;
        for &start in starts {
            for (c, x) in chans.iter().enumerate() {
                for (i, v) in seg.iter_mut().enumerate() {
                    let t = start + i as isize;
                    *v = if t >= 0 && (t as usize) < n {
                        x[t as usize] * w[i]
                    } else {
                        0.0
                    };
                }
                // lengths are consistent by construction
                let _ = fwd.process_with_scratch(&mut seg, &mut spec[c], &mut scratch);
            }
            // per line, all drives at once: U_k = H⁺_k X_k
            for k in 0..nf {
                if !self.used[k] {
                    for o in out_spec.iter_mut() {
                        o[k] = zero;
                    }
                    continue;
                }
                for (cv, s) in col.iter_mut().zip(&spec) {
                    *cv = s[k];
                }
                let hk = &self.lines[k * m * p..(k + 1) * m * p];
                for (d, o) in out_spec.iter_mut().enumerate() {
                    o[k] = hk[d * p..(d + 1) * p]
                        .iter()
                        .zip(&col)
                        .map(|(h, x)| h * x)
                        .sum();
                }
            }
            for (d, os) in out_spec.iter_mut().enumerate() {
                // a real signal's DC and Nyquist lines are real
                os[0].im = 0.0;
                if nfft.is_multiple_of(2) {
                    os[nf - 1].im = 0.0;
                }
                let _ = inv.process_with_scratch(os, &mut seg, &mut scratch);
                let o = &mut out[d * len..(d + 1) * len];
                for (i, v) in seg.iter().enumerate() {
                    let t = start + i as isize;
                    if t >= lo as isize && (t as usize) < hi {
                        o[t as usize - lo] += v * scale;
                    }
                }
            }
        }
        out
    }
}

impl FrfInverse {
    /// Inverts `frf` line by line.
    pub fn new(frf: Frf, o: &InverseOptions) -> Result<FrfInverse, FdomainError> {
        if !(o.rcond.is_finite() && (0.0..1.0).contains(&o.rcond)) {
            return Err(FdomainError::Invalid(format!(
                "rcond {} must lie in [0, 1)",
                o.rcond
            )));
        }
        if !(o.lambda.is_finite() && o.lambda >= 0.0) {
            return Err(FdomainError::Invalid(format!(
                "lambda {} must be finite and not negative",
                o.lambda
            )));
        }
        if !(0.0..=1.0).contains(&o.min_coherence) {
            return Err(FdomainError::Invalid(format!(
                "min_coherence {} must lie in [0, 1]",
                o.min_coherence
            )));
        }
        let nyq = frf.fs / 2.0;
        let (lo, hi) = o.band.unwrap_or((frf.df(), nyq));
        if !(lo >= 0.0 && hi > lo && hi <= nyq) {
            return Err(FdomainError::Invalid(format!(
                "band [{lo}, {hi}] Hz must satisfy 0 ≤ lo < hi ≤ {nyq} Hz (the Nyquist frequency)"
            )));
        }
        if let DriveMode::Whole { taper } = o.mode {
            if !(taper.is_finite() && taper >= 0.0) {
                return Err(FdomainError::Invalid(format!(
                    "taper {taper} s must not be negative"
                )));
            }
        }
        let (m, p) = (frf.inputs(), frf.outputs());
        if p < m {
            return Err(FdomainError::Invalid(format!(
                "{p} responses cannot determine {m} drives; every drive needs at least one \
                 response (more responses than drives are solved by least squares)"
            )));
        }
        let coh = if o.min_coherence > 0.0 {
            Some(frf.multiple_coherence()?)
        } else {
            None
        };
        let nf = frf.lines();
        let mut hinv = vec![C64::new(0.0, 0.0); nf * m * p];
        let mut used = vec![false; nf];
        let mut condition = vec![f64::INFINITY; nf];
        let power = match o.regularisation {
            Regularisation::Given => None,
            Regularisation::Wiener => Some(frf.noise_and_drive_power()?),
        };
        let mut lambda = vec![o.lambda; nf];
        for k in 0..nf {
            let (pinv, s) = match &power {
                None => complex_pinv_with(frf.line(k), p, m, o.rcond, |_| o.lambda)?,
                Some((noise, drive)) => {
                    let (pinv, s, l) = wiener_line(
                        frf.line(k),
                        &noise[k * p..(k + 1) * p],
                        &drive[k * m..(k + 1) * m],
                        |j| frf.response_power(k, j),
                        o.rcond,
                    )?;
                    lambda[k] = l;
                    (pinv, s)
                }
            };
            let smin = s.last().copied().unwrap_or(0.0);
            if smin > 0.0 {
                condition[k] = s[0] / smin;
            }
            let f = frf.f[k];
            let coherent = coh
                .as_ref()
                .is_none_or(|c| c[k * p..(k + 1) * p].iter().all(|g| *g >= o.min_coherence));
            if f >= lo - 1e-9 * frf.df() && f <= hi + 1e-9 * frf.df() && coherent {
                used[k] = true;
                hinv[k * m * p..(k + 1) * m * p].copy_from_slice(&pinv);
            }
        }
        Ok(FrfInverse {
            frf,
            hinv,
            options: o.clone(),
            used,
            condition,
            lambda,
        })
    }

    /// Number of drives.
    pub fn drives_count(&self) -> usize {
        self.frf.inputs()
    }
    /// Number of responses read.
    pub fn responses_count(&self) -> usize {
        self.frf.outputs()
    }

    /// The drives for `desired` (p channels at the FRF's fs), same length.
    pub fn drives(&self, desired: &Signals) -> Result<Signals, FdomainError> {
        let (m, p) = (self.frf.inputs(), self.frf.outputs());
        if desired.channels() != p {
            return Err(FdomainError::Invalid(format!(
                "the FRF inverse reads {p} responses but the desired signals have {} channels",
                desired.channels()
            )));
        }
        if (desired.fs() - self.frf.fs).abs() > 1e-9 * self.frf.fs {
            return Err(FdomainError::Invalid(format!(
                "the desired responses are at {} Hz but the FRF was measured at {} Hz",
                desired.fs(),
                self.frf.fs
            )));
        }
        let data = match self.options.mode {
            DriveMode::Frames => LineFilter {
                lines: &self.hinv,
                used: &self.used,
                outs: m,
                ins: p,
                nfft: self.frf.nfft,
            }
            .frames(desired),
            DriveMode::Whole { taper } => self.whole(desired, taper),
        };
        Signals::from_channel_major(
            desired.fs(),
            self.frf.inputs.clone(),
            vec![String::new(); m],
            data,
        )
        .map_err(FdomainError::from)
    }

    /// One transform of the whole record, tapered and zero padded; H⁺ interpolated linearly
    /// between the FRF's lines.
    fn whole(&self, desired: &Signals, taper: f64) -> Vec<f64> {
        let (m, p) = (self.frf.inputs(), self.frf.outputs());
        let n = desired.len();
        let len = (n + self.frf.nfft).next_power_of_two();
        let nf = len / 2 + 1;
        let nt = ((taper * desired.fs()).round() as usize).min(n / 2);
        let mut planner = RealFftPlanner::<f64>::new();
        let fwd = planner.plan_fft_forward(len);
        let inv = planner.plan_fft_inverse(len);
        let zero = C64::new(0.0, 0.0);
        let mut scratch = vec![zero; fwd.get_scratch_len().max(inv.get_scratch_len())];
        let mut buf = vec![0.0; len];
        let mut spec = vec![vec![zero; nf]; p];
        for (c, x) in desired.iter_channels().enumerate() {
            buf[..n].copy_from_slice(x);
            buf[n..].iter_mut().for_each(|v| *v = 0.0);
            for i in 0..nt {
                let g = 0.5 - 0.5 * (std::f64::consts::PI * (i as f64 + 0.5) / nt as f64).cos();
                buf[i] *= g;
                buf[n - 1 - i] *= g;
            }
            let _ = fwd.process_with_scratch(&mut buf, &mut spec[c], &mut scratch);
        }
        let ratio = self.frf.nfft as f64 / len as f64;
        let lines = self.frf.lines();
        let mut out = vec![0.0; m * n];
        let mut out_spec = vec![zero; nf];
        for d in 0..m {
            for (q, os) in out_spec.iter_mut().enumerate() {
                let x = q as f64 * ratio;
                let k0 = (x.floor() as usize).min(lines - 1);
                let k1 = (k0 + 1).min(lines - 1);
                // no drive where either neighbouring line is outside the band
                if !(self.used[k0] && self.used[k1]) {
                    *os = zero;
                    continue;
                }
                let t = x - k0 as f64;
                let r0 = &self.hinv[(k0 * m + d) * p..(k0 * m + d + 1) * p];
                let r1 = &self.hinv[(k1 * m + d) * p..(k1 * m + d + 1) * p];
                *os = (0..p)
                    .map(|c| (r0[c] * (1.0 - t) + r1[c] * t) * spec[c][q])
                    .sum();
            }
            out_spec[0].im = 0.0;
            out_spec[nf - 1].im = 0.0;
            let _ = inv.process_with_scratch(&mut out_spec, &mut buf, &mut scratch);
            for (o, v) in out[d * n..(d + 1) * n].iter_mut().zip(&buf) {
                *o = v / len as f64;
            }
        }
        out
    }
}

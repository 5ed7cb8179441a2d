//! Spectral estimates by Welch's method: one-sided power (and cross-power) spectral densities
//! averaged over overlapping, windowed, detrended segments.
//!
//! Scaling (density, unit²/Hz): `P(f_k) = c_k · E[conj(X_i(f_k)) · X_j(f_k)] / (fs · Σ w²)` with
//! `c_k = 2` except at DC and Nyquist (`c_k = 1`), so that `Σ P(f_k) · Δf` is the mean square.
//! Each channel is transformed once per segment and every cross-spectrum is formed from those
//! transforms by products (never recomputed per pair); auto-spectra of a record with itself use
//! the Hermitian symmetry `S_ji = conj(S_ij)`. Segments are summed in two fixed halves, on two
//! threads, so the result does not depend on the machine's core count.

use crate::signal::Signals;
use realfft::RealFftPlanner;
use rustfft::num_complex::Complex;
use std::f64::consts::PI;

/// Segment window.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Window {
    /// Periodic Hann.
    Hann,
    /// Periodic flat-top (five-term, for amplitude accuracy).
    FlatTop,
    /// No window.
    Rect,
}

/// Per-segment trend removal.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Detrend {
    /// Nothing removed.
    None,
    /// The mean removed.
    Mean,
    /// The least-squares line removed.
    Linear,
}

/// Options of a Welch estimate.
#[derive(Debug, Clone, PartialEq)]
pub struct WelchOptions {
    /// Segment length (samples).
    pub nfft: usize,
    /// Overlap as a fraction of the segment, in [0, 1).
    pub overlap: f64,
    /// Window.
    pub window: Window,
    /// Trend removal per segment.
    pub detrend: Detrend,
}

impl Default for WelchOptions {
    fn default() -> Self {
        WelchOptions {
            nfft: 4096,
            overlap: 0.5,
            window: Window::Hann,
            detrend: Detrend::Mean,
        }
    }
}

/// Auto-spectra: one real density per channel.
#[derive(Debug, Clone, PartialEq)]
pub struct Spectrum {
    /// Frequencies, Hz (`k · fs / nfft`).
    pub f: Vec<f64>,
    /// Channel names.
    pub names: Vec<String>,
    /// Units of the density (`unit²/Hz`).
    pub units: Vec<String>,
    /// Densities, channel-major (`channels × f.len()`).
    pub values: Vec<f64>,
    /// Number of averaged segments.
    pub segments: usize,
}

/// Cross-spectra `S_ij = E[conj(X_i) Y_j]` of every channel `i` of x with every channel `j` of y.
#[derive(Debug, Clone, PartialEq)]
pub struct CrossSpectrum {
    /// Frequencies, Hz.
    pub f: Vec<f64>,
    /// Names of x's channels (rows).
    pub rows: Vec<String>,
    /// Names of y's channels (columns).
    pub cols: Vec<String>,
    /// `values[(i · cols + j) · nf + k]`.
    pub values: Vec<Complex<f64>>,
    /// Number of averaged segments.
    pub segments: usize,
}

impl Spectrum {
    /// Number of frequency lines.
    pub fn lines(&self) -> usize {
        self.f.len()
    }
    /// Density of channel `c`.
    pub fn channel(&self, c: usize) -> &[f64] {
        &self.values[c * self.f.len()..(c + 1) * self.f.len()]
    }
    /// RMS in `[lo, hi]` Hz per channel: `sqrt(Σ P·Δf)` over the lines in the band.
    pub fn band_rms(&self, lo: f64, hi: f64) -> Vec<f64> {
        let df = if self.f.len() > 1 {
            self.f[1] - self.f[0]
        } else {
            0.0
        };
        (0..self.names.len())
            .map(|c| {
                self.channel(c)
                    .iter()
                    .zip(&self.f)
                    .filter(|(_, f)| **f >= lo && **f <= hi)
                    .map(|(p, _)| p * df)
                    .sum::<f64>()
                    .sqrt()
            })
            .collect()
    }
}

impl CrossSpectrum {
    /// `S_ij` over frequency.
    pub fn pair(&self, i: usize, j: usize) -> &[Complex<f64>] {
        let nf = self.f.len();
        let at = (i * self.cols.len() + j) * nf;
        &self.values[at..at + nf]
    }
}

/// The periodic window of length `n`.
pub fn window(kind: Window, n: usize) -> Vec<f64> {
    let x = |i: usize| 2.0 * PI * i as f64 / n as f64;
    match kind {
        Window::Rect => vec![1.0; n],
        Window::Hann => (0..n).map(|i| 0.5 - 0.5 * x(i).cos()).collect(),
        Window::FlatTop => {
            const A: [f64; 5] = [
                0.215_578_95,
                0.416_631_58,
                0.277_263_158,
                0.083_578_947,
                0.006_947_368,
            ];
            (0..n)
                .map(|i| {
                    A[0] - A[1] * x(i).cos() + A[2] * (2.0 * x(i)).cos() - A[3] * (3.0 * x(i)).cos()
                        + A[4] * (4.0 * x(i)).cos()
                })
                .collect()
        }
    }
}

/// Removes a trend in place.
pub fn detrend_in_place(x: &mut [f64], kind: Detrend) {
    let n = x.len();
    if n == 0 {
        return;
    }
    match kind {
        Detrend::None => {}
        Detrend::Mean => {
            let m = x.iter().sum::<f64>() / n as f64;
            x.iter_mut().for_each(|v| *v -= m);
        }
        Detrend::Linear => {
            // least squares on t = i − (n−1)/2, where Σt = 0
            let tm = (n as f64 - 1.0) / 2.0;
            let m = x.iter().sum::<f64>() / n as f64;
            let (mut stt, mut sty) = (0.0, 0.0);
            for (i, v) in x.iter().enumerate() {
                let t = i as f64 - tm;
                stt += t * t;
                sty += t * v;
            }
            let slope = if stt > 0.0 { sty / stt } else { 0.0 };
            for (i, v) in x.iter_mut().enumerate() {
                *v -= m + slope * (i as f64 - tm);
            }
        }
    }
}

fn segments(n: usize, o: &WelchOptions) -> Result<(usize, usize), String> {
    if o.nfft < 8 {
        return Err(format!("nfft {} is too small; use at least 8", o.nfft));
    }
    if !(0.0..1.0).contains(&o.overlap) {
        return Err(format!("overlap {} must lie in [0, 1)", o.overlap));
    }
    if n < o.nfft {
        return Err(format!(
            "the record has {n} samples, fewer than one segment of nfft {}; use a smaller nfft",
            o.nfft
        ));
    }
    let step = ((o.nfft as f64) * (1.0 - o.overlap)).round().max(1.0) as usize;
    Ok((step, (n - o.nfft) / step + 1))
}

/// Refuses spectra that would not fit the memory budget: `spectra` per-line spectra of
/// `bytes_each` (accumulated in two halves, so kept twice), besides the `channels` transforms of a
/// segment each half keeps — checked before anything is allocated.
pub fn check_spectra(
    spectra: usize,
    bytes_each: u128,
    channels: usize,
    o: &WelchOptions,
) -> Result<(), String> {
    let nf = (o.nfft / 2 + 1) as u128;
    let bytes = (spectra as u128)
        .saturating_mul(nf)
        .saturating_mul(bytes_each)
        .saturating_mul(2)
        .saturating_add((channels as u128).saturating_mul(nf).saturating_mul(32));
    crate::budget::check(
        "the spectra",
        bytes,
        &format!(
            "{spectra} spectra of {nf} lines (nfft {}); use a smaller nfft or fewer channels",
            o.nfft
        ),
    )
}

/// Transforms every channel of every segment in `range` and hands the spectra to `each`.
fn for_segments(
    sigs: &[&Signals],
    o: &WelchOptions,
    step: usize,
    range: std::ops::Range<usize>,
    mut each: impl FnMut(&[Vec<Complex<f64>>]),
) {
    let nfft = o.nfft;
    let w = window(o.window, nfft);
    let fft = RealFftPlanner::<f64>::new().plan_fft_forward(nfft);
    let chans: Vec<&[f64]> = sigs.iter().flat_map(|s| s.iter_channels()).collect();
    let mut spectra = vec![vec![Complex::new(0.0, 0.0); nfft / 2 + 1]; chans.len()];
    let mut seg = vec![0.0; nfft];
    let mut scratch = fft.make_scratch_vec();
    let (first, count) = (range.start, range.len());
    for s in range {
        // progress inside labelled work on this thread (the first half's thread)
        crate::progress::step(s - first, count);
        let at = s * step;
        for (c, x) in chans.iter().enumerate() {
            seg.copy_from_slice(&x[at..at + nfft]);
            detrend_in_place(&mut seg, o.detrend);
            for (v, wv) in seg.iter_mut().zip(&w) {
                *v *= wv;
            }
            // lengths are consistent by construction; a failure would be a programming error
            let _ = fft.process_with_scratch(&mut seg, &mut spectra[c], &mut scratch);
        }
        each(&spectra);
    }
    crate::progress::step(count, count);
}

fn scale(nfft: usize, fs: f64, w: Window) -> Vec<f64> {
    let s2: f64 = window(w, nfft).iter().map(|v| v * v).sum();
    let nf = nfft / 2 + 1;
    (0..nf)
        .map(|k| {
            let c = if k == 0 || (nfft.is_multiple_of(2) && k == nf - 1) {
                1.0
            } else {
                2.0
            };
            c / (fs * s2)
        })
        .collect()
}

/// Runs `f` over the two fixed halves of `0..nseg` on two threads, each into its own accumulator of
/// `len` values starting at `zero`, and returns their sum (the same on any machine).
fn accumulate_halves<T>(
    nseg: usize,
    len: usize,
    zero: T,
    f: impl Fn(std::ops::Range<usize>, &mut [T]) + Sync,
) -> Vec<T>
where
    T: Copy + Send + std::ops::AddAssign,
{
    let mid = nseg / 2;
    let f = &f;
    // the first half's segments tell the progress (the other thread keeps pace), once the
    // spectra take a second: a lab-size spectral matrix takes minutes
    let (mut first, second) = crate::progress::labelled("Welch spectra", || {
        std::thread::scope(|sc| {
            let h = sc.spawn(move || {
                let mut acc = vec![zero; len];
                f(mid..nseg, &mut acc);
                acc
            });
            let mut acc = vec![zero; len];
            f(0..mid, &mut acc);
            (acc, h.join())
        })
    });
    // a panicking worker would be a programming error; its half is then recomputed here
    let second = second.unwrap_or_else(|_| {
        let mut acc = vec![zero; len];
        f(mid..nseg, &mut acc);
        acc
    });
    for (a, b) in first.iter_mut().zip(second) {
        *a += b;
    }
    first
}

/// Welch auto-spectra of every channel.
pub fn psd(sig: &Signals, o: &WelchOptions) -> Result<Spectrum, String> {
    let (step, nseg) = segments(sig.len(), o)?;
    let nf = o.nfft / 2 + 1;
    let ch = sig.channels();
    check_spectra(ch, 8, ch, o)?;
    let mut values = accumulate_halves(nseg, ch * nf, 0.0, |r, acc| {
        for_segments(&[sig], o, step, r, |sp| {
            for (c, x) in sp.iter().enumerate() {
                for (a, v) in acc[c * nf..(c + 1) * nf].iter_mut().zip(x) {
                    *a += v.norm_sqr();
                }
            }
        });
    });
    let sc = scale(o.nfft, sig.fs(), o.window);
    for c in 0..ch {
        for (k, v) in values[c * nf..(c + 1) * nf].iter_mut().enumerate() {
            *v *= sc[k] / nseg as f64;
        }
    }
    Ok(Spectrum {
        f: (0..nf)
            .map(|k| k as f64 * sig.fs() / o.nfft as f64)
            .collect(),
        names: sig.names().to_vec(),
        units: sig.units().iter().map(|u| density_unit(u)).collect(),
        values,
        segments: nseg,
    })
}

/// The unit of a power spectral density of a signal in `unit`: "g" → "g²/Hz", a compound unit
/// in brackets ("m/s^2" → "(m/s^2)²/Hz", "N m" → "(N m)²/Hz"), none → "1/Hz".
pub fn density_unit(unit: &str) -> String {
    let u = unit.trim();
    if u.is_empty() {
        return "1/Hz".into();
    }
    let simple = u
        .chars()
        .all(|c| c.is_alphanumeric() || c == '%' || c == '°')
        && !u.chars().any(|c| c.is_ascii_digit() || "²³".contains(c));
    if simple {
        format!("{u}²/Hz")
    } else {
        format!("({u})²/Hz")
    }
}

/// Welch cross-spectra of every channel of `x` with every channel of `y` (same fs and length).
/// When `y` is `x` itself, each channel is transformed once and only `i ≤ j` is multiplied.
pub fn csd(x: &Signals, y: &Signals, o: &WelchOptions) -> Result<CrossSpectrum, String> {
    if x.fs() != y.fs() || x.len() != y.len() {
        return Err(format!(
            "cross-spectra need records of the same fs and length: {} vs {}",
            x.shape(),
            y.shape()
        ));
    }
    let same = std::ptr::eq(x.data().as_ptr(), y.data().as_ptr()) && x.channels() == y.channels();
    let (step, nseg) = segments(x.len(), o)?;
    let nf = o.nfft / 2 + 1;
    let (nx, ny) = (x.channels(), y.channels());
    check_spectra(nx.saturating_mul(ny), 16, nx + ny, o)?;
    let inputs: Vec<&Signals> = if same { vec![x] } else { vec![x, y] };
    let zero = Complex::new(0.0, 0.0);
    let mut values = accumulate_halves(nseg, nx * ny * nf, zero, |r, acc| {
        for_segments(&inputs, o, step, r, |sp| {
            let (xs, ys) = if same { (sp, sp) } else { sp.split_at(nx) };
            for (i, xi) in xs.iter().enumerate().take(nx) {
                let j0 = if same { i } else { 0 };
                for (j, yj) in ys.iter().enumerate().take(ny).skip(j0) {
                    let at = (i * ny + j) * nf;
                    for ((a, p), q) in acc[at..at + nf].iter_mut().zip(xi).zip(yj) {
                        *a += p.conj() * q;
                    }
                }
            }
        });
    });
    let sc = scale(o.nfft, x.fs(), o.window);
    for i in 0..nx {
        for j in 0..ny {
            let at = (i * ny + j) * nf;
            for k in 0..nf {
                values[at + k] *= sc[k] / nseg as f64;
            }
        }
    }
    if same {
        for i in 0..nx {
            for j in 0..i {
                for k in 0..nf {
                    values[(i * ny + j) * nf + k] = values[(j * ny + i) * nf + k].conj();
                }
            }
        }
    }
    Ok(CrossSpectrum {
        f: (0..nf).map(|k| k as f64 * x.fs() / o.nfft as f64).collect(),
        rows: x.names().to_vec(),
        cols: y.names().to_vec(),
        values,
        segments: nseg,
    })
}

/// The full spectral matrix of every channel of `sigs` together (same fs and length): with `z`
/// the channels of all of them in order, `S_ab = E[conj(Z_a) Z_b]` (density scaling as `csd`),
/// stored `values[(a · n + b) · nf + k]`. Each channel is transformed once per segment; only
/// `a ≤ b` is accumulated (in blocks of lines that stay in cache) and the rest filled by
/// `S_ba = conj(S_ab)`. This is the one pass FRF estimation needs: inputs and outputs stacked.
pub fn spectral_matrix(sigs: &[&Signals], o: &WelchOptions) -> Result<CrossSpectrum, String> {
    let Some(first) = sigs.first() else {
        return Err("a spectral matrix needs at least one record".into());
    };
    for s in sigs {
        if s.fs() != first.fs() || s.len() != first.len() {
            return Err(format!(
                "a spectral matrix needs records of the same fs and length: {} vs {}",
                first.shape(),
                s.shape()
            ));
        }
    }
    let (step, nseg) = segments(first.len(), o)?;
    let nf = o.nfft / 2 + 1;
    let n: usize = sigs.iter().map(|s| s.channels()).sum();
    // the a ≤ b accumulators twice, then the full n × n matrix once
    check_spectra(n.saturating_mul(n), 16 * 3 / 2 + 1, n, o)?;
    let pairs: Vec<(usize, usize)> = (0..n).flat_map(|a| (a..n).map(move |b| (a, b))).collect();
    const BLOCK: usize = 64;
    let zero = Complex::new(0.0, 0.0);
    // accumulator laid out block by block: for lines [k0, k0 + BLOCK), pair p at (p · BLOCK)
    let nblocks = nf.div_ceil(BLOCK);
    let per_block = pairs.len() * BLOCK;
    let acc = accumulate_halves(nseg, nblocks * per_block, zero, |r, acc| {
        for_segments(sigs, o, step, r, |sp| {
            for blk in 0..nblocks {
                let k0 = blk * BLOCK;
                let k1 = (k0 + BLOCK).min(nf);
                let a_blk = &mut acc[blk * per_block..(blk + 1) * per_block];
                for (pi, &(a, b)) in pairs.iter().enumerate() {
                    let dst = &mut a_blk[pi * BLOCK..pi * BLOCK + (k1 - k0)];
                    for ((d, p), q) in dst.iter_mut().zip(&sp[a][k0..k1]).zip(&sp[b][k0..k1]) {
                        *d += p.conj() * q;
                    }
                }
            }
        });
    });
    let sc = scale(o.nfft, first.fs(), o.window);
    let mut values = vec![zero; n * n * nf];
    for blk in 0..nblocks {
        let k0 = blk * BLOCK;
        let k1 = (k0 + BLOCK).min(nf);
        for (pi, &(a, b)) in pairs.iter().enumerate() {
            for k in k0..k1 {
                let v = acc[blk * per_block + pi * BLOCK + (k - k0)] * (sc[k] / nseg as f64);
                values[(a * n + b) * nf + k] = v;
                values[(b * n + a) * nf + k] = v.conj();
            }
        }
    }
    let names: Vec<String> = sigs.iter().flat_map(|s| s.names().to_vec()).collect();
    Ok(CrossSpectrum {
        f: (0..nf)
            .map(|k| k as f64 * first.fs() / o.nfft as f64)
            .collect(),
        rows: names.clone(),
        cols: names,
        values,
        segments: nseg,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn density_units_bracket_compound_units() {
        assert_eq!(density_unit("g"), "g²/Hz");
        assert_eq!(density_unit("µε"), "µε²/Hz");
        assert_eq!(density_unit("kN"), "kN²/Hz");
        assert_eq!(density_unit("m/s^2"), "(m/s^2)²/Hz");
        assert_eq!(density_unit("m/s²"), "(m/s²)²/Hz");
        assert_eq!(density_unit("N m"), "(N m)²/Hz");
        assert_eq!(density_unit("m2"), "(m2)²/Hz");
        assert_eq!(density_unit(""), "1/Hz");
    }
    use crate::excite::{random, Psd, RandomSpec};

    fn noise(ch: usize, n: usize, seed: u64) -> Signals {
        random(&RandomSpec {
            channels: ch,
            fs: 1000.0,
            duration: n as f64 / 1000.0,
            band: (0.0, 500.0),
            rms: vec![1.0],
            psd: Psd::Flat,
            seed,
            fade: 0.0,
        })
        .unwrap()
    }

    #[test]
    fn the_spectral_matrix_is_every_cross_spectrum_at_once() {
        let x = noise(2, 1 << 14, 21);
        let y = noise(3, 1 << 14, 22);
        let o = WelchOptions {
            nfft: 256,
            ..WelchOptions::default()
        };
        let s = spectral_matrix(&[&x, &y], &o).unwrap();
        assert_eq!(s.rows.len(), 5);
        let c = csd(&x, &y, &o).unwrap();
        let xx = csd(&x, &x, &o).unwrap();
        let scale = xx.pair(0, 0)[10].norm();
        for i in 0..2 {
            for j in 0..3 {
                for (a, b) in s.pair(i, 2 + j).iter().zip(c.pair(i, j)) {
                    assert!((a - b).norm() <= 1e-12 * scale, "{a} {b}");
                }
                for (a, b) in s.pair(2 + j, i).iter().zip(c.pair(i, j)) {
                    assert!((a - b.conj()).norm() <= 1e-12 * scale);
                }
            }
            for (a, b) in s.pair(i, i).iter().zip(xx.pair(i, i)) {
                assert!((a - b).norm() <= 1e-12 * scale && a.im == 0.0);
            }
        }
    }

    #[test]
    fn white_noise_is_flat_within_its_confidence_interval() {
        let x = noise(1, 1 << 18, 3);
        let o = WelchOptions {
            nfft: 1024,
            ..WelchOptions::default()
        };
        let s = psd(&x, &o).unwrap();
        // unit variance over 500 Hz: density 1/500 per Hz
        let level = 1.0 / 500.0;
        // 511 Hann segments at 50 % overlap ≈ 1.9·(K) equivalent degrees of freedom per line;
        // the relative standard deviation of a line is about 1/sqrt(0.95·K) ≈ 0.046; allow 5σ
        let k = s.segments as f64;
        let tol = 5.0 / (0.95 * k).sqrt();
        for (f, p) in s.f.iter().zip(s.channel(0)).skip(2) {
            if *f < 495.0 {
                assert!(((p - level) / level).abs() < tol, "{f} Hz: {p} vs {level}");
            }
        }
        // Parseval: the integral of the density is the variance
        let total: f64 = s.channel(0).iter().sum::<f64>() * (s.f[1] - s.f[0]);
        assert!((total - 1.0).abs() < 0.01, "{total}");
    }

    #[test]
    fn cross_spectra_of_a_record_with_itself() {
        let x = noise(3, 1 << 15, 5);
        let o = WelchOptions {
            nfft: 512,
            ..WelchOptions::default()
        };
        let a = psd(&x, &o).unwrap();
        let c = csd(&x, &x, &o).unwrap();
        let other = x.select(&[0, 1, 2]).unwrap(); // a copy: the general path
        let g = csd(&x, &other, &o).unwrap();
        for i in 0..3 {
            for (p, q) in c.pair(i, i).iter().zip(a.channel(i)) {
                assert!((p.re - q).abs() < 1e-12 * q.max(1e-9) && p.im.abs() < 1e-15);
            }
            for j in 0..3 {
                for (p, q) in c.pair(i, j).iter().zip(g.pair(i, j)) {
                    assert!((p - q).norm() < 1e-12 * q.norm().max(1e-9));
                }
                for (p, q) in c.pair(i, j).iter().zip(c.pair(j, i)) {
                    assert_eq!(*p, q.conj());
                }
            }
        }
        // independent channels: cross-power far below auto-power
        let r: f64 =
            c.pair(0, 1).iter().map(|v| v.norm()).sum::<f64>() / a.channel(0).iter().sum::<f64>();
        assert!(r < 0.2, "{r}");
    }

    #[test]
    fn a_tone_appears_at_its_frequency_with_its_power() {
        let fs = 1024.0;
        let x = Signals::from_channels(
            fs,
            vec![(0..65536)
                .map(|i| 2.0 * (2.0 * PI * 100.0 * i as f64 / fs).sin())
                .collect()],
            None,
        )
        .unwrap();
        let s = psd(
            &x,
            &WelchOptions {
                nfft: 1024,
                window: Window::FlatTop,
                ..WelchOptions::default()
            },
        )
        .unwrap();
        let peak = s
            .channel(0)
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(b.1))
            .unwrap()
            .0;
        assert_eq!(s.f[peak], 100.0);
        // mean square of a sine of amplitude 2 is 2
        let ms = s.band_rms(90.0, 110.0)[0].powi(2);
        assert!((ms - 2.0).abs() < 0.01, "{ms}");
    }

    #[test]
    fn detrending() {
        let mut x: Vec<f64> = (0..100).map(|i| 3.0 + 0.5 * i as f64).collect();
        detrend_in_place(&mut x, Detrend::Linear);
        assert!(x.iter().all(|v| v.abs() < 1e-12));
        let mut y = vec![2.0, 4.0];
        detrend_in_place(&mut y, Detrend::Mean);
        assert_eq!(y, vec![-1.0, 1.0]);
    }
}

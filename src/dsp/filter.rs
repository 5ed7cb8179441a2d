//! Butterworth filters as cascades of second-order sections, applied zero-phase (forward and
//! backward, as `filtfilt`).
//!
//! Design: the analog prototype poles `p_k = exp(jπ(2k+n−1)/(2n))` are frequency-transformed
//! (low-pass, high-pass, band-pass) at pre-warped edges `Ω = 2·fs·tan(π f / fs)` and mapped by the
//! bilinear transform; zeros sit at z = −1 (low-pass), z = +1 (high-pass) or both (band-pass), and
//! each section is normalised to unit gain at DC, Nyquist or the band centre. A bilinear Butterworth
//! low-pass has exactly `|H(e^{jω})|² = 1 / (1 + (tan(ω/2)/tan(ω_c/2))^{2n})`.
//!
//! Zero-phase filtering squares the magnitude. So that the cut-off means what a test engineer
//! expects — the −3.01 dB point of the *result* — the edges of the designed filter are moved so
//! that each pass is −1.505 dB there: `tan(ω_c'/2) = tan(ω_c/2) · (√2 − 1)^{∓1/(2n)}`. The
//! roll-off of the result is twice that of one pass (2·20·n dB per decade).

use rustfft::num_complex::Complex;
use std::f64::consts::PI;

/// What a filter passes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Band {
    /// Below `fc` Hz.
    Low(f64),
    /// Above `fc` Hz.
    High(f64),
    /// Between `lo` and `hi` Hz.
    Pass(f64, f64),
}

/// One second-order section `(b0 + b1 z⁻¹ + b2 z⁻²) / (1 + a1 z⁻¹ + a2 z⁻²)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Section {
    /// Numerator.
    pub b: [f64; 3],
    /// Denominator, `a[0] = 1` implied: `[a1, a2]`.
    pub a: [f64; 2],
}

impl Section {
    /// Complex response at `z = e^{jω}`.
    pub fn response(&self, w: f64) -> Complex<f64> {
        let z1 = Complex::from_polar(1.0, -w);
        let z2 = z1 * z1;
        (self.b[0] + z1 * self.b[1] + z2 * self.b[2]) / (1.0 + z1 * self.a[0] + z2 * self.a[1])
    }
}

/// A designed filter: the cascade and the sampling frequency.
#[derive(Debug, Clone, PartialEq)]
pub struct Filter {
    /// Sections, applied in order.
    pub sections: Vec<Section>,
    /// Sampling frequency, Hz.
    pub fs: f64,
}

fn check_edge(f: f64, fs: f64, what: &str) -> Result<(), String> {
    if !(f.is_finite() && f > 0.0 && f < fs / 2.0) {
        return Err(format!(
            "{what} {f} Hz must lie between 0 and the Nyquist frequency {} Hz",
            fs / 2.0
        ));
    }
    Ok(())
}

impl Filter {
    /// A Butterworth filter of `order` (1..=12) whose single-pass magnitude is −3.01 dB at the
    /// edges (`zero_phase_edges: false`) or whose forward–backward result is (`true`).
    pub fn butterworth(
        band: Band,
        order: usize,
        fs: f64,
        zero_phase_edges: bool,
    ) -> Result<Filter, String> {
        if !(1..=12).contains(&order) {
            return Err(format!("filter order {order} must lie in 1..=12"));
        }
        if !(fs.is_finite() && fs > 0.0) {
            return Err(format!("fs {fs} Hz is not positive"));
        }
        let n = order as f64;
        // per-pass attenuation at the edge: 3.01 dB, or 1.505 dB when applied twice
        let shrink = if zero_phase_edges {
            (2f64.sqrt() - 1.0).powf(1.0 / (2.0 * n))
        } else {
            1.0
        };
        let warp = |f: f64| (PI * f / fs).tan();
        let proto: Vec<Complex<f64>> = (1..=order)
            .map(|k| Complex::from_polar(1.0, PI * (2.0 * k as f64 + n - 1.0) / (2.0 * n)))
            .collect();
        // analog poles in units of 2·fs (so that the bilinear map is (1 + s)/(1 − s))
        let (poles, zero_at, w_norm): (Vec<Complex<f64>>, &[f64], f64) = match band {
            Band::Low(fc) => {
                check_edge(fc, fs, "low-pass cut-off")?;
                let wc = warp(fc) / shrink;
                (proto.iter().map(|p| p * wc).collect(), &[-1.0], 0.0)
            }
            Band::High(fc) => {
                check_edge(fc, fs, "high-pass cut-off")?;
                let wc = warp(fc) * shrink;
                (proto.iter().map(|p| wc / p).collect(), &[1.0], PI)
            }
            Band::Pass(lo, hi) => {
                check_edge(lo, fs, "band-pass lower edge")?;
                check_edge(hi, fs, "band-pass upper edge")?;
                if lo >= hi {
                    return Err(format!("band-pass edges {lo} ≥ {hi} Hz; need lo < hi"));
                }
                let (wl, wh) = (warp(lo), warp(hi));
                let w0 = (wl * wh).sqrt();
                // the edges map to the prototype frequency (w² − w0²)/(w·bw) = ±bw0/bw; the
                // per-pass target there is the prototype at `shrink`, so bw = bw0 / shrink
                let bw0 = wh - wl;
                let bw = bw0 / shrink;
                let mut p = Vec::with_capacity(2 * order);
                for q in &proto {
                    let h = q * bw / 2.0;
                    let d = (h * h - w0 * w0).sqrt();
                    p.push(h + d);
                    p.push(h - d);
                }
                let center = 2.0 * w0.atan();
                (p, &[1.0, -1.0], center)
            }
        };
        // bilinear: z = (1 + s)/(1 − s) with s in units of 2·fs·(tan scaling already applied)
        let zpoles: Vec<Complex<f64>> = poles.iter().map(|s| (1.0 + s) / (1.0 - s)).collect();
        // pair conjugates: keep poles with Im > 0 (and real ones separately)
        let mut sections = Vec::new();
        let mut reals: Vec<f64> = Vec::new();
        for p in &zpoles {
            if p.im > 1e-12 {
                let num = match zero_at.len() {
                    2 => [1.0, 0.0, -1.0],
                    _ if zero_at[0] < 0.0 => [1.0, 2.0, 1.0],
                    _ => [1.0, -2.0, 1.0],
                };
                sections.push(Section {
                    b: num,
                    a: [-2.0 * p.re, p.norm_sqr()],
                });
            } else if p.im.abs() <= 1e-12 {
                reals.push(p.re);
            }
        }
        // real poles: pairs into biquads, a last single one into a first-order section
        reals.sort_by(|a, b| a.total_cmp(b));
        let mut it = reals.chunks(2);
        for pair in &mut it {
            if pair.len() == 2 {
                let num = match zero_at.len() {
                    2 => [1.0, 0.0, -1.0],
                    _ if zero_at[0] < 0.0 => [1.0, 2.0, 1.0],
                    _ => [1.0, -2.0, 1.0],
                };
                sections.push(Section {
                    b: num,
                    a: [-(pair[0] + pair[1]), pair[0] * pair[1]],
                });
            } else {
                let num = if zero_at[0] < 0.0 {
                    [1.0, 1.0, 0.0]
                } else {
                    [1.0, -1.0, 0.0]
                };
                sections.push(Section {
                    b: num,
                    a: [-pair[0], 0.0],
                });
            }
        }
        for s in &mut sections {
            let g = s.response(w_norm).norm();
            for b in &mut s.b {
                *b /= g;
            }
        }
        Ok(Filter { sections, fs })
    }

    /// Magnitude of one pass at `f` Hz.
    pub fn magnitude(&self, f: f64) -> f64 {
        let w = 2.0 * PI * f / self.fs;
        self.sections
            .iter()
            .map(|s| s.response(w))
            .fold(Complex::new(1.0, 0.0), |a, b| a * b)
            .norm()
    }

    /// Filters `x` once, forward, from the steady state of its first sample.
    pub fn apply(&self, x: &mut [f64]) {
        let Some(&x0) = x.first() else { return };
        let mut level = x0;
        for s in &self.sections {
            // transposed direct form II, started in the steady state for a constant input `level`
            let [b0, b1, b2] = s.b;
            let [a1, a2] = s.a;
            let gain = (b0 + b1 + b2) / (1.0 + a1 + a2);
            let y0 = gain * level;
            let mut z2 = b2 * level - a2 * y0;
            let mut z1 = b1 * level - a1 * y0 + z2;
            for v in x.iter_mut() {
                let u = *v;
                let y = b0 * u + z1;
                z1 = b1 * u - a1 * y + z2;
                z2 = b2 * u - a2 * y;
                *v = y;
            }
            level = y0;
        }
    }

    /// Samples for the slowest pole to decay by 1e-6: the padding zero-phase filtering needs.
    pub fn settle(&self) -> usize {
        let r = self
            .sections
            .iter()
            .map(|s| {
                // pole radius: sqrt(a2) for complex pairs, the larger real root otherwise
                let [a1, a2] = s.a;
                let disc = a1 * a1 - 4.0 * a2;
                if disc < 0.0 {
                    a2.sqrt()
                } else {
                    ((-a1).abs() + disc.sqrt()) / 2.0
                }
            })
            .fold(0.0f64, f64::max)
            .min(1.0 - 1e-9);
        ((1e-6f64).ln() / r.ln()).ceil() as usize
    }

    /// Zero-phase filtering: forward and backward over the record padded at both ends by its odd
    /// reflection (long enough for the filter to settle, at most the record less one sample).
    pub fn filtfilt(&self, x: &[f64]) -> Vec<f64> {
        let n = x.len();
        if n < 2 {
            return x.to_vec();
        }
        let pad = self.settle().max(6 * self.sections.len() + 3).min(n - 1);
        let mut ext = Vec::with_capacity(n + 2 * pad);
        let (first, last) = (x[0], x[n - 1]);
        ext.extend((1..=pad).rev().map(|i| 2.0 * first - x[i]));
        ext.extend_from_slice(x);
        ext.extend((1..=pad).map(|i| 2.0 * last - x[n - 1 - i]));
        self.apply(&mut ext);
        ext.reverse();
        self.apply(&mut ext);
        ext.reverse();
        ext[pad..pad + n].to_vec()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The closed form of a bilinear Butterworth low-pass, squared for zero phase.
    fn analytic_lowpass(f: f64, fc_designed: f64, fs: f64, n: usize) -> f64 {
        let r = (PI * f / fs).tan() / (PI * fc_designed / fs).tan();
        1.0 / (1.0 + r.powi(2 * n as i32))
    }

    #[test]
    fn single_pass_lowpass_matches_the_closed_form() {
        for n in [1usize, 2, 3, 4, 5, 8] {
            let fs = 1000.0;
            let f = Filter::butterworth(Band::Low(50.0), n, fs, false).unwrap();
            assert!(
                (20.0 * f.magnitude(50.0).log10() + 3.0103).abs() < 1e-3,
                "order {n}"
            );
            for probe in [1.0, 10.0, 49.0, 80.0, 200.0, 450.0] {
                let m2 = f.magnitude(probe).powi(2);
                let a = analytic_lowpass(probe, 50.0, fs, n);
                assert!(
                    (m2 - a).abs() < 1e-9 * a.max(1e-12) + 1e-13,
                    "n {n} f {probe}: {m2} vs {a}"
                );
            }
        }
    }

    #[test]
    fn zero_phase_result_is_minus_3_db_at_the_cutoff() {
        let fs = 1024.0;
        for n in [2usize, 4, 6] {
            for band in [Band::Low(40.0), Band::High(40.0), Band::Pass(20.0, 80.0)] {
                let f = Filter::butterworth(band, n, fs, true).unwrap();
                let edges: Vec<f64> = match band {
                    Band::Low(c) | Band::High(c) => vec![c],
                    Band::Pass(a, b) => vec![a, b],
                };
                for e in edges {
                    let db = 20.0 * (f.magnitude(e).powi(2)).log10();
                    assert!((db + 3.0103).abs() < 0.02, "{band:?} n {n} at {e}: {db} dB");
                }
            }
        }
        // the slope of the zero-phase low-pass well above the cut-off: 2·20·n dB per decade of
        // the pre-warped frequency tan(πf/fs)
        let f = Filter::butterworth(Band::Low(5.0), 4, 1000.0, true).unwrap();
        let d = 20.0 * (f.magnitude(50.0).powi(2) / f.magnitude(100.0).powi(2)).log10();
        let warped = (PI * 100.0 / 1000.0).tan() / (PI * 50.0 / 1000.0).tan();
        let expect = 2.0 * 20.0 * 4.0 * warped.log10();
        assert!((d - expect).abs() < 0.01, "{d} vs {expect}");
    }

    #[test]
    fn filtfilt_has_no_phase_and_keeps_dc() {
        let fs = 500.0;
        let f = Filter::butterworth(Band::Low(30.0), 4, fs, true).unwrap();
        let tone: Vec<f64> = (0..5000)
            .map(|i| 1.5 + (2.0 * PI * 5.0 * i as f64 / fs).sin())
            .collect();
        let y = f.filtfilt(&tone);
        // mid record: a 5 Hz tone passes with its phase untouched; the DC level stays
        let g = f.magnitude(5.0).powi(2);
        for (i, v) in y.iter().enumerate().take(4000).skip(1000) {
            let want = 1.5 + g * (2.0 * PI * 5.0 * i as f64 / fs).sin();
            assert!((v - want).abs() < 1e-6, "{i}: {v} vs {want}");
        }
        // edges settle too (odd reflection + steady-state start)
        assert!((y[0] - tone[0]).abs() < 1e-2);
    }

    #[test]
    fn bad_edges_are_errors() {
        assert!(Filter::butterworth(Band::Low(600.0), 4, 1000.0, true).is_err());
        assert!(Filter::butterworth(Band::Pass(50.0, 20.0), 4, 1000.0, true).is_err());
        assert!(Filter::butterworth(Band::Low(10.0), 0, 1000.0, true).is_err());
    }
}

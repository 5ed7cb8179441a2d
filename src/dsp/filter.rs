//! Butterworth filters as cascades of second-order sections, applied zero-phase (forward and
//! backward, as `filtfilt`).
//!
//! Design: the analog prototype poles `p_k = exp(jπ(2k+n−1)/(2n))` are frequency-transformed
//! (low-pass, high-pass, band-pass) at pre-warped edges `Ω = 2·fs·tan(π f / fs)` and mapped by the
//! bilinear transform; zeros sit at z = −1 (low-pass), z = +1 (high-pass) or both (band-pass), and
//! each section is normalised to unit gain at DC, Nyquist or the band centre. A bilinear Butterworth
//! low-pass has exactly `|H(e^{jω})|² = 1 / (1 + (tan(ω/2)/tan(ω_c/2))^{2n})`.
//!
//! A band-pass of order n has n pole pairs and n zeros at each of z = ±1. The pairs below the
//! centre take both zeros at z = 1 (a high-pass section), those above both at z = −1 (a low-pass
//! section), a middle one (odd n) one of each, and the sections run from the most to the least
//! damped: every signal between sections then stays within the sections' own resonance. (With
//! one zero at each end in every section, normalised at the centre, a section peaked about 160 ×
//! at its own edge and the gains between sections reached 1e9: order 12 over 0.5–120 Hz at 256
//! Hz turned white noise into 180 × its RMS.)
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
        let mut upper: Vec<Complex<f64>> = Vec::new();
        let mut reals: Vec<f64> = Vec::new();
        for p in &zpoles {
            if p.im > 1e-12 {
                upper.push(*p);
            } else if p.im.abs() <= 1e-12 {
                reals.push(p.re);
            }
        }
        reals.sort_by(|a, b| a.total_cmp(b));
        let biquad = |num: [f64; 3], a: [f64; 2]| Section { b: num, a };
        let mut sections = Vec::new();
        if zero_at.len() == 2 {
            // band-pass: n zeros at z = 1 and n at z = −1. Each pole pair gets the zeros that make
            // its section a high-pass or a low-pass of its own — the lower half of the pairs (by
            // frequency) both zeros at z = 1, the upper half both at z = −1, a middle pair one
            // of each — so that no section (nor any run of them) is a band-pass normalised away
            // from its own peak: every intermediate gain stays within the sections' own
            // resonance instead of reaching 1e9 (`apply` runs them in order of rising Q).
            upper.sort_by(|a, b| a.arg().total_cmp(&b.arg()));
            let (c, half) = (upper.len(), upper.len() / 2);
            for (k, p) in upper.iter().enumerate() {
                let num = if k < half {
                    [1.0, -2.0, 1.0]
                } else if k >= c - half {
                    [1.0, 2.0, 1.0]
                } else {
                    [1.0, 0.0, -1.0]
                };
                sections.push(biquad(num, [-2.0 * p.re, p.norm_sqr()]));
            }
            // real poles come in pairs here (one near z = 1, one near z = −1)
            for pair in reals.chunks(2) {
                match pair {
                    [a, b] => sections.push(biquad([1.0, 0.0, -1.0], [-(a + b), a * b])),
                    [a] => sections.push(biquad([1.0, -1.0, 0.0], [-a, 0.0])),
                    _ => {}
                }
            }
            // lightly damped sections last (as scipy's zpk2sos orders them): rounding from the
            // sharp resonances is not amplified by the sections after them
            sections.sort_by(|x, y| x.a[1].abs().total_cmp(&y.a[1].abs()));
        } else {
            let num = if zero_at[0] < 0.0 {
                [1.0, 2.0, 1.0]
            } else {
                [1.0, -2.0, 1.0]
            };
            for p in &upper {
                sections.push(biquad(num, [-2.0 * p.re, p.norm_sqr()]));
            }
            // real poles: pairs into biquads, a last single one into a first-order section
            for pair in reals.chunks(2) {
                match pair {
                    [a, b] => sections.push(biquad(num, [-(a + b), a * b])),
                    [a] => {
                        let first = if zero_at[0] < 0.0 {
                            [1.0, 1.0, 0.0]
                        } else {
                            [1.0, -1.0, 0.0]
                        };
                        sections.push(biquad(first, [-a, 0.0]));
                    }
                    _ => {}
                }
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

    /// The largest gain the signal sees after any leading run of the cascade (on a grid).
    fn intermediate_gain(f: &Filter) -> f64 {
        let mut worst = 0.0f64;
        for i in 1..4096 {
            let w = PI * i as f64 / 4096.0;
            let mut g = Complex::new(1.0, 0.0);
            for s in &f.sections {
                g *= s.response(w);
                worst = worst.max(g.norm());
            }
        }
        worst
    }

    /// A band-pass of any order 1–12 over any band from 0.2 % to 95 % of Nyquist is the exact
    /// Butterworth band-pass in its magnitude (the closed form |H|² = 1/(1 + Ω^{2n}), Ω = (t² −
    /// t0²)/(t·bw) with t = tan(ω/2)) and in what it does to a signal: the zero-phase result of
    /// an impulse peaks at the filter's energy Σh² = (1/π)∫₀^π |H|² dω, to 1e-9. Before the
    /// sections were paired as high- and low-pass halves, order 12 over 0.5–120 Hz at 256 Hz
    /// peaked at 5.8–8.3 where 0.936 is exact (rounding amplified by intermediate gains of
    /// 1e9); every intermediate gain is now bounded by the sections' own resonance.
    #[test]
    fn band_passes_of_every_order_and_width_are_exact_to_rounding() {
        let fs = 256.0;
        let ny = fs / 2.0;
        let bands = [
            (0.5, 120.0),
            (0.002 * ny, 0.95 * ny),
            (0.01 * ny, 0.5 * ny),
            (0.1 * ny, 0.3 * ny),
            (0.4 * ny, 0.6 * ny),
            (0.3 * ny, 0.95 * ny),
            (0.002 * ny, 0.02 * ny),
            (0.45 * ny, 0.47 * ny),
        ];
        for &(lo, hi) in &bands {
            for n in 1..=12 {
                let f = Filter::butterworth(Band::Pass(lo, hi), n, fs, false).unwrap();
                let (tl, th) = ((PI * lo / fs).tan(), (PI * hi / fs).tan());
                let (t0, bw) = ((tl * th).sqrt(), th - tl);
                let closed = |w: f64| {
                    let t = (w / 2.0).tan();
                    let o = (t * t - t0 * t0) / (t * bw);
                    1.0 / (1.0 + o.powi(2 * n as i32))
                };
                // the energy by the trapezoid rule on a grid that resolves the band's edges
                let k = 1 << 18;
                let mut energy = 0.0;
                for i in 1..k {
                    let w = PI * i as f64 / k as f64;
                    let h2 = f.magnitude(w * fs / (2.0 * PI)).powi(2);
                    let c = closed(w);
                    assert!(
                        (h2 - c).abs() <= 1e-9 * c.max(1e-3),
                        "{lo}–{hi} Hz order {n}: |H|² {h2} vs {c} at {w}"
                    );
                    energy += h2;
                }
                energy /= k as f64;
                // the impulse, far enough from both ends for the filter to settle twice over
                let half = 2 * f.settle() + 64;
                let mut x = vec![0.0; 2 * half + 1];
                x[half] = 1.0;
                let y = f.filtfilt(&x);
                assert!(
                    (y[half] - energy).abs() <= 1e-9 * energy,
                    "{lo}–{hi} Hz order {n}: impulse peak {} vs {energy}",
                    y[half]
                );
                // and no intermediate gain above the sharpest section's own resonance
                let worst = intermediate_gain(&f);
                let q = f
                    .sections
                    .iter()
                    .map(|s| 1.0 / (1.0 - s.a[1].abs().sqrt()).max(1e-12))
                    .fold(1.0f64, f64::max);
                assert!(
                    worst <= 4.0 * q,
                    "{lo}–{hi} Hz order {n}: gain {worst}, Q {q}"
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

//! Resampling by a rational factor `p/q` with a polyphase anti-alias filter: up by `p`, a
//! Kaiser-windowed sinc low-pass (β = 5, half length 10·max(p, q) taps of the up-sampled rate, cut
//! off at the lower of the two Nyquist frequencies), down by `q`; the filter's delay is removed so
//! that sample 0 stays at time 0 (the scheme of `scipy.signal.resample_poly`). Also the advance of
//! a record by a fractional number of samples (`advance`), by the same kind of filter.

use std::f64::consts::PI;

/// The fraction `p/q` (in lowest terms, q ≤ 10000) equal to `to/from` within 1e-12 relative.
pub fn ratio(from: f64, to: f64) -> Result<(usize, usize), String> {
    if !(from > 0.0 && to > 0.0 && from.is_finite() && to.is_finite()) {
        return Err(format!("cannot resample from {from} Hz to {to} Hz"));
    }
    let r = to / from;
    // continued fraction convergents
    let (mut h0, mut h1, mut k0, mut k1) = (0u64, 1u64, 1u64, 0u64);
    let mut x = r;
    for _ in 0..64 {
        let a = x.floor();
        let (h2, k2) = (a as u64 * h1 + h0, a as u64 * k1 + k0);
        if k2 > 10_000 {
            break;
        }
        (h0, h1, k0, k1) = (h1, h2, k1, k2);
        if ((h1 as f64 / k1 as f64) - r).abs() <= 1e-12 * r {
            return Ok((h1 as usize, k1 as usize));
        }
        let frac = x - a;
        if frac < 1e-15 {
            break;
        }
        x = 1.0 / frac;
    }
    Err(format!(
        "{to} Hz / {from} Hz is not a ratio of integers up to 10000; choose a rate with a simpler \
         ratio to {from} Hz"
    ))
}

fn bessel_i0(x: f64) -> f64 {
    let (mut sum, mut term, mut k) = (1.0, 1.0, 1.0);
    while term > 1e-17 * sum {
        term *= (x / (2.0 * k)).powi(2);
        sum += term;
        k += 1.0;
    }
    sum
}

/// The anti-alias filter for `p/q`: the windowed sinc scaled so that its taps sum to exactly `p`
/// (unit gain at 0 Hz after the up-sampling by `p`), as `scipy.signal.firwin` scales it before
/// `resample_poly` multiplies by `p`. Unscaled, the truncated sinc sums to 0.99936 p at 3/4 and
/// every resampled record lost 0.064 % of its level. Each of the `p` polyphase branches on its
/// own sums to 1 only within the window's stop-band leakage (±5.2e-4 at 2/1, the same as
/// scipy's): a constant up-sampled by 2 alternates 1.00052 / 0.99948 about its exact mean.
pub fn design(p: usize, q: usize) -> Vec<f64> {
    let m = p.max(q);
    let half = 10 * m;
    let n = 2 * half + 1;
    let fc = 1.0 / m as f64; // fraction of the up-sampled Nyquist frequency
    let beta = 5.0;
    let i0b = bessel_i0(beta);
    let mut h: Vec<f64> = (0..n)
        .map(|i| {
            let t = i as f64 - half as f64;
            let sinc = if t == 0.0 {
                fc
            } else {
                (PI * fc * t).sin() / (PI * t)
            };
            let r = t / half as f64;
            let w = bessel_i0(beta * (1.0 - r * r).max(0.0).sqrt()) / i0b;
            sinc * w
        })
        .collect();
    let sum: f64 = h.iter().sum();
    for v in &mut h {
        *v = *v / sum * p as f64;
    }
    h
}

/// Resamples one channel by `p/q`; the output has `ceil(len · p / q)` samples.
pub fn resample(x: &[f64], p: usize, q: usize, h: &[f64]) -> Vec<f64> {
    let n_out = (x.len() * p).div_ceil(q);
    let half = (h.len() - 1) / 2;
    let mut y = Vec::with_capacity(n_out);
    for m in 0..n_out {
        // output m sits at up-sampled index m·q; the filter is centred (delay `half` removed)
        let c = (m * q + half) as isize;
        let mut acc = 0.0;
        // up-sampled input indices u = k·p with 0 ≤ c − u ≤ h.len() − 1
        let u_max = c;
        let u_min = c - (h.len() as isize - 1);
        let k_min = if u_min <= 0 {
            0
        } else {
            (u_min as usize).div_ceil(p)
        };
        let k_max = ((u_max.max(0) as usize) / p).min(x.len().saturating_sub(1));
        if x.is_empty() {
            y.push(0.0);
            continue;
        }
        for (k, xv) in x.iter().enumerate().take(k_max + 1).skip(k_min) {
            acc += h[(c - (k * p) as isize) as usize] * xv;
        }
        y.push(acc);
    }
    y
}

/// Half length, in taps, of the fractional-advance interpolator (`advance`).
pub const ADVANCE_HALF: usize = 16;

/// `x` advanced by `d ≥ 0` samples: y\[k\] = x(k + d), the values between samples interpolated by a
/// Kaiser-windowed sinc (β = 9, 2·`ADVANCE_HALF` taps, unit gain at 0 Hz) and x taken as 0 beyond
/// its ends (as a whole-sample advance fills the last samples with zeros). A whole `d` is an exact
/// shift. Below 0.8 × Nyquist the interpolation error is below 5e-5 of the amplitude (tested; 2.4e-5 measured);
/// each output sample reads only the 32 inputs around it, so an end of the record disturbs at most
/// 16 samples beside it (an FFT phase shift would spread the jump at the record's end over all of
/// it).
pub fn advance(x: &[f64], d: f64) -> Vec<f64> {
    let n = x.len();
    let d = if d.is_finite() { d.max(0.0) } else { 0.0 };
    let whole = d.floor();
    let f = d - whole;
    let whole = whole.min(n as f64) as usize;
    if f < 1e-12 || n == 0 {
        return (0..n)
            .map(|k| if k + whole < n { x[k + whole] } else { 0.0 })
            .collect();
    }
    // y[k] = Σ_j h_j x[k + whole + j], j = 1 − HALF … HALF, h_j = sinc(j − f)·w(j − f)
    let half = ADVANCE_HALF as isize;
    let beta = 9.0;
    let i0b = bessel_i0(beta);
    let mut h: Vec<f64> = (1 - half..=half)
        .map(|j| {
            let t = j as f64 - f;
            let r = t / half as f64;
            let w = bessel_i0(beta * (1.0 - r * r).max(0.0).sqrt()) / i0b;
            (PI * t).sin() / (PI * t) * w
        })
        .collect();
    let g: f64 = h.iter().sum();
    for v in &mut h {
        *v /= g;
    }
    (0..n)
        .map(|k| {
            let c = (k + whole) as isize;
            h.iter()
                .zip(1 - half..=half)
                .filter_map(|(hj, j)| {
                    let i = c + j;
                    (0..n as isize).contains(&i).then(|| hj * x[i as usize])
                })
                .sum()
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ratios() {
        assert_eq!(ratio(1000.0, 512.0).unwrap(), (64, 125));
        assert_eq!(ratio(256.0, 1024.0).unwrap(), (4, 1));
        assert_eq!(ratio(44100.0, 48000.0).unwrap(), (160, 147));
        assert!(ratio(1.0, std::f64::consts::PI).is_err());
    }

    /// scipy.signal.resample_poly's outputs (tests/fixtures/resample/make_resample.py) for the
    /// ratios 3/4, 125/128, 2/1 and 333/1024, on a constant and on a sum of tones: the same
    /// filter, scaling and zero padding, so every output sample agrees to rounding (1e-12) — the
    /// ends included — and a constant keeps its level (mean over the interior 1 to 1e-12).
    #[test]
    fn agrees_with_scipy_resample_poly() {
        let table = include_str!("../../tests/fixtures/resample/resample_poly.csv");
        let input = |kind: &str| -> Vec<f64> {
            (0..256)
                .map(|k| {
                    let k = k as f64;
                    match kind {
                        "const" => 1.0,
                        _ => {
                            0.7 + (2.0 * PI * 0.05 * k).sin()
                                + 0.3 * (2.0 * PI * 0.17 * k + 0.4).cos()
                        }
                    }
                })
                .collect()
        };
        let mut checked = 0;
        for (p, q) in [(3, 4), (125, 128), (2, 1), (333, 1024)] {
            let h = design(p, q);
            for kind in ["const", "tone"] {
                let want: Vec<f64> = table
                    .lines()
                    .skip(1)
                    .filter(|l| l.starts_with(&format!("{p},{q},{kind},")))
                    .map(|l| l.rsplit(',').next().unwrap().parse().unwrap())
                    .collect();
                let y = resample(&input(kind), p, q, &h);
                assert_eq!(y.len(), want.len(), "{p}/{q} {kind}");
                for (i, (a, b)) in y.iter().zip(&want).enumerate() {
                    assert!(
                        (a - b).abs() < 1e-12,
                        "{p}/{q} {kind} [{i}]: {a} vs scipy {b}"
                    );
                    checked += 1;
                }
                if kind == "const" && y.len() - 2 * y.len() / 4 >= p / gcd(p, q) {
                    // the interior, a whole number of polyphase periods: level exactly 1
                    let edge = y.len() / 4;
                    let period = p / gcd(p, q);
                    let n = (y.len() - 2 * edge) / period * period;
                    let mean = y[edge..edge + n].iter().sum::<f64>() / n as f64;
                    assert!((mean - 1.0).abs() < 1e-12, "{p}/{q}: interior mean {mean}");
                }
            }
        }
        assert_eq!(checked, 2 * (192 + 250 + 512 + 84));
    }

    fn gcd(a: usize, b: usize) -> usize {
        if b == 0 {
            a
        } else {
            gcd(b, a % b)
        }
    }

    #[test]
    fn a_tone_keeps_amplitude_and_frequency() {
        for (from, to) in [(1000.0, 512.0), (256.0, 1024.0), (48000.0, 44100.0)] {
            let (p, q) = ratio(from, to).unwrap();
            let h = design(p, q);
            let f0 = 0.1 * from.min(to);
            let x: Vec<f64> = (0..(2.0 * from) as usize)
                .map(|i| 1.3 * (2.0 * PI * f0 * i as f64 / from).sin())
                .collect();
            let y = resample(&x, p, q, &h);
            assert_eq!(y.len(), (x.len() * p).div_ceil(q));
            // away from the edges the output is the same sine sampled at the new rate
            let skip = y.len() / 5;
            for (m, v) in y.iter().enumerate().skip(skip).take(y.len() - 2 * skip) {
                let want = 1.3 * (2.0 * PI * f0 * m as f64 / to).sin();
                assert!(
                    (v - want).abs() < 2e-3,
                    "{from}->{to} at {m}: {v} vs {want}"
                );
            }
        }
    }

    #[test]
    fn a_fractional_advance_is_the_tone_read_later() {
        // whole advances are exact shifts, zeros filling the end
        let x: Vec<f64> = (0..50).map(|i| (i as f64 * 0.37).sin() + 0.2).collect();
        let y = advance(&x, 3.0);
        assert_eq!(&y[..47], &x[3..]);
        assert!(y[47..].iter().all(|&v| v == 0.0));
        assert_eq!(advance(&x, 0.0), x);
        // between samples: a tone at f is the tone at k + d, to 5e-5 of its amplitude below
        // 0.8 × Nyquist, away from the ends (16 taps each side)
        for &fr in &[0.01, 0.1, 0.3, 0.6, 0.8] {
            for &d in &[0.25, 0.5, 1.7, 2.93] {
                let w = PI * fr; // rad/sample; fr is the fraction of Nyquist
                let x: Vec<f64> = (0..400).map(|k| (w * k as f64 + 0.3).cos()).collect();
                let y = advance(&x, d);
                for (k, v) in y
                    .iter()
                    .enumerate()
                    .take(400 - ADVANCE_HALF - 3)
                    .skip(ADVANCE_HALF)
                {
                    let want = (w * (k as f64 + d) + 0.3).cos();
                    assert!(
                        (v - want).abs() < 5e-5,
                        "{fr} Nyq, d {d}, k {k}: {v} vs {want}"
                    );
                }
            }
        }
        // a constant stays constant (unit gain at 0 Hz) away from the ends
        let y = advance(&[2.5; 100], 0.4);
        for v in &y[ADVANCE_HALF..100 - ADVANCE_HALF - 1] {
            assert!((v - 2.5).abs() < 1e-12);
        }
    }
}

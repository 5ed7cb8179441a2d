//! Accuracy metrics of a replication (thesis sec. 1.3, 1.5, 6.3): how well achieved responses
//! reproduce desired ones, per channel — the fit parameter η (eq. 6.7, 6.9, 6.11), RMS and peak
//! error, correlation, PSD error over a band, level crossings — and their fatigue content
//! (`fatigue`: rainflow counting per ASTM E1049-85, Basquin pseudo-damage and damage ratios).

pub mod fatigue;

pub use fatigue::{damage, damage_ratio, rainflow, range_mean_matrix, Cycle, RangeMean};

use crate::dsp::{psd, WelchOptions};
use crate::signal::Signals;

/// Inputs a metric cannot compare.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MetricsError {
    /// What was wrong and, where it can be said, how to fix it.
    #[error("{0}")]
    Invalid(String),
}

/// The fit parameter η (eq. 6.7, 6.9, 6.11): `100 · Σ|e| / Σ|ref|`, in percent.
pub fn eta(reference: &[f64], achieved: &[f64]) -> f64 {
    let den: f64 = reference.iter().map(|v| v.abs()).sum();
    let num: f64 = reference
        .iter()
        .zip(achieved)
        .map(|(r, a)| (r - a).abs())
        .sum();
    ratio_pct(num, den)
}

/// Checks that `desired` and `achieved` can be compared channel by channel.
pub fn comparable(desired: &Signals, achieved: &Signals) -> Result<(), MetricsError> {
    if desired.channels() != achieved.channels()
        || desired.len() != achieved.len()
        || desired.fs() != achieved.fs()
    {
        return Err(MetricsError::Invalid(format!(
            "desired {} and achieved {} differ in channels, length or fs; compare records of \
             the same shape (slice or select them first)",
            desired.shape(),
            achieved.shape()
        )));
    }
    Ok(())
}

fn per_channel(
    desired: &Signals,
    achieved: &Signals,
    f: impl Fn(&[f64], &[f64]) -> f64,
) -> Result<Vec<f64>, MetricsError> {
    comparable(desired, achieved)?;
    Ok(desired
        .iter_channels()
        .zip(achieved.iter_channels())
        .map(|(d, a)| f(d, a))
        .collect())
}

/// η per channel, %.
pub fn eta_per_channel(desired: &Signals, achieved: &Signals) -> Result<Vec<f64>, MetricsError> {
    per_channel(desired, achieved, eta)
}

/// RMS of the error relative to the RMS of the desired response, per channel, %.
pub fn rms_error(desired: &Signals, achieved: &Signals) -> Result<Vec<f64>, MetricsError> {
    per_channel(desired, achieved, |d, a| {
        let e: f64 = d.iter().zip(a).map(|(x, y)| (x - y).powi(2)).sum();
        let r: f64 = d.iter().map(|x| x * x).sum();
        ratio_pct(e.sqrt(), r.sqrt())
    })
}

/// Peak error: the achieved peak |a| against the desired peak |d|, `100 · (max|a| − max|d|) /
/// max|d|`, per channel, % (negative: the peaks fall short).
pub fn peak_error(desired: &Signals, achieved: &Signals) -> Result<Vec<f64>, MetricsError> {
    per_channel(desired, achieved, |d, a| {
        let pd = d.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let pa = a.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        ratio_pct(pa - pd, pd)
    })
}

/// Pearson correlation coefficient of desired and achieved, per channel (1: same shape).
pub fn correlation(desired: &Signals, achieved: &Signals) -> Result<Vec<f64>, MetricsError> {
    per_channel(desired, achieved, |d, a| {
        let n = d.len().max(1) as f64;
        let (md, ma) = (d.iter().sum::<f64>() / n, a.iter().sum::<f64>() / n);
        let (mut sdd, mut saa, mut sda) = (0.0, 0.0, 0.0);
        for (x, y) in d.iter().zip(a) {
            let (p, q) = (x - md, y - ma);
            sdd += p * p;
            saa += q * q;
            sda += p * q;
        }
        if sdd > 0.0 && saa > 0.0 {
            sda / (sdd * saa).sqrt()
        } else if sdd == saa {
            1.0
        } else {
            0.0
        }
    })
}

/// PSD error over `[lo, hi]` Hz per channel, dB: the mean over the band's lines of
/// |10 log10(P_achieved / P_desired)| (Welch, `o`), lines where the desired density is below
/// 1e-12 of its band maximum left out.
pub fn psd_error(
    desired: &Signals,
    achieved: &Signals,
    band: (f64, f64),
    o: &WelchOptions,
) -> Result<Vec<f64>, MetricsError> {
    comparable(desired, achieved)?;
    let (lo, hi) = band;
    if !(lo >= 0.0 && hi > lo) {
        return Err(MetricsError::Invalid(format!(
            "band [{lo}, {hi}] Hz must satisfy 0 ≤ lo < hi"
        )));
    }
    let pd = psd(desired, o).map_err(MetricsError::Invalid)?;
    let pa = psd(achieved, o).map_err(MetricsError::Invalid)?;
    let lines: Vec<usize> = (0..pd.f.len())
        .filter(|&k| pd.f[k] >= lo && pd.f[k] <= hi)
        .collect();
    if lines.is_empty() {
        return Err(MetricsError::Invalid(format!(
            "no spectral line lies in [{lo}, {hi}] Hz (lines every {} Hz up to {} Hz)",
            desired.fs() / o.nfft as f64,
            desired.fs() / 2.0
        )));
    }
    Ok((0..desired.channels())
        .map(|c| {
            let (d, a) = (pd.channel(c), pa.channel(c));
            let top = lines.iter().map(|&k| d[k]).fold(0.0f64, f64::max);
            let used: Vec<f64> = lines
                .iter()
                .filter(|&&k| d[k] > 1e-12 * top && a[k] > 0.0)
                .map(|&k| (10.0 * (a[k] / d[k]).log10()).abs())
                .collect();
            if used.is_empty() {
                f64::INFINITY
            } else {
                used.iter().sum::<f64>() / used.len() as f64
            }
        })
        .collect())
}

/// The ratio above which a response's power outside its band is flagged (the report, the
/// verdict): the achieved response holds this many times the desired responses' power there
/// — clipping, a rate limit or an excited resonance puts it into the specimen.
pub const OUT_OF_BAND_RATIO: f64 = 10.0;

/// Per channel, the achieved PSD's power outside `band` (below its lower edge, above its upper)
/// over the desired PSD's there — the latter at least 1e-6 of the desired's whole power, so that
/// a desired spectrum empty outside its band does not make every ratio infinite.
pub fn out_of_band_spectra(
    desired: &crate::dsp::Spectrum,
    achieved: &crate::dsp::Spectrum,
    band: (f64, f64),
) -> Vec<f64> {
    let nf = desired.f.len();
    let outside = |f: f64| f < band.0 || f > band.1;
    (0..desired.names.len())
        .map(|c| {
            let d = &desired.values[c * nf..(c + 1) * nf];
            let a = &achieved.values[c * nf..(c + 1) * nf];
            let total: f64 = d.iter().sum();
            let (mut po_d, mut po_a) = (0.0, 0.0);
            for k in 0..nf {
                if outside(desired.f[k]) {
                    po_d += d[k];
                    po_a += a[k];
                }
            }
            po_a / po_d.max(1e-6 * total).max(f64::MIN_POSITIVE)
        })
        .collect()
}

/// The Welch estimate the report draws and `out_of_band` uses: Hann, half overlap, segments of
/// 1024 samples or the longest power of two the record holds (None for a record under 16).
pub fn report_welch(len: usize) -> Option<WelchOptions> {
    let mut nfft = 1024usize;
    while nfft > 16 && nfft > len {
        nfft /= 2;
    }
    (len >= nfft).then_some(WelchOptions {
        nfft,
        overlap: 0.5,
        window: crate::dsp::Window::Hann,
        detrend: crate::dsp::Detrend::Mean,
    })
}

/// `out_of_band_spectra` of the two records' PSDs (`report_welch`): per channel, how many times
/// the desired responses' power outside `band` the achieved responses hold there.
pub fn out_of_band(
    desired: &Signals,
    achieved: &Signals,
    band: (f64, f64),
) -> Result<Vec<f64>, MetricsError> {
    comparable(desired, achieved)?;
    let Some(o) = report_welch(desired.len()) else {
        return Err(MetricsError::Invalid(format!(
            "{} samples are too few for a PSD",
            desired.len()
        )));
    };
    let pd = psd(desired, &o).map_err(MetricsError::Invalid)?;
    let pa = psd(achieved, &o).map_err(MetricsError::Invalid)?;
    Ok(out_of_band_spectra(&pd, &pa, band))
}

/// Upward crossings of each level by each channel: `[channel][level]`.
pub fn level_crossings(sig: &Signals, levels: &[f64]) -> Vec<Vec<u64>> {
    sig.iter_channels()
        .map(|x| {
            levels
                .iter()
                .map(|&l| x.windows(2).filter(|w| w[0] < l && w[1] >= l).count() as u64)
                .collect()
        })
        .collect()
}

fn ratio_pct(num: f64, den: f64) -> f64 {
    if den > 0.0 {
        100.0 * num / den
    } else if num == 0.0 {
        0.0
    } else {
        f64::INFINITY
    }
}

#[cfg(test)]
mod tests;

//! The signal-processing toolbox on `Signals`: Welch spectra (`spectrum`), Butterworth zero-phase
//! filtering (`filter`), rational resampling (`resample`), detrending, band RMS and crest factor.

pub mod filter;
pub mod resample;
pub mod spectrum;

use crate::signal::Signals;
pub use filter::{Band, Filter};
pub use spectrum::{
    csd, psd, spectral_matrix, window, CrossSpectrum, Detrend, Spectrum, WelchOptions, Window,
};

fn map_channels(sig: &Signals, f: impl Fn(&[f64]) -> Vec<f64>) -> Result<Signals, String> {
    let mut data = Vec::with_capacity(sig.data().len());
    for c in sig.iter_channels() {
        data.extend(f(c));
    }
    Signals::from_channel_major(sig.fs(), sig.names().to_vec(), sig.units().to_vec(), data)
        .map(|s| s.with_meta(sig.meta().to_vec()))
        .map_err(|e| e.to_string())
}

/// Zero-phase Butterworth filtering of every channel; `band` edges are the −3.01 dB points of the
/// result (see `filter`).
pub fn butterworth(sig: &Signals, band: Band, order: usize) -> Result<Signals, String> {
    let f = Filter::butterworth(band, order, sig.fs(), true)?;
    map_channels(sig, |x| f.filtfilt(x))
}

/// `butterworth` in the record's own buffer when no other `Signals` shares it (one channel of
/// working memory instead of a second record): the correction filters of a lab-size loop.
pub fn butterworth_owned(sig: Signals, band: Band, order: usize) -> Result<Signals, String> {
    let f = Filter::butterworth(band, order, sig.fs(), true)?;
    Ok(sig.edit_channels(|_, x| {
        let y = f.filtfilt(x);
        x.copy_from_slice(&y);
    }))
}

/// Every channel with its mean or least-squares line removed.
pub fn detrend(sig: &Signals, kind: Detrend) -> Result<Signals, String> {
    map_channels(sig, |x| {
        let mut v = x.to_vec();
        spectrum::detrend_in_place(&mut v, kind);
        v
    })
}

/// Every channel resampled to `fs` Hz (a rational ratio to the current rate).
pub fn resample_to(sig: &Signals, fs: f64) -> Result<Signals, String> {
    let (p, q) = resample::ratio(sig.fs(), fs)?;
    if p == q {
        return Ok(sig.clone());
    }
    let out = (sig.len() as u128 * p as u128).div_ceil(q as u128);
    crate::budget::check(
        "the resampled signals",
        crate::budget::samples_bytes(sig.channels(), out, 1),
        &format!(
            "{} Hz → {fs} Hz makes {out} samples per channel; resample a shorter slice or to a \
             lower rate",
            sig.fs()
        ),
    )?;
    let h = resample::design(p, q);
    let mut data = Vec::with_capacity(sig.channels() * out as usize);
    let mut len = 0;
    for c in sig.iter_channels() {
        let y = resample::resample(c, p, q, &h);
        len = y.len();
        data.extend(y);
    }
    let _ = len;
    Signals::from_channel_major(fs, sig.names().to_vec(), sig.units().to_vec(), data)
        .map_err(|e| e.to_string())
}

/// RMS per channel of the content in `[lo, hi]` Hz, from one FFT of the whole record (Parseval:
/// the whole band gives the RMS).
pub fn band_rms(sig: &Signals, lo: f64, hi: f64) -> Result<Vec<f64>, String> {
    if !(lo >= 0.0 && hi >= lo) {
        return Err(format!("band [{lo}, {hi}] Hz needs 0 ≤ lo ≤ hi"));
    }
    let n = sig.len();
    if n == 0 {
        return Ok(vec![0.0; sig.channels()]);
    }
    let fft = realfft::RealFftPlanner::<f64>::new().plan_fft_forward(n);
    let mut buf = fft.make_input_vec();
    let mut spec = fft.make_output_vec();
    let mut out = Vec::with_capacity(sig.channels());
    for c in sig.iter_channels() {
        buf.copy_from_slice(c);
        fft.process(&mut buf, &mut spec)
            .map_err(|e| format!("FFT failed: {e}"))?;
        let mut ms = 0.0;
        for (k, x) in spec.iter().enumerate() {
            let f = k as f64 * sig.fs() / n as f64;
            if f < lo || f > hi {
                continue;
            }
            let twice = !(k == 0 || (n.is_multiple_of(2) && k == n / 2));
            ms += x.norm_sqr() * if twice { 2.0 } else { 1.0 };
        }
        out.push((ms / (n as f64 * n as f64)).sqrt());
    }
    Ok(out)
}

/// Crest factor (peak over RMS) per channel; 0 for a silent channel.
pub fn crest(sig: &Signals) -> Vec<f64> {
    sig.max_abs()
        .into_iter()
        .zip(sig.rms())
        .map(|(p, r)| if r > 0.0 { p / r } else { 0.0 })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn band_rms_obeys_parseval() {
        let fs = 512.0;
        let x: Vec<f64> = (0..4096)
            .map(|i| {
                let t = i as f64 / fs;
                3.0 * (2.0 * PI * 10.0 * t).sin() + 1.0 * (2.0 * PI * 100.0 * t).cos() + 0.25
            })
            .collect();
        let s = Signals::from_channels(fs, vec![x], None).unwrap();
        let all = band_rms(&s, 0.0, fs / 2.0).unwrap()[0];
        assert!((all - s.rms()[0]).abs() < 1e-12);
        let low = band_rms(&s, 5.0, 20.0).unwrap()[0];
        assert!((low - 3.0 / 2f64.sqrt()).abs() < 1e-9);
        let dc = band_rms(&s, 0.0, 0.0).unwrap()[0];
        assert!((dc - 0.25).abs() < 1e-12);
    }

    #[test]
    fn filtering_keeps_names_and_shape() {
        let s = Signals::from_channels(100.0, vec![vec![1.0; 500], vec![2.0; 500]], None).unwrap();
        let y = butterworth(&s, Band::Low(10.0), 4).unwrap();
        assert_eq!(y.names(), s.names());
        assert!((y.channel(1)[250] - 2.0).abs() < 1e-9);
        let z = detrend(&s, Detrend::Mean).unwrap();
        assert!(z.max_abs().iter().all(|v| *v < 1e-12));
        let r = resample_to(&s, 50.0).unwrap();
        assert_eq!((r.fs(), r.len()), (50.0, 250));
        assert_eq!(crest(&s), vec![1.0, 1.0]);
    }
}

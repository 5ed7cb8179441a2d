//! Script API of the signal-processing toolbox: `sig.psd`, `sig.csd` and the spectrum objects they
//! return, zero-phase Butterworth filters, detrending, resampling, band RMS and crest factor.

use super::api::Api;
use super::fail;
use super::options::Opts;
use super::signals_api::{err, floats, num};
use super::RhaiResultOf;
use crate::dsp::{self, Band, CrossSpectrum, Detrend, Spectrum, WelchOptions, Window};
use crate::signal::Signals;
use rhai::{Array, Dynamic, Map};
use std::sync::Arc;

/// Auto-spectra as scripts see them (O(1) clone).
#[derive(Clone)]
pub struct SpectrumHandle(pub Arc<Spectrum>);

/// Cross-spectra as scripts see them (O(1) clone).
#[derive(Clone)]
pub struct CrossHandle(pub Arc<CrossSpectrum>);

const WELCH_KEYS: &[&str] = &["nfft", "overlap", "window", "detrend"];

fn detrend_kind(s: &str, func: &str) -> RhaiResultOf<Detrend> {
    match s {
        "none" => Ok(Detrend::None),
        "mean" => Ok(Detrend::Mean),
        "linear" => Ok(Detrend::Linear),
        other => fail(format!(
            "{func}: detrend `{other}`; valid: \"none\", \"mean\", \"linear\""
        )),
    }
}

/// The segment length when `nfft` is not given: the default 4096, or for a record shorter than
/// two of them the largest power of two that gives at least three half-overlapping segments
/// (at least 8 samples) — a short record gets a coarser spectrum rather than an error.
pub(super) fn default_nfft(len: usize) -> usize {
    let d = WelchOptions::default().nfft;
    if len >= 2 * d {
        return d;
    }
    let mut n = 8usize;
    while n * 4 <= len {
        n *= 2;
    }
    n.min(d)
}

pub(super) fn welch_options(o: &Opts, len: usize) -> RhaiResultOf<WelchOptions> {
    let d = WelchOptions::default();
    Ok(WelchOptions {
        nfft: o
            .int_in("nfft", 8, 1 << 24)?
            .map_or(default_nfft(len), |v| v as usize),
        overlap: o.f64_in("overlap", 0.0, 0.95)?.unwrap_or(d.overlap),
        window: match o.string("window", &["hann", "flattop", "rect"])?.as_deref() {
            Some("flattop") => Window::FlatTop,
            Some("rect") => Window::Rect,
            _ => d.window,
        },
        detrend: match o.string("detrend", &["none", "mean", "linear"])? {
            Some(s) => detrend_kind(&s, o.func())?,
            None => d.detrend,
        },
    })
}

fn index(i: i64, n: usize, what: &str) -> RhaiResultOf<usize> {
    if i < 0 || i as usize >= n {
        return fail(format!("{what} {i} is out of range: there are {n}"));
    }
    Ok(i as usize)
}

fn order(o: &Opts) -> RhaiResultOf<usize> {
    Ok(o.int_in("order", 1, 12)?.unwrap_or(4) as usize)
}

fn filter(sig: &Signals, band: Band, o: Map, func: &'static str) -> RhaiResultOf<Signals> {
    let o = Opts::new(func, o, &["order"])?;
    err(func, dsp::butterworth(sig, band, order(&o)?))
}

pub fn register(api: &mut Api) {
    api.engine()
        .register_type_with_name::<SpectrumHandle>("Spectrum")
        .register_fn("to_string", |s: &mut SpectrumHandle| {
            let lines = s.0.f.len();
            let df = crate::human::sig3(
                s.0.f.get(1).copied().unwrap_or(0.0) - s.0.f.first().copied().unwrap_or(0.0),
            );
            let channels = crate::human::count(s.0.names.len(), "channel", "channels");
            // a spectrum read from a file (segments 0) has no nfft or averaging of its own
            if s.0.segments == 0 {
                format!("Spectrum({channels} × {lines} lines of {df} Hz, read from a file)")
            } else {
                format!(
                    "Spectrum({channels} × {lines} lines of {df} Hz (nfft {}), {})",
                    2 * lines.saturating_sub(1),
                    crate::human::count(s.0.segments, "segment", "segments")
                )
            }
        })
        .register_type_with_name::<CrossHandle>("CrossSpectrum")
        .register_fn("to_string", |s: &mut CrossHandle| {
            format!(
                "CrossSpectrum({} × {} pairs × {} lines)",
                s.0.rows.len(),
                s.0.cols.len(),
                s.0.f.len()
            )
        });

    api.doc(
        "method",
        "sig.psd([#{nfft, overlap, window, detrend}]) -> Spectrum",
        "Welch power spectral density of every channel (one-sided, unit²/Hz): segments of `nfft` \
         samples (default 4096; a record shorter than 8192 samples gets the largest power of two \
         giving three segments, which `to_string` shows) overlapping by `overlap` (0.5), `window` \"hann\" (default), \
         \"flattop\" or \"rect\", `detrend` per segment \"mean\" (default), \"linear\" or \"none\".",
        r#"let u = excite::random(#{fs: 1024, duration: 32, band: [10, 100], rms: 1, seed: 1});
let p = u.psd(#{nfft: 1024});
assert(p.lines == 513 && p.df == 1.0);
assert((p.band_rms(0, 512)[0] - 1.0).abs() < 0.02);
// a short record: nfft adapts instead of failing
let short = u.slice(0, 2).psd();
assert(short.lines == 513 && `${short}`.contains("nfft 1024"));"#,
    )
    .global("psd", |s: &mut Signals| {
        let o = Opts::empty("psd");
        err("psd", dsp::psd(s, &welch_options(&o, s.len())?)).map(|p| SpectrumHandle(Arc::new(p)))
    })
    .global("psd", |s: &mut Signals, o: Map| {
        let o = Opts::new("psd", o, WELCH_KEYS)?;
        err("psd", dsp::psd(s, &welch_options(&o, s.len())?)).map(|p| SpectrumHandle(Arc::new(p)))
    });
    api.doc(
        "method",
        "sig.csd(other: Signals [, #{nfft, overlap, window, detrend}]) -> CrossSpectrum",
        "Welch cross-spectral densities S_ij = E[conj(X_i)·Y_j] of every channel i of `sig` with \
         every channel j of `other` (same fs and length); each channel is transformed once per \
         segment. Options as for `psd`.",
        r#"let u = excite::random(#{channels: 2, fs: 256, duration: 16, seed: 2});
let c = u.csd(u, #{nfft: 256});
assert(c.rows == 2 && c.cols == 2 && c.magnitude(0, 0).len() == 129);"#,
    )
    .global("csd", |s: &mut Signals, other: Signals| {
        let o = Opts::empty("csd");
        err("csd", dsp::csd(s, &other, &welch_options(&o, s.len())?))
            .map(|c| CrossHandle(Arc::new(c)))
    })
    .global("csd", |s: &mut Signals, other: Signals, o: Map| {
        let o = Opts::new("csd", o, WELCH_KEYS)?;
        err("csd", dsp::csd(s, &other, &welch_options(&o, s.len())?))
            .map(|c| CrossHandle(Arc::new(c)))
    });

    api.doc(
        "property",
        "spectrum.f -> [float]",
        "Frequencies of the lines, Hz.",
        r#"let p = zeros(64, 1, 256).psd(#{nfft: 64});
assert(p.f[1] == 1.0);"#,
    )
    .getter("f", |s: &mut SpectrumHandle| floats(s.0.f.clone()))
    .getter("f", |s: &mut CrossHandle| floats(s.0.f.clone()));
    api.doc(
        "property",
        "spectrum.lines -> int",
        "Number of frequency lines (nfft/2 + 1).",
        r#"assert(zeros(64, 1, 256).psd(#{nfft: 64}).lines == 33);"#,
    )
    .getter("lines", |s: &mut SpectrumHandle| s.0.f.len() as i64)
    .getter("lines", |s: &mut CrossHandle| s.0.f.len() as i64);
    api.doc(
        "property",
        "spectrum.df -> float",
        "Line spacing, Hz (fs / nfft).",
        r#"assert(zeros(64, 1, 256).psd(#{nfft: 32}).df == 2.0);"#,
    )
    .getter("df", |s: &mut SpectrumHandle| {
        if s.0.f.len() > 1 {
            s.0.f[1] - s.0.f[0]
        } else {
            0.0
        }
    });
    api.doc(
        "property",
        "spectrum.segments -> int",
        "Number of averaged segments.",
        r#"assert(zeros(64, 1, 256).psd(#{nfft: 64, overlap: 0}).segments == 4);"#,
    )
    .getter("segments", |s: &mut SpectrumHandle| s.0.segments as i64)
    .getter("segments", |s: &mut CrossHandle| s.0.segments as i64);
    api.doc(
        "property",
        "spectrum.names / spectrum.units -> [string]",
        "Channel names; density units (unit²/Hz).",
        r#"let p = zeros(64, 1, 256).with_units(["g"]).psd(#{nfft: 64});
assert(p.names == ["ch1"] && p.units == ["g²/Hz"]);"#,
    )
    .getter("names", |s: &mut SpectrumHandle| -> Array {
        s.0.names.iter().map(|n| Dynamic::from(n.clone())).collect()
    })
    .getter("units", |s: &mut SpectrumHandle| -> Array {
        s.0.units.iter().map(|n| Dynamic::from(n.clone())).collect()
    });
    api.doc(
        "method",
        "spectrum.to_array() -> [[float]]",
        "The densities, one array per channel.",
        r#"let p = zeros(64, 2, 256).psd(#{nfft: 64});
assert(p.to_array().len() == 2 && p.to_array()[0].len() == 33);"#,
    )
    .global("to_array", |s: &mut SpectrumHandle| -> Array {
        (0..s.0.names.len())
            .map(|c| Dynamic::from_array(floats(s.0.channel(c).to_vec())))
            .collect()
    });
    api.doc(
        "method",
        "spectrum.band_rms(lo, hi) -> [float]",
        "RMS in [lo, hi] Hz per channel: sqrt(Σ P·Δf) over the lines in the band.",
        r#"let u = excite::random(#{fs: 512, duration: 16, band: [20, 60], rms: 2, seed: 3});
assert((u.psd(#{nfft: 512}).band_rms(10, 70)[0] - 2.0).abs() < 0.05);"#,
    )
    .global(
        "band_rms",
        |s: &mut SpectrumHandle, lo: Dynamic, hi: Dynamic| {
            let lo = num(&lo, "band_rms", "lo")?;
            let hi = num(&hi, "band_rms", "hi")?;
            Ok::<_, Box<rhai::EvalAltResult>>(floats(s.0.band_rms(lo, hi)))
        },
    );
    api.doc(
        "method",
        "spectrum.at(f) -> [float]",
        "The density of every channel at the line nearest to `f` Hz.",
        r#"let p = zeros(64, 1, 256).psd(#{nfft: 64});
assert(p.at(10.2)[0] == 0.0);"#,
    )
    .global("at", |s: &mut SpectrumHandle, f: Dynamic| {
        let f = num(&f, "at", "f")?;
        let df = if s.0.f.len() > 1 { s.0.f[1] } else { 1.0 };
        let k = ((f / df).round().max(0.0) as usize).min(s.0.f.len() - 1);
        Ok::<_, Box<rhai::EvalAltResult>>(floats(
            (0..s.0.names.len()).map(|c| s.0.channel(c)[k]).collect(),
        ))
    });
    api.doc(
        "property",
        "cross.rows / cross.cols -> int",
        "Channels of the first and of the second record.",
        r#"let u = zeros(64, 3, 256);
let c = u.csd(u.select([0]), #{nfft: 64});
assert(c.rows == 3 && c.cols == 1);"#,
    )
    .getter("rows", |s: &mut CrossHandle| s.0.rows.len() as i64)
    .getter("cols", |s: &mut CrossHandle| s.0.cols.len() as i64);
    api.doc(
        "method",
        "cross.magnitude(i, j) / cross.phase(i, j) -> [float]",
        "|S_ij| over frequency, and its phase in degrees.",
        r#"let u = excite::random(#{channels: 2, fs: 128, duration: 8, seed: 4});
let c = u.csd(u, #{nfft: 128});
assert(c.phase(0, 0)[10] == 0.0 && c.magnitude(1, 0)[10] == c.magnitude(0, 1)[10]);"#,
    )
    .global("magnitude", |s: &mut CrossHandle, i: i64, j: i64| {
        let i = index(i, s.0.rows.len(), "magnitude: row")?;
        let j = index(j, s.0.cols.len(), "magnitude: column")?;
        Ok::<_, Box<rhai::EvalAltResult>>(floats(s.0.pair(i, j).iter().map(|v| v.norm()).collect()))
    })
    .global("phase", |s: &mut CrossHandle, i: i64, j: i64| {
        let i = index(i, s.0.rows.len(), "phase: row")?;
        let j = index(j, s.0.cols.len(), "phase: column")?;
        Ok::<_, Box<rhai::EvalAltResult>>(floats(
            s.0.pair(i, j)
                .iter()
                .map(|v| v.arg().to_degrees())
                .collect(),
        ))
    });

    api.doc(
        "method",
        "sig.lowpass(fc [, #{order}]) -> Signals",
        "Zero-phase Butterworth low-pass (forward and backward; order 1–12, default 4); the \
         result is −3.01 dB at `fc` Hz and rolls off at 2·20·order dB per decade.",
        r#"let u = excite::random(#{fs: 1000, duration: 4, seed: 5});
let y = u.lowpass(50, #{order: 6});
assert(y.psd(#{nfft: 1000}).band_rms(150, 500)[0] < 1e-3);"#,
    )
    .global("lowpass", |s: &mut Signals, fc: Dynamic| {
        let fc = num(&fc, "lowpass", "fc")?;
        filter(s, Band::Low(fc), Map::new(), "lowpass")
    })
    .global("lowpass", |s: &mut Signals, fc: Dynamic, o: Map| {
        let fc = num(&fc, "lowpass", "fc")?;
        filter(s, Band::Low(fc), o, "lowpass")
    });
    api.doc(
        "method",
        "sig.highpass(fc [, #{order}]) -> Signals",
        "Zero-phase Butterworth high-pass; −3.01 dB at `fc` Hz (removes drift and offsets).",
        r#"let y = (zeros(100, 1, 2000) + 5).highpass(1);
assert(y.slice(5, 15).max_abs()[0] < 1e-6);"#,
    )
    .global("highpass", |s: &mut Signals, fc: Dynamic| {
        let fc = num(&fc, "highpass", "fc")?;
        filter(s, Band::High(fc), Map::new(), "highpass")
    })
    .global("highpass", |s: &mut Signals, fc: Dynamic, o: Map| {
        let fc = num(&fc, "highpass", "fc")?;
        filter(s, Band::High(fc), o, "highpass")
    });
    api.doc(
        "method",
        "sig.bandpass(lo, hi [, #{order}]) -> Signals",
        "Zero-phase Butterworth band-pass; −3.01 dB at `lo` and `hi` Hz.",
        r#"let u = excite::random(#{fs: 1000, duration: 4, seed: 6});
let y = u.bandpass(20, 80);
assert(y.rms()[0] < u.rms()[0]);"#,
    )
    .global("bandpass", |s: &mut Signals, lo: Dynamic, hi: Dynamic| {
        let lo = num(&lo, "bandpass", "lo")?;
        let hi = num(&hi, "bandpass", "hi")?;
        filter(s, Band::Pass(lo, hi), Map::new(), "bandpass")
    })
    .global(
        "bandpass",
        |s: &mut Signals, lo: Dynamic, hi: Dynamic, o: Map| {
            let lo = num(&lo, "bandpass", "lo")?;
            let hi = num(&hi, "bandpass", "hi")?;
            filter(s, Band::Pass(lo, hi), o, "bandpass")
        },
    );
    api.doc(
        "method",
        "sig.detrend([kind: \"linear\" | \"mean\"]) -> Signals",
        "Every channel with its least-squares line (default) or its mean removed.",
        r#"let s = signals(10, [[1, 2, 3, 4]]).detrend();
assert(s.max_abs()[0] < 1e-12);"#,
    )
    .global("detrend", |s: &mut Signals| {
        err("detrend", dsp::detrend(s, Detrend::Linear))
    })
    .global("detrend", |s: &mut Signals, kind: &str| {
        let k = detrend_kind(kind, "detrend")?;
        err("detrend", dsp::detrend(s, k))
    });
    api.doc(
        "method",
        "sig.resample(fs) -> Signals",
        "Every channel resampled to `fs` Hz by a rational factor p/q (up to 10000) with a \
         polyphase Kaiser anti-alias filter; time 0 stays at sample 0.",
        r#"let s = excite::sweep(#{fs: 1000, duration: 2, f0: 5, f1: 20}).resample(512);
assert(s.fs == 512.0 && s.len == 1024);"#,
    )
    .global("resample", |s: &mut Signals, fs: Dynamic| {
        let fs = num(&fs, "resample", "fs")?;
        err("resample", dsp::resample_to(s, fs))
    });
    api.doc(
        "method",
        "sig.band_rms(lo, hi) -> [float]",
        "RMS per channel of the content between `lo` and `hi` Hz, from one FFT of the whole \
         record (the whole band gives `rms()`).",
        r#"let s = excite::random(#{fs: 256, duration: 8, band: [10, 20], rms: 1, seed: 7});
assert((s.band_rms(0, 128)[0] - 1.0).abs() < 1e-9 && s.band_rms(30, 128)[0] < 1e-9);"#,
    )
    .global("band_rms", |s: &mut Signals, lo: Dynamic, hi: Dynamic| {
        let lo = num(&lo, "band_rms", "lo")?;
        let hi = num(&hi, "band_rms", "hi")?;
        err("band_rms", dsp::band_rms(s, lo, hi)).map(floats)
    });
    api.doc(
        "method",
        "sig.crest() -> [float]",
        "Crest factor (peak / RMS) per channel.",
        r#"assert(signals(1, [[1, -1, 1, -1]]).crest() == [1.0]);"#,
    )
    .global("crest", |s: &mut Signals| floats(dsp::crest(s)));
}

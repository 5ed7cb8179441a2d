//! Script API of the frequency-domain baseline: `invert::frf(u, y, #{..})`, `inv.frf()` and the
//! `Frf` handle (coherences, singular values, magnitudes as spectra; `frf.at(f)`; `frf.plot`).

use super::api::Api;
use super::dsp_api::{welch_options, SpectrumHandle};
use super::fail;
use super::invert_api::InverseHandle;
use super::lab_api::{png_path, record_png};
use super::options::Opts;
use super::session::Session;
use super::signals_api::err;
use super::RhaiResultOf;
use crate::dsp::Spectrum;
use crate::fdomain::{
    DriveMode, Estimator, Frf, FrfInverse, FrfOptions, InverseOptions, Regularisation,
};
use crate::invert::{Inverse, Realisation};
use crate::report::frequency_plot;
use crate::signal::Signals;
use rhai::{Array, Dynamic, Map};
use std::rc::Rc;
use std::sync::Arc;

/// An FRF matrix as scripts see it (O(1) clone).
#[derive(Clone)]
pub struct FrfHandle(pub Arc<FrfInverse>);

const FRF_KEYS: [&str; 11] = [
    "nfft",
    "overlap",
    "window",
    "detrend",
    "estimator",
    "rcond",
    "lambda",
    "band",
    "min_coherence",
    "mode",
    "taper",
];

/// The inversion options of `invert::frf` (rcond, lambda, band, min_coherence, mode, taper),
/// and whether λ comes by the Wiener rule — the default when `wiener_default` and neither
/// `lambda` nor `rcond` is given.
fn inverse_options(
    o: &Opts,
    func: &str,
    wiener_default: bool,
) -> RhaiResultOf<(InverseOptions, bool)> {
    let band = match o.numbers("band")? {
        None => None,
        Some(v) if v.len() == 2 => Some((v[0], v[1])),
        Some(v) => {
            return fail(format!(
                "{func}: option `band` must be [lo, hi] in Hz, not {} values",
                v.len()
            ))
        }
    };
    let mode = match o.string("mode", &["frames", "whole"])?.as_deref() {
        Some("whole") => DriveMode::Whole {
            taper: o.f64_in("taper", 0.0, 1e6)?.unwrap_or(0.0),
        },
        _ => {
            if o.get("taper").is_some() {
                return fail(format!(
                    "{func}: option `taper` belongs to mode \"whole\"; frames are windowed"
                ));
            }
            DriveMode::Frames
        }
    };
    let def = InverseOptions::default();
    // λ: a number, or "auto" — the Wiener rule per line, also what is used when neither λ nor
    // rcond is given
    let auto = o
        .is_auto("lambda")?
        .unwrap_or(wiener_default && o.get("rcond").is_none());
    let io = InverseOptions {
        rcond: o.f64_in("rcond", 0.0, 0.999)?.unwrap_or(def.rcond),
        lambda: if auto {
            0.0
        } else {
            o.f64_in("lambda", 0.0, 1e3)?.unwrap_or(0.0)
        },
        regularisation: if auto {
            Regularisation::Wiener
        } else {
            Regularisation::Given
        },
        band,
        min_coherence: o.f64_in("min_coherence", 0.0, 1.0)?.unwrap_or(0.0),
        mode,
    };
    Ok((io, auto))
}

const FRF_FILE_KEYS: [&str; 6] = ["fs", "rcond", "lambda", "band", "mode", "taper"];

/// `invert::frf(path, #{..})`: the FRF matrix a UFF 58 file holds, inverted line by line.
fn frf_file(s: &Session, path: &str, o: Map) -> RhaiResultOf<Inverse> {
    let func = "invert::frf";
    let o = Opts::new(func, o, &FRF_FILE_KEYS)?;
    if o.is_auto("lambda")? == Some(true) {
        return fail(format!(
            "{func}: lambda \"auto\" takes λ per line from the coherence of the measurement, \
             which an FRF read from a file does not carry; give `rcond` (default 1e-3) or a \
             number for `lambda`"
        ));
    }
    let (io, _) = inverse_options(&o, func, false)?;
    let fs = o.positive("fs")?;
    let real = match s.resolve_read(path) {
        Ok(p) => p,
        Err(m) => return fail(format!("{func}: {m}")),
    };
    let (frf, digest) = err(func, crate::io::read_frf_path(&real, fs))?;
    s.record_read(path, &real, &digest);
    let line = format!(
        "FRF read from {path}: {} × {}, {} lines of {} Hz (fs {} Hz)",
        crate::human::count(frf.outputs(), "response", "responses"),
        crate::human::count(frf.inputs(), "drive", "drives"),
        frf.lines(),
        frf.df(),
        frf.fs
    );
    let inv = err(func, FrfInverse::new(frf, &io))?;
    Ok(Inverse::from_frf(inv, vec![line]))
}

fn frf_inverse(u: &Signals, y: &Signals, o: Map) -> RhaiResultOf<Inverse> {
    let func = "invert::frf";
    let o = Opts::new(func, o, &FRF_KEYS)?;
    let welch = welch_options(&o, u.len())?;
    let estimator = match o.string("estimator", &["h1", "h2", "hv"])?.as_deref() {
        Some("h2") => Estimator::H2,
        Some("hv") => Estimator::Hv,
        _ => Estimator::H1,
    };
    let (io, auto) = inverse_options(&o, func, true)?;
    let frf = err(func, Frf::estimate(u, y, &FrfOptions { welch, estimator }))?;
    let inv = err(func, FrfInverse::new(frf, &io))?;
    let trace = if auto {
        let mut used: Vec<f64> = inv
            .lambda
            .iter()
            .zip(&inv.used)
            .filter(|(l, u)| **u && **l < 1e100)
            .map(|(l, _)| *l)
            .collect();
        used.sort_by(f64::total_cmp);
        let silent = inv
            .used
            .iter()
            .zip(&inv.lambda)
            .filter(|(u, l)| **u && **l >= 1e100)
            .count();
        match (used.first(), used.last()) {
            (Some(lo), Some(hi)) => vec![format!(
                "λ per line by the Wiener rule λ² = noise / drive density (the responses' power the \
                 drives do not explain, from the coherence): median {:.2e}, {:.2e}…{:.2e} × σ_max \
                 over {} lines{}",
                used[used.len() / 2],
                lo,
                hi,
                used.len(),
                if silent > 0 {
                    format!("; {silent} lines the excitation did not reach give no drive")
                } else {
                    String::new()
                }
            )],
            _ => vec!["λ per line by the Wiener rule: no line was excited".into()],
        }
    } else {
        Vec::new()
    };
    Ok(Inverse::from_frf(inv, trace))
}

/// Spectra over the FRF's lines, one channel per (name, values) pair.
fn spectrum(frf: &Frf, names: Vec<String>, unit: &str, values: Vec<f64>) -> SpectrumHandle {
    SpectrumHandle(Arc::new(Spectrum {
        f: frf.f.clone(),
        units: vec![unit.to_string(); names.len()],
        names,
        values,
        segments: frf.segments,
    }))
}

/// `[k][j][i]` per line to channel-major (j, i) channels.
fn per_pair(frf: &Frf, v: &[f64], per_line: usize) -> Vec<f64> {
    let nf = frf.lines();
    let mut out = vec![0.0; per_line * nf];
    for k in 0..nf {
        for c in 0..per_line {
            out[c * nf + k] = v[k * per_line + c];
        }
    }
    out
}

fn pair_names(frf: &Frf) -> Vec<String> {
    frf.outputs
        .iter()
        .flat_map(|y| frf.inputs.iter().map(move |x| format!("{y}/{x}")))
        .collect()
}

fn plot_frf(s: &Session, inv: &FrfInverse, path: &str, o: Map) -> RhaiResultOf<String> {
    let func = "frf.plot";
    let o = Opts::new(func, o, &["title"])?;
    let frf = &inv.frf;
    let title = o
        .string("title", &[])?
        .unwrap_or_else(|| format!("FRF ({}, Δf {} Hz)", frf.provenance(), frf.df()));
    let real = png_path(s, path, func)?;
    let panels = err(func, crate::report::frf_panels(frf))?;
    err(func, frequency_plot(&panels, &title, &real))?;
    Ok(record_png(s, path, &real))
}

pub fn register(api: &mut Api, session: &Rc<Session>) {
    api.engine()
        .register_type_with_name::<FrfHandle>("Frf")
        .register_fn("to_string", |f: &mut FrfHandle| {
            let frf = &f.0.frf;
            format!(
                "Frf({} × {}, {} lines of {} Hz, {})",
                crate::human::count(frf.outputs(), "response", "responses"),
                crate::human::count(frf.inputs(), "drive", "drives"),
                frf.lines(),
                frf.df(),
                frf.provenance()
            )
        });
    api.doc(
        "function",
        "invert::frf(u: Signals, y: Signals [, #{nfft, overlap, window, detrend, estimator, rcond, lambda, band, min_coherence, mode, taper}]) -> Inverse",
        "The frequency-domain baseline (RPC / ITFC style, sec. 1.2, ch. 9): the FRF matrix from \
         drives `u` and responses `y` by Welch averaging (`nfft` default 4096, `overlap` 0.5, \
         `window` \"hann\", `detrend` \"mean\"; `estimator` \"h1\" (default), \"h2\" (square \
         only) or \"hv\"), inverted line by line — SVD truncation below `rcond` (default 1e-3) × \
         σ_max and Tikhonov regularisation: `lambda` × σ_max, or `lambda: \"auto\"` (the default \
         unless `lambda` or `rcond` is given) the Wiener rule per line, λ² = the responses' \
         noise density the drives do not explain ((1 − γ²)·G_yy, from the multiple coherence) \
         over the drive density measured with, so that lines the noise decides are damped and \
         lines the excitation did not reach give no drive (the trace gives the median and range \
         chosen; assumes the responses to reproduce carry the identification's noise); least \
         squares for more responses than drives \
         — and applied as `mode` \"frames\" (default: Hann frames of nfft, 50 % overlap-add) or \
         \"whole\" (one transform, `taper` s at each end, zero padded). Lines outside `band` \
         [lo, hi] Hz (default: DC left out) or below `min_coherence` give no drive. The \
         frequency resolution is fs / nfft. Plugs into iterate() like any inverse.",
        r#"let u = excite::random(#{channels: 2, fs: 100, duration: 200, band: [0.5, 40], fade: 1, seed: 9});
let y = ss([[0.6, 0.0], [0.0, 0.3]], [[1.0, 0.2], [0.1, 1.0]], [[1.0, 0.0], [0.0, 1.0]], [[0.0, 0.0], [0.0, 0.0]], 100).simulate(u);
let inv = invert::frf(u, y, #{nfft: 1000, mode: "whole"});
assert(inv.method == "frf" && inv.is_stable());
let back = inv.apply(y);
assert((back - u).rms()[0] < 0.01 * u.rms()[0]);
// by default λ comes per line from the measurement's noise (here none: nothing is damped)
assert(inv.formulation.contains("Wiener") && inv.trace.some(|l| l.contains("median")));
assert(invert::frf(u, y, #{rcond: 1e-3}).formulation.contains("SVD truncation below 0.001"));"#,
    );
    api.module_fn("invert", "frf", |u: Signals, y: Signals| {
        frf_inverse(&u, &y, Map::new()).map(|i| InverseHandle(Arc::new(i), None))
    });
    api.module_fn("invert", "frf", |u: Signals, y: Signals, o: Map| {
        frf_inverse(&u, &y, o).map(|i| InverseHandle(Arc::new(i), None))
    });
    api.doc(
        "function",
        "invert::frf(path: string [, #{fs, rcond, lambda, band, mode, taper}]) -> Inverse",
        "The frequency-domain inverse of an FRF matrix measured elsewhere — Simcenter Testlab, \
         ME'scope, another Reverso run (`io::write(inv.frf(), \"h.uff\")`) — read from UFF 58 \
         (.uff .unv, ASCII or binary: one function-type-4 dataset per response and drive, an \
         even spacing from 0 Hz; responses and drives by node and direction, named as Reverso \
         writes them or `node:direction`), inverted line by line as invert::frf(u, y) does: \
         `rcond` (default 1e-3) or a number for `lambda`, `band`, `mode`, `taper`. The file \
         carries no spectra, so neither `lambda: \"auto\"` nor `min_coherence` applies, and the \
         FRF's coherence is unknown. Its last line is taken as the Nyquist frequency unless `fs` \
         gives the rate it was measured at (lines the file does not hold are then zero: no \
         drive). The file's SHA-256 goes into run.json.",
        r#"let u = excite::random(#{channels: 2, fs: 100, duration: 200, band: [0.5, 40], fade: 1, seed: 9});
let y = ss([[0.6, 0.0], [0.0, 0.3]], [[1.0, 0.2], [0.1, 1.0]], [[1.0, 0.0], [0.0, 1.0]], [[0.0, 0.0], [0.0, 0.0]], 100).simulate(u);
let measured = invert::frf(u, y, #{nfft: 1000, mode: "whole", rcond: 1e-3});
io::write(measured.frf(), "h.uff");
let inv = invert::frf("h.uff", #{mode: "whole"});
assert(inv.frf().outputs == ["y1", "y2"] && inv.frf().estimator == "imported");
assert(inv.frf().lines == 501 && inv.frf().df == 0.1);
// the E20.12 text keeps 12 digits: the same drives to 1e-9
assert((inv.apply(y) - measured.apply(y)).max_abs()[0] < 1e-9 * u.max_abs()[0]);"#,
    );
    let s = session.clone();
    api.module_fn("invert", "frf", move |p: &str| {
        frf_file(&s, p, Map::new()).map(|i| InverseHandle(Arc::new(i), None))
    });
    let s = session.clone();
    api.module_fn("invert", "frf", move |p: &str, o: Map| {
        frf_file(&s, p, o).map(|i| InverseHandle(Arc::new(i), None))
    });
    api.doc(
        "method",
        "inv.frf() -> Frf",
        "The FRF matrix behind an invert::frf inverse, with its spectra (none for an FRF read \
         from a file).",
        r#"let u = excite::random(#{fs: 100, duration: 60, seed: 2});
let f = invert::frf(u, u * 2.0, #{nfft: 500}).frf();
assert(f.lines == 251 && f.df == 0.2 && f.outputs == ["ch1"]);"#,
    )
    .global("frf", |i: &mut InverseHandle| match i.0.realisation() {
        Realisation::Frf(f) => Ok(FrfHandle(f.clone())),
        _ => fail(format!(
            "inv.frf: the {} has no FRF; make one with invert::frf(u, y, #{{..}})",
            i.0.formulation()
        )),
    });
    api.doc(
        "property",
        "frf.lines / frf.df / frf.nfft / frf.segments / frf.estimator / frf.inputs / frf.outputs",
        "Number of lines, their spacing (Hz), the segment length, the number of averaged \
         segments, the estimator (\"h1\", \"h2\", \"hv\"), and the drive and response names.",
        r#"let u = excite::random(#{channels: 2, fs: 64, duration: 64, seed: 3});
let f = invert::frf(u, u, #{nfft: 512, estimator: "hv"}).frf();
assert(f.nfft == 512 && f.df == 0.125 && f.segments == 15 && f.estimator == "hv" && f.inputs == ["ch1", "ch2"]);"#,
    )
    .getter("lines", |f: &mut FrfHandle| f.0.frf.lines() as i64)
    .getter("df", |f: &mut FrfHandle| f.0.frf.df())
    .getter("nfft", |f: &mut FrfHandle| f.0.frf.nfft as i64)
    .getter("segments", |f: &mut FrfHandle| f.0.frf.segments as i64)
    .getter("estimator", |f: &mut FrfHandle| {
        f.0.frf.estimator.name().to_string()
    })
    .getter("inputs", |f: &mut FrfHandle| -> Array {
        f.0.frf.inputs.iter().map(|n| Dynamic::from(n.clone())).collect()
    })
    .getter("outputs", |f: &mut FrfHandle| -> Array {
        f.0.frf.outputs.iter().map(|n| Dynamic::from(n.clone())).collect()
    });
    api.doc(
        "method",
        "frf.at(f) -> [[#{re, im}]]",
        "H at `f` Hz (linear interpolation between lines): one row per response, one entry per \
         drive.",
        r#"let u = excite::random(#{fs: 100, duration: 60, seed: 4});
let h = invert::frf(u, u * 3.0, #{nfft: 500}).frf().at(10.0);
assert((h[0][0].re - 3.0).abs() < 1e-9 && h[0][0].im.abs() < 1e-9);"#,
    )
    .global("at", |f: &mut FrfHandle, at: f64| -> RhaiResultOf<Array> {
        let frf = &f.0.frf;
        let h = err("frf.at", frf.at(at))?;
        let m = frf.inputs();
        Ok(h.chunks(m)
            .map(|row| {
                Dynamic::from_array(
                    row.iter()
                        .map(|c| {
                            let mut mp = Map::new();
                            mp.insert("re".into(), Dynamic::from(c.re));
                            mp.insert("im".into(), Dynamic::from(c.im));
                            Dynamic::from_map(mp)
                        })
                        .collect(),
                )
            })
            .collect())
    });
    api.doc(
        "method",
        "frf.magnitude() / frf.coherence() / frf.partial_coherence() -> Spectrum",
        "Per response–drive pair (channels named \"response/drive\"): |H|, the ordinary \
         coherence |G_yx|² / (G_xx G_yy), and the partial coherence with the other drives' \
         contributions removed.",
        r#"let u = excite::random(#{channels: 2, fs: 100, duration: 100, seed: 5});
let y = u + u.select([1]).stack(u.select([0])) * 0.5;
let f = invert::frf(u, y, #{nfft: 500}).frf();
assert(f.magnitude().names == ["ch1/ch1", "ch1/ch2", "ch2/ch1", "ch2/ch2"]);
assert((f.magnitude().at(20.0)[0] - 1.0).abs() < 1e-9 && f.partial_coherence().at(20.0)[1] > 0.999);
assert(f.coherence().at(20.0)[0] < 0.9);"#,
    )
    .global("magnitude", |f: &mut FrfHandle| {
        let frf = &f.0.frf;
        let pm = frf.inputs() * frf.outputs();
        let v: Vec<f64> = frf.h.iter().map(|c| c.norm()).collect();
        spectrum(frf, pair_names(frf), "", per_pair(frf, &v, pm))
    })
    .global("coherence", |f: &mut FrfHandle| {
        let frf = &f.0.frf;
        let pm = frf.inputs() * frf.outputs();
        let v = err("frf.coherence", frf.coherence())?;
        Ok::<_, Box<rhai::EvalAltResult>>(spectrum(frf, pair_names(frf), "", per_pair(frf, &v, pm)))
    })
    .global("partial_coherence", |f: &mut FrfHandle| {
        let frf = &f.0.frf;
        let pm = frf.inputs() * frf.outputs();
        let v = err("frf.partial_coherence", frf.partial_coherence())?;
        Ok::<_, Box<rhai::EvalAltResult>>(spectrum(frf, pair_names(frf), "", per_pair(frf, &v, pm)))
    });
    api.doc(
        "method",
        "frf.multiple_coherence() / frf.singular_values() / frf.condition() -> Spectrum",
        "Per response, the multiple coherence with all drives (how much of it the drives \
         explain); the singular values of H per line (σ1 ≥ σ2 …); and the condition number \
         σ_max / σ_min per line — where it is large the inverse amplifies noise and needs \
         rcond or lambda.",
        r#"let u = excite::random(#{channels: 2, fs: 100, duration: 100, seed: 6});
let f = invert::frf(u, u * 2.0, #{nfft: 500}).frf();
assert(f.multiple_coherence().at(10.0)[0] > 0.999);
assert((f.singular_values().at(10.0)[0] - 2.0).abs() < 1e-9 && (f.condition().at(10.0)[0] - 1.0).abs() < 1e-9);"#,
    )
    .global("multiple_coherence", |f: &mut FrfHandle| {
        let frf = &f.0.frf;
        let v = err("frf.multiple_coherence", frf.multiple_coherence())?;
        Ok::<_, Box<rhai::EvalAltResult>>(spectrum(
            frf,
            frf.outputs.clone(),
            "",
            per_pair(frf, &v, frf.outputs()),
        ))
    })
    .global("singular_values", |f: &mut FrfHandle| {
        let frf = &f.0.frf;
        let r = frf.inputs().min(frf.outputs());
        let v = err("frf.singular_values", frf.singular_values())?;
        let names = (1..=r).map(|i| format!("σ{i}")).collect();
        Ok::<_, Box<rhai::EvalAltResult>>(spectrum(frf, names, "", per_pair(frf, &v, r)))
    })
    .global("condition", |f: &mut FrfHandle| {
        let frf = &f.0.frf;
        let r = frf.inputs().min(frf.outputs());
        let v = err("frf.condition", frf.singular_values())?;
        let c: Vec<f64> = v
            .chunks(r)
            .map(|s| {
                let last = s[r - 1];
                if last > 0.0 {
                    s[0] / last
                } else {
                    f64::INFINITY
                }
            })
            .collect();
        Ok::<_, Box<rhai::EvalAltResult>>(spectrum(frf, vec!["condition".into()], "", c))
    });
    api.doc(
        "method",
        "frf.plot(path: string [, #{title}]) -> string",
        "A PNG of |H| per response (every drive's curve, log scale) above the multiple coherence \
         of every response, for the report. Returns the file written.",
        r#"let u = excite::random(#{fs: 100, duration: 60, seed: 7});
let f = invert::frf(u, u * 2.0, #{nfft: 500}).frf();
assert(f.plot("frf.png").ends_with("frf.png"));"#,
    );
    let s = session.clone();
    api.global("plot", move |f: &mut FrfHandle, path: &str| {
        plot_frf(&s, &f.0, path, Map::new())
    });
    let s = session.clone();
    api.global("plot", move |f: &mut FrfHandle, path: &str, o: Map| {
        plot_frf(&s, &f.0, path, o)
    });
}

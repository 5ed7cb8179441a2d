//! Script API of the accuracy and fatigue metrics: `metrics::eta`, `metrics::rms_error`,
//! `metrics::peak_error`, `metrics::correlation`, `metrics::psd_error`,
//! `metrics::level_crossings`, `metrics::rainflow`, `metrics::damage`, `metrics::damage_ratio`,
//! `metrics::range_mean`. Every result is one value (or one list) per channel.

use super::api::Api;
use super::fail;
use super::options::Opts;
use super::signals_api::{err, floats};
use super::RhaiResultOf;
use crate::dsp::{Detrend, WelchOptions, Window};
use crate::metrics::{self, Cycle};
use crate::signal::Signals;
use rhai::{Array, Dynamic, Map};

type Pair = fn(&Signals, &Signals) -> Result<Vec<f64>, metrics::MetricsError>;

/// The exponents of option `b`: one number or several; default 5.
pub(super) fn exponents(o: &Opts) -> RhaiResultOf<(Vec<f64>, bool)> {
    match o.one_or_many("b")? {
        None => Ok((vec![5.0], false)),
        Some(v) => {
            let many = matches!(o.get("b"), Some(d) if d.is_array());
            if v.iter().any(|b| !(b.is_finite() && *b > 0.0)) {
                return fail(format!(
                    "{}: every Basquin exponent b must be positive, not {v:?}",
                    o.func()
                ));
            }
            Ok((v, many))
        }
    }
}

/// Per channel: one value, or one per exponent when several were given.
pub(super) fn per_b(values: Vec<Vec<f64>>, many: bool) -> Array {
    values
        .into_iter()
        .map(|v| {
            if many {
                Dynamic::from_array(floats(v))
            } else {
                Dynamic::from(v[0])
            }
        })
        .collect()
}

fn cycles_array(c: &[Cycle]) -> Array {
    c.iter()
        .map(|c| {
            let mut m = Map::new();
            m.insert("range".into(), Dynamic::from(c.range));
            m.insert("mean".into(), Dynamic::from(c.mean));
            m.insert("count".into(), Dynamic::from(c.count));
            Dynamic::from_map(m)
        })
        .collect()
}

fn register_pair(
    api: &mut Api,
    name: &'static str,
    sig: &'static str,
    doc: &'static str,
    example: &'static str,
    f: Pair,
) {
    api.doc("function", sig, doc, example);
    api.module_fn("metrics", name, move |d: Signals, a: Signals| {
        err(sig.split('(').next().unwrap_or(name), f(&d, &a)).map(floats)
    });
}

fn welch(o: &Opts) -> RhaiResultOf<WelchOptions> {
    Ok(WelchOptions {
        nfft: o.int_in("nfft", 8, 1 << 22)?.map_or(1024, |v| v as usize),
        overlap: o.f64_in("overlap", 0.0, 0.95)?.unwrap_or(0.5),
        window: Window::Hann,
        detrend: Detrend::Mean,
    })
}

pub fn register(api: &mut Api) {
    register_pair(
        api,
        "eta",
        "metrics::eta(desired: Signals, achieved: Signals) -> [float]",
        "The fit parameter η (eq. 6.7, 6.9, 6.11) per channel: 100 · Σ|e| / Σ|desired|, %.",
        r#"let d = excite::random(#{fs: 100, duration: 10, seed: 1});
assert(metrics::eta(d, d)[0] == 0.0 && (metrics::eta(d, d * 1.1)[0] - 10.0).abs() < 1e-9);"#,
        metrics::eta_per_channel,
    );
    register_pair(
        api,
        "rms_error",
        "metrics::rms_error(desired: Signals, achieved: Signals) -> [float]",
        "RMS of the error over the RMS of the desired response, per channel, %.",
        r#"let d = excite::random(#{fs: 100, duration: 10, seed: 2});
assert((metrics::rms_error(d, d * 0.95)[0] - 5.0).abs() < 1e-9);"#,
        metrics::rms_error,
    );
    register_pair(
        api,
        "peak_error",
        "metrics::peak_error(desired: Signals, achieved: Signals) -> [float]",
        "The achieved peak |a| against the desired one, 100 · (max|a| − max|d|) / max|d|, per \
         channel, % (negative: the peaks fall short).",
        r#"let d = excite::random(#{fs: 100, duration: 10, seed: 3});
assert((metrics::peak_error(d, d * 0.9)[0] + 10.0).abs() < 1e-9);"#,
        metrics::peak_error,
    );
    register_pair(
        api,
        "correlation",
        "metrics::correlation(desired: Signals, achieved: Signals) -> [float]",
        "Pearson correlation coefficient per channel (1: the same shape, whatever the scale).",
        r#"let d = excite::random(#{fs: 100, duration: 10, seed: 4});
assert((metrics::correlation(d, d * 3.0)[0] - 1.0).abs() < 1e-12);"#,
        metrics::correlation,
    );

    api.doc(
        "function",
        "metrics::psd_error(desired: Signals, achieved: Signals, #{band, nfft, overlap}) -> [float]",
        "Mean over the lines of `band` [lo, hi] Hz (default 0 … Nyquist) of |10 log10(P_achieved \
         / P_desired)|, per channel, dB (Welch: `nfft` default 1024, `overlap` 0.5, Hann).",
        r#"let d = excite::random(#{fs: 256, duration: 32, band: [1, 50], seed: 5});
let e = metrics::psd_error(d, d * 1.1, #{band: [2, 40], nfft: 512});
assert((e[0] - 0.8279).abs() < 1e-3);"#,
    );
    api.module_fn("metrics", "psd_error", |d: Signals, a: Signals, o: Map| {
        const F: &str = "metrics::psd_error";
        let o = Opts::new(F, o, &["band", "nfft", "overlap"])?;
        let band = match o.numbers("band")? {
            None => (0.0, d.fs() / 2.0),
            Some(v) if v.len() == 2 => (v[0], v[1]),
            Some(v) => return fail(format!("{F}: option `band` must be [lo, hi], not {v:?}")),
        };
        err(F, metrics::psd_error(&d, &a, band, &welch(&o)?)).map(floats)
    });

    api.doc(
        "function",
        "metrics::level_crossings(sig: Signals, levels: [float]) -> [[int]]",
        "Upward crossings of every level, per channel.",
        r#"let s = excite::sweep(#{fs: 100, duration: 10, f0: 1, f1: 1, amplitude: 1});
assert(metrics::level_crossings(s, [0.5, 1.5]) == [[10, 0]]);"#,
    );
    api.module_fn("metrics", "level_crossings", |s: Signals, levels: Array| {
        let mut lv = Vec::with_capacity(levels.len());
        for (i, v) in levels.iter().enumerate() {
            match super::options::as_f64(v) {
                Some(x) => lv.push(x),
                None => {
                    return fail(format!(
                        "metrics::level_crossings: level {i} is {}, not a number",
                        super::options::type_of(v)
                    ))
                }
            }
        }
        Ok::<Array, Box<rhai::EvalAltResult>>(
            metrics::level_crossings(&s, &lv)
                .into_iter()
                .map(|c| {
                    Dynamic::from_array(c.into_iter().map(|n| Dynamic::from(n as i64)).collect())
                })
                .collect(),
        )
    });

    api.doc(
        "function",
        "metrics::rainflow(sig: Signals) -> [[#{range, mean, count}]]",
        "Rainflow counting per ASTM E1049-85 (three-point method; ranges containing the start and \
         the residue as half cycles), per channel: every counted cycle with its range, mean and \
         count (1 or 0.5).",
        r#"let s = signals(1, [[-2, 1, -3, 5, -1, 3, -4, 4, -2]]);
let c = metrics::rainflow(s)[0];
let total = 0.0;
for x in c { if x.range == 4.0 { total += x.count; } }
assert(total == 1.5);  // ASTM E1049-85 table 4"#,
    );
    api.module_fn("metrics", "rainflow", |s: Signals| -> Array {
        s.iter_channels()
            .map(|x| Dynamic::from_array(cycles_array(&metrics::rainflow(x))))
            .collect()
    });

    api.doc(
        "function",
        "metrics::damage(sig: Signals [, #{b}]) -> [float]",
        "Basquin pseudo-damage Σ nᵢ Sᵢᵇ of the rainflow-counted ranges, per channel (`b` default \
         5; an array of exponents gives one value per exponent).",
        r#"let s = signals(1, [[-2, 1, -3, 5, -1, 3, -4, 4, -2]]);
assert(metrics::damage(s, #{b: 1})[0] == 0.5 * 3 + 1.5 * 4 + 0.5 * 6 + 1.0 * 8 + 0.5 * 9);"#,
    );
    let damage = |s: Signals, o: Map| {
        let o = Opts::new("metrics::damage", o, &["b"])?;
        let (bs, many) = exponents(&o)?;
        let v: Vec<Vec<f64>> = s
            .iter_channels()
            .map(|x| {
                let c = metrics::rainflow(x);
                bs.iter().map(|b| metrics::damage(&c, *b)).collect()
            })
            .collect();
        Ok::<Array, Box<rhai::EvalAltResult>>(per_b(v, many))
    };
    api.module_fn("metrics", "damage", move |s: Signals| damage(s, Map::new()));
    api.module_fn("metrics", "damage", damage);

    api.doc(
        "function",
        "metrics::damage_ratio(desired: Signals, achieved: Signals [, #{b}]) -> [float]",
        "Pseudo-damage of the achieved response over that of the desired one, per channel (1: \
         the same fatigue content; (1.1)ᵇ for a response 10 % too large); `b` default 5, or an \
         array of exponents.",
        r#"let d = excite::random(#{fs: 100, duration: 30, seed: 6});
let r = metrics::damage_ratio(d, d * 1.1, #{b: [3, 5]});
assert((r[0][0] - 1.331).abs() < 1e-9 && (r[0][1] - 1.61051).abs() < 1e-9);"#,
    );
    let ratio = |d: Signals, a: Signals, o: Map| {
        const F: &str = "metrics::damage_ratio";
        let o = Opts::new(F, o, &["b"])?;
        err(F, metrics::comparable(&d, &a))?;
        let (bs, many) = exponents(&o)?;
        let mut v = Vec::with_capacity(d.channels());
        for (x, y) in d.iter_channels().zip(a.iter_channels()) {
            let mut row = Vec::with_capacity(bs.len());
            for b in &bs {
                row.push(err(F, metrics::damage_ratio(x, y, *b))?);
            }
            v.push(row);
        }
        Ok::<Array, Box<rhai::EvalAltResult>>(per_b(v, many))
    };
    api.module_fn("metrics", "damage_ratio", move |d: Signals, a: Signals| {
        ratio(d, a, Map::new())
    });
    api.module_fn("metrics", "damage_ratio", ratio);

    api.doc(
        "function",
        "metrics::range_mean(sig: Signals [, #{bins, channel}]) -> #{range_edges, mean_edges, counts}",
        "The rainflow range–mean matrix of one channel (`channel` default 0): `bins` × `bins` \
         (default 32) equal bins over the counted ranges (from 0) and means; `counts[range \
         bin][mean bin]`.",
        r#"let m = metrics::range_mean(signals(1, [[-2, 1, -3, 5, -1, 3, -4, 4, -2]]), #{bins: 9});
let total = 0.0;
for row in m.counts { for c in row { total += c; } }
assert(total == 4.0 && m.range_edges.len() == 10);"#,
    );
    let rm = |s: Signals, o: Map| {
        const F: &str = "metrics::range_mean";
        let o = Opts::new(F, o, &["bins", "channel"])?;
        let bins = o.int_in("bins", 1, 10_000)?.unwrap_or(32) as usize;
        let ch = o
            .int_in("channel", 0, s.channels().max(1) as i64 - 1)?
            .unwrap_or(0) as usize;
        if ch >= s.channels() {
            return fail(format!("{F}: the signals have no channel {ch}"));
        }
        let m = err(
            F,
            metrics::range_mean_matrix(&metrics::rainflow(s.channel(ch)), bins),
        )?;
        let mut out = Map::new();
        out.insert(
            "range_edges".into(),
            Dynamic::from_array(floats(m.range_edges)),
        );
        out.insert(
            "mean_edges".into(),
            Dynamic::from_array(floats(m.mean_edges)),
        );
        out.insert(
            "counts".into(),
            Dynamic::from_array(
                m.counts
                    .chunks(bins)
                    .map(|r| Dynamic::from_array(floats(r.to_vec())))
                    .collect(),
            ),
        );
        Ok::<Map, Box<rhai::EvalAltResult>>(out)
    };
    api.module_fn("metrics", "range_mean", move |s: Signals| rm(s, Map::new()));
    api.module_fn("metrics", "range_mean", rm);

    api.doc(
        "method",
        "x.sig(digits: int) -> string",
        "A number, or an array of numbers (nested arrays too), at `digits` significant digits \
         for people — plain from 1e-3 to 1e5, scientific beyond, trailing zeros kept — as the \
         reports and summaries print them (files and run.json keep full precision).",
        r#"assert(0.7148377827889717.sig(3) == "0.715");
assert(123456.0.sig(3) == "1.23e5" && 2.sig(3) == "2.00");
assert([3.77, 0.6738934].sig(2) == "[3.8, 0.67]");
print(`η ${[0.7148, 2.0106].sig(3)} %`);"#,
    );
    let digits = |d: i64| -> RhaiResultOf<usize> {
        if (1..=17).contains(&d) {
            Ok(d as usize)
        } else {
            fail(format!(
                "sig: {d} significant digits; give 1 to 17 (3 is what reports use)"
            ))
        }
    };
    api.global("sig", move |x: f64, d: i64| {
        Ok::<String, Box<rhai::EvalAltResult>>(crate::human::sig(x, digits(d)?))
    });
    api.global("sig", move |x: i64, d: i64| {
        Ok::<String, Box<rhai::EvalAltResult>>(crate::human::sig(x as f64, digits(d)?))
    });
    api.global("sig", move |a: Array, d: i64| {
        let d = digits(d)?;
        fn one(v: &Dynamic, d: usize) -> Result<String, String> {
            if let Some(a) = v.read_lock::<Array>() {
                let parts: Result<Vec<String>, String> = a.iter().map(|x| one(x, d)).collect();
                return Ok(format!("[{}]", parts?.join(", ")));
            }
            match super::options::as_f64(v) {
                Some(x) => Ok(crate::human::sig(x, d)),
                None => Err(format!(
                    "sig: {} is not a number; give numbers or arrays of numbers",
                    super::options::type_of(v)
                )),
            }
        }
        one(&Dynamic::from_array(a), d).or_else(fail)
    });

    api.doc(
        "function",
        "nearest(name: string, names: [string]) -> string or ()",
        "The name among `names` nearest to a misspelt `name` (within a third of its length in \
         edits, or the one name it begins), for \"did you mean\" in a policy's own messages; \
         () when none is near or `name` is one of them.",
        r#"assert(nearest("frequency_domian", ["fig_5_2", "frequency_domain"]) == "frequency_domain");
assert(nearest("fft", ["fig_5_2", "frequency_domain"]) == ());"#,
    );
    api.global("nearest", |name: &str, names: Array| -> Dynamic {
        let names: Vec<String> = names.iter().map(|n| n.to_string()).collect();
        match crate::human::nearest(name, names.iter().map(|n| n.as_str())) {
            Some(n) => Dynamic::from(n.to_string()),
            None => Dynamic::UNIT,
        }
    });
}

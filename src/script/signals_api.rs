//! Script API of `Signals`: constructors, properties, indexing, editing, statistics, operators.

use super::api::Api;
use super::fail;
use super::options::{as_f64, as_int, rows_of_numbers, type_of};
use super::RhaiResultOf;
use crate::signal::Signals;
use rhai::{Array, Dynamic, ImmutableString, Map};

/// A number argument (INT or FLOAT).
pub fn num(v: &Dynamic, func: &str, what: &str) -> RhaiResultOf<f64> {
    match as_f64(v) {
        Some(f) => Ok(f),
        None => fail(format!(
            "{func}: {what} must be a number, not {}",
            type_of(v)
        )),
    }
}

/// A non-negative integer argument (INT, or FLOAT with no fraction).
pub fn count(v: &Dynamic, func: &str, what: &str) -> RhaiResultOf<usize> {
    match as_int(v) {
        Some(i) if i >= 0 => Ok(i as usize),
        Some(i) => fail(format!("{func}: {what} is {i}; it must not be negative")),
        None => fail(format!(
            "{func}: {what} must be an integer, not {}",
            type_of(v)
        )),
    }
}

/// An array of strings.
pub fn strings(a: &Array, func: &str, what: &str) -> RhaiResultOf<Vec<String>> {
    a.iter()
        .enumerate()
        .map(|(i, v)| match v.clone().into_string() {
            Ok(s) => Ok(s),
            Err(_) => fail(format!(
                "{func}: {what}[{i}] must be a string, not {}",
                type_of(v)
            )),
        })
        .collect()
}

/// Per-channel values as a Rhai array of FLOAT.
/// Numbers, one per channel, for an operator.
fn per_channel(a: &Array, func: &str) -> RhaiResultOf<Vec<f64>> {
    a.iter()
        .enumerate()
        .map(|(i, v)| {
            as_f64(v).map_or_else(
                || {
                    fail(format!(
                        "{func}: element {i} of the offsets is {}, not a number",
                        type_of(v)
                    ))
                },
                Ok,
            )
        })
        .collect()
}

pub fn floats(v: Vec<f64>) -> Array {
    v.into_iter().map(Dynamic::from_float).collect()
}

/// Maps a core error into a script error prefixed by the function name.
pub fn err<T, E: std::fmt::Display>(func: &str, r: Result<T, E>) -> RhaiResultOf<T> {
    r.or_else(|e| fail(format!("{func}: {e}")))
}

fn from_rows(fs: &Dynamic, data: Array, names: Option<&Array>) -> RhaiResultOf<Signals> {
    const F: &str = "signals";
    let fs = num(fs, F, "fs")?;
    // data is one array of samples per channel
    let chans = rows_of_numbers(&Dynamic::from_array(data), F, "data")?;
    let names = match names {
        Some(n) => Some(strings(n, F, "names")?),
        None => None,
    };
    err(F, Signals::from_channels(fs, chans, names))
}

fn selection(sig: &Signals, which: &Array) -> RhaiResultOf<Vec<usize>> {
    which
        .iter()
        .map(|w| {
            if let Ok(i) = w.as_int() {
                err("select", sig.checked_index(i))
            } else if let Some(s) = w.read_lock::<ImmutableString>() {
                err("select", sig.index_of(s.as_str()))
            } else {
                fail(format!(
                    "select: channels are chosen by index or name, not {}",
                    type_of(w)
                ))
            }
        })
        .collect()
}

pub fn register(api: &mut Api) {
    api.engine()
        .register_type_with_name::<Signals>("Signals")
        .register_fn("to_string", |s: &mut Signals| s.to_string())
        .register_fn("to_debug", |s: &mut Signals| s.to_string());

    api.doc(
        "function",
        "signals(fs, data: [[...], ...] [, names: [string]]) -> Signals",
        "Multichannel signals from one array of samples per channel, sampled at `fs` Hz. Every \
         sample must be finite, every channel the same length, names unique (default ch1, ch2, …).",
        r#"let s = signals(100, [[0.0, 1.0, 0.5], [2, 3, 4]], ["left", "right"]);
assert(s.channels == 2 && s.len == 3, "shape");"#,
    )
    .global("signals", |fs: Dynamic, data: Array| {
        from_rows(&fs, data, None)
    })
    .global("signals", |fs: Dynamic, data: Array, names: Array| {
        from_rows(&fs, data, Some(&names))
    });

    api.doc(
        "function",
        "zeros(fs, channels: int, len: int) -> Signals",
        "`channels` channels of `len` zero samples at `fs` Hz, named ch1, ch2, …",
        r#"let z = zeros(256, 3, 1024);
assert(z.duration == 4.0, "4 s");"#,
    )
    .global("zeros", |fs: Dynamic, ch: Dynamic, len: Dynamic| {
        let fs = num(&fs, "zeros", "fs")?;
        let ch = count(&ch, "zeros", "channels")?;
        let len = count(&len, "zeros", "len")?;
        err("zeros", Signals::zeros(fs, ch, len))
    });

    api.doc(
        "property",
        "sig.fs -> float",
        "Sampling frequency in Hz.",
        r#"let s = zeros(512, 1, 8);
assert(s.fs == 512.0);"#,
    )
    .getter("fs", |s: &mut Signals| s.fs());
    api.doc(
        "property",
        "sig.len -> int",
        "Samples per channel.",
        r#"assert(zeros(10, 2, 7).len == 7);"#,
    )
    .getter("len", |s: &mut Signals| s.len() as i64);
    api.doc(
        "property",
        "sig.channels -> int",
        "Number of channels.",
        r#"assert(zeros(10, 2, 7).channels == 2);"#,
    )
    .getter("channels", |s: &mut Signals| s.channels() as i64);
    api.doc(
        "property",
        "sig.duration -> float",
        "Record length in seconds (len / fs).",
        r#"assert(zeros(10, 1, 25).duration == 2.5);"#,
    )
    .getter("duration", |s: &mut Signals| s.duration());
    api.doc(
        "property",
        "sig.names -> [string]",
        "Channel names.",
        r#"let s = signals(1, [[1], [2]], ["a", "b"]);
assert(s.names == ["a", "b"]);"#,
    )
    .getter("names", |s: &mut Signals| -> Array {
        s.names().iter().map(|n| Dynamic::from(n.clone())).collect()
    });
    api.doc(
        "property",
        "sig.units -> [string]",
        "Channel units (\"\" where unknown).",
        r#"let s = signals(1, [[1]]).with_units(["mm"]);
assert(s.units == ["mm"]);"#,
    )
    .getter("units", |s: &mut Signals| -> Array {
        s.units().iter().map(|n| Dynamic::from(n.clone())).collect()
    });

    api.doc(
        "property",
        "sig.meta -> map",
        "The file's metadata records (an RPC III header: FORMAT, DELTA_T, DESC.CHAN_1, …) as a map \
         of strings; empty for data that did not come from such a file.",
        r#"let s = signals(10, [[1, 2]]).with_meta(#{"TEST.BAY": "3"});
assert(s.meta["TEST.BAY"] == "3");"#,
    )
    .getter("meta", |s: &mut Signals| -> Map {
        let mut m = Map::new();
        for (k, v) in s.meta() {
            m.entry(k.as_str().into()).or_insert_with(|| Dynamic::from(v.clone()));
        }
        m
    });
    api.doc(
        "method",
        "sig.header() -> [[string, string]]",
        "The metadata records in file order, as [key, value] pairs.",
        r#"let s = signals(10, [[1]]).with_meta(#{"B": "2", "A": "1"});
assert(s.header().len() == 2);"#,
    )
    .global("header", |s: &mut Signals| -> Array {
        s.meta()
            .iter()
            .map(|(k, v)| {
                Dynamic::from_array(vec![Dynamic::from(k.clone()), Dynamic::from(v.clone())])
            })
            .collect()
    });
    api.doc(
        "method",
        "sig.with_meta(records: map) -> Signals",
        "A copy whose metadata records are `records` (values become strings); an RPC III write \
         keeps every record it does not generate itself.",
        r#"let s = zeros(10, 1, 4).with_meta(#{"TEST.LAB": "Bay 3", "TEST.RUN": 7});
assert(s.meta["TEST.RUN"] == "7");"#,
    )
    .global("with_meta", |s: &mut Signals, m: Map| {
        let recs = m
            .into_iter()
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect();
        s.with_meta(recs)
    });

    api.doc(
        "method",
        "sig[i: int] / sig[name: string] -> Signals",
        "One channel, by index (negative counts from the end) or by name.",
        r#"let s = signals(1, [[1, 2], [3, 4]], ["a", "b"]);
assert(s[1].names == ["b"] && s["a"].max_abs()[0] == 2.0);"#,
    )
    .indexer(|s: &mut Signals, i: i64| {
        let i = err("sig[i]", s.checked_index(i))?;
        err("sig[i]", s.select(&[i]))
    })
    .indexer(|s: &mut Signals, name: ImmutableString| {
        let i = err("sig[name]", s.index_of(&name))?;
        err("sig[name]", s.select(&[i]))
    });

    api.doc(
        "method",
        "sig.with_names(names: [string]) -> Signals",
        "A copy with new channel names (one per channel, unique).",
        r#"let s = zeros(1, 2, 3).with_names(["x", "y"]);
assert(s.names[1] == "y");"#,
    )
    .global("with_names", |s: &mut Signals, n: Array| {
        let n = strings(&n, "with_names", "names")?;
        err("with_names", s.with_names(n))
    });
    api.doc(
        "method",
        "sig.with_units(units: [string]) -> Signals",
        "A copy with new channel units (one per channel).",
        r#"let s = zeros(1, 2, 3).with_units(["mm", "N"]);
assert(s.units == ["mm", "N"]);"#,
    )
    .global("with_units", |s: &mut Signals, u: Array| {
        let u = strings(&u, "with_units", "units")?;
        err("with_units", s.with_units(u))
    });

    api.doc(
        "method",
        "sig.slice(t0, t1) -> Signals",
        "The samples at times t0 ≤ t < t1 (seconds from the first sample).",
        r#"let s = zeros(100, 1, 1000).slice(2, 3.5);
assert(s.len == 150);"#,
    )
    .global("slice", |s: &mut Signals, t0: Dynamic, t1: Dynamic| {
        let t0 = num(&t0, "slice", "t0")?;
        let t1 = num(&t1, "slice", "t1")?;
        err("slice", s.slice(t0, t1))
    });
    api.doc(
        "method",
        "sig.select(channels: [int | string]) -> Signals",
        "The chosen channels, by index or name, in the order given.",
        r#"let s = signals(1, [[1], [2], [3]], ["a", "b", "c"]).select(["c", 0]);
assert(s.names == ["c", "a"]);"#,
    )
    .global("select", |s: &mut Signals, which: Array| {
        let idx = selection(s, &which)?;
        err("select", s.select(&idx))
    });
    api.doc(
        "method",
        "sig.stack(other: Signals) -> Signals",
        "The channels of `sig` followed by those of `other` (same fs and length, unique names).",
        r#"let a = signals(1, [[1, 2]], ["a"]);
let b = signals(1, [[3, 4]], ["b"]);
assert(a.stack(b).channels == 2);"#,
    )
    .global("stack", |s: &mut Signals, o: Signals| {
        err("stack", s.stack(&o))
    });
    api.doc(
        "method",
        "sig.append(other: Signals) -> Signals",
        "`other` appended in time (same fs and channel names).",
        r#"let a = zeros(10, 2, 5);
assert(a.append(a).len == 10);"#,
    )
    .global("append", |s: &mut Signals, o: Signals| {
        err("append", s.append(&o))
    });
    api.doc(
        "method",
        "sig.reversed() -> Signals",
        "Every channel reversed in time.",
        r#"let s = signals(1, [[1, 2, 3]]).reversed();
assert(s.to_array()[0] == [3.0, 2.0, 1.0]);"#,
    )
    .global("reversed", |s: &mut Signals| s.reversed());

    api.doc(
        "method",
        "sig.rms() -> [float]",
        "Root mean square per channel.",
        r#"let s = signals(1, [[3, -3, 3, -3]]);
assert(s.rms()[0] == 3.0);"#,
    )
    .global("rms", |s: &mut Signals| floats(s.rms()));
    api.doc(
        "method",
        "sig.max_abs() -> [float]",
        "Largest absolute value per channel.",
        r#"assert(signals(1, [[1, -5, 2]]).max_abs() == [5.0]);"#,
    )
    .global("max_abs", |s: &mut Signals| floats(s.max_abs()));
    api.doc(
        "method",
        "sig.mean() -> [float]",
        "Mean per channel.",
        r#"assert(signals(1, [[1, 2, 3]]).mean() == [2.0]);"#,
    )
    .global("mean", |s: &mut Signals| floats(s.mean()));
    api.doc(
        "method",
        "sig.min() -> [float]",
        "Smallest value per channel.",
        r#"assert(signals(1, [[1, -2, 3]]).min() == [-2.0]);"#,
    )
    .global("min", |s: &mut Signals| floats(s.min()));
    api.doc(
        "method",
        "sig.max() -> [float]",
        "Largest value per channel.",
        r#"assert(signals(1, [[1, -2, 3]]).max() == [3.0]);"#,
    )
    .global("max", |s: &mut Signals| floats(s.max()));
    api.doc(
        "method",
        "sig.to_array() -> [[float]]",
        "The samples as one array per channel (a small, explicit conversion; limited by the \
         sandbox's array size).",
        r#"assert(signals(2, [[1, 2]]).to_array() == [[1.0, 2.0]]);"#,
    )
    .global("to_array", |s: &mut Signals| -> Array {
        s.iter_channels()
            .map(|c| Dynamic::from_array(c.iter().map(|v| Dynamic::from_float(*v)).collect()))
            .collect()
    });

    api.doc(
        "operator",
        "sig + sig, sig - sig -> Signals",
        "Sample-wise sum and difference; shapes (channels, samples, fs) must match.",
        r#"let a = signals(1, [[1, 2]]);
assert((a + a - a).to_array() == a.to_array());"#,
    )
    .global("+", |a: &mut Signals, b: Signals| err("+", a.add(&b)))
    .global("-", |a: &mut Signals, b: Signals| err("-", a.sub(&b)));
    api.doc(
        "operator",
        "sig + k, sig - k, sig + [k1, k2, ..], sig - [k1, k2, ..] -> Signals",
        "Every sample offset by the number `k` (a static offset, e.g. a rig's initial condition; \
         a step of height 1: `zeros(fs, 1, n) + 1`), or each channel by its own value (a \
         transducer's zero offset).",
        r#"let a = signals(1, [[1, 2]]);
assert((a + 1).to_array() == [[2.0, 3.0]] && (a - 0.5).to_array() == [[0.5, 1.5]]);
let b = signals(1, [[1, 2], [10, 20]]) - [1, 10];
assert(b.to_array() == [[0.0, 1.0], [0.0, 10.0]]);"#,
    )
    .global("+", |a: &mut Signals, k: Array| {
        let k = per_channel(&k, "+")?;
        err("+", a.offset_channels(&k))
    })
    .global("-", |a: &mut Signals, k: Array| {
        let k: Vec<f64> = per_channel(&k, "-")?.iter().map(|v| -v).collect();
        err("-", a.offset_channels(&k))
    })
    .global("+", |a: &mut Signals, k: f64| err("+", a.offset(k)))
    .global("+", |a: &mut Signals, k: i64| err("+", a.offset(k as f64)))
    .global("-", |a: &mut Signals, k: f64| err("-", a.offset(-k)))
    .global("-", |a: &mut Signals, k: i64| {
        err("-", a.offset(-(k as f64)))
    });
    api.doc(
        "operator",
        "sig * k, k * sig, sig / k, -sig -> Signals",
        "Every sample scaled by the number `k`.",
        r#"let a = signals(1, [[1, 2]]);
assert((2 * a / 4).to_array() == [[0.5, 1.0]] && (-a).max() == [-1.0]);"#,
    )
    .global("*", |a: &mut Signals, k: f64| err("*", a.scale(k)))
    .global("*", |a: &mut Signals, k: i64| err("*", a.scale(k as f64)))
    .global("*", |k: f64, a: Signals| err("*", a.scale(k)))
    .global("*", |k: i64, a: Signals| err("*", a.scale(k as f64)))
    .global("/", |a: &mut Signals, k: f64| {
        if k == 0.0 {
            return fail("/: division of signals by zero");
        }
        err("/", a.scale(1.0 / k))
    })
    .global("/", |a: &mut Signals, k: i64| {
        if k == 0 {
            return fail("/: division of signals by zero");
        }
        err("/", a.scale(1.0 / k as f64))
    })
    .global("-", |a: &mut Signals| err("-", a.scale(-1.0)));
}

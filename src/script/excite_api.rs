//! Script API of excitation: `excite::random`, `excite::sweep`, `excite::multisine`,
//! `excite::burst`, `excite::pulse`. Seeds not given are drawn fresh and recorded in run.json.

use super::api::Api;
use super::options::{as_f64, rows_of_numbers, type_of, Opts};
use super::session::Session;
use super::signals_api::err;
use super::RhaiResultOf;
use super::{call_site, fail};
use crate::excite::{
    burst, multisine, pulse, random, sweep, BurstSpec, MultisineSpec, Psd, PulseShape, PulseSpec,
    RandomSpec, SweepKind, SweepSpec,
};
use crate::signal::Signals;
use rhai::{Map, NativeCallContext};
use std::rc::Rc;

fn fresh_seed() -> u64 {
    let t = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0);
    // splitmix64 finaliser over time and process id
    let mut z = t ^ ((std::process::id() as u64) << 32) ^ 0x9e37_79b9_7f4a_7c15;
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    (z ^ (z >> 31)) & ((1u64 << 53) - 1)
}

fn required(o: &Opts, key: &str, what: &str) -> RhaiResultOf<f64> {
    match o.positive(key)? {
        Some(v) => Ok(v),
        None => fail(format!("{}: option `{key}` ({what}) is required", o.func())),
    }
}

fn band(o: &Opts, fs: f64) -> RhaiResultOf<(f64, f64)> {
    match o.numbers("band")? {
        None => Ok((0.0, fs / 2.0)),
        Some(b) if b.len() == 2 => Ok((b[0], b[1])),
        Some(b) => fail(format!(
            "{}: option `band` must be [lo, hi] in Hz, not {} numbers",
            o.func(),
            b.len()
        )),
    }
}

fn rms(o: &Opts) -> RhaiResultOf<Vec<f64>> {
    match o.get("rms") {
        None => Ok(vec![1.0]),
        Some(v) if v.is_array() => Ok(o.numbers("rms")?.unwrap_or_default()),
        Some(v) => match as_f64(v) {
            Some(f) => Ok(vec![f]),
            None => fail(format!(
                "{}: option `rms` must be a number or one per channel, not {}",
                o.func(),
                type_of(v)
            )),
        },
    }
}

fn psd(o: &Opts) -> RhaiResultOf<Psd> {
    match o.get("psd") {
        None => Ok(Psd::Flat),
        Some(v) if v.is_string() => match o.string("psd", &["flat", "pink"])?.as_deref() {
            Some("pink") => Ok(Psd::Pink),
            _ => Ok(Psd::Flat),
        },
        Some(v) if v.is_array() => {
            let rows = rows_of_numbers(v, o.func(), "option `psd`")?;
            if let Some(r) = rows.iter().find(|r| r.len() != 2) {
                return fail(format!(
                    "{}: option `psd` table rows must be [f_hz, level], not {} numbers",
                    o.func(),
                    r.len()
                ));
            }
            Ok(Psd::Table(rows.iter().map(|r| (r[0], r[1])).collect()))
        }
        Some(v) => fail(format!(
            "{}: option `psd` must be \"flat\", \"pink\" or a table [[f_hz, level], ...], not {}",
            o.func(),
            type_of(v)
        )),
    }
}

fn seed(ctx: &NativeCallContext, s: &Session, o: &Opts) -> RhaiResultOf<u64> {
    let given = o.int_in("seed", 0, i64::MAX)?;
    let seed = match given {
        Some(g) => g as u64,
        None => match s.fresh_seed(o.func(), fresh_seed) {
            Ok(x) => x,
            Err(m) => return crate::script::fail(format!("{}: {m}", o.func())),
        },
    };
    s.record_seed(
        o.func(),
        seed,
        given.is_some(),
        call_site(ctx, &s.script_name),
    );
    Ok(seed)
}

/// The options shared by the random-phase generators; `duration_key` is `duration` or `period`.
fn random_spec(
    ctx: &NativeCallContext,
    s: &Session,
    o: &Opts,
    duration_key: &str,
) -> RhaiResultOf<RandomSpec> {
    let fs = required(o, "fs", "Hz")?;
    Ok(RandomSpec {
        channels: o.int_in("channels", 1, 4096)?.unwrap_or(1) as usize,
        fs,
        duration: required(o, duration_key, "s")?,
        band: band(o, fs)?,
        rms: rms(o)?,
        psd: psd(o)?,
        fade: o.f64_in("fade", 0.0, f64::INFINITY)?.unwrap_or(0.0),
        seed: seed(ctx, s, o)?,
    })
}

const RANDOM_KEYS: &[&str] = &[
    "channels", "fs", "duration", "band", "rms", "psd", "seed", "fade",
];
const SWEEP_KEYS: &[&str] = &[
    "channels",
    "fs",
    "duration",
    "f0",
    "f1",
    "amplitude",
    "kind",
    "fade",
];
const MULTISINE_KEYS: &[&str] = &[
    "channels", "fs", "period", "periods", "band", "rms", "psd", "seed", "phases",
];
const BURST_KEYS: &[&str] = &[
    "channels", "fs", "duration", "band", "rms", "psd", "seed", "fade", "on", "off",
];

pub fn register(api: &mut Api, session: &Rc<Session>) {
    api.doc(
        "function",
        "excite::random(#{channels, fs, duration, band, rms, psd, seed, fade}) -> Signals",
        "Band-limited Gaussian random drives, mutually uncorrelated, synthesised by one inverse \
         FFT of the whole record with random phases (resolution 1/duration). `band` [lo, hi] Hz \
         (zero outside; default 0..fs/2), `rms` one value or one per channel (met exactly, \
         default 1), `psd` \"flat\" (default), \"pink\" or [[f_hz, level], ...] (log-log), `fade` \
         cosine fade-in/out in s, `seed` (ChaCha20; absent: a fresh seed, recorded in run.json).",
        r#"let u = excite::random(#{channels: 2, fs: 256, duration: 8, band: [1, 40], rms: 0.5, seed: 1});
assert(u.channels == 2 && u.len == 2048);
assert((u.rms()[1] - 0.5).abs() < 1e-9);"#,
    );
    let s = session.clone();
    api.module_fn("excite", "random", move |ctx: NativeCallContext, o: Map| {
        let o = Opts::new("excite::random", o, RANDOM_KEYS)?;
        let spec = random_spec(&ctx, &s, &o, "duration")?;
        err("excite::random", random(&spec))
    });

    api.doc(
        "function",
        "excite::sweep(#{channels, fs, duration, f0, f1, amplitude, kind, fade}) -> Signals",
        "A sine sweep from `f0` to `f1` Hz over `duration` s with peak `amplitude` (default 1): \
         `kind` \"linear\" (default) or \"log\" (constant octaves per second); every channel \
         carries the same sweep; `fade` cosine fade-in/out in s.",
        r#"let s = excite::sweep(#{fs: 1000, duration: 5, f0: 2, f1: 100, amplitude: 0.5, kind: "log"});
assert(s.len == 5000 && s.max_abs()[0] <= 0.5);"#,
    )
    .module_fn("excite", "sweep", |o: Map| -> RhaiResultOf<Signals> {
        const F: &str = "excite::sweep";
        let o = Opts::new(F, o, SWEEP_KEYS)?;
        let spec = SweepSpec {
            channels: o.int_in("channels", 1, 4096)?.unwrap_or(1) as usize,
            fs: required(&o, "fs", "Hz")?,
            duration: required(&o, "duration", "s")?,
            f0: required(&o, "f0", "Hz")?,
            f1: required(&o, "f1", "Hz")?,
            amplitude: o.positive("amplitude")?.unwrap_or(1.0),
            kind: match o.string("kind", &["linear", "log"])?.as_deref() {
                Some("log") => SweepKind::Log,
                _ => SweepKind::Linear,
            },
            fade: o.f64_in("fade", 0.0, f64::INFINITY)?.unwrap_or(0.0),
        };
        err(F, sweep(&spec))
    });

    api.doc(
        "function",
        "excite::multisine(#{channels, fs, period, periods, band, rms, psd, seed, phases}) -> Signals",
        "A periodic multisine: lines every 1/period Hz inside `band`, amplitudes from `psd`, \
         `phases` \"random\" (default, seeded) or \"schroeder\" (low crest factor), one period \
         synthesised and repeated `periods` times (default 1) so that every period is identical. \
         `sig.crest()` reports the crest factor.",
        r#"let m = excite::multisine(#{fs: 512, period: 2, periods: 4, band: [1, 50], rms: 1, seed: 2});
assert(m.len == 4096 && (m.rms()[0] - 1.0).abs() < 1e-9);
print(`crest factor ${m.crest()[0]}`);"#,
    );
    let s = session.clone();
    api.module_fn(
        "excite",
        "multisine",
        move |ctx: NativeCallContext, o: Map| {
            const F: &str = "excite::multisine";
            let o = Opts::new(F, o, MULTISINE_KEYS)?;
            let schroeder =
                o.string("phases", &["random", "schroeder"])?.as_deref() == Some("schroeder");
            let r = random_spec(&ctx, &s, &o, "period")?;
            let spec = MultisineSpec {
                channels: r.channels,
                fs: r.fs,
                period: r.duration,
                periods: o.int_in("periods", 1, 1_000_000)?.unwrap_or(1) as usize,
                band: r.band,
                rms: r.rms,
                psd: r.psd,
                seed: r.seed,
                schroeder,
            };
            err(F, multisine(&spec))
        },
    );

    api.doc(
        "function",
        "excite::burst(#{channels, fs, duration, band, rms, psd, seed, fade, on, off}) -> Signals",
        "Random bursts: the band-limited random drive of `excite::random`, on for `on` s and \
         quiet for `off` s from the start, each burst faded in and out over `fade` s; `rms` is \
         met over the bursts.",
        r#"let b = excite::burst(#{fs: 256, duration: 10, band: [1, 40], on: 2, off: 0.5, fade: 0.1, seed: 4});
assert(b.slice(2.1, 2.4).max_abs()[0] == 0.0);"#,
    );
    let s = session.clone();
    api.module_fn("excite", "burst", move |ctx: NativeCallContext, o: Map| {
        const F: &str = "excite::burst";
        let o = Opts::new(F, o, BURST_KEYS)?;
        let spec = BurstSpec {
            random: random_spec(&ctx, &s, &o, "duration")?,
            on: required(&o, "on", "s")?,
            off: required(&o, "off", "s")?,
        };
        err(F, burst(&spec))
    });
    api.doc(
        "function",
        "excite::pulse(#{fs, duration, start, width, amplitude, count, period, shape}) -> Signals",
        "A train of impulsive pulses on one channel, zero elsewhere — the short desired \
         responses of impact tests (sec. 8.2, 9.2): `count` (default 1) pulses of `width` s and \
         peak `amplitude` (default 1), the first at `start` s (default 0), `period` s apart \
         (default the width); `shape` \"haversine\" (default, smooth), \"half_sine\" or \
         \"triangle\".",
        r#"let p = excite::pulse(#{fs: 256, duration: 8, start: 1, width: 0.05, amplitude: 10});
assert(p.len == 2048 && (p.max()[0] - 10.0).abs() < 0.5 && p.slice(2, 8).max_abs()[0] == 0.0);
let train = excite::pulse(#{fs: 256, duration: 8, start: 1, width: 0.05, count: 20, period: 0.25, shape: "half_sine"});
assert(train.slice(5.7, 5.85).max()[0] > 0.9 && train.slice(5.85, 8).max_abs()[0] == 0.0);"#,
    );
    api.module_fn("excite", "pulse", |o: Map| {
        const F: &str = "excite::pulse";
        let o = Opts::new(
            F,
            o,
            &[
                "fs",
                "duration",
                "start",
                "width",
                "amplitude",
                "count",
                "period",
                "shape",
            ],
        )?;
        let width = required(&o, "width", "s")?;
        let spec = PulseSpec {
            fs: required(&o, "fs", "Hz")?,
            duration: required(&o, "duration", "s")?,
            start: o.f64_in("start", 0.0, f64::MAX)?.unwrap_or(0.0),
            width,
            amplitude: o.f64_in("amplitude", f64::MIN, f64::MAX)?.unwrap_or(1.0),
            count: o.int_in("count", 1, 1_000_000)?.unwrap_or(1) as usize,
            period: o.positive("period")?.unwrap_or(width),
            shape: match o
                .string("shape", &["haversine", "half_sine", "triangle"])?
                .as_deref()
            {
                Some("half_sine") => PulseShape::HalfSine,
                Some("triangle") => PulseShape::Triangle,
                _ => PulseShape::Haversine,
            },
        };
        err(F, pulse(&spec))
    });
}

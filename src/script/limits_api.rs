//! Script API of a rig's safety limits and channels: `rig.with_limits(#{drive, response,
//! policy})`, `rig.within_limits(drive)`, `rig.limits`, `rig.input_names` / `rig.output_names`
//! and their units.

use super::api::Api;
use super::fail;
use super::lab_api::RigHandle;
use super::options::{as_f64, type_of, Opts};
use super::signals_api::err;
use super::RhaiResultOf;
use crate::rig::limits::{as_played, guarded, Limits, Policy, RigLimits};
use crate::rig::Channels;
use crate::signal::Signals;
use rhai::{Array, Dynamic, Map};

/// One limit for every channel (a number), one per channel in order (an array), or by channel
/// name (a map; channels left out have no limit).
fn per_channel(
    v: &Dynamic,
    ch: &Channels,
    what: &str,
    key: &str,
) -> RhaiResultOf<Option<Vec<f64>>> {
    let func = "rig.with_limits";
    if let Some(x) = as_f64(v) {
        return Ok(Some(vec![x]));
    }
    if let Some(a) = v.read_lock::<Array>() {
        if a.len() != ch.len() {
            return fail(format!(
                "{func}: {what}.{key} has {} values for the rig's {} {what} channels ({}); give \
                 one value for all, one per channel, or a map by name",
                a.len(),
                ch.len(),
                ch.names.join(", ")
            ));
        }
        let mut out = Vec::with_capacity(a.len());
        for (i, x) in a.iter().enumerate() {
            match as_f64(x) {
                Some(f) => out.push(f),
                None => {
                    return fail(format!(
                        "{func}: {what}.{key}[{i}] must be a number, not {}",
                        type_of(x)
                    ))
                }
            }
        }
        return Ok(Some(out));
    }
    if let Some(m) = v.read_lock::<Map>() {
        let mut out = vec![f64::INFINITY; ch.len()];
        for (name, x) in m.iter() {
            let Some(c) = ch.names.iter().position(|n| n == name.as_str()) else {
                return fail(format!(
                    "{func}: {what}.{key} names `{name}`, which is not a {what} channel of the \
                     rig; its {what} channels are {}",
                    ch.names.join(", ")
                ));
            };
            match as_f64(x) {
                Some(f) => out[c] = f,
                None => {
                    return fail(format!(
                        "{func}: {what}.{key}.{name} must be a number, not {}",
                        type_of(x)
                    ))
                }
            }
        }
        return Ok(Some(out));
    }
    fail(format!(
        "{func}: {what}.{key} must be a number, an array of numbers (one per channel) or a map \
         by channel name, not {}",
        type_of(v)
    ))
}

fn channel_limits(
    v: Option<&Dynamic>,
    ch: &Channels,
    what: &'static str,
    keys: &[&str],
) -> RhaiResultOf<Limits> {
    let Some(v) = v else {
        return Ok(Limits::default());
    };
    let Some(map) = v.read_lock::<Map>().map(|m| m.clone()) else {
        return fail(format!(
            "rig.with_limits: `{what}` must be a map #{{{}}}, not {}",
            keys.join(", "),
            type_of(v)
        ));
    };
    let o = Opts::new(
        if what == "drive" {
            "rig.with_limits: drive"
        } else {
            "rig.with_limits: response"
        },
        map,
        keys,
    )?;
    let get = |k: &str| -> RhaiResultOf<Option<Vec<f64>>> {
        match o.get(k) {
            None => Ok(None),
            Some(v) => per_channel(v, ch, what, k),
        }
    };
    Ok(Limits {
        peak: get("peak")?,
        rms: get("rms")?,
        rate: get("rate")?,
        policy: Policy::Abort,
    })
}

fn with_limits(r: &RigHandle, o: Map) -> RhaiResultOf<RigHandle> {
    let o = Opts::new("rig.with_limits", o, &["drive", "response", "policy"])?;
    let (inputs, outputs) = {
        let rig = r.0.borrow();
        (rig.input_channels(), rig.output_channels())
    };
    let mut drive = channel_limits(o.get("drive"), &inputs, "drive", &["peak", "rms", "rate"])?;
    drive.policy = match o.string("policy", &["abort", "clip"])?.as_deref() {
        Some("clip") => Policy::Clip,
        _ => Policy::Abort,
    };
    let response = channel_limits(o.get("response"), &outputs, "response", &["peak", "rms"])?;
    let limits = RigLimits { drive, response };
    if limits.is_empty() {
        return fail(
            "rig.with_limits: no limit given; set #{drive: #{peak, rms, rate}, response: #{peak, \
             rms}}",
        );
    }
    err("rig.with_limits", guarded(&r.0, limits)).map(RigHandle)
}

fn strings(v: Vec<String>) -> Array {
    v.into_iter().map(Dynamic::from).collect()
}

pub fn register(api: &mut Api) {
    api.doc(
        "method",
        "rig.with_limits(#{drive: #{peak, rms, rate}, response: #{peak, rms}, policy}) -> Rig",
        "The same rig behind safety limits that every play is checked against — excitation, \
         zero drive, iteration, anything a script plays. Each limit is one value for all \
         channels, an array with one per channel, or a map by channel name (channels left out \
         have no limit); `rate` is in units per second. `policy` \"abort\" (default): a drive \
         beyond a limit is never played (iterate stops and returns its history; a bare \
         rig.play is a script error naming the channel, sample and limit); \"clip\": it is \
         slew-rate limited, clamped and scaled to the limits, played, and what changed is \
         reported. A response beyond its limits always stops. Like every with_ method it returns \
         a new rig and leaves the one it was called on as it was, so two campaigns in one \
         script can play one physical rig under different limits (plays and exchange files \
         count on, as on one rig); play the rig returned. Give all limits in one call: a rig \
         with limits refuses more.",
        r#"let r = rig::linear(ss([[0.5]], [[1.0]], [[1.0]], [[0.0]], 100)).with_limits(#{drive: #{peak: 2.0, rate: 500}, response: #{peak: 10}});
let ok = r.play(signals(100, [[0.0, 1.0, 1.5]]));
let e = "";
try { r.play(signals(100, [[0.0, 1.0, 2.5]])); } catch (x) { e = x; }
assert(e.contains("peak limit of 2") && e.contains("not played"));
let c = rig::linear(ss([[0.5]], [[1.0]], [[1.0]], [[0.0]], 100)).with_limits(#{drive: #{peak: 2.0}, policy: "clip"});
assert(c.within_limits(signals(100, [[0.0, 3.0]])).max_abs()[0] == 2.0);
// a new rig: the one it was made from keeps no limits, and another set gives another rig
let plain = rig::linear(ss([[0.5]], [[1.0]], [[1.0]], [[0.0]], 100));
let tight = plain.with_limits(#{drive: #{peak: 1.0}});
let loose = plain.with_limits(#{drive: #{peak: 5.0}});
let e2 = "";
try { tight.play(signals(100, [[0.0, 1.5]])); } catch (x) { e2 = x; }
assert(e2.contains("peak limit of 1"));
assert(loose.play(signals(100, [[0.0, 1.5]])).len == 2 && plain.limits.len() == 0);"#,
    )
    .global("with_limits", |r: &mut RigHandle, o: Map| with_limits(r, o));

    api.doc(
        "method",
        "rig.within_limits(drive: Signals) -> Signals",
        "The drive exactly as the rig would play it: named after its actuators (with their \
         units where the drive has none) and, under the \"clip\" policy, brought within the \
         drive limits; under \"abort\" a drive beyond a limit is an error. Play this, and keep \
         it as the drive that was played (identification needs the drive that reached the \
         actuators).",
        r#"let r = rig::suspension3().with_limits(#{drive: #{peak: 1.0}, policy: "clip"});
let u = r.within_limits(excite::random(#{channels: 3, fs: 64, duration: 4, rms: 1, seed: 2}));
assert(u.max_abs()[0] <= 1.0 && u.names[0] == r.input_names[0] && u.units[0] == "mm");"#,
    )
    .global(
        "within_limits",
        |r: &mut RigHandle, d: Signals| -> RhaiResultOf<Signals> {
            let rig = r.0.borrow();
            err("rig.within_limits", as_played(&**rig, &d)).map(|(d, _)| d)
        },
    );

    api.doc(
        "property",
        "rig.limits -> [string]",
        "The rig's limits, one line per limited channel and the policy (empty without limits).",
        r#"let r = rig::suspension3().with_limits(#{drive: #{peak: #{wishbone_left: 4.0}}});
assert(r.limits[0] == "drive `wishbone_left`: peak ±4 mm");"#,
    )
    .getter("limits", |r: &mut RigHandle| -> Array {
        let rig = r.0.borrow();
        match rig.limits() {
            Some(l) => strings(l.describe(&rig.input_channels(), &rig.output_channels())),
            None => Array::new(),
        }
    });

    api.doc(
        "property",
        "rig.input_names -> [string]",
        "The drive channels' (actuators') names; drives made for the rig carry them.",
        r#"assert(rig::suspension3().input_names.len() == 3);"#,
    )
    .getter("input_names", |r: &mut RigHandle| {
        strings(r.0.borrow().input_channels().names)
    });
    api.doc(
        "property",
        "rig.input_units -> [string]",
        "The drive channels' units (\"\" where the rig does not know them).",
        r#"assert(rig::suspension3().input_units == ["mm", "mm", "mm"]);"#,
    )
    .getter("input_units", |r: &mut RigHandle| {
        strings(r.0.borrow().input_channels().units)
    });
    api.doc(
        "property",
        "rig.output_names -> [string]",
        "The response channels' (transducers') names.",
        r#"assert(rig::suspension3().output_names[2] == "gearbox_load");"#,
    )
    .getter("output_names", |r: &mut RigHandle| {
        strings(r.0.borrow().output_channels().names)
    });
    api.doc(
        "property",
        "rig.output_units -> [string]",
        "The response channels' units (\"\" where the rig does not know them).",
        r#"assert(rig::suspension3().output_units[2] == "kN");"#,
    )
    .getter("output_units", |r: &mut RigHandle| {
        strings(r.0.borrow().output_channels().units)
    });
}

/// Plays `drive` on `r` from a script: named after the rig's actuators, checked by its limits;
/// what the limits changed goes to `log`.
pub(super) fn play(r: &RigHandle, drive: &Signals, log: &dyn Fn(&str)) -> RhaiResultOf<Signals> {
    let mut rig = r.0.borrow_mut();
    let out = if rig.limits().is_some() {
        rig.play(drive)
    } else {
        let (d, _) = err("rig.play", as_played(&**rig, drive))?;
        rig.play(&d)
    };
    for e in rig.take_events() {
        log(&format!("rig.play: {e}"));
    }
    err("rig.play", out)
}

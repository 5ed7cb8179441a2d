//! Script API of road-data editing: `edit::despike`, `edit::dropouts`, `edit::zero`,
//! `edit::remove_drift`, `edit::fatigue_sensitive` and the `EditPlan` it returns. Every step is
//! recorded in run.json (`edits`).

use super::api::Api;
use super::metrics_api::{exponents, per_b};
use super::options::Opts;
use super::session::Session;
use super::signals_api::err;
use super::{call_site, RhaiResultOf};
use crate::edit::{self, FatigueOptions, Plan, SpikeOptions, Stretch};
use crate::signal::Signals;
use rhai::{Array, Dynamic, Map, NativeCallContext};
use std::rc::Rc;
use std::sync::Arc;

/// The plan of a fatigue-sensitive edit, shared (O(1) clone).
#[derive(Clone)]
pub struct PlanHandle(pub Arc<Plan>);

/// The most stretches listed in a result's `events` (all are counted in `repaired`).
const MAX_EVENTS: usize = 1000;

/// `#{signals, repaired, events}` of a repair: per channel the stretches repaired, and the first
/// `MAX_EVENTS` of them with channel name, time and length.
fn repair_result(fixed: Signals, found: &[Stretch]) -> Map {
    let mut per = vec![0i64; fixed.channels()];
    for s in found {
        per[s.channel] += 1;
    }
    let events: Array = found
        .iter()
        .take(MAX_EVENTS)
        .map(|s| {
            let mut m = Map::new();
            m.insert("channel".into(), fixed.names()[s.channel].clone().into());
            m.insert("time".into(), Dynamic::from(s.start as f64 / fixed.fs()));
            m.insert("samples".into(), Dynamic::from(s.samples as i64));
            Dynamic::from_map(m)
        })
        .collect();
    let mut m = Map::new();
    m.insert(
        "repaired".into(),
        Dynamic::from_array(per.into_iter().map(Dynamic::from).collect()),
    );
    m.insert("events".into(), Dynamic::from_array(events));
    m.insert("signals".into(), Dynamic::from(fixed));
    m
}

/// "3 stretches (ch1 2, ch2 1)" for run.json.
fn summary(what: &str, sig: &Signals, found: &[Stretch]) -> String {
    let mut per = vec![0usize; sig.channels()];
    for s in found {
        per[s.channel] += 1;
    }
    let by: Vec<String> = per
        .iter()
        .enumerate()
        .filter(|(_, n)| **n > 0)
        .map(|(c, n)| format!("{} {n}", sig.names()[c]))
        .collect();
    let samples: usize = found.iter().map(|s| s.samples).sum();
    format!(
        "{} repaired ({} samples){}",
        crate::human::count(found.len(), what, &format!("{what}s")),
        samples,
        if by.is_empty() {
            String::new()
        } else {
            format!(": {}", by.join(", "))
        }
    )
}

fn despike(ctx: &NativeCallContext, s: &Session, sig: &Signals, o: Map) -> RhaiResultOf<Map> {
    const F: &str = "edit::despike";
    let o = Opts::new(F, o, &["threshold", "width"])?;
    let d = SpikeOptions::default();
    let opts = SpikeOptions {
        threshold: o.f64_in("threshold", 2.0, 1e6)?.unwrap_or(d.threshold),
        width: o.int_in("width", 1, 1000)?.map_or(d.width, |v| v as usize),
    };
    let (fixed, found) = err(F, edit::despike(sig, &opts))?;
    s.record_edit(
        F,
        format!(
            "{} (threshold {} σ, width ≤ {} samples)",
            summary("spike", sig, &found),
            opts.threshold,
            opts.width
        ),
        call_site(ctx, &s.script_name),
    );
    Ok(repair_result(fixed, &found))
}

fn dropouts(ctx: &NativeCallContext, s: &Session, sig: &Signals, o: Map) -> RhaiResultOf<Map> {
    const F: &str = "edit::dropouts";
    let o = Opts::new(F, o, &["min_samples"])?;
    let min = o.int_in("min_samples", 2, i64::MAX)?.unwrap_or(16) as usize;
    let (fixed, found) = err(F, edit::fill_dropouts(sig, min))?;
    s.record_edit(
        F,
        format!(
            "{} (≥ {min} identical samples)",
            summary("drop-out", sig, &found)
        ),
        call_site(ctx, &s.script_name),
    );
    Ok(repair_result(fixed, &found))
}

fn fatigue(ctx: &NativeCallContext, s: &Session, sig: &Signals, o: Map) -> RhaiResultOf<Map> {
    const F: &str = "edit::fatigue_sensitive";
    let o = Opts::new(F, o, &["keep", "b", "window", "taper", "peaks"])?;
    let d = FatigueOptions::default();
    let (b, many) = exponents(&o)?;
    let window = o.positive("window")?.unwrap_or(d.window);
    let opts = FatigueOptions {
        keep: o.f64_in("keep", 1e-6, 1.0)?.unwrap_or(d.keep),
        b,
        window,
        taper: o.positive("taper")?.unwrap_or(window / 10.0),
        peaks: o.bool("peaks")?.unwrap_or(d.peaks),
    };
    let e = err(F, edit::fatigue_sensitive(sig, &opts))?;
    let least: Vec<f64> = e
        .kept
        .iter()
        .map(|v| v.iter().copied().fold(f64::INFINITY, f64::min))
        .collect();
    s.record_edit(
        F,
        format!(
            "kept {} of {} s ({:.1} % of the time) in {}; least damage kept {} (keep {}, b \
             {:?}, window {} s)",
            crate::human::sig3(e.plan.output_len() as f64 / sig.fs()),
            crate::human::sig3(sig.duration()),
            100.0 * e.plan.time_ratio(),
            crate::human::count(e.plan.segments.len(), "stretch", "stretches"),
            crate::human::sig3(least.iter().copied().fold(f64::INFINITY, f64::min)),
            opts.keep,
            opts.b,
            opts.window
        ),
        call_site(ctx, &s.script_name),
    );
    let mut m = Map::new();
    m.insert("kept".into(), Dynamic::from_array(per_b(e.kept, many)));
    m.insert("time_ratio".into(), Dynamic::from(e.plan.time_ratio()));
    m.insert("plan".into(), Dynamic::from(PlanHandle(Arc::new(e.plan))));
    m.insert("signals".into(), Dynamic::from(e.signals));
    Ok(m)
}

pub fn register(api: &mut Api, session: &Rc<Session>) {
    api.engine()
        .register_type_with_name::<PlanHandle>("EditPlan")
        .register_fn("to_string", |p: &mut PlanHandle| {
            format!(
                "EditPlan({} s kept of {} s, {}, {:.1} % of the time)",
                crate::human::sig3(p.0.output_len() as f64 / p.0.fs),
                crate::human::sig3(p.0.len as f64 / p.0.fs),
                crate::human::count(p.0.segments.len(), "stretch", "stretches"),
                100.0 * p.0.time_ratio()
            )
        });

    api.doc(
        "function",
        "edit::despike(sig: Signals [, #{threshold, width}]) -> #{signals, repaired, events}",
        "Finds and repairs spikes: a run of at most `width` samples (default 3) that jumps by more \
         than `threshold` (default 8) robust standard deviations of the channel's \
         sample-to-sample differences (1.4826 × their median absolute deviation) and straight \
         back to within half the jump; a step that stays is left alone. Each spike becomes a \
         straight line between its neighbours. `repaired`: spikes per channel; `events`: the \
         first 1000 as #{channel, time, samples}. Recorded in run.json.",
        r#"let x = excite::random(#{fs: 200, duration: 10, band: [1, 20], seed: 1});
let bad = x.to_array();
bad[0][700] += 40.0;
let r = edit::despike(signals(200, bad));
assert(r.repaired == [1] && r.events[0].time == 3.5 && r.events[0].samples == 1);
assert((r.signals.max_abs()[0] - x.max_abs()[0]).abs() < 0.5);"#,
    );
    let s = session.clone();
    api.module_fn(
        "edit",
        "despike",
        move |ctx: NativeCallContext, sig: Signals| despike(&ctx, &s, &sig, Map::new()),
    );
    let s = session.clone();
    api.module_fn(
        "edit",
        "despike",
        move |ctx: NativeCallContext, sig: Signals, o: Map| despike(&ctx, &s, &sig, o),
    );

    api.doc(
        "function",
        "edit::dropouts(sig: Signals [, #{min_samples}]) -> #{signals, repaired, events}",
        "Finds and repairs drop-outs: at least `min_samples` (default 16) identical samples in a \
         row inside the record (runs touching its start or end are padding, left alone), each \
         bridged by a straight line between the samples either side. Results as \
         `edit::despike`; recorded in run.json.",
        r#"let x = excite::random(#{fs: 100, duration: 10, band: [1, 10], seed: 2}).to_array();
for i in 300..340 { x[0][i] = 0.0; }
let r = edit::dropouts(signals(100, x));
assert(r.repaired == [1] && r.events[0].time == 3.0 && r.events[0].samples == 40);"#,
    );
    let s = session.clone();
    api.module_fn(
        "edit",
        "dropouts",
        move |ctx: NativeCallContext, sig: Signals| dropouts(&ctx, &s, &sig, Map::new()),
    );
    let s = session.clone();
    api.module_fn(
        "edit",
        "dropouts",
        move |ctx: NativeCallContext, sig: Signals, o: Map| dropouts(&ctx, &s, &sig, o),
    );

    api.doc(
        "function",
        "edit::zero(sig: Signals, t0, t1) -> Signals",
        "Each channel less its mean over t0 ≤ t < t1 s: the zero of a record taken from a quiet \
         stretch (the vehicle at rest before the event). Recorded in run.json.",
        r#"let s = signals(10, [[2, 2, 2, 2, 5, 7]]);
assert(edit::zero(s, 0, 0.4).to_array() == [[0.0, 0.0, 0.0, 0.0, 3.0, 5.0]]);"#,
    );
    let s = session.clone();
    api.module_fn(
        "edit",
        "zero",
        move |ctx: NativeCallContext, sig: Signals, t0: Dynamic, t1: Dynamic| {
            const F: &str = "edit::zero";
            let t0 = super::signals_api::num(&t0, F, "t0")?;
            let t1 = super::signals_api::num(&t1, F, "t1")?;
            let (i0, i1) = ((t0 * sig.fs()).round(), (t1 * sig.fs()).round());
            if !(t0.is_finite() && t1.is_finite() && i0 >= 0.0 && i1 > i0) {
                return super::fail(format!(
                    "{F}: {t0} … {t1} s is no stretch of the record (0 … {} s)",
                    crate::human::sig3(sig.duration())
                ));
            }
            let out = err(
                F,
                edit::zero(&sig, i0 as usize, (i1 as usize).min(sig.len())),
            )?;
            s.record_edit(
                F,
                format!("each channel less its mean over {t0} … {t1} s"),
                call_site(&ctx, &s.script_name),
            );
            Ok(out)
        },
    );

    api.doc(
        "function",
        "edit::remove_drift(sig: Signals [, #{order}]) -> Signals",
        "Each channel less its least-squares polynomial in time of `order` (default 1: a linear \
         drift; 0 the mean; at most 5), fitted in the Legendre basis (well conditioned at any \
         length). Faster drift is a high-pass filter's work (`sig.highpass(fc)`). Recorded in \
         run.json.",
        r#"let s = signals(10, [[1, 2, 3, 4, 5, 6]]);
let r = edit::remove_drift(s).to_array()[0];
for v in r { assert(v.abs() < 1e-12); }"#,
    );
    let drift = |ctx: &NativeCallContext, s: &Session, sig: Signals, o: Map| {
        const F: &str = "edit::remove_drift";
        let o = Opts::new(F, o, &["order"])?;
        let order = o
            .int_in("order", 0, edit::MAX_DRIFT_ORDER as i64)?
            .unwrap_or(1) as usize;
        let out = err(F, edit::remove_drift(&sig, order))?;
        s.record_edit(
            F,
            format!("each channel less its least-squares polynomial of order {order}"),
            call_site(ctx, &s.script_name),
        );
        Ok::<Signals, Box<rhai::EvalAltResult>>(out)
    };
    let s = session.clone();
    api.module_fn(
        "edit",
        "remove_drift",
        move |ctx: NativeCallContext, sig: Signals| drift(&ctx, &s, sig, Map::new()),
    );
    let s = session.clone();
    api.module_fn(
        "edit",
        "remove_drift",
        move |ctx: NativeCallContext, sig: Signals, o: Map| drift(&ctx, &s, sig, o),
    );

    api.doc(
        "function",
        "edit::fatigue_sensitive(sig: Signals [, #{keep, b, window, taper, peaks}]) -> #{signals, kept, time_ratio, plan}",
        "Fatigue-sensitive editing: removes the stretches that carry little fatigue damage on \
         every channel together, keeping at least `keep` (default 0.95) of every channel's \
         rainflow pseudo-damage for every Basquin exponent `b` (default 5; an array for several) \
         and (with `peaks`, default true) every channel's largest peak and deepest valley. The \
         record is cut into windows of `window` s (default 0.5); each cycle's damage is shared \
         between the windows of its turning points; windows are kept by their largest share of \
         any channel's damage, and the edited record is counted again until every channel holds \
         `keep`. The pieces are joined by raised-cosine cross-fades of removed material of at \
         least `taper` s (default window / 10), longer where a channel would otherwise step \
         more than its own largest step. `kept`: per channel the damage kept (one per exponent \
         when `b` is an array); `time_ratio`: edited over original length; `plan.apply(other)` \
         cuts any record of the same time base alike (the drives of an iterated event). \
         Recorded in run.json.",
        r#"// quiet stretches between bursts: most of the time carries almost no damage
let fs = 100;
let x = excite::random(#{fs: fs, duration: 60, band: [1, 10], seed: 3}).to_array();
for i in 0..6000 { if (i / 1000) % 2 == 0 { x[0][i] *= 0.02; } }
let road = signals(fs, x);
let e = edit::fatigue_sensitive(road, #{keep: 0.95, b: [3, 5]});
assert(e.kept[0][0] >= 0.95 && e.kept[0][1] >= 0.95);
assert(e.time_ratio < 0.7 && e.signals.max()[0] == road.max()[0]);
assert(e.plan.apply(road).len == e.signals.len);"#,
    );
    let s = session.clone();
    api.module_fn(
        "edit",
        "fatigue_sensitive",
        move |ctx: NativeCallContext, sig: Signals| fatigue(&ctx, &s, &sig, Map::new()),
    );
    let s = session.clone();
    api.module_fn(
        "edit",
        "fatigue_sensitive",
        move |ctx: NativeCallContext, sig: Signals, o: Map| fatigue(&ctx, &s, &sig, o),
    );

    api.doc(
        "method",
        "plan.apply(sig: Signals) -> Signals",
        "The cut of a fatigue-sensitive edit applied to another record of the same sampling \
         frequency and length, every channel alike: the same stretches kept, the same \
         cross-fades — the drives of an event edited in step with its responses.",
        r#"let y = excite::random(#{channels: 2, fs: 50, duration: 40, band: [1, 8], seed: 4});
let e = edit::fatigue_sensitive(y, #{keep: 0.9});
let u = y * 0.5;
assert(e.plan.apply(u).to_array() == (e.signals * 0.5).to_array());"#,
    )
    .global("apply", |p: &mut PlanHandle, sig: Signals| {
        err("plan.apply", p.0.apply(&sig))
    });
    api.doc(
        "method",
        "plan.plot(original: Signals, path: string [, #{title}]) -> string",
        "Draws the record a plan was made from, one panel per channel, with the stretches the \
         edit removed shaded grey — where the quiet time went, for the engineer to judge. \
         Returns the PNG's full path.",
        r#"let y = excite::random(#{fs: 50, duration: 40, band: [1, 8], seed: 6});
let e = edit::fatigue_sensitive(y, #{keep: 0.9});
e.plan.plot(y, "edit.png");"#,
    );
    let s = session.clone();
    let draw = move |p: &mut PlanHandle, sig: Signals, path: &str, o: Map| {
        const F: &str = "plan.plot";
        let o = Opts::new(F, o, &["title"])?;
        if sig.len() != p.0.len || sig.fs() != p.0.fs {
            return super::fail(format!(
                "{F}: the plan was made for {} samples at {} Hz, but the record has {} samples \
                 at {} Hz; give the record it was made from",
                p.0.len,
                p.0.fs,
                sig.len(),
                sig.fs()
            ));
        }
        let fs = p.0.fs;
        let mut removed = Vec::new();
        let mut at = 0usize;
        for &(a, b) in &p.0.segments {
            if a > at {
                removed.push((at as f64 / fs, a as f64 / fs));
            }
            at = b;
        }
        if at < p.0.len {
            removed.push((at as f64 / fs, p.0.len as f64 / fs));
        }
        let title = o.string("title", &[])?.unwrap_or_else(|| {
            format!(
                "Fatigue-sensitive edit: {} s kept of {} s ({:.1} %), the removed stretches grey",
                crate::human::sig3(p.0.output_len() as f64 / fs),
                crate::human::sig3(p.0.len as f64 / fs),
                100.0 * p.0.time_ratio()
            )
        });
        let real = super::lab_api::png_path(&s, path, F)?;
        let layout = crate::report::TimeLayout {
            shaded: &removed,
            ..Default::default()
        };
        let series = [crate::report::Series {
            label: "original",
            signals: &sig,
        }];
        err(
            F,
            crate::report::time_history_with(&series, &title, &real, &layout),
        )?;
        Ok(super::lab_api::record_png(&s, path, &real))
    };
    let d2 = draw.clone();
    api.global(
        "plot",
        move |p: &mut PlanHandle, sig: Signals, path: &str| d2(p, sig, path, Map::new()),
    )
    .global(
        "plot",
        move |p: &mut PlanHandle, sig: Signals, path: &str, o: Map| draw(p, sig, path, o),
    );
    api.doc(
        "property",
        "plan.segments / plan.time_ratio / plan.tapers",
        "The stretches kept as [[t0, t1], ...] s of the original record, edited over original \
         length, and each join's cross-fade in s.",
        r#"let y = excite::random(#{fs: 50, duration: 40, band: [1, 8], seed: 5});
let p = edit::fatigue_sensitive(y, #{keep: 0.9}).plan;
assert(p.segments.len() == p.tapers.len() + 1 && p.time_ratio <= 1.0);
assert(p.segments[0][0] >= 0.0 && p.segments[p.segments.len() - 1][1] <= 40.0);"#,
    )
    .getter("segments", |p: &mut PlanHandle| -> Array {
        p.0.segments
            .iter()
            .map(|(a, b)| {
                Dynamic::from_array(vec![
                    Dynamic::from(*a as f64 / p.0.fs),
                    Dynamic::from(*b as f64 / p.0.fs),
                ])
            })
            .collect()
    })
    .getter("time_ratio", |p: &mut PlanHandle| p.0.time_ratio())
    .getter("tapers", |p: &mut PlanHandle| -> Array {
        p.0.tapers
            .iter()
            .map(|t| Dynamic::from(*t as f64 / p.0.fs))
            .collect()
    });
}

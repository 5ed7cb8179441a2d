//! Script API of the campaign report: `report::write(history, dir, #{..})` (every picture and a
//! report.md), `report::partial` / `report::on_error` (the report of a campaign that stops
//! before its iteration plays) and `report::poles(model, path, #{..})` (one pole–zero map).

use super::api::Api;
use super::fail;
use super::invert_api::{state_space, InverseHandle};
use super::iterate_api::HistoryHandle;
use super::lab_api::{png_path, record_png, Model, RigHandle};
use super::options::Opts;
use super::session::Session;
use super::signals_api::err;
use super::RhaiResultOf;
use crate::report::summary::{write, write_partial, ModelSummary, PartialInput, ReportInput};
use crate::report::{pole_zero, PoleZero};
use crate::signal::Signals;
use rhai::{Array, Map};
use std::rc::Rc;

fn summary(m: &Model, func: &str) -> RhaiResultOf<ModelSummary> {
    let s = state_space(m, func)?;
    Ok(ModelSummary {
        description: m.describe(),
        poles: err(func, s.poles())?,
        zeros: s.zeros().unwrap_or_default(),
    })
}

fn report_write(s: &Session, h: &HistoryHandle, dir: &str, o: Map) -> RhaiResultOf<String> {
    const F: &str = "report::write";
    let o = Opts::new(
        F,
        o,
        &[
            "inverse",
            "model",
            "identification",
            "b",
            "title",
            "damage_band",
            "verdict",
            "rig",
            "limits",
        ],
    )?;
    let inverse = match o.get("inverse") {
        None => None,
        Some(v) => match v.clone().try_cast::<InverseHandle>() {
            Some(i) => Some(i),
            None => return fail(format!("{F}: option `inverse` must be an Inverse")),
        },
    };
    // the model shown: the one given, else the one the inverse was made from (none for an FRF
    // inverse, which uses none)
    let model = match o.get("model") {
        None => match inverse.as_ref().and_then(|i| i.1.as_ref()) {
            Some(m) => Some(summary(m, F)?),
            None => None,
        },
        Some(v) if v.is_unit() => None,
        Some(v) => match v.clone().try_cast::<Model>() {
            Some(m) => Some(summary(&m, F)?),
            None => return fail(format!("{F}: option `model` must be a Model")),
        },
    };
    let rig_limits = match o.get("rig") {
        None => None,
        Some(v) => match v.clone().try_cast::<RigHandle>() {
            Some(r) => r.0.borrow().limits().map(|l| l.drive.clone()),
            None => {
                return fail(format!(
                    "{F}: option `rig` must be the Rig that played the drives (its drive \
                     limits are drawn on the final drive)"
                ))
            }
        },
    };
    // the iteration's own drive limits (iterate's `limits`), the tighter of both where the rig
    // has some too
    let loop_limits = match o.get("limits") {
        None => None,
        v => Some(super::iterate_api::limits(v, F, "limits")?),
    };
    let drive_limits: Vec<_> = rig_limits.into_iter().chain(loop_limits).collect();
    let ident = match o.get("identification") {
        None => None,
        Some(v) => {
            let pair: Option<(Signals, Signals)> = v.read_lock::<Array>().and_then(|a| {
                if a.len() == 2 {
                    Some((
                        a[0].clone().try_cast::<Signals>()?,
                        a[1].clone().try_cast::<Signals>()?,
                    ))
                } else {
                    None
                }
            });
            match pair {
                Some(p) => Some(p),
                None => {
                    return fail(format!(
                        "{F}: option `identification` must be [drives, responses]"
                    ))
                }
            }
        }
    };
    let b = o.positive("b")?.unwrap_or(5.0);
    let damage_band = match o.numbers("damage_band")? {
        None => None,
        Some(v) if v.len() == 2 && v[0] >= 0.0 && v[1] > v[0] => Some((v[0], v[1])),
        Some(_) => {
            return fail(format!(
                "{F}: option `damage_band` must be [lo, hi] with 0 ≤ lo < hi (e.g. [0.5, 2])"
            ))
        }
    };
    let verdict = match o.get("verdict") {
        None => None,
        Some(v) => {
            let parsed = v.read_lock::<Map>().and_then(|m| {
                let passed = m.get("passed")?.as_bool().ok()?;
                let lines = m
                    .get("lines")
                    .map(|l| {
                        l.read_lock::<Array>()
                            .map(|a| a.iter().map(|x| x.to_string()).collect::<Vec<_>>())
                            .unwrap_or_default()
                    })
                    .unwrap_or_default();
                Some((passed, lines))
            });
            match parsed {
                Some(p) => Some(p),
                None => {
                    return fail(format!(
                        "{F}: option `verdict` must be #{{passed: bool, lines: [strings]}} (what \
                         policies::accept returns)"
                    ))
                }
            }
        }
    };
    let title = o
        .string("title", &[])?
        .unwrap_or_else(|| "Campaign report".into());
    let md = match s.resolve_write(&format!("{dir}/report.md")) {
        Ok(p) => p,
        Err(m) => return fail(format!("{F}: {m}")),
    };
    let folder = md.parent().map(|p| p.to_path_buf()).unwrap_or_default();
    let input = ReportInput {
        title: &title,
        history: &h.0,
        inverse: inverse.as_ref().map(|i| &*i.0),
        model,
        identification: ident.as_ref().map(|(u, y)| (u, y)),
        b,
        damage_band,
        verdict,
        drive_limits,
    };
    let w = err(F, write(&input, &folder))?;
    for p in w.pictures.iter().chain([&w.markdown]) {
        let name = p.file_name().and_then(|n| n.to_str()).unwrap_or_default();
        record_png(s, &format!("{dir}/{name}"), p);
    }
    Ok(w.markdown.display().to_string())
}

/// What a campaign has so far, for the report of a campaign that stops early.
#[derive(Clone)]
pub struct PendingReport {
    /// The report folder, as the script gave it.
    dir: String,
    title: String,
    step: String,
    rig: String,
    identification: Option<(Signals, Signals)>,
    model: Option<Model>,
}

const PARTIAL_KEYS: &[&str] = &["title", "step", "rig", "identification", "model"];

/// The options of report::partial and report::on_error.
fn pending_of(dir: &str, o: &Opts, func: &str) -> RhaiResultOf<PendingReport> {
    let rig = match o.get("rig") {
        None => String::new(),
        Some(v) => match v.clone().try_cast::<RigHandle>() {
            Some(r) => r.0.borrow().describe(),
            None => return fail(format!("{func}: option `rig` must be a Rig")),
        },
    };
    let identification = match o.get("identification") {
        None => None,
        Some(v) if v.is_unit() => None,
        Some(v) => {
            let pair = v.read_lock::<Array>().and_then(|a| match a.as_slice() {
                [u, y] if u.is_unit() || y.is_unit() => Some(None),
                [u, y] => Some(Some((
                    u.clone().try_cast::<Signals>()?,
                    y.clone().try_cast::<Signals>()?,
                ))),
                _ => None,
            });
            match pair {
                Some(p) => p,
                None => {
                    return fail(format!(
                        "{func}: option `identification` must be [drives, responses]"
                    ))
                }
            }
        }
    };
    let model = match o.get("model") {
        None => None,
        Some(v) if v.is_unit() => None,
        Some(v) => match v.clone().try_cast::<Model>() {
            Some(m) => Some(m),
            None => return fail(format!("{func}: option `model` must be a Model")),
        },
    };
    Ok(PendingReport {
        dir: dir.to_string(),
        title: o
            .string("title", &[])?
            .unwrap_or_else(|| "Campaign report".into()),
        step: o.string("step", &[])?.unwrap_or_else(|| "a step".into()),
        rig,
        identification,
        model,
    })
}

/// Writes the report of what a campaign had when it stopped (`why`); returns report.md's path.
pub fn write_pending(s: &Session, p: &PendingReport, why: &str) -> Result<String, String> {
    const F: &str = "report::partial";
    let md = s
        .resolve_write(&format!("{}/report.md", p.dir))
        .map_err(|m| format!("{F}: {m}"))?;
    let folder = md.parent().map(|p| p.to_path_buf()).unwrap_or_default();
    let model = match &p.model {
        Some(m) => Some(summary(m, F).map_err(|e| e.to_string())?),
        None => None,
    };
    let input = PartialInput {
        title: &p.title,
        rig: &p.rig,
        step: &p.step,
        why,
        model,
        identification: p.identification.as_ref().map(|(u, y)| (u, y)),
    };
    let w = write_partial(&input, &folder).map_err(|e| format!("{F}: {e}"))?;
    for f in w.pictures.iter().chain([&w.markdown]) {
        let name = f.file_name().and_then(|n| n.to_str()).unwrap_or_default();
        record_png(s, &format!("{}/{name}", p.dir), f);
    }
    Ok(w.markdown.display().to_string())
}

pub fn register(api: &mut Api, session: &Rc<Session>) {
    api.doc(
        "function",
        "report::partial(dir: string, why: string [, #{title, step, rig, identification, model}]) -> string",
        "The report of a campaign that stopped before its iteration played: `dir/report.md` \
         says at which `step` it stopped and `why`, names the `rig`, and shows what there is — \
         the `identification` drives and responses ([u, y]) and the `model`'s poles and zeros. \
         Returns report.md's path. campaign::run writes it when no drive of the iteration was \
         played.",
        r#"let u = excite::random(#{fs: 100, duration: 4, fade: 1, seed: 1});
let m = ss([[0.5]], [[1.0]], [[1.0]], [[0.0]], 100);
let md = report::partial("stopped", "the linear solution is beyond the drive limits",
                         #{title: "Bench", step: "the iteration", identification: [u, m.simulate(u)], model: m});
assert(io::read_text("stopped/report.md").contains("Stopped at the iteration"));"#,
    );
    let s = session.clone();
    api.module_fn(
        "report",
        "partial",
        move |dir: &str, why: &str, o: Map| -> RhaiResultOf<String> {
            let o = Opts::new("report::partial", o, PARTIAL_KEYS)?;
            let p = pending_of(dir, &o, "report::partial")?;
            write_pending(&s, &p, why).or_else(fail)
        },
    );
    api.doc(
        "function",
        "report::on_error(dir: string [, #{title, step, rig, identification, model}])",
        "Arms the report of what a campaign has so far: if the run ends with an error (a failed \
         identification or inversion, a limit, Ctrl-C) before it is disarmed, report::partial \
         is written into `dir` with the error as its reason — the error itself goes on \
         unchanged, with its place. Call it again as the campaign gets further (each call \
         replaces the last); `report::on_error(\"\")` disarms it. campaign::run arms it before \
         the excitation and disarms it once the iteration has played.",
        r#"report::on_error("report", #{title: "Bench", step: "the identification"});
report::on_error("");"#,
    );
    let s = session.clone();
    api.module_fn("report", "on_error", move |dir: &str| -> RhaiResultOf<()> {
        if !dir.is_empty() {
            return fail(
                "report::on_error: give the options too (#{title, step, ..}), or \"\" to disarm",
            );
        }
        s.set_pending_report(None);
        Ok(())
    });
    let s = session.clone();
    api.module_fn(
        "report",
        "on_error",
        move |dir: &str, o: Map| -> RhaiResultOf<()> {
            let o = Opts::new("report::on_error", o, PARTIAL_KEYS)?;
            if dir.is_empty() {
                s.set_pending_report(None);
                return Ok(());
            }
            s.set_pending_report(Some(pending_of(dir, &o, "report::on_error")?));
            Ok(())
        },
    );

    api.doc(
        "function",
        "report::write(history: History, dir: string [, #{inverse, model, identification, b, title, damage_band, verdict, rig, limits}]) -> string",
        "The campaign report in folder `dir` of the run: desired (a light band) and achieved \
         (a line over it) with the error in its own panel under each channel (whole record, and \
         a zoom around the largest error on the record's time axis), convergence (η per channel \
         against iteration, log scale, the target dashed, the best ringed, a step back of the \
         guard drawn from the iteration it returned to), PSD overlay, pole–zero maps with the \
         unit circle of `model` (default: the model `inverse` was made from, inv.source(); () \
         for none) and `inverse`, the model fit (actual vs predicted identification drives, \
         given `inverse` and `identification: [u, y]`), damage-ratio bars with their values \
         (Basquin `b`, default 5; `damage_band` [lo, hi] shaded as the acceptance band, bars \
         outside it in orange), the best drive per actuator with the drive peak limits dashed (those \
         of `rig` and the iteration's `limits` map, the tighter of each), the FRF magnitude and multiple coherence when `inverse` is an FRF inverse, the \
         identification data; and `report.md` with the `verdict` (#{passed, lines}, as \
         policies::accept returns it) and whether the target was met, η per channel per \
         iteration, the best iteration's RMS / peak error, correlation and damage ratio (three \
         significant digits), the drive's peak, RMS and rate against the limits (% used), the \
         model, the inversion and its trace, the events, and a link to every picture. Returns \
         report.md's path.",
        r#"let m = ss([[0.5]], [[1.0]], [[1.0]], [[2.0]], 100);
let u = excite::random(#{fs: 100, duration: 20, fade: 1, seed: 1});
let inv = invert::forward(m);
let r = rig::linear(m).with_limits(#{drive: #{peak: 6.0}});
let h = iterate(r, inv, m.simulate(u), #{max_iter: 1, files: "none"});
let md = report::write(h, "report", #{inverse: inv, model: m, identification: [u, m.simulate(u)],
                                      damage_band: [0.5, 2], verdict: policies_like(h), rig: r});
assert(md.ends_with("report.md"));
fn policies_like(h) { #{passed: h.eta()[h.best][0] < 3.0, lines: ["η below 3 %"]} }"#,
    );
    let s = session.clone();
    api.module_fn("report", "write", move |h: HistoryHandle, dir: &str| {
        report_write(&s, &h, dir, Map::new())
    });
    let s = session.clone();
    api.module_fn(
        "report",
        "write",
        move |h: HistoryHandle, dir: &str, o: Map| report_write(&s, &h, dir, o),
    );

    api.doc(
        "function",
        "report::poles(model: Model, path: string [, #{inverse, title}]) -> string",
        "A pole–zero map of `model` (and of `inverse` beside it) with the unit circle.",
        r#"let m = ss([[0.5, 1.0], [-0.2, 0.0]], [[0.0], [0.36]], [[1.0, 0.0]], [[0.2]], 100);
assert(report::poles(m, "pz.png", #{inverse: invert::reversed(m)}).ends_with("pz.png"));"#,
    );
    let poles = |s: &Session, m: Model, path: &str, o: Map| -> RhaiResultOf<String> {
        const F: &str = "report::poles";
        let o = Opts::new(F, o, &["inverse", "title"])?;
        let ms = summary(&m, F)?;
        let inv = match o.get("inverse") {
            None => None,
            Some(v) => match v.clone().try_cast::<InverseHandle>() {
                Some(i) => Some(i),
                None => return fail(format!("{F}: option `inverse` must be an Inverse")),
            },
        };
        let title = o
            .string("title", &[])?
            .unwrap_or_else(|| "Poles and zeros".into());
        let real = png_path(s, path, F)?;
        let mut maps = vec![PoleZero {
            label: "model",
            poles: &ms.poles,
            zeros: &ms.zeros,
        }];
        if let Some(i) = &inv {
            maps.push(PoleZero {
                label: "inverse",
                poles: i.0.poles(),
                zeros: &[],
            });
        }
        err(F, pole_zero(&maps, &title, &real))?;
        Ok(record_png(s, path, &real))
    };
    let s = session.clone();
    api.module_fn("report", "poles", move |m: Model, path: &str| {
        poles(&s, m, path, Map::new())
    });
    let s = session.clone();
    api.module_fn("report", "poles", move |m: Model, path: &str, o: Map| {
        poles(&s, m, path, o)
    });
}

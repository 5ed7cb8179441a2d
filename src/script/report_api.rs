//! Script API of the campaign report: `report::write(history, dir, #{..})` (every picture and a
//! report.md) and `report::poles(model, path, #{..})` (one pole–zero map).

use super::api::Api;
use super::fail;
use super::invert_api::{state_space, InverseHandle};
use super::iterate_api::HistoryHandle;
use super::lab_api::{png_path, record_png, Model};
use super::options::Opts;
use super::session::Session;
use super::signals_api::err;
use super::RhaiResultOf;
use crate::report::summary::{write, ModelSummary, ReportInput};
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
    let o = Opts::new(F, o, &["inverse", "model", "identification", "b", "title"])?;
    let inverse = match o.get("inverse") {
        None => None,
        Some(v) => match v.clone().try_cast::<InverseHandle>() {
            Some(i) => Some(i),
            None => return fail(format!("{F}: option `inverse` must be an Inverse")),
        },
    };
    let model = match o.get("model") {
        None => None,
        Some(v) => match v.clone().try_cast::<Model>() {
            Some(m) => Some(summary(&m, F)?),
            None => return fail(format!("{F}: option `model` must be a Model")),
        },
    };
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
    };
    let w = err(F, write(&input, &folder))?;
    for p in w.pictures.iter().chain([&w.markdown]) {
        let name = p.file_name().and_then(|n| n.to_str()).unwrap_or_default();
        record_png(s, &format!("{dir}/{name}"), p);
    }
    Ok(w.markdown.display().to_string())
}

pub fn register(api: &mut Api, session: &Rc<Session>) {
    api.doc(
        "function",
        "report::write(history: History, dir: string [, #{inverse, model, identification, b, title}]) -> string",
        "The campaign report in folder `dir` of the run: desired vs achieved with the error \
         trace (whole record and a zoom around the largest error), convergence (η per channel \
         against iteration, log scale), PSD overlay, pole–zero maps with the unit circle of \
         `model` and `inverse`, the model fit (actual vs predicted identification drives, given \
         `inverse` and `identification: [u, y]`), damage-ratio bars (Basquin `b`, default 5), \
         the identification data; and `report.md` with η per channel per iteration, the best \
         iteration's RMS / peak error, correlation and damage ratio, the model, the inversion \
         and its trace, the events, and a link to every picture. Returns report.md's path.",
        r#"let m = ss([[0.5]], [[1.0]], [[1.0]], [[2.0]], 100);
let u = excite::random(#{fs: 100, duration: 20, fade: 1, seed: 1});
let inv = invert::forward(m);
let h = iterate(rig::linear(m), inv, m.simulate(u), #{max_iter: 1, files: "none"});
let md = report::write(h, "report", #{inverse: inv, model: m, identification: [u, m.simulate(u)]});
assert(md.ends_with("report.md"));"#,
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

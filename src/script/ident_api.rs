//! Script API of identification: `ident::arx` and the ARX side of `Model` (`kind`, `fit`, `order`,
//! `polynomials`).

use super::api::Api;
use super::fail;
use super::lab_api::{Model, ModelForm};
use super::options::{as_int, Opts};
use super::signals_api::{err, floats};
use super::RhaiResultOf;
use crate::ident::{arx, ArxOptions, Kind};
use crate::signal::Signals;
use rhai::{Array, Dynamic, Map};

const ARX_KEYS: &[&str] = &[
    "order",
    "kind",
    "method",
    "delays",
    "cross_zero_lag",
    "ridge",
];

fn arx_options(o: &Opts) -> RhaiResultOf<ArxOptions> {
    const F: &str = "ident::arx";
    let order = match o.get("order") {
        None => {
            return fail(format!(
                "{F}: option `order` (na, one or one per output) is required"
            ))
        }
        Some(v) if v.is_array() => {
            let arr = v.clone().into_array().unwrap_or_default();
            let mut out = Vec::with_capacity(arr.len());
            for (i, x) in arr.iter().enumerate() {
                match as_int(x) {
                    Some(n) if (0..=200).contains(&n) => out.push(n as usize),
                    _ => {
                        return fail(format!(
                            "{F}: option `order`[{i}] must be an integer in 0..=200"
                        ))
                    }
                }
            }
            out
        }
        Some(_) => vec![o.int_in("order", 0, 200)?.unwrap_or(0) as usize],
    };
    let kind = match o
        .string("kind", &["normal", "forward_inverse", "reversed_inverse"])?
        .as_deref()
    {
        Some("forward_inverse") => Kind::ForwardInverse,
        Some("normal") => Kind::Normal,
        _ => Kind::ReversedInverse,
    };
    // least squares is the estimator available in this release
    o.string("method", &["ls"])?;
    Ok(ArxOptions {
        order,
        kind,
        cross_zero_lag: o.bool("cross_zero_lag")?.unwrap_or(false),
        delay: o.int_in("delays", 0, 1000)?.unwrap_or(0) as usize,
        ridge: o.f64_in("ridge", 0.0, 1.0)?.unwrap_or(0.0),
    })
}

fn arx_of(m: &Model, what: &str) -> RhaiResultOf<crate::ident::ArxModel> {
    match &*m.0 {
        ModelForm::Arx(a) => Ok(a.clone()),
        ModelForm::StateSpace(_) => fail(format!(
            "{what}: this is a state-space model; polynomials and fits belong to models from ident::arx"
        )),
    }
}

pub fn register(api: &mut Api) {
    api.doc(
        "function",
        "ident::arx(u: Signals, y: Signals, #{order, kind, method, delays, cross_zero_lag, ridge}) -> Model",
        "Identifies a multiple-input single-output ARX model per channel (thesis eq. 4.3–4.4) in \
         the \"full order\" structure (eq. 6.2–6.5: nb = na + 1, no input delay, cross-output c \
         terms from lag 1, or lag 0 with `cross_zero_lag`). `order`: na, one for all or one per \
         output. `kind`: \"reversed_inverse\" (default: drives from time-reversed responses, sec. \
         5.7.2), \"forward_inverse\" (drives from responses advanced by `delays`, sec. 5.7.1) or \
         \"normal\" (responses from drives, `delays` the input delay). Inverse kinds take every \
         response channel, also more than there are drives. `method`: \"ls\" (least squares from \
         normal equations built without a regressor matrix). A rank-deficient problem is an error \
         naming the collinear channels; `ridge` (e.g. 1e-8) regularises it instead.",
        r#"let u = excite::random(#{fs: 100, duration: 60, band: [0, 50], fade: 1, seed: 1});
let y = c2d([[0, 1], [-400, -4]], [[0], [400]], [[1, 0]], [[0]], 100).simulate(u);
let m = ident::arx(u, y, #{order: 2, kind: "normal"});
assert(m.kind == "normal" && m.fit[0] < 1e-6);
let ri = ident::arx(u, y, #{order: 2});
print(`reversed inverse fit η = ${ri.fit[0]} %`);"#,
    )
    .module_fn("ident", "arx", |u: Signals, y: Signals, o: Map| {
        let o = Opts::new("ident::arx", o, ARX_KEYS)?;
        let opts = arx_options(&o)?;
        err("ident::arx", arx(&u, &y, &opts)).map(Model::arx)
    });

    api.doc(
        "property",
        "model.kind -> string",
        "\"normal\", \"forward_inverse\" or \"reversed_inverse\" (a state-space model from ss/c2d \
         is \"normal\").",
        r#"assert(ss([[0]], [[1]], [[1]], [[0]], 1).kind == "normal");"#,
    )
    .getter("kind", |m: &mut Model| -> String {
        match &*m.0 {
            ModelForm::StateSpace(_) => "normal".into(),
            ModelForm::Arx(a) => a.kind.name().into(),
        }
    });
    api.doc(
        "property",
        "model.fit -> [float]",
        "Simulation fit η per output channel on the estimation data, in % (eq. 6.7 for normal, \
         6.9 for inverse models), computed on first use; a model whose simulation diverges (an \
         unstable inverse) has the largest float, 1.8e308, since Rhai does not compare \
         infinities.",
        r#"let u = excite::random(#{fs: 100, duration: 20, fade: 1, seed: 2});
let y = ss([[0.5]], [[1.0]], [[1.0]], [[0.0]], 100).simulate(u);
let m = ident::arx(u, y, #{order: 1, kind: "normal"});
assert(m.fit[0] < 1e-9);"#,
    )
    .getter("fit", |m: &mut Model| -> RhaiResultOf<Array> {
        let fit = arx_of(m, "model.fit")?.fit();
        Ok(floats(
            fit.into_iter()
                .map(|f| if f.is_finite() { f } else { f64::MAX })
                .collect(),
        ))
    });
    api.doc(
        "property",
        "model.order -> [int]",
        "The AR order na of every output channel.",
        r#"let u = excite::random(#{channels: 2, fs: 100, duration: 20, seed: 3});
assert(ident::arx(u, u.reversed(), #{order: [2, 3], kind: "normal"}).order == [2, 3]);"#,
    )
    .getter("order", |m: &mut Model| -> RhaiResultOf<Array> {
        Ok(arx_of(m, "model.order")?
            .order
            .iter()
            .map(|n| Dynamic::from(*n as i64))
            .collect())
    });
    api.doc(
        "method",
        "model.polynomials(channel: int) -> #{a, b, c}",
        "The polynomials of output `channel`: `a` = [1, a1, …, a_na], `b` one array per model \
         input (lags 0…na after the delay), `c` one array per model output (lags from 1, or 0 \
         with cross_zero_lag; empty for the channel itself).",
        r#"let u = excite::random(#{fs: 100, duration: 30, fade: 1, seed: 4});
let y = ss([[0.5]], [[1.0]], [[1.0]], [[0.0]], 100).simulate(u);
let p = ident::arx(u, y, #{order: 1, kind: "normal"}).polynomials(0);
assert((p.a[1] + 0.5).abs() < 1e-9 && (p.b[0][1] - 1.0).abs() < 1e-9);"#,
    )
    .global(
        "polynomials",
        |m: &mut Model, ch: i64| -> RhaiResultOf<Map> {
            let a = arx_of(m, "model.polynomials")?;
            if ch < 0 || ch as usize >= a.channels.len() {
                return fail(format!(
                "model.polynomials: channel {ch} is out of range; the model has {} outputs ({})",
                a.channels.len(),
                a.outputs.join(", ")
            ));
            }
            let c = &a.channels[ch as usize];
            let rows = |v: &Vec<Vec<f64>>| -> Array {
                v.iter()
                    .map(|r| Dynamic::from_array(floats(r.clone())))
                    .collect()
            };
            let mut out = Map::new();
            out.insert("a".into(), Dynamic::from_array(floats(c.a.clone())));
            out.insert("b".into(), Dynamic::from_array(rows(&c.b)));
            out.insert("c".into(), Dynamic::from_array(rows(&c.c)));
            Ok(out)
        },
    );
}

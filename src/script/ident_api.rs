//! Script API of identification: `ident::arx` and the ARX side of `Model` (`kind`, `fit`, `order`,
//! `polynomials`).

use super::api::Api;
use super::fail;
use super::lab_api::{Model, ModelForm};
use super::options::{as_int, Opts};
use super::signals_api::{err, floats};
use super::RhaiResultOf;
use crate::ident::orders::{order_scan_by, order_scan_frf, Criterion, FrfPrior, OrderScan};
use crate::ident::recursive::{recursive, Learning, Memory, RecursiveMethod, RecursiveOptions};
use crate::ident::subspace::{subspace, Refine, States, SubspaceModel, SubspaceOptions, Weighting};
use crate::ident::{arx, scan_with_progress, ArxOptions, Kind, Method};
use crate::signal::Signals;
use rhai::{Array, Dynamic, Map};

/// The order criterion of ident::orders and `order: "auto"`.
fn criterion_of(o: &Opts) -> RhaiResultOf<Criterion> {
    Ok(
        match o.string("criterion", &["eta", "mdl", "aic"])?.as_deref() {
            Some("mdl") => Criterion::Mdl,
            Some("aic") => Criterion::Aic,
            _ => Criterion::Eta,
        },
    )
}

/// The `prior` option of ident::orders and `order: "auto"`: none, "frf" (defaults), or
/// #{nfft, min_coherence}. The default segment: the largest power of two giving at least 16
/// segments, 64 … 4096.
fn prior_of(o: &Opts, samples: usize) -> RhaiResultOf<Option<FrfPrior>> {
    let func = o.func();
    let mut nfft = 64;
    while nfft * 2 * 16 <= samples && nfft < 4096 {
        nfft *= 2;
    }
    let mut prior = FrfPrior {
        nfft,
        min_coherence: 0.5,
    };
    match o.get("prior") {
        None => Ok(None),
        Some(v) if v.is_string() => {
            o.string("prior", &["frf"])?;
            Ok(Some(prior))
        }
        Some(v) => match v.read_lock::<Map>().map(|m| m.clone()) {
            Some(m) => {
                let po = Opts::new(func, m, &["nfft", "min_coherence"])?;
                if let Some(n) = po.int_in("nfft", 16, 1 << 20)? {
                    prior.nfft = n as usize;
                }
                if let Some(c) = po.f64_in("min_coherence", 0.0, 1.0)? {
                    prior.min_coherence = c;
                }
                Ok(Some(prior))
            }
            None => fail(format!(
                "{func}: option `prior` is \"frf\" or #{{nfft, min_coherence}}, not {}",
                super::options::type_of(v)
            )),
        },
    }
}

/// The order scan, on the data or (with a prior) on the data the FRF simulates; with the
/// prior's line.
fn scan_with_prior(
    u: &Signals,
    y: &Signals,
    base: &ArxOptions,
    max_order: usize,
    validation: f64,
    criterion: Criterion,
    prior: Option<&FrfPrior>,
) -> Result<(OrderScan, String), crate::ident::IdentError> {
    match prior {
        Some(pr) => order_scan_frf(u, y, base, max_order, validation, criterion, pr),
        None => Ok((
            order_scan_by(u, y, base, max_order, validation, criterion)?,
            String::new(),
        )),
    }
}

const ORDERS_KEYS: &[&str] = &[
    "max_order",
    "criterion",
    "prior",
    "kind",
    "delays",
    "cross_zero_lag",
    "validation",
];

const ARX_KEYS: &[&str] = &[
    "order",
    "max_order",
    "criterion",
    "prior",
    "validation",
    "nb",
    "nk",
    "kind",
    "method",
    "delays",
    "delay_ratio",
    "cross_zero_lag",
    "ridge",
];

const RECURSIVE_KEYS: &[&str] = &[
    "order",
    "kind",
    "delays",
    "cross_zero_lag",
    "method",
    "forgetting",
    "window",
    "init",
    "every",
];

const SCAN_KEYS: &[&str] = &[
    "orders",
    "nb",
    "nk",
    "kind",
    "method",
    "delays",
    "delay_ratio",
    "cross_zero_lag",
    "ridge",
    "validation",
];

/// The `kind` option: "reversed_inverse" (default), "forward_inverse" or "normal".
fn kind_of(o: &Opts) -> RhaiResultOf<Kind> {
    Ok(
        match o
            .string("kind", &["normal", "forward_inverse", "reversed_inverse"])?
            .as_deref()
        {
            Some("forward_inverse") => Kind::ForwardInverse,
            Some("normal") => Kind::Normal,
            _ => Kind::ReversedInverse,
        },
    )
}

/// The keys of `ident::subspace` (and of iterate's `reidentify` with method "subspace").
pub(super) const SUBSPACE_KEYS: &[&str] = &[
    "states",
    "horizon",
    "kind",
    "weighting",
    "feedthrough",
    "delays",
    "refine",
];

/// The options of `ident::subspace`.
pub(super) fn subspace_options(o: &Opts) -> RhaiResultOf<SubspaceOptions> {
    let func = o.func();
    let kind = kind_of(o)?;
    let mut so = SubspaceOptions::new(kind);
    so.states = match o.get("states") {
        None => States::Auto,
        Some(v) if v.is_string() => {
            o.string("states", &["auto"])?;
            States::Auto
        }
        Some(_) => States::Given(o.int_in("states", 1, 2000)?.unwrap_or(1) as usize),
    };
    match o.get("horizon") {
        None => {}
        Some(v) if v.is_array() => {
            let h = o.numbers("horizon")?.unwrap_or_default();
            if h.len() != 2 || h.iter().any(|x| x.fract() != 0.0 || *x < 1.0 || *x > 200.0) {
                return fail(format!(
                    "{func}: option `horizon` is block rows: one integer for past and future, or                      [past, future], each 1 … 200 (future at least 2), not {h:?}"
                ));
            }
            so.past = h[0] as usize;
            so.future = h[1] as usize;
        }
        Some(_) => {
            let h = o.int_in("horizon", 2, 200)?.unwrap_or(10) as usize;
            so.past = h;
            so.future = h;
        }
    }
    if so.future < 2 {
        return fail(format!(
            "{func}: option `horizon` needs at least 2 future block rows"
        ));
    }
    so.weighting = match o.string("weighting", &["cva", "moesp"])?.as_deref() {
        Some("moesp") => Weighting::Moesp,
        _ => Weighting::Cva,
    };
    if let Some(f) = o.bool("feedthrough")? {
        so.feedthrough = f;
    }
    so.refine = match o.get("refine") {
        None => Refine::Auto,
        Some(v) if v.is_string() => {
            o.string("refine", &["auto"])?;
            Refine::Auto
        }
        Some(_) => {
            if o.bool("refine")?.unwrap_or(true) {
                Refine::Always
            } else {
                Refine::Never
            }
        }
    };
    if let Some(d) = o.int_in("delays", 0, 1000)? {
        if d > 0 && kind != Kind::ForwardInverse {
            return fail(format!(
                "{func}: `delays` is the advance of a forward inverse; a normal subspace model \
                 takes a delay into its states, a reversed inverse needs none (sec. 5.4.2)"
            ));
        }
        so.delay = d as usize;
    }
    Ok(so)
}

fn orders_list(o: &Opts, key: &str) -> RhaiResultOf<Option<Vec<usize>>> {
    let func = o.func();
    match o.get(key) {
        None => Ok(None),
        Some(v) if v.is_array() => {
            let arr = v.clone().into_array().unwrap_or_default();
            let mut out = Vec::with_capacity(arr.len());
            for (i, x) in arr.iter().enumerate() {
                match as_int(x) {
                    Some(n) if (0..=200).contains(&n) => out.push(n as usize),
                    _ => {
                        return fail(format!(
                            "{func}: option `{key}`[{i}] must be an integer in 0..=200"
                        ))
                    }
                }
            }
            Ok(Some(out))
        }
        Some(_) => Ok(Some(vec![o.int_in(key, 0, 200)?.unwrap_or(0) as usize])),
    }
}

pub(super) fn arx_options(o: &Opts) -> RhaiResultOf<ArxOptions> {
    let order = match orders_list(o, "order")? {
        Some(v) => v,
        None if o.func() == "ident::scan" => vec![1],
        None => {
            return fail(format!(
                "{}: option `order` (na, one or one per output) is required",
                o.func()
            ))
        }
    };
    let kind = kind_of(o)?;
    let method = match o.string("method", &["ls", "iv4", "armax"])?.as_deref() {
        Some("iv4") => Method::Iv4,
        Some("armax") => Method::Armax,
        _ => Method::Ls,
    };
    let (delay, auto_delay) = match o.get("delays") {
        Some(v) if v.is_string() => {
            o.string("delays", &["auto"])?;
            if kind != Kind::Normal {
                return fail(format!(
                    "{}: `delays: \"auto\"` estimates the delays of normal models; a reversed \
                     inverse needs none (sec. 5.4.2) and a forward inverse needs the one delay of \
                     every channel as a number",
                    o.func()
                ));
            }
            (0, Some(o.f64_in("delay_ratio", 0.0, 1.0)?.unwrap_or(0.05)))
        }
        _ => (o.int_in("delays", 0, 1000)?.unwrap_or(0) as usize, None),
    };
    if auto_delay.is_none() && o.get("delay_ratio").is_some() {
        return fail(format!(
            "{}: `delay_ratio` goes with `delays: \"auto\"`",
            o.func()
        ));
    }
    Ok(ArxOptions {
        order,
        kind,
        cross_zero_lag: o.bool("cross_zero_lag")?.unwrap_or(false),
        delay,
        ridge: o.f64_in("ridge", 0.0, 1.0)?.unwrap_or(0.0),
        auto_delay,
        method,
        b_structure: None,
    })
}

/// An `nb` or `nk` option: one integer for all, or one array per model output of one integer per
/// model input.
fn per_pair(o: &Opts, key: &str, nw: usize, nv: usize) -> RhaiResultOf<Option<Vec<Vec<usize>>>> {
    let func = o.func();
    let Some(v) = o.get(key) else { return Ok(None) };
    if let Some(k) = as_int(v) {
        if !(0..=400).contains(&k) {
            return fail(format!("{func}: option `{key}` is {k}, outside 0..=400"));
        }
        return Ok(Some(vec![vec![k as usize; nv]; nw]));
    }
    let rows = v.clone().into_array().map_err(|_| {
        Box::<rhai::EvalAltResult>::from(format!(
            "{func}: option `{key}` must be an integer or one array per output"
        ))
    })?;
    if rows.len() != nw {
        return fail(format!(
            "{func}: option `{key}` has {} rows; give one per model output ({nw})",
            rows.len()
        ));
    }
    let mut out = Vec::with_capacity(nw);
    for (i, r) in rows.iter().enumerate() {
        let r = r.clone().into_array().unwrap_or_default();
        if r.len() != nv {
            return fail(format!(
                "{func}: option `{key}`[{i}] has {} entries; give one per model input ({nv})",
                r.len()
            ));
        }
        let mut row = Vec::with_capacity(nv);
        for (j, x) in r.iter().enumerate() {
            match as_int(x) {
                Some(k) if (0..=400).contains(&k) => row.push(k as usize),
                _ => {
                    return fail(format!(
                        "{func}: option `{key}`[{i}][{j}] must be an integer in 0..=400"
                    ))
                }
            }
        }
        out.push(row);
    }
    Ok(Some(out))
}

/// Applies explicit `nb` / `nk` options (if any) to `opts` for data `u`, `y`.
fn with_structure(
    o: &Opts,
    mut opts: ArxOptions,
    u: &Signals,
    y: &Signals,
) -> RhaiResultOf<ArxOptions> {
    let (nw, nv) = match opts.kind {
        Kind::Normal => (y.channels(), u.channels()),
        _ => (u.channels(), y.channels()),
    };
    let nb = per_pair(o, "nb", nw, nv)?;
    let nk = per_pair(o, "nk", nw, nv)?;
    if nb.is_none() && nk.is_none() {
        return Ok(opts);
    }
    if opts.auto_delay.is_some() {
        return fail(format!(
            "{}: give `nk` or `delays: \"auto\"`, not both",
            o.func()
        ));
    }
    let na = |i: usize| {
        if opts.order.len() == 1 {
            opts.order[0]
        } else {
            opts.order.get(i).copied().unwrap_or(0)
        }
    };
    opts.b_structure = Some(
        (0..nw)
            .map(|i| {
                (0..nv)
                    .map(|j| {
                        let k = nk.as_ref().map_or(0, |v| v[i][j]);
                        let b = nb.as_ref().map_or(na(i) + 1, |v| v[i][j]);
                        (k, b)
                    })
                    .collect()
            })
            .collect(),
    );
    Ok(opts)
}

fn arx_of(m: &Model, what: &str) -> RhaiResultOf<crate::ident::ArxModel> {
    match &*m.0 {
        ModelForm::Arx(a) => Ok(a.clone()),
        ModelForm::StateSpace(_) | ModelForm::Subspace(_) => fail(format!(
            "{what}: this is a state-space model; polynomials belong to models from ident::arx"
        )),
    }
}

fn residuals(m: &Model, lags: usize) -> RhaiResultOf<Map> {
    let a = arx_of(m, "model.residuals")?;
    let r = err("model.residuals", a.residual_analysis(lags))?;
    let bools = |v: &[bool]| -> Array { v.iter().map(|b| Dynamic::from(*b)).collect() };
    let nested = |v: &[Vec<f64>]| -> Array {
        v.iter()
            .map(|x| Dynamic::from_array(floats(x.clone())))
            .collect()
    };
    let mut out = Map::new();
    out.insert("bound".into(), Dynamic::from_float(r.bound));
    out.insert("white".into(), Dynamic::from_array(bools(&r.white)));
    out.insert(
        "independent".into(),
        Dynamic::from_array(bools(&r.independent)),
    );
    out.insert("auto".into(), Dynamic::from_array(nested(&r.auto)));
    out.insert(
        "cross".into(),
        Dynamic::from_array(
            r.cross
                .iter()
                .map(|per| Dynamic::from_array(nested(per)))
                .collect(),
        ),
    );
    let per = |f: &dyn Fn(&crate::ident::Channel) -> f64| -> Dynamic {
        Dynamic::from_array(floats(a.channels.iter().map(f).collect()))
    };
    out.insert("loss".into(), per(&|c| c.loss));
    out.insert("fpe".into(), per(&|c| c.fpe()));
    out.insert("aic".into(), per(&|c| c.aic()));
    Ok(out)
}

pub fn register(api: &mut Api, session: &std::rc::Rc<super::session::Session>) {
    let progress_to = session.clone();
    api.doc(
        "function",
        "ident::arx(u: Signals, y: Signals, #{order, max_order, validation, criterion, prior, nb, nk, kind, method, delays, delay_ratio, cross_zero_lag, ridge}) -> Model",
        "Identifies a multiple-input single-output ARX model per channel (thesis eq. 4.3–4.4) in \
         the \"full order\" structure (eq. 6.2–6.5: nb = na + 1, no input delay, cross-output c \
         terms from lag 1, or lag 0 with `cross_zero_lag`). `order`: na, one for all or one per \
         output, or \"auto\": per channel the order ident::orders chooses (up to `max_order`, \
         12; validated on the last `validation`, 0.3, of the record; `criterion` and `prior` \
         as for ident::orders), shown by model.order. `kind`: \"reversed_inverse\" (default: drives from time-reversed responses, sec. \
         5.7.2), \"forward_inverse\" (drives from responses advanced by `delays`, sec. 5.7.1) or \
         \"normal\" (responses from drives, `delays` the input delay). Inverse kinds take every \
         response channel, also more than there are drives. `method`: \"ls\" (least squares from \
         normal equations built without a regressor matrix) or \"iv4\" (the four-step \
         instrumental-variable method, unbiased under coloured noise, sec. 3.7.2) or \"armax\" \
         (prediction-error minimisation of an ARMAX model started from IV4, its C polynomial then \
         discarded, sec. 3.6.5 and 6.2.3). An explicit structure replaces the full-order \
         one with `nb` (b terms) and `nk` (delays), each an integer or one array per output of one \
         value per input. `delays: \"auto\"` estimates the delays of a normal model (sec. 6.2.2): leading b terms below `delay_ratio` (0.05) of \
         their input's largest are removed and the model refitted. A rank-deficient problem is \
         an error naming the collinear channels; `ridge` (e.g. 1e-8) regularises it instead.",
        r#"let u = excite::random(#{fs: 100, duration: 60, band: [0, 50], fade: 1, seed: 1});
let y = c2d([[0, 1], [-400, -4]], [[0], [400]], [[1, 0]], [[0]], 100).simulate(u);
let m = ident::arx(u, y, #{order: 2, kind: "normal"});
assert(m.kind == "normal" && m.fit[0] < 1e-6);
let iv = ident::arx(u, y + excite::random(#{fs: 100, duration: 60, rms: 0.01, seed: 9}), #{order: 2, kind: "normal", method: "iv4"});
assert(iv.fit[0] < 5.0);
let pem = ident::arx(u, y + excite::random(#{fs: 100, duration: 60, rms: 0.01, seed: 9}), #{order: 2, kind: "normal", method: "armax"});
assert(pem.fit[0] < 5.0);
let ri = ident::arx(u, y, #{order: 2});
print(`reversed inverse fit η = ${ri.fit[0]} %`);"#,
    )
    .module_fn("ident", "arx", |u: Signals, y: Signals, o: Map| {
        const F: &str = "ident::arx";
        let auto = o
            .get("order")
            .and_then(|v| v.clone().into_string().ok())
            .map(|s| (s == "auto").then_some(()).ok_or(s));
        let mut structure = o;
        let (max_order, validation, criterion, prior) = match auto {
            None => {
                if ["max_order", "validation", "criterion", "prior"]
                    .iter()
                    .any(|k| structure.contains_key(*k))
                {
                    return fail(format!(
                        "{F}: `max_order`, `validation`, `criterion` and `prior` go with \
                         `order: \"auto\"`"
                    ));
                }
                (None, 0.3, Criterion::Eta, None)
            }
            Some(Err(s)) => {
                return fail(format!(
                    "{F}: option `order` is \"{s}\"; give na (one or one per output) or \"auto\""
                ))
            }
            Some(Ok(())) => {
                structure.insert("order".into(), Dynamic::from(1_i64));
                let ao = Opts::new(F, structure.clone(), ARX_KEYS)?;
                let m = ao.int_in("max_order", 1, 100)?.unwrap_or(12) as usize;
                (
                    Some(m),
                    ao.f64_in("validation", 0.05, 0.9)?.unwrap_or(0.3),
                    criterion_of(&ao)?,
                    prior_of(&ao, u.len())?,
                )
            }
        };
        for k in ["max_order", "validation", "criterion", "prior"] {
            structure.remove(k);
        }
        let o = Opts::new(F, structure, ARX_KEYS)?;
        let mut opts = with_structure(&o, arx_options(&o)?, &u, &y)?;
        if let Some(m) = max_order {
            if opts.b_structure.is_some() {
                return fail(format!(
                    "{F}: `order: \"auto\"` chooses the full-order structure's na; drop nb and nk"
                ));
            }
            let (scan, _) = err(
                F,
                scan_with_prior(&u, &y, &opts, m, validation, criterion, prior.as_ref()),
            )?;
            opts.order = scan.chosen;
        }
        err(F, arx(&u, &y, &opts)).map(Model::arx)
    });

    api.doc(
        "function",
        "ident::orders(u: Signals, y: Signals, #{max_order, kind, delays, cross_zero_lag, validation, criterion, prior}) -> #{orders, channels, inverse, prior}",
        "Every order 1 … `max_order` (default 12) of every channel from one factorisation \
         (order-recursive least squares: the regressors of order n are a leading block of the \
         largest's, so one Cholesky factor gives every order's loss and parameters — no refit \
         per order; thesis sec. 6.2.2, 10.2). Estimated on the first 1 − `validation` (0.3) of \
         the record, each channel's equation simulated on the rest with the other outputs as \
         measured. `channels`: per model output #{name, chosen, reason, rows: [#{order, params, \
         loss, fpe, aic, mdl, eta, stable, estimable}]} (η in %, lower is better; loss, FPE, AIC \
         and MDL on the estimation rows); `orders`: the order chosen per channel — the smallest \
         stable one whose validation η is within 10 % of the channel's best (an inverse kind's \
         equation that diverges is never chosen); with `criterion: \"mdl\"` or \"aic\" the \
         order of least MDL (ln V + d ln N / N) or AIC on the estimation rows instead, nothing \
         simulated (η is then not judged) — several times faster on long records. For an \
         inverse kind the chosen orders are then fitted together and the combined MIMO \
         inverse's poles checked (sec. 5.8): when it is unstable, each channel's next-best \
         orders are tried one at a time and the first stable set is taken; `inverse` says \
         what was found. `prior: \"frf\"` (or #{nfft, min_coherence}) takes the thesis' \
         FRF route (sec. 10.2): an FRF of the data (Welch, `nfft` default the largest power of \
         two giving 16 segments), refused when a response's mean multiple coherence up to 0.4 \
         fs is below `min_coherence` (0.5); the orders are then estimated on the responses it \
         simulates from the drives (normal) or the drives its inverse gives for the responses \
         (inverse kinds) — free of the rig's noise and nonlinearity — and `prior` says so. \
         ident::arx \
         with `order: \"auto\"` (and the same `max_order`, `validation`, `criterion`) fits them.",
        r#"let u = excite::random(#{channels: 2, fs: 100, duration: 120, band: [0, 50], fade: 1, seed: 6});
let sys = c2d([[0, 1, 0, 0], [-400, -4, 100, 0], [0, 0, 0, 1], [100, 0, -900, -6]],
              [[0, 0], [400, 0], [0, 0], [0, 900]], [[1, 0, 0, 0], [0, 0, 1, 0]], [[0, 0], [0, 0]], 100);
let y = sys.simulate(u);
let s = ident::orders(u, y, #{kind: "normal", max_order: 8});
print(s.channels[0].reason);
let m = ident::arx(u, y, #{order: "auto", kind: "normal", max_order: 8});
assert(m.order == s.orders && m.fit[0] < 1.0);
let quick = ident::orders(u, y, #{kind: "normal", max_order: 8, criterion: "mdl"});
print(quick.channels[0].reason);
let frf = ident::orders(u, y, #{kind: "normal", max_order: 8, prior: "frf"});
print(`${frf.prior}: ${frf.orders}`);"#,
    )
    .module_fn("ident", "orders", |u: Signals, y: Signals, o: Map| -> RhaiResultOf<Map> {
        const F: &str = "ident::orders";
        let mut structure = o.clone();
        for k in ["max_order", "validation", "criterion", "prior"] {
            structure.remove(k);
        }
        structure.insert("order".into(), Dynamic::from(1_i64));
        let ro = Opts::new(F, o, ORDERS_KEYS)?;
        let so = Opts::new(F, structure, ARX_KEYS)?;
        let base = with_structure(&so, arx_options(&so)?, &u, &y)?;
        let m = ro.int_in("max_order", 1, 100)?.unwrap_or(12) as usize;
        let v = ro.f64_in("validation", 0.05, 0.9)?.unwrap_or(0.3);
        let prior = prior_of(&ro, u.len())?;
        let (s, prior_line) = err(
            F,
            scan_with_prior(&u, &y, &base, m, v, criterion_of(&ro)?, prior.as_ref()),
        )?;
        let big = |f: f64| if f.is_finite() { f } else { f64::MAX };
        let channels: Array = (0..s.channels.len())
            .map(|i| {
                let rows: Array = s.rows[i]
                    .iter()
                    .map(|r| {
                        let mut m = Map::new();
                        m.insert("order".into(), Dynamic::from(r.order as i64));
                        m.insert("params".into(), Dynamic::from(r.params as i64));
                        for (k, v) in [
                            ("loss", r.loss),
                            ("fpe", r.fpe),
                            ("aic", r.aic),
                            ("mdl", r.mdl),
                            ("eta", r.eta),
                        ] {
                            m.insert(k.into(), Dynamic::from(big(v)));
                        }
                        m.insert("stable".into(), Dynamic::from(r.stable));
                        m.insert("estimable".into(), Dynamic::from(r.estimable));
                        Dynamic::from_map(m)
                    })
                    .collect();
                let mut c = Map::new();
                c.insert("name".into(), Dynamic::from(s.channels[i].clone()));
                c.insert("chosen".into(), Dynamic::from(s.chosen[i] as i64));
                c.insert("reason".into(), Dynamic::from(s.reasons[i].clone()));
                c.insert("rows".into(), Dynamic::from_array(rows));
                Dynamic::from_map(c)
            })
            .collect();
        let mut out = Map::new();
        out.insert(
            "orders".into(),
            Dynamic::from_array(s.chosen.iter().map(|n| Dynamic::from(*n as i64)).collect()),
        );
        out.insert("channels".into(), Dynamic::from_array(channels));
        out.insert("inverse".into(), Dynamic::from(s.inverse.clone()));
        out.insert("prior".into(), Dynamic::from(prior_line));
        Ok(out)
    });

    api.doc(
        "function",
        "ident::subspace(u: Signals, y: Signals, #{states, horizon, kind, weighting, feedthrough, delays, refine}) -> Model",
        "One state-space model of the whole MIMO system by subspace identification (the \
         MOESP / N4SID / CVA family; thesis sec. 10.2's direct state-space identification), \
         for rigs whose per-channel ARX models fit poorly or need many parameters. The block \
         Hankel data of `horizon` past and future block rows (default 10; or [past, future]) \
         are never formed: one pass of lagged products gives their Gram matrix, its Cholesky \
         factor their LQ factor (memory independent of the record's length). `states`: a \
         number, or \"auto\" (default): read from the canonical correlations between future \
         and past (model.subspace.correlations, near 1 for a state, near 0 for noise) by \
         Bauer's singular-value criterion σ²(n+1) + 2 n l ln N / N, then the largest order \
         not above it whose model is stable — model.subspace.reason tells, \
         report::singular_values draws them. At most (future − 1) × outputs states. `kind` as \
         for ident::arx: \"reversed_inverse\" (default: drives from the time-reversed \
         responses, sec. 5.7.2), \"forward_inverse\" (from the responses advanced by \
         `delays`) or \"normal\". `weighting`: \"cva\" (default) or \"moesp\" (PO-MOESP). \
         `feedthrough`: estimate D (default: for the inverse kinds). `refine`: with A and C \
         from the subspace, refit B and D by least squares on the simulation error (what the \
         model is used for; about 15 % lower validation η on the suspension rig), one more \
         pass of (n + l)² m² l multiply-adds per sample — \"auto\" (default) when that is at \
         most 2e10, true, false (B and D from the subspace equations). Channels are scaled to \
         unit RMS first. The model goes wherever a model goes: invert::*, iterate (also as \
         `reidentify: #{method: \"subspace\", ..}`), rig::linear, model.fit.",
        r#"let u = excite::random(#{channels: 2, fs: 100, duration: 60, band: [0, 50], fade: 1, seed: 6});
let sys = c2d([[0, 1, 0, 0], [-400, -4, 100, 0], [0, 0, 0, 1], [100, 0, -900, -6]],
              [[0, 0], [400, 0], [0, 0], [0, 900]], [[1, 0, 0, 0], [0, 0, 1, 0]], [[0, 0], [0, 0]], 100);
let y = sys.simulate(u);
let m = ident::subspace(u, y, #{kind: "normal"});
assert(m.states == 4 && m.fit[0] < 1e-3);
print(m.subspace.reason);
let p = m.poles();
let q = sys.poles();
assert((p[0].re - q[0].re).abs() < 1e-6 && (p[0].im - q[0].im).abs() < 1e-6);
let inv = invert::auto([m]);
print(inv.formulation);"#,
    )
    .module_fn("ident", "subspace", |u: Signals, y: Signals, o: Map| {
        const F: &str = "ident::subspace";
        let o = Opts::new(F, o, SUBSPACE_KEYS)?;
        let so = subspace_options(&o)?;
        let m = crate::progress::labelled(F, || subspace(&u, &y, &so));
        err(F, m).map(Model::subspace)
    });
    api.doc(
        "property",
        "model.subspace -> #{correlations, singular_values, states, max_states, horizon, weighting, feedthrough, rows, reason}",
        "What the subspace identification of a model from ident::subspace saw: the canonical \
         correlations (descending, 0 … 1; the order is read from them), the singular values Γ \
         came from (the same for CVA), the states taken and the most the horizon allows, \
         [past, future] block rows, the weighting, whether D was estimated, the rows of the \
         block Hankel data, and why it has the states it has.",
        r#"let u = excite::random(#{fs: 100, duration: 30, fade: 1, seed: 2});
let y = ss([[0.9]], [[1.0]], [[1.0]], [[0.0]], 100).simulate(u);
let s = ident::subspace(u, y, #{kind: "normal", horizon: 5}).subspace;
assert(s.states == 1 && s.horizon == [5, 5] && s.correlations[0] > 0.999);
print(s.reason);"#,
    )
    .getter("subspace", |m: &mut Model| -> RhaiResultOf<Map> {
        let ModelForm::Subspace(sm) = &*m.0 else {
            return fail(
                "model.subspace: this model is not from ident::subspace (ARX models have \
                 model.order, state-space ones model.states)",
            );
        };
        let mut out = Map::new();
        out.insert(
            "correlations".into(),
            Dynamic::from_array(floats(sm.correlations.clone())),
        );
        out.insert(
            "singular_values".into(),
            Dynamic::from_array(floats(sm.singular_values.clone())),
        );
        out.insert("states".into(), Dynamic::from(sm.states() as i64));
        out.insert("max_states".into(), Dynamic::from(sm.max_states as i64));
        out.insert(
            "horizon".into(),
            Dynamic::from_array(vec![
                Dynamic::from(sm.options.past as i64),
                Dynamic::from(sm.options.future as i64),
            ]),
        );
        out.insert(
            "weighting".into(),
            Dynamic::from(sm.options.weighting.name().to_string()),
        );
        out.insert("feedthrough".into(), Dynamic::from(sm.options.feedthrough));
        out.insert("rows".into(), Dynamic::from(sm.rows as i64));
        out.insert("reason".into(), Dynamic::from(sm.reason.clone()));
        Ok(out)
    });

    api.doc(
        "function",
        "ident::recursive(u: Signals, y: Signals, #{order, kind, delays, cross_zero_lag, method, forgetting, window, init, every}) -> Model",
        "Recursive identification (thesis sec. 10.2; Ljung & Söderström 1985) of the same \
         per-channel ARX structure as ident::arx (`order`, `kind`, `delays`, `cross_zero_lag`): \
         the batch least-squares fit of the first `init` samples (default: ten rows per \
         parameter), then one equation at a time, forward in time, by `method` \"rls\" \
         (recursive least squares, the default) or \"riv\" (recursive instrumental variables, \
         its instruments the outputs the starting fit simulates from the inputs: unbiased under \
         measurement noise). `forgetting` λ in (0, 1] (default 1) weighs every older row λ times \
         less — a memory of about 1 / (1 − λ) samples, so the model follows a rig whose dynamics \
         move; or `window` n: only the latest n rows count (each row is taken out again n rows \
         later; the starting fit is then exactly the first window). With λ = 1 the result is the \
         batch least-squares fit of all the data, to rounding. `model.trajectory` holds every \
         parameter every `every` samples (default: about 1000 points), `model.update(u, y)` \
         goes on with more data. Each row costs about 3 d² per channel (d parameters).",
        r#"let u = excite::random(#{fs: 100, duration: 60, band: [0, 50], fade: 1, seed: 1});
let y = c2d([[0, 1], [-400, -4]], [[0], [400]], [[1, 0]], [[0]], 100).simulate(u);
let batch = ident::arx(u, y, #{order: 2, kind: "normal"});
let m = ident::recursive(u, y, #{order: 2, kind: "normal"});
assert((m.polynomials(0).a[1] - batch.polynomials(0).a[1]).abs() < 1e-9);
let f = ident::recursive(u, y, #{order: 2, kind: "normal", forgetting: 0.995, every: 50});
assert(f.trajectory.len == 120 && f.trajectory.names[0] == "y1: a1");
print(f.learning);"#,
    )
    .module_fn("ident", "recursive", |u: Signals, y: Signals, o: Map| {
        const F: &str = "ident::recursive";
        let mut structure = o.clone();
        for k in ["method", "forgetting", "window", "init", "every"] {
            structure.remove(k);
        }
        let ro = Opts::new(F, o, RECURSIVE_KEYS)?;
        let so = Opts::new(F, structure, RECURSIVE_KEYS)?;
        let method = match ro.string("method", &["rls", "riv"])?.as_deref() {
            Some("riv") => RecursiveMethod::Riv,
            _ => RecursiveMethod::Rls,
        };
        let memory = match (ro.get("forgetting"), ro.get("window")) {
            (Some(_), Some(_)) => {
                return fail(format!(
                    "{F}: give `forgetting` or `window`, not both: a window forgets nothing \
                     within it"
                ))
            }
            (_, Some(_)) => Memory::Window(ro.int_in("window", 1, i64::MAX)?.unwrap_or(1) as usize),
            _ => Memory::Forgetting(ro.f64_in("forgetting", 1e-6, 1.0)?.unwrap_or(1.0)),
        };
        let opts = RecursiveOptions {
            arx: with_structure(&so, arx_options(&so)?, &u, &y)?,
            method,
            memory,
            init: ro.int_in("init", 1, i64::MAX)?.map(|v| v as usize),
            every: ro.int_in("every", 1, i64::MAX)?.map(|v| v as usize),
        };
        err(F, recursive(&u, &y, &opts)).map(Model::arx)
    });
    api.doc(
        "method",
        "model.update(u: Signals, y: Signals [, #{continues}]) -> Model",
        "The model with more data (thesis sec. 10.2): a least-squares model from ident::arx adds \
         the lagged products of `u`, `y` to those it keeps of its own data and solves again — \
         the parameters of a batch fit of all the data, to rounding, at the cost of the new \
         data's products; a model from ident::recursive goes on with its recursion. \
         `continues` (default true): the new record continues the last one (the equations \
         across the join count); false: it is a record of its own, as the plays of an iteration \
         are. The fit of the result is on the new data. IV4 and ARMAX models keep nothing to \
         add to: refit them.",
        r#"let u = excite::random(#{fs: 100, duration: 60, band: [0, 50], fade: 1, seed: 1});
let y = c2d([[0, 1], [-400, -4]], [[0], [400]], [[1, 0]], [[0]], 100).simulate(u);
let half = ident::arx(u.slice(0.0, 30.0), y.slice(0.0, 30.0), #{order: 2, kind: "normal"});
let all = half.update(u.slice(30.0, 60.0), y.slice(30.0, 60.0));
let batch = ident::arx(u, y, #{order: 2, kind: "normal"});
assert((all.polynomials(0).b[0][1] - batch.polynomials(0).b[0][1]).abs() < 1e-9);
let again = all.update(u, y, #{continues: false});   // a record of its own"#,
    );
    api.global("update", |m: &mut Model, u: Signals, y: Signals| {
        let a = arx_of(m, "model.update")?;
        err("model.update", a.update(&u, &y, true)).map(Model::arx)
    });
    api.global(
        "update",
        |m: &mut Model, u: Signals, y: Signals, o: Map| -> RhaiResultOf<Model> {
            let o = Opts::new("model.update", o, &["continues"])?;
            let a = arx_of(m, "model.update")?;
            let continues = o.bool("continues")?.unwrap_or(true);
            err("model.update", a.update(&u, &y, continues)).map(Model::arx)
        },
    );
    api.doc(
        "property",
        "model.trajectory -> Signals",
        "The parameters of a model from ident::recursive over its data: one channel per \
         parameter (`<output>: a1`, `<output>: b <input> (lag)`, `<output>: c <other output> \
         (lag)`), one sample every `every` samples (its fs is the data's over `every`), each the \
         estimate after the equations up to that time — a moving rig seen, to plot with \
         report::plot or compare over a test. `.select` picks the parameters to draw.",
        r#"let u = excite::random(#{fs: 100, duration: 40, band: [0, 50], fade: 1, seed: 4});
let y = ss([[0.5]], [[1.0]], [[1.0]], [[0.0]], 100).simulate(u);
let m = ident::recursive(u, y, #{order: 1, kind: "normal", forgetting: 0.99, every: 100});
let t = m.trajectory;
assert(t.fs == 1.0 && t.len == 40 && (t.to_array()[0][39] + 0.5).abs() < 1e-6);"#,
    )
    .getter("trajectory", |m: &mut Model| -> RhaiResultOf<Signals> {
        let a = arx_of(m, "model.trajectory")?;
        match a.learning() {
            Learning::Recursive(st) => err("model.trajectory", st.trajectory(a.fs)),
            _ => fail(
                "model.trajectory: this model was fitted in one batch; ident::recursive gives \
                 the parameters over the data",
            ),
        }
    });
    api.doc(
        "property",
        "model.learning -> string",
        "How the model takes more data (model.update): the recursion and its memory, the \
         records a least-squares model keeps the products of, or that it keeps nothing (IV4, \
         ARMAX, a state-space model).",
        r#"let u = excite::random(#{fs: 100, duration: 20, fade: 1, seed: 2});
let y = ss([[0.5]], [[1.0]], [[1.0]], [[0.0]], 100).simulate(u);
assert(ident::arx(u, y, #{order: 1, kind: "normal"}).learning.contains("1 record"));"#,
    )
    .getter("learning", |m: &mut Model| -> String {
        match &*m.0 {
            ModelForm::StateSpace(_) => "nothing: a state-space model takes no more data".into(),
            ModelForm::Subspace(_) => {
                "nothing: a subspace model takes no more data (identify again on all of it)".into()
            }
            ModelForm::Arx(a) => match a.learning() {
                Learning::None => {
                    "nothing: an IV4 or ARMAX fit takes no more data (refit on all of it)".into()
                }
                Learning::Batch(b) => format!(
                    "least squares on the lagged products of {} ({} equations); \
                     model.update adds more",
                    crate::human::count(b.records.len(), "record", "records"),
                    a.channels.first().map_or(0, |c| c.equations)
                ),
                Learning::Recursive(r) => r.describe(),
            },
        }
    });

    api.doc(
        "function",
        "ident::scan(u: Signals, y: Signals, #{orders, kind, validation, ...}) -> [#{order, eta, eta_channels, fit, fit_channels, stable, prediction_error, fpe, aic, recommended, reason}]",
        "Order scan (sec. 6.2.2, 8.6): every order in `orders` (default 1…10) is fitted on the \
         first 1 − `validation` of the record (default 0.3 kept for validation) and judged by \
         simulation on the rest: `eta` is the mean validation η in % (eq. 6.7 / 6.9; lower is \
         better, 0 a perfect model — unlike MATLAB's fit %, which is 100 for a perfect model), \
         `eta_channels` per channel (`fit`, `fit_channels`: the same values, the older names), \
         `stable` whether that \
         simulation stayed finite (for inverse kinds: whether the inverse is usable at all), \
         `prediction_error` the mean squared one-step prediction error there, `fpe` \
         and `aic` Akaike's criteria on the estimation part. The smallest stable order within 10 % \
         of the best fit is `recommended`, and `reason` says why. Least squares scans estimate and \
         validate on the two parts of the record as they lie (one pass of lagged products \
         serves every order; nothing is copied); IV and ARMAX get the estimation part as a copy. \
         Other options as for ident::arx.",
        r#"let u = excite::random(#{fs: 100, duration: 60, fade: 1, seed: 5});
let y = c2d([[0, 1], [-400, -4]], [[0], [400]], [[1, 0]], [[0]], 100).simulate(u);
let rows = ident::scan(u, y, #{orders: [1, 2, 3, 4], kind: "normal"});
let best = rows.filter(|r| r.recommended)[0];
assert(best.order == 2 && best.eta < rows[0].eta);   // η: lower is better
print(best.reason);"#,
    )
    .module_fn("ident", "scan", move |u: Signals, y: Signals, o: Map| -> RhaiResultOf<Array> {
        let o = Opts::new("ident::scan", o, SCAN_KEYS)?;
        let base = with_structure(&o, arx_options(&o)?, &u, &y)?;
        let orders = orders_list(&o, "orders")?.unwrap_or_else(|| (1..=10).collect());
        let validation = o.f64_in("validation", 0.05, 0.9)?.unwrap_or(0.3);
        let rows = err(
            "ident::scan",
            scan_with_progress(&u, &y, &base, &orders, validation, &mut |d, t| {
                progress_to.progress("ident::scan", d, t)
            }),
        )?;
        Ok(rows
            .into_iter()
            .map(|r| {
                let big = |f: f64| if f.is_finite() { f } else { f64::MAX };
                let mut m = Map::new();
                m.insert("order".into(), Dynamic::from(r.order as i64));
                let per: Vec<f64> = r.fit.iter().map(|f| big(*f)).collect();
                m.insert("eta".into(), Dynamic::from_float(big(r.mean_fit)));
                m.insert("eta_channels".into(), Dynamic::from_array(floats(per.clone())));
                m.insert("fit".into(), Dynamic::from_float(big(r.mean_fit)));
                m.insert("fit_channels".into(), Dynamic::from_array(floats(per)));
                m.insert("stable".into(), Dynamic::from(r.stable));
                m.insert(
                    "prediction_error".into(),
                    Dynamic::from_float(big(r.prediction_error)),
                );
                m.insert("fpe".into(), Dynamic::from_float(r.fpe));
                m.insert("aic".into(), Dynamic::from_float(r.aic));
                m.insert("recommended".into(), Dynamic::from(r.recommended));
                m.insert("reason".into(), Dynamic::from(r.reason));
                Dynamic::from_map(m)
            })
            .collect())
    });
    api.doc(
        "method",
        "model.residuals([lags: int]) -> #{bound, white, independent, auto, cross, loss, fpe, aic}",
        "Residual analysis on the estimation data (sec. 6.2.2): per output the normalised \
         autocorrelation of the one-step prediction errors (lags 1…`lags`, default 25) and their \
         cross-correlation with every model input (lags −lags…lags), the 99 % bound 2.58/√N, \
         the verdicts `white` and `independent`, and the loss (mean squared residual), FPE and \
         AIC.",
        r#"let u = excite::random(#{fs: 100, duration: 60, fade: 1, seed: 6});
let y = ss([[0.5]], [[1.0]], [[1.0]], [[0.0]], 100).simulate(u);
let r = ident::arx(u, y, #{order: 1, kind: "normal"}).residuals(10);
assert(r.loss[0] < 1e-9 && r.auto[0].len() == 10 && r.bound > 0.0);"#,
    )
    .global("residuals", |m: &mut Model| residuals(m, 25))
    .global("residuals", |m: &mut Model, lags: i64| {
        if !(1..=10_000).contains(&lags) {
            return fail(format!(
                "model.residuals: lags {lags} must lie in 1..=10000"
            ));
        }
        residuals(m, lags as usize)
    });
    api.doc(
        "property",
        "model.form -> string",
        "What the model is: \"arx\" (per-channel polynomials from ident::arx or \
         ident::recursive), \"subspace\" (one state-space model from ident::subspace, see \
         model.subspace) or \"state_space\" (matrices given with ss or c2d, or converted).",
        r#"assert(ss([[0]], [[1]], [[1]], [[0]], 1).form == "state_space");"#,
    )
    .getter("form", |m: &mut Model| -> String {
        match &*m.0 {
            ModelForm::StateSpace(_) => "state_space".into(),
            ModelForm::Subspace(_) => "subspace".into(),
            ModelForm::Arx(_) => "arx".into(),
        }
    });
    api.doc(
        "property",
        "model.kind -> string",
        "\"normal\", \"forward_inverse\" or \"reversed_inverse\" (a state-space model from ss/c2d \
         is \"normal\"; inv.model() has its inverse's kind).",
        r#"assert(ss([[0]], [[1]], [[1]], [[0]], 1).kind == "normal");"#,
    )
    .getter("kind", |m: &mut Model| -> String {
        match &*m.0 {
            ModelForm::StateSpace(s) | ModelForm::Subspace(SubspaceModel { model: s, .. }) => {
                s.kind().name().into()
            }
            ModelForm::Arx(a) => a.kind.name().into(),
        }
    });
    api.doc(
        "property",
        "model.fit -> [float]",
        "Simulation fit η per output channel on the estimation data, in % (eq. 6.7 for normal, \
         6.9 for inverse models), computed on first use, for a model from ident::arx, \
         ident::recursive or ident::subspace (from rest); a model whose simulation diverges (an \
         unstable inverse) has the largest float, 1.8e308, since Rhai does not compare \
         infinities.",
        r#"let u = excite::random(#{fs: 100, duration: 20, fade: 1, seed: 2});
let y = ss([[0.5]], [[1.0]], [[1.0]], [[0.0]], 100).simulate(u);
let m = ident::arx(u, y, #{order: 1, kind: "normal"});
assert(m.fit[0] < 1e-9);"#,
    )
    .getter("fit", |m: &mut Model| -> RhaiResultOf<Array> {
        let fit = match &*m.0 {
            ModelForm::Subspace(sm) => crate::progress::labelled("model.fit", || sm.fit()),
            _ => {
                let model = arx_of(m, "model.fit")?;
                crate::progress::labelled("model.fit", || model.fit())
            }
        };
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
        "model.polynomials(channel: int) -> #{a, b, c, nk}",
        "The polynomials of output `channel`: `a` = [1, a1, …, a_na], `b` one array per model \
         input whose first term is at lag `nk` of that input (its delay; negative for the \
         advance of a forward inverse), `c` one array per model output (lags from 1, or 0 with \
         cross_zero_lag; empty for the channel itself).",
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
            out.insert(
                "nk".into(),
                Dynamic::from_array(c.b_first.iter().map(|k| Dynamic::from(*k)).collect()),
            );
            Ok(out)
        },
    );
}

//! Script API of model analysis and inversion: `model.poles()`, `model.zeros()`,
//! `model.relative_order()`, `model.is_stable()`, `model.state_space()`, `model.matrices()`, and
//! the `invert::` module with its `Inverse` handle.

use super::api::Api;
use super::fail;
use super::lab_api::{Model, ModelForm};
use super::options::{type_of, Opts};
use super::signals_api::{err, floats};
use super::RhaiResultOf;
use crate::ident::subspace::SubspaceModel;
use crate::invert::{self, Inverse, Level, Realisation, ReversedForm, Source};
use crate::linalg::{Cplx, Mat};
use crate::model::arx::ArxSet;
use crate::model::{InitialState, StateSpace};
use crate::signal::Signals;
use rhai::{Array, Dynamic, Map};
use std::sync::Arc;

/// An inverse as scripts see it (O(1) clone), with the model it was made from (None for an
/// FRF inverse, which uses no model).
#[derive(Clone)]
pub struct InverseHandle(pub Arc<Inverse>, pub Option<Model>);

/// The model's own form for the inversion functions.
enum Owned {
    Arx(ArxSet),
    Ss(StateSpace),
}

impl Owned {
    fn of(m: &Model) -> Owned {
        match &*m.0 {
            ModelForm::Arx(a) => Owned::Arx(a.equations()),
            ModelForm::StateSpace(s) | ModelForm::Subspace(SubspaceModel { model: s, .. }) => {
                Owned::Ss(s.clone())
            }
        }
    }
    fn source(&self) -> Source<'_> {
        match self {
            Owned::Arx(a) => Source::Arx(a),
            Owned::Ss(s) => Source::StateSpace(s),
        }
    }
}

/// The state-space form of a model (ARX sets are combined by App. B / C).
pub(super) fn state_space(m: &Model, func: &str) -> RhaiResultOf<StateSpace> {
    match &*m.0 {
        ModelForm::StateSpace(s) | ModelForm::Subspace(SubspaceModel { model: s, .. }) => {
            Ok(s.clone())
        }
        ModelForm::Arx(a) => err(func, a.equations().to_state_space()).map(|(s, _)| s),
    }
}

fn complex_array(v: &[Cplx]) -> Array {
    v.iter()
        .map(|z| {
            let mut m = Map::new();
            m.insert("re".into(), Dynamic::from(z.re));
            m.insert("im".into(), Dynamic::from(z.im));
            Dynamic::from_map(m)
        })
        .collect()
}

fn mat_array(m: &Mat) -> Dynamic {
    Dynamic::from_array(
        m.to_rows()
            .into_iter()
            .map(|r| Dynamic::from_array(floats(r)))
            .collect(),
    )
}

fn wrap(
    func: &str,
    r: Result<Inverse, invert::InvertError>,
    source: &Model,
) -> RhaiResultOf<InverseHandle> {
    err(func, r).map(|i| InverseHandle(Arc::new(i), Some(source.clone())))
}

fn forward(m: &Model, o: Opts) -> RhaiResultOf<InverseHandle> {
    let level = match o.string("level", &["state_space", "arx"])?.as_deref() {
        Some("arx") => Level::Arx,
        _ => Level::StateSpace,
    };
    let own = Owned::of(m);
    wrap("invert::forward", invert::forward(own.source(), level), m)
}

fn reversed(m: &Model, o: Opts) -> RhaiResultOf<InverseHandle> {
    let form = match o
        .string("form", &["auto", "independent", "dependent", "arx"])?
        .as_deref()
    {
        Some("independent") => ReversedForm::Independent,
        Some("dependent") => ReversedForm::Dependent,
        Some("arx") => ReversedForm::Arx,
        _ => ReversedForm::Auto,
    };
    let own = Owned::of(m);
    wrap("invert::reversed", invert::reversed(own.source(), form), m)
}

fn matrix_opt(o: &Opts, key: &str) -> RhaiResultOf<Option<Mat>> {
    match o.get(key) {
        None => Ok(None),
        Some(v) if v.is_array() => {
            super::lab_api::matrix(v, o.func(), &format!("option `{key}`")).map(Some)
        }
        Some(_) => Ok(None),
    }
}

fn lq(m: &Model, o: Opts) -> RhaiResultOf<InverseHandle> {
    // `q`, `r`: a matrix, or (r only) a number — the dimensionless effort weight
    let mut lo = invert::lq::LqOptions {
        q: matrix_opt(&o, "q")?,
        r: matrix_opt(&o, "r")?,
        ..Default::default()
    };
    if lo.r.is_none() {
        if let Some(e) = o.positive("r")? {
            lo.effort = e;
        }
    }
    if o.get("q").is_some() && lo.q.is_none() {
        return fail("invert::lq: option `q` must be a matrix (an array of n rows of n numbers)");
    }
    let max = crate::invert::lq::MAX_DELAY;
    if let Some(d) = o.int_in("max_delay", 0, max as i64)? {
        lo.max_delay = d as usize;
    }
    if let Some(v) = o.one_or_many("delays")? {
        let ok = |x: f64| (0.0..=max as f64).contains(&x);
        let d = match v.len() {
            1 => vec![v[0]; m.outputs()],
            _ => v,
        };
        if !d.iter().all(|x| ok(*x)) {
            return fail(format!(
                "invert::lq: option `delays` must be a number of samples from 0 to {max} (may \
                 be fractional), or one such number per response channel"
            ));
        }
        lo.delays = Some(d);
    }
    if let Some(f) = o.bool("fractional")? {
        lo.fractional = f;
    }
    if let Some(c) = o.string("correction", &["minimal_residual", "thesis"])? {
        lo.correction = if c == "thesis" {
            invert::lq::Correction::Thesis
        } else {
            invert::lq::Correction::MinimalResidual
        };
    }
    if let Some(v) = o.get("reference") {
        match v.clone().try_cast::<Signals>() {
            Some(s) => lo.reference = Some(s),
            None => {
                return fail(format!(
                    "invert::lq: option `reference` must be Signals (the desired responses), \
                     not {}",
                    type_of(v)
                ))
            }
        }
    }
    if let Some(c) = o.int_in("corrections", 0, 1000)? {
        lo.corrections = c as usize;
    }
    lo.target = o.positive("target")?;
    let own = Owned::of(m);
    wrap("invert::lq", invert::lq::lq(own.source(), &lo), m)
}

fn auto(models: &[Model], o: Map) -> RhaiResultOf<InverseHandle> {
    const F: &str = "invert::auto";
    let o = Opts::new(F, o, &["fallback", "reference"])?;
    let mut ao = invert::AutoOptions::default();
    if let Some(f) = o.string("fallback", &["measure", "lq", "optimal"])? {
        ao.fallback = match f.as_str() {
            "lq" => invert::Fallback::Lq,
            "optimal" => invert::Fallback::Optimal,
            _ => invert::Fallback::Measure,
        };
    }
    if let Some(v) = o.get("reference") {
        match v.clone().try_cast::<Signals>() {
            Some(s) => ao.reference = Some(s),
            None => {
                return fail(format!(
                    "{F}: option `reference` must be Signals (the desired responses), not {}",
                    type_of(v)
                ))
            }
        }
    }
    let owned: Vec<Owned> = models.iter().map(Owned::of).collect();
    let sources: Vec<Source<'_>> = owned.iter().map(|o| o.source()).collect();
    let inv = err(F, invert::auto_with(&sources, &ao))?;
    // the model the chosen inverse came from: an inverse-kind model for a direct inverse, a
    // normal one otherwise
    let direct = inv.method() == invert::Method::Direct;
    let source = models
        .iter()
        .find(|m| m.kind().is_inverse() == direct)
        .or(models.first())
        .cloned();
    Ok(InverseHandle(Arc::new(inv), source))
}

fn models_of(v: &Array) -> RhaiResultOf<Vec<Model>> {
    let mut models = Vec::with_capacity(v.len());
    for (i, x) in v.iter().enumerate() {
        match x.clone().try_cast::<Model>() {
            Some(m) => models.push(m),
            None => {
                return fail(format!(
                    "invert::auto: models[{i}] must be a Model, not {}",
                    type_of(x)
                ))
            }
        }
    }
    Ok(models)
}

fn apply(inv: &InverseHandle, desired: &Signals, o: Opts) -> RhaiResultOf<Signals> {
    let zero = match o.get("zero_response") {
        None => None,
        Some(v) => match v.clone().try_cast::<Signals>() {
            Some(s) => Some(s),
            None => {
                return fail(format!(
                    "inv.apply: option `zero_response` must be Signals (the rig's response to a \
                     zero drive), not {}",
                    type_of(v)
                ))
            }
        },
    };
    let x0 = o.initial_state("x0")?;
    err("inv.apply", inv.0.apply_from(desired, zero.as_ref(), &x0))
}

pub fn register(api: &mut Api) {
    api.engine()
        .register_type_with_name::<InverseHandle>("Inverse")
        .register_fn("to_string", |i: &mut InverseHandle| {
            format!(
                "Inverse({}: {} → {}, {}, {})",
                i.0.formulation(),
                i.0.responses().join(", "),
                i.0.drives().join(", "),
                i.0.state_space()
                    .map_or("no states".to_string(), |s| format!(
                        "{} states",
                        s.states()
                    )),
                if i.0.is_stable() {
                    "stable"
                } else {
                    "unstable"
                }
            )
        });
    register_model_analysis(api);
    register_inversions(api);
    register_lq_and_optimal(api);
    register_route_details(api);
    register_inverse_properties(api);
}

/// The model analysis methods (sec. 5.3): poles, zeros, relative order, stability, the
/// state-space form and its matrices, simulation from a state.
fn register_model_analysis(api: &mut Api) {
    api.doc(
        "method",
        "model.poles() -> [#{re, im}]",
        "The poles (eigenvalues of Φ, sec. 5.3.3), largest modulus first. An identified ARX model \
         is first combined into state space (App. B / C).",
        r#"let p = ss([[0.5, 1.0], [-0.2, 0.0]], [[0.0], [0.36]], [[1.0, 0.0]], [[0.2]], 100).poles();
assert((p[0].re - 0.25).abs() < 1e-12 && (p[0].im - 0.3708).abs() < 1e-4);"#,
    )
    .global("poles", |m: &mut Model| -> RhaiResultOf<Array> {
        let s = state_space(m, "model.poles")?;
        err("model.poles", s.poles()).map(|p| complex_array(&p))
    });
    api.doc(
        "method",
        "model.zeros() -> [#{re, im}]",
        "The transmission zeros (finite generalised eigenvalues of the system pencil, by the \
         Emami-Naeini–Van Dooren deflation; works for non-square models), largest modulus first. \
         They become the forward inverse's poles.",
        r#"// thesis sec. 7.2: zeros 0.25 ± 1.3919i
let z = ss([[0.5, 1.0], [-0.2, 0.0]], [[0.0], [0.36]], [[1.0, 0.0]], [[0.2]], 100).zeros();
assert(z.len() == 2 && (z[0].im.abs() - 1.3919).abs() < 1e-4);"#,
    )
    .global("zeros", |m: &mut Model| -> RhaiResultOf<Array> {
        let s = state_space(m, "model.zeros")?;
        err("model.zeros", s.zeros()).map(|p| complex_array(&p))
    });
    api.doc(
        "method",
        "model.relative_order() -> int",
        "The relative order m: the index of the first non-zero Markov parameter h_0 = D, \
         h_i = CΦ^{i−1}Γ (eq. 5.10–5.11) — the delay of the outputs behind the inputs.",
        r#"assert(ss([[0.5]], [[1.0]], [[1.0]], [[0.0]], 10).relative_order() == 1);
assert(ss([[0.5]], [[1.0]], [[1.0]], [[2.0]], 10).relative_order() == 0);"#,
    )
    .global("relative_order", |m: &mut Model| -> RhaiResultOf<i64> {
        let s = state_space(m, "model.relative_order")?;
        err("model.relative_order", s.relative_order()).map(|(r, _)| r as i64)
    });
    api.doc(
        "method",
        "model.is_stable() -> bool",
        "True when every pole lies strictly inside the unit circle.",
        r#"assert(ss([[0.5]], [[1.0]], [[1.0]], [[0.0]], 10).is_stable());
assert(!ss([[1.0]], [[1.0]], [[1.0]], [[0.0]], 10).is_stable());"#,
    )
    .global("is_stable", |m: &mut Model| -> RhaiResultOf<bool> {
        let s = state_space(m, "model.is_stable")?;
        err("model.is_stable", s.is_stable())
    });
    api.doc(
        "method",
        "model.state_space() -> Model",
        "The model as one MIMO state-space model of the same kind: an identified ARX model is \
         combined by App. B (no zero-lag cross terms) or App. C (with them), with as many states \
         per channel as its largest lag; a state-space model is returned as it is.",
        r#"let u = excite::random(#{channels: 2, fs: 100, duration: 30, fade: 1, seed: 5});
let y = ss([[0.5, 0.1], [0.0, 0.3]], [[1, 0], [0, 1]], [[1, 0], [0, 1]], [[0, 0], [0, 0]], 100).simulate(u);
let m = ident::arx(u, y, #{order: 1, kind: "normal"});
let s = m.state_space();
assert(s.states == 2);
assert((s.simulate(u) - m.simulate(u)).max_abs().reduce(|a, b| if a > b { a } else { b }) < 1e-9);"#,
    )
    .global("state_space", |m: &mut Model| -> RhaiResultOf<Model> {
        state_space(m, "model.state_space").map(Model::ss)
    });
    api.doc(
        "method",
        "model.matrices() -> #{phi, gamma, c, d, shift}",
        "The state-space matrices as arrays of rows, and the input shift (a forward inverse \
         reads its input `shift` samples ahead).",
        r#"let m = ss([[0.5]], [[1.0]], [[2.0]], [[0.0]], 10).matrices();
assert(m.c == [[2.0]] && m.shift == 0);"#,
    )
    .global("matrices", |m: &mut Model| -> RhaiResultOf<Map> {
        let s = state_space(m, "model.matrices")?;
        let mut out = Map::new();
        out.insert("phi".into(), mat_array(s.phi()));
        out.insert("gamma".into(), mat_array(s.gamma()));
        out.insert("c".into(), mat_array(s.c()));
        out.insert("d".into(), mat_array(s.d()));
        out.insert("shift".into(), Dynamic::from(s.shift()));
        Ok(out)
    });
    api.doc(
        "method",
        "model.simulate(u: Signals, #{x0, measured}) -> Signals",
        "As model.simulate(u), from the initial state `x0`: \"zero\" (default: from rest), \
         \"data\" (from a state built from the record itself — the inputs extended at both \
         ends by their mirror image over the model's settling time — for a record cut out of \
         a longer one), \"estimate\" with `measured` the outputs (the least-squares state over \
         the first max(10 × states, settling time) samples, as compare tools estimate it: a \
         model's fit without a start-up transient; at most 400 states) or an array of \
         numbers, one per state (state-space models; for a reversed-inverse model the state \
         at the end of the record).",
        r#"let m = ss([[0.5]], [[1.0]], [[1.0]], [[0.0]], 10);
let y = m.simulate(zeros(10, 1, 3), #{x0: [4]});
assert(y.to_array()[0] == [4.0, 2.0, 1.0]);
// a constant input from the data: the steady state (gain 2) from the first sample on, to
// the settling time's 1e-6; from rest it starts at 0
let held = m.simulate(zeros(10, 1, 50) + 1.0, #{x0: "data"});
assert((held - 2.0).max_abs()[0] < 1e-5);
assert(m.simulate(zeros(10, 1, 50) + 1.0).to_array()[0][0] == 0.0);
// the state that fits a measured response: the one it was recorded from
let y4 = m.simulate(zeros(10, 1, 20), #{x0: [4]});
let fitted = m.simulate(zeros(10, 1, 20), #{x0: "estimate", measured: y4});
assert((fitted - y4).max_abs()[0] < 1e-12);"#,
    )
    .global("simulate", |m: &mut Model, u: Signals, o: Map| {
        let o = Opts::new("model.simulate", o, &["x0", "measured"])?;
        let x0 = o.initial_state("x0")?;
        crate::progress::labelled("model.simulate", || match (&*m.0, &x0) {
            (
                ModelForm::StateSpace(s) | ModelForm::Subspace(SubspaceModel { model: s, .. }),
                InitialState::Given(_) | InitialState::Estimate(_),
            ) => {
                let x = err("model.simulate", x0.state_for(s, &u))?;
                err("model.simulate", s.simulate_from(&u, x.as_deref()))
            }
            (ModelForm::Arx(a), InitialState::Estimate(_)) => {
                // estimated for, and simulated in, the state-space form
                let (s, _) = err("model.simulate", a.equations().to_state_space())?;
                let x = err("model.simulate", x0.state_for(&s, &u))?;
                err("model.simulate", s.simulate_from(&u, x.as_deref()))
            }
            (
                ModelForm::StateSpace(s) | ModelForm::Subspace(SubspaceModel { model: s, .. }),
                InitialState::Zero,
            ) => err("model.simulate", s.simulate(&u)),
            (
                ModelForm::StateSpace(s) | ModelForm::Subspace(SubspaceModel { model: s, .. }),
                InitialState::Data,
            ) => {
                let poles = err("model.simulate", s.poles())?;
                err("model.simulate", x0.run(&u, &poles, |v| s.simulate(&v)))
            }
            (ModelForm::Arx(_), InitialState::Given(_)) => fail(
                "model.simulate: an array `x0` is a state; convert the ARX model with \
                 model.state_space() first, or use x0: \"data\"",
            ),
            (ModelForm::Arx(a), InitialState::Zero) => err("model.simulate", a.simulate(&u)),
            (ModelForm::Arx(a), InitialState::Data) => {
                let (ss, _) = err("model.simulate", a.equations().to_state_space())?;
                let poles = err("model.simulate", ss.poles())?;
                err("model.simulate", x0.run(&u, &poles, |v| a.simulate(&v)))
            }
        })
    });
}

/// The inversions of ch. 5: forward, reversed, direct, and the automatic selection of
/// fig. 5.2 / 6.4.
fn register_inversions(api: &mut Api) {
    api.doc(
        "function",
        "invert::forward(model: Model [, #{level}]) -> Inverse",
        "The forward inverse of a normal model: by default in state space (eq. 5.22–5.23, reading \
         the responses m samples ahead, m the relative order; least squares when there are more \
         responses than drives); `level: \"arx\"` inverts the difference equations (sec. 5.4.1). \
         Its poles are the model's transmission zeros, so it is often unstable.",
        r#"// thesis sec. 7.2: the forward inverse has the poles 0.25 ± 1.3919i — unstable
let m = ss([[0.5, 1.0], [-0.2, 0.0]], [[0.0], [0.36]], [[1.0, 0.0]], [[0.2]], 100);
let inv = invert::forward(m);
assert(inv.method == "forward_inverse" && !inv.is_stable());
assert((inv.poles()[0].im.abs() - 1.3919).abs() < 1e-4);"#,
    )
    .module_fn("invert", "forward", |m: Model| {
        forward(&m, Opts::empty("invert::forward"))
    });
    api.module_fn("invert", "forward", |m: Model, o: Map| {
        forward(&m, Opts::new("invert::forward", o, &["level"])?)
    });
    api.doc(
        "function",
        "invert::reversed(model: Model [, #{form}]) -> Inverse",
        "The reversed inverse of a normal model, which runs backwards in time. `form`: \
         \"independent\" (relative-order independent, eq. 5.49–5.50, needs Φ invertible), \
         \"dependent\" (eq. 5.38–5.41; exists for relative order 0), \"arx\" (the difference \
         equations solved for the latest drive, sec. 5.4.2) or \"auto\" (the default: \
         independent, else arx for an identified model, else dependent).",
        r#"// thesis sec. 7.2: the reversed inverse has the poles 0.125 ± 0.6960i — stable
let m = ss([[0.5, 1.0], [-0.2, 0.0]], [[0.0], [0.36]], [[1.0, 0.0]], [[0.2]], 100);
let inv = invert::reversed(m, #{form: "independent"});
assert(inv.is_stable() && (inv.poles()[0].im.abs() - 0.6960).abs() < 1e-4);"#,
    )
    .module_fn("invert", "reversed", |m: Model| {
        reversed(&m, Opts::empty("invert::reversed"))
    });
    api.module_fn("invert", "reversed", |m: Model, o: Map| {
        reversed(&m, Opts::new("invert::reversed", o, &["form"])?)
    });
    api.doc(
        "function",
        "invert::direct(model: Model) -> Inverse",
        "A model identified directly as an inverse (ident::arx with kind \"reversed_inverse\" or \
         \"forward_inverse\", sec. 5.7), used as it is and simulated in its difference-equation \
         form.",
        r#"let u = excite::random(#{fs: 100, duration: 30, fade: 1, seed: 6}).append(zeros(100, 1, 200));
let y = ss([[0.5]], [[1.0]], [[1.0]], [[0.5]], 100).simulate(u);
let inv = invert::direct(ident::arx(u, y, #{order: 1, kind: "reversed_inverse"}));
assert(inv.method == "direct" && inv.is_stable());
assert((inv.apply(y) - u).max_abs()[0] < 1e-9);"#,
    )
    .module_fn("invert", "direct", |m: Model| {
        let own = Owned::of(&m);
        wrap("invert::direct", invert::direct(own.source()), &m)
    });
    api.doc(
        "function",
        "invert::auto(models: Model | [Model] [, #{fallback, reference}]) -> Inverse",
        "The selection of fig. 5.2 / 6.4, over the models in the order given: a directly \
         identified inverse is used if stable; a normal model is combined into state space and \
         inverted to a forward inverse if its transmission zeros are stable, otherwise to a \
         reversed inverse. The first stable inverse wins; `inv.trace` says what was tried and \
         why. When none is stable it falls back, around the last normal model, to the LQ \
         servo-controller of App. D and the optimal inverse (both with their defaults): \
         `fallback: \"measure\"` (default) applies each to `reference` (the desired responses; \
         default a test record the model makes from seeded flat random drives), simulates the \
         drives through the model and keeps the one with the smaller largest η, the trace giving \
         both; `\"lq\"` is the thesis' route, `\"optimal\"` the optimisation only.",
        r#"// thesis sec. 7.3.1: the reversed inverse is stable, the forward one is not
let phi = [[0, -0.7, 0, -0.2], [1, 1.3, 0, 0.1], [0, 0.4, 0, -0.05], [0, -0.1, 1, 0.3]];
let gamma = [[0.3, 0.1], [-0.05, -0.3], [0.1, 0.8], [0.3, -0.6]];
let m = ss(phi, gamma, [[0, 1, 0, 0], [0, 0, 0, 1]], [[0, 0], [0, 0]], 100);
let inv = invert::auto(m);
assert(inv.method == "reversed_inverse");
assert(inv.trace.len() >= 3);
// sec. 7.3.3: neither inverse is stable; the fallbacks are measured against each other
let nmp = ss(phi, [[0.3, 0.1], [-0.05, -0.3], [0.1, 0.2], [0.3, -0.6]],
             [[0, 1, 0, 0], [0, 0, 0, 1]], [[0, 0], [0, 0]], 100);
assert(invert::auto(nmp).method == "optimal");
assert(invert::auto(nmp, #{fallback: "lq"}).method == "lq_servo");"#,
    )
    .module_fn("invert", "auto", |m: Model| auto(&[m], Map::new()));
    api.module_fn("invert", "auto", |m: Model, o: Map| auto(&[m], o));
    api.module_fn("invert", "auto", |v: Array| {
        auto(&models_of(&v)?, Map::new())
    });
    api.module_fn("invert", "auto", |v: Array, o: Map| {
        auto(&models_of(&v)?, o)
    });
}

/// The routes for models no classical inverse suits: the LQ servo-controller (sec. 5.8,
/// App. D) and the optimal drive over the whole record.
fn register_lq_and_optimal(api: &mut Api) {
    api.doc(
        "function",
        "invert::lq(model: Model [, #{r, q, max_delay, delays, fractional, reference, corrections, correction, target}]) -> Inverse",
        "The LQ optimal servo-controller route (sec. 5.8, App. D) for a normal model with as many \
         drives as responses: the model in closed loop with an integrating LQ servo, the desired \
         responses as reference, advanced by the loop's delay, and the drives corrected on the \
         model. `r`: the dimensionless drive-effort weight (default 1; smaller tracks harder with \
         larger drives) or an m×m matrix; `q`: an n×n state weight (default CᵀC); `max_delay` \
         (samples, default 20) or `delays` (one number, or one per channel; fractional ones are \
         taken); `fractional` (default true: the delay curve's minimum is interpolated between \
         samples and the reference advanced by a windowed-sinc interpolator; false: whole \
         samples, as sec. 5.8.4 prints it); `reference`: the signals to estimate the delays on \
         (give the desired responses; default a seeded white probe); `corrections` (default 2), \
         `target` (stop once η ≤ target %) and `correction`: \"minimal_residual\" (default: the \
         drives plus the combination of the last two corrections' per-drive parts that \
         minimises Σ η² on the model, so the error never grows; 2m response-sized records kept) \
         or \"thesis\" (sec. 5.8.3 as printed, u + T(e), halved down to 1/8 when it would not \
         lower the error). On sec. 7.5 at 40 Hz the two refinements take table 7.2 from \
         19.3 / 7.6 → 3.7 / 1.8 → 0.82 / 0.83 % to 9.2 / 4.8 → 1.3 / 1.6 → 0.61 / 0.53 %.",
        r#"// thesis sec. 7.3.3: both inverses are unstable
let phi = [[0, -0.7, 0, -0.2], [1, 1.3, 0, 0.1], [0, 0.4, 0, -0.05], [0, -0.1, 1, 0.3]];
let gamma = [[0.3, 0.1], [-0.05, -0.3], [0.1, 0.2], [0.3, -0.6]];
let m = ss(phi, gamma, [[0, 1, 0, 0], [0, 0, 0, 1]], [[0, 0], [0, 0]], 100);
let inv = invert::lq(m, #{corrections: 3});
assert(inv.method == "lq_servo" && inv.is_stable());
let s = inv.servo();
assert(s.riccati_residual < 1e-10 && s.delays.len() == 2);"#,
    )
    .module_fn("invert", "lq", |m: Model| lq(&m, Opts::empty("invert::lq")));
    api.module_fn("invert", "lq", |m: Model, o: Map| {
        let o = Opts::new(
            "invert::lq",
            o,
            &[
                "r",
                "q",
                "max_delay",
                "delays",
                "fractional",
                "reference",
                "corrections",
                "correction",
                "target",
            ],
        )?;
        lq(&m, o)
    });
    api.doc(
        "function",
        "invert::optimal(model: Model [, #{lambda, mu, weights, bounds, tol, max_cg, precondition, noise}]) -> Inverse",
        "The drive over the whole record minimising ‖W(y_d − G u)‖² + λ‖u‖² + μ‖Δu‖² with G the \
         stable normal `model` (beyond the thesis: no stable inverse needed — non-minimum-phase, \
         D ≠ 0, more responses than drives). `lambda` (default 1e-6) and `mu` (0) relative to \
         the largest eigenvalue of GᵀW²G; `lambda: \"auto\"` chooses λ for every solve by the \
         discrepancy principle — the λ whose drive leaves the misfit the responses' noise alone \
         would leave, so that noise is not inverted into the drive — for the noise `noise` (RMS \
         per response, in their units; for an identified model its one-step residuals' RMS by \
         default; the spectrum is decomposed on at most 4096 lines), and inv.optimal_drives says \
         which λ it chose; `noise` without `lambda` means \"auto\". Without either, λ = 1e-6: \
         the residuals of a model that does not fit the rig (a nonlinear one) are model error, \
         not noise, and the discrepancy principle then over-smooths — on the suspension rig of \
         scripts/beyond_optimal the norm-optimal campaign stalled at η 6.8 % instead of reaching \
         1 %. `weights` W per response; `bounds` [lo, hi] for every \
         drive or one pair per drive; solved matrix-free by conjugate gradients (projected \
         gradient with bounds) to `tol` (1e-6) in at most `max_cg` (1000) iterations, G·v a \
         simulation and Gᵀe the time-reversed adjoint — for an identified model in its own \
         difference equations (cost ∝ its coefficients per sample, not states²). The CG is \
         preconditioned by the inverse of the normal equations' circulant symbol \
         HᴴW²H + λ + μ|1 − e^(−jω)|², kept Hermitian-packed on a grid refined until it \
         interpolates to 5 % (at most the drives' own size; a grid held below what the \
         slowest pole asks is said in iterate's trace), with the record's last samples rescaled \
         by their share of the impulse energy (`precondition: false` gives plain CG). \
         `max_cg: 0` is the circulant solve: no CG over the record, u = S⁻¹GᵀW²y_d (the \
         frequency-domain optimal drive, the adjoint taken over a lead-in at rest and the \
         record) and then the exact solve on a window at each end of the record (the slowest \
         pole's decay), so that a lightly damped rig's drive ends as the exact one does — one \
         adjoint product and CG on the ends only: the way to norm-optimal ILC at lab size (not \
         with `bounds`). Memory: the desired responses and about five records more for CG; the \
         circulant solve works in one buffer grown from the desired responses' copy to the \
         drives' spectra, two records at most. Progress per iteration as `invert::optimal`. In iterate() it is norm-optimal ILC; with `bounds`, \
         each correction is solved so that the corrected drive keeps within them.",
        r#"// sec. 7.5: both classical inverses are unstable
let plant = c2d([[0, 1, 0, 0], [-1100, -25, 300, 10], [0, 0, 0, 1], [150, 5, -200, -30]],
                [[0, 0], [1, 0], [0, 0], [0, 1]], [[1000, 0, 0, 0], [0, 0, 1000, 0]],
                [[0.1, 0.2], [0.3, 0.4]], 100);
let f = excite::random(#{channels: 2, fs: 100, duration: 20, band: [0.1, 5], rms: 10, fade: 2, seed: 5});
let desired = plant.simulate(f);
let inv = invert::optimal(plant, #{lambda: 1e-10, tol: 1e-8, max_cg: 2000});
assert(inv.method == "optimal");
let y = plant.simulate(inv.apply(desired));
assert(metrics::eta(desired, y)[0] < 1.0 && metrics::eta(desired, y)[1] < 1.0);
// the circulant solve (max_cg: 0): the CG solve's drive
let c = invert::optimal(plant, #{max_cg: 0}).apply(desired);
let u = invert::optimal(plant).apply(desired);
let e = metrics::eta(u.slice(2, 18), c.slice(2, 18));
assert(e[0] < 0.1 && e[1] < 0.1);   // per cent, between the first and last 2 s
let msg = "";
try { invert::optimal(plant, #{max_cg: 0, bounds: [-5, 5]}); } catch (x) { msg = x; }
assert(msg.contains("give max_cg ≥ 1"));
let capped = invert::optimal(plant, #{bounds: [-5, 5]}).apply(desired);
assert(capped.max_abs()[0] <= 5.0 && capped.max_abs()[1] <= 5.0);
// plain CG reaches the same residual, in many more iterations
let plain = invert::optimal(plant, #{precondition: false, max_cg: 5000}).optimal_drives(desired);
let fast = invert::optimal(plant).optimal_drives(desired);
assert(fast.iterations < plain.iterations && plain.residual <= 1e-6);
// measured responses with 1 % noise: λ from the noise, not by hand
let noisy = desired + excite::random(#{channels: 2, fs: 100, duration: 20, rms: 0.01 * desired.rms()[0], seed: 6});
let chosen = invert::optimal(plant, #{lambda: "auto", noise: 0.01 * desired.rms()[0]}).optimal_drives(noisy);
assert(chosen.lambda > 1e-6 && chosen.lambda < 1.0);
let wild = invert::optimal(plant, #{lambda: 1e-10}).apply(noisy);
assert(metrics::eta(f, chosen.drives)[0] < metrics::eta(f, wild)[0]);"#,
    );
    let optimal = |m: Model, o: Map| -> RhaiResultOf<InverseHandle> {
        const F: &str = "invert::optimal";
        let o = Opts::new(
            F,
            o,
            &[
                "lambda",
                "mu",
                "weights",
                "bounds",
                "tol",
                "max_cg",
                "precondition",
                "noise",
            ],
        )?;
        let d = invert::optimal::OptimalOptions::default();
        // λ: a number; "auto" (the discrepancy principle for the responses' noise, given as
        // `noise` or, for an identified model, its one-step residuals' RMS), also when only
        // `noise` is given; or, not given, the fixed default (an identified model's residuals
        // are no noise estimate on a rig they do not fit: see the doc)
        let auto = o.is_auto("lambda")?.unwrap_or(o.get("noise").is_some());
        let noise = match (auto, o.one_or_many("noise")?, &*m.0) {
            (false, Some(_), _) => {
                return fail(format!(
                    "{F}: option `noise` is for `lambda: \"auto\"` (the discrepancy \
                     principle); give lambda: \"auto\" or leave noise out"
                ))
            }
            (false, None, _) => Vec::new(),
            (true, Some(n), _) => n,
            (true, None, ModelForm::Arx(a)) => err(F, a.residuals())?.rms(),
            (true, None, ModelForm::Subspace(sm)) => err(F, sm.residuals())?.rms(),
            (true, None, ModelForm::StateSpace(_)) => {
                return fail(format!(
                    "{F}: `lambda: \"auto\"` needs the responses' noise: give `noise` (RMS per \
                     response, in their units), or invert an identified model, whose residuals \
                     estimate it"
                ))
            }
        };
        let bounds = match o.get("bounds") {
            None => Vec::new(),
            Some(v) => {
                let rows = super::options::rows_of_numbers(v, F, "option `bounds`")
                    .or_else(|_| o.numbers("bounds").map(|x| vec![x.unwrap_or_default()]))?;
                let mut b = Vec::with_capacity(rows.len());
                for r in rows {
                    if r.len() != 2 {
                        return fail(format!(
                            "{F}: option `bounds` must be [lo, hi] or one [lo, hi] per drive"
                        ));
                    }
                    b.push((r[0], r[1]));
                }
                b
            }
        };
        let oo = invert::optimal::OptimalOptions {
            lambda: if auto {
                0.0
            } else {
                o.f64_in("lambda", 0.0, 1e6)?.unwrap_or(d.lambda)
            },
            mu: o.f64_in("mu", 0.0, 1e6)?.unwrap_or(d.mu),
            weights: o.one_or_many("weights")?.unwrap_or(d.weights),
            bounds,
            tol: o.f64_in("tol", 1e-15, 0.5)?.unwrap_or(d.tol),
            max_cg: o
                .int_in("max_cg", 0, 10_000_000)?
                .map_or(d.max_cg, |v| v as usize),
            precondition: o.bool("precondition")?.unwrap_or(d.precondition),
            noise,
        };
        // an identified model keeps its difference equations: G and Gᵀ run in that form
        let inv = match &*m.0 {
            ModelForm::Arx(a) => err(
                F,
                invert::optimal::OptimalInverse::from_arx(&a.equations(), &oo),
            )?,
            ModelForm::StateSpace(s) | ModelForm::Subspace(SubspaceModel { model: s, .. }) => {
                err(F, invert::optimal::OptimalInverse::new(s, &oo))?
            }
        };
        let trace = if inv.options.noise.is_empty() {
            Vec::new()
        } else {
            vec![format!(
                "λ chosen for every solve by the discrepancy principle for response noise RMS \
                 {}{}{}",
                inv.options
                    .noise
                    .iter()
                    .map(|v| format!("{v:.3e}"))
                    .collect::<Vec<_>>()
                    .join(", "),
                if o.get("noise").is_none() {
                    " (the identified model's one-step residuals)"
                } else {
                    ""
                },
                ""
            )]
        };
        Ok(InverseHandle(
            Arc::new(Inverse::from_optimal(inv, trace)),
            Some(m.clone()),
        ))
    };
    api.module_fn("invert", "optimal", move |m: Model| optimal(m, Map::new()));
    api.module_fn("invert", "optimal", optimal);
}

/// What the LQ and optimal routes can tell beyond their drives: the servo design, the
/// drives with η per stage, the optimal solve.
fn register_route_details(api: &mut Api) {
    api.doc(
        "method",
        "inv.servo() -> #{delays, delay_sse, correction, k1, k2, k_hat, p, riccati_residual, riccati_steps}",
        "The design of an LQ servo inverse: the loop delay per channel (samples, fractional: the \
         minimum of the curve interpolated) and the sum of squared errors for every whole delay \
         tried (fig. 7.15), the correction law (\"minimal_residual\" or \"thesis\"), the gains K1, K2 (eq. D.53) and K̂ (D.38), the \
         Riccati solution P of D.52 with its relative residual and doubling steps.",
        r#"let inv = invert::lq(ss([[0.5]], [[1.0]], [[1.0]], [[0.0]], 10), #{max_delay: 5});
let s = inv.servo();
assert(s.delay_sse[0].len() == 6 && s.k1.len() == 1);"#,
    )
    .global("servo", |i: &mut InverseHandle| -> RhaiResultOf<Map> {
        let Realisation::Servo(s) = i.0.realisation() else {
            return fail(format!(
                "inv.servo: this is a {} inverse, not the LQ servo route",
                i.0.method().name()
            ));
        };
        let d = s.design();
        let mut out = Map::new();
        out.insert(
            "delays".into(),
            Dynamic::from_array(
                s.delays().iter().map(|v| Dynamic::from(*v)).collect(),
            ),
        );
        out.insert(
            "delay_sse".into(),
            Dynamic::from_array(
                s.delay_curves()
                    .iter()
                    .map(|c| Dynamic::from_array(floats(c.clone())))
                    .collect(),
            ),
        );
        out.insert("correction".into(), s.correction().name().into());
        out.insert("k1".into(), mat_array(&d.k1));
        out.insert("k2".into(), mat_array(&d.k2));
        out.insert("k_hat".into(), mat_array(&d.k_hat));
        out.insert("p".into(), mat_array(&d.riccati.p));
        out.insert("riccati_residual".into(), Dynamic::from(d.riccati.residual));
        out.insert(
            "riccati_steps".into(),
            Dynamic::from(d.riccati.iterations as i64),
        );
        Ok(out)
    });
    api.doc(
        "method",
        "inv.servo_drives(desired: Signals) -> #{drives, eta}",
        "The LQ servo route's drives for `desired` with η (%) per channel of the model's \
         response after the LQ drives and after every accepted correction (table 7.2).",
        r#"let m = ss([[0.5]], [[1.0]], [[1.0]], [[0.0]], 100);
let y = m.simulate(excite::random(#{fs: 100, duration: 10, band: [0, 10], fade: 1, seed: 8}));
let out = invert::lq(m, #{reference: y}).servo_drives(y);
assert(out.eta.len() >= 2 && out.eta[out.eta.len() - 1][0] < out.eta[0][0]);"#,
    )
    .global(
        "servo_drives",
        |i: &mut InverseHandle, d: Signals| -> RhaiResultOf<Map> {
            let Realisation::Servo(s) = i.0.realisation() else {
                return fail(format!(
                    "inv.servo_drives: this is a {} inverse, not the LQ servo route",
                    i.0.method().name()
                ));
            };
            let (u, h) = err("inv.servo_drives", s.drives(&d))?;
            let mut out = Map::new();
            out.insert("drives".into(), Dynamic::from(u));
            out.insert(
                "eta".into(),
                Dynamic::from_array(
                    h.into_iter()
                        .map(|e| Dynamic::from_array(floats(e)))
                        .collect(),
                ),
            );
            Ok(out)
        },
    );
    api.doc(
        "method",
        "inv.optimal_drives(desired: Signals) -> #{drives, iterations, residual, lambda}",
        "The optimal inverse's drives for `desired` with how the solve went: the products with \
         GᵀW²G used (CG iterations, or the active-set method's products with bounds), the \
         relative residual ‖b − A u‖ / ‖b‖ (with bounds: the relative projected gradient, the \
         KKT measure) it stopped at, and the relative λ it used (the one chosen, with \
         `lambda: \"auto\"`).",
        r#"let m = ss([[0.5]], [[1.0]], [[1.0]], [[0.0]], 100);
let y = m.simulate(excite::random(#{fs: 100, duration: 10, band: [0, 10], fade: 1, seed: 8}));
let out = invert::optimal(m, #{tol: 1e-8}).optimal_drives(y);
assert(out.residual <= 1e-8 && out.iterations < 50);
assert(metrics::eta(y, m.simulate(out.drives))[0] < 0.1);"#,
    )
    .global(
        "optimal_drives",
        |i: &mut InverseHandle, d: Signals| -> RhaiResultOf<Map> {
            let Realisation::Optimal(o) = i.0.realisation() else {
                return fail(format!(
                    "inv.optimal_drives: this is a {} inverse, not the optimal one",
                    i.0.method().name()
                ));
            };
            let (u, solve) = err("inv.optimal_drives", o.drives_for(&d))?;
            let mut out = Map::new();
            out.insert("drives".into(), Dynamic::from(u));
            out.insert("iterations".into(), Dynamic::from(solve.iterations as i64));
            out.insert("residual".into(), Dynamic::from(solve.residual));
            out.insert("lambda".into(), Dynamic::from(solve.lambda));
            Ok(out)
        },
    );
}

/// What every inverse says of itself, and applying it (the linear solution, sec. 6.4.1).
fn register_inverse_properties(api: &mut Api) {
    api.doc(
        "property",
        "inv.method -> string",
        "\"forward_inverse\", \"reversed_inverse\" (converted from a normal model), \"direct\", \
         \"lq_servo\", \"frf\" or \"optimal\".",
        r#"let inv = invert::forward(ss([[0.5]], [[1.0]], [[1.0]], [[1.0]], 10));
assert(inv.method == "forward_inverse");"#,
    )
    .getter("method", |i: &mut InverseHandle| {
        i.0.method().name().to_string()
    });
    api.doc(
        "property",
        "inv.formulation -> string",
        "The formulation with its equation numbers, e.g. \"forward inverse (eq. 5.22–5.23), \
         relative order m = 1\".",
        r#"let inv = invert::forward(ss([[0.5]], [[1.0]], [[1.0]], [[0.0]], 10));
assert(inv.formulation.contains("m = 1"));"#,
    )
    .getter("formulation", |i: &mut InverseHandle| {
        i.0.formulation().to_string()
    });
    api.doc(
        "property",
        "inv.trace -> [string]",
        "What was tried, the deciding poles and zeros, and why this inverse was chosen.",
        r#"let inv = invert::auto(ss([[0.5]], [[1.0]], [[1.0]], [[1.0]], 10));
assert(inv.trace[inv.trace.len() - 1].contains("chose"));"#,
    )
    .getter("trace", |i: &mut InverseHandle| -> Array {
        i.0.trace()
            .iter()
            .map(|s| Dynamic::from(s.clone()))
            .collect()
    });
    api.doc(
        "method",
        "inv.poles() -> [#{re, im}]",
        "The inverse's poles, largest modulus first.",
        r#"let inv = invert::forward(ss([[0.5]], [[1.0]], [[1.0]], [[1.0]], 10));
assert((inv.poles()[0].re + 0.5).abs() < 1e-12);   // Φ − ΓD⁻¹C = 0.5 − 1"#,
    )
    .global("poles", |i: &mut InverseHandle| complex_array(i.0.poles()));
    api.doc(
        "method",
        "inv.is_stable() -> bool",
        "True when every pole of the inverse lies strictly inside the unit circle; only a stable \
         inverse can be applied.",
        r#"assert(invert::forward(ss([[0.5]], [[1.0]], [[1.0]], [[1.0]], 10)).is_stable());"#,
    )
    .global("is_stable", |i: &mut InverseHandle| i.0.is_stable());
    api.doc(
        "method",
        "inv.model() -> Model",
        "The inverse as a state-space model (kind forward_inverse or reversed_inverse), e.g. for \
         model.matrices().",
        r#"let inv = invert::forward(ss([[0.5]], [[1.0]], [[1.0]], [[0.0]], 10));
assert(inv.model().kind == "forward_inverse" && inv.model().matrices().shift == 1);"#,
    )
    .global("model", |i: &mut InverseHandle| match i.0.state_space() {
        Some(s) => Ok(Model::ss(s.clone())),
        None => fail(
            "inv.model: the FRF inverse has no state-space model; use inv.frf() for its \
             frequency response",
        ),
    });
    api.doc(
        "method",
        "inv.source() -> Model or ()",
        "The model this inverse was made from — the normal model of a forward, reversed, LQ or \
         optimal inverse, the inverse-kind model of a direct one — or () for an FRF inverse, \
         which uses none (the campaign reports this model).",
        r#"let m = ss([[0.5]], [[1.0]], [[1.0]], [[1.0]], 100);
assert(invert::forward(m).source().kind == "normal");
let u = excite::random(#{fs: 100, duration: 20, seed: 1});
assert(invert::frf(u, m.simulate(u), #{nfft: 256}).source() == ());"#,
    )
    .global("source", |i: &mut InverseHandle| -> Dynamic {
        i.1.clone().map_or(Dynamic::UNIT, Dynamic::from)
    });
    api.doc(
        "method",
        "inv.apply(desired: Signals [, #{zero_response, x0, measured}]) -> Signals",
        "The drives for the desired responses — the linear solution (sec. 6.4.1) — aligned in \
         time with them. `zero_response`: the rig's response to a zero drive; its per-channel \
         mean (the rig's initial condition) is taken off the desired responses first. `x0`: \
         where the inverse's recursion starts — \"zero\" (default: from rest, as the rig \
         starts, the start for drives), \"data\" (from a state built from the record itself: \
         the record extended at both ends by its mirror image over the inverse's settling \
         time — the start for load reconstruction from a measured record with non-zero means, \
         where a zero start is a step that a slow pole stretches into a long transient), \
         \"estimate\" with `measured` the drives when they are known (checking an inverse on \
         identification data: the least-squares state over the first stretch, as compare \
         tools estimate it) or an array, one value per state of inv.model(). An unstable \
         inverse is refused.",
        r#"let m = ss([[0.5]], [[1.0]], [[1.0]], [[0.0]], 100);
let u = excite::random(#{fs: 100, duration: 10, fade: 1, seed: 7});
let y = m.simulate(u);
let drive = invert::auto(m).apply(y);
assert((drive - u).slice(0.0, 9.9).max_abs()[0] < 1e-9);
let offset = zeros(100, 1, 50) + 2.0;
let again = invert::auto(m).apply(y + 2.0, #{zero_response: offset});
assert((again - u).slice(0.0, 9.9).max_abs()[0] < 1e-9);
// load reconstruction from a record cut out of a longer one, with a static preload: the
// model's zero at 0.98 is its inverse's pole, which turns a start from rest into a transient
let g = ss([[0.5]], [[1.0]], [[-0.48]], [[1.0]], 100);
let force = excite::random(#{fs: 100, duration: 40, band: [0.5, 5], seed: 8}) + 20.0;
let rec = g.simulate(force).slice(20.0, 40.0);
let inv = invert::forward(g);
let from_rest = inv.apply(rec);
let from_data = inv.apply(rec, #{x0: "data"});
let truth = force.slice(20.0, 40.0);
assert(metrics::eta(truth, from_data)[0] < 0.5 * metrics::eta(truth, from_rest)[0]);
// with the drives known, the estimated state reconstructs them exactly
let checked = inv.apply(rec, #{x0: "estimate", measured: truth});
assert((checked - truth).max_abs()[0] < 1e-8);"#,
    )
    .global("apply", |i: &mut InverseHandle, d: Signals| {
        apply(i, &d, Opts::empty("inv.apply"))
    });
    api.global("apply", |i: &mut InverseHandle, d: Signals, o: Map| {
        apply(
            i,
            &d,
            Opts::new("inv.apply", o, &["zero_response", "x0", "measured"])?,
        )
    });
}

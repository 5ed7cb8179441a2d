//! The Rhai host — the only module that knows Rhai. It builds a sandboxed engine for one campaign
//! run, registers the script API with its documentation, embeds the `stdlib/`
//! modules, resolves `import`s inside the campaign root, and renders script errors with
//! `file:line:col`, the source line, a caret and the call chain.

pub mod api;
pub mod errors;
pub mod names;
pub mod options;
pub mod resolver;
pub mod session;
pub mod stdlib;

mod dsp_api;
mod edit_api;
mod excite_api;
mod fdomain_api;
mod ident_api;
mod invert_api;
mod io_api;
mod iterate_api;
pub(crate) mod lab_api;
mod limits_api;
mod metrics_api;
mod report_api;
pub(crate) mod signals_api;

use errors::ScriptError;
use rhai::{Dynamic, Engine, EvalAltResult, Map, NativeCallContext, Position, Scope};
use session::Session;
use std::rc::Rc;

pub use api::ApiDoc;

/// The result of a script-facing function.
pub type RhaiResultOf<T> = Result<T, Box<EvalAltResult>>;

/// Sandbox limits of one engine.
#[derive(Debug, Clone, PartialEq)]
pub struct Limits {
    /// Maximum number of script operations (a runaway `loop {}` stops here).
    pub max_operations: u64,
    /// Maximum function call depth.
    pub max_call_levels: usize,
    /// Maximum length of a string, in bytes.
    pub max_string_size: usize,
    /// Maximum number of elements in an array.
    pub max_array_size: usize,
    /// Maximum number of entries in an object map.
    pub max_map_size: usize,
}

impl Default for Limits {
    fn default() -> Self {
        Limits {
            max_operations: 50_000_000,
            max_call_levels: 64,
            max_string_size: 1 << 24,
            max_array_size: 1 << 20,
            max_map_size: 1 << 16,
        }
    }
}

/// A runtime error with no position; the engine stamps the call site.
pub fn fail<T>(msg: impl Into<String>) -> RhaiResultOf<T> {
    Err(Box::new(EvalAltResult::ErrorRuntime(
        Dynamic::from(msg.into()),
        Position::NONE,
    )))
}

/// `file:line:col` of a native call.
pub fn call_site(ctx: &NativeCallContext, script: &str) -> String {
    let pos = ctx.call_position();
    let src = ctx.call_source().unwrap_or(script);
    match (pos.line(), pos.position()) {
        (Some(l), Some(c)) => format!("{src}:{l}:{c}"),
        (Some(l), None) => format!("{src}:{l}"),
        _ => src.to_string(),
    }
}

/// Builds the sandboxed engine for `session`, with the whole script API and module resolution.
/// Returns the engine and the documentation of every script-facing function.
pub fn build_engine(
    session: Rc<Session>,
    limits: &Limits,
    sources: resolver::SourceMap,
) -> (Engine, Vec<ApiDoc>) {
    let mut engine = Engine::new();
    engine
        .set_max_operations(limits.max_operations)
        .set_max_call_levels(limits.max_call_levels)
        .set_max_string_size(limits.max_string_size)
        .set_max_array_size(limits.max_array_size)
        .set_max_map_size(limits.max_map_size)
        .set_max_expr_depths(128, 64)
        .set_max_modules(256)
        .set_strict_variables(true)
        .set_fail_on_invalid_map_property(true);
    engine.disable_symbol("eval");
    // the run's wall-clock limit also stops script code that makes no native call
    engine.on_progress(|ops| {
        if ops % 4096 == 0 {
            if let Err(m) = crate::budget::check_time("the script's next step") {
                return Some(Dynamic::from(m));
            }
        }
        None
    });
    let s = session.clone();
    engine.on_print(move |text| s.output("print", text));
    let s = session.clone();
    engine.on_debug(move |text, src, pos| {
        let at = match (src, pos.line()) {
            (Some(src), Some(l)) => format!("[{src}:{l}] "),
            (None, Some(l)) => format!("[{}:{l}] ", s.script_name),
            _ => String::new(),
        };
        s.output("debug", &format!("{at}{text}"))
    });
    engine.set_module_resolver(resolver::CampaignResolver::new(session.clone(), sources));
    let mut reg = api::Api::new(&mut engine);
    signals_api::register(&mut reg);
    io_api::register(&mut reg, &session);
    excite_api::register(&mut reg, &session);
    dsp_api::register(&mut reg);
    edit_api::register(&mut reg, &session);
    lab_api::register(&mut reg, &session);
    limits_api::register(&mut reg);
    ident_api::register(&mut reg, &session);
    invert_api::register(&mut reg);
    fdomain_api::register(&mut reg, &session);
    metrics_api::register(&mut reg);
    iterate_api::register(&mut reg, &session);
    report_api::register(&mut reg, &session);
    api::register_checks(&mut reg, &session);
    register_params(reg.engine());
    let docs = reg.finish();
    (engine, docs)
}

/// Compiles and runs campaign `name` (its `text`) in `session`'s sandbox, with `params` as the
/// script's constant `params` map. The engine is gone when this returns, so the session's records
/// are complete. `Err` is the rendered script error (`file:line:col`, source line, call chain).
pub fn run_campaign(
    session: Rc<Session>,
    limits: &Limits,
    name: &str,
    text: &str,
    params: &[(String, String)],
) -> Result<(), ScriptError> {
    let sources: resolver::SourceMap = Default::default();
    sources
        .borrow_mut()
        .insert(name.to_string(), text.to_string());
    // the core's progress (the optimal solve, …) goes where the session's goes
    let to = session.clone();
    let _progress = crate::progress::install(Rc::new(move |what: &str, done, total| {
        to.progress(what, done, total)
    }));
    // and the core's news (one line per iteration of the drive loop) is printed as it happens
    let to = session.clone();
    let _notes = crate::progress::install_notes(Rc::new(move |what: &str, text: &str| {
        to.output("print", &format!("{what}: {text}"))
    }));
    let armed = session.clone();
    let (engine, docs) = build_engine(session, limits, sources.clone());
    let mut scope = Scope::new();
    scope.push_constant("params", Dynamic::from(Params(Rc::new(params_map(params)))));
    let mut ast = engine
        .compile_with_scope(&scope, text)
        .map_err(|e| errors::render(&e.into(), name, &sources, limits.max_operations, None))?;
    ast.set_source(name);
    // a misspelt function fails here, before anything is played, not when the script reaches it
    let known = names::Known::for_script(&engine, &ast).with_docs(&docs);
    unresolved(&known, &ast, name, &sources)?;
    let result = engine
        .run_ast_with_scope(&mut scope, &ast)
        .map(|_| ())
        .map_err(|e| errors::render(&e, name, &sources, limits.max_operations, Some(&known)));
    // a campaign that stopped early: the report of what it had (report::on_error)
    if let (Err(e), Some(p)) = (&result, armed.take_pending_report()) {
        let why = match &e.location {
            Some(at) => format!("{} (at {at})", e.message),
            None => e.message.clone(),
        };
        match report_api::write_pending(&armed, &p, &why) {
            Ok(md) => armed.output("report", &format!("the report of what there is: {md}")),
            Err(m) => armed.output("report", &format!("no report of what there is: {m}")),
        }
    }
    result
}

/// The calls of `ast` that resolve to nothing, as one error naming each with its place.
fn unresolved(
    known: &names::Known,
    ast: &rhai::AST,
    name: &str,
    sources: &resolver::SourceMap,
) -> Result<(), ScriptError> {
    let unknown = names::unknown_calls(known, ast);
    if unknown.is_empty() {
        return Ok(());
    }
    let found: Vec<(String, rhai::Position)> = unknown
        .into_iter()
        .map(|u| {
            (
                format!(
                    "{} (nothing was run; `reverso api` lists every function)",
                    u.message
                ),
                u.pos,
            )
        })
        .collect();
    Err(errors::render_all(&found, name, sources))
}

/// Compiles campaign `name` (its `text`) without running it; `Err` is the rendered error.
pub fn check_campaign(
    session: Rc<Session>,
    limits: &Limits,
    name: &str,
    text: &str,
) -> Result<(), ScriptError> {
    let sources: resolver::SourceMap = Default::default();
    sources
        .borrow_mut()
        .insert(name.to_string(), text.to_string());
    let (engine, _) = build_engine(session, limits, sources.clone());
    let mut scope = Scope::new();
    scope.push_constant("params", Dynamic::from_map(Map::new()));
    match engine.compile_with_scope(&scope, text) {
        Ok(ast) => unresolved(
            &names::Known::for_script(&engine, &ast),
            &ast,
            name,
            &sources,
        ),
        Err(e) => Err(errors::render(
            &e.into(),
            name,
            &sources,
            limits.max_operations,
            None,
        )),
    }
}

/// The documentation of every script-facing function (what `reverso api` shows).
pub fn api_docs(session: Rc<Session>) -> Vec<ApiDoc> {
    build_engine(session, &Limits::default(), Default::default()).1
}

/// A value given with `--set KEY=VALUE`: numbers parse as numbers, `true`/`false` as booleans,
/// anything else is text.
#[derive(Debug, Clone, PartialEq)]
pub enum Param {
    /// A whole number.
    Int(i64),
    /// Any other number.
    Float(f64),
    /// `true` or `false`.
    Bool(bool),
    /// Anything else.
    Text(String),
}

impl Param {
    /// Parses one `--set` value.
    pub fn parse(v: &str) -> Param {
        if let Ok(i) = v.parse::<i64>() {
            Param::Int(i)
        } else if let Ok(f) = v.parse::<f64>() {
            Param::Float(f)
        } else if v == "true" || v == "false" {
            Param::Bool(v == "true")
        } else {
            Param::Text(v.to_string())
        }
    }
}

/// The campaign's `params` (`--set KEY=VALUE`, typed as `Param::parse` reads them): `params.x`
/// and `params["x"]` read a value, and a key that was not given is an error that says how to
/// give it (a script must not go on with `()` for a forgotten setting); `"x" in params`,
/// `params.keys()` and `params.len()` ask what was given. Cloned in O(1).
#[derive(Clone)]
pub struct Params(Rc<Map>);

fn register_params(engine: &mut Engine) {
    engine
        .register_type_with_name::<Params>("Params")
        .register_indexer_get(|p: &mut Params, key: &str| -> RhaiResultOf<Dynamic> {
            match p.0.get(key) {
                Some(v) => Ok(v.clone()),
                None => {
                    let mut given: Vec<String> = p.0.keys().map(|k| k.to_string()).collect();
                    given.sort();
                    Err(format!(
                        "params has no `{key}`: give it on the command line, e.g. `reverso run \
                         <campaign> --set {key}=…`{}; a script that has a default for it asks \
                         first: if \"{key}\" in params {{ params.{key} }} else {{ … }}",
                        if given.is_empty() {
                            " (no --set was given)".to_string()
                        } else {
                            format!(" (given: {})", given.join(", "))
                        }
                    )
                    .into())
                }
            }
        })
        .register_fn("contains", |p: &mut Params, key: &str| {
            p.0.contains_key(key)
        })
        .register_fn("keys", |p: &mut Params| -> rhai::Array {
            let mut k: Vec<String> = p.0.keys().map(|k| k.to_string()).collect();
            k.sort();
            k.into_iter().map(Dynamic::from).collect()
        })
        .register_fn("len", |p: &mut Params| p.0.len() as i64)
        .register_fn("to_string", |p: &mut Params| format!("{:?}", *p.0))
        .register_fn("to_debug", |p: &mut Params| format!("{:?}", *p.0));
}

/// Parameters given with `--set KEY=VALUE`, as a Rhai map (numbers parsed as numbers).
pub fn params_map(params: &[(String, String)]) -> Map {
    let mut m = Map::new();
    for (k, v) in params {
        let d = match Param::parse(v) {
            Param::Int(i) => Dynamic::from(i),
            Param::Float(f) => Dynamic::from(f),
            Param::Bool(b) => Dynamic::from(b),
            Param::Text(t) => Dynamic::from(t),
        };
        m.insert(k.as_str().into(), d);
    }
    m
}

#[cfg(test)]
mod tests {
    use super::*;

    fn session(dir: &std::path::Path) -> Rc<Session> {
        Rc::new(Session::new("example.rhai".into(), dir, &[], dir, Box::new(|_| {})).unwrap())
    }

    /// Every registered name is documented by the entry it follows, and that entry's signature
    /// mentions it; every documented example runs and passes in a fresh sandbox.
    #[test]
    fn every_function_is_documented_and_its_example_runs() {
        let d = tempfile::tempdir().unwrap();
        let s = session(d.path());
        let mut engine = Engine::new();
        let mut reg = api::Api::new(&mut engine);
        signals_api::register(&mut reg);
        io_api::register(&mut reg, &s);
        excite_api::register(&mut reg, &s);
        dsp_api::register(&mut reg);
        edit_api::register(&mut reg, &s);
        lab_api::register(&mut reg, &s);
        limits_api::register(&mut reg);
        ident_api::register(&mut reg, &s);
        invert_api::register(&mut reg);
        iterate_api::register(&mut reg, &s);
        fdomain_api::register(&mut reg, &s);
        metrics_api::register(&mut reg);
        report_api::register(&mut reg, &s);
        api::register_checks(&mut reg, &s);
        let (docs, names) = reg.finish_with_names();
        assert!(docs.len() >= 40, "{} documented names", docs.len());
        for (name, at) in &names {
            let doc = docs
                .get(*at)
                .unwrap_or_else(|| panic!("`{name}` has no documentation"));
            let short = name.rsplit("::").next().unwrap();
            let short = match short {
                "[]" => "[",
                other => other,
            };
            assert!(
                doc.signature.contains(short),
                "`{name}` is registered under the documentation of `{}`",
                doc.signature
            );
        }
        for doc in &docs {
            assert!(
                !doc.example.trim().is_empty(),
                "{} has no example",
                doc.signature
            );
            let dir = tempfile::tempdir().unwrap();
            let s = session(dir.path());
            let (engine, _) = build_engine(s.clone(), &Limits::default(), Default::default());
            let r = engine.run(doc.example);
            assert!(
                r.is_ok(),
                "example of `{}` failed: {:?}\n{}",
                doc.signature,
                r.err(),
                doc.example
            );
            assert_eq!(
                s.failed_checks(),
                0,
                "example of `{}` failed a check",
                doc.signature
            );
            // and every name it calls resolves (no "unknown function" on working code)
            let ast = engine.compile(doc.example).unwrap();
            let unknown = names::unknown_calls(&names::Known::for_script(&engine, &ast), &ast);
            assert!(
                unknown.is_empty(),
                "example of `{}`: {unknown:?}",
                doc.signature
            );
        }
        // the stdlib modules' own calls resolve too
        let (engine, _) = build_engine(s.clone(), &Limits::default(), Default::default());
        for (name, text) in stdlib::MODULES {
            let ast = engine.compile(text).unwrap();
            let unknown = names::unknown_calls(&names::Known::for_script(&engine, &ast), &ast);
            assert!(unknown.is_empty(), "reverso/{name}: {unknown:?}");
        }
    }

    /// `x0` takes "zero", "data" or an array, and says so when it gets anything else.
    #[test]
    fn an_initial_state_is_a_choice_or_a_state() {
        let d = tempfile::tempdir().unwrap();
        let (engine, _) = build_engine(session(d.path()), &Limits::default(), Default::default());
        let base = r#"let m = ss([[0.5]], [[1.0]], [[1.0]], [[0.0]], 10);
            let u = zeros(10, 1, 20) + 1.0;"#;
        for (x0, want) in [
            (
                r#""rest""#,
                r#"model.simulate: option `x0` is "rest"; valid: "zero", "data", "estimate""#,
            ),
            (
                "1.5",
                r#"model.simulate: option `x0` must be "zero", "data", "estimate" or an array of numbers, not a number"#,
            ),
            (
                "[1, 2]",
                "the initial state has 2 entries but the model's state vector has 1",
            ),
            (r#""estimate""#, "give them as option `measured` (Signals)"),
        ] {
            let e = engine
                .run(&format!("{base} m.simulate(u, #{{x0: {x0}}});"))
                .unwrap_err()
                .to_string();
            assert!(e.contains(want), "{x0}: {e}");
        }
        let e = engine
            .run(&format!(
                "{base} let r = excite::random(#{{fs: 10, duration: 30, seed: 3}}); \
                 let a = ident::arx(r, m.simulate(r), #{{order: 1}}); a.simulate(r, #{{x0: [0]}});"
            ))
            .unwrap_err()
            .to_string();
        assert!(e.contains("convert the ARX model"), "{e}");
    }

    /// `lambda: "auto"` takes its noise from `noise` or an identified model's residuals, and
    /// says what is missing otherwise.
    #[test]
    fn an_automatic_lambda_needs_a_noise_level() {
        let d = tempfile::tempdir().unwrap();
        let (engine, _) = build_engine(session(d.path()), &Limits::default(), Default::default());
        let base = r#"let m = ss([[0.5]], [[1.0]], [[1.0]], [[0.5]], 50);
            let u = excite::random(#{fs: 50, duration: 20, seed: 2});"#;
        for (opts, want) in [
            (
                r#"#{lambda: 1e-4, noise: 0.1}"#,
                "option `noise` is for `lambda: \"auto\"`",
            ),
            (
                r#"#{lambda: "auto"}"#,
                "needs the responses' noise: give `noise`",
            ),
            (
                r#"#{lambda: "best"}"#,
                r#"option `lambda` is "best"; valid: "auto""#,
            ),
        ] {
            let e = engine
                .run(&format!("{base} invert::optimal(m, {opts});"))
                .unwrap_err()
                .to_string();
            assert!(e.contains(want), "{opts}: {e}");
        }
        engine
            .run(&format!(
                "{base} let y = m.simulate(u) + excite::random(#{{fs: 50, duration: 20, rms: 0.01, seed: 3}});
                 let a = ident::arx(u, y, #{{order: 1, kind: \"normal\"}});
                 let inv = invert::optimal(a, #{{lambda: \"auto\"}});
                 if !inv.trace[0].contains(\"one-step residuals\") {{ throw inv.trace; }}
                 let out = inv.optimal_drives(y);
                 if !(out.lambda > 0.0 && out.lambda < 1.0) {{ throw out.lambda; }}"
            ))
            .unwrap();
    }

    /// iterate_each says which iteration is wrong and how, before anything is played.
    #[test]
    fn iterate_each_checks_every_iteration_first() {
        let d = tempfile::tempdir().unwrap();
        let (engine, _) = build_engine(session(d.path()), &Limits::default(), Default::default());
        let base = r#"let m = ss([[0.5]], [[1.0]], [[1.0]], [[0.5]], 50);
            let r = rig::linear(m);
            let d = m.simulate(excite::random(#{fs: 50, duration: 10, seed: 2}));
            let inv = invert::auto(m);"#;
        for (jobs, opts, want) in [
            ("[]", "#{}", "give at least one iteration"),
            (
                "[#{name: \"a\", desired: d, repeats: 2}]",
                "#{}",
                "unknown key `repeats`",
            ),
            ("[#{desired: d}]", "#{}", "iteration 0 needs a `name`"),
            ("[#{name: \"a\"}]", "#{}", "`a` needs `desired`"),
            (
                "[#{name: \"a\", desired: d}, #{name: \"a\", desired: d, folder: \"b\"}]",
                "#{}",
                "iterations `a` and `a` share their name",
            ),
            (
                "[#{name: \"a\", desired: d}, #{name: \"b\", desired: d, folder: \"a\"}]",
                "#{}",
                "share their folder",
            ),
            (
                "[#{name: \"a\", desired: d}, #{name: \"b\", desired: d.resample(100)}]",
                "#{}",
                "iteration `b`:",
            ),
            (
                "[#{name: \"a\", desired: d}]",
                "#{folder: \"x\"}",
                "unknown",
            ),
            ("[#{name: \"a\", desired: d}]", "#{threads: 0}", "threads"),
        ] {
            let e = engine
                .run(&format!("{base} iterate_each(r, inv, {jobs}, {opts});"))
                .unwrap_err()
                .to_string();
            assert!(e.contains(want), "{jobs} {opts}: {e}");
        }
        // and a sound call iterates: the exact inverse meets its target at once
        engine
            .run(&format!(
                "{base} let h = iterate_each(r, inv, [#{{name: \"a\", desired: d}}], #{{files: \"none\"}});
                 if h.len() != 1 || h[0].eta()[h[0].best][0] > 1e-6 {{ throw h; }}"
            ))
            .unwrap();
    }

    /// iterate's `reidentify: #{.., accumulate: true}` reaches the loop from a script: each
    /// re-identification says on how many plays; an unknown key of that map is named.
    #[test]
    fn reidentification_on_every_play_so_far_is_reachable_from_scripts() {
        let d = tempfile::tempdir().unwrap();
        let (engine, _) = build_engine(session(d.path()), &Limits::default(), Default::default());
        let base = r#"let plant = ss([[0.5]], [[1.0]], [[1.0]], [[0.5]], 100);
            let r = rig::linear(ss([[0.6]], [[1.2]], [[1.0]], [[0.4]], 100));
            let d = plant.simulate(excite::random(#{fs: 100, duration: 20, band: [0, 20], fade: 1, seed: 9}));"#;
        engine
            .run(&format!(
                "{base} let h = iterate(r, invert::auto(plant), d, #{{max_iter: 3, target: 0.0, files: \"none\",
                     reidentify: #{{order: 1, kind: \"normal\", accumulate: true}}}});
                 if !h.events.some(|e| e.contains(\"2 plays so far\")) {{ throw h.events; }}"
            ))
            .unwrap();
        let e = engine
            .run(&format!(
                "{base} iterate(r, invert::auto(plant), d, #{{files: \"none\",
                     reidentify: #{{order: 1, accumulates: true}}}});"
            ))
            .unwrap_err()
            .to_string();
        assert!(e.contains("accumulates") && e.contains("accumulate"), "{e}");
    }

    /// A subspace model in scripts: re-identification by subspace runs and says so, its map's
    /// keys are ident::subspace's (an ARX key is named with the valid ones), `accumulate` is
    /// refused with the fix, and a campaign's identification policy is checked by name before
    /// anything is played.
    #[test]
    fn subspace_models_reach_iterate_and_the_campaign_from_scripts() {
        let d = tempfile::tempdir().unwrap();
        let (engine, _) = build_engine(session(d.path()), &Limits::default(), Default::default());
        let base = r#"let plant = c2d([[0, 1], [-400, -4]], [[0], [400]], [[1, 0]], [[0]], 100);
            let r = rig::linear(plant);
            let d = plant.simulate(excite::random(#{fs: 100, duration: 30, band: [0, 20], fade: 1, seed: 9}));
            let inv = invert::auto([plant]);"#;
        engine
            .run(&format!(
                "{base} let h = iterate(r, inv, d, #{{max_iter: 2, target: 0.0, files: \"none\",
                     reidentify: #{{method: \"subspace\", kind: \"normal\", horizon: 6}}}});
                 if !h.events.some(|e| e.contains(\"re-identif\")) {{ throw h.events; }}"
            ))
            .unwrap();
        for (map, want) in [
            (
                "#{method: \"subspace\", order: 2}",
                "unknown option `order`",
            ),
            (
                "#{method: \"subspace\", accumulate: true}",
                "give method \"ls\" and an order",
            ),
        ] {
            let e = engine
                .run(&format!(
                    "{base} iterate(r, inv, d, #{{files: \"none\", reidentify: {map}}});"
                ))
                .unwrap_err()
                .to_string();
            assert!(e.contains(want), "{map}: {e}");
        }
        let e = engine
            .run(&format!(
                "{base} import \"reverso/campaign\" as campaign;
                 campaign::run(r, d, #{{identify: \"subspase\", report: \"\"}});"
            ))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("no identification policy \"subspase\"")
                && e.contains("did you mean \"subspace\"")
                && e.contains("nothing was played"),
            "{e}"
        );
    }

    #[test]
    fn options_reject_unknown_keys_and_widen_ints() {
        let d = tempfile::tempdir().unwrap();
        let (engine, _) = build_engine(session(d.path()), &Limits::default(), Default::default());
        let e = engine
            .run(r#"excite::random(#{fs: 100, duration: 1, chanels: 2});"#)
            .unwrap_err();
        assert!(e.to_string().contains(
            "excite::random: unknown option `chanels` (did you mean `channels`?); valid: channels, fs, duration, band, rms, psd, seed, fade"
        ), "{e}");
        // INT where a FLOAT is expected
        engine
            .run(
                r#"let u = excite::random(#{fs: 100, duration: 2, rms: 3, seed: 1, band: [1, 20]});
                    if (u.rms()[0] - 3.0).abs() > 1e-9 { throw "rms"; }"#,
            )
            .unwrap();
        let e = engine
            .run(r#"excite::random(#{fs: "fast", duration: 1});"#)
            .unwrap_err();
        assert!(
            e.to_string()
                .contains("option `fs` must be a number, not a string"),
            "{e}"
        );
        let e = engine
            .run(r#"excite::random(#{fs: 100, duration: 1, channels: 0});"#)
            .unwrap_err();
        assert!(
            e.to_string()
                .contains("option `channels` is 0, outside its range 1..=4096"),
            "{e}"
        );
    }

    #[test]
    fn sandbox_refuses_eval_and_undeclared_variables() {
        let d = tempfile::tempdir().unwrap();
        let (engine, _) = build_engine(session(d.path()), &Limits::default(), Default::default());
        assert!(engine.compile(r#"eval("1 + 1")"#).is_err());
        assert!(engine.compile("let a = b + 1;").is_err());
        let small = Limits {
            max_operations: 10_000,
            ..Limits::default()
        };
        let (engine, _) = build_engine(session(d.path()), &small, Default::default());
        let e = engine.run("loop {}").unwrap_err();
        assert!(matches!(*e, EvalAltResult::ErrorTooManyOperations(_)));
    }
}

//! The Rhai host — the only module that knows Rhai. It builds a sandboxed engine for one campaign
//! run, registers the script API (DESIGN.md §3) with its documentation, embeds the `stdlib/`
//! modules, resolves `import`s inside the campaign root, and renders script errors with
//! `file:line:col`, the source line, a caret and the call chain.

pub mod api;
pub mod errors;
pub mod options;
pub mod resolver;
pub mod session;
pub mod stdlib;

mod io_api;
mod lab_api;
mod signals_api;

use rhai::{Dynamic, Engine, EvalAltResult, Map, NativeCallContext, Position};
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
    lab_api::register(&mut reg, &session);
    api::register_checks(&mut reg, &session);
    let docs = reg.finish();
    (engine, docs)
}

/// Parameters given with `--set KEY=VALUE`, as a Rhai map (numbers parsed as numbers).
pub fn params_map(params: &[(String, String)]) -> Map {
    let mut m = Map::new();
    for (k, v) in params {
        let d = if let Ok(i) = v.parse::<i64>() {
            Dynamic::from(i)
        } else if let Ok(f) = v.parse::<f64>() {
            Dynamic::from(f)
        } else if v == "true" || v == "false" {
            Dynamic::from(v == "true")
        } else {
            Dynamic::from(v.clone())
        };
        m.insert(k.as_str().into(), d);
    }
    m
}

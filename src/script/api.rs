//! The registry of the script API: every function, method, property and operator is registered
//! through `Api` together with its signature, its documentation and a runnable example, which
//! `reverso api` prints and the test suite runs.

use super::session::Session;
use super::RhaiResultOf;
use super::{call_site, fail};
use rhai::{
    Engine, FnNamespace, FuncRegistration, Module, NativeCallContext, RhaiFunc, RhaiNativeFunc,
    Shared, Variant,
};
use serde::Serialize;
use std::collections::BTreeMap;
use std::rc::Rc;

/// Documentation of one script-facing name.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct ApiDoc {
    /// What it is: `function`, `method`, `property` or `operator`.
    pub kind: &'static str,
    /// How it is called, e.g. `sig.slice(t0, t1) -> Signals`.
    pub signature: &'static str,
    /// What it does (first line: the summary).
    pub doc: &'static str,
    /// A complete Rhai snippet that runs (and is run by the tests).
    pub example: &'static str,
}

/// Collects registrations for one engine.
pub struct Api<'e> {
    engine: &'e mut Engine,
    registered: Vec<(String, usize)>,
    global: Module,
    modules: BTreeMap<&'static str, Module>,
    docs: Vec<ApiDoc>,
}

impl<'e> Api<'e> {
    /// Starts registering into `engine`.
    pub fn new(engine: &'e mut Engine) -> Self {
        Api {
            engine,
            registered: Vec::new(),
            global: Module::new(),
            modules: BTreeMap::new(),
            docs: Vec::new(),
        }
    }

    /// The engine, for type registration.
    pub fn engine(&mut self) -> &mut Engine {
        self.engine
    }

    /// Documents a name; the registrations that follow implement it (overloads share one entry).
    pub fn doc(
        &mut self,
        kind: &'static str,
        signature: &'static str,
        doc: &'static str,
        example: &'static str,
    ) -> &mut Self {
        self.docs.push(ApiDoc {
            kind,
            signature,
            doc,
            example,
        });
        self
    }

    /// Every registered name with the index of the documentation entry it belongs to.
    pub fn registered(&self) -> &[(String, usize)] {
        &self.registered
    }

    fn note(&mut self, name: &str) {
        let at = self.docs.len().wrapping_sub(1);
        self.registered.push((name.to_string(), at));
    }

    fn comments(&self) -> Vec<String> {
        self.docs
            .last()
            .map(|d| {
                vec![d
                    .doc
                    .lines()
                    .map(|l| format!("/// {l}"))
                    .collect::<Vec<_>>()
                    .join("\n")]
            })
            .unwrap_or_default()
    }

    fn put<A: 'static, const N: usize, const X: bool, R, const F: bool, FUNC>(
        reg: FuncRegistration,
        module: &mut Module,
        f: FUNC,
    ) where
        R: Variant + Clone,
        FUNC: RhaiNativeFunc<A, N, X, R, F> + 'static,
    {
        let types = FUNC::param_types();
        reg.set_into_module_raw(
            module,
            types,
            with_call_site(f.into_rhai_function(true, false)),
        );
    }

    /// Registers a global function or method (first parameter `&mut T` makes it a method).
    pub fn global<A: 'static, const N: usize, const X: bool, R, const F: bool, FUNC>(
        &mut self,
        name: &str,
        f: FUNC,
    ) -> &mut Self
    where
        R: Variant + Clone,
        FUNC: RhaiNativeFunc<A, N, X, R, F> + 'static,
    {
        self.note(name);
        let reg = FuncRegistration::new(name)
            .with_namespace(FnNamespace::Global)
            .with_comments(self.comments());
        Self::put(reg, &mut self.global, f);
        self
    }

    /// Registers a property getter.
    pub fn getter<A: 'static, const N: usize, const X: bool, R, const F: bool, FUNC>(
        &mut self,
        name: &str,
        f: FUNC,
    ) -> &mut Self
    where
        R: Variant + Clone,
        FUNC: RhaiNativeFunc<A, N, X, R, F> + 'static,
    {
        self.note(name);
        let reg = FuncRegistration::new_getter(name).with_comments(self.comments());
        Self::put(reg, &mut self.global, f);
        self
    }

    /// Registers an index getter (`sig[i]`, `sig["name"]`).
    pub fn indexer<A: 'static, const N: usize, const X: bool, R, const F: bool, FUNC>(
        &mut self,
        f: FUNC,
    ) -> &mut Self
    where
        R: Variant + Clone,
        FUNC: RhaiNativeFunc<A, N, X, R, F> + 'static,
    {
        self.note("[]");
        let reg = FuncRegistration::new_index_getter().with_comments(self.comments());
        Self::put(reg, &mut self.global, f);
        self
    }

    /// Registers a function of the static module `module` (`io::read`). Static-module functions
    /// cannot be shadowed by script functions.
    pub fn module_fn<A: 'static, const N: usize, const X: bool, R, const F: bool, FUNC>(
        &mut self,
        module: &'static str,
        name: &str,
        f: FUNC,
    ) -> &mut Self
    where
        R: Variant + Clone,
        FUNC: RhaiNativeFunc<A, N, X, R, F> + 'static,
    {
        self.note(&format!("{module}::{name}"));
        let reg = FuncRegistration::new(name)
            .with_namespace(FnNamespace::Internal)
            .with_comments(self.comments());
        let m = self.modules.entry(module).or_default();
        Self::put(reg, m, f);
        self
    }

    /// Installs the static modules and returns the documentation.
    pub fn finish(self) -> Vec<ApiDoc> {
        self.finish_with_names().0
    }

    /// Like `finish`, also returning every registered name with its documentation index.
    pub fn finish_with_names(self) -> (Vec<ApiDoc>, Vec<(String, usize)>) {
        self.engine.register_global_module(self.global.into());
        for (name, m) in self.modules {
            self.engine.register_static_module(name, m.into());
        }
        (self.docs, self.registered)
    }
}

/// Wraps a native function so that an error it returns without a position gets the call site's,
/// which the error renderer turns into `file:line:col` and a caret.
fn with_call_site(f: RhaiFunc) -> RhaiFunc {
    type Native =
        dyn Fn(Option<NativeCallContext>, &mut [&mut rhai::Dynamic]) -> RhaiResultOf<rhai::Dynamic>;
    fn stamp(func: Shared<Native>) -> Shared<Native> {
        Shared::new(
            move |ctx: Option<NativeCallContext>, args: &mut [&mut rhai::Dynamic]| {
                let pos = ctx.as_ref().map(|c| c.call_position());
                // the run's wall-clock limit: no native call starts after it
                if let Err(m) = crate::budget::check_time(&format!(
                    "`{}`",
                    ctx.as_ref().map_or("the next call", |c| c.fn_name())
                )) {
                    let mut e: Box<rhai::EvalAltResult> = m.into();
                    if let Some(p) = pos {
                        e.set_position(p);
                    }
                    return Err(e);
                }
                func(ctx, args).map_err(|mut e| {
                    if let (true, Some(p)) = (e.position().is_none(), pos) {
                        e.set_position(p);
                    }
                    e
                })
            },
        )
    }
    match f {
        RhaiFunc::Pure {
            func,
            is_pure,
            is_volatile,
            ..
        } => RhaiFunc::Pure {
            func: stamp(func),
            has_context: true,
            is_pure,
            is_volatile,
        },
        RhaiFunc::Method {
            func,
            is_pure,
            is_volatile,
            ..
        } => RhaiFunc::Method {
            func: stamp(func),
            has_context: true,
            is_pure,
            is_volatile,
        },
        other => other,
    }
}

/// `assert(cond, msg)` and `check(cond, msg)`: hard and soft acceptance criteria.
pub fn register_checks(api: &mut Api, session: &Rc<Session>) {
    api.doc(
        "function",
        "assert(condition: bool [, message: string])",
        "Hard acceptance criterion: records the outcome and, when `condition` is false, stops the \
         campaign at once with `message`.",
        r#"let x = 2 + 2;
assert(x == 4, "arithmetic works");"#,
    );
    let record = |kind: &'static str| {
        let s = session.clone();
        move |ctx: &NativeCallContext, cond: bool, msg: &str| {
            s.record_check(kind, cond, msg, call_site(ctx, &s.script_name));
            cond
        }
    };
    let r = record("assert");
    api.global(
        "assert",
        move |ctx: NativeCallContext, cond: bool, msg: &str| -> RhaiResultOf<()> {
            if r(&ctx, cond, msg) {
                Ok(())
            } else {
                fail(format!("assertion failed: {msg}"))
            }
        },
    );
    let r = record("assert");
    api.global(
        "assert",
        move |ctx: NativeCallContext, cond: bool| -> RhaiResultOf<()> {
            if r(&ctx, cond, "") {
                Ok(())
            } else {
                fail("assertion failed")
            }
        },
    );
    api.doc(
        "function",
        "check(condition: bool [, message: string]) -> bool",
        "Soft acceptance criterion: records the outcome and lets the campaign go on (so its report \
         is still drawn); a campaign with a failed check fails. Returns `condition`.",
        r#"let eta = 0.4;
if !check(eta < 1.0, "eta below 1 %") { print("look at the report"); }"#,
    );
    let r = record("check");
    api.global(
        "check",
        move |ctx: NativeCallContext, cond: bool, msg: &str| r(&ctx, cond, msg),
    );
    let r = record("check");
    api.global("check", move |ctx: NativeCallContext, cond: bool| {
        r(&ctx, cond, "")
    });
}

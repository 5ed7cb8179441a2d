//! Name resolution for `reverso check` and for run-time errors: every function and method a
//! campaign calls is looked up among the names it can reach — the registered API, Rhai's
//! standard library, the stdlib modules it imports, its own functions and the variables that
//! may hold a closure — and a name found nowhere is reported at its `file:line:col` with the
//! nearest known name ("did you mean").

use rhai::{Engine, Position, AST};
use std::collections::{BTreeMap, BTreeSet};

/// Names the engine resolves itself, outside any registered module.
const KEYWORDS: &[&str] = &[
    "print",
    "debug",
    "type_of",
    "Fn",
    "call",
    "curry",
    "is_def_var",
    "is_def_fn",
    "is_shared",
    "eval",
    "this",
];

/// Everything a campaign can call by name.
pub struct Known {
    /// Global functions and methods (a method is a function whose first argument is `this`).
    global: BTreeSet<String>,
    /// Functions per registered module (`excite` → `random`, …).
    modules: BTreeMap<String, BTreeSet<String>>,
    /// The documented signatures of each name (`slice` → `sig.slice(t0, t1) -> Signals`).
    signatures: BTreeMap<String, Vec<&'static str>>,
    /// The closures the campaign script itself defines (their generated `anon$…` names): an
    /// error inside one is at a line of the script, wherever it was called from.
    closures: BTreeSet<String>,
}

impl Known {
    /// The names `engine` has registered, with Rhai's standard packages.
    pub fn of(engine: &Engine) -> Known {
        let mut global: BTreeSet<String> = KEYWORDS.iter().map(|k| k.to_string()).collect();
        let mut modules: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
        for sig in engine.gen_fn_signatures(true) {
            let name = sig
                .strip_prefix("fn ")
                .unwrap_or(&sig)
                .split('(')
                .next()
                .unwrap_or_default()
                .trim()
                .to_string();
            if name.starts_with("get$") || name.starts_with("set$") || name.is_empty() {
                continue;
            }
            match name.rsplit_once("::") {
                Some((m, f)) => {
                    modules.entry(m.to_string()).or_default().insert(f.into());
                }
                None => {
                    global.insert(name);
                }
            }
        }
        Known {
            global,
            modules,
            signatures: BTreeMap::new(),
            closures: BTreeSet::new(),
        }
    }

    /// Adds the documented signatures of `docs` (what `reverso api` shows), so that a call with
    /// the wrong arguments can be shown how the function is called.
    pub fn with_docs(mut self, docs: &[super::ApiDoc]) -> Known {
        for d in docs {
            let head = d.signature.split('(').next().unwrap_or_default().trim();
            let name = if head.contains("::") {
                head
            } else {
                head.rsplit('.').next().unwrap_or(head)
            };
            self.signatures
                .entry(name.to_string())
                .or_default()
                .push(d.signature);
        }
        self
    }

    /// " (did you mean `…`?)" for the global function or method nearest to `name`, or "".
    fn near_global(&self, name: &str) -> String {
        crate::human::did_you_mean(name, self.global.iter().map(|s| s.as_str()))
    }

    /// " (did you mean `ns::…`?)" for the function of module `ns` nearest to `name`, or "".
    fn near_in_module(&self, ns: &str, name: &str) -> String {
        let Some(fns) = self.modules.get(ns) else {
            return String::new();
        };
        let full: Vec<String> = fns.iter().map(|f| format!("{ns}::{f}")).collect();
        crate::human::did_you_mean(&format!("{ns}::{name}"), full.iter().map(|s| s.as_str()))
    }

    /// Adds a module's functions under `alias` (an imported stdlib module).
    fn add_module(&mut self, alias: &str, functions: impl IntoIterator<Item = String>) {
        self.modules
            .entry(alias.to_string())
            .or_default()
            .extend(functions);
    }
}

/// A name a campaign calls that nothing defines.
#[derive(Debug, Clone, PartialEq)]
pub struct Unknown {
    /// The message: what is unknown and the nearest known name.
    pub message: String,
    /// Where it is called.
    pub pos: Position,
}

/// The functions a compiled script defines (closures included).
fn own_functions(ast: &AST) -> impl Iterator<Item = String> + '_ {
    ast.iter_functions().map(|f| f.name.to_string())
}

/// Every name the script declares as a variable, constant, loop variable or parameter: a call
/// through one of them (`f(x)` of a closure) is no unknown function.
fn declared(ast: &AST) -> BTreeSet<String> {
    use rhai::{ASTNode, Stmt};
    let mut out = BTreeSet::new();
    for f in ast.iter_fn_def() {
        out.extend(f.params.iter().map(|p| p.to_string()));
    }
    ast.walk(&mut |path: &[ASTNode]| {
        if let Some(ASTNode::Stmt(s)) = path.last() {
            match s {
                Stmt::Var(x, ..) => {
                    out.insert(x.0.name.to_string());
                }
                Stmt::For(x, ..) => {
                    out.insert(x.0.name.to_string());
                    if let Some(i) = &x.1 {
                        out.insert(i.name.to_string());
                    }
                }
                _ => {}
            }
        }
        true
    });
    out
}

/// The stdlib modules `ast` imports, by alias (`import "reverso/campaign" as campaign;`).
fn stdlib_imports(ast: &AST) -> Vec<(String, &'static str)> {
    use rhai::{ASTNode, Expr, Stmt};
    let mut out = Vec::new();
    ast.walk(&mut |path: &[ASTNode]| {
        if let Some(ASTNode::Stmt(Stmt::Import(x, _))) = path.last() {
            if let Expr::StringConstant(p, _) = &x.0 {
                let module = p.as_str().strip_prefix("reverso/").unwrap_or_default();
                if let Some(text) = super::stdlib::get(module) {
                    out.push((x.1.name.to_string(), text));
                }
            }
        }
        true
    });
    out
}

impl Known {
    /// The names `engine` has registered, the functions `ast` defines and those of the stdlib
    /// modules it imports (under their aliases).
    pub fn for_script(engine: &Engine, ast: &AST) -> Known {
        let mut k = Known::of(engine);
        k.global.extend(own_functions(ast));
        k.closures = own_functions(ast)
            .filter(|n| n.starts_with("anon$"))
            .collect();
        for (alias, text) in stdlib_imports(ast) {
            if let Ok(m) = engine.compile(text) {
                k.add_module(&alias, own_functions(&m).collect::<Vec<_>>());
            }
        }
        k
    }
}

/// The calls in `ast` to functions and methods that `known_here` (`Known::for_script`) does not
/// hold, each with the nearest known name. Calls into modules of the campaign's own folder are
/// not checked here (they are resolved when the script runs).
pub fn unknown_calls(known_here: &Known, ast: &AST) -> Vec<Unknown> {
    use rhai::{ASTNode, Expr};
    let vars = declared(ast);
    let mut out = Vec::new();
    ast.walk(&mut |path: &[ASTNode]| {
        // a call made as a statement is a statement of its own
        let call = match path.last() {
            Some(ASTNode::Expr(Expr::FnCall(f, pos))) => Some((f, pos)),
            Some(ASTNode::Stmt(rhai::Stmt::FnCall(f, pos))) => Some((f, pos)),
            _ => None,
        };
        let e = match (call, path.last()) {
            (Some(_), _) => None,
            (None, Some(ASTNode::Expr(e))) => Some(*e),
            _ => return true,
        };
        let mut unknown = |what: String, near: String, pos: Position| {
            out.push(Unknown {
                message: format!("unknown {what}{near}"),
                pos,
            })
        };
        match (call, e) {
            (Some((f, pos)), _) if f.op_token.is_none() => {
                let name = f.name.as_str();
                let ns = f.namespace.to_string();
                if ns.is_empty() {
                    if !known_here.global.contains(name) && !vars.contains(name) {
                        unknown(
                            format!("function `{name}`"),
                            known_here.near_global(name),
                            *pos,
                        );
                    }
                } else if let Some(fns) = known_here.modules.get(&ns) {
                    if !fns.contains(name) {
                        unknown(
                            format!("function `{ns}::{name}`"),
                            known_here.near_in_module(&ns, name),
                            *pos,
                        );
                    }
                }
            }
            (None, Some(Expr::MethodCall(f, pos))) => {
                let name = f.name.as_str();
                if !known_here.global.contains(name) {
                    unknown(
                        format!("method `.{name}(..)`"),
                        known_here.near_global(name),
                        *pos,
                    );
                }
            }
            _ => {}
        }
        true
    });
    out.sort_by_key(|u| (u.pos.line(), u.pos.position()));
    out.dedup();
    out
}

/// True when `name` is a closure the campaign script defines.
pub fn is_own_closure(known: &Known, name: &str) -> bool {
    known.closures.contains(name)
}

/// The nearest known name to the function of a "function not found" error's signature (e.g.
/// `excite::randm (map)` or `psdd (Signals, map)`), as " (did you mean `…`?)", or "".
pub fn hint_for_signature(known: &Known, signature: &str) -> String {
    let name = signature
        .split([' ', '('])
        .next()
        .unwrap_or_default()
        .trim();
    // a known name called with the wrong arguments: how it is called
    if let Some(sigs) = known.signatures.get(name) {
        return format!(
            "; it is called as {}",
            sigs.iter()
                .map(|s| format!("`{s}`"))
                .collect::<Vec<_>>()
                .join(" or ")
        );
    }
    match name.rsplit_once("::") {
        Some((ns, f)) => known.near_in_module(ns, f),
        None => known.near_global(name),
    }
}

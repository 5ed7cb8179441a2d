//! `import` resolution: `reverso/<name>` from the embedded stdlib, anything else a `.rhai` file next
//! to the campaign (inside the sandbox, recorded with its SHA-256 like every file read). The
//! resolver keeps each module's source text so errors inside modules can show their lines.

use super::session::Session;
use super::stdlib;
use super::RhaiResultOf;
use rhai::module_resolvers::ModuleResolver;
use rhai::{Engine, EvalAltResult, Module, Position, Scope, Shared};
use std::cell::RefCell;
use std::collections::BTreeMap;
use std::rc::Rc;

/// Source texts by source name (`scripts/x.rhai`, `stdlib/checks.rhai`), for error rendering.
pub type SourceMap = Rc<RefCell<BTreeMap<String, String>>>;

/// The campaign's module resolver.
pub struct CampaignResolver {
    session: Rc<Session>,
    sources: SourceMap,
    cache: RefCell<BTreeMap<String, Shared<Module>>>,
}

impl CampaignResolver {
    /// A resolver for `session`, recording source texts into `sources`.
    pub fn new(session: Rc<Session>, sources: SourceMap) -> Self {
        CampaignResolver {
            session,
            sources,
            cache: RefCell::new(BTreeMap::new()),
        }
    }
}

/// The source name an import path resolves to.
pub fn source_name_of(path: &str) -> String {
    match path.strip_prefix("reverso/") {
        Some(name) => stdlib::source_name(name),
        None if path.ends_with(".rhai") => path.to_string(),
        None => format!("{path}.rhai"),
    }
}

fn runtime(msg: String, pos: Position) -> Box<EvalAltResult> {
    Box::new(EvalAltResult::ErrorRuntime(msg.into(), pos))
}

impl ModuleResolver for CampaignResolver {
    fn resolve(
        &self,
        engine: &Engine,
        _source: Option<&str>,
        path: &str,
        pos: Position,
    ) -> RhaiResultOf<Shared<Module>> {
        if let Some(m) = self.cache.borrow().get(path) {
            return Ok(m.clone());
        }
        let name = source_name_of(path);
        let text = if let Some(std_name) = path.strip_prefix("reverso/") {
            match stdlib::get(std_name) {
                Some(t) => t.to_string(),
                None => {
                    let list: Vec<String> = stdlib::MODULES
                        .iter()
                        .map(|(n, _)| format!("reverso/{n}"))
                        .collect();
                    return Err(runtime(
                        format!(
                            "import: no standard module `{path}`; available: {}",
                            list.join(", ")
                        ),
                        pos,
                    ));
                }
            }
        } else {
            let real = self
                .session
                .resolve_read(&name)
                .map_err(|m| runtime(format!("import \"{path}\": {m}"), pos))?;
            let bytes = std::fs::read(&real).map_err(|e| {
                runtime(
                    format!("import \"{path}\": {}", crate::io::os_message(&e)),
                    pos,
                )
            })?;
            self.session.record_read(
                &name,
                &real,
                &crate::io::FileDigest {
                    sha256: crate::io::sha256_hex(&bytes),
                    bytes: bytes.len() as u64,
                },
            );
            String::from_utf8(bytes).map_err(|_| {
                runtime(
                    format!("import \"{path}\": `{name}` is not UTF-8 text"),
                    pos,
                )
            })?
        };
        self.sources.borrow_mut().insert(name.clone(), text.clone());
        let mut ast = engine
            .compile(&text)
            .map_err(|e| Box::new(EvalAltResult::ErrorInModule(path.into(), e.into(), pos)))?;
        ast.set_source(name.as_str());
        let mut m = Module::eval_ast_as_new(Scope::new(), &ast, engine)
            .map_err(|e| Box::new(EvalAltResult::ErrorInModule(path.into(), e, pos)))?;
        m.set_id(name.as_str());
        m.build_index();
        let shared: Shared<Module> = m.into();
        self.cache
            .borrow_mut()
            .insert(path.to_string(), shared.clone());
        Ok(shared)
    }
}

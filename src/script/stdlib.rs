//! The Rhai standard library of campaign procedures (`stdlib/*.rhai`), embedded in the binary and
//! imported as `import "reverso/<name>" as x;`.

/// `(name, source)` of every embedded module.
pub const MODULES: &[(&str, &str)] = &[
    ("checks", include_str!("../../stdlib/checks.rhai")),
    ("policies", include_str!("../../stdlib/policies.rhai")),
    ("campaign", include_str!("../../stdlib/campaign.rhai")),
    ("schedule", include_str!("../../stdlib/schedule.rhai")),
];

/// The source of `reverso/<name>`.
pub fn get(name: &str) -> Option<&'static str> {
    MODULES.iter().find(|(n, _)| *n == name).map(|(_, s)| *s)
}

/// One documented function of an embedded module.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct StdlibDoc {
    /// `reverso/<module>`.
    pub module: String,
    /// `module::name(args)`.
    pub signature: String,
    /// Its `///` comment.
    pub doc: String,
}

/// Every `///`-documented function of every embedded module, in file order.
pub fn docs() -> Vec<StdlibDoc> {
    let mut out = Vec::new();
    for (name, src) in MODULES {
        let mut doc: Vec<&str> = Vec::new();
        for line in src.lines() {
            let t = line.trim_start();
            if let Some(d) = t.strip_prefix("///") {
                doc.push(d.trim());
            } else if let Some(rest) = t.strip_prefix("fn ") {
                if !doc.is_empty() && !line.starts_with(' ') {
                    let sig = rest.split('{').next().unwrap_or(rest).trim();
                    out.push(StdlibDoc {
                        module: format!("reverso/{name}"),
                        signature: format!("{name}::{sig}"),
                        doc: doc.join(" "),
                    });
                }
                doc.clear();
            } else {
                doc.clear();
            }
        }
    }
    out
}

/// The display name of an embedded module's source, used in error locations.
pub fn source_name(name: &str) -> String {
    format!("stdlib/{name}.rhai")
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_standard_procedure_and_its_policies_are_documented() {
        let d = super::docs();
        let has = |sig: &str| {
            d.iter()
                .any(|x| x.signature.starts_with(sig) && !x.doc.is_empty())
        };
        for sig in [
            "campaign::run(rig, desired, given)",
            "policies::fig_5_2(",
            "policies::prefer_reversed(",
            "policies::frequency_domain(",
            "policies::norm_optimal(",
            "policies::accept(h, criteria)",
            "checks::near(",
        ] {
            assert!(has(sig), "{sig} is not documented: {d:?}");
        }
    }

    #[test]
    fn every_stdlib_file_is_embedded() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("stdlib");
        for e in std::fs::read_dir(dir).unwrap() {
            let p = e.unwrap().path();
            if p.extension().is_some_and(|x| x == "rhai") {
                let stem = p.file_stem().unwrap().to_str().unwrap().to_string();
                let text = std::fs::read_to_string(&p).unwrap();
                assert_eq!(
                    super::get(&stem),
                    Some(text.as_str()),
                    "{stem} is not embedded"
                );
            }
        }
    }
}

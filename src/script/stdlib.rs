//! The Rhai standard library of campaign procedures (`stdlib/*.rhai`), embedded in the binary and
//! imported as `import "reverso/<name>" as x;`.

/// `(name, source)` of every embedded module.
pub const MODULES: &[(&str, &str)] = &[
    ("checks", include_str!("../../stdlib/checks.rhai")),
    ("policies", include_str!("../../stdlib/policies.rhai")),
    ("campaign", include_str!("../../stdlib/campaign.rhai")),
];

/// The source of `reverso/<name>`.
pub fn get(name: &str) -> Option<&'static str> {
    MODULES.iter().find(|(n, _)| *n == name).map(|(_, s)| *s)
}

/// The display name of an embedded module's source, used in error locations.
pub fn source_name(name: &str) -> String {
    format!("stdlib/{name}.rhai")
}

#[cfg(test)]
mod tests {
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

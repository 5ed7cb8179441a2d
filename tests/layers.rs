//! The layers point one way (cli → runner → script → core): only `src/script/` knows Rhai, only
//! the binary knows clap and anyhow, and only the reporter and the binary write to the terminal.
//! Test code (`tests.rs` files and `#[cfg(test)] mod tests`) may print.

use std::path::{Path, PathBuf};

fn sources(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            sources(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

/// The non-test code of a source file, with `//` comments removed.
fn code(p: &Path) -> String {
    let text = std::fs::read_to_string(p).unwrap();
    let text = match text.find("#[cfg(test)]\nmod tests") {
        Some(i) => &text[..i],
        None => &text,
    };
    let text = match text.find("#[cfg(test)]\npub(crate) mod tests") {
        Some(i) => &text[..i],
        None => text,
    };
    text.lines()
        .map(|l| l.split("//").next().unwrap_or(""))
        .collect::<Vec<_>>()
        .join("\n")
}

#[test]
fn only_script_knows_rhai_and_only_the_edges_know_the_terminal() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut files = Vec::new();
    sources(&root, &mut files);
    assert!(files.len() > 40, "{} source files", files.len());
    let mut wrong = Vec::new();
    for f in &files {
        let rel = f.strip_prefix(&root).unwrap().to_string_lossy().to_string();
        if rel.ends_with("tests.rs") {
            continue;
        }
        let c = code(f);
        let script = rel.starts_with("script/");
        let binary = rel == "main.rs";
        let terminal = binary || rel == "reporter.rs";
        if !script && (c.contains("rhai::") || c.contains("use rhai")) {
            wrong.push(format!("{rel} uses rhai (only src/script/ may)"));
        }
        if !binary && (c.contains("anyhow") || c.contains("clap::")) {
            wrong.push(format!("{rel} uses anyhow or clap (only main.rs may)"));
        }
        if !terminal
            && [
                "println!",
                "eprintln!",
                "print!(",
                "eprint!(",
                "std::io::stdout",
                "stderr()",
            ]
            .iter()
            .any(|w| c.contains(w))
        {
            wrong.push(format!(
                "{rel} writes to the terminal (only the reporter may)"
            ));
        }
    }
    assert!(wrong.is_empty(), "{}", wrong.join("\n"));
}

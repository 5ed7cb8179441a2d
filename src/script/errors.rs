//! Rendering of script errors: the message, `--> file:line:col`, the source line with a caret under
//! the column, and the chain of calls and imports that led there (into and out of stdlib modules).

use super::resolver::{source_name_of, SourceMap};
use rhai::{EvalAltResult, Position};

/// A rendered script error.
#[derive(Debug, Clone, PartialEq)]
pub struct ScriptError {
    /// The one-line message.
    pub message: String,
    /// `file:line:col` of the innermost location, when known.
    pub location: Option<String>,
    /// The full multi-line rendering.
    pub rendered: String,
    /// True when an operation or size limit of the sandbox stopped the script.
    pub limit: bool,
}

fn loc(src: &str, pos: Position) -> Option<String> {
    match (pos.line(), pos.position()) {
        (Some(l), Some(c)) => Some(format!("{src}:{l}:{c}")),
        (Some(l), None) => Some(format!("{src}:{l}")),
        _ => None,
    }
}

fn message_of(e: &EvalAltResult, max_ops: u64) -> (String, bool) {
    match e {
        EvalAltResult::ErrorRuntime(d, _) => (d.to_string(), false),
        EvalAltResult::ErrorTooManyOperations(_) => (
            format!(
                "the campaign exceeded its limit of {max_ops} script operations (a loop that \
                 never ends?); raise the limit with --max-operations N"
            ),
            true,
        ),
        // the engine was stopped from outside the script: the token says why (--max-seconds)
        EvalAltResult::ErrorTerminated(why, _) => (why.to_string(), true),
        EvalAltResult::ErrorStackOverflow(_) => (
            "the script's calls nest too deeply (unbounded recursion?)".to_string(),
            true,
        ),
        EvalAltResult::ErrorDataTooLarge(what, _) => {
            (format!("{what} exceeds the sandbox's size limit"), true)
        }
        EvalAltResult::ErrorParsing(p, _) => (format!("syntax error: {p}"), false),
        EvalAltResult::ErrorVariableNotFound(v, _) => (
            format!("unknown variable `{v}` (declare it with `let {v} = ...;`)"),
            false,
        ),
        other => {
            let text = other.to_string();
            let pos = other.position();
            let suffix = format!(" ({pos})");
            let text = if pos.is_none() {
                text
            } else {
                text.strip_suffix(&suffix)
                    .map(str::to_string)
                    .unwrap_or(text)
            };
            (text, false)
        }
    }
}

/// Renders `err` raised while running `script` (whose text is in `sources`).
/// `known`: the names the script can reach, for "did you mean" on a function that is not found.
pub fn render(
    err: &EvalAltResult,
    script: &str,
    sources: &SourceMap,
    max_ops: u64,
    known: Option<&super::names::Known>,
) -> ScriptError {
    let mut chain: Vec<String> = Vec::new();
    let mut cur_src = script.to_string();
    let mut e = err;
    loop {
        match e {
            EvalAltResult::ErrorInFunctionCall(name, src, inner, pos) => {
                let at = loc(&cur_src, *pos).unwrap_or_else(|| cur_src.clone());
                // a closure of the campaign's own (e.g. `identify: |u, y, s| ...`) runs where
                // it was written, though a stdlib module calls it
                let own = known.is_some_and(|k| super::names::is_own_closure(k, name));
                if own {
                    chain.push(format!("in a closure of {script}, called at {at}"));
                    cur_src = script.to_string();
                } else {
                    chain.push(format!("in function `{name}`, called at {at}"));
                    if !src.is_empty() {
                        cur_src = src.clone();
                    }
                }
                e = inner;
            }
            EvalAltResult::ErrorInModule(path, inner, pos) => {
                let at = loc(&cur_src, *pos).unwrap_or_else(|| cur_src.clone());
                chain.push(format!("in module \"{path}\", imported at {at}"));
                cur_src = source_name_of(path);
                e = inner;
            }
            _ => break,
        }
    }
    let (mut message, limit) = message_of(e, max_ops);
    if let (EvalAltResult::ErrorFunctionNotFound(sig, _), Some(k)) = (e, known) {
        message.push_str(&super::names::hint_for_signature(k, sig));
    }
    let pos = e.position();
    let mut out = format!("error: {message}\n");
    let location = snippet(&mut out, &cur_src, pos, sources);
    // innermost call first
    for c in chain.iter().rev() {
        out.push_str(&format!("   = {c}\n"));
    }
    ScriptError {
        message,
        location,
        rendered: out,
        limit,
    }
}

/// Errors at known places of one source (the names `reverso check` cannot resolve), rendered
/// one after the other; the first one's message and place are the error's.
pub fn render_all(found: &[(String, Position)], src: &str, sources: &SourceMap) -> ScriptError {
    let mut out = String::new();
    let mut first = None;
    for (message, pos) in found {
        out.push_str(&format!("error: {message}\n"));
        let location = snippet(&mut out, src, *pos, sources);
        if first.is_none() {
            first = Some((message.clone(), location));
        }
    }
    let (message, location) = first.unwrap_or_default();
    ScriptError {
        message,
        location,
        rendered: out,
        limit: false,
    }
}

/// Appends `  --> file:line:col` and the source line with a caret under the column to `out`;
/// returns the location.
fn snippet(out: &mut String, cur_src: &str, pos: Position, sources: &SourceMap) -> Option<String> {
    let location = loc(cur_src, pos);
    if let Some(l) = &location {
        out.push_str(&format!("  --> {l}\n"));
        if let (Some(line), Some(text)) = (pos.line(), sources.borrow().get(cur_src)) {
            if let Some(src_line) = text.lines().nth(line - 1) {
                let num = line.to_string();
                let pad = " ".repeat(num.len());
                let col = pos.position().unwrap_or(1).max(1);
                // the caret sits under the column, counting characters (tabs kept as tabs)
                let lead: String = src_line
                    .chars()
                    .take(col - 1)
                    .map(|c| if c == '\t' { '\t' } else { ' ' })
                    .collect();
                out.push_str(&format!(
                    " {pad} |\n {num} | {src_line}\n {pad} | {lead}^\n"
                ));
            }
        }
    }
    location
}

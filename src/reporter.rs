//! The terminal reporter: the only place that writes to the terminal. It shows campaign output as it
//! happens, one line per test campaign, the failures again after the summary, and the closing
//! `N passed, N failed` line.

use crate::runner::{FileInfo, Outcome, Reporter};
use crate::script::session::OutputLine;
use crate::script::stdlib::StdlibDoc;
use crate::script::ApiDoc;

/// Writes a line to stdout; a closed pipe (`reverso api | head`) is not an error worth a panic.
macro_rules! outln {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stdout(), $($t)*);
    }};
}

/// Writes a line to stderr, ignoring a closed stream.
macro_rules! errln {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stderr(), $($t)*);
    }};
}

/// Prints to stdout (results) and stderr (diagnostics).
pub struct Terminal;

/// Whether a progress bar is drawn on the terminal's last line and not yet finished.
static BAR_OPEN: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

/// Clears an unfinished progress bar from the terminal line before other output is written
/// there (`iterate [####] 4/5` would otherwise run into the next line).
fn clear_bar() {
    use std::io::Write as _;
    if BAR_OPEN.swap(false, std::sync::atomic::Ordering::Relaxed) {
        let mut err = std::io::stderr();
        let _ = write!(err, "\r\x1b[2K");
        let _ = err.flush();
    }
}

impl Terminal {
    /// A line of normal output.
    pub fn say(&self, text: &str) {
        clear_bar();
        outln!("{text}");
    }
    /// A diagnostic on stderr.
    pub fn warn(&self, text: &str) {
        clear_bar();
        errln!("{}", text.trim_end());
    }
    /// The outcome of `reverso run` / `reverso demo`.
    pub fn run_outcome(&self, o: &Outcome) {
        if let Some(sig) = &o.interrupted {
            self.warn(&format!(
                "interrupted after {} ({sig}) — continue with: reverso resume {}",
                crate::human::count(o.plays, "play", "plays"),
                o.run_dir.display()
            ));
            return;
        }
        if o.attempt > 1 {
            self.say(&format!(
                "resumed: the journal answered {} of {} without playing them again",
                o.replayed,
                crate::human::count(o.plays, "play", "plays")
            ));
        }
        if let Some(e) = &o.error {
            self.warn(e);
        }
        for f in &o.failures {
            self.warn(&format!("error: {f}"));
        }
        let status = if o.passed { "passed" } else { "FAILED" };
        self.say(&format!(
            "campaign {} {status} in {:.3}s; run folder: {}",
            o.script,
            o.seconds,
            o.run_dir.display()
        ));
    }
    /// `reverso info`; `verbose` adds the header records.
    pub fn file_info(&self, i: &FileInfo, verbose: bool) {
        self.say(&format!("file      {}", i.path));
        self.say(&format!("format    {}", i.format));
        self.say(&format!("size      {} bytes, sha256 {}", i.bytes, i.sha256));
        self.say(&format!("fs        {} Hz", i.fs));
        self.say(&format!("samples   {} per channel", i.samples));
        // to six significant digits, without trailing zeros (3600 s, not 3599.998046875)
        let rounded: f64 = format!("{:.5e}", i.duration).parse().unwrap_or(i.duration);
        self.say(&format!("duration  {rounded} s"));
        if let Some((shown, all)) = i.groups.split_first() {
            self.say(&format!(
                "groups    {} in the file; shown: {shown} (--group NAME or number for another)",
                all.len()
            ));
            for g in all {
                self.say(&format!("  {g}"));
            }
        }
        self.say(&format!("channels  {}", i.channels.len()));
        // a column is at most 32 characters wide: a longer name or unit is cut with "…"
        let cut = |t: &str| -> String {
            if t.chars().count() > 32 {
                format!("{}…", t.chars().take(31).collect::<String>())
            } else {
                t.to_string()
            }
        };
        let rows: Vec<(String, String)> = i
            .channels
            .iter()
            .map(|c| (cut(&c.name), cut(&c.unit)))
            .collect();
        let w = rows
            .iter()
            .map(|r| r.0.chars().count())
            .max()
            .unwrap_or(4)
            .max(4);
        let uw = rows
            .iter()
            .map(|r| r.1.chars().count())
            .max()
            .unwrap_or(4)
            .max(4);
        // channels counted from 1, as the RPC III header (DESC.CHAN_1 …) and lab software count
        // them; statistics at four significant digits
        self.say(&format!(
            "  {:>3}  {:<w$}  {:<uw$}  {:>10}  {:>10}  {:>10}  {:>10}",
            "#", "name", "unit", "min", "max", "mean", "rms"
        ));
        let v = |x: f64| crate::human::sig(x, 4);
        for (k, (c, (name, unit))) in i.channels.iter().zip(&rows).enumerate() {
            self.say(&format!(
                "  {:>3}  {:<w$}  {:<uw$}  {:>10}  {:>10}  {:>10}  {:>10}",
                k + 1,
                name,
                unit,
                v(c.min),
                v(c.max),
                v(c.mean),
                v(c.rms)
            ));
        }
        if verbose && !i.header.is_empty() {
            self.say(&format!("header    {} records", i.header.len()));
            let kw = i.header.iter().map(|(k, _)| k.len()).max().unwrap_or(0);
            for (k, v) in &i.header {
                self.say(&format!("  {k:<kw$}  {v}"));
            }
        }
    }
    /// `reverso api`.
    pub fn api(&self, docs: &[ApiDoc], stdlib: &[StdlibDoc], full: bool) {
        for d in docs {
            let first = first_sentence(d.doc);
            if full {
                self.say(&format!("{}\n    {}\n", d.signature, d.doc));
                for l in d.example.lines() {
                    self.say(&format!("    | {l}"));
                }
                self.say("");
            } else {
                self.say(&format!(
                    "{:<10} {}\n           {}",
                    d.kind,
                    d.signature,
                    first.trim_end_matches('.')
                ));
            }
        }
        self.say("\nstandard library (import \"reverso/<module>\" as <module>;)");
        for d in stdlib {
            if full {
                self.say(&format!("{}  [{}]\n    {}\n", d.signature, d.module, d.doc));
            } else {
                let first = first_sentence(&d.doc);
                self.say(&format!(
                    "{:<10} {}\n           {}",
                    "stdlib",
                    d.signature,
                    first.trim_end_matches('.')
                ));
            }
        }
    }
}

/// The first sentence of a doc text: up to the first ". " outside parentheses and brackets
/// ("The drive iteration (sec. 6.4) …" is not cut at "sec."), at most the whole text.
pub fn first_sentence(doc: &str) -> &str {
    let mut depth = 0i32;
    let bytes = doc.as_bytes();
    for (i, c) in doc.char_indices() {
        match c {
            '(' | '[' => depth += 1,
            ')' | ']' => depth -= 1,
            '.' if depth <= 0 && bytes.get(i + 1) == Some(&b' ') => return &doc[..i],
            _ => {}
        }
    }
    doc.trim_end_matches('.')
}

impl Reporter for Terminal {
    /// A progress bar on stderr, redrawn in place; nothing when stderr is not a terminal (logs,
    /// pipes and CI stay clean).
    fn progress(&self, what: &str, done: usize, total: usize) {
        use std::io::{IsTerminal, Write};
        let mut err = std::io::stderr();
        if !err.is_terminal() || total == 0 {
            return;
        }
        let width = 30;
        let filled = (done.min(total) * width) / total;
        let _ = write!(
            err,
            "\r{what} [{}{}] {done}/{total}",
            "#".repeat(filled),
            " ".repeat(width - filled)
        );
        if done >= total {
            let _ = writeln!(err);
        }
        BAR_OPEN.store(done < total, std::sync::atomic::Ordering::Relaxed);
        let _ = err.flush();
    }

    fn output(&self, _campaign: &str, line: &OutputLine) {
        clear_bar();
        if line.kind == "debug" {
            errln!("{}", line.text);
        } else {
            outln!("{}", line.text);
        }
    }

    fn test_result(&self, index: usize, total: usize, o: &Outcome) {
        outln!(
            "    {} [{:>7.3}s] ({index}/{total}) {}",
            if o.passed { "PASS" } else { "FAIL" },
            o.seconds,
            o.script
        );
    }

    fn test_summary(&self, outcomes: &[Outcome]) {
        let failed: Vec<&Outcome> = outcomes.iter().filter(|o| !o.passed).collect();
        if !failed.is_empty() {
            outln!("\nfailures:");
            for o in &failed {
                outln!("\n--- {} (run folder {})", o.script, o.run_dir.display());
                if let Some(e) = &o.error {
                    for l in e.lines() {
                        outln!("    {l}");
                    }
                }
                for f in &o.failures {
                    outln!("    {f}");
                }
            }
            outln!();
        }
        outln!(
            "{} passed, {} failed",
            outcomes.len() - failed.len(),
            failed.len()
        );
    }
}

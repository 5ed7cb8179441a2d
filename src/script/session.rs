//! The state one campaign run shares with its script functions: the sandbox's file-access rules, the
//! run folder, and the provenance records (files read and written with their SHA-256, seeds, every
//! assert/check, the captured output) that the runner turns into `run.json`.

use crate::rig::journal::{Journal, Journaled};
use crate::rig::{Rig, SharedRig};
use serde::Serialize;
use std::cell::RefCell;
use std::collections::BTreeMap;
use std::path::{Component, Path, PathBuf};
use std::rc::Rc;

/// A file read or written by the campaign.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct FileRecord {
    /// The path as the script gave it.
    pub given: String,
    /// The canonical path on disk.
    pub path: String,
    /// SHA-256 of the bytes, lower-case hex.
    pub sha256: String,
    /// Size in bytes.
    pub bytes: u64,
}

/// A seed used by a random choice.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct SeedRecord {
    /// What drew it (`excite::random`).
    pub what: String,
    /// The seed.
    pub seed: u64,
    /// Whether the script gave it (false: drawn fresh and recorded here).
    pub given: bool,
    /// `file:line:col` of the call.
    pub at: String,
}

/// One `assert` or `check`.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct CheckRecord {
    /// `assert` (fails the campaign at once) or `check` (recorded, the campaign goes on).
    pub kind: String,
    /// Whether it held.
    pub passed: bool,
    /// The message given.
    pub message: String,
    /// `file:line:col` of the call.
    pub at: String,
}

/// One editing step on recorded data (`edit::…`).
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct EditRecord {
    /// The function (`edit::despike`).
    pub what: String,
    /// What it did, in words and numbers.
    pub summary: String,
    /// `file:line:col` of the call.
    pub at: String,
}

/// A line of script output.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct OutputLine {
    /// `print` or `debug`.
    pub kind: String,
    /// The text.
    pub text: String,
}

/// The records a run accumulates.
#[derive(Debug, Default, Clone, Serialize)]
pub struct Records {
    /// Files read, in order.
    pub reads: Vec<FileRecord>,
    /// Files written, in order.
    pub writes: Vec<FileRecord>,
    /// Seeds drawn.
    pub seeds: Vec<SeedRecord>,
    /// Asserts and checks.
    pub checks: Vec<CheckRecord>,
    /// Editing steps on recorded data, in order.
    pub edits: Vec<EditRecord>,
    /// Captured output.
    pub output: Vec<OutputLine>,
}

/// The sandbox and records of one run.
pub struct Session {
    /// Display name of the campaign script (as given on the command line).
    pub script_name: String,
    root: PathBuf,
    allowed: Vec<PathBuf>,
    run_dir: PathBuf,
    written: RefCell<BTreeMap<PathBuf, PathBuf>>,
    /// Provenance records.
    pub records: RefCell<Records>,
    echo: Box<dyn Fn(&OutputLine)>,
    /// Programs granted with --allow-exec (canonical).
    exec: RefCell<Vec<PathBuf>>,
    /// Where progress of long work goes.
    progress_sink: ProgressSink,
    /// Sub-folders of the run folder taken by an iteration or a campaign ("" the run folder).
    claimed: RefCell<Vec<String>>,
    /// The run's play journal (none outside a run: `reverso api` examples, `check`).
    journal: RefCell<Option<Rc<RefCell<Journal>>>>,
    /// Program rigs made so far (their exchange files are named apart).
    program_rigs: std::cell::Cell<usize>,
    /// The report of what a campaign has so far, written if the run ends with an error
    /// (`report::on_error`).
    pending_report: RefCell<Option<super::report_api::PendingReport>>,
}

/// Receives `(what, done, total)`.
pub type ProgressFn = Box<dyn Fn(&str, usize, usize)>;
type ProgressSink = RefCell<Option<ProgressFn>>;

fn canonical_dir(p: &Path, what: &str) -> Result<PathBuf, String> {
    let c = p
        .canonicalize()
        .map_err(|e| format!("{what} `{}`: {}", p.display(), crate::io::os_message(&e)))?;
    if !c.is_dir() {
        return Err(format!("{what} `{}` is not a folder", p.display()));
    }
    Ok(c)
}

/// `a/./b/../c` → `a/c` without touching the disk; `None` if `..` climbs above the start.
fn normalise_relative(p: &Path) -> Option<PathBuf> {
    let mut out = PathBuf::new();
    for c in p.components() {
        match c {
            Component::Normal(x) => out.push(x),
            Component::CurDir => {}
            Component::ParentDir => {
                if !out.pop() {
                    return None;
                }
            }
            Component::RootDir | Component::Prefix(_) => return None,
        }
    }
    Some(out)
}

/// A folder given for an iteration's or a campaign's files, as the key it is claimed under.
fn folder_key(folder: &str) -> Result<String, String> {
    normalise_relative(Path::new(folder))
        .map(|p| p.to_string_lossy().to_string())
        .ok_or_else(|| format!("folder `{folder}` must be a relative path inside the run folder"))
}

impl Session {
    /// A session for a campaign whose root folder is `root`, writing into `run_dir`, with extra
    /// readable/writable folders `allowed`; `echo` sees every output line as it happens.
    pub fn new(
        script_name: String,
        root: &Path,
        allowed: &[PathBuf],
        run_dir: &Path,
        echo: Box<dyn Fn(&OutputLine)>,
    ) -> Result<Session, String> {
        let root = canonical_dir(root, "campaign root")?;
        let run_dir = canonical_dir(run_dir, "run folder")?;
        let mut allowed_c = Vec::new();
        for a in allowed {
            allowed_c.push(canonical_dir(a, "--allow folder")?);
        }
        Ok(Session {
            script_name,
            root,
            allowed: allowed_c,
            run_dir,
            written: RefCell::new(BTreeMap::new()),
            records: RefCell::new(Records::default()),
            echo,
            exec: RefCell::new(Vec::new()),
            progress_sink: RefCell::new(None),
            claimed: RefCell::new(Vec::new()),
            journal: RefCell::new(None),
            program_rigs: std::cell::Cell::new(0),
            pending_report: RefCell::new(None),
        })
    }

    /// Grants the programs given with --allow-exec.
    pub fn allow_exec(&self, programs: &[PathBuf]) -> Result<(), String> {
        let mut v = self.exec.borrow_mut();
        for p in programs {
            let c = p.canonicalize().map_err(|e| {
                format!(
                    "--allow-exec `{}`: {}",
                    p.display(),
                    crate::io::os_message(&e)
                )
            })?;
            v.push(c);
        }
        Ok(())
    }

    /// The program a campaign asks to run, if it was granted: a name without a folder is looked
    /// up on PATH; the canonical path must be one given with --allow-exec.
    pub fn resolve_exec(&self, given: &str) -> Result<PathBuf, String> {
        let p = Path::new(given);
        let found = if p.components().count() > 1 || p.is_absolute() {
            let q = if p.is_relative() {
                self.root.join(p)
            } else {
                p.to_path_buf()
            };
            q.canonicalize().ok()
        } else {
            std::env::var_os("PATH").and_then(|paths| {
                std::env::split_paths(&paths)
                    .map(|d| d.join(p))
                    .find(|c| c.is_file())
                    .and_then(|c| c.canonicalize().ok())
            })
        };
        let Some(c) = found else {
            return Err(format!("program `{given}` was not found"));
        };
        if self.exec.borrow().iter().any(|a| a == &c) {
            Ok(c)
        } else {
            Err(format!(
                "running `{given}` is not allowed: external programs run only when granted; \
                 grant it with --allow-exec {}",
                c.display()
            ))
        }
    }

    /// The campaign root (canonical).
    pub fn root(&self) -> &Path {
        &self.root
    }
    /// The run folder (canonical).
    pub fn run_dir(&self) -> &Path {
        &self.run_dir
    }

    fn roots_text(&self) -> String {
        let mut v = vec![format!("the campaign root `{}`", self.root.display())];
        for a in &self.allowed {
            v.push(format!("`{}`", a.display()));
        }
        v.push(format!("the run folder `{}`", self.run_dir.display()));
        v.join(", ")
    }

    fn inside(&self, canonical: &Path) -> bool {
        canonical.starts_with(&self.root)
            || canonical.starts_with(&self.run_dir)
            || self.allowed.iter().any(|a| canonical.starts_with(a))
    }

    /// Where a write may go, whatever the path's spelling (`canonical` is canonical): inside the
    /// run folder, or inside an --allow folder but neither inside the campaign folder nor inside
    /// a run folder there (another run's records are never written).
    fn writable(&self, canonical: &Path) -> bool {
        if canonical.starts_with(&self.run_dir) {
            return true;
        }
        // the campaign folder holds the scripts, modules and inputs later campaigns read: never
        // written, even where an --allow folder lies inside it or around it
        if canonical.starts_with(&self.root) {
            return false;
        }
        let Some(base) = self.allowed.iter().find(|a| canonical.starts_with(a)) else {
            return false;
        };
        let mut p = Some(canonical);
        while let Some(dir) = p {
            if crate::rig::journal::is_run_folder(dir) {
                return false;
            }
            if dir == base.as_path() {
                break;
            }
            p = dir.parent();
        }
        true
    }

    fn escape_error(&self, given: &str) -> String {
        format!(
            "`{given}` is outside the folders this campaign may use ({}); grant a folder with \
             --allow DIR",
            self.roots_text()
        )
    }

    /// Where a path given to a read resolves: a relative path that this run wrote is found in the
    /// run folder, any other relative path in the campaign root; the canonical result must lie
    /// inside an allowed folder (so `..`, absolute paths and symlinks cannot escape).
    pub fn resolve_read(&self, given: &str) -> Result<PathBuf, String> {
        let p = Path::new(given);
        let candidate = if p.is_relative() {
            let rel = normalise_relative(p);
            match rel
                .as_ref()
                .and_then(|r| self.written.borrow().get(r).cloned())
            {
                Some(w) => w,
                None => self.root.join(p),
            }
        } else {
            p.to_path_buf()
        };
        match candidate.canonicalize() {
            Ok(c) => {
                if self.inside(&c) {
                    Ok(c)
                } else {
                    Err(self.escape_error(given))
                }
            }
            Err(e) => {
                // say "outside" rather than "missing" for paths that point outside anyway
                let lexical_outside = if p.is_relative() {
                    normalise_relative(p).is_none()
                } else {
                    !self.inside(p)
                };
                if lexical_outside {
                    Err(self.escape_error(given))
                } else {
                    Err(format!(
                        "cannot read `{given}`: {} (looked for `{}`)",
                        crate::io::os_message(&e),
                        candidate.display()
                    ))
                }
            }
        }
    }

    /// Where a path given to a write goes: relative paths inside the run folder (sub-folders are
    /// created), absolute ones only inside an allowed folder. Existing files are never replaced.
    pub fn resolve_write(&self, given: &str) -> Result<PathBuf, String> {
        let p = Path::new(given);
        let target = if p.is_relative() {
            let rel = normalise_relative(p)
                .filter(|r| r.file_name().is_some())
                .ok_or_else(|| self.escape_error(given))?;
            let t = self.run_dir.join(&rel);
            if let Some(parent) = t.parent() {
                std::fs::create_dir_all(parent).map_err(|e| {
                    format!(
                        "cannot create folder `{}`: {}",
                        parent.display(),
                        crate::io::os_message(&e)
                    )
                })?;
            }
            t
        } else {
            p.to_path_buf()
        };
        let parent = target
            .parent()
            .ok_or_else(|| format!("`{given}` is not a file path"))?;
        let parent_c = parent.canonicalize().map_err(|e| {
            if self.inside(parent) {
                format!(
                    "cannot write `{given}`: folder `{}`: {}",
                    parent.display(),
                    crate::io::os_message(&e)
                )
            } else {
                self.escape_error(given)
            }
        })?;
        if !self.writable(&parent_c) {
            return Err(format!(
                "`{given}` is outside the folders this campaign may write: its run folder `{}`{} \
                 (earlier run folders and the campaign folder are records and inputs, never \
                 written); write into the run folder with a relative path, or grant a folder with \
                 --allow DIR",
                self.run_dir.display(),
                self.allowed
                    .iter()
                    .map(|a| format!(", `{}`", a.display()))
                    .collect::<String>()
            ));
        }
        let name = target
            .file_name()
            .ok_or_else(|| format!("`{given}` is not a file path"))?;
        Ok(parent_c.join(name))
    }

    /// Records a completed read.
    pub fn record_read(&self, given: &str, path: &Path, digest: &crate::io::FileDigest) {
        self.records.borrow_mut().reads.push(FileRecord {
            given: given.to_string(),
            path: path.display().to_string(),
            sha256: digest.sha256.clone(),
            bytes: digest.bytes,
        });
    }

    /// Records a completed write; a later relative read of `given` finds this file.
    pub fn record_write(&self, given: &str, path: &Path, digest: &crate::io::FileDigest) {
        if Path::new(given).is_relative() {
            if let Some(rel) = normalise_relative(Path::new(given)) {
                self.written.borrow_mut().insert(rel, path.to_path_buf());
            }
        }
        self.records.borrow_mut().writes.push(FileRecord {
            given: given.to_string(),
            path: path.display().to_string(),
            sha256: digest.sha256.clone(),
            bytes: digest.bytes,
        });
    }

    /// Records a seed.
    pub fn record_seed(&self, what: &str, seed: u64, given: bool, at: String) {
        self.records.borrow_mut().seeds.push(SeedRecord {
            what: what.to_string(),
            seed,
            given,
            at,
        });
    }

    /// Records an editing step.
    pub fn record_edit(&self, what: &str, summary: String, at: String) {
        self.records.borrow_mut().edits.push(EditRecord {
            what: what.to_string(),
            summary,
            at,
        });
    }

    /// Records an assert or check.
    pub fn record_check(&self, kind: &str, passed: bool, message: &str, at: String) {
        self.records.borrow_mut().checks.push(CheckRecord {
            kind: kind.to_string(),
            passed,
            message: message.to_string(),
            at,
        });
    }

    /// Captures and echoes a line of output.
    pub fn output(&self, kind: &str, text: &str) {
        let line = OutputLine {
            kind: kind.to_string(),
            text: text.to_string(),
        };
        (self.echo)(&line);
        self.records.borrow_mut().output.push(line);
    }

    /// Where progress of long work goes (the reporter's progress bar); none by default.
    pub fn set_progress(&self, f: ProgressFn) {
        *self.progress_sink.borrow_mut() = Some(f);
    }

    /// Long work advanced: `done` of `total` steps of `what`.
    pub fn progress(&self, what: &str, done: usize, total: usize) {
        if let Some(f) = &*self.progress_sink.borrow() {
            f(what, done, total);
        }
    }

    /// A sub-folder of the run folder for one iteration's or campaign's files that no other part
    /// of this run has taken: `preferred` ("" is the run folder itself) if it is free, else
    /// `<stem>_2`, `<stem>_3`, … (a name that already exists in the run folder is not free,
    /// except the run folder itself the first time). The folder is taken from then on.
    pub fn claim_folder(&self, preferred: &str, stem: &str) -> Result<String, String> {
        let preferred = folder_key(preferred)?;
        let mut claimed = self.claimed.borrow_mut();
        let free = |name: &str, claimed: &[String]| {
            !claimed.iter().any(|c| c == name)
                && (name.is_empty() || !self.run_dir.join(name).exists())
        };
        let stem = if stem.is_empty() { "run" } else { stem };
        let mut pick = preferred.clone();
        let mut k = 1;
        while !free(&pick, &claimed) {
            k += 1;
            let base = if preferred.is_empty() {
                stem
            } else {
                preferred.as_str()
            };
            pick = format!("{base}_{k}");
            if k > 10_000 {
                return Err(format!(
                    "no free folder name for `{base}` in the run folder"
                ));
            }
        }
        claimed.push(pick.clone());
        Ok(pick)
    }

    /// Takes `folder` for an iteration or a campaign that names it (a second taker of the same
    /// folder would collide with the first's files).
    pub fn take_folder(&self, folder: &str) -> Result<(), String> {
        let name = folder_key(folder)?;
        let mut claimed = self.claimed.borrow_mut();
        if !claimed.contains(&name) {
            claimed.push(name);
        }
        Ok(())
    }

    /// Journals every play of this run's rigs (and every fresh seed) in `journal`.
    pub fn set_journal(&self, journal: Rc<RefCell<Journal>>) {
        *self.journal.borrow_mut() = Some(journal);
    }

    /// The run's journal, if it has one.
    pub fn journal(&self) -> Option<Rc<RefCell<Journal>>> {
        self.journal.borrow().clone()
    }

    /// How the next program rig's exchange files begin: `rig` for the first of the run, then
    /// `rig2`, `rig3`… (in the order the script makes them, so a resumed run names them alike).
    pub fn next_rig_stem(&self) -> String {
        let n = self.program_rigs.get() + 1;
        self.program_rigs.set(n);
        if n == 1 {
            "rig".into()
        } else {
            format!("rig{n}")
        }
    }

    /// Arms (Some) or disarms (None) the report written if the run ends with an error.
    pub(super) fn set_pending_report(&self, p: Option<super::report_api::PendingReport>) {
        *self.pending_report.borrow_mut() = p;
    }

    /// The armed report, taken (it is written once).
    pub(super) fn take_pending_report(&self) -> Option<super::report_api::PendingReport> {
        self.pending_report.borrow_mut().take()
    }

    /// A rig made by the script, its plays journaled when the run has a journal.
    pub fn new_rig(&self, rig: Box<dyn Rig>) -> SharedRig {
        let base: SharedRig = Rc::new(RefCell::new(rig));
        match self.journal() {
            Some(j) => Rc::new(RefCell::new(Box::new(Journaled::new(base, j)))),
            None => base,
        }
    }

    /// Where the journal holds the latest play bit-exact, when `drive` was its drive (None
    /// without a journal).
    pub fn last_play_files(&self, drive: &crate::signal::Signals) -> Option<[PathBuf; 2]> {
        self.journal().and_then(|j| j.borrow().last_play(drive))
    }

    /// A seed drawn fresh for `what`: on a resumed run the one the interrupted run drew.
    pub fn fresh_seed(&self, what: &str, draw: impl FnOnce() -> u64) -> Result<u64, String> {
        match self.journal() {
            Some(j) => j.borrow_mut().seed(what, draw).map_err(|e| e.to_string()),
            None => Ok(draw()),
        }
    }

    /// Number of failed checks so far.
    pub fn failed_checks(&self) -> usize {
        self.records
            .borrow()
            .checks
            .iter()
            .filter(|c| !c.passed)
            .count()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn session(root: &Path, run: &Path) -> Session {
        Session::new("t.rhai".into(), root, &[], run, Box::new(|_| {})).unwrap()
    }

    #[test]
    fn reads_stay_inside_the_root() {
        let d = tempfile::tempdir().unwrap();
        let root = d.path().join("campaign");
        let run = root.join("runs/1");
        std::fs::create_dir_all(&run).unwrap();
        std::fs::write(root.join("in.csv"), "x").unwrap();
        std::fs::write(d.path().join("secret.csv"), "x").unwrap();
        let s = session(&root, &run);
        assert!(s.resolve_read("in.csv").is_ok());
        assert!(s.resolve_read("./sub/../in.csv").is_err()); // sub does not exist
        let e = s.resolve_read("../secret.csv").unwrap_err();
        assert!(e.contains("outside the folders"), "{e}");
        let e = s.resolve_read("/etc/passwd").unwrap_err();
        assert!(e.contains("outside the folders"), "{e}");
        #[cfg(unix)]
        {
            std::os::unix::fs::symlink(d.path().join("secret.csv"), root.join("link.csv")).unwrap();
            assert!(s.resolve_read("link.csv").unwrap_err().contains("outside"));
        }
        let e = s.resolve_read("missing.csv").unwrap_err();
        assert!(
            e.starts_with("cannot read `missing.csv`: no such file"),
            "{e}"
        );
    }

    #[test]
    fn writes_go_to_the_run_folder() {
        let d = tempfile::tempdir().unwrap();
        let root = d.path().join("c");
        let run = d.path().join("run");
        std::fs::create_dir_all(&root).unwrap();
        std::fs::create_dir_all(&run).unwrap();
        let s = session(&root, &run);
        let w = s.resolve_write("sub/a.csv").unwrap();
        assert!(w.starts_with(run.canonicalize().unwrap()));
        assert!(s.resolve_write("../a.csv").unwrap_err().contains("outside"));
        assert!(s
            .resolve_write("/tmp/a.csv")
            .unwrap_err()
            .contains("outside"));
        // the campaign folder and other run folders, however spelled, are not written
        let root_abs = root.canonicalize().unwrap().join("x.csv");
        let e = s
            .resolve_write(&root_abs.display().to_string())
            .unwrap_err();
        assert!(e.contains("may write"), "{e}");
        let spelled = format!("{}/../c/x.csv", run.display());
        assert!(s.resolve_write(&spelled).is_err());
        let granted = d.path().join("granted");
        let old_run = granted.join("runs/old");
        std::fs::create_dir_all(&old_run).unwrap();
        std::fs::write(old_run.join("run.json"), "{}").unwrap();
        let s = Session::new(
            "t.rhai".into(),
            &root,
            std::slice::from_ref(&granted),
            &run,
            Box::new(|_| {}),
        )
        .unwrap();
        assert!(s
            .resolve_write(&granted.join("ok.csv").display().to_string())
            .is_ok());
        let e = s
            .resolve_write(&old_run.join("x.csv").display().to_string())
            .unwrap_err();
        assert!(e.contains("earlier run folders"), "{e}");
        // a file this run wrote is what a relative read finds
        std::fs::write(&w, "x").unwrap();
        s.record_write(
            "sub/a.csv",
            &w,
            &crate::io::FileDigest {
                sha256: String::new(),
                bytes: 1,
            },
        );
        assert_eq!(s.resolve_read("sub/a.csv").unwrap(), w);
    }

    #[test]
    fn the_campaign_folder_is_never_written_whatever_is_allowed() {
        let d = tempfile::tempdir().unwrap();
        let root = d.path().join("c");
        let run = d.path().join("c/runs/now");
        std::fs::create_dir_all(root.join("data")).unwrap();
        std::fs::create_dir_all(&run).unwrap();
        // granted: the campaign folder itself, a folder inside it, and the folder around it
        let s = Session::new(
            "t.rhai".into(),
            &root,
            &[root.clone(), root.join("data"), d.path().to_path_buf()],
            &run,
            Box::new(|_| {}),
        )
        .unwrap();
        for target in [root.join("new_module.rhai"), root.join("data/x.csv")] {
            let e = s.resolve_write(&target.display().to_string()).unwrap_err();
            assert!(e.contains("campaign folder"), "{e}");
            assert!(!target.exists());
        }
        // the run folder inside it, and an allowed folder beside it, are written
        assert!(s.resolve_write("report.md").is_ok());
        assert!(s
            .resolve_write(&d.path().join("out.csv").display().to_string())
            .is_ok());
    }
}

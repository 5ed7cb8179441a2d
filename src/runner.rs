//! Running campaigns: a new run folder per run, the sandboxed engine, the script's outcome, and the
//! provenance record `run.json` (tool version, SHA-256 of the script and of every file read,
//! parameters, seeds, times, outcome, every assert/check) beside the captured output `output.log`.
//! `reverso test` runs many campaigns and summarises. Nothing here prints: events go to a
//! `Reporter`.

use crate::io::{os_message, write_atomic, FileDigest};

use crate::script::errors::ScriptError;
use crate::script::session::{OutputLine, Records, Session};
use crate::script::{ApiDoc, Limits, Param};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::rc::Rc;
use std::time::{Instant, SystemTime, UNIX_EPOCH};

/// The tool version recorded in run.json.
pub const VERSION: &str = env!("CARGO_PKG_VERSION");

/// What the runner tells its reporter.
pub trait Reporter {
    /// A line the campaign printed (or debugged), as it happens.
    fn output(&self, campaign: &str, line: &OutputLine);
    /// A campaign of a `test` run finished.
    fn test_result(&self, index: usize, total: usize, outcome: &Outcome);
    /// All campaigns of a `test` run finished.
    fn test_summary(&self, outcomes: &[Outcome]);
    /// Long work advanced: `done` of `total` steps of `what` (iterations, plays).
    fn progress(&self, _what: &str, _done: usize, _total: usize) {}
}

/// A failure of the runner itself (not of the campaign): unreadable script, unwritable run folder.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RunError {
    /// What was wrong and, where it can be said, how to fix it.
    #[error("{0}")]
    Invalid(String),
    /// The run's play journal could not be opened or read.
    #[error(transparent)]
    Journal(#[from] crate::rig::journal::JournalError),
    /// A file could not be read or written.
    #[error(transparent)]
    Io(#[from] crate::io::IoError),
}

/// Where a campaign's text comes from.
#[derive(Debug, Clone)]
pub enum Source {
    /// A script file.
    File(PathBuf),
    /// The run folder of an interrupted run, resumed with its own copy of the script, its
    /// parameters, grants and seeds; recorded plays are answered from its journal. A run that
    /// passed is refused unless `again`.
    Resume {
        /// The run folder.
        dir: PathBuf,
        /// Run a run that passed again (its results are set aside in `attempt_N/` first).
        again: bool,
    },
    /// A script embedded in the binary (the demo): display name and text; its root is `root`.
    Embedded {
        /// File name shown in messages and used for the copy in the run folder.
        name: String,
        /// The script.
        text: String,
        /// The campaign root.
        root: PathBuf,
    },
}

/// How to run one campaign.
#[derive(Debug, Clone)]
pub struct RunConfig {
    /// The campaign.
    pub source: Source,
    /// Base folder of run folders (default `runs`).
    pub out_base: PathBuf,
    /// Extra folders the campaign may read and write.
    pub allow: Vec<PathBuf>,
    /// Programs the campaign may run (`rig::command`).
    pub allow_exec: Vec<PathBuf>,
    /// `--set KEY=VALUE` parameters.
    pub params: Vec<(String, String)>,
    /// Sandbox limits.
    pub limits: Limits,
    /// Echo the campaign's output to the reporter as it happens.
    pub echo: bool,
}

/// The result of one campaign.
#[derive(Debug, Clone, Serialize)]
pub struct Outcome {
    /// The script as named on the command line.
    pub script: String,
    /// True when the campaign ran to the end with no failed assert or check.
    pub passed: bool,
    /// The error that stopped it, rendered.
    pub error: Option<String>,
    /// The error's one-line message and location.
    pub error_message: Option<String>,
    /// `file:line:col` of the error.
    pub error_location: Option<String>,
    /// Messages of the failed checks and asserts, with their locations.
    pub failures: Vec<String>,
    /// The run folder.
    pub run_dir: PathBuf,
    /// The signal that stopped the run part way ("SIGINT", "SIGTERM"): `reverso resume` goes
    /// on from its last play.
    pub interrupted: Option<String>,
    /// Plays in the journal at the end, and how many of them this attempt answered from it.
    pub plays: usize,
    /// See `plays`.
    pub replayed: usize,
    /// 1 for a run, 2… for its resumptions.
    pub attempt: u32,
    /// Wall-clock seconds.
    pub seconds: f64,
    /// Captured output.
    pub output: Vec<OutputLine>,
}

/// `run.json`.
#[derive(Serialize)]
struct RunRecord<'a> {
    tool: &'static str,
    version: &'static str,
    script: ScriptRecord<'a>,
    run_dir: String,
    /// The campaign root (where relative reads resolve).
    root: String,
    /// The folders and programs granted (`--allow`, `--allow-exec`), for `reverso resume`.
    allow: Vec<String>,
    allow_exec: Vec<String>,
    /// SOURCE_DATE_EPOCH in force (RPC DATE records), for `reverso resume`.
    source_date_epoch: Option<String>,
    /// 1 for a run, 2… for its resumptions.
    attempt: u32,
    /// Plays this attempt answered from the journal, and plays in the journal at its end.
    replayed: usize,
    plays: usize,
    params: serde_json::Map<String, serde_json::Value>,
    started: String,
    finished: String,
    seconds: f64,
    /// "running" from the first moment; "passed" or "failed" at the end, "interrupted" when
    /// SIGINT or SIGTERM stopped it part way.
    outcome: &'static str,
    error: Option<ErrorRecord<'a>>,
    limits: LimitsRecord,
    #[serde(flatten)]
    records: &'a Records,
}

#[derive(Serialize)]
struct ScriptRecord<'a> {
    /// The file name of the script's copy in the run folder.
    copy: &'a str,
    path: &'a str,
    sha256: &'a str,
    bytes: u64,
}

#[derive(Serialize)]
struct ErrorRecord<'a> {
    message: &'a str,
    location: Option<&'a str>,
    rendered: &'a str,
}

#[derive(Serialize)]
struct LimitsRecord {
    max_operations: u64,
    max_call_levels: usize,
    max_string_size: usize,
    max_array_size: usize,
    max_map_size: usize,
    /// The memory budget every input-sized allocation was checked against, bytes.
    max_memory: u64,
    /// The run's wall-clock limit, seconds (None: none).
    max_seconds: Option<f64>,
}

/// Which progress reports become lines of output.log: the first of a task, every further tenth,
/// one at least every 10 s while it runs, and the last.
#[derive(Debug, Default)]
pub struct ProgressLog {
    task: Option<(String, usize)>,
    tenth: usize,
    at: Option<std::time::Instant>,
}

impl ProgressLog {
    /// The line to log for `done` of `total` steps of `what` at `now`, if one is due:
    /// "ident::scan: 4/11 (36 %)".
    pub fn line(
        &mut self,
        what: &str,
        done: usize,
        total: usize,
        now: std::time::Instant,
    ) -> Option<String> {
        if total == 0 {
            return None;
        }
        let tenth = done.min(total) * 10 / total;
        let last = self.task.as_ref();
        let repeat = last.is_some_and(|(w, d)| w == what && *d == done);
        let same = last.is_some_and(|(w, d)| w == what && *d <= done);
        let stale = self
            .at
            .is_none_or(|t| now.duration_since(t) >= std::time::Duration::from_secs(10));
        // the same report again says something only after a while
        let due = if repeat {
            stale
        } else {
            !same || tenth > self.tenth || done >= total || stale
        };
        self.task = Some((what.to_string(), done));
        if !due {
            return None;
        }
        self.tenth = tenth;
        self.at = Some(now);
        Some(format!(
            "{what}: {done}/{total} ({} %)",
            done.min(total) * 100 / total
        ))
    }
}

/// `YYYY-MM-DDTHH:MM:SS.mmmZ` for a time since the Unix epoch.
pub fn utc_timestamp(t: SystemTime) -> String {
    let d = t.duration_since(UNIX_EPOCH).unwrap_or_default();
    let secs = d.as_secs() as i64;
    let (days, rem) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    let (y, m, dd) = crate::io::civil_from_days(days);
    format!(
        "{y:04}-{m:02}-{dd:02}T{:02}:{:02}:{:02}.{:03}Z",
        rem / 3600,
        (rem / 60) % 60,
        rem % 60,
        d.subsec_millis()
    )
}

/// A new run folder `<base>/<UTC timestamp>-<stem>` (`-2`, `-3`, … if taken); never an existing one.
pub fn new_run_dir(base: &Path, stem: &str, now: SystemTime) -> Result<PathBuf, RunError> {
    std::fs::create_dir_all(base).map_err(|e| {
        RunError::Invalid(format!(
            "cannot create the runs folder `{}`: {}",
            base.display(),
            os_message(&e)
        ))
    })?;
    let ts: String = utc_timestamp(now)
        .chars()
        .map(|c| if c == ':' { '-' } else { c })
        .collect();
    for k in 1..10_000 {
        let name = if k == 1 {
            format!("{ts}-{stem}")
        } else {
            format!("{ts}-{stem}-{k}")
        };
        let p = base.join(name);
        match std::fs::create_dir(&p) {
            Ok(()) => return Ok(p),
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
            Err(e) => {
                return Err(RunError::Invalid(format!(
                    "cannot create run folder `{}`: {}",
                    p.display(),
                    os_message(&e)
                )))
            }
        }
    }
    Err(RunError::Invalid(format!(
        "no free run folder name under `{}`",
        base.display()
    )))
}

fn write_text(path: &Path, text: &[u8]) -> Result<FileDigest, RunError> {
    write_atomic(path, None, |w| {
        w.write_all(text)?;
        Ok(())
    })
    .map_err(RunError::from)
}

/// Replaces `path` atomically: the new content is written beside it under a name no glob for
/// the file matches (`.name.<random>.<pid>.part`), synced, and renamed over it, so that a reader
/// sees the old file or the new one, never a part.
pub fn replace_atomic(path: &Path, bytes: &[u8]) -> Result<(), RunError> {
    use std::io::Write;
    let write = || -> std::io::Result<()> {
        let mut f = crate::io::temp_beside(path, false)?;
        f.write_all(bytes)?;
        f.as_file().sync_all()?;
        crate::io::replace_with(f.into_temp_path(), path)
    };
    write().map_err(|e| {
        RunError::Invalid(format!(
            "cannot write `{}`: {}",
            path.display(),
            os_message(&e)
        ))
    })
}

/// The lock file of a run folder: held (flock, exclusive) by the one `reverso run` or `resume`
/// that writes the folder; it names its holder.
pub const LOCK: &str = ".reverso.lock";

/// The exclusive lock on a run folder, released when dropped (or when the process ends, however
/// it ends: the kernel drops a dead process's flock).
struct RunLock {
    _file: std::fs::File,
}

impl RunLock {
    /// Takes the folder's lock, or says who holds it.
    fn take(dir: &Path) -> Result<RunLock, RunError> {
        use std::io::{Read, Seek, Write};
        let path = dir.join(LOCK);
        let mut f = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .map_err(|e| {
                RunError::Invalid(format!(
                    "cannot open the run folder's lock `{}`: {}",
                    path.display(),
                    os_message(&e)
                ))
            })?;
        #[cfg(unix)]
        {
            use std::os::unix::io::AsRawFd;
            // SAFETY: flock(2) on a descriptor this function owns; no memory is touched.
            let r = unsafe { libc::flock(f.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) };
            if r != 0 {
                let mut holder = String::new();
                let _ = f.read_to_string(&mut holder);
                let holder = holder.trim();
                let pid = holder
                    .split_whitespace()
                    .nth(1)
                    .unwrap_or("?")
                    .trim_end_matches(',');
                return Err(RunError::Invalid(format!(
                    "the run folder `{}` is in use: {} holds its lock; wait for that run to end, \
                     or stop it (Ctrl-C in its terminal, or kill -INT {pid}) and then `reverso \
                     resume` it",
                    dir.display(),
                    if holder.is_empty() {
                        "another reverso".to_string()
                    } else {
                        holder.to_string()
                    }
                )));
            }
        }
        let me = format!(
            "reverso pid {}, since {}\n",
            std::process::id(),
            utc_timestamp(SystemTime::now())
        );
        let _ = f
            .set_len(0)
            .and_then(|_| f.rewind())
            .and_then(|_| f.write_all(me.as_bytes()));
        Ok(RunLock { _file: f })
    }
}

/// What `reverso resume` reads back from an interrupted run's `run.json`.
#[derive(serde::Deserialize)]
struct RecordedRun {
    script: RecordedScript,
    root: String,
    #[serde(default)]
    allow: Vec<String>,
    #[serde(default)]
    allow_exec: Vec<String>,
    #[serde(default)]
    source_date_epoch: Option<String>,
    #[serde(default)]
    attempt: u32,
    #[serde(default)]
    params: serde_json::Map<String, serde_json::Value>,
    #[serde(default)]
    outcome: String,
    #[serde(default)]
    finished: String,
}

#[derive(serde::Deserialize)]
struct RecordedScript {
    path: String,
    copy: String,
    sha256: String,
}

/// A `rig::command` rig's exchange file (`rig_drive_NNN`, `rig2_response_NNN`, `.rig3_play_NNN.pid`):
/// the play a killed attempt left under way, which the resumed run takes over.
fn program_rig_file(name: &str) -> bool {
    let n = name.strip_prefix('.').unwrap_or(name);
    let Some(rest) = n.strip_prefix("rig") else {
        return false;
    };
    let rest = rest.trim_start_matches(|c: char| c.is_ascii_digit());
    rest.starts_with("_drive_") || rest.starts_with("_response_") || rest.starts_with("_play_")
}

/// The files of an interrupted attempt that are not the run's record (script copy, journal,
/// recorded plays, run.json, output.log, the rig's exchange files, earlier attempts) are moved
/// into `attempt_N/`, so that the resumed run writes its own without replacing anything.
fn set_attempt_aside(dir: &Path, copy: &str, attempt: u32) -> Result<Option<PathBuf>, RunError> {
    let keep = |name: &str| {
        name == copy
            || name == crate::rig::journal::JOURNAL
            || name == "plays"
            || name == "run.json"
            || name == "output.log"
            || name == LOCK
            || program_rig_file(name)
            || name.starts_with("attempt_")
    };
    let entries = std::fs::read_dir(dir).map_err(|e| {
        RunError::Invalid(format!(
            "cannot list the run folder `{}`: {}",
            dir.display(),
            os_message(&e)
        ))
    })?;
    let mut moved = None;
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().to_string();
        if keep(&name) {
            continue;
        }
        if name.starts_with('.') && name.ends_with(".part") {
            // a temporary file of the killed attempt: never a complete file
            let _ = std::fs::remove_file(e.path());
            continue;
        }
        let aside = dir.join(format!("attempt_{attempt}"));
        std::fs::create_dir_all(&aside).map_err(|er| {
            RunError::Invalid(format!(
                "cannot create `{}`: {}",
                aside.display(),
                os_message(&er)
            ))
        })?;
        std::fs::rename(e.path(), aside.join(&name)).map_err(|er| {
            RunError::Invalid(format!(
                "cannot set `{}` aside: {}",
                e.path().display(),
                os_message(&er)
            ))
        })?;
        moved = Some(aside);
    }
    Ok(moved)
}

fn json_params(params: &[(String, String)]) -> serde_json::Map<String, serde_json::Value> {
    params
        .iter()
        .map(|(k, v)| {
            let j = match Param::parse(v) {
                Param::Int(i) => serde_json::Value::from(i),
                Param::Float(f) => serde_json::Value::from(f),
                Param::Bool(b) => serde_json::Value::from(b),
                Param::Text(t) => serde_json::Value::from(t),
            };
            (k.clone(), j)
        })
        .collect()
}

/// Reads and checks a campaign's text: (display name, text, root folder, file name).
fn load(source: &Source) -> Result<(String, String, PathBuf, String), RunError> {
    match source {
        Source::File(p) => {
            let bytes = std::fs::read(p).map_err(|e| {
                RunError::Invalid(format!(
                    "cannot read campaign `{}`: {}",
                    p.display(),
                    os_message(&e)
                ))
            })?;
            let text = String::from_utf8(bytes).map_err(|e| {
                RunError::Invalid(format!(
                    "campaign `{}` is not UTF-8 text (byte offset {})",
                    p.display(),
                    e.utf8_error().valid_up_to()
                ))
            })?;
            let root = match p.parent() {
                Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
                _ => PathBuf::from("."),
            };
            let fname = p
                .file_name()
                .map(|f| f.to_string_lossy().to_string())
                .unwrap_or_else(|| "campaign.rhai".into());
            Ok((p.display().to_string(), text, root, fname))
        }
        Source::Embedded { name, text, root } => {
            Ok((name.clone(), text.clone(), root.clone(), name.clone()))
        }
        Source::Resume { dir, .. } => {
            let r = recorded_run(dir)?;
            let copy = dir.join(&r.script.copy);
            let text = std::fs::read_to_string(&copy).map_err(|e| {
                RunError::Invalid(format!(
                    "cannot read the run's copy of its campaign `{}`: {}",
                    copy.display(),
                    os_message(&e)
                ))
            })?;
            if crate::io::sha256_hex(text.as_bytes()) != r.script.sha256 {
                return Err(RunError::Invalid(format!(
                    "`{}` is not the campaign the run started with (its SHA-256 differs from \
                     run.json's); a changed campaign is a new run: `reverso run`",
                    copy.display()
                )));
            }
            Ok((r.script.path, text, PathBuf::from(r.root), r.script.copy))
        }
    }
}

fn recorded_run(dir: &Path) -> Result<RecordedRun, RunError> {
    let p = dir.join("run.json");
    let text = std::fs::read(&p).map_err(|e| {
        RunError::Invalid(format!(
            "`{}` is not a run folder: cannot read its run.json ({}); resume takes the folder a \
             run wrote",
            dir.display(),
            os_message(&e)
        ))
    })?;
    serde_json::from_slice(&text).map_err(|e| {
        RunError::Invalid(format!(
            "`{}`: not a run record reverso can resume ({e})",
            p.display()
        ))
    })
}

/// A file whose name starts with `_` is a module — imported by campaigns, never run as one.
fn refuse_module(path: &Path) -> Result<(), RunError> {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().to_string())
        .unwrap_or_default();
    if name.starts_with('_') && name.ends_with(".rhai") {
        let stem = name.trim_end_matches(".rhai");
        return Err(RunError::Invalid(format!(
            "`{}` is a module, not a campaign (a name starting with _ is imported: `import \"{stem}\" \
             as m;` from a campaign beside it); rename it without the _ to run it",
            path.display()
        )));
    }
    Ok(())
}

/// Runs one campaign. A campaign that fails is an `Outcome` with `passed: false`; `Err` means the
/// runner itself could not do its job.
///
/// From its first moment the run folder holds the script's copy, a `run.json` whose outcome is
/// "running", the play journal, and `output.log`, which grows line by line as the campaign
/// prints; each is valid after a kill at any point (run.json is replaced atomically, the journal
/// and the log are appended to). `Source::Resume` continues an interrupted run in its own folder. A module (`_name.rhai`) is
/// refused.
pub fn run_campaign(cfg: &RunConfig, reporter: Rc<dyn Reporter>) -> Result<Outcome, RunError> {
    if let Source::File(p) = &cfg.source {
        refuse_module(p)?;
    }
    let (name, text, root, fname) = load(&cfg.source)?;
    let stem = Path::new(&fname)
        .file_stem()
        .map(|s| s.to_string_lossy().to_string())
        .unwrap_or_else(|| "campaign".into());
    let started = SystemTime::now();
    let clock = Instant::now();
    let mut allow = cfg.allow.clone();
    let mut allow_exec = cfg.allow_exec.clone();
    let mut params = cfg.params.clone();
    let mut attempt = 1;
    crate::interrupt::install();
    let lock;
    let (run_dir, script_digest) = match &cfg.source {
        Source::Resume { dir, again } => {
            // a run folder (its run.json says so), then its lock: nothing of a run still going
            // is read as final, or moved
            recorded_run(dir)?;
            lock = RunLock::take(dir)?;
            // the lock is ours: every temporary file in the folder is a killed attempt's
            crate::io::remove_stale_parts_within(dir);
            let r = recorded_run(dir)?;
            // a run that failed (a controller timed out, the time limit, a limit) goes on from
            // its last play; one that passed is done
            if r.outcome == "passed" && !again {
                return Err(RunError::Invalid(format!(
                    "`{}` holds a run that passed (at {}): there is nothing to resume; `reverso \
                     resume --again {}` runs it again (its results are set aside in attempt_{}/ \
                     first), `reverso run` starts a new run",
                    dir.display(),
                    r.finished,
                    dir.display(),
                    r.attempt.max(1)
                )));
            }
            attempt = r.attempt.max(1) + 1;
            allow.extend(r.allow.iter().map(PathBuf::from));
            allow_exec.extend(r.allow_exec.iter().map(PathBuf::from));
            if params.is_empty() {
                params = r
                    .params
                    .iter()
                    .map(|(k, v)| {
                        let v = match v {
                            serde_json::Value::String(s) => s.clone(),
                            other => other.to_string(),
                        };
                        (k.clone(), v)
                    })
                    .collect();
            }
            if let Some(e) = &r.source_date_epoch {
                std::env::set_var("SOURCE_DATE_EPOCH", e);
            }
            set_attempt_aside(dir, &fname, attempt - 1)?;
            (dir.clone(), crate::io::digest_of(text.as_bytes()))
        }
        _ => {
            let d = new_run_dir(&cfg.out_base, &stem, started)?;
            lock = RunLock::take(&d)?;
            let digest = write_text(&d.join(&fname), text.as_bytes())?;
            (d, digest)
        }
    };
    let journal = crate::rig::journal::Journal::open(&run_dir)?;
    let journal = Rc::new(std::cell::RefCell::new(journal));
    let allow_text: Vec<String> = allow.iter().map(|p| p.display().to_string()).collect();
    let exec_text: Vec<String> = allow_exec.iter().map(|p| p.display().to_string()).collect();
    let epoch = std::env::var("SOURCE_DATE_EPOCH").ok();
    let root_text = root
        .canonicalize()
        .unwrap_or_else(|_| root.clone())
        .display()
        .to_string();
    let limits_record = LimitsRecord {
        max_operations: cfg.limits.max_operations,
        max_call_levels: cfg.limits.max_call_levels,
        max_string_size: cfg.limits.max_string_size,
        max_array_size: cfg.limits.max_array_size,
        max_map_size: cfg.limits.max_map_size,
        max_memory: crate::budget::budget(),
        max_seconds: crate::budget::max_seconds(),
    };
    let record_json = |outcome: &'static str,
                       error: Option<&ScriptError>,
                       records: &Records,
                       finished: SystemTime,
                       seconds: f64|
     -> Result<String, RunError> {
        let j = journal.borrow();
        let record = RunRecord {
            tool: "reverso",
            version: VERSION,
            script: ScriptRecord {
                copy: &fname,
                path: &name,
                sha256: &script_digest.sha256,
                bytes: script_digest.bytes,
            },
            run_dir: run_dir.display().to_string(),
            root: root_text.clone(),
            allow: allow_text.clone(),
            allow_exec: exec_text.clone(),
            source_date_epoch: epoch.clone(),
            attempt,
            replayed: j.replayed(),
            plays: j.recorded_plays().max(j.plays()),
            params: json_params(&params),
            started: utc_timestamp(started),
            finished: utc_timestamp(finished),
            seconds,
            outcome,
            error: error.map(|e| ErrorRecord {
                message: &e.message,
                location: e.location.as_deref(),
                rendered: &e.rendered,
            }),
            limits: LimitsRecord { ..limits_record },
            records,
        };
        serde_json::to_string_pretty(&record)
            .map_err(|e| RunError::Invalid(format!("cannot encode run.json: {e}")))
    };
    let run_json = run_dir.join("run.json");
    replace_atomic(
        &run_json,
        record_json("running", None, &Records::default(), started, 0.0)?.as_bytes(),
    )?;
    let log_path = run_dir.join("output.log");
    let log = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&log_path)
        .map_err(|e| {
            RunError::Invalid(format!(
                "cannot open `{}`: {}",
                log_path.display(),
                os_message(&e)
            ))
        })?;
    let log = Rc::new(std::cell::RefCell::new(log));
    let echo_reporter = reporter.clone();
    let echo_name = name.clone();
    let echo = cfg.echo;
    let echo_log = log.clone();
    let session = Rc::new(
        Session::new(
            name.clone(),
            &root,
            &allow,
            &run_dir,
            Box::new(move |line| {
                use std::io::Write;
                let _ = writeln!(echo_log.borrow_mut(), "{}", line.text);
                if echo {
                    echo_reporter.output(&echo_name, line)
                }
            }),
        )
        .map_err(RunError::Invalid)?,
    );
    session.allow_exec(&allow_exec).map_err(RunError::Invalid)?;
    session.set_journal(journal.clone());
    if attempt > 1 {
        let n = journal.borrow().recorded_plays();
        session.output(
            "resume",
            &format!(
                "--- resumed (attempt {attempt}): the journal holds {}, answered without \
                 touching the rig; the rig plays from play {n} on ---",
                crate::human::count(n, "recorded play", "recorded plays")
            ),
        );
    }
    // progress reaches output.log as plain timestamped lines whatever the terminal (a logged
    // overnight run shows how far it got), and the terminal's bars unless --quiet
    let r = reporter.clone();
    let progress_log = log.clone();
    let throttle = std::cell::RefCell::new(ProgressLog::default());
    session.set_progress(Box::new(move |what, done, total| {
        if echo {
            r.progress(what, done, total);
        }
        if let Some(line) = throttle
            .borrow_mut()
            .line(what, done, total, std::time::Instant::now())
        {
            use std::io::Write;
            let _ = writeln!(
                progress_log.borrow_mut(),
                "[{}] {line}",
                utc_timestamp(SystemTime::now())
            );
        }
    }));
    let error: Option<ScriptError> =
        crate::script::run_campaign(session.clone(), &cfg.limits, &name, &text, &params).err();
    let finished = SystemTime::now();
    let seconds = clock.elapsed().as_secs_f64();
    let records = session.records.borrow().clone();
    let failed_checks: Vec<String> = records
        .checks
        .iter()
        .filter(|c| !c.passed)
        .map(|c| {
            let msg = if c.message.is_empty() {
                "(no message)"
            } else {
                &c.message
            };
            format!("{} failed at {}: {msg}", c.kind, c.at)
        })
        .collect();
    let interrupted = crate::interrupt::requested();
    let passed = error.is_none() && failed_checks.is_empty() && interrupted.is_none();
    if let Some(e) = &error {
        use std::io::Write;
        let _ = write!(log.borrow_mut(), "{}", e.rendered);
    }
    let _ = log.borrow_mut().sync_all();
    let json = record_json(
        if interrupted.is_some() {
            "interrupted"
        } else if passed {
            "passed"
        } else {
            "failed"
        },
        error.as_ref(),
        &records,
        finished,
        seconds,
    )?;
    replace_atomic(&run_json, json.as_bytes())?;
    let (plays, replayed) = {
        let j = journal.borrow();
        (j.recorded_plays().max(j.plays()), j.replayed())
    };
    drop(lock);
    Ok(Outcome {
        script: name,
        passed,
        error: error.as_ref().map(|e| e.rendered.clone()),
        error_message: error.as_ref().map(|e| e.message.clone()),
        error_location: error.as_ref().and_then(|e| e.location.clone()),
        failures: failed_checks,
        run_dir,
        interrupted: interrupted.map(str::to_string),
        plays,
        replayed,
        attempt,
        seconds,
        output: records.output,
    })
}

/// True for a folder a run wrote (it has a run.json or a play journal), finished or crashed.
pub fn is_run_folder(p: &Path) -> bool {
    crate::rig::journal::is_run_folder(p)
}

/// Every `*.rhai` campaign under `paths` (files given directly are taken as they are, but a
/// module — a name starting with `_` — is refused; in folders, modules are left out), sorted,
/// without duplicates.
pub fn discover(paths: &[PathBuf]) -> Result<Vec<PathBuf>, RunError> {
    let mut out = Vec::new();
    fn walk(dir: &Path, out: &mut Vec<PathBuf>) -> Result<(), RunError> {
        let rd = std::fs::read_dir(dir).map_err(|e| {
            RunError::Invalid(format!(
                "cannot list `{}`: {}",
                dir.display(),
                os_message(&e)
            ))
        })?;
        let mut entries: Vec<PathBuf> = rd.filter_map(|e| e.ok().map(|e| e.path())).collect();
        entries.sort();
        for p in entries {
            let name = p.file_name().map(|n| n.to_string_lossy().to_string());
            let hidden = name.as_deref().is_some_and(|n| n.starts_with('.'));
            if p.is_dir() {
                // run folders hold copies of campaigns; they are records, not tests (a crashed
                // run has its journal or run.json from its first moment)
                if !hidden && !is_run_folder(&p) {
                    walk(&p, out)?;
                }
            } else if p.extension().is_some_and(|e| e == "rhai")
                && !hidden
                && !name.as_deref().is_some_and(|n| n.starts_with('_'))
            {
                out.push(p);
            }
        }
        Ok(())
    }
    for p in paths {
        if p.is_dir() {
            walk(p, &mut out)?;
        } else if p.is_file() {
            refuse_module(p)?;
            out.push(p.clone());
        } else {
            return Err(RunError::Invalid(format!(
                "`{}`: no such file or folder",
                p.display()
            )));
        }
    }
    out.dedup();
    Ok(out)
}

/// The SOURCE_DATE_EPOCH `reverso test` gives a campaign: a time from its SHA-256, within
/// 2000-01-01 … 2033-05-18 (so that RPC DATE records are plausible dates).
pub fn epoch_of(script: &[u8]) -> u64 {
    let h = crate::io::sha256_hex(script);
    let v = u64::from_str_radix(&h[..12], 16).unwrap_or(0);
    946_684_800 + v % 1_050_000_000
}

/// Runs every campaign found under `paths` (with `shard` (k, n): only those whose file name is in
/// shard k of n, `io::shard_of`); each gets its own run folder under `base.out_base`.
pub fn run_tests(
    paths: &[PathBuf],
    base: &RunConfig,
    shard: Option<(u64, u64)>,
    reporter: Rc<dyn Reporter>,
) -> Result<Vec<Outcome>, RunError> {
    let mut files = discover(paths)?;
    if let Some((k, n)) = shard {
        files.retain(|f| {
            let name = f
                .file_name()
                .map_or(String::new(), |s| s.to_string_lossy().into_owned());
            crate::io::shard_of(&name, n) == k
        });
    }
    let total = files.len();
    let mut outcomes = Vec::with_capacity(total);
    let given_epoch = std::env::var_os("SOURCE_DATE_EPOCH");
    for (i, f) in files.into_iter().enumerate() {
        if given_epoch.is_none() {
            // same script, same bytes: the DATE of RPC files from the script's hash
            if let Ok(text) = std::fs::read(&f) {
                std::env::set_var("SOURCE_DATE_EPOCH", epoch_of(&text).to_string());
            }
        }
        let cfg = RunConfig {
            source: Source::File(f),
            ..base.clone()
        };
        let o = run_campaign(&cfg, reporter.clone())?;
        reporter.test_result(i + 1, total, &o);
        outcomes.push(o);
        // Ctrl-C or SIGTERM: the campaign under way stopped cleanly; the others are not started
        if crate::interrupt::requested().is_some() {
            break;
        }
    }
    if given_epoch.is_none() {
        std::env::remove_var("SOURCE_DATE_EPOCH");
    }
    if total > 0 {
        reporter.test_summary(&outcomes);
    }
    Ok(outcomes)
}

/// `text` with the five XML special characters escaped and the characters XML 1.0 cannot hold
/// (controls other than tab, newline and carriage return) left out.
fn xml_escape(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for c in text.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&apos;"),
            '\t' | '\n' | '\r' => out.push(c),
            c if (c as u32) < 0x20 || c == '\u{FFFE}' || c == '\u{FFFF}' => {}
            c => out.push(c),
        }
    }
    out
}

/// The JUnit XML of a `test` run: one `testsuite` of one `testcase` per campaign (its name the
/// script, its class the script's folder, its time in seconds), a failed campaign's `failure`
/// with the error's message as the attribute and the full rendering, location and failed
/// checks as its text, and the campaign's output as `system-out` — the form Jenkins, GitLab
/// and GitHub test reporters read.
pub fn junit_xml(outcomes: &[Outcome]) -> String {
    use std::fmt::Write as _;
    let failures = outcomes.iter().filter(|o| !o.passed).count();
    let total: f64 = outcomes.iter().map(|o| o.seconds).sum();
    let mut x = String::from("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n");
    let _ = writeln!(
        x,
        "<testsuites name=\"reverso test\" tests=\"{}\" failures=\"{failures}\" errors=\"0\" \
         time=\"{total:.3}\">",
        outcomes.len()
    );
    let _ = writeln!(
        x,
        "  <testsuite name=\"campaigns\" tests=\"{}\" failures=\"{failures}\" errors=\"0\" \
         skipped=\"0\" time=\"{total:.3}\">",
        outcomes.len()
    );
    for o in outcomes {
        let path = Path::new(&o.script);
        let class = path
            .parent()
            .map(|p| p.display().to_string())
            .filter(|p| !p.is_empty())
            .unwrap_or_else(|| ".".into())
            .replace(['/', '\\'], ".");
        let _ = write!(
            x,
            "    <testcase name=\"{}\" classname=\"{}\" file=\"{}\" time=\"{:.3}\">",
            xml_escape(&o.script),
            xml_escape(&class),
            xml_escape(&o.script),
            o.seconds
        );
        if !o.passed {
            let message = o
                .error_message
                .clone()
                .or_else(|| o.failures.first().cloned())
                .unwrap_or_else(|| "the campaign failed".into());
            let message = match &o.error_location {
                Some(l) if !message.contains(l.as_str()) => format!("{message} (at {l})"),
                _ => message,
            };
            let mut body = String::new();
            if let Some(e) = &o.error {
                body.push_str(e);
                body.push('\n');
            }
            for f in &o.failures {
                body.push_str(f);
                body.push('\n');
            }
            let _ = write!(
                x,
                "\n      <failure message=\"{}\" type=\"{}\">{}</failure>",
                xml_escape(&message),
                if o.error.is_some() { "error" } else { "check" },
                xml_escape(&body)
            );
        }
        if !o.output.is_empty() {
            let out: String = o.output.iter().map(|l| format!("{}\n", l.text)).collect();
            let _ = write!(x, "\n      <system-out>{}</system-out>", xml_escape(&out));
        }
        let _ = writeln!(
            x,
            "{}</testcase>",
            if o.passed && o.output.is_empty() {
                ""
            } else {
                "\n    "
            }
        );
    }
    x.push_str("  </testsuite>\n</testsuites>\n");
    x
}

/// Writes the JUnit XML of a test run to `path`, atomically (a CI server never reads half a
/// file); a report of an earlier run there is replaced — it is a report, not recorded data.
pub fn write_junit(path: &Path, outcomes: &[Outcome]) -> Result<(), RunError> {
    let xml = junit_xml(outcomes);
    let fail = |m: String| RunError::Invalid(format!("--junit `{}`: {m}", path.display()));
    if path.is_dir() {
        return Err(fail(
            "is a folder; give a file name, e.g. --junit reverso-junit.xml".into(),
        ));
    }
    let tmp = crate::io::temp_beside(path, false).map_err(|e| {
        fail(format!(
            "cannot write beside it: {}",
            crate::io::os_message(&e)
        ))
    })?;
    let (mut file, tmp) = tmp.into_parts();
    use std::io::Write as _;
    file.write_all(xml.as_bytes())
        .and_then(|_| file.sync_all())
        .map_err(|e| fail(format!("write failed: {}", crate::io::os_message(&e))))?;
    drop(file);
    crate::io::replace_with(tmp, path)
        .map_err(|e| fail(format!("cannot be placed: {}", crate::io::os_message(&e))))
}

/// Compiles a campaign without running it; `Err` holds the rendered error.
pub fn check_script(path: &Path, limits: &Limits) -> Result<Result<(), ScriptError>, RunError> {
    let (name, text, root, _) = load(&Source::File(path.to_path_buf()))?;
    let tmp = std::env::temp_dir();
    let session = Rc::new(
        Session::new(name.clone(), &root, &[], &tmp, Box::new(|_| {}))
            .map_err(RunError::Invalid)?,
    );
    Ok(crate::script::check_campaign(session, limits, &name, &text))
}

/// What `reverso info` shows of a file.
#[derive(Debug, Clone, Serialize)]
pub struct FileInfo {
    /// The file.
    pub path: String,
    /// Its format.
    pub format: &'static str,
    /// Size and SHA-256.
    pub bytes: u64,
    /// SHA-256 of the file.
    pub sha256: String,
    /// Sampling frequency, Hz.
    pub fs: f64,
    /// Samples per channel.
    pub samples: usize,
    /// Duration, s.
    pub duration: f64,
    /// Per channel: name, unit, min, max, mean, rms.
    pub channels: Vec<ChannelInfo>,
    /// The file's header records in order (RPC III), for `--verbose`.
    pub header: Vec<(String, String)>,
    /// A TDMS or MDF4 file of several groups with data read without `--group`: the group
    /// shown, then every group of the file (one line each); empty otherwise.
    pub groups: Vec<String>,
}

/// Statistics of one channel.
#[derive(Debug, Clone, Serialize)]
pub struct ChannelInfo {
    /// Name.
    pub name: String,
    /// Unit.
    pub unit: String,
    /// Smallest value.
    pub min: f64,
    /// Largest value.
    pub max: f64,
    /// Mean.
    pub mean: f64,
    /// Root mean square.
    pub rms: f64,
}

/// Reads `path` with its progress (MiB read) going to `reporter`.
fn read_reported(
    path: &Path,
    opts: &crate::io::ReadOptions,
    reporter: &dyn Reporter,
) -> Result<(crate::signal::Signals, crate::io::FileDigest), RunError> {
    let what = format!("reading {} (MiB)", path.display());
    crate::io::read_path_with_progress(path, opts, &mut |d, t| {
        reporter.progress(&what, (d >> 20) as usize, ((t >> 20) as usize).max(1))
    })
    .map_err(RunError::from)
}

/// Reads a file and describes it; the reading's progress goes to `reporter`.
pub fn file_info(
    path: &Path,
    ro: &crate::io::ReadOptions,
    reporter: &dyn Reporter,
) -> Result<FileInfo, RunError> {
    let format = crate::io::Format::from_path(path).map_err(RunError::from)?;
    check_read_options(format, ro, "")?;
    // a TDMS or MDF4 file of several groups with data: every group listed, the first shown
    let mut ro = ro.clone();
    let mut groups = Vec::new();
    if ro.group.is_none() && matches!(format, crate::io::Format::Tdms | crate::io::Format::Mdf) {
        let listing = crate::io::group_listing(path)?;
        let with: Vec<usize> = (0..listing.len()).filter(|&k| listing[k].2).collect();
        if with.len() > 1 {
            let name = &listing[with[0]].0;
            let unique = listing.iter().filter(|(n, _, _)| n == name).count() == 1;
            ro.group = Some(if unique && !name.is_empty() {
                name.clone()
            } else {
                with[0].to_string()
            });
            groups = listing.iter().map(|(_, l, _)| l.clone()).collect();
            groups.insert(0, format!("{} `{name}`", with[0]));
        }
    }
    let (sig, digest) = read_reported(path, &ro, reporter)?;
    let (min, max, mean, rms) = (sig.min(), sig.max(), sig.mean(), sig.rms());
    Ok(FileInfo {
        path: path.display().to_string(),
        format: format.name(),
        bytes: digest.bytes,
        sha256: digest.sha256,
        fs: sig.fs(),
        samples: sig.len(),
        duration: sig.duration(),
        channels: (0..sig.channels())
            .map(|i| ChannelInfo {
                name: sig.names()[i].clone(),
                unit: sig.units()[i].clone(),
                min: min[i],
                max: max[i],
                mean: mean[i],
                rms: rms[i],
            })
            .collect(),
        header: sig.meta().to_vec(),
        groups,
    })
}

/// Refuses the read options (`--fs`, `--variable`, `--group`) that do not apply to a file of
/// `format` (`input`: " input" for convert, "" for info), with what they are for.
fn check_read_options(
    format: crate::io::Format,
    ro: &crate::io::ReadOptions,
    input: &str,
) -> Result<(), RunError> {
    use crate::io::Format;
    let bad = |m: String| Err(RunError::Invalid(m));
    if ro.fs.is_some() && ![Format::Csv, Format::Mat, Format::Tdms, Format::Mdf].contains(&format) {
        return bad(format!(
            "--fs is for a CSV{input} without a time column or `# fs:` line, or a MAT-file, \
             TDMS group or MDF4 channel group without a time base; a {} file gives its own",
            format.name()
        ));
    }
    if let Some(fs) = ro.fs {
        if !(fs.is_finite() && fs > 0.0 && fs <= 1e7) {
            return bad(format!(
                "--fs {fs}: give the sampling frequency in Hz, e.g. --fs 512"
            ));
        }
    }
    if ro.variable.is_some() && format != Format::Mat {
        return bad(format!(
            "--variable names the variable of a MAT-file{input}"
        ));
    }
    if ro.group.is_some() && format != Format::Tdms && format != Format::Mdf {
        return bad(format!(
            "--group names the group of a TDMS{input} or the channel group of an MDF4{input}; \
             a {} file has none",
            format.name()
        ));
    }
    Ok(())
}

/// What `reverso convert` may be told.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ConvertOptions {
    /// Sampling frequency of a CSV input without a time column or `# fs:` line, Hz.
    pub fs: Option<f64>,
    /// The engineering value of integer full scale of an integer WAV, read or written.
    pub full_scale: Option<f64>,
    /// RPC III output as 32-bit floats instead of int16 with a per-channel scale.
    pub float: bool,
    /// WAV output as integers of this many bits (8, 16, 24, 32) instead of 32-bit floats.
    pub bits: Option<u16>,
    /// The variable of a MAT-file input.
    pub variable: Option<String>,
    /// The group of a TDMS input, the channel group of an MDF4 input.
    pub group: Option<String>,
    /// Only these channels of the input, in this order.
    pub channels: Option<Vec<String>>,
    /// UFF output as binary 58b.
    pub binary: bool,
}

/// Converts `input` into `output` (the format by extension), keeping what the target can hold:
/// returns the signals and one line for everything it could not keep (names and units in a WAV,
/// RPC header records in CSV or WAV, resolution in int16 or in 32-bit floats). Options that do
/// not apply to the formats, an unknown output extension and an output that exists are refused
/// before the input is read.
pub fn convert(
    input: &Path,
    output: &Path,
    o: &ConvertOptions,
    reporter: Rc<dyn Reporter>,
) -> Result<(crate::signal::Signals, Vec<String>), RunError> {
    use crate::io::{Format, WavSample};
    let (from, to) = (Format::from_path(input)?, Format::from_path(output)?);
    let bad = |m: String| Err(RunError::Invalid(m));
    if output.exists() {
        return Err(crate::io::IoError::new(Some(to), output, crate::io::EXISTS).into());
    }
    let ro = crate::io::ReadOptions {
        fs: o.fs,
        full_scale: if from == Format::Wav {
            o.full_scale
        } else {
            None
        },
        variable: o.variable.clone(),
        group: o.group.clone(),
        channels: o.channels.clone(),
    };
    check_read_options(from, &ro, " input")?;
    if matches!(to, Format::Tdms | Format::Mdf) {
        return bad(format!(
            "Reverso reads {} files but does not write them; convert to .mat, .uff, .csv, \
             .rsp or .wav",
            to.name()
        ));
    }
    if o.binary && to != Format::Uff {
        return bad("--binary is for UFF output (binary 58b instead of ASCII)".into());
    }
    if o.float && to != Format::Rpc {
        return bad(format!(
            "--float is for RPC III output (32-bit floats instead of int16); a {} file {}",
            to.name(),
            if to == Format::Wav {
                "is written as 32-bit floats unless --bits is given"
            } else {
                "is text at full precision"
            }
        ));
    }
    if o.bits.is_some() && to != Format::Wav {
        return bad("--bits is for WAV output (integer samples of that many bits)".into());
    }
    if o.full_scale.is_some() && from != Format::Wav && (to != Format::Wav || o.bits.is_none()) {
        return bad(
            "--full-scale is the engineering value of integer full scale of a WAV: of an \
             integer WAV input, or of a WAV output with --bits"
                .into(),
        );
    }
    if let Some(fsc) = o.full_scale {
        if !(fsc.is_finite() && fsc > 0.0) {
            return bad(format!("--full-scale {fsc} must be a positive number"));
        }
    }
    let (sig, _) = read_reported(input, &ro, &*reporter)?;
    let mut wo = crate::io::WriteOptions {
        uff_binary: o.binary,
        ..Default::default()
    };
    if let Some(b) = o.bits {
        wo.wav_sample = WavSample::Int(b);
        wo.full_scale = o.full_scale;
    }
    if o.float {
        wo.rpc.data = crate::io::rpc::RpcData::FloatingPoint;
    }
    let to_progress = reporter.clone();
    let _progress = crate::progress::install(Rc::new(move |what: &str, done, total| {
        to_progress.progress(what, done, total)
    }));
    let lost = dropped(&sig, from, to, o);
    // a TDMS or MDF4 file's properties are no target's header records (an RPC III record holds
    // 96 bytes, the others none)
    let sig = if matches!(from, Format::Tdms | Format::Mdf) {
        sig.with_meta(Vec::new())
    } else {
        sig
    };
    crate::io::write_path(&sig, output, &wo)?;
    Ok((sig, lost))
}

/// What a conversion from `from` to `to` could not keep of `sig`.
fn dropped(
    sig: &crate::signal::Signals,
    from: crate::io::Format,
    to: crate::io::Format,
    o: &ConvertOptions,
) -> Vec<String> {
    use crate::io::Format;
    let mut out = Vec::new();
    if to == Format::Wav {
        let named: Vec<&str> = sig
            .names()
            .iter()
            .enumerate()
            .filter(|(i, n)| **n != crate::signal::default_name(*i))
            .map(|(_, n)| n.as_str())
            .collect();
        let units: Vec<&str> = sig
            .units()
            .iter()
            .filter(|u| !u.is_empty())
            .map(|u| u.as_str())
            .collect();
        if !named.is_empty() || !units.is_empty() {
            let list = |v: &[&str]| {
                let shown: Vec<String> = v.iter().take(6).map(|x| format!("`{x}`")).collect();
                let more = v.len().saturating_sub(6);
                if more > 0 {
                    format!("{} and {more} more", shown.join(", "))
                } else {
                    shown.join(", ")
                }
            };
            let mut parts = Vec::new();
            if !named.is_empty() {
                parts.push(format!("the channel names ({})", list(&named)));
            }
            if !units.is_empty() {
                parts.push(format!("the units ({})", list(&units)));
            }
            out.push(format!(
                "WAV holds no channel names or units: {} are not kept (write .csv or .rsp to \
                 keep them)",
                parts.join(" and ")
            ));
        }
    }
    // the header's own records (layout, scaling, names and units, which the target holds in
    // its own way) are no loss; the others are (TIME_TYPE, DATE, limits, a lab's own records)
    const LAYOUT: &[&str] = &[
        "FORMAT",
        "NUM_HEADER_BLOCKS",
        "NUM_PARAMS",
        "FILE_TYPE",
        "DATA_TYPE",
        "PTS_PER_FRAME",
        "PTS_PER_GROUP",
        "FRAMES",
        "CHANNELS",
        "DELTA_T",
        "INT_FULL_SCALE",
        "HALF_FRAMES",
        "REPEATS",
        "BYPASS_FILTER",
    ];
    let kept_elsewhere = |k: &str| {
        LAYOUT.contains(&k)
            || ["DESC.CHAN_", "UNITS.CHAN_", "SCALE.CHAN_", "MAP.CHAN_"]
                .iter()
                .any(|p| k.starts_with(p))
    };
    let lost: Vec<&str> = sig
        .meta()
        .iter()
        .map(|(k, _)| k.as_str())
        .filter(|k| !kept_elsewhere(k))
        .collect();
    if from == Format::Rpc && to != Format::Rpc && !lost.is_empty() {
        out.push(format!(
            "the RPC III header's {} ({}{}) {} not kept in {}",
            crate::human::count(lost.len(), "record", "records"),
            lost.iter().take(6).copied().collect::<Vec<_>>().join(", "),
            if lost.len() > 6 { ", …" } else { "" },
            if lost.len() == 1 { "is" } else { "are" },
            to.name()
        ));
    }
    if matches!(from, Format::Tdms | Format::Mdf) && !sig.meta().is_empty() {
        let keys: Vec<&str> = sig.meta().iter().map(|(k, _)| k.as_str()).collect();
        out.push(format!(
            "the {} file's {} ({}{}) {} not kept in {} (`reverso info -v` lists them)",
            from.name(),
            crate::human::count(keys.len(), "property", "properties"),
            keys.iter().take(6).copied().collect::<Vec<_>>().join(", "),
            if keys.len() > 6 { ", …" } else { "" },
            if keys.len() == 1 { "is" } else { "are" },
            to.name()
        ));
    }
    match to {
        Format::Rpc if !o.float => out.push(
            "RPC III int16: every channel is quantised to 1/32752 of its peak (io::quantisation \
             gives the step); --float keeps 32-bit floats"
                .into(),
        ),
        Format::Wav if o.bits.is_some() => out.push(format!(
            "WAV {}-bit integers: samples are quantised to steps of {} of full scale {}",
            o.bits.unwrap_or(16),
            crate::human::sig3(1.0 / 2f64.powi(i32::from(o.bits.unwrap_or(16)) - 1)),
            crate::human::sig3(o.full_scale.unwrap_or(1.0))
        )),
        Format::Uff if from != Format::Uff && !o.binary => out.push(
            "UFF 58 ASCII: samples are written with 12 significant digits (E20.12, a relative \
             resolution of 5e-13)"
                .into(),
        ),
        Format::Rpc | Format::Wav if from == Format::Csv => out.push(
            "samples are rounded to 32-bit floats (about 7 significant digits); the CSV held \
             them at full precision"
                .into(),
        ),
        _ => {}
    }
    out
}

/// The documentation of the whole script API.
pub fn api_docs() -> Result<Vec<ApiDoc>, RunError> {
    let tmp = std::env::temp_dir();
    let session = Rc::new(
        Session::new("api".into(), &tmp, &[], &tmp, Box::new(|_| {})).map_err(RunError::Invalid)?,
    );
    Ok(crate::script::api_docs(session))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn progress_reaches_the_log_at_every_tenth_every_ten_seconds_and_at_the_end() {
        let mut p = ProgressLog::default();
        let t0 = std::time::Instant::now();
        let lines: Vec<String> = (0..=200)
            .filter_map(|d| p.line("ident::scan", d, 200, t0))
            .collect();
        assert_eq!(lines.len(), 11, "{lines:?}");
        assert_eq!(lines[0], "ident::scan: 0/200 (0 %)");
        assert_eq!(lines[10], "ident::scan: 200/200 (100 %)");
        // the end repeated says nothing new
        assert_eq!(p.line("ident::scan", 200, 200, t0), None);
        // a slow task: a line every 10 s even within one tenth
        let mut p = ProgressLog::default();
        let s = std::time::Duration::from_secs(1);
        assert!(p.line("iterate", 0, 1000, t0).is_some());
        assert!(p.line("iterate", 1, 1000, t0 + 5 * s).is_none());
        assert_eq!(
            p.line("iterate", 2, 1000, t0 + 11 * s).as_deref(),
            Some("iterate: 2/1000 (0 %)")
        );
        // a new task is announced at once
        assert!(p.line("write", 0, 10, t0 + 12 * s).is_some());
    }

    #[test]
    fn timestamps() {
        let t = UNIX_EPOCH + std::time::Duration::from_millis(1_797_210_000_123);
        assert_eq!(utc_timestamp(t), "2026-12-14T01:00:00.123Z");
        assert_eq!(utc_timestamp(UNIX_EPOCH), "1970-01-01T00:00:00.000Z");
        let leap = UNIX_EPOCH + std::time::Duration::from_secs(951_782_400); // 2000-02-29
        assert!(utc_timestamp(leap).starts_with("2000-02-29"));
    }

    #[test]
    fn run_dirs_are_never_reused() {
        let d = tempfile::tempdir().unwrap();
        let now = SystemTime::now();
        let a = new_run_dir(d.path(), "x", now).unwrap();
        let b = new_run_dir(d.path(), "x", now).unwrap();
        assert_ne!(a, b);
        assert!(b.to_string_lossy().ends_with("-x-2"));
    }
}

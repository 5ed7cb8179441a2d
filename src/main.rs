//! The `reverso` command line: clap arguments → validated configuration → runner; exit codes.
//!
//! Exit codes: 0 success; 1 the tool could not do its job (unreadable or invalid file, run folder
//! not writable); 2 usage error; 3 an internal error (a bug: a panic, caught, reported with its
//! place after the run's files were closed); 4 `test` found no campaign; 100 a campaign failed
//! (error, failed assert or check) or `check` found errors.

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand};
use reverso::reporter::Terminal;
use reverso::runner::{self, RunConfig, Source};
use reverso::script::Limits;
use std::path::PathBuf;
use std::process::ExitCode;
use std::rc::Rc;

const DEMO: &str = include_str!("../scripts/demo.rhai");

#[derive(Parser)]
#[command(
    name = "reverso",
    version,
    about = "Time waveform replication for multi-actuator test rigs: identification, inversion and \
             drive iteration, scripted in Rhai",
    after_help = "Exit codes: 0 success, 1 tool error, 2 usage error, 3 internal error (a bug), \
                  4 no campaign found, 100 a campaign failed."
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
    /// Memory budget for any one allocation whose size comes from input (signals, excitation,
    /// resampling, files), e.g. 8G or 512M; default half the physical memory, at most 80 % of
    /// `ulimit -v`. Over it is an error naming the operation, never an abort
    #[arg(long = "max-memory", value_name = "SIZE", global = true, value_parser = reverso::budget::parse_size)]
    max_memory: Option<u64>,
    /// Wall-clock limit for the whole run, seconds: no native call or play starts after it
    /// (default: none; `reverso resume` goes on from the last play)
    #[arg(long = "max-seconds", value_name = "S", global = true, value_parser = positive_seconds)]
    max_seconds: Option<f64>,
}

fn positive_seconds(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 => Ok(v),
        _ => Err(format!(
            "`{s}`: give the limit in seconds, a positive number, e.g. 3600"
        )),
    }
}

#[derive(clap::Args, Clone)]
struct Sandbox {
    /// Base folder for run folders (each run gets a new `<UTC time>-<name>` folder inside)
    #[arg(long, value_name = "DIR", default_value = "runs")]
    out: PathBuf,
    /// Another folder the campaign may read and write (repeatable)
    #[arg(long, value_name = "DIR")]
    allow: Vec<PathBuf>,
    /// A program the campaign may run, e.g. a controller's command-line player (repeatable)
    #[arg(long = "allow-exec", value_name = "PATH")]
    allow_exec: Vec<PathBuf>,
    /// Script operation limit (stops runaway loops)
    #[arg(long, value_name = "N", default_value_t = Limits::default().max_operations)]
    max_operations: u64,
}

#[derive(Subcommand)]
enum Command {
    /// Run a campaign script
    Run {
        /// The campaign (.rhai)
        script: PathBuf,
        #[command(flatten)]
        sandbox: Sandbox,
        /// A parameter for the script's `params` map (numbers are parsed as numbers; repeatable)
        #[arg(long = "set", value_name = "KEY=VALUE", value_parser = parse_kv)]
        set: Vec<(String, String)>,
        /// Do not echo the campaign's print output (it is still in output.log)
        #[arg(long)]
        quiet: bool,
    },
    /// Continue an interrupted run in its own folder: its copy of the script, with its recorded
    /// parameters, grants and seeds; every play whose drive is bit-identical to a recorded one is
    /// answered from the journal without touching the rig, the first new play goes to the rig
    Resume {
        /// The run folder (runs/<UTC time>-<name>)
        run_dir: PathBuf,
        /// Another folder the campaign may read and write, besides those it was granted
        #[arg(long, value_name = "DIR")]
        allow: Vec<PathBuf>,
        /// Another program the campaign may run, besides those it was granted
        #[arg(long = "allow-exec", value_name = "PATH")]
        allow_exec: Vec<PathBuf>,
        /// Script operation limit (stops runaway loops)
        #[arg(long, value_name = "N", default_value_t = Limits::default().max_operations)]
        max_operations: u64,
        /// Do not echo the campaign's print output (it is still in output.log)
        #[arg(long)]
        quiet: bool,
        /// Run a run that passed again (its results set aside in attempt_N/); without it such a run is refused
        #[arg(long)]
        again: bool,
    },
    /// Run every *.rhai campaign under the paths as a test (files starting with `_` are modules)
    Test {
        /// Files or folders (default: scripts)
        paths: Vec<PathBuf>,
        #[command(flatten)]
        sandbox: Sandbox,
        /// A parameter for every campaign's `params` map, as for `run` (repeatable)
        #[arg(long = "set", value_name = "KEY=VALUE", value_parser = parse_kv)]
        set: Vec<(String, String)>,
        /// Echo the campaigns' output
        #[arg(long)]
        verbose: bool,
        /// Also write the results as JUnit XML to FILE (one testcase per campaign, failures
        /// with their message and location), for a CI server's test report
        #[arg(long, value_name = "FILE")]
        junit: Option<PathBuf>,
        /// Run only shard K of N (K counts from 1): the campaigns whose file name falls in it
        /// (FNV-1a of the name, the split `shard_of` makes), stable and disjoint across K = 1 … N
        /// — one job of a CI matrix or a SLURM array each
        #[arg(long, value_name = "K/N", value_parser = parse_shard)]
        shard: Option<(u64, u64)>,
    },
    /// Compile a campaign without running it
    Check {
        /// The campaign (.rhai)
        script: PathBuf,
    },
    /// List every script function, method and property with its signature and summary
    Api {
        /// Show the full documentation and the example of each
        #[arg(long)]
        full: bool,
        /// Print the documentation as JSON
        #[arg(long)]
        json: bool,
    },
    /// Describe a data file: format, channels, fs, length, statistics per channel
    Info {
        /// A .csv, .wav, .rsp, .drv, .tim, .rpc, .mat, .uff, .unv, .tdms, .mf4 or .mdf file
        file: PathBuf,
        /// Also list the file's header records (RPC III)
        #[arg(long, short)]
        verbose: bool,
        /// Sampling frequency of a CSV without a time column or `# fs:` line, or of a MAT-file,
        /// TDMS group or MDF4 channel group without a time base, Hz
        #[arg(long, value_name = "HZ")]
        fs: Option<f64>,
        /// The variable of a MAT-file that holds several
        #[arg(long, value_name = "NAME")]
        variable: Option<String>,
        /// The group of a TDMS file, or the channel group of an MDF4 file (name or number from
        /// 0), when it holds several
        #[arg(long, value_name = "NAME")]
        group: Option<String>,
        /// Only these channels, in this order (comma-separated names)
        #[arg(long, value_name = "NAMES", value_delimiter = ',')]
        channels: Option<Vec<String>>,
    },
    /// Convert between CSV, WAV, RPC III, MATLAB and UFF 58, or from TDMS and MDF4 (by the
    /// extensions); never overwrites, and says what the target cannot hold
    Convert {
        /// Input file
        input: PathBuf,
        /// Output file (must not exist)
        output: PathBuf,
        /// Sampling frequency of a CSV input without a time column or `# fs:` line, or of a
        /// MAT-file, TDMS group or MDF4 channel group without a time base, Hz
        #[arg(long, value_name = "HZ")]
        fs: Option<f64>,
        /// The variable of a MAT-file input that holds several
        #[arg(long, value_name = "NAME")]
        variable: Option<String>,
        /// The group of a TDMS input, or the channel group of an MDF4 input (name or number
        /// from 0), when it holds several
        #[arg(long, value_name = "NAME")]
        group: Option<String>,
        /// Only these channels of the input, in this order (comma-separated names)
        #[arg(long, value_name = "NAMES", value_delimiter = ',')]
        channels: Option<Vec<String>>,
        /// UFF output as binary 58b (the samples bit for bit) instead of ASCII
        #[arg(long)]
        binary: bool,
        /// Engineering value of integer full scale of a WAV (an integer WAV input, or a WAV
        /// output with --bits)
        #[arg(long = "full-scale", value_name = "VALUE")]
        full_scale: Option<f64>,
        /// RPC III output as 32-bit floats instead of int16 with a per-channel scale
        #[arg(long)]
        float: bool,
        /// WAV output as integers of 8, 16, 24 or 32 bits instead of 32-bit floats
        #[arg(long, value_name = "N")]
        bits: Option<u16>,
    },
    /// Run the embedded demo campaign (excitation → virtual rig → responses → plots)
    Demo {
        /// Base folder for the run folder
        #[arg(long, value_name = "DIR", default_value = "runs")]
        out: PathBuf,
    },
    /// Merge the shards of a schedule (`schedule::run(.., #{shard: [k, n]})`, one job each) into
    /// one manifest and report: a run of its own, which checks every shard and every drive
    Merge {
        /// Run folders, schedule folders or schedule.json files of the shards
        #[arg(required = true)]
        paths: Vec<PathBuf>,
        /// Base folder for the merge's run folder
        #[arg(long, value_name = "DIR", default_value = "runs")]
        out: PathBuf,
    },
}

/// Every `schedule.json` at or under `path` (a file given is taken as it is), in path order.
fn manifests(path: &std::path::Path, out: &mut Vec<PathBuf>) -> std::io::Result<()> {
    if path.is_file() {
        out.push(path.to_path_buf());
        return Ok(());
    }
    let mut entries: Vec<PathBuf> = std::fs::read_dir(path)?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            manifests(&p, out)?;
        } else if p.file_name().is_some_and(|n| n == "schedule.json") {
            out.push(p);
        }
    }
    Ok(())
}

fn parse_shard(s: &str) -> Result<(u64, u64), String> {
    let bad = || format!("`{s}` is not K/N with 1 ≤ K ≤ N (e.g. 2/4: the second of four shards)");
    let (k, n) = s.split_once('/').ok_or_else(bad)?;
    let (k, n) = (
        k.trim().parse::<u64>().map_err(|_| bad())?,
        n.trim().parse::<u64>().map_err(|_| bad())?,
    );
    if k == 0 || k > n {
        return Err(bad());
    }
    Ok((k, n))
}

fn parse_kv(s: &str) -> Result<(String, String), String> {
    match s.split_once('=') {
        Some((k, v)) if !k.trim().is_empty() => {
            // "nan" and "inf" parse as numbers, but no campaign setting can be one
            if v.trim().parse::<f64>().is_ok_and(|x| !x.is_finite()) {
                return Err(format!(
                    "`{s}`: {} is no value a campaign can use; give a finite number",
                    v.trim()
                ));
            }
            Ok((k.trim().to_string(), v.to_string()))
        }
        _ => Err(format!("`{s}` is not KEY=VALUE")),
    }
}

fn limits(max_operations: u64) -> Limits {
    Limits {
        max_operations,
        ..Limits::default()
    }
}

fn outcome_code(passed: bool) -> ExitCode {
    if passed {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(100)
    }
}

/// Runs one campaign (or resumes one) and reports its outcome.
fn run_one(term: &Rc<Terminal>, cfg: &RunConfig) -> Result<ExitCode> {
    let o = runner::run_campaign(cfg, term.clone())?;
    term.run_outcome(&o);
    if o.interrupted.is_some() {
        // 128 + SIGINT, as a shell reports a program stopped by Ctrl-C
        return Ok(ExitCode::from(130));
    }
    Ok(outcome_code(o.passed))
}

/// A path given on the command line that is not there: exit code 2.
fn usage_error(term: &Terminal, what: &str, path: &std::path::Path, kind: &str) -> ExitCode {
    term.warn(&format!(
        "error: {what} `{}`: no such {kind}",
        path.display()
    ));
    ExitCode::from(2)
}

fn real_main(term: Rc<Terminal>) -> Result<ExitCode> {
    let cli = Cli::parse();
    // the tests' way to see that a bug is reported as one (exit code 3), never a user's
    if std::env::var_os("REVERSO_PANIC_FOR_TESTS").is_some() {
        panic!("REVERSO_PANIC_FOR_TESTS is set");
    }
    if let Some(b) = cli.max_memory {
        reverso::budget::set(b);
    }
    reverso::budget::set_max_seconds(cli.max_seconds);
    match cli.command {
        Command::Run {
            script,
            sandbox,
            set,
            quiet,
        } => {
            if !script.is_file() {
                return Ok(usage_error(&term, "campaign", &script, "file"));
            }
            let cfg = RunConfig {
                source: Source::File(script),
                out_base: sandbox.out,
                allow: sandbox.allow,
                allow_exec: sandbox.allow_exec,
                params: set,
                limits: limits(sandbox.max_operations),
                echo: !quiet,
            };
            run_one(&term, &cfg)
        }
        Command::Resume {
            run_dir,
            allow,
            allow_exec,
            max_operations,
            quiet,
            again,
        } => {
            if !run_dir.is_dir() {
                return Ok(usage_error(&term, "run folder", &run_dir, "folder"));
            }
            let cfg = RunConfig {
                source: Source::Resume {
                    dir: run_dir,
                    again,
                },
                out_base: PathBuf::from("runs"),
                allow,
                allow_exec,
                params: Vec::new(),
                limits: limits(max_operations),
                echo: !quiet,
            };
            run_one(&term, &cfg)
        }
        Command::Test {
            paths,
            sandbox,
            set,
            verbose,
            junit,
            shard,
        } => {
            let paths = if paths.is_empty() {
                vec![PathBuf::from("scripts")]
            } else {
                paths
            };
            for p in &paths {
                if !p.exists() {
                    term.warn(&format!("error: `{}`: no such file or folder", p.display()));
                    return Ok(ExitCode::from(2));
                }
            }
            // a report that could not be written is found before the campaigns run
            if let Some(j) = &junit {
                let parent = j
                    .parent()
                    .filter(|p| !p.as_os_str().is_empty())
                    .unwrap_or(std::path::Path::new("."));
                if !parent.is_dir() || j.is_dir() {
                    term.warn(&format!(
                        "error: --junit `{}`: {}; give a file in an existing folder, e.g. \
                         --junit reverso-junit.xml",
                        j.display(),
                        if j.is_dir() {
                            "is a folder".to_string()
                        } else {
                            format!("the folder `{}` does not exist", parent.display())
                        }
                    ));
                    return Ok(ExitCode::from(2));
                }
            }
            let cfg = RunConfig {
                source: Source::File(PathBuf::new()),
                out_base: sandbox.out,
                allow: sandbox.allow,
                allow_exec: sandbox.allow_exec,
                params: set,
                limits: limits(sandbox.max_operations),
                echo: verbose,
            };
            let outcomes = runner::run_tests(&paths, &cfg, shard, term.clone())?;
            if let Some(j) = &junit {
                runner::write_junit(j, &outcomes)?;
            }
            if let (true, Some((k, n))) = (outcomes.is_empty(), shard) {
                // a shard may hold none of a few campaigns: that job has nothing to do
                term.say(&format!("shard {k}/{n} holds none of the campaigns found"));
                term.say("0 passed, 0 failed");
                return Ok(ExitCode::SUCCESS);
            }
            if outcomes.is_empty() {
                term.warn("no campaigns found (looked for *.rhai files)");
                term.say("0 passed, 0 failed");
                return Ok(ExitCode::from(4));
            }
            Ok(outcome_code(outcomes.iter().all(|o| o.passed)))
        }
        Command::Check { script } => {
            if !script.is_file() {
                term.warn(&format!(
                    "error: campaign `{}`: no such file",
                    script.display()
                ));
                return Ok(ExitCode::from(2));
            }
            match runner::check_script(&script, &Limits::default())? {
                Ok(()) => {
                    term.say(&format!("{}: ok", script.display()));
                    Ok(ExitCode::SUCCESS)
                }
                Err(e) => {
                    term.warn(&e.rendered);
                    Ok(ExitCode::from(100))
                }
            }
        }
        Command::Api { full, json } => {
            let docs = runner::api_docs()?;
            let stdlib = reverso::script::stdlib::docs();
            if json {
                term.say(&serde_json::to_string_pretty(&docs).context("encoding the API")?);
            } else {
                term.api(&docs, &stdlib, full);
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Info {
            file,
            verbose,
            fs,
            variable,
            group,
            channels,
        } => {
            if let Some(f) = fs {
                if !(f.is_finite() && f > 0.0 && f <= 1e7) {
                    bail!("--fs {f}: give the sampling frequency in Hz, e.g. --fs 512");
                }
            }
            let ro = reverso::io::ReadOptions {
                fs,
                variable,
                group,
                channels,
                ..Default::default()
            };
            let info = runner::file_info(&file, &ro, &*term)?;
            term.file_info(&info, verbose);
            Ok(ExitCode::SUCCESS)
        }
        Command::Convert {
            input,
            output,
            fs,
            variable,
            group,
            channels,
            binary,
            full_scale,
            float,
            bits,
        } => {
            if input == output {
                bail!("input and output are the same file");
            }
            let o = runner::ConvertOptions {
                fs,
                full_scale,
                float,
                bits,
                variable,
                group,
                channels,
                binary,
            };
            let (sig, dropped) = runner::convert(&input, &output, &o, term.clone())?;
            for d in &dropped {
                term.warn(&format!("warning: {d}"));
            }
            term.say(&format!("wrote {} ({})", output.display(), sig.shape()));
            Ok(ExitCode::SUCCESS)
        }
        Command::Merge { paths, out } => {
            let mut files = Vec::new();
            for p in &paths {
                if !p.exists() {
                    term.warn(&format!("error: `{}`: no such file or folder", p.display()));
                    return Ok(ExitCode::from(2));
                }
                manifests(p, &mut files).with_context(|| {
                    format!("looking for schedule.json under `{}`", p.display())
                })?;
            }
            if files.is_empty() {
                term.warn(
                    "error: no schedule.json found under the paths given; give the run folders \
                     of the shards' jobs",
                );
                return Ok(ExitCode::from(2));
            }
            // the manifests are read where they are: their folders are granted for reading
            let mut allow = Vec::new();
            let mut list = Vec::new();
            for f in &files {
                let abs = std::fs::canonicalize(f).with_context(|| format!("`{}`", f.display()))?;
                if let Some(dir) = abs.parent().and_then(|d| d.parent()) {
                    allow.push(dir.to_path_buf());
                }
                let text = abs.display().to_string();
                list.push(format!("{text:?}"));
            }
            allow.sort();
            allow.dedup();
            let text = format!(
                "// reverso merge: the shards of a schedule, merged\n\
                 import \"reverso/schedule\" as schedule;\n\
                 let r = schedule::merge([{}], #{{}});\n\
                 for line in r.summary {{ print(line); }}\n",
                list.join(", ")
            );
            run_embedded("merge.rhai", text, out, allow, &term)
        }
        Command::Demo { out } => run_embedded("demo.rhai", DEMO.into(), out, Vec::new(), &term),
    }
}

/// Runs a campaign embedded in the binary (the demo, a merge) from the current folder, with
/// `allow` granted for reading.
fn run_embedded(
    name: &str,
    text: String,
    out: PathBuf,
    allow: Vec<PathBuf>,
    term: &Rc<Terminal>,
) -> anyhow::Result<ExitCode> {
    let cfg = RunConfig {
        source: Source::Embedded {
            name: name.into(),
            text,
            root: std::env::current_dir().context("the current folder")?,
        },
        out_base: out,
        allow,
        allow_exec: Vec::new(),
        params: Vec::new(),
        limits: Limits::default(),
        echo: true,
    };
    let o = runner::run_campaign(&cfg, term.clone())?;
    term.run_outcome(&o);
    Ok(outcome_code(o.passed))
}

fn main() -> ExitCode {
    // glibc raises its mmap threshold after every large free, up to 32 MiB, so that at lab size
    // (channels of 15 MB) freed records stay in the heap and the process keeps their memory;
    // fixed at 1 MiB, every buffer that size and more is mapped and unmapped whole
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    unsafe {
        // SAFETY: mallopt only sets an allocator parameter, before any thread is started.
        libc::mallopt(libc::M_MMAP_THRESHOLD, 1 << 20);
    }
    // a panic is a bug, never the user's input: it unwinds (closing the run's journal and
    // files on the way), and is reported once, with its place, as exit code 3
    let place = std::sync::Arc::new(std::sync::Mutex::new(String::new()));
    let at = place.clone();
    std::panic::set_hook(Box::new(move |info| {
        let msg = info
            .payload()
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| info.payload().downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "a panic".into());
        let loc = info
            .location()
            .map(|l| format!(" at {}:{}", l.file(), l.line()))
            .unwrap_or_default();
        if let Ok(mut p) = at.lock() {
            *p = format!("{msg}{loc}");
        }
    }));
    let term = Rc::new(Terminal);
    let t = term.clone();
    match std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| real_main(t))) {
        Ok(Ok(code)) => code,
        Ok(Err(e)) => {
            term.warn(&format!("error: {e:#}"));
            ExitCode::from(1)
        }
        Err(_) => {
            let what = place.lock().map(|p| p.clone()).unwrap_or_default();
            term.warn(&format!(
                "internal error: {what}\nthis is a bug in reverso, not in the campaign or its \
                 data: please report it with the command and the run folder (its journal is \
                 closed; `reverso resume` continues the run)"
            ));
            ExitCode::from(3)
        }
    }
}

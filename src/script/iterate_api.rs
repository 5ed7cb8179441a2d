//! Script API of rigs and the drive iteration: `rig::mck`, the transducer options of
//! `rig::linear`, `iterate(rig, inv, desired, #{..})` and its `History`.

use super::api::Api;
use super::fail;
use super::invert_api::InverseHandle;
use super::lab_api::{Model, RigHandle};
use super::options::{type_of, Opts};
use super::session::Session;
use super::signals_api::{err, floats};
use super::RhaiResultOf;
use crate::iterate::{iterate, CorrectionBand, History, IterateOptions, Reidentify};
use crate::linalg::Mat;
use crate::rig::hydraulic::HydraulicRig;
use crate::rig::limits::{Limits, Policy};
use crate::rig::{mck, Channels, LinearRig, Quantity, Rig, Transducers};
use crate::signal::Signals;
use rhai::{Array, Dynamic, Map};
use std::path::PathBuf;
use std::rc::Rc;
use std::sync::Arc;

/// An iteration history as scripts see it (O(1) clone).
#[derive(Clone)]
pub struct HistoryHandle(pub Arc<History>);

const TRANSDUCER_KEYS: [&str; 3] = ["noise", "quantisation", "seed"];

fn transducers(o: &Opts, session: &Session, at: &str) -> RhaiResultOf<Transducers> {
    let seed = o.int_in("seed", 0, i64::MAX)?.unwrap_or(0) as u64;
    let t = Transducers {
        noise: o.one_or_many("noise")?.unwrap_or_default(),
        quantisation: o.one_or_many("quantisation")?.unwrap_or_default(),
        seed,
    };
    if t.noise.iter().any(|v| *v > 0.0) {
        session.record_seed(o.func(), seed, o.get("seed").is_some(), at.to_string());
    }
    Ok(t)
}

fn matrix_of(o: &Opts, key: &str) -> RhaiResultOf<Mat> {
    let Some(v) = o.get(key) else {
        return fail(format!("{}: option `{key}` is required", o.func()));
    };
    // a number or an array of numbers is a diagonal
    if let Some(x) = super::options::as_f64(v) {
        return Ok(Mat::identity(1).scaled(x));
    }
    if let Some(a) = v.read_lock::<Array>() {
        if a.iter().all(|x| super::options::as_f64(x).is_some()) {
            let d: Vec<f64> = a.iter().filter_map(super::options::as_f64).collect();
            let mut m = Mat::zeros(d.len(), d.len());
            for (i, x) in d.iter().enumerate() {
                m.set(i, i, *x);
            }
            return Ok(m);
        }
    }
    super::lab_api::matrix(v, o.func(), &format!("option `{key}`"))
}

pub(super) fn limits(v: Option<&Dynamic>, func: &str, what: &str) -> RhaiResultOf<Limits> {
    let Some(v) = v else {
        return Ok(Limits::default());
    };
    let Some(map) = v.read_lock::<Map>().map(|m| m.clone()) else {
        return fail(format!(
            "{func}: option `{what}` must be a map #{{peak, rms, rate, policy}}, not {}",
            type_of(v)
        ));
    };
    let keys: &[&str] = if what == "limits" {
        &["peak", "rms", "rate", "policy"]
    } else {
        &["peak", "rms"]
    };
    let o = Opts::new(
        if what == "limits" {
            "iterate: limits"
        } else {
            "iterate: response_limits"
        },
        map,
        keys,
    )?;
    let policy = match o.string("policy", &["abort", "clip"])?.as_deref() {
        Some("clip") => Policy::Clip,
        _ => Policy::Abort,
    };
    let l = Limits {
        peak: o.one_or_many("peak")?,
        rms: o.one_or_many("rms")?,
        rate: o.one_or_many("rate")?,
        policy,
    };
    for (k, v) in [("peak", &l.peak), ("rms", &l.rms), ("rate", &l.rate)] {
        if v.as_ref()
            .is_some_and(|v| v.iter().any(|x| x.is_nan() || *x <= 0.0))
        {
            return fail(format!("{func}: {what}.{k} must be positive"));
        }
    }
    Ok(l)
}

/// The keys of iterate's `reidentify` map: ident::arx's, and `accumulate`.
const REIDENTIFY_KEYS: &[&str] = &[
    "order",
    "kind",
    "method",
    "delays",
    "cross_zero_lag",
    "ridge",
    "accumulate",
];

const ITERATE_KEYS: &[&str] = &[
    "max_iter",
    "gain",
    "target",
    "band",
    "limits",
    "response_limits",
    "zero_drive",
    "retries",
    "files",
    "folder",
    "reidentify",
    "reidentify_every",
    "q_filter",
    "units",
    "first_scale",
    "ramp",
    "max_step",
];

/// True for a `reidentify` map that asks for a subspace model.
fn is_subspace(m: &Map) -> bool {
    m.get("method")
        .and_then(|v| v.clone().into_string().ok())
        .is_some_and(|s| s == "subspace")
}

/// The options of `iterate` from its map.
fn iterate_options(o: &Opts) -> RhaiResultOf<IterateOptions> {
    let func = "iterate";
    let band = match o.get("band") {
        None => CorrectionBand::Auto,
        Some(v) if v.is_string() => match o.string("band", &["auto", "none"])?.as_deref() {
            Some("none") => CorrectionBand::None,
            _ => CorrectionBand::Auto,
        },
        Some(_) => match o.numbers("band")?.as_deref() {
            Some([lo, hi]) if *lo >= 0.0 && hi > lo => CorrectionBand::Given(*lo, *hi),
            _ => {
                return fail(
                    "iterate: option `band` must be [lo, hi] in Hz (0 ≤ lo < hi), \"auto\" or \
                     \"none\"",
                )
            }
        },
    };
    let q_filter = match o.one_or_many("q_filter")?.as_deref() {
        None => None,
        Some([hi]) => Some(crate::dsp::Band::Low(*hi)),
        Some([lo, hi]) if *lo == 0.0 => Some(crate::dsp::Band::Low(*hi)),
        Some([lo, hi]) => Some(crate::dsp::Band::Pass(*lo, *hi)),
        Some(_) => {
            return fail(
                "iterate: option `q_filter` must be a low-pass cut-off in Hz or [lo, hi] in Hz",
            )
        }
    };
    o.string("files", &["csv", "wav", "rpc", "none"])?;
    o.string("folder", &[])?;
    let accumulate = match o
        .get("reidentify")
        .and_then(|v| v.read_lock::<Map>().map(|m| m.clone()))
    {
        Some(m) if is_subspace(&m) && m.contains_key("accumulate") => {
            return fail(
                "iterate: reidentify with method \"subspace\" identifies again on the latest \
                 play; `accumulate` adds every play's lagged products to a least-squares ARX \
                 model (give method \"ls\" and an order, or drop accumulate)",
            )
        }
        Some(m) if is_subspace(&m) => false,
        Some(m) => Opts::new("iterate: reidentify", m, REIDENTIFY_KEYS)?
            .bool("accumulate")?
            .unwrap_or(false),
        None => false,
    };
    Ok(IterateOptions {
        q_filter,
        max_iter: o.int_in("max_iter", 0, 1000)?.unwrap_or(5) as usize,
        gain: o.one_or_many("gain")?.unwrap_or_else(|| vec![1.0]),
        target: o.f64_in("target", 0.0, 1000.0)?.unwrap_or(1.0),
        band,
        limits: limits(o.get("limits"), func, "limits")?,
        response_limits: limits(o.get("response_limits"), func, "response_limits")?,
        zero_drive: o.bool("zero_drive")?.unwrap_or(true),
        retries: o.int_in("retries", 0, 100)?.unwrap_or(3) as usize,
        reidentify_every: o.int_in("reidentify_every", 1, 1000)?.unwrap_or(1) as usize,
        accumulate,
        accept_unknown_units: o.string("units", &["check", "accept_unknown"])?.as_deref()
            == Some("accept_unknown"),
        first_scale: o.f64_in("first_scale", 0.0, 1.0)?.unwrap_or(1.0),
        ramp: o.one_or_many("ramp")?.unwrap_or_default(),
        max_step: o.f64_in("max_step", 1.0, f64::INFINITY)?.unwrap_or(1000.0),
        reidentify: match o.get("reidentify") {
            None => None,
            Some(v) => match v.read_lock::<Map>().map(|m| m.clone()) {
                Some(m) if is_subspace(&m) => {
                    let mut m = m;
                    m.remove("method");
                    let ro = Opts::new(
                        "iterate: reidentify (method \"subspace\")",
                        m,
                        super::ident_api::SUBSPACE_KEYS,
                    )?;
                    Some(Reidentify::Subspace(super::ident_api::subspace_options(
                        &ro,
                    )?))
                }
                Some(m) => {
                    let ro = Opts::new("iterate: reidentify", m, REIDENTIFY_KEYS)?;
                    Some(Reidentify::Arx(super::ident_api::arx_options(&ro)?))
                }
                None => {
                    return fail(format!(
                        "iterate: option `reidentify` must be the identification options \
                         #{{order, kind, ...}} (as for ident::arx), not {}",
                        type_of(v)
                    ))
                }
            },
        },
    })
}

/// The file extension of the iteration files (None: no files). The default is RPC III with
/// 32-bit float samples: the format lab TWR software opens, with every channel's name and unit,
/// 4 bytes a sample (CSV takes about 20, measured on 16 channels of random drives); the
/// bit-exact f64 record of every play is the run's journal.
fn file_ext(o: &Opts) -> RhaiResultOf<Option<&'static str>> {
    Ok(
        match o
            .string("files", &["csv", "wav", "rpc", "none"])?
            .as_deref()
        {
            Some("csv") => Some("csv"),
            Some("wav") => Some("wav"),
            None | Some("rpc") => Some("rpc"),
            _ => None,
        },
    )
}

/// How the iteration files are written: RPC III as 32-bit floats (no integer scaling to lose
/// resolution), WAV as 32-bit floats, CSV in shortest round-trip form.
fn iteration_write_options() -> crate::io::WriteOptions {
    let mut o = crate::io::WriteOptions::default();
    o.rpc.data = crate::io::rpc::RpcData::FloatingPoint;
    o
}

/// The iteration files' names in `folder`, checked before the first play: none may exist (a
/// collision found after a play would cost that play).
fn iteration_files(
    s: &Session,
    folder: &str,
    ext: Option<&str>,
    plays: usize,
) -> RhaiResultOf<Vec<[String; 2]>> {
    let Some(ext) = ext else {
        return Ok(Vec::new());
    };
    let mut out = Vec::with_capacity(plays);
    for k in 0..plays {
        // RPC III by its conventions: drives `.drv`, responses `.rsp` (TIME_TYPE DRIVE and
        // RESPONSE), as a lab's TWR software files them
        let names = ["drive", "response"].map(|what| {
            let ext = match (ext, what) {
                ("rpc", "drive") => "drv",
                ("rpc", _) => "rsp",
                (e, _) => e,
            };
            if folder.is_empty() {
                format!("iter_{k:02}_{what}.{ext}")
            } else {
                format!("{folder}/iter_{k:02}_{what}.{ext}")
            }
        });
        for n in &names {
            let real = match s.resolve_write(n) {
                Ok(p) => p,
                Err(m) => return fail(format!("iterate: {m} (nothing was played)")),
            };
            if real.exists() {
                return fail(format!(
                    "iterate: `{n}` exists already in the run folder; give this iteration its own \
                     `folder` (nothing was played)"
                ));
            }
        }
        out.push(names);
    }
    Ok(out)
}

fn run_iterate(
    s: &Session,
    rig: &RigHandle,
    inv: &InverseHandle,
    desired: &Signals,
    o: Opts,
) -> RhaiResultOf<HistoryHandle> {
    let func = "iterate";
    let io = iterate_options(&o)?;
    let ext = file_ext(&o)?;
    {
        let r = rig.0.borrow();
        err(func, crate::iterate::preflight(&**r, &inv.0, desired, &io))?;
    }
    let folder = match o.string("folder", &[])? {
        Some(f) => {
            err(func, s.take_folder(&f))?;
            f
        }
        None if ext.is_some() => err(func, s.claim_folder("", "iterate"))?,
        None => String::new(),
    };
    let names = iteration_files(s, &folder, ext, io.max_iter + 1)?;
    // the desired responses in the rig's units (checked by preflight: only conversions are left)
    let (desired, lines) = {
        let r = rig.0.borrow();
        err(
            func,
            crate::iterate::in_rig_units(&**r, desired, io.accept_unknown_units),
        )?
    };
    for l in lines {
        s.output("iterate", &l);
    }
    let h = play_iteration(s, rig, inv, &desired, &io, &names)?;
    told(s, &folder, ext.is_some(), &h);
    Ok(HistoryHandle(Arc::new(h)))
}

/// What the run is told when an iteration ends: where its files are, and the limit that
/// stopped it.
fn told(s: &Session, folder: &str, files: bool, h: &History) {
    if !folder.is_empty() && files {
        s.output("iterate", &format!("iteration files in `{folder}/`"));
    }
    if let Some(why) = &h.stopped {
        s.output("iterate", &format!("stopped by a limit at {why}"));
    }
}

/// The iteration itself on the run's rig: every play written to its iteration files `names`
/// as it is made, the journal's bit-exact copy where the loop reads it back once it has let it
/// go from memory.
fn play_iteration(
    s: &Session,
    rig: &RigHandle,
    inv: &InverseHandle,
    desired: &Signals,
    io: &IterateOptions,
    names: &[[String; 2]],
) -> RhaiResultOf<History> {
    let plays = io.max_iter + 1;
    let mut write = |k: Option<usize>, drive: &Signals, response: &Signals| {
        if let Some(k) = k {
            s.progress("iterate", k + 1, plays);
        }
        // the zero-drive play has no iteration files (None); its journal copy is read back
        if let Some(pair) = k.and_then(|k| names.get(k)) {
            for (name, sig) in pair.iter().zip([drive, response]) {
                let real = s.resolve_write(name)?;
                let digest = crate::io::write_path(sig, &real, &iteration_write_options())
                    .map_err(|e| e.to_string())?;
                s.record_write(name, &real, &digest);
            }
        }
        Ok(s.last_play_files(drive))
    };
    let mut r = rig.0.borrow_mut();
    let h = err(
        "iterate",
        iterate(r.as_mut(), &inv.0, desired, io, &mut write),
    )?;
    drop(r);
    // a loop that met its target early is done: its bar completes at the plays it made
    let made = h.iterations.len();
    if made > 0 && made < plays {
        s.progress("iterate", made, made);
    }
    Ok(h)
}

/// The options of `iterate_each`: iterate's, less `folder` (each iteration names its own),
/// and `threads`.
fn iterate_each_keys() -> Vec<&'static str> {
    let mut keys: Vec<&str> = ITERATE_KEYS
        .iter()
        .copied()
        .filter(|k| *k != "folder")
        .collect();
    keys.push("threads");
    keys
}

/// One iteration of `iterate_each`: its name, desired responses and folder.
struct EachJob {
    name: String,
    desired: Signals,
    folder: String,
}

/// The iterations of `iterate_each` from the script's array of #{name, desired, folder}.
fn each_jobs(func: &str, jobs: Array) -> RhaiResultOf<Vec<EachJob>> {
    const KEYS: [&str; 3] = ["name", "desired", "folder"];
    if jobs.is_empty() {
        return fail(format!(
            "{func}: give at least one iteration, #{{name, desired, folder}}"
        ));
    }
    let mut out: Vec<EachJob> = Vec::with_capacity(jobs.len());
    for (i, v) in jobs.into_iter().enumerate() {
        let Some(m) = v.read_lock::<Map>().map(|m| m.clone()) else {
            return fail(format!(
                "{func}: iteration {i} is {}, not #{{name, desired, folder}}",
                type_of(&v)
            ));
        };
        if let Some(k) = m.keys().find(|k| !KEYS.contains(&k.as_str())) {
            return fail(format!(
                "{func}: iteration {i} has the unknown key `{k}`; its keys are {}",
                KEYS.join(", ")
            ));
        }
        let name = match m.get("name").and_then(|n| n.clone().into_string().ok()) {
            Some(n) if !n.is_empty() => n,
            _ => {
                return fail(format!(
                    "{func}: iteration {i} needs a `name` (a non-empty string: it picks the \
                     noise of its rig copy and is its default folder)"
                ))
            }
        };
        let Some(desired) = m
            .get("desired")
            .and_then(|d| d.clone().try_cast::<Signals>())
        else {
            return fail(format!(
                "{func}: iteration `{name}` needs `desired`, the desired responses (Signals)"
            ));
        };
        let folder = match m.get("folder") {
            None => name.clone(),
            Some(f) => match f.clone().into_string() {
                Ok(f) => f,
                Err(t) => {
                    return fail(format!(
                        "{func}: the folder of iteration `{name}` is {t}, not a string"
                    ))
                }
            },
        };
        if let Some(other) = out.iter().find(|j| j.name == name || j.folder == folder) {
            return fail(format!(
                "{func}: iterations `{}` and `{name}` share their {}; give each its own",
                other.name,
                if other.name == name { "name" } else { "folder" }
            ));
        }
        out.push(EachJob {
            name,
            desired,
            folder,
        });
    }
    Ok(out)
}

fn run_iterate_each(
    s: &Session,
    rig: &RigHandle,
    inv: &InverseHandle,
    jobs: Array,
    o: Opts,
) -> RhaiResultOf<Array> {
    let func = "iterate_each";
    let mut jobs = each_jobs(func, jobs)?;
    let threads = match o.int_in("threads", 1, 1024)? {
        Some(t) => t as usize,
        None => std::thread::available_parallelism().map_or(1, |n| n.get()),
    };
    let io = iterate_options(&o)?;
    let ext = file_ext(&o)?;
    // everything knowable about every iteration is checked before the first play of any
    {
        let r = rig.0.borrow();
        for j in &jobs {
            if let Err(e) = crate::iterate::preflight(&**r, &inv.0, &j.desired, &io) {
                return fail(format!(
                    "{func}: iteration `{}`: {e} (nothing was played)",
                    j.name
                ));
            }
        }
        // each event's desired responses in the rig's units
        for j in jobs.iter_mut() {
            let (d, lines) = err(
                func,
                crate::iterate::in_rig_units(&**r, &j.desired, io.accept_unknown_units),
            )?;
            for l in lines {
                s.output(func, &format!("`{}`: {l}", j.name));
            }
            j.desired = d;
        }
    }
    let plays = io.max_iter + 1;
    let mut names = Vec::with_capacity(jobs.len());
    for j in &jobs {
        err(func, s.take_folder(&j.folder))?;
        names.push(iteration_files(s, &j.folder, ext, plays)?);
    }
    let forks: Option<Vec<crate::rig::Fork>> = {
        let r = rig.0.borrow();
        jobs.iter()
            .map(|j| r.fork(crate::io::fnv1a(j.name.as_bytes())))
            .collect()
    };
    let histories = match forks {
        // one physical rig (or a specimen that remembers its plays): one iteration after the
        // other on it
        None => {
            let mut out = Vec::with_capacity(jobs.len());
            for (j, n) in jobs.iter().zip(&names) {
                let h = play_iteration(s, rig, inv, &j.desired, &io, n)?;
                told(s, &j.folder, ext.is_some(), &h);
                out.push(h);
            }
            out
        }
        Some(forks) => forked_iterations(s, inv, &jobs, forks, &io, threads, &names, ext)?,
    };
    Ok(histories
        .into_iter()
        .map(|h| Dynamic::from(HistoryHandle(Arc::new(h))))
        .collect())
}

/// `iterate_each` on rig copies, side by side: every play written to its iteration files from
/// the thread that made it, and (in a journaled run) bit-exact under `plays/forks/<folder>/`,
/// where the loop reads it back once it has let it go; the files recorded in the run, and the
/// iterations told, in the jobs' order.
#[allow(clippy::too_many_arguments)]
fn forked_iterations(
    s: &Session,
    inv: &InverseHandle,
    jobs: &[EachJob],
    forks: Vec<crate::rig::Fork>,
    io: &IterateOptions,
    threads: usize,
    names: &[Vec<[String; 2]>],
    ext: Option<&str>,
) -> RhaiResultOf<Vec<History>> {
    let func = "iterate_each";
    let mut real = Vec::with_capacity(jobs.len());
    for n in names {
        let mut pairs = Vec::with_capacity(n.len());
        for pair in n {
            pairs.push(
                [s.resolve_write(&pair[0]), s.resolve_write(&pair[1])]
                    .map(|r| r.map_err(|m| format!("{func}: {m} (nothing was played)"))),
            );
        }
        let mut ok = Vec::with_capacity(pairs.len());
        for [a, b] in pairs {
            ok.push([err(func, a)?, err(func, b)?]);
        }
        real.push(ok);
    }
    let exact: Option<Vec<PathBuf>> = s.journal().map(|_| {
        jobs.iter()
            .map(|j| s.run_dir().join("plays/forks").join(&j.folder))
            .collect()
    });
    let written: Vec<std::sync::Mutex<Vec<(usize, crate::io::FileDigest)>>> = jobs
        .iter()
        .map(|_| std::sync::Mutex::new(Vec::new()))
        .collect();
    let on_play = |j: usize,
                   k: Option<usize>,
                   drive: &Signals,
                   response: &Signals|
     -> Result<crate::iterate::Readback, String> {
        if let Some(k) = k.filter(|k| *k < real[j].len()) {
            for (w, sig) in [drive, response].into_iter().enumerate() {
                let digest = crate::io::write_path(sig, &real[j][k][w], &iteration_write_options())
                    .map_err(|e| e.to_string())?;
                if let Ok(mut list) = written[j].lock() {
                    list.push((2 * k + w, digest));
                }
            }
        }
        let Some(dirs) = &exact else {
            return Ok(None);
        };
        let stem = k.map_or("zero".to_string(), |k| format!("iter_{k:02}"));
        let files = ["drive", "response"].map(|w| dirs[j].join(format!("{stem}_{w}.sig")));
        for (f, sig) in files.iter().zip([drive, response]) {
            crate::rig::journal::write_signal_file(f, sig).map_err(|e| e.to_string())?;
        }
        Ok(Some(files))
    };
    let forked = jobs
        .iter()
        .zip(forks)
        .map(|(j, rig)| crate::iterate::ForkedJob {
            rig,
            desired: j.desired.clone(),
        })
        .collect();
    let mut ended = 0;
    let mut done = |_: usize| {
        ended += 1;
        s.progress("iterate_each", ended, jobs.len());
    };
    let results =
        crate::iterate::iterate_concurrently(forked, &inv.0, io, threads, &on_play, &mut done);
    // every file written is recorded, also those of iterations beside one that failed
    for (j, list) in written.iter().enumerate() {
        let files = list.lock().map(|l| l.clone()).unwrap_or_default();
        for (at, digest) in files {
            let (k, w) = (at / 2, at % 2);
            s.record_write(&names[j][k][w], &real[j][k][w], &digest);
        }
    }
    let mut out = Vec::with_capacity(jobs.len());
    for (j, h) in results.into_iter().enumerate() {
        match h {
            Ok(h) => {
                told(s, &jobs[j].folder, ext.is_some(), &h);
                out.push(h);
            }
            Err(e) => return fail(format!("{func}: iteration `{}`: {e}", jobs[j].name)),
        }
    }
    Ok(out)
}

fn run_preflight(s: &Session, rig: &RigHandle, desired: &Signals, o: Opts) -> RhaiResultOf<()> {
    let io = iterate_options(&o)?;
    let ext = file_ext(&o)?;
    let r = rig.0.borrow();
    err(
        "preflight",
        crate::iterate::preflight_rig(&**r, desired, &io),
    )?;
    if let Some(f) = o.string("folder", &[])? {
        iteration_files(s, &f, ext, io.max_iter + 1)?;
    }
    Ok(())
}

fn folder(s: &Session, o: &Opts, key: &str) -> RhaiResultOf<std::path::PathBuf> {
    let Some(given) = o.string(key, &[])? else {
        return fail(format!("rig::files: option `{key}` (a folder) is required"));
    };
    let p = match s.resolve_read(&given) {
        Ok(p) => p,
        Err(m) => {
            return fail(format!(
                "rig::files: {key} `{given}`: {m}; create the folder inside the campaign folder, \
                 or grant it with --allow DIR"
            ))
        }
    };
    if !p.is_dir() {
        return fail(format!("rig::files: {key} `{given}` is not a folder"));
    }
    Ok(p)
}

fn files_rig(s: &Rc<Session>, o: Opts) -> RhaiResultOf<RigHandle> {
    let outbox = folder(s, &o, "outbox")?;
    let inbox = folder(s, &o, "inbox")?;
    let (inputs, outputs, fs) = io_shape(&o, "rig::files")?;
    let format = exchange(&o, crate::rig::files::Exchange::Rpc)?;
    let secs = |key: &str, default: f64| -> RhaiResultOf<std::time::Duration> {
        Ok(std::time::Duration::from_secs_f64(
            o.f64_in(key, 0.0, 86_400.0)?.unwrap_or(default),
        ))
    };
    // parts of drives a killed run left half-written: never a drive
    let stale = crate::io::remove_stale_parts(&outbox);
    if stale > 0 {
        s.output(
            "rig::files",
            &format!(
                "removed {stale} half-written temporary files a killed run left in the outbox"
            ),
        );
    }
    let rig = crate::rig::files::FilesRig {
        outbox,
        inbox,
        format,
        timeout: secs("timeout", 600.0)?,
        poll: secs("poll", 0.5)?,
        inputs,
        outputs,
        fs,
        next: 0,
        events: Vec::new(),
        record: {
            let s = s.clone();
            Box::new(move |path, written, digest| {
                let given = path.display().to_string();
                if written {
                    s.record_write(&given, path, digest)
                } else {
                    s.record_read(&given, path, digest)
                }
            })
        },
    };
    Ok(RigHandle(s.new_rig(Box::new(rig))))
}

/// Channels given as how many (`prefix1…`) or as names: "name", "name [unit]" or #{name, unit}.
fn channels_of(o: &Opts, key: &str, prefix: &str, func: &str) -> RhaiResultOf<Option<Channels>> {
    let Some(v) = o.get(key) else {
        return Ok(None);
    };
    if !v.is_array() {
        return Ok(o
            .int_in(key, 1, 1024)?
            .map(|n| Channels::numbered(prefix, n as usize)));
    }
    let a = v.clone().into_array().unwrap_or_default();
    let mut ch = Channels::default();
    for (i, x) in a.iter().enumerate() {
        let (name, unit) = if let Some(m) = x.read_lock::<Map>() {
            let m = Opts::new("rig: channel", m.clone(), &["name", "unit"])?;
            let Some(n) = m.string("name", &[])? else {
                return fail(format!("{func}: option `{key}`[{i}] needs a `name`"));
            };
            (n, m.string("unit", &[])?.unwrap_or_default())
        } else if let Ok(t) = x.clone().into_string() {
            match t.trim().strip_suffix(']').and_then(|t| t.rsplit_once('[')) {
                Some((n, u)) => (n.trim().to_string(), u.trim().to_string()),
                None => (t.trim().to_string(), String::new()),
            }
        } else {
            return fail(format!(
                "{func}: option `{key}`[{i}] must be a name (\"left [mm]\") or #{{name, unit}}, \
                 not {}",
                type_of(x)
            ));
        };
        if name.is_empty() || ch.names.contains(&name) {
            return fail(format!(
                "{func}: option `{key}`[{i}]: channel names must be given and distinct"
            ));
        }
        ch.names.push(name);
        ch.units.push(unit);
    }
    if ch.is_empty() {
        return fail(format!("{func}: option `{key}` names no channel"));
    }
    Ok(Some(ch))
}

fn io_shape(o: &Opts, func: &str) -> RhaiResultOf<(Channels, Channels, f64)> {
    let Some(inputs) = channels_of(o, "inputs", "drive", func)? else {
        return fail(format!(
            "{func}: option `inputs` (how many, or the actuators' names with units: \
             [\"left [mm]\", ...]) is required"
        ));
    };
    let Some(outputs) = channels_of(o, "outputs", "ch", func)? else {
        return fail(format!(
            "{func}: option `outputs` (how many responses, or their names with units) is required"
        ));
    };
    let Some(fs) = o.positive("fs")? else {
        return fail(format!("{func}: option `fs` (Hz) is required"));
    };
    Ok((inputs, outputs, fs))
}

fn exchange(
    o: &Opts,
    default: crate::rig::files::Exchange,
) -> RhaiResultOf<crate::rig::files::Exchange> {
    Ok(
        match o.string("format", &["rpc", "csv", "wav"])?.as_deref() {
            Some("csv") => crate::rig::files::Exchange::Csv,
            Some("wav") => crate::rig::files::Exchange::Wav,
            Some("rpc") => crate::rig::files::Exchange::Rpc,
            _ => default,
        },
    )
}

fn command_rig(s: &Rc<Session>, o: Opts) -> RhaiResultOf<RigHandle> {
    let func = "rig::command";
    let Some(program) = o.string("program", &[])? else {
        return fail("rig::command: option `program` is required");
    };
    let program = match s.resolve_exec(&program) {
        Ok(p) => p,
        Err(m) => return fail(format!("{func}: {m}")),
    };
    let args = match o.get("args") {
        None => Vec::new(),
        Some(v) => match v.read_lock::<Array>() {
            Some(a) => super::signals_api::strings(&a, func, "option `args`")?,
            None => return fail("rig::command: option `args` must be an array of strings"),
        },
    };
    let (inputs, outputs, fs) = io_shape(&o, func)?;
    let format = exchange(&o, crate::rig::files::Exchange::Csv)?;
    let timeout =
        std::time::Duration::from_secs_f64(o.f64_in("timeout", 0.0, 86_400.0)?.unwrap_or(600.0));
    let finish_on_interrupt =
        o.string("on_interrupt", &["stop", "finish"])?.as_deref() == Some("finish");
    let grace = std::time::Duration::from_secs_f64(o.f64_in("grace", 0.0, 3600.0)?.unwrap_or(10.0));
    let log_session = s.clone();
    let rig = crate::rig::command::CommandRig {
        program,
        args,
        dir: s.run_dir().to_path_buf(),
        format,
        inputs,
        outputs,
        fs,
        timeout,
        next: 0,
        log: Box::new(move |line| log_session.output("stderr", line)),
        events: Vec::new(),
        stem: s.next_rig_stem(),
        finish_on_interrupt,
        grace,
        last_response: None,
    };
    Ok(RigHandle(s.new_rig(Box::new(rig))))
}

fn index(h: &HistoryHandle, i: i64, what: &str) -> RhaiResultOf<usize> {
    let n = h.0.iterations.len();
    if i < 0 || i as usize >= n {
        return fail(format!(
            "history.{what}: iteration {i} does not exist; there are {n} (0 = the linear \
             solution … {})",
            n - 1
        ));
    }
    Ok(i as usize)
}

fn nested(v: impl Iterator<Item = Vec<f64>>) -> Array {
    v.map(|x| Dynamic::from_array(floats(x))).collect()
}

pub fn register(api: &mut Api, session: &Rc<Session>) {
    api.engine()
        .register_type_with_name::<HistoryHandle>("History")
        .register_fn("to_string", |h: &mut HistoryHandle| {
            match h.0.iterations.get(h.0.best) {
                Some(b) => format!(
                    "History({} plays, best iteration {}, largest η {:.3} %{})",
                    h.0.iterations.len(),
                    h.0.best,
                    b.eta.iter().fold(0.0f64, |a, b| a.max(*b)),
                    if h.0.stopped.is_some() {
                        ", stopped by a limit"
                    } else {
                        ""
                    }
                ),
                None => "History(no drive played: stopped by a limit)".to_string(),
            }
        });

    api.doc(
        "function",
        "rig::linear(model: Model, #{noise, quantisation, seed}) -> Rig",
        "A virtual linear rig measured through transducers: Gaussian `noise` (RMS, one value or \
         one per response channel, drawn afresh at every play from `seed`) and ADC \
         `quantisation` (the step, one value or one per channel).",
        r#"let r = rig::linear(ss([[0.5]], [[1.0]], [[1.0]], [[0.0]], 10), #{noise: 0.01, quantisation: 0.001, seed: 4});
let y = r.play(zeros(10, 1, 100));
assert(y.rms()[0] > 0.005 && y.rms()[0] < 0.02);"#,
    );
    let s = session.clone();
    api.module_fn(
        "rig",
        "linear",
        move |m: Model, o: Map| -> RhaiResultOf<RigHandle> {
            let o = Opts::new("rig::linear", o, &TRANSDUCER_KEYS)?;
            let rig = super::lab_api::linear_rig(&m)?;
            let t = transducers(&o, &s, "rig::linear")?;
            let rig = err("rig::linear", rig.with_transducers(t))?;
            Ok(RigHandle(s.new_rig(Box::new(rig))))
        },
    );

    api.doc(
        "function",
        "rig::mck(#{mass, damping, stiffness, fs, output, scale, forced, noise, quantisation, seed}) -> Rig",
        "A virtual n-DOF mass–spring–damper rig, M z̈ + C ż + K z = forces (eq. 7.13), \
         discretised exactly (zero-order hold) at `fs`. `mass`, `damping`, `stiffness`: n×n \
         matrices (or an array of diagonal values); `forced`: the degrees of freedom driven by \
         force inputs (default all, numbered from 0); `output`: \"displacement\" (default), \
         \"velocity\" or \"acceleration\" at every degree of freedom, times `scale` (e.g. 1000 \
         for mm); transducer options as rig::linear. `ageing: #{loss, life, b, channel}` makes \
         the specimen age (thesis sec. 10.2): after every play the pseudo-damage (rainflow, \
         exponent `b`, default 5) of response `channel` (default 0) is added up and the \
         stiffness becomes (1 − `loss` · min(D / `life`, 1)) · K (`loss` default 0.2, at most \
         0.9); `to_string` shows the stiffness left.",
        r#"// the two-mass system of thesis eq. 7.14, displacements in mm
let r = rig::mck(#{mass: [1, 2], damping: [[25, -10], [-10, 60]],
                   stiffness: [[1100, -300], [-300, 400]], fs: 50, scale: 1000});
assert(r.inputs == 2 && r.outputs == 2);
let y = r.play(zeros(50, 2, 10) + 1.0);
assert(y.max_abs()[0] > 0.0);
// a specimen that loses 30 % of its stiffness over ten plays of a load
let f = excite::random(#{channels: 2, fs: 50, duration: 20, band: [0.5, 5], seed: 1});
let life = 10 * metrics::damage(r.play(f), #{b: 3})[0];
let aged = rig::mck(#{mass: [1, 2], damping: [[25, -10], [-10, 60]],
                      stiffness: [[1100, -300], [-300, 400]], fs: 50, scale: 1000,
                      ageing: #{loss: 0.3, life: life, b: 3}});
let first = aged.play(f).max_abs()[0];
for i in 0..12 { aged.play(f); }
assert(aged.play(f).max_abs()[0] > 1.2 * first && `${aged}`.contains("stiffness 70.0 % of new"));"#,
    );
    let s = session.clone();
    api.module_fn("rig", "mck", move |o: Map| {
        let mut keys = vec![
            "mass",
            "damping",
            "stiffness",
            "fs",
            "output",
            "scale",
            "forced",
            "ageing",
        ];
        keys.extend(TRANSDUCER_KEYS);
        let o = Opts::new("rig::mck", o, &keys)?;
        let (mm, c, k) = (
            matrix_of(&o, "mass")?,
            matrix_of(&o, "damping")?,
            matrix_of(&o, "stiffness")?,
        );
        let Some(fs) = o.positive("fs")? else {
            return fail("rig::mck: option `fs` (Hz) is required");
        };
        let quantity = match o
            .string("output", &["displacement", "velocity", "acceleration"])?
            .as_deref()
        {
            Some("velocity") => Quantity::Velocity,
            Some("acceleration") => Quantity::Acceleration,
            _ => Quantity::Displacement,
        };
        let scale = o.positive("scale")?.unwrap_or(1.0);
        let n = mm.rows();
        let forced: Vec<usize> = match o.numbers("forced")? {
            None => (0..n).collect(),
            Some(v) => {
                if v.iter().any(|x| *x < 0.0 || x.fract() != 0.0) {
                    return fail("rig::mck: option `forced` must list degrees of freedom 0, 1, …");
                }
                v.iter().map(|x| *x as usize).collect()
            }
        };
        let model = err("rig::mck", mck(&mm, &c, &k, &forced, quantity, scale, fs))?;
        let t = transducers(&o, &s, "rig::mck")?;
        if let Some(a) = o.get("ageing") {
            const F: &str = "rig::mck ageing";
            let Some(a) = a.clone().try_cast::<Map>() else {
                return fail(format!(
                    "{F}: `ageing` must be #{{loss, life, b, channel}}, not {}",
                    super::options::type_of(a)
                ));
            };
            let a = Opts::new(F, a, &["loss", "life", "b", "channel"])?;
            let Some(life) = a.positive("life")? else {
                return fail(format!(
                    "{F}: `life` (the pseudo-damage at which `loss` is reached) is required"
                ));
            };
            let ageing = crate::rig::ageing::Ageing {
                loss: a.f64_in("loss", 0.0, 0.9)?.unwrap_or(0.2),
                life,
                b: a.positive("b")?.unwrap_or(5.0),
                channel: a
                    .int_in("channel", 0, model.outputs() as i64 - 1)?
                    .unwrap_or(0) as usize,
            };
            let structure = crate::rig::ageing::Structure {
                m: mm,
                c,
                k,
                forced,
                quantity,
                scale,
                fs,
            };
            let rig = err(
                "rig::mck",
                crate::rig::ageing::AgeingRig::new(structure, ageing, t),
            )?;
            return Ok(RigHandle(s.new_rig(Box::new(rig))));
        }
        let rig = err("rig::mck", LinearRig::new(model).with_transducers(t))?;
        Ok(RigHandle(s.new_rig(Box::new(rig))))
    });

    register_presets(api, session);

    api.doc(
        "function",
        "rig::files(#{outbox, inbox, inputs, outputs, fs, format, timeout, poll}) -> Rig",
        "A rig behind a file exchange, as a lab controller plays drive files: each play writes \
         `drive_NNN.drv` (RPC III, the default `format`; or `.csv`, `.wav`) into the `outbox` \
         folder, waits up to `timeout` s (default 600), looking every `poll` s (default 0.5), for \
         `response_NNN.rsp` in the `inbox` folder and takes it only when it is complete: \
         unchanged for two polls, fully parsed (a CSV ends with its line break) and exactly the \
         response channels and the drive's sample count at `fs` (controllers should write it \
         under another name and rename it into place). Drives appear under their final name \
         only when complete (written as `.drive_NNN.drv.<pid>.part`, then linked into place). \
         `inputs` and `outputs`: how many, or the channels' names with units (\"left [mm]\" or \
         #{name, unit}); `fs` in Hz. Both folders must exist inside the campaign folder or a \
         folder granted with --allow. A response already present is used without replaying (a \
         resumed run), after checking that the outbox holds the same drive.",
        r#"let r = rig::files(#{outbox: ".", inbox: ".", inputs: ["left [mm]", #{name: "right", unit: "mm"}],
                     outputs: ["strain [µε]"], fs: 100, format: "csv", timeout: 0.05, poll: 0.01});
assert(r.inputs == 2 && r.input_units == ["mm", "mm"] && r.output_names == ["strain"]);
// a controller that is not running: the play times out, naming the file it waited for
let e = "";
try { r.play(zeros(100, 2, 10)); } catch (x) { e = x; }
assert(e.contains("no complete response") && e.contains("response_000.csv"));"#,
    );
    let s = session.clone();
    api.module_fn("rig", "files", move |o: Map| {
        let o = Opts::new(
            "rig::files",
            o,
            &[
                "outbox", "inbox", "inputs", "outputs", "fs", "format", "timeout", "poll",
            ],
        )?;
        files_rig(&s, o)
    });

    api.doc(
        "function",
        "rig::command(#{program, args, inputs, outputs, fs, format, timeout, on_interrupt, grace}) -> Rig",
        "A rig that is an external program (a co-simulation, a controller's command-line \
         player): each play writes the drive into the run folder as `rig_drive_NNN.<ext>`, runs \
         `program` with `args` — `{drive}`, `{response}` and `{iteration}` replaced by the file \
         paths and the play number — and reads the response file it wrote. `format`: \"csv\" \
         (default), \"wav\" or \"rpc\"; `timeout` in s (default 600); `inputs` and `outputs` \
         as for rig::files. The program runs in a process group of its own: on a timeout the \
         whole group is ended, every child it started included. On Ctrl-C or SIGTERM during a \
         play, `on_interrupt` \"stop\" (default) sends the group SIGTERM and, `grace` s later \
         (default 10), SIGKILL — the play is not recorded and `reverso resume` plays it again; \
         \"finish\" lets the program finish its play, which is journaled, and the run stops \
         after it. A second rig::command of one run names its files `rig2_drive_NNN`, the \
         third `rig3_…`, so rigs never share exchange files. Its standard error goes to the run log; a non-zero \
         exit, a timeout or a missing, incomplete or invalid response is an error. Only programs \
         granted with `--allow-exec PATH` may run.",
        r#"// without --allow-exec the program is refused, with the way to grant it
let refused = false;
try {
    rig::command(#{program: "sh", args: ["-c", "cp {drive} {response}"], inputs: 1, outputs: 1, fs: 100});
} catch (e) {
    refused = `${e}`.contains("--allow-exec") || `${e}`.contains("not found");
}
assert(refused);"#,
    );
    let s = session.clone();
    api.module_fn("rig", "command", move |o: Map| {
        let o = Opts::new(
            "rig::command",
            o,
            &[
                "program",
                "args",
                "inputs",
                "outputs",
                "fs",
                "format",
                "timeout",
                "on_interrupt",
                "grace",
            ],
        )?;
        command_rig(&s, o)
    });

    api.doc(
        "function",
        "iterate(rig: Rig, inv: Inverse, desired: Signals [, #{max_iter, gain, target, band, limits, response_limits, zero_drive, retries, reidentify, reidentify_every, q_filter, first_scale, ramp, max_step, units, files, folder}]) -> History",
        "The drive iteration (sec. 6.4): the rig's response to a zero drive is measured first and \
         compensated (`zero_drive`, default true); iteration 0 plays the linear solution; each \
         correction plays drive + gain · inv.apply(desired − response), band-limited (`band`: \
         [lo, hi] Hz, \"auto\" — the band of the desired responses' PSD, the default — or \
         \"none\"); `gain` one value or one per drive (default 1); stops when every channel's η ≤ \
         `target` % (default 1) or after `max_iter` corrections (default 5). `limits` #{peak, \
         rms, rate, policy: \"abort\"|\"clip\"} are checked on every drive before it is played — \
         under \"abort\" an over-limit drive is never played; `response_limits` #{peak, rms} after \
         every play; the rig's own limits (rig.with_limits) apply as well, the stricter wins. A \
         limit ends the loop and the history comes back with every play before it \
         (history.stopped says which play, channel, sample and limit). Everything knowable \
         before the first play is checked first (see preflight); without `folder`, a second \
         iterate of the script writes into its own `iterate_2/`. If η grows the loop returns to the best drive and halves the gain, at most \
         `retries` times (default 3). `reidentify`: identification options as for ident::arx \
         (#{order, kind, ...}), or as for ident::subspace with `method: \"subspace\"` \
         (#{method: \"subspace\", states, horizon, kind, ...}); before each correction the model is re-identified on the latest \
         drive and response (sec. 6.4.4) — before every `reidentify_every`-th correction (default \
         1: each) — and its inverse kept only if stable and better at reproducing the latest \
         drive (else an event says why not); with `accumulate: true` in that map the model is \
         identified on every play so far instead (each a record of its own, its lagged products \
         added to the earlier plays' by model.update; least squares only), and each event says \
         on how many plays. `q_filter`: the robustness filter Q of ILC, a \
         low-pass cut-off in Hz or [lo, hi] — every corrected drive becomes Q(drive + \
         correction), zero-phase, so that a band where the model's phase is wrong cannot grow \
         (what lies outside Q is then not learned). A cautious start, as RPC and TWR offer it: \
         `first_scale` (e.g. 0.25) plays the linear solution at that level, towards the desired \
         responses at that level, and `ramp` (levels for the next plays, e.g. [0.5, 0.75]; \
         default doubling: 0.25 → 0.5 → 1) brings the drive up to full level, each correction \
         made at full level from the play before and played at the next level; η is measured \
         at each play's level (history.levels), the ramp's plays come before the `max_iter` \
         corrections, and a loop that ends below full level says so and is never accepted. A \
         drive limit that refuses a play under \"abort\" says at what scale the drive would \
         fit, and the first_scale to start with. Every correction is checked for proportion \
         before it is played: per drive, the change's RMS and peak against the drive's may be at \
         most `max_step` (default 1000) × the largest η it corrects (as a fraction), and never \
         more than the drive itself — a larger change is shrunk to that size, and one that \
         would shrink below 5 % of itself is not played (the loop stops with its best drive \
         and says why). Units: a desired channel in a compatible unit \
         (N against the rig's kN, µε against mε, in against mm) is converted to the rig's with \
         a line saying so; a unit of another dimension is refused before the first play, and \
         so is one reverso does not know unless `units: \"accept_unknown\"`. Every drive and \
         response is \
         written into the run folder, or its sub-folder `folder`, as `iter_NN_drive` and \
         `iter_NN_response` (`files`: \"rpc\" default — RPC III by its conventions, \
         `iter_NN_drive.drv` and `iter_NN_response.rsp`, 32-bit float, with names and units —, \"wav\" (32-bit float), \"csv\" or \"none\"; the bit-exact record of every \
         play is the run's journal). In a run folder the loop keeps only the play it corrects \
         from in memory, whatever `max_iter`: the others, and the zero-drive response, are read \
         back from the journal when the loop returns to them or history.drive / \
         history.response / history.zero_response asks for them, and the best is in memory when \
         it ends. With an optimal inverse's circulant solve (`max_cg: 0`) a correction works in \
         the error's own buffer and the drive it corrects is read back after the solve, so \
         the loop holds about three records (the desired responses, one more, and the solve's \
         or the play's second) at any iteration.",
        r#"let plant = ss([[0.5]], [[1.0]], [[1.0]], [[0.5]], 100);
let r = rig::linear(ss([[0.55]], [[1.1]], [[1.0]], [[0.45]], 100));   // the rig differs a little
let desired = plant.simulate(excite::random(#{fs: 100, duration: 20, band: [0, 20], fade: 1, seed: 9}));
let h = iterate(r, invert::auto(plant), desired, #{max_iter: 6, target: 0.1, files: "none"});
assert(h.eta()[h.best][0] < 0.1 && h.iterations >= 2);
// norm-optimal ILC with a robustness filter above the desired band
let q = iterate(r, invert::optimal(plant), desired, #{q_filter: 30, target: 0.1, files: "none"});
assert(q.eta()[q.best][0] < 0.5);"#,
    );
    let s = session.clone();
    api.global(
        "iterate",
        move |r: RigHandle, inv: InverseHandle, d: Signals, o: Map| {
            let o = Opts::new("iterate", o, ITERATE_KEYS)?;
            run_iterate(&s, &r, &inv, &d, o)
        },
    );
    let s = session.clone();
    api.global(
        "iterate",
        move |r: RigHandle, inv: InverseHandle, d: Signals| {
            run_iterate(&s, &r, &inv, &d, Opts::empty("iterate"))
        },
    );

    api.doc(
        "function",
        "iterate_each(rig: Rig, inv: Inverse, iterations: [#{name, desired, folder}] [, #{iterate options less folder, threads}]) -> [History]",
        "Many drive iterations on one rig and inverse — the events of a schedule — each as \
         iterate would run it with the same options, the histories returned in the order given. \
         Each iteration is #{name, desired, folder}: a name (unique), the desired responses, and \
         the folder of its iteration files (default its name). Everything knowable about every \
         iteration is checked before any is played (see preflight). On a virtual rig (rig::linear, \
         rig::mck, the presets, behind their limits) the iterations run side by side, up to \
         `threads` at once (default: the machine's cores), each on a copy of the rig of its own \
         whose transducer noise is a stream picked by the iteration's name — so every history is \
         the same bits whatever `threads` is, whichever iterations run beside it, and in whichever \
         shard of a cluster job it runs. A rig that is one physical thing (rig::files, \
         rig::command) or remembers its plays (an ageing specimen) plays them one after the \
         other. The copies' plays are not journaled — a resumed run makes them again, bit for \
         bit; in a run folder their bit-exact records are kept under plays/forks/<folder>/ for \
         the loops to read back, so each holds about three records in memory, as iterate does.",
        r#"let m = ss([[0.5]], [[1.0]], [[1.0]], [[0.5]], 100);
let bench = rig::linear(ss([[0.55]], [[1.1]], [[1.0]], [[0.45]], 100), #{noise: 0.001, seed: 3});
let jobs = [];
for i in 1..=3 {
    let d = m.simulate(excite::random(#{fs: 100, duration: 10, band: [0, 20], fade: 1, seed: i}));
    jobs.push(#{name: `event${i}`, desired: d});
}
let one = iterate_each(bench, invert::auto(m), jobs, #{max_iter: 3, threads: 1, files: "none"});
let two = iterate_each(bench, invert::auto(m), jobs, #{max_iter: 3, threads: 2, files: "none"});
for i in 0..3 {
    assert(one[i].eta()[one[i].best][0] < 1.0);
    let diff = one[i].drive(one[i].best) - two[i].drive(two[i].best);
    assert(diff.max_abs() == [0.0]);   // the same bits whatever the threads
}"#,
    );
    let s = session.clone();
    api.global(
        "iterate_each",
        move |r: RigHandle, inv: InverseHandle, jobs: Array, o: Map| {
            let keys = iterate_each_keys();
            let o = Opts::new("iterate_each", o, &keys)?;
            run_iterate_each(&s, &r, &inv, jobs, o)
        },
    );
    let s = session.clone();
    api.global(
        "iterate_each",
        move |r: RigHandle, inv: InverseHandle, jobs: Array| {
            run_iterate_each(&s, &r, &inv, jobs, Opts::empty("iterate_each"))
        },
    );

    api.doc(
        "function",
        "preflight(rig: Rig, desired: Signals [, #{iterate options}])",
        "Everything an iteration towards `desired` on `rig` can know before its first play, \
         checked without playing: sampling rate, channel count and names of the desired \
         responses against the rig's (the message gives the fix, e.g. `.resample(64)`), the \
         options of iterate, the limits against the rig's channels, the desired responses \
         against the response limits, and the iteration files of `folder`. campaign::run calls \
         it before it excites the rig.",
        r#"let r = rig::suspension3();
let d = zeros(64, 3, 640).with_names(r.output_names);
preflight(r, d, #{max_iter: 3});
let e = "";
try { preflight(r, zeros(250, 3, 2500).with_names(r.output_names)); } catch (x) { e = x; }
assert(e.contains("resample(64)"));"#,
    );
    let s = session.clone();
    api.global(
        "preflight",
        move |r: RigHandle, d: Signals, o: Map| -> RhaiResultOf<()> {
            let o = Opts::new("iterate", o, ITERATE_KEYS)?;
            run_preflight(&s, &r, &d, o)
        },
    );
    let s = session.clone();
    api.global(
        "preflight",
        move |r: RigHandle, d: Signals| -> RhaiResultOf<()> {
            run_preflight(&s, &r, &d, Opts::empty("iterate"))
        },
    );

    api.doc(
        "property",
        "history.stopped -> string",
        "Why a limit ended the iteration — the play, channel, sample and limit — or \"\" when it \
         ran to its target or its iteration count. The history holds every play before it, so \
         the report can still be drawn.",
        r#"let m = ss([[0.5]], [[1.0]], [[1.0]], [[1.0]], 10);
let d = m.simulate(excite::random(#{fs: 10, duration: 20, rms: 1, seed: 1}));
let h = iterate(rig::linear(m).with_limits(#{drive: #{peak: 0.5}}), invert::auto(m), d, #{files: "none"});
assert(h.stopped.contains("peak limit of 0.5") && h.iterations == 0);"#,
    )
    .getter("stopped", |h: &mut HistoryHandle| {
        h.0.stopped.clone().unwrap_or_default()
    });

    api.doc(
        "property",
        "history.iterations -> int",
        "How many drives were played (the linear solution counts; the zero drive does not).",
        r#"let m = ss([[0.5]], [[1.0]], [[1.0]], [[1.0]], 10);
let h = iterate(rig::linear(m), invert::auto(m), m.simulate(excite::random(#{fs: 10, duration: 20, seed: 1})), #{files: "none"});
assert(h.iterations == 1);"#,
    )
    .getter("iterations", |h: &mut HistoryHandle| {
        h.0.iterations.len() as i64
    });
    api.doc(
        "property",
        "history.best -> int",
        "The iteration whose largest η is smallest (its drive is history.result()).",
        r#"let m = ss([[0.5]], [[1.0]], [[1.0]], [[1.0]], 10);
let h = iterate(rig::linear(m), invert::auto(m), m.simulate(excite::random(#{fs: 10, duration: 20, seed: 1})), #{files: "none"});
assert(h.best == 0);"#,
    )
    .getter("best", |h: &mut HistoryHandle| h.0.best as i64);
    api.doc(
        "property",
        "history.events -> [string]",
        "What happened besides plain corrections: limit clipping, divergence guard actions, why \
         the loop stopped.",
        r#"let m = ss([[0.5]], [[1.0]], [[1.0]], [[1.0]], 10);
let h = iterate(rig::linear(m), invert::auto(m), m.simulate(excite::random(#{fs: 10, duration: 20, seed: 1})), #{files: "none"});
assert(h.events[0].contains("target"));"#,
    )
    .getter("events", |h: &mut HistoryHandle| -> Array {
        h.0.events.iter().map(|e| Dynamic::from(e.clone())).collect()
    });
    api.doc(
        "method",
        "history.eta() -> [[float]]",
        "η (%) per iteration (0 = the linear solution), per response channel (eq. 6.11).",
        r#"let m = ss([[0.5]], [[1.0]], [[1.0]], [[1.0]], 10);
let h = iterate(rig::linear(m), invert::auto(m), m.simulate(excite::random(#{fs: 10, duration: 20, seed: 1})), #{files: "none"});
assert(h.eta()[0][0] < 1e-9);"#,
    )
    .global("eta", |h: &mut HistoryHandle| {
        nested(h.0.iterations.iter().map(|i| i.eta.clone()))
    });
    api.doc(
        "method",
        "history.rms_error() -> [[float]]",
        "RMS of the response error per iteration, per response channel, in the response units.",
        r#"let m = ss([[0.5]], [[1.0]], [[1.0]], [[1.0]], 10);
let h = iterate(rig::linear(m), invert::auto(m), m.simulate(excite::random(#{fs: 10, duration: 20, seed: 1})), #{files: "none"});
assert(h.rms_error()[0][0] < 1e-9);"#,
    )
    .global("rms_error", |h: &mut HistoryHandle| {
        nested(h.0.iterations.iter().map(|i| i.rms_error.clone()))
    });
    api.doc(
        "method",
        "history.gain() -> [[float]]",
        "The correction gain per iteration, per drive channel (empty for the linear solution; \
         halved by the divergence guard).",
        r#"let m = ss([[0.5]], [[1.0]], [[1.0]], [[1.0]], 10);
let r = rig::linear(ss([[0.5]], [[1.2]], [[1.0]], [[0.9]], 10));
let h = iterate(r, invert::auto(m), m.simulate(excite::random(#{fs: 10, duration: 20, seed: 1})), #{gain: 0.8, files: "none"});
assert(h.gain()[0].len() == 0 && h.gain()[1] == [0.8]);"#,
    )
    .global("gain", |h: &mut HistoryHandle| {
        nested(h.0.iterations.iter().map(|i| i.gain.clone()))
    });
    api.doc(
        "method",
        "history.levels() -> [float]",
        "The level each iteration was played at: 1 for the full test, below 1 for the plays of \
         a cautious start (`first_scale`, `ramp`); η is measured against the desired responses \
         at that level.",
        r#"let m = ss([[0.5]], [[1.0]], [[1.0]], [[1.0]], 10);
let d = m.simulate(excite::random(#{fs: 10, duration: 20, seed: 1}));
let h = iterate(rig::linear(m), invert::auto(m), d, #{first_scale: 0.25, max_iter: 1, target: 0.0, files: "none"});
// 25 %, 50 %, then the one correction of max_iter at full level
assert(h.levels() == [0.25, 0.5, 1.0]);"#,
    )
    .global("levels", |h: &mut HistoryHandle| -> Array {
        h.0.iterations
            .iter()
            .map(|i| Dynamic::from_float(i.level))
            .collect()
    });
    api.doc(
        "method",
        "history.clipped() -> [int]",
        "Per iteration, the drive samples the limits changed under the \"clip\" policy (0: \
         played as computed). A clipped best drive is not the drive the inverse asked for: \
         policies::accept does not accept it.",
        r#"let m = ss([[0.5]], [[1.0]], [[1.0]], [[1.0]], 10);
let d = m.simulate(excite::random(#{fs: 10, duration: 20, seed: 1, rms: 1}));
let h = iterate(rig::linear(m).with_limits(#{drive: #{peak: 0.5}, policy: "clip"}), invert::auto(m), d, #{max_iter: 1, files: "none"});
assert(h.clipped()[0] > 0);"#,
    )
    .global("clipped", |h: &mut HistoryHandle| -> Array {
        h.0.iterations
            .iter()
            .map(|i| Dynamic::from_int(i.clipped as i64))
            .collect()
    });
    api.doc(
        "method",
        "history.out_of_band() -> [float]",
        "Per response channel, how many times the desired responses' power outside the \
         correction band (history's `band`) the best iteration's response holds there (Welch \
         PSDs as the report draws them). The report and policies::accept flag a channel above \
         10 × (metrics::OUT_OF_BAND_RATIO): clipping, a rate limit or an excited resonance puts \
         that power into the specimen. Empty when the loop ran without a band or played nothing.",
        r#"let m = ss([[0.5]], [[1.0]], [[1.0]], [[1.0]], 64);
let d = m.simulate(excite::random(#{fs: 64, duration: 32, band: [0.5, 10], fade: 1, seed: 1}));
let clean = iterate(rig::linear(m), invert::auto(m), d, #{max_iter: 1, band: [0, 12], files: "none"});
assert(clean.out_of_band()[0] < 2.0);
let cut = iterate(rig::linear(m).with_limits(#{drive: #{peak: 0.3}, policy: "clip"}), invert::auto(m), d,
                  #{max_iter: 1, band: [0, 12], files: "none"});
assert(cut.out_of_band()[0] > 10.0);"#,
    )
    .global("out_of_band", |h: &mut HistoryHandle| -> RhaiResultOf<Array> {
        let (Some(band), false) = (h.0.band, h.0.iterations.is_empty()) else {
            return Ok(Array::new());
        };
        let best = err("history.out_of_band", h.0.response(h.0.best))?;
        err(
            "history.out_of_band",
            crate::metrics::out_of_band(&h.0.desired, &best, band),
        )
        .map(|v| v.into_iter().map(Dynamic::from_float).collect())
    });
    api.doc(
        "method",
        "history.zero_response() -> Signals",
        "The rig's response to a zero drive, measured before the linear solution (sec. 6.4.1); \
         an error when the iteration ran with `zero_drive: false`.",
        r#"let m = ss([[0.5]], [[1.0]], [[1.0]], [[1.0]], 10);
let h = iterate(rig::linear(m), invert::auto(m), m.simulate(excite::random(#{fs: 10, duration: 20, seed: 1})), #{files: "none"});
assert(h.zero_response().max_abs()[0] == 0.0);"#,
    )
    .global("zero_response", |h: &mut HistoryHandle| -> RhaiResultOf<Signals> {
        match h.0.zero_response() {
            Ok(Some(z)) => Ok(z),
            Ok(None) => fail("history.zero_response: the iteration ran with `zero_drive: false`"),
            Err(e) => fail(format!("history.zero_response: {e}")),
        }
    });
    api.doc(
        "method",
        "history.desired() -> Signals",
        "The desired responses the drives were iterated towards.",
        r#"let m = ss([[0.5]], [[1.0]], [[1.0]], [[1.0]], 10);
let d = m.simulate(excite::random(#{fs: 10, duration: 20, seed: 1}));
let h = iterate(rig::linear(m), invert::auto(m), d, #{files: "none"});
assert(h.desired().max_abs() == d.max_abs());"#,
    )
    .global("desired", |h: &mut HistoryHandle| h.0.desired.clone());
    api.doc(
        "method",
        "history.drive(i: int) -> Signals",
        "The drive played at iteration `i` (after any clipping); in a run folder read back \
         bit-exact from the run's journal unless it is the best.",
        r#"let m = ss([[0.5]], [[1.0]], [[1.0]], [[1.0]], 10);
let h = iterate(rig::linear(m), invert::auto(m), m.simulate(excite::random(#{fs: 10, duration: 20, seed: 1})), #{files: "none"});
assert(h.drive(0).len == 200);"#,
    )
    .global("drive", |h: &mut HistoryHandle, i: i64| {
        index(h, i, "drive").and_then(|k| err("history.drive", h.0.drive(k)))
    });
    api.doc(
        "method",
        "history.response(i: int) -> Signals",
        "The rig's response at iteration `i`; in a run folder read back bit-exact from the \
         run's journal unless it is the best.",
        r#"let m = ss([[0.5]], [[1.0]], [[1.0]], [[1.0]], 10);
let h = iterate(rig::linear(m), invert::auto(m), m.simulate(excite::random(#{fs: 10, duration: 20, seed: 1})), #{files: "none"});
assert(h.response(0).channels == 1);"#,
    )
    .global("response", |h: &mut HistoryHandle, i: i64| {
        index(h, i, "response").and_then(|k| err("history.response", h.0.response(k)))
    });
    api.doc(
        "method",
        "history.result() -> Signals",
        "The best drive (history.drive(history.best)).",
        r#"let m = ss([[0.5]], [[1.0]], [[1.0]], [[1.0]], 10);
let h = iterate(rig::linear(m), invert::auto(m), m.simulate(excite::random(#{fs: 10, duration: 20, seed: 1})), #{files: "none"});
assert(h.result().len == h.drive(h.best).len);"#,
    )
    .global("result", |h: &mut HistoryHandle| -> RhaiResultOf<Signals> {
        match h.0.result() {
            Ok(Some(d)) => Ok(d),
            Err(e) => fail(format!("history.result: {e}")),
            Ok(None) => fail(format!(
                "history.result: no drive was played ({})",
                h.0.stopped.as_deref().unwrap_or("the loop stopped before its first play")
            )),
        }
    });
}

const PRESET_KEYS: [&str; 6] = [
    "noise",
    "quantisation",
    "seed",
    "offsets",
    "nonlinearity",
    "oversample",
];

/// One of the servo-hydraulic presets, with the script's options applied.
fn preset_rig(
    func: &'static str,
    build: fn() -> Result<HydraulicRig, crate::rig::RigError>,
    o: Map,
    session: &Session,
) -> RhaiResultOf<RigHandle> {
    let o = Opts::new(func, o, &PRESET_KEYS)?;
    let mut rig = err(func, build())?;
    if let Some(k) = o.int_in("oversample", 8, 1024)? {
        rig = err(func, rig.with_oversample(k as usize))?;
    }
    if let Some(f) = o.f64_in("nonlinearity", 0.0, 10.0)? {
        rig = err(func, rig.with_nonlinearity(f))?;
    }
    if let Some(v) = o.one_or_many("offsets")? {
        let v = if v.len() == 1 {
            vec![v[0]; rig.outputs()]
        } else {
            v
        };
        rig = err(func, rig.with_offsets(&v))?;
    }
    let t = transducers(&o, session, func)?;
    let rig = err(func, rig.with_transducers(t))?;
    Ok(RigHandle(session.new_rig(Box::new(rig))))
}

macro_rules! preset_options {
    () => {
        " Options: `noise` and `quantisation` (response units; one value or \
     one per channel) with `seed`, as rig::linear; `offsets`, the transducers' zero offsets; \
     `nonlinearity`, a factor on every nonlinear term (0: the linear part, 1: the preset, \
     default); `oversample`, integration steps per sample (at least the preset's, which \
     resolves its fastest dynamics). The model: PID + ΔP displacement loop, 2nd-order valve, \
     turbulent orifice, oil column, piston with end stops, 1:2 bell cranks with their angle \
     nonlinearity, progressive rubber mounts with amplitude-dependent damping; RK4 at \
     oversample × fs, a 4-pole anti-alias filter at 0.4 fs, then sampling at fs. Drives are \
     displacement commands in mm."
    };
}

fn register_presets(api: &mut Api, session: &Rc<Session>) {
    type Build = fn() -> Result<HydraulicRig, crate::rig::RigError>;
    let presets: [(&'static str, &'static str, &'static str, &'static str, &'static str, Build); 4] = [
        (
            "spring_tester",
            "rig::spring_tester",
            "rig::spring_tester([#{noise, quantisation, seed, offsets, nonlinearity, oversample}]) -> Rig",
            concat!(
                "Case study 1 (sec. 8.2) as a virtual rig: the high-speed spring tester at 256 Hz — \
             one 15 kN actuator, a 250 Hz valve, a 1:6.2 crank, a guided shaft on five \
             progressive valve springs; the response is the spring displacement (mm) on an \
             external LVDT.",
                preset_options!()
            ),
            r#"let r = rig::spring_tester();
assert(r.inputs == 1 && r.outputs == 1 && r.fs == 256.0);
let y = r.play(excite::random(#{fs: 256, duration: 2, band: [1, 60], rms: 1, seed: 1}));
assert(y.rms()[0] > 2.0);"#,
            crate::rig::presets::spring_tester,
        ),
        (
            "suspension3",
            "rig::suspension3",
            "rig::suspension3([#{noise, quantisation, seed, offsets, nonlinearity, oversample}]) -> Rig",
            concat!(
                "Case study 2 (sec. 8.3) as a virtual rig at 64 Hz: two 40 kN actuators turning the \
             wishbones through 1:2 bell cranks and rubber bushings against the torsion bars, a \
             25 kN actuator shaking the gearbox on its isolator and two load cells; responses \
             strain_left, strain_right (µε) and gearbox_load (kN).",
                preset_options!()
            ),
            r#"let r = rig::suspension3(#{noise: 0.5, seed: 3, offsets: [2.0, -1.0, 0.05]});
assert(r.inputs == 3 && r.outputs == 3);
let y = r.play(zeros(64, 3, 64));
assert(y.mean()[0] > 1.8 && y.mean()[0] < 2.2);"#,
            crate::rig::presets::suspension3,
        ),
        (
            "vehicle4",
            "rig::vehicle4",
            "rig::vehicle4([#{noise, quantisation, seed, offsets, nonlinearity, oversample}]) -> Rig",
            concat!(
                "Case study 3 (sec. 8.4) as a virtual rig at 64 Hz: two wheel actuators on the \
             semi-trailing arms and two boot-load actuators on the longitudinal beams of a body \
             on its test stand; responses arm_disp_left, arm_disp_right (mm, arm to body) and \
             beam_strain_left, beam_strain_right (µε), strongly cross-coupled.",
                preset_options!()
            ),
            r#"let r = rig::vehicle4(#{nonlinearity: 0});
assert(r.inputs == 4 && r.outputs == 4);"#,
            crate::rig::presets::vehicle4,
        ),
        (
            "chassis5",
            "rig::chassis5",
            "rig::chassis5([#{noise, quantisation, seed, offsets, nonlinearity, oversample}]) -> Rig",
            concat!(
                "Case study 4 (sec. 8.5) as a virtual rig at 64 Hz: a pick-up chassis front with two \
             spindle actuators through bell cranks, two cab-mount actuators and an engine \
             actuator on rubber mounts; responses torsion_left, torsion_right, rail_left, \
             rail_right and engine_bracket (µε).",
                preset_options!()
            ),
            r#"let r = rig::chassis5(#{oversample: 40});
assert(r.inputs == 5 && r.outputs == 5);"#,
            crate::rig::presets::chassis5,
        ),
    ];
    for (name, func, sig, doc, example, build) in presets {
        api.doc("function", sig, doc, example);
        let s = session.clone();
        api.module_fn("rig", name, move || preset_rig(func, build, Map::new(), &s));
        let s = session.clone();
        api.module_fn("rig", name, move |o: Map| preset_rig(func, build, o, &s));
    }
}

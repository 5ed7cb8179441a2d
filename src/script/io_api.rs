//! Script API of file I/O: `io::read` and `io::write`, confined by the session's sandbox and
//! recorded (path and SHA-256) for run provenance.

use super::api::Api;
use super::options::Opts;
use super::session::Session;
use super::RhaiResultOf;
use super::{fail, signals_api::err};
use crate::io::rpc::{quantisation_steps, RpcData, RpcOptions};
use crate::io::{
    read_path_with_progress, write_path, Format, ReadOptions, WavSample, WriteOptions,
};
use crate::signal::Signals;
use rhai::{Dynamic, ImmutableString, Map};
use std::rc::Rc;

fn read(s: &Session, path: &str, opts: Opts) -> RhaiResultOf<Signals> {
    let ro = ReadOptions {
        fs: opts.positive("fs")?,
        full_scale: opts.positive("full_scale")?,
        variable: opts.string("variable", &[])?,
        group: opts.name_or_number("group")?,
        channels: opts.strings("channels")?,
    };
    let real = match s.resolve_read(path) {
        Ok(p) => p,
        Err(m) => return fail(format!("io::read: {m}")),
    };
    // a progress bar for long files: one step per 8 MiB read, in MiB
    let what = format!("io::read {path} (MiB)");
    let (sig, digest) = err(
        "io::read",
        read_path_with_progress(&real, &ro, &mut |done, total| {
            if total > 16 << 20 {
                s.progress(&what, (done >> 20) as usize, (total >> 20).max(1) as usize);
            }
        }),
    )?;
    s.record_read(path, &real, &digest);
    Ok(sig)
}

/// `io::write` of an object that is not signals (a spectrum, an FRF): `p` resolved for
/// writing, written by `put`, recorded in run.json; the full path.
fn write_object(
    s: &Session,
    p: &str,
    put: impl FnOnce(&std::path::Path) -> Result<crate::io::FileDigest, crate::io::IoError>,
) -> RhaiResultOf<ImmutableString> {
    let real = match s.resolve_write(p) {
        Ok(r) => r,
        Err(m) => return fail(format!("io::write: {m}")),
    };
    let digest = err("io::write", put(&real))?;
    s.record_write(p, &real, &digest);
    Ok(real.display().to_string().into())
}

/// The bytes of a small file the script reads whole (`what`: "JSON file", …), its size
/// checked against the memory budget first, recorded in run.json as a read.
fn read_small(s: &Session, f: &str, p: &str, what: &str, hint: &str) -> RhaiResultOf<Vec<u8>> {
    let real = match s.resolve_read(p) {
        Ok(r) => r,
        Err(m) => return fail(format!("{f}: {m}")),
    };
    let size = std::fs::metadata(&real).map(|m| m.len()).unwrap_or(0);
    if let Err(m) = crate::budget::check(
        &format!("reading this {what}"),
        u128::from(size).saturating_mul(8),
        &format!("{hint}; is this the right file?"),
    ) {
        return fail(format!("{f}: `{p}`: {m}"));
    }
    let bytes = match std::fs::read(&real) {
        Ok(b) => b,
        Err(e) => {
            return fail(format!(
                "{f}: `{p}`: cannot read: {}",
                crate::io::os_message(&e)
            ))
        }
    };
    s.record_read(p, &real, &crate::io::digest_of(&bytes));
    Ok(bytes)
}

/// Which options of `io::write` apply to which format.
fn applies(key: &str) -> Format {
    match key {
        "time" => Format::Csv,
        "bits" | "format" | "full_scale" => Format::Wav,
        "binary" => Format::Uff,
        _ => Format::Rpc,
    }
}

fn write(s: &Session, sig: &Signals, path: &str, opts: Opts) -> RhaiResultOf<ImmutableString> {
    let real = match s.resolve_write(path) {
        Ok(p) => p,
        Err(m) => return fail(format!("io::write: {m}")),
    };
    let format = err("io::write", Format::from_path(&real))?;
    for key in WRITE_KEYS {
        if opts.get(key).is_some() && applies(key) != format {
            return fail(format!(
                "io::write: option `{key}` applies to {} files, not to {} files like `{path}`",
                applies(key).name(),
                format.name()
            ));
        }
    }
    let wav_format = opts.string("format", &["float", "int"])?;
    let bits = opts.int_in("bits", 8, 32)?;
    let sample = match (wav_format.as_deref(), bits) {
        (Some("float"), Some(b)) if b != 32 => {
            return fail(format!(
                "io::write: float WAV samples are 32-bit; drop `bits: {b}` or use format \"int\""
            ))
        }
        (Some("float"), _) | (None, None) => WavSample::Float32,
        (_, Some(b)) => WavSample::Int(b as u16),
        (Some(_), None) => WavSample::Int(16),
    };
    let defaults = RpcOptions::default();
    let rpc = RpcOptions {
        data: match opts.string("data_type", &["int", "float"])?.as_deref() {
            Some("float") => RpcData::FloatingPoint,
            _ => RpcData::ShortInteger,
        },
        time_type: opts
            .string("time_type", &[])?
            .map(|t| t.to_ascii_uppercase()),
        pts_per_frame: opts
            .int_in("pts_per_frame", 1, 1 << 20)?
            .map_or(defaults.pts_per_frame, |v| v as usize),
        pts_per_group: opts
            .int_in("pts_per_group", 1, 1 << 24)?
            .map_or(defaults.pts_per_group, |v| v as usize),
        int_full_scale: opts
            .int_in("int_full_scale", 1, 32767)?
            .unwrap_or(defaults.int_full_scale),
        date: None,
    };
    let wo = WriteOptions {
        wav_sample: sample,
        full_scale: opts.positive("full_scale")?,
        time_column: opts.bool("time")?.unwrap_or(true),
        rpc,
        uff_binary: opts.bool("binary")?.unwrap_or(false),
    };
    let digest = err("io::write", write_path(sig, &real, &wo))?;
    s.record_write(path, &real, &digest);
    Ok(real.display().to_string().into())
}

const READ_KEYS: &[&str] = &["channels", "fs", "full_scale", "group", "variable"];
const WRITE_KEYS: &[&str] = &[
    "bits",
    "format",
    "full_scale",
    "time",
    "data_type",
    "time_type",
    "pts_per_frame",
    "pts_per_group",
    "int_full_scale",
    "binary",
];

pub fn register(api: &mut Api, session: &Rc<Session>) {
    api.doc(
        "function",
        "io::read(path: string [, options: #{fs, full_scale, variable, group, channels}]) -> Signals",
        "Reads a CSV, WAV, RPC III (.rsp .drv .tim .rpc), MATLAB (.mat, level 5: v5, v6 and v7, \
         compressed or not; not v7.3), UFF dataset 58 (.uff .unv, ASCII or binary 58b: every \
         time response a channel, named by its first ID line, with its ordinate unit), NI TDMS \
         (.tdms: a group's numeric channels with their unit_string, NI linear and polynomial \
         scales applied) or ASAM MDF4 (.mf4 .mdf: a channel group's numeric channels, \
         conversions applied, sorted or unsorted, compressed or not) file (format by \
         extension). A relative path is looked up in the \
         campaign's folder, or in the run folder if this run wrote it; files outside the campaign \
         folder and --allow folders are refused. Options: `fs` (Hz) for a CSV with no time column \
         or `# fs:` line, a MAT-file or TDMS group that carries none; `full_scale`, the \
         engineering value of WAV integer full scale (default 1); `variable`, the MAT-file \
         variable (needed when the file holds several): a numeric matrix, columns as channels \
         (named after the variable), or a struct with `data` and `fs`, `names`, `units` or a \
         `time` vector; fs also from a scalar `fs` or a vector `t` / `time` in the file \
         (checked uniform); `group`, the TDMS group or MDF4 channel group by name or number \
         from 0 (needed when several hold data; the error lists them) — fs from the channels' \
         wf_increment or a time channel (TDMS), the time master channel (MDF4); `channels`, \
         the names to read, in that order (any format). The file's properties (TDMS) or start \
         time and comments (MDF4) go into the header, with the channels skipped as not \
         numbers. The file's SHA-256 goes into run.json.",
        r#"io::write(signals(8, [[1, 2, 3], [4, 5, 6]], ["x", "y"]), "a.csv");
let s = io::read("a.csv");
assert(s.names == ["x", "y"] && s.fs == 8.0);
assert(io::read("a.csv", #{channels: ["y"]}).names == ["y"]);
io::write(s, "a.mat");
let m = io::read("a.mat", #{variable: "signals"});
assert(m.names == ["x", "y"] && m.fs == 8.0 && (m - s).max_abs()[0] == 0.0);
io::write(s, "a.uff");
assert(io::read("a.uff").names == ["x", "y"]);"#,
    );
    let s = session.clone();
    api.module_fn("io", "read", move |p: &str| {
        read(&s, p, Opts::empty("io::read"))
    });
    let s = session.clone();
    api.module_fn("io", "read", move |p: &str, o: Map| {
        read(&s, p, Opts::new("io::read", o, READ_KEYS)?)
    });
    api.doc(
        "function",
        "io::write(sig: Signals, path: string [, options: #{format, bits, full_scale, time, data_type, time_type, pts_per_frame, pts_per_group, int_full_scale, binary}]) -> string",
        "Writes `sig` as CSV, WAV, RPC III, MATLAB (.mat: a struct `signals` with fields data, \
         fs, names and units, what io::read and MATLAB's load read back) or UFF 58 (.uff .unv: \
         one ASCII time response per channel, 12 significant digits) (format by extension) \
         into the run folder (relative \
         paths) or an --allow folder, atomically, never over an existing file; returns the full \
         path. WAV options: `format` \"float\" (32-bit, default) or \"int\", `bits` 8/16/24/32, \
         `full_scale` (engineering value of integer full scale, default 1; values beyond it are \
         refused). CSV: `time: false` leaves out the time column. RPC III: `data_type` \"int\" \
         (int16 with a per-channel scale, default; see io::quantisation) or \"float\", \
         `time_type` (default DRIVE for .drv, RESPONSE otherwise), `pts_per_frame` (1024), \
         `pts_per_group` (2048), `int_full_scale` (32752). UFF: `binary: true` writes 58b \
         (little-endian doubles, the samples bit for bit) instead of ASCII. An option of \
         another format is an error.",
        r#"let s = signals(1000, [[0.1, -0.2, 0.3]]);
io::write(s, "drive.wav", #{format: "int", bits: 16, full_scale: 1});
io::write(s, "drive.csv");
io::write(s, "drive.drv", #{data_type: "float"});
assert(io::read("drive.wav").len == 3 && io::read("drive.drv").meta["TIME_TYPE"] == "DRIVE");
io::write(s, "drive.uff", #{binary: true});
assert((io::read("drive.uff") - s).max_abs()[0] == 0.0);"#,
    );
    let s = session.clone();
    api.module_fn("io", "write", move |sig: Signals, p: &str| {
        write(&s, &sig, p, Opts::empty("io::write"))
    });
    let s = session.clone();
    api.module_fn("io", "write", move |sig: Signals, p: &str, o: Map| {
        write(&s, &sig, p, Opts::new("io::write", o, WRITE_KEYS)?)
    });
    api.doc(
        "function",
        "io::read_spectrum(path: string) -> Spectrum",
        "Reads the auto spectra or PSDs of a UFF 58 file (.uff .unv, ASCII or binary: function \
         type 9 PSD or 2 auto spectrum, one dataset per channel, as Testlab or another analyser \
         exports them) as one spectrum: a channel each, named by ID line 1 (or \
         `node:direction`) with its ordinate unit (e.g. `g^2/Hz`), all at the same even lines. \
         A spectrum to compare a rig's response with, to plot, or to take band RMS values of. \
         The file's SHA-256 goes into run.json.",
        r#"let u = excite::random(#{channels: 2, fs: 100, duration: 60, seed: 4});
io::write(u.psd(#{nfft: 256}), "psd.uff");
let p = io::read_spectrum("psd.uff");
assert(p.names == ["ch1", "ch2"] && p.lines == 129 && p.df == 100.0 / 256);
assert((p.band_rms(0, 50)[0] - u.psd(#{nfft: 256}).band_rms(0, 50)[0]).abs() < 1e-9);"#,
    );
    let s = session.clone();
    api.module_fn(
        "io",
        "read_spectrum",
        move |p: &str| -> RhaiResultOf<super::dsp_api::SpectrumHandle> {
            let real = match s.resolve_read(p) {
                Ok(r) => r,
                Err(m) => return fail(format!("io::read_spectrum: {m}")),
            };
            let (spec, digest) = err("io::read_spectrum", crate::io::read_spectrum_path(&real))?;
            s.record_read(p, &real, &digest);
            Ok(super::dsp_api::SpectrumHandle(std::sync::Arc::new(spec)))
        },
    );
    api.doc(
        "function",
        "io::write(spec: Spectrum, path: string) -> string",
        "Writes a spectrum (sig.psd()) as CSV or UFF 58 into the run folder, atomically, never \
         over an existing file: CSV, a `frequency` column in Hz and one density column per \
         channel, the units row with the density units (e.g. `µε²/Hz`), values in shortest \
         round-trip form; UFF (.uff .unv), one PSD dataset (function type 9) per channel in \
         E20.12 with its unit, what modal software and io::read_spectrum open. Returns the full \
         path.",
        r#"let s = excite::random(#{channels: 2, fs: 100, duration: 20, seed: 3});
io::write(s.psd(#{nfft: 256}), "psd.csv");
let back = io::read("psd.csv", #{fs: 1});
assert(back.names == ["frequency", "ch1", "ch2"] && back.len == 129);"#,
    );
    let s = session.clone();
    api.module_fn(
        "io",
        "write",
        move |spec: super::dsp_api::SpectrumHandle, p: &str| -> RhaiResultOf<ImmutableString> {
            write_object(&s, p, |real| crate::io::write_spectrum_path(&spec.0, real))
        },
    );
    api.doc(
        "function",
        "io::write(frf: Frf, path: string [, #{binary}]) -> string",
        "Writes an FRF matrix (inv.frf() of invert::frf) as UFF 58 (.uff or .unv) into the run \
         folder, atomically, never over an existing file: one dataset per response and drive, \
         function type 4, response node = response number, reference node = drive number, \
         complex double values at the FRF's lines from 0 Hz (E20.12 text, or with `binary: \
         true` binary 58b, little-endian doubles bit for bit), ID line 1 `H <response>/<drive>` \
         — what modal software (ME'scope, Testlab) and invert::frf(path) open. Only UFF holds an \
         FRF; returns the full path.",
        r#"let u = excite::random(#{channels: 2, fs: 100, duration: 40, seed: 3});
let f = invert::frf(u, u * 2.0, #{nfft: 256}).frf();
io::write(f, "h.uff");
let e = "";
try { io::read("h.uff"); } catch (err) { e = `${err}`; }
assert(e.contains("function type 4") && e.contains("H ch2/ch1"));
io::write(f, "hb.uff", #{binary: true});
let b = invert::frf("hb.uff").frf();
assert(b.outputs == f.outputs && (b.magnitude().at(10.0)[0] - f.magnitude().at(10.0)[0]).abs() == 0.0);"#,
    );
    let s = session.clone();
    api.module_fn(
        "io",
        "write",
        move |frf: super::fdomain_api::FrfHandle, p: &str| -> RhaiResultOf<ImmutableString> {
            write_object(&s, p, |real| {
                crate::io::write_frf_path(&frf.0.frf, real, false)
            })
        },
    );
    let s = session.clone();
    api.module_fn(
        "io",
        "write",
        move |frf: super::fdomain_api::FrfHandle,
              p: &str,
              o: Map|
              -> RhaiResultOf<ImmutableString> {
            let o = Opts::new("io::write", o, &["binary"])?;
            let binary = o.bool("binary")?.unwrap_or(false);
            write_object(&s, p, |real| {
                crate::io::write_frf_path(&frf.0.frf, real, binary)
            })
        },
    );
    api.doc(
        "function",
        "io::write_text(text: string, path: string) -> string",
        "Writes `text` (a manifest, a summary; e.g. `map.to_json()`) into the run folder \
         (relative paths) or an --allow folder, atomically, never over an existing file; \
         returns the full path, and run.json records the file's SHA-256.",
        r#"let p = io::write_text(#{events: ["pave", "pothole"]}.to_json(), "manifest.json");
assert(p.ends_with("manifest.json") && io::sha256("manifest.json").len() == 64);"#,
    );
    let s = session.clone();
    api.module_fn(
        "io",
        "write_text",
        move |text: &str, p: &str| -> RhaiResultOf<ImmutableString> {
            let real = match s.resolve_write(p) {
                Ok(r) => r,
                Err(m) => return fail(format!("io::write_text: {m}")),
            };
            let digest = err("io::write_text", crate::io::write_text(text, &real))?;
            s.record_write(p, &real, &digest);
            Ok(real.display().to_string().into())
        },
    );
    api.doc(
        "function",
        "io::write_json(value: map | array, path: string) -> string",
        "Writes `value` as JSON, indented two spaces a level with map keys in order (a manifest \
         that diffs well in version control), into the run folder or an --allow folder, \
         atomically, never over an existing file; returns the full path, and run.json records \
         the file's SHA-256.",
        r#"io::write_json(#{events: ["pave", "pothole"], blocks: 10}, "plan.json");
assert(io::read_json("plan.json").blocks == 10);"#,
    );
    let s = session.clone();
    let write_json = move |v: Dynamic, p: &str| -> RhaiResultOf<ImmutableString> {
        const F: &str = "io::write_json";
        let value: serde_json::Value = match rhai::serde::from_dynamic(&v) {
            Ok(x) => x,
            Err(e) => return fail(format!("{F}: the value cannot be JSON: {e}")),
        };
        let text = match serde_json::to_string_pretty(&value) {
            Ok(t) => t + "\n",
            Err(e) => return fail(format!("{F}: the value cannot be JSON: {e}")),
        };
        let real = match s.resolve_write(p) {
            Ok(r) => r,
            Err(m) => return fail(format!("{F}: {m}")),
        };
        let digest = err(F, crate::io::write_text(&text, &real))?;
        s.record_write(p, &real, &digest);
        Ok(real.display().to_string().into())
    };
    let wj = write_json.clone();
    api.module_fn("io", "write_json", move |v: Map, p: &str| {
        wj(Dynamic::from_map(v), p)
    });
    api.module_fn("io", "write_json", move |v: rhai::Array, p: &str| {
        write_json(Dynamic::from_array(v), p)
    });
    api.doc(
        "function",
        "io::read_json(path: string) -> map | array",
        "Reads a JSON file (a schedule's manifest, a run.json) into maps, arrays, strings, numbers \
         and booleans; a file that is not JSON is an error naming the line and column. Recorded \
         in run.json as a read.",
        r#"io::write_text(#{name: "pave", repeats: 8, eta: [0.5, 1.25]}.to_json(), "m.json");
let m = io::read_json("m.json");
assert(m.name == "pave" && m.repeats == 8 && m.eta[1] == 1.25);"#,
    );
    let s = session.clone();
    api.module_fn("io", "read_json", move |p: &str| -> RhaiResultOf<Dynamic> {
        const F: &str = "io::read_json";
        let bytes = read_small(&s, F, p, "JSON file", "a manifest is small")?;
        let value: serde_json::Value = match serde_json::from_slice(&bytes) {
            Ok(v) => v,
            Err(e) => {
                return fail(format!(
                    "{F}: `{p}` is not JSON: {e} (line {}, column {})",
                    e.line(),
                    e.column()
                ))
            }
        };
        rhai::serde::to_dynamic(value)
    });
    api.doc(
        "function",
        "io::read_text(path: string) -> string",
        "Reads a text file (UTF-8) whole — a report, a log, a note — to check or quote it; a file \
         that is not UTF-8 is an error naming the byte offset. Recorded in run.json as a read.",
        r#"io::write_text("Pave: η ≤ 1.2 %\n", "pave.md");
let md = io::read_text("pave.md");
assert(md.starts_with("Pave") && md.contains("η ≤ 1.2 %"));"#,
    );
    let s = session.clone();
    api.module_fn("io", "read_text", move |p: &str| -> RhaiResultOf<String> {
        const F: &str = "io::read_text";
        let bytes = read_small(&s, F, p, "text file", "a report or a log is small")?;
        match String::from_utf8(bytes) {
            Ok(t) => Ok(t),
            Err(e) => fail(format!(
                "{F}: `{p}` is not UTF-8 text (byte offset {}); is it a signal file? io::read \
                 reads those",
                e.utf8_error().valid_up_to()
            )),
        }
    });
    api.doc(
        "function",
        "io::sha256(path: string) -> string",
        "The SHA-256 (lower-case hex) of a file this run wrote or may read — a drive's hash for a \
         schedule's manifest. Recorded in run.json as a read.",
        r#"io::write(zeros(10, 1, 5), "z.csv");
let h = io::sha256("z.csv");
assert(h.len() == 64 && h == io::sha256("z.csv"));"#,
    );
    let s = session.clone();
    api.module_fn(
        "io",
        "sha256",
        move |p: &str| -> RhaiResultOf<ImmutableString> {
            let real = match s.resolve_read(p) {
                Ok(r) => r,
                Err(m) => return fail(format!("io::sha256: {m}")),
            };
            let digest = err("io::sha256", crate::io::file_digest(&real))?;
            s.record_read(p, &real, &digest);
            Ok(digest.sha256.into())
        },
    );
    api.doc(
        "function",
        "shard_of(name: string, shards: int) -> int",
        "The shard, 1 … `shards`, that a named piece of work belongs to (FNV-1a of the name): \
         stable across runs, machines and list order, so `schedule::run(.., #{shard: [k, n]})` \
         and `reverso test --shard k/n` split work disjointly and the same name always lands in \
         the same shard.",
        r#"let k = shard_of("pothole", 4);
assert(k >= 1 && k <= 4 && k == shard_of("pothole", 4) && shard_of("pothole", 1) == 1);"#,
    )
    .global("shard_of", |name: &str, shards: i64| -> RhaiResultOf<i64> {
        if shards < 1 {
            return fail(format!(
                "shard_of: {shards} shards; give at least 1 (the number of machines or jobs)"
            ));
        }
        Ok(crate::io::shard_of(name, shards as u64) as i64)
    });
    api.doc(
        "function",
        "io::claim_folder(preferred: string, stem: string) -> string",
        "A sub-folder of the run folder for one iteration's or campaign's files that nothing \
         else in this run has taken: `preferred` (\"\" is the run folder itself) when it is \
         free, else `<stem>_2`, `<stem>_3`, … (`<preferred>_2` when `preferred` is not \"\"). A \
         folder that exists already is not free. Claim before the first play, so that no output \
         can collide after one.",
        r#"assert(io::claim_folder("", "campaign") == "");
assert(io::claim_folder("", "campaign") == "campaign_2");
assert(io::claim_folder("road", "x") == "road" && io::claim_folder("road", "x") == "road_2");"#,
    );
    let s = session.clone();
    api.module_fn(
        "io",
        "claim_folder",
        move |preferred: &str, stem: &str| -> RhaiResultOf<String> {
            match s.claim_folder(preferred, stem) {
                Ok(f) => Ok(f),
                Err(m) => crate::script::fail(format!("io::claim_folder: {m}")),
            }
        },
    );
    api.doc(
        "function",
        "io::quantisation(sig: Signals [, #{int_full_scale}]) -> [float]",
        "The int16 quantisation step per channel that an RPC III write with `data_type: \"int\"` \
         uses (max |x| / INT_FULL_SCALE; written as SCALE.CHAN_n): a round trip is within half a \
         step of the original.",
        r#"let s = signals(100, [[0.5, -3.2752, 1.0]]);
assert(io::quantisation(s)[0] == 0.0001);"#,
    )
    .module_fn("io", "quantisation", |sig: Signals| {
        crate::script::signals_api::floats(quantisation_steps(
            &sig,
            crate::io::rpc::DEFAULT_INT_FULL_SCALE,
        ))
    })
    .module_fn(
        "io",
        "quantisation",
        |sig: Signals, o: Map| -> RhaiResultOf<rhai::Array> {
            let o = Opts::new("io::quantisation", o, &["int_full_scale"])?;
            let fsc = o
                .int_in("int_full_scale", 1, 32767)?
                .unwrap_or(crate::io::rpc::DEFAULT_INT_FULL_SCALE);
            Ok(crate::script::signals_api::floats(quantisation_steps(
                &sig, fsc,
            )))
        },
    );
}

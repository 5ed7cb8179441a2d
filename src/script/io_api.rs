//! Script API of file I/O: `io::read` and `io::write`, confined by the session's sandbox and
//! recorded (path and SHA-256) for run provenance.

use super::api::Api;
use super::options::Opts;
use super::session::Session;
use super::RhaiResultOf;
use super::{fail, signals_api::err};
use crate::io::{read_path, write_path, ReadOptions, WavSample, WriteOptions};
use crate::signal::Signals;
use rhai::{ImmutableString, Map};
use std::rc::Rc;

fn read(s: &Session, path: &str, opts: Opts) -> RhaiResultOf<Signals> {
    let ro = ReadOptions {
        fs: opts.positive("fs")?,
        full_scale: opts.positive("full_scale")?,
    };
    let real = match s.resolve_read(path) {
        Ok(p) => p,
        Err(m) => return fail(format!("io::read: {m}")),
    };
    let (sig, digest) = err("io::read", read_path(&real, &ro))?;
    s.record_read(path, &real, &digest);
    Ok(sig)
}

fn write(s: &Session, sig: &Signals, path: &str, opts: Opts) -> RhaiResultOf<ImmutableString> {
    let format = opts.string("format", &["float", "int"])?;
    let bits = opts.int_in("bits", 8, 32)?;
    let sample = match (format.as_deref(), bits) {
        (Some("float"), Some(b)) if b != 32 => {
            return fail(format!(
                "io::write: float WAV samples are 32-bit; drop `bits: {b}` or use format \"int\""
            ))
        }
        (Some("float"), _) | (None, None) => WavSample::Float32,
        (_, Some(b)) => WavSample::Int(b as u16),
        (Some(_), None) => WavSample::Int(16),
    };
    let wo = WriteOptions {
        wav_sample: sample,
        full_scale: opts.positive("full_scale")?,
        time_column: opts.bool("time")?.unwrap_or(true),
    };
    let real = match s.resolve_write(path) {
        Ok(p) => p,
        Err(m) => return fail(format!("io::write: {m}")),
    };
    let digest = err("io::write", write_path(sig, &real, &wo))?;
    s.record_write(path, &real, &digest);
    Ok(real.display().to_string().into())
}

const READ_KEYS: &[&str] = &["fs", "full_scale"];
const WRITE_KEYS: &[&str] = &["bits", "format", "full_scale", "time"];

pub fn register(api: &mut Api, session: &Rc<Session>) {
    api.doc(
        "function",
        "io::read(path: string [, options: #{fs, full_scale}]) -> Signals",
        "Reads a CSV or WAV file (format by extension). A relative path is looked up in the \
         campaign's folder, or in the run folder if this run wrote it; files outside the campaign \
         folder and --allow folders are refused. Options: `fs` (Hz) for a CSV with no time column \
         or `# fs:` line; `full_scale`, the engineering value of WAV integer full scale (default 1). \
         The file's SHA-256 goes into run.json.",
        r#"io::write(signals(8, [[1, 2, 3]], ["x"]), "a.csv");
let s = io::read("a.csv");
assert(s.names == ["x"] && s.fs == 8.0);"#,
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
        "io::write(sig: Signals, path: string [, options: #{format, bits, full_scale, time}]) -> string",
        "Writes `sig` as CSV or WAV (format by extension) into the run folder (relative paths) or \
         an --allow folder, atomically, never over an existing file; returns the full path. WAV \
         options: `format` \"float\" (32-bit, default) or \"int\", `bits` 8/16/24/32, `full_scale` \
         (engineering value of integer full scale, default 1; values beyond it are refused). CSV: \
         `time: false` leaves out the time column.",
        r#"let s = signals(1000, [[0.1, -0.2, 0.3]]);
io::write(s, "drive.wav", #{format: "int", bits: 16, full_scale: 1});
io::write(s, "drive.csv");
assert(io::read("drive.wav").len == 3);"#,
    );
    let s = session.clone();
    api.module_fn("io", "write", move |sig: Signals, p: &str| {
        write(&s, &sig, p, Opts::empty("io::write"))
    });
    let s = session.clone();
    api.module_fn("io", "write", move |sig: Signals, p: &str, o: Map| {
        write(&s, &sig, p, Opts::new("io::write", o, WRITE_KEYS)?)
    });
}

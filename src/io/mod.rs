//! File input and output of `Signals`: format dispatch by extension, the typed `IoError` that names
//! format, file and place, SHA-256 digests taken while reading (for run provenance) and atomic,
//! never-overwriting writes (temporary file, then a no-clobber link or rename).
//!
//! Formats: CSV (`csv`), WAV (`wav`), MTS RPC III (`rpc`: `.rsp`, `.drv`, `.tim`, `.rpc`),
//! MATLAB level-5 MAT-files (`mat`: `.mat`), Universal File Format dataset 58 (`uff`: `.uff`,
//! `.unv`), NI TDMS (`tdms`: `.tdms`, read only) and ASAM MDF4 (`mdf`: `.mf4`, `.mdf`, read
//! only). Each format lives in its own submodule; `binary` holds the bounds-checked cursor the
//! binary readers share.

mod binary;
pub mod csv;
pub mod mat;
pub mod mdf;
pub mod rpc;
pub mod tdms;
pub mod uff;
pub mod wav;

use crate::signal::{SignalError, Signals};
use sha2::{Digest as _, Sha256};
use std::fmt;
use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};
use tempfile::{NamedTempFile, TempPath};

/// A file format Reverso reads and writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    /// Comma-separated text with a header row of channel names.
    Csv,
    /// RIFF/WAVE audio container, integer or float samples.
    Wav,
    /// MTS RPC III time history.
    Rpc,
    /// MATLAB MAT-file, level 5 (v5 / v6 / v7).
    Mat,
    /// Universal File Format, dataset 58 (ASCII or binary 58b).
    Uff,
    /// NI TDMS (read only).
    Tdms,
    /// ASAM MDF version 4 (read only).
    Mdf,
}

impl Format {
    /// The format's short name, used in messages.
    pub fn name(self) -> &'static str {
        match self {
            Format::Csv => "CSV",
            Format::Wav => "WAV",
            Format::Rpc => "RPC III",
            Format::Mat => "MATLAB",
            Format::Uff => "UFF 58",
            Format::Tdms => "TDMS",
            Format::Mdf => "MDF4",
        }
    }

    /// Chooses the format from a path's extension (case-insensitive).
    pub fn from_path(path: &Path) -> Result<Format, IoError> {
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .map(|e| e.to_ascii_lowercase());
        match ext.as_deref() {
            Some("csv") | Some("txt") => Ok(Format::Csv),
            Some("wav") | Some("wave") => Ok(Format::Wav),
            Some("rsp") | Some("drv") | Some("tim") | Some("rpc") => Ok(Format::Rpc),
            Some("mat") => Ok(Format::Mat),
            Some("uff") | Some("unv") => Ok(Format::Uff),
            Some("tdms") => Ok(Format::Tdms),
            Some("mf4") | Some("mdf") => Ok(Format::Mdf),
            _ => Err(IoError::new(
                None,
                path,
                format!(
                    "unknown file extension {}; supported: .csv, .wav, .rsp, .drv, .tim, .rpc, \
                     .mat, .uff, .unv, .tdms, .mf4, .mdf",
                    ext.map_or("(none)".to_string(), |e| format!("`.{e}`"))
                ),
            )),
        }
    }
}

/// An I/O failure: which format, which file, what went wrong and where in it.
#[derive(Debug, Clone, PartialEq)]
pub struct IoError {
    /// The format being read or written, when known.
    pub format: Option<Format>,
    /// The file.
    pub path: PathBuf,
    /// What was wrong and where (line, byte offset, channel, sample).
    pub message: String,
}

impl IoError {
    /// Creates an error for `path`.
    pub fn new(format: Option<Format>, path: &Path, message: impl Into<String>) -> IoError {
        IoError {
            format,
            path: path.to_path_buf(),
            message: message.into(),
        }
    }
}

impl fmt::Display for IoError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.format {
            Some(fmt_) => write!(
                f,
                "{} file `{}`: {}",
                fmt_.name(),
                self.path.display(),
                self.message
            ),
            None => write!(f, "file `{}`: {}", self.path.display(), self.message),
        }
    }
}

impl std::error::Error for IoError {}

/// Describes an operating-system error for a message ("no such file", "permission denied").
pub fn os_message(e: &std::io::Error) -> String {
    match e.kind() {
        std::io::ErrorKind::NotFound => "no such file or folder".to_string(),
        std::io::ErrorKind::PermissionDenied => "permission denied".to_string(),
        std::io::ErrorKind::UnexpectedEof => "the file ends early (truncated?)".to_string(),
        _ => e.to_string(),
    }
}

/// SHA-256 and size of a file's bytes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FileDigest {
    /// Lower-case hex SHA-256.
    pub sha256: String,
    /// Size in bytes.
    pub bytes: u64,
}

/// Lower-case hex of bytes.
pub fn hex(bytes: &[u8]) -> String {
    use fmt::Write as _;
    let mut s = String::with_capacity(bytes.len() * 2);
    for b in bytes {
        let _ = write!(s, "{b:02x}");
    }
    s
}

/// SHA-256 of a byte string, as lower-case hex.
pub fn sha256_hex(bytes: &[u8]) -> String {
    hex(&Sha256::digest(bytes))
}

/// The message for a target that exists already.
pub const EXISTS: &str = "already exists; recorded data is never overwritten — choose a new name";

/// Options for reading.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ReadOptions {
    /// Sampling frequency in Hz for CSV files that carry neither a time column nor an `# fs:` line;
    /// when given it takes precedence over both.
    pub fs: Option<f64>,
    /// WAV integer data: the engineering value of integer full scale (default 1).
    pub full_scale: Option<f64>,
    /// MAT-file: the variable that holds the signals (needed when the file holds several).
    pub variable: Option<String>,
    /// TDMS: the group; MDF4: the channel group (its acquisition name or its number from 0) —
    /// needed when the file holds several with data.
    pub group: Option<String>,
    /// The channels to read, in this order (all when None); names the file does not hold are
    /// refused with those it does.
    pub channels: Option<Vec<String>>,
}

/// How WAV samples are stored.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WavSample {
    /// IEEE 32-bit float (engineering values stored as they are, rounded to f32).
    Float32,
    /// Signed integer PCM of 16, 24 or 32 bits (8-bit is unsigned PCM).
    Int(u16),
}

/// Options for writing.
#[derive(Debug, Clone, PartialEq)]
pub struct WriteOptions {
    /// WAV sample type (default 32-bit float).
    pub wav_sample: WavSample,
    /// WAV integer data: the engineering value mapped to integer full scale. Default: 1, so that
    /// integer data carries values in [−1, 1).
    pub full_scale: Option<f64>,
    /// CSV: write a leading `time` column (default true).
    pub time_column: bool,
    /// RPC III layout and encoding.
    pub rpc: rpc::RpcOptions,
    /// UFF 58: binary 58b (IEEE doubles, little endian: the samples bit for bit) instead of
    /// ASCII (12 significant digits).
    pub uff_binary: bool,
}

impl Default for WriteOptions {
    fn default() -> Self {
        WriteOptions {
            wav_sample: WavSample::Float32,
            full_scale: None,
            time_column: true,
            rpc: rpc::RpcOptions::default(),
            uff_binary: false,
        }
    }
}

/// Reads a file, choosing the format by extension; returns the signals and the digest of the file.
/// The file is read once; its SHA-256 is computed on a second thread while the samples are decoded.
pub fn read_path(path: &Path, opts: &ReadOptions) -> Result<(Signals, FileDigest), IoError> {
    read_path_with_progress(path, opts, &mut |_, _| {})
}

/// `read_path`, telling `progress(bytes read, file size)` every 8 MiB while the file is read.
pub fn read_path_with_progress(
    path: &Path,
    opts: &ReadOptions,
    progress: &mut dyn FnMut(u64, u64),
) -> Result<(Signals, FileDigest), IoError> {
    let format = Format::from_path(path)?;
    let cannot = |e: std::io::Error| {
        IoError::new(
            Some(format),
            path,
            format!("cannot read: {}", os_message(&e)),
        )
    };
    // a FIFO, device or socket would block the read or never end: only regular files are data
    let meta = std::fs::metadata(path).map_err(cannot)?;
    if !meta.is_file() {
        return Err(IoError::new(
            Some(format),
            path,
            format!(
                "is not a regular file but {}; copy the data into a file and read that",
                file_kind(&meta)
            ),
        ));
    }
    let mut file = std::fs::File::open(path).map_err(cannot)?;
    let size = file.metadata().map_err(cannot)?.len();
    // the file, and the samples it can hold as f64 (a CSV value takes about 8 bytes of text or
    // more in practice, an RPC or WAV sample 2 bytes, an 8-bit WAV sample 1) — checked before
    // anything is allocated, so that a file larger than memory is an error, not an abort
    let per_byte: u128 = match format {
        Format::Csv => 1,
        Format::Rpc => 4,
        // the whole file and its doubles; the readers check their own allocations before they
        // make them (an int8 sample becomes 8 bytes, a deflated block inflates), so that a
        // lab-size file of doubles needs twice its size, not nine times
        Format::Mat | Format::Tdms | Format::Mdf => 2,
        // the whole file, then its samples (a binary single takes 4 bytes)
        Format::Uff => 3,
        Format::Wav => {
            8u128.div_ceil(u128::from(wav_bytes_per_sample(&mut file).unwrap_or(2)).max(1))
        }
    };
    // a CSV's lines counted first (a quick pass), so that its record is allocated once, at
    // its final size
    let extent = if format == Format::Csv {
        use std::io::Seek;
        let e = csv::extent(&mut file).map_err(cannot)?;
        file.rewind().map_err(cannot)?;
        Some(e)
    } else {
        None
    };
    // every format streams: decoded as it is read, hashed on the way, never held whole
    crate::budget::check(
        "reading this file",
        u128::from(size).saturating_mul(per_byte),
        &format!(
            "it holds {}, whose samples take up to {} in memory; read a shorter file (cut it \
             with the tool that wrote it) or raise --max-memory",
            crate::budget::human_bytes(u128::from(size)),
            crate::budget::human_bytes(u128::from(size) * per_byte)
        ),
    )
    .map_err(|m| IoError::new(Some(format), path, m))?;
    // the bytes are hashed on a second thread as they pass (run provenance), the parse on this one
    let (sig, rest, bytes, hash) = std::thread::scope(|s| {
        let (tx, rx) = std::sync::mpsc::sync_channel::<std::sync::Arc<Vec<u8>>>(4);
        let hasher = s.spawn(move || {
            let mut h = Sha256::new();
            for chunk in rx {
                h.update(&chunk[..]);
            }
            h.finalize()
        });
        let mut r = Hashing {
            inner: file,
            chunk: std::sync::Arc::default(),
            at: 0,
            tx,
            bytes: 0,
            size,
            told: 0,
            progress,
        };
        let sig = match format {
            Format::Wav => wav::read_stream(&mut r, size, opts),
            Format::Rpc => rpc::read_stream(&mut r, size, opts),
            Format::Mat => mat::read_stream(&mut r, size, opts),
            Format::Uff => uff::read_stream(&mut r, size, opts),
            Format::Tdms => tdms::read_stream(&mut r, size, opts),
            Format::Mdf => mdf::read_stream(&mut r, size, opts),
            Format::Csv => csv::read_sized(&mut r, opts, extent),
        };
        // whatever the parser left unread (after an error, or past the samples) still counts
        // for the digest
        let rest = std::io::copy(&mut r, &mut std::io::sink());
        let bytes = r.bytes;
        drop(r);
        (sig, rest, bytes, hasher.join())
    });
    let sig = sig
        .and_then(|s| match &opts.channels {
            Some(want) => select_channels(s, want),
            None => Ok(s),
        })
        .map_err(|m| IoError::new(Some(format), path, m))?;
    rest.map_err(cannot)?;
    check_fs(sig.fs()).map_err(|m| IoError::new(Some(format), path, m))?;
    let hash = hash.map_err(|_| {
        IoError::new(
            Some(format),
            path,
            "the thread that hashes the file for run.json stopped; read the file again",
        )
    })?;
    let digest = FileDigest {
        sha256: hex(&hash),
        bytes,
    };
    Ok((sig, digest))
}

/// The `size` bytes of a file that its reader parses whole (MAT, UFF), read from `r` (its size
/// already checked against the memory budget by `read_path`).
pub(crate) fn read_whole(r: &mut dyn std::io::Read, size: u64) -> Result<Vec<u8>, String> {
    use std::io::Read as _;
    let mut bytes = Vec::new();
    bytes
        .try_reserve_exact(size as usize)
        .map_err(|_| format!("cannot allocate {size} bytes for the file"))?;
    r.take(size)
        .read_to_end(&mut bytes)
        .map_err(|e| format!("cannot read: {}", os_message(&e)))?;
    Ok(bytes)
}

/// `sig`'s channels named `want`, in that order (the readers of grouped formats pick them while
/// decoding; for the others they are picked here).
fn select_channels(sig: Signals, want: &[String]) -> Result<Signals, String> {
    let idx = pick_channels(sig.names(), want, "the file")?;
    if idx.iter().copied().eq(0..sig.channels()) {
        return Ok(sig);
    }
    let meta = sig.meta().to_vec();
    sig.select(&idx)
        .map(|s| s.with_meta(meta))
        .map_err(|e| e.to_string())
}

/// The indices of the names `want` among `names` (of `what`, for messages), in the order
/// wanted; a name not there is refused with the nearest and the full list.
pub(crate) fn pick_channels(
    names: &[String],
    want: &[String],
    what: &str,
) -> Result<Vec<usize>, String> {
    if want.is_empty() {
        return Err("`channels` is empty; name at least one channel".into());
    }
    let mut idx = Vec::with_capacity(want.len());
    for w in want {
        match names.iter().position(|n| n == w) {
            Some(i) if idx.contains(&i) => {
                return Err(format!(
                    "`channels` names `{w}` twice; name each channel once"
                ))
            }
            Some(i) => idx.push(i),
            None => {
                return Err(format!(
                    "{what} has no channel `{w}`{}; it holds {}",
                    crate::human::did_you_mean(w, names.iter().map(String::as_str)),
                    names
                        .iter()
                        .map(|n| format!("`{n}`"))
                        .collect::<Vec<_>>()
                        .join(", ")
                ))
            }
        }
    }
    Ok(idx)
}

/// The group to read (of a TDMS or MDF4 file; `noun` says which kind): the one named `want`
/// among `names` — or, when no group has that name, numbered `want` from 0 — or, with no
/// `want`, the only one that `has_data`; `listing` (each group described) goes into the error.
pub(crate) fn choose_group(
    names: &[String],
    has_data: &[bool],
    want: Option<&str>,
    noun: &str,
    listing: &str,
) -> Result<usize, String> {
    if let Some(want) = want {
        if let Some(i) = names.iter().position(|n| n == want) {
            return Ok(i);
        }
        if let Ok(i) = want.trim().parse::<usize>() {
            if i < names.len() {
                return Ok(i);
            }
        }
        return Err(format!(
            "no {noun} `{want}`{}; the file holds {listing} (name one, or give its number from 0)",
            crate::human::did_you_mean(want, names.iter().map(String::as_str))
        ));
    }
    let with: Vec<usize> = (0..names.len()).filter(|&k| has_data[k]).collect();
    match with.as_slice() {
        [k] => Ok(*k),
        [] if names.is_empty() => Err(format!("the file holds no {noun}")),
        [] => Err(format!(
            "the file holds no {noun} with numeric data: {listing}"
        )),
        _ => Err(format!(
            "the file holds {} {noun}s with data: {listing}; choose one with #{{group: {}}} in \
             io::read (--group on the command line), by name or by number from 0",
            with.len(),
            if names[with[0]].is_empty() {
                with[0].to_string()
            } else {
                format!("\"{}\"", names[with[0]])
            }
        )),
    }
}

/// The sampling frequency of uniform time vector `t` (`what` names it): its mean step, every
/// step within 1e-6 of it.
pub(crate) fn fs_of_time(t: &[f64], what: &str) -> Result<f64, String> {
    if t.len() < 2 {
        return Err(format!("{what} has fewer than two samples; give the rate (#{{fs: ...}} in io::read, --fs on the command line)"));
    }
    let dt = (t[t.len() - 1] - t[0]) / (t.len() - 1) as f64;
    if !(dt.is_finite() && dt > 0.0) {
        return Err(format!("{what} does not increase; give the rate (#{{fs: ...}} in io::read, --fs on the command line)"));
    }
    for (k, w) in t.windows(2).enumerate() {
        let step = w[1] - w[0];
        if (step - dt).abs() > 1e-6 * dt {
            return Err(format!(
                "{what} is not uniform: the step at sample {k} is {step:e} s against the mean \
                 {dt:e} s; resample the data to a uniform rate first, or give the rate (#{{fs: ...}} in io::read, --fs on the command line)"
            ));
        }
    }
    Ok(snap_fs(1.0 / dt))
}

/// Writes `text` (a manifest, a summary) to `path` atomically, never over an existing file.
pub fn write_text(text: &str, path: &Path) -> Result<FileDigest, IoError> {
    write_atomic(path, None, |w| {
        w.write_all(text.as_bytes())?;
        Ok(())
    })
}

/// The SHA-256 and size of a file, read in chunks (never held whole).
pub fn file_digest(path: &Path) -> Result<FileDigest, IoError> {
    use std::io::Read;
    let cannot =
        |e: std::io::Error| IoError::new(None, path, format!("cannot read: {}", os_message(&e)));
    let meta = std::fs::metadata(path).map_err(cannot)?;
    if !meta.is_file() {
        return Err(IoError::new(
            None,
            path,
            format!("is not a regular file but {}", file_kind(&meta)),
        ));
    }
    let mut f = std::fs::File::open(path).map_err(cannot)?;
    let mut h = Sha256::new();
    let mut buf = vec![0u8; 1 << 20];
    let mut bytes = 0u64;
    loop {
        let n = f.read(&mut buf).map_err(cannot)?;
        if n == 0 {
            break;
        }
        h.update(&buf[..n]);
        bytes += n as u64;
    }
    Ok(FileDigest {
        sha256: hex(&h.finalize()),
        bytes,
    })
}

/// The shard (1 … `shards`) that `name` belongs to: FNV-1a (64-bit) of its UTF-8 bytes, modulo
/// `shards`, plus one — stable across runs, machines and the order of any list, so that the same
/// name always lands in the same shard.
pub fn shard_of(name: &str, shards: u64) -> u64 {
    fnv1a(name.as_bytes()) % shards.max(1) + 1
}

/// The 64-bit FNV-1a hash (a stable number from a name: its shard, the noise stream of its rig
/// copy).
pub fn fnv1a(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in bytes {
        h ^= u64::from(*b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// The bytes per sample of a WAV file, from its `fmt ` chunk when it is the first chunk (as
/// nearly every writer puts it); None when it cannot be told. The file is left at its start.
fn wav_bytes_per_sample(file: &mut std::fs::File) -> Option<u16> {
    use std::io::{Read, Seek, SeekFrom};
    let mut head = [0u8; 36];
    let ok = file.read_exact(&mut head).is_ok();
    file.seek(SeekFrom::Start(0)).ok()?;
    if !ok || &head[0..4] != b"RIFF" || &head[8..12] != b"WAVE" || &head[12..16] != b"fmt " {
        return None;
    }
    let bits = u16::from_le_bytes([head[34], head[35]]);
    (bits > 0).then(|| bits.div_ceil(8))
}

/// Bytes read from the file at a time by `Hashing`.
const HASH_CHUNK: usize = 1 << 20;

/// A reader that hands every chunk it reads to the hashing thread (`tx`) as it serves it, and
/// tells its progress every 8 MiB.
struct Hashing<'p, R> {
    inner: R,
    /// The chunk being served, from `at` on (shared with the hashing thread until it is hashed).
    chunk: std::sync::Arc<Vec<u8>>,
    at: usize,
    tx: std::sync::mpsc::SyncSender<std::sync::Arc<Vec<u8>>>,
    bytes: u64,
    size: u64,
    told: u64,
    progress: &'p mut dyn FnMut(u64, u64),
}

impl<R: std::io::Read> std::io::Read for Hashing<'_, R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        if self.at == self.chunk.len() {
            // the last chunk's buffer again once the hasher is done with it, else a new one
            let old = std::mem::take(&mut self.chunk);
            let mut v = std::sync::Arc::try_unwrap(old).unwrap_or_default();
            v.resize(HASH_CHUNK, 0);
            let n = loop {
                match self.inner.read(&mut v) {
                    Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                    r => break r?,
                }
            };
            v.truncate(n);
            self.chunk = std::sync::Arc::new(v);
            self.at = 0;
            if n > 0 {
                // the hasher ends only when this reader is dropped
                self.tx
                    .send(self.chunk.clone())
                    .map_err(|_| std::io::Error::other("the hashing thread stopped"))?;
            }
            self.bytes += n as u64;
            if self.bytes >= self.told + (8 << 20) || (n == 0 && self.bytes > self.told) {
                self.told = self.bytes;
                (self.progress)(self.bytes, self.size.max(self.bytes));
            }
        }
        let n = buf.len().min(self.chunk.len() - self.at);
        buf[..n].copy_from_slice(&self.chunk[self.at..self.at + n]);
        self.at += n;
        Ok(n)
    }
}

/// The sampling frequencies a file may give: 1 mHz to 10 MHz (a slow creep record to a fast
/// acquisition system); beyond, a header or time column has been misread.
pub const FS_RANGE: (f64, f64) = (1e-3, 1e7);

/// Refuses a sampling frequency outside `FS_RANGE`.
pub fn check_fs(fs: f64) -> Result<(), String> {
    if (FS_RANGE.0..=FS_RANGE.1).contains(&fs) {
        Ok(())
    } else {
        Err(format!(
            "the sampling frequency it gives is {} Hz, outside {} Hz … {} Hz; the time column, \
             `# fs:` line or DELTA_T is wrong (give the `fs` option for a CSV)",
            crate::human::sig3(fs),
            FS_RANGE.0,
            crate::human::sig3(FS_RANGE.1)
        ))
    }
}

/// What a path that is not a regular file is, for messages.
fn file_kind(meta: &std::fs::Metadata) -> &'static str {
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt;
        let t = meta.file_type();
        if t.is_fifo() {
            return "a FIFO (named pipe)";
        }
        if t.is_char_device() || t.is_block_device() {
            return "a device";
        }
        if t.is_socket() {
            return "a socket";
        }
    }
    if meta.is_dir() {
        "a folder"
    } else {
        "not a regular file"
    }
}

/// SHA-256 and length of bytes.
pub fn digest_of(bytes: &[u8]) -> FileDigest {
    FileDigest {
        sha256: sha256_hex(bytes),
        bytes: bytes.len() as u64,
    }
}

/// Reads a file, choosing the format by extension.
pub fn read(path: &Path) -> Result<Signals, IoError> {
    read_path(path, &ReadOptions::default()).map(|(s, _)| s)
}

/// Writes `sig` to `path` in the format of its extension, atomically and never over an existing file.
pub fn write_path(sig: &Signals, path: &Path, opts: &WriteOptions) -> Result<FileDigest, IoError> {
    let format = Format::from_path(path)?;
    // a .txt is read as CSV (labs export them), but a written file carries its format's own
    // extension, so that the next reader does not have to guess
    if path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("txt"))
    {
        return Err(IoError::new(
            Some(format),
            path,
            "a .txt is read as CSV but not written as one; give the file a .csv (or .wav, .rsp, \
             .drv) name",
        ));
    }
    if matches!(format, Format::Tdms | Format::Mdf) {
        return Err(IoError::new(
            Some(format),
            path,
            format!(
                "Reverso reads {} files but does not write them; write a .mat (MATLAB), .uff \
                 (modal software), .csv, .rsp (RPC III) or .wav file",
                format.name()
            ),
        ));
    }
    write_atomic(path, Some(format), |w| match format {
        Format::Tdms | Format::Mdf => Ok(()),
        Format::Csv => csv::write(sig, w, opts),
        Format::Wav => wav::write(sig, w, opts),
        Format::Rpc => {
            let drive = path
                .extension()
                .is_some_and(|e| e.eq_ignore_ascii_case("drv"));
            rpc::write(sig, w, opts, if drive { "DRIVE" } else { "RESPONSE" })
        }
        Format::Mat => mat::write(sig, w),
        Format::Uff => uff::write(sig, w, opts.uff_binary),
    })
}

/// Writes a spectrum (a PSD) as CSV — the frequency column and one density column per channel
/// with its unit (`csv::write_spectrum`) — or as UFF 58 (`uff::write_spectrum`: one PSD dataset
/// per channel). Another extension is refused.
pub fn write_spectrum_path(
    spec: &crate::dsp::Spectrum,
    path: &Path,
) -> Result<FileDigest, IoError> {
    let format = Format::from_path(path).ok();
    let is_csv = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("csv"));
    if format == Some(Format::Uff) {
        return write_atomic(path, format, |w| uff::write_spectrum(spec, w));
    }
    if !is_csv {
        return Err(IoError::new(
            format,
            path,
            "a spectrum is written as CSV (a frequency column and one density column per \
             channel) or UFF 58 (one PSD dataset per channel); give the file a .csv or .uff name",
        ));
    }
    write_atomic(path, Some(Format::Csv), |w| csv::write_spectrum(spec, w))
}

/// Writes an FRF matrix as UFF 58 (`uff::write_frf`: one function-type-4 dataset per response
/// and drive; ASCII, or binary 58b with `binary`). Only UFF holds one: another extension is
/// refused.
pub fn write_frf_path(
    frf: &crate::fdomain::Frf,
    path: &Path,
    binary: bool,
) -> Result<FileDigest, IoError> {
    let format = Format::from_path(path).ok();
    if format != Some(Format::Uff) {
        return Err(IoError::new(
            format,
            path,
            "an FRF is written as UFF 58 (one dataset per response and drive, what modal \
             software opens); give the file a .uff or .unv name",
        ));
    }
    write_atomic(path, Some(Format::Uff), |w| uff::write_frf(frf, w, binary))
}

/// The groups of a TDMS file or the channel groups of an MDF4 file — (name, one line about it,
/// whether it has numeric data) — for a listing; none for the other formats.
pub fn group_listing(path: &Path) -> Result<Vec<(String, String, bool)>, IoError> {
    let format = Format::from_path(path)?;
    if !matches!(format, Format::Tdms | Format::Mdf) {
        return Ok(Vec::new());
    }
    let err = |m: String| IoError::new(Some(format), path, m);
    let bytes = read_regular(path, Some(format), 1)?;
    match format {
        Format::Tdms => tdms::group_summaries(&bytes),
        _ => mdf::group_summaries(&bytes),
    }
    .map_err(err)
}

/// Reads an FRF matrix from a UFF 58 file (`uff::read_frf`: the FRFs of every response and
/// drive; `fs` the rate it was measured at, when its last line is not the Nyquist frequency),
/// with the file's digest.
pub fn read_frf_path(
    path: &Path,
    fs: Option<f64>,
) -> Result<(crate::fdomain::Frf, FileDigest), IoError> {
    let (bytes, digest) = read_uff(
        path,
        "an FRF matrix",
        "one function-type-4 dataset per response and drive",
    )?;
    let frf = uff::read_frf(&bytes, fs).map_err(|m| IoError::new(Some(Format::Uff), path, m))?;
    Ok((frf, digest))
}

/// Reads the auto spectra or PSDs of a UFF 58 file (`uff::read_spectrum`: function types 2 and
/// 9, a channel each), with the file's digest.
pub fn read_spectrum_path(path: &Path) -> Result<(crate::dsp::Spectrum, FileDigest), IoError> {
    let (bytes, digest) = read_uff(
        path,
        "a spectrum",
        "one function-type-9 (PSD) or -2 (auto spectrum) dataset per channel",
    )?;
    let spec = uff::read_spectrum(&bytes).map_err(|m| IoError::new(Some(Format::Uff), path, m))?;
    Ok((spec, digest))
}

/// The bytes of the UFF file that holds `what` (`layout` says how), its size checked against
/// the memory budget, and its digest.
fn read_uff(path: &Path, what: &str, layout: &str) -> Result<(Vec<u8>, FileDigest), IoError> {
    let format = Format::from_path(path).ok();
    if format != Some(Format::Uff) {
        return Err(IoError::new(
            format,
            path,
            format!("{what} is read from UFF 58 ({layout}, as modal software exports it); give a .uff or .unv file"),
        ));
    }
    // the file, then its values (16 bytes a complex value from about 40 bytes of text)
    let bytes = read_regular(path, format, 2)?;
    let digest = digest_of(&bytes);
    Ok((bytes, digest))
}

/// The bytes of the regular file `path` (of `format`), read whole once `factor` × its size
/// fits the memory budget.
fn read_regular(path: &Path, format: Option<Format>, factor: u128) -> Result<Vec<u8>, IoError> {
    let err = |m: String| IoError::new(format, path, m);
    let meta =
        std::fs::metadata(path).map_err(|e| err(format!("cannot read: {}", os_message(&e))))?;
    if !meta.is_file() {
        return Err(err(format!(
            "is not a regular file but {}",
            file_kind(&meta)
        )));
    }
    crate::budget::check(
        "reading this file",
        u128::from(meta.len()) * factor,
        "read a smaller file or raise --max-memory",
    )
    .map_err(err)?;
    std::fs::read(path).map_err(|e| err(format!("cannot read: {}", os_message(&e))))
}

/// Writes `sig` with default options.
pub fn write(sig: &Signals, path: &Path) -> Result<FileDigest, IoError> {
    write_path(sig, path, &WriteOptions::default())
}

/// Error from a format writer: a message (bad data, unsupported option) or an OS failure.
#[derive(Debug)]
pub enum WriteFailure {
    /// The data or options cannot be written in this format; the text says why.
    Data(String),
    /// The operating system refused.
    Os(std::io::Error),
}

impl From<std::io::Error> for WriteFailure {
    fn from(e: std::io::Error) -> Self {
        WriteFailure::Os(e)
    }
}

/// Size of the chunks a `write_atomic` body's output is written and hashed in.
const CHUNK: usize = 1 << 20;

/// The sink of a `write_atomic` body: collects output into 1 MiB chunks, writes each to the file and
/// hands it to the hashing thread, which returns the emptied buffer for reuse.
struct Pipe {
    file: File,
    buf: Vec<u8>,
    to_hash: std::sync::mpsc::SyncSender<Vec<u8>>,
    empties: std::sync::mpsc::Receiver<Vec<u8>>,
}

impl Pipe {
    fn ship(&mut self) -> std::io::Result<()> {
        if self.buf.is_empty() {
            return Ok(());
        }
        self.file.write_all(&self.buf)?;
        let next = self
            .empties
            .try_recv()
            .unwrap_or_else(|_| Vec::with_capacity(CHUNK));
        let full = std::mem::replace(&mut self.buf, next);
        // a hashing thread that is gone shows up as a missing digest below
        let _ = self.to_hash.send(full);
        Ok(())
    }
}

impl Write for Pipe {
    fn write(&mut self, data: &[u8]) -> std::io::Result<usize> {
        self.buf.extend_from_slice(data);
        if self.buf.len() >= CHUNK {
            self.ship()?;
        }
        Ok(data.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.ship()
    }
}

/// Writes through `body` into a temporary file beside `path`, then moves it into place without ever
/// replacing an existing file. Output is written in 1 MiB chunks while a second thread computes the
/// SHA-256, and the file is synced to disk before it is placed. On any failure the temporary file
/// is removed and `path` is untouched.
pub fn write_atomic(
    path: &Path,
    format: Option<Format>,
    body: impl FnOnce(&mut dyn Write) -> Result<(), WriteFailure>,
) -> Result<FileDigest, IoError> {
    let err = |m: String| IoError::new(format, path, m);
    if path.exists() {
        return Err(err(EXISTS.into()));
    }
    let tmp = temp_beside(path, false).map_err(|e| {
        err(format!(
            "cannot create a temporary file beside it: {}",
            os_message(&e)
        ))
    })?;
    let (file, tmp) = tmp.into_parts();
    let (to_hash, chunks) = std::sync::mpsc::sync_channel::<Vec<u8>>(4);
    let (give_back, empties) = std::sync::mpsc::channel::<Vec<u8>>();
    let (result, digest) = std::thread::scope(|s| {
        let hasher = s.spawn(move || {
            let mut h = Sha256::new();
            let mut bytes = 0u64;
            for mut c in chunks {
                h.update(&c);
                bytes += c.len() as u64;
                c.clear();
                let _ = give_back.send(c);
            }
            FileDigest {
                sha256: hex(&h.finalize()),
                bytes,
            }
        });
        let mut pipe = Pipe {
            file,
            buf: Vec::with_capacity(CHUNK),
            to_hash,
            empties,
        };
        let result = body(&mut pipe)
            .and_then(|_| pipe.flush().map_err(WriteFailure::Os))
            .and_then(|_| pipe.file.sync_all().map_err(WriteFailure::Os));
        drop(pipe); // closes the channel: the hasher finishes
        (result, hasher.join())
    });
    // on every early return below, dropping `tmp` removes the temporary file
    if let Err(e) = result {
        return Err(err(match e {
            WriteFailure::Data(m) => m,
            WriteFailure::Os(e) => format!("write failed: {}", os_message(&e)),
        }));
    }
    let digest = digest.map_err(|_| err("the hashing thread failed".into()))?;
    place(tmp, path, format)?;
    Ok(digest)
}

/// Moves a finished temporary file to `path` without ever replacing an existing file
/// (`tempfile`'s `persist_noclobber`: one atomic no-replace rename or link, no check-then-rename
/// race). The temporary file is gone afterwards, whether or not this succeeds.
pub fn place(tmp: TempPath, path: &Path, format: Option<Format>) -> Result<(), IoError> {
    let err = |m: String| IoError::new(format, path, m);
    tmp.persist_noclobber(path).map_err(|e| {
        if e.error.kind() == std::io::ErrorKind::AlreadyExists || path.exists() {
            err(EXISTS.into())
        } else {
            err(format!("cannot move into place: {}", os_message(&e.error)))
        }
    })
}

/// Replaces `path` atomically with a finished temporary file (one rename over it), so that a
/// reader sees the old file or the new one, never a part. For Reverso's own state files
/// (run.json), never for recorded data, which `place` refuses to overwrite.
pub fn replace_with(tmp: TempPath, path: &Path) -> std::io::Result<()> {
    tmp.persist(path).map_err(|e| e.error)
}

/// A new temporary file beside `path` for an atomic write, named
/// `.<name>.<random>.<pid>.part` — hidden and ending in `.part`, so that no controller watching for
/// `*.drv` (or any data extension) can take a half-written file; the pid tells whose it is
/// (`remove_stale_parts`). With `keep_extension` the name ends in `.part.<ext>` instead, for
/// encoders that choose the format by the extension (the PNG plots). The file is created
/// exclusively (no two writers share one), with the mode a plain `File::create` would give (0666
/// less the umask), and is removed when dropped unless it was placed.
pub fn temp_beside(path: &Path, keep_extension: bool) -> std::io::Result<NamedTempFile> {
    let (name, ext) = match (keep_extension, path.extension()) {
        (true, Some(ext)) => (path.file_stem(), format!(".{}", ext.to_string_lossy())),
        _ => (path.file_name(), String::new()),
    };
    let name = name.map(|s| s.to_string_lossy().to_string());
    let Some(name) = name.filter(|n| !n.is_empty()) else {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            format!("`{}` is not a file name", path.display()),
        ));
    };
    let (prefix, suffix) = (
        format!(".{name}."),
        format!(".{}.part{ext}", std::process::id()),
    );
    let mut builder = tempfile::Builder::new();
    builder.prefix(&prefix).suffix(&suffix).rand_bytes(6);
    // Created 0666 less the umask (0644 under 022), as any program's files are: a controller PC
    // reading the outbox as another user, or a colleague opening a report, can read what Reverso
    // writes (tempfile's own default is 0600 whatever the umask).
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        builder.permissions(std::fs::Permissions::from_mode(0o666));
    }
    builder.tempfile_in(folder_of(path))
}

/// The folder `path` is in ("." for a bare file name).
fn folder_of(path: &Path) -> PathBuf {
    match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    }
}

/// Removes the temporary files (`.<name>.<random>.<pid>.part`) that a process no longer running left in
/// `dir` when it was killed mid-write; returns how many. Files of live processes are left alone.
pub fn remove_stale_parts(dir: &Path) -> usize {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return 0;
    };
    let mut n = 0;
    for e in rd.flatten() {
        let name = e.file_name().to_string_lossy().to_string();
        // `.<name>.<random>.<pid>.part` or `.<stem>.<random>.<pid>.part.<ext>`
        let Some(stem) = name
            .rsplit_once(".part")
            .filter(|(_, ext)| ext.is_empty() || (ext.starts_with('.') && !ext[1..].contains('.')))
            .map(|(stem, _)| stem)
            .filter(|_| name.starts_with('.'))
        else {
            continue;
        };
        let pid = stem.rsplit('.').next().and_then(|p| p.parse::<u32>().ok());
        let alive = match pid {
            Some(p) if p == std::process::id() => true,
            Some(p) => process_alive(p),
            None => true,
        };
        if !alive && std::fs::remove_file(e.path()).is_ok() {
            n += 1;
        }
    }
    n
}

/// `remove_stale_parts` in `dir` and every folder below it (symbolic links not followed): what
/// a run folder holds of writes a killed attempt never finished, in `plays/`, `attempt_N/` or an
/// iteration's folder as at its top.
pub fn remove_stale_parts_within(dir: &Path) -> usize {
    let mut n = remove_stale_parts(dir);
    if let Ok(rd) = std::fs::read_dir(dir) {
        for e in rd.flatten() {
            if e.file_type().is_ok_and(|t| t.is_dir()) {
                n += remove_stale_parts_within(&e.path());
            }
        }
    }
    n
}

/// Whether process `pid` runs (Linux: /proc; elsewhere assumed, so nothing is removed).
pub fn process_alive(pid: u32) -> bool {
    let stat = Path::new("/proc").join(pid.to_string()).join("stat");
    if !Path::new("/proc/self").exists() {
        return true;
    }
    match std::fs::read_to_string(stat) {
        // a zombie has ended: only its exit status is left
        Ok(s) => !s
            .rsplit(')')
            .next()
            .is_some_and(|rest| rest.trim_start().starts_with('Z')),
        Err(_) => false,
    }
}

/// A sampling frequency derived from a sample interval, snapped to the nearest integer when it is
/// within 1e-9 of it (so that `1/0.001` is 1000 Hz, not 999.9999999999999 Hz).
pub fn snap_fs(fs: f64) -> f64 {
    let rounded = fs.round();
    if rounded > 0.0 && ((fs - rounded) / fs).abs() < 1e-9 {
        rounded
    } else {
        fs
    }
}

/// Proleptic Gregorian date `(year, month, day)` of a day count since 1970-01-01
/// (H. Hinnant's `civil_from_days`).
pub fn civil_from_days(z: i64) -> (i64, u32, u32) {
    let z = z + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let y = yoe + era * 400;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let m = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    (if m <= 2 { y + 1 } else { y }, m, d)
}

/// Rounds half away from zero to an integer, without the libm call of `f64::round` (a hot loop
/// of every integer writer). Agrees with `round` except within 1e-16 of a half, where the error
/// stays below half a step by less than 1e-15 of a step.
#[inline]
pub fn quantise(y: f64) -> i64 {
    (y + 0.5f64.copysign(y)) as i64
}

/// Maps a signal construction error while reading into a message.
pub(crate) fn signal_error(e: SignalError) -> String {
    e.to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn format_by_extension() {
        assert_eq!(
            Format::from_path(Path::new("a/B.CSV")).unwrap(),
            Format::Csv
        );
        assert_eq!(Format::from_path(Path::new("x.wav")).unwrap(), Format::Wav);
        let e = Format::from_path(Path::new("x.xyz")).unwrap_err();
        assert_eq!(
            e.to_string(),
            "file `x.xyz`: unknown file extension `.xyz`; supported: .csv, .wav, .rsp, .drv, .tim, .rpc, .mat, .uff, .unv, .tdms, .mf4, .mdf"
        );
        assert_eq!(
            Format::from_path(Path::new("road.MAT")).unwrap(),
            Format::Mat
        );
        assert_eq!(
            Format::from_path(Path::new("log.TDMS")).unwrap(),
            Format::Tdms
        );
        assert_eq!(
            Format::from_path(Path::new("log.mf4")).unwrap(),
            Format::Mdf
        );
    }

    #[test]
    fn a_txt_is_read_as_csv_but_never_written() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("a.txt");
        std::fs::write(&p, "# fs: 2\nx\n1\n2\n").unwrap();
        let s = read(&p).unwrap();
        assert_eq!(s.channel(0), &[1.0, 2.0]);
        let e = write(&s, &d.path().join("b.txt")).unwrap_err().to_string();
        assert!(e.contains("give the file a .csv"), "{e}");
        assert!(!d.path().join("b.txt").exists());
    }

    #[test]
    fn atomic_write_never_overwrites() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("a.txt");
        write_atomic(&p, None, |w| {
            w.write_all(b"one")?;
            Ok(())
        })
        .unwrap();
        let e = write_atomic(&p, None, |w| {
            w.write_all(b"two")?;
            Ok(())
        })
        .unwrap_err();
        assert!(e.message.contains("never overwritten"));
        assert_eq!(std::fs::read(&p).unwrap(), b"one");
        // a failing body leaves nothing behind
        let q = d.path().join("b.txt");
        let e = write_atomic(&q, None, |_| Err(WriteFailure::Data("bad".into()))).unwrap_err();
        assert_eq!(e.message, "bad");
        assert!(!q.exists());
        assert_eq!(std::fs::read_dir(d.path()).unwrap().count(), 1);
    }

    #[test]
    fn temporary_files_are_hidden_unique_removed_on_drop_and_cleaned_when_stale() {
        let d = tempfile::tempdir().unwrap();
        let target = d.path().join("drive.drv");
        let pid = std::process::id();
        // two writers of one target never share a temporary file
        let a = temp_beside(&target, false).unwrap();
        let b = temp_beside(&target, false).unwrap();
        assert_ne!(a.path(), b.path());
        let name = a.path().file_name().unwrap().to_str().unwrap().to_string();
        assert!(
            name.starts_with(".drive.drv.") && name.ends_with(&format!(".{pid}.part")),
            "{name}"
        );
        let png = temp_beside(&d.path().join("plot.png"), true).unwrap();
        let pname = png
            .path()
            .file_name()
            .unwrap()
            .to_str()
            .unwrap()
            .to_string();
        assert!(pname.ends_with(&format!(".{pid}.part.png")), "{pname}");
        drop(b);
        assert_eq!(std::fs::read_dir(d.path()).unwrap().count(), 2);
        // parts of a process that is gone (pid beyond Linux's pid_max) are removed; ours, and
        // hidden files that are not parts, stay
        let dead = 999_999_999u32;
        for n in [
            format!(".drive.drv.Ab12Cd.{dead}.part"),
            format!(".plot.Xy34Zw.{dead}.part.png"),
            ".notes.part".to_string(),
            ".notes.part.tar.gz".to_string(),
        ] {
            std::fs::write(d.path().join(n), b"x").unwrap();
        }
        if Path::new("/proc/self").exists() {
            assert_eq!(remove_stale_parts(d.path()), 2);
        }
        assert!(a.path().exists() && png.path().exists());
        assert!(d.path().join(".notes.part").exists());
        assert!(d.path().join(".notes.part.tar.gz").exists());
    }

    #[test]
    fn long_files_report_their_progress_as_they_are_read() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("long.rsp");
        // 4 channels × 1.5e6 float samples: about 23 MiB in RPC III
        let sig = Signals::from_channels(
            1000.0,
            (0..4)
                .map(|c| (0..1_500_000).map(|i| ((i + c) % 977) as f64).collect())
                .collect(),
            None,
        )
        .unwrap();
        write(&sig, &p).unwrap();
        let size = std::fs::metadata(&p).unwrap().len();
        let mut steps = Vec::new();
        let (back, _) =
            read_path_with_progress(&p, &ReadOptions::default(), &mut |a, b| steps.push((a, b)))
                .unwrap();
        assert_eq!(back.len(), sig.len());
        assert!(steps.len() >= 2, "{steps:?}");
        assert!(steps.windows(2).all(|w| w[1].0 > w[0].0));
        assert_eq!(*steps.last().unwrap(), (size, size));
    }

    #[test]
    fn shards_are_stable_and_cover_every_name_once() {
        // the published FNV-1a 64 test vectors
        assert_eq!(fnv1a(b""), 0xcbf2_9ce4_8422_2325);
        assert_eq!(fnv1a(b"a"), 0xaf63_dc4c_8601_ec8c);
        assert_eq!(fnv1a(b"foobar"), 0x8594_4171_f739_67e8);
        let names: Vec<String> = (0..200).map(|i| format!("event_{i}")).collect();
        for n in [1u64, 2, 3, 7] {
            let mut count = vec![0usize; n as usize];
            for name in &names {
                let k = shard_of(name, n);
                assert!((1..=n).contains(&k));
                count[k as usize - 1] += 1;
            }
            // every name in exactly one shard, and no shard left nearly empty
            assert_eq!(count.iter().sum::<usize>(), names.len());
            assert!(
                count.iter().all(|c| *c * 2 * n as usize >= names.len()),
                "{count:?}"
            );
        }
    }

    #[test]
    fn digest_of_known_bytes() {
        assert_eq!(
            sha256_hex(b"abc"),
            "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
        );
        let d = digest_of(b"abc");
        assert_eq!(d.bytes, 3);
        assert_eq!(d.sha256, sha256_hex(b"abc"));
    }
}

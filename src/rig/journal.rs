//! The play journal of a run: every play on every rig of a campaign, recorded as it happens, so
//! that a run killed at any moment can be resumed without replaying the rig.
//!
//! `journal.jsonl` in the run folder is append-only, one JSON object a line, each line written
//! whole and synced before the play returns: `{"event":"seed",…}` for every seed drawn fresh,
//! `{"event":"play","n":…,"rig":…,"drive":…,"drive_sha256":…,"response":…,"response_sha256":…}`
//! for every completed play. A line cut by a crash (no newline at its end) is ignored. The drive
//! and response of play n are kept bit-exact in `plays/play_NNN_drive.sig` and
//! `plays/play_NNN_response.sig`: the line `REVERSO-SIGNALS 1`, one JSON line {fs, samples,
//! names, units}, then the samples as little-endian f64, channel after channel. A response the
//! rig keeps as a file of the run (a program rig's `rig_response_NNN`, `Rig::recorded_response`)
//! is not copied: `plays/play_NNN_response.ref` references it, with the rate, names and units it
//! was given and the SHA-256 of its encoding, so that it decodes to the response bit for bit or
//! is refused; so is a drive the rig writes bit for bit into the run (a program rig's CSV
//! `rig_drive_NNN`, `Rig::keeps_drives`), as `plays/play_NNN_drive.ref` — the play's record is
//! kept once. All are written atomically before the journal
//! line, so a line never names a missing or half-written file.
//!
//! `Journaled` wraps a rig: on a resumed run, a play whose drive is bit-identical to the
//! recorded one at the same position returns the recorded response without touching the rig
//! (the rig counts it as played, `Rig::skip_play`); a drive that differs is an error (the script
//! or its inputs changed); the first play past the record goes to the rig and is journaled.

use super::{Rig, RigError, SharedRig};
use crate::io::{hex, write_atomic, FileDigest, WriteFailure};
use crate::signal::Signals;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::cell::RefCell;
use std::collections::VecDeque;
use std::fs::{File, OpenOptions};
use std::io::{BufRead, Read, Write};
use std::path::{Path, PathBuf};
use std::rc::Rc;

/// The journal's file name in the run folder.
pub const JOURNAL: &str = "journal.jsonl";
const MAGIC: &str = "REVERSO-SIGNALS 1\n";

/// One line of the journal.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(tag = "event", rename_all = "snake_case")]
pub enum Entry {
    /// A seed drawn fresh (not given by the script): a resumed run draws the same.
    Seed {
        /// What drew it.
        what: String,
        /// The seed.
        seed: u64,
    },
    /// A completed play.
    Play {
        /// Its position among all plays of the run, from 0.
        n: usize,
        /// The rig's description.
        rig: String,
        /// The drive's file, relative to the run folder.
        drive: String,
        /// SHA-256 of the drive's file.
        drive_sha256: String,
        /// The response's file, relative to the run folder.
        response: String,
        /// SHA-256 of the response's file.
        response_sha256: String,
    },
}

/// A journal error: what, where, and what to do.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum JournalError {
    /// What was wrong and, where it can be said, how to fix it.
    #[error("{0}")]
    Invalid(String),
    /// A signal file could not be written.
    #[error(transparent)]
    Io(#[from] crate::io::IoError),
}

/// Writes `sig` in the journal's format to `w`, a block of samples at a time (no copy of the
/// whole record is made).
pub fn encode_into(sig: &Signals, w: &mut dyn Write) -> std::io::Result<()> {
    #[derive(Serialize)]
    struct Header<'a> {
        fs: f64,
        samples: usize,
        names: &'a [String],
        units: &'a [String],
    }
    let header = serde_json::to_string(&Header {
        fs: sig.fs(),
        samples: sig.len(),
        names: sig.names(),
        units: sig.units(),
    })
    .map_err(std::io::Error::other)?;
    w.write_all(MAGIC.as_bytes())?;
    w.write_all(header.as_bytes())?;
    w.write_all(b"\n")?;
    let mut block = Vec::with_capacity(8 * 8192);
    for chunk in sig.data().chunks(8192) {
        block.clear();
        for v in chunk {
            block.extend_from_slice(&v.to_le_bytes());
        }
        w.write_all(&block)?;
    }
    Ok(())
}

/// Writes `sig` bit-exact in the journal's format to `path` (atomically, its folder made; a
/// file there already — left by a killed attempt — is the same play again and replaced).
pub fn write_signal_file(path: &Path, sig: &Signals) -> Result<FileDigest, JournalError> {
    if let Some(p) = path.parent() {
        std::fs::create_dir_all(p)
            .map_err(|e| JournalError::Invalid(format!("`{}`: {e}", p.display())))?;
    }
    if path.exists() {
        let _ = std::fs::remove_file(path);
    }
    write_atomic(path, None, |w| {
        encode_into(sig, w).map_err(WriteFailure::Os)
    })
    .map_err(JournalError::from)
}

/// True for a folder a run wrote (it has a run.json or a play journal), finished or crashed:
/// a record, never a campaign folder to run or write into.
pub fn is_run_folder(dir: &Path) -> bool {
    dir.join("run.json").exists() || dir.join(JOURNAL).exists()
}

/// The exact bytes of `sig` in the journal's format.
pub fn encode(sig: &Signals) -> Vec<u8> {
    let mut out = Vec::with_capacity(256 + sig.data().len() * 8);
    let _ = encode_into(sig, &mut out);
    out
}

/// SHA-256 of `sig`'s journal bytes, without making them.
fn signal_sha(sig: &Signals) -> String {
    struct Hasher(Sha256);
    impl Write for Hasher {
        fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
            self.0.update(b);
            Ok(b.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }
    let mut h = Hasher(Sha256::new());
    let _ = encode_into(sig, &mut h);
    hex(&h.0.finalize())
}

/// `encode`'s bytes back into signals; `path` names the file in errors.
pub fn decode(bytes: &[u8], path: &Path) -> Result<Signals, JournalError> {
    let mut r = bytes;
    decode_from(&mut r, bytes.len() as u64, path).map(|(s, _)| s)
}

/// The journal's record of a response that a rig keeps as a file of the run (a program rig's
/// `rig_response_NNN`): that file, referenced instead of copied, with what makes its decoding
/// the response bit for bit — the rate, names and units the rig gave it, and the SHA-256 of
/// the response's journal encoding (`plays/play_NNN_response.ref`, JSON).
#[derive(Debug, Serialize, Deserialize)]
struct Reference {
    /// The file, relative to the run folder when it lies inside it.
    file: String,
    /// Its size, bytes.
    bytes: u64,
    fs: f64,
    names: Vec<String>,
    units: Vec<String>,
    /// SHA-256 of the response's journal encoding (`encode`).
    signal_sha256: String,
}

/// Writes the reference `path` (in `dir`'s `plays/`) to `file`, which holds `sig` as read.
fn write_reference(
    dir: &Path,
    path: &Path,
    file: &Path,
    sig: &Signals,
) -> Result<FileDigest, JournalError> {
    let canon = |p: &Path| std::fs::canonicalize(p).unwrap_or_else(|_| p.to_path_buf());
    let (d, f) = (canon(dir), canon(file));
    let shown = f
        .strip_prefix(&d)
        .map(|r| r.to_path_buf())
        .unwrap_or_else(|_| f.clone());
    let bytes = std::fs::metadata(&f)
        .map_err(|e| JournalError::Invalid(format!("`{}`: {e}", f.display())))?
        .len();
    let r = Reference {
        file: shown.display().to_string(),
        bytes,
        fs: sig.fs(),
        names: sig.names().to_vec(),
        units: sig.units().to_vec(),
        signal_sha256: signal_sha(sig),
    };
    let text = serde_json::to_vec_pretty(&r).map_err(|e| JournalError::Invalid(e.to_string()))?;
    if let Some(p) = path.parent() {
        std::fs::create_dir_all(p)
            .map_err(|e| JournalError::Invalid(format!("`{}`: {e}", p.display())))?;
    }
    if path.exists() {
        let _ = std::fs::remove_file(path);
    }
    write_atomic(path, None, |w| w.write_all(&text).map_err(WriteFailure::Os))
        .map_err(JournalError::from)
}

/// A response read back through its reference (`Reference`): the file decoded, given the rig's
/// rate, names and units, and checked bit for bit against the recorded SHA-256.
fn read_reference(path: &Path) -> Result<(Signals, String), JournalError> {
    let bad = |what: String| JournalError::Invalid(format!("`{}`: {what}", path.display()));
    let text = std::fs::read(path).map_err(|e| bad(crate::io::os_message(&e)))?;
    let r: Reference =
        serde_json::from_slice(&text).map_err(|e| bad(format!("not a play reference ({e})")))?;
    // the run folder: the reference lies in its plays/
    let run = path
        .parent()
        .and_then(Path::parent)
        .unwrap_or(Path::new("."));
    let file = if Path::new(&r.file).is_absolute() {
        PathBuf::from(&r.file)
    } else {
        run.join(&r.file)
    };
    let (sig, digest) = crate::io::read_path(&file, &crate::io::ReadOptions::default())
        .map_err(|e| bad(format!("the response it references: {e}")))?;
    if digest.bytes != r.bytes {
        return Err(bad(format!(
            "the response `{}` it references holds {} bytes, not the {} recorded; it was \
             changed after the play — start a new run",
            file.display(),
            digest.bytes,
            r.bytes
        )));
    }
    // the rig's names and units on the decoded samples (no copy of them); the rate as given
    let named = sig
        .with_names(r.names.clone())
        .and_then(|s| s.with_units(r.units.clone()));
    let sig = match named {
        Ok(s) if s.fs() == r.fs => s,
        _ => Signals::from_channel_major(r.fs, r.names, r.units, sig.data().to_vec())
            .map_err(|e| bad(e.to_string()))?,
    };
    if signal_sha(&sig) != r.signal_sha256 {
        return Err(bad(format!(
            "the response `{}` it references does not decode to the recorded response; it was \
             changed after the play — start a new run",
            file.display()
        )));
    }
    Ok((sig, hex(&Sha256::digest(&text))))
}

/// Reads a journal signal file: the signals and the file's SHA-256, streamed (the file is
/// never held whole beside the samples; its size is checked against the header before the
/// samples are allocated). A `.ref` is a response referenced in the run folder (`Reference`),
/// decoded and checked bit for bit.
pub fn read_signal_file(path: &Path) -> Result<(Signals, String), JournalError> {
    if path.extension().is_some_and(|e| e == "ref") {
        return read_reference(path);
    }
    let f = File::open(path).map_err(|e| {
        JournalError::Invalid(format!(
            "`{}`: {}",
            path.display(),
            crate::io::os_message(&e)
        ))
    })?;
    let len = f
        .metadata()
        .map_err(|e| JournalError::Invalid(format!("`{}`: {e}", path.display())))?
        .len();
    let mut r = std::io::BufReader::with_capacity(1 << 16, f);
    decode_from(&mut r, len, path)
}

fn decode_from<R: std::io::BufRead>(
    r: &mut R,
    len: u64,
    path: &Path,
) -> Result<(Signals, String), JournalError> {
    #[derive(Deserialize)]
    struct Header {
        fs: f64,
        samples: usize,
        names: Vec<String>,
        units: Vec<String>,
    }
    let bad = |what: String| JournalError::Invalid(format!("`{}`: {what}", path.display()));
    let io = |e: std::io::Error| bad(format!("read failed: {}", crate::io::os_message(&e)));
    let mut hash = Sha256::new();
    let mut magic = Vec::new();
    r.by_ref()
        .take(MAGIC.len() as u64)
        .read_to_end(&mut magic)
        .map_err(io)?;
    if magic != MAGIC.as_bytes() {
        return Err(bad(
            "is not a journal signal file (no REVERSO-SIGNALS 1 line)".into(),
        ));
    }
    hash.update(&magic);
    let mut line = Vec::new();
    r.by_ref()
        .take(1 << 24)
        .read_until(b'\n', &mut line)
        .map_err(io)?;
    if line.last() != Some(&b'\n') {
        return Err(bad("its header line is cut".into()));
    }
    hash.update(&line);
    let h: Header = serde_json::from_slice(&line[..line.len() - 1]).map_err(|e| {
        bad(format!(
            "its header at byte {} is not valid: {e}",
            MAGIC.len()
        ))
    })?;
    let start = (MAGIC.len() + line.len()) as u64;
    let body = len.saturating_sub(start);
    let want = h
        .names
        .len()
        .checked_mul(h.samples)
        .and_then(|n| n.checked_mul(8));
    if want.map(|w| w as u64) != Some(body) || h.units.len() != h.names.len() {
        return Err(bad(format!(
            "holds {body} bytes of samples after byte {start}, not the {} channels × {} samples \
             its header declares",
            h.names.len(),
            h.samples
        )));
    }
    let mut data: Vec<f64> = Vec::with_capacity(body as usize / 8);
    let mut block = vec![0u8; 8 * 8192];
    let mut left = body as usize;
    while left > 0 {
        let k = left.min(block.len());
        r.read_exact(&mut block[..k]).map_err(io)?;
        hash.update(&block[..k]);
        data.extend(
            block[..k]
                .chunks_exact(8)
                .map(|c| f64::from_le_bytes(c.try_into().unwrap_or([0; 8]))),
        );
        left -= k;
    }
    let sig = Signals::from_channel_major(h.fs, h.names, h.units, data)
        .map_err(|e| bad(e.to_string()))?;
    Ok((sig, hex(&hash.finalize())))
}

/// The journal of one run folder.
pub struct Journal {
    dir: PathBuf,
    file: File,
    recorded: Vec<Entry>,
    seeds: VecDeque<(String, u64)>,
    next: usize,
    replayed: usize,
    /// The latest play: its drive's fingerprint and its two files.
    last: Option<(Fingerprint, [PathBuf; 2])>,
}

/// A drive's shape and 64 of its samples, evenly spaced: enough to tell that a drive is the one
/// the journal played last, at no cost beside a play.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Fingerprint(usize, usize, u64);

fn fingerprint(s: &Signals) -> Fingerprint {
    let data = s.data();
    let step = (data.len() / 64).max(1);
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for v in data.iter().step_by(step) {
        h = (h ^ v.to_bits()).wrapping_mul(0x0000_0100_0000_01b3);
    }
    Fingerprint(s.channels(), s.len(), h)
}

impl Journal {
    /// Opens (or creates) the journal of the run folder `dir`; the entries already there are the
    /// record a resumed run replays.
    pub fn open(dir: &Path) -> Result<Journal, JournalError> {
        let path = dir.join(JOURNAL);
        let mut recorded = Vec::new();
        let mut seeds = VecDeque::new();
        if let Ok(text) = std::fs::read(&path) {
            let mut offset = 0;
            for line in text.split_inclusive(|b| *b == b'\n') {
                if line.last() != Some(&b'\n') {
                    break; // cut by a crash: the play it would record is not recorded
                }
                let entry: Entry =
                    serde_json::from_slice(&line[..line.len() - 1]).map_err(|e| {
                        JournalError::Invalid(format!(
                        "`{}` at byte {offset}: not a journal line ({e}); the journal was edited \
                         or damaged — start a new run",
                        path.display()
                    ))
                    })?;
                match &entry {
                    Entry::Seed { what, seed } => seeds.push_back((what.clone(), *seed)),
                    Entry::Play { .. } => recorded.push(entry.clone()),
                }
                offset += line.len();
            }
            // drop a cut last line, so that new lines start on a line of their own
            if offset < text.len() {
                let f = OpenOptions::new()
                    .write(true)
                    .open(&path)
                    .map_err(|e| JournalError::Invalid(format!("`{}`: {e}", path.display())))?;
                f.set_len(offset as u64)
                    .map_err(|e| JournalError::Invalid(format!("`{}`: {e}", path.display())))?;
            }
        }
        let file = OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)
            .map_err(|e| {
                JournalError::Invalid(format!(
                    "cannot open the journal `{}`: {}",
                    path.display(),
                    crate::io::os_message(&e)
                ))
            })?;
        Ok(Journal {
            dir: dir.to_path_buf(),
            file,
            recorded,
            seeds,
            next: 0,
            replayed: 0,
            last: None,
        })
    }

    fn append(&mut self, e: &Entry) -> Result<(), JournalError> {
        let mut line = serde_json::to_vec(e).map_err(|e| JournalError::Invalid(e.to_string()))?;
        line.push(b'\n');
        self.file
            .write_all(&line)
            .and_then(|_| self.file.sync_data())
            .map_err(|e| {
                JournalError::Invalid(format!(
                    "cannot append to the journal in `{}`: {}",
                    self.dir.display(),
                    crate::io::os_message(&e)
                ))
            })
    }

    /// Plays recorded by an earlier attempt of this run.
    pub fn recorded_plays(&self) -> usize {
        self.recorded.len()
    }

    /// Plays done so far in this attempt, recorded or played.
    pub fn plays(&self) -> usize {
        self.next
    }

    /// Plays answered from the record so far.
    pub fn replayed(&self) -> usize {
        self.replayed
    }

    /// The files that hold the latest play's drive and response bit-exact, when `drive` is the
    /// drive of that play (else None).
    pub fn last_play(&self, drive: &Signals) -> Option<[PathBuf; 2]> {
        match &self.last {
            Some((f, files)) if *f == fingerprint(drive) => Some(files.clone()),
            _ => None,
        }
    }

    /// A fresh seed for `what`: the recorded one on a resumed run (in order), else `draw()`
    /// journaled.
    pub fn seed(&mut self, what: &str, draw: impl FnOnce() -> u64) -> Result<u64, JournalError> {
        if let Some((w, s)) = self.seeds.pop_front() {
            if w == what {
                return Ok(s);
            }
            return Err(JournalError::Invalid(format!(
                "the interrupted run drew its next fresh seed for `{w}`, this run asks one for \
                 `{what}`: the script changed since; start a new run"
            )));
        }
        let s = draw();
        self.append(&Entry::Seed {
            what: what.to_string(),
            seed: s,
        })?;
        Ok(s)
    }

    fn write_file(&self, rel: &str, sig: &Signals) -> Result<FileDigest, JournalError> {
        write_signal_file(&self.dir.join(rel), sig)
    }

    /// Play `rig` (journaled) or answer from the record.
    fn play(&mut self, rig: &mut dyn Rig, drive: &Signals) -> Result<Signals, RigError> {
        let n = self.next;
        if let Some(Entry::Play {
            drive: drive_rel,
            drive_sha256,
            response,
            response_sha256,
            ..
        }) = self.recorded.get(n)
        {
            if *drive_sha256 != signal_sha(drive) {
                return Err(RigError::new(format!(
                    "resume: play {n} asks for a drive that differs from the one the interrupted \
                     run played at that position (journal `{}`); the script or its inputs changed \
                     since — start a new run with `reverso run`",
                    self.dir.join(JOURNAL).display()
                )));
            }
            let path = self.dir.join(response);
            let (r, got) = read_signal_file(&path).map_err(|e| {
                RigError::new(format!("resume: the recorded response of play {n}: {e}"))
            })?;
            if got != *response_sha256 {
                return Err(RigError::new(format!(
                    "resume: the recorded response of play {n} `{}` does not have the SHA-256 the \
                     journal recorded; it was changed after the play — start a new run",
                    path.display()
                )));
            }
            rig.replayed(drive, &r);
            self.last = Some((fingerprint(drive), [self.dir.join(drive_rel), path]));
            self.next += 1;
            self.replayed += 1;
            return Ok(r);
        }
        let drive_rel = format!("plays/play_{n:03}_drive.sig");
        let response_rel = format!("plays/play_{n:03}_response.sig");
        let err = |e: JournalError| RigError::new(e.to_string());
        // a drive the rig writes bit for bit into a file of the run is referenced after the
        // play; any other is kept before it
        let kept = if rig.keeps_drives() {
            None
        } else {
            Some(self.write_file(&drive_rel, drive).map_err(err)?)
        };
        let r = rig.play(drive)?;
        let (drive_rel, drive_sha) = match (kept, rig.recorded_drive()) {
            (Some(d), _) => (drive_rel, d.sha256),
            (None, Some(file)) => {
                let rel = format!("plays/play_{n:03}_drive.ref");
                write_reference(&self.dir, &self.dir.join(&rel), &file, drive).map_err(err)?;
                // the drive is compared by its encoding's hash, as a kept one is
                (rel, signal_sha(drive))
            }
            (None, None) => {
                let d = self.write_file(&drive_rel, drive).map_err(err)?;
                (drive_rel, d.sha256)
            }
        };
        // a response the rig keeps as a file of the run is referenced, not copied: one record
        let (response_rel, rd) = match rig.recorded_response() {
            Some(file) => {
                let rel = format!("plays/play_{n:03}_response.ref");
                let d = write_reference(&self.dir, &self.dir.join(&rel), &file, &r);
                (rel, d)
            }
            None => {
                let d = self.write_file(&response_rel, &r);
                (response_rel, d)
            }
        };
        let rd = rd.map_err(|e| RigError::new(e.to_string()))?;
        let files = [self.dir.join(&drive_rel), self.dir.join(&response_rel)];
        self.append(&Entry::Play {
            n,
            rig: rig.describe(),
            drive: drive_rel,
            drive_sha256: drive_sha,
            response: response_rel,
            response_sha256: rd.sha256,
        })
        .map_err(|e| RigError::new(e.to_string()))?;
        self.last = Some((fingerprint(drive), files));
        self.next += 1;
        Ok(r)
    }
}

/// A rig whose plays go through the run's journal.
pub struct Journaled {
    inner: SharedRig,
    journal: Rc<RefCell<Journal>>,
}

impl Journaled {
    /// `inner`, journaled in `journal`.
    pub fn new(inner: SharedRig, journal: Rc<RefCell<Journal>>) -> Self {
        Journaled { inner, journal }
    }
}

impl Rig for Journaled {
    super::delegate_to_inner!();
    fn describe(&self) -> String {
        self.inner.borrow().describe()
    }
    fn play(&mut self, drive: &Signals) -> Result<Signals, RigError> {
        let mut rig = self.inner.borrow_mut();
        self.journal.borrow_mut().play(&mut **rig, drive)
    }
    fn take_events(&mut self) -> Vec<String> {
        self.inner.borrow_mut().take_events()
    }
    /// A copy's plays are not journaled: it plays a virtual rig, whose plays a resumed run
    /// makes again, bit for bit (its noise stream depends on the rig and the stream only).
    fn fork(&self, stream: u64) -> Option<super::Fork> {
        self.inner.borrow().fork(stream)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rig::LinearRig;

    fn rig() -> SharedRig {
        let m = crate::model::StateSpace::new(
            crate::linalg::Mat::from_rows(&[vec![0.5]]).unwrap(),
            crate::linalg::Mat::from_rows(&[vec![1.0]]).unwrap(),
            crate::linalg::Mat::from_rows(&[vec![1.0]]).unwrap(),
            crate::linalg::Mat::from_rows(&[vec![0.0]]).unwrap(),
            10.0,
        )
        .unwrap();
        let t = crate::rig::Transducers {
            noise: vec![0.1],
            quantisation: vec![],
            seed: 3,
        };
        Rc::new(RefCell::new(Box::new(
            LinearRig::new(m).with_transducers(t).unwrap(),
        )))
    }

    #[test]
    fn signal_files_round_trip_bit_exact_and_refuse_damage() {
        let s = Signals::from_channels(
            250.0,
            vec![vec![0.1, -1e-300, f64::MAX], vec![1.0 / 3.0, 0.0, -0.0]],
            Some(vec!["a".into(), "b".into()]),
        )
        .unwrap()
        .with_units(vec!["mm".into(), "".into()])
        .unwrap();
        let b = encode(&s);
        let back = decode(&b, Path::new("x.sig")).unwrap();
        assert_eq!(encode(&back), b);
        assert_eq!(back.names(), s.names());
        let e = decode(&b[..b.len() - 3], Path::new("x.sig")).unwrap_err();
        assert!(
            e.to_string().contains("not the 2 channels × 3 samples"),
            "{e}"
        );
    }

    #[test]
    fn a_resumed_run_answers_recorded_plays_and_plays_the_rest() {
        let d = tempfile::tempdir().unwrap();
        let drive =
            |k: f64| Signals::from_channels(10.0, vec![vec![k, 1.0, 0.0, -k]], None).unwrap();
        // the uninterrupted run: three plays
        let full: Vec<Signals> = {
            let r = rig();
            (0..3)
                .map(|k| r.borrow_mut().play(&drive(k as f64)).unwrap())
                .collect()
        };
        // first attempt: two plays, then "killed" (a cut line is left behind)
        {
            let j = Rc::new(RefCell::new(Journal::open(d.path()).unwrap()));
            let s = j.borrow_mut().seed("excite::random", || 42).unwrap();
            assert_eq!(s, 42);
            let mut r = Journaled::new(rig(), j.clone());
            for (k, want) in full.iter().take(2).enumerate() {
                assert_eq!(r.play(&drive(k as f64)).unwrap().data(), want.data());
            }
        }
        let mut f = OpenOptions::new()
            .append(true)
            .open(d.path().join(JOURNAL))
            .unwrap();
        f.write_all(b"{\"event\":\"play\",\"n\":2,").unwrap();
        drop(f);
        // the resumed attempt: same seed, the two recorded plays answered, the third played
        let inner = rig();
        let j = Rc::new(RefCell::new(Journal::open(d.path()).unwrap()));
        assert_eq!(j.borrow().recorded_plays(), 2);
        assert_eq!(j.borrow_mut().seed("excite::random", || 7).unwrap(), 42);
        let mut r = Journaled::new(inner.clone(), j.clone());
        for (k, want) in full.iter().enumerate() {
            let y = r.play(&drive(k as f64)).unwrap();
            assert_eq!(y.data(), want.data(), "play {k}");
        }
        assert_eq!(j.borrow().replayed(), 2);
        let lines = std::fs::read_to_string(d.path().join(JOURNAL)).unwrap();
        assert_eq!(lines.lines().count(), 4, "{lines}");
        // a third attempt whose script changed: the first differing drive is an error
        let j = Rc::new(RefCell::new(Journal::open(d.path()).unwrap()));
        let mut r = Journaled::new(rig(), j);
        r.play(&drive(0.0)).unwrap();
        let e = r.play(&drive(5.0)).unwrap_err();
        assert!(
            e.message.contains("play 1 asks for a drive that differs"),
            "{e}"
        );
    }

    /// A rig that writes each response into the run folder and says so, as a program rig does.
    struct FileRig {
        dir: PathBuf,
        next: usize,
        last: Option<PathBuf>,
    }

    impl Rig for FileRig {
        fn describe(&self) -> String {
            "file rig".into()
        }
        fn inputs(&self) -> usize {
            1
        }
        fn outputs(&self) -> usize {
            1
        }
        fn fs(&self) -> f64 {
            10.0
        }
        fn play(&mut self, drive: &Signals) -> Result<Signals, RigError> {
            let p = self.dir.join(format!("rig_response_{:03}.csv", self.next));
            let dp = self.dir.join(format!("rig_drive_{:03}.csv", self.next));
            if !dp.exists() {
                crate::io::write(drive, &dp).unwrap();
            }
            self.next += 1;
            let y = drive.scale(1.0 / 3.0).unwrap();
            crate::io::write(&y, &p).unwrap();
            self.last = Some(p.clone());
            let (r, _) = crate::io::read_path(&p, &Default::default()).unwrap();
            // the rig names and gives units to what it read
            Ok(r.with_names(vec!["strain".into()])
                .unwrap()
                .with_units(vec!["µε".into()])
                .unwrap())
        }
        fn recorded_response(&self) -> Option<PathBuf> {
            self.last.clone()
        }
        fn keeps_drives(&self) -> bool {
            true
        }
        fn recorded_drive(&self) -> Option<PathBuf> {
            Some(self.dir.join(format!("rig_drive_{:03}.csv", self.next - 1)))
        }
    }

    /// A drive and a response the rig keeps as files of the run are recorded once: referenced,
    /// not copied; a resumed run reads them back bit for bit, and a changed file is refused.
    #[test]
    fn a_response_kept_in_the_run_folder_is_referenced_not_copied() {
        let d = tempfile::tempdir().unwrap();
        let drive = Signals::from_channels(10.0, vec![vec![0.1, 1.0, -0.7, 0.0]], None).unwrap();
        let rig = || -> SharedRig {
            Rc::new(RefCell::new(Box::new(FileRig {
                dir: d.path().to_path_buf(),
                next: 0,
                last: None,
            })))
        };
        let first = {
            let j = Rc::new(RefCell::new(Journal::open(d.path()).unwrap()));
            Journaled::new(rig(), j).play(&drive).unwrap()
        };
        let plays = d.path().join("plays");
        assert!(plays.join("play_000_response.ref").is_file());
        assert!(!plays.join("play_000_response.sig").exists());
        assert!(plays.join("play_000_drive.ref").is_file());
        assert!(!plays.join("play_000_drive.sig").exists());
        // the drive read back through its reference is the drive, bit for bit
        let (back, _) = read_signal_file(&plays.join("play_000_drive.ref")).unwrap();
        assert_eq!(encode(&back), encode(&drive));
        // resumed: answered from the reference, bit for bit, names and units included
        let j = Rc::new(RefCell::new(Journal::open(d.path()).unwrap()));
        let again = Journaled::new(rig(), j.clone()).play(&drive).unwrap();
        assert_eq!(j.borrow().replayed(), 1);
        assert_eq!(encode(&again), encode(&first));
        // the referenced file changed after the play: refused
        std::fs::remove_file(d.path().join("rig_response_000.csv")).unwrap();
        crate::io::write(&drive, &d.path().join("rig_response_000.csv")).unwrap();
        let j = Rc::new(RefCell::new(Journal::open(d.path()).unwrap()));
        let e = Journaled::new(rig(), j).play(&drive).unwrap_err();
        assert!(
            e.message.contains("rig_response_000.csv") && e.message.contains("changed"),
            "{e}"
        );
    }
}

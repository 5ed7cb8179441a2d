//! A rig behind a file exchange: the way a lab's controller plays drive files. Each play writes
//! the drive into the outbox as `drive_NNN.<ext>`, waits for `response_NNN.<ext>` in the inbox,
//! checks its channels, length and rate, and reads it. A run can be resumed: a response already
//! present for an iteration is used without replaying (after checking that the drive in the
//! outbox is the one asked for).
//!
//! The exchange convention a controller can trust: a drive appears under its final name only
//! when it is complete (it is written as `.drive_NNN.<ext>.<pid>.part` and renamed; no glob for
//! `*.<ext>` matches that, and parts a killed run left are removed when the next rig starts). A
//! response is taken only when it is complete: the file has stopped changing for two polls (a
//! controller that writes it under another name and renames it is never caught mid-write),
//! parses fully (a CSV ends with its line break, so a number cut short cannot pass), and holds
//! exactly the response channels and the drive's sample count at the rig's rate; otherwise the
//! rig keeps waiting, and the timeout's error names the file and what was missing.

use super::Channels;
use super::{Rig, RigError};
use crate::io::{read, read_path, write_path, FileDigest, ReadOptions, WriteOptions};
use crate::signal::Signals;
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// The exchange format.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Exchange {
    /// RPC III (`.drv` drives, `.rsp` responses), int16 as controllers expect.
    Rpc,
    /// CSV (exact round trip).
    Csv,
    /// 32-bit float WAV.
    Wav,
}

impl Exchange {
    /// The drive and response file extensions.
    pub(super) fn extensions(self) -> (&'static str, &'static str) {
        match self {
            Exchange::Rpc => ("drv", "rsp"),
            Exchange::Csv => ("csv", "csv"),
            Exchange::Wav => ("wav", "wav"),
        }
    }
}

/// Receives every exchange file: its path, whether it was written (else read), and its digest.
pub type Recorder = Box<dyn Fn(&std::path::Path, bool, &FileDigest)>;

/// The file-exchange rig.
pub struct FilesRig {
    /// Where drives are written.
    pub outbox: PathBuf,
    /// Where responses are expected.
    pub inbox: PathBuf,
    /// The format.
    pub format: Exchange,
    /// How long to wait for a response.
    pub timeout: Duration,
    /// How often to look.
    pub poll: Duration,
    /// Drive channels (names, units).
    pub inputs: Channels,
    /// Response channels (names, units; a response file without names of its own is named so).
    pub outputs: Channels,
    /// Sampling frequency, Hz.
    pub fs: f64,
    /// The next play's number.
    pub next: usize,
    /// What happened besides plain plays (resumed responses).
    pub events: Vec<String>,
    /// Told of every drive written and response read (provenance).
    pub record: Recorder,
}

impl FilesRig {
    fn paths(&self, k: usize) -> (PathBuf, PathBuf) {
        let (d, r) = self.format.extensions();
        (
            self.outbox.join(format!("drive_{k:03}.{d}")),
            self.inbox.join(format!("response_{k:03}.{r}")),
        )
    }
}

/// Whether the drive file at `path` holds `drive` as the format stores it (int16 RPC quantises
/// to max |x| / 32752, float32 WAV to about 1e-6 of full scale, CSV is exact): how a drive found
/// in an outbox, or left by a killed attempt, is compared with the one asked for.
pub(super) fn same_drive(
    format: Exchange,
    path: &std::path::Path,
    drive: &Signals,
) -> Result<bool, RigError> {
    let old = read(path).map_err(|e| RigError::new(e.to_string()))?;
    if old.channels() != drive.channels() || old.len() < drive.len() {
        return Ok(false);
    }
    let peak = drive.max_abs().iter().fold(0.0f64, |a, b| a.max(*b));
    let tol = match format {
        Exchange::Rpc => peak / 32752.0,
        Exchange::Wav => peak * 1e-6,
        Exchange::Csv => 0.0,
    };
    let same = old
        .iter_channels()
        .zip(drive.iter_channels())
        .all(|(a, b)| a.iter().zip(b).all(|(x, y)| (x - y).abs() <= tol));
    Ok(same)
}

/// `drive` checked against a rig taking the drives `inputs` at `fs` Hz, and named after them.
/// The opening of every exchange rig's play: the drive checked against the rig's channels and
/// rate and given its names, and the play's number (the counter moves on).
pub(super) fn next_play(
    drive: &Signals,
    inputs: &Channels,
    fs: f64,
    next: &mut usize,
) -> Result<(Signals, usize), RigError> {
    let drive = named_drive(drive, inputs, fs)?;
    let k = *next;
    *next += 1;
    Ok((drive, k))
}

/// "(2 → 3 channels at 256 Hz)", the end of an exchange rig's description.
pub(super) fn shape(inputs: &Channels, outputs: &Channels, fs: f64) -> String {
    format!("({} → {} channels at {fs} Hz)", inputs.len(), outputs.len())
}

fn named_drive(drive: &Signals, inputs: &Channels, fs: f64) -> Result<Signals, RigError> {
    if drive.channels() != inputs.len() || drive.fs() != fs {
        return Err(RigError::new(format!(
            "the rig takes {} drives ({}) at {fs} Hz, not {} channels at {} Hz",
            inputs.len(),
            inputs.names.join(", "),
            drive.channels(),
            drive.fs()
        )));
    }
    inputs.apply(drive)
}

/// The response file at `path` if it is complete: it parses fully (a CSV ends with its line
/// break), and has `outputs` channels of exactly `samples` samples at `fs`. `Err` says what is
/// missing (the caller may wait for more).
pub(super) fn complete_response(
    path: &std::path::Path,
    format: Exchange,
    outputs: &Channels,
    samples: usize,
    fs: f64,
) -> Result<(Signals, FileDigest), String> {
    if format == Exchange::Csv {
        // only the last byte: the file is read once, below
        use std::io::{Read, Seek, SeekFrom};
        let last = std::fs::File::open(path).and_then(|mut f| {
            let len = f.seek(SeekFrom::End(0))?;
            let mut b = [0u8];
            if len > 0 {
                f.seek(SeekFrom::End(-1))?;
                f.read_exact(&mut b)?;
            }
            Ok((len, b[0]))
        });
        let (len, last) = last.map_err(|e| crate::io::os_message(&e))?;
        if last != b'\n' {
            return Err(format!(
                "it ends without a line break after byte {len} (still being written?)"
            ));
        }
    }
    let (r, digest) = read_path(path, &ReadOptions::default()).map_err(|e| e.to_string())?;
    if r.channels() != outputs.len() {
        return Err(format!(
            "it has {} channels, not the rig's {} responses",
            r.channels(),
            outputs.len()
        ));
    }
    if r.len() != samples {
        return Err(format!(
            "it has {} samples, not the drive's {samples}",
            r.len()
        ));
    }
    if (r.fs() - fs).abs() > 1e-9 * fs {
        return Err(format!("it is sampled at {} Hz, not at {fs} Hz", r.fs()));
    }
    // the rig's names where the file has none of its own
    let r = if r
        .names()
        .iter()
        .enumerate()
        .all(|(i, n)| *n == crate::signal::default_name(i))
    {
        outputs.apply(&r).unwrap_or(r)
    } else {
        r
    };
    Ok((r, digest))
}

impl Rig for FilesRig {
    super::exchange_accessors!();
    fn describe(&self) -> String {
        format!(
            "file-exchange rig: drives to `{}`, responses from `{}` {}",
            self.outbox.display(),
            self.inbox.display(),
            shape(&self.inputs, &self.outputs, self.fs)
        )
    }
    fn play(&mut self, drive: &Signals) -> Result<Signals, RigError> {
        let (drive, k) = next_play(drive, &self.inputs, self.fs, &mut self.next)?;
        let (dpath, rpath) = self.paths(k);
        if dpath.exists() {
            if !same_drive(self.format, &dpath, &drive)? {
                return Err(RigError::new(format!(
                    "the outbox already holds `{}` and it is not the drive asked for now; move \
                     the old exchange files away (nothing was overwritten)",
                    dpath.display()
                )));
            }
            if rpath.exists() {
                if let Ok((r, digest)) =
                    complete_response(&rpath, self.format, &self.outputs, drive.len(), self.fs)
                {
                    (self.record)(&rpath, false, &digest);
                    self.events.push(format!(
                        "`{}` was already there: used without replaying",
                        rpath.display()
                    ));
                    return Ok(r);
                }
            }
        } else {
            let digest = write_path(&drive, &dpath, &WriteOptions::default())
                .map_err(|e| RigError::new(e.to_string()))?;
            (self.record)(&dpath, true, &digest);
        }
        let start = Instant::now();
        let mut told = 0u64;
        // (size, modification time) and how many polls in a row it has been the same
        let mut seen: Option<(u64, Option<std::time::SystemTime>)> = None;
        let mut steady = 0;
        let mut missing = "it does not exist".to_string();
        loop {
            if let Ok(meta) = std::fs::metadata(&rpath) {
                let now = (meta.len(), meta.modified().ok());
                if seen == Some(now) {
                    steady += 1;
                } else {
                    steady = 0;
                    seen = Some(now);
                }
                missing = format!("it was still changing ({} bytes)", now.0);
                if steady >= 2 && now.0 > 0 {
                    match complete_response(
                        &rpath,
                        self.format,
                        &self.outputs,
                        drive.len(),
                        self.fs,
                    ) {
                        Ok((r, digest)) => {
                            (self.record)(&rpath, false, &digest);
                            return Ok(r);
                        }
                        Err(why) => missing = why,
                    }
                }
            }
            if let Some(sig) = crate::interrupt::requested() {
                return Err(RigError::new(format!(
                    "interrupted by {sig} while waiting for `{}` ({missing}); the drive `{}` \
                     stays in the outbox: once the controller has answered it, `reverso resume` \
                     takes that response without playing the drive again",
                    rpath.display(),
                    dpath.display()
                )));
            }
            if start.elapsed() > self.timeout {
                return Err(RigError::new(format!(
                    "no complete response `{}` after {:.1} s ({missing}); the controller must \
                     answer `{}` with {} channels of {} samples at {} Hz — is it watching `{}`? \
                     (raise `timeout` if a play takes longer)",
                    rpath.display(),
                    self.timeout.as_secs_f64(),
                    dpath.display(),
                    self.outputs.len(),
                    drive.len(),
                    self.fs,
                    self.outbox.display()
                )));
            }
            // a controller plays the drive in real time: the wait is told against its length
            crate::progress::waited(
                "rig::files: waiting for the response (s of the drive)",
                start,
                drive.duration(),
                &mut told,
            );
            std::thread::sleep(self.poll);
        }
    }
}

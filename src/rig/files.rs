//! A rig behind a file exchange: the way a lab's controller plays drive files. Each play writes
//! the drive into the outbox as `drive_NNN.<ext>`, waits for `response_NNN.<ext>` in the inbox,
//! checks its channels, length and rate, and reads it. A run can be resumed: a response already
//! present for an iteration is used without replaying (after checking that the drive in the
//! outbox is the one asked for).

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
    /// Drive channel names.
    pub inputs: Vec<String>,
    /// Response channel count.
    pub outputs: usize,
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

    fn check_response(
        &self,
        r: &Signals,
        drive: &Signals,
        path: &std::path::Path,
    ) -> Result<(), RigError> {
        let bad = |what: String| {
            RigError::new(format!(
                "the response `{}` {what}; the controller must answer drive {} with {} channels \
                 of {} samples at {} Hz",
                path.display(),
                path.file_name()
                    .map_or(String::new(), |n| n.to_string_lossy().into_owned()),
                self.outputs,
                drive.len(),
                self.fs
            ))
        };
        if r.channels() != self.outputs {
            return Err(bad(format!("has {} channels", r.channels())));
        }
        if r.len() < drive.len() {
            return Err(bad(format!("has {} samples", r.len())));
        }
        if (r.fs() - self.fs).abs() > 1e-9 * self.fs {
            return Err(bad(format!("is sampled at {} Hz", r.fs())));
        }
        Ok(())
    }

    /// The drive as the file format stores it (int16 RPC quantises): the tolerance for
    /// comparing a drive found in the outbox with the one asked for.
    fn tolerance(&self, drive: &Signals) -> f64 {
        match self.format {
            Exchange::Rpc => drive.max_abs().iter().fold(0.0f64, |a, b| a.max(*b)) / 32752.0,
            Exchange::Wav => drive.max_abs().iter().fold(0.0f64, |a, b| a.max(*b)) * 1e-6,
            Exchange::Csv => 0.0,
        }
    }

    fn same_drive(&self, path: &std::path::Path, drive: &Signals) -> Result<bool, RigError> {
        let old = read(path).map_err(|e| RigError::new(e.to_string()))?;
        if old.channels() != drive.channels() || old.len() < drive.len() {
            return Ok(false);
        }
        let tol = self.tolerance(drive);
        let same = old
            .iter_channels()
            .zip(drive.iter_channels())
            .all(|(a, b)| a.iter().zip(b).all(|(x, y)| (x - y).abs() <= tol));
        Ok(same)
    }
}

/// `drive` checked against a rig taking the drives `inputs` at `fs` Hz, and renamed to them.
pub(super) fn named_drive(
    drive: &Signals,
    inputs: &[String],
    fs: f64,
) -> Result<Signals, RigError> {
    if drive.channels() != inputs.len() || drive.fs() != fs {
        return Err(RigError::new(format!(
            "the rig takes {} drives at {fs} Hz, not {} channels at {} Hz",
            inputs.len(),
            drive.channels(),
            drive.fs()
        )));
    }
    drive
        .with_names(inputs.to_vec())
        .map_err(|e| RigError::new(e.to_string()))
}

/// A response cut to the drive's `n` samples (controllers may record a few more).
pub(super) fn trimmed(r: Signals, n: usize) -> Result<Signals, RigError> {
    if r.len() == n {
        return Ok(r);
    }
    r.slice_samples(0, n)
        .map_err(|e| RigError::new(e.to_string()))
}

impl Rig for FilesRig {
    fn describe(&self) -> String {
        format!(
            "file-exchange rig: drives to `{}`, responses from `{}` ({} → {} channels at {} Hz)",
            self.outbox.display(),
            self.inbox.display(),
            self.inputs.len(),
            self.outputs,
            self.fs
        )
    }
    fn inputs(&self) -> usize {
        self.inputs.len()
    }
    fn outputs(&self) -> usize {
        self.outputs
    }
    fn fs(&self) -> f64 {
        self.fs
    }
    fn play(&mut self, drive: &Signals) -> Result<Signals, RigError> {
        let drive = named_drive(drive, &self.inputs, self.fs)?;
        let k = self.next;
        self.next += 1;
        let (dpath, rpath) = self.paths(k);
        if dpath.exists() {
            if !self.same_drive(&dpath, &drive)? {
                return Err(RigError::new(format!(
                    "the outbox already holds `{}` and it is not the drive asked for now; move \
                     the old exchange files away (nothing was overwritten)",
                    dpath.display()
                )));
            }
            if rpath.exists() {
                let (r, digest) = read_path(&rpath, &ReadOptions::default())
                    .map_err(|e| RigError::new(e.to_string()))?;
                (self.record)(&rpath, false, &digest);
                self.check_response(&r, &drive, &rpath)?;
                self.events.push(format!(
                    "`{}` was already there: used without replaying",
                    rpath.display()
                ));
                return trimmed(r, drive.len());
            }
        } else {
            let digest = write_path(&drive, &dpath, &WriteOptions::default())
                .map_err(|e| RigError::new(e.to_string()))?;
            (self.record)(&dpath, true, &digest);
        }
        let start = Instant::now();
        let mut last_size = None;
        loop {
            if let Ok(meta) = std::fs::metadata(&rpath) {
                let size = meta.len();
                // read once the file has stopped growing for one poll
                if last_size == Some(size) && size > 0 {
                    let (r, digest) = read_path(&rpath, &ReadOptions::default())
                        .map_err(|e| RigError::new(e.to_string()))?;
                    (self.record)(&rpath, false, &digest);
                    self.check_response(&r, &drive, &rpath)?;
                    return trimmed(r, drive.len());
                }
                last_size = Some(size);
            }
            if start.elapsed() > self.timeout {
                return Err(RigError::new(format!(
                    "no response `{}` after {:.1} s; is the controller watching `{}`? (raise \
                     `timeout` if a play takes longer)",
                    rpath.display(),
                    self.timeout.as_secs_f64(),
                    self.outbox.display()
                )));
            }
            std::thread::sleep(self.poll);
        }
    }
}

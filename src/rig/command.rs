//! A rig that is an external program — a co-simulation, or a controller's command-line player:
//! each play writes the drive to a file, runs the program with `{drive}`, `{response}` and
//! `{iteration}` substituted into its arguments, and reads the response file it wrote. The
//! program's standard error goes to a log callback (the run log); a non-zero exit, a timeout, or a
//! missing or invalid response is an error that says which.

use super::files::{named_drive, trimmed, Exchange};
use super::{Rig, RigError};
use crate::io::{read, write_path, WriteOptions};
use crate::signal::Signals;
use std::io::Read;
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// The external-program rig.
pub struct CommandRig {
    /// The program (already granted).
    pub program: PathBuf,
    /// Its arguments, with `{drive}`, `{response}`, `{iteration}` placeholders.
    pub args: Vec<String>,
    /// Where the exchange files go (the run folder).
    pub dir: PathBuf,
    /// The file format.
    pub format: Exchange,
    /// Drive channel names.
    pub inputs: Vec<String>,
    /// Response channel count.
    pub outputs: usize,
    /// Sampling frequency, Hz.
    pub fs: f64,
    /// Longest a play may take.
    pub timeout: Duration,
    /// The next play's number.
    pub next: usize,
    /// Receives the program's standard error, line by line.
    pub log: Box<dyn Fn(&str)>,
}

impl Rig for CommandRig {
    fn describe(&self) -> String {
        format!(
            "program rig: `{}` ({} → {} channels at {} Hz)",
            self.program.display(),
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
        let ext = self.format.extensions();
        let dpath = self.dir.join(format!("rig_drive_{k:03}.{}", ext.0));
        let rpath = self.dir.join(format!("rig_response_{k:03}.{}", ext.1));
        write_path(&drive, &dpath, &WriteOptions::default())
            .map_err(|e| RigError::new(e.to_string()))?;
        let args: Vec<String> = self
            .args
            .iter()
            .map(|a| {
                a.replace("{drive}", &dpath.display().to_string())
                    .replace("{response}", &rpath.display().to_string())
                    .replace("{iteration}", &k.to_string())
            })
            .collect();
        let name = self.program.display().to_string();
        let mut child = Command::new(&self.program)
            .args(&args)
            .current_dir(&self.dir)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|e| RigError::new(format!("cannot start `{name}`: {e}")))?;
        let mut stderr = child.stderr.take();
        let reader = std::thread::spawn(move || {
            let mut s = String::new();
            if let Some(e) = stderr.as_mut() {
                let _ = e.read_to_string(&mut s);
            }
            s
        });
        let start = Instant::now();
        let status = loop {
            match child.try_wait() {
                Ok(Some(st)) => break st,
                Ok(None) if start.elapsed() > self.timeout => {
                    let _ = child.kill();
                    let _ = child.wait();
                    return Err(RigError::new(format!(
                        "`{name}` did not finish within {:.1} s for play {k} and was stopped; \
                         raise `timeout` if a play takes longer",
                        self.timeout.as_secs_f64()
                    )));
                }
                Ok(None) => std::thread::sleep(Duration::from_millis(5)),
                Err(e) => return Err(RigError::new(format!("waiting for `{name}`: {e}"))),
            }
        };
        let err_text = reader.join().unwrap_or_default();
        for line in err_text.lines() {
            (self.log)(line);
        }
        if !status.success() {
            let tail: Vec<&str> = err_text.lines().rev().take(5).collect();
            return Err(RigError::new(format!(
                "`{name}` failed for play {k} ({status}){}",
                if tail.is_empty() {
                    String::new()
                } else {
                    format!(
                        "; its last words: {}",
                        tail.into_iter().rev().collect::<Vec<_>>().join(" | ")
                    )
                }
            )));
        }
        if !rpath.exists() {
            return Err(RigError::new(format!(
                "`{name}` finished but wrote no response `{}`; its arguments were {args:?}",
                rpath.display()
            )));
        }
        let r =
            read(&rpath).map_err(|e| RigError::new(format!("the response of `{name}`: {e}")))?;
        if r.channels() != self.outputs
            || r.len() < drive.len()
            || (r.fs() - self.fs).abs() > 1e-9 * self.fs
        {
            return Err(RigError::new(format!(
                "the response `{}` of `{name}` has {} channels of {} samples at {} Hz; expected \
                 {} channels of {} samples at {} Hz",
                rpath.display(),
                r.channels(),
                r.len(),
                r.fs(),
                self.outputs,
                drive.len(),
                self.fs
            )));
        }
        trimmed(r, drive.len())
    }
}

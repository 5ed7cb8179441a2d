//! A rig that is an external program — a co-simulation, or a controller's command-line player:
//! each play writes the drive to a file, runs the program with `{drive}`, `{response}` and
//! `{iteration}` substituted into its arguments, and reads the response file it wrote. The
//! program's standard error goes to a log callback (the run log); a non-zero exit, a timeout, or a
//! missing, incomplete or invalid response is an error that says which.
//!
//! The program runs in a process group of its own; on a timeout the whole group is ended (the
//! program and every child it started), so nothing keeps driving the rig after reverso has let
//! go. On Ctrl-C or SIGTERM during a play (`crate::interrupt`) the program is, as the rig was
//! configured, left to finish its play (which is then journaled) or sent SIGTERM with a grace
//! before SIGKILL (the play is then not recorded, its response kept as `interrupted_…`, and a
//! resumed run plays it again). The rigs of one run name their files apart (`stem`: `rig`,
//! `rig2`, …). When a run was killed during a play, the program may still finish it: a resumed
//! run finds that play's drive file (`rig_drive_NNN`) and the program's process group
//! (`.rig_play_NNN.pid`), waits for the group
//! to end, and takes the response the program wrote, so that a crash does not cost the play.
//! Every program is started with `REVERSO_PLAY=<its response file>` in its environment, which
//! its children inherit: a run killed in the instant between starting the program and writing
//! the group file still leaves the program findable (through `/proc`), so the resumed run waits
//! for it instead of playing the same drive a second time beside it.

use super::files::{complete_response, next_play, same_drive, shape, Exchange};
use super::{Channels, Rig, RigError};
use crate::io::{process_alive, write_path, WriteOptions};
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
    /// Drive channels (names, units).
    pub inputs: Channels,
    /// Response channels (names, units).
    pub outputs: Channels,
    /// Sampling frequency, Hz.
    pub fs: f64,
    /// Longest a play may take.
    pub timeout: Duration,
    /// The next play's number.
    pub next: usize,
    /// Receives the program's standard error, line by line.
    pub log: Box<dyn Fn(&str)>,
    /// What happened besides plain plays (a killed run's play taken over).
    pub events: Vec<String>,
    /// How this rig's exchange files begin (`rig`, then `rig2`, `rig3`… for further program
    /// rigs of one run): `<stem>_drive_NNN`, `<stem>_response_NNN`, `.<stem>_play_NNN.pid`.
    pub stem: String,
    /// On Ctrl-C/SIGTERM during a play: let the program finish its play (true; the play is
    /// journaled and the run stops after it) or stop it (false: SIGTERM to its group, SIGKILL
    /// after `grace`; the play is not recorded and a resumed run plays it again).
    pub finish_on_interrupt: bool,
    /// How long a program being stopped has, after SIGTERM, before SIGKILL.
    pub grace: Duration,
    /// The response file of the last play (`Rig::recorded_response`).
    pub last_response: Option<PathBuf>,
}

/// Ends process group `pgid`: SIGTERM, then SIGKILL to what is left after `grace`.
pub fn end_group(pgid: i32, grace: Duration) {
    if pgid <= 0 {
        return;
    }
    #[cfg(unix)]
    unsafe {
        // SAFETY: kill(2) with a negative pid signals the process group; no memory is touched.
        libc::kill(-pgid, libc::SIGTERM);
    }
    let start = Instant::now();
    while group_alive(pgid) && start.elapsed() < grace {
        std::thread::sleep(Duration::from_millis(10));
    }
    #[cfg(unix)]
    unsafe {
        // SAFETY: as above.
        libc::kill(-pgid, libc::SIGKILL);
    }
}

/// Whether any process of group `pgid` is left (zombies do not count).
pub fn group_alive(pgid: i32) -> bool {
    #[cfg(unix)]
    {
        // SAFETY: signal 0 only checks that the group exists.
        let exists = unsafe { libc::kill(-pgid, 0) } == 0;
        if !exists {
            return false;
        }
        // a group of zombies only: ended (Linux tells through /proc)
        let Ok(rd) = std::fs::read_dir("/proc") else {
            return true;
        };
        for e in rd.flatten() {
            let Some(pid) = e.file_name().to_str().and_then(|p| p.parse::<u32>().ok()) else {
                continue;
            };
            let Ok(stat) = std::fs::read_to_string(e.path().join("stat")) else {
                continue;
            };
            // fields after the command: state ppid pgrp
            let rest: Vec<&str> = stat
                .rsplit_once(')')
                .map_or("", |(_, r)| r)
                .split_whitespace()
                .collect();
            if rest.len() > 2 && rest[2].parse::<i32>().ok() == Some(pgid) && process_alive(pid) {
                return true;
            }
        }
        false
    }
    #[cfg(not(unix))]
    {
        let _ = pgid;
        false
    }
}

/// The response file as the play's marker names it: canonical, so that a run resumed through
/// another spelling of its folder finds the programs the killed attempt started.
fn marked_path(response: &std::path::Path) -> PathBuf {
    match (response.parent(), response.file_name()) {
        (Some(dir), Some(name)) => std::fs::canonicalize(dir)
            .map(|d| d.join(name))
            .unwrap_or_else(|_| response.to_path_buf()),
        _ => response.to_path_buf(),
    }
}

/// The environment entry that marks the processes of play `response` (see the module header).
fn play_marker(response: &std::path::Path) -> Vec<u8> {
    let mut m = PLAY_ENV.as_bytes().to_vec();
    m.push(b'=');
    m.extend_from_slice(marked_path(response).as_os_str().as_encoded_bytes());
    m
}

/// The environment variable that names a play's response file in its program's environment.
const PLAY_ENV: &str = "REVERSO_PLAY";

/// The live processes (not zombies) whose environment holds `marker` exactly, as one
/// `NAME=value` entry. Linux tells through `/proc/<pid>/environ`; elsewhere none are found.
fn marked_processes(marker: &[u8]) -> Vec<u32> {
    let Ok(rd) = std::fs::read_dir("/proc") else {
        return Vec::new();
    };
    let mut found = Vec::new();
    for e in rd.flatten() {
        let Some(pid) = e.file_name().to_str().and_then(|p| p.parse::<u32>().ok()) else {
            continue;
        };
        let Ok(env) = std::fs::read(e.path().join("environ")) else {
            continue;
        };
        if env.split(|&b| b == 0).any(|entry| entry == marker) && process_alive(pid) {
            found.push(pid);
        }
    }
    found
}

impl CommandRig {
    fn paths(&self, k: usize) -> (PathBuf, PathBuf, PathBuf) {
        let ext = self.format.extensions();
        (
            self.dir
                .join(format!("{}_drive_{k:03}.{}", self.stem, ext.0)),
            self.dir
                .join(format!("{}_response_{k:03}.{}", self.stem, ext.1)),
            self.dir.join(format!(".{}_play_{k:03}.pid", self.stem)),
        )
    }

    /// A play a killed run left unfinished: its drive is there and is this drive. Waits for the
    /// program's group to end and returns its response when it wrote a complete one; otherwise
    /// the leftovers are removed and the play is played.
    fn take_over(&mut self, k: usize, drive: &Signals) -> Result<Option<Signals>, RigError> {
        let (dpath, rpath, pidfile) = self.paths(k);
        if !dpath.exists() {
            return Ok(None);
        }
        if !same_drive(self.format, &dpath, drive).unwrap_or(false) {
            return Err(RigError::new(format!(
                "`{}` is left from an earlier attempt and is not the drive asked for now; the \
                 script or its inputs changed — start a new run (nothing was played)",
                dpath.display()
            )));
        }
        // the program of that play, and whatever it started, may still be writing the response:
        // its group when the group file was written, its marked processes in any case
        let pgid = std::fs::read_to_string(&pidfile)
            .ok()
            .and_then(|t| t.trim().parse::<i32>().ok());
        let marker = play_marker(&rpath);
        let start = Instant::now();
        loop {
            let group = pgid.is_some_and(group_alive);
            let marked = marked_processes(&marker);
            if !group && marked.is_empty() {
                break;
            }
            if start.elapsed() > self.timeout {
                if let Some(g) = pgid {
                    end_group(g, Duration::from_secs(2));
                }
                for pid in marked {
                    #[cfg(unix)]
                    unsafe {
                        // SAFETY: kill(2) on one process; no memory is touched.
                        libc::kill(pid as i32, libc::SIGKILL);
                    }
                }
                break;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let taken = complete_response(&rpath, self.format, &self.outputs, drive.len(), self.fs);
        let _ = std::fs::remove_file(&pidfile);
        match taken {
            Ok((r, _)) => {
                self.last_response = Some(rpath.clone());
                self.events.push(format!(
                    "play {k} was under way when the earlier attempt was killed; the program \
                     finished it and its response `{}` is used (not played again)",
                    rpath.display()
                ));
                Ok(Some(r))
            }
            Err(_) => {
                let _ = std::fs::remove_file(&rpath);
                let _ = std::fs::remove_file(&dpath);
                Ok(None)
            }
        }
    }
}

impl Rig for CommandRig {
    super::exchange_accessors!();
    fn recorded_response(&self) -> Option<PathBuf> {
        self.last_response.clone()
    }
    /// CSV drives are written in shortest round-trip form: read back bit for bit.
    fn keeps_drives(&self) -> bool {
        self.format == Exchange::Csv
    }
    fn recorded_drive(&self) -> Option<PathBuf> {
        let k = self.next.checked_sub(1)?;
        let (drive, _, _) = self.paths(k);
        (self.keeps_drives() && self.last_response.is_some() && drive.is_file()).then_some(drive)
    }
    fn describe(&self) -> String {
        format!(
            "program rig: `{}` {}",
            self.program.display(),
            shape(&self.inputs, &self.outputs, self.fs)
        )
    }
    fn play(&mut self, drive: &Signals) -> Result<Signals, RigError> {
        self.last_response = None;
        let (drive, k) = next_play(drive, &self.inputs, self.fs, &mut self.next)?;
        if let Some(r) = self.take_over(k, &drive)? {
            return Ok(r);
        }
        let (dpath, rpath, pidfile) = self.paths(k);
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
        crate::interrupt::install();
        let mut cmd = Command::new(&self.program);
        cmd.args(&args)
            .env(PLAY_ENV, marked_path(&rpath))
            .current_dir(&self.dir)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped());
        #[cfg(unix)]
        {
            use std::os::unix::process::CommandExt;
            cmd.process_group(0);
        }
        let mut child = cmd
            .spawn()
            .map_err(|e| RigError::new(format!("cannot start `{name}`: {e}")))?;
        let pgid = child.id() as i32;
        crate::interrupt::set_playing(pgid, !self.finish_on_interrupt);
        let _ = std::fs::write(&pidfile, pgid.to_string());
        let mut stderr = child.stderr.take();
        let reader = std::thread::spawn(move || {
            let mut s = String::new();
            if let Some(e) = stderr.as_mut() {
                let _ = e.read_to_string(&mut s);
            }
            s
        });
        let start = Instant::now();
        let mut told = 0u64;
        // when the operator asked to stop and the program is being stopped: since when
        let mut stopping: Option<(Instant, &'static str)> = None;
        let status = loop {
            crate::progress::waited(
                "rig::command play (s of the drive)",
                start,
                drive.duration(),
                &mut told,
            );
            if let (Some(sig), None, false) = (
                crate::interrupt::requested(),
                stopping,
                self.finish_on_interrupt,
            ) {
                // the handler sent SIGTERM if the group was known then; again, in case not
                #[cfg(unix)]
                unsafe {
                    // SAFETY: kill(2) with a negative pid signals the process group.
                    libc::kill(-pgid, libc::SIGTERM);
                }
                stopping = Some((Instant::now(), sig));
            }
            match child.try_wait() {
                Ok(Some(st)) => break st,
                Ok(None) if stopping.is_some_and(|(t, _)| t.elapsed() > self.grace) => {
                    end_group(pgid, Duration::ZERO);
                }
                Ok(None) if start.elapsed() > self.timeout => {
                    end_group(pgid, Duration::from_secs(2));
                    let _ = child.wait();
                    crate::interrupt::set_playing(0, true);
                    let _ = std::fs::remove_file(&pidfile);
                    return Err(RigError::new(format!(
                        "`{name}` did not finish within {:.1} s for play {k}; it was stopped with \
                         every process it had started; raise `timeout` if a play takes longer",
                        self.timeout.as_secs_f64()
                    )));
                }
                Ok(None) => std::thread::sleep(Duration::from_millis(5)),
                Err(e) => {
                    end_group(pgid, Duration::from_secs(2));
                    crate::interrupt::set_playing(0, true);
                    return Err(RigError::new(format!("waiting for `{name}`: {e}")));
                }
            }
        };
        // what the program left running must not outlive its play
        if group_alive(pgid) {
            end_group(pgid, Duration::from_secs(2));
        }
        crate::interrupt::set_playing(0, true);
        let _ = std::fs::remove_file(&pidfile);
        if let Some((_, sig)) = stopping {
            // a play stopped part way is no play: whatever response it left is kept under a
            // name no resumed run takes for this play's, and the play is played again
            let kept = self.dir.join(format!(
                "interrupted_{}",
                rpath
                    .file_name()
                    .map_or_else(String::new, |n| n.to_string_lossy().to_string())
            ));
            let _ = std::fs::rename(&rpath, &kept);
            let _ = std::fs::remove_file(&dpath);
            for line in reader.join().unwrap_or_default().lines() {
                (self.log)(line);
            }
            return Err(RigError::new(format!(
                "interrupted by {sig} during play {k}: `{name}` was stopped ({status}); the play \
                 is not recorded, and `reverso resume` plays it again"
            )));
        }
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
        self.last_response = None;
        complete_response(&rpath, self.format, &self.outputs, drive.len(), self.fs)
            .map(|(r, _)| {
                self.last_response = Some(rpath.clone());
                r
            })
            .map_err(|why| {
                RigError::new(format!(
                    "the response `{}` of `{name}` is not complete: {why}; the program must \
                     answer with {} channels of {} samples at {} Hz",
                    rpath.display(),
                    self.outputs.len(),
                    drive.len(),
                    self.fs
                ))
            })
    }
}

#[cfg(all(test, unix))]
mod tests {
    use super::*;

    /// A program that starts a child and never finishes: on the timeout both are gone.
    #[test]
    fn a_timed_out_programs_children_are_gone() {
        let d = tempfile::tempdir().unwrap();
        let script = d.path().join("hang.sh");
        let child_pid = d.path().join("child.pid");
        std::fs::write(
            &script,
            format!(
                "#!/bin/sh\nsleep 300 &\necho $! > {}\nsleep 300\n",
                child_pid.display()
            ),
        )
        .unwrap();
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&script, std::fs::Permissions::from_mode(0o755)).unwrap();
        let mut rig = CommandRig {
            program: script,
            args: vec!["{drive}".into(), "{response}".into()],
            dir: d.path().to_path_buf(),
            format: Exchange::Csv,
            inputs: Channels::numbered("drive", 1),
            outputs: Channels::numbered("ch", 1),
            fs: 10.0,
            timeout: Duration::from_millis(700),
            next: 0,
            log: Box::new(|_| {}),
            events: Vec::new(),
            stem: "rig".into(),
            finish_on_interrupt: false,
            grace: Duration::from_secs(2),
            last_response: None,
        };
        let drive = Signals::from_channels(10.0, vec![vec![0.0; 5]], None).unwrap();
        let e = rig.play(&drive).unwrap_err();
        assert!(e.message.contains("did not finish within 0.7 s"), "{e}");
        let pid: u32 = std::fs::read_to_string(&child_pid)
            .unwrap()
            .trim()
            .parse()
            .unwrap();
        let start = Instant::now();
        while process_alive(pid) && start.elapsed() < Duration::from_secs(5) {
            std::thread::sleep(Duration::from_millis(20));
        }
        assert!(!process_alive(pid), "the program's child {pid} still runs");
        assert!(!d.path().join(".rig_play_000.pid").exists());
    }

    /// A quantised drive left by a killed attempt is compared within its format's resolution:
    /// the same drive is taken over (here: played, since no response was left), another is
    /// refused before anything is played.
    #[test]
    fn a_left_rpc_drive_is_compared_within_its_quantisation() {
        let d = tempfile::tempdir().unwrap();
        let log = d.path().join("ran");
        let script = d.path().join("copy.sh");
        std::fs::write(
            &script,
            format!("#!/bin/sh\ntouch {}\ncp \"$1\" \"$2\"\n", log.display()),
        )
        .unwrap();
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&script, std::fs::Permissions::from_mode(0o755)).unwrap();
        let rig = |dir: &std::path::Path| CommandRig {
            program: script.clone(),
            args: vec!["{drive}".into(), "{response}".into()],
            dir: dir.to_path_buf(),
            format: Exchange::Rpc,
            inputs: Channels::numbered("drive", 1),
            outputs: Channels::numbered("drive", 1),
            fs: 64.0,
            timeout: Duration::from_secs(20),
            next: 0,
            log: Box::new(|_| {}),
            events: Vec::new(),
            stem: "rig".into(),
            finish_on_interrupt: false,
            grace: Duration::from_secs(2),
            last_response: None,
        };
        let x: Vec<f64> = (0..256).map(|k| (k as f64 * 0.1).sin() * 3.0).collect();
        let drive = Signals::from_channels(64.0, vec![x], None).unwrap();
        let left = d.path().join("rig_drive_000.drv");
        write_path(&drive.scale(1.01).unwrap(), &left, &WriteOptions::default()).unwrap();
        let e = rig(d.path()).play(&drive).unwrap_err();
        assert!(e.message.contains("left from an earlier attempt"), "{e}");
        assert!(!log.exists(), "the program ran");
        std::fs::remove_file(&left).unwrap();
        write_path(&drive, &left, &WriteOptions::default()).unwrap();
        let y = rig(d.path()).play(&drive).unwrap();
        assert!(log.exists());
        let step = 3.0 / 32752.0;
        assert!(y
            .channel(0)
            .iter()
            .zip(drive.channel(0))
            .all(|(a, b)| (a - b).abs() <= step));
    }

    /// A run killed between starting the program and writing its group file: the program runs
    /// on, unknown to the group file. The resumed play finds it by its marker, waits for it and
    /// takes its response; the program is not started a second time.
    #[test]
    fn a_program_started_just_before_the_kill_is_waited_for_not_played_again() {
        let d = tempfile::tempdir().unwrap();
        let log = d.path().join("runs.log");
        let script = d.path().join("slow_copy.sh");
        std::fs::write(
            &script,
            format!(
                "#!/bin/sh\necho run >> {}\nsleep 0.6\ncp \"$1\" \"$2.part\"\nmv \"$2.part\" \"$2\"\n",
                log.display()
            ),
        )
        .unwrap();
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&script, std::fs::Permissions::from_mode(0o755)).unwrap();
        let mut rig = CommandRig {
            program: script.clone(),
            args: vec!["{drive}".into(), "{response}".into()],
            dir: d.path().to_path_buf(),
            format: Exchange::Csv,
            inputs: Channels::numbered("ch", 1),
            outputs: Channels::numbered("ch", 1),
            fs: 16.0,
            timeout: Duration::from_secs(20),
            next: 0,
            log: Box::new(|_| {}),
            events: Vec::new(),
            stem: "rig".into(),
            finish_on_interrupt: false,
            grace: Duration::from_secs(2),
            last_response: None,
        };
        let x: Vec<f64> = (0..64).map(|k| (k as f64 * 0.3).sin()).collect();
        let drive = Signals::from_channels(16.0, vec![x], None).unwrap();
        let (dpath, rpath, pidfile) = rig.paths(0);
        write_path(&drive, &dpath, &WriteOptions::default()).unwrap();
        // the killed attempt's program: started, marked, and no group file written
        let mut orphan = Command::new(&script)
            .args([&dpath, &rpath])
            .env(PLAY_ENV, marked_path(&rpath))
            .spawn()
            .unwrap();
        while !log.exists() {
            std::thread::sleep(Duration::from_millis(5));
        }
        assert!(!pidfile.exists());
        let y = rig.play(&drive).unwrap();
        let _ = orphan.wait();
        let runs = std::fs::read_to_string(&log).unwrap();
        assert_eq!(runs.lines().count(), 1, "the program ran again: {runs}");
        assert!(
            rig.events[0].contains("not played again"),
            "{:?}",
            rig.events
        );
        assert_eq!(y.len(), 64);
        assert!(y
            .channel(0)
            .iter()
            .zip(drive.channel(0))
            .all(|(a, b)| (a - b).abs() < 1e-9));
    }
}

//! A mock rig controller: what a lab's controller does with Reverso's drive files, on a virtual
//! rig, so that `rig::files` and `rig::command` can be tried end to end without hydraulics.
//!
//! Watch mode — plays every `drive_NNN.<ext>` that appears in OUTBOX and writes
//! `response_NNN.<ext>` into INBOX (RPC III `.drv` → `.rsp`, or `.csv`, `.wav`), until
//! `stop` appears in OUTBOX or the timeout passes:
//!
//!     cargo run --release --example mock_controller -- watch OUTBOX INBOX [RIG] [TIMEOUT_S]
//!
//! Once mode — one drive file in, one response file out (an external simulator for
//! `rig::command`, with `args: ["once", "{drive}", "{response}", "suspension3"]`):
//!
//!     cargo run --release --example mock_controller -- once DRIVE RESPONSE [RIG]
//!
//! RIG is a preset (spring_tester, suspension3 — the default —, vehicle4, chassis5).

use reverso::io::{read_path, write, ReadOptions};
use reverso::rig::presets::preset;
use reverso::rig::Rig;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::{Duration, Instant};

fn play(rig: &mut dyn Rig, drive: &Path, response: &Path) -> Result<(), String> {
    let (d, _) = read_path(drive, &ReadOptions::default()).map_err(|e| e.to_string())?;
    let y = rig.play(&d).map_err(|e| e.to_string())?;
    write(&y, response).map_err(|e| e.to_string())?;
    Ok(())
}

/// `drive_NNN.drv` → `response_NNN.rsp`; csv and wav keep their extension.
fn response_name(drive: &Path) -> Option<String> {
    let name = drive.file_name()?.to_str()?;
    let rest = name.strip_prefix("drive_")?;
    let (num, ext) = rest.split_once('.')?;
    let ext = if ext == "drv" { "rsp" } else { ext };
    Some(format!("response_{num}.{ext}"))
}

fn watch(rig: &mut dyn Rig, outbox: &Path, inbox: &Path, timeout: f64) -> Result<usize, String> {
    let start = Instant::now();
    let mut played = 0;
    loop {
        if outbox.join("stop").exists() {
            return Ok(played);
        }
        if start.elapsed().as_secs_f64() > timeout {
            return Err(format!(
                "no `stop` in {} after {timeout} s",
                outbox.display()
            ));
        }
        let mut drives: Vec<PathBuf> = std::fs::read_dir(outbox)
            .map_err(|e| format!("{}: {e}", outbox.display()))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| response_name(p).is_some())
            .collect();
        drives.sort();
        for d in drives {
            let Some(name) = response_name(&d) else {
                continue;
            };
            let out = inbox.join(name);
            if out.exists() {
                continue;
            }
            // a drive still being written has no final name yet: the writer renames it into place
            play(rig, &d, &out)?;
            played += 1;
            eprintln!("played {} → {}", d.display(), out.display());
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let usage =
        "usage: mock_controller watch OUTBOX INBOX [RIG] [TIMEOUT_S] | once DRIVE RESPONSE [RIG]";
    let rig_name = |i: usize| args.get(i).map(String::as_str).unwrap_or("suspension3");
    let result = match args.first().map(String::as_str) {
        Some("watch") if args.len() >= 3 => preset(rig_name(3))
            .map_err(|e| e.to_string())
            .and_then(|mut rig| {
                let timeout = args.get(4).and_then(|t| t.parse().ok()).unwrap_or(600.0);
                watch(&mut rig, Path::new(&args[1]), Path::new(&args[2]), timeout)
                    .map(|n| eprintln!("stopped after {n} plays"))
            }),
        Some("once") if args.len() >= 3 => preset(rig_name(3))
            .map_err(|e| e.to_string())
            .and_then(|mut rig| play(&mut rig, Path::new(&args[1]), Path::new(&args[2]))),
        _ => Err(usage.to_string()),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("mock_controller: {e}");
            ExitCode::from(2)
        }
    }
}

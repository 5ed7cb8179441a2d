//! Stops the operator asks for: SIGINT (Ctrl-C) and SIGTERM. The first signal is recorded, not
//! obeyed at once: the play under way ends cleanly (a `rig::command` program is sent SIGTERM or
//! left to finish its play, as its rig was configured; a file-exchange rig stops waiting), the
//! journal keeps every play that was completed, and nothing new is started — every native call
//! and every play checks `check` first. The run then ends as "interrupted", and `reverso resume`
//! goes on from the last play. A second signal ends the process at once (the journal is still
//! valid: it is written whole and synced play by play).

use std::sync::atomic::{AtomicBool, AtomicI32, Ordering};

/// The first stop signal received (0: none).
static SIGNAL: AtomicI32 = AtomicI32::new(0);
/// The process group of the external program playing now (0: none).
static PLAYING: AtomicI32 = AtomicI32::new(0);
/// Whether the program playing now is stopped (SIGTERM to its group) on the first signal, or
/// left to finish its play.
static STOP_PROGRAM: AtomicBool = AtomicBool::new(true);

#[cfg(unix)]
extern "C" fn on_signal(sig: libc::c_int) {
    let first = SIGNAL
        .compare_exchange(0, sig, Ordering::SeqCst, Ordering::SeqCst)
        .is_ok();
    let g = PLAYING.load(Ordering::SeqCst);
    // SAFETY: kill, signal and raise are async-signal-safe.
    unsafe {
        if first {
            if g > 0 && STOP_PROGRAM.load(Ordering::SeqCst) {
                libc::kill(-g, libc::SIGTERM);
            }
        } else {
            // asked twice: stop now, the program with us
            if g > 0 {
                libc::kill(-g, libc::SIGKILL);
            }
            libc::signal(sig, libc::SIG_DFL);
            libc::raise(sig);
        }
    }
}

/// Installs the SIGINT/SIGTERM handlers (once per process).
pub fn install() {
    #[cfg(unix)]
    {
        static ONCE: std::sync::Once = std::sync::Once::new();
        ONCE.call_once(|| unsafe {
            // SAFETY: the handler only touches atomics and calls async-signal-safe functions.
            let h = on_signal as extern "C" fn(libc::c_int) as libc::sighandler_t;
            libc::signal(libc::SIGINT, h);
            libc::signal(libc::SIGTERM, h);
        });
    }
}

/// The signal that asked the run to stop ("SIGINT", "SIGTERM"), if one did.
pub fn requested() -> Option<&'static str> {
    match SIGNAL.load(Ordering::SeqCst) {
        0 => None,
        #[cfg(unix)]
        libc::SIGTERM => Some("SIGTERM"),
        _ => Some("SIGINT"),
    }
}

/// `Err` once a stop was asked for: what was about to start was not started.
pub fn check(what: &str) -> Result<(), String> {
    match requested() {
        None => Ok(()),
        Some(sig) => Err(format!(
            "interrupted by {sig}: {what} was not started (the plays before it are in the \
             journal; `reverso resume` goes on from there)"
        )),
    }
}

/// Marks `pgid` as the group of the program playing now (0: none), and whether the first stop
/// signal stops it (`stop`) or lets it finish its play.
pub fn set_playing(pgid: i32, stop: bool) {
    STOP_PROGRAM.store(stop, Ordering::SeqCst);
    PLAYING.store(pgid, Ordering::SeqCst);
}

//! The run's budgets. Memory: one limit on the size of every allocation whose size comes from
//! user input (signal constructors, excitation, resampling, file readers), checked before the
//! allocation is made, so that an impossible request is a clear error naming the operation, the
//! size it needed and the flag (`--max-memory`) — never an abort of the whole process by the
//! allocator. Time: an optional wall-clock limit for the whole run (`--max-seconds`), checked
//! before every native call a script makes, between the plays of a drive iteration and by the
//! script engine as it runs, so that no run goes on past it; a native call already running
//! finishes first.
//!
//! The budgets are process-wide. The memory budget is by default half the physical memory, and no
//! more than 80 % of the address-space limit (`ulimit -v`) where one is set; `set` replaces it
//! (the binary's `--max-memory`). run.json records both.

use std::sync::atomic::{AtomicU64, Ordering};

/// The budget in bytes; 0 until it is set or first read.
static BUDGET: AtomicU64 = AtomicU64::new(0);

/// What the budget is when nothing else can be found out about the machine: 8 GiB.
const FALLBACK: u64 = 8 << 30;

/// A line of `/proc/meminfo` or `/proc/self/limits` as bytes.
fn proc_value(file: &str, key: &str, unit: u64) -> Option<u64> {
    let text = std::fs::read_to_string(file).ok()?;
    let line = text.lines().find(|l| l.starts_with(key))?;
    let v = line[key.len()..].split_whitespace().next()?;
    v.parse::<u64>().ok().map(|v| v.saturating_mul(unit))
}

/// The default budget: half the physical memory, at most 80 % of the address-space limit.
pub fn default_budget() -> u64 {
    let physical = proc_value("/proc/meminfo", "MemTotal:", 1024).map_or(FALLBACK, |m| m / 2);
    let address_space = proc_value("/proc/self/limits", "Max address space", 1);
    match address_space {
        Some(a) => physical.min(a / 10 * 8),
        None => physical,
    }
}

/// The budget in force, in bytes.
pub fn budget() -> u64 {
    match BUDGET.load(Ordering::Relaxed) {
        0 => {
            let b = default_budget().max(1);
            BUDGET.store(b, Ordering::Relaxed);
            b
        }
        b => b,
    }
}

/// Sets the budget (bytes, at least 1 MiB).
pub fn set(bytes: u64) {
    BUDGET.store(bytes.max(1 << 20), Ordering::Relaxed);
}

/// The run's wall-clock limit: when it started and how many seconds it may take.
static DEADLINE: std::sync::Mutex<Option<(std::time::Instant, f64)>> = std::sync::Mutex::new(None);

/// Limits the run to `seconds` of wall-clock time from now (None: no limit, the default).
pub fn set_max_seconds(seconds: Option<f64>) {
    if let Ok(mut d) = DEADLINE.lock() {
        *d = seconds.map(|s| (std::time::Instant::now(), s));
    }
}

/// The wall-clock limit in force, seconds.
pub fn max_seconds() -> Option<f64> {
    DEADLINE.lock().ok().and_then(|d| d.map(|(_, s)| s))
}

/// `Err` once the run has taken longer than its wall-clock limit (what was about to start, the
/// time taken and the flag), or once the operator asked it to stop (`interrupt`).
pub fn check_time(what: &str) -> Result<(), String> {
    // a stop asked for by the operator (Ctrl-C, SIGTERM) starts nothing more either
    crate::interrupt::check(what)?;
    match DEADLINE.lock().ok().and_then(|d| *d) {
        None => Ok(()),
        Some((since, limit)) => past(since, limit, what),
    }
}

/// `check_time` against a limit of `limit` seconds from `since`.
fn past(since: std::time::Instant, limit: f64, what: &str) -> Result<(), String> {
    let took = since.elapsed().as_secs_f64();
    if took <= limit {
        return Ok(());
    }
    Err(format!(
        "the run has taken {} s, more than its limit of {} s (--max-seconds), so {what} was not \
         started; raise the limit, or `reverso resume` the run to go on from its last play",
        crate::human::sig3(took),
        crate::human::sig3(limit)
    ))
}

/// A size in bytes for people: "512 MiB", "12.0 GiB".
pub fn human_bytes(b: u128) -> String {
    const KI: f64 = 1024.0;
    let v = b as f64;
    if v < KI * KI {
        format!("{} KiB", (v / KI).ceil())
    } else if v < KI * KI * KI {
        format!("{} MiB", crate::human::sig3(v / (KI * KI)))
    } else if v < KI.powi(4) {
        format!("{} GiB", crate::human::sig3(v / KI.powi(3)))
    } else {
        format!("{} TiB", crate::human::sig3(v / KI.powi(4)))
    }
}

/// Parses a size as the command line gives it: "512M", "8G", "1.5GiB", "2000000000" (bytes).
pub fn parse_size(text: &str) -> Result<u64, String> {
    let t = text.trim();
    let split = t
        .find(|c: char| !(c.is_ascii_digit() || c == '.'))
        .unwrap_or(t.len());
    let (num, unit) = t.split_at(split);
    let v: f64 = num
        .parse()
        .map_err(|_| format!("`{text}` is not a size; give e.g. 512M, 8G or a number of bytes"))?;
    let k: f64 = match unit.trim().to_ascii_lowercase().as_str() {
        "" | "b" => 1.0,
        "k" | "kb" | "kib" => 1024.0,
        "m" | "mb" | "mib" => 1024f64.powi(2),
        "g" | "gb" | "gib" => 1024f64.powi(3),
        "t" | "tb" | "tib" => 1024f64.powi(4),
        other => {
            return Err(format!(
                "`{text}`: unknown unit `{other}`; give K, M, G or T (binary multiples)"
            ))
        }
    };
    let b = v * k;
    if !(b.is_finite() && b >= (1u64 << 20) as f64 && b < 1e18) {
        return Err(format!("`{text}`: a memory budget is 1M or more"));
    }
    Ok(b as u64)
}

/// Checks that an allocation of `bytes` for `what` fits the budget. `Err` names the operation,
/// what it would have needed and how to fix it (`fix`: the change to the request that would fit,
/// e.g. "a shorter duration or fewer channels").
pub fn check(what: &str, bytes: u128, fix: &str) -> Result<(), String> {
    let b = budget();
    if bytes <= b as u128 {
        return Ok(());
    }
    // "the signals need", "the excitation needs", "reading this file needs", "decoding its
    // samples needs" (an -ing phrase is one act)
    let plural = what.ends_with('s') || what.ends_with("spectra");
    let gerund = what.split(' ').next().is_some_and(|w| w.ends_with("ing"));
    let verb = if plural && !gerund { "need" } else { "needs" };
    Err(format!(
        "{what} {verb} {} of memory, more than the memory budget of {} (--max-memory; by \
         default half the physical memory, at most 80 % of `ulimit -v`): {fix}",
        human_bytes(bytes),
        human_bytes(b as u128)
    ))
}

/// The bytes of `channels × samples` f64 values (`factor` for the work buffers beside them).
pub fn samples_bytes(channels: usize, samples: u128, factor: u128) -> u128 {
    (channels as u128)
        .saturating_mul(samples)
        .saturating_mul(8)
        .saturating_mul(factor)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_read_and_print_as_people_write_them() {
        assert_eq!(parse_size("512M"), Ok(512 << 20));
        assert_eq!(parse_size("8G"), Ok(8 << 30));
        assert_eq!(parse_size("1.5GiB"), Ok(3 << 29));
        assert_eq!(parse_size("2000000000"), Ok(2_000_000_000));
        assert!(parse_size("10").unwrap_err().contains("1M or more"));
        assert!(parse_size("8Q").unwrap_err().contains("unknown unit `q`"));
        assert!(parse_size("lots").is_err());
        assert_eq!(human_bytes(3 << 29), "1.50 GiB");
        assert_eq!(human_bytes(512 << 20), "512 MiB");
        assert!(default_budget() >= 1 << 20);
    }

    #[test]
    fn a_run_past_its_wall_clock_limit_starts_nothing_more() {
        // (the process-wide limit is the binary's, tested there: tests here run in parallel)
        let now = std::time::Instant::now();
        assert!(past(now, 60.0, "the play").is_ok());
        std::thread::sleep(std::time::Duration::from_millis(5));
        let e = past(now, 0.0, "the play").unwrap_err();
        assert!(
            e.contains("more than its limit of 0 s (--max-seconds), so the play was not started"),
            "{e}"
        );
    }

    #[test]
    fn an_allocation_over_the_budget_is_an_error_naming_it() {
        let e = check(
            "the signals",
            samples_bytes(1000, 1e10 as u128, 1),
            "fewer samples",
        )
        .unwrap_err();
        assert!(
            e.starts_with("the signals need 72.8 TiB of memory, more than the memory budget of")
                && e.ends_with("at most 80 % of `ulimit -v`): fewer samples"),
            "{e}"
        );
        assert!(check("small", 1 << 20, "").is_ok());
    }
}

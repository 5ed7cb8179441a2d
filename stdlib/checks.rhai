//! reverso/checks — common acceptance checks with readable failure messages.
//!
//!     import "reverso/checks" as checks;
//!     checks::near(response.rms()[0], 1.0, 0.05, "response RMS");
//!
//! Every function records a soft `check` (the campaign goes on and fails at the end) and returns
//! whether it held.

/// `value` within `tol` (absolute) of `expected`.
fn near(value, expected, tol, what) {
    let ok = (value - expected).abs() <= tol;
    check(ok, `${what}: ${value} is within ${tol} of ${expected}`)
}

/// `value` within `rel` (relative, e.g. 0.01 for 1 %) of `expected`.
fn near_rel(value, expected, rel, what) {
    let scale = expected.abs();
    let ok = (value - expected).abs() <= rel * scale;
    check(ok, `${what}: ${value} is within ${rel * 100.0} % of ${expected}`)
}

/// Every element of `values` (one per channel) at most `limit`.
fn all_below(values, limit, what) {
    let worst = values[0];
    let at = 0;
    for i in 0..values.len() {
        if values[i] > worst { worst = values[i]; at = i; }
    }
    check(worst <= limit, `${what}: largest value ${worst} (channel ${at}) is at most ${limit}`)
}

/// `lo` ≤ `value` ≤ `hi`.
fn between(value, lo, hi, what) {
    check(value >= lo && value <= hi, `${what}: ${value} lies in [${lo}, ${hi}]`)
}

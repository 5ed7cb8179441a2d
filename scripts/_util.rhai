//! Campaign-local helpers for the foundation campaigns (a module, not a campaign: its name starts
//! with `_`, so `reverso test` does not run it on its own).

/// Largest absolute sample-wise difference over all channels.
fn max_diff(a, b) {
    let worst = 0.0;
    for v in (a - b).max_abs() { if v > worst { worst = v; } }
    worst
}

//! Fatigue content of a load history: rainflow counting per ASTM E1049-85 (sec. 5.4.4: the
//! three-point method, ranges containing the starting point counted as half cycles, the residue
//! as half cycles), Basquin pseudo-damage D = Σ nᵢ Sᵢᵇ over the counted ranges Sᵢ (the S–N curve's
//! constant and the units cancel in a ratio), damage ratios achieved / desired (thesis sec. 1.5),
//! and the range–mean matrix.

use super::MetricsError;

/// A counted cycle: its range, mean and count (1 or ½).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cycle {
    /// Peak-to-valley range.
    pub range: f64,
    /// (peak + valley) / 2.
    pub mean: f64,
    /// 1.0 for a full cycle, 0.5 for a half cycle.
    pub count: f64,
}

/// The turning points of `x`: first and last samples, and every sample where the slope changes
/// sign (plateaus collapse to one point).
pub fn reversals(x: &[f64]) -> Vec<f64> {
    turning_points(x).into_iter().map(|(_, v)| v).collect()
}

/// `reversals`, each with the index of its sample (of a plateau, its first sample; of a run
/// moving one way, its last).
pub fn turning_points(x: &[f64]) -> Vec<(usize, f64)> {
    let mut out: Vec<(usize, f64)> = Vec::new();
    for (i, &v) in x.iter().enumerate() {
        if !v.is_finite() {
            continue;
        }
        match out.len() {
            0 => out.push((i, v)),
            1 => {
                if v != out[0].1 {
                    out.push((i, v));
                }
            }
            n => {
                let (a, b) = (out[n - 2].1, out[n - 1].1);
                if v == b {
                    continue;
                }
                // still moving the same way: the last point was not a turning point
                if (b - a) * (v - b) > 0.0 {
                    out[n - 1] = (i, v);
                } else {
                    out.push((i, v));
                }
            }
        }
    }
    out
}

/// Rainflow counting of `x` per ASTM E1049-85 sec. 5.4.4.
pub fn rainflow(x: &[f64]) -> Vec<Cycle> {
    let mut cycles = Vec::new();
    rainflow_at(x, |c, _, _| cycles.push(c));
    cycles
}

/// Rainflow counting of `x` per ASTM E1049-85 sec. 5.4.4, handing `each` every counted cycle with
/// the sample indices of its two turning points (where its damage happens).
pub fn rainflow_at(x: &[f64], mut each: impl FnMut(Cycle, usize, usize)) {
    let pts = turning_points(x);
    let mut stack: Vec<(usize, f64)> = Vec::with_capacity(pts.len());
    // `stack[0]` is the starting point S: points before it are discarded
    for &p in &pts {
        stack.push(p);
        while stack.len() >= 3 {
            let n = stack.len();
            let x_range = (stack[n - 1].1 - stack[n - 2].1).abs();
            let y_range = (stack[n - 2].1 - stack[n - 3].1).abs();
            if x_range < y_range {
                break;
            }
            let ((ia, a), (ib, b)) = (stack[n - 3], stack[n - 2]);
            let cycle = |count| Cycle {
                range: y_range,
                mean: (a + b) / 2.0,
                count,
            };
            if n == 3 {
                // Y contains the starting point: a half cycle; S moves to Y's second point
                each(cycle(0.5), ia, ib);
                stack.remove(0);
            } else {
                each(cycle(1.0), ia, ib);
                let last = stack[n - 1];
                stack.truncate(n - 3);
                stack.push(last);
            }
        }
    }
    // the residue: every range not yet counted is a half cycle
    for w in stack.windows(2) {
        each(
            Cycle {
                range: (w[1].1 - w[0].1).abs(),
                mean: (w[0].1 + w[1].1) / 2.0,
                count: 0.5,
            },
            w[0].0,
            w[1].0,
        );
    }
}

/// Basquin pseudo-damage Σ nᵢ Sᵢᵇ of counted cycles.
pub fn damage(cycles: &[Cycle], b: f64) -> f64 {
    cycles.iter().map(|c| c.count * c.range.powf(b)).sum()
}

/// The pseudo-damage of `achieved` over that of `desired` (1: the same fatigue content), for
/// exponent `b`.
pub fn damage_ratio(desired: &[f64], achieved: &[f64], b: f64) -> Result<f64, MetricsError> {
    if !(b.is_finite() && b > 0.0) {
        return Err(MetricsError::Invalid(format!(
            "the Basquin exponent b = {b} must be positive (3 for welds, 5 a common default, \
             up to 12 for notched parts)"
        )));
    }
    let dd = damage(&rainflow(desired), b);
    let da = damage(&rainflow(achieved), b);
    Ok(if dd > 0.0 {
        da / dd
    } else if da == 0.0 {
        1.0
    } else {
        f64::INFINITY
    })
}

/// Counted cycles binned by range and mean.
#[derive(Debug, Clone, PartialEq)]
pub struct RangeMean {
    /// Range bin edges (bins + 1 values, from 0).
    pub range_edges: Vec<f64>,
    /// Mean bin edges.
    pub mean_edges: Vec<f64>,
    /// Counts, row-major `[range bin][mean bin]`.
    pub counts: Vec<f64>,
}

/// The range–mean matrix of `cycles` with `bins` × `bins` equal bins spanning the counted ranges
/// (from 0) and means.
pub fn range_mean_matrix(cycles: &[Cycle], bins: usize) -> Result<RangeMean, MetricsError> {
    if bins == 0 || bins > 10_000 {
        return Err(MetricsError::Invalid(format!(
            "{bins} bins: use between 1 and 10000"
        )));
    }
    let rmax = cycles.iter().map(|c| c.range).fold(0.0f64, f64::max);
    let (mut mlo, mut mhi) = (f64::INFINITY, f64::NEG_INFINITY);
    for c in cycles {
        mlo = mlo.min(c.mean);
        mhi = mhi.max(c.mean);
    }
    if !mlo.is_finite() {
        (mlo, mhi) = (0.0, 0.0);
    }
    let rtop = if rmax > 0.0 { rmax } else { 1.0 };
    let (mlo, mhi) = if mhi > mlo {
        (mlo, mhi)
    } else {
        (mlo - 0.5, mlo + 0.5)
    };
    let edges = |lo: f64, hi: f64| -> Vec<f64> {
        (0..=bins)
            .map(|i| lo + (hi - lo) * i as f64 / bins as f64)
            .collect()
    };
    let bin = |v: f64, lo: f64, hi: f64| -> usize {
        (((v - lo) / (hi - lo) * bins as f64).floor() as usize).min(bins - 1)
    };
    let mut counts = vec![0.0; bins * bins];
    for c in cycles {
        counts[bin(c.range, 0.0, rtop) * bins + bin(c.mean, mlo, mhi)] += c.count;
    }
    Ok(RangeMean {
        range_edges: edges(0.0, rtop),
        mean_edges: edges(mlo, mhi),
        counts,
    })
}

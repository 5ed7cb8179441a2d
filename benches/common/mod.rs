//! What the benchmarks share: a stable generator of test numbers and identified-looking
//! difference-equation sets.

#![allow(dead_code)]

use reverso::linalg::Mat;
use reverso::model::arx::{ArxSet, Equation, Lagged};
use reverso::model::Kind;

/// A linear congruential generator (Knuth's MMIX constants): uniform in [−0.5, 0.5).
pub struct Lcg(pub u64);
impl Lcg {
    /// The next number.
    pub fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    }
    /// An r × c matrix of numbers times k.
    pub fn mat(&mut self, r: usize, c: usize, k: f64) -> Mat {
        let rows: Vec<Vec<f64>> = (0..r)
            .map(|_| (0..c).map(|_| k * self.next()).collect())
            .collect();
        Mat::from_rows(&rows).unwrap()
    }
}

/// A field of /proc/self/status in kB, as bytes (Linux; 0 elsewhere).
fn status_bytes(field: &str) -> u64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with(field))
                .and_then(|l| l.split_whitespace().nth(1)?.parse::<u64>().ok())
        })
        .map_or(0, |kb| kb * 1024)
}

/// Peak resident memory of this process since the last `reset_peak`, bytes.
pub fn peak_rss() -> u64 {
    status_bytes("VmHWM:")
}

/// Resident memory now, bytes.
pub fn rss() -> u64 {
    status_bytes("VmRSS:")
}

/// Starts a new peak for `peak_rss` (Linux ≥ 4.0: writing 5 to clear_refs).
pub fn reset_peak() {
    let _ = std::fs::write("/proc/self/clear_refs", "5");
}

/// A stable identified-looking set: `outputs` equations of order `na`, full-order b terms, c terms
/// from lag 1.
pub fn arx_set(outputs: usize, na: usize, seed: u64) -> ArxSet {
    let mut g = Lcg(seed);
    let eqs = (0..outputs)
        .map(|i| {
            // a: product of stable first/second-order factors, via poles at radius 0.8
            let mut a = vec![1.0];
            for k in 0..na {
                let r = 0.5 + 0.4 * ((k + i) % 3) as f64 / 3.0;
                let mut next = vec![0.0; a.len() + 1];
                for (l, v) in a.iter().enumerate() {
                    next[l] += v;
                    next[l + 1] -= r * v * if k % 2 == 0 { 1.0 } else { -1.0 };
                }
                a = next;
            }
            Equation {
                a,
                b: (0..outputs)
                    .map(|_| Lagged {
                        first: 0,
                        coef: (0..=na).map(|_| 0.2 * g.next()).collect(),
                    })
                    .collect(),
                c: (0..outputs)
                    .map(|o| {
                        if o == i {
                            Lagged::default()
                        } else {
                            Lagged {
                                first: 1,
                                coef: (0..na).map(|_| 0.002 * g.next()).collect(),
                            }
                        }
                    })
                    .collect(),
            }
        })
        .collect();
    ArxSet {
        kind: Kind::Normal,
        fs: 1000.0,
        inputs: (1..=outputs).map(|i| format!("u{i}")).collect(),
        outputs: (1..=outputs).map(|i| format!("y{i}")).collect(),
        eqs,
    }
}

/// A rig-like set: as `arx_set`, but each drive works mainly on its own response (b_ii of
/// positive, decreasing coefficients — minimum phase by the Eneström–Kakeya theorem — and
/// cross terms a tenth of that), as identified models of multi-actuator rigs look.
pub fn rig_like_set(outputs: usize, na: usize, seed: u64) -> ArxSet {
    let mut set = arx_set(outputs, na, seed);
    let mut g = Lcg(seed ^ 0x9e37_79b9);
    for (i, e) in set.eqs.iter_mut().enumerate() {
        for (j, b) in e.b.iter_mut().enumerate() {
            for (l, c) in b.coef.iter_mut().enumerate() {
                let own = (1.0 + 0.2 * g.next()) * 0.6f64.powi(l as i32);
                *c = if i == j { own } else { 0.1 * own * g.next() };
            }
        }
    }
    set
}

//! What the benchmarks share: a stable generator of test numbers and identified-looking
//! difference-equation sets.

#![allow(dead_code)]

use reverso::excite::{random, Psd, RandomSpec};
use reverso::linalg::Mat;
use reverso::model::arx::{ArxSet, Equation, Lagged};
use reverso::model::{Kind, StateSpace};
use reverso::signal::Signals;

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

/// A coupled m × m test structure: m masses on springs in a chain, each driven by one actuator.
pub fn plant(fs: f64, m: usize) -> StateSpace {
    let mut a = vec![vec![0.0; 2 * m]; 2 * m];
    let mut b = vec![vec![0.0; m]; 2 * m];
    let mut c = vec![vec![0.0; 2 * m]; m];
    for i in 0..m {
        let k = 4.0e3 * (1.0 + i as f64 * 0.3);
        a[i][m + i] = 1.0;
        a[m + i][i] = -2.0 * k;
        a[m + i][m + i] = -6.0;
        if i > 0 {
            a[m + i][i - 1] = k;
        }
        if i + 1 < m {
            a[m + i][i + 1] = k;
        }
        b[m + i][i] = 1.0;
        c[i][i] = 1.0;
    }
    let d = vec![vec![0.0; m]; m];
    StateSpace::c2d(
        &Mat::from_rows(&a).unwrap(),
        &Mat::from_rows(&b).unwrap(),
        &Mat::from_rows(&c).unwrap(),
        &Mat::from_rows(&d).unwrap(),
        fs,
    )
    .unwrap()
}

/// Drives (flat random, 10 RMS, 0.5 … 100 Hz at 256 Hz) and 1 %-noisy responses of the m × m
/// chain plant, `n` samples.
pub fn chain_data(m: usize, n: usize) -> (Signals, Signals) {
    let fs = 256.0;
    let spec = |seed: u64, rms: Vec<f64>, band: (f64, f64), fade: f64| RandomSpec {
        channels: m,
        fs,
        duration: n as f64 / fs,
        band,
        rms,
        psd: Psd::Flat,
        seed,
        fade,
    };
    let u = random(&spec(7, vec![10.0], (0.5, 100.0), 1.0)).unwrap();
    let clean = plant(fs, m).simulate(&u).unwrap();
    let noise = random(&spec(
        8,
        clean.rms().iter().map(|r| r * 0.01).collect(),
        (0.0, 128.0),
        0.0,
    ))
    .unwrap();
    let y = clean.add(&noise).unwrap();
    (u, y)
}

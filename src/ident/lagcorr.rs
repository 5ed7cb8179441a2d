//! Fast normal equations for ARX models whose regressors are lagged copies of a few channels.
//!
//! Every entry of ΦᵀΦ and Φᵀy is `Σ_{k=k0}^{k1−1} z_a(k − l_a) · z_b(k − l_b)`: a lagged
//! cross-product of two channels. The full-record products `R_ab(δ) = Σ_{t=0}^{N−1−δ} z_a(t) z_b(t+δ)`
//! for δ = 0…span are computed once (one GEMM per δ over the channels, never an N × d regressor
//! matrix), and each entry is `R` less a few products at the record's edges. Time reversal only
//! swaps the roles of a and b in `R` (`R̃_ab(δ) = R_ba(δ)`) and changes the edge terms, so one pass
//! serves normal, forward-inverse and reversed-inverse models alike.

use crate::linalg::{lagged_products_strided, Mat};

/// The lagged products of a set of channels (all of one record, `n` samples each).
pub struct LagCorr<'a> {
    chans: Vec<&'a [f64]>,
    n: usize,
    /// `r[δ]` is the C × C matrix of `R_ab(δ)`.
    r: Vec<Mat>,
}

/// A regressor: channel index and lag (`z(k − lag)`, negative lags look ahead).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Reg {
    /// Channel.
    pub ch: usize,
    /// Lag in samples.
    pub lag: i64,
}

impl<'a> LagCorr<'a> {
    /// Products up to lag difference `span` of the channels in `blocks` (each block a channel-major
    /// buffer of `n`-sample channels, e.g. the drives and the responses). Lags are split between
    /// two threads in a fixed way, so results do not depend on the machine.
    pub fn new(blocks: &[&'a [f64]], n: usize, span: usize) -> Self {
        Self::first(blocks, n, n, span)
    }

    /// `new` over the first `n` samples of the `stride`-sample channels in `blocks` (n ≤
    /// stride): the estimation part of a record split for validation, without copying it out.
    pub fn first(blocks: &[&'a [f64]], stride: usize, n: usize, span: usize) -> Self {
        let n = n.min(stride);
        let mut chans = Vec::new();
        for b in blocks {
            for c in b.chunks_exact(stride.max(1)) {
                chans.push(&c[..n]);
            }
        }
        let total = chans.len();
        // one GEMM per (block pair, δ)
        let one = |d: usize| -> Mat {
            let mut m = Mat::zeros(total, total);
            let mut r0 = 0;
            for bx in blocks {
                let cx = bx.len() / stride.max(1);
                let mut c0 = 0;
                for by in blocks {
                    let cy = by.len() / stride.max(1);
                    let p = lagged_products_strided(bx, cx, by, cy, n, stride, d);
                    for i in 0..cx {
                        for j in 0..cy {
                            m.set(r0 + i, c0 + j, p.get(i, j));
                        }
                    }
                    c0 += cy;
                }
                r0 += cx;
            }
            m
        };
        let deltas: Vec<usize> = (0..=span).collect();
        let (even, odd): (Vec<usize>, Vec<usize>) = deltas.iter().partition(|d| *d % 2 == 0);
        // progress from this thread's lags (the other thread's keep pace), told once the pass
        // runs a second: a lab-size identification's products take about ten
        let (re, ro) = crate::progress::labelled("lagged products", || {
            std::thread::scope(|s| {
                let h = s.spawn(|| odd.iter().map(|&d| one(d)).collect::<Vec<_>>());
                let re: Vec<Mat> = even
                    .iter()
                    .enumerate()
                    .map(|(i, &d)| {
                        let m = one(d);
                        crate::progress::step(i + 1, even.len());
                        m
                    })
                    .collect();
                (re, h.join().unwrap_or_default())
            })
        });
        let mut r = Vec::with_capacity(span + 1);
        let (mut ie, mut io) = (re.into_iter(), ro.into_iter());
        for d in 0..=span {
            let next = if d % 2 == 0 { ie.next() } else { io.next() };
            r.push(next.unwrap_or_else(|| Mat::zeros(total, total)));
        }
        LagCorr { chans, n, r }
    }

    /// Number of channels.
    pub fn channels(&self) -> usize {
        self.chans.len()
    }

    /// Samples per channel.
    pub fn samples(&self) -> usize {
        self.n
    }

    /// The largest lag difference the products cover.
    pub fn span(&self) -> usize {
        self.r.len().saturating_sub(1)
    }
}

/// The sums of lagged products, from the full-record products `R_ab(δ)` less the edge terms:
/// what `LagCorr` and `Sums` share.
pub trait Products {
    /// Samples per channel of the record.
    fn record(&self) -> usize;
    /// `R_ab(δ)`.
    fn full(&self, delta: usize, a: usize, b: usize) -> f64;
    /// Sample `t` of channel `ch` in forward time (within the record's first or last few
    /// samples wherever the edge terms ask).
    fn sample(&self, ch: usize, t: usize) -> f64;

    /// `Σ_{k=k0}^{k1−1} z'_a(k − la) z'_b(k − lb)`, z' the channels in forward or reversed time.
    fn sum(&self, a: Reg, b: Reg, k0: i64, k1: i64, reversed: bool) -> f64 {
        let (a, b) = if a.lag >= b.lag { (a, b) } else { (b, a) };
        let delta = (a.lag - b.lag) as usize;
        // full sum over t = 0..N−1−δ of z'_a(t) z'_b(t+δ)
        let full = if reversed {
            self.full(delta, b.ch, a.ch)
        } else {
            self.full(delta, a.ch, b.ch)
        };
        let n = self.record() as i64;
        let at =
            |ch: usize, t: usize| self.sample(ch, if reversed { n as usize - 1 - t } else { t });
        let t_lo = k0 - a.lag; // first t included
        let t_hi = k1 - a.lag; // one past the last t included
        let mut s = full;
        for t in 0..t_lo.max(0) {
            s -= at(a.ch, t as usize) * at(b.ch, t as usize + delta);
        }
        for t in t_hi.max(0)..(n - delta as i64) {
            s -= at(a.ch, t as usize) * at(b.ch, t as usize + delta);
        }
        s
    }

    /// The Gram matrix of `regs` over `k0..k1`.
    fn gram(&self, regs: &[Reg], k0: i64, k1: i64, reversed: bool) -> Mat {
        let d = regs.len();
        let mut g = Mat::zeros(d, d);
        for i in 0..d {
            for j in i..d {
                let v = self.sum(regs[i], regs[j], k0, k1, reversed);
                g.set(i, j, v);
                g.set(j, i, v);
            }
        }
        g
    }
}

impl Products for LagCorr<'_> {
    fn record(&self) -> usize {
        self.n
    }
    fn full(&self, delta: usize, a: usize, b: usize) -> f64 {
        self.r[delta].get(a, b)
    }
    fn sample(&self, ch: usize, t: usize) -> f64 {
        self.chans[ch][t]
    }
}

impl Products for Sums {
    fn record(&self) -> usize {
        self.n
    }
    fn full(&self, delta: usize, a: usize, b: usize) -> f64 {
        self.r[delta].get(a, b)
    }
    fn sample(&self, ch: usize, t: usize) -> f64 {
        self.forward(ch, t)
    }
}

/// The lagged products of one record kept on their own — `R_ab(δ)` and the samples of the
/// record's two ends the edge terms need, not the record — so that a model can take more data
/// later (`ArxModel::update`): the products of a record that continues are those of its parts
/// and a few across the join, and the sums over any rows are as `LagCorr::sum` gives them.
/// Size: C² (span + 1) + 4 C (span + 1) numbers, whatever the record's length.
#[derive(Debug, Clone)]
pub struct Sums {
    n: usize,
    /// `r[δ]` is the C × C matrix of `R_ab(δ)`.
    r: Vec<Mat>,
    /// The first and the last `edge` samples of every channel (all of them when shorter).
    head: Vec<Vec<f64>>,
    tail: Vec<Vec<f64>>,
}

impl Sums {
    /// The products of `lc` up to lag difference `span` (at most `lc.span()`), kept.
    pub fn keep(lc: &LagCorr<'_>, span: usize) -> Sums {
        let span = span.min(lc.span());
        let edge = 2 * span + 2;
        let n = lc.n;
        Sums {
            n,
            r: lc.r[..=span].to_vec(),
            head: lc.chans.iter().map(|c| c[..edge.min(n)].to_vec()).collect(),
            tail: lc
                .chans
                .iter()
                .map(|c| c[n - edge.min(n)..].to_vec())
                .collect(),
        }
    }

    /// Samples per channel of the record.
    pub fn samples(&self) -> usize {
        self.n
    }

    /// The largest lag difference kept.
    pub fn span(&self) -> usize {
        self.r.len().saturating_sub(1)
    }

    /// Number of channels.
    pub fn channels(&self) -> usize {
        self.head.len()
    }

    /// Sample `t` (forward time) of channel `ch`: it lies within the kept ends wherever the
    /// edge terms ask for it.
    fn forward(&self, ch: usize, t: usize) -> f64 {
        let h = &self.head[ch];
        if t < h.len() {
            return h[t];
        }
        let tl = &self.tail[ch];
        let first = self.n - tl.len();
        if t >= first {
            return tl[t - first];
        }
        debug_assert!(false, "sample {t} of {} is not kept", self.n);
        0.0
    }

    /// The products of this record continued by `next` (the same channels and span): the
    /// products of each part and those across the join, `Σ_{t=n−δ}^{n−1} x_a(t) y_b(t+δ−n)`.
    pub fn continued(&self, next: &Sums) -> Sums {
        let span = self.span().min(next.span());
        let c = self.channels();
        let mut r = Vec::with_capacity(span + 1);
        for d in 0..=span {
            let mut m = Mat::zeros(c, c);
            for a in 0..c {
                for b in 0..c {
                    let mut v = self.r[d].get(a, b) + next.r[d].get(a, b);
                    for t in self.n.saturating_sub(d)..self.n {
                        let u = t + d - self.n;
                        if u < next.n {
                            v += self.forward(a, t) * next.forward(b, u);
                        }
                    }
                    m.set(a, b, v);
                }
            }
            r.push(m);
        }
        let n = self.n + next.n;
        let edge = 2 * span + 2;
        let pick = |ch: usize, t: usize| {
            if t < self.n {
                self.forward(ch, t)
            } else {
                next.forward(ch, t - self.n)
            }
        };
        Sums {
            n,
            r,
            head: (0..c)
                .map(|ch| (0..edge.min(n)).map(|t| pick(ch, t)).collect())
                .collect(),
            tail: (0..c)
                .map(|ch| (n - edge.min(n)..n).map(|t| pick(ch, t)).collect())
                .collect(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sums_match_the_definition() {
        let n = 50;
        let u: Vec<f64> = (0..2 * n)
            .map(|i| ((i * 7919) % 97) as f64 / 97.0 - 0.5)
            .collect();
        let y: Vec<f64> = (0..n)
            .map(|i| ((i * 104729) % 89) as f64 / 89.0 - 0.5)
            .collect();
        let lc = LagCorr::new(&[&u, &y], n, 6);
        let z = |ch: usize, t: usize, rev: bool| {
            let t = if rev { n - 1 - t } else { t };
            if ch < 2 {
                u[ch * n + t]
            } else {
                y[t]
            }
        };
        for rev in [false, true] {
            for (a, b) in [
                (Reg { ch: 0, lag: 2 }, Reg { ch: 2, lag: 0 }),
                (Reg { ch: 1, lag: -1 }, Reg { ch: 0, lag: 3 }),
                (Reg { ch: 2, lag: 1 }, Reg { ch: 2, lag: 1 }),
            ] {
                let (k0, k1) = (3i64, n as i64 - 1);
                let direct: f64 = (k0..k1)
                    .map(|k| {
                        z(a.ch, (k - a.lag) as usize, rev) * z(b.ch, (k - b.lag) as usize, rev)
                    })
                    .sum();
                let fast = lc.sum(a, b, k0, k1, rev);
                assert!(
                    (direct - fast).abs() < 1e-12,
                    "{a:?} {b:?} rev {rev}: {direct} vs {fast}"
                );
            }
        }
    }
}

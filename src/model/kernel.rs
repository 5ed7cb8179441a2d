//! The dense state-space simulation loop.
//!
//! Each step computes `[x(k+1); y(k)] = M [x(k); v(k)]` with `M = [[Φ, Γ], [C, D]]` stored column
//! by column, as a sum of scaled columns: blocks of up to 16 rows keep their accumulators in
//! vector registers while the columns stream past, with no horizontal reduction, so the compiler
//! vectorises the loop and the order of the additions — hence every bit of the result — is the
//! same whatever the vector width. On x86-64 copies compiled for AVX-512F and AVX2 (without FMA,
//! which would change the rounding) are chosen at run time.

use super::StateSpace;

/// Rows per register block: the accumulators of one block stay in vector registers while the
/// columns stream past.
const BLOCK: usize = 16;

/// A model packed for simulation.
pub struct Dense {
    /// `M`, column-major, each column padded with zeros to `rows` (a multiple of 8) entries.
    m: Vec<f64>,
    rows: usize,
    n: usize,
    inputs: usize,
    outputs: usize,
}

impl Dense {
    /// Packs `model`.
    pub fn new(model: &StateSpace) -> Dense {
        let (n, r, p) = (model.states(), model.inputs(), model.outputs());
        let rows = (n + p).div_ceil(8) * 8;
        let mut m = vec![0.0; rows * (n + r)];
        for j in 0..n + r {
            let col = &mut m[j * rows..(j + 1) * rows];
            for (i, v) in col.iter_mut().enumerate().take(n + p) {
                *v = match (i < n, j < n) {
                    (true, true) => model.phi().get(i, j),
                    (true, false) => model.gamma().get(i, j - n),
                    (false, true) => model.c().get(i - n, j),
                    (false, false) => model.d().get(i - n, j - n),
                };
            }
        }
        Dense {
            m,
            rows,
            n,
            inputs: r,
            outputs: p,
        }
    }

    /// Runs over `len` samples of the channel-major inputs `v`, from `x0` (zero when `None`);
    /// returns the outputs channel-major.
    pub fn run(&self, v: &[f64], len: usize, x0: Option<&[f64]>) -> Vec<f64> {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx512f") {
                // SAFETY: the CPU supports AVX-512F, checked just above.
                return unsafe { self.run_avx512(v, len, x0) };
            }
            if std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU supports AVX2, checked just above.
                return unsafe { self.run_avx2(v, len, x0) };
            }
        }
        self.run_portable(v, len, x0)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f")]
    unsafe fn run_avx512(&self, v: &[f64], len: usize, x0: Option<&[f64]>) -> Vec<f64> {
        self.run_inline(v, len, x0)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn run_avx2(&self, v: &[f64], len: usize, x0: Option<&[f64]>) -> Vec<f64> {
        self.run_inline(v, len, x0)
    }

    fn run_portable(&self, v: &[f64], len: usize, x0: Option<&[f64]>) -> Vec<f64> {
        self.run_inline(v, len, x0)
    }

    #[inline(always)]
    fn run_inline(&self, v: &[f64], len: usize, x0: Option<&[f64]>) -> Vec<f64> {
        let (n, r, p, rows) = (self.n, self.inputs, self.outputs, self.rows);
        let mut z = vec![0.0; n + r];
        if let Some(x) = x0 {
            z[..n].copy_from_slice(x);
        }
        let mut out = vec![0.0; rows];
        let mut y = vec![0.0; p * len];
        for k in 0..len {
            for j in 0..r {
                z[n + j] = v[j * len + k];
            }
            let mut r0 = 0;
            while r0 < rows {
                match rows - r0 {
                    8 => block::<8>(&self.m, rows, r0, &z, &mut out),
                    _ => block::<BLOCK>(&self.m, rows, r0, &z, &mut out),
                }
                r0 += BLOCK;
            }
            z[..n].copy_from_slice(&out[..n]);
            for i in 0..p {
                y[i * len + k] = out[n + i];
            }
        }
        y
    }
}

/// `out[r0..r0+B] = Σ_j M[r0..r0+B, j] · z[j]`, the B accumulators in registers (few enough
/// not to spill). The order of the additions is fixed by this code, so every vector width gives
/// the same bits.
#[inline(always)]
fn block<const B: usize>(m: &[f64], rows: usize, r0: usize, z: &[f64], out: &mut [f64]) {
    let mut acc = [0.0f64; B];
    for (j, &zj) in z.iter().enumerate() {
        let c: &[f64; B] = m[j * rows + r0..][..B].try_into().expect("block in range");
        for i in 0..B {
            acc[i] += c[i] * zj;
        }
    }
    out[r0..r0 + B].copy_from_slice(&acc);
}

/// Difference equations packed for simulation: per output, one coefficient row over the window
/// of past outputs (lags 1…`lw`) and one over the window of inputs (lags 0…`lv`, after the
/// advance), both windows contiguous in time-major buffers, so that each step is two dot products
/// per output (with four fixed partial sums: vectorised, and the same bits on every machine).
pub struct Structured {
    /// Outputs, inputs.
    pub nw: usize,
    /// Inputs.
    pub nv: usize,
    /// Output lags 1…lw.
    pub lw: usize,
    /// Input lags 0…lv.
    pub lv: usize,
    /// Per output, `lw · nw` coefficients: entry `(lw − l)·nw + o` multiplies w_o(t − l).
    pub cw: Vec<f64>,
    /// Per output, `(lv + 1) · nv` coefficients: entry `(lv − s)·nv + j` multiplies v_j(t − s).
    pub cv: Vec<f64>,
    /// `(I − C0)⁻¹`, row-major, when zero-lag cross terms couple the outputs.
    pub minv: Option<Vec<f64>>,
}

impl Structured {
    /// Runs `steps` steps over the time-major inputs `v` (`(lv + steps) × nv`: `lv` rows of zero
    /// history, then step t at row `lv + t`) into the
    /// time-major outputs `w` (`(lw + steps) × nw`; the first `lw` rows are the zero history, and
    /// rows `lw + t` for `t < t0` are kept as given). Returns the first step whose outputs are
    /// not finite.
    pub fn run(&self, v: &[f64], w: &mut [f64], steps: usize, t0: usize) -> Option<usize> {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU supports AVX2, checked just above.
                return unsafe { self.run_avx2(v, w, steps, t0) };
            }
        }
        self.run_inline(v, w, steps, t0)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn run_avx2(&self, v: &[f64], w: &mut [f64], steps: usize, t0: usize) -> Option<usize> {
        self.run_inline(v, w, steps, t0)
    }

    #[inline(always)]
    fn run_inline(&self, v: &[f64], w: &mut [f64], steps: usize, t0: usize) -> Option<usize> {
        let (nw, nv, lw, lv) = (self.nw, self.nv, self.lw, self.lv);
        let (rw, rv) = (lw * nw, (lv + 1) * nv);
        let vb = &v[..(lv + steps) * nv];
        // blocks of steps: first the input part of every step of the block (independent steps,
        // so the processor overlaps them), then the output recursion
        const BLK: usize = 256;
        let mut fir = vec![0.0; BLK * nw];
        let mut rhs = vec![0.0; nw];
        let mut b0 = t0;
        while b0 < steps {
            let b1 = (b0 + BLK).min(steps);
            for t in b0..b1 {
                let vwin = &vb[t * nv..t * nv + rv];
                let f = &mut fir[(t - b0) * nw..(t - b0 + 1) * nw];
                for (i, x) in f.iter_mut().enumerate() {
                    *x = dot(&self.cv[i * rv..(i + 1) * rv], vwin);
                }
            }
            for t in b0..b1 {
                let f = &fir[(t - b0) * nw..(t - b0 + 1) * nw];
                let (past, rest) = w.split_at_mut((lw + t) * nw);
                let wwin = &past[t * nw..];
                for (i, r) in rhs.iter_mut().enumerate() {
                    *r = f[i] + dot(&self.cw[i * rw..(i + 1) * rw], wwin);
                }
                let now = &mut rest[..nw];
                match &self.minv {
                    Some(m) => {
                        for (i, x) in now.iter_mut().enumerate() {
                            *x = dot(&m[i * nw..(i + 1) * nw], &rhs);
                        }
                    }
                    None => now.copy_from_slice(&rhs),
                }
            }
            // a non-finite value propagates; report the first step that has one
            let block = &w[(lw + b0) * nw..(lw + b1) * nw];
            if let Some(pos) = block.iter().position(|x| !x.is_finite()) {
                return Some(b0 + pos / nw.max(1));
            }
            b0 = b1;
        }
        None
    }
}

/// A dot product with four fixed partial sums.
#[inline(always)]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let mut acc = [0.0f64; 4];
    let (ca, cb) = (a.chunks_exact(4), b.chunks_exact(4));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for q in 0..4 {
            acc[q] += x[q] * y[q];
        }
    }
    let mut tail = 0.0;
    for (x, y) in ra.iter().zip(rb) {
        tail += x * y;
    }
    (acc[0] + acc[1]) + (acc[2] + acc[3]) + tail
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linalg::Mat;

    #[test]
    fn the_vector_loop_and_the_portable_loop_agree_bit_for_bit() {
        // a random 7-state, 2-in, 3-out model
        let mut s = 12345u64;
        let mut rnd = |r: usize, c: usize| {
            let rows: Vec<Vec<f64>> = (0..r)
                .map(|_| {
                    (0..c)
                        .map(|_| {
                            s = s
                                .wrapping_mul(6364136223846793005)
                                .wrapping_add(1442695040888963407);
                            ((s >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 0.5
                        })
                        .collect()
                })
                .collect();
            Mat::from_rows(&rows).unwrap()
        };
        let m = StateSpace::new(rnd(7, 7), rnd(7, 2), rnd(3, 7), rnd(3, 2), 1.0).unwrap();
        let d = Dense::new(&m);
        let v: Vec<f64> = (0..2 * 500)
            .map(|i| ((i * 37) % 101) as f64 - 50.0)
            .collect();
        let a = d.run(&v, 500, None);
        let b = d.run_portable(&v, 500, None);
        assert_eq!(a, b);
        // and the definition, by hand at step 0 and 1
        let y0: f64 = (0..2).map(|j| m.d().get(1, j) * v[j * 500]).sum();
        assert_eq!(a[500], y0);
    }
}

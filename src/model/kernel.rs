//! The dense state-space simulation loop.
//!
//! Each step computes `[x(k+1); y(k)] = M [x(k); v(k)]` with `M = [[Φ, Γ], [C, D]]` stored column
//! by column, as a sum of scaled columns (`axpy`): the inner loop runs down a contiguous column
//! with no reduction, so the compiler vectorises it, and the order of the additions — hence every
//! bit of the result — is the same whatever the vector width. On x86-64 a copy of the loop
//! compiled for AVX2 (without FMA, which would change the rounding) is chosen at run time.

use super::StateSpace;

/// A model packed for simulation.
pub struct Dense {
    /// `M`, column-major: column j holds `n + p` entries.
    m: Vec<f64>,
    n: usize,
    inputs: usize,
    outputs: usize,
}

impl Dense {
    /// Packs `model`.
    pub fn new(model: &StateSpace) -> Dense {
        let (n, r, p) = (model.states(), model.inputs(), model.outputs());
        let rows = n + p;
        let mut m = vec![0.0; rows * (n + r)];
        for j in 0..n + r {
            let col = &mut m[j * rows..(j + 1) * rows];
            for (i, v) in col.iter_mut().enumerate() {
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
            if std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU supports AVX2, checked just above.
                return unsafe { self.run_avx2(v, len, x0) };
            }
        }
        self.run_portable(v, len, x0)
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
        let (n, r, p) = (self.n, self.inputs, self.outputs);
        let rows = n + p;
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
            out.iter_mut().for_each(|o| *o = 0.0);
            for (zj, col) in z.iter().zip(self.m.chunks_exact(rows)) {
                let zj = *zj;
                for (o, c) in out.iter_mut().zip(col) {
                    *o += c * zj;
                }
            }
            z[..n].copy_from_slice(&out[..n]);
            for i in 0..p {
                y[i * len + k] = out[n + i];
            }
        }
        y
    }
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

//! The simulation loops: the dense state-space form and the structured (difference-equation)
//! form, with the structured form's adjoint (the transposed equations run backwards in time).
//!
//! The dense loop: each step computes `[x(k+1); y(k)] = M [x(k); v(k)]` with
//! `M = [[Φ, Γ], [C, D]]` stored column by column, as a sum of scaled columns: blocks of rows keep
//! their accumulators in vector registers while the columns stream past, with no horizontal reduction, so the compiler
//! vectorises the loop and the order of the additions — hence every bit of the result — is the
//! same whatever the vector width. On x86-64 copies compiled for AVX-512F and AVX2 (without FMA,
//! which would change the rounding) are chosen at run time.

use super::StateSpace;

/// Rows per register block, per instruction set: the accumulators of one block stay in vector
/// registers while the columns stream past — enough of them (eight vectors) that the additions
/// are not waiting on each other, few enough not to spill.
const BLOCK_AVX512: usize = 64;
const BLOCK_AVX2: usize = 32;
const BLOCK_PORTABLE: usize = 16;

/// How a kernel reads its inputs: model step k reads sample `k + shift` of every channel (zero
/// outside the record), counted from the end of the record when `reversed`.
#[derive(Clone, Copy)]
pub struct Feed<'a> {
    /// The input channels, natural order.
    pub channels: &'a [&'a [f64]],
    /// Samples per channel.
    pub len: usize,
    /// Run on the time-reversed record.
    pub reversed: bool,
    /// Input shift in model time.
    pub shift: i64,
}

impl Feed<'_> {
    /// Input `j` at model step `k`.
    #[inline(always)]
    fn at(&self, j: usize, k: i64) -> f64 {
        let s = k + self.shift;
        if s < 0 || s >= self.len as i64 {
            return 0.0;
        }
        let s = s as usize;
        let ch = self.channels[j];
        if self.reversed {
            ch[self.len - 1 - s]
        } else {
            ch[s]
        }
    }
    /// Writes steps `k0…k0+len` of every input time-major into `dst` (row u = step k0 + u).
    #[inline(always)]
    fn fill(&self, k0: i64, len: usize, dst: &mut [f64]) {
        let nv = self.channels.len();
        let s0 = k0 + self.shift;
        if s0 >= 0 && s0 as usize + len <= self.len {
            let s0 = s0 as usize;
            for (j, ch) in self.channels.iter().enumerate() {
                if self.reversed {
                    let src = &ch[self.len - s0 - len..self.len - s0];
                    for (u, x) in src.iter().rev().enumerate() {
                        dst[u * nv + j] = *x;
                    }
                } else {
                    for (u, x) in ch[s0..s0 + len].iter().enumerate() {
                        dst[u * nv + j] = *x;
                    }
                }
            }
        } else {
            for u in 0..len {
                for j in 0..nv {
                    dst[u * nv + j] = self.at(j, k0 + u as i64);
                }
            }
        }
    }

    /// Where model step k ≥ 0 lands in natural order.
    #[inline(always)]
    fn place(&self, k: usize) -> usize {
        if self.reversed {
            self.len - 1 - k
        } else {
            k
        }
    }
}

/// A model packed for simulation.
#[derive(Clone)]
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

    /// Runs from model step −`lead` (from the state `x0`, zero when `None`) to the end of the
    /// record; returns the outputs of steps 0… channel-major in natural order.
    pub fn run(&self, feed: &Feed<'_>, lead: usize, x0: Option<&[f64]>) -> Vec<f64> {
        let mut y = vec![0.0; self.outputs * feed.len];
        self.run_into(feed, lead, x0, &mut y);
        y
    }

    /// `run` into `y` (outputs × record length values, channel-major).
    pub fn run_into(&self, feed: &Feed<'_>, lead: usize, x0: Option<&[f64]>, y: &mut [f64]) {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx512f") {
                // SAFETY: the CPU supports AVX-512F, checked just above.
                return unsafe { self.run_avx512(feed, lead, x0, y) };
            }
            if std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU supports AVX2, checked just above.
                return unsafe { self.run_avx2(feed, lead, x0, y) };
            }
        }
        self.run_portable(feed, lead, x0, y)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f")]
    unsafe fn run_avx512(&self, feed: &Feed<'_>, lead: usize, x0: Option<&[f64]>, y: &mut [f64]) {
        self.run_inline::<BLOCK_AVX512>(feed, lead, x0, y)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn run_avx2(&self, feed: &Feed<'_>, lead: usize, x0: Option<&[f64]>, y: &mut [f64]) {
        self.run_inline::<BLOCK_AVX2>(feed, lead, x0, y)
    }

    fn run_portable(&self, feed: &Feed<'_>, lead: usize, x0: Option<&[f64]>, y: &mut [f64]) {
        self.run_inline::<BLOCK_PORTABLE>(feed, lead, x0, y)
    }

    #[inline(always)]
    fn run_inline<const B: usize>(
        &self,
        feed: &Feed<'_>,
        lead: usize,
        x0: Option<&[f64]>,
        y: &mut [f64],
    ) {
        let (n, r, p, rows) = (self.n, self.inputs, self.outputs, self.rows);
        let len = feed.len;
        let y = &mut y[..p * len];
        let mut z = vec![0.0; n + r];
        if let Some(x) = x0 {
            z[..n].copy_from_slice(x);
        }
        let mut out = vec![0.0; rows];
        let steps = len + lead;
        for t in 0..steps {
            if (t + 1).is_multiple_of(PROGRESS_STEPS) {
                crate::progress::step(t + 1, steps);
            }
            let k = t as i64 - lead as i64;
            for j in 0..r {
                z[n + j] = feed.at(j, k);
            }
            let mut r0 = 0;
            while r0 < rows {
                let (m, z, o) = (&self.m, &z, &mut out);
                match (rows - r0).min(B) {
                    8 => block::<8>(m, rows, r0, z, o),
                    16 => block::<16>(m, rows, r0, z, o),
                    24 => block::<24>(m, rows, r0, z, o),
                    32 => block::<32>(m, rows, r0, z, o),
                    40 => block::<40>(m, rows, r0, z, o),
                    48 => block::<48>(m, rows, r0, z, o),
                    56 => block::<56>(m, rows, r0, z, o),
                    _ => block::<B>(m, rows, r0, z, o),
                }
                r0 += B;
            }
            z[..n].copy_from_slice(&out[..n]);
            if k >= 0 {
                let at = feed.place(k as usize);
                for i in 0..p {
                    y[i * len + at] = out[n + i];
                }
            }
        }
        if steps >= PROGRESS_STEPS {
            crate::progress::step(steps, steps);
        }
    }
}

/// Steps between two progress steps of a simulation (told only inside labelled work, see
/// `crate::progress::step`): about a tenth of a second at 64 channels.
const PROGRESS_STEPS: usize = 1 << 16;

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
#[derive(Clone)]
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

/// `M_l` (l = 1…lw), `B_s` (s = 0…lv), both row-major, and `A0⁻¹` (`None`: the identity).
pub type Blocks<'a> = (Vec<Vec<f64>>, Vec<Vec<f64>>, Option<&'a [f64]>);

/// Where a structured simulation left the finite numbers: the model step.
pub struct Diverged(pub usize);

impl Structured {
    /// Runs from model step −`lead` to the end of the record, the outputs before step −lead
    /// zero; `start` gives the outputs of model steps 0…`start.len()/nw` (time-major rows), kept
    /// instead of computed. Returns the outputs of steps 0… channel-major in natural order.
    pub fn run(&self, feed: &Feed<'_>, lead: usize, start: &[f64]) -> Result<Vec<f64>, Diverged> {
        let mut out = vec![0.0; self.nw * feed.len];
        self.run_into(feed, lead, start, &mut out)?;
        Ok(out)
    }

    /// `run` into `out` (outputs × record length values, channel-major).
    pub fn run_into(
        &self,
        feed: &Feed<'_>,
        lead: usize,
        start: &[f64],
        out: &mut [f64],
    ) -> Result<(), Diverged> {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU supports AVX2, checked just above.
                return unsafe { self.run_avx2(feed, lead, start, out) };
            }
        }
        self.run_inline::<false>(feed, lead, start, out)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn run_avx2(
        &self,
        feed: &Feed<'_>,
        lead: usize,
        start: &[f64],
        out: &mut [f64],
    ) -> Result<(), Diverged> {
        self.run_inline::<true>(feed, lead, start, out)
    }

    /// The transposed difference equations, for the adjoint G^T e of the simulation from rest
    /// (G = 𝒜⁻¹ℬ with (𝒜w)(k) = A0 w(k) − Σ_l M_l w(k−l), (ℬv)(k) = Σ_s B_s v(k−s)):
    /// G^T = ℬ^T 𝒜^{−T}, where z = 𝒜^{−T} e is z(k) = A0^{−T} (e(k) + Σ_l M_l^T z(k+l)) and
    /// (ℬ^T z)(k) = Σ_s B_s^T z(k+s) — both difference equations again once time runs backwards.
    /// Returns the two kernels, to be run in that order on time-reversed feeds (`Feed::reversed`):
    /// the first maps e (outputs) to z, the second z to the result (one value per input).
    pub fn adjoint(&self) -> (Structured, Structured) {
        let (nw, nv, lw, lv) = (self.nw, self.nv, self.lw, self.lv);
        let (rw, rv) = (lw * nw, (lv + 1) * nv);
        // the recursion: M_l^T in place of M_l, A0^{-T} for A0^{-1}, the input e at lag 0
        let mut cw = vec![0.0; nw * rw];
        for i in 0..nw {
            for o in 0..nw {
                for l in 1..=lw {
                    cw[i * rw + (lw - l) * nw + o] = self.cw[o * rw + (lw - l) * nw + i];
                }
            }
        }
        let l1 = (0..4).find(|l| ((l + 1) * nw) % 4 == 0).unwrap_or(0);
        let r1 = (l1 + 1) * nw;
        let mut cv = vec![0.0; nw * r1];
        for i in 0..nw {
            cv[i * r1 + l1 * nw + i] = 1.0;
        }
        let minv = self.minv.as_ref().map(|m| {
            let mut t = vec![0.0; nw * nw];
            for i in 0..nw {
                for j in 0..nw {
                    t[j * nw + i] = m[i * nw + j];
                }
            }
            t
        });
        let state = Structured {
            nw,
            nv: nw,
            lw,
            lv: l1,
            cw,
            cv,
            minv,
        };
        // the input part: B_s^T, a moving average of z with no recursion
        let l2 = (lv..lv + 4).find(|l| ((l + 1) * nw) % 4 == 0).unwrap_or(lv);
        let r2 = (l2 + 1) * nw;
        let mut cv = vec![0.0; nv * r2];
        for j in 0..nv {
            for i in 0..nw {
                for s in 0..=lv {
                    cv[j * r2 + (l2 - s) * nw + i] = self.cv[i * rv + (lv - s) * nv + j];
                }
            }
        }
        let input = Structured {
            nw: nv,
            nv: nw,
            lw: 0,
            lv: l2,
            cw: Vec::new(),
            cv,
            minv: None,
        };
        (state, input)
    }

    /// The coefficient blocks as matrices: `M_l` (nw × nw, l = 1…lw), `B_s` (nw × nv,
    /// s = 0…lv), both row-major, and `A0⁻¹` (row-major, `None`: the identity).
    pub fn blocks(&self) -> Blocks<'_> {
        let (nw, nv, lw, lv) = (self.nw, self.nv, self.lw, self.lv);
        let (rw, rv) = (lw * nw, (lv + 1) * nv);
        let m = (1..=lw)
            .map(|l| {
                let mut b = vec![0.0; nw * nw];
                for i in 0..nw {
                    for o in 0..nw {
                        b[i * nw + o] = self.cw[i * rw + (lw - l) * nw + o];
                    }
                }
                b
            })
            .collect();
        let b = (0..=lv)
            .map(|s| {
                let mut b = vec![0.0; nw * nv];
                for i in 0..nw {
                    for j in 0..nv {
                        b[i * nv + j] = self.cv[i * rv + (lv - s) * nv + j];
                    }
                }
                b
            })
            .collect();
        (m, b, self.minv.as_deref())
    }

    /// `AVX`: use the AVX2 dot product (only from `run_avx2`).
    #[inline(always)]
    fn run_inline<const AVX: bool>(
        &self,
        feed: &Feed<'_>,
        lead: usize,
        start: &[f64],
        out: &mut [f64],
    ) -> Result<(), Diverged> {
        let (nw, nv, lw, lv) = (self.nw, self.nv, self.lw, self.lv);
        let steps = feed.len + lead;
        let out = &mut out[..nw * feed.len];
        let rec = Recursion {
            wb: vec![0.0; (lw + BLK) * nw],
            rhs: vec![0.0; nw],
        };
        let fir_half = FirHalf {
            vb: vec![0.0; (lv + BLK) * nv],
        };
        let coefficients = nw * ((lv + 1) * nv + lw * nw);
        if coefficients >= PIPELINE_COEFFICIENTS && steps >= 8 * BLK && two_cores() {
            return self.pipelined::<AVX>(feed, lead, start, out, rec, fir_half);
        }
        self.one_thread::<AVX>(feed, lead, start, out, rec, fir_half)
    }

    /// `run_inline` on this thread: each block's input half, then its recursion.
    fn one_thread<const AVX: bool>(
        &self,
        feed: &Feed<'_>,
        lead: usize,
        start: &[f64],
        out: &mut [f64],
        mut rec: Recursion,
        mut fir_half: FirHalf,
    ) -> Result<(), Diverged> {
        let nw = self.nw;
        let steps = feed.len + lead;
        let mut fir = vec![0.0; BLK * nw];
        let mut b0 = 0;
        while b0 < steps {
            let len = (b0 + BLK).min(steps) - b0;
            fir_block::<AVX>(&mut fir_half, self, feed, lead, b0, len, &mut fir);
            rec_block::<AVX>(&mut rec, self, feed, lead, start, b0, len, &fir, out)?;
            b0 += len;
            if b0.is_multiple_of(PROGRESS_STEPS) {
                crate::progress::step(b0, steps);
            }
        }
        if steps >= PROGRESS_STEPS {
            crate::progress::step(steps, steps);
        }
        Ok(())
    }

    /// `run_inline` on two threads: one computes the input part of the next blocks while the
    /// other runs the output recursion of this one — the same operations in the same order on
    /// each value, so the same bits, in about the time of the larger half. The blocks go round
    /// a ring of `PIPELINE_DEPTH` slots, handed over by two counters that each side polls
    /// (a sleeping hand-over costs a thread wake-up per block, on a virtual machine
    /// milliseconds, far more than a block's work).
    fn pipelined<const AVX: bool>(
        &self,
        feed: &Feed<'_>,
        lead: usize,
        start: &[f64],
        out: &mut [f64],
        mut rec: Recursion,
        mut fir_half: FirHalf,
    ) -> Result<(), Diverged> {
        use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
        use std::sync::Mutex;
        let nw = self.nw;
        let steps = feed.len + lead;
        let blocks = steps.div_ceil(BLK);
        let slots: Vec<Mutex<Vec<f64>>> = (0..PIPELINE_DEPTH)
            .map(|_| Mutex::new(vec![0.0; BLK * nw]))
            .collect();
        // blocks filled by the input half, blocks emptied by the recursion, and a stop signal
        let (filled, emptied, stop) = (
            AtomicUsize::new(0),
            AtomicUsize::new(0),
            AtomicBool::new(false),
        );
        let wait = |ready: &dyn Fn() -> bool| -> bool {
            let mut spins = 0u32;
            while !ready() {
                if stop.load(Ordering::Acquire) {
                    return false;
                }
                spins += 1;
                if spins < 1 << 12 {
                    std::hint::spin_loop();
                } else {
                    std::thread::yield_now();
                }
            }
            true
        };
        std::thread::scope(|sc| {
            sc.spawn(|| {
                for b in 0..blocks {
                    // the slot of block b is free once block b − DEPTH was emptied
                    if !wait(&|| emptied.load(Ordering::Acquire) + PIPELINE_DEPTH > b) {
                        return;
                    }
                    let b0 = b * BLK;
                    let len = (b0 + BLK).min(steps) - b0;
                    if let Ok(mut fir) = slots[b % PIPELINE_DEPTH].lock() {
                        fir_block::<AVX>(&mut fir_half, self, feed, lead, b0, len, &mut fir);
                    }
                    filled.store(b + 1, Ordering::Release);
                }
            });
            let mut result = Ok(());
            for b in 0..blocks {
                if !wait(&|| filled.load(Ordering::Acquire) > b) {
                    break;
                }
                let b0 = b * BLK;
                let len = (b0 + BLK).min(steps) - b0;
                let done = match slots[b % PIPELINE_DEPTH].lock() {
                    Ok(fir) => {
                        rec_block::<AVX>(&mut rec, self, feed, lead, start, b0, len, &fir, out)
                    }
                    Err(_) => Ok(()),
                };
                if let Err(e) = done {
                    // a non-finite value: the input half stops too
                    stop.store(true, Ordering::Release);
                    result = Err(e);
                    break;
                }
                emptied.store(b + 1, Ordering::Release);
                if (b0 + len).is_multiple_of(PROGRESS_STEPS) {
                    crate::progress::step(b0 + len, steps);
                }
            }
            if result.is_ok() && steps >= PROGRESS_STEPS {
                crate::progress::step(steps, steps);
            }
            result
        })
    }
}

/// Steps per block of the structured kernel.
const BLK: usize = 256;

/// Below this many coefficients (outputs × coefficients per output) a simulation runs on one
/// thread: the hand-over of each block costs more than half of its work would save. Measured
/// on two cores (benches/simulate.rs): 2 outputs of order 10 (84 coefficients) ×1.37, 6 × 6
/// ×1.48, 16 × 16 ×1.57, 16 × 16 with zero-lag coupling ×1.83.
const PIPELINE_COEFFICIENTS: usize = 64;

/// Whether the machine runs two threads at once (a pipeline on one core would only wait).
fn two_cores() -> bool {
    static CORES: std::sync::OnceLock<usize> = std::sync::OnceLock::new();
    *CORES.get_or_init(|| std::thread::available_parallelism().map_or(1, |n| n.get())) >= 2
}

/// Blocks the input half may run ahead of the recursion.
const PIPELINE_DEPTH: usize = 3;

/// The input part of the structured kernel: `vb` holds lv rows of input history then the block,
/// time-major.
struct FirHalf {
    vb: Vec<f64>,
}

impl FirHalf {
    /// Σ_s B_s v(t − s) for the `len` steps from `b0` into `fir` (time-major, nw a step);
    /// independent steps, which the processor overlaps.
    #[inline(always)]
    fn block<const AVX: bool>(
        &mut self,
        k: &Structured,
        feed: &Feed<'_>,
        lead: usize,
        b0: usize,
        len: usize,
        fir: &mut [f64],
    ) {
        let (nw, nv, lv) = (k.nw, k.nv, k.lv);
        let rv = (lv + 1) * nv;
        let vb = &mut self.vb;
        feed.fill(b0 as i64 - lead as i64, len, &mut vb[lv * nv..]);
        for u in 0..len {
            let vwin = &vb[u * nv..u * nv + rv];
            let f = &mut fir[u * nw..(u + 1) * nw];
            let row = |i: usize| &k.cv[i * rv..(i + 1) * rv];
            let mut i = 0;
            while i + 4 <= nw {
                f[i..i + 4].copy_from_slice(&dot4_of::<AVX>(
                    [row(i), row(i + 1), row(i + 2), row(i + 3)],
                    vwin,
                ));
                i += 4;
            }
            for (i, x) in f.iter_mut().enumerate().skip(i) {
                *x = dot_of::<AVX>(row(i), vwin);
            }
        }
        vb.copy_within(len * nv..(len + lv) * nv, 0);
    }
}

/// The output recursion of the structured kernel: `wb` holds lw rows of output history then
/// the block, time-major.
struct Recursion {
    wb: Vec<f64>,
    rhs: Vec<f64>,
}

impl Recursion {
    /// The outputs of the `len` steps from `b0`, from the input part `fir`, scattered into
    /// `out`; the tail of the block kept as history.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn block<const AVX: bool>(
        &mut self,
        k: &Structured,
        feed: &Feed<'_>,
        lead: usize,
        start: &[f64],
        b0: usize,
        len: usize,
        fir: &[f64],
        out: &mut [f64],
    ) -> Result<(), Diverged> {
        let (nw, lw) = (k.nw, k.lw);
        let rw = lw * nw;
        let n = feed.len;
        let start_steps = start.len() / nw.max(1);
        let (wb, rhs) = (&mut self.wb, &mut self.rhs);
        for u in 0..len {
            let (past, rest) = wb.split_at_mut((lw + u) * nw);
            let now = &mut rest[..nw];
            let t = (b0 + u) as i64 - lead as i64;
            if t >= 0 && (t as usize) < start_steps {
                let t = t as usize;
                now.copy_from_slice(&start[t * nw..(t + 1) * nw]);
                continue;
            }
            // the older lags (2…lw) do not wait for the last step, so the processor works on
            // them ahead; only the lag-1 terms are on the step-to-step critical path
            let wwin = &past[u * nw..u * nw + rw];
            let (old, last) = wwin.split_at(rw - nw.min(rw));
            let f = &fir[u * nw..(u + 1) * nw];
            let c_old = |i: usize| &k.cw[i * rw..i * rw + old.len()];
            let mut olds = [0.0; 4];
            for (i, r) in rhs.iter_mut().enumerate() {
                if i % 4 == 0 {
                    if i + 4 <= nw {
                        olds = dot4_of::<AVX>(
                            [c_old(i), c_old(i + 1), c_old(i + 2), c_old(i + 3)],
                            old,
                        );
                    } else {
                        for (q, o) in olds.iter_mut().enumerate().take(nw - i) {
                            *o = dot_of::<AVX>(c_old(i + q), old);
                        }
                    }
                }
                let c_last = &k.cw[i * rw + old.len()..(i + 1) * rw];
                let recent: f64 = c_last.iter().zip(last).map(|(a, b)| a * b).sum();
                *r = (f[i] + olds[i % 4]) + recent;
            }
            match &k.minv {
                Some(m) => {
                    for (i, x) in now.iter_mut().enumerate() {
                        *x = dot_of::<AVX>(&m[i * nw..(i + 1) * nw], rhs);
                    }
                }
                None => now.copy_from_slice(rhs),
            }
        }
        // a non-finite value propagates; report the first step that has one
        let block = &wb[lw * nw..(lw + len) * nw];
        if let Some(pos) = block.iter().position(|x| !x.is_finite()) {
            return Err(Diverged((b0 + pos / nw.max(1)).saturating_sub(lead)));
        }
        for u in 0..len {
            let t = (b0 + u) as i64 - lead as i64;
            if t >= 0 {
                let at = feed.place(t as usize);
                for i in 0..nw {
                    out[i * n + at] = wb[(lw + u) * nw + i];
                }
            }
        }
        wb.copy_within(len * nw..(len + lw) * nw, 0);
        Ok(())
    }
}

/// One block of the input half, compiled for AVX2 when `AVX` (which is true only on a CPU found
/// to support it): the half runs on its own thread, outside `run_avx2`, whose target features
/// a thread's closure does not inherit.
#[inline(always)]
fn fir_block<const AVX: bool>(
    h: &mut FirHalf,
    k: &Structured,
    feed: &Feed<'_>,
    lead: usize,
    b0: usize,
    len: usize,
    fir: &mut [f64],
) {
    #[cfg(target_arch = "x86_64")]
    {
        if AVX {
            // SAFETY: AVX is true only after the CPU was found to support AVX2.
            return unsafe { fir_block_avx2(h, k, feed, lead, b0, len, fir) };
        }
    }
    h.block::<false>(k, feed, lead, b0, len, fir)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn fir_block_avx2(
    h: &mut FirHalf,
    k: &Structured,
    feed: &Feed<'_>,
    lead: usize,
    b0: usize,
    len: usize,
    fir: &mut [f64],
) {
    h.block::<true>(k, feed, lead, b0, len, fir)
}

/// One block of the recursion, compiled for AVX2 when `AVX` (as `fir_block`).
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn rec_block<const AVX: bool>(
    r: &mut Recursion,
    k: &Structured,
    feed: &Feed<'_>,
    lead: usize,
    start: &[f64],
    b0: usize,
    len: usize,
    fir: &[f64],
    out: &mut [f64],
) -> Result<(), Diverged> {
    #[cfg(target_arch = "x86_64")]
    {
        if AVX {
            // SAFETY: as for `fir_block`.
            return unsafe { rec_block_avx2(r, k, feed, lead, start, b0, len, fir, out) };
        }
    }
    r.block::<false>(k, feed, lead, start, b0, len, fir, out)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[allow(clippy::too_many_arguments)]
unsafe fn rec_block_avx2(
    r: &mut Recursion,
    k: &Structured,
    feed: &Feed<'_>,
    lead: usize,
    start: &[f64],
    b0: usize,
    len: usize,
    fir: &[f64],
    out: &mut [f64],
) -> Result<(), Diverged> {
    r.block::<true>(k, feed, lead, start, b0, len, fir, out)
}

/// `dot`, with AVX2 registers when `AVX` (true only on a CPU found to support AVX2).
#[inline(always)]
fn dot_of<const AVX: bool>(a: &[f64], b: &[f64]) -> f64 {
    #[cfg(target_arch = "x86_64")]
    {
        if AVX {
            // SAFETY: AVX is true only inside `run_avx2`'s callees, entered after the CPU was
            // found to support AVX2.
            return unsafe { dot_avx2(a, b) };
        }
    }
    dot(a, b)
}

/// Four dots against one vector at once: the same bits as four `dot`s, with four independent
/// accumulator chains for the processor to overlap.
#[inline(always)]
fn dot4_of<const AVX: bool>(a: [&[f64]; 4], b: &[f64]) -> [f64; 4] {
    #[cfg(target_arch = "x86_64")]
    {
        if AVX {
            // SAFETY: as for `dot_of`.
            return unsafe { dot4_avx2(a, b) };
        }
    }
    a.map(|a| dot(a, b))
}

/// `dot` with AVX2 registers: the same four partial sums, multiplied and added separately (no
/// FMA), hence the same bits.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn dot_avx2(a: &[f64], b: &[f64]) -> f64 {
    use std::arch::x86_64::{
        _mm256_add_pd, _mm256_loadu_pd, _mm256_mul_pd, _mm256_setzero_pd, _mm256_storeu_pd,
    };
    let b = &b[..a.len()];
    let n4 = a.len() / 4 * 4;
    let mut lanes = [0.0f64; 4];
    // SAFETY: every load reads 4 elements from index i + 4 ≤ n4 ≤ len of both slices; the
    // caller guarantees AVX2.
    unsafe {
        let mut acc = _mm256_setzero_pd();
        let mut i = 0;
        while i < n4 {
            let x = _mm256_loadu_pd(a.as_ptr().add(i));
            let y = _mm256_loadu_pd(b.as_ptr().add(i));
            acc = _mm256_add_pd(acc, _mm256_mul_pd(x, y));
            i += 4;
        }
        _mm256_storeu_pd(lanes.as_mut_ptr(), acc);
    }
    let mut tail = 0.0;
    for (x, y) in a[n4..].iter().zip(&b[n4..]) {
        tail += x * y;
    }
    (lanes[0] + lanes[1]) + (lanes[2] + lanes[3]) + tail
}

/// Four `dot_avx2`s of `a[k]` with one `b`, each with its own accumulator: bit for bit the same
/// as four calls, with four times the work in flight.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn dot4_avx2(a: [&[f64]; 4], b: &[f64]) -> [f64; 4] {
    use std::arch::x86_64::{
        _mm256_add_pd, _mm256_loadu_pd, _mm256_mul_pd, _mm256_setzero_pd, _mm256_storeu_pd,
    };
    let n = a[0].len();
    if a.iter().any(|x| x.len() != n) || b.len() < n {
        return a.map(|x| unsafe { dot_avx2(x, b) });
    }
    let n4 = n / 4 * 4;
    let mut lanes = [[0.0f64; 4]; 4];
    // SAFETY: every load reads 4 elements from index i + 4 ≤ n4 ≤ n, the length of every `a[k]`
    // and at most that of `b`; the caller guarantees AVX2.
    unsafe {
        let mut acc = [_mm256_setzero_pd(); 4];
        let mut i = 0;
        while i < n4 {
            let y = _mm256_loadu_pd(b.as_ptr().add(i));
            for k in 0..4 {
                let x = _mm256_loadu_pd(a[k].as_ptr().add(i));
                acc[k] = _mm256_add_pd(acc[k], _mm256_mul_pd(x, y));
            }
            i += 4;
        }
        for k in 0..4 {
            _mm256_storeu_pd(lanes[k].as_mut_ptr(), acc[k]);
        }
    }
    let mut out = [0.0; 4];
    for k in 0..4 {
        let mut tail = 0.0;
        for (x, y) in a[k][n4..].iter().zip(&b[n4..n]) {
            tail += x * y;
        }
        let l = lanes[k];
        out[k] = (l[0] + l[1]) + (l[2] + l[3]) + tail;
    }
    out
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

    /// A 16-output difference-equation kernel of order 10 with zero-lag coupling: wide enough
    /// for the two-thread pipeline, stable (a_ii small, cross terms smaller).
    fn wide_kernel() -> Structured {
        let (nw, lw, lv) = (16, 10, 10);
        let (rw, rv) = (lw * nw, (lv + 1) * nw);
        let mut s = 99u64;
        let mut rnd = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (s >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        let cw = (0..nw * rw).map(|_| 0.01 * rnd()).collect();
        let cv = (0..nw * rv).map(|_| rnd()).collect();
        let mut minv = vec![0.0; nw * nw];
        for i in 0..nw {
            for j in 0..nw {
                minv[i * nw + j] = if i == j { 1.0 } else { 0.01 * rnd() };
            }
        }
        Structured {
            nw,
            nv: nw,
            lw,
            lv,
            cw,
            cv,
            minv: Some(minv),
        }
    }

    /// The two-thread pipeline gives the one-thread loop's bits, with a lead, kept start
    /// values, a reversed feed and a record that is not a whole number of blocks; a value that
    /// is not finite stops it at the same step, without waiting on the other thread.
    #[test]
    fn the_pipelined_kernel_gives_the_one_thread_bits() {
        let k = wide_kernel();
        let n = 10_007;
        let v: Vec<f64> = (0..16 * n)
            .map(|i| ((i * 37) % 101) as f64 - 50.0)
            .collect();
        let chans: Vec<&[f64]> = v.chunks(n).collect();
        let start: Vec<f64> = (0..16 * 3).map(|i| i as f64 * 0.1).collect();
        let halves = || {
            (
                Recursion {
                    wb: vec![0.0; (k.lw + BLK) * k.nw],
                    rhs: vec![0.0; k.nw],
                },
                FirHalf {
                    vb: vec![0.0; (k.lv + BLK) * k.nv],
                },
            )
        };
        for (reversed, lead) in [(false, 0), (true, 5)] {
            let feed = Feed {
                channels: &chans,
                len: n,
                reversed,
                shift: 0,
            };
            let mut a = vec![0.0; 16 * n];
            let mut b = vec![0.0; 16 * n];
            let (r, f) = halves();
            assert!(k
                .pipelined::<false>(&feed, lead, &start, &mut a, r, f)
                .is_ok());
            let (r, f) = halves();
            assert!(k
                .one_thread::<false>(&feed, lead, &start, &mut b, r, f)
                .is_ok());
            assert!(a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()));
            assert!(a.iter().any(|x| *x != 0.0));
        }
        let mut bad = v.clone();
        bad[3 * n + 7000] = f64::NAN;
        let chans: Vec<&[f64]> = bad.chunks(n).collect();
        let feed = Feed {
            channels: &chans,
            len: n,
            reversed: false,
            shift: 0,
        };
        let mut a = vec![0.0; 16 * n];
        let (r, f) = halves();
        let Err(Diverged(at)) = k.pipelined::<false>(&feed, 0, &[], &mut a, r, f) else {
            panic!("a NaN drive was not found");
        };
        assert_eq!(at, 7000);
    }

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
        let chans: Vec<&[f64]> = v.chunks(500).collect();
        for (reversed, shift) in [(false, 0), (true, 0), (false, 2), (true, -1)] {
            let feed = Feed {
                channels: &chans,
                len: 500,
                reversed,
                shift,
            };
            let lead = shift.max(0) as usize;
            let a = d.run(&feed, lead, None);
            let mut b = vec![0.0; 3 * 500];
            d.run_portable(&feed, lead, None, &mut b);
            assert_eq!(a, b);
        }
        // and the definition, by hand at step 0
        let feed = Feed {
            channels: &chans,
            len: 500,
            reversed: false,
            shift: 0,
        };
        let a = d.run(&feed, 0, None);
        let y0: f64 = (0..2).map(|j| m.d().get(1, j) * v[j * 500]).sum();
        assert_eq!(a[500], y0);
    }

    #[test]
    fn the_structured_vector_loop_and_the_portable_loop_agree_bit_for_bit() {
        // two outputs, order 3, zero-lag coupling, three inputs with lags 0…4
        let k = Structured {
            nw: 2,
            nv: 3,
            lw: 3,
            lv: 4,
            cw: (0..12).map(|i| 0.05 * ((i * 7) % 5) as f64 - 0.1).collect(),
            cv: (0..30).map(|i| 0.1 * ((i * 3) % 7) as f64 - 0.3).collect(),
            minv: Some(vec![1.0, 0.2, -0.1, 1.0]),
        };
        let v: Vec<f64> = (0..3 * 1000)
            .map(|i| ((i * 53) % 97) as f64 / 97.0 - 0.5)
            .collect();
        let chans: Vec<&[f64]> = v.chunks(1000).collect();
        let feed = Feed {
            channels: &chans,
            len: 1000,
            reversed: true,
            shift: 1,
        };
        let a = k.run(&feed, 1, &[0.5, -0.5]).unwrap_or_default();
        let mut b = vec![0.0; 2000];
        let _ = k.run_inline::<false>(&feed, 1, &[0.5, -0.5], &mut b);
        assert_eq!(a.len(), 2000);
        assert_eq!(a, b);
        // six outputs: the four-at-once dots (outputs 1–4) and the single ones (5–6)
        let k = Structured {
            nw: 6,
            nv: 3,
            lw: 3,
            lv: 4,
            cw: (0..6 * 18)
                .map(|i| 0.02 * ((i * 7) % 5) as f64 - 0.04)
                .collect(),
            cv: (0..6 * 15)
                .map(|i| 0.1 * ((i * 3) % 7) as f64 - 0.3)
                .collect(),
            minv: None,
        };
        let a = k.run(&feed, 1, &[]).unwrap_or_default();
        let mut b = vec![0.0; 6000];
        let _ = k.run_inline::<false>(&feed, 1, &[], &mut b);
        assert_eq!(a.len(), 6000);
        assert!(a.iter().any(|x| *x != 0.0));
        assert_eq!(a, b);
    }
}

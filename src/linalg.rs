//! The one adapter over the dense linear-algebra crates, so that a version bump of either touches
//! this file only. The currency is `Mat`, a plain row-major `f64` matrix.
//!
//! faer does every factorisation and product. nalgebra does one thing: the matrix exponential of
//! `Mat::expm` (the zero-order-hold discretisation of the virtual rigs' continuous models), which
//! faer does not offer. The virtual rigs' geometry (the bell crank of `rig::hydraulic`) is a
//! handful of scalar trigonometric relations, not matrix work, so nothing else calls for it.

use std::fmt;

/// A dense row-major matrix of `f64`.
#[derive(Clone, PartialEq)]
pub struct Mat {
    rows: usize,
    cols: usize,
    data: Vec<f64>,
}

/// A shape or numerical failure in a matrix operation.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LinalgError {
    /// What was wrong and, where it can be said, how to fix it.
    #[error("{0}")]
    Invalid(String),
    /// An iterative factorisation (eigenvalues, SVD, QZ) did not converge.
    #[error("the {step} did not converge")]
    NotConverged {
        /// The factorisation ("singular value decomposition").
        step: &'static str,
    },
}

impl Mat {
    /// `rows × cols` zeros.
    pub fn zeros(rows: usize, cols: usize) -> Mat {
        Mat {
            rows,
            cols,
            data: vec![0.0; rows * cols],
        }
    }

    /// The identity of size `n`.
    pub fn identity(n: usize) -> Mat {
        let mut m = Mat::zeros(n, n);
        for i in 0..n {
            m.data[i * n + i] = 1.0;
        }
        m
    }

    /// From rows; every row must have the same length and every entry be finite.
    pub fn from_rows(rows: &[Vec<f64>]) -> Result<Mat, LinalgError> {
        let r = rows.len();
        let c = rows.first().map_or(0, |x| x.len());
        let mut data = Vec::with_capacity(r * c);
        for (i, row) in rows.iter().enumerate() {
            if row.len() != c {
                return Err(LinalgError::Invalid(format!(
                    "row {i} has {} entries but row 0 has {c}; a matrix must be rectangular",
                    row.len()
                )));
            }
            if let Some(j) = row.iter().position(|v| !v.is_finite()) {
                return Err(LinalgError::Invalid(format!(
                    "entry ({i}, {j}) is {}, not a finite number",
                    row[j]
                )));
            }
            data.extend_from_slice(row);
        }
        Ok(Mat {
            rows: r,
            cols: c,
            data,
        })
    }

    /// Rows.
    pub fn rows(&self) -> usize {
        self.rows
    }
    /// Columns.
    pub fn cols(&self) -> usize {
        self.cols
    }
    /// Entry `(i, j)`.
    pub fn get(&self, i: usize, j: usize) -> f64 {
        self.data[i * self.cols + j]
    }
    /// Sets entry `(i, j)`.
    pub fn set(&mut self, i: usize, j: usize, v: f64) {
        self.data[i * self.cols + j] = v;
    }
    /// Row `i` as a slice.
    pub fn row(&self, i: usize) -> &[f64] {
        &self.data[i * self.cols..(i + 1) * self.cols]
    }
    /// The rows as vectors.
    pub fn to_rows(&self) -> Vec<Vec<f64>> {
        (0..self.rows).map(|i| self.row(i).to_vec()).collect()
    }

    /// Matrix product `self · other`.
    pub fn mul(&self, other: &Mat) -> Result<Mat, LinalgError> {
        if self.cols != other.rows {
            return Err(LinalgError::Invalid(format!(
                "cannot multiply {}×{} by {}×{}",
                self.rows, self.cols, other.rows, other.cols
            )));
        }
        let a = faer::MatRef::from_row_major_slice(&self.data, self.rows, self.cols);
        let b = faer::MatRef::from_row_major_slice(&other.data, other.rows, other.cols);
        let p = a * b;
        Ok(from_faer(p.as_ref()))
    }

    /// The 1-norm: the largest sum of absolute values of a column.
    pub fn norm1(&self) -> f64 {
        (0..self.cols)
            .map(|j| (0..self.rows).map(|i| self.get(i, j).abs()).sum::<f64>())
            .fold(0.0, f64::max)
    }

    /// The matrix exponential `e^A` (Padé approximation of degree 13 with scaling and squaring,
    /// Higham 2005, nalgebra's implementation). Bounded: an argument with a non-finite entry, or
    /// one whose 1-norm would need more than `EXPM_MAX_SQUARINGS` squarings (‖A‖₁ above
    /// 4.25·2⁴⁰ ≈ 4.7e12), is refused before any work — nalgebra takes the number of squarings
    /// from the norm, and an infinite or absurd norm made it loop (practically) forever.
    pub fn expm(&self) -> Result<Mat, LinalgError> {
        if self.rows != self.cols {
            return Err(LinalgError::Invalid(format!(
                "the matrix exponential needs a square matrix, not {}×{}",
                self.rows, self.cols
            )));
        }
        if let Some(k) = self.data.iter().position(|v| !v.is_finite()) {
            return Err(LinalgError::Invalid(format!(
                "the matrix exponential's argument holds {} at row {}, column {}",
                self.data[k],
                k / self.cols + 1,
                k % self.cols + 1
            )));
        }
        let squarings = expm_squarings(self);
        if squarings > EXPM_MAX_SQUARINGS {
            return Err(LinalgError::Invalid(format!(
                "the matrix exponential's argument has the 1-norm {:e}, which would need {squarings} \
                 squarings (at most {EXPM_MAX_SQUARINGS} are allowed: beyond them rounding \
                 swamps the result, and the squarings' count grows without bound with the norm)",
                self.norm1()
            )));
        }
        let m = nalgebra::DMatrix::from_row_slice(self.rows, self.cols, &self.data);
        let e = m.exp();
        let mut out = Mat::zeros(self.rows, self.cols);
        for i in 0..self.rows {
            for j in 0..self.cols {
                out.set(i, j, e[(i, j)]);
            }
        }
        if out.data.iter().any(|v| !v.is_finite()) {
            return Err(LinalgError::Invalid(
                "the matrix exponential overflowed; is the system extremely fast for this fs?"
                    .into(),
            ));
        }
        Ok(out)
    }
}

/// The most squarings `Mat::expm` performs. Each squaring doubles the relative rounding error
/// of the Padé approximant; 40 of them (a factor 1e12) are far beyond any physical
/// discretisation (‖A·T‖₁ ≈ 4.7e12 means dynamics ~1e12 times faster than the sampling).
pub const EXPM_MAX_SQUARINGS: u32 = 40;

/// The squarings that scaling and squaring needs for `a`: ⌈log₂(‖A‖₁ / θ₁₃)⌉, θ₁₃ = 4.25 (the
/// bound of the degree-13 Padé approximant), 0 below it.
fn expm_squarings(a: &Mat) -> u32 {
    let r = a.norm1() / 4.25;
    if r <= 1.0 {
        0
    } else {
        r.log2().ceil().min(u32::MAX as f64) as u32
    }
}

/// A complex number (eigenvalues, poles and zeros).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cplx {
    /// Real part.
    pub re: f64,
    /// Imaginary part.
    pub im: f64,
}

impl Cplx {
    /// Modulus.
    pub fn abs(self) -> f64 {
        self.re.hypot(self.im)
    }
}

/// A thin singular value decomposition `A = U diag(s) Vᵀ`, singular values descending.
pub struct Svd {
    /// Left singular vectors (rows × k).
    pub u: Mat,
    /// Singular values, descending.
    pub s: Vec<f64>,
    /// Right singular vectors (cols × k).
    pub v: Mat,
}

impl Mat {
    /// The transpose.
    pub fn t(&self) -> Mat {
        let mut out = Mat::zeros(self.cols, self.rows);
        for i in 0..self.rows {
            for j in 0..self.cols {
                out.data[j * self.rows + i] = self.data[i * self.cols + j];
            }
        }
        out
    }

    /// `self + k · other` (same shape).
    pub fn add_scaled(&self, other: &Mat, k: f64) -> Result<Mat, LinalgError> {
        if self.rows != other.rows || self.cols != other.cols {
            return Err(LinalgError::Invalid(format!(
                "cannot add {}×{} and {}×{}",
                self.rows, self.cols, other.rows, other.cols
            )));
        }
        let mut out = self.clone();
        for (a, b) in out.data.iter_mut().zip(&other.data) {
            *a += k * b;
        }
        Ok(out)
    }

    /// `k · self`.
    pub fn scaled(&self, k: f64) -> Mat {
        let mut out = self.clone();
        out.data.iter_mut().for_each(|v| *v *= k);
        out
    }

    /// The block of `rows` × `cols` entries from `(r0, c0)`.
    pub fn block(&self, r0: usize, c0: usize, rows: usize, cols: usize) -> Mat {
        let mut out = Mat::zeros(rows, cols);
        for i in 0..rows {
            out.data[i * cols..(i + 1) * cols]
                .copy_from_slice(&self.data[(r0 + i) * self.cols + c0..][..cols]);
        }
        out
    }

    /// Writes `b` into `self` from `(r0, c0)`.
    pub fn set_block(&mut self, r0: usize, c0: usize, b: &Mat) {
        for i in 0..b.rows {
            let dst = (r0 + i) * self.cols + c0;
            self.data[dst..dst + b.cols].copy_from_slice(b.row(i));
        }
    }

    /// The largest absolute entry (0 for an empty matrix).
    pub fn max_abs(&self) -> f64 {
        self.data.iter().fold(0.0, |m, v| m.max(v.abs()))
    }

    /// The entries, row-major.
    pub fn as_slice(&self) -> &[f64] {
        &self.data
    }

    /// The eigenvalues of a square matrix (real Schur form, QR iterations), sorted by
    /// decreasing modulus, then by decreasing imaginary part.
    pub fn eigenvalues(&self) -> Result<Vec<Cplx>, LinalgError> {
        if self.rows != self.cols {
            return Err(LinalgError::Invalid(format!(
                "eigenvalues need a square matrix, not {}×{}",
                self.rows, self.cols
            )));
        }
        if self.rows == 0 {
            return Ok(Vec::new());
        }
        let m = faer::MatRef::from_row_major_slice(&self.data, self.rows, self.cols);
        let ev = m.eigenvalues().map_err(|_| LinalgError::NotConverged {
            step: "eigenvalue iteration",
        })?;
        let mut out: Vec<Cplx> = ev.iter().map(|z| Cplx { re: z.re, im: z.im }).collect();
        sort_cplx(&mut out);
        Ok(out)
    }

    /// The thin singular value decomposition.
    pub fn svd(&self) -> Result<Svd, LinalgError> {
        let k = self.rows.min(self.cols);
        if k == 0 {
            return Ok(Svd {
                u: Mat::zeros(self.rows, 0),
                s: Vec::new(),
                v: Mat::zeros(self.cols, 0),
            });
        }
        let m = faer::MatRef::from_row_major_slice(&self.data, self.rows, self.cols);
        let d = m.thin_svd().map_err(|_| LinalgError::NotConverged {
            step: "singular value decomposition",
        })?;
        let s: Vec<f64> = (0..k).map(|i| d.S()[i]).collect();
        let (u, v) = (from_faer(d.U()), from_faer(d.V()));
        // faer returns them descending; make sure, permuting the vectors with them
        let mut idx: Vec<usize> = (0..k).collect();
        idx.sort_by(|&a, &b| s[b].total_cmp(&s[a]));
        let mut su = Mat::zeros(self.rows, k);
        let mut sv = Mat::zeros(self.cols, k);
        for (new, &old) in idx.iter().enumerate() {
            for i in 0..self.rows {
                su.set(i, new, u.get(i, old));
            }
            for i in 0..self.cols {
                sv.set(i, new, v.get(i, old));
            }
        }
        Ok(Svd {
            u: su,
            s: idx.iter().map(|&i| s[i]).collect(),
            v: sv,
        })
    }

    /// Numerical rank: singular values above `rtol` times the largest.
    pub fn rank(&self, rtol: f64) -> Result<usize, LinalgError> {
        let s = self.svd()?.s;
        let top = s.first().copied().unwrap_or(0.0);
        Ok(s.iter().filter(|&&v| v > rtol * top && v > 0.0).count())
    }

    /// The inverse of a square matrix; `None` when its reciprocal condition number (smallest over
    /// largest singular value) is below `rcond`.
    pub fn inverse(&self, rcond: f64) -> Result<Option<Mat>, LinalgError> {
        if self.rows != self.cols {
            return Err(LinalgError::Invalid(format!(
                "only a square matrix has an inverse, not {}×{}",
                self.rows, self.cols
            )));
        }
        self.pinv_checked(rcond)
    }

    /// The Moore–Penrose pseudo-inverse of a matrix of full rank (least squares for a tall
    /// matrix, minimum norm for a wide one); `None` when the rank is not full to `rcond`.
    pub fn pinv_checked(&self, rcond: f64) -> Result<Option<Mat>, LinalgError> {
        let d = self.svd()?;
        let k = d.s.len();
        let top = d.s.first().copied().unwrap_or(0.0);
        if k == 0 || d.s[k - 1] <= rcond * top || d.s[k - 1] == 0.0 {
            return Ok(None);
        }
        // V diag(1/s) Uᵀ
        let mut vs = d.v.clone();
        for i in 0..vs.rows {
            for j in 0..k {
                vs.set(i, j, vs.get(i, j) / d.s[j]);
            }
        }
        Ok(Some(vs.mul(&d.u.t())?))
    }

    /// Reciprocal condition number (smallest over largest singular value; 0 when singular).
    pub fn rcond(&self) -> Result<f64, LinalgError> {
        let s = self.svd()?.s;
        match (s.first(), s.last()) {
            (Some(&a), Some(&b)) if a > 0.0 => Ok(b / a),
            _ => Ok(0.0),
        }
    }
}

/// The finite generalised eigenvalues λ of the square pencil `A − λE` (QZ): those with
/// `|β| > tol·|α|`, sorted as `eigenvalues` sorts.
pub fn generalized_eigenvalues(a: &Mat, e: &Mat, tol: f64) -> Result<Vec<Cplx>, LinalgError> {
    if a.rows != a.cols || e.rows != a.rows || e.cols != a.cols {
        return Err(LinalgError::Invalid(format!(
            "a pencil needs two square matrices of one size, not {}×{} and {}×{}",
            a.rows, a.cols, e.rows, e.cols
        )));
    }
    if a.rows == 0 {
        return Ok(Vec::new());
    }
    let am = faer::MatRef::from_row_major_slice(&a.data, a.rows, a.cols);
    let em = faer::MatRef::from_row_major_slice(&e.data, e.rows, e.cols);
    let g = am
        .generalized_eigen(em)
        .map_err(|_| LinalgError::NotConverged {
            step: "QZ iteration",
        })?;
    let (sa, sb) = (g.S_a(), g.S_b());
    let mut out = Vec::new();
    for i in 0..a.rows {
        let (al, be) = (sa[i], sb[i]);
        let bm = be.re.hypot(be.im);
        let am_ = al.re.hypot(al.im);
        if bm > tol * am_.max(f64::MIN_POSITIVE) {
            // α / β
            let d = be.re * be.re + be.im * be.im;
            out.push(Cplx {
                re: (al.re * be.re + al.im * be.im) / d,
                im: (al.im * be.re - al.re * be.im) / d,
            });
        }
    }
    sort_cplx(&mut out);
    Ok(out)
}

/// Sorts by decreasing modulus, then decreasing imaginary part (conjugate pairs: + first).
pub fn sort_cplx(v: &mut [Cplx]) {
    v.sort_by(|a, b| {
        b.abs()
            .total_cmp(&a.abs())
            .then(b.im.total_cmp(&a.im))
            .then(b.re.total_cmp(&a.re))
    });
}

/// Lagged cross-products of two column-major blocks of `n` samples:
/// `R[a][b] = Σ_{t=0}^{n−1−δ} x_a(t) · y_b(t+δ)` for the `cx` columns of `x` and `cy` of `y`, as
/// one sequential GEMM (deterministic: no thread-dependent reduction order).
pub fn lagged_products(x: &[f64], cx: usize, y: &[f64], cy: usize, n: usize, delta: usize) -> Mat {
    lagged_products_strided(x, cx, y, cy, n, n, delta)
}

/// `lagged_products` over the first `n` samples of columns `stride` apart (≥ n): the first part
/// of every channel of a record, without copying it out (the order scan's estimation part).
pub fn lagged_products_strided(
    x: &[f64],
    cx: usize,
    y: &[f64],
    cy: usize,
    n: usize,
    stride: usize,
    delta: usize,
) -> Mat {
    let mut out = Mat::zeros(cx, cy);
    if delta >= n || cx == 0 || cy == 0 {
        return out;
    }
    let m = n - delta;
    let xm = faer::MatRef::from_column_major_slice_with_stride(
        &x[..(cx - 1) * stride + n],
        n,
        cx,
        stride,
    );
    let ym = faer::MatRef::from_column_major_slice_with_stride(
        &y[..(cy - 1) * stride + n],
        n,
        cy,
        stride,
    );
    let lhs = xm.subrows(0, m).transpose();
    let rhs = ym.subrows(delta, m);
    let mut dst = faer::Mat::<f64>::zeros(cx, cy);
    faer::linalg::matmul::matmul(
        dst.as_mut(),
        faer::Accum::Replace,
        lhs,
        rhs,
        1.0,
        faer::Par::Seq,
    );
    for i in 0..cx {
        for j in 0..cy {
            out.set(i, j, dst[(i, j)]);
        }
    }
    out
}

/// The Cholesky factor `L` (lower, `G = L Lᵀ`) of the leading block of a symmetric matrix
/// that is positive definite, and that block's size: the factorisation stops at the first pivot
/// at most `tol` × the largest diagonal entry (where the next column is, to that tolerance, a
/// combination of the ones before). Every leading block of `L` is the factor of that leading
/// block of `G` — what an order-recursive fit reads all its orders from.
pub fn cholesky_prefix(g: &Mat, tol: f64) -> (Mat, usize) {
    let d = g.rows;
    let mut l = Mat::zeros(d, d);
    let big = (0..d).map(|i| g.get(i, i)).fold(0.0f64, f64::max);
    for j in 0..d {
        let mut s = g.get(j, j);
        for k in 0..j {
            s -= l.get(j, k) * l.get(j, k);
        }
        if !s.is_finite() || s <= tol * big {
            return (l, j);
        }
        let p = s.sqrt();
        l.set(j, j, p);
        for i in j + 1..d {
            let mut v = g.get(i, j);
            for k in 0..j {
                v -= l.get(i, k) * l.get(j, k);
            }
            l.set(i, j, v / p);
        }
    }
    (l, d)
}

/// Accumulates the normal equations of a block of regression rows: `G += Φᵀ Φ`, `h += Φᵀ t`,
/// for the row-major `rows × cols` matrix `phi` and the targets `t` (one per row), as one
/// sequential GEMM (deterministic).
pub fn accumulate_normal(g: &mut Mat, h: &mut [f64], phi: &[f64], t: &[f64], rows: usize) {
    let cols = g.cols;
    if rows == 0 || cols == 0 {
        return;
    }
    let pm = faer::MatRef::from_row_major_slice(&phi[..rows * cols], rows, cols);
    let mut acc = faer::MatMut::from_row_major_slice_mut(&mut g.data, cols, cols);
    faer::linalg::matmul::matmul(
        acc.as_mut(),
        faer::Accum::Add,
        pm.transpose(),
        pm,
        1.0,
        faer::Par::Seq,
    );
    for (r, &tv) in t[..rows].iter().enumerate() {
        if tv != 0.0 {
            for (hj, pj) in h.iter_mut().zip(&phi[r * cols..(r + 1) * cols]) {
                *hj += pj * tv;
            }
        }
    }
}

/// The Cholesky factor `L` (lower, `G = L Lᵀ`) of a symmetric positive *semi*definite matrix,
/// and its rank: a pivot at most `tol` × the largest diagonal entry marks a column that is, to
/// that tolerance, a combination of the ones before; its column of `L` is left zero and the
/// factorisation goes on. `L` is then the lower-triangular factor of the LQ decomposition of
/// any data matrix whose Gram matrix `G` is — the R factor a subspace identification reads,
/// without the data matrix.
pub fn cholesky_semidefinite(g: &Mat, tol: f64) -> (Mat, usize) {
    let d = g.rows;
    let mut l = Mat::zeros(d, d);
    let big = (0..d).map(|i| g.get(i, i)).fold(0.0f64, f64::max);
    let mut rank = 0;
    for j in 0..d {
        let lj: Vec<f64> = l.row(j)[..j].to_vec();
        let s = g.get(j, j) - lj.iter().map(|v| v * v).sum::<f64>();
        if !s.is_finite() || s <= tol * big {
            continue;
        }
        rank += 1;
        let p = s.sqrt();
        l.set(j, j, p);
        for i in j + 1..d {
            let li = &l.row(i)[..j];
            let v = g.get(i, j) - li.iter().zip(&lj).map(|(a, b)| a * b).sum::<f64>();
            l.set(i, j, v / p);
        }
    }
    (l, rank)
}

/// Solves `G X = B` for a symmetric positive definite `G` by Cholesky; `None` when `G` is not
/// numerically positive definite.
pub fn solve_spd(g: &Mat, b: &Mat) -> Option<Mat> {
    let gm = faer::MatRef::from_row_major_slice(&g.data, g.rows, g.cols);
    let bm = faer::MatRef::from_row_major_slice(&b.data, b.rows, b.cols);
    let llt = gm.llt(faer::Side::Lower).ok()?;
    use faer::linalg::solvers::Solve;
    let x = llt.solve(bm);
    let out = from_faer(x.as_ref());
    if out.data.iter().all(|v| v.is_finite()) {
        Some(out)
    } else {
        None
    }
}

/// Solves `A X = B` for a square `A` by LU with partial pivoting; `None` when `A` is singular.
pub fn solve_general(a: &Mat, b: &Mat) -> Option<Mat> {
    let am = faer::MatRef::from_row_major_slice(&a.data, a.rows, a.cols);
    let bm = faer::MatRef::from_row_major_slice(&b.data, b.rows, b.cols);
    use faer::linalg::solvers::Solve;
    let x = am.partial_piv_lu().solve(bm);
    let out = from_faer(x.as_ref());
    if out.data.iter().all(|v| v.is_finite()) {
        Some(out)
    } else {
        None
    }
}

/// Eigenvalues (ascending) and eigenvectors (columns) of a symmetric matrix.
pub fn symmetric_eigen(g: &Mat) -> Result<(Vec<f64>, Mat), LinalgError> {
    let gm = faer::MatRef::from_row_major_slice(&g.data, g.rows, g.cols);
    let e = gm
        .self_adjoint_eigen(faer::Side::Lower)
        .map_err(|_| LinalgError::NotConverged {
            step: "symmetric eigendecomposition",
        })?;
    let s = e.S();
    let vals: Vec<f64> = (0..g.rows).map(|i| s[i]).collect();
    Ok((vals, from_faer(e.U())))
}

/// A complex number as the FFT and faer crates share it (num-complex).
pub type C64 = faer::c64;

/// The regularised pseudo-inverse of the row-major complex `rows × cols` matrix `a`, by its SVD
/// A = U Σ Vᴴ: A⁺ = V Σ⁺ Uᴴ with σ⁺ = 1/σ for σ > `rcond`·σ_max (0 otherwise) when `lambda` is
/// 0, or the Tikhonov filter σ⁺ = σ / (σ² + (λ·σ_max)²) when `lambda` > 0 (then `rcond` still
/// drops what lies below it). Returns A⁺ (row-major `cols × rows`) and the singular values,
/// descending.
pub fn complex_pinv(
    a: &[C64],
    rows: usize,
    cols: usize,
    rcond: f64,
    lambda: f64,
) -> Result<(Vec<C64>, Vec<f64>), LinalgError> {
    complex_pinv_with(a, rows, cols, rcond, |_| lambda)
}

/// As `complex_pinv`, the relative Tikhonov parameter given by `lambda(σ_max)` once the
/// singular values are known (a rule stated in absolute terms divides by σ_max).
pub fn complex_pinv_with(
    a: &[C64],
    rows: usize,
    cols: usize,
    rcond: f64,
    lambda: impl FnOnce(f64) -> f64,
) -> Result<(Vec<C64>, Vec<f64>), LinalgError> {
    let k = rows.min(cols);
    let zero = C64::new(0.0, 0.0);
    if k == 0 {
        return Ok((vec![zero; rows * cols], Vec::new()));
    }
    if a.len() != rows * cols {
        return Err(LinalgError::Invalid(format!(
            "{} values for a {rows}×{cols} matrix",
            a.len()
        )));
    }
    let m = faer::MatRef::from_row_major_slice(a, rows, cols);
    let d = m.thin_svd().map_err(|_| LinalgError::NotConverged {
        step: "singular value decomposition",
    })?;
    let s: Vec<f64> = (0..k).map(|i| d.S()[i].re).collect();
    let smax = s.iter().fold(0.0f64, |x, y| x.max(*y));
    let lambda = lambda(smax);
    let (u, v) = (d.U(), d.V());
    let mut out = vec![zero; cols * rows];
    for (c, &sc) in s.iter().enumerate() {
        if sc.is_nan() || sc <= rcond * smax || sc == 0.0 {
            continue;
        }
        let f = if lambda > 0.0 {
            sc / (sc * sc + (lambda * smax).powi(2))
        } else {
            1.0 / sc
        };
        for i in 0..cols {
            let vi = v[(i, c)] * f;
            for j in 0..rows {
                out[i * rows + j] += vi * u[(j, c)].conj();
            }
        }
    }
    let mut sorted = s;
    sorted.sort_by(|x, y| y.total_cmp(x));
    Ok((out, sorted))
}

/// Solves the complex `A X = B` (`A` row-major `n × n`, `B` row-major `n × cols`) by LU with
/// partial pivoting; returns X row-major, `None` when `A` is singular.
pub fn complex_solve(a: &[C64], n: usize, b: &[C64], cols: usize) -> Option<Vec<C64>> {
    if a.len() != n * n || b.len() != n * cols {
        return None;
    }
    let am = faer::MatRef::from_row_major_slice(a, n, n);
    let bm = faer::MatRef::from_row_major_slice(b, n, cols);
    use faer::linalg::solvers::Solve;
    let x = am.partial_piv_lu().solve(bm);
    let mut out = Vec::with_capacity(n * cols);
    for i in 0..n {
        for j in 0..cols {
            out.push(x[(i, j)]);
        }
    }
    out.iter()
        .all(|v| v.re.is_finite() && v.im.is_finite())
        .then_some(out)
}

/// Inverts the Hermitian positive definite row-major `n × n` matrix `a` in place (Gauss–Jordan
/// without pivoting, which positive definiteness makes safe); false, with `a` undefined, when a
/// pivot is not positive. For the many small per-line systems of the spectral preconditioners.
pub fn hermitian_pd_invert(a: &mut [C64], n: usize) -> bool {
    if a.len() != n * n {
        return false;
    }
    for k in 0..n {
        let piv = a[k * n + k].re;
        if !(piv > 0.0 && piv.is_finite()) {
            return false;
        }
        let inv = 1.0 / piv;
        // row k scaled, then eliminated from every other row; column k becomes the inverse's
        for j in 0..n {
            a[k * n + j] *= inv;
        }
        a[k * n + k] = C64::new(inv, 0.0);
        for i in 0..n {
            if i == k {
                continue;
            }
            let f = a[i * n + k];
            if f == C64::new(0.0, 0.0) {
                continue;
            }
            for j in 0..n {
                let akj = a[k * n + j];
                a[i * n + j] -= f * akj;
            }
            a[i * n + k] = -f * inv;
        }
    }
    true
}

/// The eigenvector of the smallest eigenvalue of a Hermitian row-major `n × n` matrix, with that
/// eigenvalue.
pub fn hermitian_min_eigen(a: &[C64], n: usize) -> Result<(f64, Vec<C64>), LinalgError> {
    if n == 0 || a.len() != n * n {
        return Err(LinalgError::Invalid(format!(
            "{} values for a {n}×{n} matrix",
            a.len()
        )));
    }
    let m = faer::MatRef::from_row_major_slice(a, n, n);
    let e = m
        .self_adjoint_eigen(faer::Side::Lower)
        .map_err(|_| LinalgError::NotConverged {
            step: "Hermitian eigendecomposition",
        })?;
    let vals: Vec<f64> = (0..n).map(|i| e.S()[i].re).collect();
    let (mut at, mut best) = (0, f64::INFINITY);
    for (i, v) in vals.iter().enumerate() {
        if *v < best {
            (at, best) = (i, *v);
        }
    }
    let u = e.U();
    Ok((best, (0..n).map(|i| u[(i, at)]).collect()))
}

fn from_faer(m: faer::MatRef<'_, f64>) -> Mat {
    let mut out = Mat::zeros(m.nrows(), m.ncols());
    for i in 0..m.nrows() {
        for j in 0..m.ncols() {
            out.set(i, j, m[(i, j)]);
        }
    }
    out
}

impl fmt::Debug for Mat {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "Mat{:?}", self.to_rows())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn product_and_exponential() {
        let a = Mat::from_rows(&[vec![1.0, 2.0], vec![3.0, 4.0]]).unwrap();
        let p = a.mul(&Mat::identity(2)).unwrap();
        assert_eq!(p, a);
        let aa = a.mul(&a).unwrap();
        assert_eq!(aa.to_rows(), vec![vec![7.0, 10.0], vec![15.0, 22.0]]);
        // exp of a rotation generator is a rotation
        let w = 0.3;
        let r = Mat::from_rows(&[vec![0.0, -w], vec![w, 0.0]])
            .unwrap()
            .expm()
            .unwrap();
        assert!((r.get(0, 0) - w.cos()).abs() < 1e-14);
        assert!((r.get(1, 0) - w.sin()).abs() < 1e-14);
        assert!(Mat::from_rows(&[vec![1.0], vec![1.0, 2.0]]).is_err());
        // lagged products against the definition
        let x = [1.0, 2.0, 3.0, 4.0, 10.0, 20.0, 30.0, 40.0]; // two columns of 4
        let r = lagged_products(&x, 2, &x, 2, 4, 1);
        assert_eq!(r.get(0, 1), 1.0 * 20.0 + 2.0 * 30.0 + 3.0 * 40.0);
        assert_eq!(r.get(1, 0), 10.0 * 2.0 + 20.0 * 3.0 + 30.0 * 4.0);
        // SPD solve and eigenvalues
        let g = Mat::from_rows(&[vec![4.0, 1.0], vec![1.0, 3.0]]).unwrap();
        let b = Mat::from_rows(&[vec![1.0], vec![2.0]]).unwrap();
        let sol = solve_spd(&g, &b).unwrap();
        assert!((4.0 * sol.get(0, 0) + sol.get(1, 0) - 1.0).abs() < 1e-14);
        let (ev, _) = symmetric_eigen(&g).unwrap();
        assert!((ev[0] + ev[1] - 7.0).abs() < 1e-12 && ev[0] < ev[1]);
        assert!(solve_spd(
            &Mat::from_rows(&[vec![1.0, 1.0], vec![1.0, 1.0]]).unwrap(),
            &b
        )
        .is_none());
        assert!(a.mul(&Mat::zeros(3, 1)).is_err());
    }

    #[test]
    fn the_exponential_refuses_arguments_that_need_unbounded_work() {
        // nalgebra's squarings grow with log₂ of the norm: an infinite entry made it loop for
        // 2⁶⁴ squarings. Refused at once, naming the entry or the norm.
        // (`from_rows` refuses non-finite entries; arithmetic such as A·T can still make them)
        let mut m = Mat::zeros(2, 2);
        m.set(0, 1, f64::INFINITY);
        let e = m.expm().unwrap_err().to_string();
        assert!(e.contains("inf at row 1, column 2"), "{e}");
        m.set(0, 1, f64::NAN);
        let e = m.expm().unwrap_err().to_string();
        assert!(e.contains("NaN"), "{e}");
        // finite entries whose norm overflows
        let e = Mat::from_rows(&[vec![1.7e308], vec![1.7e308]])
            .unwrap()
            .expm()
            .unwrap_err();
        assert!(e.to_string().contains("square"), "{e}");
        let e = Mat::from_rows(&[vec![1.7e308, 0.0], vec![1.7e308, 0.0]])
            .unwrap()
            .expm()
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("1-norm inf") && e.contains("4294967295 squarings"),
            "{e}"
        );
        let big = Mat::from_rows(&[vec![-1e300, 0.0], vec![1e300, -1e300]]).unwrap();
        let e = big.expm().unwrap_err().to_string();
        assert!(e.contains("would need 996 squarings"), "{e}");
        // below the bound it still works: a stiff but stable argument, its fast part decayed
        // to 0 and its slow part right to the 2³⁸·ε ≈ 3e-5 that 38 squarings leave
        let stiff = Mat::from_rows(&[vec![-1e12, 0.0], vec![0.0, -1.0]]).unwrap();
        assert_eq!(expm_squarings(&stiff), 38);
        let r = stiff.expm().unwrap();
        assert!(r.get(0, 0).abs() < 1e-12, "{}", r.get(0, 0));
        assert!(
            (r.get(1, 1) / (-1f64).exp() - 1.0).abs() < 1e-4,
            "{}",
            r.get(1, 1)
        );
    }
}

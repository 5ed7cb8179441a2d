//! The one adapter over the dense linear-algebra crates (faer for factorisations, nalgebra for the
//! matrix exponential and small fixed-size work), so that a version bump of either touches this
//! file only. The currency is `Mat`, a plain row-major `f64` matrix.

use std::fmt;

/// A dense row-major matrix of `f64`.
#[derive(Clone, PartialEq)]
pub struct Mat {
    rows: usize,
    cols: usize,
    data: Vec<f64>,
}

/// A shape or numerical failure in a matrix operation.
#[derive(Debug, Clone, PartialEq)]
pub struct LinalgError(pub String);

impl fmt::Display for LinalgError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for LinalgError {}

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
                return Err(LinalgError(format!(
                    "row {i} has {} entries but row 0 has {c}; a matrix must be rectangular",
                    row.len()
                )));
            }
            if let Some(j) = row.iter().position(|v| !v.is_finite()) {
                return Err(LinalgError(format!(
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
            return Err(LinalgError(format!(
                "cannot multiply {}×{} by {}×{}",
                self.rows, self.cols, other.rows, other.cols
            )));
        }
        let a = faer::MatRef::from_row_major_slice(&self.data, self.rows, self.cols);
        let b = faer::MatRef::from_row_major_slice(&other.data, other.rows, other.cols);
        let p = a * b;
        Ok(from_faer(p.as_ref()))
    }

    /// The matrix exponential `e^A` (Padé approximation with scaling and squaring).
    pub fn expm(&self) -> Result<Mat, LinalgError> {
        if self.rows != self.cols {
            return Err(LinalgError(format!(
                "the matrix exponential needs a square matrix, not {}×{}",
                self.rows, self.cols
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
            return Err(LinalgError(
                "the matrix exponential overflowed; is the system extremely fast for this fs?"
                    .into(),
            ));
        }
        Ok(out)
    }
}

/// Lagged cross-products of two column-major blocks of `n` samples:
/// `R[a][b] = Σ_{t=0}^{n−1−δ} x_a(t) · y_b(t+δ)` for the `cx` columns of `x` and `cy` of `y`, as
/// one sequential GEMM (deterministic: no thread-dependent reduction order).
pub fn lagged_products(x: &[f64], cx: usize, y: &[f64], cy: usize, n: usize, delta: usize) -> Mat {
    let mut out = Mat::zeros(cx, cy);
    if delta >= n || cx == 0 || cy == 0 {
        return out;
    }
    let m = n - delta;
    let xm = faer::MatRef::from_column_major_slice(x, n, cx);
    let ym = faer::MatRef::from_column_major_slice(y, n, cy);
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
        .map_err(|_| LinalgError("the symmetric eigendecomposition did not converge".into()))?;
    let s = e.S();
    let vals: Vec<f64> = (0..g.rows).map(|i| s[i]).collect();
    Ok((vals, from_faer(e.U())))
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
}

//! Stability analysis of state-space models (thesis sec. 5.3, 5.5): poles, transmission zeros,
//! Markov parameters and the relative order.
//!
//! Transmission zeros are the finite values z where the system pencil
//! `[[zI − Φ, −Γ], [C, D]]` loses rank. They are computed as Emami-Naeini and Van Dooren (1982)
//! do: orthogonal deflations remove the infinite zeros until the feed-through is square and
//! invertible — first for the system, then for its dual — and the zeros are then the eigenvalues
//! of `Φr − Γr Dr⁻¹ Cr`. This works for square and non-square systems alike; a tall system (more
//! responses than drives) generically has no zeros.

use super::{ModelError, StateSpace};
use crate::linalg::{Cplx, Mat};

/// Relative rank tolerance of the deflations.
const RANK_TOL: f64 = 1e-10;

impl StateSpace {
    /// The poles: eigenvalues of Φ (sec. 5.3.3), by decreasing modulus.
    pub fn poles(&self) -> Result<Vec<Cplx>, ModelError> {
        Ok(self.phi().eigenvalues()?)
    }

    /// True when every pole lies strictly inside the unit circle.
    pub fn is_stable(&self) -> Result<bool, ModelError> {
        Ok(spectral_radius(&self.poles()?) < 1.0)
    }

    /// The Markov parameters h_0 = D, h_i = C Φ^{i−1} Γ for i = 1…count−1 (eq. 5.10).
    pub fn markov(&self, count: usize) -> Result<Vec<Mat>, ModelError> {
        let mut out = vec![self.d().clone()];
        let mut pg = self.gamma().clone(); // Φ^{i−1} Γ
        for _ in 1..count {
            out.push(self.c().mul(&pg)?);
            pg = self.phi().mul(&pg)?;
        }
        Ok(out)
    }

    /// The relative order m = min{i : h_i ≠ 0} (eq. 5.11) and h_m. "≠ 0" is judged relative to
    /// the largest of h_0 … h_n: below 1e-9 of it counts as zero, so that the rounding-level
    /// direct terms an identification leaves (b_0 ≈ 1e-11 of the other terms) do not turn a
    /// delay of one sample into none. A model whose Markov parameters all vanish is an error.
    pub fn relative_order(&self) -> Result<(usize, Mat), ModelError> {
        let h = self.markov(self.states() + 1)?;
        let top = h.iter().map(|m| m.max_abs()).fold(0.0, f64::max);
        if top == 0.0 {
            return Err(ModelError::Shape(
                "the model's output does not depend on its input (all Markov parameters are \
                 zero), so it has no relative order and no inverse"
                    .into(),
            ));
        }
        let m = h.iter().position(|x| x.max_abs() > 1e-9 * top).unwrap_or(0);
        Ok((m, h[m].clone()))
    }

    /// The transmission zeros (finite), by decreasing modulus.
    pub fn zeros(&self) -> Result<Vec<Cplx>, ModelError> {
        let s = System {
            a: self.phi().clone(),
            b: self.gamma().clone(),
            c: self.c().clone(),
            d: self.d().clone(),
        };
        let (p, m) = (self.outputs(), self.inputs());
        let r = reduce(s)?;
        let r = reduce(r.dual())?.dual();
        if r.d.rows() == r.d.cols() && r.d.rows() < p.min(m) {
            return Err(ModelError::Shape(format!(
                "the model's transfer matrix has normal rank {} < min(outputs, inputs) = {}: some \
                 combination of responses cannot be influenced by the drives (or some combination \
                 of drives has no effect), so its zeros are not isolated and it has no inverse",
                r.d.rows(),
                p.min(m)
            )));
        }
        if r.d.rows() != r.d.cols() {
            return Err(ModelError::Shape(format!(
                "the system's normal rank is deficient (its transfer matrix has rank below \
                 min(outputs, inputs) at every frequency); the zeros are not isolated (reduced \
                 feed-through {}×{})",
                r.d.rows(),
                r.d.cols()
            )));
        }
        if r.a.rows() == 0 {
            return Ok(Vec::new());
        }
        if r.d.rows() == 0 {
            return Ok(r.a.eigenvalues()?);
        }
        let dinv = r.d.inverse(RANK_TOL)?.ok_or_else(|| {
            ModelError::Shape(
                "the reduced feed-through is singular; the zeros are not isolated".into(),
            )
        })?;
        let a = r.a.add_scaled(&r.b.mul(&dinv)?.mul(&r.c)?, -1.0)?;
        Ok(a.eigenvalues()?)
    }
}

/// The largest modulus (0 for none).
pub fn spectral_radius(v: &[Cplx]) -> f64 {
    v.iter().map(|z| z.abs()).fold(0.0, f64::max)
}

/// Samples for the free response of poles `v` (all inside the unit circle) to decay by 1e-6:
/// ln 1e-6 / ln ρ with ρ the spectral radius (0 for a static system; capped at 1e8 for a pole
/// on the unit circle, which never settles).
pub fn settling_samples(v: &[Cplx]) -> usize {
    let r = spectral_radius(v);
    if r <= 0.0 {
        return 0;
    }
    ((1e-6f64).ln() / r.min(1.0 - 1e-8).ln()).ceil().min(1e8) as usize
}

#[derive(Clone)]
struct System {
    a: Mat,
    b: Mat,
    c: Mat,
    d: Mat,
}

impl System {
    fn dual(self) -> System {
        System {
            a: self.a.t(),
            b: self.c.t(),
            c: self.b.t(),
            d: self.d.t(),
        }
    }
}

/// Full orthogonal bases from an SVD: `(U (rows×rows), rank)` of `m`, the first `rank` columns
/// spanning its range. Built from the thin SVD of `[m, I]`-completed by Gram–Schmidt.
fn row_compression(m: &Mat, scale: f64) -> Result<(Mat, usize), ModelError> {
    let rows = m.rows();
    let svd = m.svd()?;
    let rank = svd
        .s
        .iter()
        .filter(|&&s| s > RANK_TOL * scale && s > 0.0)
        .count();
    Ok((complete_basis(&svd.u, rank, rows), rank))
}

/// An orthogonal `n × n` matrix whose first `k` columns are the first `k` columns of `u`.
fn complete_basis(u: &Mat, k: usize, n: usize) -> Mat {
    let mut cols: Vec<Vec<f64>> = (0..k)
        .map(|j| (0..n).map(|i| u.get(i, j)).collect())
        .collect();
    for e in 0..n {
        if cols.len() == n {
            break;
        }
        let mut v = vec![0.0; n];
        v[e] = 1.0;
        for _ in 0..2 {
            for c in &cols {
                let dot: f64 = c.iter().zip(&v).map(|(a, b)| a * b).sum();
                for (vi, ci) in v.iter_mut().zip(c) {
                    *vi -= dot * ci;
                }
            }
        }
        let norm = v.iter().map(|x| x * x).sum::<f64>().sqrt();
        if norm > 1e-8 {
            v.iter_mut().for_each(|x| *x /= norm);
            cols.push(v);
        }
    }
    let mut out = Mat::zeros(n, n);
    for (j, c) in cols.iter().enumerate() {
        for (i, v) in c.iter().enumerate() {
            out.set(i, j, *v);
        }
    }
    out
}

/// Deflates infinite zeros until D has full row rank, keeping the finite zeros (the procedure
/// "reduce" of Emami-Naeini and Van Dooren).
fn reduce(mut s: System) -> Result<System, ModelError> {
    let scale = [&s.a, &s.b, &s.c, &s.d]
        .iter()
        .map(|m| m.max_abs())
        .fold(0.0, f64::max)
        .max(f64::MIN_POSITIVE);
    loop {
        let (n, p) = (s.a.rows(), s.d.rows());
        if p == 0 {
            return Ok(s);
        }
        // rows of D: Uᵀ D = [D1; 0]
        let (u, rho) = row_compression(&s.d, scale)?;
        if rho == p {
            return Ok(s);
        }
        let ut = u.t();
        let dt = ut.mul(&s.d)?;
        let ct = ut.mul(&s.c)?;
        let d1 = dt.block(0, 0, rho, dt.cols());
        let c1 = ct.block(0, 0, rho, n);
        let c2 = ct.block(rho, 0, p - rho, n);
        // columns of C2: C2 T = [0, C22], C22 of full column rank μ
        let (v, mu) = row_compression(&c2.t(), scale)?;
        if mu == 0 {
            // those outputs are identically zero: drop them
            s.c = c1;
            s.d = d1;
            continue;
        }
        // T = [null space of C2 (n − μ columns), its row space (μ columns)]
        let mut t = Mat::zeros(n, n);
        t.set_block(0, 0, &v.block(0, mu, n, n - mu));
        t.set_block(0, n - mu, &v.block(0, 0, n, mu));
        let at = t.t().mul(&s.a)?.mul(&t)?;
        let bt = t.t().mul(&s.b)?;
        let c1t = c1.mul(&t)?;
        let k = n - mu;
        let a11 = at.block(0, 0, k, k);
        let a21 = at.block(k, 0, mu, k);
        let b1 = bt.block(0, 0, k, bt.cols());
        let b2 = bt.block(k, 0, mu, bt.cols());
        let c11 = c1t.block(0, 0, rho, k);
        let mut c = Mat::zeros(rho + mu, k);
        c.set_block(0, 0, &c11);
        c.set_block(rho, 0, &a21);
        let mut d = Mat::zeros(rho + mu, s.d.cols());
        d.set_block(0, 0, &d1);
        d.set_block(rho, 0, &b2);
        s = System {
            a: a11,
            b: b1,
            c,
            d,
        };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn m(rows: &[&[f64]]) -> Mat {
        Mat::from_rows(&rows.iter().map(|r| r.to_vec()).collect::<Vec<_>>()).unwrap()
    }

    fn close(z: &[Cplx], want: &[(f64, f64)], tol: f64) {
        assert_eq!(z.len(), want.len(), "{z:?} vs {want:?}");
        for (a, b) in z.iter().zip(want) {
            assert!(
                (a.re - b.0).abs() < tol && (a.im - b.1).abs() < tol,
                "{z:?} vs {want:?}"
            );
        }
    }

    /// Sec. 7.2 in the companion form of eq. 4.17.
    fn siso() -> StateSpace {
        StateSpace::new(
            m(&[&[0.5, 1.0], &[-0.2, 0.0]]),
            m(&[&[0.0], &[0.36]]),
            m(&[&[1.0, 0.0]]),
            m(&[&[0.2]]),
            1.0,
        )
        .unwrap()
    }

    #[test]
    fn published_poles_and_zeros_of_sec_7_2() {
        let s = siso();
        close(
            &s.poles().unwrap(),
            &[(0.25, 0.3708), (0.25, -0.3708)],
            1e-4,
        );
        close(
            &s.zeros().unwrap(),
            &[(0.25, 1.3919), (0.25, -1.3919)],
            1e-4,
        );
        assert!(s.is_stable().unwrap());
        assert_eq!(s.relative_order().unwrap().0, 0);
    }

    #[test]
    fn zeros_of_a_strictly_proper_and_of_a_tall_system() {
        // G(z) = (z − 0.5)(z − 0.2) / ((z − 0.9)(z − 0.8)(z − 0.1)): relative order 1, zeros
        // 0.5, 0.2, in controllable canonical form
        let den = [
            -(0.9 + 0.8 + 0.1),
            0.9 * 0.8 + 0.9 * 0.1 + 0.8 * 0.1,
            -0.9 * 0.8 * 0.1,
        ];
        let a = m(&[
            &[-den[0], -den[1], -den[2]],
            &[1.0, 0.0, 0.0],
            &[0.0, 1.0, 0.0],
        ]);
        let b = m(&[&[1.0], &[0.0], &[0.0]]);
        let c1 = [1.0, -0.7, 0.1]; // (z − 0.5)(z − 0.2)
        let c2 = [1.0, -1.2, 0.35]; // (z − 0.5)(z − 0.7)
        let s = StateSpace::new(a.clone(), b.clone(), m(&[&c1]), m(&[&[0.0]]), 1.0).unwrap();
        close(&s.zeros().unwrap(), &[(0.5, 0.0), (0.2, 0.0)], 1e-9);
        assert_eq!(s.relative_order().unwrap().0, 1);
        // two outputs sharing only the zero at 0.5
        let t = StateSpace::new(a, b, m(&[&c1, &c2]), m(&[&[0.0], &[0.0]]), 1.0).unwrap();
        close(&t.zeros().unwrap(), &[(0.5, 0.0)], 1e-9);
    }

    #[test]
    fn relative_order_counts_pure_delays() {
        // y(k) = x3, a chain of three delays: h_3 = 1
        let a = m(&[&[0.0, 0.0, 0.0], &[1.0, 0.0, 0.0], &[0.0, 1.0, 0.0]]);
        let s = StateSpace::new(
            a,
            m(&[&[1.0], &[0.0], &[0.0]]),
            m(&[&[0.0, 0.0, 1.0]]),
            m(&[&[0.0]]),
            1.0,
        )
        .unwrap();
        let (r, h) = s.relative_order().unwrap();
        assert_eq!((r, h.get(0, 0)), (3, 1.0));
        assert!(s.zeros().unwrap().is_empty());
        let dead =
            StateSpace::new(m(&[&[0.5]]), m(&[&[0.0]]), m(&[&[1.0]]), m(&[&[0.0]]), 1.0).unwrap();
        assert!(dead
            .relative_order()
            .unwrap_err()
            .to_string()
            .contains("does not depend"));
    }
}

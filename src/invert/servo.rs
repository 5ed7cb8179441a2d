//! The linear-quadratic optimal servo-controller (thesis sec. 5.8, 6.3.3, 7.5, App. D): the drives
//! for desired responses when neither the forward nor the reversed inverse is stable.
//!
//! This module owns the discrete algebraic Riccati solver (eq. D.52, by the structured doubling
//! algorithm), the servo gains (K̂ of eq. D.38 from the partitioned P̂ of D.40, D.49–D.51; K1, K2
//! of D.53), the closed loop of eq. D.11 as a state-space model from the reference to the drives,
//! and the estimate of the loop's delay (sec. 5.8.4).

use crate::linalg::{solve_general, Cplx, Mat};
use crate::model::{Kind, StateSpace};
use crate::signal::Signals;

/// Why a servo design failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ServoError {
    /// What was wrong and, where it can be said, how to fix it.
    #[error("{0}")]
    Invalid(String),
    /// A linear-algebra step failed.
    #[error(transparent)]
    Linalg(#[from] crate::linalg::LinalgError),
    /// A model could not be built or used.
    #[error(transparent)]
    Model(#[from] crate::model::ModelError),
    /// Building or combining signals failed.
    #[error(transparent)]
    Signal(#[from] crate::signal::SignalError),
}

/// The stabilising solution of a discrete algebraic Riccati equation.
#[derive(Debug, Clone)]
pub struct Riccati {
    /// P.
    pub p: Mat,
    /// ‖Q + ΦᵀPΦ − ΦᵀPΓ(R + ΓᵀPΓ)⁻¹ΓᵀPΦ − P‖_F / ‖P‖_F.
    pub residual: f64,
    /// Doubling steps taken.
    pub iterations: usize,
}

fn fro(m: &Mat) -> f64 {
    m.as_slice().iter().map(|v| v * v).sum::<f64>().sqrt()
}

fn sym(m: &Mat) -> Mat {
    m.add_scaled(&m.t(), 1.0).expect("square").scaled(0.5)
}

fn inv(m: &Mat, what: &str) -> Result<Mat, ServoError> {
    solve_general(m, &Mat::identity(m.rows()))
        .ok_or_else(|| ServoError::Invalid(format!("{what} is singular")))
}

/// The residual matrix of eq. D.52 at `p`.
pub fn riccati_residual(
    phi: &Mat,
    gamma: &Mat,
    q: &Mat,
    r: &Mat,
    p: &Mat,
) -> Result<Mat, ServoError> {
    let pg = p.mul(gamma)?;
    let s = r.add_scaled(&gamma.t().mul(&pg)?, 1.0)?;
    let k = solve_general(&s, &pg.t().mul(phi)?)
        .ok_or_else(|| ServoError::Invalid("R + ΓᵀPΓ is singular".into()))?;
    let ptp = phi.t().mul(p)?.mul(phi)?;
    let corr = phi.t().mul(&pg)?.mul(&k)?;
    Ok(q.add_scaled(&ptp, 1.0)?
        .add_scaled(&corr, -1.0)?
        .add_scaled(p, -1.0)?)
}

/// Modes with |λ| ≥ 1 that fail the Popov–Belevitch–Hautus test on `[λI − Φ, B]`
/// (`columns = true`) or `[λI − Φ; B]` (`false`).
fn pbh_failures(phi: &Mat, b: &Mat, columns: bool) -> Result<Vec<Cplx>, ServoError> {
    let n = phi.rows();
    let mut bad = Vec::new();
    for z in phi.eigenvalues()? {
        if z.abs() < 1.0 - 1e-9 || z.im < 0.0 {
            continue;
        }
        // real embedding of the complex matrix: [[Re, −Im], [Im, Re]]
        let (re, im) = (phi.scaled(-1.0), Mat::identity(n).scaled(z.im));
        let mut a_re = re.clone();
        for i in 0..n {
            a_re.set(i, i, a_re.get(i, i) + z.re);
        }
        let m = if columns {
            let k = b.cols();
            let mut m = Mat::zeros(2 * n, 2 * (n + k));
            m.set_block(0, 0, &a_re);
            m.set_block(0, n, b);
            m.set_block(0, n + k, &im.scaled(-1.0));
            m.set_block(n, 0, &im);
            m.set_block(n, n + k, &a_re);
            m.set_block(n, 2 * n + k, b);
            m
        } else {
            let k = b.rows();
            let mut m = Mat::zeros(2 * (n + k), 2 * n);
            m.set_block(0, 0, &a_re);
            m.set_block(n, 0, b);
            m.set_block(0, n, &im.scaled(-1.0));
            m.set_block(n + k, 0, &im);
            m.set_block(n + k, n, &a_re);
            m.set_block(2 * n + k, n, b);
            m
        };
        if m.rank(1e-10)? < 2 * n {
            bad.push(z);
        }
    }
    Ok(bad)
}

fn modes(v: &[Cplx]) -> String {
    crate::invert::format_poles(v)
}

/// Solves `P = Q + ΦᵀPΦ − ΦᵀPΓ(R + ΓᵀPΓ)⁻¹ΓᵀPΦ` (eq. D.52) for the stabilising P by the
/// structured doubling algorithm (Chu, Fan and Lin 2005): with A₀ = Φ, G₀ = ΓR⁻¹Γᵀ, H₀ = Q,
/// `W = I + G H`, `A ← A W⁻¹ A`, `G ← G + A W⁻¹ G Aᵀ`, `H ← H + Aᵀ H W⁻¹ A`; H converges
/// quadratically to P. Q must be symmetric positive semi-definite and R positive definite; a
/// mode on or outside the unit circle that the inputs cannot reach (not stabilisable) or that Q
/// does not see (not detectable) is an error naming it.
pub fn dare(phi: &Mat, gamma: &Mat, q: &Mat, r: &Mat) -> Result<Riccati, ServoError> {
    let (n, m) = (phi.rows(), gamma.cols());
    if phi.cols() != n || gamma.rows() != n || q.rows() != n || q.cols() != n {
        return Err(ServoError::Invalid(format!(
            "the Riccati equation needs Φ n×n, Γ n×m and Q n×n; got Φ {}×{}, Γ {}×{}, Q {}×{}",
            phi.rows(),
            phi.cols(),
            gamma.rows(),
            gamma.cols(),
            q.rows(),
            q.cols()
        )));
    }
    if r.rows() != m || r.cols() != m {
        return Err(ServoError::Invalid(format!(
            "R must be {m}×{m} (one row and column per input), not {}×{}",
            r.rows(),
            r.cols()
        )));
    }
    let (qs, rs) = (sym(q), sym(r));
    let (rev, _) = crate::linalg::symmetric_eigen(&rs)?;
    if rev.first().is_none_or(|&v| v <= 0.0) {
        return Err(ServoError::Invalid(
            "R must be positive definite (every drive must cost something)".into(),
        ));
    }
    let (qev, _) = crate::linalg::symmetric_eigen(&qs)?;
    let qmax = qev.iter().fold(0.0f64, |a, &v| a.max(v.abs()));
    if qev
        .first()
        .is_some_and(|&v| v < -1e-12 * qmax.max(f64::MIN_POSITIVE))
    {
        return Err(ServoError::Invalid(
            "Q must be positive semi-definite (no state may earn a reward)".into(),
        ));
    }
    let unreachable = pbh_failures(phi, gamma, true)?;
    if !unreachable.is_empty() {
        return Err(ServoError::Invalid(format!(
            "the model is not stabilisable: its mode(s) {} on or outside the unit circle cannot be \
             moved by the drives, so no feedback stabilises it",
            modes(&unreachable)
        )));
    }
    let unseen = pbh_failures(phi, &qs, false)?;
    if !unseen.is_empty() {
        return Err(ServoError::Invalid(format!(
            "the weights do not see the mode(s) {} on or outside the unit circle (not \
             detectable): weight the states or outputs that move with them in Q",
            modes(&unseen)
        )));
    }
    let rinv = inv(&rs, "R")?;
    let mut a = phi.clone();
    let mut g = sym(&gamma.mul(&rinv)?.mul(&gamma.t())?);
    let mut h = qs.clone();
    let eye = Mat::identity(n);
    let mut iterations = 0;
    for it in 1..=80 {
        iterations = it;
        let w = eye.add_scaled(&g.mul(&h)?, 1.0)?;
        let winv = inv(&w, "I + GH in the doubling step")?;
        let aw = a.mul(&winv)?;
        let a_next = aw.mul(&a)?;
        let g_next = sym(&g.add_scaled(&aw.mul(&g)?.mul(&a.t())?, 1.0)?);
        let h_next = sym(&h.add_scaled(&a.t().mul(&h)?.mul(&winv)?.mul(&a)?, 1.0)?);
        let change = fro(&h_next.add_scaled(&h, -1.0)?) / fro(&h_next).max(f64::MIN_POSITIVE);
        a = a_next;
        g = g_next;
        h = h_next;
        if !h.as_slice().iter().all(|v| v.is_finite()) {
            break;
        }
        if change < 1e-15 || fro(&a) < 1e-300 {
            break;
        }
    }
    if !h.as_slice().iter().all(|v| v.is_finite()) {
        return Err(ServoError::Invalid(
            "the doubling iteration diverged; the Riccati equation has no stabilising solution \
             for these weights"
                .into(),
        ));
    }
    let p = h;
    let residual =
        fro(&riccati_residual(phi, gamma, &qs, &rs, &p)?) / fro(&p).max(f64::MIN_POSITIVE);
    Ok(Riccati {
        p,
        residual,
        iterations,
    })
}

/// An LQ servo design (App. D).
#[derive(Debug, Clone)]
pub struct Design {
    /// The Riccati solution of eq. D.52.
    pub riccati: Riccati,
    /// K̂ = (R + P22)⁻¹ [P12ᵀΦ, P12ᵀΓ] (eq. D.38 with D.40–D.51).
    pub k_hat: Mat,
    /// The integrator gain K1 (eq. D.53).
    pub k1: Mat,
    /// The state-feedback gain K2 (eq. D.53).
    pub k2: Mat,
    /// The closed loop (eq. D.11): reference in (read one step ahead: r(k+1)), drives out; its
    /// state is [x; u].
    pub closed: StateSpace,
    /// The closed loop from the reference to the plant's outputs (eq. D.12).
    pub tracking: StateSpace,
}

/// The weights of the design.
#[derive(Debug, Clone)]
pub struct Weights {
    /// n × n, on the plant state error x_e.
    pub q: Mat,
    /// m × m, on the drive increments w = u_e(k+1).
    pub r: Mat,
}

impl Weights {
    /// The defaults scaled to the plant: Q = CᵀC (the outputs are what must track), R = ρ·s·I
    /// with s the mean squared one-step effect of a drive on the outputs,
    /// s = (‖CΓ‖²_F + ‖D‖²_F) / m, so that `effort` ρ is dimensionless: smaller tracks harder
    /// with larger drives.
    pub fn scaled(plant: &StateSpace, effort: f64) -> Result<Weights, ServoError> {
        let (c, g, d) = (plant.c(), plant.gamma(), plant.d());
        let q = c.t().mul(c)?;
        let cg = c.mul(g)?;
        let m = plant.inputs().max(1) as f64;
        let s = (fro(&cg).powi(2) + fro(d).powi(2)) / m;
        let s = if s > 0.0 { s } else { 1.0 };
        Ok(Weights {
            q,
            r: Mat::identity(plant.inputs()).scaled(effort * s),
        })
    }
}

/// Designs the servo-controller for a square plant (as many outputs as inputs, App. D) with
/// `weights`, following the seven steps at the end of App. D.
pub fn design(plant: &StateSpace, weights: &Weights) -> Result<Design, ServoError> {
    let (n, m, p) = (plant.states(), plant.inputs(), plant.outputs());
    if plant.kind() != Kind::Normal || plant.shift() != 0 {
        return Err(ServoError::Invalid(
            "the servo-controller is designed for a normal (causal) model of the rig".into(),
        ));
    }
    if p != m {
        return Err(ServoError::Invalid(format!(
            "the servo-controller integrates the error of every response and needs as many \
             drives as responses (App. D), not {m} drives for {p} responses; select {m} \
             responses"
        )));
    }
    let (phi, gamma, c, d) = (plant.phi(), plant.gamma(), plant.c(), plant.d());
    // steps 1–3: P from D.52, then P11, P12, P22 (D.49–D.51)
    let riccati = dare(phi, gamma, &weights.q, &weights.r)?;
    let pp = &riccati.p;
    let p12 = phi.t().mul(pp)?.mul(gamma)?;
    let p22 = gamma.t().mul(pp)?.mul(gamma)?;
    // steps 4–5: K̂ = (R + Γ̂ᵀP̂Γ̂)⁻¹ Γ̂ᵀP̂Φ̂ = (R + P22)⁻¹ [P12ᵀΦ, P12ᵀΓ]
    let s = sym(&weights.r).add_scaled(&p22, 1.0)?;
    let mut rhs = Mat::zeros(m, n + m);
    rhs.set_block(0, 0, &p12.t().mul(phi)?);
    rhs.set_block(0, n, &p12.t().mul(gamma)?);
    let k_hat =
        solve_general(&s, &rhs).ok_or_else(|| ServoError::Invalid("R + P22 is singular".into()))?;
    // step 6: [K2 K1] = (K̂ + [0 I]) {[[Φ − I, Γ], [CΦ, CΓ]] − [0; D K̂]}⁻¹ (D.53)
    let mut big = Mat::zeros(n + m, n + m);
    big.set_block(0, 0, &phi.add_scaled(&Mat::identity(n), -1.0)?);
    big.set_block(0, n, gamma);
    big.set_block(n, 0, &c.mul(phi)?);
    big.set_block(n, n, &c.mul(gamma)?);
    let dk = d.mul(&k_hat)?;
    for i in 0..m {
        for j in 0..n + m {
            big.set(n + i, j, big.get(n + i, j) - dk.get(i, j));
        }
    }
    let mut lhs = k_hat.clone();
    for i in 0..m {
        lhs.set(i, n + i, lhs.get(i, n + i) + 1.0);
    }
    let bigt_inv = solve_general(&big.t(), &lhs.t()).ok_or_else(|| {
        ServoError::Invalid(
            "eq. D.53 is singular: the plant has a transmission zero at z = 1 (a response that \
             cannot be held at a constant by any constant drive), so an integrating servo cannot \
             track it"
                .into(),
        )
    })?;
    let k21 = bigt_inv.t();
    let k2 = k21.block(0, 0, m, n);
    let k1 = k21.block(0, n, m, m);
    // step 7: the closed loop of D.11, [x; u](k+1) = [[Φ, Γ], [L, M]] [x; u](k) + [0; N] r(k+1),
    // with [L M] = −K̂ (D.23) and N = (I + K1 D)⁻¹ K1 (D.10)
    let ik1d = Mat::identity(m).add_scaled(&k1.mul(d)?, 1.0)?;
    let nn = solve_general(&ik1d, &k1)
        .ok_or_else(|| ServoError::Invalid("I + K1 D is singular".into()))?;
    let mut acl = Mat::zeros(n + m, n + m);
    acl.set_block(0, 0, phi);
    acl.set_block(0, n, gamma);
    acl.set_block(n, 0, &k_hat.scaled(-1.0));
    let mut bcl = Mat::zeros(n + m, m);
    bcl.set_block(n, 0, &nn);
    let mut cu = Mat::zeros(m, n + m);
    cu.set_block(0, n, &Mat::identity(m));
    let mut cy = Mat::zeros(m, n + m);
    cy.set_block(0, 0, c);
    cy.set_block(0, n, d);
    let names_r = plant.output_names().to_vec();
    let closed = StateSpace::new(acl.clone(), bcl.clone(), cu, Mat::zeros(m, m), plant.fs())?
        .with_kind(Kind::ForwardInverse, 1)
        .with_names(names_r.clone(), plant.input_names().to_vec())?;
    let tracking = StateSpace::new(acl, bcl, cy, Mat::zeros(m, m), plant.fs())?
        .with_kind(Kind::Normal, 1)
        .with_names(names_r, plant.output_names().to_vec())?;
    Ok(Design {
        riccati,
        k_hat,
        k1,
        k2,
        closed,
        tracking,
    })
}

/// Per response channel, the delay d in 0…=`max_delay` samples that minimises
/// Σ_k (y_i(k) − r_i(k − d))², y the closed loop's response to r (sec. 5.8.4), with the sums of
/// squared errors for every d.
pub fn estimate_delays(
    tracking: &StateSpace,
    r: &Signals,
    max_delay: usize,
) -> Result<(Vec<usize>, Vec<Vec<f64>>), ServoError> {
    let y = tracking.simulate(r)?;
    let n = r.len();
    let mut delays = Vec::with_capacity(r.channels());
    let mut curves = Vec::with_capacity(r.channels());
    for i in 0..r.channels() {
        let (ri, yi) = (r.channel(i), y.channel(i));
        let curve: Vec<f64> = (0..=max_delay.min(n.saturating_sub(1)))
            .map(|d| (d..n).map(|k| (yi[k] - ri[k - d]).powi(2)).sum())
            .collect();
        let best = curve
            .iter()
            .enumerate()
            .min_by(|a, b| a.1.total_cmp(b.1))
            .map_or(0, |(d, _)| d);
        delays.push(best);
        curves.push(curve);
    }
    Ok((delays, curves))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::invert::tests::two_mass;

    fn m(rows: &[&[f64]]) -> Mat {
        Mat::from_rows(&rows.iter().map(|r| r.to_vec()).collect::<Vec<_>>()).unwrap()
    }

    #[test]
    fn riccati_by_doubling_against_the_riccati_difference_equation() {
        let plant = two_mass(100.0);
        let w = Weights::scaled(&plant, 1.0).unwrap();
        let (phi, gamma) = (plant.phi(), plant.gamma());
        let sol = dare(phi, gamma, &w.q, &w.r).unwrap();
        assert!(sol.residual <= 1e-10, "residual {}", sol.residual);
        assert!(sol.iterations < 30);
        // independent: P_{k+1} = Q + ΦᵀP_kΦ − ΦᵀP_kΓ(R + ΓᵀP_kΓ)⁻¹ΓᵀP_kΦ from P_0 = Q
        let mut p = w.q.clone();
        for _ in 0..200_000 {
            let pg = p.mul(gamma).unwrap();
            let s = w.r.add_scaled(&gamma.t().mul(&pg).unwrap(), 1.0).unwrap();
            let k = solve_general(&s, &pg.t().mul(phi).unwrap()).unwrap();
            let next =
                w.q.add_scaled(&phi.t().mul(&p).unwrap().mul(phi).unwrap(), 1.0)
                    .unwrap()
                    .add_scaled(&phi.t().mul(&pg).unwrap().mul(&k).unwrap(), -1.0)
                    .unwrap();
            let change = fro(&next.add_scaled(&p, -1.0).unwrap()) / fro(&next);
            p = sym(&next);
            if change < 1e-15 {
                break;
            }
        }
        let diff = fro(&p.add_scaled(&sol.p, -1.0).unwrap()) / fro(&sol.p);
        assert!(diff < 1e-9, "P differs by {diff}");
        // K̂ of eq. D.38 from the full partitioned P̂ (D.40) and Φ̂, Γ̂ (D.21–D.22), against the
        // design's reduced form
        let d = design(&plant, &w).unwrap();
        let (n, k) = (plant.states(), plant.inputs());
        let p11 =
            w.q.add_scaled(&phi.t().mul(&p).unwrap().mul(phi).unwrap(), 1.0)
                .unwrap();
        let p12 = phi.t().mul(&p).unwrap().mul(gamma).unwrap();
        let p22 = gamma.t().mul(&p).unwrap().mul(gamma).unwrap();
        let mut ph = Mat::zeros(n + k, n + k);
        ph.set_block(0, 0, &p11);
        ph.set_block(0, n, &p12);
        ph.set_block(n, 0, &p12.t());
        ph.set_block(n, n, &p22);
        let mut phi_h = Mat::zeros(n + k, n + k);
        phi_h.set_block(0, 0, phi);
        phi_h.set_block(0, n, gamma);
        let mut gam_h = Mat::zeros(n + k, k);
        gam_h.set_block(n, 0, &Mat::identity(k));
        let lhs =
            w.r.add_scaled(&gam_h.t().mul(&ph).unwrap().mul(&gam_h).unwrap(), 1.0)
                .unwrap();
        let k_hat = solve_general(&lhs, &gam_h.t().mul(&ph).unwrap().mul(&phi_h).unwrap()).unwrap();
        let diff = fro(&k_hat.add_scaled(&d.k_hat, -1.0).unwrap()) / fro(&k_hat);
        assert!(diff < 1e-8, "K̂ differs by {diff}");
        // the augmented loop Φ̂ − Γ̂K̂ is stable
        let acl = phi_h
            .add_scaled(&gam_h.mul(&d.k_hat).unwrap(), -1.0)
            .unwrap();
        let r = crate::model::analysis::spectral_radius(&acl.eigenvalues().unwrap());
        assert!(r < 1.0, "{r}");
    }

    #[test]
    fn a_step_is_tracked_with_zero_steady_state_error() {
        // eq. D.14: y(∞) = r for a constant reference
        let plant = two_mass(100.0);
        let d = design(&plant, &Weights::scaled(&plant, 1.0).unwrap()).unwrap();
        let n = 3000;
        let r = Signals::from_channels(100.0, vec![vec![2.0; n], vec![-1.0; n]], None).unwrap();
        let y = d.tracking.simulate(&r).unwrap();
        assert!(
            (y.channel(0)[n - 1] - 2.0).abs() < 1e-9,
            "{}",
            y.channel(0)[n - 1]
        );
        assert!(
            (y.channel(1)[n - 1] + 1.0).abs() < 1e-9,
            "{}",
            y.channel(1)[n - 1]
        );
        // and the drives settle to the static inverse: u = G(1)⁻¹ r
        let u = d.closed.simulate(&r).unwrap();
        let back = plant
            .simulate(
                &Signals::from_channels(
                    100.0,
                    vec![vec![u.channel(0)[n - 1]; n], vec![u.channel(1)[n - 1]; n]],
                    None,
                )
                .unwrap(),
            )
            .unwrap();
        assert!((back.channel(0)[n - 1] - 2.0).abs() < 1e-6);
    }

    #[test]
    fn unreachable_and_unseen_unstable_modes_are_named() {
        let phi = m(&[&[1.2, 0.0], &[0.0, 0.5]]);
        let e = dare(
            &phi,
            &m(&[&[0.0], &[1.0]]),
            &Mat::identity(2),
            &Mat::identity(1),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("not stabilisable") && e.contains("1.2"), "{e}");
        let e = dare(
            &phi,
            &m(&[&[1.0], &[1.0]]),
            &m(&[&[0.0, 0.0], &[0.0, 1.0]]),
            &Mat::identity(1),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("(not detectable)"), "{e}");
        assert!(e.contains("1.2"), "{e}");
        let e = dare(
            &phi,
            &m(&[&[1.0], &[1.0]]),
            &Mat::identity(2),
            &m(&[&[0.0]]),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("positive definite"), "{e}");
        // a non-square plant is refused with the reason
        let plant = StateSpace::new(
            phi,
            m(&[&[1.0], &[1.0]]),
            Mat::identity(2),
            Mat::zeros(2, 1),
            1.0,
        )
        .unwrap();
        let e = design(&plant, &Weights::scaled(&plant, 1.0).unwrap())
            .unwrap_err()
            .to_string();
        assert!(e.contains("as many drives as responses"), "{e}");
    }
}

//! Inversion of normal state-space models (thesis sec. 5.5–5.6): the forward inverse (Strejc's
//! inverse, eq. 5.20–5.23), the relative-order dependent reversed inverse (eq. 5.38–5.41) and the
//! relative-order independent reversed inverse (eq. 5.42–5.50).
//!
//! Where h_m (or D − CΦ⁻¹Γ) is not square — more responses than drives, or fewer — its
//! Moore–Penrose pseudo-inverse is used: the drives then reproduce the responses in the least
//! squares sense (tall) or with the least effort (wide). It must have full rank.

use super::InvertError;
use crate::linalg::Mat;
use crate::model::{Kind, StateSpace};

/// Reciprocal-condition threshold below which a matrix to be inverted counts as singular.
pub const RCOND: f64 = 1e-11;

fn check_normal(m: &StateSpace, what: &str) -> Result<(), InvertError> {
    if m.kind() != Kind::Normal {
        return Err(InvertError::Invalid(format!(
            "{what}: the model is already a {} model; invert a normal model, or use \
             invert::direct for a directly identified inverse",
            m.kind().name().replace('_', " ")
        )));
    }
    if m.shift() != 0 {
        return Err(InvertError::Invalid(format!(
            "{what}: the normal model reads its input {} samples ahead; only causal normal models \
             can be inverted",
            m.shift()
        )));
    }
    Ok(())
}

/// `(h_m)⁺` with a readable failure.
fn inverse_of_hm(h: &Mat, m: usize, what: &str) -> Result<Mat, InvertError> {
    h.pinv_checked(RCOND)?.ok_or_else(|| {
        InvertError::Invalid(format!(
            "{what}: h_{m} = {} has rank below min(outputs, inputs) = {}: the channels have \
             different relative orders (delays). Identify with equal delays on every channel, or \
             use the relative-order independent reversed inverse or a direct inverse",
            if m == 0 {
                "D".to_string()
            } else {
                format!("CΦ^{}Γ", m - 1)
            },
            h.rows().min(h.cols())
        ))
    })
}

/// Φ^k.
fn power(phi: &Mat, k: usize) -> Result<Mat, InvertError> {
    let mut p = Mat::identity(phi.rows());
    for _ in 0..k {
        p = p.mul(phi)?;
    }
    Ok(p)
}

/// The matrices of the forward inverse with the relative order: `(m, Φ_fi, Γ_fi, C_fi, D_fi)`.
fn forward_parts(model: &StateSpace, what: &str) -> Result<(usize, [Mat; 4]), InvertError> {
    let (m, h) = model.relative_order()?;
    let hinv = inverse_of_hm(&h, m, what)?;
    let c_phi_m = model.c().mul(&power(model.phi(), m)?)?;
    let g = model.gamma().mul(&hinv)?; // Γ h_m⁻¹
    let phi_fi = model.phi().add_scaled(&g.mul(&c_phi_m)?, -1.0)?;
    let c_fi = hinv.mul(&c_phi_m)?.scaled(-1.0);
    Ok((m, [phi_fi, g, c_fi, hinv]))
}

fn named(
    model: &StateSpace,
    mats: [Mat; 4],
    kind: Kind,
    shift: i64,
) -> Result<StateSpace, InvertError> {
    let [phi, gamma, c, d] = mats;
    Ok(StateSpace::new(phi, gamma, c, d, model.fs())?
        .with_kind(kind, shift)
        .with_names(model.output_names().to_vec(), model.input_names().to_vec())?)
}

/// The forward inverse (eq. 5.22–5.23): with m the relative order and h_m = CΦ^{m−1}Γ,
/// `x(k+1) = [Φ − Γh_m⁻¹CΦ^m] x(k) + Γh_m⁻¹ y(k+m)`, `u(k) = −h_m⁻¹CΦ^m x(k) + h_m⁻¹ y(k+m)`.
/// The model reads its input m samples ahead (shift m); its poles are the normal model's
/// transmission zeros plus zeros at the origin (sec. 5.3.3).
pub fn forward(model: &StateSpace) -> Result<(StateSpace, usize), InvertError> {
    let what = "forward inverse";
    check_normal(model, what)?;
    let (m, mats) = forward_parts(model, what)?;
    Ok((named(model, mats, Kind::ForwardInverse, m as i64)?, m))
}

/// The relative-order dependent reversed inverse (eq. 5.38–5.41): the forward inverse's state
/// equation solved backwards in time, x(k) = M⁻¹x(k+1) − M⁻¹Γh_m⁻¹ y(k+m) with
/// M = Φ − Γh_m⁻¹CΦ^m. With the state relabelled x̃(r) = x(k+1) both of the thesis' shifted
/// inputs (y(r−m+1) in 5.40, y(r−m) in 5.41) become the one input ỹ(r−m) of a standard model in
/// reversed time:
/// `x̃(r+1) = M⁻¹x̃(r) − M⁻¹Γh_m⁻¹ ỹ(r−m)`, `ũ(r) = −h_m⁻¹CΦ^m M⁻¹ x̃(r) + (h_m⁻¹ + h_m⁻¹CΦ^m M⁻¹Γh_m⁻¹) ỹ(r−m)`.
/// M is singular whenever m ≥ 1 (Γh_m⁻¹CΦ^{m−1} is a projector of rank = inputs), so this form
/// exists for m = 0 only (eq. 5.32); that is reported as an error naming the alternative.
pub fn reversed_dependent(model: &StateSpace) -> Result<(StateSpace, usize), InvertError> {
    let what = "relative-order dependent reversed inverse";
    check_normal(model, what)?;
    let (m, [mm, g, h, j]) = forward_parts(model, what)?;
    let minv = mm.inverse(RCOND)?.ok_or_else(|| {
        InvertError::Invalid(format!(
            "{what}: M = Φ − Γh_m⁻¹CΦ^m is singular (relative order {m}{}), so the forward \
             inverse cannot be run backwards; use the relative-order independent reversed \
             inverse (eq. 5.49–5.50)",
            if m >= 1 {
                ": M always has as many zero eigenvalues as there are drives when m ≥ 1"
            } else {
                ""
            }
        ))
    })?;
    let phi = minv.clone();
    let gamma = minv.mul(&g)?.scaled(-1.0);
    let c = h.mul(&minv)?;
    let d = j.add_scaled(&c.mul(&g)?, -1.0)?;
    Ok((
        named(
            model,
            [phi, gamma, c, d],
            Kind::ReversedInverse,
            -(m as i64),
        )?,
        m,
    ))
}

/// The relative-order independent reversed inverse (eq. 5.49–5.50), needing Φ invertible: with
/// E = D − CΦ⁻¹Γ,
/// `x̃(r+1) = Φ⁻¹[I + ΓE⁻¹CΦ⁻¹] x̃(r) − Φ⁻¹ΓE⁻¹ y(r)`, `u(r) = −E⁻¹CΦ⁻¹ x̃(r) + E⁻¹ y(r)`.
/// (Eq. 5.49 as printed has CΦ where the derivation from 5.47–5.48 gives CΦ⁻¹; this is the
/// derived form.)
pub fn reversed_independent(model: &StateSpace) -> Result<StateSpace, InvertError> {
    let what = "relative-order independent reversed inverse";
    check_normal(model, what)?;
    let phinv = model.phi().inverse(RCOND)?.ok_or_else(|| {
        InvertError::Invalid(format!(
            "{what}: Φ is singular (the model has poles at the origin, e.g. from pure delays), \
             and eq. 5.48 needs Φ⁻¹; use the ARX-level reversed inverse (sec. 5.4.2) or a \
             directly identified reversed inverse"
        ))
    })?;
    let c_phinv = model.c().mul(&phinv)?;
    let e = model.d().add_scaled(&c_phinv.mul(model.gamma())?, -1.0)?;
    let einv = e.pinv_checked(RCOND)?.ok_or_else(|| {
        InvertError::Invalid(format!(
            "{what}: D − CΦ⁻¹Γ has rank below min(outputs, inputs) = {}; the drives cannot be \
             solved for",
            e.rows().min(e.cols())
        ))
    })?;
    let pg_einv = phinv.mul(model.gamma())?.mul(&einv)?; // Φ⁻¹ΓE⁻¹
    let phi = phinv.add_scaled(&pg_einv.mul(&c_phinv)?, 1.0)?;
    let gamma = pg_einv.scaled(-1.0);
    let c = einv.mul(&c_phinv)?.scaled(-1.0);
    named(model, [phi, gamma, c, einv], Kind::ReversedInverse, 0)
}

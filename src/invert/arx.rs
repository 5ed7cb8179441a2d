//! Inversion of multivariable ARX difference equations (thesis sec. 5.4): equation i of a square
//! normal set is solved for drive u_i — at its smallest lag for the forward inverse (5.4.1), at
//! its largest for the reversed inverse (5.4.2). The other drives of that equation become
//! zero-lag-and-later cross terms of the inverse set (so its combination into state space follows
//! App. C), and the responses become its inputs.
//!
//! The thesis requires equal input delays on every channel for the forward inverse, because each
//! channel's responses are shifted by that channel's own delay. Here every channel reads the
//! responses with its own advance, expressed as b terms at negative lags, and the state-space
//! combination shifts them all by the largest; channels with different delays therefore need no
//! restriction beyond the one that is essential: in equation i no other drive may enter earlier
//! (forward) or later (reversed) than u_i itself.

use super::InvertError;
use crate::model::arx::{ArxSet, Equation, Lagged};
use crate::model::Kind;

fn check(set: &ArxSet, what: &str) -> Result<(), InvertError> {
    set.validate()?;
    if set.kind != Kind::Normal {
        return Err(InvertError::Invalid(format!(
            "{what}: the set is already a {} model",
            set.kind.name().replace('_', " ")
        )));
    }
    if set.inputs.len() != set.outputs.len() {
        return Err(InvertError::Invalid(format!(
            "{what}: ARX-level inversion pairs response i with drive i and needs as many \
             responses as drives, not {} and {}; convert to state space first (its inverses \
             accept non-square models)",
            set.outputs.len(),
            set.inputs.len()
        )));
    }
    Ok(())
}

/// Equation i solved for u_i at its smallest (forward) or largest (reversed) lag.
fn solve(set: &ArxSet, i: usize, forward: bool, what: &str) -> Result<Equation, InvertError> {
    let e = &set.eqs[i];
    let (yi, ui) = (&set.outputs[i], &set.inputs[i]);
    let Some((lo, hi)) = e.b[i].span() else {
        return Err(InvertError::Invalid(format!(
            "{what}: in the equation of `{yi}` the drive `{ui}` does not enter, so it cannot be \
             solved for"
        )));
    };
    let pivot = if forward { lo } else { hi };
    let beta = e.b[i].at(pivot);
    // natural lag l → the inverse's lag
    let map = |l: i64| if forward { l - pivot } else { pivot - l };
    for (j, b) in e.b.iter().enumerate() {
        if j == i {
            continue;
        }
        if let Some((blo, bhi)) = b.span() {
            if (forward && blo < pivot) || (!forward && bhi > pivot) {
                return Err(InvertError::Invalid(format!(
                    "{what}: in the equation of `{yi}` the drive `{}` enters at lag {} but `{ui}` \
                     only from lag {pivot}{}; the inverse would need future drives. Use the \
                     state-space inversion instead",
                    set.inputs[j],
                    if forward { blo } else { bhi },
                    if forward { "" } else { " back" }
                )));
            }
        }
    }
    // own polynomial: u_i at the other lags of b_ii, normalised by β
    let span = (hi - lo) as usize;
    let mut a = vec![0.0; span + 1];
    for (l, v) in e.b[i].pairs().filter(|(l, _)| (lo..=hi).contains(l)) {
        a[map(l) as usize] = v / beta;
    }
    a[0] = 1.0;
    // inputs of the inverse: the responses
    let mut b = Vec::with_capacity(set.outputs.len());
    for (o, _) in set.outputs.iter().enumerate() {
        let pairs: Vec<(i64, f64)> = if o == i {
            e.a.iter()
                .enumerate()
                .map(|(l, v)| (map(l as i64), v / beta))
                .collect()
        } else {
            e.c[o].pairs().map(|(l, v)| (map(l), -v / beta)).collect()
        };
        b.push(Lagged::from_pairs(&pairs));
    }
    // cross terms: the other drives
    let c =
        e.b.iter()
            .enumerate()
            .map(|(j, bj)| {
                if j == i {
                    Lagged::default()
                } else {
                    let pairs: Vec<(i64, f64)> = bj
                        .pairs()
                        .filter(|(_, v)| *v != 0.0)
                        .map(|(l, v)| (map(l), -v / beta))
                        .collect();
                    Lagged::from_pairs(&pairs)
                }
            })
            .collect();
    Ok(Equation { a, b, c })
}

fn invert(set: &ArxSet, forward: bool, what: &str) -> Result<ArxSet, InvertError> {
    check(set, what)?;
    let eqs = (0..set.outputs.len())
        .map(|i| solve(set, i, forward, what))
        .collect::<Result<Vec<_>, _>>()?;
    let inv = ArxSet {
        kind: if forward {
            Kind::ForwardInverse
        } else {
            Kind::ReversedInverse
        },
        fs: set.fs,
        inputs: set.outputs.clone(),
        outputs: set.inputs.clone(),
        eqs,
    };
    inv.validate()?;
    Ok(inv)
}

/// The forward inverse of a square normal set (sec. 5.4.1, e.g. eq. 7.3–7.4).
pub fn forward_inverse(set: &ArxSet) -> Result<ArxSet, InvertError> {
    invert(set, true, "ARX forward inverse")
}

/// The reversed inverse of a square normal set (sec. 5.4.2, e.g. eq. 7.5–7.6).
pub fn reversed_inverse(set: &ArxSet) -> Result<ArxSet, InvertError> {
    invert(set, false, "ARX reversed inverse")
}

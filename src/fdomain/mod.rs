//! The frequency-domain baseline (thesis sec. 1.2, ch. 9): what RPC, ITFC and their kin do — an
//! FRF matrix measured from the identification data (`frf`), inverted per frequency line and
//! applied to desired responses to give drives (`inverse`). It stands beside the time-domain
//! method so that the two can be compared on the same rig, data and iteration loop.

pub mod frf;
pub mod inverse;

pub use frf::{Estimator, Frf, FrfOptions};
pub use inverse::{DriveMode, FrfInverse, InverseOptions};

use std::fmt;

/// A failure of FRF estimation, inversion or drive computation.
#[derive(Debug, Clone, PartialEq)]
pub struct FdomainError(pub String);

impl fmt::Display for FdomainError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}
impl std::error::Error for FdomainError {}

#[cfg(test)]
mod tests;

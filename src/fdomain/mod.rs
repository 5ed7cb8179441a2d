//! The frequency-domain baseline (thesis sec. 1.2, ch. 9): what RPC, ITFC and their kin do — an
//! FRF matrix measured from the identification data (`frf`), inverted per frequency line and
//! applied to desired responses to give drives (`inverse`). It stands beside the time-domain
//! method so that the two can be compared on the same rig, data and iteration loop.

pub mod frf;
pub mod inverse;

pub use frf::{Estimator, Frf, FrfOptions};
pub use inverse::{DriveMode, FrfInverse, InverseOptions, Regularisation};

/// A failure of FRF estimation, inversion or drive computation.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FdomainError {
    /// What was wrong and, where it can be said, how to fix it.
    #[error("{0}")]
    Invalid(String),
    /// A linear-algebra step failed.
    #[error(transparent)]
    Linalg(#[from] crate::linalg::LinalgError),
    /// Building or combining signals failed.
    #[error(transparent)]
    Signal(#[from] crate::signal::SignalError),
}

#[cfg(test)]
mod tests;

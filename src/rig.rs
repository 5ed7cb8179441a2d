//! Rigs: where drives become responses (thesis sec. 1.4, 6.4). A `Rig` plays a drive and returns the
//! measured response; this module owns the trait and the virtual linear rig that plays a discrete
//! state-space model.

use crate::model::{ModelError, StateSpace};
use crate::signal::Signals;
use std::fmt;

/// A failure while playing a drive.
#[derive(Debug, Clone, PartialEq)]
pub struct RigError(pub String);

impl fmt::Display for RigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}
impl std::error::Error for RigError {}
impl From<ModelError> for RigError {
    fn from(e: ModelError) -> Self {
        RigError(e.to_string())
    }
}

/// Something that turns drives into responses.
pub trait Rig {
    /// A one-line description ("linear rig: 2 inputs, 2 outputs, 4 states at 256 Hz").
    fn describe(&self) -> String;
    /// Number of drive channels.
    fn inputs(&self) -> usize;
    /// Number of response channels.
    fn outputs(&self) -> usize;
    /// Sampling frequency, Hz.
    fn fs(&self) -> f64;
    /// Plays `drive` and returns the response (same length and fs).
    fn play(&mut self, drive: &Signals) -> Result<Signals, RigError>;
}

/// A virtual rig that is an exact discrete linear model, started from rest at every play.
#[derive(Debug, Clone)]
pub struct LinearRig {
    model: StateSpace,
}

impl LinearRig {
    /// A rig playing `model`.
    pub fn new(model: StateSpace) -> Self {
        LinearRig { model }
    }
    /// The model it plays.
    pub fn model(&self) -> &StateSpace {
        &self.model
    }
}

impl Rig for LinearRig {
    fn describe(&self) -> String {
        format!(
            "linear rig: {} inputs, {} outputs, {} states at {} Hz",
            self.model.inputs(),
            self.model.outputs(),
            self.model.states(),
            self.model.fs()
        )
    }
    fn inputs(&self) -> usize {
        self.model.inputs()
    }
    fn outputs(&self) -> usize {
        self.model.outputs()
    }
    fn fs(&self) -> f64 {
        self.model.fs()
    }
    fn play(&mut self, drive: &Signals) -> Result<Signals, RigError> {
        Ok(self.model.simulate(drive)?)
    }
}

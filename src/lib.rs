//! Reverso: structural dynamic response reconstruction in the time domain.
//!
//! Core numerics (`signal`, `io`, `excite`, `model`, `rig`, `linalg`) know nothing of scripts or
//! terminals; `report` draws PNGs; `script` is the only module that knows Rhai; `runner` runs
//! campaigns and emits events that only `reporter` prints.

pub mod dsp;
pub mod excite;
pub mod fdomain;
pub mod ident;
pub mod invert;
pub mod io;
pub mod iterate;
pub mod linalg;
pub mod metrics;
pub mod model;
pub mod report;
pub mod reporter;
pub mod rig;
pub mod runner;
pub mod script;
pub mod signal;

//! Reverso: structural dynamic response reconstruction in the time domain — time waveform
//! replication on multi-actuator servo-hydraulic test rigs, scripted in Rhai.
//!
//! The method is that of A. D. Raath, *Structural Dynamic Response Reconstruction in the Time
//! Domain*, PhD thesis, University of Stellenbosch, 1992 ("the thesis" in every doc comment;
//! section and equation numbers are its own).
//!
//! Layers point one way: `main` (the binary) → `runner` → `script` → core.
//!
//! Core numerics, which know nothing of scripts or terminals and return concrete error types:
//! - `signal` — `Signals`, multichannel sampled data, the one currency;
//! - `io` — CSV, WAV and RPC III files, digests, atomic never-overwriting writes;
//! - `dsp` — spectra, zero-phase filters, resampling;
//! - `excite` — excitation drives (random, multisine, sweep, bursts, pulses);
//! - `ident` — per-channel MISO ARX identification (LS, IV4, ARMAX), order scans;
//! - `model` — the MIMO state-space form, its ARX realisation, poles and zeros;
//! - `invert` — forward, reversed and direct inverses, the LQ servo-controller, optimal drives;
//! - `fdomain` — the frequency-domain (FRF) baseline of ch. 9;
//! - `iterate` — the drive iteration loop with its safeguards;
//! - `rig` — virtual and external rigs, limits, the play journal;
//! - `metrics` — η and the other accuracy and fatigue measures;
//! - `linalg` — the one adapter over faer and nalgebra;
//! - `progress` — how long work tells how far it got, without printing;
//! - `human` — numbers at the precision people read them, and "did you mean";
//! - `budget` — the memory budget every input-sized allocation is checked against.
//!
//! Above them: `report` draws the PNG reports; `script` is the only module that knows Rhai;
//! `runner` runs campaigns in their run folders and emits events that only `reporter` prints.

#![warn(missing_docs)]

pub mod budget;
pub mod dsp;
pub mod edit;
pub mod excite;
pub mod fdomain;
pub mod human;
pub mod ident;
pub mod interrupt;
pub mod invert;
pub mod io;
pub mod iterate;
pub mod linalg;
pub mod metrics;
pub mod model;
pub mod progress;
pub mod report;
pub mod reporter;
pub mod rig;
pub mod runner;
pub mod script;
pub mod signal;
pub mod units;

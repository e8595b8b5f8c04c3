//! Measured against simulated guidance runs: alignment in distance and time, gap-sensor
//! installation offsets, calibration of named model parameters by re-simulation, scores per
//! unit and signal, thresholds into a verdict, and the validation report.

pub mod iso18571;
pub mod metrics;

//! Measured against simulated guidance runs: alignment in distance and time, gap-sensor
//! installation offsets, calibration of named model parameters by re-simulation, scores per
//! unit and signal, thresholds into a verdict, and the validation report.

pub mod align;
pub mod calibrate;
pub mod calibration_file;
pub mod compare;
pub mod diagnosis;
pub mod iso18571;
pub mod metrics;
pub mod offsets;
pub mod report;
pub mod risk;
pub mod robust;
pub mod run_data;
pub use calibrate::selection;
pub mod signal_file;
pub mod simulated_model;
pub mod thresholds;
pub mod trace;
pub mod windows;

pub use calibrate::ModelSetup;
pub use compare::{compare, CompareOptions, Comparison};
pub use run_data::RunData;
pub use simulated_model::SimulatedModel;
pub use thresholds::{DriftRule, Thresholds};

#[derive(Debug, thiserror::Error)]
pub enum CompareError {
    /// An input file or directory is missing.
    #[error("{0}")]
    Missing(String),
    /// Input data that cannot be compared.
    #[error("{0}")]
    Data(String),
    /// A bad option (an unknown parameter name, say).
    #[error("{0}")]
    Usage(String),
    /// The model failed while re-simulating.
    #[error("model: {0}")]
    Model(String),
    #[error("{path}: {message}")]
    Io { path: String, message: String },
}

//! Calibration of named model parameters (the head/tail `load_split` above all) by
//! re-simulating the run, driven by its measured speed, inside a MAP Levenberg-Marquardt loop
//! (each named parameter with its vehicle file's prior). The residuals are whatever the caller
//! measures (here: currents and offset-corrected gaps on the fit part of the run); the
//! covariance of the estimate comes from the Jacobian, widened for what it cannot see, and
//! joined with the priors.

mod conclusion;
mod jacobian;
mod normal;
mod part_run;
pub mod selection;
mod setup;
mod step;
mod uncertainty;

pub(crate) use jacobian::*;
pub use part_run::*;
pub use setup::*;
pub use step::*;
use uncertainty::*;

//! Guidance dynamics of a whole maglev vehicle after the paper (IEEE Access 2020,
//! doi:10.1109/ACCESS.2020.3038252; cited in full in model/README.md): line geometry, vehicle
//! topology and parameters as data, the forces of each device, the controller, the equations of
//! motion and the solver.
//!
//! Pure numerics: no polars, no file formats beyond the TOML inputs; the CLI turns a
//! [`SimResult`] into run tables.

pub mod contact;
pub mod controller;
pub mod line;
pub mod magnet;
pub mod pendulum;
pub mod primary_device;
mod rosw;
pub mod simulate;
pub mod solver;
mod sparse_lu;
pub mod speed;
pub mod system;
pub mod vehicle;

pub use contact::{contact_summary, ContactSummary, ContactTally, EndContact};
pub use line::Line;
pub use simulate::{
    resume_streamed, simulate, simulate_observed, simulate_streamed, simulate_streamed_until,
    PausedRun, Sample, SimConfig, SimError, SimResult, Streamed, StreamedRun,
};
pub use speed::SpeedProfile;
pub use system::{Extremes, GuidanceSystem, Motion, Observation, StateLayout};
pub use vehicle::Vehicle;

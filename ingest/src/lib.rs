//! Field-test CAN logs into measured run directories.
//!
//! Readers ([`candump`], [`asc`], [`trc`], [`blf`], [`mf4`], [`mcap_ros2`]) turn each input line or record into a
//! [`Record`]: a frame, a reject with its reason, or a line that carries no frame. A
//! [`Database`] (a DBC checked and laid out by [`dbc`]) decodes frames into signal values and
//! encodes them back (for synthetic logs). [`UnitMap`] says which message is which control
//! unit. [`ingest_run`] streams all of that into the run directory ([`measured_run`], with the
//! unit view of [`unit_channels`]); [`format`] tells the formats apart and [`compress`]
//! streams compressed logs.

pub mod asc;
pub mod blf;
pub mod candump;
pub mod compress;
pub mod dbc;
pub mod decode;
pub mod format;
pub mod frame;
pub mod ingest_run;
pub mod lines;
#[cfg(target_os = "linux")]
pub mod live;
pub mod mapped_log;
pub mod mcap_export;
pub mod mcap_ros2;
pub mod measured_run;
pub mod mf4;
mod piped_log;
pub mod record;
pub mod replay;
pub mod source;
pub mod text;
pub mod trc;
pub mod unit_channels;
pub mod unit_map;
mod zlib_whole;

pub use compress::Compression;
pub use dbc::Database;
pub use decode::{SignalValue, Undecoded};
pub use format::{detect, detect_format, Detected, LogFormat};
pub use frame::{BusNames, CanFrame};
pub use ingest_run::{ingest_log, IngestError, IngestJob};
pub use measured_run::{IngestCounts, IngestSummary};
pub use record::{Record, Reject, RejectKind};
pub use unit_map::UnitMap;

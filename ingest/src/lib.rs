//! Field-test CAN logs into measured run directories.
//!
//! Readers ([`candump`], [`asc`], [`mcap_ros2`]) turn each input line or record into a
//! [`Record`]: a frame, a reject with its reason, or a line that carries no frame. A
//! [`Database`] (a DBC checked and laid out by [`dbc`]) decodes frames into signal values and
//! encodes them back (for synthetic logs). [`UnitMap`] says which message is which control
//! unit. [`ingest_run`] streams all of that into the run directory.

pub mod asc;
pub mod blf;
pub mod candump;
pub mod dbc;
pub mod decode;
pub mod frame;
pub mod ingest_run;
pub mod live;
pub mod mcap_export;
pub mod mcap_ros2;
pub mod mf4;
pub mod record;
pub mod replay;
pub mod text;
pub mod unit_map;

pub use dbc::Database;
pub use decode::{SignalValue, Undecoded};
pub use frame::{BusNames, CanFrame};
pub use ingest_run::{detect_format, ingest_log, IngestError, IngestJob, IngestSummary, LogFormat};
pub use record::{Record, Reject, RejectKind};
pub use unit_map::UnitMap;

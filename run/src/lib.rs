//! The run directory: the one data contract between the stages of `guidance`.
//!
//! A measured run (from `ingest`) and a simulated run (from `simulate`) have the same shape,
//! so any two runs can be compared. This crate is the only place that knows file names,
//! column names and how a directory is written (under a temporary name, renamed when whole).

pub mod alerts_table;
mod byte_transpose;
pub mod campaign_tables;
mod delta_packed;
mod dictionary;
pub mod dir;
pub mod frames_table;
mod live_file;
pub mod manifest;
pub mod message_tables;
pub mod model_tables;
mod page_lz4;
mod parquet_file;
pub mod rejects_table;
mod rle_hybrid;
pub mod row_group;
pub mod table;

pub use alerts_table::{read_alerts, AlertColumns, AlertRow};
pub use byte_transpose::transpose_8x8;
#[cfg(target_arch = "x86_64")]
pub use byte_transpose::{columns_of_16x8, rows_of_16x16, rows_of_16x8};
pub use campaign_tables::{
    campaign_files, write_campaign_tables, CampaignFitRow, CampaignOffsetRow, CampaignRunRow,
};
pub use dir::{
    check_file_replaceable, check_holds_no_input, check_replaceable, is_guidance_json,
    is_guidance_output, write_file_atomically, RunDirError, RunDirWriter, MARKER,
};
pub use frames_table::{read_frames, FrameColumns, FrameRow, FrameSlices, StoredFrame};
pub use manifest::{
    portable_path, HashingReader, InputFile, InputRole, LiveDetails, LiveState, Manifest,
    MeasuredDetails, RunKind, SegmentRecord, SharedBlockHasher, SharedBytes, SimulatedDetails,
    SpeedSource,
};
pub use message_tables::{MessageColumns, MessageRows, MessageTables};
pub use model_tables::{BodyColumns, BodyRow, EdgeColumns, EdgeRow, MagnetEnd};
pub use polars;
pub use polars_arrow;
pub use rejects_table::RejectColumns;
pub use row_group::{RowGroup, Table};
pub use table::{
    dict_column, f64_col, for_each_unit_gap_current, read_speed, read_table, read_units,
    row_group_rows, speed_frame, str_values, take_reserved, units_frame, vec_column, write_speed,
    write_table, NullableColumn, SpeedColumns, SpeedSample, TableWriter, UnitColumns, UnitSample,
    UnitValues,
};

/// File names inside a run directory.
pub mod files {
    pub const UNITS: &str = "units.parquet";
    pub const SPEED: &str = "speed.parquet";
    pub const FRAMES: &str = "frames.parquet";
    /// The folder of per-message signal tables (`signals/<MESSAGE>.parquet`).
    pub const SIGNALS: &str = crate::message_tables::SIGNALS_DIR;
    pub const REJECTS: &str = "rejects.parquet";
    pub const BODIES: &str = "bodies.parquet";
    pub const EDGES: &str = "edges.parquet";
    pub const MANIFEST: &str = "manifest.json";
    /// `guidance watch`'s alerts.
    pub const ALERTS: &str = "alerts.parquet";
}

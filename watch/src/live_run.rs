//! The live run directory: an ordinary measured run (ingest's `MeasuredRun`, its tables written
//! live) plus `alerts.parquet`, written on a thread of its own so that encoding and publishing
//! never delay an alert. Every checkpoint publishes each table whole and then the manifest,
//! which says the run is cut there until the next; the close says it closed.

use guidance_ingest::measured_run::{IngestSummary, LogFacts, MeasuredRun};
use guidance_ingest::{BusNames, Database, LogFormat, Record, UnitMap};
use guidance_run::{
    files, AlertColumns, AlertRow, InputFile, LiveDetails, RunDirError, RunDirWriter, Table,
};
use std::path::PathBuf;
use std::sync::mpsc::{Receiver, SyncSender};

/// What the run directory is told, in order.
pub enum ToWriter {
    Record(Record),
    Buses(BusNames),
    Alert(AlertRow),
    Checkpoint(Facts),
    Close(Facts),
}

/// What the manifest says besides the counts.
#[derive(Clone)]
pub struct Facts {
    pub log: PathBuf,
    pub format: LogFormat,
    pub inputs: Vec<InputFile>,
    pub header_start_ns: Option<i64>,
    pub live: LiveDetails,
}

impl Facts {
    fn log_facts(&self) -> LogFacts<'_> {
        LogFacts {
            log: &self.log,
            format: self.format,
            compression: None,
            inputs: self.inputs.clone(),
            header_start_ns: self.header_start_ns,
            unit_view_note: None,
            live: Some(self.live.clone()),
        }
    }
}

/// Rows the channel to the writer holds: enough for seconds of a busy bus, bounded.
pub const CHANNEL_ROWS: usize = 1 << 14;

pub fn channel() -> (SyncSender<ToWriter>, Receiver<ToWriter>) {
    std::sync::mpsc::sync_channel(CHANNEL_ROWS)
}

/// The writer's loop: until `Close` (the run closed, its summary) or until the sender goes
/// (the watch stopped on an error: the directory stays as the last checkpoint left it).
pub fn write(
    db: &Database,
    map: &UnitMap,
    dir: RunDirWriter,
    rx: Receiver<ToWriter>,
) -> Result<Option<IngestSummary>, RunDirError> {
    let mut run = MeasuredRun::create_live(db, Some(map), &dir)?;
    let mut alerts = Table::create_live(&dir.path(files::ALERTS), AlertColumns::default())?;
    for msg in rx {
        match msg {
            ToWriter::Record(r) => run.record(&r)?,
            ToWriter::Buses(b) => run.sync_buses(&b),
            ToWriter::Alert(a) => alerts.columns().push(&a),
            ToWriter::Checkpoint(f) => {
                alerts.flush()?;
                run.checkpoint(&dir, &f.log_facts())?;
            }
            ToWriter::Close(f) => {
                alerts.finish()?;
                return run.finish(dir, f.log_facts()).map(Some);
            }
        }
    }
    Ok(None)
}

//! The measured run directory being written: every record a reader yields lands in
//! `frames.parquet`, `rejects.parquet`, the per-message signal tables and the unit view, and
//! the counts that `manifest.json` reports add up by construction.

use crate::dbc::Database;
use crate::decode::{SignalValue, Undecoded};
use crate::format::LogFormat;
use crate::frame::{BusNames, CanFrame};
use crate::record::{Record, Reject};
use crate::unit_channels::UnitChannels;
use crate::unit_map::UnitMap;
use guidance_run::{
    files, FrameColumns, FrameRow, InputFile, Manifest, MeasuredDetails, MessageColumns,
    MessageTables, RejectColumns, RunDirError, RunDirWriter, RunKind, SignalCell, Table,
};
use std::collections::BTreeMap;

/// Rows per row group of the frame, unit and reject tables.
const BATCH: usize = 1 << 16;

/// Every count that `manifest.json` reports; `lines = frames + rejected + meta` and
/// `frames = decoded + Σ undecoded` hold by construction and are checked in tests.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct IngestCounts {
    pub lines: u64,
    pub frames: u64,
    pub rejected: u64,
    pub meta: u64,
    pub decoded: u64,
    pub undecoded: BTreeMap<&'static str, u64>,
    pub rejects_by_reason: BTreeMap<&'static str, u64>,
    pub signals: u64,
    pub unit_samples: u64,
    pub speed_samples: u64,
    pub timestamps_backwards: u64,
    pub lost_frames: u64,
    pub lost_frames_per_unit: BTreeMap<String, u64>,
}

/// The signal tables' layout, from the DBC.
fn message_columns(db: &Database) -> Vec<MessageColumns> {
    db.messages
        .iter()
        .map(|m| MessageColumns {
            name: m.name.clone(),
            signals: m.signals.iter().map(|s| s.name.clone()).collect(),
            labels: m.signals.iter().map(|s| s.labels.clone()).collect(),
        })
        .collect()
}

/// Seconds from `t0_ns` to `t_ns`. Any two readable timestamps (an MCAP log time past 2262
/// reads as negative) are subtracted without overflow.
#[inline]
fn seconds_since(t0_ns: i64, t_ns: i64) -> f64 {
    // The same integer either way: i64 where it fits (the i128 conversion is a libcall).
    match t_ns.checked_sub(t0_ns) {
        Some(d) => d as f64 * 1e-9,
        None => (i128::from(t_ns) - i128::from(t0_ns)) as f64 * 1e-9,
    }
}

fn frame_row(f: &CanFrame, t_s: f64) -> FrameRow<'_> {
    FrameRow {
        t_ns: f.t_ns,
        t_s,
        bus: u32::from(f.bus),
        id: f.id,
        extended: f.extended,
        fd: f.fd,
        brs: f.brs,
        esi: f.esi,
        remote: f.remote,
        error: f.error,
        dlc: f.dlc,
        data: f.payload(),
        line: f.line,
    }
}

#[derive(Clone, Debug, serde::Serialize)]
pub struct IngestSummary {
    pub log: String,
    pub format: LogFormat,
    pub out: String,
    pub counts: IngestCounts,
    pub t_last_s: f64,
    pub start_unix_ns: Option<i64>,
}

/// What ingest learned about the log besides its records, for the manifest.
pub struct LogFacts<'a> {
    pub log: &'a std::path::Path,
    pub format: LogFormat,
    pub compression: Option<crate::compress::Compression>,
    /// The log, DBC and unit map as read.
    pub inputs: Vec<InputFile>,
    /// The absolute start a text or binary header gave (ASC `date`, BLF/MF4 header).
    pub header_start_ns: Option<i64>,
    /// Why there is no unit view, if there is none.
    pub unit_view_note: Option<&'a str>,
    /// A live run (`guidance watch`): how far it got, for the manifest.
    pub live: Option<guidance_run::LiveDetails>,
}

pub struct MeasuredRun<'a> {
    db: &'a Database,
    /// The bus names the readers have met, in the order of their codes.
    pub buses: BusNames,
    frames: Table<FrameColumns>,
    signals: MessageTables,
    rejects: Table<RejectColumns>,
    unit_view: Option<UnitChannels<'a>>,
    decoded: Vec<SignalValue>,
    counts: IngestCounts,
    undecoded: [u64; 5],
    t0_ns: Option<i64>,
    prev_ns: i64,
    t_last_ns: i64,
}

impl<'a> MeasuredRun<'a> {
    pub fn create(
        db: &'a Database,
        map: Option<&'a UnitMap>,
        dir: &RunDirWriter,
    ) -> Result<Self, RunDirError> {
        Self::create_as(db, map, dir, false)
    }

    /// As [`create`](Self::create), a run directory read while it is written (`guidance
    /// watch`, into [`RunDirWriter::live`]): after every [`checkpoint`](Self::checkpoint)
    /// each table holds every record so far and the manifest says how far it got.
    pub fn create_live(
        db: &'a Database,
        map: Option<&'a UnitMap>,
        dir: &RunDirWriter,
    ) -> Result<Self, RunDirError> {
        Self::create_as(db, map, dir, true)
    }

    fn create_as(
        db: &'a Database,
        map: Option<&'a UnitMap>,
        dir: &RunDirWriter,
        live: bool,
    ) -> Result<Self, RunDirError> {
        let table = |file: &str| dir.path(file);
        Ok(MeasuredRun {
            db,
            buses: BusNames::default(),
            frames: if live {
                Table::create_live(&table(files::FRAMES), FrameColumns::default())?
            } else {
                Table::create(&table(files::FRAMES), FrameColumns::default())?
            },
            signals: if live {
                MessageTables::create_live(dir.partial(), message_columns(db))?
            } else {
                MessageTables::create(dir.partial(), message_columns(db))?
            },
            rejects: if live {
                Table::create_live(&table(files::REJECTS), RejectColumns::default())?
            } else {
                Table::create(&table(files::REJECTS), RejectColumns::default())?
            },
            unit_view: match map {
                Some(m) if live => Some(UnitChannels::create_live(m, dir)?),
                Some(m) => Some(UnitChannels::create(m, dir)?),
                None => None,
            },
            decoded: Vec::with_capacity(64),
            counts: IngestCounts::default(),
            undecoded: [0; 5],
            t0_ns: None,
            prev_ns: i64::MIN,
            t_last_ns: i64::MIN,
        })
    }

    /// Takes a reader's bus names when it has met a new bus.
    pub fn sync_buses(&mut self, buses: &BusNames) {
        if buses.names().len() != self.buses.names().len() {
            self.buses = buses.clone();
        }
    }

    pub fn record(&mut self, rec: Record) -> Result<(), RunDirError> {
        self.counts.lines += 1;
        match rec {
            Record::Meta => self.counts.meta += 1,
            Record::Reject(r) => self.reject(r)?,
            Record::Frame(f) => self.frame(&f)?,
        }
        Ok(())
    }

    fn reject(&mut self, r: Reject) -> Result<(), RunDirError> {
        self.counts.rejected += 1;
        *self
            .counts
            .rejects_by_reason
            .entry(r.kind.code())
            .or_default() += 1;
        self.rejects
            .columns()
            .push(r.line, r.kind.code(), &r.detail, &r.raw);
        if self.rejects.rows() >= BATCH {
            self.rejects.flush()?;
        }
        Ok(())
    }

    fn frame(&mut self, f: &CanFrame) -> Result<(), RunDirError> {
        self.counts.frames += 1;
        let t0 = *self.t0_ns.get_or_insert(f.t_ns);
        if f.t_ns < self.prev_ns {
            self.counts.timestamps_backwards += 1;
        }
        self.prev_ns = f.t_ns;
        self.t_last_ns = self.t_last_ns.max(f.t_ns);
        let t_s = seconds_since(t0, f.t_ns);
        self.frames.columns().push(&frame_row(f, t_s));
        self.decoded.clear();
        match self.db.decode(f, &mut self.decoded) {
            Ok(()) => {
                self.counts.decoded += 1;
                if let Some(first) = self.decoded.first() {
                    let cells = self.decoded.iter().map(|s| SignalCell {
                        signal: s.signal as usize,
                        value: s.value,
                        raw: s.raw,
                    });
                    self.signals.push(
                        first.message as usize,
                        t_s,
                        f.bus as u32,
                        f.line,
                        cells,
                        self.buses.names(),
                    )?;
                    if let Some(view) = self.unit_view.as_mut() {
                        view.push(first.message, t_s, &self.decoded);
                    }
                }
                self.counts.signals += self.decoded.len() as u64;
            }
            Err(why) => self.undecoded[why as usize] += 1,
        }
        if self.frames.rows() >= BATCH {
            self.flush()?;
        }
        Ok(())
    }

    /// One row group of frames and the unit rows of the same stretch of log.
    fn flush(&mut self) -> Result<(), RunDirError> {
        self.frames.columns().set_bus_names(self.buses.names());
        self.frames.flush()?;
        if let Some(view) = self.unit_view.as_mut() {
            view.flush()?;
        }
        Ok(())
    }

    /// A live run's flush: every table's rows so far published whole, then the manifest with
    /// the counts of what they hold (`facts.live` says the run is cut here until the next).
    pub fn checkpoint(&mut self, dir: &RunDirWriter, facts: &LogFacts) -> Result<(), RunDirError> {
        self.flush()?;
        self.rejects.flush()?;
        self.signals.flush(self.buses.names())?;
        if let Some(view) = self.unit_view.as_ref() {
            self.take_view_counts(view.counts());
        }
        self.take_undecoded();
        let (m, _, _) = manifest(&self.counts, &self.buses, self.t0_ns, self.t_last_ns, facts);
        dir.write_manifest(&m)
    }

    fn take_view_counts(&mut self, v: crate::unit_channels::UnitViewCounts) {
        self.counts.unit_samples = v.unit_samples;
        self.counts.speed_samples = v.speed_samples;
        self.counts.lost_frames = v.lost_frames;
        self.counts.lost_frames_per_unit = v.lost_frames_per_unit;
    }

    fn take_undecoded(&mut self) {
        for (i, why) in Undecoded::ALL.iter().enumerate() {
            self.counts.undecoded.insert(why.code(), self.undecoded[i]);
        }
    }

    /// Closes every table, writes the manifest and puts the run directory in place.
    pub fn finish(
        mut self,
        dir: RunDirWriter,
        facts: LogFacts,
    ) -> Result<IngestSummary, RunDirError> {
        self.flush()?;
        self.take_undecoded();
        if let Some(view) = self.unit_view.take() {
            let v = view.finish(&dir)?;
            self.take_view_counts(v);
        }
        self.rejects.finish()?;
        self.frames.finish()?;
        self.signals.finish(self.buses.names())?;
        let (m, start_unix_ns, t_last_s) = manifest(
            &self.counts,
            &self.buses,
            self.t0_ns,
            self.t_last_ns,
            &facts,
        );
        dir.write_manifest(&m)?;
        let out = dir.commit()?;
        Ok(IngestSummary {
            log: facts.log.display().to_string(),
            format: facts.format,
            out: out.display().to_string(),
            counts: self.counts,
            t_last_s,
            start_unix_ns,
        })
    }
}

/// The manifest of what the tables hold, with the run's absolute start and last time.
fn manifest(
    c: &IngestCounts,
    buses: &BusNames,
    t0_ns: Option<i64>,
    t_last_ns: i64,
    facts: &LogFacts,
) -> (Manifest, Option<i64>, f64) {
    {
        let start_unix_ns = match facts.format {
            LogFormat::Candump | LogFormat::Mcap => t0_ns,
            LogFormat::Asc | LogFormat::Blf | LogFormat::Mf4 | LogFormat::Trc => {
                facts.header_start_ns.and(t0_ns)
            }
        };
        let t_last_s = match t0_ns {
            Some(t0) => seconds_since(t0, t_last_ns),
            None => 0.0,
        };
        let mut m = Manifest::new(RunKind::Measured);
        m.inputs = facts.inputs.clone();
        m.start_unix_ns = start_unix_ns;
        m.t_last_s = t_last_s;
        for (k, v) in [
            ("lines", c.lines),
            ("frames", c.frames),
            ("rejected", c.rejected),
            ("meta_lines", c.meta),
            ("decoded_frames", c.decoded),
            ("undecoded_frames", c.undecoded.values().sum()),
            ("signals", c.signals),
            ("unit_samples", c.unit_samples),
            ("speed_samples", c.speed_samples),
            ("timestamps_backwards", c.timestamps_backwards),
            ("lost_frames", c.lost_frames),
        ] {
            m.counts.insert(k.into(), v);
        }
        let by_code =
            |m: &BTreeMap<&'static str, u64>| m.iter().map(|(k, v)| (k.to_string(), *v)).collect();
        let details = MeasuredDetails {
            buses: buses.names().to_vec(),
            format: facts.format.name().into(),
            compression: facts.compression.map(|c| c.name().to_string()),
            lost_frames_per_unit: c.lost_frames_per_unit.clone(),
            rejects_by_reason: by_code(&c.rejects_by_reason),
            undecoded_by_reason: by_code(&c.undecoded),
            unit_view: facts.unit_view_note.map(str::to_string),
            live: facts.live.clone(),
        };
        m.details = serde_json::to_value(&details).expect("measured details are plain data");
        (m, start_unix_ns, t_last_s)
    }
}

#[cfg(test)]
mod tests {
    use super::seconds_since;

    #[test]
    fn seconds_between_any_two_timestamps_do_not_overflow() {
        assert_eq!(seconds_since(1_000_000_000, 3_500_000_000), 2.5);
        assert_eq!(seconds_since(5, 2), -3.0 * 1e-9);
        // an MCAP log time past 2262 read as negative, against a 2023 start
        let t0 = 1_700_000_000_000_000_000;
        assert!((seconds_since(t0, i64::MIN) + 1.0923e10).abs() < 1e7);
        assert_eq!(seconds_since(i64::MIN, i64::MAX), 18_446_744_073.709_553);
    }
}

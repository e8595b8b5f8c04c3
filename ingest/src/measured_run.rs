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
    MessageTables, RejectColumns, RowGroup, RunDirError, RunDirWriter, RunKind, SignalCell, Table,
};
use std::collections::BTreeMap;
use std::sync::mpsc::{sync_channel, Receiver, SyncSender};
use std::thread::ScopedJoinHandle;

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

/// A measured run being written. The reading thread keeps the counts and the frames of the
/// current batch; the [`Decoder`] takes each batch whole, decodes it into the signal tables
/// and the unit view, and writes it as a row group of `frames.parquet`: on a thread of its
/// own for `ingest` ([`create_threaded`](Self::create_threaded)), which halves the reading
/// thread's work per frame, or on the caller's for a live run.
pub struct MeasuredRun<'a> {
    /// The bus names the readers have met, in the order of their codes.
    pub buses: BusNames,
    batch: FrameColumns,
    rejects: Table<RejectColumns>,
    decoding: Decoding<'a>,
    counts: IngestCounts,
    t0_ns: Option<i64>,
    prev_ns: i64,
    t_last_ns: i64,
}

/// Where the batches are decoded.
enum Decoding<'a> {
    Here(Box<Decoder<'a>>),
    Thread(DecodingThread<'a>),
}

/// The decoder on a thread of its own.
struct DecodingThread<'a> {
    batches: Option<SyncSender<(FrameColumns, Vec<String>)>>,
    /// Emptied buffers coming back for the next batch.
    emptied: Receiver<FrameColumns>,
    worker: Option<ScopedJoinHandle<'a, Result<Decoder<'a>, RunDirError>>>,
}

impl<'a> DecodingThread<'a> {
    /// The decoder once every batch sent is decoded, or the error it stopped on.
    fn join(&mut self) -> Result<Decoder<'a>, RunDirError> {
        let stopped = |message: &str| RunDirError::Parquet {
            path: files::FRAMES.into(),
            message: message.into(),
        };
        self.batches = None;
        match self.worker.take().map(|w| w.join()) {
            Some(Ok(r)) => r,
            Some(Err(_)) => Err(stopped("the decoding thread panicked")),
            None => Err(stopped("the decoding thread stopped")),
        }
    }
}

impl Drop for DecodingThread<'_> {
    /// A run given up (an error while reading) closes the decoder's tables here, before the
    /// caller removes the failed run directory, not at the end of the thread scope.
    fn drop(&mut self) {
        let _ = self.join();
    }
}

/// Frames to signals: each batch's frames decoded into the signal tables and the unit view,
/// then written as one row group of `frames.parquet` with the unit rows of the same stretch.
struct Decoder<'a> {
    db: &'a Database,
    frames: Table<FrameColumns>,
    signals: MessageTables,
    unit_view: Option<UnitChannels<'a>>,
    decoded: Vec<SignalValue>,
    decoded_frames: u64,
    signal_values: u64,
    undecoded: [u64; 5],
}

impl<'a> Decoder<'a> {
    fn create(
        db: &'a Database,
        map: Option<&'a UnitMap>,
        dir: &RunDirWriter,
        live: bool,
    ) -> Result<Self, RunDirError> {
        let table = |file: &str| dir.path(file);
        Ok(Decoder {
            db,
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
            unit_view: match map {
                Some(m) if live => Some(UnitChannels::create_live(m, dir)?),
                Some(m) => Some(UnitChannels::create(m, dir)?),
                None => None,
            },
            decoded: Vec::with_capacity(64),
            decoded_frames: 0,
            signal_values: 0,
            undecoded: [0; 5],
        })
    }

    /// Decodes and writes one batch; hands back its buffers, emptied, for the next.
    fn batch(
        &mut self,
        mut rows: FrameColumns,
        buses: &[String],
    ) -> Result<FrameColumns, RunDirError> {
        for i in 0..rows.rows() {
            self.decode(&rows.row(i), buses)?;
        }
        rows.set_bus_names(buses);
        std::mem::swap(self.frames.columns(), &mut rows);
        self.frames.flush()?;
        if let Some(view) = self.unit_view.as_mut() {
            view.flush()?;
        }
        Ok(rows)
    }

    fn decode(&mut self, row: &FrameRow, buses: &[String]) -> Result<(), RunDirError> {
        self.decoded.clear();
        let decoded = if row.error {
            Err(Undecoded::ErrorFrame)
        } else if row.remote {
            Err(Undecoded::Remote)
        } else {
            self.db
                .decode_data(row.id, row.extended, row.data, &mut self.decoded)
        };
        match decoded {
            Ok(()) => {
                self.decoded_frames += 1;
                if let Some(first) = self.decoded.first() {
                    let cells = self.decoded.iter().map(|s| SignalCell {
                        signal: s.signal as usize,
                        value: s.value,
                        raw: s.raw,
                    });
                    self.signals.push(
                        first.message as usize,
                        row.t_s,
                        row.bus,
                        row.line,
                        cells,
                        buses,
                    )?;
                    if let Some(view) = self.unit_view.as_mut() {
                        view.push(first.message, row.t_s, &self.decoded);
                    }
                }
                self.signal_values += self.decoded.len() as u64;
            }
            Err(why) => self.undecoded[why as usize] += 1,
        }
        Ok(())
    }

    /// The decoder's share of the counts.
    fn add_counts(&self, counts: &mut IngestCounts) {
        counts.decoded = self.decoded_frames;
        counts.signals = self.signal_values;
        for (i, why) in Undecoded::ALL.iter().enumerate() {
            counts.undecoded.insert(why.code(), self.undecoded[i]);
        }
        if let Some(view) = self.unit_view.as_ref() {
            take_view_counts(counts, view.counts());
        }
    }

    /// Closes the decoder's tables (the last batch already in), with the unit view's counts.
    fn finish(
        self,
        dir: &RunDirWriter,
        counts: &mut IngestCounts,
        buses: &[String],
    ) -> Result<(), RunDirError> {
        self.add_counts(counts);
        if let Some(view) = self.unit_view {
            take_view_counts(counts, view.finish(dir)?);
        }
        self.frames.finish()?;
        self.signals.finish(buses)
    }
}

fn take_view_counts(counts: &mut IngestCounts, v: crate::unit_channels::UnitViewCounts) {
    counts.unit_samples = v.unit_samples;
    counts.speed_samples = v.speed_samples;
    counts.lost_frames = v.lost_frames;
    counts.lost_frames_per_unit = v.lost_frames_per_unit;
}

impl<'a> Decoding<'a> {
    /// The decoder, every batch sent decoded (its thread, if any, joined).
    fn join(self) -> Result<Box<Decoder<'a>>, RunDirError> {
        match self {
            Decoding::Here(d) => Ok(d),
            Decoding::Thread(mut t) => t.join().map(Box::new),
        }
    }
}

impl<'a> MeasuredRun<'a> {
    /// A run decoded on the caller's thread.
    pub fn create(
        db: &'a Database,
        map: Option<&'a UnitMap>,
        dir: &RunDirWriter,
    ) -> Result<Self, RunDirError> {
        Self::decoded_here(db, map, dir, false)
    }

    /// As [`create`](Self::create), the batches decoded on a thread of `scope` while the
    /// caller reads the next (`ingest`).
    pub fn create_threaded<'env>(
        scope: &'a std::thread::Scope<'a, 'env>,
        db: &'a Database,
        map: Option<&'a UnitMap>,
        dir: &RunDirWriter,
    ) -> Result<Self, RunDirError> {
        let mut decoder = Decoder::create(db, map, dir, false)?;
        let (batches, todo) = sync_channel::<(FrameColumns, Vec<String>)>(1);
        let (give_back, emptied) = sync_channel::<FrameColumns>(2);
        let worker = std::thread::Builder::new()
            .name("decoding".into())
            .spawn_scoped(scope, move || {
                for (rows, buses) in todo {
                    let empty = decoder.batch(rows, &buses)?;
                    let _ = give_back.try_send(empty);
                }
                Ok(decoder)
            })
            .map_err(|e| RunDirError::io(dir.partial(), "cannot start the decoding thread", e))?;
        let decoding = Decoding::Thread(DecodingThread {
            batches: Some(batches),
            emptied,
            worker: Some(worker),
        });
        Self::with_decoding(dir, false, decoding)
    }

    /// As [`create`](Self::create), a run directory read while it is written (`guidance
    /// watch`, into [`RunDirWriter::live`]): after every [`checkpoint`](Self::checkpoint)
    /// each table holds every record so far and the manifest says how far it got.
    pub fn create_live(
        db: &'a Database,
        map: Option<&'a UnitMap>,
        dir: &RunDirWriter,
    ) -> Result<Self, RunDirError> {
        Self::decoded_here(db, map, dir, true)
    }

    fn decoded_here(
        db: &'a Database,
        map: Option<&'a UnitMap>,
        dir: &RunDirWriter,
        live: bool,
    ) -> Result<Self, RunDirError> {
        let decoder = Decoder::create(db, map, dir, live)?;
        Self::with_decoding(dir, live, Decoding::Here(Box::new(decoder)))
    }

    fn with_decoding(
        dir: &RunDirWriter,
        live: bool,
        decoding: Decoding<'a>,
    ) -> Result<Self, RunDirError> {
        let rejects = dir.path(files::REJECTS);
        Ok(MeasuredRun {
            buses: BusNames::default(),
            batch: FrameColumns::with_capacity(BATCH),
            rejects: if live {
                Table::create_live(&rejects, RejectColumns::default())?
            } else {
                Table::create(&rejects, RejectColumns::default())?
            },
            decoding,
            counts: IngestCounts::default(),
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
        self.batch.push(&frame_row(f, t_s));
        if self.batch.rows() >= BATCH {
            self.flush()?;
        }
        Ok(())
    }

    /// The batch so far to the decoder: one row group of frames and the unit rows of the same
    /// stretch of log.
    fn flush(&mut self) -> Result<(), RunDirError> {
        let buses = self.buses.names();
        match &mut self.decoding {
            Decoding::Here(d) => {
                let rows = std::mem::take(&mut self.batch);
                self.batch = d.batch(rows, buses)?;
            }
            Decoding::Thread(t) => {
                let next = t
                    .emptied
                    .try_recv()
                    .unwrap_or_else(|_| FrameColumns::with_capacity(BATCH));
                let rows = std::mem::replace(&mut self.batch, next);
                let sent = t
                    .batches
                    .as_ref()
                    .is_some_and(|tx| tx.send((rows, buses.to_vec())).is_ok());
                if !sent {
                    // The decoder stopped on an error: report that one.
                    return Err(match t.join() {
                        Err(e) => e,
                        Ok(_) => RunDirError::Parquet {
                            path: files::FRAMES.into(),
                            message: "the decoding thread stopped".into(),
                        },
                    });
                }
            }
        }
        Ok(())
    }

    /// A live run's flush: every table's rows so far published whole, then the manifest with
    /// the counts of what they hold (`facts.live` says the run is cut here until the next).
    pub fn checkpoint(&mut self, dir: &RunDirWriter, facts: &LogFacts) -> Result<(), RunDirError> {
        self.flush()?;
        self.rejects.flush()?;
        let Decoding::Here(d) = &mut self.decoding else {
            return Err(RunDirError::Parquet {
                path: files::FRAMES.into(),
                message: "a checkpoint needs the run decoded on the caller's thread".into(),
            });
        };
        d.signals.flush(self.buses.names())?;
        d.add_counts(&mut self.counts);
        let (m, _, _) = manifest(&self.counts, &self.buses, self.t0_ns, self.t_last_ns, facts);
        dir.write_manifest(&m)
    }

    /// Closes every table, writes the manifest and puts the run directory in place.
    pub fn finish(self, dir: RunDirWriter, facts: LogFacts) -> Result<IngestSummary, RunDirError> {
        // Locals drop in reverse order: on an error every table of the run closes before the
        // failed run directory is removed.
        let dir = dir;
        let mut run = self;
        run.flush()?;
        let decoder = run.decoding.join()?;
        decoder.finish(&dir, &mut run.counts, run.buses.names())?;
        run.rejects.finish()?;
        let (m, start_unix_ns, t_last_s) =
            manifest(&run.counts, &run.buses, run.t0_ns, run.t_last_ns, &facts);
        dir.write_manifest(&m)?;
        let out = dir.commit()?;
        Ok(IngestSummary {
            log: facts.log.display().to_string(),
            format: facts.format,
            out: out.display().to_string(),
            counts: run.counts,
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
    use super::*;

    #[test]
    fn a_run_given_up_closes_its_tables_before_its_directory_goes() {
        // Two whole batches and part of a third, then the run dropped as on a reader's
        // error: by the time the drop returns, the decoding thread has written both batches
        // and closed frames.parquet (footer and all), so the failed directory can go.
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
        let db = Database::load(&root.join("tests/data/peers/peer.dbc")).unwrap();
        let tmp = tempfile::tempdir().unwrap();
        let out = tmp.path().join("run");
        let dir = RunDirWriter::create(&out).unwrap();
        let partial = dir.partial().to_path_buf();
        std::thread::scope(|scope| {
            let mut run = MeasuredRun::create_threaded(scope, &db, None, &dir).unwrap();
            let mut buses = BusNames::default();
            let bus = buses.intern(b"can0");
            run.sync_buses(&buses);
            for k in 0..2 * BATCH + 10 {
                let mut f =
                    CanFrame::new(1_700_000_000_000_000_000 + k as i64 * 1000, k as u64 + 1);
                (f.bus, f.id, f.dlc, f.len) = (bus, 0x2bc, 8, 8);
                f.data[0] = k as u8;
                run.record(Record::Frame(f)).unwrap();
            }
            drop(run);
            let frames = guidance_run::read_table(&partial.join(files::FRAMES)).unwrap();
            assert_eq!(frames.height(), 2 * BATCH);
        });
        drop(dir);
        assert!(!partial.exists() && !out.exists());
    }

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

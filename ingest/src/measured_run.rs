//! The measured run directory being written: every record a reader yields lands in
//! `frames.parquet`, `rejects.parquet`, the per-message signal tables and the unit view, and
//! the counts that `manifest.json` reports add up by construction.

use crate::dbc::Database;
use crate::dbc::PADDED_LEN;
use crate::decode::{SignalValue, Undecoded};
use crate::format::LogFormat;
use crate::frame::{BusNames, CanFrame};
use crate::record::{Record, Reject};
use crate::unit_channels::UnitChannels;
use crate::unit_map::UnitMap;
use guidance_run::{
    files, FrameColumns, FrameRow, FrameSlices, InputFile, Manifest, MeasuredDetails,
    MessageColumns, MessageTables, RejectColumns, RowGroup, RunDirError, RunDirWriter, RunKind,
    Table,
};
use std::collections::BTreeMap;
use std::sync::mpsc::{sync_channel, Receiver, SyncSender};
use std::thread::ScopedJoinHandle;

/// Rows per row group of the frame, unit and reject tables.
const BATCH: usize = 1 << 16;
/// Rows of each part in which the first row group goes to a decoding thread (a divisor of
/// [`BATCH`]): the decoder starts after a few ms of reading instead of a whole batch's, when
/// the second core had nothing else to do.
const FIRST_BATCH: usize = 1 << 13;
const _: () = assert!(BATCH % FIRST_BATCH == 0);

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
/// current batch; the [`Decoder`] decodes each batch into the signal tables and the unit view
/// and writes it as a row group of `frames.parquet` (the first row group, sent in parts, once
/// it is whole): on a thread of its own for `ingest`
/// ([`create_threaded`](Self::create_threaded)), which halves the reading thread's work per
/// frame, or on the caller's for a live run, a batch a row group.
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

/// No message: a row that does not decode ([`Grouping::message_of`]).
const NO_MESSAGE: u32 = u32::MAX;

/// A batch's rows grouped by the message they decode as, with the work space of decoding
/// them; kept from batch to batch.
#[derive(Default)]
struct Grouping {
    /// Each row's message index, or [`NO_MESSAGE`].
    message_of: Vec<u32>,
    /// The rows of message `m`, in log order: `order[starts[m]..starts[m + 1]]`.
    starts: Vec<u32>,
    order: Vec<u32>,
    padded: Vec<u8>,
    cells: Vec<Option<(f64, Option<i64>)>>,
    /// A paged message's rows that carry a signal, and which (a bit each).
    carrying_rows: Vec<(u32, u64)>,
}

impl Grouping {
    /// Each row of `f` to its message (a counting sort, so each message's rows stay in log
    /// order), those that decode as none counted in `undecoded` by why.
    fn group(&mut self, db: &Database, f: &FrameSlices, undecoded: &mut [u64; 5]) {
        let n = f.t_s.len();
        self.message_of.clear();
        self.starts.clear();
        self.starts.resize(db.messages.len() + 1, 0);
        for i in 0..n {
            let flags = f.flags[i];
            let m = if flags & FrameColumns::ERROR != 0 {
                Err(Undecoded::ErrorFrame)
            } else if flags & FrameColumns::REMOTE != 0 {
                Err(Undecoded::Remote)
            } else {
                let len = f.offsets[i + 1] - f.offsets[i];
                db.message_for(f.id[i], flags & FrameColumns::EXTENDED != 0, len)
            };
            let m = match m {
                Ok(m) => {
                    self.starts[m + 1] += 1;
                    m as u32
                }
                Err(why) => {
                    undecoded[why as usize] += 1;
                    NO_MESSAGE
                }
            };
            self.message_of.push(m);
        }
        for m in 0..db.messages.len() {
            self.starts[m + 1] += self.starts[m];
        }
        let decodable = self.starts[db.messages.len()] as usize;
        self.order.clear();
        self.order.resize(decodable, 0);
        // `starts[m]` runs through message m's slots, then is set back.
        for (i, &m) in self.message_of.iter().enumerate() {
            if m != NO_MESSAGE {
                let slot = &mut self.starts[m as usize];
                self.order[*slot as usize] = i as u32;
                *slot += 1;
            }
        }
        for m in (0..db.messages.len()).rev() {
            self.starts[m + 1] = self.starts[m];
        }
        self.starts[0] = 0;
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
    grouping: Grouping,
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
            grouping: Grouping::default(),
            decoded_frames: 0,
            signal_values: 0,
            undecoded: [0; 5],
        })
    }

    /// Decodes one batch and writes it as a row group (`whole`), or, where it is a part of
    /// one (the first row group comes in parts of [`FIRST_BATCH`] rows, so that decoding
    /// starts before a whole batch is read), keeps its rows until the row group is whole;
    /// hands back its buffers, emptied, for the next.
    fn batch(
        &mut self,
        mut rows: FrameColumns,
        buses: &[String],
        whole: bool,
    ) -> Result<FrameColumns, RunDirError> {
        self.decode_batch(&rows, buses)?;
        rows.set_bus_names(buses);
        let table = self.frames.columns();
        if table.rows() == 0 {
            // A whole batch, or a row group's first part in the reader's buffers, which have
            // room for all of it.
            std::mem::swap(table, &mut rows);
        } else {
            table.set_bus_names(buses);
            table.append(&mut rows);
        }
        if !whole && table.rows() < BATCH {
            // A part: kept until the row group is whole (or written by `finish`).
            return Ok(rows);
        }
        self.frames.flush()?;
        if let Some(view) = self.unit_view.as_mut() {
            view.flush()?;
        }
        Ok(rows)
    }

    /// A batch's frames into the signal tables a message at a time (each message's rows in
    /// log order), a signal's column at a time where the message has no multiplexing; then,
    /// in log order, the frames the unit view reads into it.
    fn decode_batch(&mut self, rows: &FrameColumns, buses: &[String]) -> Result<(), RunDirError> {
        let f = rows.slices();
        let db = self.db;
        let g = &mut self.grouping;
        g.group(db, &f, &mut self.undecoded);
        // Each payload followed by room for a field's window load (`raw_bits_from`).
        g.padded.clear();
        g.padded.extend_from_slice(f.data);
        g.padded.resize(f.data.len() + PADDED_LEN, 0);
        let Grouping {
            message_of,
            starts,
            order,
            padded,
            cells,
            carrying_rows,
        } = g;
        for (mi, msg) in db.messages.iter().enumerate() {
            let mut rest = &order[starts[mi] as usize..starts[mi + 1] as usize];
            while !rest.is_empty() {
                // At most the rows the message's table has room for: a row group is never
                // larger than the table's, nor its buffers.
                let (group, later) = rest.split_at(rest.len().min(self.signals.room(mi)));
                rest = later;
                if msg.selectors.is_empty() {
                    self.decoded_frames += group.len() as u64;
                    if msg.signals.is_empty() {
                        continue;
                    }
                    self.signal_values += (group.len() * msg.signals.len()) as u64;
                    self.signals.append(mi, buses, |t| {
                        t.keys(group.iter().map(|&i| i as usize), f.t_s, f.bus, f.line);
                        let payload_starts = || group.iter().map(|&i| f.offsets[i as usize]);
                        for (si, s) in msg.signals.iter().enumerate() {
                            if t.labelled(si) {
                                t.cells(
                                    si,
                                    payload_starts()
                                        .map(|at| s.value_of(s.raw_bits_from(&padded[at..]))),
                                );
                            } else {
                                t.values(si, |out| s.extend_values(out, padded, payload_starts()));
                            }
                        }
                    })?;
                    continue;
                }
                if let Some(pages) = &msg.pages {
                    // Multiplexed by one selector with a page table: each frame's signals
                    // looked up, then the table filled a column at a time as without
                    // multiplexing, a signal a frame does not carry null (a value that opens
                    // no page leaves the frame undecoded, one that opens a page of no signal
                    // decoded, and either out of the table).
                    let selector = &msg.signals[pages.selector];
                    carrying_rows.clear();
                    let (mut decoded, mut values, mut bad) = (0u64, 0u64, 0u64);
                    for &i in group {
                        let at = f.offsets[i as usize];
                        match pages.carried[selector.raw_bits_from(&padded[at..]) as usize] {
                            None => bad += 1,
                            Some(carried) => {
                                decoded += 1;
                                values += u64::from(carried.count_ones());
                                if carried != 0 {
                                    carrying_rows.push((i, carried));
                                }
                            }
                        }
                    }
                    self.decoded_frames += decoded;
                    self.signal_values += values;
                    self.undecoded[Undecoded::BadMuxPage as usize] += bad;
                    if carrying_rows.is_empty() {
                        continue;
                    }
                    let in_every_row = carrying_rows.iter().fold(u64::MAX, |m, &(_, c)| m & c);
                    let rows = &*carrying_rows;
                    self.signals.append(mi, buses, |t| {
                        t.keys(rows.iter().map(|&(i, _)| i as usize), f.t_s, f.bus, f.line);
                        let payload_starts = || rows.iter().map(|&(i, _)| f.offsets[i as usize]);
                        for (si, s) in msg.signals.iter().enumerate() {
                            let bit = 1u64 << si;
                            if t.labelled(si) {
                                for (&(_, carried), at) in rows.iter().zip(payload_starts()) {
                                    let cell = (carried & bit != 0)
                                        .then(|| s.value_of(s.raw_bits_from(&padded[at..])));
                                    t.cell(si, cell);
                                }
                            } else if in_every_row & bit != 0 {
                                t.values(si, |out| s.extend_values(out, padded, payload_starts()));
                            } else {
                                let cells =
                                    rows.iter()
                                        .zip(payload_starts())
                                        .map(|(&(_, carried), at)| {
                                            (carried & bit != 0).then(|| {
                                                s.value_of(s.raw_bits_from(&padded[at..])).0
                                            })
                                        });
                                t.nullable_values(si, cells);
                            }
                        }
                    })?;
                    continue;
                }
                // Multiplexed: a frame at a time, its cells settled before its row is kept (a
                // multiplexor that opens no page leaves the frame undecoded and out of the table).
                let (mut decoded, mut values, mut bad) = (0u64, 0u64, 0u64);
                self.signals.append(mi, buses, |t| {
                    for &i in group {
                        let i = i as usize;
                        cells.clear();
                        cells.resize(msg.signals.len(), None);
                        let mut carried = 0u64;
                        let data = &padded[f.offsets[i]..];
                        let r = db.decode_multiplexed(mi, data, |si, value, raw| {
                            cells[si] = Some((value, raw));
                            carried += 1;
                        });
                        if r.is_err() {
                            bad += 1;
                            continue;
                        }
                        decoded += 1;
                        values += carried;
                        if carried == 0 {
                            continue;
                        }
                        t.key(f.t_s[i], f.bus[i], f.line[i]);
                        for (si, c) in cells.iter().enumerate() {
                            t.cell(si, *c);
                        }
                    }
                })?;
                self.decoded_frames += decoded;
                self.signal_values += values;
                self.undecoded[Undecoded::BadMuxPage as usize] += bad;
            }
        }
        if let Some(view) = self.unit_view.as_mut() {
            for (i, &m) in message_of.iter().enumerate() {
                if m == NO_MESSAGE || !view.reads(m as u16) {
                    continue;
                }
                // its message is known and checked: decoded from the padded payloads
                self.decoded.clear();
                let data = &padded[f.offsets[i]..];
                if db
                    .decode_message(m as usize, data, &mut self.decoded)
                    .is_ok()
                    && !self.decoded.is_empty()
                {
                    view.push(m as u16, f.t_s[i], &self.decoded);
                }
            }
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
                    let empty = decoder.batch(rows, &buses, false)?;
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
    #[inline]
    pub fn sync_buses(&mut self, buses: &BusNames) {
        if buses.names().len() != self.buses.names().len() {
            self.buses = buses.clone();
        }
    }

    /// Inlined into the reader's sink with the frame's path, the rest out of line: called,
    /// every frame saved and restored each register the whole function used
    /// (benches/README.md).
    #[inline(always)]
    pub fn record(&mut self, rec: &Record) -> Result<(), RunDirError> {
        self.counts.lines += 1;
        match rec {
            Record::Meta => self.counts.meta += 1,
            Record::Reject(r) => self.reject(r)?,
            Record::Frame(f) => self.frame(f)?,
        }
        Ok(())
    }

    #[inline(never)]
    fn reject(&mut self, r: &Reject) -> Result<(), RunDirError> {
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

    #[inline]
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
        if self.batch.rows() >= self.batch_rows() {
            self.flush()?;
        }
        Ok(())
    }

    /// Rows of the batch being read: for a decoding thread, the first row group in parts of
    /// [`FIRST_BATCH`] rows.
    fn batch_rows(&self) -> usize {
        match self.decoding {
            Decoding::Thread(_) if self.counts.frames <= BATCH as u64 => FIRST_BATCH,
            _ => BATCH,
        }
    }

    /// The batch so far to the decoder: one row group of frames and the unit rows of the same
    /// stretch of log (or, to a decoding thread, a part of the first).
    #[inline(never)]
    fn flush(&mut self) -> Result<(), RunDirError> {
        let buses = self.buses.names();
        match &mut self.decoding {
            Decoding::Here(d) => {
                let rows = std::mem::take(&mut self.batch);
                self.batch = d.batch(rows, buses, true)?;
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
                run.record(&Record::Frame(f)).unwrap();
            }
            drop(run);
            let frames = guidance_run::read_table(&partial.join(files::FRAMES)).unwrap();
            assert_eq!(frames.height(), 2 * BATCH);
        });
        drop(dir);
        assert!(!partial.exists() && !out.exists());
    }

    #[test]
    fn a_threaded_run_writes_whole_row_groups_from_its_first_part_batches() {
        // The decoding thread gets the first row group in parts of FIRST_BATCH rows:
        // frames.parquet still holds row groups of BATCH rows, then the rest, every
        // frame once and in order, as does a run decoded on the caller's thread; and the
        // signal tables hold the same rows either way.
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
        let db = Database::load(&root.join("tests/data/peers/peer.dbc")).unwrap();
        let tmp = tempfile::tempdir().unwrap();
        let frames = random_frames(&db, 2 * BATCH + FIRST_BATCH + 77, 11);
        let run_of = |name: &str, threaded: bool| {
            let out = tmp.path().join(name);
            let dir = RunDirWriter::create(&out).unwrap();
            std::thread::scope(|scope| {
                let run = if threaded {
                    MeasuredRun::create_threaded(scope, &db, None, &dir).unwrap()
                } else {
                    MeasuredRun::create(&db, None, &dir).unwrap()
                };
                record_all(run, dir, &frames);
            });
            out
        };
        let (threaded, here) = (run_of("threaded", true), run_of("here", false));
        let groups = guidance_run::row_group_rows(&threaded.join(files::FRAMES)).unwrap();
        assert_eq!(groups, [BATCH, BATCH, FIRST_BATCH + 77]);
        let t = guidance_run::read_table(&threaded.join(files::FRAMES)).unwrap();
        let h = guidance_run::read_table(&here.join(files::FRAMES)).unwrap();
        assert!(t.equals_missing(&h));
        let lines: Vec<u64> = t
            .column("line")
            .unwrap()
            .u64()
            .unwrap()
            .into_no_null_iter()
            .collect();
        assert_eq!(lines, (1..=frames.len() as u64).collect::<Vec<_>>());
        for m in &db.messages {
            let file = format!(
                "{}/{}",
                guidance_run::message_tables::SIGNALS_DIR,
                guidance_run::message_tables::table_file(&m.name)
            );
            let (a, b) = (threaded.join(&file), here.join(&file));
            assert_eq!(a.exists(), b.exists(), "{file}");
            if a.exists() {
                let (a, b) = (
                    guidance_run::read_table(&a).unwrap(),
                    guidance_run::read_table(&b).unwrap(),
                );
                assert!(a.equals_missing(&b), "{file}");
            }
        }
    }

    /// The buses the random frames are on: can0 and can1.
    fn two_buses() -> BusNames {
        let mut buses = BusNames::default();
        buses.intern(b"can0");
        buses.intern(b"can1");
        buses
    }

    /// `frames` (on [`two_buses`]) through `run`, then the run finished.
    fn record_all(mut run: MeasuredRun, dir: RunDirWriter, frames: &[CanFrame]) -> IngestSummary {
        run.sync_buses(&two_buses());
        for f in frames {
            run.record(&Record::Frame(*f)).unwrap();
        }
        let facts = LogFacts {
            log: std::path::Path::new("x.log"),
            format: LogFormat::Candump,
            compression: None,
            inputs: vec![],
            header_start_ns: None,
            unit_view_note: None,
            live: None,
        };
        run.finish(dir, facts).unwrap()
    }

    /// Random frames (seeded): every message's id and a few unknown ones, every CAN FD
    /// length, some remote and error frames, payloads short of their message.
    fn random_frames(db: &Database, n: usize, seed: u64) -> Vec<CanFrame> {
        let mut x = seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1;
        let mut next = move || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            x
        };
        let lens = [0usize, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64];
        (0..n)
            .map(|k| {
                let mut f = CanFrame::new(1_000_000_000 + k as i64 * 1_000, k as u64 + 1);
                let r = next();
                match r % 10 {
                    0 => (f.id, f.extended) = ((r >> 8) as u32 & 0x7ff, false),
                    // the first message half the time: its table fills before the others
                    1..=5 => (f.id, f.extended) = (db.messages[0].id, db.messages[0].extended),
                    _ => {
                        let m = &db.messages[(r >> 8) as usize % db.messages.len()];
                        (f.id, f.extended) = (m.id, m.extended);
                    }
                }
                // mostly the message's own length, now and then any length
                let own = db
                    .lookup(f.id, f.extended)
                    .map_or(8, |m| db.messages[m].size);
                let len = if r % 7 == 0 {
                    lens[(r >> 20) as usize % 16]
                } else {
                    own
                };
                f.len = len as u8;
                f.fd = len > 8;
                f.dlc = crate::frame::dlc_for_len(len).unwrap();
                // small bytes make multiplexors select the pages DBCs define (0, 1, 2, ...)
                let mask = [0x01u8, 0x03, 0xff][(r >> 28) as usize % 3];
                for b in f.data[..len].iter_mut() {
                    *b = next() as u8 & mask;
                }
                f.remote = r % 31 == 1;
                f.error = r % 37 == 2;
                f.bus = (r >> 40) as u16 % 2;
                f
            })
            .collect()
    }

    #[test]
    fn a_batch_decodes_as_its_frames_one_by_one() {
        // The batch decoder (a message at a time, a signal's column at a time) against
        // `decode_data` frame by frame (checked against cantools in tests/peers.rs; a paged
        // message goes through its page table both ways, the table checked against the
        // general rule in decode.rs): the
        // same rows in every signal table, the same counts, over DBCs with plain,
        // multiplexed, cascaded and value-table signals, at sizes across the batch.
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data");
        // peer.dbc's first message gets rows for a few of its table's row groups, so its
        // batches are split where the table fills.
        let mux = BATCH + 5_000;
        for (dbc, seed, n) in [
            ("peers/peer.dbc", 1u64, 6 * BATCH + 5_000),
            (
                "cantools_corpus/issue_184_extended_mux_cascaded.dbc",
                2,
                mux,
            ),
            (
                "cantools_corpus/issue_184_extended_mux_multiple_values.dbc",
                3,
                mux,
            ),
            ("cantools_corpus/multiplex_2.dbc", 4, mux),
            ("cantools_corpus/multiplex_choices_dumped.dbc", 5, mux),
            // 64-bit fields over nine bytes, Intel and Motorola, and fields ending at their
            // message's end, in a 24-byte CAN FD message and a 3-byte one
            ("wide_fields.dbc", 6, mux),
            // a page table's message whose pages hold labelled signals, one page only its
            // multiplexor's label, and a signal in every frame
            ("paged_mux_labels.dbc", 7, mux),
        ] {
            let db = Database::load(&root.join(dbc)).unwrap();
            let frames = random_frames(&db, n, seed);
            let tmp = tempfile::tempdir().unwrap();
            let out = tmp.path().join("run");
            let dir = RunDirWriter::create(&out).unwrap();
            let run = MeasuredRun::create(&db, None, &dir).unwrap();
            let summary = record_all(run, dir, &frames);
            let buses = two_buses();

            // Frame by frame: each message's rows (the frame and its cells), and the counts.
            type Row<'f> = (&'f CanFrame, Vec<Option<(f64, Option<i64>)>>);
            let mut want: Vec<Vec<Row>> = vec![vec![]; db.messages.len()];
            let (mut decoded, mut signals) = (0u64, 0u64);
            let mut undecoded: BTreeMap<&str, u64> = BTreeMap::new();
            for f in &frames {
                let mut out = Vec::new();
                match db.decode(f, &mut out) {
                    Ok(()) => {
                        decoded += 1;
                        signals += out.len() as u64;
                        if let Some(first) = out.first() {
                            let m = first.message as usize;
                            let mut row = vec![None; db.messages[m].signals.len()];
                            for s in &out {
                                row[s.signal as usize] = Some((s.value, s.raw));
                            }
                            want[m].push((f, row));
                        }
                    }
                    Err(why) => *undecoded.entry(why.code()).or_default() += 1,
                }
            }
            let c = &summary.counts;
            assert_eq!((c.decoded, c.signals), (decoded, signals), "{dbc}");
            for (why, n) in &c.undecoded {
                assert_eq!(*n, undecoded.get(why).copied().unwrap_or(0), "{dbc} {why}");
            }
            let seen = |why: &str| undecoded.get(why).copied().unwrap_or(0);
            assert!(
                decoded > 500 && seen("too_short_for_message") > 0 && seen("unknown_id") > 0,
                "{dbc}: {decoded} decoded, {undecoded:?}"
            );
            if dbc.contains("mux") {
                assert!(seen("bad_mux_page") > 0, "{dbc}: {undecoded:?}");
            }
            let t0 = frames[0].t_ns;
            let mut labelled = 0;
            for (m, msg) in db.messages.iter().enumerate() {
                let path = guidance_run::message_tables::table_path(&out, &msg.name);
                if want[m].is_empty() {
                    assert!(!path.exists(), "{dbc} {}", msg.name);
                    continue;
                }
                let df = guidance_run::read_table(&path).unwrap();
                let lines = df.column("line").unwrap().u64().unwrap().clone();
                let line: Vec<u64> = (0..lines.len()).map(|i| lines.get(i).unwrap()).collect();
                assert_eq!(line, want[m].iter().map(|r| r.0.line).collect::<Vec<_>>());
                let t_s = df.column("t_s").unwrap().f64().unwrap().clone();
                let t_s: Vec<f64> = (0..t_s.len()).map(|i| t_s.get(i).unwrap()).collect();
                let t_want: Vec<f64> = want[m]
                    .iter()
                    .map(|r| (r.0.t_ns - t0) as f64 * 1e-9)
                    .collect();
                assert_eq!(t_s, t_want, "{dbc} {}", msg.name);
                let bus = guidance_run::str_values(&df, "bus").unwrap();
                let bus_want: Vec<Option<String>> = want[m]
                    .iter()
                    .map(|r| Some(buses.name(r.0.bus).to_string()))
                    .collect();
                assert_eq!(bus, bus_want, "{dbc} {}", msg.name);
                if dbc.starts_with("peers") && m == 0 {
                    assert!(line.len() > 3 * 65_536, "{}: {} rows", msg.name, line.len());
                }
                for (si, s) in msg.signals.iter().enumerate() {
                    let col = df.column(&s.name).unwrap().f64().unwrap().clone();
                    let got: Vec<Option<f64>> = (0..col.len()).map(|i| col.get(i)).collect();
                    let w: Vec<Option<f64>> =
                        want[m].iter().map(|r| r.1[si].map(|c| c.0)).collect();
                    // NaN payloads of float signals compare by their bits
                    let bits = |v: &[Option<f64>]| -> Vec<Option<u64>> {
                        v.iter().map(|x| x.map(f64::to_bits)).collect()
                    };
                    assert_eq!(bits(&got), bits(&w), "{dbc} {}.{}", msg.name, s.name);
                    if s.labels.is_empty() {
                        continue;
                    }
                    // the label of each raw value, by the DBC's value table
                    let labels = guidance_run::str_values(&df, &format!("{}_label", s.name));
                    let label_want: Vec<Option<String>> = want[m]
                        .iter()
                        .map(|r| {
                            let raw = r.1[si].and_then(|c| c.1)?;
                            s.label(raw).map(str::to_string)
                        })
                        .collect();
                    assert_eq!(labels.unwrap(), label_want, "{dbc} {}.{}", msg.name, s.name);
                    labelled += label_want.iter().flatten().count();
                }
            }
            if ["peer", "choices", "wide", "labels"]
                .iter()
                .any(|k| dbc.contains(k))
            {
                assert!(labelled > 0, "{dbc}: no label compared");
            }
        }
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

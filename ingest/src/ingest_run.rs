//! A CAN log into a measured run directory: every line is a frame or a reject, every frame
//! decodes or is counted undecoded, and the counts in the manifest add up.

use crate::asc::AscParser;
use crate::candump;
use crate::dbc::Database;
use crate::decode::{SignalValue, Undecoded};
use crate::frame::{BusNames, CanFrame};
use crate::mcap_ros2::McapItem;
use crate::record::{Record, Reject, RejectKind};
use crate::unit_map::UnitMap;
use guidance_run::polars::prelude::*;
use guidance_run::polars_arrow::bitmap::MutableBitmap;
use guidance_run::{
    files, take_reserved, vec_column, HashingReader, InputFile, InputRole, Manifest,
    MessageColumns, MessageTables, RunDirError, RunDirWriter, SignalCell, SpeedSample, TableWriter,
    UnitColumns, UnitValues,
};
use std::collections::BTreeMap;
use std::io::Read;
use std::path::Path;

#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LogFormat {
    Candump,
    Asc,
    Mcap,
    Blf,
    Mf4,
}

impl LogFormat {
    pub fn name(self) -> &'static str {
        match self {
            LogFormat::Candump => "candump",
            LogFormat::Asc => "asc",
            LogFormat::Mcap => "mcap",
            LogFormat::Blf => "blf",
            LogFormat::Mf4 => "mf4",
        }
    }
}

impl std::str::FromStr for LogFormat {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "candump" => Ok(LogFormat::Candump),
            "asc" => Ok(LogFormat::Asc),
            "mcap" => Ok(LogFormat::Mcap),
            "blf" => Ok(LogFormat::Blf),
            "mf4" | "mdf" => Ok(LogFormat::Mf4),
            _ => Err(format!(
                "unknown log format \"{s}\" (expected candump, asc, mcap, blf or mf4)"
            )),
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum IngestError {
    #[error("{path}: cannot read: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}: empty file: expected a candump, ASC, MCAP, BLF or MF4 log")]
    Empty { path: String },
    #[error("{path}: unknown log format: {why}; expected candump (`(seconds) can0 123#DATA`), Vector ASC, MCAP, Vector BLF or ASAM MF4 (pass --format to force one)")]
    UnknownFormat { path: String, why: String },
    #[error("{path}: not a readable MCAP file: {message}")]
    Mcap { path: String, message: String },
    #[error("{path}: not a readable {format} file: {message}")]
    Binary {
        path: String,
        format: &'static str,
        message: String,
    },
    #[error(transparent)]
    Output(#[from] RunDirError),
}

/// Guesses the format from the first bytes: MCAP magic, or the first non-blank text line.
pub fn detect_format(path: &Path) -> Result<LogFormat, IngestError> {
    let p = path.display().to_string();
    let mut head = vec![0u8; 8192];
    let mut f = std::fs::File::open(path).map_err(|source| IngestError::Io {
        path: p.clone(),
        source,
    })?;
    let mut n = 0;
    while n < head.len() {
        let k = f.read(&mut head[n..]).map_err(|source| IngestError::Io {
            path: p.clone(),
            source,
        })?;
        if k == 0 {
            break;
        }
        n += k;
    }
    head.truncate(n);
    if head.iter().all(|b| b.is_ascii_whitespace()) {
        return Err(IngestError::Empty { path: p });
    }
    if head.starts_with(b"\x89MCAP") {
        return Ok(LogFormat::Mcap);
    }
    if head.starts_with(b"LOGG") {
        return Ok(LogFormat::Blf);
    }
    if head.starts_with(b"MDF     ") || head.starts_with(b"UnFinMF ") {
        return Ok(LogFormat::Mf4);
    }
    for line in head.split(|&b| b == b'\n') {
        let t = crate::text::trim_start(crate::text::trim_end(line));
        if t.is_empty() {
            continue;
        }
        if t.starts_with(b"(") {
            return Ok(LogFormat::Candump);
        }
        let first = crate::text::fields(t).next().unwrap_or(b"");
        if matches!(
            first,
            b"date" | b"base" | b"Begin" | b"//" | b"no" | b"internal"
        ) || (crate::text::parse_seconds_ns(first).is_some()
            && crate::text::fields(t).count() >= 3)
        {
            return Ok(LogFormat::Asc);
        }
        let why = if std::str::from_utf8(t).is_err() || t.iter().any(|&b| b < 0x09) {
            "the first line is binary, not text".to_string()
        } else {
            format!(
                "the first line `{}` is neither candump nor ASC",
                String::from_utf8_lossy(&t[..t.len().min(60)])
            )
        };
        return Err(IngestError::UnknownFormat { path: p, why });
    }
    Err(IngestError::UnknownFormat {
        path: p,
        why: "no line found in the first 8 KiB".into(),
    })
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

#[derive(Clone, Debug, serde::Serialize)]
pub struct IngestSummary {
    pub log: String,
    pub format: LogFormat,
    pub out: String,
    pub counts: IngestCounts,
    pub t_last_s: f64,
    pub start_unix_ns: Option<i64>,
}

const BATCH: usize = 1 << 16;

/// Column buffers for one row group of `frames.parquet`.
struct Batches {
    buses: Vec<String>,
    f_t_ns: Vec<i64>,
    f_t_s: Vec<f64>,
    f_bus: Vec<u32>,
    f_id: Vec<u32>,
    f_flags: [MutableBitmap; 6],
    f_dlc: Vec<u8>,
    f_data: Vec<u8>,
    f_offsets: Vec<usize>,
    f_line: Vec<u64>,
}

impl Batches {
    fn new() -> Self {
        Batches {
            buses: Vec::new(),
            f_t_ns: Vec::new(),
            f_t_s: Vec::new(),
            f_bus: Vec::new(),
            f_id: Vec::new(),
            f_flags: Default::default(),
            f_dlc: Vec::new(),
            f_data: Vec::new(),
            f_offsets: vec![0],
            f_line: Vec::new(),
        }
    }

    fn push_frame(&mut self, f: &CanFrame, t_s: f64) {
        self.f_t_ns.push(f.t_ns);
        self.f_t_s.push(t_s);
        self.f_bus.push(f.bus as u32);
        self.f_id.push(f.id);
        for (col, v) in self
            .f_flags
            .iter_mut()
            .zip([f.extended, f.fd, f.brs, f.esi, f.remote, f.error])
        {
            col.push(v);
        }
        self.f_dlc.push(f.dlc);
        self.f_data.extend_from_slice(f.payload());
        self.f_offsets.push(self.f_data.len());
        self.f_line.push(f.line);
    }

    fn frames_df(&mut self) -> PolarsResult<DataFrame> {
        let n = self.f_t_ns.len();
        let data: Vec<&[u8]> = self
            .f_offsets
            .windows(2)
            .map(|w| &self.f_data[w[0]..w[1]])
            .collect();
        let [ext, fd, brs, esi, remote, error] = std::mem::take(&mut self.f_flags);
        let flag = |name: &str, v: MutableBitmap| -> Column {
            BooleanChunked::from_bitmap(name.into(), v.into())
                .into_series()
                .into()
        };
        let cols = vec![
            vec_column::<Float64Type>("t_s", take_reserved(&mut self.f_t_s)),
            vec_column::<Int64Type>("t_ns", take_reserved(&mut self.f_t_ns)),
            // Plain strings (Parquet dictionary-encodes them): the bus names are known only at
            // the end, and an enum's categories are fixed in the schema when the file opens.
            Column::new(
                "bus".into(),
                take_reserved(&mut self.f_bus)
                    .iter()
                    .map(|&b| self.buses[b as usize].as_str())
                    .collect::<Vec<_>>(),
            ),
            vec_column::<UInt32Type>("id", take_reserved(&mut self.f_id)),
            flag("extended", ext),
            flag("fd", fd),
            flag("brs", brs),
            flag("esi", esi),
            flag("remote", remote),
            flag("error", error),
            vec_column::<UInt8Type>("dlc", take_reserved(&mut self.f_dlc)),
            Column::new("data".into(), data),
            vec_column::<UInt64Type>("line", take_reserved(&mut self.f_line)),
        ];
        self.f_data.clear();
        self.f_offsets.truncate(1);
        DataFrame::new(n, cols)
    }
}

fn rejects_df(rejects: &[Reject]) -> PolarsResult<DataFrame> {
    DataFrame::new(
        rejects.len(),
        vec![
            Column::new(
                "line".into(),
                rejects.iter().map(|r| r.line).collect::<Vec<_>>(),
            ),
            Column::new(
                "reason".into(),
                rejects.iter().map(|r| r.kind.code()).collect::<Vec<_>>(),
            ),
            Column::new(
                "detail".into(),
                rejects
                    .iter()
                    .map(|r| r.detail.as_str())
                    .collect::<Vec<_>>(),
            ),
            Column::new(
                "raw".into(),
                rejects.iter().map(|r| r.raw.as_str()).collect::<Vec<_>>(),
            ),
        ],
    )
}

fn schema_of(df: PolarsResult<DataFrame>) -> Schema {
    df.expect("empty batch builds").schema().as_ref().clone()
}

struct Collector<'a> {
    db: &'a Database,
    map: Option<&'a UnitMap>,
    out_path: String,
    batches: Batches,
    buses: BusNames,
    frames_w: TableWriter,
    signals: MessageTables,
    rejects: Vec<Reject>,
    rejects_w: TableWriter,
    units: UnitColumns,
    units_w: Option<TableWriter>,
    speed: Vec<SpeedSample>,
    last_counter: Vec<Option<u64>>,
    lost: Vec<u64>,
    decoded: Vec<SignalValue>,
    counts: IngestCounts,
    undecoded: [u64; 5],
    t0_ns: Option<i64>,
    prev_ns: i64,
    t_last_ns: i64,
    odometer0: Option<f64>,
}

/// Frames lost between two readings of a rolling counter (`prev`, `now` < `modulus`).
fn frames_skipped(prev: u64, now: u64, modulus: u64) -> u64 {
    (now + modulus - prev - 1) % modulus
}

/// Seconds from `t0_ns` to `t_ns`. Any two readable timestamps (an MCAP log time past 2262
/// reads as negative) are subtracted without overflow.
fn seconds_since(t0_ns: i64, t_ns: i64) -> f64 {
    (i128::from(t_ns) - i128::from(t0_ns)) as f64 * 1e-9
}

fn pe(path: &str, e: PolarsError) -> RunDirError {
    RunDirError::Parquet {
        path: path.to_string(),
        message: e.to_string(),
    }
}

impl<'a> Collector<'a> {
    fn new(
        db: &'a Database,
        map: Option<&'a UnitMap>,
        dir: &RunDirWriter,
    ) -> Result<Self, RunDirError> {
        let mut probe = Batches::new();
        let frames_w =
            TableWriter::create(&dir.path(files::FRAMES), &schema_of(probe.frames_df()))?;
        let signals = MessageTables::create(dir.partial(), message_columns(db))?;
        let rejects_w =
            TableWriter::create(&dir.path(files::REJECTS), &schema_of(rejects_df(&[])))?;
        let n_units = map.map_or(0, |m| m.units.len());
        let unit_names: Vec<String> =
            map.map_or(vec![], |m| m.units.iter().map(|u| u.unit.clone()).collect());
        let units_w = match map {
            Some(_) => {
                let probe = UnitColumns::new(unit_names.clone()).take_frame();
                Some(TableWriter::create(
                    &dir.path(files::UNITS),
                    &schema_of(probe),
                )?)
            }
            None => None,
        };
        Ok(Collector {
            db,
            map,
            out_path: dir.target().display().to_string(),
            batches: Batches::new(),
            buses: BusNames::default(),
            frames_w,
            signals,
            rejects: Vec::new(),
            rejects_w,
            units: UnitColumns::new(unit_names),
            units_w,
            speed: Vec::new(),
            last_counter: vec![None; n_units],
            lost: vec![0; n_units],
            decoded: Vec::with_capacity(64),
            counts: IngestCounts::default(),
            undecoded: [0; 5],
            t0_ns: None,
            prev_ns: i64::MIN,
            t_last_ns: i64::MIN,
            odometer0: None,
        })
    }

    /// Takes a reader's bus names when it has met a new bus.
    fn sync_buses(&mut self, buses: &BusNames) {
        if buses.names().len() != self.buses.names().len() {
            self.buses = buses.clone();
        }
    }

    fn record(&mut self, rec: Record) -> Result<(), RunDirError> {
        self.counts.lines += 1;
        match rec {
            Record::Meta => self.counts.meta += 1,
            Record::Reject(r) => {
                self.counts.rejected += 1;
                *self
                    .counts
                    .rejects_by_reason
                    .entry(r.kind.code())
                    .or_default() += 1;
                self.rejects.push(r);
                if self.rejects.len() >= BATCH {
                    self.flush_rejects()?;
                }
            }
            Record::Frame(f) => self.frame(&f)?,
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
        self.batches.push_frame(f, t_s);
        self.decoded.clear();
        match self.db.decode(f, &mut self.decoded) {
            Ok(()) => {
                self.counts.decoded += 1;
                let decoded = std::mem::take(&mut self.decoded);
                if let Some(first) = decoded.first() {
                    let cells = decoded.iter().map(|s| SignalCell {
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
                }
                self.counts.signals += decoded.len() as u64;
                if let (Some(map), Some(first)) = (self.map, decoded.first()) {
                    self.map_frame(map, first.message, t_s, &decoded);
                }
                self.decoded = decoded;
            }
            Err(why) => self.undecoded[why as usize] += 1,
        }
        if self.batches.f_t_s.len() >= BATCH {
            self.flush()?;
        }
        Ok(())
    }

    fn map_frame(&mut self, map: &UnitMap, message: u16, t_s: f64, decoded: &[SignalValue]) {
        // Without multiplexing a message decodes every signal in order: try that slot first.
        let decoded_of = |r: &crate::unit_map::SignalRef| {
            decoded
                .get(r.signal as usize)
                .filter(|s| s.signal == r.signal)
                .or_else(|| decoded.iter().find(|s| s.signal == r.signal))
        };
        let value = |r: &crate::unit_map::SignalRef| decoded_of(r).map(|s| r.convert(s.value));
        if let Some(u) = map.unit_of_message(message) {
            let ch = &map.units[u];
            // The counter's raw bits, not its scaled value: a DBC factor or offset on it must
            // not push the count outside its modulus.
            let counter = ch.counter.as_ref().and_then(|r| decoded_of(r)?.raw);
            if let Some(raw) = counter {
                let now = raw.rem_euclid(ch.counter_modulus as i64) as u64;
                if let Some(prev) = self.last_counter[u] {
                    self.lost[u] += frames_skipped(prev, now, ch.counter_modulus);
                }
                self.last_counter[u] = Some(now);
            }
            self.counts.unit_samples += 1;
            self.units.push(
                u as u32,
                t_s,
                &UnitValues {
                    gap_mm: value(&ch.gap_mm),
                    current_a: value(&ch.current_a),
                    voltage_v: ch.voltage_v.as_ref().and_then(&value),
                    accel_mps2: ch.accel_mps2.as_ref().and_then(&value),
                    status: ch
                        .status
                        .as_ref()
                        .and_then(&value)
                        .map(|v| v.round() as i64),
                    force_n: None,
                },
            );
        } else if message == map.speed.message {
            if let Some(v) = value(&map.speed.speed_mps) {
                let distance_m = map
                    .speed
                    .distance_m
                    .as_ref()
                    .and_then(value)
                    .map(|d| d - *self.odometer0.get_or_insert(d));
                self.speed.push(SpeedSample {
                    t_s,
                    speed_mps: v,
                    distance_m,
                });
            }
        }
    }

    fn flush(&mut self) -> Result<(), RunDirError> {
        self.batches.buses = self.buses.names().to_vec();
        let df = self
            .batches
            .frames_df()
            .map_err(|e| pe(&self.out_path, e))?;
        self.frames_w.write(&df)?;
        if let Some(w) = self.units_w.as_mut() {
            let df = self.units.take_frame().map_err(|e| pe(&self.out_path, e))?;
            w.write(&df)?;
        }
        Ok(())
    }

    fn flush_rejects(&mut self) -> Result<(), RunDirError> {
        let df = rejects_df(&self.rejects).map_err(|e| pe(&self.out_path, e))?;
        self.rejects.clear();
        self.rejects_w.write(&df)
    }
}

impl Collector<'_> {
    fn finish(
        mut self,
        dir: RunDirWriter,
        log: &Path,
        format: LogFormat,
        inputs: Vec<InputFile>,
        asc_start_ns: Option<i64>,
        unit_view: Option<&str>,
    ) -> Result<IngestSummary, IngestError> {
        self.flush()?;
        self.flush_rejects()?;
        self.frames_w.finish()?;
        self.signals.finish(self.buses.names())?;
        self.rejects_w.finish()?;
        for (i, why) in Undecoded::ALL.iter().enumerate() {
            self.counts.undecoded.insert(why.code(), self.undecoded[i]);
        }
        if let Some(map) = self.map {
            self.units_w
                .take()
                .expect("units writer with a map")
                .finish()?;
            self.counts.speed_samples = self.speed.len() as u64;
            for (u, ch) in map.units.iter().enumerate() {
                if ch.counter.is_some() {
                    self.counts
                        .lost_frames_per_unit
                        .insert(ch.unit.clone(), self.lost[u]);
                }
            }
            self.counts.lost_frames = self.lost.iter().sum();
            let out = &self.out_path;
            let mut speed = guidance_run::speed_frame(&self.speed).map_err(|e| pe(out, e))?;
            guidance_run::write_table(&dir.path(files::SPEED), &mut speed)?;
        }
        let t0 = self.t0_ns.unwrap_or(0);
        let start_unix_ns = match format {
            LogFormat::Candump | LogFormat::Mcap => self.t0_ns,
            LogFormat::Asc | LogFormat::Blf | LogFormat::Mf4 => asc_start_ns.and(self.t0_ns),
        };
        let t_last_s = if self.t0_ns.is_some() {
            seconds_since(t0, self.t_last_ns)
        } else {
            0.0
        };
        let c = &self.counts;
        let mut m = Manifest::new("measured");
        m.inputs = inputs;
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
        m.details = serde_json::json!({
            "format": format.name(),
            "buses": self.buses.names(),
            "undecoded_by_reason": c.undecoded,
            "rejects_by_reason": c.rejects_by_reason,
            "lost_frames_per_unit": c.lost_frames_per_unit,
        });
        if let Some(why) = unit_view {
            m.details["unit_view"] = why.into();
        }
        m.write(&dir.path(files::MANIFEST))
            .map_err(|e| RunDirError::io(&dir.path(files::MANIFEST), "cannot write manifest", e))?;
        let out = dir.commit()?;
        Ok(IngestSummary {
            log: log.display().to_string(),
            format,
            out: out.display().to_string(),
            counts: self.counts,
            t_last_s,
            start_unix_ns,
        })
    }
}

/// What to ingest and where; `progress` is told how many input bytes have been read.
pub struct IngestJob<'a> {
    pub log: &'a Path,
    pub format: Option<LogFormat>,
    pub db: &'a Database,
    /// The DBC's manifest entry (a file, or an embedded default).
    pub dbc_input: &'a InputFile,
    pub map: Option<(&'a UnitMap, &'a InputFile)>,
    /// Why there is no unit view (no map), for the manifest's `details.unit_view`.
    pub unit_view_note: Option<&'a str>,
    pub out: &'a Path,
}

pub fn ingest_log(job: &IngestJob, progress: &dyn Fn(u64)) -> Result<IngestSummary, IngestError> {
    let p = job.log.display().to_string();
    let io = |source| IngestError::Io {
        path: p.clone(),
        source,
    };
    let format = match job.format {
        Some(f) => f,
        None => detect_format(job.log)?,
    };
    // The log's own entry comes from the pass that reads it.
    let mut inputs = vec![job.dbc_input.clone().with_role(InputRole::Dbc)];
    if let Some((_, map_input)) = job.map {
        inputs.push(map_input.clone().with_role(InputRole::Map));
    }
    let dir = RunDirWriter::create(job.out)?;
    let mut c = Collector::new(job.db, job.map.map(|m| m.0), &dir)?;
    let mut asc_start = None;
    match format {
        LogFormat::Mcap => {
            let file = std::fs::File::open(job.log).map_err(io)?;
            // SAFETY: the map is read-only and dropped before the function returns; a log
            // truncated underneath us shows up as an MCAP error, not undefined data we keep.
            let buf = unsafe { memmap2::Mmap::map(&file) }.map_err(io)?;
            let mut hashed = HashingReader::new(&buf[..]);
            std::io::copy(&mut hashed, &mut std::io::sink()).map_err(io)?;
            inputs.insert(0, hashed.finish(job.log).with_role(InputRole::Log));
            let mut out: Result<(), RunDirError> = Ok(());
            let scanned = crate::mcap_ros2::for_each_message_guarded(&buf, |item| {
                if out.is_err() {
                    return;
                }
                let rec = match item {
                    McapItem::Frame {
                        cdr,
                        log_time_ns,
                        ordinal,
                    } => {
                        match crate::mcap_ros2::decode_frame(
                            cdr,
                            log_time_ns,
                            ordinal,
                            &mut c.buses,
                        ) {
                            Ok(f) => Record::Frame(f),
                            Err(r) => Record::Reject(r),
                        }
                    }
                    McapItem::Other => Record::Meta,
                    McapItem::Broken { ordinal, message } => {
                        Record::Reject(Reject::new(ordinal, RejectKind::BadRecord, message, b""))
                    }
                };
                out = c.record(rec);
            });
            scanned.map_err(|message| IngestError::Mcap {
                path: p.clone(),
                message,
            })?;
            out?;
            progress(buf.len() as u64);
        }
        LogFormat::Blf => {
            let file = std::fs::File::open(job.log).map_err(io)?;
            let read = std::cell::Cell::new(0u64);
            let mut reader = std::io::BufReader::with_capacity(
                1 << 16,
                CountingReader {
                    inner: HashingReader::new(file),
                    read: &read,
                },
            );
            let mut n = 0u64;
            let mut buses = BusNames::default();
            let header = crate::blf::for_each_record(&mut reader, &mut buses, |rec, buses| {
                n += 1;
                if n % 65536 == 0 {
                    progress(read.get());
                }
                c.sync_buses(buses);
                c.record(rec)
            });
            let header = match header {
                Ok(h) => h,
                Err(crate::blf::BlfError::Sink(e)) => return Err(e.into()),
                Err(crate::blf::BlfError::Io(e)) => return Err(io(e)),
                Err(e) => {
                    return Err(IngestError::Binary {
                        path: p.clone(),
                        format: "BLF",
                        message: e.to_string(),
                    })
                }
            };
            progress(read.get());
            let mut hashed = reader.into_inner().inner;
            std::io::copy(&mut hashed, &mut std::io::sink()).map_err(io)?;
            inputs.insert(0, hashed.finish(job.log).with_role(InputRole::Log));
            asc_start = header.start_unix_ns;
        }
        LogFormat::Mf4 => {
            let file = std::fs::File::open(job.log).map_err(io)?;
            // SAFETY: as for MCAP above: read-only, dropped before returning.
            let buf = unsafe { memmap2::Mmap::map(&file) }.map_err(io)?;
            let mut hashed = HashingReader::new(&buf[..]);
            std::io::copy(&mut hashed, &mut std::io::sink()).map_err(io)?;
            inputs.insert(0, hashed.finish(job.log).with_role(InputRole::Log));
            let mut buses = BusNames::default();
            let header = match crate::mf4::for_each_record(&buf, &mut buses, |rec, buses| {
                c.sync_buses(buses);
                c.record(rec)
            }) {
                Ok(h) => h,
                Err(crate::mf4::Mf4Error::Sink(e)) => return Err(e.into()),
                Err(e) => {
                    return Err(IngestError::Binary {
                        path: p.clone(),
                        format: "MF4",
                        message: e.to_string(),
                    })
                }
            };
            progress(buf.len() as u64);
            asc_start = header.start_unix_ns;
        }
        LogFormat::Candump | LogFormat::Asc => {
            let file = std::fs::File::open(job.log).map_err(io)?;
            let mut lineno = 0u64;
            let mut asc = AscParser::default();
            let mut reader = HashingReader::new(file);
            let bytes = crate::text::for_each_line(
                &mut reader,
                |line, bytes| {
                    lineno += 1;
                    if lineno % 65536 == 0 {
                        progress(bytes);
                    }
                    let text = crate::text::trim_end(line);
                    if text.iter().all(|b| b.is_ascii_whitespace()) {
                        return Ok(());
                    }
                    let rec = match format {
                        LogFormat::Candump => {
                            match candump::parse_line(text, lineno, &mut c.buses) {
                                Ok(f) => Record::Frame(f),
                                Err(r) => Record::Reject(utf8_reason(r, text)),
                            }
                        }
                        _ => match asc.parse_line(text, lineno, &mut c.buses) {
                            Record::Reject(r) => Record::Reject(utf8_reason(r, text)),
                            other => other,
                        },
                    };
                    c.record(rec).map_err(IngestError::from)
                },
                io,
            )?;
            progress(bytes);
            inputs.insert(0, reader.finish(job.log).with_role(InputRole::Log));
            asc_start = asc.start_ns();
        }
    }
    c.finish(dir, job.log, format, inputs, asc_start, job.unit_view_note)
}

/// Counts the bytes read, for progress on a reader that is not line-based.
struct CountingReader<'a, R> {
    inner: R,
    read: &'a std::cell::Cell<u64>,
}

impl<R: Read> Read for CountingReader<'_, R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        self.read.set(self.read.get() + n as u64);
        Ok(n)
    }
}

/// A line that fails to parse and is not UTF-8 is reported as such: the clearer reason.
fn utf8_reason(mut r: Reject, text: &[u8]) -> Reject {
    if std::str::from_utf8(text).is_err() {
        r.kind = RejectKind::NotUtf8;
        r.detail = "line is not UTF-8 text".into();
    }
    r
}

#[cfg(test)]
mod tests {
    use super::{frames_skipped, seconds_since};

    #[test]
    fn rolling_counter_gaps_wrap_at_the_modulus() {
        assert_eq!(frames_skipped(3, 4, 16), 0);
        assert_eq!(frames_skipped(15, 0, 16), 0);
        assert_eq!(frames_skipped(14, 1, 16), 2);
        // the same count again: a whole turn lost (or a repeat; a counter cannot tell)
        assert_eq!(frames_skipped(5, 5, 16), 15);
        let m = 1u64 << 63;
        assert_eq!(frames_skipped(m - 1, 0, m), 0);
        assert_eq!(frames_skipped(0, m - 1, m), m - 2);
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

//! Ingest's pipeline: a CAN log, read by the reader of its format, into a measured run
//! directory. Every line or record is a frame or a reject, every frame decodes or is counted
//! undecoded (the tables and counts are [`MeasuredRun`]'s).

use crate::asc::AscParser;
use crate::candump;
use crate::compress::{Compression, LogStream};
use crate::dbc::Database;
use crate::format::{detect, detect_compression, LogFormat};
use crate::frame::BusNames;
use crate::mcap_ros2::McapItem;
use crate::measured_run::{IngestSummary, LogFacts, MeasuredRun};
use crate::record::{Record, Reject, RejectKind};
use crate::trc::TrcParser;
use crate::unit_map::UnitMap;
use guidance_run::{HashingReader, InputFile, InputRole, RunDirError, RunDirWriter};
use std::io::Read;
use std::path::Path;

#[derive(Debug, thiserror::Error)]
pub enum IngestError {
    #[error("{path}: cannot read: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}: empty file: expected a candump, ASC, TRC, MCAP, BLF or MF4 log")]
    Empty { path: String },
    #[error("{path}: unknown log format: {why}; expected candump (`(seconds) can0 123#DATA`), Vector ASC, PEAK TRC, MCAP, Vector BLF or ASAM MF4, plain or gzip/zstd/xz/bzip2-compressed (pass --format to force one)")]
    UnknownFormat { path: String, why: String },
    #[error("{path}: not a readable {compression} stream: {message}")]
    Compressed {
        path: String,
        compression: &'static str,
        message: String,
    },
    #[error("{path}: a {format} log decompresses to more than {limit_gib} GiB, more than ingest holds in memory for it ({format} is read with random access); decompress it to a file first")]
    TooLargeInMemory {
        path: String,
        format: &'static str,
        limit_gib: u64,
    },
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
    let (format, compression) = match job.format {
        Some(f) => (f, detect_compression(job.log)?),
        None => {
            let d = detect(job.log)?;
            (d.format, d.compression)
        }
    };
    // The log's own entry comes from the pass that reads it.
    let mut inputs = vec![job.dbc_input.clone().with_role(InputRole::Dbc)];
    if let Some((_, map_input)) = job.map {
        inputs.push(map_input.clone().with_role(InputRole::Map));
    }
    let dir = RunDirWriter::create(job.out)?;
    let mut c = MeasuredRun::create(job.db, job.map.map(|m| m.0), &dir)?;
    let mut asc_start = None;
    match format {
        LogFormat::Mcap => {
            let (buf, entry) = whole_log(job.log, compression, "MCAP")?;
            let file_bytes = entry.bytes;
            inputs.insert(0, entry.with_role(InputRole::Log));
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
            progress(file_bytes);
        }
        LogFormat::Blf => {
            let file = std::fs::File::open(job.log).map_err(io)?;
            let read = std::cell::Cell::new(0u64);
            let mut hashed = HashingReader::on_thread(file);
            // BLF is read as a stream, so a compressed one is decompressed as it is read.
            let stream = LogStream::new(
                CountingReader {
                    inner: &mut hashed,
                    read: &read,
                },
                compression,
            )
            .map_err(io)?;
            let mut reader = std::io::BufReader::with_capacity(1 << 16, stream);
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
            let damage = reader.into_inner().damage().map(str::to_string);
            if let Some(why) = damage {
                c.record(Record::Reject(Reject::new(
                    n + 1,
                    RejectKind::BadRecord,
                    why,
                    b"",
                )))?;
            }
            std::io::copy(&mut hashed, &mut std::io::sink()).map_err(io)?;
            inputs.insert(0, hashed.finish(job.log).with_role(InputRole::Log));
            asc_start = header.start_unix_ns;
        }
        LogFormat::Mf4 => {
            let (buf, entry) = whole_log(job.log, compression, "MF4")?;
            let file_bytes = entry.bytes;
            inputs.insert(0, entry.with_role(InputRole::Log));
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
            progress(file_bytes);
            asc_start = header.start_unix_ns;
        }
        LogFormat::Candump | LogFormat::Asc | LogFormat::Trc => {
            let file = std::fs::File::open(job.log).map_err(io)?;
            let mut lineno = 0u64;
            let mut asc = AscParser::default();
            let mut trc = TrcParser::default();
            let read = std::cell::Cell::new(0u64);
            let mut reader = HashingReader::on_thread(file);
            let mut stream = LogStream::new(
                CountingReader {
                    inner: &mut reader,
                    read: &read,
                },
                compression,
            )
            .map_err(io)?;
            crate::text::for_each_line(
                &mut stream,
                |line, _| {
                    lineno += 1;
                    if lineno % 65536 == 0 {
                        progress(read.get());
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
                        LogFormat::Trc => match trc.parse_line(text, lineno, &mut c.buses) {
                            Record::Reject(r) => Record::Reject(utf8_reason(r, text)),
                            other => other,
                        },
                        _ => match asc.parse_line(text, lineno, &mut c.buses) {
                            Record::Reject(r) => Record::Reject(utf8_reason(r, text)),
                            other => other,
                        },
                    };
                    c.record(rec).map_err(IngestError::from)
                },
                io,
            )?;
            if let Some(why) = stream.damage() {
                let r = Reject::new(lineno + 1, RejectKind::BadRecord, why, b"");
                c.record(Record::Reject(r))?;
            }
            drop(stream);
            // A decoder may stop before the file's end (damage, trailing bytes): the hash
            // covers the whole file all the same.
            std::io::copy(&mut reader, &mut std::io::sink()).map_err(io)?;
            progress(read.get());
            inputs.insert(0, reader.finish(job.log).with_role(InputRole::Log));
            asc_start = match format {
                LogFormat::Trc => trc.start_ns(),
                _ => asc.start_ns(),
            };
        }
    }
    let facts = LogFacts {
        log: job.log,
        format,
        inputs,
        header_start_ns: asc_start,
        unit_view_note: job.unit_view_note,
    };
    Ok(c.finish(dir, facts)?)
}

/// Largest decompressed MCAP or MF4 log held in memory.
const MAX_IN_MEMORY: u64 = 4 << 30;

/// The bytes of a log read with random access (MCAP, MF4) and its manifest entry. A plain
/// file is mapped; a compressed one cannot be mapped nor read backwards as a stream, so it is
/// decompressed into memory (at most [`MAX_IN_MEMORY`]), never to disk.
fn whole_log(
    path: &Path,
    compression: Option<Compression>,
    format: &'static str,
) -> Result<(LogBytes, InputFile), IngestError> {
    let p = path.display().to_string();
    let io = |source| IngestError::Io {
        path: p.clone(),
        source,
    };
    let file = std::fs::File::open(path).map_err(io)?;
    let Some(c) = compression else {
        // SAFETY: the map is read-only and dropped before ingest returns; a log truncated
        // underneath us shows up as a reader error, not undefined data we keep.
        let buf = unsafe { memmap2::Mmap::map(&file) }.map_err(io)?;
        let mut hashed = HashingReader::new(&buf[..]);
        std::io::copy(&mut hashed, &mut std::io::sink()).map_err(io)?;
        let entry = hashed.finish(path);
        return Ok((LogBytes::Mapped(buf), entry));
    };
    let mut hashed = HashingReader::on_thread(file);
    let mut stream = LogStream::new(&mut hashed, Some(c)).map_err(io)?;
    let mut buf = Vec::new();
    (&mut stream)
        .take(MAX_IN_MEMORY + 1)
        .read_to_end(&mut buf)
        .map_err(io)?;
    if let Some(why) = stream.damage() {
        return Err(IngestError::Compressed {
            path: p,
            compression: c.name(),
            message: why.to_string(),
        });
    }
    if buf.len() as u64 > MAX_IN_MEMORY {
        return Err(IngestError::TooLargeInMemory {
            path: p,
            format,
            limit_gib: MAX_IN_MEMORY >> 30,
        });
    }
    drop(stream);
    std::io::copy(&mut hashed, &mut std::io::sink()).map_err(io)?;
    Ok((LogBytes::Owned(buf), hashed.finish(path)))
}

enum LogBytes {
    Mapped(memmap2::Mmap),
    Owned(Vec<u8>),
}

impl std::ops::Deref for LogBytes {
    type Target = [u8];
    fn deref(&self) -> &[u8] {
        match self {
            LogBytes::Mapped(m) => m,
            LogBytes::Owned(v) => v,
        }
    }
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

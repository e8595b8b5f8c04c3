//! Ingest's pipeline: a CAN log into a measured run directory. Detection picks the log's
//! [`FrameSource`](crate::source::FrameSource); the pipeline gives it the file's bytes, through
//! the hash of the manifest and decompressed when compressed, and streams its records into
//! [`MeasuredRun`]. Every line or record is a frame, a reject or a meta line, every frame
//! decodes or is counted undecoded (the tables and counts are [`MeasuredRun`]'s).

use crate::compress::{Compression, LogStream};
use crate::dbc::Database;
use crate::format::{compression_from, detect, detect_compression, detect_from, LogFormat};
use crate::frame::BusNames;
use crate::mapped_log::MappedLines;
use crate::measured_run::{IngestSummary, LogFacts, MeasuredRun};
use crate::piped_log::PipedLog;
use crate::record::{Record, Reject, RejectKind};
use crate::source::{FrameSource, Input, Sink, SourceEnd};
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
    #[error("{path}: a {format} log {held} more than {limit_gib} GiB, more than ingest holds in memory for it ({format} is read with random access); {remedy}")]
    TooLargeInMemory {
        path: String,
        format: &'static str,
        /// "decompresses to", or "read from a pipe or a device is"
        held: &'static str,
        limit_gib: u64,
        /// what to do instead: decompress it, or save it, to a file first
        remedy: &'static str,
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
    // A pipe or a device is opened once: what detection reads of it is kept for the read.
    let piped = PipedLog::open(job.log).map_err(|source| IngestError::Io {
        path: p.clone(),
        source,
    })?;
    let (format, compression) = match (job.format, &piped) {
        (Some(f), None) => (f, detect_compression(job.log)?),
        (Some(f), Some(log)) => (f, compression_from(|| Ok(log.read_from_start()), &p)?),
        (None, None) => {
            let d = detect(job.log)?;
            (d.format, d.compression)
        }
        (None, Some(log)) => {
            let d = detect_from(|| Ok(log.read_from_start()), &p)?;
            (d.format, d.compression)
        }
    };
    // The log's own entry comes from the pass that reads it.
    let mut inputs = vec![job.dbc_input.clone().with_role(InputRole::Dbc)];
    if let Some((_, map_input)) = job.map {
        inputs.push(map_input.clone().with_role(InputRole::Map));
    }
    let dir = RunDirWriter::create(job.out)?;
    // The frames are decoded on a thread of their own while the next are read.
    std::thread::scope(|scope| {
        let c = MeasuredRun::create_threaded(scope, job.db, job.map.map(|m| m.0), &dir)?;
        read_log(job, format, compression, piped, inputs, dir, c, progress)
    })
}

/// The log's records into the run `c`, then the run finished into `dir`. A piped log is read
/// from its first byte: the bytes detection read and kept, then the rest.
#[allow(clippy::too_many_arguments)]
fn read_log(
    job: &IngestJob,
    format: LogFormat,
    compression: Option<Compression>,
    piped: Option<PipedLog>,
    mut inputs: Vec<InputFile>,
    // `dir` before `c`: parameters drop in reverse order, so on an error the run's tables
    // close before the failed directory is removed.
    dir: RunDirWriter,
    mut c: MeasuredRun,
    progress: &dyn Fn(u64),
) -> Result<IngestSummary, IngestError> {
    let p = job.log.display().to_string();
    let io = |source| IngestError::Io {
        path: p.clone(),
        source,
    };
    let mut source = crate::source::for_format(format, &p);
    let mut sink = |rec: &Record, buses: &BusNames| -> Result<(), IngestError> {
        c.sync_buses(buses);
        Ok(c.record(rec)?)
    };
    let (end, entry) = if source.needs_whole_log() {
        let name = match format {
            LogFormat::Mcap => "MCAP",
            LogFormat::Mf4 => "MF4",
            other => other.name(),
        };
        let (buf, entry) = whole_log(job.log, compression, piped, name)?;
        let (end, entry) = read_whole(job.log, &buf, entry, &mut *source, &mut sink)?;
        progress(entry.bytes);
        (end, entry)
    } else if let Some((file, len)) = match &piped {
        None => mappable(job.log, compression, &*source).map_err(io)?,
        Some(_) => None,
    } {
        let read = std::cell::Cell::new(0u64);
        let mut lines = MappedLines::new(&file, job.log, len, &read);
        let end = source.for_each_record(
            Input::Lines(&mut lines),
            &|| progress(read.get()),
            &mut sink,
        )?;
        progress(read.get());
        (end, lines.finish()?)
    } else {
        let read = std::cell::Cell::new(0u64);
        let mut hashed = HashingReader::on_thread(open_stream(job.log, piped).map_err(io)?);
        // The decompression, where there is one, sits beneath the reader.
        let mut stream = LogStream::new(
            CountingReader {
                inner: &mut hashed,
                read: &read,
            },
            compression,
        )
        .map_err(io)?;
        let end = source.for_each_record(
            Input::Stream(&mut stream),
            &|| progress(read.get()),
            &mut sink,
        )?;
        if let Some(why) = stream.damage() {
            let r = Reject::new(end.last_ordinal + 1, RejectKind::BadRecord, why, b"");
            c.record(&Record::Reject(r))?;
        }
        drop(stream);
        progress(read.get());
        // A decoder or reader may stop before the file's end (damage, trailing bytes): the
        // hash covers the whole file all the same.
        std::io::copy(&mut hashed, &mut std::io::sink()).map_err(io)?;
        (end, hashed.finish(job.log))
    };
    inputs.insert(0, entry.with_role(InputRole::Log));
    let asc_start = end.header_start_ns;
    let facts = LogFacts {
        log: job.log,
        format,
        compression,
        inputs,
        header_start_ns: asc_start,
        unit_view_note: job.unit_view_note,
        live: None,
    };
    Ok(c.finish(dir, facts)?)
}

/// The log opened, with its length, to be read through its mapping ([`MappedLines`]), where
/// it can be: a plain (uncompressed) regular file of a length it says, read by a source of
/// lines, on a file system that maps it. Anything else (a pipe, a device, a file of no stated
/// length as in /proc, a compressed log, a binary format) is streamed.
fn mappable(
    log: &Path,
    compression: Option<Compression>,
    source: &dyn FrameSource,
) -> std::io::Result<Option<(std::fs::File, u64)>> {
    if compression.is_some() || !source.reads_lines() {
        return Ok(None);
    }
    let meta = std::fs::metadata(log)?;
    if !meta.is_file() || meta.len() == 0 {
        return Ok(None);
    }
    let file = std::fs::File::open(log)?;
    // SAFETY: a read-only map of the first page, dropped here: a probe of whether the file
    // system maps the file at all.
    let probe = unsafe { memmap2::MmapOptions::new().len(1).map(&file) };
    Ok(probe.is_ok().then_some((file, meta.len())))
}

/// The log's records from `bytes` held whole, hashed meanwhile on a thread of its own
/// unless `entry` is already known (a decompressed log, hashed as it was read).
fn read_whole(
    log: &Path,
    bytes: &[u8],
    entry: Option<InputFile>,
    source: &mut dyn FrameSource,
    sink: &mut Sink,
) -> Result<(SourceEnd, InputFile), IngestError> {
    std::thread::scope(|scope| {
        let worker = if entry.is_none() {
            std::thread::Builder::new()
                .name("sha256".into())
                .spawn_scoped(scope, || InputFile::of_file_bytes(log, bytes))
                .ok()
        } else {
            None
        };
        let end = source.for_each_record(Input::Whole(bytes), &|| {}, sink);
        let entry = match (entry, worker) {
            (Some(e), _) => e,
            (None, Some(w)) => w.join().expect("the sha256 thread only hashes"),
            // no thread to spare: hashed here
            (None, None) => InputFile::of_file_bytes(log, bytes),
        };
        Ok((end?, entry))
    })
}

/// Largest decompressed MCAP or MF4 log held in memory.
const MAX_IN_MEMORY: u64 = 4 << 30;

/// The log as one stream from its first byte: the file opened, or a piped log's kept head
/// and then the rest of it.
fn open_stream(path: &Path, piped: Option<PipedLog>) -> std::io::Result<Box<dyn Read>> {
    Ok(match piped {
        Some(log) => Box::new(log.into_stream()),
        None => Box::new(std::fs::File::open(path)?),
    })
}

/// The bytes of a log read with random access (MCAP, MF4) and, where it is compressed or
/// piped, its manifest entry, hashed as it was read (a plain file's is hashed by
/// [`read_whole`] while it is parsed). A plain file is mapped; a compressed or piped one
/// cannot be mapped nor read backwards as a stream, so it is read into memory (at most
/// [`MAX_IN_MEMORY`]), never to disk.
fn whole_log(
    path: &Path,
    compression: Option<Compression>,
    piped: Option<PipedLog>,
    format: &'static str,
) -> Result<(LogBytes, Option<InputFile>), IngestError> {
    let p = path.display().to_string();
    let io = |source| IngestError::Io {
        path: p.clone(),
        source,
    };
    if compression.is_none() && piped.is_none() {
        let file = std::fs::File::open(path).map_err(io)?;
        // SAFETY: the map is read-only and dropped before ingest returns. A log changed
        // underneath us while it is read is not one ingest promises to read right; truncated,
        // it may end the process (SIGBUS), as it would any program reading a mapped file.
        let buf = unsafe { memmap2::Mmap::map(&file) }.map_err(io)?;
        return Ok((LogBytes::Mapped(buf), None));
    }
    let mut hashed = HashingReader::on_thread(open_stream(path, piped).map_err(io)?);
    let mut stream = LogStream::new(&mut hashed, compression).map_err(io)?;
    let mut buf = Vec::new();
    (&mut stream)
        .take(MAX_IN_MEMORY + 1)
        .read_to_end(&mut buf)
        .map_err(io)?;
    if let (Some(why), Some(c)) = (stream.damage(), compression) {
        return Err(IngestError::Compressed {
            path: p,
            compression: c.name(),
            message: why.to_string(),
        });
    }
    if buf.len() as u64 > MAX_IN_MEMORY {
        let (held, remedy) = match compression {
            Some(_) => ("decompresses to", "decompress it to a file first"),
            None => ("read from a pipe or a device is", "save it to a file first"),
        };
        return Err(IngestError::TooLargeInMemory {
            path: p,
            format,
            held,
            limit_gib: MAX_IN_MEMORY >> 30,
            remedy,
        });
    }
    drop(stream);
    std::io::copy(&mut hashed, &mut std::io::sink()).map_err(io)?;
    Ok((LogBytes::Owned(buf), Some(hashed.finish(path))))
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

/// Counts the file's bytes read (before any decompression), for progress.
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

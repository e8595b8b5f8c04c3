//! One interface for every log format: a [`FrameSource`] hands the log's records, in order, to
//! a sink, with the bus names they index. The pipeline (`ingest_run`) gives it the log's bytes,
//! hashed and counted beneath it alike for every format and decompressed when compressed: a
//! stream for BLF and compressed or unmappable text logs, runs of whole lines of its mapping
//! for a plain text log, the whole log for MCAP and MF4 (read with random access).

use crate::candump;
use crate::format::LogFormat;
use crate::frame::{BusNames, CanFrame};
use crate::ingest_run::IngestError;
use crate::lines::LineReader;
use crate::mcap_ros2::McapItem;
use crate::record::{Record, Reject, RejectKind};
use std::io::Read;

/// The log's bytes as a source reads them.
pub enum Input<'a> {
    /// A stream (text logs, BLF).
    Stream(&'a mut dyn Read),
    /// The whole log at once (MCAP, MF4; a text log in tests and tools).
    Whole(&'a [u8]),
    /// Runs of whole lines (a plain text log, mapped: [`crate::mapped_log`]); for the sources
    /// that [`read lines`](FrameSource::reads_lines).
    Lines(&'a mut dyn crate::mapped_log::LineBlocks),
}

/// Where a source's records go.
pub type Sink<'s> = dyn FnMut(&Record, &BusNames) -> Result<(), IngestError> + 's;

/// What a source learned besides its records.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SourceEnd {
    /// The absolute start its header gives (ASC `date`, TRC `$STARTTIME`, BLF and MF4 headers).
    pub header_start_ns: Option<i64>,
    /// The last line number or record ordinal it used.
    pub last_ordinal: u64,
}

pub trait FrameSource {
    /// Whether the source reads the whole log at once ([`Input::Whole`]) rather than a stream.
    fn needs_whole_log(&self) -> bool {
        false
    }

    /// Whether the source takes runs of whole lines ([`Input::Lines`]) as well as a stream.
    fn reads_lines(&self) -> bool {
        false
    }

    /// Every record of `input` to `sink`, in order; `tick` is called now and then, for progress.
    fn for_each_record(
        &mut self,
        input: Input,
        tick: &dyn Fn(),
        sink: &mut Sink,
    ) -> Result<SourceEnd, IngestError>;
}

/// The source that reads `format`; `path` names the log in errors.
pub fn for_format(format: LogFormat, path: &str) -> Box<dyn FrameSource> {
    let path = path.to_string();
    match format {
        LogFormat::Candump | LogFormat::Asc | LogFormat::Trc => Box::new(TextLines {
            path,
            lines: LineReader::new(format).expect("a text format"),
        }),
        LogFormat::Blf => Box::new(Blf { path }),
        LogFormat::Mcap => Box::new(Mcap { path }),
        LogFormat::Mf4 => Box::new(Mf4 { path }),
    }
}

fn stream<'i>(input: Input<'i>, path: &str) -> Result<&'i mut dyn Read, IngestError> {
    match input {
        Input::Stream(r) => Ok(r),
        Input::Whole(_) => Err(IngestError::Io {
            path: path.to_string(),
            source: std::io::Error::other("a stream reader was handed the whole log"),
        }),
        Input::Lines(_) => Err(IngestError::Io {
            path: path.to_string(),
            source: std::io::Error::other("a stream reader was handed runs of lines"),
        }),
    }
}

fn whole<'i>(input: Input<'i>, path: &str) -> Result<&'i [u8], IngestError> {
    match input {
        Input::Whole(b) => Ok(b),
        Input::Stream(_) => Err(IngestError::Io {
            path: path.to_string(),
            source: std::io::Error::other("a random-access reader was handed a stream"),
        }),
        Input::Lines(_) => Err(IngestError::Io {
            path: path.to_string(),
            source: std::io::Error::other("a random-access reader was handed runs of lines"),
        }),
    }
}

/// Line-based logs: every non-blank line a record, read as [`LineReader`] reads a line.
struct TextLines {
    path: String,
    lines: LineReader,
}

impl FrameSource for TextLines {
    fn reads_lines(&self) -> bool {
        true
    }

    fn for_each_record(
        &mut self,
        input: Input,
        tick: &dyn Fn(),
        sink: &mut Sink,
    ) -> Result<SourceEnd, IngestError> {
        let path = &self.path;
        let io = |source| IngestError::Io {
            path: path.clone(),
            source,
        };
        let mut buses = BusNames::default();
        let lineno = std::cell::Cell::new(0u64);
        let lines = &mut self.lines;
        let candump = lines.format() == LogFormat::Candump;
        let count_line = || {
            let n = lineno.get() + 1;
            lineno.set(n);
            if n % 65536 == 0 {
                tick();
            }
            n
        };
        // A line's text, read as its format reads it.
        let mut text_line = |text: &[u8], buses: &mut BusNames, sink: &mut Sink| {
            let n = count_line();
            match lines.record(text, n, buses) {
                Some(rec) => sink(&rec, buses),
                None => Ok(()),
            }
        };
        // The one-pass reader's frames are read into this record in place.
        let mut read = Record::Frame(CanFrame::new(0, 0));
        // A run of whole lines.
        let mut block = |bytes: &[u8], _before: u64| -> Result<(), IngestError> {
            if !candump {
                crate::text::for_each_line_in(bytes, |l, _| text_line(l, &mut buses, sink))?;
                return Ok(());
            }
            let mut at = 0;
            while at < bytes.len() {
                let Record::Frame(frame) = &mut read else {
                    unreachable!("the reused record is a frame")
                };
                let n = lineno.get() + 1;
                if let Some(next) = candump::parse_common_into(bytes, at, n, &mut buses, frame) {
                    // straight to the sink: through the text path's closure it was a call
                    // of its own for every frame
                    count_line();
                    sink(&read, &mut buses)?;
                    at = next;
                    continue;
                }
                let end = memchr::memchr(b'\n', &bytes[at..]).map_or(bytes.len(), |p| at + p + 1);
                text_line(&bytes[at..end], &mut buses, sink)?;
                at = end;
            }
            Ok(())
        };
        match input {
            Input::Stream(r) => {
                crate::text::for_each_block(r, &mut block, io)?;
            }
            Input::Whole(bytes) => block(bytes, 0)?,
            Input::Lines(runs) => runs.for_each(&mut |bytes| block(bytes, 0))?,
        };
        Ok(SourceEnd {
            header_start_ns: self.lines.header_start_ns(),
            last_ordinal: lineno.get(),
        })
    }
}

/// A line that fails to parse and is not UTF-8 is reported as such: the clearer reason.
pub(crate) fn utf8_reason(mut r: Reject, text: &[u8]) -> Reject {
    if std::str::from_utf8(text).is_err() {
        r.kind = RejectKind::NotUtf8;
        r.detail = "line is not UTF-8 text".into();
    }
    r
}

/// Vector BLF, read as a stream of objects.
struct Blf {
    path: String,
}

impl FrameSource for Blf {
    fn for_each_record(
        &mut self,
        input: Input,
        tick: &dyn Fn(),
        sink: &mut Sink,
    ) -> Result<SourceEnd, IngestError> {
        let r = stream(input, &self.path)?;
        let reader = std::io::BufReader::with_capacity(1 << 16, r);
        let mut n = 0u64;
        let mut buses = BusNames::default();
        let header = crate::blf::for_each_record(reader, &mut buses, |rec, buses| {
            n += 1;
            if n % 65536 == 0 {
                tick();
            }
            sink(rec, buses)
        });
        let header = match header {
            Ok(h) => h,
            Err(crate::blf::BlfError::Sink(e)) => return Err(e),
            Err(crate::blf::BlfError::Io(source)) => {
                return Err(IngestError::Io {
                    path: self.path.clone(),
                    source,
                })
            }
            Err(e) => {
                return Err(IngestError::Binary {
                    path: self.path.clone(),
                    format: "BLF",
                    message: e.to_string(),
                })
            }
        };
        Ok(SourceEnd {
            header_start_ns: header.start_unix_ns,
            last_ordinal: n,
        })
    }
}

/// MCAP with ROS 2 `can_msgs/msg/Frame` messages.
struct Mcap {
    path: String,
}

impl FrameSource for Mcap {
    fn needs_whole_log(&self) -> bool {
        true
    }

    fn for_each_record(
        &mut self,
        input: Input,
        _tick: &dyn Fn(),
        sink: &mut Sink,
    ) -> Result<SourceEnd, IngestError> {
        let buf = whole(input, &self.path)?;
        let mut buses = BusNames::default();
        let mut out: Result<(), IngestError> = Ok(());
        let mut n = 0u64;
        let scanned = crate::mcap_ros2::for_each_message_guarded(buf, |item| {
            if out.is_err() {
                return;
            }
            n += 1;
            let rec = match item {
                McapItem::Frame {
                    cdr,
                    log_time_ns,
                    ordinal,
                } => match crate::mcap_ros2::decode_frame(cdr, log_time_ns, ordinal, &mut buses) {
                    Ok(f) => Record::Frame(f),
                    Err(r) => Record::Reject(r),
                },
                McapItem::Other => Record::Meta,
                McapItem::Broken { ordinal, message } => {
                    Record::Reject(Reject::new(ordinal, RejectKind::BadRecord, message, b""))
                }
            };
            out = sink(&rec, &buses);
        });
        scanned.map_err(|message| IngestError::Mcap {
            path: self.path.clone(),
            message,
        })?;
        out?;
        Ok(SourceEnd {
            header_start_ns: None,
            last_ordinal: n,
        })
    }
}

/// ASAM MDF 4 bus logging.
struct Mf4 {
    path: String,
}

impl FrameSource for Mf4 {
    fn needs_whole_log(&self) -> bool {
        true
    }

    fn for_each_record(
        &mut self,
        input: Input,
        _tick: &dyn Fn(),
        sink: &mut Sink,
    ) -> Result<SourceEnd, IngestError> {
        let buf = whole(input, &self.path)?;
        let mut buses = BusNames::default();
        let mut n = 0u64;
        let header = match crate::mf4::for_each_record(buf, &mut buses, |rec, buses| {
            n += 1;
            sink(rec, buses)
        }) {
            Ok(h) => h,
            Err(crate::mf4::Mf4Error::Sink(e)) => return Err(e),
            Err(e) => {
                return Err(IngestError::Binary {
                    path: self.path.clone(),
                    format: "MF4",
                    message: e.to_string(),
                })
            }
        };
        Ok(SourceEnd {
            header_start_ns: header.start_unix_ns,
            last_ordinal: n,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Gives `chunk` bytes a read.
    struct Trickle<'a> {
        data: &'a [u8],
        chunk: usize,
    }

    impl Read for Trickle<'_> {
        fn read(&mut self, out: &mut [u8]) -> std::io::Result<usize> {
            let n = self.chunk.min(out.len()).min(self.data.len());
            out[..n].copy_from_slice(&self.data[..n]);
            self.data = &self.data[n..];
            Ok(n)
        }
    }

    /// Every record of `log` with its bus names and the source's end: through the candump
    /// source, read whole or as a stream of `chunk`-byte reads (`Some`), or (`None`) a line
    /// at a time by [`LineReader`], the reference.
    fn records(log: &[u8], chunk: Option<Option<usize>>) -> (Vec<String>, Vec<String>, u64) {
        let mut got = Vec::new();
        let mut names = Vec::new();
        let Some(chunk) = chunk else {
            let mut reader = LineReader::new(LogFormat::Candump).unwrap();
            let mut buses = BusNames::default();
            let mut n = 0;
            crate::text::for_each_line_in(log, |l, _| {
                n += 1;
                if let Some(r) = reader.record(l, n, &mut buses) {
                    got.push(format!("{r:?}"));
                }
                Ok::<(), ()>(())
            })
            .unwrap();
            return (got, buses.names().to_vec(), n);
        };
        let mut source = for_format(LogFormat::Candump, "x.log");
        let mut sink = |r: &Record, b: &BusNames| {
            got.push(format!("{r:?}"));
            names = b.names().to_vec();
            Ok(())
        };
        let mut stream = Trickle {
            data: log,
            chunk: chunk.unwrap_or(1),
        };
        let input = match chunk {
            None => Input::Whole(log),
            Some(_) => Input::Stream(&mut stream),
        };
        let end = source.for_each_record(input, &|| {}, &mut sink).unwrap();
        (got, names, end.last_ordinal)
    }

    #[test]
    fn a_candump_log_read_in_one_pass_gives_what_its_lines_give() {
        // The candump source's one-pass reader (whole, and as a stream cut at every few
        // bytes) against the log read a line at a time, on lines of every form it takes or
        // leaves (CRLF, trailing blanks, markers, a tab, long
        // timestamps, remote, error and FD frames, rejects, blank lines, no final newline),
        // then on thousands of copies with bytes changed at random (seeded).
        let lines: &[&[u8]] = &[
            b"(1700000000.000866) can0 123#DEADBEEF\n",
            b"(1700000000.000867) vcan12 0D000000#F0F8\r\n",
            b"(1.5) can1 600##30102030405060708090A0B0C\n",
            b"(1.5) can1 600##1\n",
            b"(1.0) can0 281#R\n",
            b"(1.0) can0 20000004#0004000000000000\n",
            b"(1.0) can0 123#1122334455667788_C\n",
            b"(1.0) can0 123#11 R\n",
            b"(1.0) can0 123#11  \n",
            b"(1.0)\tcan0 123#11\n",
            b"(1.0) can0\t123#11\n",
            b"(1.0)  can0 123#11\n",
            b"(1.) can0 123#\n",
            b"(12345678901.0) can0 123#11\n",
            b"(9999999999.9999999999) can0 7FF#0011\n",
            b"(1.0) can0 800#00\n",
            b"(1.0) can0 123#0\r\r\n",
            b"\n",
            b"   \r\n",
            b"garbage \xff\n",
            b"(1.0) ca\rn0 1#11\n",
            b"(1.1234567891) can0 123#11\n",
            b"(9000000000.5) can0 1FFFFFFF#\n",
            b"(1.0) can0 \n",
            b"(1.0) can0 123#1122\r",
        ];
        let base: Vec<u8> = lines.concat();
        let lines = records(&base, None);
        for chunk in [None, Some(1), Some(7), Some(64), Some(1 << 20)] {
            assert_eq!(records(&base, Some(chunk)), lines, "{chunk:?}");
        }
        let stream = lines.0;
        assert!(stream.iter().filter(|r| r.starts_with("Frame")).count() >= 10);
        assert!(stream.iter().filter(|r| r.starts_with("Reject")).count() >= 5);
        let mut x = 0x2545_f491_4f6c_dd1du64;
        let alphabet = b"(). #\r\n\t0123456789aAfFgR_-";
        for _ in 0..3000 {
            let mut log = base.clone();
            for _ in 0..4 {
                x ^= x << 13;
                x ^= x >> 7;
                x ^= x << 17;
                let at = (x >> 8) as usize % log.len();
                log[at] = alphabet[(x >> 40) as usize % alphabet.len()];
            }
            let want = records(&log, None);
            for chunk in [None, Some(13)] {
                let got = records(&log, Some(chunk));
                assert_eq!(got, want, "{chunk:?}: {}", String::from_utf8_lossy(&log));
            }
        }
    }
}

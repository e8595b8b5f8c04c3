//! One interface for every log format: a [`FrameSource`] hands the log's records, in order, to
//! a sink, with the bus names they index. The pipeline (`ingest_run`) gives it the log's bytes,
//! hashed and counted beneath it alike for every format and decompressed when compressed: a
//! stream for the text logs and BLF, the whole log for MCAP and MF4 (read with random access).

use crate::asc::AscParser;
use crate::candump;
use crate::format::LogFormat;
use crate::frame::BusNames;
use crate::ingest_run::IngestError;
use crate::mcap_ros2::McapItem;
use crate::record::{Record, Reject, RejectKind};
use crate::trc::TrcParser;
use std::io::Read;

/// The log's bytes as a source reads them.
pub enum Input<'a> {
    /// A stream (text logs, BLF).
    Stream(&'a mut dyn Read),
    /// The whole log at once (MCAP, MF4).
    Whole(&'a [u8]),
}

/// Where a source's records go.
pub type Sink<'s> = dyn FnMut(Record, &BusNames) -> Result<(), IngestError> + 's;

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
        LogFormat::Candump => Box::new(TextLines {
            path,
            kind: TextKind::Candump,
        }),
        LogFormat::Asc => Box::new(TextLines {
            path,
            kind: TextKind::Asc(AscParser::default()),
        }),
        LogFormat::Trc => Box::new(TextLines {
            path,
            kind: TextKind::Trc(TrcParser::default()),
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
    }
}

fn whole<'i>(input: Input<'i>, path: &str) -> Result<&'i [u8], IngestError> {
    match input {
        Input::Whole(b) => Ok(b),
        Input::Stream(_) => Err(IngestError::Io {
            path: path.to_string(),
            source: std::io::Error::other("a random-access reader was handed a stream"),
        }),
    }
}

/// Line-based logs: every non-blank line a record.
struct TextLines {
    path: String,
    kind: TextKind,
}

enum TextKind {
    Candump,
    Asc(AscParser),
    Trc(TrcParser),
}

impl FrameSource for TextLines {
    fn for_each_record(
        &mut self,
        input: Input,
        tick: &dyn Fn(),
        sink: &mut Sink,
    ) -> Result<SourceEnd, IngestError> {
        let r = stream(input, &self.path)?;
        let path = &self.path;
        let io = |source| IngestError::Io {
            path: path.clone(),
            source,
        };
        let mut buses = BusNames::default();
        let mut lineno = 0u64;
        let kind = &mut self.kind;
        crate::text::for_each_line(
            r,
            |line, _| {
                lineno += 1;
                if lineno % 65536 == 0 {
                    tick();
                }
                let text = crate::text::trim_end(line);
                if text.iter().all(|b| b.is_ascii_whitespace()) {
                    return Ok(());
                }
                let rec = match kind {
                    TextKind::Candump => match candump::parse_line(text, lineno, &mut buses) {
                        Ok(f) => Record::Frame(f),
                        Err(r) => Record::Reject(r),
                    },
                    TextKind::Asc(asc) => asc.parse_line(text, lineno, &mut buses),
                    TextKind::Trc(trc) => trc.parse_line(text, lineno, &mut buses),
                };
                let rec = match rec {
                    Record::Reject(r) => Record::Reject(utf8_reason(r, text)),
                    other => other,
                };
                sink(rec, &buses)
            },
            io,
        )?;
        let header_start_ns = match &self.kind {
            TextKind::Candump => None,
            TextKind::Asc(asc) => asc.start_ns(),
            TextKind::Trc(trc) => trc.start_ns(),
        };
        Ok(SourceEnd {
            header_start_ns,
            last_ordinal: lineno,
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
            out = sink(rec, &buses);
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

//! Which log format a file is: by its magic bytes, or by its first text line; under gzip,
//! zstd, xz or bzip2 (known by their own magic bytes) the same test on the decompressed head.

use crate::compress::Compression;
use crate::ingest_run::IngestError;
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
    Trc,
}

impl LogFormat {
    pub fn name(self) -> &'static str {
        match self {
            LogFormat::Candump => "candump",
            LogFormat::Asc => "asc",
            LogFormat::Mcap => "mcap",
            LogFormat::Blf => "blf",
            LogFormat::Mf4 => "mf4",
            LogFormat::Trc => "trc",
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
            "trc" => Ok(LogFormat::Trc),
            _ => Err(format!(
                "unknown log format \"{s}\" (expected candump, asc, mcap, blf, mf4 or trc)"
            )),
        }
    }
}

/// A log's format and the compression around it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Detected {
    pub format: LogFormat,
    pub compression: Option<Compression>,
}

/// Guesses the format from the first bytes: MCAP magic, or the first non-blank text line.
pub fn detect_format(path: &Path) -> Result<LogFormat, IngestError> {
    detect(path).map(|d| d.format)
}

/// The compression by its magic bytes, then the format of what it holds. The path is opened
/// afresh for each look: a pipe's first bytes would be gone (ingest reads a piped log
/// through [`detect_from`] instead).
pub fn detect(path: &Path) -> Result<Detected, IngestError> {
    detect_from(|| std::fs::File::open(path), &path.display().to_string())
}

/// As [`detect`], the log read through `from_start`, which gives a reader from its first byte
/// each time it is called (a file opened again, or a piped log's kept head).
pub(crate) fn detect_from<R: Read>(
    mut from_start: impl FnMut() -> std::io::Result<R>,
    p: &str,
) -> Result<Detected, IngestError> {
    let compression = compression_from(&mut from_start, p)?;
    let head = read_log_head(from_start, compression, p)?;
    Ok(Detected {
        format: detect_head(&head, p)?,
        compression,
    })
}

/// The compression of the file at `path`, by its magic bytes.
pub fn detect_compression(path: &Path) -> Result<Option<Compression>, IngestError> {
    compression_from(|| std::fs::File::open(path), &path.display().to_string())
}

/// As [`detect_compression`], the log read through `from_start` (see [`detect_from`]).
pub(crate) fn compression_from<R: Read>(
    mut from_start: impl FnMut() -> std::io::Result<R>,
    p: &str,
) -> Result<Option<Compression>, IngestError> {
    let io = |source| read_error(p, source);
    let mut f = from_start().map_err(io)?;
    let head = crate::compress::read_head(&mut f, 8).map_err(io)?;
    Ok(Compression::sniff(&head))
}

/// A read of the log's head that failed: bad data where a piped log showed no format within
/// what detection keeps of it, else the read itself.
fn read_error(p: &str, source: std::io::Error) -> IngestError {
    match source
        .get_ref()
        .and_then(|e| e.downcast_ref::<crate::piped_log::NoFormatWithin>())
    {
        Some(why) => IngestError::UnknownFormat {
            path: p.to_string(),
            why: why.to_string(),
        },
        None => IngestError::Io {
            path: p.to_string(),
            source,
        },
    }
}

/// The first 8 KiB of the log, decompressed when it is compressed.
fn read_log_head<R: Read>(
    mut from_start: impl FnMut() -> std::io::Result<R>,
    compression: Option<Compression>,
    p: &str,
) -> Result<Vec<u8>, IngestError> {
    let io = |source| read_error(p, source);
    let mut f = from_start().map_err(io)?;
    let Some(c) = compression else {
        return crate::compress::read_head(&mut f, 8192).map_err(io);
    };
    let mut r = crate::compress::LogStream::new(f, Some(c)).map_err(io)?;
    let head = crate::compress::read_head(&mut r, 8192).map_err(io)?;
    if head.is_empty() {
        if let Some(why) = r.damage() {
            return Err(IngestError::Compressed {
                path: p.to_string(),
                compression: c.name(),
                message: why.to_string(),
            });
        }
    }
    Ok(head)
}

pub(crate) fn detect_head(head: &[u8], p: &str) -> Result<LogFormat, IngestError> {
    let p = p.to_string();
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
        // PEAK TRC: `;$FILEVERSION=2.1` (1.1 on), or version 1.0's `;#####…` banner.
        if t.starts_with(b";$FILEVERSION=") || t.starts_with(b";##########") {
            return Ok(LogFormat::Trc);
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
                "the first line `{}` is neither candump, ASC nor TRC",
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

#[cfg(test)]
mod tests {
    use super::*;

    /// A piped log that showed no format within what detection keeps is bad data (exit 65
    /// as any unknown format), not a failed read (74); any other error stays a read's.
    #[test]
    fn a_piped_log_past_the_bound_is_an_unknown_format() {
        let bound = std::io::Error::other(crate::piped_log::NoFormatWithin(64 << 20));
        let e = read_error("/dev/stdin", bound);
        assert!(matches!(e, IngestError::UnknownFormat { .. }), "{e}");
        assert!(
            e.to_string()
                .starts_with("/dev/stdin: unknown log format: its first 64 MiB show no log;"),
            "{e}"
        );
        let other = std::io::Error::other("the disk went away");
        assert!(matches!(read_error("x", other), IngestError::Io { .. }));
    }
}

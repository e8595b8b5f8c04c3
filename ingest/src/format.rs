//! Which log format a file is: by its magic bytes, or by its first text line.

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

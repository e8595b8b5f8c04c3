//! What a reader yields for each non-blank input line or record.

use crate::frame::CanFrame;
use std::fmt;

/// Why an input line or record is not a frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum RejectKind {
    NotUtf8,
    BadTimestamp,
    BadSyntax,
    BadId,
    IdTooWide,
    BadHex,
    OddNibbles,
    BadLength,
    DlcExceedsData,
    Unsupported,
    BadRecord,
}

impl RejectKind {
    pub fn code(self) -> &'static str {
        match self {
            RejectKind::NotUtf8 => "not_utf8",
            RejectKind::BadTimestamp => "bad_timestamp",
            RejectKind::BadSyntax => "bad_syntax",
            RejectKind::BadId => "bad_id",
            RejectKind::IdTooWide => "id_too_wide",
            RejectKind::BadHex => "bad_hex",
            RejectKind::OddNibbles => "odd_nibbles",
            RejectKind::BadLength => "bad_length",
            RejectKind::DlcExceedsData => "dlc_exceeds_data",
            RejectKind::Unsupported => "unsupported",
            RejectKind::BadRecord => "bad_record",
        }
    }
}

/// A rejected line: where, why, and the raw text (lossy UTF-8, control bytes escaped).
#[derive(Clone, Debug, PartialEq)]
pub struct Reject {
    pub line: u64,
    pub kind: RejectKind,
    pub detail: String,
    pub raw: String,
}

impl fmt::Display for Reject {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "line {}: {}: {}",
            self.line,
            self.kind.code(),
            self.detail
        )
    }
}

impl Reject {
    pub fn new(line: u64, kind: RejectKind, detail: impl Into<String>, raw: &[u8]) -> Self {
        Reject {
            line,
            kind,
            detail: detail.into(),
            raw: escape_raw(raw),
        }
    }
}

/// Raw text kept printable and bounded, so a binary line cannot blow up the rejects table.
fn escape_raw(raw: &[u8]) -> String {
    const MAX: usize = 512;
    let mut out = String::new();
    for chunk in raw[..raw.len().min(MAX)].utf8_chunks() {
        for c in chunk.valid().chars() {
            if c.is_control() && c != '\t' {
                out.push_str(&format!("\\x{:02x}", c as u32));
            } else {
                out.push(c);
            }
        }
        for b in chunk.invalid() {
            out.push_str(&format!("\\x{b:02x}"));
        }
    }
    if raw.len() > MAX {
        out.push('…');
    }
    out
}

/// One non-blank input line or record.
#[derive(Clone, Debug, PartialEq)]
pub enum Record {
    Frame(CanFrame),
    Reject(Reject),
    /// A line that is understood but carries no frame (ASC header, comment, trigger block).
    Meta,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn raw_text_escapes_binary_and_bounds_length() {
        let r = Reject::new(3, RejectKind::NotUtf8, "x", b"\x00\x01ab\xff");
        assert_eq!(r.raw, "\\x00\\x01ab\\xff");
        let long = vec![b'a'; 2000];
        assert!(Reject::new(1, RejectKind::BadSyntax, "x", &long).raw.len() < 600);
    }
}

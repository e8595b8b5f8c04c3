//! A text log read one line at a time, for a log followed as it grows (`guidance watch`): the
//! readers of [`crate::source`]'s text logs (candump, ASC, TRC), each line a [`Record`].

use crate::asc::AscParser;
use crate::candump;
use crate::format::LogFormat;
use crate::frame::BusNames;
use crate::ingest_run::IngestError;
use crate::record::Record;
use crate::trc::TrcParser;

pub struct LineReader {
    kind: Kind,
    format: LogFormat,
}

enum Kind {
    Candump,
    Asc(AscParser),
    Trc(TrcParser),
}

impl LineReader {
    /// The reader of a text `format`; `None` for the binary ones (MCAP, BLF, MF4), which are
    /// not read a line at a time.
    pub fn new(format: LogFormat) -> Option<Self> {
        let kind = match format {
            LogFormat::Candump => Kind::Candump,
            LogFormat::Asc => Kind::Asc(AscParser::default()),
            LogFormat::Trc => Kind::Trc(TrcParser::default()),
            LogFormat::Mcap | LogFormat::Blf | LogFormat::Mf4 => return None,
        };
        Some(LineReader { kind, format })
    }

    /// The format of a log from its first bytes, as ingest detects it; `path` names it in the
    /// error.
    pub fn detect(head: &[u8], path: &str) -> Result<LogFormat, IngestError> {
        crate::format::detect_head(head, path)
    }

    pub fn format(&self) -> LogFormat {
        self.format
    }

    /// One line (without its line end) as a record; `None` for a blank line, which ingest
    /// does not count either.
    pub fn record(&mut self, line: &[u8], lineno: u64, buses: &mut BusNames) -> Option<Record> {
        let text = crate::text::trim_end(line);
        if text.iter().all(|b| b.is_ascii_whitespace()) {
            return None;
        }
        let rec = match &mut self.kind {
            Kind::Candump => match candump::parse_line(text, lineno, buses) {
                Ok(f) => Record::Frame(f),
                Err(r) => Record::Reject(r),
            },
            Kind::Asc(asc) => asc.parse_line(text, lineno, buses),
            Kind::Trc(trc) => trc.parse_line(text, lineno, buses),
        };
        Some(match rec {
            Record::Reject(r) => Record::Reject(crate::source::utf8_reason(r, text)),
            other => other,
        })
    }

    /// The absolute start a header gave (ASC `date`, TRC `$STARTTIME`), once read.
    pub fn header_start_ns(&self) -> Option<i64> {
        match &self.kind {
            Kind::Candump => None,
            Kind::Asc(a) => a.start_ns(),
            Kind::Trc(t) => t.start_ns(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A line at a time gives what the whole-log source gives for the same lines.
    #[test]
    fn lines_read_as_the_text_sources_read_them() {
        let log = b"date Tue Nov 14 22:13:20.000 2023\nbase hex  timestamps absolute\n\n   0.010000 1  123             Rx   d 2 01 02\n   0.020000 1  123             Rx   d 9 01\n";
        let mut source = crate::source::for_format(LogFormat::Asc, "x.asc");
        let mut whole = Vec::new();
        source
            .for_each_record(
                crate::source::Input::Stream(&mut &log[..]),
                &|| {},
                &mut |r, _| {
                    whole.push(r.clone());
                    Ok(())
                },
            )
            .unwrap();
        let mut reader = LineReader::new(LogFormat::Asc).unwrap();
        let mut buses = BusNames::default();
        let lines: Vec<Record> = log
            .split(|&b| b == b'\n')
            .enumerate()
            .filter_map(|(i, l)| reader.record(l, i as u64 + 1, &mut buses))
            .collect();
        assert_eq!(format!("{lines:?}"), format!("{whole:?}"));
        assert_eq!(reader.header_start_ns(), Some(1_700_000_000_000_000_000));
        assert!(LineReader::new(LogFormat::Mcap).is_none());
        assert_eq!(
            LineReader::detect(b"(1.5) can0 123#00\n", "x").unwrap(),
            LogFormat::Candump
        );
    }
}

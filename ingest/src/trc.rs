//! PEAK-System TRC trace files (PCAN-View, PCAN-Explorer, PEAK-Converter, python-can), file
//! versions 1.0 to 2.1, after PEAK's "PCAN-Trace File Format" description.
//!
//! Header lines start with `;`: `;$FILEVERSION=2.1`, `;$STARTTIME=44548.6028595139` (days since
//! 1899-12-30, the fraction the time of day, read as UTC), `;$COLUMNS=N,O,T,B,I,d,R,L,D` (2.x);
//! every other `;` line is a comment. Without `;$FILEVERSION` a file is version 1.0. Message
//! lines, the time offset in milliseconds:
//!
//! | version | line |
//! | --- | --- |
//! | 1.0 | `1) 17535 00000100 8 00 …` (`FFFFFFFF` is bus information) |
//! | 1.1 | `1) 17535.4 Rx 00000100 8 00 …` (types `Rx`, `Tx`, `Warng`, `Error`) |
//! | 1.2 | `1) 17535.400 1 Rx 00000100 8 00 …` (a bus column) |
//! | 1.3 | `1) 17535.400 1 Rx 00000100 - 8 00 …` (a reserved column) |
//! | 2.x | the columns `$COLUMNS` names, types `DT` `FD` `FB` `FE` `BI` `RR` `ER` `ST` `EC` `EV` |
//!
//! An id of more than 4 hex digits is extended; data bytes or `RTR` (remote) follow the length.
//! `FD` is CAN FD, `FB` with BRS, `FE` with ESI, `BI` with both (PEAK's description; python-can
//! 4.6 reads `FE` as BRS and ESI and `BI` as ESI alone). Status (`ST`, `Warng`, 1.0's
//! `FFFFFFFF`), error counter (`EC`) and event (`EV`) lines are meta lines; `ER` and `Error` are
//! error frames. Frames without a bus column are on bus `1`. With `$STARTTIME` the times are
//! absolute, otherwise they count from 0.

use crate::frame::{dlc_for_len, len_for_dlc, BusNames, CanFrame, MAX_DATA};
use crate::record::{Record, Reject, RejectKind};
use crate::text::{hex_nibble, parse_dec_u32, parse_hex_u32, parse_seconds_ns, trim_start};

/// 1899-12-30, the day 0 of `$STARTTIME`, in days since 1970-01-01.
const OLE_EPOCH_DAYS: i64 = -25_569;
const NS_PER_DAY: i128 = 86_400_000_000_000;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Version {
    V1_0,
    V1_1,
    V1_2,
    V1_3,
    V2,
    Unsupported,
}

/// Where each field of a 2.x line is (`$COLUMNS`).
#[derive(Clone, Debug, Default)]
struct Columns {
    count: usize,
    offset: Option<usize>,
    kind: Option<usize>,
    bus: Option<usize>,
    id: Option<usize>,
    dir: Option<usize>,
    /// `l`: the data length in bytes.
    length: Option<usize>,
    /// `L`: the DLC code.
    dlc: Option<usize>,
    data: Option<usize>,
}

/// Stateful: the header governs the lines after it.
#[derive(Clone, Debug)]
pub struct TrcParser {
    version: Version,
    version_text: String,
    start_ns: Option<i64>,
    columns: Option<Columns>,
}

impl Default for TrcParser {
    fn default() -> Self {
        TrcParser {
            version: Version::V1_0,
            version_text: "1.0".into(),
            start_ns: None,
            columns: None,
        }
    }
}

type Bad = (RejectKind, &'static str);

impl TrcParser {
    /// The absolute start from `;$STARTTIME`, when the file has one.
    pub fn start_ns(&self) -> Option<i64> {
        self.start_ns
    }

    pub fn parse_line(&mut self, line: &[u8], lineno: u64, buses: &mut BusNames) -> Record {
        let body = trim_start(line);
        if body.is_empty() {
            return Record::Meta;
        }
        if body[0] == b';' {
            return match self.header(&body[1..]) {
                Ok(()) => Record::Meta,
                Err((kind, why)) => Record::Reject(Reject::new(lineno, kind, why, line)),
            };
        }
        let toks = split_fields(body);
        let out = match self.version {
            Version::V2 => self.line_v2(&toks, lineno, buses),
            Version::Unsupported => Err((
                RejectKind::Unsupported,
                "the file's $FILEVERSION is not one of 1.0, 1.1, 1.2, 1.3, 2.0, 2.1",
            )),
            v => self.line_v1(v, &toks, lineno, buses),
        };
        match out {
            Ok(Some(f)) => Record::Frame(f),
            Ok(None) => Record::Meta,
            Err((kind, why)) => Record::Reject(Reject::new(lineno, kind, why, line)),
        }
    }

    /// A `;` line: `$FILEVERSION`, `$STARTTIME`, `$COLUMNS`, or a comment.
    fn header(&mut self, text: &[u8]) -> Result<(), Bad> {
        let Some(rest) = text.strip_prefix(b"$") else {
            return Ok(());
        };
        let (key, value) = match rest.iter().position(|&b| b == b'=') {
            Some(p) => (
                &rest[..p],
                crate::text::trim_end(trim_start(&rest[p + 1..])),
            ),
            None => return Ok(()),
        };
        match key {
            b"FILEVERSION" => {
                self.version = match value {
                    b"1.0" => Version::V1_0,
                    b"1.1" => Version::V1_1,
                    b"1.2" => Version::V1_2,
                    b"1.3" => Version::V1_3,
                    b"2.0" | b"2.1" => Version::V2,
                    _ => {
                        self.version = Version::Unsupported;
                        return Err((
                            RejectKind::Unsupported,
                            "file version not supported (expected 1.0, 1.1, 1.2, 1.3, 2.0 or 2.1): its lines are rejected",
                        ));
                    }
                };
                self.version_text = String::from_utf8_lossy(value).into_owned();
                Ok(())
            }
            b"STARTTIME" => {
                self.start_ns = Some(parse_start_time(value).ok_or((
                    RejectKind::BadTimestamp,
                    "$STARTTIME not understood (expected days since 1899-12-30 as a decimal number, years 1970-2200): times count from 0",
                ))?);
                Ok(())
            }
            b"COLUMNS" => {
                self.columns = Some(parse_columns(value)?);
                Ok(())
            }
            _ => Ok(()), // other `$` keys (none known) are comments
        }
    }

    fn time(&self, tok: &[u8]) -> Result<i64, Bad> {
        let ms_ns = parse_seconds_ns(tok).ok_or((
            RejectKind::BadTimestamp,
            "expected a time offset in milliseconds",
        ))?;
        // `ms_ns` is the offset in ms scaled by 1e9: a thousandth of it is ns.
        let t = ms_ns / 1000;
        self.start_ns.unwrap_or(0).checked_add(t).ok_or((
            RejectKind::BadTimestamp,
            "time out of range: $STARTTIME plus it is past what ns since 1970 hold in 64 bits",
        ))
    }

    fn line_v1(
        &self,
        v: Version,
        toks: &[&[u8]],
        lineno: u64,
        buses: &mut BusNames,
    ) -> Result<Option<CanFrame>, Bad> {
        let mut it = toks.iter().copied();
        let number = it.next().unwrap_or(b"");
        let digits = number.strip_suffix(b")").unwrap_or(b"");
        if digits.is_empty() || !digits.iter().all(u8::is_ascii_digit) {
            return Err((
                RejectKind::BadSyntax,
                "expected a message number `N)` (a 1.x line)",
            ));
        }
        let t_ns = self.time(it.next().ok_or((
            RejectKind::BadSyntax,
            "expected a time offset after the message number",
        ))?)?;
        let mut frame = CanFrame::new(t_ns, lineno);
        let bus: &[u8] = if matches!(v, Version::V1_2 | Version::V1_3) {
            let b = it.next().filter(|b| parse_dec_u32(b).is_some()).ok_or((
                RejectKind::BadSyntax,
                "expected a bus number after the time",
            ))?;
            b
        } else {
            b"1"
        };
        frame.bus = buses.intern(bus);
        if v != Version::V1_0 {
            match it.next() {
                Some(b"Rx") | Some(b"Tx") => {}
                Some(b"Warng") => return Ok(None), // a bus status change
                Some(b"Error") => {
                    frame.error = true;
                    return Ok(Some(frame));
                }
                _ => {
                    return Err((
                        RejectKind::BadSyntax,
                        "expected a message type Rx, Tx, Warng or Error",
                    ))
                }
            }
        }
        let id = it
            .next()
            .ok_or((RejectKind::BadSyntax, "expected an id (hex)"))?;
        if v == Version::V1_0 && id == b"FFFFFFFF" {
            return Ok(None); // bus information (BUSHEAVY, BUSOFF, …)
        }
        parse_id(id, &mut frame)?;
        if v == Version::V1_3 {
            it.next()
                .ok_or((RejectKind::BadSyntax, "expected the reserved column `-`"))?;
        }
        let dlc = it
            .next()
            .and_then(parse_dec_u32)
            .filter(|&d| d <= 15)
            .ok_or((RejectKind::BadLength, "expected a data length code 0-15"))?
            as u8;
        frame.dlc = dlc;
        let rest: Vec<&[u8]> = it.collect();
        if rest.first() == Some(&&b"RTR"[..]) {
            frame.remote = true;
            return Ok(Some(frame));
        }
        let len = len_for_dlc(dlc, false).expect("dlc checked");
        read_data(&rest, len, &mut frame)?;
        Ok(Some(frame))
    }

    fn line_v2(
        &self,
        toks: &[&[u8]],
        lineno: u64,
        buses: &mut BusNames,
    ) -> Result<Option<CanFrame>, Bad> {
        let c = self.columns.as_ref().ok_or((
            RejectKind::BadSyntax,
            "a version 2.x line before the header's $COLUMNS",
        ))?;
        let at = |i: Option<usize>| i.and_then(|i| toks.get(i).copied());
        let kind = at(c.kind).ok_or((RejectKind::BadSyntax, "expected a message type"))?;
        let (fd, brs, esi, remote) = match kind {
            b"DT" => (false, false, false, false),
            b"RR" => (false, false, false, true),
            b"FD" => (true, false, false, false),
            b"FB" => (true, true, false, false),
            b"FE" => (true, false, true, false),
            b"BI" => (true, true, true, false),
            // A status change, an error counter change, an event: no frame. Their columns
            // need not line up with $COLUMNS (2.0 leaves the id and length out).
            b"ST" | b"EC" | b"EV" => return Ok(None),
            b"ER" => {
                let t_ns = self
                    .time(at(c.offset).ok_or((RejectKind::BadSyntax, "expected a time offset"))?)?;
                let mut frame = CanFrame::new(t_ns, lineno);
                frame.error = true;
                frame.bus = buses.intern(bus_of(at(c.bus))?);
                return Ok(Some(frame));
            }
            _ => {
                return Err((
                    RejectKind::Unsupported,
                    "message type not known (expected DT, FD, FB, FE, BI, RR, ER, ST, EC or EV)",
                ))
            }
        };
        if toks.len() < c.count.saturating_sub(1) {
            return Err((RejectKind::BadSyntax, "fewer fields than $COLUMNS names"));
        }
        let t_ns =
            self.time(at(c.offset).ok_or((RejectKind::BadSyntax, "expected a time offset"))?)?;
        let mut frame = CanFrame::new(t_ns, lineno);
        (frame.fd, frame.brs, frame.esi, frame.remote) = (fd, brs, esi, remote);
        frame.bus = buses.intern(bus_of(at(c.bus))?);
        parse_id(
            at(c.id).ok_or((RejectKind::BadSyntax, "expected an id"))?,
            &mut frame,
        )?;
        if let Some(d) = at(c.dir) {
            if d != b"Rx" && d != b"Tx" {
                return Err((RejectKind::BadSyntax, "expected Rx or Tx"));
            }
        }
        let (dlc, len) = if let Some(tok) = at(c.dlc) {
            let dlc = parse_dec_u32(tok)
                .filter(|&d| d <= 15)
                .ok_or((RejectKind::BadLength, "expected a data length code 0-15"))?
                as u8;
            (dlc, len_for_dlc(dlc, fd).expect("dlc checked"))
        } else if let Some(tok) = at(c.length) {
            let len = parse_dec_u32(tok)
                .map(|l| l as usize)
                .filter(|&l| fd || l <= 8)
                .ok_or((
                    RejectKind::BadLength,
                    "expected a data length (0-8, CAN FD 0-64)",
                ))?;
            let dlc = dlc_for_len(len).ok_or((
                RejectKind::BadLength,
                "data length is not one a CAN FD frame can have",
            ))?;
            (dlc, len)
        } else {
            return Err((RejectKind::BadSyntax, "$COLUMNS names no length (l or L)"));
        };
        frame.dlc = dlc;
        if remote {
            return Ok(Some(frame));
        }
        let data: &[&[u8]] = match c.data {
            Some(i) => toks.get(i..).unwrap_or(&[]),
            None => &[],
        };
        read_data(data, len, &mut frame)?;
        Ok(Some(frame))
    }
}

fn bus_of(tok: Option<&[u8]>) -> Result<&[u8], Bad> {
    match tok {
        None => Ok(b"1"),
        Some(b) if parse_dec_u32(b).is_some() => Ok(b),
        Some(_) => Err((RejectKind::BadSyntax, "expected a bus number")),
    }
}

fn parse_id(tok: &[u8], frame: &mut CanFrame) -> Result<(), Bad> {
    let id = parse_hex_u32(tok).ok_or(if tok.len() > 8 {
        (RejectKind::IdTooWide, "id wider than 29 bits")
    } else {
        (RejectKind::BadId, "id is not a hex number")
    })?;
    let extended = tok.len() > 4;
    let max = if extended { 0x1fff_ffff } else { 0x7ff };
    if id > max {
        return Err((
            RejectKind::IdTooWide,
            if extended {
                "extended id wider than 29 bits"
            } else {
                "standard id (4 hex digits) above 0x7FF"
            },
        ));
    }
    frame.id = id;
    frame.extended = extended;
    Ok(())
}

/// Fields of a line kept on the stack (a CAN FD line has up to ~75; more spill to the heap):
/// a vector per line is an allocation per frame.
const INLINE_FIELDS: usize = 80;

/// A line's fields, split on runs of spaces and tabs as [`fields`] splits them: 64 bytes at
/// a time into a mask of blanks ([`blank_mask`]), the fields' starts and ends read off its
/// edges, not a byte at a time; on the stack, written only as far as the line has fields
/// (benches/README.md).
///
/// [`fields`]: crate::text::fields
fn split_fields(line: &[u8]) -> smallvec::SmallVec<[&[u8]; INLINE_FIELDS]> {
    let mut out = smallvec::SmallVec::new();
    // Where the field being read started, and whether the last byte seen was in one.
    let (mut open, mut in_field) = (0usize, false);
    for (c, chunk) in line.chunks(64).enumerate() {
        let base = c * 64;
        let blanks = if let Ok(whole) = <&[u8; 64]>::try_from(chunk) {
            blank_mask(whole)
        } else {
            // The last, short chunk: the bytes past the line's end count as blanks.
            let mut padded = [b' '; 64];
            padded[..chunk.len()].copy_from_slice(chunk);
            blank_mask(&padded)
        };
        let text = !blanks;
        // A field starts where text follows a blank, ends where a blank follows text.
        let before = (text << 1) | u64::from(in_field);
        let mut edges = (text & !before) | (blanks & before);
        while edges != 0 {
            let at = base + edges.trailing_zeros() as usize;
            edges &= edges - 1;
            if in_field {
                out.push(&line[open..at]);
            } else {
                open = at;
            }
            in_field = !in_field;
        }
    }
    if in_field {
        out.push(&line[open..]);
    }
    out
}

/// Bit `k` set where byte `k` is a space or a tab: on x86-64 by SSE2 compares, 16 bytes at
/// once (the compiler does not make the portable loop vector compares).
#[cfg(target_arch = "x86_64")]
#[inline]
fn blank_mask(bytes: &[u8; 64]) -> u64 {
    use std::arch::x86_64::{
        _mm_cmpeq_epi8, _mm_loadu_si128, _mm_movemask_epi8, _mm_or_si128, _mm_set1_epi8,
    };
    // SAFETY: SSE2 is part of x86-64; each unaligned load reads 16 bytes inside the array.
    unsafe {
        let (space, tab) = (_mm_set1_epi8(b' ' as i8), _mm_set1_epi8(b'\t' as i8));
        (0..4).fold(0u64, |m, i| {
            let v = _mm_loadu_si128(bytes.as_ptr().add(16 * i).cast());
            let blank = _mm_or_si128(_mm_cmpeq_epi8(v, space), _mm_cmpeq_epi8(v, tab));
            m | u64::from(_mm_movemask_epi8(blank) as u16) << (16 * i)
        })
    }
}

#[cfg(not(target_arch = "x86_64"))]
#[inline]
fn blank_mask(bytes: &[u8; 64]) -> u64 {
    bytes.iter().enumerate().fold(0u64, |m, (k, &b)| {
        m | (u64::from(b == b' ' || b == b'\t') << k)
    })
}

fn read_data(toks: &[&[u8]], len: usize, frame: &mut CanFrame) -> Result<(), Bad> {
    debug_assert!(len <= MAX_DATA);
    if toks.len() < len {
        return Err((
            RejectKind::DlcExceedsData,
            "the length is larger than the data bytes on the line",
        ));
    }
    if toks.len() > len {
        return Err((
            RejectKind::BadLength,
            "more data bytes on the line than the length says",
        ));
    }
    for (i, tok) in toks.iter().enumerate() {
        frame.data[i] = match tok {
            [h, l] => hex_nibble(*h)
                .zip(hex_nibble(*l))
                .map(|(h, l)| (h << 4) | l)
                .ok_or((RejectKind::BadHex, "data byte is not two hex digits"))?,
            _ => return Err((RejectKind::BadHex, "data byte is not two hex digits")),
        };
    }
    frame.len = len as u8;
    Ok(())
}

fn parse_columns(value: &[u8]) -> Result<Columns, Bad> {
    let mut c = Columns::default();
    for (i, name) in value.split(|&b| b == b',').enumerate() {
        let slot = match crate::text::trim_end(trim_start(name)) {
            b"N" | b"R" => None,
            b"O" => Some(&mut c.offset),
            b"T" => Some(&mut c.kind),
            b"B" => Some(&mut c.bus),
            b"I" => Some(&mut c.id),
            b"d" => Some(&mut c.dir),
            b"l" => Some(&mut c.length),
            b"L" => Some(&mut c.dlc),
            b"D" => Some(&mut c.data),
            _ => {
                return Err((
                    RejectKind::Unsupported,
                    "$COLUMNS names a column not known (expected N, O, T, B, I, d, R, l, L, D)",
                ))
            }
        };
        if let Some(slot) = slot {
            *slot = Some(i);
        }
        c.count = i + 1;
    }
    if c.offset.is_none() || c.kind.is_none() || c.id.is_none() {
        return Err((
            RejectKind::BadSyntax,
            "$COLUMNS lacks the time offset (O), the type (T) or the id (I)",
        ));
    }
    if c.data.is_some_and(|d| d + 1 != c.count) {
        return Err((
            RejectKind::Unsupported,
            "$COLUMNS has the data (D) before the last column",
        ));
    }
    Ok(c)
}

/// `$STARTTIME`: days since 1899-12-30 00:00 (an OLE date), exactly to the ns.
pub fn parse_start_time(value: &[u8]) -> Option<i64> {
    let (int, frac) = match value.iter().position(|&b| b == b'.') {
        Some(p) => (&value[..p], &value[p + 1..]),
        None => (value, &value[value.len()..]),
    };
    let days = parse_dec_u32(int)? as i64;
    if !frac.iter().all(u8::is_ascii_digit) {
        return None;
    }
    let frac = &frac[..frac.len().min(18)];
    let mut num: i128 = 0;
    let mut den: i128 = 1;
    for &b in frac {
        num = num * 10 + (b - b'0') as i128;
        den *= 10;
    }
    let day_ns = (num * NS_PER_DAY + den / 2) / den;
    let days_1970 = days + OLE_EPOCH_DAYS;
    if !(0..=84_000).contains(&days_1970) {
        return None; // before 1970 or after 2200
    }
    i64::try_from(days_1970 as i128 * NS_PER_DAY + day_ns).ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn records(text: &str) -> Vec<Record> {
        let mut p = TrcParser::default();
        let mut buses = BusNames::default();
        text.lines()
            .enumerate()
            .map(|(i, l)| p.parse_line(l.as_bytes(), i as u64 + 1, &mut buses))
            .collect()
    }

    fn frame(r: &Record) -> &CanFrame {
        match r {
            Record::Frame(f) => f,
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn start_time_is_days_since_1899_12_30() {
        // 25569 days is 1970-01-01; a quarter day is 06:00.
        assert_eq!(parse_start_time(b"25569"), Some(0));
        assert_eq!(
            parse_start_time(b"25569.25"),
            Some(6 * 3600 * 1_000_000_000)
        );
        // python-can's TRCWriter for 2023-11-14 22:13:20 UTC (1_700_000_000 s): 45244 days
        // and 80000 s of 86400.
        let t = parse_start_time(b"45244.925925925926").unwrap();
        assert!((t - 1_700_000_000_000_000_000).abs() < 1_000, "{t}");
        assert_eq!(parse_start_time(b"1.5"), None);
        assert_eq!(parse_start_time(b"x"), None);
    }

    #[test]
    fn version_2_1_lines_by_their_columns() {
        let recs = records(
            ";$FILEVERSION=2.1\n;$STARTTIME=25569.5\n;$COLUMNS=N,O,T,B,I,d,R,L,D\n; comment\n\
             1 1.500 DT 1 0100 Rx - 2 0A 0B\n\
             2 2.000 FB 2 18DAF110 Tx - 9 00 01 02 03 04 05 06 07 08 09 0A 0B\n\
             3 3.000 RR 1 0704 Rx - 1\n\
             4 4.000 ST 1 - Rx - 4 00 00 00 08\n\
             5 5.000 ER 2 - Rx - 5 00 01 02 03 04\n\
             6 6.000 BI 1 0001 Rx - 0\n\
             7 7.000 XX 1 0001 Rx - 0\n\
             8 8.000 DT 1 0800 Rx - 0\n\
             9 9.000 DT 1 0100 Rx - 2 0A\n",
        );
        assert!(recs[..4].iter().all(|r| *r == Record::Meta));
        let noon = 12 * 3600 * 1_000_000_000i64;
        let f = frame(&recs[4]);
        assert_eq!(
            (f.id, f.extended, f.payload(), f.t_ns),
            (0x100, false, &[10u8, 11][..], noon + 1_500_000)
        );
        let f = frame(&recs[5]);
        assert!(f.fd && f.brs && !f.esi && f.extended && f.len == 12 && f.dlc == 9);
        let f = frame(&recs[6]);
        assert!(f.remote && f.dlc == 1 && f.len == 0);
        assert_eq!(recs[7], Record::Meta);
        assert!(frame(&recs[8]).error);
        let f = frame(&recs[9]);
        assert!(f.fd && f.brs && f.esi);
        let kinds: Vec<RejectKind> = recs[10..]
            .iter()
            .map(|r| match r {
                Record::Reject(j) => j.kind,
                other => panic!("{other:?}"),
            })
            .collect();
        assert_eq!(
            kinds,
            [
                RejectKind::Unsupported,
                RejectKind::IdTooWide,
                RejectKind::DlcExceedsData
            ]
        );
    }

    #[test]
    fn fields_are_split_as_the_general_iterator_splits_them() {
        use crate::text::fields;
        // Runs of spaces and tabs at either end and between, empty and blank lines, other
        // bytes (CR, NUL, non-ASCII) kept inside fields, and past the stack's fields.
        let mut lines: Vec<Vec<u8>> = [
            &b""[..],
            b" ",
            b"\t \t",
            b"a",
            b" a",
            b"a ",
            b"  12\t\t 3.5 DT 1 0100 Rx - 8 00 11 22 33 44 55 66 77\r",
            b"x\0y \xffz\x01\t\n",
        ]
        .map(<[u8]>::to_vec)
        .into();
        for n in [79, 80, 81, 200] {
            lines.push(
                (0..n)
                    .map(|k| format!(" {k:x}\t"))
                    .collect::<String>()
                    .into_bytes(),
            );
        }
        // Lengths about the 64-byte chunks (fields and blank runs across their edges).
        let mut x = 0x9e37_79b9_7f4a_7c15u64;
        for len in (0..300).chain([63, 64, 65, 127, 128, 129, 191, 192, 193]) {
            let line: Vec<u8> = (0..len)
                .map(|_| {
                    x ^= x << 13;
                    x ^= x >> 7;
                    x ^= x << 17;
                    [b' ', b'\t', b'a', b'7', b'F', b' ', b'x'][(x % 7) as usize]
                })
                .collect();
            lines.push(line);
        }
        for line in &lines {
            let want: Vec<&[u8]> = fields(line).collect();
            assert_eq!(
                split_fields(line).to_vec(),
                want,
                "{:?}",
                String::from_utf8_lossy(line)
            );
        }
    }

    #[test]
    fn a_line_of_more_fields_than_the_stack_holds_reads_alike() {
        // A 64-byte CAN FD frame (72 fields), then the same with trailing fields: 78 stay on
        // the stack, 98 spill over; whatever the parser says of the one, it says of the other.
        let data: String = (0..64).map(|k| format!(" {k:02X}")).collect();
        let line = |extra: usize| {
            let tail: String = (0..extra).map(|_| " 00").collect();
            format!("1 1.500 FD 1 0100 Rx - 15{data}{tail}")
        };
        let head = ";$FILEVERSION=2.1\n;$COLUMNS=N,O,T,B,I,d,R,L,D\n";
        let recs = records(&format!("{head}{}\n{}\n{}\n", line(0), line(6), line(26)));
        let f = frame(&recs[2]);
        assert_eq!((f.len, f.payload()[63]), (64, 63));
        let shape = |r: &Record| match r {
            Record::Frame(f) => format!("frame {:?}", f.payload()),
            Record::Reject(j) => format!("{} {}", j.kind.code(), j.detail),
            Record::Meta => "meta".into(),
        };
        assert_eq!(
            shape(&recs[3]),
            shape(&recs[4]),
            "inline and spilled lines alike"
        );
    }

    #[test]
    fn version_1_x_lines() {
        let v10 = records(
            ";##########\n     1)     17535  00000100  8  00 01 02 03 04 05 06 07\n     2)     17540  FFFFFFFF  4  00 00 00 08 -- -- -- -- BUSHEAVY\n    12)     48937      0704  1  RTR\n",
        );
        let f = frame(&v10[1]);
        assert_eq!(
            (f.id, f.extended, f.t_ns, f.len),
            (0x100, true, 17_535_000_000, 8)
        );
        assert_eq!(v10[2], Record::Meta);
        assert!(frame(&v10[3]).remote);
        let v12 = records(
            ";$FILEVERSION=1.2\n;$STARTTIME=25569\n 1)  1.250 2  Rx 0123 2 01 02\n 2) 2.0 1 Warng FFFFFFFF 4 00 00 00 08 BUSHEAVY\n 3) 3.0 1 Error 0001 0\n",
        );
        let f = frame(&v12[2]);
        assert_eq!((f.id, f.t_ns, f.bus), (0x123, 1_250_000, 0));
        assert_eq!(v12[3], Record::Meta);
        assert!(frame(&v12[4]).error);
        let bad = records(";$FILEVERSION=3.0\n 1) 1.0 Rx 0001 0\n");
        assert!(matches!(&bad[0], Record::Reject(j) if j.kind == RejectKind::Unsupported));
        assert!(matches!(&bad[1], Record::Reject(j) if j.kind == RejectKind::Unsupported));
    }

    /// Every prefix of every line of each version, and each line with a byte replaced: a
    /// frame, a reject or a meta line, never a panic (the fuzz target's property, in CI).
    #[test]
    fn cut_and_damaged_lines_never_panic() {
        let files = [
            ";$FILEVERSION=2.1\n;$STARTTIME=44548.6028595139\n;$COLUMNS=N,O,T,B,I,d,R,L,D\n      1     17535.400 FB 1  00000100 Tx -  9    00 01 02 03 04 05 06 07 08 09 0A 0B\n      2     17540.300 ST 1         - Rx -  4    00 00 00 08\n",
            ";$FILEVERSION=2.0\n;$STARTTIME=44548.6028595139\n;$COLUMNS=N,O,T,I,d,l,D\n      1     17535.400 DT 00000100 Tx 8  00 00 00 00 00 00 00 00\n     12     48937.600 RR     0704 Rx 1\n",
            ";$FILEVERSION=1.3\n;$STARTTIME=44548.6028595139\n     1)     17535.400 1  Tx    00000100 -  8    00 00 00 00 00 00 00 00\n",
            ";$FILEVERSION=1.1\n;$STARTTIME=44548.6028595139\n     1)     17535.4  Tx     00000100  8  00 00 00 00 00 00 00 00\n    12)     48937.6  Rx         0704  1  RTR\n",
            ";###\n     1)     17535  00000100  8  00 00 00 00 00 00 00 00\n",
        ];
        for text in files {
            let lines: Vec<&[u8]> = text.lines().map(str::as_bytes).collect();
            for k in 0..lines.len() {
                let line = lines[k];
                let mut variants: Vec<Vec<u8>> =
                    (0..=line.len()).map(|n| line[..n].to_vec()).collect();
                for at in 0..line.len() {
                    for b in [b' ', b'-', b'9', b'F', b';', b'=', b',', 0xff] {
                        let mut v = line.to_vec();
                        v[at] = b;
                        variants.push(v);
                    }
                }
                for v in variants {
                    let mut p = TrcParser::default();
                    let mut buses = BusNames::default();
                    for (i, l) in lines[..k].iter().enumerate() {
                        p.parse_line(l, i as u64 + 1, &mut buses);
                    }
                    match p.parse_line(&v, k as u64 + 1, &mut buses) {
                        Record::Frame(f) => assert!(f.len as usize <= MAX_DATA && f.dlc <= 15),
                        Record::Reject(r) => assert!(!r.detail.is_empty()),
                        Record::Meta => {}
                    }
                }
            }
        }
    }
}

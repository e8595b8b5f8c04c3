//! Vector ASC logs, as written by can-utils' `log2asc`, python-can and CANalyzer/CANoe.
//!
//! Header (`date …`, `base hex|dec  timestamps absolute|relative`), trigger blocks and
//! comments are understood and carry no frame; classic lines
//! `0.001896 1  2BC  Rx  d 8 01 F7 …`, extended ids with an `x` suffix, remote `r` (its DLC
//! and CANalyzer's `Length = … BitCount = …` attributes optional), `ErrorFrame`, and `CANFD`
//! lines `0.002633 CANFD 2 Rx 600 [name] BRS ESI DLC LEN data…` (a remote frame there has
//! length 0; `CANFD n Tx ErrorFrame …` is an error frame). Events of other kinds (`Start of
//! measurement`, `CAN 1 Status:…`, `1 Statistic:`, `1 J1939TP …`, system variables) are meta
//! lines.
//!
//! Times: `timestamps absolute` counts from the measurement start, `relative` from the previous
//! event; the start is the `date` header or, when one follows, the `Begin Triggerblock` date
//! (as python-can and PEAK's converter read it), in UTC.

use crate::frame::{len_for_dlc, BusNames, CanFrame, MAX_DATA};
use crate::record::{Record, Reject, RejectKind};
use crate::text::{fields, hex_nibble, parse_dec_u32, parse_hex_u32, parse_seconds_ns, trim_start};

/// Stateful: `base` and `timestamps` from the header govern the lines after it.
#[derive(Clone, Debug)]
pub struct AscParser {
    base_hex: bool,
    relative: bool,
    /// Absolute start of the measurement (ns since the Unix epoch), from the `date` line.
    start_ns: Option<i64>,
    /// The previous event's time, the base of `timestamps relative`; none before the first.
    last_ns: Option<i64>,
}

impl Default for AscParser {
    fn default() -> Self {
        AscParser {
            base_hex: true,
            relative: false,
            start_ns: None,
            last_ns: None,
        }
    }
}

impl AscParser {
    /// Measurement start from the header's `date` line, when it could be read.
    pub fn start_ns(&self) -> Option<i64> {
        self.start_ns
    }

    pub fn parse_line(&mut self, line: &[u8], lineno: u64, buses: &mut BusNames) -> Record {
        let body = trim_start(line);
        let mut f = fields(body);
        let Some(first) = f.next() else {
            return Record::Meta;
        };
        if first.starts_with(b"//") {
            return Record::Meta;
        }
        match first {
            b"date" => {
                self.start_ns = parse_asc_date(&body[4..]);
                if self.start_ns.is_none() {
                    // Not silently dropped: the frames then count from 0, not from a date.
                    return Record::Reject(Reject::new(
                        lineno,
                        RejectKind::BadTimestamp,
                        "date line not understood (expected `date Www Mmm dd hh:mm:ss[.fff] [am|pm] yyyy`, year 1970-2200): frame times count from 0",
                        line,
                    ));
                }
                return Record::Meta;
            }
            b"base" => {
                let toks: Vec<&[u8]> = fields(body).collect();
                return match toks.as_slice() {
                    [_, base, rest @ ..] => {
                        self.base_hex = match *base {
                            b"hex" => true,
                            b"dec" => false,
                            _ => {
                                return Record::Reject(Reject::new(
                                    lineno,
                                    RejectKind::BadSyntax,
                                    "expected 'base hex' or 'base dec'",
                                    line,
                                ))
                            }
                        };
                        if let [b"timestamps", mode, ..] = rest {
                            self.relative = *mode == b"relative";
                        }
                        Record::Meta
                    }
                    _ => Record::Reject(Reject::new(
                        lineno,
                        RejectKind::BadSyntax,
                        "expected 'base hex|dec timestamps absolute|relative'",
                        line,
                    )),
                };
            }
            b"Begin" => {
                // `Begin Triggerblock Sat Sep 30 10:06:13.191 PM 2017`: the block's start.
                let rest = trim_start(&body[5..]);
                let is_block = rest.len() >= 12 && rest[..12].eq_ignore_ascii_case(b"triggerblock");
                if is_block {
                    if let Some(t) = parse_asc_date(&rest[12..]) {
                        self.start_ns = Some(t);
                        self.last_ns = None;
                    }
                }
                return Record::Meta;
            }
            b"no" | b"internal" | b"End" | b"Start" | b"version" => return Record::Meta,
            _ => {}
        }
        let Some(t_rel) = parse_seconds_ns(first) else {
            return Record::Reject(Reject::new(
                lineno,
                RejectKind::BadTimestamp,
                "expected a timestamp in seconds or a header keyword",
                line,
            ));
        };
        let start = self.start_ns.unwrap_or(0);
        let base = if self.relative {
            self.last_ns.unwrap_or(start)
        } else {
            start
        };
        let Some(t_ns) = base.checked_add(t_rel) else {
            return Record::Reject(Reject::new(
                lineno,
                RejectKind::BadTimestamp,
                "timestamp out of range: the start date plus it is past what ns since 1970 hold in 64 bits (years 1677-2262)",
                line,
            ));
        };
        match self.parse_event(t_ns, f, lineno, buses) {
            Ok(Some(frame)) => {
                self.last_ns = Some(t_ns);
                Record::Frame(frame)
            }
            Ok(None) => {
                self.last_ns = Some(t_ns);
                Record::Meta
            }
            Err((kind, detail)) => Record::Reject(Reject::new(lineno, kind, detail, line)),
        }
    }

    fn parse_event<'a>(
        &self,
        t_ns: i64,
        mut f: impl Iterator<Item = &'a [u8]>,
        lineno: u64,
        buses: &mut BusNames,
    ) -> Result<Option<CanFrame>, (RejectKind, &'static str)> {
        let chan = f.next().ok_or((
            RejectKind::BadSyntax,
            "expected a channel after the timestamp",
        ))?;
        let mut frame = CanFrame::new(t_ns, lineno);
        if chan == b"CANFD" {
            return self.parse_fd(frame, f, buses).map(Some);
        }
        if chan[0].is_ascii_alphabetic() {
            // An event of another kind: `Start of measurement`, `CAN 1 Status:…`, `SV: …`.
            return Ok(None);
        }
        if !chan.iter().all(u8::is_ascii_digit) {
            return Err((RejectKind::BadSyntax, "expected a channel number or CANFD"));
        }
        frame.bus = buses.intern(chan);
        let id_tok = f.next().ok_or((
            RejectKind::BadSyntax,
            "expected an id or event after the channel",
        ))?;
        if id_tok == b"ErrorFrame" {
            frame.error = true;
            return Ok(Some(frame));
        }
        if id_tok.ends_with(b":") || id_tok == b"J1939TP" {
            return Ok(None); // bus statistics, chip status and J1939 transport events
        }
        self.parse_id(id_tok, &mut frame)?;
        let dir = f
            .next()
            .ok_or((RejectKind::BadSyntax, "expected Rx or Tx after the id"))?;
        if dir != b"Rx" && dir != b"Tx" && dir != b"TxRq" {
            return Err((RejectKind::BadSyntax, "expected Rx or Tx after the id"));
        }
        let kind = f
            .next()
            .ok_or((RejectKind::BadSyntax, "expected 'd' (data) or 'r' (remote)"))?;
        match kind {
            b"r" => {
                frame.remote = true;
                // The DLC is optional; CANalyzer's `Length = … BitCount = …` may follow.
                if let Some(d) = f.next().filter(|d| d != b"Length") {
                    frame.dlc = hex_nibble_field(d)
                        .filter(|&v| v <= 8)
                        .ok_or((RejectKind::BadLength, "remote DLC must be 0-8"))?;
                }
                Ok(Some(frame))
            }
            b"d" => {
                // One hex digit; two (`d 40`) are read as a DLC above 15, which on a classic
                // line means 8 bytes, as python-can reads it.
                let dlc = f
                    .next()
                    .and_then(|d| match d {
                        [_] => hex_nibble_field(d),
                        [_, _] if self.base_hex => parse_hex_u32(d).map(|v| v.min(15) as u8),
                        [_, _] => parse_dec_u32(d).map(|v| v.min(15) as u8),
                        _ => None,
                    })
                    .ok_or((RejectKind::BadLength, "expected a DLC 0-F after 'd'"))?;
                let len = len_for_dlc(dlc, false).expect("dlc is a nibble");
                frame.dlc = dlc;
                self.read_bytes(&mut f, &mut frame, len)?;
                Ok(Some(frame))
            }
            _ => Err((RejectKind::BadSyntax, "expected 'd' (data) or 'r' (remote)")),
        }
    }

    fn parse_fd<'a>(
        &self,
        mut frame: CanFrame,
        mut f: impl Iterator<Item = &'a [u8]>,
        buses: &mut BusNames,
    ) -> Result<CanFrame, (RejectKind, &'static str)> {
        frame.fd = true;
        let chan = f
            .next()
            .filter(|c| c.iter().all(u8::is_ascii_digit) && !c.is_empty())
            .ok_or((
                RejectKind::BadSyntax,
                "expected a channel number after CANFD",
            ))?;
        frame.bus = buses.intern(chan);
        let dir = f
            .next()
            .ok_or((RejectKind::BadSyntax, "expected Rx or Tx after the channel"))?;
        if dir != b"Rx" && dir != b"Tx" {
            return Err((RejectKind::BadSyntax, "expected Rx or Tx after the channel"));
        }
        let id_tok = f
            .next()
            .ok_or((RejectKind::BadSyntax, "expected an id after the direction"))?;
        if id_tok == b"ErrorFrame" {
            // `CANFD 5 Tx ErrorFrame Not Acknowledge error, …`: what follows is its description.
            frame.error = true;
            return Ok(frame);
        }
        self.parse_id(id_tok, &mut frame)?;
        // An optional symbolic name stands before BRS; BRS and ESI are single digits 0/1.
        let mut tok = f
            .next()
            .ok_or((RejectKind::BadSyntax, "expected BRS ESI DLC LEN"))?;
        if !(tok == b"0" || tok == b"1") {
            tok = f
                .next()
                .ok_or((RejectKind::BadSyntax, "expected BRS ESI DLC LEN"))?;
        }
        frame.brs = tok == b"1";
        let esi = f
            .next()
            .ok_or((RejectKind::BadSyntax, "expected ESI after BRS"))?;
        frame.esi = esi == b"1";
        let dlc = f
            .next()
            .and_then(hex_nibble_field)
            .ok_or((RejectKind::BadLength, "expected a DLC 0-F"))?;
        let len = f
            .next()
            .and_then(parse_dec_u32)
            .ok_or((RejectKind::BadLength, "expected a data length"))? as usize;
        frame.dlc = dlc;
        if len == 0 {
            // Length 0 with a DLC asks for data: a remote frame, as python-can reads it. With
            // DLC 0 the flags field (after the duration and bit count) tells: 0x10 is remote.
            let flags = f.nth(2).and_then(parse_hex_u32).unwrap_or(0);
            if dlc != 0 || flags & 0x10 != 0 {
                frame.remote = true;
            }
            return Ok(frame);
        }
        if len_for_dlc(dlc, true) != Some(len) {
            return Err((
                RejectKind::BadLength,
                "data length does not match the CAN FD DLC",
            ));
        }
        self.read_bytes(&mut f, &mut frame, len)?;
        Ok(frame)
    }

    fn parse_id(&self, tok: &[u8], frame: &mut CanFrame) -> Result<(), (RejectKind, &'static str)> {
        let (digits, ext) = match tok.strip_suffix(b"x").or_else(|| tok.strip_suffix(b"X")) {
            Some(d) => (d, true),
            None => (tok, false),
        };
        let id = if self.base_hex {
            parse_hex_u32(digits)
        } else {
            parse_dec_u32(digits)
        };
        let id = id.ok_or(if digits.len() > 8 {
            (RejectKind::IdTooWide, "id wider than 29 bits")
        } else {
            (RejectKind::BadId, "id is not a number in the header's base")
        })?;
        let max = if ext { 0x1fff_ffff } else { 0x7ff };
        if id > max {
            return Err((
                RejectKind::IdTooWide,
                if ext {
                    "extended id wider than 29 bits"
                } else {
                    "standard id above 0x7FF (extended ids end in 'x')"
                },
            ));
        }
        frame.id = id;
        frame.extended = ext;
        Ok(())
    }

    fn read_bytes<'a>(
        &self,
        f: &mut impl Iterator<Item = &'a [u8]>,
        frame: &mut CanFrame,
        len: usize,
    ) -> Result<(), (RejectKind, &'static str)> {
        debug_assert!(len <= MAX_DATA);
        for i in 0..len {
            let tok = f.next().ok_or((
                RejectKind::DlcExceedsData,
                "DLC larger than the data bytes on the line",
            ))?;
            let b = if self.base_hex {
                match tok {
                    [h, l] => hex_nibble(*h)
                        .zip(hex_nibble(*l))
                        .map(|(h, l)| (h << 4) | l),
                    [l] => hex_nibble(*l),
                    _ => None,
                }
            } else {
                parse_dec_u32(tok).filter(|&v| v <= 255).map(|v| v as u8)
            };
            frame.data[i] = b.ok_or(if tok.starts_with(b"Length") {
                (
                    RejectKind::DlcExceedsData,
                    "DLC larger than the data bytes on the line",
                )
            } else {
                (
                    RejectKind::BadHex,
                    "data byte is not a number in the header's base",
                )
            })?;
        }
        frame.len = len as u8;
        Ok(())
    }
}

fn hex_nibble_field(tok: &[u8]) -> Option<u8> {
    match tok {
        [c] => hex_nibble(*c),
        _ => None,
    }
}

/// `Tue Nov 14 22:13:20 2023` or CANalyzer's `Wed Jun 25 01:51:24.583 pm 2025`, read as UTC.
pub fn parse_asc_date(text: &[u8]) -> Option<i64> {
    let toks: Vec<&[u8]> = fields(text).collect();
    let (month, day, time, rest) = match toks.as_slice() {
        [_, m, d, t, rest @ ..] => (*m, *d, *t, rest),
        _ => return None,
    };
    const MONTHS: [&[u8]; 12] = [
        b"Jan", b"Feb", b"Mar", b"Apr", b"May", b"Jun", b"Jul", b"Aug", b"Sep", b"Oct", b"Nov",
        b"Dec",
    ];
    let month = MONTHS.iter().position(|m| m.eq_ignore_ascii_case(month))? as i64 + 1;
    let day = parse_dec_u32(day)? as i64;
    let (pm, year) = match rest {
        [ampm, y] => (ampm.eq_ignore_ascii_case(b"pm"), parse_dec_u32(y)? as i64),
        [y] => (false, parse_dec_u32(y)? as i64),
        _ => return None,
    };
    let mut hms = time.split(|&b| b == b':');
    let mut h = parse_dec_u32(hms.next()?)? as i64;
    let m = parse_dec_u32(hms.next()?)? as i64;
    let s_ns = parse_seconds_ns(hms.next()?)?;
    if rest.len() == 2 {
        h = h % 12 + if pm { 12 } else { 0 };
    }
    if !(1970..=2200).contains(&year) || !(1..=31).contains(&day) || h > 23 || m > 59 {
        return None;
    }
    let days = days_from_civil(year, month, day);
    (((days * 24 + h) * 60 + m) * 60)
        .checked_mul(1_000_000_000)?
        .checked_add(s_ns)
}

/// Days since 1970-01-01 of a proleptic Gregorian date (H. Hinnant's algorithm).
pub(crate) fn days_from_civil(y: i64, m: i64, d: i64) -> i64 {
    let y = if m <= 2 { y - 1 } else { y };
    let era = y.div_euclid(400);
    let yoe = y - era * 400;
    let mp = (m + 9) % 12;
    let doy = (153 * mp + 2) / 5 + d - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    era * 146_097 + doe - 719_468
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frames(text: &str) -> Vec<Record> {
        let mut p = AscParser::default();
        let mut buses = BusNames::default();
        text.lines()
            .enumerate()
            .map(|(i, l)| p.parse_line(l.as_bytes(), i as u64 + 1, &mut buses))
            .collect()
    }

    #[test]
    fn header_date_is_the_unix_time_of_the_candump_log() {
        assert_eq!(
            parse_asc_date(b" Tue Nov 14 22:13:20 2023"),
            Some(1_700_000_000_000_000_000)
        );
        assert_eq!(
            parse_asc_date(b" Tue Nov 14 10:13:20.500 pm 2023"),
            Some(1_700_000_000_500_000_000)
        );
        assert_eq!(
            parse_asc_date(b" Tue Nov 14 12:00:00.000 am 2023"),
            Some(1_699_920_000_000_000_000)
        );
    }

    #[test]
    fn classic_fd_remote_error_and_dec_base() {
        let recs = frames(
            "date Tue Nov 14 22:13:20 2023\nbase hex  timestamps absolute\n\
             0.000000 1  D000000x        Rx   d 8 F0 F8 CF 43 FD B8 B2 94\n\
             0.002633 CANFD   2 Rx        600                                   0 0 d 32 94 DF 1A CE 35 89 24 41 E4 F3 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 55 CB   130000  130     1000 0 0 0 0 0\n\
             0.048739 1  281             Rx   r 0\n\
             0.05 1 ErrorFrame\n\
             base dec timestamps relative\n\
             0.5 1 291 Rx d 2 255 1 Length = 1 BitCount = 2 ID = 291\n",
        );
        let Record::Frame(f) = &recs[2] else {
            panic!("{:?}", recs[2])
        };
        assert!(
            f.extended && f.id == 0x0d00_0000 && f.t_ns == 1_700_000_000_000_000_000 && f.len == 8
        );
        let Record::Frame(f) = &recs[3] else {
            panic!("{:?}", recs[3])
        };
        assert!(f.fd && f.len == 32 && f.dlc == 13 && f.data[31] == 0xcb && f.id == 0x600);
        let Record::Frame(f) = &recs[4] else { panic!() };
        assert!(f.remote);
        let Record::Frame(f) = &recs[5] else { panic!() };
        assert!(f.error);
        let Record::Frame(f) = &recs[7] else {
            panic!("{:?}", recs[7])
        };
        assert_eq!((f.id, f.payload()), (291, &[255u8, 1][..]));
        assert_eq!(f.t_ns, 1_700_000_000_550_000_000);
    }

    #[test]
    fn canalyzer_events_are_meta_and_its_odd_frames_read() {
        let recs = frames(
            "date Sam Sep 30 15:06:13.191 2017\nbase hex  timestamps absolute\n\
             Begin Triggerblock Sat Sep 30 10:06:13.191 PM 2017\n\
             0.000000 Start of measurement\n\
             0.015991 CAN 1 Status:chip status error passive - TxErr: 132 RxErr: 0\n\
             1.015991 2  Statistic: D 0 R 0 XD 0 XR 0 E 0 O 0 B 0.00%\n\
             3.297743 1  J1939TP FEE3p        6    0  0   -   Rx   d 23 A0 0F\n\
             2.520002 3 200 Tx r Length = 1704000 BitCount = 145 ID = 88888888x\n\
             30.300981 CANFD   3 Tx     50005x          0 1 5 0 140000 73 200050 7a60 46500250\n\
             30.806898 CANFD   5 Tx ErrorFrame Not Acknowledge error, dominant error flag fffe\n\
             0.000000 1  123x            Rx   d 40 00 01 02 03 04 05 06 07 08 09 0A\n\
             End TriggerBlock\n",
        );
        assert!(recs[..7].iter().all(|r| *r == Record::Meta), "{recs:?}");
        assert_eq!(recs[11], Record::Meta);
        // The trigger block's date (22:06:13.191 UTC) is the start.
        let start = 1_506_809_173_191_000_000;
        let Record::Frame(f) = &recs[7] else {
            panic!("{:?}", recs[7])
        };
        assert!(f.remote && f.dlc == 0 && f.id == 0x200);
        assert_eq!(f.t_ns, start + 2_520_002_000);
        let Record::Frame(f) = &recs[8] else {
            panic!("{:?}", recs[8])
        };
        assert!(f.fd && f.remote && f.esi && f.extended && f.dlc == 5 && f.len == 0);
        let Record::Frame(f) = &recs[9] else {
            panic!("{:?}", recs[9])
        };
        assert!(f.fd && f.error);
        let Record::Frame(f) = &recs[10] else {
            panic!("{:?}", recs[10])
        };
        assert_eq!((f.dlc, f.payload()), (15, &[0, 1, 2, 3, 4, 5, 6, 7][..]));
    }

    #[test]
    fn a_canfd_line_of_length_0_is_remote_by_its_dlc_or_flags() {
        let recs = frames(
            "0.1 CANFD 1 Rx 123 0 0 0 0 140000 73 200010 7a60\n\
             0.2 CANFD 1 Rx 123 0 0 0 0 140000 73 1000 7a60\n\
             0.3 CANFD 1 Rx 123 0 0 0 0\n",
        );
        let remote: Vec<bool> = recs
            .iter()
            .map(|r| match r {
                Record::Frame(f) => f.remote && f.len == 0,
                other => panic!("{other:?}"),
            })
            .collect();
        assert_eq!(remote, [true, false, false]);
    }

    #[test]
    fn relative_times_count_from_the_date_then_the_previous_event() {
        let recs = frames(
            "date Tue Nov 14 22:13:20 2023\nbase hex  timestamps relative\n\
             0.001500 1 123 Rx d 1 01\n0.002000 1 123 Rx d 1 02\n",
        );
        let t: Vec<i64> = recs[2..]
            .iter()
            .map(|r| match r {
                Record::Frame(f) => f.t_ns,
                other => panic!("{other:?}"),
            })
            .collect();
        assert_eq!(t, [1_700_000_000_001_500_000, 1_700_000_000_003_500_000]);
    }

    #[test]
    fn bad_asc_lines_name_the_reason() {
        let recs = frames(
            "0.1 1 123 Rx d 8 01 02\n0.1 1 123 Rx d 2 0G 01\n0.1 1 800 Rx d 1 00\nabc 1 123 Rx d 0\n0.1 1 123 Sideways d 0\n0.1 CANFD 1 Rx 600 0 0 9 16 00\n",
        );
        let kinds: Vec<RejectKind> = recs
            .iter()
            .map(|r| match r {
                Record::Reject(r) => r.kind,
                other => panic!("{other:?}"),
            })
            .collect();
        assert_eq!(
            kinds,
            [
                RejectKind::DlcExceedsData,
                RejectKind::BadHex,
                RejectKind::IdTooWide,
                RejectKind::BadTimestamp,
                RejectKind::BadSyntax,
                RejectKind::BadLength
            ]
        );
    }
}

/// ASC header as can-utils' `log2asc` writes it (`base hex`, absolute timestamps).
pub fn format_header(start_unix_ns: i64, out: &mut String) {
    use std::fmt::Write;
    let secs = start_unix_ns.div_euclid(1_000_000_000);
    let days = secs.div_euclid(86_400);
    let sod = secs.rem_euclid(86_400);
    let (y, m, d) = civil_from_days(days);
    const MONTHS: [&str; 12] = [
        "Jan", "Feb", "Mar", "Apr", "May", "Jun", "Jul", "Aug", "Sep", "Oct", "Nov", "Dec",
    ];
    const WEEKDAYS: [&str; 7] = ["Thu", "Fri", "Sat", "Sun", "Mon", "Tue", "Wed"];
    let wd = WEEKDAYS[days.rem_euclid(7) as usize];
    let _ = writeln!(
        out,
        "date {wd} {} {d} {:02}:{:02}:{:02} {y}",
        MONTHS[(m - 1) as usize],
        sod / 3600,
        sod % 3600 / 60,
        sod % 60
    );
    out.push_str("base hex  timestamps absolute\nno internal events logged\n");
}

/// One frame as an ASC line, time relative to the header's start; `channel` is 1-based.
pub fn format_line(frame: &CanFrame, t_rel_ns: i64, channel: u32, out: &mut String) {
    use std::fmt::Write;
    let secs = t_rel_ns.div_euclid(1_000_000_000);
    let us = t_rel_ns.rem_euclid(1_000_000_000) / 1000;
    let id = if frame.extended {
        format!("{:X}x", frame.id)
    } else {
        format!("{:X}", frame.id)
    };
    if frame.fd {
        let _ = write!(
            out,
            "{secs:4}.{us:06} CANFD {channel:3} Rx {id:>11} {} {} {:x} {}",
            frame.brs as u8, frame.esi as u8, frame.dlc, frame.len
        );
    } else if frame.remote {
        let _ = write!(
            out,
            "{secs:4}.{us:06} {channel}  {id:<15} Rx   r {:x}",
            frame.dlc
        );
    } else {
        let _ = write!(
            out,
            "{secs:4}.{us:06} {channel}  {id:<15} Rx   d {:x}",
            frame.dlc
        );
    }
    if !frame.remote {
        for b in frame.payload() {
            let _ = write!(out, " {b:02X}");
        }
    }
    out.push('\n');
}

/// Inverse of `days_from_civil` (H. Hinnant's algorithm).
fn civil_from_days(z: i64) -> (i64, i64, i64) {
    let z = z + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let y = yoe + era * 400;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    (if m <= 2 { y + 1 } else { y }, m, d)
}

#[cfg(test)]
mod writer_tests {
    use super::*;

    #[test]
    fn written_asc_reads_back() {
        let mut text = String::new();
        format_header(1_700_000_000_000_000_000, &mut text);
        assert!(
            text.starts_with("date Tue Nov 14 22:13:20 2023\n"),
            "{text}"
        );
        let mut f = CanFrame::new(0, 0);
        f.id = 0x0d00_0000;
        f.extended = true;
        f.len = 3;
        f.dlc = 3;
        f.data[..3].copy_from_slice(&[1, 0xAB, 0xFF]);
        format_line(&f, 1_500_000, 1, &mut text);
        let mut fd = CanFrame::new(0, 0);
        fd.id = 0x600;
        fd.fd = true;
        fd.len = 12;
        fd.dlc = 9;
        format_line(&fd, 2_000_000, 2, &mut text);
        let mut p = AscParser::default();
        let mut buses = BusNames::default();
        let recs: Vec<Record> = text
            .lines()
            .enumerate()
            .map(|(i, l)| p.parse_line(l.as_bytes(), i as u64 + 1, &mut buses))
            .collect();
        let Record::Frame(g) = &recs[3] else {
            panic!("{:?}", recs[3])
        };
        assert_eq!(
            (g.id, g.extended, g.payload(), g.t_ns),
            (f.id, true, f.payload(), 1_700_000_000_001_500_000)
        );
        let Record::Frame(h) = &recs[4] else {
            panic!("{:?}", recs[4])
        };
        assert!(h.fd && h.len == 12);
    }
}

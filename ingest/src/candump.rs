//! `candump -l` log lines: `(1700000000.000866) can0 123#DEADBEEF`.
//!
//! Classic `ID#DATA` (3 hex digits standard, 8 extended), remote `ID#R[len]`, classic with a
//! raw DLC above 8 `ID#DATA_D`, CAN FD `ID##<flags nibble><data>`, error frames (ids with
//! `CAN_ERR_FLAG`, 0x20000000, set). Written as can-utils' `lib.c` writes them.

use crate::frame::{dlc_for_len, BusNames, CanFrame, MAX_DATA};
use crate::record::{Reject, RejectKind};
use crate::text::{
    decode_hex_8_bytes, decode_hex_bytes, hex_nibble, newline_from, next_field, parse_hex_u32,
    parse_seconds_ns,
};

const CAN_ERR_FLAG: u32 = 0x2000_0000;
const CANFD_BRS: u8 = 0x01;
const CANFD_ESI: u8 = 0x02;

/// Parses one non-blank line (without its line terminator).
#[inline]
pub fn parse_line(line: &[u8], lineno: u64, buses: &mut BusNames) -> Result<CanFrame, Reject> {
    match parse_common(line, lineno, buses) {
        Some(f) => Ok(f),
        None => parse_line_general(line, lineno, buses),
    }
}

/// The line as `candump -l` writes nearly every one, `(SECS.FRAC) IFACE ID#HEX` or
/// `ID##<flags>HEX` with single spaces, read in one pass without splitting fields; `None` for
/// anything else (remote and error frames, a raw DLC, '.' separators, other spacing, any
/// fault), which [`parse_line_general`] reads or rejects. Where this gives a frame, the
/// general parser gives the same frame and interns the same bus (a test and the fuzz target
/// check it); it interns only on success, so a line it gives up on leaves `buses` as it was.
#[inline]
fn parse_common(line: &[u8], lineno: u64, buses: &mut BusNames) -> Option<CanFrame> {
    let rest = line.strip_prefix(b"(")?;
    let close = memchr::memchr(b')', rest)?;
    let t_ns = parse_unsigned_seconds_ns(&rest[..close])?;
    let rest = rest[close + 1..].strip_prefix(b" ")?;
    let end = memchr::memchr2(b' ', b'\t', rest)?;
    if end == 0 || rest[end] != b' ' {
        return None;
    }
    let (iface, body) = (&rest[..end], &rest[end + 1..]);
    let mut frame = CanFrame::new(t_ns, lineno);
    let n = common_body(body, &mut frame)?;
    frame.len = n as u8;
    frame.bus = buses.intern(iface);
    Some(frame)
}

/// The common form's body, `ID#HEX` or `ID##<flags>HEX`, into `frame`: the payload's length.
/// Every byte is read as a hex digit or a '#', so a body with a space or tab in it (a
/// direction marker, another field) is `None`. A call of its own, with the hex decoding
/// inlined in it: inlined into the line reader, the compiler's choices moved with unrelated
/// code, the hex decoding sometimes left a call (benches/README.md).
#[inline(never)]
fn common_body(body: &[u8], frame: &mut CanFrame) -> Option<usize> {
    let data = if body.get(3) == Some(&b'#') {
        let id = hex_digits(&body[..3])?;
        if id > 0x7ff {
            return None;
        }
        frame.id = id;
        &body[4..]
    } else if body.get(8) == Some(&b'#') {
        let id = hex_digits(&body[..8])?;
        // error frames (CAN_ERR_FLAG) and ids wider than 29 bits: the general parser
        if id > 0x1fff_ffff {
            return None;
        }
        frame.id = id;
        frame.extended = true;
        &body[9..]
    } else {
        return None;
    };
    if let Some(fd) = data.strip_prefix(b"#") {
        let (&flags, payload) = fd.split_first()?;
        let flags = hex_nibble(flags)?;
        frame.fd = true;
        frame.brs = flags & CANFD_BRS != 0;
        frame.esi = flags & CANFD_ESI != 0;
        let n = decode_hex_bytes(payload, &mut frame.data)?;
        frame.dlc = dlc_for_len(n)?;
        Some(n)
    } else {
        let n = match <&[u8; 16]>::try_from(data) {
            Ok(digits) => {
                frame.data[..8].copy_from_slice(&decode_hex_8_bytes(digits)?);
                8
            }
            Err(_) => decode_hex_bytes(data, &mut frame.data[..8])?,
        };
        frame.dlc = n as u8;
        Some(n)
    }
}

/// The line of a candump log held whole that starts at `at`, read in one pass where it is
/// the common form [`parse_common`] reads (its terminator, `\n` or `\r\n`, consumed too):
/// the frame and where the next line starts. `None` for any other line, which the caller
/// reads as a line on its own: where this gives a frame, that gives the same frame and
/// interns the same bus (a test and the fuzz target check it). The timestamp and interface
/// are read as they are scanned, and one search finds the line's end from the body on:
/// not a search for the line's end, then for its ')' and its spaces, then the fields read
/// again.
#[inline]
pub fn parse_common_at(
    bytes: &[u8],
    at: usize,
    lineno: u64,
    buses: &mut BusNames,
) -> Option<(CanFrame, usize)> {
    let mut frame = CanFrame::new(0, lineno);
    let next = parse_common_into(bytes, at, lineno, buses, &mut frame)?;
    Some((frame, next))
}

/// [`parse_common_at`] into a frame the caller keeps (a record reused line after line): a
/// frame returned was copied twice on its way to the sink, and its bytes, just written, read
/// back in wider words than were stored (store-forwarding stalls, benches/README.md). Where
/// this gives `None`, `frame` holds nothing of use.
#[inline]
pub fn parse_common_into(
    bytes: &[u8],
    at: usize,
    lineno: u64,
    buses: &mut BusNames,
    frame: &mut CanFrame,
) -> Option<usize> {
    let line = &bytes[at..];
    if line.first() != Some(&b'(') {
        return None;
    }
    let (t_ns, mut i) = match fixed_timestamp(line) {
        Some(t) => (t?, 20),
        None => general_timestamp(line)?,
    };
    // `IFACE `: up to the first space; a tab first, or the line's end, is another form. A bus
    // met before, where the line spells it, needs no scan (nor a lookup).
    let iface = i;
    let known = buses.known_then_space(&line[i..]);
    if let Some((_, n)) = known {
        i += n;
    } else {
        loop {
            match line.get(i)? {
                b' ' => break,
                b'\t' | b'\n' => return None,
                _ => i += 1,
            }
        }
        if i == iface {
            return None;
        }
    }
    let (iface, body) = (&line[iface..i], i + 1);
    let (end, next) = match newline_from(line, body) {
        Some(nl) => (if line[nl - 1] == b'\r' { nl - 1 } else { nl }, nl + 1),
        None => (line.len(), line.len()),
    };
    *frame = CanFrame::new(t_ns, lineno);
    let n = common_body(&line[body..end], frame)?;
    frame.len = n as u8;
    frame.bus = match known {
        Some((bus, _)) => bus,
        None => buses.intern(iface),
    };
    Some(at + next)
}

/// `(SECS.FRAC) ` as `candump -l` prints it, `(%010lu.%06lu) `: the time and that it ends at
/// byte 20, sixteen digits read eight at a time; `Some(None)` where the form is right but
/// the time overflows, `None` where it is another form (read by [`general_timestamp`]).
#[inline]
fn fixed_timestamp(line: &[u8]) -> Option<Option<i64>> {
    let head: &[u8; 20] = line.get(..20)?.try_into().ok()?;
    if head[11] != b'.' || head[18] != b')' || head[19] != b' ' {
        return None;
    }
    let word = |at: usize| u64::from_le_bytes(head[at..at + 8].try_into().expect("8 bytes"));
    // digits 3..=10 of the seconds; the fraction's six with two zeros after them
    let (secs_low, frac) = (word(3), (word(12) & 0xffff_ffff_ffff) | 0x3030 << 48);
    let (d1, d2) = (head[1].wrapping_sub(b'0'), head[2].wrapping_sub(b'0'));
    if d1 > 9 || d2 > 9 || !eight_digits(secs_low) || !eight_digits(frac) {
        return None;
    }
    let secs = (u64::from(d1) * 10 + u64::from(d2)) * 100_000_000 + value_of_eight(secs_low);
    // the fraction's eight digits are its microseconds times 100
    let ns = value_of_eight(frac) as i64 * 10;
    Some(
        (secs as i64)
            .checked_mul(1_000_000_000)
            .and_then(|t| t.checked_add(ns)),
    )
}

/// `(SECS.FRAC) ` in any other spelling `parse_unsigned_seconds_ns` reads (fewer or more
/// fraction digits, a shorter seconds field): the time and where the interface starts.
#[inline]
fn general_timestamp(line: &[u8]) -> Option<(i64, usize)> {
    let digit = |i: usize| {
        line.get(i)
            .map(|b| b.wrapping_sub(b'0'))
            .filter(|d| *d <= 9)
    };
    let mut i = 1;
    let mut secs = 0i64;
    while let Some(d) = digit(i) {
        if i > 10 {
            return None;
        }
        secs = secs * 10 + d as i64;
        i += 1;
    }
    if i == 1 || line.get(i) != Some(&b'.') {
        return None;
    }
    i += 1;
    let frac = i;
    let mut ns = 0i64;
    while let Some(d) = digit(i) {
        if i - frac < 9 {
            ns = ns * 10 + d as i64;
        }
        i += 1;
    }
    ns *= POW10[9 - (i - frac).min(9)];
    if line.get(i) != Some(&b')') || line.get(i + 1) != Some(&b' ') {
        return None;
    }
    let t_ns = secs.checked_mul(1_000_000_000)?.checked_add(ns)?;
    Some((t_ns, i + 2))
}

/// Whether all eight bytes of `w` are ASCII digits: each is 0x30..=0x3f, and still is
/// with 6 added (no byte can carry into the next once the first test holds).
#[inline]
fn eight_digits(w: u64) -> bool {
    const HIGH: u64 = 0xf0f0_f0f0_f0f0_f0f0;
    const ZEROS: u64 = 0x3030_3030_3030_3030;
    w & HIGH == ZEROS && (w + 0x0606_0606_0606_0606) & HIGH == ZEROS
}

/// Eight ASCII digits, the first in the lowest byte, as the number they spell: pairs, then
/// fours, then the eight, by three multiplications (the digits checked by [`eight_digits`]).
#[inline]
fn value_of_eight(w: u64) -> u64 {
    let v = w - 0x3030_3030_3030_3030;
    // each 16-bit lane's low byte: ten times its first digit plus its second
    let v = (v * 10 + (v >> 8)) & 0x00ff_00ff_00ff_00ff;
    // each 32-bit lane: its four digits
    let v = (v.wrapping_mul((100 << 16) + 1) >> 16) & 0x0000_ffff_0000_ffff;
    // the eight
    v.wrapping_mul((10_000 << 32) + 1) >> 32
}

/// Hex digits (at most 8) to an integer, `None` if one is not a digit.
#[inline]
fn hex_digits(s: &[u8]) -> Option<u32> {
    let mut v = 0u32;
    let mut seen = 0u8;
    for &b in s {
        let d = crate::text::hex_value(b);
        seen |= d;
        v = (v << 4) | (d & 0x0f) as u32;
    }
    (seen & 0xf0 == 0).then_some(v)
}

/// `SECONDS.FRACTION` without a sign, as [`parse_seconds_ns`] reads it (at most 9 fraction
/// digits kept, more truncated), or `None` where that is not the form.
#[inline]
fn parse_unsigned_seconds_ns(s: &[u8]) -> Option<i64> {
    let dot = memchr::memchr(b'.', s)?;
    let (int, frac) = (&s[..dot], &s[dot + 1..]);
    if int.is_empty() || int.len() > 10 {
        return None;
    }
    let mut secs = 0i64;
    for &b in int {
        let d = b.wrapping_sub(b'0');
        if d > 9 {
            return None;
        }
        secs = secs * 10 + d as i64;
    }
    let mut ns = 0i64;
    for (k, &b) in frac.iter().enumerate() {
        let d = b.wrapping_sub(b'0');
        if d > 9 {
            return None;
        }
        if k < 9 {
            ns = ns * 10 + d as i64;
        }
    }
    ns *= POW10[9 - frac.len().min(9)];
    secs.checked_mul(1_000_000_000)?.checked_add(ns)
}

const POW10: [i64; 10] = [
    1,
    10,
    100,
    1_000,
    10_000,
    100_000,
    1_000_000,
    10_000_000,
    100_000_000,
    1_000_000_000,
];

/// [`parse_line`] without its fast path: every syntax candump reads, and the reason for every
/// reject. Public for the fuzz target, which checks that both give the same.
pub fn parse_line_general(
    line: &[u8],
    lineno: u64,
    buses: &mut BusNames,
) -> Result<CanFrame, Reject> {
    let reject = |kind, detail: &str| Reject::new(lineno, kind, detail, line);

    let rest = line.strip_prefix(b"(").ok_or_else(|| {
        reject(
            RejectKind::BadSyntax,
            "expected '(seconds.fraction)' at line start",
        )
    })?;
    let close = rest
        .iter()
        .position(|&b| b == b')')
        .ok_or_else(|| reject(RejectKind::BadTimestamp, "timestamp has no closing ')'"))?;
    let t_ns = parse_seconds_ns(&rest[..close]).ok_or_else(|| {
        reject(
            RejectKind::BadTimestamp,
            "timestamp is not 'seconds.fraction'",
        )
    })?;
    let rest = &rest[close + 1..];

    let mut at = 0;
    let mut parts = std::iter::from_fn(|| next_field(rest, &mut at));
    let iface = parts.next().ok_or_else(|| {
        reject(
            RejectKind::BadSyntax,
            "expected interface name after timestamp",
        )
    })?;
    let body = parts
        .next()
        .ok_or_else(|| reject(RejectKind::BadSyntax, "expected 'ID#DATA' after interface"))?;
    // candump -l may append ' R'/' T' direction markers (-x); anything else is unexpected.
    if let Some(extra) = parts.next() {
        if !(extra == b"R" || extra == b"T") || parts.next().is_some() {
            return Err(reject(
                RejectKind::BadSyntax,
                "unexpected text after 'ID#DATA'",
            ));
        }
    }

    let hash = body
        .iter()
        .position(|&b| b == b'#')
        .ok_or_else(|| reject(RejectKind::BadSyntax, "expected '#' between id and data"))?;
    let id_text = &body[..hash];
    let mut frame = CanFrame::new(t_ns, lineno);
    let raw_id = parse_hex_u32(id_text).ok_or_else(|| {
        if id_text.len() > 8 {
            reject(RejectKind::IdTooWide, "id has more than 8 hex digits")
        } else {
            reject(RejectKind::BadId, "id is not hex")
        }
    })?;
    match id_text.len() {
        3 => {
            if raw_id > 0x7ff {
                return Err(reject(RejectKind::IdTooWide, "standard id above 0x7FF"));
            }
            frame.id = raw_id;
        }
        8 => {
            if raw_id & CAN_ERR_FLAG != 0 && raw_id & !0x3fff_ffff == 0 {
                frame.error = true;
                frame.id = raw_id & 0x1fff_ffff;
            } else if raw_id > 0x1fff_ffff {
                return Err(reject(RejectKind::IdTooWide, "id wider than 29 bits"));
            } else {
                frame.id = raw_id;
            }
            frame.extended = true;
        }
        _ => {
            return Err(reject(
                RejectKind::BadId,
                "id must have 3 (standard) or 8 (extended) hex digits",
            ))
        }
    }
    frame.bus = buses.intern(iface);

    let mut data = &body[hash + 1..];
    if let Some(fd) = data.strip_prefix(b"#") {
        let (&flags, payload) = fd.split_first().ok_or_else(|| {
            reject(
                RejectKind::BadSyntax,
                "CAN FD frame needs a flags nibble after '##'",
            )
        })?;
        let flags = hex_nibble(flags)
            .ok_or_else(|| reject(RejectKind::BadHex, "CAN FD flags are not a hex nibble"))?;
        frame.fd = true;
        frame.brs = flags & CANFD_BRS != 0;
        frame.esi = flags & CANFD_ESI != 0;
        data = payload;
    } else if let Some(rtr) = data.strip_prefix(b"R") {
        frame.remote = true;
        frame.dlc = match rtr {
            [] => 0,
            [d] if d.is_ascii_digit() && *d <= b'8' => d - b'0',
            _ => {
                return Err(reject(
                    RejectKind::BadLength,
                    "remote frame length must be one digit 0-8",
                ))
            }
        };
        return Ok(frame);
    }

    // Classic frames may carry a raw DLC 9..15 after '_' (len8_dlc).
    let mut raw_dlc = None;
    if !frame.fd {
        if let Some(p) = data.iter().position(|&b| b == b'_') {
            let d = &data[p + 1..];
            raw_dlc = match d {
                [c] => hex_nibble(*c).filter(|&v| v > 8),
                _ => None,
            };
            if raw_dlc.is_none() {
                return Err(reject(
                    RejectKind::BadLength,
                    "'_' must be followed by one DLC nibble 9-F",
                ));
            }
            data = &data[..p];
        }
    }
    let max = if frame.fd { MAX_DATA } else { 8 };
    let n = match decode_hex_bytes(data, &mut frame.data[..max]) {
        Some(n) => n,
        None => {
            // Not plain hex that fits: '.' separators, or a fault to name.
            frame.data = [0; MAX_DATA];
            payload_with_separators(data, &mut frame.data[..max])
                .map_err(|(kind, detail)| reject(kind, detail))?
        }
    };
    if raw_dlc.is_some() && n != 8 {
        return Err(reject(
            RejectKind::BadLength,
            "a raw DLC above 8 needs 8 data bytes",
        ));
    }
    frame.len = n as u8;
    frame.dlc = match raw_dlc {
        Some(d) => d,
        None => dlc_for_len(n).ok_or_else(|| {
            reject(
                RejectKind::BadLength,
                "CAN FD payload length is not 0-8, 12, 16, 20, 24, 32, 48 or 64",
            )
        })?,
    };
    Ok(frame)
}

/// A payload that may carry '.' separators (canplayer's input syntax allows them), byte by
/// byte, with the first fault found.
fn payload_with_separators(
    data: &[u8],
    out: &mut [u8],
) -> Result<usize, (RejectKind, &'static str)> {
    let mut n = 0usize;
    let mut hi: Option<u8> = None;
    for &b in data {
        if b == b'.' {
            continue;
        }
        let v = hex_nibble(b).ok_or((RejectKind::BadHex, "data is not hex"))?;
        match hi.take() {
            None => hi = Some(v),
            Some(h) => {
                if n == out.len() {
                    return Err((
                        RejectKind::BadLength,
                        "payload longer than the frame type allows",
                    ));
                }
                out[n] = (h << 4) | v;
                n += 1;
            }
        }
    }
    if hi.is_some() {
        return Err((
            RejectKind::OddNibbles,
            "data has an odd number of hex digits",
        ));
    }
    Ok(n)
}

/// Writes a frame as a `candump -l` line (the inverse of [`parse_line`]).
pub fn format_line(frame: &CanFrame, iface: &str, out: &mut String) {
    use std::fmt::Write;
    let secs = frame.t_ns.div_euclid(1_000_000_000);
    let us = frame.t_ns.rem_euclid(1_000_000_000) / 1000;
    let _ = write!(out, "({secs}.{us:06}) {iface} ");
    if frame.error {
        let _ = write!(out, "{:08X}", frame.id | CAN_ERR_FLAG);
    } else if frame.extended {
        let _ = write!(out, "{:08X}", frame.id);
    } else {
        let _ = write!(out, "{:03X}", frame.id);
    }
    out.push('#');
    if frame.remote {
        out.push('R');
        if frame.dlc > 0 {
            let _ = write!(out, "{}", frame.dlc);
        }
    } else {
        if frame.fd {
            let flags = ((frame.brs as u8) * CANFD_BRS) | ((frame.esi as u8) * CANFD_ESI);
            let _ = write!(out, "#{flags:X}");
        }
        for b in frame.payload() {
            let _ = write!(out, "{b:02X}");
        }
        if !frame.fd && frame.dlc > 8 {
            let _ = write!(out, "_{:X}", frame.dlc);
        }
    }
    out.push('\n');
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(s: &str) -> Result<CanFrame, Reject> {
        parse_line(s.as_bytes(), 1, &mut BusNames::default())
    }

    #[test]
    fn classic_extended_remote_fd_error() {
        let f = parse("(1700000000.000866) can0 123#DEADBEEF").unwrap();
        assert_eq!(
            (f.t_ns, f.id, f.extended, f.len, f.dlc),
            (1_700_000_000_000_866_000, 0x123, false, 4, 4)
        );
        assert_eq!(f.payload(), &[0xde, 0xad, 0xbe, 0xef]);
        let f = parse("(1.0) can0 0D000000#F0F8").unwrap();
        assert!(f.extended && f.id == 0x0d00_0000);
        let f = parse("(1.0) can0 281#R").unwrap();
        assert!(f.remote && f.len == 0);
        let f = parse("(1.0) can0 281#R5").unwrap();
        assert_eq!(f.dlc, 5);
        let f = parse("(1.0) can1 600##30102030405060708090A0B0C").unwrap();
        assert!(f.fd && f.brs && f.esi && f.len == 12 && f.dlc == 9);
        let f = parse("(1.0) can0 20000004#0004000000000000").unwrap();
        assert!(f.error && f.id == 4);
        let f = parse("(1.0) can0 123#1122334455667788_C").unwrap();
        assert_eq!((f.len, f.dlc), (8, 12));
    }

    #[test]
    fn bad_lines_are_rejected_with_a_reason() {
        let cases = [
            ("garbage", RejectKind::BadSyntax),
            ("(1700000000.5) can0 12#00", RejectKind::BadId),
            ("(1700000000.5) can0 123#XYZ0", RejectKind::BadHex),
            ("(1700000000.6) can0 280#0102030", RejectKind::OddNibbles),
            ("(abc) can0 280#00", RejectKind::BadTimestamp),
            ("(1.0) can0 GHI#00", RejectKind::BadId),
            ("(1.0) can0 800#00", RejectKind::IdTooWide),
            ("(1.0) can0 40000000#00", RejectKind::IdTooWide),
            ("(1.0) can0 123456789#00", RejectKind::IdTooWide),
            ("(1.0) can0 123#112233445566778899", RejectKind::BadLength),
            ("(1.0) can1 600##0010203040506070809", RejectKind::BadLength),
            ("(1.0) can0", RejectKind::BadSyntax),
            ("(1.0", RejectKind::BadTimestamp),
            ("(1.0) can0 123", RejectKind::BadSyntax),
        ];
        for (line, kind) in cases {
            assert_eq!(parse(line).unwrap_err().kind, kind, "{line}");
        }
    }

    #[test]
    fn the_fast_path_reads_as_the_general_parser_reads() {
        // Lines near the common form, each cut and with one byte changed at every position: the
        // fast path must give the same frame or reject, and leave the same buses.
        let seeds = [
            "(1700000000.000866) can0 123#DEADBEEF",
            "(1700000000.000866) vcan12 0D000000#F0F8CF43FDB8B294",
            "(1.0) can1 600##30102030405060708090A0B0C",
            "(1.0) can1 600##1",
            "(12.1234567891) can0 7FF#",
            "(9999999999.999999) can0 1FFFFFFF#00",
            "(9000000000.5) can0 123#00",
            "(0.000001) can0 123#1122334455667788",
            "(1.0) can0 20000004#0004000000000000",
            "(1.0) can0 123#1122334455667788_C",
            "(1.0) can0 281#R5",
            "(1.0) can0 123#11.22",
        ];
        // ':' and '/' border the digits, 0x3a and 0x2f
        let swaps = b" \t#.R_()-0aFgG9\xff:/\r\n";
        let mut lines: Vec<Vec<u8>> = Vec::new();
        for seed in seeds {
            let s = seed.as_bytes();
            for cut in 0..=s.len() {
                lines.push(s[..cut].to_vec());
            }
            for i in 0..s.len() {
                for &c in swaps {
                    let mut v = s.to_vec();
                    v[i] = c;
                    lines.push(v.clone());
                    v.insert(i, c);
                    lines.push(v);
                }
                let mut v = s.to_vec();
                v.remove(i);
                lines.push(v);
            }
        }
        let (mut fast_buses, mut general_buses) = (BusNames::default(), BusNames::default());
        let (mut fast_frames, mut whole_frames) = (0, 0);
        // One frame read into line after line, as the log reader does: nothing of an
        // earlier line's (a longer payload, its flags) is left in it.
        let mut reused = CanFrame::new(0, 0);
        for (i, line) in lines.iter().enumerate() {
            let lineno = i as u64 + 1;
            let fast = parse_common(line, lineno, &mut fast_buses.clone());
            let got = parse_line(line, lineno, &mut fast_buses);
            let want = parse_line_general(line, lineno, &mut general_buses);
            assert_eq!(got, want, "{}", String::from_utf8_lossy(line));
            assert_eq!(fast_buses.names(), general_buses.names());
            if let Some(f) = fast {
                assert_eq!(Ok(f), want);
                fast_frames += 1;
            }
            // the one-pass reader of a log held whole, the line ended every way
            // (a line with a swapped-in `\n` is two lines there)
            for end in [&b""[..], b"\n", b"\r\n"] {
                if line.contains(&b'\n') {
                    break;
                }
                let mut whole = line.clone();
                whole.extend_from_slice(end);
                let mut buses = general_buses.clone();
                let mut into_buses = general_buses.clone();
                let into = parse_common_into(&whole, 0, lineno, &mut into_buses, &mut reused);
                if let Some((f, next)) = parse_common_at(&whole, 0, lineno, &mut buses) {
                    assert_eq!(Ok(f), want, "{}", String::from_utf8_lossy(&whole));
                    assert_eq!(next, whole.len());
                    assert_eq!(buses.names(), general_buses.names());
                    assert_eq!(into, Some(next));
                    assert_eq!(Ok(reused), want, "{}", String::from_utf8_lossy(&whole));
                    assert_eq!(into_buses.names(), general_buses.names());
                    whole_frames += 1;
                } else {
                    assert_eq!(into, None);
                }
            }
        }
        assert!(whole_frames > 900, "{whole_frames} lines read in one pass");
        assert!(fast_frames > 300, "{fast_frames} lines took the fast path");
    }

    #[test]
    fn format_is_the_inverse_of_parse() {
        let mut buses = BusNames::default();
        for line in [
            "(1700000000.000866) can0 123#DEADBEEF\n",
            "(1700000000.100000) can0 0D000000#F0F8CF43FDB8B294\n",
            "(1700000000.200000) can0 281#R\n",
            "(1700000000.300000) can1 600##1000102030405060708090A0B\n",
            "(1700000000.400000) can0 20000004#0004000000000000\n",
        ] {
            let f = parse_line(line.trim_end().as_bytes(), 1, &mut buses).unwrap();
            let mut out = String::new();
            format_line(&f, buses.name(f.bus), &mut out);
            assert_eq!(out, line);
        }
    }
}

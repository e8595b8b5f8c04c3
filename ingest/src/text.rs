//! Byte-level helpers shared by the text log readers (no allocation on the hot path).

#[inline]
pub fn hex_nibble(b: u8) -> Option<u8> {
    match b {
        b'0'..=b'9' => Some(b - b'0'),
        b'a'..=b'f' => Some(b - b'a' + 10),
        b'A'..=b'F' => Some(b - b'A' + 10),
        _ => None,
    }
}

/// Hex digits to an integer; `None` on an empty field, a non-hex digit or overflow past 32 bits.
pub fn parse_hex_u32(s: &[u8]) -> Option<u32> {
    if s.is_empty() || s.len() > 8 {
        return None;
    }
    let mut v = 0u32;
    for &b in s {
        v = (v << 4) | hex_nibble(b)? as u32;
    }
    Some(v)
}

pub fn parse_dec_u32(s: &[u8]) -> Option<u32> {
    if s.is_empty() || s.len() > 10 {
        return None;
    }
    let mut v = 0u64;
    for &b in s {
        if !b.is_ascii_digit() {
            return None;
        }
        v = v * 10 + (b - b'0') as u64;
    }
    u32::try_from(v).ok()
}

/// `SECONDS[.FRACTION]` to nanoseconds, exactly (no float rounding); at most 9 fraction digits
/// are kept, more are truncated.
pub fn parse_seconds_ns(s: &[u8]) -> Option<i64> {
    let (neg, s) = match s.first() {
        Some(b'-') => (true, &s[1..]),
        _ => (false, s),
    };
    let (int, frac) = match s.iter().position(|&b| b == b'.') {
        Some(p) => (&s[..p], &s[p + 1..]),
        None => (s, &s[s.len()..]),
    };
    // Ten integer digits reach the year 2286 in ns as i64; more overflow.
    if int.is_empty() || int.len() > 10 {
        return None;
    }
    let mut secs = 0i64;
    for &b in int {
        if !b.is_ascii_digit() {
            return None;
        }
        secs = secs * 10 + (b - b'0') as i64;
    }
    let mut ns = 0i64;
    let mut scale = 100_000_000i64;
    for &b in frac {
        if !b.is_ascii_digit() {
            return None;
        }
        ns += (b - b'0') as i64 * scale;
        scale /= 10;
    }
    let v = secs.checked_mul(1_000_000_000)?.checked_add(ns)?;
    Some(if neg { -v } else { v })
}

/// Splits on ASCII spaces and tabs, skipping empty fields.
pub fn fields(line: &[u8]) -> impl Iterator<Item = &[u8]> {
    line.split(|&b| b == b' ' || b == b'\t')
        .filter(|f| !f.is_empty())
}

/// Strips trailing `\r`, `\n`, spaces and tabs.
pub fn trim_end(mut line: &[u8]) -> &[u8] {
    while let [rest @ .., b'\r' | b'\n' | b' ' | b'\t'] = line {
        line = rest;
    }
    line
}

pub fn trim_start(mut line: &[u8]) -> &[u8] {
    while let [b' ' | b'\t', rest @ ..] = line {
        line = rest;
    }
    line
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seconds_parse_exactly() {
        assert_eq!(
            parse_seconds_ns(b"1700000000.000866"),
            Some(1_700_000_000_000_866_000)
        );
        assert_eq!(parse_seconds_ns(b"0.5"), Some(500_000_000));
        assert_eq!(parse_seconds_ns(b"12"), Some(12_000_000_000));
        assert_eq!(parse_seconds_ns(b"-1.25"), Some(-1_250_000_000));
        assert_eq!(parse_seconds_ns(b"1.2x"), None);
        assert_eq!(parse_seconds_ns(b".5"), None);
        // found by fuzzing: overflow on long integer parts
        assert_eq!(parse_seconds_ns(b"999999999999.5"), None);
        assert_eq!(parse_seconds_ns(b"9999999999.9"), None);
        assert_eq!(
            parse_seconds_ns(b"9000000000.5"),
            Some(9_000_000_000_500_000_000)
        );
    }

    #[test]
    fn hex_ids() {
        assert_eq!(parse_hex_u32(b"1aF"), Some(0x1af));
        assert_eq!(parse_hex_u32(b"123456789"), None);
        assert_eq!(parse_hex_u32(b"12G"), None);
        assert_eq!(parse_dec_u32(b"4294967296"), None);
    }
}

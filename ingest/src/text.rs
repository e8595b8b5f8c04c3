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

/// Calls `line(text)` for every line of `reader` (terminator stripped by the caller), in order,
/// with the running count of bytes read. Reads 4 MiB blocks and hands out slices of them: no
/// per-line copy, and only a line split by a block boundary moves.
pub fn for_each_line<E>(
    mut reader: impl std::io::Read,
    mut line: impl FnMut(&[u8], u64) -> Result<(), E>,
    io_error: impl Fn(std::io::Error) -> E,
) -> Result<u64, E> {
    const BLOCK: usize = 4 << 20;
    let mut buf = vec![0u8; BLOCK];
    let (mut filled, mut bytes) = (0usize, 0u64);
    loop {
        if filled == buf.len() {
            // one line longer than the buffer: grow rather than split it
            buf.resize(buf.len() * 2, 0);
        }
        let n = match reader.read(&mut buf[filled..]) {
            Ok(n) => n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
            Err(e) => return Err(io_error(e)),
        };
        if n == 0 {
            if filled > 0 {
                bytes += filled as u64;
                line(&buf[..filled], bytes)?;
            }
            return Ok(bytes);
        }
        filled += n;
        let mut start = 0;
        while let Some(p) = memchr::memchr(b'\n', &buf[start..filled]) {
            let end = start + p + 1;
            bytes += (end - start) as u64;
            line(&buf[start..end], bytes)?;
            start = end;
        }
        buf.copy_within(start..filled, 0);
        filled -= start;
    }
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

    /// A reader that returns at most `chunk` bytes a call, so lines straddle the reads.
    struct Trickle<'a> {
        data: &'a [u8],
        chunk: usize,
    }

    impl std::io::Read for Trickle<'_> {
        fn read(&mut self, out: &mut [u8]) -> std::io::Result<usize> {
            let n = self.chunk.min(out.len()).min(self.data.len());
            out[..n].copy_from_slice(&self.data[..n]);
            self.data = &self.data[n..];
            Ok(n)
        }
    }

    #[test]
    fn lines_come_out_whole_and_in_order_whatever_the_reads() {
        let text = b"a 1\n\nbb 22\r\nlast without newline";
        for chunk in [1, 2, 3, 7, 1 << 20] {
            let mut got: Vec<(Vec<u8>, u64)> = Vec::new();
            let total = for_each_line(
                Trickle { data: text, chunk },
                |l, b| {
                    got.push((l.to_vec(), b));
                    Ok::<(), std::io::Error>(())
                },
                |e| e,
            )
            .unwrap();
            assert_eq!(total, text.len() as u64);
            let lines: Vec<&[u8]> = got.iter().map(|(l, _)| l.as_slice()).collect();
            assert_eq!(
                lines,
                [&b"a 1\n"[..], b"\n", b"bb 22\r\n", b"last without newline"],
                "chunk {chunk}"
            );
            assert_eq!(got.last().unwrap().1, text.len() as u64);
        }
    }

    #[test]
    fn a_line_longer_than_a_block_comes_out_whole() {
        let mut text = vec![b'x'; 9 << 20];
        text.push(b'\n');
        text.extend_from_slice(b"next");
        let mut lens = Vec::new();
        for_each_line(
            &text[..],
            |l, _| {
                lens.push(l.len());
                Ok::<(), std::io::Error>(())
            },
            |e| e,
        )
        .unwrap();
        assert_eq!(lens, [(9 << 20) + 1, 4]);
    }

    #[test]
    fn hex_ids() {
        assert_eq!(parse_hex_u32(b"1aF"), Some(0x1af));
        assert_eq!(parse_hex_u32(b"123456789"), None);
        assert_eq!(parse_hex_u32(b"12G"), None);
        assert_eq!(parse_dec_u32(b"4294967296"), None);
    }
}

//! Byte-level helpers shared by the text log readers (no allocation on the hot path).

/// Each byte's value as a hex digit, or `NOT_HEX`.
static HEX_VALUE: [u8; 256] = {
    let mut t = [NOT_HEX; 256];
    let mut i = 0;
    while i < 10 {
        t[b'0' as usize + i] = i as u8;
        i += 1;
    }
    let mut i = 0;
    while i < 6 {
        t[b'a' as usize + i] = 10 + i as u8;
        t[b'A' as usize + i] = 10 + i as u8;
        i += 1;
    }
    t
};
const NOT_HEX: u8 = 0xff;

/// A byte's value as a hex digit, or a value above 0x0f where it is not one.
#[inline]
pub fn hex_value(b: u8) -> u8 {
    HEX_VALUE[b as usize]
}

#[inline]
pub fn hex_nibble(b: u8) -> Option<u8> {
    let v = HEX_VALUE[b as usize];
    (v != NOT_HEX).then_some(v)
}

/// An even run of hex digits into `out`, two digits a byte: the number of bytes, or `None`
/// if a byte is not a hex digit, the count is odd or `out` is too short (`out` may then hold
/// part of the bytes). The line readers' fast path; they explain a `None` with a slower pass.
#[inline]
pub fn decode_hex_bytes(hex: &[u8], out: &mut [u8]) -> Option<usize> {
    let n = hex.len() / 2;
    if hex.len() % 2 != 0 || n > out.len() {
        return None;
    }
    // Sixteen digits at a time by SSE2, then eight in a u64, the rest through the table.
    #[cfg(target_arch = "x86_64")]
    let (hex, out) = {
        let (sixteens, rest) = hex.split_at(hex.len() / 16 * 16);
        let (out16, out) = out.split_at_mut(sixteens.len() / 2);
        for (o, digits) in out16.chunks_exact_mut(8).zip(sixteens.chunks_exact(16)) {
            o.copy_from_slice(&hex16(digits.try_into().expect("16 digits"))?);
        }
        (rest, out)
    };
    let (wide, rest) = hex.split_at(hex.len() / 8 * 8);
    let (out_wide, out) = out.split_at_mut(wide.len() / 2);
    for (o, digits) in out_wide.chunks_exact_mut(4).zip(wide.chunks_exact(8)) {
        let v = hex8(u64::from_le_bytes(digits.try_into().expect("8 digits")))?;
        o.copy_from_slice(&v.to_le_bytes());
    }
    let mut seen = 0u8;
    for (o, pair) in out.iter_mut().zip(rest.chunks_exact(2)) {
        let (hi, lo) = (HEX_VALUE[pair[0] as usize], HEX_VALUE[pair[1] as usize]);
        // A digit is at most 0x0f: any high bit marks a byte that is not one.
        seen |= hi | lo;
        *o = (hi << 4) | (lo & 0x0f);
    }
    (seen & 0xf0 == 0).then_some(n)
}

/// Exactly sixteen hex digits to their eight bytes, as [`decode_hex_bytes`] reads them: a
/// classic frame's full payload, as candump writes nearly every one, without the general
/// routine's splitting into sixteens, eights and pairs.
#[inline(always)]
pub fn decode_hex_8_bytes(digits: &[u8; 16]) -> Option<[u8; 8]> {
    #[cfg(target_arch = "x86_64")]
    {
        hex16(digits)
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        hex16_by_eights(digits)
    }
}

/// [`decode_hex_8_bytes`] without SSE2: eight digits at a time in a u64. Built on every
/// target, so that its test runs where x86-64 does not use it.
#[cfg_attr(target_arch = "x86_64", allow(dead_code))]
#[inline]
fn hex16_by_eights(digits: &[u8; 16]) -> Option<[u8; 8]> {
    let half = |at: usize| {
        hex8(u64::from_le_bytes(
            digits[at..at + 8].try_into().expect("8 digits"),
        ))
    };
    let (a, b) = (half(0)?.to_le_bytes(), half(8)?.to_le_bytes());
    Some([a[0], a[1], a[2], a[3], b[0], b[1], b[2], b[3]])
}

/// Eight ASCII hex digits (the first in the lowest byte) to their four bytes in order (the
/// first in the lowest byte), or `None` if one is not a digit: SWAR range checks on every
/// byte at once (each byte below 0x80, so no carry crosses into the next).
#[inline]
fn hex8(x: u64) -> Option<u32> {
    const ONES: u64 = 0x0101_0101_0101_0101;
    const HIGH: u64 = 0x8080_8080_8080_8080;
    if x & HIGH != 0 {
        return None;
    }
    // high bit of each byte: set where the byte is >= lo, or > hi
    let at_least = |v: u64, lo: u8| (v + ONES * (0x80 - lo) as u64) & HIGH;
    let above = |v: u64, hi: u8| (v + ONES * (0x7f - hi) as u64) & HIGH;
    let digit = at_least(x, b'0') & !above(x, b'9');
    let lower = x | (ONES * 0x20);
    let letter = at_least(lower, b'a') & !above(lower, b'f');
    if digit | letter != HIGH {
        return None;
    }
    let nibbles = (x & (ONES * 0x0f)) + (letter >> 7) * 9;
    // each 16-bit lane: its first digit times 16 plus its second, in its low byte
    let v = ((nibbles << 4) & 0x00f0_00f0_00f0_00f0) | ((nibbles >> 8) & 0x000f_000f_000f_000f);
    let v = (v | (v >> 8)) & 0x0000_ffff_0000_ffff;
    Some((v | (v >> 16)) as u32)
}

/// Sixteen ASCII hex digits to their eight bytes in order, or `None` if one is not a digit:
/// SSE2 range checks on all sixteen (signed compares: a byte from 0x80 up is negative, so in
/// no range), each digit's value, and the pairs joined in their 16-bit lanes.
#[cfg(target_arch = "x86_64")]
#[inline]
fn hex16(digits: &[u8; 16]) -> Option<[u8; 8]> {
    use std::arch::x86_64::{
        _mm_and_si128, _mm_cmpgt_epi8, _mm_cmplt_epi8, _mm_loadu_si128, _mm_movemask_epi8,
        _mm_or_si128, _mm_packus_epi16, _mm_set1_epi16, _mm_set1_epi8, _mm_setzero_si128,
        _mm_slli_epi16, _mm_srli_epi16, _mm_storel_epi64,
    };
    let within = |x, lo: u8, hi: u8| {
        // SAFETY: SSE2, part of x86-64; registers only.
        unsafe {
            _mm_and_si128(
                _mm_cmpgt_epi8(x, _mm_set1_epi8(lo as i8 - 1)),
                _mm_cmplt_epi8(x, _mm_set1_epi8(hi as i8 + 1)),
            )
        }
    };
    // SAFETY: SSE2, part of x86-64; an unaligned load of the 16 digits and a store of 8 bytes
    // into the array owned here.
    unsafe {
        let x = _mm_loadu_si128(digits.as_ptr().cast());
        let digit = within(x, b'0', b'9');
        let letter = within(_mm_or_si128(x, _mm_set1_epi8(0x20)), b'a', b'f');
        if _mm_movemask_epi8(_mm_or_si128(digit, letter)) != 0xffff {
            return None;
        }
        // a letter's low nibble is its value less 9
        let nibbles = std::arch::x86_64::_mm_add_epi8(
            _mm_and_si128(x, _mm_set1_epi8(0x0f)),
            _mm_and_si128(letter, _mm_set1_epi8(9)),
        );
        // each 16-bit lane: its first digit (low byte) times 16 plus its second (high byte)
        let high = _mm_slli_epi16(_mm_and_si128(nibbles, _mm_set1_epi16(0x00ff)), 4);
        let bytes = _mm_or_si128(high, _mm_srli_epi16(nibbles, 8));
        let mut out = [0u8; 8];
        _mm_storel_epi64(
            out.as_mut_ptr().cast(),
            _mm_packus_epi16(bytes, _mm_setzero_si128()),
        );
        Some(out)
    }
}

/// Where the first `\n` at or after `from` is: sixteen bytes at a time by SSE2 on x86-64,
/// then eight in a u64 (all of it elsewhere) while that many are left, memchr for the rest.
/// A line of a log is some tens of bytes, shorter than memchr's set-up pays for.
#[inline]
pub fn newline_from(s: &[u8], from: usize) -> Option<usize> {
    let mut i = from;
    #[cfg(target_arch = "x86_64")]
    while let Some(w) = s.get(i..i + 16) {
        use std::arch::x86_64::{
            _mm_cmpeq_epi8, _mm_loadu_si128, _mm_movemask_epi8, _mm_set1_epi8,
        };
        // SAFETY: SSE2, part of x86-64; an unaligned load of 16 bytes `s` holds.
        let hits = unsafe {
            let x = _mm_loadu_si128(w.as_ptr().cast());
            _mm_movemask_epi8(_mm_cmpeq_epi8(x, _mm_set1_epi8(b'\n' as i8)))
        };
        if hits != 0 {
            return Some(i + hits.trailing_zeros() as usize);
        }
        i += 16;
    }
    while let Some(w) = s.get(i..i + 8) {
        const ONES: u64 = 0x0101_0101_0101_0101;
        let w = u64::from_le_bytes(w.try_into().expect("8 bytes")) ^ (ONES * u64::from(b'\n'));
        // the lowest zero byte sets the lowest flag (a borrow marks only bytes above it)
        let zero = w.wrapping_sub(ONES) & !w & (ONES << 7);
        if zero != 0 {
            return Some(i + (zero.trailing_zeros() / 8) as usize);
        }
        i += 8;
    }
    memchr::memchr(b'\n', &s[i..]).map(|p| i + p)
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
    // The first nine fraction digits as one integer, scaled once; later ones only checked
    // (past a nanosecond).
    let mut digits = 0i64;
    for (k, &b) in frac.iter().enumerate() {
        if !b.is_ascii_digit() {
            return None;
        }
        if k < 9 {
            digits = digits * 10 + (b - b'0') as i64;
        }
    }
    const SCALE: [i64; 10] = [
        1_000_000_000,
        100_000_000,
        10_000_000,
        1_000_000,
        100_000,
        10_000,
        1_000,
        100,
        10,
        1,
    ];
    let ns = digits * SCALE[frac.len().min(9)];
    let v = secs.checked_mul(1_000_000_000)?.checked_add(ns)?;
    Some(if neg { -v } else { v })
}

/// The field of `s` that starts at or after `*at` (fields split by spaces and tabs), moving
/// `*at` past it; `None` when only blanks are left.
#[inline]
pub fn next_field<'a>(s: &'a [u8], at: &mut usize) -> Option<&'a [u8]> {
    let blank = |b: u8| b == b' ' || b == b'\t';
    let mut i = *at;
    while i < s.len() && blank(s[i]) {
        i += 1;
    }
    let start = i;
    while i < s.len() && !blank(s[i]) {
        i += 1;
    }
    *at = i;
    (i > start).then(|| &s[start..i])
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

/// As [`for_each_line`], over a log held whole (or a block of it): the same lines with the
/// same running byte counts, handed out of `bytes` itself.
pub fn for_each_line_in<E>(
    bytes: &[u8],
    mut line: impl FnMut(&[u8], u64) -> Result<(), E>,
) -> Result<u64, E> {
    let mut start = 0;
    for p in memchr::memchr_iter(b'\n', bytes) {
        line(&bytes[start..=p], p as u64 + 1)?;
        start = p + 1;
    }
    if start < bytes.len() {
        line(&bytes[start..], bytes.len() as u64)?;
    }
    Ok(bytes.len() as u64)
}

/// Calls `line(text)` for every line of `reader` (terminator stripped by the caller), in order,
/// with the running count of bytes read: [`for_each_line_in`] over each block of
/// [`for_each_block`].
pub fn for_each_line<E>(
    reader: impl std::io::Read,
    mut line: impl FnMut(&[u8], u64) -> Result<(), E>,
    io_error: impl Fn(std::io::Error) -> E,
) -> Result<u64, E> {
    for_each_block(
        reader,
        |block, before| {
            for_each_line_in(block, |l, at| line(l, before + at))?;
            Ok(())
        },
        io_error,
    )
}

/// Calls `block(lines, before)` for `reader`'s bytes in order, a run of whole lines at a time
/// (each run ends with a `\n`, but the last, which ends with the reader), `before` the bytes
/// ahead of the run; the count of bytes read. Reads 1 MiB blocks and hands out slices of
/// them: no copy but of a line split by a block boundary. (4 MiB blocks cost the same CPU
/// and faulted in 7 MB more, with the hashing thread's copies of them: benches/README.md.)
pub fn for_each_block<E>(
    mut reader: impl std::io::Read,
    mut block: impl FnMut(&[u8], u64) -> Result<(), E>,
    io_error: impl Fn(std::io::Error) -> E,
) -> Result<u64, E> {
    const BLOCK: usize = 1 << 20;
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
                block(&buf[..filled], bytes)?;
                bytes += filled as u64;
            }
            return Ok(bytes);
        }
        let seen = filled;
        filled += n;
        // only the bytes just read can hold the last line end
        let Some(last) = memchr::memrchr(b'\n', &buf[seen..filled]).map(|p| seen + p) else {
            continue;
        };
        block(&buf[..=last], bytes)?;
        bytes += last as u64 + 1;
        buf.copy_within(last + 1..filled, 0);
        filled -= last + 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sixteen_digits_decode_as_the_table_decodes_them() {
        // Every byte value at every one of the sixteen places, around digits of both cases:
        // the 16-digit routine and the one of two eights (non-x86-64's) as the table reads
        // the pairs.
        for base in [
            &b"0123456789abcdef"[..],
            b"FEDCBA9876543210",
            b"00000000000000ff",
        ] {
            for at in 0..16 {
                for b in 0..=255u8 {
                    let mut digits: [u8; 16] = base.try_into().unwrap();
                    digits[at] = b;
                    let want = by_the_table(&digits);
                    let text = String::from_utf8_lossy(&digits);
                    assert_eq!(
                        decode_hex_8_bytes(&digits).map(|o| o.to_vec()),
                        want,
                        "{text:?}"
                    );
                    assert_eq!(
                        hex16_by_eights(&digits).map(|o| o.to_vec()),
                        want,
                        "{text:?}"
                    );
                }
            }
        }
    }

    #[test]
    fn hex_bytes_agree_with_the_digits_one_by_one() {
        // Every byte as each digit of a pair: only the 22 hex digits decode, to their value.
        for a in 0..=255u8 {
            for b in [b'0', b'f', b'G', a] {
                let mut out = [0u8; 1];
                let want = match (hex_nibble(a), hex_nibble(b)) {
                    (Some(h), Some(l)) => Some(h * 16 + l),
                    _ => None,
                };
                let got = decode_hex_bytes(&[a, b], &mut out).map(|_| out[0]);
                assert_eq!(got, want, "{a:#x} {b:#x}");
            }
        }
        assert_eq!(hex_nibble(b'a'), Some(10));
        assert_eq!(hex_nibble(b'F'), Some(15));
        assert_eq!(hex_nibble(b'g'), None);
        let mut out = [0u8; 8];
        assert_eq!(decode_hex_bytes(b"DEADbeef0102", &mut out), Some(6));
        assert_eq!(&out[..6], &[0xde, 0xad, 0xbe, 0xef, 1, 2]);
        assert_eq!(decode_hex_bytes(b"ABC", &mut out), None);
        assert_eq!(decode_hex_bytes(&[b'0'; 18], &mut out), None);
        assert_eq!(decode_hex_bytes(b"", &mut out), Some(0));
    }

    /// Hex digit pairs to bytes a digit at a time through the table, `None` at a non-digit.
    fn by_the_table(digits: &[u8]) -> Option<Vec<u8>> {
        digits
            .chunks(2)
            .map(|p| Some(hex_nibble(p[0])? * 16 + hex_nibble(p[1])?))
            .collect()
    }

    #[test]
    fn eight_digits_at_a_time_agree_with_the_table() {
        // every byte at every position of an 8-digit group, and long runs
        let base = *b"0123abCD";
        for pos in 0..8 {
            for b in 0..=255u8 {
                let mut d = base;
                d[pos] = b;
                let got = hex8(u64::from_le_bytes(d)).map(|v| v.to_le_bytes().to_vec());
                assert_eq!(got, by_the_table(&d), "{d:?}");
            }
        }
        let text = b"00112233445566778899aAbBcCdDeEfF0f1e2d3c4b5a69788796a5b4c3d2e1f0";
        for len in (0..=text.len()).step_by(2) {
            let mut out = [0u8; 32];
            let n = decode_hex_bytes(&text[..len], &mut out).unwrap();
            assert_eq!(Some(out[..n].to_vec()), by_the_table(&text[..len]), "{len}");
        }
    }

    #[test]
    #[cfg(target_arch = "x86_64")]
    fn sixteen_digits_at_a_time_agree_with_the_table() {
        // every byte at every position of a 16-digit group (either case, every digit value)
        let base = *b"0123456789abCDeF";
        for pos in 0..16 {
            for b in 0..=255u8 {
                let mut d = base;
                d[pos] = b;
                assert_eq!(hex16(&d).map(|v| v.to_vec()), by_the_table(&d), "{d:?}");
            }
        }
    }

    #[test]
    fn newlines_are_found_where_memchr_finds_them() {
        // lines of every length up to 80 bytes, searched from every offset, among bytes one
        // bit from '\n' and 0x8a (its high-bit twin)
        let fill = [0x0bu8, 0x08, 0x8a, 0x2a, b'a'];
        for len in 0..80usize {
            for nl in [None, Some(0), Some(len / 2), Some(len.saturating_sub(1))] {
                let mut s: Vec<u8> = (0..len).map(|k| fill[k % fill.len()]).collect();
                if let Some(p) = nl.filter(|&p| p < len) {
                    s[p] = b'\n';
                    if p + 9 < len {
                        s[p + 9] = b'\n';
                    }
                }
                for from in 0..=len {
                    let want = memchr::memchr(b'\n', &s[from..]).map(|p| from + p);
                    assert_eq!(newline_from(&s, from), want, "len {len} from {from}");
                }
            }
        }
    }

    #[test]
    fn fields_split_on_runs_of_blanks() {
        let s = b"  can0\t 123#00  R ";
        let mut at = 0;
        assert_eq!(next_field(s, &mut at), Some(&b"can0"[..]));
        assert_eq!(next_field(s, &mut at), Some(&b"123#00"[..]));
        assert_eq!(next_field(s, &mut at), Some(&b"R"[..]));
        assert_eq!(next_field(s, &mut at), None);
        assert_eq!(next_field(s, &mut at), None);
        let collected: Vec<&[u8]> = fields(s).collect();
        assert_eq!(collected, [&b"can0"[..], b"123#00", b"R"]);
    }

    #[test]
    fn seconds_parse_as_digits_scaled_one_by_one() {
        // Against the sum of each digit times its place, for every fraction length to 12
        // (nanoseconds and past), signs, and integer parts of 1 to 10 digits.
        // (None past what i64 nanoseconds hold, as the parser says)
        let reference = |int: &str, frac: &str, neg: bool| -> Option<i64> {
            let mut v = int.parse::<i64>().unwrap().checked_mul(1_000_000_000)?;
            let mut place = 100_000_000i64;
            for d in frac.bytes() {
                v = v.checked_add(i64::from(d - b'0') * place)?;
                place /= 10;
            }
            Some(if neg { -v } else { v })
        };
        let mut x = 0x2545_f491_4f6c_dd1du64;
        for _ in 0..20_000 {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            let digits = (x % 10_000_000_000).to_string();
            let int: String = digits.chars().take(1 + (x >> 40) as usize % 10).collect();
            let frac: String = (0..(x >> 20) % 13)
                .map(|k| char::from(b'0' + ((x >> k) % 10) as u8))
                .collect();
            let neg = x & 1 == 1;
            let text = format!("{}{int}.{frac}", if neg { "-" } else { "" });
            assert_eq!(
                parse_seconds_ns(text.as_bytes()),
                reference(&int, &frac, neg),
                "{text}"
            );
        }
    }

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
    fn a_log_held_whole_gives_the_lines_a_stream_gives() {
        // Both against the lines by the definition (`split_inclusive`, each with the bytes
        // up to its end), at every cut of a text with blank, CRLF and unterminated lines,
        // the stream three bytes a read; nothing at all from no bytes.
        let text = b"a 1\n\nbb 22\r\n\n\nlast without newline";
        for end in 0..=text.len() {
            let part = &text[..end];
            let mut at = 0u64;
            let want: Vec<(Vec<u8>, u64)> = part
                .split_inclusive(|&b| b == b'\n')
                .map(|l| {
                    at += l.len() as u64;
                    (l.to_vec(), at)
                })
                .collect();
            let collect = |whole: bool| {
                let mut got: Vec<(Vec<u8>, u64)> = Vec::new();
                let mut each = |l: &[u8], b| {
                    got.push((l.to_vec(), b));
                    Ok::<(), std::io::Error>(())
                };
                let total = if whole {
                    for_each_line_in(part, &mut each).unwrap()
                } else {
                    for_each_line(
                        Trickle {
                            data: part,
                            chunk: 3,
                        },
                        &mut each,
                        |e| e,
                    )
                    .unwrap()
                };
                (got, total)
            };
            assert_eq!(collect(true), (want.clone(), end as u64), "cut at {end}");
            assert_eq!(collect(false), (want, end as u64), "cut at {end}");
        }
        let mut calls = 0;
        for_each_line_in(b"", |_, _| {
            calls += 1;
            Ok::<(), ()>(())
        })
        .unwrap();
        assert_eq!(calls, 0);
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

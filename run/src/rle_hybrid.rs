//! Dictionary keys in Parquet's RLE / bit-packing hybrid, the bytes polars-parquet's
//! `hybrid_rle::encode::<u32>` writes, from a slice: polars runs the same state machine on
//! an iterator of keys mapped from the dictionary array, a third of a dictionary column's
//! encoding (benches/README.md). Its choices are kept exactly: a repeat becomes a run from
//! its ninth value, the literal run before it padded to a multiple of 8 values with the
//! run's first ones, literal runs cut at 8,192 values, and the packed bytes of a final
//! literal run's last group of 32 those of the group before it where the run has no more
//! values.

/// Values a literal run holds before it is written (polars' `MAX_VALUES_PER_LITERAL_RUN`).
const MAX_LITERAL: usize = 8 * 1024;
/// Values packed at a time (polars' `U32_BLOCK_LEN`).
const GROUP: usize = 32;

/// `keys`, each below `1 << num_bits` (`num_bits` at most 32), appended to `out` as polars
/// encodes them.
pub(crate) fn encode(keys: &[u32], num_bits: u32, out: &mut Vec<u8>) {
    debug_assert!(num_bits <= 32);
    // Where the buffered values start in `keys`: polars buffers every value but a run's
    // from its ninth on (counted from the run's first value, less any padding), and empties
    // the buffer at the value after such a run, so they are `keys[start..start + buffered]`.
    let mut start = 0usize;
    let mut buffered = 0usize;
    let mut literal = 0usize;
    let mut repeats = 0usize;
    let mut previous = 0u32;
    let mut i = 0usize;
    while i < keys.len() {
        let key = keys[i];
        if key == previous {
            repeats += 1;
            if repeats > 8 {
                // the rest of a run only counts (polars buffers none of it)
                let more = alike_run(&keys[i + 1..], key);
                repeats += more;
                i += 1 + more;
                continue;
            }
            if repeats == 8 {
                let padding = (8 - literal % 8) % 8;
                repeats -= padding;
                literal += padding;
            }
        } else if repeats > 8 {
            if literal > 0 {
                bit_packed(&keys[start..start + literal], num_bits, out);
                literal = 0;
            }
            run(repeats, previous, num_bits, out);
            repeats = 1;
            buffered = 0;
        } else {
            literal = buffered;
            repeats = 1;
        }
        if buffered == MAX_LITERAL {
            bit_packed(&keys[start..start + buffered], num_bits, out);
            repeats = 1;
            buffered = 0;
            literal = 0;
        }
        if buffered == 0 {
            start = i;
        }
        previous = key;
        buffered += 1;
        i += 1;
        if repeats == 1 && i < keys.len() && keys[i] != key {
            // Each following key unlike the one before takes the step above's last branch
            // (the literal run grows by one, the repeats stay 1): a stretch of them at once,
            // up to the buffer's limit.
            let room = MAX_LITERAL - buffered;
            let unlike = unlike_run(&keys[i - 1..], room);
            debug_assert!(unlike > 0 || room == 0);
            if unlike > 0 {
                buffered += unlike;
                literal = buffered - 1;
                i += unlike;
                previous = keys[i - 1];
            }
        }
    }
    if repeats <= 8 {
        literal = buffered;
    }
    if literal > 0 {
        bit_packed(&keys[start..start + literal], num_bits, out);
    }
    if repeats > 8 {
        run(repeats, previous, num_bits, out);
    }
}

/// How many keys after `keys[0]`, at most `limit`, each differ from the one before: eight
/// pairs compared at a time, the first alike one found in their mask.
#[inline]
fn unlike_run(keys: &[u32], limit: usize) -> usize {
    let n = (keys.len() - 1).min(limit);
    let mut k = 0;
    while k + 8 <= n {
        let w = &keys[k..k + 9];
        let alike = (0..8).fold(0u32, |m, j| m | u32::from(w[j] == w[j + 1]) << j);
        if alike != 0 {
            return k + alike.trailing_zeros() as usize;
        }
        k += 8;
    }
    while k < n && keys[k] != keys[k + 1] {
        k += 1;
    }
    k
}

/// How many of `keys`, from the first, are `key`: eight compared at a time.
#[inline]
fn alike_run(keys: &[u32], key: u32) -> usize {
    let mut k = 0;
    while k + 8 <= keys.len() {
        let unlike = (0..8).fold(0u32, |m, j| m | u32::from(keys[k + j] != key) << j);
        if unlike != 0 {
            return k + unlike.trailing_zeros() as usize;
        }
        k += 8;
    }
    while k < keys.len() && keys[k] == key {
        k += 1;
    }
    k
}

/// A run: its length (shifted, the low bit clear) and the value in whole bytes.
fn run(length: usize, value: u32, num_bits: u32, out: &mut Vec<u8>) {
    uleb128(length as u64 * 2, out);
    out.extend_from_slice(&value.to_le_bytes()[..(num_bits as usize).div_ceil(8)]);
}

/// A literal run: its count of 8-value groups (shifted, the low bit set), then its values
/// packed low bit first, 32 at a time. The last group, where short, is packed from a buffer
/// whose slots past its values still hold the group before's (zero if none), and written to
/// a whole number of 8-value groups: polars' bytes, which readers stop reading at the
/// column's length.
fn bit_packed(values: &[u32], num_bits: u32, out: &mut Vec<u8>) {
    uleb128(values.len().div_ceil(8) as u64 * 2 + 1, out);
    // A width fixed at compile time: its shifts are constants.
    macro_rules! at_width {
        ($($b:literal)*) => {
            match num_bits {
                $($b => packed::<$b>(values, out),)*
                _ => {} // 0: no bytes; past 32 not a key's width
            }
        };
    }
    at_width!(1 2 3 4 5 6 7 8 9 10 11 12 13 14 15 16 17 18 19 20 21 22 23 24 25 26 27 28 29 30 31 32);
}

/// `values` packed at `B` bits, 32 at a time, the last group as [`bit_packed`] says.
fn packed<const B: usize>(values: &[u32], out: &mut Vec<u8>) {
    out.reserve(values.len().div_ceil(8) * B);
    let mut chunks = values.chunks_exact(GROUP);
    for chunk in &mut chunks {
        for eight in chunk.chunks_exact(8) {
            pack8::<B>(eight.try_into().expect("8 values"), out);
        }
    }
    let rest = chunks.remainder();
    if !rest.is_empty() {
        let mut group = [0u32; GROUP];
        if values.len() >= GROUP {
            group.copy_from_slice(&values[values.len() - rest.len() - GROUP..][..GROUP]);
        }
        group[..rest.len()].copy_from_slice(rest);
        for eight in group[..rest.len().div_ceil(8) * 8].chunks_exact(8) {
            pack8::<B>(eight.try_into().expect("8 values"), out);
        }
    }
}

/// Eight values packed at `B` bits each, low bit first: `B` bytes.
#[inline(always)]
fn pack8<const B: usize>(v: &[u32; 8], out: &mut Vec<u8>) {
    if B <= 8 {
        let word = (0..8).fold(0u64, |w, k| w | u64::from(v[k]) << (k * B));
        out.extend_from_slice(&word.to_le_bytes()[..B]);
    } else if B <= 16 {
        let word = (0..8).fold(0u128, |w, k| w | u128::from(v[k]) << (k * B));
        out.extend_from_slice(&word.to_le_bytes()[..B]);
    } else {
        // 8 values of 17 to 32 bits: the first 128 bits, then the rest
        let (lo, hi) = (0..8).fold((0u128, 0u128), |(lo, hi), k| {
            let (at, x) = (k * B, u128::from(v[k]));
            let lo = if at < 128 { lo | x << at } else { lo };
            let hi = match at {
                _ if at + B <= 128 => hi,
                _ if at >= 128 => hi | x << (at - 128),
                _ => hi | x >> (128 - at),
            };
            (lo, hi)
        });
        out.extend_from_slice(&lo.to_le_bytes());
        out.extend_from_slice(&hi.to_le_bytes()[..B - 16]);
    }
}

fn uleb128(mut v: u64, out: &mut Vec<u8>) {
    loop {
        let byte = (v & 0x7f) as u8;
        v >>= 7;
        if v == 0 {
            out.push(byte);
            return;
        }
        out.push(byte | 0x80);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use polars_parquet::parquet::encoding::hybrid_rle;

    fn polars(keys: &[u32], num_bits: u32) -> Vec<u8> {
        let mut out = Vec::new();
        hybrid_rle::encode::<u32, _, _>(&mut out, keys.iter().copied(), num_bits).unwrap();
        out
    }

    fn ours(keys: &[u32], num_bits: u32) -> Vec<u8> {
        let mut out = vec![9u8];
        encode(keys, num_bits, &mut out);
        assert_eq!(out[0], 9, "appended after what was there");
        out.split_off(1)
    }

    /// Keys from `shape` (runs of every length around the ninth value, literal stretches,
    /// zeros first or not), cut to `n`, at the width their largest needs.
    fn check(name: &str, keys: &[u32]) {
        let width = 32 - keys.iter().max().copied().unwrap_or(0).leading_zeros();
        for bits in [width, width + 1].into_iter().filter(|&b| b <= 32) {
            for n in [0, 1, 7, 8, 9, 31, 32, 33, 100, keys.len()] {
                let k = &keys[..n.min(keys.len())];
                assert!(
                    ours(k, bits) == polars(k, bits),
                    "{name}: {} keys at {bits} bits",
                    k.len()
                );
            }
        }
    }

    #[test]
    fn keys_are_the_bytes_polars_encodes() {
        let mut x = 0x9E37_79B9_7F4A_7C15u64;
        let mut next = move || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            x
        };
        // runs of 1 to 20 of alternating values, after literal stretches of 0 to 11
        let mut runs = Vec::new();
        for len in 1..=20u32 {
            for lit in 0..12u32 {
                runs.extend((0..lit).map(|k| k % 3 + 5));
                runs.extend(std::iter::repeat_n(len % 4, len as usize));
            }
        }
        check("runs", &runs);
        let noise: Vec<u32> = (0..40_000).map(|_| (next() % 5000) as u32).collect();
        check("noise", &noise);
        // literal runs past 8,192 values, broken by repeats that fill the buffer mid-run
        let long: Vec<u32> = (0..30_000u32)
            .map(|k| if k % 8190 < 8180 { k % 7 } else { 3 })
            .collect();
        check("long literals", &long);
        let few: Vec<u32> = (0..20_000).map(|_| (next() % 4 == 0) as u32).collect();
        check("two values", &few);
        check("one value", &[0; 1000]);
        check("one nonzero", &[6; 1000]);
        // every width, each past a byte, two or four bytes somewhere
        for bits in 1..=32u32 {
            let wide: Vec<u32> = (0..3000).map(|_| (next() as u32) >> (32 - bits)).collect();
            check(&format!("{bits} bits"), &wide);
        }
        let ids: Vec<u32> = (0..70_000)
            .map(|k| [0, 1, 2, 3][(k % 4 + k % 3) & 3])
            .collect();
        check("interleaved ids", &ids);
        // zero keys first, then a run starting on the buffer's last slots
        let mut edge = vec![0u32; 8185];
        edge.extend(std::iter::repeat_n(2, 30));
        edge.extend((0..100).map(|k| k % 2));
        check("buffer edge", &edge);
    }
}

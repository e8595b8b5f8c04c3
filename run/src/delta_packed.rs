//! Parquet's DELTA_BINARY_PACKED for the 64-bit integer columns (times in ns, line numbers),
//! written here as polars-parquet 0.55 writes it (blocks of 256 deltas, one miniblock each),
//! byte for byte, without its per-value iterator: the deltas of a block, their bounds and
//! width in one pass over a slice, then polars' own bit packer. polars' encoder was a few per
//! cent of an ingest's CPU (benches/README.md).

use polars_parquet::parquet::encoding::{bitpacked, uleb128, zigzag_leb128};

const BLOCK: usize = 256;

/// `values` (as `i64`, the Parquet INT64 they are written as) appended to `out`.
pub(crate) fn encode<T: Copy>(values: &[T], as_i64: impl Fn(T) -> i64, out: &mut Vec<u8>) {
    let mut leb = [0u8; 10];
    for v in [BLOCK as u64, 1, values.len() as u64] {
        let n = uleb128::encode(v, &mut leb);
        out.extend_from_slice(&leb[..n]);
    }
    let first = values.first().map_or(0, |&v| as_i64(v));
    let (z, n) = zigzag_leb128::encode(first);
    out.extend_from_slice(&z[..n]);
    // Kept across blocks as polars keeps it: a short last block packs the previous block's
    // deltas past its own values (padding a reader skips), and the bytes stay polars'.
    let mut packed = [0u64; BLOCK];
    let mut deltas = [0i64; BLOCK];
    let mut prev = first;
    for block in values.get(1..).unwrap_or_default().chunks(BLOCK) {
        let (mut lo, mut hi) = (i64::MAX, i64::MIN);
        for (d, &v) in deltas.iter_mut().zip(block) {
            let x = as_i64(v);
            *d = x.wrapping_sub(prev);
            prev = x;
            lo = lo.min(*d);
            hi = hi.max(*d);
        }
        for (p, &d) in packed.iter_mut().zip(&deltas[..block.len()]) {
            *p = d.wrapping_sub(lo) as u64;
        }
        let bits = 64 - hi.abs_diff(lo).leading_zeros() as usize;
        let (z, n) = zigzag_leb128::encode(lo);
        out.extend_from_slice(&z[..n]);
        out.push(bits as u8);
        if bits > 0 {
            let start = out.len();
            out.resize(start + (BLOCK * bits).div_ceil(8), 0);
            bitpacked::encode(&packed, bits, &mut out[start..]);
        }
    }
}

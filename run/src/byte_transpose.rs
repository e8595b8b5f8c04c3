//! The byte transposes that turn column-major bytes into rows and back: MF4's transposed
//! `##DZ` blocks (read) and Parquet's BYTE_STREAM_SPLIT float pages (written). An 8 x 8
//! transpose in u64 registers everywhere; on x86-64, 16 x 8 and 16 x 16 tiles by SSE2
//! interleaves (SSE2 is part of x86-64, so no feature check), in registers only: the callers
//! load and store.

/// An 8 x 8 byte matrix transposed: byte `j` of word `i` becomes byte `i` of word `j` (three
/// rounds of swapping 1-, 2- and 4-byte blocks between word pairs).
#[inline]
pub fn transpose_8x8(mut x: [u64; 8]) -> [u64; 8] {
    for (shift, mask) in [
        (8, 0x00FF_00FF_00FF_00FFu64),
        (16, 0x0000_FFFF_0000_FFFF),
        (32, 0x0000_0000_FFFF_FFFF),
    ] {
        let step = shift / 8;
        for i in (0..8).filter(|i| i & step == 0) {
            let (a, b) = (x[i], x[i + step]);
            x[i] = (a & mask) | ((b & mask) << shift);
            x[i + step] = ((a >> shift) & mask) | (b & !mask);
        }
    }
    x
}

/// Eight columns of 16 bytes (a 16-row, 8-column tile stored column by column) as its 16
/// rows of 8 bytes, two rows an output (rows `2k`, `2k + 1` in output `k`): three rounds of
/// interleaving, bytes, pairs and quads.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
pub fn rows_of_16x8(columns: [[u8; 16]; 8]) -> [[u8; 16]; 8] {
    use std::arch::x86_64::{
        __m128i, _mm_loadu_si128, _mm_storeu_si128, _mm_unpackhi_epi16, _mm_unpackhi_epi32,
        _mm_unpackhi_epi8, _mm_unpacklo_epi16, _mm_unpacklo_epi32, _mm_unpacklo_epi8,
    };
    // SAFETY: SSE2 (module doc); unaligned loads and stores of the arrays owned here; the
    // interleaves touch registers only.
    unsafe {
        let a: [__m128i; 8] = columns.map(|c| _mm_loadu_si128(c.as_ptr().cast()));
        // per 16-bit lane, one row's bytes of two columns (rows 0-7 low, 8-15 high)
        let b: [__m128i; 8] = std::array::from_fn(|k| {
            let (x, y) = (a[k / 2 * 2], a[k / 2 * 2 + 1]);
            if k % 2 == 0 {
                _mm_unpacklo_epi8(x, y)
            } else {
                _mm_unpackhi_epi8(x, y)
            }
        });
        // per 32-bit lane, one row's four columns: rows 4k..4k + 4 of columns 0-3 (k < 4),
        // or rows 4(k - 4).. of columns 4-7
        let c: [__m128i; 8] = std::array::from_fn(|k| {
            let (g, q) = (k / 4, k % 4);
            let (x, y) = (b[4 * g + q / 2], b[4 * g + q / 2 + 2]);
            if q % 2 == 0 {
                _mm_unpacklo_epi16(x, y)
            } else {
                _mm_unpackhi_epi16(x, y)
            }
        });
        // per 64-bit lane, one row's eight columns
        std::array::from_fn(|k| {
            let (x, y) = (c[k / 2], c[k / 2 + 4]);
            let d = if k % 2 == 0 {
                _mm_unpacklo_epi32(x, y)
            } else {
                _mm_unpackhi_epi32(x, y)
            };
            let mut two_rows = [0u8; 16];
            _mm_storeu_si128(two_rows.as_mut_ptr().cast(), d);
            two_rows
        })
    }
}

/// Sixteen columns of 16 bytes (a 16 x 16 tile stored column by column) as its 16 rows of
/// 16 bytes: the two 16 x 8 halves by [`rows_of_16x8`], then each row's halves joined, so that
/// a caller stores a row in one 16-byte write where the halves took two of 8.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
pub fn rows_of_16x16(columns: [[u8; 16]; 16]) -> [[u8; 16]; 16] {
    use std::arch::x86_64::{
        __m128i, _mm_loadu_si128, _mm_storeu_si128, _mm_unpackhi_epi64, _mm_unpacklo_epi64,
    };
    let half = |h: usize| rows_of_16x8(std::array::from_fn(|k| columns[8 * h + k]));
    let (left, right) = (half(0), half(1));
    // SAFETY: SSE2 (module doc); unaligned loads and stores of the arrays owned here.
    unsafe {
        std::array::from_fn(|r| {
            let x = _mm_loadu_si128(left[r / 2].as_ptr().cast::<__m128i>());
            let y = _mm_loadu_si128(right[r / 2].as_ptr().cast::<__m128i>());
            let row = if r % 2 == 0 {
                _mm_unpacklo_epi64(x, y)
            } else {
                _mm_unpackhi_epi64(x, y)
            };
            let mut out = [0u8; 16];
            _mm_storeu_si128(out.as_mut_ptr().cast(), row);
            out
        })
    }
}

/// The inverse of [`rows_of_16x8`]: 16 rows of 8 bytes, two rows an input, as the tile's 8
/// columns of 16 bytes (column `c` = byte `c` of every row, in row order): each pair of rows
/// interleaved into 16-bit lanes, then an 8 x 8 transpose of those lanes (pairs, quads,
/// halves).
#[cfg(target_arch = "x86_64")]
#[inline(always)]
pub fn columns_of_16x8(rows: [[u8; 16]; 8]) -> [[u8; 16]; 8] {
    use std::arch::x86_64::{
        __m128i, _mm_loadu_si128, _mm_srli_si128, _mm_storeu_si128, _mm_unpackhi_epi16,
        _mm_unpackhi_epi32, _mm_unpackhi_epi64, _mm_unpacklo_epi16, _mm_unpacklo_epi32,
        _mm_unpacklo_epi64, _mm_unpacklo_epi8,
    };
    // SAFETY: as in `rows_of_16x8`.
    unsafe {
        let a: [__m128i; 8] = rows.map(|r| {
            let x = _mm_loadu_si128(r.as_ptr().cast());
            _mm_unpacklo_epi8(x, _mm_srli_si128::<8>(x))
        });
        let t: [__m128i; 8] = std::array::from_fn(|k| {
            let (x, y) = (a[k / 2 * 2], a[k / 2 * 2 + 1]);
            if k % 2 == 0 {
                _mm_unpacklo_epi16(x, y)
            } else {
                _mm_unpackhi_epi16(x, y)
            }
        });
        // u[k]: columns 2q, 2q + 1 (q = k % 4) of rows 0-7 (k < 4) or 8-15
        let u: [__m128i; 8] = std::array::from_fn(|k| {
            let (g, q) = (k / 4, k % 4);
            let (x, y) = (t[4 * g + q / 2], t[4 * g + q / 2 + 2]);
            if q % 2 == 0 {
                _mm_unpacklo_epi32(x, y)
            } else {
                _mm_unpackhi_epi32(x, y)
            }
        });
        std::array::from_fn(|c| {
            let (x, y) = (u[c / 2], u[c / 2 + 4]);
            let column = if c % 2 == 0 {
                _mm_unpacklo_epi64(x, y)
            } else {
                _mm_unpackhi_epi64(x, y)
            };
            let mut out = [0u8; 16];
            _mm_storeu_si128(out.as_mut_ptr().cast(), column);
            out
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_8x8_tile_transposes_byte_for_byte() {
        let m: [[u8; 8]; 8] = std::array::from_fn(|i| std::array::from_fn(|j| (16 * i + j) as u8));
        let words = m.map(u64::from_le_bytes);
        let t = transpose_8x8(words).map(u64::to_le_bytes);
        for i in 0..8 {
            for j in 0..8 {
                assert_eq!(t[j][i], m[i][j], "({i}, {j})");
            }
        }
    }

    #[cfg(target_arch = "x86_64")]
    #[test]
    fn a_16x8_tile_turns_into_its_rows_and_back() {
        // tile[r][c] = byte c of row r; stored column by column, then as rows two at a time
        let tile: [[u8; 8]; 16] =
            std::array::from_fn(|r| std::array::from_fn(|c| (37 * r + 5 * c + 1) as u8));
        let columns: [[u8; 16]; 8] = std::array::from_fn(|c| std::array::from_fn(|r| tile[r][c]));
        let rows = rows_of_16x8(columns);
        for r in 0..16 {
            assert_eq!(
                rows[r / 2][8 * (r % 2)..8 * (r % 2) + 8],
                tile[r],
                "row {r}"
            );
        }
        assert_eq!(columns_of_16x8(rows), columns);
    }

    #[cfg(target_arch = "x86_64")]
    #[test]
    fn a_16x16_tile_turns_into_its_rows() {
        let tile: [[u8; 16]; 16] =
            std::array::from_fn(|r| std::array::from_fn(|c| (29 * r + 7 * c + 3) as u8));
        let columns: [[u8; 16]; 16] = std::array::from_fn(|c| std::array::from_fn(|r| tile[r][c]));
        assert_eq!(rows_of_16x16(columns), tile);
    }
}

//! The 8 x 8 byte transpose that turns column-major bytes into rows and back: MF4's
//! transposed `##DZ` blocks (read) and Parquet's BYTE_STREAM_SPLIT float pages (written).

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
}

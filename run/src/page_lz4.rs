//! A Parquet page compressed to LZ4_RAW as polars-parquet's `compress` compresses it, the same
//! `LZ4_compress_default` call on the same bytes, but into a buffer only reserved to LZ4's
//! bound: polars first zeroes the whole bound (`Vec::resize`), a write over every page's size
//! again that was most of an ingest's `memset` (benches/README.md).

use polars_parquet::parquet::compression::Compression;
use polars_parquet::parquet::page::{
    CompressedDataPage, CompressedDictPage, CompressedPage, DataPageHeader, Page,
};
use polars_parquet::parquet::CowBuffer;

/// Why a block could not be compressed (only a page past LZ4's input limit,
/// `LZ4_MAX_INPUT_SIZE`, just under 2 GiB).
#[derive(Debug, thiserror::Error)]
#[error("a {0}-byte page is past what LZ4 compresses in one block")]
pub(crate) struct TooLarge(usize);

/// `input` compressed as one LZ4 block (no size prefix) appended to `out`.
pub(crate) fn append_block(input: &[u8], out: &mut Vec<u8>) -> Result<(), TooLarge> {
    use lz4::liblz4::{LZ4_compressBound, LZ4_compress_default};
    use std::os::raw::{c_char, c_int};
    let len = c_int::try_from(input.len()).map_err(|_| TooLarge(input.len()))?;
    // SAFETY: a pure function of its argument.
    let bound = unsafe { LZ4_compressBound(len) };
    if bound <= 0 {
        return Err(TooLarge(input.len()));
    }
    out.reserve(bound as usize);
    let at = out.len();
    // SAFETY: `input` is `len` readable bytes; the destination is `bound` bytes of `out`'s
    // spare capacity, written through a raw pointer (never read), and LZ4 writes at most
    // `bound` bytes there, returning how many (0 only where the bound did not hold).
    let written = unsafe {
        LZ4_compress_default(
            input.as_ptr() as *const c_char,
            out.as_mut_ptr().add(at) as *mut c_char,
            len,
            bound,
        )
    };
    if written <= 0 {
        return Err(TooLarge(input.len()));
    }
    // SAFETY: LZ4 initialised the `written` bytes after `at`.
    unsafe { out.set_len(at + written as usize) };
    Ok(())
}

/// `page` as polars' `compress(page, Vec::new(), CompressionOptions::Lz4Raw)` gives it: a V2
/// data page's levels stay uncompressed before its values' block.
pub(crate) fn compress(page: Page) -> Result<CompressedPage, TooLarge> {
    Ok(match page {
        Page::Data(page) => {
            let bytes = page.buffer();
            let levels = match page.header() {
                DataPageHeader::V1(_) => 0,
                DataPageHeader::V2(h) => {
                    let sum = i64::from(h.repetition_levels_byte_length)
                        + i64::from(h.definition_levels_byte_length);
                    usize::try_from(sum).map_or(0, |l| l.min(bytes.len()))
                }
            };
            let mut out = Vec::new();
            out.extend_from_slice(&bytes[..levels]);
            append_block(&bytes[levels..], &mut out)?;
            CompressedPage::Data(CompressedDataPage::new(
                page.header().clone(),
                CowBuffer::Owned(out),
                Compression::Lz4Raw,
                bytes.len(),
                page.descriptor.clone(),
                // polars' pages for writing always say their rows
                page.num_rows.unwrap_or(page.num_values()),
            ))
        }
        Page::Dict(page) => {
            let mut out = Vec::new();
            append_block(&page.buffer, &mut out)?;
            CompressedPage::Dict(CompressedDictPage::new(
                CowBuffer::Owned(out),
                Compression::Lz4Raw,
                page.buffer.len(),
                page.num_values,
                page.is_sorted,
            ))
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use polars_parquet::parquet::compression::{compress as polars_compress, CompressionOptions};

    /// Inputs LZ4 treats differently: empty, shorter than its minimum match, incompressible,
    /// runs, a repeating record, and one past its 64 KiB hash window.
    fn inputs() -> Vec<Vec<u8>> {
        let mut x = 0x2545_F491_4F6C_DD1Du64;
        let mut noise = |n: usize| -> Vec<u8> {
            (0..n)
                .map(|_| {
                    x ^= x << 13;
                    x ^= x >> 7;
                    x ^= x << 17;
                    x as u8
                })
                .collect()
        };
        let record: Vec<u8> = (0..200_000).map(|i| [7u8, 0, 0, 1, 42, 9][i % 6]).collect();
        let mut mixed = noise(70_000);
        mixed.extend(std::iter::repeat_n(0u8, 70_000));
        mixed.extend(noise(1000));
        vec![
            vec![],
            vec![5],
            b"abcdefghijkl".to_vec(),
            noise(100_000),
            vec![0; 1 << 20],
            record,
            mixed,
        ]
    }

    #[test]
    fn blocks_are_polars_bytes_and_decompress_to_their_input() {
        for input in inputs() {
            let mut polars = Vec::new();
            polars_compress(CompressionOptions::Lz4Raw, &input, &mut polars).unwrap();
            // appended after bytes already there, as a V2 page's levels are
            let mut ours = b"levels".to_vec();
            append_block(&input, &mut ours).unwrap();
            assert_eq!(&ours[..6], b"levels");
            assert!(ours[6..] == polars[..], "{} bytes", input.len());
            let back = lz4::block::decompress(&ours[6..], Some(input.len().max(1) as i32)).unwrap();
            assert!(back == input, "{} bytes round trip", input.len());
        }
    }
}

//! A whole zlib stream inflated in one call by libdeflate (which checks its Adler-32) into a
//! buffer of the size its container claims: faster than a streaming inflater
//! (benches/README.md). BLF's containers and MF4's `##DZ` blocks read a stream this does not
//! take again with flate2, which names the fault.

/// Deflate's highest ratio (258-byte matches coded in 2 bits): no stream of n bytes inflates
/// to more than 1032 n, so a larger claim is damage and is not allocated up front.
const MAX_RATIO: u64 = 1032;

/// `input` inflated into `out`, made `claimed` bytes long first (what it held is overwritten)
/// and cut to the bytes the stream gave: `Some` of that count, or `None` (`out` then holds
/// anything) where the stream is damaged, runs past `claimed`, or `claimed` is out of its reach.
pub(crate) fn inflate_whole(
    input: &[u8],
    claimed: usize,
    out: &mut Vec<u8>,
    decompressor: &mut Option<libdeflater::Decompressor>,
) -> Option<usize> {
    if claimed as u64 > (input.len() as u64).saturating_mul(MAX_RATIO) {
        return None;
    }
    resize_for_overwrite(out, claimed);
    let d = decompressor.get_or_insert_with(libdeflater::Decompressor::new);
    let n = d.zlib_decompress(input, out).ok()?;
    out.truncate(n);
    Some(n)
}

/// `buf` made `n` bytes long, reusing what it holds: every byte is written before it is read.
pub(crate) fn resize_for_overwrite(buf: &mut Vec<u8>, n: usize) {
    if buf.len() < n {
        buf.resize(n, 0);
    } else {
        buf.truncate(n);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    fn zlib(data: &[u8]) -> Vec<u8> {
        let mut z = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::best());
        z.write_all(data).unwrap();
        z.finish().unwrap()
    }

    #[test]
    fn a_stream_fills_its_claim_or_says_none() {
        let data: Vec<u8> = (0..100_000u32).map(|k| (k % 251) as u8).collect();
        let stream = zlib(&data);
        let mut d = None;
        // A buffer that held more, and one that held less: either way the stream's bytes.
        for mut out in [vec![0xAA; 200_000], vec![0x55; 10]] {
            assert_eq!(
                inflate_whole(&stream, data.len(), &mut out, &mut d),
                Some(data.len())
            );
            assert!(out == data);
        }
        // A claim too long gives the stream's own length; one too short is refused.
        let mut out = Vec::new();
        assert_eq!(
            inflate_whole(&stream, data.len() + 7, &mut out, &mut d),
            Some(data.len())
        );
        assert!(out == data);
        assert_eq!(
            inflate_whole(&stream, data.len() - 1, &mut out, &mut d),
            None
        );
        // The Adler-32 damaged.
        let mut bad = stream.clone();
        let n = bad.len();
        bad[n - 1] ^= 1;
        assert_eq!(inflate_whole(&bad, data.len(), &mut out, &mut d), None);
    }

    #[test]
    fn a_claim_past_deflates_reach_is_not_allocated() {
        // 1 MiB of zeros deflates best to ~1 KiB: 1032 bytes out per byte in at most.
        let zeros = vec![0u8; 1 << 20];
        let stream = zlib(&zeros);
        let reach = stream.len() * MAX_RATIO as usize;
        let mut out = Vec::new();
        assert_eq!(inflate_whole(&stream, reach + 1, &mut out, &mut None), None);
        assert_eq!(out.capacity(), 0, "a claim out of reach allocated");
        assert_eq!(
            inflate_whole(&stream, reach, &mut out, &mut None),
            Some(zeros.len())
        );
        assert!(out == zeros);
    }
}

#![no_main]
//! The block line splitter against `split`: whatever the bytes and however the reads fall
//! (the first byte sets the read size), the same lines in the same order, the byte count exact.
use guidance_ingest::text::for_each_line;
use libfuzzer_sys::fuzz_target;

struct Chunked<'a> {
    data: &'a [u8],
    chunk: usize,
}

impl std::io::Read for Chunked<'_> {
    fn read(&mut self, out: &mut [u8]) -> std::io::Result<usize> {
        let n = self.chunk.min(out.len()).min(self.data.len());
        out[..n].copy_from_slice(&self.data[..n]);
        self.data = &self.data[n..];
        Ok(n)
    }
}

fuzz_target!(|data: &[u8]| {
    let Some((&c, text)) = data.split_first() else {
        return;
    };
    let mut got: Vec<Vec<u8>> = Vec::new();
    let total = for_each_line(
        Chunked { data: text, chunk: c as usize + 1 },
        |line, _| {
            got.push(line.to_vec());
            Ok::<(), std::io::Error>(())
        },
        |e| e,
    )
    .unwrap();
    assert_eq!(total, text.len() as u64);
    let mut want: Vec<Vec<u8>> = text.split_inclusive(|&b| b == b'\n').map(<[u8]>::to_vec).collect();
    if text.is_empty() {
        want.clear();
    }
    assert_eq!(got, want);
});

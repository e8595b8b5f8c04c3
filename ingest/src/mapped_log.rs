//! A plain text log read through windows of its mapping: the parser reads the file's pages
//! where they lie in the page cache and the hashing thread reads the same pages, where a
//! stream copied every byte twice, into the reader's buffer and again for the hash
//! (benches/README.md). Windows are mapped one after another, so memory holds a few of them,
//! not the file.

use crate::ingest_run::IngestError;
use guidance_run::{InputFile, SharedBlockHasher, SharedBytes};
use std::cell::Cell;
use std::fs::File;
use std::path::Path;
use std::sync::Arc;

/// Bytes mapped at once; a window holding no line end is mapped again twice as long.
const WINDOW: usize = 4 << 20;

/// Runs of whole lines of a log, handed out in order.
pub trait LineBlocks {
    /// Every run of whole lines to `block`, in order: each run ends at a line end, but for
    /// the last when the log does not end with one.
    fn for_each(
        &mut self,
        block: &mut dyn FnMut(&[u8]) -> Result<(), IngestError>,
    ) -> Result<(), IngestError>;
}

/// A mapped plain file's runs of lines, hashed as they are mapped.
pub struct MappedLines<'a> {
    file: &'a File,
    path: &'a Path,
    /// The file's length when opened: what is read and hashed. A log that grows meanwhile is
    /// read as it was; one cut short meanwhile may end the process (SIGBUS), as it would any
    /// program reading a mapped file.
    len: u64,
    /// The file's bytes read so far, for progress.
    read: &'a Cell<u64>,
    hasher: SharedBlockHasher,
}

impl<'a> MappedLines<'a> {
    pub fn new(file: &'a File, path: &'a Path, len: u64, read: &'a Cell<u64>) -> Self {
        MappedLines {
            file,
            path,
            len,
            read,
            hasher: SharedBlockHasher::start(),
        }
    }

    fn io(&self, source: std::io::Error) -> IngestError {
        IngestError::Io {
            path: self.path.display().to_string(),
            source,
        }
    }

    /// The `n` bytes from `at`, mapped read-only with their page tables filled at once (one
    /// call, where each page touched first would be a fault).
    fn window(&self, at: u64, n: usize) -> Result<SharedBytes, IngestError> {
        // SAFETY: a read-only map. A log changed underneath us while it is read is not one
        // ingest promises to read right; cut short, it may end the process (SIGBUS), as it
        // would any program reading a mapped file (the `len` field's note).
        let map = unsafe {
            memmap2::MmapOptions::new()
                .offset(at)
                .len(n)
                .populate()
                .map(self.file)
        }
        .map_err(|e| self.io(e))?;
        Ok(Arc::new(map))
    }

    /// The manifest's entry: every byte of the file as opened hashed, including any the
    /// parser did not reach.
    pub fn finish(mut self) -> Result<InputFile, IngestError> {
        let mut at = self.hasher.bytes();
        while at < self.len {
            let n = (self.len - at).min(WINDOW as u64) as usize;
            let w = self.window(at, n)?;
            self.hasher.hash(&w, 0..n);
            at += n as u64;
        }
        Ok(self.hasher.finish(self.path))
    }
}

impl LineBlocks for MappedLines<'_> {
    fn for_each(
        &mut self,
        block: &mut dyn FnMut(&[u8]) -> Result<(), IngestError>,
    ) -> Result<(), IngestError> {
        // `at`: the first byte not yet handed out; the hash has covered everything mapped.
        let (mut at, mut size) = (0u64, WINDOW);
        while at < self.len {
            let n = (self.len - at).min(size as u64) as usize;
            let w = self.window(at, n)?;
            let hashed = self.hasher.bytes();
            if hashed < at + n as u64 {
                self.hasher.hash(&w, (hashed - at) as usize..n);
            }
            let bytes = (*w).as_ref();
            let end = if at + n as u64 == self.len {
                n
            } else {
                match memchr::memrchr(b'\n', bytes) {
                    Some(last) => last + 1,
                    None => {
                        // one line longer than the window: a longer one, not a split line
                        size *= 2;
                        continue;
                    }
                }
            };
            // counted as handed out: the progress reaches a window's end as its lines start
            self.read.set(at + end as u64);
            block(&bytes[..end])?;
            at += end as u64;
            size = WINDOW;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The runs `MappedLines` hands out of `log`, and its manifest entry.
    fn runs(log: &[u8]) -> (Vec<Vec<u8>>, InputFile) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("x.log");
        std::fs::write(&path, log).unwrap();
        let file = File::open(&path).unwrap();
        let read = Cell::new(0);
        let mut m = MappedLines::new(&file, &path, log.len() as u64, &read);
        let mut got = Vec::new();
        m.for_each(&mut |b| {
            got.push(b.to_vec());
            Ok(())
        })
        .unwrap();
        assert_eq!(read.get(), log.len() as u64, "progress reaches the end");
        (got, m.finish().unwrap())
    }

    #[test]
    fn runs_of_whole_lines_cover_the_log_and_hash_it_whole() {
        // Logs within a window, across several (lines of every length, one longer than a
        // window), with and without a final line end: the runs end at line ends, join to the
        // log, and the hash is the one of its bytes whole.
        let mut across = Vec::new();
        let mut k = 0usize;
        while across.len() < 3 * WINDOW + 12_345 {
            across.extend(std::iter::repeat_n(b'a' + (k % 26) as u8, k * 7919 % 300));
            across.push(b'\n');
            k += 1;
        }
        let mut long = b"(1.0) can0 123#00\n".to_vec();
        long.extend(std::iter::repeat_n(b'x', WINDOW + 3 * 4096 + 17));
        long.extend_from_slice(b"\n(2.0) can0 124#01");
        // A line past two windows (mapped twice again), then one past a window whose start
        // the hash has already passed: the next window is hashed from the middle on.
        let mut longer = b"a\n".to_vec();
        longer.extend(std::iter::repeat_n(b'x', 2 * WINDOW + 10));
        longer.push(b'\n');
        longer.extend(std::iter::repeat_n(b'y', 2 * WINDOW + 5));
        longer.push(b'\n');
        for log in [
            b"(1.0) can0 123#00\n".to_vec(),
            b"no line end".to_vec(),
            across.clone(),
            [&across[..], b"tail without a line end"].concat(),
            long,
            longer,
        ] {
            let (got, entry) = runs(&log);
            assert_eq!(got.concat(), log);
            for r in &got[..got.len() - 1] {
                assert_eq!(r.last(), Some(&b'\n'), "a run ends at a line end");
            }
            // the one-call hash of the bytes whole, not window by window
            let whole = InputFile::of_bytes("x.log", &log);
            assert_eq!(
                (entry.sha256, entry.bytes),
                (whole.sha256, log.len() as u64)
            );
        }
    }

    #[test]
    fn a_parse_that_stops_early_still_hashes_the_whole_file() {
        let log: Vec<u8> = (0..2 * WINDOW + 99)
            .map(|i| if i % 61 == 60 { b'\n' } else { b'7' })
            .collect();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("x.log");
        std::fs::write(&path, &log).unwrap();
        let file = File::open(&path).unwrap();
        let read = Cell::new(0);
        let mut m = MappedLines::new(&file, &path, log.len() as u64, &read);
        let stop = m.for_each(&mut |_| {
            Err(IngestError::Empty {
                path: "stop".into(),
            })
        });
        assert!(stop.is_err());
        let whole = InputFile::of_bytes("x.log", &log);
        assert_eq!(m.finish().unwrap().sha256, whole.sha256);
    }
}

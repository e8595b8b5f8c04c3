//! A log that can be read only once: a pipe, a FIFO, a terminal or another device
//! (`zstdcat run.log.zst | guidance ingest /dev/stdin`). Opening its path again would not give
//! its start again, so it is opened once: detection reads its first bytes through
//! [`PipedLog::read_from_start`], which keeps them, and the reading pass gets them again ahead of
//! the rest ([`PipedLog::into_stream`]). The manifest's hash and size are of every byte read.

use std::cell::RefCell;
use std::fs::File;
use std::io::{Chain, Cursor, Read};
use std::path::Path;

/// A log opened once, with the bytes read from it so far.
pub(crate) struct PipedLog {
    read: RefCell<Kept>,
}

struct Kept {
    file: File,
    /// Every byte read from `file` so far, in order.
    head: Vec<u8>,
    /// The most `head` may hold: past it, detection has read far more than any log needs.
    most: usize,
}

/// The most of a piped log detection keeps: a compressed log shows its first 8 KiB of text
/// after one block (bzip2's, at most 900 kB); a stream that gives nothing for this long
/// (millions of empty gzip members) is refused rather than held.
const MOST_KEPT: usize = 64 << 20;

impl PipedLog {
    /// The log at `path` opened, where it is not a regular file (nor a folder): a regular
    /// file is opened afresh by each pass instead, and mapped where it can be. Opened first
    /// and asked what it is after: a path looked at and then opened could be two things (and
    /// on Windows looking at a named pipe connects to it).
    pub(crate) fn open(path: &Path) -> std::io::Result<Option<PipedLog>> {
        Self::open_keeping(path, MOST_KEPT)
    }

    /// As [`open`](Self::open), keeping at most `most` bytes for detection.
    fn open_keeping(path: &Path, most: usize) -> std::io::Result<Option<PipedLog>> {
        let file = File::open(path)?;
        let meta = file.metadata()?;
        if meta.is_file() || meta.is_dir() {
            return Ok(None);
        }
        Ok(Some(PipedLog {
            read: RefCell::new(Kept {
                file,
                head: Vec::new(),
                most,
            }),
        }))
    }

    /// A reader from the log's first byte: the bytes kept, then more from the log, kept too.
    pub(crate) fn read_from_start(&self) -> FromStart<'_> {
        FromStart { log: self, at: 0 }
    }

    /// The whole log as one stream: the bytes kept, then the rest, no longer kept.
    pub(crate) fn into_stream(self) -> Chain<Cursor<Vec<u8>>, File> {
        let Kept { file, head, .. } = self.read.into_inner();
        Cursor::new(head).chain(file)
    }
}

/// Why detection stopped reading a piped log: this many bytes kept and still no format.
#[derive(Debug)]
pub(crate) struct NoFormatWithin(pub(crate) usize);

impl std::fmt::Display for NoFormatWithin {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        write!(f, "its first {} MiB show no log", self.0 >> 20)
    }
}

impl std::error::Error for NoFormatWithin {}

/// A reader of a [`PipedLog`] from its start.
pub(crate) struct FromStart<'a> {
    log: &'a PipedLog,
    at: usize,
}

impl Read for FromStart<'_> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let mut kept = self.log.read.borrow_mut();
        let n = if self.at < kept.head.len() {
            let n = buf.len().min(kept.head.len() - self.at);
            buf[..n].copy_from_slice(&kept.head[self.at..self.at + n]);
            n
        } else {
            let room = kept.most - kept.head.len();
            if room == 0 {
                return Err(std::io::Error::other(NoFormatWithin(kept.most)));
            }
            let want = buf.len().min(room);
            let n = kept.file.read(&mut buf[..want])?;
            kept.head.extend_from_slice(&buf[..n]);
            n
        };
        self.at += n;
        Ok(n)
    }
}

#[cfg(all(test, unix))]
mod tests {
    use super::*;
    use std::io::Write;

    /// A FIFO at `dir/name` fed `data` by a thread (which ends once it is read whole).
    fn fifo_with(
        dir: &Path,
        name: &str,
        data: Vec<u8>,
    ) -> (std::path::PathBuf, std::thread::JoinHandle<()>) {
        let path = dir.join(name);
        let status = std::process::Command::new("mkfifo")
            .arg(&path)
            .status()
            .unwrap();
        assert!(status.success(), "mkfifo");
        let p = path.clone();
        let writer = std::thread::spawn(move || {
            // A reader that stops early closes its end: the write fails, which is fine.
            let _ = File::create(&p).and_then(|mut f| f.write_all(&data));
        });
        (path, writer)
    }

    /// `check` on a thread given a minute: a FIFO opened again after its writer is gone
    /// waits for ever, which fails here instead.
    fn within_a_minute(check: impl FnOnce() + Send + 'static) {
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            check();
            let _ = tx.send(());
        });
        rx.recv_timeout(std::time::Duration::from_secs(60))
            .expect("the check ends (it panicked, or a read waits for ever)");
    }

    #[test]
    fn readers_from_the_start_see_the_same_bytes_and_the_stream_all_of_them() {
        within_a_minute(readers_from_the_start);
    }

    fn readers_from_the_start() {
        let tmp = tempfile::tempdir().unwrap();
        let data: Vec<u8> = (0..300_000u32).map(|k| (k * 7 + k / 251) as u8).collect();
        let (path, writer) = fifo_with(tmp.path(), "log", data.clone());
        let log = PipedLog::open(&path).unwrap().expect("a FIFO is read once");
        // Two readers, each from the start, interleaved and to different depths.
        let (mut a, mut b) = (log.read_from_start(), log.read_from_start());
        let mut first = vec![0u8; 10];
        a.read_exact(&mut first).unwrap();
        let mut second = vec![0u8; 70_000];
        b.read_exact(&mut second).unwrap();
        let mut more = vec![0u8; 5];
        a.read_exact(&mut more).unwrap();
        assert_eq!(first, data[..10]);
        assert_eq!(second, data[..70_000]);
        assert_eq!(more, data[10..15]);
        let mut whole = Vec::new();
        log.into_stream().read_to_end(&mut whole).unwrap();
        writer.join().unwrap();
        assert_eq!(whole.len(), data.len());
        assert!(whole == data, "the stream is the log from its start");
    }

    /// A stream that gives detection nothing for longer than the most kept: an error, not a
    /// head held without end.
    #[test]
    fn detection_keeps_at_most_its_bound() {
        within_a_minute(|| {
            let tmp = tempfile::tempdir().unwrap();
            let data = vec![b' '; 5 << 20];
            let (path, writer) = fifo_with(tmp.path(), "log", data);
            let log = PipedLog::open_keeping(&path, 1 << 20)
                .unwrap()
                .expect("piped");
            let mut r = log.read_from_start();
            let mut got = Vec::new();
            let e = r.read_to_end(&mut got).unwrap_err();
            assert_eq!(got.len(), 1 << 20);
            let why = e.get_ref().and_then(|e| e.downcast_ref::<NoFormatWithin>());
            assert_eq!(why.map(|w| w.0), Some(1 << 20), "{e}");
            // What was kept still reads again from the start.
            let mut again = vec![0u8; 100];
            log.read_from_start().read_exact(&mut again).unwrap();
            assert!(again.iter().all(|&b| b == b' '));
            drop(log);
            writer.join().unwrap();
        });
    }

    #[test]
    fn a_regular_file_or_a_folder_is_not_piped() {
        let tmp = tempfile::tempdir().unwrap();
        let f = tmp.path().join("log");
        std::fs::write(&f, b"(1.0) can0 123#00\n").unwrap();
        assert!(PipedLog::open(&f).unwrap().is_none());
        assert!(PipedLog::open(tmp.path()).unwrap().is_none());
        assert!(PipedLog::open(&tmp.path().join("missing")).is_err());
    }
}

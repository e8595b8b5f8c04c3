//! A log read as it grows, like `tail -F`: complete lines as they arrive (a partial last line
//! waits for its end), and a file that is truncated or replaced under its name is reopened from
//! its start and said so.

use sha2::{Digest, Sha256};
use std::fs::File;
use std::io::{Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};

/// What one poll of the log found.
#[derive(Debug, PartialEq)]
pub enum Event {
    /// Bytes arrived (their complete lines were handed over).
    Grew,
    /// Nothing new.
    Idle,
    /// The file under the name is not the one being read, or it was cut shorter than what was
    /// read: it is read again from its start. Says which.
    Replaced(&'static str),
}

/// Which file a name holds: device and inode where the system has them.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct FileId(u64, u64);

fn file_id(meta: &std::fs::Metadata) -> FileId {
    #[cfg(unix)]
    {
        use std::os::unix::fs::MetadataExt;
        FileId(meta.dev(), meta.ino())
    }
    #[cfg(not(unix))]
    {
        // No stable file index in std elsewhere: the creation time tells a new file.
        let created = meta
            .created()
            .ok()
            .and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok())
            .map_or(0, |d| d.as_nanos() as u64);
        FileId(created, 0)
    }
}

pub struct Follower {
    path: PathBuf,
    file: Option<(File, FileId)>,
    /// Bytes read from the open file.
    pos: u64,
    /// A partial last line, waiting for its end.
    pending: Vec<u8>,
    /// The line number within the open file of the next line.
    lineno: u64,
    block: Vec<u8>,
    hasher: Sha256,
    bytes: u64,
}

impl Follower {
    /// Follows `path`; it need not exist yet (it is opened when it appears).
    pub fn new(path: &Path) -> Self {
        Follower {
            path: path.to_path_buf(),
            file: None,
            pos: 0,
            pending: Vec::new(),
            lineno: 0,
            block: vec![0; 1 << 16],
            hasher: Sha256::new(),
            bytes: 0,
        }
    }

    /// Whether a file is open (the log has appeared).
    pub fn is_open(&self) -> bool {
        self.file.is_some()
    }

    /// Every byte read so far, over every file followed: its count and sha256.
    pub fn digest(&self) -> (u64, String) {
        let d = self.hasher.clone().finalize();
        (self.bytes, d.iter().map(|b| format!("{b:02x}")).collect())
    }

    /// Reads what is new and hands each complete line (without `\n`) to `line` with its line
    /// number in its file; on reaching the end, checks whether the name still holds the file.
    pub fn poll(&mut self, line: &mut dyn FnMut(&[u8], u64)) -> std::io::Result<Event> {
        if self.file.is_none() && !self.open()? {
            return Ok(Event::Idle);
        }
        // One block a poll: what it brought is decoded and alerted before the next is read, so
        // a long backlog (a watch started on an hour of log) neither holds back the first
        // alerts nor is held in memory whole, and a stop is seen between blocks.
        let (f, _) = self.file.as_mut().expect("open");
        let n = f.read(&mut self.block)?;
        if n > 0 {
            self.pos += n as u64;
            self.bytes += n as u64;
            self.hasher.update(&self.block[..n]);
            self.split(n, line);
            return Ok(Event::Grew);
        }
        self.check_name()
    }

    /// [`Follower::poll`], or where `finish` the last line, which has no newline yet, handed
    /// over as it is (the watch is closing: ingest would read it too).
    pub fn poll_or_finish(
        &mut self,
        finish: bool,
        line: &mut dyn FnMut(&[u8], u64),
    ) -> std::io::Result<Event> {
        if !finish {
            return self.poll(line);
        }
        if !self.pending.is_empty() {
            self.lineno += 1;
            let last = std::mem::take(&mut self.pending);
            line(&last, self.lineno);
        }
        Ok(Event::Idle)
    }

    /// Splits the block's `n` bytes into lines after what was pending.
    fn split(&mut self, n: usize, line: &mut dyn FnMut(&[u8], u64)) {
        let mut rest = &self.block[..n];
        while let Some(k) = memchr::memchr(b'\n', rest) {
            self.lineno += 1;
            if self.pending.is_empty() {
                line(&rest[..k], self.lineno);
            } else {
                self.pending.extend_from_slice(&rest[..k]);
                line(&self.pending, self.lineno);
                self.pending.clear();
            }
            rest = &rest[k + 1..];
        }
        self.pending.extend_from_slice(rest);
    }

    /// At the end of the open file: the name may now hold another file, or a shorter one.
    fn check_name(&mut self) -> std::io::Result<Event> {
        let meta = match std::fs::metadata(&self.path) {
            Ok(m) => m,
            // Moved away and not yet replaced: keep the old file until a new one appears.
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Event::Idle),
            Err(e) => return Err(e),
        };
        let (_, id) = self.file.as_ref().expect("open");
        if file_id(&meta) != *id {
            self.file = None;
            self.open()?;
            return Ok(Event::Replaced("replaced by another file"));
        }
        // A pipe or a device (`candump -L can0 | guidance watch --follow /dev/stdin`) has no
        // length to be cut shorter than, and cannot be read again from its start.
        if meta.is_file() && meta.len() < self.pos {
            let (f, _) = self.file.as_mut().expect("open");
            f.seek(SeekFrom::Start(0))?;
            self.restart();
            return Ok(Event::Replaced("truncated"));
        }
        Ok(Event::Idle)
    }

    fn restart(&mut self) {
        self.pos = 0;
        self.pending.clear();
        self.lineno = 0;
    }

    /// Opens the file at the name, if there is one.
    fn open(&mut self) -> std::io::Result<bool> {
        match File::open(&self.path) {
            Ok(f) => {
                let id = file_id(&f.metadata()?);
                self.file = Some((f, id));
                self.restart();
                Ok(true)
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(false),
            Err(e) => Err(e),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    fn lines(f: &mut Follower) -> (Event, Vec<(String, u64)>) {
        let mut got = Vec::new();
        let ev = f
            .poll(&mut |l, n| got.push((String::from_utf8_lossy(l).into_owned(), n)))
            .unwrap();
        (ev, got)
    }

    /// A FIFO followed (as `/dev/stdin` from a pipe is): its lines as they come, and once
    /// its writer is gone, idle, not an error from seeking a pipe.
    #[cfg(unix)]
    #[test]
    fn a_pipe_is_followed_to_its_end_and_then_idles() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("fifo");
        let made = std::process::Command::new("mkfifo")
            .arg(&p)
            .status()
            .unwrap();
        assert!(made.success());
        let writer = {
            let p = p.clone();
            std::thread::spawn(move || {
                let mut w = File::create(&p).unwrap();
                w.write_all(b"one\ntwo\nthr").unwrap();
                w.flush().unwrap();
                std::thread::sleep(std::time::Duration::from_millis(50));
                w.write_all(b"ee\n").unwrap();
            })
        };
        let mut f = Follower::new(&p);
        let mut got = Vec::new();
        let until = std::time::Instant::now() + std::time::Duration::from_secs(60);
        while got.len() < 3 {
            assert!(std::time::Instant::now() < until, "lines so far: {got:?}");
            let (_, lines) = lines(&mut f);
            got.extend(lines);
        }
        writer.join().unwrap();
        assert_eq!(
            got,
            [("one".into(), 1), ("two".into(), 2), ("three".into(), 3)]
        );
        // The writer gone: the end of the pipe, read again and again, is nothing new.
        for _ in 0..3 {
            assert_eq!(lines(&mut f), (Event::Idle, vec![]));
        }
        assert_eq!(f.digest().0, 14);
    }

    #[test]
    fn partial_lines_wait_and_a_truncated_or_replaced_file_is_read_again() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("log");
        let mut f = Follower::new(&p);
        assert_eq!(lines(&mut f).0, Event::Idle, "not there yet");
        let mut w = File::create(&p).unwrap();
        w.write_all(b"one\ntw").unwrap();
        assert_eq!(lines(&mut f), (Event::Grew, vec![("one".into(), 1)]));
        assert_eq!(
            lines(&mut f),
            (Event::Idle, vec![]),
            "the partial line waits"
        );
        w.write_all(b"o\nthree\n").unwrap();
        assert_eq!(
            lines(&mut f),
            (Event::Grew, vec![("two".into(), 2), ("three".into(), 3)])
        );
        // cut shorter than what was read (copytruncate), then written again
        w.set_len(0).unwrap();
        drop(w);
        let mut w = std::fs::OpenOptions::new().append(true).open(&p).unwrap();
        w.write_all(b"a\n").unwrap();
        assert_eq!(lines(&mut f), (Event::Replaced("truncated"), vec![]));
        assert_eq!(lines(&mut f), (Event::Grew, vec![("a".into(), 1)]));
        // replaced under its name by another file
        let q = dir.path().join("log.new");
        std::fs::write(&q, b"x\ny\n").unwrap();
        std::fs::rename(&q, &p).unwrap();
        assert_eq!(
            lines(&mut f),
            (Event::Replaced("replaced by another file"), vec![])
        );
        assert_eq!(
            lines(&mut f),
            (Event::Grew, vec![("x".into(), 1), ("y".into(), 2)])
        );
        let (bytes, sha) = f.digest();
        assert_eq!(bytes, 14 + 2 + 4);
        let mut h = Sha256::new();
        h.update(b"one\ntwo\nthree\na\nx\ny\n");
        let want: String = h.finalize().iter().map(|b| format!("{b:02x}")).collect();
        assert_eq!(sha, want);
    }

    /// A backlog is handed over a block at a time (each poll one block), and at close the last
    /// line without its newline is handed over too, numbered after the others.
    #[test]
    fn a_backlog_comes_a_block_a_poll_and_the_last_unterminated_line_at_close() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("log");
        let n = 20_000;
        let mut text: String = (0..n).map(|k| format!("line {k}\n")).collect();
        text.push_str("no newline");
        std::fs::write(&p, &text).unwrap();
        let mut f = Follower::new(&p);
        let (mut polls, mut got) = (0, Vec::new());
        loop {
            let (ev, l) = lines(&mut f);
            if ev == Event::Idle {
                break;
            }
            assert!(
                l.len() < n,
                "one poll read {} lines: more than a block",
                l.len()
            );
            polls += 1;
            got.extend(l);
        }
        assert_eq!(polls, text.len().div_ceil(1 << 16));
        assert_eq!(got.len(), n);
        assert_eq!(got[n - 1], (format!("line {}", n - 1), n as u64));
        let mut last = Vec::new();
        let ev = f
            .poll_or_finish(true, &mut |l, k| {
                last.push((String::from_utf8_lossy(l).into_owned(), k))
            })
            .unwrap();
        assert_eq!(ev, Event::Idle);
        assert_eq!(last, vec![("no newline".to_string(), n as u64 + 1)]);
        // handed over once
        let mut again = 0;
        f.poll_or_finish(true, &mut |_, _| again += 1).unwrap();
        assert_eq!(again, 0);
    }
}

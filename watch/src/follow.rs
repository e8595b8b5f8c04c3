//! A log read as it grows, like `tail -F`: complete lines as they arrive (a partial last line
//! waits for its end), and a file that is truncated or replaced under its name is reopened from
//! its start and said so.

use sha2::{Digest, Sha256};
use std::fs::File;
use std::io::{Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};
use std::sync::mpsc::Receiver;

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
    /// A pipe or a device, read on a thread of its own (a read of a quiet pipe waits for its
    /// next byte, and the watch's loop must go on meanwhile: silent alerts, flushes, a stop):
    /// its blocks as they come, an empty one at its end.
    piped: Option<Receiver<std::io::Result<Vec<u8>>>>,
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
            piped: None,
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
        self.file.is_some() || self.piped.is_some()
    }

    /// Every byte read so far, over every file followed: its count and sha256.
    pub fn digest(&self) -> (u64, String) {
        let d = self.hasher.clone().finalize();
        (self.bytes, d.iter().map(|b| format!("{b:02x}")).collect())
    }

    /// Reads what is new and hands each complete line (without `\n`) to `line` with its line
    /// number in its file; on reaching the end, checks whether the name still holds the file.
    pub fn poll(&mut self, line: &mut dyn FnMut(&[u8], u64)) -> std::io::Result<Event> {
        if !self.is_open() && !self.open()? {
            return Ok(Event::Idle);
        }
        if let Some(blocks) = &self.piped {
            return match blocks.try_recv() {
                Ok(Ok(block)) if !block.is_empty() => {
                    self.take(&block, line);
                    Ok(Event::Grew)
                }
                Ok(Err(e)) => Err(e),
                // Nothing yet, or the end (a pipe is not replaced under its name).
                Ok(Ok(_)) | Err(_) => Ok(Event::Idle),
            };
        }
        // One block a poll: what it brought is decoded and alerted before the next is read, so
        // a long backlog (a watch started on an hour of log) neither holds back the first
        // alerts nor is held in memory whole, and a stop is seen between blocks.
        let (f, _) = self.file.as_mut().expect("open");
        let n = f.read(&mut self.block)?;
        if n > 0 {
            let block = std::mem::take(&mut self.block);
            self.take(&block[..n], line);
            self.block = block;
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

    /// Bytes read: counted, hashed and split into lines after what was pending.
    fn take(&mut self, bytes: &[u8], line: &mut dyn FnMut(&[u8], u64)) {
        self.pos += bytes.len() as u64;
        self.bytes += bytes.len() as u64;
        self.hasher.update(bytes);
        let mut rest = bytes;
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

    /// Opens the file at the name, if there is one; a pipe or a device on a thread that reads
    /// it (opening a FIFO waits for its writer, too).
    fn open(&mut self) -> std::io::Result<bool> {
        match std::fs::metadata(&self.path) {
            Ok(m) if !m.is_file() && !m.is_dir() => {
                self.piped = Some(read_on_a_thread(self.path.clone())?);
                self.restart();
                return Ok(true);
            }
            _ => {}
        }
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

/// A pipe or a device at `path` opened and read on a thread of its own, its blocks sent as
/// they come (a few ahead at most), then an empty one at its end or the error that stopped it.
fn read_on_a_thread(path: PathBuf) -> std::io::Result<Receiver<std::io::Result<Vec<u8>>>> {
    let (tx, rx) = std::sync::mpsc::sync_channel(4);
    std::thread::Builder::new()
        .name("follow-pipe".into())
        .spawn(move || {
            let mut f = match File::open(&path) {
                Ok(f) => f,
                Err(e) => {
                    let _ = tx.send(Err(e));
                    return;
                }
            };
            loop {
                let mut block = vec![0; 1 << 16];
                let got = f.read(&mut block).map(|n| {
                    block.truncate(n);
                    block
                });
                let end = !matches!(&got, Ok(b) if !b.is_empty());
                // Retried where a signal cut the read short; the watch gone, so is the thread.
                if matches!(&got, Err(e) if e.kind() == std::io::ErrorKind::Interrupted) {
                    continue;
                }
                if tx.send(got).is_err() || end {
                    return;
                }
            }
        })?;
    Ok(rx)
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

    /// A FIFO followed (as `/dev/stdin` from a pipe is): its lines as they come; while its
    /// writer is open and quiet, a poll is idle at once (the watch goes on: silent alerts,
    /// flushes, a stop); once the writer is gone, idle, not an error from seeking a pipe.
    #[cfg(unix)]
    #[test]
    fn a_pipe_is_followed_without_waiting_on_it_and_idles_at_its_end() {
        let (done, finished) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            follow_a_pipe();
            let _ = done.send(());
        });
        finished
            .recv_timeout(std::time::Duration::from_secs(60))
            .expect("the follow ends (it panicked, or a poll waited on the pipe)");
    }

    #[cfg(unix)]
    fn follow_a_pipe() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("fifo");
        let made = std::process::Command::new("mkfifo")
            .arg(&p)
            .status()
            .unwrap();
        assert!(made.success());
        let (go_on, quiet) = std::sync::mpsc::channel::<()>();
        let writer = {
            let p = p.clone();
            std::thread::spawn(move || {
                let mut w = File::create(&p).unwrap();
                w.write_all(b"one\ntwo\nthr").unwrap();
                w.flush().unwrap();
                // open and quiet until the test has polled
                quiet.recv().unwrap();
                w.write_all(b"ee\n").unwrap();
            })
        };
        let mut f = Follower::new(&p);
        let mut got = Vec::new();
        let wait_for = |f: &mut Follower, got: &mut Vec<(String, u64)>, n: usize| {
            while got.len() < n {
                let (_, lines) = lines(f);
                got.extend(lines);
                std::thread::sleep(std::time::Duration::from_millis(1));
            }
        };
        wait_for(&mut f, &mut got, 2);
        // The writer open and quiet: each poll comes back, idle.
        for _ in 0..3 {
            assert_eq!(lines(&mut f), (Event::Idle, vec![]));
        }
        go_on.send(()).unwrap();
        wait_for(&mut f, &mut got, 3);
        writer.join().unwrap();
        assert_eq!(
            got,
            [("one".into(), 1), ("two".into(), 2), ("three".into(), 3)]
        );
        // The writer gone: the end of the pipe, again and again, is nothing new.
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

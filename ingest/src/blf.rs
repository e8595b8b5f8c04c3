//! Vector BLF (binary logging format), as CANalyzer/CANoe, Vector loggers and python-can write it.
//!
//! No official specification exists; the layout follows Toby Lorenz' `vector_blf` as python-can's
//! reader documents it. A file is a 144-byte `LOGG` header (its start time a Windows SYSTEMTIME)
//! and `LOBJ` objects, almost all of them `LOG_CONTAINER`s holding zlib-compressed inner
//! objects. An inner object may continue in the next container, so the decompressed bytes are
//! one stream that is parsed as it arrives: memory stays at about one container.
//!
//! Every inner object is a record with a 1-based ordinal: CAN_MESSAGE, CAN_MESSAGE2,
//! CAN_FD_MESSAGE, CAN_FD_MESSAGE_64, CAN_ERROR and CAN_ERROR_EXT are frames; the other object
//! types (markers, app text, statistics) are understood and carry no frame. A damaged container
//! or an object that does not fit is a reject naming its byte offset.

use crate::frame::{len_for_dlc, BusNames, CanFrame};
use crate::record::{Record, Reject, RejectKind};
use std::io::Read;

const FILE_SIGNATURE: &[u8; 4] = b"LOGG";
const OBJECT_SIGNATURE: &[u8; 4] = b"LOBJ";
const BASE_HEADER: usize = 16;

const CAN_MESSAGE: u32 = 1;
const CAN_ERROR: u32 = 2;
const LOG_CONTAINER: u32 = 10;
const CAN_ERROR_EXT: u32 = 73;
const CAN_MESSAGE2: u32 = 86;
const CAN_FD_MESSAGE: u32 = 100;
const CAN_FD_MESSAGE_64: u32 = 101;

const EXTENDED_ID: u32 = 0x8000_0000;
/// A decompressed container larger than this is damage, not data (writers use 128 KiB).
const MAX_CONTAINER: usize = 64 << 20;

#[derive(Debug, thiserror::Error)]
pub enum BlfError<E> {
    #[error("not a BLF file: {0}")]
    NotBlf(String),
    #[error(transparent)]
    Io(std::io::Error),
    /// The consumer of the records failed (writing the run directory).
    #[error(transparent)]
    Sink(E),
}

/// What the file header says.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BlfHeader {
    /// Measurement start (ns since the Unix epoch) when the header's SYSTEMTIME is a date.
    pub start_unix_ns: Option<i64>,
    pub object_count: u32,
}

/// Top-level objects read ahead of the one being parsed, their containers inflating on a
/// thread of their own meanwhile (the cores are two; a container is about 128 KiB).
const INFLATED_AHEAD: usize = 2;

/// A top-level object as read from the file, in file order.
enum TopLevel {
    /// The clean end of the file.
    End,
    /// A container at byte `at`: its bytes as read, then sent to the inflating thread or
    /// inflated here where there is none.
    Container { at: u64, state: Container },
    /// An object outside any container, parsed as an inner one.
    Plain {
        base: [u8; BASE_HEADER],
        body: Vec<u8>,
    },
    /// Damage that ends the file's reading here (the rest is skipped when it is handled).
    Stop(String),
    /// The file could not be read further: the error, returned when it is handled (the
    /// objects before it are handed on first, as they were read).
    Failed(std::io::Error),
    /// The file ends inside the `object_size`-byte object at byte `at`.
    Cut { at: u64, object_size: usize },
}

enum Container {
    Read(Vec<u8>),
    Sent,
    Inflated(Result<Vec<u8>, String>),
}

/// Reads the next top-level object at `offset` (bytes after the file header).
fn read_top_level(r: &mut impl Read, offset: &mut u64) -> std::io::Result<TopLevel> {
    let mut base = [0u8; BASE_HEADER];
    let got = read_full(r, &mut base)?;
    if got == 0 {
        return Ok(TopLevel::End);
    }
    let at = *offset;
    if got < BASE_HEADER || &base[..4] != OBJECT_SIGNATURE {
        let why = if got < BASE_HEADER {
            format!("file ends inside an object header at byte {at} after the file header")
        } else {
            format!("no LOBJ signature at byte {at} after the file header; the rest of the file is not read")
        };
        return Ok(TopLevel::Stop(why));
    }
    let object_size = u32_at(&base, 8) as usize;
    let object_type = u32_at(&base, 12);
    if object_size < BASE_HEADER {
        return Ok(TopLevel::Stop(format!("object at byte {at} claims {object_size} bytes, less than its header; the rest of the file is not read")));
    }
    if object_size > MAX_CONTAINER {
        // Damage, not data (a container holds about 128 KiB): neither allocated nor read.
        return Ok(TopLevel::Stop(format!(
            "object at byte {at} claims {object_size} bytes; the rest of the file is not read"
        )));
    }
    // Top-level objects are padded to 4 bytes. Read as far as the file goes, so a cut file
    // costs what it holds, not what it claims.
    let body_len = object_size - BASE_HEADER + object_size % 4;
    let mut body = Vec::with_capacity(body_len.min(1 << 20));
    let got = r.take(body_len as u64).read_to_end(&mut body)?;
    *offset += (BASE_HEADER + got) as u64;
    let body_len = object_size - BASE_HEADER;
    if got < body_len {
        return Ok(TopLevel::Cut { at, object_size });
    }
    body.truncate(body_len);
    Ok(if object_type == LOG_CONTAINER {
        TopLevel::Container {
            at,
            state: Container::Read(body),
        }
    } else {
        TopLevel::Plain { base, body }
    })
}

/// Reads a whole BLF stream, handing each inner object to `each` as a [`Record`].
///
/// The file is read in order on this thread, up to [`INFLATED_AHEAD`] objects ahead of the one
/// parsed; each container's bytes go to an inflating thread as they are read and come back in
/// order. Records, rejects and errors come out in file order, as one object at a time gives.
pub fn for_each_record<R: Read, E>(
    mut r: R,
    buses: &mut BusNames,
    mut each: impl FnMut(&Record, &BusNames) -> Result<(), E>,
) -> Result<BlfHeader, BlfError<E>> {
    let header = read_file_header(&mut r)?;
    let mut objects = InnerObjects::new(header.start_unix_ns.unwrap_or(0));
    std::thread::scope(|scope| -> Result<(), BlfError<E>> {
        let (jobs, inbox) = std::sync::mpsc::channel::<Vec<u8>>();
        let (answer, answers) = std::sync::mpsc::channel::<Result<Vec<u8>, String>>();
        // Containers' bytes, once parsed, back to the thread to inflate later ones into.
        let (spent, recycled) = std::sync::mpsc::channel::<Vec<u8>>();
        // Where no thread starts, its inbox is dropped with it: every send below then fails
        // and hands the bytes back to be inflated here.
        let _ = std::thread::Builder::new()
            .name("blf-inflate".into())
            .spawn_scoped(scope, move || {
                let mut decompressor = None;
                for body in inbox {
                    let out = recycled.try_recv().unwrap_or_default();
                    let unpacked = unpack_container_into(&body, out, &mut decompressor);
                    if answer.send(unpacked).is_err() {
                        return;
                    }
                }
            });
        let mut offset = 0u64; // bytes of the file after the file header
        let mut ahead = std::collections::VecDeque::new();
        let mut ended = false;
        loop {
            while !ended && ahead.len() <= INFLATED_AHEAD {
                let mut item = read_top_level(&mut r, &mut offset).unwrap_or_else(TopLevel::Failed);
                if let TopLevel::Container { state, .. } = &mut item {
                    let Container::Read(body) = std::mem::replace(state, Container::Sent) else {
                        unreachable!("a container is read before it is sent")
                    };
                    // Without the thread (or with it stopped) the container is inflated here.
                    if let Err(std::sync::mpsc::SendError(body)) = jobs.send(body) {
                        *state = Container::Inflated(unpack_container(&body));
                    }
                }
                ended = !matches!(item, TopLevel::Container { .. } | TopLevel::Plain { .. });
                ahead.push_back(item);
            }
            let Some(item) = ahead.pop_front() else {
                break;
            };
            match item {
                TopLevel::End => break,
                TopLevel::Stop(why) => {
                    objects.ordinal += 1;
                    each(&reject(objects.ordinal, RejectKind::BadRecord, why), buses)
                        .map_err(BlfError::Sink)?;
                    skip_rest(&mut r).map_err(BlfError::Io)?;
                    break;
                }
                TopLevel::Failed(e) => return Err(BlfError::Io(e)),
                TopLevel::Cut { at, object_size } => {
                    objects.ordinal += 1;
                    // One loss, one reject: the cut container and the object begun before it.
                    let begun = objects.pending.len() - objects.consumed;
                    objects.pending.clear();
                    objects.consumed = 0;
                    let why = format!(
                        "file ends inside the {object_size}-byte object at byte {at} ({begun} bytes of an object begun before it are lost with it)"
                    );
                    each(&reject(objects.ordinal, RejectKind::BadRecord, why), buses)
                        .map_err(BlfError::Sink)?;
                    break;
                }
                TopLevel::Container { at, state } => {
                    let unpacked = match state {
                        Container::Inflated(done) => done,
                        _ => answers
                            .recv()
                            .unwrap_or_else(|_| Err("the inflating thread stopped".into())),
                    };
                    match unpacked {
                        Ok(data) => {
                            objects
                                .feed(&data, buses, &mut each)
                                .map_err(BlfError::Sink)?;
                            // A thread gone has no use for it.
                            let _ = spent.send(data);
                        }
                        Err(why) => {
                            objects.ordinal += 1;
                            let why =
                                format!("log container at byte {at}: {why}; its objects are lost");
                            each(&reject(objects.ordinal, RejectKind::BadRecord, why), buses)
                                .map_err(BlfError::Sink)?;
                            // The stream of inner objects breaks here: what was pending is
                            // unusable.
                            objects.pending.clear();
                            objects.consumed = 0;
                            continue;
                        }
                    }
                }
                TopLevel::Plain { base, body } => {
                    objects.push(&base);
                    objects.push(&body);
                    objects.drain(buses, &mut each).map_err(BlfError::Sink)?;
                }
            }
        }
        Ok(())
    })?;
    let left = objects.pending.len() - objects.consumed;
    if left > 0 {
        objects.ordinal += 1;
        let why =
            format!("{left} bytes after the last whole object: the file ends inside an object");
        each(&reject(objects.ordinal, RejectKind::BadRecord, why), buses)
            .map_err(BlfError::Sink)?;
    }
    Ok(header)
}

fn read_file_header<R: Read, E>(r: &mut R) -> Result<BlfHeader, BlfError<E>> {
    let mut head = [0u8; 144];
    let got = read_full(r, &mut head).map_err(BlfError::Io)?;
    if got < 4 || &head[..4] != FILE_SIGNATURE {
        return Err(BlfError::NotBlf("the file does not start with LOGG".into()));
    }
    let header_size = u32_at(&head, 4) as usize;
    if got < 72 || header_size < 72 {
        return Err(BlfError::NotBlf(format!(
            "the file header is {} bytes, expected at least 72",
            got.min(header_size)
        )));
    }
    if header_size > got {
        let mut rest = vec![0u8; header_size - got];
        if read_full(r, &mut rest).map_err(BlfError::Io)? < rest.len() {
            return Err(BlfError::NotBlf("the file ends inside its header".into()));
        }
    } else if header_size < got {
        // A header shorter than 144 bytes: what was read beyond it belongs to the objects.
        return Err(BlfError::NotBlf(format!(
            "a {header_size}-byte file header is not supported (expected 144)"
        )));
    }
    let st: Vec<i64> = (0..8).map(|i| u16_at(&head, 40 + 2 * i) as i64).collect();
    Ok(BlfHeader {
        start_unix_ns: systemtime_ns(st[0], st[1], st[3], st[4], st[5], st[6], st[7]),
        object_count: u32_at(&head, 32),
    })
}

/// A SYSTEMTIME (year, month, day, hour, minute, second, ms), read as UTC as python-can does.
fn systemtime_ns(y: i64, mo: i64, d: i64, h: i64, mi: i64, s: i64, ms: i64) -> Option<i64> {
    if !(1970..=2200).contains(&y)
        || !(1..=12).contains(&mo)
        || !(1..=31).contains(&d)
        || h > 23
        || mi > 59
        || s > 60
        || ms > 999
    {
        return None;
    }
    let days = crate::asc::days_from_civil(y, mo, d);
    Some((((days * 24 + h) * 60 + mi) * 60 + s) * 1_000_000_000 + ms * 1_000_000)
}

fn unpack_container(body: &[u8]) -> Result<Vec<u8>, String> {
    unpack_container_into(body, Vec::new(), &mut None)
}

/// [`unpack_container`] into `out`, a buffer handed back from an earlier container (what it
/// held is overwritten), with one decompressor kept from container to container: a fresh
/// buffer was zeroed to its claim, and a fresh decompressor allocated, for every container.
fn unpack_container_into(
    body: &[u8],
    mut out: Vec<u8>,
    decompressor: &mut Option<libdeflater::Decompressor>,
) -> Result<Vec<u8>, String> {
    if body.len() < 16 {
        return Err(format!(
            "{} bytes, too short for a container header",
            body.len()
        ));
    }
    let method = u16_at(body, 0);
    let size = u32_at(body, 8) as usize;
    let data = &body[16..];
    match method {
        0 => {
            out.clear();
            out.extend_from_slice(data);
            Ok(out)
        }
        2 => {
            if size > MAX_CONTAINER {
                return Err(format!("claims {size} uncompressed bytes"));
            }
            // A stream that runs past the size, or any fault, is read again below, to its end
            // whatever the header said, and the fault named.
            if crate::zlib_whole::inflate_whole(data, size, &mut out, decompressor).is_some() {
                return Ok(out);
            }
            out.clear();
            // Read to the stream's end, so its Adler-32 is checked.
            flate2::read::ZlibDecoder::new(data)
                .take(MAX_CONTAINER as u64 + 1)
                .read_to_end(&mut out)
                .map_err(|e| format!("zlib: {e}"))?;
            if out.len() > MAX_CONTAINER {
                return Err(format!("inflates beyond {MAX_CONTAINER} bytes"));
            }
            Ok(out)
        }
        m => Err(format!(
            "unknown compression method {m} (expected 0 or 2, zlib)"
        )),
    }
}

/// The decompressed stream of inner objects, parsed as whole objects arrive.
struct InnerObjects {
    start_ns: i64,
    ordinal: u64,
    pending: Vec<u8>,
    consumed: usize,
    /// Built once: a finder built for each object costs more than the search.
    signature: memchr::memmem::Finder<'static>,
    /// The record each frame object is read into and handed on from: one returned was
    /// copied three times on its way to the sink (benches/README.md).
    read: Record,
}

impl InnerObjects {
    fn new(start_ns: i64) -> Self {
        InnerObjects {
            start_ns,
            ordinal: 0,
            pending: Vec::new(),
            consumed: 0,
            signature: memchr::memmem::Finder::new(OBJECT_SIGNATURE),
            read: Record::Frame(CanFrame::new(0, 0)),
        }
    }

    fn push(&mut self, data: &[u8]) {
        if self.consumed > 0 {
            self.pending.drain(..self.consumed);
            self.consumed = 0;
        }
        self.pending.extend_from_slice(data);
    }

    /// The whole objects of the bytes pending, parsed and handed on.
    fn drain<E>(
        &mut self,
        buses: &mut BusNames,
        each: &mut impl FnMut(&Record, &BusNames) -> Result<(), E>,
    ) -> Result<(), E> {
        let pending = std::mem::take(&mut self.pending);
        let used = self.parse_objects(&pending[self.consumed..], buses, each);
        self.pending = pending;
        self.consumed += used?;
        Ok(())
    }

    /// A container's inflated bytes, the next of the stream: an object begun in the
    /// containers before completed from its first bytes, the rest parsed where it lies (not
    /// copied behind the bytes pending, ~the whole stream once), what is left of it kept.
    /// The same objects and rejects as [`push`](Self::push) then [`drain`](Self::drain).
    fn feed<E>(
        &mut self,
        mut data: &[u8],
        buses: &mut BusNames,
        each: &mut impl FnMut(&Record, &BusNames) -> Result<(), E>,
    ) -> Result<(), E> {
        while self.pending.len() > self.consumed {
            match self.missing(data) {
                Some(n) if n <= data.len() => {
                    self.push(&data[..n]);
                    data = &data[n..];
                    self.drain(buses, each)?;
                }
                // bytes to skip, or an object longer than this container: as one stream
                _ => {
                    self.push(data);
                    return self.drain(buses, each);
                }
            }
        }
        let used = self.parse_objects(data, buses, each)?;
        self.pending.clear();
        self.consumed = 0;
        self.pending.extend_from_slice(&data[used..]);
        Ok(())
    }

    /// The bytes the object pending lacks, where what is pending is the start of one object
    /// whose header (completed from `data`, the next bytes, where it is cut) has its
    /// signature first and claims a size a container may hold: `None` for anything else,
    /// which is read as one stream with what follows.
    fn missing(&self, data: &[u8]) -> Option<usize> {
        let buf = &self.pending[self.consumed..];
        let mut header = [0u8; BASE_HEADER];
        let held = buf.len().min(BASE_HEADER);
        header[..held].copy_from_slice(&buf[..held]);
        header[held..].copy_from_slice(data.get(..BASE_HEADER - held)?);
        if !header.starts_with(OBJECT_SIGNATURE) {
            return None;
        }
        let object_size = u32_at(&header, 8) as usize;
        ((BASE_HEADER..=MAX_CONTAINER).contains(&object_size) && object_size > buf.len())
            .then(|| object_size - buf.len())
    }

    /// The whole objects of `bytes` (the stream's next bytes, from an object or what is to
    /// be skipped before one) parsed and handed on: how many bytes were used. What is left
    /// is the start of an object that continues in the next container (or up to three
    /// bytes of a signature that may).
    fn parse_objects<E>(
        &mut self,
        bytes: &[u8],
        buses: &mut BusNames,
        each: &mut impl FnMut(&Record, &BusNames) -> Result<(), E>,
    ) -> Result<usize, E> {
        let mut used = 0;
        loop {
            let buf = &bytes[used..];
            if buf.len() < BASE_HEADER {
                return Ok(used);
            }
            // Inner objects are padded per type; the next one starts within a few bytes:
            // looked for there first, then searched for.
            let near = (0..4).find(|&k| buf[k..].starts_with(OBJECT_SIGNATURE));
            let Some(skip) = near.or_else(|| self.signature.find(buf)) else {
                // Keep three bytes: a signature may straddle two containers.
                let lost = buf.len() - 3;
                if lost > 8 {
                    self.ordinal += 1;
                    each(
                        &reject(
                            self.ordinal,
                            RejectKind::BadRecord,
                            format!("{lost} bytes without an object signature skipped"),
                        ),
                        buses,
                    )?;
                }
                used += lost;
                return Ok(used);
            };
            if skip > 8 {
                self.ordinal += 1;
                each(
                    &reject(
                        self.ordinal,
                        RejectKind::BadRecord,
                        format!("{skip} bytes without an object signature skipped"),
                    ),
                    buses,
                )?;
            }
            let obj = &buf[skip..];
            if obj.len() < BASE_HEADER {
                used += skip;
                return Ok(used);
            }
            let object_size = u32_at(obj, 8) as usize;
            if object_size < BASE_HEADER {
                self.ordinal += 1;
                used += skip + 4;
                each(
                    &reject(
                        self.ordinal,
                        RejectKind::BadRecord,
                        format!("object claims {object_size} bytes, less than its header"),
                    ),
                    buses,
                )?;
                continue;
            }
            if obj.len() < object_size {
                used += skip;
                if object_size > MAX_CONTAINER {
                    self.ordinal += 1;
                    used += 4;
                    each(
                        &reject(
                            self.ordinal,
                            RejectKind::BadRecord,
                            format!("object claims {object_size} bytes"),
                        ),
                        buses,
                    )?;
                    continue;
                }
                return Ok(used); // continues in the next container
            }
            self.ordinal += 1;
            let Record::Frame(frame) = &mut self.read else {
                unreachable!("the reused record is a frame")
            };
            let other = parse_object(
                &obj[..object_size],
                self.start_ns,
                self.ordinal,
                buses,
                frame,
            );
            used += skip + object_size;
            each(other.as_ref().unwrap_or(&self.read), buses)?;
        }
    }
}

/// One whole inner object (header and body) read: a frame into `frame` (`None`), or the
/// record it is instead (a reject, or a meta record for an object that is not a frame).
/// Where it gives a record, `frame` holds nothing of use.
fn parse_object(
    obj: &[u8],
    start_ns: i64,
    ordinal: u64,
    buses: &mut BusNames,
    frame: &mut CanFrame,
) -> Option<Record> {
    let header_size = u16_at(obj, 4) as usize;
    let header_version = u16_at(obj, 6);
    let object_type = u32_at(obj, 12);
    let bad = |kind, why: String| Some(reject(ordinal, kind, why));
    let min_header = match header_version {
        1 => 32,
        2 => 40,
        v => {
            return bad(
                RejectKind::Unsupported,
                format!("object header version {v} (expected 1 or 2)"),
            )
        }
    };
    if header_size < min_header || header_size > obj.len() {
        return bad(
            RejectKind::BadRecord,
            format!(
                "object header of {header_size} bytes in a {}-byte object",
                obj.len()
            ),
        );
    }
    let flags = u32_at(obj, 16);
    let ticks = u64_at(obj, 24);
    let body = &obj[header_size..];
    let unit_ns: i64 = match flags {
        1 => 10_000,
        _ => 1, // 2 (one nanosecond); python-can reads anything but 1 so
    };
    let Some(t_ns) = i64::try_from(ticks)
        .ok()
        .and_then(|t| t.checked_mul(unit_ns))
        .and_then(|t| t.checked_add(start_ns))
    else {
        return bad(
            RejectKind::BadTimestamp,
            format!("timestamp {ticks} does not fit the clock"),
        );
    };
    *frame = CanFrame::new(t_ns, ordinal);
    let read = match object_type {
        CAN_MESSAGE | CAN_MESSAGE2 => can_message(body, buses, frame),
        CAN_FD_MESSAGE => can_fd_message(body, buses, frame),
        CAN_FD_MESSAGE_64 => {
            // Where an extended-data offset (from the object's start) is given, the data ends
            // there (python-can #1905).
            let ext = body.get(35).copied().unwrap_or(0) as usize;
            let end = if ext > header_size {
                (ext - header_size).min(body.len())
            } else {
                body.len()
            };
            can_fd_message_64(&body[..end.max(40.min(body.len()))], buses, frame)
        }
        CAN_ERROR | CAN_ERROR_EXT => can_error(object_type, body, buses, frame),
        _ => return Some(Record::Meta),
    };
    read.err().and_then(|why| bad(RejectKind::BadRecord, why))
}

fn need(body: &[u8], n: usize, what: &str) -> Result<(), String> {
    if body.len() < n {
        return Err(format!(
            "{what} body of {} bytes, expected at least {n}",
            body.len()
        ));
    }
    Ok(())
}

/// A frame's bus and identifier.
fn address(f: &mut CanFrame, channel: u16, raw_id: u32, buses: &mut BusNames) {
    f.bus = buses.intern_number(u64::from(channel));
    f.extended = raw_id & EXTENDED_ID != 0;
    f.id = raw_id & 0x1FFF_FFFF;
}

/// CAN_MESSAGE and CAN_MESSAGE2: channel u16, flags u8 (0x80 remote), dlc u8, id u32, data[8].
fn can_message(body: &[u8], buses: &mut BusNames, f: &mut CanFrame) -> Result<(), String> {
    need(body, 16, "CAN_MESSAGE")?;
    address(f, u16_at(body, 0), u32_at(body, 4), buses);
    f.remote = body[2] & 0x80 != 0;
    f.dlc = wire_dlc(body[3]);
    if !f.remote {
        let len = len_for_dlc(f.dlc, false).unwrap_or(8);
        f.len = len as u8;
        // The eight data bytes as one word, those past the length cleared: not a call to
        // copy a few bytes.
        let kept = u64::MAX.checked_shr(64 - 8 * len as u32).unwrap_or(0);
        f.data[..8].copy_from_slice(&(u64_at(body, 8) & kept).to_le_bytes());
    }
    Ok(())
}

/// CAN_FD_MESSAGE: channel u16, flags u8, dlc u8, id u32, frame length u32, bit count u8,
/// FD flags u8 (EDL 1, BRS 2, ESI 4), valid bytes u8, 5 reserved, data[64].
fn can_fd_message(body: &[u8], buses: &mut BusNames, f: &mut CanFrame) -> Result<(), String> {
    need(body, 20, "CAN_FD_MESSAGE")?;
    address(f, u16_at(body, 0), u32_at(body, 4), buses);
    let fd_flags = body[13];
    f.fd = fd_flags & 0x1 != 0;
    f.brs = fd_flags & 0x2 != 0;
    f.esi = fd_flags & 0x4 != 0;
    f.remote = body[2] & 0x80 != 0;
    f.dlc = wire_dlc(body[3]);
    let valid = body[14] as usize;
    fd_payload(f, valid, &body[20..])
}

/// CAN_FD_MESSAGE_64: a 40-byte head (channel u8, dlc u8, valid bytes u8, tx count u8, id u32,
/// frame length u32, flags u32 (0x10 remote, 0x1000 EDL, 0x2000 BRS, 0x4000 ESI), bit rates and
/// offsets, bit count u16, dir u8, ext data offset u8, crc u32), then the data.
fn can_fd_message_64(body: &[u8], buses: &mut BusNames, f: &mut CanFrame) -> Result<(), String> {
    need(body, 40, "CAN_FD_MESSAGE_64")?;
    address(f, body[0] as u16, u32_at(body, 4), buses);
    let flags = u32_at(body, 12);
    f.remote = flags & 0x0010 != 0;
    f.fd = flags & 0x1000 != 0;
    f.brs = flags & 0x2000 != 0;
    f.esi = flags & 0x4000 != 0;
    f.dlc = wire_dlc(body[1]);
    let Some(len) = fd_length(f, body[2] as usize)? else {
        return Ok(());
    };
    // Short data is zero-padded, as CANoe does (the frame's bytes are zero past what is copied).
    let avail = &body[40..];
    let n = avail.len().min(len);
    f.len = len as u8;
    f.data[..n].copy_from_slice(&avail[..n]);
    Ok(())
}

/// A DLC byte as the 4-bit code it stands for: a stored value above 15 (python-can's and
/// vector_blf's test objects fill fields with patterns such as 0x33) is read as 15, the largest
/// code (8 bytes classic, 64 FD), as python-can reads it.
fn wire_dlc(stored: u8) -> u8 {
    stored.min(15)
}

/// The payload length a frame's DLC means, where it agrees with the object's count of valid
/// bytes; `None` for a remote frame (no payload).
fn fd_length(f: &CanFrame, valid: usize) -> Result<Option<usize>, String> {
    if f.remote {
        return Ok(None);
    }
    let len = len_for_dlc(f.dlc, f.fd).unwrap_or(8);
    if valid != len {
        return Err(format!(
            "DLC {} means {len} data bytes, the object says {valid}",
            f.dlc
        ));
    }
    Ok(Some(len))
}

fn fd_payload(f: &mut CanFrame, valid: usize, data: &[u8]) -> Result<(), String> {
    let Some(len) = fd_length(f, valid)? else {
        return Ok(());
    };
    if len > data.len() {
        return Err(format!("{len} data bytes, the object holds {}", data.len()));
    }
    f.len = len as u8;
    f.data[..len].copy_from_slice(&data[..len]);
    Ok(())
}

/// CAN_ERROR (channel u16, length u16) and CAN_ERROR_EXT (channel u16, length u16, flags u32,
/// ecc u8, position u8, dlc u8, pad, frame length u32, id u32, ext flags u16, pad, data[8]).
fn can_error(kind: u32, body: &[u8], buses: &mut BusNames, f: &mut CanFrame) -> Result<(), String> {
    need(body, 4, "CAN_ERROR")?;
    address(f, u16_at(body, 0), 0, buses);
    f.error = true;
    if kind == CAN_ERROR_EXT && body.len() >= 32 {
        let raw = u32_at(body, 16);
        f.extended = raw & EXTENDED_ID != 0;
        f.id = raw & 0x1FFF_FFFF;
        f.dlc = body[10].min(15);
        let len = len_for_dlc(f.dlc, false).unwrap_or(8);
        f.len = len as u8;
        f.data[..len].copy_from_slice(&body[24..24 + len]);
    }
    Ok(())
}

fn reject(ordinal: u64, kind: RejectKind, why: String) -> Record {
    Record::Reject(Reject::new(ordinal, kind, why, b""))
}

fn read_full(r: &mut impl Read, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut n = 0;
    while n < buf.len() {
        match r.read(&mut buf[n..]) {
            Ok(0) => break,
            Ok(k) => n += k,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(n)
}

/// Reads to the end, so the manifest's hash still covers the whole file.
fn skip_rest(r: &mut impl Read) -> std::io::Result<()> {
    std::io::copy(r, &mut std::io::sink()).map(|_| ())
}

fn u16_at(b: &[u8], i: usize) -> u16 {
    u16::from_le_bytes([b[i], b[i + 1]])
}
fn u32_at(b: &[u8], i: usize) -> u32 {
    u32::from_le_bytes(b[i..i + 4].try_into().unwrap())
}
fn u64_at(b: &[u8], i: usize) -> u64 {
    u64::from_le_bytes(b[i..i + 8].try_into().unwrap())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    /// An inner object: LOBJ header version 1 (ns clock) and `body`, padded to 4 bytes.
    fn object(kind: u32, t_ns: u64, body: &[u8]) -> Vec<u8> {
        let size = 32 + body.len();
        let mut o = Vec::new();
        o.extend_from_slice(b"LOBJ");
        o.extend_from_slice(&32u16.to_le_bytes());
        o.extend_from_slice(&1u16.to_le_bytes());
        o.extend_from_slice(&(size as u32).to_le_bytes());
        o.extend_from_slice(&kind.to_le_bytes());
        o.extend_from_slice(&2u32.to_le_bytes()); // one-nanosecond clock
        o.extend_from_slice(&[0; 4]);
        o.extend_from_slice(&t_ns.to_le_bytes());
        o.extend_from_slice(body);
        while o.len() % 4 != 0 {
            o.push(0);
        }
        o
    }

    fn container(inner: &[u8]) -> Vec<u8> {
        let mut z = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::default());
        z.write_all(inner).unwrap();
        let z = z.finish().unwrap();
        let mut body = Vec::new();
        body.extend_from_slice(&2u16.to_le_bytes());
        body.extend_from_slice(&[0; 6]);
        body.extend_from_slice(&(inner.len() as u32).to_le_bytes());
        body.extend_from_slice(&[0; 4]);
        body.extend_from_slice(&z);
        let size = 16 + body.len();
        let mut o = Vec::new();
        o.extend_from_slice(b"LOBJ");
        o.extend_from_slice(&16u16.to_le_bytes());
        o.extend_from_slice(&1u16.to_le_bytes());
        o.extend_from_slice(&(size as u32).to_le_bytes());
        o.extend_from_slice(&LOG_CONTAINER.to_le_bytes());
        o.extend_from_slice(&body);
        o.resize(o.len() + size % 4, 0);
        o
    }

    /// A 144-byte file header starting 2023-11-14 22:13:20.000 UTC (1_700_000_000 s).
    fn file(containers: &[Vec<u8>]) -> Vec<u8> {
        let mut h = vec![0u8; 144];
        h[..4].copy_from_slice(b"LOGG");
        h[4..8].copy_from_slice(&144u32.to_le_bytes());
        for (i, v) in [2023u16, 11, 2, 14, 22, 13, 20, 0].iter().enumerate() {
            h[40 + 2 * i..42 + 2 * i].copy_from_slice(&v.to_le_bytes());
        }
        containers.iter().fold(h, |mut f, c| {
            f.extend_from_slice(c);
            f
        })
    }

    fn read(bytes: &[u8]) -> (Vec<Record>, BusNames, BlfHeader) {
        let mut buses = BusNames::default();
        let mut out = Vec::new();
        let h = for_each_record(bytes, &mut buses, |r, _| {
            out.push(r.clone());
            Ok::<(), ()>(())
        })
        .unwrap();
        (out, buses, h)
    }

    fn can_message2(channel: u16, id: u32, data: &[u8]) -> Vec<u8> {
        let mut b = Vec::new();
        b.extend_from_slice(&channel.to_le_bytes());
        b.push(0);
        b.push(data.len() as u8);
        b.extend_from_slice(&id.to_le_bytes());
        let mut d = [0u8; 8];
        d[..data.len()].copy_from_slice(data);
        b.extend_from_slice(&d);
        b.extend_from_slice(&[0; 8]); // frame length, bit count, reserved
        b
    }

    fn can_fd_64(channel: u8, id: u32, flags: u32, dlc: u8, data: &[u8]) -> Vec<u8> {
        let mut b = vec![channel, dlc, data.len() as u8, 0];
        b.extend_from_slice(&id.to_le_bytes());
        b.extend_from_slice(&0u32.to_le_bytes()); // frame length
        b.extend_from_slice(&flags.to_le_bytes());
        b.extend_from_slice(&[0; 16]); // bit rates, offsets
        b.extend_from_slice(&[0, 0, 0, 0]); // bit count, dir, ext data offset
        b.extend_from_slice(&[0; 4]); // crc
        b.extend_from_slice(data);
        b
    }

    fn frames(recs: &[Record]) -> Vec<CanFrame> {
        recs.iter()
            .filter_map(|r| match r {
                Record::Frame(f) => Some(*f),
                _ => None,
            })
            .collect()
    }

    /// The records of a stream of inner objects given in `pieces` (containers' bytes), each
    /// parsed where it lies (`feed`) or appended to the bytes pending first, and what is left.
    fn objects_of(pieces: &[&[u8]], in_place: bool) -> (Vec<Record>, Vec<u8>) {
        let mut o = InnerObjects::new(0);
        let (mut buses, mut out) = (BusNames::default(), Vec::new());
        let mut each = |r: &Record, _: &BusNames| {
            out.push(r.clone());
            Ok::<(), ()>(())
        };
        for p in pieces {
            if in_place {
                o.feed(p, &mut buses, &mut each).unwrap();
            } else {
                o.push(p);
                o.drain(&mut buses, &mut each).unwrap();
            }
        }
        (out, o.pending[o.consumed..].to_vec())
    }

    #[test]
    fn containers_parsed_in_place_give_what_one_stream_gives() {
        // Objects of several sizes with damage between them (bytes without a signature, a
        // signature cut short, before an object and before other bytes, a size under the
        // header's, a size past any container), the stream cut into containers everywhere:
        // each container's bytes parsed where they lie (`feed`) give the records and
        // leftover that appending them to the bytes pending gives (damage cut by a
        // container is skipped in two parts either way).
        let mut stream = Vec::new();
        for k in 0..12u32 {
            let n = [0usize, 3, 8][k as usize % 3];
            let data: Vec<u8> = (0..n as u8).map(|b| b ^ k as u8).collect();
            stream.extend(object(
                CAN_MESSAGE2,
                u64::from(k) * 10,
                &can_message2(1, k, &data),
            ));
            match k {
                1 => stream.extend_from_slice(b"LOBxxxxxxxxxxxxxxxxxxxxxxxxxxxxxx"),
                3 => stream.extend_from_slice(b"garbage bytes, no signature"),
                5 => stream.extend_from_slice(b"LOB"),
                7 => stream.extend_from_slice(b"LOBJ\x20\0\x01\0\x08\0\0\0\x56\0\0\0"),
                9 => stream.extend_from_slice(b"LOBJ\x20\0\x01\0\xff\xff\xff\x7f\x56\0\0\0"),
                _ => {}
            }
        }
        stream.extend(object(65, 999, b"last text\0\0\0"));
        let whole = objects_of(&[&stream], false);
        let rejects = whole
            .0
            .iter()
            .filter(|r| matches!(r, Record::Reject(_)))
            .count();
        assert_eq!((whole.0.len(), rejects), (19, 6), "{:?}", whole.0);
        let mut cuts: Vec<Vec<usize>> = (0..=stream.len()).map(|c| vec![c]).collect();
        cuts.extend((1..40).map(|k| (0..stream.len()).step_by(k).collect()));
        for c in cuts {
            let mut pieces: Vec<&[u8]> = Vec::new();
            let mut at = 0;
            for &cut in &c {
                pieces.push(&stream[at..cut]);
                at = cut;
            }
            pieces.push(&stream[at..]);
            let streamed = objects_of(&pieces, false);
            assert_eq!(objects_of(&pieces, true), streamed, "cut at {c:?}");
        }
    }

    #[test]
    fn an_object_past_a_containers_size_cut_in_its_header_reads_as_one_stream() {
        // A header cut by a container claims more than a container may hold, and the next
        // container holds all of it: appended to the bytes pending it is one object, so
        // parsed in place too (not its header's 16 bytes rejected and the rest scanned).
        let mut obj = object(65, 5, b"big\0");
        let size = MAX_CONTAINER + 64;
        obj[8..12].copy_from_slice(&(size as u32).to_le_bytes());
        obj.resize(size, 0);
        obj.extend(object(65, 6, b"next\0\0\0\0"));
        for cut in [2, 10] {
            let pieces = [&obj[..cut], &obj[cut..]];
            let appended = objects_of(&pieces, false);
            assert_eq!(appended.0.len(), 2, "{:?}", appended.0);
            assert_eq!(objects_of(&pieces, true), appended, "cut at {cut}");
        }
    }

    #[test]
    fn message2_fd64_error_and_text_objects_across_containers() {
        let mut inner = object(CAN_MESSAGE2, 1_000, &can_message2(1, 0x123, &[1, 2, 3]));
        let fd: Vec<u8> = (0..20).collect();
        // DLC 11 = 20 bytes, EDL | BRS, extended id.
        inner.extend(object(
            CAN_FD_MESSAGE_64,
            2_000,
            &can_fd_64(2, 0x8000_0ABC, 0x3000, 11, &fd),
        ));
        let mut err = vec![0u8; 32];
        err[..2].copy_from_slice(&1u16.to_le_bytes());
        inner.extend(object(CAN_ERROR_EXT, 3_000, &err));
        inner.extend(object(65, 4_000, b"app text\0\0\0\0"));
        // One object straddles the two containers.
        let cut = inner.len() / 2 + 5;
        let bytes = file(&[container(&inner[..cut]), container(&inner[cut..])]);
        let (recs, buses, h) = read(&bytes);
        assert_eq!(h.start_unix_ns, Some(1_700_000_000_000_000_000));
        assert_eq!(recs.len(), 4, "{recs:?}");
        assert_eq!(recs[3], Record::Meta);
        let f = frames(&recs);
        assert_eq!(f.len(), 3);
        assert_eq!(
            (f[0].id, f[0].extended, f[0].payload()),
            (0x123, false, &[1u8, 2, 3][..])
        );
        assert_eq!(f[0].t_ns, 1_700_000_000_000_001_000);
        assert_eq!(buses.name(f[0].bus), "1");
        assert_eq!(
            (f[1].id, f[1].extended, f[1].fd, f[1].brs, f[1].esi),
            (0xABC, true, true, true, false)
        );
        assert_eq!((f[1].dlc, f[1].payload()), (11, &fd[..]));
        assert_eq!(buses.name(f[1].bus), "2");
        assert!(f[2].error);
        assert_eq!(f.iter().map(|f| f.line).collect::<Vec<_>>(), [1, 2, 3]);
    }

    #[test]
    fn each_frame_read_into_the_reused_record_is_the_frame_alone() {
        // A 64-byte CAN FD frame, then a classic one of 2 bytes whose object holds other
        // bytes past them, a remote frame, an FD frame whose object is cut short of its
        // data, an error frame, and a reject between: each frame as if read alone, nothing
        // of the one before in it, the data past its length zero.
        let long: Vec<u8> = (100..164).collect();
        let mut inner = object(
            CAN_FD_MESSAGE_64,
            1_000,
            &can_fd_64(1, 0x8000_0100, 0x1000, 15, &long),
        );
        let mut classic = can_message2(2, 0x7ff, &[0xAA, 0xBB, 0xCC, 0xDD, 0xEE, 0xFF, 0x11, 0x22]);
        classic[3] = 2; // DLC 2: the six bytes after the two are the object's, not the frame's
        inner.extend(object(CAN_MESSAGE2, 2_000, &classic));
        let mut remote = can_message2(1, 0x10, &[]);
        remote[2] = 0x80;
        remote[3] = 4;
        inner.extend(object(CAN_MESSAGE, 3_000, &remote));
        let mut cut = can_fd_64(1, 0x200, 0x1000, 9, &[7; 12]);
        cut.truncate(40 + 5); // 12 bytes meant, 5 held: zero-padded
        inner.extend(object(CAN_FD_MESSAGE_64, 4_000, &cut));
        inner.extend(object(
            CAN_FD_MESSAGE_64,
            5_000,
            &can_fd_64(1, 0x300, 0x1000, 9, &[1; 8]),
        ));
        let mut err = vec![0u8; 32];
        err[..2].copy_from_slice(&2u16.to_le_bytes());
        inner.extend(object(CAN_ERROR_EXT, 6_000, &err));
        let (recs, buses, _) = read(&file(&[container(&inner)]));
        let t0 = 1_700_000_000_000_000_000i64;
        let alone = |line: u64, bus: &str, id: u32, dlc: u8, data: &[u8]| {
            let mut f = CanFrame::new(t0 + 1_000 * line as i64, line);
            f.bus = (0..2).find(|&b| buses.name(b) == bus).expect("bus");
            f.id = id;
            f.dlc = dlc;
            f.len = data.len() as u8;
            f.data[..data.len()].copy_from_slice(data);
            f
        };
        let fd = CanFrame {
            extended: true,
            fd: true,
            ..alone(1, "1", 0x100, 15, &long)
        };
        let classic = alone(2, "2", 0x7ff, 2, &[0xAA, 0xBB]);
        let remote = CanFrame {
            remote: true,
            ..alone(3, "1", 0x10, 4, &[])
        };
        let mut padded = [0u8; 12];
        padded[..5].fill(7);
        let cut = CanFrame {
            fd: true,
            ..alone(4, "1", 0x200, 9, &padded)
        };
        let error = CanFrame {
            error: true,
            ..alone(6, "2", 0, 0, &[])
        };
        assert!(
            matches!(&recs[4], Record::Reject(r) if r.line == 5),
            "{:?}",
            recs[4]
        );
        assert_eq!(frames(&recs), [fd, classic, remote, cut, error]);
    }

    #[test]
    fn a_container_inflates_to_its_stream_whatever_size_its_header_claims() {
        // The body a container holds (method 2, its claimed size, the zlib stream), for a
        // stream of every kind of byte: claimed exactly, short (the stream read to its end
        // all the same), long (the stream's own length), none; then damaged.
        let inner: Vec<u8> = (0..300_000u32).map(|k| (k * 7 + k / 1000) as u8).collect();
        let mut z = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::default());
        z.write_all(&inner).unwrap();
        let stream = z.finish().unwrap();
        let body = |claimed: usize, stream: &[u8]| {
            let mut b = Vec::new();
            b.extend_from_slice(&2u16.to_le_bytes());
            b.extend_from_slice(&[0; 6]);
            b.extend_from_slice(&(claimed as u32).to_le_bytes());
            b.extend_from_slice(&[0; 4]);
            b.extend_from_slice(stream);
            b
        };
        for claimed in [inner.len(), inner.len() - 1, 1000, inner.len() + 4096, 0] {
            let got = unpack_container(&body(claimed, &stream)).unwrap();
            assert!(got == inner, "claimed {claimed}: {} bytes", got.len());
        }
        let mut damaged = stream.clone();
        let n = damaged.len();
        damaged[n - 2] ^= 0x55; // the Adler-32
        let e = unpack_container(&body(inner.len(), &damaged)).unwrap_err();
        assert!(e.starts_with("zlib:"), "{e}");
        // One buffer and one decompressor kept from container to container, as the inflating
        // thread keeps them: after a longer or shorter container, a stored one, a damaged one,
        // each gives what a fresh buffer gives.
        let small: Vec<u8> = (0..5000u32).map(|k| (k * 13) as u8).collect();
        let mut z = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::default());
        z.write_all(&small).unwrap();
        let small_stream = z.finish().unwrap();
        let mut stored = body(small.len(), &small);
        stored[0] = 0; // method 0: stored
        let bodies = [
            body(inner.len(), &stream),
            body(small.len(), &small_stream),
            body(inner.len() + 4096, &stream),
            stored,
            body(inner.len(), &damaged),
            body(1000, &small_stream),
            body(inner.len(), &stream),
        ];
        let (mut out, mut decompressor) = (vec![0xA5; 7], None);
        for (k, b) in bodies.iter().enumerate() {
            let fresh = unpack_container(b);
            let kept = unpack_container_into(b, std::mem::take(&mut out), &mut decompressor);
            assert_eq!(kept, fresh, "container {k}");
            match kept {
                Ok(data) => out = data,
                Err(_) => out = vec![0x5A; 300_001],
            }
        }
    }

    #[test]
    fn a_damaged_container_is_one_reject_and_the_next_one_reads() {
        let a = object(CAN_MESSAGE, 10, &can_message2(1, 0x10, &[1])[..16]);
        let b = object(CAN_MESSAGE, 20, &can_message2(1, 0x20, &[2])[..16]);
        let mut bad = container(&b);
        let n = bad.len();
        bad[n - 12] ^= 0xFF; // inside the deflate stream
        bad[n - 13] ^= 0xFF;
        let c = object(CAN_MESSAGE, 30, &can_message2(1, 0x30, &[3])[..16]);
        let bytes = file(&[container(&a), bad, container(&c)]);
        let (recs, _, _) = read(&bytes);
        assert_eq!(recs.len(), 3, "{recs:?}");
        let Record::Reject(r) = &recs[1] else {
            panic!("{:?}", recs[1])
        };
        assert_eq!(r.kind, RejectKind::BadRecord);
        assert!(r.detail.contains("log container at byte"), "{}", r.detail);
        assert_eq!(
            frames(&recs).iter().map(|f| f.id).collect::<Vec<_>>(),
            [0x10, 0x30]
        );
    }

    /// Reads `bytes`, then fails: an I/O error `after` bytes in.
    struct FailingAt<'a> {
        bytes: &'a [u8],
        after: usize,
    }

    impl std::io::Read for FailingAt<'_> {
        fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
            if self.after == 0 {
                return Err(std::io::Error::other("disk gone"));
            }
            let n = buf.len().min(self.after).min(self.bytes.len());
            buf[..n].copy_from_slice(&self.bytes[..n]);
            self.bytes = &self.bytes[n..];
            self.after -= n;
            Ok(n)
        }
    }

    fn five_containers() -> (Vec<u8>, Vec<usize>) {
        let containers: Vec<Vec<u8>> = (0..5u32)
            .map(|k| {
                container(&object(
                    CAN_MESSAGE,
                    10 * k as u64,
                    &can_message2(1, 0x10 + k, &[k as u8])[..16],
                ))
            })
            .collect();
        let bytes = file(&containers);
        // Where each container ends in the file.
        let mut ends = Vec::new();
        let mut at = bytes.len() - containers.iter().map(Vec::len).sum::<usize>();
        for c in &containers {
            at += c.len();
            ends.push(at);
        }
        (bytes, ends)
    }

    #[test]
    fn an_io_error_comes_after_the_frames_read_before_it() {
        // The containers are read ahead of the one parsed: an error while reading the fourth
        // must still let the first three's frames out first, as one object at a time does.
        let (bytes, ends) = five_containers();
        let mut buses = BusNames::default();
        let mut ids = Vec::new();
        let r = FailingAt {
            bytes: &bytes,
            after: ends[2] + 5,
        };
        let got = for_each_record(r, &mut buses, |rec, _| {
            if let Record::Frame(f) = rec {
                ids.push(f.id);
            }
            Ok::<(), ()>(())
        });
        assert!(matches!(got, Err(BlfError::Io(_))), "{got:?}");
        assert_eq!(ids, [0x10, 0x11, 0x12]);
    }

    #[test]
    fn a_sink_error_stops_the_reading_and_is_returned_as_such() {
        let (bytes, ends) = five_containers();
        let mut buses = BusNames::default();
        let mut seen = 0;
        // The sink fails at the second frame; the file would fail just after it (read ahead).
        let r = FailingAt {
            bytes: &bytes,
            after: ends[3],
        };
        let got = for_each_record(r, &mut buses, |_, _| {
            seen += 1;
            if seen == 2 {
                Err("table full")
            } else {
                Ok(())
            }
        });
        assert!(matches!(got, Err(BlfError::Sink("table full"))), "{got:?}");
        assert_eq!(seen, 2);
    }

    #[test]
    fn a_cut_file_ends_with_a_reject_not_silence() {
        let mut inner = Vec::new();
        for k in 0..50u32 {
            inner.extend(object(
                CAN_MESSAGE,
                k as u64,
                &can_message2(1, k, &[k as u8])[..16],
            ));
        }
        let whole = file(&[container(&inner[..700]), container(&inner[700..])]);
        let (all, _, _) = read(&whole);
        assert_eq!(frames(&all).len(), 50);
        // Cut inside the second container: the first one's objects stay, the loss is named.
        let cut = &whole[..whole.len() - 20];
        let (recs, _, _) = read(cut);
        let last = recs.last().unwrap();
        assert!(
            matches!(last, Record::Reject(r) if r.detail.contains("file ends inside")),
            "{last:?}"
        );
        assert_eq!(frames(&recs).len(), 700 / 48 + usize::from(700 % 48 >= 48));
    }

    #[test]
    fn an_fd_object_whose_dlc_and_byte_count_disagree_is_a_reject() {
        let data = [0u8; 12];
        let bytes = file(&[container(&object(
            CAN_FD_MESSAGE_64,
            0,
            &can_fd_64(1, 5, 0x1000, 10, &data),
        ))]);
        let (recs, _, _) = read(&bytes);
        assert!(
            matches!(&recs[0], Record::Reject(r) if r.detail.contains("DLC 10 means 16")),
            "{recs:?}"
        );
    }

    #[test]
    fn not_blf_is_an_error() {
        let mut buses = BusNames::default();
        let e = for_each_record(&b"(1.0) can0 123#00\n"[..], &mut buses, |_, _| {
            Ok::<(), ()>(())
        });
        assert!(matches!(e, Err(BlfError::NotBlf(_))));
    }
}

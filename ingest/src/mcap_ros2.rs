//! ROS 2 `can_msgs/msg/Frame` messages (CDR) in MCAP files, as ros2_socketcan records them.
//!
//! The MCAP container is read by the `mcap` crate; the CDR payload is ours (it is 20-odd bytes
//! of fixed layout). Messages on other channels are understood and carry no frame.

use crate::frame::{BusNames, CanFrame};
use crate::record::{Reject, RejectKind};

pub const FRAME_SCHEMA: &str = "can_msgs/msg/Frame";

/// Decodes one CDR-encoded `can_msgs/msg/Frame`.
pub fn decode_frame(
    cdr: &[u8],
    log_time_ns: u64,
    ordinal: u64,
    buses: &mut BusNames,
) -> Result<CanFrame, Reject> {
    let bad = |detail: &str| {
        Reject::new(
            ordinal,
            RejectKind::BadRecord,
            detail,
            &cdr[..cdr.len().min(64)],
        )
    };
    let Ok(t_ns) = i64::try_from(log_time_ns) else {
        return Err(Reject::new(
            ordinal,
            RejectKind::BadTimestamp,
            "log time past 2262 (more ns since 1970 than 64 signed bits hold)",
            &cdr[..cdr.len().min(64)],
        ));
    };
    if cdr.len() < 4 {
        return Err(bad("CDR message shorter than its encapsulation header"));
    }
    let little = match cdr[1] {
        0x01 | 0x03 => true,
        0x00 | 0x02 => false,
        _ => return Err(bad("unknown CDR encapsulation kind")),
    };
    let body = &cdr[4..];
    let u32_at = |off: usize| -> Option<u32> {
        let b: [u8; 4] = body.get(off..off + 4)?.try_into().ok()?;
        Some(if little {
            u32::from_le_bytes(b)
        } else {
            u32::from_be_bytes(b)
        })
    };
    let name_len = u32_at(8).ok_or_else(|| bad("truncated header.frame_id"))? as usize;
    let name_end = 12usize
        .checked_add(name_len)
        .filter(|&e| e <= body.len())
        .ok_or_else(|| bad("frame_id runs past the message"))?;
    let name = &body[12..name_end];
    let name = name.strip_suffix(b"\0").unwrap_or(name);
    let off = (name_end + 3) & !3;
    let id = u32_at(off).ok_or_else(|| bad("truncated id"))?;
    let rest = body
        .get(off + 4..off + 4 + 12)
        .ok_or_else(|| bad("truncated flags, dlc or data"))?;
    let mut frame = CanFrame::new(t_ns, ordinal);
    frame.remote = rest[0] != 0;
    frame.extended = rest[1] != 0;
    frame.error = rest[2] != 0;
    frame.dlc = rest[3];
    if frame.dlc > 8 {
        return Err(bad("dlc above 8 in a classic can_msgs/Frame"));
    }
    let max = if frame.extended { 0x1fff_ffff } else { 0x7ff };
    if id > max {
        return Err(Reject::new(
            ordinal,
            RejectKind::IdTooWide,
            "id wider than its frame format allows",
            &cdr[..cdr.len().min(64)],
        ));
    }
    frame.id = id;
    if !frame.remote {
        frame.len = frame.dlc;
        frame.data[..8].copy_from_slice(&rest[4..12]);
        frame.data[frame.dlc as usize..8].fill(0);
    }
    frame.bus = buses.intern(name);
    Ok(frame)
}

/// One MCAP message, classified: a CAN frame's CDR payload, another channel's message, or a
/// broken record after which the stream cannot resynchronise.
pub enum McapItem<'a> {
    Frame {
        cdr: &'a [u8],
        /// The message's log time, ns since 1970, as the file holds it.
        log_time_ns: u64,
        ordinal: u64,
    },
    Other,
    Broken {
        ordinal: u64,
        message: String,
    },
}

/// Length-prefixed fields of the records the `mcap` crate reads into pre-sized buffers: each
/// must fit inside its record (`body` is the record's content). Layouts from the MCAP spec:
/// a positive number is that many fixed bytes, `STR` a u32-length-prefixed string, byte array
/// or map.
fn check_fields(op: u8, body: &[u8]) -> Result<(), String> {
    const STR: i32 = -1;
    // a u32-byte-length map of string keys to string values (channel and metadata records)
    const MAP: i32 = -2;
    // a u32-byte-length array of fixed-size entries: u16 -> u64 maps (10 bytes an entry) and
    // message index records (u64, u64). The crate reads a whole entry even where the byte
    // length ends inside one, and then reads every later field from the wrong place (a
    // compression-name length of 2.7 GB, reserved at once: fuzz find).
    const ENTRIES_10: i32 = -10;
    const ENTRIES_16: i32 = -16;
    let layout: &[i32] = match op {
        0x01 => &[STR, STR],               // header: profile, library
        0x03 => &[2, STR, STR, STR],       // schema: id, name, encoding, data
        0x04 => &[4, STR, STR, MAP],       // channel: ids, topic, encoding, metadata
        0x07 => &[2, ENTRIES_16],          // message index: channel, records
        0x08 => &[32, ENTRIES_10, 8, STR], // chunk index: .., offsets, length, compression
        0x09 => &[16, STR, STR],           // attachment: times, name, media type
        0x0A => &[40, STR, STR],           // attachment index
        0x0B => &[42, ENTRIES_10],         // statistics: counts, channel message counts
        0x0C => &[STR, MAP],               // metadata: name, map
        0x0D => &[16, STR],                // metadata index: offset, length, name
        _ => return Ok(()),
    };
    let u32_at = |p: usize| {
        body.get(p..p + 4)
            .map(|b| u32::from_le_bytes(b.try_into().expect("4 bytes")) as usize)
    };
    let past = || {
        format!(
            "record 0x{op:02x} has a field past its {} bytes",
            body.len()
        )
    };
    let mut p = 0usize;
    for &f in layout {
        let len = match f {
            STR | MAP => 4 + u32_at(p).ok_or_else(past)?,
            ENTRIES_10 | ENTRIES_16 => {
                let bytes = u32_at(p).ok_or_else(past)?;
                let entry = f.unsigned_abs() as usize;
                if bytes % entry != 0 {
                    return Err(format!(
                        "record 0x{op:02x}: an array of {bytes} bytes is not whole {entry}-byte entries"
                    ));
                }
                4 + bytes
            }
            n => n as usize,
        };
        let end = p
            .checked_add(len)
            .filter(|&e| e <= body.len())
            .ok_or_else(past)?;
        if f == MAP {
            let mut q = p + 4;
            while q < end {
                for _ in 0..2 {
                    let l = u32_at(q).ok_or_else(past)?;
                    q = q.checked_add(4 + l).filter(|&e| e <= end).ok_or_else(|| {
                        format!("record 0x{op:02x}: a map entry runs past the map")
                    })?;
                }
            }
        }
        p = end;
    }
    Ok(())
}

/// Refuses an MCAP whose records do not fit where they stand: top-level records past the end of
/// the file, a chunk whose uncompressed size is absurd for its length, or a record inside a
/// chunk that runs past the chunk's content. The `mcap` crate (0.26) reserves such sizes up
/// front and panics or aborts on allocation (both found by fuzzing), so the file is checked
/// before it is handed over. Chunks are decompressed here once for the check.
pub fn check_chunk_sizes(buf: &[u8]) -> Result<(), String> {
    const CHUNK: u8 = 0x06;
    let u64_at = |b: &[u8], p: usize| {
        b.get(p..p + 8)
            .map(|b| u64::from_le_bytes(b.try_into().expect("8 bytes")))
    };
    let u32_at = |b: &[u8], p: usize| {
        b.get(p..p + 4)
            .map(|b| u32::from_le_bytes(b.try_into().expect("4 bytes")))
    };
    let mut pos = 8usize;
    while pos + 9 <= buf.len() {
        let op = buf[pos];
        let Some(len) = u64_at(buf, pos + 1) else {
            break;
        };
        let end = usize::try_from(len)
            .ok()
            .and_then(|l| pos.checked_add(9)?.checked_add(l))
            .filter(|&e| e <= buf.len());
        let Some(end) = end else {
            return Err(format!(
                "record at byte {pos} claims {len} bytes, past the end of the file"
            ));
        };
        check_fields(op, &buf[pos + 9..end]).map_err(|e| format!("at byte {pos}: {e}"))?;
        if op == CHUNK {
            let body = &buf[pos + 9..end];
            let bad = |what: &str| format!("chunk at byte {pos}: {what}");
            let uncompressed = u64_at(body, 16).ok_or_else(|| bad("truncated header"))?;
            if uncompressed > (1 << 32)
                || uncompressed > len.saturating_mul(1000).saturating_add(1 << 20)
            {
                return Err(bad(&format!(
                    "claims {uncompressed} uncompressed bytes from a {len}-byte record"
                )));
            }
            let clen = u32_at(body, 28).ok_or_else(|| bad("truncated compression name"))? as usize;
            let compression = body
                .get(32..32 + clen)
                .ok_or_else(|| bad("truncated compression name"))?;
            let rlen = u64_at(body, 32 + clen).ok_or_else(|| bad("truncated records length"))?;
            let records = usize::try_from(rlen)
                .ok()
                .and_then(|r| body.get(40 + clen..40 + clen + r))
                .ok_or_else(|| bad("records run past the chunk"))?;
            let content: std::borrow::Cow<[u8]> = match compression {
                b"" => records.into(),
                b"zstd" => zstd::bulk::decompress(records, uncompressed as usize)
                    .map_err(|e| bad(&format!("zstd: {e}")))?
                    .into(),
                b"lz4" => {
                    let mut out = Vec::with_capacity(uncompressed as usize);
                    std::io::Read::read_to_end(
                        &mut lz4::Decoder::new(records)
                            .map_err(|e| bad(&format!("lz4: {e}")))?
                            .take(uncompressed),
                        &mut out,
                    )
                    .map_err(|e| bad(&format!("lz4: {e}")))?;
                    out.into()
                }
                other => {
                    return Err(bad(&format!(
                        "unknown compression {:?}",
                        String::from_utf8_lossy(other)
                    )))
                }
            };
            let mut p = 0usize;
            while p < content.len() {
                let l = u64_at(&content, p + 1)
                    .ok_or_else(|| bad(&format!("truncated record at {p} of its content")))?;
                match usize::try_from(l)
                    .ok()
                    .and_then(|l| p.checked_add(9)?.checked_add(l))
                    .filter(|&e| e <= content.len())
                {
                    Some(next) => {
                        check_fields(content[p], &content[p + 9..next]).map_err(|e| bad(&e))?;
                        p = next
                    }
                    None => {
                        return Err(bad(&format!(
                        "record at {p} of its content claims {l} bytes, past the chunk's {} bytes",
                        content.len()
                    )))
                    }
                }
            }
        }
        pos = end;
    }
    Ok(())
}

use std::io::Read as _;

/// Every message of an MCAP file in file order; `Err` when the file is not MCAP at all.
pub fn for_each_message(buf: &[u8], mut f: impl FnMut(McapItem)) -> Result<(), mcap::McapError> {
    if let Err(message) = check_chunk_sizes(buf) {
        f(McapItem::Broken {
            ordinal: 1,
            message,
        });
        return Ok(());
    }
    let mut ordinal = 0u64;
    for msg in mcap::MessageStream::new(buf)? {
        ordinal += 1;
        let msg = match msg {
            Ok(m) => m,
            Err(e) => {
                f(McapItem::Broken {
                    ordinal,
                    message: format!("unreadable MCAP record: {e}"),
                });
                return Ok(());
            }
        };
        let is_frame = msg
            .channel
            .schema
            .as_ref()
            .is_some_and(|s| s.name == FRAME_SCHEMA)
            && msg.channel.message_encoding == "cdr";
        if is_frame {
            f(McapItem::Frame {
                cdr: &msg.data,
                log_time_ns: msg.log_time,
                ordinal,
            });
        } else {
            f(McapItem::Other);
        }
    }
    Ok(())
}

/// [`for_each_message`], with a panic inside the `mcap` crate (it has one on some corrupt
/// chunk contents, found by fuzzing) turned into an error.
pub fn for_each_message_guarded(buf: &[u8], f: impl FnMut(McapItem)) -> Result<(), String> {
    match std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| for_each_message(buf, f))) {
        Ok(r) => r.map_err(|e| e.to_string()),
        Err(_) => Err("the MCAP reader failed on malformed chunk contents".into()),
    }
}

/// The `ros2msg` schema text of `can_msgs/msg/Frame`, as ros2_socketcan registers it.
pub const FRAME_MSGDEF: &str = "std_msgs/Header header\nuint32 id\nbool is_rtr\nbool is_extended\nbool is_error\nuint8 dlc\nuint8[8] data\n================================================================================\nMSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n================================================================================\nMSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n";

/// A classic frame as CDR (little endian) `can_msgs/msg/Frame`; `None` for CAN FD frames,
/// which that message cannot hold.
pub fn encode_frame(frame: &CanFrame, frame_id: &str) -> Option<Vec<u8>> {
    if frame.fd {
        return None;
    }
    let mut b = vec![0x00, 0x01, 0x00, 0x00];
    let sec = frame.t_ns.div_euclid(1_000_000_000) as i32;
    let nsec = frame.t_ns.rem_euclid(1_000_000_000) as u32;
    b.extend_from_slice(&sec.to_le_bytes());
    b.extend_from_slice(&nsec.to_le_bytes());
    b.extend_from_slice(&(frame_id.len() as u32 + 1).to_le_bytes());
    b.extend_from_slice(frame_id.as_bytes());
    b.push(0);
    while (b.len() - 4) % 4 != 0 {
        b.push(0);
    }
    b.extend_from_slice(&frame.id.to_le_bytes());
    b.extend_from_slice(&[
        frame.remote as u8,
        frame.extended as u8,
        frame.error as u8,
        if frame.remote { frame.dlc } else { frame.len },
    ]);
    let mut data = [0u8; 8];
    data[..frame.len.min(8) as usize].copy_from_slice(&frame.data[..frame.len.min(8) as usize]);
    b.extend_from_slice(&data);
    Some(b)
}

/// Writes classic frames as a ROS 2 MCAP (topic `/from_can_bus`); returns the CAN FD frames
/// left out.
pub fn write_frames_mcap<W: std::io::Write + std::io::Seek>(
    w: W,
    frames: &[CanFrame],
    frame_id: &str,
) -> Result<u64, mcap::McapError> {
    let mut writer = mcap::WriteOptions::new().library("guidance").create(w)?;
    let schema = writer.add_schema(FRAME_SCHEMA, "ros2msg", FRAME_MSGDEF.as_bytes())?;
    let channel = writer.add_channel(schema, "/from_can_bus", "cdr", &Default::default())?;
    let mut skipped = 0;
    for (seq, f) in frames.iter().enumerate() {
        match encode_frame(f, frame_id) {
            Some(data) => {
                let t = f.t_ns.max(0) as u64;
                writer.write_to_known_channel(
                    &mcap::records::MessageHeader {
                        channel_id: channel,
                        sequence: seq as u32,
                        log_time: t,
                        publish_time: t,
                    },
                    &data,
                )?;
            }
            None => skipped += 1,
        }
    }
    writer.finish()?;
    Ok(skipped)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn written_frames_read_back_through_the_mcap_crate() {
        let mut frames = Vec::new();
        for k in 0..5u32 {
            let mut f = CanFrame::new(1_700_000_000_000_000_000 + k as i64 * 1000, 0);
            f.id = 0x100 + k;
            f.len = (k + 1) as u8;
            f.dlc = f.len;
            f.data[0] = k as u8;
            frames.push(f);
        }
        frames[3].extended = true;
        frames[3].id = 0x0d00_0000;
        let mut fd = frames[0];
        fd.fd = true;
        frames.push(fd);
        let mut buf = std::io::Cursor::new(Vec::new());
        assert_eq!(write_frames_mcap(&mut buf, &frames, "can0").unwrap(), 1);
        let bytes = buf.into_inner();
        let mut buses = BusNames::default();
        let mut back = Vec::new();
        for_each_message(&bytes, |item| {
            if let McapItem::Frame {
                cdr,
                log_time_ns,
                ordinal,
            } = item
            {
                back.push(decode_frame(cdr, log_time_ns, ordinal, &mut buses).unwrap());
            }
        })
        .unwrap();
        assert_eq!(back.len(), 5);
        for (a, b) in frames.iter().zip(&back) {
            assert_eq!(
                (a.t_ns, a.id, a.extended, a.payload()),
                (b.t_ns, b.id, b.extended, b.payload())
            );
        }
        assert_eq!(buses.name(0), "can0");
    }
}

//! ASAM MDF 4 bus logging (`.mf4`), as CANedge, Vector and asammdf (python-can's MF4Writer) write it.
//!
//! The file is a graph of blocks: the header (`##HD`, the measurement start) links data groups
//! (`##DG`), each with channel groups (`##CG`) of channels (`##CN`). A bus-logging channel group
//! holds one composed channel, `CAN_DataFrame`, `CAN_RemoteFrame` or `CAN_ErrorFrame`, whose
//! components (`.BusChannel`, `.ID`, `.IDE`, `.DLC`, `.DataLength`, `.DataBytes`, `.BRS`, `.ESI`,
//! `.EDL`) are found by name; the master channel gives the time. A data group's records are a
//! stream over `##DT` blocks, deflated `##DZ` blocks (plain or transposed) and `##DL`/`##HL`
//! lists: sorted (one channel group) or unsorted (records prefixed by their group's record id).
//! `DataBytes` is either fixed bytes in the record or variable-length (VLSD): an `##SD` stream
//! (sorted) or a VLSD channel group's records (unsorted).
//!
//! Each data group is read as a stream, one block at a time, and the groups are merged by time,
//! so the frames come out in time order with memory flat. Every record is a frame, a record of
//! a group that carries no frame (counted as such), or a reject naming its group and record.

use crate::frame::{len_for_dlc, BusNames, CanFrame, MAX_DATA};
use crate::record::{Record, Reject, RejectKind};
use crate::zlib_whole::{inflate_whole, resize_for_overwrite};
use guidance_run::transpose_8x8;
use std::borrow::Cow;

/// A block that inflates beyond this is damage, not data (writers use a few MiB).
const MAX_BLOCK: u64 = 256 << 20;
/// A record or VLSD value beyond this is damage (a CAN record is under 100 bytes).
const MAX_RECORD: usize = 1 << 20;

#[derive(Debug, thiserror::Error)]
pub enum Mf4Error<E> {
    #[error("not an MDF 4 file: {0}")]
    NotMf4(String),
    #[error("MDF block structure: {0}")]
    Structure(String),
    #[error(transparent)]
    Sink(E),
}

/// What the header says.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Mf4Header {
    /// Measurement start, ns since the Unix epoch (UTC, or local time where the file says so).
    pub start_unix_ns: Option<i64>,
    pub version: u16,
}

/// Reads the whole file (mapped), handing each record to `each` in time order.
pub fn for_each_record<E>(
    buf: &[u8],
    buses: &mut BusNames,
    mut each: impl FnMut(&Record, &BusNames) -> Result<(), E>,
) -> Result<Mf4Header, Mf4Error<E>> {
    let file = File {
        buf,
        inflaters: Default::default(),
    };
    let header = file.header().map_err(Mf4Error::NotMf4)?;
    let start = header.start_unix_ns.unwrap_or(0);
    let mut cursors = Vec::new();
    let mut dg_at = file.hd_first_dg().map_err(Mf4Error::Structure)?;
    let mut chain = Chain::default();
    while dg_at != 0 {
        chain
            .visit(dg_at, "data group")
            .map_err(Mf4Error::Structure)?;
        let dg = file.block(dg_at, b"DG").map_err(Mf4Error::Structure)?;
        let group = DataGroup::read(&file, &dg, cursors.len() + 1).map_err(Mf4Error::Structure)?;
        cursors.push(Cursor::new(&file, group, start, buses).map_err(Mf4Error::Structure)?);
        dg_at = dg.link(0);
    }
    let mut ordinal = 0u64;
    for c in cursors.iter_mut() {
        c.advance(&file, &mut ordinal, buses);
    }
    // Merge the groups by time; ties go to the earlier group, as asammdf concatenates them:
    // the least (time, group) head next. The group chosen goes on while its heads stay before
    // the other groups' least, which its reading does not move: one search a run of records,
    // not one a record.
    let least = |cursors: &[Cursor], but: Option<usize>| {
        cursors
            .iter()
            .enumerate()
            .filter(|(i, _)| Some(*i) != but)
            .filter_map(|(i, c)| c.head.as_ref().map(|h| (h.0, i)))
            .min()
    };
    while let Some((_, i)) = least(&cursors, None) {
        let others = least(&cursors, Some(i));
        loop {
            // Lent where it was read: moved out, every frame was copied once more.
            if let Some((_, rec)) = &cursors[i].head {
                each(rec, buses).map_err(Mf4Error::Sink)?;
            }
            cursors[i].head = None;
            cursors[i].advance(&file, &mut ordinal, buses);
            match (&cursors[i].head, others) {
                (Some(h), Some(o)) if (h.0, i) < o => {}
                (Some(_), None) => {}
                _ => break,
            }
        }
    }
    Ok(header)
}

struct File<'a> {
    buf: &'a [u8],
    /// Streams given an inflating thread so far (at most [`MAX_INFLATERS`]).
    inflaters: std::cell::Cell<usize>,
}

/// The blocks of one chain seen so far: a link back to one of them is a loop, refused.
#[derive(Default)]
struct Chain(std::collections::HashSet<u64>);

impl Chain {
    fn visit(&mut self, at: u64, what: &str) -> Result<(), String> {
        if self.0.insert(at) {
            Ok(())
        } else {
            Err(format!("the {what} chain loops back to byte {at}"))
        }
    }
}

/// A block: its links and its data section.
struct Block<'a> {
    at: u64,
    links: Vec<u64>,
    data: &'a [u8],
}

impl Block<'_> {
    fn link(&self, i: usize) -> u64 {
        self.links.get(i).copied().unwrap_or(0)
    }
}

impl<'a> File<'a> {
    fn header(&self) -> Result<Mf4Header, String> {
        let b = self.buf;
        if b.len() < 64 {
            return Err(format!(
                "{} bytes, shorter than the 64-byte identification block",
                b.len()
            ));
        }
        if &b[..8] != b"MDF     " && &b[..8] != b"UnFinMF " {
            return Err("the file does not start with `MDF     `".into());
        }
        let version = u16::from_le_bytes([b[28], b[29]]);
        if !(400..500).contains(&version) {
            return Err(format!(
                "version {version} (expected 4.x; MDF 3 is not bus logging)"
            ));
        }
        let hd = self.block(64, b"HD")?;
        if hd.data.len() < 16 {
            return Err("the header block is too short".into());
        }
        let ns = u64::from_le_bytes(hd.data[..8].try_into().unwrap());
        Ok(Mf4Header {
            start_unix_ns: i64::try_from(ns).ok().filter(|&n| n > 0),
            version,
        })
    }

    fn hd_first_dg(&self) -> Result<u64, String> {
        Ok(self.block(64, b"HD")?.link(0))
    }

    /// The block at `at`, checked to be of kind `id` (`DG`, `CG`, …).
    fn block(&self, at: u64, id: &[u8; 2]) -> Result<Block<'a>, String> {
        let b = self.any_block(at)?;
        let kind = &self.buf[at as usize + 2..at as usize + 4];
        if kind != id {
            return Err(format!(
                "block at byte {at} is ##{}, expected ##{}",
                String::from_utf8_lossy(kind),
                String::from_utf8_lossy(id)
            ));
        }
        Ok(b)
    }

    fn any_block(&self, at: u64) -> Result<Block<'a>, String> {
        let len = self.buf.len() as u64;
        if !at.is_multiple_of(8) || at.checked_add(24).is_none_or(|e| e > len) {
            return Err(format!(
                "a link to byte {at} points outside the {len}-byte file"
            ));
        }
        let h = &self.buf[at as usize..at as usize + 24];
        if &h[..2] != b"##" {
            return Err(format!("no block at byte {at}"));
        }
        let size = u64::from_le_bytes(h[8..16].try_into().unwrap());
        let nlinks = u64::from_le_bytes(h[16..24].try_into().unwrap());
        let end = at.checked_add(size).filter(|&e| e <= len);
        let links_end = nlinks.checked_mul(8).and_then(|l| l.checked_add(24));
        let (Some(end), Some(links_end)) = (end, links_end) else {
            return Err(format!(
                "block at byte {at} claims {size} bytes, past the end of the file"
            ));
        };
        if links_end > size {
            return Err(format!(
                "block at byte {at}: {nlinks} links do not fit its {size} bytes"
            ));
        }
        let links = (0..nlinks as usize)
            .map(|i| {
                let o = at as usize + 24 + 8 * i;
                u64::from_le_bytes(self.buf[o..o + 8].try_into().unwrap())
            })
            .collect();
        Ok(Block {
            at,
            links,
            data: &self.buf[(at + links_end) as usize..end as usize],
        })
    }

    fn text(&self, at: u64) -> Result<String, String> {
        if at == 0 {
            return Ok(String::new());
        }
        let b = self.any_block(at)?;
        let d = b.data;
        let end = d.iter().position(|&c| c == 0).unwrap_or(d.len());
        Ok(String::from_utf8_lossy(&d[..end]).into_owned())
    }

    /// The data blocks a `dg_data` or `cn_data` link leads to, in order.
    fn data_blocks(&self, at: u64) -> Result<Vec<u64>, String> {
        let mut out = Vec::new();
        if at == 0 {
            return Ok(out);
        }
        let b = self.any_block(at)?;
        let kind = &self.buf[at as usize + 2..at as usize + 4];
        match kind {
            b"DT" | b"DZ" | b"SD" | b"RD" => out.push(at),
            b"HL" | b"DL" => {
                // A header list leads to one data list chain (not to another header list).
                let first = if kind == b"HL" {
                    self.block(b.link(0), b"DL")?
                } else {
                    b
                };
                let mut dl = Some(first);
                let mut chain = Chain::default();
                while let Some(list) = dl {
                    chain.visit(list.at, "data list")?;
                    out.extend(list.links.iter().skip(1).copied().filter(|&l| l != 0));
                    dl = match list.link(0) {
                        0 => None,
                        next => Some(self.block(next, b"DL")?),
                    };
                }
            }
            other => {
                return Err(format!(
                    "data at byte {at} is ##{}: not supported (expected ##DT, ##DZ, ##DL or ##HL)",
                    String::from_utf8_lossy(other)
                ))
            }
        }
        Ok(out)
    }

    /// One data block's bytes: as stored, or inflated (and untransposed) for `##DZ`.
    fn block_bytes(&self, at: u64) -> Result<Cow<'a, [u8]>, String> {
        match self.stored_or_deflated(at)? {
            Ok(stored) => Ok(Cow::Borrowed(stored)),
            Err(deflated) => inflate_dz(deflated, at).map(Cow::Owned),
        }
    }

    /// A data block's bytes as stored (`Ok`), or a `##DZ` block's data to inflate (`Err`).
    fn stored_or_deflated(&self, at: u64) -> Result<Result<&'a [u8], &'a [u8]>, String> {
        let b = self.any_block(at)?;
        Ok(if &self.buf[at as usize + 2..at as usize + 4] == b"DZ" {
            Err(b.data)
        } else {
            Ok(b.data)
        })
    }
}

/// A `##DZ` block's data (after its header) inflated, and untransposed where transposed.
fn inflate_dz(d: &[u8], at: u64) -> Result<Vec<u8>, String> {
    let mut out = Vec::new();
    inflate_dz_into(d, at, &mut out, &mut InflateBuffers::default())?;
    Ok(out)
}

/// What a stream's inflating thread keeps from block to block: a fresh 4 MiB buffer is a
/// thousand page faults (and a zeroing) before a byte is inflated into it.
#[derive(Default)]
struct InflateBuffers {
    decompressor: Option<libdeflater::Decompressor>,
    /// A transposed block's bytes as inflated, before they are put back in rows.
    transposed: Vec<u8>,
}

/// [`inflate_dz`] into `out` (whatever it held is overwritten), with the buffers of `bufs`.
fn inflate_dz_into(
    d: &[u8],
    at: u64,
    out: &mut Vec<u8>,
    bufs: &mut InflateBuffers,
) -> Result<(), String> {
    if d.len() < 24 {
        return Err(format!("##DZ at byte {at} is too short"));
    }
    let zip_type = d[2];
    let columns = u32::from_le_bytes(d[4..8].try_into().unwrap()) as usize;
    let org_len = u64::from_le_bytes(d[8..16].try_into().unwrap());
    let zlen = u64::from_le_bytes(d[16..24].try_into().unwrap());
    if org_len > MAX_BLOCK || zlen > (d.len() - 24) as u64 {
        return Err(format!(
            "##DZ at byte {at} claims {org_len} bytes from {zlen}"
        ));
    }
    let input = &d[24..24 + zlen as usize];
    let transposed = zip_type == 1 && columns > 0;
    let inflated = if transposed {
        &mut bufs.transposed
    } else {
        &mut *out
    };
    inflate_exactly(input, org_len as usize, inflated, &mut bufs.decompressor)
        .map_err(|why| format!("##DZ at byte {at}{why}"))?;
    match zip_type {
        0 => {}
        1 if columns > 0 => {
            // Transposed: the first rows*columns bytes were stored column by column.
            let stored = &bufs.transposed;
            let rows = stored.len() / columns;
            // Every byte is written, some twice alike (the last tiles overlap the ones before):
            // the transposed part by the tiles, the tail copied.
            resize_for_overwrite(out, stored.len());
            out[rows * columns..].copy_from_slice(&stored[rows * columns..]);
            untranspose(
                &stored[..rows * columns],
                &mut out[..rows * columns],
                columns,
            );
        }
        z => return Err(format!("##DZ at byte {at}: zip type {z} (expected 0 or 1)")),
    }
    Ok(())
}

/// The zlib stream `input` inflated into `out`, which must come to exactly `n` bytes; the
/// error says why not (after the block's name).
fn inflate_exactly(
    input: &[u8],
    n: usize,
    out: &mut Vec<u8>,
    decompressor: &mut Option<libdeflater::Decompressor>,
) -> Result<(), String> {
    // A stream that runs short or long, or any fault, is read again below, and named.
    if inflate_whole(input, n, out, decompressor) == Some(n) {
        return Ok(());
    }
    // A fresh buffer, so the error (how far the stream ran) does not depend on the capacity
    // a reused one had.
    *out = Vec::new();
    // Grown as it inflates. The stream's end is where its Adler-32 is checked: a damaged
    // stream is an error, not garbage records.
    let mut z = flate2::Decompress::new(true);
    out.reserve(n.min(16 << 20));
    let deflate_error = |e: &dyn std::fmt::Display| format!(": deflate: {e}");
    loop {
        let before = (z.total_in(), z.total_out());
        let status = z
            .decompress_vec(
                &input[z.total_in() as usize..],
                out,
                flate2::FlushDecompress::Finish,
            )
            .map_err(|e| deflate_error(&e))?;
        if status == flate2::Status::StreamEnd || out.len() > n {
            break;
        }
        if out.len() == out.capacity() {
            // Room for one byte past the promised length, to see a stream that runs long.
            let more = (n + 1 - out.len()).min(16 << 20);
            out.reserve_exact(more);
        } else if (z.total_in(), z.total_out()) == before {
            return Err(deflate_error(&"the stream ends before its end marker"));
        }
    }
    if out.len() != n {
        return Err(format!(" inflates to {} bytes, expected {n}", out.len()));
    }
    Ok(())
}

/// `stored` holds `columns` columns of `rows` bytes each; `plain` gets them back as rows of
/// `columns` bytes. By tiles of 8 columns, each column's bytes of the tile's rows read as one
/// word and turned into the rows in registers: 16 rows at a time by SSE2 byte interleaves on
/// x86-64 (tiles of 16 columns where records have 16 bytes or more), 8 by [`transpose_8x8`]
/// elsewhere and for the rows left. A byte at a time, every byte went to another cache line
/// of a block larger than the caches (benches/README.md).
fn untranspose(stored: &[u8], plain: &mut [u8], columns: usize) {
    let rows = stored.len() / columns;
    let columns8 = columns / 8 * 8;
    let word = |at: usize| u64::from_le_bytes(stored[at..at + 8].try_into().expect("8 bytes"));
    // Byte by byte: the columns of records under 8 bytes (for a tile's rows, while they are
    // in the cache) and the rows past the last tile.
    let bytes =
        |plain: &mut [u8], cols: std::ops::Range<usize>, rows_here: std::ops::Range<usize>| {
            for c in cols {
                for r in rows_here.clone() {
                    plain[r * columns + c] = stored[c * rows + r];
                }
            }
        };
    // The columns past the last whole tile, in records of 8 bytes or more: one more tile,
    // over the last 8 columns, writes again what the tile before wrote (the same bytes),
    // cheaper than byte by byte (benches/README.md).
    let last_tile = (columns8 < columns && columns >= 8).then(|| columns - 8);
    let tiles = || (0..columns8).step_by(8).chain(last_tile);
    let rest = last_tile.map_or(columns8, |_| columns)..columns;
    let mut r0 = 0;
    #[cfg(target_arch = "x86_64")]
    if columns >= 16 {
        // Records of 16 bytes or more by tiles of 16 columns, each row of a tile one 16-byte
        // store; the last tile over the last 16 columns, as `last_tile` above.
        let columns16 = columns / 16 * 16;
        let last16 = (columns16 < columns).then(|| columns - 16);
        while r0 + 16 <= rows {
            for c0 in (0..columns16).step_by(16).chain(last16) {
                sse2::tile_16x16(stored, plain, (rows, columns), (r0, c0));
            }
            r0 += 16;
        }
    }
    #[cfg(target_arch = "x86_64")]
    while r0 + 16 <= rows {
        for c0 in tiles() {
            sse2::tile_16x8(stored, plain, (rows, columns), (r0, c0));
        }
        bytes(plain, rest.clone(), r0..r0 + 16);
        r0 += 16;
    }
    while r0 + 8 <= rows {
        for c0 in tiles() {
            let tile = transpose_8x8(std::array::from_fn(|k| word((c0 + k) * rows + r0)));
            for (k, w) in tile.iter().enumerate() {
                let at = (r0 + k) * columns + c0;
                plain[at..at + 8].copy_from_slice(&w.to_le_bytes());
            }
        }
        bytes(plain, rest.clone(), r0..r0 + 8);
        r0 += 8;
    }
    bytes(plain, 0..columns, r0..rows);
}

#[cfg(target_arch = "x86_64")]
mod sse2 {
    use std::arch::x86_64::{_mm_prefetch, _MM_HINT_T0};

    /// A tile's `N` columns lie a block's rows apart, more streams than the hardware
    /// prefetcher follows: each one's line 512 bytes ahead asked for, once per line.
    #[inline(always)]
    fn prefetch_columns<const N: usize>(stored: &[u8], rows: usize, (r0, c0): (usize, usize)) {
        if r0 % 64 == 0 {
            for k in 0..N {
                if let Some(ahead) = stored.get((c0 + k) * rows + r0 + 512) {
                    // SAFETY: a prefetch hint on a byte of the slice; it reads nothing.
                    unsafe { _mm_prefetch::<_MM_HINT_T0>((ahead as *const u8).cast()) };
                }
            }
        }
    }

    /// Rows `r0..r0 + 16`, columns `c0..c0 + 8` of the transposed block (`rows` rows of
    /// `width` bytes): eight 16-byte column loads, [`guidance_run::rows_of_16x8`], sixteen
    /// 8-byte rows stored.
    #[inline(always)]
    pub(super) fn tile_16x8(
        stored: &[u8],
        plain: &mut [u8],
        (rows, width): (usize, usize),
        (r0, c0): (usize, usize),
    ) {
        prefetch_columns::<8>(stored, rows, (r0, c0));
        let columns = std::array::from_fn(|k| {
            let at = (c0 + k) * rows + r0;
            stored[at..at + 16].try_into().expect("16 bytes")
        });
        for (k, two_rows) in guidance_run::rows_of_16x8(columns).iter().enumerate() {
            for (half, row) in two_rows.chunks_exact(8).zip(2 * k..) {
                let at = (r0 + row) * width + c0;
                plain[at..at + 8].copy_from_slice(half);
            }
        }
    }

    /// Rows `r0..r0 + 16`, columns `c0..c0 + 16` (a `width` of 16 or more): sixteen 16-byte
    /// column loads, [`guidance_run::rows_of_16x16`], sixteen 16-byte rows stored. The spans
    /// read and written are checked once for the tile: a check and an offset computed for
    /// each load and store cost as much as the interleaves (benches/README.md).
    #[inline(always)]
    pub(super) fn tile_16x16(
        stored: &[u8],
        plain: &mut [u8],
        (rows, width): (usize, usize),
        (r0, c0): (usize, usize),
    ) {
        let first = c0 * rows + r0;
        let start = r0 * width + c0;
        assert!(
            first + 15 * rows + 16 <= stored.len() && start + 15 * width + 16 <= plain.len(),
            "a 16 x 16 tile within its block"
        );
        prefetch_columns::<16>(stored, rows, (r0, c0));
        // SAFETY: column k's 16 bytes start at first + k * rows, within the span checked above.
        let columns = std::array::from_fn(|k| unsafe {
            stored
                .as_ptr()
                .add(first + k * rows)
                .cast::<[u8; 16]>()
                .read_unaligned()
        });
        let out = plain.as_mut_ptr();
        for (r, row) in guidance_run::rows_of_16x16(columns).iter().enumerate() {
            // SAFETY: row r's 16 bytes start at start + r * width, within the span checked
            // above; `out` is the only pointer into `plain` while it is written.
            unsafe {
                out.add(start + r * width)
                    .cast::<[u8; 16]>()
                    .write_unaligned(*row)
            };
        }
    }
}

/// Where a value sits in a record.
#[derive(Clone, Copy, Debug)]
struct Field {
    byte: usize,
    bit: u32,
    bits: u32,
    data_type: u8,
    invalid_bit: Option<u32>,
    /// Its one-load reading in records of its channel group's length ([`Field::fixed_to`]).
    word: Option<Word>,
}

/// A field read from a record of `rec_len` bytes by one load of the eight at `start`, a
/// shift and a mask: [`Field::uint`]'s checks made once for the channel group, not for each
/// of a frame's ~10 fields (benches/README.md).
#[derive(Clone, Copy, Debug)]
struct Word {
    rec_len: usize,
    start: usize,
    shift: u32,
    mask: u64,
}

impl Word {
    #[inline]
    fn read(self, rec: &[u8]) -> u64 {
        let word = u64::from_le_bytes(rec[self.start..self.start + 8].try_into().unwrap());
        // At most 63: the field's bytes end within the word.
        (word >> self.shift) & self.mask
    }
}

impl Field {
    fn read(cn: &Block) -> Result<Field, String> {
        let d = cn.data;
        if d.len() < 24 {
            return Err(format!("channel block at byte {} is too short", cn.at));
        }
        let flags = u32::from_le_bytes(d[12..16].try_into().unwrap());
        Ok(Field {
            data_type: d[2],
            bit: d[3] as u32,
            byte: u32::from_le_bytes(d[4..8].try_into().unwrap()) as usize,
            bits: u32::from_le_bytes(d[8..12].try_into().unwrap()),
            invalid_bit: (flags & 0x2 != 0)
                .then(|| u32::from_le_bytes(d[16..20].try_into().unwrap())),
            word: None,
        })
    }

    /// The field with its [`Word`] for records of `rec_len` bytes, where one load reads it:
    /// the conditions of [`Field::uint`]'s fast path, for that length.
    fn fixed_to(self, rec_len: usize) -> Field {
        // `bits` first: a damaged block's width near u32::MAX must not wrap the sum.
        let fits = self.data_type & 1 == 0
            && (1..=64).contains(&self.bits)
            && self.bit + self.bits <= 64
            && rec_len >= 8
            && self
                .byte
                .checked_add((self.bit + self.bits).div_ceil(8) as usize)
                .is_some_and(|end| end <= rec_len);
        let word = fits.then(|| {
            let start = self.byte.min(rec_len - 8);
            Word {
                rec_len,
                start,
                shift: 8 * (self.byte - start) as u32 + self.bit,
                mask: u64::MAX >> (64 - self.bits),
            }
        });
        Field { word, ..self }
    }

    /// An unsigned integer (little- or big-endian), `None` where the record is too short.
    #[inline]
    fn uint(&self, rec: &[u8]) -> Option<u64> {
        match self.word {
            Some(w) if rec.len() == w.rec_len => Some(w.read(rec)),
            _ => self.uint_unfixed(rec),
        }
    }

    /// [`Field::uint`] without a word for this record's length. Most fields of a bus-logging
    /// record are little-endian and within one 8-byte word: one load of the record's word
    /// that holds the field (the last eight bytes for a field near its end), a shift and a
    /// mask; the rest byte by byte.
    #[inline(never)]
    fn uint_unfixed(&self, rec: &[u8]) -> Option<u64> {
        match self.fixed_to(rec.len()).word {
            Some(w) => Some(w.read(rec)),
            None => self.uint_any(rec),
        }
    }

    /// [`Field::uint`] byte by byte: big-endian, straddling a ninth byte, or a record under
    /// eight bytes (out of line, so the one-load path stays small enough to inline).
    #[inline(never)]
    fn uint_any(&self, rec: &[u8]) -> Option<u64> {
        if self.bits == 0 || self.bits > 64 {
            return None;
        }
        let nbytes = ((self.bit + self.bits).div_ceil(8)) as usize;
        if nbytes > 9 {
            return None;
        }
        let raw = rec.get(self.byte..self.byte + nbytes)?;
        let mut v: u128 = 0;
        if matches!(self.data_type, 1 | 3 | 5) {
            for &b in raw {
                v = (v << 8) | b as u128;
            }
            v >>= (nbytes * 8) as u32 - self.bit - self.bits;
        } else {
            for (i, &b) in raw.iter().enumerate() {
                v |= (b as u128) << (8 * i);
            }
            v >>= self.bit;
        }
        Some((v & ((1u128 << self.bits) - 1)) as u64)
    }

    /// A number as f64: integers (signed or not) and IEEE floats.
    fn number(&self, rec: &[u8]) -> Option<f64> {
        let raw = self.uint(rec)?;
        Some(match (self.data_type, self.bits) {
            (4 | 5, 64) => f64::from_bits(raw),
            (4 | 5, 32) => f32::from_bits(raw as u32) as f64,
            (2 | 3, n) => ((raw << (64 - n)) as i64 >> (64 - n)) as f64,
            (0 | 1, _) => raw as f64,
            _ => return None,
        })
    }

    fn bytes<'r>(&self, rec: &'r [u8]) -> Option<&'r [u8]> {
        rec.get(self.byte..self.byte + (self.bits / 8) as usize)
    }

    fn is_invalid(&self, rec: &[u8], inval_start: usize) -> bool {
        self.invalid_bit.is_some_and(|b| {
            rec.get(inval_start + (b / 8) as usize)
                .is_some_and(|&byte| byte & (1 << (b % 8)) != 0)
        })
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum FrameKind {
    Data,
    Remote,
    Error,
}

/// Where the bytes of a variable-length `DataBytes` are.
#[derive(Clone, Debug)]
enum Vlsd {
    /// Sorted: the record holds an offset into this `##SD` stream.
    Stream(Vec<u64>),
    /// Unsorted: the bytes come as records of this channel group (by its position).
    Group(usize),
}

/// A bus-logging channel group's layout.
#[derive(Clone, Debug, Default)]
struct FrameLayout {
    kind: Option<FrameKind>,
    frame: Option<Field>,
    bus: Option<Field>,
    id: Option<Field>,
    ide: Option<Field>,
    dlc: Option<Field>,
    data_length: Option<Field>,
    data_bytes: Option<Field>,
    vlsd: Option<Vlsd>,
    brs: Option<Field>,
    esi: Option<Field>,
    edl: Option<Field>,
    /// The integer fields' words for records of the group's length, where every one the
    /// group has got one ([`fix_to`](Self::fix_to)).
    words: Option<FrameWords>,
}

/// The integer fields of a frame record that [`read_frame`] reads.
#[derive(Clone, Copy, Debug)]
enum FrameField {
    Bus,
    Id,
    Ide,
    Dlc,
    DataLength,
    Brs,
    Esi,
    Edl,
}

/// A frame layout's integer fields as one-load words for records of `rec_len` bytes (`None`
/// for a field the group lacks), checked when the layout is fixed: a record's ~9 fields are
/// then read without [`Field::uint`]'s checks of each (the field, its word, the record's
/// length), ~6 instructions a field (benches/README.md).
#[derive(Clone, Copy, Debug)]
struct FrameWords {
    rec_len: usize,
    words: [Option<Word>; 8],
}

impl FrameWords {
    /// Where each field the layout has reads by one load from records of `rec_len` bytes.
    fn of(l: &FrameLayout, rec_len: usize) -> Option<Self> {
        let mut words = [None; 8];
        for k in FrameLayout::FIELDS {
            if let Some(f) = l.field(k) {
                words[k as usize] = Some(f.word.filter(|w| w.rec_len == rec_len)?);
            }
        }
        Some(FrameWords { rec_len, words })
    }
}

impl FrameLayout {
    const FIELDS: [FrameField; 8] = [
        FrameField::Bus,
        FrameField::Id,
        FrameField::Ide,
        FrameField::Dlc,
        FrameField::DataLength,
        FrameField::Brs,
        FrameField::Esi,
        FrameField::Edl,
    ];

    fn field(&self, which: FrameField) -> &Option<Field> {
        match which {
            FrameField::Bus => &self.bus,
            FrameField::Id => &self.id,
            FrameField::Ide => &self.ide,
            FrameField::Dlc => &self.dlc,
            FrameField::DataLength => &self.data_length,
            FrameField::Brs => &self.brs,
            FrameField::Esi => &self.esi,
            FrameField::Edl => &self.edl,
        }
    }

    /// Every field with its [`Word`] for records of `rec_len` bytes.
    fn fix_to(&mut self, rec_len: usize) {
        for f in [
            &mut self.frame,
            &mut self.bus,
            &mut self.id,
            &mut self.ide,
            &mut self.dlc,
            &mut self.data_length,
            &mut self.data_bytes,
            &mut self.brs,
            &mut self.esi,
            &mut self.edl,
        ] {
            *f = f.map(|f| f.fixed_to(rec_len));
        }
        self.words = FrameWords::of(self, rec_len);
    }
}

#[derive(Clone, Debug)]
struct ChannelGroup {
    record_id: u64,
    /// Bytes after the record id: data bytes + invalidation bytes (for VLSD: none, length-prefixed).
    data_bytes: usize,
    inval_bytes: usize,
    is_vlsd: bool,
    address: u64,
    time: Option<(Field, Conversion)>,
    layout: FrameLayout,
}

#[derive(Clone, Copy, Debug)]
enum Conversion {
    Identity,
    Linear { offset: f64, factor: f64 },
}

impl Conversion {
    fn read(file: &File, at: u64) -> Result<Conversion, String> {
        if at == 0 {
            return Ok(Conversion::Identity);
        }
        let cc = file.block(at, b"CC")?;
        let d = cc.data;
        match d.first() {
            Some(0) => Ok(Conversion::Identity),
            Some(1) if d.len() >= 40 => Ok(Conversion::Linear {
                offset: f64::from_le_bytes(d[24..32].try_into().unwrap()),
                factor: f64::from_le_bytes(d[32..40].try_into().unwrap()),
            }),
            t => Err(format!(
                "conversion at byte {at}: type {t:?} for the time channel (expected identity or linear)"
            )),
        }
    }
    fn apply(self, x: f64) -> f64 {
        match self {
            Conversion::Identity => x,
            Conversion::Linear { offset, factor } => offset + factor * x,
        }
    }
}

struct DataGroup {
    index: usize,
    rec_id_size: usize,
    groups: Vec<ChannelGroup>,
    data: Vec<u64>,
}

impl DataGroup {
    fn read(file: &File, dg: &Block, index: usize) -> Result<DataGroup, String> {
        let rec_id_size = *dg.data.first().unwrap_or(&0) as usize;
        if ![0, 1, 2, 4, 8].contains(&rec_id_size) {
            return Err(format!("data group {index}: record id size {rec_id_size}"));
        }
        let mut groups = Vec::new();
        let mut cg_at = dg.link(1);
        let mut chain = Chain::default();
        while cg_at != 0 {
            chain
                .visit(cg_at, "channel group")
                .map_err(|e| format!("data group {index}: {e}"))?;
            let cg = file.block(cg_at, b"CG")?;
            groups.push(ChannelGroup::read(file, &cg, index)?);
            cg_at = cg.link(0);
        }
        // Unsorted VLSD: the CN's data link names a channel group of this data group.
        let addresses: Vec<u64> = groups.iter().map(|g| g.address).collect();
        for g in groups.iter_mut() {
            if let Some(Vlsd::Stream(blocks)) = &g.layout.vlsd {
                if let [one] = blocks[..] {
                    if let Some(pos) = addresses.iter().position(|&a| a == one) {
                        g.layout.vlsd = Some(Vlsd::Group(pos));
                    }
                }
            }
        }
        if rec_id_size == 0 && groups.iter().filter(|g| !g.is_vlsd).count() > 1 {
            return Err(format!(
                "data group {index}: several channel groups without record ids"
            ));
        }
        Ok(DataGroup {
            index,
            rec_id_size,
            groups,
            data: file.data_blocks(dg.link(2))?,
        })
    }
}

impl ChannelGroup {
    fn read(file: &File, cg: &Block, dg_index: usize) -> Result<ChannelGroup, String> {
        let d = cg.data;
        if d.len() < 32 {
            return Err(format!("channel group at byte {} is too short", cg.at));
        }
        let flags = u16::from_le_bytes(d[16..18].try_into().unwrap());
        let data_bytes = u32::from_le_bytes(d[24..28].try_into().unwrap()) as usize;
        let inval_bytes = u32::from_le_bytes(d[28..32].try_into().unwrap()) as usize;
        if data_bytes + inval_bytes > MAX_RECORD {
            return Err(format!(
                "data group {dg_index}: channel group at byte {} claims {} bytes a record",
                cg.at,
                data_bytes + inval_bytes
            ));
        }
        let mut g = ChannelGroup {
            record_id: u64::from_le_bytes(d[..8].try_into().unwrap()),
            data_bytes,
            inval_bytes,
            is_vlsd: flags & 0x1 != 0,
            address: cg.at,
            time: None,
            layout: FrameLayout::default(),
        };
        let mut cn_at = cg.link(1);
        let mut chain = Chain::default();
        while cn_at != 0 {
            chain
                .visit(cn_at, "channel")
                .map_err(|e| format!("data group {dg_index}: {e}"))?;
            let cn = file.block(cn_at, b"CN")?;
            let name = file.text(cn.link(2))?;
            let cn_type = cn.data.first().copied().unwrap_or(0);
            let sync = cn.data.get(1).copied().unwrap_or(0);
            if (cn_type == 2 || cn_type == 3) && sync == 1 {
                g.time = Some((Field::read(&cn)?, Conversion::read(file, cn.link(4))?));
            }
            let kind = match name.as_str() {
                "CAN_DataFrame" => Some(FrameKind::Data),
                "CAN_RemoteFrame" => Some(FrameKind::Remote),
                "CAN_ErrorFrame" => Some(FrameKind::Error),
                _ => None,
            };
            if kind.is_some() {
                g.layout.kind = kind;
                g.layout.frame = Some(Field::read(&cn)?);
                g.read_components(file, cn.link(1))?;
            }
            cn_at = cn.link(0);
        }
        let rec_len = g.data_bytes + g.inval_bytes;
        g.time = g.time.map(|(f, cc)| (f.fixed_to(rec_len), cc));
        g.layout.fix_to(rec_len);
        Ok(g)
    }

    fn read_components(&mut self, file: &File, mut at: u64) -> Result<(), String> {
        let mut chain = Chain::default();
        while at != 0 {
            chain.visit(at, "component")?;
            let cn = file.block(at, b"CN")?;
            let name = file.text(cn.link(2))?;
            let short = name.rsplit('.').next().unwrap_or("");
            let f = Some(Field::read(&cn)?);
            let l = &mut self.layout;
            match short {
                "BusChannel" => l.bus = f,
                "ID" => l.id = f,
                "IDE" => l.ide = f,
                "DLC" => l.dlc = f,
                "DataLength" => l.data_length = f,
                "DataBytes" => {
                    l.data_bytes = f;
                    if cn.data.first() == Some(&1) {
                        l.vlsd = Some(Vlsd::Stream(file.data_blocks(cn.link(5)).or_else(
                            // A link to a VLSD channel group is not a data block.
                            |e| {
                                if cn.link(5) != 0 {
                                    Ok(vec![cn.link(5)])
                                } else {
                                    Err(e)
                                }
                            },
                        )?));
                    }
                }
                "BRS" => l.brs = f,
                "ESI" => l.esi = f,
                "EDL" => l.edl = f,
                _ => {}
            }
            at = cn.link(0);
        }
        Ok(())
    }
}

/// A forward-only byte stream over a list of data blocks.
struct Stream<'a> {
    blocks: Vec<u64>,
    next: usize,
    cur: Cow<'a, [u8]>,
    pos: usize,
    /// Bytes of the stream before `cur`.
    base: u64,
    scratch: Vec<u8>,
    /// Its `##DZ` blocks inflated ahead on a thread of their own (decided at the first block;
    /// `None` for a stream of one block, none deflated, or past the file's thread budget).
    inflater: Option<Inflater>,
    started: bool,
    /// The first block that could not be read: every later read gives its error again.
    failed: Option<String>,
}

/// Deflated blocks asked of the inflating thread ahead of the one being read.
const INFLATED_AHEAD: usize = 2;

/// Streams of one file that get an inflating thread (the rest inflate as they read): the
/// cores are two here, and each thread holds up to `INFLATED_AHEAD` blocks of up to 4 MiB.
const MAX_INFLATERS: usize = 2;

/// A stream's inflating thread: asked for blocks in the stream's order (a deflated block's
/// data, or nothing for one read as stored), it answers in that order.
struct Inflater {
    requests: Option<std::sync::mpsc::Sender<(u64, Result<Option<Vec<u8>>, String>)>>,
    answers: std::sync::mpsc::Receiver<(u64, Result<Option<Vec<u8>>, String>)>,
    /// Blocks the stream is done with, back to the thread to inflate the next ones into.
    spent: std::sync::mpsc::Sender<Vec<u8>>,
    thread: Option<std::thread::JoinHandle<()>>,
    /// Blocks asked for so far (by index in the stream).
    asked: usize,
}

impl Inflater {
    fn start() -> Option<Inflater> {
        let (requests, jobs) = std::sync::mpsc::channel::<(u64, Result<Option<Vec<u8>>, String>)>();
        let (done, answers) = std::sync::mpsc::channel();
        let (spent, reusable) = std::sync::mpsc::channel::<Vec<u8>>();
        let thread = std::thread::Builder::new()
            .name("mf4-inflate".into())
            .spawn(move || {
                let mut bufs = InflateBuffers::default();
                for (at, job) in jobs {
                    let mut inflate = |d: Vec<u8>| {
                        let mut out = reusable.try_recv().unwrap_or_default();
                        inflate_dz_into(&d, at, &mut out, &mut bufs).map(|()| out)
                    };
                    let out = job.and_then(|d| d.map(&mut inflate).transpose());
                    if done.send((at, out)).is_err() {
                        return;
                    }
                }
            })
            .ok()?;
        Some(Inflater {
            requests: Some(requests),
            answers,
            spent,
            thread: Some(thread),
            asked: 0,
        })
    }

    /// Asks for the stream's blocks up to `upto` (exclusive) not asked for yet.
    fn ask(&mut self, file: &File, blocks: &[u64], upto: usize) {
        while self.asked < upto.min(blocks.len()) {
            let at = blocks[self.asked];
            let job = file
                .stored_or_deflated(at)
                .map(|b| b.err().map(<[u8]>::to_vec));
            if let Some(r) = &self.requests {
                // A thread gone (a panic) shows as a missing answer: read inline then.
                let _ = r.send((at, job));
            }
            self.asked += 1;
        }
    }
}

impl Drop for Inflater {
    fn drop(&mut self) {
        // No thread outlives its stream: the requests end, the thread finishes its block.
        self.requests = None;
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl<'a> Stream<'a> {
    fn new(blocks: Vec<u64>) -> Self {
        Stream {
            blocks,
            next: 0,
            cur: Cow::Borrowed(&[]),
            pos: 0,
            base: 0,
            scratch: Vec::new(),
            inflater: None,
            started: false,
            failed: None,
        }
    }

    /// Block `k` of the stream (read in order). Deflated blocks are inflated on a thread of
    /// the stream's own where it has several blocks, one deflated, and the file's budget
    /// allows: inflating is a large share of a deflated MF4's reading, done while the reader parses
    /// the block before.
    fn block(&mut self, file: &File<'a>, k: usize) -> Result<Cow<'a, [u8]>, String> {
        if let Some(why) = &self.failed {
            return Err(why.clone());
        }
        if !self.started {
            self.started = true;
            let deflated = |at: &u64| matches!(file.stored_or_deflated(*at), Ok(Err(_)));
            if self.blocks.len() > 1
                && self.blocks.iter().any(deflated)
                && file.inflaters.get() < MAX_INFLATERS
            {
                self.inflater = Inflater::start();
                file.inflaters
                    .set(file.inflaters.get() + usize::from(self.inflater.is_some()));
            }
        }
        let at = self.blocks[k];
        let answer = self.inflater.as_mut().and_then(|inf| {
            if k == 0 && inf.asked == 0 {
                // The first block inflated here while the thread starts on the next: the
                // reader would otherwise wait for it with a core idle.
                inf.asked = 1;
                inf.ask(file, &self.blocks, 1 + INFLATED_AHEAD);
                return None;
            }
            inf.ask(file, &self.blocks, k + 1 + INFLATED_AHEAD);
            inf.answers.recv().ok()
        });
        let got = match answer {
            Some((from, Ok(Some(inflated)))) if from == at => Ok(Cow::Owned(inflated)),
            Some((from, Err(why))) if from == at => Err(why),
            // Stored (or no thread): read it here.
            _ => file.block_bytes(at),
        };
        if let Err(why) = &got {
            self.failed = Some(why.clone());
        }
        got
    }

    fn offset(&self) -> u64 {
        self.base + self.pos as u64
    }

    /// `next` becomes the block being read; the one before, if the thread inflated it, goes
    /// back to the thread for a later block.
    fn read_next(&mut self, next: Cow<'a, [u8]>) {
        self.base += self.cur.len() as u64;
        self.pos = 0;
        if let (Cow::Owned(spent), Some(inf)) =
            (std::mem::replace(&mut self.cur, next), &self.inflater)
        {
            // A thread gone has no use for it.
            let _ = inf.spent.send(spent);
        }
    }

    /// The next `n` bytes; `Ok(None)` at the clean end, `Err` for a damaged block or a cut record.
    /// Inlined: a record within the block is a slice of it; one across blocks is gathered out
    /// of line.
    #[inline]
    fn take(&mut self, file: &File<'a>, n: usize) -> Result<Option<&[u8]>, String> {
        if self.cur.len() - self.pos >= n {
            self.pos += n;
            return Ok(Some(&self.cur[self.pos - n..self.pos]));
        }
        self.take_across(file, n)
    }

    /// [`take`](Self::take) of bytes that run past the block being read.
    #[inline(never)]
    fn take_across(&mut self, file: &File<'a>, n: usize) -> Result<Option<&[u8]>, String> {
        self.scratch.clear();
        self.scratch.extend_from_slice(&self.cur[self.pos..]);
        while self.scratch.len() < n {
            if self.next == self.blocks.len() {
                self.read_next(Cow::Borrowed(&[]));
                if self.scratch.is_empty() {
                    return Ok(None);
                }
                return Err(format!(
                    "the data ends {} bytes into a {n}-byte record",
                    self.scratch.len()
                ));
            }
            let next = self.block(file, self.next)?;
            self.read_next(next);
            self.next += 1;
            let want = (n - self.scratch.len()).min(self.cur.len());
            self.scratch.extend_from_slice(&self.cur[..want]);
            self.pos = want;
        }
        Ok(Some(&self.scratch[..n]))
    }

    fn skip_to(&mut self, file: &File<'a>, offset: u64) -> Result<(), String> {
        let here = self.offset();
        if offset < here {
            return Err(format!("VLSD offset {offset} goes back (stream at {here})"));
        }
        let mut gap = offset - here;
        while gap > 0 {
            let step = gap.min(1 << 20) as usize;
            if self.take(file, step)?.is_none() {
                return Err(format!("VLSD offset {offset} is past the end of its data"));
            }
            gap -= step as u64;
        }
        Ok(())
    }
}

/// One data group being read: its stream and its next record, ready for the merge.
struct Cursor<'a> {
    group: DataGroup,
    stream: Stream<'a>,
    sd: Vec<Option<Stream<'a>>>,
    /// Unsorted VLSD: the last bytes each VLSD channel group delivered.
    vlsd_bytes: Vec<Vec<u8>>,
    start_ns: i64,
    record_in_group: u64,
    done: bool,
    head: Option<(i64, Record)>,
    last_t: i64,
}

impl<'a> Cursor<'a> {
    fn new(
        file: &File<'a>,
        group: DataGroup,
        start_ns: i64,
        buses: &mut BusNames,
    ) -> Result<Self, String> {
        let _ = (file, buses);
        let sd = group
            .groups
            .iter()
            .map(|g| match &g.layout.vlsd {
                Some(Vlsd::Stream(b)) => Some(Stream::new(b.clone())),
                _ => None,
            })
            .collect();
        let n = group.groups.len();
        Ok(Cursor {
            stream: Stream::new(group.data.clone()),
            group,
            sd,
            vlsd_bytes: vec![Vec::new(); n],
            start_ns,
            record_in_group: 0,
            done: false,
            head: None,
            last_t: i64::MIN,
        })
    }

    /// Reads up to the next record that is not a VLSD piece and puts it in `head`.
    fn advance(&mut self, file: &File<'a>, ordinal: &mut u64, buses: &mut BusNames) {
        while !self.done && self.head.is_none() {
            match self.next_record(file, ordinal, buses) {
                Ok(()) => {}
                Err(why) => {
                    self.done = true;
                    *ordinal += 1;
                    let why = format!(
                        "data group {}, after record {}: {why}; the rest of the group is not read",
                        self.group.index, self.record_in_group
                    );
                    let t = self.last_t.max(i64::MIN + 1);
                    self.head = Some((
                        t,
                        Record::Reject(Reject::new(*ordinal, RejectKind::BadRecord, why, b"")),
                    ));
                }
            }
        }
    }

    fn next_record(
        &mut self,
        file: &File<'a>,
        ordinal: &mut u64,
        buses: &mut BusNames,
    ) -> Result<(), String> {
        let idn = self.group.rec_id_size;
        let gi = if idn == 0 {
            match self.group.groups.iter().position(|g| !g.is_vlsd) {
                Some(i) => i,
                None => {
                    self.done = true;
                    return Ok(());
                }
            }
        } else {
            let Some(raw) = self.stream.take(file, idn)? else {
                self.done = true;
                return Ok(());
            };
            let mut id = 0u64;
            for (i, &b) in raw.iter().enumerate() {
                id |= (b as u64) << (8 * i);
            }
            self.group
                .groups
                .iter()
                .position(|g| g.record_id == id)
                .ok_or_else(|| format!("record id {id} names no channel group"))?
        };
        let g = &self.group.groups[gi];
        if g.is_vlsd {
            let Some(len) = self.stream.take(file, 4)? else {
                return Err("the data ends inside a VLSD record".into());
            };
            let len = u32::from_le_bytes(len.try_into().unwrap()) as usize;
            if len > MAX_RECORD {
                return Err(format!("a VLSD record claims {len} bytes"));
            }
            let bytes = self
                .stream
                .take(file, len)?
                .ok_or("the data ends inside a VLSD record")?;
            // Into the group's buffer, kept from frame to frame: not a fresh one for each.
            let held = &mut self.vlsd_bytes[gi];
            held.clear();
            held.extend_from_slice(bytes);
            return Ok(());
        }
        let size = g.data_bytes + g.inval_bytes;
        if size == 0 && idn == 0 {
            // Records of no bytes would be read for ever from the same place.
            self.done = true;
            if self.group.data.is_empty() {
                return Ok(());
            }
            return Err("its channel group's records are 0 bytes long".into());
        }
        let Some(rec) = self.stream.take(file, size)? else {
            if idn > 0 {
                return Err("the data ends after a record id".into());
            }
            self.done = true;
            return Ok(());
        };
        // The record is read where it lies (the stream's block); the frame's own fields are
        // the other streams and VLSD buffers.
        self.record_in_group += 1;
        *ordinal += 1;
        let g = &self.group.groups[gi];
        // by reference: the field and its conversion copied out were a dozen moves a record
        let t_s = g
            .time
            .as_ref()
            .and_then(|(f, cc)| f.number(rec).map(|x| cc.apply(x)));
        let t_ns = match t_s {
            Some(t) if t.is_finite() && (t * 1e9).abs() < 9.0e18 => {
                self.start_ns.checked_add((t * 1e9).round() as i64)
            }
            _ => None,
        };
        let Some(t_ns) = t_ns else {
            let why = format!(
                "data group {}, record {}: time {t_s:?} is not a usable number",
                self.group.index, self.record_in_group
            );
            self.head = Some((
                self.last_t.max(i64::MIN + 1),
                Record::Reject(Reject::new(*ordinal, RejectKind::BadTimestamp, why, b"")),
            ));
            return Ok(());
        };
        self.last_t = t_ns;
        if g.layout.kind.is_none() {
            self.head = Some((t_ns, Record::Meta));
            return Ok(());
        }
        let rec_line = *ordinal;
        // Built where it is kept (a frame is ~100 bytes; moved through each return it was
        // copied several times a record).
        let head = self
            .head
            .insert((t_ns, Record::Frame(CanFrame::new(t_ns, rec_line))));
        let Record::Frame(frame) = &mut head.1 else {
            unreachable!("just made a frame")
        };
        let read = read_frame(
            file,
            &g.layout,
            (&mut self.vlsd_bytes, &mut self.sd),
            gi,
            rec,
            g.data_bytes,
            frame,
            buses,
        );
        if let Err(why) = read {
            head.1 = Record::Reject(Reject::new(
                rec_line,
                RejectKind::BadRecord,
                format!(
                    "data group {}, record {}: {why}",
                    self.group.index, self.record_in_group
                ),
                b"",
            ));
        }
        Ok(())
    }
}

/// A frame record of channel group `gi` (`rec` its bytes, the invalidation bits from
/// `inval_start`) read into `f` (made with its time and line); its data bytes may come from
/// the group's VLSD buffer or its SD stream (`vlsd`).
#[allow(clippy::too_many_arguments)]
fn read_frame<'a>(
    file: &File<'a>,
    l: &FrameLayout,
    vlsd: (&mut [Vec<u8>], &mut [Option<Stream<'a>>]),
    gi: usize,
    rec: &[u8],
    inval_start: usize,
    f: &mut CanFrame,
    buses: &mut BusNames,
) -> Result<(), String> {
    let at = (gi, rec, inval_start);
    // The words by reference: copied out (~330 bytes) a record, they cost more than they saved.
    match l.words.as_ref().filter(|w| w.rec_len == rec.len()) {
        Some(w) => read_frame_by(file, l, vlsd, at, f, buses, |k| {
            w.words[k as usize].map(|x| x.read(rec))
        }),
        None => read_frame_by(file, l, vlsd, at, f, buses, |k| {
            l.field(k).as_ref().and_then(|x| x.uint(rec))
        }),
    }
}

/// [`read_frame`] with its integer fields read by `get`: by the group's words, or field by
/// field where a record has another length or a field no word.
#[inline(always)]
fn read_frame_by<'a>(
    file: &File<'a>,
    l: &FrameLayout,
    vlsd: (&mut [Vec<u8>], &mut [Option<Stream<'a>>]),
    (gi, rec, inval_start): (usize, &[u8], usize),
    f: &mut CanFrame,
    buses: &mut BusNames,
    get: impl Fn(FrameField) -> Option<u64>,
) -> Result<(), String> {
    let (vlsd_bytes, sd) = vlsd;
    if l.frame.is_some_and(|f| f.is_invalid(rec, inval_start)) {
        return Err("the record is marked invalid".into());
    }
    let kind = l.kind.expect("a frame layout");
    // Without a bus channel the group is one bus; loggers number buses from 1.
    let bus = get(FrameField::Bus).unwrap_or(1);
    f.bus = buses.intern_number(bus);
    f.error = kind == FrameKind::Error;
    f.remote = kind == FrameKind::Remote;
    let raw_id = match get(FrameField::Id) {
        Some(id) => id,
        None if f.error => 0,
        None => return Err("no ID".into()),
    };
    // Some writers keep the IDE flag in bit 31 of the ID.
    f.extended = get(FrameField::Ide)
        .map(|v| v != 0)
        .unwrap_or(raw_id & 0x8000_0000 != 0);
    f.id = (raw_id & 0x1FFF_FFFF) as u32;
    if !f.extended && f.id > 0x7FF {
        return Err(format!("standard id {:#x} wider than 11 bits", f.id));
    }
    f.fd = get(FrameField::Edl).is_some_and(|v| v != 0);
    f.brs = get(FrameField::Brs).is_some_and(|v| v != 0);
    f.esi = get(FrameField::Esi).is_some_and(|v| v != 0);
    let dlc = get(FrameField::Dlc).unwrap_or(0);
    if dlc > 15 {
        return Err(format!("DLC {dlc} (expected 0..=15)"));
    }
    f.dlc = dlc as u8;
    if f.remote || (f.error && l.data_bytes.is_none()) {
        return Ok(());
    }
    let len = match get(FrameField::DataLength) {
        Some(n) => n as usize,
        None => len_for_dlc(f.dlc, f.fd).unwrap_or(8),
    };
    if len > MAX_DATA || (!f.fd && len > 8) {
        return Err(format!("data length {len} for DLC {}", f.dlc));
    }
    if l.data_length.is_some() && !f.error && len_for_dlc(f.dlc, f.fd) != Some(len) {
        return Err(format!("DLC {} and data length {len} disagree", f.dlc));
    }
    let mut copy = |bytes: &[u8]| -> Result<(), String> {
        if bytes.len() < len {
            return Err(format!(
                "{len} data bytes expected, the record holds {}",
                bytes.len()
            ));
        }
        match <&[u8; 8]>::try_from(bytes.get(..8).unwrap_or_default()) {
            // A classic frame's bytes as one load, masked to its length, and one store, where a
            // copy of a length known only here was a call (the bytes past it stay zero).
            Ok(eight) if len <= 8 => {
                let mask = if len == 0 {
                    0
                } else {
                    u64::MAX >> (64 - 8 * len)
                };
                let word = u64::from_le_bytes(*eight) & mask;
                f.data[..8].copy_from_slice(&word.to_le_bytes());
            }
            _ => f.data[..len].copy_from_slice(&bytes[..len]),
        }
        Ok(())
    };
    match &l.vlsd {
        None => copy(
            l.data_bytes
                .and_then(|d| d.bytes(rec))
                .ok_or("no DataBytes in the record")?,
        )?,
        Some(Vlsd::Group(v)) => {
            // Used once: the group's next frame without a VLSD record before it finds none.
            let copied = copy(&vlsd_bytes[*v]);
            vlsd_bytes[*v].clear();
            copied?
        }
        Some(Vlsd::Stream(_)) => {
            let off = l
                .data_bytes
                .as_ref()
                .and_then(|x| x.uint(rec))
                .ok_or("no DataBytes offset")?;
            let sd = sd[gi].as_mut().expect("an SD stream");
            sd.skip_to(file, off)?;
            let n = sd
                .take(file, 4)?
                .ok_or("DataBytes offset past the end of its data")?;
            let n = u32::from_le_bytes(n.try_into().unwrap()) as usize;
            if n > MAX_RECORD {
                return Err(format!("a DataBytes value claims {n} bytes"));
            }
            copy(sd.take(file, n)?.ok_or("DataBytes cut short")?)?
        }
    }
    f.len = len as u8;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    /// A little-endian field's value by the definition, bit by bit (MDF 4.1 channel
    /// `bit_offset` from the LSB of byte `byte_offset`), `None` where the record is too short.
    fn le_bits(rec: &[u8], byte: usize, bit: u32, bits: u32) -> Option<u64> {
        let end = byte + (bit + bits).div_ceil(8) as usize;
        if end > rec.len() {
            return None;
        }
        let mut v = 0u64;
        for k in 0..bits {
            let at = bit + k;
            let b = (rec[byte + (at / 8) as usize] >> (at % 8)) & 1;
            v |= (b as u64) << k;
        }
        Some(v)
    }

    #[test]
    fn frame_fields_read_by_the_groups_words_as_one_by_one() {
        // Layouts of each kind with their integer fields at assorted bytes, bits and widths
        // (each absent in some), inline DataBytes, records of random bytes of the group's
        // length: read by the group's words and field by field, the same frame or the same
        // reject. Records of another length take the field-by-field path.
        let mut x = 0x9E37_79B9_7F4A_7C15u64;
        let mut next = move || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            x
        };
        let file = File {
            buf: &[],
            inflaters: std::cell::Cell::new(0),
        };
        let mut fast = 0;
        for case in 0..4000 {
            let rec_len = 72 + (next() % 24) as usize;
            let mut field = |bits: u32| {
                let bits = if bits == 0 {
                    1 + (next() % 32) as u32
                } else {
                    bits
                };
                let bit = (next() % 8) as u32;
                let byte = (next() as usize) % (rec_len - 8);
                (next() % 9 != 0).then_some(Field {
                    byte,
                    bit: bit.min(64 - bits),
                    bits,
                    data_type: 0,
                    invalid_bit: None,
                    word: None,
                })
            };
            let mut l = FrameLayout {
                kind: Some([FrameKind::Data, FrameKind::Remote, FrameKind::Error][case % 3]),
                bus: field(0),
                id: field(if case % 2 == 0 { 29 } else { 32 }),
                ide: field(1),
                dlc: field(4),
                data_length: field(if case % 4 == 0 { 7 } else { 0 }),
                brs: field(1),
                esi: field(1),
                edl: field(1),
                data_bytes: Some(Field {
                    byte: 0,
                    bit: 0,
                    bits: 8 * 64,
                    data_type: 10,
                    invalid_bit: None,
                    word: None,
                }),
                ..FrameLayout::default()
            };
            l.fix_to(rec_len);
            fast += usize::from(l.words.is_some());
            let mut by_field = l.clone();
            by_field.words = None;
            for len in [rec_len, rec_len + 1] {
                let mut rec: Vec<u8> = (0..len).map(|_| next() as u8).collect();
                if case % 5 == 0 {
                    rec[..16].fill(0); // small DLCs and lengths, standard ids
                }
                let read = |l: &FrameLayout| {
                    let (mut vlsd, mut sd) = (Vec::<Vec<u8>>::new(), Vec::new());
                    let (mut f, mut buses) = (CanFrame::new(7, 1), BusNames::default());
                    let r = read_frame(
                        &file,
                        l,
                        (&mut vlsd, &mut sd),
                        0,
                        &rec,
                        len,
                        &mut f,
                        &mut buses,
                    );
                    (r, f, buses.names().to_vec())
                };
                assert_eq!(read(&l), read(&by_field), "case {case}, {len}-byte record");
                // And by the definition: the payload is the record's first bytes (DataBytes
                // at byte 0), whatever follows them in the record, and nothing after it.
                let (r, f, _) = read(&l);
                if r.is_ok() {
                    let n = usize::from(f.len);
                    assert_eq!(f.data[..n], rec[..n], "case {case}: the payload");
                    assert!(f.data[n..].iter().all(|&b| b == 0), "case {case}: past it");
                }
            }
        }
        assert!(fast > 3000, "{fast} of 4000 layouts read by their words");
    }

    #[test]
    fn fields_read_as_their_bits_say_on_the_fast_path_and_off_it() {
        // Every bit position and width over a record and at its end (where the word read is
        // the record's last eight bytes), in records longer than a word, of one word, and
        // shorter (read byte by byte): the value the bits define.
        let whole: Vec<u8> = (0..19u32)
            .map(|i| (i.wrapping_mul(0x9E) ^ 0x5A) as u8)
            .collect();
        for rec in [&whole[..], &whole[..8], &whole[..5]] {
            for data_type in [0u8, 2, 4, 10] {
                for byte in 0..rec.len() + 2 {
                    for bit in 0..8 {
                        for bits in 1..=64 {
                            let f = Field {
                                byte,
                                bit,
                                bits,
                                data_type,
                                invalid_bit: None,
                                word: None,
                            };
                            // Read as it is, with its word for this record's length, and
                            // with one for another length (read as it is, then).
                            let want = le_bits(rec, byte, bit, bits);
                            for (f, how) in [
                                (f, "as it is"),
                                (f.fixed_to(rec.len()), "fixed"),
                                (f.fixed_to(rec.len() + 3), "fixed to another length"),
                            ] {
                                assert_eq!(
                                    f.uint(rec),
                                    want,
                                    "{} bytes, type {data_type}, byte {byte}, bit {bit}, {bits} bits, {how}",
                                    rec.len()
                                );
                            }
                            if data_type & 1 == 0
                                && bit + bits <= 64
                                && rec.len() >= 8
                                && want.is_some()
                            {
                                assert!(f.fixed_to(rec.len()).word.is_some(), "one load");
                            }
                        }
                    }
                }
            }
        }
        // A damaged channel block's width: no value, whatever the offset.
        for bits in [0, 65, u32::MAX - 6, u32::MAX] {
            for data_type in [0u8, 1] {
                let f = Field {
                    byte: 0,
                    bit: 7,
                    bits,
                    data_type,
                    invalid_bit: None,
                    word: None,
                };
                assert_eq!(f.uint(&whole), None, "{bits} bits, type {data_type}");
                let fixed = f.fixed_to(whole.len());
                assert_eq!(fixed.uint(&whole), None, "{bits} bits, type {data_type}");
            }
        }
        // Big-endian integers and floats (data types 1, 3, 5) by hand.
        let be = |data_type, bits| Field {
            byte: 1,
            bit: 0,
            bits,
            data_type,
            invalid_bit: None,
            word: None,
        };
        let mut rec = vec![0xEE];
        rec.extend_from_slice(&1.5f64.to_be_bytes());
        assert_eq!(be(5, 64).number(&rec), Some(1.5));
        assert_eq!(
            be(4, 64).number(&rec),
            Some(f64::from_le_bytes(rec[1..9].try_into().unwrap()))
        );
        let rec = [0xEE, 0xFF, 0x85, 0, 0];
        assert_eq!(be(1, 16).uint(&rec), Some(0xFF85));
        assert_eq!(be(3, 16).number(&rec), Some(-123.0));
        assert_eq!(
            be(2, 16).number(&rec),
            Some(f64::from(i16::from_le_bytes([0xFF, 0x85])))
        );
    }

    /// Builds a file block by block; each block is 8-byte aligned and returns its address.
    struct Builder {
        buf: Vec<u8>,
    }

    impl Builder {
        fn new() -> Self {
            let mut buf = vec![0u8; 64];
            buf[..8].copy_from_slice(b"MDF     ");
            buf[8..16].copy_from_slice(b"4.10    ");
            buf[28..30].copy_from_slice(&410u16.to_le_bytes());
            Builder { buf }
        }
        fn block(&mut self, id: &[u8; 2], links: &[u64], data: &[u8]) -> u64 {
            let at = self.buf.len() as u64;
            self.buf.extend_from_slice(b"##");
            self.buf.extend_from_slice(id);
            self.buf.extend_from_slice(&[0; 4]);
            let size = 24 + 8 * links.len() + data.len();
            self.buf.extend_from_slice(&(size as u64).to_le_bytes());
            self.buf
                .extend_from_slice(&(links.len() as u64).to_le_bytes());
            for l in links {
                self.buf.extend_from_slice(&l.to_le_bytes());
            }
            self.buf.extend_from_slice(data);
            while self.buf.len() % 8 != 0 {
                self.buf.push(0);
            }
            at
        }
        fn patch_link(&mut self, block: u64, i: usize, to: u64) {
            let o = block as usize + 24 + 8 * i;
            self.buf[o..o + 8].copy_from_slice(&to.to_le_bytes());
        }
        fn text(&mut self, s: &str) -> u64 {
            let mut d = s.as_bytes().to_vec();
            d.push(0);
            self.block(b"TX", &[], &d)
        }
        /// A channel: type, sync, data type, bit offset, byte offset, bit count.
        fn channel(
            &mut self,
            name: &str,
            ty: u8,
            sync: u8,
            dt: u8,
            byte: u32,
            bits: u32,
            data_link: u64,
        ) -> u64 {
            let tx = self.text(name);
            let mut d = vec![ty, sync, dt, 0];
            d.extend_from_slice(&byte.to_le_bytes());
            d.extend_from_slice(&bits.to_le_bytes());
            d.extend_from_slice(&[0; 4 + 4 + 4 + 48]);
            self.block(b"CN", &[0, 0, tx, 0, 0, data_link, 0, 0], &d)
        }
        fn chain(&mut self, cns: &[u64]) {
            for w in cns.windows(2) {
                self.patch_link(w[0], 0, w[1]);
            }
        }
    }

    fn cg_data(record_id: u64, flags: u16, data_bytes: u32) -> Vec<u8> {
        let mut d = Vec::new();
        d.extend_from_slice(&record_id.to_le_bytes());
        d.extend_from_slice(&0u64.to_le_bytes());
        d.extend_from_slice(&flags.to_le_bytes());
        d.extend_from_slice(&46u16.to_le_bytes());
        d.extend_from_slice(&[0; 4]);
        d.extend_from_slice(&data_bytes.to_le_bytes());
        d.extend_from_slice(&0u32.to_le_bytes());
        d
    }

    fn deflate(data: &[u8]) -> Vec<u8> {
        let mut z = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::default());
        z.write_all(data).unwrap();
        z.finish().unwrap()
    }

    fn dz(org: &[u8; 2], zip_type: u8, columns: u32, data: &[u8]) -> Vec<u8> {
        let stored = if zip_type == 1 {
            let rows = data.len() / columns as usize;
            let mut t = data.to_vec();
            for r in 0..rows {
                for c in 0..columns as usize {
                    t[c * rows + r] = data[r * columns as usize + c];
                }
            }
            t
        } else {
            data.to_vec()
        };
        let z = deflate(&stored);
        let mut d = org.to_vec();
        d.push(zip_type);
        d.push(0);
        d.extend_from_slice(&columns.to_le_bytes());
        d.extend_from_slice(&(data.len() as u64).to_le_bytes());
        d.extend_from_slice(&(z.len() as u64).to_le_bytes());
        d.extend_from_slice(&z);
        d
    }

    #[test]
    fn a_dz_block_inflates_to_exactly_its_promised_length_or_is_refused() {
        // Large enough to take several rounds of the inflater's growing output.
        let data: Vec<u8> = (0..300_000u32).map(|i| (i * 7 % 253) as u8).collect();
        let good = dz(b"DT", 0, 0, &data);
        assert_eq!(inflate_dz(&good, 8).unwrap(), data);
        let claim = |d: &mut Vec<u8>, n: u64| d[8..16].copy_from_slice(&n.to_le_bytes());
        for n in [data.len() as u64 - 1, data.len() as u64 + 1, 0] {
            let mut d = good.clone();
            claim(&mut d, n);
            let why = inflate_dz(&d, 8).unwrap_err();
            assert!(why.contains("##DZ at byte 8"), "{n}: {why}");
        }
        // The stream cut short (its length field agreeing), and its checksum damaged.
        let mut cut = good.clone();
        cut.truncate(cut.len() - 100);
        let zlen = (cut.len() - 24) as u64;
        cut[16..24].copy_from_slice(&zlen.to_le_bytes());
        let why = inflate_dz(&cut, 8).unwrap_err();
        assert!(why.contains("deflate"), "{why}");
        let mut sum = good.clone();
        *sum.last_mut().unwrap() ^= 1;
        let why = inflate_dz(&sum, 8).unwrap_err();
        assert!(why.contains("deflate"), "{why}");
        // An empty block.
        assert_eq!(
            inflate_dz(&dz(b"DT", 0, 0, &[]), 8).unwrap(),
            Vec::<u8>::new()
        );
    }

    #[test]
    fn buffers_reused_from_block_to_block_give_what_fresh_ones_give() {
        // One thread's buffers carried through blocks larger and smaller than the one before,
        // transposed and not, good and damaged: each block's bytes are its own data, and each
        // error is the one a fresh inflater gives, whatever the buffers held before.
        let big: Vec<u8> = (0..300_000u32).map(|i| (i * 7 % 253) as u8).collect();
        let rows: Vec<u8> = (0..13 * 301 + 5).map(|i| (i * 31 % 251) as u8).collect();
        let claim = |mut d: Vec<u8>, n: u64| {
            d[8..16].copy_from_slice(&n.to_le_bytes());
            d
        };
        let mut cut = dz(b"DT", 0, 0, &big);
        cut.truncate(cut.len() - 100);
        let zlen = (cut.len() - 24) as u64;
        cut[16..24].copy_from_slice(&zlen.to_le_bytes());
        let blocks: Vec<(Vec<u8>, Option<&[u8]>)> = vec![
            (dz(b"DT", 0, 0, &big), Some(&big)),
            (dz(b"DT", 1, 13, &rows), Some(&rows)),
            (claim(dz(b"DT", 0, 0, &rows), rows.len() as u64 + 1), None),
            (
                dz(b"DT", 1, 13, &big[..13 * 20_000 + 3]),
                Some(&big[..13 * 20_000 + 3]),
            ),
            (cut, None),
            (dz(b"DT", 0, 0, &[]), Some(&[])),
            (claim(dz(b"DT", 1, 13, &rows), rows.len() as u64 - 1), None),
            (dz(b"DT", 0, 0, &rows[..77]), Some(&rows[..77])),
        ];
        let mut bufs = InflateBuffers::default();
        let mut out = vec![0xAA; 400_000];
        for (k, (block, want)) in blocks.iter().enumerate() {
            let fresh = inflate_dz(block, 8);
            let reused = inflate_dz_into(block, 8, &mut out, &mut bufs).map(|()| out.clone());
            assert_eq!(reused, fresh, "block {k}");
            match want {
                Some(want) => assert_eq!(&reused.unwrap()[..], *want, "block {k}"),
                None => assert!(reused.unwrap_err().contains("##DZ at byte 8"), "block {k}"),
            }
            // Left dirty for the next block, as a buffer back from the reader is.
            out.iter_mut().for_each(|b| *b ^= 0x5A);
        }
    }

    /// CANedge's layout: unsorted, 1-byte record ids, a VLSD group (id 1) carrying DataBytes
    /// before each frame record (id 2); the time a u32 in 10 µs with a linear conversion; the
    /// IDE flag in bit 31 of the ID; no IDE channel.
    fn unsorted_vlsd_file(frames: &[(u32, u64, u8, &[u8])], compress: bool) -> Vec<u8> {
        in_blocks(frames, if compress { 2 } else { 1 })
    }

    /// The same file with its data in `blocks` blocks (more than one: in a `##DL` list, each
    /// deflated but the last; records straddle the cuts).
    fn in_blocks(frames: &[(u32, u64, u8, &[u8])], blocks: usize) -> Vec<u8> {
        records_in_blocks(frames, blocks, usize::MAX)
    }

    /// [`in_blocks`] with the VLSD record of frame `no_bytes` left out.
    fn records_in_blocks(
        frames: &[(u32, u64, u8, &[u8])],
        blocks: usize,
        no_bytes: usize,
    ) -> Vec<u8> {
        groups_file(&[(frames, blocks, no_bytes)])
    }

    /// A file of one data group per entry (frames, blocks, the frame without VLSD bytes), each
    /// as [`records_in_blocks`] lays it out, chained in order.
    fn groups_file(groups: &[(&[(u32, u64, u8, &[u8])], usize, usize)]) -> Vec<u8> {
        let mut b = Builder::new();
        let hd = b.block(b"HD", &[0, 0, 0, 0, 0, 0], &{
            let mut d = 1_700_000_000_000_000_000u64.to_le_bytes().to_vec();
            d.extend_from_slice(&[0; 24]);
            d
        });
        let dgs: Vec<u64> = groups
            .iter()
            .map(|&(frames, blocks, no_bytes)| data_group(&mut b, frames, blocks, no_bytes))
            .collect();
        b.patch_link(hd, 0, dgs[0]);
        for w in dgs.windows(2) {
            b.patch_link(w[0], 0, w[1]);
        }
        b.buf
    }

    /// One data group of [`records_in_blocks`]' layout, its DG block's place.
    fn data_group(
        b: &mut Builder,
        frames: &[(u32, u64, u8, &[u8])],
        blocks: usize,
        no_bytes: usize,
    ) -> u64 {
        let vlsd_cg = b.block(b"CG", &[0, 0, 0, 0, 0, 0], &cg_data(1, 0x1, 0));
        let mut cc = vec![1u8, 0, 0, 0, 0, 0, 2, 0];
        cc.extend_from_slice(&[0; 16]);
        cc.extend_from_slice(&0.0f64.to_le_bytes());
        cc.extend_from_slice(&1e-5f64.to_le_bytes());
        let cc = b.block(b"CC", &[0, 0, 0, 0], &cc);
        let time = b.channel("Timestamp", 2, 1, 0, 0, 32, 0);
        b.patch_link(time, 4, cc);
        let frame = b.channel("CAN_DataFrame", 0, 0, 10, 4, 8 * 15, 0);
        let bus = b.channel("CAN_DataFrame.BusChannel", 0, 0, 0, 4, 8, 0);
        let id = b.channel("CAN_DataFrame.ID", 0, 0, 0, 5, 32, 0);
        let dlc = b.channel("CAN_DataFrame.DLC", 0, 0, 0, 9, 4, 0);
        let len = b.channel("CAN_DataFrame.DataLength", 0, 0, 0, 10, 8, 0);
        let bytes = b.channel("CAN_DataFrame.DataBytes", 1, 0, 10, 11, 64, vlsd_cg);
        b.chain(&[bus, id, dlc, len, bytes]);
        b.patch_link(frame, 1, bus);
        b.chain(&[time, frame]);
        let cg = b.block(b"CG", &[0, time, 0, 0, 0, 0], &cg_data(2, 0x6, 19));
        b.patch_link(vlsd_cg, 0, cg);
        let mut data = Vec::new();
        let mut offset = 0u64;
        for (k, &(raw_id, t_10us, dl, payload)) in frames.iter().enumerate() {
            if k != no_bytes {
                data.push(1);
                data.extend_from_slice(&(payload.len() as u32).to_le_bytes());
                data.extend_from_slice(payload);
            }
            data.push(2);
            data.extend_from_slice(&(t_10us as u32).to_le_bytes());
            data.push(1);
            data.extend_from_slice(&raw_id.to_le_bytes());
            data.push(dl);
            data.push(payload.len() as u8);
            data.extend_from_slice(&offset.to_le_bytes());
            offset += 4 + payload.len() as u64;
        }
        let data_link = if blocks > 1 {
            // Cut a few bytes past each equal share, so that a record straddles each cut.
            let cuts: Vec<usize> = (0..=blocks)
                .map(|k| match k {
                    0 => 0,
                    k if k == blocks => data.len(),
                    k => k * data.len() / blocks + 3,
                })
                .collect();
            let mut links = vec![0u64];
            for (k, w) in cuts.windows(2).enumerate() {
                let piece = &data[w[0]..w[1]];
                links.push(if k + 1 < blocks {
                    b.block(b"DZ", &[], &dz(b"DT", 0, 0, piece))
                } else {
                    b.block(b"DT", &[], piece)
                });
            }
            let mut dl = vec![0u8; 4];
            dl.extend_from_slice(&(blocks as u32).to_le_bytes());
            for w in cuts.windows(2) {
                dl.extend_from_slice(&(w[0] as u64).to_le_bytes());
            }
            b.block(b"DL", &links, &dl)
        } else {
            b.block(b"DT", &[], &data)
        };
        b.block(
            b"DG",
            &[0, vlsd_cg, data_link, 0],
            &[1, 0, 0, 0, 0, 0, 0, 0],
        )
    }

    fn read(buf: &[u8]) -> Result<(Vec<Record>, BusNames), Mf4Error<()>> {
        let mut buses = BusNames::default();
        let mut out = Vec::new();
        for_each_record(buf, &mut buses, |r, _| {
            out.push(r.clone());
            Ok(())
        })?;
        Ok((out, buses))
    }

    fn frames(recs: &[Record]) -> Vec<CanFrame> {
        recs.iter()
            .filter_map(|r| match r {
                Record::Frame(f) => Some(*f),
                _ => None,
            })
            .collect()
    }

    const CASES: [(u32, u64, u8, &[u8]); 3] = [
        (0x123, 100, 3, &[1, 2, 3]),
        (0x8000_0000 | 0x1ABCDEF, 250, 8, &[9, 8, 7, 6, 5, 4, 3, 2]),
        (0x7FF, 400, 0, &[]),
    ];

    #[test]
    fn unsorted_records_with_vlsd_bytes_and_a_linear_time() {
        for compress in [false, true] {
            let (recs, buses) = read(&unsorted_vlsd_file(&CASES, compress)).unwrap();
            let f = frames(&recs);
            assert_eq!(recs.len(), 3, "compress {compress}: {recs:?}");
            assert_eq!(f.len(), 3);
            assert_eq!(
                (f[0].id, f[0].extended, f[0].payload()),
                (0x123, false, &[1u8, 2, 3][..])
            );
            assert_eq!(f[0].t_ns, 1_700_000_000_000_000_000 + 1_000_000);
            assert_eq!((f[1].id, f[1].extended, f[1].dlc), (0x1ABCDEF, true, 8));
            assert_eq!(f[1].payload(), CASES[1].3);
            assert_eq!(f[1].t_ns - f[0].t_ns, 1_500_000);
            assert_eq!((f[2].id, f[2].len), (0x7FF, 0));
            assert_eq!(buses.name(f[0].bus), "1");
            assert_eq!(f.iter().map(|f| f.line).collect::<Vec<_>>(), [1, 2, 3]);
        }
    }

    #[test]
    fn a_frame_whose_vlsd_record_is_missing_finds_no_bytes() {
        // The second frame's VLSD record left out: its 3 bytes are not the first frame's 8
        // again (the group's buffer is kept between frames), it is a reject.
        let cases: [(u32, u64, u8, &[u8]); 3] = [
            (0x123, 100, 8, &[1, 2, 3, 4, 5, 6, 7, 8]),
            (0x124, 200, 3, &[9, 9, 9]),
            (0x125, 300, 2, &[7, 6]),
        ];
        for blocks in [1, 2] {
            let (recs, _) = read(&records_in_blocks(&cases, blocks, 1)).unwrap();
            let f = frames(&recs);
            let ids: Vec<u32> = f.iter().map(|f| f.id).collect();
            assert_eq!(ids, [0x123, 0x125], "{blocks} blocks: {recs:?}");
            assert_eq!((f[0].payload(), f[1].payload()), (cases[0].3, cases[2].3));
            let rejects: Vec<&Reject> = recs
                .iter()
                .filter_map(|r| match r {
                    Record::Reject(r) => Some(r),
                    _ => None,
                })
                .collect();
            assert_eq!(rejects.len(), 1, "{recs:?}");
            assert!(
                rejects[0]
                    .detail
                    .contains("3 data bytes expected, the record holds 0"),
                "{}",
                rejects[0].detail
            );
        }
    }

    #[test]
    fn data_groups_merge_by_time_ties_to_the_earlier_group() {
        // Three groups whose times interleave and tie across groups, the last unsorted
        // within itself (a group is read in its own order): the frames come as a merge that
        // takes the least (time, group) head each time, written here.
        let times: [&[u64]; 3] = [
            &[1, 3, 3, 7, 9, 9, 12],
            &[0, 3, 5, 9, 9, 20],
            &[3, 2, 8, 1, 9],
        ];
        let payload = [0x11u8, 0x22];
        let per_group: Vec<Vec<(u32, u64, u8, &[u8])>> = times
            .iter()
            .enumerate()
            .map(|(g, ts)| {
                ts.iter()
                    .enumerate()
                    .map(|(k, &t)| (0x8000_0000 | (g as u32) << 8 | k as u32, t, 2, &payload[..]))
                    .collect()
            })
            .collect();
        let groups: Vec<_> = per_group.iter().map(|f| (&f[..], 1, usize::MAX)).collect();
        let (recs, _) = read(&groups_file(&groups)).unwrap();
        let got: Vec<u32> = frames(&recs).iter().map(|f| f.id).collect();
        let mut heads = [0usize; 3];
        let mut want = Vec::new();
        while let Some((_, g)) = (0..3)
            .filter(|&g| heads[g] < times[g].len())
            .map(|g| (times[g][heads[g]], g))
            .min()
        {
            want.push((g as u32) << 8 | heads[g] as u32);
            heads[g] += 1;
        }
        assert_eq!(got, want);
    }

    #[test]
    fn transposed_dz_inflates_to_the_records() {
        // Fewer rows than a tile, a tile and one row, several tiles and a part; record sizes
        // of 1, 13 and 84 bytes; bytes past the last whole row kept as stored.
        for (columns, n_rows, tail) in [
            (84, 7, 5),
            (13, 65, 0),
            (13, 300, 12),
            (1, 130, 0),
            (16, 64, 3),
            (84, 1000, 0),
            (8, 16, 0),
            (24, 33, 1),
            (31, 47, 7),
            (9, 72, 2),
            // 16 columns or more: tiles of 16, the last over the last 16
            (88, 1000, 3),
            (88, 17, 0),
            (17, 48, 16),
            (32, 31, 0),
            (47, 129, 46),
            (64, 16, 1),
        ] {
            let rows: Vec<u8> = (0..columns * n_rows + tail)
                .map(|i| (i * 31 % 251) as u8)
                .collect();
            let mut b = Builder::new();
            let at = b.block(b"DZ", &[], &dz(b"DT", 1, columns as u32, &rows));
            let file = File {
                buf: &b.buf,
                inflaters: Default::default(),
            };
            assert_eq!(
                &file.block_bytes(at).unwrap()[..],
                &rows[..],
                "{columns} x {n_rows} + {tail}"
            );
        }
    }

    #[test]
    fn a_damaged_block_is_a_reject_naming_its_group_and_record() {
        let mut buf = unsorted_vlsd_file(&CASES, true);
        // Damage the deflate stream of the first (DZ) block.
        let dz_at = memchr::memmem::find(&buf, b"##DZ").unwrap();
        buf[dz_at + 24 + 24 + 4] ^= 0xFF;
        buf[dz_at + 24 + 24 + 5] ^= 0xFF;
        let (recs, _) = read(&buf).unwrap();
        let Some(Record::Reject(r)) = recs.last() else {
            panic!("{recs:?}")
        };
        assert!(
            r.detail.contains("data group 1") && r.detail.contains("##DZ"),
            "{}",
            r.detail
        );
    }

    #[test]
    fn blocks_inflated_ahead_come_in_order_and_a_damaged_one_ends_the_group_there() {
        // 40 frames over 6 blocks (5 deflated, inflated on the stream's own thread).
        let payloads: Vec<[u8; 3]> = (0..40u8).map(|k| [k, k ^ 0x55, 7]).collect();
        let cases: Vec<(u32, u64, u8, &[u8])> = payloads
            .iter()
            .enumerate()
            .map(|(k, p)| (0x100 + k as u32, 100 * (k as u64 + 1), 3, &p[..]))
            .collect();
        let whole = in_blocks(&cases, 6);
        let got = frames(&read(&whole).unwrap().0);
        let ids: Vec<u32> = got.iter().map(|f| f.id).collect();
        assert_eq!(ids, (0x100..0x128).collect::<Vec<u32>>());
        assert!(got.iter().zip(&payloads).all(|(f, p)| f.payload() == p));
        // The fourth block's deflate stream damaged: the frames of the first three blocks,
        // then one reject naming the block; none after it.
        let mut buf = whole.clone();
        let fourth = memchr::memmem::find_iter(&buf, b"##DZ").nth(3).unwrap();
        buf[fourth + 24 + 24 + 4] ^= 0xFF;
        buf[fourth + 24 + 24 + 5] ^= 0xFF;
        let (recs, _) = read(&buf).unwrap();
        let Some(Record::Reject(r)) = recs.last() else {
            panic!("{recs:?}")
        };
        assert!(
            r.detail.contains(&format!("##DZ at byte {fourth}")),
            "{}",
            r.detail
        );
        let before = frames(&recs);
        assert!(before.len() >= 18 && before.len() < 27, "{}", before.len());
        assert!(before.iter().zip(&got).all(|(a, b)| a == b));
        assert_eq!(recs.len(), before.len() + 1);
    }

    #[test]
    fn a_stream_of_deflated_blocks_reads_through_its_thread_and_keeps_its_first_error() {
        // 714 records of 7 bytes over four blocks, the second stored, the others deflated.
        let data: Vec<u8> = (0..4998u32).map(|i| (i * 13 % 251) as u8).collect();
        let mut b = Builder::new();
        let cuts = [0, 1200, 2500, 3900, 4998];
        let blocks: Vec<u64> = cuts
            .windows(2)
            .enumerate()
            .map(|(k, w)| match k {
                1 => b.block(b"DT", &[], &data[w[0]..w[1]]),
                _ => b.block(b"DZ", &[], &dz(b"DT", 0, 0, &data[w[0]..w[1]])),
            })
            .collect();
        let read_all = |buf: &[u8]| {
            let file = File {
                buf,
                inflaters: Default::default(),
            };
            let mut s = Stream::new(blocks.clone());
            let mut got = Vec::new();
            let end = loop {
                match s.take(&file, 7) {
                    Ok(Some(x)) => got.extend_from_slice(x),
                    Ok(None) => break None,
                    Err(e) => break Some((e, s.take(&file, 7).unwrap_err(), s.offset())),
                }
            };
            (got, end, s.inflater.is_some(), file.inflaters.get())
        };
        let (got, end, threaded, inflaters) = read_all(&b.buf);
        assert!(end.is_none());
        assert_eq!(got, data);
        assert!(threaded && inflaters == 1);
        // The third block damaged: the bytes before it, then its error, again on a retry, and
        // the stream's position where the damaged block begins.
        let mut buf = b.buf.clone();
        let third = blocks[2] as usize;
        buf[third + 24 + 24 + 4] ^= 0xFF;
        buf[third + 24 + 24 + 5] ^= 0xFF;
        let (got, end, _, _) = read_all(&buf);
        let (first, again, offset) = end.expect("an error");
        assert!(first.contains(&format!("##DZ at byte {third}")), "{first}");
        assert_eq!(first, again);
        // 357 whole records (2,499 bytes); the 358th needs the damaged block: after two tries
        // the stream still stands where that record begins.
        assert_eq!(got, data[..2499]);
        assert_eq!(offset, 2499);
    }

    #[test]
    fn a_file_cut_short_is_an_error_or_rejects_never_a_panic() {
        // Every cut is an error that says what is wrong with the structure, or records in
        // which every frame read is one of the file's and every frame lost is a reject.
        for compress in [false, true] {
            let whole = unsorted_vlsd_file(&CASES, compress);
            let (mut errors, mut with_rejects) = (0, 0);
            for cut in 0..whole.len() {
                match read(&whole[..cut]) {
                    Ok((recs, _)) => {
                        let got = frames(&recs);
                        let rejects = recs
                            .iter()
                            .filter(|r| matches!(r, Record::Reject(_)))
                            .count();
                        for f in &got {
                            assert!(
                                CASES
                                    .iter()
                                    .any(|c| f.payload() == c.3 && f.id == c.0 & 0x1FFF_FFFF),
                                "cut at {cut}: a frame the file does not hold: {f:?}"
                            );
                        }
                        assert!(
                            got.len() == CASES.len() || rejects >= 1,
                            "cut at {cut} of {}: {} of {} frames and no reject",
                            whole.len(),
                            got.len(),
                            CASES.len()
                        );
                        with_rejects += usize::from(rejects >= 1);
                    }
                    // Past the 64-byte identification block, the error says where.
                    Err(Mf4Error::Structure(m) | Mf4Error::NotMf4(m)) if cut >= 64 => {
                        assert!(m.contains("byte "), "cut at {cut}: where? {m:?}");
                        errors += 1;
                    }
                    Err(Mf4Error::NotMf4(m)) => {
                        assert!(m.len() > 10, "cut at {cut}: a message that explains: {m:?}");
                        errors += 1;
                    }
                    Err(e) => panic!("cut at {cut}: {e:?}"),
                }
            }
            eprintln!(
                "compress {compress}: {} cuts, {errors} errors, {with_rejects} with rejects",
                whole.len()
            );
            assert!(errors > 0, "some cuts break the block structure");
        }
        assert!(matches!(
            read(b"(1.0) can0 123#00"),
            Err(Mf4Error::NotMf4(_))
        ));
    }

    #[test]
    fn looping_chains_and_empty_records_end_instead_of_hanging() {
        // A channel group whose next link is itself (cargo fuzz: a hang).
        let mut buf = unsorted_vlsd_file(&CASES, false);
        let cg_at = memchr::memmem::find_iter(&buf, b"##CG").nth(1).unwrap();
        buf[cg_at + 24..cg_at + 32].copy_from_slice(&(cg_at as u64).to_le_bytes());
        let e = read(&buf).unwrap_err();
        assert!(format!("{e:?}").contains("chain loops back"), "{e:?}");
        // A data list whose next list is itself.
        let mut buf = unsorted_vlsd_file(&CASES, true);
        let dl_at = memchr::memmem::find(&buf, b"##DL").unwrap();
        buf[dl_at + 24..dl_at + 32].copy_from_slice(&(dl_at as u64).to_le_bytes());
        assert!(format!("{:?}", read(&buf).unwrap_err()).contains("chain loops back"));
        // A sorted group of 0-byte records over some data: one reject, not endless records.
        let mut b = Builder::new();
        let hd = b.block(b"HD", &[0, 0, 0, 0, 0, 0], &[0; 32]);
        let cg = b.block(b"CG", &[0, 0, 0, 0, 0, 0], &cg_data(0, 0, 0));
        let dt = b.block(b"DT", &[], &[1, 2, 3]);
        let dg = b.block(b"DG", &[0, cg, dt, 0], &[0; 8]);
        b.patch_link(hd, 0, dg);
        let (recs, _) = read(&b.buf).unwrap();
        assert_eq!(recs.len(), 1);
        assert!(matches!(&recs[0], Record::Reject(r) if r.detail.contains("0 bytes long")));
    }
}

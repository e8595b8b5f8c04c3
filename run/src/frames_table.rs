//! `frames.parquet`: every CAN frame of a measured run as the log held it, decoded or not.

use crate::dir::RunDirError;
use crate::row_group::RowGroup;
use crate::table::{
    binary_column, coded_str_column, read_table, str_values, take_reserved, vec_column,
};
use polars::prelude::*;
use polars_arrow::bitmap::MutableBitmap;
use std::path::Path;

/// One frame as `frames.parquet` stores it.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FrameRow<'a> {
    pub t_ns: i64,
    /// Seconds since the run's first frame.
    pub t_s: f64,
    /// Index into the bus names given at [`FrameColumns::set_bus_names`].
    pub bus: u32,
    pub id: u32,
    pub extended: bool,
    pub fd: bool,
    pub brs: bool,
    pub esi: bool,
    pub remote: bool,
    pub error: bool,
    pub dlc: u8,
    pub data: &'a [u8],
    /// The log line (or record index) the frame came from.
    pub line: u64,
}

/// A frame read back from `frames.parquet`.
#[derive(Clone, Debug, PartialEq)]
pub struct StoredFrame {
    pub t_ns: i64,
    pub bus: String,
    pub id: u32,
    pub extended: bool,
    pub fd: bool,
    pub remote: bool,
    pub error: bool,
    pub dlc: u8,
    pub data: Vec<u8>,
}

/// Column buffers of `frames.parquet`.
pub struct FrameColumns {
    bus_names: Vec<String>,
    t_ns: Vec<i64>,
    t_s: Vec<f64>,
    bus: Vec<u32>,
    id: Vec<u32>,
    /// A row's six flags as the bits of one byte (extended, fd, brs, esi, remote, error from
    /// bit 0): one push a row, the six bitmaps made at the drain.
    flags: Vec<u8>,
    dlc: Vec<u8>,
    data: Vec<u8>,
    offsets: Vec<usize>,
    line: Vec<u64>,
    /// Rows each fixed-size column (`offsets`: one more) has capacity for, counted by
    /// [`make_room`](Self::make_room): the one check of [`push`](Self::push), for the eight it
    /// had, a column each (the payload bytes, of no fixed size, keep their own). It stays true because no method shrinks a column's capacity
    /// (`take_reserved` replaces a column by one of at least the same).
    room: usize,
}

impl Default for FrameColumns {
    fn default() -> Self {
        FrameColumns {
            bus_names: Vec::new(),
            t_ns: Vec::new(),
            t_s: Vec::new(),
            bus: Vec::new(),
            id: Vec::new(),
            flags: Default::default(),
            dlc: Vec::new(),
            data: Vec::new(),
            offsets: vec![0],
            line: Vec::new(),
            room: 0,
        }
    }
}

/// The buffered rows' columns as slices, for a reader of a whole batch (the decoder).
pub struct FrameSlices<'a> {
    pub t_s: &'a [f64],
    pub bus: &'a [u32],
    pub id: &'a [u32],
    /// Each row's flags, [`FrameColumns::EXTENDED`] and the rest.
    pub flags: &'a [u8],
    /// Every row's payload end to end; row `i`'s is `data[offsets[i]..offsets[i + 1]]`.
    pub data: &'a [u8],
    pub offsets: &'a [usize],
    pub line: &'a [u64],
}

impl FrameColumns {
    /// The bits of a row's flag byte.
    pub const EXTENDED: u8 = 1 << 0;
    pub const REMOTE: u8 = 1 << 4;
    pub const ERROR: u8 = 1 << 5;

    pub fn slices(&self) -> FrameSlices<'_> {
        FrameSlices {
            t_s: &self.t_s,
            bus: &self.bus,
            id: &self.id,
            flags: &self.flags,
            data: &self.data,
            offsets: &self.offsets,
            line: &self.line,
        }
    }

    /// The names the rows' bus codes index; a reader learns buses as it goes, so the names
    /// are given before each drain.
    pub fn set_bus_names(&mut self, names: &[String]) {
        if names.len() != self.bus_names.len() {
            self.bus_names = names.to_vec();
        }
    }

    /// `other`'s rows appended after these (the same bus codes), `other` left empty.
    pub fn append(&mut self, other: &mut FrameColumns) {
        let base = self.data.len();
        self.t_ns.append(&mut other.t_ns);
        self.t_s.append(&mut other.t_s);
        self.bus.append(&mut other.bus);
        self.id.append(&mut other.id);
        self.flags.append(&mut other.flags);
        self.dlc.append(&mut other.dlc);
        self.data.append(&mut other.data);
        self.offsets
            .extend(other.offsets[1..].iter().map(|&o| base + o));
        other.offsets.truncate(1);
        self.line.append(&mut other.line);
    }

    /// Empty buffers with room for `rows` frames of up to 8 bytes.
    pub fn with_capacity(rows: usize) -> Self {
        FrameColumns {
            t_ns: Vec::with_capacity(rows),
            t_s: Vec::with_capacity(rows),
            bus: Vec::with_capacity(rows),
            id: Vec::with_capacity(rows),
            flags: Vec::with_capacity(rows),
            dlc: Vec::with_capacity(rows),
            data: Vec::with_capacity(8 * rows),
            offsets: {
                let mut o = Vec::with_capacity(rows + 1);
                o.push(0);
                o
            },
            line: Vec::with_capacity(rows),
            ..Default::default()
        }
        .counted()
    }

    /// With [`room`](Self::room) counted from the columns' capacities.
    fn counted(mut self) -> Self {
        self.room = self.capacity();
        self
    }

    /// Rows every fixed-size column has capacity for.
    fn capacity(&self) -> usize {
        [
            self.t_ns.capacity(),
            self.t_s.capacity(),
            self.bus.capacity(),
            self.id.capacity(),
            self.flags.capacity(),
            self.dlc.capacity(),
            self.offsets.capacity().saturating_sub(1),
            self.line.capacity(),
        ]
        .into_iter()
        .min()
        .unwrap_or(0)
    }

    /// Room for at least one more row in every fixed-size column, counted.
    #[cold]
    #[inline(never)]
    fn make_room(&mut self) {
        let rows = self.t_ns.len();
        // doubling, as each column's own push grew it
        let more = rows.max(64);
        self.t_ns.reserve(more);
        self.t_s.reserve(more);
        self.bus.reserve(more);
        self.id.reserve(more);
        self.flags.reserve(more);
        self.dlc.reserve(more);
        self.offsets.reserve(more);
        self.line.reserve(more);
        self.room = self.capacity();
    }

    /// Buffered row `i` as it was pushed.
    pub fn row(&self, i: usize) -> FrameRow<'_> {
        let bits = self.flags[i];
        let flag = |k: usize| bits & (1 << k) != 0;
        FrameRow {
            t_ns: self.t_ns[i],
            t_s: self.t_s[i],
            bus: self.bus[i],
            id: self.id[i],
            extended: flag(0),
            fd: flag(1),
            brs: flag(2),
            esi: flag(3),
            remote: flag(4),
            error: flag(5),
            dlc: self.dlc[i],
            data: &self.data[self.offsets[i]..self.offsets[i + 1]],
            line: self.line[i],
        }
    }

    /// Called once a frame from the reader's loop in another crate: inlined there.
    #[inline]
    pub fn push(&mut self, f: &FrameRow) {
        let rows = self.t_ns.len();
        if rows >= self.room {
            self.make_room();
        }
        let bits = [f.extended, f.fd, f.brs, f.esi, f.remote, f.error]
            .iter()
            .enumerate()
            .fold(0u8, |b, (k, &v)| b | (u8::from(v) << k));
        // A classic frame's eight bytes as one store, not a copy of a length known only here.
        match <&[u8; 8]>::try_from(f.data) {
            Ok(eight) => self.data.extend_from_slice(eight),
            Err(_) => self.data.extend_from_slice(f.data),
        }
        debug_assert!(self.capacity() >= self.room && self.room > rows);
        // SAFETY: every fixed-size column holds `rows` values (`offsets` one more: every
        // method adds and removes whole rows, `take_frame` all of them even when it fails)
        // and has capacity for `room` > `rows` of them (the field's invariant), so each write
        // below is into its column's spare room.
        unsafe {
            put(&mut self.t_ns, f.t_ns);
            put(&mut self.t_s, f.t_s);
            put(&mut self.bus, f.bus);
            put(&mut self.id, f.id);
            put(&mut self.flags, bits);
            put(&mut self.dlc, f.dlc);
            put(&mut self.offsets, self.data.len());
            put(&mut self.line, f.line);
        }
    }
}

impl RowGroup for FrameColumns {
    fn rows(&self) -> usize {
        self.t_s.len()
    }

    fn take_frame(&mut self) -> PolarsResult<DataFrame> {
        let taken = self.take_columns();
        if taken.is_err() {
            // Every column emptied, none left longer than another: `push`'s invariant.
            self.clear_rows();
        }
        taken
    }
}

impl FrameColumns {
    /// Every row dropped, the columns' capacity kept.
    fn clear_rows(&mut self) {
        self.t_ns.clear();
        self.t_s.clear();
        self.bus.clear();
        self.id.clear();
        self.flags.clear();
        self.dlc.clear();
        self.data.clear();
        self.offsets.truncate(1);
        self.line.clear();
    }

    /// The rows as a frame, the columns left empty (on an error, some of them).
    fn take_columns(&mut self) -> PolarsResult<DataFrame> {
        let n = self.t_ns.len();
        let [ext, fd, brs, esi, remote, error] =
            std::array::from_fn(|k| flag_bitmap(&self.flags, k));
        self.flags.clear();
        let flag = |name: &str, v: MutableBitmap| -> Column {
            BooleanChunked::from_bitmap(name.into(), v.into())
                .into_series()
                .into()
        };
        let bus = coded_str_column("bus", &self.bus_names, &self.bus)?;
        self.bus.clear();
        let data = binary_column("data", take_reserved(&mut self.data), &self.offsets[1..])?;
        self.offsets.truncate(1);
        let cols = vec![
            vec_column::<Float64Type>("t_s", take_reserved(&mut self.t_s)),
            vec_column::<Int64Type>("t_ns", take_reserved(&mut self.t_ns)),
            // Plain strings (Parquet dictionary-encodes them): the bus names are known only at
            // the end, and an enum's categories are fixed in the schema when the file opens.
            bus,
            vec_column::<UInt32Type>("id", take_reserved(&mut self.id)),
            flag("extended", ext),
            flag("fd", fd),
            flag("brs", brs),
            flag("esi", esi),
            flag("remote", remote),
            flag("error", error),
            vec_column::<UInt8Type>("dlc", take_reserved(&mut self.dlc)),
            data,
            vec_column::<UInt64Type>("line", take_reserved(&mut self.line)),
        ];
        DataFrame::new(n, cols)
    }
}

/// `value` pushed onto `column` without a check of its capacity.
///
/// # Safety
/// `column` has spare capacity for one more value.
#[inline(always)]
unsafe fn put<T>(column: &mut Vec<T>, value: T) {
    let len = column.len();
    // SAFETY: the caller's promise: `len < capacity`.
    unsafe {
        column.as_mut_ptr().add(len).write(value);
        column.set_len(len + 1);
    }
}

/// Bit `k` of every row's flag byte as a bitmap (row `i` at bit `i`): eight rows at a time,
/// their bits `k` gathered into one byte by a multiply.
fn flag_bitmap(flags: &[u8], k: usize) -> MutableBitmap {
    let mut bytes = Vec::with_capacity(flags.len().div_ceil(8));
    let mut eights = flags.chunks_exact(8);
    for c in &mut eights {
        let lows =
            (u64::from_le_bytes(c.try_into().expect("8 bytes")) >> k) & 0x0101_0101_0101_0101;
        // Byte j's low bit lands at bit 56 + j.
        bytes.push((lows.wrapping_mul(0x0102_0408_1020_4080) >> 56) as u8);
    }
    let rest = eights.remainder();
    if !rest.is_empty() {
        bytes.push(
            rest.iter()
                .enumerate()
                .fold(0u8, |b, (j, &f)| b | (((f >> k) & 1) << j)),
        );
    }
    MutableBitmap::from_vec(bytes, flags.len())
}

/// Every frame of a `frames.parquet`, in file order.
pub fn read_frames(path: &Path) -> Result<Vec<StoredFrame>, RunDirError> {
    let df = read_table(path)?;
    let read = || -> PolarsResult<Vec<StoredFrame>> {
        let t_ns = df.column("t_ns")?.i64()?.clone();
        let id = df.column("id")?.u32()?.clone();
        let [ext, fd, remote, error] = ["extended", "fd", "remote", "error"]
            .map(|c| df.column(c).and_then(|c| c.bool().cloned()));
        let (ext, fd, remote, error) = (ext?, fd?, remote?, error?);
        let dlc = df.column("dlc")?.u8()?.clone();
        let data = df.column("data")?.binary()?.clone();
        let bus = str_values(&df, "bus")?;
        Ok((0..df.height())
            .map(|i| StoredFrame {
                t_ns: t_ns.get(i).unwrap_or(0),
                bus: bus[i].clone().unwrap_or_else(|| "can".into()),
                id: id.get(i).unwrap_or(0),
                extended: ext.get(i).unwrap_or(false),
                fd: fd.get(i).unwrap_or(false),
                remote: remote.get(i).unwrap_or(false),
                error: error.get(i).unwrap_or(false),
                dlc: dlc.get(i).unwrap_or(0),
                data: data.get(i).unwrap_or(&[]).to_vec(),
            })
            .collect())
    };
    read().map_err(|e| crate::table::schema_err(path, e))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::row_group::Table;

    #[test]
    fn flag_bytes_become_the_bitmaps_of_each_flag() {
        // Row counts on and off the eight-row blocks; each flag's bitmap by the definition.
        for rows in [0usize, 1, 7, 8, 9, 64, 1000] {
            let flags: Vec<u8> = (0..rows).map(|i| (i * 37 % 64) as u8).collect();
            for k in 0..6 {
                let got: Vec<bool> = flag_bitmap(&flags, k).iter().collect();
                let want: Vec<bool> = flags.iter().map(|f| f >> k & 1 == 1).collect();
                assert_eq!(got, want, "{rows} rows, flag {k}");
            }
        }
    }

    #[test]
    fn pushed_rows_read_back_through_growth_appends_and_drains() {
        // Rows of every payload length (0 to 64 bytes, 8 among them) pushed into columns
        // that start empty, small or sized, emptied by appends into another and drained into
        // a frame: each reads back as pushed (the push checks one count of room for eight
        // columns).
        let payload: Vec<u8> = (0..64).map(|b| b * 3 + 1).collect();
        let row = |i: usize| FrameRow {
            t_ns: i as i64 * 7 - 50,
            t_s: i as f64 * 0.25,
            bus: (i % 3) as u32,
            id: i as u32 * 13,
            extended: i % 2 == 0,
            fd: i % 5 == 0,
            brs: i % 7 == 0,
            esi: i % 11 == 0,
            remote: i % 13 == 0,
            error: i % 17 == 0,
            dlc: (i % 16) as u8,
            data: &payload[..i * 7 % 65],
            line: i as u64 + 1,
        };
        let (mut all, mut pushed, mut i) = (FrameColumns::default(), Vec::new(), 0);
        for start in [
            FrameColumns::default(),
            FrameColumns::with_capacity(1),
            FrameColumns::with_capacity(100),
        ] {
            let mut c = start;
            for round in 0..3 {
                for _ in 0..50 + 70 * round {
                    c.push(&row(i));
                    pushed.push(i);
                    i += 1;
                }
                let these = &pushed[pushed.len() - c.rows()..];
                for (k, &j) in these.iter().enumerate() {
                    assert_eq!(c.row(k), row(j), "row {k} of a part");
                }
                all.append(&mut c);
                assert_eq!(c.rows(), 0);
            }
        }
        for (k, &j) in pushed.iter().enumerate() {
            assert_eq!(all.row(k), row(j), "row {k} of the whole");
        }
        all.set_bus_names(&["a".into(), "b".into(), "c".into()]);
        assert_eq!(all.take_frame().unwrap().height(), pushed.len());
        for j in 0..300 {
            all.push(&row(j));
        }
        for j in 0..300 {
            assert_eq!(all.row(j), row(j), "row {j} after the drain");
        }
    }

    #[test]
    fn frames_round_trip_with_their_flags_payloads_and_bus_names() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("frames.parquet");
        let mut t = Table::create(&p, FrameColumns::default()).unwrap();
        let rows = [
            FrameRow {
                t_ns: 10,
                t_s: 0.0,
                bus: 0,
                id: 0x123,
                dlc: 2,
                data: &[0xde, 0xad],
                line: 1,
                ..Default::default()
            },
            FrameRow {
                t_ns: 25,
                t_s: 15e-9,
                bus: 1,
                id: 0x1abcdef,
                extended: true,
                fd: true,
                brs: true,
                dlc: 9,
                data: &[7; 12],
                line: 3,
                ..Default::default()
            },
            FrameRow {
                t_ns: 30,
                bus: 0,
                id: 0x7ff,
                remote: true,
                dlc: 8,
                line: 4,
                ..Default::default()
            },
        ];
        let mut c = FrameColumns::with_capacity(1);
        for r in &rows {
            c.push(r);
        }
        for (k, r) in rows.iter().enumerate() {
            assert_eq!(&c.row(k), r, "row {k} reads back as pushed");
        }
        t.columns().push(&rows[0]);
        t.columns().set_bus_names(&["can0".into()]);
        t.flush().unwrap();
        t.columns().push(&rows[1]);
        t.columns().push(&rows[2]);
        t.columns().set_bus_names(&["can0".into(), "vcan1".into()]);
        assert_eq!(t.finish().unwrap(), 3);
        let back = read_frames(&p).unwrap();
        assert_eq!(back.len(), 3);
        assert_eq!(
            (back[0].bus.as_str(), back[0].id, back[0].data.as_slice()),
            ("can0", 0x123, &[0xde, 0xad][..])
        );
        assert_eq!(
            (
                back[1].bus.as_str(),
                back[1].extended,
                back[1].fd,
                back[1].dlc
            ),
            ("vcan1", true, true, 9)
        );
        assert_eq!(back[1].data, vec![7; 12]);
        assert!(back[2].remote && back[2].data.is_empty());
    }

    #[test]
    fn a_bus_code_without_a_name_is_an_error_not_a_panic() {
        let mut c = FrameColumns::default();
        c.push(&FrameRow {
            bus: 2,
            ..Default::default()
        });
        assert!(c.take_frame().is_err());
        // The failed drain leaves no column longer than another: pushes go on from empty.
        assert_eq!(c.rows(), 0);
        for i in 0..100u32 {
            c.push(&FrameRow {
                id: i,
                data: &[7; 8],
                ..Default::default()
            });
        }
        for i in 0..100u32 {
            assert_eq!(c.row(i as usize).id, i);
        }
        c.set_bus_names(&["can0".into()]);
        assert_eq!(c.take_frame().unwrap().height(), 100);
    }
}

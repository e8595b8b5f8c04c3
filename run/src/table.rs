//! Parquet tables of a run: a streaming writer (one row group per batch) and the typed
//! rows of the unit and speed tables that every stage reads.

use crate::dir::RunDirError;
use crate::parquet_file::ParquetTable;
use crate::row_group::RowGroup;
use polars::prelude::*;
use std::fs::File;
use std::path::Path;

/// Writes a table batch by batch on a thread of its own, so decoding and Parquet encoding
/// overlap; one batch in flight at most keeps memory bounded. A live table
/// ([`create_live`](Self::create_live)) is written on the caller's thread instead, each batch
/// published whole before `write` returns.
pub struct TableWriter {
    path: String,
    tx: Option<std::sync::mpsc::SyncSender<DataFrame>>,
    worker: Option<std::thread::JoinHandle<Result<(), RunDirError>>>,
    live: Option<crate::live_file::LiveParquet>,
    rows: u64,
}

fn pq_err(path: &str, e: PolarsError) -> RunDirError {
    crate::row_group::parquet_error(path, e)
}

impl TableWriter {
    pub fn create(path: &Path, schema: &Schema) -> Result<Self, RunDirError> {
        let file =
            File::create(path).map_err(|e| RunDirError::io(path, "cannot create table", e))?;
        let p = path.display().to_string();
        let mut inner = ParquetTable::create(crate::parquet_file::table_file(file), schema)
            .map_err(|e| pq_err(&p, e))?;
        let (tx, rx) = std::sync::mpsc::sync_channel::<DataFrame>(1);
        let wp = p.clone();
        let worker = std::thread::Builder::new()
            .name("parquet-writer".into())
            .spawn(move || {
                for df in rx {
                    inner.write(&df).map_err(|e| pq_err(&wp, e))?;
                }
                inner.finish().map_err(|e| pq_err(&wp, e))
            })
            .map_err(|e| RunDirError::io(path, "cannot start the table writer", e))?;
        Ok(TableWriter {
            path: p,
            tx: Some(tx),
            worker: Some(worker),
            live: None,
            rows: 0,
        })
    }

    /// A table read while it is written: the file at `path` is whole after every
    /// [`write`](Self::write) (see `live_file.rs`).
    pub fn create_live(path: &Path, schema: &Schema) -> Result<Self, RunDirError> {
        Ok(TableWriter {
            path: path.display().to_string(),
            tx: None,
            worker: None,
            live: Some(crate::live_file::LiveParquet::create(path, schema)?),
            rows: 0,
        })
    }

    /// The writer thread's own error, once it has stopped.
    fn join(&mut self) -> Result<(), RunDirError> {
        self.tx = None;
        match self.worker.take().map(|w| w.join()) {
            None | Some(Ok(Ok(()))) => Ok(()),
            Some(Ok(Err(e))) => Err(e),
            Some(Err(_)) => Err(RunDirError::Parquet {
                path: self.path.clone(),
                message: "the table writer panicked".into(),
            }),
        }
    }

    pub fn write(&mut self, df: &DataFrame) -> Result<(), RunDirError> {
        if df.height() == 0 {
            return Ok(());
        }
        self.rows += df.height() as u64;
        if let Some(live) = self.live.as_mut() {
            return live.append(df);
        }
        // Columns are shared, so the clone is cheap. A closed channel means the thread stopped
        // on an error: report that one.
        let sent = self.tx.as_ref().map(|tx| tx.send(df.clone()).is_ok());
        if sent != Some(true) {
            self.join()?;
            return Err(RunDirError::Parquet {
                path: self.path.clone(),
                message: "the table writer stopped".into(),
            });
        }
        Ok(())
    }

    pub fn finish(mut self) -> Result<u64, RunDirError> {
        self.join()?;
        Ok(self.rows)
    }
}

impl Drop for TableWriter {
    fn drop(&mut self) {
        // The file must be closed before a failed run directory is removed.
        let _ = self.join();
    }
}

/// Writes a whole table at once.
pub fn write_table(path: &Path, df: &mut DataFrame) -> Result<(), RunDirError> {
    let mut w = TableWriter::create(path, df.schema())?;
    w.write(df)?;
    w.finish().map(|_| ())
}

pub fn read_table(path: &Path) -> Result<DataFrame, RunDirError> {
    read_table_part(path, None, None).map(|(df, _)| df)
}

/// The rows of each row group of the table at `path`, from its footer.
pub fn row_group_rows(path: &Path) -> Result<Vec<usize>, RunDirError> {
    let mut file = File::open(path).map_err(|e| RunDirError::io(path, "cannot open table", e))?;
    let meta = polars_parquet::read::read_metadata(&mut file)
        .map_err(|e| pq_err(&path.display().to_string(), e.into()))?;
    Ok(meta.row_groups.iter().map(|g| g.num_rows()).collect())
}

/// `columns` of `path` (all where `None`), rows `slice` = (offset, length) only where given,
/// and the table's total rows.
fn read_table_part(
    path: &Path,
    columns: Option<&[&str]>,
    slice: Option<(usize, usize)>,
) -> Result<(DataFrame, usize), RunDirError> {
    let file = File::open(path).map_err(|e| RunDirError::io(path, "cannot open table", e))?;
    let len = file
        .metadata()
        .map_err(|e| RunDirError::io(path, "cannot read table", e))?
        .len();
    let shown = path.display().to_string();
    // polars panics on some corrupt files rather than answering (fuzz finds, 2026-12-15: a
    // column chunk past the file's end, now refused by the check; a footer whose thrift has a
    // malformed bool, inside its metadata decoder): any such panic becomes this file's error.
    match std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        let mut reader = ParquetReader::new(file)
            .with_columns(columns.map(|c| c.iter().map(|n| n.to_string()).collect()))
            .with_slice(slice);
        let meta = reader.get_metadata().map_err(|e| pq_err(&shown, e))?;
        check_chunks_inside(path, meta, len)?;
        let rows = meta.num_rows;
        Ok((reader.finish().map_err(|e| pq_err(&shown, e))?, rows))
    })) {
        Ok(r) => r,
        Err(p) => Err(RunDirError::Parquet {
            path: shown,
            message: format!(
                "corrupt Parquet data (the reader failed: {})",
                p.downcast_ref::<String>()
                    .map(String::as_str)
                    .or_else(|| p.downcast_ref::<&str>().copied())
                    .unwrap_or("no message")
            ),
        }),
    }
}

/// Every column chunk the footer names must lie inside the file's `len` bytes: polars slices
/// by the footer's offsets unchecked, and a cut or corrupted file would make it panic.
fn check_chunks_inside(
    path: &Path,
    meta: &polars_parquet::read::FileMetadata,
    len: u64,
) -> Result<(), RunDirError> {
    for (g, rg) in meta.row_groups.iter().enumerate() {
        for c in rg.parquet_columns() {
            let r = c.byte_range();
            if r.start > r.end || r.end > len {
                return Err(RunDirError::Parquet {
                    path: path.display().to_string(),
                    message: format!(
                        "row group {g}, column {:?}: the footer places it at bytes {}..{}, past the file's {len} bytes (cut short or corrupt)",
                        c.descriptor().path_in_schema.join("."),
                        r.start,
                        r.end
                    ),
                });
            }
        }
    }
    Ok(())
}

/// One unit's quantities at one instant, without its name: what writers push (the name
/// column holds a dictionary code).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct UnitValues {
    pub gap_mm: Option<f64>,
    pub current_a: Option<f64>,
    pub voltage_v: Option<f64>,
    pub accel_mps2: Option<f64>,
    pub status: Option<i64>,
    pub force_n: Option<f64>,
}

/// One row of `units.parquet`: one control unit at one instant.
#[derive(Clone, Debug, PartialEq)]
pub struct UnitSample {
    pub t_s: f64,
    pub unit: String,
    pub gap_mm: Option<f64>,
    pub current_a: Option<f64>,
    pub voltage_v: Option<f64>,
    pub accel_mps2: Option<f64>,
    pub status: Option<i64>,
    /// Simulated runs only: the unit's attraction on its rail.
    pub force_n: Option<f64>,
}

impl UnitSample {
    /// The row's quantities without its time and name.
    pub fn values(&self) -> UnitValues {
        UnitValues {
            gap_mm: self.gap_mm,
            current_a: self.current_a,
            voltage_v: self.voltage_v,
            accel_mps2: self.accel_mps2,
            status: self.status,
            force_n: self.force_n,
        }
    }
}

/// One row of `speed.parquet`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SpeedSample {
    pub t_s: f64,
    pub speed_mps: f64,
    pub distance_m: Option<f64>,
}

/// Column buffers of `units.parquet`, filled row by row and drained into row groups; unit
/// names are a dictionary (see [`dict_column`]).
#[derive(Default)]
pub struct UnitColumns {
    names: Vec<String>,
    t_s: Vec<f64>,
    unit: Vec<u32>,
    gap_mm: NullableColumn<f64>,
    current_a: NullableColumn<f64>,
    voltage_v: NullableColumn<f64>,
    accel_mps2: NullableColumn<f64>,
    status: NullableColumn<i64>,
    force_n: NullableColumn<f64>,
}

impl UnitColumns {
    /// `names` are the units the codes passed to [`push`](Self::push) index.
    pub fn new(names: Vec<String>) -> Self {
        UnitColumns {
            names,
            ..Default::default()
        }
    }

    pub fn len(&self) -> usize {
        self.t_s.len()
    }

    pub fn is_empty(&self) -> bool {
        self.t_s.is_empty()
    }

    pub fn push(&mut self, unit: u32, t_s: f64, v: &UnitValues) {
        self.t_s.push(t_s);
        self.unit.push(unit);
        self.gap_mm.push(v.gap_mm);
        self.current_a.push(v.current_a);
        self.voltage_v.push(v.voltage_v);
        self.accel_mps2.push(v.accel_mps2);
        self.status.push(v.status);
        self.force_n.push(v.force_n);
    }

    /// The buffered rows as a frame; the buffers are left empty.
    pub fn take_frame(&mut self) -> PolarsResult<DataFrame> {
        RowGroup::take_frame(self)
    }
}

impl RowGroup for UnitColumns {
    fn rows(&self) -> usize {
        self.t_s.len()
    }

    fn take_frame(&mut self) -> PolarsResult<DataFrame> {
        let n = self.t_s.len();
        let names: Vec<&str> = self.names.iter().map(String::as_str).collect();
        let cols = vec![
            vec_column::<Float64Type>("t_s", take_reserved(&mut self.t_s)),
            dict_column("unit", &names, take_reserved(&mut self.unit))?,
            self.gap_mm.take::<Float64Type>("gap_mm"),
            self.current_a.take::<Float64Type>("current_a"),
            self.voltage_v.take::<Float64Type>("voltage_v"),
            self.accel_mps2.take::<Float64Type>("accel_mps2"),
            self.status.take::<Int64Type>("status"),
            self.force_n.take::<Float64Type>("force_n"),
        ];
        DataFrame::new(n, cols)
    }
}

pub fn units_frame(rows: &[UnitSample]) -> PolarsResult<DataFrame> {
    let mut names: Vec<String> = Vec::new();
    let mut cols = UnitColumns::default();
    for r in rows {
        let code = match names.iter().position(|n| *n == r.unit) {
            Some(i) => i,
            None => {
                names.push(r.unit.clone());
                names.len() - 1
            }
        };
        cols.push(code as u32, r.t_s, &r.values());
    }
    cols.names = names;
    cols.take_frame()
}

pub fn speed_frame(rows: &[SpeedSample]) -> PolarsResult<DataFrame> {
    DataFrame::new(
        rows.len(),
        vec![
            Column::new("t_s".into(), rows.iter().map(|r| r.t_s).collect::<Vec<_>>()),
            Column::new(
                "speed_mps".into(),
                rows.iter().map(|r| r.speed_mps).collect::<Vec<_>>(),
            ),
            Column::new(
                "distance_m".into(),
                rows.iter().map(|r| r.distance_m).collect::<Vec<_>>(),
            ),
        ],
    )
}

/// Column buffers of `speed.parquet`, for a table written as it grows (`guidance watch`).
#[derive(Default)]
pub struct SpeedColumns {
    t_s: Vec<f64>,
    speed_mps: Vec<f64>,
    distance_m: NullableColumn<f64>,
}

impl SpeedColumns {
    pub fn push(&mut self, s: &SpeedSample) {
        self.t_s.push(s.t_s);
        self.speed_mps.push(s.speed_mps);
        self.distance_m.push(s.distance_m);
    }
}

impl RowGroup for SpeedColumns {
    fn rows(&self) -> usize {
        self.t_s.len()
    }

    fn take_frame(&mut self) -> PolarsResult<DataFrame> {
        let n = self.t_s.len();
        DataFrame::new(
            n,
            vec![
                vec_column::<Float64Type>("t_s", take_reserved(&mut self.t_s)),
                vec_column::<Float64Type>("speed_mps", take_reserved(&mut self.speed_mps)),
                self.distance_m.take::<Float64Type>("distance_m"),
            ],
        )
    }
}

/// Writes `speed.parquet` whole (a run's speed is small: one row per speed message).
pub fn write_speed(path: &Path, rows: &[SpeedSample]) -> Result<(), RunDirError> {
    let mut df = speed_frame(rows)
        .map_err(|e| crate::row_group::parquet_error(&path.display().to_string(), e))?;
    write_table(path, &mut df)
}

pub(crate) fn schema_err(path: &Path, e: PolarsError) -> RunDirError {
    RunDirError::Schema {
        path: path.display().to_string(),
        message: e.to_string(),
    }
}

/// A column as f64 (cast from any numeric type), nulls as `None`.
/// A numeric column as f64; a column of another type (text, say) is an error, not a cast.
pub fn f64_col(df: &DataFrame, name: &str) -> PolarsResult<Vec<Option<f64>>> {
    let c = df.column(name)?;
    if !c.dtype().is_primitive_numeric() {
        polars_bail!(SchemaMismatch: "column {name} is {}, expected a number (f64)", c.dtype());
    }
    Ok(c.cast(&DataType::Float64)?.f64()?.iter().collect())
}

fn opt_f64_col(df: &DataFrame, name: &str) -> PolarsResult<Vec<Option<f64>>> {
    if df.column(name).is_err() {
        return Ok(vec![None; df.height()]);
    }
    f64_col(df, name)
}

pub fn read_units(path: &Path) -> Result<Vec<UnitSample>, RunDirError> {
    let df = read_table(path)?;
    let read = || -> PolarsResult<Vec<UnitSample>> {
        let t = f64_col(&df, "t_s")?;
        let unit_col = df.column("unit")?.cast(&DataType::String)?.str()?.clone();
        // Gap and current are the contract's columns (nullable); the rest may be absent.
        let gap = f64_col(&df, "gap_mm")?;
        let cur = f64_col(&df, "current_a")?;
        let volt = opt_f64_col(&df, "voltage_v")?;
        let acc = opt_f64_col(&df, "accel_mps2")?;
        let force = opt_f64_col(&df, "force_n")?;
        let status: Vec<Option<i64>> = match df.column("status") {
            Ok(c) => c.cast(&DataType::Int64)?.i64()?.iter().collect(),
            Err(_) => vec![None; df.height()],
        };
        let mut out = Vec::with_capacity(df.height());
        for (i, u) in unit_col.iter().enumerate() {
            out.push(UnitSample {
                t_s: t[i].unwrap_or(f64::NAN),
                unit: u.unwrap_or("").to_string(),
                gap_mm: gap[i],
                current_a: cur[i],
                voltage_v: volt[i],
                accel_mps2: acc[i],
                status: status[i],
                force_n: force[i],
            });
        }
        Ok(out)
    };
    read().map_err(|e| schema_err(path, e))
}

/// Rows a slice of [`for_each_unit_gap_current`] holds at once.
const UNIT_SLICE_ROWS: usize = 1 << 18;

/// Every row's unit, time, gap and current, in file order, and nothing else of the table: what
/// compare reads of a run. [`read_units`] holds every column of every row at once (a simulated
/// hour is 4.3 M rows, over a gigabyte); this reads four columns a slice of rows at a time.
pub fn for_each_unit_gap_current(
    path: &Path,
    mut each: impl FnMut(&str, f64, Option<f64>, Option<f64>),
) -> Result<(), RunDirError> {
    let mut offset = 0;
    loop {
        let (df, rows) = read_table_part(
            path,
            Some(&["t_s", "unit", "gap_mm", "current_a"]),
            Some((offset, UNIT_SLICE_ROWS)),
        )?;
        let mut read = || -> PolarsResult<()> {
            let t = f64_col(&df, "t_s")?;
            let unit = df.column("unit")?.cast(&DataType::String)?;
            let gap = f64_col(&df, "gap_mm")?;
            let cur = f64_col(&df, "current_a")?;
            for (i, u) in unit.str()?.iter().enumerate() {
                each(u.unwrap_or(""), t[i].unwrap_or(f64::NAN), gap[i], cur[i]);
            }
            Ok(())
        };
        read().map_err(|e| schema_err(path, e))?;
        offset += df.height();
        if df.height() == 0 || offset >= rows {
            return Ok(());
        }
    }
}

pub fn read_speed(path: &Path) -> Result<Vec<SpeedSample>, RunDirError> {
    let df = read_table(path)?;
    let read = || -> PolarsResult<Vec<SpeedSample>> {
        let t = f64_col(&df, "t_s")?;
        let v = f64_col(&df, "speed_mps")?;
        let d = opt_f64_col(&df, "distance_m")?;
        Ok((0..df.height())
            .map(|i| SpeedSample {
                t_s: t[i].unwrap_or(f64::NAN),
                speed_mps: v[i].unwrap_or(f64::NAN),
                distance_m: d[i],
            })
            .collect())
    };
    read().map_err(|e| schema_err(path, e))
}

/// A column as strings, whether stored plain or dictionary-encoded.
pub fn str_values(df: &DataFrame, name: &str) -> PolarsResult<Vec<Option<String>>> {
    let c = df.column(name)?.cast(&DataType::String)?;
    Ok(c.str()?.iter().map(|v| v.map(str::to_string)).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn coded_strings_are_their_names_one_name_a_scalar() {
        let names: Vec<String> = ["can0", "a_bus_name_past_twelve"].map(String::from).into();
        for codes in [
            vec![0u32; 5],
            vec![1; 3],
            vec![0, 1, 1, 0],
            vec![1, 0],
            vec![],
        ] {
            let c = coded_str_column("bus", &names, &codes).unwrap();
            let want: Vec<&str> = codes.iter().map(|&k| names[k as usize].as_str()).collect();
            let got: Vec<&str> = c.str().unwrap().iter().map(Option::unwrap).collect();
            assert_eq!(got, want);
            let one = !codes.is_empty() && codes.iter().all(|&k| k == codes[0]);
            assert_eq!(c.as_scalar_column().is_some(), one, "{codes:?}");
        }
        // A code without a name is an error, constant or not.
        for codes in [vec![2u32; 4], vec![0, 2]] {
            let e = coded_str_column("bus", &names, &codes)
                .unwrap_err()
                .to_string();
            assert!(e.contains("code 2 has no name"), "{e}");
        }
    }

    #[test]
    fn row_views_are_polars_views_at_every_length_and_place() {
        // Rows of 0 to 20 bytes, from the buffer's start to its last byte (where fewer than
        // 16 remain), bytes of every value.
        let values: Vec<u8> = (0..200u32).map(|k| (k * 37 + 11) as u8).collect();
        for start in (0..values.len())
            .step_by(3)
            .chain(values.len() - 16..values.len())
        {
            for len in 0..=20.min(values.len() - start) {
                let want = polars_arrow::array::View::new_from_bytes(
                    &values[start..start + len],
                    0,
                    start as u32,
                );
                let got = view_of(&values, start, start + len);
                assert_eq!(got.as_u128(), want.as_u128(), "{len} bytes at {start}");
            }
        }
    }

    #[test]
    fn every_encoding_round_trips_with_nulls_and_times_pack_small() {
        // 100,000 rows: ns times 200 µs apart with jitter, a status with nulls, floats, flags.
        let n = 100_000usize;
        let t_ns: Vec<i64> = (0..n as i64)
            .map(|k| 1_700_000_000_000_000_000 + k * 200_000 + (k * 7919) % 1000)
            .collect();
        let mut status = NullableColumn::<i64>::default();
        let mut gap = NullableColumn::<f64>::default();
        for k in 0..n {
            status.push((k % 5 != 0).then_some((k / 1000 % 4) as i64));
            gap.push((k % 7 != 0).then_some(10.0 + (k as f64 * 1e-3).sin()));
        }
        let flags: Vec<bool> = (0..n).map(|k| k % 3 == 0).collect();
        let codes: Vec<u32> = (0..n).map(|k| (k % 3) as u32).collect();
        let mut df = DataFrame::new(
            n,
            vec![
                vec_column::<Int64Type>("t_ns", t_ns.clone()),
                status.take::<Int64Type>("status"),
                gap.take::<Float64Type>("gap_mm"),
                Column::new("flag".into(), flags),
                dict_column("unit", &["a", "b", "c"], codes).unwrap(),
            ],
        )
        .unwrap();
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("t.parquet");
        write_table(&p, &mut df).unwrap();
        let back = read_table(&p).unwrap();
        assert!(back.equals_missing(&df), "{back:?}");
        // Delta-packed times: a few bytes a row at most (plain would be 8, before compression).
        let mut times = df.select(["t_ns"]).unwrap();
        let q = dir.path().join("times.parquet");
        write_table(&q, &mut times).unwrap();
        let bytes = std::fs::metadata(&q).unwrap().len();
        assert!(bytes < (n as u64) * 3 / 2, "{bytes} bytes for {n} times");
    }

    #[test]
    fn nullable_columns_keep_values_nulls_and_capacity() {
        let mut c = NullableColumn::<f64>::default();
        for v in [Some(1.5), None, Some(-2.0)] {
            c.push(v);
        }
        let col = c.take::<Float64Type>("x");
        let got: Vec<Option<f64>> = col.f64().unwrap().iter().collect();
        assert_eq!(got, [Some(1.5), None, Some(-2.0)]);
        assert!(
            c.is_empty() && c.values.capacity() >= 3,
            "emptied, capacity kept"
        );
        // no nulls: no validity bitmap at all
        c.push(Some(4.0));
        assert_eq!(c.take::<Float64Type>("x").null_count(), 0);

        let mut codes = NullableColumn::<u32>::default();
        for v in [Some(1), None, Some(0)] {
            codes.push(v);
        }
        let labels = codes.take_dict("label", &["off", "on"]).unwrap();
        let got: Vec<Option<String>> = labels
            .cast(&DataType::String)
            .unwrap()
            .str()
            .unwrap()
            .iter()
            .map(|v| v.map(String::from))
            .collect();
        assert_eq!(got, [Some("on".into()), None, Some("off".into())]);
        // all null against an empty dictionary is fine; a real code outside it is an error
        codes.push(None);
        assert_eq!(codes.take_dict("label", &[]).unwrap().null_count(), 1);
        codes.push(Some(2));
        assert!(codes.take_dict("label", &["a", "b"]).is_err());
    }

    #[test]
    fn dict_columns_are_strings_by_index_and_survive_parquet() {
        let c = dict_column("unit", &["t1-lf", "t1-lb"], vec![1, 0, 1]).unwrap();
        let mut df = DataFrame::new(3, vec![c]).unwrap();
        assert_eq!(
            str_values(&df, "unit").unwrap(),
            ["t1-lb", "t1-lf", "t1-lb"].map(|s| Some(s.to_string()))
        );
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("d.parquet");
        write_table(&p, &mut df).unwrap();
        let back = read_table(&p).unwrap();
        assert_eq!(
            str_values(&back, "unit").unwrap(),
            ["t1-lb", "t1-lf", "t1-lb"].map(|s| Some(s.to_string()))
        );
    }

    #[test]
    fn units_and_speed_round_trip_through_parquet() {
        let dir = tempfile::tempdir().unwrap();
        let rows = vec![
            UnitSample {
                t_s: 0.5,
                unit: "t1-lf".into(),
                gap_mm: Some(10.01),
                current_a: Some(25.0),
                voltage_v: None,
                accel_mps2: Some(0.1),
                status: Some(2),
                force_n: None,
            },
            UnitSample {
                t_s: 0.6,
                unit: "j3-rb".into(),
                gap_mm: None,
                current_a: Some(-1.0),
                voltage_v: Some(12.0),
                accel_mps2: None,
                status: None,
                force_n: Some(3.5),
            },
        ];
        let p = dir.path().join("units.parquet");
        write_table(&p, &mut units_frame(&rows).unwrap()).unwrap();
        assert_eq!(read_units(&p).unwrap(), rows);
        let speed = vec![SpeedSample {
            t_s: 0.0,
            speed_mps: 6.9,
            distance_m: Some(1.0),
        }];
        let p = dir.path().join("speed.parquet");
        write_table(&p, &mut speed_frame(&speed).unwrap()).unwrap();
        assert_eq!(read_speed(&p).unwrap(), speed);
    }

    /// The lean reader gives every row's unit, time, gap and current in file order, as
    /// `read_units` does, across its slice boundaries (a table of 2.3 slices, in several row
    /// groups, with nulls and an empty unit name).
    #[test]
    fn unit_rows_read_a_slice_at_a_time_are_every_row_in_order() {
        let dir = tempfile::tempdir().unwrap();
        let n = UNIT_SLICE_ROWS * 2 + UNIT_SLICE_ROWS / 3;
        let names = ["t1-lf", "t1-lb", "j3-rb", ""];
        let rows: Vec<UnitSample> = (0..n)
            .map(|k| UnitSample {
                t_s: k as f64 * 0.02,
                unit: names[k % 7 % 4].into(),
                gap_mm: (k % 11 != 0).then_some(10.0 + (k % 97) as f64 * 1e-3),
                current_a: (k % 13 != 0).then_some(-(k as f64)),
                voltage_v: Some(1.0),
                accel_mps2: None,
                status: None,
                force_n: None,
            })
            .collect();
        let p = dir.path().join("units.parquet");
        let mut w = TableWriter::create(&p, units_frame(&rows[..1]).unwrap().schema()).unwrap();
        for part in rows.chunks(100_000) {
            w.write(&units_frame(part).unwrap()).unwrap();
        }
        w.finish().unwrap();
        let mut got = Vec::new();
        for_each_unit_gap_current(&p, |u, t, g, c| got.push((u.to_string(), t, g, c))).unwrap();
        let want: Vec<_> = read_units(&p)
            .unwrap()
            .into_iter()
            .map(|r| (r.unit, r.t_s, r.gap_mm, r.current_a))
            .collect();
        assert_eq!(got.len(), n);
        assert_eq!(got, want);
        assert_eq!(got[n - 1].1, (n - 1) as f64 * 0.02);
    }
}

/// A nullable column being filled row by row: a value and a validity bit a row, so it becomes a
/// polars column without a pass over `Option`s. The bits start with the first null: a column
/// with none (most are) keeps no bitmap at all.
#[derive(Debug, Default)]
pub struct NullableColumn<T> {
    values: Vec<T>,
    /// Empty while every value so far is valid; from the first null on, a bit a value.
    valid: polars_arrow::bitmap::MutableBitmap,
}

impl<T: Copy + Default> NullableColumn<T> {
    #[inline]
    pub fn push(&mut self, v: Option<T>) {
        match v {
            Some(x) => {
                if !self.valid.is_empty() {
                    self.valid.push(true);
                }
                self.values.push(x);
            }
            None => {
                if self.valid.is_empty() {
                    self.valid.extend_constant(self.values.len(), true);
                }
                self.valid.push(false);
                self.values.push(T::default());
            }
        }
    }

    /// Values, every one valid. Always inlined: the iterator is a decoder's loop over a
    /// signal's rows, whose closure is otherwise left a call per value (benches/README.md).
    #[inline(always)]
    pub fn extend_valid(&mut self, values: impl ExactSizeIterator<Item = T>) {
        if !self.valid.is_empty() {
            self.valid.extend_constant(values.len(), true);
        }
        self.values.extend(values);
    }

    /// Values, every one valid, appended by `fill`.
    #[inline]
    pub fn extend_valid_with(&mut self, fill: impl FnOnce(&mut Vec<T>)) {
        let before = self.values.len();
        fill(&mut self.values);
        if !self.valid.is_empty() {
            self.valid
                .extend_constant(self.values.len().saturating_sub(before), true);
        }
    }

    pub fn len(&self) -> usize {
        self.values.len()
    }

    pub fn is_empty(&self) -> bool {
        self.values.is_empty()
    }

    /// The column so far, named `name`; the builder is left empty.
    pub fn take<P: PolarsNumericType<Native = T>>(&mut self, name: &str) -> Column {
        self.take_chunked::<P>(name).into_series().into()
    }

    fn take_chunked<P: PolarsNumericType<Native = T>>(&mut self, name: &str) -> ChunkedArray<P> {
        let (values, valid) = self.take_parts();
        ChunkedArray::<P>::from_vec_validity(name.into(), values, valid)
    }

    /// The contents and their validity (`None`: no nulls), leaving buffers of the same
    /// capacity (the next batch fills without growing).
    fn take_parts(&mut self) -> (Vec<T>, Option<polars_arrow::bitmap::Bitmap>) {
        let cap = self.values.capacity();
        let valid = if self.valid.is_empty() {
            None
        } else {
            let bits = std::mem::replace(
                &mut self.valid,
                polars_arrow::bitmap::MutableBitmap::with_capacity(cap),
            );
            bits.into()
        };
        (
            std::mem::replace(&mut self.values, Vec::with_capacity(cap)),
            valid,
        )
    }
}

impl NullableColumn<u32> {
    /// As [`dict_column`], for codes with nulls.
    pub fn take_dict(&mut self, name: &str, dict: &[&str]) -> PolarsResult<Column> {
        let (values, valid) = self.take_parts();
        enum_from_codes(name, dict, values, valid)
    }
}

/// A string column whose values come from a small dictionary (message, signal, unit and bus
/// names): built as an Enum by index, so neither the build nor the Parquet dictionary
/// encoding hashes every row. Parquet stores it as dictionary-encoded strings.
pub fn dict_column(name: &str, dict: &[&str], idx: Vec<u32>) -> PolarsResult<Column> {
    enum_from_codes(name, dict, idx, None)
}

/// The buffer's contents, leaving an empty buffer of the same capacity: the next batch fills
/// without growing.
pub fn take_reserved<T>(v: &mut Vec<T>) -> Vec<T> {
    let cap = v.capacity();
    std::mem::replace(v, Vec::with_capacity(cap))
}

/// A numeric column that takes over `values` (`Column::new` from a `Vec` copies it).
pub fn vec_column<P: PolarsNumericType>(name: &str, values: Vec<P::Native>) -> Column {
    ChunkedArray::<P>::from_vec(name.into(), values)
        .into_series()
        .into()
}

/// A string column of `codes` into `names` (a table's bus names), built as views: a
/// `Vec<&str>` made polars copy a name into its own buffer for every row.
pub fn coded_str_column(name: &str, names: &[String], codes: &[u32]) -> PolarsResult<Column> {
    use polars_arrow::array::{Utf8ViewArray, View};
    let mut long = Vec::new();
    let views_of: Vec<View> = names
        .iter()
        .map(|n| {
            let v = View::new_from_bytes(n.as_bytes(), 0, long.len() as u32);
            if !v.is_inline() {
                long.extend_from_slice(n.as_bytes());
            }
            v
        })
        .collect();
    // Every code checked first (one pass that vectorises), so the rows' views are copied
    // without a check each.
    let (low, top) = codes
        .iter()
        .fold((u32::MAX, 0), |(l, h), &c| (l.min(c), h.max(c)));
    if !codes.is_empty() && top as usize >= views_of.len() {
        let c = codes.iter().find(|&&c| c as usize >= views_of.len());
        polars_bail!(ComputeError: "column {name}: code {} has no name", c.unwrap_or(&top));
    }
    if low == top && !codes.is_empty() {
        // One name in every row (a message's table, a log of one bus): a scalar column,
        // which `ParquetTable::write` encodes as a one-value dictionary, no view a row.
        let value = AnyValue::StringOwned(names[top as usize].as_str().into());
        return Ok(Column::new_scalar(
            name.into(),
            Scalar::new(DataType::String, value),
            codes.len(),
        ));
    }
    let last = views_of.len().saturating_sub(1);
    let mut bytes = 0usize;
    let mut views: Vec<View> = Vec::with_capacity(codes.len());
    for (slot, &c) in views.spare_capacity_mut().iter_mut().zip(codes) {
        let v = views_of[(c as usize).min(last)];
        bytes += v.length as usize;
        slot.write(v);
    }
    // SAFETY: the loop wrote a view for every code, `codes.len()` of them.
    unsafe { views.set_len(codes.len()) };
    let buffer_len = long.len();
    let buffers = if long.is_empty() {
        Vec::new()
    } else {
        vec![long.into()]
    };
    // SAFETY: the names are `String`s (UTF-8) and every long view points into the one buffer
    // at the offset where its name was copied.
    let array = unsafe {
        Utf8ViewArray::new_unchecked(
            polars_arrow::datatypes::ArrowDataType::Utf8View,
            views.into(),
            buffers.into(),
            None,
            Some(bytes),
            buffer_len,
        )
    };
    Ok(StringChunked::with_chunk(name.into(), array)
        .into_series()
        .into())
}

/// A binary column of `values` cut at `ends` (each row's end offset), taking over the
/// bytes as the views' buffer instead of copying each row.
pub fn binary_column(name: &str, values: Vec<u8>, ends: &[usize]) -> PolarsResult<Column> {
    use polars_arrow::array::{BinaryViewArray, View};
    polars_ensure!(
        ends.last().is_none_or(|&e| e == values.len()) && values.len() <= u32::MAX as usize,
        ComputeError: "column {name}: row ends do not match its {} bytes", values.len()
    );
    polars_ensure!(
        ends.windows(2).all(|w| w[0] <= w[1]),
        ComputeError: "column {name}: row ends go backwards"
    );
    let mut start = 0usize;
    let mut views: Vec<View> = Vec::with_capacity(ends.len());
    for (slot, &end) in views.spare_capacity_mut().iter_mut().zip(ends) {
        slot.write(view_of(&values, start, end));
        start = end;
    }
    // SAFETY: the loop wrote a view for every row, `ends.len()` of them.
    unsafe { views.set_len(ends.len()) };
    let len = values.len();
    let buffers = vec![values.into()].into();
    // SAFETY: every view is of `values[start..end]` at offset `start` of buffer 0.
    let array = unsafe {
        BinaryViewArray::new_unchecked(
            polars_arrow::datatypes::ArrowDataType::BinaryView,
            views.into(),
            buffers,
            None,
            Some(len),
            len,
        )
    };
    Ok(BinaryChunked::with_chunk(name.into(), array)
        .into_series()
        .into())
}

/// The view of `values[start..end]` (a row of buffer 0): as `View::new_from_bytes` makes
/// it, a short row's bytes loaded 16 at once and masked where the buffer holds 16 from its
/// start, not copied byte by byte.
#[inline]
fn view_of(values: &[u8], start: usize, end: usize) -> polars_arrow::array::View {
    use polars_arrow::array::View;
    let len = end - start;
    if len <= View::MAX_INLINE_SIZE as usize && cfg!(target_endian = "little") {
        if let Some(word) = values.get(start..start + 16) {
            let word = u128::from_le_bytes(word.try_into().expect("16 bytes"));
            // the row's bytes after the 4-byte length, the rest zero
            let bytes = word & u128::MAX.checked_shr(128 - 8 * len as u32).unwrap_or(0);
            return View::from(bytes << 32 | len as u128);
        }
    }
    View::new_from_bytes(&values[start..end], 0, start as u32)
}

fn enum_from_codes(
    name: &str,
    dict: &[&str],
    codes: Vec<u32>,
    valid: Option<polars_arrow::bitmap::Bitmap>,
) -> PolarsResult<Column> {
    let in_dict = |c: u32| (c as usize) < dict.len();
    let all_in = match &valid {
        None => codes.iter().all(|&c| in_dict(c)),
        Some(v) => codes.iter().zip(v.iter()).all(|(&c, ok)| !ok || in_dict(c)),
    };
    polars_ensure!(all_in, ComputeError: "column {name}: code out of the dictionary");
    let dtype = DataType::from_frozen_categories(FrozenCategories::new(dict.iter().copied())?);
    // Narrowed by a plain loop: polars' cast goes element by element through the validity.
    let physical = match dtype.to_physical() {
        DataType::UInt8 => {
            let v = codes.iter().map(|&c| c as u8).collect();
            UInt8Chunked::from_vec_validity(name.into(), v, valid).into_series()
        }
        DataType::UInt16 => {
            let v = codes.iter().map(|&c| c as u16).collect();
            UInt16Chunked::from_vec_validity(name.into(), v, valid).into_series()
        }
        other => UInt32Chunked::from_vec_validity(name.into(), codes, valid)
            .into_series()
            .cast(&other)?,
    };
    // SAFETY: every code indexes the dictionary (checked above) and has the Enum's physical type.
    Ok(unsafe { physical.from_physical_unchecked(&dtype) }?.into())
}

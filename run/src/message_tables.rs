//! `signals/<MESSAGE>.parquet`: one table per DBC message, a column per signal.
//!
//! The layout of a CAN data lake (asammdf's channel groups, CANedge's lake): `t_s` first, then
//! each signal as f64 (scaled, named as in the DBC) in DBC order, a `<signal>_label` enum column
//! where the signal has a value table, multiplexed signals null off their page, and `bus` and
//! `line` to join back to `frames.parquet`. A table is created when its message first decodes,
//! so messages the log never carries leave no file. One writer thread serves every table.

use crate::dir::RunDirError;
use crate::parquet_file::ParquetTable;
use crate::table::{coded_str_column, take_reserved, vec_column, NullableColumn};
use polars::prelude::*;
use std::path::{Path, PathBuf};
use std::sync::mpsc::SyncSender;

/// The folder inside a run directory.
pub const SIGNALS_DIR: &str = "signals";

/// Rows a table buffers before it becomes a row group.
const TABLE_ROWS: usize = 65_536;
/// Rows all tables together may buffer: past this every table is flushed, which bounds memory
/// on a DBC of many messages.
const ALL_ROWS: usize = 4 * TABLE_ROWS;

/// What a message's table holds, from the DBC.
#[derive(Clone, Debug)]
pub struct MessageColumns {
    pub name: String,
    pub signals: Vec<String>,
    /// Per signal, its value table sorted by raw value (empty where it has none).
    pub labels: Vec<Vec<(i64, String)>>,
}

/// The file of a message's table: its DBC name, with anything but `[A-Za-z0-9_-]` as `_`.
pub fn table_file(message: &str) -> String {
    let safe: String = message
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '_' || c == '-' {
                c
            } else {
                '_'
            }
        })
        .collect();
    format!("{safe}.parquet")
}

/// The path of a message's table in a run directory.
pub fn table_path(run: &Path, message: &str) -> PathBuf {
    run.join(SIGNALS_DIR).join(table_file(message))
}

/// Dictionary codes of one signal's value-table labels by raw value. Status enums span a few
/// small raw values, so most signals index a dense table instead of searching on every frame.
enum LabelCodes {
    Dense(Vec<Option<u32>>),
    Sparse(Vec<(i64, u32)>),
}

impl LabelCodes {
    const DENSE_SPAN: i64 = 1024;

    fn new(by_raw: Vec<(i64, u32)>) -> Self {
        match by_raw.iter().map(|l| l.0).max() {
            Some(max)
                if (0..Self::DENSE_SPAN).contains(&max) && by_raw.iter().all(|l| l.0 >= 0) =>
            {
                let mut dense = vec![None; max as usize + 1];
                for (raw, code) in by_raw {
                    dense[raw as usize] = Some(code);
                }
                LabelCodes::Dense(dense)
            }
            _ => LabelCodes::Sparse(by_raw),
        }
    }

    fn code(&self, raw: i64) -> Option<u32> {
        match self {
            LabelCodes::Dense(d) => usize::try_from(raw)
                .ok()
                .and_then(|i| d.get(i))
                .copied()
                .flatten(),
            LabelCodes::Sparse(s) => s.binary_search_by_key(&raw, |l| l.0).ok().map(|i| s[i].1),
        }
    }
}

struct Table {
    columns: MessageColumns,
    /// Names of the label columns, built once.
    label_names: Vec<Option<String>>,
    t_s: Vec<f64>,
    bus: Vec<u32>,
    line: Vec<u64>,
    values: Vec<NullableColumn<f64>>,
    label_codes: Vec<NullableColumn<u32>>,
    /// Per signal, the label code of each raw value, and the distinct labels (a value table
    /// may give two raw values one label: `"unused"`).
    label_of_raw: Vec<LabelCodes>,
    label_dicts: Vec<Vec<String>>,
}

impl Table {
    fn new(columns: MessageColumns) -> Self {
        let n = columns.signals.len();
        let label_names = columns
            .signals
            .iter()
            .zip(&columns.labels)
            .map(|(s, l)| (!l.is_empty()).then(|| format!("{s}_label")))
            .collect();
        let dicts = label_dicts(&columns);
        Table {
            label_names,
            t_s: Vec::new(),
            bus: Vec::new(),
            line: Vec::new(),
            values: (0..n).map(|_| NullableColumn::default()).collect(),
            label_codes: (0..n).map(|_| NullableColumn::default()).collect(),
            label_of_raw: dicts.iter().map(|d| LabelCodes::new(d.0.clone())).collect(),
            label_dicts: dicts.into_iter().map(|d| d.1).collect(),
            columns,
        }
    }

    /// Signal `i`'s value (and label) in the row being pushed.
    #[inline]
    fn push_cell(&mut self, i: usize, cell: Option<(f64, Option<i64>)>) {
        self.values[i].push(cell.map(|c| c.0));
        if self.label_names[i].is_some() {
            let code = cell
                .and_then(|c| c.1)
                .and_then(|raw| self.label_of_raw[i].code(raw));
            self.label_codes[i].push(code);
        }
    }

    fn frame(&mut self, bus_names: &[String]) -> PolarsResult<DataFrame> {
        let n = self.t_s.len();
        let mut cols = vec![vec_column::<Float64Type>(
            "t_s",
            take_reserved(&mut self.t_s),
        )];
        for (i, name) in self.columns.signals.iter().enumerate() {
            cols.push(self.values[i].take::<Float64Type>(name));
            if let Some(label) = &self.label_names[i] {
                let dict: Vec<&str> = self.label_dicts[i].iter().map(String::as_str).collect();
                cols.push(self.label_codes[i].take_dict(label, &dict)?);
            }
        }
        cols.push(coded_str_column("bus", bus_names, &self.bus)?);
        self.bus.clear();
        cols.push(vec_column::<UInt64Type>(
            "line",
            take_reserved(&mut self.line),
        ));
        DataFrame::new(n, cols)
    }
}

/// Per signal: (raw value, label code) and the distinct labels the codes index.
fn label_dicts(c: &MessageColumns) -> Vec<(Vec<(i64, u32)>, Vec<String>)> {
    c.labels
        .iter()
        .map(|table| {
            let mut names: Vec<String> = Vec::new();
            let codes = table
                .iter()
                .map(|(raw, label)| {
                    let code = match names.iter().position(|n| n == label) {
                        Some(k) => k,
                        None => {
                            names.push(label.clone());
                            names.len() - 1
                        }
                    };
                    (*raw, code as u32)
                })
                .collect();
            (codes, names)
        })
        .collect()
}

/// Rows of one message's table being appended column by column ([`MessageTables::append`]).
pub struct MessageRows<'t> {
    t: &'t mut Table,
}

impl MessageRows<'_> {
    /// A row's time, bus code and log line.
    #[inline]
    pub fn key(&mut self, t_s: f64, bus: u32, line: u64) {
        self.t.t_s.push(t_s);
        self.t.bus.push(bus);
        self.t.line.push(line);
    }

    /// The next rows' times, bus codes and log lines, a column at a time: the batch's
    /// columns at each index of `rows` (one reservation a column, not a check a value).
    #[inline]
    pub fn keys(
        &mut self,
        rows: impl Iterator<Item = usize> + Clone,
        t_s: &[f64],
        bus: &[u32],
        line: &[u64],
    ) {
        self.t.t_s.extend(rows.clone().map(|i| t_s[i]));
        self.t.bus.extend(rows.clone().map(|i| bus[i]));
        self.t.line.extend(rows.map(|i| line[i]));
    }

    /// Signal `signal`'s cell of the next row: its value and raw integer, or null.
    #[inline]
    pub fn cell(&mut self, signal: usize, cell: Option<(f64, Option<i64>)>) {
        self.t.push_cell(signal, cell);
    }

    /// Whether signal `signal` has a label column (its value table's names), whose cells
    /// need the raw integer as well: [`cells`](Self::cells), not [`values`](Self::values).
    #[inline]
    pub fn labelled(&self, signal: usize) -> bool {
        self.t.label_names[signal].is_some()
    }

    /// Signal `signal`'s values of the next rows, every one carried, appended by `fill` to
    /// the column's values (a signal without labels that every row carries: in a message
    /// without multiplexing, or on every page a paged message's rows are on): a decoder's
    /// loop of its own over the rows. A `fill` that appends another number of
    /// values than the key columns have rows leaves the table uneven, an error.
    #[inline]
    pub fn values(&mut self, signal: usize, fill: impl FnOnce(&mut Vec<f64>)) {
        debug_assert!(!self.labelled(signal));
        self.t.values[signal].extend_valid_with(fill);
    }

    /// Signal `signal`'s cells of the next rows, a value or null each (a signal without
    /// labels): one loop over the rows, not a call a cell.
    #[inline(always)]
    pub fn nullable_values(&mut self, signal: usize, cells: impl Iterator<Item = Option<f64>>) {
        debug_assert!(!self.labelled(signal));
        let column = &mut self.t.values[signal];
        for c in cells {
            column.push(c);
        }
    }

    /// Signal `signal`'s cells of the next rows, every one carried (a message without
    /// multiplexing). Always inlined, with [`NullableColumn::extend_valid`]: the decoder's
    /// loop is then one loop.
    #[inline(always)]
    pub fn cells(
        &mut self,
        signal: usize,
        cells: impl ExactSizeIterator<Item = (f64, Option<i64>)>,
    ) {
        if self.t.label_names[signal].is_none() {
            self.t.values[signal].extend_valid(cells.map(|c| c.0));
        } else {
            for c in cells {
                self.t.push_cell(signal, Some(c));
            }
        }
    }
}

/// The writer of every message table of one run.
pub struct MessageTables {
    dir: PathBuf,
    tables: Vec<Table>,
    buffered: usize,
    /// The writer threads, message `m`'s table on writer `m % writers.len()`: two, so the
    /// last row groups of every table (up to [`ALL_ROWS`] rows at the run's end, after the
    /// decoding is done) are encoded on both cores.
    writers: Vec<SignalWriter>,
    /// Live tables (`guidance watch`): written on the caller's thread, each whole after every
    /// flush; created as their messages first flush.
    live: Option<Vec<Option<crate::live_file::LiveParquet>>>,
}

impl MessageTables {
    /// Creates `run/signals/`; the tables appear as their messages decode.
    pub fn create(run: &Path, messages: Vec<MessageColumns>) -> Result<Self, RunDirError> {
        let dir = run.join(SIGNALS_DIR);
        std::fs::create_dir_all(&dir)
            .map_err(|e| RunDirError::io(&dir, "cannot create the signals folder", e))?;
        let paths: Vec<PathBuf> = messages
            .iter()
            .map(|m| dir.join(table_file(&m.name)))
            .collect();
        let writers = (0..WRITERS.min(paths.len()))
            .map(|k| SignalWriter::start(&dir, k, paths.clone()))
            .collect::<Result<_, _>>()?;
        Ok(MessageTables {
            dir,
            tables: messages.into_iter().map(Table::new).collect(),
            buffered: 0,
            writers,
            live: None,
        })
    }

    /// As [`create`](Self::create), live tables: each file reads back whole with every row
    /// flushed so far (see [`flush`](Self::flush)).
    pub fn create_live(run: &Path, messages: Vec<MessageColumns>) -> Result<Self, RunDirError> {
        let dir = run.join(SIGNALS_DIR);
        std::fs::create_dir_all(&dir)
            .map_err(|e| RunDirError::io(&dir, "cannot create the signals folder", e))?;
        Ok(MessageTables {
            dir,
            live: Some(messages.iter().map(|_| None).collect()),
            tables: messages.into_iter().map(Table::new).collect(),
            buffered: 0,
            writers: Vec::new(),
        })
    }

    /// Every buffered row into its table's file (for live tables: published).
    pub fn flush(&mut self, bus_names: &[String]) -> Result<(), RunDirError> {
        self.flush_all(bus_names)
    }

    /// How many more rows message `message`'s table takes before it is a row group (at
    /// least one): an [`append`](Self::append) of at most that many keeps every row group
    /// within the table's size.
    pub fn room(&self, message: usize) -> usize {
        TABLE_ROWS
            .saturating_sub(self.tables[message].t_s.len())
            .max(1)
    }

    /// Rows of message `message` appended column by column (a decoder that takes a batch's
    /// frames a message at a time): `fill` gives every row its key and every signal a cell
    /// per row, in the same row order. A table left with columns of unequal length is an
    /// error, not a file.
    pub fn append(
        &mut self,
        message: usize,
        bus_names: &[String],
        fill: impl FnOnce(&mut MessageRows),
    ) -> Result<(), RunDirError> {
        let t = &mut self.tables[message];
        let before = t.t_s.len();
        fill(&mut MessageRows { t: &mut *t });
        let rows = t.t_s.len();
        let even = t.bus.len() == rows
            && t.line.len() == rows
            && t.values.iter().all(|v| v.len() == rows)
            && t.label_names
                .iter()
                .zip(&t.label_codes)
                .all(|(name, codes)| name.is_none() || codes.len() == rows);
        if !even {
            return Err(RunDirError::Parquet {
                path: self
                    .dir
                    .join(table_file(&t.columns.name))
                    .display()
                    .to_string(),
                message: "a decoder filled the columns of a row unevenly".into(),
            });
        }
        self.buffered += rows - before;
        if rows >= TABLE_ROWS {
            self.flush_one(message, bus_names)?;
        } else if self.buffered >= ALL_ROWS {
            self.flush_all(bus_names)?;
        }
        Ok(())
    }

    fn flush_one(&mut self, m: usize, bus_names: &[String]) -> Result<(), RunDirError> {
        let t = &mut self.tables[m];
        let rows = t.t_s.len();
        if rows == 0 {
            return Ok(());
        }
        let path = self.dir.join(table_file(&t.columns.name));
        let df = t.frame(bus_names).map_err(|e| RunDirError::Parquet {
            path: path.display().to_string(),
            message: e.to_string(),
        })?;
        self.buffered -= rows;
        if let Some(live) = self.live.as_mut() {
            if live[m].is_none() {
                live[m] = Some(crate::live_file::LiveParquet::create(&path, df.schema())?);
            }
            return live[m].as_mut().expect("created").append(&df);
        }
        let n = self.writers.len();
        let sent = (n > 0)
            .then(|| self.writers[m % n].tx.as_ref())
            .flatten()
            .map(|tx| tx.send((m, df)).is_ok());
        if sent != Some(true) {
            self.join()?;
            return Err(RunDirError::Parquet {
                path: path.display().to_string(),
                message: "the table writer stopped".into(),
            });
        }
        Ok(())
    }

    fn flush_all(&mut self, bus_names: &[String]) -> Result<(), RunDirError> {
        for m in 0..self.tables.len() {
            self.flush_one(m, bus_names)?;
        }
        Ok(())
    }

    /// Every writer closed and joined; the first error among them.
    fn join(&mut self) -> Result<(), RunDirError> {
        let dir = &self.dir;
        self.writers
            .iter_mut()
            .map(|w| w.join(dir))
            .fold(Ok(()), Result::and)
    }

    pub fn finish(mut self, bus_names: &[String]) -> Result<(), RunDirError> {
        self.flush_all(bus_names)?;
        self.join()
    }
}

/// Writer threads of a run's signal tables.
const WRITERS: usize = 2;

/// A thread that writes the row groups sent to it, each into its message's table (`paths`
/// indexed by message), every file it opened closed when its channel closes.
struct SignalWriter {
    tx: Option<SyncSender<(usize, DataFrame)>>,
    worker: Option<std::thread::JoinHandle<Result<(), RunDirError>>>,
}

impl SignalWriter {
    fn start(dir: &Path, k: usize, paths: Vec<PathBuf>) -> Result<Self, RunDirError> {
        let (tx, rx) = std::sync::mpsc::sync_channel::<(usize, DataFrame)>(1);
        let worker = std::thread::Builder::new()
            .name(format!("signal-tables-{k}"))
            .spawn(move || {
                let mut open: Vec<Option<ParquetTable>> = paths.iter().map(|_| None).collect();
                let fail = |p: &Path, e: PolarsError| RunDirError::Parquet {
                    path: p.display().to_string(),
                    message: e.to_string(),
                };
                for (m, df) in rx {
                    let p = &paths[m];
                    if open[m].is_none() {
                        let file = std::fs::File::create(p)
                            .map_err(|e| RunDirError::io(p, "cannot create table", e))?;
                        open[m] = Some(
                            ParquetTable::create(
                                crate::parquet_file::table_file(file),
                                df.schema(),
                            )
                            .map_err(|e| fail(p, e))?,
                        );
                    }
                    open[m]
                        .as_mut()
                        .expect("opened")
                        .write(&df)
                        .map_err(|e| fail(p, e))?;
                }
                for (m, t) in open.into_iter().enumerate() {
                    if let Some(t) = t {
                        t.finish().map_err(|e| fail(&paths[m], e))?;
                    }
                }
                Ok(())
            })
            .map_err(|e| RunDirError::io(dir, "cannot start the table writer", e))?;
        Ok(SignalWriter {
            tx: Some(tx),
            worker: Some(worker),
        })
    }

    fn join(&mut self, dir: &Path) -> Result<(), RunDirError> {
        self.tx = None;
        match self.worker.take().map(|w| w.join()) {
            Some(Ok(r)) => r,
            Some(Err(_)) => Err(RunDirError::Parquet {
                path: dir.display().to_string(),
                message: "the table writer panicked".into(),
            }),
            None => Ok(()),
        }
    }
}

impl Drop for MessageTables {
    fn drop(&mut self) {
        // The files must be closed before a failed run directory is removed.
        let _ = self.join();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn label_codes_by_raw_value_dense_and_sparse() {
        // a status enum: small raws, a gap in the table
        let dense = LabelCodes::new(vec![(0, 7), (1, 8), (15, 9)]);
        assert!(matches!(dense, LabelCodes::Dense(_)));
        let got: Vec<_> = [-1, 0, 1, 2, 15, 16, i64::MAX]
            .iter()
            .map(|&r| dense.code(r))
            .collect();
        assert_eq!(got, [None, Some(7), Some(8), None, Some(9), None, None]);
        // negative and wide raws (signed signals, sentinel values) are searched
        let sparse = LabelCodes::new(vec![(-128, 1), (0, 2), (1 << 40, 3)]);
        assert!(matches!(sparse, LabelCodes::Sparse(_)));
        let got: Vec<_> = [-128, -1, 0, 1 << 40, 5]
            .iter()
            .map(|&r| sparse.code(r))
            .collect();
        assert_eq!(got, [Some(1), None, Some(2), Some(3), None]);
        assert_eq!(LabelCodes::new(vec![]).code(0), None);
    }
}

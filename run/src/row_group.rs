//! A table written row by row: its column buffers drained a row group at a time into a
//! [`TableWriter`]. Each table's columns are a type of this crate; only they name columns.

use crate::dir::RunDirError;
use crate::table::TableWriter;
use polars::prelude::*;
use std::path::Path;

/// The column buffers of one table.
pub trait RowGroup {
    /// Rows buffered since the last drain.
    fn rows(&self) -> usize;
    /// The buffered rows as a frame; the buffers are left empty. With no rows this is the
    /// table's schema.
    fn take_frame(&mut self) -> PolarsResult<DataFrame>;
}

/// A table being written: its buffers and the writer thread that encodes them.
pub struct Table<C: RowGroup> {
    columns: C,
    writer: TableWriter,
    path: String,
}

impl<C: RowGroup> Table<C> {
    /// Creates the file, its schema taken from the empty buffers.
    pub fn create(path: &Path, columns: C) -> Result<Self, RunDirError> {
        Self::with_writer(path, columns, TableWriter::create)
    }

    /// As [`create`](Self::create), a live table: after every [`flush`](Self::flush) the file
    /// holds every row flushed so far and reads back whole (`guidance watch`).
    pub fn create_live(path: &Path, columns: C) -> Result<Self, RunDirError> {
        Self::with_writer(path, columns, TableWriter::create_live)
    }

    /// The schema taken from the empty buffers, the file made by `open`.
    fn with_writer(
        path: &Path,
        mut columns: C,
        open: impl FnOnce(&Path, &Schema) -> Result<TableWriter, RunDirError>,
    ) -> Result<Self, RunDirError> {
        let shown = path.display().to_string();
        let schema = columns
            .take_frame()
            .map_err(|e| parquet_error(&shown, e))?
            .schema()
            .as_ref()
            .clone();
        Ok(Table {
            columns,
            writer: open(path, &schema)?,
            path: shown,
        })
    }

    pub fn columns(&mut self) -> &mut C {
        &mut self.columns
    }

    pub fn rows(&self) -> usize {
        self.columns.rows()
    }

    /// Hands the buffered rows to the writer as one row group.
    pub fn flush(&mut self) -> Result<(), RunDirError> {
        let df = self
            .columns
            .take_frame()
            .map_err(|e| parquet_error(&self.path, e))?;
        self.writer.write(&df)
    }

    /// Writes what is left and closes the file; the number of rows written.
    pub fn finish(mut self) -> Result<u64, RunDirError> {
        self.flush()?;
        self.writer.finish()
    }
}

pub(crate) fn parquet_error(path: &str, e: PolarsError) -> RunDirError {
    RunDirError::Parquet {
        path: path.to_string(),
        message: e.to_string(),
    }
}

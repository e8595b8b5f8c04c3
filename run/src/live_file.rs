//! A Parquet table written while it grows (`guidance watch`): after every flush the file at its
//! path is a whole Parquet file holding every row flushed so far, and a kill at any moment
//! leaves the last flushed state readable.
//!
//! Each flush publishes a new file by rename (so no reader, and no kill, ever meets a file
//! without its footer): the sealed row groups are copied from the published file (in the
//! kernel, `copy_file_range` where there is one), the open rows are encoded as one row group
//! after them and the footer names both. The open rows are sealed (their row group's bytes then
//! stay as they are) at [`SEAL_ROWS`] rows or after [`SEAL_FLUSHES`] flushes, which bounds the
//! rows held in memory and the row groups in the footer over a long run.

use crate::dir::RunDirError;
use crate::parquet_file::ParquetTable;
use polars::prelude::*;
use polars_parquet::parquet::metadata::ThriftFileMetadata;
use std::fs::File;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};

/// Rows at which the open row group is sealed (ingest's row group size).
pub const SEAL_ROWS: usize = 1 << 16;
/// Flushes after which the open row group is sealed whatever its size.
pub const SEAL_FLUSHES: u32 = 64;

/// Parquet's magic, at the start and the end of a file.
const MAGIC: &[u8; 4] = b"PAR1";

pub(crate) struct LiveParquet {
    path: PathBuf,
    tmp: PathBuf,
    schema: Schema,
    /// The published file's first `sealed_len` bytes: the magic and the sealed row groups.
    sealed_len: u64,
    /// The footer of the sealed row groups alone (schema, Arrow schema, their row groups).
    sealed: ThriftFileMetadata,
    open: Option<DataFrame>,
    open_flushes: u32,
}

fn pq(path: &Path, e: PolarsError) -> RunDirError {
    crate::row_group::parquet_error(&path.display().to_string(), e)
}

/// `df` encoded alone as a Parquet file: the bytes between the leading magic and the footer
/// (its row group, then the column and offset indexes), and the footer.
fn encode(df: &DataFrame, schema: &Schema) -> PolarsResult<(Vec<u8>, ThriftFileMetadata)> {
    let mut t = ParquetTable::create(Vec::new(), schema)?;
    if df.height() > 0 {
        t.write(df)?;
    }
    let (bytes, meta) = t.finish_with_metadata()?;
    let n = bytes.len();
    let footer_len = u32::from_le_bytes(bytes[n - 8..n - 4].try_into().expect("4 bytes")) as usize;
    Ok((bytes[4..n - 8 - footer_len].to_vec(), meta))
}

/// Moves every file offset of a row group encoded alone (its body at 4) to where it is placed.
fn shift(meta: &mut ThriftFileMetadata, by: i64, first_ordinal: usize) {
    for (k, rg) in meta.row_groups.iter_mut().enumerate() {
        rg.file_offset = rg.file_offset.map(|o| o + by);
        rg.ordinal = i16::try_from(first_ordinal + k).ok();
        for c in &mut rg.columns {
            c.file_offset += by;
            c.offset_index_offset = c.offset_index_offset.map(|o| o + by);
            c.column_index_offset = c.column_index_offset.map(|o| o + by);
            if let Some(m) = c.meta_data.as_mut() {
                m.data_page_offset += by;
                m.index_page_offset = m.index_page_offset.map(|o| o + by);
                m.dictionary_page_offset = m.dictionary_page_offset.map(|o| o + by);
                m.bloom_filter_offset = m.bloom_filter_offset.map(|o| o + by);
            }
        }
    }
}

impl LiveParquet {
    /// Publishes an empty table (the schema, no rows) at `path`.
    pub(crate) fn create(path: &Path, schema: &Schema) -> Result<Self, RunDirError> {
        let (_, sealed) =
            encode(&DataFrame::empty_with_schema(schema), schema).map_err(|e| pq(path, e))?;
        let name = path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let t = LiveParquet {
            path: path.to_path_buf(),
            tmp: path.with_file_name(format!(".{name}.live-{}", std::process::id())),
            schema: schema.clone(),
            sealed_len: MAGIC.len() as u64,
            sealed,
            open: None,
            open_flushes: 0,
        };
        t.publish(None)?;
        Ok(t)
    }

    /// Adds `df`'s rows and publishes the file with them.
    pub(crate) fn append(&mut self, df: &DataFrame) -> Result<(), RunDirError> {
        if df.height() == 0 {
            return Ok(());
        }
        let mut open = match self.open.take() {
            None => df.clone(),
            Some(mut o) => {
                o.vstack_mut(df).map_err(|e| pq(&self.path, e))?;
                o
            }
        };
        // One chunk, so the open rows encode as one row group.
        open.rechunk_mut();
        self.open_flushes += 1;
        let (body, mut meta) = encode(&open, &self.schema).map_err(|e| pq(&self.path, e))?;
        shift(
            &mut meta,
            self.sealed_len as i64 - MAGIC.len() as i64,
            self.sealed.row_groups.len(),
        );
        self.publish(Some((&body, &meta)))?;
        if open.height() >= SEAL_ROWS || self.open_flushes >= SEAL_FLUSHES {
            self.sealed_len += body.len() as u64;
            self.sealed.num_rows += meta.num_rows;
            self.sealed.row_groups.extend(meta.row_groups);
            self.open_flushes = 0;
        } else {
            self.open = Some(open);
        }
        Ok(())
    }

    /// Writes the sealed bytes, `open` (its body and its row groups, placed after them) and the
    /// footer of all to the temporary name, then renames it over the table.
    fn publish(&self, open: Option<(&[u8], &ThriftFileMetadata)>) -> Result<(), RunDirError> {
        let io = |action, e| RunDirError::io(&self.tmp, action, e);
        let mut footer = self.sealed.clone();
        if let Some((_, m)) = open {
            footer.num_rows += m.num_rows;
            footer.row_groups.extend(m.row_groups.iter().cloned());
        }
        let mut tail = Vec::new();
        polars_parquet::parquet::write::write_metadata_sidecar(&mut tail, &footer).map_err(
            |e| RunDirError::Parquet {
                path: self.path.display().to_string(),
                message: e.to_string(),
            },
        )?;
        let mut out = File::create(&self.tmp).map_err(|e| io("cannot create", e))?;
        if self.sealed_len > MAGIC.len() as u64 {
            let published = File::open(&self.path)
                .map_err(|e| RunDirError::io(&self.path, "cannot reopen the table", e))?;
            let copied = std::io::copy(&mut published.take(self.sealed_len), &mut out)
                .map_err(|e| io("cannot write", e))?;
            if copied != self.sealed_len {
                return Err(RunDirError::Parquet {
                    path: self.path.display().to_string(),
                    message: format!(
                        "the published table holds {copied} bytes, its sealed row groups {}: changed underneath",
                        self.sealed_len
                    ),
                });
            }
        } else {
            out.write_all(MAGIC).map_err(|e| io("cannot write", e))?;
        }
        if let Some((body, _)) = open {
            out.write_all(body).map_err(|e| io("cannot write", e))?;
        }
        // The sidecar is a whole file (magic, footer, length, magic): its footer part follows.
        out.write_all(&tail[MAGIC.len()..])
            .map_err(|e| io("cannot write", e))?;
        drop(out);
        std::fs::rename(&self.tmp, &self.path)
            .map_err(|e| RunDirError::io(&self.path, "cannot publish the table", e))
    }
}

impl Drop for LiveParquet {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.tmp);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(from: i64, n: i64) -> DataFrame {
        let t: Vec<f64> = (from..from + n).map(|k| k as f64 * 0.1).collect();
        let v: Vec<Option<i64>> = (from..from + n)
            .map(|k| (k % 5 != 0).then_some(k * k))
            .collect();
        let name: Vec<&str> = (from..from + n)
            .map(|k| if k % 3 == 0 { "can0" } else { "can1" })
            .collect();
        DataFrame::new(
            n as usize,
            vec![
                Column::new("t_s".into(), t),
                Column::new("v".into(), v),
                Column::new("bus".into(), name),
            ],
        )
        .unwrap()
    }

    /// After every flush the file reads back whole, with every row flushed so far, across
    /// seals; its row groups are the sealed ones plus one open group.
    #[test]
    fn every_flush_publishes_a_whole_file_of_all_rows_so_far() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t.parquet");
        let schema = frame(0, 1).schema().as_ref().clone();
        let mut live = LiveParquet::create(&path, &schema).unwrap();
        assert_eq!(crate::read_table(&path).unwrap().height(), 0);
        let mut all = frame(0, 0);
        let mut rows = 0;
        for flush in 0..(SEAL_FLUSHES as i64 + 10) {
            let n = 1 + (flush * 7) % 13;
            let df = frame(rows, n);
            all.vstack_mut(&df).unwrap();
            rows += n;
            live.append(&df).unwrap();
            let back = crate::read_table(&path).unwrap();
            assert!(back.equals_missing(&all), "after flush {flush}");
        }
        let meta = polars::prelude::ParquetReader::new(File::open(&path).unwrap())
            .get_metadata()
            .unwrap()
            .clone();
        // one sealed group (after SEAL_FLUSHES flushes) and the open one
        assert_eq!(meta.row_groups.len(), 2);
        let tmp = format!(".t.parquet.live-{}", std::process::id());
        assert!(!dir.path().join(tmp).exists());
        let names: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
        assert_eq!(names.len(), 1, "no temporary file left: {names:?}");
    }

    /// A large flush seals at once; the next flushes add to a new open group.
    #[test]
    fn a_flush_of_seal_rows_is_sealed_at_once() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t.parquet");
        let schema = frame(0, 1).schema().as_ref().clone();
        let mut live = LiveParquet::create(&path, &schema).unwrap();
        let big = frame(0, SEAL_ROWS as i64);
        live.append(&big).unwrap();
        assert!(live.open.is_none());
        live.append(&frame(SEAL_ROWS as i64, 3)).unwrap();
        let back = crate::read_table(&path).unwrap();
        assert_eq!(back.height(), SEAL_ROWS + 3);
        let mut all = big.clone();
        all.vstack_mut(&frame(SEAL_ROWS as i64, 3)).unwrap();
        assert!(back.equals_missing(&all));
    }
}

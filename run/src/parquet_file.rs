//! One Parquet file written row group by row group on polars-parquet's page encoders, with
//! the encoding of each column chosen for its type and float statistics computed here.

use crate::byte_transpose::transpose_8x8;
use crate::delta_packed;
use crate::dictionary::{dictionary_of, Coded};
use polars::prelude::*;
use polars_arrow::array::{Array, BooleanArray, DictionaryArray, PrimitiveArray, Utf8ViewArray};
use polars_arrow::bitmap::Bitmap;
use polars_arrow::datatypes::ArrowDataType;
use polars_parquet::parquet::metadata::Descriptor;
use polars_parquet::parquet::page::{DataPage, DataPageHeader, DataPageHeaderV1};
use polars_parquet::parquet::statistics::{BooleanStatistics, PrimitiveStatistics};
use polars_parquet::parquet::write::compress;
use polars_parquet::parquet::CowBuffer;
use polars_parquet::write::{
    array_to_columns, write_def_levels, CompressedPage, CompressionOptions, DynIter,
    DynStreamingIterator, Encoding, FallibleStreamingIterator, FileWriter, Page, ParquetType,
    StatisticsOptions, Version, WriteOptions,
};
use std::fs::File;
use std::io::{BufWriter, Write};

/// A table's file, buffered: the page writer writes each page header and page on its own, so
/// a plain `File` made one system call per piece (measured in benches/README.md).
pub(crate) type TableFile = BufWriter<File>;

/// A table's file opened for writing.
pub(crate) fn table_file(file: File) -> TableFile {
    BufWriter::with_capacity(1 << 20, file)
}

/// A Parquet file written row group by row group, each column in the encoding chosen for its
/// type (polars' DataFrame writer offers dictionary-or-plain only and decides per batch).
pub(crate) struct ParquetTable<W: Write = TableFile> {
    file: FileWriter<W>,
    encodings: Vec<Vec<Encoding>>,
    fields: Vec<ParquetType>,
    coding: ColumnCoding,
    /// Rows from which a row group is encoded on two threads ([`TWO_THREADS_FROM_ROWS`];
    /// tests set it out of reach to compare).
    two_threads_from_rows: u64,
}

/// How a row group's columns are encoded: shared by the threads that encode them.
#[derive(Clone, Copy)]
struct ColumnCoding {
    options: WriteOptions,
    /// Dictionary columns coded by [`dictionary_of`] (off only to compare with polars' own).
    fast_dictionary: bool,
    /// 64-bit integer columns without nulls delta-packed by [`delta_packed`] (off only to
    /// compare with polars' own encoder).
    fast_delta: bool,
    /// Boolean pages copied from the bitmap by [`plain_boolean_page`] (off only to compare
    /// with polars' own encoder).
    fast_boolean: bool,
    /// f64 and delta-packed 64-bit integer pages made here from the column's values
    /// ([`float_pages`], [`delta_pages`]), not rewritten from the plain pages polars makes
    /// of them first (off only to compare with that rewrite).
    own_pages: bool,
    /// LZ4 pages compressed by [`page_lz4`](crate::page_lz4), polars' call without its
    /// zeroing of the bound (off only to compare with polars' own).
    own_lz4: bool,
    /// The keys of dictionaries coded by [`dictionary_of`] encoded by
    /// [`rle_hybrid`](crate::rle_hybrid), polars' bytes from a slice (off only to compare
    /// with polars' own encoder).
    fast_keys: bool,
    /// The helper's share waited for, never taken back (a test's, to be sure the helper
    /// encoded it).
    wait_for_helper: bool,
}

/// Rows from which a row group's columns are encoded on two threads (half the work each, by
/// [`encode_cost`]): at a run's end the last row groups of the frames and signal tables are
/// all that is left, and one thread each left a core idle (benches/README.md).
const TWO_THREADS_FROM_ROWS: u64 = 8192;

/// The encoding of a column of this arrow type:
/// - strings by dictionary (our names are Enums): keys run-length/bit-packed;
/// - 64-bit integers (times in ns, line numbers, status codes) delta-packed: near-monotone
///   columns shrink to a few bits a row;
/// - narrower integers by dictionary (ids, DLCs: a handful of values);
/// - floats plain: measured values rarely repeat, and deciding costs a cardinality estimate
///   over every batch (measured in benches/README.md);
/// - the rest (booleans, binary payloads) as polars encodes them; strings, ids and payloads
///   with their dictionaries coded by [`dictionary_of`].
fn encoding_for(dtype: &ArrowDataType) -> Encoding {
    use polars_arrow::datatypes::{PhysicalType as P, PrimitiveType as N};
    match dtype.to_physical_type() {
        P::Dictionary(_) => Encoding::RleDictionary,
        P::Primitive(N::Int64 | N::UInt64) => Encoding::DeltaBinaryPacked,
        P::Primitive(N::Float32 | N::Float64) => Encoding::Plain,
        P::Primitive(_) => Encoding::RleDictionary,
        _ => polars_parquet::write::get_dtype_encoding(dtype)
            .into_iter()
            .next()
            .unwrap_or(Encoding::Plain),
    }
}

impl<W: Write> ParquetTable<W> {
    pub(crate) fn create(file: W, schema: &Schema) -> PolarsResult<Self> {
        let arrow = schema.to_arrow(CompatLevel::newest());
        let encodings = arrow
            .iter_values()
            .map(|f| vec![encoding_for(&f.dtype)])
            .collect();
        let options = WriteOptions {
            statistics: StatisticsOptions::default(),
            version: Version::V1,
            // LZ4 over zstd: a faster ingest for somewhat larger files (benches/README.md);
            // every Parquet reader (DuckDB, Spark, pyarrow) reads LZ4_RAW.
            compression: CompressionOptions::Lz4Raw,
            data_page_size: None,
        };
        let file = FileWriter::try_new(file, arrow, options)?;
        let fields = file.parquet_schema().fields().to_vec();
        Ok(ParquetTable {
            file,
            encodings,
            fields,
            coding: ColumnCoding {
                options,
                fast_dictionary: true,
                fast_delta: true,
                fast_boolean: true,
                own_pages: true,
                own_lz4: true,
                fast_keys: true,
                wait_for_helper: false,
            },
            two_threads_from_rows: TWO_THREADS_FROM_ROWS,
        })
    }

    pub(crate) fn write(&mut self, df: &DataFrame) -> PolarsResult<()> {
        for group in row_groups(df) {
            let (rows, arrays) = group?;
            let rows = rows as u64;
            let columns: Vec<ColumnJob> = arrays
                .into_iter()
                .zip(&self.fields)
                .zip(&self.encodings)
                .map(|((array, field), encoding)| (array, field.clone(), encoding.clone()))
                .collect();
            let leaves = self
                .coding
                .encode_all(columns, rows >= self.two_threads_from_rows)?;
            let leaves = leaves.into_iter().map(|pages| {
                Ok(DynStreamingIterator::new(OwnedPages {
                    pages: pages.into_iter(),
                    current: None,
                }))
            });
            self.file.write(rows, DynIter::new(leaves))?;
        }
        Ok(())
    }

    /// Writes the footer and flushes the file, so a failed write is an error here and not
    /// lost in a buffer's drop.
    pub(crate) fn finish(mut self) -> PolarsResult<()> {
        self.file.end(None)?;
        let (mut out, _) = self.file.into_inner_and_metadata();
        out.flush().map_err(PolarsError::from)
    }

    /// Closes the file and hands back the writer with the footer it wrote (the live tables
    /// splice a row group encoded alone into a file of their own).
    pub(crate) fn finish_with_metadata(
        mut self,
    ) -> PolarsResult<(W, polars_parquet::parquet::metadata::ThriftFileMetadata)> {
        self.file.end(None)?;
        Ok(self.file.into_inner_and_metadata())
    }
}

/// The page with the statistics of the rows it holds, `values[offset..]`; advances `offset`.
fn with_f64_statistics(
    mut page: DataPage,
    values: &PrimitiveArray<f64>,
    offset: &mut usize,
    optional: bool,
) -> DataPage {
    let rows = page.num_rows().unwrap_or_else(|| page.num_values());
    let rows = rows.min(values.len().saturating_sub(*offset));
    let slice = values.clone().sliced(*offset, rows);
    *offset += rows;
    let stats = f64_statistics(slice.values(), slice.validity());
    let stats = PrimitiveStatistics::<f64> {
        primitive_type: page.descriptor.primitive_type.clone(),
        null_count: Some(stats.nulls as i64),
        distinct_count: None,
        min_value: stats.min_max.map(|m| m.0),
        max_value: stats.min_max.map(|m| m.1),
    }
    .serialize();
    // page buffers are built owned, so this moves rather than copies
    let mut buffer = std::mem::take(page.buffer_mut());
    let header = match page.header().clone() {
        DataPageHeader::V1(mut h) => {
            h.statistics = Some(stats);
            // The page's plain values are the slice's where it has no nulls: split from there.
            let plain = (slice.null_count() == 0).then(|| slice.values().as_slice());
            if h.encoding == Encoding::Plain.into()
                && byte_stream_split(&mut buffer, optional, plain)
            {
                h.encoding = Encoding::ByteStreamSplit.into();
            }
            DataPageHeader::V1(h)
        }
        DataPageHeader::V2(mut h) => {
            h.statistics = Some(stats);
            DataPageHeader::V2(h)
        }
    };
    DataPage::new(
        header,
        CowBuffer::Owned(buffer),
        page.descriptor.clone(),
        rows,
    )
}

/// The most rows polars puts in one boolean page: its 1 MiB page at under a byte a row
/// (`row_slice_ranges` in polars-parquet's writer).
const POLARS_BOOLEAN_PAGE_ROWS: usize = 1 << 20;

/// A boolean column's plain V1 page, the bitmap's bits copied 64 at a time where polars
/// packs them one by one (benches/README.md): the bytes of polars' page, statistics
/// included. None where polars' page would be otherwise made (nulls, more than one page, V2
/// pages, distinct counts, no rows): polars then encodes it.
fn plain_boolean_page(
    array: &dyn Array,
    field: &ParquetType,
    optional: bool,
    options: WriteOptions,
) -> PolarsResult<Option<DataPage>> {
    let (Some(array), ParquetType::PrimitiveType(primitive)) =
        (array.as_any().downcast_ref::<BooleanArray>(), field)
    else {
        return Ok(None);
    };
    let rows = array.len();
    if rows == 0
        || rows > POLARS_BOOLEAN_PAGE_ROWS
        || array.null_count() > 0
        || !matches!(options.version, Version::V1)
        || options.statistics.distinct_count
    {
        return Ok(None);
    }
    let mut buffer = Vec::with_capacity(rows.div_ceil(8) + 16);
    write_def_levels(
        &mut buffer,
        optional,
        array.validity(),
        rows,
        options.version,
    )?;
    let bits = array.values();
    let chunks = bits.chunks::<u64>();
    let (rest, rest_bits) = (chunks.remainder(), chunks.remainder_len());
    for chunk in chunks {
        buffer.extend_from_slice(&chunk.to_le_bytes());
    }
    if rest_bits > 0 {
        // The bits past the array's end are zero in polars' page.
        let rest = rest & (u64::MAX >> (64 - rest_bits));
        buffer.extend_from_slice(&rest.to_le_bytes()[..rest_bits.div_ceil(8)]);
    }
    let set = bits.set_bits();
    let wanted = options.statistics;
    let statistics = options.has_statistics().then(|| {
        BooleanStatistics {
            null_count: wanted.null_count.then_some(0),
            distinct_count: None,
            max_value: wanted.max_value.then_some(set > 0),
            min_value: wanted.min_value.then_some(set == rows),
        }
        .serialize()
    });
    Ok(Some(v1_page(
        buffer,
        rows,
        Encoding::Plain,
        statistics,
        primitive,
    )))
}

/// A column of a row group to encode: its values, Parquet field and encoding.
/// A row group to write: its rows, and an array of them for each column of the table.
type RowGroupArrays = (usize, Vec<Box<dyn Array>>);

/// `df`'s row groups (one a chunk), as arrays. A scalar column of one string
/// (`coded_str_column`'s one bus) is not materialised, a view a row: each row group gets it
/// as the dictionary of its one value, every key 0 (what `dictionary_of` makes of its rows).
fn row_groups(df: &DataFrame) -> Box<dyn Iterator<Item = PolarsResult<RowGroupArrays>> + '_> {
    let constant: Vec<Option<Utf8ViewArray>> = df
        .columns()
        .iter()
        .map(|c| {
            let s = c.as_scalar_column()?;
            let v = s.scalar().value().extract_str()?;
            (s.dtype() == &DataType::String).then(|| Utf8ViewArray::from_slice_values([v]))
        })
        .collect();
    if constant.iter().all(Option::is_none) {
        return Box::new(
            df.iter_chunks(CompatLevel::newest(), false)
                .map(|b| Ok((b.len(), b.into_arrays()))),
        );
    }
    let others: Vec<Column> = df
        .columns()
        .iter()
        .zip(&constant)
        .filter(|(_, k)| k.is_none())
        .map(|(c, _)| c.clone())
        .collect();
    let arrays_of_others: Box<dyn Iterator<Item = RowGroupArrays>> = if others.is_empty() {
        // Every column scalar: one row group (polars cuts a frame of no columns into morsels).
        Box::new(std::iter::once((df.height(), Vec::new())).filter(|(n, _)| *n > 0))
    } else {
        // SAFETY: columns of `df`, so of its height, with distinct names.
        let rest = unsafe { DataFrame::new_unchecked(df.height(), others) };
        let batches: Vec<RowGroupArrays> = rest
            .iter_chunks(CompatLevel::newest(), false)
            .map(|b| (b.len(), b.into_arrays()))
            .collect();
        Box::new(batches.into_iter())
    };
    Box::new(arrays_of_others.map(move |(rows, arrays)| {
        let mut arrays = arrays.into_iter();
        let all = constant
            .iter()
            .map(|k| match k {
                Some(value) => one_value_dictionary(value, rows),
                None => arrays
                    .next()
                    .ok_or_else(|| polars_err!(ComputeError: "a row group short of columns")),
            })
            .collect::<PolarsResult<_>>()?;
        Ok((rows, all))
    }))
}

/// `rows` rows of `value`, as a dictionary of it.
fn one_value_dictionary(value: &Utf8ViewArray, rows: usize) -> PolarsResult<Box<dyn Array>> {
    let dtype = ArrowDataType::Dictionary(
        polars_arrow::datatypes::IntegerType::UInt32,
        Box::new(ArrowDataType::Utf8View),
        false,
    );
    let keys = PrimitiveArray::from_vec(vec![0u32; rows]);
    // SAFETY: every key is 0, and there is one value.
    let d = unsafe { DictionaryArray::try_new_unchecked(dtype, keys, value.clone().boxed()) }?;
    Ok(Box::new(d))
}

type ColumnJob = (Box<dyn Array>, ParquetType, Vec<Encoding>);

impl ColumnCoding {
    /// Every leaf's compressed pages, in the columns' order: on this thread, or where `split`,
    /// about half of the work (by [`encode_cost`]) on a second. The bytes are the same either
    /// way: each column is encoded alone.
    fn encode_all(
        self,
        columns: Vec<ColumnJob>,
        split: bool,
    ) -> PolarsResult<Vec<Vec<CompressedPage>>> {
        let encode =
            |(array, field, encoding): ColumnJob| self.column_chunks(array, field, &encoding);
        if !split || columns.len() < 2 {
            let mut leaves = Vec::new();
            for c in columns {
                leaves.extend(encode(c)?);
            }
            return Ok(leaves);
        }
        // Largest first, each to the lighter side.
        let mut by_cost: Vec<(usize, usize)> = columns
            .iter()
            .enumerate()
            .map(|(i, c)| (encode_cost(&*c.0), i))
            .collect();
        by_cost.sort_by(|a, b| b.0.cmp(&a.0).then(a.1.cmp(&b.1)));
        let mut other = vec![false; columns.len()];
        let mut load = [0usize; 2];
        for (cost, i) in by_cost {
            let side = usize::from(load[1] < load[0]);
            load[side] += cost;
            other[i] = side == 1;
        }
        let (theirs, mine): (Vec<_>, Vec<_>) = columns
            .into_iter()
            .enumerate()
            .partition(|(i, _)| other[*i]);
        let encode_share = |jobs: Vec<(usize, ColumnJob)>| -> Vec<EncodedColumn> {
            jobs.into_iter().map(|(i, c)| (i, encode(c))).collect()
        };
        // Offered to the helper; taken back and done here if it has not started on it by the
        // time this thread is done with its own (it may be busy with another table's).
        let offer = ColumnHelper::offer(self, theirs);
        let mut done = encode_share(mine);
        let taken_back = if self.wait_for_helper && offer.answer.is_some() {
            None
        } else {
            offer.take_back()
        };
        match taken_back {
            Some(theirs) => done.extend(encode_share(theirs)),
            None => done.extend(offer.answer()?),
        }
        done.sort_by_key(|(i, _)| *i);
        let mut leaves = Vec::new();
        for (_, pages) in done {
            leaves.extend(pages?);
        }
        Ok(leaves)
    }

    /// The compressed pages of one column of a row group. f64 columns get the statistics of
    /// [`f64_statistics`] instead of polars' (a serial, NaN-propagating reduction, costly on
    /// the ingest path: benches/README.md); other types keep polars' statistics.
    fn column_chunks(
        self,
        array: Box<dyn Array>,
        field: ParquetType,
        encoding: &[Encoding],
    ) -> PolarsResult<Vec<Vec<CompressedPage>>> {
        let floats = array
            .as_any()
            .downcast_ref::<PrimitiveArray<f64>>()
            .cloned();
        let mut options = self.options;
        if floats.is_some() {
            options.statistics = StatisticsOptions::empty();
        }
        // Whether the pages carry definition levels (the page descriptor's max level reads 0
        // here even for an optional column, so the field says).
        let optional = matches!(
            field.get_field_info().repetition,
            polars_parquet::parquet::schema::Repetition::Optional
        );
        if self.own_pages && matches!(self.options.version, Version::V1) {
            let pages = match (&floats, encoding) {
                (Some(values), [Encoding::Plain]) => {
                    float_pages(values, &field, optional, self.options)
                }
                (None, [Encoding::DeltaBinaryPacked]) if self.fast_delta => {
                    delta_pages(&*array, &field, optional, self.options)
                }
                _ => None,
            };
            if let Some(pages) = pages {
                let pages = pages?.into_iter().map(|p| self.compressed(Page::Data(p)));
                return Ok(vec![pages.collect::<PolarsResult<_>>()?]);
            }
        }
        if self.fast_boolean && encoding == [Encoding::Plain] {
            if let Some(page) = plain_boolean_page(&*array, &field, optional, options)? {
                return Ok(vec![vec![self.compressed(Page::Data(page))?]]);
            }
        }
        // Delta-packed here from the plain V1 pages polars makes of the values (and their
        // statistics): only where every row is a value, so a page's values are its rows.
        let delta = match encoding {
            [Encoding::DeltaBinaryPacked]
                if self.fast_delta && matches!(self.options.version, Version::V1) =>
            {
                Int64Values::of(&*array)
            }
            _ => None,
        };
        let encoding = if delta.is_some() {
            &[Encoding::Plain][..]
        } else {
            encoding
        };
        let (array, encoding) = match encoding {
            [Encoding::RleDictionary] if self.fast_dictionary => match dictionary_of(&*array) {
                Coded::Dictionary(d)
                    if self.fast_keys && matches!(self.options.version, Version::V1) =>
                {
                    return self.dictionary_chunks(d, field, options, optional);
                }
                Coded::Dictionary(d) => (Box::new(d) as Box<dyn Array>, encoding),
                Coded::Plain => (array, &[Encoding::Plain][..]),
                Coded::Polars => (array, encoding),
            },
            _ => (array, encoding),
        };
        let leaves = array_to_columns(array, field, options, encoding)?;
        leaves
            .into_iter()
            .map(|pages| {
                let pages: DynIter<'static, PolarsResult<Page>> = match (&delta, &floats) {
                    (Some(values), _) => {
                        let (values, mut offset) = (values.clone(), 0);
                        DynIter::new(pages.map(move |page| {
                            Ok(match page? {
                                Page::Data(d) => {
                                    Page::Data(delta_packed_page(d, &values, &mut offset, optional))
                                }
                                dict => dict,
                            })
                        }))
                    }
                    (None, Some(values)) => {
                        let (values, mut offset) = (values.clone(), 0);
                        DynIter::new(pages.map(move |page| {
                            Ok(match page? {
                                Page::Data(d) => Page::Data(with_f64_statistics(
                                    d,
                                    &values,
                                    &mut offset,
                                    optional,
                                )),
                                dict => dict,
                            })
                        }))
                    }
                    (None, None) => pages,
                };
                pages.map(|page| self.compressed(page?)).collect()
            })
            .collect()
    }
}

impl ColumnCoding {
    /// A dictionary coded by [`dictionary_of`] written as polars writes it, but for the keys:
    /// the dictionary page and the data pages' header (statistics are of the values) made by
    /// polars from the dictionary and one row, the keys encoded by
    /// [`rle_hybrid`](crate::rle_hybrid) after the levels, in pages cut by rows as polars
    /// cuts them (polars' own run through every key twice: benches/README.md).
    fn dictionary_chunks(
        self,
        d: DictionaryArray<u32>,
        field: ParquetType,
        options: WriteOptions,
        optional: bool,
    ) -> PolarsResult<Vec<Vec<CompressedPage>>> {
        if d.values().is_empty() {
            polars_bail!(ComputeError: "a coded dictionary without values");
        }
        let one_row = PrimitiveArray::new(ArrowDataType::UInt32, vec![0u32].into(), None);
        // SAFETY: key 0 is a value: the dictionary has one (checked above).
        let probe = unsafe {
            DictionaryArray::try_new_unchecked(d.dtype().clone(), one_row, d.values().clone())
        }?;
        let mut leaves = array_to_columns(
            Box::new(probe) as Box<dyn Array>,
            field,
            options,
            &[Encoding::RleDictionary],
        )?;
        let (Some(pages), true) = (leaves.pop(), leaves.is_empty()) else {
            polars_bail!(ComputeError: "a dictionary column of more than one leaf");
        };
        let pages = pages.collect::<PolarsResult<Vec<Page>>>()?;
        let [Page::Dict(dict), Page::Data(template)] = <[Page; 2]>::try_from(pages)
            .map_err(|p| polars_err!(ComputeError: "{} pages for one row", p.len()))?
        else {
            polars_bail!(ComputeError: "a dictionary's pages out of order");
        };
        let DataPageHeader::V1(header) = template.header().clone() else {
            polars_bail!(ComputeError: "a V2 page where V1 was asked for");
        };
        let keys = d.keys().values();
        let mut column = vec![self.compressed(Page::Dict(dict))?];
        for (at, rows) in dictionary_page_rows(keys.len(), options) {
            let mut buffer = Vec::new();
            write_def_levels(&mut buffer, optional, None, rows, Version::V1)?;
            let page_keys = &keys[at..at + rows];
            // polars' width: its page's largest key's
            let bits = 32 - page_keys.iter().fold(0, |m, &k| m.max(k)).leading_zeros();
            buffer.push(bits as u8);
            crate::rle_hybrid::encode(page_keys, bits, &mut buffer);
            let header = DataPageHeaderV1 {
                num_values: rows as i32,
                ..header.clone()
            };
            let page = DataPage::new(
                DataPageHeader::V1(header),
                CowBuffer::Owned(buffer),
                template.descriptor.clone(),
                rows,
            );
            column.push(self.compressed(Page::Data(page))?);
        }
        Ok(vec![column])
    }

    /// `page` compressed as the options say.
    fn compressed(&self, page: Page) -> PolarsResult<CompressedPage> {
        let compression = self.options.compression;
        if self.own_lz4 && compression == CompressionOptions::Lz4Raw {
            return crate::page_lz4::compress(page)
                .map_err(|e| PolarsError::ComputeError(e.to_string().into()));
        }
        compress(page, Vec::new(), compression)
            .map_err(|e| PolarsError::ComputeError(e.to_string().into()))
    }
}

/// A column's index in its row group and its leaves' pages (or why it could not be encoded).
type EncodedColumn = (usize, PolarsResult<Vec<Vec<CompressedPage>>>);

/// A share of a row group's columns, until the helper (or the asker, taking it back) takes
/// it.
type Share = std::sync::Arc<std::sync::Mutex<Option<Vec<(usize, ColumnJob)>>>>;

/// A share offered to the helper and where its pages go.
type HelperJob = (
    ColumnCoding,
    Share,
    std::sync::mpsc::SyncSender<Vec<EncodedColumn>>,
);

/// The thread that encodes the other half of a row group's columns for every table writer of
/// the process: started at its first row group and kept, since a thread started for each row
/// group (a clone, a stack faulted in, released at its end) cost a good part of what the
/// split saved.
struct ColumnHelper {
    jobs: std::sync::mpsc::Sender<HelperJob>,
}

static COLUMN_HELPER: std::sync::OnceLock<Option<ColumnHelper>> = std::sync::OnceLock::new();

/// A share offered to the helper.
struct Offer {
    share: Share,
    answer: Option<std::sync::mpsc::Receiver<Vec<EncodedColumn>>>,
}

impl Offer {
    /// The share, if the helper has not taken it (or there is no helper).
    fn take_back(&self) -> Option<Vec<(usize, ColumnJob)>> {
        self.share.lock().ok()?.take()
    }

    /// The helper's pages of the share it took.
    fn answer(self) -> PolarsResult<Vec<EncodedColumn>> {
        self.answer
            .and_then(|a| a.recv().ok())
            .ok_or_else(|| PolarsError::ComputeError("the column encoding thread stopped".into()))
    }
}

impl ColumnHelper {
    /// Offers `share` to the helper (started at the first offer).
    fn offer(coding: ColumnCoding, share: Vec<(usize, ColumnJob)>) -> Offer {
        let share: Share = std::sync::Arc::new(std::sync::Mutex::new(Some(share)));
        let (answer, answered) = std::sync::mpsc::sync_channel(1);
        let sent = COLUMN_HELPER
            .get_or_init(ColumnHelper::start)
            .as_ref()
            .is_some_and(|h| h.jobs.send((coding, share.clone(), answer)).is_ok());
        Offer {
            share,
            answer: sent.then_some(answered),
        }
    }

    fn start() -> Option<ColumnHelper> {
        let (jobs, todo) = std::sync::mpsc::channel::<HelperJob>();
        std::thread::Builder::new()
            .name("parquet-columns".into())
            .spawn(move || {
                for (coding, share, answer) in todo {
                    // Taken back by the asker already: nothing to do.
                    let Some(share) = share.lock().ok().and_then(|mut s| s.take()) else {
                        continue;
                    };
                    let done = share
                        .into_iter()
                        .map(|(i, (array, field, encoding))| {
                            (i, coding.column_chunks(array, field, &encoding))
                        })
                        .collect();
                    // The asker waits for this answer; one gone has failed already.
                    let _ = answer.send(done);
                }
            })
            .ok()?;
        Some(ColumnHelper { jobs })
    }
}

/// A leaf's compressed pages handed to the file writer, which takes them as a streaming
/// iterator.
struct OwnedPages {
    pages: std::vec::IntoIter<CompressedPage>,
    current: Option<CompressedPage>,
}

impl FallibleStreamingIterator for OwnedPages {
    type Item = CompressedPage;
    type Error = PolarsError;

    fn advance(&mut self) -> Result<(), PolarsError> {
        self.current = self.pages.next();
        Ok(())
    }

    fn get(&self) -> Option<&CompressedPage> {
        self.current.as_ref()
    }
}

/// A column's rough encoding work, to share a row group between two threads: its values'
/// bytes (a bit a row for booleans, views and their buffers for strings and payloads).
fn encode_cost(array: &dyn Array) -> usize {
    use polars_arrow::array::{BinaryViewArray, Utf8ViewArray};
    use polars_arrow::datatypes::PhysicalType as P;
    let n = array.len();
    let any = array.as_any();
    match array.dtype().to_physical_type() {
        P::Boolean => n / 8,
        P::Primitive(p) => {
            use polars_arrow::types::PrimitiveType as N;
            n * match p {
                N::Int8 | N::UInt8 => 1,
                N::Int16 | N::UInt16 | N::Float16 => 2,
                N::Int32 | N::UInt32 | N::Float32 => 4,
                _ => 8,
            }
        }
        P::BinaryView => any
            .downcast_ref::<BinaryViewArray>()
            .map_or(16 * n, |a| 16 * n + a.total_buffer_len()),
        P::Utf8View => any
            .downcast_ref::<Utf8ViewArray>()
            .map_or(16 * n, |a| 16 * n + a.total_buffer_len()),
        _ => 8 * n,
    }
}

/// A required INT64 column's values (`i64`, or `u64` written as their bits).
#[derive(Clone)]
enum Int64Values {
    Signed(PrimitiveArray<i64>),
    Unsigned(PrimitiveArray<u64>),
}

impl Int64Values {
    fn of(array: &dyn Array) -> Option<Self> {
        if array.null_count() > 0 {
            return None;
        }
        let any = array.as_any();
        if let Some(a) = any.downcast_ref::<PrimitiveArray<i64>>() {
            Some(Int64Values::Signed(a.clone()))
        } else {
            any.downcast_ref::<PrimitiveArray<u64>>()
                .map(|a| Int64Values::Unsigned(a.clone()))
        }
    }
}

/// The rows of each data page polars cuts a column of `bytes` estimated bytes into
/// (`row_slice_ranges` in polars-parquet's writer, with its float division): its page size
/// over the bytes a row and one.
fn polars_page_rows(
    rows: usize,
    bytes: usize,
    options: WriteOptions,
) -> impl Iterator<Item = (usize, usize)> {
    let page_bytes = options
        .data_page_size
        .unwrap_or(1 << 20)
        .min((1 << 31) - (1 << 25));
    let per_row = if rows == 0 {
        0
    } else {
        (bytes as f64 / rows as f64) as usize
    };
    let per_page = (page_bytes / (per_row + 1)).max(1);
    (0..rows)
        .step_by(per_page)
        .map(move |at| (at, per_page.min(rows - at)))
}

/// A primitive array's estimated bytes as polars counts them to cut its pages
/// (`estimated_bytes_size`): its values' and its validity's bytes.
fn primitive_bytes<T: polars_arrow::types::NativeType>(array: &PrimitiveArray<T>) -> usize {
    array.len() * std::mem::size_of::<T>() + array.validity().map_or(0, |b| b.as_slice().0.len())
}

/// A V1 data page of `rows` rows (its values `buffer`, after the definition levels), as
/// polars-parquet's `build_plain_page` makes one.
fn v1_page(
    buffer: Vec<u8>,
    rows: usize,
    encoding: Encoding,
    statistics: Option<polars_parquet::parquet::statistics::ParquetStatistics>,
    primitive: &polars_parquet::parquet::schema::types::PrimitiveType,
) -> DataPage {
    let header = DataPageHeader::V1(DataPageHeaderV1 {
        num_values: rows as i32,
        encoding: encoding.into(),
        definition_level_encoding: Encoding::Rle.into(),
        repetition_level_encoding: Encoding::Rle.into(),
        statistics,
    });
    let descriptor = Descriptor {
        primitive_type: primitive.clone(),
        max_def_level: 0,
        max_rep_level: 0,
    };
    DataPage::new(header, CowBuffer::Owned(buffer), descriptor, rows)
}

/// An f64 column's V1 pages, made from its values: cut as polars cuts them, each page's
/// definition levels as polars writes them, its valid values BYTE_STREAM_SPLIT and the
/// statistics of [`f64_statistics`] (the bytes polars' plain pages give once rewritten by
/// [`with_f64_statistics`], without making the plain pages first). None where polars makes
/// them: a column of no rows (no page), or a null in a required field (polars' error).
fn float_pages(
    values: &PrimitiveArray<f64>,
    field: &ParquetType,
    optional: bool,
    options: WriteOptions,
) -> Option<PolarsResult<Vec<DataPage>>> {
    let ParquetType::PrimitiveType(primitive) = field else {
        return None;
    };
    if values.is_empty()
        || values.dtype() != &ArrowDataType::Float64
        || (!optional && values.null_count() > 0)
    {
        return None;
    }
    let mut valid = Vec::new();
    let pages =
        polars_page_rows(values.len(), primitive_bytes(values), options).map(|(at, rows)| {
            let slice = values.clone().sliced(at, rows);
            let nulls = slice.null_count();
            let mut buffer = Vec::with_capacity(8 * (rows - nulls) + 16);
            write_def_levels(&mut buffer, optional, slice.validity(), rows, Version::V1)?;
            let plain: &[f64] = if nulls == 0 {
                slice.values()
            } else {
                valid.clear();
                valid.extend(slice.non_null_values_iter());
                &valid
            };
            append_split_streams(plain, &mut buffer);
            let stats = f64_statistics(slice.values(), slice.validity());
            let stats = PrimitiveStatistics::<f64> {
                primitive_type: primitive.clone(),
                null_count: Some(stats.nulls as i64),
                distinct_count: None,
                min_value: stats.min_max.map(|m| m.0),
                max_value: stats.min_max.map(|m| m.1),
            }
            .serialize();
            Ok(v1_page(
                buffer,
                rows,
                Encoding::ByteStreamSplit,
                Some(stats),
                primitive,
            ))
        });
    Some(pages.collect())
}

/// A 64-bit integer column's (`i64`, or `u64` written as its bits) DELTA_BINARY_PACKED V1
/// pages where every row is a value, made from its values: polars' pages, cut as polars
/// cuts them, with its statistics (min and max in the column's own type) as `options` ask.
/// None where polars' encoder makes them (nulls, other types, no rows).
fn delta_pages(
    array: &dyn Array,
    field: &ParquetType,
    optional: bool,
    options: WriteOptions,
) -> Option<PolarsResult<Vec<DataPage>>> {
    let ParquetType::PrimitiveType(primitive) = field else {
        return None;
    };
    if array.is_empty() || array.null_count() > 0 {
        return None;
    }
    fn pages<T: polars_arrow::types::NativeType + Ord>(
        values: &PrimitiveArray<T>,
        as_i64: impl Fn(T) -> i64 + Copy,
        primitive: &polars_parquet::parquet::schema::types::PrimitiveType,
        optional: bool,
        options: WriteOptions,
    ) -> PolarsResult<Vec<DataPage>> {
        let wanted = options.statistics;
        polars_page_rows(values.len(), primitive_bytes(values), options)
            .map(|(at, rows)| {
                let slice = values.clone().sliced(at, rows);
                let v = slice.values().as_slice();
                let mut buffer = Vec::with_capacity(rows + 64);
                write_def_levels(&mut buffer, optional, slice.validity(), rows, Version::V1)?;
                delta_packed::encode(v, as_i64, &mut buffer);
                let statistics = options.has_statistics().then(|| {
                    let (lo, hi) = min_max(v);
                    PrimitiveStatistics::<i64> {
                        primitive_type: primitive.clone(),
                        null_count: wanted.null_count.then_some(0),
                        distinct_count: None,
                        max_value: wanted.max_value.then(|| as_i64(hi)),
                        min_value: wanted.min_value.then(|| as_i64(lo)),
                    }
                    .serialize()
                });
                Ok(v1_page(
                    buffer,
                    rows,
                    Encoding::DeltaBinaryPacked,
                    statistics,
                    primitive,
                ))
            })
            .collect()
    }
    let any = array.as_any();
    match array.dtype() {
        ArrowDataType::Int64 => any
            .downcast_ref::<PrimitiveArray<i64>>()
            .map(|a| pages(a, |v| v, primitive, optional, options)),
        ArrowDataType::UInt64 => any
            .downcast_ref::<PrimitiveArray<u64>>()
            .map(|a| pages(a, |v| v as i64, primitive, optional, options)),
        _ => None,
    }
}

/// The least and greatest of `values` (not empty), four lanes at a time: one chain of
/// compares and moves a value was most of the pass.
fn min_max<T: Ord + Copy>(values: &[T]) -> (T, T) {
    let (mut lo, mut hi) = ([values[0]; 4], [values[0]; 4]);
    let mut fours = values.chunks_exact(4);
    for c in &mut fours {
        for k in 0..4 {
            lo[k] = lo[k].min(c[k]);
            hi[k] = hi[k].max(c[k]);
        }
    }
    for &x in fours.remainder() {
        lo[0] = lo[0].min(x);
        hi[0] = hi[0].max(x);
    }
    let fold = |b: [T; 4], f: fn(T, T) -> T| f(f(b[0], b[1]), f(b[2], b[3]));
    (fold(lo, T::min), fold(hi, T::max))
}

/// The rows of each data page polars cuts a dictionary's keys into: its cut of their
/// estimated bytes, 4 a key.
fn dictionary_page_rows(
    rows: usize,
    options: WriteOptions,
) -> impl Iterator<Item = (usize, usize)> {
    polars_page_rows(rows, std::mem::size_of::<u32>() * rows, options)
}

/// A plain V1 page of an INT64 column without nulls rewritten as DELTA_BINARY_PACKED from the
/// rows it holds, `values[offset..]`; advances `offset`. The definition levels before the
/// values (an optional column's: a 4-byte length, then the levels) and the statistics
/// (polars', of those rows) stay.
fn delta_packed_page(
    mut page: DataPage,
    values: &Int64Values,
    offset: &mut usize,
    optional: bool,
) -> DataPage {
    let rows = page.num_values();
    let at = *offset;
    *offset += rows;
    let DataPageHeader::V1(mut header) = page.header().clone() else {
        // not made: the writer asks for V1 pages only
        return page;
    };
    header.encoding = Encoding::DeltaBinaryPacked.into();
    let mut buffer = std::mem::take(page.buffer_mut());
    let levels = match buffer.get(..4) {
        Some(l) if optional => 4 + u32::from_le_bytes(l.try_into().expect("4 bytes")) as usize,
        _ => 0,
    };
    buffer.truncate(levels);
    match values {
        Int64Values::Signed(a) => {
            delta_packed::encode(&a.values()[at..at + rows], |v| v, &mut buffer)
        }
        Int64Values::Unsigned(a) => {
            delta_packed::encode(&a.values()[at..at + rows], |v| v as i64, &mut buffer)
        }
    }
    DataPage::new(
        DataPageHeader::V1(header),
        CowBuffer::Owned(buffer),
        page.descriptor.clone(),
        rows,
    )
}

/// A plain V1 page of f64 values rewritten as BYTE_STREAM_SPLIT: byte k of every value
/// together, for k = 0..8. The sign and exponent bytes of quantised, slowly changing values
/// then repeat, and LZ4 packs them: units.parquet 3.6x smaller (benches/README.md). The
/// definition levels before the values (V1: a 4-byte length, then the levels) stay. `false`
/// (the page left as it was) where the layout is not the expected one. `plain`: the page's
/// values, where the caller holds them, read instead of a copy of the page's.
fn byte_stream_split(buffer: &mut [u8], optional: bool, plain: Option<&[f64]>) -> bool {
    let start = if optional {
        match buffer.get(..4) {
            Some(l) => 4 + u32::from_le_bytes(l.try_into().expect("4 bytes")) as usize,
            None => return false,
        }
    } else {
        0
    };
    let Some(values) = buffer.get_mut(start..) else {
        return false;
    };
    if values.len() % 8 != 0 {
        return false;
    }
    match plain {
        // PLAIN is little-endian: the values' own bytes where the host's are too
        Some(p) if cfg!(target_endian = "little") && p.len() * 8 == values.len() => {
            split_streams(bytemuck::cast_slice(p), values)
        }
        _ => {
            let plain = values.to_vec();
            split_streams(&plain, values);
        }
    }
    true
}

/// Byte `k` of value `i` of `plain` (8-byte values) to `out[k * n + i]`: sixteen values at a
/// time by SSE2 on x86-64 ([`columns_of_16x8`](crate::byte_transpose::columns_of_16x8)),
/// eight at a time as an 8 x 8 byte transpose in registers ([`transpose_8x8`], MF4's too)
/// elsewhere and for the values left, each stream written
/// eight or sixteen bytes at once (a byte at a time was most of the float pages' statistics
/// pass).
fn split_streams(plain: &[u8], out: &mut [u8]) {
    let out = &mut out[..plain.len() / 8 * 8];
    // SAFETY: `out` holds the bytes of every whole value of `plain`.
    unsafe { split_streams_into(plain, out.as_mut_ptr()) }
}

/// The byte streams of `values` ([`split_streams`]) appended to `out`, written once into its
/// spare room (not zeroed first: a float page's values were a memset and a copy).
fn append_split_streams(values: &[f64], out: &mut Vec<u8>) {
    let plain: &[u8] = bytemuck::cast_slice(values);
    let start = out.len();
    out.reserve(plain.len());
    // SAFETY: the room reserved holds `plain.len()` bytes past `start`, and
    // `split_streams_into` writes every one of them (`plain` is whole values).
    unsafe {
        split_streams_into(plain, out.as_mut_ptr().add(start));
        out.set_len(start + plain.len());
    }
}

/// [`split_streams`] into `out`, by pointer: each stream's run written where it goes with no
/// check of its own (a check and a slice for each 16-byte run were half the work:
/// benches/README.md).
///
/// # Safety
/// `out` is valid for writes of the `plain.len() / 8 * 8` bytes of `plain`'s whole values.
#[inline(always)]
unsafe fn split_streams_into(plain: &[u8], out: *mut u8) {
    let n = plain.len() / 8;
    let mut i = 0;
    #[cfg(target_arch = "x86_64")]
    while i + 16 <= n {
        let block = &plain[8 * i..8 * i + 128];
        let rows = std::array::from_fn(|p| block[16 * p..16 * p + 16].try_into().expect("16"));
        for (k, stream) in crate::byte_transpose::columns_of_16x8(rows)
            .iter()
            .enumerate()
        {
            // SAFETY: k * n + i + 16 <= 8 * n: within `out` (the contract).
            unsafe {
                out.add(k * n + i)
                    .cast::<[u8; 16]>()
                    .write_unaligned(*stream)
            };
        }
        i += 16;
    }
    while i + 8 <= n {
        let block = &plain[8 * i..8 * i + 64];
        let x = transpose_8x8(std::array::from_fn(|r| {
            u64::from_le_bytes(block[8 * r..8 * r + 8].try_into().expect("8 bytes"))
        }));
        for (k, row) in x.iter().enumerate() {
            // SAFETY: k * n + i + 8 <= 8 * n.
            unsafe {
                out.add(k * n + i)
                    .cast::<[u8; 8]>()
                    .write_unaligned(row.to_le_bytes())
            };
        }
        i += 8;
    }
    for i in i..n {
        for k in 0..8 {
            // SAFETY: k * n + i < 8 * n.
            unsafe { out.add(k * n + i).write(plain[8 * i + k]) };
        }
    }
}

/// Statistics of a float page as the Parquet format asks for them.
#[derive(Debug, PartialEq)]
pub(crate) struct FloatStatistics {
    pub nulls: usize,
    /// Over the valid, non-NaN values: NaN is never written into min/max, a zero minimum is
    /// written as -0.0 and a zero maximum as +0.0; `None` when no such value.
    pub min_max: Option<(f64, f64)>,
}

pub(crate) fn f64_statistics(values: &[f64], validity: Option<&Bitmap>) -> FloatStatistics {
    // Eight independent lanes so the loop vectorises. A comparison with NaN is false, so NaN
    // never replaces a bound, and the select compiles to plain minpd/maxpd.
    let lower = |bound: &mut f64, v: f64| *bound = if v < *bound { v } else { *bound };
    let upper = |bound: &mut f64, v: f64| *bound = if v > *bound { v } else { *bound };
    const LANES: usize = 8;
    let (mut lo, mut hi) = ([f64::INFINITY; LANES], [f64::NEG_INFINITY; LANES]);
    let nulls = validity.map_or(0, |v| v.unset_bits());
    match validity.filter(|_| nulls > 0) {
        None => {
            let chunks = values.chunks_exact(LANES);
            let rest = chunks.remainder();
            for c in chunks {
                for k in 0..LANES {
                    lower(&mut lo[k], c[k]);
                    upper(&mut hi[k], c[k]);
                }
            }
            for &v in rest {
                lower(&mut lo[0], v);
                upper(&mut hi[0], v);
            }
        }
        Some(valid) => {
            // A null read as NaN, which never replaces a bound: 64 rows a validity word,
            // without a branch a row.
            let mut bound = |word: u64, values: &[f64]| {
                for (k, &v) in values.iter().enumerate() {
                    let v = if word >> k & 1 == 1 { v } else { f64::NAN };
                    lower(&mut lo[k % LANES], v);
                    upper(&mut hi[k % LANES], v);
                }
            };
            let words = valid.chunks::<u64>();
            let rest = words.remainder();
            let mut chunks = values.chunks_exact(64);
            for (word, c) in words.zip(&mut chunks) {
                bound(word, c);
            }
            bound(rest, chunks.remainder());
        }
    }
    let min = lo.iter().copied().fold(f64::INFINITY, f64::min);
    let max = hi.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let min_max = (min <= max).then(|| {
        let min = if min == 0.0 { -0.0 } else { min };
        let max = if max == 0.0 { 0.0 } else { max };
        (min, max)
    });
    FloatStatistics { nulls, min_max }
}

#[cfg(test)]
mod tests {
    use super::*;
    use polars_parquet::parquet::statistics::Statistics;

    fn stats(values: &[f64], valid: Option<&[bool]>) -> FloatStatistics {
        let bitmap = valid.map(|v| Bitmap::from_iter(v.iter().copied()));
        f64_statistics(values, bitmap.as_ref())
    }

    fn bits(m: Option<(f64, f64)>) -> Option<(u64, u64)> {
        m.map(|(a, b)| (a.to_bits(), b.to_bits()))
    }

    /// `df` written as row groups of `groups` rows in turn, by a table `set` up, as bytes.
    fn written(
        df: &DataFrame,
        groups: &[usize],
        set: impl Fn(&mut ParquetTable<&mut Vec<u8>>),
    ) -> Vec<u8> {
        let mut out = Vec::new();
        let mut t = ParquetTable::create(&mut out, df.schema()).unwrap();
        set(&mut t);
        let mut at = 0;
        for &rows in groups {
            t.write(&df.slice(at as i64, rows)).unwrap();
            at += rows;
        }
        assert_eq!(at, df.height(), "the groups cover the frame");
        t.finish().unwrap();
        out
    }

    /// The file `bytes`, read back, is `df` (nulls where it has them); its path, in `dir`.
    fn reads_back(dir: &tempfile::TempDir, bytes: &[u8], df: &DataFrame) -> std::path::PathBuf {
        let path = dir.path().join("t.parquet");
        std::fs::write(&path, bytes).unwrap();
        assert!(crate::read_table(&path).unwrap().equals_missing(df));
        path
    }

    #[test]
    fn float_statistics_follow_the_parquet_rules() {
        let nan = f64::NAN;
        assert_eq!(stats(&[3.0, -1.0, 2.0], None).min_max, Some((-1.0, 3.0)));
        // NaN is never a bound; all NaN or nothing gives no bounds
        assert_eq!(
            stats(&[nan, 1.0, nan, -2.0], None).min_max,
            Some((-2.0, 1.0))
        );
        assert_eq!(stats(&[nan, nan], None).min_max, None);
        assert_eq!(stats(&[], None).min_max, None);
        // a zero minimum is -0.0, a zero maximum +0.0
        assert_eq!(
            bits(stats(&[0.0, 0.0], None).min_max),
            bits(Some((-0.0, 0.0)))
        );
        assert_eq!(
            bits(stats(&[-0.0, -0.0], None).min_max),
            bits(Some((-0.0, 0.0)))
        );
        // null slots hold whatever the buffer has: they are not values
        let s = stats(&[100.0, 1.0, 2.0, -50.0], Some(&[false, true, true, false]));
        assert_eq!((s.nulls, s.min_max), (2, Some((1.0, 2.0))));
        let s = stats(&[1.0, 2.0], Some(&[false, false]));
        assert_eq!((s.nulls, s.min_max), (2, None));
        let inf = stats(&[f64::INFINITY, -7.0, f64::NEG_INFINITY], None);
        assert_eq!(inf.min_max, Some((f64::NEG_INFINITY, f64::INFINITY)));
        // every lane and the remainder: against a plain loop
        let v: Vec<f64> = (0..1003)
            .map(|k| ((k * 7919) % 1009) as f64 - 500.0)
            .collect();
        let (lo, hi) = v
            .iter()
            .fold((f64::MAX, f64::MIN), |(a, b), &x| (a.min(x), b.max(x)));
        assert_eq!(stats(&v, None).min_max, Some((lo, hi)));
        let mut tail = v.clone();
        tail.push(-9999.0);
        assert_eq!(stats(&tail, None).min_max, Some((-9999.0, hi)));
        // with nulls, across validity words and a bitmap sliced off its byte boundary (a
        // page's rows of a column), against a plain loop over the valid values
        let valid: Vec<bool> = (0..1003).map(|k| (k * 31) % 11 > 2).collect();
        let bitmap = Bitmap::from_iter(valid.iter().copied());
        for (at, len) in [(0, 1003), (5, 998), (13, 64), (64, 129), (3, 0), (70, 1)] {
            let v = &v[at..at + len];
            let ok = &valid[at..at + len];
            let want = v.iter().zip(ok).filter(|(_, &ok)| ok).fold(
                None,
                |b: Option<(f64, f64)>, (&x, _)| {
                    Some(b.map_or((x, x), |(a, b)| (a.min(x), b.max(x))))
                },
            );
            let sliced = bitmap.clone().sliced(at, len);
            let got = f64_statistics(v, Some(&sliced));
            assert_eq!(got.nulls, ok.iter().filter(|&&o| !o).count(), "{at} {len}");
            assert_eq!(got.min_max, want, "{at} {len}");
        }
    }

    #[test]
    fn float_pages_carry_the_statistics_of_their_own_rows() {
        // 300,000 rising values with every 7th null: ~2.4 MB, so polars cuts several 1 MB
        // pages, and each page's bounds are the first and last valid value of its rows.
        let n = 300_000usize;
        let values: Vec<f64> = (0..n).map(|k| k as f64 * 0.5).collect();
        let valid: Vec<bool> = (0..n).map(|k| k % 7 != 3).collect();
        let array = PrimitiveArray::<f64>::new(
            ArrowDataType::Float64,
            values.clone().into(),
            Some(Bitmap::from_iter(valid.iter().copied())),
        );
        let schema = Schema::from_iter([Field::new("x".into(), DataType::Float64)]);
        let dir = tempfile::tempdir().unwrap();
        let table = ParquetTable::create(
            table_file(File::create(dir.path().join("t.parquet")).unwrap()),
            &schema,
        )
        .unwrap();
        let chunks = table
            .coding
            .column_chunks(
                Box::new(array),
                table.fields[0].clone(),
                &table.encodings[0],
            )
            .unwrap();
        assert_eq!(chunks.len(), 1);
        let (mut offset, mut pages) = (0usize, 0);
        for pages_of in &chunks {
            for page in pages_of {
                let CompressedPage::Data(d) = page else {
                    continue;
                };
                let rows = d.num_rows().unwrap();
                let range = offset..offset + rows;
                let first = range.clone().find(|&k| valid[k]).unwrap();
                let last = range.clone().rev().find(|&k| valid[k]).unwrap();
                let nulls = range.filter(|&k| !valid[k]).count() as i64;
                let Some(Ok(Statistics::Double(s))) = d.statistics() else {
                    panic!("page at row {offset} has no f64 statistics")
                };
                assert_eq!(
                    (s.min_value, s.max_value, s.null_count),
                    (Some(values[first]), Some(values[last]), Some(nulls)),
                    "page at row {offset}"
                );
                offset += rows;
                pages += 1;
            }
        }
        assert_eq!(offset, n);
        assert!(pages >= 2, "{pages} page(s): the test needs several");
    }

    #[test]
    fn dictionary_columns_coded_here_are_the_bytes_polars_writes() {
        // A frames-like row group: 29-bit and 11-bit ids, bus names (one past an inline
        // view's 12 bytes), 8- and 32-byte payloads with repeats, and a column too distinct
        // for a dictionary; three row groups, the last past one page of keys (polars cuts
        // them at 209,715 rows).
        let n = 300_000;
        let ids: Vec<u32> = (0..n)
            .map(|k| [0x0D00_0000, 0x2bc, 0x600, 0x1fff_fff0][k % 4 + k % 3 & 3])
            .collect();
        let buses: Vec<&str> = (0..n)
            .map(|k| ["can0", "can1", "guidance_front_bus"][(k / 5) % 3])
            .collect();
        let pay: Vec<Vec<u8>> = (0..n)
            .map(|k| vec![(k % 97) as u8; if k % 5 == 0 { 32 } else { 8 }])
            .collect();
        let pay: Vec<&[u8]> = pay.iter().map(Vec::as_slice).collect();
        let distinct: Vec<u32> = (0..n as u32)
            .map(|k| k.wrapping_mul(2_654_435_761))
            .collect();
        // Integers whose span polars bitmaps (its sorted dictionary, made here): lengths,
        // 11-bit ids, signed values, counts; and signed ones too wide for it (left to polars).
        let dlc: Vec<u8> = (0..n)
            .map(|k| [8u8, 8, 64, 3, 0][(k % 5 + k % 2) % 5])
            .collect();
        let std_ids: Vec<u32> = (0..n).map(|k| [0x7ff, 0x100, 0x2bc][k % 3]).collect();
        let offsets: Vec<i32> = (0..n).map(|k| (k % 1000) as i32 * 60 - 30_000).collect();
        let wide: Vec<i32> = (0..n).map(|k| (k % 1000) as i32 * 70 - 30_000).collect();
        let counts: Vec<u16> = (0..n).map(|k| (k / 1000) as u16).collect();
        let df = DataFrame::new(
            n,
            vec![
                Column::new("id".into(), &ids),
                Column::new("bus".into(), &buses),
                Column::new("data".into(), &pay),
                Column::new("hash".into(), &distinct),
                Column::new("dlc".into(), &dlc),
                Column::new("std_id".into(), &std_ids),
                Column::new("offsets".into(), &offsets),
                Column::new("wide".into(), &wide),
                Column::new("counts".into(), &counts),
            ],
        )
        .unwrap();
        let write = |fast: bool, fast_keys: bool| {
            written(&df, &[40_000, 30_000, n - 70_000], |t| {
                t.coding.fast_dictionary = fast;
                t.coding.fast_keys = fast_keys;
            })
        };
        // Ids, bus names and payloads coded here, the fourth too distinct for a dictionary
        // (plain without polars' estimate): the comparison is of both paths.
        let table = ParquetTable::create(Vec::new(), df.schema()).unwrap();
        for (i, c) in df.columns().iter().enumerate() {
            let array = c
                .as_materialized_series()
                .to_arrow(0, CompatLevel::newest());
            assert_eq!(
                table.encodings[i],
                [Encoding::RleDictionary],
                "{}",
                c.name()
            );
            let coded = dictionary_of(&*array);
            match c.name().as_str() {
                "hash" => assert!(matches!(coded, Coded::Plain)),
                "wide" => assert!(matches!(coded, Coded::Polars)),
                name => assert!(matches!(coded, Coded::Dictionary(_)), "{name}"),
            }
        }
        let (ours, polars) = (write(true, true), write(false, false));
        assert_eq!(ours.len(), polars.len());
        assert!(ours == polars, "the files differ");
        // the keys alone: polars' encoder of the same dictionaries
        assert!(write(true, false) == ours, "the keys' pages differ");
        reads_back(&tempfile::tempdir().unwrap(), &ours, &df);
        // Small integers too distinct for a dictionary (past polars' 16 lengths and three
        // quarters of the rows): polars' own, plain.
        let few: Vec<u8> = (0..22).map(|k| k % 20).collect();
        let few = DataFrame::new(22, vec![Column::new("dlc".into(), &few)]).unwrap();
        let array = few.columns()[0]
            .as_materialized_series()
            .to_arrow(0, CompatLevel::newest());
        assert!(matches!(dictionary_of(&*array), Coded::Polars));
        let write = |fast: bool| written(&few, &[22], |t| t.coding.fast_dictionary = fast);
        assert!(write(true) == write(false), "the small file differs");
    }

    #[test]
    fn delta_packed_columns_are_the_bytes_polars_writes() {
        // Times in ns (monotone, with jitter and a step back), line numbers, values spanning
        // all of i64 and of u64, one constant column: row groups of 0, 1, 2, 256 (255 deltas,
        // a short block) and 257 rows (one whole block), and one of 300,000 rows, which polars
        // cuts into several pages, each ending in a short block after whole ones.
        let n = 300_000 + 516;
        let mut x = 0x9E37_79B9_7F4A_7C15u64;
        let mut next = || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            x
        };
        let mut t = 1_700_000_000_000_000_000i64;
        let t_ns: Vec<i64> = (0..n)
            .map(|k| {
                t += 1_000_000 + (next() % 5_000) as i64
                    - if k % 1000 == 999 { 3_000_000 } else { 0 };
                t
            })
            .collect();
        let line: Vec<u64> = (1..=n as u64).collect();
        let wild: Vec<i64> = (0..n)
            .map(|k| match k % 7 {
                0 => i64::MIN,
                1 => i64::MAX,
                _ => next() as i64,
            })
            .collect();
        let big: Vec<u64> = (0..n)
            .map(|k| if k % 3 == 0 { u64::MAX } else { next() })
            .collect();
        let same = vec![42i64; n];
        let df = DataFrame::new(
            n,
            vec![
                Column::new("t_ns".into(), &t_ns),
                Column::new("line".into(), &line),
                Column::new("wild".into(), &wild),
                Column::new("big".into(), &big),
                Column::new("same".into(), &same),
            ],
        )
        .unwrap();
        let groups = [0, 1, 2, 256, 257, 300_000];
        let write = |fast: bool, own: bool| {
            written(&df, &groups, |t| {
                t.coding.fast_delta = fast;
                t.coding.own_pages = own;
            })
        };
        // Made from the values, rewritten from polars' plain pages, and polars' own encoder.
        let (ours, rewritten, polars) =
            (write(true, true), write(true, false), write(false, false));
        assert!(ours == polars, "the files differ");
        assert!(rewritten == polars, "the rewritten pages differ");
        let dir = tempfile::tempdir().unwrap();
        let path = reads_back(&dir, &ours, &df);
        let meta =
            polars_parquet::read::read_metadata(&mut std::fs::File::open(&path).unwrap()).unwrap();
        let last = meta.row_groups.last().unwrap();
        assert_eq!(last.num_rows(), 300_000);
    }

    #[test]
    fn float_and_integer_pages_made_here_are_the_rewritten_plain_pages() {
        // f64 columns required, optional without a null, optional with nulls (scattered, a
        // page's worth in a run, all of a small row group) and with a validity of every bit
        // set, with NaN, signed zeros and infinities; row groups of 0, 1, 2, 17 rows and one of 300,000
        // (several pages); the same for 64-bit integers with every bit of validity set.
        // Built from the values here and rewritten from polars' plain pages, the same bytes.
        let n = 300_000 + 20;
        let special = [f64::NAN, -0.0, 0.0, f64::INFINITY, f64::NEG_INFINITY];
        let a: Vec<f64> = (0..n)
            .map(|k| match k % 97 {
                0..=4 => special[k % 97],
                _ => 20.0 + (k as f64 * 0.001).sin(),
            })
            .collect();
        let b: Vec<Option<f64>> = (0..n).map(|k| Some(k as f64 * 0.25 - 9.0)).collect();
        let c: Vec<Option<f64>> = (0..n)
            .map(|k| {
                let null = k % 7 == 3 || (3..20).contains(&k) || (150_000..290_000).contains(&k);
                (!null).then_some(a[k] * 3.0)
            })
            .collect();
        let all_set = Bitmap::from_iter(std::iter::repeat_n(true, n));
        let d = PrimitiveArray::<f64>::new(
            ArrowDataType::Float64,
            a.iter().map(|x| x * 0.5).collect::<Vec<_>>().into(),
            Some(all_set.clone()),
        );
        let e = PrimitiveArray::<i64>::new(
            ArrowDataType::Int64,
            (0..n as i64)
                .map(|k| k * 1_000_003 - 7)
                .collect::<Vec<_>>()
                .into(),
            Some(all_set.clone()),
        );
        let f = PrimitiveArray::<u64>::new(
            ArrowDataType::UInt64,
            (0..n as u64)
                .map(|k| u64::MAX - 3 * k)
                .collect::<Vec<_>>()
                .into(),
            Some(all_set),
        );
        let series = |name: &str, array: Box<dyn Array>| -> Column {
            Series::from_arrow(name.into(), array).unwrap().into()
        };
        let df = DataFrame::new(
            n,
            vec![
                Column::new("a".into(), &a),
                Column::new("b".into(), &b),
                Column::new("c".into(), &c),
                series("d", Box::new(d)),
                series("e", Box::new(e)),
                series("f", Box::new(f)),
            ],
        )
        .unwrap();
        let groups = [0, 1, 2, 17, 300_000];
        let write = |own: bool| written(&df, &groups, |t| t.coding.own_pages = own);
        let (ours, rewritten) = (write(true), write(false));
        assert_eq!(ours.len(), rewritten.len());
        assert!(ours == rewritten, "the files differ");
        let dir = tempfile::tempdir().unwrap();
        let path = reads_back(&dir, &ours, &df);
        let meta =
            polars_parquet::read::read_metadata(&mut std::fs::File::open(&path).unwrap()).unwrap();
        // 2.4 MB of each column in the last row group: polars cuts it into three pages
        let rows: Vec<usize> = meta.row_groups.iter().map(|g| g.num_rows()).collect();
        assert_eq!(rows, groups);
        // Arrays as they are handed to the encoder, every bit of validity set, of 8 rows or
        // fewer (one literal run of levels, were they bit-packed) and more: the pages of both
        // routes alike.
        let schema = Schema::from_iter([
            Field::new("x".into(), DataType::Float64),
            Field::new("i".into(), DataType::Int64),
            Field::new("u".into(), DataType::UInt64),
        ]);
        let table = ParquetTable::create(Vec::new(), &schema).unwrap();
        for rows in [1, 5, 8, 9, 300] {
            let valid = Some(Bitmap::from_iter(std::iter::repeat_n(true, rows)));
            let arrays: [Box<dyn Array>; 3] = [
                Box::new(PrimitiveArray::<f64>::new(
                    ArrowDataType::Float64,
                    (0..rows).map(|k| k as f64 - 2.5).collect::<Vec<_>>().into(),
                    valid.clone(),
                )),
                Box::new(PrimitiveArray::<i64>::new(
                    ArrowDataType::Int64,
                    (0..rows as i64)
                        .map(|k| 5 - 3 * k)
                        .collect::<Vec<_>>()
                        .into(),
                    valid.clone(),
                )),
                Box::new(PrimitiveArray::<u64>::new(
                    ArrowDataType::UInt64,
                    (0..rows as u64)
                        .map(|k| u64::MAX - k)
                        .collect::<Vec<_>>()
                        .into(),
                    valid,
                )),
            ];
            for (k, array) in arrays.into_iter().enumerate() {
                let pages = |own: bool| {
                    let coding = ColumnCoding {
                        own_pages: own,
                        ..table.coding
                    };
                    let chunks = coding
                        .column_chunks(array.clone(), table.fields[k].clone(), &table.encodings[k])
                        .unwrap();
                    format!("{chunks:?}")
                };
                assert_eq!(pages(true), pages(false), "column {k}, {rows} rows");
            }
        }
        // Required fields (no levels), and pages of 64 KiB (7,281 values each): alike; a null
        // in a required field is polars' error either way.
        let required = |dtype: ArrowDataType| {
            let f = polars_arrow::datatypes::Field::new("r".into(), dtype, false);
            polars_parquet::arrow::write::to_parquet_type(&f).unwrap()
        };
        let n = 100_000;
        let x: Vec<f64> = (0..n).map(|k| (k as f64 * 0.37).cos() * 1e3).collect();
        let i: Vec<i64> = (0..n as i64).map(|k| k * k - 40_000).collect();
        let some_null = Some(Bitmap::from_iter((0..n).map(|k| k % 11 != 4)));
        let cases: [(Box<dyn Array>, ArrowDataType, Encoding); 4] = [
            (
                Box::new(PrimitiveArray::<f64>::from_vec(x.clone())),
                ArrowDataType::Float64,
                Encoding::Plain,
            ),
            (
                Box::new(PrimitiveArray::<f64>::new(
                    ArrowDataType::Float64,
                    x.into(),
                    some_null,
                )),
                ArrowDataType::Float64,
                Encoding::Plain,
            ),
            (
                Box::new(PrimitiveArray::<i64>::from_vec(i.clone())),
                ArrowDataType::Int64,
                Encoding::DeltaBinaryPacked,
            ),
            (
                Box::new(PrimitiveArray::<u64>::from_vec(
                    i.iter().map(|&v| v as u64).collect(),
                )),
                ArrowDataType::UInt64,
                Encoding::DeltaBinaryPacked,
            ),
        ];
        for (k, (array, dtype, encoding)) in cases.into_iter().enumerate() {
            for page_size in [None, Some(1 << 16)] {
                let pages = |own: bool| {
                    let mut coding = ColumnCoding {
                        own_pages: own,
                        ..table.coding
                    };
                    coding.options.data_page_size = page_size;
                    coding
                        .column_chunks(array.clone(), required(dtype.clone()), &[encoding])
                        .map(|chunks| {
                            let pages = chunks.iter().map(Vec::len).sum::<usize>();
                            (pages, format!("{chunks:?}"))
                        })
                        .map_err(|e| e.to_string())
                };
                let (ours, rewritten) = (pages(true), pages(false));
                assert_eq!(ours, rewritten, "case {k}, pages of {page_size:?} bytes");
                if k == 1 {
                    assert!(ours.is_err(), "a null in a required field: {ours:?}");
                } else if page_size.is_some() {
                    assert!(ours.unwrap().0 >= 13, "case {k}: several 64 KiB pages");
                }
            }
        }
    }

    #[test]
    fn boolean_pages_from_the_bitmap_are_polars_bytes() {
        // Flags all set, none set, in runs and scattered, and one with nulls (left to
        // polars); row groups off the 8- and 64-bit blocks, sliced at odd offsets, and one
        // past polars' one-page limit.
        let n = POLARS_BOOLEAN_PAGE_ROWS + 4099;
        let mut state = 0x9E37_79B9_7F4A_7C15u64;
        let mut coin = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state & 1 == 1
        };
        let scattered: Vec<bool> = (0..n).map(|_| coin()).collect();
        let runs: Vec<bool> = (0..n).map(|k| (k / 37) % 3 == 0).collect();
        let with_nulls: Vec<Option<bool>> = (0..n)
            .map(|k| (k % 11 != 4).then_some(k % 2 == 0))
            .collect();
        let df = DataFrame::new(
            n,
            vec![
                Column::new("all".into(), vec![true; n]),
                Column::new("none".into(), vec![false; n]),
                Column::new("runs".into(), &runs),
                Column::new("scattered".into(), &scattered),
                Column::new("nulls".into(), &with_nulls),
            ],
        )
        .unwrap();
        let small = [0, 1, 7, 8, 9, 63, 64, 65, 1000, 3];
        let mut groups = small.to_vec();
        groups.push(n - small.iter().sum::<usize>());
        let write = |fast: bool| written(&df, &groups, |t| t.coding.fast_boolean = fast);
        let (ours, polars) = (write(true), write(false));
        assert!(ours == polars, "the files differ");
        reads_back(&tempfile::tempdir().unwrap(), &ours, &df);
        // The copy is what made the pages above (not polars' encoder every time).
        let options = ParquetTable::create(Vec::new(), df.schema())
            .unwrap()
            .coding
            .options;
        let field = polars_parquet::write::to_parquet_type(&polars_arrow::datatypes::Field::new(
            "f".into(),
            ArrowDataType::Boolean,
            true,
        ))
        .unwrap();
        let page = |values: &[Option<bool>]| {
            let array = BooleanArray::from(values.to_vec());
            plain_boolean_page(&array, &field, true, options).unwrap()
        };
        assert!(page(&[Some(true), Some(false), Some(true)]).is_some());
        assert!(page(&[Some(true), None]).is_none());
        assert!(page(&[]).is_none());
    }

    #[test]
    fn a_row_group_encoded_on_two_threads_is_the_bytes_of_one() {
        // A frames-like table: floats, times, ids, names, flags, payloads; row groups above
        // and below the two-thread threshold.
        let n = 50_000usize;
        let t_s: Vec<f64> = (0..n).map(|k| k as f64 * 1e-3).collect();
        let t_ns: Vec<i64> = (0..n as i64)
            .map(|k| 1_700_000_000_000_000_000 + k * 997)
            .collect();
        let ids: Vec<u32> = (0..n).map(|k| [0x0D00_0000, 0x2bc, 0x600][k % 3]).collect();
        let buses: Vec<&str> = (0..n).map(|k| ["can0", "can1"][(k / 7) % 2]).collect();
        let flags: Vec<bool> = (0..n).map(|k| k % 5 == 0).collect();
        let pay: Vec<Vec<u8>> = (0..n).map(|k| vec![(k % 251) as u8; 8 + k % 3]).collect();
        let pay: Vec<&[u8]> = pay.iter().map(Vec::as_slice).collect();
        let df = DataFrame::new(
            n,
            vec![
                Column::new("t_s".into(), &t_s),
                Column::new("t_ns".into(), &t_ns),
                Column::new("id".into(), &ids),
                Column::new("bus".into(), &buses),
                Column::new("fd".into(), &flags),
                Column::new("data".into(), &pay),
            ],
        )
        .unwrap();
        let write = |threads_from: u64| {
            written(&df, &[40_000, 5_000, n - 45_000], |t| {
                t.two_threads_from_rows = threads_from;
                // the helper's half encoded by the helper, not taken back
                t.coding.wait_for_helper = true;
            })
        };
        let (two, one) = (write(8192), write(u64::MAX));
        assert!(two == one, "the files differ");
        reads_back(&tempfile::tempdir().unwrap(), &two, &df);
    }

    #[test]
    fn a_scalar_string_column_is_the_bytes_of_its_rows() {
        // A message table of one bus (its bus column scalar, as `coded_str_column` makes it),
        // beside the same table with the column's rows materialised, and both beside polars'
        // own dictionary: the same file whatever the row groups (one, several, one past a
        // page of keys), in one chunk or several, and where every column is scalar.
        let n = 250_000;
        let t_s: Vec<f64> = (0..n).map(|k| k as f64 * 1e-3).collect();
        let gap: Vec<f64> = (0..n).map(|k| 10.0 + (k as f64 * 1e-4).sin()).collect();
        for bus in ["can0", "guidance_front_bus"] {
            let scalar = Column::new_scalar(
                "bus".into(),
                Scalar::new(DataType::String, AnyValue::StringOwned(bus.into())),
                n,
            );
            let rows = Column::new("bus".into(), vec![bus; n]);
            let table = |bus: &Column| {
                let cols = vec![
                    Column::new("t_s".into(), &t_s),
                    bus.clone(),
                    Column::new("gap".into(), &gap),
                ];
                DataFrame::new(n, cols).unwrap()
            };
            let (with_scalar, with_rows) = (table(&scalar), table(&rows));
            assert!(with_scalar.columns()[1].as_scalar_column().is_some());
            // Two chunks, so a row group each (the row groups then differ from one chunk's).
            let chunked = |df: &DataFrame| {
                let mut c = df.slice(0, 100_000);
                c.vstack_mut(&df.slice(100_000, n - 100_000)).unwrap();
                assert_eq!(c.columns()[0].n_chunks(), 2);
                c
            };
            let (chunked_scalar, chunked_rows) = (chunked(&with_scalar), chunked(&with_rows));
            for groups in [&[n][..], &[40_000, 30_000, n - 70_000]] {
                let ours = written(&with_scalar, groups, |_| {});
                assert!(
                    ours == written(&with_rows, groups, |_| {}),
                    "{bus} {groups:?}"
                );
                let polars = written(&with_rows, groups, |t| {
                    t.coding.fast_dictionary = false;
                    t.coding.fast_keys = false;
                });
                assert!(ours == polars, "{bus} {groups:?}: polars' own bytes");
                assert!(
                    written(&chunked_scalar, groups, |_| {})
                        == written(&chunked_rows, groups, |_| {}),
                    "{bus} {groups:?} chunked"
                );
                reads_back(&tempfile::tempdir().unwrap(), &ours, &with_rows);
            }
            // Every column scalar: the row count comes from the frame's height.
            let only = DataFrame::new(n, vec![scalar.clone()]).unwrap();
            let only_rows = DataFrame::new(n, vec![rows.clone()]).unwrap();
            let ours = written(&only, &[n - 1, 1], |_| {});
            assert!(
                ours == written(&only_rows, &[n - 1, 1], |_| {}),
                "{bus} alone"
            );
            reads_back(&tempfile::tempdir().unwrap(), &ours, &only_rows);
        }
    }

    #[test]
    fn lz4_pages_compressed_here_are_the_bytes_polars_writes() {
        // Every kind of page the tables write: dictionary pages and their keys, delta-packed
        // and byte-stream-split values, booleans from the bitmap, optional columns with their
        // levels (nulls in some), a float column past one page; an empty row group and row
        // groups of one row and of many.
        let n = 150_000usize;
        let mut x = 0x9E37_79B9_7F4A_7C15u64;
        let mut noise = move || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            x
        };
        let t_s: Vec<f64> = (0..n).map(|k| k as f64 * 1e-3).collect();
        let gap: Vec<f64> = (0..n).map(|_| (noise() % 10_000) as f64 * 1e-3).collect();
        let t_ns: Vec<i64> = (0..n as i64).map(|k| k * 1_000_003).collect();
        let ids: Vec<u32> = (0..n).map(|k| [0x0D00_0000, 0x2bc][k % 2]).collect();
        let buses: Vec<&str> = (0..n).map(|k| ["can0", "can1"][(k / 7) % 2]).collect();
        let labels: Vec<Option<&str>> = (0..n)
            .map(|k| (k % 13 != 0).then_some(["Ready", "Levitating"][k % 2]))
            .collect();
        let flags: Vec<bool> = (0..n).map(|k| k % 5 == 0).collect();
        let counts: Vec<Option<u64>> = (0..n).map(|k| (k % 9 != 1).then_some(noise())).collect();
        let pay: Vec<Vec<u8>> = (0..n)
            .map(|k| noise().to_le_bytes()[..1 + k % 8].to_vec())
            .collect();
        let pay: Vec<&[u8]> = pay.iter().map(Vec::as_slice).collect();
        let df = DataFrame::new(
            n,
            vec![
                Column::new("t_s".into(), &t_s),
                Column::new("gap".into(), &gap),
                Column::new("t_ns".into(), &t_ns),
                Column::new("id".into(), &ids),
                Column::new("bus".into(), &buses),
                Column::new("label".into(), &labels),
                Column::new("fd".into(), &flags),
                Column::new("count".into(), &counts),
                Column::new("data".into(), &pay),
            ],
        )
        .unwrap();
        let groups = [0, 1, 4000, n - 4001];
        let write = |own: bool| written(&df, &groups, |t| t.coding.own_lz4 = own);
        let (ours, polars) = (write(true), write(false));
        assert_eq!(ours.len(), polars.len());
        assert!(ours == polars, "the files differ");
        reads_back(&tempfile::tempdir().unwrap(), &ours, &df);
    }

    #[test]
    fn byte_streams_are_each_values_bytes_in_order() {
        // Against the definition, byte by byte, for counts off the 8-value blocks.
        for n in [0usize, 1, 7, 8, 9, 63, 64, 65, 1001] {
            let plain: Vec<u8> = (0..8 * n).map(|k| (k * 131 % 251) as u8).collect();
            let mut out = vec![0u8; 8 * n];
            split_streams(&plain, &mut out);
            for i in 0..n {
                for k in 0..8 {
                    assert_eq!(
                        out[k * n + i],
                        plain[8 * i + k],
                        "n {n}, value {i}, byte {k}"
                    );
                }
            }
            // Appended after bytes already there, as a page's streams follow its levels.
            let values: Vec<f64> = plain
                .chunks_exact(8)
                .map(|c| f64::from_le_bytes(c.try_into().unwrap()))
                .collect();
            let mut page = vec![0xA5u8; 3];
            append_split_streams(&values, &mut page);
            assert_eq!(page[..3], [0xA5; 3], "n {n}");
            assert_eq!(page[3..], out[..], "n {n}");
        }
    }

    #[test]
    fn float_pages_are_byte_stream_split_and_read_back() {
        // A required and an optional f64 column, nulls in the second, across two pages' worth.
        let n = 3000;
        let a: Vec<f64> = (0..n).map(|k| 10.0 + (k as f64 * 0.01).sin()).collect();
        let b: Vec<Option<f64>> = (0..n)
            .map(|k| (k % 7 != 0).then_some(k as f64 * 0.25))
            .collect();
        let mut df = DataFrame::new(
            n,
            vec![Column::new("a".into(), &a), Column::new("b".into(), &b)],
        )
        .unwrap();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t.parquet");
        crate::write_table(&path, &mut df).unwrap();
        let back = crate::read_table(&path).unwrap();
        assert!(back.equals_missing(&df));
        // Smaller than the plain values: the sign/exponent byte streams repeat and LZ4 packs
        // them (plain, the 8 * (3000 + 2571) value bytes barely compress).
        let bytes = std::fs::metadata(&path).unwrap().len();
        assert!(bytes < 8 * (3000 + 2571) / 2, "{bytes} bytes");
        // Split from the column's own values where a page has no nulls: several pages of a
        // required column, and an optional one without a null, read back value for value.
        let n = 300_000;
        let c: Vec<f64> = (0..n).map(|k| k as f64 * 1e-3 - 7.5).collect();
        let d: Vec<Option<f64>> = (0..n).map(|k| Some((k as f64).sqrt())).collect();
        let mut df = DataFrame::new(
            n,
            vec![Column::new("c".into(), &c), Column::new("d".into(), &d)],
        )
        .unwrap();
        crate::write_table(&path, &mut df).unwrap();
        assert!(crate::read_table(&path).unwrap().equals_missing(&df));
    }
}

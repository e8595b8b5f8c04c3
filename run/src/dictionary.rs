//! Dictionary codes for the Parquet writer's dictionary-encoded columns.
//!
//! polars-parquet groups a column it cannot bitmap (strings, payloads, 29-bit CAN ids) with its
//! general cast to a dictionary: a value map probed for every row, a large share of an ingest's
//! CPU (benches/README.md). The columns of a run hold few distinct values per row group (a
//! handful of bus names, some tens of ids), so a cache of the previous value and a
//! multiplicative hash give the same dictionary, values in the order first seen as the cast
//! gives them, for a fraction of the cost: the same bytes wherever a dictionary is written.
//! A column with too many distinct values to be worth a dictionary (payloads of measurements
//! and counters) is written plain without polars' cardinality estimate; one with nulls is
//! left to polars.

use polars_arrow::array::{
    Array, BinaryViewArray, DictionaryArray, PrimitiveArray, Utf8ViewArray, View,
};
use polars_arrow::datatypes::{ArrowDataType, IntegerType, PhysicalType, PrimitiveType};
use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hash, Hasher};

/// Past this share of distinct values a dictionary is not worth it (polars' own rule).
const MAX_DISTINCT_SHARE: f64 = 0.75;
/// Rows after which a column nearly all distinct so far is written plain. Well past 4096:
/// a log that repeats every few thousand frames (a bench's, a replayed cycle) is still
/// all distinct at the first few thousand.
const EARLY_LOOK: usize = 16_384;

/// What a dictionary-encoded column becomes.
pub(crate) enum Coded {
    Dictionary(DictionaryArray<u32>),
    /// Too many distinct values, by an exact count (and an early look at the first rows),
    /// where polars would estimate: written plain, a valid file either way.
    Plain,
    /// Left to polars (nulls, a type not coded here, ids polars bitmaps).
    Polars,
}

/// The column's dictionary, or why it has none here.
pub(crate) fn dictionary_of(array: &dyn Array) -> Coded {
    if array.null_count() > 0 || array.is_empty() {
        return Coded::Polars;
    }
    let any = array.as_any();
    match array.dtype().to_physical_type() {
        PhysicalType::Primitive(PrimitiveType::UInt32) => {
            let Some(v) = any
                .downcast_ref::<PrimitiveArray<u32>>()
                .map(|a| a.values())
            else {
                return Coded::Polars;
            };
            // Ids whose span fits polars' bitmap (a sorted dictionary, already cheap) stay
            // with polars.
            let (lo, hi) = v
                .iter()
                .fold((u32::MAX, 0), |(lo, hi), &x| (lo.min(x), hi.max(x)));
            if hi - lo <= u32::from(u16::MAX) {
                return Coded::Polars;
            }
            coded(
                v.len(),
                |i| v[i],
                ArrowDataType::UInt32,
                |first| {
                    Box::new(PrimitiveArray::from_vec(
                        first.iter().map(|&i| v[i]).collect(),
                    ))
                },
            )
        }
        PhysicalType::Utf8View => match any.downcast_ref::<Utf8ViewArray>() {
            Some(a) => coded(
                a.len(),
                |i| view_key(a.views()[i], a.value(i).as_bytes()),
                ArrowDataType::Utf8View,
                |first| {
                    let dict: Vec<&str> = first.iter().map(|&i| a.value(i)).collect();
                    Box::new(Utf8ViewArray::from_slice_values(dict))
                },
            ),
            None => Coded::Polars,
        },
        PhysicalType::BinaryView => match any.downcast_ref::<BinaryViewArray>() {
            Some(a) => coded(
                a.len(),
                |i| view_key(a.views()[i], a.value(i)),
                ArrowDataType::BinaryView,
                |first| {
                    let dict: Vec<&[u8]> = first.iter().map(|&i| a.value(i)).collect();
                    Box::new(BinaryViewArray::from_slice_values(dict))
                },
            ),
            None => Coded::Polars,
        },
        _ => Coded::Polars,
    }
}

/// The rows' dictionary: their codes, and the values made by `values_of` from the row where
/// each first appears; plain when too distinct.
fn coded<K: Copy + Eq + Hash>(
    rows: usize,
    key_of: impl Fn(usize) -> K,
    values_type: ArrowDataType,
    values_of: impl FnOnce(&[usize]) -> Box<dyn Array>,
) -> Coded {
    let Some((keys, first)) = codes(rows, key_of) else {
        return Coded::Plain;
    };
    let dtype = ArrowDataType::Dictionary(IntegerType::UInt32, Box::new(values_type), false);
    let keys = PrimitiveArray::new(ArrowDataType::UInt32, keys.into(), None);
    match DictionaryArray::try_new(dtype, keys, values_of(&first)) {
        Ok(d) => Coded::Dictionary(d),
        Err(_) => Coded::Polars,
    }
}

/// A string or payload by what identifies it: an inline view (at most 12 bytes,
/// zero-padded) is its content; a longer one is keyed by its bytes.
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
enum ViewKey<'a> {
    Inline(u128),
    Bytes(&'a [u8]),
}

fn view_key(view: View, bytes: &[u8]) -> ViewKey<'_> {
    if view.is_inline() {
        ViewKey::Inline(view.as_u128())
    } else {
        ViewKey::Bytes(bytes)
    }
}

/// Each row's code, values numbered in the order first seen, and the row where each value
/// first appears; `None` when the rows are too distinct for a dictionary.
fn codes<K: Copy + Eq + Hash>(
    rows: usize,
    key_of: impl Fn(usize) -> K,
) -> Option<(Vec<u32>, Vec<usize>)> {
    let mut map: HashMap<K, u32, BuildHasherDefault<MixHasher>> = HashMap::default();
    let mut first = Vec::new();
    let mut keys = Vec::with_capacity(rows);
    let mut last: Option<(K, u32)> = None;
    let too_many =
        |seen: usize, of: usize| of > 128 && seen as f64 > MAX_DISTINCT_SHARE * of as f64;
    for i in 0..rows {
        let k = key_of(i);
        let code = match last {
            Some((lk, c)) if lk == k => c,
            _ => {
                let next = first.len() as u32;
                let c = *map.entry(k).or_insert_with(|| {
                    first.push(i);
                    next
                });
                last = Some((k, c));
                c
            }
        };
        keys.push(code);
        if i + 1 == EARLY_LOOK && too_many(first.len(), EARLY_LOOK) {
            return None;
        }
    }
    if too_many(first.len(), rows) {
        return None;
    }
    Some((keys, first))
}

/// A multiply-rotate hash (FxHash's), for keys that are ids and short byte strings: no
/// protection against chosen collisions is needed for a table's own values.
#[derive(Default)]
struct MixHasher(u64);

impl MixHasher {
    const K: u64 = 0xf135_7aea_2e62_a9c5;

    #[inline]
    fn add(&mut self, v: u64) {
        self.0 = (self.0.rotate_left(5) ^ v).wrapping_mul(Self::K);
    }
}

impl Hasher for MixHasher {
    fn write(&mut self, bytes: &[u8]) {
        let mut chunks = bytes.chunks_exact(8);
        for c in &mut chunks {
            self.add(u64::from_le_bytes(c.try_into().expect("8 bytes")));
        }
        let rest = chunks.remainder();
        if !rest.is_empty() {
            let mut b = [0u8; 8];
            b[..rest.len()].copy_from_slice(rest);
            self.add(u64::from_le_bytes(b));
        }
    }
    fn write_u8(&mut self, v: u8) {
        self.add(u64::from(v));
    }
    fn write_u32(&mut self, v: u32) {
        self.add(u64::from(v));
    }
    fn write_u64(&mut self, v: u64) {
        self.add(v);
    }
    fn write_u128(&mut self, v: u128) {
        self.add(v as u64);
        self.add((v >> 64) as u64);
    }
    fn write_usize(&mut self, v: usize) {
        self.add(v as u64);
    }
    fn finish(&self) -> u64 {
        // hashbrown takes its control byte from the top bits: fold the low ones up.
        self.0.rotate_left(26)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn coded(array: &dyn Array) -> DictionaryArray<u32> {
        match dictionary_of(array) {
            Coded::Dictionary(d) => d,
            Coded::Plain => panic!("written plain"),
            Coded::Polars => panic!("left to polars"),
        }
    }

    fn values_of<T: ?Sized, A: Array>(
        d: &DictionaryArray<u32>,
        value: impl Fn(&A, usize) -> &T,
    ) -> Vec<&T> {
        let v = d.values().as_any().downcast_ref::<A>().unwrap();
        d.keys()
            .values()
            .iter()
            .map(|&k| value(v, k as usize))
            .collect()
    }

    #[test]
    fn ids_get_codes_in_the_order_first_seen() {
        let ids = [
            0x0D00_0000u32,
            0x2bc,
            0x0D00_0000,
            0x600,
            0x2bc,
            0x1fff_ffff,
        ];
        let d = coded(&PrimitiveArray::<u32>::from_vec(ids.to_vec()));
        assert_eq!(d.keys().values().as_slice(), &[0, 1, 0, 2, 1, 3]);
        let v = d
            .values()
            .as_any()
            .downcast_ref::<PrimitiveArray<u32>>()
            .unwrap();
        let back: Vec<u32> = d
            .keys()
            .values()
            .iter()
            .map(|&k| v.value(k as usize))
            .collect();
        assert_eq!(back, ids);
        // a span polars bitmaps, or nulls: left to polars; all distinct: plain
        let small = PrimitiveArray::<u32>::from_vec(vec![5, 9, 5]);
        assert!(matches!(dictionary_of(&small), Coded::Polars));
        let nulls = PrimitiveArray::<u32>::from(vec![Some(0x0D00_0000), None, Some(1)]);
        assert!(matches!(dictionary_of(&nulls), Coded::Polars));
        let distinct: Vec<u32> = (0..1000).map(|k| k * 100_003).collect();
        let distinct = PrimitiveArray::<u32>::from_vec(distinct);
        assert!(matches!(dictionary_of(&distinct), Coded::Plain));
    }

    #[test]
    fn strings_and_payloads_short_and_long_keep_their_values() {
        // Names either side of the 12-byte inline view, in a pattern with repeats.
        let names = [
            "can0",
            "front_guidance_bus",
            "can1",
            "",
            "front_guidance_bus",
        ];
        let rows: Vec<&str> = (0..5000).map(|k| names[(k * 7 + k / 3) % 5]).collect();
        let d = coded(&Utf8ViewArray::from_slice_values(&rows));
        assert_eq!(d.values().len(), 4, "the repeated name is one value");
        assert_eq!(values_of(&d, Utf8ViewArray::value), rows);
        // payloads: 8 and 64 bytes, two long ones alike but for their last byte; a cycle
        // of 5000 distinct ones (all distinct at a few thousand rows) is still coded
        let (long_a, mut long_b) = ([7u8; 64], [7u8; 64]);
        long_b[63] = 8;
        let pays: Vec<&[u8]> = (0..3000)
            .map(|k| match k % 4 {
                0 => &long_a[..],
                1 => &long_b[..],
                2 => &[1, 2, 3, 4, 5, 6, 7, 8][..],
                _ => &[][..],
            })
            .collect();
        let d = coded(&BinaryViewArray::from_slice_values(&pays));
        assert_eq!(d.values().len(), 4);
        assert_eq!(values_of(&d, BinaryViewArray::value), pays);
        let cycle: Vec<Vec<u8>> = (0u32..40_000)
            .map(|k| (k % 5000).to_le_bytes().to_vec())
            .collect();
        let d = coded(&BinaryViewArray::from_slice_values(&cycle));
        assert_eq!(d.values().len(), 5000);
        // nearly all distinct: plain
        let counters: Vec<Vec<u8>> = (0u32..40_000).map(|k| k.to_le_bytes().to_vec()).collect();
        let counters = BinaryViewArray::from_slice_values(&counters);
        assert!(matches!(dictionary_of(&counters), Coded::Plain));
    }
}

//! Dictionary codes for the Parquet writer's dictionary-encoded columns.
//!
//! polars-parquet groups a column it cannot bitmap (strings, payloads, 29-bit CAN ids) with its
//! general cast to a dictionary: a value map probed for every row, a large share of an ingest's
//! CPU (benches/README.md). The columns of a run hold few distinct values per row group (a
//! handful of bus names, some tens of ids, a few thousand payloads), so a table made for one
//! pass ([`Codebook`], keyed by the value itself where it fits in 16 bytes) gives the same
//! dictionary, values in the order first seen as the cast gives them, for a fraction of the
//! cost: the same bytes wherever a dictionary is written.
//! A column with too many distinct values to be worth a dictionary (payloads of measurements
//! and counters) is written plain without polars' cardinality estimate; one with nulls is
//! left to polars. Integers whose span polars bitmaps (lengths, 11-bit ids) get the sorted
//! dictionary polars makes of them, so that their keys too are encoded here
//! (`parquet_file`'s `dictionary_chunks`).

use polars_arrow::array::{
    Array, BinaryViewArray, DictionaryArray, PrimitiveArray, Utf8ViewArray, View,
};
use polars_arrow::datatypes::{ArrowDataType, IntegerType, PhysicalType, PrimitiveType};

/// Past this share of distinct values a dictionary is not worth it (polars' own rule).
const MAX_DISTINCT_SHARE: f64 = 0.75;
/// Values a column may have and be coded without the table ([`codes`]).
const FEW: usize = 4;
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
    /// Left to polars (nulls, a type not coded here, wide signed integers, small integers
    /// too distinct, which polars then writes plain).
    Polars,
}

/// The column's dictionary, or why it has none here.
pub(crate) fn dictionary_of(array: &dyn Array) -> Coded {
    if array.null_count() > 0 || array.is_empty() {
        return Coded::Polars;
    }
    let any = array.as_any();
    match array.dtype().to_physical_type() {
        // polars' per-type thresholds of distinct values (its `DELTA_THRESHOLD`)
        PhysicalType::Primitive(PrimitiveType::UInt8) => integers::<u8>(any, 16, |_| Coded::Polars),
        PhysicalType::Primitive(PrimitiveType::UInt16) => {
            integers::<u16>(any, 256, |_| Coded::Polars)
        }
        // Ids too widely spread for polars' bitmap: its cast's first-seen dictionary.
        PhysicalType::Primitive(PrimitiveType::UInt32) => integers::<u32>(any, 512, |v| {
            coded(
                v.len(),
                |i| RowKey::exact(u128::from(v[i])),
                |_, _| true,
                ArrowDataType::UInt32,
                |first| {
                    Box::new(PrimitiveArray::from_vec(
                        first.iter().map(|&i| v[i]).collect(),
                    ))
                },
            )
        }),
        // polars' cast, which `coded` matches for u32 ids only
        PhysicalType::Primitive(PrimitiveType::Int32) => {
            integers::<i32>(any, 512, |_| Coded::Polars)
        }
        PhysicalType::Utf8View => match any.downcast_ref::<Utf8ViewArray>() {
            Some(a) => coded(
                a.len(),
                |i| RowKey::of_view(a.views()[i], || a.value(i).as_bytes()),
                |x, y| a.value(x) == a.value(y),
                ArrowDataType::Utf8View,
                |first| {
                    let dict: Vec<&str> = first.iter().map(|&i| a.value(i)).collect();
                    Box::new(Utf8ViewArray::from_slice_values(dict))
                },
            ),
            None => Coded::Polars,
        },
        // A column of one value in every row, handed over as its dictionary
        // (`ParquetTable::write`): with one value, every key is 0, the order first seen.
        PhysicalType::Dictionary(IntegerType::UInt32) => {
            match any.downcast_ref::<DictionaryArray<u32>>() {
                Some(d) if d.values().len() == 1 => Coded::Dictionary(d.clone()),
                _ => Coded::Polars,
            }
        }
        PhysicalType::BinaryView => match any.downcast_ref::<BinaryViewArray>() {
            Some(a) => coded(
                a.len(),
                |i| RowKey::of_view(a.views()[i], || a.value(i)),
                |x, y| a.value(x) == a.value(y),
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

/// A column of integers (the tables' polars has no signed ones under 32 bits): the sorted
/// dictionary polars makes where their span fits its bitmap (65,536 values, always for 8
/// and 16 bits), `wide(values)` where it does not.
fn integers<T>(
    any: &dyn std::any::Any,
    delta_threshold: usize,
    wide: impl FnOnce(&[T]) -> Coded,
) -> Coded
where
    T: polars_arrow::types::NativeType + Ord + Into<i64> + TryFrom<i64>,
{
    let Some(v) = any.downcast_ref::<PrimitiveArray<T>>().map(|a| a.values()) else {
        return Coded::Polars;
    };
    let (lo, hi) = v.iter().skip(1).fold((v[0], v[0]), |(lo, hi), &x| {
        (if x < lo { x } else { lo }, if x > hi { x } else { hi })
    });
    if hi.into() - lo.into() <= i64::from(u16::MAX) {
        sorted_dictionary(v, (lo, hi), delta_threshold)
    } else {
        wide(v)
    }
}

/// The dictionary polars makes of integers without nulls whose span `lo..=hi` fits its bitmap
/// (`min_max_integer_encode_as_dictionary_optional`): the distinct values in ascending order,
/// each row's code its value's rank, where there are at most `delta_threshold` (polars' per
/// type) or under three quarters of the rows; polars' own writer otherwise, which then finds
/// it not worth a dictionary and writes plain.
fn sorted_dictionary<T>(v: &[T], (lo, hi): (T, T), delta_threshold: usize) -> Coded
where
    T: polars_arrow::types::NativeType + Into<i64> + TryFrom<i64>,
{
    let at = |x: T| (x.into() - lo.into()) as usize;
    let mut seen = vec![false; at(hi) + 1];
    for &x in v {
        seen[at(x)] = true;
    }
    let mut rank = vec![0u32; seen.len()];
    let mut values = Vec::new();
    for (offset, _) in seen.iter().enumerate().filter(|(_, &s)| s) {
        rank[offset] = values.len() as u32;
        let value = T::try_from(lo.into() + offset as i64).ok();
        values.push(value.expect("within lo..=hi"));
    }
    let distinct = values.len();
    if !(distinct <= delta_threshold || (distinct as f64) / (v.len() as f64) < MAX_DISTINCT_SHARE) {
        return Coded::Polars;
    }
    let keys: Vec<u32> = v.iter().map(|&x| rank[at(x)]).collect();
    let dtype =
        ArrowDataType::Dictionary(IntegerType::UInt32, Box::new(T::PRIMITIVE.into()), false);
    let keys = PrimitiveArray::new(ArrowDataType::UInt32, keys.into(), None);
    let values = Box::new(PrimitiveArray::<T>::from_vec(values));
    // SAFETY: every key is the rank of a value among `values`.
    match unsafe { DictionaryArray::try_new_unchecked(dtype, keys, values) } {
        Ok(d) => Coded::Dictionary(d),
        Err(_) => Coded::Polars,
    }
}

/// The rows' dictionary: their codes, and the values made by `values_of` from the row where
/// each first appears; plain when too distinct.
fn coded(
    rows: usize,
    key_of: impl Fn(usize) -> RowKey,
    same: impl Fn(usize, usize) -> bool,
    values_type: ArrowDataType,
    values_of: impl FnOnce(&[usize]) -> Box<dyn Array>,
) -> Coded {
    let Some((keys, first)) = codes(rows, key_of, same) else {
        return Coded::Plain;
    };
    let dtype = ArrowDataType::Dictionary(IntegerType::UInt32, Box::new(values_type), false);
    let keys = PrimitiveArray::new(ArrowDataType::UInt32, keys.into(), None);
    let values = values_of(&first);
    debug_assert!(keys.values().iter().all(|&k| (k as usize) < values.len()));
    // SAFETY: every key is the code of a value in `first`, one value each: the check
    // `try_new` makes of every key again (a pass over the column) holds by construction.
    match unsafe { DictionaryArray::try_new_unchecked(dtype, keys, values) } {
        Ok(d) => Coded::Dictionary(d),
        Err(_) => Coded::Polars,
    }
}

/// What a row is looked up by: the value itself where it fits in 16 bytes (an id, an
/// inline view: length and up to 12 bytes, zero-padded), or, for a longer string or
/// payload, its length, its first 4 bytes and a hash of all of them, which only narrows
/// the search: rows alike in that key are then compared byte for byte.
#[derive(Clone, Copy, PartialEq, Eq)]
struct RowKey {
    key: u128,
    hashed: bool,
}

impl RowKey {
    fn exact(key: u128) -> Self {
        RowKey { key, hashed: false }
    }

    fn of_view<'a>(view: View, bytes: impl FnOnce() -> &'a [u8]) -> Self {
        if view.is_inline() {
            return RowKey::exact(view.as_u128());
        }
        let mut h = MixHasher::default();
        h.write(bytes());
        let key = u128::from(view.length) | u128::from(view.prefix) << 32 | u128::from(h.0) << 64;
        RowKey { key, hashed: true }
    }
}

/// Each row's code, values numbered in the order first seen, and the row where each value
/// first appears; `None` when the rows are too distinct for a dictionary. `same(a, b)` says
/// whether two rows of one hashed key hold the same bytes.
fn codes(
    rows: usize,
    key_of: impl Fn(usize) -> RowKey,
    same: impl Fn(usize, usize) -> bool,
) -> Option<(Vec<u32>, Vec<usize>)> {
    let mut first = Vec::new();
    let mut keys = Vec::with_capacity(rows);
    // While the values are at most FEW, each held whole in its key (bus names, labels),
    // a row is coded by comparing its key with theirs: no hashing, no probing.
    let mut few = [0u128; FEW];
    let mut i = 0;
    while i < rows {
        let k = key_of(i);
        if k.hashed {
            break;
        }
        let seen = first.len();
        let code = (0..FEW).fold(FEW, |c, j| if j < seen && few[j] == k.key { j } else { c });
        if code == FEW {
            if seen == FEW {
                break;
            }
            few[seen] = k.key;
            first.push(i);
            keys.push(seen as u32);
        } else {
            keys.push(code as u32);
        }
        i += 1;
    }
    // The rest through the table, which gives the values seen so far their codes again.
    let mut book = Codebook::new();
    let mut seeded = Vec::with_capacity(first.len());
    for &row in &first {
        book.code(key_of(row), row, &mut seeded, &same);
    }
    debug_assert_eq!(seeded, first);
    let too_many =
        |seen: usize, of: usize| of > 128 && seen as f64 > MAX_DISTINCT_SHARE * of as f64;
    for i in i..rows {
        let code = book.code(key_of(i), i, &mut first, &same);
        keys.push(code);
        // (no earlier row can have been too many: FEW is far under EARLY_LOOK's share)
        if i + 1 == EARLY_LOOK && too_many(first.len(), EARLY_LOOK) {
            return None;
        }
    }
    if too_many(first.len(), rows) {
        return None;
    }
    Some((keys, first))
}

/// The codes given so far, by key: open addressing with linear probing, at most half full
/// (short probe chains, benches/README.md). Made for this one pass (insert or find, never remove), in place of a
/// general map that hashed and compared an enum of key kinds every row (benches/README.md).
struct Codebook {
    slots: Vec<Slot>,
    /// 64 less the table's bits: a key's home is the top bits of its hash.
    shift: u32,
    used: usize,
}

/// 24 bytes (a `u128` would align it to 32): the table a column of some thousand distinct
/// payloads needs stays within a core's cache.
#[derive(Clone, Copy)]
struct Slot {
    key: [u64; 2],
    /// `EMPTY`, or the code of the value first seen at that key.
    code: u32,
}

impl Codebook {
    const EMPTY: u32 = u32::MAX;
    const FIRST_BITS: u32 = 8;

    fn new() -> Self {
        Codebook {
            slots: vec![Self::empty(); 1 << Self::FIRST_BITS],
            shift: 64 - Self::FIRST_BITS,
            used: 0,
        }
    }

    fn empty() -> Slot {
        Slot {
            key: [0; 2],
            code: Self::EMPTY,
        }
    }

    #[inline]
    fn home(&self, [lo, hi]: [u64; 2]) -> usize {
        const K1: u64 = 0x9e37_79b9_7f4a_7c15;
        const K2: u64 = 0xf135_7aea_2e62_a9c5;
        let h = (lo.wrapping_mul(K1) ^ hi).wrapping_mul(K2);
        (h >> self.shift) as usize
    }

    /// The code of row `row`'s value, a new one (and `row` its first) if not seen before.
    #[inline(always)]
    fn code(
        &mut self,
        k: RowKey,
        row: usize,
        first: &mut Vec<usize>,
        same: &impl Fn(usize, usize) -> bool,
    ) -> u32 {
        let mask = self.slots.len() - 1;
        let key = [k.key as u64, (k.key >> 64) as u64];
        let mut i = self.home(key);
        loop {
            let s = self.slots[i & mask];
            if s.code == Self::EMPTY {
                let code = first.len() as u32;
                first.push(row);
                self.slots[i & mask] = Slot { key, code };
                self.used += 1;
                if 2 * self.used > self.slots.len() {
                    self.grow();
                }
                return code;
            }
            if s.key == key && (!k.hashed || same(first[s.code as usize], row)) {
                return s.code;
            }
            i += 1;
        }
    }

    fn grow(&mut self) {
        let wider = vec![Self::empty(); 2 * self.slots.len()];
        let old = std::mem::replace(&mut self.slots, wider);
        self.shift -= 1;
        let mask = self.slots.len() - 1;
        for s in old.into_iter().filter(|s| s.code != Self::EMPTY) {
            let mut i = self.home(s.key);
            while self.slots[i & mask].code != Self::EMPTY {
                i += 1;
            }
            self.slots[i & mask] = s;
        }
    }
}

/// A multiply-rotate hash (FxHash's) of a long value's bytes: no protection against chosen
/// collisions is needed for a table's own values, and equal keys are compared byte for byte.
#[derive(Default)]
struct MixHasher(u64);

impl MixHasher {
    const K: u64 = 0xf135_7aea_2e62_a9c5;

    #[inline]
    fn add(&mut self, v: u64) {
        self.0 = (self.0.rotate_left(5) ^ v).wrapping_mul(Self::K);
    }

    #[inline]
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
        // a span polars bitmaps: its sorted dictionary (ranks, not order first seen)
        let small = coded(&PrimitiveArray::<u32>::from_vec(vec![9, 5, 9, 700]));
        assert_eq!(small.keys().values().as_slice(), &[1, 0, 1, 2]);
        let sorted = small
            .values()
            .as_any()
            .downcast_ref::<PrimitiveArray<u32>>();
        assert_eq!(sorted.unwrap().values().as_slice(), &[5, 9, 700]);
        // nulls: left to polars; all distinct: plain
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

    #[test]
    fn codes_are_the_order_first_seen_whatever_the_keys_collide() {
        // A reference by a general map, against the codebook with exact keys, with keys
        // hashed apart, and with keys all but alike (3 of them for some hundreds of values),
        // where only the byte comparison tells values apart; enough values to grow the
        // table several times; and columns of 1 to 6 values, coded by comparison while they
        // are at most four, with exact keys only or some hashed, the fifth value first seen
        // late.
        for (seed, few) in [
            (1u64, 0),
            (7, 0),
            (2026, 0),
            (3, 1),
            (4, 2),
            (5, 4),
            (6, 5),
            (8, 6),
        ] {
            let mut x = seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1;
            let mut draw = |n: u64| {
                x ^= x << 13;
                x ^= x >> 7;
                x ^= x << 17;
                x % n
            };
            let distinct = if few > 0 { few } else { 200 + draw(3000) };
            let mut values: Vec<u64> = (0..20_000).map(|_| draw(distinct) * 0x1_0001).collect();
            if few == 5 {
                // the fifth value only from row 15,000
                for v in &mut values[..15_000] {
                    *v %= 4 * 0x1_0001;
                }
            }
            let mut seen = std::collections::HashMap::new();
            let mut want_first = Vec::new();
            let want: Vec<u32> = (0..values.len())
                .map(|i| {
                    *seen.entry(values[i]).or_insert_with(|| {
                        want_first.push(i);
                        want_first.len() as u32 - 1
                    })
                })
                .collect();
            let same = |a: usize, b: usize| values[a] == values[b];
            let exact = |i: usize| RowKey::exact(u128::from(values[i]));
            let hashed = |i: usize| {
                let mut h = MixHasher::default();
                h.write(&values[i].to_le_bytes());
                RowKey {
                    key: u128::from(h.0),
                    hashed: true,
                }
            };
            let colliding = |i: usize| RowKey {
                key: u128::from(values[i] % 3),
                hashed: true,
            };
            // long values (hashed) among short ones (exact), as payloads either side of 12 bytes
            let mixed = |i: usize| {
                if values[i].is_multiple_of(2) {
                    exact(i)
                } else {
                    hashed(i)
                }
            };
            for (name, got) in [
                ("exact", codes(values.len(), exact, same)),
                ("hashed", codes(values.len(), hashed, same)),
                ("colliding", codes(values.len(), colliding, same)),
                ("mixed", codes(values.len(), mixed, same)),
            ] {
                let (got, first) = got.expect("a dictionary");
                assert_eq!(got, want, "{name}, seed {seed}");
                assert_eq!(first, want_first, "{name}, seed {seed}");
            }
        }
    }
}

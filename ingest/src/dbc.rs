//! A DBC compiled for decoding: `can-dbc` parses the text; this module checks it and lays out
//! every signal so that decoding a frame is a table lookup and a few shifts.

use guidance_input::FileError;
use std::collections::HashMap;
use std::path::Path;

/// Where a signal's bits sit, as DBC numbers them.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ByteOrder {
    /// `@1`: start bit is the least significant bit, counting up through the bytes.
    Intel,
    /// `@0`: start bit is the most significant bit, in DBC's sawtooth numbering.
    Motorola,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ValueKind {
    Unsigned,
    Signed,
    Float32,
    Float64,
}

/// When a signal is in a frame: always, or when its multiplexor (itself present) has a raw
/// value in one of `pages` (simple `mN`, or the ranges of `SG_MUL_VAL_`; a multiplexor may
/// itself be multiplexed, `mNM`, so pages cascade).
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Presence {
    Always,
    When {
        selector: usize,
        /// Inclusive raw-value ranges.
        pages: Vec<(u64, u64)>,
    },
}

impl Presence {
    pub fn selects(&self, raw: u64) -> bool {
        match self {
            Presence::Always => true,
            Presence::When { pages, .. } => pages.iter().any(|&(lo, hi)| (lo..=hi).contains(&raw)),
        }
    }
}

#[derive(Clone, Debug)]
pub struct SignalLayout {
    pub name: String,
    pub start_bit: u32,
    pub size: u32,
    pub order: ByteOrder,
    pub kind: ValueKind,
    pub factor: f64,
    pub offset: f64,
    pub unit: String,
    pub presence: Presence,
    /// `M` or `mNM`: its raw value selects other signals.
    pub is_multiplexor: bool,
    /// Value table (`VAL_`), sorted by raw value.
    pub labels: Vec<(i64, String)>,
    /// First bit in the linear numbering the extraction uses (Intel: LSB, Motorola: MSB).
    lin_start: u32,
    /// The extraction's constants, worked out once from `lin_start`, `size` and `order`.
    extract: Extract,
}

/// How a signal's raw bits come out of a [`Padded`] payload: a load from `byte` (8 bytes,
/// or 16 where the field spans more than a 64-bit window from there), a shift and a mask.
#[derive(Clone, Copy, Debug)]
struct Extract {
    byte: u8,
    shift: u8,
    wide: bool,
    motorola: bool,
    mask: u64,
}

impl Extract {
    fn new(lin_start: u32, size: u32, order: ByteOrder) -> Self {
        let (byte, bit) = (lin_start / 8, lin_start % 8);
        let wide = bit + size > 64;
        let shift = match (order, wide) {
            (ByteOrder::Intel, _) => bit,
            // the field's MSB sits `bit` below the window's top bit
            (ByteOrder::Motorola, false) => 64 - bit - size,
            (ByteOrder::Motorola, true) => 128 - bit - size,
        };
        Extract {
            byte: byte as u8,
            shift: shift as u8,
            wide,
            motorola: order == ByteOrder::Motorola,
            mask: if size >= 64 {
                u64::MAX
            } else {
                (1u64 << size) - 1
            },
        }
    }
}

#[derive(Clone, Debug)]
pub struct MessageLayout {
    pub name: String,
    pub id: u32,
    pub extended: bool,
    /// Payload length in bytes (`BO_ … : size`).
    pub size: usize,
    pub signals: Vec<SignalLayout>,
    /// The signals that select others, in an order where a selector comes after its own
    /// selector (so presence is settled in one pass).
    pub selectors: Vec<usize>,
    /// Per selector (in `selectors`' order): whether any page is defined for it (a signal it
    /// selects, or a value-table entry, which cantools counts as a page).
    pub(crate) selector_has_pages: Vec<bool>,
    /// A message multiplexed by one selector (always present, of at most 8 bits, the message
    /// of at most 64 signals): for each of the selector's raw values, the signals a frame
    /// carries, a bit each, or `None` where the value opens no page. Worked out from the
    /// general rule (`decode.rs`) when the DBC is read, so that a frame is one lookup.
    pub(crate) pages: Option<PageTable>,
}

#[derive(Clone, Debug)]
pub(crate) struct PageTable {
    pub selector: usize,
    pub carried: Vec<Option<u64>>,
}

/// The payload bits (byte * 8 + bit, bit 0 the LSB) a signal occupies.
fn payload_bits(s: &SignalLayout) -> impl Iterator<Item = u32> + '_ {
    (0..s.size).map(move |k| match s.order {
        ByteOrder::Intel => s.lin_start + k,
        ByteOrder::Motorola => {
            let lin = s.lin_start + k;
            (lin / 8) * 8 + 7 - lin % 8
        }
    })
}

/// cantools names messages and signals by their long names where the DBC gives them
/// (`BA_ "SystemMessageLongSymbol"`, `"SystemSignalLongSymbol"`: DBC names stop at 32 characters).
fn long_message_name(dbc: &can_dbc::Dbc, id: can_dbc::MessageId, short: &str) -> String {
    dbc.attribute_values_message
        .iter()
        .find(|a| a.name == "SystemMessageLongSymbol" && a.message_id == id)
        .and_then(|a| match &a.value {
            can_dbc::AttributeValue::String(s) if !s.is_empty() => Some(s.clone()),
            _ => None,
        })
        .unwrap_or_else(|| short.to_string())
}

fn long_signal_name(dbc: &can_dbc::Dbc, id: can_dbc::MessageId, short: &str) -> String {
    dbc.attribute_values_signal
        .iter()
        .find(|a| {
            a.name == "SystemSignalLongSymbol" && a.message_id == id && a.signal_name == short
        })
        .and_then(|a| match &a.value {
            can_dbc::AttributeValue::String(s) if !s.is_empty() => Some(s.clone()),
            _ => None,
        })
        .unwrap_or_else(|| short.to_string())
}

/// Each signal's presence from its `mN`/`M`/`mNM` indicator and the message's `SG_MUL_VAL_`
/// lines (which name the selector and give page ranges), as cantools reads them: without
/// `SG_MUL_VAL_` a multiplexed signal belongs to the message's one multiplexor. Returns the
/// selectors, each after its own selector.
fn resolve_multiplexing(
    dbc: &can_dbc::Dbc,
    m: &can_dbc::Message,
    signals: &mut [SignalLayout],
    pages: &[Option<u64>],
) -> Result<Vec<usize>, String> {
    let index_of = |short: &str| m.signals.iter().position(|s| s.name == short);
    let muxes: Vec<usize> = (0..signals.len())
        .filter(|&i| signals[i].is_multiplexor)
        .collect();
    let extended: Vec<&can_dbc::ExtendedMultiplex> = dbc
        .extended_multiplex
        .iter()
        .filter(|e| e.message_id == m.id)
        .collect();
    for (i, page) in pages.iter().enumerate() {
        let short = &m.signals[i].name;
        let ext = extended.iter().find(|e| &e.signal_name == short);
        signals[i].presence = match (ext, page) {
            (Some(e), _) => {
                let selector = index_of(&e.multiplexor_signal_name).ok_or_else(|| {
                    format!(
                        "SG_MUL_VAL_ of {short} names {}, not a signal",
                        e.multiplexor_signal_name
                    )
                })?;
                if !signals[selector].is_multiplexor {
                    return Err(format!(
                        "SG_MUL_VAL_ of {short} names {}, which is not a multiplexor",
                        e.multiplexor_signal_name
                    ));
                }
                let ranges: Vec<(u64, u64)> = e
                    .mappings
                    .iter()
                    .map(|r| (r.min_value, r.max_value))
                    .collect();
                Presence::When {
                    selector,
                    pages: ranges,
                }
            }
            (None, Some(p)) => match muxes[..] {
                [only] if only != i => Presence::When {
                    selector: only,
                    pages: vec![(*p, *p)],
                },
                [] => {
                    return Err(format!(
                        "{short} is multiplexed (m{p}) but there is no multiplexor (M)"
                    ))
                }
                _ => {
                    return Err(format!(
                        "{short} (m{p}): several multiplexors and no SG_MUL_VAL_ to say which"
                    ))
                }
            },
            (None, None) => Presence::Always,
        };
    }
    // Selectors in dependency order; a cycle is an error.
    let mut order = Vec::new();
    let mut state = vec![0u8; signals.len()]; // 0 new, 1 visiting, 2 done
    fn visit(
        i: usize,
        s: &[SignalLayout],
        st: &mut [u8],
        out: &mut Vec<usize>,
    ) -> Result<(), String> {
        match st[i] {
            2 => return Ok(()),
            1 => {
                return Err(format!(
                    "multiplexors select each other in a cycle through {}",
                    s[i].name
                ))
            }
            _ => {}
        }
        st[i] = 1;
        if let Presence::When { selector, .. } = &s[i].presence {
            visit(*selector, s, st, out)?;
        }
        st[i] = 2;
        if s[i].is_multiplexor {
            out.push(i);
        }
        Ok(())
    }
    for i in 0..signals.len() {
        visit(i, signals, &mut state, &mut order)?;
    }
    Ok(order)
}

/// Two signals that can be in one frame (not on different multiplexer pages) and share a
/// bit, as cantools' strict loading refuses: "message M: signals A and B overlap (bits ...)".
fn overlapping(message: &str, signals: &[SignalLayout]) -> Option<String> {
    let masks: Vec<[u64; 8]> = signals
        .iter()
        .map(|s| {
            let mut m = [0u64; 8];
            for b in payload_bits(s) {
                m[(b / 64) as usize] |= 1 << (b % 64);
            }
            m
        })
        .collect();
    // The conditions up a signal's chain of multiplexors.
    let chain = |mut i: usize| {
        let mut c = Vec::new();
        while let Presence::When { selector, pages } = &signals[i].presence {
            c.push((*selector, pages));
            i = *selector;
            if c.len() > signals.len() {
                break;
            }
        }
        c
    };
    let disjoint = |a: &[(u64, u64)], b: &[(u64, u64)]| {
        a.iter()
            .all(|&(l1, h1)| b.iter().all(|&(l2, h2)| h1 < l2 || h2 < l1))
    };
    for i in 0..signals.len() {
        for j in i + 1..signals.len() {
            let (ci, cj) = (chain(i), chain(j));
            let exclusive = ci
                .iter()
                .any(|(si, pi)| cj.iter().any(|(sj, pj)| si == sj && disjoint(pi, pj)));
            if exclusive {
                continue;
            }
            let shared: Vec<u32> = (0..512u32)
                .filter(|b| {
                    let (w, bit) = ((b / 64) as usize, b % 64);
                    masks[i][w] & masks[j][w] & (1 << bit) != 0
                })
                .collect();
            if let (Some(lo), Some(hi)) = (shared.first(), shared.last()) {
                return Some(format!(
                    "message {message}: signals {} and {} overlap (payload bits {lo}-{hi}): a frame cannot carry both",
                    signals[i].name, signals[j].name
                ));
            }
        }
    }
    None
}

/// Why a DBC could not be used.
#[derive(Debug, thiserror::Error)]
pub enum DbcLoadError {
    #[error(transparent)]
    File(#[from] FileError),
    #[error("{path}:{line}:{col}: DBC syntax error: {message}")]
    Syntax {
        path: String,
        line: usize,
        col: usize,
        message: String,
    },
}

/// Messages keyed by id; standard ids through a dense table (the hot path).
#[derive(Clone, Debug)]
pub struct Database {
    pub messages: Vec<MessageLayout>,
    standard: Vec<u16>,
    extended: IdMap,
}

/// Extended ids to message indexes, hashed by a multiply (CAN ids are spread already; the
/// default SipHash cost more than decoding the frame).
type IdMap = HashMap<u32, u16, std::hash::BuildHasherDefault<IdHasher>>;

#[derive(Default)]
struct IdHasher(u64);

impl std::hash::Hasher for IdHasher {
    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.write_u32(b as u32 ^ (self.0 as u32).rotate_left(8));
        }
    }

    #[inline]
    fn write_u32(&mut self, n: u32) {
        let x = (n as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
        self.0 = x ^ (x >> 32);
    }

    #[inline]
    fn finish(&self) -> u64 {
        self.0
    }
}

const NONE: u16 = u16::MAX;

impl Database {
    pub fn load(path: &Path) -> Result<Self, DbcLoadError> {
        let p = path.display().to_string();
        let bytes = std::fs::read(path).map_err(|source| {
            DbcLoadError::File(FileError::Io {
                path: p.clone(),
                source,
            })
        })?;
        Self::parse_bytes(bytes, &p)
    }

    /// A DBC file's bytes. DBC files are often cp1252: bytes that are not UTF-8 are read as
    /// Latin-1 rather than refuse a comment's umlaut.
    pub fn parse_bytes(bytes: Vec<u8>, path: &str) -> Result<Self, DbcLoadError> {
        let text = String::from_utf8(bytes)
            .unwrap_or_else(|e| e.into_bytes().iter().map(|&b| b as char).collect());
        Self::parse(&text, path)
    }

    pub fn parse(text: &str, path: &str) -> Result<Self, DbcLoadError> {
        let dbc = can_dbc::Dbc::try_from(text).map_err(|e| syntax_error(e, text, path))?;
        let invalid = |message: String| {
            DbcLoadError::File(FileError::Invalid {
                path: path.to_string(),
                message,
            })
        };
        let mut messages = Vec::new();
        for m in &dbc.messages {
            let (id, extended) = match m.id {
                can_dbc::MessageId::Standard(id) => (id as u32, false),
                can_dbc::MessageId::Extended(id) => (id, true),
            };
            let size = m.size as usize;
            if size > crate::frame::MAX_DATA {
                return Err(invalid(format!(
                    "message {} is {} bytes, more than CAN FD's 64",
                    m.name, size
                )));
            }
            let mut signals = Vec::new();
            let mut pending_pages = Vec::new();
            for s in &m.signals {
                let order = match s.byte_order {
                    can_dbc::ByteOrder::LittleEndian => ByteOrder::Intel,
                    can_dbc::ByteOrder::BigEndian => ByteOrder::Motorola,
                };
                let kind = match dbc.extended_value_type_for_signal(m.id, &s.name) {
                    Some(can_dbc::SignalExtendedValueType::IEEEfloat32Bit) => ValueKind::Float32,
                    Some(can_dbc::SignalExtendedValueType::IEEEdouble64bit) => ValueKind::Float64,
                    _ if s.value_type == can_dbc::ValueType::Signed => ValueKind::Signed,
                    _ => ValueKind::Unsigned,
                };
                let size_bits = s.size as u32;
                let expect = match kind {
                    ValueKind::Float32 => Some(32),
                    ValueKind::Float64 => Some(64),
                    _ => None,
                };
                if size_bits == 0 || size_bits > 64 || expect.is_some_and(|e| e != size_bits) {
                    return Err(invalid(format!(
                        "signal {}.{} has {} bits; integers take 1-64, float32 32, float64 64",
                        m.name, s.name, size_bits
                    )));
                }
                let start = s.start_bit as u32;
                let lin_start = match order {
                    ByteOrder::Intel => start,
                    ByteOrder::Motorola => (start / 8) * 8 + 7 - start % 8,
                };
                if lin_start as u64 + size_bits as u64 > size as u64 * 8 {
                    return Err(invalid(format!(
                        "signal {}.{} (start bit {}, {} bits, {}) runs past the message's {} bytes",
                        m.name,
                        s.name,
                        start,
                        size_bits,
                        if order == ByteOrder::Intel {
                            "Intel"
                        } else {
                            "Motorola"
                        },
                        size
                    )));
                }
                // The page from the `SG_` line; `SG_MUL_VAL_` below may name the selector and
                // widen the pages.
                let (page, is_mux) = match s.multiplexer_indicator {
                    can_dbc::MultiplexIndicator::Plain => (None, false),
                    can_dbc::MultiplexIndicator::Multiplexor => (None, true),
                    can_dbc::MultiplexIndicator::MultiplexedSignal(p) => (Some(p), false),
                    can_dbc::MultiplexIndicator::MultiplexorAndMultiplexedSignal(p) => {
                        (Some(p), true)
                    }
                };
                pending_pages.push(page);
                let mut labels: Vec<(i64, String)> = dbc
                    .value_descriptions_for_signal(m.id, &s.name)
                    .map(|v| v.iter().map(|d| (d.id, d.description.clone())).collect())
                    .unwrap_or_default();
                labels.sort_by_key(|l| l.0);
                signals.push(SignalLayout {
                    name: long_signal_name(&dbc, m.id, &s.name),
                    start_bit: start,
                    size: size_bits,
                    order,
                    kind,
                    factor: s.factor,
                    offset: s.offset,
                    unit: s.unit.clone(),
                    presence: Presence::Always,
                    is_multiplexor: is_mux,
                    labels,
                    lin_start,
                    extract: Extract::new(lin_start, size_bits, order),
                });
            }
            let selectors = resolve_multiplexing(&dbc, m, &mut signals, &pending_pages)
                .map_err(|e| invalid(format!("message {}: {e}", m.name)))?;
            if !selectors.is_empty() && signals.len() > 256 {
                return Err(invalid(format!(
                    "message {}: {} signals; a multiplexed message may have at most 256",
                    m.name,
                    signals.len()
                )));
            }
            let name = long_message_name(&dbc, m.id, &m.name);
            if let Some(msg) = overlapping(&name, &signals) {
                return Err(invalid(msg));
            }
            let selector_has_pages = selectors
                .iter()
                .map(|&sel| {
                    !signals[sel].labels.is_empty()
                        || signals.iter().any(|s| {
                            matches!(&s.presence, Presence::When { selector, .. } if *selector == sel)
                        })
                })
                .collect();
            let mut msg = MessageLayout {
                name,
                id,
                extended,
                size,
                signals,
                selectors,
                selector_has_pages,
                pages: None,
            };
            msg.pages = crate::decode::page_table(&msg);
            messages.push(msg);
        }
        let mut standard = vec![NONE; 0x800];
        let mut ext = IdMap::default();
        for (i, m) in messages.iter().enumerate() {
            let slot = if m.extended {
                ext.entry(m.id).or_insert(NONE)
            } else {
                &mut standard[m.id as usize]
            };
            if *slot != NONE {
                return Err(invalid(format!("message id 0x{:X} is defined twice", m.id)));
            }
            *slot = i as u16;
        }
        Ok(Database {
            messages,
            standard,
            extended: ext,
        })
    }

    #[inline]
    pub fn lookup(&self, id: u32, extended: bool) -> Option<usize> {
        let i = if extended {
            *self.extended.get(&id)?
        } else {
            *self.standard.get(id as usize)?
        };
        (i != NONE).then_some(i as usize)
    }

    pub fn message_by_name(&self, name: &str) -> Option<(usize, &MessageLayout)> {
        self.messages
            .iter()
            .enumerate()
            .find(|(_, m)| m.name == name)
    }
}

impl MessageLayout {
    pub fn signal_index(&self, name: &str) -> Option<usize> {
        self.signals.iter().position(|s| s.name == name)
    }
}

fn syntax_error(e: can_dbc::DbcError, text: &str, path: &str) -> DbcLoadError {
    if let can_dbc::DbcError::Pest(pe) = &e {
        let (line, col) = match pe.line_col {
            pest_line_col::Pos((l, c)) | pest_line_col::Span((l, c), _) => (l, c),
        };
        let message = pe.variant.message().to_string();
        let src = text
            .lines()
            .nth(line.saturating_sub(1))
            .unwrap_or("")
            .trim();
        return DbcLoadError::Syntax {
            path: path.to_string(),
            line,
            col,
            message: format!("{message} in `{src}`"),
        };
    }
    DbcLoadError::File(FileError::Invalid {
        path: path.to_string(),
        message: e.to_string(),
    })
}

use pest::error::LineColLocation as pest_line_col;

impl SignalLayout {
    /// The raw bit field as an unsigned integer (bits above `size` zero).
    #[inline]
    pub fn raw_bits(&self, data: &[u8]) -> u64 {
        self.raw_bits_padded(&Padded::new(data))
    }

    /// As [`raw_bits`](Self::raw_bits), from a payload already padded: one fixed load (8
    /// bytes, 16 for a field that spans more), a shift and a mask, all worked out when the
    /// DBC was read. Bytes around the field, whatever they hold, shift or mask out.
    #[inline]
    pub fn raw_bits_padded(&self, data: &Padded) -> u64 {
        self.raw_bits_from(&data.0)
    }

    /// As [`raw_bits_padded`](Self::raw_bits_padded), from a payload's first byte on in a
    /// longer buffer: `data` holds at least [`PADDED_LEN`] bytes from the payload's start
    /// (what follows the payload, zeros or the next frame's bytes, shifts or masks out).
    /// Panics where `data` ends before the field's window (8 or 16 bytes from its first
    /// byte).
    #[inline]
    pub fn raw_bits_from(&self, data: &[u8]) -> u64 {
        let e = self.extract;
        match (e.wide, e.motorola) {
            (false, false) => window_bits::<false, false>(e, data),
            (false, true) => window_bits::<false, true>(e, data),
            (true, false) => window_bits::<true, false>(e, data),
            (true, true) => window_bits::<true, true>(e, data),
        }
    }

    /// The physical values of a column of payloads, appended to `out`: the payload of each
    /// row starts at its entry of `starts` in `padded`, with [`PADDED_LEN`] bytes or more
    /// after it; each value as [`raw_bits_from`](Self::raw_bits_from) and
    /// [`value_of`](Self::value_of) give it. The field's window, byte order and value kind
    /// are settled once for the column, so the loop over the rows tests none of them.
    /// Panics as `raw_bits_from` does.
    pub fn extend_values(
        &self,
        out: &mut Vec<f64>,
        padded: &[u8],
        starts: impl ExactSizeIterator<Item = usize>,
    ) {
        match (self.extract.wide, self.extract.motorola) {
            (false, false) => self.extend_kind::<false, false>(out, padded, starts),
            (false, true) => self.extend_kind::<false, true>(out, padded, starts),
            (true, false) => self.extend_kind::<true, false>(out, padded, starts),
            (true, true) => self.extend_kind::<true, true>(out, padded, starts),
        }
    }

    #[inline(always)]
    fn extend_kind<const WIDE: bool, const MOTOROLA: bool>(
        &self,
        out: &mut Vec<f64>,
        padded: &[u8],
        starts: impl ExactSizeIterator<Item = usize>,
    ) {
        let size = self.size;
        let column = ColumnDecoder::<WIDE, MOTOROLA> {
            extract: self.extract,
            factor: self.factor,
            offset: self.offset,
        };
        match self.kind {
            // Under 64 bits an unsigned value is a non-negative i64: one signed conversion,
            // the same double (`u64 as f64` is several instructions without AVX-512).
            ValueKind::Unsigned if size < 64 => {
                column.extend(out, padded, starts, |b| b as i64 as f64)
            }
            ValueKind::Unsigned => column.extend(out, padded, starts, |b| b as f64),
            ValueKind::Signed => {
                column.extend(out, padded, starts, move |b| sign_extend(b, size) as f64)
            }
            ValueKind::Float32 => {
                column.extend(out, padded, starts, |b| f32::from_bits(b as u32) as f64)
            }
            ValueKind::Float64 => column.extend(out, padded, starts, f64::from_bits),
        }
    }

    /// Physical value (`raw * factor + offset`; floats reinterpreted first).
    #[inline]
    pub fn decode(&self, data: &[u8]) -> f64 {
        self.value_of(self.raw_bits(data)).0
    }

    /// Physical value and, for integer signals, the raw integer (for value-table lookup).
    #[inline]
    pub fn value_of(&self, bits: u64) -> (f64, Option<i64>) {
        let (raw, int) = match self.kind {
            ValueKind::Unsigned => (bits as f64, Some(bits as i64)),
            ValueKind::Signed => {
                let v = sign_extend(bits, self.size);
                (v as f64, Some(v))
            }
            ValueKind::Float32 => (f32::from_bits(bits as u32) as f64, None),
            ValueKind::Float64 => (f64::from_bits(bits), None),
        };
        (raw * self.factor + self.offset, int)
    }

    pub fn label(&self, raw: i64) -> Option<&str> {
        self.labels
            .binary_search_by_key(&raw, |l| l.0)
            .ok()
            .map(|i| self.labels[i].1.as_str())
    }

    /// Physical value to raw bits: rounded to the signal's resolution and saturated at its range.
    pub fn raw_for(&self, value: f64) -> u64 {
        let mask = if self.size == 64 {
            u64::MAX
        } else {
            (1u64 << self.size) - 1
        };
        match self.kind {
            ValueKind::Float32 => (((value - self.offset) / self.factor) as f32).to_bits() as u64,
            ValueKind::Float64 => ((value - self.offset) / self.factor).to_bits(),
            ValueKind::Unsigned => {
                let r = ((value - self.offset) / self.factor).round();
                if r.is_nan() || r <= 0.0 {
                    0
                } else if r >= mask as f64 {
                    mask
                } else {
                    r as u64
                }
            }
            ValueKind::Signed => {
                let r = ((value - self.offset) / self.factor).round();
                let max = (mask >> 1) as i64;
                let min = -max - 1;
                let v = if r.is_nan() {
                    0
                } else {
                    (r.max(min as f64).min(max as f64)) as i64
                };
                (v as u64) & mask
            }
        }
    }

    /// Writes raw bits into a payload (the inverse of [`SignalLayout::raw_bits`]).
    pub fn write_bits(&self, data: &mut [u8], bits: u64) {
        let lin = self.lin_start as usize;
        for k in 0..self.size as usize {
            // k counts from the field's LSB.
            let bit = (bits >> k) & 1;
            let (byte, shift) = match self.order {
                ByteOrder::Intel => ((lin + k) / 8, (lin + k) % 8),
                ByteOrder::Motorola => {
                    let pos = lin + self.size as usize - 1 - k; // linear, MSB-first
                    (pos / 8, 7 - pos % 8)
                }
            };
            data[byte] = (data[byte] & !(1 << shift)) | ((bit as u8) << shift);
        }
    }
}

/// A payload of up to 64 bytes, zero-padded so that any signal's 16-byte window is in bounds.
pub struct Padded(pub [u8; PADDED_LEN]);

/// The bytes a field's window load may read from a payload's start: a 16-byte window from
/// the last of 64 bytes, and a little more.
pub const PADDED_LEN: usize = 80;

impl Padded {
    /// A frame's whole data buffer (bytes past its length are never part of a signal the
    /// message's size lets through).
    #[inline]
    pub fn of_frame(data: &[u8; 64]) -> Self {
        let mut p = [0u8; PADDED_LEN];
        p[..64].copy_from_slice(data);
        Padded(p)
    }

    #[inline]
    pub fn new(data: &[u8]) -> Self {
        let mut p = [0u8; PADDED_LEN];
        let n = data.len().min(64);
        p[..n].copy_from_slice(&data[..n]);
        Padded(p)
    }
}

/// A signal column's decoding loop ([`SignalLayout::extend_values`]), one for each window
/// and byte order.
struct ColumnDecoder<const WIDE: bool, const MOTOROLA: bool> {
    extract: Extract,
    factor: f64,
    offset: f64,
}

impl<const WIDE: bool, const MOTOROLA: bool> ColumnDecoder<WIDE, MOTOROLA> {
    #[inline(always)]
    fn extend(
        &self,
        out: &mut Vec<f64>,
        padded: &[u8],
        starts: impl ExactSizeIterator<Item = usize>,
        raw: impl Fn(u64) -> f64,
    ) {
        // Moved into the loop's closure, not borrowed: borrowed, each was loaded again for
        // every value.
        let (e, factor, offset) = (self.extract, self.factor, self.offset);
        out.extend(
            starts.map(move |at| {
                raw(window_bits::<WIDE, MOTOROLA>(e, &padded[at..])) * factor + offset
            }),
        );
    }
}

/// A field's raw bits ([`SignalLayout::raw_bits_from`]), its window (`WIDE`: 16 bytes, else
/// 8) and byte order known where the code is compiled: each column's loop has its own.
#[inline(always)]
fn window_bits<const WIDE: bool, const MOTOROLA: bool>(e: Extract, data: &[u8]) -> u64 {
    let at = e.byte as usize;
    if WIDE {
        let window: [u8; 16] = data[at..at + 16]
            .try_into()
            .expect("a signal starts within 64 bytes");
        let w = if MOTOROLA {
            u128::from_be_bytes(window)
        } else {
            u128::from_le_bytes(window)
        };
        ((w >> e.shift) as u64) & e.mask
    } else {
        let window: [u8; 8] = data[at..at + 8]
            .try_into()
            .expect("a signal starts within 64 bytes");
        let w = if MOTOROLA {
            u64::from_be_bytes(window)
        } else {
            u64::from_le_bytes(window)
        };
        (w >> e.shift) & e.mask
    }
}

#[inline]
fn sign_extend(bits: u64, size: u32) -> i64 {
    let shift = 64 - size;
    ((bits << shift) as i64) >> shift
}

#[cfg(test)]
mod tests {
    use super::*;

    const DBC: &str = r#"VERSION ""
NS_ :
BS_:
BU_: A
BO_ 256 M: 8 A
 SG_ Intel12 : 4|12@1+ (1,0) [0|4095] "" A
 SG_ S3 : 61|3@1- (1,0) [-4|3] "" A
BO_ 257 N: 8 A
 SG_ Moto12 : 7|12@0+ (1,0) [0|4095] "" A
"#;

    #[test]
    fn a_column_decodes_as_its_values_one_by_one() {
        // Fields of every window (8 bytes, 16 for one that spans more), byte order and value
        // kind, unsigned up to 64 bits, over CAN FD payloads: each message one signal.
        let mut x = 0x2545_f491_4f6c_dd1du64;
        let mut next = move || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            x
        };
        let mut text = String::from("VERSION \"\"\nNS_ :\nBS_:\nBU_: A\n");
        let mut types = String::new();
        for k in 0..240u32 {
            let kind = k % 6; // unsigned, signed, float, double, unsigned 64, unsigned 63
            let size = match kind {
                2 => 32,
                3 | 4 => 64,
                5 => 63,
                _ => 1 + (next() % 64) as u32,
            };
            let motorola = next() % 2 == 1;
            let lin = (next() % u64::from(512 - size + 1)) as u32;
            // Motorola's start bit is the field's MSB in the sawtooth numbering
            let start = if motorola {
                lin / 8 * 8 + 7 - lin % 8
            } else {
                lin
            };
            let signed = if kind == 1 { '-' } else { '+' };
            let factor = [1.0, 0.01, -0.5, 1e-3][k as usize % 4];
            let offset = [0.0, 2.5, -100.0][k as usize % 3];
            text += &format!("BO_ {k} M{k}: 64 A\n SG_ S{k} : {start}|{size}@{}{signed} ({factor},{offset}) [0|0] \"\" A\n", if motorola { 0 } else { 1 });
            if kind == 2 || kind == 3 {
                types += &format!("SIG_VALTYPE_ {k} S{k} : {};\n", kind - 1);
            }
        }
        let db = Database::parse(&(text + &types), "columns.dbc").unwrap();
        let rows = 50;
        let padded: Vec<u8> = (0..rows * 64 + PADDED_LEN).map(|_| next() as u8).collect();
        let starts: Vec<usize> = (0..rows)
            .map(|_| (next() % (rows as u64 * 64)) as usize)
            .collect();
        let (mut wide, mut kinds) = (0, std::collections::BTreeSet::new());
        for m in &db.messages {
            let s = &m.signals[0];
            wide += usize::from(s.extract.wide);
            kinds.insert(format!("{:?} {}", s.kind, s.order == ByteOrder::Motorola));
            let mut got = vec![f64::NAN];
            s.extend_values(&mut got, &padded, starts.iter().copied());
            let want: Vec<u64> = std::iter::once(f64::NAN.to_bits())
                .chain(
                    starts
                        .iter()
                        .map(|&at| s.value_of(s.raw_bits_from(&padded[at..])).0.to_bits()),
                )
                .collect();
            let got: Vec<u64> = got.iter().map(|v| v.to_bits()).collect();
            assert_eq!(got, want, "{} ({:?}, {} bits)", s.name, s.kind, s.size);
        }
        assert!(wide > 10, "{wide} fields in a 16-byte window");
        assert_eq!(kinds.len(), 8, "{kinds:?}");
    }

    #[test]
    fn intel_and_motorola_bits_by_hand() {
        let db = Database::parse(DBC, "t.dbc").unwrap();
        let (m, n) = (&db.messages[0], &db.messages[1]);
        // bytes: 0xAB 0xCD ...: Intel 4|12 = bits 4..16 little endian = 0xCDA
        let data = [0xAB, 0xCD, 0, 0, 0, 0, 0, 0xE0];
        assert_eq!(m.signals[0].raw_bits(&data), 0xCDA);
        // Motorola 7|12: MSB at bit 7 of byte 0, 12 bits = 0xABC
        assert_eq!(n.signals[0].raw_bits(&data), 0xABC);
        // Intel 61|3 signed: bits 61..63 of byte 7 (0b111) = -1
        assert_eq!(m.signals[1].decode(&data), -1.0);
    }

    #[test]
    fn encode_is_the_inverse_of_decode() {
        let db = Database::parse(DBC, "t.dbc").unwrap();
        let signals = db.messages.iter().flat_map(|m| &m.signals);
        // Intel12 and Moto12 share bits, so each gets its own payload (pre-filled with ones,
        // so bits outside the field must survive).
        for (s, v) in signals.zip([0x5A5u64, 0b101, 0x3C3]) {
            let mut data = [0xFFu8; 8];
            s.write_bits(&mut data, v);
            assert_eq!(s.raw_bits(&data), v, "{}", s.name);
            assert_eq!(
                data.iter().map(|b| b.count_ones()).sum::<u32>(),
                64 - s.size + v.count_ones(),
                "{}",
                s.name
            );
        }
    }

    #[test]
    fn syntax_error_names_the_dbc_line() {
        let bad = DBC.replace("SG_ Moto12 : 7|12@0+", "SG_ Moto12 : 7|12@0+ (");
        let e = Database::parse(&bad, "t.dbc").unwrap_err().to_string();
        assert!(e.starts_with("t.dbc:9:"), "{e}");
    }

    #[test]
    fn signal_past_message_end_is_an_error() {
        let bad = DBC.replace("61|3@1-", "62|3@1-");
        let e = Database::parse(&bad, "t.dbc").unwrap_err().to_string();
        assert!(e.contains("S3") && e.contains("runs past"), "{e}");
        let bad = DBC.replace("7|12@0+", "59|12@0+");
        assert!(Database::parse(&bad, "t.dbc").is_err());
    }

    #[test]
    fn overlapping_signals_are_refused_unless_on_other_pages() {
        let head = "VERSION \"\"\n\nNS_ :\n\nBS_:\n\nBU_: GCU\n\n";
        let bad = format!("{head}BO_ 256 M: 8 GCU\n SG_ Gap : 0|16@1+ (0.01,0) [0|100] \"mm\" Vector__XXX\n SG_ Current : 8|16@1+ (0.01,0) [0|100] \"A\" Vector__XXX\n\n");
        let e = Database::parse(&bad, "t.dbc").unwrap_err().to_string();
        assert!(
            e.contains("t.dbc") && e.contains("Gap and Current overlap (payload bits 8-15)"),
            "{e}"
        );
        // Motorola 16 bits from bit 7 take bytes 0-1; an Intel byte at bit 8 shares byte 1.
        let bad = format!("{head}BO_ 256 M: 8 GCU\n SG_ A : 7|16@0+ (1,0) [0|0] \"\" Vector__XXX\n SG_ B : 8|8@1+ (1,0) [0|0] \"\" Vector__XXX\n\n");
        assert!(Database::parse(&bad, "t.dbc")
            .unwrap_err()
            .to_string()
            .contains("A and B overlap"));
        // ... but not byte 2.
        let ok = format!("{head}BO_ 256 M: 8 GCU\n SG_ A : 7|16@0+ (1,0) [0|0] \"\" Vector__XXX\n SG_ B : 16|8@1+ (1,0) [0|0] \"\" Vector__XXX\n\n");
        assert!(Database::parse(&ok, "t.dbc").is_ok());
        // Signals of different multiplexer pages may share bits.
        let ok = format!("{head}BO_ 256 M: 8 GCU\n SG_ Page M : 0|8@1+ (1,0) [0|0] \"\" Vector__XXX\n SG_ X m0 : 8|16@1+ (1,0) [0|0] \"\" Vector__XXX\n SG_ Y m1 : 8|16@1+ (1,0) [0|0] \"\" Vector__XXX\n\n");
        assert!(Database::parse(&ok, "t.dbc").is_ok());
    }

    #[test]
    fn extended_multiplexing_is_checked_when_loaded() {
        let head = "VERSION \"\"\n\nNS_ :\n\nBS_:\n\nBU_: GCU\n\n";
        let msg = "BO_ 256 M: 8 GCU\n SG_ A M : 0|8@1+ (1,0) [0|0] \"\" Vector__XXX\n SG_ B m1M : 8|8@1+ (1,0) [0|0] \"\" Vector__XXX\n SG_ C m2 : 16|8@1+ (1,0) [0|0] \"\" Vector__XXX\n\n";
        // C names B as its selector on pages 2-4; B is on A's page 1.
        let ok = format!("{head}{msg}SG_MUL_VAL_ 256 B A 1-1;\nSG_MUL_VAL_ 256 C B 2-4;\n");
        let db = Database::parse(&ok, "t.dbc").unwrap();
        let m = &db.messages[0];
        assert_eq!(
            m.signals[2].presence,
            Presence::When {
                selector: 1,
                pages: vec![(2, 4)]
            }
        );
        assert_eq!(m.selectors, vec![0, 1], "a selector after its own selector");
        // Without SG_MUL_VAL_, two multiplexors leave C's selector unknown.
        let e = Database::parse(&format!("{head}{msg}"), "t.dbc")
            .unwrap_err()
            .to_string();
        assert!(e.contains("several multiplexors"), "{e}");
        // A selector that selects nothing else is not a multiplexor.
        let bad = format!("{head}{msg}SG_MUL_VAL_ 256 B A 1-1;\nSG_MUL_VAL_ 256 C C 2-4;\n");
        let e = Database::parse(&bad, "t.dbc").unwrap_err().to_string();
        assert!(e.contains("not a multiplexor"), "{e}");
    }
}

//! One CAN frame as read from a log, independent of the log's format.

/// Largest CAN FD payload.
pub const MAX_DATA: usize = 64;

/// Valid CAN FD payload lengths above 8 bytes, indexed by DLC code 9..=15.
const FD_LENGTHS: [usize; 7] = [12, 16, 20, 24, 32, 48, 64];

/// A frame as it appeared on the bus.
///
/// `t_ns` is nanoseconds on the log's own clock: since the Unix epoch for candump and MCAP,
/// since the measurement start (plus the header date when known) for ASC.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CanFrame {
    pub t_ns: i64,
    /// Index into the reader's bus-name table (`can0`, `1`, …).
    pub bus: u16,
    /// 11- or 29-bit identifier, without flag bits.
    pub id: u32,
    pub extended: bool,
    pub fd: bool,
    pub brs: bool,
    pub esi: bool,
    pub remote: bool,
    pub error: bool,
    /// DLC code as on the wire (0..=15; for remote frames the requested length).
    pub dlc: u8,
    pub len: u8,
    pub data: [u8; MAX_DATA],
    /// 1-based line (text logs) or record ordinal (MCAP) in the source.
    pub line: u64,
}

impl CanFrame {
    pub fn new(t_ns: i64, line: u64) -> Self {
        CanFrame {
            t_ns,
            bus: 0,
            id: 0,
            extended: false,
            fd: false,
            brs: false,
            esi: false,
            remote: false,
            error: false,
            dlc: 0,
            len: 0,
            data: [0; MAX_DATA],
            line,
        }
    }

    pub fn payload(&self) -> &[u8] {
        &self.data[..self.len as usize]
    }
}

/// DLC code for a payload length, `None` when no CAN (FD) frame has that length.
pub fn dlc_for_len(len: usize) -> Option<u8> {
    if len <= 8 {
        return Some(len as u8);
    }
    FD_LENGTHS
        .iter()
        .position(|&l| l == len)
        .map(|i| 9 + i as u8)
}

/// Payload length for a DLC code (classic frames saturate at 8).
pub fn len_for_dlc(dlc: u8, fd: bool) -> Option<usize> {
    match dlc {
        0..=8 => Some(dlc as usize),
        9..=15 if fd => Some(FD_LENGTHS[dlc as usize - 9]),
        9..=15 => Some(8),
        _ => None,
    }
}

/// `a == b`, without a call to `memcmp` for the short names buses have: two overlapping
/// loads of 8 (or 4) bytes cover any name of 4 to 16 bytes.
#[inline]
fn short_eq(a: &[u8], b: &[u8]) -> bool {
    let n = a.len();
    if n != b.len() {
        return false;
    }
    let u64_at = |s: &[u8], i: usize| u64::from_le_bytes(s[i..i + 8].try_into().expect("8 bytes"));
    let u32_at = |s: &[u8], i: usize| u32::from_le_bytes(s[i..i + 4].try_into().expect("4 bytes"));
    match n {
        8..=16 => u64_at(a, 0) == u64_at(b, 0) && u64_at(a, n - 8) == u64_at(b, n - 8),
        4..=7 => u32_at(a, 0) == u32_at(b, 0) && u32_at(a, n - 4) == u32_at(b, n - 4),
        // the first, middle and last byte are every byte of a name of 1 to 3 (BLF's and
        // MF4's bus numbers)
        1..=3 => a[0] == b[0] && a[n / 2] == b[n / 2] && a[n - 1] == b[n - 1],
        _ => a == b,
    }
}

/// Interned bus names: frames carry a small index, tables get the name.
#[derive(Clone, Debug, Default)]
pub struct BusNames {
    names: Vec<String>,
    /// The names as the log spelled them: a name that is not UTF-8 is shown lossily but must
    /// still be found again.
    raw: Vec<Vec<u8>>,
    /// The last bus interned: consecutive frames are mostly on one bus.
    last: usize,
    /// Whether each name holds no space, tab or newline ([`known_then_space`](Self::known_then_space)).
    plain: Vec<bool>,
    /// Every bus number interned ([`intern_number`](Self::intern_number)) and its index:
    /// frames of two buses interleave, so not only the last.
    numbers: Vec<(u64, u16)>,
}

impl BusNames {
    #[inline]
    pub fn intern(&mut self, name: &[u8]) -> u16 {
        if self.raw.get(self.last).is_some_and(|n| short_eq(n, name)) {
            return self.last as u16;
        }
        let i = match self.raw.iter().position(|n| short_eq(n, name)) {
            Some(i) => i,
            None => {
                self.names.push(String::from_utf8_lossy(name).into_owned());
                self.raw.push(name.to_vec());
                self.plain
                    .push(!name.iter().any(|&b| matches!(b, b' ' | b'\t' | b'\n')));
                self.raw.len() - 1
            }
        };
        self.last = i;
        i as u16
    }

    /// A bus already interned and its name's length, where `line` starts with that name and
    /// a space: candump's `IFACE ` without a scan for the space nor a lookup. The last bus is
    /// tried first, then the others (two buses interleave line by line), and becomes the
    /// last. Only for a name without a space, tab or newline, so a scan to the first of them
    /// would have ended at the same space; no name is a prefix of another followed by a space.
    #[inline]
    pub fn known_then_space(&mut self, line: &[u8]) -> Option<(u16, usize)> {
        if self.spells_then_space(self.last, line) {
            return Some((self.last as u16, self.raw[self.last].len()));
        }
        self.known_then_space_not_last(line)
    }

    #[inline(never)]
    fn known_then_space_not_last(&mut self, line: &[u8]) -> Option<(u16, usize)> {
        let i = (0..self.raw.len()).find(|&i| i != self.last && self.spells_then_space(i, line))?;
        self.last = i;
        Some((i as u16, self.raw[i].len()))
    }

    /// Whether `line` starts with bus `i`'s name, a plain one, and a space (inlined into the
    /// reader's line loop: called, it cost more than it checks).
    #[inline(always)]
    fn spells_then_space(&self, i: usize, line: &[u8]) -> bool {
        let Some(raw) = self.raw.get(i) else {
            return false;
        };
        let n = raw.len();
        self.plain[i] && n > 0 && line.get(n) == Some(&b' ') && short_eq(&line[..n], raw)
    }

    /// A bus a binary log numbers (a BLF channel, an MF4 bus channel), named by its number in
    /// decimal; without an allocation a frame. The search inlined into the readers' loops
    /// (left a call, it was ~30 instructions a frame), a new number's naming out of line.
    #[inline(always)]
    pub fn intern_number(&mut self, n: u64) -> u16 {
        match self.numbers.iter().find(|(number, _)| *number == n) {
            Some(&(_, i)) => i,
            None => self.intern_new_number(n),
        }
    }

    #[inline(never)]
    fn intern_new_number(&mut self, n: u64) -> u16 {
        let i = self.intern(decimal(n, &mut [0; 20]));
        self.numbers.push((n, i));
        i
    }

    pub fn name(&self, bus: u16) -> &str {
        &self.names[bus as usize]
    }

    pub fn names(&self) -> &[String] {
        &self.names
    }
}

/// `n` in decimal, in `buf`.
fn decimal(mut n: u64, buf: &mut [u8; 20]) -> &[u8] {
    let mut at = buf.len();
    loop {
        at -= 1;
        buf[at] = b'0' + (n % 10) as u8;
        n /= 10;
        if n == 0 {
            return &buf[at..];
        }
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn a_known_bus_is_found_where_a_scan_to_the_first_space_would_find_it() {
        // What a scan to the first space, tab or newline reads as the bus, and whether it
        // is one interned: the shortcut must say the same, or nothing.
        fn scan(line: &[u8]) -> Option<&[u8]> {
            let end = line
                .iter()
                .position(|&b| matches!(b, b' ' | b'\t' | b'\n'))?;
            (line[end] == b' ' && end > 0).then(|| &line[..end])
        }
        let names: [&[u8]; 7] = [
            b"can0",
            b"vcan12",
            b"a",
            b"can 1",
            b"c\tn",
            b"long-bus-name-x",
            b"",
        ];
        let lines: [&[u8]; 12] = [
            b"can0 123#",
            b"can0x 1#",
            b"can0",
            b"can0\t1#",
            b"vcan12 7#",
            b"vcan1 7#",
            b"a 1#",
            b"can 1 2#",
            b"c\tn 1#",
            b"long-bus-name-x 5#",
            b" 1#",
            b"can0\n can0 ",
        ];
        for last in names {
            // `last` interned last, after another bus, or first of all the names
            for others in [&[&b"other"[..]][..], &names[..]] {
                let mut buses = BusNames::default();
                for o in others {
                    buses.intern(o);
                }
                buses.intern(last);
                for line in lines {
                    let raw = buses.raw.clone();
                    let index = |name: &[u8]| raw.iter().position(|r| r == name);
                    let want = scan(line).filter(|s| index(s).is_some());
                    let plain = |n: &[u8]| !n.is_empty() && !n.iter().any(|b| b" \t\n".contains(b));
                    let before = buses.last;
                    match buses.known_then_space(line) {
                        Some((bus, n)) => {
                            assert_eq!(Some(&line[..n]), want, "{line:?} after {last:?}");
                            assert_eq!(Some(bus as usize), index(&line[..n]));
                            assert_eq!(buses.last, bus as usize, "{line:?}: now the last");
                        }
                        None => {
                            assert!(!want.is_some_and(plain), "{line:?} after {last:?}: missed");
                            assert_eq!(buses.last, before);
                        }
                    }
                }
            }
        }
        // Two buses line by line: each found, whichever was the last.
        let mut buses = BusNames::default();
        buses.intern(b"can0");
        buses.intern(b"can1");
        for _ in 0..3 {
            assert_eq!(buses.known_then_space(b"can0 1#"), Some((0, 4)));
            assert_eq!(buses.known_then_space(b"can1 1#"), Some((1, 4)));
        }
        assert_eq!(buses.known_then_space(b"can2 1#"), None);
        assert_eq!(buses.intern(b"can2"), 2);
    }

    #[test]
    fn bus_numbers_print_in_decimal() {
        for n in [0u64, 1, 9, 10, 255, 65_536, u64::MAX] {
            assert_eq!(super::decimal(n, &mut [0; 20]), n.to_string().as_bytes());
        }
        let mut buses = super::BusNames::default();
        assert_eq!((buses.intern_number(2), buses.intern_number(10)), (0, 1));
        assert_eq!(buses.intern_number(2), 0);
        // the same number again, and by its name
        assert_eq!((buses.intern_number(2), buses.intern(b"2")), (0, 0));
        assert_eq!((buses.intern(b"can0"), buses.intern_number(2)), (2, 0));
        assert_eq!(buses.intern_number(10), 1);
        assert_eq!(buses.names(), ["2", "10", "can0"]);
        // Two or three buses interleaved frame by frame, as BLF channels and MF4 bus numbers
        // are, one of them first met by name: every number gets its first index again.
        let mut buses = super::BusNames::default();
        assert_eq!(buses.intern(b"7"), 0);
        let mut seen: Vec<u64> = vec![7];
        for k in 0..600u64 {
            let n = [1, 2, 1, 1, 2, 7, 300][(k * 5 + k / 7) as usize % 7] + (k / 200) * 1000;
            let want = seen.iter().position(|&s| s == n).unwrap_or_else(|| {
                seen.push(n);
                seen.len() - 1
            });
            assert_eq!(buses.intern_number(n) as usize, want, "frame {k}: bus {n}");
        }
        let names: Vec<String> = seen.iter().map(u64::to_string).collect();
        assert_eq!(buses.names(), names);
    }

    use super::*;

    #[test]
    fn buses_are_numbered_in_the_order_first_met_whatever_their_names() {
        // Names of 0 to 17 bytes, alike at both ends but not in the middle, and many
        // of them; drawn in a scrambled order, against a list.
        let mut pool: Vec<Vec<u8>> = vec![
            b"can0".to_vec(),
            b"can1".to_vec(),
            b"can0can0".to_vec(),
            b"can0xan0".to_vec(),
            b"can00".to_vec(),
            b"can0n0".to_vec(),
            b"vcan12".to_vec(),
            b"".to_vec(),
            b"c".to_vec(),
            b"abc".to_vec(),
            b"front_guidance_bus".to_vec(),
        ];
        pool.extend((0..12).map(|k| format!("bus{k:02}").into_bytes()));
        let mut buses = BusNames::default();
        let mut seen: Vec<Vec<u8>> = Vec::new();
        for k in 0..5000usize {
            let name = &pool[(k * 7919 + k / 5) % pool.len()];
            let want = match seen.iter().position(|n| n == name) {
                Some(i) => i,
                None => {
                    seen.push(name.clone());
                    seen.len() - 1
                }
            };
            assert_eq!(
                buses.intern(name) as usize,
                want,
                "{}",
                String::from_utf8_lossy(name)
            );
        }
        assert_eq!(seen.len(), pool.len());
    }

    #[test]
    fn a_bus_is_interned_once_even_when_its_name_is_not_utf8() {
        let mut b = BusNames::default();
        assert_eq!(b.intern(b"can0"), 0);
        assert_eq!(b.intern(b"can\xff"), 1);
        assert_eq!(b.intern(b"can0"), 0);
        assert_eq!(b.intern(b"can\xff"), 1);
        assert_eq!(b.names().len(), 2);
        assert_eq!(b.name(1), "can\u{fffd}");
    }

    #[test]
    fn short_names_compare_as_slices_do() {
        let names: [&[u8]; 13] = [
            b"",
            b"1",
            b"2",
            b"12",
            b"13",
            b"23",
            b"can",
            b"can0",
            b"can1",
            b"vcan10",
            b"abcdefgh",
            b"abcdefgi",
            b"0123456789abcdefg",
        ];
        for a in names {
            for b in names {
                assert_eq!(short_eq(a, b), a == b, "{a:?} {b:?}");
            }
        }
        for n in 0..20 {
            let a: Vec<u8> = (0..n as u8).collect();
            for k in 0..n {
                let mut b = a.clone();
                b[k] ^= 0x40;
                assert!(!short_eq(&a, &b) && short_eq(&a, &a.clone()), "{n} {k}");
            }
        }
    }

    #[test]
    fn fd_lengths_round_trip_through_dlc() {
        for len in [0, 1, 8, 12, 16, 20, 24, 32, 48, 64] {
            let dlc = dlc_for_len(len).unwrap();
            assert_eq!(len_for_dlc(dlc, true), Some(len));
        }
        assert_eq!(dlc_for_len(9), None);
        assert_eq!(dlc_for_len(65), None);
        assert_eq!(len_for_dlc(15, false), Some(8));
    }
}

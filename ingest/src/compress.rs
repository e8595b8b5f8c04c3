//! Compressed logs: gzip, zstd, xz and bzip2 around any log format, told apart by their magic
//! bytes (never the file name) and decompressed as a stream: nothing is unpacked to disk.

use std::io::Read;

#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Compression {
    Gzip,
    Zstd,
    Xz,
    Bzip2,
}

impl Compression {
    /// The compression whose magic bytes `head` starts with, if any.
    pub fn sniff(head: &[u8]) -> Option<Compression> {
        if head.starts_with(&[0x1f, 0x8b]) {
            Some(Compression::Gzip)
        } else if head.starts_with(&[0x28, 0xb5, 0x2f, 0xfd]) {
            Some(Compression::Zstd)
        } else if head.starts_with(&[0xfd, b'7', b'z', b'X', b'Z', 0x00]) {
            Some(Compression::Xz)
        } else if head.len() >= 4 && head.starts_with(b"BZh") && (b'1'..=b'9').contains(&head[3]) {
            Some(Compression::Bzip2)
        } else {
            None
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Compression::Gzip => "gzip",
            Compression::Zstd => "zstd",
            Compression::Xz => "xz",
            Compression::Bzip2 => "bzip2",
        }
    }

    /// `inner` decompressed, as a stream. Concatenated gzip members, zstd frames, xz streams
    /// and bzip2 streams are read one after the other, as `zcat`, `zstdcat`, `xzcat` and
    /// `bzcat` do.
    pub fn decoder<'a, R: Read + 'a>(self, inner: R) -> std::io::Result<Box<dyn Read + 'a>> {
        let buffered = std::io::BufReader::with_capacity(1 << 16, inner);
        Ok(match self {
            Compression::Gzip => Box::new(flate2::bufread::MultiGzDecoder::new(buffered)),
            Compression::Zstd => Box::new(zstd::stream::read::Decoder::with_buffer(buffered)?),
            Compression::Xz => Box::new(xz2::bufread::XzDecoder::new_multi_decoder(buffered)),
            Compression::Bzip2 => Box::new(bzip2::bufread::MultiBzDecoder::new(buffered)),
        })
    }
}

/// The log's bytes: `inner` as it is, or decompressed. A damaged or cut compressed stream ends
/// the stream (the frames before the damage are kept) and is told by [`damage`](Self::damage),
/// so the reader can record it as a reject; an error of the file beneath stays an error.
pub struct LogStream<'a> {
    inner: Box<dyn Read + 'a>,
    compression: Option<Compression>,
    below_failed: std::rc::Rc<std::cell::Cell<bool>>,
    out: u64,
    damage: Option<String>,
}

impl<'a> LogStream<'a> {
    pub fn new<R: Read + 'a>(inner: R, compression: Option<Compression>) -> std::io::Result<Self> {
        let below_failed = std::rc::Rc::new(std::cell::Cell::new(false));
        let inner: Box<dyn Read + 'a> = match compression {
            None => Box::new(inner),
            Some(c) => c.decoder(Below {
                inner,
                failed: below_failed.clone(),
            })?,
        };
        Ok(LogStream {
            inner,
            compression,
            below_failed,
            out: 0,
            damage: None,
        })
    }

    /// Why the decompressed stream ended early, if it did.
    pub fn damage(&self) -> Option<&str> {
        self.damage.as_deref()
    }
}

impl Read for LogStream<'_> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        if self.damage.is_some() {
            return Ok(0);
        }
        match self.inner.read(buf) {
            Ok(n) => {
                self.out += n as u64;
                Ok(n)
            }
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => Err(e),
            Err(e) => match self.compression {
                Some(c) if !self.below_failed.get() => {
                    self.damage = Some(format!(
                        "the {} stream is damaged or cut after {} bytes of log ({e}); the rest of the file is not read",
                        c.name(),
                        self.out
                    ));
                    Ok(0)
                }
                _ => Err(e),
            },
        }
    }
}

/// The compressed file beneath a decoder, marking its own read errors as such.
struct Below<R> {
    inner: R,
    failed: std::rc::Rc<std::cell::Cell<bool>>,
}

impl<R: Read> Read for Below<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        self.inner.read(buf).inspect_err(|e| {
            if e.kind() != std::io::ErrorKind::Interrupted {
                self.failed.set(true);
            }
        })
    }
}

/// Reads up to `n` bytes (fewer only at the end of the stream).
pub fn read_head(r: &mut impl Read, n: usize) -> std::io::Result<Vec<u8>> {
    let mut head = Vec::with_capacity(n);
    r.take(n as u64).read_to_end(&mut head)?;
    Ok(head)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    fn compressed(c: Compression, data: &[u8]) -> Vec<u8> {
        match c {
            Compression::Gzip => {
                let mut e =
                    flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::default());
                e.write_all(data).unwrap();
                e.finish().unwrap()
            }
            Compression::Zstd => zstd::encode_all(data, 3).unwrap(),
            Compression::Xz => {
                let mut e = xz2::write::XzEncoder::new(Vec::new(), 6);
                e.write_all(data).unwrap();
                e.finish().unwrap()
            }
            Compression::Bzip2 => {
                let mut e = bzip2::write::BzEncoder::new(Vec::new(), bzip2::Compression::default());
                e.write_all(data).unwrap();
                e.finish().unwrap()
            }
        }
    }

    #[test]
    fn each_compression_is_known_by_its_magic_and_reads_back_across_members() {
        let text = b"(1700000000.000000) can0 123#DEADBEEF\n".repeat(1000);
        for c in [
            Compression::Gzip,
            Compression::Zstd,
            Compression::Xz,
            Compression::Bzip2,
        ] {
            let mut two = compressed(c, &text[..20_000]);
            two.extend(compressed(c, &text[20_000..]));
            assert_eq!(Compression::sniff(&two), Some(c), "{c:?}");
            let mut out = Vec::new();
            c.decoder(&two[..]).unwrap().read_to_end(&mut out).unwrap();
            assert!(out == text, "{c:?}: two members read back whole");
        }
        assert_eq!(Compression::sniff(b"(1700000000.0) can0"), None);
        assert_eq!(Compression::sniff(b"BZh"), None);
        assert_eq!(Compression::sniff(b"LOGG"), None);
    }

    #[test]
    fn a_cut_stream_ends_with_its_damage_told() {
        let text = b"0123456789abcdef\n".repeat(10_000);
        for c in [
            Compression::Gzip,
            Compression::Zstd,
            Compression::Xz,
            Compression::Bzip2,
        ] {
            let z = compressed(c, &text);
            let cut = &z[..z.len() * 2 / 3];
            let mut s = LogStream::new(cut, Some(c)).unwrap();
            let mut out = Vec::new();
            s.read_to_end(&mut out).unwrap();
            assert!(out.len() < text.len() && text.starts_with(&out), "{c:?}");
            let why = s
                .damage()
                .unwrap_or_else(|| panic!("{c:?}: no damage told"));
            assert!(why.contains(c.name()), "{why}");
        }
        let mut plain = LogStream::new(&b"abc"[..], None).unwrap();
        let mut out = Vec::new();
        plain.read_to_end(&mut out).unwrap();
        assert_eq!((out.as_slice(), plain.damage()), (&b"abc"[..], None));
    }
}

//! `manifest.json`: what made a run, from which inputs, and the counts that must add up.

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::collections::BTreeMap;
use std::io::Read;
use std::path::Path;

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct InputFile {
    pub path: String,
    pub sha256: String,
    pub bytes: u64,
    /// What the input was to the command (absent in manifests written before roles were).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub role: Option<InputRole>,
}

/// The part an input plays, so a reader finds the vehicle by name, not by position.
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum InputRole {
    Log,
    Dbc,
    Map,
    Vehicle,
    Line,
    /// The measured run whose speed drove a simulation.
    Speed,
}

/// A path as manifests record it: `/` between components on every system, so a manifest
/// written on Windows reads the same on Linux (and `embedded:data/...` stays as it is).
pub fn portable_path(path: &Path) -> String {
    with_slashes(&path.to_string_lossy(), std::path::MAIN_SEPARATOR)
}

fn with_slashes(path: &str, separator: char) -> String {
    if separator == '/' {
        path.to_string()
    } else {
        path.replace(separator, "/")
    }
}

impl InputFile {
    pub fn with_role(mut self, role: InputRole) -> Self {
        self.role = Some(role);
        self
    }

    /// The entry of an input read as a whole, named `path` (a file, or an embedded default).
    pub fn of_bytes(path: &str, bytes: &[u8]) -> Self {
        InputFile::hashed(path.to_string(), Sha256::digest(bytes), bytes.len() as u64)
    }

    /// The entry of the file at `path` whose bytes are `bytes` (mapped), hashed in place.
    pub fn of_file_bytes(path: &Path, bytes: &[u8]) -> Self {
        InputFile::hashed(
            portable_path(path),
            Sha256::digest(bytes),
            bytes.len() as u64,
        )
    }

    fn hashed(path: String, digest: impl AsRef<[u8]>, bytes: u64) -> Self {
        InputFile {
            path,
            sha256: digest.as_ref().iter().map(|b| format!("{b:02x}")).collect(),
            bytes,
            role: None,
        }
    }

    pub fn hash(path: &Path) -> std::io::Result<Self> {
        let mut r = HashingReader::new(std::fs::File::open(path)?);
        std::io::copy(&mut r, &mut std::io::sink())?;
        Ok(r.finish(path))
    }
}

/// One segment of the line a simulated run ran on, as its manifest records it.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct SegmentRecord {
    pub name: String,
    pub kind: String,
    pub s0_m: f64,
    pub length_m: f64,
    pub curvature_start_per_m: f64,
    pub curvature_end_per_m: f64,
    pub cant_start_rad: f64,
    pub cant_end_rad: f64,
}

/// How a simulated run's speed was given.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(rename_all = "snake_case")]
pub enum SpeedSource {
    ConstantKmh(f64),
    /// A measured run directory (its `speed.parquet`).
    FromRun(String),
}

/// `details` of a simulated run's manifest: what compare needs to rebuild the model.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct SimulatedDetails {
    pub vehicle: String,
    pub line: String,
    pub line_length_m: f64,
    pub line_segments: Vec<SegmentRecord>,
    pub total_mass_kg: f64,
    pub speed: SpeedSource,
    pub start_s_m: f64,
    pub rate_hz: f64,
    /// The solver's name; runs written before it was recorded were all `dopri5`.
    #[serde(default)]
    pub solver: Option<String>,
    /// `--set KEY=VALUE` overrides on top of the vehicle file.
    #[serde(default)]
    pub overrides: Vec<String>,
    pub distance_m: f64,
    /// The model's contact summary (events, time, peak force per magnet end).
    #[serde(default)]
    pub contact: serde_json::Value,
}

/// A sha256 made here or, where a thread can start, on a thread of its own from blocks sent
/// to it in order, so that it hashes while the caller parses. Dropped unfinished (an ingest
/// that failed), the thread is joined, not left holding its blocks.
enum Hasher<M: AsRef<[u8]> + Send + 'static> {
    Inline(Sha256),
    Thread {
        /// `None` once finished.
        tx: Option<std::sync::mpsc::SyncSender<M>>,
        worker: Option<std::thread::JoinHandle<Sha256>>,
    },
}

impl<M: AsRef<[u8]> + Send + 'static> Hasher<M> {
    /// On a thread that holds at most `queue` blocks unhashed besides the one it hashes and
    /// gives each to `after` once hashed; here if no thread can start.
    fn start(queue: usize, mut after: impl FnMut(M) + Send + 'static) -> Self {
        let (tx, rx) = std::sync::mpsc::sync_channel::<M>(queue);
        let worker = std::thread::Builder::new()
            .name("sha256".into())
            .spawn(move || {
                let mut h = Sha256::new();
                for block in rx {
                    h.update(block.as_ref());
                    after(block);
                }
                h
            });
        match worker {
            Ok(w) => Hasher::Thread {
                tx: Some(tx),
                worker: Some(w),
            },
            Err(_) => Hasher::Inline(Sha256::new()),
        }
    }

    /// The hash made here, if there is no thread.
    fn inline(&mut self) -> Option<&mut Sha256> {
        match self {
            Hasher::Inline(h) => Some(h),
            Hasher::Thread { .. } => None,
        }
    }

    /// `block` hashed next.
    fn send(&mut self, block: M) {
        match self {
            Hasher::Inline(h) => h.update(block.as_ref()),
            Hasher::Thread { tx, .. } => {
                // The thread lives until `digest`, so the send cannot fail before it.
                if let Some(tx) = tx {
                    let _ = tx.send(block);
                }
            }
        }
    }

    fn digest(mut self) -> sha2::digest::Output<Sha256> {
        match &mut self {
            Hasher::Inline(h) => std::mem::take(h).finalize(),
            Hasher::Thread { tx, worker } => {
                drop(tx.take());
                worker
                    .take()
                    .expect("a hash is finished once")
                    .join()
                    .expect("the sha256 thread only hashes")
                    .finalize()
            }
        }
    }
}

impl<M: AsRef<[u8]> + Send + 'static> Drop for Hasher<M> {
    fn drop(&mut self) {
        if let Hasher::Thread { tx, worker } = self {
            drop(tx.take());
            if let Some(w) = worker.take() {
                let _ = w.join();
            }
        }
    }
}

/// A reader that hashes what passes through it, so a file read once is also its manifest
/// entry (ingest reads each log once, not once to hash and once to parse).
pub struct HashingReader<R> {
    inner: R,
    hasher: Hasher<Vec<u8>>,
    /// Blocks hashed, handed back to be filled again: the copies reuse a few buffers instead
    /// of faulting in fresh pages for every read (on a thread only).
    hashed: Option<std::sync::mpsc::Receiver<Vec<u8>>>,
    bytes: u64,
}

impl<R: Read> HashingReader<R> {
    pub fn new(inner: R) -> Self {
        HashingReader {
            inner,
            hasher: Hasher::Inline(Sha256::new()),
            hashed: None,
            bytes: 0,
        }
    }

    /// As [`new`](Self::new), hashing on a thread of its own; for large reads (each read is
    /// copied once to the thread). Falls back to hashing inline if no thread can start.
    pub fn on_thread(inner: R) -> Self {
        let (give_back, hashed) = std::sync::mpsc::sync_channel::<Vec<u8>>(2);
        let hasher = Hasher::start(1, move |block| {
            let _ = give_back.try_send(block);
        });
        HashingReader {
            inner,
            hashed: matches!(hasher, Hasher::Thread { .. }).then_some(hashed),
            hasher,
            bytes: 0,
        }
    }

    /// The entry for `path`, covering every byte read so far.
    pub fn finish(self, path: &Path) -> InputFile {
        InputFile::hashed(portable_path(path), self.hasher.digest(), self.bytes)
    }
}

impl<R: Read> Read for HashingReader<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        if let Some(h) = self.hasher.inline() {
            h.update(&buf[..n]);
        } else if n > 0 {
            let reused = self.hashed.as_ref().and_then(|r| r.try_recv().ok());
            let mut block = reused.unwrap_or_default();
            block.clear();
            block.extend_from_slice(&buf[..n]);
            self.hasher.send(block);
        }
        self.bytes += n as u64;
        Ok(n)
    }
}

/// Bytes shared with the hashing thread: a window of a mapped file.
pub type SharedBytes = std::sync::Arc<dyn AsRef<[u8]> + Send + Sync>;

/// A range of shared bytes, as the hashing thread reads it.
struct SharedRange(SharedBytes, std::ops::Range<usize>);

impl AsRef<[u8]> for SharedRange {
    fn as_ref(&self) -> &[u8] {
        &(*self.0).as_ref()[self.1.clone()]
    }
}

/// The sha256 of a file handed over in order as ranges of shared blocks (windows of its
/// mapping), hashed on a thread of its own where they lie: no copy of a byte, where
/// [`HashingReader`] copies each read for its thread.
pub struct SharedBlockHasher {
    /// Two blocks queued at most besides the one being hashed, so the windows mapped at once
    /// stay few (the thread is faster than any parser).
    hasher: Hasher<SharedRange>,
    bytes: u64,
}

impl SharedBlockHasher {
    /// Hashing on a thread of its own, or inline if no thread can start.
    pub fn start() -> Self {
        SharedBlockHasher {
            hasher: Hasher::start(2, drop),
            bytes: 0,
        }
    }

    /// `range` of `block`: the file's next bytes.
    pub fn hash(&mut self, block: &SharedBytes, range: std::ops::Range<usize>) {
        self.bytes += range.len() as u64;
        self.hasher.send(SharedRange(block.clone(), range));
    }

    /// Bytes handed over so far.
    pub fn bytes(&self) -> u64 {
        self.bytes
    }

    /// The entry for `path`, covering every byte handed over.
    pub fn finish(self, path: &Path) -> InputFile {
        InputFile::hashed(portable_path(path), self.hasher.digest(), self.bytes)
    }
}

/// The `details` of a measured run: what the log held besides its counts.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct MeasuredDetails {
    /// The bus names, in the order the log met them.
    pub buses: Vec<String>,
    /// The log's format (`candump`, `asc`, `trc`, `mcap`, `blf`, `mf4`).
    pub format: String,
    /// The compression around the log (`gzip`, `zstd`, `xz`, `bzip2`), if any; the input's
    /// sha256 is the compressed file's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub compression: Option<String>,
    /// Frames each unit's rolling counter says were lost (units with a counter only).
    pub lost_frames_per_unit: BTreeMap<String, u64>,
    pub rejects_by_reason: BTreeMap<String, u64>,
    pub undecoded_by_reason: BTreeMap<String, u64>,
    /// Why there is no unit view (a DBC without a unit map), if there is none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub unit_view: Option<String>,
    /// A run written as it was followed (`guidance watch`): whether it closed or was cut.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub live: Option<LiveDetails>,
}

/// How a live run directory (`guidance watch`) ended. Every flush writes the manifest as
/// `cut` (what it is should the watch be killed before the next); a clean close as `closed`.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct LiveDetails {
    pub state: LiveState,
    /// Flushes so far, and the interval between them (s).
    pub flushes: u64,
    pub flush_interval_s: f64,
    /// Wall-clock time of this flush, ns since the Unix epoch.
    pub flushed_unix_ns: i64,
}

#[derive(Clone, Copy, Debug, Default, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum LiveState {
    /// Written at a flush: the run ends here if nothing follows (the watch was killed).
    #[default]
    Cut,
    /// Closed cleanly (end of input, Ctrl-C, SIGTERM): every table holds every row.
    Closed,
}

/// What made a run directory.
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum RunKind {
    /// `ingest` of a field log.
    Measured,
    /// `simulate` (or validate's re-simulation) of the model.
    Simulated,
}

impl RunKind {
    pub fn name(self) -> &'static str {
        match self {
            RunKind::Measured => "measured",
            RunKind::Simulated => "simulated",
        }
    }
}

impl std::fmt::Display for RunKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// `counts` and `parameters` are stage-specific but always flat enough for a person to read.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Manifest {
    pub tool: String,
    pub version: String,
    pub kind: RunKind,
    pub inputs: Vec<InputFile>,
    /// Absolute time of `t_s = 0`, ns since the Unix epoch, when the source knows it.
    pub start_unix_ns: Option<i64>,
    pub t_first_s: f64,
    pub t_last_s: f64,
    pub counts: BTreeMap<String, u64>,
    #[serde(default)]
    pub details: serde_json::Value,
    #[serde(default)]
    pub parameters: serde_json::Value,
}

impl Manifest {
    /// The typed details of a simulated run.
    pub fn simulated_details(&self) -> Result<SimulatedDetails, String> {
        if self.kind != RunKind::Simulated {
            return Err(format!("a {} run, not a simulated one", self.kind));
        }
        serde_json::from_value(self.details.clone()).map_err(|e| format!("details: {e}"))
    }

    /// The typed details of a measured run.
    pub fn measured_details(&self) -> Result<MeasuredDetails, String> {
        if self.kind != RunKind::Measured {
            return Err(format!("a {} run, not a measured one", self.kind));
        }
        serde_json::from_value(self.details.clone()).map_err(|e| format!("details: {e}"))
    }

    /// The input of `role`; for manifests without roles, the one at `legacy_position`.
    pub fn input(&self, role: InputRole, legacy_position: usize) -> Option<&InputFile> {
        if self.inputs.iter().any(|i| i.role.is_some()) {
            self.inputs.iter().find(|i| i.role == Some(role))
        } else {
            self.inputs.get(legacy_position)
        }
    }

    pub fn new(kind: RunKind) -> Self {
        Manifest {
            tool: "guidance".into(),
            version: env!("CARGO_PKG_VERSION").into(),
            kind,
            inputs: Vec::new(),
            start_unix_ns: None,
            t_first_s: 0.0,
            t_last_s: 0.0,
            counts: BTreeMap::new(),
            details: serde_json::Value::Null,
            parameters: serde_json::Value::Null,
        }
    }

    pub fn write(&self, path: &Path) -> std::io::Result<()> {
        let mut text = serde_json::to_string_pretty(self).map_err(std::io::Error::other)?;
        text.push('\n');
        std::fs::write(path, text)
    }

    pub fn read(path: &Path) -> Result<Self, String> {
        let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
        serde_json::from_str(&text)
            .map_err(|e| format!("{}: not a run manifest: {e}", path.display()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paths_are_recorded_with_slashes_on_every_system() {
        assert_eq!(
            with_slashes(r"C:\logs\run-0412.log", '\\'),
            "C:/logs/run-0412.log"
        );
        assert_eq!(with_slashes("logs/run.log", '/'), "logs/run.log");
        assert_eq!(
            portable_path(Path::new("embedded:data/vehicle/tr08.toml")),
            "embedded:data/vehicle/tr08.toml"
        );
    }

    #[test]
    fn hashing_on_a_thread_gives_the_inline_digest() {
        // 3 MB in reads of odd sizes; the known digest of the empty input as a fixed point.
        let data: Vec<u8> = (0..3_000_000u32).map(|k| (k * 7 + k / 251) as u8).collect();
        let read_all = |mut r: HashingReader<&[u8]>| {
            let mut buf = [0u8; 7919];
            while r.read(&mut buf).unwrap() > 0 {}
            r.finish(Path::new("x"))
        };
        let inline = read_all(HashingReader::new(&data[..]));
        let threaded = read_all(HashingReader::on_thread(&data[..]));
        assert_eq!(inline, threaded);
        assert_eq!(threaded.bytes, 3_000_000);
        let empty = read_all(HashingReader::on_thread(&[][..]));
        assert_eq!(
            empty.sha256,
            "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855"
        );
    }

    #[test]
    fn inputs_are_found_by_role_and_older_manifests_by_position() {
        let f = |p: &str| InputFile::of_bytes(p, p.as_bytes());
        let mut m = Manifest::new(RunKind::Simulated);
        m.inputs = vec![
            f("speed").with_role(InputRole::Speed),
            f("line").with_role(InputRole::Line),
            f("v").with_role(InputRole::Vehicle),
        ];
        assert_eq!(m.input(InputRole::Vehicle, 0).unwrap().path, "v");
        assert!(m.input(InputRole::Log, 0).is_none());
        // Written before roles: vehicle first, line second.
        let old: Manifest = serde_json::from_str(
            r#"{"tool":"guidance","version":"0","kind":"simulated","inputs":[{"path":"v","sha256":"x","bytes":1},{"path":"l","sha256":"y","bytes":1}],"start_unix_ns":null,"t_first_s":0,"t_last_s":0,"counts":{}}"#,
        )
        .unwrap();
        assert_eq!(old.input(InputRole::Line, 1).unwrap().path, "l");
        assert!(!serde_json::to_string(&old).unwrap().contains("role"));
    }

    #[test]
    fn a_measured_manifest_reads_its_typed_details() {
        // As ingest wrote them before the type (a json! literal), with a unit view note.
        let text = r#"{"tool":"guidance","version":"0","kind":"measured","inputs":[],"start_unix_ns":null,"t_first_s":0,"t_last_s":1,"counts":{},
            "details":{"buses":["can0"],"format":"candump","lost_frames_per_unit":{"t1-lf":2},"rejects_by_reason":{"bad_id":1},"undecoded_by_reason":{"unknown_id":3},"unit_view":"no map"}}"#;
        let m: Manifest = serde_json::from_str(text).unwrap();
        let d = m.measured_details().unwrap();
        assert_eq!((d.format.as_str(), d.buses.len()), ("candump", 1));
        assert_eq!(d.lost_frames_per_unit["t1-lf"], 2);
        assert_eq!(d.undecoded_by_reason["unknown_id"], 3);
        assert_eq!(d.unit_view.as_deref(), Some("no map"));
        // Written back, the same JSON (a unit view is left out where there is none).
        assert_eq!(serde_json::to_value(&d).unwrap(), m.details);
        let plain = MeasuredDetails {
            unit_view: None,
            ..d
        };
        assert!(serde_json::to_value(&plain)
            .unwrap()
            .get("unit_view")
            .is_none());
        let sim = Manifest::new(RunKind::Simulated);
        assert!(sim.measured_details().unwrap_err().contains("simulated"));
    }
}

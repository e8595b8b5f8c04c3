//! `guidance watch`: controller data checked live, during the run, against the friction risk.
//!
//! A log followed as it grows ([`follow`]) or a SocketCAN bus ([`iface`], Linux) gives records
//! one at a time; [`watcher`] decodes each frame as ingest does and keeps each unit's gap and
//! current, the speed and every magnet end's gap ([`ends`]), raising alerts through [`band`]
//! (debounce, hysteresis), [`silent`] and [`predicted`] (`guidance risk`'s summary). Alerts go
//! to stdout as they are raised; the records and alerts go to a live run directory
//! ([`live_run`], on its own thread); [`status`] is the line a person watches.

pub mod band;
pub mod ends;
pub mod follow;
pub mod foxglove_sink;
#[cfg(target_os = "linux")]
pub mod iface;
pub mod layout;
pub mod live_run;
pub mod predicted;
pub mod silent;
pub mod status;
pub mod stop;
pub mod watcher;

use guidance_ingest::lines::LineReader;
use guidance_ingest::{BusNames, Database, IngestError, LogFormat, Record, UnitMap};
use guidance_run::{AlertRow, InputFile, InputRole, LiveDetails, LiveState, RunDirError};
use std::io::Write;
use std::path::PathBuf;
use std::time::{Duration, Instant};

pub use watcher::{kind, AlertRules};

#[derive(Debug, thiserror::Error)]
pub enum WatchError {
    #[error("{path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error(transparent)]
    Log(#[from] IngestError),
    #[error(transparent)]
    Output(#[from] RunDirError),
    #[error("{0}")]
    Usage(String),
    #[error("the run directory's writer stopped: {0}")]
    Writer(String),
}

/// Where the frames come from.
#[derive(Clone, Debug)]
pub enum Source {
    /// A log followed as it grows (candump, ASC, TRC), its format detected from its first
    /// line unless given.
    Follow {
        path: PathBuf,
        format: Option<LogFormat>,
    },
    /// A SocketCAN interface (Linux).
    Iface(String),
}

#[derive(Clone, Debug)]
pub struct Config {
    pub source: Source,
    pub out: PathBuf,
    pub json: bool,
    /// The one-line status on stderr (a terminal).
    pub status: bool,
    /// Close when no frame has come for this long (s, wall clock).
    pub idle_exit_s: Option<f64>,
    /// Interval between the run directory's flushes (s).
    pub flush_s: f64,
    pub rules: AlertRules,
    /// Serve the live channels over Foxglove's WebSocket protocol here (host, port).
    pub foxglove: Option<(String, u16)>,
    /// Write the same channels to this MCAP.
    pub mcap: Option<PathBuf>,
}

/// What the watch reads besides the frames.
pub struct Inputs<'a> {
    pub db: &'a Database,
    pub map: &'a UnitMap,
    /// The DBC and unit map as the manifest names them.
    pub inputs: Vec<InputFile>,
    pub geometry: ends::EndGeometry,
    /// The vehicle's units in its order, and each sensor's installation offset (mm).
    pub unit_names: Vec<String>,
    pub offsets_mm: Vec<f64>,
    pub predicted: Option<predicted::Predicted>,
}

/// How the watch ended.
#[derive(Debug, Default)]
pub struct Outcome {
    pub frames: u64,
    pub alerts: Vec<AlertRow>,
    pub out: String,
    /// Why it stopped: `idle`, `stopped` (Ctrl-C, SIGTERM).
    pub ended: &'static str,
}

impl Outcome {
    /// The verdict's exit code, as `risk`'s: 2 an end within the clearance, 1 the watch band or
    /// worse than predicted, else 0.
    pub fn code(&self) -> i32 {
        let has = |k: &str| self.alerts.iter().any(|a| a.kind == k);
        if has(kind::CLEARANCE) {
            2
        } else if has(kind::WATCH) || has(kind::WORSE) {
            1
        } else {
            0
        }
    }
}

/// A record source polled by the loop.
enum Input {
    Follow {
        follower: follow::Follower,
        reader: Option<LineReader>,
        format: Option<LogFormat>,
        path: PathBuf,
    },
    #[cfg(target_os = "linux")]
    Iface(iface::Iface),
}

const POLL: Duration = Duration::from_millis(5);
const STATUS_EVERY: Duration = Duration::from_millis(250);

fn now_unix_ns() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as i64)
}

/// Follows the source until it is idle for `idle_exit_s` or a stop is asked for.
pub fn run(cfg: &Config, inp: &Inputs) -> Result<Outcome, WatchError> {
    let input = open_input(cfg)?;
    let sink = open_sink(cfg, inp)?;
    let dir = guidance_run::RunDirWriter::live(&cfg.out)?;
    let shown_out = cfg.out.display().to_string();
    let (tx, rx) = live_run::channel();
    std::thread::scope(|scope| {
        let writer = std::thread::Builder::new()
            .name("live-run".into())
            .spawn_scoped(scope, || live_run::write(inp.db, inp.map, dir, rx))
            .map_err(|e| WatchError::Io {
                path: shown_out.clone(),
                source: e,
            })?;
        let looped = watch_loop(cfg, inp, &tx, input, sink);
        drop(tx);
        let written = match writer.join() {
            Ok(r) => r,
            Err(_) => return Err(WatchError::Writer("it panicked".into())),
        };
        // The writer's own error first: the loop's is then only that the writer stopped.
        written?;
        let mut outcome = looped?;
        outcome.out = shown_out;
        Ok(outcome)
    })
}

fn watch_loop(
    cfg: &Config,
    inp: &Inputs,
    tx: &std::sync::mpsc::SyncSender<live_run::ToWriter>,
    mut input: Input,
    sink: Option<foxglove_sink::FoxgloveSink>,
) -> Result<Outcome, WatchError> {
    use live_run::ToWriter;
    let send = |m: ToWriter| {
        tx.send(m)
            .map_err(|_| WatchError::Writer("see its error below".into()))
    };
    let mut w = watcher::Watcher::new(
        inp.db,
        inp.map,
        &inp.geometry,
        inp.unit_names.clone(),
        inp.offsets_mm.clone(),
        cfg.rules.clone(),
        inp.predicted.as_ref(),
    );
    let mut buses = BusNames::default();
    let mut outcome = Outcome::default();
    let mut fresh: Vec<AlertRow> = Vec::new();
    let mut last_data = Instant::now();
    let mut last_flush = Instant::now();
    let mut last_status: Option<Instant> = None;
    let mut flushes = 0u64;
    let mut sent_buses = 0;
    let stdout = std::io::stdout();
    let status_on = cfg.status;

    let facts = |input: &Input, flushes: u64, state: LiveState| -> live_run::Facts {
        let mut inputs = Vec::new();
        let (log, format, header) = match input {
            Input::Follow {
                follower,
                reader,
                path,
                ..
            } => {
                let (bytes, sha256) = follower.digest();
                inputs.push(InputFile {
                    path: guidance_run::portable_path(path),
                    sha256,
                    bytes,
                    role: Some(InputRole::Log),
                });
                (
                    path.clone(),
                    reader.as_ref().map_or(LogFormat::Candump, |r| r.format()),
                    reader.as_ref().and_then(|r| r.header_start_ns()),
                )
            }
            #[cfg(target_os = "linux")]
            Input::Iface(i) => (PathBuf::from(i.name()), LogFormat::Candump, None),
        };
        inputs.extend(inp.inputs.iter().cloned());
        live_run::Facts {
            log,
            format,
            inputs,
            header_start_ns: header,
            live: LiveDetails {
                state,
                flushes,
                flush_interval_s: cfg.flush_s,
                flushed_unix_ns: now_unix_ns(),
            },
        }
    };

    send(ToWriter::Checkpoint(facts(&input, 0, LiveState::Cut)))?;
    // Why the watch is closing: set, the loop runs once more to take the last line of the
    // log that has no newline yet (ingest reads such a line too), then ends.
    let mut closing: Option<&'static str> = None;
    let ended = loop {
        if closing.is_none() && stop::requested() {
            closing = Some("stopped");
        }
        let mut records: Vec<Record> = Vec::new();
        let event = match &mut input {
            Input::Follow {
                follower,
                reader,
                format,
                path,
            } => {
                let shown = path.display().to_string();
                let mut err = None;
                let finishing = closing.is_some();
                let ev = follower
                    .poll_or_finish(finishing, &mut |line, lineno| {
                        if err.is_some() {
                            return;
                        }
                        if reader.is_none() {
                            if crate::blank(line) {
                                return;
                            }
                            let f = match format {
                                Some(f) => *f,
                                None => match LineReader::detect(line, &shown) {
                                    Ok(f) => f,
                                    Err(e) => {
                                        err = Some(e);
                                        return;
                                    }
                                },
                            };
                            match LineReader::new(f) {
                                Some(r) => *reader = Some(r),
                                None => {
                                    err = Some(IngestError::UnknownFormat {
                                        path: shown.clone(),
                                        why: format!(
                                            "a {} file; watch follows text logs (candump, ASC, TRC)",
                                            f.name()
                                        ),
                                    });
                                    return;
                                }
                            }
                        }
                        let r = reader.as_mut().expect("made above");
                        if let Some(rec) = r.record(line, lineno, &mut buses) {
                            records.push(rec);
                        }
                    })
                    .map_err(|source| WatchError::Io {
                        path: shown.clone(),
                        source,
                    })?;
                if let Some(e) = err {
                    return Err(WatchError::Log(e));
                }
                if let follow::Event::Replaced(why) = &ev {
                    // A new file is a new log: its header is read again.
                    *reader = format.and_then(LineReader::new);
                    let a = w.alert(
                        kind::FILE_REPLACED,
                        format!("{shown}: {why}; read again from its start"),
                    );
                    fresh.push(a);
                }
                ev
            }
            #[cfg(target_os = "linux")]
            Input::Iface(i) => i.poll(&mut buses, &mut records)?,
        };
        let quiet = records.is_empty();
        if !quiet {
            last_data = Instant::now();
        }
        if buses.names().len() != sent_buses {
            sent_buses = buses.names().len();
            send(ToWriter::Buses(buses.clone()))?;
        }
        for rec in records {
            if let Record::Frame(f) = &rec {
                outcome.frames += 1;
                let update = w.frame(f, &mut fresh);
                if let Some(s) = &sink {
                    live_sink(s, &w, update, f.t_ns);
                    for a in &fresh {
                        s.alert(a, f.t_ns);
                    }
                }
            }
            send(ToWriter::Record(rec))?;
            emit(
                cfg,
                &stdout,
                &mut fresh,
                &mut outcome,
                tx,
                status_on && last_status.is_some(),
            )?;
        }
        // A bus quiet as a whole (a logger stalled, a bus off): the units silent by the wall
        // clock since the last frame. Not with --idle-exit-s, where quiet is the log's end.
        if cfg.idle_exit_s.is_none() && event == follow::Event::Idle && quiet {
            w.idle(last_data.elapsed().as_secs_f64(), &mut fresh);
        }
        // Alerts raised without a frame (a file replaced, a bus quiet) go to Foxglove too.
        if let Some(s) = &sink {
            for a in &fresh {
                s.alert(a, (a.t_log_s * 1e9).round() as i64);
            }
        }
        emit(
            cfg,
            &stdout,
            &mut fresh,
            &mut outcome,
            tx,
            status_on && last_status.is_some(),
        )?;
        if last_flush.elapsed().as_secs_f64() >= cfg.flush_s {
            flushes += 1;
            send(ToWriter::Checkpoint(facts(&input, flushes, LiveState::Cut)))?;
            last_flush = Instant::now();
        }
        if status_on && last_status.is_none_or(|t| t.elapsed() >= STATUS_EVERY) {
            let line = status::line(
                w.speed_kmh(),
                w.distance_m(),
                w.t_s,
                &w.margins(),
                outcome.alerts.len() as u64,
            );
            let mut e = std::io::stderr().lock();
            let _ = write!(e, "\r\x1b[K{line}");
            let _ = e.flush();
            last_status = Some(Instant::now());
        }
        if let Some(why) = closing {
            break why;
        }
        if let Some(idle) = cfg.idle_exit_s {
            if last_data.elapsed().as_secs_f64() >= idle {
                closing = Some("idle");
                continue;
            }
        }
        if event == follow::Event::Idle {
            std::thread::sleep(POLL);
        }
    };
    if status_on {
        let _ = write!(std::io::stderr(), "\r\x1b[K");
    }
    // The MCAP's summary written, or why not, before the run directory says closed.
    if let Some(s) = sink {
        s.close()?;
    }
    send(ToWriter::Close(facts(
        &input,
        flushes + 1,
        LiveState::Closed,
    )))?;
    outcome.ended = ended;
    Ok(outcome)
}

/// The source opened and its `--format` checked: before the run directory replaces `--out`,
/// so a usage error leaves an earlier output as it was.
fn open_input(cfg: &Config) -> Result<Input, WatchError> {
    let input = match &cfg.source {
        Source::Follow { path, format } => Input::Follow {
            follower: follow::Follower::new(path),
            reader: format.and_then(LineReader::new),
            format: *format,
            path: path.clone(),
        },
        #[cfg(target_os = "linux")]
        Source::Iface(name) => Input::Iface(iface::Iface::open(name)?),
        #[cfg(not(target_os = "linux"))]
        Source::Iface(name) => {
            return Err(WatchError::Usage(format!(
                "{name}: --iface needs Linux SocketCAN, and this build is for {}; follow the logger's file with --follow",
                std::env::consts::OS
            )))
        }
    };
    if let Some(f) = cfg.source_format() {
        if LineReader::new(f).is_none() {
            return Err(WatchError::Usage(format!(
                "--format {}: watch follows text logs (candump, asc, trc)",
                f.name()
            )));
        }
    }
    Ok(input)
}

/// Foxglove's server bound and the MCAP created, where asked: before `--out` is replaced.
fn open_sink(
    cfg: &Config,
    inp: &Inputs,
) -> Result<Option<foxglove_sink::FoxgloveSink>, WatchError> {
    let sink = match (&cfg.foxglove, &cfg.mcap) {
        (None, None) => None,
        (serve, mcap) => {
            let end_names: Vec<[String; 2]> = (0..inp.geometry.magnets.len())
                .map(|m| [inp.geometry.end_name(m, 0), inp.geometry.end_name(m, 1)])
                .collect();
            let s = foxglove_sink::FoxgloveSink::start(
                serve.as_ref().map(|(h, p)| (h.as_str(), *p)),
                mcap.as_deref(),
                &inp.unit_names,
                &end_names,
            )?;
            if let (Some((host, _)), Some(port)) = (serve, s.port()) {
                // Said on stderr so a person (or a test) knows where to connect.
                eprintln!("foxglove: serving ws://{host}:{port} (Open connection, Foxglove WebSocket; layout data/foxglove/guidance-watch.json)");
            }
            Some(s)
        }
    };
    Ok(sink)
}

/// A frame's update to the live channels: the unit and its magnet's ends, or the speed.
fn live_sink(
    s: &foxglove_sink::FoxgloveSink,
    w: &watcher::Watcher,
    update: watcher::Update,
    t_ns: i64,
) {
    match update {
        watcher::Update::Unit(u) => {
            let now = w.unit_now(u);
            s.unit(u, t_ns, now.gap_mm, now.current_a, now.voltage_v);
            if let Some(m) = w.magnet_of(u) {
                for k in 0..2 {
                    if let Some(g) = w.ends[m][k].gap_mm {
                        s.end(m, k, t_ns, g, g - w.clearance_mm());
                    }
                }
            }
        }
        watcher::Update::Speed => s.speed(t_ns, w.speed_kmh(), w.distance_m()),
        watcher::Update::Other => {}
    }
}

impl Config {
    fn source_format(&self) -> Option<LogFormat> {
        match &self.source {
            Source::Follow { format, .. } => *format,
            Source::Iface(_) => None,
        }
    }
}

fn blank(line: &[u8]) -> bool {
    line.iter().all(|b| b.is_ascii_whitespace())
}

/// The alerts raised since the last call: to stdout (a JSON line each, or a short line for a
/// person, the status line cleared first), to the run directory, and kept.
fn emit(
    cfg: &Config,
    stdout: &std::io::Stdout,
    fresh: &mut Vec<AlertRow>,
    outcome: &mut Outcome,
    tx: &std::sync::mpsc::SyncSender<live_run::ToWriter>,
    status_shown: bool,
) -> Result<(), WatchError> {
    if fresh.is_empty() {
        return Ok(());
    }
    if status_shown {
        let _ = write!(std::io::stderr(), "\r\x1b[K");
    }
    let mut out = stdout.lock();
    for a in fresh.drain(..) {
        let text = if cfg.json {
            serde_json::to_string(&a).expect("an alert serialises")
        } else {
            person_line(&a)
        };
        // A closed stdout (a pipe whose reader left) stops nothing: the run directory has it.
        let _ = writeln!(out, "{text}");
        tx.send(live_run::ToWriter::Alert(a.clone()))
            .map_err(|_| WatchError::Writer("see its error below".into()))?;
        outcome.alerts.push(a);
    }
    let _ = out.flush();
    Ok(())
}

/// `[  28.31 s] CLEARANCE t1-l front: 2.95 mm, within the 3.00 mm clearance (74.9 km/h, 312.4 m)`
pub fn person_line(a: &AlertRow) -> String {
    let at = match (a.speed_kmh, a.distance_m) {
        (Some(v), Some(d)) => format!(" ({v:.1} km/h, {d:.1} m)"),
        (Some(v), None) => format!(" ({v:.1} km/h)"),
        _ => String::new(),
    };
    format!(
        "[{:8.2} s] {} {}{at}",
        a.t_s,
        a.kind.to_uppercase().replace('_', " "),
        a.message
    )
}

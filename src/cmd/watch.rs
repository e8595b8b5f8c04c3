//! `guidance watch`: a log followed as it grows (or a SocketCAN bus), checked live against the
//! friction risk: alerts on stdout, a live run directory, a status line.

use crate::cmd::simulate::{load_model, ModelArgs};
use crate::exit::{self, Failure};
use crate::progress::Progress;
use anyhow::Result;
use guidance_compare::risk::{CalibrationFile, RiskOptions};
use guidance_ingest::LogFormat;
use guidance_run::InputRole;
use guidance_watch::band::BandRule;
use guidance_watch::{AlertRules, Config, Source, WatchError};
use std::io::IsTerminal;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// A log to follow as it grows, like `tail -F` (candump -l, Vector ASC or PEAK TRC): a
    /// partial last line waits for its end; a truncated or replaced file is read again; a
    /// pipe as /dev/stdin or `-` (Unix), followed to its end.
    #[arg(long, required_unless_present = "iface", conflicts_with = "iface")]
    follow: Option<PathBuf>,
    /// A SocketCAN interface to read (Linux), as `capture` reads it.
    #[arg(long)]
    iface: Option<String>,
    /// The log's format instead of detecting it from its first line: candump, asc or trc.
    #[arg(long)]
    format: Option<LogFormat>,
    /// The live run directory: frames, signals, units, speed, alerts.parquet and the manifest,
    /// flushed as it goes (replaced only where guidance wrote it).
    #[arg(long)]
    out: PathBuf,
    /// `calibration.json` from `validate`/`compare` of this vehicle: its sensor offsets are
    /// removed before the end gaps are placed.
    #[arg(long)]
    calibration: Option<PathBuf>,
    /// A `guidance risk` output directory: an end measured worse than its prediction at the
    /// current speed by more than its uncertainty raises `worse_than_predicted`.
    #[arg(long, value_name = "RISK_DIR")]
    risk: Option<PathBuf>,
    /// Serve the live channels over Foxglove's WebSocket protocol (e.g. 127.0.0.1:8765; port 0
    /// picks a free one, said on stderr): a channel per unit, the speed, each end's margin, the
    /// alerts as foxglove.Log.
    #[arg(long, value_name = "HOST:PORT")]
    foxglove: Option<String>,
    /// Write the same channels to an MCAP file as they come (replaced only when guidance
    /// wrote it).
    #[arg(long, value_name = "FILE")]
    mcap: Option<PathBuf>,
    /// Print each alert as a JSON line on stdout.
    #[arg(long)]
    json: bool,
    /// Close when no frame has come for this long (s); default: follow until Ctrl-C/SIGTERM.
    #[arg(long, value_name = "S")]
    idle_exit_s: Option<f64>,
    /// Interval between the run directory's flushes (s).
    #[arg(long, default_value_t = 2.0)]
    flush_s: f64,
    /// Clearance and watch band (`clearance_mm`, `watch_mm`).
    #[arg(long, default_value = crate::defaults::CLEARANCE)]
    defaults: PathBuf,
    /// Samples in a row an end must be past a threshold to raise (or back, to clear) an alert.
    #[arg(long, default_value_t = 2)]
    debounce: u32,
    /// How far above a threshold an end must come back to clear its alert (mm).
    #[arg(long, default_value_t = 0.2)]
    hysteresis_mm: f64,
    /// A unit is silent after this many of its own update intervals without a frame (or as
    /// many frames with its rolling counter stopped).
    #[arg(long, default_value_t = 5.0)]
    silent_intervals: f64,
    /// `worse_than_predicted` below the prediction by more than this many of the end's sigmas.
    #[arg(long, default_value_t = 3.0)]
    k_sigma: f64,
    /// Signal database (DBC).
    #[arg(long, default_value = crate::defaults::DBC)]
    dbc: PathBuf,
    /// Unit map: which message is which control unit, and the speed.
    #[arg(long, default_value = crate::defaults::UNIT_MAP)]
    map: PathBuf,
    #[command(flatten)]
    model: ModelArgs,
}

pub fn run(mut a: Args, progress: &Progress) -> Result<i32> {
    a.follow = a.follow.map(super::log_arg).transpose()?;
    let (text, entry) = crate::defaults::read(&a.defaults)?;
    let opts = RiskOptions::parse(&text, &entry.path).map_err(exit::compare)?;
    if !(a.flush_s > 0.0 && a.flush_s.is_finite()) {
        return Err(Failure::Usage("--flush-s must be a positive number".into()).into());
    }
    if a.idle_exit_s.is_some_and(|s| !(s >= 0.0)) {
        return Err(Failure::Usage("--idle-exit-s must be a number >= 0".into()).into());
    }
    let mut inputs: Vec<&std::path::Path> = Vec::new();
    inputs.extend(a.follow.as_deref());
    inputs.extend(a.calibration.as_deref());
    inputs.extend(a.risk.as_deref());
    guidance_run::check_holds_no_input(&a.out, &inputs).map_err(exit::output)?;
    let foxglove = a.foxglove.as_deref().map(host_port).transpose()?;
    if let Some(p) = &a.mcap {
        guidance_run::check_file_replaceable(p, |p| {
            guidance_watch::foxglove_sink::is_watch_mcap(p)
                || guidance_ingest::mcap_export::is_guidance_mcap(p)
        })
        .map_err(exit::output)?;
    }
    let (db, dbc_input) = crate::cmd::ingest::load_dbc(&a.dbc)?;
    let (map, map_input) = crate::cmd::ingest::load_map(&a.map, &db)?;
    let (vehicle, line) = load_model(&a.model)?;
    let calibration = a
        .calibration
        .as_deref()
        .map(CalibrationFile::load)
        .transpose()
        .map_err(exit::compare)?;
    if let Some(c) = &calibration {
        if c.vehicle != vehicle.name {
            return Err(Failure::Data(format!(
                "the calibration is of vehicle {:?}, the model is {:?}: calibrate this vehicle first",
                c.vehicle, vehicle.name
            ))
            .into());
        }
    }
    let unit_names: Vec<String> = vehicle.units.iter().map(|u| u.name.clone()).collect();
    let offsets_mm = unit_names
        .iter()
        .map(|u| calibration.as_ref().map_or(0.0, |c| c.offset_mm(u)))
        .collect();
    let start_s = a
        .model
        .start_m
        .unwrap_or_else(|| vehicle.default_start_s_m());
    let geometry = guidance_watch::ends::EndGeometry::new(&vehicle, &line, start_s);
    let predicted = match &a.risk {
        None => None,
        Some(dir) => {
            let units_of = |magnet: &str, end: &str| {
                let m = vehicle.magnets.iter().find(|m| m.name == magnet)?;
                let [f, b] = m.units.map(|u| vehicle.units[u].name.clone());
                Some(if end == "front" { (f, b) } else { (b, f) })
            };
            Some(
                guidance_watch::predicted::Predicted::load(dir, units_of).map_err(|e| match e {
                    guidance_watch::predicted::PredictedError::Io { ref source, .. }
                        if source.kind() == std::io::ErrorKind::NotFound =>
                    {
                        Failure::NoInput(e.to_string())
                    }
                    e => Failure::Data(e.to_string()),
                })?,
            )
        }
    };
    let source = match (&a.follow, &a.iface) {
        (Some(p), _) => Source::Follow {
            path: p.clone(),
            format: a.format,
        },
        (None, Some(i)) => Source::Iface(i.clone()),
        (None, None) => unreachable!("clap requires one"),
    };
    let cfg = Config {
        source,
        out: a.out.clone(),
        json: a.json,
        status: !progress.quiet && std::io::stderr().is_terminal(),
        idle_exit_s: a.idle_exit_s,
        flush_s: a.flush_s,
        rules: AlertRules {
            clearance_mm: opts.clearance_mm,
            watch_mm: opts.watch_mm,
            band: BandRule {
                debounce: a.debounce,
                hysteresis: a.hysteresis_mm,
            },
            silent_intervals: a.silent_intervals,
            k_sigma: a.k_sigma,
        },
        foxglove,
        mcap: a.mcap.clone(),
    };
    let inp = guidance_watch::Inputs {
        db: &db,
        map: &map,
        inputs: vec![
            dbc_input.with_role(InputRole::Dbc),
            map_input.with_role(InputRole::Map),
        ],
        geometry,
        unit_names,
        offsets_mm,
        predicted,
    };
    guidance_watch::stop::install();
    let outcome = guidance_watch::run(&cfg, &inp).map_err(watch_failure)?;
    if !progress.quiet {
        eprintln!(
            "{} frames, {} alerts ({}) -> {}",
            outcome.frames,
            outcome.alerts.len(),
            outcome.ended,
            outcome.out
        );
    }
    Ok(outcome.code())
}

/// `HOST:PORT` (the host may be a bracketed IPv6 address).
fn host_port(s: &str) -> Result<(String, u16)> {
    let bad = || {
        Failure::Usage(format!(
            "--foxglove {s}: expected HOST:PORT, e.g. 127.0.0.1:8765"
        ))
    };
    let (host, port) = s.rsplit_once(':').ok_or_else(bad)?;
    let port: u16 = port.parse().map_err(|_| bad())?;
    let host = host.trim_start_matches('[').trim_end_matches(']');
    if host.is_empty() {
        return Err(bad().into());
    }
    Ok((host.to_string(), port))
}

fn watch_failure(e: WatchError) -> anyhow::Error {
    match e {
        WatchError::Log(e) => exit::ingest(e).into(),
        WatchError::Output(e) => exit::output(e).into(),
        WatchError::Usage(m) => Failure::Usage(m).into(),
        e @ WatchError::Io { .. } | e @ WatchError::Writer(_) => Failure::Io(e.to_string()).into(),
    }
}

//! `guidance simulate` and `guidance sweep`: the guidance dynamics model into run directories.

use crate::exit::Failure;
use crate::progress::Progress;
use anyhow::Result;
use guidance_model::solver::Method;
use guidance_model::{Line, SimConfig, SpeedProfile, Vehicle};
use guidance_run::{files, InputFile, InputRole, SpeedSource};
use guidance_simrun::{SimRunJob, SimSummary};
use rayon::prelude::*;
use std::path::PathBuf;

/// Model samples per second where `--rate` is not given (synth: [`SYNTH_RATE_HZ`]).
pub const DEFAULT_RATE_HZ: f64 = 50.0;
/// What synth renders its bus frames from: 100 Hz, finer than the fastest unit update.
pub const SYNTH_RATE_HZ: f64 = 100.0;

#[derive(clap::Args, Clone)]
pub struct ModelArgs {
    /// Vehicle topology and parameters (TOML).
    #[arg(long, default_value = crate::defaults::VEHICLE)]
    pub vehicle: PathBuf,
    /// Line geometry (TOML).
    #[arg(long, default_value = crate::defaults::LINE)]
    pub line: PathBuf,
    /// Override a parameter: `--set load_split=0.03 --set sensor_offset_mm.t1-lf=0.4`.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Output samples per second [default: 50; synth renders its frames from 100].
    #[arg(long)]
    pub rate: Option<f64>,
    /// Front frame's arc position at t = 0 (m); default: as early as the vehicle fits.
    #[arg(long)]
    pub start_m: Option<f64>,
    /// Solver: rosw (Rosenbrock-W 3(2), linearly implicit: the magnets' fast control modes do
    /// not bound its step), bs3 (Bogacki-Shampine 3(2), explicit) or dopri5 (Dormand-Prince
    /// 5(4), explicit).
    #[arg(long, default_value = "rosw")]
    pub solver: Method,
}

impl ModelArgs {
    /// The simulation settings these flags ask for.
    pub fn sim_config(&self) -> SimConfig {
        SimConfig {
            rate_hz: self.rate.unwrap_or(DEFAULT_RATE_HZ),
            start_s_m: self.start_m,
            method: self.solver,
            ..SimConfig::default()
        }
    }
}

#[derive(clap::Args)]
pub struct Args {
    #[command(flatten)]
    pub model: ModelArgs,
    /// Constant speed (km/h); the run lasts until the vehicle reaches the line's end.
    #[arg(long, conflicts_with = "speed_from")]
    pub speed_kmh: Option<f64>,
    /// Drive by the speed measured in a run directory (its speed.parquet).
    #[arg(long)]
    pub speed_from: Option<PathBuf>,
    /// Longest gap between measured speed samples that is bridged (s).
    #[arg(long, default_value_t = 2.0)]
    pub max_speed_gap_s: f64,
    /// Run length for --speed-kmh (s); default: to the line's end.
    #[arg(long)]
    pub duration_s: Option<f64>,
    /// Run directory: units, speed, bodies, edges, manifest (replaced only where guidance
    /// wrote it).
    #[arg(long)]
    pub out: PathBuf,
    /// Print a JSON summary on stdout.
    #[arg(long)]
    pub json: bool,
}

#[derive(clap::Args)]
pub struct SweepArgs {
    #[command(flatten)]
    pub model: ModelArgs,
    /// Speeds in km/h, one run each, in parallel.
    #[arg(long, value_delimiter = ',', required = true)]
    pub speeds: Vec<f64>,
    /// Parent directory: one `speed_kmh=V` run directory per speed.
    #[arg(long)]
    pub out: PathBuf,
    /// Print a JSON summary on stdout.
    #[arg(long)]
    pub json: bool,
}

pub fn load_model(a: &ModelArgs) -> Result<(Vehicle, Line)> {
    load_model_with_inputs(a).map(|(v, l, _)| (v, l))
}

/// The model and the manifest entries of the vehicle and line files it was read from (each
/// read once: what is hashed is what was parsed).
pub fn load_model_with_inputs(a: &ModelArgs) -> Result<(Vehicle, Line, [InputFile; 2])> {
    let (text, vehicle_input) = crate::defaults::read(&a.vehicle)?;
    let mut vehicle =
        Vehicle::parse(&text, &vehicle_input.path).map_err(|e| Failure::Data(e.to_string()))?;
    for kv in &a.set {
        let (k, v) = kv
            .split_once('=')
            .ok_or_else(|| Failure::Usage(format!("--set {kv}: expected KEY=VALUE")))?;
        let v: f64 = v
            .trim()
            .parse()
            .map_err(|_| Failure::Usage(format!("--set {kv}: value is not a number")))?;
        vehicle
            .set(k.trim(), v)
            .map_err(|e| Failure::Usage(e.to_string()))?;
    }
    let (text, line_input) = crate::defaults::read(&a.line)?;
    let line = Line::parse(&text, &line_input.path).map_err(|e| Failure::Data(e.to_string()))?;
    Ok((
        vehicle,
        line,
        [
            vehicle_input.with_role(InputRole::Vehicle),
            line_input.with_role(InputRole::Line),
        ],
    ))
}

/// Simulates into a run directory with a progress bar.
pub fn simulate_run(job: &SimRunJob, progress: &Progress, label: &str) -> Result<SimSummary> {
    let bar = progress.steps(1000, label);
    let r = guidance_simrun::simulate_run(job, &mut |f| bar.set_position((f * 1000.0) as u64));
    bar.finish_and_clear();
    Ok(r.map_err(crate::exit::simulation)?)
}

/// Constant-speed run to the line's end (or for `duration`).
fn constant_profile(
    vehicle: &Vehicle,
    line: &Line,
    kmh: f64,
    duration: Option<f64>,
    start: Option<f64>,
) -> Result<SpeedProfile> {
    if !(kmh.is_finite() && kmh > 0.0) {
        return Err(Failure::Usage(format!("--speed-kmh must be positive, got {kmh}")).into());
    }
    let start = start.unwrap_or_else(|| vehicle.default_start_s_m());
    match duration {
        Some(secs) => SpeedProfile::constant(kmh / 3.6, secs),
        None => SpeedProfile::constant_to_line_end(vehicle, line, kmh / 3.6, start),
    }
    .map_err(|e| Failure::Usage(e.to_string()).into())
}

pub fn run(a: Args, progress: &Progress) -> Result<i32> {
    let (vehicle, line, model_inputs) = load_model_with_inputs(&a.model)?;
    let (speed, source, extra) = match (&a.speed_kmh, &a.speed_from) {
        (Some(kmh), None) => (
            constant_profile(&vehicle, &line, *kmh, a.duration_s, a.model.start_m)?,
            SpeedSource::ConstantKmh(*kmh),
            None,
        ),
        (None, Some(run)) => (
            {
                guidance_run::check_holds_no_input(&a.out, &[run]).map_err(crate::exit::output)?;
                guidance_simrun::speed_from_run(run, a.max_speed_gap_s)
                    .map_err(crate::exit::simulation)?
            },
            SpeedSource::FromRun(run.display().to_string()),
            Some(run.join(files::SPEED)),
        ),
        _ => return Err(Failure::Usage("give --speed-kmh V or --speed-from RUN".into()).into()),
    };
    let job = SimRunJob {
        vehicle: &vehicle,
        line: &line,
        model_inputs: &model_inputs,
        speed: &speed,
        config: a.model.sim_config(),
        overrides: &a.model.set,
        speed_source: source,
        speed_table: extra,
        out: &a.out,
        shown: None,
    };
    let summary = simulate_run(&job, progress, "simulate")?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        eprintln!(
            "{} samples, {} solver steps, closest magnet end {:.3} mm ({}); {} -> {}",
            summary.samples,
            summary.solver_steps,
            summary.min_edge_gap_mm,
            summary.min_edge_at,
            summary.contact_text(),
            a.out.display()
        );
    }
    Ok(crate::exit::OK)
}

pub fn sweep(a: SweepArgs, progress: &Progress) -> Result<i32> {
    let (vehicle, line, model_inputs) = load_model_with_inputs(&a.model)?;
    let results: Vec<Result<SimSummary>> = a
        .speeds
        .par_iter()
        .map(|&kmh| {
            let speed = constant_profile(&vehicle, &line, kmh, None, a.model.start_m)?;
            let out = a.out.join(format!("speed_kmh={kmh}"));
            let job = SimRunJob {
                vehicle: &vehicle,
                line: &line,
                model_inputs: &model_inputs,
                speed: &speed,
                config: a.model.sim_config(),
                overrides: &a.model.set,
                speed_source: SpeedSource::ConstantKmh(kmh),
                speed_table: None,
                out: &out,
                shown: None,
            };
            let mut s = simulate_run(&job, progress, &format!("{kmh} km/h"))?;
            s.speed_kmh = Some(kmh);
            Ok(s)
        })
        .collect();
    let mut out = Vec::new();
    for r in results {
        out.push(r?);
    }
    if a.json {
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        for s in &out {
            eprintln!(
                "{} km/h: closest magnet end {:.3} mm ({}); {} -> {}",
                s.speed_kmh.unwrap_or(f64::NAN),
                s.min_edge_gap_mm,
                s.min_edge_at,
                s.contact_text(),
                s.out
            );
        }
    }
    Ok(crate::exit::OK)
}

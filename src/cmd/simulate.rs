//! `guidance simulate` and `guidance sweep`: the guidance dynamics model into run directories.

use crate::exit::Failure;
use crate::progress::Progress;
use crate::sim_tables::SimTables;
use anyhow::{Context, Result};
use guidance_model::contact::{closer_end, ClosestEnd, ContactTally};
use guidance_model::solver::Method;
use guidance_model::{simulate_streamed, Line, SimConfig, SpeedProfile, Vehicle};
use guidance_run::{
    files, InputFile, InputRole, Manifest, RunDirWriter, SegmentRecord, SimulatedDetails,
    SpeedSource,
};
use rayon::prelude::*;
use std::path::{Path, PathBuf};

#[derive(clap::Args, Clone)]
pub struct ModelArgs {
    /// Vehicle topology and parameters.
    #[arg(long, default_value = crate::defaults::VEHICLE)]
    pub vehicle: PathBuf,
    /// Line geometry.
    #[arg(long, default_value = crate::defaults::LINE)]
    pub line: PathBuf,
    /// Override a parameter: `--set load_split=0.03 --set sensor_offset_mm.t1-lf=0.4`.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Output samples per second.
    #[arg(long, default_value_t = 50.0)]
    pub rate: f64,
    /// Front frame's arc position at t = 0 (m); default: as early as the vehicle fits.
    #[arg(long)]
    pub start_m: Option<f64>,
    /// Runge-Kutta pair: bs3 (Bogacki-Shampine 3(2), fastest here) or dopri5 (Dormand-Prince 5(4)).
    #[arg(long, default_value = "bs3")]
    pub solver: Method,
}

impl ModelArgs {
    /// The simulation settings these flags ask for.
    pub fn sim_config(&self) -> SimConfig {
        SimConfig {
            rate_hz: self.rate,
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
    #[arg(long)]
    pub out: PathBuf,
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

/// The measured speed of a run directory as a profile.
pub fn speed_from_run(run: &Path, max_gap_s: f64) -> Result<SpeedProfile> {
    let path = run.join(files::SPEED);
    if !path.exists() {
        return Err(Failure::NoInput(format!(
            "{}: no speed table (ingest with a unit map that names the speed message)",
            path.display()
        ))
        .into());
    }
    let rows = guidance_run::read_speed(&path).map_err(|e| Failure::Data(e.to_string()))?;
    let mut samples: Vec<(f64, f64)> = rows.iter().map(|r| (r.t_s, r.speed_mps)).collect();
    // Arrival order may go backwards by a frame or two: the profile wants time order.
    samples.sort_by(|a, b| a.0.total_cmp(&b.0));
    SpeedProfile::from_samples(&samples, max_gap_s)
        .map_err(|e| Failure::Data(format!("{}: {e}", path.display())).into())
}

/// One simulated run directory to make: the model, what drives it and where it goes.
pub struct SimRun<'a> {
    pub vehicle: &'a Vehicle,
    pub line: &'a Line,
    /// The vehicle and line files' manifest entries, as `load_model_with_inputs` read them.
    pub model_inputs: &'a [InputFile; 2],
    pub speed: &'a SpeedProfile,
    pub model: &'a ModelArgs,
    /// How the speed was given, for the manifest.
    pub speed_source: SpeedSource,
    /// Inputs besides the vehicle and line files, hashed into the manifest.
    pub extra_inputs: Vec<PathBuf>,
    pub out: &'a Path,
    /// The enclosing output being written (`validate`'s), so inputs under it are recorded by
    /// their final names.
    pub shown: Option<&'a RunDirWriter>,
}

/// Simulates and writes the run directory, the tables filled while the solver runs and no
/// sample kept (memory flat however long the run); returns the summary the commands print.
pub fn simulate_run(job: &SimRun, progress: &Progress, label: &str) -> Result<serde_json::Value> {
    let (vehicle, line, a, out) = (job.vehicle, job.line, job.model, job.out);
    let dir = RunDirWriter::create(out).map_err(crate::exit::output)?;
    let mut tables = SimTables::create(&dir, vehicle).map_err(|e| Failure::Io(e.to_string()))?;
    let bar = progress.steps(1000, label);
    let mut tally = ContactTally::new(vehicle);
    let mut closest = None;
    let (mut count, mut first, mut last) = (0u64, None, None);
    let r = simulate_streamed(
        vehicle,
        line,
        job.speed,
        &a.sim_config(),
        |f| bar.set_position((f * 1000.0) as u64),
        |sample| {
            tables.push(&sample);
            tally.push(&sample);
            closest = closer_end(closest, &sample);
            count += 1;
            first.get_or_insert(sample.t_s);
            last = Some((sample.t_s, sample.obs.s_front_m));
        },
    )
    .map_err(|e| Failure::Data(e.to_string()));
    bar.finish_and_clear();
    let r = r?;
    tables
        .finish(&dir)
        .map_err(|e| Failure::Io(e.to_string()))?;
    let contact = tally.summary();
    let mut m = Manifest::new(guidance_run::RunKind::Simulated);
    // Vehicle and line as read (a file, or the embedded default), then the other inputs.
    m.inputs.extend(job.model_inputs.iter().cloned());
    for p in &job.extra_inputs {
        // The inputs besides vehicle and line are the measured speed (`--speed-from`).
        let mut input = InputFile::hash(p)
            .with_context(|| format!("{}: cannot hash input", p.display()))?
            .with_role(InputRole::Speed);
        if let Some(shown) = &job.shown {
            input.path = shown.shown(p).display().to_string();
        }
        m.inputs.push(input);
    }
    m.t_first_s = first.unwrap_or(0.0);
    m.t_last_s = last.map_or(0.0, |l| l.0);
    m.counts.insert("samples".into(), count);
    m.counts
        .insert("solver_steps".into(), r.stats.accepted as u64);
    m.counts
        .insert("solver_rejected".into(), r.stats.rejected as u64);
    m.counts
        .insert("rhs_evaluations".into(), r.stats.evaluations as u64);
    let details = SimulatedDetails {
        vehicle: vehicle.name.clone(),
        line: line.name.clone(),
        line_length_m: line.length(),
        line_segments: line
            .segments
            .iter()
            .map(|s| SegmentRecord {
                name: s.name.clone(),
                kind: s.kind.to_string(),
                s0_m: s.s0,
                length_m: s.length,
                curvature_start_per_m: s.kappa0,
                curvature_end_per_m: s.kappa1,
                cant_start_rad: s.theta0,
                cant_end_rad: s.theta1,
            })
            .collect(),
        total_mass_kg: vehicle.total_mass(),
        speed: job.speed_source.clone(),
        start_s_m: r.start_s_m,
        rate_hz: a.rate,
        solver: Some(a.solver.name().to_string()),
        overrides: a.set.clone(),
        distance_m: last.map_or(0.0, |l| l.1 - r.start_s_m),
        contact: serde_json::to_value(&contact)?,
    };
    m.details = serde_json::to_value(&details)?;
    m.parameters = serde_json::to_value(&vehicle.table)?;
    m.write(&dir.path(files::MANIFEST))
        .map_err(|e| Failure::Io(format!("{}: {e}", out.display())))?;
    dir.commit().map_err(crate::exit::output)?;
    let (min_edge, where_) = min_edge(vehicle, closest);
    let summary = serde_json::json!({"out": out.display().to_string(), "samples": count, "solver_steps": r.stats.accepted, "min_edge_gap_mm": min_edge * 1e3, "min_edge_at": where_, "contact": contact});
    Ok(summary)
}

fn min_edge(vehicle: &Vehicle, closest: Option<ClosestEnd>) -> (f64, String) {
    match closest {
        Some(c) => (
            c.gap_m,
            format!(
                "{} {} end, t = {:.2} s",
                vehicle.magnets[c.magnet].name,
                ["front", "back"][c.end],
                c.t_s
            ),
        ),
        None => (f64::INFINITY, String::new()),
    }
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
            vec![],
        ),
        (None, Some(run)) => (
            {
                guidance_run::check_holds_no_input(&a.out, &[run]).map_err(crate::exit::output)?;
                speed_from_run(run, a.max_speed_gap_s)?
            },
            SpeedSource::FromRun(run.display().to_string()),
            vec![run.join(files::SPEED)],
        ),
        _ => return Err(Failure::Usage("give --speed-kmh V or --speed-from RUN".into()).into()),
    };
    let job = SimRun {
        vehicle: &vehicle,
        line: &line,
        model_inputs: &model_inputs,
        speed: &speed,
        model: &a.model,
        speed_source: source,
        extra_inputs: extra,
        out: &a.out,
        shown: None,
    };
    let summary = simulate_run(&job, progress, "simulate")?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        eprintln!(
            "{} samples, {} solver steps, closest magnet end {:.3} mm ({}); {} -> {}",
            summary["samples"],
            summary["solver_steps"],
            summary["min_edge_gap_mm"].as_f64().unwrap_or(f64::NAN),
            summary["min_edge_at"].as_str().unwrap_or(""),
            contact_text(&summary["contact"]),
            a.out.display()
        );
    }
    Ok(crate::exit::OK)
}

pub fn sweep(a: SweepArgs, progress: &Progress) -> Result<i32> {
    let (vehicle, line, model_inputs) = load_model_with_inputs(&a.model)?;
    let results: Vec<Result<serde_json::Value>> = a
        .speeds
        .par_iter()
        .map(|&kmh| {
            let speed = constant_profile(&vehicle, &line, kmh, None, a.model.start_m)?;
            let out = a.out.join(format!("speed_kmh={kmh}"));
            let job = SimRun {
                vehicle: &vehicle,
                line: &line,
                model_inputs: &model_inputs,
                speed: &speed,
                model: &a.model,
                speed_source: SpeedSource::ConstantKmh(kmh),
                extra_inputs: vec![],
                out: &out,
                shown: None,
            };
            let mut s = simulate_run(&job, progress, &format!("{kmh} km/h"))?;
            s["speed_kmh"] = kmh.into();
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
                s["speed_kmh"],
                s["min_edge_gap_mm"].as_f64().unwrap_or(f64::NAN),
                s["min_edge_at"].as_str().unwrap_or(""),
                contact_text(&s["contact"]),
                s["out"].as_str().unwrap_or("")
            );
        }
    }
    Ok(crate::exit::OK)
}

/// "no contact", or "contact: 2 events, 1.4 s, peak 13.4 kN (t1-l front, t4-l back)".
fn contact_text(c: &serde_json::Value) -> String {
    let events = c["events"].as_u64().unwrap_or(0);
    if events == 0 {
        return "no magnet end touches the rail".into();
    }
    let ends: Vec<String> = c["ends"]
        .as_array()
        .into_iter()
        .flatten()
        .map(|e| {
            format!(
                "{} {}",
                e["magnet"].as_str().unwrap_or(""),
                e["end"].as_str().unwrap_or("")
            )
        })
        .collect();
    format!(
        "contact: {events} events, {:.2} s, peak {:.1} kN ({})",
        c["time_s"].as_f64().unwrap_or(0.0),
        c["peak_n"].as_f64().unwrap_or(0.0) / 1e3,
        ends.join(", ")
    )
}

//! `guidance compare`, `guidance score` and `guidance validate`: the model against a test run.

use crate::cmd::simulate::{load_model, ModelArgs};
use crate::exit::{self, Failure};
use crate::progress::Progress;
use anyhow::{Context, Result};
use guidance_compare::{
    compare, report, CompareOptions, Comparison, ModelSetup, RunData, Thresholds,
};
use guidance_model::{Line, Vehicle};
use guidance_run::RunDirWriter;
use std::path::{Path, PathBuf};

pub const DEFAULT_THRESHOLDS: &str = crate::defaults::THRESHOLDS;

#[derive(clap::Args, Clone)]
pub struct CompareFlags {
    /// Pass/fail gates on the scores (TOML).
    #[arg(long, default_value = DEFAULT_THRESHOLDS)]
    pub thresholds: PathBuf,
    /// A vehicle parameter to calibrate by re-simulation, besides `load_split` (repeatable).
    /// `auto`: add parameters from the diagnosis ranking, one at a time, while each lowers the
    /// robust cost by more than noise would (at most 4; see the README).
    #[arg(long = "calibrate", value_name = "NAME")]
    pub calibrate: Vec<String>,
    /// Leave `load_split` at the vehicle file's value: calibrate only the `--calibrate` names.
    #[arg(long)]
    pub no_load_split: bool,
    /// Calibrate nothing (sensor offsets are still estimated and removed).
    #[arg(long, conflicts_with_all = ["calibrate", "no_load_split"])]
    pub no_calibrate: bool,
    /// Rank the uncalibrated vehicle parameters by how much misfit each could explain (one
    /// simulation each; a table in the report).
    #[arg(long)]
    pub diagnose: bool,
    /// Largest lag between the units' signals and the speed searched (s).
    #[arg(long, default_value_t = 2.0)]
    pub max_lag_s: f64,
    /// Print the summary as JSON on stdout.
    #[arg(long)]
    pub json: bool,
}

#[derive(clap::Args)]
pub struct Args {
    /// The measured run directory (from `guidance ingest`).
    pub measured: PathBuf,
    /// The simulated run directory (from `guidance simulate`); its manifest names the vehicle
    /// and line, used again when calibrating.
    pub simulated: PathBuf,
    /// Output directory: report.html, report.md, summary.json, calibration.json, plots/.
    #[arg(long)]
    pub out: PathBuf,
    /// Vehicle file for re-simulation; default: the one the simulated run used.
    #[arg(long)]
    pub vehicle: Option<PathBuf>,
    /// Line file for re-simulation; default: the one the simulated run used.
    #[arg(long)]
    pub line: Option<PathBuf>,
    #[command(flatten)]
    pub flags: CompareFlags,
}

#[derive(clap::Args)]
pub struct ScoreArgs {
    /// Reference signal (CSV or Parquet with columns `t_s`, `value`).
    pub reference: PathBuf,
    /// Candidate signal, put onto the reference's instants by linear interpolation.
    pub candidate: PathBuf,
    /// Print the summary as JSON on stdout.
    #[arg(long)]
    pub json: bool,
}

fn options(f: &CompareFlags) -> Result<CompareOptions> {
    let (text, entry) = crate::defaults::read(&f.thresholds)?;
    let thresholds = Thresholds::parse(&text, &entry.path).map_err(crate::exit::compare)?;
    if !(f.max_lag_s >= 0.0 && f.max_lag_s <= 30.0) {
        return Err(Failure::Usage(format!("--max-lag-s {}: need 0..30 s", f.max_lag_s)).into());
    }
    Ok(CompareOptions {
        calibrate: calibrated_parameters(f),
        auto: !f.no_calibrate && f.calibrate.iter().any(|n| n == "auto"),
        max_lag_s: f.max_lag_s,
        thresholds,
        diagnose: f.diagnose,
        ..CompareOptions::default()
    })
}

/// What the calibration fits: `load_split` unless `--no-load-split`, then each `--calibrate`
/// name once, in the order given.
fn calibrated_parameters(f: &CompareFlags) -> Vec<String> {
    if f.no_calibrate {
        return Vec::new();
    }
    let mut names: Vec<String> = Vec::new();
    let default = (!f.no_load_split).then(|| "load_split".to_string());
    for name in default.into_iter().chain(f.calibrate.iter().cloned()) {
        if !names.contains(&name) && name != "auto" {
            names.push(name);
        }
    }
    names
}

/// The model driven by a run's measured speed, at the rate and start `m` asks for.
pub fn driven_by(run: &Path, vehicle: Vehicle, line: Line, m: &ModelArgs) -> Result<ModelSetup> {
    let speed = guidance_simrun::speed_from_run(run, 2.0).map_err(crate::exit::simulation)?;
    Ok(ModelSetup::new(vehicle, line, speed, m.sim_config()))
}

/// The model a simulated run came from (`SimulatedModel::of_run`), loaded through the
/// defaults and driven by the measured speed.
fn model_of(
    measured: &Path,
    sim: &RunData,
    vehicle: Option<&Path>,
    line: Option<&Path>,
) -> Result<ModelSetup> {
    let source = guidance_compare::SimulatedModel::of_run(sim, vehicle, line)
        .map_err(crate::exit::compare)?;
    let args = ModelArgs {
        vehicle: source.vehicle,
        line: source.line,
        set: source.overrides,
        rate: source.config.rate_hz,
        start_m: source.config.start_s_m,
        solver: source.config.method,
    };
    let (vehicle, line) = load_model(&args).with_context(|| {
        format!(
            "the model of simulated run {} (pass --vehicle/--line to choose another)",
            sim.dir.display()
        )
    })?;
    driven_by(measured, vehicle, line, &args)
}

fn load_run(dir: &Path) -> Result<RunData> {
    Ok(RunData::load(dir).map_err(crate::exit::compare)?)
}

/// Compares, writes the report, prints the summary; returns the verdict's exit code.
pub fn compare_and_report(
    measured_dir: &Path,
    simulated_dir: &Path,
    out: &RunDirWriter,
    vehicle: Option<&Path>,
    line: Option<&Path>,
    flags: &CompareFlags,
    facts: report::RunFacts,
    simulated_by_setup: bool,
    progress: &Progress,
) -> Result<(i32, Comparison)> {
    let opts = CompareOptions {
        simulated_by_setup,
        ..options(flags)?
    };
    let measured = load_run(measured_dir)?;
    let simulated = load_run(simulated_dir)?;
    let model = model_of(measured_dir, &simulated, vehicle, line)?;
    let mut facts = facts;
    facts.line.get_or_insert_with(|| model.line.name.clone());
    let bar = progress.steps(0, "compare");
    let c = compare(&measured, &simulated, &model, &opts, |stage| {
        bar.set_message(stage.to_string());
        bar.tick();
    })
    .map_err(crate::exit::compare)?;
    bar.finish_and_clear();
    let bar = progress.steps(0, "report");
    bar.tick();
    let summary = report::write(out.partial(), &c, &facts, &measured, &model.vehicle)
        .map_err(crate::exit::compare)?;
    bar.finish_and_clear();
    if flags.json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        print!("{}", report::text_summary(&c, out.target()));
    }
    Ok((if c.verdict.pass { exit::OK } else { exit::GATE }, c))
}

pub fn run(a: Args, progress: &Progress) -> Result<i32> {
    let mut facts = report::RunFacts::from_dirs(&a.measured, &a.simulated);
    // The vehicle file the simulated run hashed, unless another one is passed.
    if a.vehicle.is_none() {
        let m = guidance_run::Manifest::read(&a.simulated.join(guidance_run::files::MANIFEST)).ok();
        facts.vehicle_sha256 = m.and_then(|m| m.inputs.first().map(|i| i.sha256.clone()));
    }
    guidance_run::check_holds_no_input(&a.out, &[&a.measured, &a.simulated])
        .map_err(crate::exit::output)?;
    let out = RunDirWriter::create(&a.out).map_err(crate::exit::output)?;
    let (code, _) = compare_and_report(
        &a.measured,
        &a.simulated,
        &out,
        a.vehicle.as_deref(),
        a.line.as_deref(),
        &a.flags,
        facts,
        // A run made elsewhere: calibration simulates its own first estimate.
        false,
        progress,
    )?;
    out.commit().map_err(crate::exit::output)?;
    Ok(code)
}

pub fn score(a: ScoreArgs) -> Result<i32> {
    let r = guidance_compare::signal_file::read(&a.reference).map_err(crate::exit::compare)?;
    let c = guidance_compare::signal_file::read(&a.candidate).map_err(crate::exit::compare)?;
    let s = guidance_compare::signal_file::score_pair(&r, &c).map_err(crate::exit::compare)?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&s)?);
    } else {
        print!("{}", guidance_compare::signal_file::text(&s));
    }
    Ok(exit::OK)
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(clap::Parser)]
    struct Cli {
        #[command(flatten)]
        flags: CompareFlags,
    }

    fn calibrated(args: &[&str]) -> Vec<String> {
        let cli = Cli::try_parse_from(std::iter::once("t").chain(args.iter().copied())).unwrap();
        calibrated_parameters(&cli.flags)
    }

    #[test]
    fn calibrate_adds_to_the_load_split_unless_told_otherwise() {
        assert_eq!(calibrated(&[]), ["load_split"]);
        assert_eq!(
            calibrated(&["--calibrate", "aux_spring_n_per_m"]),
            ["load_split", "aux_spring_n_per_m"]
        );
        assert_eq!(
            calibrated(&["--calibrate", "load_split", "--calibrate", "kv_v_s_per_m"]),
            ["load_split", "kv_v_s_per_m"]
        );
        assert_eq!(
            calibrated(&["--no-load-split", "--calibrate", "aux_spring_n_per_m"]),
            ["aux_spring_n_per_m"]
        );
        assert!(calibrated(&["--no-calibrate"]).is_empty());
        // `auto` is no parameter: it starts the selection from the others.
        assert_eq!(calibrated(&["--calibrate", "auto"]), ["load_split"]);
        let cli = Cli::try_parse_from(["t", "--calibrate", "auto"]).unwrap();
        assert!(options(&cli.flags).unwrap().auto);
        let cli = Cli::try_parse_from(["t", "--calibrate", "kv_v_s_per_m"]).unwrap();
        assert!(!options(&cli.flags).unwrap().auto);
        assert!(Cli::try_parse_from(["t", "--no-calibrate", "--calibrate", "x"]).is_err());
    }
}

#[derive(clap::Args)]
pub struct ValidateArgs {
    /// The field-test CAN log, the format detected by content: candump -l, Vector ASC, Vector
    /// BLF, ASAM MDF 4 bus logging (.mf4) or MCAP (ROS 2 can_msgs/msg/Frame).
    pub log: PathBuf,
    /// Signal database (DBC).
    #[arg(long, default_value = crate::defaults::DBC)]
    pub dbc: PathBuf,
    /// Unit map: which message is which control unit, and the speed.
    #[arg(long, default_value = crate::defaults::UNIT_MAP)]
    pub map: PathBuf,
    /// Output directory: `measured/` and `simulated/` run directories, and beside them
    /// report.html, report.md, summary.json, calibration.json, plots/.
    #[arg(long)]
    pub out: PathBuf,
    #[command(flatten)]
    pub model: ModelArgs,
    #[command(flatten)]
    pub flags: CompareFlags,
}

/// Ingest, simulate driven by the measured speed, calibrate, compare, report.
pub fn validate(a: ValidateArgs, progress: &Progress) -> Result<i32> {
    if !a.log.exists() {
        return Err(Failure::NoInput(format!("{}: no such file", a.log.display())).into());
    }
    // One output: the two runs and the report are swapped into place together.
    let out = RunDirWriter::create(&a.out).map_err(crate::exit::output)?;
    let measured = out.partial().join("measured");
    let simulated = out.partial().join("simulated");
    let clock = std::time::Instant::now();
    if !a.flags.json && !progress.quiet {
        eprintln!("[1/3] ingest {}", a.log.display());
    }
    let s = crate::cmd::ingest::ingest_one(&a.log, &a.dbc, &a.map, &measured, progress)?;
    if !a.flags.json && !progress.quiet {
        let c = &s.counts;
        eprintln!(
            "      {} frames ({} decoded), {} rejected, {} unit samples, {} lost frames",
            c.frames, c.decoded, c.rejected, c.unit_samples, c.lost_frames
        );
        eprintln!("[2/3] simulate driven by the measured speed");
    }
    let (vehicle, line, model_inputs) = crate::cmd::simulate::load_model_with_inputs(&a.model)?;
    let speed = guidance_simrun::speed_from_run(&measured, 2.0).map_err(crate::exit::simulation)?;
    let job = guidance_simrun::SimRunJob {
        vehicle: &vehicle,
        line: &line,
        model_inputs: &model_inputs,
        speed: &speed,
        config: a.model.sim_config(),
        overrides: &a.model.set,
        speed_source: guidance_run::SpeedSource::FromRun(
            out.shown(&measured).display().to_string(),
        ),
        speed_table: Some(measured.join(guidance_run::files::SPEED)),
        out: &simulated,
        shown: Some(&out),
    };
    crate::cmd::simulate::simulate_run(&job, progress, "simulate")?;
    if !a.flags.json && !progress.quiet {
        eprintln!("[3/3] calibrate, compare, report");
    }
    let t = std::time::Instant::now();
    let mut facts = report::RunFacts::from_dirs(&out.shown(&measured), &out.shown(&simulated));
    facts.vehicle_sha256 = Some(model_inputs[0].sha256.clone());
    facts.line = Some(line.name.clone());
    let (code, _) = compare_and_report(
        &measured,
        &simulated,
        &out,
        Some(&a.model.vehicle),
        Some(&a.model.line),
        &a.flags,
        facts,
        // The simulated run was made just above from the same vehicle, line and speed.
        true,
        progress,
    )?;
    out.commit().map_err(crate::exit::output)?;
    if !a.flags.json && !progress.quiet {
        eprintln!(
            "      {:.2} s (calibrate, compare, report); {:.2} s in all",
            t.elapsed().as_secs_f64(),
            clock.elapsed().as_secs_f64()
        );
    }
    Ok(code)
}

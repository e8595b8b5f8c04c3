//! `guidance compare`, `guidance score` and `guidance validate`: the model against a test run.

use crate::cmd::simulate::{load_model, ModelArgs};
use crate::exit::{self, Failure};
use crate::progress::Progress;
use anyhow::{Context, Result};
use guidance_compare::{report, CompareOptions, Comparison, ModelSetup, RunData, Thresholds};
use guidance_model::{Line, Vehicle};
use guidance_pipeline::Observer;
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
    /// Also write the verdict as JUnit XML: one test case per unit and gated signal (for
    /// Jenkins, GitLab, GitHub Actions).
    #[arg(long, value_name = "FILE")]
    pub junit: Option<PathBuf>,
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
        rate: Some(source.config.rate_hz),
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
    progress: &Progress,
) -> Result<(i32, Comparison)> {
    let opts = CompareOptions {
        // A run made elsewhere: calibration simulates its own first estimate.
        simulated_by_setup: false,
        ..options(flags)?
    };
    let measured = load_run(measured_dir)?;
    let simulated = load_run(simulated_dir)?;
    let model = model_of(measured_dir, &simulated, vehicle, line)?;
    let stages = Stages::new(progress, false);
    stages.compare_started();
    let (summary, c) = guidance_pipeline::compare_runs(
        &measured,
        &simulated,
        &model,
        &opts,
        facts,
        out.partial(),
        &stages,
    )
    .map_err(crate::exit::compare)?;
    print_summary(&summary, &c, out, flags.json)?;
    Ok((if c.verdict.pass { exit::OK } else { exit::GATE }, c))
}

fn print_summary(
    summary: &serde_json::Value,
    c: &Comparison,
    out: &RunDirWriter,
    json: bool,
) -> Result<()> {
    if json {
        println!("{}", serde_json::to_string_pretty(summary)?);
    } else {
        print!("{}", report::text_summary(c, out.target()));
    }
    Ok(())
}

/// Progress bars and, for validate, the stage lines, as the pipeline reports its stages.
pub struct Stages<'a> {
    progress: &'a Progress,
    /// validate's `[1/3]`... lines (not under --json or --quiet).
    lines: bool,
    bar: std::sync::Mutex<Option<indicatif::ProgressBar>>,
    compare_clock: std::sync::Mutex<Option<std::time::Instant>>,
}

impl<'a> Stages<'a> {
    pub fn new(progress: &'a Progress, lines: bool) -> Self {
        Stages {
            progress,
            lines: lines && !progress.quiet,
            bar: std::sync::Mutex::new(None),
            compare_clock: std::sync::Mutex::new(None),
        }
    }

    fn replace_bar(&self, bar: Option<indicatif::ProgressBar>) {
        let mut b = self.bar.lock().unwrap_or_else(|p| p.into_inner());
        if let Some(old) = b.take() {
            old.finish_and_clear();
        }
        *b = bar;
    }

    fn with_bar(&self, f: impl FnOnce(&indicatif::ProgressBar)) {
        if let Some(b) = self.bar.lock().unwrap_or_else(|p| p.into_inner()).as_ref() {
            f(b);
        }
    }

    /// Seconds since calibrate/compare/report began.
    pub fn compare_seconds(&self) -> f64 {
        self.compare_clock
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .map_or(0.0, |t| t.elapsed().as_secs_f64())
    }
}

impl Drop for Stages<'_> {
    fn drop(&mut self) {
        self.replace_bar(None);
    }
}

impl guidance_pipeline::Observer for Stages<'_> {
    fn ingest_started(&self, log: &Path, bytes: u64) {
        if self.lines {
            eprintln!("[1/3] ingest {}", log.display());
        }
        self.replace_bar(Some(self.progress.bytes(bytes, "ingest")));
    }
    fn ingest_progress(&self, bytes: u64) {
        self.with_bar(|b| b.set_position(bytes));
    }
    fn ingested(&self, s: &guidance_ingest::IngestSummary) {
        self.replace_bar(None);
        if self.lines {
            let c = &s.counts;
            eprintln!(
                "      {} frames ({} decoded), {} rejected, {} unit samples, {} lost frames",
                c.frames, c.decoded, c.rejected, c.unit_samples, c.lost_frames
            );
            eprintln!("[2/3] simulate driven by the measured speed");
        }
        self.replace_bar(Some(self.progress.steps(1000, "simulate")));
    }
    fn simulate_progress(&self, fraction: f64) {
        self.with_bar(|b| b.set_position((fraction * 1000.0) as u64));
    }
    fn simulated(&self) {
        self.replace_bar(None);
    }
    fn compare_started(&self) {
        if self.lines {
            eprintln!("[3/3] calibrate, compare, report");
        }
        *self.compare_clock.lock().unwrap_or_else(|p| p.into_inner()) =
            Some(std::time::Instant::now());
        self.replace_bar(Some(self.progress.steps(0, "compare")));
    }
    fn compare_stage(&self, stage: &str) {
        self.with_bar(|b| {
            b.set_message(stage.to_string());
            b.tick();
        });
    }
    fn compared(&self) {
        let bar = self.progress.steps(0, "report");
        bar.tick();
        self.replace_bar(Some(bar));
    }
    fn reported(&self) {
        self.replace_bar(None);
    }
}

/// Refuses a `--junit` target that is not guidance's before any work is done.
pub fn check_junit(path: Option<&Path>) -> Result<()> {
    if let Some(p) = path {
        guidance_run::check_file_replaceable(p, report::junit::is_guidance_junit)
            .map_err(crate::exit::output)?;
    }
    Ok(())
}

/// Writes a JUnit file whole (a temporary name, then renamed), replacing only guidance's own.
pub fn write_junit(path: &Path, xml: &str) -> Result<()> {
    guidance_run::write_file_atomically(path, report::junit::is_guidance_junit, |w| {
        std::io::Write::write_all(w, xml.as_bytes())
            .map_err(|e| guidance_run::RunDirError::io(path, "cannot write", e))
    })
    .map_err(|e| crate::exit::output(e).into())
}

/// The name a validated run goes by in JUnit: its log's file stem.
fn log_name(p: &Path) -> String {
    p.file_stem()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "run".into())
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
    check_junit(a.flags.junit.as_deref())?;
    let out = RunDirWriter::create(&a.out).map_err(crate::exit::output)?;
    let (code, c) = compare_and_report(
        &a.measured,
        &a.simulated,
        &out,
        a.vehicle.as_deref(),
        a.line.as_deref(),
        &a.flags,
        facts,
        progress,
    )?;
    out.commit().map_err(crate::exit::output)?;
    if let Some(p) = &a.flags.junit {
        let run = guidance_run::portable_path(&a.measured);
        write_junit(p, &report::junit::comparison(&run, &c))?;
    }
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
    /// The field-test CAN log, the format detected by content: candump -l, Vector ASC or BLF,
    /// PEAK TRC, MCAP (ROS 2 can_msgs/msg/Frame) or ASAM MF4; plain or gzip/zstd/xz/bzip2; a
    /// pipe as /dev/stdin or `-` (Unix).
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

/// validate's inputs loaded once (a campaign shares them across its logs).
pub struct LoadedInputs {
    pub db: guidance_ingest::Database,
    pub dbc_input: guidance_run::InputFile,
    pub map: guidance_ingest::UnitMap,
    pub map_input: guidance_run::InputFile,
    pub vehicle: Vehicle,
    pub line: Line,
    pub model_inputs: [guidance_run::InputFile; 2],
    pub options: CompareOptions,
    pub thresholds_input: guidance_run::InputFile,
}

impl LoadedInputs {
    pub fn load(dbc: &Path, map: &Path, model: &ModelArgs, flags: &CompareFlags) -> Result<Self> {
        let (db, dbc_input) = crate::cmd::ingest::load_dbc(dbc)?;
        let (map, map_input) = crate::cmd::ingest::load_map(map, &db)?;
        let (vehicle, line, model_inputs) = crate::cmd::simulate::load_model_with_inputs(model)?;
        let options = options(flags)?;
        let (_, entry) = crate::defaults::read(&flags.thresholds)?;
        Ok(LoadedInputs {
            db,
            dbc_input,
            map,
            map_input,
            vehicle,
            line,
            model_inputs,
            options,
            thresholds_input: entry,
        })
    }

    pub fn inputs<'a>(&'a self, model: &'a ModelArgs) -> guidance_pipeline::Inputs<'a> {
        guidance_pipeline::Inputs {
            db: &self.db,
            dbc_input: &self.dbc_input,
            map: &self.map,
            map_input: &self.map_input,
            vehicle: &self.vehicle,
            line: &self.line,
            model_inputs: &self.model_inputs,
            config: model.sim_config(),
            overrides: &model.set,
            options: &self.options,
        }
    }
}

/// Ingest, simulate driven by the measured speed, calibrate, compare, report: the pipeline's
/// `validate`, printed.
pub fn validate(mut a: ValidateArgs, progress: &Progress) -> Result<i32> {
    a.log = super::log_arg(a.log)?;
    if !a.log.exists() {
        return Err(Failure::NoInput(format!("{}: no such file", a.log.display())).into());
    }
    check_junit(a.flags.junit.as_deref())?;
    // One output: the two runs and the report are swapped into place together.
    let out = RunDirWriter::create(&a.out).map_err(crate::exit::output)?;
    let clock = std::time::Instant::now();
    let loaded = LoadedInputs::load(&a.dbc, &a.map, &a.model, &a.flags)?;
    let stages = Stages::new(progress, !a.flags.json);
    let outcome = guidance_pipeline::validate(&a.log, &loaded.inputs(&a.model), &out, &stages)
        .map_err(crate::exit::pipeline)?;
    print_summary(&outcome.summary, &outcome.comparison, &out, a.flags.json)?;
    out.commit().map_err(crate::exit::output)?;
    if let Some(p) = &a.flags.junit {
        write_junit(
            p,
            &report::junit::comparison(&log_name(&a.log), &outcome.comparison),
        )?;
    }
    if !a.flags.json && !progress.quiet {
        eprintln!(
            "      {:.2} s (calibrate, compare, report); {:.2} s in all",
            stages.compare_seconds(),
            clock.elapsed().as_secs_f64()
        );
    }
    Ok(outcome.exit_code)
}

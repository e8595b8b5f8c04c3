//! `validate` as one library call, and campaigns of many logs (`campaign`).
//!
//! [`validate`]: a log into one output folder: ingest (`measured/`), simulate driven by the
//! measured speed (`simulated/`), calibrate and compare, report (summary.json, report.html,
//! report.md, calibration.json, plots/). Inputs come loaded (the binary reads files and
//! embedded defaults); what happens along the way is told to an [`Observer`].

pub mod campaign;

use guidance_compare::{report, CompareError, CompareOptions, Comparison, ModelSetup, RunData};
use guidance_ingest::{ingest_log, Database, IngestError, IngestJob, IngestSummary, UnitMap};
use guidance_model::{Line, SimConfig, Vehicle};
use guidance_run::{InputFile, RunDirError, RunDirWriter};
use guidance_simrun::SimRunError;
use std::path::Path;

/// Why a validate stopped; each kind keeps the library error it came from, so the binary maps
/// it to its exit code as before.
#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    #[error(transparent)]
    Ingest(#[from] IngestError),
    /// A log of which not one line was a frame (its run directory is still written).
    #[error("{0}")]
    NoFrames(String),
    #[error(transparent)]
    Simulation(#[from] SimRunError),
    #[error(transparent)]
    Compare(#[from] CompareError),
    #[error(transparent)]
    Output(#[from] RunDirError),
}

/// What a validate tells as it goes (progress bars, stage lines); every method does nothing
/// unless implemented.
pub trait Observer: Sync {
    fn ingest_started(&self, _log: &Path, _bytes: u64) {}
    fn ingest_progress(&self, _bytes: u64) {}
    fn ingested(&self, _s: &IngestSummary) {}
    fn simulate_progress(&self, _fraction: f64) {}
    fn simulated(&self) {}
    fn compare_started(&self) {}
    fn compare_stage(&self, _stage: &str) {}
    fn compared(&self) {}
    fn reported(&self) {}
}

/// An observer that tells nothing.
pub struct Silent;
impl Observer for Silent {}

/// The loaded inputs of a validate, shared by every log of a campaign.
pub struct Inputs<'a> {
    pub db: &'a Database,
    pub dbc_input: &'a InputFile,
    pub map: &'a UnitMap,
    pub map_input: &'a InputFile,
    pub vehicle: &'a Vehicle,
    pub line: &'a Line,
    /// The vehicle's and line's manifest entries.
    pub model_inputs: &'a [InputFile; 2],
    pub config: SimConfig,
    /// `KEY=VALUE` overrides already applied to `vehicle`, for the manifest.
    pub overrides: &'a [String],
    pub options: &'a CompareOptions,
}

/// What a validate found.
pub struct Outcome {
    /// summary.json as written.
    pub summary: serde_json::Value,
    pub comparison: Comparison,
    pub ingest: IngestSummary,
    /// 0 pass, 1 a gate failed.
    pub exit_code: i32,
}

/// Exit code of a passing run.
pub const PASS: i32 = 0;
/// Exit code of a run that fails a gate.
pub const GATE: i32 = 1;

/// Ingest `log`, simulate driven by its measured speed, calibrate, compare and report, all
/// into `out` (not committed: the caller commits, or drops it on an error).
pub fn validate(
    log: &Path,
    inputs: &Inputs,
    out: &RunDirWriter,
    obs: &dyn Observer,
) -> Result<Outcome, PipelineError> {
    let measured = out.partial().join("measured");
    let simulated = out.partial().join("simulated");
    let size = std::fs::metadata(log).map(|m| m.len()).unwrap_or(0);
    obs.ingest_started(log, size);
    let job = IngestJob {
        log,
        format: None,
        db: inputs.db,
        dbc_input: inputs.dbc_input,
        map: Some((inputs.map, inputs.map_input)),
        unit_view_note: None,
        out: &measured,
    };
    let ingest = ingest_log(&job, &|b| obs.ingest_progress(b))?;
    if let Some(e) = no_frames(&ingest) {
        return Err(PipelineError::NoFrames(e));
    }
    obs.ingested(&ingest);
    let speed = guidance_simrun::speed_from_run(&measured, 2.0)?;
    let job = guidance_simrun::SimRunJob {
        vehicle: inputs.vehicle,
        line: inputs.line,
        model_inputs: inputs.model_inputs,
        speed: &speed,
        config: inputs.config.clone(),
        overrides: inputs.overrides,
        speed_source: guidance_run::SpeedSource::FromRun(
            out.shown(&measured).display().to_string(),
        ),
        speed_table: Some(measured.join(guidance_run::files::SPEED)),
        out: &simulated,
        shown: Some(out),
    };
    guidance_simrun::simulate_run(&job, &mut |f| obs.simulate_progress(f))?;
    obs.simulated();
    obs.compare_started();
    let mut facts = report::RunFacts::from_dirs(&out.shown(&measured), &out.shown(&simulated));
    facts.vehicle_sha256 = Some(inputs.model_inputs[0].sha256.clone());
    facts.line = Some(inputs.line.name.clone());
    let measured_run = RunData::load(&measured)?;
    let simulated_run = RunData::load(&simulated)?;
    // The calibration re-simulates the simulated run's model (its manifest's start, rate and
    // solver) driven by the measured speed; the vehicle and line are the ones just simulated.
    let source = guidance_compare::SimulatedModel::of_run(
        &simulated_run,
        Some(Path::new(&inputs.model_inputs[0].path)),
        Some(Path::new(&inputs.model_inputs[1].path)),
    )?;
    let model = ModelSetup::new(
        inputs.vehicle.clone(),
        inputs.line.clone(),
        guidance_simrun::speed_from_run(&measured, 2.0)?,
        source.config,
    );
    let opts = CompareOptions {
        // The simulated run was made just above from the same vehicle, line and speed.
        simulated_by_setup: true,
        ..inputs.options.clone()
    };
    let (summary, comparison) = compare_runs(
        &measured_run,
        &simulated_run,
        &model,
        &opts,
        facts,
        out.partial(),
        obs,
    )?;
    let exit_code = if comparison.verdict.pass { PASS } else { GATE };
    Ok(Outcome {
        summary,
        comparison,
        ingest,
        exit_code,
    })
}

/// Compares two loaded runs with `model` and writes the report into `out`: summary.json's
/// value and the comparison.
pub fn compare_runs(
    measured: &RunData,
    simulated: &RunData,
    model: &ModelSetup,
    opts: &CompareOptions,
    facts: report::RunFacts,
    out: &Path,
    obs: &dyn Observer,
) -> Result<(serde_json::Value, Comparison), CompareError> {
    let mut facts = facts;
    facts.line.get_or_insert_with(|| model.line.name.clone());
    let c = guidance_compare::compare(measured, simulated, model, opts, |stage| {
        obs.compare_stage(stage)
    })?;
    obs.compared();
    let summary = report::write(out, &c, &facts, measured, &model.vehicle)?;
    obs.reported();
    Ok((summary, c))
}

/// A log of which not one line was a frame is bad input, though its run directory is
/// written: `rejects.parquet` says why each line was refused.
pub fn no_frames(s: &IngestSummary) -> Option<String> {
    let c = &s.counts;
    (c.frames == 0).then(|| {
        format!(
            "{}: no CAN frame in {} lines ({} rejected, {} header lines): see {}/rejects.parquet for each line's reason",
            s.log, c.lines, c.rejected, c.meta, s.out
        )
    })
}

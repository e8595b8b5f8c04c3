//! `guidance risk`: new controller data against the friction risk the calibrated model predicts.

use crate::cmd::compare::driven_by;
use crate::cmd::simulate::{load_model_with_inputs, ModelArgs};
use crate::exit::{self, Failure};
use crate::progress::Progress;
use anyhow::Result;
use guidance_compare::report::risk_report;
use guidance_compare::risk::{self, CalibrationFile, RiskOptions, Status};
use guidance_compare::RunData;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// The measured run directory (from `ingest`, or `validate`'s `measured/`).
    pub run: PathBuf,
    /// `calibration.json` from `compare`/`validate`; default: the one beside RUN, if any.
    #[arg(long)]
    pub calibration: Option<PathBuf>,
    /// Planned speeds (km/h) to predict at; default from `--defaults`.
    #[arg(long, value_delimiter = ',')]
    pub speeds: Option<Vec<f64>>,
    /// Smallest acceptable end gap (mm); default from `--defaults`.
    #[arg(long)]
    pub clearance_mm: Option<f64>,
    /// Margin below which an end is `watch` (mm); default from `--defaults`.
    #[arg(long)]
    pub watch_mm: Option<f64>,
    /// Clearance, watch band, planned speeds and baseline tolerance.
    #[arg(long, default_value = crate::defaults::CLEARANCE)]
    pub defaults: PathBuf,
    /// An earlier run on the same line: per unit, is the new run's minimum gap worse?
    #[arg(long)]
    pub baseline: Option<PathBuf>,
    /// Output directory: report.html, report.md, summary.json, plots/.
    #[arg(long)]
    pub out: PathBuf,
    #[command(flatten)]
    pub model: ModelArgs,
    /// Print the summary as JSON on stdout.
    #[arg(long)]
    pub json: bool,
    /// Also write the verdict as JUnit XML: one test case per magnet end, `watch` and `risk`
    /// failing (for Jenkins, GitLab, GitHub Actions).
    #[arg(long, value_name = "FILE")]
    pub junit: Option<PathBuf>,
}

pub fn run(a: Args, progress: &Progress) -> Result<i32> {
    let (text, entry) = crate::defaults::read(&a.defaults)?;
    let mut opts = RiskOptions::parse(&text, &entry.path).map_err(crate::exit::compare)?;
    if let Some(s) = &a.speeds {
        opts.speeds_kmh = s.clone();
    }
    if let Some(c) = a.clearance_mm {
        opts.clearance_mm = c;
    }
    if let Some(w) = a.watch_mm {
        opts.watch_mm = w;
    }
    opts.check().map_err(Failure::Usage)?;
    let mut inputs = vec![a.run.as_path()];
    inputs.extend(a.baseline.as_deref());
    inputs.extend(a.calibration.as_deref());
    guidance_run::check_holds_no_input(&a.out, &inputs).map_err(exit::output)?;
    crate::cmd::compare::check_junit(a.junit.as_deref())?;
    let out = guidance_run::RunDirWriter::create(&a.out).map_err(exit::output)?;
    let calibration_path = a.calibration.clone().or_else(|| {
        let p = a.run.parent()?.join("calibration.json");
        p.exists().then_some(p)
    });
    let calibration = calibration_path
        .as_deref()
        .map(CalibrationFile::load)
        .transpose()
        .map_err(crate::exit::compare)?;
    let measured = RunData::load(&a.run).map_err(crate::exit::compare)?;
    let (vehicle, line, model_inputs) = load_model_with_inputs(&a.model)?;
    let setup = driven_by(&a.run, vehicle.clone(), line.clone(), &a.model)?;
    let baseline = match &a.baseline {
        Some(b) => Some((
            RunData::load(b).map_err(crate::exit::compare)?,
            driven_by(b, vehicle.clone(), line.clone(), &a.model)?,
        )),
        None => None,
    };
    let bar = progress.steps(0, "risk");
    bar.set_message("simulating the run and the planned speeds");
    bar.tick();
    let mut r = risk::risk(
        &measured,
        &setup,
        calibration.as_ref(),
        &opts,
        baseline.as_ref().map(|(b, s)| (b, s)),
    )
    .map_err(crate::exit::compare)?;
    bar.finish_and_clear();
    if let Some(p) = &calibration_path {
        r.notes.push(format!("calibration: {}", p.display()));
    }
    let vehicle_file = a.model.vehicle.display().to_string();
    if let Some(note) = calibration
        .as_ref()
        .and_then(|c| c.vehicle_changed(&vehicle_file, &model_inputs[0].sha256))
    {
        r.notes.push(note);
    }
    let summary = risk_report::write(out.partial(), &r, &a.run.display().to_string())
        .map_err(crate::exit::compare)?;
    out.commit().map_err(exit::output)?;
    if let Some(p) = &a.junit {
        let run = guidance_run::portable_path(&a.run);
        crate::cmd::compare::write_junit(p, &guidance_compare::report::junit::risk(&run, &r))?;
    }
    if a.json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        print!("{}", risk_report::text(&r));
        println!("report: {}", a.out.join("report.html").display());
    }
    Ok(match r.status {
        Status::Ok => exit::OK,
        Status::Watch => exit::GATE,
        Status::Risk => exit::RISK,
    })
}

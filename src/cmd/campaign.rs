//! `guidance campaign LOG... --out DIR [--jobs N] [--json]`, `--plan`, `--reduce DIR`: many
//! logs validated (the pipeline's `campaign`), reduced into tables, drift and a report.

use crate::cmd::compare::{CompareFlags, LoadedInputs};
use crate::cmd::simulate::ModelArgs;
use crate::exit::{self, Failure};
use crate::progress::Progress;
use anyhow::Result;
use guidance_pipeline::campaign;

// One exit-code table: the pipeline's drift code is the one `src/exit.rs` lists.
const _: () = assert!(exit::DRIFT == campaign::DRIFT);
use std::path::{Path, PathBuf};

#[derive(clap::Args)]
pub struct Args {
    /// CAN logs (any format validate reads), or folders of them: every file in a folder that
    /// ingest detects as a log (candump, ASC, TRC, MCAP, BLF, MF4; plain or compressed).
    pub logs: Vec<PathBuf>,
    /// Signal database (DBC).
    #[arg(long, default_value = crate::defaults::DBC)]
    pub dbc: PathBuf,
    /// Unit map: which message is which control unit, and the speed.
    #[arg(long, default_value = crate::defaults::UNIT_MAP)]
    pub map: PathBuf,
    /// Campaign folder: one `run=<stem>/` validate output per log, `campaign/` tables,
    /// summary.json, report.md, report.html.
    #[arg(long, required_unless_present = "reduce")]
    pub out: Option<PathBuf>,
    /// Logs validated at once (default: the cores); each gets cores / jobs threads.
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Print each log's job as a JSON line (log, output folder, the validate command) and stop.
    #[arg(long, conflicts_with = "reduce")]
    pub plan: bool,
    /// Build the tables, drift and report from the `run=` folders already in DIR; validate
    /// nothing.
    #[arg(long, value_name = "DIR", conflicts_with = "out")]
    pub reduce: Option<PathBuf>,
    #[command(flatten)]
    pub model: ModelArgs,
    #[command(flatten)]
    pub flags: CompareFlags,
}

fn arg(p: &Path) -> String {
    p.display().to_string()
}

/// The input-file flags as validate arguments.
fn input_args(a: &Args) -> Vec<String> {
    vec![
        "--dbc".into(),
        arg(&a.dbc),
        "--map".into(),
        arg(&a.map),
        "--vehicle".into(),
        arg(&a.model.vehicle),
        "--line".into(),
        arg(&a.model.line),
        "--thresholds".into(),
        arg(&a.flags.thresholds),
    ]
}

/// validate's other flags, in a fixed order: what a run's key records besides the hashes.
fn other_flags(a: &Args) -> Vec<String> {
    let m = &a.model;
    let f = &a.flags;
    let rate = m.rate.unwrap_or(crate::cmd::simulate::DEFAULT_RATE_HZ);
    let mut v = vec!["--rate".to_string(), rate.to_string()];
    if let Some(s) = m.start_m {
        v.extend(["--start-m".into(), s.to_string()]);
    }
    v.extend(["--solver".into(), m.solver.name().to_string()]);
    for kv in &m.set {
        v.extend(["--set".into(), kv.clone()]);
    }
    if f.no_calibrate {
        v.push("--no-calibrate".into());
    }
    if f.no_load_split {
        v.push("--no-load-split".into());
    }
    for c in &f.calibrate {
        v.extend(["--calibrate".into(), c.clone()]);
    }
    if f.diagnose {
        v.push("--diagnose".into());
    }
    v.extend(["--max-lag-s".into(), f.max_lag_s.to_string()]);
    v
}

/// The logs given, folders expanded to the files in them that ingest detects as logs.
fn expand(logs: &[PathBuf]) -> Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    for l in logs {
        if l.is_dir() {
            let mut files: Vec<PathBuf> = std::fs::read_dir(l)
                .map_err(|e| Failure::Io(format!("{}: cannot list: {e}", l.display())))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.is_file() && guidance_ingest::detect(p).is_ok())
                .collect();
            files.sort();
            if files.is_empty() {
                return Err(Failure::NoInput(format!(
                    "{}: no file in this folder is a CAN log ingest reads",
                    l.display()
                ))
                .into());
            }
            out.extend(files);
        } else if l.is_file() {
            out.push(l.clone());
        } else if l.exists() || l.as_os_str() == "-" {
            // A campaign hashes each log for its key before it validates it: read twice.
            return Err(Failure::NoInput(format!(
                "{}: not a regular file: a campaign reads each log twice, so a pipe or a device cannot be one (save it to a file, or give it to `guidance validate`)",
                l.display()
            ))
            .into());
        } else {
            return Err(Failure::NoInput(format!("{}: no such file", l.display())).into());
        }
    }
    if out.is_empty() {
        return Err(Failure::Usage("give the logs to validate (or --reduce DIR)".into()).into());
    }
    Ok(out)
}

fn drift_rule(a: &Args) -> Result<guidance_compare::DriftRule> {
    let (text, entry) = crate::defaults::read(&a.flags.thresholds)?;
    let t = guidance_compare::Thresholds::parse(&text, &entry.path).map_err(exit::compare)?;
    Ok(t.drift)
}

pub fn run(a: Args, progress: &Progress) -> Result<i32> {
    crate::cmd::compare::check_junit(a.flags.junit.as_deref())?;
    if let Some(dir) = &a.reduce {
        if !a.logs.is_empty() {
            return Err(Failure::Usage(
                "--reduce DIR takes no logs: it reads DIR's run= folders".into(),
            )
            .into());
        }
        if !dir.is_dir() {
            return Err(Failure::NoInput(format!("{}: no such folder", dir.display())).into());
        }
        let rule = drift_rule(&a)?;
        let r = campaign::reduce(dir, &rule).map_err(exit::pipeline)?;
        write_junit(a.flags.junit.as_deref(), &r, &[])?;
        print(dir, &r, &[], a.flags.json)?;
        return Ok(r.exit_code);
    }
    let out = a.out.clone().expect("clap requires --out without --reduce");
    let logs = expand(&a.logs)?;
    let inputs = input_args(&a);
    let flags = other_flags(&a);
    if a.plan {
        let lines = campaign::plan(&logs, &out, (&inputs, &flags)).map_err(Failure::Usage)?;
        for l in lines {
            println!("{}", serde_json::to_string(&l)?);
        }
        return Ok(exit::OK);
    }
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let jobs = a.jobs.unwrap_or(cores).max(1);
    let loaded = LoadedInputs::load(&a.dbc, &a.map, &a.model, &a.flags)?;
    let setup = campaign::Setup {
        inputs: loaded.inputs(&a.model),
        thresholds_input: &loaded.thresholds_input,
        drift: loaded.options.thresholds.drift,
        flags: &flags,
        input_args: &inputs,
    };
    let quiet = progress.quiet;
    let clock = std::time::Instant::now();
    let done = |r: &campaign::RunResult| {
        if quiet {
            return;
        }
        match (&r.error, r.reused, r.exit_code) {
            (Some(e), _, _) => eprintln!("{}: error: {e}", r.name),
            (None, true, c) => eprintln!(
                "{}: reused (log and inputs unchanged): {}",
                r.name,
                verdict(c)
            ),
            (None, false, c) => {
                eprintln!(
                    "{}: validated in {:.1} s: {}",
                    r.name,
                    r.seconds,
                    verdict(c)
                )
            }
        }
    };
    let results = campaign::run(&logs, &out, &setup, jobs, cores, &done).map_err(exit::pipeline)?;
    let validated = results.iter().filter(|r| !r.reused).count();
    let reused: Vec<String> = results
        .iter()
        .filter(|r| r.reused)
        .map(|r| r.name.clone())
        .collect();
    if !quiet {
        let threads = (cores / jobs).max(1);
        let how = if validated == 0 {
            ": nothing validated again".to_string()
        } else {
            format!(
                " ({} at once, {threads} thread{} each)",
                jobs.min(validated),
                if threads == 1 { "" } else { "s" }
            )
        };
        let errors = results.iter().filter(|r| r.error.is_some()).count();
        eprintln!(
            "{} logs: {validated} validated{}, {} reused{how}; {:.1} s",
            results.len(),
            if errors > 0 {
                format!(" ({errors} with an error)")
            } else {
                String::new()
            },
            reused.len(),
            clock.elapsed().as_secs_f64()
        );
    }
    let mut first_error = None;
    let mut errors = Vec::new();
    for r in results {
        if let Some(e) = r.error {
            let run = r.name.strip_prefix("run=").unwrap_or(&r.name).to_string();
            errors.push((run, format!("{}: {e}", r.log.display())));
            first_error.get_or_insert(e);
        }
    }
    let reduced = campaign::reduce(&out, &setup.drift).map_err(exit::pipeline);
    if let Ok(r) = &reduced {
        write_junit(a.flags.junit.as_deref(), r, &errors)?;
    }
    match (first_error, reduced) {
        (Some(e), _) => {
            Err(anyhow::Error::from(exit::pipeline(e)).context("a log of the campaign"))
        }
        (None, Err(e)) => Err(e.into()),
        (None, Ok(r)) => {
            print(&out, &r, &reused, a.flags.json)?;
            Ok(r.exit_code)
        }
    }
}

/// `--junit FILE`: a suite per run, per log that did not validate, and the drift suite.
fn write_junit(
    path: Option<&Path>,
    r: &campaign::Reduced,
    errors: &[(String, String)],
) -> Result<()> {
    if let Some(p) = path {
        let xml =
            guidance_compare::report::junit::campaign(&r.run_summaries, errors, &r.drift_by_unit);
        crate::cmd::compare::write_junit(p, &xml)?;
    }
    Ok(())
}

fn verdict(code: Option<i32>) -> &'static str {
    match code {
        Some(0) => "PASS",
        Some(_) => "FAIL",
        None => "no verdict",
    }
}

fn print(dir: &Path, r: &campaign::Reduced, reused: &[String], json: bool) -> Result<()> {
    let s = &r.summary;
    if json {
        let mut v = s.clone();
        v["reused"] = serde_json::json!(reused);
        println!("{}", serde_json::to_string_pretty(&v)?);
        return Ok(());
    }
    let runs = s["runs"].as_array().map_or(0, Vec::len);
    println!(
        "campaign: {runs} runs, {} failed, {} drift{}",
        s["runs_failed"],
        s["drifts"].as_array().map_or(0, Vec::len),
        if s["drifts"].as_array().map_or(0, Vec::len) == 1 {
            ""
        } else {
            "s"
        }
    );
    for d in s["drifts"].as_array().map(Vec::as_slice).unwrap_or(&[]) {
        println!(
            "  drift: {} moved {:+.3} mm (± {:.4} mm) from run {} to run {}",
            d["unit"].as_str().unwrap_or(""),
            d["change_mm"].as_f64().unwrap_or(f64::NAN),
            d["sigma_mm"].as_f64().unwrap_or(f64::NAN),
            d["previous_run"].as_str().unwrap_or(""),
            d["run"].as_str().unwrap_or("")
        );
    }
    for run in s["runs"].as_array().map(Vec::as_slice).unwrap_or(&[]) {
        if run["verdict"] != "pass" {
            println!(
                "  {}: FAIL ({} units failed)",
                run["folder"].as_str().unwrap_or(""),
                run["units_failed"]
            );
        }
    }
    println!("report: {}", dir.join(campaign::REPORT_HTML).display());
    Ok(())
}

//! A campaign: many logs validated into `DIR/run=<stem>/` (in parallel, each job with its share
//! of the cores), runs whose log and inputs are unchanged reused, then reduced into
//! `DIR/campaign/` tables, the sensor-offset drift between consecutive runs, `DIR/summary.json`
//! and `DIR/report.md` / `report.html`.

use crate::{Inputs, Observer, PipelineError, Silent};
use guidance_compare::report::escape_markup;
use guidance_compare::report::interactive::{self, Figure, FigureKind, Panel, Series, XMode};
use guidance_compare::DriftRule;
use guidance_run::{
    write_campaign_tables, CampaignFitRow, CampaignOffsetRow, CampaignRunRow, InputFile, InputRole,
    Manifest, RunDirError, RunDirWriter,
};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use serde_json::{json, Value};
use sha2::{Digest, Sha256};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The file in each run folder that records what it was validated from.
pub const RUN_KEY: &str = "campaign-key.json";
/// The folder of the campaign's tables.
pub const TABLES_DIR: &str = "campaign";
pub const SUMMARY: &str = "summary.json";
pub const REPORT_MD: &str = "report.md";
pub const REPORT_HTML: &str = "report.html";
/// Exit code of a campaign in which a sensor offset drifted.
pub const DRIFT: i32 = 2;

/// Everything a campaign's runs share.
pub struct Setup<'a> {
    pub inputs: Inputs<'a>,
    pub thresholds_input: &'a InputFile,
    pub drift: DriftRule,
    /// validate's flags besides its input files, as arguments in a fixed order: part of each
    /// run's key, and of the plan's commands.
    pub flags: &'a [String],
    /// The input-file flags as arguments (`--vehicle F`, ...), for the plan's commands.
    pub input_args: &'a [String],
}

/// What a run folder was validated from: the log's and every input's sha256, and the flags.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct RunKey {
    pub log_sha256: String,
    pub dbc_sha256: String,
    pub map_sha256: String,
    pub vehicle_sha256: String,
    pub line_sha256: String,
    pub thresholds_sha256: String,
    pub flags: Vec<String>,
}

#[derive(Serialize, Deserialize)]
struct RunKeyFile {
    tool: String,
    log: String,
    key: RunKey,
}

/// Hive-style folder name for a log: `run=<file stem>`, other characters than
/// `[A-Za-z0-9._-]` made `_`.
pub fn run_dir_name(log: &Path) -> String {
    let stem = log
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "log".into());
    let safe: String = stem
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || "-_.".contains(c) {
                c
            } else {
                '_'
            }
        })
        .collect();
    format!("run={safe}")
}

fn campaign_error(m: impl Into<String>) -> PipelineError {
    PipelineError::Compare(guidance_compare::CompareError::Data(m.into()))
}

fn sha256_file(path: &Path) -> Result<String, PipelineError> {
    let mut f = std::fs::File::open(path).map_err(|e| {
        PipelineError::Ingest(guidance_ingest::IngestError::Io {
            path: path.display().to_string(),
            source: e,
        })
    })?;
    let mut h = Sha256::new();
    let mut buf = vec![0u8; 1 << 20];
    loop {
        use std::io::Read;
        let n = f.read(&mut buf).map_err(|e| {
            PipelineError::Ingest(guidance_ingest::IngestError::Io {
                path: path.display().to_string(),
                source: e,
            })
        })?;
        if n == 0 {
            break;
        }
        h.update(&buf[..n]);
    }
    Ok(h.finalize().iter().map(|b| format!("{b:02x}")).collect())
}

impl Setup<'_> {
    fn key(&self, log_sha256: String) -> RunKey {
        RunKey {
            log_sha256,
            dbc_sha256: self.inputs.dbc_input.sha256.clone(),
            map_sha256: self.inputs.map_input.sha256.clone(),
            vehicle_sha256: self.inputs.model_inputs[0].sha256.clone(),
            line_sha256: self.inputs.model_inputs[1].sha256.clone(),
            thresholds_sha256: self.thresholds_input.sha256.clone(),
            flags: self.flags.to_vec(),
        }
    }
}

/// One line of `campaign --plan`: a log, its run folder and the command that validates it.
#[derive(Clone, Debug, Serialize)]
pub struct PlanLine {
    pub log: String,
    pub out: String,
    pub command: Vec<String>,
}

/// Each log's run folder under `dir`; several logs of one stem are refused.
pub fn jobs(logs: &[PathBuf], dir: &Path) -> Result<Vec<(PathBuf, String)>, String> {
    let mut names: Vec<(PathBuf, String)> =
        logs.iter().map(|l| (l.clone(), run_dir_name(l))).collect();
    let mut sorted: Vec<&String> = names.iter().map(|(_, n)| n).collect();
    sorted.sort();
    if let Some(w) = sorted.windows(2).find(|w| w[0] == w[1]) {
        return Err(format!(
            "several logs would validate into {}: give each log its own file name",
            dir.join(w[0]).display()
        ));
    }
    names.sort_by(|a, b| a.1.cmp(&b.1));
    Ok(names)
}

/// The per-log jobs as `guidance validate` commands.
pub fn plan(
    logs: &[PathBuf],
    dir: &Path,
    setup_args: (&[String], &[String]),
) -> Result<Vec<PlanLine>, String> {
    let (input_args, flags) = setup_args;
    Ok(jobs(logs, dir)?
        .into_iter()
        .map(|(log, name)| {
            let out = guidance_run::portable_path(&dir.join(&name));
            let log = guidance_run::portable_path(&log);
            let mut command = vec![
                "guidance".to_string(),
                "validate".into(),
                log.clone(),
                "--out".into(),
                out.clone(),
            ];
            command.extend(input_args.iter().cloned());
            command.extend(flags.iter().cloned());
            command.push("--quiet".into());
            PlanLine { log, out, command }
        })
        .collect())
}

/// How one log of a campaign went.
pub struct RunResult {
    pub name: String,
    pub log: PathBuf,
    /// Its folder matched the log and the inputs: not validated again.
    pub reused: bool,
    /// 0 pass, 1 fail; `None` with an error.
    pub exit_code: Option<i32>,
    pub error: Option<PipelineError>,
    pub seconds: f64,
}

/// Makes `dir` a campaign folder (new, empty, or one guidance wrote) carrying the marker.
pub fn prepare_dir(dir: &Path) -> Result<(), RunDirError> {
    guidance_run::check_replaceable(dir)?;
    std::fs::create_dir_all(dir).map_err(|e| RunDirError::io(dir, "cannot create directory", e))?;
    let marker = dir.join(guidance_run::MARKER);
    if !marker.exists() {
        std::fs::write(
            &marker,
            format!(
                "written by guidance {}: a campaign folder; its run= folders and reports are replaced only by guidance\n",
                env!("CARGO_PKG_VERSION")
            ),
        )
        .map_err(|e| RunDirError::io(&marker, "cannot write", e))?;
    }
    Ok(())
}

fn stored_key(run_dir: &Path) -> Option<RunKey> {
    if !run_dir.join(SUMMARY).is_file() || !guidance_run::is_guidance_output(run_dir) {
        return None;
    }
    let text = std::fs::read(run_dir.join(RUN_KEY)).ok()?;
    serde_json::from_slice::<RunKeyFile>(&text)
        .ok()
        .map(|f| f.key)
}

/// Validates every log into `dir/run=<stem>/` whose folder does not already hold the same
/// log validated with the same inputs and flags: `jobs` at a time, each in a rayon pool of
/// `cores / jobs` threads. `done` hears of each run as it ends (reused runs first).
pub fn run(
    logs: &[PathBuf],
    dir: &Path,
    setup: &Setup,
    jobs_at_once: usize,
    cores: usize,
    done: &(dyn Fn(&RunResult) + Sync),
) -> Result<Vec<RunResult>, PipelineError> {
    let jobs = jobs(logs, dir).map_err(campaign_error)?;
    prepare_dir(dir)?;
    let mut results = Vec::new();
    let mut pending = Vec::new();
    for (log, name) in jobs {
        let sha = sha256_file(&log)?;
        let key = setup.key(sha);
        if stored_key(&dir.join(&name)).as_ref() == Some(&key) {
            let code = read_json(&dir.join(&name).join(SUMMARY)).ok().map(|s| {
                if s["verdict"]["pass"] == json!(true) {
                    0
                } else {
                    1
                }
            });
            let r = RunResult {
                name,
                log,
                reused: true,
                exit_code: code,
                error: None,
                seconds: 0.0,
            };
            done(&r);
            results.push(r);
        } else {
            pending.push((log, name, key));
        }
    }
    let jobs_at_once = jobs_at_once.max(1);
    let per_job = (cores / jobs_at_once).max(1);
    let one = |(log, name, key): &(PathBuf, String, RunKey)| {
        let clock = std::time::Instant::now();
        let work = || validate_into(log, &dir.join(name), key, setup, &Silent);
        let r = match rayon::ThreadPoolBuilder::new()
            .num_threads(per_job)
            .thread_name(|i| format!("campaign-job-{i}"))
            .build()
        {
            Ok(pool) => pool.install(work),
            Err(_) => work(),
        };
        let (exit_code, error) = match r {
            Ok(c) => (Some(c), None),
            Err(e) => (None, Some(e)),
        };
        let r = RunResult {
            name: name.clone(),
            log: log.clone(),
            reused: false,
            exit_code,
            error,
            seconds: clock.elapsed().as_secs_f64(),
        };
        done(&r);
        r
    };
    let validated: Vec<RunResult> = match rayon::ThreadPoolBuilder::new()
        .num_threads(jobs_at_once)
        .build()
    {
        Ok(pool) => pool.install(|| pending.par_iter().map(one).collect()),
        Err(_) => pending.iter().map(one).collect(),
    };
    results.extend(validated);
    results.sort_by(|a, b| a.name.cmp(&b.name));
    Ok(results)
}

fn validate_into(
    log: &Path,
    target: &Path,
    key: &RunKey,
    setup: &Setup,
    obs: &dyn Observer,
) -> Result<i32, PipelineError> {
    let out = RunDirWriter::create(target)?;
    let outcome = crate::validate(log, &setup.inputs, &out, obs)?;
    let file = RunKeyFile {
        tool: "guidance".into(),
        log: guidance_run::portable_path(log),
        key: key.clone(),
    };
    let path = out.path(RUN_KEY);
    std::fs::write(
        &path,
        serde_json::to_vec_pretty(&file).expect("a key serialises"),
    )
    .map_err(|e| RunDirError::io(&path, "cannot write", e))?;
    out.commit()?;
    Ok(outcome.exit_code)
}

fn read_json(path: &Path) -> Result<Value, PipelineError> {
    let bytes = std::fs::read(path)
        .map_err(|e| campaign_error(format!("{}: cannot read: {e}", path.display())))?;
    serde_json::from_slice(&bytes)
        .map_err(|e| campaign_error(format!("{}: not JSON: {e}", path.display())))
}

/// What the reduce found.
pub struct Reduced {
    pub summary: Value,
    pub exit_code: i32,
    /// Each run's summary.json, in campaign order (what `--junit` reports per run).
    pub run_summaries: Vec<(String, Value)>,
    /// Every tracked unit with the drift flags raised on it (none: it held still).
    pub drift_by_unit: Vec<(String, Vec<String>)>,
}

/// One run as the reduce reads it from its folder.
struct RunRead {
    row: CampaignRunRow,
    offsets: Vec<CampaignOffsetRow>,
    fit: Vec<CampaignFitRow>,
    summary: Value,
}

fn f(v: &Value) -> Option<f64> {
    v.as_f64()
}

fn read_run(dir: &Path, folder: &str) -> Result<RunRead, PipelineError> {
    let run_dir = dir.join(folder);
    let s = read_json(&run_dir.join(SUMMARY))?;
    let run = folder.strip_prefix("run=").unwrap_or(folder).to_string();
    let measured =
        Manifest::read(&run_dir.join("measured").join(guidance_run::files::MANIFEST)).ok();
    let simulated = Manifest::read(
        &run_dir
            .join("simulated")
            .join(guidance_run::files::MANIFEST),
    )
    .ok();
    let facts = &s["facts"];
    let load_split = s["calibration"]["parameters"]
        .as_array()
        .and_then(|ps| ps.iter().find(|p| p["name"] == "load_split"));
    let row = CampaignRunRow {
        run: run.clone(),
        start_unix_ns: measured.as_ref().and_then(|m| m.start_unix_ns),
        duration_s: f(&facts["duration_s"]).unwrap_or(f64::NAN),
        distance_m: f(&facts["distance_m"]).unwrap_or(f64::NAN),
        top_speed_mps: f(&facts["speed_max_kmh"]).map_or(f64::NAN, |v| v / 3.6),
        verdict: if s["verdict"]["pass"] == json!(true) {
            "pass".into()
        } else {
            "fail".into()
        },
        units_failed: s["verdict"]["units_failed"].as_u64().unwrap_or(0) as u32,
        load_split: load_split.and_then(|p| f(&p["value"])),
        load_split_sigma: load_split.and_then(|p| f(&p["sigma"])),
        lag_s: f(&s["lag"]["lag_s"]).unwrap_or(f64::NAN),
        lag_sigma_s: f(&s["lag"]["sigma_s"]),
        vehicle_sha256: facts["vehicle_sha256"].as_str().map(str::to_string),
        line_sha256: simulated
            .as_ref()
            .and_then(|m| m.input(InputRole::Line, 1))
            .map(|i| i.sha256.clone()),
    };
    let pairs = s["calibration"]["pairs"]
        .as_array()
        .cloned()
        .unwrap_or_default();
    let common_sigma = |unit: &str| {
        pairs
            .iter()
            .find(|p| p["left"] == unit || p["right"] == unit)
            .and_then(|p| f(&p["common_sigma_mm"]))
    };
    let offsets = s["offsets"]
        .as_array()
        .map(|os| {
            os.iter()
                .map(|o| {
                    let unit = o["unit"].as_str().unwrap_or("").to_string();
                    CampaignOffsetRow {
                        run: run.clone(),
                        pair_common_sigma_mm: common_sigma(&unit),
                        unit,
                        offset_mm: f(&o["offset_mm"]).unwrap_or(f64::NAN),
                        sigma_mm: f(&o["sigma_mm"]).unwrap_or(f64::NAN),
                        separated: o["separated"] == json!(true),
                        pair_common_mm: f(&o["pair_common_mm"]),
                    }
                })
                .collect()
        })
        .unwrap_or_default();
    let mut fit = Vec::new();
    for u in s["units"].as_array().map(Vec::as_slice).unwrap_or(&[]) {
        let unit = u["unit"].as_str().unwrap_or("");
        if let Some(signals) = u["signals"].as_object() {
            for (signal, v) in signals {
                fit.push(CampaignFitRow {
                    run: run.clone(),
                    unit: unit.to_string(),
                    signal: signal.clone(),
                    misfit_over_noise: f(&v["misfit_over_noise"]),
                    iso_rating: f(&v["windows"]["run"]["iso"]["overall"]),
                });
            }
        }
    }
    Ok(RunRead {
        row,
        offsets,
        fit,
        summary: s,
    })
}

/// The `run=` folders of `dir` that hold a finished validate (a summary.json), by name.
pub fn run_folders(dir: &Path) -> Result<Vec<String>, PipelineError> {
    let entries = std::fs::read_dir(dir).map_err(|e| RunDirError::io(dir, "cannot list", e))?;
    let mut names: Vec<String> = entries
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with("run=") && dir.join(n).join(SUMMARY).is_file())
        .collect();
    names.sort();
    Ok(names)
}

/// A move of a unit's offset between consecutive runs beyond the drift rule.
#[derive(Clone, Debug, Serialize)]
pub struct Drift {
    pub unit: String,
    /// The first run where the move shows, and the one before it.
    pub run: String,
    pub previous_run: String,
    pub change_mm: f64,
    /// Combined sigma of the two offsets.
    pub sigma_mm: f64,
    pub change_over_sigma: f64,
}

/// A quantity's change between consecutive runs, with its combined sigma (reported, not flagged).
#[derive(Clone, Debug, Serialize)]
pub struct Change {
    pub run: String,
    pub previous_run: String,
    pub change: Option<f64>,
    pub sigma: Option<f64>,
}

fn hypot(a: Option<f64>, b: Option<f64>) -> Option<f64> {
    Some(a?.hypot(b?))
}

/// Builds `dir/campaign/` (runs, offsets and fit tables), `dir/summary.json`, `report.md`
/// and `report.html` from every finished `run=` folder in `dir`, in the order of the logs'
/// start times (then by name). Exit code: 2 a drift, else 1 a run failed, else 0.
pub fn reduce(dir: &Path, rule: &DriftRule) -> Result<Reduced, PipelineError> {
    let folders = run_folders(dir)?;
    if folders.is_empty() {
        return Err(campaign_error(format!(
            "{}: no run= folder with a summary.json to reduce",
            dir.display()
        )));
    }
    let mut runs: Vec<RunRead> = folders
        .iter()
        .map(|n| read_run(dir, n))
        .collect::<Result<_, _>>()?;
    runs.sort_by(|a, b| {
        (a.row.start_unix_ns.unwrap_or(i64::MAX), &a.row.run)
            .cmp(&(b.row.start_unix_ns.unwrap_or(i64::MAX), &b.row.run))
    });
    let mut drifts = Vec::new();
    // The largest move of an offset, in combined sigmas, that stayed below the rule: how
    // close the campaign came to a flag.
    let mut closest: Option<Drift> = None;
    let mut load_split_changes = Vec::new();
    let mut lag_changes = Vec::new();
    for w in runs.windows(2) {
        let (a, b) = (&w[0], &w[1]);
        for ob in &b.offsets {
            let Some(oa) = a.offsets.iter().find(|o| o.unit == ob.unit) else {
                continue;
            };
            let change = ob.offset_mm - oa.offset_mm;
            let sigma = oa.sigma_mm.hypot(ob.sigma_mm);
            if rule.flags(change, sigma) {
                drifts.push(Drift {
                    unit: ob.unit.clone(),
                    run: b.row.run.clone(),
                    previous_run: a.row.run.clone(),
                    change_mm: change,
                    sigma_mm: sigma,
                    change_over_sigma: change.abs() / sigma,
                });
            } else if closest
                .as_ref()
                .is_none_or(|c| change.abs() / sigma > c.change_over_sigma)
            {
                closest = Some(Drift {
                    unit: ob.unit.clone(),
                    run: b.row.run.clone(),
                    previous_run: a.row.run.clone(),
                    change_mm: change,
                    sigma_mm: sigma,
                    change_over_sigma: change.abs() / sigma,
                });
            }
        }
        load_split_changes.push(Change {
            run: b.row.run.clone(),
            previous_run: a.row.run.clone(),
            change: b.row.load_split.zip(a.row.load_split).map(|(x, y)| x - y),
            sigma: hypot(a.row.load_split_sigma, b.row.load_split_sigma),
        });
        lag_changes.push(Change {
            run: b.row.run.clone(),
            previous_run: a.row.run.clone(),
            change: Some(b.row.lag_s - a.row.lag_s),
            sigma: hypot(a.row.lag_sigma_s, b.row.lag_sigma_s),
        });
    }
    let failed = runs.iter().filter(|r| r.row.verdict != "pass").count();
    let exit_code = if !drifts.is_empty() {
        DRIFT
    } else if failed > 0 {
        crate::GATE
    } else {
        crate::PASS
    };
    let run_list: Vec<Value> = runs
        .iter()
        .map(|r| {
            json!({
                "run": r.row.run,
                "folder": format!("run={}", r.row.run),
                "start_unix_ns": r.row.start_unix_ns,
                "verdict": r.row.verdict,
                "units_failed": r.row.units_failed,
                "load_split": r.row.load_split,
                "load_split_sigma": r.row.load_split_sigma,
                "lag_s": r.row.lag_s,
                "lag_sigma_s": r.row.lag_sigma_s,
            })
        })
        .collect();
    let summary = json!({
        "tool": "guidance",
        "version": env!("CARGO_PKG_VERSION"),
        "kind": "campaign",
        "runs": run_list,
        "runs_failed": failed,
        "drift_rule": rule,
        "drifts": drifts,
        "largest_unflagged_move": closest,
        "load_split_changes": load_split_changes,
        "lag_changes": lag_changes,
        "exit_code": exit_code,
    });
    // Tables: a folder swapped in whole.
    let tables = RunDirWriter::create(&dir.join(TABLES_DIR))?;
    write_campaign_tables(
        tables.partial(),
        runs.iter().map(|r| r.row.clone()).collect(),
        runs.iter()
            .flat_map(|r| r.offsets.iter().cloned())
            .collect(),
        runs.iter().flat_map(|r| r.fit.iter().cloned()).collect(),
    )?;
    tables.commit()?;
    let md = markdown(&runs, &drifts, &summary);
    let html = html(&runs, &drifts, &summary);
    let text = serde_json::to_string_pretty(&summary).expect("a summary serialises") + "\n";
    // The reports beside summary.json are replaced only in a folder guidance wrote.
    let ours = guidance_run::is_guidance_output(dir);
    for (name, bytes) in [
        (SUMMARY, text.as_bytes()),
        (REPORT_MD, md.as_bytes()),
        (REPORT_HTML, html.as_bytes()),
    ] {
        let target = dir.join(name);
        guidance_run::write_file_atomically(
            &target,
            |p| {
                if name == SUMMARY {
                    guidance_run::is_guidance_json(p)
                } else {
                    ours
                }
            },
            |w| {
                use std::io::Write;
                w.write_all(bytes)
                    .map_err(|e| RunDirError::io(&target, "cannot write", e))
            },
        )?;
    }
    let drift_by_unit = units_of(&runs)
        .into_iter()
        .map(|u| {
            let flags = drifts
                .iter()
                .filter(|d| d.unit == u)
                .map(drift_line)
                .collect();
            (u, flags)
        })
        .collect();
    Ok(Reduced {
        summary,
        exit_code,
        run_summaries: runs.into_iter().map(|r| (r.row.run, r.summary)).collect(),
        drift_by_unit,
    })
}

fn num(v: Option<f64>, digits: usize) -> String {
    match v {
        Some(x) if x.is_finite() => format!("{x:.digits$}"),
        _ => "-".into(),
    }
}

fn units_of(runs: &[RunRead]) -> Vec<String> {
    let mut units: Vec<String> = Vec::new();
    for r in runs {
        for o in &r.offsets {
            if !units.contains(&o.unit) {
                units.push(o.unit.clone());
            }
        }
    }
    units
}

fn offset_cell(r: &RunRead, unit: &str) -> String {
    r.offsets
        .iter()
        .find(|o| o.unit == unit)
        .map(|o| {
            format!(
                "{:+.4} ± {:.4}{}",
                o.offset_mm,
                o.sigma_mm,
                if o.separated { "" } else { " (sum only)" }
            )
        })
        .unwrap_or_else(|| "-".into())
}

fn drift_line(d: &Drift) -> String {
    format!(
        "{}: moved {:+.3} mm (± {:.4} mm, {:.1} σ) from run {} to run {}",
        d.unit, d.change_mm, d.sigma_mm, d.change_over_sigma, d.previous_run, d.run
    )
}

fn markdown(runs: &[RunRead], drifts: &[Drift], summary: &Value) -> String {
    let mut s = String::from("# Campaign\n\n");
    let rule = &summary["drift_rule"];
    s.push_str(&format!(
        "{} runs, {} failed; drift rule: an offset moving by more than {} combined σ and more than {} mm between consecutive runs.\n\n",
        runs.len(),
        summary["runs_failed"],
        rule["k_sigma"],
        rule["min_mm"]
    ));
    s.push_str("## Drift\n\n");
    if drifts.is_empty() {
        s.push_str("No sensor offset drifted.\n\n");
    }
    for d in drifts {
        s.push_str(&format!("- **{}**\n", drift_line(d)));
    }
    if !drifts.is_empty() {
        s.push('\n');
    }
    s.push_str("## Runs\n\n| run | start (unix ns) | duration s | distance m | top speed m/s | verdict | units failed | load split | lag s |\n| --- | --- | --- | --- | --- | --- | --- | --- | --- |\n");
    for r in runs {
        let x = &r.row;
        s.push_str(&format!(
            "| [{}](run={}/report.md) | {} | {:.1} | {:.1} | {:.2} | {} | {} | {} ± {} | {} ± {} |\n",
            x.run,
            x.run,
            x.start_unix_ns.map_or("-".into(), |t| t.to_string()),
            x.duration_s,
            x.distance_m,
            x.top_speed_mps,
            x.verdict,
            x.units_failed,
            num(x.load_split, 4),
            num(x.load_split_sigma, 4),
            num(Some(x.lag_s), 3),
            num(x.lag_sigma_s, 3),
        ));
    }
    s.push_str("\n## Sensor offsets (mm, ± σ)\n\n| unit |");
    for r in runs {
        s.push_str(&format!(" {} |", r.row.run));
    }
    s.push_str("\n| --- |");
    for _ in runs {
        s.push_str(" --- |");
    }
    s.push('\n');
    for u in units_of(runs) {
        s.push_str(&format!("| {u} |"));
        for r in runs {
            s.push_str(&format!(" {} |", offset_cell(r, &u)));
        }
        s.push('\n');
    }
    s
}

/// A folder name as a relative URL path segment.
fn url_segment(text: &str) -> String {
    let mut s = String::new();
    for b in text.bytes() {
        if b.is_ascii_alphanumeric() || b"-_.=".contains(&b) {
            s.push(b as char);
        } else {
            s.push_str(&format!("%{b:02X}"));
        }
    }
    s
}

/// The campaign's interactive figures: each unit's offset across runs with sigma bars
/// (flagged units first), and the load split and lag across runs.
fn figures(runs: &[RunRead], drifts: &[Drift]) -> Vec<Figure> {
    let names: Vec<String> = runs.iter().map(|r| r.row.run.clone()).collect();
    let index = |fig: &mut Figure| fig.array((0..runs.len()).map(|i| i as f64));
    let series = |fig: &mut Figure, label: &str, colour: &str, v: Vec<f64>, sd: Vec<f64>| {
        let data = fig.array(v);
        let sigma = Some(fig.array(sd));
        Series {
            label: label.into(),
            color: colour.into(),
            data,
            sigma,
            points: true,
        }
    };
    let mut offsets = Figure::new(
        "offsets",
        "Sensor offset of each unit across the runs (± 1 σ), drifting units first",
        FigureKind::Series,
        vec![XMode::new("run", "run")],
    );
    let mut units = units_of(runs);
    units.sort_by_key(|u| !drifts.iter().any(|d| &d.unit == u));
    for u in units {
        let pick = |f: fn(&CampaignOffsetRow) -> f64| -> Vec<f64> {
            runs.iter()
                .map(|r| r.offsets.iter().find(|o| o.unit == u).map_or(f64::NAN, f))
                .collect()
        };
        let x = index(&mut offsets);
        let flagged = drifts.iter().any(|d| d.unit == u);
        let s = series(
            &mut offsets,
            "offset",
            if flagged { "#b00" } else { "#146" },
            pick(|o| o.offset_mm),
            pick(|o| o.sigma_mm),
        );
        offsets.panels.push(Panel {
            title: format!("{u}{}", if flagged { " (DRIFT)" } else { "" }),
            y_label: "offset (mm)".into(),
            x: BTreeMap::from([("run".to_string(), x)]),
            series: vec![s],
            x_names: Some(names.clone()),
            ..Panel::default()
        });
    }
    let mut runs_fig = Figure::new(
        "load-lag",
        "Load split and lag across the runs (± 1 σ)",
        FigureKind::Series,
        vec![XMode::new("run", "run")],
    );
    let nan = |v: Option<f64>| v.unwrap_or(f64::NAN);
    for (title, y, v, sd) in [
        (
            "load split (head/tail)",
            "load split",
            runs.iter()
                .map(|r| nan(r.row.load_split))
                .collect::<Vec<_>>(),
            runs.iter().map(|r| nan(r.row.load_split_sigma)).collect(),
        ),
        (
            "bus lag",
            "lag (s)",
            runs.iter().map(|r| r.row.lag_s).collect(),
            runs.iter().map(|r| nan(r.row.lag_sigma_s)).collect(),
        ),
    ] {
        let x = index(&mut runs_fig);
        let s = series(&mut runs_fig, title, "#146", v, sd);
        runs_fig.panels.push(Panel {
            title: title.into(),
            y_label: y.into(),
            x: BTreeMap::from([("run".to_string(), x)]),
            series: vec![s],
            x_names: Some(names.clone()),
            ..Panel::default()
        });
    }
    vec![offsets, runs_fig]
}

fn html(runs: &[RunRead], drifts: &[Drift], summary: &Value) -> String {
    let figs = figures(runs, drifts);
    let mut s = format!(
        "<!DOCTYPE html>\n<html lang=\"en\" class=\"no-js\"><head><meta charset=\"utf-8\"><title>Campaign</title>\n<style>body{{font-family:sans-serif;margin:2em}}table{{border-collapse:collapse}}td,th{{border:1px solid #ccc;padding:2px 6px;text-align:right}}td:first-child,th:first-child{{text-align:left}}.fail,.drift{{color:#b00;font-weight:bold}}.pass{{color:#070}}</style>\n{}</head><body>\n<h1>Campaign</h1>\n",
        interactive::head()
    );
    let rule = &summary["drift_rule"];
    s.push_str(&format!(
        "<p>{} runs, {} failed; drift rule: an offset moving by more than {} combined σ and more than {} mm between consecutive runs.</p>\n<h2>Drift</h2>\n",
        runs.len(),
        escape_markup(&summary["runs_failed"].to_string()),
        escape_markup(&rule["k_sigma"].to_string()),
        escape_markup(&rule["min_mm"].to_string())
    ));
    if drifts.is_empty() {
        s.push_str("<p>No sensor offset drifted.</p>\n");
    } else {
        s.push_str("<ul>\n");
        for d in drifts {
            s.push_str(&format!(
                "<li class=\"drift\">{}</li>\n",
                escape_markup(&drift_line(d))
            ));
        }
        s.push_str("</ul>\n");
    }
    s.push_str("<h2>Runs</h2>\n<table><tr><th>run</th><th>start (unix ns)</th><th>duration s</th><th>distance m</th><th>top speed m/s</th><th>verdict</th><th>units failed</th><th>load split</th><th>lag s</th></tr>\n");
    for r in runs {
        let x = &r.row;
        s.push_str(&format!(
            "<tr><td><a href=\"{}/report.html\">{}</a></td><td>{}</td><td>{:.1}</td><td>{:.1}</td><td>{:.2}</td><td class=\"{}\">{}</td><td>{}</td><td>{} ± {}</td><td>{} ± {}</td></tr>\n",
            escape_markup(&url_segment(&format!("run={}", x.run))),
            escape_markup(&x.run),
            x.start_unix_ns.map_or("-".into(), |t| t.to_string()),
            x.duration_s,
            x.distance_m,
            x.top_speed_mps,
            escape_markup(&x.verdict),
            escape_markup(&x.verdict),
            x.units_failed,
            num(x.load_split, 4),
            num(x.load_split_sigma, 4),
            num(Some(x.lag_s), 3),
            num(x.lag_sigma_s, 3),
        ));
    }
    s.push_str("</table>\n");
    s.push_str(&interactive::placeholder("load-lag"));
    s.push_str("<h2>Sensor offsets (mm, ± σ)</h2>\n");
    s.push_str(&interactive::placeholder("offsets"));
    s.push_str("<table><tr><th>unit</th>");
    for r in runs {
        s.push_str(&format!("<th>{}</th>", escape_markup(&r.row.run)));
    }
    s.push_str("</tr>\n");
    for u in units_of(runs) {
        s.push_str(&format!("<tr><td>{}</td>", escape_markup(&u)));
        for r in runs {
            let flagged = drifts.iter().any(|d| d.unit == u && d.run == r.row.run);
            s.push_str(&format!(
                "<td{}>{}</td>",
                if flagged { " class=\"drift\"" } else { "" },
                escape_markup(&offset_cell(r, &u))
            ));
        }
        s.push_str("</tr>\n");
    }
    s.push_str("</table>\n");
    s.push_str(&interactive::scripts(&figs));
    s.push_str("</body></html>\n");
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_hive_folders_and_collisions_are_refused() {
        assert_eq!(run_dir_name(Path::new("a/day 1.log")), "run=day_1");
        assert!(jobs(&["a/x.log".into(), "b/x.log".into()], Path::new("o")).is_err());
        let j = jobs(&["b.log".into(), "a.log".into()], Path::new("o")).unwrap();
        assert_eq!(j[0].1, "run=a");
    }

    #[test]
    fn html_values_are_escaped() {
        assert_eq!(
            escape_markup("<a href=\"x\">&'"),
            "&lt;a href=&quot;x&quot;&gt;&amp;&#39;"
        );
        assert_eq!(url_segment("run=a b"), "run=a%20b");
    }

    #[test]
    fn the_drift_rule_needs_both_sigmas_and_millimetres() {
        let r = DriftRule::default();
        assert!(r.flags(0.3, 0.005));
        assert!(!r.flags(0.04, 0.001), "below the minimum in mm");
        assert!(!r.flags(0.3, 0.1), "within k sigmas");
    }
}

//! The validation report: `summary.json` (every number), `report.md` and a self-contained
//! `report.html` (the same numbers, plots embedded), `plots/*.png`, and `calibration.json`
//! (what `guidance risk` re-simulates with).

mod content;
mod figures;
mod html;
pub mod interactive;
pub mod junit;
mod markdown;
pub mod plots;
pub mod risk_report;

use crate::compare::Comparison;
use crate::run_data::RunData;
use crate::CompareError;
use guidance_model::vehicle::sensor_offset_key;
use guidance_model::Vehicle;
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// `text` safe inside HTML or XML, in element text and in quoted attribute values: the one
/// escaping of every report (HTML, the campaign's, JUnit).
pub fn escape_markup(text: &str) -> String {
    let mut s = String::with_capacity(text.len());
    for c in text.chars() {
        match c {
            '&' => s.push_str("&amp;"),
            '<' => s.push_str("&lt;"),
            '>' => s.push_str("&gt;"),
            '"' => s.push_str("&quot;"),
            '\'' => s.push_str("&#39;"),
            c => s.push(c),
        }
    }
    s
}

/// What the report says about the two runs beyond the comparison itself.
#[derive(Clone, Debug, Default, Serialize)]
pub struct RunFacts {
    pub measured_dir: String,
    pub simulated_dir: String,
    pub source_log: Option<String>,
    pub source_sha256: Option<String>,
    pub duration_s: f64,
    pub distance_m: f64,
    pub speed_min_kmh: f64,
    pub speed_max_kmh: f64,
    /// Ingest counts of the measured run (frames, rejected, lost, ...).
    pub counts: BTreeMap<String, u64>,
    pub vehicle: String,
    pub vehicle_sha256: Option<String>,
    pub line: Option<String>,
}

impl RunFacts {
    pub fn from_dirs(measured: &Path, simulated: &Path) -> RunFacts {
        RunFacts {
            measured_dir: measured.display().to_string(),
            simulated_dir: simulated.display().to_string(),
            ..RunFacts::default()
        }
    }

    fn fill(&mut self, measured: &RunData, vehicle: &Vehicle) {
        if let Some(m) = &measured.manifest {
            if let Some(i) = m.inputs.first() {
                self.source_log = Some(i.path.clone());
                self.source_sha256 = Some(i.sha256.clone());
            }
            self.counts = m.counts.clone();
        }
        let v = &measured.speed_mps;
        self.duration_s = v.t_last() - v.t_first();
        self.distance_m = measured.distance_m.value.last().copied().unwrap_or(0.0);
        self.speed_min_kmh = v.value.iter().fold(f64::INFINITY, |a, b| a.min(*b)) * 3.6;
        self.speed_max_kmh = v.value.iter().fold(f64::NEG_INFINITY, |a, b| a.max(*b)) * 3.6;
        self.vehicle = vehicle.name.clone();
    }
}

#[derive(Serialize)]
struct Summary<'a> {
    tool: &'static str,
    version: &'static str,
    facts: &'a RunFacts,
    #[serde(flatten)]
    comparison: &'a Comparison,
}

/// The magnet positions front to back with their units (lf, lb, rf, rb), for the fig. 21-24
/// layout.
fn positions(vehicle: &Vehicle) -> Vec<(String, Vec<String>)> {
    let mut out: Vec<(String, Vec<String>)> = Vec::new();
    for m in &vehicle.magnets {
        let pos = m
            .name
            .rsplit_once('-')
            .map_or(m.name.as_str(), |p| p.0)
            .to_string();
        let names = m.units.iter().map(|&u| vehicle.units[u].name.clone());
        match out.iter_mut().find(|(p, _)| *p == pos) {
            Some((_, v)) => v.extend(names),
            None => out.push((pos, names.collect())),
        }
    }
    out
}

/// Writes one text file of a report.
fn write_text(out: &Path, name: &str, text: String) -> Result<(), CompareError> {
    let p = out.join(name);
    std::fs::write(&p, text).map_err(|e| io(&p, e))
}

/// `report.md` (plots linked from `plots/`) and `report.html` (plots embedded) from one set of
/// blocks; `plots`: (key, caption, PNG path). `good` colours the verdict heading.
fn write_documents(
    out: &Path,
    title: &str,
    blocks: Vec<content::Block>,
    plots: &[(String, String, PathBuf)],
    figures: &[interactive::Figure],
    good: bool,
) -> Result<(), CompareError> {
    let linked: Vec<(String, String, String)> = plots
        .iter()
        .map(|(k, t, p)| {
            let name = p.file_name().map(|n| n.to_string_lossy().into_owned());
            (
                k.clone(),
                t.clone(),
                format!("plots/{}", name.unwrap_or_default()),
            )
        })
        .collect();
    write_text(
        out,
        "report.md",
        markdown::render_blocks(blocks.clone(), &linked),
    )?;
    let embedded: Vec<(String, String, Vec<u8>)> = plots
        .iter()
        .map(|(k, t, p)| {
            std::fs::read(p)
                .map(|b| (k.clone(), t.clone(), b))
                .map_err(|e| io(p, e))
        })
        .collect::<Result<_, _>>()?;
    write_text(
        out,
        "report.html",
        html::render_blocks(title, blocks, &embedded, figures, good),
    )
}

fn io(path: &Path, e: std::io::Error) -> CompareError {
    CompareError::Io {
        path: path.display().to_string(),
        message: e.to_string(),
    }
}

/// Writes every report file into `out` (created if needed) and returns the summary JSON.
pub fn write(
    out: &Path,
    c: &Comparison,
    facts: &RunFacts,
    measured: &RunData,
    vehicle: &Vehicle,
) -> Result<serde_json::Value, CompareError> {
    let mut facts = facts.clone();
    facts.fill(measured, vehicle);
    let plots_dir = out.join("plots");
    std::fs::create_dir_all(&plots_dir).map_err(|e| io(&plots_dir, e))?;
    let mut pngs: Vec<(String, String, PathBuf)> = Vec::new();
    let p = plots_dir.join("speed.png");
    plots::speed(&p, measured)?;
    pngs.push(("speed".into(), "Measured speed (fig. 20)".into(), p));
    for (pos, units) in positions(vehicle) {
        let units: Vec<String> = units
            .into_iter()
            .filter(|u| c.series.contains_key(u))
            .collect();
        if units.is_empty() {
            continue;
        }
        let p = plots_dir.join(format!("{pos}.png"));
        plots::position(&p, c, &pos, &units)?;
        pngs.push((
            pos.clone(),
            format!("{pos}: measured (red) and calibrated model (blue), gap and current"),
            p,
        ));
    }
    if let Some(model) = &c.calibrated {
        let p = plots_dir.join("all-units.png");
        let off = |u: &str| {
            c.calibrated_parameters
                .get(&sensor_offset_key(u))
                .copied()
                .unwrap_or(0.0)
        };
        plots::all_units(&p, model, &off)?;
        pngs.push(("all-units".into(), "Model, all units (fig. 18)".into(), p));
    }
    let summary = serde_json::to_value(Summary {
        tool: "guidance",
        version: env!("CARGO_PKG_VERSION"),
        facts: &facts,
        comparison: c,
    })
    .map_err(|e| CompareError::Data(e.to_string()))?;
    write_text(
        out,
        "summary.json",
        serde_json::to_string_pretty(&summary).expect("JSON") + "\n",
    )?;
    write_text(out, "calibration.json", calibration_json(c, &facts) + "\n")?;
    let keys: Vec<(String, String)> = pngs
        .iter()
        .map(|(k, t, _)| (k.clone(), t.clone()))
        .collect();
    let mut units = figures::validate_units(c, measured);
    units.replaces = keys
        .iter()
        .map(|(k, _)| k.clone())
        .filter(|k| k != "speed" && k != "all-units")
        .collect();
    write_documents(
        out,
        &format!("Guidance validation: {}", facts.measured_dir),
        content::build(c, &facts, &keys),
        &pngs,
        &[units],
        c.verdict.pass,
    )?;
    Ok(summary)
}

/// What `guidance risk` needs to re-simulate the calibrated model.
fn calibration_json(c: &Comparison, facts: &RunFacts) -> String {
    use crate::calibration_file::{CalibrationFile, OffsetEntry};
    CalibrationFile {
        vehicle: facts.vehicle.clone(),
        vehicle_sha256: facts.vehicle_sha256.clone(),
        source_log_sha256: facts.source_sha256.clone(),
        lag_s: c.lag.lag_s,
        lag_sigma_s: c.lag.sigma_s.is_finite().then_some(c.lag.sigma_s),
        parameters: c.calibrated_parameters.clone(),
        calibration: Some(c.calibration.clone()),
        sensor_offsets: c
            .offsets
            .iter()
            .map(|o| {
                (
                    o.unit.clone(),
                    OffsetEntry {
                        offset_mm: o.offset_mm,
                        sigma_mm: o.sigma_mm,
                        separated: o.separated,
                    },
                )
            })
            .collect(),
    }
    .to_json()
}

/// The verdict and the unit table as plain text for the terminal.
pub fn text_summary(c: &Comparison, out: &Path) -> String {
    let mut s = format!(
        "verdict: {} ({} passed, {} failed, {} skipped)\n",
        if c.verdict.pass { "PASS" } else { "FAIL" },
        c.verdict.units_passed,
        c.verdict.units_failed,
        c.verdict.units_skipped
    );
    for r in &c.verdict.reasons {
        s.push_str(&format!("  {r}\n"));
    }
    s.push_str(&format!("lag {:+.3} s", c.lag.lag_s));
    for p in &c.calibration.parameters {
        s.push_str(&format!("; {} = {:.4} ± {:.4}", p.name, p.value, p.sigma));
    }
    s.push_str(&format!(" ({} simulations)", c.calibration.simulations));
    s.push('\n');
    s.push_str(&markdown::unit_table(c));
    s.push_str(&format!("report: {}\n", out.join("report.html").display()));
    s
}

//! A simulation of the guidance model written as a run directory: the tables filled while the
//! solver runs ([`tables`]), the manifest that records how the run was made, and the summary
//! the commands print. The model does not know the run directory and `run` does not know the
//! model; this crate is where the two meet for `simulate`, `sweep` and `validate`.

pub mod tables;

use guidance_model::contact::{closer_end, ClosestEnd, ContactSummary, ContactTally};
use guidance_model::{simulate_streamed, Line, SimConfig, SimError, SpeedProfile, Vehicle};
use guidance_run::{
    files, InputFile, InputRole, Manifest, RunDirError, RunDirWriter, RunKind, SegmentRecord,
    SimulatedDetails, SpeedSource,
};
use serde::Serialize;
use std::path::{Path, PathBuf};
use tables::SimTables;

#[derive(Debug, thiserror::Error)]
pub enum SimRunError {
    /// The output could not be written (or `--out` was refused).
    #[error(transparent)]
    Output(#[from] RunDirError),
    /// The model could not be simulated as asked.
    #[error("{0}")]
    Model(#[from] SimError),
    /// A run has no speed table to drive the model by.
    #[error("{path}: no speed table (ingest with a unit map that names the speed message)")]
    NoSpeed { path: String },
    /// A speed table that is not a speed profile.
    #[error("{path}: {message}")]
    BadSpeed { path: String, message: String },
    /// An input that could not be read to be hashed.
    #[error("{path}: cannot hash input: {source}")]
    Input {
        path: String,
        source: std::io::Error,
    },
}

/// One simulated run directory to make: the model, what drives it and where it goes.
pub struct SimRunJob<'a> {
    pub vehicle: &'a Vehicle,
    pub line: &'a Line,
    /// The vehicle and line files' manifest entries, as they were read.
    pub model_inputs: &'a [InputFile; 2],
    pub speed: &'a SpeedProfile,
    pub config: SimConfig,
    /// The `KEY=VALUE` overrides applied to the vehicle, for the manifest.
    pub overrides: &'a [String],
    /// How the speed was given, for the manifest.
    pub speed_source: SpeedSource,
    /// The measured speed table the profile came from (`--speed-from`), hashed into the
    /// manifest.
    pub speed_table: Option<PathBuf>,
    pub out: &'a Path,
    /// The enclosing output being written (`validate`'s), so inputs under it are recorded by
    /// their final names.
    pub shown: Option<&'a RunDirWriter>,
}

/// What `simulate` prints (fields in alphabetical order, as the JSON has always had them).
#[derive(Clone, Debug, Serialize)]
pub struct SimSummary {
    pub contact: ContactSummary,
    /// Where the closest magnet end came closest: "t1-l front end, t = 64.14 s".
    pub min_edge_at: String,
    /// The smallest gap of any magnet end (mm; infinite for a run without samples).
    pub min_edge_gap_mm: f64,
    pub out: String,
    pub samples: u64,
    pub solver_steps: u64,
    /// Set by `sweep`: the run's constant speed.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub speed_kmh: Option<f64>,
}

impl SimSummary {
    /// "no magnet end touches the rail", or "contact: 2 events, 1.40 s, peak 13.4 kN (t1-l
    /// front, t4-l back)".
    pub fn contact_text(&self) -> String {
        let c = &self.contact;
        if c.events == 0 {
            return "no magnet end touches the rail".into();
        }
        let ends: Vec<String> = c
            .ends
            .iter()
            .map(|e| format!("{} {}", e.magnet, e.end))
            .collect();
        format!(
            "contact: {} events, {:.2} s, peak {:.1} kN ({})",
            c.events,
            c.time_s,
            c.peak_n / 1e3,
            ends.join(", ")
        )
    }
}

/// The measured speed of a run directory (its `speed.parquet`) as a profile; gaps up to
/// `max_gap_s` are bridged.
pub fn speed_from_run(run: &Path, max_gap_s: f64) -> Result<SpeedProfile, SimRunError> {
    let path = run.join(files::SPEED);
    let shown = path.display().to_string();
    if !path.exists() {
        return Err(SimRunError::NoSpeed { path: shown });
    }
    let bad = |message: String| SimRunError::BadSpeed {
        path: shown.clone(),
        message,
    };
    let rows = guidance_run::read_speed(&path).map_err(|e| bad(e.to_string()))?;
    let mut samples: Vec<(f64, f64)> = rows.iter().map(|r| (r.t_s, r.speed_mps)).collect();
    // Arrival order may go backwards by a frame or two: the profile wants time order.
    samples.sort_by(|a, b| a.0.total_cmp(&b.0));
    SpeedProfile::from_samples(&samples, max_gap_s).map_err(|e| bad(e.to_string()))
}

/// What a run's samples showed, folded one sample at a time.
struct RunFacts {
    tally: ContactTally,
    closest: Option<ClosestEnd>,
    samples: u64,
    t_first_s: Option<f64>,
    /// Time and front position of the last sample.
    last: Option<(f64, f64)>,
}

/// Simulates and writes the run directory, the tables filled while the solver runs and no
/// sample kept (memory flat however long the run). `progress` is told the fraction done.
pub fn simulate_run(
    job: &SimRunJob,
    progress: &mut dyn FnMut(f64),
) -> Result<SimSummary, SimRunError> {
    let (vehicle, line) = (job.vehicle, job.line);
    let dir = RunDirWriter::create(job.out)?;
    let mut tables = SimTables::create(&dir, vehicle)?;
    let mut facts = RunFacts {
        tally: ContactTally::new(vehicle),
        closest: None,
        samples: 0,
        t_first_s: None,
        last: None,
    };
    let r = simulate_streamed(vehicle, line, job.speed, &job.config, progress, |sample| {
        tables.push(&sample);
        facts.tally.push(&sample);
        facts.closest = closer_end(facts.closest, &sample);
        facts.samples += 1;
        facts.t_first_s.get_or_insert(sample.t_s);
        facts.last = Some((sample.t_s, sample.obs.s_front_m));
    })?;
    tables.finish(&dir)?;
    let contact = facts.tally.summary();
    let manifest = simulated_manifest(job, &r, &facts, &contact)?;
    dir.write_manifest(&manifest)?;
    dir.commit()?;
    let (min_edge_gap_mm, min_edge_at) = match facts.closest {
        Some(c) => (
            c.gap_m * 1e3,
            format!(
                "{} {} end, t = {:.2} s",
                vehicle.magnets[c.magnet].name,
                guidance_model::magnet::END_NAMES[c.end],
                c.t_s
            ),
        ),
        None => (f64::INFINITY, String::new()),
    };
    Ok(SimSummary {
        contact,
        min_edge_at,
        min_edge_gap_mm,
        out: job.out.display().to_string(),
        samples: facts.samples,
        solver_steps: r.stats.accepted as u64,
        speed_kmh: None,
    })
}

/// The manifest of a simulated run: its inputs by role, its counts, and the details a later
/// stage rebuilds the model from.
fn simulated_manifest(
    job: &SimRunJob,
    r: &guidance_model::StreamedRun,
    facts: &RunFacts,
    contact: &ContactSummary,
) -> Result<Manifest, SimRunError> {
    let (vehicle, line) = (job.vehicle, job.line);
    let mut m = Manifest::new(RunKind::Simulated);
    // Vehicle and line as read (a file, or the embedded default), then the measured speed.
    m.inputs.extend(job.model_inputs.iter().cloned());
    if let Some(p) = &job.speed_table {
        let mut input = InputFile::hash(p)
            .map_err(|source| SimRunError::Input {
                path: p.display().to_string(),
                source,
            })?
            .with_role(InputRole::Speed);
        if let Some(shown) = &job.shown {
            input.path = shown.shown(p).display().to_string();
        }
        m.inputs.push(input);
    }
    m.t_first_s = facts.t_first_s.unwrap_or(0.0);
    m.t_last_s = facts.last.map_or(0.0, |l| l.0);
    for (k, v) in [
        ("samples", facts.samples),
        ("solver_steps", r.stats.accepted as u64),
        ("solver_rejected", r.stats.rejected as u64),
        ("rhs_evaluations", r.stats.evaluations as u64),
    ] {
        m.counts.insert(k.into(), v);
    }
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
        rate_hz: job.config.rate_hz,
        solver: Some(job.config.method.name().to_string()),
        overrides: job.overrides.to_vec(),
        distance_m: facts.last.map_or(0.0, |l| l.1 - r.start_s_m),
        // run does not know the model's types: the contact goes in as JSON.
        contact: serde_json::to_value(contact).expect("a contact summary is plain data"),
    };
    m.details = serde_json::to_value(&details).expect("simulated details are plain data");
    m.parameters = serde_json::to_value(&vehicle.table).expect("a parameter table is plain data");
    Ok(m)
}

#[cfg(test)]
mod tests {
    use super::*;
    use guidance_run::{read_table, str_values, RunKind};

    fn model() -> (Vehicle, Line) {
        let v = Vehicle::parse(include_str!("../../data/vehicle/tr08.toml"), "tr08.toml").unwrap();
        let l = Line::parse(include_str!("../../data/line/jiading-curve.toml"), "l.toml").unwrap();
        (v, l)
    }

    #[test]
    fn the_run_directory_records_how_it_was_made_and_what_the_summary_says() {
        let (mut vehicle, line) = model();
        vehicle.set("load_split", 0.02).unwrap();
        let tmp = tempfile::tempdir().unwrap();
        let out = tmp.path().join("sim");
        let inputs = [
            InputFile::of_bytes("v.toml", b"v").with_role(InputRole::Vehicle),
            InputFile::of_bytes("l.toml", b"l").with_role(InputRole::Line),
        ];
        let speed = SpeedProfile::constant(20.0, 3.0).unwrap();
        let overrides = vec!["load_split=0.02".to_string()];
        let job = SimRunJob {
            vehicle: &vehicle,
            line: &line,
            model_inputs: &inputs,
            speed: &speed,
            config: SimConfig {
                rate_hz: 20.0,
                start_s_m: Some(100.0),
                ..SimConfig::default()
            },
            overrides: &overrides,
            speed_source: SpeedSource::ConstantKmh(72.0),
            speed_table: None,
            out: &out,
            shown: None,
        };
        let mut last_fraction = 0.0;
        let s = simulate_run(&job, &mut |f| last_fraction = f).unwrap();
        assert!((last_fraction - 1.0).abs() < 1e-9, "{last_fraction}");
        // 3 s at 20 Hz, both ends included.
        assert_eq!(s.samples, 61);
        let m = Manifest::read(&out.join(files::MANIFEST)).unwrap();
        assert_eq!(m.kind, RunKind::Simulated);
        assert_eq!(m.counts["samples"], 61);
        assert_eq!(m.input(InputRole::Line, 1).unwrap().path, "l.toml");
        let d = m.simulated_details().unwrap();
        assert_eq!(
            (d.start_s_m, d.rate_hz, d.overrides),
            (100.0, 20.0, overrides)
        );
        assert!((d.distance_m - 60.0).abs() < 1e-6, "{}", d.distance_m);
        assert_eq!(d.line_segments.len(), line.segments.len());
        // The summary's closest end is the minimum of edges.parquet, read back independently.
        let edges = read_table(&out.join(files::EDGES)).unwrap();
        assert_eq!(edges.height(), 61 * vehicle.magnets.len() * 2);
        let gaps = guidance_run::f64_col(&edges, "gap_mm").unwrap();
        let (k, min) = gaps
            .iter()
            .map(|g| g.unwrap())
            .enumerate()
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .unwrap();
        assert_eq!(s.min_edge_gap_mm, min);
        let magnet = str_values(&edges, "magnet").unwrap()[k].clone().unwrap();
        assert!(
            s.min_edge_at.starts_with(&magnet),
            "{} vs {magnet}",
            s.min_edge_at
        );
        let units = read_table(&out.join(files::UNITS)).unwrap();
        assert_eq!(units.height(), 61 * vehicle.units.len());
    }

    #[test]
    fn a_run_without_a_speed_table_is_named() {
        let tmp = tempfile::tempdir().unwrap();
        let e = speed_from_run(tmp.path(), 2.0).unwrap_err();
        assert!(matches!(e, SimRunError::NoSpeed { .. }));
        assert!(e.to_string().contains("speed.parquet"), "{e}");
    }
}

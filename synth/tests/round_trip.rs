//! synth -> ingest recovers what was sent: every transmitted value within the DBC's
//! resolution, every dropped frame as a counter gap, nothing lost; with all perturbations off
//! the ingested gaps and currents are the model's.

use guidance_ingest::{candump, ingest_log, Database, IngestJob, UnitMap};
use guidance_model::{Line, Vehicle};
use guidance_synth::profile::{profile, samples_from_phases, Phase};
use guidance_synth::{synthesize, Synthesized, Truth};
use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

struct Fixture {
    vehicle: Vehicle,
    line: Line,
    db: Database,
    map: UnitMap,
}

fn fixture() -> Fixture {
    let db = Database::load(&root().join("data/can/guidance.dbc")).unwrap();
    let map = UnitMap::load(&root().join("data/can/units.toml"), &db).unwrap();
    Fixture {
        vehicle: Vehicle::load(&root().join("data/vehicle/tr08.toml")).unwrap(),
        line: Line::load(&root().join("data/line/jiading-curve.toml")).unwrap(),
        db,
        map,
    }
}

fn short_run(fx: &Fixture, truth: &Truth, seed: u64) -> Synthesized {
    let phases = [
        Phase::Hold { duration_s: 2.0 },
        Phase::Ramp {
            to_kmh: 20.0,
            accel_mps2: 1.0,
        },
        Phase::Cruise { duration_s: 5.0 },
    ];
    let speed = profile(&samples_from_phases(&phases).unwrap()).unwrap();
    synthesize(
        &fx.vehicle,
        &fx.line,
        &speed,
        truth,
        &fx.db,
        &fx.map,
        &sample_rate(),
        seed,
        |_| {},
    )
    .unwrap()
}

fn ingest(
    fx: &Fixture,
    s: &Synthesized,
    dir: &Path,
) -> (
    guidance_ingest::IngestSummary,
    Vec<guidance_run::UnitSample>,
) {
    let mut text = String::new();
    for f in &s.frames {
        candump::format_line(f, "can0", &mut text);
    }
    let log = dir.join("synth.log");
    std::fs::write(&log, text).unwrap();
    let out = dir.join("run");
    let dbc = root().join("data/can/guidance.dbc");
    let map_path = root().join("data/can/units.toml");
    let job = IngestJob {
        log: &log,
        format: None,
        db: &fx.db,
        dbc_input: &guidance_run::InputFile::hash(&dbc).unwrap(),
        map: Some((&fx.map, &guidance_run::InputFile::hash(&map_path).unwrap())),
        unit_view_note: None,
        out: &out,
    };
    let summary = ingest_log(&job, &|_| {}).unwrap();
    (
        summary,
        guidance_run::read_units(&out.join("units.parquet")).unwrap(),
    )
}

#[test]
fn every_transmitted_value_is_recovered_and_drops_are_counter_gaps() {
    let fx = fixture();
    let truth = Truth {
        load_split: Some(0.03),
        gap_noise_mm: Some(0.02),
        current_noise_a: Some(0.05),
        update_interval_ms: Some([100.0, 200.0]),
        speed_interval_ms: Some(100.0),
        dropped_fraction: Some(0.05),
        spikes: Some(3),
        spike_mm: Some(2.0),
        sensor_offset_mm: [("t1-lf".to_string(), 0.7)].into_iter().collect(),
        ..Truth::default()
    };
    let s = short_run(&fx, &truth, 42);
    let tmp = tempfile::tempdir().unwrap();
    let (summary, units) = ingest(&fx, &s, tmp.path());
    let c = &summary.counts;
    assert_eq!(c.frames as usize, s.frames.len(), "nothing lost");
    assert_eq!((c.rejected, c.decoded), (0, c.frames));
    let sent: Vec<_> = s.transmitted.iter().filter(|t| !t.dropped).collect();
    assert_eq!(units.len(), sent.len());
    // Ingest keeps arrival order; match each unit's rows in time order.
    for unit in fx.vehicle.units.iter().map(|u| u.name.as_str()) {
        let tx: Vec<_> = sent.iter().filter(|t| t.unit == unit).collect();
        let rx: Vec<_> = units.iter().filter(|r| r.unit == unit).collect();
        assert_eq!(tx.len(), rx.len(), "{unit}");
        for (t, r) in tx.iter().zip(&rx) {
            assert!(
                (t.t_s - r.t_s).abs() < 1.5e-6,
                "{unit}: t {} vs {}",
                t.t_s,
                r.t_s
            );
            assert!(
                (t.gap_mm - r.gap_mm.unwrap()).abs() <= 0.005 + 1e-9,
                "{unit}: gap {} vs {}",
                t.gap_mm,
                r.gap_mm.unwrap()
            );
            assert!(
                (t.current_a - r.current_a.unwrap()).abs() <= 0.005 + 1e-9,
                "{unit}: current"
            );
            assert!(
                (t.voltage_v - r.voltage_v.unwrap()).abs() <= 0.125 + 1e-9,
                "{unit}: voltage"
            );
        }
        // A counter only shows drops between two received frames.
        let all: Vec<_> = s.transmitted.iter().filter(|t| t.unit == unit).collect();
        let first = all.iter().position(|t| !t.dropped).unwrap();
        let last = all.iter().rposition(|t| !t.dropped).unwrap();
        let dropped = all[first..=last].iter().filter(|t| t.dropped).count() as u64;
        assert_eq!(
            c.lost_frames_per_unit[unit], dropped,
            "{unit}: lost frames from the rolling counter"
        );
    }
    assert!(c.lost_frames > 0, "the truth drops 5 % of frames");
}

#[test]
fn without_perturbations_ingested_equals_simulated() {
    let fx = fixture();
    let s = short_run(&fx, &Truth::default(), 1);
    let tmp = tempfile::tempdir().unwrap();
    let (_, units) = ingest(&fx, &s, tmp.path());
    let t0 = s.sim.samples[0].t_s;
    let mut checked = 0;
    for (k, sample) in s.sim.samples.iter().enumerate() {
        for (u, unit) in fx.vehicle.units.iter().enumerate() {
            let row = units
                .iter()
                .find(|r| r.unit == unit.name && (r.t_s - (sample.t_s - t0)).abs() < 1e-6)
                .unwrap_or_else(|| panic!("{} at {}", unit.name, sample.t_s));
            assert!((row.gap_mm.unwrap() - sample.obs.sensor_gap_m[u] * 1e3).abs() <= 0.005 + 1e-9);
            assert!((row.current_a.unwrap() - sample.obs.current_a[u]).abs() <= 0.005 + 1e-9);
            checked += 1;
        }
        if k > 150 {
            break;
        }
    }
    assert!(checked > 3000);
}

#[test]
fn the_same_seed_gives_the_same_frames_and_another_seed_does_not() {
    let fx = fixture();
    let truth = Truth {
        update_interval_ms: Some([100.0, 200.0]),
        gap_noise_mm: Some(0.02),
        ..Truth::default()
    };
    let (a, b, c) = (
        short_run(&fx, &truth, 7),
        short_run(&fx, &truth, 7),
        short_run(&fx, &truth, 8),
    );
    assert!(a.frames == b.frames);
    assert!(a.frames != c.frames);
}

#[test]
fn a_reported_drift_moves_only_that_units_logged_gap_linearly() {
    let fx = fixture();
    let base = Truth {
        gap_noise_mm: Some(0.02),
        update_interval_ms: Some([100.0, 200.0]),
        ..Truth::default()
    };
    let mut drifting = base.clone();
    drifting.reported_gap_drift_mm.insert("t3-rb".into(), 0.5);
    let (a, b) = (short_run(&fx, &base, 7), short_run(&fx, &drifting, 7));
    assert_eq!(a.transmitted.len(), b.transmitted.len());
    let t_end = a.sim.samples.last().unwrap().t_s - a.sim.samples[0].t_s;
    for (x, y) in a.transmitted.iter().zip(&b.transmitted) {
        // Same seed, same noise: the difference is the drift alone, by hand 0.5 mm * t / T.
        let want = if x.unit == "t3-rb" {
            0.5 * x.t_s / t_end
        } else {
            0.0
        };
        assert!(
            (y.gap_mm - x.gap_mm - want).abs() < 1e-9,
            "{} at {}",
            x.unit,
            x.t_s
        );
        assert_eq!(x.current_a, y.current_a);
    }
    let mut bad = base.clone();
    bad.reported_gap_drift_mm.insert("t9-lf".into(), 0.5);
    let speed = profile(&samples_from_phases(&[Phase::Hold { duration_s: 1.0 }]).unwrap()).unwrap();
    let e = synthesize(
        &fx.vehicle,
        &fx.line,
        &speed,
        &bad,
        &fx.db,
        &fx.map,
        &sample_rate(),
        1,
        |_| {},
    )
    .err()
    .unwrap();
    assert!(e.to_string().contains("t9-lf"), "{e}");
}

/// The model run synth renders the sample from: the defaults at 100 Hz.
fn sample_rate() -> guidance_model::SimConfig {
    guidance_model::SimConfig {
        rate_hz: 100.0,
        ..guidance_model::SimConfig::default()
    }
}

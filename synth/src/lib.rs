//! Synthetic field runs with known truth (issue: until a line operator hands over real logs).
//!
//! The model, perturbed by a [`Truth`] (sensor offsets, load split, eddy-brake torque), is
//! sampled the way the paper's debug bus sends it (each unit on its own slow, jittered update
//! interval), perturbed again as a measurement (noise, spikes, lost frames) and encoded through
//! the DBC and unit map into exactly the frames a controller would send.

pub mod profile;
pub mod rng;
pub mod truth;

use guidance_ingest::dbc::Database;
use guidance_ingest::unit_map::{SignalRef, UnitMap};
use guidance_ingest::CanFrame;
use guidance_model::vehicle::sensor_offset_key;
use guidance_model::{simulate, Line, SimConfig, SimResult, SpeedProfile, Vehicle};
pub use truth::Truth;

#[derive(Debug, thiserror::Error)]
pub enum SynthError {
    #[error("truth: {0}")]
    Truth(String),
    #[error("unit {unit} is in the vehicle but not in the unit map")]
    UnmappedUnit { unit: String },
    #[error(transparent)]
    Sim(#[from] guidance_model::SimError),
}

/// One transmitted (or dropped) unit frame, in run-table units: the truth for round trips.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Transmitted {
    pub t_s: f64,
    pub unit: String,
    pub gap_mm: f64,
    pub current_a: f64,
    pub voltage_v: f64,
    pub counter: u64,
    pub dropped: bool,
    pub spike_mm: f64,
}

pub struct Synthesized {
    /// Frames in bus order, `t_ns` absolute.
    pub frames: Vec<CanFrame>,
    pub transmitted: Vec<Transmitted>,
    pub sim: SimResult,
    /// `truth.json`: every value used.
    pub truth_json: serde_json::Value,
}

/// Linear interpolation of a sampled quantity at `t` (samples at a fixed rate from `t0`).
fn interp(sim: &SimResult, t: f64, f: impl Fn(&guidance_model::simulate::Sample) -> f64) -> f64 {
    let s = &sim.samples;
    let (t0, dt) = (s[0].t_s, s[1].t_s - s[0].t_s);
    let x = ((t - t0) / dt).clamp(0.0, (s.len() - 1) as f64);
    let k = (x.floor() as usize).min(s.len() - 2);
    let w = x - k as f64;
    f(&s[k]) * (1.0 - w) + f(&s[k + 1]) * w
}

fn encode(db: &Database, message: u16, values: &[(SignalRef, f64)], t_ns: i64) -> CanFrame {
    let m = &db.messages[message as usize];
    let mut f = CanFrame::new(t_ns, 0);
    f.id = m.id;
    f.extended = m.extended;
    f.len = m.size as u8;
    f.fd = m.size > 8;
    f.dlc = guidance_ingest::frame::dlc_for_len(m.size).unwrap_or(8);
    for (r, v) in values {
        let s = &m.signals[r.signal as usize];
        s.write_bits(&mut f.data, s.raw_for(r.invert(*v)));
    }
    f
}

/// The field log `truth` makes of the model run `config` asks for (its rate is what the bus
/// frames are rendered from; 100 Hz renders the sample).
#[allow(clippy::too_many_arguments)]
pub fn synthesize(
    vehicle: &Vehicle,
    line: &Line,
    speed: &SpeedProfile,
    truth: &Truth,
    db: &Database,
    map: &UnitMap,
    config: &SimConfig,
    seed: u64,
    progress: impl FnMut(f64),
) -> Result<Synthesized, SynthError> {
    truth.check().map_err(SynthError::Truth)?;
    let mut v = vehicle.clone();
    if let Some(x) = truth.load_split {
        v.set("load_split", x)
            .map_err(|e| SynthError::Truth(e.to_string()))?;
    }
    if let Some(x) = truth.eddy_brake_yaw_nm_m {
        v.set("eddy_brake_yaw_nm_m", x)
            .map_err(|e| SynthError::Truth(e.to_string()))?;
    }
    for (k, x) in &truth.parameters {
        v.set(k, *x).map_err(|e| SynthError::Truth(e.to_string()))?;
    }
    for (unit, mm) in &truth.sensor_offset_mm {
        v.set(&sensor_offset_key(unit), *mm)
            .map_err(|e| SynthError::Truth(e.to_string()))?;
    }
    for (unit, mm) in &truth.reported_gap_drift_mm {
        if v.unit_index(unit).is_none() || !mm.is_finite() {
            return Err(SynthError::Truth(format!(
                "reported_gap_drift_mm.{unit} = {mm}: need a control unit of the vehicle and a finite drift"
            )));
        }
    }
    let rate_hz = config.rate_hz;
    let sim = simulate(&v, line, speed, config, progress)?;
    let (t_first, t_last) = (sim.samples[0].t_s, sim.samples.last().unwrap().t_s);
    let start_ns = (truth.bus_start_unix_s.unwrap_or(1_700_000_000.0) * 1e9).round() as i64;
    let to_ns = |t: f64| start_ns + ((t - t_first) * 1e9).round() as i64;
    let root = rng::Rng::new(seed);
    let mut frames = Vec::new();
    let mut transmitted = Vec::new();

    for (u, unit) in v.units.iter().enumerate() {
        let ch = map
            .unit(&unit.name)
            .ok_or_else(|| SynthError::UnmappedUnit {
                unit: unit.name.clone(),
            })?;
        let mut r = root.fork(1 + u as u64);
        let step = |r: &mut rng::Rng| match truth.update_interval_ms {
            Some([a, b]) => r.range(a, b) * 1e-3,
            None => 1.0 / rate_hz,
        };
        let mut t = t_first
            + if truth.update_interval_ms.is_some() {
                step(&mut r) * r.uniform()
            } else {
                0.0
            };
        let mut counter = 0u64;
        let modulus = ch.counter_modulus.max(1);
        let drift_mm = truth
            .reported_gap_drift_mm
            .get(&unit.name)
            .copied()
            .unwrap_or(0.0);
        let run_s = (t_last - t_first).max(f64::MIN_POSITIVE);
        while t <= t_last + 1e-9 {
            let gap = interp(&sim, t, |s| s.obs.sensor_gap_m[u]) * 1e3
                + truth.gap_noise_mm.unwrap_or(0.0) * r.normal()
                + drift_mm * (t - t_first) / run_s;
            let current = interp(&sim, t, |s| s.obs.current_a[u])
                + truth.current_noise_a.unwrap_or(0.0) * r.normal();
            let voltage = interp(&sim, t, |s| s.obs.voltage_v[u]);
            let dropped = r.uniform() < truth.dropped_fraction.unwrap_or(0.0);
            transmitted.push(Transmitted {
                t_s: t - t_first,
                unit: unit.name.clone(),
                gap_mm: gap,
                current_a: current,
                voltage_v: voltage,
                counter: counter % modulus,
                dropped,
                spike_mm: 0.0,
            });
            counter += 1;
            t += step(&mut r);
        }
    }
    // Spikes: single frames with a gap jump, placed by the seed.
    let mut rs = root.fork(0x5A1CE);
    let n_spikes = truth.spikes.unwrap_or(0) as usize;
    let mut spikes = Vec::new();
    if !transmitted.is_empty() {
        for _ in 0..n_spikes {
            let k = (rs.uniform() * transmitted.len() as f64) as usize % transmitted.len();
            let size = truth.spike_mm.unwrap_or(2.0) * if rs.uniform() < 0.5 { -1.0 } else { 1.0 };
            transmitted[k].spike_mm += size;
            transmitted[k].gap_mm += size;
            spikes.push(serde_json::json!({"unit": transmitted[k].unit, "t_s": transmitted[k].t_s, "mm": size}));
        }
    }
    let mut dropped_per_unit = std::collections::BTreeMap::new();
    for tx in &transmitted {
        let ch = map.unit(&tx.unit).expect("checked above");
        if tx.dropped {
            *dropped_per_unit.entry(tx.unit.clone()).or_insert(0u64) += 1;
            continue;
        }
        dropped_per_unit.entry(tx.unit.clone()).or_insert(0u64);
        let u = v.unit_index(&tx.unit).expect("vehicle unit");
        let mb = v.magnets[v.units[u].magnet].body;
        let t = tx.t_s + t_first;
        let h = 1.0 / rate_hz;
        let accel = (interp(&sim, t + h / 2.0, |s| s.vy_mps[mb])
            - interp(&sim, t - h / 2.0, |s| s.vy_mps[mb]))
            / h;
        let mut vals = vec![(ch.gap_mm, tx.gap_mm), (ch.current_a, tx.current_a)];
        vals.extend(ch.voltage_v.map(|r| (r, tx.voltage_v)));
        vals.extend(ch.accel_mps2.map(|r| (r, accel)));
        vals.extend(ch.status.map(|r| (r, 2.0)));
        vals.extend(ch.counter.map(|r| (r, tx.counter as f64)));
        frames.push(encode(
            db,
            ch.message,
            &vals,
            to_ns(t + truth.unit_delay_s.unwrap_or(0.0)),
        ));
    }
    // Train speed and odometer.
    let speed_dt = truth
        .speed_interval_ms
        .map_or(1.0 / rate_hz, |ms| ms * 1e-3);
    let d0 = sim.samples[0].obs.s_front_m;
    let mut t = t_first;
    let mut k = 0u64;
    while t <= t_last + 1e-9 {
        let sp = interp(&sim, t, |s| s.obs.speed_mps);
        let dist = interp(&sim, t, |s| s.obs.s_front_m) - d0;
        let mut vals = vec![(map.speed.speed_mps, sp)];
        vals.extend(map.speed.distance_m.map(|r| (r, dist)));
        frames.push(encode(db, map.speed.message, &vals, to_ns(t)));
        k += 1;
        t = t_first + k as f64 * speed_dt;
    }
    frames.sort_by_key(|f| (f.t_ns, f.id));
    let truth_json = serde_json::json!({
        // So a later `synth --out` knows it may replace this file and the log beside it.
        "tool": "guidance",
        "seed": seed,
        "truth": truth,
        "bus_start_unix_ns": start_ns,
        "model_rate_hz": rate_hz,
        "model_start_s_m": sim.start_s_m,
        "model_solver": config.method.name(),
        "model_rtol": config.rtol,
        "vehicle": v.name,
        "parameters": v.table,
        "sensor_offset_mm": v.units.iter().map(|u| (u.name.clone(), v.sensor_offset_m[v.unit_index(&u.name).unwrap()] * 1e3)).collect::<std::collections::BTreeMap<_, _>>(),
        "line": line.name,
        "duration_s": t_last - t_first,
        "distance_m": speed.distance_total(),
        "frames": frames.len(),
        "unit_frames_dropped": dropped_per_unit,
        "spikes": spikes,
    });
    Ok(Synthesized {
        frames,
        transmitted,
        sim,
        truth_json,
    })
}

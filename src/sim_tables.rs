//! A simulation's samples as the run tables every stage reads (the model does not know the run
//! directory; this is the wiring between them).

use guidance_model::{SimResult, Vehicle};
use guidance_run::polars::prelude::*;
use guidance_run::{
    dict_column, files, RunDirError, RunDirWriter, SpeedSample, UnitColumns, UnitValues,
};

fn pe(e: PolarsError) -> RunDirError {
    RunDirError::Parquet {
        path: "simulated run".into(),
        message: e.to_string(),
    }
}

pub fn write_tables(
    dir: &RunDirWriter,
    vehicle: &Vehicle,
    r: &SimResult,
) -> Result<(), RunDirError> {
    let names: Vec<String> = vehicle.units.iter().map(|u| u.name.clone()).collect();
    let mut units = UnitColumns::new(names);
    for s in &r.samples {
        for u in 0..vehicle.units.len() {
            units.push(
                u as u32,
                s.t_s,
                &UnitValues {
                    gap_mm: Some(s.obs.sensor_gap_m[u] * 1e3),
                    current_a: Some(s.obs.current_a[u]),
                    voltage_v: Some(s.obs.voltage_v[u]),
                    accel_mps2: None,
                    status: None,
                    force_n: Some(s.obs.force_n[u]),
                },
            );
        }
    }
    guidance_run::write_table(
        &dir.path(files::UNITS),
        &mut units.take_frame().map_err(pe)?,
    )?;

    let d0 = r.samples.first().map_or(0.0, |s| s.obs.s_front_m);
    let speed: Vec<SpeedSample> = r
        .samples
        .iter()
        .map(|s| SpeedSample {
            t_s: s.t_s,
            speed_mps: s.obs.speed_mps,
            distance_m: Some(s.obs.s_front_m - d0),
        })
        .collect();
    guidance_run::write_table(
        &dir.path(files::SPEED),
        &mut guidance_run::speed_frame(&speed).map_err(pe)?,
    )?;

    let nb = vehicle.bodies.len();
    let body_names: Vec<&str> = vehicle.bodies.iter().map(|b| b.name.as_str()).collect();
    let n = r.samples.len() * nb;
    let (mut t, mut body, mut y, mut yaw, mut vy, mut vyaw) = (
        Vec::with_capacity(n),
        Vec::with_capacity(n),
        Vec::with_capacity(n),
        Vec::with_capacity(n),
        Vec::with_capacity(n),
        Vec::with_capacity(n),
    );
    for s in &r.samples {
        for b in 0..nb {
            t.push(s.t_s);
            body.push(b as u32);
            y.push(s.y_m[b]);
            yaw.push(s.yaw_rad[b]);
            vy.push(s.vy_mps[b]);
            vyaw.push(s.yaw_rate_radps[b]);
        }
    }
    let mut bodies = DataFrame::new(
        n,
        vec![
            Column::new("t_s".into(), t),
            dict_column("body", &body_names, body).map_err(pe)?,
            Column::new("y_m".into(), y),
            Column::new("yaw_rad".into(), yaw),
            Column::new("vy_mps".into(), vy),
            Column::new("yaw_rate_radps".into(), vyaw),
        ],
    )
    .map_err(pe)?;
    guidance_run::write_table(&dir.path(files::BODIES), &mut bodies)?;

    let magnet_names: Vec<&str> = vehicle.magnets.iter().map(|m| m.name.as_str()).collect();
    let nm = magnet_names.len();
    let n = r.samples.len() * nm * 2;
    let (mut t, mut magnet, mut end, mut gap) = (
        Vec::with_capacity(n),
        Vec::with_capacity(n),
        Vec::with_capacity(n),
        Vec::with_capacity(n),
    );
    for s in &r.samples {
        for m in 0..nm {
            for k in 0..2 {
                t.push(s.t_s);
                magnet.push(m as u32);
                end.push(k as u32);
                gap.push(s.obs.edge_gap_m[m][k] * 1e3);
            }
        }
    }
    let mut edges = DataFrame::new(
        n,
        vec![
            Column::new("t_s".into(), t),
            dict_column("magnet", &magnet_names, magnet).map_err(pe)?,
            dict_column("end", &["front", "back"], end).map_err(pe)?,
            Column::new("gap_mm".into(), gap),
        ],
    )
    .map_err(pe)?;
    guidance_run::write_table(&dir.path(files::EDGES), &mut edges)
}

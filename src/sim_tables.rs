//! A simulation's samples as the run tables every stage reads (the model does not know the run
//! directory; this is the wiring between them).
//!
//! [`SimTables`] takes samples as the solver makes them and hands a row group to each table's
//! writer thread every [`ROW_GROUP_SAMPLES`] samples, so Parquet encoding overlaps the solver.

use guidance_model::{Sample, Vehicle};
use guidance_run::polars::prelude::*;
use guidance_run::{
    dict_column, files, take_reserved, vec_column, RunDirError, RunDirWriter, SpeedSample,
    TableWriter, UnitColumns, UnitValues,
};

/// Samples per row group: 20 s at the default 50 Hz, 24,576 unit rows.
const ROW_GROUP_SAMPLES: usize = 1024;

fn pe(e: PolarsError) -> RunDirError {
    RunDirError::Parquet {
        path: "simulated run".into(),
        message: e.to_string(),
    }
}

/// Column buffers of `bodies.parquet`.
#[derive(Default)]
struct BodyColumns {
    t: Vec<f64>,
    body: Vec<u32>,
    y: Vec<f64>,
    yaw: Vec<f64>,
    vy: Vec<f64>,
    vyaw: Vec<f64>,
}

impl BodyColumns {
    fn push(&mut self, s: &Sample) {
        for b in 0..s.y_m.len() {
            self.t.push(s.t_s);
            self.body.push(b as u32);
            self.y.push(s.y_m[b]);
            self.yaw.push(s.yaw_rad[b]);
            self.vy.push(s.vy_mps[b]);
            self.vyaw.push(s.yaw_rate_radps[b]);
        }
    }

    fn take_frame(&mut self, names: &[&str]) -> PolarsResult<DataFrame> {
        let n = self.t.len();
        DataFrame::new(
            n,
            vec![
                vec_column::<Float64Type>("t_s", take_reserved(&mut self.t)),
                dict_column("body", names, take_reserved(&mut self.body))?,
                vec_column::<Float64Type>("y_m", take_reserved(&mut self.y)),
                vec_column::<Float64Type>("yaw_rad", take_reserved(&mut self.yaw)),
                vec_column::<Float64Type>("vy_mps", take_reserved(&mut self.vy)),
                vec_column::<Float64Type>("yaw_rate_radps", take_reserved(&mut self.vyaw)),
            ],
        )
    }
}

/// Column buffers of `edges.parquet`: both ends of every magnet.
#[derive(Default)]
struct EdgeColumns {
    t: Vec<f64>,
    magnet: Vec<u32>,
    end: Vec<u32>,
    gap_mm: Vec<f64>,
    contact_n: Vec<f64>,
}

impl EdgeColumns {
    fn push(&mut self, s: &Sample) {
        for (m, ends) in s.obs.edge_gap_m.iter().enumerate() {
            for (k, gap_m) in ends.iter().enumerate() {
                self.t.push(s.t_s);
                self.magnet.push(m as u32);
                self.end.push(k as u32);
                self.gap_mm.push(gap_m * 1e3);
                self.contact_n.push(s.obs.contact_n[m][k]);
            }
        }
    }

    fn take_frame(&mut self, names: &[&str]) -> PolarsResult<DataFrame> {
        let n = self.t.len();
        DataFrame::new(
            n,
            vec![
                vec_column::<Float64Type>("t_s", take_reserved(&mut self.t)),
                dict_column("magnet", names, take_reserved(&mut self.magnet))?,
                dict_column("end", &["front", "back"], take_reserved(&mut self.end))?,
                vec_column::<Float64Type>("gap_mm", take_reserved(&mut self.gap_mm)),
                vec_column::<Float64Type>("contact_n", take_reserved(&mut self.contact_n)),
            ],
        )
    }
}

/// The four tables of a simulated run, filled sample by sample.
pub struct SimTables<'v> {
    units_w: TableWriter,
    bodies_w: TableWriter,
    edges_w: TableWriter,
    body_names: Vec<&'v str>,
    magnet_names: Vec<&'v str>,
    units: UnitColumns,
    bodies: BodyColumns,
    edges: EdgeColumns,
    speed: Vec<SpeedSample>,
    pending: usize,
    s_front0_m: Option<f64>,
    /// The first write error; later samples are dropped and it is returned by `finish`.
    failed: Option<RunDirError>,
}

impl<'v> SimTables<'v> {
    pub fn create(dir: &RunDirWriter, vehicle: &'v Vehicle) -> Result<Self, RunDirError> {
        let unit_names: Vec<String> = vehicle.units.iter().map(|u| u.name.clone()).collect();
        let body_names: Vec<&str> = vehicle.bodies.iter().map(|b| b.name.as_str()).collect();
        let magnet_names: Vec<&str> = vehicle.magnets.iter().map(|m| m.name.as_str()).collect();
        let schema = |df: PolarsResult<DataFrame>| -> Result<Schema, RunDirError> {
            Ok(df.map_err(pe)?.schema().as_ref().clone())
        };
        let mut units = UnitColumns::new(unit_names);
        let (mut bodies, mut edges) = (BodyColumns::default(), EdgeColumns::default());
        Ok(SimTables {
            units_w: TableWriter::create(&dir.path(files::UNITS), &schema(units.take_frame())?)?,
            bodies_w: TableWriter::create(
                &dir.path(files::BODIES),
                &schema(bodies.take_frame(&body_names))?,
            )?,
            edges_w: TableWriter::create(
                &dir.path(files::EDGES),
                &schema(edges.take_frame(&magnet_names))?,
            )?,
            body_names,
            magnet_names,
            units,
            bodies,
            edges,
            speed: Vec::new(),
            pending: 0,
            s_front0_m: None,
            failed: None,
        })
    }

    pub fn push(&mut self, s: &Sample) {
        if self.failed.is_some() {
            return;
        }
        for u in 0..s.obs.sensor_gap_m.len() {
            self.units.push(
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
        self.bodies.push(s);
        self.edges.push(s);
        let d0 = *self.s_front0_m.get_or_insert(s.obs.s_front_m);
        self.speed.push(SpeedSample {
            t_s: s.t_s,
            speed_mps: s.obs.speed_mps,
            distance_m: Some(s.obs.s_front_m - d0),
        });
        self.pending += 1;
        if self.pending >= ROW_GROUP_SAMPLES {
            if let Err(e) = self.flush() {
                self.failed = Some(e);
            }
        }
    }

    fn flush(&mut self) -> Result<(), RunDirError> {
        self.pending = 0;
        self.units_w.write(&self.units.take_frame().map_err(pe)?)?;
        self.bodies_w
            .write(&self.bodies.take_frame(&self.body_names).map_err(pe)?)?;
        self.edges_w
            .write(&self.edges.take_frame(&self.magnet_names).map_err(pe)?)
    }

    /// Writes what is left and closes every table.
    pub fn finish(mut self, dir: &RunDirWriter) -> Result<(), RunDirError> {
        if let Some(e) = self.failed.take() {
            return Err(e);
        }
        self.flush()?;
        let mut speed = guidance_run::speed_frame(&self.speed).map_err(pe)?;
        guidance_run::write_table(&dir.path(files::SPEED), &mut speed)?;
        self.units_w.finish()?;
        self.bodies_w.finish()?;
        self.edges_w.finish()?;
        Ok(())
    }
}

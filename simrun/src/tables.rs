//! A simulation's samples as the run tables every stage reads (the model does not know the run
//! directory; this is the wiring between them).
//!
//! [`SimTables`] takes samples as the solver makes them and hands a row group to each table's
//! writer thread every [`ROW_GROUP_SAMPLES`] samples, so Parquet encoding overlaps the solver.

use guidance_model::{Sample, Vehicle};
use guidance_run::{
    files, BodyColumns, BodyRow, EdgeColumns, EdgeRow, MagnetEnd, RunDirError, RunDirWriter,
    SpeedSample, Table, UnitColumns, UnitValues,
};

/// Samples per row group: 20 s at the default 50 Hz, 24,576 unit rows.
const ROW_GROUP_SAMPLES: usize = 1024;

/// The four tables of a simulated run, filled sample by sample.
pub struct SimTables {
    units: Table<UnitColumns>,
    bodies: Table<BodyColumns>,
    edges: Table<EdgeColumns>,
    speed: Vec<SpeedSample>,
    pending: usize,
    s_front0_m: Option<f64>,
    /// The first write error; later samples are dropped and it is returned by `finish`.
    failed: Option<RunDirError>,
}

impl SimTables {
    pub fn create(dir: &RunDirWriter, vehicle: &Vehicle) -> Result<Self, RunDirError> {
        let unit_names = vehicle.units.iter().map(|u| u.name.clone()).collect();
        let body_names = vehicle.bodies.iter().map(|b| b.name.clone()).collect();
        let magnet_names = vehicle.magnets.iter().map(|m| m.name.clone()).collect();
        Ok(SimTables {
            units: Table::create(&dir.path(files::UNITS), UnitColumns::new(unit_names))?,
            bodies: Table::create(&dir.path(files::BODIES), BodyColumns::new(body_names))?,
            edges: Table::create(&dir.path(files::EDGES), EdgeColumns::new(magnet_names))?,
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
            self.units.columns().push(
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
        for b in 0..s.y_m.len() {
            self.bodies.columns().push(&BodyRow {
                t_s: s.t_s,
                body: b as u32,
                y_m: s.y_m[b],
                yaw_rad: s.yaw_rad[b],
                vy_mps: s.vy_mps[b],
                yaw_rate_radps: s.yaw_rate_radps[b],
            });
        }
        for (m, ends) in s.obs.edge_gap_m.iter().enumerate() {
            for (k, gap_m) in ends.iter().enumerate() {
                self.edges.columns().push(&EdgeRow {
                    t_s: s.t_s,
                    magnet: m as u32,
                    end: MagnetEnd::of_index(k),
                    gap_mm: gap_m * 1e3,
                    contact_n: s.obs.contact_n[m][k],
                });
            }
        }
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
        self.units.flush()?;
        self.bodies.flush()?;
        self.edges.flush()
    }

    /// Writes what is left and closes every table.
    pub fn finish(mut self, dir: &RunDirWriter) -> Result<(), RunDirError> {
        if let Some(e) = self.failed.take() {
            return Err(e);
        }
        guidance_run::write_speed(&dir.path(files::SPEED), &self.speed)?;
        self.units.finish()?;
        self.bodies.finish()?;
        self.edges.finish()?;
        Ok(())
    }
}

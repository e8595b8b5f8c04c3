//! `alerts.parquet`: what `guidance watch` raised while it followed a run, one row an alert.

use crate::dir::RunDirError;
use crate::row_group::RowGroup;
use crate::table::{f64_col, read_table, str_values, take_reserved, NullableColumn};
use polars::prelude::*;
use std::path::Path;

/// One alert as the table stores it (and `watch --json` prints it).
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct AlertRow {
    /// `watch`, `clearance`, `worse_than_predicted`, `silent`, `file_replaced`.
    pub kind: String,
    /// The log's own clock (s; since the Unix epoch where the log's times are absolute).
    pub t_log_s: f64,
    /// Run time: seconds since the run's first frame (the run tables' `t_s`).
    pub t_s: f64,
    /// The magnet end (`t1-l front`), for the gap alerts.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub end: Option<String>,
    /// The control unit, for `silent`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub unit: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gap_mm: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub clearance_mm: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub speed_kmh: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub distance_m: Option<f64>,
    /// What a person reads.
    pub message: String,
}

#[derive(Default)]
pub struct AlertColumns {
    kind: Vec<String>,
    t_log_s: Vec<f64>,
    t_s: Vec<f64>,
    end: Vec<Option<String>>,
    unit: Vec<Option<String>>,
    gap_mm: NullableColumn<f64>,
    clearance_mm: NullableColumn<f64>,
    speed_kmh: NullableColumn<f64>,
    distance_m: NullableColumn<f64>,
    message: Vec<String>,
}

impl AlertColumns {
    pub fn push(&mut self, a: &AlertRow) {
        self.kind.push(a.kind.clone());
        self.t_log_s.push(a.t_log_s);
        self.t_s.push(a.t_s);
        self.end.push(a.end.clone());
        self.unit.push(a.unit.clone());
        self.gap_mm.push(a.gap_mm);
        self.clearance_mm.push(a.clearance_mm);
        self.speed_kmh.push(a.speed_kmh);
        self.distance_m.push(a.distance_m);
        self.message.push(a.message.clone());
    }
}

impl RowGroup for AlertColumns {
    fn rows(&self) -> usize {
        self.kind.len()
    }

    fn take_frame(&mut self) -> PolarsResult<DataFrame> {
        let n = self.kind.len();
        DataFrame::new(
            n,
            vec![
                Column::new("kind".into(), take_reserved(&mut self.kind)),
                Column::new("t_log_s".into(), take_reserved(&mut self.t_log_s)),
                Column::new("t_s".into(), take_reserved(&mut self.t_s)),
                Column::new("end".into(), take_reserved(&mut self.end)),
                Column::new("unit".into(), take_reserved(&mut self.unit)),
                self.gap_mm.take::<Float64Type>("gap_mm"),
                self.clearance_mm.take::<Float64Type>("clearance_mm"),
                self.speed_kmh.take::<Float64Type>("speed_kmh"),
                self.distance_m.take::<Float64Type>("distance_m"),
                Column::new("message".into(), take_reserved(&mut self.message)),
            ],
        )
    }
}

pub fn read_alerts(path: &Path) -> Result<Vec<AlertRow>, RunDirError> {
    let df = read_table(path)?;
    let read = || -> PolarsResult<Vec<AlertRow>> {
        let kind = str_values(&df, "kind")?;
        let t_log = f64_col(&df, "t_log_s")?;
        let t = f64_col(&df, "t_s")?;
        let end = str_values(&df, "end")?;
        let unit = str_values(&df, "unit")?;
        let gap = f64_col(&df, "gap_mm")?;
        let clearance = f64_col(&df, "clearance_mm")?;
        let speed = f64_col(&df, "speed_kmh")?;
        let distance = f64_col(&df, "distance_m")?;
        let message = str_values(&df, "message")?;
        Ok((0..df.height())
            .map(|i| AlertRow {
                kind: kind[i].clone().unwrap_or_default(),
                t_log_s: t_log[i].unwrap_or(f64::NAN),
                t_s: t[i].unwrap_or(f64::NAN),
                end: end[i].clone(),
                unit: unit[i].clone(),
                gap_mm: gap[i],
                clearance_mm: clearance[i],
                speed_kmh: speed[i],
                distance_m: distance[i],
                message: message[i].clone().unwrap_or_default(),
            })
            .collect())
    };
    read().map_err(|e| crate::table::schema_err(path, e))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::row_group::Table;

    #[test]
    fn alerts_round_trip_with_their_missing_fields() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("alerts.parquet");
        let rows = vec![
            AlertRow {
                kind: "clearance".into(),
                t_log_s: 1765000030.25,
                t_s: 30.25,
                end: Some("t1-l front".into()),
                gap_mm: Some(2.95),
                clearance_mm: Some(3.0),
                speed_kmh: Some(74.9),
                distance_m: Some(310.5),
                message: "t1-l front within the clearance".into(),
                ..Default::default()
            },
            AlertRow {
                kind: "silent".into(),
                t_log_s: 40.0,
                t_s: 40.0,
                unit: Some("t2-rb".into()),
                message: "t2-rb silent".into(),
                ..Default::default()
            },
        ];
        let mut t = Table::create_live(&p, AlertColumns::default()).unwrap();
        assert!(read_alerts(&p).unwrap().is_empty());
        t.columns().push(&rows[0]);
        t.flush().unwrap();
        assert_eq!(read_alerts(&p).unwrap(), rows[..1]);
        t.columns().push(&rows[1]);
        t.finish().unwrap();
        assert_eq!(read_alerts(&p).unwrap(), rows);
    }
}

//! The tables only a simulated run has: `bodies.parquet` (every rigid body's lateral motion)
//! and `edges.parquet` (both ends of every magnet: gap and contact force).

use crate::row_group::RowGroup;
use crate::table::{dict_column, take_reserved, vec_column};
use polars::prelude::*;

/// One body at one instant.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct BodyRow {
    pub t_s: f64,
    /// Index into the body names the columns were made with.
    pub body: u32,
    pub y_m: f64,
    pub yaw_rad: f64,
    pub vy_mps: f64,
    pub yaw_rate_radps: f64,
}

/// Column buffers of `bodies.parquet`.
pub struct BodyColumns {
    names: Vec<String>,
    t_s: Vec<f64>,
    body: Vec<u32>,
    y_m: Vec<f64>,
    yaw_rad: Vec<f64>,
    vy_mps: Vec<f64>,
    yaw_rate_radps: Vec<f64>,
}

impl BodyColumns {
    pub fn new(names: Vec<String>) -> Self {
        BodyColumns {
            names,
            t_s: Vec::new(),
            body: Vec::new(),
            y_m: Vec::new(),
            yaw_rad: Vec::new(),
            vy_mps: Vec::new(),
            yaw_rate_radps: Vec::new(),
        }
    }

    pub fn push(&mut self, r: &BodyRow) {
        self.t_s.push(r.t_s);
        self.body.push(r.body);
        self.y_m.push(r.y_m);
        self.yaw_rad.push(r.yaw_rad);
        self.vy_mps.push(r.vy_mps);
        self.yaw_rate_radps.push(r.yaw_rate_radps);
    }
}

impl RowGroup for BodyColumns {
    fn rows(&self) -> usize {
        self.t_s.len()
    }

    fn take_frame(&mut self) -> PolarsResult<DataFrame> {
        let names: Vec<&str> = self.names.iter().map(String::as_str).collect();
        DataFrame::new(
            self.t_s.len(),
            vec![
                vec_column::<Float64Type>("t_s", take_reserved(&mut self.t_s)),
                dict_column("body", &names, take_reserved(&mut self.body))?,
                vec_column::<Float64Type>("y_m", take_reserved(&mut self.y_m)),
                vec_column::<Float64Type>("yaw_rad", take_reserved(&mut self.yaw_rad)),
                vec_column::<Float64Type>("vy_mps", take_reserved(&mut self.vy_mps)),
                vec_column::<Float64Type>(
                    "yaw_rate_radps",
                    take_reserved(&mut self.yaw_rate_radps),
                ),
            ],
        )
    }
}

/// Which end of a magnet, in the direction of travel.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum MagnetEnd {
    #[default]
    Front,
    Back,
}

impl MagnetEnd {
    pub const NAMES: [&'static str; 2] = ["front", "back"];

    /// Front is end 0 of the model's `[front, back]` pairs.
    pub fn of_index(k: usize) -> Self {
        if k == 0 {
            MagnetEnd::Front
        } else {
            MagnetEnd::Back
        }
    }
}

/// One magnet end at one instant.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct EdgeRow {
    pub t_s: f64,
    /// Index into the magnet names the columns were made with.
    pub magnet: u32,
    pub end: MagnetEnd,
    pub gap_mm: f64,
    pub contact_n: f64,
}

/// Column buffers of `edges.parquet`.
pub struct EdgeColumns {
    names: Vec<String>,
    t_s: Vec<f64>,
    magnet: Vec<u32>,
    end: Vec<u32>,
    gap_mm: Vec<f64>,
    contact_n: Vec<f64>,
}

impl EdgeColumns {
    pub fn new(magnet_names: Vec<String>) -> Self {
        EdgeColumns {
            names: magnet_names,
            t_s: Vec::new(),
            magnet: Vec::new(),
            end: Vec::new(),
            gap_mm: Vec::new(),
            contact_n: Vec::new(),
        }
    }

    pub fn push(&mut self, r: &EdgeRow) {
        self.t_s.push(r.t_s);
        self.magnet.push(r.magnet);
        self.end.push(r.end as u32);
        self.gap_mm.push(r.gap_mm);
        self.contact_n.push(r.contact_n);
    }
}

impl RowGroup for EdgeColumns {
    fn rows(&self) -> usize {
        self.t_s.len()
    }

    fn take_frame(&mut self) -> PolarsResult<DataFrame> {
        let names: Vec<&str> = self.names.iter().map(String::as_str).collect();
        DataFrame::new(
            self.t_s.len(),
            vec![
                vec_column::<Float64Type>("t_s", take_reserved(&mut self.t_s)),
                dict_column("magnet", &names, take_reserved(&mut self.magnet))?,
                dict_column("end", &MagnetEnd::NAMES, take_reserved(&mut self.end))?,
                vec_column::<Float64Type>("gap_mm", take_reserved(&mut self.gap_mm)),
                vec_column::<Float64Type>("contact_n", take_reserved(&mut self.contact_n)),
            ],
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::row_group::Table;
    use crate::table::{read_table, str_values};

    #[test]
    fn edges_store_magnet_and_end_names() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("edges.parquet");
        let mut t =
            Table::create(&p, EdgeColumns::new(vec!["t1-lf".into(), "t1-rf".into()])).unwrap();
        t.columns().push(&EdgeRow {
            t_s: 0.5,
            magnet: 1,
            end: MagnetEnd::Back,
            gap_mm: 9.5,
            contact_n: 0.0,
        });
        t.columns().push(&EdgeRow {
            t_s: 0.5,
            magnet: 0,
            end: MagnetEnd::of_index(0),
            gap_mm: 10.0,
            contact_n: 12.0,
        });
        t.finish().unwrap();
        let df = read_table(&p).unwrap();
        let magnet = str_values(&df, "magnet").unwrap();
        let end = str_values(&df, "end").unwrap();
        assert_eq!(
            magnet,
            [Some("t1-rf".to_string()), Some("t1-lf".to_string())]
        );
        assert_eq!(end, [Some("back".to_string()), Some("front".to_string())]);
    }

    #[test]
    fn a_body_code_outside_the_names_is_an_error() {
        let mut c = BodyColumns::new(vec!["carriage".into()]);
        c.push(&BodyRow {
            body: 1,
            ..Default::default()
        });
        assert!(c.take_frame().is_err());
    }
}

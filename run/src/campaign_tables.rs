//! The tables of a campaign (`DIR/campaign/`): one row per run (`runs.parquet`), per run and
//! unit (`offsets.parquet`) and per run, unit and signal (`fit.parquet`). Small tables, built
//! whole; like every table, only this crate names their columns.

use crate::row_group::{RowGroup, Table};
use crate::RunDirError;
use polars::prelude::*;
use std::path::Path;

/// File names inside a campaign's `campaign/` folder.
pub mod campaign_files {
    pub const RUNS: &str = "runs.parquet";
    pub const OFFSETS: &str = "offsets.parquet";
    pub const FIT: &str = "fit.parquet";
}

/// One validated run of a campaign.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct CampaignRunRow {
    pub run: String,
    /// The log's absolute start (`t_s = 0`), ns since the Unix epoch.
    pub start_unix_ns: Option<i64>,
    pub duration_s: f64,
    pub distance_m: f64,
    pub top_speed_mps: f64,
    /// `pass` or `fail`.
    pub verdict: String,
    pub units_failed: u32,
    pub load_split: Option<f64>,
    pub load_split_sigma: Option<f64>,
    pub lag_s: f64,
    pub lag_sigma_s: Option<f64>,
    pub vehicle_sha256: Option<String>,
    pub line_sha256: Option<String>,
}

/// One unit's sensor offset in one run.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct CampaignOffsetRow {
    pub run: String,
    pub unit: String,
    pub offset_mm: f64,
    pub sigma_mm: f64,
    pub separated: bool,
    pub pair_common_mm: Option<f64>,
    pub pair_common_sigma_mm: Option<f64>,
}

/// One unit's signal in one run: misfit over the noise and the ISO 18571 rating (whole run).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct CampaignFitRow {
    pub run: String,
    pub unit: String,
    pub signal: String,
    pub misfit_over_noise: Option<f64>,
    pub iso_rating: Option<f64>,
}

#[derive(Default)]
pub struct CampaignRunColumns(Vec<CampaignRunRow>);
#[derive(Default)]
pub struct CampaignOffsetColumns(Vec<CampaignOffsetRow>);
#[derive(Default)]
pub struct CampaignFitColumns(Vec<CampaignFitRow>);

fn strs<R>(rows: &[R], f: impl Fn(&R) -> &str) -> Vec<&str> {
    rows.iter().map(f).collect()
}

impl RowGroup for CampaignRunColumns {
    fn rows(&self) -> usize {
        self.0.len()
    }
    fn take_frame(&mut self) -> PolarsResult<DataFrame> {
        let r = std::mem::take(&mut self.0);
        DataFrame::new(
            r.len(),
            vec![
                Column::new("run".into(), strs(&r, |x| &x.run)),
                Column::new(
                    "start_unix_ns".into(),
                    r.iter().map(|x| x.start_unix_ns).collect::<Vec<_>>(),
                ),
                Column::new(
                    "duration_s".into(),
                    r.iter().map(|x| x.duration_s).collect::<Vec<_>>(),
                ),
                Column::new(
                    "distance_m".into(),
                    r.iter().map(|x| x.distance_m).collect::<Vec<_>>(),
                ),
                Column::new(
                    "top_speed_mps".into(),
                    r.iter().map(|x| x.top_speed_mps).collect::<Vec<_>>(),
                ),
                Column::new("verdict".into(), strs(&r, |x| &x.verdict)),
                Column::new(
                    "units_failed".into(),
                    r.iter().map(|x| x.units_failed).collect::<Vec<_>>(),
                ),
                Column::new(
                    "load_split".into(),
                    r.iter().map(|x| x.load_split).collect::<Vec<_>>(),
                ),
                Column::new(
                    "load_split_sigma".into(),
                    r.iter().map(|x| x.load_split_sigma).collect::<Vec<_>>(),
                ),
                Column::new(
                    "lag_s".into(),
                    r.iter().map(|x| x.lag_s).collect::<Vec<_>>(),
                ),
                Column::new(
                    "lag_sigma_s".into(),
                    r.iter().map(|x| x.lag_sigma_s).collect::<Vec<_>>(),
                ),
                Column::new(
                    "vehicle_sha256".into(),
                    r.iter()
                        .map(|x| x.vehicle_sha256.clone())
                        .collect::<Vec<_>>(),
                ),
                Column::new(
                    "line_sha256".into(),
                    r.iter().map(|x| x.line_sha256.clone()).collect::<Vec<_>>(),
                ),
            ],
        )
    }
}

impl RowGroup for CampaignOffsetColumns {
    fn rows(&self) -> usize {
        self.0.len()
    }
    fn take_frame(&mut self) -> PolarsResult<DataFrame> {
        let r = std::mem::take(&mut self.0);
        DataFrame::new(
            r.len(),
            vec![
                Column::new("run".into(), strs(&r, |x| &x.run)),
                Column::new("unit".into(), strs(&r, |x| &x.unit)),
                Column::new(
                    "offset_mm".into(),
                    r.iter().map(|x| x.offset_mm).collect::<Vec<_>>(),
                ),
                Column::new(
                    "sigma_mm".into(),
                    r.iter().map(|x| x.sigma_mm).collect::<Vec<_>>(),
                ),
                Column::new(
                    "separated".into(),
                    r.iter().map(|x| x.separated).collect::<Vec<_>>(),
                ),
                Column::new(
                    "pair_common_mm".into(),
                    r.iter().map(|x| x.pair_common_mm).collect::<Vec<_>>(),
                ),
                Column::new(
                    "pair_common_sigma_mm".into(),
                    r.iter().map(|x| x.pair_common_sigma_mm).collect::<Vec<_>>(),
                ),
            ],
        )
    }
}

impl RowGroup for CampaignFitColumns {
    fn rows(&self) -> usize {
        self.0.len()
    }
    fn take_frame(&mut self) -> PolarsResult<DataFrame> {
        let r = std::mem::take(&mut self.0);
        DataFrame::new(
            r.len(),
            vec![
                Column::new("run".into(), strs(&r, |x| &x.run)),
                Column::new("unit".into(), strs(&r, |x| &x.unit)),
                Column::new("signal".into(), strs(&r, |x| &x.signal)),
                Column::new(
                    "misfit_over_noise".into(),
                    r.iter().map(|x| x.misfit_over_noise).collect::<Vec<_>>(),
                ),
                Column::new(
                    "iso_rating".into(),
                    r.iter().map(|x| x.iso_rating).collect::<Vec<_>>(),
                ),
            ],
        )
    }
}

/// The three tables of a campaign, written into `dir` (a folder being written).
pub fn write_campaign_tables(
    dir: &Path,
    runs: Vec<CampaignRunRow>,
    offsets: Vec<CampaignOffsetRow>,
    fit: Vec<CampaignFitRow>,
) -> Result<(), RunDirError> {
    let mut t = Table::create(
        &dir.join(campaign_files::RUNS),
        CampaignRunColumns::default(),
    )?;
    t.columns().0 = runs;
    t.finish()?;
    let mut t = Table::create(
        &dir.join(campaign_files::OFFSETS),
        CampaignOffsetColumns::default(),
    )?;
    t.columns().0 = offsets;
    t.finish()?;
    let mut t = Table::create(
        &dir.join(campaign_files::FIT),
        CampaignFitColumns::default(),
    )?;
    t.columns().0 = fit;
    t.finish()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn campaign_tables_round_trip_with_nulls() {
        let d = tempfile::tempdir().unwrap();
        write_campaign_tables(
            d.path(),
            vec![CampaignRunRow {
                run: "a".into(),
                verdict: "pass".into(),
                load_split: Some(0.03),
                ..CampaignRunRow::default()
            }],
            vec![CampaignOffsetRow {
                run: "a".into(),
                unit: "t1-lf".into(),
                offset_mm: 0.4,
                sigma_mm: 0.002,
                separated: true,
                ..CampaignOffsetRow::default()
            }],
            vec![],
        )
        .unwrap();
        let runs = crate::read_table(&d.path().join(campaign_files::RUNS)).unwrap();
        assert_eq!(runs.height(), 1);
        assert_eq!(
            runs.column("load_split").unwrap().f64().unwrap().get(0),
            Some(0.03)
        );
        assert_eq!(runs.column("start_unix_ns").unwrap().null_count(), 1);
        let fit = crate::read_table(&d.path().join(campaign_files::FIT)).unwrap();
        assert_eq!(fit.height(), 0);
        assert_eq!(fit.width(), 5);
    }
}

//! `guidance score`: two signals from files (CSV or Parquet, columns `t_s` and `value`),
//! scored with every metric.

use crate::metrics::Scores;
use crate::trace::{uniform_grid, Trace};
use crate::CompareError;
use serde::Serialize;
use std::path::Path;

/// Reads `t_s`, `value`: Parquet by its magic bytes, else CSV with a header line.
pub fn read(path: &Path) -> Result<Trace, CompareError> {
    let p = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|e| {
        if e.kind() == std::io::ErrorKind::NotFound {
            CompareError::Missing(format!("{p}: no such file"))
        } else {
            CompareError::Io {
                path: p.clone(),
                message: e.to_string(),
            }
        }
    })?;
    let pairs = if bytes.starts_with(b"PAR1") {
        let df = guidance_run::read_table(path).map_err(|e| CompareError::Data(e.to_string()))?;
        let col = |name: &str| {
            guidance_run::f64_col(&df, name).map_err(|e| {
                CompareError::Data(format!("{p}: needs a numeric column `{name}`: {e}"))
            })
        };
        let (t, v) = (col("t_s")?, col("value")?);
        let mut out = Vec::with_capacity(t.len());
        for (k, (t, v)) in t.into_iter().zip(v).enumerate() {
            match (t, v) {
                (Some(t), Some(v)) if t.is_finite() && v.is_finite() => out.push((t, v)),
                _ => {
                    return Err(CompareError::Data(format!(
                        "{p}: row {k}: t_s and value must be finite numbers"
                    )))
                }
            }
        }
        out
    } else {
        parse_csv(&String::from_utf8_lossy(&bytes), &p)?
    };
    if pairs.len() < 2 {
        return Err(CompareError::Data(format!(
            "{p}: {} samples; a signal needs at least 2",
            pairs.len()
        )));
    }
    Ok(Trace::from_samples(pairs).0)
}

fn parse_csv(text: &str, p: &str) -> Result<Vec<(f64, f64)>, CompareError> {
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty());
    let Some((_, header)) = lines.next() else {
        return Err(CompareError::Data(format!("{p}: empty file")));
    };
    let cols: Vec<&str> = header.split(',').map(str::trim).collect();
    let find = |name: &str| {
        cols.iter().position(|c| *c == name).ok_or_else(|| {
            CompareError::Data(format!(
                "{p}:1: header must name columns `t_s` and `value`, found `{header}`"
            ))
        })
    };
    let (it, iv) = (find("t_s")?, find("value")?);
    let mut out = Vec::new();
    for (k, line) in lines {
        let f: Vec<&str> = line.split(',').map(str::trim).collect();
        let num = |i: usize, name: &str| -> Result<f64, CompareError> {
            f.get(i)
                .and_then(|s| s.parse::<f64>().ok())
                .filter(|v| v.is_finite())
                .ok_or_else(|| {
                    CompareError::Data(format!(
                        "{p}:{}: expected a finite number in column `{name}`, got `{}`",
                        k + 1,
                        f.get(i).unwrap_or(&"")
                    ))
                })
        };
        out.push((num(it, "t_s")?, num(iv, "value")?));
    }
    Ok(out)
}

#[derive(Clone, Debug, Serialize)]
pub struct PairScore {
    /// Reference instants inside the candidate's span (error statistics use these).
    pub samples: usize,
    pub t0_s: f64,
    pub t1_s: f64,
    /// Grid step of the ISO rating (the reference's median interval).
    pub iso_grid_s: f64,
    #[serde(flatten)]
    pub scores: Scores,
}

pub fn score_pair(reference: &Trace, candidate: &Trace) -> Result<PairScore, CompareError> {
    let (mut y, mut c, mut ts) = (Vec::new(), Vec::new(), Vec::new());
    for (t, v) in reference.t_s.iter().zip(&reference.value) {
        if let Some(x) = candidate.at(*t) {
            ts.push(*t);
            y.push(*v);
            c.push(x);
        }
    }
    if ts.len() < 2 {
        return Err(CompareError::Data(format!(
            "no overlap: reference spans {:.3}-{:.3} s, candidate {:.3}-{:.3} s",
            reference.t_first(),
            reference.t_last(),
            candidate.t_first(),
            candidate.t_last()
        )));
    }
    let mut scores = Scores {
        error: crate::metrics::error_stats(&y, &c)
            .map_err(|e| CompareError::Data(e.to_string()))?,
        iso: None,
    };
    let dt =
        crate::iso18571::grid_interval(ts[0], *ts.last().unwrap(), reference.median_interval());
    let grid = uniform_grid(ts[0], *ts.last().unwrap(), dt);
    let gy: Vec<f64> = grid.iter().filter_map(|t| reference.at(*t)).collect();
    let gc: Vec<f64> = grid.iter().filter_map(|t| candidate.at(*t)).collect();
    scores.iso = crate::iso18571::rate(&gy, &gc).ok();
    Ok(PairScore {
        samples: ts.len(),
        t0_s: ts[0],
        t1_s: *ts.last().unwrap(),
        iso_grid_s: dt,
        scores,
    })
}

pub fn text(s: &PairScore) -> String {
    let e = &s.scores.error;
    let mut out = format!(
        "{} samples, {:.3}-{:.3} s\nRMSE {:.6}  max |e| {:.6}  bias {:+.6}\nfit {:.2} %  Pearson r {:.6}\nTheil U {:.6} (bias {:.3}, variance {:.3}, covariance {:.3})\n",
        s.samples, s.t0_s, s.t1_s, e.rmse, e.max_abs_error, e.bias, e.nrmse_fit_pct, e.pearson_r,
        e.theil_u, e.theil_bias_share, e.theil_variance_share, e.theil_covariance_share
    );
    match &s.scores.iso {
        Some(i) => out.push_str(&format!(
            "ISO 18571 R {:.4} ({}): corridor {:.4}, phase {:.4} (shift {} samples of {:.4} s), magnitude {:.4}, slope {:.4}\n",
            i.overall, i.grade.as_str(), i.corridor, i.phase, i.shift_samples, s.iso_grid_s, i.magnitude, i.slope
        )),
        None => out.push_str("ISO 18571: too few samples\n"),
    }
    out
}

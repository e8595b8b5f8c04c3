//! The scores fall monotonically as the injected error grows, on a gap-like signal.

use guidance_compare::metrics::score;

/// A gap through a curve entry: 10 mm, a dip and a recovery, sampled at 10 Hz for 100 s.
fn gap(k: usize) -> f64 {
    let t = k as f64 * 0.1;
    10.0 - 0.6 * (-(t - 40.0).powi(2) / 30.0).exp() + 0.3 * (-(t - 70.0).powi(2) / 60.0).exp()
}

#[test]
fn scores_fall_as_the_error_grows() {
    let n = 1000;
    let reference: Vec<f64> = (0..n).map(gap).collect();
    let mut last: Option<(f64, f64, f64, f64)> = None;
    for step in 0..6 {
        let e = step as f64 * 0.05;
        // A growing model error: a time stretch of the dip and a scale error.
        let candidate: Vec<f64> = (0..n)
            .map(|k| 10.0 + (1.0 + e) * (gap(((k as f64) * (1.0 + 0.2 * e)) as usize) - 10.0))
            .collect();
        let s = score(&reference, &candidate).unwrap();
        let now = (
            s.error.rmse,
            s.error.nrmse_fit_pct,
            s.iso.unwrap().overall,
            s.error.theil_u,
        );
        if let Some(prev) = last {
            assert!(now.0 > prev.0, "RMSE must grow: {prev:?} -> {now:?}");
            assert!(now.1 < prev.1, "fit must fall: {prev:?} -> {now:?}");
            assert!(now.2 < prev.2, "ISO R must fall: {prev:?} -> {now:?}");
            assert!(now.3 > prev.3, "Theil U must grow: {prev:?} -> {now:?}");
        } else {
            assert_eq!(now.1, 100.0);
            assert_eq!(now.2, 1.0);
        }
        last = Some(now);
    }
}

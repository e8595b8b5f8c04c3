//! The one-line status a person watching sees, refreshed in place on a terminal: speed,
//! distance, run time and the three smallest end margins.

/// The status text: `margins` are (end, margin mm), any order.
pub fn line(
    speed_kmh: Option<f64>,
    distance_m: Option<f64>,
    t_s: f64,
    margins: &[(String, f64)],
    alerts: u64,
) -> String {
    let mut m: Vec<&(String, f64)> = margins.iter().filter(|m| m.1.is_finite()).collect();
    m.sort_by(|a, b| a.1.total_cmp(&b.1));
    let closest: Vec<String> = m
        .iter()
        .take(3)
        .map(|(end, margin)| format!("{end} {margin:+.2} mm"))
        .collect();
    let or_dash =
        |v: Option<f64>, unit: &str| v.map_or("-".to_string(), |v| format!("{v:.1} {unit}"));
    format!(
        "{} {} t {t_s:.1} s | margins: {} | alerts {alerts}",
        or_dash(speed_kmh, "km/h"),
        or_dash(distance_m, "m"),
        if closest.is_empty() {
            "-".to_string()
        } else {
            closest.join(", ")
        }
    )
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_three_smallest_margins_closest_first() {
        let m = [
            ("t2-l front".to_string(), 4.0),
            ("t1-l front".to_string(), 0.5),
            ("t4-l back".to_string(), -0.25),
            ("j1-r back".to_string(), 6.0),
            ("t3-l back".to_string(), f64::NAN),
        ];
        assert_eq!(
            super::line(Some(74.94), Some(312.44), 28.15, &m, 2),
            "74.9 km/h 312.4 m t 28.1 s | margins: t4-l back -0.25 mm, t1-l front +0.50 mm, t2-l front +4.00 mm | alerts 2"
        );
        assert_eq!(
            super::line(None, None, 0.0, &[], 0),
            "- - t 0.0 s | margins: - | alerts 0"
        );
    }
}

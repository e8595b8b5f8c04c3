//! Physics behaviour of the whole-vehicle model as named tests, each against an expectation
//! from outside the code: equilibrium, Newton's second law on an arc, symmetry, the paper's
//! findings, convergence, linear stability.

use guidance_model::line::SegmentSpec;
use guidance_model::{simulate, Line, SimConfig, SimResult, SpeedProfile, Vehicle};

fn tr08() -> Vehicle {
    Vehicle::load(
        &std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/vehicle/tr08.toml"),
    )
    .unwrap()
}

fn jiading() -> Line {
    Line::load(
        &std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/line/jiading-curve.toml"),
    )
    .unwrap()
}

fn seg(
    name: &str,
    kind: &str,
    len: f64,
    radius: Option<f64>,
    cant_deg: Option<f64>,
) -> SegmentSpec {
    SegmentSpec {
        name: name.into(),
        kind: kind.into(),
        length_m: len,
        curvature_end_per_m: if kind == "transition" && radius.is_none() {
            Some(0.0)
        } else {
            None
        },
        radius_m: radius,
        cant_end_rad: None,
        cant_end_deg: cant_deg,
    }
}

fn run(v: &Vehicle, line: &Line, kmh: f64, seconds: f64, rate: f64) -> SimResult {
    let speed = SpeedProfile::constant(kmh / 3.6, seconds).unwrap();
    simulate(
        v,
        line,
        &speed,
        &SimConfig {
            rate_hz: rate,
            ..SimConfig::default()
        },
        |_| {},
    )
    .unwrap()
}

fn unit(v: &Vehicle, name: &str) -> usize {
    v.unit_index(name).unwrap()
}

#[test]
fn straight_level_track_holds_nominal_gap_and_bias_current() {
    let v = tr08();
    let line =
        Line::from_segments("straight", &[seg("L", "straight", 400.0, None, None)], "t").unwrap();
    let r = run(&v, &line, 25.0, 20.0, 10.0);
    for s in &r.samples {
        for u in 0..24 {
            assert!(
                (s.obs.sensor_gap_m[u] - 0.010).abs() < 1e-8,
                "t={} unit {u} gap {}",
                s.t_s,
                s.obs.sensor_gap_m[u]
            );
            assert!(
                (s.obs.current_a[u] - 25.0).abs() < 1e-4,
                "t={} unit {u} current {}",
                s.t_s,
                s.obs.current_a[u]
            );
        }
    }
}

/// A long arc after a transition, so the vehicle sits in steady curving.
fn arc_line(radius: f64, cant_deg: f64) -> Line {
    Line::from_segments(
        "arc",
        &[
            seg("L", "straight", 40.0, None, None),
            seg("T", "transition", 120.0, Some(radius), Some(cant_deg)),
            seg("C", "arc", 2200.0, Some(radius), Some(cant_deg)),
        ],
        "t",
    )
    .unwrap()
}

#[test]
fn steady_arc_force_balance() {
    let v = tr08();
    let (radius, cant) = (400.0, 0.25f64);
    let line = arc_line(radius, cant);
    for kmh in [25.0, 100.0] {
        let vms: f64 = kmh / 3.6;
        let secs = ((160.0 + 30.0) / vms + 25.0).min(75.0);
        let r = run(&v, &line, kmh, secs, 2.0);
        let last = r.samples.last().unwrap();
        let theta = cant.to_radians();
        let expected =
            v.total_mass() * (vms * vms / radius * theta.cos() - v.params.g * theta.sin());
        let lateral: f64 = (0..24)
            .map(|u| v.magnets[v.units[u].magnet].side * last.obs.force_n[u])
            .sum();
        assert!(
            (lateral - expected).abs() < 0.01 * expected.abs(),
            "{kmh} km/h: magnets {lateral:.1} N vs m (V^2 k cos - g sin) {expected:.1} N"
        );
    }
}

#[test]
fn mirror_line_mirrors_units() {
    let v = tr08();
    let line = jiading();
    let a = run(&v, &line, 50.0, 30.0, 5.0);
    let b = run(&v, &line.mirrored(), 50.0, 30.0, 5.0);
    let mirror = |name: &str| {
        name.replace("-l", "-X")
            .replace("-r", "-l")
            .replace("-X", "-r")
    };
    let (mut worst, mut worst_i): (f64, f64) = (0.0, 0.0);
    for (sa, sb) in a.samples.iter().zip(&b.samples) {
        for u in 0..24 {
            let m = unit(&v, &mirror(&v.units[u].name));
            let d = (sa.obs.sensor_gap_m[u] - sb.obs.sensor_gap_m[m]).abs();
            let di = (sa.obs.current_a[u] - sb.obs.current_a[m]).abs();
            worst = worst.max(d);
            worst_i = worst_i.max(di);
        }
        // the adaptive steps differ in the last bits, so mirror images agree to the solver's
        // tolerance (a wrong sign anywhere would be millimetres off)
        assert!(
            (sa.y_m[0] + sb.y_m[0]).abs() < 1e-7,
            "carriage mirrors: {} vs {} at t={}",
            sa.y_m[0],
            sb.y_m[0],
            sa.t_s
        );
    }
    eprintln!("mirror: worst gap mismatch {worst:e} m, current {worst_i:e} A");
    // Within the solver's accuracy (halving rtol moves gaps by up to ~1 µm): the curve itself
    // moves gaps by millimetres and currents by amperes, so a sign error could not hide here.
    assert!(
        worst < 5e-6 && worst_i < 5e-2,
        "worst mirror mismatch {worst} m, {worst_i} A"
    );
    // and the curve does something: t1-lf and t1-rf differ on the arc
    let mid = &a.samples[a.samples.len() - 1];
    assert!(
        (mid.obs.current_a[unit(&v, "t1-lf")] - mid.obs.current_a[unit(&v, "t1-rf")]).abs() > 1.0
    );
}

#[test]
fn linearised_closed_loop_is_stable_with_damping() {
    use guidance_model::{GuidanceSystem, Motion};
    let v = tr08();
    let line =
        Line::from_segments("straight", &[seg("L", "straight", 400.0, None, None)], "t").unwrap();
    let sp = SpeedProfile::constant(0.0, 1.0).unwrap();
    let sys = GuidanceSystem::new(&v, &line, &sp, Motion::Hold { s_front_m: 50.0 });
    let x = sys.nominal_state();
    let n = x.len();
    assert_eq!(n, 116, "17 bodies x 4 + 24 currents + 24 integrators");
    let mut f0 = vec![0.0; n];
    sys.eval(0.0, &x, &mut f0, None);
    assert!(
        f0.iter().all(|d| d.abs() < 1e-9),
        "nominal state is an equilibrium"
    );
    let mut jac = nalgebra::DMatrix::<f64>::zeros(n, n);
    for j in 0..n {
        let h = 1e-7 * x[j].abs().max(1e-4);
        let (mut xp, mut xm) = (x.clone(), x.clone());
        xp[j] += h;
        xm[j] -= h;
        let (mut fp, mut fm) = (vec![0.0; n], vec![0.0; n]);
        sys.eval(0.0, &xp, &mut fp, None);
        sys.eval(0.0, &xm, &mut fm, None);
        for i in 0..n {
            jac[(i, j)] = (fp[i] - fm[i]) / (2.0 * h);
        }
    }
    let ev = jac.complex_eigenvalues();
    // The sum of a unit pair's integrators is unobservable (the left and right integrate
    // opposite errors): 12 eigenvalues at zero, exactly one per unit pair.
    let zero = ev
        .iter()
        .filter(|e| e.re.abs() < 1e-6 && e.im.abs() < 1e-6)
        .count();
    assert_eq!(zero, 12);
    let rest: Vec<_> = ev
        .iter()
        .filter(|e| !(e.re.abs() < 1e-6 && e.im.abs() < 1e-6))
        .collect();
    let slowest = rest.iter().map(|e| e.re).fold(f64::NEG_INFINITY, f64::max);
    let least_damped = rest
        .iter()
        .map(|e| -e.re / e.norm())
        .fold(f64::INFINITY, f64::min);
    eprintln!("slowest decay {slowest:.4} 1/s, least damping ratio {least_damped:.3}");
    assert!(
        slowest < -0.01,
        "every other mode decays: slowest {slowest}"
    );
    assert!(
        least_damped > 0.15,
        "least damped mode has damping ratio {least_damped}"
    );
}

/// Closest end gap of a magnet over the run (m) and where: (gap, magnet name, end).
fn closest_edge(v: &Vehicle, r: &SimResult) -> (f64, String, usize) {
    let mut best = (f64::INFINITY, String::new(), 0);
    for s in &r.samples {
        for (m, e) in s.obs.edge_gap_m.iter().enumerate() {
            for k in 0..2 {
                if e[k] < best.0 {
                    best = (e[k], v.magnets[m].name.clone(), k);
                }
            }
        }
    }
    best
}

#[test]
fn paper_findings_symmetric_units_and_closest_ends() {
    let v = tr08();
    let line = jiading();
    let secs = 790.0 / (25.0 / 3.6);
    let r = run(&v, &line, 25.0, secs, 5.0);
    // V-B: at 25 km/h units placed symmetrically about the vehicle's middle nearly coincide.
    let (a, b) = (unit(&v, "t1-lb"), unit(&v, "t4-lf"));
    let worst = r
        .samples
        .iter()
        .map(|s| (s.obs.sensor_gap_m[a] - s.obs.sensor_gap_m[b]).abs())
        .fold(0.0, f64::max);
    assert!(worst < 0.1e-3, "t1-lb vs t4-lf differ by {worst} m");
    // The closest magnet ends are at the vehicle's extremes: t1's front or t4's back end.
    let (gap, magnet, end) = closest_edge(&v, &r);
    assert!(
        (magnet.starts_with("t1") && end == 0) || (magnet.starts_with("t4") && end == 1),
        "closest end {magnet} {end} at {gap}"
    );
    // ... and that closest gap shrinks as the speed rises (fig. 19).
    let mut last = gap;
    for kmh in [50.0, 75.0, 100.0] {
        let r = run(&v, &line, kmh, 790.0 / (kmh / 3.6), 5.0);
        let (g, m, e) = closest_edge(&v, &r);
        eprintln!("{kmh} km/h: closest end {m} {e} at {:.3} mm", g * 1e3);
        assert!(g < last, "{kmh} km/h: {g} not below {last}");
        last = g;
    }
}

#[test]
fn halving_the_tolerance_moves_no_gap_by_a_micrometre() {
    let v = tr08();
    let line = jiading();
    let speed = SpeedProfile::constant(50.0 / 3.6, 25.0).unwrap();
    let cfg = SimConfig {
        rate_hz: 10.0,
        start_s_m: Some(120.0),
        ..SimConfig::default()
    };
    let a = simulate(&v, &line, &speed, &cfg, |_| {}).unwrap();
    let b = simulate(
        &v,
        &line,
        &speed,
        &SimConfig {
            rtol: cfg.rtol / 2.0,
            ..cfg.clone()
        },
        |_| {},
    )
    .unwrap();
    let worst = a
        .samples
        .iter()
        .zip(&b.samples)
        .flat_map(|(x, y)| {
            x.obs
                .sensor_gap_m
                .iter()
                .zip(&y.obs.sensor_gap_m)
                .map(|(p, q)| (p - q).abs())
        })
        .fold(0.0, f64::max);
    eprintln!("rtol halved: worst gap change {worst:e} m");
    assert!(worst < 1e-6, "gap moved {worst} m");
}

#[test]
fn both_solvers_agree_on_every_gap_within_a_micrometre() {
    // BS3 (the default) against DP5: different pairs, different steps, the same trajectory.
    use guidance_model::solver::Method;
    let v = tr08();
    let line = jiading();
    let speed = SpeedProfile::constant(50.0 / 3.6, 25.0).unwrap();
    let run_with = |method| {
        let cfg = SimConfig {
            rate_hz: 10.0,
            start_s_m: Some(120.0),
            method,
            ..SimConfig::default()
        };
        simulate(&v, &line, &speed, &cfg, |_| {}).unwrap()
    };
    let (a, b) = (run_with(Method::Bs3), run_with(Method::Dopri5));
    let (mut worst_gap, mut worst_i) = (0.0f64, 0.0f64);
    for (x, y) in a.samples.iter().zip(&b.samples) {
        for u in 0..24 {
            worst_gap = worst_gap.max((x.obs.sensor_gap_m[u] - y.obs.sensor_gap_m[u]).abs());
            worst_i = worst_i.max((x.obs.current_a[u] - y.obs.current_a[u]).abs());
        }
    }
    eprintln!("BS3 vs DP5: worst gap {worst_gap:e} m, current {worst_i:e} A");
    assert!(worst_gap < 1e-6, "gaps differ by {worst_gap} m");
    assert!(worst_i < 1e-2, "currents differ by {worst_i} A");
}

#[test]
fn no_nan_and_chopper_limits_hold_at_100_kmh() {
    let v = tr08();
    let line = jiading();
    let r = run(&v, &line, 100.0, 28.0, 20.0);
    for s in &r.samples {
        for u in 0..24 {
            assert!(s.obs.sensor_gap_m[u].is_finite() && s.obs.current_a[u].is_finite());
            assert!(s.obs.voltage_v[u].abs() <= 440.0 + 1e-9);
            assert!(
                s.obs.current_a[u] >= -1e-6,
                "current never negative: {}",
                s.obs.current_a[u]
            );
        }
    }
}

#[test]
fn runs_off_the_line_are_refused() {
    let v = tr08();
    let line = jiading();
    let speed = SpeedProfile::constant(100.0 / 3.6, 60.0).unwrap();
    let e = simulate(&v, &line, &speed, &SimConfig::default(), |_| {}).unwrap_err();
    assert!(e.to_string().contains("shorter than the run"), "{e}");
    let e = simulate(
        &v,
        &line,
        &SpeedProfile::constant(1.0, 1.0).unwrap(),
        &SimConfig {
            start_s_m: Some(1.0),
            ..SimConfig::default()
        },
        |_| {},
    )
    .unwrap_err();
    assert!(e.to_string().contains("before the line's start"), "{e}");
}

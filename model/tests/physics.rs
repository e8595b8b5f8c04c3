//! Physics behaviour of the whole-vehicle model as named tests, each against an expectation
//! from outside the code: equilibrium, Newton's second law on an arc, symmetry, the paper's
//! findings, convergence, linear stability.

use guidance_model::line::SegmentSpec;
use guidance_model::solver::Method;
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
        kind: kind.parse().unwrap(),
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
    run_by(Method::default(), v, line, kmh, seconds, rate)
}

fn run_by(
    method: Method,
    v: &Vehicle,
    line: &Line,
    kmh: f64,
    seconds: f64,
    rate: f64,
) -> SimResult {
    let speed = SpeedProfile::constant(kmh / 3.6, seconds).unwrap();
    simulate(
        v,
        line,
        &speed,
        &SimConfig {
            rate_hz: rate,
            method,
            ..SimConfig::default()
        },
        |_| {},
    )
    .unwrap()
}

/// One run at 50 Hz with the solver and tolerance given, from `start_s_m` where given: what the
/// solver comparisons against a tight DP5 reference run.
fn run_tol(
    v: &Vehicle,
    line: &Line,
    speed: &SpeedProfile,
    start_s_m: Option<f64>,
    method: Method,
    rtol: f64,
) -> SimResult {
    let cfg = SimConfig {
        rate_hz: 50.0,
        start_s_m,
        method,
        rtol,
        ..SimConfig::default()
    };
    simulate(v, line, speed, &cfg, |_| {}).unwrap()
}

/// The worst sensor-gap (m) and current (A) differences of `run` from `reference`, sample by
/// sample, and when the worst gap came.
fn worst_from(run: &SimResult, reference: &SimResult) -> (f64, f64, f64) {
    let (mut gap, mut current, mut at) = (0.0f64, 0.0f64, 0.0);
    for (x, y) in run.samples.iter().zip(&reference.samples) {
        for u in 0..x.obs.sensor_gap_m.len() {
            let e = (x.obs.sensor_gap_m[u] - y.obs.sensor_gap_m[u]).abs();
            if e > gap {
                (gap, at) = (e, x.t_s);
            }
            current = current.max((x.obs.current_a[u] - y.obs.current_a[u]).abs());
        }
    }
    (gap, current, at)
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

/// Sum of the attraction of the right units minus the left ones (N), from `force_n` and the
/// unit names alone: on the TR08 guideway every magnet pulls toward the beam, so the right
/// magnets pull left (toward the centre of a left curve).
fn right_minus_left_n(v: &Vehicle, force_n: &[f64]) -> f64 {
    v.units
        .iter()
        .zip(force_n)
        .map(|(u, f)| match &u.name[3..4] {
            "r" => *f,
            "l" => -*f,
            other => panic!("unit {} is neither l nor r: {other}", u.name),
        })
        .sum()
}

#[test]
fn steady_arc_force_balance() {
    let v = tr08();
    let (radius, cant) = (400.0, 0.25f64);
    let line = arc_line(radius, cant);
    for kmh in [25.0, 50.0, 100.0] {
        let vms: f64 = kmh / 3.6;
        let secs = ((160.0 + 30.0) / vms + 25.0).min(75.0);
        let r = run(&v, &line, kmh, secs, 2.0);
        let last = r.samples.last().unwrap();
        let theta = cant.to_radians();
        let expected = v.total_mass()
            * (vms * vms / radius * theta.cos() - v.params.gravity_mps2 * theta.sin());
        let lateral = right_minus_left_n(&v, &last.obs.force_n);
        // A touching end is pushed off its rail: a left magnet's contact pushes left.
        let contact: f64 = v
            .magnets
            .iter()
            .zip(&last.obs.contact_n)
            .map(|(m, c)| {
                if m.name.ends_with("-l") {
                    c[0] + c[1]
                } else {
                    -c[0] - c[1]
                }
            })
            .sum();
        if kmh < 50.0 {
            assert_eq!(
                contact, 0.0,
                "{kmh} km/h: no magnet end touches on this arc"
            );
        }
        eprintln!(
            "{kmh} km/h: magnets {lateral:.1} N, contact {contact:.1} N, demand {expected:.1} N"
        );
        let lateral = lateral + contact;
        assert!(
            (lateral - expected).abs() < 0.01 * expected.abs(),
            "{kmh} km/h: sum(F right) - sum(F left) {lateral:.1} N vs m (V^2 k cos - g sin) {expected:.1} N"
        );
    }
}

/// A straight canted by `cant_deg` over its whole length (positive lowers the left).
fn canted_straight(cant_deg: f64) -> Line {
    Line::from_segments(
        "canted",
        &[seg("L", "straight", 400.0, None, Some(cant_deg))],
        "t",
    )
    .unwrap()
}

#[test]
fn standstill_on_a_canted_straight_the_low_side_pulls_harder() {
    let v = tr08();
    let cant = 2.0f64;
    let r = run(&v, &canted_straight(cant), 0.0, 20.0, 2.0);
    let last = r.samples.last().unwrap();
    // The vehicle would slide toward the low (left) side: the left magnets, which pull right
    // toward the beam, carry the difference.
    let weight_component = v.total_mass() * v.params.gravity_mps2 * cant.to_radians().sin();
    let left_minus_right = -right_minus_left_n(&v, &last.obs.force_n);
    assert!(
        (left_minus_right - weight_component).abs() < 0.01 * weight_component,
        "{left_minus_right:.1} N vs m g sin(theta) {weight_component:.1} N"
    );
    for (u, unit) in v.units.iter().enumerate() {
        let i = last.obs.current_a[u];
        let low = &unit.name[3..4] == "l";
        assert!(
            if low { i > 25.0 } else { i < 25.0 },
            "{}: {i:.2} A (low side raises its current)",
            unit.name
        );
    }
}

#[test]
fn the_inner_magnets_ends_close_by_the_chord() {
    // On the steady arc a straight magnet on its two sensors (at +-L/4) has its ends
    // kappa (L^2/4 - L^2/16) / 2 = 3 kappa L^2 / 32 toward the beam from the rail's arc:
    // 2.1 mm at R = 400 m, L = 3 m, closing the inner (left) magnets' end gaps.
    let v = tr08();
    let radius = 400.0;
    let line = arc_line(radius, 0.25);
    let r = run(&v, &line, 25.0, 190.0 / (25.0 / 3.6) + 25.0, 2.0);
    let last = r.samples.last().unwrap();
    let l = v.params.magnet_length_m;
    let chord = 3.0 * l * l / 32.0 / radius;
    assert!((chord - 2.11e-3).abs() < 1e-5);
    for (m, mag) in v.magnets.iter().enumerate() {
        let [uf, ub] = mag.units;
        let sensors = (last.obs.true_gap_m[uf] + last.obs.true_gap_m[ub]) / 2.0;
        let ends = (last.obs.edge_gap_m[m][0] + last.obs.edge_gap_m[m][1]) / 2.0;
        let expected = if mag.name.ends_with("-l") {
            -chord
        } else {
            chord
        };
        assert!(
            (ends - sensors - expected).abs() < 0.05 * chord,
            "{}: ends minus sensors {:.3} mm, expected {:.3} mm",
            mag.name,
            (ends - sensors) * 1e3,
            expected * 1e3
        );
    }
}

#[test]
fn gap_rate_is_the_time_derivative_of_the_gap() {
    use guidance_model::{GuidanceSystem, Motion};
    let v = tr08();
    let line = jiading();
    let sp = SpeedProfile::constant(100.0 / 3.6, 20.0).unwrap();
    // In the entry transition (curvature changing), with every body moving.
    let sys = GuidanceSystem::new(&v, &line, &sp, Motion::Profile { s_front0_m: 200.0 });
    let mut x = sys.nominal_state();
    let l = sys.layout;
    for b in 0..l.bodies {
        x[l.y(b)] = 1e-3 * ((b as f64) * 0.7).sin();
        x[l.phi(b)] = 2e-4 * ((b as f64) * 1.3).cos();
        x[l.vy(b)] = 0.01 * ((b as f64) * 0.4).cos();
        x[l.vphi(b)] = 0.003 * ((b as f64) * 2.1).sin();
    }
    let (t, h) = (0.5, 1e-6);
    let mut dx = vec![0.0; x.len()];
    let mut o0 = sys.new_observation();
    sys.eval(t, &x, &mut dx, Some(&mut o0));
    let mut x1 = x.clone();
    for b in 0..l.bodies {
        x1[l.y(b)] += h * x[l.vy(b)];
        x1[l.phi(b)] += h * x[l.vphi(b)];
    }
    let mut o1 = sys.new_observation();
    sys.eval(t + h, &x1, &mut dx, Some(&mut o1));
    for u in 0..l.units {
        let fd = (o1.true_gap_m[u] - o0.true_gap_m[u]) / h;
        // Forward difference over 1 us: its own error is h/2 times the gap's second
        // derivative, well below 1e-8 m/s here.
        assert!(
            (fd - o0.gap_rate_mps[u]).abs() < 1e-8 + 1e-6 * fd.abs(),
            "{}: finite difference {fd:e} m/s vs gap_rate {:e}",
            v.units[u].name,
            o0.gap_rate_mps[u]
        );
    }
}

#[test]
fn pendulum_statics_on_the_arc_by_hand() {
    // By hand: the bogies ride on the arc, the rigid carriage on its chord. Bogie k's
    // pendulum ends sit kappa x^2 / 2 toward the centre from the carriage's centre tangent
    // (x from the carriage centre), the bogie being tangent at its own frame. The carriage's
    // lateral offset y_c balances the pendulum forces against its curving demand
    // m_c (V^2 kappa cos - g sin). Each rod: gravity stiffness F_p / sqrt(L^2 - d^2), plus
    // 150 kN/m at the aux positions and 1 MN/m beyond 90 mm at the limit positions.
    let v = tr08();
    let (radius, cant) = (400.0, 0.25f64);
    let line = arc_line(radius, cant);
    let kmh = 25.0;
    let r = run(&v, &line, kmh, 190.0 / (kmh / 3.6) + 25.0, 2.0);
    let last = r.samples.last().unwrap();
    let (lt, lp, g, mc) = (3.096, 0.35, 9.81, 38000.0);
    let kappa = 1.0 / radius;
    // Positions 1..8 front to back: bogie frame at x_f, rod at x_f +- l_t/2 along the bogie.
    let rods: Vec<(u32, f64, f64, &str, f64)> = (1..=8u32)
        .map(|pos| {
            let bogie = (pos - 1) / 2; // 0..3: t1..t4
            let x_frame = [3.0 * lt, lt, -lt, -3.0 * lt][bogie as usize];
            let along = if pos % 2 == 1 { lt / 2.0 } else { -lt / 2.0 };
            // Bogie tangent at its frame: its rod point's lateral offset from the carriage
            // tangent line.
            let offset = kappa * x_frame * x_frame / 2.0 + kappa * x_frame * along;
            let spring = match pos {
                1 | 4 | 5 | 8 => "limit",
                _ => "aux",
            };
            // Per rod: each side's eight rods carry half the carriage (2/28 + 6/14 = 1/2).
            let load = mc * g / if pos == 1 || pos == 8 { 28.0 } else { 14.0 };
            (pos, x_frame + along, offset, spring, load)
        })
        .collect();
    let force = |d: f64, spring: &str, load: f64| {
        let mut f = load * d / (lp * lp - d * d).sqrt();
        match spring {
            "aux" => f += 1.5e5 * d,
            _ if d.abs() > 0.09 => f += 1.0e6 * (d - 0.09f64.copysign(d)),
            _ => {}
        }
        f
    };
    // Deflection d = carriage point - bogie point = y_c - offset; both rows (left, right).
    let vms = kmh / 3.6;
    let demand = mc * (vms * vms * kappa * cant.to_radians().cos() - g * cant.to_radians().sin());
    let net = |yc: f64| -> f64 {
        rods.iter()
            .map(|&(_, _, off, spring, load)| 2.0 * force(yc - off, spring, load))
            .sum::<f64>()
    };
    // The rods pull the carriage by -sum(f): find y_c where -net = demand.
    let (mut lo, mut hi) = (-0.2, 0.3);
    for _ in 0..200 {
        let mid = (lo + hi) / 2.0;
        if -net(mid) > demand {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let yc = (lo + hi) / 2.0;
    for (pi, site) in v.pendulums.iter().enumerate() {
        let (_, _, off, spring, _) = rods[(site.position - 1) as usize];
        let hand = yc - off;
        let model = last.obs.pendulum_lateral_m[pi];
        // The bogies sit millimetres off their frames, the hand statics does not see that.
        assert!(
            (model - hand).abs() < 4e-3,
            "position {} side {}: model {:.1} mm, hand {:.1} mm",
            site.position,
            site.side.sign(),
            model * 1e3,
            hand * 1e3
        );
        let engaged_by_hand = spring == "limit" && hand.abs() > 0.09;
        assert_eq!(
            last.obs.limit_spring_n[pi] != 0.0,
            engaged_by_hand,
            "position {}: limit spring engaged by hand {engaged_by_hand}, model {:.0} N at {:.1} mm",
            site.position,
            last.obs.limit_spring_n[pi],
            model * 1e3
        );
    }
}

/// BS3's steps are the mirror image's to the last bits, so its carriage mirrors within 0.1 µm;
/// the W-method's finite-difference Jacobian and pivoting are not mirror-symmetric, so its two
/// runs part by its own accuracy (measured: 0.17 µm).
#[test]
fn mirror_line_mirrors_units() {
    mirror_line_mirrors_units_at(Method::Bs3, 50.0, 30.0, 1e-7);
    mirror_line_mirrors_units_at(Method::Rosw, 50.0, 30.0, 1e-6);
}

fn mirror_line_mirrors_units_at(method: Method, kmh: f64, secs: f64, carriage_m: f64) {
    let v = tr08();
    let line = jiading();
    let a = run_by(method, &v, &line, kmh, secs, 5.0);
    let b = run_by(method, &v, &line.mirrored(), kmh, secs, 5.0);
    let mut worst_carriage = 0.0f64;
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
        // the adaptive steps differ, so mirror images agree to the solver's tolerance (a wrong
        // sign anywhere would be millimetres off)
        worst_carriage = worst_carriage.max((sa.y_m[0] + sb.y_m[0]).abs());
        assert!(
            (sa.y_m[0] + sb.y_m[0]).abs() < carriage_m,
            "carriage mirrors: {} vs {} at t={}",
            sa.y_m[0],
            sb.y_m[0],
            sa.t_s
        );
    }
    eprintln!("mirror, {method:?}: worst gap mismatch {worst:e} m, current {worst_i:e} A, carriage {worst_carriage:e} m");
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
/// The smallest gap of every magnet end over a run, closest first: (gap m, "t1-l front").
fn ends_by_gap(v: &Vehicle, r: &SimResult) -> Vec<(f64, String)> {
    let mut ends: Vec<(f64, String)> = v
        .magnets
        .iter()
        .enumerate()
        .flat_map(|(m, mag)| {
            (0..2).map(move |k| {
                let g = r
                    .samples
                    .iter()
                    .map(|s| s.obs.edge_gap_m[m][k])
                    .fold(f64::INFINITY, f64::min);
                (g, format!("{} {}", mag.name, ["front", "back"][k]))
            })
        })
        .collect();
    ends.sort_by(|a, b| a.0.total_cmp(&b.0));
    ends
}

/// The default line at 25 km/h, the whole run at 5 Hz (shared by the findings below).
fn default_run_25() -> &'static (Vehicle, SimResult) {
    static RUN: std::sync::OnceLock<(Vehicle, SimResult)> = std::sync::OnceLock::new();
    RUN.get_or_init(|| {
        let v = tr08();
        let r = run(&v, &jiading(), 25.0, 790.0 / (25.0 / 3.6), 5.0);
        (v, r)
    })
}

/// The sample nearest the front's arc position `s` (m).
fn at_front(r: &SimResult, s: f64) -> &guidance_model::Sample {
    r.samples
        .iter()
        .min_by(|a, b| {
            (a.obs.s_front_m - s)
                .abs()
                .total_cmp(&(b.obs.s_front_m - s).abs())
        })
        .unwrap()
}

/// Current change of each named unit from the straight L1 (the whole vehicle on it, front at
/// 100 m) to the middle of the arc C (whole vehicle on it, front at 450 m), A.
fn arc_rise(v: &Vehicle, r: &SimResult, names: &[&str]) -> Vec<f64> {
    let (st, arc) = (at_front(r, 100.0), at_front(r, 450.0));
    names
        .iter()
        .map(|n| {
            let u = unit(v, n);
            arc.obs.current_a[u] - st.obs.current_a[u]
        })
        .collect()
}

/// (a) "the edge points of the guidance electromagnets at both ends of the system near the
/// left side of the curve, namely the position t1-lf and t4-lb, will be the closest to the
/// track when the maglev guidance system passes through the curve section" (V-B).
#[test]
fn paper_a_closest_ends_are_t1_lf_and_t4_lb() {
    let (v, r) = default_run_25();
    let ends = ends_by_gap(v, r);
    let two: Vec<&str> = ends[..2].iter().map(|e| e.1.as_str()).collect();
    assert!(
        two.contains(&"t1-l front") && two.contains(&"t4-l back"),
        "the two closest ends: {:?}",
        &ends[..4]
    );
}

/// (b) "as the speed increases, the reduction of guidance gap at the inner end edge of the
/// curve will increase" (V-B, fig. 19).
#[test]
fn paper_b_the_inner_end_gaps_shrink_as_speed_rises() {
    let v = tr08();
    let line = jiading();
    let mut last = [f64::INFINITY; 2];
    for kmh in [25.0, 50.0, 75.0, 100.0] {
        let r = run(&v, &line, kmh, 790.0 / (kmh / 3.6), 5.0);
        let ends = ends_by_gap(&v, &r);
        let gap = |name: &str| ends.iter().find(|e| e.1 == name).unwrap().0;
        let now = [gap("t1-l front"), gap("t4-l back")];
        eprintln!(
            "{kmh} km/h: t1-l front {:.3} mm, t4-l back {:.3} mm",
            now[0] * 1e3,
            now[1] * 1e3
        );
        assert!(
            now[0] < last[0] && now[1] < last[1],
            "{kmh} km/h: {now:?} after {last:?}"
        );
        last = now;
    }
}

/// (c) "... and the increase in the current on the right is always greater than that on the
/// left" (V-B: t1-rf against t1-lb, t4-rb against t4-lf, all along the arc).
#[test]
fn paper_c_the_outer_side_currents_rise_more() {
    let (v, r) = default_run_25();
    let st = at_front(r, 100.0);
    let rise = |s: &guidance_model::Sample, n: &str| {
        let u = unit(v, n);
        s.obs.current_a[u] - st.obs.current_a[u]
    };
    // Every sample with the whole vehicle on the arc C (280..580 m, vehicle 21.7 m long).
    let on_arc: Vec<_> = r
        .samples
        .iter()
        .filter(|s| s.obs.s_front_m > 305.0 && s.obs.s_front_m < 578.0)
        .collect();
    assert!(on_arc.len() > 100);
    for s in on_arc {
        for (right, left) in [("t1-rf", "t1-lb"), ("t4-rb", "t4-lf")] {
            assert!(
                rise(s, right) > rise(s, left),
                "front at {:.0} m: {right} +{:.2} A, {left} +{:.2} A",
                s.obs.s_front_m,
                rise(s, right),
                rise(s, left)
            );
        }
    }
}

/// (d) "The gap and current of the right front end (t1-rf) and left back end (t1-lb) of the
/// bogie No.1 in the curve, the right back end (t4-rb) and the left front end (t4-lf) of the
/// bogie No.4 have increased" (V-B, fig. 23-24): the currents.
#[test]
fn paper_d_t1_rf_t1_lb_t4_rb_t4_lf_currents_rise_on_the_arc() {
    let (v, r) = default_run_25();
    let names = ["t1-rf", "t1-lb", "t4-rb", "t4-lf"];
    for (n, d) in names.iter().zip(arc_rise(v, r, &names)) {
        assert!(d > 0.5, "{n}: {d:+.2} A on the arc");
    }
}

/// (d), the gaps: the same sentence says their gaps increase too. Measured: they fall by
/// 0.12-0.18 mm (t1-rf 10.000 -> 9.823, t1-lb -> 9.875, t4-rb -> 9.827, t4-lf -> 9.882 mm): the
/// pair's differential loop holds left and right sensor gaps equal, and the higher attraction
/// on the arc compresses the primary devices, so every sensor gap closes a little.
#[test]
#[ignore = "not reproduced: the sensor gaps of t1-rf, t1-lb, t4-rb, t4-lf fall 0.12-0.18 mm on the arc (model/README.md, fidelity table)"]
fn paper_d_t1_rf_t1_lb_t4_rb_t4_lf_gaps_rise_on_the_arc() {
    let (v, r) = default_run_25();
    let (st, arc) = (at_front(r, 100.0), at_front(r, 450.0));
    for n in ["t1-rf", "t1-lb", "t4-rb", "t4-lf"] {
        let u = unit(v, n);
        let d = arc.obs.sensor_gap_m[u] - st.obs.sensor_gap_m[u];
        assert!(d > 0.0, "{n}: gap {:+.3} mm on the arc", d * 1e3);
    }
}

/// (e) "the guidance current at the front and back ends of the left side of the bogie system
/// 2 and 3 increases, among which the guidance current near the eddy current braking position
/// in the middle of the train increased largely" (VI-B, fig. 22).
#[test]
fn paper_e_left_currents_of_t2_and_t3_rise_most_next_to_the_brake() {
    let (v, r) = default_run_25();
    let names = ["t2-lf", "t2-lb", "t3-lf", "t3-lb"];
    let d = arc_rise(v, r, &names);
    for (n, d) in names.iter().zip(&d) {
        assert!(*d > 0.5, "{n}: {d:+.2} A on the arc");
    }
    // t2-lb and t3-lf are the ends next to j2, where the eddy-current brake sits.
    assert!(
        d[1] > d[0] && d[2] > d[3],
        "next to the brake rise more: {d:?}"
    );
}

/// (e), the joints: "[the guidance current at the left] ends of joint structure 1 and 3 has
/// increased, among which, the increase of guidance current adjacent to bogie system 1 and 4
/// is larger" (VI-B). Measured at 25 km/h: j1-lf -4.0 A, j1-lb +4.9 A, j3-lf +4.5 A, j3-lb
/// -3.7 A: the ends next to t2/t3 rise, those next to t1/t4 fall.
#[test]
#[ignore = "not reproduced: j1-lf (-4.0 A) and j3-lb (-3.7 A) fall on the arc where VI-B says the joints' left currents rise, most next to t1/t4 (model/README.md, fidelity table)"]
fn paper_e_left_currents_of_j1_and_j3_rise_most_next_to_t1_and_t4() {
    let (v, r) = default_run_25();
    let names = ["j1-lf", "j1-lb", "j3-lf", "j3-lb"];
    let d = arc_rise(v, r, &names);
    for (n, d) in names.iter().zip(&d) {
        assert!(*d > 0.0, "{n}: {d:+.2} A on the arc");
    }
    assert!(d[0] > d[1] && d[3] > d[2], "next to t1/t4 rise more: {d:?}");
}

/// (f) "the guidance control unit, distributes along the horizontal axis of the middle of the
/// car symmetrically, corresponds to the similar gap and current change rules ... For
/// instance, the curve of t1-lb and t4-lf in Fig.18(a) are coincide almostly" (V-B).
/// The scale is the contrast: a pair mirrored about the car's middle must differ, in gap and
/// in current, by at most a fifth of what the same-end pair differs (t1-lb against t4-lb,
/// which do not coincide: one leads into the curve, the other trails). Measured 2026-12-17:
/// the paper's pairs differ by 3-12 % of their same-end pair's worst difference; with a load
/// split of -0.04 (tail heavier, not symmetric) t2-lb and t3-lf part by 28 %.
#[test]
fn paper_f_symmetric_units_coincide() {
    let (v, r) = default_run_25();
    assert_mirrored_units_coincide(v, r);
}

fn assert_mirrored_units_coincide(v: &Vehicle, r: &SimResult) {
    for (a, mirrored, same_end) in [
        ("t1-lb", "t4-lf", "t4-lb"),
        ("t2-lb", "t3-lf", "t3-lb"),
        ("t1-rb", "t4-rf", "t4-rb"),
    ] {
        let (ia, im, is) = (unit(v, a), unit(v, mirrored), unit(v, same_end));
        for what in ["gap", "current"] {
            let of = |o: &guidance_model::Observation, u: usize| match what {
                "gap" => o.sensor_gap_m[u],
                _ => o.current_a[u],
            };
            let worst = |x: usize, y: usize| {
                r.samples
                    .iter()
                    .map(|s| (of(&s.obs, x) - of(&s.obs, y)).abs())
                    .fold(0.0, f64::max)
            };
            let (m, s) = (worst(ia, im), worst(ia, is));
            assert!(
                m < 0.2 * s,
                "{a} {what}: {m:.3e} from {mirrored}, against {s:.3e} from {same_end}"
            );
        }
    }
}

/// (g) "When the train enters the circular curve from the transition curve, under the action
/// of the y-direction limit spring in the secondary suspension device, the gap at each control
/// unit will fluctuate lightly" (V-B).
#[test]
fn paper_g_the_limit_springs_act_on_entering_the_arc() {
    let (v, r) = default_run_25();
    let first = r
        .samples
        .iter()
        .find(|s| s.obs.limit_spring_n.iter().any(|f| *f != 0.0))
        .expect("a limit spring engages on the default line at 25 km/h");
    // The arc C starts at 280 m; the vehicle is 21.7 m long.
    let s = first.obs.s_front_m;
    assert!(
        (270.0..310.0).contains(&s),
        "first limit-spring contact with the front at {s:.1} m"
    );
    let engaged: Vec<u32> = v
        .pendulums
        .iter()
        .zip(&first.obs.limit_spring_n)
        .filter(|(_, f)| **f != 0.0)
        .map(|(p, _)| p.position)
        .collect();
    assert!(
        engaged.iter().all(|p| [1, 8].contains(p)),
        "engaged first: {engaged:?}"
    );
}

#[test]
fn halving_the_tolerance_moves_no_gap_by_a_micrometre() {
    halving_the_tolerance_at(25.0);
}

#[test]
#[ignore = "measured 2026-12-15: at 50 km/h halving rtol moves a gap by 10.1 um, after t1-lf's current clamps at 0 A (a non-smooth switch); 25 km/h, where no coil reaches 0 A, holds"]
fn halving_the_tolerance_moves_no_gap_by_a_micrometre_at_50_kmh() {
    halving_the_tolerance_at(50.0);
}

fn halving_the_tolerance_at(kmh: f64) {
    let v = tr08();
    let line = jiading();
    let speed = SpeedProfile::constant(kmh / 3.6, 25.0).unwrap();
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

/// The closest end gap, which `risk` reads for contact, converges at the speeds where ends
/// come near the rail: halving the tolerance moves no magnet end's closest approach by more
/// than `bound_m`. Returns the worst move.
fn closest_end_gap_converges_at(method: Method, kmh: f64, seconds: f64, bound_m: f64) -> f64 {
    let v = tr08();
    let line = jiading();
    let speed = SpeedProfile::constant(kmh / 3.6, seconds).unwrap();
    let cfg = SimConfig {
        rate_hz: 200.0,
        start_s_m: Some(120.0),
        method,
        ..SimConfig::default()
    };
    let closest = |cfg: &SimConfig| {
        let r = simulate(&v, &line, &speed, cfg, |_| {}).unwrap();
        let mut m = vec![[f64::INFINITY; 2]; v.magnets.len()];
        for s in &r.samples {
            for (k, e) in s.obs.edge_gap_m.iter().enumerate() {
                m[k] = [m[k][0].min(e[0]), m[k][1].min(e[1])];
            }
        }
        m
    };
    let a = closest(&cfg);
    let b = closest(&SimConfig {
        rtol: cfg.rtol / 2.0,
        ..cfg.clone()
    });
    let (mut worst, mut nearest) = (0.0f64, f64::INFINITY);
    for (x, y) in a.iter().zip(&b) {
        for end in 0..2 {
            worst = worst.max((x[end] - y[end]).abs());
            nearest = nearest.min(x[end]);
        }
    }
    eprintln!(
        "{method:?}, {kmh} km/h: closest end {:.3} mm; rtol halved moves a closest end gap by {:.2} um",
        nearest * 1e3,
        worst * 1e6
    );
    assert!(
        worst < bound_m,
        "{method:?}, {kmh} km/h: closest end gap moved {:.2} um (bound {:.1} um)",
        worst * 1e6,
        bound_m * 1e6
    );
    worst
}

#[test]
fn both_solvers_agree_on_every_gap_within_a_micrometre() {
    both_solvers_agree_at(25.0, 1e-6, 1e-2);
}

#[test]
#[ignore = "measured 2026-12-17: at 50 km/h BS3 and DP5 part by 29.4 um after t1-lf's current clamps at 0 A (a non-smooth switch each pair crosses at its own step); 25, 75 and 100 km/h hold (model/README.md)"]
fn both_solvers_agree_on_every_gap_within_a_micrometre_at_50_kmh() {
    both_solvers_agree_at(50.0, 1e-6, 1e-2);
}

/// BS3 against DP5 with a gap bound of `gap_m` and a current bound of
/// `current_a`; returns the worst gap difference.
fn both_solvers_agree_at(kmh: f64, gap_m: f64, current_a: f64) -> f64 {
    // Different pairs, different steps, the same trajectory.
    let v = tr08();
    let line = jiading();
    let speed = SpeedProfile::constant(kmh / 3.6, 25.0).unwrap();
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
    eprintln!("{kmh} km/h: BS3 vs DP5: worst gap {worst_gap:e} m, current {worst_i:e} A");
    assert!(worst_gap < gap_m, "gaps differ by {worst_gap} m");
    assert!(worst_i < current_a, "currents differ by {worst_i} A");
    worst_gap
}

/// At the speeds where `risk` finds contact, BS3 and DP5 agree on every sensor gap within
/// 10 um, half the 20 um noise of the sample's gap sensors (measured 2026-12-17: 2.6 um at
/// 75 km/h, 2.1 um at 100 km/h; 29 um at 50 km/h, where t1-lf's current sits at its 0 A
/// clamp longest).
#[test]
fn both_solvers_agree_within_half_the_sensor_noise_at_75_and_100_kmh() {
    both_solvers_agree_at(75.0, 10e-6, 0.1);
    both_solvers_agree_at(100.0, 10e-6, 0.1);
}

/// Halving the tolerance moves no magnet end's closest approach by 2 um at 75 and 100 km/h,
/// 1 % of the 0.2 mm by which the closest end clears the rail at 75 km/h (measured
/// 2026-12-17: 0.67 um and 0.51 um; the closest end is in contact at 100 km/h, -0.28 mm). The
/// coil's zero-current clamp is crossed on the way and does not spoil it.
#[test]
fn the_closest_end_gap_converges_at_75_and_100_kmh() {
    for method in [Method::Bs3, Method::Rosw] {
        closest_end_gap_converges_at(method, 75.0, 25.0, 2e-6);
        closest_end_gap_converges_at(method, 100.0, 25.0, 2e-6);
    }
}

#[test]
#[ignore = "measurement: prints BS3 against DP5 at 25-100 km/h (cargo test --release -p guidance-model --test physics -- --ignored --nocapture solver_agreement_by_speed)"]
fn solver_agreement_by_speed() {
    for kmh in [25.0, 50.0, 75.0, 100.0] {
        both_solvers_agree_at(kmh, 1.0, 1e3);
    }
}

#[test]
#[ignore = "measurement: prints the closest end gap's convergence at 25-100 km/h (cargo test --release -p guidance-model --test physics -- --ignored --nocapture closest_end_convergence_by_speed)"]
fn closest_end_convergence_by_speed() {
    for kmh in [25.0, 50.0, 75.0, 100.0] {
        for method in [Method::Bs3, Method::Rosw] {
            closest_end_gap_converges_at(method, kmh, 25.0, 1.0);
        }
    }
}

/// The chopper's limit holds where it matters, in the coil: the voltage the coil sees, from
/// its own equation `u = R i + d(L(delta) i)/dt` with `L = 2k / delta` and the current and gap
/// trajectories alone, never exceeds the limit, and the reported voltage is what the coil
/// gets. With the TR08 file's 440 V the chopper saturates at 100 km/h only on coils already
/// at 0 A (t1-lf and t4-lb driven down on the arc), where the current clamp rules; so the
/// limit is also lowered to `LOW_CHOPPER_V`, which the controllers then hit with current
/// flowing. Returns the samples saturated with current flowing and the largest coil voltage.
fn coils_see_no_more_than(limit_v: f64) -> (usize, f64) {
    let mut v = tr08();
    v.set("chopper_limit_v", limit_v).unwrap();
    let line = jiading();
    let p = &v.params;
    let (k, r_ohm) = (p.magnet_constant_nm2_per_a2, p.coil_resistance_ohm);
    let rate = 4000.0;
    let r = run(&v, &line, 100.0, 28.0, rate);
    let h = 1.0 / rate;
    let (mut saturated_with_current, mut checked, mut worst) = (0usize, 0usize, 0.0f64);
    let mut mismatch = Vec::new();
    for w in r.samples.windows(3) {
        let (a, s, b) = (&w[0].obs, &w[1].obs, &w[2].obs);
        for u in 0..24 {
            assert!(s.sensor_gap_m[u].is_finite() && s.current_a[u].is_finite());
            let (i, d) = (s.current_a[u], s.true_gap_m[u]);
            // Away from the zero-current clamp and from contact (where the gap is clamped).
            if a.current_a[u] < 1.0 || i < 1.0 || b.current_a[u] < 1.0 || d < 2e-3 {
                continue;
            }
            saturated_with_current += usize::from(s.voltage_v[u].abs() >= limit_v - 1e-6);
            let di_dt = (b.current_a[u] - a.current_a[u]) / (2.0 * h);
            let u_coil =
                r_ohm * i + 2.0 * k / d * di_dt - 2.0 * k * i * s.gap_rate_mps[u] / (d * d);
            worst = worst.max(u_coil.abs());
            mismatch.push((u_coil - s.voltage_v[u]).abs());
            checked += 1;
        }
    }
    mismatch.sort_by(f64::total_cmp);
    let median = mismatch[mismatch.len() / 2];
    eprintln!(
        "limit {limit_v} V: {checked} coil samples, worst |u_coil| {worst:.2} V, median |u_coil - u_reported| {median:.4} V, {saturated_with_current} saturated with current flowing"
    );
    assert!(checked > 100_000);
    // Central differences at 0.25 ms blur a saturation onset by a fraction of a volt.
    assert!(
        worst <= limit_v * 1.01,
        "the coil saw {worst:.1} V against a {limit_v} V chopper"
    );
    assert!(
        median < 0.01,
        "reported voltage is not the coil's: median misfit {median} V"
    );
    (saturated_with_current, worst)
}

/// A chopper limit the controllers reach at 100 km/h with current flowing.
const LOW_CHOPPER_V: f64 = 60.0;

#[test]
fn no_nan_and_the_coils_see_no_more_than_the_chopper_limit_at_100_kmh() {
    coils_see_no_more_than(440.0);
    let (saturated, worst) = coils_see_no_more_than(LOW_CHOPPER_V);
    assert!(
        saturated > 1000 && worst > 0.98 * LOW_CHOPPER_V,
        "the lowered limit is reached with current flowing ({saturated} samples, {worst:.1} V)"
    );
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

/// The TR08 file with its secondary springs in another form.
fn tr08_with_secondary(form: &str) -> Vehicle {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/vehicle/tr08.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    let old = "secondary_springs = \"along_rod\"";
    assert!(text.contains(old));
    Vehicle::parse(
        &text.replace(old, &format!("secondary_springs = \"{form}\"")),
        "tr08",
    )
    .unwrap()
}

/// Eq. 33-34 as written (the y-spring along r12, the default) against the y-spring along y
/// only: only the paper's form gives the rises of t1-lb and t4-lf on the arc (fig. 23-24);
/// by axis they fall a little (measured -0.4 and -0.7 A), while t1-rf and t4-rb rise in both.
#[test]
fn only_the_papers_secondary_form_gives_the_rises_of_t1_lb_and_t4_lf() {
    let names = ["t1-lb", "t4-lf", "t1-rf", "t4-rb"];
    let (v, r) = default_run_25();
    let along = arc_rise(v, r, &names);
    let v = tr08_with_secondary("by_axis");
    let r = run(&v, &jiading(), 25.0, 790.0 / (25.0 / 3.6), 5.0);
    let by_axis = arc_rise(&v, &r, &names);
    eprintln!("along_rod {along:?}, by_axis {by_axis:?}");
    assert!(along.iter().all(|d| *d > 0.5), "along_rod: {along:?}");
    assert!(by_axis[0] < 0.0 && by_axis[1] < 0.0, "by_axis: {by_axis:?}");
    assert!(by_axis[2] > 0.5 && by_axis[3] > 0.5, "by_axis: {by_axis:?}");
}

#[test]
fn a_pairs_integrators_stay_balanced_through_a_saturation_episode_at_100_kmh() {
    // The default curve at 100 km/h saturates choppers at 440 V and drives coils to 0 A;
    // then a long straight. Each pair's integrators integrate opposite errors, so their sum
    // is invisible to feedback: only if both are held together while either winds up does it
    // stay zero, and with it the pair's current sum returns to 2 i0 (R i = u0 + k_c (i - i0)
    // summed over the pair).
    let v = tr08();
    let line = Line::from_segments(
        "curve then straight",
        &[
            seg("L1", "straight", 130.0, None, None),
            seg("T1", "transition", 150.0, Some(400.0), Some(0.25)),
            seg("C", "arc", 300.0, Some(400.0), Some(0.25)),
            seg("T2", "transition", 150.0, None, Some(0.0)),
            seg("L2", "straight", 800.0, None, None),
        ],
        "t",
    )
    .unwrap();
    let r = run(&v, &line, 100.0, 1350.0 / (100.0 / 3.6), 5.0);
    let saturated = r
        .samples
        .iter()
        .any(|s| s.obs.voltage_v.iter().any(|u| u.abs() >= 440.0 - 1e-9));
    assert!(saturated, "the episode saturates a chopper");
    let last = r.samples.last().unwrap();
    assert!(last.obs.s_front_m > 1300.0);
    let i0 = v.params.bias_current_a;
    for (u, unit) in v.units.iter().enumerate() {
        if unit.name.as_bytes()[3] != b'l' {
            continue;
        }
        let p = unit.partner;
        let z = last.obs.integral_m_s[u] + last.obs.integral_m_s[p];
        let scale = last.obs.integral_m_s[u].abs().max(1e-9);
        assert!(
            z.abs() < 1e-9 * scale.max(1.0),
            "{}: z_l + z_r = {z:e}",
            unit.name
        );
        let i_sum = last.obs.current_a[u] + last.obs.current_a[p];
        assert!(
            (i_sum - 2.0 * i0).abs() < 1e-3,
            "{}: i_l + i_r = {i_sum} A",
            unit.name
        );
    }
}

/// A pair's common sensor offset moves both readings and nothing else: the controllers act on
/// the left/right difference only. Calibration relies on it (the common parts' Jacobian is
/// exact, and validate starts from its own simulation with the readings moved).
#[test]
fn a_common_sensor_offset_moves_only_the_readings() {
    let base = {
        let mut v = tr08();
        v.set("sensor_offset_mm.t2-lf", 0.3).unwrap();
        v.set("sensor_offset_mm.t2-rf", -0.5).unwrap();
        v
    };
    let mut shifted = base.clone();
    shifted.set("sensor_offset_mm.t2-lf", 0.3 + 0.7).unwrap();
    shifted.set("sensor_offset_mm.t2-rf", -0.5 + 0.7).unwrap();
    let line = jiading();
    // BS3: rounding only. The W-method: its own accuracy (its step is kept or not by a
    // hysteresis, and its Jacobian retaken, on decisions rounding can flip).
    for (method, gap_m, current_a) in [(Method::Bs3, 1e-9, 1e-4), (Method::Rosw, 5e-7, 5e-3)] {
        common_offset_moves_only_the_readings_by(method, &base, &shifted, &line, gap_m, current_a);
    }
}

fn common_offset_moves_only_the_readings_by(
    method: Method,
    base: &Vehicle,
    shifted: &Vehicle,
    line: &Line,
    gap_m: f64,
    current_a: f64,
) {
    let (a, b) = (
        run_by(method, base, line, 25.0, 40.0, 20.0),
        run_by(method, shifted, line, 25.0, 40.0, 20.0),
    );
    let (l, r) = (unit(base, "t2-lf"), unit(base, "t2-rf"));
    let mut worst = [0.0f64; 3];
    for (sa, sb) in a.samples.iter().zip(&b.samples) {
        for u in 0..sa.obs.current_a.len() {
            let moved = if u == l || u == r { 0.7e-3 } else { 0.0 };
            worst[0] =
                worst[0].max((sb.obs.sensor_gap_m[u] - sa.obs.sensor_gap_m[u] - moved).abs());
            worst[1] = worst[1].max((sb.obs.true_gap_m[u] - sa.obs.true_gap_m[u]).abs());
            worst[2] = worst[2].max((sb.obs.current_a[u] - sa.obs.current_a[u]).abs());
        }
    }
    // BS3: rounding only, carried by the adaptive step control (measured: gaps under 1e-9 m,
    // currents 3.9e-6 A): 1e-9 m is a micrometre's thousandth, 1e-4 A 500x below the
    // current noise of a field log. The W-method (measured: gaps 0.085 µm, currents 0.63 mA):
    // 0.5 µm is a fortieth of the gap noise of a field log, 5 mA a tenth of its current noise.
    eprintln!("common offset, {method:?}: {worst:?}");
    assert!(
        worst[0] < gap_m && worst[1] < gap_m,
        "{method:?}: gaps moved by {worst:?}"
    );
    assert!(
        worst[2] < current_a,
        "{method:?}: currents moved by {:e} A",
        worst[2]
    );
    // And a difference does move the magnets: the check can fail.
    let mut apart = base.clone();
    apart.set("sensor_offset_mm.t2-lf", 1.0).unwrap();
    let c = run_by(method, &apart, line, 25.0, 40.0, 20.0);
    let moved =
        c.samples.last().unwrap().obs.true_gap_m[l] - a.samples.last().unwrap().obs.true_gap_m[l];
    assert!(
        moved.abs() > 1e-4,
        "a difference of 0.7 mm moved the true gap by {moved:e} m"
    );
}

/// A run driven by its profile cut at `t` (`SpeedProfile::until`) is the full run's
/// beginning, bit for bit, up to a second before the cut: what lets the diagnosis simulate
/// only the fit half of a run.
#[test]
fn a_run_cut_short_is_the_full_runs_beginning() {
    let v = tr08();
    let line = jiading();
    // A measured-like profile: 10 Hz samples, accelerating into the transition.
    let samples: Vec<(f64, f64)> = (0..=300)
        .map(|k| (k as f64 * 0.1, (k as f64 * 0.1 * 0.6).min(12.0)))
        .collect();
    let speed = SpeedProfile::from_samples(&samples, 0.5).unwrap();
    let cfg = SimConfig::default();
    let full = simulate(&v, &line, &speed, &cfg, |_| {}).unwrap();
    let cut = 17.3;
    let part = simulate(&v, &line, &speed.until(cut), &cfg, |_| {}).unwrap();
    let mut compared = 0;
    for (a, b) in full.samples.iter().zip(&part.samples) {
        if a.t_s > cut - 1.0 {
            break;
        }
        assert_eq!(a, b, "at t = {} s", a.t_s);
        compared += 1;
    }
    assert!(compared > 800, "{compared} samples compared");
    assert!(part.samples.len() < full.samples.len());
}

/// The linearly implicit solver (rosw) against DP5 at a tolerance 1000x tighter, which no
/// solver here shares code with: a ramp to 25 km/h through the curve and braking (the
/// sample's kind of run: accelerations switch at the phase ends), and 75 and 100 km/h, where
/// the pendulums meet their limit springs and, at 100 km/h, magnet ends touch their skids;
/// and 100 km/h with 2.5 mm installation offsets on t1-lf and t4-rb, which rub two magnets on
/// their skids at up to 16 kN. Each within the 10 um and 0.1 A the explicit pairs are held to
/// against each other, the contact forces within 0.2 % of their peak.
#[test]
fn the_w_method_follows_a_tight_reference_through_ramps_limit_springs_and_contact() {
    let v = tr08();
    let line = jiading();
    let ramp = {
        let mut s = Vec::new();
        for k in 0..=400 {
            let t = k as f64 * 0.1;
            // Hold 3 s, 0.5 m/s2 to 25 km/h, cruise to 30 s, brake at 1 m/s2.
            let up = ((t - 3.0) * 0.5).clamp(0.0, 25.0 / 3.6);
            s.push((t, (up - (t - 30.0).max(0.0)).max(0.0)));
        }
        SpeedProfile::from_samples(&s, 1.0).unwrap()
    };
    let rubbing = {
        let mut v = tr08();
        v.set("sensor_offset_mm.t1-lf", 2.5).unwrap();
        v.set("sensor_offset_mm.t4-rb", -2.5).unwrap();
        v
    };
    let cases = [
        ("ramps", ramp, &v),
        (
            "75 km/h",
            SpeedProfile::constant(75.0 / 3.6, 20.0).unwrap(),
            &v,
        ),
        (
            "100 km/h",
            SpeedProfile::constant(100.0 / 3.6, 15.0).unwrap(),
            &v,
        ),
        (
            "100 km/h, rubbing",
            SpeedProfile::constant(100.0 / 3.6, 12.0).unwrap(),
            &rubbing,
        ),
    ];
    for (name, speed, v) in cases {
        let run_with = |method, rtol| run_tol(v, &line, &speed, Some(120.0), method, rtol);
        let (w, reference) = (run_with(Method::Rosw, 1e-6), run_with(Method::Dopri5, 1e-9));
        let (bs3, mut worst_gap, mut worst_i, mut worst_end) =
            (run_with(Method::Bs3, 1e-6).stats, 0.0f64, 0.0f64, 0.0f64);
        let (mut closest, mut worst_contact, mut peak_contact) = (f64::INFINITY, 0.0f64, 0.0f64);
        for (x, y) in w.samples.iter().zip(&reference.samples) {
            for (a, b) in x.obs.contact_n.iter().zip(&y.obs.contact_n) {
                for k in 0..2 {
                    worst_contact = worst_contact.max((a[k] - b[k]).abs());
                    peak_contact = peak_contact.max(b[k].abs());
                }
            }
            for u in 0..24 {
                worst_gap = worst_gap.max((x.obs.sensor_gap_m[u] - y.obs.sensor_gap_m[u]).abs());
                worst_i = worst_i.max((x.obs.current_a[u] - y.obs.current_a[u]).abs());
            }
            for (a, b) in x.obs.edge_gap_m.iter().zip(&y.obs.edge_gap_m) {
                for k in 0..2 {
                    worst_end = worst_end.max((a[k] - b[k]).abs());
                    closest = closest.min(b[k]);
                }
            }
        }
        eprintln!(
            "{name}: rosw against DP5 at 1e-9: gap {worst_gap:e} m, current {worst_i:e} A, magnet ends {worst_end:e} m (closest end {closest:e} m), contact {worst_contact:.1} N of {peak_contact:.0} N; {} evaluations against BS3's {}",
            w.stats.evaluations, bs3.evaluations
        );
        assert!(
            worst_contact <= 2e-3 * peak_contact,
            "{name}: contact forces differ by {worst_contact} N (peak {peak_contact} N)"
        );
        assert!(worst_gap < 10e-6, "{name}: gaps differ by {worst_gap} m");
        assert!(worst_i < 0.1, "{name}: currents differ by {worst_i} A");
        assert!(
            worst_end < 10e-6,
            "{name}: magnet ends differ by {worst_end} m"
        );
        // Through ramps under half the explicit pair's evaluations (measured: 6,657 against
        // 23,611); where limit springs, contacts and held coils switch, under three quarters
        // (measured: 8,502 against 18,310 at 75 km/h, 9,495 against 23,335 at 100 km/h, 8,074
        // against 19,252 rubbing).
        let bound = if name == "ramps" {
            bs3.evaluations / 2
        } else {
            bs3.evaluations * 3 / 4
        };
        assert!(
            w.stats.evaluations < bound,
            "{name}: {:?} against {bs3:?}",
            w.stats
        );
    }
}

/// A coil held at zero current (a unidirectional chopper driven down) is a switch of the
/// right-hand side: its row of the Jacobian loses every coupling there and regains them as the
/// coil is driven up again. A W-step with the other side's Jacobian went 0.4 mm off (against
/// DP5 at 1e-9) where its error estimate passed, until the held coils were part of the mode.
/// Here a 0.5 mm installation offset on j1-rf and a head-heavy load drive j1-lf's coil to zero
/// leaving the arc.
#[test]
fn the_w_method_follows_a_tight_reference_through_a_coil_held_at_zero_current() {
    let mut v = tr08();
    v.set("load_split", -0.06).unwrap();
    v.set("sensor_offset_mm.j1-rf", 0.5).unwrap();
    v.set("sensor_offset_mm.t1-rb", -0.8).unwrap();
    let line = jiading();
    // The sample's fig. 20 profile to past the arc's end: 12 s held, 0.25 m/s2 to 25 km/h.
    let speed = {
        let s: Vec<(f64, f64)> = (0..=1120)
            .map(|k| {
                let t = k as f64 * 0.1;
                (t, ((t - 12.0) * 0.25).clamp(0.0, 25.0 / 3.6))
            })
            .collect();
        SpeedProfile::from_samples(&s, 1.0).unwrap()
    };
    let run_with = |method, rtol| run_tol(&v, &line, &speed, None, method, rtol);
    let (w, reference) = (run_with(Method::Rosw, 1e-6), run_with(Method::Dopri5, 1e-9));
    let held = reference
        .samples
        .iter()
        .filter(|s| s.obs.current_a.iter().any(|&i| i == 0.0))
        .count();
    let (worst_gap, worst_i, at) = worst_from(&w, &reference);
    eprintln!(
        "bs3 against DP5: {:?}; rosw's worst gap at {at} s",
        worst_from(&run_with(Method::Bs3, 1e-6), &reference)
    );
    eprintln!(
        "coil held at zero in {held} of {} samples; rosw against DP5 at 1e-9: gap {worst_gap:e} m, current {worst_i:e} A; {:?}",
        reference.samples.len(),
        w.stats
    );
    assert!(
        held > 0,
        "no coil reached zero current: the case tests nothing"
    );
    // Measured: 0.14 µm and 1.0 mA (BS3: 0.15 µm, 1.1 mA); with the held coils left out of
    // the mode, 6.0 µm and 33 mA here, and 0.4 mm on the fully calibrated run it was found on.
    assert!(worst_gap < 3e-6, "gaps differ by {worst_gap} m");
    assert!(worst_i < 0.02, "currents differ by {worst_i} A");
}

/// At 50 km/h t1-lf's coil reaches zero current on the arc and its clamp chatters (the
/// explicit pairs part by 29 µm there too, `both_solvers_agree_on_every_gap_within_a_micrometre_at_50_kmh`).
/// At rtol 1e-6 BS3 misses the 10 µm of the other runs here (13 µm off DP5 at 1e-9): rosw is
/// held within 10 µm or BS3's own error, whichever is larger, on fewer evaluations than BS3
/// (measured: 8.7 µm and 33 mA, 13,822 evaluations against 28,900; before a rejection on a
/// young Jacobian was rented through, 21.9 µm and 57,860).
#[test]
fn the_w_method_follows_a_tight_reference_where_a_coil_chatters_at_zero_current() {
    let v = tr08();
    let line = jiading();
    let speed = SpeedProfile::constant(50.0 / 3.6, 25.0).unwrap();
    let run_with = |method, rtol| run_tol(&v, &line, &speed, Some(120.0), method, rtol);
    let (w, reference) = (run_with(Method::Rosw, 1e-6), run_with(Method::Dopri5, 1e-9));
    let bs3_run = run_with(Method::Bs3, 1e-6);
    let bs3 = bs3_run.stats;
    let (worst_gap, worst_i, _) = worst_from(&w, &reference);
    let (bs3_gap, bs3_i, _) = worst_from(&bs3_run, &reference);
    eprintln!(
        "50 km/h: rosw against DP5 at 1e-9: gap {worst_gap:e} m, current {worst_i:e} A; {:?} against BS3's {bs3:?}; BS3 against DP5 at 1e-9: gap {bs3_gap:e} m, current {bs3_i:e} A",
        w.stats
    );
    assert!(
        worst_gap < bs3_gap.max(10e-6),
        "gaps differ by {worst_gap} m"
    );
    assert!(worst_i < bs3_i.max(0.1), "currents differ by {worst_i} A");
    assert!(
        w.stats.evaluations < bs3.evaluations,
        "{:?} against {bs3:?}",
        w.stats
    );
}

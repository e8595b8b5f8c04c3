//! The Jacobian's layout: finite-difference steps, the units' positions and the groups of
//! distant pairs whose difference columns share one simulation.

use guidance_model::Vehicle;

/// Finite-difference step for a model parameter at `value`: 5 % of its size; where it is 0, a
/// tenth of its prior's width (`prior_sigma`), else 1. A step of 1 in the parameter's own unit
/// is no small step for every parameter: 1 m of skid clearance puts every magnet end on the
/// rail, and its column is then no local slope.
pub(crate) fn fd_step(name: &str, value: f64, prior_sigma: Option<f64>) -> f64 {
    match name {
        "load_split" => 0.01,
        // 1e5 N m m is 250 N m on the bogies in the arc: about 0.1 A in their currents.
        "eddy_brake_yaw_nm_m" => 1e5,
        _ if value != 0.0 => 0.05 * value.abs(),
        _ => prior_sigma.filter(|s| *s > 0.0).map_or(1.0, |s| 0.1 * s),
    }
}

/// Step of a pair's offset difference (mm) for its Jacobian column.
pub(super) const DIFFERENCE_STEP_MM: f64 = 0.5;

/// How far along the vehicle, in unit positions, a pair's difference offset moves the residuals:
/// a magnet's ends hang on neighbouring bogies, so the magnets of the next pairs follow (the
/// measured reach is in benches/README.md). Pairs at least `2 * DIFFERENCE_REACH + 1` positions
/// apart share one Jacobian simulation, each taking the rows within its reach (Curtis-Powell-Reid
/// column grouping).
pub(super) const DIFFERENCE_REACH: usize = 3;

/// Each unit's position along the vehicle, front first, as a rank (a left unit and its right
/// partner share one).
pub(super) fn unit_positions(vehicle: &Vehicle) -> std::collections::HashMap<&str, usize> {
    let p = &vehicle.params;
    let x_of = |u: &guidance_model::vehicle::Unit| {
        let m = &vehicle.magnets[u.magnet];
        vehicle.frame_x_m[vehicle.bodies[m.body].frame] + u.half.sign() * p.magnet_length_m / 4.0
    };
    let mut xs: Vec<f64> = vehicle.units.iter().map(x_of).collect();
    xs.sort_by(|a, b| b.total_cmp(a));
    xs.dedup_by(|a, b| (*a - *b).abs() < 1e-6);
    vehicle
        .units
        .iter()
        .map(|u| {
            let x = x_of(u);
            let rank = xs.iter().position(|v| (v - x).abs() < 1e-6).unwrap_or(0);
            (u.name.as_str(), rank)
        })
        .collect()
}

/// One simulation of the Jacobian: the differences of a group of distant pairs stepped
/// together, or one named parameter.
pub(super) enum JacobianRun {
    Differences(Vec<usize>),
    Parameter(usize),
}

/// Pairs (by index) whose difference columns can share a simulation: greedily, each pair into
/// the first group whose members are all far enough away.
pub(super) fn difference_groups(positions: &[usize]) -> Vec<Vec<usize>> {
    let mut groups: Vec<Vec<usize>> = Vec::new();
    for (k, &x) in positions.iter().enumerate() {
        let apart = |g: &Vec<usize>| {
            g.iter()
                .all(|&j| positions[j].abs_diff(x) > 2 * DIFFERENCE_REACH)
        };
        match groups.iter_mut().find(|g| apart(g)) {
            Some(g) => g.push(k),
            None => groups.push(vec![k]),
        }
    }
    groups
}

#[cfg(test)]
mod grouping_tests {
    use super::*;

    #[test]
    fn a_zero_parameter_steps_by_a_tenth_of_its_prior() {
        // The eddy brake keeps its own step at any value; a skid clearance of 0 steps 0.1 mm
        // (its prior 1 mm), not 1 m.
        assert_eq!(fd_step("eddy_brake_yaw_nm_m", 0.0, Some(1e6)), 1e5);
        assert_eq!(fd_step("eddy_brake_yaw_nm_m", 5e5, Some(1e6)), 1e5);
        assert_eq!(fd_step("skid_clearance_m", 0.0, Some(0.001)), 1e-4);
        assert_eq!(fd_step("kv_v_s_per_m", -2000.0, Some(600.0)), 100.0);
        assert_eq!(fd_step("load_split", 0.03, Some(0.05)), 0.01);
        assert_eq!(fd_step("x", 0.0, None), 1.0);
    }

    #[test]
    fn units_are_ranked_front_to_back_and_partners_share_a_position() {
        let v =
            Vehicle::parse(include_str!("../../../data/vehicle/tr08.toml"), "tr08.toml").unwrap();
        let pos = unit_positions(&v);
        // TR08 by hand: six magnets a side, two halves each, front first.
        let order = ["t1", "j1", "t2", "t3", "j3", "t4"];
        for (m, name) in order.iter().enumerate() {
            for (h, half) in ["f", "b"].iter().enumerate() {
                let want = 2 * m + h;
                assert_eq!(
                    pos[format!("{name}-l{half}").as_str()],
                    want,
                    "{name}-l{half}"
                );
                assert_eq!(
                    pos[format!("{name}-r{half}").as_str()],
                    want,
                    "{name}-r{half}"
                );
            }
        }
    }

    #[test]
    fn grouped_pairs_are_out_of_each_others_reach() {
        let positions: Vec<usize> = (0..12).collect();
        let groups = difference_groups(&positions);
        // Twelve pairs one position apart, reach 3: by hand {0,7} {1,8} {2,9} {3,10} {4,11} {5} {6}.
        assert_eq!(
            groups,
            vec![
                vec![0, 7],
                vec![1, 8],
                vec![2, 9],
                vec![3, 10],
                vec![4, 11],
                vec![5],
                vec![6]
            ]
        );
        // Any order, gaps included: every pair once, members more than twice the reach apart.
        let positions = [11, 0, 5, 9, 3, 20, 14, 7];
        let groups = difference_groups(&positions);
        let mut seen: Vec<usize> = groups.iter().flatten().copied().collect();
        seen.sort();
        assert_eq!(seen, (0..positions.len()).collect::<Vec<_>>());
        for g in &groups {
            for &a in g {
                for &b in g {
                    assert!(a == b || positions[a].abs_diff(positions[b]) > 2 * DIFFERENCE_REACH);
                }
            }
        }
    }
}

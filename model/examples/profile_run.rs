//! One run of the simulate bench's case (120 s at 25 km/h over the default line), for
//! `valgrind --tool=callgrind`: instruction counts are repeatable where wall time is not.
//!
//! `cargo run --release --example profile_run -- [bs3|dopri5] [evals N]`: with `evals N`,
//! instead N right-hand-side evaluations at one state on the arc (instructions per evaluation).

use guidance_model::solver::Method;
use guidance_model::{simulate, GuidanceSystem, Line, Motion, SimConfig, SpeedProfile, Vehicle};
use std::path::Path;

fn main() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let vehicle = Vehicle::load(&root.join("data/vehicle/tr08.toml")).unwrap();
    let line = Line::load(&root.join("data/line/jiading-curve.toml")).unwrap();
    let speed = SpeedProfile::constant(25.0 / 3.6, 120.0).unwrap();
    let args: Vec<String> = std::env::args().skip(1).collect();
    let method: Method = args.first().map_or(Method::Bs3, |m| m.parse().unwrap());
    if args.get(1).map(String::as_str) == Some("evals") {
        let n: usize = args[2].parse().unwrap();
        let r = simulate(&vehicle, &line, &speed, &SimConfig::default(), |_| {}).unwrap();
        // The state 80 s in (on the arc), its sample's bodies and a nominal coil state.
        let s = &r.samples[r.samples.len() * 2 / 3];
        let sys = GuidanceSystem::new(
            &vehicle,
            &line,
            &speed,
            Motion::Hold {
                s_front_m: s.obs.s_front_m,
            },
        );
        let l = sys.layout;
        let mut x = sys.state_at(s);
        let mut dx = vec![0.0; l.len()];
        let mut sum = 0.0;
        for k in 0..n {
            x[0] += 1e-12 * k as f64;
            sys.eval(0.0, &x, &mut dx, None);
            sum += dx.iter().sum::<f64>();
        }
        println!("{n} evaluations, checksum {sum:e}");
        return;
    }
    let r = simulate(
        &vehicle,
        &line,
        &speed,
        &SimConfig {
            method,
            ..SimConfig::default()
        },
        |_| {},
    )
    .unwrap();
    // A digest of every sample's bits: a change that should be exact shows as a new digest.
    let mut digest = 0xcbf2_9ce4_8422_2325u64;
    for s in &r.samples {
        let o = &s.obs;
        for v in [
            &o.sensor_gap_m,
            &o.current_a,
            &o.force_n,
            &s.y_m,
            &s.yaw_rad,
        ] {
            for x in v.iter() {
                digest = (digest ^ x.to_bits()).wrapping_mul(0x0100_0000_01b3);
            }
        }
    }
    let last = r.samples.last().unwrap();
    println!(
        "{}: {} steps, {} rejected, {} evaluations; last sample gap t1-lf {:.12} mm; digest {digest:016x}",
        method.name(),
        r.stats.accepted,
        r.stats.rejected,
        r.stats.evaluations,
        last.obs.sensor_gap_m[0] * 1e3
    );
}

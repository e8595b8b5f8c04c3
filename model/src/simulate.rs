//! A whole run: settle at the start, then drive the system along the line by the speed
//! profile and sample it at a fixed rate.

use crate::line::Line;
use crate::solver::{
    integrate_moded, Integrated, Method, Paused, SolverError, SolverStats, StartFrom, Tolerances,
};
use crate::speed::SpeedProfile;
use crate::system::{Extremes, GuidanceSystem, Motion, Observation};
use crate::vehicle::Vehicle;

#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error("the line ({line_m:.1} m) is shorter than the run: the vehicle would need {needed_m:.1} m (start {start_m:.1} m + {distance_m:.1} m travelled + {front_m:.1} m ahead of the front frame)")]
    LineTooShort {
        line_m: f64,
        needed_m: f64,
        start_m: f64,
        distance_m: f64,
        front_m: f64,
    },
    #[error("the run starts with the vehicle's rear {rear_m:.1} m before the line's start; start at least {min_m:.1} m in")]
    StartBeforeLine { rear_m: f64, min_m: f64 },
    #[error("output rate must be positive and at most 10 kHz, got {0}")]
    BadRate(f64),
    #[error(transparent)]
    Solver(#[from] SolverError),
}

#[derive(Clone, Debug)]
pub struct SimConfig {
    /// Output samples per second.
    pub rate_hz: f64,
    pub method: Method,
    pub rtol: f64,
    /// Seconds held still at the start before t = 0, so offsets and loads settle.
    pub settle_s: f64,
    /// Front frame's arc position at t = 0; `None`: as early as the vehicle fits on the line.
    pub start_s_m: Option<f64>,
}

impl Default for SimConfig {
    fn default() -> Self {
        SimConfig {
            rate_hz: 50.0,
            method: Method::default(),
            rtol: 1e-6,
            settle_s: 5.0,
            start_s_m: None,
        }
    }
}

/// One output sample: the observation plus every body's state.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Sample {
    pub t_s: f64,
    pub obs: Observation,
    pub y_m: Vec<f64>,
    pub yaw_rad: Vec<f64>,
    pub vy_mps: Vec<f64>,
    pub yaw_rate_radps: Vec<f64>,
}

#[derive(Clone, Debug)]
pub struct SimResult {
    pub samples: Vec<Sample>,
    pub stats: SolverStats,
    pub start_s_m: f64,
}

/// Absolute tolerances per state, in the state's own units (m, rad, m/s, rad/s, A, m*s).
pub fn tolerances(sys: &GuidanceSystem, method: Method, rtol: f64) -> Tolerances {
    let l = sys.layout;
    let mut atol = vec![0.0; l.len()];
    let scale = rtol / 1e-6;
    for b in 0..l.bodies {
        atol[l.y(b)] = 1e-8 * scale;
        atol[l.phi(b)] = 1e-8 * scale;
        atol[l.vy(b)] = 1e-6 * scale;
        atol[l.vphi(b)] = 1e-6 * scale;
    }
    for u in 0..l.units {
        atol[l.current(u)] = 1e-5 * scale;
        atol[l.integral(u)] = 1e-9 * scale;
    }
    Tolerances {
        method,
        rtol,
        atol,
        h_max: 0.05,
        max_steps: 50_000_000,
    }
}

pub fn simulate(
    vehicle: &Vehicle,
    line: &Line,
    speed: &SpeedProfile,
    cfg: &SimConfig,
    progress: impl FnMut(f64),
) -> Result<SimResult, SimError> {
    simulate_observed(vehicle, line, speed, cfg, progress, |_| {})
}

/// As [`simulate`], showing each sample to `observe` as it is made (e.g. to write tables while
/// the solver runs).
pub fn simulate_observed(
    vehicle: &Vehicle,
    line: &Line,
    speed: &SpeedProfile,
    cfg: &SimConfig,
    progress: impl FnMut(f64),
    mut observe: impl FnMut(&Sample),
) -> Result<SimResult, SimError> {
    let mut samples =
        Vec::with_capacity(((speed.t_end() - speed.t_start()) * cfg.rate_hz).max(0.0) as usize + 1);
    let run = simulate_streamed(vehicle, line, speed, cfg, progress, |s| {
        observe(&s);
        samples.push(s);
    })?;
    Ok(SimResult {
        samples,
        stats: run.stats,
        start_s_m: run.start_s_m,
    })
}

/// A run whose samples went to the caller as they were made, none kept.
#[derive(Clone, Debug)]
pub struct StreamedRun {
    pub stats: SolverStats,
    pub start_s_m: f64,
    /// Over every evaluation, the settling included.
    pub extremes: Extremes,
}

/// As [`simulate`], handing each sample to `take` and keeping none: memory stays flat
/// however long the run (an hour at 50 Hz is ~0.6 GB of samples).
pub fn simulate_streamed(
    vehicle: &Vehicle,
    line: &Line,
    speed: &SpeedProfile,
    cfg: &SimConfig,
    progress: impl FnMut(f64),
    take: impl FnMut(Sample),
) -> Result<StreamedRun, SimError> {
    Ok(simulate_streamed_until(vehicle, line, speed, cfg, progress, take, None)?.unpaused())
}

/// A run stopped between two solver steps, after the step that made its first sample at or
/// past the instant asked (with the explicit pairs' steps that is the last sample taken): [`resume_streamed`] with the same vehicle, line, profile and settings goes on to
/// the end, each later sample the uninterrupted run's bit for bit.
#[derive(Clone, Debug)]
pub struct PausedRun {
    solver: Paused,
    start_s_m: f64,
    extremes: Extremes,
}

impl PausedRun {
    /// Over every evaluation so far.
    pub fn extremes(&self) -> Extremes {
        self.extremes
    }

    /// Samples handed out before the pause.
    pub fn samples_taken(&self) -> usize {
        self.solver.outputs_emitted()
    }
}

/// How a streamed run ended: at the profile's end, or paused where asked.
#[derive(Debug)]
pub enum Streamed {
    Done(StreamedRun),
    Paused(PausedRun),
}

impl Streamed {
    /// The run of a call that asked no pause.
    fn unpaused(self) -> StreamedRun {
        match self {
            Streamed::Done(run) => run,
            Streamed::Paused(_) => unreachable!("no pause asked"),
        }
    }
}

/// As [`simulate_streamed`], pausing after the solver step that gives the first sample at or
/// past `pause_at_s` where given (and where the run goes on past it): a calibration that needs
/// a run's beginning only now may need its end later. The samples before the pause are the
/// whole run's; an explicit step gives at most one past it, a W-step all within its span.
pub fn simulate_streamed_until(
    vehicle: &Vehicle,
    line: &Line,
    speed: &SpeedProfile,
    cfg: &SimConfig,
    progress: impl FnMut(f64),
    take: impl FnMut(Sample),
    pause_at_s: Option<f64>,
) -> Result<Streamed, SimError> {
    if !(cfg.rate_hz > 0.0 && cfg.rate_hz <= 10_000.0) {
        return Err(SimError::BadRate(cfg.rate_hz));
    }
    let (rear, front) = vehicle.extent_m();
    let min_start = -rear;
    let start = cfg.start_s_m.unwrap_or_else(|| vehicle.default_start_s_m());
    if start < min_start {
        return Err(SimError::StartBeforeLine {
            rear_m: start + rear,
            min_m: min_start,
        });
    }
    let distance = speed.distance_total();
    let needed = start + distance + front;
    if needed > line.length() {
        return Err(SimError::LineTooShort {
            line_m: line.length(),
            needed_m: needed,
            start_m: start,
            distance_m: distance,
            front_m: front,
        });
    }
    let (x, settled) = {
        let hold = GuidanceSystem::new(vehicle, line, speed, Motion::Hold { s_front_m: start });
        let mut x = hold.nominal_state();
        if cfg.settle_s > 0.0 {
            let tol = tolerances(&hold, cfg.method, cfg.rtol);
            let mut end = x.clone();
            integrate_moded(
                |t, y, d| hold.eval(t, y, d, None),
                &|| hold.mode(),
                StartFrom::Start { t0: 0.0, y0: &x },
                &[cfg.settle_s],
                &tol,
                |_, y| end.copy_from_slice(y),
                None,
            )?;
            x = end;
        }
        (x, hold.extremes())
    };
    let t0 = speed.t_start();
    drive(
        vehicle,
        line,
        speed,
        cfg,
        start,
        StartFrom::Start { t0, y0: &x },
        settled,
        pause_at_s,
        progress,
        take,
    )
}

/// Goes on with a paused run to the profile's end (`vehicle`, `line`, `speed` and `cfg` as
/// it was started with), handing `take` the samples after the pause.
pub fn resume_streamed(
    vehicle: &Vehicle,
    line: &Line,
    speed: &SpeedProfile,
    cfg: &SimConfig,
    paused: PausedRun,
    progress: impl FnMut(f64),
    take: impl FnMut(Sample),
) -> Result<StreamedRun, SimError> {
    let start = paused.start_s_m;
    let end = drive(
        vehicle,
        line,
        speed,
        cfg,
        start,
        StartFrom::Resume(paused.solver),
        paused.extremes,
        None,
        progress,
        take,
    )?;
    Ok(end.unpaused())
}

/// The run along the profile from its settled start (or a pause), sampled at the rate.
#[allow(clippy::too_many_arguments)]
fn drive(
    vehicle: &Vehicle,
    line: &Line,
    speed: &SpeedProfile,
    cfg: &SimConfig,
    start: f64,
    from: StartFrom<'_>,
    extremes: Extremes,
    pause_at_s: Option<f64>,
    mut progress: impl FnMut(f64),
    mut take: impl FnMut(Sample),
) -> Result<Streamed, SimError> {
    let t0 = speed.t_start();
    let sys = GuidanceSystem::new(
        vehicle,
        line,
        speed,
        Motion::Profile {
            s_front0_m: start - speed.at(t0).0,
        },
    );
    sys.set_extremes(extremes);
    let tol = tolerances(&sys, cfg.method, cfg.rtol);
    let n = ((speed.t_end() - t0) * cfg.rate_hz).floor() as usize + 1;
    let outputs: Vec<f64> = (0..n).map(|k| t0 + k as f64 / cfg.rate_hz).collect();
    // The first output at or past the pause; none where the run ends before it.
    let pause_after = pause_at_s
        .map(|t| outputs.partition_point(|&o| o < t))
        .filter(|&k| k + 1 < n);
    let l = sys.layout;
    let mut dx = vec![0.0; l.len()];
    let span = (speed.t_end() - t0).max(1e-9);
    let end = integrate_moded(
        |t, y, d| sys.eval(t, y, d, None),
        &|| sys.mode(),
        from,
        &outputs,
        &tol,
        |t, y| {
            let mut obs = sys.new_observation();
            sys.eval(t, y, &mut dx, Some(&mut obs));
            take(Sample {
                t_s: t,
                obs,
                y_m: (0..l.bodies).map(|b| y[l.y(b)]).collect(),
                yaw_rad: (0..l.bodies).map(|b| y[l.phi(b)]).collect(),
                vy_mps: (0..l.bodies).map(|b| y[l.vy(b)]).collect(),
                yaw_rate_radps: (0..l.bodies).map(|b| y[l.vphi(b)]).collect(),
            });
            progress((t - t0) / span);
        },
        pause_after,
    )?;
    Ok(match end {
        Integrated::Done(stats) => Streamed::Done(StreamedRun {
            stats,
            start_s_m: start,
            extremes: sys.extremes(),
        }),
        Integrated::Paused(solver) => Streamed::Paused(PausedRun {
            solver,
            start_s_m: start,
            extremes: sys.extremes(),
        }),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    #[test]
    fn a_paused_run_resumed_gives_every_sample_of_the_whole_run() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        let vehicle = Vehicle::load(&root.join("data/vehicle/tr08.toml")).unwrap();
        let line = Line::load(&root.join("data/line/jiading-curve.toml")).unwrap();
        // Speeding up then slowing: the step size moves along the run.
        let speed =
            SpeedProfile::from_samples(&[(0.0, 5.0), (6.0, 12.0), (12.0, 3.0)], 10.0).unwrap();
        for method in [Method::Bs3, Method::Dopri5, Method::Rosw] {
            let cfg = SimConfig {
                method,
                settle_s: 1.0,
                ..SimConfig::default()
            };
            let mut whole = Vec::new();
            let run = simulate_streamed(
                &vehicle,
                &line,
                &speed,
                &cfg,
                |_| {},
                |s| whole.push(format!("{s:?}")),
            )
            .unwrap();
            // 11.97 s lies within the W-method's last step, which ends the run: no pause.
            let late = if method == Method::Rosw { 11.9 } else { 11.97 };
            for pause_at in [0.0, 3.013, 7.0, late] {
                let mut parts = Vec::new();
                let paused = match simulate_streamed_until(
                    &vehicle,
                    &line,
                    &speed,
                    &cfg,
                    |_| {},
                    |s| parts.push(format!("{s:?}")),
                    Some(pause_at),
                )
                .unwrap()
                {
                    Streamed::Paused(p) => p,
                    Streamed::Done(_) => panic!("{method:?}: no pause at {pause_at} s"),
                };
                assert_eq!(paused.samples_taken(), parts.len());
                // Its last sample is the first at or past the pause; the W-method's steps (up to
                // h_max, 0.05 s) make two or three samples, and it stops after the step that
                // makes that first one.
                let last_t = (parts.len() - 1) as f64 / cfg.rate_hz;
                let beyond = if method == Method::Rosw {
                    0.05
                } else {
                    1.0 / cfg.rate_hz
                };
                assert!(
                    last_t >= pause_at - 1e-9 && last_t - beyond < pause_at,
                    "{method:?}: paused at {pause_at} s, last sample {last_t} s"
                );
                let rest = resume_streamed(
                    &vehicle,
                    &line,
                    &speed,
                    &cfg,
                    paused,
                    |_| {},
                    |s| parts.push(format!("{s:?}")),
                )
                .unwrap();
                assert_eq!(parts.len(), whole.len(), "{method:?} at {pause_at} s");
                assert!(parts == whole, "{method:?} paused at {pause_at} s");
                assert_eq!(rest.stats, run.stats);
                assert_eq!(rest.extremes, run.extremes);
            }
            // A pause at or after the last sample is no pause.
            let end =
                simulate_streamed_until(&vehicle, &line, &speed, &cfg, |_| {}, |_| {}, Some(12.0))
                    .unwrap();
            assert!(matches!(end, Streamed::Done(_)));
        }
    }
}

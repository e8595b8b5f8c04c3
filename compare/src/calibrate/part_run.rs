//! A re-simulation run only as far as the fit part reads it, finished where its end is
//! needed. The calibration's steps and Jacobian columns are judged on the fit part alone
//! (about half the run); only the accepted estimate's run and its last Jacobian's columns
//! need the held-out part, for the split-half check and the scores. A paused run resumes
//! between two solver steps, so its end is the uninterrupted run's bit for bit.

use super::ModelSetup;
use crate::run_data::{RunData, SimTraces};
use crate::CompareError;
use guidance_model::{PausedRun, Streamed, Vehicle};

/// A simulated run, whole or paused after the first sample at or past the instant asked.
/// Clones share the rest: the first to be finished simulates it, the others take its run (the
/// selection's trial starts from a clone of the fit before it, which may be finished too).
#[derive(Clone, Debug)]
pub struct PartRun {
    /// Its samples so far (all of them where whole).
    pub data: RunData,
    rest: Option<std::sync::Arc<Rest>>,
}

/// What a paused run needs to go on, and the whole run once one of its clones has.
#[derive(Debug)]
struct Rest {
    vehicle: Vehicle,
    paused: PausedRun,
    whole: std::sync::OnceLock<Result<RunData, String>>,
}

impl PartRun {
    pub fn whole(data: RunData) -> Self {
        PartRun { data, rest: None }
    }

    pub fn is_whole(&self) -> bool {
        self.rest.is_none()
    }
}

/// Largest run (in samples, at most this many) whose Jacobian's paused runs are kept until
/// their ends are needed, and whose diagnosis keeps its leading candidate's: 20 minutes at
/// 50 Hz, about 12 MB of traces a run. A longer run's Jacobian runs whole, and the diagnosis
/// keeps none.
/// `--calibrate auto` keeps the base fit's paused runs (its estimate's and its last
/// Jacobian's) through the diagnosis and the first trial, which keeps its own beside them:
/// two sets at most, about 20 runs of half that size at the limit.
const PAUSED_RUNS_MAX_SAMPLES: usize = 60_000;

impl ModelSetup {
    /// Whether this run is short enough to keep a Jacobian's paused runs (see
    /// [`PAUSED_RUNS_MAX_SAMPLES`]).
    pub(crate) fn keeps_paused_runs(&self) -> bool {
        self.expected_samples() <= PAUSED_RUNS_MAX_SAMPLES
    }

    fn expected_samples(&self) -> usize {
        ((self.speed.t_end() - self.speed.t_start()).max(0.0) * self.config.rate_hz) as usize + 2
    }

    /// Simulates with `overrides` to the first sample at or past `pause_at_s` (where given),
    /// the rest left for [`ModelSetup::finish`]; a run that ends before it is whole.
    pub fn simulate_part(
        &self,
        overrides: &[(String, f64)],
        pause_at_s: Option<f64>,
    ) -> Result<PartRun, CompareError> {
        let v = self.with_overrides(overrides)?;
        let mut traces = SimTraces::new(&v, self.expected_samples());
        self.count_simulation();
        let end = guidance_model::simulate_streamed_until(
            &v,
            &self.line,
            &self.speed,
            &self.config,
            |_| {},
            |s| traces.push(&s),
            pause_at_s,
        )
        .map_err(|e| CompareError::Model(e.to_string()))?;
        let mut data = traces.finish();
        Ok(match end {
            Streamed::Done(run) => {
                data.extremes = Some(run.extremes);
                PartRun::whole(data)
            }
            Streamed::Paused(p) => {
                data.extremes = Some(p.extremes());
                PartRun {
                    data,
                    rest: Some(std::sync::Arc::new(Rest {
                        vehicle: v,
                        paused: p,
                        whole: Default::default(),
                    })),
                }
            }
        })
    }

    /// The whole run: a paused one simulated on to the end (not counted as a simulation of
    /// its own: it is the rest of one), once for all its clones.
    pub fn finish(&self, part: PartRun) -> Result<RunData, CompareError> {
        let Some(rest) = part.rest else {
            return Ok(part.data);
        };
        let mut data = Some(part.data);
        rest.whole.get_or_init(|| {
            let v = &rest.vehicle;
            let so_far = data.take().expect("taken once");
            let mut traces = SimTraces::continuing(v, so_far, self.expected_samples());
            let run = guidance_model::resume_streamed(
                v,
                &self.line,
                &self.speed,
                &self.config,
                rest.paused.clone(),
                |_| {},
                |s| traces.push(&s),
            )
            .map_err(|e| e.to_string())?;
            let mut data = traces.finish();
            data.extremes = Some(run.extremes);
            Ok(data)
        });
        // The last holder takes the run; the others a copy.
        let whole = match std::sync::Arc::try_unwrap(rest) {
            Ok(rest) => rest.whole.into_inner().expect("initialised"),
            Err(rest) => rest.whole.get().expect("initialised").clone(),
        };
        whole.map_err(CompareError::Model)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use guidance_model::{Line, SimConfig, SpeedProfile};
    use std::path::Path;

    #[test]
    fn a_part_run_finished_is_the_whole_run() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        let vehicle = Vehicle::load(&root.join("data/vehicle/tr08.toml")).unwrap();
        let line = Line::load(&root.join("data/line/jiading-curve.toml")).unwrap();
        let speed =
            SpeedProfile::from_samples(&[(0.0, 4.0), (5.0, 10.0), (9.0, 0.0), (10.0, 0.0)], 10.0)
                .unwrap();
        let cfg = SimConfig {
            settle_s: 1.0,
            ..SimConfig::default()
        };
        let setup = ModelSetup::new(vehicle, line, speed, cfg);
        let o = vec![("load_split".to_string(), 0.02)];
        let whole = setup.simulate(&o).unwrap();
        let part = setup.simulate_part(&o, Some(4.31)).unwrap();
        assert!(!part.is_whole());
        // The beginning ends with the step that gives the first sample at or past the pause:
        // with the default W-method, whose steps here span a few samples, within 0.1 s.
        let t = &part.data.speed_mps.t_s;
        assert!(
            t[t.len() - 1] >= 4.31 && t.iter().filter(|&&x| x >= 4.31).count() <= 5,
            "{:?}",
            &t[t.len() - 6..]
        );
        let n = t.len();
        assert_eq!(&whole.speed_mps.t_s[..n], &t[..]);
        let done = setup.finish(part).unwrap();
        assert_eq!(format!("{:?}", done.units), format!("{:?}", whole.units));
        assert_eq!(
            format!("{:?}", done.speed_mps),
            format!("{:?}", whole.speed_mps)
        );
        assert_eq!(
            format!("{:?}", done.distance_m),
            format!("{:?}", whole.distance_m)
        );
        // Two simulations counted: the part's rest is not one of its own.
        assert_eq!(setup.simulations(), 2);
        // Clones share the rest: the second finished takes the first's run.
        let part = setup.simulate_part(&o, Some(4.31)).unwrap();
        let copy = part.clone();
        let first = setup.finish(part).unwrap();
        let rest = copy.rest.clone().expect("paused");
        assert!(rest.whole.get().is_some(), "finished once, for both");
        let second = setup.finish(copy).unwrap();
        assert_eq!(format!("{:?}", first.units), format!("{:?}", whole.units));
        assert_eq!(format!("{:?}", second.units), format!("{:?}", whole.units));
        // Past the run's end there is no pause.
        assert!(setup.simulate_part(&o, Some(10.0)).unwrap().is_whole());
    }
}

//! The model a simulated run came from, as its manifest records it: the vehicle and line
//! files (by input role), the `--set` overrides, the start, rate and solver. Compare rebuilds
//! the model from it to re-simulate the same run driven by the measured speed.

use crate::run_data::RunData;
use crate::CompareError;
use guidance_model::solver::Method;
use guidance_model::SimConfig;
use guidance_run::InputRole;
use std::path::{Path, PathBuf};

#[derive(Clone, Debug)]
pub struct SimulatedModel {
    /// The vehicle file (or `embedded:` default) the run names, unless replaced.
    pub vehicle: PathBuf,
    pub line: PathBuf,
    /// `KEY=VALUE` overrides the run was simulated with.
    pub overrides: Vec<String>,
    pub config: SimConfig,
}

impl SimulatedModel {
    /// From a simulated run's manifest; `vehicle` and `line` replace the files it names.
    pub fn of_run(
        sim: &RunData,
        vehicle: Option<&Path>,
        line: Option<&Path>,
    ) -> Result<SimulatedModel, CompareError> {
        let dir = sim.dir.display();
        let m = sim.manifest.as_ref().ok_or_else(|| {
            CompareError::Missing(format!(
                "{dir}: no manifest.json, so the model it came from is unknown"
            ))
        })?;
        let named = |given: Option<&Path>, role: InputRole, k: usize, what: &str| match given {
            Some(p) => Ok(p.to_path_buf()),
            None => m
                .input(role, k)
                .map(|i| PathBuf::from(&i.path))
                .ok_or_else(|| {
                    CompareError::Data(format!(
                        "{dir}: the manifest names no {what} file; pass --{what}"
                    ))
                }),
        };
        let details = m
            .simulated_details()
            .map_err(|e| CompareError::Data(format!("{dir}: manifest.json: {e}")))?;
        let method = match details.solver {
            Some(name) => name
                .parse()
                .map_err(|e: String| CompareError::Data(format!("{dir}: manifest.json: {e}")))?,
            // Runs written before the solver was recorded were all DP5.
            None => Method::Dopri5,
        };
        Ok(SimulatedModel {
            vehicle: named(vehicle, InputRole::Vehicle, 0, "vehicle")?,
            line: named(line, InputRole::Line, 1, "line")?,
            overrides: details.overrides,
            config: SimConfig {
                rate_hz: details.rate_hz,
                start_s_m: Some(details.start_s_m),
                method,
                ..SimConfig::default()
            },
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use guidance_run::{InputFile, Manifest, SimulatedDetails, SpeedSource};

    fn run_with(details: SimulatedDetails) -> RunData {
        let mut m = Manifest::new(guidance_run::RunKind::Simulated);
        m.inputs
            .push(InputFile::of_bytes("v.toml", b"v").with_role(InputRole::Vehicle));
        m.inputs
            .push(InputFile::of_bytes("l.toml", b"l").with_role(InputRole::Line));
        m.details = serde_json::to_value(&details).unwrap();
        RunData {
            dir: "sim".into(),
            manifest: Some(m),
            ..RunData::default()
        }
    }

    fn details(solver: Option<&str>) -> SimulatedDetails {
        SimulatedDetails {
            vehicle: "tr08".into(),
            line: "jiading-curve".into(),
            line_length_m: 860.0,
            line_segments: Vec::new(),
            total_mass_kg: 5.0e4,
            speed: SpeedSource::ConstantKmh(25.0),
            start_s_m: 12.5,
            rate_hz: 20.0,
            solver: solver.map(str::to_string),
            overrides: vec!["load_split=0.03".into()],
            distance_m: 800.0,
            contact: serde_json::Value::Null,
        }
    }

    #[test]
    fn the_manifest_names_the_model_and_flags_replace_its_files() {
        let run = run_with(details(Some("bs3")));
        let m = SimulatedModel::of_run(&run, None, None).unwrap();
        assert_eq!(
            (m.vehicle.to_str(), m.line.to_str()),
            (Some("v.toml"), Some("l.toml"))
        );
        assert_eq!(m.overrides, vec!["load_split=0.03".to_string()]);
        assert_eq!((m.config.rate_hz, m.config.start_s_m), (20.0, Some(12.5)));
        assert_eq!(m.config.method, Method::Bs3);
        let m = SimulatedModel::of_run(&run, Some(Path::new("mine.toml")), None).unwrap();
        assert_eq!(m.vehicle, PathBuf::from("mine.toml"));
        // Written before the solver was recorded: DP5, the only solver then.
        let old = SimulatedModel::of_run(&run_with(details(None)), None, None).unwrap();
        assert_eq!(old.config.method, Method::Dopri5);
    }

    #[test]
    fn no_manifest_or_a_bad_solver_is_a_clear_error() {
        let bare = RunData {
            dir: "sim".into(),
            ..RunData::default()
        };
        let e = SimulatedModel::of_run(&bare, None, None).unwrap_err();
        assert!(matches!(e, CompareError::Missing(_)), "{e}");
        assert!(e.to_string().contains("sim: no manifest.json"), "{e}");
        let e = SimulatedModel::of_run(&run_with(details(Some("euler"))), None, None).unwrap_err();
        assert!(
            matches!(e, CompareError::Data(_)) && e.to_string().contains("sim: manifest.json"),
            "{e}"
        );
    }
}

//! `guidance synth`: a synthetic field log with known truth.

use crate::exit::Failure;
use crate::progress::Progress;
use anyhow::Result;
use guidance_ingest::{asc, candump};
use guidance_synth::{profile, synthesize, Truth};
use std::io::Write;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    #[command(flatten)]
    pub model: crate::cmd::simulate::ModelArgs,
    /// Speed profile: TOML of phases (hold, ramp, cruise) or CSV `t_s,speed_kmh`.
    #[arg(long)]
    pub profile: PathBuf,
    /// How the run is perturbed (offsets, load split, noise, intervals, drops, spikes).
    #[arg(long)]
    pub truth: PathBuf,
    /// Signal database (DBC) the frames are encoded with.
    #[arg(long, default_value = crate::defaults::DBC)]
    pub dbc: PathBuf,
    /// Unit map: which message carries which unit's signals, and the speed.
    #[arg(long, default_value = crate::defaults::UNIT_MAP)]
    pub map: PathBuf,
    /// Seed of the noise, jitter, drops and spikes: the same seed gives the same log.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Log format to write: candump (-l), asc (Vector ASC), or mcap (ROS 2
    /// can_msgs/msg/Frame; classic frames).
    #[arg(long, default_value = "candump", value_parser = ["candump", "asc", "mcap"])]
    pub format: String,
    /// The log; `truth.json` is written beside it (`LOG.truth.json`). An existing log is
    /// replaced only when the truth beside it says guidance wrote it.
    #[arg(long)]
    pub out: PathBuf,
    /// Print a JSON summary on stdout.
    #[arg(long)]
    pub json: bool,
}

pub fn run(a: Args, progress: &Progress) -> Result<i32> {
    // A log is guidance's when the truth beside it is; both are checked before any work.
    let truth_path = PathBuf::from(format!("{}.truth.json", a.out.display()));
    let truth_is_ours = |p: &std::path::Path| is_synth_truth(p);
    let log_is_ours = |_: &std::path::Path| is_synth_truth(&truth_path);
    guidance_run::check_file_replaceable(&truth_path, truth_is_ours)
        .map_err(crate::exit::output)?;
    guidance_run::check_file_replaceable(&a.out, log_is_ours).map_err(crate::exit::output)?;
    let (vehicle, line) = crate::cmd::simulate::load_model(&a.model)?;
    let (db, _) = crate::cmd::ingest::load_dbc(&a.dbc)?;
    let (map, _) = crate::cmd::ingest::load_map(&a.map, &db)?;
    let samples = profile::load(&a.profile).map_err(crate::exit::input)?;
    let speed = profile::profile(&samples)
        .map_err(|e| Failure::Data(format!("{}: {e}", a.profile.display())))?;
    let truth = Truth::load(&a.truth).map_err(crate::exit::input)?;
    let bar = progress.steps(1000, "synth");
    // The model flags as simulate reads them, at synth's own rate where none is given.
    let config = guidance_model::SimConfig {
        rate_hz: a.model.rate.unwrap_or(crate::cmd::simulate::SYNTH_RATE_HZ),
        ..a.model.sim_config()
    };
    let s = synthesize(
        &vehicle,
        &line,
        &speed,
        &truth,
        &db,
        &map,
        &config,
        a.seed,
        |f| bar.set_position((f * 1000.0) as u64),
    )
    .map_err(|e| Failure::Data(e.to_string()))?;
    bar.finish_and_clear();
    let start = s.truth_json["bus_start_unix_ns"].as_i64().unwrap_or(0);
    let log: Vec<u8> = match a.format.as_str() {
        "mcap" => {
            let mut buf = std::io::Cursor::new(Vec::new());
            guidance_ingest::mcap_ros2::write_frames_mcap(&mut buf, &s.frames, "can0")
                .map_err(|e| Failure::Io(format!("{}: {e}", a.out.display())))?;
            buf.into_inner()
        }
        format => {
            let mut text = String::with_capacity(s.frames.len() * 48);
            if format == "asc" {
                asc::format_header(start, &mut text);
            }
            for f in &s.frames {
                match format {
                    "asc" => asc::format_line(f, f.t_ns - start, 1, &mut text),
                    _ => candump::format_line(f, "can0", &mut text),
                }
            }
            text.into_bytes()
        }
    };
    // Written under a temporary name and renamed, like every output.
    let write =
        |path: &PathBuf, ours: &dyn Fn(&std::path::Path) -> bool, bytes: &[u8]| -> Result<()> {
            guidance_run::write_file_atomically(path, ours, |file| {
                file.write_all(bytes)
                    .map_err(|e| guidance_run::RunDirError::io(path, "cannot write", e))
            })
            .map_err(|e| crate::exit::output(e).into())
        };
    write(&a.out, &log_is_ours, &log)?;
    let mut tj = serde_json::to_string_pretty(&s.truth_json)?;
    tj.push('\n');
    write(&truth_path, &truth_is_ours, tj.as_bytes())?;
    let summary = serde_json::json!({"log": a.out.display().to_string(), "truth": truth_path.display().to_string(), "frames": s.frames.len(), "duration_s": s.truth_json["duration_s"]});
    if a.json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        eprintln!(
            "{} frames over {:.1} s -> {} (truth: {})",
            s.frames.len(),
            s.truth_json["duration_s"].as_f64().unwrap_or(0.0),
            a.out.display(),
            truth_path.display()
        );
    }
    Ok(crate::exit::OK)
}

/// A `LOG.truth.json` that synth wrote: `tool` is guidance, or (written before that key) it
/// carries the truth echo's `seed` and `bus_start_unix_ns`.
fn is_synth_truth(path: &std::path::Path) -> bool {
    if guidance_run::is_guidance_json(path) {
        return true;
    }
    std::fs::read(path)
        .ok()
        .and_then(|b| serde_json::from_slice::<serde_json::Value>(&b).ok())
        .is_some_and(|v| v.get("seed").is_some() && v.get("bus_start_unix_ns").is_some())
}

//! `guidance ingest LOG... --dbc FILE [--map FILE] --out DIR`

use crate::exit::Failure;
use crate::progress::Progress;
use anyhow::Result;
use guidance_ingest::{ingest_log, Database, IngestJob, LogFormat, UnitMap};
use guidance_run::InputFile;
use rayon::prelude::*;
use std::path::{Path, PathBuf};

#[derive(clap::Args)]
pub struct Args {
    /// CAN logs: candump -l, Vector ASC or BLF, PEAK TRC, MCAP (ROS 2 can_msgs/msg/Frame) or
    /// ASAM MF4; plain or gzip/zstd/xz/bzip2-compressed (known by their magic bytes); a pipe
    /// as /dev/stdin or `-` (Unix).
    #[arg(required = true)]
    logs: Vec<PathBuf>,
    /// Signal database (DBC).
    #[arg(long, default_value = crate::defaults::DBC)]
    dbc: PathBuf,
    /// Unit map (which message is which control unit and the speed); `none` to skip the
    /// units and speed tables. Default: the shipped map with the shipped DBC; with another
    /// DBC, none (every frame is still decoded).
    #[arg(long)]
    map: Option<String>,
    /// Force a log format instead of detecting it: candump, asc, trc, mcap, blf or mf4 (a
    /// compression around it is still detected).
    #[arg(long)]
    format: Option<LogFormat>,
    /// Run directory for one log; for several, the parent of one `run=NAME` directory each
    /// (replaced only where guidance wrote it).
    #[arg(long)]
    out: PathBuf,
    /// Print a JSON summary on stdout.
    #[arg(long)]
    json: bool,
}

/// The DBC at `path` (or the embedded default) and its manifest entry.
pub fn load_dbc(path: &Path) -> Result<(Database, InputFile)> {
    let (bytes, entry) = crate::defaults::read_bytes(path)?;
    let db = Database::parse_bytes(bytes, &entry.path).map_err(|e| Failure::Data(e.to_string()))?;
    Ok((db, entry))
}

/// The unit map at `path` (or the embedded default) against `db`, and its manifest entry.
pub fn load_map(path: &Path, db: &Database) -> Result<(UnitMap, InputFile)> {
    let (text, entry) = crate::defaults::read(path)?;
    let map = UnitMap::parse(&text, &entry.path, db).map_err(|e| Failure::Data(e.to_string()))?;
    Ok((map, entry))
}

/// Hive-style directory name for one of several logs: `run=<file stem>`.
fn run_dir_name(log: &Path) -> String {
    guidance_pipeline::campaign::run_dir_name(log)
}

pub fn run(mut args: Args, progress: &Progress) -> Result<i32> {
    args.logs = std::mem::take(&mut args.logs)
        .into_iter()
        .map(super::log_arg)
        .collect::<Result<_>>()?;
    let (db, dbc_input) = load_dbc(&args.dbc)?;
    // The shipped map names the shipped DBC's messages: with a user's own DBC and no --map,
    // decode everything and skip the unit view rather than fail on the map. The shipped DBC
    // is known by its bytes, however its path is spelled.
    let own_dbc = !crate::defaults::is_shipped(&dbc_input, crate::defaults::DBC);
    let note = "no unit map: --dbc is not the shipped DBC and no --map was given (pass --map FILE for units.parquet and speed.parquet)";
    let (map_arg, unit_view_note) = match (&args.map, own_dbc) {
        (Some(m), _) if m == "none" => (None, Some("no unit map: --map none")),
        (Some(m), _) => (Some(m.clone()), None),
        (None, false) => (Some(crate::defaults::UNIT_MAP.to_string()), None),
        (None, true) => {
            if !args.json && !progress.quiet {
                eprintln!("note: {note}");
            }
            (None, Some(note))
        }
    };
    let map_path = map_arg.map(PathBuf::from);
    let map = map_path.as_deref().map(|p| load_map(p, &db)).transpose()?;
    let several = args.logs.len() > 1;
    let mut names: Vec<String> = args.logs.iter().map(|l| run_dir_name(l)).collect();
    names.sort();
    if several && names.windows(2).any(|w| w[0] == w[1]) {
        return Err(Failure::Usage(
            "several logs share a file name; their run directories would collide".into(),
        )
        .into());
    }
    let bars = indicatif::MultiProgress::new();
    let results: Vec<Result<guidance_ingest::IngestSummary>> = args
        .logs
        .par_iter()
        .map(|log| {
            let out = if several {
                args.out.join(run_dir_name(log))
            } else {
                args.out.clone()
            };
            let size = std::fs::metadata(log).map(|m| m.len()).unwrap_or(0);
            let bar = bars.add(
                progress.bytes(
                    size,
                    &log.file_name()
                        .map(|n| n.to_string_lossy().into_owned())
                        .unwrap_or_default(),
                ),
            );
            let job = IngestJob {
                log,
                format: args.format,
                db: &db,
                dbc_input: &dbc_input,
                map: map.as_ref().map(|(m, e)| (m, e)),
                unit_view_note,
                out: &out,
            };
            let r = ingest_log(&job, &|b| bar.set_position(b)).map_err(crate::exit::ingest);
            bar.finish_and_clear();
            Ok(r?)
        })
        .collect();
    let mut summaries = Vec::new();
    let mut first_err = None;
    for r in results {
        match r {
            Ok(s) => {
                if !args.json {
                    let c = &s.counts;
                    eprintln!(
                        "{} ({}): {} lines, {} frames ({} decoded, {} undecoded), {} rejected, {} signals, {} unit samples, {} lost frames -> {}",
                        s.log, s.format.name(), c.lines, c.frames, c.decoded, c.frames - c.decoded, c.rejected, c.signals, c.unit_samples, c.lost_frames, s.out
                    );
                }
                let empty = no_frames(&s);
                summaries.push(s);
                if let Some(e) = empty {
                    if several {
                        eprintln!("error: {e:#}");
                    }
                    first_err.get_or_insert(e);
                }
            }
            Err(e) => {
                // One log's error is the command's (main prints it); of several, each is said.
                if several {
                    eprintln!("error: {e:#}");
                }
                first_err.get_or_insert(e);
            }
        }
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&summaries)?);
    }
    match first_err {
        Some(e) => Err(e),
        None => Ok(crate::exit::OK),
    }
}

/// A log of which not one line was a frame is bad input (exit 65), though its run directory
/// is written: `rejects.parquet` says why each line was refused.
fn no_frames(s: &guidance_ingest::IngestSummary) -> Option<anyhow::Error> {
    guidance_pipeline::no_frames(s).map(|m| Failure::Data(m).into())
}

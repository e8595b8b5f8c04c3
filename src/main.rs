//! `guidance`: the command line. Subcommands wire the library crates together; the domain
//! logic lives in `ingest/`, `model/` and `run/`.

mod cmd;
mod defaults;
mod exit;
mod progress;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "guidance",
    version,
    about = "Maglev guidance control: CAN logs to Parquet runs, the dynamics model, validation"
)]
struct Cli {
    /// No progress bars.
    #[arg(long, global = true)]
    quiet: bool,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Decode CAN logs (candump, Vector ASC/BLF, PEAK TRC, MCAP, MF4; plain or compressed) with a
    /// DBC into run directories.
    Ingest(cmd::ingest::Args),
    /// Record a live SocketCAN bus to a candump log.
    Capture(cmd::live::CaptureArgs),
    /// Send a log onto a SocketCAN bus with its original timing (like canplayer).
    Replay(cmd::live::ReplayArgs),
    /// Run the guidance dynamics model (17 bodies, 24 control units) into a run directory.
    Simulate(cmd::simulate::Args),
    /// Run the model at several constant speeds in parallel, one run directory each.
    Sweep(cmd::simulate::SweepArgs),
    /// Make a synthetic field log with known truth (model + perturbations, encoded by the DBC).
    Synth(cmd::synth::Args),
    /// Compare a measured run with a simulated one: align, sensor offsets, calibration, scores, report.
    Compare(cmd::compare::Args),
    /// Ingest a log, simulate it by its measured speed, calibrate, compare, report: one command.
    Validate(cmd::compare::ValidateArgs),
    /// Validate many logs (in parallel, unchanged runs reused) and follow them: tables, sensor
    /// offset drift between runs, a report.
    Campaign(cmd::campaign::Args),
    /// Friction risk: every magnet end's closest gap, measured, inferred and predicted at higher speeds.
    Risk(cmd::risk::Args),
    /// Check controller data live against the friction risk: follow a growing log (or read a
    /// SocketCAN bus), alert on magnet end gaps, write a live run directory.
    Watch(cmd::watch::Args),
    /// Score one signal against another with every metric (RMSE, fit %, Theil, ISO 18571).
    Score(cmd::compare::ScoreArgs),
    /// Write measured and simulated runs into one MCAP file for replay in Foxglove.
    ExportMcap(cmd::export::Args),
    /// Write the defaults compiled into the binary (vehicle, line, DBC, unit map, thresholds,
    /// clearance) out for editing.
    Defaults(defaults::Args),
}

/// glibc gives each allocating thread an arena of its own (up to eight per core) and keeps what
/// is freed in it: a long validate, its work spread over rayon's threads, peaks higher that way
/// (measured in benches/README.md). One arena per core, before any thread, unless the user set
/// `MALLOC_ARENA_MAX` (glibc reads it itself).
#[cfg(all(target_os = "linux", target_env = "gnu"))]
fn bound_malloc_arenas() {
    if std::env::var_os("MALLOC_ARENA_MAX").is_some() {
        return;
    }
    let cores = std::thread::available_parallelism().map_or(2, |n| n.get());
    // SAFETY: mallopt only sets an allocator parameter; no thread has started yet.
    unsafe {
        libc::mallopt(libc::M_ARENA_MAX, cores.clamp(1, 64) as libc::c_int);
    }
}

/// Ingest hands each batch's column buffers (a few hundred KiB to a few MiB) to the Parquet
/// writers, which free them on their own threads. Past glibc's default mmap threshold each
/// buffer is a fresh mapping whose pages fault in again, every batch: kept in the heap
/// instead (below 32 MiB, and the heap's top trimmed only past 32 MiB), the pages are
/// reused (measured in benches/README.md). Before any thread; not where the user tuned
/// malloc itself.
#[cfg(all(target_os = "linux", target_env = "gnu"))]
fn keep_ingest_buffers_in_the_heap() {
    if [
        "GLIBC_TUNABLES",
        "MALLOC_MMAP_THRESHOLD_",
        "MALLOC_TRIM_THRESHOLD_",
    ]
    .iter()
    .any(|v| std::env::var_os(v).is_some())
    {
        return;
    }
    // SAFETY: mallopt only sets allocator parameters; no thread has started yet.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 32 << 20);
        libc::mallopt(libc::M_TRIM_THRESHOLD, 32 << 20);
    }
}

fn main() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    bound_malloc_arenas();
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            let code = match e.kind() {
                clap::error::ErrorKind::DisplayHelp | clap::error::ErrorKind::DisplayVersion => 0,
                _ => exit::USAGE,
            };
            let _ = e.print();
            std::process::exit(code);
        }
    };
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    if matches!(cli.command, Command::Ingest(_)) {
        keep_ingest_buffers_in_the_heap();
    }
    let progress = progress::Progress::new(cli.quiet);
    let result = match cli.command {
        Command::Ingest(a) => cmd::ingest::run(a, &progress),
        Command::Capture(a) => cmd::live::capture(a),
        Command::Replay(a) => cmd::live::replay(a, &progress),
        Command::Simulate(a) => cmd::simulate::run(a, &progress),
        Command::Sweep(a) => cmd::simulate::sweep(a, &progress),
        Command::Synth(a) => cmd::synth::run(a, &progress),
        Command::ExportMcap(a) => cmd::export::run(a),
        Command::Compare(a) => cmd::compare::run(a, &progress),
        Command::Score(a) => cmd::compare::score(a),
        Command::Watch(a) => cmd::watch::run(a, &progress),
        Command::Risk(a) => cmd::risk::run(a, &progress),
        Command::Validate(a) => cmd::compare::validate(a, &progress),
        Command::Campaign(a) => cmd::campaign::run(a, &progress),
        Command::Defaults(a) => defaults::run(a),
    };
    match result {
        Ok(code) => std::process::exit(code),
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::exit(exit::code_for(&e));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::Cli;
    use clap::CommandFactory;

    /// Every option and argument of every subcommand says what it is in `--help`.
    #[test]
    fn every_option_has_help() {
        let cli = Cli::command();
        let mut missing = Vec::new();
        for sub in cli.get_subcommands() {
            for arg in sub.get_arguments() {
                let builtin = matches!(arg.get_id().as_str(), "help" | "version");
                if !builtin && arg.get_help().is_none() && arg.get_long_help().is_none() {
                    missing.push(format!("{} {}", sub.get_name(), arg.get_id()));
                }
            }
        }
        assert!(missing.is_empty(), "options without help: {missing:?}");
    }

    /// The defaults are shown as what they are: the copies compiled into the binary.
    #[test]
    fn help_names_the_embedded_defaults() {
        let mut cli = Cli::command();
        let help = cli
            .find_subcommand_mut("simulate")
            .unwrap()
            .render_long_help()
            .to_string();
        assert!(
            help.contains("[default: embedded:data/vehicle/tr08.toml]"),
            "{help}"
        );
        for sub in ["ingest", "validate"] {
            let help = cli
                .find_subcommand_mut(sub)
                .unwrap()
                .render_long_help()
                .to_string();
            for format in ["candump", "ASC", "BLF", "TRC", "MF4", "MCAP", "gzip"] {
                assert!(help.contains(format), "{sub} --help names {format}");
            }
        }
    }
}

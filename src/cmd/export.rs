//! `guidance export-mcap RUN... --out FILE`: runs into one MCAP for Foxglove.

use crate::exit::Failure;
use anyhow::Result;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// Run directories (measured and/or simulated).
    #[arg(required = true)]
    runs: Vec<PathBuf>,
    /// The MCAP file; an existing one is replaced only when guidance wrote it.
    #[arg(long)]
    out: PathBuf,
    /// Print a JSON summary on stdout.
    #[arg(long)]
    json: bool,
}

pub fn run(a: Args) -> Result<i32> {
    guidance_run::check_file_replaceable(&a.out, guidance_ingest::mcap_export::is_guidance_mcap)
        .map_err(crate::exit::output)?;
    for r in &a.runs {
        if !r.join("manifest.json").exists() {
            return Err(Failure::NoInput(format!(
                "{}: not a run directory (no manifest.json)",
                r.display()
            ))
            .into());
        }
    }
    let runs: Vec<&std::path::Path> = a.runs.iter().map(|p| p.as_path()).collect();
    let s = guidance_ingest::mcap_export::export_runs(&runs, &a.out).map_err(|e| match e {
        guidance_ingest::mcap_export::ExportError::Input(m) => {
            anyhow::Error::from(Failure::Data(m))
        }
        guidance_ingest::mcap_export::ExportError::Write(w) => crate::exit::output(w).into(),
        e => Failure::Io(e.to_string()).into(),
    })?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&s)?);
    } else {
        eprintln!(
            "{} messages on {} topics ({} CAN FD frames left out) -> {}",
            s.messages,
            s.topics.len(),
            s.can_fd_left_out,
            s.out
        );
    }
    Ok(crate::exit::OK)
}

pub mod campaign;
pub mod compare;
pub mod export;
pub mod ingest;
pub mod live;
pub mod risk;
pub mod simulate;
pub mod synth;
pub mod watch;

use crate::exit::Failure;
use std::path::PathBuf;

/// A log argument with `-` read as standard input, as a pipe is (`/dev/stdin`, so the
/// manifest names it so); a Unix system's, where a pipe has a path.
pub fn log_arg(log: PathBuf) -> anyhow::Result<PathBuf> {
    if log.as_os_str() != "-" {
        return Ok(log);
    }
    if cfg!(unix) {
        Ok(PathBuf::from("/dev/stdin"))
    } else {
        Err(Failure::Usage(
            "-: standard input is read as a log on Unix systems only; give the log's path".into(),
        )
        .into())
    }
}

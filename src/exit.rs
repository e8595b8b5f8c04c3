//! One table of exit codes for every subcommand (sysexits.h where it has a word for it), so a
//! verdict never reads as an error.

/// Success, pass, ok.
pub const OK: i32 = 0;
/// A gate failed: `compare`/`validate` fail, `risk` watch.
pub const GATE: i32 = 1;
/// `risk` only: a magnet end within the clearance.
pub const RISK: i32 = 2;
/// `campaign` only: a sensor offset drifted between runs.
pub const DRIFT: i32 = 2;
/// Usage error (clap's 2 mapped here).
pub const USAGE: i32 = 64;
/// Input data is malformed.
pub const DATA: i32 = 65;
/// An input file is missing.
pub const NO_INPUT: i32 = 66;
/// Cannot write output or read a device.
pub const IO: i32 = 74;

/// Error kinds carried through `anyhow` so `main` can pick the exit code.
#[derive(Debug, thiserror::Error)]
pub enum Failure {
    #[error("{0}")]
    Usage(String),
    #[error("{0}")]
    Data(String),
    #[error("{0}")]
    NoInput(String),
    #[error("{0}")]
    Io(String),
}

/// An output that could not be written: a refused `--out` is a usage error, the rest I/O.
pub fn output(e: guidance_run::RunDirError) -> Failure {
    match e {
        guidance_run::RunDirError::Refused { .. } => Failure::Usage(e.to_string()),
        e => Failure::Io(e.to_string()),
    }
}

/// An ingest that failed: a missing log (66), an output problem, a read error (74), or data.
pub fn ingest(e: guidance_ingest::IngestError) -> Failure {
    use guidance_ingest::IngestError as E;
    match e {
        E::Io { ref source, .. } if source.kind() == std::io::ErrorKind::NotFound => {
            Failure::NoInput(e.to_string())
        }
        E::Output(o) => output(o),
        E::Io { .. } => Failure::Io(e.to_string()),
        e => Failure::Data(e.to_string()),
    }
}

/// A compare, validate or risk that failed, by the kind the library gives it.
pub fn compare(e: guidance_compare::CompareError) -> Failure {
    use guidance_compare::CompareError as E;
    match e {
        E::Missing(m) => Failure::NoInput(m),
        E::Usage(m) => Failure::Usage(m),
        E::Io { .. } => Failure::Io(e.to_string()),
        e => Failure::Data(e.to_string()),
    }
}

/// An input file that could not be used: missing (66) or malformed (65).
pub fn input(e: guidance_input::FileError) -> Failure {
    if e.is_not_found() {
        Failure::NoInput(e.to_string())
    } else {
        Failure::Data(e.to_string())
    }
}

/// A simulation into a run directory that failed: where the fault lies decides the code.
pub fn simulation(e: guidance_simrun::SimRunError) -> Failure {
    use guidance_simrun::SimRunError as E;
    match e {
        E::Output(e) => output(e),
        E::NoSpeed { .. } => Failure::NoInput(e.to_string()),
        E::Input { ref source, .. } if source.kind() == std::io::ErrorKind::NotFound => {
            Failure::NoInput(e.to_string())
        }
        E::Input { .. } => Failure::Io(e.to_string()),
        E::Model(_) | E::BadSpeed { .. } => Failure::Data(e.to_string()),
    }
}

/// A validate (or a campaign's run) that failed: the code of the stage's own error.
pub fn pipeline(e: guidance_pipeline::PipelineError) -> Failure {
    use guidance_pipeline::PipelineError as E;
    match e {
        E::Ingest(e) => ingest(e),
        E::NoFrames(m) => Failure::Data(m),
        E::Simulation(e) => simulation(e),
        E::Compare(e) => compare(e),
        E::Output(e) => output(e),
    }
}

pub fn code_for(e: &anyhow::Error) -> i32 {
    for cause in e.chain() {
        if let Some(f) = cause.downcast_ref::<Failure>() {
            return match f {
                Failure::Usage(_) => USAGE,
                Failure::Data(_) => DATA,
                Failure::NoInput(_) => NO_INPUT,
                Failure::Io(_) => IO,
            };
        }
        if let Some(io) = cause.downcast_ref::<std::io::Error>() {
            return if io.kind() == std::io::ErrorKind::NotFound {
                NO_INPUT
            } else {
                IO
            };
        }
    }
    DATA
}

//! The default inputs compiled into the binary, so every subcommand works from any folder:
//! the files in `data/` are their source. A path given on the command line is read as a file;
//! a default path that is not there (the binary runs outside the repository) falls back to the
//! embedded copy, and manifests name it `embedded:data/...` with its sha256.

use crate::exit::Failure;
use guidance_run::InputFile;
use std::path::Path;

pub const VEHICLE: &str = "data/vehicle/tr08.toml";
pub const LINE: &str = "data/line/jiading-curve.toml";
pub const DBC: &str = "data/can/guidance.dbc";
pub const UNIT_MAP: &str = "data/can/units.toml";
pub const THRESHOLDS: &str = "data/compare/thresholds.toml";
pub const CLEARANCE: &str = "data/risk/clearance.toml";

/// Every embedded default: its path in the repository and its text.
pub const EMBEDDED: [(&str, &str); 6] = [
    (VEHICLE, include_str!("../data/vehicle/tr08.toml")),
    (LINE, include_str!("../data/line/jiading-curve.toml")),
    (DBC, include_str!("../data/can/guidance.dbc")),
    (UNIT_MAP, include_str!("../data/can/units.toml")),
    (THRESHOLDS, include_str!("../data/compare/thresholds.toml")),
    (CLEARANCE, include_str!("../data/risk/clearance.toml")),
];

const PREFIX: &str = "embedded:";

fn embedded(path: &Path) -> Option<(&'static str, &'static str)> {
    let s = path.to_str()?;
    let s = s.strip_prefix(PREFIX).unwrap_or(s);
    let s = s.strip_prefix("./").unwrap_or(s);
    EMBEDDED.iter().copied().find(|(p, _)| *p == s)
}

/// An input's bytes and its manifest entry: the file at `path` if it exists, else the embedded
/// default of that name (also as a manifest records it, `embedded:data/...`).
pub fn read_bytes(path: &Path) -> Result<(Vec<u8>, InputFile), Failure> {
    match std::fs::read(path) {
        Ok(bytes) => {
            let entry = InputFile::of_bytes(&path.display().to_string(), &bytes);
            Ok((bytes, entry))
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => match embedded(path) {
            Some((name, text)) => Ok((
                text.as_bytes().to_vec(),
                InputFile::of_bytes(&format!("{PREFIX}{name}"), text.as_bytes()),
            )),
            None => Err(Failure::NoInput(format!(
                "{}: no such file",
                path.display()
            ))),
        },
        Err(e) => Err(Failure::Io(format!("{}: cannot read: {e}", path.display()))),
    }
}

/// As [`read_bytes`], for a text input (TOML): not UTF-8 is bad input.
pub fn read(path: &Path) -> Result<(String, InputFile), Failure> {
    let (bytes, entry) = read_bytes(path)?;
    let text = String::from_utf8(bytes)
        .map_err(|_| Failure::Data(format!("{}: not UTF-8 text", entry.path)))?;
    Ok((text, entry))
}

/// `guidance defaults --out DIR`: the embedded defaults written out for editing, under their
/// repository paths.
#[derive(clap::Args)]
pub struct Args {
    /// Folder to write `data/...` into (created; existing files are not overwritten).
    #[arg(long)]
    pub out: std::path::PathBuf,
}

pub fn run(a: Args) -> anyhow::Result<i32> {
    for (name, _) in EMBEDDED {
        let target = a.out.join(name);
        if target.exists() {
            return Err(Failure::Usage(format!(
                "{}: exists; not overwritten (choose another --out)",
                target.display()
            ))
            .into());
        }
    }
    for (name, text) in EMBEDDED {
        let target = a.out.join(name);
        guidance_run::write_file_atomically(&target, |w| {
            std::io::Write::write_all(w, text.as_bytes())
                .map_err(|e| guidance_run::RunDirError::io(&target, "cannot write", e))
        })
        .map_err(crate::exit::output)?;
        eprintln!("{}", target.display());
    }
    Ok(crate::exit::OK)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_embedded_defaults_are_the_data_files() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR"));
        for (name, text) in EMBEDDED {
            assert_eq!(
                std::fs::read_to_string(root.join(name)).unwrap(),
                text,
                "{name}"
            );
        }
    }

    #[test]
    fn a_missing_default_falls_back_and_a_missing_file_does_not() {
        let (text, entry) = read(Path::new("embedded:data/vehicle/tr08.toml")).unwrap();
        assert_eq!(entry.path, "embedded:data/vehicle/tr08.toml");
        assert_eq!(entry.bytes as usize, text.len());
        assert!(matches!(
            read(Path::new("/no/such/vehicle.toml")),
            Err(Failure::NoInput(_))
        ));
    }
}

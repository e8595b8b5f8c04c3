//! The default inputs compiled into the binary, so every subcommand gives the same answer from
//! any folder: the files in `data/` are their source. A flag's default is the embedded copy,
//! spelled `embedded:data/...` (as manifests name it, with its sha256); a path given on the
//! command line is read as a file, and only then: a `data/` folder where the user happens to
//! stand is never read implicitly.

use crate::exit::Failure;
use guidance_run::InputFile;
use std::path::Path;

/// The flags' defaults: the embedded copies, by the names manifests give them.
pub const VEHICLE: &str = "embedded:data/vehicle/tr08.toml";
pub const LINE: &str = "embedded:data/line/jiading-curve.toml";
pub const DBC: &str = "embedded:data/can/guidance.dbc";
pub const UNIT_MAP: &str = "embedded:data/can/units.toml";
pub const THRESHOLDS: &str = "embedded:data/compare/thresholds.toml";
pub const CLEARANCE: &str = "embedded:data/risk/clearance.toml";

/// Every embedded default: its path in the repository and its text.
pub const EMBEDDED: [(&str, &str); 6] = [
    (
        "data/vehicle/tr08.toml",
        include_str!("../data/vehicle/tr08.toml"),
    ),
    (
        "data/line/jiading-curve.toml",
        include_str!("../data/line/jiading-curve.toml"),
    ),
    (
        "data/can/guidance.dbc",
        include_str!("../data/can/guidance.dbc"),
    ),
    (
        "data/can/units.toml",
        include_str!("../data/can/units.toml"),
    ),
    (
        "data/compare/thresholds.toml",
        include_str!("../data/compare/thresholds.toml"),
    ),
    (
        "data/risk/clearance.toml",
        include_str!("../data/risk/clearance.toml"),
    ),
];

const PREFIX: &str = "embedded:";

/// The embedded default a flag names (`embedded:data/...`), if it names one.
fn embedded(path: &Path) -> Option<Result<(&'static str, &'static str), Failure>> {
    let name = path.to_str()?.strip_prefix(PREFIX)?;
    Some(
        EMBEDDED
            .iter()
            .copied()
            .find(|(p, _)| *p == name)
            .ok_or_else(|| {
                let known: Vec<&str> = EMBEDDED.iter().map(|(p, _)| *p).collect();
                Failure::NoInput(format!(
                    "{}: no such embedded default (there are {PREFIX}{})",
                    path.display(),
                    known.join(&format!(", {PREFIX}"))
                ))
            }),
    )
}

/// An input's bytes and its manifest entry: the embedded default for `embedded:data/...`, else
/// the file at `path`.
pub fn read_bytes(path: &Path) -> Result<(Vec<u8>, InputFile), Failure> {
    if let Some(found) = embedded(path) {
        let (name, text) = found?;
        return Ok((
            text.as_bytes().to_vec(),
            InputFile::of_bytes(&format!("{PREFIX}{name}"), text.as_bytes()),
        ));
    }
    match std::fs::read(path) {
        Ok(bytes) => {
            let entry = InputFile::of_bytes(&guidance_run::portable_path(path), &bytes);
            Ok((bytes, entry))
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Err(Failure::NoInput(format!(
            "{}: no such file",
            path.display()
        ))),
        Err(e) => Err(Failure::Io(format!("{}: cannot read: {e}", path.display()))),
    }
}

/// Whether an input is, byte for byte, the embedded default `flag_default` names (the shipped
/// DBC given by any path is still the shipped DBC).
pub fn is_shipped(entry: &InputFile, flag_default: &str) -> bool {
    embedded(Path::new(flag_default))
        .and_then(Result::ok)
        .is_some_and(|(_, text)| InputFile::of_bytes("", text.as_bytes()).sha256 == entry.sha256)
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
    /// Folder to write `data/...` into: a new or empty folder, or one an earlier
    /// `guidance defaults` wrote (replaced whole, as every output is).
    #[arg(long)]
    pub out: std::path::PathBuf,
}

pub fn run(a: Args) -> anyhow::Result<i32> {
    let out = guidance_run::RunDirWriter::create(&a.out).map_err(crate::exit::output)?;
    for (name, text) in EMBEDDED {
        let target = out.path(name);
        if let Some(dir) = target.parent() {
            std::fs::create_dir_all(dir)
                .map_err(|e| guidance_run::RunDirError::io(dir, "cannot create directory", e))
                .map_err(crate::exit::output)?;
        }
        std::fs::write(&target, text.as_bytes())
            .map_err(|e| guidance_run::RunDirError::io(&out.shown(&target), "cannot write", e))
            .map_err(crate::exit::output)?;
    }
    let dir = out.commit().map_err(crate::exit::output)?;
    for (name, _) in EMBEDDED {
        eprintln!("{}", dir.join(name).display());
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
    fn the_embedded_default_is_read_by_its_name_and_a_path_only_from_disk() {
        let (text, entry) = read(Path::new(VEHICLE)).unwrap();
        assert_eq!(entry.path, "embedded:data/vehicle/tr08.toml");
        assert_eq!(entry.bytes as usize, text.len());
        assert!(matches!(
            read(Path::new("embedded:data/vehicle/nope.toml")),
            Err(Failure::NoInput(_))
        ));
        assert!(matches!(
            read(Path::new("/no/such/vehicle.toml")),
            Err(Failure::NoInput(_))
        ));
        // A plain relative path is a file where the command runs, never the embedded copy.
        let d = tempfile::tempdir().unwrap();
        let edited = d.path().join("data/vehicle/tr08.toml");
        std::fs::create_dir_all(edited.parent().unwrap()).unwrap();
        std::fs::write(&edited, "edited").unwrap();
        let (text, entry) = read(&edited).unwrap();
        assert_eq!(
            (text.as_str(), entry.path),
            ("edited", edited.display().to_string())
        );
    }

    #[test]
    fn the_shipped_dbc_is_known_by_its_bytes() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR"));
        let (_, by_path) = read_bytes(&root.join("data/can/guidance.dbc")).unwrap();
        assert!(is_shipped(&by_path, DBC));
        let (_, embedded) = read_bytes(Path::new(DBC)).unwrap();
        assert!(is_shipped(&embedded, DBC));
        let (_, other) = read_bytes(&root.join("data/vehicle/tr08.toml")).unwrap();
        assert!(!is_shipped(&other, DBC));
    }
}

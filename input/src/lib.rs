//! One error type for every input file a user hands guidance (vehicle, line, DBC, unit map,
//! profile, truth): it names the file, and the line where the fault is known, so each reader
//! reports bad input the same way.

use std::path::Path;

#[derive(Debug, thiserror::Error)]
pub enum FileError {
    /// The file could not be read.
    #[error("{path}: cannot read: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    /// A fault at a line of the file (1-based).
    #[error("{path}:{line}: {message}")]
    At {
        path: String,
        line: usize,
        message: String,
    },
    /// A fault of the file as a whole, or one whose message says where.
    #[error("{path}: {message}")]
    Invalid { path: String, message: String },
}

impl FileError {
    pub fn invalid(path: impl std::fmt::Display, message: impl Into<String>) -> Self {
        FileError::Invalid {
            path: path.to_string(),
            message: message.into(),
        }
    }

    /// A fault at byte `offset` of `text`, reported by its line.
    pub fn at_offset(
        path: impl std::fmt::Display,
        text: &str,
        offset: usize,
        message: impl Into<String>,
    ) -> Self {
        FileError::At {
            path: path.to_string(),
            line: line_of(text, offset),
            message: message.into(),
        }
    }

    /// Whether the file is simply not there (exit 66 rather than 65).
    pub fn is_not_found(&self) -> bool {
        matches!(self, FileError::Io { source, .. } if source.kind() == std::io::ErrorKind::NotFound)
    }
}

/// The 1-based line holding byte `offset` of `text`.
pub fn line_of(text: &str, offset: usize) -> usize {
    text.as_bytes()[..offset.min(text.len())]
        .iter()
        .filter(|&&b| b == b'\n')
        .count()
        + 1
}

/// The whole file as text.
pub fn read_text(path: &Path) -> Result<String, FileError> {
    std::fs::read_to_string(path).map_err(|source| FileError::Io {
        path: path.display().to_string(),
        source,
    })
}

/// `text` as TOML of type `T`; the error keeps toml's own message, which gives line and column
/// and shows the line.
pub fn parse_toml<T: serde::de::DeserializeOwned>(text: &str, path: &str) -> Result<T, FileError> {
    toml::from_str(text).map_err(|e| FileError::invalid(path, e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lines_are_counted_from_one_at_the_offset() {
        let text = "a = 1\nb = 2\n\nc = x\n";
        assert_eq!(line_of(text, 0), 1);
        assert_eq!(line_of(text, 6), 2);
        assert_eq!(line_of(text, text.find('x').unwrap()), 4);
        assert_eq!(line_of(text, 10_000), 5);
        let e = FileError::at_offset("units.toml", text, 14, "bad value");
        assert_eq!(e.to_string(), "units.toml:4: bad value");
    }

    #[test]
    fn a_missing_file_is_named_and_told_apart() {
        let e = read_text(Path::new("/no/such/vehicle.toml")).unwrap_err();
        assert!(e.is_not_found());
        assert!(
            e.to_string()
                .starts_with("/no/such/vehicle.toml: cannot read"),
            "{e}"
        );
    }

    #[test]
    fn a_toml_error_keeps_its_line_and_column() {
        #[derive(serde::Deserialize, Debug)]
        #[allow(dead_code)]
        struct T {
            a: f64,
        }
        let e = parse_toml::<T>("\na = \"x\"\n", "t.toml").unwrap_err();
        let s = e.to_string();
        assert!(s.starts_with("t.toml: ") && s.contains("line 2"), "{s}");
    }
}

//! Atomic run-directory creation: everything is written under `.NAME.partial-PID` beside the
//! target and renamed into place only when complete, so a reader never sees half a run.

use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum RunDirError {
    #[error("{path}: {action}: {source}")]
    Io {
        path: String,
        action: &'static str,
        source: std::io::Error,
    },
    #[error("{path}: {message}")]
    Parquet { path: String, message: String },
    #[error("{path}: {message}")]
    Schema { path: String, message: String },
}

impl RunDirError {
    pub fn io(path: &Path, action: &'static str, source: std::io::Error) -> Self {
        RunDirError::Io {
            path: path.display().to_string(),
            action,
            source,
        }
    }
}

pub struct RunDirWriter {
    target: PathBuf,
    partial: PathBuf,
    committed: bool,
}

impl RunDirWriter {
    /// Starts a run directory at `target`; an existing run there is replaced on commit.
    pub fn create(target: &Path) -> Result<Self, RunDirError> {
        let parent = match target.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => PathBuf::from("."),
        };
        std::fs::create_dir_all(&parent)
            .map_err(|e| RunDirError::io(&parent, "cannot create directory", e))?;
        let name = target
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| "run".into());
        let partial = parent.join(format!(".{name}.partial-{}", std::process::id()));
        if partial.exists() {
            std::fs::remove_dir_all(&partial)
                .map_err(|e| RunDirError::io(&partial, "cannot remove stale partial run", e))?;
        }
        std::fs::create_dir(&partial)
            .map_err(|e| RunDirError::io(&partial, "cannot create run directory", e))?;
        Ok(RunDirWriter {
            target: target.to_path_buf(),
            partial,
            committed: false,
        })
    }

    /// Where files go until [`commit`](Self::commit).
    pub fn path(&self, file: &str) -> PathBuf {
        self.partial.join(file)
    }

    pub fn target(&self) -> &Path {
        &self.target
    }

    pub fn commit(mut self) -> Result<PathBuf, RunDirError> {
        if self.target.exists() {
            std::fs::remove_dir_all(&self.target)
                .map_err(|e| RunDirError::io(&self.target, "cannot replace existing run", e))?;
        }
        std::fs::rename(&self.partial, &self.target)
            .map_err(|e| RunDirError::io(&self.target, "cannot move run into place", e))?;
        self.committed = true;
        Ok(self.target.clone())
    }
}

impl Drop for RunDirWriter {
    fn drop(&mut self) {
        if !self.committed {
            let _ = std::fs::remove_dir_all(&self.partial);
        }
    }
}

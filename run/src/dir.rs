//! Safe output: everything is written under `.NAME.partial-PID` beside the target and swapped
//! into place only when complete, so a reader never sees half an output; an existing target is
//! replaced only when guidance wrote it, and the swap loses neither the old nor the new output
//! whenever the process is killed.

use std::path::{Path, PathBuf};

/// The file every directory guidance writes carries, so a later `--out` knows it may replace it.
pub const MARKER: &str = ".guidance-output";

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
    /// The target exists and is not something guidance may replace (a usage error).
    #[error("{path}: not replaced: {reason}; choose another --out, or move it away yourself")]
    Refused { path: String, reason: String },
}

impl RunDirError {
    pub fn io(path: &Path, action: &'static str, source: std::io::Error) -> Self {
        RunDirError::Io {
            path: path.display().to_string(),
            action,
            source,
        }
    }

    fn refused(path: &Path, reason: impl Into<String>) -> Self {
        RunDirError::Refused {
            path: path.display().to_string(),
            reason: reason.into(),
        }
    }
}

/// A directory output being written: files go to [`path`](Self::path) until
/// [`commit`](Self::commit) swaps the whole directory into place; dropped uncommitted, it is
/// removed and the target is left as it was.
pub struct RunDirWriter {
    target: PathBuf,
    partial: PathBuf,
    committed: bool,
    /// Written in place, as it grows ([`live`](Self::live)).
    live: bool,
}

impl RunDirWriter {
    /// Starts an output directory at `target`. Refused at once when `target` exists and is not
    /// a guidance output, so a user is not kept waiting for a refusal.
    pub fn create(target: &Path) -> Result<Self, RunDirError> {
        check_replaceable(target)?;
        let (parent, name) = split(target);
        std::fs::create_dir_all(&parent)
            .map_err(|e| RunDirError::io(&parent, "cannot create directory", e))?;
        sweep_leftovers(&parent);
        let partial = parent.join(format!(".{name}.partial-{}", std::process::id()));
        if partial.exists() {
            // Ours by PID: left by an earlier writer in this process, or a dead one's (PID reuse).
            std::fs::remove_dir_all(&partial)
                .map_err(|e| RunDirError::io(&partial, "cannot remove stale partial output", e))?;
        }
        std::fs::create_dir(&partial)
            .map_err(|e| RunDirError::io(&partial, "cannot create output directory", e))?;
        let marker = partial.join(MARKER);
        std::fs::write(&marker, marker_text())
            .map_err(|e| RunDirError::io(&marker, "cannot write", e))?;
        Ok(RunDirWriter {
            target: target.to_path_buf(),
            partial,
            committed: false,
            live: false,
        })
    }

    /// A directory output read while it is written (`guidance watch`): an empty directory with
    /// the marker is swapped in at once (replacing, as [`create`](Self::create) would, only a
    /// guidance output), and files are then written into the target itself; the manifest is
    /// replaced by rename. [`commit`](Self::commit) has nothing left to move.
    pub fn live(target: &Path) -> Result<Self, RunDirError> {
        let empty = RunDirWriter::create(target)?;
        let target = empty.commit()?;
        Ok(RunDirWriter {
            partial: target.clone(),
            target,
            committed: true,
            live: true,
        })
    }

    /// Where files go until [`commit`](Self::commit).
    pub fn path(&self, file: &str) -> PathBuf {
        self.partial.join(file)
    }

    /// Writes the run's `manifest.json`.
    pub fn write_manifest(&self, m: &crate::Manifest) -> Result<(), RunDirError> {
        let path = self.path(crate::files::MANIFEST);
        if self.live {
            // Readers of a live directory see the old manifest or the new one, whole.
            let tmp = self.path(&format!(".manifest.json.live-{}", std::process::id()));
            m.write(&tmp)
                .map_err(|e| RunDirError::io(&tmp, "cannot write manifest", e))?;
            return std::fs::rename(&tmp, &path)
                .map_err(|e| RunDirError::io(&path, "cannot write manifest", e));
        }
        m.write(&path)
            .map_err(|e| RunDirError::io(&path, "cannot write manifest", e))
    }

    /// The directory being written (beside the target, under a temporary name).
    pub fn partial(&self) -> &Path {
        &self.partial
    }

    pub fn target(&self) -> &Path {
        &self.target
    }

    /// `p` as it will be named once committed: a path under the partial directory is shown
    /// under the target, so manifests and reports name the final place, not a temporary one.
    pub fn shown(&self, p: &Path) -> PathBuf {
        match p.strip_prefix(&self.partial) {
            Ok(rest) if rest.as_os_str().is_empty() => self.target.clone(),
            Ok(rest) => self.target.join(rest),
            Err(_) => p.to_path_buf(),
        }
    }

    /// Swaps the finished directory into place. The old output, if any, is exchanged with the
    /// new in one step and removed after, so a kill at any point leaves one whole output under
    /// the target name (the next run into the same parent removes the leftover).
    pub fn commit(mut self) -> Result<PathBuf, RunDirError> {
        if self.live {
            return Ok(self.target.clone());
        }
        // Two runs into one target may race: whoever installs second replaces the first
        // (a guidance output) whole; retried a few times in case the target comes and goes.
        for _ in 0..8 {
            check_replaceable(&self.target)?;
            match install(&self.partial, &self.target)? {
                Installed::New => {}
                Installed::Exchanged => {
                    // The partial name now holds the old output.
                    std::fs::remove_dir_all(&self.partial).map_err(|e| {
                        RunDirError::io(&self.partial, "cannot remove the replaced output", e)
                    })?;
                }
                Installed::Retry => continue,
            }
            self.committed = true;
            return Ok(self.target.clone());
        }
        Err(RunDirError::io(
            &self.target,
            "cannot move output into place",
            std::io::Error::other("the target kept changing under another writer"),
        ))
    }
}

impl Drop for RunDirWriter {
    fn drop(&mut self) {
        if !self.committed {
            let _ = std::fs::remove_dir_all(&self.partial);
        }
    }
}

/// Whether a single output file may be written at `target`: absent, empty, or a file that
/// `written_by_guidance` recognises (its format's signature, or a sidecar guidance wrote with
/// it). A directory, a link or a user's file is refused, as a user's folder is.
pub fn check_file_replaceable(
    target: &Path,
    written_by_guidance: impl FnOnce(&Path) -> bool,
) -> Result<(), RunDirError> {
    let Some(meta) = existing(target)? else {
        return Ok(());
    };
    if meta.is_dir() {
        return Err(RunDirError::refused(
            target,
            "it is a directory, and the output is a file",
        ));
    }
    if meta.len() == 0 || written_by_guidance(target) {
        return Ok(());
    }
    Err(RunDirError::refused(
        target,
        format!(
            "it is a file of {} bytes that guidance did not write",
            meta.len()
        ),
    ))
}

/// Writes one output file under a temporary name beside `target` and renames it into place
/// when `write` has finished and the data is flushed; on any error the target is untouched.
/// An existing `target` is replaced only as [`check_file_replaceable`] allows.
pub fn write_file_atomically<E>(
    target: &Path,
    written_by_guidance: impl FnOnce(&Path) -> bool,
    write: impl FnOnce(&mut std::io::BufWriter<std::fs::File>) -> Result<(), E>,
) -> Result<(), E>
where
    E: From<RunDirError>,
{
    check_file_replaceable(target, written_by_guidance)?;
    let (parent, name) = split(target);
    std::fs::create_dir_all(&parent)
        .map_err(|e| RunDirError::io(&parent, "cannot create directory", e))?;
    let tmp = parent.join(format!(".{name}.partial-{}", std::process::id()));
    let file =
        std::fs::File::create(&tmp).map_err(|e| RunDirError::io(&tmp, "cannot create", e))?;
    let mut w = std::io::BufWriter::new(file);
    let done = write(&mut w).and_then(|()| {
        let file = w
            .into_inner()
            .map_err(|e| RunDirError::io(&tmp, "cannot write", e.into_error()))?;
        file.sync_all()
            .map_err(|e| RunDirError::io(&tmp, "cannot write", e))?;
        std::fs::rename(&tmp, target)
            .map_err(|e| RunDirError::io(target, "cannot move output into place", e).into())
    });
    if done.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    done
}

/// A JSON file guidance wrote: an object whose `tool` is guidance.
pub fn is_guidance_json(path: &Path) -> bool {
    std::fs::read(path)
        .ok()
        .and_then(|b| serde_json::from_slice::<serde_json::Value>(&b).ok())
        .is_some_and(|v| v.get("tool").and_then(|t| t.as_str()) == Some("guidance"))
}

fn marker_text() -> String {
    format!(
        "written by guidance {}; a later --out may replace this directory\n",
        env!("CARGO_PKG_VERSION")
    )
}

fn split(target: &Path) -> (PathBuf, String) {
    let parent = match target.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let name = target
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "output".into());
    (parent, name)
}

/// What is at `target`: nothing (`None`), or what is there; a symbolic link is refused, since
/// replacing it would write through it.
fn existing(target: &Path) -> Result<Option<std::fs::Metadata>, RunDirError> {
    match std::fs::symlink_metadata(target) {
        Ok(m) if m.file_type().is_symlink() => {
            Err(RunDirError::refused(target, "it is a symbolic link"))
        }
        Ok(m) => Ok(Some(m)),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(RunDirError::io(target, "cannot inspect", e)),
    }
}

/// Whether `target` may be written: absent, an empty directory, or a directory guidance wrote.
/// Never the root, the home folder, or a folder holding the working directory.
pub fn check_replaceable(target: &Path) -> Result<(), RunDirError> {
    let Some(meta) = existing(target)? else {
        return Ok(());
    };
    if !meta.is_dir() {
        return Err(RunDirError::refused(
            target,
            "it is a file, and the output is a directory",
        ));
    }
    let real =
        std::fs::canonicalize(target).map_err(|e| RunDirError::io(target, "cannot inspect", e))?;
    if real.parent().is_none() {
        return Err(RunDirError::refused(target, "it is the root folder"));
    }
    let home = std::env::var_os("HOME").and_then(|h| std::fs::canonicalize(h).ok());
    if home.as_deref() == Some(real.as_path()) {
        return Err(RunDirError::refused(target, "it is the home folder"));
    }
    if let Ok(cwd) = std::env::current_dir().and_then(std::fs::canonicalize) {
        if cwd.starts_with(&real) {
            return Err(RunDirError::refused(
                target,
                "it holds the working directory",
            ));
        }
    }
    if is_guidance_output(target) {
        return Ok(());
    }
    let mut names: Vec<String> = std::fs::read_dir(target)
        .map_err(|e| RunDirError::io(target, "cannot list", e))?
        .filter_map(|e| e.ok().map(|e| e.file_name().to_string_lossy().into_owned()))
        .collect();
    if names.is_empty() {
        return Ok(());
    }
    names.sort();
    let shown: Vec<&str> = names.iter().take(3).map(String::as_str).collect();
    Err(RunDirError::refused(
        target,
        format!(
            "it is a folder of {} entr{} ({}{}) that guidance did not write (no {MARKER} in it)",
            names.len(),
            if names.len() == 1 { "y" } else { "ies" },
            shown.join(", "),
            if names.len() > 3 { ", ..." } else { "" }
        ),
    ))
}

/// Refuses a `target` that holds one of the command's inputs: replacing it would delete them.
pub fn check_holds_no_input(target: &Path, inputs: &[&Path]) -> Result<(), RunDirError> {
    let Ok(real) = std::fs::canonicalize(target) else {
        return Ok(());
    };
    for i in inputs {
        if let Ok(ri) = std::fs::canonicalize(i) {
            if ri.starts_with(&real) {
                return Err(RunDirError::refused(
                    target,
                    format!("it holds the input {}", i.display()),
                ));
            }
        }
    }
    Ok(())
}

/// A directory guidance wrote: it carries the marker, or (outputs from before the marker) a
/// `manifest.json` or `summary.json` whose `tool` is guidance.
pub fn is_guidance_output(dir: &Path) -> bool {
    if dir.join(MARKER).is_file() {
        return true;
    }
    ["manifest.json", "summary.json"]
        .iter()
        .any(|f| is_guidance_json(&dir.join(f)))
}

#[cfg_attr(not(any(target_os = "linux", target_os = "macos")), allow(dead_code))]
enum Installed {
    /// The target did not exist; the new output is in place.
    New,
    /// The target existed; old and new traded names (the partial name holds the old).
    Exchanged,
    /// The target appeared or vanished meanwhile: check and try again.
    Retry,
}

/// The system's one-call renames: (exclusive, exchange) flags and the errors that mean the
/// filesystem has no such flags.
#[cfg(target_os = "linux")]
const SWAP: (libc::c_uint, libc::c_uint, [i32; 2]) = (
    libc::RENAME_NOREPLACE,
    libc::RENAME_EXCHANGE,
    [libc::EINVAL, libc::ENOSYS],
);
#[cfg(target_os = "macos")]
const SWAP: (libc::c_uint, libc::c_uint, [i32; 2]) = (
    libc::RENAME_EXCL,
    libc::RENAME_SWAP,
    [libc::ENOTSUP, libc::EINVAL],
);

/// `from` renamed to `to` with `flags`: `renameat2` on Linux, `renamex_np` on macOS.
#[cfg(any(target_os = "linux", target_os = "macos"))]
fn rename_with(
    from: &std::ffi::CStr,
    to: &std::ffi::CStr,
    flags: libc::c_uint,
) -> std::io::Result<()> {
    // SAFETY: both paths are valid NUL-terminated strings that outlive the call.
    #[cfg(target_os = "linux")]
    let r = unsafe {
        libc::renameat2(
            libc::AT_FDCWD,
            from.as_ptr(),
            libc::AT_FDCWD,
            to.as_ptr(),
            flags,
        )
    };
    // SAFETY: as above.
    #[cfg(target_os = "macos")]
    let r = unsafe { libc::renamex_np(from.as_ptr(), to.as_ptr(), flags) };
    if r == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
}

/// Linux and macOS: an exclusive rename where the target is absent, else one call that trades
/// the two names (`RENAME_EXCHANGE`, `RENAME_SWAP`); on a filesystem without those flags, the
/// three-step swap.
#[cfg(any(target_os = "linux", target_os = "macos"))]
fn install(partial: &Path, target: &Path) -> Result<Installed, RunDirError> {
    use std::os::unix::ffi::OsStrExt;
    let c = |p: &Path| std::ffi::CString::new(p.as_os_str().as_bytes()).expect("no NUL in paths");
    let (from, to) = (c(partial), c(target));
    let (exclusive, exchange, unsupported) = SWAP;
    match rename_with(&from, &to, exclusive) {
        Ok(()) => return Ok(Installed::New),
        Err(e) if e.raw_os_error() == Some(libc::EEXIST) => {}
        Err(e) if e.raw_os_error().is_some_and(|c| unsupported.contains(&c)) => {
            return install_by_renames(partial, target);
        }
        Err(e) => return Err(RunDirError::io(target, "cannot move output into place", e)),
    }
    match rename_with(&from, &to, exchange) {
        Ok(()) => Ok(Installed::Exchanged),
        Err(e) if e.raw_os_error() == Some(libc::ENOENT) => Ok(Installed::Retry),
        Err(e) => Err(RunDirError::io(target, "cannot move output into place", e)),
    }
}

/// Elsewhere (Windows): no call exchanges two directories, so the old output is moved aside
/// first; a kill between the renames leaves it aside, and the next run puts it back.
#[cfg(not(any(target_os = "linux", target_os = "macos")))]
fn install(partial: &Path, target: &Path) -> Result<Installed, RunDirError> {
    install_by_renames(partial, target)
}

/// Old aside (`.NAME.old-PID`), new in, old removed: a kill between the renames leaves the old
/// output aside, and the next run into the parent puts it back.
fn install_by_renames(partial: &Path, target: &Path) -> Result<Installed, RunDirError> {
    let (parent, name) = split(target);
    let aside = parent.join(format!(".{name}.old-{}", std::process::id()));
    let had_old = match std::fs::rename(target, &aside) {
        Ok(()) => true,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => false,
        Err(e) => {
            return Err(RunDirError::io(
                target,
                "cannot move the old output aside",
                e,
            ))
        }
    };
    if let Err(e) = std::fs::rename(partial, target) {
        if had_old {
            let _ = std::fs::rename(&aside, target);
        }
        return Err(RunDirError::io(target, "cannot move output into place", e));
    }
    if had_old {
        std::fs::remove_dir_all(&aside)
            .map_err(|e| RunDirError::io(&aside, "cannot remove the replaced output", e))?;
    }
    Ok(Installed::New)
}

/// Removes the `.NAME.partial-PID` leftovers of dead processes in `parent` (a kill mid-run or
/// mid-swap), and puts back an old output left aside (`.NAME.old-PID`) whose target is missing.
/// Only folders that carry the marker, or are empty, are touched.
fn sweep_leftovers(parent: &Path) {
    let Ok(entries) = std::fs::read_dir(parent) else {
        return;
    };
    for e in entries.flatten() {
        let file_name = e.file_name();
        let Some(n) = file_name.to_str() else {
            continue;
        };
        let Some(rest) = n.strip_prefix('.') else {
            continue;
        };
        let (name, kind, pid) = match leftover_parts(rest) {
            Some(p) => p,
            None => continue,
        };
        if pid == std::process::id() || process_alive(pid) {
            continue;
        }
        let path = e.path();
        let ours = path.join(MARKER).is_file()
            || std::fs::read_dir(&path).is_ok_and(|mut d| d.next().is_none());
        if !ours {
            // A partial single file of ours carries no marker: a plain file is ours by name.
            if path.is_file() && kind == "partial" {
                let _ = std::fs::remove_file(&path);
            }
            continue;
        }
        let target = parent.join(name);
        if kind == "old" && !target.exists() {
            let _ = std::fs::rename(&path, &target);
        } else {
            let _ = std::fs::remove_dir_all(&path);
        }
    }
}

/// `NAME.partial-PID` or `NAME.old-PID` (the leading dot taken off) into its parts.
fn leftover_parts(rest: &str) -> Option<(&str, &'static str, u32)> {
    for kind in ["partial", "old"] {
        let sep = format!(".{kind}-");
        if let Some(at) = rest.rfind(&sep) {
            let pid = rest[at + sep.len()..].parse().ok()?;
            return Some((&rest[..at], kind, pid));
        }
    }
    None
}

fn process_alive(pid: u32) -> bool {
    #[cfg(unix)]
    {
        // SAFETY: signal 0 only checks that the process exists.
        let r = unsafe { libc::kill(pid as libc::pid_t, 0) };
        r == 0 || std::io::Error::last_os_error().raw_os_error() == Some(libc::EPERM)
    }
    #[cfg(windows)]
    {
        use windows_sys::Win32::Foundation::{CloseHandle, STILL_ACTIVE};
        use windows_sys::Win32::System::Threading::{
            GetExitCodeProcess, OpenProcess, PROCESS_QUERY_LIMITED_INFORMATION,
        };
        // SAFETY: the handle is checked before use and closed once.
        unsafe {
            let h = OpenProcess(PROCESS_QUERY_LIMITED_INFORMATION, 0, pid);
            if h.is_null() {
                // No such process, or one we may not ask about (then it is alive).
                return std::io::Error::last_os_error().raw_os_error() == Some(5);
            }
            let mut code = 0u32;
            let ok = GetExitCodeProcess(h, &mut code) != 0;
            CloseHandle(h);
            !ok || code == STILL_ACTIVE as u32
        }
    }
    #[cfg(not(any(unix, windows)))]
    {
        let _ = pid;
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    fn tree(dir: &Path) -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    }

    #[test]
    fn a_folder_guidance_did_not_write_is_refused_and_kept() {
        let d = tempfile::tempdir().unwrap();
        let user = d.path().join("tests");
        std::fs::create_dir(&user).unwrap();
        std::fs::write(user.join("notes.txt"), "mine").unwrap();
        let e = RunDirWriter::create(&user).err().expect("refused");
        let msg = e.to_string();
        assert!(matches!(e, RunDirError::Refused { .. }), "{msg}");
        assert!(
            msg.contains("notes.txt") && msg.contains("did not write"),
            "{msg}"
        );
        assert_eq!(
            std::fs::read_to_string(user.join("notes.txt")).unwrap(),
            "mine"
        );
        // Nothing left beside it either.
        assert_eq!(tree(d.path()), vec!["tests"]);
    }

    #[test]
    fn a_plain_file_the_root_and_home_are_refused() {
        let d = tempfile::tempdir().unwrap();
        let f = d.path().join("out");
        std::fs::write(&f, "x").unwrap();
        assert!(matches!(
            RunDirWriter::create(&f),
            Err(RunDirError::Refused { .. })
        ));
        assert_eq!(std::fs::read_to_string(&f).unwrap(), "x");
        assert!(matches!(
            check_replaceable(Path::new("/")),
            Err(RunDirError::Refused { .. })
        ));
        if let Some(home) = std::env::var_os("HOME") {
            if Path::new(&home).is_dir() {
                let e = check_replaceable(Path::new(&home)).unwrap_err();
                assert!(
                    e.to_string().contains("home folder")
                        || e.to_string().contains("working directory"),
                    "{e}"
                );
            }
        }
        let cwd = std::env::current_dir().unwrap();
        assert!(matches!(
            check_replaceable(&cwd),
            Err(RunDirError::Refused { .. })
        ));
        assert!(matches!(
            check_replaceable(Path::new(".")),
            Err(RunDirError::Refused { .. })
        ));
    }

    #[test]
    fn a_guidance_output_is_replaced_whole_and_an_empty_folder_is_used() {
        let d = tempfile::tempdir().unwrap();
        let t = d.path().join("run");
        std::fs::create_dir(&t).unwrap();
        for content in ["first", "second"] {
            let w = RunDirWriter::create(&t).unwrap();
            std::fs::write(w.path("a.txt"), content).unwrap();
            if content == "first" {
                std::fs::write(w.path("only-first.txt"), "x").unwrap();
            }
            assert_eq!(w.commit().unwrap(), t);
            assert_eq!(std::fs::read_to_string(t.join("a.txt")).unwrap(), content);
        }
        assert!(
            !t.join("only-first.txt").exists(),
            "the old output is gone whole"
        );
        assert_eq!(tree(&t), vec![MARKER, "a.txt"]);
        assert_eq!(tree(d.path()), vec!["run"], "no partial or old folder left");
    }

    #[test]
    fn an_output_from_before_the_marker_is_recognised_by_its_manifest() {
        let d = tempfile::tempdir().unwrap();
        let t = d.path().join("run");
        std::fs::create_dir(&t).unwrap();
        std::fs::write(
            t.join("manifest.json"),
            r#"{"tool": "guidance", "kind": "measured"}"#,
        )
        .unwrap();
        assert!(check_replaceable(&t).is_ok());
        std::fs::write(t.join("manifest.json"), r#"{"tool": "other"}"#).unwrap();
        assert!(check_replaceable(&t).is_err());
    }

    #[test]
    fn dropped_uncommitted_leaves_the_old_output() {
        let d = tempfile::tempdir().unwrap();
        let t = d.path().join("run");
        let w = RunDirWriter::create(&t).unwrap();
        std::fs::write(w.path("a.txt"), "old").unwrap();
        w.commit().unwrap();
        let w = RunDirWriter::create(&t).unwrap();
        std::fs::write(w.path("a.txt"), "new").unwrap();
        drop(w);
        assert_eq!(std::fs::read_to_string(t.join("a.txt")).unwrap(), "old");
        assert_eq!(tree(d.path()), vec!["run"]);
    }

    #[test]
    fn leftovers_of_dead_processes_are_swept_and_an_old_output_put_back() {
        let d = tempfile::tempdir().unwrap();
        // A PID that is not running: beyond the kernel's pid_max (at most 2^22).
        let dead = 4_194_305u32;
        let partial = d.path().join(format!(".a.partial-{dead}"));
        std::fs::create_dir(&partial).unwrap();
        std::fs::write(partial.join(MARKER), "x").unwrap();
        let old = d.path().join(format!(".b.old-{dead}"));
        std::fs::create_dir(&old).unwrap();
        std::fs::write(old.join(MARKER), "x").unwrap();
        std::fs::write(old.join("kept.txt"), "old run").unwrap();
        // Not ours (no marker, not empty): left alone.
        let foreign = d.path().join(format!(".c.partial-{dead}"));
        std::fs::create_dir(&foreign).unwrap();
        std::fs::write(foreign.join("x"), "y").unwrap();
        // A live process's partial (this test's own PID): left alone.
        let live = d.path().join(format!(".d.partial-{}", std::process::id()));
        std::fs::create_dir(&live).unwrap();
        let w = RunDirWriter::create(&d.path().join("e")).unwrap();
        drop(w);
        assert!(!partial.exists());
        assert_eq!(
            std::fs::read_to_string(d.path().join("b/kept.txt")).unwrap(),
            "old run"
        );
        assert!(foreign.exists() && live.exists());
    }

    #[test]
    fn a_target_holding_an_input_is_refused() {
        let d = tempfile::tempdir().unwrap();
        let t = d.path().join("v");
        std::fs::create_dir_all(t.join("measured")).unwrap();
        std::fs::write(t.join(MARKER), "x").unwrap();
        let e = check_holds_no_input(&t, &[&t.join("measured")]).unwrap_err();
        assert!(e.to_string().contains("holds the input"), "{e}");
        assert!(check_holds_no_input(&t, &[d.path()]).is_ok());
        assert!(check_holds_no_input(&d.path().join("absent"), &[&t]).is_ok());
    }

    #[test]
    fn shown_maps_the_partial_to_the_target() {
        let d = tempfile::tempdir().unwrap();
        let t = d.path().join("v");
        let w = RunDirWriter::create(&t).unwrap();
        assert_eq!(w.shown(&w.partial().join("measured")), t.join("measured"));
        assert_eq!(w.shown(w.partial()), t);
        assert_eq!(w.shown(Path::new("/x/y")), PathBuf::from("/x/y"));
    }

    #[test]
    fn a_single_file_is_written_whole_or_not_at_all() {
        let d = tempfile::tempdir().unwrap();
        let f = d.path().join("x.log");
        std::fs::write(&f, "old").unwrap();
        let ours = |_: &Path| true;
        let r: Result<(), RunDirError> = write_file_atomically(&f, ours, |w| {
            w.write_all(b"half").unwrap();
            Err(RunDirError::io(
                &f,
                "cannot write",
                std::io::Error::other("disk full"),
            ))
        });
        assert!(r.is_err());
        assert_eq!(std::fs::read_to_string(&f).unwrap(), "old");
        write_file_atomically::<RunDirError>(&f, ours, |w| {
            w.write_all(b"new").map_err(|e| RunDirError::io(&f, "w", e))
        })
        .unwrap();
        assert_eq!(std::fs::read_to_string(&f).unwrap(), "new");
        assert_eq!(tree(d.path()), vec!["x.log"]);
        assert!(matches!(
            write_file_atomically::<RunDirError>(d.path(), ours, |_| Ok(())),
            Err(RunDirError::Refused { .. })
        ));
    }

    #[test]
    fn a_users_file_is_refused_and_kept_and_an_empty_one_used() {
        let d = tempfile::tempdir().unwrap();
        let f = d.path().join("precious.txt");
        std::fs::write(&f, "mine").unwrap();
        let mut asked = false;
        let r = write_file_atomically::<RunDirError>(
            &f,
            |p| {
                asked = p == f.as_path();
                false
            },
            |w| w.write_all(b"new").map_err(|e| RunDirError::io(&f, "w", e)),
        );
        assert!(asked, "the recogniser is asked about the target");
        let e = r.unwrap_err();
        assert!(matches!(e, RunDirError::Refused { .. }), "{e}");
        assert!(
            e.to_string()
                .contains("4 bytes that guidance did not write"),
            "{e}"
        );
        assert_eq!(std::fs::read_to_string(&f).unwrap(), "mine");
        assert_eq!(tree(d.path()), vec!["precious.txt"]);
        std::fs::write(&f, "").unwrap();
        write_file_atomically::<RunDirError>(
            &f,
            |_| false,
            |w| w.write_all(b"new").map_err(|e| RunDirError::io(&f, "w", e)),
        )
        .unwrap();
        assert_eq!(std::fs::read_to_string(&f).unwrap(), "new");
        #[cfg(unix)]
        {
            let link = d.path().join("link");
            std::os::unix::fs::symlink(&f, &link).unwrap();
            assert!(matches!(
                check_file_replaceable(&link, |_| true),
                Err(RunDirError::Refused { .. })
            ));
        }
        let json = d.path().join("x.json");
        std::fs::write(&json, r#"{"tool":"guidance"}"#).unwrap();
        assert!(is_guidance_json(&json));
        std::fs::write(&json, r#"{"tool":"other"}"#).unwrap();
        assert!(!is_guidance_json(&json));
    }
}

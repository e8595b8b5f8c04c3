//! End-to-end tests of the `guidance` command, one binary of modules (links once).

mod bad_input;
mod campaign_cli;
mod docs;
mod identification;
mod ingest_cli;
mod junit_cli;
mod output_safety;
// The README's examples are sh: run where a POSIX shell is.
#[cfg(unix)]
mod readme;
mod report_browser;
mod risk_cli;
mod simulate_cli;
mod synth_cli;
mod validate_cli;
mod watch_cli;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

pub fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

pub fn guidance(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_guidance"))
        .current_dir(repo())
        .args(args)
        .output()
        .expect("guidance runs")
}

pub fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// A run directory copied whole (its `signals` folder too), to be broken in a test.
pub fn copy_run(src: &Path, dst: &Path) {
    std::fs::create_dir_all(dst).unwrap();
    for e in std::fs::read_dir(src).unwrap() {
        let e = e.unwrap();
        if e.file_type().unwrap().is_dir() {
            copy_run(&e.path(), &dst.join(e.file_name()));
        } else {
            std::fs::copy(e.path(), dst.join(e.file_name())).unwrap();
        }
    }
}

pub fn write(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}

/// Runs `guidance ARGS`, expects exit `code` and every `texts` in stderr.
pub fn expect_failure(args: &[&str], code: i32, texts: &[&str]) {
    let o = guidance(args);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(code), "{args:?}: {err}");
    for t in texts {
        assert!(err.contains(t), "{args:?}: stderr lacks {t:?}: {err}");
    }
}

/// `guidance synth` with `profile` and the truth text `truth` into `DIR/NAME.log`.
pub fn synth_log(dir: &Path, name: &str, truth: &str, profile: &str, seed: u64) -> PathBuf {
    let t = write(dir, &format!("{name}.toml"), truth.as_bytes());
    let log = dir.join(format!("{name}.log"));
    let o = guidance(&[
        "synth",
        "--profile",
        profile,
        "--truth",
        t.to_str().unwrap(),
        "--seed",
        &seed.to_string(),
        "--quiet",
        "--out",
        log.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(0), "synth: {}", stderr(&o));
    log
}

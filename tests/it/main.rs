//! End-to-end tests of the `guidance` command, one binary of modules (links once).

mod ingest_cli;
mod simulate_cli;
mod synth_cli;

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

pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

pub fn write(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}

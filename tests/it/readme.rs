//! The README tells the truth: every command in its `sh` blocks runs as written, in order, in
//! one fresh folder that has the repository's `data/` and nothing else, with `guidance` on the
//! PATH (`cargo run --release --` stands for it). Benches, the test command and installs are
//! the only lines not run; each is named in `NOT_RUN`.

use crate::repo;
use std::process::Command;

/// Line prefixes the test does not run: the test command itself, installs, and the benches
/// (minutes each, and they print figures rather than pass or fail).
const NOT_RUN: [&str; 6] = [
    "cargo test",
    "cargo install",
    "cargo bench",
    "python3 scripts/bench_",
    "scripts/bench_",
    "fuzz/run.sh",
];

/// Every command of the README's `sh` blocks, continuation lines joined, comments kept out.
fn readme_commands(text: &str) -> Vec<String> {
    let mut commands = Vec::new();
    let mut in_sh = false;
    let mut pending = String::new();
    for line in text.lines() {
        if let Some(info) = line.strip_prefix("```") {
            in_sh = !in_sh && info.trim() == "sh";
            continue;
        }
        if !in_sh {
            continue;
        }
        let line = line.trim();
        if line.starts_with('#') || line.is_empty() {
            continue;
        }
        // A trailing comment starts at " # " (the examples quote no such text).
        let code = line.split(" # ").next().unwrap().trim_end();
        match code.strip_suffix('\\') {
            Some(head) => {
                pending.push_str(head.trim_end());
                pending.push(' ');
            }
            None => {
                pending.push_str(code);
                commands.push(std::mem::take(&mut pending));
            }
        }
    }
    commands
}

#[test]
fn the_readme_commands_are_found_as_a_reader_sees_them() {
    let text = "x\n```sh\n# a comment\nguidance a --out b   # trailing\nguidance c \\\n  --d e\n```\n```text\nguidance no\n```\n";
    assert_eq!(
        readme_commands(text),
        ["guidance a --out b", "guidance c --d e"]
    );
}

#[test]
fn every_readme_example_runs_as_written() {
    let text = std::fs::read_to_string(repo().join("README.md")).unwrap();
    let commands = readme_commands(&text);
    let dir = tempfile::tempdir().unwrap();
    std::os::unix::fs::symlink(repo().join("data"), dir.path().join("data")).unwrap();
    let bin = std::path::Path::new(env!("CARGO_BIN_EXE_guidance"));
    let path = format!(
        "{}:{}",
        bin.parent().unwrap().display(),
        std::env::var("PATH").unwrap_or_default()
    );
    let (mut ran, mut not_run) = (Vec::new(), Vec::new());
    for c in &commands {
        if NOT_RUN.iter().any(|p| c.starts_with(p)) {
            not_run.push(c.clone());
            continue;
        }
        let c = match c.strip_prefix("cargo run --release -- ") {
            Some(rest) => format!("guidance {rest}"),
            None => c.clone(),
        };
        let o = Command::new("bash")
            .args(["-euo", "pipefail", "-c", &c])
            .current_dir(dir.path())
            .env("PATH", &path)
            .output()
            .expect("bash runs");
        // Verdicts (pass, fail, watch, risk) are what the examples show; usage, input and I/O
        // errors (64-74) or a signal mean the README is wrong.
        let code = o.status.code();
        assert!(
            matches!(code, Some(0..=2)),
            "README command `{c}` exited {code:?}:\n{}",
            String::from_utf8_lossy(&o.stderr)
        );
        eprintln!("ran (exit {}): {c}", code.unwrap());
        ran.push(c);
    }
    // The main job and each subcommand's examples are among what ran.
    for sub in [
        "validate",
        "ingest",
        "simulate",
        "sweep",
        "synth",
        "risk",
        "export-mcap",
        "compare",
        "defaults",
        "score",
    ] {
        assert!(
            ran.iter()
                .any(|c| c.starts_with(&format!("guidance {sub} "))),
            "no README example of `guidance {sub}` ran: {ran:?}"
        );
    }
    assert!(
        not_run.iter().any(|c| c.starts_with("cargo test")),
        "the README gives the test command"
    );
}

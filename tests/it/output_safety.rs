//! `--out` never destroys what guidance did not write, and a killed or racing run never leaves
//! half an output under the target name.

use crate::{guidance, repo, stderr, write};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

const GOOD: &str = "(1700000000.000000) can0 100#E803C40900002000\n";

fn names(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

/// A user's folder: two files of their own.
fn users_folder(parent: &Path) -> PathBuf {
    let d = parent.join("tests");
    std::fs::create_dir(&d).unwrap();
    write(&d, "notes.txt", b"mine");
    write(&d, "results.csv", b"1,2,3\n");
    d
}

fn assert_untouched(d: &Path) {
    assert_eq!(names(d), vec!["notes.txt", "results.csv"]);
    assert_eq!(std::fs::read(d.join("notes.txt")).unwrap(), b"mine");
}

#[test]
fn every_writing_subcommand_refuses_a_users_folder() {
    let tmp = tempfile::tempdir().unwrap();
    let log = write(tmp.path(), "a.log", GOOD.as_bytes());
    let user = users_folder(tmp.path());
    let u = user.to_str().unwrap();
    let sample = repo().join("data/sample/fig20.log");
    // A real measured and simulated run for compare and risk to read.
    let run = tmp.path().join("run");
    let sim = tmp.path().join("sim");
    let o = guidance(&[
        "ingest",
        sample.to_str().unwrap(),
        "--out",
        run.to_str().unwrap(),
        "--quiet",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let o = guidance(&[
        "simulate",
        "--speed-kmh",
        "25",
        "--duration-s",
        "2",
        "--out",
        sim.to_str().unwrap(),
        "--quiet",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let (l, r, s) = (
        log.to_str().unwrap(),
        run.to_str().unwrap(),
        sim.to_str().unwrap(),
    );
    let cases: Vec<Vec<&str>> = vec![
        vec!["ingest", l, "--out", u],
        vec![
            "simulate",
            "--speed-kmh",
            "25",
            "--duration-s",
            "1",
            "--out",
            u,
        ],
        vec!["compare", r, s, "--out", u],
        vec!["validate", sample.to_str().unwrap(), "--out", u],
        vec!["risk", r, "--out", u],
        vec!["watch", "--follow", l, "--idle-exit-s", "0.3", "--out", u],
    ];
    for args in cases {
        let mut a = args.clone();
        a.push("--quiet");
        let o = guidance(&a);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(64), "{args:?}: {err}");
        assert!(
            err.contains("not replaced") && err.contains("notes.txt"),
            "{args:?}: {err}"
        );
        assert_untouched(&user);
    }
    // A single-file output onto a folder, and a folder output onto a file.
    let o = guidance(&["export-mcap", r, "--out", u]);
    assert_eq!(o.status.code(), Some(64), "{}", stderr(&o));
    assert_untouched(&user);
    let o = guidance(&[
        "ingest",
        l,
        "--out",
        user.join("notes.txt").to_str().unwrap(),
        "--quiet",
    ]);
    assert_eq!(o.status.code(), Some(64), "{}", stderr(&o));
    assert!(stderr(&o).contains("is a file"), "{}", stderr(&o));
    assert_untouched(&user);
    // The working directory and the root.
    for out in [".", "/"] {
        let o = guidance(&["ingest", l, "--out", out, "--quiet"]);
        assert_eq!(o.status.code(), Some(64), "{out}: {}", stderr(&o));
    }
    // Nothing was left beside the folder.
    assert!(
        names(tmp.path()).iter().all(|n| !n.starts_with('.')),
        "{:?}",
        names(tmp.path())
    );
}

/// A single output file replaces only what guidance wrote: a user's file of that name is
/// refused with exit 64 and kept, byte for byte; guidance's own earlier output is replaced.
#[test]
fn every_single_file_output_refuses_a_users_file_and_replaces_its_own() {
    let tmp = tempfile::tempdir().unwrap();
    let t = |n: &str| tmp.path().join(n);
    let precious = b"my notes, not a CAN log\n";
    let run = t("run");
    let o = guidance(&[
        "ingest",
        repo().join("data/sample/fig20.log").to_str().unwrap(),
        "--out",
        run.to_str().unwrap(),
        "--quiet",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let synth = |out: &Path, format: &str| {
        guidance(&[
            "synth",
            "--profile",
            "data/sample/fig20-profile.toml",
            "--truth",
            "data/sample/fig20-truth.toml",
            "--format",
            format,
            "--quiet",
            "--out",
            out.to_str().unwrap(),
        ])
    };
    let export = |out: &Path| {
        guidance(&[
            "export-mcap",
            run.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ])
    };
    let refused = |o: std::process::Output, file: &Path| {
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(64), "{}: {err}", file.display());
        assert!(
            err.contains("not replaced") && err.contains("guidance did not write"),
            "{err}"
        );
        assert_eq!(
            std::fs::read(file).unwrap(),
            precious,
            "{} kept",
            file.display()
        );
    };
    // synth onto a user's file, and onto a log whose truth beside it is the user's.
    std::fs::write(t("precious.txt"), precious).unwrap();
    refused(synth(&t("precious.txt"), "candump"), &t("precious.txt"));
    assert!(
        !t("precious.txt.truth.json").exists(),
        "nothing written beside it"
    );
    std::fs::write(t("theirs.log.truth.json"), precious).unwrap();
    refused(
        synth(&t("theirs.log"), "candump"),
        &t("theirs.log.truth.json"),
    );
    assert!(!t("theirs.log").exists());
    // export-mcap onto a user's file, and watch's --mcap.
    std::fs::write(t("precious.mcap"), precious).unwrap();
    refused(export(&t("precious.mcap")), &t("precious.mcap"));
    let watch_mcap = |out: &Path| {
        guidance(&[
            "watch",
            "--follow",
            repo().join("data/sample/fig20.log").to_str().unwrap(),
            "--idle-exit-s",
            "0.3",
            "--quiet",
            "--out",
            t("w").to_str().unwrap(),
            "--mcap",
            out.to_str().unwrap(),
        ])
    };
    refused(watch_mcap(&t("precious.mcap")), &t("precious.mcap"));
    for _ in 0..2 {
        let o = watch_mcap(&t("watched.mcap"));
        assert_eq!(o.status.code(), Some(0), "watch --mcap: {}", stderr(&o));
    }
    // Guidance's own outputs are replaced, in every format, and an empty file is used.
    for format in ["candump", "asc", "mcap"] {
        let log = t(&format!("mine-{format}.log"));
        for _ in 0..2 {
            let o = synth(&log, format);
            assert_eq!(o.status.code(), Some(0), "{format}: {}", stderr(&o));
        }
    }
    std::fs::write(t("empty.mcap"), b"").unwrap();
    for out in ["mine.mcap", "mine.mcap", "empty.mcap"] {
        let o = export(&t(out));
        assert_eq!(o.status.code(), Some(0), "{out}: {}", stderr(&o));
    }
    // Not even a temporary file was left beside them.
    assert!(
        names(tmp.path()).iter().all(|n| !n.starts_with('.')),
        "{:?}",
        names(tmp.path())
    );
}

#[test]
fn an_output_that_holds_the_input_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let v = tmp.path().join("v");
    let run = v.join("measured");
    let sample = repo().join("data/sample/fig20.log");
    let o = guidance(&[
        "ingest",
        sample.to_str().unwrap(),
        "--out",
        run.to_str().unwrap(),
        "--quiet",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    write(&v, ".guidance-output", b"x");
    let o = guidance(&[
        "risk",
        run.to_str().unwrap(),
        "--out",
        v.to_str().unwrap(),
        "--quiet",
    ]);
    assert_eq!(o.status.code(), Some(64), "{}", stderr(&o));
    assert!(stderr(&o).contains("holds the input"), "{}", stderr(&o));
    assert!(run.join("manifest.json").is_file());
}

#[test]
fn a_guidance_output_is_replaced_and_an_empty_folder_used() {
    let tmp = tempfile::tempdir().unwrap();
    let a = write(tmp.path(), "a.log", GOOD.as_bytes());
    let b = write(tmp.path(), "b.log", format!("{GOOD}{GOOD}").as_bytes());
    let out = tmp.path().join("out");
    std::fs::create_dir(&out).unwrap();
    for (log, frames) in [(&a, 1), (&b, 2)] {
        let o = guidance(&[
            "ingest",
            log.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--quiet",
        ]);
        assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
        let f = guidance_run::read_table(&out.join("frames.parquet")).unwrap();
        assert_eq!(f.height(), frames);
    }
    assert!(out.join(guidance_run::MARKER).is_file());
    assert_eq!(names(tmp.path()), vec!["a.log", "b.log", "out"]);
}

/// Writes a candump log of `n` frames of the shipped DBC.
fn big_log(dir: &Path, n: usize) -> PathBuf {
    let mut s = String::with_capacity(n * 48);
    for k in 0..n {
        let t = 1_700_000_000.0 + k as f64 * 1e-4;
        s.push_str(&format!("({t:.6}) can0 100#E803C409{:02X}002000\n", k % 16));
    }
    write(dir, "big.log", s.as_bytes())
}

/// `guidance ingest LOG --out OUT` started in the background.
fn spawn_ingest(log: &Path, out: &Path, stderr: Stdio) -> std::process::Child {
    Command::new(env!("CARGO_BIN_EXE_guidance"))
        .current_dir(repo())
        .args([
            "ingest",
            log.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--quiet",
        ])
        .stdout(Stdio::null())
        .stderr(stderr)
        .spawn()
        .unwrap()
}

fn frames_in(run: &Path) -> usize {
    let m: serde_json::Value =
        serde_json::from_slice(&std::fs::read(run.join("manifest.json")).unwrap()).unwrap();
    let n = m["counts"]["frames"].as_u64().unwrap() as usize;
    let f = guidance_run::read_table(&run.join("frames.parquet")).unwrap();
    assert_eq!(f.height(), n, "frames.parquet and the manifest agree");
    n
}

#[test]
fn a_killed_ingest_leaves_the_previous_run_whole() {
    let tmp = tempfile::tempdir().unwrap();
    let small = write(
        tmp.path(),
        "small.log",
        format!("{GOOD}{GOOD}{GOOD}").as_bytes(),
    );
    let big = big_log(tmp.path(), 400_000);
    let out = tmp.path().join("out");
    let o = guidance(&[
        "ingest",
        small.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let mut seen_new = false;
    for delay_ms in [5u64, 40, 120, 250, 500, 2000] {
        let mut child = spawn_ingest(&big, &out, Stdio::null());
        std::thread::sleep(Duration::from_millis(delay_ms));
        let _ = child.kill(); // SIGKILL
        let _ = child.wait();
        // Whatever the moment: the previous run or the new one, whole, under the target name.
        let n = frames_in(&out);
        assert!(n == 3 || n == 400_000, "after {delay_ms} ms: {n} frames");
        seen_new |= n == 400_000;
    }
    // The next run sweeps the leftovers of the killed ones.
    let o = guidance(&[
        "ingest",
        small.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert_eq!(frames_in(&out), 3);
    assert_eq!(names(tmp.path()), vec!["big.log", "out", "small.log"]);
    // The longest wait lets the run finish on any machine here; if not, say so.
    assert!(
        seen_new,
        "no ingest finished within 2 s: raise the last delay"
    );
}

#[test]
fn two_runs_into_one_out_at_once_each_land_whole() {
    let tmp = tempfile::tempdir().unwrap();
    let big = big_log(tmp.path(), 100_000);
    let out = tmp.path().join("out");
    let spawn = || spawn_ingest(&big, &out, Stdio::piped());
    let (a, b) = (spawn(), spawn());
    for c in [a, b] {
        let o = c.wait_with_output().unwrap();
        assert_eq!(
            o.status.code(),
            Some(0),
            "{}",
            String::from_utf8_lossy(&o.stderr)
        );
    }
    assert_eq!(frames_in(&out), 100_000);
    assert_eq!(names(tmp.path()), vec!["big.log", "out"]);
}

/// A full disk, as the file-size limit makes it (RLIMIT_FSIZE with SIGXFSZ ignored, so a write
/// past it fails with EFBIG as on a full filesystem): exit 74 naming the file being written,
/// nothing half-written under the target, the previous run intact.
#[test]
#[cfg(unix)]
fn a_full_disk_is_an_io_error_and_the_previous_run_survives() {
    use std::os::unix::process::CommandExt;
    let tmp = tempfile::tempdir().unwrap();
    let small = write(tmp.path(), "small.log", format!("{GOOD}{GOOD}").as_bytes());
    let big = big_log(tmp.path(), 300_000);
    let out = tmp.path().join("out");
    let o = guidance(&[
        "ingest",
        small.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_guidance"));
    cmd.current_dir(repo()).args([
        "ingest",
        big.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ]);
    // SAFETY: only async-signal-safe calls between fork and exec.
    unsafe {
        cmd.pre_exec(|| {
            // 64 KiB: well under what 300k frames take, even byte-stream-split.
            let lim = libc::rlimit {
                rlim_cur: 1 << 16,
                rlim_max: 1 << 16,
            };
            libc::setrlimit(libc::RLIMIT_FSIZE, &lim);
            libc::signal(libc::SIGXFSZ, libc::SIG_IGN);
            Ok(())
        });
    }
    let o = cmd.output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(74), "{err}");
    assert!(err.contains(".parquet"), "names the file: {err}");
    assert_eq!(frames_in(&out), 2, "the previous run is whole");
    assert_eq!(
        names(tmp.path()),
        vec!["big.log", "out", "small.log"],
        "nothing half-written left"
    );
}

/// A validate output is whole: its summary parses, its report is there, and the measured and
/// simulated runs inside it read.
fn validate_output_is_whole(out: &Path) -> String {
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
    assert!(out.join("report.md").is_file() && out.join("report.html").is_file());
    for run in ["measured", "simulated"] {
        frames_or_units(&out.join(run));
    }
    summary["verdict"].to_string()
}

fn frames_or_units(run: &Path) {
    let m: serde_json::Value =
        serde_json::from_slice(&std::fs::read(run.join("manifest.json")).unwrap()).unwrap();
    assert!(m["kind"].is_string(), "{run:?}: manifest");
    let u = guidance_run::read_table(&run.join("units.parquet")).unwrap();
    assert!(u.height() > 1000, "{run:?}: units");
}

#[test]
fn a_killed_validate_leaves_the_previous_output_whole() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("v");
    let args = [
        "validate",
        "data/sample/fig20.log",
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ];
    let o = guidance(&args);
    assert!(matches!(o.status.code(), Some(0 | 1)), "{}", stderr(&o));
    let before = validate_output_is_whole(&out);
    let report = std::fs::read(out.join("report.md")).unwrap();
    // Killed while ingesting, simulating, calibrating and writing.
    let (mut landed, mut mid_write) = (0, 0);
    for delay_ms in [50u64, 400, 1500, 4000] {
        let mut child = Command::new(env!("CARGO_BIN_EXE_guidance"))
            .current_dir(repo())
            .args(args)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        std::thread::sleep(Duration::from_millis(delay_ms));
        // Still running when killed: the kill landed mid-run, not after the swap.
        let running = child.try_wait().unwrap().is_none();
        let _ = child.kill();
        let _ = child.wait();
        if running {
            landed += 1;
            // Its half-written output is still beside the target (the next run sweeps it).
            let partial = format!(".v.partial-{}", child.id());
            mid_write += usize::from(names(tmp.path()).contains(&partial));
        }
        // The previous output, whole, or (had it finished) the same output again: validate is
        // deterministic, so the report is byte-identical either way.
        assert_eq!(
            validate_output_is_whole(&out),
            before,
            "after {delay_ms} ms"
        );
        assert_eq!(
            std::fs::read(out.join("report.md")).unwrap(),
            report,
            "after {delay_ms} ms"
        );
    }
    assert!(
        landed >= 3 && mid_write >= 2,
        "{landed} of 4 kills landed mid-run, {mid_write} with a half-written output: \
         validate finished too fast to test here"
    );
    // The next run sweeps the killed runs' leftovers.
    let o = guidance(&args);
    assert!(matches!(o.status.code(), Some(0 | 1)), "{}", stderr(&o));
    assert_eq!(names(tmp.path()), vec!["v"]);
}

#[test]
#[cfg(unix)]
fn an_unreadable_input_names_its_path() {
    let tmp = tempfile::tempdir().unwrap();
    // A folder given as the log: reading it fails (EISDIR) for any user.
    let dir = tmp.path().join("a-folder.log");
    std::fs::create_dir(&dir).unwrap();
    let o = guidance(&[
        "ingest",
        dir.to_str().unwrap(),
        "--format",
        "candump",
        "--out",
        tmp.path().join("o").to_str().unwrap(),
        "--quiet",
    ]);
    assert!(matches!(o.status.code(), Some(66 | 74)), "{}", stderr(&o));
    assert!(stderr(&o).contains("a-folder.log"), "{}", stderr(&o));
    // A file without read permission. Root reads it anyway (CAP_DAC_OVERRIDE), so as root the
    // command runs as `nobody` (setpriv), from a copy of the binary that user can reach.
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(tmp.path(), std::fs::Permissions::from_mode(0o777)).unwrap();
    let log = write(tmp.path(), "locked.log", GOOD.as_bytes());
    std::fs::set_permissions(&log, std::fs::Permissions::from_mode(0o000)).unwrap();
    let as_root = std::fs::read(&log).is_ok();
    let bin = tmp.path().join("guidance");
    std::fs::copy(env!("CARGO_BIN_EXE_guidance"), &bin).unwrap();
    let run = |args: &[&str]| {
        let mut c = if as_root {
            let mut c = Command::new("setpriv");
            c.args(["--reuid=65534", "--regid=65534", "--clear-groups", "--"])
                .arg(&bin);
            c
        } else {
            Command::new(&bin)
        };
        c.args(args).current_dir(tmp.path()).output().unwrap()
    };
    if as_root {
        // The case can be made only if `nobody` really cannot read the file.
        let probe = Command::new("setpriv")
            .args([
                "--reuid=65534",
                "--regid=65534",
                "--clear-groups",
                "--",
                "cat",
            ])
            .arg(&log)
            .output();
        match probe {
            Ok(o) if !o.status.success() => {}
            other => panic!(
                "as root, the unreadable-file case needs setpriv to run as nobody: {other:?}"
            ),
        }
    }
    for args in [
        vec![
            "ingest",
            log.to_str().unwrap(),
            "--out",
            tmp.path().join("p").to_str().unwrap(),
        ],
        vec![
            "validate",
            log.to_str().unwrap(),
            "--out",
            tmp.path().join("q").to_str().unwrap(),
        ],
    ] {
        let o = run(&args);
        assert!(
            matches!(o.status.code(), Some(66 | 74)),
            "{args:?}: {}",
            stderr(&o)
        );
        assert!(stderr(&o).contains("locked.log"), "{}", stderr(&o));
        assert!(
            stderr(&o).contains("ermission denied"),
            "the reason is said: {}",
            stderr(&o)
        );
    }
}

//! `guidance ingest` from the command line: the bad-input catalogue, exit codes, nothing lost.

use crate::{guidance, repo, stderr, write};

fn ingest(log: &std::path::Path, out: &std::path::Path, extra: &[&str]) -> std::process::Output {
    let mut args = vec![
        "ingest",
        log.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ];
    args.extend_from_slice(extra);
    guidance(&args)
}

fn manifest(dir: &std::path::Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("manifest.json")).unwrap()).unwrap()
}

/// A few frames of the shipped DBC (unit t1-lf, id 0x100, and the speed message 0x300).
const GOOD: &str = "(1700000000.000000) can0 100#E803C40900002000\n";

#[test]
fn whole_file_errors_name_the_file_and_exit_65_or_66() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("run");
    let cases: [(&str, &[u8], i32, &str); 3] = [
        ("empty.log", b"", 65, "empty file"),
        ("blank.log", b"\n  \n", 65, "empty file"),
        (
            "garbage.bin",
            b"\x00\x01\x02\x7fELF\xff\xfe binary",
            65,
            "unknown log format",
        ),
    ];
    for (name, bytes, code, text) in cases {
        let p = write(tmp.path(), name, bytes);
        let o = ingest(&p, &out, &[]);
        assert_eq!(o.status.code(), Some(code), "{name}: {}", stderr(&o));
        assert!(
            stderr(&o).contains(name) && stderr(&o).contains(text),
            "{name}: {}",
            stderr(&o)
        );
        assert!(!out.exists(), "{name}: no partial run is left behind");
    }
    let o = ingest(&tmp.path().join("missing.log"), &out, &[]);
    assert_eq!(o.status.code(), Some(66), "{}", stderr(&o));
    let p = write(tmp.path(), "text.log", b"hello world\n");
    let o = ingest(&p, &out, &[]);
    assert_eq!(o.status.code(), Some(65));
    assert!(stderr(&o).contains("hello world"), "{}", stderr(&o));
}

#[test]
fn bad_lines_become_rejects_with_line_and_reason() {
    let tmp = tempfile::tempdir().unwrap();
    let mut log = GOOD.as_bytes().to_vec();
    log.extend_from_slice(
        b"(garbage\n(1700000000.5) can0 12#XYZ\n(1700000000.6) can0 100#0102030\n\n(abc) can0 100#00\n\
          (1700000000.7) can0 100#0102\n\x00\x01\x02binary\n(1700000000.8) can0 GHI#00\n(1700000000.9) can0 123456789#00\n\
          (1700000001.0) can0 100#E8\xff\xfe\n(1700000001.1) can0 100#E803C4090000200\n(1700000001.2) can0 100#E803C40900002001\n",
    );
    let p = write(tmp.path(), "dirty.log", &log);
    let out = tmp.path().join("run");
    let o = ingest(&p, &out, &[]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let m = manifest(&out);
    let c = &m["counts"];
    assert_eq!(c["lines"], 12, "blank lines are not counted");
    assert_eq!(c["frames"], 3);
    assert_eq!(c["rejected"], 9);
    assert_eq!(c["decoded_frames"], 2);
    assert_eq!(
        m["details"]["undecoded_by_reason"]["too_short_for_message"],
        1
    );
    let rej = guidance_run::read_table(&out.join("rejects.parquet")).unwrap();
    let lines: Vec<u64> = rej
        .column("line")
        .unwrap()
        .u64()
        .unwrap()
        .iter()
        .map(|v| v.unwrap())
        .collect();
    assert_eq!(lines, [2, 3, 4, 6, 8, 9, 10, 11, 12]);
    let reasons: Vec<String> = guidance_run::str_values(&rej, "reason")
        .unwrap()
        .into_iter()
        .map(Option::unwrap)
        .collect();
    assert_eq!(
        reasons,
        [
            "bad_timestamp",
            "bad_id",
            "odd_nibbles",
            "bad_timestamp",
            "bad_syntax",
            "bad_id",
            "id_too_wide",
            "not_utf8",
            "odd_nibbles"
        ]
        .map(String::from)
    );
}

#[test]
fn dbc_and_map_errors_name_file_and_line() {
    let tmp = tempfile::tempdir().unwrap();
    let log = write(tmp.path(), "a.log", GOOD.as_bytes());
    let out = tmp.path().join("run");
    let dbc = std::fs::read_to_string(repo().join("data/can/guidance.dbc")).unwrap();
    let bad = write(
        tmp.path(),
        "bad.dbc",
        dbc.replacen(
            " SG_ Gap : 0|16@1+ (0.01,0)",
            " SG_ Gap : 0|16@1+ (0.01,",
            1,
        )
        .as_bytes(),
    );
    let o = ingest(&log, &out, &["--dbc", bad.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(65));
    assert!(stderr(&o).contains("bad.dbc:15:"), "{}", stderr(&o));
    let past = write(
        tmp.path(),
        "past.dbc",
        dbc.replacen("Counter : 56|4@1+", "Counter : 62|4@1+", 1)
            .as_bytes(),
    );
    let o = ingest(&log, &out, &["--dbc", past.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(65));
    assert!(stderr(&o).contains("runs past"), "{}", stderr(&o));
    let map = std::fs::read_to_string(repo().join("data/can/units.toml")).unwrap();
    let bad_map = write(
        tmp.path(),
        "units.toml",
        map.replace("t1-lf = \"GCU_T1_LF\"", "t1-lf = \"GCU_NOPE\"")
            .as_bytes(),
    );
    let o = ingest(&log, &out, &["--map", bad_map.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(65));
    let line = map.lines().position(|l| l.starts_with("t1-lf")).unwrap() + 1;
    assert!(
        stderr(&o).contains(&format!(
            "units.toml:{line}: unit \"t1-lf\": message \"GCU_NOPE\""
        )),
        "{}",
        stderr(&o)
    );
    let bad_unit = write(
        tmp.path(),
        "units2.toml",
        map.replace("t1-lf = ", "t1-lx = ").as_bytes(),
    );
    let o = ingest(&log, &out, &["--map", bad_unit.to_str().unwrap()]);
    assert!(
        stderr(&o).contains(&format!("units2.toml:{line}: unit \"t1-lx\"")),
        "{}",
        stderr(&o)
    );
    let bad_sig = write(
        tmp.path(),
        "units3.toml",
        map.replace("signal = \"Gap\"", "signal = \"Gapp\"")
            .as_bytes(),
    );
    let o = ingest(&log, &out, &["--map", bad_sig.to_str().unwrap()]);
    assert!(
        stderr(&o).contains("signal \"Gapp\" is not in message GCU_"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn unwritable_output_is_an_io_error() {
    let tmp = tempfile::tempdir().unwrap();
    let log = write(tmp.path(), "a.log", GOOD.as_bytes());
    let file = write(tmp.path(), "not-a-dir", b"x");
    let o = ingest(&log, &file.join("run"), &[]);
    assert_eq!(o.status.code(), Some(74), "{}", stderr(&o));
    assert!(stderr(&o).contains("not-a-dir"), "{}", stderr(&o));
}

#[test]
fn usage_errors_exit_64() {
    let o = guidance(&["ingest"]);
    assert_eq!(o.status.code(), Some(64));
    let o = guidance(&["ingest", "x.log", "--out", "/tmp/x", "--format", "pcapng"]);
    assert_eq!(o.status.code(), Some(64));
}

#[test]
fn units_speed_and_lost_frames_from_the_map() {
    let tmp = tempfile::tempdir().unwrap();
    // t1-lf (0x100): gap 10.00 mm (0x03E8), current 25.00 A (0x09C4), counter 0,1,2,5 (2 lost);
    // speed (0x300, Motorola): 25.00 km/h = 2500 = 0x09C4, odometer 100.00 m then 100.50 m.
    let log = "(1700000000.000000) can0 100#E803C40900002000\n\
               (1700000000.100000) can0 100#E803C40900002001\n\
               (1700000000.200000) can0 300#09C4000027100000\n\
               (1700000000.150000) can0 100#E903C40900002002\n\
               (1700000000.400000) can0 100#EA03C40900002005\n\
               (1700000000.500000) can0 300#09C4000027420000\n";
    let p = write(tmp.path(), "run1.log", log.as_bytes());
    let out = tmp.path().join("run");
    let o = ingest(&p, &out, &["--json"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let summary: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(summary[0]["counts"]["lost_frames"], 2);
    let m = manifest(&out);
    assert_eq!(m["details"]["lost_frames_per_unit"]["t1-lf"], 2);
    assert_eq!(m["counts"]["timestamps_backwards"], 1);
    let units = guidance_run::read_units(&out.join("units.parquet")).unwrap();
    assert_eq!(units.len(), 4);
    assert_eq!(units[0].unit, "t1-lf");
    assert!(
        (units[0].gap_mm.unwrap() - 10.0).abs() < 1e-12
            && (units[2].gap_mm.unwrap() - 10.01).abs() < 1e-12
    );
    assert!((units[0].current_a.unwrap() - 25.0).abs() < 1e-12);
    assert_eq!(units[0].status, Some(2));
    assert!(
        (units[2].t_s - 0.15).abs() < 1e-12,
        "arrival order is kept, t_s as logged"
    );
    let speed = guidance_run::read_speed(&out.join("speed.parquet")).unwrap();
    assert_eq!(speed.len(), 2);
    assert!((speed[0].speed_mps - 25.0 / 3.6).abs() < 1e-9);
    assert!((speed[1].distance_m.unwrap() - 0.5).abs() < 1e-9);
}

#[test]
fn several_logs_make_a_hive_lake() {
    let tmp = tempfile::tempdir().unwrap();
    let a = write(tmp.path(), "day1.log", GOOD.as_bytes());
    let b = write(tmp.path(), "day2.log", GOOD.as_bytes());
    let lake = tmp.path().join("lake");
    let o = guidance(&[
        "ingest",
        a.to_str().unwrap(),
        b.to_str().unwrap(),
        "--out",
        lake.to_str().unwrap(),
        "--quiet",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    for d in ["run=day1", "run=day2"] {
        let f = guidance_run::read_table(&lake.join(d).join("frames.parquet")).unwrap();
        assert_eq!(f.height(), 1);
        assert_eq!(
            f.column("data").unwrap().binary().unwrap().get(0).unwrap(),
            &[0xE8, 0x03, 0xC4, 0x09, 0, 0, 0x20, 0]
        );
    }
    let names: Vec<String> = std::fs::read_dir(&lake)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert!(names.iter().all(|n| !n.contains("partial")), "{names:?}");
}

#[test]
fn identical_input_gives_byte_identical_tables() {
    let tmp = tempfile::tempdir().unwrap();
    let peer = repo().join("ingest/tests/data/peers");
    let mut files = Vec::new();
    for k in 0..2 {
        let out = tmp.path().join(format!("r{k}"));
        let o = ingest(
            &peer.join("peer.log"),
            &out,
            &[
                "--dbc",
                peer.join("peer.dbc").to_str().unwrap(),
                "--map",
                "none",
            ],
        );
        assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
        let mut tables: Vec<String> = std::fs::read_dir(out.join("signals"))
            .unwrap()
            .map(|e| format!("signals/{}", e.unwrap().file_name().to_string_lossy()))
            .collect();
        tables.sort();
        assert_eq!(
            tables.len(),
            5,
            "one table per message the log carries: {tables:?}"
        );
        tables.extend(["frames.parquet".into(), "rejects.parquet".into()]);
        files.push(
            tables
                .iter()
                .map(|f| (f.clone(), std::fs::read(out.join(f)).unwrap()))
                .collect::<Vec<_>>(),
        );
    }
    assert!(files[0] == files[1]);
}

#[test]
fn a_users_own_dbc_without_a_map_decodes_everything_and_says_why_there_are_no_units() {
    let tmp = tempfile::tempdir().unwrap();
    let peer = repo().join("ingest/tests/data/peers");
    let out = tmp.path().join("run");
    let o = guidance(&[
        "ingest",
        peer.join("peer.log").to_str().unwrap(),
        "--dbc",
        peer.join("peer.dbc").to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(stderr(&o).contains("note: no unit map"), "{}", stderr(&o));
    assert!(!out.join("units.parquet").exists());
    let m = manifest(&out);
    assert!(m["details"]["unit_view"]
        .as_str()
        .unwrap()
        .contains("not the shipped DBC"));
    assert!(m["counts"]["decoded_frames"].as_u64().unwrap() > 0);
    // With --map given, that map is used (and checked against the DBC).
    let o = ingest(
        &peer.join("peer.log"),
        &tmp.path().join("run2"),
        &[
            "--dbc",
            peer.join("peer.dbc").to_str().unwrap(),
            "--map",
            "data/can/units.toml",
        ],
    );
    assert_eq!(o.status.code(), Some(65), "{}", stderr(&o));
    assert!(stderr(&o).contains("units.toml"), "{}", stderr(&o));
}

#[test]
fn a_cp1252_dbc_is_read_not_refused() {
    // A comment with a Latin-1 umlaut (0xE4), as Windows tools write DBCs.
    let tmp = tempfile::tempdir().unwrap();
    let mut dbc = std::fs::read(repo().join("data/can/guidance.dbc")).unwrap();
    dbc.extend_from_slice(b"\nCM_ \"Gleis\xe4nderung\";\n");
    let dbc = write(tmp.path(), "cp1252.dbc", &dbc);
    let log = write(tmp.path(), "a.log", GOOD.as_bytes());
    let o = ingest(
        &log,
        &tmp.path().join("run"),
        &[
            "--dbc",
            dbc.to_str().unwrap(),
            "--map",
            "data/can/units.toml",
        ],
    );
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
}

/// TRC by content and by `--format trc`, and a gzipped ASC (python-can's test logs) through the
/// command line; the manifest names the format and hashes the compressed file as given.
#[test]
fn trc_and_compressed_logs_from_the_command_line() {
    let tmp = tempfile::tempdir().unwrap();
    let data = repo().join("ingest/tests/data/python-can");
    let dbc = repo().join("ingest/tests/data/peers/peer.dbc");
    let dbc = ["--dbc", dbc.to_str().unwrap()];
    for (k, (log, extra)) in [
        ("test_CanMessage_V2_1.trc", &[][..]),
        ("test_CanMessage_V1_1.trc", &["--format", "trc"][..]),
        ("test_CanMessage.asc.gz", &[][..]),
    ]
    .into_iter()
    .enumerate()
    {
        let out = tmp.path().join(format!("r{k}"));
        let o = ingest(&data.join(log), &out, &[&dbc[..], extra].concat());
        assert_eq!(o.status.code(), Some(0), "{log}: {}", stderr(&o));
        let m = manifest(&out);
        let want = if log.ends_with(".trc") { "trc" } else { "asc" };
        assert_eq!(m["details"]["format"], want, "{log}");
        assert_eq!(m["counts"]["rejected"], 0, "{log}: {}", m["counts"]);
        let sha = guidance_run::InputFile::hash(&data.join(log))
            .unwrap()
            .sha256;
        assert_eq!(m["inputs"][0]["sha256"], sha.as_str(), "{log}");
    }
    // A zstd magic with no readable frame behind it: bad data (65), naming file and compression.
    let bad = write(
        tmp.path(),
        "bad.log",
        &[0x28, 0xb5, 0x2f, 0xfd, 0xff, 0xff, 0xff, 0xff],
    );
    let o = ingest(&bad, &tmp.path().join("bad"), &dbc);
    assert_eq!(o.status.code(), Some(65), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("bad.log") && stderr(&o).contains("zstd"),
        "{}",
        stderr(&o)
    );
}

/// A log piped to `ingest /dev/stdin` (`zcat run.log.gz | guidance ingest /dev/stdin`): read
/// as its file is, detected or named by `--format`, hashed as every byte piped.
#[cfg(target_os = "linux")]
#[test]
fn a_log_piped_to_stdin_reads_as_its_file() {
    use std::io::Write;
    let tmp = tempfile::tempdir().unwrap();
    let log = repo().join("ingest/tests/data/peers/peer.log");
    let bytes = std::fs::read(&log).unwrap();
    let dbc = repo().join("ingest/tests/data/peers/peer.dbc");
    let from_file = tmp.path().join("file");
    let o = ingest(&log, &from_file, &["--dbc", dbc.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    // `-` is standard input too
    for (k, (log_arg, extra)) in [
        ("/dev/stdin", &[][..]),
        ("/dev/stdin", &["--format", "candump"][..]),
        ("-", &[][..]),
    ]
    .into_iter()
    .enumerate()
    {
        let out = tmp.path().join(format!("piped{k}"));
        let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_guidance"))
            .args(["ingest", log_arg, "--out", out.to_str().unwrap(), "--quiet"])
            .args(["--dbc", dbc.to_str().unwrap()])
            .args(extra)
            .stdin(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        let mut stdin = child.stdin.take().unwrap();
        let feed = {
            let bytes = bytes.clone();
            std::thread::spawn(move || {
                // in pieces, as a decompressor hands them on
                for piece in bytes.chunks(1000) {
                    let _ = stdin.write_all(piece);
                }
            })
        };
        let o = child.wait_with_output().unwrap();
        feed.join().unwrap();
        assert_eq!(o.status.code(), Some(0), "{extra:?}: {}", stderr(&o));
        let (a, b) = (manifest(&from_file), manifest(&out));
        assert_eq!(a["counts"], b["counts"], "{extra:?}");
        assert_eq!(b["counts"]["rejected"], 0, "{extra:?}");
        assert_eq!(
            a["inputs"][0]["sha256"], b["inputs"][0]["sha256"],
            "{extra:?}"
        );
        assert_eq!(b["inputs"][0]["bytes"], bytes.len() as u64, "{extra:?}");
        assert_eq!(b["inputs"][0]["path"], "/dev/stdin", "{log_arg}");
        assert_eq!(
            std::fs::read(from_file.join("frames.parquet")).unwrap(),
            std::fs::read(out.join("frames.parquet")).unwrap(),
            "{extra:?}: frames"
        );
    }
}

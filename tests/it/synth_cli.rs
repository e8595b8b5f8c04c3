//! `guidance synth` from the command line: determinism, ASC output, the shipped sample's recipe.

use crate::{guidance, repo, stderr, write};

fn synth(out: &std::path::Path, extra: &[&str]) -> std::process::Output {
    let mut args = vec![
        "synth",
        "--profile",
        "data/sample/fig20-profile.toml",
        "--truth",
        "data/sample/fig20-truth.toml",
        "--seed",
        "2020",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    guidance(&args)
}

#[test]
fn the_shipped_sample_is_what_its_recipe_makes() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("fig20.log");
    let o = synth(&out, &[]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let shipped = std::fs::read(repo().join("data/sample/fig20.log")).unwrap();
    assert!(
        std::fs::read(&out).unwrap() == shipped,
        "data/sample/fig20.log is reproduced byte for byte by data/sample/README.md's command"
    );
    let truth: serde_json::Value =
        serde_json::from_slice(&std::fs::read(tmp.path().join("fig20.log.truth.json")).unwrap())
            .unwrap();
    assert_eq!(truth["seed"], 2020);
    assert_eq!(truth["sensor_offset_mm"]["t3-lf"], -1.5);
    assert_eq!(truth["parameters"]["load_split"]["value"], -0.04);
}

#[test]
fn asc_output_ingests_to_the_same_units() {
    let tmp = tempfile::tempdir().unwrap();
    let (a, b) = (tmp.path().join("a.log"), tmp.path().join("b.asc"));
    assert_eq!(synth(&a, &[]).status.code(), Some(0));
    assert_eq!(synth(&b, &["--format", "asc"]).status.code(), Some(0));
    let (ra, rb) = (tmp.path().join("ra"), tmp.path().join("rb"));
    for (log, run) in [(&a, &ra), (&b, &rb)] {
        let o = guidance(&[
            "ingest",
            log.to_str().unwrap(),
            "--out",
            run.to_str().unwrap(),
            "--quiet",
        ]);
        assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    }
    let (ua, ub) = (
        guidance_run::read_units(&ra.join("units.parquet")).unwrap(),
        guidance_run::read_units(&rb.join("units.parquet")).unwrap(),
    );
    assert_eq!(ua, ub);
}

#[test]
fn synth_bad_inputs() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("x.log");
    let o = guidance(&[
        "synth",
        "--profile",
        "nope.toml",
        "--truth",
        "data/sample/fig20-truth.toml",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(66), "{}", stderr(&o));
    let bad = write(tmp.path(), "truth.toml", b"dropped_fraction = 0.9\n");
    let o = guidance(&[
        "synth",
        "--profile",
        "data/sample/fig20-profile.toml",
        "--truth",
        bad.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(65));
    assert!(
        stderr(&o).contains("truth.toml") && stderr(&o).contains("dropped_fraction"),
        "{}",
        stderr(&o)
    );
    let bad = write(
        tmp.path(),
        "truth2.toml",
        b"[sensor_offset_mm]\nt9-lf = 1.0\n",
    );
    let o = guidance(&[
        "synth",
        "--profile",
        "data/sample/fig20-profile.toml",
        "--truth",
        bad.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(65));
    assert!(stderr(&o).contains("t9-lf"), "{}", stderr(&o));
    let csv = write(tmp.path(), "p.csv", b"t_s,speed_kmh\n0,0\n1,x\n");
    let o = guidance(&[
        "synth",
        "--profile",
        csv.to_str().unwrap(),
        "--truth",
        "data/sample/fig20-truth.toml",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(65));
    assert!(stderr(&o).contains("p.csv:3:"), "{}", stderr(&o));
}

//! Bad input to the later stages (compare, risk, simulate) and to ingest's edges: each case
//! exits with its code and names the file, and the line where there is one.

use crate::{copy_run, guidance, stderr, write};
use guidance_run::polars::prelude::*;
use std::path::Path;

/// A measured and a simulated run to break, made once.
fn runs(dir: &Path) -> (std::path::PathBuf, std::path::PathBuf) {
    let (m, s) = (dir.join("measured"), dir.join("simulated"));
    let o = guidance(&[
        "ingest",
        "data/sample/fig20.log",
        "--out",
        m.to_str().unwrap(),
        "--quiet",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let o = guidance(&[
        "simulate",
        "--speed-from",
        m.to_str().unwrap(),
        "--out",
        s.to_str().unwrap(),
        "--quiet",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    (m, s)
}

fn expect(args: &[&str], code: i32, texts: &[&str]) {
    let o = guidance(args);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(code), "{args:?}: {err}");
    for t in texts {
        assert!(err.contains(t), "{args:?}: stderr lacks {t:?}: {err}");
    }
}

#[test]
fn later_stages_name_the_bad_file_and_exit_65_or_66() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let (m, s) = runs(d);
    let (ms, ss) = (m.to_str().unwrap(), s.to_str().unwrap());
    let out = |n: &str| d.join(n).to_str().unwrap().to_string();

    // A truncated Parquet file.
    let t = d.join("truncated");
    copy_run(&m, &t);
    let bytes = std::fs::read(m.join("units.parquet")).unwrap();
    std::fs::write(t.join("units.parquet"), &bytes[..bytes.len() / 2]).unwrap();
    expect(
        &[
            "compare",
            t.to_str().unwrap(),
            ss,
            "--out",
            &out("c1"),
            "--quiet",
        ],
        65,
        &["truncated/units.parquet"],
    );

    // units.parquet without its current column, and with gap_mm as text.
    for (name, edit) in [("no-current", 0), ("gap-as-text", 1)] {
        let u = d.join(name);
        copy_run(&m, &u);
        let mut df = guidance_run::read_table(&m.join("units.parquet")).unwrap();
        if edit == 0 {
            df = df.drop("current_a").unwrap();
        } else {
            let text = df
                .column("gap_mm")
                .unwrap()
                .cast(&DataType::String)
                .unwrap();
            df.with_column(text).unwrap();
        }
        guidance_run::write_table(&u.join("units.parquet"), &mut df).unwrap();
        let o = guidance(&[
            "compare",
            u.to_str().unwrap(),
            ss,
            "--out",
            &out(&format!("c-{name}")),
            "--quiet",
        ]);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(65), "{name}: {err}");
        assert!(
            err.contains(&format!("{name}/units.parquet")),
            "{name}: {err}"
        );
        assert!(
            err.contains(if edit == 0 { "current_a" } else { "gap_mm" }),
            "{name}: {err}"
        );
    }

    // Speeds that are NaN, infinite or negative.
    for (name, bad) in [
        ("nan", f64::NAN),
        ("inf", f64::INFINITY),
        ("negative", -3.0),
    ] {
        let r = d.join(format!("speed-{name}"));
        copy_run(&m, &r);
        let mut rows = guidance_run::read_speed(&m.join("speed.parquet")).unwrap();
        rows[40].speed_mps = bad;
        guidance_run::write_table(
            &r.join("speed.parquet"),
            &mut guidance_run::speed_frame(&rows).unwrap(),
        )
        .unwrap();
        expect(
            &[
                "simulate",
                "--speed-from",
                r.to_str().unwrap(),
                "--out",
                &out(&format!("s-{name}")),
                "--quiet",
            ],
            65,
            &[&format!("speed-{name}/speed.parquet")],
        );
    }

    // A manifest that does not parse, and one that lacks fields.
    for (name, text) in [
        ("manifest-broken", "{not json"),
        ("manifest-short", "{\"tool\": \"guidance\"}"),
    ] {
        let r = d.join(name);
        copy_run(&m, &r);
        std::fs::write(r.join("manifest.json"), text).unwrap();
        expect(
            &[
                "compare",
                r.to_str().unwrap(),
                ss,
                "--out",
                &out(&format!("c-{name}")),
                "--quiet",
            ],
            65,
            &[&format!("{name}/manifest.json"), "line 1"],
        );
    }

    // TOML inputs: a unit typo, an unknown key, a negative length.
    let th = write(
        d,
        "th.toml",
        b"max_skipped_units = 0\n[gap_mm]\nmax_rmse_mm = 0.2\n",
    );
    expect(
        &[
            "compare",
            ms,
            ss,
            "--thresholds",
            th.to_str().unwrap(),
            "--out",
            &out("c-th"),
            "--quiet",
        ],
        65,
        &["th.toml", "line 3", "max_rmse_mm"],
    );
    let cl = write(d, "cl.toml", b"clearance_mm = 3\nwatch_mm = 1\nspeeds_kmh = [25]\nbaseline_tolerance_mm = 0.05\nclearence = 2\n");
    expect(
        &[
            "risk",
            ms,
            "--defaults",
            cl.to_str().unwrap(),
            "--out",
            &out("r-cl"),
            "--quiet",
        ],
        65,
        &["cl.toml", "line 5", "clearence"],
    );
    let cl = write(
        d,
        "cl2.toml",
        b"clearance_mm = -3\nwatch_mm = 1\nspeeds_kmh = [25]\nbaseline_tolerance_mm = 0.05\n",
    );
    expect(
        &[
            "risk",
            ms,
            "--defaults",
            cl.to_str().unwrap(),
            "--out",
            &out("r-cl2"),
            "--quiet",
        ],
        65,
        &["cl2.toml", "non-negative"],
    );
    let line = std::fs::read_to_string(crate::repo().join("data/line/jiading-curve.toml")).unwrap();
    let l = write(
        d,
        "neg.toml",
        line.replacen("length_m = 130.0", "length_m = -130.0", 1)
            .as_bytes(),
    );
    expect(
        &[
            "simulate",
            "--speed-kmh",
            "25",
            "--line",
            l.to_str().unwrap(),
            "--out",
            &out("s-neg"),
            "--quiet",
        ],
        65,
        &["neg.toml", "L1", "length_m must be positive"],
    );
    let l = write(
        d,
        "typo.toml",
        line.replacen("radius_m = 400.0", "radius_mm = 400.0", 1)
            .as_bytes(),
    );
    expect(
        &[
            "simulate",
            "--speed-kmh",
            "25",
            "--line",
            l.to_str().unwrap(),
            "--out",
            &out("s-typo"),
            "--quiet",
        ],
        65,
        &["typo.toml", "radius_mm"],
    );
    let vehicle = std::fs::read_to_string(crate::repo().join("data/vehicle/tr08.toml")).unwrap();
    let v = write(
        d,
        "veh.toml",
        vehicle
            .replacen("kp_v_per_m =", "kp_v_per_mm =", 1)
            .as_bytes(),
    );
    expect(
        &[
            "simulate",
            "--speed-kmh",
            "25",
            "--vehicle",
            v.to_str().unwrap(),
            "--out",
            &out("s-veh"),
            "--quiet",
        ],
        65,
        &["veh.toml", "kp_v_per_mm"],
    );

    // A calibration made for another vehicle is refused.
    let cal = d.join("cal.json");
    std::fs::write(
        &cal,
        "{\"vehicle\": \"maglev-x\", \"lag_s\": 0.0, \"parameters\": {}}",
    )
    .unwrap();
    let o = guidance(&[
        "risk",
        ms,
        "--calibration",
        cal.to_str().unwrap(),
        "--speeds",
        "25",
        "--out",
        &out("r-cal"),
        "--quiet",
    ]);
    assert!(matches!(o.status.code(), Some(65)), "{}", stderr(&o));
    assert!(stderr(&o).contains("maglev-x"), "{}", stderr(&o));
}

#[test]
fn ingest_refuses_overlapping_signals_and_a_log_of_only_rejects() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let dbc = write(d, "ov.dbc", b"VERSION \"\"\n\nNS_ :\n\nBS_:\n\nBU_: GCU\n\nBO_ 256 GCU_T1_LF: 8 GCU\n SG_ Gap : 0|16@1+ (0.01,0) [0|100] \"mm\" Vector__XXX\n SG_ Current : 8|16@1+ (0.01,0) [0|100] \"A\" Vector__XXX\n\n");
    let log = write(
        d,
        "one.log",
        b"(1700000000.000000) can0 100#E803C40900002000\n",
    );
    expect(
        &[
            "ingest",
            log.to_str().unwrap(),
            "--dbc",
            dbc.to_str().unwrap(),
            "--map",
            "none",
            "--out",
            d.join("o").to_str().unwrap(),
            "--quiet",
        ],
        65,
        &["ov.dbc", "Gap and Current overlap"],
    );
    // Every line rejected: exit 65, the run still written for its rejects.
    let rej = write(d, "rej.log", b"x\n(1700000000.0 can0\n");
    let out = d.join("r");
    expect(
        &[
            "ingest",
            rej.to_str().unwrap(),
            "--format",
            "candump",
            "--out",
            out.to_str().unwrap(),
            "--quiet",
        ],
        65,
        &["rej.log", "no CAN frame in 2 lines"],
    );
    let r = guidance_run::read_table(&out.join("rejects.parquet")).unwrap();
    assert_eq!(r.height(), 2);
}

#[test]
fn damaged_binary_logs_name_the_file_and_what_is_wrong() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let peers = Path::new("ingest/tests/data/peers");
    let run = |log: &Path, out: &str| {
        guidance(&[
            "ingest",
            log.to_str().unwrap(),
            "--dbc",
            "ingest/tests/data/peers/peer.dbc",
            "--out",
            d.join(out).to_str().unwrap(),
            "--quiet",
        ])
    };
    // A BLF or MF4 header alone, cut inside: exit 65 naming the file and the format.
    let blf = std::fs::read(peers.join("peer.blf")).unwrap();
    let cut = write(d, "cut.blf", &blf[..60]);
    let o = run(&cut, "a");
    assert_eq!(o.status.code(), Some(65), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("cut.blf") && stderr(&o).contains("BLF"),
        "{}",
        stderr(&o)
    );
    let mf4 = std::fs::read(peers.join("peer.mf4")).unwrap();
    let cut = write(d, "cut.mf4", &mf4[..40]);
    let o = run(&cut, "b");
    assert_eq!(o.status.code(), Some(65), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("cut.mf4") && stderr(&o).contains("MF4"),
        "{}",
        stderr(&o)
    );
    // A BLF cut in its last container: the frames before the cut are kept, the loss is a
    // reject, and the counts add up.
    let cut = write(d, "tail.blf", &blf[..blf.len() - 1000]);
    let o = run(&cut, "c");
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let m: serde_json::Value =
        serde_json::from_slice(&std::fs::read(d.join("c/manifest.json")).unwrap()).unwrap();
    let c = &m["counts"];
    assert_eq!(c["rejected"], 1, "{c}");
    assert!(c["frames"].as_u64().unwrap() > 4000, "{c}");
    assert_eq!(
        c["lines"].as_u64().unwrap(),
        c["frames"].as_u64().unwrap() + 1 + c["meta_lines"].as_u64().unwrap()
    );
    let r = guidance_run::read_table(&d.join("c/rejects.parquet")).unwrap();
    let detail = guidance_run::str_values(&r, "detail").unwrap();
    assert!(
        detail[0].as_deref().unwrap().contains("file ends inside"),
        "{detail:?}"
    );
}

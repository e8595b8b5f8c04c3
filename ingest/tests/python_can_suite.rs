//! python-can's own test logs (ASC, gzipped ASC, BLF, TRC) as a conformance suite: ingest must
//! read every frame python-can 4.6.1's `LogReader` reads, in the same order, and nothing else
//! (tests/data/python-can/FILE.csv, written by expected.py), with every other line a meta line.
//!
//! Compared per frame: the channel (python-can's ASC and BLF channels are the stored one less
//! 1), the time within 0.1 ms relative to the first frame and on python-can's own clock (ASC's
//! header or trigger block date, BLF's header, TRC's `$STARTTIME`), the id and extended flag,
//! remote, FD, BRS, ESI, the data bytes. A remote frame's DLC is compared as the length it asks
//! for (python-can's `dlc` is a length for some readers, a code for others). An error frame
//! is compared by its flag, channel, time and FD flag, and by its id and bytes where python-can
//! gives them (BLF's CAN_ERROR_EXT; its ASC error frames have the default id 0, extended).
//! The 2.x TRC FD types are not in python-can's files; their flags follow PEAK's description
//! (see `trc.rs`), where python-can 4.6 differs.

mod common;

use std::path::{Path, PathBuf};

fn dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/python-can")
}

/// One message as python-can read it.
#[derive(Debug)]
struct Py {
    ts: f64,
    ts_abs: Option<f64>,
    id: u32,
    extended: bool,
    remote: bool,
    fd: bool,
    error: bool,
    brs: bool,
    esi: bool,
    channel: i64,
    dlc: usize,
    data: String,
}

/// python-can's reading of `name`, or why python-can could not read it.
fn expected(name: &str) -> Result<Vec<Py>, String> {
    let text = std::fs::read_to_string(dir().join(format!("{name}.csv"))).unwrap();
    if let Some(why) = text.strip_prefix("# python-can fails: ") {
        return Err(why.trim().to_string());
    }
    let b = |s: &str| s == "1";
    Ok(text
        .lines()
        .skip(1)
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            Py {
                ts: f[0].parse().unwrap(),
                ts_abs: (!f[1].is_empty()).then(|| f[1].parse().unwrap()),
                id: f[2].parse().unwrap(),
                extended: b(f[3]),
                remote: b(f[4]),
                fd: b(f[5]),
                error: b(f[6]),
                brs: b(f[7]),
                esi: b(f[8]),
                channel: f[9].parse().unwrap(),
                dlc: f[10].parse().unwrap(),
                data: f[11].to_string(),
            }
        })
        .collect())
}

/// One frame as ingest stored it.
#[derive(Debug)]
struct Ours {
    t_ns: i64,
    bus: String,
    id: u32,
    extended: bool,
    remote: bool,
    fd: bool,
    brs: bool,
    esi: bool,
    error: bool,
    dlc: u8,
    data: String,
}

fn ingest(name: &str) -> (Vec<Ours>, guidance_ingest::IngestSummary) {
    let dbc = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/peers/peer.dbc");
    let (tmp, summary) = common::ingest_with(&dir().join(name), &dbc);
    let df = guidance_run::read_table(&tmp.path().join("run/frames.parquet")).unwrap();
    let t = df.column("t_ns").unwrap().i64().unwrap().clone();
    let bus = guidance_run::str_values(&df, "bus").unwrap();
    let id = df.column("id").unwrap().u32().unwrap().clone();
    let dlc = df.column("dlc").unwrap().u8().unwrap().clone();
    let data = df.column("data").unwrap().binary().unwrap().clone();
    let flag = |n: &str| df.column(n).unwrap().bool().unwrap().clone();
    let [ext, remote, fd, brs, esi, error] =
        ["extended", "remote", "fd", "brs", "esi", "error"].map(flag);
    let frames = (0..df.height())
        .map(|i| Ours {
            t_ns: t.get(i).unwrap(),
            bus: bus[i].clone().unwrap(),
            id: id.get(i).unwrap(),
            extended: ext.get(i).unwrap(),
            remote: remote.get(i).unwrap(),
            fd: fd.get(i).unwrap(),
            brs: brs.get(i).unwrap(),
            esi: esi.get(i).unwrap(),
            error: error.get(i).unwrap(),
            dlc: dlc.get(i).unwrap(),
            data: data
                .get(i)
                .unwrap()
                .iter()
                .map(|b| format!("{b:02x}"))
                .collect(),
        })
        .collect();
    (frames, summary)
}

/// python-can's `dlc2len`: a DLC code's length, 64 above 15.
fn dlc2len(dlc: usize) -> usize {
    const FD: [usize; 16] = [0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64];
    FD.get(dlc).copied().unwrap_or(64)
}

/// Every difference between ingest's reading of `name` and python-can's, empty when none.
fn differences(name: &str, py: &[Py]) -> Vec<String> {
    let (ours, summary) = ingest(name);
    let mut out = Vec::new();
    let c = &summary.counts;
    if c.lines != c.frames + c.rejected + c.meta {
        out.push(format!("counts do not add up: {c:?}"));
    }
    if c.rejected > 0 {
        out.push(format!(
            "{} rejects {:?}: python-can's files hold only frames and meta lines",
            c.rejected, c.rejects_by_reason
        ));
    }
    if ours.len() != py.len() {
        out.push(format!("{} frames, python-can {}", ours.len(), py.len()));
    }
    // python-can numbers channels from 0 where the file stores 1 (ASC, BLF), not for TRC.
    let offset = if name.ends_with(".trc") { 0 } else { 1 };
    let (Some(o0), Some(p0)) = (ours.first(), py.first()) else {
        return out;
    };
    for (i, (o, p)) in ours.iter().zip(py).enumerate() {
        let mut bad = |what: &str, ours: String, theirs: String| {
            if ours != theirs {
                out.push(format!("frame {i}: {what} {ours}, python-can {theirs}"));
            }
        };
        bad("channel", o.bus.clone(), (p.channel + offset).to_string());
        let rel = (o.t_ns - o0.t_ns) as f64 * 1e-9;
        if (rel - (p.ts - p0.ts)).abs() > 1e-4 {
            bad(
                "time since the first frame",
                format!("{rel:.6}"),
                format!("{:.6}", p.ts - p0.ts),
            );
        }
        // ASC: python-can's absolute reading; BLF and TRC: its only one.
        let abs = if name.contains(".asc") {
            p.ts_abs
        } else {
            Some(p.ts)
        };
        if let Some(a) = abs {
            let t = o.t_ns as f64 * 1e-9;
            if (t - a).abs() > 1e-4 {
                bad("time", format!("{t:.6}"), format!("{a:.6}"));
            }
        }
        bad("error", o.error.to_string(), p.error.to_string());
        bad("fd", o.fd.to_string(), p.fd.to_string());
        if p.error {
            if !p.data.is_empty() {
                bad("id", o.id.to_string(), p.id.to_string());
                bad("extended", o.extended.to_string(), p.extended.to_string());
                bad("data", o.data.clone(), p.data.clone());
            }
            continue;
        }
        bad("id", o.id.to_string(), p.id.to_string());
        bad("extended", o.extended.to_string(), p.extended.to_string());
        bad("remote", o.remote.to_string(), p.remote.to_string());
        bad("brs", o.brs.to_string(), p.brs.to_string());
        bad("esi", o.esi.to_string(), p.esi.to_string());
        bad("data", o.data.clone(), p.data.clone());
        if p.remote {
            let len = guidance_ingest::frame::len_for_dlc(o.dlc, true).unwrap();
            bad(
                "requested length",
                len.to_string(),
                dlc2len(p.dlc).to_string(),
            );
        }
    }
    out
}

fn suite_files() -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| {
            [".asc", ".asc.gz", ".blf", ".trc"]
                .iter()
                .any(|e| n.ends_with(e))
        })
        .filter(|n| dir().join(format!("{n}.csv")).exists())
        .collect();
    names.sort();
    names
}

#[test]
fn every_python_can_test_log_reads_as_python_can_reads_it() {
    let names = suite_files();
    assert!(names.len() >= 25, "{names:?}");
    let (mut same, mut failed, mut skipped) = (0, Vec::new(), 0);
    for name in &names {
        let py = match expected(name) {
            Ok(py) => py,
            Err(why) => {
                println!("skip {name}: python-can cannot read it ({why})");
                skipped += 1;
                continue;
            }
        };
        let diff = differences(name, &py);
        if diff.is_empty() {
            println!("{name}: {} frames as python-can reads them", py.len());
            same += 1;
        } else {
            println!("{name}: differs from python-can:");
            for d in diff.iter().take(10) {
                println!("    {d}");
            }
            failed.push(name.clone());
        }
    }
    println!(
        "{same} of {} python-can logs read identically ({skipped} skipped)",
        names.len() - skipped
    );
    assert!(failed.is_empty(), "differ from python-can: {failed:?}");
}

/// The gzipped ASC reads as the plain one does (and as python-can reads it).
#[test]
fn gzipped_asc_gives_the_plain_files_frames() {
    let (plain, _) = ingest("test_CanMessage.asc");
    let (gz, s) = ingest("test_CanMessage.asc.gz");
    assert_eq!(s.format, guidance_ingest::LogFormat::Asc);
    assert_eq!(format!("{plain:?}"), format!("{gz:?}"));
    assert_eq!(plain.len(), 2);
}

/// The shipped sample as python-can's `TRCWriter` writes it (fig20.trc, by make_fig20_trc.py)
/// gives the units and speed tables the candump log gives. TRC 2.1 stores the time offset to
/// the µs, as candump does: times agree within 1 µs, values exactly.
#[test]
fn the_sample_as_trc_gives_the_candump_logs_units_and_speed() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let dbc = root.join("data/can/guidance.dbc");
    let map = root.join("data/can/units.toml");
    let (a, sa) = common::ingest_with_map(&root.join("data/sample/fig20.log"), &dbc, &map);
    let (b, sb) = common::ingest_with_map(&dir().join("fig20.trc"), &dbc, &map);
    assert_eq!(sb.format, guidance_ingest::LogFormat::Trc);
    assert_eq!(sb.counts.rejected, 0, "{:?}", sb.counts.rejects_by_reason);
    assert_eq!(
        (sa.counts.frames, sa.counts.signals),
        (sb.counts.frames, sb.counts.signals)
    );
    assert_eq!(sb.counts.meta, 18, "the header's 18 `;` lines");
    // $STARTTIME as python-can writes it (a float of days) holds the start to about 1 µs.
    let (ta, tb) = (sa.start_unix_ns.unwrap(), sb.start_unix_ns.unwrap());
    assert!((ta - tb).abs() <= 2_000, "start {ta} vs {tb}");
    let ua = guidance_run::read_units(&a.path().join("run/units.parquet")).unwrap();
    let ub = guidance_run::read_units(&b.path().join("run/units.parquet")).unwrap();
    assert!(ua.len() > 20_000, "{}", ua.len());
    assert_eq!(ua.len(), ub.len());
    for (i, (x, y)) in ua.iter().zip(&ub).enumerate() {
        assert!(
            (x.t_s - y.t_s).abs() <= 1.5e-6,
            "units row {i}: t {} vs {}",
            x.t_s,
            y.t_s
        );
        assert_eq!(
            (
                &x.unit,
                x.gap_mm,
                x.current_a,
                x.voltage_v,
                x.accel_mps2,
                x.status
            ),
            (
                &y.unit,
                y.gap_mm,
                y.current_a,
                y.voltage_v,
                y.accel_mps2,
                y.status
            ),
            "units row {i}"
        );
    }
    let va = guidance_run::read_speed(&a.path().join("run/speed.parquet")).unwrap();
    let vb = guidance_run::read_speed(&b.path().join("run/speed.parquet")).unwrap();
    assert!(va.len() > 1_000, "{}", va.len());
    assert_eq!(va.len(), vb.len());
    for (i, (x, y)) in va.iter().zip(&vb).enumerate() {
        assert!(
            (x.t_s - y.t_s).abs() <= 1.5e-6,
            "speed row {i}: t {} vs {}",
            x.t_s,
            y.t_s
        );
        assert_eq!(x.speed_mps, y.speed_mps, "speed row {i}");
        match (x.distance_m, y.distance_m) {
            (Some(p), Some(q)) => assert!(
                (p - q).abs() <= 1e-6 * p.abs().max(1.0),
                "speed row {i}: distance {p} vs {q}"
            ),
            (p, q) => assert_eq!(p, q, "speed row {i}"),
        }
    }
}

//! `guidance watch`: a synthetic run appended to a file as a logger would write it, followed
//! live. The model's crossing of the clearance comes from `guidance simulate`'s edge table,
//! not from watch's code.

use crate::{guidance, repo, stderr};
use std::io::{BufRead, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

fn bin() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_guidance"));
    c.current_dir(repo());
    c
}

fn ok(args: &[&str]) {
    let o = guidance(args);
    assert!(o.status.success(), "{args:?}: {}", stderr(&o));
}

/// Files shared by the tests: made once per test binary, kept for its life.
struct Shared {
    _dir: tempfile::TempDir,
    /// `validate`'s calibration of the 25 km/h sample (the vehicle's sensor offsets).
    calibration: PathBuf,
    /// A synthetic run of the same vehicle stepped up to 75 km/h through the curve.
    run75: PathBuf,
    /// The model's end gaps over that run: `guidance simulate` driven by its measured speed,
    /// with the calibration's parameters.
    edges75: PathBuf,
}

fn shared() -> &'static Shared {
    static S: OnceLock<Shared> = OnceLock::new();
    S.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let d = |n: &str| dir.path().join(n).display().to_string();
        ok(&[
            "validate",
            "data/sample/fig20.log",
            "--out",
            &d("v20"),
            "--quiet",
        ]);
        let calibration = dir.path().join("v20/calibration.json");
        ok(&[
            "synth",
            "--profile",
            "data/sample/run75-profile.toml",
            "--truth",
            "data/sample/fig20-truth.toml",
            "--seed",
            "75",
            "--out",
            &d("run75.log"),
        ]);
        ok(&["ingest", &d("run75.log"), "--out", &d("m75")]);
        let cal = crate::json(&calibration);
        let mut args = vec![
            "simulate".to_string(),
            "--speed-from".into(),
            d("m75"),
            "--out".into(),
            d("s75"),
        ];
        for (k, v) in cal["parameters"].as_object().unwrap() {
            args.push("--set".into());
            args.push(format!("{k}={}", v.as_f64().unwrap()));
        }
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        ok(&args);
        Shared {
            calibration,
            run75: dir.path().join("run75.log"),
            edges75: dir.path().join("s75/edges.parquet"),
            _dir: dir,
        }
    })
}

/// The first time the model's gap at `magnet`'s `end` falls below `mm`.
fn model_crossing(edges: &Path, magnet: &str, end: &str, mm: f64) -> f64 {
    use polars::prelude::*;
    let df = ParquetReader::new(std::fs::File::open(edges).unwrap())
        .finish()
        .unwrap();
    let s = |c: &str| {
        df.column(c)
            .unwrap()
            .cast(&DataType::String)
            .unwrap()
            .str()
            .unwrap()
            .iter()
            .map(|v| v.unwrap_or("").to_string())
            .collect::<Vec<_>>()
    };
    let f = |c: &str| -> Vec<f64> {
        df.column(c)
            .unwrap()
            .f64()
            .unwrap()
            .iter()
            .map(|v| v.unwrap())
            .collect()
    };
    let (mags, ends, t, gap) = (s("magnet"), s("end"), f("t_s"), f("gap_mm"));
    (0..t.len())
        .filter(|&k| mags[k] == magnet && ends[k] == end && gap[k] < mm)
        .map(|k| t[k])
        .fold(f64::INFINITY, f64::min)
}

/// The candump log's lines with their timestamps (s).
fn timed_lines(log: &Path) -> Vec<(f64, String)> {
    std::fs::read_to_string(log)
        .unwrap()
        .lines()
        .map(|l| {
            let t: f64 = l[1..l.find(')').unwrap()].parse().unwrap();
            (t, format!("{l}\n"))
        })
        .collect()
}

/// Appends `lines` to `dst` as a logger would, `rate` times faster than their own timing, in
/// writes of whatever has come due (a line may be cut between two writes).
fn append_paced(lines: Vec<(f64, String)>, dst: PathBuf, rate: f64) -> std::thread::JoinHandle<()> {
    std::thread::spawn(move || {
        let mut f = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&dst)
            .unwrap();
        let t0 = lines.first().map_or(0.0, |l| l.0);
        let start = Instant::now();
        let mut k = 0;
        let mut carry = String::new();
        while k < lines.len() {
            let due = start.elapsed().as_secs_f64() * rate + t0;
            let mut chunk = std::mem::take(&mut carry);
            while k < lines.len() && lines[k].0 <= due {
                chunk.push_str(&lines[k].1);
                k += 1;
            }
            // Half of the last line now, the rest with the next write: a partial line waits.
            if k < lines.len() && chunk.len() > 8 && k % 2 == 0 {
                let cut = chunk.len() - 5;
                carry = chunk.split_off(cut);
            }
            f.write_all(chunk.as_bytes()).unwrap();
            f.flush().unwrap();
            std::thread::sleep(Duration::from_millis(3));
        }
        f.write_all(carry.as_bytes()).unwrap();
    })
}

fn spawn_watch(follow: &Path, out: &Path, extra: &[&str]) -> Child {
    bin()
        .arg("watch")
        .arg("--follow")
        .arg(follow)
        .arg("--out")
        .arg(out)
        .arg("--json")
        .args(extra)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("guidance watch starts")
}

fn alerts(stdout: &[u8]) -> Vec<serde_json::Value> {
    stdout
        .lines()
        .map(|l| serde_json::from_str(&l.unwrap()).expect("each stdout line is a JSON alert"))
        .collect()
}

fn first<'a>(
    alerts: &'a [serde_json::Value],
    kind: &str,
    end: &str,
) -> Option<&'a serde_json::Value> {
    alerts.iter().find(|a| a["kind"] == kind && a["end"] == end)
}

/// The 75 km/h run appended at 10x its own time: t1-l front and t4-l back reach the
/// clearance within 1 s of run time of where the model's end gap crosses it, and every alert
/// line carries the fields it names.
#[test]
fn a_run_at_75_kmh_followed_live_alerts_the_ends_the_model_closes() {
    let s = shared();
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("live.log");
    let out = dir.path().join("watch");
    let cal = s.calibration.display().to_string();
    let child = spawn_watch(&log, &out, &["--calibration", &cal, "--idle-exit-s", "1.5"]);
    let writer = append_paced(timed_lines(&s.run75), log.clone(), 10.0);
    writer.join().unwrap();
    let o = child.wait_with_output().unwrap();
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let alerts = alerts(&o.stdout);
    for (end, magnet, k) in [
        ("t1-l front", "t1-l", "front"),
        ("t4-l back", "t4-l", "back"),
    ] {
        let model = model_crossing(&s.edges75, magnet, k, 3.0);
        assert!(model.is_finite(), "the model's {end} never reaches 3 mm");
        let a = first(&alerts, "clearance", end)
            .unwrap_or_else(|| panic!("no clearance alert for {end}: {alerts:#?}"));
        let t = a["t_s"].as_f64().unwrap();
        eprintln!("{end}: clearance alert at {t:.3} s, the model crosses 3 mm at {model:.3} s");
        assert!(
            (t - model).abs() <= 1.0,
            "{end}: alert at {t:.2} s, the model crosses 3 mm at {model:.2} s"
        );
        assert!(a["gap_mm"].as_f64().unwrap() < 3.0);
        assert_eq!(a["clearance_mm"].as_f64(), Some(3.0));
        assert!((a["speed_kmh"].as_f64().unwrap() - 75.0).abs() < 3.0, "{a}");
        assert!(a["distance_m"].as_f64().unwrap() > 100.0);
        // the log's own clock: the synthetic bus starts at 1765000000 s
        let t_log = a["t_log_s"].as_f64().unwrap();
        assert!(
            (t_log - 1_765_000_000.0 - t).abs() < 1e-3,
            "{t_log} against {t}"
        );
        // the watch band came first
        let w = first(&alerts, "watch", end).expect("a watch alert before the clearance");
        assert!(w["t_s"].as_f64().unwrap() <= t);
    }
    // No end that the model keeps clear is said to reach the clearance.
    for a in alerts.iter().filter(|a| a["kind"] == "clearance") {
        let end = a["end"].as_str().unwrap();
        let (magnet, k) = end.split_once(' ').unwrap();
        assert!(
            model_crossing(&s.edges75, magnet, k, 3.3).is_finite(),
            "{end}: a clearance alert where the model stays above 3.3 mm"
        );
    }
    // The live run directory holds every frame and the alerts, closed cleanly.
    let m = crate::json(&out.join("manifest.json"));
    assert_eq!(m["details"]["live"]["state"], "closed");
    assert_eq!(m["counts"]["frames"], 11089);
    let back = guidance_run::read_alerts(&out.join("alerts.parquet")).unwrap();
    assert_eq!(back.len(), alerts.len());
}

/// The 25 km/h sample (the paper's fig. 20 run): no end comes near the clearance.
#[test]
fn the_25_kmh_sample_raises_no_clearance_alert() {
    let s = shared();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("watch");
    let cal = s.calibration.display().to_string();
    let o = spawn_watch(
        &repo().join("data/sample/fig20.log"),
        &out,
        &["--calibration", &cal, "--idle-exit-s", "0.5"],
    )
    .wait_with_output()
    .unwrap();
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let alerts = alerts(&o.stdout);
    assert!(
        alerts
            .iter()
            .all(|a| a["kind"] != "clearance" && a["kind"] != "watch"),
        "{alerts:#?}"
    );
    // it is the ordinary run directory ingest writes: the same units, row for row
    let ingested = dir.path().join("ingested");
    ok(&[
        "ingest",
        "data/sample/fig20.log",
        "--out",
        ingested.to_str().unwrap(),
    ]);
    assert_eq!(
        guidance_run::read_units(&out.join("units.parquet")).unwrap(),
        guidance_run::read_units(&ingested.join("units.parquet")).unwrap()
    );
    assert_eq!(
        guidance_run::read_speed(&out.join("speed.parquet")).unwrap(),
        guidance_run::read_speed(&ingested.join("speed.parquet")).unwrap()
    );
}

/// Killed mid-run: every table reads back to the last flush, which the manifest counts, and
/// the manifest says the run was cut.
#[test]
fn a_watch_killed_mid_run_reads_back_to_its_last_flush() {
    let s = shared();
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("live.log");
    let out = dir.path().join("watch");
    let mut child = spawn_watch(&log, &out, &["--flush-s", "0.3"]);
    let writer = append_paced(timed_lines(&s.run75), log.clone(), 10.0);
    // a few flushes in: the manifest has counted frames
    let manifest = out.join("manifest.json");
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        let frames = std::fs::read_to_string(&manifest)
            .ok()
            .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
            .and_then(|m| m["counts"]["frames"].as_u64())
            .unwrap_or(0);
        // past 5000 frames (about 30 s of run) the train is in the curve: `risk` takes it
        if frames > 5000 {
            break;
        }
        assert!(Instant::now() < deadline, "no flush with frames in 30 s");
        std::thread::sleep(Duration::from_millis(20));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    writer.join().unwrap();
    let m = crate::json(&manifest);
    assert_eq!(m["details"]["live"]["state"], "cut");
    let count = |k: &str| m["counts"][k].as_u64().unwrap() as usize;
    assert!(count("frames") < 11089, "killed before the end");
    assert_eq!(
        guidance_run::read_frames(&out.join("frames.parquet"))
            .unwrap()
            .len(),
        count("frames")
    );
    assert_eq!(
        guidance_run::read_units(&out.join("units.parquet"))
            .unwrap()
            .len(),
        count("unit_samples")
    );
    assert_eq!(
        guidance_run::read_speed(&out.join("speed.parquet"))
            .unwrap()
            .len(),
        count("speed_samples")
    );
    guidance_run::read_alerts(&out.join("alerts.parquet")).unwrap();
    // and the cut run is a run the other stages take
    let o = guidance(&[
        "risk",
        out.to_str().unwrap(),
        "--calibration",
        s.calibration.to_str().unwrap(),
        "--speeds",
        "25,75",
        "--out",
        dir.path().join("risk").to_str().unwrap(),
    ]);
    assert!(matches!(o.status.code(), Some(0..=2)), "{}", stderr(&o));
}

/// SIGTERM closes the run directory cleanly (every row written, the manifest says closed).
#[cfg(unix)]
#[test]
fn sigterm_closes_the_run_cleanly() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("watch");
    let child = spawn_watch(&repo().join("data/sample/fig20.log"), &out, &[]);
    let manifest = out.join("manifest.json");
    let deadline = Instant::now() + Duration::from_secs(30);
    while std::fs::read_to_string(&manifest).map_or(true, |t| !t.contains("\"frames\": 27000")) {
        assert!(Instant::now() < deadline, "the sample was not read in 30 s");
        std::thread::sleep(Duration::from_millis(50));
    }
    // SAFETY: a signal to the child this test started.
    assert_eq!(unsafe { libc::kill(child.id() as i32, libc::SIGTERM) }, 0);
    let o = child.wait_with_output().unwrap();
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    // The bus then quiet as a whole for over a flush interval (2 s, against the units' 5 x
    // 100-200 ms): every unit said silent once, after the sample's last frame.
    let silent: Vec<_> = alerts(&o.stdout)
        .into_iter()
        .filter(|a| a["kind"] == "silent")
        .collect();
    let mut units: Vec<&str> = silent.iter().map(|a| a["unit"].as_str().unwrap()).collect();
    units.sort();
    units.dedup();
    assert_eq!((units.len(), silent.len()), (24, 24), "{silent:#?}");
    assert!(
        silent.iter().all(|a| a["t_s"].as_f64().unwrap() > 160.0),
        "{silent:#?}"
    );
    let m = crate::json(&manifest);
    assert_eq!(m["details"]["live"]["state"], "closed");
    assert_eq!(
        guidance_run::read_frames(&out.join("frames.parquet"))
            .unwrap()
            .len(),
        27000
    );
}

/// A log truncated under the watch (copytruncate) and written again is read again from its
/// start, with a `file_replaced` alert; a unit whose frames stop is `silent`.
#[test]
fn a_truncated_file_and_a_silent_unit_raise_their_alerts() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("live.log");
    let out = dir.path().join("watch");
    let lines = timed_lines(&repo().join("data/sample/fig20.log"));
    // t2-rb (0x10B) stops sending 60 s into the run
    let t0 = lines[0].0;
    let quiet: Vec<(f64, String)> = lines
        .iter()
        .filter(|(t, l)| !(l.contains(" 10B#") && *t > t0 + 60.0))
        .cloned()
        .collect();
    std::fs::write(&log, "").unwrap();
    let child = spawn_watch(&log, &out, &["--idle-exit-s", "1.0"]);
    let first: String = lines[..3000].iter().map(|l| l.1.as_str()).collect();
    std::fs::write(&log, first).unwrap();
    std::thread::sleep(Duration::from_millis(400));
    std::fs::OpenOptions::new()
        .write(true)
        .open(&log)
        .unwrap()
        .set_len(0)
        .unwrap();
    std::thread::sleep(Duration::from_millis(200));
    let rest: String = quiet.iter().map(|l| l.1.as_str()).collect();
    std::fs::OpenOptions::new()
        .append(true)
        .open(&log)
        .unwrap()
        .write_all(rest.as_bytes())
        .unwrap();
    let o = child.wait_with_output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let alerts = alerts(&o.stdout);
    let replaced: Vec<_> = alerts
        .iter()
        .filter(|a| a["kind"] == "file_replaced")
        .collect();
    assert_eq!(replaced.len(), 1, "{alerts:#?}");
    assert!(replaced[0]["message"]
        .as_str()
        .unwrap()
        .contains("truncated"));
    let silent: Vec<_> = alerts.iter().filter(|a| a["kind"] == "silent").collect();
    assert_eq!(silent.len(), 1, "{silent:#?}");
    assert_eq!(silent[0]["unit"], "t2-rb");
    // its last frame is a little after 60 s; silent within a second of it (5 of its intervals)
    let t = silent[0]["t_s"].as_f64().unwrap();
    assert!(t > 60.0 && t < 61.5, "silent at {t}");
}

/// A Foxglove WebSocket protocol client (`foxglove.sdk.v1`, the Foxglove WebSocket protocol: JSON `advertise` and
/// `subscribe`, binary message data frames) sees every unit's channel advertised, subscribes to
/// one unit and one end, and receives their messages while the run is appended; the MCAP
/// written beside holds the same channels, the alerts as `foxglove.Log`.
#[cfg(unix)]
#[test]
fn a_foxglove_client_sees_the_unit_channels_and_receives_their_messages() {
    use futures_util::{SinkExt, StreamExt};
    use tokio_tungstenite::tungstenite::{client::IntoClientRequest, Message};
    let s = shared();
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("live.log");
    let out = dir.path().join("watch");
    let mcap = dir.path().join("live.mcap");
    let cal = s.calibration.display().to_string();
    let mut child = spawn_watch(
        &log,
        &out,
        &[
            "--calibration",
            &cal,
            "--foxglove",
            "127.0.0.1:0",
            "--mcap",
            mcap.to_str().unwrap(),
        ],
    );
    let mut err = std::io::BufReader::new(child.stderr.take().unwrap());
    let mut said = String::new();
    err.read_line(&mut said).unwrap();
    let url = said
        .split_whitespace()
        .find(|w| w.starts_with("ws://"))
        .unwrap_or_else(|| panic!("no ws:// address on stderr: {said}"))
        .to_string();
    let writer = append_paced(timed_lines(&s.run75), log.clone(), 10.0);
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    let (topics, got, schemas) = rt.block_on(async {
        let mut req = url.as_str().into_client_request().unwrap();
        req.headers_mut()
            .insert("Sec-WebSocket-Protocol", "foxglove.sdk.v1".parse().unwrap());
        let (mut ws, resp) = tokio_tungstenite::connect_async(req).await.unwrap();
        assert_eq!(resp.headers()["sec-websocket-protocol"], "foxglove.sdk.v1");
        let mut channels: std::collections::BTreeMap<String, (u64, String)> = Default::default();
        let mut schemas: std::collections::BTreeMap<String, String> = Default::default();
        let deadline = tokio::time::Instant::now() + Duration::from_secs(40);
        while !(channels.contains_key("/units/t4-rb") && channels.contains_key("/alerts")) {
            let m = tokio::time::timeout_at(deadline, ws.next())
                .await
                .expect("advertised within 20 s")
                .unwrap()
                .unwrap();
            if let Message::Text(t) = m {
                let v: serde_json::Value = serde_json::from_str(&t).unwrap();
                if v["op"] == "advertise" {
                    for c in v["channels"].as_array().unwrap() {
                        channels.insert(
                            c["topic"].as_str().unwrap().to_string(),
                            (
                                c["id"].as_u64().unwrap(),
                                c["schemaName"].as_str().unwrap().to_string(),
                            ),
                        );
                        schemas.insert(
                            c["topic"].as_str().unwrap().to_string(),
                            c["schema"].as_str().unwrap_or("").to_string(),
                        );
                    }
                }
            }
        }
        let sub = serde_json::json!({"op": "subscribe", "subscriptions": [
            {"id": 1, "channelId": channels["/units/t1-lf"].0},
            {"id": 2, "channelId": channels["/ends/t1-l/front"].0},
            {"id": 3, "channelId": channels["/alerts"].0}]});
        ws.send(Message::Text(sub.to_string().into()))
            .await
            .unwrap();
        let mut got: Vec<(u32, u64, serde_json::Value)> = Vec::new();
        // Until an alert has come too (the run reaches the watch band): the MCAP then holds
        // the alerts' channel, which it writes with its first message.
        while got.iter().filter(|g| g.0 == 1).count() < 20
            || !got.iter().any(|g| g.0 == 2)
            || !got.iter().any(|g| g.0 == 3)
        {
            let m = tokio::time::timeout_at(deadline, ws.next())
                .await
                .expect("messages and an alert within 40 s")
                .unwrap()
                .unwrap();
            if let Message::Binary(b) = m {
                assert_eq!(b[0], 0x01, "message data opcode");
                let sub = u32::from_le_bytes(b[1..5].try_into().unwrap());
                let t = u64::from_le_bytes(b[5..13].try_into().unwrap());
                // The alerts are protobuf (foxglove.Log); the rest JSON.
                let body = if sub == 3 {
                    serde_json::Value::Null
                } else {
                    serde_json::from_slice(&b[13..]).unwrap()
                };
                got.push((sub, t, body));
            }
        }
        (channels, got, schemas)
    });
    // SAFETY: a signal to the child this test started.
    assert_eq!(unsafe { libc::kill(child.id() as i32, libc::SIGTERM) }, 0);
    writer.join().unwrap();
    let o = child.wait_with_output().unwrap();
    assert!(matches!(o.status.code(), Some(0..=2)), "{:?}", o.status);
    // every unit advertised; the alerts as the well-known Log
    for u in ["t1-lf", "t1-lb", "j3-rb", "t4-rb"] {
        assert_eq!(topics[&format!("/units/{u}")].1, "guidance.Unit");
    }
    assert_eq!(
        topics.keys().filter(|t| t.starts_with("/units/")).count(),
        24
    );
    assert_eq!(
        topics.keys().filter(|t| t.starts_with("/ends/")).count(),
        24
    );
    assert_eq!(topics["/alerts"].1, "foxglove.Log");
    // the shipped Foxglove layout plots only what the server advertises, fields its schemas hold
    let layout: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string("data/foxglove/guidance-watch.json").unwrap(),
    )
    .unwrap();
    let mut plotted = 0;
    for v in layout["configById"].as_object().unwrap().values() {
        let paths = v["paths"]
            .as_array()
            .into_iter()
            .flatten()
            .map(|p| p["value"].as_str().unwrap());
        for path in paths.chain(v["topicToRender"].as_str()) {
            let (topic, field) = path.split_once('.').unwrap_or((path, ""));
            assert!(
                topics.contains_key(topic),
                "the layout plots {path}: not advertised"
            );
            assert!(
                field.is_empty() || schemas[topic].contains(&format!("\"{field}\"")),
                "{path}: no {field} in {}",
                schemas[topic]
            );
            plotted += 1;
        }
    }
    assert!(plotted >= 24 * 3 + 2, "{plotted} paths in the layout");
    // unit messages carry the gap and current, stamped with the log's clock
    let (_, t, m) = got.iter().find(|g| g.0 == 1).unwrap();
    assert!(
        m["gap_mm"].as_f64().unwrap() > 5.0 && m["current_a"].is_number(),
        "{m}"
    );
    assert!(*t >= 1_765_000_000_000_000_000, "log time {t}");
    let (_, _, e) = got.iter().find(|g| g.0 == 2).unwrap();
    assert!((e["gap_mm"].as_f64().unwrap() - 3.0 - e["margin_mm"].as_f64().unwrap()).abs() < 1e-9);
    // the MCAP: the same channels, closed with its summary
    let bytes = std::fs::read(&mcap).unwrap();
    let summary = mcap::Summary::read(&bytes)
        .unwrap()
        .expect("a summary: closed cleanly");
    let topics_in: std::collections::BTreeSet<&str> = summary
        .channels
        .values()
        .map(|c| c.topic.as_str())
        .collect();
    assert!(topics_in.contains("/units/t1-lf") && topics_in.contains("/speed"));
    let alert_channel = summary
        .channels
        .values()
        .find(|c| c.topic == "/alerts")
        .unwrap();
    assert_eq!(alert_channel.schema.as_ref().unwrap().name, "foxglove.Log");
    let n = mcap::MessageStream::new(&bytes).unwrap().count();
    assert!(n > 1000, "{n} messages in the MCAP");
}

/// `watch --follow LOG --out OUT EXTRA...` on a complete log, ended by 0.3 s of quiet.
fn follow_to_end(log: &Path, out: &Path, extra: &[&str]) -> std::process::Output {
    bin()
        .args(["watch", "--idle-exit-s", "0.3", "--follow"])
        .arg(log)
        .arg("--out")
        .arg(out)
        .args(extra)
        .output()
        .unwrap()
}

/// A usage error (a binary `--format`, a port already taken) is found before `--out` is
/// replaced: an earlier watch's run directory stays as it was.
#[test]
fn a_usage_error_leaves_an_earlier_output_as_it_was() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("watch");
    let log = repo().join("data/sample/fig20.log");
    let o = follow_to_end(&log, &out, &[]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let before = std::fs::read(out.join("manifest.json")).unwrap();
    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let port = format!("127.0.0.1:{}", taken.local_addr().unwrap().port());
    for extra in [&["--format", "blf"][..], &["--foxglove", &port][..]] {
        let o = follow_to_end(&log, &out, extra);
        assert_eq!(o.status.code(), Some(64), "{extra:?}: {}", stderr(&o));
        assert_eq!(
            std::fs::read(out.join("manifest.json")).unwrap(),
            before,
            "{extra:?} replaced the earlier output"
        );
    }
}

/// Bad input while following: a line that is not a frame is a reject with its line number
/// (as ingest counts it), the rest decodes; a binary file is refused naming it (exit 65).
#[test]
fn bad_lines_are_counted_rejects_and_a_binary_file_is_refused_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let good: Vec<String> = std::fs::read_to_string(repo().join("data/sample/fig20.log"))
        .unwrap()
        .lines()
        .take(400)
        .map(String::from)
        .collect();
    let mut text = String::new();
    for (k, l) in good.iter().enumerate() {
        text.push_str(l);
        text.push('\n');
        if k == 100 {
            text.push_str("(1765000001.000000) can0 12G#00\n");
        }
        if k == 200 {
            text.push_str("not a candump line at all\n");
        }
    }
    let log = crate::write(dir.path(), "bad.log", text.as_bytes());
    let out = dir.path().join("watch");
    let o = follow_to_end(&log, &out, &[]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let m = crate::json(&out.join("manifest.json"));
    assert_eq!(m["counts"]["frames"], 400, "{}", m["counts"]);
    assert_eq!(m["counts"]["rejected"], 2, "{}", m["counts"]);
    let rejects = guidance_run::read_table(&out.join("rejects.parquet")).unwrap();
    let lines: Vec<u64> = rejects
        .column("line")
        .unwrap()
        .cast(&polars::prelude::DataType::UInt64)
        .unwrap()
        .u64()
        .unwrap()
        .into_no_null_iter()
        .collect();
    assert_eq!(lines, [102, 203]);
    let bin_log = crate::write(
        dir.path(),
        "blob.log",
        &[0u8, 159, 146, 150, 1, 2, 3, b'\n'],
    );
    let o = follow_to_end(&bin_log, &dir.path().join("watch2"), &[]);
    assert_eq!(o.status.code(), Some(65), "{}", stderr(&o));
    assert!(stderr(&o).contains("blob.log"), "{}", stderr(&o));
}

/// The sample piped to `watch --follow -` (`candump -L can0 | guidance watch --follow -`), the
/// pipe left open and quiet once the log is through: the watch is not held in a read of the
/// quiet pipe, `--idle-exit-s` closes it, and its run is the file's (counts, units, the log's
/// sha256).
#[cfg(unix)]
#[test]
fn a_log_piped_to_watch_is_followed_and_a_quiet_pipe_does_not_hold_it() {
    use std::io::Write;
    let s = shared();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("watch");
    let log = repo().join("data/sample/fig20.log");
    let mut child = bin()
        .args([
            "watch",
            "--follow",
            "-",
            "--out",
            out.to_str().unwrap(),
            "--json",
        ])
        .args([
            "--calibration",
            s.calibration.to_str().unwrap(),
            "--idle-exit-s",
            "1",
        ])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stdin = child.stdin.take().unwrap();
    stdin.write_all(&std::fs::read(&log).unwrap()).unwrap();
    stdin.flush().unwrap();
    // Kept open, quiet, until the watch has closed by itself (or a minute has gone).
    let until = Instant::now() + Duration::from_secs(60);
    while child.try_wait().unwrap().is_none() {
        assert!(Instant::now() < until, "the watch waits on the quiet pipe");
        std::thread::sleep(Duration::from_millis(20));
    }
    drop(stdin);
    let o = child.wait_with_output().unwrap();
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let ingested = dir.path().join("ingested");
    ok(&[
        "ingest",
        log.to_str().unwrap(),
        "--out",
        ingested.to_str().unwrap(),
    ]);
    let (w, i) = (
        crate::json(&out.join("manifest.json")),
        crate::json(&ingested.join("manifest.json")),
    );
    assert_eq!(w["counts"]["frames"], i["counts"]["frames"]);
    assert_eq!(w["inputs"][0]["path"], "/dev/stdin");
    assert_eq!(w["inputs"][0]["sha256"], i["inputs"][0]["sha256"]);
    assert_eq!(
        guidance_run::read_units(&out.join("units.parquet")).unwrap(),
        guidance_run::read_units(&ingested.join("units.parquet")).unwrap()
    );
}

//! `export-mcap`: measured and simulated runs in one MCAP file for replay in Foxglove.
//!
//! One JSON channel per unit and quantity (`/measured/t1-lf/gap_mm`, `/simulated/t1-lf/gap_mm`,
//! …, message `{"value": x}`), the speed (`/measured/speed_mps`), and a measured run's raw
//! classic CAN frames as ROS 2 `can_msgs/msg/Frame` (`/measured/can`). Log times are ns since
//! the Unix epoch from the run's absolute start; a simulated run (no clock of its own) takes
//! the start of the first measured run exported with it, so the two overlay.

use crate::frame::CanFrame;
use crate::mcap_ros2::{encode_frame, FRAME_MSGDEF, FRAME_SCHEMA};
use guidance_run::{files, Manifest, RunKind};
use std::collections::BTreeMap;
use std::path::Path;

#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    #[error("{0}")]
    Input(String),
    #[error("{path}: {message}")]
    Output { path: String, message: String },
    #[error(transparent)]
    Write(#[from] guidance_run::RunDirError),
}

#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct ExportSummary {
    pub out: String,
    pub messages: u64,
    /// Messages per topic.
    pub topics: BTreeMap<String, u64>,
    pub can_fd_left_out: u64,
}

const VALUE_SCHEMA: &str = r#"{"type":"object","title":"value","properties":{"value":{"type":"number"}},"required":["value"]}"#;

struct Pending {
    log_time: u64,
    topic: String,
    json: bool,
    data: Vec<u8>,
}

fn input(path: &Path, e: impl std::fmt::Display) -> ExportError {
    ExportError::Input(format!("{}: {e}", path.display()))
}

pub fn export_runs(runs: &[&Path], out: &Path) -> Result<ExportSummary, ExportError> {
    let mut manifests = Vec::new();
    for run in runs {
        let m = Manifest::read(&run.join(files::MANIFEST)).map_err(ExportError::Input)?;
        manifests.push(m);
    }
    let shared_start = manifests
        .iter()
        .find(|m| m.kind == RunKind::Measured)
        .and_then(|m| m.start_unix_ns)
        .unwrap_or(0);
    let mut kinds_seen: BTreeMap<String, usize> = BTreeMap::new();
    let mut pending = Vec::new();
    let mut summary = ExportSummary {
        out: out.display().to_string(),
        ..Default::default()
    };
    for (run, m) in runs.iter().zip(&manifests) {
        let n = kinds_seen.entry(m.kind.name().to_string()).or_insert(0);
        *n += 1;
        let prefix = if *n == 1 {
            format!("/{}", m.kind)
        } else {
            format!("/{}{}", m.kind, n)
        };
        let start = m.start_unix_ns.unwrap_or(shared_start);
        let at = |t_s: f64| (start as f64 + t_s * 1e9).round().max(0.0) as u64;
        let units_path = run.join(files::UNITS);
        if units_path.exists() {
            let rows = guidance_run::read_units(&units_path).map_err(|e| input(&units_path, e))?;
            for r in &rows {
                for (q, v) in [
                    ("gap_mm", r.gap_mm),
                    ("current_a", r.current_a),
                    ("voltage_v", r.voltage_v),
                    ("accel_mps2", r.accel_mps2),
                    ("force_n", r.force_n),
                ] {
                    if let Some(v) = v.filter(|v| v.is_finite()) {
                        pending.push(Pending {
                            log_time: at(r.t_s),
                            topic: format!("{prefix}/{}/{q}", r.unit),
                            json: true,
                            data: format!("{{\"value\":{v}}}").into_bytes(),
                        });
                    }
                }
            }
        }
        let speed_path = run.join(files::SPEED);
        if speed_path.exists() {
            for s in guidance_run::read_speed(&speed_path).map_err(|e| input(&speed_path, e))? {
                pending.push(Pending {
                    log_time: at(s.t_s),
                    topic: format!("{prefix}/speed_mps"),
                    json: true,
                    data: format!("{{\"value\":{}}}", s.speed_mps).into_bytes(),
                });
            }
        }
        let frames_path = run.join(files::FRAMES);
        if frames_path.exists() {
            let frames =
                guidance_run::read_frames(&frames_path).map_err(|e| input(&frames_path, e))?;
            for stored in &frames {
                let mut f = CanFrame::new(stored.t_ns, 0);
                f.id = stored.id;
                f.extended = stored.extended;
                f.fd = stored.fd;
                f.remote = stored.remote;
                f.error = stored.error;
                f.dlc = stored.dlc;
                f.len = stored.data.len().min(64) as u8;
                f.data[..f.len as usize].copy_from_slice(&stored.data[..f.len as usize]);
                match encode_frame(&f, &stored.bus) {
                    Some(cdr) => pending.push(Pending {
                        log_time: f.t_ns.max(0) as u64,
                        topic: format!("{prefix}/can"),
                        json: false,
                        data: cdr,
                    }),
                    None => summary.can_fd_left_out += 1,
                }
            }
        }
    }
    // Replay wants time order; ties keep the runs' order.
    pending.sort_by_key(|p| p.log_time);
    let oerr = |e: mcap::McapError| ExportError::Output {
        path: out.display().to_string(),
        message: e.to_string(),
    };
    // Written under a temporary name and renamed when whole, like every output.
    guidance_run::write_file_atomically::<ExportError>(out, is_guidance_mcap, |file| {
        let mut w = mcap::WriteOptions::new()
            .library("guidance")
            .create(file)
            .map_err(oerr)?;
        let json_schema = w
            .add_schema("value", "jsonschema", VALUE_SCHEMA.as_bytes())
            .map_err(oerr)?;
        let can_schema = w
            .add_schema(FRAME_SCHEMA, "ros2msg", FRAME_MSGDEF.as_bytes())
            .map_err(oerr)?;
        let mut channels: BTreeMap<String, u16> = BTreeMap::new();
        for (seq, p) in pending.iter().enumerate() {
            let ch = match channels.get(&p.topic) {
                Some(&c) => c,
                None => {
                    let c = if p.json {
                        w.add_channel(json_schema, &p.topic, "json", &Default::default())
                    } else {
                        w.add_channel(can_schema, &p.topic, "cdr", &Default::default())
                    }
                    .map_err(oerr)?;
                    channels.insert(p.topic.clone(), c);
                    c
                }
            };
            w.write_to_known_channel(
                &mcap::records::MessageHeader {
                    channel_id: ch,
                    sequence: seq as u32,
                    log_time: p.log_time,
                    publish_time: p.log_time,
                },
                &p.data,
            )
            .map_err(oerr)?;
            *summary.topics.entry(p.topic.clone()).or_default() += 1;
            summary.messages += 1;
        }
        w.finish().map_err(oerr)?;
        Ok(())
    })?;
    Ok(summary)
}

/// An MCAP file guidance wrote: its Header record (the first after the magic) names
/// `guidance` as its library. Anything else, or a file too short to tell, is not.
pub fn is_guidance_mcap(path: &Path) -> bool {
    use std::io::Read;
    let mut head = [0u8; 512];
    let Ok(n) = std::fs::File::open(path).and_then(|mut f| f.read(&mut head)) else {
        return false;
    };
    let b = &head[..n];
    // magic (8), opcode 0x01, record length u64, profile (u32 length + bytes), library.
    let field = |at: usize| -> Option<(&[u8], usize)> {
        let len = u32::from_le_bytes(b.get(at..at + 4)?.try_into().ok()?) as usize;
        Some((b.get(at + 4..at + 4 + len)?, at + 4 + len))
    };
    if b.get(..8) != Some(&b"\x89MCAP0\r\n"[..]) || b.get(8) != Some(&0x01) {
        return false;
    }
    let Some((_, at)) = field(17) else {
        return false;
    };
    field(at).is_some_and(|(library, _)| library == b"guidance")
}

//! The live picture in Foxglove, through its official SDK (the `foxglove` crate): served over
//! its WebSocket protocol (`--foxglove HOST:PORT`) and written to an MCAP (`--mcap FILE`), the
//! same channels in both. A JSON channel per unit (`/units/t1-lf`: gap, current, voltage), the
//! speed (`/speed`), each magnet end's gap and margin (`/ends/t1-l/front`), and the alerts as
//! the well-known `foxglove.Log` (`/alerts`). Messages are stamped with the log's clock, so
//! they overlay `export-mcap`'s channels of the same run.

use crate::WatchError;
use foxglove::messages::{log::Level, Log, Timestamp};
use foxglove::{Channel, Context, PartialMetadata, RawChannel, Schema};
use guidance_run::AlertRow;
use std::io::BufWriter;
use std::path::Path;
use std::sync::Arc;

const UNIT_SCHEMA: &str = r#"{"type":"object","title":"guidance unit","properties":{"gap_mm":{"type":"number","description":"gap at the sensor, its installation offset removed, single-frame spikes dropped, mm"},"current_a":{"type":"number"},"voltage_v":{"type":"number"}}}"#;
const SPEED_SCHEMA: &str = r#"{"type":"object","title":"guidance speed","properties":{"speed_kmh":{"type":"number"},"distance_m":{"type":"number"}}}"#;
const END_SCHEMA: &str = r#"{"type":"object","title":"guidance magnet end","properties":{"gap_mm":{"type":"number","description":"end gap, sensor offsets removed, mm"},"margin_mm":{"type":"number","description":"gap minus the clearance, mm"}}}"#;

/// The MCAP's metadata record that says guidance wrote it (the SDK names itself as the
/// file's library), so a later `--mcap` may replace it.
pub const MCAP_METADATA: &str = "guidance";

pub struct FoxgloveSink {
    ctx: Arc<Context>,
    server: Option<foxglove::WebSocketServerHandle>,
    mcap: Option<foxglove::McapWriterHandle<BufWriter<std::fs::File>>>,
    units: Vec<Arc<RawChannel>>,
    speed: Arc<RawChannel>,
    ends: Vec<[Arc<RawChannel>; 2]>,
    alerts: Channel<Log>,
}

fn channel(
    ctx: &Arc<Context>,
    topic: &str,
    name: &str,
    schema: &'static str,
) -> Result<Arc<RawChannel>, WatchError> {
    ctx.channel_builder(topic)
        .message_encoding("json")
        .schema(Schema::new(name, "jsonschema", schema.as_bytes()))
        .build_raw()
        .map_err(|e| WatchError::Usage(format!("foxglove channel {topic}: {e}")))
}

fn meta(t_log_ns: i64) -> PartialMetadata {
    PartialMetadata::with_log_time(t_log_ns.max(0) as u64)
}

impl FoxgloveSink {
    /// The channels of `units` and `ends` (`t1-l front`), served at `serve` (host, port; port
    /// 0 picks a free one) and/or written to `mcap`.
    pub fn start(
        serve: Option<(&str, u16)>,
        mcap: Option<&Path>,
        units: &[String],
        ends: &[[String; 2]],
    ) -> Result<Self, WatchError> {
        let ctx = Context::new();
        let mcap = match mcap {
            None => None,
            Some(p) => {
                let file = std::fs::File::create(p).map_err(|source| WatchError::Io {
                    path: p.display().to_string(),
                    source,
                })?;
                let h = foxglove::McapWriter::new()
                    .context(&ctx)
                    .create(BufWriter::new(file))
                    .map_err(|e| WatchError::Usage(format!("{}: {e}", p.display())))?;
                let mut m = std::collections::BTreeMap::new();
                m.insert("tool".to_string(), "guidance watch".to_string());
                m.insert("version".to_string(), env!("CARGO_PKG_VERSION").to_string());
                h.write_metadata(MCAP_METADATA, m)
                    .map_err(|e| WatchError::Usage(format!("{}: {e}", p.display())))?;
                Some(h)
            }
        };
        let server = match serve {
            None => None,
            Some((host, port)) => Some(
                foxglove::WebSocketServer::new()
                    .name("guidance watch")
                    .context(&ctx)
                    .bind(host, port)
                    .start_blocking()
                    .map_err(|e| WatchError::Usage(format!("--foxglove {host}:{port}: {e}")))?,
            ),
        };
        let units = units
            .iter()
            .map(|u| channel(&ctx, &format!("/units/{u}"), "guidance.Unit", UNIT_SCHEMA))
            .collect::<Result<_, _>>()?;
        let speed = channel(&ctx, "/speed", "guidance.Speed", SPEED_SCHEMA)?;
        let ends = ends
            .iter()
            .map(|[f, b]| -> Result<[Arc<RawChannel>; 2], WatchError> {
                let topic = |e: &str| format!("/ends/{}", e.replace(' ', "/"));
                Ok([
                    channel(&ctx, &topic(f), "guidance.End", END_SCHEMA)?,
                    channel(&ctx, &topic(b), "guidance.End", END_SCHEMA)?,
                ])
            })
            .collect::<Result<_, _>>()?;
        let alerts = ctx.channel_builder("/alerts").build::<Log>();
        Ok(FoxgloveSink {
            ctx,
            server,
            mcap,
            units,
            speed,
            ends,
            alerts,
        })
    }

    /// The port the WebSocket server listens on.
    pub fn port(&self) -> Option<u16> {
        self.server.as_ref().map(|s| s.port())
    }

    pub fn unit(
        &self,
        unit: usize,
        t_log_ns: i64,
        gap: Option<f64>,
        current: Option<f64>,
        voltage: Option<f64>,
    ) {
        let c = &self.units[unit];
        if !c.has_sinks() {
            return;
        }
        let msg = serde_json::json!({"gap_mm": gap, "current_a": current, "voltage_v": voltage});
        c.log_with_meta(msg.to_string().as_bytes(), meta(t_log_ns));
    }

    pub fn speed(&self, t_log_ns: i64, kmh: Option<f64>, distance_m: Option<f64>) {
        if !self.speed.has_sinks() {
            return;
        }
        let msg = serde_json::json!({"speed_kmh": kmh, "distance_m": distance_m});
        self.speed
            .log_with_meta(msg.to_string().as_bytes(), meta(t_log_ns));
    }

    pub fn end(&self, magnet: usize, k: usize, t_log_ns: i64, gap_mm: f64, margin_mm: f64) {
        let c = &self.ends[magnet][k];
        if !c.has_sinks() {
            return;
        }
        let msg = serde_json::json!({"gap_mm": gap_mm, "margin_mm": margin_mm});
        c.log_with_meta(msg.to_string().as_bytes(), meta(t_log_ns));
    }

    pub fn alert(&self, a: &AlertRow, t_log_ns: i64) {
        let level = match a.kind.as_str() {
            crate::kind::CLEARANCE => Level::Error,
            crate::kind::WATCH | crate::kind::WORSE | crate::kind::SILENT => Level::Warning,
            _ => Level::Info,
        };
        let t = t_log_ns.max(0) as u64;
        let log = Log {
            timestamp: Some(Timestamp::new(
                (t / 1_000_000_000) as u32,
                (t % 1_000_000_000) as u32,
            )),
            level: level as i32,
            message: a.message.clone(),
            name: "guidance watch".into(),
            file: a
                .end
                .clone()
                .or_else(|| a.unit.clone())
                .unwrap_or_else(|| a.kind.clone()),
            line: 0,
        };
        self.alerts.log_with_meta(&log, meta(t_log_ns));
    }

    /// Stops serving and closes the MCAP (its summary written).
    pub fn close(self) -> Result<(), WatchError> {
        if let Some(s) = self.server {
            let _ = s.stop();
        }
        if let Some(m) = self.mcap {
            m.close()
                .map_err(|e| WatchError::Usage(format!("the MCAP: {e}")))?;
        }
        drop(self.ctx);
        Ok(())
    }
}

/// An MCAP `watch --mcap` wrote: its first records carry the `guidance` metadata record.
pub fn is_watch_mcap(path: &Path) -> bool {
    use std::io::Read;
    let mut head = vec![0u8; 1 << 16];
    let Ok(n) = std::fs::File::open(path).and_then(|mut f| f.read(&mut head)) else {
        return false;
    };
    let b = &head[..n];
    if b.get(..8) != Some(&b"\x89MCAP0\r\n"[..]) {
        return false;
    }
    // Records: opcode u8, length u64, body. Metadata (0x0C): name (u32 length + bytes), ...
    let mut at = 8;
    while let Some(op) = b.get(at) {
        let Some(len) = b.get(at + 1..at + 9) else {
            return false;
        };
        let len = u64::from_le_bytes(len.try_into().expect("8 bytes")) as usize;
        let body = at + 9;
        if *op == 0x0C {
            let name_len = b
                .get(body..body + 4)
                .map(|l| u32::from_le_bytes(l.try_into().expect("4 bytes")) as usize);
            return name_len.and_then(|l| b.get(body + 4..body + 4 + l))
                == Some(MCAP_METADATA.as_bytes());
        }
        at = body.saturating_add(len);
    }
    false
}

//! `guidance capture` and `guidance replay`: live SocketCAN (untested here: no CAN sockets in
//! the build machine's kernel; the conversions and timing they use are tested in ingest).

use crate::exit::Failure;
use crate::progress::Progress;
use anyhow::Result;
use std::path::PathBuf;
#[cfg(target_os = "linux")]
use {
    anyhow::Context,
    guidance_ingest::live::{from_socket, to_socket},
    guidance_ingest::replay::{Rate, Schedule},
    guidance_ingest::{candump, BusNames},
    socketcan::{CanFdSocket, Socket},
    std::io::{BufRead, Write},
    std::time::{Instant, SystemTime, UNIX_EPOCH},
};

#[derive(clap::Args)]
#[cfg_attr(not(target_os = "linux"), allow(dead_code))]
pub struct CaptureArgs {
    /// SocketCAN interface, e.g. can0.
    #[arg(long)]
    iface: String,
    /// candump -l log to write.
    #[arg(long)]
    out: PathBuf,
    /// Stop after this many frames (default: until interrupted).
    #[arg(long)]
    count: Option<u64>,
}

#[derive(clap::Args)]
#[cfg_attr(not(target_os = "linux"), allow(dead_code))]
pub struct ReplayArgs {
    /// candump -l log to send.
    log: PathBuf,
    /// SocketCAN interface, e.g. vcan0.
    #[arg(long)]
    iface: String,
    /// Time factor: 2.0 replays twice as fast.
    #[arg(long, default_value_t = 1.0, conflicts_with = "max")]
    rate: f64,
    /// As fast as the bus accepts frames.
    #[arg(long)]
    max: bool,
}

#[cfg(target_os = "linux")]
pub fn capture(args: CaptureArgs) -> Result<i32> {
    let sock = CanFdSocket::open(&args.iface).map_err(|e| {
        Failure::Io(format!(
            "{}: cannot open SocketCAN interface: {e}",
            args.iface
        ))
    })?;
    let file = std::fs::File::create(&args.out)
        .with_context(|| format!("{}: cannot create log", args.out.display()))?;
    let mut out = std::io::BufWriter::new(file);
    let mut line = String::new();
    let mut n = 0u64;
    while args.count.is_none_or(|c| n < c) {
        let frame = sock
            .read_frame()
            .map_err(|e| Failure::Io(format!("{}: read failed: {e}", args.iface)))?;
        let t_ns = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map(|d| d.as_nanos() as i64)
            .unwrap_or(0);
        line.clear();
        candump::format_line(&from_socket(&frame, t_ns), &args.iface, &mut line);
        out.write_all(line.as_bytes())
            .with_context(|| format!("{}: write failed", args.out.display()))?;
        n += 1;
    }
    out.flush()?;
    Ok(crate::exit::OK)
}

#[cfg(target_os = "linux")]
pub fn replay(args: ReplayArgs, progress: &Progress) -> Result<i32> {
    if !args.max && !(args.rate.is_finite() && args.rate > 0.0) {
        return Err(Failure::Usage("--rate must be a positive number".into()).into());
    }
    let file = std::fs::File::open(&args.log)
        .with_context(|| format!("{}: cannot open log", args.log.display()))?;
    let size = file.metadata().map(|m| m.len()).unwrap_or(0);
    let sock = CanFdSocket::open(&args.iface).map_err(|e| {
        Failure::Io(format!(
            "{}: cannot open SocketCAN interface: {e}",
            args.iface
        ))
    })?;
    let mut schedule = Schedule::new(if args.max {
        Rate::Max
    } else {
        Rate::Factor(args.rate)
    });
    let bar = progress.bytes(size, "replay");
    let start = Instant::now();
    let mut buses = BusNames::default();
    let (mut sent, mut skipped) = (0u64, 0u64);
    for (i, line) in std::io::BufReader::new(file).split(b'\n').enumerate() {
        let line = line?;
        bar.inc(line.len() as u64 + 1);
        let text = guidance_ingest::text::trim_end(&line);
        if text.is_empty() {
            continue;
        }
        let frame = match candump::parse_line(text, i as u64 + 1, &mut buses) {
            Ok(f) => f,
            Err(r) => {
                eprintln!("{}:{r}", args.log.display());
                skipped += 1;
                continue;
            }
        };
        let due = schedule.due(frame.t_ns);
        if let Some(wait) = due.checked_sub(start.elapsed()) {
            std::thread::sleep(wait);
        }
        match to_socket(&frame) {
            Some(f) => {
                sock.write_frame(&f)
                    .map_err(|e| Failure::Io(format!("{}: write failed: {e}", args.iface)))?;
                sent += 1;
            }
            None => skipped += 1,
        }
    }
    bar.finish_and_clear();
    eprintln!("{sent} frames sent, {skipped} lines skipped");
    Ok(crate::exit::OK)
}

/// Elsewhere the subcommands exist, and say why they cannot run.
#[cfg(not(target_os = "linux"))]
pub fn capture(args: CaptureArgs) -> Result<i32> {
    Err(linux_only("capture", &args.iface))
}

#[cfg(not(target_os = "linux"))]
pub fn replay(args: ReplayArgs, _progress: &Progress) -> Result<i32> {
    Err(linux_only("replay", &args.iface))
}

#[cfg(not(target_os = "linux"))]
fn linux_only(command: &str, iface: &str) -> anyhow::Error {
    Failure::Usage(format!(
        "{iface}: `guidance {command}` needs Linux SocketCAN, and this build is for {}; \
         record with the bus vendor's tool and `guidance ingest` the log",
        std::env::consts::OS
    ))
    .into()
}

//! A SocketCAN interface as the watch's source (Linux), through the conversion `capture` uses
//! (`guidance_ingest::live::from_socket`), each frame stamped with the wall clock on arrival.
//!
//! Untested against a bus here: this machine's kernel has no CAN sockets. The frame conversion
//! is ingest's, tested there; the watch behind it is the one `--follow` tests.

use crate::follow::Event;
use crate::WatchError;
use guidance_ingest::live::from_socket;
use guidance_ingest::{BusNames, Record};
use socketcan::{CanFdSocket, Socket};
use std::time::Duration;

pub struct Iface {
    name: String,
    sock: CanFdSocket,
    ordinal: u64,
}

impl Iface {
    pub fn open(name: &str) -> Result<Self, WatchError> {
        let io = |source| WatchError::Io {
            path: name.to_string(),
            source,
        };
        let sock = CanFdSocket::open(name).map_err(io)?;
        // The loop checks for a stop and flushes between reads.
        sock.set_read_timeout(Duration::from_millis(20))
            .map_err(io)?;
        Ok(Iface {
            name: name.to_string(),
            sock,
            ordinal: 0,
        })
    }

    pub fn name(&self) -> &str {
        &self.name
    }

    /// The frames waiting on the socket (at most a few hundred), as records.
    pub fn poll(
        &mut self,
        buses: &mut BusNames,
        out: &mut Vec<Record>,
    ) -> Result<Event, WatchError> {
        let bus = buses.intern(self.name.as_bytes());
        for _ in 0..512 {
            match self.sock.read_frame() {
                Ok(frame) => {
                    let t_ns = std::time::SystemTime::now()
                        .duration_since(std::time::UNIX_EPOCH)
                        .map_or(0, |d| d.as_nanos() as i64);
                    self.ordinal += 1;
                    let mut f = from_socket(&frame, t_ns);
                    f.bus = bus;
                    f.line = self.ordinal;
                    out.push(Record::Frame(f));
                }
                Err(e)
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                    ) =>
                {
                    break
                }
                Err(source) => {
                    return Err(WatchError::Io {
                        path: self.name.clone(),
                        source,
                    })
                }
            }
        }
        // The socket's read already waited: the loop need not sleep as well.
        Ok(Event::Grew)
    }
}

//! Live SocketCAN capture and replay through the `socketcan` crate.
//!
//! Untested against a real bus here: the build machine's kernel has no CAN sockets. The frame
//! conversions below are tested; timing is [`crate::replay`]'s.

use crate::frame::{dlc_for_len, CanFrame};
use socketcan::{CanAnyFrame, CanDataFrame, CanFdFrame, CanRemoteFrame, EmbeddedFrame, Frame};

const CAN_EFF_FLAG: u32 = 0x8000_0000;

/// A received socket frame as our frame (timestamp supplied by the caller).
pub fn from_socket(frame: &CanAnyFrame, t_ns: i64) -> CanFrame {
    let mut f = CanFrame::new(t_ns, 0);
    let word = frame.id_word();
    f.extended = word & CAN_EFF_FLAG != 0;
    f.id = word & if f.extended { 0x1fff_ffff } else { 0x7ff };
    let data: &[u8] = match frame {
        CanAnyFrame::Normal(d) => d.data(),
        CanAnyFrame::Remote(r) => {
            f.remote = true;
            f.dlc = r.dlc() as u8;
            &[]
        }
        CanAnyFrame::Error(e) => {
            f.error = true;
            f.id = word & 0x1fff_ffff;
            f.extended = true;
            e.data()
        }
        CanAnyFrame::Fd(d) => {
            f.fd = true;
            f.brs = d.is_brs();
            f.esi = d.is_esi();
            d.data()
        }
    };
    f.len = data.len() as u8;
    f.data[..data.len()].copy_from_slice(data);
    if !f.remote {
        f.dlc = dlc_for_len(data.len()).unwrap_or(8);
    }
    f
}

/// Our frame as a socket frame; `None` for error frames (they are not sent) or bad lengths.
pub fn to_socket(f: &CanFrame) -> Option<CanAnyFrame> {
    if f.error {
        return None;
    }
    let id: socketcan::Id = if f.extended {
        socketcan::ExtendedId::new(f.id)?.into()
    } else {
        socketcan::StandardId::new(u16::try_from(f.id).ok()?)?.into()
    };
    if f.fd {
        let mut frame = CanFdFrame::new(id, f.payload())?;
        frame.set_brs(f.brs);
        frame.set_esi(f.esi);
        return Some(CanAnyFrame::Fd(frame));
    }
    if f.remote {
        return CanRemoteFrame::new_remote(id, f.dlc as usize).map(CanAnyFrame::Remote);
    }
    CanDataFrame::new(id, f.payload()).map(CanAnyFrame::Normal)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_survive_the_socket_conversion() {
        let mut classic = CanFrame::new(5, 0);
        classic.id = 0x123;
        classic.len = 3;
        classic.dlc = 3;
        classic.data[..3].copy_from_slice(&[1, 2, 3]);
        let mut ext = classic;
        ext.id = 0x0d00_0000;
        ext.extended = true;
        let mut fd = classic;
        fd.fd = true;
        fd.brs = true;
        fd.len = 12;
        fd.dlc = 9;
        let mut remote = CanFrame::new(5, 0);
        remote.id = 0x281;
        remote.remote = true;
        remote.dlc = 4;
        for f in [classic, ext, fd, remote] {
            let back = from_socket(&to_socket(&f).unwrap(), 5);
            assert_eq!(back, f);
        }
    }
}

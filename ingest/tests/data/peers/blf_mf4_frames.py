"""Peer vectors for the BLF and MF4 readers, from python-can 4.6 (asammdf 8.8 under MF4Writer).

1. `python3 blf_mf4_frames.py frames IN.{blf,mf4} OUT.csv`: every frame as python-can's
   LogReader reads it back (the peer's reading of the file).
2. `python3 blf_mf4_frames.py errors STEM`: writes STEM.blf and STEM.mf4 holding classic,
   extended, remote, CAN FD (BRS, ESI) and error frames on channels 1 and 2, then their
   frame CSVs STEM.blf.csv, STEM.mf4.csv.
CSV columns: t_rel_s (since the first frame), channel, id, extended, remote, fd, brs, esi,
error, dlc (payload length, as python-can reports it), data (hex)."""
import sys
import can


def dump(path, out):
    msgs = list(can.LogReader(path))
    t0 = msgs[0].timestamp
    with open(out, "w") as f:
        f.write("t_rel_s,channel,id,extended,remote,fd,brs,esi,error,dlc,data\n")
        for m in msgs:
            f.write(f"{m.timestamp - t0:.9f},{m.channel},{m.arbitration_id},{int(m.is_extended_id)},"
                    f"{int(m.is_remote_frame)},{int(m.is_fd)},{int(m.bitrate_switch)},"
                    f"{int(m.error_state_indicator)},{int(m.is_error_frame)},{m.dlc},{bytes(m.data).hex()}\n")


def errors(stem):
    t = 1_700_000_100.0
    msgs = []
    for i in range(60):
        ch = 1 + i % 2
        k = i % 6
        t += 0.0013 + 0.0001 * (i % 7)
        if k == 0:
            m = can.Message(timestamp=t, arbitration_id=0x123, is_extended_id=False, data=bytes([i, 2, 3]),
                            channel=ch)
        elif k == 1:
            m = can.Message(timestamp=t, arbitration_id=0x1ABCDE0 + i, is_extended_id=True,
                            data=bytes(range(i % 9)), channel=ch)
        elif k == 2:
            m = can.Message(timestamp=t, arbitration_id=0x2BC, is_extended_id=False, is_remote_frame=True, dlc=4,
                            channel=ch)
        elif k == 3:
            m = can.Message(timestamp=t, arbitration_id=0x600, is_extended_id=False, is_fd=True, bitrate_switch=bool(i % 2),
                            error_state_indicator=(i % 4 == 3), data=bytes((i * j) % 256 for j in range(32)),
                            channel=ch)
        elif k == 4:
            m = can.Message(timestamp=t, is_error_frame=True, arbitration_id=0x20000004, is_extended_id=True,
                            data=bytes([0, 0x10, 0, 0, 0, 0, 0, 0]), dlc=8, channel=ch)
        else:
            m = can.Message(timestamp=t, arbitration_id=0x7FF, is_extended_id=False, data=b"", channel=ch)
        msgs.append(m)
    with can.BLFWriter(f"{stem}.blf") as w:
        for m in msgs:
            w.on_message_received(m)
    with can.MF4Writer(f"{stem}.mf4") as w:
        for m in msgs:
            w.on_message_received(m)
    for ext in ("blf", "mf4"):
        dump(f"{stem}.{ext}", f"{stem}.{ext}.csv")


if __name__ == "__main__":
    if sys.argv[1] == "frames":
        dump(sys.argv[2], sys.argv[3])
    else:
        errors(sys.argv[2])

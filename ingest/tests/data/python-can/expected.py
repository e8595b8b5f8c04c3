"""python-can's reading of its own test logs: the expectation of ingest/tests/python_can_suite.rs.

Run from this folder with python-can 4.6.1 installed (`pip install 'python-can==4.6.*'`):

    python3 expected.py

For every .asc, .asc.gz, .blf and .trc file here (python-can's own; not fig20.trc, which
make_fig20_trc.py writes and python_can_suite.rs compares with the candump log) it writes FILE.csv: one row per message
`can.LogReader` yields, in order. Columns:

    timestamp       python-can's timestamp (s): for ASC its default reading (relative_timestamp=True,
                    the seconds of the line); for BLF the header's SYSTEMTIME plus the object's
                    time (0 + time when the header holds no date); for TRC $STARTTIME plus the
                    offset (the offset alone for version 1.0)
    timestamp_abs   ASC only: `ASCReader(relative_timestamp=False)`, the header's date (or the
                    last `Begin Triggerblock` date) plus the seconds, read in UTC; empty elsewhere
    arbitration_id, is_extended_id, is_remote_frame, is_fd, is_error_frame, bitrate_switch,
    error_state_indicator, channel, dlc (python-can's `Message.dlc` as its reader sets it),
    data (hex)

A file python-can fails on gets FILE.csv holding one line `# python-can fails: <error>`.
"""
import glob
import os
import sys
import time

os.environ["TZ"] = "UTC"  # ASCReader reads the header date as local time
time.tzset()

import can  # noqa: E402

COLUMNS = (
    "timestamp,timestamp_abs,arbitration_id,is_extended_id,is_remote_frame,is_fd,"
    "is_error_frame,bitrate_switch,error_state_indicator,channel,dlc,data"
)


def read(path, **kwargs):
    if path.endswith(".asc.gz"):
        import gzip

        with gzip.open(path, "rt") as f:
            return list(can.ASCReader(f, **kwargs))
    if kwargs:
        return list(can.ASCReader(path, **kwargs))
    return list(can.LogReader(path))


def main():
    here = os.path.dirname(os.path.abspath(__file__))
    os.chdir(here)
    names = sorted(
        n
        for ext in ("*.asc", "*.asc.gz", "*.blf", "*.trc")
        for n in glob.glob(ext)
        if n != "fig20.trc"
    )
    for name in names:
        try:
            msgs = read(name)
            absolute = None
            if ".asc" in name:
                absolute = read(name, relative_timestamp=False)
                assert len(absolute) == len(msgs)
        except Exception as e:  # noqa: BLE001: the failure is the answer
            with open(name + ".csv", "w") as f:
                f.write(f"# python-can fails: {type(e).__name__}: {e}\n")
            print(f"{name}: python-can fails: {e}", file=sys.stderr)
            continue
        with open(name + ".csv", "w") as f:
            f.write(COLUMNS + "\n")
            for i, m in enumerate(msgs):
                ts_abs = f"{absolute[i].timestamp:.6f}" if absolute else ""
                f.write(
                    f"{m.timestamp:.6f},{ts_abs},{m.arbitration_id},{int(m.is_extended_id)},"
                    f"{int(m.is_remote_frame)},{int(m.is_fd)},{int(m.is_error_frame)},"
                    f"{int(m.bitrate_switch)},{int(m.error_state_indicator)},{m.channel},"
                    f"{m.dlc},{bytes(m.data).hex()}\n"
                )
        print(f"{name}: {len(msgs)} messages", file=sys.stderr)
    print(f"python-can {can.__version__}", file=sys.stderr)


if __name__ == "__main__":
    main()

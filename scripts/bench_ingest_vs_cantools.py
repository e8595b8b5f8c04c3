#!/usr/bin/env python3
"""Ingest speed against cantools, side by side on one machine (issue #14's target: >= 20x).

Makes an N-frame candump log by repeating ingest/tests/data/peers/peer.log (mux, float32/64,
big-endian, extended ids, 32-byte CAN FD) with its times shifted, then times
  1. cantools 45 in process: each line split into id and data, `Database.decode_message`
     (the frame parse and decode only; nothing written), best of REPEAT; and the same through
     cantools' own candump parser (`cantools.logreader.Parser`);
  2. `guidance ingest LOG --dbc peer.dbc --map none --out DIR` end to end into a whole run
     directory (frames, signals/, rejects, manifest), best of REPEAT, with its peak RSS;
and prints both, their ratio, and the run directory's size against the log's.

usage: python3 scripts/bench_ingest_vs_cantools.py [FRAMES=1000000] [REPEAT=3]
needs: pip install cantools; a release build (cargo build --release)."""
import os, subprocess, sys, tempfile, time

import cantools

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_common import lean_decode, make_log  # noqa: E402

root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
peers = os.path.join(root, "ingest/tests/data/peers")
n = int(sys.argv[1]) if len(sys.argv) > 1 else 1_000_000
repeat = int(sys.argv[2]) if len(sys.argv) > 2 else 3
exe = os.path.join(os.environ.get("CARGO_TARGET_DIR", os.path.join(root, "target")), "release/guidance")

tmp = tempfile.mkdtemp()
log = os.path.join(tmp, "bench.log")
make_log(os.path.join(peers, "peer.log"), n, log)
log_bytes = os.path.getsize(log)

db = cantools.database.load_file(os.path.join(peers, "peer.dbc"), strict=False)
known = {m.frame_id for m in db.messages}


def cantools_decode():
    return lean_decode(db, log)


def cantools_logreader():
    """The same through cantools' own candump parser (`cantools.logreader.Parser`)."""
    t0 = time.perf_counter()
    signals = 0
    with open(log) as f:
        for frame in cantools.logreader.Parser(f):
            if frame.frame_id not in known:
                continue
            try:
                signals += len(db.decode_message(frame.frame_id, frame.data, decode_choices=False))
            except Exception:
                pass
    return time.perf_counter() - t0, signals


def guidance_ingest():
    out = os.path.join(tmp, "run")
    t0 = time.perf_counter()
    # /usr/bin/time reports the ingest's own peak RSS (a forked Python child's would count
    # the interpreter's pages before exec).
    timer = ["/usr/bin/time", "-f", "%M", "-o", os.path.join(tmp, "rss")] if os.path.exists("/usr/bin/time") else []
    r = subprocess.run(timer + [exe, "ingest", log, "--dbc", os.path.join(peers, "peer.dbc"), "--map", "none",
                        "--out", out, "--quiet"], capture_output=True, text=True)
    dt = time.perf_counter() - t0
    if r.returncode != 0:
        sys.exit(f"guidance ingest failed: {r.stderr}")
    size = sum(os.path.getsize(os.path.join(d, f)) for d, _, fs in os.walk(out) for f in fs)
    rss = float(open(os.path.join(tmp, "rss")).read().split()[-1]) / 1024 if timer else float("nan")
    return dt, size, rss


c = [cantools_decode() for _ in range(repeat)]
cl = [cantools_logreader() for _ in range(repeat)]
g = [guidance_ingest() for _ in range(repeat)]
ct, signals = min(c)
gt, size, rss = min(g)
print(f"{n} frames, log {log_bytes / 1e6:.1f} MB; cantools {signals} signals")
print(f"cantools in-process decode: {ct:.2f} s (best of {repeat})")
print(f"guidance ingest, whole run directory: {gt:.2f} s (best of {repeat}), peak RSS {rss:.0f} MiB")
clt, _ = min(cl)
print(f"cantools logreader.Parser + decode: {clt:.2f} s (best of {repeat})")
print(f"ratio: {ct / gt:.1f}x cantools' decode on split lines, {clt / gt:.1f}x through its log parser")
print(f"run directory {size / 1e6:.1f} MB = {size / log_bytes:.2f} of the log")

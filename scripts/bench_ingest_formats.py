#!/usr/bin/env python3
"""Ingest speed and peak memory per log format, side by side in one run (issue #25, item 4).

Makes an N-frame candump log the way scripts/bench_ingest_vs_cantools.py does (repeating
ingest/tests/data/peers/peer.log with its times shifted; DBC peer.dbc: mux, float32/64,
big-endian, extended ids, 32-byte CAN FD, remote frames, ids the DBC lacks), then writes the same
frames, in one pass of python-can's `can.LogReader`, with python-can's writers:
  - BLF   `can.BLFWriter` (its default zlib compression; classic, remote and CAN FD frames),
  - TRC   `can.TRCWriter` (PEAK TRC 2.1); python-can 4.6 cannot write CAN FD or remote frames
          to TRC and drops them (with a warning per frame, silenced here): the TRC holds fewer
          frames, and the script says how many;
  - MF4   `can.MF4Writer` (asammdf, MDF 4.10 bus logging, compression 2 = transposed deflate).
          Its `on_message_received` calls asammdf's `MDF.extend` once per frame (a few thousand
          frames/s, most of an hour at 10M frames), so by default the writer's per-frame
          `extend` calls are gathered and handed to that same `extend` 65536 records at a time:
          the same records (python-can fills them), groups, header and `save`, only fewer
          extend calls; `save` re-blocks the data either way (at 300000 frames both files held
          the same records in the same 4 MiB DZ blocks). BENCH_MF4_PLAIN=1 uses the unmodified
          per-frame writer.
Channels are numbered 1 and 2 in every file (candump's can0, can1).

Then it times, in REPEAT rounds of each measure once (interleaved, so that a slow spell of this
shared host falls on every measure alike), each figure the best of its REPEAT runs,
  1. `guidance ingest LOG --dbc peer.dbc --map none --out DIR --quiet` on each of the four logs,
     end to end into a whole run directory (frames, signals/ Parquet, rejects, manifest), best of
     REPEAT, with the peak RSS of the ingest itself (/usr/bin/time -f %M; the maximum over the
     repeats) and its CPU seconds (user + system, the least over the repeats), and prints frames/s per format and BLF/TRC/MF4 frames/s over candump's, with the
     manifest's counts (frames, decoded, undecoded, rejected, signals);
  2. asammdf's `MDF(mf4).extract_bus_logging({"CAN": [(dbc, 0)]})` on the same MF4, every decoded
     value materialised (every channel of the result iterated, its `.samples` read and counted),
     in a child python (time measured inside it, after the imports; peak RSS by /usr/bin/time),
     best of REPEAT, and the guidance-MF4 over asammdf ratio;
  3. cantools' lean loop on the candump log (`line.split()`, `frame.partition('#')`,
     `bytes.fromhex`, `Database.decode_message`; the same loop as `cantools_decode` in
     scripts/bench_ingest_vs_cantools.py), best of REPEAT, and the guidance-candump ratio;
and prints a markdown table of the figures against issue #25's targets (candump >= 20x cantools'
lean loop; MF4 >= 5x asammdf; a binary format (BLF, MF4) not slower in frames/s than candump
text; peak RSS < 200 MiB, a target stated for 10M frames).

usage: python3 scripts/bench_ingest_formats.py [FRAMES=1000000] [REPEAT=3]
env:   GUIDANCE_BIN     the guidance binary (default: $CARGO_TARGET_DIR or target/, release/guidance)
       BENCH_PEERS=0    skip asammdf and cantools (e.g. a 10M-frame run for the memory only)
       BENCH_MF4_PLAIN=1  write the MF4 with python-can's MF4Writer frame by frame (slow)
       BENCH_KEEP=1     keep the temporary directory (logs, run directories); else it is removed
needs: pip install cantools python-can asammdf numpy; a release build (cargo build --release)."""
import json, logging, os, platform, shutil, subprocess, sys, tempfile, time

import asammdf
import can
import cantools

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_common import lean_decode, make_log  # noqa: E402
import numpy as np

root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
peers = os.path.join(root, "ingest/tests/data/peers")
dbc = os.path.join(peers, "peer.dbc")
n = int(sys.argv[1]) if len(sys.argv) > 1 else 1_000_000
repeat = int(sys.argv[2]) if len(sys.argv) > 2 else 3
exe = os.environ.get("GUIDANCE_BIN") or os.path.join(
    os.environ.get("CARGO_TARGET_DIR", os.path.join(root, "target")), "release/guidance")
with_peers = os.environ.get("BENCH_PEERS", "1") != "0"
mf4_plain = os.environ.get("BENCH_MF4_PLAIN", "0") == "1"
keep = os.environ.get("BENCH_KEEP", "0") == "1"
timer_exe = "/usr/bin/time"
if not os.path.exists(timer_exe):
    sys.exit("needs /usr/bin/time (GNU time) for the peak RSS")


def say(*a):
    print(*a, flush=True)


gv = subprocess.run([exe, "--version"], capture_output=True, text=True).stdout.strip()
say(f"load average {open('/proc/loadavg').read().split()[:3]} at the start; python {platform.python_version()}, cantools {cantools.__version__}, python-can {can.__version__}, "
    f"asammdf {asammdf.__version__}, numpy {np.__version__}; {gv} ({exe}); {os.cpu_count()} cpus")

tmp = tempfile.mkdtemp(prefix="bench_formats_")
log = os.path.join(tmp, "bench.log")

# --- 1. the candump log, exactly as bench_ingest_vs_cantools.py makes it ---------------------
t0 = time.perf_counter()
make_log(os.path.join(peers, "peer.log"), n, log)


# --- the same frames as BLF, TRC 2.1 and MF4 with python-can's writers ----------------------
class GatheredMF4Writer(can.MF4Writer):
    """python-can's MF4Writer with its per-frame `MDF.extend(group, [(t, None), (record, None)])`
    calls gathered and passed on to that same `extend` `chunk` records at a time."""

    chunk = 65536

    def __init__(self, *a, **kw):
        super().__init__(*a, **kw)
        self._extend = self._mdf.extend
        self._pending = {}
        self._mdf.extend = self._gather

    def _gather(self, index, sigs):
        ts, recs = self._pending.setdefault(index, ([], []))
        ts.append(sigs[0][0])
        recs.append(sigs[1][0])
        if len(ts) >= self.chunk:
            self._flush(index)

    def _flush(self, index):
        ts, recs = self._pending.pop(index, ([], []))
        if ts:
            self._extend(index, [(np.concatenate(ts), None), (np.concatenate(recs), None)])

    def stop(self):
        for index in sorted(self._pending):
            self._flush(index)
        super().stop()


logging.getLogger("can.io.trc").setLevel(logging.ERROR)  # one warning per dropped FD/remote frame
paths = {"candump": log, "blf": os.path.join(tmp, "bench.blf"), "trc": os.path.join(tmp, "bench.trc"),
         "mf4": os.path.join(tmp, "bench.mf4")}
kinds = {"frames": 0, "fd": 0, "remote": 0, "error": 0}
blf_w = can.BLFWriter(paths["blf"])
trc_w = can.TRCWriter(paths["trc"])
mf4_w = (can.MF4Writer if mf4_plain else GatheredMF4Writer)(paths["mf4"])
for m in can.LogReader(log):
    kinds["frames"] += 1
    kinds["fd"] += m.is_fd
    kinds["remote"] += m.is_remote_frame
    kinds["error"] += m.is_error_frame
    c = can.util.channel2int(m.channel)  # can0 -> 0
    m.channel = c  # BLFWriter and TRCWriter add 1 to an integer channel
    blf_w.on_message_received(m)
    trc_w.on_message_received(m)
    m.channel = c + 1  # MF4Writer writes it as is
    mf4_w.on_message_received(m)
blf_w.stop()
trc_objects = trc_w.msgnr
trc_w.stop()
mf4_w.stop()
with open(paths["blf"], "rb") as f:  # the object count in the BLF file header
    blf_objects = can.io.blf.FILE_HEADER_STRUCT.unpack(f.read(can.io.blf.FILE_HEADER_STRUCT.size))[12]
with asammdf.MDF(paths["mf4"]) as mdf:
    # python-can's groups: CAN_DataFrame, CAN_ErrorFrame, CAN_RemoteFrame (the channel after `time`)
    mf4_groups = {g.channels[1].name: g.channel_group.cycles_nr for g in mdf.groups}
    mf4_objects = sum(mf4_groups.values())
    mf4_fd = int(np.sum(mdf.get("CAN_DataFrame.EDL").samples)) if mf4_groups.get("CAN_DataFrame") else 0
written = {"candump": kinds["frames"], "blf": blf_objects, "trc": trc_objects, "mf4": mf4_objects}
sizes = {k: os.path.getsize(p) for k, p in paths.items()}
say(f"{n} frames made in {time.perf_counter() - t0:.0f} s: {kinds['fd']} CAN FD, {kinds['remote']} remote, "
    f"{kinds['error']} error frames (python-can's reading of the candump log)")
say(f"  candump {sizes['candump'] / 1e6:.1f} MB, {written['candump']} frames")
say(f"  BLF     {sizes['blf'] / 1e6:.1f} MB, {blf_objects} objects (file header)")
say(f"  TRC 2.1 {sizes['trc'] / 1e6:.1f} MB, {trc_objects} frames: TRCWriter dropped "
    f"{kinds['frames'] - trc_objects} ({kinds['fd']} CAN FD, {kinds['remote']} remote: it writes neither)")
say(f"  MF4     {sizes['mf4'] / 1e6:.1f} MB, {mf4_objects} records {mf4_groups}, {mf4_fd} with EDL (CAN FD); "
    f"{'MF4Writer per frame' if mf4_plain else 'MF4Writer, extend calls gathered'}")


# The logs just written are still being written back to disk by the kernel: its writeback
# threads would share the two cores with the first ingests (measured: candump 0.29 s timed
# right after the logs were made, 0.24 s minutes later). Flushed and settled first.
os.sync()
time.sleep(2)

# --- 2. guidance ingest on each format -------------------------------------------------------
def guidance_ingest(fmt):
    out = os.path.join(tmp, f"run_{fmt}")
    rss_file = os.path.join(tmp, "rss")
    t0 = time.perf_counter()
    r = subprocess.run([timer_exe, "-f", "%U %S %M", "-o", rss_file, exe, "ingest", paths[fmt], "--dbc", dbc,
                        "--map", "none", "--out", out, "--quiet"], capture_output=True, text=True)
    dt = time.perf_counter() - t0
    if r.returncode != 0:
        sys.exit(f"guidance ingest {fmt} failed ({r.returncode}): {r.stderr}")
    user, system, rss = (float(x) for x in open(rss_file).read().split()[-3:])
    rss /= 1024
    man = json.load(open(os.path.join(out, "manifest.json")))
    size = sum(os.path.getsize(os.path.join(d, f)) for d, _, fs in os.walk(out) for f in fs)
    return dt, rss, man, size, user + system


# --- 3. asammdf on the MF4 --------------------------------------------------------------------
ASAMMDF_CHILD = r"""
import sys, time
from asammdf import MDF
mf4, dbc = sys.argv[1], sys.argv[2]
t0 = time.perf_counter()
out = MDF(mf4).extract_bus_logging({"CAN": [(dbc, 0)]})
values = channels = 0
for sig in out.iter_channels():  # every decoded signal, its samples read
    values += len(sig.samples)
    channels += 1
print(time.perf_counter() - t0, channels, values)
"""


def asammdf_extract():
    rss_file = os.path.join(tmp, "rss")
    r = subprocess.run([timer_exe, "-f", "%M", "-o", rss_file, sys.executable, "-c", ASAMMDF_CHILD, paths["mf4"], dbc],
                       capture_output=True, text=True)
    if r.returncode != 0:
        sys.exit(f"asammdf failed: {r.stderr}")
    dt, channels, values = r.stdout.split()
    return float(dt), float(open(rss_file).read().split()[-1]) / 1024, int(channels), int(values)


# --- 4. cantools' lean loop on the candump log (as cantools_decode in bench_ingest_vs_cantools.py)
db = cantools.database.load_file(dbc, strict=False)
known = {m.frame_id for m in db.messages}


def cantools_decode():
    return lean_decode(db, log)


# Every measure once a round, REPEAT rounds: a spell of a slow host (this machine is shared)
# falls on each measure alike instead of on whichever ran during it, so the ratios compare
# like with like; each figure is still its best of REPEAT.
guidance_runs = {fmt: [] for fmt in paths}
peer_runs = {"asammdf": [], "cantools": []}
for k in range(repeat):
    for fmt in paths:
        guidance_runs[fmt].append(guidance_ingest(fmt))
    if with_peers:
        peer_runs["asammdf"].append(asammdf_extract())
        peer_runs["cantools"].append(cantools_decode())
    # each round's walls as they come, so a peer that fails later leaves them on record
    walls = [f"{fmt} {guidance_runs[fmt][-1][0]:.3f}" for fmt in paths]
    walls += [f"{p} {r[-1][0]:.2f}" for p, r in peer_runs.items() if r]
    say(f"round {k + 1} of {repeat} (s): " + ", ".join(walls))

g = {}
for fmt in paths:
    runs = guidance_runs[fmt]
    best = min(r[0] for r in runs)
    rss = max(r[1] for r in runs)
    man, size = runs[-1][2], runs[-1][3]
    frames = man["counts"]["frames"]
    cpu = min(r[4] for r in runs)
    g[fmt] = {"t": best, "rss": rss, "frames": frames, "fps": frames / best, "man": man, "size": size, "cpu": cpu}
    c = man["counts"]
    rej = {k: v for k, v in man["details"].get("rejects_by_reason", {}).items() if v}
    und = {k: v for k, v in man["details"].get("undecoded_by_reason", {}).items() if v}
    say(f"guidance {fmt:7s}: {best:6.2f} s (best of {repeat}), {frames / best / 1e6:6.2f} M frames/s, "
        f"{sizes[fmt] / best / 1e6:6.1f} MB/s, CPU {cpu:.2f} s, peak RSS {rss:.0f} MiB; frames {frames} (written {written[fmt]}), "
        f"decoded {c['decoded_frames']}, undecoded {c['undecoded_frames']} {und}, rejected {c['rejected']} {rej}, "
        f"signals {c['signals']}, lost {c['lost_frames']}, backwards {c['timestamps_backwards']}; "
        f"run directory {size / 1e6:.1f} MB")
    if frames != written[fmt]:
        say(f"  !! {fmt}: guidance read {frames} frames, the file holds {written[fmt]}")
for fmt in ("blf", "trc", "mf4"):
    say(f"{fmt} frames/s over candump's: {g[fmt]['fps'] / g['candump']['fps']:.2f}x")

am = ct = None
if with_peers:
    runs = peer_runs["asammdf"]
    am = {"t": min(r[0] for r in runs), "rss": max(r[1] for r in runs), "channels": runs[0][2], "values": runs[0][3]}
    say(f"asammdf extract_bus_logging + every .samples: {am['t']:.2f} s (best of {repeat}), "
        f"{mf4_objects / am['t'] / 1e6:.2f} M frames/s, peak RSS {am['rss']:.0f} MiB; "
        f"{am['channels']} channels, {am['values']} values (guidance: {g['mf4']['man']['counts']['signals']} signals)")
    say(f"guidance MF4 over asammdf: {am['t'] / g['mf4']['t']:.1f}x")
    runs = peer_runs["cantools"]
    ct = {"t": min(r[0] for r in runs), "signals": runs[0][1]}
    say(f"cantools lean loop on the candump: {ct['t']:.2f} s (best of {repeat}), "
        f"{kinds['frames'] / ct['t'] / 1e6:.3f} M frames/s; {ct['signals']} signals "
        f"(guidance: {g['candump']['man']['counts']['signals']})")
    say(f"guidance candump over cantools: {ct['t'] / g['candump']['t']:.1f}x")

# --- the table -----------------------------------------------------------------------------------
def met(ok):
    return "met" if ok else "**not met**"


say("")
say(f"{n} frames, best of {repeat}; {gv}, cantools {cantools.__version__}, python-can {can.__version__}, "
    f"asammdf {asammdf.__version__}, numpy {np.__version__}")
say("")
say("| measure | figure | target | |")
say("| --- | --- | --- | --- |")
if ct:
    r = ct["t"] / g["candump"]["t"]
    say(f"| candump vs cantools lean loop | {r:.1f}x ({g['candump']['t']:.2f} s vs {ct['t']:.2f} s) | >= 20x | {met(r >= 20)} |")
if am:
    r = am["t"] / g["mf4"]["t"]
    say(f"| MF4 vs asammdf extract_bus_logging | {r:.1f}x ({g['mf4']['t']:.2f} s vs {am['t']:.2f} s) | >= 5x | {met(r >= 5)} |")
for fmt in paths:
    e = g[fmt]
    r = e["fps"] / g["candump"]["fps"]
    if fmt in ("blf", "mf4"):
        tgt, ok = ">= candump (binary not slower than text)", met(r >= 1)
    else:
        tgt, ok = "reported", ""
    note = "" if e["frames"] == kinds["frames"] else f", {e['frames']} of {kinds['frames']} frames"
    say(f"| {fmt} frames/s | {e['fps'] / 1e6:.2f} M/s ({r:.2f}x candump{note}) | {tgt} | {ok} |")
for fmt in paths:
    rss = g[fmt]["rss"]
    if n >= 10_000_000:
        tgt, ok = "< 200 MiB at 10M frames", met(rss < 200)
    else:
        tgt, ok = f"< 200 MiB at 10M frames (this run: {n})", "not measured at 10M" if rss < 200 else met(False)
    say(f"| {fmt} peak RSS | {rss:.0f} MiB | {tgt} | {ok} |")
if am:
    say(f"| asammdf peak RSS (for reference) | {am['rss']:.0f} MiB | | |")

say(f"load average {open('/proc/loadavg').read().split()[:3]} at the end (other work on the machine slows every figure)")
if keep:
    say(f"kept {tmp}")
else:
    shutil.rmtree(tmp, ignore_errors=True)

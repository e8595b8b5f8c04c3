"""What the ingest benches share (scripts/bench_ingest_vs_cantools.py,
scripts/bench_ingest_formats.py): the N-frame candump log, and cantools' lean in-process loop
over it, the peer of issue #25's candump ratio (each line split, `frame.partition('#')`,
`bytes.fromhex`, `Database.decode_message`; nothing written)."""
import time


def make_log(peer_log, n, out, span=10.0):
    """`out`: `peer_log`'s lines repeated to `n`, each repetition `span` s later."""
    base = open(peer_log).read().splitlines()
    with open(out, "w") as f:
        k = 0
        while k * len(base) < n:
            for line in base[: n - k * len(base)]:
                t, rest = line[1:].split(")", 1)
                f.write(f"({float(t) + k * span:.6f}){rest}\n")
            k += 1


def lean_decode(db, log):
    """Seconds and decoded signals for the candump `log` with cantools `db`; CAN FD flags
    skipped, remote frames and ids the DBC lacks passed over, as ingest counts them undecoded."""
    known = {m.frame_id for m in db.messages}
    t0 = time.perf_counter()
    signals = 0
    with open(log) as f:
        for line in f:
            frame = line.split()[2]
            fid, _, data = frame.partition("#")
            if data.startswith("#"):
                data = data[2:]  # CAN FD flags nibble
            if data.startswith("R"):
                continue
            i = int(fid, 16)
            if i not in known:
                continue
            try:
                signals += len(db.decode_message(i, bytes.fromhex(data), decode_choices=False))
            except Exception:
                pass
    return time.perf_counter() - t0, signals

#!/usr/bin/env python3
"""cantools' own DBC test corpus, decoded by guidance and by cantools, compared value by value.

For every DBC in DIR (cantools' sdist ships them: `pip download --no-deps --no-binary :all:
cantools==45.1.0`, then `tests/files/dbc`) that cantools loads, writes a candump log of FRAMES
random payloads per message (every multiplexer page value drawn as well), decodes it with
cantools (`decode_message`, scaled, no labels) and with `guidance ingest --map none`, and
compares every signal of every frame: the same signals decoded (mux pages), the same values
(within 1e-9 relative). Prints one line per DBC and the totals; exit 1 if any DBC differs.

usage: python3 scripts/dbc_corpus_peer.py DIR [FRAMES=20]   (pip install cantools pyarrow)
       python3 scripts/dbc_corpus_peer.py DIR FRAMES --vectors OUT NAME.dbc...
the second form writes, for each named DBC, OUT/NAME.dbc, OUT/NAME.log and OUT/NAME.csv
(line, message, signal, value, label: cantools' decode with and without choices), the
vectors `ingest/tests/cantools_corpus.rs` checks in CI."""
import glob, math, os, random, subprocess, sys, tempfile

import cantools
import pyarrow.parquet as pq

root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
exe = os.path.join(os.environ.get("CARGO_TARGET_DIR", os.path.join(root, "target")), "release/guidance")
corpus = sys.argv[1]
per_message = int(sys.argv[2]) if len(sys.argv) > 2 and sys.argv[2].isdigit() else 20
rng = random.Random(1)


def table_file(name):
    return "".join(c if c.isalnum() or c in "_-" else "_" for c in name) + ".parquet"


def branch_values(m, tree):
    """Raw values for the signals of one random branch of the multiplexer tree."""
    values = {}
    for node in tree:
        if isinstance(node, dict):
            for mux, pages in node.items():
                page = rng.choice(sorted(pages))
                values[mux] = page
                values.update(branch_values(m, pages[page]))
        else:
            sig = m.get_signal_by_name(node)
            if sig.is_float:
                values[node] = rng.uniform(-1e3, 1e3)
            elif sig.is_signed:
                values[node] = rng.randrange(-(1 << (sig.length - 1)), 1 << (sig.length - 1))
            else:
                values[node] = rng.randrange(0, 1 << sig.length)
    return values


def frames_for(db):
    """Per message: half random payloads (bad pages and all), half a random branch of its
    multiplexer tree encoded by cantools (so every page is reached)."""
    out = []
    t = 1_700_000_000.0
    for m in db.messages:
        if m.length > 8 and m.length not in (12, 16, 20, 24, 32, 48, 64):
            continue  # no CAN or CAN FD frame has this length: nothing to log
        for k in range(per_message):
            data = bytes(rng.getrandbits(8) for _ in range(m.length))
            if k % 2 == 1 and m.is_multiplexed():
                try:
                    data = m.encode(branch_values(m, m.signal_tree), scaling=False, padding=False, strict=False)
                except Exception:
                    pass
            t += 0.001
            out.append((t, m, data))
    return out


def compare(path):
    try:
        db = cantools.database.load_file(path)  # strict, cantools' default
    except Exception as e:
        return None, f"cantools does not load it ({type(e).__name__})"
    if not db.messages:
        return None, "no messages"
    tmp = tempfile.mkdtemp()
    log = os.path.join(tmp, "x.log")
    frames = frames_for(db)
    expected = []
    with open(log, "w") as f:
        for i, (t, m, data) in enumerate(frames):
            fid = f"{m.frame_id:08X}" if m.is_extended_frame else f"{m.frame_id:03X}"
            sep = "##0" if m.is_fd or len(data) > 8 else "#"
            f.write(f"({t:.6f}) can0 {fid}{sep}{data.hex().upper()}\n")
            try:
                dec = m.decode(data, decode_choices=False)
            except Exception as e:
                dec = None
                if os.environ.get("SHOW_ERRORS"):
                    print(f"  cantools: {m.name}: {e}")
            expected.append((i + 1, m, dec))
    out = os.path.join(tmp, "run")
    r = subprocess.run([exe, "ingest", log, "--dbc", path, "--map", "none", "--out", out, "--quiet"],
                       capture_output=True, text=True)
    if r.returncode not in (0,):
        return False, f"guidance ingest exit {r.returncode}: {r.stderr.strip().splitlines()[-1][:160]}"
    got = {}
    for m in db.messages:
        p = os.path.join(out, "signals", table_file(m.name))
        if not os.path.exists(p):
            continue
        t = pq.read_table(p).to_pylist()
        for row in t:
            got[row["line"]] = (m.name, row)
    bad = []
    for line, m, dec in expected:
        g = got.get(line)
        if dec is None:
            if g is not None:
                bad.append(f"line {line} {m.name}: cantools does not decode, guidance does")
            continue
        if g is None and not dec:
            continue  # a message without signals decodes to nothing, in both
        if g is None:
            bad.append(f"line {line} {m.name}: not decoded by guidance")
            continue
        row = g[1]
        for s in m.signals:
            want = dec.get(s.name)
            have = row.get(s.name)
            if want is None and have is None:
                continue
            if want is None or have is None:
                bad.append(f"line {line} {m.name}.{s.name}: cantools {want}, guidance {have}")
                continue
            w = float(want)
            if not (w == have or (math.isnan(w) and math.isnan(have)) or abs(w - have) <= 1e-9 * max(abs(w), 1e-300)):
                bad.append(f"line {line} {m.name}.{s.name}: cantools {want}, guidance {have}")
    if bad:
        return False, f"{len(bad)} differences, e.g. {bad[0]}"
    return True, f"{len(expected)} frames identical"


def write_vectors(out_dir, names):
    import shutil
    os.makedirs(out_dir, exist_ok=True)
    for name in names:
        path = os.path.join(corpus, name)
        db = cantools.database.load_file(path)
        stem = name[:-4]
        shutil.copy(path, os.path.join(out_dir, name))
        with open(os.path.join(out_dir, stem + ".log"), "w") as log, \
                open(os.path.join(out_dir, stem + ".csv"), "w") as csv:
            csv.write("line,message,signal,value,label\n")
            for i, (t, m, data) in enumerate(frames_for(db)):
                fid = f"{m.frame_id:08X}" if m.is_extended_frame else f"{m.frame_id:03X}"
                sep = "##0" if m.is_fd or len(data) > 8 else "#"
                log.write(f"({t:.6f}) can0 {fid}{sep}{data.hex().upper()}\n")
                try:
                    dec = m.decode(data, decode_choices=False)
                    lab = m.decode(data, decode_choices=True)
                except Exception:
                    continue
                for sig in m.signals:
                    if sig.name in dec:
                        v = dec[sig.name]
                        label = lab[sig.name] if not isinstance(lab[sig.name], (int, float)) else ""
                        csv.write(f"{i + 1},{m.name},{sig.name},{float(v)!r},{label}\n")
        print(f"{name}: vectors written")


if "--vectors" in sys.argv:
    k = sys.argv.index("--vectors")
    write_vectors(sys.argv[k + 1], sys.argv[k + 2:])
    sys.exit(0)

results = []
for path in sorted(glob.glob(os.path.join(corpus, "*.dbc"))):
    ok, why = compare(path)
    results.append((os.path.basename(path), ok, why))
    print(f"{'same' if ok else ('skip' if ok is None else 'DIFF')}  {os.path.basename(path)}: {why}")
loaded = [r for r in results if r[1] is not None]
same = [r for r in loaded if r[1]]
print(f"\n{len(same)} of {len(loaded)} DBCs that cantools loads decode identically ({len(results) - len(loaded)} skipped)")
sys.exit(0 if len(same) == len(loaded) else 1)

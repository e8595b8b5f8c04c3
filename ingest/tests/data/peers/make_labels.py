"""Value-table labels of the peer log, decoded by cantools (`decode_choices=True`).

Writes peer.labels.csv: message, signal, label for every signal of every frame that cantools
decodes, in the order of peer.expected.csv; `label` is empty where the signal has no value table
or its raw value is not in it. Run here with cantools 45.1.0: `python3 make_labels.py`.
"""
import cantools

db = cantools.database.load_file("peer.dbc", strict=True)
by_id = {(m.frame_id, m.is_extended_frame): m for m in db.messages}
rows = []
for line in open("peer.log"):
    parts = line.split()
    if len(parts) != 3 or not parts[0].startswith("("):
        continue
    ident, sep, data = parts[2].partition("#")
    if not sep or data.startswith("R"):
        continue  # a remote frame carries no signals
    if data.startswith("#"):
        data = data[2:]  # CAN FD: `##<flags><data>`
    m = by_id.get((int(ident, 16), len(ident) == 8))
    if m is None:
        continue
    payload = bytes.fromhex(data)
    if len(payload) < m.length:
        continue
    decoded = m.decode(payload, decode_choices=True, scaling=True)
    for sig, v in decoded.items():
        label = v.name if isinstance(v, cantools.database.namedsignalvalue.NamedSignalValue) else ""
        rows.append((m.name, sig, label))
with open("peer.labels.csv", "w") as f:
    f.write("message,signal,label\n")
    for r in rows:
        f.write(",".join(r) + "\n")
print(len(rows), "signals,", sum(1 for r in rows if r[2]), "labelled")

"""The shipped sample's candump log (data/sample/fig20.log) as PEAK TRC 2.1, by python-can 4.6.1's
`can.TRCWriter`: the peer vector of ingest's TRC reader (ingest/tests/python_can_suite.rs compares
the units and speed tables ingest makes from it with those from the candump log).

    python3 make_fig20_trc.py        # writes fig20.trc beside this script

The only change to TRCWriter's output: the header's comment line naming the file is written
with the file name, not this machine's absolute path.
"""
import os

import can

here = os.path.dirname(os.path.abspath(__file__))
log = os.path.join(here, "..", "..", "..", "..", "data", "sample", "fig20.log")
out = os.path.join(here, "fig20.trc")
with can.TRCWriter(out) as w:
    for m in can.CanutilsLogReader(log):
        w.on_message_received(m)
with open(out, newline="") as f:
    text = f.read()
text = text.replace(f";   {out}\r\n", ";   fig20.trc\r\n", 1)
with open(out, "w", newline="") as f:
    f.write(text)
n = sum(1 for _ in can.TRCReader(out))
print(f"{out}: {n} messages, {os.path.getsize(out)} bytes, python-can {can.__version__}")

#!/usr/bin/env bash
# On-CPU seconds of each thread of one `guidance ingest`, from perf samples at 4 kHz (#25).
#
# On a shared host whose CPU is stolen (vmstat's `st` at 30 % under load), wall time says
# little about a pipeline's parallel stages; the seconds each thread was on a core do. On an
# idle 2-core machine the ingest's wall time is about max(reading thread, all threads / 2).
#
# usage: scripts/bench_ingest_threads.sh LOG [DBC] [REPEAT=3]  (needs perf; release build)
# env:   GUIDANCE_BIN (default target/release/guidance)
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
log=$1
dbc=${2:-$root/ingest/tests/data/peers/peer.dbc}
repeat=${3:-3}
bin=${GUIDANCE_BIN:-$root/target/release/guidance}
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
for _ in $(seq "$repeat"); do
  rm -rf "$tmp/out"
  perf record -q -F 4000 -o "$tmp/perf.data" "$bin" ingest "$log" --dbc "$dbc" --map none \
    --out "$tmp/out" --quiet >/dev/null 2>&1
  # The reading thread is the process's own name (the binary's).
  perf script -i "$tmp/perf.data" -F comm,time 2>/dev/null | awk -v main="$(basename "$bin")" '
    { t = $2; sub(":", "", t); if (lo == "" || t < lo) lo = t; if (t > hi) hi = t; c[$1]++; n++ }
    END {
      printf "wall %.2f s, all threads %.2f s: reading thread %.2f s", hi - lo, n / 4000, c[main] / 4000
      for (k in c) if (k != main) printf ", %s %.2f s", k, c[k] / 4000
      print ""
    }'
done

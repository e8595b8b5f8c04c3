#!/usr/bin/env bash
# `guidance campaign` of RUNS synthetic field runs against one `guidance validate` of one of
# them, on this machine's cores, printed as a ratio (issue #26: for 4 runs, at most 3x).
#
# The runs: the shipped sample's profile (fig. 20, 160 s) and truth, each with its own seed,
# start time a day apart and t3-lf's offset moved a little, so that no two logs are alike.
# Each figure is the best of REPEAT; the campaign is run into a fresh folder every time (no
# run reused). KEEP=DIR keeps the logs and outputs in DIR.
#
#   scripts/bench_campaign.sh [RUNS=4] [REPEAT=2] [JOBS=default]   # builds the release binary first
set -euo pipefail
cd "$(dirname "$0")/.."
runs=${1:-4}
repeat=${2:-2}
jobs=${3:-}
cargo build --release --locked --quiet
bin=$(realpath "${CARGO_TARGET_DIR:-target}/release/guidance")
if [ -n "${KEEP:-}" ]; then
  dir=$KEEP; mkdir -p "$dir"
else
  dir=$(mktemp -d)
  trap 'rm -rf "$dir"' EXIT
fi
mkdir -p "$dir/logs"
for k in $(seq 1 "$runs"); do
  start=$((1765000000 + 86400 * k))
  sed -e "s/^bus_start_unix_s = .*/bus_start_unix_s = $start.0/" \
      -e "s/^t3-lf = .*/t3-lf = $(awk -v k="$k" 'BEGIN { printf "%.3f", -1.5 - 0.01 * k }')/" \
      data/sample/fig20-truth.toml > "$dir/logs/run$k.toml"
  "$bin" synth --profile data/sample/fig20-profile.toml --truth "$dir/logs/run$k.toml" \
    --seed $((100 + k)) --quiet --out "$dir/logs/run$k.log"
  rm "$dir/logs/run$k.toml"
done
echo "load average at the start: $(cut -d' ' -f1-3 /proc/loadavg); $(nproc) cores"
best() { sort -g | head -1; }
timed() { # prints wall seconds of the command; fails unless it finished its run
  local t0 t1 rc=0
  t0=$(date +%s.%N)
  "$@" >/dev/null 2>&1 || rc=$?
  t1=$(date +%s.%N)
  # exit 1 (a failed gate) and 2 (a drift) are finished runs; anything else is not a figure
  if [ "$rc" -gt 2 ]; then echo "exit $rc: $*" >&2; return 1; fi
  awk -v a="$t0" -v b="$t1" 'BEGIN { print b - a }'
}
times=""
for r in $(seq 1 "$repeat"); do
  rm -rf "$dir/v"
  times="$times $(timed "$bin" validate "$dir/logs/run1.log" --out "$dir/v" --quiet)"
done
one=$(printf '%s\n' $times | best)
jobs_arg=()
[ -n "$jobs" ] && jobs_arg=(--jobs "$jobs")
times=""
for r in $(seq 1 "$repeat"); do
  rm -rf "$dir/c"
  times="$times $(timed "$bin" campaign "$dir/logs" --out "$dir/c" --quiet "${jobs_arg[@]}")"
done
many=$(printf '%s\n' $times | best)
validated=$(find "$dir/c" -maxdepth 1 -type d -name 'run=*' | wc -l)
[ "$validated" -eq "$runs" ] || { echo "campaign made $validated run folders, not $runs" >&2; exit 1; }
printf 'validate of one run: %.2f s (best of %d)\n' "$one" "$repeat"
printf 'campaign of %d runs (--jobs %s): %.2f s (best of %d)\n' "$runs" "${jobs:-default}" "$many" "$repeat"
printf 'campaign / one validate: %.2fx (target for 4 runs: at most 3x)\n' "$(awk -v a="$many" -v b="$one" 'BEGIN { print a / b }')"
echo "load average at the end: $(cut -d' ' -f1-3 /proc/loadavg)"

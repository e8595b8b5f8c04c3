#!/usr/bin/env bash
# `validate` on a one-hour synthetic run at the sample's bus rate (24 units every 100-200 ms,
# speed every 100 ms: ~600k frames): prints wall time and peak RSS of synth and of validate,
# then the report's size and its load time in headless Chromium (the #28 targets: under
# 10 MB, drawn in under 2 s), where `npm ci --prefix scripts/browser` and Chromium are there.
# KEEP=DIR keeps the run (and its report) in DIR.
# The line is the default curve repeated 31 times (26.7 km: an hour at 25 km/h).
#
#   scripts/bench_validate_hour.sh            # builds the release binary first
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --locked --quiet
bin=${CARGO_TARGET_DIR:-target}/release/guidance
if [ -n "${KEEP:-}" ]; then
  dir=$KEEP; mkdir -p "$dir"
else
  dir=$(mktemp -d)
  trap 'rm -rf "$dir"' EXIT
fi
python3 - "$dir" <<'PY'
import re, sys
d = sys.argv[1]
src = open("data/line/jiading-curve.toml").read()
segs = src[src.index("[[segments]]"):]
out = 'name = "jiading-x31"\nsource = "data/line/jiading-curve.toml repeated 31 times"\n'
for k in range(31):
    out += "\n" + re.sub(r'name = "(\w+)"', lambda m: f'name = "{m.group(1)}_{k}"', segs)
open(f"{d}/line.toml", "w").write(out)
open(f"{d}/profile.toml", "w").write("""[[phases]]
kind = "hold"
duration_s = 12.0
[[phases]]
kind = "ramp"
to_kmh = 25.0
accel_mps2 = 0.25
[[phases]]
kind = "cruise"
duration_s = 3540.0
[[phases]]
kind = "ramp"
to_kmh = 0.0
accel_mps2 = 0.5
[[phases]]
kind = "hold"
duration_s = 12.0
""")
PY
sed -n '/^bus_start/,$p' data/sample/fig20-truth.toml > "$dir/truth.toml"
/usr/bin/time -f "synth: %e s wall, %U s user, peak RSS %M KB" \
  "$bin" synth --profile "$dir/profile.toml" --truth "$dir/truth.toml" --line "$dir/line.toml" \
  --seed 7 --quiet --out "$dir/hour.log"
/usr/bin/time -f "validate: %e s wall, %U s user, peak RSS %M KB" \
  "$bin" validate "$dir/hour.log" --line "$dir/line.toml" --out "$dir/v" --quiet >/dev/null || rc=$?
echo "validate exit ${rc:-0} (0 pass, 1 fail: both are a finished run)"
echo "report.html: $(stat -c %s "$dir/v/report.html") bytes"
if [ -d scripts/browser/node_modules/playwright-core ] && command -v chromium >/dev/null; then
  for k in 1 2 3; do
    node scripts/browser/check_report.mjs "$dir/v/report.html" | python3 -c '
import json, sys
r = json.load(sys.stdin)
print("report in Chromium: loaded in %s ms (plots drawn in %s ms of it), %s charts, %d errors, %d blank, ok %s"
      % (r["load_ms"], r["draw_ms"], r["charts"], len(r["errors"]), len(r["blank"]), r["ok"]))'
  done
fi

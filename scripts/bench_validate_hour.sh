#!/usr/bin/env bash
# `validate` on a one-hour synthetic run at the sample's bus rate (24 units every 100-200 ms,
# speed every 100 ms: ~600k frames): prints wall time and peak RSS of synth and of validate.
# The line is the default curve repeated 31 times (26.7 km: an hour at 25 km/h).
#
#   scripts/bench_validate_hour.sh            # builds the release binary first
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --locked --quiet
bin=${CARGO_TARGET_DIR:-target}/release/guidance
dir=$(mktemp -d)
trap 'rm -rf "$dir"' EXIT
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
  "$bin" validate "$dir/hour.log" --line "$dir/line.toml" --out "$dir/v" --quiet || rc=$?
echo "validate exit ${rc:-0} (0 pass, 1 fail: both are a finished run)"

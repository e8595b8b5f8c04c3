#!/usr/bin/env bash
# scripts/campaign_ray.py against `guidance campaign`: two runs of the sample vehicle (the
# shipped log and one synthetic run from its recipe) validated by Ray tasks on this machine,
# reduced, and the tables compared byte for byte with those `guidance campaign` writes.
# Needs ray (`pip install ray`; PYTHON=/path/to/venv/bin/python to use a venv's) and a release
# build (`cargo build --release --locked`). Not part of `cargo test`: Ray is not a dependency.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
g="$root/target/release/guidance"
py=${PYTHON:-python3}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
mkdir "$work/logs"
cp "$root/data/sample/fig20.log" "$work/logs/day1.log"
"$g" synth --profile "$root/data/sample/fig20-profile.toml" \
  --truth "$root/data/sample/fig20-truth.toml" --seed 7 --quiet --out "$work/logs/day2.log"
cd "$work"
set +e
"$py" "$root/scripts/campaign_ray.py" logs --out ray-campaign --guidance "$g"
ray_code=$?
"$g" campaign logs --out campaign --quiet
code=$?
set -e
echo "campaign_ray.py exit $ray_code, guidance campaign exit $code"
[ "$ray_code" = "$code" ]
for t in runs offsets fit; do
  cmp "ray-campaign/campaign/$t.parquet" "campaign/campaign/$t.parquet"
done
cmp ray-campaign/summary.json campaign/summary.json
echo "ok: the Ray driver's tables and summary are byte-identical to guidance campaign's"

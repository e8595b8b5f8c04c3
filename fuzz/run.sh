#!/usr/bin/env bash
# Runs every fuzz target (or those in $TARGETS) for SECONDS (default 600) and prints execs and
# crashes per target.
# Needs cargo-fuzz (`cargo install cargo-fuzz`); on a stable toolchain RUSTC_BOOTSTRAP=1 stands in for nightly.
# FUZZ_FLAGS=-O builds without debug assertions (another build: each flag set compiles polars anew).
set -u
cd "$(dirname "$0")"
secs=${1:-600}
export RUSTC_BOOTSTRAP=1
for t in ${TARGETS:-candump asc trc mcap blf mf4 decode lines ingest toml_inputs run_dir}; do
  mkdir -p corpus/$t
  # seeds/<target> (committed) start the corpus where random bytes rarely reach, e.g. valid logs
  seeds=""; [ -d "seeds/$t" ] && seeds="seeds/$t"
  touch "fuzz-$t.start"
  cargo fuzz run ${FUZZ_FLAGS:-} "$t" corpus/$t $seeds -- -max_total_time="$secs" -print_final_stats=1 > "fuzz-$t.log" 2>&1
  rc=$?
  execs=$(grep "stat::number_of_executed_units" "fuzz-$t.log" | tail -1 | awk '{print $2}')
  # only this run's finds, not those of earlier runs still in artifacts/
  crashes=$(find artifacts/$t -type f -newer "fuzz-$t.start" 2>/dev/null | wc -l)
  echo "$t: exit $rc, $execs execs in ${secs}s, $crashes crash artifacts"
done

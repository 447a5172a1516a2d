#!/bin/bash
# The whole test suite N times back to back (default 3) with a CPU hog on both cores: the
# process tests must hold on a loaded 2-core machine (issue 18, "No flaky tests").
# Usage: scripts/test-under-hog.sh [N]   (run ./scripts/test-all.sh once first: it installs
# what the tests need). Summary in target/hog/summary.log, each run's output beside it.
set -u
cd "$(dirname "$0")/.."
mkdir -p target/hog
hogs=()
for _ in 1 2; do
  ( while :; do :; done ) &
  hogs+=($!)
done
trap 'kill "${hogs[@]}" 2>/dev/null' EXIT
failures=0
for run in $(seq 1 "${1:-3}"); do
  start=$(date +%s)
  if cargo test --workspace --locked --no-fail-fast > "target/hog/run-$run.log" 2>&1; then
    status=ok
  else
    status=FAILED
    failures=$((failures + 1))
  fi
  passed=$(grep -h "^test result" "target/hog/run-$run.log" | awk '{s += $4} END {print s + 0}')
  echo "run $run: $status, $passed tests passed, $(( $(date +%s) - start )) s" | tee -a target/hog/summary.log
done
exit "$failures"

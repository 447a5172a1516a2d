#!/usr/bin/env bash
# trocar model vs Pinocchio (C++), back to back on the LWR4+ description.
#
#   scripts/bench-vs-pinocchio.sh [URDF] [TIP]
#
# 1. builds bench-cpp/build/pinocchio_bench (scripts/build-pinocchio-bench.sh)
# 2. cargo bench -p trocar-model --bench model -- --noplot   (criterion)
# 3. runs the C++ harness
# 4. prints a Markdown table (criterion median from target/criterion/<id>/new/estimates.json)
#
# Env: BATCHES (C++ harness batches, default 300), CARGO_BENCH_ARGS (extra criterion args),
#      SKIP_CARGO=1 to reuse existing criterion results.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
URDF="${1:-$ROOT/control/robots/lwr4plus.urdf}"
TIP="${2:-tool_tip}"
PY="${PYTHON:-$ROOT/.venv/bin/python}"
[ -x "$PY" ] || PY=python3
OUT_DIR="$ROOT/bench-cpp/build"

"$ROOT/scripts/build-pinocchio-bench.sh"

# Same footing as the C++ harness (-O3 -march=native): native CPU features, in a target dir
# of its own so the changed flags do not invalidate the normal build.
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$ROOT/target/bench-native}"
export RUSTFLAGS="${RUSTFLAGS:--C target-cpu=native}"
if [ -z "${SKIP_CARGO:-}" ]; then
  # shellcheck disable=SC2086
  cargo bench -p trocar-model --bench model -- --noplot ${CARGO_BENCH_ARGS:-}
fi

"$OUT_DIR/pinocchio_bench" "$URDF" "$TIP" --batches "${BATCHES:-300}" > "$OUT_DIR/pinocchio.json"
echo "Pinocchio harness results: $OUT_DIR/pinocchio.json" >&2

TARGET_DIR="$CARGO_TARGET_DIR"
"$PY" "$ROOT/scripts/bench_ratio_table.py" --criterion-dir "$TARGET_DIR/criterion" \
  --pinocchio "$OUT_DIR/pinocchio.json"

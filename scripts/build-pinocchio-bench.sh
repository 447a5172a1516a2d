#!/usr/bin/env bash
# Build bench-cpp/pinocchio_bench against the Pinocchio that ships in the `pin`
# wheel of the repo's venv (.venv).  Output: bench-cpp/build/pinocchio_bench.
#
#   scripts/build-pinocchio-bench.sh            # build (if out of date)
#   FORCE=1 scripts/build-pinocchio-bench.sh    # rebuild
#   CXX=clang++ VENV=/path/to/venv scripts/build-pinocchio-bench.sh
#
# Needs the header-only wheel cmeel-urdfdom-headers (pin's "build" extra; the
# runtime wheel does not ship urdf_model/*.h).  It is pip-installed into the
# venv if missing.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="${VENV:-$ROOT/.venv}"
PY="$VENV/bin/python"
CXX="${CXX:-g++}"
SRC="$ROOT/bench-cpp/pinocchio_bench.cpp"
OUT_DIR="$ROOT/bench-cpp/build"
OUT="$OUT_DIR/pinocchio_bench"

[ -x "$PY" ] || { echo "no venv python at $PY (python3 -m venv .venv && .venv/bin/pip install pin numpy)" >&2; exit 1; }
SITE="$("$PY" -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')"
PREFIX="$SITE/cmeel.prefix"
[ -d "$PREFIX/include/pinocchio" ] || { echo "pinocchio headers not found under $PREFIX (pip install pin)" >&2; exit 1; }

if [ ! -f "$PREFIX/include/urdfdom_headers/urdf_model/model.h" ]; then
  echo "installing cmeel-urdfdom-headers (URDF model headers) into $VENV" >&2
  "$PY" -m pip install -q "cmeel-urdfdom-headers==3.0.0"
fi

# Eigen: the wheel ships none; use Debian's libeigen3-dev (or EIGEN_INCLUDE).
EIGEN_INCLUDE="${EIGEN_INCLUDE:-/usr/include/eigen3}"
[ -f "$EIGEN_INCLUDE/Eigen/Core" ] || { echo "Eigen headers not found at $EIGEN_INCLUDE (apt install libeigen3-dev)" >&2; exit 1; }

LIB="$PREFIX/lib"
mkdir -p "$OUT_DIR"
if [ -z "${FORCE:-}" ] && [ -x "$OUT" ] && [ "$OUT" -nt "$SRC" ] && [ "$OUT" -nt "${BASH_SOURCE[0]}" ]; then
  echo "$OUT is up to date" >&2
  exit 0
fi

# Compile definitions mirror pinocchio's exported CMake targets
# (pinocchio_headers + pinocchio_parsers), minus PINOCCHIO_ENABLE_TEMPLATE_INSTANTIATION
# so the algorithms are instantiated here with -march=native.
#
# EIGEN_MAX_ALIGN_BYTES=16: the wheel's libpinocchio_parsers.so is built for
# baseline x86-64 (SSE2, 16-byte Eigen alignment) and fills our pinocchio::Model
# in place.  With -march=native on an AVX/AVX-512 machine Eigen would default
# to 32/64-byte alignment, which changes the layout of Model/Data members and
# crashes.  Pinning the alignment keeps the struct layout identical, and
# EIGEN_MALLOC_ALREADY_ALIGNED=1 makes Eigen's heap allocator plain malloc/free
# like the library's (otherwise Eigen still over-aligns heap blocks to the
# "ideal" 64 bytes with its handmade allocator, and a block allocated in the
# library is later freed here with the wrong scheme -> free() segfault).
# The compiler still emits AVX/AVX-512 code (with unaligned loads).
set -x
"$CXX" -std=c++17 -O3 -march=native -DNDEBUG \
  -DEIGEN_MAX_ALIGN_BYTES=16 -DEIGEN_MAX_STATIC_ALIGN_BYTES=16 -DEIGEN_MALLOC_ALREADY_ALIGNED=1 \
  -Wno-deprecated-declarations -Wno-stringop-overread -Wno-array-bounds \
  -DBOOST_MPL_LIMIT_LIST_SIZE=30 -DBOOST_MPL_LIMIT_VECTOR_SIZE=30 \
  -DBOOST_MPL_CFG_NO_PREPROCESSED_HEADERS -DBOOST_FUSION_INVOKE_MAX_ARITY=12 \
  -DPINOCCHIO_WITH_URDFDOM -DPINOCCHIO_URDFDOM_HEADERS_MAJOR_VERSION=3 \
  -DPINOCCHIO_URDFDOM_HEADERS_MINOR_VERSION=0 -DPINOCCHIO_URDFDOM_HEADERS_PATCH_VERSION=0 \
  -isystem "$PREFIX/include" -isystem "$PREFIX/include/urdfdom_headers" \
  -isystem "$PREFIX/include/urdfdom" -isystem "$EIGEN_INCLUDE" \
  "$SRC" -o "$OUT" \
  -L"$LIB" -Wl,-rpath,"$LIB" \
  -lpinocchio_parsers -lpinocchio_default -lurdfdom_model -lboost_filesystem -lboost_serialization
set +x
echo "built $OUT" >&2

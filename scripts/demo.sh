#!/usr/bin/env bash
# The trocar demo on the built-in simulator: three processes — `sim-robot` (the LWR4+ behind FRI
# on loopback, in a breathing patient, with a nurse push), the control daemon (`ihrcc`) and the
# vision service watching a synthetic camera of the ArUco board — for 30 s, then a report against
# the goals in runs/demo/report.md. Installs the C toolchain, libclang and OpenCV 4.6 (contrib)
# that iceoryx2 and the vision service need, builds in release mode. Extra arguments go to
# `trocar-demo` (e.g. `--transport udp`, `--duration-s 60`; `--help`).
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/lib/ensure-packages.sh
ensure_packages build-essential pkg-config clang libclang-dev libopencv-dev libopencv-contrib-dev
cargo build --release --locked -p trocar-control -p trocar-vision -p trocar-pipeline --bin trocar-control --bin trocar-vision --bin trocar-demo
exec target/release/trocar-demo --require-goals "$@"

#!/usr/bin/env bash
# The trocar demo on the built-in simulator: the LWR4+ holds the tool through a breathing trocar
# while a nurse pushes the elbow (`secs`, scenarios/demo.toml). Installs the C toolchain and
# libclang that iceoryx2's build needs, builds in release mode, writes runs/demo/.
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/lib/ensure-packages.sh
ensure_packages build-essential pkg-config clang libclang-dev
cargo run --release --locked -p trocar-control -- demo "$@"

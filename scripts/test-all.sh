#!/usr/bin/env bash
# Runs every test of trocar on a fresh Debian 12 machine with Rust: installs the system packages
# (C toolchain, libclang for iceoryx2's and OpenCV's bindings, OpenCV 4.6 with contrib) and a
# Python venv with the reference libraries the oracle tests compare against (Pinocchio, OpenCV),
# then checks formatting, clippy (warnings denied) and the docs, and runs `cargo test` over the
# whole workspace. CI (.ci/run) calls exactly this.
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/lib/ensure-packages.sh
ensure_packages build-essential pkg-config clang libclang-dev libopencv-dev libopencv-contrib-dev python3-venv python3-pip iproute2

if [ ! -x .venv/bin/python ] || ! .venv/bin/python -c "import pinocchio, cv2, yaml, mcap, mcap_protobuf" >/dev/null 2>&1; then
  echo "creating .venv with the oracle libraries (scripts/requirements-test.txt)"
  python3 -m venv .venv
  .venv/bin/pip install -q --upgrade pip
  .venv/bin/pip install -q -r scripts/requirements-test.txt
fi

# Ray: the distributed engine of `trocar-control sweep --plan` (control/cli/tests/sweep_cli.rs
# runs a plan on a local single-node Ray cluster; docs/simulator.md §Robustness sweep).
if ! .venv/bin/python -c "import ray" >/dev/null 2>&1; then
  .venv/bin/pip install -q "ray==2.61.0"
fi

# A clean clone gains nothing from incremental compilation; its caches doubled the target's size.
export CARGO_INCREMENTAL="${CARGO_INCREMENTAL:-0}"

# The habits CI keeps: formatted, clippy-clean (warnings are errors, missing docs of model,
# controllers and shared included), docs that build without broken links.
cargo fmt --all -- --check
cargo clippy --workspace --all-targets --locked -- -D warnings
RUSTDOCFLAGS="-D warnings" cargo doc --workspace --no-deps --locked

cargo test --workspace --locked "$@"

#!/usr/bin/env bash
# The trocar demo on the built-in simulator. Builds in release mode and runs it.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo run --release --locked -p trocar-control -- demo "$@"

#!/usr/bin/env bash
# Runs every test of trocar on a fresh Debian 12 machine with Rust: installs the system
# packages and the Python venv the tests need (Pinocchio for the oracle tests), then
# `cargo test` over the whole workspace. CI (.ci/run) calls exactly this.
set -euo pipefail
cd "$(dirname "$0")/.."

SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi

# System packages: a C toolchain and Python's venv module (Debian splits it out).
missing=()
for pkg in build-essential pkg-config python3-venv python3-pip; do
  dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || missing+=("$pkg")
done
if ! python3 -c "import venv, ensurepip" >/dev/null 2>&1 && [ ${#missing[@]} -eq 0 ]; then missing+=(python3-venv); fi
if [ ${#missing[@]} -gt 0 ] && command -v apt-get >/dev/null; then
  echo "installing system packages: ${missing[*]}"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${missing[@]}" >/dev/null
fi

# Python venv with the reference libraries the oracle tests compare against.
if [ ! -x .venv/bin/python ] || ! .venv/bin/python -c "import pinocchio" >/dev/null 2>&1; then
  echo "creating .venv with Pinocchio (pin) for the oracle tests"
  python3 -m venv .venv
  .venv/bin/pip install -q --upgrade pip
  .venv/bin/pip install -q -r scripts/requirements-test.txt
fi

cargo test --workspace --locked "$@"

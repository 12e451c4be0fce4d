#!/usr/bin/env bash
# Sets up everything the tests need on a fresh machine (pinned SUMO in .venv, Rust crates)
# and runs the whole test suite. Usage: scripts/test.sh [extra cargo test args]
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
scripts/setup-sumo.sh
scripts/setup-storm.sh
cargo test --release --locked "$@"

#!/usr/bin/env bash
# Sets up and runs the main job: the rule-based baseline on scenarios a–e of the paper,
# 10,000 episodes each, on the mirror simulator; writes results/eval.json and prints the table.
# Usage: scripts/run-main.sh [extra safeturn eval args]
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
cargo build --release --locked
mkdir -p results
exec target/release/safeturn eval --world mirror --scenario all --policy rule-based \
  --episodes 10000 --seed 1 --out results/eval.json "$@"

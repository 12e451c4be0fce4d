#!/usr/bin/env bash
# Sets up and evaluates the rule-based, safe rule-based, safe-RL and RL controllers on
# scenarios a–e of the paper in the mirror simulator, 10,000 episodes each; writes
# results/eval.json and prints the table. Usage: scripts/run-mirror.sh [extra safeturn eval args]
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
scripts/setup-sumo.sh
export PYO3_PYTHON="$ROOT/.venv/bin/python"
cargo build --release --locked
mkdir -p results
exec target/release/safeturn eval --world mirror --scenario all \
  --policy rule-based,safe-rule-based,safe-rl,rl --episodes 10000 --seed 1 --out results/eval.json "$@"

#!/usr/bin/env bash
# Sets up and runs the main job on SUMO: scenario e (flows of cars and pedestrians) headless in
# Eclipse SUMO 1.28 with the best controller available today (safe-rl: the masked Q-network on
# the decomposed belief; its P_S table is built into cache/ on first use, about 1.5 min), 1,000
# episodes on 2 worker processes; writes results/sumo_eval.json (+ .episodes.jsonl, which lets
# an interrupted run resume: RESUME=1 keeps it, otherwise each run starts afresh) and prints the
# result table.
# Usage: [SCENARIO=all] [POLICY=safe-rl,rule-based] [EPISODES=N] [WORKERS=N] [RESUME=1] scripts/run-sumo.sh [extra eval args]
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
scripts/setup-sumo.sh
export PYO3_PYTHON="$ROOT/.venv/bin/python"
cargo build --release --locked
mkdir -p results
[ "${RESUME:-0}" = 1 ] || rm -f results/sumo_eval.episodes.jsonl
exec target/release/safeturn eval --world sumo --scenario "${SCENARIO:-e}" --policy "${POLICY:-safe-rl}" \
  --episodes "${EPISODES:-1000}" --seed 1 --workers "${WORKERS:-2}" --out results/sumo_eval.json "$@"

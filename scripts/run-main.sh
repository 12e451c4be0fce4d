#!/usr/bin/env bash
# Sets up and runs the main job: SUMO scenario e (flows of cars and pedestrians, a random
# building, noisy sensing) headless, with the best controller available (safe-rl), 1,000
# episodes on 2 worker processes; prints the result table and writes results/sumo_eval.json.
# The mirror's evaluation of every policy on a–e: scripts/run-mirror.sh.
# Usage: scripts/run-main.sh [extra safeturn eval args]  (SCENARIO, POLICY, EPISODES, WORKERS override)
set -euo pipefail
exec "$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)/run-sumo.sh" "$@"

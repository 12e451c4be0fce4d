#!/usr/bin/env bash
# The same shards as scripts/ray_grid.py, as a Slurm job array: task K runs shard K/N.
# Submit from the project root on a shared file system (the binary, nets/, models/, cache/
# and .venv must be visible to every node), then merge:
#
#   N=8 OUT=results/grid.json sbatch --array=1-8 scripts/slurm_grid.sh \
#       --world mirror --scenario all --policy safe-rl,rl --episodes 10000 --seed 1
#   target/release/safeturn table results/grid.shards/shard-*-of-8.json --out results/grid.json
#
#SBATCH --job-name=safeturn-grid
#SBATCH --cpus-per-task=2
#SBATCH --time=02:00:00
#SBATCH --output=slurm-%A_%a.out
set -euo pipefail
: "${N:?set N, the number of shards (equal to the array size)}"
: "${OUT:?set OUT, the merged evaluation file (shards go to OUT without .json + .shards/)}"
K="${SLURM_ARRAY_TASK_ID:?run as a job array: sbatch --array=1-N}"
ROOT="${SLURM_SUBMIT_DIR:-$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)}"
cd "$ROOT"
DIR="${OUT%.json}.shards"
mkdir -p "$DIR"
SHARD="$DIR/shard-$K-of-$N.json"
if [ -e "${SHARD%.json}.done" ]; then
  echo "shard $K/$N already done: $SHARD"
  exit 0
fi
target/release/safeturn eval "$@" --threads "${SLURM_CPUS_PER_TASK:-1}" --shard "$K/$N" --out "$SHARD"
printf '{"shard": "%s/%s", "node": "%s"}\n' "$K" "$N" "$(hostname)" > "${SHARD%.json}.done"

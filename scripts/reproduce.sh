#!/usr/bin/env bash
# Reproduces every evaluation table the README and docs/ cite and ends with the report
# (docs/report/). Seed 1, and the fresh seeds the tables were first run at (SEED2 for the
# previous-observation mirror and SUMO tables, SEED2_UPDATERS and SEED3_UPDATERS for the
# updaters'):
#   mirror  4 policies × scenarios a–e × 10,000 episodes, previous belief
#                                                  -> docs/eval-mirror.json, …-seed$SEED2.json
#           each updater (particle, ensemble): masked policies × a, b, e × 10,000
#                   -> docs/eval-<u>-masked.json, …-masked-seed$SEED2_UPDATERS.json, …$SEED3_UPDATERS
#           and with c, d masked and the rule-based ego and RL × a–e × 2,000, merged
#                                                                   -> docs/eval-<u>.json
#   SUMO    masked policies × a–e × 10,000       -> docs/eval-sumo-masked.json, …-seed$SEED2.json
#           rule-based, rl × a–e × 2,000                            -> docs/eval-sumo-baselines.json
#   benches decision and updater (Fig. 6), the P_S calibration, then safeturn report;
#   then seeds run once (FRESH, default 20261280): mirror 4 policies × a–e, SUMO masked
#   (FRESH+2), each updater masked a, b, e (FRESH+1).
# About 2.5 hours on 2 cores.
#
# Usage: scripts/reproduce.sh                 one machine, each job on all its cores
#        RAY_SHARDS=N scripts/reproduce.sh    each job as N shards on Ray (local, or
#                                             RAY_ADDRESS=host:port for a cluster)
#        QUICK=1 scripts/reproduce.sh         100 episodes per cell, into results/reproduce/
# A finished job is not rerun (its JSON exists and its episodes file is complete); delete the
# files to redo it. SUMO batches resume from their episodes files.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
scripts/setup-sumo.sh
export PYO3_PYTHON="$ROOT/.venv/bin/python"
cargo build --release --locked
BIN="$ROOT/target/release/safeturn"
"$BIN" check >/dev/null   # the P_S table, built once into cache/

if [ "${QUICK:-0}" = 1 ]; then
  OUT=results/reproduce; MASKED=100; BASE=100; VALIDATE=50
else
  OUT=docs; MASKED=10000; BASE=2000; VALIDATE=1000
fi
PARTS="$ROOT/results/reproduce-parts/$(basename "$OUT")"
mkdir -p "$OUT" "$PARTS"
SHARDS="${RAY_SHARDS:-0}"
if [ "$SHARDS" != 0 ]; then
  scripts/setup-ray.sh
fi
START=$(date +%s)

# job NAME ARGS...: one evaluation into $OUT/NAME.json, skipped when it is complete.
# A NAME with a '/' is a path without .json (the updater grids' parts).
job() {
  local name="$1"; shift
  local out="$OUT/$name.json"
  case "$name" in */*) out="$name.json" ;; esac
  if [ -s "$out" ] && [ ! -e "$out.running" ]; then
    echo "== $name: $out exists, skipped (delete it to rerun)"
    return
  fi
  touch "$out.running"
  local t0; t0=$(date +%s)
  echo "== $name: $*"
  if [ "$SHARDS" != 0 ]; then
    "$ROOT/.venv/bin/python" scripts/ray_grid.py --shards "$SHARDS" --binary "$BIN" \
      ${RAY_ADDRESS:+--address "$RAY_ADDRESS"} --out "$out" -- "$@"
  else
    "$BIN" eval "$@" --out "$out" >/dev/null
  fi
  rm -f "$out.running"
  echo "   $name: $(( $(date +%s) - t0 )) s"
}

SEED2="${SEED2:-20261225}"
SEED2_UPDATERS="${SEED2_UPDATERS:-20261230}"
SEED3_UPDATERS="${SEED3_UPDATERS:-20261232}"
job eval-mirror --world mirror --scenario all --policy rule-based,safe-rule-based,safe-rl,rl \
  --episodes "$MASKED" --seed 1
job "eval-mirror-seed$SEED2" --world mirror --scenario all \
  --policy rule-based,safe-rule-based,safe-rl,rl --episodes "$MASKED" --seed "$SEED2"
for u in particle ensemble; do
  job "eval-$u-masked" --world mirror --scenario a,b,e --policy safe-rule-based,safe-rl \
    --updater $u --episodes "$MASKED" --seed 1
  job "eval-$u-masked-seed$SEED2_UPDATERS" --world mirror --scenario a,b,e \
    --policy safe-rule-based,safe-rl --updater $u --episodes "$MASKED" --seed "$SEED2_UPDATERS"
  job "eval-$u-masked-seed$SEED3_UPDATERS" --world mirror --scenario a,b,e \
    --policy safe-rule-based,safe-rl --updater $u --episodes "$MASKED" --seed "$SEED3_UPDATERS"
  job "$PARTS/$u-cd" --world mirror --scenario c,d --policy safe-rule-based,safe-rl \
    --updater $u --episodes "$BASE" --seed 1
  job "$PARTS/$u-base" --world mirror --scenario all --policy rule-based,rl \
    --updater $u --episodes "$BASE" --seed 1
  "$BIN" table "$OUT/eval-$u-masked.json" "$PARTS/$u-cd.json" "$PARTS/$u-base.json" \
    --out "$OUT/eval-$u.json" >/dev/null
done
job eval-sumo-masked --world sumo --scenario all --policy safe-rl,safe-rule-based \
  --episodes "$MASKED" --seed 1 --workers 2
job "eval-sumo-masked-seed$SEED2" --world sumo --scenario all --policy safe-rl,safe-rule-based \
  --episodes "$MASKED" --seed "$SEED2" --workers 2
job eval-sumo-baselines --world sumo --scenario all --policy rule-based,rl \
  --episodes "$BASE" --seed 1 --workers 2

echo "== benches and calibration"
"$BIN" bench decision --json "$OUT/bench-decision.json" >/dev/null
"$BIN" bench updater --json "$OUT/bench-updater.json" >/dev/null
"$BIN" check --validate "$VALIDATE" --validate-episodes 20 --validate-plot "$OUT/ps_calibration" >/dev/null

echo "== report"
"$BIN" report --mirror "$OUT/eval-mirror.json,$OUT/eval-particle.json,$OUT/eval-ensemble.json" \
  --sumo "$OUT/eval-sumo-masked.json,$OUT/eval-sumo-baselines.json" \
  --bench-decision "$OUT/bench-decision.json" --bench-updater "$OUT/bench-updater.json" \
  --calibration "$OUT/ps_calibration.json" --out "$OUT/report" \
  $([ "$OUT" = docs ] && echo --readme README.md)
echo "grid and report in $(( $(date +%s) - START )) s: $OUT/report/index.html"

# Seeds run once after the session's changes were settled (nobody looked at them before):
# the masked policies' safety figures at seeds nobody tuned on.
FRESH="${FRESH:-20261280}"
job "eval-mirror-seed$FRESH" --world mirror --scenario all \
  --policy rule-based,safe-rule-based,safe-rl,rl --episodes "$MASKED" --seed "$FRESH"
job "eval-sumo-masked-seed$((FRESH + 2))" --world sumo --scenario all \
  --policy safe-rl,safe-rule-based --episodes "$MASKED" --seed "$((FRESH + 2))" --workers 2
for u in particle ensemble; do
  job "eval-$u-masked-seed$((FRESH + 1))" --world mirror --scenario a,b,e \
    --policy safe-rule-based,safe-rl --updater $u --episodes "$MASKED" --seed "$((FRESH + 1))"
done
echo "all in $(( $(date +%s) - START )) s"

#!/usr/bin/env bash
# Builds nets/t_intersection.net.xml from the plain XML sources with the pinned netconvert.
# Usage: scripts/build-net.sh [OUT]   (default: nets/t_intersection.net.xml)
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="${VENV:-$ROOT/.venv}"
"$ROOT/scripts/setup-sumo.sh" >/dev/null
OUT="${1:-$ROOT/nets/t_intersection.net.xml}"
OUT="$(cd "$(dirname "$OUT")" && pwd)/$(basename "$OUT")"
cd "$ROOT/nets"   # relative paths keep the generated header machine-independent
case "$OUT" in "$ROOT/nets/"*) OUT="${OUT#"$ROOT/nets/"}" ;; esac
"$VENV/bin/netconvert" \
  --node-files t_intersection.nod.xml --edge-files t_intersection.edg.xml --connection-files t_intersection.con.xml \
  --default.crossing-width 3.0 --no-turnarounds true --offset.disable-normalization true \
  --junctions.corner-detail 5 --output.street-names false \
  --output-file "$OUT" >/dev/null
echo "built $OUT"

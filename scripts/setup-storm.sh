#!/usr/bin/env bash
# Installs the pinned stormpy wheel (the independent model checker for cross-checks) into the
# project's virtual environment. Usage: scripts/setup-storm.sh (idempotent; after setup-sumo.sh)
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="${VENV:-$ROOT/.venv}"
[ -x "$VENV/bin/python" ] || "$ROOT/scripts/setup-sumo.sh"
if "$VENV/bin/python" -c "import stormpy" 2>/dev/null; then
  echo "stormpy already installed in $VENV"
  exit 0
fi
"$VENV/bin/pip" install --quiet --disable-pip-version-check --only-binary=:all: "stormpy==2.0.0"
"$VENV/bin/python" -c "import stormpy.info; print('stormpy ready, Storm', stormpy.info.storm_version())"

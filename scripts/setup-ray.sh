#!/usr/bin/env bash
# Installs the pinned Ray into the project venv (for scripts/ray_grid.py). Idempotent.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="${VENV:-$ROOT/.venv}"
RAY_VERSION=2.60.0
[ -x "$VENV/bin/python" ] || "$ROOT/scripts/setup-sumo.sh"
if [ "$("$VENV/bin/python" -c 'import importlib.metadata as m; print(m.version("ray"))' 2>/dev/null)" = "$RAY_VERSION" ]; then
  echo "Ray $RAY_VERSION already installed in $VENV"
  exit 0
fi
"$VENV/bin/pip" install --quiet --disable-pip-version-check "ray==$RAY_VERSION"
"$VENV/bin/python" -c "import ray; print('Ray', ray.__version__, 'ready')"

#!/usr/bin/env bash
# Creates the project-local virtual environment with the pinned SUMO wheels (libsumo for the
# headless SUMO world, traci for watching an episode in sumo-gui).
# Usage: scripts/setup-sumo.sh            (idempotent; VENV overrides the location)
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="${VENV:-$ROOT/.venv}"
SUMO_VERSION=1.28.0
PY="${PYTHON:-python3}"

if [ -x "$VENV/bin/python" ] && "$VENV/bin/python" -c "import sumo, libsumo, sumolib, traci; assert sumo.__version__ if hasattr(sumo,'__version__') else True" 2>/dev/null \
   && [ "$("$VENV/bin/python" -c 'import importlib.metadata as m; print(m.version("eclipse-sumo"))' 2>/dev/null)" = "$SUMO_VERSION" ]; then
  echo "SUMO $SUMO_VERSION already installed in $VENV"
  exit 0
fi

# System libraries the SUMO wheels link against but do not bundle (Debian names).
need_libs=()
for lib in libX11.so.6 libXext.so.6 libXrender.so.1 libGL.so.1 libexpat.so.1; do
  ldconfig -p 2>/dev/null | grep -q "$lib" || need_libs+=("$lib")
done
if [ ${#need_libs[@]} -gt 0 ]; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    echo "installing system libraries for SUMO (${need_libs[*]})"
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq \
      libx11-6 libxext6 libxrender1 libgl1 libexpat1 >/dev/null
  else
    echo "warning: missing ${need_libs[*]}; install: apt-get install libx11-6 libxext6 libxrender1 libgl1 libexpat1" >&2
  fi
fi

"$PY" -m venv "$VENV"
"$VENV/bin/pip" install --quiet --disable-pip-version-check \
  "eclipse-sumo==$SUMO_VERSION" "libsumo==$SUMO_VERSION" "sumolib==$SUMO_VERSION" "traci==$SUMO_VERSION"
"$VENV/bin/python" -c "import libsumo, sumo; print('SUMO', '$SUMO_VERSION', 'ready at', sumo.SUMO_HOME)"

#!/usr/bin/env bash
# Builds the Python package (python/: the intersection as a Gymnasium environment, a pyo3
# extension module) into the project venv, with the pinned maturin, gymnasium, numpy and
# pytest of python/requirements.txt. Needs the venv of scripts/setup-sumo.sh (the SUMO world
# imports libsumo from it). Usage: scripts/setup-python.sh   (VENV overrides the venv)
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="${VENV:-$ROOT/.venv}"
if [ ! -x "$VENV/bin/python" ]; then
  "$ROOT/scripts/setup-sumo.sh"
fi
"$VENV/bin/pip" install --quiet --disable-pip-version-check -r "$ROOT/python/requirements.txt"
cd "$ROOT/python"
# maturin builds pyo3 as an extension module (PYO3_BUILD_EXTENSION_MODULE: no libpython
# linked) for this interpreter, in python/target, and installs it into the venv.
VIRTUAL_ENV="$VENV" PATH="$VENV/bin:$PATH" PYO3_PYTHON="$VENV/bin/python" \
  "$VENV/bin/maturin" develop --release --locked --quiet
"$VENV/bin/python" -c "import safeturn, gymnasium; print('safeturn', safeturn.__file__, 'gymnasium', gymnasium.__version__)"

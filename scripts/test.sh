#!/usr/bin/env bash
# Sets up everything the tests need on a fresh machine (pinned SUMO in .venv, Rust crates),
# runs clippy (warnings are errors) and the whole test suite. Usage: scripts/test.sh [extra cargo test args]
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
scripts/setup-sumo.sh
scripts/setup-storm.sh
# The SUMO world embeds the venv's Python (pyo3): build against that interpreter.
export PYO3_PYTHON="$ROOT/.venv/bin/python"
# Lints: clippy with warnings as errors (rustup's component; added if this toolchain lacks it).
if ! cargo clippy --version >/dev/null 2>&1; then
    rustup component add clippy
fi
cargo clippy --release --locked --all-targets -- -D warnings
cargo test --release --locked "$@"
# The Python package (python/): build it into the venv, then its tests (Gymnasium's env
# checker on the mirror and SUMO, the command line's episodes replayed, the vector env).
scripts/setup-python.sh
scripts/setup-ray.sh   # the sharded-grid driver's test (python/tests/test_ray_grid.py)
cargo build --release --locked   # target/release/safeturn, which the tests compare against
"$ROOT/.venv/bin/python" -m pytest -q "$ROOT/python/tests"

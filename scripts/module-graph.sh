#!/usr/bin/env bash
# Prints the module dependency graph of the library (src/, one node per source file) and its
# cycles, and fails on a cycle through two top-level modules: tests/module_graph.rs, which the
# test suite also runs. Usage: scripts/module-graph.sh  (MODULE_GRAPH_SRC=DIR checks another tree)
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
export PYO3_PYTHON="${PYO3_PYTHON:-$PWD/.venv/bin/python}"
cargo test --release --locked --test module_graph -- --nocapture --exact \
    no_cycle_through_two_top_level_modules 2>&1 |
    sed -n '/^module dependency graph/,/cycles through top-level modules$/p'
exit "${PIPESTATUS[0]}"

#!/usr/bin/env bash
# Compare `ocp solve` with scipy.integrate.solve_bvp on the same problems, in one run.
# Creates its own virtual environment with numpy and scipy from PyPI.
set -euo pipefail
cd "$(dirname "$0")/.."
venv=target/bench-venv
if [ ! -x "$venv/bin/python" ]; then
    python3 -m venv "$venv"
    "$venv/bin/pip" install --quiet numpy scipy
fi
cargo build --release --quiet
"$venv/bin/python" bench/compare_scipy.py target/release/ocp

#!/usr/bin/env bash
# The 1,000-run Monte Carlo of the polar unicycle: `ocp simulate` against scipy's solve_ivp
# on the same initial conditions and tolerances, in one run. Own venv (numpy, scipy).
set -euo pipefail
cd "$(dirname "$0")/.."
venv=target/bench-venv
if [ ! -x "$venv/bin/python" ]; then
    python3 -m venv "$venv"
    "$venv/bin/pip" install --quiet numpy scipy
fi
cargo build --release --quiet
"$venv/bin/python" bench/compare_solve_ivp.py target/release/ocp

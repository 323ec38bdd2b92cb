#!/usr/bin/env bash
# TVLQR tracking of the lecture pendulum under model mismatch: `ocp simulate --track lqr`
# against scipy's solve_ivp (Riccati backward, tracked and open-loop runs) on the same
# nominal, weights and tolerances, in one run. Own venv (numpy, scipy).
set -euo pipefail
cd "$(dirname "$0")/.."
venv=target/bench-venv
if [ ! -x "$venv/bin/python" ]; then
    python3 -m venv "$venv"
    "$venv/bin/pip" install --quiet numpy scipy
fi
cargo build --release --quiet
"$venv/bin/python" bench/compare_tvlqr.py target/release/ocp

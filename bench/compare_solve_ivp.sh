#!/usr/bin/env bash
# The 1,000-run Monte Carlo of the polar unicycle: `ocp simulate` against scipy's solve_ivp
# on the same initial conditions and tolerances, in one run. Own venv (numpy, scipy).
set -euo pipefail
cd "$(dirname "$0")/.."
source bench/venv.sh
python=$(bench_python bench-venv numpy scipy)
cargo build --release --quiet
"$python" bench/compare_solve_ivp.py target/release/ocp

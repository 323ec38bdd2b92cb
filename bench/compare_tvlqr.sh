#!/usr/bin/env bash
# TVLQR tracking of the lecture pendulum under model mismatch: `ocp simulate --track lqr`
# against scipy's solve_ivp (Riccati backward, tracked and open-loop runs) on the same
# nominal, weights and tolerances, in one run. Own venv (numpy, scipy).
set -euo pipefail
cd "$(dirname "$0")/.."
source bench/venv.sh
python=$(bench_python bench-venv numpy scipy)
cargo build --release --quiet
"$python" bench/compare_tvlqr.py target/release/ocp

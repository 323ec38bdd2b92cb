#!/usr/bin/env bash
# Compare `ocp solve` with scipy.integrate.solve_bvp on the same problems, in one run.
# Creates its own virtual environment with numpy and scipy from PyPI.
set -euo pipefail
cd "$(dirname "$0")/.."
source bench/venv.sh
python=$(bench_python bench-venv numpy scipy)
cargo build --release --quiet
"$python" bench/compare_scipy.py target/release/ocp

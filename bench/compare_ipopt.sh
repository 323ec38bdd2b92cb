#!/usr/bin/env bash
# Compare ocp's interior-point solver with IPOPT (CasADi's pip wheel) on the
# Hock–Schittkowski set, in one run. Creates its own virtual environment.
set -euo pipefail
cd "$(dirname "$0")/.."
source bench/venv.sh
python=$(bench_python ipopt-venv casadi)
"$python" bench/compare_ipopt.py

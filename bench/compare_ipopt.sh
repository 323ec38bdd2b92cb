#!/usr/bin/env bash
# Compare ocp's interior-point solver with IPOPT (CasADi's pip wheel) on the
# Hock–Schittkowski set, in one run. Creates its own virtual environment.
set -euo pipefail
cd "$(dirname "$0")/.."
venv=target/ipopt-venv
if [ ! -x "$venv/bin/python" ]; then
    python3 -m venv "$venv"
    "$venv/bin/pip" install --quiet casadi
fi
"$venv/bin/python" bench/compare_ipopt.py

#!/usr/bin/env bash
# Compare ocp's direct method with CasADi + IPOPT on the same Hermite–Simpson transcription,
# in one run. Creates its own virtual environment (CasADi's pip wheel).
set -euo pipefail
cd "$(dirname "$0")/.."
venv=target/ipopt-venv
if [ ! -x "$venv/bin/python" ]; then
    python3 -m venv "$venv"
    "$venv/bin/pip" install --quiet casadi
fi
cargo build --release --quiet
"$venv/bin/python" bench/compare_casadi.py

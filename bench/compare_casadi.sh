#!/usr/bin/env bash
# Compare ocp's direct method with CasADi + IPOPT on the same Hermite–Simpson transcription,
# in one run. Creates its own virtual environment (CasADi's pip wheel).
set -euo pipefail
cd "$(dirname "$0")/.."
source bench/venv.sh
python=$(bench_python ipopt-venv casadi)
cargo build --release --quiet
"$python" bench/compare_casadi.py

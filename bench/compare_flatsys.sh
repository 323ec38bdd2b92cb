#!/usr/bin/env bash
# Flatness planning of the lecture's unicycle: `ocp plan` against python-control's
# flatsys.point_to_point with hand-written maps, the same Bézier basis (10 terms per flat
# output) and a 1,000-point trajectory, in one run. Own venv (python-control).
set -euo pipefail
cd "$(dirname "$0")/.."
source bench/venv.sh
python=$(bench_python flatsys-venv numpy scipy control)
cargo build --release --quiet
"$python" bench/compare_flatsys.py target/release/ocp

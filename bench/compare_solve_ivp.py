#!/usr/bin/env python3
"""`ocp simulate` against scipy.integrate.solve_ivp: the polar unicycle under the parking law
(examples/unicycle_polar.ocp, k1 = 1, k2 = 3, k3 = 2) over [0, 20] from 1,000 seeded random
initial conditions, rtol 1e-8, atol 1e-10, no stop at the equilibrium (--goal-tol 1e-300),
in one run. ocp's time is its `seconds` (the simulation, both cores); scipy's the wall time
of the 1,000 solve_ivp calls (one core: the right-hand side is Python), for RK45 and DOP853
with a hand-written right-hand side (math module, the removable singularity by its limit).
The final states must agree to 1e-6. Usage: bench/compare_solve_ivp.sh
"""

import json
import math
import subprocess
import sys
import time

from scipy.integrate import solve_ivp

K1, K2, K3 = 1.0, 3.0, 2.0


def rhs(t, z):
    rho, a, d = z
    s, c = math.sin(a), math.cos(a)
    sinc = s / a if a != 0.0 else 1.0
    return [-K1 * rho * c * c, -K2 * a - K1 * K3 * d * c * sinc, K1 * s * c]


def main():
    ocp = sys.argv[1] if len(sys.argv) > 1 else "target/release/ocp"
    cmd = [ocp, "simulate", "examples/unicycle_polar.ocp", "--random", "1000", "--seed", "1",
           "--rtol", "1e-8", "--atol", "1e-10", "--goal-tol", "1e-300", "--samples", "0",
           "--lyapunov-samples", "0", "--json"]
    wall = time.perf_counter()
    out = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - wall
    j = json.loads(out.stdout)
    runs = j["runs"]
    starts = [[r["from"][k] for k in ("rho", "alpha", "delta")] for r in runs]
    finals = [[r["final_state"][k] for k in ("rho", "alpha", "delta")] for r in runs]
    print(f"ocp simulate: {len(runs)} runs, status {j['status']}, {j['seconds'] * 1e3:.1f} ms "
          f"(whole process {wall * 1e3:.1f} ms)")
    print("| integrator | time for 1,000 runs | ocp faster by | largest final-state difference |")
    print("|---|---|---|---|")
    for method in ("RK45", "DOP853"):
        start = time.perf_counter()
        worst = 0.0
        for x0, xf in zip(starts, finals):
            r = solve_ivp(rhs, (0.0, 20.0), x0, method=method, rtol=1e-8, atol=1e-10)
            worst = max(worst, max(abs(a - b) for a, b in zip(r.y[:, -1], xf)))
        t = time.perf_counter() - start
        print(f"| scipy {method} | {t * 1e3:.0f} ms | {t / j['seconds']:.0f}× | {worst:.1e} |")
    print(f"| ocp (Tsit45, 2 cores) | {j['seconds'] * 1e3:.1f} ms | 1× | — |")


if __name__ == "__main__":
    main()

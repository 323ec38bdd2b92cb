"""Flatness planning of the unicycle: `ocp plan` against python-control's point_to_point.

Both plan x, y of the unicycle (x' = V cos θ, y' = V sin θ, θ' = ω) from (0, 0, 0) at speed
1 to (1, 1, π/2) at speed 1 in T = 2 with 10 Bézier functions per flat output and evaluate
the trajectory at 1,000 points. python-control gets the maps as hand-written Python (the
flag needs V' and ω at the ends: set to 0, as its examples do); ocp derives nothing here
(the file gives the maps) but checks them at 1,000 points on every compile, leaves z''
free at the ends and minimises ∫‖z'''‖² over the remaining coefficients. Times are the
best of 20 (python-control's trajectory evaluation, seconds long, once); `ocp` is timed as the whole process and as the planner's own figure (JSON).
"""

import json
import subprocess
import sys
import time

import numpy as np
import control
import control.flatsys as fs

OCP = sys.argv[1] if len(sys.argv) > 1 else "target/release/ocp"
REPEATS = 20


def forward(x, u, params={}):
    th = x[2]
    v, om = u
    zflag = [np.zeros(3), np.zeros(3)]
    zflag[0][0] = x[0]
    zflag[1][0] = x[1]
    zflag[0][1] = v * np.cos(th)
    zflag[1][1] = v * np.sin(th)
    # V' = 0 (python-control's convention for the unknown input derivative).
    zflag[0][2] = -v * om * np.sin(th)
    zflag[1][2] = v * om * np.cos(th)
    return zflag


def reverse(zflag, params={}):
    z1, z2 = zflag
    th = np.arctan2(z2[1], z1[1])
    v = np.hypot(z1[1], z2[1])
    om = (z1[1] * z2[2] - z2[1] * z1[2]) / (z1[1] ** 2 + z2[1] ** 2)
    return np.array([z1[0], z2[0], th]), np.array([v, om])


def python_control():
    sys_ = fs.FlatSystem(forward, reverse, inputs=2, states=3)
    T = 2.0
    # Its strongest setup: plan on the end points only (the time points are where it
    # evaluates costs and constraints), then evaluate at 1,000 points.
    plan_pts = [0.0, T]
    timepts = np.linspace(0, T, 1000)
    basis = fs.BezierFamily(10, T)
    x0, u0 = [0.0, 0.0, 0.0], [1.0, 0.0]
    xf, uf = [1.0, 1.0, np.pi / 2], [1.0, 0.0]
    best = float("inf")
    for _ in range(REPEATS):
        t = time.perf_counter()
        traj = fs.point_to_point(sys_, plan_pts, x0, u0, xf, uf, basis=basis)
        best = min(best, time.perf_counter() - t)
    # Evaluating the trajectory is slow (a Python loop per point): timed once.
    t = time.perf_counter()
    x, u = traj.eval(timepts)
    evaluation = time.perf_counter() - t
    return best, evaluation, x[:, -1]


def ocp():
    cmd = [OCP, "plan", "examples/unicycle_flat.ocp", "--basis", "bezier", "--terms", "10",
           "--samples", "1000", "--json"]
    best_proc, best_plan = float("inf"), float("inf")
    for _ in range(REPEATS):
        t = time.perf_counter()
        out = subprocess.run(cmd, capture_output=True, text=True, check=True).stdout
        best_proc = min(best_proc, time.perf_counter() - t)
        d = json.loads(out)
        best_plan = min(best_plan, d["seconds"])
    tr = d["trajectory"]
    return best_proc, best_plan, d, [tr["x"][-1], tr["y"][-1], tr["theta"][-1]]


def main():
    pc, pc_eval, pc_end = python_control()
    proc, plan, d, end = ocp()
    print(f"python-control {control.__version__} point_to_point (best of {REPEATS}): {pc * 1e3:.2f} ms")
    print(f"python-control trajectory eval at 1,000 points: {pc_eval * 1e3:.0f} ms")
    print(f"ocp plan, the planner (basis, conditions, smoothest fit, 1,000 points, checks, re-simulation): {plan * 1e3:.2f} ms")
    print(f"ocp plan, whole process (parse, derive, map check at 1,000 points, plan, JSON): {proc * 1e3:.2f} ms")
    print(f"ratio python-control point_to_point alone / ocp planner with 1,000 points: {pc / plan:.1f}x; / ocp process: {pc / proc:.1f}x")
    print(f"ratio with python-control's evaluation at 1,000 points: {(pc + pc_eval) / plan:.0f}x; / ocp process: {(pc + pc_eval) / proc:.0f}x")
    print(f"final state: python-control {np.round(pc_end, 12).tolist()}, ocp {np.round(end, 12).tolist()}")
    print(f"ocp re-simulation miss {d['verification']['reintegration_miss']:.1e}, status {d['status']}")


if __name__ == "__main__":
    main()

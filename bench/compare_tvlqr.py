#!/usr/bin/env python3
"""`ocp simulate --track lqr` against scipy.integrate.solve_ivp on the lecture pendulum
(examples/pendulum.ocp) with the plant's m = 2.6, c = 0.05, in one run.

Both take the same nominal: ocp's solution at 2001 uniform times (`ocp solve --samples 2001
--out`), states cubic Hermite with the model's derivatives, the control PCHIP (as ocp
does). Both use ocp's default weights (Q = I, R = 2, Qf = 1000 I, read from its JSON). scipy
gets its strongest setup: hand-written numpy A(t), B(t) and the Riccati right-hand side, the
Riccati equation backward in reversed time with BDF given its exact 16×16 Jacobian, and with
RK45 (the faster one is compared); the tracked and open-loop runs with DOP853 at rtol 1e-8,
atol 1e-10 (ocp's defaults). ocp's time is the simulation's `seconds` (the design and both
runs; the nominal's solve is `nominal.seconds`). The final-state errors must agree.
Usage: bench/compare_tvlqr.sh
"""

import json
import subprocess
import sys
import tempfile
import time

import numpy as np
from scipy.integrate import solve_ivp
from scipy.interpolate import CubicHermiteSpline, PchipInterpolator

G, L, I = 9.81, 5.22, 0.116
MODEL = (2.41, 0.005)
PLANT = (2.6, 0.05)


def f(x, u, m, c):
    _, xd, th, thd = x
    den = I + m * L * L
    return np.array([xd, u, thd, (m * G * L * np.sin(th) - c * thd - m * L * np.cos(th) * u) / den])


def ab(x, u, m, c):
    _, _, th, thd = x
    den = I + m * L * L
    a = np.zeros((4, 4))
    a[0, 1] = 1.0
    a[2, 3] = 1.0
    a[3, 2] = (m * G * L * np.cos(th) + m * L * np.sin(th) * u) / den
    a[3, 3] = -c / den
    b = np.array([[0.0], [1.0], [0.0], [-m * L * np.cos(th) / den]])
    return a, b


def main():
    ocp = sys.argv[1] if len(sys.argv) > 1 else "target/release/ocp"
    with tempfile.NamedTemporaryFile(suffix=".json") as tmp:
        subprocess.run([ocp, "solve", "examples/pendulum.ocp", "--samples", "2001", "--out", tmp.name],
                       check=True, capture_output=True)
        nom = json.load(open(tmp.name))
    cmd = [ocp, "simulate", "examples/pendulum.ocp", "--plant", "m=2.6, c=0.05", "--json"]
    j = json.loads(subprocess.run(cmd, capture_output=True, text=True).stdout)
    ocp_seconds = j["seconds"]
    design = j["tracking"]["design"]
    q, r, qf = np.array(design["q"]), np.array(design["r"]), np.array(design["qf"])
    rinv = np.linalg.inv(r)

    t = np.array(nom["t"])
    xs = np.array([nom[k] for k in ("x", "xdot", "theta", "thetadot")]).T
    us = np.array(nom["u"])
    dxs = np.array([f(x, u, *MODEL) for x, u in zip(xs, us)])
    xnom = CubicHermiteSpline(t, xs, dxs)
    unom = PchipInterpolator(t, us)
    t0, tf = t[0], t[-1]

    def riccati(tau, p):
        tt = tf - tau
        a, b = ab(xnom(tt), float(unom(tt)), *MODEL)
        p = p.reshape(4, 4)
        p = 0.5 * (p + p.T)
        k = rinv @ b.T @ p
        return (a.T @ p + p @ a - p @ b @ k + q).ravel()

    def riccati_jac(tau, p):
        tt = tf - tau
        a, b = ab(xnom(tt), float(unom(tt)), *MODEL)
        p = p.reshape(4, 4)
        acl = a - b @ (rinv @ b.T @ (0.5 * (p + p.T)))
        eye = np.eye(4)
        # vec(Aclᵀ W + W Acl) = (I ⊗ Aclᵀ + Aclᵀ ⊗ I) vec(W), column-major vec.
        return np.kron(eye, acl.T) + np.kron(acl.T, eye)

    best = None
    for method in ("BDF", "RK45"):
        s = time.perf_counter()
        kw = {"jac": riccati_jac} if method == "BDF" else {}
        sol = solve_ivp(riccati, (0.0, tf - t0), qf.ravel(), method=method, rtol=1e-7, atol=1e-10,
                        dense_output=True, **kw)
        elapsed = time.perf_counter() - s
        if best is None or elapsed < best[0]:
            best = (elapsed, method, sol)
    riccati_time, riccati_method, rsol = best

    def control(tt, x, tracked):
        ud = float(unom(tt))
        if not tracked:
            return ud
        xd = xnom(tt)
        _, b = ab(xd, ud, *MODEL)
        p = rsol.sol(tf - tt).reshape(4, 4)
        k = rinv @ b.T @ (0.5 * (p + p.T))
        return ud - float((k @ (x - xd))[0])

    finals = {}
    s = time.perf_counter()
    for tracked in (True, False):
        run = solve_ivp(lambda tt, x: f(x, control(tt, x, tracked), *PLANT), (t0, tf), xs[0],
                        method="DOP853", rtol=1e-8, atol=1e-10)
        finals[tracked] = np.linalg.norm(run.y[:, -1] - xnom(tf))
    runs_time = time.perf_counter() - s
    scipy_seconds = riccati_time + runs_time

    ours = j["runs"][0]
    print(f"ocp simulate --track lqr: Riccati {design['riccati_steps']} steps, design + 2 runs {ocp_seconds * 1e3:.2f} ms")
    print("| setup | design + tracked + open-loop run | ocp faster by | final-state error (tracked, open loop) |")
    print("|---|---|---|---|")
    print(f"| scipy: Riccati {riccati_method} ({riccati_time * 1e3:.0f} ms), runs DOP853 ({runs_time * 1e3:.0f} ms) "
          f"| {scipy_seconds * 1e3:.0f} ms | {scipy_seconds / ocp_seconds:.0f}× | {finals[True]:.3e}, {finals[False]:.3e} |")
    print(f"| ocp (BDF, Tsit45) | {ocp_seconds * 1e3:.2f} ms | 1× "
          f"| {ours['tracking']['final_state_error']:.3e}, {ours['open_loop']['tracking']['final_state_error']:.3e} |")
    for a, b in ((finals[True], ours["tracking"]["final_state_error"]),
                 (finals[False], ours["open_loop"]["tracking"]["final_state_error"])):
        if abs(a - b) > 1e-3 * max(abs(b), 1e-9):
            sys.exit(f"the final-state errors disagree: scipy {a:e}, ocp {b:e}")


if __name__ == "__main__":
    main()

#!/usr/bin/env python3
"""ocp's interior-point solver against IPOPT (through CasADi) on the Hock–Schittkowski set.

Both solve the same statements (read from tests/support/hock_schittkowski.rs) from the
standard starts, exact Hessians, tol 1e-8. IPOPT's time is the wall time of the solver call
(the best of 20; the NLP built once before), ocp's the median of `cargo bench --bench nlp -- hock_schittkowski`,
both in this run on this machine. Usage: bench/compare_ipopt.sh (sets up the venv).
"""

import re
import subprocess
import sys
import time
from pathlib import Path

import casadi as ca

ROOT = Path(__file__).resolve().parent.parent
INF = float("inf")


def number(text):
    text = text.strip()
    return {"INF": INF, "-INF": -INF}.get(text, None) if "INF" in text else float(text)


def problems():
    src = (ROOT / "tests/support/hock_schittkowski.rs").read_text()
    for block in re.findall(r"Hs \{(.*?)\n        \}", src, re.S):
        name = re.search(r'name: "(\w+)"', block).group(1)
        free = re.search(r"vars: free\(&\[(.*?)\]\)", block)
        if free:
            vars_ = [(v, -INF, INF) for v in re.findall(r'"(\w+)"', free.group(1))]
        else:
            vars_ = [
                (n, number(lo), number(hi))
                for n, lo, hi in re.findall(r'\("(\w+)", ([^,]+), ([^)]+)\)', re.search(r"vars: vec!\[(.*?)\],\n", block, re.S).group(1))
            ]
        objective = re.search(r'objective: "(.*?)"', block).group(1)
        rows = [(number(lo), e, number(hi)) for lo, e, hi in re.findall(r'Row\(([^,]+), "(.*?)", ([^)]+)\)', block)]
        x0 = re.search(r"x0: vec!\[(.*?)\]", block).group(1)
        if ";" in x0:
            value, count = x0.split(";")
            x0 = [float(value)] * int(count)
        else:
            x0 = [float(v) for v in x0.split(",")]
        yield name, vars_, objective, rows, x0


def casadi_expr(text, symbols):
    python = text.replace("^", "**")
    return eval(python, {"log": ca.log, "exp": ca.exp, "sin": ca.sin, "cos": ca.cos, "sqrt": ca.sqrt}, symbols)


def ipopt(name, vars_, objective, rows, x0):
    xs = [ca.SX.sym(v) for v, _, _ in vars_]
    symbols = {v: x for (v, _, _), x in zip(vars_, xs)}
    f = casadi_expr(objective, symbols)
    g = ca.vertcat(*[casadi_expr(e, symbols) for _, e, _ in rows]) if rows else ca.SX(0, 1)
    nlp = {"x": ca.vertcat(*xs), "f": f, "g": g}
    opts = {"ipopt.tol": 1e-8, "ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes"}
    solver = ca.nlpsol(name, "ipopt", nlp, opts)
    args = dict(x0=x0, lbx=[lo for _, lo, _ in vars_], ubx=[hi for _, _, hi in vars_])
    if rows:
        args.update(lbg=[lo for lo, _, _ in rows], ubg=[hi for _, _, hi in rows])
    best = INF
    for _ in range(20):
        start = time.perf_counter()
        result = solver(**args)
        best = min(best, time.perf_counter() - start)
        stats = solver.stats()
    return best, stats["iter_count"], stats["return_status"], float(result["f"])


def ocp_times():
    out = subprocess.run(
        ["cargo", "bench", "--bench", "nlp", "--", "hock_schittkowski", "pendulum_solve"],
        cwd=ROOT, capture_output=True, text=True, check=True,
    ).stdout
    times = {}
    unit = {"ns": 1e-9, "µs": 1e-6, "ms": 1e-3, "s": 1.0}
    for line in out.splitlines():
        m = re.search(r"(hs\d+|\d+)\s+(\S+) (\S+)\s+│\s+\S+ \S+\s+│\s+(\S+) (\S+)", line)
        if m:
            times[m.group(1)] = float(m.group(4)) * unit[m.group(5)]
    return times


def ocp_iterations():
    """Iteration counts from the test that checks the HS optima."""
    out = subprocess.run(
        ["cargo", "test", "--release", "--test", "nlp", "hock_schittkowski_monotone", "--", "--nocapture"],
        cwd=ROOT, capture_output=True, text=True, check=True,
    ).stderr
    return dict(re.findall(r"(hs\d+): optimal in (\d+) iterations", out))


def pendulum_ipopt(stages, horizon=5.0, a=4.0, umax=0.8):
    """The transcription of tests/support/ocp_shaped.rs, for IPOPT."""
    h = horizon / stages
    X = ca.SX.sym("X", 3, stages + 1)
    w = [h / 2 if k in (0, stages) else h for k in range(stages + 1)]
    f = sum(w[k] * (X[0, k] ** 2 + X[1, k] ** 2 + X[2, k] ** 2) for k in range(stages + 1))
    rhs = lambda k: -a * ca.sin(X[0, k]) + X[2, k]
    g = [X[0, 0], X[1, 0]]
    for k in range(stages):
        g.append(X[0, k + 1] - X[0, k] - h / 2 * (X[1, k] + X[1, k + 1]))
        g.append(X[1, k + 1] - X[1, k] - h / 2 * (rhs(k) + rhs(k + 1)))
    nlp = {"x": ca.vec(X), "f": f, "g": ca.vertcat(*g)}
    opts = {"ipopt.tol": 1e-8, "ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes"}
    solver = ca.nlpsol("pendulum", "ipopt", nlp, opts)
    lbx = [-INF, -INF, -umax] * (stages + 1)
    ubx = [INF, INF, umax] * (stages + 1)
    x0 = [1.0, 0.0, 0.0] * (stages + 1)
    lbg = [1.0] + [0.0] * (2 * stages + 1)
    best = INF
    for _ in range(3):
        start = time.perf_counter()
        result = solver(x0=x0, lbx=lbx, ubx=ubx, lbg=lbg, ubg=lbg)
        best = min(best, time.perf_counter() - start)
    stats = solver.stats()
    return best, stats["iter_count"], stats["return_status"], float(result["f"])


def main():
    ours = ocp_times()
    iterations = ocp_iterations()
    print("| problem | iterations IPOPT / ocp | IPOPT time | ocp time | ratio | f (IPOPT) |")
    print("|---|---|---|---|---|---|")
    ratios = []
    for name, vars_, objective, rows, x0 in problems():
        if name not in ours:
            continue
        t, iters, status, f = ipopt(name, vars_, objective, rows, x0)
        ratio = t / ours[name]
        ratios.append(ratio)
        print(
            f"| {name} | {iters} / {iterations.get(name, '?')} | {t * 1e3:.2f} ms | {ours[name] * 1e6:.1f} µs "
            f"| {ratio:.0f}× | {f:.10g} |"
        )
    for stages in (1000, 10000):
        t, iters, status, f = pendulum_ipopt(stages)
        key = str(stages)
        if key in ours:
            print(
                f"| pendulum, {stages} stages | {iters} / 12–16 | {t * 1e3:.1f} ms | {ours[key] * 1e3:.1f} ms "
                f"| {t / ours[key]:.1f}× | {f:.10g} |"
            )
    if ratios:
        ratios.sort()
        print(f"\nmedian ratio {ratios[len(ratios) // 2]:.0f}× (IPOPT time / ocp time)", file=sys.stderr)


if __name__ == "__main__":
    main()

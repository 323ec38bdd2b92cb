//! `ocp solve`: the derived BVP → the collocation solver → the optimal trajectory in
//! physical time, the cost, and an independent verification.

use crate::Compiled;
use crate::derive::{BcKind, Derivation, Derived, LawKind};
use crate::model::{FinalTime, GuessTarget, Ocp, Problem};
use crate::numeric::{CompiledBvp, Tape};
use crate::solver::{self, Functions, Options, Report, Status};
use crate::symbolic::{Arena, ExprId, Sym, eval};
use rustc_hash::FxHashMap;
use std::time::Instant;

#[derive(Clone, Debug)]
pub struct SolveOptions {
    pub tol: f64,
    /// Initial uniform mesh.
    pub nodes: usize,
    pub max_nodes: usize,
    pub verbose: bool,
    /// Resample the reported trajectory at this many uniform times (else: the final mesh).
    pub samples: Option<usize>,
    /// Collocation order, 4 or 6; `None`: 6 for tight tolerances (≤ 1e-7), else 4.
    pub method: Option<usize>,
}

impl SolveOptions {
    pub fn order(&self) -> usize {
        self.method.unwrap_or(if self.tol <= 1e-7 { 6 } else { 4 })
    }
}

impl Default for SolveOptions {
    fn default() -> Self {
        SolveOptions { tol: 1e-6, nodes: 50, max_nodes: 100_000, verbose: false, samples: None, method: None }
    }
}

/// The trajectory on the final mesh, in physical time.
#[derive(Clone, Debug, Default)]
pub struct Trajectory {
    pub t: Vec<f64>,
    /// Column names: states, controls, costates.
    pub names: Vec<String>,
    pub n_states: usize,
    pub n_controls: usize,
    /// One row per node, in the order of `names`.
    pub rows: Vec<Vec<f64>>,
}

#[derive(Clone, Debug)]
pub struct Verification {
    /// Largest difference at tf between the collocation states and an adaptive RK45
    /// re-integration of the dynamics with the solved control.
    pub reintegration_miss: f64,
    /// For autonomous problems: max |H(t) - H(t0)| along the solution.
    pub hamiltonian_drift: Option<f64>,
    /// For a free final time: H(tf) + dh/dtf.
    pub free_time_condition: Option<f64>,
}

#[derive(Clone, Debug)]
pub struct OcpSolution {
    pub report: Report,
    pub final_time: f64,
    pub cost: f64,
    /// Parameter names and values (tf, nu…).
    pub parameters: Vec<(String, f64)>,
    pub trajectory: Trajectory,
    pub verification: Verification,
    pub solve_seconds: f64,
    /// The collocation order used.
    pub order: usize,
    pub nonsmooth: bool,
    /// For a nonsmooth law that the exact solve could not finish: the smoothing scale of
    /// the reported solution.
    pub smoothing: Option<f64>,
}

/// Why a solve could not even start (never a language error: those come from `compile`).
#[derive(Clone, Debug)]
pub struct SolveError(pub String);

fn values_env<'a>(values: &'a FxHashMap<Sym, f64>) -> impl Fn(Sym) -> Option<f64> + 'a {
    move |s| values.get(&s).copied()
}

/// Evaluates a guess (or default) for every unknown at physical time `t`.
struct Guess {
    exprs: FxHashMap<GuessTarget, ExprId>,
}

/// Everything pointwise that the report needs: controls, dynamics, running cost, H.
struct Pointwise {
    tape: Tape,
    n_controls: usize,
    n_states: usize,
    regs: Vec<f64>,
    out: Vec<f64>,
}

impl Pointwise {
    fn new(arena: &Arena, p: &Ocp, d: &Derivation, values: &FxHashMap<Sym, f64>) -> Result<Self, SolveError> {
        let mut inputs = vec![p.time];
        inputs.extend(p.states.iter().map(|s| s.sym));
        inputs.extend(p.states.iter().map(|s| s.costate));
        inputs.extend(d.controls.iter().filter(|c| c.law.is_none()).map(|c| c.sym));
        if let FinalTime::Free { sym, .. } = &p.tf {
            inputs.push(*sym);
        }
        let laws: FxHashMap<Sym, ExprId> =
            d.controls.iter().filter_map(|c| c.law.map(|l| (c.sym, l))).collect();
        let mut arena = arena.clone();
        let mut outs: Vec<ExprId> =
            d.controls.iter().map(|c| c.law.unwrap_or_else(|| arena.var(c.sym))).collect();
        for &f in &p.dynamics {
            outs.push(arena.subs(f, &laws));
        }
        outs.push(arena.subs(p.running, &laws));
        outs.push(arena.subs(d.hamiltonian, &laws));
        let tape = Tape::compile(&arena, &inputs, values, &outs)
            .map_err(|e| SolveError(format!("cannot evaluate `{}`", e.symbol)))?;
        let regs = vec![0.0; tape.n_registers()];
        let out = vec![0.0; tape.n_outputs()];
        Ok(Pointwise { tape, n_controls: d.controls.len(), n_states: p.states.len(), regs, out })
    }

    /// `(controls, f, g, H)` at time `t`, state-costate `z` (+ algebraic controls) and `tf`.
    fn eval(&mut self, input: &[f64]) -> (&[f64], &[f64], f64, f64) {
        self.tape.eval(input, &mut self.regs, &mut self.out);
        let (m, n) = (self.n_controls, self.n_states);
        (&self.out[..m], &self.out[m..m + n], self.out[m + n], self.out[m + n + 1])
    }
}

pub fn solve_ocp(c: &Compiled, opts: &SolveOptions) -> Result<OcpSolution, SolveError> {
    let (Problem::Ocp(p), Derived::Ocp(d)) = (&c.problem, &c.derived) else {
        return Err(SolveError("not an optimal control problem".into()));
    };
    let arena = &c.arena;
    let bvp = &d.bvp;
    let values: FxHashMap<Sym, f64> = bvp.constants.iter().copied().collect();
    let mut fns =
        CompiledBvp::new(arena, bvp).map_err(|e| SolveError(format!("cannot evaluate `{}`", e.symbol)))?;
    let guess = Guess { exprs: p.guesses.iter().map(|g| (g.target.clone(), g.expr)).collect() };
    let tf_sym = match &p.tf {
        FinalTime::Free { sym, .. } => Some(*sym),
        FinalTime::Fixed { .. } => None,
    };
    let eval_guess = |e: ExprId, t: f64, tf: f64| -> f64 {
        let env = |s: Sym| {
            if s == p.time {
                Some(t)
            } else if Some(s) == tf_sym {
                Some(tf)
            } else {
                values.get(&s).copied()
            }
        };
        eval(arena, e, &env).unwrap_or(0.0)
    };
    let tf_guess = match &p.tf {
        FinalTime::Free { .. } => {
            guess.exprs.get(&GuessTarget::FinalTime).map_or(1.0, |&e| eval_guess(e, p.t0_value, 1.0))
        }
        FinalTime::Fixed { value, .. } => *value,
    };
    let (a, b) = (bvp.interval_values.0, bvp.interval_values.1.unwrap_or(1.0));
    let nodes = opts.nodes.max(2);
    let s: Vec<f64> = (0..nodes).map(|i| a + (b - a) * i as f64 / (nodes - 1) as f64).collect();
    let physical = |si: f64| if bvp.rescaled { p.t0_value + si * (tf_guess - p.t0_value) } else { si };
    let nx = p.states.len();
    let fixed_value = |c: &Option<crate::model::Condition>| {
        c.as_ref().and_then(|c| eval(arena, c.value, &values_env(&values)))
    };
    let mut y = Vec::with_capacity(nodes * 2 * nx);
    for &si in &s {
        let t = physical(si);
        let frac = (t - p.t0_value) / (tf_guess - p.t0_value);
        for k in 0..nx {
            let v = match guess.exprs.get(&GuessTarget::State(k)) {
                Some(&e) => eval_guess(e, t, tf_guess),
                None => match (fixed_value(&p.initial[k]), fixed_value(&p.final_fixed[k])) {
                    (Some(x0), Some(x1)) => x0 + frac * (x1 - x0),
                    (Some(x0), None) => x0,
                    (None, Some(x1)) => x1,
                    (None, None) => 0.0,
                },
            };
            y.push(v);
        }
        for k in 0..nx {
            y.push(guess.exprs.get(&GuessTarget::Costate(k)).map_or(0.0, |&e| eval_guess(e, t, tf_guess)));
        }
    }
    let mut q = Vec::new();
    if tf_sym.is_some() {
        q.push(tf_guess);
    }
    q.extend(std::iter::repeat_n(0.0, d.multipliers.len()));
    let solver_opts = Options {
        tol: opts.tol,
        bc_tol: opts.tol,
        max_nodes: opts.max_nodes,
        verbose: opts.verbose,
        order: opts.order(),
        ..Options::default()
    };
    let start = Instant::now();
    let (report, smoothing) = if bvp.nonsmooth {
        continuation(arena, bvp, &mut fns, s, y, q, &solver_opts)?
    } else {
        (solver::solve(&mut fns, s, y, q, &solver_opts), None)
    };
    let solve_seconds = start.elapsed().as_secs_f64();
    let sol = &report.solution;
    let final_time = if tf_sym.is_some() { sol.q.first().copied().unwrap_or(f64::NAN) } else { tf_guess };
    let time_of = |si: f64| if bvp.rescaled { p.t0_value + si * (final_time - p.t0_value) } else { si };

    let mut point = Pointwise::new(arena, p, d, &values)?;
    let algebraic: Vec<usize> =
        d.controls.iter().enumerate().filter(|(_, c)| c.law.is_none()).map(|(i, _)| i).collect();
    let mut input_at = |fns: &mut CompiledBvp, si: f64, z: &[f64]| -> Vec<f64> {
        let mut v = vec![time_of(si)];
        v.extend_from_slice(z);
        if !algebraic.is_empty() {
            match fns.algebraic(si, z, &sol.q) {
                Some((u, _, _)) => v.extend(u),
                None => v.extend(std::iter::repeat_n(f64::NAN, algebraic.len())),
            }
        }
        if tf_sym.is_some() {
            v.push(final_time);
        }
        v
    };

    // Trajectory and cost (Simpson's rule on each interval, midpoints from the spline).
    let mut names: Vec<String> = p.states.iter().map(|s| s.name.clone()).collect();
    names.extend(d.controls.iter().map(|c| c.name.clone()));
    names.extend(p.states.iter().map(|s| arena.sym_name(s.costate).to_string()));
    let mut rows = Vec::with_capacity(sol.nodes());
    let mut t = Vec::with_capacity(sol.nodes());
    let mut g_nodes = Vec::with_capacity(sol.nodes());
    let mut h_nodes = Vec::with_capacity(sol.nodes());
    for i in 0..sol.nodes() {
        let z = sol.at(i).to_vec();
        let input = input_at(&mut fns, sol.s[i], &z);
        let (u, _, g, h) = point.eval(&input);
        let mut row: Vec<f64> = z[..nx].to_vec();
        row.extend_from_slice(u);
        row.extend_from_slice(&z[nx..2 * nx]);
        rows.push(row);
        g_nodes.push(g);
        h_nodes.push(h);
        t.push(time_of(sol.s[i]));
    }
    let spline = sol.spline();
    let mut zmid = vec![0.0; sol.n];
    let (t_out, rows_out) = match opts.samples.filter(|&k| k >= 2) {
        None => (t.clone(), rows.clone()),
        Some(k) => {
            let (s0, s1) = (sol.s[0], sol.s[sol.nodes() - 1]);
            let mut ts = Vec::with_capacity(k);
            let mut rs = Vec::with_capacity(k);
            for j in 0..k {
                let si = s0 + (s1 - s0) * j as f64 / (k - 1) as f64;
                spline.eval(si, &mut zmid, None);
                let input = input_at(&mut fns, si, &zmid);
                let (u, _, _, _) = point.eval(&input);
                let mut row: Vec<f64> = zmid[..nx].to_vec();
                row.extend_from_slice(u);
                row.extend_from_slice(&zmid[nx..2 * nx]);
                ts.push(time_of(si));
                rs.push(row);
            }
            (ts, rs)
        }
    };
    // Boole's rule on each interval (order 6, so the cost is as accurate as either method).
    let mut running = 0.0;
    for i in 0..sol.nodes().saturating_sub(1) {
        let mut g = [0.0; 3];
        for (j, frac) in [0.25, 0.5, 0.75].into_iter().enumerate() {
            let si = sol.s[i] + frac * (sol.s[i + 1] - sol.s[i]);
            spline.eval(si, &mut zmid, None);
            let input = input_at(&mut fns, si, &zmid);
            g[j] = point.eval(&input).2;
        }
        running += (t[i + 1] - t[i]) / 90.0
            * (7.0 * g_nodes[i] + 32.0 * g[0] + 12.0 * g[1] + 32.0 * g[2] + 7.0 * g_nodes[i + 1]);
    }
    let mut bvals: FxHashMap<Sym, f64> = values.clone();
    let last = sol.nodes() - 1;
    for (k, st) in p.states.iter().enumerate() {
        bvals.insert(st.at_t0, sol.at(0)[k]);
        bvals.insert(st.at_tf, sol.at(last)[k]);
    }
    if let Some(tf) = tf_sym {
        bvals.insert(tf, final_time);
    }
    let terminal = eval(arena, p.terminal, &values_env(&bvals)).unwrap_or(f64::NAN);
    let sign = if p.maximize { -1.0 } else { 1.0 };
    let cost = sign * (terminal + running);

    // Verification: re-integrate the dynamics with the solved control.
    let reintegration_miss = reintegrate(&mut fns, &mut point, sol, &mut input_at, nx, &t);
    let autonomous = !arena.depends_on(d.hamiltonian, &[p.time]);
    let hamiltonian_drift =
        autonomous.then(|| h_nodes.iter().map(|h| (h - h_nodes[0]).abs()).fold(0.0, f64::max));
    let free_time_condition =
        d.boundary_conditions.iter().position(|b| b.kind == BcKind::FreeTime).map(|j| {
            let mut r = vec![0.0; fns.n() + fns.k()];
            fns.bc(sol.at(0), sol.at(last), &sol.q, &mut r, None);
            r[j]
        });
    let mut parameters = Vec::new();
    for (sym, v) in bvp.params.iter().zip(&sol.q) {
        parameters.push((arena.sym_name(*sym).to_string(), *v));
    }
    let nonsmooth = d.controls.iter().any(|c| matches!(c.kind, LawKind::Clamped | LawKind::BangBang));
    Ok(OcpSolution {
        final_time,
        cost,
        parameters,
        trajectory: Trajectory {
            t: t_out,
            names,
            rows: rows_out,
            n_states: nx,
            n_controls: d.controls.len(),
        },
        verification: Verification { reintegration_miss, hamiltonian_drift, free_time_condition },
        solve_seconds,
        order: opts.order(),
        nonsmooth,
        smoothing,
        report,
    })
}

/// Continuation for nonsmooth laws: solve with the kinks smoothed at decreasing scales, each
/// from the previous solution, then the exact problem from the last one. If the exact solve
/// fails (bang-bang laws have a zero derivative almost everywhere), the finest smoothed
/// solution is reported, with its scale.
fn continuation(
    arena: &Arena,
    bvp: &crate::derive::Bvp,
    exact: &mut CompiledBvp,
    s: Vec<f64>,
    y: Vec<f64>,
    q: Vec<f64>,
    opts: &Options,
) -> Result<(Report, Option<f64>), SolveError> {
    let mut arena = arena.clone();
    let mut best: Option<(Report, f64)> = None;
    let (mut s, mut y, mut q) = (s, y, q);
    let mut log = Vec::new();
    for eps in [1.0, 0.3, 0.1, 0.03, 0.01, 3e-3, 1e-3, 3e-4, 1e-4] {
        let smooth = bvp.smoothed(&mut arena, eps);
        let mut fns = CompiledBvp::new(&arena, &smooth)
            .map_err(|e| SolveError(format!("cannot evaluate `{}`", e.symbol)))?;
        let r = solver::solve(&mut fns, s.clone(), y.clone(), q.clone(), opts);
        log.push(format!("smoothing eps = {eps:e}: {}, {} nodes", r.status.name(), r.solution.nodes()));
        if r.status != Status::Converged {
            break;
        }
        s = r.solution.s.clone();
        y = r.solution.y.clone();
        q = r.solution.q.clone();
        best = Some((r, eps));
    }
    let mut r = solver::solve(exact, s, y, q, opts);
    log.push(format!("exact nonsmooth law: {}", r.status.name()));
    if r.status == Status::Converged {
        log.append(&mut r.log);
        r.log = log;
        return Ok((r, None));
    }
    match best {
        Some((mut b, eps)) => {
            log.append(&mut b.log);
            b.log = log;
            Ok((b, Some(eps)))
        }
        None => {
            log.append(&mut r.log);
            r.log = log;
            Ok((r, None))
        }
    }
}

/// Builds the pointwise-tape input at a mesh coordinate from the unknowns there.
type InputAt<'a> = dyn FnMut(&mut CompiledBvp, f64, &[f64]) -> Vec<f64> + 'a;

/// Dormand–Prince RK45 with adaptive steps on the state equations, the control taken from
/// the collocation solution; returns max |x_rk(tf) - x(tf)|.
fn reintegrate(
    fns: &mut CompiledBvp,
    point: &mut Pointwise,
    sol: &solver::Solution,
    input_at: &mut InputAt<'_>,
    nx: usize,
    t: &[f64],
) -> f64 {
    let (s0, s1) = (sol.s[0], sol.s[sol.nodes() - 1]);
    let (t0, t1) = (t[0], t[t.len() - 1]);
    let scale = (s1 - s0) / (t1 - t0);
    let spline = sol.spline();
    let mut z = vec![0.0; sol.n];
    // dx/dt at physical time tt for states x, with costates from the solution.
    let mut rhs = |tt: f64, x: &[f64]| -> Vec<f64> {
        let si = s0 + (tt - t0) * scale;
        spline.eval(si.clamp(s0, s1), &mut z, None);
        z[..nx].copy_from_slice(x);
        let input = input_at(fns, si, &z);
        point.eval(&input).1.to_vec()
    };
    #[rustfmt::skip]
    const A: [[f64; 6]; 6] = [
        [1.0 / 5.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        [3.0 / 40.0, 9.0 / 40.0, 0.0, 0.0, 0.0, 0.0],
        [44.0 / 45.0, -56.0 / 15.0, 32.0 / 9.0, 0.0, 0.0, 0.0],
        [19372.0 / 6561.0, -25360.0 / 2187.0, 64448.0 / 6561.0, -212.0 / 729.0, 0.0, 0.0],
        [9017.0 / 3168.0, -355.0 / 33.0, 46732.0 / 5247.0, 49.0 / 176.0, -5103.0 / 18656.0, 0.0],
        [35.0 / 384.0, 0.0, 500.0 / 1113.0, 125.0 / 192.0, -2187.0 / 6784.0, 11.0 / 84.0],
    ];
    const C: [f64; 6] = [0.2, 0.3, 0.8, 8.0 / 9.0, 1.0, 1.0];
    const E: [f64; 7] =
        [71.0 / 57600.0, 0.0, -71.0 / 16695.0, 71.0 / 1920.0, -17253.0 / 339200.0, 22.0 / 525.0, -1.0 / 40.0];
    let mut x: Vec<f64> = sol.at(0)[..nx].to_vec();
    let mut tt = t0;
    let mut h = (t1 - t0) / 100.0;
    let (rtol, atol) = (1e-10, 1e-10);
    let mut steps = 0;
    while tt < t1 && steps < 200_000 {
        steps += 1;
        h = h.min(t1 - tt);
        let mut k: Vec<Vec<f64>> = vec![rhs(tt, &x)];
        for (stage, row) in A.iter().enumerate() {
            let xs: Vec<f64> =
                (0..nx).map(|i| x[i] + h * (0..=stage).map(|j| row[j] * k[j][i]).sum::<f64>()).collect();
            k.push(rhs(tt + C[stage] * h, &xs));
        }
        let x5: Vec<f64> =
            (0..nx).map(|i| x[i] + h * (0..6).map(|j| A[5][j] * k[j][i]).sum::<f64>()).collect();
        let err = (0..nx)
            .map(|i| {
                let e = h * (0..7).map(|j| E[j] * k[j][i]).sum::<f64>();
                (e / (atol + rtol * x5[i].abs().max(x[i].abs()))).powi(2)
            })
            .sum::<f64>();
        let err = (err / nx as f64).sqrt();
        if !err.is_finite() {
            return f64::NAN;
        }
        if err <= 1.0 {
            tt += h;
            x = x5;
        }
        h *= (0.9 * err.max(1e-10).powf(-0.2)).clamp(0.2, 5.0);
    }
    let end = sol.at(sol.nodes() - 1);
    (0..nx).map(|i| (x[i] - end[i]).abs()).fold(0.0, f64::max)
}

/// A hint for a failed solve: what was tried and what to try next.
pub fn hint(status: &Status) -> &'static str {
    match status {
        Status::Converged => "",
        Status::NewtonFailed => {
            "Newton did not converge from this guess: give `guess` lines closer to the solution (tf, states, costates), more initial nodes (--nodes), or solve an easier version first and continue from it"
        }
        Status::Singular => {
            "the Newton matrix is singular: check that the boundary conditions determine the problem, and try a guess with non-zero costates"
        }
        Status::MaxNodes => "the mesh would exceed --max-nodes: loosen --tol or raise --max-nodes",
        Status::NonFinite(_) => {
            "a NaN or infinity appeared: the guess may leave the domain of a function (log, sqrt, division); give `guess` lines"
        }
        Status::MaxPasses => {
            "the tolerance was not met within the mesh passes: loosen --tol or give a better guess"
        }
    }
}

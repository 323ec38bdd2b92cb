//! From the collocation solution to what the user reads: the controls, dynamics, running
//! cost and H at any point; the trajectory in physical time; the cost.

use super::SolveError;
use crate::derive::Derivation;
use crate::model::{FinalTime, Ocp};
use crate::numeric::{CompiledBvp, Tape};
use crate::solver::Solution;
use crate::symbolic::{Arena, ExprId, Sym, eval};
use rustc_hash::FxHashMap;

/// The trajectory in physical time.
#[derive(Clone, Debug, Default)]
pub struct Trajectory {
    pub t: Vec<f64>,
    /// Column names: states, controls, costates (then multipliers).
    pub names: Vec<String>,
    pub n_states: usize,
    pub n_controls: usize,
    /// Columns after the costates: path-constraint and state-bound multipliers (direct).
    pub n_multipliers: usize,
    /// One row per time, in the order of `names`.
    pub rows: Vec<Vec<f64>>,
}

/// Mesh coordinate ↔ physical time (the BVP runs on τ ∈ [0, 1] when tf is free).
#[derive(Copy, Clone)]
pub(crate) struct Clock {
    pub rescaled: bool,
    pub t0: f64,
    pub tf: f64,
}

impl Clock {
    pub fn time(&self, s: f64) -> f64 {
        if self.rescaled { self.t0 + s * (self.tf - self.t0) } else { s }
    }
}

/// A solved BVP with what its numbers mean.
pub(crate) struct Solved<'a> {
    pub arena: &'a Arena,
    pub p: &'a Ocp,
    pub d: &'a Derivation,
    pub sol: &'a Solution,
    pub clock: Clock,
    /// The constants' values.
    pub values: &'a FxHashMap<Sym, f64>,
}

/// The controls, running cost and Hamiltonian at one point, from the states and
/// costates there (algebraic controls solved for on the way, by the compiled BVP).
pub(crate) struct Pointwise {
    pub fns: CompiledBvp,
    tape: Tape,
    n_controls: usize,
    algebraic: usize,
    tf_free: bool,
    input: Vec<f64>,
    regs: Vec<f64>,
    out: Vec<f64>,
}

/// What [`Pointwise::eval`] returns.
pub(crate) struct Point<'a> {
    pub controls: &'a [f64],
    pub running: f64,
    pub hamiltonian: f64,
}

impl Pointwise {
    pub fn new(
        arena: &Arena,
        p: &Ocp,
        d: &Derivation,
        values: &FxHashMap<Sym, f64>,
        fns: CompiledBvp,
        smoothing: Option<f64>,
    ) -> Result<Self, SolveError> {
        let mut inputs = vec![p.time];
        inputs.extend(p.states.iter().map(|s| s.sym));
        inputs.extend(p.states.iter().map(|s| s.costate));
        inputs.extend(d.controls.iter().filter(|c| c.law.is_none()).map(|c| c.sym));
        if let FinalTime::Free { sym, .. } = &p.tf {
            inputs.push(*sym);
        }
        let mut arena = arena.clone();
        // A solution of the smoothed problem is reported with the smoothed law: the control
        // that produced its states.
        let law = |arena: &mut Arena, l: ExprId| match smoothing {
            Some(eps) => arena.smooth(l, eps),
            None => l,
        };
        let laws: FxHashMap<Sym, ExprId> =
            d.controls.iter().filter_map(|c| c.law.map(|l| (c.sym, law(&mut arena, l)))).collect();
        let mut outs: Vec<ExprId> = d
            .controls
            .iter()
            .map(|c| laws.get(&c.sym).copied().unwrap_or_else(|| arena.var(c.sym)))
            .collect();
        outs.push(arena.subs(p.running, &laws));
        outs.push(arena.subs(d.hamiltonian, &laws));
        let tape = Tape::compile(&arena, &inputs, values, &outs).map_err(SolveError::from)?;
        Ok(Pointwise {
            fns,
            regs: vec![0.0; tape.n_registers()],
            out: vec![0.0; tape.n_outputs()],
            input: Vec::with_capacity(inputs.len()),
            tape,
            n_controls: d.controls.len(),
            algebraic: d.controls.iter().filter(|c| c.law.is_none()).count(),
            tf_free: p.tf.is_free(),
        })
    }

    /// At mesh coordinate `s` with states and costates `z` and parameters `q`.
    pub fn eval(&mut self, clock: &Clock, s: f64, z: &[f64], q: &[f64]) -> Point<'_> {
        self.input.clear();
        self.input.push(clock.time(s));
        self.input.extend_from_slice(z);
        if self.algebraic > 0 {
            match self.fns.algebraic(s, z, q) {
                Some((u, _, _)) => self.input.extend(u),
                None => self.input.extend(std::iter::repeat_n(f64::NAN, self.algebraic)),
            }
        }
        if self.tf_free {
            self.input.push(clock.tf);
        }
        self.tape.eval(&self.input, &mut self.regs, &mut self.out);
        let m = self.n_controls;
        Point { controls: &self.out[..m], running: self.out[m], hamiltonian: self.out[m + 1] }
    }
}

/// One trajectory row: states, controls, costates.
fn row(z: &[f64], controls: &[f64], nx: usize) -> Vec<f64> {
    let mut r = Vec::with_capacity(2 * nx + controls.len());
    r.extend_from_slice(&z[..nx]);
    r.extend_from_slice(controls);
    r.extend_from_slice(&z[nx..2 * nx]);
    r
}

/// The running cost and H at every mesh node, with the node times.
pub(crate) struct NodeValues {
    pub t: Vec<f64>,
    pub controls: Vec<Vec<f64>>,
    pub running: Vec<f64>,
    pub hamiltonian: Vec<f64>,
}

/// The trajectory on the final mesh, or resampled at `samples` uniform times; and the node
/// values the cost and the verification need.
pub(crate) fn trajectory(
    solved: &Solved<'_>,
    point: &mut Pointwise,
    samples: Option<usize>,
) -> (Trajectory, NodeValues) {
    let Solved { arena, p, d, sol, ref clock, .. } = *solved;
    let nx = p.states.len();
    let mut names: Vec<String> = p.states.iter().map(|s| s.name.clone()).collect();
    names.extend(d.controls.iter().map(|c| c.name.clone()));
    names.extend(p.states.iter().map(|s| arena.sym_name(s.costate).to_string()));
    let m = sol.nodes();
    let mut nodes = NodeValues {
        t: Vec::with_capacity(m),
        controls: Vec::with_capacity(m),
        running: Vec::with_capacity(m),
        hamiltonian: Vec::with_capacity(m),
    };
    let mut rows = Vec::with_capacity(m);
    for i in 0..m {
        let z = sol.at(i);
        let pt = point.eval(clock, sol.s[i], z, &sol.q);
        rows.push(row(z, pt.controls, nx));
        nodes.controls.push(pt.controls.to_vec());
        nodes.running.push(pt.running);
        nodes.hamiltonian.push(pt.hamiltonian);
        nodes.t.push(clock.time(sol.s[i]));
    }
    let (t, rows) = match samples.filter(|&k| k >= 2) {
        None => (nodes.t.clone(), rows),
        Some(k) => {
            let spline = sol.spline();
            let mut z = vec![0.0; sol.n];
            let (s0, s1) = (sol.s[0], sol.s[m - 1]);
            let mut ts = Vec::with_capacity(k);
            let mut rs = Vec::with_capacity(k);
            for j in 0..k {
                let si = s0 + (s1 - s0) * j as f64 / (k - 1) as f64;
                spline.eval(si, &mut z, None);
                let pt = point.eval(clock, si, &z, &sol.q);
                rs.push(row(&z, pt.controls, nx));
                ts.push(clock.time(si));
            }
            (ts, rs)
        }
    };
    let trajectory =
        Trajectory { t, names, n_states: nx, n_controls: d.controls.len(), n_multipliers: 0, rows };
    (trajectory, nodes)
}

/// The cost as the user wrote it: the terminal part at the solved end values, plus the
/// running part by Boole's rule on each interval (order 6, so the cost is as accurate as
/// either collocation method), its interior points from the continuous solution.
pub(crate) fn cost(solved: &Solved<'_>, point: &mut Pointwise, nodes: &NodeValues) -> f64 {
    let Solved { arena, p, sol, ref clock, values, .. } = *solved;
    let spline = sol.spline();
    let mut z = vec![0.0; sol.n];
    let mut running = 0.0;
    for i in 0..sol.nodes().saturating_sub(1) {
        let mut g = [0.0; 3];
        for (j, frac) in [0.25, 0.5, 0.75].into_iter().enumerate() {
            let si = sol.s[i] + frac * (sol.s[i + 1] - sol.s[i]);
            spline.eval(si, &mut z, None);
            g[j] = point.eval(clock, si, &z, &sol.q).running;
        }
        running += boole(nodes.t[i + 1] - nodes.t[i], nodes.running[i], g, nodes.running[i + 1]);
    }
    let last = sol.nodes() - 1;
    objective(arena, p, values, (sol.at(0), sol.at(last)), clock.tf, running)
}

/// Boole's rule on an interval of length `dt`: the ends' values and those at 1/4, 1/2, 3/4.
pub(crate) fn boole(dt: f64, ga: f64, g: [f64; 3], gb: f64) -> f64 {
    dt / 90.0 * (7.0 * ga + 32.0 * g[0] + 12.0 * g[1] + 32.0 * g[2] + 7.0 * gb)
}

/// The objective as the user wrote it (maximised: its sign turned back) from the running
/// cost's integral and the terminal cost at the end states `(x(t0), x(tf))` (each slice
/// starting with the states) and tf.
pub(crate) fn objective(
    arena: &Arena,
    p: &Ocp,
    values: &FxHashMap<Sym, f64>,
    (first, last): (&[f64], &[f64]),
    tf: f64,
    running: f64,
) -> f64 {
    let mut at_ends = values.clone();
    for (k, st) in p.states.iter().enumerate() {
        at_ends.insert(st.at_t0, first[k]);
        at_ends.insert(st.at_tf, last[k]);
    }
    if let FinalTime::Free { sym, .. } = &p.tf {
        at_ends.insert(*sym, tf);
    }
    let terminal = eval(arena, p.terminal, &|s| at_ends.get(&s).copied()).unwrap_or(f64::NAN);
    let sign = if p.maximize { -1.0 } else { 1.0 };
    sign * (terminal + running)
}

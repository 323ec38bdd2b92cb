//! Static problems (lecture 3.2): every stationary point of the Lagrangian found from many
//! starts, deduplicated and classified by the second-order conditions on the tangent space
//! of the constraints.

use super::SolveError;
use crate::derive::StaticDerivation;
use crate::model::StaticProblem;
use crate::numeric::{Tape, dense};
use crate::symbolic::{Arena, ExprId, Sym};
use rustc_hash::FxHashMap;
use serde::Serialize;

#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum PointKind {
    Minimum,
    Maximum,
    Saddle,
    /// The reduced Hessian is singular: second-order conditions do not decide.
    Degenerate,
}

#[derive(Clone, Debug, Serialize)]
pub struct Candidate {
    pub point: Vec<(String, f64)>,
    pub multipliers: Vec<(String, f64)>,
    /// The objective as the user wrote it (not negated for `maximize`).
    pub objective: f64,
    pub kind: PointKind,
}

impl StaticSolution {
    /// `converged` (an optimum of the wanted kind was found), `no_minimum` / `no_maximum`
    /// (stationary points, none of that kind), `no_stationary_point`.
    pub fn status(&self) -> &'static str {
        match (self.optimum, self.candidates.is_empty(), self.maximize) {
            (Some(_), _, _) => "converged",
            (None, true, _) => "no_stationary_point",
            (None, false, false) => "no_minimum",
            (None, false, true) => "no_maximum",
        }
    }

    pub fn succeeded(&self) -> bool {
        self.optimum.is_some()
    }
}

#[derive(Clone, Debug, Serialize)]
pub struct StaticSolution {
    pub candidates: Vec<Candidate>,
    /// Index into `candidates` of the optimum (best minimum, or best maximum for `maximize`).
    pub optimum: Option<usize>,
    pub starts: usize,
    pub solve_seconds: f64,
    /// Whether the objective is maximised (the optimum is then the best maximum).
    pub maximize: bool,
}

/// The Lagrange conditions, their Jacobian and the objective as one tape.
struct Conditions {
    tape: Tape,
    dim: usize,
    regs: Vec<f64>,
    out: Vec<f64>,
}

impl Conditions {
    fn eval(&mut self, w: &[f64]) {
        self.tape.eval(w, &mut self.regs, &mut self.out);
    }
    fn residual(&self) -> &[f64] {
        &self.out[..self.dim]
    }
    /// Rows: conditions; columns: unknowns (variables, then multipliers).
    fn jacobian(&self) -> &[f64] {
        &self.out[self.dim..self.dim + self.dim * self.dim]
    }
    fn objective(&self) -> f64 {
        self.out[self.dim + self.dim * self.dim]
    }
}

const STARTS: usize = 400;

pub(crate) fn solve(
    arena: &Arena,
    p: &StaticProblem,
    d: &StaticDerivation,
) -> Result<StaticSolution, SolveError> {
    let start = std::time::Instant::now();
    let mut values: FxHashMap<Sym, f64> = p.constants.iter().map(|k| (k.sym, k.value)).collect();
    if let Some(pi) = arena.lookup_symbol("pi") {
        values.insert(pi, std::f64::consts::PI);
    }
    let mut outs: Vec<ExprId> = d.conditions.clone();
    outs.extend(d.jacobian.iter().flatten().copied());
    outs.push(p.objective);
    let tape = Tape::compile(arena, &d.unknowns, &values, &outs)?;
    let mut conds = Conditions {
        regs: vec![0.0; tape.n_registers()],
        out: vec![0.0; tape.n_outputs()],
        dim: p.variables.len() + d.multipliers.len(),
        tape,
    };
    let found = stationary_points(&mut conds);
    let sign = if p.maximize { -1.0 } else { 1.0 };
    let candidates: Vec<Candidate> = found
        .iter()
        .map(|w| {
            conds.eval(w);
            let kind_min = classify(conds.jacobian(), p.variables.len(), d.multipliers.len());
            // Kinds of the user's objective (the problem minimises -f for `maximize`).
            let kind = match (p.maximize, kind_min) {
                (true, PointKind::Minimum) => PointKind::Maximum,
                (true, PointKind::Maximum) => PointKind::Minimum,
                (_, k) => k,
            };
            Candidate {
                point: p.variables.iter().zip(w).map(|(v, x)| (v.name.clone(), *x)).collect(),
                multipliers: d
                    .multipliers
                    .iter()
                    .zip(&w[p.variables.len()..])
                    .map(|(m, x)| (arena.sym_name(*m).to_string(), *x))
                    .collect(),
                objective: sign * conds.objective(),
                kind,
            }
        })
        .collect();
    let wanted = if p.maximize { PointKind::Maximum } else { PointKind::Minimum };
    let optimum = candidates
        .iter()
        .enumerate()
        .filter(|(_, c)| c.kind == wanted)
        .min_by(|a, b| (sign * a.1.objective).total_cmp(&(sign * b.1.objective)))
        .map(|(i, _)| i);
    Ok(StaticSolution {
        candidates,
        optimum,
        starts: STARTS,
        solve_seconds: start.elapsed().as_secs_f64(),
        maximize: p.maximize,
    })
}

/// Newton on the Lagrange conditions from deterministic quasi-random (Halton) starts in a
/// box around the origin; the distinct converged points, sorted.
fn stationary_points(conds: &mut Conditions) -> Vec<Vec<f64>> {
    let dim = conds.dim;
    let halton = |i: usize, base: usize| {
        let (mut f, mut r, mut k) = (1.0, 0.0, i);
        while k > 0 {
            f /= base as f64;
            r += f * (k % base) as f64;
            k /= base;
        }
        r
    };
    const PRIMES: [usize; 12] = [2, 3, 5, 7, 11, 13, 17, 19, 23, 29, 31, 37];
    let mut found: Vec<Vec<f64>> = Vec::new();
    for s in 1..=STARTS {
        let mut w: Vec<f64> = (0..dim).map(|j| 8.0 * (halton(s, PRIMES[j % 12]) - 0.5)).collect();
        let mut ok = false;
        for _ in 0..50 {
            conds.eval(&w);
            let norm = conds.residual().iter().fold(0.0f64, |a, v| a.max(v.abs()));
            if !norm.is_finite() {
                break;
            }
            if norm < 1e-12 {
                ok = true;
                break;
            }
            let Some(step) = dense::solve_many(conds.jacobian(), dim, conds.residual(), 1) else { break };
            for (x, dx) in w.iter_mut().zip(step) {
                *x -= dx;
            }
        }
        if ok && !found.iter().any(|g| g.iter().zip(&w).all(|(a, b)| (a - b).abs() < 1e-6 * (1.0 + a.abs())))
        {
            found.push(w);
        }
    }
    found.sort_by(|a, b| {
        a.iter().zip(b).map(|(x, y)| x.total_cmp(y)).find(|o| o.is_ne()).unwrap_or(std::cmp::Ordering::Equal)
    });
    found
}

/// The second-order test for the minimised objective: the Hessian of the Lagrangian (the
/// top-left block of the conditions' Jacobian) reduced to the null space of the constraint
/// gradients (its bottom-left block).
fn classify(jac: &[f64], nv: usize, nm: usize) -> PointKind {
    let dim = nv + nm;
    let hess: Vec<f64> = (0..nv).flat_map(|i| (0..nv).map(move |j| jac[i * dim + j])).collect();
    let grads: Vec<f64> = (0..nm).flat_map(|i| (0..nv).map(move |j| jac[(nv + i) * dim + j])).collect();
    let (z, r) = dense::null_space(&grads, nm, nv);
    let mut reduced = vec![0.0; r * r];
    for a in 0..r {
        for b in 0..r {
            let mut v = 0.0;
            for i in 0..nv {
                for j in 0..nv {
                    v += z[i * r + a] * hess[i * nv + j] * z[j * r + b];
                }
            }
            reduced[a * r + b] = v;
        }
    }
    let ev = dense::symmetric_eigenvalues(&reduced, r);
    let scale = hess.iter().fold(1.0f64, |a, v| a.max(v.abs()));
    if ev.iter().any(|e| e.abs() <= 1e-9 * scale) {
        PointKind::Degenerate
    } else if ev.iter().all(|e| *e > 0.0) {
        PointKind::Minimum
    } else if ev.iter().all(|e| *e < 0.0) {
        PointKind::Maximum
    } else {
        PointKind::Saddle
    }
}

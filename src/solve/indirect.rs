//! The indirect method's driver: the derived BVP → the collocation solver (with smoothing
//! continuation for nonsmooth laws) → the trajectory, the cost and the verification.

use super::cold::Pinned;
use super::minimum::{self, Hamiltonian, MinimumPrinciple};
use super::trajectory::{self, Clock, Pointwise, Solved, Trajectory};
use super::verify::{self, Verification};
use super::{SolveError, SolveOptions, SolveStatus, guess};
use crate::derive::{BcKind, Bvp, Derivation, LawKind};
use crate::model::Ocp;
use crate::numeric::CompiledBvp;
use crate::solver::{self, Event, Observer, Options, Order, Report, Status};
use crate::symbolic::{Arena, Sym};
use rustc_hash::FxHashMap;
use std::time::Instant;

#[derive(Clone, Debug)]
pub struct OcpSolution {
    /// What the solve certifies; `report.status` is the collocation solver's part of it.
    pub status: SolveStatus,
    pub report: Report,
    pub final_time: f64,
    pub cost: f64,
    /// Parameter names and values (tf, nu…).
    pub parameters: Vec<(String, f64)>,
    pub trajectory: Trajectory,
    pub verification: Verification,
    pub minimum_principle: MinimumPrinciple,
    pub solve_seconds: f64,
    /// The collocation method used.
    pub order: Order,
    pub nonsmooth: bool,
    /// For a nonsmooth law that the exact solve could not finish: the smoothing scale of
    /// the reported solution.
    pub smoothing: Option<f64>,
}

impl OcpSolution {
    /// A success status (`converged` or `converged_smoothed`).
    pub fn succeeded(&self) -> bool {
        self.status.succeeded()
    }
}

pub(crate) fn solve(
    arena: &Arena,
    p: &Ocp,
    d: &Derivation,
    opts: &SolveOptions,
    observer: &mut dyn Observer,
) -> Result<OcpSolution, SolveError> {
    let bvp = &d.bvp;
    let values: FxHashMap<Sym, f64> = bvp.constants.iter().copied().collect();
    let mut fns = CompiledBvp::new(arena, bvp)?;
    let start = guess::start(arena, p, d, &values, opts.nodes());
    fns.seed_algebraic(&start.algebraic);
    let solver_opts = opts.solver_options();
    let timer = Instant::now();
    let (report, smoothing) = if bvp.nonsmooth {
        continuation(arena, bvp, &mut fns, start.s, start.y, start.q, &solver_opts, observer)?
    } else {
        let free_time = d.boundary_conditions.iter().position(|b| b.kind == BcKind::FreeTime);
        let first = solver::solve(
            &mut fns,
            start.s.clone(),
            start.y.clone(),
            start.q.clone(),
            &solver_opts,
            observer,
        );
        match free_time {
            Some(row) if first.status == Status::Singular => {
                (pinned_then_free(&mut fns, row, first, &start, &solver_opts, observer), None)
            }
            _ => (first, None),
        }
    };
    let solve_seconds = timer.elapsed().as_secs_f64();
    let sol = &report.solution;
    let final_time = if p.tf.is_free() { sol.q.first().copied().unwrap_or(f64::NAN) } else { start.tf };
    let clock = Clock { rescaled: bvp.rescaled, t0: p.t0_value, tf: final_time };
    let mut point = Pointwise::new(arena, p, d, &values, fns, smoothing)?;
    let solved = Solved { arena, p, d, sol, clock };
    let (trajectory, nodes) = trajectory::trajectory(&solved, &mut point, opts.samples());
    let cost = trajectory::cost(&solved, &mut point, &nodes, &values);
    let verification = verify::verify(&solved, &mut point, &nodes, opts.tol());
    let mut hamiltonian = Hamiltonian::new(arena, p, d, &values)?;
    let z_at = |i: usize| sol.at(i);
    let at_nodes = minimum::Nodes {
        t: &nodes.t,
        z: &z_at,
        controls: &nodes.controls,
        tf: p.tf.is_free().then_some(final_time),
    };
    let minimum_principle = minimum::check(p, d, &mut hamiltonian, &at_nodes, smoothing);
    let status = if report.status != Status::Converged {
        SolveStatus::Failed(report.status.clone())
    } else if final_time.partial_cmp(&p.t0_value) != Some(std::cmp::Ordering::Greater) {
        SolveStatus::FinalTimeNotAfterStart
    } else if !minimum_principle.holds() {
        SolveStatus::NotMinimum
    } else if !verification.agrees() {
        SolveStatus::Unverified
    } else if let Some(eps) = smoothing {
        SolveStatus::ConvergedSmoothed(eps)
    } else {
        SolveStatus::Converged
    };
    let parameters =
        bvp.params.iter().zip(&sol.q).map(|(s, v)| (arena.sym_name(*s).to_string(), *v)).collect();
    Ok(OcpSolution {
        status,
        minimum_principle,
        final_time,
        cost,
        parameters,
        trajectory,
        verification,
        solve_seconds,
        order: solver_opts.order,
        nonsmooth: d.controls.iter().any(|c| matches!(c.kind, LawKind::Clamped | LawKind::BangBang)),
        smoothing,
        report,
    })
}

/// A cold start that found the Newton matrix singular: solve with tf pinned at its guess
/// (see `cold`), then the free-time problem from that solution. Reports the free solve if
/// it ran, else the first attempt; `tried` lists every stage.
fn pinned_then_free(
    fns: &mut CompiledBvp,
    row: usize,
    first: Report,
    start: &guess::Start,
    opts: &Options,
    observer: &mut dyn Observer,
) -> Report {
    let mut log = first.log.clone();
    log.push(format!("singular from the guess: solving with tf pinned at {} first", start.tf));
    observer.event(&Event::Stage(&format!("cold start: tf pinned at {}", start.tf)));
    let mut pinned = Pinned { inner: fns, row, param: 0, value: start.tf };
    // Only a start for the free-time solve: a loose tolerance and order 4 (the more robust
    // from a poor guess) are enough.
    let loose = Options {
        tol: opts.tol.max(1e-3),
        bc_tol: opts.bc_tol.max(1e-3),
        order: Order::Four,
        ..opts.clone()
    };
    let fixed =
        solver::solve(&mut pinned, start.s.clone(), start.y.clone(), start.q.clone(), &loose, observer);
    log.push(format!("tf pinned: {}, {} nodes", fixed.status.name(), fixed.solution.nodes()));
    if fixed.status != Status::Converged {
        let mut r = first;
        r.log = log;
        return r;
    }
    observer.event(&Event::Stage("free final time, from the pinned solution"));
    let sol = fixed.solution;
    let mut free = solver::solve(fns, sol.s, sol.y, sol.q, opts, observer);
    log.push(format!("free tf from it: {}", free.status.name()));
    free.newton_iterations += fixed.newton_iterations + first.newton_iterations;
    free.jacobians += fixed.jacobians + first.jacobians;
    log.append(&mut free.log);
    free.log = log;
    free
}

/// Continuation for nonsmooth laws: solve with the kinks smoothed at decreasing scales, each
/// from the previous solution, then the exact problem from the last one. If the exact solve
/// fails (bang-bang laws have a zero derivative almost everywhere), the finest smoothed
/// solution is reported, with its scale.
#[allow(clippy::too_many_arguments)]
fn continuation(
    arena: &Arena,
    bvp: &Bvp,
    exact: &mut CompiledBvp,
    s: Vec<f64>,
    y: Vec<f64>,
    q: Vec<f64>,
    opts: &Options,
    observer: &mut dyn Observer,
) -> Result<(Report, Option<f64>), SolveError> {
    let mut arena = arena.clone();
    let mut best: Option<(Report, f64)> = None;
    let (mut s, mut y, mut q) = (s, y, q);
    let mut log = Vec::new();
    for eps in [1.0, 0.3, 0.1, 0.03, 0.01, 3e-3, 1e-3, 3e-4, 1e-4] {
        let smooth = bvp.smoothed(&mut arena, eps);
        let mut fns = CompiledBvp::new(&arena, &smooth)?;
        observer.event(&Event::Stage(&format!("smoothing eps = {eps:e}")));
        let r = solver::solve(&mut fns, s.clone(), y.clone(), q.clone(), opts, observer);
        log.push(format!("smoothing eps = {eps:e}: {}, {} nodes", r.status.name(), r.solution.nodes()));
        if r.status != Status::Converged {
            break;
        }
        s = r.solution.s.clone();
        y = r.solution.y.clone();
        q = r.solution.q.clone();
        best = Some((r, eps));
    }
    observer.event(&Event::Stage("exact nonsmooth law"));
    let r = solver::solve(exact, s, y, q, opts, observer);
    log.push(format!("exact nonsmooth law: {}", r.status.name()));
    let (mut chosen, eps) = match best {
        Some((b, eps)) if r.status != Status::Converged => (b, Some(eps)),
        _ => (r, None),
    };
    log.append(&mut chosen.log);
    chosen.log = log;
    Ok((chosen, eps))
}

/// A hint for a solve that did not succeed: what to try next.
pub fn hint(status: &SolveStatus) -> &'static str {
    match status {
        SolveStatus::Converged | SolveStatus::ConvergedSmoothed(_) => "",
        SolveStatus::NotMinimum => {
            "the BVP converged to an extremal whose control does not minimise H (dH/du = 0 holds, but at a maximum or saddle of H): give `guess` lines for the control or the costates near the minimising branch"
        }
        SolveStatus::Unverified => {
            "the dynamics re-integrated with the solved control do not reproduce the solved states (see the verification line): the solution is not trustworthy; try a tighter --tol, more --nodes, or other guesses"
        }
        SolveStatus::FinalTimeNotAfterStart => {
            "the BVP converged to a final time at or before the initial time, which is no solution: give `guess tf = …` (a positive horizon) and guesses for the costates, or check that the target can be reached"
        }
        SolveStatus::Failed(s) => solver_hint(s),
    }
}

fn solver_hint(status: &Status) -> &'static str {
    match status {
        Status::Converged => "",
        Status::NewtonFailed => {
            "Newton did not converge from this guess: give `guess` lines closer to the solution (tf, states, costates), more initial nodes (--nodes), or solve an easier version first and continue from it"
        }
        Status::Singular => {
            "the Newton matrix is singular: check that the boundary conditions determine the problem, and try a guess with non-zero costates"
        }
        Status::MaxNodes => "the mesh would exceed --max-nodes: loosen --tol or raise --max-nodes",
        Status::NonFinite(at) if at.contains("dH/du = 0 has no root") => {
            "give `guess` lines for the costates (and the control) so that dH/du = 0 has a root from the start"
        }
        Status::NonFinite(_) => {
            "a NaN or infinity appeared: the guess may leave the domain of a function (log, sqrt, division); give `guess` lines"
        }
        Status::MaxPasses => {
            "the tolerance was not met within the mesh passes: loosen --tol or give a better guess"
        }
        Status::Roundoff => {
            "the residual is at roundoff and refining the mesh does not lower it: --tol is below what double precision gives here; use --tol 1e-12 or more"
        }
    }
}

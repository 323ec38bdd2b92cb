//! A primal–dual interior-point method for nonlinear programs, after Wächter & Biegler
//! (2006), the algorithm of IPOPT:
//! ```text
//! minimise f(x)  subject to  g_l ≤ g(x) ≤ g_u,  x_l ≤ x ≤ x_u
//! ```
//! Log-barrier with bound multipliers, fraction to the boundary, a filter line search with
//! second-order corrections, inertia correction of the KKT matrix (so nonconvex problems go
//! to minima, not saddles), a monotone or an adaptive barrier update, gradient-based
//! scaling, a restoration phase for steps that cannot reduce the infeasibility, warm starts.
//!
//! Sign convention (IPOPT's): the Lagrangian is
//! `f + yᵀg − z_lᵀ(x − x_l) − z_uᵀ(x_u − x)` with `z_l, z_u ≥ 0`, so at a solution
//! `∇f + Jᵀy = z_l − z_u`; a constraint at its lower bound has `y ≤ 0`, at its upper `y ≥ 0`.
//!
//! Architecture invariant: like the collocation solver, this knows nothing of the language
//! or of optimal control; it sees numbers through [`Problem`].

mod banded;
mod ipm;
pub mod kkt;
mod ldl;
mod model;
mod project;
mod restoration;

use std::fmt;

pub use banded::BandedLdlt;
pub use kkt::{Inertia, KktError, KktPattern, KktSolver, SparseLdlt};
pub use ldl::UpLookingLdlt;
pub use project::{ProjectParams, Projection, Projector};

/// Bounds at or beyond this magnitude are absent (IPOPT's `nlp_lower_bound_inf`).
pub const INFINITY: f64 = 1e19;

/// The problem as the solver sees it. Values go into caller-owned buffers.
pub trait Problem {
    /// `(n, m)`: variables and constraints.
    fn dimensions(&self) -> (usize, usize);
    /// Bounds on the variables and the constraints; `±INFINITY` or beyond for none, equal
    /// bounds for an equality (or a fixed variable).
    fn bounds(&self, x_l: &mut [f64], x_u: &mut [f64], g_l: &mut [f64], g_u: &mut [f64]);
    fn objective(&mut self, x: &[f64]) -> f64;
    fn gradient(&mut self, x: &[f64], out: &mut [f64]);
    fn constraints(&mut self, x: &[f64], out: &mut [f64]);
    /// The structurally nonzero entries of the constraint Jacobian, `(row, col)`.
    fn jacobian_pattern(&self) -> Vec<(usize, usize)>;
    /// Values in the order of [`jacobian_pattern`](Problem::jacobian_pattern).
    fn jacobian(&mut self, x: &[f64], out: &mut [f64]);
    /// The nonzero entries of one triangle of the Hessian of the Lagrangian, `(row, col)`.
    fn hessian_pattern(&self) -> Vec<(usize, usize)>;
    /// `σ∇²f + Σ yⱼ∇²gⱼ` in the order of [`hessian_pattern`](Problem::hessian_pattern).
    fn hessian(&mut self, x: &[f64], sigma: f64, y: &[f64], out: &mut [f64]);
}

/// How the barrier parameter μ goes to zero.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Barrier {
    /// Fiacco–McCormick: μ is decreased once each barrier problem is solved (IPOPT's default).
    Monotone,
    /// μ from the average complementarity each iteration (LOQO's rule), falling back to the
    /// monotone mode while the KKT error fails to decrease (Nocedal, Wächter & Waltz 2009).
    Adaptive,
}

/// Options, with IPOPT's defaults.
#[derive(Clone, Debug)]
pub struct Options {
    /// Scaled overall optimality error for `optimal`.
    pub tol: f64,
    pub max_iter: usize,
    /// Unscaled limits also required for `optimal`.
    pub constr_viol_tol: f64,
    pub dual_inf_tol: f64,
    pub compl_inf_tol: f64,
    /// `acceptable`: this error over `acceptable_iter` successive iterations.
    pub acceptable_tol: f64,
    pub acceptable_iter: usize,
    pub acceptable_constr_viol_tol: f64,
    pub barrier: Barrier,
    /// Initial μ; for warm starts a small value keeps the start (1e-4 … 1e-6).
    pub mu_init: f64,
    /// How far the start is pushed inside its bounds (relative), 1e-2 cold, 1e-3 warm.
    pub bound_push: f64,
    /// Gradient-based scaling of the objective and the constraints.
    pub scaling: bool,
    /// Iterates beyond this norm are `diverging`.
    pub diverging_tol: f64,
    /// A feasible objective below this is `unbounded`.
    pub unbounded_below: f64,
    /// Whether a failing line search may enter the restoration phase.
    pub restoration: bool,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            tol: 1e-8,
            max_iter: 3000,
            constr_viol_tol: 1e-4,
            dual_inf_tol: 1.0,
            compl_inf_tol: 1e-4,
            acceptable_tol: 1e-6,
            acceptable_iter: 15,
            acceptable_constr_viol_tol: 1e-2,
            barrier: Barrier::Monotone,
            mu_init: 0.1,
            bound_push: 1e-2,
            scaling: true,
            diverging_tol: 1e20,
            unbounded_below: -1e20,
            restoration: true,
        }
    }
}

/// Where a solve starts. Multipliers given make a warm start.
#[derive(Clone, Debug, Default)]
pub struct Start {
    pub x: Vec<f64>,
    /// Constraint multipliers `y` and bound multipliers `z_l`, `z_u` (see the module's sign
    /// convention), from an earlier solve.
    pub multipliers: Option<Multipliers>,
}

#[derive(Clone, Debug, Default, PartialEq)]
pub struct Multipliers {
    pub y: Vec<f64>,
    pub z_l: Vec<f64>,
    pub z_u: Vec<f64>,
}

#[derive(Clone, Debug, PartialEq)]
pub enum Status {
    /// The tolerances are met.
    Optimal,
    /// Only the acceptable tolerances are met (a success that says so).
    Acceptable,
    /// Converged to a local minimiser of the infeasibility: these constraints (and variables
    /// with crossed bounds, as `m + i`) stay violated.
    Infeasible {
        violated: Vec<usize>,
    },
    /// The objective decreases without bound on the feasible set.
    Unbounded,
    IterationLimit,
    /// The iterates grow beyond `diverging_tol`.
    Diverging,
    /// A function or derivative was not finite at the start or could not be avoided.
    NonFinite,
    /// The line search failed and so did the restoration phase.
    RestorationFailed,
    /// A stationary point that is not a minimum (negative curvature along the constraints:
    /// a saddle or a maximum), to which perturbed restarts returned.
    NotMinimum,
}

impl Status {
    pub fn name(&self) -> &'static str {
        match self {
            Status::Optimal => "optimal",
            Status::Acceptable => "acceptable",
            Status::Infeasible { .. } => "infeasible",
            Status::Unbounded => "unbounded",
            Status::IterationLimit => "iteration_limit",
            Status::Diverging => "diverging",
            Status::NonFinite => "non_finite",
            Status::RestorationFailed => "restoration_failed",
            Status::NotMinimum => "not_minimum",
        }
    }

    pub fn success(&self) -> bool {
        matches!(self, Status::Optimal | Status::Acceptable)
    }
}

impl fmt::Display for Status {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// The final errors, unscaled (as the termination test reads them), and the scaled overall
/// error the tolerance applies to.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Errors {
    pub primal: f64,
    pub dual: f64,
    pub complementarity: f64,
    pub overall: f64,
}

#[derive(Clone, Debug)]
pub struct Report {
    pub status: Status,
    pub x: Vec<f64>,
    pub objective: f64,
    /// `g(x)`.
    pub constraints: Vec<f64>,
    pub multipliers: Multipliers,
    pub iterations: usize,
    pub restorations: usize,
    pub errors: Errors,
    /// μ at the end (for warm starts).
    pub mu: f64,
}

/// One line of the iteration log, as IPOPT prints it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Iteration {
    pub iter: usize,
    /// Unscaled objective.
    pub objective: f64,
    /// Unscaled constraint violation (max norm).
    pub inf_pr: f64,
    /// Scaled dual infeasibility (max norm).
    pub inf_du: f64,
    pub mu: f64,
    /// Max norm of the primal step.
    pub step: f64,
    /// The Hessian shift δw (0 when none was needed).
    pub regularization: f64,
    pub alpha_du: f64,
    pub alpha_pr: f64,
    pub line_search_trials: usize,
    /// An iteration of the restoration phase.
    pub restoration: bool,
}

/// A problem the solver cannot start on (inconsistent dimensions or patterns).
#[derive(Clone, Debug, PartialEq)]
pub struct InvalidProblem(pub String);

impl fmt::Display for InvalidProblem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "invalid problem: {}", self.0)
    }
}

/// Solves with the default sparse KKT solver ([`default_kkt`]).
pub fn solve(
    problem: &mut dyn Problem,
    start: &Start,
    options: &Options,
    observer: &mut dyn super::Observer,
) -> Result<Report, InvalidProblem> {
    solve_with(problem, start, options, default_kkt().as_mut(), observer)
}

/// The KKT solver [`solve`] uses: the up-looking LDLᵀ, faster than faer's simplicial one on
/// every transcription and HS problem measured (README).
pub fn default_kkt() -> Box<dyn KktSolver> {
    Box::new(UpLookingLdlt::new())
}

/// Solves with a given KKT solver (a structure-exploiting one for transcribed problems).
pub fn solve_with(
    problem: &mut dyn Problem,
    start: &Start,
    options: &Options,
    kkt: &mut dyn KktSolver,
    observer: &mut dyn super::Observer,
) -> Result<Report, InvalidProblem> {
    ipm::run(problem, start, options, ipm::Kkt { solver: kkt, pattern: None }, observer, None)
}

/// Solves from a start that `projector` ([`Projector::sharing`], built for this problem)
/// made consistent: its KKT pattern and symbolic analysis serve the solve.
pub fn solve_projected(
    problem: &mut dyn Problem,
    start: &Start,
    options: &Options,
    projector: &mut Projector,
    observer: &mut dyn super::Observer,
) -> Result<Report, InvalidProblem> {
    let (pattern, solver) = projector.shared();
    ipm::run(problem, start, options, ipm::Kkt { solver, pattern: Some(pattern) }, observer, None)
}

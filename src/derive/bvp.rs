//! The two-point boundary value problem handed to the solver, with exact Jacobians.

use super::{BoundaryCondition, ControlInfo};
use crate::diagnostic::Diagnostic;
use crate::model::{FinalTime, Ocp};
use crate::symbolic::{Arena, ExprId, Sym};
use rustc_hash::FxHashMap;

/// A matrix of expressions kept by its non-zero entries, row by row: a chain of 5,000
/// states has 10⁸ Jacobian entries and 10⁴ non-zeros.
#[derive(Clone, Debug)]
pub struct SparseJacobian {
    pub cols: usize,
    /// Per row, the non-zero entries as (column, expression), ascending by column.
    pub rows: Vec<Vec<(usize, ExprId)>>,
    zero: ExprId,
}

impl SparseJacobian {
    /// `d f_i / d v_j`, differentiating each function only by the variables it contains.
    pub fn of(arena: &mut Arena, fs: &[ExprId], vars: &[Sym]) -> Self {
        let index: FxHashMap<Sym, usize> = vars.iter().enumerate().map(|(j, &v)| (v, j)).collect();
        let rows = fs.iter().map(|&f| arena.gradient(f, &index)).collect();
        SparseJacobian { cols: vars.len(), rows, zero: arena.zero() }
    }

    /// All entries, row-major, zeros included (for a dense tape).
    pub fn dense(&self) -> Vec<ExprId> {
        let mut out = vec![self.zero; self.rows.len() * self.cols];
        for (i, row) in self.rows.iter().enumerate() {
            for &(j, e) in row {
                out[i * self.cols + j] = e;
            }
        }
        out
    }

    pub fn row_is_zero(&self, i: usize) -> bool {
        self.rows[i].is_empty()
    }

    pub fn non_zeros(&self) -> usize {
        self.rows.iter().map(Vec::len).sum()
    }
}

/// Exact derivatives of the BVP functions.
#[derive(Clone, Debug)]
pub struct BvpJacobians {
    /// `d rhs_i / d z_j` (rows: differential unknowns; columns: all unknowns).
    pub rhs_z: SparseJacobian,
    /// `d rhs_i / d q_k`.
    pub rhs_q: SparseJacobian,
    /// `d g_i / d z_j` for the algebraic equations.
    pub alg_z: SparseJacobian,
    pub alg_q: SparseJacobian,
    /// `d r_i / d z_j(a)`, `d r_i / d z_j(b)`, `d r_i / d q_k` for the boundary residuals.
    pub bc_za: SparseJacobian,
    pub bc_zb: SparseJacobian,
    pub bc_q: SparseJacobian,
}

/// `z' = F(s, z, q)` for the differential unknowns and `0 = g(s, z, q)` for the algebraic
/// ones on `[a, b]`, with residuals `r(z(a), z(b), q) = 0`.
#[derive(Clone, Debug)]
pub struct Bvp {
    /// The independent variable: `tau` when the final time is free, else the time.
    pub time: Sym,
    pub rescaled: bool,
    pub interval: (ExprId, ExprId),
    pub interval_values: (f64, Option<f64>),
    pub unknowns: Vec<Sym>,
    pub n_differential: usize,
    pub params: Vec<Sym>,
    pub rhs: Vec<ExprId>,
    pub algebraic: Vec<ExprId>,
    /// Boundary-value symbols of each unknown at `a` and at `b`.
    pub left: Vec<Sym>,
    pub right: Vec<Sym>,
    pub residuals: Vec<ExprId>,
    pub constants: Vec<(Sym, f64)>,
    pub jacobians: BvpJacobians,
    /// The lecture's form of a free final time: the dummy state `r = tf`, `r' = 0`, and
    /// the right-hand sides written with `r`.
    pub dummy: Option<(Sym, Vec<ExprId>)>,
    /// Whether the right-hand side has kinks or jumps (clamped or bang-bang controls).
    pub nonsmooth: bool,
    /// H with the explicit control laws substituted, in the BVP's independent variable: it
    /// tells the minimising root of the algebraic equations from the others.
    pub hamiltonian: ExprId,
    /// A strict lower bound per parameter, if any: a free tf must stay after t0.
    pub param_lower: Vec<Option<f64>>,
}

/// The necessary conditions the BVP is built from.
pub(crate) struct Conditions<'a> {
    pub hamiltonian: ExprId,
    pub costate_equations: &'a [ExprId],
    pub controls: &'a [ControlInfo],
    pub multipliers: &'a [Sym],
    pub boundary_conditions: &'a [BoundaryCondition],
}

pub(crate) fn build(
    p: &Ocp,
    c: &Conditions<'_>,
    values: &FxHashMap<Sym, f64>,
    jacobians: bool,
    arena: &mut Arena,
) -> Result<Bvp, Vec<Diagnostic>> {
    let Conditions { hamiltonian, costate_equations, controls, multipliers: nus, boundary_conditions: bcs } =
        *c;
    let laws: FxHashMap<Sym, ExprId> = controls.iter().filter_map(|c| c.law.map(|l| (c.sym, l))).collect();
    let algebraic_controls: Vec<&ControlInfo> = controls.iter().filter(|c| c.law.is_none()).collect();
    let mut unknowns: Vec<Sym> = p.states.iter().map(|s| s.sym).collect();
    unknowns.extend(p.states.iter().map(|s| s.costate));
    let n_differential = unknowns.len();
    unknowns.extend(algebraic_controls.iter().map(|c| c.sym));

    let mut rhs: Vec<ExprId> =
        p.dynamics.iter().chain(costate_equations).map(|&f| arena.subs(f, &laws)).collect();
    // The algebraic equations, then H: both only re-expressed in the BVP's variable.
    let mut algebraic: Vec<ExprId> = algebraic_controls.iter().map(|c| arena.subs(c.dh_du, &laws)).collect();
    algebraic.push(arena.subs(hamiltonian, &laws));

    let mut params = Vec::new();
    let (time, rescaled, interval, interval_values) =
        independent_variable(p, &mut rhs, &mut algebraic, &mut params, arena);
    let hamiltonian = algebraic.pop().unwrap_or(hamiltonian);
    params.extend(nus.iter().copied());

    let (left, right) = end_values(p, &algebraic_controls, arena);
    let residuals: Vec<ExprId> = bcs.iter().map(|b| b.bvp_residual).collect();
    if residuals.len() != n_differential + params.len() {
        let d = Diagnostic::error(
            p.objective_span,
            format!(
                "the boundary value problem has {} conditions for {} differential unknowns and {} parameters",
                residuals.len(),
                n_differential,
                params.len()
            ),
        );
        return Err(vec![d]);
    }
    let jacobians = if jacobians {
        BvpJacobians::of(arena, &rhs, &algebraic, &residuals, &unknowns, &params, (&left, &right))
    } else {
        BvpJacobians::of(arena, &[], &[], &[], &[], &[], (&[], &[]))
    };
    let dummy = match &p.tf {
        FinalTime::Free { sym, .. } => {
            let r_name = arena.fresh_name("r");
            let r = arena.symbol(&r_name);
            let rv = arena.var(r);
            let with_r = rhs.iter().map(|&f| arena.subs_one(f, *sym, rv)).collect();
            Some((r, with_r))
        }
        FinalTime::Fixed { .. } => None,
    };
    let nonsmooth = arena.any_nonsmooth(&[rhs.as_slice(), algebraic.as_slice()].concat());
    let mut constants: Vec<(Sym, f64)> = values.iter().map(|(s, v)| (*s, *v)).collect();
    constants.sort_by_key(|(s, _)| *s);
    let param_lower = (0..params.len()).map(|i| (i == 0 && rescaled).then_some(p.t0_value)).collect();
    Ok(Bvp {
        time,
        rescaled,
        interval,
        interval_values,
        unknowns,
        n_differential,
        params,
        rhs,
        algebraic,
        left,
        right,
        residuals,
        constants,
        jacobians,
        dummy,
        nonsmooth,
        hamiltonian,
        param_lower,
    })
}

impl Bvp {
    /// The same BVP with kinks smoothed at scale `eps` (see [`Arena::smooth`]), for
    /// continuation on nonsmooth control laws.
    pub fn smoothed(&self, arena: &mut Arena, eps: f64) -> Bvp {
        let mut b = self.clone();
        b.rhs = self.rhs.iter().map(|&f| arena.smooth(f, eps)).collect();
        b.algebraic = self.algebraic.iter().map(|&f| arena.smooth(f, eps)).collect();
        b.residuals = self.residuals.iter().map(|&f| arena.smooth(f, eps)).collect();
        b.jacobians = BvpJacobians::of(
            arena,
            &b.rhs,
            &b.algebraic,
            &b.residuals,
            &b.unknowns,
            &b.params,
            (&b.left, &b.right),
        );
        b.hamiltonian = arena.smooth(self.hamiltonian, eps);
        b.nonsmooth = false;
        b
    }
}

/// The BVP's independent variable, its interval (as written and as numbers): the physical
/// time for a fixed tf; for a free tf, tau = (t - t0)/(tf - t0) on [0, 1], tf appended to
/// the parameters and the right-hand sides rescaled by dt/dtau = tf - t0.
#[allow(clippy::type_complexity)]
fn independent_variable(
    p: &Ocp,
    rhs: &mut [ExprId],
    algebraic: &mut [ExprId],
    params: &mut Vec<Sym>,
    arena: &mut Arena,
) -> (Sym, bool, (ExprId, ExprId), (f64, Option<f64>)) {
    match &p.tf {
        FinalTime::Free { sym, .. } => {
            params.push(*sym);
            let tau_name = arena.fresh_name("tau");
            let tau = arena.symbol(&tau_name);
            let tf = arena.var(*sym);
            let scale = arena.sub(tf, p.t0);
            // t = t0 + tau*(tf - t0), dt = (tf - t0) dtau
            let tv = arena.var(tau);
            let st = arena.mul2(tv, scale);
            let t_of_tau = arena.add2(p.t0, st);
            for f in rhs.iter_mut() {
                let g = arena.subs_one(*f, p.time, t_of_tau);
                *f = arena.mul2(scale, g);
            }
            for g in algebraic.iter_mut() {
                *g = arena.subs_one(*g, p.time, t_of_tau);
            }
            let (zero, one) = (arena.zero(), arena.one());
            (tau, true, (zero, one), (0.0, Some(1.0)))
        }
        FinalTime::Fixed { value, expr, .. } => (p.time, false, (p.t0, *expr), (p.t0_value, Some(*value))),
    }
}

/// The boundary-value symbols of the unknowns at each end: states, costates, algebraic controls.
fn end_values(p: &Ocp, algebraic_controls: &[&ControlInfo], arena: &mut Arena) -> (Vec<Sym>, Vec<Sym>) {
    let mut left: Vec<Sym> = p.states.iter().map(|s| s.at_t0).collect();
    left.extend(p.states.iter().map(|s| s.costate_at_t0));
    let mut right: Vec<Sym> = p.states.iter().map(|s| s.at_tf).collect();
    right.extend(p.states.iter().map(|s| s.costate_at_tf));
    for c in algebraic_controls {
        let name = format!("{}({})", c.name, p.t0_label);
        left.push(arena.symbol(&name));
        let at_tf = p.controls.iter().find(|k| k.sym == c.sym).map_or(c.sym, |k| k.at_tf);
        right.push(at_tf);
    }
    (left, right)
}

impl BvpJacobians {
    /// Every Jacobian the solver needs, by exact differentiation.
    pub(super) fn of(
        arena: &mut Arena,
        rhs: &[ExprId],
        algebraic: &[ExprId],
        residuals: &[ExprId],
        unknowns: &[Sym],
        params: &[Sym],
        (left, right): (&[Sym], &[Sym]),
    ) -> Self {
        BvpJacobians {
            rhs_z: SparseJacobian::of(arena, rhs, unknowns),
            rhs_q: SparseJacobian::of(arena, rhs, params),
            alg_z: SparseJacobian::of(arena, algebraic, unknowns),
            alg_q: SparseJacobian::of(arena, algebraic, params),
            bc_za: SparseJacobian::of(arena, residuals, left),
            bc_zb: SparseJacobian::of(arena, residuals, right),
            bc_q: SparseJacobian::of(arena, residuals, params),
        }
    }
}

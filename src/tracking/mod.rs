//! Tracking's derivation (lecture 3.6): the linearisation of the dynamics along a nominal,
//! `A = ∂f/∂x` and `B = ∂f/∂u`, the cost's second derivatives that give TVLQR its default
//! weights, and the tracking laws made evaluable.
//!
//! Derived on demand by the tracking driver, not by `compile`: the Jacobians have n² entries,
//! which a file with thousands of states should not pay for unless it tracks.

use crate::model::Ocp;
use crate::symbolic::{Arena, ExprId, Sym};
use rustc_hash::FxHashMap;

#[derive(Clone, Debug)]
pub struct TrackingDerivation {
    /// `∂f_i/∂x_j`, row-major n×n.
    pub a: Vec<ExprId>,
    /// `∂f_i/∂u_k`, row-major n×m.
    pub b: Vec<ExprId>,
    /// `∂²g/∂x_i∂x_j` and `∂²g/∂u_k∂u_l` of the running cost as minimised.
    pub running_xx: Vec<ExprId>,
    pub running_uu: Vec<ExprId>,
    /// `∂²h/∂x_i(tf)∂x_j(tf)` of the terminal cost as minimised, in the final-value symbols.
    pub terminal_xx: Vec<ExprId>,
    /// The file's tracking laws (`nominal(...)` as symbols), removable singularities
    /// rewritten, in control order; `None` without tracking laws.
    pub laws: Option<Vec<ExprId>>,
    /// The model's constants.
    pub constants: FxHashMap<Sym, f64>,
}

pub fn derive_tracking(p: &Ocp, arena: &mut Arena) -> TrackingDerivation {
    let xs: Vec<Sym> = p.states.iter().map(|s| s.sym).collect();
    let us: Vec<Sym> = p.controls.iter().map(|c| c.sym).collect();
    let ends: Vec<Sym> = p.states.iter().map(|s| s.at_tf).collect();
    let jacobian = |arena: &mut Arena, f: &[ExprId], by: &[Sym]| -> Vec<ExprId> {
        f.iter().flat_map(|&e| by.iter().map(|&s| arena.diff(e, s)).collect::<Vec<_>>()).collect()
    };
    let hessian = |arena: &mut Arena, e: ExprId, by: &[Sym]| -> Vec<ExprId> {
        let grad: Vec<ExprId> = by.iter().map(|&s| arena.diff(e, s)).collect();
        jacobian(arena, &grad, by)
    };
    let a = jacobian(arena, &p.dynamics, &xs);
    let b = jacobian(arena, &p.dynamics, &us);
    let running_xx = hessian(arena, p.running, &xs);
    let running_uu = hessian(arena, p.running, &us);
    let terminal_xx = hessian(arena, p.terminal, &ends);
    let laws =
        p.tracking.as_ref().map(|t| t.laws.iter().map(|l| arena.remove_singularities(l.expr).0).collect());
    TrackingDerivation {
        a,
        b,
        running_xx,
        running_uu,
        terminal_xx,
        laws,
        constants: p.constants.iter().map(|c| (c.sym, c.value)).collect(),
    }
}

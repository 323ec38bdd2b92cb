//! The necessary conditions on a known switching structure (multi-arc form).
//!
//! A nonsmooth law (bang-bang, clamped) is smooth between its switches. Given the sequence
//! of arcs, each control's law on each is a smooth expression (a bound, or the stationary
//! point); the switching times become unknowns, fixed by the switching conditions (the
//! switching function, or the stationary point's distance to the bound, zero at the
//! junction). Each arc is rescaled to τ ∈ [0, 1] with its duration `T_k` a parameter, and
//! the arcs are stacked into one BVP: `z = [x¹, p¹, …, x^K, p^K]`, continuity of `x` and
//! `p` at each junction as boundary conditions. Its solution is the exact nonsmooth
//! solution, with the switches where the conditions put them, not where a mesh does.

use super::bvp::{Bvp, BvpJacobians};
use super::{BcKind, ControlInfo, Derivation, LawKind};
use crate::model::{FinalTime, Ocp};
use crate::symbolic::{Arena, ExprId, Sym};
use rustc_hash::FxHashMap;

/// Where a control's law is on one arc.
#[derive(Copy, Clone, Debug, PartialEq, Eq, Hash)]
pub enum Mode {
    /// At its lower bound.
    Lower,
    /// At its upper bound.
    Upper,
    /// The stationary point (a clamped law between its bounds, or a smooth law).
    Free,
}

impl Mode {
    pub fn name(self) -> &'static str {
        match self {
            Mode::Lower => "lower",
            Mode::Upper => "upper",
            Mode::Free => "interior",
        }
    }
}

/// The stacked BVP of a switching structure.
#[derive(Clone, Debug)]
pub struct ArcBvp {
    pub bvp: Bvp,
    /// Per arc, each control's law, in the problem's own symbols (t, x, p, tf).
    pub laws: Vec<Vec<ExprId>>,
    /// Where the durations start among the parameters (after the manifolds' multipliers).
    pub first_duration: usize,
    /// Row of the free-time condition among the residuals.
    pub free_time_row: Option<usize>,
}

/// The law of control `c` in `mode`, or why there is none.
fn law(p: &Ocp, j: usize, c: &ControlInfo, mode: Mode) -> Result<ExprId, String> {
    let bound = |lo: bool| {
        p.controls[j]
            .bounds
            .as_ref()
            .map(|b| if lo { b.lo } else { b.hi })
            .ok_or_else(|| format!("the control `{}` has no bounds", c.name))
    };
    match (c.kind, mode) {
        (LawKind::Algebraic, _) => Err(format!("the control `{}` is an algebraic unknown", c.name)),
        (LawKind::Clamped | LawKind::BangBang, Mode::Lower) => bound(true),
        (LawKind::Clamped | LawKind::BangBang, Mode::Upper) => bound(false),
        (LawKind::Clamped, Mode::Free) => {
            c.unconstrained.ok_or_else(|| format!("`{}` has no stationary point", c.name))
        }
        (LawKind::BangBang, Mode::Free) => Err(format!(
            "the control `{}` is between its bounds on an arc: a singular arc, which this form does not treat",
            c.name
        )),
        (LawKind::Stationary, _) => c.law.ok_or_else(|| format!("`{}` has no law", c.name)),
    }
}

/// What must vanish at a junction where control `c` goes from mode `a` to mode `b`: its
/// switching function (bang-bang), or its stationary point minus the bound it meets.
fn junction(
    p: &Ocp,
    j: usize,
    c: &ControlInfo,
    a: Mode,
    b: Mode,
    arena: &mut Arena,
) -> Result<ExprId, String> {
    match (c.kind, a, b) {
        (LawKind::BangBang, Mode::Lower, Mode::Upper) | (LawKind::BangBang, Mode::Upper, Mode::Lower) => {
            Ok(c.dh_du)
        }
        (LawKind::Clamped, Mode::Free, m) | (LawKind::Clamped, m, Mode::Free) if m != Mode::Free => {
            let bound = law(p, j, c, m)?;
            let w = law(p, j, c, Mode::Free)?;
            Ok(arena.sub(w, bound))
        }
        _ => Err(format!("`{}` cannot go from {} to {} at a junction", c.name, a.name(), b.name())),
    }
}

/// The stacked BVP of the arcs `modes` (per arc, each control's mode; consecutive arcs
/// differ in exactly one control).
pub fn arc_bvp(p: &Ocp, d: &Derivation, modes: &[Vec<Mode>], arena: &mut Arena) -> Result<ArcBvp, String> {
    let k_arcs = modes.len();
    let (n, m) = (p.states.len(), p.controls.len());
    if k_arcs == 0 || modes.iter().any(|a| a.len() != m) {
        return Err("no arcs".into());
    }
    let laws: Vec<Vec<ExprId>> = modes
        .iter()
        .map(|arc| arc.iter().enumerate().map(|(j, &mode)| law(p, j, &d.controls[j], mode)).collect())
        .collect::<Result<_, _>>()?;
    let tf_sym = match &p.tf {
        FinalTime::Free { sym, .. } => Some(*sym),
        FinalTime::Fixed { .. } => None,
    };
    let tau_name = arena.fresh_name("tau");
    let tau = arena.symbol(&tau_name);
    let tau_v = arena.var(tau);
    let fresh = |arena: &mut Arena, base: &str| {
        let name = arena.fresh_name(base);
        arena.symbol(&name)
    };
    // Per arc: the unknowns (x, p), their values at τ = 0 and τ = 1, the duration.
    let mut unknowns = Vec::with_capacity(2 * n * k_arcs);
    let mut left = Vec::with_capacity(2 * n * k_arcs);
    let mut right = Vec::with_capacity(2 * n * k_arcs);
    let mut durations = Vec::with_capacity(k_arcs);
    for k in 1..=k_arcs {
        for st in &p.states {
            unknowns.push(fresh(arena, &format!("{}_{k}", st.name)));
        }
        for st in &p.states {
            let base = format!("{}_{k}", arena.sym_name(st.costate));
            unknowns.push(fresh(arena, &base));
        }
        durations.push(fresh(arena, &format!("T{k}")));
    }
    for &u in &unknowns {
        let name = arena.sym_name(u).to_string();
        left.push(fresh(arena, &format!("{name}(0)")));
        right.push(fresh(arena, &format!("{name}(1)")));
    }
    let dvars: Vec<ExprId> = durations.iter().map(|&s| arena.var(s)).collect();
    // Each arc's start time, and tf = t0 + the sum of the durations.
    let mut starts = Vec::with_capacity(k_arcs + 1);
    starts.push(p.t0);
    for k in 0..k_arcs {
        let next = arena.add2(starts[k], dvars[k]);
        starts.push(next);
    }
    let tf_expr = starts[k_arcs];
    // The problem's symbols on arc k at a point: states, costates, time, tf.
    let on_arc = |arena: &mut Arena, k: usize, vals: &[Sym], time: ExprId| {
        let mut map = FxHashMap::default();
        for (i, st) in p.states.iter().enumerate() {
            map.insert(st.sym, arena.var(vals[2 * n * k + i]));
            map.insert(st.costate, arena.var(vals[2 * n * k + n + i]));
        }
        map.insert(p.time, time);
        if let Some(s) = tf_sym {
            map.insert(s, tf_expr);
        }
        map
    };
    let mut rhs = Vec::with_capacity(2 * n * k_arcs);
    for k in 0..k_arcs {
        let law_map: FxHashMap<Sym, ExprId> =
            p.controls.iter().map(|c| c.sym).zip(laws[k].iter().copied()).collect();
        let along = arena.mul2(tau_v, dvars[k]);
        let t_k = arena.add2(starts[k], along);
        let map = on_arc(arena, k, &unknowns, t_k);
        for &f in p.dynamics.iter().chain(&d.costate_equations) {
            let with_law = arena.subs(f, &law_map);
            let g = arena.subs(with_law, &map);
            rhs.push(arena.mul2(dvars[k], g));
        }
    }

    // The problem's boundary conditions, H(tf) with the last arc's law.
    let last: Vec<ControlInfo> = d
        .controls
        .iter()
        .zip(&laws[k_arcs - 1])
        .map(|(c, &l)| ControlInfo { law: Some(l), ..c.clone() })
        .collect();
    let bcs = super::boundary_conditions(p, d.hamiltonian, &last, &d.multipliers, arena);
    let mut ends = FxHashMap::default();
    let at_b = 2 * n * (k_arcs - 1);
    for (i, st) in p.states.iter().enumerate() {
        ends.insert(st.at_t0, arena.var(left[i]));
        ends.insert(st.costate_at_t0, arena.var(left[n + i]));
        ends.insert(st.at_tf, arena.var(right[at_b + i]));
        ends.insert(st.costate_at_tf, arena.var(right[at_b + n + i]));
    }
    if let Some(s) = tf_sym {
        ends.insert(s, tf_expr);
    }
    let mut residuals: Vec<ExprId> = bcs.iter().map(|b| arena.subs(b.bvp_residual, &ends)).collect();
    let free_time_row = bcs.iter().position(|b| b.kind == BcKind::FreeTime);
    // Continuity, then the switching condition, at each junction.
    for k in 0..k_arcs - 1 {
        for i in 0..2 * n {
            let (a, b) = (arena.var(right[2 * n * k + i]), arena.var(left[2 * n * (k + 1) + i]));
            residuals.push(arena.sub(a, b));
        }
        let changed: Vec<usize> = (0..m).filter(|&j| modes[k][j] != modes[k + 1][j]).collect();
        let &[j] = changed.as_slice() else {
            return Err(format!(
                "arcs {} and {} differ in {} controls, not one",
                k + 1,
                k + 2,
                changed.len()
            ));
        };
        let cond = junction(p, j, &d.controls[j], modes[k][j], modes[k + 1][j], arena)?;
        let law_map: FxHashMap<Sym, ExprId> =
            p.controls.iter().map(|c| c.sym).zip(laws[k].iter().copied()).collect();
        let cond = arena.subs(cond, &law_map);
        let map = on_arc(arena, k, &right, starts[k + 1]);
        residuals.push(arena.subs(cond, &map));
    }
    if let FinalTime::Fixed { expr, .. } = &p.tf {
        let horizon = arena.sub(*expr, p.t0);
        let total = arena.sub(tf_expr, p.t0);
        residuals.push(arena.sub(total, horizon));
    }
    let mut params: Vec<Sym> = d.multipliers.clone();
    let first_duration = params.len();
    params.extend(&durations);
    if residuals.len() != unknowns.len() + params.len() {
        return Err(format!(
            "{} conditions for {} unknowns and {} parameters",
            residuals.len(),
            unknowns.len(),
            params.len()
        ));
    }
    let jacobians = BvpJacobians::of(arena, &rhs, &[], &residuals, &unknowns, &params, (&left, &right));
    let param_lower = (0..params.len()).map(|i| (i >= first_duration).then_some(0.0)).collect();
    let nonsmooth = arena.any_nonsmooth(&rhs);
    let (zero, one) = (arena.zero(), arena.one());
    let bvp = Bvp {
        time: tau,
        rescaled: true,
        interval: (zero, one),
        interval_values: (0.0, Some(1.0)),
        n_differential: unknowns.len(),
        unknowns,
        params,
        rhs,
        algebraic: Vec::new(),
        left,
        right,
        residuals,
        constants: d.bvp.constants.clone(),
        jacobians,
        dummy: None,
        nonsmooth,
        hamiltonian: zero,
        param_lower,
    };
    Ok(ArcBvp { bvp, laws, first_duration, free_time_row })
}

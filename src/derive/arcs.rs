//! The necessary conditions on a known switching structure (multi-arc form).
//!
//! A nonsmooth law (bang-bang, clamped) is smooth between its switches. Given the sequence
//! of arcs, each control's law on each is a smooth expression (a bound, the stationary
//! point, or on a singular arc of a bang-bang control the control that keeps its switching
//! function at zero); the switching times become unknowns, fixed by the switching
//! conditions (the switching function, or the stationary point's distance to the bound,
//! zero at the junction). Each arc is rescaled to τ ∈ [0, 1] with its duration `T_k` a parameter, and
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
    /// Between the bounds: the stationary point (a clamped law, or a smooth law), or for a
    /// bang-bang control the singular control.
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
    /// Per singular arc (arc, control): the coefficient of u in d²σ/dt², which a minimum
    /// needs ≤ 0 (the generalised Legendre–Clebsch condition), in the problem's symbols.
    pub kelley: Vec<(usize, usize, ExprId)>,
}

/// The law of control `c` in `mode`, or why there is none (`None`: a bang-bang control
/// between its bounds, whose singular law depends on the other controls' laws).
fn law(p: &Ocp, j: usize, c: &ControlInfo, mode: Mode) -> Result<Option<ExprId>, String> {
    let bound = |lo: bool| {
        p.controls[j]
            .bounds
            .as_ref()
            .map(|b| Some(if lo { b.lo } else { b.hi }))
            .ok_or_else(|| format!("the control `{}` has no bounds", c.name))
    };
    match (c.kind, mode) {
        (LawKind::Algebraic, _) => Err(format!("the control `{}` is an algebraic unknown", c.name)),
        (LawKind::Clamped | LawKind::BangBang, Mode::Lower) => bound(true),
        (LawKind::Clamped | LawKind::BangBang, Mode::Upper) => bound(false),
        (LawKind::Clamped, Mode::Free) => {
            c.unconstrained.map(Some).ok_or_else(|| format!("`{}` has no stationary point", c.name))
        }
        (LawKind::BangBang, Mode::Free) => Ok(None),
        (LawKind::Stationary, _) => c.law.map(Some).ok_or_else(|| format!("`{}` has no law", c.name)),
    }
}

/// The control on a singular arc of bang-bang control `j`: its switching function σ stays
/// 0, so dσ/dt = 0 (free of u for H linear in u) and d²σ/dt² = a·u + b = 0, u = −b/a.
/// Returns u and a: the generalised Legendre–Clebsch (Kelley) condition of a minimum is
/// a ≤ 0. `others`: the other controls' laws on the arc.
fn singular_law(
    p: &Ocp,
    d: &Derivation,
    j: usize,
    others: &FxHashMap<Sym, ExprId>,
    arena: &mut Arena,
) -> Result<(ExprId, ExprId), String> {
    let u = p.controls[j].sym;
    let f: Vec<ExprId> = p.dynamics.iter().map(|&e| arena.subs(e, others)).collect();
    let g: Vec<ExprId> = d.costate_equations.iter().map(|&e| arena.subs(e, others)).collect();
    // The derivative along the extremal flow: ∂e/∂t + Σ ∂e/∂x·f + ∂e/∂p·(−∂H/∂x).
    let along = |arena: &mut Arena, e: ExprId| {
        let mut terms = vec![arena.diff(e, p.time)];
        for (i, st) in p.states.iter().enumerate() {
            let dx = arena.diff(e, st.sym);
            terms.push(arena.mul2(dx, f[i]));
            let dp = arena.diff(e, st.costate);
            terms.push(arena.mul2(dp, g[i]));
        }
        arena.add(&terms)
    };
    let zero = arena.zero();
    let sigma = arena.subs(d.controls[j].dh_du, others);
    let first = along(arena, sigma);
    // Its u-terms cancel ({σ, σ} = 0); dropping them keeps uncancelled copies out of d²σ.
    let first = arena.subs_one(first, u, zero);
    let second = along(arena, first);
    let a = arena.diff(second, u);
    if arena.is_zero(a) || arena.depends_on(a, &[u]) {
        return Err(format!(
            "d²S/dt² of `{}` does not determine it on a singular arc (a singular arc of higher order)",
            p.controls[j].name
        ));
    }
    let b = arena.subs_one(second, u, zero);
    let nb = arena.neg(b);
    Ok((arena.div(nb, a), a))
}

/// Each control's law on an arc of `modes`, and for each singular control its Kelley
/// coefficient (`a` of [`singular_law`]).
#[allow(clippy::type_complexity)]
fn arc_laws(
    p: &Ocp,
    d: &Derivation,
    modes: &[Mode],
    arena: &mut Arena,
) -> Result<(Vec<ExprId>, Vec<(usize, ExprId)>), String> {
    let given: Vec<Option<ExprId>> = modes
        .iter()
        .enumerate()
        .map(|(j, &mode)| law(p, j, &d.controls[j], mode))
        .collect::<Result<_, _>>()?;
    let others: FxHashMap<Sym, ExprId> =
        p.controls.iter().zip(&given).filter_map(|(c, l)| l.map(|l| (c.sym, l))).collect();
    if given.iter().filter(|l| l.is_none()).count() > 1 {
        return Err("two controls on singular arcs at once".into());
    }
    let mut kelley = Vec::new();
    let laws = given
        .iter()
        .enumerate()
        .map(|(j, l)| match l {
            Some(l) => Ok(*l),
            None => {
                let (law, a) = singular_law(p, d, j, &others, arena)?;
                kelley.push((j, a));
                Ok(law)
            }
        })
        .collect::<Result<Vec<_>, String>>()?;
    Ok((laws, kelley))
}

/// What must vanish at a junction where control `c` goes from mode `a` to mode `b`: its
/// switching function (bang-bang, also at the ends of a singular arc: σ = 0 at both ends
/// with d²σ/dt² = 0 between holds σ ≡ 0), or its stationary point minus the bound it meets.
fn junction(
    p: &Ocp,
    j: usize,
    c: &ControlInfo,
    a: Mode,
    b: Mode,
    arena: &mut Arena,
) -> Result<ExprId, String> {
    match (c.kind, a, b) {
        (LawKind::BangBang, a, b) if a != b => Ok(c.dh_du),
        (LawKind::Clamped, Mode::Free, m) | (LawKind::Clamped, m, Mode::Free) if m != Mode::Free => {
            let bound = law(p, j, c, m)?.ok_or("no bound")?;
            let w = law(p, j, c, Mode::Free)?.ok_or("no stationary point")?;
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
    let mut laws = Vec::with_capacity(k_arcs);
    let mut kelley = Vec::new();
    for (k, arc) in modes.iter().enumerate() {
        let (l, a) = arc_laws(p, d, arc, arena)?;
        laws.push(l);
        kelley.extend(a.into_iter().map(|(j, a)| (k, j, a)));
    }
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
    Ok(ArcBvp { bvp, laws, first_duration, free_time_row, kelley })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::symbolic::eval;
    use crate::{Compiled, compile};

    /// Goddard's singular thrust against finite differences: along the extremal flow with
    /// T = T_sing(x, p), the switching function's second difference vanishes (to the
    /// difference's own error), where full thrust gives a clearly non-zero one.
    #[test]
    fn the_singular_control_holds_the_switching_function_still() {
        let src =
            std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/examples/goddard.ocp")).unwrap();
        let Some(Compiled::Ocp(c)) = compile(&src).0 else { panic!() };
        let (p, d) = (&c.problem, c.indirect.as_ref().unwrap());
        let mut arena = c.arena.clone();
        let (law, a) = singular_law(p, d, 0, &FxHashMap::default(), &mut arena).unwrap();
        let values: FxHashMap<Sym, f64> = d.bvp.constants.iter().copied().collect();
        let n = p.states.len();
        // z = (h, v, m, p_h, p_v, p_m): a point near Goddard's singular arc.
        let z0 = [1.002, 0.09, 0.75, -3.0, -0.12, -0.09];
        let value = |e: ExprId, z: &[f64], u: Option<f64>| {
            let env = |s: Sym| {
                if let Some(i) = p.states.iter().position(|st| st.sym == s) {
                    return Some(z[i]);
                }
                if let Some(i) = p.states.iter().position(|st| st.costate == s) {
                    return Some(z[n + i]);
                }
                if s == p.controls[0].sym {
                    return u;
                }
                if s == p.time {
                    return Some(0.0);
                }
                values.get(&s).copied()
            };
            eval(&arena, e, &env).unwrap()
        };
        let field = |z: &[f64], control: &dyn Fn(&[f64]) -> f64| -> Vec<f64> {
            let u = control(z);
            p.dynamics.iter().chain(&d.costate_equations).map(|&e| value(e, z, Some(u))).collect()
        };
        // σ after a classical RK4 step of ±h from z0 under `control`.
        let sigma_after = |h: f64, control: &dyn Fn(&[f64]) -> f64| {
            let add = |z: &[f64], k: &[f64], s: f64| -> Vec<f64> {
                z.iter().zip(k).map(|(a, b)| a + s * b).collect()
            };
            let k1 = field(&z0, control);
            let k2 = field(&add(&z0, &k1, h / 2.0), control);
            let k3 = field(&add(&z0, &k2, h / 2.0), control);
            let k4 = field(&add(&z0, &k3, h), control);
            let z: Vec<f64> =
                (0..2 * n).map(|i| z0[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])).collect();
            value(d.controls[0].dh_du, &z, None)
        };
        let second = |control: &dyn Fn(&[f64]) -> f64| {
            let h = 1e-4;
            (sigma_after(h, control) - 2.0 * value(d.controls[0].dh_du, &z0, None) + sigma_after(-h, control))
                / (h * h)
        };
        let singular = |z: &[f64]| value(law, z, None);
        let full = |_: &[f64]| 3.5;
        let (at_singular, at_full) = (second(&singular), second(&full));
        assert!(at_full.abs() > 1e-2, "full thrust: {at_full}");
        assert!(at_singular.abs() < 1e-5 * at_full.abs(), "singular: {at_singular} (full thrust {at_full})");
        // And a, the coefficient of T in d²S/dt², is the slope between the two.
        let t_sing = singular(&z0);
        let slope = (at_full - at_singular) / (3.5 - t_sing);
        let a_value = value(a, &z0, None);
        assert!((slope - a_value).abs() < 1e-4 * a_value.abs(), "{slope} vs {a_value}");
    }
}

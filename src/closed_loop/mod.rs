//! The closed loop's derivation (lecture 3.5): the dynamics with every control replaced by
//! its `feedback` law, removable singularities made evaluable, and the Lyapunov
//! candidate's derivative along the closed loop, `V' = ∇V · f(x, π(x)) + ∂V/∂t`, simplified
//! and, where it can be, proved non-positive term by term.
//!
//! Architecture invariant: like the other derivations this sees only the checked model and
//! the arena; it evaluates nothing but the constants.

use crate::model::ClosedLoop;
use crate::symbolic::{Arena, ExprId, Func, Node, Sym, eval};
use rustc_hash::FxHashMap;

/// What `V'` is known to be.
#[derive(Clone, Debug, PartialEq)]
pub enum Proof {
    /// Every term of the expanded `V'` is ≤ 0 for all states under the constants' values
    /// (a non-positive coefficient times even powers, and positive constants).
    Proved { terms: Vec<ExprId> },
    /// These terms of the expanded `V'` could not be shown ≤ 0 (the others could).
    NotProved { open: Vec<ExprId> },
}

#[derive(Clone, Debug)]
pub struct LyapunovDerivation {
    pub candidate: ExprId,
    /// `V'` along the closed loop, expanded (as the proof reads it).
    pub derivative: ExprId,
    /// The same, with removable singularities rewritten, for evaluation.
    pub derivative_evaluable: ExprId,
    pub proof: Proof,
}

#[derive(Clone, Debug)]
pub struct ClosedLoopDerivation {
    /// `f_i(x, π(x), t)` per state, as derived.
    pub dynamics: Vec<ExprId>,
    /// The same with `sin(e)/e` → `sinc(e)`: what the simulator evaluates.
    pub dynamics_evaluable: Vec<ExprId>,
    /// The laws with the same rewrite, in control order.
    pub laws_evaluable: Vec<ExprId>,
    /// Each `e` of a rewritten `sin(e)/e`.
    pub removable: Vec<ExprId>,
    /// The bases of negative powers in the evaluable dynamics: where one vanishes the closed
    /// loop is singular (the simulator names it).
    pub denominators: Vec<ExprId>,
    pub lyapunov: Option<LyapunovDerivation>,
    /// The constants' values.
    pub constants: FxHashMap<Sym, f64>,
}

pub fn derive_closed_loop(p: &ClosedLoop, arena: &mut Arena) -> ClosedLoopDerivation {
    let constants: FxHashMap<Sym, f64> = p.constants.iter().map(|c| (c.sym, c.value)).collect();
    let laws: FxHashMap<Sym, ExprId> = p.laws.iter().map(|l| (p.controls[l.control].sym, l.expr)).collect();
    let dynamics: Vec<ExprId> = p.dynamics.iter().map(|&f| arena.subs(f, &laws)).collect();
    let mut removable = Vec::new();
    let mut evaluable = |arena: &mut Arena, e: ExprId| {
        let (r, found) = arena.remove_singularities(e);
        for f in found {
            if !removable.contains(&f) {
                removable.push(f);
            }
        }
        r
    };
    let dynamics_evaluable: Vec<ExprId> = dynamics.iter().map(|&f| evaluable(arena, f)).collect();
    let laws_evaluable: Vec<ExprId> = p.laws.iter().map(|l| evaluable(arena, l.expr)).collect();
    let denominators = denominators(arena, &dynamics_evaluable);
    let lyapunov = p.lyapunov.as_ref().map(|l| {
        let v = l.expr;
        let mut terms = vec![arena.diff(v, p.time)];
        for (s, &f) in p.states.iter().zip(&dynamics) {
            let g = arena.diff(v, s.sym);
            terms.push(arena.mul(&[g, f]));
        }
        let sum = arena.add(&terms);
        let derivative = arena.expand(sum);
        // A state declared `in [lo, hi]` with lo ≥ 0 (a polar radius) is never negative.
        let nonneg: Vec<Sym> = p
            .states
            .iter()
            .filter(|s| s.bounds.as_ref().is_some_and(|b| b.lo_value >= 0.0))
            .map(|s| s.sym)
            .collect();
        let proof = prove_non_positive(arena, derivative, &constants, &nonneg);
        let derivative_evaluable = evaluable(arena, derivative);
        LyapunovDerivation { candidate: v, derivative, derivative_evaluable, proof }
    });
    ClosedLoopDerivation {
        dynamics,
        dynamics_evaluable,
        laws_evaluable,
        removable,
        denominators,
        lyapunov,
        constants,
    }
}

/// Every base `b` of a power `b^k` with k < 0 in `roots`, each once (a DAG walk).
fn denominators(arena: &Arena, roots: &[ExprId]) -> Vec<ExprId> {
    let mut seen = rustc_hash::FxHashSet::default();
    let mut stack: Vec<ExprId> = roots.to_vec();
    let mut out = Vec::new();
    while let Some(e) = stack.pop() {
        if !seen.insert(e) {
            continue;
        }
        match arena.node(e) {
            Node::Pow(b, x) => {
                if arena.as_num(*x).is_some_and(|k| k < 0.0) && !out.contains(b) {
                    out.push(*b);
                }
                stack.extend([*b, *x]);
            }
            Node::Add(ts) | Node::Mul(ts) | Node::Call(_, ts) => stack.extend(ts.iter().copied()),
            Node::Num(_) | Node::Sym(_) => {}
        }
    }
    out
}

/// Each term of the sum `e` is ≤ 0 everywhere when it is a number times factors that are
/// never negative (even integer powers, `exp`, `cosh`, positive constants, `abs`, states
/// bounded below by 0 and their powers) and the number times the constants' signs is ≤ 0.
fn prove_non_positive(arena: &Arena, e: ExprId, constants: &FxHashMap<Sym, f64>, nonneg: &[Sym]) -> Proof {
    let terms: Vec<ExprId> = match arena.node(e) {
        Node::Add(ts) => ts.to_vec(),
        _ if arena.is_zero(e) => Vec::new(),
        _ => vec![e],
    };
    let open: Vec<ExprId> =
        terms.iter().copied().filter(|&t| sign_of(arena, t, constants, nonneg) != Some(-1)).collect();
    if open.is_empty() { Proof::Proved { terms } } else { Proof::NotProved { open } }
}

/// −1 when the term is ≤ 0 for all states, +1 when ≥ 0, None when unknown.
fn sign_of(arena: &Arena, t: ExprId, constants: &FxHashMap<Sym, f64>, nonneg: &[Sym]) -> Option<i32> {
    let factors: Vec<ExprId> = match arena.node(t) {
        Node::Mul(fs) => fs.to_vec(),
        _ => vec![t],
    };
    let mut sign = 1;
    for f in factors {
        sign *= factor_sign(arena, f, constants, nonneg)?;
    }
    Some(sign)
}

fn factor_sign(arena: &Arena, f: ExprId, constants: &FxHashMap<Sym, f64>, nonneg: &[Sym]) -> Option<i32> {
    // A constant expression: its value's sign.
    if arena.free_syms(f).iter().all(|s| constants.contains_key(s)) {
        let v = eval(arena, f, &|s| constants.get(&s).copied())?;
        return if v > 0.0 {
            Some(1)
        } else if v < 0.0 {
            Some(-1)
        } else {
            None
        };
    }
    match arena.node(f) {
        Node::Sym(s) if nonneg.contains(s) => Some(1),
        Node::Pow(b, _) if arena.as_sym(*b).is_some_and(|s| nonneg.contains(&s)) => Some(1),
        Node::Pow(_, x) => {
            let k = arena.as_num(*x)?;
            (k == k.round() && (k as i64) % 2 == 0).then_some(1)
        }
        Node::Call(Func::Exp | Func::Cosh | Func::Abs, _) => Some(1),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::Problem;

    fn derived(src: &str) -> (Arena, ClosedLoop, ClosedLoopDerivation) {
        let (checked, diags) = crate::pipeline::check(src);
        let Some((mut arena, Problem::ClosedLoop(p))) = checked else { panic!("{diags:?}") };
        let d = derive_closed_loop(&p, &mut arena);
        (arena, p, d)
    }

    /// Aicardi et al.'s parking law in polar coordinates: V' = −k1 ρ² cos²α − k2 α², proved.
    #[test]
    fn polar_unicycle_derivative_is_proved() {
        let (arena, _, d) = derived(
            "constant k1 = 1, k2 = 3, k3 = 2\ntime t in [0, 20]\nstate rho, alpha, delta\ncontrol V, om\n\
             rho' = -V*cos(alpha)\nalpha' = V*sin(alpha)/rho - om\ndelta' = V*sin(alpha)/rho\n\
             feedback V = k1*rho*cos(alpha)\nfeedback om = k2*alpha + k1*sin(alpha)*cos(alpha)/alpha*(alpha + k3*delta)\n\
             lyapunov (rho^2 + alpha^2 + k3*delta^2)/2\nrho(0) = 1, alpha(0) = 0.5, delta(0) = 0.2\n",
        );
        let l = d.lyapunov.unwrap();
        assert_eq!(arena.text(l.derivative), "-k1*rho^2*cos(alpha)^2 - k2*alpha^2");
        assert!(matches!(l.proof, Proof::Proved { .. }));
        assert_eq!(d.removable.len(), 1);
        assert_eq!(arena.text(d.removable[0]), "alpha");
    }

    /// At α = 0 exactly the rewritten closed loop takes the limit: α' = −k1·k3·δ, and its
    /// derivative in α keeps its digits near 0 (d sinc/dα by its series).
    #[test]
    fn removable_singularity_is_evaluated_at_the_point() {
        let (mut arena, p, d) = derived(
            "constant k1 = 1, k2 = 3, k3 = 2\ntime t in [0, 20]\nstate rho, alpha, delta\ncontrol V, om\n\
             rho' = -V*cos(alpha)\nalpha' = V*sin(alpha)/rho - om\ndelta' = V*sin(alpha)/rho\n\
             feedback V = k1*rho*cos(alpha)\nfeedback om = k2*alpha + k1*sin(alpha)*cos(alpha)/alpha*(alpha + k3*delta)\n\
             rho(0) = 1, alpha(0) = 0.5, delta(0) = 0.2\n",
        );
        let at = |alpha: f64| {
            let mut env = d.constants.clone();
            env.insert(p.states[0].sym, 1.0);
            env.insert(p.states[1].sym, alpha);
            env.insert(p.states[2].sym, 0.3);
            env
        };
        let f = d.dynamics_evaluable[1];
        let env = at(0.0);
        let v = eval(&arena, f, &|s| env.get(&s).copied()).unwrap();
        assert_eq!(v, -2.0 * 0.3);
        // ∂α'/∂α at α = 1e-6: −k2 − k1·k3·δ·(d/dα)(cos α sinc α) + … → −3 + O(α).
        let df = arena.diff(f, p.states[1].sym);
        let env = at(1e-6);
        let dv = eval(&arena, df, &|s| env.get(&s).copied()).unwrap();
        assert!((dv - -3.0).abs() < 1e-5, "{dv}");
    }

    /// The lecture's printed law V = k1 cos α leaves a term that is not ≤ 0.
    #[test]
    fn lecture_law_is_not_proved() {
        let (_, _, d) = derived(
            "constant k1 = 1, k2 = 3, k3 = 2\ntime t in [0, 20]\nstate rho, alpha, delta\ncontrol V, om\n\
             rho' = -V*cos(alpha)\nalpha' = V*sin(alpha)/rho - om\ndelta' = V*sin(alpha)/rho\n\
             feedback V = k1*cos(alpha)\nfeedback om = k2*alpha + k1*sin(alpha)*cos(alpha)/alpha*(alpha + k3*delta)\n\
             lyapunov (rho^2 + alpha^2 + k3*delta^2)/2\nrho(0) = 1, alpha(0) = 0.5, delta(0) = 0.2\n",
        );
        assert!(matches!(d.lyapunov.unwrap().proof, Proof::NotProved { .. }));
    }
}

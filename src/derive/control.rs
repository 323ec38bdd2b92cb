//! The optimality condition `dH/du = 0` and the control law `u* = argmin_u H`.

use super::linear;
use crate::diagnostic::Diagnostic;
use crate::model::Ocp;
use crate::symbolic::{Arena, ExprId, Func, Sym, eval};
use rustc_hash::FxHashMap;
use serde::Serialize;

#[derive(Copy, Clone, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum LawKind {
    /// `u*` solves `dH/du = 0` (H strictly convex in u, no bounds).
    Stationary,
    /// `u* = clamp(stationary point, lo, hi)`.
    Clamped,
    /// H linear in u with bounds: `u*` at a vertex, chosen by the sign of the switching function.
    BangBang,
    /// `dH/du = 0` is not linear in u: u stays an algebraic unknown of the BVP.
    Algebraic,
}

#[derive(Clone, Debug)]
pub struct ControlInfo {
    pub sym: Sym,
    pub name: String,
    /// `dH/du`.
    pub dh_du: ExprId,
    pub kind: LawKind,
    /// The stationary point before clamping.
    pub unconstrained: Option<ExprId>,
    /// `u*`; `None` when algebraic.
    pub law: Option<ExprId>,
    /// `d2H/du2` (the diagonal entry), when it does not depend on the controls.
    pub second_derivative: Option<ExprId>,
    /// Why this law: convexity, bang-bang, … in words.
    pub note: String,
}

impl ControlInfo {
    pub fn is_nonsmooth(&self) -> bool {
        matches!(self.kind, LawKind::Clamped | LawKind::BangBang)
    }
}

pub fn control_laws(
    p: &Ocp,
    h: ExprId,
    values: &FxHashMap<Sym, f64>,
    arena: &mut Arena,
) -> Result<Vec<ControlInfo>, Vec<Diagnostic>> {
    let usyms: Vec<Sym> = p.controls.iter().map(|c| c.sym).collect();
    if let Some(kink) = arena.nonsmooth_in(h, &usyms) {
        return Err(vec![nonsmooth_in_controls(p, arena, kink, &usyms)]);
    }
    let m = usyms.len();
    let grads: Vec<ExprId> = usyms.iter().map(|&u| arena.diff(h, u)).collect();
    let hess: Vec<Vec<ExprId>> =
        grads.iter().map(|&g| usyms.iter().map(|&u| arena.diff(g, u)).collect()).collect();
    let affine = hess.iter().flatten().all(|&e| !arena.depends_on(e, &usyms));
    let mut infos: Vec<ControlInfo> = p
        .controls
        .iter()
        .enumerate()
        .map(|(j, c)| ControlInfo {
            sym: c.sym,
            name: c.name.clone(),
            dh_du: grads[j],
            kind: LawKind::Algebraic,
            unconstrained: None,
            law: None,
            second_derivative: (!arena.depends_on(hess[j][j], &usyms)).then_some(hess[j][j]),
            note: String::new(),
        })
        .collect();
    if !affine {
        let errors = non_affine(p, &mut infos);
        return if errors.is_empty() { Ok(infos) } else { Err(errors) };
    }
    let zero_row = |j: usize, arena: &Arena| hess[j].iter().all(|&e| arena.is_zero(e));
    let linear_set: Vec<usize> = (0..m).filter(|&j| zero_row(j, arena)).collect();
    let quad_set: Vec<usize> = (0..m).filter(|&j| !zero_row(j, arena)).collect();
    let mut errors = linear_laws(p, &linear_set, &grads, &mut infos, arena);
    if !quad_set.is_empty() {
        let q = Quadratic { set: &quad_set, grads: &grads, hess: &hess, usyms: &usyms };
        errors.extend(quadratic_laws(p, &q, values, &mut infos, arena));
    }
    if errors.is_empty() { Ok(infos) } else { Err(errors) }
}

/// H has a kink in a control (`abs(u)`, `max(u, 0)`, …): `dH/du` treats it as smooth and
/// would give a wrong law, so the indirect method refuses the problem.
fn nonsmooth_in_controls(p: &Ocp, arena: &Arena, kink: ExprId, usyms: &[Sym]) -> Diagnostic {
    let control = p.controls.iter().find(|c| arena.depends_on(kink, &[c.sym])).unwrap_or(&p.controls[0]);
    let in_cost = arena.depends_on(p.running, usyms) && arena.nonsmooth_in(p.running, usyms).is_some();
    let span = if in_cost { p.objective_span } else { control.span };
    Diagnostic::error(
        span,
        format!(
            "H has a kink in the control `{}`: `{}` is not differentiable, so dH/d{} = 0 does not give its minimum",
            control.name,
            arena.text(kink),
            control.name
        ),
    )
    .with_label(if in_cost { "nonsmooth in a control" } else { "this control enters a nonsmooth function" })
    .with_hint("the indirect method cannot treat this problem; write the kink as a bound (`control u in [lo, hi]`) or a smooth term, or use the direct method (--method direct) once it is available")
}

/// `dH/du = 0` not linear in the controls: they stay algebraic unknowns of the BVP (and
/// bounds cannot be honoured).
fn non_affine(p: &Ocp, infos: &mut [ControlInfo]) -> Vec<Diagnostic> {
    let mut errors = Vec::new();
    for (j, c) in p.controls.iter().enumerate() {
        if c.bounds.is_some() {
            errors.push(
                Diagnostic::error(c.span, format!("H is neither linear nor quadratic in the bounded control `{}`", c.name))
                    .with_label("bounded control")
                    .with_hint("bounds are supported when H is quadratic (clamped law) or linear (bang-bang) in the controls"),
            );
        }
        infos[j].note = format!(
            "dH/d{} = 0 is not linear in the controls: {} stays an algebraic unknown of the BVP",
            c.name, c.name
        );
    }
    errors
}

/// Controls that H is linear in: bang-bang between their bounds.
fn linear_laws(
    p: &Ocp,
    linear_set: &[usize],
    grads: &[ExprId],
    infos: &mut [ControlInfo],
    arena: &mut Arena,
) -> Vec<Diagnostic> {
    let mut errors = Vec::new();
    for &j in linear_set {
        let c = &p.controls[j];
        let s = grads[j];
        let info = &mut infos[j];
        if arena.is_zero(s) {
            // H does not depend on u (already warned as unused): any value minimises it.
            let law = match &c.bounds {
                Some(b) => {
                    let sum = arena.add2(b.lo, b.hi);
                    let half = arena.num(0.5);
                    arena.mul2(half, sum)
                }
                None => arena.zero(),
            };
            info.kind = LawKind::Stationary;
            info.law = Some(law);
            info.unconstrained = Some(law);
            info.note = format!("H does not depend on {}", c.name);
            continue;
        }
        match &c.bounds {
            Some(b) => {
                // u* = (lo + hi)/2 - (hi - lo)/2 * sign(dH/du)
                let half = arena.num(0.5);
                let sum = arena.add2(b.lo, b.hi);
                let mid = arena.mul2(half, sum);
                let width = arena.sub(b.hi, b.lo);
                let sg = arena.call1(Func::Sign, s);
                let mh = arena.num(-0.5);
                let jump = arena.mul(&[mh, width, sg]);
                info.law = Some(arena.add2(mid, jump));
                info.kind = LawKind::BangBang;
                info.note = format!(
                    "H is linear in {u}: bang-bang law with switching function S = dH/d{u} ({u} = {hi} where S < 0, {lo} where S > 0); nonsmooth",
                    u = c.name,
                    lo = arena.text(b.lo),
                    hi = arena.text(b.hi)
                );
            }
            None => errors.push(
                Diagnostic::error(c.span, format!("H is linear in the unbounded control `{}`, so it has no minimum in `{}`", c.name, c.name))
                    .with_label("unbounded control")
                    .with_hint(format!(
                        "give it bounds, e.g. `control {} in [-1, 1]` (bang-bang), or add a quadratic cost such as `integral({}^2)`",
                        c.name, c.name
                    )),
            ),
        }
    }
    errors
}

/// The controls H is quadratic in, with H's gradient and Hessian in all controls.
struct Quadratic<'a> {
    set: &'a [usize],
    grads: &'a [ExprId],
    hess: &'a [Vec<ExprId>],
    usyms: &'a [Sym],
}

/// Controls that H is quadratic in: the stationary point, exact by Gaussian elimination,
/// clamped to the bounds; H must be convex in them.
fn quadratic_laws(
    p: &Ocp,
    q: &Quadratic<'_>,
    values: &FxHashMap<Sym, f64>,
    infos: &mut [ControlInfo],
    arena: &mut Arena,
) -> Vec<Diagnostic> {
    let Quadratic { set: quad_set, grads, hess, usyms } = *q;
    let mut errors = Vec::new();
    let aqq: Vec<Vec<ExprId>> =
        quad_set.iter().map(|&i| quad_set.iter().map(|&k| hess[i][k]).collect()).collect();
    let zero_u: FxHashMap<Sym, ExprId> = usyms.iter().map(|&u| (u, arena.zero())).collect();
    let rhs: Vec<ExprId> = quad_set
        .iter()
        .map(|&i| {
            let c0 = arena.subs(grads[i], &zero_u);
            arena.neg(c0)
        })
        .collect();
    let numeric: Option<Vec<Vec<f64>>> = aqq
        .iter()
        .map(|row| row.iter().map(|&e| eval(arena, e, &|s| values.get(&s).copied())).collect())
        .collect();
    let first = &p.controls[quad_set[0]];
    let convexity = match &numeric {
        Some(a) if linear::positive_definite(a) => Some(true),
        Some(_) => {
            let msg = if quad_set.len() == 1 {
                format!(
                    "H has no minimum in `{}`: d2H/d{}2 = {} is not positive, so dH/d{} = 0 gives a maximum",
                    first.name,
                    first.name,
                    arena.text(aqq[0][0]),
                    first.name
                )
            } else {
                "H has no minimum in the controls: its Hessian d2H/du2 is not positive definite".to_string()
            };
            errors.push(
                Diagnostic::error(first.span, msg)
                    .with_label("no minimiser")
                    .with_hint("the running cost must be strictly convex in the controls, e.g. `integral(u^2)` rather than `integral(-u^2)`"),
            );
            None
        }
        None => Some(false),
    };
    let any_bounded = quad_set.iter().any(|&j| p.controls[j].bounds.is_some());
    let diagonal =
        (0..quad_set.len()).all(|i| (0..quad_set.len()).all(|k| i == k || arena.is_zero(aqq[i][k])));
    if any_bounded && !diagonal {
        errors.push(
            Diagnostic::error(first.span, "bounded controls that are coupled in H are not supported")
                .with_label("coupled with another control")
                .with_hint("the clamped law is exact only when d2H/du2 is diagonal; remove the bounds or the coupling"),
        );
    }
    if let Some(convex) = convexity {
        match linear::solve(arena, aqq, rhs) {
            None => errors.push(
                Diagnostic::error(
                    first.span,
                    "dH/du = 0 cannot be solved for the controls (singular system)",
                )
                .with_label("singular")
                .with_hint("make the cost strictly convex in every control"),
            ),
            Some(sol) => assign_stationary(p, quad_set, &sol, convex, infos, arena),
        }
    }
    errors
}

/// The law of each quadratic control from the stationary point `sol` (clamped when bounded).
fn assign_stationary(
    p: &Ocp,
    quad_set: &[usize],
    sol: &[ExprId],
    convex: bool,
    infos: &mut [ControlInfo],
    arena: &mut Arena,
) {
    for (i, &j) in quad_set.iter().enumerate() {
        let c = &p.controls[j];
        let info = &mut infos[j];
        info.unconstrained = Some(sol[i]);
        let why = if convex {
            format!(
                "H is strictly convex in {}",
                if quad_set.len() == 1 { c.name.clone() } else { "the controls".into() }
            )
        } else {
            "H is quadratic in the controls (convexity depends on the state and is not verified)".to_string()
        };
        match &c.bounds {
            Some(b) => {
                let lo = arena.call(Func::Max, &[sol[i], b.lo]);
                info.law = Some(arena.call(Func::Min, &[lo, b.hi]));
                info.kind = LawKind::Clamped;
                info.note = format!(
                    "{why}: the stationary point clamped to [{}, {}] (nonsmooth)",
                    arena.text(b.lo),
                    arena.text(b.hi)
                );
            }
            None => {
                info.law = Some(sol[i]);
                info.kind = LawKind::Stationary;
                info.note = format!("{why}: the stationary point is the minimum");
            }
        }
    }
}

//! Differential flatness (lecture 3.4): the flat outputs' derivatives along the dynamics,
//! the maps x = β(z, z', …), u = γ(z, z', …) (given by `flatmap` lines or derived), the
//! identities that make them right, and the points where they are singular.
//!
//! Derivation of missing maps. The equations `z_i^(k) = D^k α_i(x, u, u', …)` (D the total
//! derivative along the dynamics, control derivatives as unknowns of their own) are
//! generated order by order and solved by three rules, as far as they go:
//! 1. an equation in one unknown, linear in it: `v = −r/a`;
//! 2. a pair `r₁ + k·a(w)·cos θ = 0`, `r₂ + a(w)·sin θ = 0` with `a = c·w` and `k` a number:
//!    `θ = atan2(…)`, `w = √(…)` on the branch where `w ≥ 0` (forward speed, positive
//!    thrust);
//! 3. equations jointly linear in their unknowns, as many as unknowns: exact elimination.
//!
//! Checking is the caller's numeric part (`numeric::flat`); here the identities
//! `D̂β − f(β, γ) = 0` and `α(β, γ) − z = 0` are formed and proved where simplification
//! reaches zero.

use crate::derive::linear;
use crate::diagnostic::{Diagnostic, Span};
use crate::model::{MapTarget, Ocp, derivative_name};
use crate::symbolic::{Arena, ExprId, Func, Node, Sym, eval};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rustc_hash::{FxHashMap, FxHashSet};

/// A flat output with its derivatives along the dynamics.
#[derive(Clone, Debug)]
pub struct FlatOutputInfo {
    pub name: String,
    /// q: the highest derivative of this output the maps use.
    pub order: usize,
    /// The symbols of `z`, `z'`, …, `z^(q+1)` (one beyond q for the identities).
    pub jet: Vec<Sym>,
    /// `D^k α` for k = 0..=q, in the states, controls, control derivatives and time.
    pub lie: Vec<ExprId>,
}

/// A state's or control's map in the flat outputs' jet.
#[derive(Clone, Debug)]
pub struct FlatMapInfo {
    pub target: MapTarget,
    pub name: String,
    pub expr: ExprId,
    /// From a `flatmap` line (with its span), or derived.
    pub given: Option<Span>,
}

/// What an identity checks.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub enum Identity {
    /// `d/dt β_j − f_j(β, γ) = 0` for state j.
    Dynamics(usize),
    /// `α_i(β, γ) − z_i = 0` for output i.
    Output(usize),
}

/// One identity `lhs = rhs` in the jet.
#[derive(Clone, Debug)]
pub struct Residual {
    pub of: Identity,
    pub lhs: ExprId,
    pub rhs: ExprId,
    /// `lhs − rhs` simplified to 0.
    pub proved: bool,
}

/// Where a map fails.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub enum SingularKind {
    /// A denominator vanishes.
    Denominator,
    /// `atan2(a, b)` with `a = b = 0` (the expression is `a² + b²`).
    Angle,
    /// A square root of 0 (not differentiable).
    Root,
    /// A logarithm of a value ≤ 0.
    Log,
}

/// A condition `expr ≠ 0` (`> 0` for roots and logs) under which a map is defined.
#[derive(Clone, Debug)]
pub struct Singularity {
    pub target: MapTarget,
    pub kind: SingularKind,
    pub expr: ExprId,
}

#[derive(Clone, Debug)]
pub struct FlatDerivation {
    pub outputs: Vec<FlatOutputInfo>,
    /// States first, then controls, each once.
    pub maps: Vec<FlatMapInfo>,
    pub residuals: Vec<Residual>,
    pub singular: Vec<Singularity>,
    pub constants: FxHashMap<Sym, f64>,
}

impl FlatDerivation {
    /// Every jet symbol, output by output, lowest order first.
    pub fn jet_syms(&self) -> Vec<Sym> {
        self.outputs.iter().flat_map(|o| o.jet.iter().copied()).collect()
    }

    pub fn map_of(&self, t: MapTarget) -> Option<&FlatMapInfo> {
        self.maps.iter().find(|m| m.target == t)
    }

    /// The jet entries the maps use, (output, order) with their symbols: z_i^(k), k ≤ q_i.
    pub fn used_jet(&self) -> (Vec<(usize, usize)>, Vec<Sym>) {
        self.outputs
            .iter()
            .enumerate()
            .flat_map(|(i, o)| (0..=o.order).map(move |k| ((i, k), o.jet[k])))
            .unzip()
    }
}

/// The highest order of output derivatives generated while deriving maps, beyond the
/// number of states.
const EXTRA_ORDERS: usize = 1;

struct Ctx<'a> {
    p: &'a Ocp,
    arena: &'a mut Arena,
    /// Per control: `u`, `u'`, `u''`, … as far as they were needed.
    inputs: Vec<Vec<Sym>>,
}

impl Ctx<'_> {
    fn input(&mut self, l: usize, k: usize) -> Sym {
        while self.inputs[l].len() <= k {
            let j = self.inputs[l].len();
            let s = self.arena.symbol(&derivative_name(&self.p.controls[l].name, j));
            self.inputs[l].push(s);
        }
        self.inputs[l][k]
    }

    /// The total derivative along the dynamics: Σ ∂e/∂x f + Σ ∂e/∂u^(k) u^(k+1) + ∂e/∂t.
    fn total(&mut self, e: ExprId) -> ExprId {
        let mut terms = Vec::new();
        for (j, st) in self.p.states.iter().enumerate() {
            let d = self.arena.diff(e, st.sym);
            if !self.arena.is_zero(d) {
                terms.push(self.arena.mul2(d, self.p.dynamics[j]));
            }
        }
        for l in 0..self.p.controls.len() {
            let mut k = 0;
            while k < self.inputs[l].len() {
                let s = self.inputs[l][k];
                let d = self.arena.diff(e, s);
                if !self.arena.is_zero(d) {
                    let next = self.input(l, k + 1);
                    let v = self.arena.var(next);
                    terms.push(self.arena.mul2(d, v));
                }
                k += 1;
            }
        }
        let dt = self.arena.diff(e, self.p.time);
        terms.push(dt);
        self.arena.add(&terms)
    }
}

/// The flat outputs' derivatives, the maps, their identities and singular sets; a
/// diagnostic at the `flat` line for states or controls the outputs do not determine or
/// whose maps could not be derived.
pub fn derive_flatness(p: &Ocp, arena: &mut Arena) -> Result<FlatDerivation, Vec<Diagnostic>> {
    let Some(flat) = p.flat.as_ref() else {
        return Err(vec![Diagnostic::error(Span::default(), "no flat outputs declared")]);
    };
    let mut constants: FxHashMap<Sym, f64> = p.constants.iter().map(|c| (c.sym, c.value)).collect();
    constants.insert(arena.symbol("pi"), std::f64::consts::PI);
    let mut cx = Ctx { p, arena, inputs: p.controls.iter().map(|c| vec![c.sym]).collect() };
    let targets: Vec<(MapTarget, Sym, String)> = p
        .states
        .iter()
        .enumerate()
        .map(|(j, s)| (MapTarget::State(j), s.sym, s.name.clone()))
        .chain(p.controls.iter().enumerate().map(|(l, c)| (MapTarget::Control(l), c.sym, c.name.clone())))
        .collect();
    let mut resolved: FxHashMap<Sym, ExprId> = FxHashMap::default();
    for fm in &flat.maps {
        resolved.insert(p.target_sym(fm.target), fm.expr);
    }
    // The derivatives of every output, as far as the derivation needed them.
    let mut lie: Vec<Vec<ExprId>> = flat.outputs.iter().map(|o| vec![o.expr]).collect();
    let all_given = targets.iter().all(|t| resolved.contains_key(&t.1));
    if !all_given {
        derive_maps(&mut cx, flat, &targets, &mut lie, &mut resolved, &constants)?;
    }
    let mut maps = Vec::new();
    for (target, sym, name) in &targets {
        let given = flat.maps.iter().find(|f| f.target == *target).map(|f| f.span);
        let expr = resolved[sym];
        maps.push(FlatMapInfo { target: *target, name: name.clone(), expr, given });
    }
    // Orders: the highest derivative of each output that a map uses.
    let mut outputs = Vec::new();
    let all_syms: FxHashSet<Sym> = maps.iter().flat_map(|mp| cx.arena.free_syms(mp.expr)).collect();
    for o in &flat.outputs {
        let mut order = 0;
        for k in 1..=64 {
            let Some(s) = cx.arena.lookup_symbol(&derivative_name(&o.name, k)) else { break };
            if all_syms.contains(&s) {
                order = k;
            }
        }
        let jet: Vec<Sym> = (0..=order + 1).map(|k| cx.arena.symbol(&derivative_name(&o.name, k))).collect();
        outputs.push(FlatOutputInfo { name: o.name.clone(), order, jet, lie: Vec::new() });
    }
    // The outputs' derivatives up to their orders, for display and for boundary values.
    for (i, o) in outputs.iter_mut().enumerate() {
        while lie[i].len() <= o.order {
            let last = *lie[i].last().expect("the output itself");
            let next = cx.total(last);
            lie[i].push(next);
        }
        o.lie = lie[i][..=o.order].to_vec();
    }
    let arena = cx.arena;
    let residuals = identities(p, arena, &outputs, &maps);
    let singular = maps.iter().flat_map(|mp| singular_set(arena, mp.target, mp.expr)).collect();
    Ok(FlatDerivation { outputs, maps, residuals, singular, constants })
}

/// Every state and control symbol → its map.
pub fn substitution(p: &Ocp, maps: &[FlatMapInfo]) -> FxHashMap<Sym, ExprId> {
    maps.iter().map(|m| (p.target_sym(m.target), m.expr)).collect()
}

/// `lhs − rhs` is identically zero as far as simplification shows.
fn is_identically_zero(arena: &mut Arena, lhs: ExprId, rhs: ExprId) -> bool {
    let d = arena.sub(lhs, rhs);
    if arena.is_zero(d) {
        return true;
    }
    if arena.dag_size(&[d]) > 400 {
        return false;
    }
    let e = arena.expand(d);
    arena.is_zero(e)
}

/// The identities the maps must satisfy.
fn identities(p: &Ocp, arena: &mut Arena, outputs: &[FlatOutputInfo], maps: &[FlatMapInfo]) -> Vec<Residual> {
    let by = substitution(p, maps);
    let mut out = Vec::new();
    for (j, mp) in maps.iter().enumerate().filter(|(_, mp)| matches!(mp.target, MapTarget::State(_))) {
        // d/dt β along the jet: z^(k) → z^(k+1).
        let mut terms = Vec::new();
        for o in outputs {
            for k in 0..=o.order {
                let d = arena.diff(mp.expr, o.jet[k]);
                if !arena.is_zero(d) {
                    let next = arena.var(o.jet[k + 1]);
                    terms.push(arena.mul2(d, next));
                }
            }
        }
        terms.push(arena.diff(mp.expr, p.time));
        let lhs = arena.add(&terms);
        let rhs = arena.subs(p.dynamics[j], &by);
        let proved = is_identically_zero(arena, lhs, rhs);
        out.push(Residual { of: Identity::Dynamics(j), lhs, rhs, proved });
    }
    let flat = p.flat.as_ref().expect("flat outputs");
    for (i, o) in flat.outputs.iter().enumerate() {
        let lhs = arena.subs(o.expr, &by);
        let rhs = arena.var(outputs[i].jet[0]);
        let proved = is_identically_zero(arena, lhs, rhs);
        out.push(Residual { of: Identity::Output(i), lhs, rhs, proved });
    }
    out
}

/// The conditions under which a map is defined: denominators, atan2's origin, roots, logs.
fn singular_set(arena: &mut Arena, target: MapTarget, e: ExprId) -> Vec<Singularity> {
    let mut seen = FxHashSet::default();
    let mut stack = vec![e];
    let mut found: Vec<(SingularKind, ExprId)> = Vec::new();
    while let Some(x) = stack.pop() {
        if !seen.insert(x) {
            continue;
        }
        match arena.node(x).clone() {
            Node::Num(_) | Node::Sym(_) => {}
            Node::Add(v) | Node::Mul(v) => stack.extend(v.iter()),
            Node::Pow(b, ex) => {
                stack.extend([b, ex]);
                if let Some(k) = arena.as_num(ex) {
                    if k < 0.0 {
                        found.push((SingularKind::Denominator, b));
                    } else if k.fract() != 0.0 {
                        found.push((SingularKind::Root, b));
                    }
                }
            }
            Node::Call(f, args) => {
                stack.extend(args.iter());
                match f {
                    Func::Atan2 => {
                        let (a2, b2) = (arena.powi(args[0], 2), arena.powi(args[1], 2));
                        found.push((SingularKind::Angle, arena.add2(a2, b2)));
                    }
                    Func::Log => found.push((SingularKind::Log, args[0])),
                    _ => {}
                }
            }
        }
    }
    let constant = |a: &Arena, x: ExprId| a.free_syms(x).is_empty();
    let mut out: Vec<Singularity> = Vec::new();
    for (kind, expr) in found {
        if constant(arena, expr) || out.iter().any(|s| s.expr == expr && s.kind == kind) {
            continue;
        }
        out.push(Singularity { target, kind, expr });
    }
    out
}

/// `e = a·v + r` with `a` free of `v`: `(a, r)`.
fn linear_in(arena: &mut Arena, e: ExprId, v: Sym) -> Option<(ExprId, ExprId)> {
    let a = arena.diff(e, v);
    let a2 = arena.diff(a, v);
    if !arena.is_zero(a2) || arena.is_zero(a) {
        return None;
    }
    let zero = arena.zero();
    let r = arena.subs_one(e, v, zero);
    Some((a, r))
}

fn unknowns_of(arena: &Arena, e: ExprId, unknown: &FxHashSet<Sym>) -> Vec<Sym> {
    arena.free_syms(e).into_iter().filter(|s| unknown.contains(s)).collect()
}

/// Solves the outputs' derivative equations for the states and controls without a map.
fn derive_maps(
    cx: &mut Ctx<'_>,
    flat: &crate::model::Flat,
    targets: &[(MapTarget, Sym, String)],
    lie: &mut [Vec<ExprId>],
    resolved: &mut FxHashMap<Sym, ExprId>,
    constants: &FxHashMap<Sym, f64>,
) -> Result<(), Vec<Diagnostic>> {
    let p = cx.p;
    let n = p.states.len();
    let mut equations: Vec<ExprId> = Vec::new();
    let max_order = n + EXTRA_ORDERS;
    for k in 0..=max_order {
        for (i, o) in flat.outputs.iter().enumerate() {
            while lie[i].len() <= k {
                let last = *lie[i].last().expect("the output itself");
                let next = cx.total(last);
                lie[i].push(next);
            }
            let z = cx.arena.symbol(&derivative_name(&o.name, k));
            let zv = cx.arena.var(z);
            equations.push(cx.arena.sub(zv, lie[i][k]));
        }
        solve_equations(cx, &mut equations, resolved, constants);
        if targets.iter().all(|t| resolved.contains_key(&t.1)) {
            break;
        }
    }
    let missing: Vec<&(MapTarget, Sym, String)> =
        targets.iter().filter(|t| !resolved.contains_key(&t.1)).collect();
    if missing.is_empty() {
        // Input derivatives may remain in a map only through an equation that left one
        // behind; a map must be in the jet alone.
        let inputs: Vec<Sym> = cx.inputs.iter().flat_map(|v| v.iter().skip(1).copied()).collect();
        let bad: Vec<&(MapTarget, Sym, String)> =
            targets.iter().filter(|t| cx.arena.depends_on(resolved[&t.1], &inputs)).collect();
        if bad.is_empty() {
            return Ok(());
        }
        return Err(vec![not_derived(flat.span, &bad, None)]);
    }
    let undetermined = undetermined(cx, lie, &missing, constants);
    Err(vec![not_derived(flat.span, &missing, Some(undetermined))])
}

fn not_derived(
    span: Span,
    missing: &[&(MapTarget, Sym, String)],
    undetermined: Option<Vec<String>>,
) -> Diagnostic {
    let names: Vec<String> = missing.iter().map(|t| format!("`{}`", t.2)).collect();
    match undetermined {
        Some(u) if !u.is_empty() => {
            let list: Vec<String> = u.iter().map(|s| format!("`{s}`")).collect();
            Diagnostic::error(span, "these flat outputs are not flat: they do not determine every state and control")
                .with_label(format!("{} not determined by the outputs and their derivatives", list.join(", ")))
                .with_hint("the Jacobian of the outputs' derivatives with respect to the states and controls is rank deficient in those directions; choose other outputs (e.g. for a unicycle, its position x, y)")
        }
        _ => Diagnostic::error(span, format!("could not derive the flat maps of {}", names.join(", ")))
            .with_label("from these flat outputs")
            .with_hint(format!(
                "give them with `flatmap` lines, e.g. `flatmap {} = …` in the outputs and their derivatives (z1', z1'', …)",
                missing[0].2
            )),
    }
}

/// The states and controls not determined by the outputs' derivatives that were formed:
/// the rows of the Jacobian (in the states, controls and control derivatives, at a random
/// point) do not span their directions.
fn undetermined(
    cx: &mut Ctx<'_>,
    lie: &[Vec<ExprId>],
    missing: &[&(MapTarget, Sym, String)],
    constants: &FxHashMap<Sym, f64>,
) -> Vec<String> {
    let p = cx.p;
    let mut vars: Vec<Sym> = p.states.iter().map(|s| s.sym).collect();
    vars.extend(cx.inputs.iter().flatten().copied());
    vars.push(p.time);
    let rows: Vec<ExprId> = lie.iter().flatten().copied().collect();
    let jac: Vec<Vec<ExprId>> =
        rows.iter().map(|&r| vars.iter().map(|&v| cx.arena.diff(r, v)).collect()).collect();
    let mut rng = StdRng::seed_from_u64(7);
    let mut out: Vec<String> = Vec::new();
    for _attempt in 0..5 {
        let point: FxHashMap<Sym, f64> = vars.iter().map(|&v| (v, rng.random_range(0.3..1.7))).collect();
        let env = |s: Sym| point.get(&s).or_else(|| constants.get(&s)).copied();
        let vals: Option<Vec<f64>> =
            jac.iter().flatten().map(|&e| eval(cx.arena, e, &env).filter(|v| v.is_finite())).collect();
        let Some(vals) = vals else { continue };
        let nv = vars.len();
        let j = nalgebra::DMatrix::from_row_slice(rows.len(), nv, &vals);
        let rank = |mat: &nalgebra::DMatrix<f64>| {
            let sv = mat.clone().svd(false, false).singular_values;
            let top = sv.iter().fold(0.0f64, |a, &b| a.max(b));
            sv.iter().filter(|&&s| s > 1e-9 * top.max(1.0)).count()
        };
        let r = rank(&j);
        for t in missing {
            let Some(col) = vars.iter().position(|&v| v == t.1) else { continue };
            let mut aug = j.clone().insert_row(rows.len(), 0.0);
            aug[(rows.len(), col)] = 1.0;
            if rank(&aug) > r {
                out.push(t.2.clone());
            }
        }
        return out;
    }
    out
}

/// Applies the rules until none makes progress.
fn solve_equations(
    cx: &mut Ctx<'_>,
    equations: &mut Vec<ExprId>,
    resolved: &mut FxHashMap<Sym, ExprId>,
    constants: &FxHashMap<Sym, f64>,
) {
    loop {
        // The unknowns: states and controls without a map, and every control derivative.
        let mut unknown: FxHashSet<Sym> = FxHashSet::default();
        for s in cx.p.states.iter().map(|s| s.sym).chain(cx.p.controls.iter().map(|c| c.sym)) {
            if !resolved.contains_key(&s) {
                unknown.insert(s);
            }
        }
        for v in &cx.inputs {
            for &s in v.iter().skip(1) {
                if !resolved.contains_key(&s) {
                    unknown.insert(s);
                }
            }
        }
        // What is known so far, substituted; equations without unknowns are done.
        let map = resolved.clone();
        let mut kept = Vec::new();
        for &e in equations.iter() {
            let e = cx.arena.subs(e, &map);
            if !unknowns_of(cx.arena, e, &unknown).is_empty() {
                kept.push(e);
            }
        }
        *equations = kept;
        if equations.is_empty() {
            return;
        }
        let found = single(cx.arena, equations, &unknown)
            .or_else(|| trig_pair(cx.arena, equations, &unknown, constants))
            .or_else(|| linear_group(cx.arena, equations, &unknown))
            .or_else(|| wrapped_linear_group(cx.arena, equations, &unknown));
        let Some(solved) = found else { return };
        for (s, e) in solved {
            // Earlier solutions may refer to the newly solved unknown.
            let one: FxHashMap<Sym, ExprId> = [(s, e)].into_iter().collect();
            for v in resolved.values_mut() {
                *v = cx.arena.subs(*v, &one);
            }
            resolved.insert(s, e);
        }
    }
}

/// Rule 1: one unknown, linear.
fn single(arena: &mut Arena, equations: &[ExprId], unknown: &FxHashSet<Sym>) -> Option<Vec<(Sym, ExprId)>> {
    for &e in equations {
        let u = unknowns_of(arena, e, unknown);
        if let [v] = u[..]
            && let Some((a, r)) = linear_in(arena, e, v)
        {
            let minus_r = arena.neg(r);
            let sol = arena.div(minus_r, a);
            let sol = simplify(arena, sol);
            return Some(vec![(v, sol)]);
        }
    }
    None
}

/// Rule 2: `r₁ + k·a·cos θ = 0` and `r₂ + a·sin θ = 0`, `a = c·w`.
fn trig_pair(
    arena: &mut Arena,
    equations: &[ExprId],
    unknown: &FxHashSet<Sym>,
    constants: &FxHashMap<Sym, f64>,
) -> Option<Vec<(Sym, ExprId)>> {
    let c_sym = arena.symbol("cos#flat");
    let s_sym = arena.symbol("sin#flat");
    for (a_i, &e1) in equations.iter().enumerate() {
        for &e2 in &equations[a_i + 1..] {
            let u1 = unknowns_of(arena, e1, unknown);
            for &theta in u1.iter() {
                if !arena.depends_on(e2, &[theta]) {
                    continue;
                }
                let tv = arena.var(theta);
                let (cv, sv) = (arena.var(c_sym), arena.var(s_sym));
                let mut rule = |ar: &mut Arena, node: Node| -> ExprId {
                    match &node {
                        Node::Call(Func::Cos, a) if a[0] == tv => cv,
                        Node::Call(Func::Sin, a) if a[0] == tv => sv,
                        _ => ar.build(node),
                    }
                };
                let f1 = arena.rewrite(e1, &mut rule);
                let f2 = arena.rewrite(e2, &mut rule);
                if arena.depends_on(f1, &[theta]) || arena.depends_on(f2, &[theta]) {
                    continue;
                }
                // Which one holds the cosine.
                let (fc, fs) = if !arena.depends_on(f1, &[s_sym]) && !arena.depends_on(f2, &[c_sym]) {
                    (f1, f2)
                } else if !arena.depends_on(f2, &[s_sym]) && !arena.depends_on(f1, &[c_sym]) {
                    (f2, f1)
                } else {
                    continue;
                };
                let (Some((a1, r1)), Some((a2, r2))) =
                    (linear_in(arena, fc, c_sym), linear_in(arena, fs, s_sym))
                else {
                    continue;
                };
                let ratio = arena.div(a1, a2);
                let ratio = arena.tidy(ratio);
                let Some(k) = arena.as_num(ratio).filter(|k| *k != 0.0) else { continue };
                let amp = unknowns_of(arena, a2, unknown);
                let [w] = amp[..] else { continue };
                if w == theta || arena.depends_on(r1, &[w]) || arena.depends_on(r2, &[w]) {
                    continue;
                }
                let Some((c, rest)) = linear_in(arena, a2, w) else { continue };
                if !arena.is_zero(rest) || !unknowns_of(arena, c, unknown).is_empty() {
                    continue;
                }
                if !unknowns_of(arena, r1, unknown).is_empty() || !unknowns_of(arena, r2, unknown).is_empty()
                {
                    continue;
                }
                // a·sin θ = −r₂, a·cos θ = −r₁/k, a = c·w with w ≥ 0.
                let kn = arena.num(k);
                let r1k = arena.div(r1, kn);
                let (p1, p2) = (arena.powi(r1k, 2), arena.powi(r2, 2));
                let sum = arena.add2(p1, p2);
                let root = arena.sqrt(sum);
                let env = |s: Sym| constants.get(&s).copied();
                let sign = eval(arena, c, &env).filter(|v| v.is_finite() && *v != 0.0).map(f64::signum);
                let (w_sol, theta_sol) = match sign {
                    Some(sg) => {
                        let abs_c = if sg > 0.0 { c } else { arena.neg(c) };
                        let w_sol = arena.div(root, abs_c);
                        let sgn = arena.num(-sg);
                        let y = arena.mul2(sgn, r2);
                        let x = arena.mul2(sgn, r1k);
                        (w_sol, arena.call(Func::Atan2, &[y, x]))
                    }
                    None => {
                        let abs_c = arena.call1(Func::Abs, c);
                        let w_sol = arena.div(root, abs_c);
                        let y = arena.div(r2, c);
                        let y = arena.neg(y);
                        let x = arena.div(r1k, c);
                        let x = arena.neg(x);
                        (w_sol, arena.call(Func::Atan2, &[y, x]))
                    }
                };
                let w_sol = simplify(arena, w_sol);
                return Some(vec![(theta, theta_sol), (w, w_sol)]);
            }
        }
    }
    None
}

/// Rule 3: a group of equations jointly linear in their unknowns, as many as unknowns.
fn linear_group(
    arena: &mut Arena,
    equations: &[ExprId],
    unknown: &FxHashSet<Sym>,
) -> Option<Vec<(Sym, ExprId)>> {
    // Equations linear in all of their unknowns together.
    let mut lin: Vec<(ExprId, Vec<Sym>)> = Vec::new();
    'eq: for &e in equations {
        let u = unknowns_of(arena, e, unknown);
        for &v in &u {
            let d = arena.diff(e, v);
            for &w in &u {
                let d2 = arena.diff(d, w);
                if !arena.is_zero(d2) {
                    continue 'eq;
                }
            }
        }
        lin.push((e, u));
    }
    // Connected groups by shared unknowns.
    let mut used = vec![false; lin.len()];
    for start in 0..lin.len() {
        if used[start] {
            continue;
        }
        let mut group = vec![start];
        let mut vars: Vec<Sym> = lin[start].1.clone();
        used[start] = true;
        let mut grew = true;
        while grew {
            grew = false;
            for (j, (_, u)) in lin.iter().enumerate() {
                if !used[j] && u.iter().any(|s| vars.contains(s)) {
                    used[j] = true;
                    group.push(j);
                    for s in u {
                        if !vars.contains(s) {
                            vars.push(*s);
                        }
                    }
                    grew = true;
                }
            }
        }
        if group.len() < vars.len() || vars.len() > 8 {
            continue;
        }
        let rows: Vec<ExprId> = group.iter().take(vars.len()).map(|&g| lin[g].0).collect();
        let zero: FxHashMap<Sym, ExprId> = vars.iter().map(|&v| (v, arena.zero())).collect();
        let mut a = Vec::new();
        let mut b = Vec::new();
        for &r in &rows {
            a.push(vars.iter().map(|&v| arena.diff(r, v)).collect::<Vec<_>>());
            let rest = arena.subs(r, &zero);
            b.push(arena.neg(rest));
        }
        let x = if vars.len() <= 3 { cramer(arena, &a, &b) } else { linear::solve(arena, a, b) };
        if let Some(x) = x {
            let sol: Vec<(Sym, ExprId)> = vars.iter().zip(x).map(|(&v, e)| (v, simplify(arena, e))).collect();
            return Some(sol);
        }
    }
    None
}

/// Rule 3 through an invertible function: an unknown that appears only as `tan(φ)` (or
/// `exp`) is solved for as that value, then inverted (`φ = atan(…)`, the principal
/// branch).
fn wrapped_linear_group(
    arena: &mut Arena,
    equations: &[ExprId],
    unknown: &FxHashSet<Sym>,
) -> Option<Vec<(Sym, ExprId)>> {
    let inverses = [(Func::Tan, Func::Atan), (Func::Exp, Func::Log)];
    let mut ordered: Vec<Sym> = unknown.iter().copied().collect();
    ordered.sort();
    for &phi in &ordered {
        for (f, inv) in inverses {
            let pv = arena.var(phi);
            let holder = arena.symbol(&format!("{}#{}", f.name(), arena.sym_name(phi)));
            let hv = arena.var(holder);
            let mut rule = |ar: &mut Arena, node: Node| -> ExprId {
                match &node {
                    Node::Call(g, a) if *g == f && a[0] == pv => hv,
                    _ => ar.build(node),
                }
            };
            let rewritten: Vec<ExprId> = equations.iter().map(|&e| arena.rewrite(e, &mut rule)).collect();
            let uses = rewritten.iter().any(|&e| arena.depends_on(e, &[holder]));
            if !uses || rewritten.iter().any(|&e| arena.depends_on(e, &[phi])) {
                continue;
            }
            let mut u2 = unknown.clone();
            u2.remove(&phi);
            u2.insert(holder);
            let Some(sol) = linear_group(arena, &rewritten, &u2) else { continue };
            if !sol.iter().any(|(s, _)| *s == holder) {
                continue;
            }
            return Some(
                sol.into_iter()
                    .map(|(s, e)| if s == holder { (phi, arena.call1(inv, e)) } else { (s, e) })
                    .collect(),
            );
        }
    }
    None
}

/// The determinant of a small matrix by cofactors.
fn det(arena: &mut Arena, a: &[Vec<ExprId>]) -> ExprId {
    match a.len() {
        1 => a[0][0],
        n => {
            let mut terms = Vec::new();
            for c in 0..n {
                if arena.is_zero(a[0][c]) {
                    continue;
                }
                let minor: Vec<Vec<ExprId>> = a[1..]
                    .iter()
                    .map(|row| row.iter().enumerate().filter(|(k, _)| *k != c).map(|(_, &e)| e).collect())
                    .collect();
                let m = det(arena, &minor);
                let t = arena.mul2(a[0][c], m);
                terms.push(if c % 2 == 0 { t } else { arena.neg(t) });
            }
            arena.add(&terms)
        }
    }
}

/// Cramer's rule (no pivot denominators that the answer does not have).
fn cramer(arena: &mut Arena, a: &[Vec<ExprId>], b: &[ExprId]) -> Option<Vec<ExprId>> {
    let d = det(arena, a);
    let d = simplify(arena, d);
    if arena.is_zero(d) {
        return None;
    }
    let mut out = Vec::new();
    for c in 0..a.len() {
        let ac: Vec<Vec<ExprId>> = a
            .iter()
            .zip(b)
            .map(|(row, &bi)| row.iter().enumerate().map(|(k, &e)| if k == c { bi } else { e }).collect())
            .collect();
        let num = det(arena, &ac);
        out.push(arena.div(num, d));
    }
    Some(out)
}

/// The shorter of an expression and its expansion, with common negative powers taken out
/// of sums (`a/r + b/r` → `(a + b)/r`, which cancels when `a + b` is `r`).
fn simplify(arena: &mut Arena, e: ExprId) -> ExprId {
    let e = arena.tidy(e);
    let mut rule = |ar: &mut Arena, node: Node| -> ExprId {
        let Node::Add(terms) = &node else { return ar.build(node) };
        let factors = |ar: &Arena, t: ExprId| -> Vec<ExprId> {
            match ar.node(t) {
                Node::Mul(f) => f.to_vec(),
                _ => vec![t],
            }
        };
        let first = factors(ar, terms[0]);
        let common: Vec<ExprId> = first
            .into_iter()
            .filter(|&f| matches!(ar.node(f), Node::Pow(_, x) if ar.as_num(*x).is_some_and(|k| k < 0.0)))
            .filter(|&f| terms[1..].iter().all(|&t| factors(ar, t).contains(&f)))
            .collect();
        if common.is_empty() {
            return ar.build(node);
        }
        let mut inv = Vec::new();
        for &f in &common {
            let Node::Pow(b, x) = ar.node(f).clone() else { continue };
            let k = ar.as_num(x).unwrap_or(0.0);
            let nk = ar.num(-k);
            inv.push(ar.pow(b, nk));
        }
        let scaled: Vec<ExprId> = terms
            .iter()
            .map(|&t| {
                let mut fs = vec![t];
                fs.extend(inv.iter().copied());
                ar.mul(&fs)
            })
            .collect();
        let sum = ar.add(&scaled);
        let mut fs = common;
        fs.push(sum);
        ar.mul(&fs)
    };
    let r = arena.rewrite(e, &mut rule);
    if arena.dag_size(&[r]) <= arena.dag_size(&[e]) { r } else { e }
}

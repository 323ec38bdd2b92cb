//! Flatness planning (`ocp plan`, lecture 3.4): the flat outputs written in a basis, their
//! coefficients fixed by the boundary values (3.33), the freedom left used to minimise the
//! file's cost (or, without one, ∫‖z^(q+1)‖²), the states and controls recovered by the
//! maps, and the plan checked: singular points, boundary values, bounds and path
//! constraints along it, and an independent re-simulation of `x' = f(x, u(t))`.
//!
//! Boundary values. At each end the outputs' derivatives `z_i^(k) = D^k α_i(x, u, u', …)`
//! are evaluated at the given states and controls; what the file does not give (other
//! states, controls, every control derivative) is free. Where the derivatives are affine in
//! the free values, the combinations that do not depend on them are the conditions (left
//! null space of the Jacobian); the others stay free and are listed. A nonlinear dependence
//! is an error naming the value to give.

use super::SolveError;
use super::integrate::{Rhs, Settings, integrate};
use crate::flatness::{FlatDerivation, SingularKind, substitution};
use crate::model::{MapTarget, Ocp};
use crate::numeric::basis::{Basis, BasisKind, gauss_legendre};
use crate::numeric::dense::null_space;
use crate::numeric::flat::MapCheck;
use crate::numeric::{Tape, TapeError};
use crate::pipeline::{Compiled, Flatness};
use crate::symbolic::{Arena, ExprId, Sym, eval};
use rustc_hash::FxHashMap;
use std::time::Instant;

/// How to plan.
#[derive(Clone, Debug)]
pub struct PlanOptions {
    pub basis: BasisKind,
    /// Functions per flat output (default: 2(q + 1) + 4, B-splines 2(q + 1) + 10).
    pub terms: Option<usize>,
    /// B-spline degree (default q + 1, at least 3).
    pub degree: Option<usize>,
    /// Points of the reported trajectory.
    pub samples: usize,
}

impl Default for PlanOptions {
    fn default() -> Self {
        PlanOptions { basis: BasisKind::Bezier, terms: None, degree: None, samples: 201 }
    }
}

#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub enum PlanStatus {
    /// Boundary values met, maps defined along the plan, bounds and path constraints hold,
    /// the re-simulation agrees, the optimisation (if any) converged.
    Planned,
    /// A map is undefined somewhere on the plan (a denominator or an angle's sides vanish).
    Singular,
    /// The maps at the ends do not give the file's boundary values (another branch).
    BoundaryMismatch,
    /// Integrating the dynamics with the planned controls does not reproduce the plan.
    ResimulationFailed,
    /// A bound or path constraint is violated along the plan (they are checked, not imposed).
    ConstraintsViolated,
    /// The cost's minimisation over the free coefficients did not converge.
    NotConverged,
}

impl PlanStatus {
    pub fn name(self) -> &'static str {
        match self {
            PlanStatus::Planned => "planned",
            PlanStatus::Singular => "singular",
            PlanStatus::BoundaryMismatch => "boundary_mismatch",
            PlanStatus::ResimulationFailed => "resimulation_failed",
            PlanStatus::ConstraintsViolated => "constraints_violated",
            PlanStatus::NotConverged => "not_converged",
        }
    }
}

/// What the free coefficients minimised.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub enum PlanObjective {
    /// The file's cost.
    Cost,
    /// No cost in the file: Σ ∫ (z_i^(q_i+1))² dt, the smoothest plan.
    Smoothness,
    /// As many coefficients as conditions: nothing left to choose.
    None,
}

impl PlanObjective {
    pub fn name(self) -> &'static str {
        match self {
            PlanObjective::Cost => "cost",
            PlanObjective::Smoothness => "smoothness",
            PlanObjective::None => "none",
        }
    }
}

/// A planned trajectory and its checks.
#[derive(Clone, Debug)]
pub struct Plan {
    pub status: PlanStatus,
    pub message: String,
    pub name: Option<String>,
    pub basis: BasisKind,
    pub terms: usize,
    pub degree: usize,
    pub outputs: Vec<String>,
    /// Per flat output, its `terms` coefficients.
    pub coefficients: Vec<Vec<f64>>,
    /// Conditions from the boundary values (rows of the linear system).
    pub conditions: usize,
    /// Output derivatives at an end that the boundary values leave free, e.g. `z1''(0)`.
    pub free_derivatives: Vec<String>,
    pub objective: PlanObjective,
    /// The file's cost along the plan (as written: maximised costs are not negated).
    pub cost: Option<f64>,
    /// Σ ∫ (z^(q+1))² along the plan.
    pub smoothness: f64,
    pub iterations: usize,
    pub state_names: Vec<String>,
    pub control_names: Vec<String>,
    pub t: Vec<f64>,
    /// States then controls, per sample.
    pub rows: Vec<Vec<f64>>,
    /// `‖x_sim(tf) − x_plan(tf)‖∞` of the re-simulation.
    pub reintegration_miss: f64,
    /// The largest relative difference between the plan's ends and the file's values.
    pub boundary_miss: f64,
    pub map_check: MapCheck,
    pub seconds: f64,
}

impl Plan {
    pub fn succeeded(&self) -> bool {
        self.status == PlanStatus::Planned
    }
}

/// Plans a compiled file with flat outputs.
pub fn plan_compiled(c: &Compiled, opts: &PlanOptions) -> Result<Plan, SolveError> {
    match c {
        Compiled::Flat(c) => plan(&c.arena, &c.problem, &c.flatness, opts),
        Compiled::Ocp(o) => match &o.flatness {
            Some(f) => plan(&o.arena, &o.problem, f, opts),
            None => Err(SolveError::Plan(
                "this file declares no flat outputs: add `flat z1 = …` (one per control) to plan it".into(),
            )),
        },
        _ => Err(SolveError::Plan(
            "`ocp plan` plans an optimal control problem or a flat system with `flat` outputs".into(),
        )),
    }
}

fn err(s: impl Into<String>) -> SolveError {
    SolveError::Plan(s.into())
}

/// One condition at an end: Σ w (output, k) z_output^(k)(t) = value.
struct Row {
    at: f64,
    weights: Vec<(usize, usize, f64)>,
    value: f64,
    text: String,
}

/// The compiled functions of the plan.
struct Tapes {
    /// Inputs: every jet symbol then t. Outputs: states, controls.
    maps: Tape,
    /// Inputs: states, controls, t. Outputs: f.
    dynamics: Tape,
    /// Inputs: jet then t. Outputs: the singular set's expressions.
    singular: Tape,
    /// Inputs: states, controls, t. Outputs: path constraints' expressions.
    path: Tape,
}

pub fn plan(arena: &Arena, p: &Ocp, fl: &Flatness, opts: &PlanOptions) -> Result<Plan, SolveError> {
    let start = Instant::now();
    let d = &fl.derivation;
    let tf = match &p.tf {
        crate::model::FinalTime::Fixed { value, .. } => *value,
        crate::model::FinalTime::Free { name, .. } => {
            return Err(err(format!(
                "planning needs a fixed horizon; the final time `{name}` is free (write it as a number, e.g. `time t in [0, 2]`)"
            )));
        }
    };
    let t0 = p.t0_value;
    if tf.partial_cmp(&t0) != Some(std::cmp::Ordering::Greater) {
        return Err(err("the final time must be after the initial time"));
    }
    if !p.manifolds.is_empty() {
        return Err(err("planning takes boundary values `x(tf) = c`; a terminal manifold needs `ocp solve`"));
    }
    let mut a = arena.clone();
    let no = d.outputs.len();
    let q: Vec<usize> = d.outputs.iter().map(|o| o.order).collect();
    let qmax = q.iter().copied().max().unwrap_or(0);
    let (rows, free_derivatives) = boundary_rows(&mut a, p, d, t0, tf)?;
    let default_terms = 2 * (qmax + 1) + if opts.basis == BasisKind::BSpline { 10 } else { 4 };
    let terms = opts.terms.unwrap_or(default_terms);
    let degree = opts.degree.unwrap_or((qmax + 1).max(3));
    if opts.basis == BasisKind::BSpline && terms <= degree {
        return Err(err(format!(
            "B-splines of degree {degree} need more than {degree} terms (--terms {terms})"
        )));
    }
    if terms == 0 || terms > 200 {
        return Err(err("--terms must be between 1 and 200"));
    }
    if opts.basis == BasisKind::BSpline && degree > crate::numeric::basis::MAX_DEGREE {
        return Err(err(format!("--degree is at most {}", crate::numeric::basis::MAX_DEGREE)));
    }
    if opts.basis == BasisKind::BSpline && degree < qmax + 1 {
        return Err(err(format!(
            "B-splines of degree {degree} have no continuous derivative of order {qmax}, which the maps use: use --degree {} or more",
            qmax + 1
        )));
    }
    let basis = Basis::new(opts.basis, terms, degree, t0, tf - t0);
    // Too few terms for one output's own conditions.
    for (i, o) in d.outputs.iter().enumerate() {
        let own = rows.iter().filter(|r| r.weights.iter().all(|w| w.0 == i)).count();
        if own > terms {
            return Err(err(format!(
                "the boundary values put {own} conditions on {} but --terms {terms} gives it {terms} coefficients: use --terms {own} or more",
                o.name
            )));
        }
    }
    let nc = no * terms;
    let kcols = qmax + 2;
    let mut psi = vec![0.0; kcols * terms];
    // The linear system M c = b.
    let mut m = vec![0.0; rows.len() * nc];
    let mut b = vec![0.0; rows.len()];
    for (r, row) in rows.iter().enumerate() {
        basis.eval(row.at, qmax, &mut psi);
        for &(i, k, w) in &row.weights {
            for j in 0..terms {
                m[r * nc + i * terms + j] += w * psi[k * terms + j];
            }
        }
        b[r] = row.value;
    }
    let (cp, z, nz) = solve_conditions(&m, &b, rows.len(), nc, &rows)?;
    // Quadrature.
    let (qt, qw) = quadrature(&basis);
    let smooth = smoothness_gram(&basis, &q, &qt, &qw);
    let has_cost = !a.is_zero(p.running) || !a.is_zero(p.terminal);
    let mut objective = if nz == 0 {
        PlanObjective::None
    } else if has_cost {
        PlanObjective::Cost
    } else {
        PlanObjective::Smoothness
    };
    // The smoothest plan: the start of the cost's minimisation too.
    let mut c = cp.clone();
    if nz > 0 {
        let xi = minimise_quadratic(&smooth, &z, &cp, nc, nz).ok_or_else(|| {
            err(format!(
                "the smoothness form ∫‖z^(q+1)‖² is numerically singular on the free coefficients with {terms} {} terms (too ill-conditioned): use fewer --terms, or --basis bspline",
                opts.basis.name()
            ))
        })?;
        add_null(&mut c, &z, &xi, nz);
    }
    let mut status = PlanStatus::Planned;
    let mut message = String::new();
    let mut iterations = 0;
    let cost_fn = if has_cost { Some(CostFn::new(&mut a, p, d)?) } else { None };
    if let (PlanObjective::Cost, Some(cf)) = (objective, &cost_fn) {
        match newton(cf, &basis, d, &qt, &qw, &cp, &z, nz, &c) {
            Ok((cn, its)) => {
                c = cn;
                iterations = its;
            }
            Err((cn, its, why)) => {
                c = cn;
                iterations = its;
                status = PlanStatus::NotConverged;
                message = why;
            }
        }
    }
    if objective == PlanObjective::Cost && cost_fn.is_none() {
        objective = PlanObjective::Smoothness;
    }
    let tapes = tapes(&a, p, d)?;
    let samples = opts.samples.max(2);
    let n = p.states.len();
    let nu = p.controls.len();
    let split =
        |c: &[f64]| -> Vec<Vec<f64>> { (0..no).map(|i| c[i * terms..(i + 1) * terms].to_vec()).collect() };
    let mut imposed = false;
    // Bounds and path constraints: imposed at the samples by the NLP solver over the free
    // coefficients when the plan so far violates them.
    if status == PlanStatus::Planned && nz > 0 && (has_bounds(p) || !p.path.is_empty()) {
        let (ts, rows, _) = sample(&basis, d, &tapes, &split(&c), (t0, tf), samples, n + nu);
        if violation(&a, p, &tapes, &ts, &rows).is_some() {
            imposed = true;
            match constrained(&mut a, p, d, &basis, &qt, &qw, &smooth, cost_fn.as_ref(), &cp, &z, nz, &c, &ts)
            {
                Ok((cn, its)) => {
                    c = cn;
                    iterations = its;
                }
                Err(why) => {
                    status = PlanStatus::NotConverged;
                    message = why;
                }
            }
        }
    }
    let coefficients = split(&c);
    // Evaluate along the plan.
    let (ts, out_rows, sing_vals) = sample(&basis, d, &tapes, &coefficients, (t0, tf), samples, n + nu);
    // Singular points: a vanishing denominator or angle, anywhere on the plan.
    if status == PlanStatus::Planned
        && let Some(why) = singular_point(&a, d, &ts, &sing_vals, &out_rows)
    {
        status = PlanStatus::Singular;
        message = why;
    }
    // The ends against the file's values.
    let boundary_miss = boundary_miss(&a, p, d, &out_rows);
    if status == PlanStatus::Planned && boundary_miss.0 > 1e-6 {
        status = PlanStatus::BoundaryMismatch;
        message = boundary_miss.1.clone();
    }
    // Bounds and path constraints along the plan.
    if status == PlanStatus::Planned
        && let Some(why) = violation(&a, p, &tapes, &ts, &out_rows)
    {
        status = PlanStatus::ConstraintsViolated;
        message = why;
    }
    // The re-simulation with the planned controls.
    let x0: Vec<f64> = out_rows[0][..n].to_vec();
    let reintegration_miss = if x0.iter().all(|v| v.is_finite()) {
        resimulate(&tapes, &basis, d, &coefficients, &x0, &out_rows, n, nu)
    } else {
        f64::INFINITY
    };
    let scale = out_rows.iter().flat_map(|r| r[..n].iter()).fold(1.0f64, |m, v| m.max(v.abs()));
    if status == PlanStatus::Planned && (reintegration_miss.is_nan() || reintegration_miss > 1e-6 * scale) {
        status = PlanStatus::ResimulationFailed;
        message = format!(
            "integrating the dynamics with the planned controls misses the plan's final state by {reintegration_miss:.2e}"
        );
    }
    let cost = cost_fn.as_ref().and_then(|cf| {
        let v = cf.value(&basis, d, &qt, &qw, &coefficients)?;
        Some(if p.maximize { -v } else { v })
    });
    let smoothness = quad_form(&smooth, &c, nc);
    if status == PlanStatus::Planned {
        message = match objective {
            PlanObjective::None => "the boundary values fix every coefficient".into(),
            PlanObjective::Smoothness => format!(
                "{nz} coefficient{} left free by the boundary values chosen for the smoothest plan (least ∫‖z^(q+1)‖², no cost in the file)",
                if nz == 1 { "" } else { "s" }
            ),
            PlanObjective::Cost => format!(
                "the cost minimised over {nz} free coefficient{} ({iterations} Newton iteration{})",
                if nz == 1 { "" } else { "s" },
                if iterations == 1 { "" } else { "s" }
            ),
        };
        if imposed {
            message = format!(
                "{} over {nz} free coefficients with the bounds and path constraints imposed at the {samples} samples (interior-point NLP, {iterations} iterations)",
                if objective == PlanObjective::Cost { "the cost minimised" } else { "the smoothest plan" }
            );
        }
    }
    Ok(Plan {
        status,
        message,
        name: p.name.clone(),
        basis: opts.basis,
        terms,
        degree: basis.degree,
        outputs: d.outputs.iter().map(|o| o.name.clone()).collect(),
        coefficients,
        conditions: rows.len(),
        free_derivatives,
        objective,
        cost,
        smoothness,
        iterations,
        state_names: p.states.iter().map(|s| s.name.clone()).collect(),
        control_names: p.controls.iter().map(|c| c.name.clone()).collect(),
        t: ts,
        rows: out_rows,
        reintegration_miss,
        boundary_miss: boundary_miss.0,
        map_check: fl.check.clone(),
        seconds: start.elapsed().as_secs_f64(),
    })
}

/// The values the file gives at one end: states and controls (symbol → value).
fn given_at(a: &Arena, p: &Ocp, d: &FlatDerivation, initial: bool) -> Vec<(Sym, f64)> {
    let flat = p.flat.as_ref().expect("flat outputs");
    let env = |s: Sym| d.constants.get(&s).copied();
    let mut out = Vec::new();
    let states = if initial { &p.initial } else { &p.final_fixed };
    for (st, c) in p.states.iter().zip(states) {
        if let Some(c) = c
            && let Some(v) = eval(a, c.value, &env)
        {
            out.push((st.sym, v));
        }
    }
    let controls = if initial { &flat.control_initial } else { &flat.control_final };
    for (ct, c) in p.controls.iter().zip(controls) {
        if let Some(c) = c
            && let Some(v) = eval(a, c.value, &env)
        {
            out.push((ct.sym, v));
        }
    }
    out
}

/// The outputs' derivatives at one end with the given values substituted, and the values
/// left free.
fn flags_at(
    a: &mut Arena,
    p: &Ocp,
    d: &FlatDerivation,
    initial: bool,
    t: f64,
) -> (Vec<(usize, usize, ExprId)>, Vec<Sym>) {
    let given = given_at(a, p, d, initial);
    let mut map: FxHashMap<Sym, ExprId> = given.iter().map(|&(s, v)| (s, a.num(v))).collect();
    map.insert(p.time, a.num(t));
    let mut entries = Vec::new();
    let mut free: Vec<Sym> = Vec::new();
    for (i, o) in d.outputs.iter().enumerate() {
        for (k, &e) in o.lie.iter().enumerate() {
            let e = a.subs(e, &map);
            for s in a.free_syms(e) {
                if !d.constants.contains_key(&s) && !free.contains(&s) {
                    free.push(s);
                }
            }
            entries.push((i, k, e));
        }
    }
    free.sort();
    (entries, free)
}

fn entry_name(d: &FlatDerivation, i: usize, k: usize, label: &str) -> String {
    format!("{}({label})", crate::model::derivative_name(&d.outputs[i].name, k))
}

fn end_label(p: &Ocp, initial: bool) -> String {
    if initial { p.t0_label.clone() } else { p.tf.label().to_string() }
}

/// The conditions on the outputs' derivatives at both ends, and the derivatives the
/// boundary values leave free (`z1''(0)`).
fn boundary_rows(
    a: &mut Arena,
    p: &Ocp,
    d: &FlatDerivation,
    t0: f64,
    tf: f64,
) -> Result<(Vec<Row>, Vec<String>), SolveError> {
    let mut rows = Vec::new();
    let mut free_names = Vec::new();
    for (initial, t) in [(true, t0), (false, tf)] {
        let label = end_label(p, initial);
        let (entries, free) = flags_at(a, p, d, initial, t);
        let env0 = |s: Sym| if free.contains(&s) { Some(0.0) } else { d.constants.get(&s).copied() };
        let mut jac: Vec<Vec<f64>> = Vec::new();
        let mut values = Vec::new();
        for &(i, k, e) in &entries {
            let mut jr = Vec::new();
            for &f in &free {
                let de = a.diff(e, f);
                for &g in &free {
                    let d2 = a.diff(de, g);
                    if !a.is_zero(d2) {
                        let mut names: Vec<String> =
                            [f, g].iter().map(|&s| a.sym_name(s).to_string()).collect();
                        names.dedup();
                        let states: Vec<String> = names
                            .iter()
                            .filter(|n| {
                                p.states.iter().any(|s| &s.name == *n)
                                    || p.controls.iter().any(|c| &c.name == *n)
                            })
                            .map(|n| format!("`{n}({label}) = …`"))
                            .collect();
                        let hint = if states.is_empty() {
                            String::new()
                        } else {
                            format!(": give {}", states.join(" and "))
                        };
                        return Err(err(format!(
                            "at t = {label} the boundary values leave {} depending nonlinearly on {}, which the file does not give{hint}",
                            entry_name(d, i, k, &label),
                            names.join(" and ")
                        )));
                    }
                }
                jr.push(eval(a, de, &env0).unwrap_or(f64::NAN));
            }
            let v = eval(a, e, &env0).unwrap_or(f64::NAN);
            if !v.is_finite() || jr.iter().any(|x| !x.is_finite()) {
                return Err(err(format!(
                    "at t = {label} {} cannot be evaluated from the boundary values (it is not finite there)",
                    entry_name(d, i, k, &label)
                )));
            }
            jac.push(jr);
            values.push(v);
        }
        // Entries that depend on no free value are conditions as they are.
        let mut dependent: Vec<usize> = Vec::new();
        for (r, jr) in jac.iter().enumerate() {
            let (i, k, _) = entries[r];
            if jr.iter().all(|x| *x == 0.0) {
                rows.push(Row {
                    at: t,
                    weights: vec![(i, k, 1.0)],
                    value: values[r],
                    text: format!("{} = {}", entry_name(d, i, k, &label), fmt(values[r])),
                });
            } else {
                dependent.push(r);
                free_names.push(entry_name(d, i, k, &label));
            }
        }
        // The combinations of the others that the free values cannot change.
        if !dependent.is_empty() && !free.is_empty() {
            let nf = free.len();
            let ne = dependent.len();
            // Jᵀ (free × entries): its null space holds the combinations.
            let mut jt = vec![0.0; nf * ne];
            for (c, &r) in dependent.iter().enumerate() {
                for f in 0..nf {
                    jt[f * ne + c] = jac[r][f];
                }
            }
            let (w, nw) = null_space(&jt, nf, ne);
            for col in 0..nw {
                let weights: Vec<(usize, usize, f64)> = dependent
                    .iter()
                    .enumerate()
                    .filter(|(c, _)| w[c * nw + col].abs() > 1e-14)
                    .map(|(c, &r)| (entries[r].0, entries[r].1, w[c * nw + col]))
                    .collect();
                let value: f64 =
                    dependent.iter().enumerate().map(|(c, &r)| w[c * nw + col] * values[r]).sum();
                let names: Vec<String> =
                    weights.iter().map(|&(i, k, _)| entry_name(d, i, k, &label)).collect();
                rows.push(Row {
                    at: t,
                    weights,
                    value,
                    text: format!("a combination of {}", names.join(", ")),
                });
            }
        }
    }
    Ok((rows, free_names))
}

fn fmt(v: f64) -> String {
    format!("{}", (v * 1e12).round() / 1e12)
}

/// A particular solution of M c = b and a basis of M's null space; the dependent condition
/// named when M is rank deficient.
fn solve_conditions(
    m: &[f64],
    b: &[f64],
    nr: usize,
    nc: usize,
    rows: &[Row],
) -> Result<(Vec<f64>, Vec<f64>, usize), SolveError> {
    let (z, nz) = null_space(m, nr, nc);
    let rank = nc - nz;
    if rank < nr {
        // The first row that adds nothing to the rank of the rows before it.
        let mut culprit = rows.last().map_or(String::new(), |r| r.text.clone());
        for r in 1..=nr {
            let (_, nzr) = null_space(&m[..r * nc], r, nc);
            if nc - nzr < r {
                culprit = rows[r - 1].text.clone();
                break;
            }
        }
        return Err(err(format!(
            "the boundary conditions on the flat outputs are dependent (rank {rank} of {nr} conditions): {culprit} follows from the others or contradicts them; more --terms or another --basis may help"
        )));
    }
    let mat = nalgebra::DMatrix::from_row_slice(nr, nc, m);
    let svd = mat.svd(true, true);
    let rhs = nalgebra::DVector::from_column_slice(b);
    let sol = svd
        .solve(&rhs, 1e-12)
        .map_err(|e| err(format!("the boundary conditions could not be solved: {e}")))?;
    let cp: Vec<f64> = sol.iter().copied().collect();
    Ok((cp, z, nz))
}

/// Composite Gauss–Legendre over the basis's pieces.
fn quadrature(b: &Basis) -> (Vec<f64>, Vec<f64>) {
    let breaks = b.breakpoints();
    let spans = breaks.len() - 1;
    let sub = 16usize.div_ceil(spans).max(1);
    let g = (b.degree + 2).min(24);
    let (x, w) = gauss_legendre(g);
    let (mut ts, mut ws) = (Vec::new(), Vec::new());
    for s in 0..spans {
        let (lo, hi) = (breaks[s], breaks[s + 1]);
        for k in 0..sub {
            let a = lo + (hi - lo) * k as f64 / sub as f64;
            let bb = lo + (hi - lo) * (k + 1) as f64 / sub as f64;
            let h = 0.5 * (bb - a);
            for (xi, wi) in x.iter().zip(&w) {
                ts.push(a + h * (xi + 1.0));
                ws.push(h * wi);
            }
        }
    }
    (ts, ws)
}

/// Σ_i ∫ ψ^(q_i+1) ψ^(q_i+1)ᵀ (block-diagonal over outputs).
fn smoothness_gram(b: &Basis, q: &[usize], qt: &[f64], qw: &[f64]) -> Vec<f64> {
    let n = b.terms;
    let nc = q.len() * n;
    let kmax = q.iter().copied().max().unwrap_or(0) + 1;
    let mut psi = vec![0.0; (kmax + 1) * n];
    let mut s = vec![0.0; nc * nc];
    for (&t, &w) in qt.iter().zip(qw) {
        b.eval(t, kmax, &mut psi);
        for (i, &qi) in q.iter().enumerate() {
            let row = &psi[(qi + 1) * n..(qi + 2) * n];
            for j in 0..n {
                for l in 0..n {
                    s[(i * n + j) * nc + i * n + l] += w * row[j] * row[l];
                }
            }
        }
    }
    s
}

fn quad_form(h: &[f64], c: &[f64], nc: usize) -> f64 {
    let mut acc = 0.0;
    for i in 0..nc {
        for j in 0..nc {
            acc += c[i] * h[i * nc + j] * c[j];
        }
    }
    acc
}

fn add_null(c: &mut [f64], z: &[f64], xi: &[f64], nz: usize) {
    for (i, ci) in c.iter_mut().enumerate() {
        for (k, x) in xi.iter().enumerate() {
            *ci += z[i * nz + k] * x;
        }
    }
}

/// min over ξ of ½(cp + Zξ)ᵀ S (cp + Zξ): (ZᵀSZ) ξ = −ZᵀS cp.
fn minimise_quadratic(s: &[f64], z: &[f64], cp: &[f64], nc: usize, nz: usize) -> Option<Vec<f64>> {
    let sm = nalgebra::DMatrix::from_row_slice(nc, nc, s);
    let zm = nalgebra::DMatrix::from_row_slice(nc, nz, z);
    let cv = nalgebra::DVector::from_column_slice(cp);
    let h = zm.transpose() * &sm * &zm;
    let g = zm.transpose() * (&sm * cv);
    let chol = nalgebra::Cholesky::new(h)?;
    Some((-chol.solve(&g)).iter().copied().collect())
}

/// The jet of the outputs at t (every jet symbol, then t) from the coefficients, to the
/// orders the maps use (the extra derivative the identities need is left 0).
fn jet_at(b: &Basis, d: &FlatDerivation, c: &[Vec<f64>], t: f64, psi: &mut [f64], jet: &mut [f64]) {
    let n = b.terms;
    let kmax = d.outputs.iter().map(|o| o.order).max().unwrap_or(0);
    b.eval(t, kmax, psi);
    let mut at = 0;
    for (i, o) in d.outputs.iter().enumerate() {
        for k in 0..o.jet.len() {
            jet[at] = if k <= o.order { (0..n).map(|j| c[i][j] * psi[k * n + j]).sum() } else { 0.0 };
            at += 1;
        }
    }
    jet[at] = t;
}

/// The file's cost on the maps: the running cost in the jet (with its gradient and Hessian
/// in the jet entries the maps use) and the terminal cost at the final jet.
struct CostFn {
    /// Inputs: the used jet entries then t. Outputs: L, ∇L, ∇²L (row-major).
    running: Tape,
    terminal: Tape,
    /// (output, k) of each input.
    entries: Vec<(usize, usize)>,
}

impl CostFn {
    fn new(a: &mut Arena, p: &Ocp, d: &FlatDerivation) -> Result<Self, SolveError> {
        let by = substitution(p, &d.maps);
        let mut at_tf: FxHashMap<Sym, ExprId> = FxHashMap::default();
        for m in &d.maps {
            if let MapTarget::State(j) = m.target {
                at_tf.insert(p.states[j].at_tf, m.expr);
            }
        }
        let env = |s: Sym| d.constants.get(&s).copied();
        for (st, c) in p.states.iter().zip(&p.initial) {
            match c.as_ref().and_then(|c| eval(a, c.value, &env)) {
                Some(v) => {
                    let e = a.num(v);
                    at_tf.insert(st.at_t0, e);
                }
                None if a.depends_on(p.terminal, &[st.at_t0]) => {
                    return Err(err(format!(
                        "the cost uses `{}({})`, which is free: planning takes costs on given initial values only",
                        st.name, p.t0_label
                    )));
                }
                None => {}
            }
        }
        let l = a.subs(p.running, &by);
        let h = a.subs(p.terminal, &at_tf);
        let (entries, syms) = d.used_jet();
        let mut inputs = syms.clone();
        inputs.push(p.time);
        let lo = with_derivatives(a, l, &syms);
        let ho = with_derivatives(a, h, &syms);
        let mut consts = d.constants.clone();
        if let crate::model::FinalTime::Fixed { value, .. } = p.tf {
            consts.insert(p.time, value);
        }
        let running = Tape::compile(a, &inputs, &d.constants, &lo).map_err(tape_err)?;
        let terminal = Tape::compile(a, &inputs, &consts, &ho).map_err(tape_err)?;
        Ok(CostFn { running, terminal, entries })
    }

    /// J, ∂J/∂c and ∂²J/∂c² at the coefficients c (flat, output-major).
    fn eval(
        &self,
        b: &Basis,
        d: &FlatDerivation,
        qt: &[f64],
        qw: &[f64],
        c: &[f64],
    ) -> Option<(f64, Vec<f64>, Vec<f64>)> {
        let n = b.terms;
        let nc = c.len();
        let ne = self.entries.len();
        let kmax = d.outputs.iter().map(|o| o.order).max().unwrap_or(0);
        let mut psi = vec![0.0; (kmax + 1) * n];
        let mut input = vec![0.0; ne + 1];
        let mut regs = vec![0.0; self.running.n_registers().max(self.terminal.n_registers())];
        let mut out = vec![0.0; 1 + ne + ne * ne];
        let (mut j, mut g, mut h) = (0.0, vec![0.0; nc], vec![0.0; nc * nc]);
        let tf = b.t0 + b.duration;
        let points = qt.iter().zip(qw).map(|(&t, &w)| (t, w, false)).chain([(tf, 1.0, true)]);
        for (t, w, last) in points {
            b.eval(t, kmax, &mut psi);
            for (e, &(i, k)) in self.entries.iter().enumerate() {
                input[e] = (0..n).map(|l| c[i * n + l] * psi[k * n + l]).sum();
            }
            input[ne] = t;
            let tape = if last { &self.terminal } else { &self.running };
            tape.eval(&input, &mut regs, &mut out);
            if !out[0].is_finite() {
                return None;
            }
            j += w * out[0];
            chain_gradient(&self.entries, &psi, n, w, &out[1..1 + ne], &mut g);
            chain_hessian(&self.entries, &psi, n, w, &out[1 + ne..], &mut h, nc);
        }
        Some((j, g, h))
    }

    fn value(&self, b: &Basis, d: &FlatDerivation, qt: &[f64], qw: &[f64], c: &[Vec<f64>]) -> Option<f64> {
        let flat: Vec<f64> = c.iter().flatten().copied().collect();
        self.eval(b, d, qt, qw, &flat).map(|r| r.0)
    }
}

/// The chain rule through the jet, ∂z_i^(k)/∂c_(i,l) = ψ_l^(k): `g += w·Σ_e ∂f/∂z_e ψ_e`.
fn chain_gradient(entries: &[(usize, usize)], psi: &[f64], n: usize, w: f64, grad: &[f64], g: &mut [f64]) {
    for (e, &(i, k)) in entries.iter().enumerate() {
        let ge = w * grad[e];
        for l in 0..n {
            g[i * n + l] += ge * psi[k * n + l];
        }
    }
}

/// `h += w·Σ_ef ∂²f/∂z_e∂z_f ψ_e ψ_fᵀ` (c-space, row-major).
fn chain_hessian(
    entries: &[(usize, usize)],
    psi: &[f64],
    n: usize,
    w: f64,
    hess: &[f64],
    h: &mut [f64],
    nc: usize,
) {
    let ne = entries.len();
    for (e, &(i, k)) in entries.iter().enumerate() {
        for (f, &(i2, k2)) in entries.iter().enumerate() {
            let hef = w * hess[e * ne + f];
            if hef == 0.0 {
                continue;
            }
            for l in 0..n {
                let pl = hef * psi[k * n + l];
                for l2 in 0..n {
                    h[(i * n + l) * nc + i2 * n + l2] += pl * psi[k2 * n + l2];
                }
            }
        }
    }
}

/// `e`, its gradient in `syms` and its Hessian (row-major): one tape block.
fn with_derivatives(a: &mut Arena, e: ExprId, syms: &[Sym]) -> Vec<ExprId> {
    let grads: Vec<ExprId> = syms.iter().map(|&s| a.diff(e, s)).collect();
    let mut outs = vec![e];
    outs.extend(grads.iter().copied());
    for &g in &grads {
        for &s in syms {
            outs.push(a.diff(g, s));
        }
    }
    outs
}

fn tape_err(e: TapeError) -> SolveError {
    SolveError::Evaluation(e.symbol)
}

type NewtonResult = Result<(Vec<f64>, usize), (Vec<f64>, usize, String)>;

/// Newton on the free coefficients with the exact Hessian, shifted until positive definite,
/// and a backtracking line search on J.
#[allow(clippy::too_many_arguments)]
fn newton(
    cf: &CostFn,
    b: &Basis,
    d: &FlatDerivation,
    qt: &[f64],
    qw: &[f64],
    cp: &[f64],
    z: &[f64],
    nz: usize,
    start: &[f64],
) -> NewtonResult {
    let nc = cp.len();
    let zm = nalgebra::DMatrix::from_row_slice(nc, nz, z);
    let mut c = start.to_vec();
    let Some(mut cur) = cf.eval(b, d, qt, qw, &c) else {
        return Err((c, 0, "the cost is not finite at the smoothest plan (a map is singular on it)".into()));
    };
    for it in 1..=200 {
        let (j, g, h) = &cur;
        let gv = zm.transpose() * nalgebra::DVector::from_column_slice(g);
        let hm = zm.transpose() * nalgebra::DMatrix::from_row_slice(nc, nc, h) * &zm;
        let scale = hm.diagonal().iter().fold(0.0f64, |m, v| m.max(v.abs())).max(1e-300);
        let mut shift = 0.0;
        let step = loop {
            let mut hs = hm.clone();
            for k in 0..nz {
                hs[(k, k)] += shift;
            }
            if let Some(ch) = nalgebra::Cholesky::new(hs) {
                break -ch.solve(&gv);
            }
            shift = if shift == 0.0 { 1e-10 * scale } else { shift * 10.0 };
            if shift > 1e10 * scale {
                return Err((c, it, "the cost's Hessian could not be made positive definite".into()));
            }
        };
        let slope = gv.dot(&step);
        // Stationary; a minimum only where the Hessian needed no more than a roundoff shift.
        let minimum = shift <= 1e-8 * scale;
        let saddle = || {
            (c.clone(), it, "the cost is stationary where its Hessian is not positive semidefinite (a saddle or a maximum over the free coefficients), not at a minimum".to_string())
        };
        if slope.abs() <= 1e-15 * (1.0 + j.abs()) {
            return if minimum { Ok((c, it)) } else { Err(saddle()) };
        }
        let mut alpha = 1.0;
        let mut accepted = None;
        for _ in 0..40 {
            let mut trial = c.clone();
            for (i, ci) in trial.iter_mut().enumerate() {
                for k in 0..nz {
                    *ci += alpha * zm[(i, k)] * step[k];
                }
            }
            if let Some(r) = cf.eval(b, d, qt, qw, &trial)
                && r.0 <= j + 1e-4 * alpha * slope + 1e-14 * j.abs()
            {
                accepted = Some((trial, r));
                break;
            }
            alpha *= 0.5;
        }
        let Some((trial, r)) = accepted else {
            return Err((c, it, "the line search found no decrease of the cost".into()));
        };
        let done = (j - r.0).abs() <= 1e-15 * (1.0 + j.abs()) && alpha == 1.0;
        if done && !minimum {
            return Err(saddle());
        }
        c = trial;
        cur = r;
        if done {
            return Ok((c, it));
        }
    }
    Err((c, 200, "the cost's minimisation did not converge in 200 Newton iterations".into()))
}

fn tapes(a: &Arena, p: &Ocp, d: &FlatDerivation) -> Result<Tapes, SolveError> {
    let mut jet_in = d.jet_syms();
    jet_in.push(p.time);
    let maps: Vec<ExprId> = d.maps.iter().map(|m| m.expr).collect();
    let maps = Tape::compile(a, &jet_in, &d.constants, &maps).map_err(tape_err)?;
    let sing: Vec<ExprId> = d.singular.iter().map(|s| s.expr).collect();
    let singular = Tape::compile(a, &jet_in, &d.constants, &sing).map_err(tape_err)?;
    let mut xu: Vec<Sym> = p.states.iter().map(|s| s.sym).collect();
    xu.extend(p.controls.iter().map(|c| c.sym));
    xu.push(p.time);
    let dynamics = Tape::compile(a, &xu, &d.constants, &p.dynamics).map_err(tape_err)?;
    let path: Vec<ExprId> = p.path.iter().map(|c| c.expr).collect();
    let path = Tape::compile(a, &xu, &d.constants, &path).map_err(tape_err)?;
    Ok(Tapes { maps, dynamics, singular, path })
}

fn has_bounds(p: &Ocp) -> bool {
    p.states.iter().any(|s| s.bounds.is_some()) || p.controls.iter().any(|c| c.bounds.is_some())
}

/// The plan at `samples` uniform times: the times, states and controls, and the singular
/// set's values.
fn sample(
    basis: &Basis,
    d: &FlatDerivation,
    tapes: &Tapes,
    c: &[Vec<f64>],
    (t0, tf): (f64, f64),
    samples: usize,
    width: usize,
) -> (Vec<f64>, Vec<Vec<f64>>, Vec<Vec<f64>>) {
    let kcols = d.outputs.iter().map(|o| o.order + 2).max().unwrap_or(2);
    let mut psi = vec![0.0; kcols * basis.terms];
    let mut jet = vec![0.0; d.jet_syms().len() + 1];
    let mut regs = vec![0.0; tapes.maps.n_registers().max(tapes.singular.n_registers())];
    let mut sing = vec![0.0; tapes.singular.n_outputs()];
    let (mut ts, mut rows, mut vals) = (Vec::new(), Vec::new(), Vec::new());
    for s in 0..samples {
        let t = t0 + (tf - t0) * s as f64 / (samples - 1) as f64;
        jet_at(basis, d, c, t, &mut psi, &mut jet);
        let mut row = vec![0.0; width];
        tapes.maps.eval(&jet, &mut regs, &mut row);
        tapes.singular.eval(&jet, &mut regs, &mut sing);
        ts.push(t);
        rows.push(row);
        vals.push(sing.clone());
    }
    (ts, rows, vals)
}

/// The plan as an NLP over the null-space coordinates ξ (c = cp + Zξ): the cost (or the
/// smoothness) subject to the bounds and path constraints at the given times.
struct PlanNlp<'a> {
    basis: &'a Basis,
    d: &'a FlatDerivation,
    qt: &'a [f64],
    qw: &'a [f64],
    smooth: &'a [f64],
    cost: Option<&'a CostFn>,
    cp: &'a [f64],
    z: &'a [f64],
    nz: usize,
    /// Inputs: the used jet entries, t. Per constraint: value, gradient, Hessian.
    g: Tape,
    entries: Vec<(usize, usize)>,
    lo: Vec<f64>,
    hi: Vec<f64>,
    times: Vec<f64>,
    /// ψ at each time, (q+1)·N.
    psi: Vec<Vec<f64>>,
}

impl PlanNlp<'_> {
    fn coefficients(&self, xi: &[f64]) -> Vec<f64> {
        let mut c = self.cp.to_vec();
        add_null(&mut c, self.z, xi, self.nz);
        c
    }

    fn nc(&self) -> usize {
        self.cp.len()
    }

    /// Per time, per constraint: value, ∂/∂c (dense, nc) and, with `y`, Σ y ∇²g in c-space.
    fn eval_g(
        &self,
        c: &[f64],
        values: &mut [f64],
        jac_c: Option<&mut [f64]>,
        hess: Option<(&[f64], &mut [f64])>,
    ) {
        let n = self.basis.terms;
        let nc = self.nc();
        let ne = self.entries.len();
        let ng = self.lo.len() / self.times.len().max(1);
        let mut input = vec![0.0; ne + 1];
        let mut regs = vec![0.0; self.g.n_registers()];
        let mut out = vec![0.0; self.g.n_outputs()];
        let mut jac_c = jac_c;
        let mut hess = hess;
        for (k, (&t, psi)) in self.times.iter().zip(&self.psi).enumerate() {
            for (e, &(i, kk)) in self.entries.iter().enumerate() {
                input[e] = (0..n).map(|l| c[i * n + l] * psi[kk * n + l]).sum();
            }
            input[ne] = t;
            self.g.eval(&input, &mut regs, &mut out);
            for j in 0..ng {
                let row = k * ng + j;
                let base = j * (1 + ne + ne * ne);
                values[row] = out[base];
                if let Some(jc) = jac_c.as_deref_mut() {
                    let r = &mut jc[row * nc..(row + 1) * nc];
                    r.fill(0.0);
                    chain_gradient(&self.entries, psi, n, 1.0, &out[base + 1..base + 1 + ne], r);
                }
                if let Some((y, h)) = hess.as_mut()
                    && y[row] != 0.0
                {
                    let block = &out[base + 1 + ne..base + 1 + ne + ne * ne];
                    chain_hessian(&self.entries, psi, n, y[row], block, h, nc);
                }
            }
        }
    }

    /// J, ∂J/∂c, ∂²J/∂c².
    fn objective_c(&self, c: &[f64]) -> Option<(f64, Vec<f64>, Vec<f64>)> {
        match self.cost {
            Some(cf) => cf.eval(self.basis, self.d, self.qt, self.qw, c),
            None => {
                let nc = self.nc();
                let g: Vec<f64> = (0..nc)
                    .map(|i| 2.0 * (0..nc).map(|j| self.smooth[i * nc + j] * c[j]).sum::<f64>())
                    .collect();
                let h: Vec<f64> = self.smooth.iter().map(|v| 2.0 * v).collect();
                Some((quad_form(self.smooth, c, nc), g, h))
            }
        }
    }

    /// Zᵀ v for a c-space vector.
    fn project(&self, v: &[f64]) -> Vec<f64> {
        let nc = self.nc();
        (0..self.nz).map(|k| (0..nc).map(|i| self.z[i * self.nz + k] * v[i]).sum()).collect()
    }
}

impl crate::solver::nlp::Problem for PlanNlp<'_> {
    fn dimensions(&self) -> (usize, usize) {
        (self.nz, self.lo.len())
    }

    fn bounds(&self, x_l: &mut [f64], x_u: &mut [f64], g_l: &mut [f64], g_u: &mut [f64]) {
        x_l.fill(-crate::solver::nlp::INFINITY);
        x_u.fill(crate::solver::nlp::INFINITY);
        g_l.copy_from_slice(&self.lo);
        g_u.copy_from_slice(&self.hi);
    }

    fn objective(&mut self, x: &[f64]) -> f64 {
        let c = self.coefficients(x);
        self.objective_c(&c).map_or(f64::NAN, |r| r.0)
    }

    fn gradient(&mut self, x: &[f64], out: &mut [f64]) {
        let c = self.coefficients(x);
        match self.objective_c(&c) {
            Some((_, g, _)) => out.copy_from_slice(&self.project(&g)),
            None => out.fill(f64::NAN),
        }
    }

    fn constraints(&mut self, x: &[f64], out: &mut [f64]) {
        let c = self.coefficients(x);
        self.eval_g(&c, out, None, None);
    }

    fn jacobian_pattern(&self) -> Vec<(usize, usize)> {
        (0..self.lo.len()).flat_map(|r| (0..self.nz).map(move |k| (r, k))).collect()
    }

    fn jacobian(&mut self, x: &[f64], out: &mut [f64]) {
        let c = self.coefficients(x);
        let (m, nc) = (self.lo.len(), self.nc());
        let mut vals = vec![0.0; m];
        let mut jc = vec![0.0; m * nc];
        self.eval_g(&c, &mut vals, Some(&mut jc), None);
        for r in 0..m {
            let row = self.project(&jc[r * nc..(r + 1) * nc]);
            out[r * self.nz..(r + 1) * self.nz].copy_from_slice(&row);
        }
    }

    fn hessian_pattern(&self) -> Vec<(usize, usize)> {
        (0..self.nz).flat_map(|r| (0..=r).map(move |k| (r, k))).collect()
    }

    fn hessian(&mut self, x: &[f64], sigma: f64, y: &[f64], out: &mut [f64]) {
        let c = self.coefficients(x);
        let nc = self.nc();
        let mut h = match self.objective_c(&c) {
            Some((_, _, h)) => h.iter().map(|v| sigma * v).collect::<Vec<f64>>(),
            None => vec![f64::NAN; nc * nc],
        };
        let mut vals = vec![0.0; self.lo.len()];
        self.eval_g(&c, &mut vals, None, Some((y, &mut h)));
        // Zᵀ H Z, lower triangle.
        let nz = self.nz;
        let mut hz = vec![0.0; nc * nz];
        for i in 0..nc {
            for k in 0..nz {
                hz[i * nz + k] = (0..nc).map(|j| h[i * nc + j] * self.z[j * nz + k]).sum();
            }
        }
        let mut at = 0;
        for r in 0..nz {
            for k in 0..=r {
                out[at] = (0..nc).map(|i| self.z[i * nz + r] * hz[i * nz + k]).sum();
                at += 1;
            }
        }
    }
}

/// The plan with its bounds and path constraints imposed at `times`: the NLP over the free
/// coefficients from `start`.
#[allow(clippy::too_many_arguments)]
fn constrained(
    a: &mut Arena,
    p: &Ocp,
    d: &FlatDerivation,
    basis: &Basis,
    qt: &[f64],
    qw: &[f64],
    smooth: &[f64],
    cost: Option<&CostFn>,
    cp: &[f64],
    z: &[f64],
    nz: usize,
    start: &[f64],
    times: &[f64],
) -> Result<(Vec<f64>, usize), String> {
    let by = substitution(p, &d.maps);
    // Every bound and path constraint as an expression in the jet.
    let mut items: Vec<(ExprId, f64, f64)> = Vec::new();
    for m in &d.maps {
        let bounds = match m.target {
            MapTarget::State(j) => p.states[j].bounds.as_ref(),
            MapTarget::Control(l) => p.controls[l].bounds.as_ref(),
        };
        if let Some(b) = bounds {
            items.push((m.expr, b.lo_value, b.hi_value));
        }
    }
    for c in &p.path {
        let e = a.subs(c.expr, &by);
        items.push((e, c.lo, c.hi));
    }
    let (entries, syms) = d.used_jet();
    let outs: Vec<ExprId> = items.iter().flat_map(|&(e, _, _)| with_derivatives(a, e, &syms)).collect();
    let mut inputs = syms.clone();
    inputs.push(p.time);
    let g = Tape::compile(a, &inputs, &d.constants, &outs)
        .map_err(|e| format!("cannot evaluate `{}`", e.symbol))?;
    let big = |v: f64| if v.is_finite() { v } else { v.signum() * crate::solver::nlp::INFINITY };
    let mut lo = Vec::new();
    let mut hi = Vec::new();
    for _ in times {
        for &(_, l, h) in &items {
            lo.push(big(l));
            hi.push(big(h));
        }
    }
    let kmax = d.outputs.iter().map(|o| o.order).max().unwrap_or(0);
    let psi: Vec<Vec<f64>> = times
        .iter()
        .map(|&t| {
            let mut v = vec![0.0; (kmax + 1) * basis.terms];
            basis.eval(t, kmax, &mut v);
            v
        })
        .collect();
    let mut nlp =
        PlanNlp { basis, d, qt, qw, smooth, cost, cp, z, nz, g, entries, lo, hi, times: times.to_vec(), psi };
    let diff: Vec<f64> = start.iter().zip(cp).map(|(s, c)| s - c).collect();
    let xi0 = nlp.project(&diff);
    let report = crate::solver::nlp::solve(
        &mut nlp,
        &crate::solver::nlp::Start { x: xi0, multipliers: None },
        &crate::solver::nlp::Options::default(),
        &mut (),
    )
    .map_err(|e| format!("the constrained plan could not be set up: {e:?}"))?;
    match report.status {
        crate::solver::nlp::Status::Optimal | crate::solver::nlp::Status::Acceptable => {
            Ok((nlp.coefficients(&report.x), report.iterations))
        }
        s => Err(format!(
            "imposing the bounds and path constraints on the free coefficients ended `{}` after {} iterations of the interior-point solver; more --terms may give the plan room",
            s.name(),
            report.iterations
        )),
    }
}

/// The first sample where a map's denominator, angle or root argument vanishes (or a map
/// is not finite).
fn singular_point(
    a: &Arena,
    d: &FlatDerivation,
    ts: &[f64],
    vals: &[Vec<f64>],
    rows: &[Vec<f64>],
) -> Option<String> {
    for (k, s) in d.singular.iter().enumerate() {
        let largest = vals.iter().fold(0.0f64, |m, v| m.max(v[k].abs()));
        let tol = 1e-9 * (1.0 + largest);
        for (si, v) in vals.iter().enumerate() {
            let bad = match s.kind {
                SingularKind::Denominator | SingularKind::Angle => v[k].abs() <= tol,
                SingularKind::Root => v[k] < -tol,
                SingularKind::Log => v[k] <= 0.0,
            };
            if bad || !v[k].is_finite() {
                let map = d.map_of(s.target).map_or(String::new(), |m| m.name.clone());
                let what = match s.kind {
                    SingularKind::Angle => "both sides of an angle vanish, so",
                    SingularKind::Denominator => "a denominator vanishes, so",
                    SingularKind::Root => "a square root's argument is negative, so",
                    SingularKind::Log => "a logarithm's argument is not positive, so",
                };
                return Some(format!(
                    "at t = {}: {} = {:.3e}: {what} the map of {map} is undefined there (the flat outputs do not determine it: e.g. a vehicle at rest has no heading); give other boundary values (a non-zero speed) or another horizon",
                    ts[si],
                    a.text(s.expr),
                    v[k]
                ));
            }
        }
    }
    rows.iter()
        .zip(ts)
        .find(|(r, _)| r.iter().any(|v| !v.is_finite()))
        .map(|(_, t)| format!("at t = {t}: a map is not finite on the plan"))
}

/// The plan's ends against the file's boundary values: the largest relative miss and a
/// message about it.
fn boundary_miss(a: &Arena, p: &Ocp, d: &FlatDerivation, rows: &[Vec<f64>]) -> (f64, String) {
    let n = p.states.len();
    let mut worst = (0.0f64, String::new());
    for (initial, row) in [(true, &rows[0]), (false, &rows[rows.len() - 1])] {
        let label = end_label(p, initial);
        for (s, v) in given_at(a, p, d, initial) {
            let (idx, name) = match p.states.iter().position(|st| st.sym == s) {
                Some(j) => (j, p.states[j].name.clone()),
                None => match p.controls.iter().position(|c| c.sym == s) {
                    Some(l) => (n + l, p.controls[l].name.clone()),
                    None => continue,
                },
            };
            let got = row[idx];
            let miss = (got - v).abs() / (1.0 + v.abs());
            if miss.is_nan() || miss > worst.0 {
                worst = (
                    if miss.is_finite() { miss } else { f64::INFINITY },
                    format!(
                        "the maps give {name}({label}) = {got:.6} but the file says {v}: the boundary values are on another branch of the maps (e.g. an angle off by π, or a negative speed)"
                    ),
                );
            }
        }
    }
    worst
}

/// The largest violation of a control bound, state bound or path constraint on the plan.
fn violation(a: &Arena, p: &Ocp, tapes: &Tapes, ts: &[f64], rows: &[Vec<f64>]) -> Option<String> {
    let n = p.states.len();
    let tol = 1e-7;
    let mut worst: Option<(f64, String)> = None;
    let mut note = |amount: f64, text: String| {
        if amount > tol && worst.as_ref().is_none_or(|w| amount > w.0) {
            worst = Some((amount, text));
        }
    };
    for (si, row) in rows.iter().enumerate() {
        for (j, st) in p.states.iter().enumerate() {
            if let Some(b) = &st.bounds {
                let v = row[j];
                let amount = (b.lo_value - v).max(v - b.hi_value);
                note(
                    amount / (1.0 + b.lo_value.abs().max(b.hi_value.abs()).min(1e300)),
                    format!(
                        "{} = {v:.6} at t = {} is outside [{}, {}]",
                        st.name, ts[si], b.lo_value, b.hi_value
                    ),
                );
            }
        }
        for (l, c) in p.controls.iter().enumerate() {
            if let Some(b) = &c.bounds {
                let v = row[n + l];
                let amount = (b.lo_value - v).max(v - b.hi_value);
                note(
                    amount / (1.0 + b.lo_value.abs().max(b.hi_value.abs()).min(1e300)),
                    format!(
                        "{} = {v:.6} at t = {} is outside [{}, {}]",
                        c.name, ts[si], b.lo_value, b.hi_value
                    ),
                );
            }
        }
        if !p.path.is_empty() {
            let mut x = row.clone();
            x.push(ts[si]);
            let mut regs = vec![0.0; tapes.path.n_registers()];
            let mut g = vec![0.0; p.path.len()];
            tapes.path.eval(&x, &mut regs, &mut g);
            for (c, &v) in p.path.iter().zip(&g) {
                let amount = (c.lo - v).max(v - c.hi);
                note(amount / (1.0 + v.abs()), format!("`{}` is {v:.6} at t = {}", c.text(a), ts[si]));
            }
        }
    }
    worst.map(|(_, text)| {
        format!("{text}: the boundary values leave no coefficient free to satisfy it (or the solver could not); try more --terms, or `ocp solve` (the direct method)")
    })
}

/// The dynamics with the planned controls: x' = f(x, γ(z̄(t)), t).
struct Replay<'a> {
    tapes: &'a Tapes,
    basis: &'a Basis,
    d: &'a FlatDerivation,
    c: &'a [Vec<f64>],
    names: Vec<String>,
    psi: Vec<f64>,
    jet: Vec<f64>,
    maps: Vec<f64>,
    xu: Vec<f64>,
    regs: Vec<f64>,
    n: usize,
}

impl Rhs for Replay<'_> {
    fn rhs(&mut self, t: f64, x: &[f64], y: &mut [f64]) {
        jet_at(self.basis, self.d, self.c, t, &mut self.psi, &mut self.jet);
        self.tapes.maps.eval(&self.jet, &mut self.regs, &mut self.maps);
        let n = self.n;
        self.xu[..n].copy_from_slice(x);
        let nu = self.maps.len() - n;
        self.xu[n..n + nu].copy_from_slice(&self.maps[n..]);
        self.xu[n + nu] = t;
        self.tapes.dynamics.eval(&self.xu, &mut self.regs, y);
    }

    fn state_name(&self, i: usize) -> String {
        self.names[i].clone()
    }
}

#[allow(clippy::too_many_arguments)]
fn resimulate(
    tapes: &Tapes,
    basis: &Basis,
    d: &FlatDerivation,
    c: &[Vec<f64>],
    x0: &[f64],
    rows: &[Vec<f64>],
    n: usize,
    nu: usize,
) -> f64 {
    let kmax = d.outputs.iter().map(|o| o.order + 1).max().unwrap_or(1);
    let regs = tapes.maps.n_registers().max(tapes.dynamics.n_registers());
    let mut r = Replay {
        tapes,
        basis,
        d,
        c,
        names: d.maps.iter().take(n).map(|m| m.name.clone()).collect(),
        psi: vec![0.0; (kmax + 1) * basis.terms],
        jet: vec![0.0; d.jet_syms().len() + 1],
        maps: vec![0.0; n + nu],
        xu: vec![0.0; n + nu + 1],
        regs: vec![0.0; regs],
        n,
    };
    let scale = rows.iter().flat_map(|r| r[..n].iter()).fold(1.0f64, |m, v| m.max(v.abs()));
    let never = |_: &[f64]| false;
    let settings = Settings { rtol: 1e-10, atol: 1e-12 * scale, max_steps: 200_000, goal: &never };
    let steps = integrate(&mut r, x0, &basis.breakpoints(), &settings);
    let last = rows.last().expect("samples");
    let (Some(&tl), Some(xl)) = (steps.t.last(), steps.x.last()) else { return f64::INFINITY };
    if (tl - (basis.t0 + basis.duration)).abs() > 1e-9 * (1.0 + tl.abs()) {
        return f64::INFINITY;
    }
    xl.iter().zip(&last[..n]).fold(0.0f64, |m, (a, b)| m.max((a - b).abs()))
}

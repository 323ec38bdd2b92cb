//! The starting point of the indirect solve: a uniform mesh with the user's `guess` lines,
//! and where they are silent, states interpolated between their boundary values, zero
//! costates, tf = 1 and zero multipliers.

use crate::derive::{Bvp, Derivation};
use crate::model::{Condition, FinalTime, GuessTarget, Ocp};
use crate::symbolic::{Arena, ExprId, Sym, eval};
use rustc_hash::FxHashMap;

/// The initial mesh and values, as the collocation solver takes them.
pub(crate) struct Start {
    pub s: Vec<f64>,
    /// Node-major: states then costates at each node.
    pub y: Vec<f64>,
    /// Parameters: tf (when free), then the multipliers.
    pub q: Vec<f64>,
    /// The final time guessed (or fixed).
    pub tf: f64,
    /// The algebraic controls at t0, from their `guess` lines (else 0): the first start of
    /// the inner Newton on ∂H/∂u = 0.
    pub algebraic: Vec<f64>,
}

pub(crate) fn start(
    arena: &Arena,
    p: &Ocp,
    d: &Derivation,
    values: &FxHashMap<Sym, f64>,
    nodes: usize,
) -> Start {
    let bvp: &Bvp = &d.bvp;
    let guesses: FxHashMap<&GuessTarget, ExprId> = p.guesses.iter().map(|g| (&g.target, g.expr)).collect();
    let tf_sym = match &p.tf {
        FinalTime::Free { sym, .. } => Some(*sym),
        FinalTime::Fixed { .. } => None,
    };
    let at = |e: ExprId, t: f64, tf: f64| -> f64 {
        let env = |s: Sym| {
            if s == p.time {
                Some(t)
            } else if Some(s) == tf_sym {
                Some(tf)
            } else {
                values.get(&s).copied()
            }
        };
        eval(arena, e, &env).unwrap_or(0.0)
    };
    let tf = match &p.tf {
        FinalTime::Free { .. } => {
            guesses.get(&GuessTarget::FinalTime).map_or(1.0, |&e| at(e, p.t0_value, 1.0))
        }
        FinalTime::Fixed { value, .. } => *value,
    };
    let (a, b) = (bvp.interval_values.0, bvp.interval_values.1.unwrap_or(1.0));
    let nodes = nodes.max(2);
    let s: Vec<f64> = (0..nodes).map(|i| a + (b - a) * i as f64 / (nodes - 1) as f64).collect();
    let physical = |si: f64| if bvp.rescaled { p.t0_value + si * (tf - p.t0_value) } else { si };
    let fixed =
        |c: &Option<Condition>| c.as_ref().and_then(|c| eval(arena, c.value, &|s| values.get(&s).copied()));
    let nx = p.states.len();
    let ends: Vec<(Option<f64>, Option<f64>)> =
        (0..nx).map(|k| (fixed(&p.initial[k]), fixed(&p.final_fixed[k]))).collect();
    let mut y = Vec::with_capacity(nodes * 2 * nx);
    for &si in &s {
        let t = physical(si);
        let frac = (t - p.t0_value) / (tf - p.t0_value);
        for (k, end) in ends.iter().enumerate() {
            let v = match guesses.get(&GuessTarget::State(k)) {
                Some(&e) => at(e, t, tf),
                None => match *end {
                    (Some(x0), Some(x1)) => x0 + frac * (x1 - x0),
                    (Some(x0), None) => x0,
                    (None, Some(x1)) => x1,
                    (None, None) => 0.0,
                },
            };
            y.push(v);
        }
        for k in 0..nx {
            y.push(guesses.get(&GuessTarget::Costate(k)).map_or(0.0, |&e| at(e, t, tf)));
        }
    }
    drift(arena, p, values, &guesses, &s, &physical, tf, &mut y);
    let mut q = Vec::new();
    if tf_sym.is_some() {
        q.push(tf);
    }
    q.extend(std::iter::repeat_n(0.0, d.multipliers.len()));
    let algebraic = (0..p.controls.len())
        .filter(|&k| d.controls[k].law.is_none())
        .map(|k| guesses.get(&GuessTarget::Control(k)).map_or(0.0, |&e| at(e, p.t0_value, tf)))
        .collect();
    Start { s, y, q, tf, algebraic }
}

/// States with an initial value and nothing at the end (and no `guess`) start as the
/// dynamics carry them from x(t0), by explicit Euler on the nodes, with the controls at
/// their guess (else the middle of their bounds, else 0), rather than as a constant: a
/// constant speed 0, say, can make the Newton matrix singular where the speed multiplies
/// the control.
#[allow(clippy::too_many_arguments)]
fn drift(
    arena: &Arena,
    p: &Ocp,
    values: &FxHashMap<Sym, f64>,
    guesses: &FxHashMap<&GuessTarget, ExprId>,
    s: &[f64],
    physical: &dyn Fn(f64) -> f64,
    tf: f64,
    y: &mut [f64],
) {
    let nx = p.states.len();
    let drifting: Vec<usize> = (0..nx)
        .filter(|&k| {
            p.initial[k].is_some()
                && p.final_fixed[k].is_none()
                && !guesses.contains_key(&GuessTarget::State(k))
        })
        .collect();
    if drifting.is_empty() {
        return;
    }
    let tf_sym = match &p.tf {
        FinalTime::Free { sym, .. } => Some(*sym),
        FinalTime::Fixed { .. } => None,
    };
    let row = 2 * nx;
    for i in 0..s.len() - 1 {
        let t = physical(s[i]);
        let dt = physical(s[i + 1]) - t;
        let mut env: FxHashMap<Sym, f64> = values.clone();
        env.insert(p.time, t);
        if let Some(sym) = tf_sym {
            env.insert(sym, tf);
        }
        for (k, st) in p.states.iter().enumerate() {
            env.insert(st.sym, y[i * row + k]);
        }
        for (j, c) in p.controls.iter().enumerate() {
            let u = match guesses.get(&GuessTarget::Control(j)) {
                Some(&e) => eval(arena, e, &|s| env.get(&s).copied()).unwrap_or(0.0),
                None => c.bounds.as_ref().map_or(0.0, |b| 0.5 * (b.lo_value + b.hi_value)),
            };
            env.insert(c.sym, u);
        }
        for &k in &drifting {
            let f = eval(arena, p.dynamics[k], &|s| env.get(&s).copied()).unwrap_or(0.0);
            let next = y[i * row + k] + dt * f;
            y[(i + 1) * row + k] = if next.is_finite() { next } else { y[i * row + k] };
        }
    }
}

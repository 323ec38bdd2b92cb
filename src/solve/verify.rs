//! Independent checks of a solved trajectory: the dynamics re-integrated by diffsol with
//! the solved control, the drift of H for autonomous problems, and the free-time
//! condition.

use super::trajectory::{Clock, NodeValues, Pointwise, Solved};
use crate::derive::BcKind;
use crate::model::{FinalTime, Ocp};
use crate::numeric::{Tape, TapeError};
use crate::solver::{Functions, Solution};
use crate::symbolic::{Arena, Sym};
use rustc_hash::FxHashMap;

#[derive(Clone, Debug)]
pub struct Verification {
    /// Largest difference between the collocation states and an adaptive re-integration of
    /// the dynamics with the solved control, over 16 segments of the horizon, each started
    /// from the collocation state (NaN: it did not finish).
    pub reintegration_miss: f64,
    /// The integrator that did it.
    pub integrator: Option<Integrator>,
    /// Its relative (and absolute) tolerance.
    pub reintegration_rtol: f64,
    /// The largest miss that still verifies the solution (see [`allowed_miss`]).
    pub allowed_miss: f64,
    /// For autonomous problems: max |H(t) - H(t0)| along the solution.
    pub hamiltonian_drift: Option<f64>,
    /// For a free final time: H(tf) + dh/dtf.
    pub free_time_condition: Option<f64>,
}

pub(crate) fn verify(
    solved: &Solved<'_>,
    point: &mut Pointwise,
    nodes: &NodeValues,
    tol: f64,
) -> Verification {
    let Solved { arena, p, d, sol, ref clock, values } = *solved;
    let scale = (0..sol.nodes())
        .flat_map(|i| sol.at(i)[..p.states.len()].iter().copied())
        .fold(0.0f64, |a, v| a.max(v.abs()));
    let allowed_miss = allowed_miss(tol, scale);
    let (reintegration_miss, integrator, reintegration_rtol) = match Dynamics::new(arena, p, values) {
        Ok(mut dynamics) => reintegrated(tol, allowed_miss, |rtol| {
            reintegrate(sol, point, &mut dynamics, clock, p.states.len(), rtol)
        }),
        Err(_) => (f64::NAN, None, f64::NAN),
    };
    let autonomous = !arena.depends_on(d.hamiltonian, &[p.time]);
    let h = &nodes.hamiltonian;
    let hamiltonian_drift = autonomous.then(|| h.iter().map(|v| (v - h[0]).abs()).fold(0.0, f64::max));
    let free_time_condition =
        d.boundary_conditions.iter().position(|b| b.kind == BcKind::FreeTime).map(|j| {
            let fns = &mut point.fns;
            let mut r = vec![0.0; fns.n() + fns.k()];
            fns.bc(sol.at(0), sol.at(sol.nodes() - 1), &sol.q, &mut r, None);
            r[j]
        });
    Verification {
        reintegration_miss,
        integrator,
        reintegration_rtol,
        allowed_miss,
        hamiltonian_drift,
        free_time_condition,
    }
}

/// What an independent re-integration may miss by on a solution computed to `tol`: the
/// collocation error is about `tol` relative to the states' size; two orders of magnitude
/// more leave room for the error control of either method (the largest seen over the
/// examples and checks is 5·tol, Goddard's rocket by the direct method), and anything
/// beyond is a trajectory the dynamics do not produce.
pub(crate) fn allowed_miss(tol: f64, scale: f64) -> f64 {
    relative_allowance(tol) * (1.0 + scale)
}

/// [`allowed_miss`] relative to the states' size: 1e2·tol, at least 1e-6 (the
/// re-integration's own accuracy bounds what can be told apart).
fn relative_allowance(tol: f64) -> f64 {
    (1e2 * tol).max(1e-6)
}

/// The re-integration at the tolerance a solve to `tol` needs, and again at the tightest
/// (1e-10) when the miss is not clearly within `allowed` (more than 1% of it, or NaN): the
/// first run's own error then cannot decide the verdict. The first tolerance is 1e-5 of
/// the allowed miss relative to the states' size, between 1e-10 and 1e-7 (Tsit45 takes
/// about `rtol^(-1/5)` steps: 1e-10 everywhere costs 2.5–4× the steps for nothing).
/// Returns the miss, the integrator and the tolerance of the run reported.
pub(crate) fn reintegrated(
    tol: f64,
    allowed: f64,
    mut run: impl FnMut(f64) -> (f64, Option<Integrator>),
) -> (f64, Option<Integrator>, f64) {
    const TIGHTEST: f64 = 1e-10;
    let rtol = (1e-5 * relative_allowance(tol)).clamp(TIGHTEST, 1e-7);
    let (miss, integrator) = run(rtol);
    if miss <= 1e-2 * allowed || rtol == TIGHTEST {
        return (miss, integrator, rtol);
    }
    let (miss, integrator) = run(TIGHTEST);
    (miss, integrator, TIGHTEST)
}

impl Verification {
    /// Whether the re-integration agrees with the solution.
    pub fn agrees(&self) -> bool {
        self.reintegration_miss <= self.allowed_miss
    }
}

/// The dynamics `f(t, x, u)` with the control as an input (or other expressions of the same
/// inputs).
#[derive(Clone)]
pub(crate) struct Dynamics {
    tape: Tape,
    input: Vec<f64>,
    regs: Vec<f64>,
    out: Vec<f64>,
    nx: usize,
    m: usize,
    tf_free: bool,
}

impl Dynamics {
    pub(crate) fn new(arena: &Arena, p: &Ocp, values: &FxHashMap<Sym, f64>) -> Result<Self, TapeError> {
        Self::of(arena, p, values, &p.dynamics)
    }

    /// Any expressions of (t, x, u[, tf]) evaluated the same way (the linearisation).
    pub(crate) fn of(
        arena: &Arena,
        p: &Ocp,
        values: &FxHashMap<Sym, f64>,
        outputs: &[crate::symbolic::ExprId],
    ) -> Result<Self, TapeError> {
        let mut inputs = vec![p.time];
        inputs.extend(p.states.iter().map(|s| s.sym));
        inputs.extend(p.controls.iter().map(|c| c.sym));
        if let FinalTime::Free { sym, .. } = &p.tf {
            inputs.push(*sym);
        }
        let tape = Tape::compile(arena, &inputs, values, outputs)?;
        Ok(Dynamics {
            regs: vec![0.0; tape.n_registers()],
            out: vec![0.0; tape.n_outputs()],
            input: vec![0.0; inputs.len()],
            tape,
            nx: p.states.len(),
            m: p.controls.len(),
            tf_free: p.tf.is_free(),
        })
    }

    pub(crate) fn eval(&mut self, t: f64, x: &[f64], u: &[f64], tf: f64) -> &[f64] {
        let (nx, m) = (self.nx, self.m);
        self.input[0] = t;
        self.input[1..1 + nx].copy_from_slice(x);
        self.input[1 + nx..1 + nx + m].copy_from_slice(u);
        if self.tf_free {
            self.input[1 + nx + m] = tf;
        }
        self.tape.eval(&self.input, &mut self.regs, &mut self.out);
        &self.out
    }
}

/// How the dynamics were re-integrated.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub enum Integrator {
    /// Tsitouras 5(4), explicit (diffsol).
    Tsit45,
    /// TR-BDF2, L-stable implicit (diffsol), after the explicit method gave up on stiffness.
    TrBdf2,
}

impl Integrator {
    pub fn name(self) -> &'static str {
        match self {
            Integrator::Tsit45 => "Tsit45",
            Integrator::TrBdf2 => "TR-BDF2",
        }
    }
}

/// Explicit steps allowed before the problem is taken as stiff.
const EXPLICIT_STEPS: usize = 20_000;
const IMPLICIT_STEPS: usize = 200_000;

/// Segments of the re-integration: each starts from the collocation state at a mesh node,
/// so that an unstable system does not amplify roundoff over the whole horizon into a miss.
const SEGMENTS: usize = 16;

/// The state equations re-integrated by diffsol on [`SEGMENTS`] pieces of the mesh, each
/// from the collocation state at its start, with the control taken from the collocation
/// solution (its costates at the same time): explicit Tsit45 first, TR-BDF2 if that meets
/// stiffness. Returns the largest miss at a segment's end and the method (the implicit one if
/// any segment needed it), or NaN.
fn reintegrate(
    sol: &Solution,
    point: &mut Pointwise,
    dynamics: &mut Dynamics,
    clock: &Clock,
    nx: usize,
    rtol: f64,
) -> (f64, Option<Integrator>) {
    over_segments(sol.nodes(), |a, b| segment(sol, point, dynamics, clock, nx, rtol, a, b))
}

/// [`SEGMENTS`] pieces of `nodes` mesh nodes, each integrated by `segment(a, b)`: the
/// largest miss and the integrator (the implicit one if any piece needed it), or NaN.
pub(crate) fn over_segments(
    nodes: usize,
    mut segment: impl FnMut(usize, usize) -> (f64, Option<Integrator>),
) -> (f64, Option<Integrator>) {
    let k = SEGMENTS.min(nodes - 1).max(1);
    let pieces = (0..k)
        .map(|j| (j * (nodes - 1) / k, (j + 1) * (nodes - 1) / k))
        .filter(|(a, b)| a != b)
        .map(|(a, b)| segment(a, b));
    worst(pieces)
}

/// The largest of several re-integrations' misses, and the implicit integrator if any of
/// them needed it; NaN (and no integrator) as soon as one did not finish.
pub(crate) fn worst(runs: impl Iterator<Item = (f64, Option<Integrator>)>) -> (f64, Option<Integrator>) {
    let mut worst = 0.0f64;
    let mut used = Integrator::Tsit45;
    for run in runs {
        match run {
            (miss, Some(i)) if miss.is_finite() => {
                worst = worst.max(miss);
                if i == Integrator::TrBdf2 {
                    used = i;
                }
            }
            _ => return (f64::NAN, None),
        }
    }
    (worst, Some(used))
}

/// One segment, from node `a` to node `b`.
#[allow(clippy::too_many_arguments)]
fn segment(
    sol: &Solution,
    point: &mut Pointwise,
    dynamics: &mut Dynamics,
    clock: &Clock,
    nx: usize,
    rtol: f64,
    a: usize,
    b: usize,
) -> (f64, Option<Integrator>) {
    let (s0, s1) = (sol.s[a], sol.s[b]);
    let (t0, t1) = (clock.time(s0), clock.time(s1));
    if t1.partial_cmp(&t0) != Some(std::cmp::Ordering::Greater) || nx == 0 {
        return (f64::NAN, None);
    }
    let scale = (s1 - s0) / (t1 - t0);
    let spline = sol.spline();
    let mut z = vec![0.0; sol.n];
    // The control is the solution's, as a function of time (open loop): on a singular arc a
    // law re-evaluated at the re-integrated state would amplify any difference.
    let mut control = |t: f64, u: &mut [f64]| {
        let si = (s0 + (t - t0) * scale).clamp(s0, s1);
        spline.eval(si, &mut z, None);
        u.copy_from_slice(point.eval(clock, si, &z, &sol.q).controls);
    };
    integrate(dynamics, &sol.at(a)[..nx], (t0, t1), &sol.at(b)[..nx], clock.tf, rtol, &mut control)
}

/// The dynamics under an open-loop control from `x0` over `(t0, t1)`: the largest miss of
/// `end` there, and the integrator that finished (Tsit45, else TR-BDF2), or NaN. `rtol` is
/// also the absolute tolerance.
#[allow(clippy::too_many_arguments)]
pub(crate) fn integrate(
    dynamics: &mut Dynamics,
    x0: &[f64],
    (t0, t1): (f64, f64),
    end: &[f64],
    tf: f64,
    rtol: f64,
    control: &mut dyn FnMut(f64, &mut [f64]),
) -> (f64, Option<Integrator>) {
    use diffsol::{NalgebraLU, NalgebraMat, OdeBuilder, OdeSolverMethod, OdeSolverStopReason, Vector};
    use std::cell::RefCell;
    let nx = x0.len();
    if t1.partial_cmp(&t0) != Some(std::cmp::Ordering::Greater) || nx == 0 {
        return (f64::NAN, None);
    }
    let cell = RefCell::new((dynamics, control, vec![0.0; 0]));
    let f = |x: &[f64], t: f64, y: &mut [f64]| {
        let (dynamics, control, u) = &mut *cell.borrow_mut();
        u.resize(dynamics.m, 0.0);
        control(t, u);
        y.copy_from_slice(dynamics.eval(t, x, u, tf));
    };
    let jv = |x: &[f64], t: f64, v: &[f64], y: &mut [f64]| forward_difference(&f, x, t, v, y);
    let x0 = x0.to_vec();
    let Ok(problem) = OdeBuilder::<NalgebraMat<f64>>::new()
        .t0(t0)
        .h0((t1 - t0) / 100.0)
        .rtol(rtol)
        .atol([rtol])
        .rhs_implicit(|x, _p, t, y| f(x, t, y), |x, _p, t, v, y| jv(x, t, v, y))
        .init(|_p, _t, y| y.copy_from_slice(&x0), nx)
        .build()
    else {
        return (f64::NAN, None);
    };
    let miss = |y: &[f64]| (0..nx).map(|i| (y[i] - end[i]).abs()).fold(0.0, f64::max);
    macro_rules! run {
        ($solver:expr, $limit:expr) => {{
            let mut steps = 0;
            // diffsol stops at 5000 steps by default: ours is the limit.
            $solver.config_mut().maximum_number_timesteps = $limit + 1;
            let mut ok = $solver.set_stop_time(t1).is_ok();
            while ok {
                match $solver.step() {
                    Ok(OdeSolverStopReason::TstopReached) => break,
                    Ok(_) if steps < $limit => steps += 1,
                    _ => ok = false,
                }
            }
            ok.then(|| {
                let y = $solver.state().y;
                miss(&(0..nx).map(|i| y.get_index(i)).collect::<Vec<f64>>())
            })
        }};
    }
    if let Ok(mut s) = problem.tsit45()
        && let Some(m) = run!(s, EXPLICIT_STEPS)
        && m.is_finite()
    {
        return (m, Some(Integrator::Tsit45));
    }
    match problem.tr_bdf2::<NalgebraLU<f64>>() {
        Ok(mut s) => match run!(s, IMPLICIT_STEPS) {
            Some(m) => (m, Some(Integrator::TrBdf2)),
            None => (f64::NAN, None),
        },
        Err(_) => (f64::NAN, None),
    }
}

/// A right-hand side `f(x, t) → y`.
pub(crate) type Rhs<'a> = dyn Fn(&[f64], f64, &mut [f64]) + 'a;

/// J·v by a forward difference: only the implicit method needs it, and only to converge.
pub(crate) fn forward_difference(f: &Rhs<'_>, x: &[f64], t: f64, v: &[f64], y: &mut [f64]) {
    let norm = v.iter().fold(0.0f64, |a, b| a.max(b.abs()));
    if norm == 0.0 {
        y.fill(0.0);
        return;
    }
    let size = x.iter().fold(1.0f64, |a, b| a.max(b.abs()));
    let h = 1e-7 * size / norm;
    let shifted: Vec<f64> = x.iter().zip(v).map(|(a, b)| a + h * b).collect();
    let mut base = vec![0.0; x.len()];
    f(x, t, &mut base);
    f(&shifted, t, y);
    for (yi, bi) in y.iter_mut().zip(&base) {
        *yi = (*yi - bi) / h;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_miss_not_clearly_within_is_measured_again_at_the_tightest_tolerance() {
        // An integration error of 1e6·rtol: at tol 1e-6 (first rtol 1e-9) 1e-3, not clearly
        // within 1e-4, so it runs again at 1e-10 and reports that run.
        let mut runs = Vec::new();
        let mut run = |rtol: f64| {
            runs.push(rtol);
            (1e6 * rtol, Some(Integrator::Tsit45))
        };
        assert_eq!(reintegrated(1e-6, 1e-4, &mut run), (1e-4, Some(Integrator::Tsit45), 1e-10));
        assert_eq!(runs, [1e-9, 1e-10]);
        // Clearly within: one run, at the first tolerance (1e-7 at most, for tol 1e-3).
        runs.clear();
        let mut run = |rtol: f64| {
            runs.push(rtol);
            (rtol, Some(Integrator::Tsit45))
        };
        assert_eq!(reintegrated(1e-3, 1.0, &mut run).2, 1e-7);
        assert_eq!(runs, [1e-7]);
        // A run that did not finish is tried again.
        let mut calls = 0;
        let (miss, _, rtol) = reintegrated(1e-6, 1e-3, |_| {
            calls += 1;
            (f64::NAN, None)
        });
        assert!(miss.is_nan() && rtol == 1e-10 && calls == 2);
    }

    #[test]
    fn a_miss_beyond_the_allowance_does_not_verify() {
        let v = |miss: f64, allowed: f64| Verification {
            reintegration_miss: miss,
            integrator: Some(Integrator::Tsit45),
            reintegration_rtol: 1e-10,
            allowed_miss: allowed,
            hamiltonian_drift: None,
            free_time_condition: None,
        };
        assert!(v(1e-9, allowed_miss(1e-6, 1.0)).agrees());
        // The case: a miss of 1.0 on states of size 1 at tol 1e-6.
        assert!(!v(1.0, allowed_miss(1e-6, 1.0)).agrees());
        // An integration that did not finish verifies nothing.
        assert!(!v(f64::NAN, allowed_miss(1e-6, 1.0)).agrees());
        assert_eq!(allowed_miss(1e-12, 0.0), 1e-6);
    }
}

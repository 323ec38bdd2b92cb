//! One simulated run: a right-hand side integrated by diffsol over a horizon split at
//! breakpoints (where the right-hand side may jump: a held disturbance), with the stop
//! events both simulators share. Tsit45 first; TR-BDF2 from the segment's start when the
//! explicit method gives up (stiffness).

use super::simulate::RunStatus;

/// What the integrator needs to know about a right-hand side.
pub(crate) trait Rhs {
    fn rhs(&mut self, t: f64, x: &[f64], y: &mut [f64]);
    /// The name of state `i`, for messages.
    fn state_name(&self, i: usize) -> String;
    /// A denominator of the dynamics that vanishes at (t, x): its text and value.
    fn vanishing(&mut self, _t: f64, _x: &[f64]) -> Option<(String, f64)> {
        None
    }
    /// Called before segment `k` (between breakpoints k and k+1) starts.
    fn segment(&mut self, _k: usize) {}
}

/// The accepted steps of a run and how it ended.
pub(crate) struct Steps {
    pub t: Vec<f64>,
    pub x: Vec<Vec<f64>>,
    pub status: RunStatus,
    pub message: String,
}

/// Integrator settings: tolerances and when a run counts as at its goal.
pub(crate) struct Settings<'a> {
    pub rtol: f64,
    pub atol: f64,
    pub max_steps: usize,
    /// The run stops (as `Equilibrium`) when this holds.
    pub goal: &'a (dyn Fn(&[f64]) -> bool + Sync),
}

/// Integrates from `x0` at `breaks[0]` to the last breakpoint; a fresh solver per segment.
pub(crate) fn integrate<R: Rhs>(r: &mut R, x0: &[f64], breaks: &[f64], s: &Settings<'_>) -> Steps {
    let n = x0.len();
    let t0 = breaks.first().copied().unwrap_or(0.0);
    let mut out =
        Steps { t: vec![t0], x: vec![x0.to_vec()], status: RunStatus::Ended, message: String::new() };
    let mut f0 = vec![0.0; n];
    r.segment(0);
    r.rhs(t0, x0, &mut f0);
    if let Some(i) = f0.iter().position(|v| !v.is_finite()) {
        out.status = RunStatus::Singular;
        out.message = match r.vanishing(t0, x0) {
            Some((d, v)) => format!("the dynamics divide by `{d}`, which is {v:.3e} at the start"),
            None => format!("the dynamics of `{}` are not finite at the start", r.state_name(i)),
        };
        return out;
    }
    let mut total = 0;
    for k in 0..breaks.len().saturating_sub(1) {
        r.segment(k);
        let (a, b) = (breaks[k], breaks[k + 1]);
        let start = out.x.last().cloned().unwrap_or_else(|| x0.to_vec());
        let (status, message) = segment(r, &start, (a, b), s, &mut out, &mut total, x0);
        if status != RunStatus::Ended || k + 2 == breaks.len() {
            out.status = status;
            out.message = message;
            break;
        }
    }
    if breaks.len() < 2 {
        out.message = format!("reached t = {t0}");
    }
    out
}

/// One segment: its steps appended to `out`; how it ended.
fn segment<R: Rhs>(
    r: &mut R,
    x0: &[f64],
    (t0, t1): (f64, f64),
    s: &Settings<'_>,
    out: &mut Steps,
    total: &mut usize,
    run_start: &[f64],
) -> (RunStatus, String) {
    use diffsol::{NalgebraLU, NalgebraMat, OdeBuilder, OdeSolverMethod, OdeSolverStopReason, Vector};
    use std::cell::RefCell;
    let n = x0.len();
    let cell = RefCell::new(&mut *r);
    let f = |x: &[f64], t: f64, y: &mut [f64]| cell.borrow_mut().rhs(t, x, y);
    let jv = |x: &[f64], t: f64, v: &[f64], y: &mut [f64]| super::verify::forward_difference(&f, x, t, v, y);
    let Ok(problem) = OdeBuilder::<NalgebraMat<f64>>::new()
        .t0(t0)
        .h0(((t1 - t0) * 1e-4).max(1e-10))
        .rtol(s.rtol)
        .atol([s.atol])
        .rhs_implicit(|x, _p, t, y| f(x, t, y), |x, _p, t, v, y| jv(x, t, v, y))
        .init(|_p, _t, y| y.copy_from_slice(x0), n)
        .build()
    else {
        return (RunStatus::Failed, "the integrator could not be set up".into());
    };
    let kept = out.t.len();
    // Steps until the end, the goal or trouble.
    macro_rules! steps {
        ($solver:expr) => {{
            let mut status = None;
            $solver.config_mut().maximum_number_timesteps = s.max_steps;
            if $solver.set_stop_time(t1).is_err() {
                status = Some((RunStatus::Failed, "the stop time was refused".to_string()));
            }
            while status.is_none() {
                let step = $solver.step();
                let st = $solver.state();
                let t = st.t;
                let x: Vec<f64> = (0..n).map(|i| st.y.get_index(i)).collect();
                match step {
                    Ok(reason) => {
                        if let Some(i) = x.iter().position(|v| !v.is_finite()) {
                            let name = cell.borrow().state_name(i);
                            status = Some((RunStatus::NonFinite, format!("`{name}` is not finite at t = {t}")));
                            break;
                        }
                        out.t.push(t);
                        out.x.push(x.clone());
                        *total += 1;
                        if (s.goal)(&x) {
                            status = Some((RunStatus::Equilibrium, format!("at the goal at t = {t:.6}")));
                        } else if matches!(reason, OdeSolverStopReason::TstopReached) {
                            status = Some((RunStatus::Ended, format!("reached t = {t}")));
                        } else if *total > s.max_steps {
                            status = Some((RunStatus::Failed, format!("more than {} steps by t = {t}", s.max_steps)));
                        }
                    }
                    Err(e) => {
                        let mut y = vec![0.0; n];
                        f(&x, t, &mut y);
                        let vanishing = cell.borrow_mut().vanishing(t, &x);
                        let size = x.iter().fold(0.0f64, |a, v| a.max(v.abs()));
                        let start = run_start.iter().fold(1.0f64, |a, v| a.max(v.abs()));
                        status = Some(if size > 1e6 * start {
                            let (i, v) = x.iter().enumerate().max_by(|a, b| a.1.abs().total_cmp(&b.1.abs())).map(|(i, v)| (i, *v)).unwrap_or((0, size));
                            let name = cell.borrow().state_name(i);
                            (RunStatus::NonFinite, format!("the state grows without bound: `{name}` = {v:.3e} at t = {t} (it diverges)"))
                        } else if let Some((d, v)) = vanishing {
                            (RunStatus::Singular, format!("the dynamics divide by `{d}`, which is {v:.3e} at t = {t}: a singularity"))
                        } else if let Some(i) = y.iter().position(|v| !v.is_finite()) {
                            let name = cell.borrow().state_name(i);
                            (RunStatus::Singular, format!("the dynamics of `{name}` are not finite at t = {t}"))
                        } else {
                            (RunStatus::Failed, format!("the integrator stopped at t = {t}: {e}"))
                        });
                    }
                }
            }
            status.unwrap_or((RunStatus::Failed, String::new()))
        }};
    }
    let before = *total;
    let (mut status, mut message) = match problem.tsit45() {
        Ok(mut solver) => steps!(solver),
        Err(e) => (RunStatus::Failed, format!("{e}")),
    };
    if status == RunStatus::Failed {
        // Again with the implicit method, from the segment's start.
        out.t.truncate(kept);
        out.x.truncate(kept);
        *total = before;
        if let Ok(mut solver) = problem.tr_bdf2::<NalgebraLU<f64>>() {
            (status, message) = steps!(solver);
        }
    }
    (status, message)
}

/// `k + 1` evenly spaced times from `a` to `b`, or just the ends.
pub(crate) fn breakpoints(a: f64, b: f64, period: Option<f64>) -> Vec<f64> {
    let k = period.filter(|p| *p > 0.0).map_or(1, |p| ((b - a) / p).ceil().clamp(1.0, 1e7) as usize);
    (0..=k).map(|j| if j == k { b } else { a + (b - a) * j as f64 / k as f64 }).collect()
}

/// `samples` uniform times over the steps' span with the states linear between steps; every
/// step when `samples` < 2.
pub(crate) fn resample(t: &[f64], x: &[Vec<f64>], samples: usize) -> (Vec<f64>, Vec<Vec<f64>>) {
    if samples < 2 || t.len() < 2 {
        return (t.to_vec(), x.to_vec());
    }
    let n = x[0].len();
    let (a, b) = (t[0], t[t.len() - 1]);
    let mut ts = Vec::with_capacity(samples);
    let mut xs = Vec::with_capacity(samples);
    let mut k = 0;
    for j in 0..samples {
        let s = a + (b - a) * j as f64 / (samples - 1) as f64;
        while k + 2 < t.len() && t[k + 1] < s {
            k += 1;
        }
        let (ta, tb) = (t[k], t[k + 1]);
        let w = if tb > ta { ((s - ta) / (tb - ta)).clamp(0.0, 1.0) } else { 0.0 };
        xs.push((0..n).map(|i| x[k][i] + w * (x[k + 1][i] - x[k][i])).collect());
        ts.push(s);
    }
    (ts, xs)
}

/// The cubic Hermite basis at s ∈ [0, 1]: the weights of y0, h·y0', y1, h·y1'.
pub(crate) fn hermite_weights(s: f64) -> [f64; 4] {
    let (s2, s3) = (s * s, s * s * s);
    [2.0 * s3 - 3.0 * s2 + 1.0, s3 - 2.0 * s2 + s, -2.0 * s3 + 3.0 * s2, s3 - s2]
}

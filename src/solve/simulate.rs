//! The closed-loop simulator (`ocp simulate`): the closed-loop dynamics integrated by diffsol
//! from each initial condition (Tsit45, TR-BDF2 when that meets stiffness), with stop
//! events; the Lyapunov candidate checked along every run and at seeded samples of a box.
//! Runs go in parallel (rayon): each builds its own evaluators.

use super::OptionError;
use super::SolveError;
use super::integrate::{Rhs, Settings, integrate, resample};
use crate::closed_loop::Proof;
use crate::numeric::Tape;
use crate::pipeline::CompiledClosedLoop;
use crate::symbolic::{ExprId, Sym, eval};
use rand::{Rng, SeedableRng, rngs::StdRng};
use rayon::prelude::*;

/// What `ocp simulate` was asked for. Defaults: the file's initial conditions and interval,
/// rtol 1e-8, atol 1e-10, the equilibrium reached at 1e-6, 1000 Lyapunov samples, seed 0.
#[derive(Clone, Debug)]
pub struct SimulateOptions {
    pub until: Option<f64>,
    /// Each `--from "x=1, y=0"`: the listed states replace the file's initial values.
    pub from: Vec<Vec<(String, f64)>>,
    /// `--random N`: N initial conditions drawn uniformly from the box.
    pub random: usize,
    /// `--grid K`: K evenly spaced values of every state across the box (Kⁿ runs).
    pub grid: usize,
    pub seed: u64,
    pub rtol: f64,
    pub atol: f64,
    /// A run stops when every state is within this of the equilibrium.
    pub goal_tol: f64,
    pub lyapunov_samples: usize,
    /// Points written per run (uniform in time); 0: every integrator step.
    pub samples: usize,
    /// Keep each run's trajectory (for `--out` and `--plot`); without it a run keeps its
    /// start, end and Lyapunov figures only, so a million runs fit in memory.
    pub trajectories: bool,
    /// Tracking (files with a cost): how the plant follows the nominal (default: the file's
    /// `nominal(...)` laws if it has them, else TVLQR).
    pub track: Option<super::track::TrackMode>,
    /// TVLQR weights by name, on the diagonal (`--q`, `--r`, `--qf`).
    pub q: Vec<(String, f64)>,
    pub r: Vec<(String, f64)>,
    pub qf: Vec<(String, f64)>,
    /// Constants of the simulated plant that differ from the model's (`--plant`).
    pub plant: Vec<(String, f64)>,
    /// σ of the disturbance added to every state derivative, held over `noise_period`
    /// (default: a hundredth of the horizon).
    pub noise: f64,
    pub noise_period: Option<f64>,
    /// Disturbance streams per start (`--runs`).
    pub runs: usize,
    /// How the nominal is solved.
    pub solve: super::SolveOptions,
}

impl Default for SimulateOptions {
    fn default() -> Self {
        SimulateOptions {
            until: None,
            from: Vec::new(),
            random: 0,
            grid: 0,
            seed: 0,
            rtol: 1e-8,
            atol: 1e-10,
            goal_tol: 1e-6,
            lyapunov_samples: 1000,
            samples: 201,
            trajectories: true,
            track: None,
            q: Vec::new(),
            r: Vec::new(),
            qf: Vec::new(),
            plant: Vec::new(),
            noise: 0.0,
            noise_period: None,
            runs: 1,
            solve: super::SolveOptions::default(),
        }
    }
}

/// `"x=1, y=0.5"` → pairs (names checked against the states by [`simulate`]).
pub fn parse_assignments(s: &str) -> Result<Vec<(String, f64)>, OptionError> {
    s.split(',')
        .filter(|p| !p.trim().is_empty())
        .map(|p| {
            let (name, value) = p
                .split_once('=')
                .ok_or_else(|| OptionError(format!("expected `name=value` in `{}`", p.trim())))?;
            let v: f64 = value.trim().parse().map_err(|_| {
                OptionError(format!("`{}` is not a number (in `{}`)", value.trim(), p.trim()))
            })?;
            if !v.is_finite() {
                return Err(OptionError(format!("`{}` is not finite", p.trim())));
            }
            Ok((name.trim().to_string(), v))
        })
        .collect()
}

/// How one run ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RunStatus {
    /// Every state within the goal tolerance of the equilibrium.
    Equilibrium,
    /// The end of the interval.
    Ended,
    /// The right-hand side is not finite at a finite state (a division by a state at 0).
    Singular,
    /// The state itself overflowed.
    NonFinite,
    /// The integrator could not continue (step size underflow, too many steps).
    Failed,
}

impl RunStatus {
    pub fn name(self) -> &'static str {
        match self {
            RunStatus::Equilibrium => "equilibrium",
            RunStatus::Ended => "ended",
            RunStatus::Singular => "singular",
            RunStatus::NonFinite => "non_finite",
            RunStatus::Failed => "failed",
        }
    }

    pub fn finished(self) -> bool {
        matches!(self, RunStatus::Equilibrium | RunStatus::Ended)
    }
}

#[derive(Clone, Debug)]
pub struct Run {
    pub from: Vec<f64>,
    pub status: RunStatus,
    pub message: String,
    pub final_time: f64,
    pub final_state: Vec<f64>,
    pub t: Vec<f64>,
    /// One row per time: states, controls, then V (with a candidate).
    pub rows: Vec<Vec<f64>>,
    /// The largest V' along the run, and whether V never rose by more than roundoff.
    pub lyapunov_max_derivative: Option<f64>,
    /// Where along the run V' was largest.
    pub lyapunov_worst: Option<Vec<f64>>,
    pub lyapunov_decreasing: Option<bool>,
    /// V' ≤ 1e-9·(1 + |V|) at every step of the run.
    pub lyapunov_holds: Option<bool>,
    /// Tracking: the deviation from the nominal.
    pub tracking: Option<super::track::Deviation>,
    /// Tracking: the open loop from the same start, under the same plant and disturbance.
    pub open_loop: Option<Box<Run>>,
    /// Tracking with noise: the run's disturbance stream.
    pub stream: Option<usize>,
}

impl Run {
    /// A run that has not moved from `x0` yet.
    pub(crate) fn started(x0: &[f64]) -> Self {
        Run {
            from: x0.to_vec(),
            status: RunStatus::Failed,
            message: String::new(),
            final_time: 0.0,
            final_state: x0.to_vec(),
            t: Vec::new(),
            rows: Vec::new(),
            lyapunov_max_derivative: None,
            lyapunov_worst: None,
            lyapunov_decreasing: None,
            lyapunov_holds: None,
            tracking: None,
            open_loop: None,
            stream: None,
        }
    }
}

#[derive(Clone, Debug)]
pub struct LyapunovCheck {
    pub derivative: String,
    pub proved: bool,
    /// Terms of V' that are ≤ 0 (proved) or could not be shown to be.
    pub terms: Vec<String>,
    pub certified: bool,
    pub max_derivative: f64,
    pub worst_point: Vec<f64>,
    pub samples: usize,
    /// Per state, the sampled interval.
    pub bounds: Vec<(f64, f64)>,
    /// V > 0 at every sample away from the equilibrium.
    pub positive: bool,
}

#[derive(Clone, Debug, PartialEq, Eq)]
pub enum SimulationStatus {
    /// Every run finished (at the equilibrium or the end of the interval), and the Lyapunov
    /// candidate, if any, was certified.
    Simulated,
    /// Every run finished, but a sample or a run violated V' ≤ 0 (or V > 0).
    LyapunovNotCertified,
    /// Some run stopped early (singular, non-finite, integrator failure).
    RunFailed,
    /// Tracking: every tracked run reached the end of the horizon.
    Tracked,
    /// Tracking: the problem's solve (the nominal) did not succeed; nothing was simulated.
    NominalFailed,
    /// Tracking: the TVLQR design failed (the Riccati integration, or P lost P ⪰ 0).
    DesignFailed,
}

impl SimulationStatus {
    pub fn name(&self) -> &'static str {
        match self {
            SimulationStatus::Simulated => "simulated",
            SimulationStatus::LyapunovNotCertified => "lyapunov_not_certified",
            SimulationStatus::RunFailed => "run_failed",
            SimulationStatus::Tracked => "tracked",
            SimulationStatus::NominalFailed => "nominal_failed",
            SimulationStatus::DesignFailed => "design_failed",
        }
    }

    pub fn succeeded(&self) -> bool {
        matches!(self, SimulationStatus::Simulated | SimulationStatus::Tracked)
    }
}

#[derive(Clone, Debug)]
pub struct Simulation {
    pub status: SimulationStatus,
    pub state_names: Vec<String>,
    pub control_names: Vec<String>,
    pub equilibrium: Option<Vec<f64>>,
    pub runs: Vec<Run>,
    pub lyapunov: Option<LyapunovCheck>,
    pub seconds: f64,
    /// Tracking: the nominal, the design, the plant and the disturbance.
    pub tracking: Option<super::track::TrackingSummary>,
}

/// The closed loop's tapes with their scratch: one per thread.
#[derive(Clone)]
struct Evaluator {
    dynamics: Tape,
    laws: Tape,
    /// The closed loop's denominators, and their texts.
    denominators: Tape,
    denominator_texts: Vec<String>,
    names: Vec<String>,
    v: Option<(Tape, Tape)>,
    input: Vec<f64>,
    regs: Vec<f64>,
    out: Vec<f64>,
}

impl Evaluator {
    fn new(c: &CompiledClosedLoop) -> Result<Self, SolveError> {
        let (a, p, d) = (&c.arena, &c.problem, &c.derivation);
        let mut inputs: Vec<Sym> = vec![p.time];
        inputs.extend(p.states.iter().map(|s| s.sym));
        let dynamics = Tape::compile(a, &inputs, &d.constants, &d.dynamics_evaluable)?;
        let laws = Tape::compile(a, &inputs, &d.constants, &d.laws_evaluable)?;
        let denominators = Tape::compile(a, &inputs, &d.constants, &d.denominators)?;
        let denominator_texts = d.denominators.iter().map(|&e| a.text(e)).collect();
        let v = match &d.lyapunov {
            Some(l) => {
                let vt = Tape::compile(a, &inputs, &d.constants, &[l.candidate])?;
                let dt = Tape::compile(a, &inputs, &d.constants, &[l.derivative_evaluable])?;
                Some((vt, dt))
            }
            None => None,
        };
        let regs = [
            Some(&dynamics),
            Some(&laws),
            Some(&denominators),
            v.as_ref().map(|x| &x.0),
            v.as_ref().map(|x| &x.1),
        ]
        .iter()
        .flatten()
        .map(|t| t.n_registers())
        .max()
        .unwrap_or(0);
        Ok(Evaluator {
            dynamics,
            laws,
            denominators,
            denominator_texts,
            names: p.states.iter().map(|s| s.name.clone()).collect(),
            v,
            input: vec![0.0; inputs.len()],
            regs: vec![0.0; regs],
            out: vec![0.0; p.states.len().max(p.controls.len()).max(d.denominators.len()).max(1)],
        })
    }

    fn set(&mut self, t: f64, x: &[f64]) {
        self.input[0] = t;
        self.input[1..].copy_from_slice(x);
    }

    fn rhs(&mut self, t: f64, x: &[f64], y: &mut [f64]) {
        self.set(t, x);
        self.dynamics.eval(&self.input, &mut self.regs, y);
    }

    fn controls(&mut self, t: f64, x: &[f64], u: &mut [f64]) {
        self.set(t, x);
        self.laws.eval(&self.input, &mut self.regs, u);
    }

    /// The denominator of the dynamics nearest 0 at (t, x), when it is within 1e-6 of it:
    /// its text and value.
    fn vanishing_denominator(&mut self, t: f64, x: &[f64]) -> Option<(String, f64)> {
        let k = self.denominator_texts.len();
        if k == 0 {
            return None;
        }
        self.set(t, x);
        self.denominators.eval(&self.input, &mut self.regs, &mut self.out[..k]);
        let (i, v) = self.out[..k]
            .iter()
            .enumerate()
            .min_by(|a, b| a.1.abs().total_cmp(&b.1.abs()))
            .map(|(i, v)| (i, *v))?;
        (v.abs() <= 1e-6).then(|| (self.denominator_texts[i].clone(), v))
    }

    /// (V, V') at (t, x).
    fn lyapunov(&mut self, t: f64, x: &[f64]) -> Option<(f64, f64)> {
        self.set(t, x);
        let (vt, dt) = self.v.as_ref()?;
        vt.eval(&self.input, &mut self.regs, &mut self.out[..1]);
        let v = self.out[0];
        dt.eval(&self.input, &mut self.regs, &mut self.out[..1]);
        Some((v, self.out[0]))
    }
}

impl Rhs for Evaluator {
    fn rhs(&mut self, t: f64, x: &[f64], y: &mut [f64]) {
        Evaluator::rhs(self, t, x, y);
    }

    fn state_name(&self, i: usize) -> String {
        self.names[i].clone()
    }

    fn vanishing(&mut self, t: f64, x: &[f64]) -> Option<(String, f64)> {
        self.vanishing_denominator(t, x)
    }
}

/// V' counts as ≤ 0 up to this, relative to 1 + |V| (V' vanishes on a whole set, e.g.
/// ρ = α = 0, where roundoff gives either sign).
const DERIVATIVE_TOLERANCE: f64 = 1e-9;

/// Most runs a `--grid` may ask for.
const MAX_GRID: usize = 1_000_000;

/// One start per `--from`: `base` with the states each names replaced.
pub(crate) fn starts_from(
    base: &[f64],
    names: &[String],
    from: &[Vec<(String, f64)>],
) -> Result<Vec<Vec<f64>>, SolveError> {
    from.iter()
        .map(|assignment| {
            let mut x = base.to_vec();
            for (name, v) in assignment {
                let Some(k) = names.iter().position(|s| s == name) else {
                    return Err(SolveError::Option(format!(
                        "--from: `{name}` is not a state (the states are {})",
                        names.join(", ")
                    )));
                };
                x[k] = *v;
            }
            Ok(x)
        })
        .collect()
}

/// [`simulate_with`] without progress reports.
pub fn simulate(c: &CompiledClosedLoop, opts: &SimulateOptions) -> Result<Simulation, SolveError> {
    simulate_with(c, opts, &|_, _| {})
}

/// Simulates every run; `progress(done, total)` is called (from the worker threads) as runs
/// finish, for the shell's progress bar.
pub fn simulate_with(
    c: &CompiledClosedLoop,
    opts: &SimulateOptions,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<Simulation, SolveError> {
    let start = std::time::Instant::now();
    let (a, p) = (&c.arena, &c.problem);
    let values = &c.derivation.constants;
    let n = p.states.len();
    let names: Vec<String> = p.states.iter().map(|s| s.name.clone()).collect();
    let file_start: Vec<f64> = p
        .initial
        .iter()
        .map(|c| eval(a, c.value, &|s| values.get(&s).copied()).unwrap_or(f64::NAN))
        .collect();
    let mut starts = starts_from(&file_start, &names, &opts.from)?;
    if starts.is_empty() && opts.random == 0 && opts.grid == 0 {
        starts.push(file_start.clone());
    }
    let mut ev = Evaluator::new(c)?;
    let equilibrium = {
        let zero = vec![0.0; n];
        let mut f = vec![0.0; n];
        ev.rhs(p.t0, &zero, &mut f);
        f.iter().all(|v| v.abs() <= 1e-12).then_some(zero)
    };
    // The box: each state within ± max(1, its largest |initial value|) of the origin (the
    // equilibrium, or the singular point of a polar chart, ρ = 0, where the closed loop is
    // not defined).
    // A state's declared bounds (`state rho in [0, 10]`) cut the box: they describe the
    // domain of the chart.
    let centre = vec![0.0; n];
    let bounds: Vec<(f64, f64)> = (0..n)
        .map(|i| {
            let r = starts.iter().chain([&file_start]).fold(1.0f64, |m, x| m.max((x[i] - centre[i]).abs()));
            let (lo, hi) = p.states[i]
                .bounds
                .as_ref()
                .map_or((f64::NEG_INFINITY, f64::INFINITY), |b| (b.lo_value, b.hi_value));
            let (a, b) = ((centre[i] - r).max(lo), (centre[i] + r).min(hi));
            if a < b { (a, b) } else { (lo.max(-r), hi.min(r).max(lo.max(-r))) }
        })
        .collect();
    if opts.grid > 0 {
        let k = opts.grid;
        let total = (k as f64).powi(n as i32);
        if k < 2 || total > MAX_GRID as f64 {
            return Err(SolveError::Option(format!(
                "--grid needs at least 2 points per state and at most {MAX_GRID} runs in all ({k}^{n} asked)"
            )));
        }
        for index in 0..total as usize {
            let mut rest = index;
            let x: Vec<f64> = bounds
                .iter()
                .map(|&(lo, hi)| {
                    let j = rest % k;
                    rest /= k;
                    lo + (hi - lo) * j as f64 / (k - 1) as f64
                })
                .collect();
            starts.push(x);
        }
    }
    let mut rng = StdRng::seed_from_u64(opts.seed);
    for _ in 0..opts.random {
        starts.push(bounds.iter().map(|&(lo, hi)| rng.random_range(lo..=hi)).collect());
    }
    let tf = opts.until.unwrap_or(p.tf);
    if tf.partial_cmp(&p.t0) != Some(std::cmp::Ordering::Greater) {
        return Err(SolveError::Option(format!("--until must be after t0 = {}", p.t0)));
    }
    let done = std::sync::atomic::AtomicUsize::new(0);
    let total = starts.len();
    let runs: Vec<Run> = starts
        .par_iter()
        .map_init(
            || ev.clone(),
            |ev, x0| {
                let r = run(ev, x0, (p.t0, tf), equilibrium.as_deref(), opts, p.controls.len());
                progress(done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1, total);
                r
            },
        )
        .collect();
    let lyapunov = c.derivation.lyapunov.as_ref().map(|l| {
        let (proved, terms) = match &l.proof {
            Proof::Proved { terms } => (true, terms),
            Proof::NotProved { open } => (false, open),
        };
        let terms: Vec<String> = terms.iter().map(|&t: &ExprId| a.text(t)).collect();
        let mut worst = (f64::NEG_INFINITY, vec![0.0; n]);
        let mut positive = true;
        for _ in 0..opts.lyapunov_samples {
            let x: Vec<f64> = bounds.iter().map(|&(lo, hi)| rng.random_range(lo..=hi)).collect();
            let Some((v, dv)) = ev.lyapunov(p.t0, &x) else { continue };
            let away = (0..n).any(|i| (x[i] - centre[i]).abs() > opts.goal_tol);
            if away && v.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater) {
                positive = false;
            }
            let excess = if dv.is_nan() { f64::INFINITY } else { dv / (1.0 + v.abs()) };
            if excess > worst.0 {
                worst = (excess, x.clone());
            }
        }
        // The value at the worst point, not the relative excess.
        let max_sampled = ev.lyapunov(p.t0, &worst.1).map_or(f64::NAN, |(_, dv)| dv);
        let along = runs.iter().filter_map(|r| r.lyapunov_max_derivative).fold(f64::NEG_INFINITY, f64::max);
        let runs_ok =
            runs.iter().all(|r| r.lyapunov_decreasing != Some(false) && r.lyapunov_holds != Some(false));
        let (max_derivative, worst_point) = if along > max_sampled {
            let r = runs
                .iter()
                .max_by(|a, b| {
                    let key = |r: &Run| r.lyapunov_max_derivative.unwrap_or(f64::NEG_INFINITY);
                    key(a).total_cmp(&key(b))
                })
                .and_then(|r| r.lyapunov_worst.clone())
                .unwrap_or_else(|| worst.1.clone());
            (along, r)
        } else {
            (max_sampled, worst.1.clone())
        };
        let certified = worst.0 <= DERIVATIVE_TOLERANCE && positive && runs_ok;
        LyapunovCheck {
            derivative: a.text(l.derivative),
            proved,
            terms,
            certified,
            max_derivative,
            worst_point,
            samples: opts.lyapunov_samples,
            bounds: bounds.clone(),
            positive,
        }
    });
    let status = if !runs.iter().all(|r| r.status.finished()) {
        SimulationStatus::RunFailed
    } else if lyapunov.as_ref().is_some_and(|l| !l.certified) {
        SimulationStatus::LyapunovNotCertified
    } else {
        SimulationStatus::Simulated
    };
    Ok(Simulation {
        status,
        state_names: names,
        control_names: p.controls.iter().map(|c| c.name.clone()).collect(),
        equilibrium,
        runs,
        lyapunov,
        seconds: start.elapsed().as_secs_f64(),
        tracking: None,
    })
}

const MAX_STEPS: usize = 1_000_000;

/// One run from `x0`.
fn run(
    ev: &mut Evaluator,
    x0: &[f64],
    (t0, t1): (f64, f64),
    equilibrium: Option<&[f64]>,
    opts: &SimulateOptions,
    m: usize,
) -> Run {
    let mut out = Run::started(x0);
    let near =
        |x: &[f64]| equilibrium.is_some_and(|e| x.iter().zip(e).all(|(a, b)| (a - b).abs() <= opts.goal_tol));
    let settings = Settings { rtol: opts.rtol, atol: opts.atol, max_steps: MAX_STEPS, goal: &near };
    let steps = integrate(ev, x0, &[t0, t1], &settings);
    let (t_steps, x_steps) = (steps.t, steps.x);
    out.status = steps.status;
    out.message = match steps.status {
        RunStatus::Equilibrium => format!(
            "within {:e} of the equilibrium at t = {:.6}",
            opts.goal_tol,
            t_steps.last().copied().unwrap_or(t0)
        ),
        _ => steps.message,
    };
    out.final_time = *t_steps.last().unwrap_or(&t0);
    out.final_state = x_steps.last().cloned().unwrap_or_else(|| x0.to_vec());
    let mut u = vec![0.0; m];
    let mut max_dv = f64::NEG_INFINITY;
    let mut worst = x0.to_vec();
    let mut decreasing = true;
    let mut holds = true;
    let mut prev: Option<f64> = None;
    // V along the integrator's own steps (not the interpolation).
    for (t, x) in t_steps.iter().zip(&x_steps) {
        if let Some((v, dv)) = ev.lyapunov(*t, x) {
            if dv > max_dv {
                max_dv = dv;
                worst = x.clone();
            }
            if dv.is_nan() || dv > DERIVATIVE_TOLERANCE * (1.0 + v.abs()) {
                holds = false;
            }
            if let Some(pv) = prev
                && v > pv + 1e-9 * pv.abs().max(1.0)
            {
                decreasing = false;
            }
            prev = Some(v);
        }
    }
    if prev.is_some() {
        out.lyapunov_max_derivative = Some(max_dv);
        out.lyapunov_worst = Some(worst);
        out.lyapunov_decreasing = Some(decreasing);
        out.lyapunov_holds = Some(holds);
    }
    if !opts.trajectories {
        return out;
    }
    // The written trajectory: every step, or `samples` uniform times (linear between steps).
    let (ts, xs) = resample(&t_steps, &x_steps, opts.samples);
    for (t, x) in ts.iter().zip(&xs) {
        ev.controls(*t, x, &mut u);
        let mut row: Vec<f64> = x.iter().chain(&u).copied().collect();
        if let Some((v, _)) = ev.lyapunov(*t, x) {
            row.push(v);
        }
        if row.iter().all(|v| v.is_finite()) {
            out.t.push(*t);
            out.rows.push(row);
        }
    }
    out
}

//! Trajectory tracking (`ocp simulate` on an optimal control problem; lecture 3.6): the
//! nominal (x_d, u_d) from solving the file's problem, then the plant driven by
//! `u = u_d − K(t)(x − x_d)` (TVLQR), by the file's `nominal(...)` laws, or by u_d alone;
//! a plant whose constants differ from the model's, and a seeded disturbance held between
//! breakpoints. Every tracked run is compared with the open loop under the same plant and
//! the same disturbance.

use super::integrate::{Rhs, Settings, breakpoints, hermite_weights, integrate, resample};
use super::riccati::{self, Lqr};
use super::simulate::{Run, SimulateOptions, Simulation, SimulationStatus, starts_from};
use super::verify::Dynamics;
use super::{SolveError, solve_ocp};
use crate::model::{NominalOf, Ocp};
use crate::numeric::Tape;
use crate::pipeline::CompiledOcp;
use crate::symbolic::{Arena, ExprId, Sym, eval};
use crate::tracking::{TrackingDerivation, derive_tracking};
use nalgebra::DMatrix;
use rand::{SeedableRng, rngs::StdRng};
use rand_distr::{Distribution, StandardNormal};
use rayon::prelude::*;
use rustc_hash::FxHashMap;

/// How the plant is controlled along the nominal.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub enum TrackMode {
    /// Time-varying LQR designed on the linearisation along the nominal.
    Lqr,
    /// The file's `feedback` laws with `nominal(...)`.
    Feedback,
    /// The nominal control alone.
    OpenLoop,
}

impl TrackMode {
    pub fn name(self) -> &'static str {
        match self {
            TrackMode::Lqr => "lqr",
            TrackMode::Feedback => "feedback",
            TrackMode::OpenLoop => "open-loop",
        }
    }

    pub fn parse(s: &str) -> Result<Self, super::OptionError> {
        match s {
            "lqr" => Ok(TrackMode::Lqr),
            "feedback" => Ok(TrackMode::Feedback),
            "open-loop" => Ok(TrackMode::OpenLoop),
            _ => Err(super::OptionError(format!("--track must be lqr, feedback or open-loop, not `{s}`"))),
        }
    }
}

/// Largest, RMS (over time) and final Euclidean distance of the states from the nominal; and
/// the fraction of the time the controller asked for more than a control's bounds allow.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Deviation {
    pub max: f64,
    pub rms: f64,
    pub final_error: f64,
    pub saturated: f64,
}

/// A constant whose value in the simulated plant differs from the model's.
#[derive(Clone, Debug)]
pub struct PlantConstant {
    pub name: String,
    pub model: f64,
    pub plant: f64,
}

/// The TVLQR design: the weights, where they came from, and the Riccati solution's figures.
#[derive(Clone, Debug)]
pub struct Design {
    pub q: Vec<Vec<f64>>,
    pub r: Vec<Vec<f64>>,
    pub qf: Vec<Vec<f64>>,
    /// How Q, R and Qf were chosen (for the report).
    pub sources: [String; 3],
    pub steps: usize,
    pub semidefinite: bool,
    /// K(t0), m×n.
    pub gain_t0: Vec<Vec<f64>>,
    /// K(t) at evenly spaced times over the horizon (the gain schedule).
    pub gains: Vec<(f64, Vec<Vec<f64>>)>,
}

#[derive(Clone, Debug)]
pub struct NominalSummary {
    pub status: String,
    pub method: String,
    pub final_time: f64,
    pub cost: f64,
    /// The solve's time (with its checks and sampling, under `track_with`).
    pub seconds: f64,
    pub t: Vec<f64>,
    /// States then controls.
    pub rows: Vec<Vec<f64>>,
}

#[derive(Clone, Debug)]
pub struct TrackingSummary {
    pub mode: TrackMode,
    pub nominal: NominalSummary,
    pub design: Option<Design>,
    /// The file's tracking laws, as derived (feedback mode).
    pub laws: Vec<String>,
    pub plant: Vec<PlantConstant>,
    /// σ, the hold period and the seed.
    pub noise: Option<(f64, f64, u64)>,
    /// Why nothing was simulated (a failed nominal or design).
    pub note: Option<String>,
}

/// The nominal as a function of time: states by cubic Hermite interpolation with the model's
/// derivatives at the samples; controls by monotone cubic (PCHIP) interpolation, within
/// their bounds.
#[derive(Clone, Debug)]
struct NominalPath {
    t: Vec<f64>,
    x: Vec<Vec<f64>>,
    dx: Vec<Vec<f64>>,
    u: Vec<Vec<f64>>,
    du: Vec<Vec<f64>>,
    bounds: Vec<(f64, f64)>,
}

/// PCHIP slopes (Fritsch–Carlson): no overshoot at a jump of a bang-bang control.
fn pchip_slopes(t: &[f64], y: &[f64]) -> Vec<f64> {
    let k = t.len();
    if k < 2 {
        return vec![0.0; k];
    }
    let d: Vec<f64> = (0..k - 1).map(|i| (y[i + 1] - y[i]) / (t[i + 1] - t[i])).collect();
    let mut m = vec![0.0; k];
    m[0] = d[0];
    m[k - 1] = d[k - 2];
    for i in 1..k - 1 {
        if d[i - 1] * d[i] > 0.0 {
            let (h0, h1) = (t[i] - t[i - 1], t[i + 1] - t[i]);
            let (w1, w2) = (2.0 * h1 + h0, h1 + 2.0 * h0);
            m[i] = (w1 + w2) / (w1 / d[i - 1] + w2 / d[i]);
        }
    }
    m
}

fn hermite(s: f64, h: f64, (y0, m0): (f64, f64), (y1, m1): (f64, f64)) -> f64 {
    let [w0, w1, w2, w3] = hermite_weights(s);
    w0 * y0 + w1 * h * m0 + w2 * y1 + w3 * h * m1
}

impl NominalPath {
    fn new(
        t: Vec<f64>,
        rows: &[Vec<f64>],
        n: usize,
        dynamics: &mut Dynamics,
        tf: f64,
        bounds: Vec<(f64, f64)>,
    ) -> Self {
        let x: Vec<Vec<f64>> = rows.iter().map(|r| r[..n].to_vec()).collect();
        let u: Vec<Vec<f64>> = rows.iter().map(|r| r[n..n + bounds.len()].to_vec()).collect();
        let dx: Vec<Vec<f64>> =
            t.iter().zip(&x).zip(&u).map(|((&t, x), u)| dynamics.eval(t, x, u, tf).to_vec()).collect();
        let m = bounds.len();
        let cols: Vec<Vec<f64>> =
            (0..m).map(|j| pchip_slopes(&t, &u.iter().map(|r| r[j]).collect::<Vec<_>>())).collect();
        let du: Vec<Vec<f64>> = (0..t.len()).map(|i| (0..m).map(|j| cols[j][i]).collect()).collect();
        NominalPath { t, x, dx, u, du, bounds }
    }

    fn at(&self, t: f64, x: &mut [f64], u: &mut [f64]) {
        let k = self.t.len();
        let last = k - 1;
        if k == 1 || t <= self.t[0] || t >= self.t[last] {
            let i = if k == 1 || t <= self.t[0] { 0 } else { last };
            x.copy_from_slice(&self.x[i]);
            u.copy_from_slice(&self.u[i]);
            return;
        }
        let i = self.t.partition_point(|&s| s <= t).clamp(1, last) - 1;
        let h = self.t[i + 1] - self.t[i];
        let s = (t - self.t[i]) / h;
        for (j, v) in x.iter_mut().enumerate() {
            *v = hermite(s, h, (self.x[i][j], self.dx[i][j]), (self.x[i + 1][j], self.dx[i + 1][j]));
        }
        for (j, v) in u.iter_mut().enumerate() {
            let (lo, hi) = self.bounds[j];
            *v = hermite(s, h, (self.u[i][j], self.du[i][j]), (self.u[i + 1][j], self.du[i + 1][j]))
                .clamp(lo, hi);
        }
    }
}

/// The linearisation: A and B at (t, x, u[, tf]) with the model's constants.
#[derive(Clone)]
struct Jacobians {
    entries: Dynamics,
    n: usize,
    m: usize,
}

impl Jacobians {
    fn new(arena: &Arena, p: &Ocp, d: &TrackingDerivation) -> Result<Self, SolveError> {
        let outs: Vec<ExprId> = d.a.iter().chain(&d.b).copied().collect();
        let entries = Dynamics::of(arena, p, &d.constants, &outs)?;
        Ok(Jacobians { entries, n: p.states.len(), m: p.controls.len() })
    }

    fn eval(&mut self, t: f64, x: &[f64], u: &[f64], tf: f64, a: &mut DMatrix<f64>, b: &mut DMatrix<f64>) {
        let (n, m) = (self.n, self.m);
        let out = self.entries.eval(t, x, u, tf);
        for i in 0..n {
            for j in 0..n {
                a[(i, j)] = out[i * n + j];
            }
            for k in 0..m {
                b[(i, k)] = out[n * n + i * m + k];
            }
        }
    }
}

/// How the control is computed from the state and the nominal.
// One per worker thread: the size difference of the variants does not matter.
#[allow(clippy::large_enum_variant)]
#[derive(Clone)]
enum Controller<'a> {
    Open,
    Lqr { lqr: &'a Lqr, jac: Jacobians, p: DMatrix<f64>, a: DMatrix<f64>, b: DMatrix<f64>, k: DMatrix<f64> },
    Feedback { tape: Tape, input: Vec<f64>, regs: Vec<f64>, nominal: &'a [(Sym, NominalOf)] },
}

/// The plant under a controller along the nominal, with a held disturbance: what one run
/// integrates.
#[derive(Clone)]
struct Loop<'a> {
    nominal: &'a NominalPath,
    plant: Dynamics,
    controller: Controller<'a>,
    names: &'a [String],
    tf: f64,
    /// Per segment, one disturbance per state (empty: none).
    noise: Vec<Vec<f64>>,
    segment: usize,
    xd: Vec<f64>,
    ud: Vec<f64>,
    u: Vec<f64>,
    /// The last control asked for more than its bounds allow (and was clamped).
    clamped: bool,
}

impl Loop<'_> {
    fn control(&mut self, t: f64, x: &[f64]) {
        self.nominal.at(t, &mut self.xd, &mut self.ud);
        let n = x.len();
        match &mut self.controller {
            Controller::Open => self.u.copy_from_slice(&self.ud),
            Controller::Lqr { lqr, jac, p, a, b, k } => {
                jac.eval(t, &self.xd, &self.ud, self.tf, a, b);
                lqr.p_at(t, p);
                lqr.gain_into(p, b, k);
                for (j, u) in self.u.iter_mut().enumerate() {
                    *u = self.ud[j] - (0..n).map(|i| k[(j, i)] * (x[i] - self.xd[i])).sum::<f64>();
                }
            }
            Controller::Feedback { tape, input, regs, nominal } => {
                input[0] = t;
                input[1..1 + n].copy_from_slice(x);
                for (slot, (_, of)) in input[1 + n..].iter_mut().zip(nominal.iter()) {
                    *slot = match *of {
                        NominalOf::State(i) => self.xd[i],
                        NominalOf::Control(i) => self.ud[i],
                    };
                }
                tape.eval(input, regs, &mut self.u);
            }
        }
        self.clamped = false;
        for (u, &(lo, hi)) in self.u.iter_mut().zip(&self.nominal.bounds) {
            // NaN stays NaN: the integrator reports it.
            let slack = 1e-9 * (1.0 + u.abs());
            if *u < lo {
                self.clamped |= *u < lo - slack;
                *u = lo;
            } else if *u > hi {
                self.clamped |= *u > hi + slack;
                *u = hi;
            }
        }
    }
}

impl Rhs for Loop<'_> {
    fn rhs(&mut self, t: f64, x: &[f64], y: &mut [f64]) {
        self.control(t, x);
        let f = self.plant.eval(t, x, &self.u, self.tf);
        y.copy_from_slice(f);
        if let Some(w) = self.noise.get(self.segment) {
            for (y, w) in y.iter_mut().zip(w) {
                *y += w;
            }
        }
    }

    fn state_name(&self, i: usize) -> String {
        self.names[i].clone()
    }

    fn segment(&mut self, k: usize) {
        self.segment = k;
    }
}

/// The plant's constants: the model's, with the `--plant` values, and every constant
/// defined from a changed one re-evaluated.
fn plant_constants(
    a: &Arena,
    p: &Ocp,
    plant: &[(String, f64)],
) -> Result<(FxHashMap<Sym, f64>, Vec<PlantConstant>), SolveError> {
    for (name, _) in plant {
        if !p.constants.iter().any(|c| &c.name == name) {
            let names: Vec<&str> = p.constants.iter().map(|c| c.name.as_str()).collect();
            return Err(SolveError::Option(format!(
                "--plant: `{name}` is not a constant (the constants are {})",
                if names.is_empty() { "none".to_string() } else { names.join(", ") }
            )));
        }
    }
    let mut values: FxHashMap<Sym, f64> = FxHashMap::default();
    let mut changed = Vec::new();
    for c in &p.constants {
        let v = match plant.iter().rev().find(|(n, _)| n == &c.name) {
            Some((_, v)) => *v,
            None => eval(a, c.expr, &|s| values.get(&s).copied()).unwrap_or(f64::NAN),
        };
        if !v.is_finite() {
            return Err(SolveError::Option(format!("--plant: `{}` is not finite in the plant", c.name)));
        }
        if v != c.value {
            changed.push(PlantConstant { name: c.name.clone(), model: c.value, plant: v });
        }
        values.insert(c.sym, v);
    }
    Ok((values, changed))
}

/// The smallest positive diagonal weight of Q and Qf (1 if none): the scale of P's smallest
/// entries, which sets the Riccati integration's absolute tolerance.
fn smallest_weight(q: &DMatrix<f64>, qf: &DMatrix<f64>) -> f64 {
    let w = q
        .diagonal()
        .iter()
        .chain(qf.diagonal().iter())
        .copied()
        .filter(|v| *v > 0.0)
        .fold(f64::INFINITY, f64::min);
    if w.is_finite() { w } else { 1.0 }
}

fn matrix_rows(m: &DMatrix<f64>) -> Vec<Vec<f64>> {
    (0..m.nrows()).map(|i| (0..m.ncols()).map(|j| m[(i, j)]).collect()).collect()
}

/// A weight matrix: the cost's second derivative when it is positive definite, else the
/// fallback; then the diagonal entries named in `set`.
fn weight(
    hessian: Option<DMatrix<f64>>,
    fallback: (DMatrix<f64>, &str),
    names: &[String],
    set: &[(String, f64)],
    option: &str,
    what: &str,
) -> Result<(DMatrix<f64>, String), SolveError> {
    let (mut w, mut source) = match hessian.filter(riccati::positive_definite) {
        Some(h) => (h, format!("the cost's second derivative in the {what}")),
        None => (fallback.0, fallback.1.to_string()),
    };
    if !set.is_empty() {
        // Named weights make the matrix diagonal: off-diagonal defaults with new diagonal
        // entries need not be positive semidefinite.
        w = DMatrix::from_diagonal(&w.diagonal());
    }
    for (name, v) in set {
        let Some(i) = names.iter().position(|n| n == name) else {
            return Err(SolveError::Option(format!(
                "{option}: `{name}` is not one of the {what} ({})",
                names.join(", ")
            )));
        };
        if !(v.is_finite() && *v >= 0.0) {
            return Err(SolveError::Option(format!("{option}: `{name}` needs a weight ≥ 0")));
        }
        w[(i, i)] = *v;
    }
    if !set.is_empty() {
        source = format!("{option} on the diagonal, the others from {source}");
    }
    if !riccati::positive_semidefinite(&w) {
        return Err(SolveError::Option(format!(
            "{option}: the weights on the {what} must be positive semidefinite"
        )));
    }
    Ok((w, source))
}

/// The mode the options and the file ask for, after the checks that need no solve.
fn checked_mode(p: &Ocp, opts: &SimulateOptions) -> Result<TrackMode, SolveError> {
    let mode = opts.track.unwrap_or(if p.tracking.is_some() { TrackMode::Feedback } else { TrackMode::Lqr });
    if mode == TrackMode::Feedback && p.tracking.is_none() {
        return Err(SolveError::Option(
            "--track feedback needs `feedback` laws with `nominal(...)` in the file (e.g. `feedback u = nominal(u) - k*(x - nominal(x))`); --track lqr designs one".into(),
        ));
    }
    if opts.random > 0 || opts.grid > 0 {
        return Err(SolveError::Option(
            "--random and --grid sample starts around an equilibrium (closed-loop files); a tracking run starts from the nominal: use --from to perturb it and --runs with --noise for more disturbances".into(),
        ));
    }
    if !(opts.noise.is_finite() && opts.noise >= 0.0) {
        return Err(SolveError::Option("--noise must be a number ≥ 0".into()));
    }
    if opts.runs == 0 {
        return Err(SolveError::Option("--runs must be at least 1".into()));
    }
    Ok(mode)
}

/// The nominal: the file's problem solved with the options' solve settings, sampled densely
/// (2001 uniform times unless the options set the samples).
pub fn solve_nominal(c: &CompiledOcp, opts: &SimulateOptions) -> Result<super::OcpSolution, SolveError> {
    checked_mode(&c.problem, opts)?;
    let mut so = opts.solve.clone();
    if so.samples().is_none() {
        let _ = so.set_samples(Some(NOMINAL_SAMPLES));
    }
    solve_ocp(c, &so, &mut ())
}

/// Tracks the nominal of a compiled optimal control problem: [`solve_nominal`], then
/// [`track_nominal`]; `progress(done, total)` as [`super::simulate_with`].
pub fn track_with(
    c: &CompiledOcp,
    opts: &SimulateOptions,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<Simulation, SolveError> {
    let start = std::time::Instant::now();
    let sol = solve_nominal(c, opts)?;
    let solved = start.elapsed().as_secs_f64();
    let mut s = track_nominal(c, &sol, opts, progress)?;
    // `seconds` is the tracking's own; the nominal's is the whole solve.
    if let Some(t) = &mut s.tracking {
        t.nominal.seconds = solved;
    }
    Ok(s)
}

/// Tracks a given nominal (a solution of the file's problem, sampled densely).
pub fn track_nominal(
    c: &CompiledOcp,
    sol: &super::OcpSolution,
    opts: &SimulateOptions,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<Simulation, SolveError> {
    let start = std::time::Instant::now();
    let (arena, p) = (&c.arena, &c.problem);
    let n = p.states.len();
    let m = p.controls.len();
    let names: Vec<String> = p.states.iter().map(|s| s.name.clone()).collect();
    let control_names: Vec<String> = p.controls.iter().map(|c| c.name.clone()).collect();
    let mode = checked_mode(p, opts)?;
    let (plant_values, plant) = plant_constants(arena, p, &opts.plant)?;
    let model_values: FxHashMap<Sym, f64> = p.constants.iter().map(|c| (c.sym, c.value)).collect();
    let bounds: Vec<(f64, f64)> = p
        .controls
        .iter()
        .map(|c| c.bounds.as_ref().map_or((f64::NEG_INFINITY, f64::INFINITY), |b| (b.lo_value, b.hi_value)))
        .collect();

    let traj = &sol.trajectory;
    let nominal = NominalSummary {
        status: sol.status.name().into(),
        method: sol.method.name().into(),
        final_time: sol.final_time,
        cost: sol.cost,
        seconds: sol.solve_seconds,
        t: traj.t.clone(),
        rows: traj.rows.iter().map(|r| r[..n + m].to_vec()).collect(),
    };
    let mut summary =
        TrackingSummary { mode, nominal, design: None, laws: Vec::new(), plant, noise: None, note: None };
    let fail = |status: SimulationStatus, mut summary: TrackingSummary, note: String| {
        summary.note = Some(note);
        Ok(Simulation {
            status,
            state_names: names.clone(),
            control_names: control_names.clone(),
            equilibrium: None,
            runs: Vec::new(),
            lyapunov: None,
            seconds: start.elapsed().as_secs_f64(),
            tracking: Some(summary),
        })
    };
    if !sol.succeeded() {
        let hint = super::hint(&sol.status);
        return fail(
            SimulationStatus::NominalFailed,
            summary,
            format!("solving the problem for the nominal ended with `{}`: {hint}", sol.status.name()),
        );
    }
    let (t0, tf) = (traj.t[0], sol.final_time);
    let t_end = match opts.until {
        Some(u) if u > tf * (1.0 + 1e-12) + 1e-12 => {
            return Err(SolveError::Option(format!(
                "--until {u} is after the nominal's final time {tf}: the nominal is not defined beyond it"
            )));
        }
        Some(u) if u <= t0 => return Err(SolveError::Option(format!("--until must be after t0 = {t0}"))),
        Some(u) => u,
        None => tf,
    };
    let mut model = Dynamics::new(arena, p, &model_values)?;
    let path = NominalPath::new(traj.t.clone(), &summary.nominal.rows, n, &mut model, tf, bounds);

    // The derivation's own arena: the compiled one stays as compiled.
    let mut derived = arena.clone();
    let d = derive_tracking(p, &mut derived);
    let lqr = match mode {
        TrackMode::Lqr => {
            let mut xd = vec![0.0; n];
            let mut ud = vec![0.0; m];
            path.at(t0, &mut xd, &mut ud);
            let mut at: FxHashMap<Sym, f64> = model_values.clone();
            at.insert(p.time, t0);
            for (k, s) in p.states.iter().enumerate() {
                at.insert(s.sym, xd[k]);
                at.insert(s.at_tf, path.x[path.x.len() - 1][k]);
            }
            for (k, c) in p.controls.iter().enumerate() {
                at.insert(c.sym, ud[k]);
            }
            if let crate::model::FinalTime::Free { sym, .. } = &p.tf {
                at.insert(*sym, tf);
            }
            let value = |e: &[ExprId], k: usize| -> Option<DMatrix<f64>> {
                let v: Option<Vec<f64>> =
                    e.iter().map(|&x| eval(&derived, x, &|s| at.get(&s).copied())).collect();
                v.map(|v| DMatrix::from_row_slice(k, k, &v))
            };
            let (q, qs) = weight(
                value(&d.running_xx, n),
                (
                    DMatrix::identity(n, n),
                    "identity (the running cost is not positive definite in the states)",
                ),
                &names,
                &opts.q,
                "--q",
                "states",
            )?;
            let (r, rs) = weight(
                value(&d.running_uu, m),
                (
                    DMatrix::identity(m, m),
                    "identity (the running cost is not positive definite in the controls)",
                ),
                &control_names,
                &opts.r,
                "--r",
                "controls",
            )?;
            if !riccati::positive_definite(&r) {
                return Err(SolveError::Option("R must be positive definite: every --r weight > 0".into()));
            }
            let mut jac = Jacobians::new(&derived, p, &d)?;
            // Qf: the terminal cost's curvature; else a fixed final value is a hard
            // requirement, which a weight well above the running ones stands in for.
            let qmax = (0..n).map(|i| q[(i, i)]).fold(0.0f64, f64::max).max(1e-300);
            let fallback = (
                DMatrix::from_fn(n, n, |i, j| match (i == j, p.final_fixed[i].is_some()) {
                    (false, _) => 0.0,
                    (true, true) => FIXED_END_WEIGHT * qmax,
                    (true, false) => q[(i, i)],
                }),
                "the terminal cost is not positive definite in the final states: 1000 × Q's largest weight for a state fixed at the end, Q's own for a free one",
            );
            let (qf, qfs) = weight(value(&d.terminal_xx, n), fallback, &names, &opts.qf, "--qf", "states")?;
            let designed = {
                let (mut xd, mut ud) = (vec![0.0; n], vec![0.0; m]);
                let mut lin = |t: f64, a: &mut DMatrix<f64>, b: &mut DMatrix<f64>| {
                    path.at(t, &mut xd, &mut ud);
                    jac.eval(t, &xd, &ud, tf, a, b);
                };
                riccati::design(
                    &mut lin,
                    (t0, tf),
                    q.clone(),
                    r.clone(),
                    qf.clone(),
                    (RICCATI_RTOL, RICCATI_RTOL * 1e-3 * smallest_weight(&q, &qf)),
                )
            };
            match designed {
                Ok(lqr) => {
                    let mut pm = DMatrix::zeros(n, n);
                    let (mut a, mut b) = (DMatrix::zeros(n, n), DMatrix::zeros(n, m));
                    let (mut xd, mut ud) = (vec![0.0; n], vec![0.0; m]);
                    let mut gain = |t: f64| {
                        path.at(t, &mut xd, &mut ud);
                        jac.eval(t, &xd, &ud, tf, &mut a, &mut b);
                        lqr.p_at(t, &mut pm);
                        matrix_rows(&lqr.gain(&pm, &b))
                    };
                    let gains: Vec<(f64, Vec<Vec<f64>>)> = (0..GAIN_SAMPLES)
                        .map(|j| {
                            let t = t0 + (tf - t0) * j as f64 / (GAIN_SAMPLES - 1) as f64;
                            (t, gain(t))
                        })
                        .collect();
                    summary.design = Some(Design {
                        q: matrix_rows(&q),
                        r: matrix_rows(&r),
                        qf: matrix_rows(&qf),
                        sources: [qs, rs, qfs],
                        steps: lqr.steps(),
                        semidefinite: lqr.semidefinite,
                        gain_t0: gains[0].1.clone(),
                        gains,
                    });
                    if !lqr.semidefinite {
                        return fail(
                            SimulationStatus::DesignFailed,
                            summary,
                            "the Riccati solution P(t) lost positive semidefiniteness: check the weights"
                                .into(),
                        );
                    }
                    Some((lqr, jac))
                }
                Err(e) => return fail(SimulationStatus::DesignFailed, summary, e),
            }
        }
        _ => None,
    };
    let nominal_syms: Vec<(Sym, NominalOf)> =
        p.tracking.as_ref().map_or_else(Vec::new, |t| t.nominals.iter().map(|n| (n.sym, n.of)).collect());
    let controller = match (&mode, &lqr, &d.laws) {
        (TrackMode::Lqr, Some((lqr, jac)), _) => Controller::Lqr {
            lqr,
            jac: jac.clone(),
            p: DMatrix::zeros(n, n),
            a: DMatrix::zeros(n, n),
            b: DMatrix::zeros(n, m),
            k: DMatrix::zeros(m, n),
        },
        (TrackMode::Feedback, _, Some(laws)) => {
            summary.laws = laws.iter().map(|&l| derived.text(l)).collect();
            let mut inputs = vec![p.time];
            inputs.extend(p.states.iter().map(|s| s.sym));
            inputs.extend(nominal_syms.iter().map(|(s, _)| *s));
            let tape = Tape::compile(&derived, &inputs, &model_values, laws)?;
            Controller::Feedback {
                regs: vec![0.0; tape.n_registers()],
                input: vec![0.0; inputs.len()],
                tape,
                nominal: &nominal_syms,
            }
        }
        _ => Controller::Open,
    };
    let plant_dynamics = Dynamics::new(arena, p, &plant_values)?;
    let base = Loop {
        nominal: &path,
        plant: plant_dynamics,
        controller,
        names: &names,
        tf,
        noise: Vec::new(),
        segment: 0,
        xd: vec![0.0; n],
        ud: vec![0.0; m],
        u: vec![0.0; m],
        clamped: false,
    };
    let open = Loop { controller: Controller::Open, ..base.clone() };

    // Starts: the file's initial values (the nominal's where a state is free at t0), with
    // the states each --from names.
    let mut x_start = path.x[0].clone();
    for (k, c) in p.initial.iter().enumerate() {
        if let Some(v) = c.as_ref().and_then(|c| eval(arena, c.value, &|s| model_values.get(&s).copied())) {
            x_start[k] = v;
        }
    }
    let mut starts = starts_from(&x_start, &names, &opts.from)?;
    if starts.is_empty() {
        starts.push(x_start);
    }
    let period = (opts.noise > 0.0).then(|| opts.noise_period.unwrap_or((tf - t0) / NOISE_HOLDS));
    if let Some(h) = period {
        if !(h.is_finite() && h > 0.0) {
            return Err(SolveError::Option("--noise-period must be a positive number".into()));
        }
        if (t_end - t0) / h > MAX_HOLDS {
            return Err(SolveError::Option(format!(
                "--noise-period {h} gives more than {MAX_HOLDS:e} holds over [{t0}, {t_end}]: the integrator restarts at each"
            )));
        }
        summary.noise = Some((opts.noise, h, opts.seed));
    }
    let breaks = breakpoints(t0, t_end, period);
    let streams = opts.runs;
    let jobs: Vec<(usize, usize)> =
        (0..starts.len()).flat_map(|i| (0..streams).map(move |s| (i, s))).collect();
    let done = std::sync::atomic::AtomicUsize::new(0);
    let total = jobs.len();
    let never = |_: &[f64]| false;
    let settings = Settings { rtol: opts.rtol, atol: opts.atol, max_steps: MAX_STEPS, goal: &never };
    let runs: Vec<Run> = jobs
        .par_iter()
        .map_init(
            || (base.clone(), open.clone()),
            |(tracked, open), &(i, stream)| {
                let noise = disturbance(opts, stream, breaks.len().saturating_sub(1), n);
                tracked.noise.clone_from(&noise);
                open.noise = noise;
                let mut r = one_run(tracked, &starts[i], &breaks, &settings, opts);
                r.stream = (opts.noise > 0.0).then_some(stream);
                if mode != TrackMode::OpenLoop {
                    r.open_loop = Some(Box::new(one_run(open, &starts[i], &breaks, &settings, opts)));
                }
                progress(done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1, total);
                r
            },
        )
        .collect();
    let status = if runs.iter().all(|r| r.status.finished()) {
        SimulationStatus::Tracked
    } else {
        SimulationStatus::RunFailed
    };
    Ok(Simulation {
        status,
        state_names: names,
        control_names,
        equilibrium: None,
        runs,
        lyapunov: None,
        seconds: start.elapsed().as_secs_f64(),
        tracking: Some(summary),
    })
}

/// Times at which the gain schedule is reported.
const GAIN_SAMPLES: usize = 21;
/// Qf for a state fixed at the final time, relative to Q's largest diagonal entry.
const FIXED_END_WEIGHT: f64 = 1e3;
/// Tolerances of the Riccati integration (relative to P's size: its entries grow with Qf).
const RICCATI_RTOL: f64 = 1e-7;

/// Samples of the nominal (uniform in time) when the solve options do not set them.
const NOMINAL_SAMPLES: usize = 2001;
/// At most this many disturbance holds over a run.
const MAX_HOLDS: f64 = 1e5;
/// The default disturbance holds this many periods over the horizon.
const NOISE_HOLDS: f64 = 100.0;
const MAX_STEPS: usize = 1_000_000;

/// The disturbance of one run: per segment, one N(0, σ²) draw per state, from the run's own
/// stream (the seed and the stream number), drawn before the integration.
fn disturbance(opts: &SimulateOptions, stream: usize, segments: usize, n: usize) -> Vec<Vec<f64>> {
    if opts.noise <= 0.0 {
        return Vec::new();
    }
    let mut rng = StdRng::seed_from_u64(opts.seed ^ (stream as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
    (0..segments)
        .map(|_| {
            (0..n)
                .map(|_| {
                    opts.noise * <StandardNormal as Distribution<f64>>::sample(&StandardNormal, &mut rng)
                })
                .collect()
        })
        .collect()
}

/// One run of a loop from `x0`: the trajectory, and its deviation from the nominal.
fn one_run(
    lp: &mut Loop<'_>,
    x0: &[f64],
    breaks: &[f64],
    settings: &Settings<'_>,
    opts: &SimulateOptions,
) -> Run {
    let steps = integrate(lp, x0, breaks, settings);
    let t0 = breaks[0];
    // Deviation along the integrator's steps: max, RMS by the trapezoidal rule, final; and
    // the time the controller was clamped.
    let mut errors = Vec::with_capacity(steps.t.len());
    let mut saturated_time = 0.0;
    for (k, (t, x)) in steps.t.iter().zip(&steps.x).enumerate() {
        lp.control(*t, x);
        errors.push(x.iter().zip(&lp.xd).map(|(a, b)| (a - b) * (a - b)).sum::<f64>().sqrt());
        if lp.clamped && k + 1 < steps.t.len() {
            saturated_time += steps.t[k + 1] - t;
        }
    }
    let max = errors.iter().copied().fold(0.0, f64::max);
    let mut integral = 0.0;
    for k in 1..errors.len() {
        integral += 0.5 * (errors[k - 1].powi(2) + errors[k].powi(2)) * (steps.t[k] - steps.t[k - 1]);
    }
    let span = steps.t.last().copied().unwrap_or(t0) - t0;
    let rms = if span > 0.0 { (integral / span).sqrt() } else { errors.first().copied().unwrap_or(0.0) };
    let final_error = errors.last().copied().unwrap_or(0.0);
    let mut out = Run::started(x0);
    out.status = steps.status;
    out.message = steps.message;
    out.final_time = steps.t.last().copied().unwrap_or(t0);
    out.final_state = steps.x.last().cloned().unwrap_or_else(|| x0.to_vec());
    let saturated = if span > 0.0 { saturated_time / span } else { 0.0 };
    out.tracking = Some(Deviation { max, rms, final_error, saturated });
    if opts.trajectories {
        let (ts, xs) = resample(&steps.t, &steps.x, opts.samples);
        for (t, x) in ts.iter().zip(&xs) {
            lp.control(*t, x);
            let row: Vec<f64> = x.iter().chain(&lp.u).copied().collect();
            if row.iter().all(|v| v.is_finite()) {
                out.t.push(*t);
                out.rows.push(row);
            }
        }
    }
    out
}

//! The interior-point iteration (Wächter & Biegler 2006; constants from IPOPT).
//!
//! Internally the problem is `min f(w)` s.t. `c(w) = 0`, `l ≤ w ≤ u` with `w = (x, s)`: a
//! slack `s` for each constraint row with two different bounds (`c = g − s`), none for an
//! equality row (`c = g − g_l`). Objective and rows are scaled ([`Model`]); fixed variables
//! are held (their KKT rows are the identity).

// Parallel arrays (w, its bounds, z, the step) are indexed together throughout.
#![allow(clippy::needless_range_loop)]

use super::kkt::{Inertia, KktPattern, KktSolver};
use super::model::{KAPPA_D, Model, finite_bound, kkt_pattern, push_inside};
use super::restoration;
use super::{
    Barrier, Errors, InvalidProblem, Iteration, Multipliers, Options, Problem, Report, Start, Status,
};
use crate::solver::{Event, Observer};

const KAPPA_EPS: f64 = 10.0;
const KAPPA_MU: f64 = 0.2;
const THETA_MU: f64 = 1.5;
const TAU_MIN: f64 = 0.99;
const KAPPA_SIGMA: f64 = 1e10;
const S_MAX: f64 = 100.0;
const GAMMA_THETA: f64 = 1e-5;
const GAMMA_PHI: f64 = 1e-8;
const ETA_PHI: f64 = 1e-8;
const DELTA: f64 = 1.0;
const S_PHI: f64 = 2.3;
const S_THETA: f64 = 1.1;
const GAMMA_ALPHA: f64 = 0.05;
const KAPPA_SOC: f64 = 0.99;
const MAX_SOC: usize = 4;

mod line_search;
mod step;

pub(super) use line_search::Filter;

/// The parts of the optimality error (Wächter & Biegler's E_μ) at one point.
struct Measures {
    dual: f64,
    primal: f64,
    primal_unscaled: f64,
    compl_min: f64,
    compl_max: f64,
    count: usize,
    sd: f64,
    sc: f64,
}

impl Measures {
    /// `E_μ = max(‖∇L‖/s_d, ‖c‖, ‖XZe − μe‖/s_c)`, all scaled.
    fn error(&self, mu: f64) -> f64 {
        let compl = if self.count == 0 { 0.0 } else { (self.compl_max - mu).max(mu - self.compl_min) };
        (self.dual / self.sd).max(self.primal).max(compl / self.sc)
    }
}

const WATCHDOG_TRIGGER: usize = 10;
const WATCHDOG_TRIALS: usize = 3;

/// An iterate kept by the watchdog, with its θ, φ and μ.
struct Saved {
    w: Vec<f64>,
    y: Vec<f64>,
    zl: Vec<f64>,
    zu: Vec<f64>,
    theta: f64,
    phi: f64,
    mu: f64,
    trials: usize,
}

/// The state of one solve.
struct Ipm<'a, 'p, P: Problem + ?Sized> {
    model: Model<'p, P>,
    options: &'a Options,
    pattern: KktPattern,
    /// (value slot, entry) of the Hessian's and the Jacobian's entries outside the rows
    /// and columns of fixed variables: what each assembly adds.
    hess_slots: Vec<(usize, usize)>,
    jac_slots: Vec<(usize, usize)>,
    mu: f64,
    w: Vec<f64>,
    y: Vec<f64>,
    zl: Vec<f64>,
    zu: Vec<f64>,
    // At the current point.
    f: f64,
    grad: Vec<f64>,
    /// ∇f + J_cᵀy.
    lag: Vec<f64>,
    c: Vec<f64>,
    jac: Vec<f64>,
    hess: Vec<f64>,
    // Work.
    values: Vec<f64>,
    /// The primal diagonal of `values` as last assembled (for trials with another δw).
    diagonal: Vec<f64>,
    rhs: Vec<f64>,
    rhs_primal: Vec<f64>,
    sol: Vec<f64>,
    /// A second-order corrected step.
    soc: Vec<f64>,
    dzl: Vec<f64>,
    dzu: Vec<f64>,
    trial: Vec<f64>,
    c_trial: Vec<f64>,
    c_soc: Vec<f64>,
    residual: Vec<f64>,
    delta_w_last: f64,
    filter: Filter,
    theta_max: f64,
    theta_min: f64,
}

pub(super) struct Outcome {
    pub report: Report,
    /// The caller's stop test ended the solve.
    pub stopped: bool,
}

pub(super) type Hook<'h, P> = &'h mut dyn FnMut(&mut P, &[f64]) -> bool;

/// The KKT solver and, where the caller built it already (the start's projection), this
/// problem's KKT pattern.
pub(super) struct Kkt<'k> {
    pub solver: &'k mut dyn KktSolver,
    pub pattern: Option<&'k KktPattern>,
}

pub(super) fn run<P: Problem + ?Sized>(
    problem: &mut P,
    start: &Start,
    options: &Options,
    kkt: Kkt<'_>,
    observer: &mut dyn Observer,
    hook: Option<Hook<'_, P>>,
) -> Result<Report, InvalidProblem> {
    Ok(solve(problem, start, options, kkt, observer, hook, false)?.report)
}

pub(super) fn solve<P: Problem + ?Sized>(
    problem: &mut P,
    start: &Start,
    options: &Options,
    kkt: Kkt<'_>,
    observer: &mut dyn Observer,
    mut hook: Option<Hook<'_, P>>,
    in_restoration: bool,
) -> Result<Outcome, InvalidProblem> {
    let Kkt { solver: kkt, pattern: shared } = kkt;
    let mut model = Model::new(problem, &start.x)?;
    let (n, m, nw) = (model.n, model.m, model.nw);
    let x0: Vec<f64> = start.x.clone();
    let warm = start.multipliers.as_ref();
    if let Some(mult) = warm
        && (mult.y.len() != m || mult.z_l.len() != n || mult.z_u.len() != n)
    {
        return Err(InvalidProblem("the warm start's multipliers do not match the dimensions".into()));
    }
    let push = if warm.is_some() { options.bound_push.min(1e-3) } else { options.bound_push };
    model.set_scaling(&x0, options.scaling);
    let (nj, nh) = (model.jac_pattern.len(), model.hess_pattern.len());
    let slacks = nw - n;
    let pattern = match shared {
        Some(p)
            if p.dim == nw + m
                && p.hessian.len() == nh
                && p.jacobian.len() == nj
                && p.slack.len() == slacks =>
        {
            p.clone()
        }
        _ => kkt_pattern(nw, &model.hess_pattern, &model.jac_pattern, &model.slack_of_row),
    };
    let analysis = kkt.analyse(&pattern);
    let fixed = &model.fixed;
    let hess_slots = (model.hess_pattern.iter().enumerate())
        .filter(|&(_, &(r, c))| !fixed[r] && !fixed[c])
        .map(|(k, _)| (pattern.hessian[k], k))
        .collect();
    let jac_slots = (model.jac_pattern.iter().enumerate())
        .filter(|&(_, &(_, c))| !fixed[c])
        .map(|(k, _)| (pattern.jacobian[k], k))
        .collect();
    let dim = nw + m;
    let mut ipm = Ipm {
        options,
        mu: options.mu_init,
        w: vec![0.0; nw],
        y: vec![0.0; m],
        zl: vec![0.0; nw],
        zu: vec![0.0; nw],
        f: 0.0,
        grad: vec![0.0; nw],
        lag: vec![0.0; nw],
        c: vec![0.0; m],
        jac: vec![0.0; nj],
        hess: vec![0.0; nh],
        values: vec![0.0; pattern.nnz()],
        diagonal: vec![0.0; nw],
        rhs: vec![0.0; dim],
        rhs_primal: vec![0.0; nw],
        sol: vec![0.0; dim],
        soc: vec![0.0; dim],
        dzl: vec![0.0; nw],
        dzu: vec![0.0; nw],
        trial: vec![0.0; nw],
        c_trial: vec![0.0; m],
        c_soc: vec![0.0; m],
        residual: vec![0.0; dim],
        delta_w_last: 0.0,
        filter: Filter::default(),
        theta_max: 0.0,
        theta_min: 0.0,
        pattern,
        hess_slots,
        jac_slots,
        model,
    };
    if analysis.is_err() {
        return Ok(ipm.finish(Status::NonFinite, 0, 0, false));
    }
    ipm.initialise(&x0, warm, push);
    if !ipm.evaluate_current() {
        return Ok(ipm.finish(Status::NonFinite, 0, 0, false));
    }
    if warm.is_none() {
        ipm.least_squares_multipliers(kkt);
    }
    let theta0 = ipm.theta(&ipm.c);
    ipm.theta_max = 1e4 * theta0.max(1.0);
    ipm.theta_min = 1e-4 * theta0.max(1.0);

    let mu_min = options.tol.min(options.compl_inf_tol) / (KAPPA_EPS + 1.0);
    let mut free_mode = options.barrier == Barrier::Adaptive;
    let mut references: Vec<f64> = Vec::new();
    let mut acceptable_count = 0;
    let mut escapes = 0;
    let mut probed = false;
    let mut shortened = 0usize;
    let mut watchdog: Option<Saved> = None;
    let mut restorations = 0;
    let mut last = (0.0, 0.0, 0.0, 0.0, 0usize); // step, δw, α_du, α_pr, trials
    let mut iter = 0;
    loop {
        let measures = ipm.measures();
        let e0 = measures.error(0.0);
        let unscaled = ipm.unscaled_errors(&measures);
        observer.event(&Event::Nlp(&Iteration {
            iter,
            objective: ipm.f / ipm.model.sf,
            inf_pr: unscaled.primal,
            inf_du: measures.dual,
            mu: ipm.mu,
            step: last.0,
            regularization: last.1,
            alpha_du: last.2,
            alpha_pr: last.3,
            line_search_trials: last.4,
            restoration: in_restoration,
        }));
        let optimal = e0 <= options.tol
            && unscaled.primal <= options.constr_viol_tol
            && unscaled.dual <= options.dual_inf_tol
            && unscaled.complementarity <= options.compl_inf_tol;
        let acceptable = ipm.acceptable_now(e0, &unscaled);
        acceptable_count = if acceptable { acceptable_count + 1 } else { 0 };
        if optimal || acceptable_count >= options.acceptable_iter {
            let status = if optimal { Status::Optimal } else { Status::Acceptable };
            // A stationary point is a minimum only with nonnegative curvature along the
            // constraints; from a saddle or a maximum, perturb and go on (twice at most).
            // Where the curvature is only zero (an inflection such as u³ at 0, or a flat
            // valley), second order cannot decide: one perturbed restart probes it, and its
            // end is the answer (back in the valley, or away to a lower point).
            // The sufficient test first: positive curvature beyond the shift implies the
            // necessary condition, so one factorisation decides at a minimum.
            let (necessary, sufficient) = if in_restoration {
                (true, true)
            } else if probed {
                let necessary = ipm.second_order(kkt, 1.0);
                (necessary, necessary)
            } else if ipm.second_order(kkt, -1.0) {
                (true, true)
            } else {
                (ipm.second_order(kkt, 1.0), false)
            };
            if sufficient {
                return Ok(ipm.finish(status, iter, restorations, false));
            }
            let round = if necessary {
                probed = true;
                3
            } else if escapes == 2 {
                return Ok(ipm.finish(Status::NotMinimum, iter, restorations, false));
            } else {
                escapes += 1;
                escapes
            };
            ipm.perturb(round);
            if !ipm.evaluate_current() {
                return Ok(ipm.finish(Status::NonFinite, iter, restorations, false));
            }
            ipm.filter.clear();
            acceptable_count = 0;
            iter += 1;
            continue;
        }
        if let Some(h) = hook.as_mut()
            && iter > 0
            && h(&mut *ipm.model.p, &ipm.w[..n])
        {
            return Ok(ipm.finish(Status::Optimal, iter, restorations, true));
        }
        let f_unscaled = ipm.f / ipm.model.sf;
        if f_unscaled < options.unbounded_below && unscaled.primal <= options.constr_viol_tol {
            return Ok(ipm.finish(Status::Unbounded, iter, restorations, false));
        }
        if ipm.w[..n].iter().any(|v| v.abs() > options.diverging_tol) {
            return Ok(ipm.finish(Status::Diverging, iter, restorations, false));
        }
        if iter >= options.max_iter {
            let status = if acceptable { Status::Acceptable } else { Status::IterationLimit };
            return Ok(ipm.finish(status, iter, restorations, false));
        }

        // The barrier parameter.
        if free_mode {
            let full = references.len() >= 4;
            let max_ref = references.iter().fold(0.0f64, |a, &b| a.max(b));
            if full && e0 > 0.9999 * max_ref {
                free_mode = false;
                ipm.mu = (0.8 * ipm.average_complementarity()).max(mu_min);
                ipm.filter.clear();
            } else {
                references.push(e0);
                if references.len() > 4 {
                    references.remove(0);
                }
                let (avg, min) = (ipm.average_complementarity(), ipm.min_complementarity());
                let xi = if avg > 0.0 { min / avg } else { 1.0 };
                let sigma = 0.1 * (0.05 * (1.0 - xi) / xi.max(1e-300)).min(2.0).powi(3);
                let mu = (sigma * avg).clamp(mu_min, 1e5);
                if mu != ipm.mu {
                    ipm.mu = mu;
                    ipm.filter.clear();
                }
            }
        } else {
            if options.barrier == Barrier::Adaptive {
                let max_ref = references.iter().fold(0.0f64, |a, &b| a.max(b));
                if e0 <= 0.9999 * max_ref {
                    free_mode = true;
                    references.clear();
                }
            }
            while ipm.mu > mu_min && measures.error(ipm.mu) <= KAPPA_EPS * ipm.mu {
                let next = (KAPPA_MU * ipm.mu).min(ipm.mu.powf(THETA_MU)).max(mu_min);
                ipm.mu = next;
                ipm.filter.clear();
            }
        }

        let mut alpha_max = 1.0;
        let outcome = match ipm.direction(kkt) {
            Some(delta_w) => {
                last.1 = delta_w;
                alpha_max = ipm.primal_max_step(&ipm.sol[..nw]);
                match &watchdog {
                    Some(_) => ipm.full_step().map(|(a, d)| (a, d, 1)),
                    None => ipm.line_search(kkt),
                }
            }
            None => None,
        };
        if outcome.is_none()
            && let Some(wd) = watchdog.take()
        {
            // The watchdog's trial went nowhere: back to where it started.
            ipm.restore_point(&wd);
            if !ipm.evaluate_current() {
                return Ok(ipm.finish(Status::NonFinite, iter, restorations, false));
            }
            iter += 1;
            continue;
        }
        match outcome {
            Some((alpha_pr, alpha_du, trials)) => {
                last = (ipm.step_norm(alpha_pr), last.1, alpha_du, alpha_pr, trials);
                if !ipm.evaluate_current() {
                    return Ok(ipm.finish(Status::NonFinite, iter + 1, restorations, false));
                }
                // The watchdog (IPOPT's): after 10 shortened steps in a row, take up to 3
                // full steps; keep them if they improve on where it started, else go back.
                if let Some(wd) = &mut watchdog {
                    if wd.mu != ipm.mu || ipm.improves_on(wd.theta, wd.phi) {
                        watchdog = None;
                    } else {
                        wd.trials += 1;
                        if wd.trials >= WATCHDOG_TRIALS {
                            let wd = watchdog.take().expect("watchdog active");
                            ipm.restore_point(&wd);
                            if !ipm.evaluate_current() {
                                return Ok(ipm.finish(Status::NonFinite, iter + 1, restorations, false));
                            }
                            shortened = 0;
                        }
                    }
                } else {
                    shortened = if alpha_pr < alpha_max * (1.0 - 1e-12) { shortened + 1 } else { 0 };
                    if shortened >= WATCHDOG_TRIGGER {
                        shortened = 0;
                        watchdog = Some(ipm.save_point());
                    }
                }
            }
            None => {
                // The line search (or the factorisation) failed.
                if acceptable {
                    return Ok(ipm.finish(Status::Acceptable, iter, restorations, false));
                }
                if !options.restoration || in_restoration || m == 0 {
                    return Ok(ipm.finish(Status::RestorationFailed, iter, restorations, false));
                }
                restorations += 1;
                match ipm.restore(observer, iter) {
                    Ok(used) => {
                        iter += used;
                        if !ipm.evaluate_current() {
                            return Ok(ipm.finish(Status::NonFinite, iter, restorations, false));
                        }
                        ipm.least_squares_multipliers(kkt);
                        last = (0.0, 0.0, 0.0, 0.0, 0);
                    }
                    Err(status) => return Ok(ipm.finish(status, iter, restorations, false)),
                }
            }
        }
        iter += 1;
    }
}

impl<P: Problem + ?Sized> Ipm<'_, '_, P> {
    fn save_point(&self) -> Saved {
        Saved {
            w: self.w.clone(),
            y: self.y.clone(),
            zl: self.zl.clone(),
            zu: self.zu.clone(),
            theta: self.theta(&self.c),
            phi: self.barrier(self.f, &self.w),
            mu: self.mu,
            trials: 0,
        }
    }

    fn restore_point(&mut self, s: &Saved) {
        self.w.copy_from_slice(&s.w);
        self.y.copy_from_slice(&s.y);
        self.zl.copy_from_slice(&s.zl);
        self.zu.copy_from_slice(&s.zu);
    }

    fn initialise(&mut self, x0: &[f64], warm: Option<&Multipliers>, push: f64) {
        let n = self.model.n;
        for i in 0..n {
            self.w[i] = if self.model.fixed[i] {
                self.model.x_l[i]
            } else {
                push_inside(x0[i], self.model.lower[i], self.model.upper[i], push)
            };
        }
        self.model.slacks_for(&mut self.w);
        for i in 0..self.model.nw {
            let fixed = self.model.fixed[i];
            self.zl[i] = if !fixed && self.model.lower[i].is_finite() { 1.0 } else { 0.0 };
            self.zu[i] = if !fixed && self.model.upper[i].is_finite() { 1.0 } else { 0.0 };
        }
        if let Some(mult) = warm {
            let sf = self.model.sf;
            for j in 0..self.model.m {
                self.y[j] = mult.y[j] * sf / self.model.sc[j];
            }
            for i in 0..n {
                if self.zl[i] > 0.0 {
                    self.zl[i] = (mult.z_l[i] * sf).max(self.mu * 1e-2);
                }
                if self.zu[i] > 0.0 {
                    self.zu[i] = (mult.z_u[i] * sf).max(self.mu * 1e-2);
                }
            }
            // Slack bound multipliers from the constraint multipliers: y = z_u − z_l.
            for j in 0..self.model.m {
                if let Some(k) = self.model.slack_of_row[j] {
                    if self.zl[k] > 0.0 {
                        self.zl[k] = (-self.y[j]).max(self.mu * 1e-2);
                    }
                    if self.zu[k] > 0.0 {
                        self.zu[k] = self.y[j].max(self.mu * 1e-2);
                    }
                }
            }
        }
    }

    /// f, ∇f, c and the Jacobian at `w`; false when any is not finite.
    fn evaluate_current(&mut self) -> bool {
        let n = self.model.n;
        self.f = self.model.objective(&self.w);
        self.model.gradient(&self.w, &mut self.grad);
        self.model.constraints(&self.w, &mut self.c);
        self.model.jacobian(&self.w[..n], &mut self.jac);
        self.update_lagrangian_gradient();
        self.f.is_finite()
            && self.grad.iter().all(|v| v.is_finite())
            && self.c.iter().all(|v| v.is_finite())
            && self.jac.iter().all(|v| v.is_finite())
    }

    fn theta(&self, c: &[f64]) -> f64 {
        c.iter().map(|v| v.abs()).sum()
    }

    fn barrier(&self, f: f64, w: &[f64]) -> f64 {
        self.model.barrier(f, w, self.mu)
    }

    /// `∇φ_μ + J_cᵀy` into `rhs_primal` (zero on fixed variables).
    fn barrier_gradient_plus_jty(&mut self) {
        let mu = self.mu;
        self.rhs_primal.copy_from_slice(&self.lag);
        for i in 0..self.model.nw {
            if self.model.fixed[i] {
                self.rhs_primal[i] = 0.0;
                continue;
            }
            let (l, u) = (self.model.lower[i], self.model.upper[i]);
            if l.is_finite() {
                self.rhs_primal[i] -= mu / (self.w[i] - l);
                if !u.is_finite() {
                    self.rhs_primal[i] += KAPPA_D * mu;
                }
            }
            if u.is_finite() {
                self.rhs_primal[i] += mu / (u - self.w[i]);
                if !l.is_finite() {
                    self.rhs_primal[i] -= KAPPA_D * mu;
                }
            }
        }
    }

    fn dual_residual(&self, i: usize) -> f64 {
        if self.model.fixed[i] { 0.0 } else { self.lag[i] - self.zl[i] + self.zu[i] }
    }

    fn dual_inf(&self) -> f64 {
        (0..self.model.nw).map(|i| self.dual_residual(i).abs()).fold(0.0, f64::max)
    }

    /// `lag = ∇f + J_cᵀy`, after `w` or `y` change.
    fn update_lagrangian_gradient(&mut self) {
        self.lag.copy_from_slice(&self.grad);
        self.model.add_jt(&self.jac, &self.y, &mut self.lag);
    }

    /// The parts of the optimality error at the current point.
    fn measures(&self) -> Measures {
        let (mut z1, mut count, mut compl_min, mut compl_max) = (0.0, 0usize, f64::INFINITY, 0.0f64);
        for i in 0..self.model.nw {
            if self.model.fixed[i] {
                continue;
            }
            if self.model.lower[i].is_finite() {
                let p = (self.w[i] - self.model.lower[i]) * self.zl[i];
                (compl_min, compl_max) = (compl_min.min(p), compl_max.max(p));
                z1 += self.zl[i];
                count += 1;
            }
            if self.model.upper[i].is_finite() {
                let p = (self.model.upper[i] - self.w[i]) * self.zu[i];
                (compl_min, compl_max) = (compl_min.min(p), compl_max.max(p));
                z1 += self.zu[i];
                count += 1;
            }
        }
        let y1: f64 = self.y.iter().map(|v| v.abs()).sum();
        let m = self.model.m;
        Measures {
            dual: self.dual_inf(),
            primal: self.c.iter().fold(0.0f64, |a, v| a.max(v.abs())),
            primal_unscaled: (0..m).map(|j| self.c[j].abs() / self.model.sc[j]).fold(0.0, f64::max),
            compl_min,
            compl_max,
            count,
            sd: S_MAX.max((y1 + z1) / ((m + count).max(1)) as f64) / S_MAX,
            sc: S_MAX.max(z1 / (count.max(1)) as f64) / S_MAX,
        }
    }

    fn unscaled_errors(&self, measures: &Measures) -> Errors {
        let sf = self.model.sf;
        Errors {
            primal: measures.primal_unscaled,
            dual: measures.dual / sf,
            complementarity: measures.compl_max / sf,
            overall: measures.error(0.0),
        }
    }

    fn acceptable_now(&self, e0: f64, unscaled: &Errors) -> bool {
        e0 <= self.options.acceptable_tol
            && unscaled.primal <= self.options.acceptable_constr_viol_tol
            && unscaled.dual <= 1e10
            && unscaled.complementarity <= 1e-2
    }

    fn complementarities(&self) -> impl Iterator<Item = f64> + '_ {
        (0..self.model.nw).flat_map(move |i| {
            let fixed = self.model.fixed[i];
            let l = (!fixed && self.model.lower[i].is_finite())
                .then(|| (self.w[i] - self.model.lower[i]) * self.zl[i]);
            let u = (!fixed && self.model.upper[i].is_finite())
                .then(|| (self.model.upper[i] - self.w[i]) * self.zu[i]);
            l.into_iter().chain(u)
        })
    }

    fn average_complementarity(&self) -> f64 {
        let (sum, count) = self.complementarities().fold((0.0, 0usize), |(s, c), v| (s + v, c + 1));
        if count == 0 { 0.0 } else { sum / count as f64 }
    }

    fn min_complementarity(&self) -> f64 {
        self.complementarities().fold(f64::INFINITY, f64::min)
    }

    /// Moves `x` by 1e-3 (relative) in a fixed pattern of signs, inside the bounds.
    fn perturb(&mut self, round: usize) {
        let n = self.model.n;
        for i in 0..n {
            if self.model.fixed[i] {
                continue;
            }
            let phase = ((i + 7 * round) as f64 * 0.618_033_988_75).fract();
            let sign = if phase < 0.5 { -1.0 } else { 1.0 };
            let v = self.w[i] + sign * 1e-3 * self.w[i].abs().max(1.0);
            self.w[i] = push_inside(v, self.model.lower[i], self.model.upper[i], 1e-3);
        }
        self.model.slacks_for(&mut self.w);
    }

    /// The restoration phase: minimise the infeasibility near the current point until the
    /// filter accepts a point. Returns the iterations it took, or the final status.
    fn restore(&mut self, observer: &mut dyn Observer, iter: usize) -> Result<usize, Status> {
        let theta = self.theta(&self.c);
        let n = self.model.n;
        let mu = self.mu;
        let phi = self.barrier(self.f, &self.w);
        self.filter.add(theta, phi);
        let result = restoration::restore(
            &mut self.model,
            &self.w,
            mu,
            &self.filter,
            theta,
            self.options,
            self.options.max_iter.saturating_sub(iter),
            observer,
        );
        match result {
            restoration::Result::Restored { x, iterations } => {
                self.w[..n].copy_from_slice(&x);
                self.model.slacks_for(&mut self.w);
                for i in 0..self.model.nw {
                    if self.model.fixed[i] {
                        continue;
                    }
                    if self.model.lower[i].is_finite() {
                        self.zl[i] = mu / (self.w[i] - self.model.lower[i]);
                    }
                    if self.model.upper[i].is_finite() {
                        self.zu[i] = mu / (self.model.upper[i] - self.w[i]);
                    }
                }
                Ok(iterations)
            }
            restoration::Result::Infeasible { x } => {
                self.w[..n].copy_from_slice(&x);
                self.model.slacks_for(&mut self.w);
                let _ = self.evaluate_current();
                Err(Status::Infeasible { violated: self.violated() })
            }
            restoration::Result::Failed => Err(Status::RestorationFailed),
        }
    }

    /// Rows whose unscaled violation exceeds the tolerance.
    fn violated(&mut self) -> Vec<usize> {
        let n = self.model.n;
        let mut g = vec![0.0; self.model.m];
        self.model.p.constraints(&self.w[..n], &mut g);
        let (mut l, mut u) = (vec![0.0; n], vec![0.0; n]);
        let (mut gl, mut gu) = (vec![0.0; self.model.m], vec![0.0; self.model.m]);
        self.model.p.bounds(&mut l, &mut u, &mut gl, &mut gu);
        let tol = self.options.constr_viol_tol;
        (0..self.model.m)
            .filter(|&j| {
                let lo = if finite_bound(gl[j]) { gl[j] - g[j] } else { 0.0 };
                let hi = if finite_bound(gu[j]) { g[j] - gu[j] } else { 0.0 };
                lo.max(hi) > tol
            })
            .collect()
    }

    /// The report, in the user's scaling.
    fn finish(&mut self, status: Status, iterations: usize, restorations: usize, stopped: bool) -> Outcome {
        let (n, m) = (self.model.n, self.model.m);
        let x = self.w[..n].to_vec();
        let objective = self.model.p.objective(&x);
        let mut constraints = vec![0.0; m];
        self.model.p.constraints(&x, &mut constraints);
        let sf = self.model.sf;
        let y: Vec<f64> = (0..m).map(|j| self.y[j] * self.model.sc[j] / sf).collect();
        let mut z_l: Vec<f64> = self.zl[..n].iter().map(|z| z / sf).collect();
        let mut z_u: Vec<f64> = self.zu[..n].iter().map(|z| z / sf).collect();
        if self.model.fixed.iter().any(|&f| f) {
            // A fixed variable's multiplier is what stationarity asks of it.
            let mut r = vec![0.0; n];
            self.model.p.gradient(&x, &mut r);
            let mut jac = vec![0.0; self.model.jac_pattern.len()];
            self.model.p.jacobian(&x, &mut jac);
            for (k, &(row, col)) in self.model.jac_pattern.iter().enumerate() {
                r[col] += jac[k] * y[row];
            }
            for i in 0..n {
                if self.model.fixed[i] {
                    z_l[i] = r[i].max(0.0);
                    z_u[i] = (-r[i]).max(0.0);
                }
            }
        }
        let errors = if self.c.iter().all(|v| v.is_finite()) {
            self.unscaled_errors(&self.measures())
        } else {
            Errors::default()
        };
        Outcome {
            report: Report {
                status,
                x,
                objective,
                constraints,
                multipliers: Multipliers { y, z_l, z_u },
                iterations,
                restorations,
                errors,
                mu: self.mu,
            },
            stopped,
        }
    }
}

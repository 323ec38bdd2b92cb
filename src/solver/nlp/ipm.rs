//! The interior-point iteration (Wächter & Biegler 2006; constants from IPOPT).
//!
//! Internally the problem is `min f(w)` s.t. `c(w) = 0`, `l ≤ w ≤ u` with `w = (x, s)`: a
//! slack `s` for each constraint row with two different bounds (`c = g − s`), none for an
//! equality row (`c = g − g_l`). Objective and rows are scaled ([`Model`]); fixed variables
//! are held (their KKT rows are the identity).

// Parallel arrays (w, its bounds, z, the step) are indexed together throughout.
#![allow(clippy::needless_range_loop)]

use super::kkt::{Inertia, KktPattern, KktSolver};
use super::restoration;
use super::{
    Barrier, Errors, INFINITY, InvalidProblem, Iteration, Multipliers, Options, Problem, Report, Start,
    Status,
};
use crate::solver::{Event, Observer};

const KAPPA_EPS: f64 = 10.0;
const KAPPA_MU: f64 = 0.2;
const THETA_MU: f64 = 1.5;
const TAU_MIN: f64 = 0.99;
const KAPPA_SIGMA: f64 = 1e10;
const KAPPA_D: f64 = 1e-5;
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
const BOUND_RELAX: f64 = 1e-8;

/// The user's problem as the iteration sees it: scaled, with slacks, fixed variables marked.
pub(super) struct Model<'p, P: Problem + ?Sized> {
    pub p: &'p mut P,
    pub n: usize,
    pub m: usize,
    pub nw: usize,
    /// Per row: its slack (as an index into `w`) or none for an equality.
    pub slack_of_row: Vec<Option<usize>>,
    /// Per row: the scaled right-hand side of an equality.
    pub target: Vec<f64>,
    /// Scaled constraint bounds per row (as given, not relaxed).
    pub g_l: Vec<f64>,
    pub g_u: Vec<f64>,
    /// Bounds on `w`, relaxed; ±∞ where absent.
    pub lower: Vec<f64>,
    pub upper: Vec<f64>,
    /// The user's variable bounds, unrelaxed.
    pub x_l: Vec<f64>,
    pub x_u: Vec<f64>,
    pub fixed: Vec<bool>,
    pub sf: f64,
    pub sc: Vec<f64>,
    pub jac_pattern: Vec<(usize, usize)>,
    pub hess_pattern: Vec<(usize, usize)>,
    g_buf: Vec<f64>,
    lam_buf: Vec<f64>,
}

fn finite_bound(b: f64) -> bool {
    b.abs() < INFINITY
}

impl<'p, P: Problem + ?Sized> Model<'p, P> {
    pub fn new(p: &'p mut P, x0: &[f64]) -> Result<Self, InvalidProblem> {
        let (n, m) = p.dimensions();
        if x0.len() != n {
            return Err(InvalidProblem(format!("the start has {} values for {n} variables", x0.len())));
        }
        let (mut x_l, mut x_u, mut g_l, mut g_u) = (vec![0.0; n], vec![0.0; n], vec![0.0; m], vec![0.0; m]);
        p.bounds(&mut x_l, &mut x_u, &mut g_l, &mut g_u);
        for i in 0..n {
            if x_l[i].is_nan() || x_u[i].is_nan() || x_l[i] > x_u[i] {
                return Err(InvalidProblem(format!("variable {i} has bounds [{}, {}]", x_l[i], x_u[i])));
            }
        }
        for j in 0..m {
            if g_l[j].is_nan()
                || g_u[j].is_nan()
                || g_l[j] > g_u[j]
                || (g_l[j] == g_u[j] && !finite_bound(g_l[j]))
            {
                return Err(InvalidProblem(format!("constraint {j} has bounds [{}, {}]", g_l[j], g_u[j])));
            }
        }
        let jac_pattern = p.jacobian_pattern();
        if let Some(&(r, c)) = jac_pattern.iter().find(|&&(r, c)| r >= m || c >= n) {
            return Err(InvalidProblem(format!("Jacobian entry ({r}, {c}) outside {m}×{n}")));
        }
        let hess_pattern = p.hessian_pattern();
        if let Some(&(r, c)) = hess_pattern.iter().find(|&&(r, c)| r >= n || c >= n) {
            return Err(InvalidProblem(format!("Hessian entry ({r}, {c}) outside {n}×{n}")));
        }
        let mut slack_of_row = vec![None; m];
        let mut nw = n;
        for j in 0..m {
            if g_l[j] != g_u[j] {
                slack_of_row[j] = Some(nw);
                nw += 1;
            }
        }
        let fixed: Vec<bool> = (0..nw).map(|i| i < n && x_l[i] == x_u[i]).collect();
        Ok(Model {
            p,
            n,
            m,
            nw,
            slack_of_row,
            target: g_l.clone(),
            g_l,
            g_u,
            lower: vec![f64::NEG_INFINITY; nw],
            upper: vec![f64::INFINITY; nw],
            x_l,
            x_u,
            fixed,
            sf: 1.0,
            sc: vec![1.0; m],
            jac_pattern,
            hess_pattern,
            g_buf: vec![0.0; m],
            lam_buf: vec![0.0; m],
        })
    }

    /// Scales from the gradients at the start (IPOPT's gradient-based scaling), then sets
    /// the bounds of `w` in the scaled problem, relaxed slightly.
    pub fn set_scaling(&mut self, x0: &[f64], scaling: bool) {
        if scaling {
            let mut grad = vec![0.0; self.n];
            self.p.gradient(x0, &mut grad);
            let gmax = grad.iter().fold(0.0f64, |a, g| a.max(g.abs()));
            if gmax.is_finite() {
                self.sf = (100.0 / gmax).clamp(1e-8, 1.0);
            }
            let mut jac = vec![0.0; self.jac_pattern.len()];
            self.p.jacobian(x0, &mut jac);
            let mut rmax = vec![0.0f64; self.m];
            for (k, &(r, _)) in self.jac_pattern.iter().enumerate() {
                rmax[r] = rmax[r].max(jac[k].abs());
            }
            for j in 0..self.m {
                if rmax[j].is_finite() {
                    self.sc[j] = (100.0 / rmax[j]).clamp(1e-8, 1.0);
                }
            }
        }
        let relax = |b: f64, sign: f64| b + sign * BOUND_RELAX * b.abs().max(1.0);
        for i in 0..self.n {
            if self.fixed[i] {
                self.lower[i] = self.x_l[i];
                self.upper[i] = self.x_u[i];
                continue;
            }
            if finite_bound(self.x_l[i]) {
                self.lower[i] = relax(self.x_l[i], -1.0);
            }
            if finite_bound(self.x_u[i]) {
                self.upper[i] = relax(self.x_u[i], 1.0);
            }
        }
        for j in 0..self.m {
            let s = self.sc[j];
            self.g_l[j] = if finite_bound(self.g_l[j]) { self.g_l[j] * s } else { f64::NEG_INFINITY };
            self.g_u[j] = if finite_bound(self.g_u[j]) { self.g_u[j] * s } else { f64::INFINITY };
            self.target[j] = self.g_l[j];
            if let Some(k) = self.slack_of_row[j] {
                if self.g_l[j].is_finite() {
                    self.lower[k] = relax(self.g_l[j], -1.0);
                }
                if self.g_u[j].is_finite() {
                    self.upper[k] = relax(self.g_u[j], 1.0);
                }
            }
        }
    }

    pub fn objective(&mut self, w: &[f64]) -> f64 {
        self.sf * self.p.objective(&w[..self.n])
    }

    pub fn gradient(&mut self, w: &[f64], out: &mut [f64]) {
        self.p.gradient(&w[..self.n], &mut out[..self.n]);
        for g in &mut out[..self.n] {
            *g *= self.sf;
        }
        out[self.n..].fill(0.0);
    }

    /// Scaled `g(x)` (no slacks).
    pub fn scaled_g(&mut self, x: &[f64], out: &mut [f64]) {
        self.p.constraints(x, out);
        for (g, s) in out.iter_mut().zip(&self.sc) {
            *g *= s;
        }
    }

    pub fn constraints(&mut self, w: &[f64], out: &mut [f64]) {
        let mut g = std::mem::take(&mut self.g_buf);
        self.scaled_g(&w[..self.n], &mut g);
        for j in 0..self.m {
            out[j] = match self.slack_of_row[j] {
                Some(k) => g[j] - w[k],
                None => g[j] - self.target[j],
            };
        }
        self.g_buf = g;
    }

    pub fn jacobian(&mut self, x: &[f64], out: &mut [f64]) {
        self.p.jacobian(x, out);
        for (v, &(r, _)) in out.iter_mut().zip(&self.jac_pattern) {
            *v *= self.sc[r];
        }
    }

    /// The Hessian of the scaled Lagrangian `σ·sf·f + Σ yⱼ·scⱼ·gⱼ`.
    pub fn hessian(&mut self, x: &[f64], sigma: f64, y: &[f64], out: &mut [f64]) {
        for j in 0..self.m {
            self.lam_buf[j] = y[j] * self.sc[j];
        }
        let lam = std::mem::take(&mut self.lam_buf);
        self.p.hessian(x, sigma * self.sf, &lam, out);
        self.lam_buf = lam;
    }

    /// `out += J_cᵀ·y` (user entries and the slacks' −1).
    pub fn add_jt(&self, jac: &[f64], y: &[f64], out: &mut [f64]) {
        for (k, &(r, c)) in self.jac_pattern.iter().enumerate() {
            out[c] += jac[k] * y[r];
        }
        for j in 0..self.m {
            if let Some(k) = self.slack_of_row[j] {
                out[k] -= y[j];
            }
        }
    }

    /// The barrier function at `w` (∞ outside the bounds).
    pub fn barrier(&self, f: f64, w: &[f64], mu: f64) -> f64 {
        let mut phi = f;
        for i in 0..self.nw {
            if self.fixed[i] {
                continue;
            }
            let (l, u) = (self.lower[i], self.upper[i]);
            if l.is_finite() {
                let d = w[i] - l;
                if d <= 0.0 {
                    return f64::INFINITY;
                }
                phi -= mu * d.ln();
                if !u.is_finite() {
                    phi += KAPPA_D * mu * d;
                }
            }
            if u.is_finite() {
                let d = u - w[i];
                if d <= 0.0 {
                    return f64::INFINITY;
                }
                phi -= mu * d.ln();
                if !l.is_finite() {
                    phi += KAPPA_D * mu * d;
                }
            }
        }
        phi
    }

    /// Slack values for `x` that satisfy the inequality rows where possible, strictly
    /// inside their bounds.
    pub fn slacks_for(&mut self, w: &mut [f64]) {
        let mut g = std::mem::take(&mut self.g_buf);
        self.scaled_g(&w[..self.n], &mut g);
        for j in 0..self.m {
            if let Some(k) = self.slack_of_row[j] {
                w[k] = push_inside(g[j], self.lower[k], self.upper[k], 1e-2);
            }
        }
        self.g_buf = g;
    }
}

/// `v` moved strictly inside `[l, u]` by IPOPT's push rule (κ₁ = κ₂ = `push`).
fn push_inside(v: f64, l: f64, u: f64, push: f64) -> f64 {
    let (mut lo, mut hi) = (l, u);
    if l.is_finite() {
        let p = push * l.abs().max(1.0);
        let p = if u.is_finite() { p.min(push * (u - l)) } else { p };
        lo = l + p;
    }
    if u.is_finite() {
        let p = push * u.abs().max(1.0);
        let p = if l.is_finite() { p.min(push * (u - l)) } else { p };
        hi = u - p;
    }
    if lo > hi {
        return 0.5 * (l + u);
    }
    v.clamp(lo, hi)
}

/// The filter: pairs (θ, φ) that trial points must improve on.
#[derive(Default)]
pub(super) struct Filter(Vec<(f64, f64)>);

impl Filter {
    pub fn acceptable(&self, theta: f64, phi: f64) -> bool {
        self.0.iter().all(|&(t, p)| theta < t || phi < p)
    }
    fn add(&mut self, theta: f64, phi: f64) {
        self.0.retain(|&(t, p)| !(theta <= t && phi <= p));
        self.0.push((theta, phi));
    }
    fn clear(&mut self) {
        self.0.clear();
    }
}

/// The state of one solve.
struct Ipm<'a, 'p, P: Problem + ?Sized> {
    model: Model<'p, P>,
    options: &'a Options,
    pattern: KktPattern,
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
    rhs: Vec<f64>,
    rhs_primal: Vec<f64>,
    sol: Vec<f64>,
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

pub(super) fn run<P: Problem + ?Sized>(
    problem: &mut P,
    start: &Start,
    options: &Options,
    kkt: &mut dyn KktSolver,
    observer: &mut dyn Observer,
    hook: Option<Hook<'_, P>>,
) -> Result<Report, InvalidProblem> {
    Ok(solve(problem, start, options, kkt, observer, hook, false)?.report)
}

pub(super) fn solve<P: Problem + ?Sized>(
    problem: &mut P,
    start: &Start,
    options: &Options,
    kkt: &mut dyn KktSolver,
    observer: &mut dyn Observer,
    mut hook: Option<Hook<'_, P>>,
    in_restoration: bool,
) -> Result<Outcome, InvalidProblem> {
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
    let slacks: Vec<(usize, usize)> = (0..m).filter_map(|j| model.slack_of_row[j].map(|k| (j, k))).collect();
    let pattern = KktPattern::new(nw, m, &model.hess_pattern, &model.jac_pattern, &slacks);
    let analysis = kkt.analyse(&pattern);
    let (nj, nh) = (model.jac_pattern.len(), model.hess_pattern.len());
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
        rhs: vec![0.0; dim],
        rhs_primal: vec![0.0; nw],
        sol: vec![0.0; dim],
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
    let mut restorations = 0;
    let mut last = (0.0, 0.0, 0.0, 0.0, 0usize); // step, δw, α_du, α_pr, trials
    let mut iter = 0;
    loop {
        let e0 = ipm.error(0.0);
        let unscaled = ipm.unscaled_errors();
        observer.event(&Event::Nlp(&Iteration {
            iter,
            objective: ipm.f / ipm.model.sf,
            inf_pr: unscaled.primal,
            inf_du: ipm.dual_inf(),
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
        if optimal {
            return Ok(ipm.finish(Status::Optimal, iter, restorations, false));
        }
        let acceptable = ipm.acceptable_now(e0, &unscaled);
        acceptable_count = if acceptable { acceptable_count + 1 } else { 0 };
        if acceptable_count >= options.acceptable_iter {
            return Ok(ipm.finish(Status::Acceptable, iter, restorations, false));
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
            while ipm.mu > mu_min && ipm.error(ipm.mu) <= KAPPA_EPS * ipm.mu {
                let next = (KAPPA_MU * ipm.mu).min(ipm.mu.powf(THETA_MU)).max(mu_min);
                ipm.mu = next;
                ipm.filter.clear();
            }
        }

        let outcome = match ipm.direction(kkt) {
            Some(delta_w) => {
                last.1 = delta_w;
                ipm.line_search(kkt)
            }
            None => None,
        };
        match outcome {
            Some((alpha_pr, alpha_du, trials)) => {
                last = (ipm.step_norm(alpha_pr), last.1, alpha_du, alpha_pr, trials);
                if !ipm.evaluate_current() {
                    return Ok(ipm.finish(Status::NonFinite, iter + 1, restorations, false));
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

impl<'a, 'p, P: Problem + ?Sized> Ipm<'a, 'p, P> {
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

    /// The scaled optimality error `E_μ`.
    fn error(&self, mu: f64) -> f64 {
        let nw = self.model.nw;
        let m = self.model.m;
        let dual = self.dual_inf();
        let primal = self.c.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        let mut compl = 0.0f64;
        let mut z1 = 0.0;
        let mut nz = 0usize;
        for i in 0..nw {
            if self.zl[i] > 0.0 || (self.model.lower[i].is_finite() && !self.model.fixed[i]) {
                compl = compl.max(((self.w[i] - self.model.lower[i]) * self.zl[i] - mu).abs());
                z1 += self.zl[i];
                nz += 1;
            }
            if self.zu[i] > 0.0 || (self.model.upper[i].is_finite() && !self.model.fixed[i]) {
                compl = compl.max(((self.model.upper[i] - self.w[i]) * self.zu[i] - mu).abs());
                z1 += self.zu[i];
                nz += 1;
            }
        }
        let y1: f64 = self.y.iter().map(|v| v.abs()).sum();
        let sd = (S_MAX.max((y1 + z1) / ((m + nz).max(1)) as f64)) / S_MAX;
        let scc = (S_MAX.max(z1 / (nz.max(1)) as f64)) / S_MAX;
        (dual / sd).max(primal).max(compl / scc)
    }

    fn unscaled_errors(&self) -> Errors {
        let primal = (0..self.model.m).map(|j| self.c[j].abs() / self.model.sc[j]).fold(0.0, f64::max);
        let sf = self.model.sf;
        let mut compl = 0.0f64;
        for i in 0..self.model.nw {
            if self.model.fixed[i] {
                continue;
            }
            if self.model.lower[i].is_finite() {
                compl = compl.max((self.w[i] - self.model.lower[i]) * self.zl[i]);
            }
            if self.model.upper[i].is_finite() {
                compl = compl.max((self.model.upper[i] - self.w[i]) * self.zu[i]);
            }
        }
        Errors { primal, dual: self.dual_inf() / sf, complementarity: compl / sf, overall: self.error(0.0) }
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

    /// Least-squares constraint multipliers, `[I Jᵀ; J 0]`, discarded when large (IPOPT).
    fn least_squares_multipliers(&mut self, kkt: &mut dyn KktSolver) {
        self.y.fill(0.0);
        self.try_least_squares(kkt);
        self.update_lagrangian_gradient();
    }

    fn try_least_squares(&mut self, kkt: &mut dyn KktSolver) {
        let (nw, m) = (self.model.nw, self.model.m);
        if m == 0 {
            return;
        }
        self.values.fill(0.0);
        for i in 0..nw {
            self.values[self.pattern.diagonal[i]] = 1.0;
        }
        self.fill_jacobian();
        for j in 0..m {
            self.values[self.pattern.diagonal[nw + j]] = -1e-8;
        }
        let expected = Inertia { positive: nw, negative: m, zero: 0 };
        if kkt.factor(&self.pattern, &self.values) != Ok(expected) {
            return;
        }
        for i in 0..nw {
            self.rhs[i] = if self.model.fixed[i] { 0.0 } else { -(self.grad[i] - self.zl[i] + self.zu[i]) };
        }
        self.rhs[nw..].fill(0.0);
        kkt.solve(&mut self.rhs);
        let y = &self.rhs[nw..];
        if y.iter().all(|v| v.is_finite() && v.abs() <= 1e3) {
            self.y.copy_from_slice(y);
        }
    }

    fn fill_jacobian(&mut self) {
        for (k, &(_, col)) in self.model.jac_pattern.iter().enumerate() {
            if !self.model.fixed[col] {
                self.values[self.pattern.jacobian[k]] += self.jac[k];
            }
        }
        for &s in &self.pattern.slack {
            self.values[s] += -1.0;
        }
    }

    fn assemble(&mut self, delta_w: f64, delta_c: f64) {
        let (nw, m) = (self.model.nw, self.model.m);
        self.values.fill(0.0);
        for (k, &(r, c)) in self.model.hess_pattern.iter().enumerate() {
            if !self.model.fixed[r] && !self.model.fixed[c] {
                self.values[self.pattern.hessian[k]] += self.hess[k];
            }
        }
        self.fill_jacobian();
        for i in 0..nw {
            let d = self.pattern.diagonal[i];
            if self.model.fixed[i] {
                self.values[d] = 1.0;
                continue;
            }
            let mut sigma = delta_w;
            if self.model.lower[i].is_finite() {
                sigma += self.zl[i] / (self.w[i] - self.model.lower[i]);
            }
            if self.model.upper[i].is_finite() {
                sigma += self.zu[i] / (self.model.upper[i] - self.w[i]);
            }
            self.values[d] += sigma;
        }
        for j in 0..m {
            self.values[self.pattern.diagonal[nw + j]] -= delta_c;
        }
    }

    /// The Newton direction into `sol` (and `dzl`, `dzu`), with inertia correction.
    /// Returns δw, or None when no shift makes the inertia right.
    fn direction(&mut self, kkt: &mut dyn KktSolver) -> Option<f64> {
        let (nw, m) = (self.model.nw, self.model.m);
        let n = self.model.n;
        self.model.hessian(&self.w[..n], 1.0, &self.y, &mut self.hess);
        if !self.hess.iter().all(|v| v.is_finite()) {
            return None;
        }
        // δc > 0 always: the unpivoted LDLᵀ needs a quasi-definite matrix.
        let delta_c = 1e-8 * self.mu.powf(0.25);
        let expected = Inertia { positive: nw, negative: m, zero: 0 };
        let mut delta_w = 0.0;
        let mut first = true;
        loop {
            self.assemble(delta_w, delta_c);
            let ok = kkt.factor(&self.pattern, &self.values) == Ok(expected);
            if ok {
                break;
            }
            if first {
                delta_w = if self.delta_w_last == 0.0 { 1e-4 } else { (self.delta_w_last / 3.0).max(1e-20) };
                first = false;
            } else {
                delta_w *= if self.delta_w_last == 0.0 { 100.0 } else { 8.0 };
            }
            if delta_w > 1e20 {
                return None;
            }
        }
        if delta_w > 0.0 {
            self.delta_w_last = delta_w;
        }
        self.barrier_gradient_plus_jty();
        for i in 0..nw {
            self.rhs[i] = -self.rhs_primal[i];
        }
        for j in 0..m {
            self.rhs[nw + j] = -self.c[j];
        }
        self.solve_refined(kkt);
        if !self.sol.iter().all(|v| v.is_finite()) {
            return None;
        }
        self.bound_directions();
        Some(delta_w)
    }

    /// Solves `K·sol = rhs` with up to two steps of iterative refinement.
    fn solve_refined(&mut self, kkt: &mut dyn KktSolver) {
        self.sol.copy_from_slice(&self.rhs);
        kkt.solve(&mut self.sol);
        let scale = self.rhs.iter().fold(1.0f64, |a, v| a.max(v.abs()));
        for _ in 0..2 {
            self.pattern.multiply(&self.values, &self.sol, &mut self.residual);
            let mut worst = 0.0f64;
            for (r, b) in self.residual.iter_mut().zip(&self.rhs) {
                *r = b - *r;
                worst = worst.max(r.abs());
            }
            if worst <= 1e-12 * scale {
                break;
            }
            kkt.solve(&mut self.residual);
            for (s, r) in self.sol.iter_mut().zip(&self.residual) {
                *s += r;
            }
        }
    }

    fn bound_directions(&mut self) {
        let mu = self.mu;
        for i in 0..self.model.nw {
            let dw = self.sol[i];
            self.dzl[i] = 0.0;
            self.dzu[i] = 0.0;
            if self.model.fixed[i] {
                continue;
            }
            if self.model.lower[i].is_finite() {
                let d = self.w[i] - self.model.lower[i];
                self.dzl[i] = mu / d - self.zl[i] - self.zl[i] / d * dw;
            }
            if self.model.upper[i].is_finite() {
                let d = self.model.upper[i] - self.w[i];
                self.dzu[i] = mu / d - self.zu[i] + self.zu[i] / d * dw;
            }
        }
    }

    fn tau(&self) -> f64 {
        TAU_MIN.max(1.0 - self.mu)
    }

    /// The largest step in (0, 1] that keeps `w` inside its bounds by the fraction τ.
    fn primal_max_step(&self, dw: &[f64]) -> f64 {
        let tau = self.tau();
        let mut alpha = 1.0f64;
        for i in 0..self.model.nw {
            if self.model.fixed[i] {
                continue;
            }
            let d = dw[i];
            if d < 0.0 && self.model.lower[i].is_finite() {
                alpha = alpha.min(-tau * (self.w[i] - self.model.lower[i]) / d);
            }
            if d > 0.0 && self.model.upper[i].is_finite() {
                alpha = alpha.min(tau * (self.model.upper[i] - self.w[i]) / d);
            }
        }
        alpha
    }

    fn dual_max_step(&self) -> f64 {
        let tau = self.tau();
        let mut alpha = 1.0f64;
        for i in 0..self.model.nw {
            if self.dzl[i] < 0.0 && self.zl[i] > 0.0 {
                alpha = alpha.min(-tau * self.zl[i] / self.dzl[i]);
            }
            if self.dzu[i] < 0.0 && self.zu[i] > 0.0 {
                alpha = alpha.min(-tau * self.zu[i] / self.dzu[i]);
            }
        }
        alpha
    }

    fn step_norm(&self, alpha: f64) -> f64 {
        alpha * self.sol[..self.model.nw].iter().fold(0.0f64, |a, v| a.max(v.abs()))
    }

    /// Evaluates the trial point `w + α·dw` into `trial`, `c_trial`; returns (θ, φ).
    fn evaluate_trial(&mut self, alpha: f64, dw_from_soc: Option<&[f64]>) -> (f64, f64) {
        let nw = self.model.nw;
        for i in 0..nw {
            let d = match dw_from_soc {
                Some(d) => d[i],
                None => self.sol[i],
            };
            self.trial[i] = if self.model.fixed[i] { self.w[i] } else { self.w[i] + alpha * d };
        }
        let trial = std::mem::take(&mut self.trial);
        let f = self.model.objective(&trial);
        let mut c = std::mem::take(&mut self.c_trial);
        self.model.constraints(&trial, &mut c);
        let theta = self.theta(&c);
        let phi = self.barrier(f, &trial);
        self.trial = trial;
        self.c_trial = c;
        if !theta.is_finite() || phi.is_nan() {
            return (f64::INFINITY, f64::INFINITY);
        }
        (theta, phi)
    }

    /// The filter's acceptance test; returns (accepted, whether it was an f-type step).
    #[allow(clippy::too_many_arguments)]
    fn accept(&self, theta_t: f64, phi_t: f64, theta: f64, phi: f64, alpha: f64, gphi: f64) -> (bool, bool) {
        if theta_t.is_nan() || theta_t > self.theta_max || !phi_t.is_finite() {
            return (false, false);
        }
        // Reject a barrier objective that grows by more than five orders of magnitude.
        if phi_t - phi > 1e5 * phi.abs().max(1.0) {
            return (false, false);
        }
        if !self.filter.acceptable(theta_t, phi_t) {
            return (false, false);
        }
        let switching = gphi < 0.0 && alpha * (-gphi).powf(S_PHI) > DELTA * theta.powf(S_THETA);
        if switching && theta <= self.theta_min {
            return (phi_t <= phi + ETA_PHI * alpha * gphi, true);
        }
        (theta_t <= (1.0 - GAMMA_THETA) * theta || phi_t <= phi - GAMMA_PHI * theta, false)
    }

    fn alpha_min(&self, theta: f64, gphi: f64) -> f64 {
        let a = if gphi < 0.0 {
            let mut a = GAMMA_THETA.min(GAMMA_PHI * theta / (-gphi));
            if theta <= self.theta_min {
                a = a.min(DELTA * theta.powf(S_THETA) / (-gphi).powf(S_PHI));
            }
            a
        } else {
            GAMMA_THETA
        };
        (GAMMA_ALPHA * a).max(1e-14)
    }

    /// The filter line search with second-order corrections. On success the step is taken
    /// and (α_pr, α_du, trials) returned.
    fn line_search(&mut self, kkt: &mut dyn KktSolver) -> Option<(f64, f64, usize)> {
        let nw = self.model.nw;
        let m = self.model.m;
        let theta = self.theta(&self.c);
        let phi = self.barrier(self.f, &self.w);
        // ∇φ_μᵀdw: rhs_primal holds ∇φ_μ + Jᵀy, lag holds ∇f + Jᵀy.
        let gphi: f64 = (0..nw)
            .filter(|&i| !self.model.fixed[i])
            .map(|i| (self.rhs_primal[i] - (self.lag[i] - self.grad[i])) * self.sol[i])
            .sum();
        let alpha_max = self.primal_max_step(&self.sol[..nw]);
        let alpha_du = self.dual_max_step();
        let alpha_min = self.alpha_min(theta, gphi);
        // A step too small to matter: take it (roundoff would defeat any test).
        let tiny = (0..nw).all(|i| self.sol[i].abs() <= 1e-15 * (1.0 + self.w[i].abs()));
        let mut alpha = alpha_max;
        let mut trials = 0;
        let mut soc_direction: Option<Vec<f64>> = None;
        let accepted = loop {
            trials += 1;
            let (theta_t, phi_t) = self.evaluate_trial(alpha, None);
            if tiny {
                break Some((alpha, false));
            }
            let (ok, f_type) = self.accept(theta_t, phi_t, theta, phi, alpha, gphi);
            if ok {
                break Some((alpha, f_type));
            }
            if trials == 1 && m > 0 && theta_t >= theta {
                // Second-order correction, with the same factorisation.
                let mut c_soc = std::mem::take(&mut self.c_soc);
                for j in 0..m {
                    c_soc[j] = alpha * self.c[j] + self.c_trial[j];
                }
                let mut theta_old = theta_t;
                let mut found = None;
                for _ in 0..MAX_SOC {
                    for i in 0..nw {
                        self.rhs[i] = -self.rhs_primal[i];
                    }
                    for j in 0..m {
                        self.rhs[nw + j] = -c_soc[j];
                    }
                    let saved = self.sol.clone();
                    self.solve_refined(kkt);
                    let dw_soc: Vec<f64> = self.sol[..nw].to_vec();
                    self.sol = saved;
                    if !dw_soc.iter().all(|v| v.is_finite()) {
                        break;
                    }
                    let alpha_soc = self.primal_max_step(&dw_soc);
                    let (theta_s, phi_s) = self.evaluate_trial(alpha_soc, Some(&dw_soc));
                    trials += 1;
                    let (ok, f_type) = self.accept(theta_s, phi_s, theta, phi, alpha, gphi);
                    if ok {
                        found = Some((alpha_soc, f_type, dw_soc));
                        break;
                    }
                    if theta_s > KAPPA_SOC * theta_old {
                        break;
                    }
                    theta_old = theta_s;
                    for j in 0..m {
                        c_soc[j] = alpha_soc * c_soc[j] + self.c_trial[j];
                    }
                }
                self.c_soc = c_soc;
                if let Some((alpha_soc, f_type, dw)) = found {
                    soc_direction = Some(dw);
                    break Some((alpha_soc, f_type));
                }
            }
            alpha *= 0.5;
            if alpha < alpha_min {
                break None;
            }
        };
        let (alpha, f_type) = accepted?;
        if !f_type {
            self.filter.add((1.0 - GAMMA_THETA) * theta, phi - GAMMA_PHI * theta);
        }
        // Take the step: the trial point is the new iterate.
        if let Some(dw) = soc_direction {
            self.sol[..nw].copy_from_slice(&dw);
        }
        self.w.copy_from_slice(&self.trial);
        for j in 0..m {
            self.y[j] += alpha * self.sol[nw + j];
        }
        let mu = self.mu;
        for i in 0..nw {
            self.zl[i] += alpha_du * self.dzl[i];
            self.zu[i] += alpha_du * self.dzu[i];
            // Keep z near μ/d (IPOPT's κ_Σ safeguard).
            if !self.model.fixed[i] {
                if self.model.lower[i].is_finite() {
                    let d = self.w[i] - self.model.lower[i];
                    self.zl[i] = self.zl[i].min(KAPPA_SIGMA * mu / d).max(mu / (KAPPA_SIGMA * d));
                }
                if self.model.upper[i].is_finite() {
                    let d = self.model.upper[i] - self.w[i];
                    self.zu[i] = self.zu[i].min(KAPPA_SIGMA * mu / d).max(mu / (KAPPA_SIGMA * d));
                }
            }
        }
        Some((alpha, alpha_du, trials))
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
        let errors =
            if self.c.iter().all(|v| v.is_finite()) { self.unscaled_errors() } else { Errors::default() };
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

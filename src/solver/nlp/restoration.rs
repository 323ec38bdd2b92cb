//! The restoration phase (Wächter & Biegler 2006, §3.3): when the line search cannot
//! reduce the infeasibility, minimise it near the current point,
//! ```text
//! min ρ·Σ(p + n) + ζ/2·‖D_R(x − x_R)‖²   s.t.  g_l ≤ g(x) − p + n ≤ g_u,  p, n ≥ 0
//! ```
//! by the same interior-point iteration (ρ = 1000, ζ = √μ, D_R = min(1, 1/|x_R|)), until the
//! original filter accepts a point and θ has fallen to 0.9·θ_R. Converging instead to a
//! point that is not feasible is local infeasibility, once ζ/100 and ζ/10⁴ (from that
//! point) end there too.

// Parallel arrays (w, its bounds, z, the step) are indexed together throughout.
#![allow(clippy::needless_range_loop)]

use super::ipm::{self, Filter};
use super::model::Model;
use super::{Options, Problem, Start};
use crate::solver::Observer;

const RHO: f64 = 1000.0;

pub(super) enum Result {
    Restored { x: Vec<f64>, iterations: usize },
    Infeasible { x: Vec<f64> },
    Failed,
}

/// A problem that also says when its solve may stop. The restoration problem is solved as
/// `dyn Stopper`, so its own (never entered) restoration does not instantiate another type.
pub(super) trait Stopper: Problem {
    fn stop(&mut self, x: &[f64]) -> bool;
}

/// The restoration problem over `(x, p, n)`, in the original's scaling.
struct Restoration<'a, 'p, P: Problem + ?Sized> {
    model: &'a mut Model<'p, P>,
    filter: &'a Filter,
    mu: f64,
    theta_r: f64,
    x_r: Vec<f64>,
    d_r: Vec<f64>,
    zeta: f64,
    w: Vec<f64>,
    c: Vec<f64>,
}

impl<P: Problem + ?Sized> Problem for Restoration<'_, '_, P> {
    fn dimensions(&self) -> (usize, usize) {
        (self.model.n + 2 * self.model.m, self.model.m)
    }

    fn bounds(&self, x_l: &mut [f64], x_u: &mut [f64], g_l: &mut [f64], g_u: &mut [f64]) {
        let (n, m) = (self.model.n, self.model.m);
        for i in 0..n {
            x_l[i] = self.model.lower[i].max(-super::INFINITY);
            x_u[i] = self.model.upper[i].min(super::INFINITY);
        }
        x_l[n..].fill(0.0);
        x_u[n..].fill(super::INFINITY);
        for j in 0..m {
            g_l[j] = self.model.g_l[j].max(-super::INFINITY);
            g_u[j] = self.model.g_u[j].min(super::INFINITY);
        }
    }

    fn objective(&mut self, x: &[f64]) -> f64 {
        let n = self.model.n;
        let penalty: f64 = x[n..].iter().sum();
        let proximity: f64 = (0..n).map(|i| (self.d_r[i] * (x[i] - self.x_r[i])).powi(2)).sum();
        RHO * penalty + 0.5 * self.zeta * proximity
    }

    fn gradient(&mut self, x: &[f64], out: &mut [f64]) {
        let n = self.model.n;
        for i in 0..n {
            out[i] = self.zeta * self.d_r[i] * self.d_r[i] * (x[i] - self.x_r[i]);
        }
        out[n..].fill(RHO);
    }

    fn constraints(&mut self, x: &[f64], out: &mut [f64]) {
        let (n, m) = (self.model.n, self.model.m);
        self.model.scaled_g(&x[..n], out);
        for j in 0..m {
            out[j] += -x[n + j] + x[n + m + j];
        }
    }

    fn jacobian_pattern(&self) -> Vec<(usize, usize)> {
        let (n, m) = (self.model.n, self.model.m);
        let mut p = self.model.jac_pattern.clone();
        p.extend((0..m).map(|j| (j, n + j)));
        p.extend((0..m).map(|j| (j, n + m + j)));
        p
    }

    fn jacobian(&mut self, x: &[f64], out: &mut [f64]) {
        let (n, m) = (self.model.n, self.model.m);
        let nj = self.model.jac_pattern.len();
        self.model.jacobian(&x[..n], &mut out[..nj]);
        out[nj..nj + m].fill(-1.0);
        out[nj + m..].fill(1.0);
    }

    fn hessian_pattern(&self) -> Vec<(usize, usize)> {
        let mut p = self.model.hess_pattern.clone();
        p.extend((0..self.model.n).map(|i| (i, i)));
        p
    }

    fn hessian(&mut self, x: &[f64], sigma: f64, y: &[f64], out: &mut [f64]) {
        let n = self.model.n;
        let nh = self.model.hess_pattern.len();
        self.model.hessian(&x[..n], 0.0, y, &mut out[..nh]);
        for i in 0..n {
            out[nh + i] = sigma * self.zeta * self.d_r[i] * self.d_r[i];
        }
    }
}

impl<P: Problem + ?Sized> Stopper for Restoration<'_, '_, P> {
    fn stop(&mut self, x: &[f64]) -> bool {
        let (theta, phi) = self.original(x, self.mu);
        theta <= 0.9 * self.theta_r && self.filter.acceptable(theta, phi)
    }
}

impl<P: Problem + ?Sized> Restoration<'_, '_, P> {
    /// θ and φ_μ of the original problem at `x` (slacks as close to `g` as they may be).
    fn original(&mut self, x: &[f64], mu: f64) -> (f64, f64) {
        let n = self.model.n;
        self.w[..n].copy_from_slice(&x[..n]);
        self.model.slacks_for(&mut self.w);
        self.model.constraints(&self.w, &mut self.c);
        let theta: f64 = self.c.iter().map(|v| v.abs()).sum();
        let f = self.model.objective(&self.w);
        (theta, self.model.barrier(f, &self.w, mu))
    }
}

#[allow(clippy::too_many_arguments)]
pub(super) fn restore<P: Problem + ?Sized>(
    model: &mut Model<'_, P>,
    w: &[f64],
    mu: f64,
    filter: &Filter,
    theta_r: f64,
    options: &Options,
    max_iter: usize,
    observer: &mut dyn Observer,
) -> Result {
    let (n, m) = (model.n, model.m);
    let x_r = w[..n].to_vec();
    let mut g = vec![0.0; m];
    model.scaled_g(&x_r, &mut g);
    let violation: Vec<f64> = (0..m).map(|j| g[j] - g[j].clamp(model.g_l[j], model.g_u[j])).collect();
    let mu_r = mu.max(violation.iter().fold(0.0f64, |a, v| a.max(v.abs())));
    // p and n solving the restoration problem's optimality conditions for x = x_R (IPOPT).
    let mut start = x_r.clone();
    start.resize(n + 2 * m, 0.0);
    for j in 0..m {
        let v = violation[j];
        let a = (mu_r - RHO * v) / (2.0 * RHO);
        let nn = a + (a * a + mu_r * v / (2.0 * RHO)).max(0.0).sqrt();
        let nn = nn.max(1e-12);
        start[n + j] = (v + nn).max(1e-12);
        start[n + m + j] = nn;
    }
    let d_r = x_r.iter().map(|x| (1.0 / x.abs()).min(1.0)).collect();
    let nw = model.nw;
    let mut resto = Restoration {
        model,
        filter,
        mu,
        theta_r,
        x_r,
        d_r,
        zeta: mu_r.sqrt(),
        w: vec![0.0; nw],
        c: vec![0.0; m],
    };
    let inner = Options {
        scaling: false,
        restoration: false,
        mu_init: mu_r,
        max_iter,
        barrier: super::Barrier::Monotone,
        ..options.clone()
    };
    // IPOPT lowers ζ with the restoration's μ. Here ζ is fixed per solve, so a minimiser
    // that the proximity term alone holds away from feasibility (a bilinear x' = T·u at
    // u = 0: moving T does nothing, moving u costs ζ·Δu²) is solved again, from where it
    // ended, with ζ a hundred times smaller; infeasible only if that stays infeasible too.
    let mut iterations = 0;
    for round in 0..PROXIMITY_ROUNDS {
        let mut hook = |r: &mut (dyn Stopper + '_), x: &[f64]| r.stop(x);
        let outcome = ipm::solve::<dyn Stopper>(
            &mut resto,
            &Start { x: start, multipliers: None },
            &inner,
            ipm::Kkt { solver: super::default_kkt().as_mut(), pattern: None },
            observer,
            Some(&mut hook),
            true,
        );
        let Ok(outcome) = outcome else { return Result::Failed };
        iterations += outcome.report.iterations;
        let x = outcome.report.x[..n].to_vec();
        if outcome.stopped {
            return Result::Restored { x, iterations };
        }
        if !outcome.report.status.success() {
            return Result::Failed;
        }
        let (theta, _) = resto.original(&x, mu);
        // Unscaled: the rows are scaled by at most 1.
        if theta <= options.constr_viol_tol {
            return Result::Failed;
        }
        if round + 1 == PROXIMITY_ROUNDS {
            return Result::Infeasible { x };
        }
        resto.zeta *= 1e-2;
        start = outcome.report.x;
    }
    Result::Failed
}

/// Restoration solves with ζ = √μ_R, √μ_R/100, √μ_R/10⁴ before local infeasibility is said.
const PROXIMITY_ROUNDS: usize = 3;

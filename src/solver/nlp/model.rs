//! The user's problem as the interior-point iteration sees it: objective and rows scaled,
//! a slack per two-sided row, bounds relaxed, fixed variables marked; the barrier function.

// Parallel arrays (w, its bounds) are indexed together throughout.
#![allow(clippy::needless_range_loop)]

use super::{INFINITY, InvalidProblem, KktPattern, Problem};

pub(super) const KAPPA_D: f64 = 1e-5;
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

pub(super) fn finite_bound(b: f64) -> bool {
    b.abs() < INFINITY
}

/// A slack per two-sided row, numbered after the `n` variables in row order; and the
/// number of primal variables `w = (x, s)`.
pub(super) fn slacks(n: usize, g_l: &[f64], g_u: &[f64]) -> (Vec<Option<usize>>, usize) {
    let mut nw = n;
    let slack_of_row = g_l
        .iter()
        .zip(g_u)
        .map(|(l, u)| {
            (l != u).then(|| {
                nw += 1;
                nw - 1
            })
        })
        .collect();
    (slack_of_row, nw)
}

/// The iteration's KKT pattern. The start's projection builds the same one, so that one
/// symbolic analysis serves both.
pub(super) fn kkt_pattern(
    nw: usize,
    hess: &[(usize, usize)],
    jac: &[(usize, usize)],
    slack_of_row: &[Option<usize>],
) -> KktPattern {
    let slacks: Vec<(usize, usize)> =
        slack_of_row.iter().enumerate().filter_map(|(j, s)| s.map(|k| (j, k))).collect();
    KktPattern::new(nw, slack_of_row.len(), hess, jac, &slacks)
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
        let (slack_of_row, nw) = slacks(n, &g_l, &g_u);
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
pub(super) fn push_inside(v: f64, l: f64, u: f64, push: f64) -> f64 {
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

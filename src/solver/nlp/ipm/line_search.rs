//! The filter line search with second-order corrections (Wächter & Biegler 2006, §2–3).

use super::*;

/// The filter: pairs (θ, φ) that trial points must improve on.
#[derive(Default)]
pub(crate) struct Filter(Vec<(f64, f64)>);

impl Filter {
    pub(crate) fn acceptable(&self, theta: f64, phi: f64) -> bool {
        self.0.iter().all(|&(t, p)| theta < t || phi < p)
    }
    pub(super) fn add(&mut self, theta: f64, phi: f64) {
        self.0.retain(|&(t, p)| !(theta <= t && phi <= p));
        self.0.push((theta, phi));
    }
    pub(super) fn clear(&mut self) {
        self.0.clear();
    }
}

impl<P: Problem + ?Sized> Ipm<'_, '_, P> {
    pub(super) fn tau(&self) -> f64 {
        TAU_MIN.max(1.0 - self.mu)
    }

    /// The largest step in (0, 1] that keeps `w` inside its bounds by the fraction τ.
    pub(super) fn primal_max_step(&self, dw: &[f64]) -> f64 {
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

    pub(super) fn dual_max_step(&self) -> f64 {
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

    pub(super) fn step_norm(&self, alpha: f64) -> f64 {
        alpha * self.sol[..self.model.nw].iter().fold(0.0f64, |a, v| a.max(v.abs()))
    }

    /// Evaluates the trial point `w + α·dw` into `trial`, `c_trial`; returns (θ, φ).
    pub(super) fn evaluate_trial(&mut self, alpha: f64, dw_from_soc: Option<&[f64]>) -> (f64, f64) {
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
    pub(super) fn accept(
        &self,
        theta_t: f64,
        phi_t: f64,
        theta: f64,
        phi: f64,
        alpha: f64,
        gphi: f64,
    ) -> (bool, bool) {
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

    pub(super) fn alpha_min(&self, theta: f64, gphi: f64) -> f64 {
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
    pub(super) fn line_search(&mut self, kkt: &mut dyn KktSolver) -> Option<(f64, f64, usize)> {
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
        let mut soc_taken = false;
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
                    // The corrected step goes to `soc`; `sol` keeps the Newton step.
                    std::mem::swap(&mut self.sol, &mut self.soc);
                    self.solve_refined(kkt);
                    std::mem::swap(&mut self.sol, &mut self.soc);
                    let soc = std::mem::take(&mut self.soc);
                    if !soc[..nw].iter().all(|v| v.is_finite()) {
                        self.soc = soc;
                        break;
                    }
                    let alpha_soc = self.primal_max_step(&soc[..nw]);
                    let (theta_s, phi_s) = self.evaluate_trial(alpha_soc, Some(&soc[..nw]));
                    self.soc = soc;
                    trials += 1;
                    let (ok, f_type) = self.accept(theta_s, phi_s, theta, phi, alpha, gphi);
                    if ok {
                        found = Some((alpha_soc, f_type));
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
                if let Some((alpha_soc, f_type)) = found {
                    soc_taken = true;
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
        if soc_taken {
            self.sol[..nw].copy_from_slice(&self.soc[..nw]);
        }
        self.take_step(alpha, alpha_du);
        Some((alpha, alpha_du, trials))
    }

    /// The watchdog's trial: the full step to the boundary fraction, no acceptance test.
    /// None when the trial point is not finite.
    pub(super) fn full_step(&mut self) -> Option<(f64, f64)> {
        let nw = self.model.nw;
        let alpha = self.primal_max_step(&self.sol[..nw]);
        let alpha_du = self.dual_max_step();
        let (theta, phi) = self.evaluate_trial(alpha, None);
        if !theta.is_finite() || !phi.is_finite() {
            return None;
        }
        self.take_step(alpha, alpha_du);
        Some((alpha, alpha_du))
    }

    /// The trial point becomes the iterate; the multipliers move with their step lengths.
    fn take_step(&mut self, alpha: f64, alpha_du: f64) {
        let (nw, m) = (self.model.nw, self.model.m);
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
    }

    /// Whether the current point improves enough on (θ, φ) for the watchdog to end well.
    pub(super) fn improves_on(&self, theta: f64, phi: f64) -> bool {
        let (t, p) = (self.theta(&self.c), self.barrier(self.f, &self.w));
        self.filter.acceptable(t, p) && (t <= (1.0 - GAMMA_THETA) * theta || p <= phi - GAMMA_PHI * theta)
    }
}

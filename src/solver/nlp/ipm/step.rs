//! The Newton step: the KKT matrix assembled, factored with inertia correction, solved
//! with iterative refinement; the bound multipliers' steps; the second-order test.

use super::*;

impl<P: Problem + ?Sized> Ipm<'_, '_, P> {
    /// Least-squares constraint multipliers, `[I Jᵀ; J 0]`, discarded when large (IPOPT).
    pub(super) fn least_squares_multipliers(&mut self, kkt: &mut dyn KktSolver) {
        self.y.fill(0.0);
        self.try_least_squares(kkt);
        self.update_lagrangian_gradient();
    }

    pub(super) fn try_least_squares(&mut self, kkt: &mut dyn KktSolver) {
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

    pub(super) fn fill_jacobian(&mut self) {
        for &(slot, k) in &self.jac_slots {
            self.values[slot] += self.jac[k];
        }
        for &s in &self.pattern.slack {
            self.values[s] += -1.0;
        }
    }

    pub(super) fn assemble(&mut self, delta_w: f64, delta_c: f64) {
        let (nw, m) = (self.model.nw, self.model.m);
        self.values.fill(0.0);
        for &(slot, k) in &self.hess_slots {
            self.values[slot] += self.hess[k];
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
            self.diagonal[i] = self.values[d];
        }
        for j in 0..m {
            self.values[self.pattern.diagonal[nw + j]] -= delta_c;
        }
    }

    /// The Newton direction into `sol` (and `dzl`, `dzu`), with inertia correction.
    /// Returns δw, or None when no shift makes the inertia right.
    pub(super) fn direction(&mut self, kkt: &mut dyn KktSolver) -> Option<f64> {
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
        self.assemble(0.0, delta_c);
        loop {
            if delta_w > 0.0 {
                // Only the primal diagonal changes from one trial to the next.
                for i in 0..nw {
                    if !self.model.fixed[i] {
                        let d = self.pattern.diagonal[i];
                        self.values[d] = self.diagonal[i] + delta_w;
                    }
                }
            }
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

    /// Second-order test at a stationary point: the KKT matrix with a tiny shift has the
    /// inertia of a minimum (the reduced Hessian is not negative along any feasible
    /// direction; active bounds enter through their large Σ).
    /// With `shift` +1 this is the necessary condition (no negative curvature beyond 1e-8
    /// relative); with −1 the sufficient one (positive curvature of at least that).
    pub(super) fn second_order(&mut self, kkt: &mut dyn KktSolver, shift: f64) -> bool {
        let n = self.model.n;
        self.model.hessian(&self.w[..n], 1.0, &self.y, &mut self.hess);
        let expected = Inertia { positive: self.model.nw, negative: self.model.m, zero: 0 };
        let scale = self.hess.iter().fold(1.0f64, |a, v| a.max(v.abs()));
        // δc as in the steps; where that small a value meets an exact cancellation (a zero
        // pivot, not an inertia) a larger one decides: it only makes the test stricter
        // (the constraint rows enter the reduced Hessian as Jᵀ J / δc).
        for delta_c in [1e-8 * self.mu.powf(0.25), 1e-8, 1e-6] {
            self.assemble(shift * 1e-8 * scale, delta_c);
            if let Ok(inertia) = kkt.factor(&self.pattern, &self.values) {
                return inertia == expected;
            }
        }
        false
    }

    /// Solves `K·sol = rhs` with up to two steps of iterative refinement.
    pub(super) fn solve_refined(&mut self, kkt: &mut dyn KktSolver) {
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

    pub(super) fn bound_directions(&mut self) {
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
}

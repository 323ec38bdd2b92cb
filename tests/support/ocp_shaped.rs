//! A transcribed optimal control problem, written by hand for the NLP solver's tests and
//! benchmarks: the damped pendulum `x1' = x2, x2' = −a·sin(x1) + u` from `x(0) = (1, 0)`,
//! `min ∫₀ᵀ (x1² + x2² + u²) dt`, `|u| ≤ umax`, by trapezoidal collocation on `N` intervals.
//! Variables in stage order `[x1, x2, u]` per node; constraints: the two initial values,
//! then two defects per interval.

use ocp::solver::nlp::{INFINITY, Problem};

pub struct Pendulum {
    pub stages: usize,
    pub horizon: f64,
    pub a: f64,
    pub umax: f64,
}

impl Pendulum {
    fn h(&self) -> f64 {
        self.horizon / self.stages as f64
    }
    fn weight(&self, k: usize) -> f64 {
        if k == 0 || k == self.stages { 0.5 * self.h() } else { self.h() }
    }
    /// A start: the initial state held, no control.
    pub fn start(&self) -> Vec<f64> {
        let mut x = vec![0.0; 3 * (self.stages + 1)];
        for k in 0..=self.stages {
            x[3 * k] = 1.0;
        }
        x
    }
}

impl Problem for Pendulum {
    fn dimensions(&self) -> (usize, usize) {
        (3 * (self.stages + 1), 2 + 2 * self.stages)
    }
    fn bounds(&self, x_l: &mut [f64], x_u: &mut [f64], g_l: &mut [f64], g_u: &mut [f64]) {
        for k in 0..=self.stages {
            x_l[3 * k] = -INFINITY;
            x_u[3 * k] = INFINITY;
            x_l[3 * k + 1] = -INFINITY;
            x_u[3 * k + 1] = INFINITY;
            x_l[3 * k + 2] = -self.umax;
            x_u[3 * k + 2] = self.umax;
        }
        g_l.fill(0.0);
        g_u.fill(0.0);
        g_l[0] = 1.0;
        g_u[0] = 1.0;
    }
    fn objective(&mut self, x: &[f64]) -> f64 {
        (0..=self.stages)
            .map(|k| self.weight(k) * (x[3 * k].powi(2) + x[3 * k + 1].powi(2) + x[3 * k + 2].powi(2)))
            .sum()
    }
    fn gradient(&mut self, x: &[f64], out: &mut [f64]) {
        for k in 0..=self.stages {
            let w = 2.0 * self.weight(k);
            for i in 0..3 {
                out[3 * k + i] = w * x[3 * k + i];
            }
        }
    }
    fn constraints(&mut self, x: &[f64], out: &mut [f64]) {
        let h2 = 0.5 * self.h();
        out[0] = x[0];
        out[1] = x[1];
        for k in 0..self.stages {
            let (p, q) = (&x[3 * k..3 * k + 3], &x[3 * k + 3..3 * k + 6]);
            out[2 + 2 * k] = q[0] - p[0] - h2 * (p[1] + q[1]);
            let f = |s: &[f64]| -self.a * s[0].sin() + s[2];
            out[3 + 2 * k] = q[1] - p[1] - h2 * (f(p) + f(q));
        }
    }
    fn jacobian_pattern(&self) -> Vec<(usize, usize)> {
        let mut p = vec![(0, 0), (1, 1)];
        for k in 0..self.stages {
            let (r, c) = (2 + 2 * k, 3 * k);
            p.extend([(r, c), (r, c + 1), (r, c + 3), (r, c + 4)]);
            p.extend([
                (r + 1, c),
                (r + 1, c + 1),
                (r + 1, c + 2),
                (r + 1, c + 3),
                (r + 1, c + 4),
                (r + 1, c + 5),
            ]);
        }
        p
    }
    fn jacobian(&mut self, x: &[f64], out: &mut [f64]) {
        let h2 = 0.5 * self.h();
        out[0] = 1.0;
        out[1] = 1.0;
        for k in 0..self.stages {
            let o = &mut out[2 + 10 * k..12 + 10 * k];
            let (c0, c1) = (x[3 * k].cos(), x[3 * k + 3].cos());
            o[..4].copy_from_slice(&[-1.0, -h2, 1.0, -h2]);
            o[4..].copy_from_slice(&[h2 * self.a * c0, -1.0, -h2, h2 * self.a * c1, 1.0, -h2]);
        }
    }
    fn hessian_pattern(&self) -> Vec<(usize, usize)> {
        (0..3 * (self.stages + 1)).map(|i| (i, i)).collect()
    }
    fn hessian(&mut self, x: &[f64], sigma: f64, y: &[f64], out: &mut [f64]) {
        let h2 = 0.5 * self.h();
        for k in 0..=self.stages {
            let w = 2.0 * sigma * self.weight(k);
            out[3 * k..3 * k + 3].fill(w);
            // The defects before and after node k hold +h/2·a·sin(x1_k).
            let mut y2 = 0.0;
            if k > 0 {
                y2 += y[3 + 2 * (k - 1)];
            }
            if k < self.stages {
                y2 += y[3 + 2 * k];
            }
            out[3 * k] += -y2 * h2 * self.a * x[3 * k].sin();
        }
    }
}

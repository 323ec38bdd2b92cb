//! Independent checks of a solved trajectory: the dynamics re-integrated by an adaptive
//! RK45 with the solved control, the drift of H for autonomous problems, and the free-time
//! condition.

use super::trajectory::{Clock, NodeValues, Pointwise, Solved};
use crate::derive::BcKind;
use crate::solver::{Functions, Solution};

#[derive(Clone, Debug)]
pub struct Verification {
    /// Largest difference at tf between the collocation states and an adaptive RK45
    /// re-integration of the dynamics with the solved control.
    pub reintegration_miss: f64,
    /// For autonomous problems: max |H(t) - H(t0)| along the solution.
    pub hamiltonian_drift: Option<f64>,
    /// For a free final time: H(tf) + dh/dtf.
    pub free_time_condition: Option<f64>,
}

pub(crate) fn verify(solved: &Solved<'_>, point: &mut Pointwise, nodes: &NodeValues) -> Verification {
    let Solved { arena, p, d, sol, ref clock } = *solved;
    let reintegration_miss = reintegrate(sol, point, clock, p.states.len());
    let autonomous = !arena.depends_on(d.hamiltonian, &[p.time]);
    let h = &nodes.hamiltonian;
    let hamiltonian_drift = autonomous.then(|| h.iter().map(|v| (v - h[0]).abs()).fold(0.0, f64::max));
    let free_time_condition =
        d.boundary_conditions.iter().position(|b| b.kind == BcKind::FreeTime).map(|j| {
            let fns = &mut point.fns;
            let mut r = vec![0.0; fns.n() + fns.k()];
            fns.bc(sol.at(0), sol.at(sol.nodes() - 1), &sol.q, &mut r, None);
            r[j]
        });
    Verification { reintegration_miss, hamiltonian_drift, free_time_condition }
}

/// Dormand–Prince RK45 with adaptive steps on the state equations, the control taken from
/// the collocation solution (its costates at the same time); returns max |x_rk(tf) - x(tf)|.
fn reintegrate(sol: &Solution, point: &mut Pointwise, clock: &Clock, nx: usize) -> f64 {
    let (s0, s1) = (sol.s[0], sol.s[sol.nodes() - 1]);
    let (t0, t1) = (clock.time(s0), clock.time(s1));
    let scale = (s1 - s0) / (t1 - t0);
    let spline = sol.spline();
    let mut z = vec![0.0; sol.n];
    let mut rhs = |tt: f64, x: &[f64], dx: &mut [f64]| {
        let si = s0 + (tt - t0) * scale;
        spline.eval(si.clamp(s0, s1), &mut z, None);
        z[..nx].copy_from_slice(x);
        dx.copy_from_slice(point.eval(clock, si, &z, &sol.q).dynamics);
    };
    #[rustfmt::skip]
    const A: [[f64; 6]; 6] = [
        [1.0 / 5.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        [3.0 / 40.0, 9.0 / 40.0, 0.0, 0.0, 0.0, 0.0],
        [44.0 / 45.0, -56.0 / 15.0, 32.0 / 9.0, 0.0, 0.0, 0.0],
        [19372.0 / 6561.0, -25360.0 / 2187.0, 64448.0 / 6561.0, -212.0 / 729.0, 0.0, 0.0],
        [9017.0 / 3168.0, -355.0 / 33.0, 46732.0 / 5247.0, 49.0 / 176.0, -5103.0 / 18656.0, 0.0],
        [35.0 / 384.0, 0.0, 500.0 / 1113.0, 125.0 / 192.0, -2187.0 / 6784.0, 11.0 / 84.0],
    ];
    const C: [f64; 6] = [0.2, 0.3, 0.8, 8.0 / 9.0, 1.0, 1.0];
    const E: [f64; 7] =
        [71.0 / 57600.0, 0.0, -71.0 / 16695.0, 71.0 / 1920.0, -17253.0 / 339200.0, 22.0 / 525.0, -1.0 / 40.0];
    let mut x: Vec<f64> = sol.at(0)[..nx].to_vec();
    let mut k = vec![vec![0.0; nx]; 7];
    let (mut xs, mut x5) = (vec![0.0; nx], vec![0.0; nx]);
    let mut tt = t0;
    let mut h = (t1 - t0) / 100.0;
    let (rtol, atol) = (1e-10, 1e-10);
    let mut steps = 0;
    while tt < t1 && steps < 200_000 {
        steps += 1;
        h = h.min(t1 - tt);
        rhs(tt, &x, &mut k[0]);
        for (stage, row) in A.iter().enumerate() {
            for i in 0..nx {
                xs[i] = x[i] + h * (0..=stage).map(|j| row[j] * k[j][i]).sum::<f64>();
            }
            rhs(tt + C[stage] * h, &xs, &mut k[stage + 1]);
        }
        for i in 0..nx {
            x5[i] = x[i] + h * (0..6).map(|j| A[5][j] * k[j][i]).sum::<f64>();
        }
        let err = (0..nx)
            .map(|i| {
                let e = h * (0..7).map(|j| E[j] * k[j][i]).sum::<f64>();
                (e / (atol + rtol * x5[i].abs().max(x[i].abs()))).powi(2)
            })
            .sum::<f64>();
        let err = (err / nx as f64).sqrt();
        if !err.is_finite() {
            return f64::NAN;
        }
        if err <= 1.0 {
            tt += h;
            std::mem::swap(&mut x, &mut x5);
        }
        h *= (0.9 * err.max(1e-10).powf(-0.2)).clamp(0.2, 5.0);
    }
    let end = sol.at(sol.nodes() - 1);
    (0..nx).map(|i| (x[i] - end[i]).abs()).fold(0.0, f64::max)
}

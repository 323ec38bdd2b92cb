//! The finite-horizon LQR of a linearisation `A(t)`, `B(t)`: the Riccati differential
//! equation `−Ṗ = AᵀP + PA − PBR⁻¹BᵀP + Q`, `P(tf) = Qf`, integrated in reversed time
//! `τ = tf − t` (a forward initial-value problem) by diffsol's BDF with the exact
//! Jacobian-vector product `(A − BK)ᵀW + W(A − BK)`; the gains `K = R⁻¹BᵀP`.

use nalgebra::{Cholesky, DMatrix, Dyn};

/// `A(t)` and `B(t)` along the nominal, written into the two matrices.
pub(crate) type Linearisation<'a> = dyn FnMut(f64, &mut DMatrix<f64>, &mut DMatrix<f64>) + 'a;

/// A solved Riccati equation: P and Ṗ at the integrator's steps, in increasing time.
#[derive(Clone, Debug)]
pub(crate) struct Lqr {
    r_chol: Cholesky<f64, Dyn>,
    t: Vec<f64>,
    p: Vec<DMatrix<f64>>,
    dp: Vec<DMatrix<f64>>,
    /// P ⪰ 0 at every step (a Cholesky factorisation of P + εI succeeds).
    pub semidefinite: bool,
}

/// Whether `m` is symmetric (to 1e-8 relative) and positive definite.
pub(crate) fn positive_definite(m: &DMatrix<f64>) -> bool {
    let scale = m.amax().max(1e-300);
    (m - m.transpose()).amax() <= 1e-8 * scale && Cholesky::new(m.clone()).is_some()
}

/// Whether `m` is symmetric and positive semidefinite, up to a shift of 1e-6 of its largest
/// entry: a Riccati solution with a large Qf is ill-conditioned, and its integration error is
/// of that order (relative to the tolerance); a sign error makes an eigenvalue as large as
/// the entries negative.
pub(crate) fn positive_semidefinite(m: &DMatrix<f64>) -> bool {
    let n = m.nrows();
    let eps = 1e-6 * m.amax().max(1e-300);
    (m - m.transpose()).amax() <= 1e-8 * m.amax().max(1e-300)
        && Cholesky::new(m + DMatrix::identity(n, n) * eps).is_some()
}

/// The right-hand side in τ: `F(P) = AᵀP + PA − PBR⁻¹BᵀP + Q` (P symmetrised first), and
/// the gain `K = R⁻¹BᵀP` it used.
fn riccati_rhs(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r_chol: &Cholesky<f64, Dyn>,
    p: &DMatrix<f64>,
) -> (DMatrix<f64>, DMatrix<f64>) {
    let ps = (p + p.transpose()) * 0.5;
    let k = r_chol.solve(&(b.transpose() * &ps));
    let bk = b * &k;
    let f = a.transpose() * &ps + &ps * a - ps.transpose() * &bk + q;
    (f, k)
}

/// Integrates the Riccati equation backward from `P(tf) = Qf` over `[t0, tf]`. Errors: R not
/// positive definite, or the integrator failing (a message).
pub(crate) fn design(
    ab: &mut Linearisation<'_>,
    (t0, tf): (f64, f64),
    q: DMatrix<f64>,
    r: DMatrix<f64>,
    qf: DMatrix<f64>,
    (rtol, atol): (f64, f64),
) -> Result<Lqr, String> {
    use diffsol::{NalgebraLU, NalgebraMat, OdeBuilder, OdeSolverMethod, OdeSolverStopReason, Vector};
    use std::cell::RefCell;
    let n = q.nrows();
    let m = r.nrows();
    let r_chol = Cholesky::new(r.clone()).ok_or("R is not positive definite")?;
    let mats = RefCell::new((DMatrix::<f64>::zeros(n, n), DMatrix::<f64>::zeros(n, m), &mut *ab));
    let f = |y: &[f64], tau: f64, out: &mut [f64]| {
        let mut g = mats.borrow_mut();
        let (a, b, ab) = &mut *g;
        ab(tf - tau, a, b);
        let p = DMatrix::from_column_slice(n, n, y);
        let (fp, _) = riccati_rhs(a, b, &q, &r_chol, &p);
        out.copy_from_slice(fp.as_slice());
    };
    let jv = |y: &[f64], tau: f64, v: &[f64], out: &mut [f64]| {
        let mut g = mats.borrow_mut();
        let (a, b, ab) = &mut *g;
        ab(tf - tau, a, b);
        let p = DMatrix::from_column_slice(n, n, y);
        let ps = (&p + p.transpose()) * 0.5;
        let k = r_chol.solve(&(b.transpose() * &ps));
        let w = DMatrix::from_column_slice(n, n, v);
        let ws = (&w + w.transpose()) * 0.5;
        let acl = &*a - &*b * &k;
        let d = acl.transpose() * &ws + &ws * &acl;
        out.copy_from_slice(d.as_slice());
    };
    let start: Vec<f64> = qf.as_slice().to_vec();
    let horizon = tf - t0;
    let problem = OdeBuilder::<NalgebraMat<f64>>::new()
        .t0(0.0)
        .h0((horizon * 1e-4).max(1e-10))
        .rtol(rtol)
        .atol([atol])
        .rhs_implicit(|y, _p, t, out| f(y, t, out), |y, _p, t, v, out| jv(y, t, v, out))
        .init(|_p, _t, y| y.copy_from_slice(&start), n * n)
        .build()
        .map_err(|e| format!("the Riccati equation could not be set up: {e}"))?;
    let mut solver = problem
        .bdf::<NalgebraLU<f64>>()
        .map_err(|e| format!("the Riccati integrator failed to start: {e}"))?;
    solver.config_mut().maximum_number_timesteps = 1_000_000;
    solver.set_stop_time(horizon).map_err(|e| format!("{e}"))?;
    let mut taus = vec![0.0];
    let mut ps = vec![qf.clone()];
    loop {
        let reason = solver.step().map_err(|e| format!("the Riccati integration stopped: {e}"))?;
        let st = solver.state();
        let y: Vec<f64> = (0..n * n).map(|i| st.y.get_index(i)).collect();
        if y.iter().any(|v| !v.is_finite()) {
            return Err(format!("P is not finite at t = {}", tf - st.t));
        }
        taus.push(st.t);
        ps.push(DMatrix::from_column_slice(n, n, &y));
        if matches!(reason, OdeSolverStopReason::TstopReached) {
            break;
        }
    }
    drop(solver);
    // Increasing time, symmetric, with dP/dt = −F for the Hermite interpolation.
    let mut t = Vec::with_capacity(taus.len());
    let mut pv = Vec::with_capacity(taus.len());
    let mut dp = Vec::with_capacity(taus.len());
    let mut semidefinite = true;
    let (mut a, mut b) = (DMatrix::<f64>::zeros(n, n), DMatrix::<f64>::zeros(n, m));
    for (tau, p) in taus.iter().zip(&ps).rev() {
        let p = (p + p.transpose()) * 0.5;
        ab(tf - tau, &mut a, &mut b);
        let (fp, _) = riccati_rhs(&a, &b, &q, &r_chol, &p);
        semidefinite &= positive_semidefinite(&p);
        t.push(tf - tau);
        pv.push(p);
        dp.push(-fp);
    }
    if let Some(first) = t.first_mut() {
        *first = t0;
    }
    Ok(Lqr { r_chol, t, p: pv, dp, semidefinite })
}

impl Lqr {
    /// Steps of the Riccati integration.
    pub fn steps(&self) -> usize {
        self.t.len().saturating_sub(1)
    }

    /// P(t) by cubic Hermite interpolation between the steps (clamped to the horizon).
    pub fn p_at(&self, t: f64, out: &mut DMatrix<f64>) {
        let k = self.t.len();
        if k == 1 || t <= self.t[0] {
            out.copy_from(&self.p[0]);
            return;
        }
        if t >= self.t[k - 1] {
            out.copy_from(&self.p[k - 1]);
            return;
        }
        let i = self.t.partition_point(|&s| s <= t).clamp(1, k - 1) - 1;
        let h = self.t[i + 1] - self.t[i];
        let [w0, w1, w2, w3] = super::integrate::hermite_weights((t - self.t[i]) / h);
        let (p0, d0, p1, d1) = (&self.p[i], &self.dp[i], &self.p[i + 1], &self.dp[i + 1]);
        for (j, o) in out.iter_mut().enumerate() {
            *o = w0 * p0[j] + w1 * h * d0[j] + w2 * p1[j] + w3 * h * d1[j];
        }
    }

    /// K = R⁻¹BᵀP at a time, given B there.
    pub fn gain(&self, p: &DMatrix<f64>, b: &DMatrix<f64>) -> DMatrix<f64> {
        let mut k = DMatrix::zeros(b.ncols(), p.ncols());
        self.gain_into(p, b, &mut k);
        k
    }

    /// [`Lqr::gain`] into a caller-owned m×n matrix (no allocation: the tracking loop's).
    pub fn gain_into(&self, p: &DMatrix<f64>, b: &DMatrix<f64>, k: &mut DMatrix<f64>) {
        b.tr_mul_to(p, k);
        self.r_chol.solve_mut(k);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The scalar Riccati equation −ṗ = 2ap − (b²/r)p² + q has a closed form: with
    /// β = √(a² + b²q/r) and roots p± = r(a ± β)/b², p(t) approaches p+ backward in time.
    #[test]
    fn scalar_riccati_matches_the_closed_form() {
        let (a, b, q, r, qf, t0, tf) = (0.7, 1.3, 2.0, 0.5, 0.25, 0.0, 3.0);
        let mut lin = |_t: f64, am: &mut DMatrix<f64>, bm: &mut DMatrix<f64>| {
            am[(0, 0)] = a;
            bm[(0, 0)] = b;
        };
        let lqr = design(
            &mut lin,
            (t0, tf),
            DMatrix::from_element(1, 1, q),
            DMatrix::from_element(1, 1, r),
            DMatrix::from_element(1, 1, qf),
            (1e-10, 1e-12),
        )
        .unwrap();
        let beta = (a * a + b * b * q / r).sqrt();
        let (pp, pm) = (r * (a + beta) / (b * b), r * (a - beta) / (b * b));
        let exact = |t: f64| {
            let c = (qf - pp) / (qf - pm) * (-2.0 * beta * (tf - t)).exp();
            (pp - pm * c) / (1.0 - c)
        };
        let mut p = DMatrix::zeros(1, 1);
        for j in 0..=30 {
            let t = t0 + (tf - t0) * j as f64 / 30.0;
            lqr.p_at(t, &mut p);
            assert!(
                (p[(0, 0)] - exact(t)).abs() < 1e-7 * exact(t).abs(),
                "t = {t}: {} vs {}",
                p[(0, 0)],
                exact(t)
            );
        }
        assert!(lqr.semidefinite);
    }

    /// A long horizon on a time-invariant system drives P(t0) to the algebraic Riccati
    /// solution: for the double integrator with Q = I, R = 1 it is [[√3, 1], [1, √3]].
    #[test]
    fn long_horizon_reaches_the_algebraic_riccati_solution() {
        let mut lin = |_t: f64, am: &mut DMatrix<f64>, bm: &mut DMatrix<f64>| {
            am.fill(0.0);
            am[(0, 1)] = 1.0;
            bm[(0, 0)] = 0.0;
            bm[(1, 0)] = 1.0;
        };
        let lqr = design(
            &mut lin,
            (0.0, 40.0),
            DMatrix::identity(2, 2),
            DMatrix::identity(1, 1),
            DMatrix::zeros(2, 2),
            (1e-10, 1e-12),
        )
        .unwrap();
        let mut p = DMatrix::zeros(2, 2);
        lqr.p_at(0.0, &mut p);
        let s3 = 3f64.sqrt();
        let care = DMatrix::from_row_slice(2, 2, &[s3, 1.0, 1.0, s3]);
        assert!((&p - &care).amax() < 1e-7, "{p}");
    }
}

//! The C¹ cubic Hermite interpolant of a collocation solution, residual estimates and mesh
//! refinement.

use super::{Functions, Solution};

/// The cubic Hermite spline through `(s_i, y_i)` with slopes `f_i`.
pub struct Spline<'a> {
    pub s: &'a [f64],
    pub y: &'a [f64],
    pub f: &'a [f64],
    pub n: usize,
}

impl Spline<'_> {
    fn interval(&self, t: f64) -> usize {
        let m = self.s.len();
        match self.s.binary_search_by(|v| v.total_cmp(&t)) {
            Ok(i) => i.min(m - 2),
            Err(i) => i.saturating_sub(1).min(m - 2),
        }
    }

    /// Value (and derivative) at `t`, written into `y` (and `dy`).
    pub fn eval(&self, t: f64, y: &mut [f64], dy: Option<&mut [f64]>) {
        let n = self.n;
        let i = self.interval(t);
        let h = self.s[i + 1] - self.s[i];
        let x = (t - self.s[i]) / h;
        let (x2, x3) = (x * x, x * x * x);
        let (h00, h10, h01, h11) =
            (2.0 * x3 - 3.0 * x2 + 1.0, x3 - 2.0 * x2 + x, -2.0 * x3 + 3.0 * x2, x3 - x2);
        let (y0, y1) = (&self.y[i * n..(i + 1) * n], &self.y[(i + 1) * n..(i + 2) * n]);
        let (f0, f1) = (&self.f[i * n..(i + 1) * n], &self.f[(i + 1) * n..(i + 2) * n]);
        for a in 0..n {
            y[a] = h00 * y0[a] + h10 * h * f0[a] + h01 * y1[a] + h11 * h * f1[a];
        }
        if let Some(dy) = dy {
            let (d00, d10, d01, d11) =
                (6.0 * x2 - 6.0 * x, 3.0 * x2 - 4.0 * x + 1.0, -6.0 * x2 + 6.0 * x, 3.0 * x2 - 2.0 * x);
            for a in 0..n {
                dy[a] = (d00 * y0[a] + d01 * y1[a]) / h + d10 * f0[a] + d11 * f1[a];
            }
        }
    }
}

/// RMS of the relative residual `(S' - f(s, S)) / (1 + |f|)` on each interval, by 5-point
/// Lobatto quadrature (the residual vanishes at the nodes).
pub(super) fn rms_residuals(fns: &mut dyn Functions, sol: &Solution) -> Result<Vec<f64>, String> {
    let n = sol.n;
    let spline = sol.spline();
    let mut y = vec![0.0; n];
    let mut dy = vec![0.0; n];
    let mut f = vec![0.0; n];
    let c = 0.5 * (3.0f64 / 7.0).sqrt();
    let mut out = Vec::with_capacity(sol.nodes() - 1);
    for i in 0..sol.nodes() - 1 {
        let h = sol.s[i + 1] - sol.s[i];
        let mid = sol.s[i] + 0.5 * h;
        let mut sums = [0.0; 3];
        for (j, t) in [mid, mid - c * h, mid + c * h].into_iter().enumerate() {
            spline.eval(t, &mut y, Some(&mut dy));
            fns.rhs(t, &y, &sol.q, &mut f, None);
            for a in 0..n {
                let r = (dy[a] - f[a]) / (1.0 + f[a].abs());
                sums[j] += r * r;
            }
        }
        let rms = (0.5 * (32.0 / 45.0 * sums[0] + 49.0 / 90.0 * (sums[1] + sums[2]))).sqrt();
        if !rms.is_finite() {
            return Err(format!("the residual on [{}, {}]", sol.s[i], sol.s[i + 1]));
        }
        out.push(rms);
    }
    Ok(out)
}

/// Inserts one node where `tol < rms < 100 tol` and two where `rms ≥ 100 tol` (solve_bvp's
/// rule); `None` if that would exceed `max_nodes`. The new values come from the spline.
pub(super) fn refine(sol: &Solution, rms: &[f64], tol: f64, max_nodes: usize) -> Option<Solution> {
    let mut s = Vec::with_capacity(sol.nodes() * 2);
    for (i, &r) in rms.iter().enumerate() {
        let (a, b) = (sol.s[i], sol.s[i + 1]);
        s.push(a);
        if r >= 100.0 * tol {
            s.push(a + (b - a) / 3.0);
            s.push(a + 2.0 * (b - a) / 3.0);
        } else if r > tol {
            s.push(0.5 * (a + b));
        }
    }
    s.push(sol.s[sol.nodes() - 1]);
    if s.len() > max_nodes {
        return None;
    }
    let n = sol.n;
    let spline = sol.spline();
    let mut y = vec![0.0; s.len() * n];
    for (j, &t) in s.iter().enumerate() {
        spline.eval(t, &mut y[j * n..(j + 1) * n], None);
    }
    Some(Solution { f: vec![0.0; y.len()], s, y, q: sol.q.clone(), n })
}

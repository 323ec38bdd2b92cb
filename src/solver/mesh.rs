//! The C¹ cubic Hermite interpolant of a collocation solution, residual estimates and mesh
//! refinement.

use std::cell::Cell;

use super::{Functions, Solution};

/// The cubic Hermite spline through `(s_i, y_i)` with slopes `f_i`.
pub struct Spline<'a> {
    pub s: &'a [f64],
    pub y: &'a [f64],
    pub f: &'a [f64],
    pub n: usize,
    /// MIRK6 stages (K3, K4, K5 per interval); empty for the cubic Hermite interpolant.
    pub stages: &'a [f64],
    /// The interval of the last evaluation: callers go through increasing times (a mesh's
    /// points, a resampling), so the next one is there or in the next interval, without
    /// a binary search over a large mesh.
    last: Cell<usize>,
}

/// `∫_0^τ L_j` and `L_j(τ)` for the Lagrange basis on 0, 1/4, 1/2, 3/4, 1 (MIRK6's stage
/// times), in the order K1 (0), K2 (1), K3 (1/4), K4 (3/4), K5 (1/2).
fn quartic_basis(tau: f64) -> ([f64; 5], [f64; 5]) {
    const NODES: [f64; 5] = [0.0, 1.0, 0.25, 0.75, 0.5];
    let mut integral = [0.0; 5];
    let mut value = [0.0; 5];
    for j in 0..5 {
        // Monomial coefficients of L_j.
        let (mut coef, mut len) = ([1.0, 0.0, 0.0, 0.0, 0.0], 1);
        let mut denom = 1.0;
        for (m, &tm) in NODES.iter().enumerate() {
            if m == j {
                continue;
            }
            // coef · (τ − tm), highest power first so that each is read before it changes.
            for p in (0..len).rev() {
                coef[p + 1] += coef[p];
                coef[p] *= -tm;
            }
            len += 1;
            denom *= NODES[j] - tm;
        }
        let (mut v, mut int, mut pw) = (0.0, 0.0, 1.0);
        for (p, &c) in coef.iter().enumerate() {
            v += c * pw;
            pw *= tau;
            int += c * pw / (p + 1) as f64;
        }
        value[j] = v / denom;
        integral[j] = int / denom;
    }
    (integral, value)
}

impl<'a> Spline<'a> {
    pub fn new(s: &'a [f64], y: &'a [f64], f: &'a [f64], n: usize, stages: &'a [f64]) -> Self {
        Spline { s, y, f, n, stages, last: Cell::new(0) }
    }

    fn interval(&self, t: f64) -> usize {
        let m = self.s.len();
        let last = self.last.get();
        for i in [last, last + 1] {
            if i + 1 < m && self.s[i] <= t && t < self.s[i + 1] {
                self.last.set(i);
                return i;
            }
        }
        let i = match self.s.binary_search_by(|v| v.total_cmp(&t)) {
            Ok(i) => i.min(m - 2),
            Err(i) => i.saturating_sub(1).min(m - 2),
        };
        self.last.set(i);
        i
    }

    /// Value (and derivative) at `t`, written into `y` (and `dy`).
    pub fn eval(&self, t: f64, y: &mut [f64], dy: Option<&mut [f64]>) {
        self.eval_in(self.interval(t), t, y, dy);
    }

    /// [`Spline::eval_in`] with slopes at several `ts` in interval `i`, `n` values each in
    /// `y` and `dy`: the interval's slices taken once (the residual estimate's three points).
    pub fn eval_points_in(&self, i: usize, ts: &[f64], y: &mut [f64], dy: &mut [f64]) {
        let n = self.n;
        if !self.stages.is_empty() {
            for ((&t, y), dy) in ts.iter().zip(y.chunks_exact_mut(n)).zip(dy.chunks_exact_mut(n)) {
                self.eval_in(i, t, y, Some(dy));
            }
            return;
        }
        let h = self.s[i + 1] - self.s[i];
        let (y0, y1) = (&self.y[i * n..(i + 1) * n], &self.y[(i + 1) * n..(i + 2) * n]);
        let (f0, f1) = (&self.f[i * n..(i + 1) * n], &self.f[(i + 1) * n..(i + 2) * n]);
        for ((&t, y), dy) in ts.iter().zip(y.chunks_exact_mut(n)).zip(dy.chunks_exact_mut(n)) {
            hermite((t - self.s[i]) / h, h, [y0, y1, f0, f1], y, Some(dy));
        }
    }

    /// [`Spline::eval`] at a `t` known to be in interval `i` (or at its ends).
    pub fn eval_in(&self, i: usize, t: f64, y: &mut [f64], dy: Option<&mut [f64]>) {
        let n = self.n;
        let h = self.s[i + 1] - self.s[i];
        let x = (t - self.s[i]) / h;
        if !self.stages.is_empty() {
            // MIRK6: S' is the quartic through the five stages, S = y_i + h ∫ S'.
            let (int, val) = quartic_basis(x);
            let st = &self.stages[i * 3 * n..(i + 1) * 3 * n];
            let ks: [&[f64]; 5] = [
                &self.f[i * n..(i + 1) * n],
                &self.f[(i + 1) * n..(i + 2) * n],
                &st[..n],
                &st[n..2 * n],
                &st[2 * n..],
            ];
            for a in 0..n {
                y[a] = self.y[i * n + a] + h * (0..5).map(|j| int[j] * ks[j][a]).sum::<f64>();
            }
            if let Some(dy) = dy {
                for a in 0..n {
                    dy[a] = (0..5).map(|j| val[j] * ks[j][a]).sum();
                }
            }
            return;
        }
        let (y0, y1) = (&self.y[i * n..(i + 1) * n], &self.y[(i + 1) * n..(i + 2) * n]);
        let (f0, f1) = (&self.f[i * n..(i + 1) * n], &self.f[(i + 1) * n..(i + 2) * n]);
        hermite(x, h, [y0, y1, f0, f1], &mut y[..n], dy.map(|dy| &mut dy[..n]));
    }
}

/// The cubic Hermite interpolant of one interval (length `h`; node values and slopes
/// `[y0, y1, f0, f1]`) at `x ∈ [0, 1]` into `y`, and its slope into `dy`.
#[inline(always)]
fn hermite(x: f64, h: f64, [y0, y1, f0, f1]: [&[f64]; 4], y: &mut [f64], dy: Option<&mut [f64]>) {
    let (x2, x3) = (x * x, x * x * x);
    let (h00, h10, h01, h11) = (2.0 * x3 - 3.0 * x2 + 1.0, x3 - 2.0 * x2 + x, -2.0 * x3 + 3.0 * x2, x3 - x2);
    let (g10, g11) = (h10 * h, h11 * h);
    for (o, ((&a0, &a1), (&b0, &b1))) in y.iter_mut().zip(y0.iter().zip(y1).zip(f0.iter().zip(f1))) {
        *o = h00 * a0 + g10 * b0 + h01 * a1 + g11 * b1;
    }
    if let Some(dy) = dy {
        let (d00, d10, d01, d11) =
            (6.0 * x2 - 6.0 * x, 3.0 * x2 - 4.0 * x + 1.0, -6.0 * x2 + 6.0 * x, 3.0 * x2 - 2.0 * x);
        for (o, ((&a0, &a1), (&b0, &b1))) in dy.iter_mut().zip(y0.iter().zip(y1).zip(f0.iter().zip(f1))) {
            *o = (d00 * a0 + d01 * a1) / h + d10 * b0 + d11 * b1;
        }
    }
}

/// RMS of the relative residual `(S' - f(s, S)) / (1 + |f|)` on each interval, by 5-point
/// Lobatto quadrature (the residual vanishes at the nodes).
pub(super) fn rms_residuals(fns: &mut dyn Functions, sol: &Solution) -> Result<Vec<f64>, String> {
    /// Intervals whose points are evaluated in one batch (bounded scratch on large meshes;
    /// enough points that the evaluator may share them between cores).
    const CHUNK: usize = 2048;
    /// Points from which the spline is evaluated on both cores.
    const PARALLEL_POINTS: usize = 4096;
    /// An interval's index in the chunk, its three points' values and slopes, their times.
    type Point<'a> = (usize, ((&'a mut [f64], &'a mut [f64]), &'a [f64]));
    let n = sol.n;
    let c = 0.5 * (3.0f64 / 7.0).sqrt();
    let intervals = sol.nodes() - 1;
    let len = 3 * CHUNK.min(intervals);
    let (mut t, mut y, mut dy, mut f) =
        (Vec::with_capacity(len), vec![0.0; len * n], vec![0.0; len * n], vec![0.0; len * n]);
    let mut out = Vec::with_capacity(intervals);
    for first in (0..intervals).step_by(CHUNK) {
        let chunk = first..(first + CHUNK).min(intervals);
        // The three Lobatto points of every interval of the chunk, evaluated together.
        t.clear();
        for i in chunk.clone() {
            let h = sol.s[i + 1] - sol.s[i];
            let mid = sol.s[i] + 0.5 * h;
            t.extend([mid, mid - c * h, mid + c * h]);
        }
        let points = t.len() * n;
        // Interval `first + l` has points 3l..3l+3; a spline per thread (it is not Sync:
        // its search hint is a Cell).
        let at = |spline: &mut Spline, (l, ((y, dy), t)): Point| spline.eval_points_in(first + l, t, y, dy);
        let (ys, dys) = (&mut y[..points], &mut dy[..points]);
        let (s, sy, sf, stages) = (&sol.s[..], &sol.y[..], &sol.f[..], &sol.stages[..]);
        let spline = || Spline::new(s, sy, sf, n, stages);
        if t.len() >= PARALLEL_POINTS {
            use rayon::prelude::*;
            let each = ys.par_chunks_mut(3 * n).zip(dys.par_chunks_mut(3 * n)).zip(t.par_chunks(3));
            each.enumerate().with_min_len(256).for_each_init(spline, at);
        } else {
            let mut one = spline();
            let each = ys.chunks_mut(3 * n).zip(dys.chunks_mut(3 * n)).zip(t.chunks(3));
            each.enumerate().for_each(|item| at(&mut one, item));
        }
        fns.rhs_many(&t, &y[..points], &sol.q, &mut f[..points], None);
        for (l, i) in chunk.enumerate() {
            let mut sums = [0.0; 3];
            for (j, sum) in sums.iter_mut().enumerate() {
                let p = 3 * l + j;
                for a in 0..n {
                    let (fa, da) = (f[p * n + a], dy[p * n + a]);
                    let r = (da - fa) / (1.0 + fa.abs());
                    *sum += r * r;
                }
            }
            let rms = (0.5 * (32.0 / 45.0 * sums[0] + 49.0 / 90.0 * (sums[1] + sums[2]))).sqrt();
            if !rms.is_finite() {
                return Err(format!("the residual on [{}, {}]", sol.s[i], sol.s[i + 1]));
            }
            out.push(rms);
        }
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
    Some(resample(sol, s))
}

/// Equidistribution (as MIRKDC/BVP_SOLVER): the defect of the continuous solution scales as
/// h^(p-1) for a method of order p, so interval i needs about `(rms_i / (θ tol))^(1/(p-1))`
/// pieces; the new mesh
/// places that many nodes by inverting the cumulative monitor, which refines where the
/// residual is large and coarsens where it is far below tol. Clamped to [N/2, 4N] nodes
/// against oscillation; `None` beyond `max_nodes`.
pub(super) fn equidistribute(
    sol: &Solution,
    rms: &[f64],
    tol: f64,
    max_nodes: usize,
    order: super::Order,
) -> Option<Solution> {
    const THETA: f64 = 0.4;
    let m = sol.nodes();
    // The defect of the continuous solution scales as h^(order - 1).
    let exponent = 1.0 / (order.value() as f64 - 1.0);
    let weights: Vec<f64> = rms.iter().map(|&r| (r / (THETA * tol)).powf(exponent).max(1e-3)).collect();
    let total: f64 = weights.iter().sum();
    let target = (total.ceil() as usize + 1).clamp(m.div_ceil(2).max(3), 4 * m);
    if target > max_nodes {
        return None;
    }
    // Invert the piecewise-linear cumulative monitor at equally spaced levels.
    let mut cum = vec![0.0; m];
    for i in 0..m - 1 {
        cum[i + 1] = cum[i] + weights[i];
    }
    let mut s = Vec::with_capacity(target);
    let mut i = 0;
    for j in 0..target {
        let level = total * j as f64 / (target - 1) as f64;
        while i < m - 2 && cum[i + 1] < level {
            i += 1;
        }
        let frac = ((level - cum[i]) / (cum[i + 1] - cum[i])).clamp(0.0, 1.0);
        s.push(sol.s[i] + frac * (sol.s[i + 1] - sol.s[i]));
    }
    s[0] = sol.s[0];
    s[target - 1] = sol.s[m - 1];
    s.dedup();
    Some(resample(sol, s))
}

/// The solution's continuous interpolant on a new mesh: the guess for the next pass.
fn resample(sol: &Solution, s: Vec<f64>) -> Solution {
    let n = sol.n;
    let spline = sol.spline();
    let mut y = vec![0.0; s.len() * n];
    for (j, &t) in s.iter().enumerate() {
        spline.eval(t, &mut y[j * n..(j + 1) * n], None);
    }
    Solution { f: vec![0.0; y.len()], s, y, q: sol.q.clone(), n, stages: Vec::new() }
}

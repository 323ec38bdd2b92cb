//! Static problems (lecture 3.2): every stationary point of the Lagrangian found from many
//! starts, deduplicated and classified by the second-order conditions on the tangent space
//! of the constraints.

use crate::Compiled;
use crate::derive::Derived;
use crate::model::Problem;
use crate::numeric::{Tape, dense};
use crate::symbolic::{ExprId, Sym};
use rustc_hash::FxHashMap;
use serde::Serialize;

#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum PointKind {
    Minimum,
    Maximum,
    Saddle,
    /// The reduced Hessian is singular: second-order conditions do not decide.
    Degenerate,
}

#[derive(Clone, Debug, Serialize)]
pub struct Candidate {
    pub point: Vec<(String, f64)>,
    pub multipliers: Vec<(String, f64)>,
    /// The objective as the user wrote it (not negated for `maximize`).
    pub objective: f64,
    pub kind: PointKind,
}

#[derive(Clone, Debug, Serialize)]
pub struct StaticSolution {
    pub candidates: Vec<Candidate>,
    /// Index into `candidates` of the optimum (best minimum, or best maximum for `maximize`).
    pub optimum: Option<usize>,
    pub starts: usize,
    pub solve_seconds: f64,
}

/// Symmetric eigenvalues by cyclic Jacobi rotations (small matrices).
fn eigenvalues(mut a: Vec<f64>, n: usize) -> Vec<f64> {
    for _ in 0..100 {
        let off: f64 = (0..n)
            .flat_map(|i| (0..n).map(move |j| (i, j)))
            .filter(|(i, j)| i != j)
            .map(|(i, j)| a[i * n + j].powi(2))
            .sum();
        if off < 1e-24 {
            break;
        }
        for p in 0..n {
            for q in p + 1..n {
                let apq = a[p * n + q];
                if apq.abs() < 1e-300 {
                    continue;
                }
                let theta = (a[q * n + q] - a[p * n + p]) / (2.0 * apq);
                let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
                let t = if theta == 0.0 { 1.0 } else { t };
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                for k in 0..n {
                    let (akp, akq) = (a[k * n + p], a[k * n + q]);
                    a[k * n + p] = c * akp - s * akq;
                    a[k * n + q] = s * akp + c * akq;
                }
                for k in 0..n {
                    let (apk, aqk) = (a[p * n + k], a[q * n + k]);
                    a[p * n + k] = c * apk - s * aqk;
                    a[q * n + k] = s * apk + c * aqk;
                }
            }
        }
    }
    (0..n).map(|i| a[i * n + i]).collect()
}

/// An orthonormal basis (columns, n×r row-major) of the null space of the m×n matrix `a`.
fn null_space(a: &[f64], m: usize, n: usize) -> (Vec<f64>, usize) {
    // Orthonormalise the constraint gradients, then complete with the unit vectors.
    let mut basis: Vec<Vec<f64>> = Vec::new();
    let add = |v: Vec<f64>, basis: &mut Vec<Vec<f64>>| -> bool {
        let mut w = v;
        for b in basis.iter() {
            let d: f64 = w.iter().zip(b).map(|(x, y)| x * y).sum();
            for (x, y) in w.iter_mut().zip(b) {
                *x -= d * y;
            }
        }
        let norm = w.iter().map(|x| x * x).sum::<f64>().sqrt();
        if norm > 1e-9 {
            basis.push(w.into_iter().map(|x| x / norm).collect());
            true
        } else {
            false
        }
    };
    for i in 0..m {
        add(a[i * n..(i + 1) * n].to_vec(), &mut basis);
    }
    let rank = basis.len();
    for j in 0..n {
        let mut e = vec![0.0; n];
        e[j] = 1.0;
        add(e, &mut basis);
    }
    let r = n - rank;
    let mut z = vec![0.0; n * r];
    for (c, b) in basis[rank..].iter().enumerate() {
        for i in 0..n {
            z[i * r + c] = b[i];
        }
    }
    (z, r)
}

pub fn solve_static(c: &Compiled) -> Option<StaticSolution> {
    let (Problem::Static(p), Derived::Static(d)) = (&c.problem, &c.derived) else { return None };
    let start = std::time::Instant::now();
    let arena = &c.arena;
    let mut values: FxHashMap<Sym, f64> = p.constants.iter().map(|k| (k.sym, k.value)).collect();
    if let Some(pi) = arena.lookup_symbol("pi") {
        values.insert(pi, std::f64::consts::PI);
    }
    let (nv, nm) = (p.variables.len(), d.multipliers.len());
    let mut outs: Vec<ExprId> = d.conditions.clone();
    outs.extend(d.jacobian.iter().flatten().copied());
    // The Hessian of L in the variables is the top-left block of the Jacobian; the
    // constraint gradients are the bottom-left block. The objective for reporting:
    outs.push(p.objective);
    let tape = Tape::compile(arena, &d.unknowns, &values, &outs).ok()?;
    let dim = nv + nm;
    let mut regs = vec![0.0; tape.n_registers()];
    let mut out = vec![0.0; tape.n_outputs()];
    let mut found: Vec<Vec<f64>> = Vec::new();
    // Deterministic starts: a quasi-random (Halton) sequence in a box around the origin.
    let halton = |i: usize, base: usize| {
        let (mut f, mut r, mut k) = (1.0, 0.0, i);
        while k > 0 {
            f /= base as f64;
            r += f * (k % base) as f64;
            k /= base;
        }
        r
    };
    const PRIMES: [usize; 12] = [2, 3, 5, 7, 11, 13, 17, 19, 23, 29, 31, 37];
    let starts = 400;
    for s in 1..=starts {
        let mut w: Vec<f64> = (0..dim).map(|j| 8.0 * (halton(s, PRIMES[j % 12]) - 0.5)).collect();
        let mut ok = false;
        for _ in 0..50 {
            tape.eval(&w, &mut regs, &mut out);
            let f = &out[..dim];
            let norm = f.iter().fold(0.0f64, |a, v| a.max(v.abs()));
            if !norm.is_finite() {
                break;
            }
            if norm < 1e-12 {
                ok = true;
                break;
            }
            let Some(step) = dense::solve_many(&out[dim..dim + dim * dim], dim, f, 1) else { break };
            for (x, dx) in w.iter_mut().zip(step) {
                *x -= dx;
            }
        }
        if ok && !found.iter().any(|g| g.iter().zip(&w).all(|(a, b)| (a - b).abs() < 1e-6 * (1.0 + a.abs())))
        {
            found.push(w);
        }
    }
    found.sort_by(|a, b| {
        a.iter().zip(b).map(|(x, y)| x.total_cmp(y)).find(|o| o.is_ne()).unwrap_or(std::cmp::Ordering::Equal)
    });
    let sign = if p.maximize { -1.0 } else { 1.0 };
    let mut candidates = Vec::new();
    for w in &found {
        tape.eval(w, &mut regs, &mut out);
        let jac = &out[dim..dim + dim * dim];
        let hess: Vec<f64> = (0..nv).flat_map(|i| (0..nv).map(move |j| jac[i * dim + j])).collect();
        let grads: Vec<f64> = (0..nm).flat_map(|i| (0..nv).map(move |j| jac[(nv + i) * dim + j])).collect();
        let (z, r) = null_space(&grads, nm, nv);
        // Reduced Hessian Z^T H Z.
        let mut red = vec![0.0; r * r];
        for a in 0..r {
            for b in 0..r {
                let mut v = 0.0;
                for i in 0..nv {
                    for j in 0..nv {
                        v += z[i * r + a] * hess[i * nv + j] * z[j * r + b];
                    }
                }
                red[a * r + b] = v;
            }
        }
        let ev = eigenvalues(red, r);
        let scale = hess.iter().fold(1.0f64, |a, v| a.max(v.abs()));
        let kind_min = if ev.iter().any(|e| e.abs() <= 1e-9 * scale) {
            PointKind::Degenerate
        } else if ev.iter().all(|e| *e > 0.0) {
            PointKind::Minimum
        } else if ev.iter().all(|e| *e < 0.0) {
            PointKind::Maximum
        } else {
            PointKind::Saddle
        };
        // Kinds of the user's objective (the problem minimises -f for `maximize`).
        let kind = match (p.maximize, kind_min) {
            (true, PointKind::Minimum) => PointKind::Maximum,
            (true, PointKind::Maximum) => PointKind::Minimum,
            (_, k) => k,
        };
        candidates.push(Candidate {
            point: p.variables.iter().zip(w).map(|(v, x)| (v.0.clone(), *x)).collect(),
            multipliers: d
                .multipliers
                .iter()
                .zip(&w[nv..])
                .map(|(m, x)| (arena.sym_name(*m).to_string(), *x))
                .collect(),
            objective: sign * out[dim + dim * dim],
            kind,
        });
    }
    let wanted = if p.maximize { PointKind::Maximum } else { PointKind::Minimum };
    let optimum = candidates
        .iter()
        .enumerate()
        .filter(|(_, c)| c.kind == wanted)
        .min_by(|a, b| (sign * a.1.objective).total_cmp(&(sign * b.1.objective)))
        .map(|(i, _)| i);
    Some(StaticSolution { candidates, optimum, starts, solve_seconds: start.elapsed().as_secs_f64() })
}

#[cfg(test)]
mod tests {
    #[test]
    fn eigenvalues_of_a_symmetric_matrix() {
        let mut ev = super::eigenvalues(vec![2.0, 1.0, 1.0, 2.0], 2);
        ev.sort_by(f64::total_cmp);
        assert!((ev[0] - 1.0).abs() < 1e-12 && (ev[1] - 3.0).abs() < 1e-12);
    }
}

//! Exact solution of small linear systems with symbolic coefficients.

use crate::symbolic::{Arena, ExprId};

/// Solves `A x = b` by Gaussian elimination; `None` if `A` is singular.
/// Pivots are chosen among structurally non-zero entries, numbers first.
pub fn solve(arena: &mut Arena, mut a: Vec<Vec<ExprId>>, mut b: Vec<ExprId>) -> Option<Vec<ExprId>> {
    let n = b.len();
    for col in 0..n {
        let candidates: Vec<usize> = (col..n).filter(|&r| !arena.is_zero(a[r][col])).collect();
        let pivot = candidates
            .iter()
            .copied()
            .find(|&r| arena.as_num(a[r][col]).is_some())
            .or_else(|| candidates.first().copied())?;
        a.swap(col, pivot);
        b.swap(col, pivot);
        for r in col + 1..n {
            if arena.is_zero(a[r][col]) {
                continue;
            }
            let factor = arena.div(a[r][col], a[col][col]);
            let pivot_row = a[col].clone();
            for (entry, &p) in a[r].iter_mut().zip(&pivot_row).skip(col) {
                let t = arena.mul2(factor, p);
                *entry = arena.sub(*entry, t);
            }
            let t = arena.mul2(factor, b[col]);
            b[r] = arena.sub(b[r], t);
        }
    }
    let mut x = vec![arena.zero(); n];
    for r in (0..n).rev() {
        let mut acc = b[r];
        for c in r + 1..n {
            let t = arena.mul2(a[r][c], x[c]);
            acc = arena.sub(acc, t);
        }
        if arena.is_zero(a[r][r]) {
            return None;
        }
        x[r] = arena.div(acc, a[r][r]);
    }
    Some(x)
}

/// Whether a small numeric symmetric matrix is positive definite (nalgebra's Cholesky).
pub fn positive_definite(m: &[Vec<f64>]) -> bool {
    let n = m.len();
    if m.iter().flatten().any(|v| !v.is_finite()) {
        return false;
    }
    nalgebra::Cholesky::new(nalgebra::DMatrix::from_fn(n, n, |i, j| m[i][j])).is_some()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn solves_a_symbolic_two_by_two_system() {
        let mut a = Arena::new();
        let (p, q, b) = (a.named("p"), a.named("q"), a.named("b"));
        let two = a.num(2.0);
        let zero = a.zero();
        // [b 0; 0 2] x = [-p; -q]
        let np = a.neg(p);
        let nq = a.neg(q);
        let x = solve(&mut a, vec![vec![b, zero], vec![zero, two]], vec![np, nq]).unwrap();
        assert_eq!(a.text(x[0]), "-p/b");
        assert_eq!(a.text(x[1]), "-q/2");
    }

    #[test]
    fn detects_singular_and_definite() {
        let mut a = Arena::new();
        let one = a.one();
        assert!(solve(&mut a, vec![vec![one, one], vec![one, one]], vec![one, one]).is_none());
        assert!(positive_definite(&[vec![2.0, 1.0], vec![1.0, 2.0]]));
        assert!(!positive_definite(&[vec![1.0, 2.0], vec![2.0, 1.0]]));
    }
}

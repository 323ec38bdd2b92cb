//! Small dense linear algebra over row-major slices, by nalgebra: the algebraic-control
//! elimination and the static problems' second-order test. (The large sparse and banded
//! systems of the solvers go to faer.)

use nalgebra::{DMatrix, SymmetricEigen};

/// Solves `A X = B` for `A` n×n and `B` n×c (row-major); `None` if `A` is singular or the
/// solution is not finite.
pub(crate) fn solve_many(a: &[f64], n: usize, b: &[f64], c: usize) -> Option<Vec<f64>> {
    // One algebraic control is the common case in the solver's hot loop, and a 1×1 system
    // is a division: nalgebra's general path costs 1.5× on the whole solve there
    // (`cargo bench --bench solve -- nonlinear_control`).
    if n == 1 {
        let out: Vec<f64> = b.iter().map(|v| v / a[0]).collect();
        return (a[0] != 0.0 && out.iter().all(|v| v.is_finite())).then_some(out);
    }
    let lu = DMatrix::from_row_slice(n, n, a).lu();
    let x = lu.solve(&DMatrix::from_row_slice(n, c, b))?;
    // nalgebra is column-major; the callers are row-major.
    let out: Vec<f64> = x.transpose().as_slice().to_vec();
    out.iter().all(|v| v.is_finite()).then_some(out)
}

/// Whether a symmetric n×n matrix (row-major) is positive definite (Cholesky).
pub(crate) fn positive_definite(a: &[f64], n: usize) -> bool {
    if n == 1 {
        return a[0] > 0.0;
    }
    a.iter().all(|v| v.is_finite()) && nalgebra::Cholesky::new(DMatrix::from_row_slice(n, n, a)).is_some()
}

/// The eigenvalues of a symmetric n×n matrix (row-major), ascending.
pub(crate) fn symmetric_eigenvalues(a: &[f64], n: usize) -> Vec<f64> {
    if n == 0 {
        return Vec::new();
    }
    let mut ev: Vec<f64> =
        SymmetricEigen::new(DMatrix::from_row_slice(n, n, a)).eigenvalues.iter().copied().collect();
    ev.sort_by(f64::total_cmp);
    ev
}

/// An orthonormal basis of the null space of the m×n matrix `a` (row-major), as the columns
/// of an n×r matrix (row-major), and r. Rank by the singular values, relative to the largest.
pub(crate) fn null_space(a: &[f64], m: usize, n: usize) -> (Vec<f64>, usize) {
    if n == 0 {
        return (Vec::new(), 0);
    }
    // Zero rows up to n make the SVD's V square, so it spans the whole space.
    let mut padded = a.to_vec();
    padded.resize(m.max(n) * n, 0.0);
    let svd = DMatrix::from_row_slice(m.max(n), n, &padded).svd(false, true);
    let Some(v_t) = svd.v_t else { return (Vec::new(), 0) };
    let largest = svd.singular_values.iter().fold(0.0f64, |a, &s| a.max(s));
    let null: Vec<usize> = (0..n).filter(|&i| svd.singular_values[i] <= 1e-9 * largest.max(1.0)).collect();
    let r = null.len();
    let mut z = vec![0.0; n * r];
    for (c, &row) in null.iter().enumerate() {
        for i in 0..n {
            z[i * r + c] = v_t[(row, i)];
        }
    }
    (z, r)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn solves_with_pivoting() {
        let x = solve_many(&[0.0, 2.0, 1.0, 1.0], 2, &[4.0, 3.0], 1).unwrap();
        assert!((x[0] - 1.0).abs() < 1e-15 && (x[1] - 2.0).abs() < 1e-15);
        assert!(solve_many(&[1.0, 2.0, 2.0, 4.0], 2, &[1.0, 1.0], 1).is_none());
        // Two right-hand sides, row-major in and out.
        let x = solve_many(&[2.0, 0.0, 0.0, 4.0], 2, &[2.0, 4.0, 4.0, 8.0], 2).unwrap();
        assert_eq!(x, vec![1.0, 2.0, 1.0, 2.0]);
    }

    #[test]
    fn eigenvalues_of_a_symmetric_matrix() {
        let ev = symmetric_eigenvalues(&[2.0, 1.0, 1.0, 2.0], 2);
        assert!((ev[0] - 1.0).abs() < 1e-12 && (ev[1] - 3.0).abs() < 1e-12);
    }

    #[test]
    fn null_space_is_orthonormal_and_annihilated() {
        // One constraint gradient in R^3: a plane.
        let a = [1.0, 2.0, 2.0];
        let (z, r) = null_space(&a, 1, 3);
        assert_eq!(r, 2);
        for c in 0..r {
            let dot: f64 = (0..3).map(|i| a[i] * z[i * r + c]).sum();
            assert!(dot.abs() < 1e-12);
            let norm: f64 = (0..3).map(|i| z[i * r + c].powi(2)).sum();
            assert!((norm - 1.0).abs() < 1e-12);
        }
        // Dependent rows count once.
        assert_eq!(null_space(&[1.0, 1.0, 2.0, 2.0], 2, 2).1, 1);
        assert_eq!(null_space(&[], 0, 2).1, 2);
    }
}

//! Small dense linear solves (Gaussian elimination with partial pivoting).

/// Solves `A X = B` for `A` n×n and `B` n×c (row-major); `None` if `A` is singular.
pub fn solve_many(a: &[f64], n: usize, b: &[f64], c: usize) -> Option<Vec<f64>> {
    let mut a = a.to_vec();
    let mut x = b.to_vec();
    for col in 0..n {
        let p = (col..n).max_by(|&i, &j| a[i * n + col].abs().total_cmp(&a[j * n + col].abs()))?;
        if a[p * n + col] == 0.0 || !a[p * n + col].is_finite() {
            return None;
        }
        if p != col {
            for j in 0..n {
                a.swap(p * n + j, col * n + j);
            }
            for j in 0..c {
                x.swap(p * c + j, col * c + j);
            }
        }
        for r in col + 1..n {
            let f = a[r * n + col] / a[col * n + col];
            if f == 0.0 {
                continue;
            }
            for j in col..n {
                a[r * n + j] -= f * a[col * n + j];
            }
            for j in 0..c {
                x[r * c + j] -= f * x[col * c + j];
            }
        }
    }
    for r in (0..n).rev() {
        for j in 0..c {
            let mut v = x[r * c + j];
            for i in r + 1..n {
                v -= a[r * n + i] * x[i * c + j];
            }
            x[r * c + j] = v / a[r * n + r];
        }
    }
    Some(x)
}

#[cfg(test)]
mod tests {
    #[test]
    fn solves_with_pivoting() {
        let x = super::solve_many(&[0.0, 2.0, 1.0, 1.0], 2, &[4.0, 3.0], 1).unwrap();
        assert_eq!(x, vec![1.0, 2.0]);
        assert!(super::solve_many(&[1.0, 2.0, 2.0, 4.0], 2, &[1.0, 1.0], 1).is_none());
    }
}

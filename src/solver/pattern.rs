//! Sparsity patterns of Jacobian blocks and the few products and sums the collocation
//! equations take of them, on values stored in pattern order (row-major, columns ascending).
//!
//! A chain of many coupled states has Jacobians with a handful of non-zeros per row; kept
//! dense, one n×n block per mesh node is what bounds the problem size (200 lags: 0.65 GB).

/// The structure of a `rows × cols` matrix: per row, its non-zero columns, ascending.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Pattern {
    cols: usize,
    /// Row `i`'s entries are `idx[ptr[i]..ptr[i + 1]]`.
    ptr: Vec<usize>,
    idx: Vec<usize>,
}

impl Pattern {
    /// From each row's columns (any order, duplicates allowed).
    pub fn from_rows(cols: usize, rows: impl IntoIterator<Item = Vec<usize>>) -> Self {
        let mut ptr = vec![0];
        let mut idx = Vec::new();
        for mut row in rows {
            row.sort_unstable();
            row.dedup();
            debug_assert!(row.last().is_none_or(|&c| c < cols));
            idx.extend(row);
            ptr.push(idx.len());
        }
        Pattern { cols, ptr, idx }
    }

    pub fn identity(n: usize) -> Self {
        Self::from_rows(n, (0..n).map(|i| vec![i]))
    }

    pub fn rows(&self) -> usize {
        self.ptr.len() - 1
    }

    pub fn cols(&self) -> usize {
        self.cols
    }

    pub fn nnz(&self) -> usize {
        self.idx.len()
    }

    /// The positions of row `i`'s entries in the values.
    pub fn range(&self, i: usize) -> std::ops::Range<usize> {
        self.ptr[i]..self.ptr[i + 1]
    }

    /// Row `i`'s columns.
    pub fn row(&self, i: usize) -> &[usize] {
        &self.idx[self.range(i)]
    }

    /// The entries as `(row, column)`, in value order.
    pub fn entries(&self) -> impl Iterator<Item = (usize, usize)> + '_ {
        (0..self.rows()).flat_map(move |i| self.row(i).iter().map(move |&c| (i, c)))
    }

    pub fn union(&self, other: &Pattern) -> Pattern {
        Self::from_rows(self.cols, (0..self.rows()).map(|i| [self.row(i), other.row(i)].concat()))
    }

    /// The structure of `self · other`.
    pub fn product(&self, other: &Pattern) -> Pattern {
        Self::from_rows(
            other.cols,
            (0..self.rows())
                .map(|i| self.row(i).iter().flat_map(|&c| other.row(c).iter().copied()).collect()),
        )
    }

    /// Values on this pattern written into a dense row-major matrix (zeros elsewhere).
    pub fn scatter(&self, vals: &[f64], dense: &mut [f64]) {
        dense.fill(0.0);
        for i in 0..self.rows() {
            let row = &mut dense[i * self.cols..(i + 1) * self.cols];
            for e in self.range(i) {
                row[self.idx[e]] = vals[e];
            }
        }
    }

    /// The values of a dense row-major matrix at this pattern's entries.
    pub fn gather(&self, dense: &[f64], vals: &mut [f64]) {
        for (e, (i, c)) in self.entries().enumerate() {
            vals[e] = dense[i * self.cols + c];
        }
    }
}

/// A matrix as a pattern and its values.
#[derive(Copy, Clone)]
pub struct Sp<'a> {
    pub p: &'a Pattern,
    pub v: &'a [f64],
}

/// Scratch for sums and products into a target pattern: where each column of the current
/// target row is stored (`usize::MAX`: not in the row).
#[derive(Default)]
pub struct Workspace {
    pos: Vec<usize>,
}

impl Workspace {
    pub fn new(cols: usize) -> Self {
        Workspace { pos: vec![usize::MAX; cols] }
    }

    fn mark(&mut self, target: &Pattern, i: usize) {
        if self.pos.len() < target.cols {
            self.pos.resize(target.cols, usize::MAX);
        }
        for (e, &c) in target.range(i).zip(target.row(i)) {
            self.pos[c] = e;
        }
    }

    fn unmark(&mut self, target: &Pattern, i: usize) {
        for &c in target.row(i) {
            self.pos[c] = usize::MAX;
        }
    }

    /// `out = diag·I + Σ α·A + Σ β·(B·C)`, on `target`, which must hold every term's entries.
    pub fn combine(
        &mut self,
        target: &Pattern,
        out: &mut [f64],
        diag: f64,
        sums: &[(f64, Sp<'_>)],
        products: &[(f64, Sp<'_>, Sp<'_>)],
    ) {
        out.fill(0.0);
        for i in 0..target.rows() {
            self.mark(target, i);
            if diag != 0.0 {
                out[self.pos[i]] += diag;
            }
            for &(alpha, a) in sums {
                for (e, &c) in a.p.range(i).zip(a.p.row(i)) {
                    out[self.pos[c]] += alpha * a.v[e];
                }
            }
            for &(beta, b, c) in products {
                for (e, &j) in b.p.range(i).zip(b.p.row(i)) {
                    let w = beta * b.v[e];
                    for (f, &col) in c.p.range(j).zip(c.p.row(j)) {
                        out[self.pos[col]] += w * c.v[f];
                    }
                }
            }
            self.unmark(target, i);
        }
    }
}

/// `out += α·A·D` for a dense row-major `D` with `k` columns.
pub fn mul_dense(alpha: f64, a: Sp<'_>, d: &[f64], k: usize, out: &mut [f64]) {
    for i in 0..a.p.rows() {
        for (e, &c) in a.p.range(i).zip(a.p.row(i)) {
            let w = alpha * a.v[e];
            for col in 0..k {
                out[i * k + col] += w * d[c * k + col];
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dense_of(p: &Pattern, v: &[f64]) -> Vec<f64> {
        let mut d = vec![0.0; p.rows() * p.cols()];
        p.scatter(v, &mut d);
        d
    }

    #[test]
    fn combine_matches_dense_arithmetic() {
        let a = Pattern::from_rows(3, [vec![0, 2], vec![1], vec![2, 0]]);
        let b = Pattern::from_rows(3, [vec![1], vec![0, 2], vec![]]);
        let av = [1.0, 2.0, 3.0, 4.0, 5.0];
        let bv = [6.0, 7.0, 8.0];
        let target = Pattern::identity(3).union(&a).union(&a.product(&b)).union(&b);
        let mut out = vec![0.0; target.nnz()];
        let (sa, sb) = (Sp { p: &a, v: &av }, Sp { p: &b, v: &bv });
        Workspace::new(3).combine(&target, &mut out, -1.0, &[(2.0, sa), (0.5, sb)], &[(3.0, sa, sb)]);
        let (da, db) = (dense_of(&a, &av), dense_of(&b, &bv));
        let got = dense_of(&target, &out);
        for i in 0..3 {
            for j in 0..3 {
                let ab: f64 = (0..3).map(|c| da[i * 3 + c] * db[c * 3 + j]).sum();
                let id = if i == j { -1.0 } else { 0.0 };
                let want = id + 2.0 * da[i * 3 + j] + 0.5 * db[i * 3 + j] + 3.0 * ab;
                assert!((got[i * 3 + j] - want).abs() < 1e-14, "({i}, {j}): {} vs {want}", got[i * 3 + j]);
            }
        }
    }

    #[test]
    fn products_of_a_bidiagonal_pattern_widen_by_one_band() {
        let n = 6;
        let p = Pattern::from_rows(n, (0..n).map(|i| if i == 0 { vec![0] } else { vec![i - 1, i] }));
        let p2 = p.product(&p);
        assert_eq!(p2.nnz(), 1 + 2 + 3 * (n - 2));
        let mut d = vec![1.0; n * n];
        let mut v = vec![0.0; p.nnz()];
        p.gather(&d, &mut v);
        p.scatter(&v, &mut d);
        assert_eq!(d.iter().sum::<f64>(), p.nnz() as f64);
    }
}

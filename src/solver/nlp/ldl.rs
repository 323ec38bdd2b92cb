//! An up-looking sparse LDLᵀ (the algorithm of Davis' LDL) whose elimination structure is
//! worked out once at the analysis: the pattern of every row of L, in the order its
//! updates apply, and where each entry of L lands. The numeric factorisation is then one
//! pass of scatter, update and scale with no graph search; faer's simplicial LDLᵀ
//! recomputes each row's pattern (its elimination reach) at every factorisation, which on
//! the transcriptions costs about as much as the arithmetic (README). Ordered by faer's
//! AMD; like [`SparseLdlt`](super::SparseLdlt) it does not pivot, and the inertia is the
//! signs of D.

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::sparse::SymbolicSparseColMatRef;
use faer::sparse::linalg::amd;

use super::kkt::{Analysed, Inertia, KktError, KktPattern, KktSolver};

#[derive(Default)]
pub struct UpLookingLdlt {
    dim: usize,
    /// `perm[new] = old`.
    perm: Vec<usize>,
    /// Per column `k` of the permuted upper triangle: the value slots and their rows `≤ k`.
    a_ptr: Vec<usize>,
    a_slot: Vec<usize>,
    a_row: Vec<usize>,
    /// Per row `k` of L: the columns of its entries in update order, and each entry's
    /// position in the column-wise storage of L.
    r_ptr: Vec<usize>,
    r_col: Vec<usize>,
    r_dest: Vec<usize>,
    /// L strictly below the diagonal, by columns (rows increasing).
    l_ptr: Vec<usize>,
    l_row: Vec<usize>,
    l_val: Vec<f64>,
    d: Vec<f64>,
    y: Vec<f64>,
    analysed: Analysed,
    factored: bool,
}

impl UpLookingLdlt {
    pub fn new() -> Self {
        Self::default()
    }

    /// Entries of L below the diagonal (after the last analysis).
    pub fn factor_nnz(&self) -> usize {
        self.l_row.len()
    }
}

impl KktSolver for UpLookingLdlt {
    fn analyse(&mut self, pattern: &KktPattern) -> Result<(), KktError> {
        if self.analysed.matches(pattern) {
            self.factored = false;
            return Ok(());
        }
        self.analysed = Analysed::default();
        self.factored = false;
        let n = pattern.dim;
        let structure = SymbolicSparseColMatRef::new_checked(n, n, &pattern.col_ptr, None, &pattern.row_idx);
        let (mut perm, mut perm_inv) = (vec![0usize; n], vec![0usize; n]);
        let nnz = pattern.nnz();
        let mut buffer =
            MemBuffer::try_new(amd::order_scratch::<usize>(n, nnz)).map_err(|_| KktError::Analysis)?;
        amd::order(&mut perm, &mut perm_inv, structure, amd::Control::default(), MemStack::new(&mut buffer))
            .map_err(|_| KktError::Analysis)?;
        drop(buffer);

        // The permuted matrix's upper triangle by columns.
        let mut a_ptr = vec![0usize; n + 1];
        let entry = |c: usize, r: usize| {
            let (i, k) = (perm_inv[r], perm_inv[c]);
            if i <= k { (i, k) } else { (k, i) }
        };
        for c in 0..n {
            for &r in &pattern.row_idx[pattern.col_ptr[c]..pattern.col_ptr[c + 1]] {
                a_ptr[entry(c, r).1 + 1] += 1;
            }
        }
        for k in 0..n {
            a_ptr[k + 1] += a_ptr[k];
        }
        let mut next = a_ptr.clone();
        let (mut a_slot, mut a_row) = (vec![0usize; nnz], vec![0usize; nnz]);
        for c in 0..n {
            for s in pattern.col_ptr[c]..pattern.col_ptr[c + 1] {
                let (i, k) = entry(c, pattern.row_idx[s]);
                a_slot[next[k]] = s;
                a_row[next[k]] = i;
                next[k] += 1;
            }
        }

        // Elimination tree (Liu, with path compression through `ancestor`).
        const NONE: usize = usize::MAX;
        let mut parent = vec![NONE; n];
        let mut ancestor = vec![NONE; n];
        for k in 0..n {
            for &i0 in &a_row[a_ptr[k]..a_ptr[k + 1]] {
                let mut i = i0;
                while i != NONE && i < k {
                    let up = ancestor[i];
                    ancestor[i] = k;
                    if up == NONE {
                        parent[i] = k;
                    }
                    i = up;
                }
            }
        }

        // Row patterns in topological order (each row's reach in the tree), column counts.
        let mut flag = vec![NONE; n];
        let mut stack = vec![0usize; n];
        let mut r_ptr = vec![0usize; n + 1];
        let mut r_col = Vec::new();
        let mut counts = vec![0usize; n];
        for k in 0..n {
            flag[k] = k;
            let mut top = n;
            for &i0 in &a_row[a_ptr[k]..a_ptr[k + 1]] {
                let mut i = i0;
                let mut len = 0;
                while flag[i] != k {
                    stack[len] = i;
                    len += 1;
                    flag[i] = k;
                    i = parent[i];
                }
                while len > 0 {
                    len -= 1;
                    top -= 1;
                    stack[top] = stack[len];
                }
            }
            for &i in &stack[top..n] {
                counts[i] += 1;
            }
            r_col.extend_from_slice(&stack[top..n]);
            r_ptr[k + 1] = r_col.len();
        }
        let mut l_ptr = vec![0usize; n + 1];
        for j in 0..n {
            l_ptr[j + 1] = l_ptr[j] + counts[j];
        }
        let mut fill = l_ptr[..n].to_vec();
        let mut l_row = vec![0usize; r_col.len()];
        let mut r_dest = vec![0usize; r_col.len()];
        for k in 0..n {
            for q in r_ptr[k]..r_ptr[k + 1] {
                let j = r_col[q];
                l_row[fill[j]] = k;
                r_dest[q] = fill[j];
                fill[j] += 1;
            }
        }
        *self = UpLookingLdlt {
            dim: n,
            perm,
            a_ptr,
            a_slot,
            a_row,
            r_ptr,
            r_col,
            r_dest,
            l_val: vec![0.0; l_row.len()],
            l_ptr,
            l_row,
            d: vec![0.0; n],
            y: vec![0.0; n],
            analysed: Analysed::of(pattern),
            factored: false,
        };
        Ok(())
    }

    fn factor(&mut self, pattern: &KktPattern, values: &[f64]) -> Result<Inertia, KktError> {
        self.factored = false;
        if self.analysed.is_none() || pattern.dim != self.dim {
            return Err(KktError::Analysis);
        }
        let n = self.dim;
        // Every value slot is below the analysed pattern's entry count, `a_slot.len()`.
        if values.len() < self.a_slot.len() {
            return Err(KktError::Analysis);
        }
        let y = &mut self.y;
        y.fill(0.0);
        let mut inertia = Inertia { positive: 0, negative: 0, zero: 0 };
        // SAFETY: the analysis built every index array: rows and columns below `dim` (the
        // length of `y` and `d`), destinations and L's column ranges within `l_val`, value
        // slots below `a_slot.len()` (checked against `values` above). Unchecked, the
        // factorisation costs a third fewer instructions.
        unsafe {
            let (a_ptr, a_row, a_slot) = (&self.a_ptr, &self.a_row, &self.a_slot);
            let (r_ptr, r_col, r_dest) = (&self.r_ptr, &self.r_col, &self.r_dest);
            let (l_ptr, l_row, l_val, d) = (&self.l_ptr, &self.l_row, &mut self.l_val, &mut self.d);
            for k in 0..n {
                for e in *a_ptr.get_unchecked(k)..*a_ptr.get_unchecked(k + 1) {
                    *y.get_unchecked_mut(*a_row.get_unchecked(e)) +=
                        *values.get_unchecked(*a_slot.get_unchecked(e));
                }
                let mut dk = *y.get_unchecked(k);
                *y.get_unchecked_mut(k) = 0.0;
                for q in *r_ptr.get_unchecked(k)..*r_ptr.get_unchecked(k + 1) {
                    let (j, dest) = (*r_col.get_unchecked(q), *r_dest.get_unchecked(q));
                    let yj = *y.get_unchecked(j);
                    *y.get_unchecked_mut(j) = 0.0;
                    for p in *l_ptr.get_unchecked(j)..dest {
                        *y.get_unchecked_mut(*l_row.get_unchecked(p)) -= *l_val.get_unchecked(p) * yj;
                    }
                    let l = yj / *d.get_unchecked(j);
                    dk -= l * yj;
                    *l_val.get_unchecked_mut(dest) = l;
                }
                if !dk.is_finite() || dk == 0.0 {
                    return Err(KktError::ZeroPivot { index: k });
                }
                *d.get_unchecked_mut(k) = dk;
                if dk > 0.0 {
                    inertia.positive += 1;
                } else {
                    inertia.negative += 1;
                }
            }
        }
        self.factored = true;
        Ok(inertia)
    }

    fn solve(&mut self, rhs: &mut [f64]) {
        debug_assert!(self.factored);
        let n = self.dim;
        assert_eq!(rhs.len(), n, "right-hand side of the analysed dimension");
        let x = &mut self.y;
        for (new, &old) in self.perm.iter().enumerate() {
            x[new] = rhs[old];
        }
        let (l_ptr, l_row, l_val) = (&self.l_ptr, &self.l_row, &self.l_val);
        // SAFETY: as in `factor`, L's rows are below `dim` = `x.len()` and its column
        // ranges within `l_row` and `l_val`.
        unsafe {
            for j in 0..n {
                let xj = *x.get_unchecked(j);
                for p in *l_ptr.get_unchecked(j)..*l_ptr.get_unchecked(j + 1) {
                    *x.get_unchecked_mut(*l_row.get_unchecked(p)) -= *l_val.get_unchecked(p) * xj;
                }
            }
            for (v, &d) in x.iter_mut().zip(&self.d) {
                *v /= d;
            }
            for j in (0..n).rev() {
                let mut dot = 0.0;
                for p in *l_ptr.get_unchecked(j)..*l_ptr.get_unchecked(j + 1) {
                    dot += *l_val.get_unchecked(p) * *x.get_unchecked(*l_row.get_unchecked(p));
                }
                *x.get_unchecked_mut(j) -= dot;
            }
        }
        for (new, &old) in self.perm.iter().enumerate() {
            rhs[old] = x[new];
        }
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn inertia_and_solve_match_dense() {
        for seed in 0..30 {
            super::super::kkt::tests::check_with(&mut super::UpLookingLdlt::new(), seed);
        }
        let mut solver = super::UpLookingLdlt::new();
        for seed in [3, 3, 4, 3, 4, 4] {
            super::super::kkt::tests::check_with(&mut solver, seed);
        }
    }
}

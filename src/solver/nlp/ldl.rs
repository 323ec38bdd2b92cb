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
        let y = &mut self.y;
        y.fill(0.0);
        let mut inertia = Inertia { positive: 0, negative: 0, zero: 0 };
        for k in 0..self.dim {
            for e in self.a_ptr[k]..self.a_ptr[k + 1] {
                y[self.a_row[e]] += values[self.a_slot[e]];
            }
            let mut dk = y[k];
            y[k] = 0.0;
            for q in self.r_ptr[k]..self.r_ptr[k + 1] {
                let (j, dest) = (self.r_col[q], self.r_dest[q]);
                let yj = y[j];
                y[j] = 0.0;
                let start = self.l_ptr[j];
                for (&r, &l) in self.l_row[start..dest].iter().zip(&self.l_val[start..dest]) {
                    y[r] -= l * yj;
                }
                let l = yj / self.d[j];
                dk -= l * yj;
                self.l_val[dest] = l;
            }
            if !dk.is_finite() || dk == 0.0 {
                return Err(KktError::ZeroPivot { index: k });
            }
            self.d[k] = dk;
            if dk > 0.0 {
                inertia.positive += 1;
            } else {
                inertia.negative += 1;
            }
        }
        self.factored = true;
        Ok(inertia)
    }

    fn solve(&mut self, rhs: &mut [f64]) {
        debug_assert!(self.factored);
        let x = &mut self.y;
        for (new, &old) in self.perm.iter().enumerate() {
            x[new] = rhs[old];
        }
        for j in 0..self.dim {
            let xj = x[j];
            let range = self.l_ptr[j]..self.l_ptr[j + 1];
            for (&r, &l) in self.l_row[range.clone()].iter().zip(&self.l_val[range]) {
                x[r] -= l * xj;
            }
        }
        for (v, &d) in x.iter_mut().zip(&self.d) {
            *v /= d;
        }
        for j in (0..self.dim).rev() {
            let range = self.l_ptr[j]..self.l_ptr[j + 1];
            let dot: f64 =
                self.l_row[range.clone()].iter().zip(&self.l_val[range]).map(|(&r, &l)| l * x[r]).sum();
            x[j] -= dot;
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

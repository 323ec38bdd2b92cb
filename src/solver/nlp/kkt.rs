//! The KKT matrix and its factorisation, a replaceable part of the interior-point method.
//!
//! The matrix of one iteration is
//! ```text
//! [ W + Σ + δw·I    J_cᵀ  ]
//! [ J_c            −δc·I  ]
//! ```
//! over the primal variables `w = (x, s)` and the constraint multipliers. Its pattern is
//! fixed for a whole solve ([`KktPattern`]); each iteration only fills values, so a
//! [`KktSolver`] analyses the pattern once. The interior-point method needs the inertia:
//! `(dim w)` positive and `m` negative eigenvalues, else the step may go to a saddle point.

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::ldlt::factor::LdltRegularization;
use faer::sparse::linalg::SupernodalThreshold;
use faer::sparse::linalg::cholesky::{
    CholeskySymbolicParams, SymbolicCholesky, SymbolicCholeskyRaw, SymmetricOrdering,
    factorize_symbolic_cholesky, supernodal::SupernodalLdltRef,
};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef};
use faer::{Conj, MatMut, Par, Side};

/// Where each entry of the KKT matrix lives in the value array (lower triangle, columns).
#[derive(Clone, Debug)]
pub struct KktPattern {
    /// Dimension: primal variables followed by constraints.
    pub dim: usize,
    pub col_ptr: Vec<usize>,
    pub row_idx: Vec<usize>,
    /// Slot of each Hessian entry (caller's order; entries may share a slot).
    pub hessian: Vec<usize>,
    /// Slot of each Jacobian entry.
    pub jacobian: Vec<usize>,
    /// Slot of each slack's `−1` in its constraint row.
    pub slack: Vec<usize>,
    /// Slot of each diagonal entry, `dim` of them.
    pub diagonal: Vec<usize>,
}

impl KktPattern {
    /// `hessian`: (row, col) over `nw` primal variables, either triangle (folded to the
    /// lower one); `jacobian`: (row, col) with rows `< m`, cols `< nw`; `slacks`: (row, col).
    pub fn new(
        nw: usize,
        m: usize,
        hessian: &[(usize, usize)],
        jacobian: &[(usize, usize)],
        slacks: &[(usize, usize)],
    ) -> Self {
        let dim = nw + m;
        let lower = |(r, c): (usize, usize)| if r >= c { (c, r) } else { (r, c) };
        // (col, row) of every entry, the diagonal included, bucketed by column (a counting
        // sort: linear in the entries) as `row << 32 | entry`; each short column sorted,
        // so that equal rows are adjacent and every entry learns its slot on the way.
        let entries = || {
            (0..dim)
                .map(|i| (i, i))
                .chain(hessian.iter().map(|&e| lower(e)))
                .chain(jacobian.iter().map(|&(r, c)| (c, nw + r)))
                .chain(slacks.iter().map(|&(r, c)| (c, nw + r)))
        };
        let count = dim + hessian.len() + jacobian.len() + slacks.len();
        let mut start = vec![0usize; dim + 1];
        for (c, _) in entries() {
            start[c + 1] += 1;
        }
        for c in 0..dim {
            start[c + 1] += start[c];
        }
        let mut next = start.clone();
        let mut bucket = vec![0u64; count];
        for (e, (c, r)) in entries().enumerate() {
            bucket[next[c]] = (r as u64) << 32 | e as u64;
            next[c] += 1;
        }
        let mut col_ptr = vec![0; dim + 1];
        let mut row_idx = Vec::with_capacity(count);
        let mut slot_of = vec![0usize; count];
        for c in 0..dim {
            let column = &mut bucket[start[c]..start[c + 1]];
            column.sort_unstable();
            let mut last = u64::MAX;
            for &key in column.iter() {
                let r = key >> 32;
                if r != last {
                    row_idx.push(r as usize);
                    last = r;
                }
                slot_of[(key & 0xffff_ffff) as usize] = row_idx.len() - 1;
            }
            col_ptr[c + 1] = row_idx.len();
        }
        let (diagonal, rest) = slot_of.split_at(dim);
        let (hessian_slots, rest) = rest.split_at(hessian.len());
        let (jacobian_slots, slack_slots) = rest.split_at(jacobian.len());
        let (hessian_slots, jacobian_slots, slack_slots, diagonal) =
            (hessian_slots.to_vec(), jacobian_slots.to_vec(), slack_slots.to_vec(), diagonal.to_vec());
        KktPattern {
            dim,
            col_ptr,
            row_idx,
            hessian: hessian_slots,
            jacobian: jacobian_slots,
            slack: slack_slots,
            diagonal,
        }
    }

    pub fn nnz(&self) -> usize {
        self.row_idx.len()
    }

    /// `out = K·v` for the symmetric matrix whose lower triangle is `values`.
    pub fn multiply(&self, values: &[f64], v: &[f64], out: &mut [f64]) {
        out.fill(0.0);
        // Each column starts with its diagonal (`new` stores every one, rows ascending);
        // the transposed part is summed in a register, away from the scattered stores.
        for c in 0..self.dim {
            let (start, end) = (self.col_ptr[c], self.col_ptr[c + 1]);
            debug_assert_eq!(self.row_idx[start], c, "column {c} starts with its diagonal");
            let vc = v[c];
            let mut sum = values[start] * vc;
            for (&r, &a) in self.row_idx[start + 1..end].iter().zip(&values[start + 1..end]) {
                out[r] += a * vc;
                sum += a * v[r];
            }
            out[c] += sum;
        }
    }
}

/// The signs of the eigenvalues of the factored matrix.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Inertia {
    pub positive: usize,
    pub negative: usize,
    pub zero: usize,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum KktError {
    /// A pivot was zero or not finite: the matrix is (numerically) singular in this ordering.
    ZeroPivot { index: usize },
    /// The symbolic analysis failed (out of memory or index overflow).
    Analysis,
}

/// A factorisation of the KKT matrix that reports its inertia. The method calls
/// [`analyse`](KktSolver::analyse) once per solve, then `factor` and `solve` per iteration;
/// a solver may keep its analysis when the pattern is the one it analysed last.
pub trait KktSolver {
    fn analyse(&mut self, pattern: &KktPattern) -> Result<(), KktError>;
    fn factor(&mut self, pattern: &KktPattern, values: &[f64]) -> Result<Inertia, KktError>;
    /// Solves in place with the last factorisation.
    fn solve(&mut self, rhs: &mut [f64]);
}

/// The structure a solver last analysed, so that analysing the same pattern again (the
/// projection's, then the iteration's) reuses the analysis.
#[derive(Default)]
pub(super) struct Analysed(Option<(Vec<usize>, Vec<usize>)>);

impl Analysed {
    pub fn of(pattern: &KktPattern) -> Self {
        Analysed(Some((pattern.col_ptr.clone(), pattern.row_idx.clone())))
    }

    pub fn matches(&self, pattern: &KktPattern) -> bool {
        self.0.as_ref().is_some_and(|(c, r)| *c == pattern.col_ptr && *r == pattern.row_idx)
    }

    pub fn is_none(&self) -> bool {
        self.0.is_none()
    }
}

/// General sparse LDLᵀ (faer, AMD ordering, no pivoting), for any pattern.
///
/// faer has no pivoted sparse LDLᵀ that reports inertia; an unpivoted LDLᵀ is a congruence,
/// so when it succeeds the signs of D are exactly the inertia (Sylvester). The method keeps
/// δc > 0, which makes the matrix quasi-definite once W + Σ + δw·I is positive definite, and
/// every ordering then factors stably (Vanderbei 1995).
pub struct SparseLdlt {
    symbolic: Option<SymbolicCholesky<usize>>,
    /// The structure `symbolic` was computed for.
    analysed: Analysed,
    l_values: Vec<f64>,
    work: MemBuffer,
    threshold: SupernodalThreshold,
    factored: bool,
}

impl Default for SparseLdlt {
    fn default() -> Self {
        SparseLdlt::new(SupernodalThreshold::AUTO)
    }
}

impl SparseLdlt {
    /// `threshold` chooses simplicial or supernodal kernels (tests use both).
    pub fn new(threshold: SupernodalThreshold) -> Self {
        SparseLdlt {
            symbolic: None,
            analysed: Analysed::default(),
            l_values: Vec::new(),
            work: MemBuffer::new(faer::dyn_stack::StackReq::empty()),
            threshold,
            factored: false,
        }
    }

    fn pivots(&self, mut each: impl FnMut(f64)) {
        let Some(symbolic) = &self.symbolic else { return };
        match symbolic.raw() {
            SymbolicCholeskyRaw::Simplicial(s) => {
                // Each column of the factor starts with its diagonal, which holds D.
                for &start in &s.col_ptr()[..s.nrows()] {
                    each(self.l_values[start]);
                }
            }
            SymbolicCholeskyRaw::Supernodal(s) => {
                let factor = SupernodalLdltRef::new(s, &self.l_values);
                for k in 0..s.n_supernodes() {
                    let block = factor.supernode(k).val();
                    for i in 0..block.ncols() {
                        each(block[(i, i)]);
                    }
                }
            }
        }
    }
}

impl KktSolver for SparseLdlt {
    fn analyse(&mut self, pattern: &KktPattern) -> Result<(), KktError> {
        if self.analysed.matches(pattern) {
            self.factored = false;
            return Ok(());
        }
        self.symbolic = None;
        self.analysed = Analysed::default();
        let structure = SymbolicSparseColMatRef::new_checked(
            pattern.dim,
            pattern.dim,
            &pattern.col_ptr,
            None,
            &pattern.row_idx,
        );
        let params =
            CholeskySymbolicParams { supernodal_flop_ratio_threshold: self.threshold, ..Default::default() };
        let symbolic = factorize_symbolic_cholesky(structure, Side::Lower, SymmetricOrdering::Amd, params)
            .map_err(|_| KktError::Analysis)?;
        let req =
            symbolic
                .factorize_numeric_ldlt_scratch::<f64>(Par::Seq, Default::default())
                .or(symbolic.solve_in_place_scratch::<f64>(1, Par::Seq));
        self.work = MemBuffer::try_new(req).map_err(|_| KktError::Analysis)?;
        self.l_values = vec![0.0; symbolic.len_val()];
        self.symbolic = Some(symbolic);
        self.analysed = Analysed::of(pattern);
        self.factored = false;
        Ok(())
    }

    fn factor(&mut self, pattern: &KktPattern, values: &[f64]) -> Result<Inertia, KktError> {
        self.factored = false;
        let symbolic = self.symbolic.as_ref().ok_or(KktError::Analysis)?;
        let structure = SymbolicSparseColMatRef::new_checked(
            pattern.dim,
            pattern.dim,
            &pattern.col_ptr,
            None,
            &pattern.row_idx,
        );
        let matrix = SparseColMatRef::new(structure, values);
        let regularization = LdltRegularization {
            dynamic_regularization_signs: None,
            dynamic_regularization_delta: 0.0,
            dynamic_regularization_epsilon: 0.0,
        };
        let stack = MemStack::new(&mut self.work);
        symbolic
            .factorize_numeric_ldlt(
                &mut self.l_values,
                matrix,
                Side::Lower,
                regularization,
                Par::Seq,
                stack,
                Default::default(),
            )
            .map_err(|e| match e {
                faer::linalg::cholesky::ldlt::factor::LdltError::ZeroPivot { index } => {
                    KktError::ZeroPivot { index }
                }
            })?;
        let mut inertia = Inertia { positive: 0, negative: 0, zero: 0 };
        let mut bad = None;
        let mut index = 0;
        self.pivots(|d| {
            if !d.is_finite() {
                bad.get_or_insert(index);
            } else if d > 0.0 {
                inertia.positive += 1;
            } else if d < 0.0 {
                inertia.negative += 1;
            } else {
                inertia.zero += 1;
            }
            index += 1;
        });
        if let Some(index) = bad {
            return Err(KktError::ZeroPivot { index });
        }
        self.factored = true;
        Ok(inertia)
    }

    fn solve(&mut self, rhs: &mut [f64]) {
        debug_assert!(self.factored);
        let Some(symbolic) = &self.symbolic else { return };
        let factor = faer::sparse::linalg::cholesky::LdltRef::new(symbolic, &self.l_values);
        let n = rhs.len();
        let rhs = MatMut::from_column_major_slice_mut(rhs, n, 1);
        factor.solve_in_place_with_conj(Conj::No, rhs, Par::Seq, MemStack::new(&mut self.work));
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A random symmetric KKT-shaped matrix, its inertia by dense eigenvalues as the oracle.
    fn check(threshold: SupernodalThreshold, seed: u64) {
        check_with(&mut SparseLdlt::new(threshold), seed);
    }

    pub(crate) fn check_with(solver: &mut dyn KktSolver, seed: u64) {
        let mut state = seed;
        let mut rand = || {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((state >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
        };
        let (nw, m) = (9, 4);
        let mut hessian = Vec::new();
        for i in 0..nw {
            for j in 0..=i {
                if i == j || rand() > 0.4 {
                    hessian.push((i, j));
                }
            }
        }
        let mut jacobian = Vec::new();
        for r in 0..m {
            for c in 0..nw {
                if c == r || rand() > 0.5 {
                    jacobian.push((r, c));
                }
            }
        }
        let pattern = KktPattern::new(nw, m, &hessian, &jacobian, &[]);
        let mut values = vec![0.0; pattern.nnz()];
        for &s in &pattern.hessian {
            values[s] += rand();
        }
        for &s in &pattern.jacobian {
            values[s] += rand();
        }
        for (i, &s) in pattern.diagonal.iter().enumerate() {
            values[s] += if i < nw { 2.0 * rand() } else { -1e-3 };
        }
        assert_factors_like_dense(solver, &pattern, &values, &format!("seed {seed}"));
    }

    /// `solver` on the matrix `values` of `pattern`: its inertia is the dense eigenvalues'
    /// signs and its solve leaves a residual below 1e-8.
    pub(crate) fn assert_factors_like_dense(
        solver: &mut dyn KktSolver,
        pattern: &KktPattern,
        values: &[f64],
        what: &str,
    ) {
        let dim = pattern.dim;
        let mut dense = nalgebra::DMatrix::<f64>::zeros(dim, dim);
        for c in 0..dim {
            let range = pattern.col_ptr[c]..pattern.col_ptr[c + 1];
            for (&r, &a) in pattern.row_idx[range.clone()].iter().zip(&values[range]) {
                dense[(r, c)] = a;
                dense[(c, r)] = a;
            }
        }
        let eigen = dense.symmetric_eigen().eigenvalues;
        let expected = Inertia {
            positive: eigen.iter().filter(|&&e| e > 0.0).count(),
            negative: eigen.iter().filter(|&&e| e < 0.0).count(),
            zero: 0,
        };
        solver.analyse(pattern).unwrap();
        let inertia = solver.factor(pattern, values).unwrap();
        assert_eq!(inertia, expected, "{what}");
        let b: Vec<f64> = (0..dim).map(|i| (i as f64).sin()).collect();
        let mut x = b.clone();
        solver.solve(&mut x);
        let mut kx = vec![0.0; dim];
        pattern.multiply(values, &x, &mut kx);
        let err = kx.iter().zip(&b).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        assert!(err < 1e-8, "residual {err}, {what}");
    }

    pub(super) fn check_banded(seed: u64) {
        check_with(&mut crate::solver::nlp::BandedLdlt::new(), seed);
    }

    #[test]
    fn inertia_and_solve_match_dense_simplicial() {
        for seed in 0..30 {
            check(SupernodalThreshold::FORCE_SIMPLICIAL, seed);
        }
    }

    /// One solver through changing patterns: an analysis is reused only for its own pattern.
    #[test]
    fn an_analysis_is_reused_only_for_the_same_pattern() {
        let mut solver = SparseLdlt::default();
        for seed in [3, 3, 4, 3, 4, 4] {
            check_with(&mut solver, seed);
        }
    }

    #[test]
    fn inertia_and_solve_match_dense_supernodal() {
        for seed in 0..30 {
            check(SupernodalThreshold::FORCE_SUPERNODAL, seed);
        }
    }
}

#[cfg(test)]
mod banded_tests {
    #[test]
    fn banded_inertia_and_solve_match_dense() {
        for seed in 0..30 {
            super::tests::check_banded(seed);
        }
    }
}

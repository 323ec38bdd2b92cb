//! Cold starts of free-final-time problems. With zero costates the free-time condition
//! `H(tf) + ∂Φ/∂tf = 0` can be independent of every unknown, and the Newton matrix is
//! singular from the first iteration. Pinning tf at its guess gives a fixed-time problem,
//! which is well posed from zero costates for the energy-like costs; its solution (with
//! costates) then starts the free-time solve.

use crate::solver::{Functions, Sparsity};

/// The BVP with residual `row` (the free-time condition) replaced by `q[param] = value`.
pub(crate) struct Pinned<'a> {
    pub inner: &'a mut dyn Functions,
    pub row: usize,
    pub param: usize,
    pub value: f64,
}

impl Pinned<'_> {
    /// The pinned row `q[param] - value` and its derivative by q (those by y are zeroed by
    /// the caller, in its storage).
    fn pin(&self, q: &[f64], r: &mut [f64], jq: Option<&mut [f64]>) {
        let (k, row) = (self.inner.k(), self.row);
        r[row] = q[self.param] - self.value;
        if let Some(jq) = jq {
            jq[row * k..(row + 1) * k].fill(0.0);
            jq[row * k + self.param] = 1.0;
        }
    }
}

impl Functions for Pinned<'_> {
    fn n(&self) -> usize {
        self.inner.n()
    }
    fn k(&self) -> usize {
        self.inner.k()
    }
    fn rhs(&mut self, s: f64, y: &[f64], q: &[f64], f: &mut [f64], jac: Option<(&mut [f64], &mut [f64])>) {
        self.inner.rhs(s, y, q, f, jac)
    }
    fn bc(
        &mut self,
        ya: &[f64],
        yb: &[f64],
        q: &[f64],
        r: &mut [f64],
        jac: Option<(&mut [f64], &mut [f64], &mut [f64])>,
    ) {
        let (n, row) = (self.inner.n(), self.row);
        match jac {
            Some((ja, jb, jq)) => {
                self.inner.bc(ya, yb, q, r, Some((&mut *ja, &mut *jb, &mut *jq)));
                ja[row * n..(row + 1) * n].fill(0.0);
                jb[row * n..(row + 1) * n].fill(0.0);
                self.pin(q, r, Some(jq));
            }
            None => {
                self.inner.bc(ya, yb, q, r, None);
                self.pin(q, r, None);
            }
        }
    }
    fn sparsity(&self) -> Option<&Sparsity> {
        self.inner.sparsity()
    }
    fn rhs_sparse(&mut self, s: f64, y: &[f64], q: &[f64], f: &mut [f64], jz: &mut [f64], jq: &mut [f64]) {
        self.inner.rhs_sparse(s, y, q, f, jz, jq)
    }
    fn rhs_many(
        &mut self,
        s: &[f64],
        y: &[f64],
        q: &[f64],
        f: &mut [f64],
        jac: Option<(&mut [f64], &mut [f64])>,
    ) {
        self.inner.rhs_many(s, y, q, f, jac)
    }
    fn rhs_sparse_many(
        &mut self,
        s: &[f64],
        y: &[f64],
        q: &[f64],
        f: &mut [f64],
        jz: &mut [f64],
        jq: &mut [f64],
    ) {
        self.inner.rhs_sparse_many(s, y, q, f, jz, jq)
    }
    fn bc_sparse(
        &mut self,
        ya: &[f64],
        yb: &[f64],
        q: &[f64],
        r: &mut [f64],
        ja: &mut [f64],
        jb: &mut [f64],
        jq: &mut [f64],
    ) {
        self.inner.bc_sparse(ya, yb, q, r, ja, jb, jq);
        if let Some(sp) = self.inner.sparsity() {
            ja[sp.bc_a.range(self.row)].fill(0.0);
            jb[sp.bc_b.range(self.row)].fill(0.0);
        }
        self.pin(q, r, Some(jq));
    }
    fn separated(&self) -> Option<Vec<bool>> {
        // A condition on a parameter alone fits either end; it keeps the side it had.
        self.inner.separated()
    }
    fn parameter_lower_bounds(&self) -> Vec<Option<f64>> {
        self.inner.parameter_lower_bounds()
    }
    fn unknown_name(&self, i: usize) -> String {
        self.inner.unknown_name(i)
    }
    fn bc_name(&self, j: usize) -> String {
        if j == self.row { "the pinned final time".into() } else { self.inner.bc_name(j) }
    }
}

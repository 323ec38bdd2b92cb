//! The derived BVP compiled to tapes, as the solver's [`Functions`].
//!
//! Algebraic unknowns (controls that `dH/du = 0` does not give explicitly) are eliminated
//! numerically: at every evaluation `g(s, z, u, q) = 0` is solved for `u` by Newton, and the
//! Jacobians follow from the implicit function theorem, `du/dz = -g_u⁻¹ g_z`.

use super::dense;
use super::{LANES, LaneScratch, Lanes, Tape, TapeError};
use crate::derive::{Bvp, SparseJacobian};
use crate::solver::{Functions, Pattern, Sparsity, rhs_each, rhs_sparse_each};
use crate::symbolic::{Arena, ExprId, Sym};
use rustc_hash::FxHashMap;

pub struct CompiledBvp {
    nd: usize,
    m: usize,
    k: usize,
    /// `f` alone (most evaluations) and `f` with its Jacobians.
    rhs_value: Tape,
    rhs: Tape,
    alg: Option<Tape>,
    bc: Tape,
    regs: Vec<f64>,
    input: Vec<f64>,
    out: Vec<f64>,
    /// Warm start of the algebraic unknowns.
    u_last: Vec<f64>,
    /// The interval `[a, b]`, where the boundary values are taken.
    ends: (f64, f64),
    /// Per residual: depends only on the left (true) or the right (false) end, if separated.
    sides: Option<Vec<bool>>,
    param_lower: Vec<Option<f64>>,
    /// Names of the differential unknowns and parameters, and the residuals as text.
    names: Vec<String>,
    bc_texts: Vec<String>,
    /// Names of the algebraic controls.
    alg_names: Vec<String>,
    sparsity: Sparsity,
    /// The columns of y that the algebraic controls depend on.
    through: Vec<usize>,
    elim_rhs: Eliminated,
    elim_a: Eliminated,
    elim_b: Eliminated,
    /// Scratch for the dense `rhs` and `bc`: their Jacobians' non-zeros.
    jz_vals: Vec<f64>,
    ja_vals: Vec<f64>,
    jb_vals: Vec<f64>,
    /// Scratch of the evaluation at [`LANES`](super::LANES) points at once.
    lanes: LaneScratch,
    /// The second core's lane scratch and Jacobian values, made at the first large batch.
    second: Option<Box<(LaneScratch, Vec<f64>)>>,
}

/// Where [`CompiledBvp::rhs_lanes`] writes the Jacobians of its points.
enum Jac<'a> {
    None,
    /// `df/dy` dense (n×n per point) and `df/dq` (n×k).
    Dense(&'a mut [f64], &'a mut [f64]),
    /// `df/dy` on the sparsity pattern and `df/dq`.
    Sparse(&'a mut [f64], &'a mut [f64]),
}

/// How the tape's non-zeros of `dF/d(y, u)` give those of `dF/dy` once the algebraic
/// controls `u(y)` are eliminated: `dF/dy + dF/du · du/dy`, with `du/dy` non-zero only in
/// the columns the controls depend on.
struct Eliminated {
    pattern: Pattern,
    /// (tape non-zero, position in `pattern`) of the entries by y.
    direct: Vec<(usize, usize)>,
    /// (tape non-zero, control, row) of the entries by u.
    via_u: Vec<(usize, usize, usize)>,
    /// Per row with entries by u: the positions of its entries in the `through` columns.
    through_pos: Vec<Vec<usize>>,
    /// No entries by u: the tape's non-zeros are the values.
    identity: bool,
}

impl Eliminated {
    fn new(jac: &SparseJacobian, nd: usize, through: &[usize]) -> Self {
        let by_u = |row: &[(usize, ExprId)]| row.iter().any(|&(c, _)| c >= nd);
        let pattern = Pattern::from_rows(
            nd,
            jac.rows.iter().map(|row| {
                let mut cols: Vec<usize> = row.iter().map(|&(c, _)| c).filter(|&c| c < nd).collect();
                if by_u(row) {
                    cols.extend(through);
                }
                cols
            }),
        );
        let (mut direct, mut via_u, mut through_pos) =
            (Vec::new(), Vec::new(), vec![Vec::new(); jac.rows.len()]);
        let mut e = 0;
        for (i, row) in jac.rows.iter().enumerate() {
            let pos = |c: usize| pattern.range(i).start + pattern.row(i).binary_search(&c).unwrap_or(0);
            for &(c, _) in row {
                if c < nd {
                    direct.push((e, pos(c)));
                } else {
                    via_u.push((e, c - nd, i));
                }
                e += 1;
            }
            if by_u(row) {
                through_pos[i] = through.iter().map(|&c| pos(c)).collect();
            }
        }
        let identity = via_u.is_empty() && direct.iter().all(|&(e, p)| e == p);
        Eliminated { pattern, direct, via_u, through_pos, identity }
    }

    /// How many non-zeros of `dF/d(y, u)` the tape outputs.
    fn tape_len(&self) -> usize {
        self.direct.len() + self.via_u.len()
    }

    /// `dF/dy` on `pattern` from the tape's non-zeros `nz` and `du/dy` (m×nd).
    fn values(&self, nz: &[f64], du_dz: Option<&[f64]>, through: &[usize], nd: usize, vals: &mut [f64]) {
        if self.identity {
            vals.copy_from_slice(nz);
            return;
        }
        vals.fill(0.0);
        for &(e, p) in &self.direct {
            vals[p] += nz[e];
        }
        if let Some(du) = du_dz {
            for &(e, a, i) in &self.via_u {
                for (&p, &c) in self.through_pos[i].iter().zip(through) {
                    vals[p] += nz[e] * du[a * nd + c];
                }
            }
        }
    }

    /// Adds `dF/du · du/dq` (m×k) to `jq` (rows×k).
    fn add_q(&self, nz: &[f64], du_dq: Option<&[f64]>, k: usize, jq: &mut [f64]) {
        if let Some(du) = du_dq {
            for &(e, a, i) in &self.via_u {
                for c in 0..k {
                    jq[i * k + c] += nz[e] * du[a * k + c];
                }
            }
        }
    }
}

impl CompiledBvp {
    pub fn new(arena: &Arena, bvp: &Bvp) -> Result<Self, TapeError> {
        let consts: FxHashMap<Sym, f64> = bvp.constants.iter().copied().collect();
        let nd = bvp.n_differential;
        let m = bvp.unknowns.len() - nd;
        let k = bvp.params.len();
        let mut inputs = vec![bvp.time];
        inputs.extend(&bvp.unknowns);
        inputs.extend(&bvp.params);
        let j = &bvp.jacobians;
        // Jacobians by their non-zeros only: a chain of many lags has a few per row.
        let nonzeros = |jac: &SparseJacobian| -> Vec<ExprId> {
            jac.rows.iter().flat_map(|r| r.iter().map(|&(_, e)| e)).collect()
        };
        let mut outs = bvp.rhs.clone();
        outs.extend(nonzeros(&j.rhs_z));
        outs.extend(j.rhs_q.dense());
        let rhs = Tape::compile(arena, &inputs, &consts, &outs)?;
        let rhs_value = Tape::compile(arena, &inputs, &consts, &bvp.rhs)?;
        let alg = if m > 0 {
            let mut outs = bvp.algebraic.clone();
            outs.extend(j.alg_z.dense());
            outs.extend(j.alg_q.dense());
            outs.push(bvp.hamiltonian);
            Some(Tape::compile(arena, &inputs, &consts, &outs)?)
        } else {
            None
        };
        let mut bc_inputs = bvp.left.clone();
        bc_inputs.extend(&bvp.right);
        bc_inputs.extend(&bvp.params);
        let mut outs = bvp.residuals.clone();
        outs.extend(nonzeros(&j.bc_za));
        outs.extend(nonzeros(&j.bc_zb));
        outs.extend(j.bc_q.dense());
        let bc = Tape::compile(arena, &bc_inputs, &consts, &outs)?;
        // The columns of y that the algebraic controls depend on: du/dy is zero elsewhere.
        let mut through: Vec<usize> =
            j.alg_z.rows.iter().flat_map(|r| r.iter().map(|&(c, _)| c)).filter(|&c| c < nd).collect();
        through.sort_unstable();
        through.dedup();
        let elim_rhs = Eliminated::new(&j.rhs_z, nd, &through);
        let elim_a = Eliminated::new(&j.bc_za, nd, &through);
        let elim_b = Eliminated::new(&j.bc_zb, nd, &through);
        let sparsity = Sparsity {
            rhs: elim_rhs.pattern.clone(),
            bc_a: elim_a.pattern.clone(),
            bc_b: elim_b.pattern.clone(),
        };
        let regs =
            vec![0.0; rhs.n_registers().max(bc.n_registers()).max(alg.as_ref().map_or(0, Tape::n_registers))];
        let out = vec![0.0; rhs.n_outputs().max(bc.n_outputs()).max(alg.as_ref().map_or(0, Tape::n_outputs))];
        let ends = (bvp.interval_values.0, bvp.interval_values.1.unwrap_or(1.0));
        let sides: Option<Vec<bool>> = (0..j.bc_za.rows.len())
            .map(|i| match (j.bc_za.row_is_zero(i), j.bc_zb.row_is_zero(i)) {
                (false, true) => Some(true),
                (true, false) => Some(false),
                (true, true) => Some(true),
                (false, false) => None,
            })
            .collect();
        Ok(CompiledBvp {
            nd,
            m,
            k,
            rhs_value,
            rhs,
            alg,
            bc,
            regs,
            input: vec![0.0; 1 + nd + m + k],
            out,
            u_last: vec![0.0; m],
            ends,
            sides,
            param_lower: bvp.param_lower.clone(),
            names: bvp.unknowns[..nd]
                .iter()
                .chain(&bvp.params)
                .map(|&s| arena.sym_name(s).to_string())
                .collect(),
            bc_texts: bvp.residuals.iter().map(|&r| arena.text(r)).collect(),
            alg_names: bvp.unknowns[nd..].iter().map(|&s| arena.sym_name(s).to_string()).collect(),
            jz_vals: vec![0.0; sparsity.rhs.nnz()],
            ja_vals: vec![0.0; sparsity.bc_a.nnz()],
            jb_vals: vec![0.0; sparsity.bc_b.nnz()],
            lanes: LaneScratch::default(),
            second: None,
            through,
            elim_rhs,
            elim_a,
            elim_b,
            sparsity,
        })
    }

    /// Seeds the algebraic controls' first Newton start (from `guess` lines).
    pub fn seed_algebraic(&mut self, u: &[f64]) {
        if u.len() == self.m {
            self.u_last.copy_from_slice(u);
        }
    }

    /// Solves `g(s, z, u, q) = ∂H/∂u = 0` for `u`, taking the root that minimises H: the
    /// root from the last one is kept when it is a local minimum of H (∂g/∂u positive
    /// definite); otherwise Newton also runs from 0 and from the lowest H on a grid, and the
    /// lowest-H root wins. Also returns `du/dz` (m×nd) and `du/dq` (m×k).
    pub fn algebraic(&mut self, s: f64, z: &[f64], q: &[f64]) -> Option<(Vec<f64>, Vec<f64>, Vec<f64>)> {
        let (nd, m) = (self.nd, self.m);
        self.alg.as_ref()?;
        self.input[0] = s;
        self.input[1..1 + nd].copy_from_slice(z);
        self.input[1 + nd + m..].copy_from_slice(q);
        let last = self.u_last.clone();
        let mut best = self.root_from(&last);
        if !best.as_ref().is_some_and(|r| r.minimum) {
            let mut starts = vec![vec![0.0; m], self.grid_minimum(&last)];
            starts.dedup();
            for start in starts {
                if let Some(r) = self.root_from(&start) {
                    // Lower H wins; a local minimum beats a saddle at the same H.
                    let better = best.as_ref().is_none_or(|b| {
                        r.h < b.h - 1e-12 * (1.0 + b.h.abs()) || (r.h <= b.h && r.minimum && !b.minimum)
                    });
                    if better {
                        best = Some(r);
                    }
                }
            }
        }
        let root = best?;
        self.u_last.copy_from_slice(&root.u);
        self.derivatives(root.u)
    }

    /// H at controls `u` (the point set by `algebraic`).
    fn hamiltonian(&mut self, u: &[f64]) -> f64 {
        let (nd, m, k) = (self.nd, self.m, self.k);
        let w = nd + m;
        let Some(tape) = self.alg.as_ref() else { return f64::NAN };
        self.input[1 + nd..1 + w].copy_from_slice(u);
        tape.eval(&self.input, &mut self.regs, &mut self.out);
        self.out[m + m * w + m * k]
    }

    /// The controls with the lowest H on a grid around `center` (one control at a time),
    /// the range growing with the control's size.
    fn grid_minimum(&mut self, center: &[f64]) -> Vec<f64> {
        const POINTS: usize = 41;
        let mut best = center.to_vec();
        let mut h_best = self.hamiltonian(&best);
        for j in 0..self.m {
            let radius = 10.0 * center[j].abs().max(1.0);
            let mut v = best.clone();
            for i in 0..POINTS {
                v[j] = center[j] - radius + 2.0 * radius * i as f64 / (POINTS - 1) as f64;
                let h = self.hamiltonian(&v);
                if h < h_best || !h_best.is_finite() {
                    h_best = h;
                    best.copy_from_slice(&v);
                }
            }
        }
        best
    }

    /// Newton on `g(u) = 0` from `start`, each step at most the control's size (so an angle
    /// does not run off by hundreds of radians), converged only when both the residual and
    /// the last step are at roundoff.
    fn root_from(&mut self, start: &[f64]) -> Option<Root> {
        let (nd, m) = (self.nd, self.m);
        let w = nd + m;
        let mut u = start.to_vec();
        for _ in 0..60 {
            let h = self.hamiltonian(&u);
            let g = self.out[..m].to_vec();
            let gu: Vec<f64> = (0..m)
                .flat_map(|i| (0..m).map(move |j| (i, j)))
                .map(|(i, j)| self.out[m + i * w + nd + j])
                .collect();
            let size = 1.0 + u.iter().fold(0.0f64, |a, v| a.max(v.abs()));
            let norm = g.iter().fold(0.0f64, |a, v| a.max(v.abs()));
            if !norm.is_finite() || size > 1e12 {
                return None;
            }
            let delta = dense::solve_many(&gu, m, &g, 1)?;
            let step = delta.iter().fold(0.0f64, |a, v| a.max(v.abs()));
            if norm <= 1e-13 * size && step <= 1e-9 * size {
                let minimum = dense::positive_definite(&gu, m);
                return Some(Root { u, h, minimum });
            }
            let damp = if step > size { size / step } else { 1.0 };
            for (ui, d) in u.iter_mut().zip(delta) {
                *ui -= damp * d;
            }
        }
        None
    }

    /// `du/dz` and `du/dq` at a root, by the implicit function theorem.
    fn derivatives(&mut self, u: Vec<f64>) -> Option<(Vec<f64>, Vec<f64>, Vec<f64>)> {
        let (nd, m, k) = (self.nd, self.m, self.k);
        let w = nd + m;
        self.hamiltonian(&u);
        let gu: Vec<f64> = (0..m)
            .flat_map(|i| (0..m).map(move |j| (i, j)))
            .map(|(i, j)| self.out[m + i * w + nd + j])
            .collect();
        let gz: Vec<f64> =
            (0..m).flat_map(|i| (0..nd).map(move |j| (i, j))).map(|(i, j)| self.out[m + i * w + j]).collect();
        let gq = self.out[m + m * w..m + m * w + m * k].to_vec();
        let du_dz = dense::solve_many(&gu, m, &gz, nd)?;
        let du_dq = dense::solve_many(&gu, m, &gq, k)?;
        Some((u, du_dz.into_iter().map(|v| -v).collect(), du_dq.into_iter().map(|v| -v).collect()))
    }
}

/// A root of the algebraic equations: the controls, H there, and whether H has a local
/// minimum there.
struct Root {
    u: Vec<f64>,
    h: f64,
    minimum: bool,
}

impl Functions for CompiledBvp {
    fn n(&self) -> usize {
        self.nd
    }

    fn k(&self) -> usize {
        self.k
    }

    fn separated(&self) -> Option<Vec<bool>> {
        self.sides.clone()
    }

    fn parameter_lower_bounds(&self) -> Vec<Option<f64>> {
        self.param_lower.clone()
    }

    fn why_nonfinite(&mut self, s: f64, y: &[f64], q: &[f64]) -> Option<String> {
        if self.m == 0 || self.algebraic(s, y, q).is_some() {
            return None;
        }
        let names: Vec<String> = self.alg_names.iter().map(|n| format!("`{n}`")).collect();
        let zero = y[self.nd / 2..].iter().all(|v| *v == 0.0);
        Some(format!(
            "dH/du = 0 has no root for {} here{}",
            names.join(", "),
            if zero {
                " (with zero costates it holds for every value: give `guess` lines for the costates)"
            } else {
                ""
            }
        ))
    }

    fn unknown_name(&self, i: usize) -> String {
        self.names.get(i).map_or_else(|| format!("unknown {}", i + 1), |n| format!("`{n}`"))
    }

    fn bc_name(&self, j: usize) -> String {
        match self.bc_texts.get(j) {
            Some(t) => format!("boundary condition ({}) `{t} = 0`", j + 1),
            None => format!("boundary condition ({})", j + 1),
        }
    }

    fn rhs(&mut self, s: f64, y: &[f64], q: &[f64], f: &mut [f64], jac: Option<(&mut [f64], &mut [f64])>) {
        match jac {
            Some((jz, jq)) => {
                let mut vals = std::mem::take(&mut self.jz_vals);
                self.rhs_sparse(s, y, q, f, &mut vals, jq);
                self.sparsity.rhs.scatter(&vals, jz);
                self.jz_vals = vals;
            }
            None => {
                if self.eliminate(s, y, q, f).is_some() {
                    self.rhs_value.eval(&self.input, &mut self.regs, &mut self.out);
                    f.copy_from_slice(&self.out[..self.nd]);
                }
            }
        }
    }

    fn rhs_sparse(&mut self, s: f64, y: &[f64], q: &[f64], f: &mut [f64], jz: &mut [f64], jq: &mut [f64]) {
        let (nd, k) = (self.nd, self.k);
        let Some(elim) = self.eliminate(s, y, q, f) else { return };
        self.rhs.eval(&self.input, &mut self.regs, &mut self.out);
        f.copy_from_slice(&self.out[..nd]);
        let nnz = self.elim_rhs.tape_len();
        let (nz, fq) = self.out[nd..nd + nnz + nd * k].split_at(nnz);
        let (du_dz, du_dq) = derivatives(&elim);
        self.elim_rhs.values(nz, du_dz, &self.through, nd, jz);
        jq.copy_from_slice(fq);
        self.elim_rhs.add_q(nz, du_dq, k, jq);
    }

    fn sparsity(&self) -> Option<&Sparsity> {
        Some(&self.sparsity)
    }

    fn rhs_many(
        &mut self,
        s: &[f64],
        y: &[f64],
        q: &[f64],
        f: &mut [f64],
        jac: Option<(&mut [f64], &mut [f64])>,
    ) {
        if self.m > 0 {
            return rhs_each(self, s, y, q, f, jac);
        }
        let jac = match jac {
            Some((jz, jq)) => Jac::Dense(jz, jq),
            None => Jac::None,
        };
        self.rhs_lanes(s, y, q, f, jac);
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
        if self.m > 0 {
            return rhs_sparse_each(self, s, y, q, f, jz, jq);
        }
        self.rhs_lanes(s, y, q, f, Jac::Sparse(jz, jq));
    }

    fn bc(
        &mut self,
        ya: &[f64],
        yb: &[f64],
        q: &[f64],
        r: &mut [f64],
        jac: Option<(&mut [f64], &mut [f64], &mut [f64])>,
    ) {
        let (mut va, mut vb) = (std::mem::take(&mut self.ja_vals), std::mem::take(&mut self.jb_vals));
        match jac {
            Some((ja, jb, jq)) => {
                self.bc_sparse(ya, yb, q, r, &mut va, &mut vb, jq);
                self.sparsity.bc_a.scatter(&va, ja);
                self.sparsity.bc_b.scatter(&vb, jb);
            }
            None => {
                self.bc_residuals(ya, yb, q, r);
            }
        }
        (self.ja_vals, self.jb_vals) = (va, vb);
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
        let (nd, k) = (self.nd, self.k);
        let nr = nd + k;
        let Some((ea, eb)) = self.bc_residuals(ya, yb, q, r) else { return };
        let (za, rest) = self.out[nr..].split_at(self.elim_a.tape_len());
        let (zb, rest) = rest.split_at(self.elim_b.tape_len());
        let ((dza, dqa), (dzb, dqb)) = (derivatives(&ea), derivatives(&eb));
        self.elim_a.values(za, dza, &self.through, nd, ja);
        self.elim_b.values(zb, dzb, &self.through, nd, jb);
        jq.copy_from_slice(&rest[..nr * k]);
        self.elim_a.add_q(za, dqa, k, jq);
        self.elim_b.add_q(zb, dqb, k, jq);
    }
}

/// An algebraic control's values and `du/dz` (m×nd), `du/dq` (m×k) at one point.
type Elimination = (Vec<f64>, Vec<f64>, Vec<f64>);

/// `du/dz` and `du/dq` when there are algebraic controls.
fn derivatives(e: &Option<Elimination>) -> (Option<&[f64]>, Option<&[f64]>) {
    e.as_ref().map_or((None, None), |(_, z, q)| (Some(z.as_slice()), Some(q.as_slice())))
}

impl CompiledBvp {
    /// The boundary residuals into `r`, with the algebraic controls at both ends (the tape's
    /// outputs hold the Jacobians' non-zeros after it); `None` (and `r` all NaN) when the
    /// controls have no root there.
    fn bc_residuals(
        &mut self,
        ya: &[f64],
        yb: &[f64],
        q: &[f64],
        r: &mut [f64],
    ) -> Option<(Option<Elimination>, Option<Elimination>)> {
        let (nd, m, k) = (self.nd, self.m, self.k);
        let (ea, eb) = if m > 0 {
            let (a, b) = self.ends;
            match (self.algebraic(a, ya, q), self.algebraic(b, yb, q)) {
                (Some(x), Some(y)) => (Some(x), Some(y)),
                _ => {
                    r.fill(f64::NAN);
                    return None;
                }
            }
        } else {
            (None, None)
        };
        let mut input = Vec::with_capacity(2 * (nd + m) + k);
        input.extend_from_slice(ya);
        if let Some((u, _, _)) = &ea {
            input.extend_from_slice(u);
        }
        input.extend_from_slice(yb);
        if let Some((u, _, _)) = &eb {
            input.extend_from_slice(u);
        }
        input.extend_from_slice(q);
        self.bc.eval(&input, &mut self.regs, &mut self.out);
        r.copy_from_slice(&self.out[..nd + k]);
        Some((ea, eb))
    }

    /// `f` (and its Jacobians) at many points, [`LANES`](super::LANES) at a time through the tape (no
    /// algebraic controls: their elimination is a Newton solve per point). The points go
    /// into the lanes and the outputs out of them directly: at a few instructions per
    /// output a copy per point through a buffer cost more than the tape.
    fn rhs_lanes(&mut self, s: &[f64], y: &[f64], q: &[f64], f: &mut [f64], jac: Jac<'_>) {
        let nd = self.nd;
        let tape = if matches!(jac, Jac::None) { &self.rhs_value } else { &self.rhs };
        let shared = LaneWork {
            nd,
            k: self.k,
            elim: &self.elim_rhs,
            through: &self.through,
            pattern: &self.sparsity.rhs,
        };
        let points = s.len();
        if points < PARALLEL_POINTS {
            return shared.eval(tape, &mut self.lanes, &mut self.jz_vals, s, y, q, f, jac);
        }
        // Two halves, one per core, each with its own scratch.
        let half = points / 2;
        let (nn, nk, np) = (nd * nd, nd * self.k, self.sparsity.rhs.nnz());
        let (jac_a, jac_b) = match jac {
            Jac::None => (Jac::None, Jac::None),
            Jac::Dense(jz, jq) => {
                let ((za, zb), (qa, qb)) = (jz.split_at_mut(half * nn), jq.split_at_mut(half * nk));
                (Jac::Dense(za, qa), Jac::Dense(zb, qb))
            }
            Jac::Sparse(jz, jq) => {
                let ((za, zb), (qa, qb)) = (jz.split_at_mut(half * np), jq.split_at_mut(half * nk));
                (Jac::Sparse(za, qa), Jac::Sparse(zb, qb))
            }
        };
        let (fa, fb) = f.split_at_mut(half * nd);
        let (ya, yb) = y.split_at(half * nd);
        let second =
            self.second.get_or_insert_with(|| Box::new((LaneScratch::default(), self.jz_vals.clone())));
        let (lanes_b, vals_b) = &mut **second;
        let (lanes_a, vals_a) = (&mut self.lanes, &mut self.jz_vals);
        rayon::join(
            || shared.eval(tape, lanes_a, vals_a, &s[..half], ya, q, fa, jac_a),
            || shared.eval(tape, lanes_b, vals_b, &s[half..], yb, q, fb, jac_b),
        );
    }

    /// Sets the tape input for `rhs` at `(s, y, q)`, eliminating the algebraic controls
    /// (returned with their derivatives); `None` (and `f` all NaN) when they have no root.
    fn eliminate(&mut self, s: f64, y: &[f64], q: &[f64], f: &mut [f64]) -> Option<Option<Elimination>> {
        let (nd, m) = (self.nd, self.m);
        let elim = if m > 0 {
            match self.algebraic(s, y, q) {
                Some(e) => Some(e),
                None => {
                    f.fill(f64::NAN);
                    return None;
                }
            }
        } else {
            None
        };
        self.input[0] = s;
        self.input[1..1 + nd].copy_from_slice(y);
        if let Some((u, _, _)) = &elim {
            self.input[1 + nd..1 + nd + m].copy_from_slice(u);
        }
        self.input[1 + nd + m..].copy_from_slice(q);
        Some(elim)
    }
}

/// Points from which [`CompiledBvp`]'s batched right-hand side is split between two cores
/// (a property of the batch, so that the values do not depend on the machine: each point
/// is evaluated alone either way).
const PARALLEL_POINTS: usize = 4096;

/// What a batch's evaluation reads besides its points: for [`LaneWork::eval`] on any range.
struct LaneWork<'a> {
    nd: usize,
    k: usize,
    elim: &'a Eliminated,
    through: &'a [usize],
    pattern: &'a Pattern,
}

impl LaneWork<'_> {
    /// `f` (and its Jacobians) at the points of `s`, into `f` and `jac` from their starts.
    #[allow(clippy::too_many_arguments)]
    fn eval(
        &self,
        tape: &Tape,
        lanes_scratch: &mut LaneScratch,
        vals: &mut [f64],
        s: &[f64],
        y: &[f64],
        q: &[f64],
        f: &mut [f64],
        mut jac: Jac<'_>,
    ) {
        let (nd, k, elim, through, pattern) = (self.nd, self.k, self.elim, self.through, self.pattern);
        let (nnz, np) = (elim.tape_len(), pattern.nnz());
        let mut nz = vec![0.0; if elim.identity { 0 } else { nnz }];
        // Lane l of each of `from` into `to`.
        let lane = |l: usize, from: &[Lanes], to: &mut [f64]| {
            for (o, lanes) in to.iter_mut().zip(from) {
                *o = lanes[l];
            }
        };
        // The points' slices are taken once per block of lanes (the per-point slicing and
        // the Jacobian's match were most of the work for a small right-hand side).
        let input = |start: usize, len: usize, inputs: &mut [Lanes]| {
            let (time, rest) = inputs.split_first_mut().expect("the time is an input");
            let (states, params) = rest.split_at_mut(nd);
            time[..len].copy_from_slice(&s[start..start + len]);
            for (l, yp) in y[start * nd..(start + len) * nd].chunks_exact(nd).enumerate() {
                for (lanes, &v) in states.iter_mut().zip(yp) {
                    lanes[l] = v;
                }
            }
            for (lanes, &v) in params.iter_mut().zip(q) {
                *lanes = [v; LANES];
            }
        };
        let output = |start: usize, len: usize, out: &[Lanes]| {
            // Beyond f only the Jacobian tape has outputs: its non-zeros, then df/dq.
            let (values, rest) = out.split_at(nd);
            let (dz, dq) = rest.split_at(rest.len().min(nnz));
            for (l, fp) in f[start * nd..(start + len) * nd].chunks_exact_mut(nd).enumerate() {
                lane(l, values, fp);
            }
            let (jz, jq, dense) = match &mut jac {
                Jac::None => return,
                Jac::Dense(jz, jq) => (&mut **jz, &mut **jq, true),
                Jac::Sparse(jz, jq) => (&mut **jz, &mut **jq, false),
            };
            for l in 0..len {
                let p = start + l;
                lane(l, &dq[..nd * k], &mut jq[p * nd * k..(p + 1) * nd * k]);
                let target = if dense { &mut vals[..] } else { &mut jz[p * np..(p + 1) * np] };
                if elim.identity {
                    lane(l, dz, target);
                } else {
                    lane(l, dz, &mut nz);
                    elim.values(&nz, None, through, nd, target);
                }
                if dense {
                    pattern.scatter(vals, &mut jz[p * nd * nd..(p + 1) * nd * nd]);
                }
            }
        };
        tape.eval_blocks(s.len(), lanes_scratch, input, output);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::{Compiled, compile};

    /// Central differences of `f` at `x` along each coordinate, row-major (rows × x.len()).
    fn differences(x: &[f64], rows: usize, mut f: impl FnMut(&[f64], &mut [f64])) -> Vec<f64> {
        let (mut hi, mut lo) = (vec![0.0; rows], vec![0.0; rows]);
        let mut out = vec![0.0; rows * x.len()];
        for j in 0..x.len() {
            let h = 1e-6 * (1.0 + x[j].abs());
            let mut xp = x.to_vec();
            xp[j] += h;
            f(&xp, &mut hi);
            xp[j] -= 2.0 * h;
            f(&xp, &mut lo);
            for i in 0..rows {
                out[i * x.len() + j] = (hi[i] - lo[i]) / (2.0 * h);
            }
        }
        out
    }

    fn close(what: &str, exact: &[f64], fd: &[f64]) {
        for (e, (a, b)) in exact.iter().zip(fd).enumerate() {
            assert!((a - b).abs() < 1e-6 * (1.0 + b.abs()), "{what} entry {e}: {a} vs {b}");
        }
    }

    /// The batched right-hand side (the tape run over several points at once, the last
    /// lanes padded, more points than one chunk of outputs) gives exactly the pointwise values
    /// and Jacobians, dense and sparse.
    #[test]
    fn batched_rhs_gives_the_pointwise_values() {
        let src =
            std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/examples/pendulum.ocp")).unwrap();
        let Some(Compiled::Ocp(c)) = compile(&src).0 else { panic!("an ocp") };
        let d = c.indirect.as_ref().expect("derives");
        let mut fns = CompiledBvp::new(&c.arena, &d.bvp).expect("compiles");
        let (n, k) = (fns.n(), fns.k());
        let nnz = fns.sparsity().expect("a pattern").rhs.nnz();
        let pts = 256 + crate::numeric::LANES + 3;
        let s: Vec<f64> = (0..pts).map(|p| p as f64 / pts as f64).collect();
        let y: Vec<f64> = (0..pts * n).map(|i| (0.37 * i as f64).sin() * (1.0 + i as f64 / 7.0)).collect();
        let q: Vec<f64> = (0..k).map(|c| 3.5 + c as f64).collect();
        let (mut f, mut jz, mut jq) = (vec![0.0; pts * n], vec![0.0; pts * n * n], vec![0.0; pts * n * k]);
        fns.rhs_many(&s, &y, &q, &mut f, Some((&mut jz, &mut jq)));
        let (mut fv, mut sz, mut sq) = (vec![0.0; pts * n], vec![0.0; pts * nnz], vec![0.0; pts * n * k]);
        fns.rhs_sparse_many(&s, &y, &q, &mut fv, &mut sz, &mut sq);
        let mut f0 = vec![0.0; pts * n];
        fns.rhs_many(&s, &y, &q, &mut f0, None);
        let (mut fp, mut jzp, mut jqp, mut szp) =
            (vec![0.0; n], vec![0.0; n * n], vec![0.0; n * k], vec![0.0; nnz]);
        for p in 0..pts {
            let yp = &y[p * n..(p + 1) * n];
            fns.rhs(s[p], yp, &q, &mut fp, Some((&mut jzp, &mut jqp)));
            assert_eq!(&f[p * n..(p + 1) * n], &fp[..], "f at point {p}");
            assert_eq!(&fv[p * n..(p + 1) * n], &fp[..], "f (sparse call) at point {p}");
            assert_eq!(&jz[p * n * n..(p + 1) * n * n], &jzp[..], "df/dy at point {p}");
            assert_eq!(&jq[p * n * k..(p + 1) * n * k], &jqp[..], "df/dq at point {p}");
            fns.rhs_sparse(s[p], yp, &q, &mut fp, &mut szp, &mut jqp);
            assert_eq!(&sz[p * nnz..(p + 1) * nnz], &szp[..], "sparse df/dy at point {p}");
            assert_eq!(&sq[p * n * k..(p + 1) * n * k], &jqp[..], "sparse df/dq at point {p}");
            fns.rhs(s[p], yp, &q, &mut fp, None);
            assert_eq!(&f0[p * n..(p + 1) * n], &fp[..], "f alone at point {p}");
        }
    }

    /// The Jacobians go through the tapes' non-zeros and the elimination of an algebraic
    /// control (`dH/du = 0` is not linear in u) with a free final time: both the dense and
    /// the sparse forms agree with central differences.
    #[test]
    fn jacobians_with_an_algebraic_control_match_finite_differences() {
        let src = "time t in [0, tf]\nstate x, y\ncontrol u\nx' = y + 0.1*sin(u)\ny' = u - x*y\n\
                   minimize tf + integral(u^4 + u^2 + x^2)\nx(0) = 1, y(0) = 0\nx(tf) = 0\n";
        let Some(Compiled::Ocp(c)) = compile(src).0 else { panic!("an ocp") };
        let d = c.indirect.as_ref().expect("derives");
        let mut fns = CompiledBvp::new(&c.arena, &d.bvp).expect("compiles");
        let (n, k) = (fns.n(), fns.k());
        assert!(fns.m > 0, "u should stay algebraic");
        let (s, y, q): (f64, Vec<f64>, Vec<f64>) =
            (0.3, (0..n).map(|i| 0.4 - 0.15 * i as f64).collect(), (0..k).map(|c| 1.3 + c as f64).collect());
        let (mut f, mut jz, mut jq) = (vec![0.0; n], vec![0.0; n * n], vec![0.0; n * k]);
        fns.rhs(s, &y, &q, &mut f, Some((&mut jz, &mut jq)));
        let fd_z = differences(&y, n, |yy, out| fns.rhs(s, yy, &q, out, None));
        let fd_q = differences(&q, n, |qq, out| fns.rhs(s, &y, qq, out, None));
        close("df/dy", &jz, &fd_z);
        close("df/dq", &jq, &fd_q);
        let sp = fns.sparsity().cloned().expect("a pattern");
        let mut vals = vec![0.0; sp.rhs.nnz()];
        fns.rhs_sparse(s, &y, &q, &mut f, &mut vals, &mut jq);
        let mut dense = vec![0.0; n * n];
        sp.rhs.scatter(&vals, &mut dense);
        close("df/dy (sparse)", &dense, &fd_z);
        let yb: Vec<f64> = y.iter().map(|v| 0.5 * v - 0.2).collect();
        let nr = n + k;
        let (mut r, mut ja, mut jb, mut jbq) =
            (vec![0.0; nr], vec![0.0; nr * n], vec![0.0; nr * n], vec![0.0; nr * k]);
        fns.bc(&y, &yb, &q, &mut r, Some((&mut ja, &mut jb, &mut jbq)));
        close("dr/dy(a)", &ja, &differences(&y, nr, |v, out| fns.bc(v, &yb, &q, out, None)));
        close("dr/dy(b)", &jb, &differences(&yb, nr, |v, out| fns.bc(&y, v, &q, out, None)));
        close("dr/dq", &jbq, &differences(&q, nr, |v, out| fns.bc(&y, &yb, v, out, None)));
    }
}

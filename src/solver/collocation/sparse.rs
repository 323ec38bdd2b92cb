//! The collocation Jacobian of many sparsely coupled unknowns, by its structural non-zeros.
//!
//! An interval's blocks are polynomials in the right-hand side's Jacobian `J` (pattern `P`):
//! `-I - h/6 (J_i + 2 J_m) - h²/12 J_m J_i` for Lobatto IIIA, products of up to three
//! stage Jacobians for MIRK6. Their patterns (`I ∪ P ∪ P²`, `… ∪ P³`) are computed once
//! per mesh, the values of every node and stage are kept on `P`, and the Newton matrix is
//! assembled and factored by sparse LU on that fixed structure: memory proportional to the
//! non-zeros, not to n² per node.

use super::super::pattern::{Pattern, Sp, Workspace, mul_dense};
use super::super::{Order, Sparsity};
use super::SPARSE_MIN_WIDTH;
use super::mirk6::{B, V, X};
use faer::sparse::Pair;

pub(super) struct SparseBlocks {
    n: usize,
    k: usize,
    m: usize,
    order: Order,
    /// `df/dy`.
    pub p: Pattern,
    /// `I ∪ P`, `P·q1`, `q1 ∪ r2`, `P·q2` (MIRK6's stage derivatives).
    q1: Pattern,
    r2: Pattern,
    q2: Pattern,
    r3: Pattern,
    /// An interval's `dΦ/dy_i` and `dΦ/dy_{i+1}`.
    block: Pattern,
    pub bc_a: Pattern,
    pub bc_b: Pattern,
    /// `J` at the nodes (m × nnz P); at the midpoints (order 4) or the three interior
    /// stages of each interval (MIRK6, stage-major: stage st of interval i at st·(m − 1) + i),
    /// with their `df/dq` (n×k) in `kst`.
    pub jn: Vec<f64>,
    pub jst: Vec<f64>,
    pub kst: Vec<f64>,
    pub bc_va: Vec<f64>,
    pub bc_vb: Vec<f64>,
    scratch: Scratch,
}

/// The `index`-th matrix of values stored one after another, `nnz` each.
fn slot(v: &[f64], nnz: usize, index: usize) -> &[f64] {
    &v[index * nnz..(index + 1) * nnz]
}

/// Work space of one interval's blocks, reused.
#[derive(Default)]
struct Scratch {
    ws: Workspace,
    blk_a: Vec<f64>,
    blk_b: Vec<f64>,
    blk_c: Vec<f64>,
    da_i: Vec<f64>,
    da_j: Vec<f64>,
    /// Stage derivatives by y_i and y_{i+1}: stages 2, 3 on `r2`, stage 4 on `r3`.
    dk_i: [Vec<f64>; 3],
    dk_j: [Vec<f64>; 3],
    /// Every stage's derivative by q (5 × n×k) and the argument's (n×k).
    dkq: Vec<f64>,
    daq: Vec<f64>,
}

impl SparseBlocks {
    /// The sparse form for `m` nodes, when the blocks are sparse enough to pay: 24 or more
    /// unknowns per node and the blocks at most a fifth full.
    pub fn new(n: usize, k: usize, m: usize, sp: &Sparsity, order: Order) -> Option<Self> {
        const FILL: usize = 5;
        if n + k < SPARSE_MIN_WIDTH
            || sp.rhs.rows() != n
            || sp.bc_a.rows() != n + k
            || sp.bc_b.rows() != n + k
        {
            return None;
        }
        let p = sp.rhs.clone();
        let q1 = Pattern::identity(n).union(&p);
        let r2 = p.product(&q1);
        let q2 = q1.union(&r2);
        let r3 = p.product(&q2);
        let block = if order == Order::Six { q2.union(&r3) } else { q2.clone() };
        if block.nnz() * FILL > n * n {
            return None;
        }
        let stages = if order == Order::Six { 3 } else { 1 };
        let scratch = Scratch {
            ws: Workspace::new(n),
            blk_a: vec![0.0; block.nnz()],
            blk_b: vec![0.0; block.nnz()],
            blk_c: vec![0.0; n * k],
            da_i: vec![0.0; q2.nnz()],
            da_j: vec![0.0; q2.nnz()],
            dk_i: [vec![0.0; r2.nnz()], vec![0.0; r2.nnz()], vec![0.0; r3.nnz()]],
            dk_j: [vec![0.0; r2.nnz()], vec![0.0; r2.nnz()], vec![0.0; r3.nnz()]],
            dkq: vec![0.0; 5 * n * k],
            daq: vec![0.0; n * k],
        };
        Some(SparseBlocks {
            n,
            k,
            m,
            order,
            jn: vec![0.0; m * p.nnz()],
            jst: vec![0.0; (m - 1) * stages * p.nnz()],
            kst: vec![0.0; (m - 1) * stages * n * k],
            bc_va: vec![0.0; sp.bc_a.nnz()],
            bc_vb: vec![0.0; sp.bc_b.nnz()],
            bc_a: sp.bc_a.clone(),
            bc_b: sp.bc_b.clone(),
            p,
            q1,
            r2,
            q2,
            r3,
            block,
            scratch,
        })
    }

    /// Values of `J` per node or stage.
    pub fn nnz_p(&self) -> usize {
        self.p.nnz()
    }

    /// The values kept: Jacobians at nodes and stages, boundary rows, an interval's scratch.
    pub fn stored_values(&self) -> usize {
        let w = &self.scratch;
        [
            &self.jn,
            &self.jst,
            &self.kst,
            &self.bc_va,
            &self.bc_vb,
            &w.blk_a,
            &w.blk_b,
            &w.da_i,
            &w.da_j,
            &w.dkq,
        ]
        .iter()
        .map(|v| v.len())
        .sum::<usize>()
            + w.dk_i.iter().chain(&w.dk_j).map(Vec::len).sum::<usize>()
    }

    /// The Newton matrix's structure in the layout `[y_0, …, y_{m-1}, q]` (rows: intervals,
    /// then the boundary conditions), in the order `values` writes.
    pub fn pairs(&self) -> Vec<Pair<usize, usize>> {
        let (n, k, m) = (self.n, self.k, self.m);
        let mut p =
            Vec::with_capacity((m - 1) * (2 * self.block.nnz() + n * k) + self.bc_a.nnz() + self.bc_b.nnz());
        for i in 0..m - 1 {
            for a in 0..n {
                let row = i * n + a;
                p.extend(self.block.row(a).iter().map(|&b| Pair::new(row, i * n + b)));
                p.extend(self.block.row(a).iter().map(|&b| Pair::new(row, (i + 1) * n + b)));
                p.extend((0..k).map(|c| Pair::new(row, m * n + c)));
            }
        }
        for a in 0..n + k {
            let row = (m - 1) * n + a;
            p.extend(self.bc_a.row(a).iter().map(|&b| Pair::new(row, b)));
            p.extend(self.bc_b.row(a).iter().map(|&b| Pair::new(row, (m - 1) * n + b)));
            p.extend((0..k).map(|c| Pair::new(row, m * n + c)));
        }
        p
    }

    /// Whether boundary residual `a` depends on no unknown here (`jq`: its dense `dr/dq`).
    pub fn bc_row_is_zero(&self, a: usize, jq: &[f64]) -> bool {
        self.bc_va[self.bc_a.range(a)].iter().all(|v| *v == 0.0)
            && self.bc_vb[self.bc_b.range(a)].iter().all(|v| *v == 0.0)
            && jq[a * self.k..(a + 1) * self.k].iter().all(|v| *v == 0.0)
    }

    /// The Newton matrix's values (in `pairs` order) from the stored node and stage
    /// Jacobians, `kn` (the nodes' `df/dq`) and the boundary rows' `dr/dq`.
    pub fn values(&mut self, s: &[f64], kn: &[f64], bc_jq: &[f64], vals: &mut Vec<f64>) {
        let (n, k, m) = (self.n, self.k, self.m);
        vals.clear();
        let mut w = std::mem::take(&mut self.scratch);
        for i in 0..m - 1 {
            let h = s[i + 1] - s[i];
            match self.order {
                Order::Four => self.lobatto(i, h, kn, &mut w),
                Order::Six => self.mirk6(i, h, kn, &mut w),
            }
            for a in 0..n {
                let r = self.block.range(a);
                vals.extend_from_slice(&w.blk_a[r.clone()]);
                vals.extend_from_slice(&w.blk_b[r]);
                vals.extend_from_slice(&w.blk_c[a * k..(a + 1) * k]);
            }
        }
        self.scratch = w;
        for a in 0..n + k {
            vals.extend_from_slice(&self.bc_va[self.bc_a.range(a)]);
            vals.extend_from_slice(&self.bc_vb[self.bc_b.range(a)]);
            vals.extend_from_slice(&bc_jq[a * k..(a + 1) * k]);
        }
    }

    /// Lobatto IIIA: `dΦ/dy_i = -I - h/6 (J_i + 2 J_m) - h²/12 J_m J_i`, `dΦ/dy_{i+1} =
    /// I - h/6 (J_{i+1} + 2 J_m) + h²/12 J_m J_{i+1}`, `dΦ/dq = -h/6 (K_i + K_{i+1} + 4 K_m
    /// + h/2 J_m (K_i - K_{i+1}))`.
    fn lobatto(&mut self, i: usize, h: f64, kn: &[f64], w: &mut Scratch) {
        let (n, k) = (self.n, self.k);
        let p = &self.p;
        let ji = Sp { p, v: slot(&self.jn, p.nnz(), i) };
        let jj = Sp { p, v: slot(&self.jn, p.nnz(), i + 1) };
        let jm = Sp { p, v: slot(&self.jst, p.nnz(), i) };
        let hh = h * h / 12.0;
        w.ws.combine(&self.block, &mut w.blk_a, -1.0, &[(-h / 6.0, ji), (-h / 3.0, jm)], &[(-hh, jm, ji)]);
        w.ws.combine(&self.block, &mut w.blk_b, 1.0, &[(-h / 6.0, jj), (-h / 3.0, jm)], &[(hh, jm, jj)]);
        let (nk, ki, kj) = (n * k, &kn[i * n * k..(i + 1) * n * k], &kn[(i + 1) * n * k..(i + 2) * n * k]);
        let km = &self.kst[i * nk..(i + 1) * nk];
        for e in 0..nk {
            w.blk_c[e] = -h / 6.0 * (ki[e] + kj[e] + 4.0 * km[e]);
            w.daq[e] = ki[e] - kj[e];
        }
        mul_dense(-hh, jm, &w.daq, k, &mut w.blk_c);
    }

    /// MIRK6 by the chain rule through its stages: stage r's argument is `(1 - v) y_i +
    /// v y_{i+1} + h Σ x_c K_c`, and `dK_r = J_r · d(argument)` (+ `df/dq` for q).
    fn mirk6(&mut self, i: usize, h: f64, kn: &[f64], w: &mut Scratch) {
        let (n, k) = (self.n, self.k);
        let nk = n * k;
        let p = &self.p;
        let j0 = Sp { p, v: slot(&self.jn, p.nnz(), i) };
        let j1 = Sp { p, v: slot(&self.jn, p.nnz(), i + 1) };
        w.dkq[..nk].copy_from_slice(&kn[i * nk..(i + 1) * nk]);
        w.dkq[nk..2 * nk].copy_from_slice(&kn[(i + 1) * nk..(i + 2) * nk]);
        for st in 0..3 {
            // Stage-major storage: stage st of interval i at st·(m − 1) + i.
            let at = st * (self.m - 1) + i;
            let jr = Sp { p, v: slot(&self.jst, p.nnz(), at) };
            let x = X[st];
            let (tgt, stored) = if st < 2 { (&self.q1, &self.r2) } else { (&self.q2, &self.r3) };
            let da_len = tgt.nnz();
            // The first two stages' arguments hold only the node values K_0, K_1 (x[2] = x[3] = 0).
            if st < 2 {
                w.ws.combine(tgt, &mut w.da_i[..da_len], 1.0 - V[st], &[(h * x[0], j0)], &[]);
                w.ws.combine(tgt, &mut w.da_j[..da_len], V[st], &[(h * x[1], j1)], &[]);
            } else {
                let (r2, [d2i, d3i, _], [d2j, d3j, _]) = (&self.r2, &w.dk_i, &w.dk_j);
                let (s2i, s3i) = (Sp { p: r2, v: d2i }, Sp { p: r2, v: d3i });
                let (s2j, s3j) = (Sp { p: r2, v: d2j }, Sp { p: r2, v: d3j });
                w.ws.combine(
                    tgt,
                    &mut w.da_i[..da_len],
                    1.0 - V[st],
                    &[(h * x[0], j0), (h * x[2], s2i), (h * x[3], s3i)],
                    &[],
                );
                w.ws.combine(
                    tgt,
                    &mut w.da_j[..da_len],
                    V[st],
                    &[(h * x[1], j1), (h * x[2], s2j), (h * x[3], s3j)],
                    &[],
                );
            }
            let (dai, daj) = (Sp { p: tgt, v: &w.da_i[..da_len] }, Sp { p: tgt, v: &w.da_j[..da_len] });
            w.ws.combine(stored, &mut w.dk_i[st], 0.0, &[], &[(1.0, jr, dai)]);
            w.ws.combine(stored, &mut w.dk_j[st], 0.0, &[], &[(1.0, jr, daj)]);
            w.daq.fill(0.0);
            for (c, xc) in x.iter().enumerate().filter(|(_, xc)| **xc != 0.0) {
                for e in 0..nk {
                    w.daq[e] += h * xc * w.dkq[c * nk + e];
                }
            }
            let r = st + 2;
            let dk = &mut w.dkq[r * nk..(r + 1) * nk];
            dk.copy_from_slice(&self.kst[at * nk..(at + 1) * nk]);
            mul_dense(1.0, jr, &w.daq, k, dk);
        }
        let (r2, r3) = (&self.r2, &self.r3);
        let ([d2i, d3i, d4i], [d2j, d3j, d4j]) = (&w.dk_i, &w.dk_j);
        let (a2, a3, a4) = (Sp { p: r2, v: d2i }, Sp { p: r2, v: d3i }, Sp { p: r3, v: d4i });
        let (b2, b3, b4) = (Sp { p: r2, v: d2j }, Sp { p: r2, v: d3j }, Sp { p: r3, v: d4j });
        w.ws.combine(
            &self.block,
            &mut w.blk_a,
            -1.0,
            &[(-h * B[0], j0), (-h * B[2], a2), (-h * B[3], a3), (-h * B[4], a4)],
            &[],
        );
        w.ws.combine(
            &self.block,
            &mut w.blk_b,
            1.0,
            &[(-h * B[1], j1), (-h * B[2], b2), (-h * B[3], b3), (-h * B[4], b4)],
            &[],
        );
        for e in 0..nk {
            w.blk_c[e] = -h * (0..5).map(|r| B[r] * w.dkq[r * nk + e]).sum::<f64>();
        }
    }
}

//! A banded LDLᵀ for KKT matrices of stagewise problems (transcribed optimal control): the
//! unknowns are renumbered by reverse Cuthill–McKee, which for a chain of stages recovers
//! the stage order and a bandwidth of about two stages, then factored in band storage with
//! dense inner loops, `O(dim · b²)`. A few unknowns coupled to almost everything (a free
//! duration T, which scales every stage's dynamics) would make the band the whole matrix:
//! they are taken out of the ordering and put last as dense border rows, `O(dim · (b + d)·d)`
//! more. Like [`SparseLdlt`](super::SparseLdlt) it does not pivot; the inertia is the signs
//! of D.

use super::kkt::{Inertia, KktError, KktPattern, KktSolver};

#[derive(Clone, Copy)]
enum Slot {
    Diagonal(usize),
    Band(usize),
    Border(usize),
}

/// At most this many border unknowns.
const MAX_BORDER: usize = 16;

#[derive(Default)]
pub struct BandedLdlt {
    dim: usize,
    /// Half-bandwidth after renumbering.
    band: usize,
    /// `perm[old] = new`.
    perm: Vec<usize>,
    /// Unknowns in the band (the first `banded` in the new order); the rest are the border.
    banded: usize,
    /// Border rows, dense: row `nb + r` holds columns `0 .. nb + r` at `r · dim`.
    border: Vec<f64>,
    /// Where each pattern slot goes.
    slot: Vec<Slot>,
    /// Row-wise band storage of the strictly lower part: row `i` holds columns `i−b .. i`.
    l: Vec<f64>,
    d: Vec<f64>,
    w: Vec<f64>,
    x: Vec<f64>,
}

impl BandedLdlt {
    pub fn new() -> Self {
        Self::default()
    }

    /// The half-bandwidth found by the last analysis.
    pub fn bandwidth(&self) -> usize {
        self.band
    }

    /// Unknowns taken out of the band as dense border rows by the last analysis.
    pub fn border_size(&self) -> usize {
        self.dim - self.banded
    }
}

/// Off-diagonal entries per row and column of the symmetric pattern, without those to
/// `skip`ped unknowns.
fn degrees(pattern: &KktPattern, skip: &[bool]) -> Vec<usize> {
    let mut degree = vec![0usize; pattern.dim];
    for c in 0..pattern.dim {
        for &r in &pattern.row_idx[pattern.col_ptr[c]..pattern.col_ptr[c + 1]] {
            if r != c && !skip[r] && !skip[c] {
                degree[r] += 1;
                degree[c] += 1;
            }
        }
    }
    degree
}

/// The unknowns coupled to far more than the others (more than 8× the mean degree + 16):
/// in the band they would widen it to the whole matrix.
fn dense_unknowns(pattern: &KktPattern) -> Vec<bool> {
    let n = pattern.dim;
    let degree = degrees(pattern, &vec![false; n]);
    let mean = degree.iter().sum::<usize>() as f64 / n.max(1) as f64;
    let mut dense: Vec<usize> = (0..n).filter(|&i| degree[i] as f64 > 8.0 * mean + 16.0).collect();
    dense.sort_by_key(|&i| std::cmp::Reverse(degree[i]));
    dense.truncate(MAX_BORDER);
    let mut out = vec![false; n];
    for i in dense {
        out[i] = true;
    }
    out
}

/// Reverse Cuthill–McKee over the symmetric pattern without the `border` unknowns, which
/// come last: `perm[old] = new`.
fn reverse_cuthill_mckee(pattern: &KktPattern, border: &[bool]) -> Vec<usize> {
    let n = pattern.dim;
    let degree = degrees(pattern, border);
    let mut start = vec![0usize; n + 1];
    for i in 0..n {
        start[i + 1] = start[i] + degree[i];
    }
    let mut fill = start.clone();
    let mut adjacent = vec![0usize; start[n]];
    for c in 0..n {
        for &r in &pattern.row_idx[pattern.col_ptr[c]..pattern.col_ptr[c + 1]] {
            if r != c && !border[r] && !border[c] {
                adjacent[fill[r]] = c;
                fill[r] += 1;
                adjacent[fill[c]] = r;
                fill[c] += 1;
            }
        }
    }
    let neighbours = |i: usize| &adjacent[start[i]..start[i + 1]];
    let mut order = Vec::with_capacity(n);
    let mut seen = border.to_vec();
    let mut level = vec![usize::MAX; n];
    let mut by_degree: Vec<usize> = (0..n).collect();
    by_degree.sort_by_key(|&i| degree[i]);
    let mut scratch = Vec::new();
    for &root in &by_degree {
        if seen[root] {
            continue;
        }
        // A pseudo-peripheral start: the last vertex of a breadth-first search from the
        // component's lowest-degree vertex, repeated while it gets deeper.
        let mut node = root;
        let mut depth = 0;
        for _ in 0..4 {
            let (far, d) = farthest(node, &neighbours, &degree, &mut level, &mut scratch);
            if d <= depth {
                break;
            }
            depth = d;
            node = far;
        }
        let first = order.len();
        order.push(node);
        seen[node] = true;
        let mut head = first;
        while head < order.len() {
            let v = order[head];
            head += 1;
            scratch.clear();
            scratch.extend(neighbours(v).iter().copied().filter(|&u| !seen[u]));
            scratch.sort_by_key(|&u| degree[u]);
            for &u in &scratch {
                if !seen[u] {
                    seen[u] = true;
                    order.push(u);
                }
            }
        }
    }
    order.reverse();
    order.extend((0..n).filter(|&i| border[i]));
    let mut perm = vec![0; n];
    for (new, &old) in order.iter().enumerate() {
        perm[old] = new;
    }
    perm
}

/// Breadth-first search from `root`: the last vertex reached (lowest degree among the
/// deepest) and the depth. `level` is reset for the visited vertices afterwards.
fn farthest<'a>(
    root: usize,
    neighbours: &impl Fn(usize) -> &'a [usize],
    degree: &[usize],
    level: &mut [usize],
    queue: &mut Vec<usize>,
) -> (usize, usize) {
    queue.clear();
    queue.push(root);
    level[root] = 0;
    let mut head = 0;
    while head < queue.len() {
        let v = queue[head];
        head += 1;
        for &u in neighbours(v) {
            if level[u] == usize::MAX {
                level[u] = level[v] + 1;
                queue.push(u);
            }
        }
    }
    let depth = level[*queue.last().unwrap_or(&root)];
    let far = queue.iter().copied().filter(|&v| level[v] == depth).min_by_key(|&v| degree[v]).unwrap_or(root);
    for &v in queue.iter() {
        level[v] = usize::MAX;
    }
    (far, depth)
}

impl KktSolver for BandedLdlt {
    fn analyse(&mut self, pattern: &KktPattern) -> Result<(), KktError> {
        let n = pattern.dim;
        self.dim = n;
        let border = dense_unknowns(pattern);
        self.perm = reverse_cuthill_mckee(pattern, &border);
        let nb = n - border.iter().filter(|b| **b).count();
        self.banded = nb;
        let mut band = 0;
        for c in 0..n {
            for &r in &pattern.row_idx[pattern.col_ptr[c]..pattern.col_ptr[c + 1]] {
                if self.perm[r] < nb && self.perm[c] < nb {
                    band = band.max(self.perm[r].abs_diff(self.perm[c]));
                }
            }
        }
        self.band = band;
        let size = nb.checked_mul(band).ok_or(KktError::Analysis)?;
        let border_size = (n - nb).checked_mul(n).ok_or(KktError::Analysis)?;
        self.slot = Vec::with_capacity(pattern.nnz());
        for c in 0..n {
            for &r in &pattern.row_idx[pattern.col_ptr[c]..pattern.col_ptr[c + 1]] {
                let (i, j) = (self.perm[r].max(self.perm[c]), self.perm[r].min(self.perm[c]));
                self.slot.push(if i == j {
                    Slot::Diagonal(i)
                } else if i >= nb {
                    Slot::Border((i - nb) * n + j)
                } else {
                    Slot::Band(i * band + j + band - i)
                });
            }
        }
        self.l = vec![0.0; size];
        self.border = vec![0.0; border_size];
        self.d = vec![0.0; n];
        self.w = vec![0.0; band.max(n - nb).max(if nb < n { n } else { 0 })];
        self.x = vec![0.0; n];
        Ok(())
    }

    fn factor(&mut self, _pattern: &KktPattern, values: &[f64]) -> Result<Inertia, KktError> {
        let (n, b, nb) = (self.dim, self.band, self.banded);
        self.l.fill(0.0);
        self.border.fill(0.0);
        self.d.fill(0.0);
        for (&s, &v) in self.slot.iter().zip(values) {
            match s {
                Slot::Diagonal(i) => self.d[i] += v,
                Slot::Band(k) => self.l[k] += v,
                Slot::Border(k) => self.border[k] += v,
            }
        }
        let mut inertia = Inertia { positive: 0, negative: 0, zero: 0 };
        let mut pivot = |i: usize, di: f64| {
            if di == 0.0 || !di.is_finite() {
                return Err(KktError::ZeroPivot { index: i });
            }
            if di > 0.0 {
                inertia.positive += 1;
            } else {
                inertia.negative += 1;
            }
            Ok(())
        };
        // Row by row: L_ij = (A_ij − Σ_k L_ik·d_k·L_jk) / d_j, d_i = A_ii − Σ_k L_ik²·d_k,
        // with w holding L_ik·d_k of the current row.
        for i in 0..nb {
            let lo = i.saturating_sub(b);
            // Row i holds columns lo..i at the end of its b slots; rows before it are done.
            let (done, rest) = self.l.split_at_mut(i * b);
            let row_i = &mut rest[b - (i - lo)..b];
            let w = &mut self.w[..i - lo];
            let mut di = self.d[i];
            for j in lo..i {
                let jlo = j.saturating_sub(b).max(lo);
                let row_j = &done[j * b + b - (j - jlo)..j * b + b];
                let w_j = &w[jlo - lo..j - lo];
                let dot: f64 = w_j.iter().zip(row_j).map(|(a, b)| a * b).sum();
                let s = row_i[j - lo] - dot;
                let lij = s / self.d[j];
                row_i[j - lo] = lij;
                w[j - lo] = s;
                di -= lij * s;
            }
            pivot(i, di)?;
            self.d[i] = di;
        }
        // Border rows, dense: against a band row j the sum runs over j's band only.
        for i in nb..n {
            let (done, rest) = self.border.split_at_mut((i - nb) * n);
            let row_i = &mut rest[..i];
            let w = &mut self.w[..i];
            let mut di = self.d[i];
            for j in 0..i {
                let dot: f64 = if j < nb {
                    let jlo = j.saturating_sub(b);
                    let row_j = &self.l[j * b + b - (j - jlo)..j * b + b];
                    w[jlo..j].iter().zip(row_j).map(|(a, b)| a * b).sum()
                } else {
                    let row_j = &done[(j - nb) * n..(j - nb) * n + j];
                    w[..j].iter().zip(row_j).map(|(a, b)| a * b).sum()
                };
                let s = row_i[j] - dot;
                let lij = s / self.d[j];
                row_i[j] = lij;
                w[j] = s;
                di -= lij * s;
            }
            pivot(i, di)?;
            self.d[i] = di;
        }
        Ok(inertia)
    }

    fn solve(&mut self, rhs: &mut [f64]) {
        let (n, b, nb) = (self.dim, self.band, self.banded);
        for (old, &v) in rhs.iter().enumerate() {
            self.x[self.perm[old]] = v;
        }
        for i in 0..n {
            let (lo, row) = if i < nb {
                let lo = i.saturating_sub(b);
                (lo, &self.l[i * b + b - (i - lo)..i * b + b])
            } else {
                (0, &self.border[(i - nb) * n..(i - nb) * n + i])
            };
            let dot: f64 = row.iter().zip(&self.x[lo..i]).map(|(a, b)| a * b).sum();
            self.x[i] -= dot;
        }
        for (x, d) in self.x.iter_mut().zip(&self.d) {
            *x /= d;
        }
        for i in (0..n).rev() {
            let (lo, row) = if i < nb {
                let lo = i.saturating_sub(b);
                (lo, &self.l[i * b + b - (i - lo)..i * b + b])
            } else {
                (0, &self.border[(i - nb) * n..(i - nb) * n + i])
            };
            let xi = self.x[i];
            for (x, l) in self.x[lo..i].iter_mut().zip(row) {
                *x -= l * xi;
            }
        }
        for (old, v) in rhs.iter_mut().enumerate() {
            *v = self.x[self.perm[old]];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A chain of stages (3 variables, 2 coupling rows each) gets a band of about two stages.
    #[test]
    fn chain_of_stages_is_banded() {
        let stages = 50;
        let nw = 3 * (stages + 1);
        let m = 2 * stages;
        let hessian: Vec<(usize, usize)> = (0..nw).map(|i| (i, i)).collect();
        let mut jacobian = Vec::new();
        for k in 0..stages {
            for c in 0..6 {
                jacobian.push((2 * k, 3 * k + c));
                jacobian.push((2 * k + 1, 3 * k + c));
            }
        }
        let pattern = KktPattern::new(nw, m, &hessian, &jacobian, &[]);
        let mut solver = BandedLdlt::new();
        solver.analyse(&pattern).unwrap();
        eprintln!("bandwidth {}", solver.bandwidth());
        assert!(solver.bandwidth() <= 10, "bandwidth {}", solver.bandwidth());
    }
    /// The chain with a duration T in every coupling row and in the Hessian of every stage
    /// variable: T becomes a border row, the band stays about two stages, and the inertia and
    /// the solve are those of the dense matrix.
    #[test]
    fn a_variable_coupled_to_every_stage_is_a_border() {
        let stages = 40;
        let nw = 3 * (stages + 1) + 1;
        let t = nw - 1;
        let m = 2 * stages;
        let mut hessian: Vec<(usize, usize)> = (0..nw).map(|i| (i, i)).collect();
        hessian.extend((0..t).map(|i| (t, i)));
        let mut jacobian = Vec::new();
        for k in 0..stages {
            for r in [2 * k, 2 * k + 1] {
                jacobian.extend((0..6).map(|c| (r, 3 * k + c)));
                jacobian.push((r, t));
            }
        }
        let pattern = KktPattern::new(nw, m, &hessian, &jacobian, &[]);
        let mut state = 7u64;
        let mut rand = || {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((state >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
        };
        let mut values = vec![0.0; pattern.nnz()];
        for &s in pattern.hessian.iter().chain(&pattern.jacobian) {
            values[s] += rand();
        }
        for (i, &s) in pattern.diagonal.iter().enumerate() {
            values[s] += if i < nw { 4.0 + rand() } else { -1e-3 };
        }
        let mut solver = BandedLdlt::new();
        solver.analyse(&pattern).unwrap();
        assert_eq!(solver.border_size(), 1);
        assert!(solver.bandwidth() <= 10, "bandwidth {}", solver.bandwidth());
        crate::solver::nlp::kkt::tests::assert_factors_like_dense(
            &mut solver,
            &pattern,
            &values,
            "chain with T",
        );
    }
}

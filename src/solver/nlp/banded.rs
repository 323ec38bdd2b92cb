//! A banded LDLᵀ for KKT matrices of stagewise problems (transcribed optimal control): the
//! unknowns are renumbered by reverse Cuthill–McKee, which for a chain of stages recovers
//! the stage order and a bandwidth of about two stages, then factored in band storage with
//! dense inner loops, `O(dim · b²)`. Like [`SparseLdlt`](super::SparseLdlt) it does not
//! pivot; the inertia is the signs of D.

use super::kkt::{Inertia, KktError, KktPattern, KktSolver};

#[derive(Clone, Copy)]
enum Slot {
    Diagonal(usize),
    Band(usize),
}

#[derive(Default)]
pub struct BandedLdlt {
    dim: usize,
    /// Half-bandwidth after renumbering.
    band: usize,
    /// `perm[old] = new`.
    perm: Vec<usize>,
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
}

/// Reverse Cuthill–McKee over the symmetric pattern: `perm[old] = new`.
fn reverse_cuthill_mckee(pattern: &KktPattern) -> Vec<usize> {
    let n = pattern.dim;
    let mut degree = vec![0usize; n];
    for c in 0..n {
        for &r in &pattern.row_idx[pattern.col_ptr[c]..pattern.col_ptr[c + 1]] {
            if r != c {
                degree[r] += 1;
                degree[c] += 1;
            }
        }
    }
    let mut start = vec![0usize; n + 1];
    for i in 0..n {
        start[i + 1] = start[i] + degree[i];
    }
    let mut fill = start.clone();
    let mut adjacent = vec![0usize; start[n]];
    for c in 0..n {
        for &r in &pattern.row_idx[pattern.col_ptr[c]..pattern.col_ptr[c + 1]] {
            if r != c {
                adjacent[fill[r]] = c;
                fill[r] += 1;
                adjacent[fill[c]] = r;
                fill[c] += 1;
            }
        }
    }
    let neighbours = |i: usize| &adjacent[start[i]..start[i + 1]];
    let mut order = Vec::with_capacity(n);
    let mut seen = vec![false; n];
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
        self.perm = reverse_cuthill_mckee(pattern);
        let mut band = 0;
        for c in 0..n {
            for &r in &pattern.row_idx[pattern.col_ptr[c]..pattern.col_ptr[c + 1]] {
                band = band.max(self.perm[r].abs_diff(self.perm[c]));
            }
        }
        self.band = band;
        let size = n.checked_mul(band).ok_or(KktError::Analysis)?;
        self.slot = Vec::with_capacity(pattern.nnz());
        for c in 0..n {
            for &r in &pattern.row_idx[pattern.col_ptr[c]..pattern.col_ptr[c + 1]] {
                let (i, j) = (self.perm[r].max(self.perm[c]), self.perm[r].min(self.perm[c]));
                self.slot.push(if i == j { Slot::Diagonal(i) } else { Slot::Band(i * band + j + band - i) });
            }
        }
        self.l = vec![0.0; size];
        self.d = vec![0.0; n];
        self.w = vec![0.0; band];
        self.x = vec![0.0; n];
        Ok(())
    }

    fn factor(&mut self, _pattern: &KktPattern, values: &[f64]) -> Result<Inertia, KktError> {
        let (n, b) = (self.dim, self.band);
        self.l.fill(0.0);
        self.d.fill(0.0);
        for (&s, &v) in self.slot.iter().zip(values) {
            match s {
                Slot::Diagonal(i) => self.d[i] += v,
                Slot::Band(k) => self.l[k] += v,
            }
        }
        let mut inertia = Inertia { positive: 0, negative: 0, zero: 0 };
        // Row by row: L_ij = (A_ij − Σ_k L_ik·d_k·L_jk) / d_j, d_i = A_ii − Σ_k L_ik²·d_k,
        // with w holding L_ik·d_k of the current row.
        for i in 0..n {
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
            if di == 0.0 || !di.is_finite() {
                return Err(KktError::ZeroPivot { index: i });
            }
            if di > 0.0 {
                inertia.positive += 1;
            } else {
                inertia.negative += 1;
            }
            self.d[i] = di;
        }
        Ok(inertia)
    }

    fn solve(&mut self, rhs: &mut [f64]) {
        let (n, b) = (self.dim, self.band);
        for (old, &v) in rhs.iter().enumerate() {
            self.x[self.perm[old]] = v;
        }
        for i in 0..n {
            let lo = i.saturating_sub(b);
            let row = &self.l[i * b + b - (i - lo)..i * b + b];
            let dot: f64 = row.iter().zip(&self.x[lo..i]).map(|(a, b)| a * b).sum();
            self.x[i] -= dot;
        }
        for (x, d) in self.x.iter_mut().zip(&self.d) {
            *x /= d;
        }
        for i in (0..n).rev() {
            let lo = i.saturating_sub(b);
            let xi = self.x[i];
            let row = &self.l[i * b + b - (i - lo)..i * b + b];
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
}

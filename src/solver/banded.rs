//! Banded LU with partial pivoting (the LAPACK `gbtf2`/`gbtrs` algorithm), for the
//! collocation matrix of a BVP with separated boundary conditions and the parameters carried
//! as constant states: then the matrix is almost block diagonal, i.e. banded, and its
//! factorisation costs O(N w³) with no fill outside the band.

pub struct Banded {
    n: usize,
    kl: usize,
    ku: usize,
    ld: usize,
    a: Vec<f64>,
    piv: Vec<usize>,
}

impl Banded {
    pub fn new(n: usize, kl: usize, ku: usize) -> Self {
        let ld = 2 * kl + ku + 1;
        Banded { n, kl, ku, ld, a: vec![0.0; ld * n], piv: vec![0; n] }
    }

    /// Zeroes every entry (the storage is kept for the next matrix of the same shape).
    pub fn clear(&mut self) {
        self.a.fill(0.0);
    }

    /// Index of entry (i, j) in the band storage (rows kl..: the matrix; rows 0..kl: fill).
    #[inline]
    pub fn index(&self, i: usize, j: usize) -> Option<usize> {
        let kv = self.kl + self.ku;
        let d = kv as isize + i as isize - j as isize;
        (d >= self.kl as isize && (d as usize) < self.ld).then(|| j * self.ld + d as usize)
    }

    pub fn add(&mut self, slot: usize, v: f64) {
        self.a[slot] += v;
    }

    #[inline]
    fn at(&self, i: usize, j: usize) -> f64 {
        self.a[j * self.ld + (self.kl + self.ku + i - j)]
    }

    #[inline]
    fn at_mut(&mut self, i: usize, j: usize) -> &mut f64 {
        let ld = self.ld;
        &mut self.a[j * ld + (self.kl + self.ku + i - j)]
    }

    /// Factors in place; `Err(j)` if column `j` has no non-zero pivot.
    pub fn factor(&mut self) -> Result<(), usize> {
        let (n, kl, ku) = (self.n, self.kl, self.ku);
        let mut ju = 0usize;
        for j in 0..n {
            let km = kl.min(n - 1 - j);
            let mut p = 0;
            let mut best = self.at(j, j).abs();
            for i in 1..=km {
                let v = self.at(j + i, j).abs();
                if v > best {
                    best = v;
                    p = i;
                }
            }
            self.piv[j] = j + p;
            if best == 0.0 || !best.is_finite() {
                return Err(j);
            }
            ju = ju.max((j + ku + p).min(n - 1));
            if p != 0 {
                for c in j..=ju {
                    let (x, y) = (self.at(j, c), self.at(j + p, c));
                    *self.at_mut(j, c) = y;
                    *self.at_mut(j + p, c) = x;
                }
            }
            let d = self.at(j, j);
            let (ld, kv) = (self.ld, self.kl + self.ku);
            // Column j below the diagonal is contiguous, and so is each later column's
            // matching segment: the update is an axpy per column.
            let (head, tail) = self.a.split_at_mut((j + 1) * ld);
            let l = &mut head[j * ld + kv + 1..j * ld + kv + 1 + km];
            for v in l.iter_mut() {
                *v /= d;
            }
            for c in j + 1..=ju {
                let base = (c - j - 1) * ld + kv + j - c;
                let t = tail[base];
                if t != 0.0 {
                    let seg = &mut tail[base + 1..base + 1 + km];
                    for (x, &li) in seg.iter_mut().zip(l.iter()) {
                        *x -= li * t;
                    }
                }
            }
        }
        Ok(())
    }

    /// Solves `A x = b` in place with the factors.
    pub fn solve(&self, b: &mut [f64]) {
        let (n, kl) = (self.n, self.kl);
        let kv = self.kl + self.ku;
        for j in 0..n {
            let p = self.piv[j];
            if p != j {
                b.swap(p, j);
            }
            let km = kl.min(n - 1 - j);
            let bj = b[j];
            for i in 1..=km {
                b[j + i] -= self.at(j + i, j) * bj;
            }
        }
        for j in (0..n).rev() {
            b[j] /= self.at(j, j);
            let t = b[j];
            let top = j.saturating_sub(kv);
            for (i, bi) in b[top..j].iter_mut().enumerate() {
                *bi -= self.at(top + i, j) * t;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_a_dense_solve_with_pivoting() {
        // A 7×7 matrix with kl = 2, ku = 1 and a zero on the diagonal (needs pivoting).
        let n = 7;
        let (kl, ku) = (2, 1);
        let mut dense = vec![0.0; n * n];
        let mut band = Banded::new(n, kl, ku);
        for i in 0..n {
            for j in i.saturating_sub(kl)..=(i + ku).min(n - 1) {
                let v = if i == j && i % 3 == 0 { 0.0 } else { 1.0 + ((i * 7 + j * 3) % 5) as f64 };
                dense[i * n + j] = v;
                let slot = band.index(i, j).unwrap();
                band.add(slot, v);
            }
        }
        let x: Vec<f64> = (0..n).map(|i| i as f64 - 2.5).collect();
        let mut b: Vec<f64> = (0..n).map(|i| (0..n).map(|j| dense[i * n + j] * x[j]).sum()).collect();
        band.factor().unwrap();
        band.solve(&mut b);
        for i in 0..n {
            assert!((b[i] - x[i]).abs() < 1e-12, "{i}: {} vs {}", b[i], x[i]);
        }
    }
}

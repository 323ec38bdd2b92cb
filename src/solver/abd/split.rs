//! The ABD LU from both ends at once, one end per core. Blocks `0..s` are eliminated from
//! the top (the left conditions and intervals `0..s`), blocks `s+1..m` from the bottom (the
//! right conditions and intervals `s..m−1`, rows and columns reversed: an ABD matrix again,
//! its right conditions now on top). Each side's rows reach only its own blocks and block
//! s, so the two eliminations are independent; what is left of them, `nl` rows from the
//! top and `w − nl` from the bottom, all on block s, is the top's last panel. A column with
//! no pivot on either side is a column of the whole matrix with none.

use super::{Abd, RowsError};

/// An ABD matrix of `m` blocks factored from both ends: see the module.
#[derive(Clone, Debug)]
pub struct Split {
    w: usize,
    nl: usize,
    /// The meeting block.
    s: usize,
    /// Blocks `0..=s`; its last panel's own rows are the bottom's carried rows.
    top: Abd,
    /// Blocks `m−1` down to `s` reversed, with `w − nl` left conditions; its last panel
    /// (block s) is never eliminated.
    bottom: Abd,
    top_b: Vec<f64>,
    bottom_b: Vec<f64>,
}

impl Split {
    /// `m ≥ 4` blocks of width `w`, `nl ≤ w` left conditions.
    pub fn new(m: usize, w: usize, nl: usize) -> Self {
        assert!(m >= 4 && nl <= w, "a split needs two blocks a side");
        let s = m / 2;
        Split {
            w,
            nl,
            s,
            top: Abd::new(s + 1, w, nl),
            bottom: Abd::new(m - s, w, w - nl),
            top_b: vec![0.0; (s + 1) * w],
            bottom_b: vec![0.0; (m - s) * w],
        }
    }

    fn m(&self) -> usize {
        self.s + self.bottom.m
    }

    pub fn stored_values(&self) -> usize {
        self.top.stored_values() + self.bottom.stored_values()
    }

    /// Whether the factors are ready for [`Split::solve`].
    pub fn factored(&self) -> bool {
        self.top.factored() && self.bottom.eliminated() == self.bottom.m - 1
    }

    /// As [`Abd::factor_rows`] (the same arguments, the same failures named), the two ends
    /// in parallel, each with its own `scratch()`.
    pub fn factor_rows<S: Send, E: Send>(
        &mut self,
        left: &[(usize, f64)],
        right: &[(usize, f64)],
        scratch: impl Fn() -> S + Sync,
        rows: impl Fn(&mut S, usize, &mut [f64]) -> Result<(), E> + Sync,
    ) -> Result<(), RowsError<E>> {
        let (m, w, nl, s) = (self.m(), self.w, self.nl, self.s);
        let stride = 2 * w;
        let (top, bottom) = (&mut self.top, &mut self.bottom);
        let (top_end, bottom_end) = rayon::join(
            || {
                let mut scratch = scratch();
                top.start();
                for &(offset, v) in left {
                    top.panel()[offset] += v;
                }
                let mut no_pivot = None;
                for i in 0..s {
                    rows(&mut scratch, i, top.own_rows()).map_err(|e| RowsError::Rows(i, e))?;
                    if no_pivot.is_none() {
                        no_pivot = top.eliminate().err();
                    }
                }
                no_pivot.map_or(Ok(()), |col| Err(RowsError::NoPivot(col)))
            },
            || {
                let mut scratch = scratch();
                bottom.start();
                // The right conditions (own rows nl.. of the last panel, on block m−1)
                // are the bottom's left conditions, their columns reversed.
                for &(offset, v) in right {
                    let (row, col) = (offset / stride - nl, offset % stride);
                    bottom.panel()[row * stride + w - 1 - col] += v;
                }
                // Intervals from the last: the lowest failing one is the one to name.
                let (mut failed, mut no_pivot) = (None, None);
                for i in (s..m - 1).rev() {
                    let own = bottom.own_rows();
                    match rows(&mut scratch, i, own) {
                        Ok(()) => own.chunks_exact_mut(stride).for_each(<[f64]>::reverse),
                        Err(e) => failed = Some(RowsError::Rows(i, e)),
                    }
                    if failed.is_none() && no_pivot.is_none() {
                        // Block p of the bottom is block m−1−p, its columns reversed.
                        no_pivot = bottom.eliminate().err().map(|c| (m - 1 - c / w) * w + w - 1 - c % w);
                    }
                }
                failed.or(no_pivot.map(RowsError::NoPivot)).map_or(Ok(()), Err)
            },
        );
        match (top_end, bottom_end) {
            (Err(RowsError::Rows(i, e)), _) | (_, Err(RowsError::Rows(i, e))) => Err(RowsError::Rows(i, e)),
            (Err(error), _) | (_, Err(error)) => Err(error),
            (Ok(()), Ok(())) => {
                let carried = self.bottom.carried();
                let own = self.top.own_rows();
                for (to, from) in own.chunks_exact_mut(stride).zip(carried.chunks_exact(stride)) {
                    for c in 0..w {
                        to[c] = from[w - 1 - c];
                    }
                }
                self.top.eliminate().map_err(RowsError::NoPivot)
            }
        }
    }

    /// Solves `A x = b` in place, as [`Abd::solve`].
    pub fn solve(&mut self, b: &mut [f64]) {
        assert!(self.factored(), "the ABD matrix is not factored");
        let (m, w, nl, s) = (self.m(), self.w, self.nl, self.s);
        let mb = m - s;
        // The bottom's rows: the right conditions, then intervals m−2 down to s.
        let (top_b, bottom_b) = (&mut self.top_b, &mut self.bottom_b);
        top_b[..nl + s * w].copy_from_slice(&b[..nl + s * w]);
        bottom_b[..w - nl].copy_from_slice(&b[nl + (m - 1) * w..]);
        for p in 0..mb - 1 {
            let i = m - 2 - p;
            bottom_b[w - nl + p * w..w - nl + (p + 1) * w].copy_from_slice(&b[nl + i * w..nl + (i + 1) * w]);
        }
        let (top, bottom) = (&self.top, &self.bottom);
        rayon::join(|| top.forward(top_b, 0..s), || bottom.forward(bottom_b, 0..mb - 1));
        // The meeting panel: the bottom's carried rows are the top's last own rows.
        top_b[nl + s * w..].copy_from_slice(&bottom_b[(mb - 1) * w..(mb - 1) * w + w - nl]);
        top.forward(top_b, s..s + 1);
        top.back(top_b, s..s + 1);
        for c in 0..w {
            bottom_b[(mb - 1) * w + c] = top_b[s * w + w - 1 - c];
        }
        rayon::join(|| top.back(top_b, 0..s), || bottom.back(bottom_b, 0..mb - 1));
        b[..(s + 1) * w].copy_from_slice(top_b);
        for p in 0..mb - 1 {
            let j = m - 1 - p;
            for c in 0..w {
                b[j * w + c] = bottom_b[p * w + w - 1 - c];
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::tests::random;
    use super::*;

    /// The split's solve against a dense solve by the one-sided LU, on random matrices;
    /// and the failures it names.
    #[test]
    fn solves_as_the_one_sided_lu() {
        for (m, w, nl, seed) in
            [(4, 1, 0, 1), (5, 3, 1, 2), (9, 4, 2, 3), (12, 9, 4, 4), (7, 5, 5, 5), (8, 3, 0, 6)]
        {
            let dim = m * w;
            let dense = random(m, w, nl, seed);
            let entry = |r: usize, c: usize| dense[r * dim + c];
            let (left, right, rows) = parts(m, w, nl, &entry);
            let mut split = Split::new(m, w, nl);
            for _ in 0..2 {
                split.factor_rows(&left, &right, || (), &rows).expect("a random matrix is regular");
                let x_true: Vec<f64> = (0..dim).map(|i| (0.7 * i as f64).cos()).collect();
                let mut b: Vec<f64> =
                    (0..dim).map(|r| (0..dim).map(|c| entry(r, c) * x_true[c]).sum()).collect();
                split.solve(&mut b);
                let err = b.iter().zip(&x_true).fold(0.0f64, |acc, (a, t)| acc.max((a - t).abs()));
                assert!(err < 1e-9, "m={m} w={w} nl={nl}: error {err:.2e}");
            }
        }
    }

    #[test]
    fn names_the_first_failing_interval_and_a_missing_pivot() {
        let (m, w, nl) = (8, 3, 1);
        let dim = m * w;
        let dense = random(m, w, nl, 9);
        let entry = |r: usize, c: usize| dense[r * dim + c];
        let (left, right, rows) = parts(m, w, nl, &entry);
        let mut split = Split::new(m, w, nl);
        let rows = &rows;
        let failing = |bad: &'static [usize]| {
            move |s: &mut (), i: usize, own: &mut [f64]| {
                if bad.contains(&i) { Err(i) } else { rows(s, i, own) }
            }
        };
        for (bad, first) in [(&[2usize, 6][..], 2), (&[6, 5][..], 5), (&[3][..], 3)] {
            assert_eq!(
                split.factor_rows(&left, &right, || (), failing(bad)),
                Err(RowsError::Rows(first, first))
            );
        }
        for col in [4, 19] {
            let zeroed = |r: usize, c: usize| if c == col { 0.0 } else { entry(r, c) };
            let (left, right, rows) = parts(m, w, nl, &zeroed);
            assert_eq!(
                split.factor_rows(&left, &right, || (), &rows),
                Err(RowsError::NoPivot(col)),
                "column {col}"
            );
            let mut one = Abd::new(m, w, nl);
            assert_eq!(
                one.factor_rows(&left, &right, &mut (), &rows),
                Err(RowsError::NoPivot(col)),
                "one-sided"
            );
        }
    }

    type Entries = Vec<(usize, f64)>;
    type Rows<'a> = Box<dyn Fn(&mut (), usize, &mut [f64]) -> Result<(), usize> + Sync + 'a>;

    /// The boundary entries and the interval rows of a matrix given by its entries, as
    /// [`Split::factor_rows`] takes them.
    fn parts<'a>(
        m: usize,
        w: usize,
        nl: usize,
        entry: &'a (dyn Fn(usize, usize) -> f64 + Sync),
    ) -> (Entries, Entries, Rows<'a>) {
        let stride = 2 * w;
        let left = (0..nl).flat_map(|r| (0..w).map(move |c| (r * stride + c, entry(r, c)))).collect();
        let first = nl + (m - 1) * w;
        let right = (0..w - nl)
            .flat_map(|r| (0..w).map(move |c| ((nl + r) * stride + c, entry(first + r, (m - 1) * w + c))))
            .collect();
        let rows: Rows<'a> = Box::new(move |_, i, own| {
            for r in 0..w {
                for c in 0..stride {
                    own[r * stride + c] = entry(nl + i * w + r, i * w + c);
                }
            }
            Ok(())
        });
        (left, right, rows)
    }
}

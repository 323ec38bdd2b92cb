//! Function bases for flat outputs on [t0, t0 + T] (lecture 3.4): monomials, Bernstein
//! polynomials (Bézier) and clamped B-splines, with derivatives; Gauss–Legendre nodes for
//! the quadrature of costs.

/// Which family.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub enum BasisKind {
    /// `s^j`, s = (t − t0)/T: the lecture's choice (ill-conditioned beyond ~10 terms).
    Poly,
    /// Bernstein polynomials of degree N − 1 (the control points of a Bézier curve).
    Bezier,
    /// Clamped B-splines, uniform interior knots, maximal smoothness.
    BSpline,
}

impl BasisKind {
    pub fn parse(s: &str) -> Result<Self, String> {
        match s {
            "poly" => Ok(BasisKind::Poly),
            "bezier" => Ok(BasisKind::Bezier),
            "bspline" => Ok(BasisKind::BSpline),
            _ => Err(format!("unknown basis `{s}`: poly, bezier or bspline")),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            BasisKind::Poly => "poly",
            BasisKind::Bezier => "bezier",
            BasisKind::BSpline => "bspline",
        }
    }
}

/// The most functions per basis (stack scratch in the evaluation).
pub const MAX_TERMS: usize = 256;
/// The highest B-spline degree.
pub const MAX_DEGREE: usize = 15;

/// N functions of one family on [t0, t0 + T].
#[derive(Clone, Debug)]
pub struct Basis {
    pub kind: BasisKind,
    pub terms: usize,
    /// Polynomial degree (of each piece, for B-splines).
    pub degree: usize,
    pub t0: f64,
    pub duration: f64,
    /// B-splines: the knot vector in s ∈ [0, 1] (clamped: degree + 1 copies at each end).
    knots: Vec<f64>,
}

impl Basis {
    /// `terms` functions; B-splines of the given degree (needs terms > degree).
    pub fn new(kind: BasisKind, terms: usize, degree: usize, t0: f64, duration: f64) -> Self {
        let terms = terms.clamp(1, MAX_TERMS);
        let degree = degree.min(MAX_DEGREE);
        let degree = match kind {
            BasisKind::Poly | BasisKind::Bezier => terms.saturating_sub(1),
            BasisKind::BSpline => degree.min(terms.saturating_sub(1)),
        };
        let mut knots = Vec::new();
        if kind == BasisKind::BSpline {
            let interior = terms - degree - 1;
            knots.extend(std::iter::repeat_n(0.0, degree + 1));
            knots.extend((1..=interior).map(|i| i as f64 / (interior + 1) as f64));
            knots.extend(std::iter::repeat_n(1.0, degree + 1));
        }
        Basis { kind, terms, degree, t0, duration, knots }
    }

    /// The times where the pieces join (B-splines) plus the ends.
    pub fn breakpoints(&self) -> Vec<f64> {
        let mut b: Vec<f64> = vec![0.0];
        if self.kind == BasisKind::BSpline {
            b.extend(self.knots.iter().copied().filter(|&k| k > 0.0 && k < 1.0));
        }
        b.push(1.0);
        b.dedup();
        b.into_iter().map(|s| self.t0 + s * self.duration).collect()
    }

    /// `out[k·N + j] = ψ_j^(k)(t)` for k = 0..=kmax (derivatives in t).
    pub fn eval(&self, t: f64, kmax: usize, out: &mut [f64]) {
        let n = self.terms;
        let s = ((t - self.t0) / self.duration).clamp(0.0, 1.0);
        out[..(kmax + 1) * n].fill(0.0);
        match self.kind {
            BasisKind::Poly => {
                for j in 0..n {
                    let mut c = 1.0;
                    for k in 0..=kmax.min(j) {
                        out[k * n + j] = c * s.powi((j - k) as i32);
                        c *= (j - k) as f64;
                    }
                }
            }
            BasisKind::Bezier => self.bernstein(s, kmax, out),
            BasisKind::BSpline => self.bspline(s, kmax, out),
        }
        let mut scale = 1.0;
        for k in 0..=kmax {
            for v in &mut out[k * n..(k + 1) * n] {
                *v *= scale;
            }
            scale /= self.duration;
        }
    }

    /// Bernstein: d^k/ds^k B_{j,n} = n!/(n−k)! Σ_i (−1)^(k−i) C(k, i) B_{j−i, n−k}. The
    /// degrees n − k come from one pass of the triangle recurrence (no allocation).
    fn bernstein(&self, s: f64, kmax: usize, out: &mut [f64]) {
        let n = self.terms;
        let deg = n - 1;
        let kmax = kmax.min(deg);
        let mut row = [0.0f64; MAX_TERMS];
        row[0] = 1.0;
        for m in 0..=deg {
            if m > 0 {
                for j in (0..=m).rev() {
                    let a = if j < m { (1.0 - s) * row[j] } else { 0.0 };
                    let b = if j > 0 { s * row[j - 1] } else { 0.0 };
                    row[j] = a + b;
                }
            }
            if m + kmax >= deg {
                let k = deg - m;
                out[k * n..k * n + m + 1].copy_from_slice(&row[..=m]);
            }
        }
        for k in 1..=kmax {
            let m = deg - k;
            let factor: f64 = (m + 1..=deg).map(|v| v as f64).product();
            let r = &mut out[k * n..(k + 1) * n];
            // In place from the right: entry j reads the degree-m values at j − i ≤ j.
            for j in (0..n).rev() {
                let mut acc = 0.0;
                let mut c = 1.0;
                for i in 0..=k {
                    // C(k, i) incrementally; the sign of (−1)^(k−i).
                    if i > 0 {
                        c = c * (k - i + 1) as f64 / i as f64;
                    }
                    if i <= j && j - i <= m {
                        let sign = if (k - i) % 2 == 0 { 1.0 } else { -1.0 };
                        acc += sign * c * r[j - i];
                    }
                }
                r[j] = factor * acc;
            }
        }
    }

    /// Cox–de Boor with derivatives (Piegl & Tiller, A2.3); s = 1 belongs to the last span.
    fn bspline(&self, s: f64, kmax: usize, out: &mut [f64]) {
        let (n, p, u) = (self.terms, self.degree, &self.knots);
        let span = if s >= 1.0 { n - 1 } else { (p..n).rfind(|&i| u[i] <= s).unwrap_or(p) };
        const W: usize = MAX_DEGREE + 1;
        let mut ndu = [[0.0f64; W]; W];
        let mut left = [0.0f64; W];
        let mut right = [0.0f64; W];
        ndu[0][0] = 1.0;
        for j in 1..=p {
            left[j] = s - u[span + 1 - j];
            right[j] = u[span + j] - s;
            let mut saved = 0.0;
            for r in 0..j {
                ndu[j][r] = right[r + 1] + left[j - r];
                let temp = ndu[r][j - 1] / ndu[j][r];
                ndu[r][j] = saved + right[r + 1] * temp;
                saved = left[j - r] * temp;
            }
            ndu[j][j] = saved;
        }
        let kk = kmax.min(p);
        let mut ders = [[0.0f64; W]; W];
        for (j, d) in ders[0].iter_mut().enumerate().take(p + 1) {
            *d = ndu[j][p];
        }
        let mut a = [[0.0f64; W]; 2];
        for r in 0..=p {
            let (mut s1, mut s2) = (0usize, 1usize);
            a[0][0] = 1.0;
            for k in 1..=kk {
                let mut d = 0.0;
                let rk = r as isize - k as isize;
                let pk = p - k;
                if r >= k {
                    a[s2][0] = a[s1][0] / ndu[pk + 1][rk as usize];
                    d = a[s2][0] * ndu[rk as usize][pk];
                }
                let j1 = if rk >= -1 { 1 } else { (-rk) as usize };
                let j2 = if r as isize - 1 <= pk as isize { k - 1 } else { p - r };
                for j in j1..=j2 {
                    let idx = (rk + j as isize) as usize;
                    a[s2][j] = (a[s1][j] - a[s1][j - 1]) / ndu[pk + 1][idx];
                    d += a[s2][j] * ndu[idx][pk];
                }
                if r <= pk {
                    a[s2][k] = -a[s1][k - 1] / ndu[pk + 1][r];
                    d += a[s2][k] * ndu[r][pk];
                }
                ders[k][r] = d;
                std::mem::swap(&mut s1, &mut s2);
            }
        }
        let mut f = p as f64;
        for (k, row) in ders.iter_mut().enumerate().take(kk + 1).skip(1) {
            for v in row.iter_mut().take(p + 1) {
                *v *= f;
            }
            f *= (p - k) as f64;
        }
        for (k, row) in ders.iter().enumerate().take(kk + 1) {
            for (j, &v) in row.iter().enumerate().take(p + 1) {
                out[k * n + span - p + j] = v;
            }
        }
    }
}

/// Gauss–Legendre nodes and weights on [−1, 1] (Newton on the Legendre polynomial).
pub fn gauss_legendre(g: usize) -> (Vec<f64>, Vec<f64>) {
    let mut x = vec![0.0; g];
    let mut w = vec![0.0; g];
    for i in 0..g.div_ceil(2) {
        let mut z = (std::f64::consts::PI * (i as f64 + 0.75) / (g as f64 + 0.5)).cos();
        let mut dp = 1.0;
        for _ in 0..100 {
            let (mut p0, mut p1) = (1.0, z);
            for k in 2..=g {
                let p2 = ((2 * k - 1) as f64 * z * p1 - (k - 1) as f64 * p0) / k as f64;
                p0 = p1;
                p1 = p2;
            }
            let pg = if g == 1 { z } else { p1 };
            let pgm1 = if g == 1 { 1.0 } else { p0 };
            dp = g as f64 * (z * pg - pgm1) / (z * z - 1.0);
            let dz = pg / dp;
            z -= dz;
            if dz.abs() < 1e-15 {
                break;
            }
        }
        x[i] = -z;
        x[g - 1 - i] = z;
        let wi = 2.0 / ((1.0 - z * z) * dp * dp);
        w[i] = wi;
        w[g - 1 - i] = wi;
    }
    (x, w)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn derivative_check(b: &Basis) {
        let n = b.terms;
        let k = 3.min(b.degree);
        let mut v = vec![0.0; (k + 1) * n];
        let (mut lo, mut hi) = (v.clone(), v.clone());
        let h = 1e-6 * b.duration;
        for &t in &[b.t0 + 0.13 * b.duration, b.t0 + 0.52 * b.duration, b.t0 + 0.91 * b.duration] {
            b.eval(t, k, &mut v);
            b.eval(t - h, k, &mut lo);
            b.eval(t + h, k, &mut hi);
            for d in 0..k {
                for j in 0..n {
                    let fd = (hi[d * n + j] - lo[d * n + j]) / (2.0 * h);
                    let an = v[(d + 1) * n + j];
                    assert!(
                        (fd - an).abs() < 1e-5 * (1.0 + an.abs()),
                        "{:?} d{d} j{j}: {fd} vs {an}",
                        b.kind
                    );
                }
            }
        }
    }

    #[test]
    fn derivatives_match_differences() {
        for kind in [BasisKind::Poly, BasisKind::Bezier, BasisKind::BSpline] {
            derivative_check(&Basis::new(kind, 8, 3, 1.0, 2.0));
        }
        derivative_check(&Basis::new(BasisKind::BSpline, 12, 5, 0.0, 3.0));
    }

    #[test]
    fn partition_of_unity_and_end_values() {
        for kind in [BasisKind::Bezier, BasisKind::BSpline] {
            let b = Basis::new(kind, 9, 3, 0.0, 1.0);
            let mut v = vec![0.0; 9];
            for &t in &[0.0, 0.3, 0.77, 1.0] {
                b.eval(t, 0, &mut v);
                assert!((v.iter().sum::<f64>() - 1.0).abs() < 1e-14);
            }
            b.eval(1.0, 0, &mut v);
            assert!((v[8] - 1.0).abs() < 1e-14, "{kind:?}: the last function is 1 at the end");
        }
    }

    #[test]
    fn gauss_legendre_is_exact_to_degree_2g_minus_1() {
        for g in 1..12 {
            let (x, w) = gauss_legendre(g);
            for d in 0..2 * g {
                let q: f64 = x.iter().zip(&w).map(|(x, w)| w * x.powi(d as i32)).sum();
                let exact = if d % 2 == 1 { 0.0 } else { 2.0 / (d as f64 + 1.0) };
                assert!((q - exact).abs() < 1e-13, "g={g} d={d}: {q} vs {exact}");
            }
        }
    }
}

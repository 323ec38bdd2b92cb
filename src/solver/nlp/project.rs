//! A start made consistent with the equality constraints before the interior-point method
//! sees it: Gauss–Newton steps to the nearest point of the linearised equalities,
//! ```text
//! min ½‖dx‖²  s.t.  c_E(x) + J_E(x)·dx = 0      (held and fixed variables: dx = 0)
//! ```
//! each accepted only where it lowers the violation (after clamping to the bounds).
//!
//! Why: an interpolated guess of a transcription (a position ramp with its speed at 0) can
//! leave a variable such as a free duration without any constraint gradient, so that the
//! first Newton step follows the objective alone and collapses it to its bound; the method
//! then spends most of its iterations recovering. The least-change projection keeps the
//! guess where the constraints allow and makes it consistent where they do not.

use super::kkt::{KktPattern, KktSolver};
use super::model::{kkt_pattern, slacks};
use super::{INFINITY, Problem};

/// Limits of the projection.
#[derive(Clone, Copy, Debug)]
pub struct ProjectParams {
    /// Factorisations (Gauss–Newton steps with a fresh Jacobian) at most; chord steps
    /// in between, three times as many steps in all.
    pub max_steps: usize,
    /// Stop once the largest equality violation is below this.
    pub tol: f64,
    /// Halvings of a step that does not lower the violation, before giving up.
    pub max_halvings: usize,
}

impl Default for ProjectParams {
    /// A start for the interior point needs no more than 1e-6: one Gauss–Newton step (a
    /// factorisation) less than 1e-9, with the same iterations after it on every example.
    fn default() -> Self {
        ProjectParams { max_steps: 5, tol: 1e-6, max_halvings: 4 }
    }
}

/// What the projection did.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Projection {
    /// Accepted steps.
    pub steps: usize,
    /// Jacobians factored (chord steps reuse the last one).
    pub factorisations: usize,
    /// Largest equality violation before and after.
    pub before: f64,
    pub after: f64,
}

/// The projection's fixed part for one problem: which rows are equalities, which
/// variables move, the pattern of the system and its analysis (shared by every start
/// projected, as a factorisation's symbolic part). The pattern is the interior point's
/// KKT pattern (inequality rows and slacks inert), without the Hessian's entries
/// ([`new`](Projector::new)) or with them ([`sharing`](Projector::sharing)): then the
/// pattern and analysis also serve the solve that follows ([`solve_projected`](super::solve_projected)),
/// at the price of the Hessian's fill in each projection step.
pub struct Projector {
    n: usize,
    nw: usize,
    x_l: Vec<f64>,
    x_u: Vec<f64>,
    g_l: Vec<f64>,
    free: Vec<bool>,
    /// Per constraint row: an equality.
    equality: Vec<bool>,
    /// Entries of the problem's Jacobian pattern in an equality row and a free column.
    kept: Vec<usize>,
    jacobian_len: usize,
    pattern: KktPattern,
    kkt: Box<dyn KktSolver>,
    analysed: bool,
}

impl Projector {
    /// The variables in `held`, and those with equal bounds, do not move.
    pub fn new(problem: &dyn Problem, held: &[usize]) -> Self {
        Self::build(problem, held, false)
    }

    /// As [`new`](Projector::new), on the interior point's own pattern: for a start that
    /// is solved next, with [`solve_projected`](super::solve_projected).
    pub fn sharing(problem: &dyn Problem, held: &[usize]) -> Self {
        Self::build(problem, held, true)
    }

    fn build(problem: &dyn Problem, held: &[usize], with_hessian: bool) -> Self {
        let (n, m) = problem.dimensions();
        let (mut x_l, mut x_u, mut g_l, mut g_u) = (vec![0.0; n], vec![0.0; n], vec![0.0; m], vec![0.0; m]);
        problem.bounds(&mut x_l, &mut x_u, &mut g_l, &mut g_u);
        let mut free: Vec<bool> = (0..n).map(|i| x_l[i] != x_u[i]).collect();
        for &i in held {
            free[i] = false;
        }
        let equality: Vec<bool> = (0..m).map(|j| g_l[j] == g_u[j] && g_l[j].abs() < INFINITY).collect();
        let jacobian = problem.jacobian_pattern();
        let kept: Vec<usize> = (0..jacobian.len())
            .filter(|&e| {
                let (r, c) = jacobian[e];
                r < m && c < n && equality[r] && free[c]
            })
            .collect();
        let (slack_of_row, nw) = slacks(n, &g_l, &g_u);
        let hessian = if with_hessian { problem.hessian_pattern() } else { Vec::new() };
        let pattern = kkt_pattern(nw, &hessian, &jacobian, &slack_of_row);
        let mut kkt = super::default_kkt();
        let analysed = kkt.analyse(&pattern).is_ok();
        Projector {
            n,
            nw,
            x_l,
            x_u,
            g_l,
            free,
            equality,
            kept,
            jacobian_len: jacobian.len(),
            pattern,
            kkt,
            analysed,
        }
    }

    /// The KKT pattern and its analysed solver. Built by [`sharing`](Projector::sharing),
    /// they are the interior point's for this problem ([`solve_projected`](super::solve_projected)).
    pub(super) fn shared(&mut self) -> (&KktPattern, &mut dyn KktSolver) {
        (&self.pattern, self.kkt.as_mut())
    }

    fn clamp(&self, x: &mut [f64]) {
        for ((v, &l), &u) in x.iter_mut().zip(&self.x_l).zip(&self.x_u) {
            if l > -INFINITY {
                *v = v.max(l);
            }
            if u < INFINITY {
                *v = v.min(u);
            }
        }
    }

    /// The largest equality violation at `x` (`g` receives the constraint values).
    fn violation(&self, problem: &mut dyn Problem, x: &[f64], g: &mut [f64]) -> f64 {
        problem.constraints(x, g);
        (0..g.len()).filter(|&j| self.equality[j]).fold(0.0f64, |a, j| {
            let v = (g[j] - self.g_l[j]).abs();
            if v.is_finite() && a.is_finite() { a.max(v) } else { f64::INFINITY }
        })
    }

    /// Projects `x` in place; it ends within the variable bounds. A start whose constraints
    /// cannot be evaluated, or a singular system, leaves `x` as it was (clamped).
    pub fn project(
        &mut self,
        problem: &mut dyn Problem,
        x: &mut [f64],
        params: &ProjectParams,
    ) -> Projection {
        let (n, nw, m) = (self.n, self.nw, self.g_l.len());
        self.clamp(x);
        let mut g = vec![0.0; self.g_l.len()];
        let before = self.violation(problem, x, &mut g);
        let mut report = Projection { steps: 0, factorisations: 0, before, after: before };
        if !self.equality.contains(&true) || !before.is_finite() || before <= params.tol || !self.analysed {
            return report;
        }
        let mut jac = vec![0.0; self.jacobian_len];
        let mut values = vec![0.0; self.pattern.nnz()];
        let mut step = vec![0.0; nw + m];
        let mut trial = vec![0.0; n];
        let mut current = before;
        // Chord steps: while a step cuts the violation tenfold, the next one reuses the
        // factorisation (the Jacobian where it was taken); a chord step that does not
        // lower the violation is taken again with a fresh Jacobian. `max_steps` bounds
        // the factorisations, three times as many steps in all.
        let mut reuse = false;
        for _ in 0..3 * params.max_steps {
            if !reuse {
                if report.factorisations == params.max_steps {
                    break;
                }
                report.factorisations += 1;
                problem.jacobian(x, &mut jac);
                if jac.iter().any(|v| !v.is_finite()) {
                    break;
                }
                let mut factored = false;
                let mut delta = 1e-10;
                while delta <= 1e-2 {
                    values.fill(0.0);
                    // Hessian and slack slots stay 0; an inequality row's multiplier is 0.
                    for &e in &self.kept {
                        values[self.pattern.jacobian[e]] += jac[e];
                    }
                    for i in 0..nw {
                        values[self.pattern.diagonal[i]] = 1.0;
                    }
                    for j in 0..m {
                        values[self.pattern.diagonal[nw + j]] = if self.equality[j] { -delta } else { -1.0 };
                    }
                    if self.kkt.factor(&self.pattern, &values).is_ok() {
                        factored = true;
                        break;
                    }
                    delta *= 100.0;
                }
                if !factored {
                    break;
                }
            }
            // g holds the constraint values at x (its last evaluation was there).
            step.fill(0.0);
            for j in (0..m).filter(|&j| self.equality[j]) {
                step[nw + j] = -(g[j] - self.g_l[j]);
            }
            self.kkt.solve(&mut step);
            if step[..n].iter().any(|v| !v.is_finite()) {
                break;
            }
            let mut alpha = 1.0;
            let mut accepted = false;
            for _ in 0..=params.max_halvings {
                for i in 0..n {
                    trial[i] = if self.free[i] { x[i] + alpha * step[i] } else { x[i] };
                }
                self.clamp(&mut trial);
                let v = self.violation(problem, &trial, &mut g);
                if v < (1.0 - 1e-4 * alpha) * current {
                    accepted = true;
                    reuse = v <= 0.1 * current;
                    x.copy_from_slice(&trial);
                    current = v;
                    break;
                }
                alpha *= 0.5;
            }
            if !accepted {
                if !reuse {
                    break;
                }
                // g was left at the last trial: back to x, and a fresh Jacobian.
                self.violation(problem, x, &mut g);
                reuse = false;
                continue;
            }
            report.steps += 1;
            if current <= params.tol {
                break;
            }
        }
        report.after = current;
        report
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const TIGHT: ProjectParams = ProjectParams { max_steps: 5, tol: 1e-9, max_halvings: 4 };

    /// min x0 + x1 + x2 s.t. x0·x1 = 2, x1 − x2 = 1, 0 ≤ x2 ≤ 10.
    struct Toy;

    impl Problem for Toy {
        fn dimensions(&self) -> (usize, usize) {
            (3, 2)
        }
        fn bounds(&self, x_l: &mut [f64], x_u: &mut [f64], g_l: &mut [f64], g_u: &mut [f64]) {
            x_l.copy_from_slice(&[-INFINITY, -INFINITY, 0.0]);
            x_u.copy_from_slice(&[INFINITY, INFINITY, 10.0]);
            g_l.copy_from_slice(&[2.0, 1.0]);
            g_u.copy_from_slice(&[2.0, 1.0]);
        }
        fn objective(&mut self, x: &[f64]) -> f64 {
            x.iter().sum()
        }
        fn gradient(&mut self, _: &[f64], out: &mut [f64]) {
            out.fill(1.0);
        }
        fn constraints(&mut self, x: &[f64], out: &mut [f64]) {
            out[0] = x[0] * x[1];
            out[1] = x[1] - x[2];
        }
        fn jacobian_pattern(&self) -> Vec<(usize, usize)> {
            vec![(0, 0), (0, 1), (1, 1), (1, 2)]
        }
        fn jacobian(&mut self, x: &[f64], out: &mut [f64]) {
            out.copy_from_slice(&[x[1], x[0], 1.0, -1.0]);
        }
        fn hessian_pattern(&self) -> Vec<(usize, usize)> {
            vec![(1, 0)]
        }
        fn hessian(&mut self, _: &[f64], _: f64, y: &[f64], out: &mut [f64]) {
            out[0] = y[0];
        }
    }

    #[test]
    fn the_start_moves_onto_the_equalities_and_held_variables_stay() {
        let mut x = vec![1.0, 1.0, 3.0];
        let r = Projector::new(&Toy, &[]).project(&mut Toy, &mut x, &TIGHT);
        assert!(r.before >= 2.0 && r.after <= 1e-9, "{r:?}");
        assert!((x[0] * x[1] - 2.0).abs() <= 1e-9 && (x[1] - x[2] - 1.0).abs() <= 1e-9, "{x:?}");
        assert!((0.0..=10.0).contains(&x[2]));

        // x1 held at 1: x2 = 0 (at its bound), x0 = 2.
        let mut x = vec![1.0, 1.0, 3.0];
        let r = Projector::new(&Toy, &[1]).project(&mut Toy, &mut x, &TIGHT);
        assert_eq!(x[1], 1.0);
        assert!(r.after <= 1e-9 && (x[0] - 2.0).abs() <= 1e-9 && x[2].abs() <= 1e-9, "{x:?} {r:?}");
    }

    /// Once a step cuts the violation tenfold the next ones reuse its factorisation: the
    /// toy's one bilinear row converges with fewer factorisations than steps, to the same
    /// tolerance.
    #[test]
    fn chord_steps_reuse_the_factorisation() {
        let mut x = vec![1.0, 1.0, 3.0];
        let r = Projector::new(&Toy, &[]).project(&mut Toy, &mut x, &TIGHT);
        assert!(r.after <= 1e-9, "{r:?}");
        assert!(r.factorisations >= 1 && r.factorisations < r.steps, "{r:?}");
    }

    #[test]
    fn an_unreachable_equality_leaves_the_best_point_found() {
        // x2 held at 3 and x1 = 1 + x2 forced: x1 = 4, x0 = 1/2; then hold x1 too: no move
        // can satisfy x1 − x2 = 1 and the violation stays (not increased).
        let mut x = vec![1.0, 1.0, 3.0];
        let r = Projector::new(&Toy, &[1, 2]).project(&mut Toy, &mut x, &TIGHT);
        assert_eq!((x[1], x[2]), (1.0, 3.0));
        assert!(r.after <= r.before && (r.after - 3.0).abs() <= 1e-9, "{r:?}");
    }

    #[test]
    fn a_sharing_projector_projects_alike_and_its_analysis_serves_the_solve() {
        let params = ProjectParams::default();
        let (mut a, mut b) = (vec![1.0, 1.0, 3.0], vec![1.0, 1.0, 3.0]);
        let ra = Projector::new(&Toy, &[]).project(&mut Toy, &mut a, &params);
        let mut sharing = Projector::sharing(&Toy, &[]);
        let rb = sharing.project(&mut Toy, &mut b, &params);
        assert_eq!(ra.steps, rb.steps);
        assert!(a.iter().zip(&b).all(|(u, v)| (u - v).abs() <= 1e-12), "{a:?} {b:?}");
        let start = crate::solver::nlp::Start { x: b, multipliers: None };
        let options = crate::solver::nlp::Options::default();
        let shared =
            crate::solver::nlp::solve_projected(&mut Toy, &start, &options, &mut sharing, &mut ()).unwrap();
        let fresh = crate::solver::nlp::solve(&mut Toy, &start, &options, &mut ()).unwrap();
        assert_eq!(shared.status, crate::solver::nlp::Status::Optimal);
        assert_eq!((shared.iterations, shared.x.clone()), (fresh.iterations, fresh.x.clone()));
    }
}

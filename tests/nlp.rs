//! The interior-point NLP solver on the Hock–Schittkowski problems (Hock & Schittkowski,
//! *Test Examples for Nonlinear Programming Codes*, 1981) from their standard starts, with
//! the published optima; infeasible and unbounded problems; random convex QPs whose KKT
//! conditions are checked here, independently of the solver's own measure.

#[path = "support/hock_schittkowski.rs"]
mod hock_schittkowski;
#[path = "support/ocp_shaped.rs"]
mod ocp_shaped;
#[path = "support/symbolic_nlp.rs"]
mod symbolic_nlp;

use hock_schittkowski::hock_schittkowski;
use ocp::solver::nlp::{self, Barrier, Options, Problem, Report, Start, Status};
use proptest::prelude::*;
use symbolic_nlp::{Row, SymbolicNlp};

const INF: f64 = f64::INFINITY;

fn run(problem: &mut dyn Problem, x0: &[f64], options: &Options) -> Report {
    nlp::solve(problem, &Start { x: x0.to_vec(), multipliers: None }, options, &mut ())
        .expect("valid problem")
}

fn check_hs(barrier: Barrier) {
    let options = Options { barrier, ..Options::default() };
    let mut failures = Vec::new();
    for hs in hock_schittkowski() {
        let mut p = hs.problem();
        let r = run(&mut p, &hs.x0, &options);
        let dx = r.x.iter().zip(&hs.x_star).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        let df = (r.objective - hs.f_star).abs() / hs.f_star.abs().max(1.0);
        eprintln!(
            "{}: {} in {} iterations ({} restorations)",
            hs.name, r.status, r.iterations, r.restorations
        );
        if r.status != Status::Optimal || dx > 1e-6 || df > 1e-6 {
            failures.push(format!(
                "{}: {} after {} iterations, x = {:?} (|dx| = {dx:.1e}), f = {} (rel {df:.1e})",
                hs.name, r.status, r.iterations, r.x, r.objective
            ));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn hock_schittkowski_monotone() {
    check_hs(Barrier::Monotone);
}

#[test]
fn hock_schittkowski_adaptive() {
    check_hs(Barrier::Adaptive);
}

/// HS2 from its standard start: x2 = 1.5 active, two local minimisers in x1 (≈ ±√1.5).
/// The start (−2, 1) leads to the one at x1 ≈ −1.2210 (f ≈ 4.9412), a strict local
/// minimum (stationary, second-order sufficient); from (2, 1) to the published global one.
#[test]
fn hs2_local_and_global_minimisers() {
    let vars = [("x1", -INF, INF), ("x2", 1.5, INF)];
    let f = "100*(x2 - x1^2)^2 + (1 - x1)^2";
    let mut p = SymbolicNlp::new(&vars, f, &[]);
    let r = run(&mut p, &[-2.0, 1.0], &Options::default());
    assert_eq!(r.status, Status::Optimal);
    assert!((r.x[0] + 1.2210262).abs() < 1e-6 && (r.objective - 4.9412293).abs() < 1e-6, "{:?}", r);
    let r = run(&mut p, &[2.0, 1.0], &Options::default());
    assert_eq!(r.status, Status::Optimal);
    assert!((r.x[0] - 1.224370748525).abs() < 1e-6 && (r.objective - 0.0504261879).abs() < 1e-6, "{:?}", r);
}

/// HS13: at the optimum (1, 0) the constraint qualification fails (the active gradients
/// are parallel and ∇f is not in their span): no multipliers exist there, and a KKT-based
/// method can only approach it along the central path with multipliers growing without
/// bound (about μ^⅓ away at μ = 2.5e-9). IPOPT (3.14, CasADi 3.8.2) reports
/// `Solve_Succeeded` at x1 = 1.0027, f = 0.99458 from this start; this solver reports
/// `acceptable`, never `optimal`, near the optimum.
#[test]
fn hs13_degenerate() {
    let mut p = SymbolicNlp::new(
        &[("x1", 0.0, INF), ("x2", 0.0, INF)],
        "(x1 - 2)^2 + x2^2",
        &[Row(0.0, "(1 - x1)^3 - x2", INF)],
    );
    let r = run(&mut p, &[-2.0, -2.0], &Options::default());
    assert_eq!(r.status, Status::Acceptable, "{r:?}");
    assert!((r.x[0] - 1.0).abs() < 1e-2 && r.x[1].abs() < 1e-6, "{:?}", r.x);
    assert!((r.objective - 1.0).abs() < 1e-2, "f = {}", r.objective);
}

#[test]
fn infeasible_problems_are_reported() {
    // The disc x1² + x2² ≤ 1 does not reach x1 ≥ 2.
    let mut p = SymbolicNlp::new(
        &[("x1", 2.0, INF), ("x2", -INF, INF)],
        "(x1 - 3)^2 + x2^2",
        &[Row(-INF, "x1^2 + x2^2", 1.0)],
    );
    let r = run(&mut p, &[3.0, 1.0], &Options::default());
    assert_eq!(r.status, Status::Infeasible { violated: vec![0] }, "{:?}", r);
    // x² = −1 has no real solution.
    let mut p = SymbolicNlp::new(&[("x", -INF, INF)], "x", &[Row(-1.0, "x^2", -1.0)]);
    let r = run(&mut p, &[1.0], &Options::default());
    assert!(matches!(r.status, Status::Infeasible { .. }), "{:?}", r);
}

#[test]
fn unbounded_problem_is_reported() {
    let mut p =
        SymbolicNlp::new(&[("x1", 0.0, INF), ("x2", -INF, INF)], "-x1 + x2^2", &[Row(-INF, "x2 - x1", 0.0)]);
    let r = run(&mut p, &[1.0, 0.0], &Options::default());
    assert!(matches!(r.status, Status::Unbounded | Status::Diverging), "{:?}", r.status);
    assert!(!r.status.success());
}

#[test]
fn multipliers_follow_the_sign_convention() {
    // min x1 + x2 on the disc x1² + x2² ≤ 2: x* = (−1, −1), the upper bound active, y > 0;
    // with x1 ≥ −0.5 the bound is active and z_l > 0.
    let mut p = SymbolicNlp::new(
        &[("x1", -0.5, INF), ("x2", -INF, INF)],
        "x1 + x2",
        &[Row(-INF, "x1^2 + x2^2", 2.0)],
    );
    let r = run(&mut p, &[0.0, 0.0], &Options::default());
    assert_eq!(r.status, Status::Optimal);
    let x2 = -(2.0f64 - 0.25).sqrt();
    assert!((r.x[0] + 0.5).abs() < 1e-7 && (r.x[1] - x2).abs() < 1e-7, "{:?}", r.x);
    let y = r.multipliers.y[0];
    // ∂/∂x2: 1 + 2·y·x2 = 0; ∂/∂x1: 1 + 2·y·x1 − z_l = 0.
    assert!((y - (-1.0 / (2.0 * x2))).abs() < 1e-6, "y = {y}");
    assert!((r.multipliers.z_l[0] - (1.0 - y)).abs() < 1e-6, "z_l = {:?}", r.multipliers.z_l);
}

#[test]
fn fixed_variables_are_held() {
    let mut p = SymbolicNlp::new(&[("a", 2.0, 2.0), ("b", -INF, INF)], "(a - b)^2 + b^2", &[]);
    let r = run(&mut p, &[0.0, 0.0], &Options::default());
    assert_eq!(r.status, Status::Optimal);
    assert_eq!(r.x[0], 2.0);
    assert!((r.x[1] - 1.0).abs() < 1e-8);
    // ∂f/∂a = 2(a − b) = 2 > 0: the lower side of the fixing holds it.
    assert!((r.multipliers.z_l[0] - 2.0).abs() < 1e-6 && r.multipliers.z_u[0] == 0.0);
}

#[test]
fn warm_start_takes_few_iterations() {
    let hs = hock_schittkowski().into_iter().find(|h| h.name == "hs71").unwrap();
    let mut p = hs.problem();
    let cold = run(&mut p, &hs.x0, &Options::default());
    assert_eq!(cold.status, Status::Optimal);
    let warm = nlp::solve(
        &mut p,
        &Start { x: cold.x.clone(), multipliers: Some(cold.multipliers.clone()) },
        &Options { mu_init: 1e-6, ..Options::default() },
        &mut (),
    )
    .unwrap();
    assert_eq!(warm.status, Status::Optimal);
    assert!(warm.iterations * 2 < cold.iterations, "warm {} vs cold {}", warm.iterations, cold.iterations);
}

#[test]
fn iteration_limit_is_not_a_success() {
    let hs = hock_schittkowski().into_iter().find(|h| h.name == "hs100").unwrap();
    let mut p = hs.problem();
    let r = run(&mut p, &hs.x0, &Options { max_iter: 3, ..Options::default() });
    assert_eq!(r.status, Status::IterationLimit);
}

#[test]
fn non_finite_start_is_reported() {
    let mut p = SymbolicNlp::new(&[("x", -INF, INF)], "log(x) + x^2", &[]);
    let r = run(&mut p, &[-1.0], &Options::default());
    assert_eq!(r.status, Status::NonFinite);
}

#[test]
fn invalid_problems_are_errors() {
    let mut p = SymbolicNlp::new(&[("x", 1.0, 0.0)], "x^2", &[]);
    assert!(
        nlp::solve(&mut p, &Start { x: vec![0.0], multipliers: None }, &Options::default(), &mut ()).is_err()
    );
    let mut p = SymbolicNlp::new(&[("x", 0.0, 1.0)], "x^2", &[]);
    assert!(
        nlp::solve(&mut p, &Start { x: vec![0.0, 1.0], multipliers: None }, &Options::default(), &mut ())
            .is_err()
    );
}

/// A convex QP `min ½xᵀQx + cᵀx` s.t. `lo ≤ Ax ≤ hi`, `l ≤ x ≤ u`, written out as formulas.
fn qp_formulas(q: &[Vec<f64>], c: &[f64], a: &[Vec<f64>]) -> (String, Vec<String>) {
    let mut terms = Vec::new();
    for (i, row) in q.iter().enumerate() {
        for (j, &v) in row.iter().enumerate() {
            if v != 0.0 {
                terms.push(format!("{}*x{i}*x{j}", 0.5 * v));
            }
        }
        terms.push(format!("{}*x{i}", c[i]));
    }
    let rows = a
        .iter()
        .map(|row| row.iter().enumerate().map(|(i, v)| format!("{v}*x{i}")).collect::<Vec<_>>().join(" + "))
        .collect();
    (terms.join(" + "), rows)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, .. ProptestConfig::default() })]

    /// Random convex QPs: the result satisfies the KKT conditions, checked here.
    #[test]
    fn random_convex_qps_satisfy_kkt(
        n in 2usize..6,
        m in 0usize..4,
        entries in proptest::collection::vec(-1.0f64..1.0, 80),
    ) {
        let mut it = entries.iter().copied().cycle();
        let b: Vec<Vec<f64>> = (0..n).map(|_| (0..n).map(|_| it.next().unwrap()).collect()).collect();
        // Q = BᵀB + 0.1 I, positive definite.
        let q: Vec<Vec<f64>> = (0..n)
            .map(|i| (0..n).map(|j| (0..n).map(|k| b[k][i] * b[k][j]).sum::<f64>() + if i == j { 0.1 } else { 0.0 }).collect())
            .collect();
        let c: Vec<f64> = (0..n).map(|_| 2.0 * it.next().unwrap()).collect();
        let a: Vec<Vec<f64>> = (0..m).map(|_| (0..n).map(|_| it.next().unwrap()).collect()).collect();
        // Feasible by construction: bounds around A·x̂ for x̂ = 0, variable bounds around 0.
        let (objective, rows) = qp_formulas(&q, &c, &a);
        let names: Vec<String> = (0..n).map(|i| format!("x{i}")).collect();
        let vars: Vec<(&str, f64, f64)> = names.iter().map(|s| (s.as_str(), -1.0, 1.0)).collect();
        let row_specs: Vec<Row<'_>> = rows.iter().enumerate().map(|(j, r)| {
            let w = 0.2 + 0.3 * it.next().unwrap().abs();
            if j % 2 == 0 { Row(-w, r.as_str(), w) } else { Row(-INF, r.as_str(), w) }
        }).collect();
        let mut p = SymbolicNlp::new(&vars, &objective, &row_specs);
        let r = run(&mut p, &vec![0.5; n], &Options::default());
        prop_assert_eq!(&r.status, &Status::Optimal);
        let x = &r.x;
        let ax: Vec<f64> = a.iter().map(|row| row.iter().zip(x).map(|(a, x)| a * x).sum()).collect();
        // Stationarity: Qx + c + Aᵀy − z_l + z_u = 0.
        for i in 0..n {
            let qx: f64 = (0..n).map(|j| q[i][j] * x[j]).sum();
            let aty: f64 = (0..m).map(|j| a[j][i] * r.multipliers.y[j]).sum();
            let res = qx + c[i] + aty - r.multipliers.z_l[i] + r.multipliers.z_u[i];
            prop_assert!(res.abs() < 1e-6, "stationarity {} at {}", res, i);
            // Feasibility and complementarity of the bounds.
            prop_assert!(x[i] >= -1.0 - 1e-7 && x[i] <= 1.0 + 1e-7);
            prop_assert!(r.multipliers.z_l[i] >= 0.0 && r.multipliers.z_u[i] >= 0.0);
            prop_assert!((r.multipliers.z_l[i] * (x[i] + 1.0)).abs() < 1e-6);
            prop_assert!((r.multipliers.z_u[i] * (1.0 - x[i])).abs() < 1e-6);
        }
        for j in 0..m {
            let (lo, hi) = (row_specs[j].0, row_specs[j].2);
            let y = r.multipliers.y[j];
            prop_assert!(ax[j] >= lo - 1e-7 && ax[j] <= hi + 1e-7, "row {} = {} not in [{}, {}]", j, ax[j], lo, hi);
            // y ≤ 0 only at the lower bound, y ≥ 0 only at the upper, 0 in between.
            if y < 0.0 { prop_assert!((y * (ax[j] - lo)).abs() < 1e-7, "y = {} but row {} is off its lower bound", y, j); }
            if y > 0.0 { prop_assert!((y * (ax[j] - hi)).abs() < 1e-7, "y = {} but row {} is off its upper bound", y, j); }
        }
    }
}

/// Started on a maximum of f (∇f = 0 there), the solver must not stop: the second-order
/// test sees the negative curvature and the perturbed restart goes to a minimiser.
#[test]
fn stationary_maximum_is_not_optimal() {
    let mut p = SymbolicNlp::new(&[("x", -INF, INF)], "x^4 - 2*x^2", &[]);
    let r = run(&mut p, &[0.0], &Options::default());
    assert_eq!(r.status, Status::Optimal);
    assert!((r.x[0].abs() - 1.0).abs() < 1e-8 && (r.objective + 1.0).abs() < 1e-12, "{:?}", r);
    // x·y is a saddle at 0; on the line x = y it is x², a minimum.
    let mut p = SymbolicNlp::new(&[("x", -INF, INF), ("y", -INF, INF)], "x*y", &[Row(0.0, "x - y", 0.0)]);
    let r = run(&mut p, &[0.0, 0.0], &Options::default());
    assert_eq!(r.status, Status::Optimal);
    assert!(r.x[0].abs() < 1e-6 && r.x[1].abs() < 1e-6);
    // On x + y = 0 from the stationary point 0: unbounded below (the objective is −x²).
    let mut p = SymbolicNlp::new(&[("x", -INF, INF), ("y", -INF, INF)], "x*y", &[Row(0.0, "x + y", 0.0)]);
    let r = run(&mut p, &[0.0, 0.0], &Options::default());
    assert!(matches!(r.status, Status::Unbounded | Status::Diverging), "{:?}", r);
}

/// The validation problem of the notes (§4.6): min ½∫₀¹(x² + u²), x' = u, x(0) = 1, by
/// trapezoidal collocation on 20 intervals, x(0) a fixed variable. J* = ½·tanh 1; the
/// trapezoidal rule's error at N = 20 is 2.7e-4.
#[test]
fn trapezoidal_lq_matches_its_discretisation_error() {
    let n = 20;
    let h = 1.0 / n as f64;
    let names: Vec<(String, String)> = (0..=n).map(|k| (format!("x{k}"), format!("u{k}"))).collect();
    let mut vars = Vec::new();
    for (k, (x, u)) in names.iter().enumerate() {
        vars.push((x.as_str(), if k == 0 { 1.0 } else { -INF }, if k == 0 { 1.0 } else { INF }));
        vars.push((u.as_str(), -INF, INF));
    }
    let objective = (0..=n)
        .map(|k| {
            let w = if k == 0 || k == n { h / 2.0 } else { h };
            format!("{}*(x{k}^2 + u{k}^2)", 0.5 * w)
        })
        .collect::<Vec<_>>()
        .join(" + ");
    let defects: Vec<String> =
        (0..n).map(|k| format!("x{} - x{k} - {}*(u{k} + u{})", k + 1, h / 2.0, k + 1)).collect();
    let rows: Vec<Row<'_>> = defects.iter().map(|d| Row(0.0, d.as_str(), 0.0)).collect();
    let mut p = SymbolicNlp::new(&vars, &objective, &rows);
    let r = run(&mut p, &vec![0.0; 2 * (n + 1)], &Options::default());
    assert_eq!(r.status, Status::Optimal);
    let j_star = 0.5 * 1f64.tanh();
    let error = r.objective - j_star;
    assert!((error - 2.7e-4).abs() < 0.1e-4, "J − J* = {error:e}");
    // Costates from the defect multipliers: λ(t_{k+½}) ≈ −ν_k (here λ = −u).
    for k in [0, n / 2, n - 1] {
        let t = (k as f64 + 0.5) * h;
        let lambda = (1.0 - t).sinh() / 1f64.cosh();
        assert!(
            (-r.multipliers.y[k] / 1.0 - lambda).abs() < 2e-3,
            "k = {k}: {} vs {lambda}",
            -r.multipliers.y[k]
        );
    }
}

/// The hand-written transcription's derivatives against finite differences, then a solve.
#[test]
fn transcribed_pendulum_solves() {
    let mut p = ocp_shaped::Pendulum { stages: 200, horizon: 5.0, a: 4.0, umax: 0.8 };
    let (n, m) = p.dimensions();
    let x: Vec<f64> = (0..n).map(|i| (0.37 * i as f64).sin()).collect();
    let jp = p.jacobian_pattern();
    let mut jac = vec![0.0; jp.len()];
    p.jacobian(&x, &mut jac);
    let (mut g0, mut g1) = (vec![0.0; m], vec![0.0; m]);
    let eps = 1e-6;
    for (k, &(r, c)) in jp.iter().enumerate().step_by(7) {
        let mut xp = x.clone();
        xp[c] += eps;
        p.constraints(&x, &mut g0);
        p.constraints(&xp, &mut g1);
        assert!(((g1[r] - g0[r]) / eps - jac[k]).abs() < 1e-5, "Jacobian entry ({r}, {c})");
    }
    let start = p.start();
    let r = run(&mut p, &start, &Options::default());
    assert_eq!(r.status, Status::Optimal);
    assert!(r.iterations < 60, "{} iterations", r.iterations);
    assert!(r.x.iter().skip(2).step_by(3).all(|u| u.abs() <= 0.8 + 1e-7));
}

//! The interior-point NLP solver on the Hock–Schittkowski problems (Hock & Schittkowski,
//! *Test Examples for Nonlinear Programming Codes*, 1981) from their standard starts, with
//! the published optima; infeasible and unbounded problems; random convex QPs whose KKT
//! conditions are checked here, independently of the solver's own measure.

#[path = "support/symbolic_nlp.rs"]
mod symbolic_nlp;

use ocp::solver::nlp::{self, Barrier, Options, Report, Start, Status};
use proptest::prelude::*;
use symbolic_nlp::{Row, SymbolicNlp};

const INF: f64 = f64::INFINITY;

fn run(problem: &mut SymbolicNlp, x0: &[f64], options: &Options) -> Report {
    nlp::solve(problem, &Start { x: x0.to_vec(), multipliers: None }, options, &mut ())
        .expect("valid problem")
}

struct Hs {
    name: &'static str,
    vars: Vec<(&'static str, f64, f64)>,
    objective: &'static str,
    rows: Vec<Row<'static>>,
    x0: Vec<f64>,
    x_star: Vec<f64>,
    f_star: f64,
}

fn free(names: &[&'static str]) -> Vec<(&'static str, f64, f64)> {
    names.iter().map(|&n| (n, -INF, INF)).collect()
}

fn hock_schittkowski() -> Vec<Hs> {
    let s7 = 7f64.sqrt();
    vec![
        Hs {
            name: "hs1",
            vars: vec![("x1", -INF, INF), ("x2", -1.5, INF)],
            objective: "100*(x2 - x1^2)^2 + (1 - x1)^2",
            rows: vec![],
            x0: vec![-2.0, 1.0],
            x_star: vec![1.0, 1.0],
            f_star: 0.0,
        },
        Hs {
            name: "hs6",
            vars: free(&["x1", "x2"]),
            objective: "(1 - x1)^2",
            rows: vec![Row(0.0, "10*(x2 - x1^2)", 0.0)],
            x0: vec![-1.2, 1.0],
            x_star: vec![1.0, 1.0],
            f_star: 0.0,
        },
        Hs {
            name: "hs7",
            vars: free(&["x1", "x2"]),
            objective: "log(1 + x1^2) - x2",
            rows: vec![Row(4.0, "(1 + x1^2)^2 + x2^2", 4.0)],
            x0: vec![2.0, 2.0],
            x_star: vec![0.0, 3f64.sqrt()],
            f_star: -(3f64.sqrt()),
        },
        Hs {
            name: "hs11",
            vars: free(&["x1", "x2"]),
            objective: "(x1 - 5)^2 + x2^2 - 25",
            rows: vec![Row(0.0, "x2 - x1^2", INF)],
            x0: vec![4.9, 0.1],
            x_star: vec![1.234772825, 1.524663929],
            f_star: -8.498464223,
        },
        Hs {
            name: "hs12",
            vars: free(&["x1", "x2"]),
            objective: "x1^2/2 + x2^2 - x1*x2 - 7*x1 - 7*x2",
            rows: vec![Row(0.0, "25 - 4*x1^2 - x2^2", INF)],
            x0: vec![0.0, 0.0],
            x_star: vec![2.0, 3.0],
            f_star: -30.0,
        },
        Hs {
            name: "hs14",
            vars: free(&["x1", "x2"]),
            objective: "(x1 - 2)^2 + (x2 - 1)^2",
            rows: vec![Row(0.0, "x1 - 2*x2 + 1", 0.0), Row(0.0, "1 - x1^2/4 - x2^2", INF)],
            x0: vec![2.0, 2.0],
            x_star: vec![(s7 - 1.0) / 2.0, (s7 + 1.0) / 4.0],
            f_star: 9.0 - 23.0 * s7 / 8.0,
        },
        Hs {
            name: "hs15",
            vars: vec![("x1", -INF, 0.5), ("x2", -INF, INF)],
            objective: "100*(x2 - x1^2)^2 + (1 - x1)^2",
            rows: vec![Row(1.0, "x1*x2", INF), Row(0.0, "x1 + x2^2", INF)],
            x0: vec![-2.0, 1.0],
            x_star: vec![0.5, 2.0],
            f_star: 306.5,
        },
        Hs {
            name: "hs21",
            vars: vec![("x1", 2.0, 50.0), ("x2", -50.0, 50.0)],
            objective: "x1^2/100 + x2^2 - 100",
            rows: vec![Row(10.0, "10*x1 - x2", INF)],
            x0: vec![-1.0, -1.0],
            x_star: vec![2.0, 0.0],
            f_star: -99.96,
        },
        Hs {
            name: "hs28",
            vars: free(&["x1", "x2", "x3"]),
            objective: "(x1 + x2)^2 + (x2 + x3)^2",
            rows: vec![Row(1.0, "x1 + 2*x2 + 3*x3", 1.0)],
            x0: vec![-4.0, 1.0, 1.0],
            x_star: vec![0.5, -0.5, 0.5],
            f_star: 0.0,
        },
        Hs {
            name: "hs35",
            vars: vec![("x1", 0.0, INF), ("x2", 0.0, INF), ("x3", 0.0, INF)],
            objective: "9 - 8*x1 - 6*x2 - 4*x3 + 2*x1^2 + 2*x2^2 + x3^2 + 2*x1*x2 + 2*x1*x3",
            rows: vec![Row(-INF, "x1 + x2 + 2*x3", 3.0)],
            x0: vec![0.5, 0.5, 0.5],
            x_star: vec![4.0 / 3.0, 7.0 / 9.0, 4.0 / 9.0],
            f_star: 1.0 / 9.0,
        },
        Hs {
            name: "hs39",
            vars: free(&["x1", "x2", "x3", "x4"]),
            objective: "-x1",
            rows: vec![Row(0.0, "x2 - x1^3 - x3^2", 0.0), Row(0.0, "x1^2 - x2 - x4^2", 0.0)],
            x0: vec![2.0; 4],
            x_star: vec![1.0, 1.0, 0.0, 0.0],
            f_star: -1.0,
        },
        Hs {
            name: "hs43",
            vars: free(&["x1", "x2", "x3", "x4"]),
            objective: "x1^2 + x2^2 + 2*x3^2 + x4^2 - 5*x1 - 5*x2 - 21*x3 + 7*x4",
            rows: vec![
                Row(0.0, "8 - x1^2 - x2^2 - x3^2 - x4^2 - x1 + x2 - x3 + x4", INF),
                Row(0.0, "10 - x1^2 - 2*x2^2 - x3^2 - 2*x4^2 + x1 + x4", INF),
                Row(0.0, "5 - 2*x1^2 - x2^2 - x3^2 - 2*x1 + x2 + x4", INF),
            ],
            x0: vec![0.0; 4],
            x_star: vec![0.0, 1.0, 2.0, -1.0],
            f_star: -44.0,
        },
        Hs {
            name: "hs48",
            vars: free(&["x1", "x2", "x3", "x4", "x5"]),
            objective: "(x1 - 1)^2 + (x2 - x3)^2 + (x4 - x5)^2",
            rows: vec![Row(5.0, "x1 + x2 + x3 + x4 + x5", 5.0), Row(-3.0, "x3 - 2*(x4 + x5)", -3.0)],
            x0: vec![3.0, 5.0, -3.0, 2.0, -2.0],
            x_star: vec![1.0; 5],
            f_star: 0.0,
        },
        Hs {
            name: "hs71",
            vars: vec![("x1", 1.0, 5.0), ("x2", 1.0, 5.0), ("x3", 1.0, 5.0), ("x4", 1.0, 5.0)],
            objective: "x1*x4*(x1 + x2 + x3) + x3",
            rows: vec![Row(25.0, "x1*x2*x3*x4", INF), Row(40.0, "x1^2 + x2^2 + x3^2 + x4^2", 40.0)],
            x0: vec![1.0, 5.0, 5.0, 1.0],
            x_star: vec![1.0, 4.7429994, 3.8211503, 1.3794082],
            f_star: 17.0140173,
        },
        Hs {
            name: "hs100",
            vars: free(&["x1", "x2", "x3", "x4", "x5", "x6", "x7"]),
            objective: "(x1 - 10)^2 + 5*(x2 - 12)^2 + x3^4 + 3*(x4 - 11)^2 + 10*x5^6 + 7*x6^2 + x7^4 - 4*x6*x7 - 10*x6 - 8*x7",
            rows: vec![
                Row(0.0, "127 - 2*x1^2 - 3*x2^4 - x3 - 4*x4^2 - 5*x5", INF),
                Row(0.0, "282 - 7*x1 - 3*x2 - 10*x3^2 - x4 + x5", INF),
                Row(0.0, "196 - 23*x1 - x2^2 - 6*x6^2 + 8*x7", INF),
                Row(0.0, "-4*x1^2 - x2^2 + 3*x1*x2 - 2*x3^2 - 5*x6 + 11*x7", INF),
            ],
            x0: vec![1.0, 2.0, 0.0, 4.0, 0.0, 1.0, 1.0],
            x_star: vec![2.330499, 1.951372, -0.4775414, 4.365726, -0.624487, 1.038131, 1.594227],
            f_star: 680.6300573,
        },
    ]
}

fn check_hs(barrier: Barrier) {
    let options = Options { barrier, ..Options::default() };
    let mut failures = Vec::new();
    for hs in hock_schittkowski() {
        let mut p = SymbolicNlp::new(&hs.vars, hs.objective, &hs.rows);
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

/// HS13: the optimum (1, 0) is a cusp where the constraint qualification fails; IPOPT
/// also ends near it only to a loose tolerance. Here: near the optimum, and never a false
/// `optimal` far from it.
#[test]
fn hs13_degenerate() {
    let mut p = SymbolicNlp::new(
        &[("x1", 0.0, INF), ("x2", 0.0, INF)],
        "(x1 - 2)^2 + x2^2",
        &[Row(0.0, "(1 - x1)^3 - x2", INF)],
    );
    let r = run(&mut p, &[-2.0, -2.0], &Options::default());
    let far = (r.x[0] - 1.0).abs() > 1e-2 || r.x[1].abs() > 1e-2;
    assert!(!(r.status.success() && far), "{} at {:?}", r.status, r.x);
    assert!((r.objective - 1.0).abs() < 2e-2, "{} at {:?}, f = {}", r.status, r.x, r.objective);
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
    let mut p = SymbolicNlp::new(&hs.vars, hs.objective, &hs.rows);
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
    let mut p = SymbolicNlp::new(&hs.vars, hs.objective, &hs.rows);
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

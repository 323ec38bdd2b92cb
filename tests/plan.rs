//! Flatness planning (`ocp plan`) through the real pipeline: the lecture's unicycle in the
//! cubic basis against its closed form, the double integrator reaching the continuous
//! optimum J = 6, the derived maps of a car and a quadrotor, and the statuses that say why a
//! plan is not one (a singular point, another branch, a violated bound).

use ocp::numeric::basis::BasisKind;
use ocp::solve::{Plan, PlanObjective, PlanOptions, PlanStatus, plan_compiled};
use ocp::{Compiled, compile};
use std::path::Path;

fn source(name: &str) -> String {
    std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("examples").join(name)).unwrap()
}

fn compiled(src: &str) -> Compiled {
    let (c, diags) = compile(src);
    c.unwrap_or_else(|| {
        panic!("does not compile: {:?}", diags.iter().map(|d| &d.message).collect::<Vec<_>>())
    })
}

fn plan(src: &str, basis: BasisKind, terms: Option<usize>) -> Plan {
    let opts = PlanOptions { basis, terms, samples: 201, ..Default::default() };
    plan_compiled(&compiled(src), &opts).expect("plans")
}

/// The row of the sample at time t (the samples are uniform).
fn at(p: &Plan, t: f64) -> &[f64] {
    let k = p.t.iter().position(|&s| (s - t).abs() < 1e-12).expect("a sample at t");
    &p.rows[k]
}

/// The test: poly, 4 terms, from (0, 0, 0) at speed 1 to (1, 1, π/2) at speed 1 in
/// T = 2 gives x = t − t²/4, y = t²/4, and at t = 1 θ = π/4, V = 1/√2, ω = 1.
#[test]
fn unicycle_cubic_plan_is_the_closed_form() {
    let given = source("unicycle_flat.ocp");
    // The same problem with the maps derived instead of given.
    let derived: String =
        given.lines().filter(|l| !l.starts_with("flatmap")).map(|l| format!("{l}\n")).collect();
    for src in [given, derived] {
        let p = plan(&src, BasisKind::Poly, Some(4));
        assert_eq!(p.status, PlanStatus::Planned, "{}", p.message);
        assert_eq!(p.objective, PlanObjective::None);
        for (t, row) in p.t.iter().zip(&p.rows) {
            assert!((row[0] - (t - t * t / 4.0)).abs() < 1e-12, "x({t}) = {}", row[0]);
            assert!((row[1] - t * t / 4.0).abs() < 1e-12, "y({t}) = {}", row[1]);
        }
        let mid = at(&p, 1.0);
        assert!((mid[2] - std::f64::consts::FRAC_PI_4).abs() < 1e-12);
        assert!((mid[3] - std::f64::consts::FRAC_1_SQRT_2).abs() < 1e-12);
        assert!((mid[4] - 1.0).abs() < 1e-12);
        assert!(p.reintegration_miss <= 1e-8, "miss {}", p.reintegration_miss);
        assert!(p.boundary_miss < 1e-12);
        // z'' is left free at both ends (ω and V' are not given).
        assert_eq!(p.free_derivatives, ["z1''(0)", "z2''(0)", "z1''(2)", "z2''(2)"]);
        assert!(p.map_check.proved && p.map_check.max_residual < 1e-12);
    }
}

/// The test: x1' = x2, x2' = u, min ∫ u²/2 from (0, 0) to (1, 0) over [0, 1] with
/// more terms than conditions reaches the continuous optimum J = 6 (u = 6 − 12t).
#[test]
fn integrator_chain_reaches_the_continuous_optimum() {
    let src = source("integrator_chain.ocp");
    for (basis, terms) in [(BasisKind::Bezier, 8), (BasisKind::BSpline, 12), (BasisKind::Poly, 6)] {
        let p = plan(&src, basis, Some(terms));
        assert_eq!(p.status, PlanStatus::Planned, "{basis:?}: {}", p.message);
        assert_eq!(p.objective, PlanObjective::Cost);
        let j = p.cost.unwrap();
        assert!((j - 6.0).abs() < 1e-9, "{basis:?}: J = {j}");
        for (t, row) in p.t.iter().zip(&p.rows) {
            assert!((row[2] - (6.0 - 12.0 * t)).abs() < 1e-7, "{basis:?}: u({t}) = {}", row[2]);
        }
    }
    // With exactly as many terms as conditions the cubic is forced: J = 6 still, nothing chosen.
    let p = plan(&src, BasisKind::Poly, Some(4));
    assert_eq!(p.objective, PlanObjective::None);
    assert!((p.cost.unwrap() - 6.0).abs() < 1e-9);
}

/// A non-quadratic cost takes several Newton steps and ends below the smoothest plan's cost.
#[test]
fn a_non_quadratic_cost_is_minimised() {
    let src =
        source("integrator_chain.ocp").replace("minimize integral(0.5*u^2)", "minimize integral(u^4 + x2^2)");
    let p = plan(&src, BasisKind::BSpline, Some(12));
    assert_eq!(p.status, PlanStatus::Planned, "{}", p.message);
    assert!(p.iterations > 2, "{} iterations", p.iterations);
    let smooth_only = src.replace("minimize integral(u^4 + x2^2)", "");
    let s = plan(&smooth_only, BasisKind::BSpline, Some(12));
    // The smoothest plan is the cubic with u = 6 − 12t: ∫ u⁴ + x2² = 1296/5 + 6/5.
    let cubic = 1296.0 / 5.0 + 1.2;
    assert!(s.cost.is_none());
    assert!(p.cost.unwrap() < cubic - 1.0, "J = {} vs the cubic's {cubic}", p.cost.unwrap());
}

#[test]
fn car_and_quadrotor_plan_with_derived_maps() {
    let car = plan(&source("kinematic_car.ocp"), BasisKind::BSpline, None);
    assert_eq!(car.status, PlanStatus::Planned, "{}", car.message);
    assert!(car.reintegration_miss < 1e-8, "car miss {}", car.reintegration_miss);
    let last = car.rows.last().unwrap();
    assert!((last[0] - 10.0).abs() < 1e-9 && (last[1] - 3.0).abs() < 1e-9 && last[2].abs() < 1e-9);
    let quad = plan(&source("planar_quadrotor.ocp"), BasisKind::Bezier, None);
    assert_eq!(quad.status, PlanStatus::Planned, "{}", quad.message);
    assert!(quad.reintegration_miss < 1e-7, "quadrotor miss {}", quad.reintegration_miss);
    // Hover at both ends: T = m g.
    let (t0, tf) = (&quad.rows[0], quad.rows.last().unwrap());
    assert!((t0[6] - 0.5 * 9.81).abs() < 1e-9 && (tf[6] - 0.5 * 9.81).abs() < 1e-9);
}

/// Rest to rest, the unicycle's heading is undefined at the ends: the plan says so.
#[test]
fn rest_to_rest_unicycle_reports_the_singular_point() {
    let src = source("unicycle_flat.ocp").replace("V(0) = 1, V(2) = 1", "V(0) = 0, V(2) = 0");
    let p = plan(&src, BasisKind::Bezier, None);
    assert_eq!(p.status, PlanStatus::Singular);
    assert!(p.message.contains("theta") && p.message.contains("t = 0"), "{}", p.message);
}

/// Driving backwards is the other branch of the given maps (V = +√…): the ends disagree.
#[test]
fn boundary_values_on_another_branch_are_reported() {
    let src = source("unicycle_flat.ocp").replace("V(0) = 1, V(2) = 1", "V(0) = -1, V(2) = -1");
    let p = plan(&src, BasisKind::Poly, Some(4));
    assert_eq!(p.status, PlanStatus::BoundaryMismatch, "{}", p.message);
}

/// A bound the boundary values leave no room for is violated; with free coefficients the
/// NLP imposes it at the samples.
#[test]
fn bounds_are_imposed_where_coefficients_are_free() {
    let src = source("unicycle_flat.ocp").replace("control V, om", "control V in [0.9, 2], om");
    let p = plan(&src, BasisKind::Poly, Some(4));
    assert_eq!(p.status, PlanStatus::ConstraintsViolated, "{}", p.message);
    assert!(p.message.contains('V'), "{}", p.message);
    let p = plan(&src, BasisKind::Bezier, Some(10));
    assert_eq!(p.status, PlanStatus::Planned, "{}", p.message);
    let vmin = p.rows.iter().map(|r| r[3]).fold(f64::INFINITY, f64::min);
    assert!(vmin >= 0.9 - 1e-6, "V dips to {vmin}");
    assert!(p.message.contains("imposed"), "{}", p.message);
    // A state constraint with a cost: x2 ≤ 1.2 on the double integrator costs more than 6.
    let chain = source("integrator_chain.ocp")
        .replace("minimize integral(0.5*u^2)", "minimize integral(0.5*u^2)\nsubject to x2 <= 1.2");
    let p = plan(&chain, BasisKind::BSpline, Some(20));
    assert_eq!(p.status, PlanStatus::Planned, "{}", p.message);
    let vmax = p.rows.iter().map(|r| r[1]).fold(f64::NEG_INFINITY, f64::max);
    assert!(vmax <= 1.2 + 1e-6, "x2 reaches {vmax}");
    let j = p.cost.unwrap();
    assert!(j > 6.5 && j < 8.0, "J = {j}");
}

#[test]
fn plans_that_cannot_be_set_up_say_why() {
    let opts = |terms| PlanOptions { basis: BasisKind::Poly, terms: Some(terms), ..Default::default() };
    let uni = compiled(&source("unicycle_flat.ocp"));
    let e = plan_compiled(&uni, &opts(3)).unwrap_err().to_string();
    assert!(e.contains("--terms 4"), "{e}");
    let free_tf = source("integrator_chain.ocp").replace("[0, 1]", "[0, T]").replace("(1) =", "(T) =");
    let e = plan_compiled(&compiled(&free_tf), &opts(6)).unwrap_err().to_string();
    assert!(e.contains("fixed horizon"), "{e}");
    let no_heading = source("unicycle_flat.ocp").replace(", theta(2) = pi/2", "");
    let e = plan_compiled(&compiled(&no_heading), &opts(6)).unwrap_err().to_string();
    assert!(e.contains("theta(2) = …"), "{e}");
    let not_flat = compiled(&source("pendulum.ocp"));
    let e = plan_compiled(&not_flat, &opts(6)).unwrap_err().to_string();
    assert!(e.contains("no flat outputs"), "{e}");
}

/// python-control's examples/kincar-flatsys.py (wheelbase 3, 10 m/s, a 4 m lane change over
/// 100 m in 10 s, poly basis of 6 terms): the published plan is x = 10t and the quintic
/// y = −2 + 4(10s³ − 15s⁴ + 6s⁵), s = t/10.
#[test]
fn python_control_lane_change_is_reproduced() {
    let src = "constant L = 3
time t in [0, 10]
state x, y, theta
control v, phi
x' = v*cos(theta)
y' = v*sin(theta)
theta' = v/L*tan(phi)
flat z1 = x, z2 = y
x(0) = 0, y(0) = -2, theta(0) = 0, v(0) = 10, phi(0) = 0
x(10) = 100, y(10) = 2, theta(10) = 0, v(10) = 10, phi(10) = 0
";
    let p = plan(src, BasisKind::Poly, Some(6));
    assert_eq!(p.status, PlanStatus::Planned, "{}", p.message);
    for (t, row) in p.t.iter().zip(&p.rows) {
        let s = t / 10.0;
        let y = -2.0 + 4.0 * (10.0 * s.powi(3) - 15.0 * s.powi(4) + 6.0 * s.powi(5));
        assert!((row[0] - 10.0 * t).abs() < 1e-9, "x({t}) = {}", row[0]);
        assert!((row[1] - y).abs() < 1e-9, "y({t}) = {} vs {y}", row[1]);
    }
    assert!(p.reintegration_miss < 1e-7, "miss {}", p.reintegration_miss);
}

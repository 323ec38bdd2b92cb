//! The interior-point NLP solver (`cargo bench --bench nlp`): the Hock–Schittkowski set,
//! and a transcribed optimal control problem as the number of stages grows (ten
//! iterations, so the time per iteration is a tenth), with each KKT solver.

#[path = "../tests/support/hock_schittkowski.rs"]
mod hock_schittkowski;
#[path = "../tests/support/ocp_shaped.rs"]
mod ocp_shaped;
#[path = "../tests/support/symbolic_nlp.rs"]
mod symbolic_nlp;

use ocp::solver::nlp::{self, KktSolver, Options, Start};

fn main() {
    divan::main();
}

const HS: &[&str] = &[
    "hs1", "hs6", "hs7", "hs11", "hs12", "hs14", "hs15", "hs21", "hs28", "hs35", "hs39", "hs43", "hs48",
    "hs71", "hs100",
];

#[divan::bench(args = HS, sample_count = 50)]
fn hock_schittkowski(bencher: divan::Bencher, name: &str) {
    let hs = hock_schittkowski::hock_schittkowski().into_iter().find(|h| h.name == name).unwrap();
    let mut p = hs.problem();
    let start = Start { x: hs.x0.clone(), multipliers: None };
    let options = Options::default();
    // What is timed is a correct solve.
    let r = nlp::solve(&mut p, &start, &options, &mut ()).unwrap();
    let dx = r.x.iter().zip(&hs.x_star).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
    let df = (r.objective - hs.f_star).abs() / hs.f_star.abs().max(1.0);
    assert!(r.status.success() && dx < 1e-6 && df < 1e-6, "{name}: {r:?}");
    bencher.bench_local(|| nlp::solve(&mut p, &start, &options, &mut ()).unwrap().objective);
}

fn ten_iterations(bencher: divan::Bencher, stages: usize, kkt: impl Fn() -> Box<dyn KktSolver>) {
    let mut p = ocp_shaped::Pendulum { stages, horizon: 5.0, a: 4.0, umax: 0.8 };
    let start = Start { x: p.start(), multipliers: None };
    let options = Options { max_iter: 10, ..Options::default() };
    bencher.bench_local(|| {
        nlp::solve_with(&mut p, &start, &options, kkt().as_mut(), &mut ()).unwrap().objective
    });
}

#[divan::bench(args = [1_000, 10_000, 100_000], sample_count = 5)]
fn pendulum_sparse_ldlt(bencher: divan::Bencher, stages: usize) {
    ten_iterations(bencher, stages, || Box::new(nlp::SparseLdlt::default()));
}

#[divan::bench(args = [1_000, 10_000, 100_000], sample_count = 5)]
fn pendulum_up_looking_ldlt(bencher: divan::Bencher, stages: usize) {
    ten_iterations(bencher, stages, || Box::new(nlp::UpLookingLdlt::new()));
}

#[divan::bench(args = [1_000, 10_000, 100_000], sample_count = 5)]
fn pendulum_banded_ldlt(bencher: divan::Bencher, stages: usize) {
    ten_iterations(bencher, stages, || Box::new(nlp::BandedLdlt::new()));
}

/// A whole solve to tol 1e-8 (12–16 iterations), as bench/compare_ipopt.py times IPOPT.
#[divan::bench(args = [1_000, 10_000], sample_count = 5)]
fn pendulum_solve(bencher: divan::Bencher, stages: usize) {
    let mut p = ocp_shaped::Pendulum { stages, horizon: 5.0, a: 4.0, umax: 0.8 };
    let start = Start { x: p.start(), multipliers: None };
    let options = Options::default();
    let r = nlp::solve_with(&mut p, &start, &options, &mut nlp::BandedLdlt::new(), &mut ()).unwrap();
    assert!(r.status.success());
    bencher.bench_local(|| {
        nlp::solve_with(&mut p, &start, &options, &mut nlp::BandedLdlt::new(), &mut ()).unwrap().objective
    });
}

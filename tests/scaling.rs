//! Cost grows with the input, not faster: each case builds its input at two sizes and
//! asserts the growth of a count (arena nodes, tape length, output bytes, diagnostics).
//! Times are in `cargo bench --bench scaling`; no test here measures one.

#[path = "support/scaling.rs"]
mod inputs;

use ocp::model::Problem;
use ocp::numeric::Tape;
use ocp::output::{self, Format};
use ocp::pipeline::{self, Compiled};
use rustc_hash::FxHashMap;

/// `big / small` for a size ratio `k` stays within `k · slack`.
fn assert_linear(what: &str, small: usize, big: usize, k: f64, slack: f64) {
    let ratio = big as f64 / small.max(1) as f64;
    assert!(ratio <= k * slack, "{what}: {small} → {big} (×{ratio:.2}) for ×{k} the input");
}

#[test]
fn check_is_linear_in_the_number_of_states() {
    let nodes = |n: usize| {
        let src = inputs::integrators(n);
        let (checked, diags) = pipeline::check(&src);
        assert!(diags.is_empty(), "{diags:?}");
        let (mut arena, problem) = checked.expect("checks");
        let Problem::Ocp(p) = problem else { panic!("an optimal control problem") };
        assert!(ocp::derive::indirect_diagnostics(&p, &mut arena).is_empty());
        (arena.len(), arena.derivatives_taken())
    };
    let ((nodes1, diffs1), (nodes4, diffs4)) = (nodes(1000), nodes(4000));
    assert_linear("arena nodes", nodes1, nodes4, 4.0, 1.2);
    assert_linear("derivatives taken", diffs1, diffs4, 4.0, 1.2);
    assert!(pipeline::diagnostics(&inputs::integrators(5000)).is_empty());
}

/// The BVP's right-hand side with its Jacobian, as the solver compiles it.
fn rhs_tape_length(src: &str) -> usize {
    let (c, diags) = pipeline::compile(src);
    assert!(diags.is_empty(), "{diags:?}");
    let Some(Compiled::Ocp(c)) = c else { panic!("an optimal control problem") };
    let d = c.indirect.as_ref().expect("indirect derivation");
    let b = &d.bvp;
    let mut inputs = vec![b.time];
    inputs.extend(&b.unknowns);
    inputs.extend(&b.params);
    let consts: FxHashMap<_, _> = b.constants.iter().copied().collect();
    let mut outs = b.rhs.clone();
    outs.extend(b.jacobians.rhs_z.dense());
    Tape::compile(&c.arena, &inputs, &consts, &outs).expect("tape").n_registers()
}

#[test]
fn a_long_product_gives_a_near_linear_tape() {
    // The product rule by halves: n log n operands.
    assert_linear(
        "tape length",
        rhs_tape_length(&inputs::product(100)),
        rhs_tape_length(&inputs::product(400)),
        4.0,
        1.6,
    );
}

#[test]
fn the_chain_lq_jacobian_has_linear_non_zeros() {
    let nnz = |n: usize| {
        let (c, _) = pipeline::compile(&inputs::chain(n));
        let Some(Compiled::Ocp(c)) = c else { panic!("an optimal control problem") };
        c.indirect.as_ref().expect("indirect").bvp.jacobians.rhs_z.non_zeros()
    };
    assert_linear("Jacobian non-zeros", nnz(50), nnz(200), 4.0, 1.1);
}

/// The indirect solver keeps a chain's Newton matrix by its structural non-zeros: the values
/// stored grow with the number of lags (×4 lags, ×4 values), not with its square, at
/// tolerances that pick either collocation order.
#[test]
fn the_chain_lq_newton_matrix_is_stored_by_its_non_zeros() {
    let stored = |n: usize, tol: f64| {
        let Some(Compiled::Ocp(c)) = pipeline::compile(&inputs::chain(n)).0 else { panic!("an ocp") };
        let mut opts = ocp::SolveOptions::default();
        opts.set_tol(tol).unwrap();
        opts.set_method(ocp::Method::Indirect);
        let s = ocp::solve::solve_ocp(&c, &opts, &mut ()).expect("solves");
        assert!(s.succeeded(), "{n} lags: {}", s.status.name());
        let ocp::solve::SolverRun::Collocation(r) = &s.report else { panic!("a collocation run") };
        assert_eq!(r.newton_matrix.form, "structural", "{n} lags");
        r.newton_matrix.stored_values / r.solution.nodes()
    };
    for tol in [1e-4, 1e-8] {
        assert_linear(
            &format!("Newton matrix values per node at tol {tol:e}"),
            stored(30, tol),
            stored(120, tol),
            4.0,
            1.1,
        );
    }
}

/// 30 lags: 60 BVP unknowns per node, a Jacobian sparse enough for the collocation solver to
/// factor its non-zeros by sparse LU instead of the band. The indirect cost agrees with the
/// direct method's (a different transcription and solver) to 1e-7.
#[test]
fn the_chain_lq_solves_the_same_by_both_methods() {
    let Some(Compiled::Ocp(c)) = pipeline::compile(&inputs::chain(30)).0 else { panic!("an ocp") };
    let cost = |method: ocp::Method| {
        let mut opts = ocp::SolveOptions::default();
        opts.set_tol(1e-8).unwrap();
        opts.set_method(method);
        let s = ocp::solve::solve_ocp(&c, &opts, &mut ()).expect("solves");
        assert!(s.succeeded(), "{method:?}: {}", s.status.name());
        s.cost
    };
    let (indirect, direct) = (cost(ocp::Method::Indirect), cost(ocp::Method::Direct));
    assert!((indirect - direct).abs() < 1e-7 * indirect, "{indirect} vs {direct}");
}

/// A control that `dH/du = 0` does not give explicitly stays an algebraic unknown, eliminated
/// at every evaluation; its rows and columns join the sparse Jacobian's pattern. 30 lags
/// with `x0' = u + 0.1 sin(u)` and `u⁴` in the cost: the structural form, and the cost of the
/// direct method to 1e-8.
#[test]
fn an_algebraic_control_keeps_the_chain_sparse() {
    let src = inputs::chain(30)
        .replace("x0' = u\n", "x0' = u + 0.1*sin(u)\n")
        .replace("integral(u^2", "integral(u^4 + u^2");
    let Some(Compiled::Ocp(c)) = pipeline::compile(&src).0 else { panic!("an ocp") };
    let solve = |method: ocp::Method| {
        let mut opts = ocp::SolveOptions::default();
        opts.set_tol(1e-7).unwrap();
        opts.set_method(method);
        let s = ocp::solve::solve_ocp(&c, &opts, &mut ()).expect("solves");
        assert!(s.succeeded(), "{method:?}: {}", s.status.name());
        s
    };
    let (indirect, direct) = (solve(ocp::Method::Indirect), solve(ocp::Method::Direct));
    let ocp::solve::SolverRun::Collocation(r) = &indirect.report else { panic!("a collocation run") };
    assert_eq!(r.newton_matrix.form, "structural");
    assert!((indirect.cost - direct.cost).abs() < 1e-8 * direct.cost, "{} vs {}", indirect.cost, direct.cost);
}

fn emitted(src: &str, format: Format) -> usize {
    let (c, diags) = pipeline::compile(src);
    assert!(diags.is_empty(), "{diags:?}");
    let c = c.expect("compiles");
    match format {
        Format::Latex => output::latex(&c).len(),
        Format::Json => output::json(&c).len(),
        Format::Text => output::text(&c).len(),
    }
}

#[test]
fn latex_of_a_power_tower_grows_with_its_tree() {
    // The derivative of an n-level tower holds the levels above each one: written as a tree
    // (LaTeX names nothing) it is O(n²) bytes; printing it took time exponential in n.
    let (a, b) = (emitted(&inputs::tower(12), Format::Latex), emitted(&inputs::tower(24), Format::Latex));
    assert_linear("LaTeX bytes", a, b, 4.0, 1.0);
}

#[test]
fn json_names_shared_subexpressions_once() {
    // Each `let` uses the previous one twice: as trees the Jacobians double per level.
    let (a, b) = (emitted(&inputs::lets(8), Format::Json), emitted(&inputs::lets(16), Format::Json));
    assert_linear("JSON bytes", a, b, 2.0, 1.2);
    assert!(b < 40_000, "{b} bytes");
    // The text and LaTeX forms name only what would repeat long expressions.
    for f in [Format::Text, Format::Latex] {
        let (a, b) = (emitted(&inputs::lets(8), f), emitted(&inputs::lets(16), f));
        assert_linear("text or LaTeX bytes", a, b, 2.0, 1.2);
    }
    let (c, _) = pipeline::compile(&inputs::lets(8));
    assert!(output::text(&c.expect("compiles")).contains("Shared subexpressions"));
}

#[test]
fn only_real_nesting_is_bounded() {
    for src in [inputs::long_sum(2001), inputs::long_sum(50_000), inputs::squares(65)] {
        let (_, diags) = pipeline::check(&src);
        assert!(diags.is_empty(), "{:?}", diags.first());
    }
    let nodes = |n: usize| pipeline::check(&inputs::long_sum(n)).0.expect("checks").0.len();
    assert_linear("arena nodes of a sum", nodes(5000), nodes(50_000), 10.0, 1.1);
}

fn rendered(src: &str) -> (usize, usize) {
    let diags = pipeline::diagnostics(src);
    (diags.len(), ocp::diagnostic::render(&diags, "f.ocp", src).len())
}

#[test]
fn diagnostics_are_bounded_in_count_and_width() {
    // 100 and 1000 copies of one error: the first 20 shown either way.
    let (n1, bytes1) = rendered(&inputs::repeated_errors(100));
    let (n2, bytes2) = rendered(&inputs::repeated_errors(1000));
    assert_eq!((n1, n2), (100, 1000));
    assert_linear("rendered bytes", bytes1, bytes2, 1.0, 1.05);
    // A long line and a long name are cut around the span.
    let (_, short) = rendered(&inputs::long_line(1_000));
    let (_, long) = rendered(&inputs::long_line(100_000));
    assert_linear("rendered bytes of a long line", short, long, 1.0, 1.2);
    let (_, short) = rendered(&inputs::long_names(1_000));
    let (_, long) = rendered(&inputs::long_names(100_000));
    assert_linear("rendered bytes of a long name", short, long, 1.0, 1.2);
}

#[test]
fn boundary_times_are_compared_relative_to_the_interval() {
    let src =
        "time t in [0, 1e-12]\nstate x\ncontrol u\nx' = u\nminimize integral(u^2)\nx(0) = 0, x(1e-12) = 1\n";
    let (checked, diags) = pipeline::check(src);
    assert!(diags.is_empty(), "{diags:?}");
    let Some((_, Problem::Ocp(p))) = checked else { panic!("an optimal control problem") };
    assert!(p.final_fixed[0].is_some() && p.initial[0].is_some());
}

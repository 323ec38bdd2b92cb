//! Parse + check + derive (with all BVP Jacobians) for the bundled examples.
//! Run with `cargo bench --bench derive`. Goal: pendulum ≤ 1 ms in release.

fn main() {
    divan::main();
}

const EXAMPLES: [&str; 4] = ["pendulum", "double_integrator", "two_controls", "circle"];

fn source(name: &str) -> String {
    std::fs::read_to_string(format!("{}/examples/{name}.ocp", env!("CARGO_MANIFEST_DIR"))).unwrap()
}

#[divan::bench(args = EXAMPLES)]
fn compile(bencher: divan::Bencher, name: &str) {
    let src = source(name);
    bencher.bench(|| {
        let (c, _) = ocp::compile(divan::black_box(&src));
        assert!(c.is_some());
        c
    });
}

#[divan::bench(args = EXAMPLES)]
fn parse_only(bencher: divan::Bencher, name: &str) {
    let src = source(name);
    bencher.bench(|| ocp::syntax::parse_file(divan::black_box(&src)).is_ok());
}

#[divan::bench(args = ["pendulum"])]
fn compile_and_print_text(bencher: divan::Bencher, name: &str) {
    let src = source(name);
    bencher.bench(|| {
        let (c, _) = ocp::compile(divan::black_box(&src));
        c.map(|c| ocp::output::text(&c).len())
    });
}

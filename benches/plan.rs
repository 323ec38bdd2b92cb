//! Flatness planning times (`cargo bench --bench plan`): the unicycle (3.36) with 10 terms
//! per flat output and a 1,000-point trajectory, the maps' numeric check at 1,000 points
//! included (target: under 1 ms), in each basis; the check alone.

use ocp::Compiled;
use ocp::numeric::basis::BasisKind;
use ocp::numeric::flat::MapIdentities;
use ocp::solve::{PlanOptions, plan_compiled};

fn main() {
    divan::main();
}

fn unicycle() -> Compiled {
    let src = std::fs::read_to_string(format!("{}/examples/unicycle_flat.ocp", env!("CARGO_MANIFEST_DIR")))
        .unwrap();
    ocp::compile(&src).0.unwrap()
}

#[divan::bench(args = ["poly", "bezier", "bspline"], sample_count = 50)]
fn unicycle_10_terms_1000_points(bencher: divan::Bencher, basis: &str) {
    let c = unicycle();
    let Compiled::Flat(f) = &c else { panic!("a flat system") };
    let opts =
        PlanOptions { basis: BasisKind::parse(basis).unwrap(), terms: Some(10), samples: 1000, degree: None };
    bencher.bench(|| {
        let ids = MapIdentities::new(&f.arena, &f.flatness.derivation, f.problem.time).unwrap();
        let check = ids.check((0.0, 2.0), 1000, 1);
        let p = plan_compiled(&c, &opts).unwrap();
        assert!(p.succeeded() && check.failure.is_none());
        p.rows.len()
    });
}

#[divan::bench(sample_count = 50)]
fn unicycle_map_check_1000_points(bencher: divan::Bencher) {
    let c = unicycle();
    let Compiled::Flat(f) = &c else { panic!("a flat system") };
    let ids = MapIdentities::new(&f.arena, &f.flatness.derivation, f.problem.time).unwrap();
    bencher.bench(|| ids.check((0.0, 2.0), 1000, 1).samples);
}

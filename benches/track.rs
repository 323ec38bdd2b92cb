//! Tracking times (`cargo bench --bench track`): the lecture pendulum's TVLQR design (the
//! Riccati equation backward over the nominal) plus one tracking run under model mismatch,
//! with the open-loop run it is compared with (target: well under 10 ms); the nominal is
//! solved once, outside the timing.

use ocp::solve::{SimulateOptions, TrackMode, solve_nominal, track_nominal};
use ocp::{Compiled, CompiledOcp};

fn main() {
    divan::main();
}

fn pendulum() -> CompiledOcp {
    let src =
        std::fs::read_to_string(format!("{}/examples/pendulum.ocp", env!("CARGO_MANIFEST_DIR"))).unwrap();
    match ocp::compile(&src).0 {
        Some(Compiled::Ocp(c)) => c,
        _ => panic!("not an optimal control problem"),
    }
}

#[divan::bench(args = ["lqr", "open-loop"], sample_count = 20)]
fn pendulum_design_and_run(bencher: divan::Bencher, mode: &str) {
    let c = pendulum();
    let opts = SimulateOptions {
        plant: vec![("m".into(), 2.6), ("c".into(), 0.05)],
        track: Some(TrackMode::parse(mode).unwrap()),
        trajectories: false,
        ..Default::default()
    };
    let nominal = solve_nominal(&c, &opts).unwrap();
    bencher.bench(|| track_nominal(&c, &nominal, &opts, &|_, _| {}).unwrap().runs.len());
}

#[divan::bench(sample_count = 20)]
fn pendulum_nominal_solve(bencher: divan::Bencher) {
    let c = pendulum();
    let opts = SimulateOptions::default();
    bencher.bench(|| solve_nominal(&c, &opts).unwrap().cost);
}

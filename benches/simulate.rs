//! Closed-loop simulation times (`cargo bench --bench simulate`): the 1,000-run Monte
//! Carlo of the polar unicycle over [0, 20] at rtol 1e-8, atol 1e-10 (target: under 1 s on
//! 2 cores), and one run.

use ocp::solve::{SimulateOptions, simulate};
use ocp::{Compiled, CompiledClosedLoop};

fn main() {
    divan::main();
}

fn unicycle() -> CompiledClosedLoop {
    let src = std::fs::read_to_string(format!("{}/examples/unicycle_polar.ocp", env!("CARGO_MANIFEST_DIR")))
        .unwrap();
    match ocp::compile(&src).0 {
        Some(Compiled::ClosedLoop(c)) => c,
        _ => panic!("not a closed loop"),
    }
}

#[divan::bench(args = [1, 1000], sample_count = 10)]
fn polar_unicycle_runs(bencher: divan::Bencher, runs: usize) {
    let c = unicycle();
    // The whole interval (no stop at the equilibrium), no Lyapunov samples, every step kept.
    let opts = SimulateOptions {
        random: runs,
        seed: 1,
        goal_tol: 1e-300,
        lyapunov_samples: 0,
        samples: 0,
        ..Default::default()
    };
    bencher.bench(|| simulate(&c, &opts).unwrap().runs.len());
}

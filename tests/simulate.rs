//! `ocp simulate` through the real pipeline: the lecture's parking law (3.41–3.42), its
//! printed variant, removable singularities, singular and bad runs.

use ocp::solve::{RunStatus, SimulateOptions, Simulation, SimulationStatus, simulate};
use ocp::{Compiled, CompiledClosedLoop, compile};
use std::path::Path;

fn closed_loop(src: &str) -> CompiledClosedLoop {
    match compile(src).0 {
        Some(Compiled::ClosedLoop(c)) => c,
        _ => panic!("not a closed-loop system"),
    }
}

fn example(name: &str) -> String {
    std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("examples").join(name)).unwrap()
}

fn run(src: &str, opts: &SimulateOptions) -> Simulation {
    simulate(&closed_loop(src), opts).expect("simulates")
}

/// The test: from several initial conditions the polar unicycle is at the goal
/// (ρ, α, δ below 1e-4) by t = 20 with k1 = 1, k2 = 3, k3 = 2, and V' = −k1ρ²cos²α − k2α²
/// is proved and certified.
#[test]
fn polar_unicycle_parks_from_several_starts() {
    let opts = SimulateOptions {
        from: vec![
            vec![("rho".into(), 2.0), ("alpha".into(), -1.0), ("delta".into(), 1.0)],
            vec![("rho".into(), 0.5), ("alpha".into(), 3.0), ("delta".into(), -2.0)],
            // Aligned: α = 0 exactly, where the law's sin(α)/α is evaluated by its limit.
            vec![("rho".into(), 1.0), ("alpha".into(), 0.0), ("delta".into(), 0.5)],
        ],
        random: 20,
        seed: 7,
        ..Default::default()
    };
    let s = run(&example("unicycle_polar.ocp"), &opts);
    assert_eq!(s.status, SimulationStatus::Simulated);
    assert_eq!(s.runs.len(), 23);
    for r in &s.runs {
        assert_eq!(r.status, RunStatus::Equilibrium, "{:?}: {}", r.from, r.message);
        assert!(r.final_time <= 20.0);
        assert!(r.final_state.iter().all(|v| v.abs() < 1e-4), "{:?}", r.final_state);
        assert_eq!(r.lyapunov_decreasing, Some(true));
        assert!(r.rows.iter().flatten().all(|v| v.is_finite()));
    }
    let l = s.lyapunov.unwrap();
    assert_eq!(l.derivative, "-k1*rho^2*cos(alpha)^2 - k2*alpha^2");
    assert!(l.proved && l.certified && l.positive);
    assert!(l.max_derivative <= 1e-9);
}

/// The law exactly as printed in 3.42, `V = k1*cos(alpha)` (without ρ): neither proved nor
/// certified, and the point where V' > 0 is reported.
#[test]
fn lecture_printed_law_is_not_certified() {
    let src =
        example("unicycle_polar.ocp").replace("feedback V = k1*rho*cos(alpha)", "feedback V = k1*cos(alpha)");
    let s = run(&src, &SimulateOptions::default());
    assert_eq!(s.status, SimulationStatus::LyapunovNotCertified);
    let l = s.lyapunov.unwrap();
    assert!(!l.proved && !l.certified);
    assert!(l.max_derivative > 0.0);
    // V' at the reported point, by hand (k1 = 1, k2 = 3, k3 = 2):
    // V' = −ρcos²α − 3α² + (1/ρ − 1)·sinα·cosα·(α + 2δ).
    let [rho, a, d] = l.worst_point[..] else { panic!() };
    let by_hand =
        -rho * a.cos().powi(2) - 3.0 * a * a + (1.0 / rho - 1.0) * a.sin() * a.cos() * (a + 2.0 * d);
    assert!(
        (by_hand - l.max_derivative).abs() <= 1e-9 * by_hand.abs().max(1.0),
        "{by_hand} vs {}",
        l.max_derivative
    );
}

/// The same law over Cartesian states with `let`: the symbolic proof does not go through
/// (atan2 and sqrt), the sampled check does, and the car parks.
#[test]
fn cartesian_unicycle_parks() {
    let s = run(&example("unicycle_cartesian.ocp"), &SimulateOptions::default());
    assert_eq!(s.status, SimulationStatus::Simulated);
    let r = &s.runs[0];
    assert!(r.final_state.iter().all(|v| v.abs() < 1e-4), "{:?}", r.final_state);
    let l = s.lyapunov.unwrap();
    assert!(!l.proved && l.certified);
}

#[test]
fn damped_pendulum_energy_is_proved() {
    let s = run(&example("damped_pendulum.ocp"), &SimulateOptions::default());
    assert_eq!(s.status, SimulationStatus::Simulated);
    let l = s.lyapunov.unwrap();
    assert_eq!(l.derivative, "-c*omega^2");
    assert!(l.proved && l.certified);
}

/// A division by a state that reaches 0 is a singular run, named, never NaN rows.
#[test]
fn a_division_by_a_vanishing_state_is_singular() {
    let s = run(
        "time t in [0, 2]\nstate x\ncontrol u\nx' = u/x\nfeedback u = -1\nx(0) = 1\n",
        &SimulateOptions::default(),
    );
    assert_eq!(s.status, SimulationStatus::RunFailed);
    let r = &s.runs[0];
    assert_eq!(r.status, RunStatus::Singular, "{}", r.message);
    assert!(r.message.contains("`x`"), "{}", r.message);
    assert!((r.final_time - 0.5).abs() < 1e-6, "x = sqrt(1 − 2t) reaches 0 at t = 1/2");
    assert!(r.rows.iter().flatten().all(|v| v.is_finite()));
}

#[test]
fn a_from_name_that_is_not_a_state_is_refused() {
    let opts = SimulateOptions { from: vec![vec![("x".into(), 1.0)]], ..Default::default() };
    let e = simulate(&closed_loop(&example("unicycle_polar.ocp")), &opts).unwrap_err();
    assert!(e.to_string().contains("`x` is not a state"), "{e}");
}

/// An exponentially stable linear loop, x' = −2x: the closed form at t = 1.
#[test]
fn linear_loop_matches_its_closed_form() {
    let opts = SimulateOptions { goal_tol: 1e-300, ..Default::default() };
    let s = run("time t in [0, 1]\nstate x\ncontrol u\nx' = u\nfeedback u = -2*x\nx(0) = 1\n", &opts);
    let r = &s.runs[0];
    assert_eq!(r.status, RunStatus::Ended);
    assert!((r.final_state[0] - (-2.0f64).exp()).abs() < 1e-7, "{}", r.final_state[0]);
}

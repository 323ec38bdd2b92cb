//! Tracking (`ocp simulate` on an optimal control problem) through the real pipeline: the
//! lecture pendulum under TVLQR with model mismatch and noise, TVLQR against the analytic
//! Riccati solution, and a hand-written `nominal(...)` law against its error dynamics.

use ocp::solve::{SimulateOptions, Simulation, SimulationStatus, TrackMode, track_with};
use ocp::{Compiled, CompiledOcp, compile};
use std::path::Path;

fn example(name: &str) -> CompiledOcp {
    let src =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("examples").join(name)).unwrap();
    match compile(&src).0 {
        Some(Compiled::Ocp(c)) => c,
        _ => panic!("not an optimal control problem"),
    }
}

fn track(name: &str, opts: &SimulateOptions) -> Simulation {
    track_with(&example(name), opts, &|_, _| {}).expect("tracks")
}

/// The largest final-state error over the runs, tracked and open loop.
fn final_errors(s: &Simulation) -> (f64, f64) {
    let tracked = s.runs.iter().map(|r| r.tracking.unwrap().final_error).fold(0.0, f64::max);
    let open = s
        .runs
        .iter()
        .map(|r| r.open_loop.as_ref().unwrap().tracking.unwrap().final_error)
        .fold(0.0, f64::max);
    (tracked, open)
}

/// The test: under `--plant "m=2.6, c=0.05"` TVLQR ends at most a tenth as far from
/// the nominal as the open loop, and so under `--noise 0.05 --seed 1`.
#[test]
fn pendulum_tvlqr_beats_the_open_loop_under_mismatch_and_noise() {
    let mismatch =
        SimulateOptions { plant: vec![("m".into(), 2.6), ("c".into(), 0.05)], ..Default::default() };
    let s = track("pendulum.ocp", &mismatch);
    assert_eq!(s.status, SimulationStatus::Tracked);
    let t = s.tracking.as_ref().unwrap();
    assert_eq!(t.mode, TrackMode::Lqr);
    assert_eq!(t.nominal.status, "converged");
    assert_eq!(t.plant.len(), 2);
    assert!(t.design.as_ref().unwrap().semidefinite);
    let (tracked, open) = final_errors(&s);
    assert!(tracked <= 0.1 * open, "TVLQR {tracked:e} vs open loop {open:e}");
    assert!(open > 1e-3, "the mismatch moves the open loop: {open:e}");

    let noisy = SimulateOptions { noise: 0.05, seed: 1, ..Default::default() };
    let s = track("pendulum.ocp", &noisy);
    assert_eq!(s.status, SimulationStatus::Tracked);
    let (tracked, open) = final_errors(&s);
    assert!(tracked <= 0.1 * open, "TVLQR {tracked:e} vs open loop {open:e}");
    // The same seed gives the same disturbance; another seed another one.
    let again = track("pendulum.ocp", &noisy);
    assert_eq!(final_errors(&again), (tracked, open));
    let other = track("pendulum.ocp", &SimulateOptions { seed: 2, ..noisy.clone() });
    assert_ne!(final_errors(&other).1, open);
}

/// Without disturbance every mode reproduces the nominal (its own dynamics).
#[test]
fn undisturbed_runs_stay_on_the_nominal() {
    for mode in [TrackMode::Lqr, TrackMode::OpenLoop] {
        let s = track("pendulum.ocp", &SimulateOptions { track: Some(mode), ..Default::default() });
        assert_eq!(s.status, SimulationStatus::Tracked);
        let d = s.runs[0].tracking.unwrap();
        assert!(d.max < 1e-5, "{mode:?}: {d:?}");
        assert_eq!(s.runs[0].open_loop.is_some(), mode != TrackMode::OpenLoop);
    }
}

/// TVLQR on the scalar LQ problem x' = a x + u, J = s/2 x(T)² + ∫ (q/2 x² + r/2 u²): the
/// default weights are the cost's second derivatives (Q = q, R = r, Qf = s), so P is the
/// problem's own Riccati solution, −ṗ = 2ap − p²/r + q, p(T) = s, whose closed form the gains
/// match; and the optimal control itself is that feedback, u_d = −K x_d.
#[test]
fn tvlqr_reproduces_the_analytic_riccati_solution() {
    let (a, q, r, s_, tf) = (-1.0f64, 1.0, 0.1, 5.0, 2.0);
    let sim = track("lq_free_end.ocp", &SimulateOptions::default());
    assert_eq!(sim.status, SimulationStatus::Tracked);
    let t = sim.tracking.as_ref().unwrap();
    let d = t.design.as_ref().unwrap();
    assert_eq!((d.q[0][0], d.r[0][0], d.qf[0][0]), (q, r, s_), "{:?}", d.sources);
    let beta = (a * a + q / r).sqrt();
    let (pp, pm) = (r * (a + beta), r * (a - beta));
    let p = |t: f64| {
        let c = (s_ - pp) / (s_ - pm) * (-2.0 * beta * (tf - t)).exp();
        (pp - pm * c) / (1.0 - c)
    };
    for (time, k) in &d.gains {
        let exact = p(*time) / r;
        assert!((k[0][0] - exact).abs() <= 1e-5 * exact.abs(), "t = {time}: K = {} vs {exact}", k[0][0]);
    }
    // u_d = −K x_d along the nominal (to the nominal's own accuracy).
    for (time, row) in t.nominal.t.iter().zip(&t.nominal.rows).step_by(100) {
        let u = -p(*time) / r * row[0];
        assert!((row[1] - u).abs() <= 1e-4 * (1.0 + u.abs()), "t = {time}: u = {} vs {u}", row[1]);
    }
}

/// A hand-written law `u = u_d − k²(x1 − x1_d) − 2k(x2 − x2_d)` on the double integrator
/// gives the error dynamics e'' + 2k e' + k² e = 0: from e(0) = 0.5, e'(0) = 0 the error is
/// e0 (1 + kt) e^(−kt) and its rate −e0 k² t e^(−kt), exactly (the plant is linear).
#[test]
fn a_hand_written_nominal_law_tracks_as_written() {
    let opts = SimulateOptions { from: vec![vec![("x1".into(), 10.5)]], ..Default::default() };
    let s = track("double_integrator_tracking.ocp", &opts);
    assert_eq!(s.status, SimulationStatus::Tracked);
    let t = s.tracking.as_ref().unwrap();
    assert_eq!(t.mode, TrackMode::Feedback);
    let (e0, k, tf) = (0.5f64, 2.0f64, t.nominal.final_time);
    let e = e0 * (1.0 + k * tf) * (-k * tf).exp();
    let de = -e0 * k * k * tf * (-k * tf).exp();
    let exact = (e * e + de * de).sqrt();
    let r = &s.runs[0];
    let got = r.tracking.unwrap().final_error;
    assert!((got - exact).abs() <= 1e-5 * exact, "{got:e} vs {exact:e}");
    // The open loop keeps its initial offset (x1 moves in parallel with the nominal).
    let open = r.open_loop.as_ref().unwrap().tracking.unwrap().final_error;
    assert!((open - 0.5).abs() < 1e-6, "{open}");
}

/// Options that do not fit the file are errors, not runs.
#[test]
fn bad_tracking_options_are_errors() {
    let c = example("pendulum.ocp");
    let bad = [
        SimulateOptions { plant: vec![("mass".into(), 1.0)], ..Default::default() },
        SimulateOptions { q: vec![("phi".into(), 1.0)], ..Default::default() },
        SimulateOptions { r: vec![("u".into(), 0.0)], ..Default::default() },
        SimulateOptions { track: Some(TrackMode::Feedback), ..Default::default() },
        SimulateOptions { random: 5, ..Default::default() },
        SimulateOptions { until: Some(100.0), ..Default::default() },
        SimulateOptions { noise: -1.0, ..Default::default() },
        SimulateOptions { noise: 0.1, noise_period: Some(1e-9), ..Default::default() },
        SimulateOptions { runs: 0, ..Default::default() },
    ];
    for opts in bad {
        let e = track_with(&c, &opts, &|_, _| {});
        assert!(matches!(e, Err(ocp::SolveError::Option(_))), "{opts:?}");
    }
}

/// A controller that asks for more than a bounded control allows is clamped, and the run
/// says for how long; the open loop (the nominal's bang-bang control, at its bounds but
/// never beyond) is never clamped.
#[test]
fn saturation_is_reported() {
    let s = track("min_time.ocp", &SimulateOptions { noise: 0.2, seed: 1, ..Default::default() });
    let r = &s.runs[0];
    let tracked = r.tracking.unwrap().saturated;
    assert!(tracked > 0.0 && tracked < 1.0, "{tracked}");
    assert_eq!(r.open_loop.as_ref().unwrap().tracking.unwrap().saturated, 0.0);
    let s = track("pendulum.ocp", &SimulateOptions { noise: 0.05, seed: 1, ..Default::default() });
    assert_eq!(s.runs[0].tracking.unwrap().saturated, 0.0);
}

//! Problems from the literature with published answers, solved through the real pipeline.

use ocp::solve::SolveOptions;
use ocp::{Compiled, OcpSolution};
use std::path::Path;

fn solve_file(name: &str, tol: f64, edit: impl Fn(&str) -> String) -> OcpSolution {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples").join(format!("{name}.ocp"));
    let src = edit(&std::fs::read_to_string(path).unwrap());
    let Some(Compiled::Ocp(c)) = ocp::compile(&src).0 else { panic!("{name} does not compile") };
    let mut opts = SolveOptions::default();
    opts.set_tol(tol).unwrap();
    ocp::solve::solve_ocp(&c, &opts, &mut ()).unwrap()
}

/// Bryson & Ho (1975), sec. 2.5: the maximum radius reached in tf = 3.32 with T = 0.1405,
/// mdot = 0.0749 (canonical units) is 1.525. The thrust angle is trigonometric in H: the
/// root of dH/dphi = 0 that maximises H gives the minimum radius instead; the solve must
/// take the minimising one, from the costate guess of either sign.
#[test]
fn maximum_radius_orbit_transfer() {
    for flip in [false, true] {
        let s = solve_file("orbit_raising", 1e-8, |src| {
            if flip {
                src.replace(
                    "guess p_r = -1, p_vr = -0.5, p_vt = -1, phi = 0.5",
                    "guess p_r = 1, p_vr = 0.5, p_vt = 1, phi = 3.6",
                )
            } else {
                src.to_string()
            }
        });
        assert!(s.succeeded(), "flip {flip}: {} {:?}", s.status.name(), s.report.log);
        assert!((s.cost - 1.525).abs() < 1e-3, "flip {flip}: r(tf) = {}", s.cost);
        assert!(s.minimum_principle.holds() && s.minimum_principle.checked > 0);
    }
}

/// The brachistochrone from (0, 10) to (10, 5), g = 9.80665: the cycloid through both
/// points, tf = 1.80160312245 (../shared/checks).
#[test]
fn brachistochrone() {
    let s = solve_file("brachistochrone", 1e-8, str::to_string);
    assert!(s.succeeded(), "{} {:?}", s.status.name(), s.report.log);
    assert!((s.final_time - 1.80160312245).abs() < 1e-8, "tf = {}", s.final_time);
}

/// The Goddard rocket: h(tf) = 1.01284 (COPS 3.0), bang–singular–bang thrust, from no guess
/// at all. The exact bang-bang law cannot hold a singular arc, so the answer is the smoothed
/// one and says so; the reported thrust is the one that produced the states (the
/// re-integration agrees), and the singular arc is named.
#[test]
fn goddard_rocket() {
    let s = solve_file("goddard", 1e-6, str::to_string);
    assert!(
        matches!(s.status, ocp::solve::SolveStatus::ConvergedSmoothed(_)),
        "{} {:?}",
        s.status.name(),
        s.report.log
    );
    assert!((s.cost - 1.01284).abs() < 1e-4, "h(tf) = {}", s.cost);
    assert!(s.verification.agrees(), "miss {}", s.verification.reintegration_miss);
    let mp = &s.minimum_principle;
    assert!(mp.holds() && mp.singular_arc, "{mp:?}");
    let (a, b) = mp.singular_span.unwrap();
    assert!(a > 0.0 && b < s.final_time && b - a > 0.02, "singular arc [{a}, {b}]");
    // On the singular arc the thrust is strictly between its bounds.
    let k = s.trajectory.names.iter().position(|n| n == "T").unwrap();
    let mid = s.trajectory.t.iter().position(|&t| t > 0.5 * (a + b)).unwrap();
    let thrust = s.trajectory.rows[mid][k];
    assert!(thrust > 0.1 && thrust < 3.4, "T = {thrust} at t = {}", s.trajectory.t[mid]);
}

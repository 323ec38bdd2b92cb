//! The real pipeline on every bundled example: snapshots of `compile` in all three formats,
//! the transversality case each example is meant to show, and the lecture's equations.

use ocp::output::{Format, render};
use serde_json::Value;
use std::path::Path;

fn compile(path: &Path) -> ocp::Compiled {
    let src = std::fs::read_to_string(path).unwrap();
    let (c, diags) = ocp::compile(&src);
    assert!(diags.iter().all(|d| !d.is_error()), "{}: {:?}", path.display(), diags);
    c.unwrap_or_else(|| panic!("{} did not compile", path.display()))
}

fn example(name: &str) -> Value {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples").join(format!("{name}.ocp"));
    serde_json::from_str(&render(&compile(&path), Format::Json)).unwrap()
}

#[test]
fn snapshots_of_every_example_in_every_format() {
    insta::glob!("../examples", "*.ocp", |path| {
        let c = compile(path);
        let name = path.file_stem().unwrap().to_string_lossy().to_string();
        insta::assert_snapshot!(format!("{name}.text"), render(&c, Format::Text));
        insta::assert_snapshot!(format!("{name}.latex"), render(&c, Format::Latex));
        insta::assert_snapshot!(format!("{name}.json"), render(&c, Format::Json));
    });
}

#[test]
fn every_example_shows_its_case() {
    let cases = [
        ("double_integrator", "free", "fixed"),
        ("pendulum", "free", "fixed"),
        ("min_energy", "fixed", "fixed"),
        ("lq_free_end", "fixed", "free"),
        ("partial_final", "fixed", "partial"),
        ("free_time_free_state", "free", "free"),
        ("circle_target", "fixed", "manifold"),
        ("min_time", "free", "fixed"),
        ("time_varying", "fixed", "free"),
    ];
    for (name, tf, xf) in cases {
        let j = example(name);
        assert_eq!(j["kind"], "optimal_control");
        assert_eq!(j["case"]["final_time"], tf, "{name}");
        assert_eq!(j["case"]["final_state"], xf, "{name}");
        assert_eq!(j["final_time"]["free"], tf == "free", "{name}");
        let n_bc = j["boundary_conditions"].as_array().unwrap().len();
        let n_unknowns = j["bvp"]["differential"].as_u64().unwrap() as usize;
        let n_params = j["bvp"]["parameters"].as_array().unwrap().len();
        assert_eq!(n_bc, n_unknowns + n_params, "{name}: conditions = unknowns");
    }
}

/// Lecture 3.3.4, eqs. 3.20-3.26.
#[test]
fn double_integrator_matches_the_lecture() {
    let j = example("double_integrator");
    assert_eq!(j["hamiltonian"], "b*u^2/2 + p_x1*x2 + p_x2*u");
    assert_eq!(j["costate_equations"]["x1"], "0");
    assert_eq!(j["costate_equations"]["x2"], "-p_x1");
    assert_eq!(j["optimality"]["u"], "b*u + p_x2");
    assert_eq!(j["control_law"]["u"], "-p_x2/b");
    let bcs: Vec<&str> =
        j["boundary_conditions"].as_array().unwrap().iter().map(|v| v.as_str().unwrap()).collect();
    assert!(bcs.contains(&"alpha*tf - p_x2(tf)^2/(2*b)"), "{bcs:?}");
    assert_eq!(j["bvp"]["parameters"], serde_json::json!(["tf"]));
    assert_eq!(j["bvp"]["rhs"]["x2"], "-tf*p_x2/b");
}

#[test]
fn pendulum_matches_the_lecture() {
    let j = example("pendulum");
    // u = (p_thetadot*m*l*cos(theta)/(I + m*l^2) - p_xdot)/2
    assert_eq!(j["control_law"]["u"], "m*l*p_thetadot*cos(theta)/(2*(m*l^2 + I)) - p_xdot/2");
    let detail = j["boundary_conditions_detail"].as_array().unwrap();
    let free_time = detail.iter().find(|b| b["kind"] == "free_final_time").unwrap();
    // H(tf) = 0 with u eliminated: 600 - u(tf)^2, expanded.
    assert_eq!(
        free_time["lhs"],
        "m*l*p_xdot(tf)*p_thetadot(tf)/(2*(m*l^2 + I)) - m^2*l^2*p_thetadot(tf)^2/(4*(m*l^2 + I)^2) - p_xdot(tf)^2/4 + 600"
    );
    assert_eq!(j["bvp"]["unknowns"].as_array().unwrap().len(), 8);
}

#[test]
fn circle_gives_the_lagrange_conditions() {
    let j = example("circle");
    assert_eq!(j["kind"], "static");
    assert_eq!(j["lagrangian"], "x1 + x2 + lambda1*(x1^2 + x2^2 - 2)");
    assert_eq!(j["conditions"]["x1"], "2*x1*lambda1 + 1");
    assert_eq!(j["conditions"]["lambda1"], "x1^2 + x2^2 - 2");
}

#[test]
fn control_law_kinds() {
    assert_eq!(example("min_time")["control_law_kind"]["a"], "bang_bang");
    assert_eq!(example("bounded_energy")["control_law"]["u"], "min(max(-p_v, -5), 5)");
    assert_eq!(example("nonlinear_control")["control_law"]["u"], Value::Null);
    assert_eq!(example("nonlinear_control")["bvp"]["algebraic"]["u"], "p_x*cos(u) + 2*u");
    let two = example("two_controls");
    assert_eq!(two["control_law"]["ux"], "4*p_vy/15 - 16*p_vx/15");
    assert_eq!(example("free_initial")["boundary_conditions_detail"][0]["rhs"], "-2*x(0)");
}

/// Every expression in the JSON output reads back as `.ocp` syntax.
#[test]
fn printed_expressions_read_back() {
    fn walk(v: &Value, out: &mut Vec<String>) {
        match v {
            Value::String(s) => out.push(s.clone()),
            Value::Array(a) => a.iter().for_each(|x| walk(x, out)),
            Value::Object(o) => o.values().for_each(|x| walk(x, out)),
            _ => {}
        }
    }
    for name in ["pendulum", "double_integrator", "circle_target", "min_time", "two_controls", "free_initial"]
    {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples").join(format!("{name}.ocp"));
        let c = compile(&path);
        let j: Value = serde_json::from_str(&render(&c, Format::Json)).unwrap();
        let mut strings = Vec::new();
        for key in
            ["hamiltonian", "costate_equations", "optimality", "control_law", "boundary_conditions", "bvp"]
        {
            walk(&j[key], &mut strings);
        }
        for s in strings {
            // Same symbol order as the compilation, so the canonical order is the same.
            let mut a = ocp::symbolic::Arena::new();
            for n in c.arena().symbol_names() {
                a.symbol(n);
            }
            let e = ocp::model::lower_free(&s, &mut a)
                .unwrap_or_else(|d| panic!("{name}: `{s}` does not read back: {}", d.message));
            assert_eq!(a.text(e), s, "{name}: print(parse(s)) != s");
        }
    }
}

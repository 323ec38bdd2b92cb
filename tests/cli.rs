//! The built `ocp` binary as a user runs it: output, exit codes, diagnostics on stderr.

use std::path::Path;
use std::process::{Command, Output};

fn ocp(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_ocp"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap()
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn compile_pendulum_shows_the_lecture_equations() {
    let o = ocp(&["compile", "examples/pendulum.ocp"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = stdout(&o);
    for section in [
        "Problem pendulum",
        "Case",
        "Hamiltonian",
        "Costate equations",
        "Optimality condition and control law",
        "Boundary conditions",
        "BVP (in tau = t/tf",
    ] {
        assert!(out.contains(section), "missing {section}:\n{out}");
    }
    assert!(out.contains("  u = m*l*p_thetadot*cos(theta)/(2*(m*l^2 + I)) - p_xdot/2"), "{out}");
    assert!(out.contains("H(tf) = 0:"), "{out}");
}

#[test]
fn emit_json_and_latex() {
    let o = ocp(&["compile", "examples/double_integrator.ocp", "--emit", "json"]);
    assert!(o.status.success());
    let j: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    assert_eq!(j["control_law"]["u"], "-p_x2/b");
    let o = ocp(&["compile", "examples/double_integrator.ocp", "--emit", "latex"]);
    assert!(o.status.success());
    assert!(stdout(&o).contains("\\begin{align*}"));
}

#[test]
fn check_reports_ok_and_errors() {
    let o = ocp(&["check", "examples/circle.ocp"]);
    assert!(o.status.success());
    assert!(stdout(&o).contains("ok"));
    let o = ocp(&["check", "tests/errors/undefined_name.ocp"]);
    assert_eq!(o.status.code(), Some(1));
    let err = stderr(&o);
    assert!(err.contains("error: undefined name `x3`"), "{err}");
    assert!(err.contains("tests/errors/undefined_name.ocp:4:7"), "{err}");
    assert!(stdout(&o).is_empty());
}

#[test]
fn warnings_do_not_fail() {
    let o = ocp(&["compile", "tests/errors/unused.ocp"]);
    assert!(o.status.success());
    assert!(stderr(&o).contains("warning: constant `k` is never used"));
}

#[test]
fn bad_files_exit_non_zero_without_panicking() {
    let o = ocp(&["compile", "no/such/file.ocp"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("cannot read"));
    let o = ocp(&["compile", "tests/errors/invalid_utf8.ocp"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("not valid UTF-8"));
    let dir = std::env::temp_dir().join(format!("ocp-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let deep = dir.join("deep.ocp");
    std::fs::write(&deep, format!("state x\nx' = {}x{}\n", "(".repeat(100_000), ")".repeat(100_000)))
        .unwrap();
    let o = ocp(&["compile", deep.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("nested too deeply"));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn every_example_compiles_from_the_command_line() {
    for entry in std::fs::read_dir(Path::new(env!("CARGO_MANIFEST_DIR")).join("examples")).unwrap() {
        let path = entry.unwrap().path();
        let o = ocp(&["compile", path.to_str().unwrap()]);
        assert!(o.status.success(), "{}: {}", path.display(), stderr(&o));
    }
}

/// The LaTeX output of every example compiles with plain amsmath. Needs `pdflatex`;
/// CI installs it and sets OCP_REQUIRE_LATEX=1 so that this test cannot be skipped there.
#[test]
fn latex_output_compiles_with_amsmath() {
    let have = Command::new("pdflatex").arg("--version").output().is_ok_and(|o| o.status.success());
    if !have {
        assert!(std::env::var_os("OCP_REQUIRE_LATEX").is_none(), "pdflatex is required but missing");
        eprintln!("skipped: pdflatex not installed");
        return;
    }
    let dir = std::env::temp_dir().join(format!("ocp-latex-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut files: Vec<_> =
        std::fs::read_dir(root.join("examples")).unwrap().map(|e| e.unwrap().path()).collect();
    files.push(root.join("tests/data/unicode.ocp"));
    // With shared subexpressions named (`\paragraph{Shared subexpressions}`).
    files.push(root.join("tests/data/let_chain.ocp"));
    for path in files {
        let o = ocp(&["compile", path.to_str().unwrap(), "--emit", "latex"]);
        assert!(o.status.success());
        let doc = format!(
            "\\documentclass{{article}}\n\\usepackage{{amsmath}}\n\\begin{{document}}\n{}\\end{{document}}\n",
            stdout(&o)
        );
        let tex = dir.join("doc.tex");
        std::fs::write(&tex, doc).unwrap();
        let run = Command::new("pdflatex")
            .args(["-interaction=nonstopmode", "-halt-on-error", "doc.tex"])
            .current_dir(&dir)
            .output()
            .unwrap();
        assert!(run.status.success(), "{}: {}", path.display(), String::from_utf8_lossy(&run.stdout));
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn solve_reports_json_and_writes_the_trajectory() {
    let dir = std::env::temp_dir().join(format!("ocp-solve-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let csv = dir.join("di.csv");
    let o = ocp(&[
        "solve",
        "examples/double_integrator.ocp",
        "--tol",
        "1e-8",
        "--json",
        "--out",
        csv.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let j: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    assert_eq!(j["status"], "converged");
    for key in [
        "final_time",
        "cost",
        "newton_iterations",
        "mesh_nodes",
        "max_residual",
        "bc_residual",
        "solve_seconds",
        "verification",
    ] {
        assert!(!j[key].is_null(), "missing {key}");
    }
    assert!((j["final_time"].as_f64().unwrap() - 4.477694927).abs() < 1e-6);
    let text = std::fs::read_to_string(&csv).unwrap();
    assert!(text.starts_with("t,x1,x2,u,p_x1,p_x2\n"), "{}", &text[..40]);
    let o = ocp(&["solve", "examples/circle.ocp", "--json"]);
    let j: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    assert_eq!(j["optimum"]["kind"], "minimum");
    assert_eq!(j["candidates"].as_array().unwrap().len(), 2);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_failed_solve_exits_non_zero_with_a_hint() {
    let dir = std::env::temp_dir().join(format!("ocp-fail-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let f = dir.join("bad.ocp");
    // An unreachable target: v' = a - v with |a| <= 1 never reaches v = 2.
    std::fs::write(&f, "time t in [0, tf]\nstate x, v\ncontrol a in [-1, 1]\nx' = v\nv' = a - v\nminimize tf\nx(0) = 0, v(0) = 0\nv(tf) = 2\n").unwrap();
    let o = ocp(&["solve", f.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    let out = stdout(&o);
    assert!(out.contains("status") && out.contains("hint") && out.contains("tried"), "{out}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn solve_plots_svg_and_png() {
    let dir = std::env::temp_dir().join(format!("ocp-plot-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for ext in ["svg", "png"] {
        let f = dir.join(format!("di.{ext}"));
        let o = ocp(&["solve", "examples/double_integrator.ocp", "--quiet", "--plot", f.to_str().unwrap()]);
        assert!(o.status.success(), "{}", stderr(&o));
        let bytes = std::fs::read(&f).unwrap();
        match ext {
            "svg" => {
                let text = String::from_utf8_lossy(&bytes);
                assert!(text.contains("<svg") && text.contains("costates") && text.contains("p_x2"));
            }
            _ => assert_eq!(&bytes[1..4], b"PNG"),
        }
    }
    let o = ocp(&["solve", "examples/double_integrator.ocp", "--plot", "x.pdf"]);
    assert_eq!(o.status.code(), Some(2));
    std::fs::remove_dir_all(&dir).ok();
}

/// A thousand copies of one mistake give twenty diagnostics and a count, not megabytes.
#[test]
fn many_errors_are_capped() {
    let dir = std::env::temp_dir().join(format!("ocp-many-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let f = dir.join("many.ocp");
    let src: String =
        std::iter::once("state x\n".to_string()).chain((0..1000).map(|i| format!("x' = y{i}\n"))).collect();
    std::fs::write(&f, src).unwrap();
    let o = ocp(&["check", f.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    let err = stderr(&o);
    assert!(
        err.contains("and 9") && err.contains("more diagnostics"),
        "{}",
        &err[err.len().saturating_sub(300)..]
    );
    assert!(err.len() < 20_000, "{} bytes", err.len());
    std::fs::remove_dir_all(&dir).ok();
}

/// A refused option says which rule it broke, briefly; a failed solve reports no numbers
/// it did not compute.
#[test]
fn refusals_name_the_rule_and_failures_report_no_numbers() {
    let o = ocp(&["solve", "examples/min_energy.ocp", "--tol", "1e300"]);
    assert_eq!(o.status.code(), Some(2));
    let err = stderr(&o);
    assert!(err.contains("tol must be a number between 0 and 1") && err.len() < 400, "{err}");
    let o = ocp(&["solve", "examples/min_energy.ocp", "--nodes", "200000"]);
    assert!(stderr(&o).contains("nodes (200000) must not exceed max-nodes (100000)"));
    let dir = std::env::temp_dir().join(format!("ocp-null-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let f = dir.join("nan.ocp");
    std::fs::write(&f, "time t in [0, 1]\nstate x\ncontrol u\nx' = sqrt(x) + u\nminimize integral(u^2)\nx(0) = 0, x(1) = 1\n").unwrap();
    let o = ocp(&["solve", f.to_str().unwrap(), "--json"]);
    assert_eq!(o.status.code(), Some(1));
    let j: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    assert_eq!(j["status"], "non_finite");
    assert!(j["cost"].is_null() && j["final_time"].is_null() && j["success"] == false, "{j}");
    assert!(j["verification"].is_null(), "a failed iterate is not verified: {j}");
    let text = stdout(&ocp(&["solve", f.to_str().unwrap()]));
    assert!(!text.contains("max residual") && !text.contains("cost J"), "{text}");
    assert!(j["message"].as_str().unwrap().contains("`p_x`"));
    // The direct method from a start outside log's domain: no NLP errors were measured.
    let f = dir.join("log.ocp");
    std::fs::write(
        &f,
        "time t in [0, 1]\nstate x\ncontrol u\nx' = log(x)\nminimize integral(u^2)\nx(0) = -1\n",
    )
    .unwrap();
    let o = ocp(&["solve", f.to_str().unwrap(), "--method", "direct", "--json"]);
    assert_eq!(o.status.code(), Some(1));
    let j: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    assert_eq!(j["nlp"]["status"], "non_finite");
    assert!(j["nlp"]["constraint_violation"].is_null() && j["nlp"]["dual_infeasibility"].is_null(), "{j}");
    let text = stdout(&ocp(&["solve", f.to_str().unwrap(), "--method", "direct"]));
    assert!(!text.contains("constraint violation"), "{text}");
    std::fs::remove_dir_all(&dir).ok();
}

/// Boundary times are told apart relative to the interval: on [0, 1e-12], x(1e-12) is the
/// final value, not a second (contradictory) initial one.
#[test]
fn boundary_times_are_compared_relative_to_the_interval() {
    let dir = std::env::temp_dir().join(format!("ocp-tiny-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let f = dir.join("tiny.ocp");
    std::fs::write(
        &f,
        "time t in [0, 1e-12]\nstate x\ncontrol u\nx' = u\nminimize integral(u^2)\nx(0) = 0, x(1e-12) = 1\n",
    )
    .unwrap();
    let o = ocp(&["check", f.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    std::fs::remove_dir_all(&dir).ok();
}

/// The direct method from the command line: a state-constrained problem solves (auto
/// chooses the direct method), its trajectory written as JSON starts a second solve
/// (`--init`), and a broken `--init` file is a usage error.
#[test]
fn direct_method_and_init() {
    let dir = std::env::temp_dir().join(format!("ocp-cli-init-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let json = dir.join("bd.json");
    let o = ocp(&["solve", "examples/bryson_denham.ocp", "--out", json.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stdout(&o).contains("status           optimal") && stdout(&o).contains("method           direct")
    );
    let o = ocp(&[
        "solve",
        "--method",
        "direct",
        "--init",
        json.to_str().unwrap(),
        "--json",
        "examples/bryson_denham.ocp",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    assert_eq!(v["method"], "direct");
    assert!(v["nlp"]["iterations"].as_u64().unwrap() <= 13, "{}", v["nlp"]);
    let bad = dir.join("bad.json");
    std::fs::write(&bad, r#"{"t": [1, 0]}"#).unwrap();
    let o = ocp(&["solve", "--init", bad.to_str().unwrap(), "examples/bryson_denham.ocp"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("increasing"), "{}", stderr(&o));
    let o = ocp(&["solve", "--method", "indirect", "examples/bryson_denham.ocp"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("--method direct"), "{}", stderr(&o));
    std::fs::remove_dir_all(&dir).ok();
}

/// `ocp simulate` as a user runs it: the summary, JSON, files and exit codes (0 simulated,
/// 1 not certified or not a closed loop, 2 a bad option).
#[test]
fn simulate_command() {
    let dir = std::env::temp_dir().join(format!("ocp-simulate-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let csv = dir.join("runs.csv");
    let png = dir.join("runs.png");
    let o = ocp(&[
        "simulate",
        "examples/unicycle_polar.ocp",
        "--from",
        "rho=2, alpha=-1, delta=1",
        "--random",
        "3",
        "--out",
        csv.to_str().unwrap(),
        "--plot",
        png.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("status           simulated"), "{}", stdout(&o));
    let text = std::fs::read_to_string(&csv).unwrap();
    assert!(text.starts_with("run,t,rho,alpha,delta,V,om,lyapunov\n"), "{}", &text[..60]);
    assert!(text.lines().skip(1).all(|l| !l.contains("NaN")));
    assert!(std::fs::read(&png).unwrap().starts_with(b"\x89PNG"));
    let o = ocp(&["simulate", "examples/damped_pendulum.ocp", "--json"]);
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(j["status"], "simulated");
    assert_eq!(j["lyapunov"]["proved"], true);
    assert_eq!(j["runs"][0]["final_state"]["theta"].as_f64().map(|v| v.abs() < 1e-2), Some(true));
    // Bad options exit 2; a file that is not a closed loop exits 1.
    for bad in [&["--from", "x=1"][..], &["--rtol", "-1"], &["--grid", "1"], &["--until", "-5"]] {
        let mut args = vec!["simulate", "examples/unicycle_polar.ocp"];
        args.extend_from_slice(bad);
        let o = ocp(&args);
        assert_eq!(o.status.code(), Some(2), "{bad:?}: {}", stderr(&o));
    }
    let o = ocp(&["simulate", "examples/circle.ocp"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("static problem"), "{}", stderr(&o));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn plan_command_json_files_and_exit_codes() {
    let dir = std::env::temp_dir().join(format!("ocp-plan-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let csv = dir.join("plan.csv");
    let png = dir.join("plan.png");
    let o = ocp(&[
        "plan",
        "examples/unicycle_flat.ocp",
        "--basis",
        "poly",
        "--terms",
        "4",
        "--json",
        "--out",
        csv.to_str().unwrap(),
        "--plot",
        png.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    for key in
        ["status", "basis", "terms", "coefficients", "free_derivatives", "cost", "trajectory", "verification"]
    {
        assert!(v.get(key).is_some(), "no `{key}` in {v}");
    }
    assert_eq!(v["status"], "planned");
    assert!(v["verification"]["reintegration_miss"].as_f64().unwrap() < 1e-8);
    assert_eq!(v["verification"]["map_check"]["samples"], 1000);
    assert!(std::fs::read_to_string(&csv).unwrap().starts_with("t,x,y,theta,V,om"));
    assert!(std::fs::read(&png).unwrap().starts_with(b"\x89PNG"));
    // A plan that fails its checks exits 1, one that cannot be set up too, a bad option 2.
    let rest = dir.join("rest.ocp");
    let src = std::fs::read_to_string("examples/unicycle_flat.ocp")
        .unwrap()
        .replace("V(0) = 1, V(2) = 1", "V(0) = 0, V(2) = 0");
    std::fs::write(&rest, src).unwrap();
    let o = ocp(&["plan", rest.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stdout(&o).contains("singular"), "{}", stdout(&o));
    let o = ocp(&["plan", "examples/unicycle_flat.ocp", "--basis", "poly", "--terms", "3"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("--terms 4"), "{}", stderr(&o));
    let o = ocp(&["plan", "examples/unicycle_flat.ocp", "--basis", "chebyshev"]);
    assert_eq!(o.status.code(), Some(2));
    // A flat system without a cost is not solved.
    let o = ocp(&["solve", "examples/unicycle_flat.ocp"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("ocp plan"), "{}", stderr(&o));
    let _ = std::fs::remove_dir_all(&dir);
}

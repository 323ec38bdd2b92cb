//! A flatness plan: summary text, JSON (keys as `ocp solve` where they mean the same) and the
//! trajectory as CSV or JSON.

use crate::solve::{Plan, PlanObjective};
use serde_json::{Value, json};
use std::fmt::Write;

fn g(v: f64) -> String {
    if v == 0.0 || (1e-3..1e5).contains(&v.abs()) {
        format!("{}", (v * 1e9).round() / 1e9)
    } else {
        format!("{v:.4e}")
    }
}

pub fn summary_text(p: &Plan) -> String {
    let mut o = String::new();
    let _ = writeln!(o, "status        {}", p.status.name());
    let _ = writeln!(o, "              {}", p.message);
    let degree = match p.basis {
        crate::numeric::basis::BasisKind::BSpline => format!(", degree {}", p.degree),
        _ => String::new(),
    };
    let _ = writeln!(o, "basis         {}, {} terms per flat output{degree}", p.basis.name(), p.terms);
    let total = p.terms * p.outputs.len();
    let _ = writeln!(o, "conditions    {} on {total} coefficients", p.conditions);
    if !p.free_derivatives.is_empty() {
        let _ =
            writeln!(o, "free          {} (not fixed by the boundary values)", p.free_derivatives.join(", "));
    }
    match (p.objective, p.cost) {
        (PlanObjective::Cost, Some(c)) | (PlanObjective::None, Some(c)) => {
            let _ = writeln!(o, "cost          {}", g(c));
        }
        _ => {}
    }
    let _ = writeln!(o, "smoothness    {} (∫‖z^(q+1)‖²)", g(p.smoothness));
    for (name, c) in p.outputs.iter().zip(&p.coefficients) {
        let cs: Vec<String> = c.iter().map(|v| g(*v)).collect();
        let _ = writeln!(o, "{name:<13} [{}]", cs.join(", "));
    }
    let mc = &p.map_check;
    let how = if mc.proved { "proved" } else { "checked numerically" };
    let _ = writeln!(
        o,
        "maps          {how}; largest residual {:.1e} at {} random points",
        mc.max_residual, mc.samples
    );
    let _ = writeln!(o, "re-simulation miss at the final time {:.2e}", p.reintegration_miss);
    let _ = writeln!(o, "boundary      largest relative miss {:.1e}", p.boundary_miss);
    // A few rows of the trajectory.
    let names: Vec<&String> = p.state_names.iter().chain(&p.control_names).collect();
    let _ = writeln!(o, "\n{:>10} {}", "t", names.iter().map(|n| format!("{n:>12}")).collect::<String>());
    let k = p.t.len();
    let picks: Vec<usize> =
        if k <= 11 { (0..k).collect() } else { (0..=10).map(|i| i * (k - 1) / 10).collect() };
    for i in picks {
        let cells: String = p.rows[i].iter().map(|v| format!("{:>12}", format!("{v:.6}"))).collect();
        let _ = writeln!(o, "{:>10} {cells}", format!("{:.4}", p.t[i]));
    }
    let _ = writeln!(o, "\ntime {:.2} ms", p.seconds * 1e3);
    o
}

pub fn summary_json(p: &Plan) -> Value {
    let coefficients: serde_json::Map<String, Value> =
        p.outputs.iter().zip(&p.coefficients).map(|(n, c)| (n.clone(), json!(c))).collect();
    json!({
        "problem": p.name,
        "status": p.status.name(),
        "message": p.message,
        "basis": p.basis.name(),
        "terms": p.terms,
        "degree": p.degree,
        "conditions": p.conditions,
        "coefficients": coefficients,
        "free_derivatives": p.free_derivatives,
        "objective": p.objective.name(),
        "cost": p.cost,
        "smoothness": p.smoothness,
        "iterations": p.iterations,
        "trajectory": trajectory_json(p),
        "verification": {
            "reintegration_miss": p.reintegration_miss,
            "boundary_miss": p.boundary_miss,
            "map_check": {
                "proved": p.map_check.proved,
                "max_residual": p.map_check.max_residual,
                "samples": p.map_check.samples,
            },
        },
        "seconds": p.seconds,
    })
}

pub fn trajectory_json(p: &Plan) -> Value {
    let mut cols = serde_json::Map::new();
    cols.insert("t".into(), json!(p.t));
    for (j, name) in p.state_names.iter().chain(&p.control_names).enumerate() {
        cols.insert(name.clone(), json!(p.rows.iter().map(|r| r[j]).collect::<Vec<_>>()));
    }
    Value::Object(cols)
}

pub fn trajectory_csv(p: &Plan) -> String {
    let mut o = String::new();
    let names: Vec<&String> = p.state_names.iter().chain(&p.control_names).collect();
    let _ = writeln!(o, "t,{}", names.iter().map(|s| s.as_str()).collect::<Vec<_>>().join(","));
    for (t, row) in p.t.iter().zip(&p.rows) {
        let cells: Vec<String> = row.iter().map(|v| format!("{v:e}")).collect();
        let _ = writeln!(o, "{t:e},{}", cells.join(","));
    }
    o
}

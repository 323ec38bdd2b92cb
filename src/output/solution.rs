//! Presentation of a solve: the human summary, the JSON summary, the trajectory as CSV/JSON.

use crate::solve::{OcpSolution, StaticSolution, hint};
use crate::solver::Status;
use serde_json::{Value, json};
use std::fmt::Write;

pub fn summary_text(s: &OcpSolution) -> String {
    let r = &s.report;
    let mut o = String::new();
    let status = match &r.status {
        Status::NonFinite(at) => format!("non-finite value in {at}"),
        other => other.name().replace('_', " "),
    };
    let _ = writeln!(o, "status           {status}");
    let _ = writeln!(o, "final time       {:.10}", s.final_time);
    let _ = writeln!(o, "cost J           {:.10}", s.cost);
    for (name, v) in s.parameters.iter().filter(|(n, _)| n.starts_with("nu")) {
        let _ = writeln!(o, "{name:<17}{v:.10}");
    }
    let method = s.order.describe();
    let _ = writeln!(o, "method           {method}");
    let _ = writeln!(o, "newton           {} iterations, {} Jacobians", r.newton_iterations, r.jacobians);
    let _ = writeln!(o, "mesh             {} passes, {} nodes", r.mesh_passes, r.solution.nodes());
    let _ = writeln!(o, "max residual     {:.3e}", r.max_residual);
    let _ = writeln!(o, "bc residual      {:.3e}", r.bc_residual);
    let _ = writeln!(o, "solve time       {:.3} ms", s.solve_seconds * 1e3);
    let v = &s.verification;
    let _ = writeln!(o, "verification     re-integrated states miss x(tf) by {:.3e}", v.reintegration_miss);
    if let Some(d) = v.hamiltonian_drift {
        let _ = writeln!(
            o,
            "                 H varies by {d:.3e} along the solution (autonomous: should be constant)"
        );
    }
    if let Some(c) = v.free_time_condition {
        let _ = writeln!(o, "                 free-time condition H(tf) + dh/dtf = {c:.3e}");
    }
    if let Some(eps) = s.smoothing {
        let _ = writeln!(
            o,
            "smoothing        the exact nonsmooth law did not converge; this is the solution with kinks smoothed at eps = {eps:e}"
        );
    }
    if s.nonsmooth {
        let _ = writeln!(
            o,
            "note             the control law is nonsmooth (clamped or bang-bang): expect more nodes near switches"
        );
    }
    if r.status != Status::Converged {
        let _ = writeln!(o, "hint             {}", hint(&r.status));
        for line in &r.log {
            let _ = writeln!(o, "tried            {line}");
        }
    }
    o
}

pub fn summary_json(s: &OcpSolution) -> Value {
    let r = &s.report;
    let v = &s.verification;
    json!({
        "status": r.status.name(),
        "message": match &r.status { Status::NonFinite(at) => format!("non-finite value in {at}"), _ => String::new() },
        "hint": hint(&r.status),
        "final_time": s.final_time,
        "cost": s.cost,
        "parameters": s.parameters.iter().map(|(n, v)| (n.clone(), json!(v))).collect::<serde_json::Map<_, _>>(),
        "newton_iterations": r.newton_iterations,
        "jacobians": r.jacobians,
        "mesh_passes": r.mesh_passes,
        "mesh_nodes": r.solution.nodes(),
        "max_residual": r.max_residual,
        "bc_residual": r.bc_residual,
        "solve_seconds": s.solve_seconds,
        "order": s.order.value(),
        "nonsmooth": s.nonsmooth,
        "smoothing": s.smoothing,
        "verification": {
            "reintegration_miss": v.reintegration_miss,
            "hamiltonian_drift": v.hamiltonian_drift,
            "free_time_condition": v.free_time_condition,
        },
        "log": r.log,
    })
}

pub fn trajectory_csv(s: &OcpSolution) -> String {
    let tr = &s.trajectory;
    let mut o = String::new();
    let _ = writeln!(o, "t,{}", tr.names.join(","));
    for (t, row) in tr.t.iter().zip(&tr.rows) {
        let cells: Vec<String> = row.iter().map(|v| format!("{v:e}")).collect();
        let _ = writeln!(o, "{t:e},{}", cells.join(","));
    }
    o
}

pub fn trajectory_json(s: &OcpSolution) -> Value {
    let tr = &s.trajectory;
    let mut cols = serde_json::Map::new();
    cols.insert("t".into(), json!(tr.t));
    for (j, name) in tr.names.iter().enumerate() {
        cols.insert(name.clone(), json!(tr.rows.iter().map(|r| r[j]).collect::<Vec<_>>()));
    }
    Value::Object(cols)
}

pub fn static_text(s: &StaticSolution) -> String {
    let mut o = String::new();
    let status = if s.candidates.is_empty() { "no stationary point found" } else { "converged" };
    let _ = writeln!(
        o,
        "status           {status} ({} stationary points from {} starts)",
        s.candidates.len(),
        s.starts
    );
    for (i, c) in s.candidates.iter().enumerate() {
        let pt: Vec<String> = c.point.iter().map(|(n, v)| format!("{n} = {v:.10}")).collect();
        let mu: Vec<String> = c.multipliers.iter().map(|(n, v)| format!("{n} = {v:.10}")).collect();
        let mark = if Some(i) == s.optimum { "  <- optimum" } else { "" };
        let kind =
            serde_json::to_value(&c.kind).ok().and_then(|v| v.as_str().map(String::from)).unwrap_or_default();
        let _ = writeln!(
            o,
            "{kind:<17}{}; {}; objective {:.10}{mark}",
            pt.join(", "),
            mu.join(", "),
            c.objective
        );
    }
    let _ = writeln!(o, "solve time       {:.3} ms", s.solve_seconds * 1e3);
    o
}

pub fn static_json(s: &StaticSolution) -> Value {
    let cand: Vec<Value> = s
        .candidates
        .iter()
        .map(|c| {
            json!({
                "point": c.point.iter().map(|(n, v)| (n.clone(), json!(v))).collect::<serde_json::Map<_, _>>(),
                "multipliers": c.multipliers.iter().map(|(n, v)| (n.clone(), json!(v))).collect::<serde_json::Map<_, _>>(),
                "objective": c.objective,
                "kind": c.kind,
            })
        })
        .collect();
    json!({
        "status": if s.candidates.is_empty() { "no_stationary_point" } else { "converged" },
        "candidates": cand,
        "optimum": s.optimum.map(|i| cand[i].clone()),
        "starts": s.starts,
        "solve_seconds": s.solve_seconds,
    })
}

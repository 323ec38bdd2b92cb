//! A closed-loop simulation as a summary (text or JSON) and its runs as CSV or JSON.

use crate::solve::Simulation;
use serde_json::{Map, Value, json};
use std::fmt::Write;

/// Runs listed one per line in the summary; the rest are counted.
const LISTED_RUNS: usize = 20;

fn state_text(names: &[String], x: &[f64]) -> String {
    names.iter().zip(x).map(|(n, v)| format!("{n}={v:.6e}")).collect::<Vec<_>>().join(", ")
}

pub fn summary_text(s: &Simulation) -> String {
    let mut o = String::new();
    let _ = writeln!(o, "status           {}", s.status.name());
    let _ = writeln!(o, "runs             {} ({:.3} ms)", s.runs.len(), s.seconds * 1e3);
    match &s.equilibrium {
        Some(e) => {
            let _ = writeln!(o, "equilibrium      {}", state_text(&s.state_names, e));
        }
        None => {
            let _ = writeln!(o, "equilibrium      none at the origin (no stop on reaching it)");
        }
    }
    for (k, r) in s.runs.iter().take(LISTED_RUNS).enumerate() {
        let _ = writeln!(
            o,
            "run {:<13}from {}: {} at t = {:.6}, final {}{}",
            k + 1,
            state_text(&s.state_names, &r.from),
            r.status.name(),
            r.final_time,
            state_text(&s.state_names, &r.final_state),
            if r.status.finished() { String::new() } else { format!(" ({})", r.message) }
        );
    }
    if s.runs.len() > LISTED_RUNS {
        let _ = writeln!(o, "                 … and {} more runs", s.runs.len() - LISTED_RUNS);
    }
    if let Some(l) = &s.lyapunov {
        let _ = writeln!(o, "lyapunov         V' = {}", l.derivative);
        let _ = writeln!(
            o,
            "                 {}: {}",
            if l.proved { "proved (symbolic)" } else { "not proved (symbolic), terms not shown <= 0" },
            if l.terms.is_empty() { "V' = 0 identically".to_string() } else { listed(&l.terms) }
        );
        let bx: Vec<String> =
            s.state_names.iter().zip(&l.bounds).map(|(n, (a, b))| format!("{n} in [{a}, {b}]")).collect();
        let _ = writeln!(
            o,
            "                 sampled: {} at {} points of {} and along every run; largest V' {:.3e} at {}; V > 0 on the samples: {}",
            if l.certified { "certified" } else { "NOT certified" },
            l.samples,
            bx.join(", "),
            l.max_derivative,
            state_text(&s.state_names, &l.worst_point),
            if l.positive { "yes" } else { "no" }
        );
    }
    o
}

/// At most 4 terms, then a count.
fn listed(terms: &[String]) -> String {
    let mut t: Vec<String> = terms.iter().take(4).cloned().collect();
    if terms.len() > 4 {
        t.push(format!("… and {} more (the JSON lists them all)", terms.len() - 4));
    }
    t.join("; ")
}

fn state_map(names: &[String], x: &[f64]) -> Value {
    Value::Object(names.iter().zip(x).map(|(n, v)| (n.clone(), json!(v))).collect::<Map<_, _>>())
}

pub fn summary_json(s: &Simulation) -> Value {
    let names = &s.state_names;
    json!({
        "status": s.status.name(),
        "success": s.status.succeeded(),
        "seconds": s.seconds,
        "equilibrium": s.equilibrium.as_ref().map(|e| state_map(names, e)),
        "runs": s.runs.iter().map(|r| json!({
            "from": state_map(names, &r.from),
            "status": r.status.name(),
            "message": r.message,
            "final_time": r.final_time,
            "final_state": state_map(names, &r.final_state),
            "lyapunov_max_derivative": r.lyapunov_max_derivative,
            "lyapunov_decreasing": r.lyapunov_decreasing,
            "lyapunov_holds": r.lyapunov_holds,
        })).collect::<Vec<_>>(),
        "lyapunov": s.lyapunov.as_ref().map(|l| json!({
            "derivative": l.derivative,
            "proved": l.proved,
            "terms": l.terms,
            "certified": l.certified,
            "max_derivative": l.max_derivative,
            "worst_point": state_map(names, &l.worst_point),
            "samples": l.samples,
            "box": Value::Object(names.iter().zip(&l.bounds).map(|(n, (a, b))| (n.clone(), json!([a, b]))).collect::<Map<_, _>>()),
            "positive": l.positive,
        })),
    })
}

fn columns(s: &Simulation) -> Vec<String> {
    let mut c: Vec<String> = s.state_names.iter().chain(&s.control_names).cloned().collect();
    // Not `V`: a control may be called that (the unicycle's speed).
    if s.lyapunov.is_some() {
        c.push("lyapunov".into());
    }
    c
}

/// Every run's trajectory, one row per time, with the run's number first.
pub fn runs_csv(s: &Simulation) -> String {
    let mut o = String::new();
    let _ = writeln!(o, "run,t,{}", columns(s).join(","));
    for (k, r) in s.runs.iter().enumerate() {
        for (t, row) in r.t.iter().zip(&r.rows) {
            let cells: Vec<String> = row.iter().map(|v| format!("{v:e}")).collect();
            let _ = writeln!(o, "{},{t:e},{}", k + 1, cells.join(","));
        }
    }
    o
}

/// `{"runs": [{"t": [...], "x": [...], ...}]}`.
pub fn runs_json(s: &Simulation) -> Value {
    let cols = columns(s);
    let runs: Vec<Value> = s
        .runs
        .iter()
        .map(|r| {
            let mut m = Map::new();
            m.insert("t".into(), json!(r.t));
            for (j, name) in cols.iter().enumerate() {
                m.insert(name.clone(), json!(r.rows.iter().map(|row| row[j]).collect::<Vec<_>>()));
            }
            Value::Object(m)
        })
        .collect();
    json!({ "runs": runs })
}

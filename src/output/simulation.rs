//! A closed-loop simulation as a summary (text or JSON) and its runs as CSV or JSON.

use crate::solve::{Deviation, Run, Simulation, TrackMode, TrackingSummary};
use serde_json::{Map, Value, json};
use std::fmt::Write;

/// Runs listed one per line in the summary; the rest are counted.
const LISTED_RUNS: usize = 20;

fn state_text(names: &[String], x: &[f64]) -> String {
    names.iter().zip(x).map(|(n, v)| format!("{n}={v:.6e}")).collect::<Vec<_>>().join(", ")
}

pub fn summary_text(s: &Simulation) -> String {
    if let Some(t) = &s.tracking {
        return tracking_text(s, t);
    }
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
    if let Some(t) = &s.tracking {
        return tracking_json(s, t);
    }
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

/// Every run's trajectory, one row per time, with the run's number first (tracking: then
/// which loop, with the nominal as run 0).
pub fn runs_csv(s: &Simulation) -> String {
    let mut o = String::new();
    if let Some(tr) = &s.tracking {
        let cells = |row: &[f64]| row.iter().map(|v| format!("{v:e}")).collect::<Vec<_>>().join(",");
        let _ = writeln!(o, "run,loop,t,{}", columns(s).join(","));
        for (t, row) in tr.nominal.t.iter().zip(&tr.nominal.rows) {
            let _ = writeln!(o, "0,nominal,{t:e},{}", cells(row));
        }
        for (k, r) in s.runs.iter().enumerate() {
            for (name, run) in [(tr.mode.name(), Some(r)), ("open-loop", r.open_loop.as_deref())] {
                for (t, row) in run.iter().flat_map(|r| r.t.iter().zip(&r.rows)) {
                    let _ = writeln!(o, "{},{name},{t:e},{}", k + 1, cells(row));
                }
            }
        }
        return o;
    }
    let _ = writeln!(o, "run,t,{}", columns(s).join(","));
    for (k, r) in s.runs.iter().enumerate() {
        for (t, row) in r.t.iter().zip(&r.rows) {
            let cells: Vec<String> = row.iter().map(|v| format!("{v:e}")).collect();
            let _ = writeln!(o, "{},{t:e},{}", k + 1, cells.join(","));
        }
    }
    o
}

/// `{"runs": [{"t": [...], "x": [...], ...}]}` (tracking: each run with its `open_loop`,
/// and the `nominal`).
pub fn runs_json(s: &Simulation) -> Value {
    let cols = columns(s);
    let series = |t: &[f64], rows: &[Vec<f64>]| {
        let mut m = Map::new();
        m.insert("t".into(), json!(t));
        for (j, name) in cols.iter().enumerate() {
            m.insert(name.clone(), json!(rows.iter().map(|row| row[j]).collect::<Vec<_>>()));
        }
        m
    };
    let runs: Vec<Value> = s
        .runs
        .iter()
        .map(|r| {
            let mut m = series(&r.t, &r.rows);
            if let Some(o) = &r.open_loop {
                m.insert("open_loop".into(), Value::Object(series(&o.t, &o.rows)));
            }
            Value::Object(m)
        })
        .collect();
    match &s.tracking {
        Some(t) => json!({ "nominal": Value::Object(series(&t.nominal.t, &t.nominal.rows)), "runs": runs }),
        None => json!({ "runs": runs }),
    }
}

fn matrix_text(m: &[Vec<f64>]) -> String {
    let diagonal = m.iter().enumerate().all(|(i, r)| r.iter().enumerate().all(|(j, v)| i == j || *v == 0.0));
    if diagonal {
        let d: Vec<String> = m.iter().enumerate().map(|(i, r)| format!("{}", r[i])).collect();
        format!("diag({})", d.join(", "))
    } else {
        let rows: Vec<String> =
            m.iter().map(|r| r.iter().map(|v| format!("{v:.6}")).collect::<Vec<_>>().join(", ")).collect();
        format!("[{}]", rows.join("; "))
    }
}

fn deviation_text(d: &Deviation) -> String {
    let saturated = if d.saturated > 0.0 {
        format!("; a control held at its bound {:.1}% of the time", 100.0 * d.saturated)
    } else {
        String::new()
    };
    format!(
        "largest deviation {:.3e}, RMS {:.3e}, final-state error {:.3e}{saturated}",
        d.max, d.rms, d.final_error
    )
}

fn tracking_text(s: &Simulation, t: &TrackingSummary) -> String {
    let mut o = String::new();
    let nm = &t.nominal;
    let _ = writeln!(o, "status           {}", s.status.name());
    let _ = writeln!(
        o,
        "nominal          {} ({}), tf = {:.6}, cost = {:.6}, {} samples",
        nm.status,
        nm.method,
        nm.final_time,
        nm.cost,
        nm.t.len()
    );
    if let Some(note) = &t.note {
        let _ = writeln!(o, "note             {note}");
    }
    let _ = writeln!(o, "tracking         {}", t.mode.name());
    if let Some(d) = &t.design {
        let _ = writeln!(o, "                 Q  = {}: {}", matrix_text(&d.q), d.sources[0]);
        let _ = writeln!(o, "                 R  = {}: {}", matrix_text(&d.r), d.sources[1]);
        let _ = writeln!(o, "                 Qf = {}: {}", matrix_text(&d.qf), d.sources[2]);
        let _ = writeln!(
            o,
            "                 Riccati backward from Qf in {} steps (BDF, exact Jacobian); P ⪰ 0 at every step: {}",
            d.steps,
            if d.semidefinite { "yes" } else { "NO" }
        );
        let _ = writeln!(o, "                 K(t0) = {}", matrix_text(&d.gain_t0).replace("diag", ""));
    }
    for (c, law) in s.control_names.iter().zip(&t.laws) {
        let _ = writeln!(o, "                 {c} = {law}");
    }
    let plant: Vec<String> =
        t.plant.iter().map(|c| format!("{} = {} (model {})", c.name, c.plant, c.model)).collect();
    let _ = writeln!(
        o,
        "plant            {}",
        if plant.is_empty() { "the model".into() } else { plant.join(", ") }
    );
    match t.noise {
        Some((sigma, period, seed)) => {
            let _ = writeln!(
                o,
                "noise            σ = {sigma} on every state derivative, held {period:.6}, seed {seed}"
            );
        }
        None => {
            let _ = writeln!(o, "noise            none");
        }
    }
    let _ = writeln!(o, "runs             {} ({:.3} ms)", s.runs.len(), s.seconds * 1e3);
    for (k, r) in s.runs.iter().take(LISTED_RUNS).enumerate() {
        let stream = r.stream.map_or(String::new(), |st| format!(" (stream {st})"));
        let _ = writeln!(o, "run {:<13}from {}{stream}", k + 1, state_text(&s.state_names, &r.from));
        let line = |o: &mut String, label: &str, r: &Run| {
            let end = if r.status.finished() {
                format!("{} at t = {:.6}", r.status.name(), r.final_time)
            } else {
                format!("{} at t = {:.6} ({})", r.status.name(), r.final_time, r.message)
            };
            let dev = r.tracking.as_ref().map_or(String::new(), deviation_text);
            let _ = writeln!(o, "  {label:<15}{end}: {dev}");
        };
        line(&mut o, t.mode.name(), r);
        if let Some(ol) = &r.open_loop {
            line(&mut o, "open-loop", ol);
            if let (Some(a), Some(b)) = (&r.tracking, &ol.tracking) {
                let _ = writeln!(
                    o,
                    "  {:<15}final-state error {:.3e} of the open loop's",
                    "ratio",
                    a.final_error / b.final_error
                );
            }
        }
    }
    if s.runs.len() > LISTED_RUNS {
        let _ = writeln!(o, "                 … and {} more runs", s.runs.len() - LISTED_RUNS);
    }
    o
}

fn deviation_json(mode: TrackMode, d: Option<&Deviation>) -> Value {
    d.map_or(Value::Null, |d| {
        json!({
            "mode": mode.name(),
            "max_deviation": d.max,
            "rms_deviation": d.rms,
            "final_state_error": d.final_error,
            "saturated_fraction": d.saturated,
        })
    })
}

fn tracking_json(s: &Simulation, t: &TrackingSummary) -> Value {
    let names = &s.state_names;
    let run = |r: &Run, mode: TrackMode| {
        json!({
            "from": state_map(names, &r.from),
            "status": r.status.name(),
            "message": r.message,
            "final_time": r.final_time,
            "final_state": state_map(names, &r.final_state),
            "stream": r.stream,
            "tracking": deviation_json(mode, r.tracking.as_ref()),
        })
    };
    let runs: Vec<Value> = s
        .runs
        .iter()
        .map(|r| {
            let mut v = run(r, t.mode);
            v["open_loop"] = r.open_loop.as_ref().map_or(Value::Null, |o| run(o, TrackMode::OpenLoop));
            v
        })
        .collect();
    let nm = &t.nominal;
    json!({
        "status": s.status.name(),
        "success": s.status.succeeded(),
        "seconds": s.seconds,
        "note": t.note,
        "nominal": {
            "status": nm.status,
            "method": nm.method,
            "final_time": nm.final_time,
            "cost": nm.cost,
            "seconds": nm.seconds,
            "samples": nm.t.len(),
        },
        "tracking": {
            "mode": t.mode.name(),
            "laws": t.laws,
            "design": t.design.as_ref().map(|d| json!({
                "q": d.q,
                "r": d.r,
                "qf": d.qf,
                "q_source": d.sources[0],
                "r_source": d.sources[1],
                "qf_source": d.sources[2],
                "riccati_steps": d.steps,
                "positive_semidefinite": d.semidefinite,
                "gain_t0": d.gain_t0,
                "gains": d.gains.iter().map(|(t, k)| json!({"t": t, "k": k})).collect::<Vec<_>>(),
            })),
        },
        "plant": Value::Object(t.plant.iter().map(|c| (c.name.clone(), json!({"model": c.model, "plant": c.plant}))).collect::<Map<_, _>>()),
        "noise": t.noise.map(|(sigma, period, seed)| json!({"sigma": sigma, "period": period, "seed": seed})),
        "runs": runs,
    })
}

//! Flat outputs, their derivatives, the maps and their check: text, LaTeX and JSON.

use crate::flatness::{FlatDerivation, Identity, SingularKind, Singularity};
use crate::model::{Ocp, derivative_name};
use crate::pipeline::Flatness;
use crate::symbolic::{Arena, print::latex_name};
use serde_json::{Value, json};
use std::fmt::Write;

fn kind_text(k: SingularKind) -> &'static str {
    match k {
        SingularKind::Denominator => "a denominator",
        SingularKind::Angle => "an angle's sides (atan2)",
        SingularKind::Root => "a square root",
        SingularKind::Log => "a logarithm",
    }
}

/// The condition a singularity puts on the jet, as text.
pub fn condition(a: &Arena, s: &Singularity) -> String {
    let e = a.text(s.expr);
    match s.kind {
        SingularKind::Root | SingularKind::Log => format!("{e} > 0"),
        _ => format!("{e} != 0"),
    }
}

fn target_name(d: &FlatDerivation, s: &Singularity) -> String {
    d.map_of(s.target).map_or(String::new(), |m| m.name.clone())
}

/// A flat system without a cost: its problem lines and the flatness sections.
pub fn flat_system_text(a: &Arena, p: &Ocp, f: &Flatness) -> String {
    let mut o = String::new();
    let _ = writeln!(o, "Flat system{}", p.name.as_ref().map_or(String::new(), |n| format!(" {n}")));
    let tf = p.tf.label();
    let _ = writeln!(o, "  time       {} in [{}, {tf}]", p.time_name, p.t0_label);
    for (s, &fx) in p.states.iter().zip(&p.dynamics) {
        let _ = writeln!(o, "  dynamics   {}' = {}", s.name, a.text(fx));
    }
    o.push('\n');
    o.push_str(&text(a, p, f));
    o
}

/// The flatness sections.
pub fn text(a: &Arena, p: &Ocp, f: &Flatness) -> String {
    let d = &f.derivation;
    let flat = p.flat.as_ref().expect("flat outputs");
    let mut o = String::new();
    let _ = writeln!(o, "Flat outputs");
    for (out, info) in flat.outputs.iter().zip(&d.outputs) {
        let _ = writeln!(o, "  {} = {}   (order {})", out.name, a.text(out.expr), info.order);
    }
    let _ = writeln!(o, "\nDerivatives along the dynamics");
    for info in &d.outputs {
        for (k, &e) in info.lie.iter().enumerate() {
            let _ = writeln!(o, "  {} = {}", derivative_name(&info.name, k), a.text(e));
        }
    }
    let _ = writeln!(o, "\nMaps");
    let width = d.maps.iter().map(|m| m.name.len()).max().unwrap_or(0);
    for m in &d.maps {
        let how = if m.given.is_some() { "given" } else { "derived" };
        let _ = writeln!(o, "  {:<width$} = {}   ({how})", m.name, a.text(m.expr));
    }
    if !d.singular.is_empty() {
        let _ = writeln!(o, "\nDefined where");
        for s in &d.singular {
            let _ = writeln!(
                o,
                "  {}   ({} in the map of {})",
                condition(a, s),
                kind_text(s.kind),
                target_name(d, s)
            );
        }
    }
    let _ = writeln!(o, "\nCheck of the maps");
    for r in &d.residuals {
        let what = match r.of {
            Identity::Dynamics(j) => format!("d/dt {} = {}", p.states[j].name, a.text(p.dynamics[j])),
            Identity::Output(i) => format!("{} = {}", flat.outputs[i].name, a.text(flat.outputs[i].expr)),
        };
        let how = if r.proved { "proved" } else { "checked numerically" };
        let _ = writeln!(o, "  {what}   {how}");
    }
    let _ = writeln!(
        o,
        "  largest residual {:.1e} at {} random points of the jet",
        f.check.max_residual, f.check.samples
    );
    o
}

pub fn latex(a: &Arena, p: &Ocp, f: &Flatness) -> String {
    let d = &f.derivation;
    let flat = p.flat.as_ref().expect("flat outputs");
    let mut o = String::new();
    let _ = writeln!(o, "\n\\paragraph{{Flat outputs}}");
    let _ = writeln!(o, "\\begin{{align*}}");
    let mut lines: Vec<String> = Vec::new();
    for (out, info) in flat.outputs.iter().zip(&d.outputs) {
        for (k, &e) in info.lie.iter().enumerate() {
            lines.push(format!("{} &= {}", latex_name(&derivative_name(&out.name, k)), a.latex(e)));
        }
    }
    let _ = writeln!(o, "{}", lines.join(" \\\\\n"));
    let _ = writeln!(o, "\\end{{align*}}");
    let _ = writeln!(o, "\\paragraph{{Maps}}");
    let _ = writeln!(o, "\\begin{{align*}}");
    let lines: Vec<String> = d
        .maps
        .iter()
        .map(|m| {
            let how = if m.given.is_some() { "given" } else { "derived" };
            format!("{} &= {} && \\text{{{how}}}", latex_name(&m.name), a.latex(m.expr))
        })
        .collect();
    let _ = writeln!(o, "{}", lines.join(" \\\\\n"));
    let _ = writeln!(o, "\\end{{align*}}");
    let proved = d.residuals.iter().filter(|r| r.proved).count();
    let _ = writeln!(
        o,
        "Check: {proved} of {} identities proved by simplification; largest residual ${:.1e}$ at {} random points.",
        d.residuals.len(),
        f.check.max_residual,
        f.check.samples
    );
    o
}

pub fn json(a: &super::definitions::Texts, p: &Ocp, f: &Flatness) -> Value {
    let d = &f.derivation;
    let flat = p.flat.as_ref().expect("flat outputs");
    let outputs: Vec<Value> = flat
        .outputs
        .iter()
        .zip(&d.outputs)
        .map(|(out, info)| {
            json!({
                "name": out.name,
                "expr": a.text(out.expr),
                "order": info.order,
                "derivatives": info.lie.iter().map(|&e| a.text(e)).collect::<Vec<_>>(),
            })
        })
        .collect();
    let maps: serde_json::Map<String, Value> = d
        .maps
        .iter()
        .map(|m| (m.name.clone(), json!({ "expr": a.text(m.expr), "given": m.given.is_some() })))
        .collect();
    let singular: Vec<Value> = d
        .singular
        .iter()
        .map(|s| json!({ "map": target_name(d, s), "condition": condition(a, s) }))
        .collect();
    let identities: Vec<Value> = d
        .residuals
        .iter()
        .map(|r| {
            let of = match r.of {
                Identity::Dynamics(j) => json!({ "dynamics": p.states[j].name }),
                Identity::Output(i) => json!({ "output": flat.outputs[i].name }),
            };
            json!({ "of": of, "proved": r.proved })
        })
        .collect();
    let bv = |v: &[Option<crate::model::Condition>]| -> Value {
        Value::Object(
            p.controls
                .iter()
                .zip(v)
                .filter_map(|(c, v)| v.as_ref().map(|v| (c.name.clone(), Value::String(a.text(v.value)))))
                .collect(),
        )
    };
    json!({
        "outputs": outputs,
        "maps": maps,
        "singular": singular,
        "identities": identities,
        "map_check": {
            "proved": f.check.proved,
            "max_residual": f.check.max_residual,
            "samples": f.check.samples,
        },
        "control_initial": bv(&flat.control_initial),
        "control_final": bv(&flat.control_final),
    })
}

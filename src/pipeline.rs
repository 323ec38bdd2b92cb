//! The front of the pipeline as one call: bytes → text → checked problem → derivations.
//!
//! The model is the hub: a problem that checks is always [`Compiled`], and each method's
//! derivation is its own result, so a problem the indirect method cannot treat still
//! compiles and says why.

use crate::closed_loop::{ClosedLoopDerivation, derive_closed_loop};
use crate::derive::{self, Derivation, StaticDerivation};
use crate::diagnostic::{Diagnostic, Span, has_errors};
use crate::flatness::{FlatDerivation, Identity, derive_flatness};
use crate::model::{self, ClosedLoop, Ocp, Problem, StaticProblem};
use crate::numeric::flat::{MapCheck, MapFailure, MapIdentities};
use crate::symbolic::Arena;
use crate::syntax;

/// An optimal control problem after the front end, with its indirect derivation (or the
/// diagnostics that say why the indirect method cannot treat it).
#[derive(Clone)]
pub struct CompiledOcp {
    pub arena: Arena,
    pub problem: Ocp,
    pub indirect: Result<Derivation, Vec<Diagnostic>>,
    /// With `flat` outputs: their maps, checked.
    pub flatness: Option<Flatness>,
}

/// Flat outputs' maps with their check.
#[derive(Clone)]
pub struct Flatness {
    pub derivation: FlatDerivation,
    pub check: MapCheck,
}

/// A flat system without a cost: planned only.
#[derive(Clone)]
pub struct CompiledFlat {
    pub arena: Arena,
    pub problem: Ocp,
    pub flatness: Flatness,
}

/// A static problem with its Lagrange conditions.
#[derive(Clone)]
pub struct CompiledStatic {
    pub arena: Arena,
    pub problem: StaticProblem,
    pub derivation: StaticDerivation,
}

/// A closed-loop system with its closed-loop dynamics and Lyapunov derivative.
#[derive(Clone)]
pub struct CompiledClosedLoop {
    pub arena: Arena,
    pub problem: ClosedLoop,
    pub derivation: ClosedLoopDerivation,
}

/// A problem that went through the front end and every derivation that applies to it.
// One value per compilation: the size difference of the variants does not matter.
#[allow(clippy::large_enum_variant)]
#[derive(Clone)]
pub enum Compiled {
    Ocp(CompiledOcp),
    Static(CompiledStatic),
    ClosedLoop(CompiledClosedLoop),
    Flat(CompiledFlat),
}

impl Compiled {
    pub fn arena(&self) -> &Arena {
        match self {
            Compiled::Ocp(c) => &c.arena,
            Compiled::Static(c) => &c.arena,
            Compiled::ClosedLoop(c) => &c.arena,
            Compiled::Flat(c) => &c.arena,
        }
    }

    /// The diagnostics of the derivations (empty when each one succeeded).
    pub fn derivation_diagnostics(&self) -> &[Diagnostic] {
        match self {
            Compiled::Ocp(CompiledOcp { indirect: Err(d), .. }) => d,
            _ => &[],
        }
    }
}

/// Decodes a file's bytes; invalid UTF-8 gets a diagnostic at the first bad byte, and the
/// returned text (lossily decoded) can still be used to render it.
pub fn decode(bytes: &[u8]) -> (String, Option<Diagnostic>) {
    match std::str::from_utf8(bytes) {
        Ok(s) => (s.to_string(), None),
        Err(e) => {
            let at = e.valid_up_to();
            let lossy = String::from_utf8_lossy(bytes).into_owned();
            // The replacement character takes 3 bytes in the lossy text; point at it.
            let start = lossy.char_indices().map(|(i, _)| i).find(|&i| i >= at).unwrap_or(lossy.len());
            let end = lossy[start..].chars().next().map_or(start, |c| start + c.len_utf8());
            let d = Diagnostic::error(Span::new(start, end), "the file is not valid UTF-8")
                .with_label("invalid byte here")
                .with_hint("save the file as UTF-8");
            (lossy, Some(d))
        }
    }
}

/// Parses and checks a source text: the problem, or the diagnostics that prevent it.
/// Warnings come back in both cases.
pub fn check(src: &str) -> (Option<(Arena, Problem)>, Vec<Diagnostic>) {
    let stmts = match syntax::parse_file(src) {
        Ok(s) => s,
        Err(d) => return (None, vec![d]),
    };
    let mut arena = Arena::new();
    let (problem, diags) = model::check(src, &stmts, &mut arena);
    match problem {
        Some(p) if !has_errors(&diags) => (Some((arena, p)), diags),
        _ => (None, diags),
    }
}

/// The whole front end and the derivations. Never panics on any input. The diagnostics
/// returned are the front end's; a derivation's own are in [`Compiled`]
/// ([`Compiled::derivation_diagnostics`]).
pub fn compile(src: &str) -> (Option<Compiled>, Vec<Diagnostic>) {
    let (checked, diags) = check(src);
    let Some((mut arena, problem)) = checked else { return (None, diags) };
    let mut diags = diags;
    let compiled = match problem {
        Problem::Flat(problem) => {
            let Some(flatness) = flatness(&problem, &mut arena, &mut diags) else { return (None, diags) };
            Compiled::Flat(CompiledFlat { arena, problem, flatness })
        }
        Problem::Ocp(problem) => {
            let flatness = match problem.flat {
                Some(_) => match flatness(&problem, &mut arena, &mut diags) {
                    Some(f) => Some(f),
                    None => return (None, diags),
                },
                None => None,
            };
            let indirect = derive::derive_ocp(&problem, &mut arena).map_err(as_warnings);
            Compiled::Ocp(CompiledOcp { arena, problem, indirect, flatness })
        }
        Problem::Static(problem) => {
            let derivation = derive::derive_static(&problem, &mut arena);
            Compiled::Static(CompiledStatic { arena, problem, derivation })
        }
        Problem::ClosedLoop(problem) => {
            let derivation = derive_closed_loop(&problem, &mut arena);
            Compiled::ClosedLoop(CompiledClosedLoop { arena, problem, derivation })
        }
    };
    (Some(compiled), diags)
}

/// Points at which the flat maps' identities are sampled.
pub const MAP_SAMPLES: usize = 1000;

/// The flat maps derived and checked; `None` with the diagnostics added when the outputs
/// are not flat, a map could not be derived or a map is wrong.
fn flatness(p: &Ocp, arena: &mut Arena, diags: &mut Vec<Diagnostic>) -> Option<Flatness> {
    let derivation = match derive_flatness(p, arena) {
        Ok(d) => d,
        Err(ds) => {
            diags.extend(ds);
            return None;
        }
    };
    let identities = match MapIdentities::new(arena, &derivation, p.time) {
        Ok(t) => t,
        Err(e) => {
            let span = p.flat.as_ref().map_or(Span::default(), |f| f.span);
            diags
                .push(Diagnostic::error(span, format!("a flat map uses `{}`, which has no value", e.symbol)));
            return None;
        }
    };
    let t1 = match &p.tf {
        model::FinalTime::Fixed { value, .. } => *value,
        model::FinalTime::Free { .. } => p.t0_value + 1.0,
    };
    let check = identities.check((p.t0_value, t1), MAP_SAMPLES, 1);
    if let Some(f) = &check.failure {
        diags.push(map_failure(p, arena, &derivation, f));
        return None;
    }
    Some(Flatness { derivation, check })
}

/// A wrong map: the identity that fails, where, and the maps involved.
fn map_failure(p: &Ocp, arena: &Arena, d: &FlatDerivation, f: &MapFailure) -> Diagnostic {
    let flat = p.flat.as_ref().expect("flat outputs");
    let point: Vec<String> = f.point.iter().map(|(n, v)| format!("{n} = {v:.3}")).collect();
    let (span, what, lhs_text, rhs_text) = match f.of {
        Identity::Dynamics(j) => {
            let st = &p.states[j];
            (
                p.dynamics_spans[j],
                format!(
                    "the flat maps do not satisfy the dynamics `{}' = {}`",
                    st.name,
                    arena.text(p.dynamics[j])
                ),
                format!("d/dt of the map of {}", st.name),
                "the right-hand side on the maps".to_string(),
            )
        }
        Identity::Output(i) => {
            let o = &flat.outputs[i];
            (
                o.span,
                format!(
                    "the flat maps do not reproduce the flat output `{}` = {}",
                    o.name,
                    arena.text(o.expr)
                ),
                format!("{} on the maps", arena.text(o.expr)),
                o.name.clone(),
            )
        }
    };
    let mut diag = Diagnostic::error(span, what).with_label("does not hold on the maps").with_hint(format!(
        "at {}: {lhs_text} = {:.6}, {rhs_text} = {:.6}; check the flatmap lines",
        point.join(", "),
        f.lhs,
        f.rhs
    ));
    for m in &d.maps {
        if let Some(s) = m.given {
            diag = diag.with_secondary(s, format!("the map of {}", m.name));
        }
    }
    diag
}

/// What the indirect method cannot treat is no error of the file: the direct method takes
/// every optimal control problem.
fn as_warnings(ds: Vec<Diagnostic>) -> Vec<Diagnostic> {
    ds.into_iter()
        .map(|mut d| {
            d.severity = crate::diagnostic::Severity::Warning;
            d
        })
        .collect()
}

/// Every diagnostic of a source text: the front end's and the derivations' (`ocp check`).
/// An optimal control problem's derivation is run without the BVP's Jacobians, which no
/// diagnostic needs.
pub fn diagnostics(src: &str) -> Vec<Diagnostic> {
    let (checked, mut diags) = check(src);
    match checked {
        Some((mut arena, Problem::Ocp(problem))) => {
            if problem.flat.is_none() || flatness(&problem, &mut arena, &mut diags).is_some() {
                diags.extend(as_warnings(derive::indirect_diagnostics(&problem, &mut arena)));
            }
            diags
        }
        Some(_) => {
            let (compiled, mut diags) = compile(src);
            if let Some(c) = compiled {
                diags.extend(c.derivation_diagnostics().iter().cloned());
            }
            diags
        }
        None => diags,
    }
}

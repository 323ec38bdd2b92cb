//! ocp: a language and compiler for optimal control problems.
//!
//! The pipeline, one module per stage (see ARCHITECTURE.md):
//! [`syntax`] (text → AST) → [`model`] (AST → checked problem in the symbolic arena) →
//! [`derive`] (necessary conditions → BVP) → [`output`] (text, LaTeX, JSON).
//! [`symbolic`] is the expression core every stage after the front end works in.
//! Only `main.rs` does IO.

pub mod derive;
pub mod diagnostic;
pub mod model;
pub mod numeric;
pub mod output;
pub mod repl;
pub mod solve;
pub mod solve_static;
pub mod solver;
pub mod symbolic;
pub mod syntax;

use derive::Derived;
use diagnostic::{Diagnostic, Span, has_errors};
use model::Problem;
use symbolic::Arena;

/// A problem that went through the whole front end and the derivation.
#[derive(Clone)]
pub struct Compiled {
    pub arena: Arena,
    pub problem: Problem,
    pub derived: Derived,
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
            let start = lossy[..].char_indices().map(|(i, _)| i).find(|&i| i >= at).unwrap_or(lossy.len());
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

/// The whole pipeline up to the derived BVP. Never panics on any input.
pub fn compile(src: &str) -> (Option<Compiled>, Vec<Diagnostic>) {
    let (checked, mut diags) = check(src);
    let Some((mut arena, problem)) = checked else { return (None, diags) };
    match derive::derive(&problem, &mut arena) {
        Ok(derived) => (Some(Compiled { arena, problem, derived }), diags),
        Err(errs) => {
            diags.extend(errs);
            (None, diags)
        }
    }
}

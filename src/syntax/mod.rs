//! Syntax: the pest grammar (`grammar/ocp.pest`) and the typed AST built from it.
//!
//! Architecture invariant: parsing returns an AST or a diagnostic and never panics, whatever
//! the input (including deep nesting, which is rejected before pest recurses into it).

pub mod ast;
mod parse;

pub use parse::{KEYWORDS, MAX_NESTING, parse_expr, parse_file};

//! The REPL's symbolic calculator: `diff(e, x)`, `simplify(e)`, `expand(e)`,
//! `subs(e, x = v, …)`, or a plain expression, printed simplified and evaluated when it is
//! constant (with the problem's constants).

use super::Reply;
use crate::diagnostic::render;
use crate::model::lower_free;
use crate::symbolic::{Arena, ExprId, eval};
use rustc_hash::FxHashMap;

pub(super) const FUNCTIONS: [&str; 4] = ["diff", "simplify", "expand", "subs"];

/// Splits `a, b(c, d), e` at its top-level commas.
fn arguments(inner: &str) -> Vec<&str> {
    let mut args = Vec::new();
    let (mut depth, mut start) = (0i32, 0usize);
    for (i, c) in inner.char_indices() {
        match c {
            '(' | '[' => depth += 1,
            ')' | ']' => depth -= 1,
            ',' if depth == 0 => {
                args.push(&inner[start..i]);
                start = i + 1;
            }
            _ => {}
        }
    }
    args.push(&inner[start..]);
    args
}

fn lower(arena: &mut Arena, s: &str) -> Result<ExprId, Reply> {
    lower_free(s.trim(), arena).map_err(|d| Reply::err(render(&[d], "<input>", s.trim())))
}

fn apply(arena: &mut Arena, head: &str, args: &[&str], src: &str) -> Result<ExprId, Reply> {
    Ok(match (head, args) {
        ("diff", [e, var]) => {
            let e = lower(arena, e)?;
            let s = arena.symbol(var.trim());
            arena.diff(e, s)
        }
        ("simplify", [e]) => {
            let e = lower(arena, e)?;
            arena.tidy(e)
        }
        ("expand", [e]) => {
            let e = lower(arena, e)?;
            arena.expand(e)
        }
        ("subs", [e, rest @ ..]) if !rest.is_empty() => {
            let mut e = lower(arena, e)?;
            for a in rest {
                let Some((name, value)) = a.split_once('=') else {
                    return Err(Reply::err("subs(e, x = value, …)"));
                };
                let v = lower(arena, value)?;
                let s = arena.symbol(name.trim());
                e = arena.subs_one(e, s, v);
            }
            e
        }
        ("", _) => lower(arena, src)?,
        _ => return Err(Reply::err("usage: diff(e, x), simplify(e), expand(e), subs(e, x = value)")),
    })
}

/// Evaluates one calculator input; `constants` are the problem's, by name.
pub(super) fn calculator(constants: &[(String, f64)], src: &str) -> Reply {
    let mut arena = Arena::new();
    let mut values = FxHashMap::default();
    for (name, v) in constants {
        let s = arena.symbol(name);
        values.insert(s, *v);
    }
    let pi = arena.symbol("pi");
    values.insert(pi, std::f64::consts::PI);
    let (head, inner) = match src.split_once('(') {
        Some((h, rest)) if FUNCTIONS.contains(&h.trim()) => {
            (h.trim(), rest.strip_suffix(')').unwrap_or(rest))
        }
        _ => ("", src),
    };
    let e = match apply(&mut arena, head, &arguments(inner), src) {
        Ok(e) => e,
        Err(r) => return r,
    };
    let text = arena.text(e);
    match eval(&arena, e, &|s| values.get(&s).copied()) {
        Some(v) if arena.as_num(e).is_none() => Reply::ok(format!("{text} = {v}")),
        _ => Reply::ok(text),
    }
}

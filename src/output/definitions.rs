//! Shared subexpressions named once: the JSON's `definitions` table, and the "where"
//! lines of the text and LaTeX forms.
//!
//! A derivation is a DAG; printed as trees its Jacobians can be exponentially larger (every
//! entry repeats the subexpressions it shares with the others). The JSON builder asks
//! [`Texts::text`] for each expression and gets a placeholder; [`Texts::finish`] then names
//! every subexpression that more than one expression uses and is not small (`_s1`, `_s2`, … in
//! the order they can be evaluated), prints each definition and each expression with the
//! names in place, and fills the placeholders in. The output is within a constant factor
//! of the DAG's size.

use crate::symbolic::{Arena, ExprId, Node};
use rustc_hash::FxHashMap;
use serde_json::{Value, json};
use std::cell::RefCell;

/// In JSON a subexpression used more than once is named when its tree has at least this
/// many nodes; smaller ones (`cos(theta)`, `2*x`) are clearer written out, and repeating
/// them costs at most this factor.
pub const MIN_NAMED_SIZE: u64 = 12;
/// The same for the text and LaTeX forms, which people read: only what would otherwise
/// repeat long expressions is named (none of the bundled examples).
pub const MIN_NAMED_SIZE_READ: u64 = 200;

const OPEN: char = '\u{1}';
const CLOSE: char = '\u{2}';

/// Expression texts for one document; dereferences to the arena for everything else.
pub struct Texts<'a> {
    arena: &'a Arena,
    roots: RefCell<Vec<ExprId>>,
}

impl std::ops::Deref for Texts<'_> {
    type Target = Arena;
    fn deref(&self) -> &Arena {
        self.arena
    }
}

/// How the names and expressions of a document are written.
#[derive(Copy, Clone)]
pub enum Style {
    Json,
    Text,
    Latex,
}

impl Style {
    fn min_size(self) -> u64 {
        match self {
            Style::Json => MIN_NAMED_SIZE,
            _ => MIN_NAMED_SIZE_READ,
        }
    }

    fn prefix(self) -> &'static str {
        match self {
            Style::Latex => "S",
            _ => "_s",
        }
    }

    fn print(self, a: &Arena, e: ExprId) -> String {
        match self {
            Style::Latex => a.latex(e),
            _ => a.text(e),
        }
    }
}

/// A named subexpression: its name as the style writes it, and its expression.
pub struct Definition {
    pub name: String,
    pub expr: String,
}

impl<'a> Texts<'a> {
    pub fn new(arena: &'a Arena) -> Self {
        Texts { arena, roots: RefCell::new(Vec::new()) }
    }

    /// A placeholder for `e`, filled in by `finish` (it may stand inside a longer string).
    pub fn text(&self, e: ExprId) -> String {
        let mut roots = self.roots.borrow_mut();
        roots.push(e);
        format!("{OPEN}{}{CLOSE}", roots.len() - 1)
    }

    /// The same placeholder: the style given to `finish` decides the form.
    pub fn latex(&self, e: ExprId) -> String {
        self.text(e)
    }

    /// Fills the placeholders in `v` and returns the definitions they refer to, as
    /// `[{"name", "expr"}]` in evaluation order.
    pub fn finish(self, v: &mut Value) -> Value {
        let (texts, definitions) = self.resolve(Style::Json);
        fill(v, &texts);
        Value::Array(definitions.into_iter().map(|d| json!({ "name": d.name, "expr": d.expr })).collect())
    }

    /// Fills the placeholders in `s` and returns the definitions they refer to.
    pub fn finish_str(self, s: &str, style: Style) -> (String, Vec<Definition>) {
        let (texts, definitions) = self.resolve(style);
        (fill_str(s, &texts), definitions)
    }

    /// The text of every placeholder, and the definitions in evaluation order.
    fn resolve(self, style: Style) -> (Vec<String>, Vec<Definition>) {
        let roots = self.roots.into_inner();
        let (order, refs, size) = census(self.arena, &roots);
        let mut arena = self.arena.clone();
        let mut new: FxHashMap<ExprId, ExprId> = FxHashMap::default();
        let mut full: FxHashMap<ExprId, ExprId> = FxHashMap::default();
        let mut definitions = Vec::new();
        for e in order {
            let node = arena.node(e).clone();
            let rebuilt = match node {
                Node::Num(_) | Node::Sym(_) => e,
                node => {
                    let node = arena.map_children(node, |_, c| new[&c]);
                    arena.build(node)
                }
            };
            let named = refs.get(&e).is_some_and(|&n| n >= 2) && size[&e] >= style.min_size();
            let id = if named {
                let name = arena.fresh_name(&format!("{}{}", style.prefix(), definitions.len() + 1));
                let s = arena.symbol(&name);
                let v = arena.var(s);
                definitions
                    .push(Definition { name: style.print(&arena, v), expr: style.print(&arena, rebuilt) });
                full.insert(e, rebuilt);
                v
            } else {
                rebuilt
            };
            new.insert(e, id);
        }
        // A top-level expression is written out itself (`control_law.u` reads as the law),
        // with its shared parts named.
        let texts = roots.iter().map(|r| style.print(&arena, *full.get(r).unwrap_or(&new[r]))).collect();
        (texts, definitions)
    }
}

/// The distinct nodes under `roots` children first, how many distinct parents use each,
/// and the size of each as a tree (saturating).
fn census(a: &Arena, roots: &[ExprId]) -> (Vec<ExprId>, FxHashMap<ExprId, u32>, FxHashMap<ExprId, u64>) {
    let mut refs: FxHashMap<ExprId, u32> = FxHashMap::default();
    let mut size: FxHashMap<ExprId, u64> = FxHashMap::default();
    let mut order = Vec::new();
    // Iterative post-order: (node, children pushed).
    let mut stack: Vec<(ExprId, bool)> = roots.iter().rev().map(|&r| (r, false)).collect();
    while let Some((e, expanded)) = stack.pop() {
        if size.contains_key(&e) {
            continue;
        }
        let children = children(a, e);
        if expanded {
            let s = children.iter().fold(1u64, |acc, c| acc.saturating_add(size[c]));
            size.insert(e, s);
            order.push(e);
            for c in children {
                *refs.entry(c).or_default() += 1;
            }
        } else {
            stack.push((e, true));
            stack.extend(children.iter().filter(|c| !size.contains_key(c)).map(|&c| (c, false)));
        }
    }
    (order, refs, size)
}

fn children(a: &Arena, e: ExprId) -> Vec<ExprId> {
    match a.node(e) {
        Node::Num(_) | Node::Sym(_) => Vec::new(),
        Node::Add(v) | Node::Mul(v) | Node::Call(_, v) => v.to_vec(),
        Node::Pow(b, x) => vec![*b, *x],
    }
}

/// Replaces every placeholder in the strings of `v` by its text.
fn fill(v: &mut Value, texts: &[String]) {
    match v {
        Value::String(s) if s.contains(OPEN) => *s = fill_str(s, texts),
        Value::Array(xs) => xs.iter_mut().for_each(|x| fill(x, texts)),
        Value::Object(m) => m.values_mut().for_each(|x| fill(x, texts)),
        _ => {}
    }
}

fn fill_str(s: &str, texts: &[String]) -> String {
    let mut out = String::with_capacity(s.len());
    let mut rest = s;
    while let Some(i) = rest.find(OPEN) {
        out.push_str(&rest[..i]);
        let after = &rest[i + OPEN.len_utf8()..];
        let j = after.find(CLOSE).unwrap_or(after.len());
        match after[..j].parse::<usize>().ok().and_then(|k| texts.get(k)) {
            Some(t) => out.push_str(t),
            None => out.push_str(&after[..j]),
        }
        rest = after.get(j + CLOSE.len_utf8()..).unwrap_or("");
    }
    out.push_str(rest);
    out
}

//! The canonical order of expressions: numbers first, then by base (symbols in creation
//! order, then calls, powers, products, sums), then by exponent.

use super::{Arena, ExprId, Node};
use std::cmp::Ordering;

fn rank(n: &Node) -> u8 {
    match n {
        Node::Num(_) => 0,
        Node::Sym(_) => 1,
        Node::Call(..) => 2,
        Node::Pow(..) => 3,
        Node::Mul(_) => 4,
        Node::Add(_) => 5,
    }
}

fn base_exp(a: &Arena, e: ExprId) -> (ExprId, Option<ExprId>) {
    match a.node(e) {
        Node::Pow(b, x) => (*b, Some(*x)),
        _ => (e, None),
    }
}

fn cmp_exponent(a: &Arena, x: Option<ExprId>, y: Option<ExprId>) -> Ordering {
    let num = |e: Option<ExprId>| e.map_or(Some(1.0), |e| a.as_num(e));
    match (num(x), num(y)) {
        (Some(p), Some(q)) => p.total_cmp(&q),
        (Some(_), None) => Ordering::Less,
        (None, Some(_)) => Ordering::Greater,
        (None, None) => match (x, y) {
            (Some(p), Some(q)) => cmp_expr(a, p, q),
            _ => Ordering::Equal,
        },
    }
}

fn cmp_lists(a: &Arena, x: &[ExprId], y: &[ExprId]) -> Ordering {
    for (&p, &q) in x.iter().zip(y) {
        let o = cmp_expr(a, p, q);
        if o != Ordering::Equal {
            return o;
        }
    }
    x.len().cmp(&y.len())
}

fn cmp_base(a: &Arena, x: ExprId, y: ExprId) -> Ordering {
    if x == y {
        return Ordering::Equal;
    }
    let (nx, ny) = (a.node(x), a.node(y));
    match (nx, ny) {
        (Node::Num(p), Node::Num(q)) => f64::from_bits(*p).total_cmp(&f64::from_bits(*q)),
        (Node::Sym(p), Node::Sym(q)) => p.cmp(q),
        (Node::Call(f, u), Node::Call(g, v)) => f.cmp(g).then_with(|| cmp_lists(a, u, v)),
        (Node::Pow(b, e), Node::Pow(c, f)) => cmp_expr(a, *b, *c).then_with(|| cmp_expr(a, *e, *f)),
        (Node::Mul(u), Node::Mul(v)) => {
            cmp_lists(a, monomial(a, u), monomial(a, v)).then_with(|| cmp_lists(a, u, v))
        }
        (Node::Add(u), Node::Add(v)) => cmp_lists(a, u, v),
        _ => rank(nx).cmp(&rank(ny)),
    }
}

/// The factors of a product without its leading numeric coefficient.
fn monomial<'a>(a: &Arena, fs: &'a [ExprId]) -> &'a [ExprId] {
    match fs.first() {
        Some(&f) if a.as_num(f).is_some() => &fs[1..],
        _ => fs,
    }
}

pub(super) fn cmp_expr(a: &Arena, x: ExprId, y: ExprId) -> Ordering {
    if x == y {
        return Ordering::Equal;
    }
    match (a.node(x), a.node(y)) {
        (Node::Num(p), Node::Num(q)) => return f64::from_bits(*p).total_cmp(&f64::from_bits(*q)),
        (Node::Num(_), _) => return Ordering::Less,
        (_, Node::Num(_)) => return Ordering::Greater,
        _ => {}
    }
    let (bx, ex) = base_exp(a, x);
    let (by, ey) = base_exp(a, y);
    cmp_base(a, bx, by).then_with(|| cmp_exponent(a, ex, ey))
}

/// Order of the terms of a sum: by their monomials (coefficients ignored), numbers last.
pub(super) fn cmp_terms(a: &Arena, x: ExprId, y: ExprId) -> Ordering {
    let factors = |e: ExprId| -> Vec<ExprId> {
        match a.node(e) {
            Node::Mul(fs) => monomial(a, fs).to_vec(),
            Node::Num(_) => Vec::new(),
            _ => vec![e],
        }
    };
    let (fx, fy) = (factors(x), factors(y));
    match (fx.is_empty(), fy.is_empty()) {
        (true, false) => return Ordering::Greater,
        (false, true) => return Ordering::Less,
        _ => {}
    }
    cmp_lists(a, &fx, &fy).then_with(|| cmp_expr(a, x, y))
}

//! Substitution of symbols by expressions, and smoothing of kinks; both are rules of the
//! one bottom-up rewrite.

use super::{Arena, ExprId, Func, Node, Sym};
use rustc_hash::FxHashMap;

impl Arena {
    /// `e` with every symbol in `map` replaced, re-simplified.
    pub fn subs(&mut self, e: ExprId, map: &FxHashMap<Sym, ExprId>) -> ExprId {
        if map.is_empty() {
            return e;
        }
        self.rewrite(e, &mut |a, node| match node {
            Node::Sym(s) if map.contains_key(&s) => map[&s],
            node => a.build(node),
        })
    }

    pub fn subs_one(&mut self, e: ExprId, s: Sym, by: ExprId) -> ExprId {
        let mut map = FxHashMap::default();
        map.insert(s, by);
        self.subs(e, &map)
    }

    /// `e` with its kinks smoothed at scale `eps`: `sign(x) → tanh(x/eps)`,
    /// `abs(x) → x*tanh(x/eps)`, `min/max(a, b) → (a + b ∓ sqrt((a - b)^2 + eps^2))/2`.
    /// Used for continuation on bang-bang and clamped control laws.
    pub fn smooth(&mut self, e: ExprId, eps: f64) -> ExprId {
        self.rewrite(e, &mut |a, node| match node {
            Node::Call(Func::Sign, v) => {
                let inv = a.num(1.0 / eps);
                let x = a.mul2(inv, v[0]);
                a.call1(Func::Tanh, x)
            }
            // x*tanh(x/eps), consistent with sign: x*sign(x) = abs(x) is folded early.
            Node::Call(Func::Abs, v) => {
                let inv = a.num(1.0 / eps);
                let x = a.mul2(inv, v[0]);
                let t = a.call1(Func::Tanh, x);
                a.mul2(v[0], t)
            }
            Node::Call(f @ (Func::Min | Func::Max), v) => {
                let d = a.sub(v[0], v[1]);
                let d2 = a.powi(d, 2);
                let e2 = a.num(eps * eps);
                let s = a.add2(d2, e2);
                let root = a.sqrt(s);
                let c = a.num(if f == Func::Max { 0.5 } else { -0.5 });
                let half = a.num(0.5);
                let sum = a.add2(v[0], v[1]);
                let mean = a.mul2(half, sum);
                let dev = a.mul2(c, root);
                a.add2(mean, dev)
            }
            node => a.build(node),
        })
    }
}

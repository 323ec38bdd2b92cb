//! Substitution of symbols by expressions.

use super::{Arena, ExprId, Node, Sym};
use rustc_hash::FxHashMap;

impl Arena {
    /// `e` with every symbol in `map` replaced, re-simplified.
    pub fn subs(&mut self, e: ExprId, map: &FxHashMap<Sym, ExprId>) -> ExprId {
        if map.is_empty() {
            return e;
        }
        let mut memo = FxHashMap::default();
        self.subs_memo(e, map, &mut memo)
    }

    pub fn subs_one(&mut self, e: ExprId, s: Sym, by: ExprId) -> ExprId {
        let mut map = FxHashMap::default();
        map.insert(s, by);
        self.subs(e, &map)
    }

    fn subs_memo(
        &mut self,
        e: ExprId,
        map: &FxHashMap<Sym, ExprId>,
        memo: &mut FxHashMap<ExprId, ExprId>,
    ) -> ExprId {
        if let Some(&r) = memo.get(&e) {
            return r;
        }
        let r = match self.node(e).clone() {
            Node::Num(_) => e,
            Node::Sym(s) => map.get(&s).copied().unwrap_or(e),
            Node::Add(ts) => {
                let v: Vec<ExprId> = ts.iter().map(|&t| self.subs_memo(t, map, memo)).collect();
                self.add(&v)
            }
            Node::Mul(fs) => {
                let v: Vec<ExprId> = fs.iter().map(|&t| self.subs_memo(t, map, memo)).collect();
                self.mul(&v)
            }
            Node::Pow(b, x) => {
                let b = self.subs_memo(b, map, memo);
                let x = self.subs_memo(x, map, memo);
                self.pow(b, x)
            }
            Node::Call(f, args) => {
                let v: Vec<ExprId> = args.iter().map(|&t| self.subs_memo(t, map, memo)).collect();
                self.call(f, &v)
            }
        };
        memo.insert(e, r);
        r
    }
}

impl Arena {
    /// `e` with its kinks smoothed at scale `eps`: `sign(x) → tanh(x/eps)`,
    /// `abs(x) → x*tanh(x/eps)`, `min/max(a, b) → (a + b ∓ sqrt((a - b)^2 + eps^2))/2`.
    /// Used for continuation on bang-bang and clamped control laws.
    pub fn smooth(&mut self, e: ExprId, eps: f64) -> ExprId {
        let mut memo = FxHashMap::default();
        self.smooth_memo(e, eps, &mut memo)
    }

    fn smooth_memo(&mut self, e: ExprId, eps: f64, memo: &mut FxHashMap<ExprId, ExprId>) -> ExprId {
        use super::Func;
        if let Some(&r) = memo.get(&e) {
            return r;
        }
        let r = match self.node(e).clone() {
            Node::Num(_) | Node::Sym(_) => e,
            Node::Add(ts) => {
                let v: Vec<ExprId> = ts.iter().map(|&t| self.smooth_memo(t, eps, memo)).collect();
                self.add(&v)
            }
            Node::Mul(fs) => {
                let v: Vec<ExprId> = fs.iter().map(|&t| self.smooth_memo(t, eps, memo)).collect();
                self.mul(&v)
            }
            Node::Pow(b, x) => {
                let b = self.smooth_memo(b, eps, memo);
                let x = self.smooth_memo(x, eps, memo);
                self.pow(b, x)
            }
            Node::Call(f, args) => {
                let v: Vec<ExprId> = args.iter().map(|&t| self.smooth_memo(t, eps, memo)).collect();
                let e2 = self.num(eps * eps);
                match f {
                    Func::Sign => {
                        let inv = self.num(1.0 / eps);
                        let x = self.mul2(inv, v[0]);
                        self.call1(Func::Tanh, x)
                    }
                    // x*tanh(x/eps), consistent with sign: x*sign(x) = abs(x) is folded early.
                    Func::Abs => {
                        let inv = self.num(1.0 / eps);
                        let x = self.mul2(inv, v[0]);
                        let t = self.call1(Func::Tanh, x);
                        self.mul2(v[0], t)
                    }
                    Func::Min | Func::Max => {
                        let d = self.sub(v[0], v[1]);
                        let d2 = self.powi(d, 2);
                        let s = self.add2(d2, e2);
                        let root = self.sqrt(s);
                        let sign = if f == Func::Max { 0.5 } else { -0.5 };
                        let c = self.num(sign);
                        let half = self.num(0.5);
                        let sum = self.add2(v[0], v[1]);
                        let mean = self.mul2(half, sum);
                        let dev = self.mul2(c, root);
                        self.add2(mean, dev)
                    }
                    _ => self.call(f, &v),
                }
            }
        };
        memo.insert(e, r);
        r
    }
}

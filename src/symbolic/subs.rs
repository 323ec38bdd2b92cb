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

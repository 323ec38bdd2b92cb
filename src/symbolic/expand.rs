//! Expansion of products and integer powers of sums, and "the more readable of two forms".

use super::{Arena, ExprId, Node};
use rustc_hash::FxHashMap;

/// Above this many terms an expansion is abandoned (the unexpanded form is kept).
const MAX_TERMS: usize = 256;

impl Arena {
    /// Multiplies out products and positive integer powers of sums, collecting like terms.
    pub fn expand(&mut self, e: ExprId) -> ExprId {
        let mut memo = FxHashMap::default();
        self.expand_memo(e, &mut memo)
    }

    fn expand_memo(&mut self, e: ExprId, memo: &mut FxHashMap<ExprId, ExprId>) -> ExprId {
        if let Some(&r) = memo.get(&e) {
            return r;
        }
        let r = match self.node(e).clone() {
            Node::Num(_) | Node::Sym(_) => e,
            Node::Add(ts) => {
                let v: Vec<ExprId> = ts.iter().map(|&t| self.expand_memo(t, memo)).collect();
                self.add(&v)
            }
            Node::Mul(fs) => {
                let v: Vec<ExprId> = fs.iter().map(|&f| self.expand_memo(f, memo)).collect();
                self.distribute(&v).unwrap_or_else(|| self.mul(&v))
            }
            Node::Pow(b, x) => {
                let b = self.expand_memo(b, memo);
                let n = self.as_num(x).filter(|n| *n >= 2.0 && *n <= 8.0 && n.fract() == 0.0);
                match (n, self.node(b)) {
                    (Some(n), Node::Add(_)) => {
                        let v = vec![b; n as usize];
                        self.distribute(&v).unwrap_or_else(|| self.pow(b, x))
                    }
                    _ => self.pow(b, x),
                }
            }
            Node::Call(f, args) => {
                let v: Vec<ExprId> = args.iter().map(|&a| self.expand_memo(a, memo)).collect();
                self.call(f, &v)
            }
        };
        memo.insert(e, r);
        r
    }

    /// The product of `factors` with every sum multiplied out, or `None` if too large.
    fn distribute(&mut self, factors: &[ExprId]) -> Option<ExprId> {
        let mut terms = vec![self.one()];
        for &f in factors {
            let parts: Vec<ExprId> = match self.node(f) {
                Node::Add(ts) => ts.to_vec(),
                _ => vec![f],
            };
            if terms.len() * parts.len() > MAX_TERMS {
                return None;
            }
            let mut next = Vec::with_capacity(terms.len() * parts.len());
            for &t in &terms {
                for &p in &parts {
                    next.push(self.mul2(t, p));
                }
            }
            terms = next;
        }
        Some(self.add(&terms))
    }

    /// Whichever of `e` and its expansion prints shorter.
    pub fn tidy(&mut self, e: ExprId) -> ExprId {
        let x = self.expand(e);
        if x != e && self.text(x).len() < self.text(e).len() { x } else { e }
    }
}

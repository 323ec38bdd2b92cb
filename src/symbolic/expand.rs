//! Expansion of products and integer powers of sums, and "the more readable of two forms".

use super::{Arena, ExprId, Node};

/// Above this many terms an expansion is abandoned (the unexpanded form is kept).
const MAX_TERMS: usize = 256;

impl Arena {
    /// Multiplies out products and positive integer powers of sums, collecting like terms.
    pub fn expand(&mut self, e: ExprId) -> ExprId {
        self.rewrite(e, &mut |a, node| match node {
            Node::Mul(fs) => a.distribute(&fs).unwrap_or_else(|| a.mul(&fs)),
            Node::Pow(b, x) => {
                let n = a.as_num(x).filter(|n| *n >= 2.0 && *n <= 8.0 && n.fract() == 0.0);
                match (n, a.node(b)) {
                    (Some(n), Node::Add(_)) => {
                        let v = vec![b; n as usize];
                        a.distribute(&v).unwrap_or_else(|| a.pow(b, x))
                    }
                    _ => a.pow(b, x),
                }
            }
            node => a.build(node),
        })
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

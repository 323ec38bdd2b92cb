//! One bottom-up traversal behind every rewrite (substitution, smoothing, expansion): the
//! children of a node are rewritten first (each shared subexpression once), then a rule sees
//! the node with its new children and builds the result.

use super::{Arena, ExprId, Node};
use rustc_hash::FxHashMap;

impl Arena {
    /// Builds a node through the smart constructors, so the result is canonical.
    pub fn build(&mut self, node: Node) -> ExprId {
        match node {
            Node::Num(_) | Node::Sym(_) => self.intern(node),
            Node::Add(ts) => self.add(&ts),
            Node::Mul(fs) => self.mul(&fs),
            Node::Pow(b, x) => self.pow(b, x),
            Node::Call(f, args) => self.call(f, &args),
        }
    }

    /// `node` with `f` applied to each of its children.
    pub fn map_children(&mut self, node: Node, mut f: impl FnMut(&mut Self, ExprId) -> ExprId) -> Node {
        match node {
            Node::Num(_) | Node::Sym(_) => node,
            Node::Add(ts) => Node::Add(ts.iter().map(|&t| f(self, t)).collect()),
            Node::Mul(fs) => Node::Mul(fs.iter().map(|&t| f(self, t)).collect()),
            Node::Pow(b, x) => {
                let b = f(self, b);
                Node::Pow(b, f(self, x))
            }
            Node::Call(func, args) => Node::Call(func, args.iter().map(|&t| f(self, t)).collect()),
        }
    }

    /// Rewrites `e` bottom-up: `rule` gets each node with its children already rewritten
    /// and returns the node's replacement (`Arena::build` keeps it as it is).
    pub fn rewrite(&mut self, e: ExprId, rule: &mut dyn FnMut(&mut Self, Node) -> ExprId) -> ExprId {
        let mut memo = FxHashMap::default();
        self.rewrite_memo(e, rule, &mut memo)
    }

    fn rewrite_memo(
        &mut self,
        e: ExprId,
        rule: &mut dyn FnMut(&mut Self, Node) -> ExprId,
        memo: &mut FxHashMap<ExprId, ExprId>,
    ) -> ExprId {
        if let Some(&r) = memo.get(&e) {
            return r;
        }
        let node = self.node(e).clone();
        let node = self.map_children(node, |a, c| a.rewrite_memo(c, rule, memo));
        let r = rule(self, node);
        memo.insert(e, r);
        r
    }
}

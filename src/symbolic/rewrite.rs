//! One bottom-up traversal behind every rewrite (substitution, smoothing, expansion): the
//! children of a node are rewritten first (each shared subexpression once), then a rule sees
//! the node with its new children and builds the result.

use super::{Arena, ExprId, Func, Node};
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

impl Arena {
    /// `sin(e)/e` → `sinc(e)` wherever a product holds `sin(e)` and a negative integer power
    /// of the same `e` (so the value at e = 0 is the limit, and derivatives keep their digits
    /// there). Returns the rewritten expression and each `e` rewritten, once.
    pub fn remove_singularities(&mut self, e: ExprId) -> (ExprId, Vec<ExprId>) {
        let mut found: Vec<ExprId> = Vec::new();
        let r = self.rewrite(e, &mut |a: &mut Arena, node: Node| {
            let Node::Mul(fs) = &node else { return a.build(node) };
            let mut fs = fs.to_vec();
            let mut changed = false;
            for i in 0..fs.len() {
                let Node::Call(Func::Sin, args) = a.node(fs[i]).clone() else { continue };
                let arg = args[0];
                let Some(j) = (0..fs.len()).find(|&j| match a.node(fs[j]) {
                    Node::Pow(b, x) => *b == arg && a.as_num(*x).is_some_and(|k| k <= -1.0 && k == k.round()),
                    _ => false,
                }) else {
                    continue;
                };
                let Node::Pow(_, x) = a.node(fs[j]).clone() else { continue };
                let k = a.as_num(x).unwrap_or(-1.0);
                fs[i] = a.call1(Func::Sinc, arg);
                fs[j] = a.powi(arg, (k + 1.0) as i32);
                if !found.contains(&arg) {
                    found.push(arg);
                }
                changed = true;
            }
            if changed { a.mul(&fs) } else { a.build(node) }
        });
        (r, found)
    }
}

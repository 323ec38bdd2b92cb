//! Exact symbolic differentiation (forward mode, memoised per expression and variable).

use super::{Arena, ExprId, Func, Node, Sym};
use rustc_hash::FxHashMap;

/// Up to this many factors depending on the variable, a product is differentiated by the
/// flat product rule; beyond, by halves.
const PRODUCT_RULE_FACTORS: usize = 4;

impl Arena {
    /// `∂e/∂s`, in canonical form.
    pub fn diff(&mut self, e: ExprId, s: Sym) -> ExprId {
        if let Some(&d) = self.diff_memo.get(&(e, s)) {
            return d;
        }
        let d = self.diff_uncached(e, s);
        self.diff_memo.insert((e, s), d);
        d
    }

    /// The non-zero partial derivatives of `e` by the symbols of `index` (symbol → its
    /// position), ascending by position. A sum's terms are differentiated only by the
    /// symbols they contain: the work grows with the expression's size and sparsity, not
    /// with its size times the number of symbols. Equal to `diff` entry by entry.
    pub fn gradient(&mut self, e: ExprId, index: &FxHashMap<Sym, usize>) -> Vec<(usize, ExprId)> {
        let terms = match self.node(e) {
            Node::Add(ts) => ts.to_vec(),
            _ => vec![e],
        };
        let mut parts: std::collections::BTreeMap<usize, Vec<ExprId>> = Default::default();
        for t in terms {
            for s in self.free_syms(t) {
                if let Some(&i) = index.get(&s) {
                    let d = self.diff(t, s);
                    if !self.is_zero(d) {
                        parts.entry(i).or_default().push(d);
                    }
                }
            }
        }
        parts
            .into_iter()
            .filter_map(|(i, ds)| {
                let d = self.add(&ds);
                (!self.is_zero(d)).then_some((i, d))
            })
            .collect()
    }

    fn diff_uncached(&mut self, e: ExprId, s: Sym) -> ExprId {
        match self.node(e).clone() {
            Node::Num(_) => self.zero(),
            Node::Sym(t) => self.num(if t == s { 1.0 } else { 0.0 }),
            Node::Add(ts) => {
                let ds: Vec<ExprId> = ts.iter().map(|&t| self.diff(t, s)).collect();
                self.add(&ds)
            }
            Node::Mul(fs) => {
                let dependent = fs.iter().filter(|&&f| !self.is_zero_diff(f, s)).count();
                if dependent <= PRODUCT_RULE_FACTORS {
                    return self.product_rule(&fs, s);
                }
                // Many factors depend on s: the product rule on halves, d(LR) = dL R + L dR,
                // is O(n log n) in size where the flat rule is O(n²).
                let (constant, varying): (Vec<ExprId>, Vec<ExprId>) =
                    fs.iter().partition(|&&f| self.is_zero_diff(f, s));
                let d = self.split_product_rule(&varying, s);
                let mut factors = constant;
                factors.push(d);
                self.mul(&factors)
            }
            Node::Pow(b, x) => {
                let db = self.diff(b, s);
                let dx = self.diff(x, s);
                let one = self.one();
                if self.is_zero(dx) {
                    // d(b^x) = x * b^(x-1) * db
                    let xm1 = self.sub(x, one);
                    let p = self.pow(b, xm1);
                    self.mul(&[x, p, db])
                } else {
                    // d(b^x) = b^x * (dx*log(b) + x*db/b)
                    let lb = self.call1(Func::Log, b);
                    let t1 = self.mul(&[dx, lb]);
                    let q = self.div(db, b);
                    let t2 = self.mul(&[x, q]);
                    let inner = self.add(&[t1, t2]);
                    self.mul(&[e, inner])
                }
            }
            Node::Call(f, args) => self.diff_call(f, &args, s),
        }
    }

    fn is_zero_diff(&mut self, e: ExprId, s: Sym) -> bool {
        let d = self.diff(e, s);
        self.is_zero(d)
    }

    /// `Σ_i f_1 … f_i' … f_n`.
    fn product_rule(&mut self, fs: &[ExprId], s: Sym) -> ExprId {
        let mut terms = Vec::new();
        for i in 0..fs.len() {
            let di = self.diff(fs[i], s);
            if self.is_zero(di) {
                continue;
            }
            let mut prod: Vec<ExprId> = fs.to_vec();
            prod[i] = di;
            terms.push(self.mul(&prod));
        }
        self.add(&terms)
    }

    /// The derivative of the product of `fs` (all depending on s) by halves.
    fn split_product_rule(&mut self, fs: &[ExprId], s: Sym) -> ExprId {
        if fs.len() <= PRODUCT_RULE_FACTORS {
            return self.product_rule(fs, s);
        }
        let (l, r) = fs.split_at(fs.len() / 2);
        let (dl, dr) = (self.split_product_rule(l, s), self.split_product_rule(r, s));
        let mut left_dr = l.to_vec();
        left_dr.push(dr);
        let mut dl_right = r.to_vec();
        dl_right.push(dl);
        let (a, b) = (self.mul(&left_dr), self.mul(&dl_right));
        self.add(&[a, b])
    }

    /// The chain rule for each function: `d f(a) = f'(a) * da`.
    #[rustfmt::skip]
    fn diff_call(&mut self, f: Func, args: &[ExprId], s: Sym) -> ExprId {
        let a = args[0];
        let da = self.diff(a, s);
        if f.arity() == 1 && self.is_zero(da) {
            return self.zero();
        }
        let outer = match f {
            Func::Sin   => self.call1(Func::Cos, a),                                    // cos(a)
            Func::Cos   => { let s = self.call1(Func::Sin, a); self.neg(s) }           // -sin(a)
            Func::Tan   => { let c = self.call1(Func::Cos, a); self.powi(c, -2) }       // 1/cos(a)^2
            Func::Asin  => { let r = self.one_minus_sq(a); let q = self.sqrt(r); self.powi(q, -1) }
            Func::Acos  => { let r = self.one_minus_sq(a); let q = self.sqrt(r); let i = self.powi(q, -1); self.neg(i) }
            Func::Atan  => { let one = self.one(); let a2 = self.powi(a, 2); let d = self.add(&[one, a2]); self.powi(d, -1) }
            Func::Sinh  => self.call1(Func::Cosh, a),                                   // cosh(a)
            Func::Cosh  => self.call1(Func::Sinh, a),                                   // sinh(a)
            Func::Tanh  => { let c = self.call1(Func::Cosh, a); self.powi(c, -2) }      // 1/cosh(a)^2
            Func::Exp   => self.call1(Func::Exp, a),                                    // exp(a)
            Func::Log   => self.powi(a, -1),                                            // 1/a
            Func::Abs   => self.call1(Func::Sign, a),                                   // sign(a)
            Func::Sign  => return self.zero(),                                          // 0 (a.e.)
            Func::Wrap  => self.one(),                                                  // 1 (a.e.)
            Func::Sinc  => self.call1(Func::DSinc, a),                                  // dsinc(a)
            // sinc'' = −sinc − 2·dsinc/a: loses digits near 0 (third derivatives are not used).
            Func::DSinc => { let s = self.call1(Func::Sinc, a); let d = self.call1(Func::DSinc, a); let q = self.div(d, a); let two = self.num(-2.0); let t = self.mul(&[two, q]); let ns = self.neg(s); self.add(&[ns, t]) }
            Func::Atan2 | Func::Min | Func::Max => return self.diff_binary(f, args, s),
        };
        self.mul(&[outer, da])
    }

    fn one_minus_sq(&mut self, a: ExprId) -> ExprId {
        let one = self.one();
        let a2 = self.powi(a, 2);
        self.sub(one, a2)
    }

    fn diff_binary(&mut self, f: Func, args: &[ExprId], s: Sym) -> ExprId {
        let (a, b) = (args[0], args[1]);
        let (da, db) = (self.diff(a, s), self.diff(b, s));
        let half = self.num(0.5);
        match f {
            // d atan2(y, x) = (x*dy - y*dx) / (x^2 + y^2)
            Func::Atan2 => {
                let t1 = self.mul(&[b, da]);
                let t2 = self.mul(&[a, db]);
                let num = self.sub(t1, t2);
                let a2 = self.powi(a, 2);
                let b2 = self.powi(b, 2);
                let den = self.add(&[a2, b2]);
                self.div(num, den)
            }
            // min(a,b) = (a + b - |a - b|)/2, max(a,b) = (a + b + |a - b|)/2
            _ => {
                let sum = self.add(&[da, db]);
                let mean = self.mul(&[half, sum]);
                let dif = self.sub(da, db);
                let amb = self.sub(a, b);
                let sg = self.call1(Func::Sign, amb);
                let sign = if f == Func::Max { 0.5 } else { -0.5 };
                let c = self.num(sign);
                let jump = self.mul(&[c, sg, dif]);
                self.add(&[mean, jump])
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::symbolic::eval::eval;

    #[test]
    fn a_long_product_by_halves_equals_the_flat_product_rule_and_stays_small() {
        let mut a = Arena::new();
        let x = a.symbol("x");
        let xv = a.var(x);
        let factors: Vec<ExprId> = (0..64)
            .map(|i| {
                let c = a.num(i as f64 / 10.0);
                let arg = a.add2(xv, c);
                a.call1(Func::Sin, arg)
            })
            .collect();
        let p = a.mul(&factors);
        let halves = a.diff(p, x);
        let flat = a.product_rule(&factors, x);
        for v in [0.3, 1.1, 2.5] {
            let env = |s: Sym| (s == x).then_some(v);
            let (h, f) = (eval(&a, halves, &env).unwrap(), eval(&a, flat, &env).unwrap());
            assert!((h - f).abs() <= 1e-12 * f.abs().max(1e-300), "{h} vs {f}");
        }
        // O(n log n) operands against the flat rule's n².
        let (small, large) = (operands(&a, halves), operands(&a, flat));
        assert!(small * 4 < large, "{small} vs {large}");
    }

    /// Operands over the distinct nodes of `e`: the work of evaluating it.
    fn operands(a: &Arena, e: ExprId) -> usize {
        let mut seen = rustc_hash::FxHashSet::default();
        let mut stack = vec![e];
        let mut n = 0;
        while let Some(x) = stack.pop() {
            if seen.insert(x) {
                let children: Vec<ExprId> = match a.node(x) {
                    Node::Add(v) | Node::Mul(v) | Node::Call(_, v) => v.to_vec(),
                    Node::Pow(b, p) => vec![*b, *p],
                    _ => vec![],
                };
                n += children.len();
                stack.extend(children);
            }
        }
        n
    }

    #[test]
    fn gradient_equals_diff_entry_by_entry() {
        let mut a = Arena::new();
        let syms: Vec<Sym> = (0..6).map(|i| a.symbol(&format!("x{i}"))).collect();
        let vars: Vec<ExprId> = syms.iter().map(|&s| a.var(s)).collect();
        let terms = [a.mul2(vars[0], vars[1]), a.call1(Func::Sin, vars[2]), a.powi(vars[3], 3), a.num(2.0)];
        let e = a.add(&terms);
        let index: FxHashMap<Sym, usize> = syms.iter().enumerate().map(|(i, &s)| (s, i)).collect();
        let g = a.gradient(e, &index);
        let all: Vec<(usize, ExprId)> = syms.iter().enumerate().map(|(i, &s)| (i, a.diff(e, s))).collect();
        let expect: Vec<(usize, ExprId)> = all.into_iter().filter(|&(_, d)| !a.is_zero(d)).collect();
        assert_eq!(g, expect);
    }
}

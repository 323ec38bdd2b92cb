//! The symbolic core: an interned (hash-consed) expression DAG.
//!
//! Every expression is built through the smart constructors of [`Arena`], which keep it in
//! canonical form: sums and products are flat and sorted, numbers are folded, like terms and
//! like powers are collected, numeric factors are distributed over sums. Two expressions that
//! are equal in canonical form have the same [`ExprId`], so equality is an integer comparison.
//!
//! Architecture invariant: this module knows nothing of the `.ocp` language, of spans or of
//! optimal control. Symbols are plain names.

mod diff;
mod eval;
mod expand;
mod order;
pub mod print;
mod rewrite;
mod subs;

pub use eval::{apply, eval};
pub use print::{Latex, Text};

use rustc_hash::FxHashMap;
use std::cmp::Ordering;

/// An interned expression.
#[derive(Copy, Clone, PartialEq, Eq, Hash, PartialOrd, Ord, Debug)]
pub struct ExprId(u32);

/// An interned symbol (a variable or a named constant).
#[derive(Copy, Clone, PartialEq, Eq, Hash, PartialOrd, Ord, Debug)]
pub struct Sym(u32);

impl Sym {
    pub fn index(self) -> usize {
        self.0 as usize
    }
}

/// Elementary functions. `sqrt(x)` is represented as `x^0.5`.
#[derive(Copy, Clone, PartialEq, Eq, Hash, PartialOrd, Ord, Debug)]
pub enum Func {
    Sin,
    Cos,
    Tan,
    Asin,
    Acos,
    Atan,
    Atan2,
    Sinh,
    Cosh,
    Tanh,
    Exp,
    Log,
    Abs,
    Min,
    Max,
    Sign,
    /// `sin(x)/x`, 1 at 0: what a removable singularity `sin(e)/e` is rewritten to.
    Sinc,
    /// The derivative of `sinc`, `(x cos x − sin x)/x²`, 0 at 0 (a series near 0).
    DSinc,
    /// An angle wrapped into (−π, π]: jumps by 2π, slope 1 elsewhere.
    Wrap,
}

impl Func {
    /// Every function with its name and arity; `sqrt` is handled by the caller (a power).
    pub const ALL: [(Func, &'static str, usize); 19] = [
        (Func::Sin, "sin", 1),
        (Func::Cos, "cos", 1),
        (Func::Tan, "tan", 1),
        (Func::Asin, "asin", 1),
        (Func::Acos, "acos", 1),
        (Func::Atan, "atan", 1),
        (Func::Atan2, "atan2", 2),
        (Func::Sinh, "sinh", 1),
        (Func::Cosh, "cosh", 1),
        (Func::Tanh, "tanh", 1),
        (Func::Exp, "exp", 1),
        (Func::Log, "log", 1),
        (Func::Abs, "abs", 1),
        (Func::Min, "min", 2),
        (Func::Max, "max", 2),
        (Func::Sign, "sign", 1),
        (Func::Sinc, "sinc", 1),
        (Func::DSinc, "dsinc", 1),
        (Func::Wrap, "wrap", 1),
    ];

    pub fn name(self) -> &'static str {
        Self::ALL.iter().find(|(f, _, _)| *f == self).map_or("?", |(_, n, _)| n)
    }

    pub fn arity(self) -> usize {
        Self::ALL.iter().find(|(f, _, _)| *f == self).map_or(1, |(_, _, a)| *a)
    }

    pub fn from_name(name: &str) -> Option<Func> {
        Self::ALL.iter().find(|(_, n, _)| *n == name).map(|(f, _, _)| *f)
    }

    /// Functions that are not differentiable everywhere (kinks or jumps).
    pub fn is_nonsmooth(self) -> bool {
        matches!(self, Func::Abs | Func::Min | Func::Max | Func::Sign | Func::Wrap)
    }
}

/// A node of the DAG. Numbers are stored as normalised `f64` bits so nodes can be hashed.
#[derive(Clone, PartialEq, Eq, Hash, Debug)]
pub enum Node {
    Num(u64),
    Sym(Sym),
    Add(Box<[ExprId]>),
    Mul(Box<[ExprId]>),
    Pow(ExprId, ExprId),
    Call(Func, Box<[ExprId]>),
}

/// Owns all expressions and symbols of one session.
#[derive(Default, Clone)]
pub struct Arena {
    nodes: Vec<Node>,
    index: FxHashMap<Node, ExprId>,
    symbols: Vec<String>,
    sym_index: FxHashMap<String, Sym>,
    diff_memo: FxHashMap<(ExprId, Sym), ExprId>,
}

fn bits(x: f64) -> u64 {
    // -0.0 and 0.0 must intern to the same node.
    if x == 0.0 { 0f64.to_bits() } else { x.to_bits() }
}

/// `Some((p, q))` with `x = p / q` and a small denominator, for readable printing.
pub(crate) fn small_ratio(x: f64) -> Option<(f64, f64)> {
    // Small denominators always (x/2, x/3); larger ones only to replace a long decimal.
    let long = format!("{x}").len() > 8;
    for q in 1..=if long { 1000 } else { 12 } {
        let q = q as f64;
        let p = x * q;
        // `p/q` reads back as p*(1/q), which must give x exactly.
        if p == p.round() && p.abs() < 1e12 && p * (1.0 / q) == x {
            return Some((p, q));
        }
    }
    None
}

fn is_integer(x: f64) -> bool {
    x.is_finite() && x == x.round() && x.abs() < 1e15
}

impl Arena {
    pub fn new() -> Self {
        Self::default()
    }

    pub fn node(&self, e: ExprId) -> &Node {
        &self.nodes[e.0 as usize]
    }

    /// Number of distinct nodes interned so far.
    pub fn len(&self) -> usize {
        self.nodes.len()
    }

    /// Distinct (expression, symbol) pairs differentiated so far: the work of derivation.
    pub fn derivatives_taken(&self) -> usize {
        self.diff_memo.len()
    }

    pub fn is_empty(&self) -> bool {
        self.nodes.is_empty()
    }

    fn intern(&mut self, node: Node) -> ExprId {
        if let Some(&id) = self.index.get(&node) {
            return id;
        }
        let id = ExprId(u32::try_from(self.nodes.len()).expect("expression arena overflow"));
        self.nodes.push(node.clone());
        self.index.insert(node, id);
        id
    }

    // ----- symbols -------------------------------------------------------------------------

    /// The symbol with this name, created on first use. Creation order is the canonical
    /// order of symbols in sums and products.
    pub fn symbol(&mut self, name: &str) -> Sym {
        if let Some(&s) = self.sym_index.get(name) {
            return s;
        }
        let s = Sym(u32::try_from(self.symbols.len()).expect("symbol table overflow"));
        self.symbols.push(name.to_string());
        self.sym_index.insert(name.to_string(), s);
        s
    }

    /// All symbol names, in creation order.
    pub fn symbol_names(&self) -> impl Iterator<Item = &str> {
        self.symbols.iter().map(String::as_str)
    }

    pub fn lookup_symbol(&self, name: &str) -> Option<Sym> {
        self.sym_index.get(name).copied()
    }

    pub fn sym_name(&self, s: Sym) -> &str {
        &self.symbols[s.index()]
    }

    /// A name not used by any symbol yet: `base`, else `base_`, `base__`, …
    pub fn fresh_name(&self, base: &str) -> String {
        let mut name = base.to_string();
        while self.sym_index.contains_key(&name) {
            name.push('_');
        }
        name
    }

    // ----- leaves --------------------------------------------------------------------------

    pub fn num(&mut self, x: f64) -> ExprId {
        self.intern(Node::Num(bits(x)))
    }

    pub fn var(&mut self, s: Sym) -> ExprId {
        self.intern(Node::Sym(s))
    }

    /// Shorthand: the symbol of that name as an expression.
    pub fn named(&mut self, name: &str) -> ExprId {
        let s = self.symbol(name);
        self.var(s)
    }

    pub fn zero(&mut self) -> ExprId {
        self.num(0.0)
    }

    pub fn one(&mut self) -> ExprId {
        self.num(1.0)
    }

    pub fn as_num(&self, e: ExprId) -> Option<f64> {
        match self.node(e) {
            Node::Num(b) => Some(f64::from_bits(*b)),
            _ => None,
        }
    }

    pub fn as_sym(&self, e: ExprId) -> Option<Sym> {
        match self.node(e) {
            Node::Sym(s) => Some(*s),
            _ => None,
        }
    }

    pub fn is_zero(&self, e: ExprId) -> bool {
        self.as_num(e) == Some(0.0)
    }

    // ----- sums ----------------------------------------------------------------------------

    /// The numeric coefficient of a term and the rest of it (`3*x*y` → `(3, x*y)`).
    pub fn split_coeff(&mut self, e: ExprId) -> (f64, ExprId) {
        match self.node(e) {
            Node::Num(b) => (f64::from_bits(*b), self.one()),
            Node::Mul(fs) => {
                let fs = fs.clone();
                match self.as_num(fs[0]) {
                    Some(c) if fs.len() == 2 => (c, fs[1]),
                    Some(c) => {
                        let rest = self.intern(Node::Mul(fs[1..].into()));
                        (c, rest)
                    }
                    None => (1.0, e),
                }
            }
            _ => (1.0, e),
        }
    }

    fn scaled(&mut self, c: f64, monomial: ExprId) -> ExprId {
        if c == 1.0 {
            return monomial;
        }
        let cn = self.num(c);
        match self.node(monomial).clone() {
            Node::Mul(fs) => {
                let mut v = Vec::with_capacity(fs.len() + 1);
                v.push(cn);
                v.extend_from_slice(&fs);
                self.intern(Node::Mul(v.into()))
            }
            _ => self.intern(Node::Mul(Box::new([cn, monomial]))),
        }
    }

    pub fn add(&mut self, terms: &[ExprId]) -> ExprId {
        let mut constant = 0.0;
        let mut monomials: Vec<(ExprId, f64)> = Vec::new();
        let mut slot: FxHashMap<ExprId, usize> = FxHashMap::default();
        let mut stack: Vec<ExprId> = terms.iter().rev().copied().collect();
        while let Some(t) = stack.pop() {
            match self.node(t) {
                Node::Add(ts) => stack.extend(ts.iter().rev().copied()),
                Node::Num(b) => constant += f64::from_bits(*b),
                _ => {
                    let (c, m) = self.split_coeff(t);
                    match slot.get(&m) {
                        Some(&i) => monomials[i].1 += c,
                        None => {
                            slot.insert(m, monomials.len());
                            monomials.push((m, c));
                        }
                    }
                }
            }
        }
        let mut out: Vec<ExprId> = Vec::with_capacity(monomials.len() + 1);
        for (m, c) in monomials {
            if c != 0.0 {
                out.push(self.scaled(c, m));
            }
        }
        if constant != 0.0 || !constant.is_finite() {
            out.push(self.num(constant));
        }
        match out.len() {
            0 => self.zero(),
            1 => out[0],
            _ => {
                out.sort_by(|&a, &b| self.cmp_terms(a, b));
                self.intern(Node::Add(out.into()))
            }
        }
    }

    pub fn add2(&mut self, a: ExprId, b: ExprId) -> ExprId {
        self.add(&[a, b])
    }

    pub fn neg(&mut self, a: ExprId) -> ExprId {
        let m1 = self.num(-1.0);
        self.mul(&[m1, a])
    }

    pub fn sub(&mut self, a: ExprId, b: ExprId) -> ExprId {
        let nb = self.neg(b);
        self.add(&[a, nb])
    }

    // ----- products ------------------------------------------------------------------------

    fn base_exp(&mut self, e: ExprId) -> (ExprId, ExprId) {
        match self.node(e) {
            Node::Pow(b, x) => (*b, *x),
            _ => (e, self.one()),
        }
    }

    pub fn mul(&mut self, factors: &[ExprId]) -> ExprId {
        let mut coeff = 1.0;
        let mut powers: Vec<(ExprId, Vec<ExprId>)> = Vec::new();
        let mut slot: FxHashMap<ExprId, usize> = FxHashMap::default();
        let mut stack: Vec<ExprId> = factors.iter().rev().copied().collect();
        while let Some(f) = stack.pop() {
            match self.node(f) {
                Node::Mul(fs) => stack.extend(fs.iter().rev().copied()),
                Node::Num(b) => coeff *= f64::from_bits(*b),
                _ => {
                    let (b, x) = self.base_exp(f);
                    match slot.get(&b) {
                        Some(&i) => powers[i].1.push(x),
                        None => {
                            slot.insert(b, powers.len());
                            powers.push((b, vec![x]));
                        }
                    }
                }
            }
        }
        if coeff == 0.0 {
            return self.zero();
        }
        let mut out: Vec<ExprId> = Vec::with_capacity(powers.len() + 1);
        for (b, xs) in powers {
            let x = if xs.len() == 1 { xs[0] } else { self.add(&xs) };
            let p = self.pow(b, x);
            match self.node(p) {
                Node::Num(v) => coeff *= f64::from_bits(*v),
                Node::Mul(fs) => {
                    // A power that split into a product (rare): merge its parts.
                    let fs = fs.clone();
                    let rest: Vec<ExprId> = out.drain(..).chain(fs.iter().copied()).collect();
                    let c = self.num(coeff);
                    let mut all = vec![c];
                    all.extend(rest);
                    return self.mul(&all);
                }
                _ => out.push(p),
            }
        }
        if coeff == 0.0 {
            return self.zero();
        }
        // x*sign(x) = abs(x)
        let signed = out.iter().find_map(|&f| match self.node(f) {
            Node::Call(Func::Sign, a) if out.contains(&a[0]) => Some((f, a[0])),
            _ => None,
        });
        if let Some((sign, x)) = signed {
            out.retain(|&f| f != x && f != sign);
            let abs = self.call1(Func::Abs, x);
            let c = self.num(coeff);
            out.push(abs);
            out.push(c);
            return self.mul(&out);
        }
        if out.is_empty() {
            return self.num(coeff);
        }
        if out.len() == 1 {
            if coeff == 1.0 {
                return out[0];
            }
            // Numeric factors distribute over sums: 2*(a + b) = 2*a + 2*b.
            if let Node::Add(ts) = self.node(out[0]) {
                let ts = ts.clone();
                let c = self.num(coeff);
                let scaled: Vec<ExprId> = ts.iter().map(|&t| self.mul(&[c, t])).collect();
                return self.add(&scaled);
            }
        }
        out.sort_by(|&a, &b| self.cmp_expr(a, b));
        if coeff != 1.0 {
            let c = self.num(coeff);
            out.insert(0, c);
        }
        self.intern(Node::Mul(out.into()))
    }

    pub fn mul2(&mut self, a: ExprId, b: ExprId) -> ExprId {
        self.mul(&[a, b])
    }

    pub fn div(&mut self, a: ExprId, b: ExprId) -> ExprId {
        let m1 = self.num(-1.0);
        let inv = self.pow(b, m1);
        self.mul(&[a, inv])
    }

    // ----- powers --------------------------------------------------------------------------

    pub fn pow(&mut self, b: ExprId, x: ExprId) -> ExprId {
        let xn = self.as_num(x);
        let bn = self.as_num(b);
        if xn == Some(0.0) {
            return self.one();
        }
        if xn == Some(1.0) {
            return b;
        }
        if bn == Some(1.0) {
            return b;
        }
        if let (Some(bv), Some(xv)) = (bn, xn) {
            let r = bv.powf(xv);
            // Fold when exact enough to read: integer exponents, or an integer result.
            if r.is_finite() && (is_integer(xv) || (bv > 0.0 && is_integer(r) && r.powf(1.0 / xv) == bv)) {
                return self.num(r);
            }
        }
        if bn == Some(0.0) && xn.is_some_and(|v| v > 0.0) {
            return self.zero();
        }
        if let Some(xv) = xn.filter(|v| is_integer(*v)) {
            match self.node(b).clone() {
                // (b^e)^n = b^(e*n) for integer n.
                Node::Pow(b2, e2) => {
                    let n = self.num(xv);
                    let e = self.mul(&[e2, n]);
                    return self.pow(b2, e);
                }
                // (a*b)^n = a^n * b^n for integer n.
                Node::Mul(fs) => {
                    let n = self.num(xv);
                    let ps: Vec<ExprId> = fs.iter().map(|&f| self.pow(f, n)).collect();
                    return self.mul(&ps);
                }
                // (2*a + 2)^n = 2^n * (a + 1)^n: a power of a sum is normalised so that its
                // first term has coefficient 1, which keeps 1/(2*(a + 1)) canonical.
                Node::Add(ts) => {
                    let (c, _) = self.split_coeff(ts[0]);
                    if c != 1.0 && c != 0.0 {
                        let coeffs: Vec<f64> = ts.iter().map(|&t| self.split_coeff(t).0).collect();
                        if coeffs.iter().all(|&k| (k / c) * c == k) {
                            // Each coefficient divided exactly (k·(1/c) may differ from k/c in
                            // the last bit, and then the printed form does not read back).
                            let scaled: Vec<ExprId> = ts
                                .iter()
                                .map(|&t| {
                                    let (k, mono) = self.split_coeff(t);
                                    if self.as_num(mono) == Some(1.0) {
                                        self.num(k / c)
                                    } else {
                                        self.scaled(k / c, mono)
                                    }
                                })
                                .collect();
                            let s = self.add(&scaled);
                            let n = self.num(xv);
                            let cn = self.num(c);
                            let cp = self.pow(cn, n);
                            let sp = self.pow(s, n);
                            return self.mul2(cp, sp);
                        }
                    }
                }
                _ => {}
            }
        }
        self.intern(Node::Pow(b, x))
    }

    pub fn powi(&mut self, b: ExprId, n: i32) -> ExprId {
        let x = self.num(n as f64);
        self.pow(b, x)
    }

    pub fn sqrt(&mut self, a: ExprId) -> ExprId {
        let h = self.num(0.5);
        self.pow(a, h)
    }

    // ----- functions -----------------------------------------------------------------------

    pub fn call(&mut self, f: Func, args: &[ExprId]) -> ExprId {
        debug_assert_eq!(args.len(), f.arity());
        let nums: Option<Vec<f64>> = args.iter().map(|&a| self.as_num(a)).collect();
        if let Some(v) = nums {
            let r = eval::apply(f, &v);
            // Fold exact results only (sin(0) = 0, exp(0) = 1, abs(-2) = 2, …), so that
            // printed formulas keep sin(1) rather than 0.8414709848078965.
            let exact = matches!(f, Func::Abs | Func::Min | Func::Max | Func::Sign) || is_integer(r);
            if r.is_finite() && exact {
                return self.num(r);
            }
        }
        match (f, self.node(args[0]).clone()) {
            (Func::Abs, Node::Call(Func::Abs, _)) => return args[0],
            (Func::Sign, Node::Call(Func::Sign, _)) => return args[0],
            // An angle's sine and cosine by its tangent's sides (flatness maps give angles
            // as atan2): cos(atan2(y, x)) = x/√(x² + y²), everywhere but the origin.
            (Func::Cos | Func::Sin | Func::Tan, Node::Call(Func::Atan2, yx)) => {
                let (y, x) = (yx[0], yx[1]);
                if f == Func::Tan {
                    return self.div(y, x);
                }
                let (x2, y2) = (self.powi(x, 2), self.powi(y, 2));
                let r2 = self.add2(x2, y2);
                let h = self.num(-0.5);
                let inv = self.pow(r2, h);
                return self.mul2(if f == Func::Cos { x } else { y }, inv);
            }
            (Func::Tan, Node::Call(Func::Atan, a)) => return a[0],
            _ => {}
        }
        if matches!(f, Func::Min | Func::Max) && args[0] == args[1] {
            return args[0];
        }
        self.intern(Node::Call(f, args.into()))
    }

    pub fn call1(&mut self, f: Func, a: ExprId) -> ExprId {
        self.call(f, &[a])
    }

    // ----- ordering ------------------------------------------------------------------------

    /// The canonical total order of expressions (numbers first, then by symbol creation order).
    pub fn cmp_expr(&self, a: ExprId, b: ExprId) -> Ordering {
        order::cmp_expr(self, a, b)
    }

    fn cmp_terms(&self, a: ExprId, b: ExprId) -> Ordering {
        order::cmp_terms(self, a, b)
    }

    // ----- queries -------------------------------------------------------------------------

    /// The symbols an expression depends on, in canonical (creation) order.
    pub fn free_syms(&self, e: ExprId) -> Vec<Sym> {
        let mut seen = rustc_hash::FxHashSet::default();
        let mut out = Vec::new();
        let mut stack = vec![e];
        while let Some(x) = stack.pop() {
            if !seen.insert(x) {
                continue;
            }
            match self.node(x) {
                Node::Num(_) => {}
                Node::Sym(s) => out.push(*s),
                Node::Add(v) | Node::Mul(v) | Node::Call(_, v) => stack.extend(v.iter()),
                Node::Pow(b, x) => stack.extend([*b, *x]),
            }
        }
        out.sort();
        out.dedup();
        out
    }

    pub fn depends_on(&self, e: ExprId, syms: &[Sym]) -> bool {
        self.free_syms(e).iter().any(|s| syms.contains(s))
    }

    /// Whether a nonsmooth function (abs, min, max, sign) occurs in the expression.
    pub fn is_nonsmooth(&self, e: ExprId) -> bool {
        self.any_nonsmooth(&[e])
    }

    /// Whether a nonsmooth function occurs in any of the expressions (shared nodes visited
    /// once over all of them).
    pub fn any_nonsmooth(&self, roots: &[ExprId]) -> bool {
        self.find_call(roots, &|f, _| f.is_nonsmooth()).is_some()
    }

    /// The first call of a nonsmooth function (abs, min, max, sign) whose arguments depend on
    /// one of `syms`.
    pub fn nonsmooth_in(&self, e: ExprId, syms: &[Sym]) -> Option<ExprId> {
        self.find_call(&[e], &|f, args| f.is_nonsmooth() && args.iter().any(|&a| self.depends_on(a, syms)))
    }

    /// The first function call in `roots` (each shared node once) that `pred` accepts.
    fn find_call(&self, roots: &[ExprId], pred: &dyn Fn(Func, &[ExprId]) -> bool) -> Option<ExprId> {
        let mut seen = rustc_hash::FxHashSet::default();
        let mut stack = roots.to_vec();
        while let Some(x) = stack.pop() {
            if !seen.insert(x) {
                continue;
            }
            match self.node(x) {
                Node::Call(f, v) => {
                    if pred(*f, v) {
                        return Some(x);
                    }
                    stack.extend(v.iter());
                }
                Node::Add(v) | Node::Mul(v) => stack.extend(v.iter()),
                Node::Pow(b, x) => stack.extend([*b, *x]),
                _ => {}
            }
        }
        None
    }

    /// Number of distinct nodes reachable from `roots` (the DAG size, shared nodes once).
    pub fn dag_size(&self, roots: &[ExprId]) -> usize {
        let mut seen = rustc_hash::FxHashSet::default();
        let mut stack: Vec<ExprId> = roots.to_vec();
        while let Some(x) = stack.pop() {
            if !seen.insert(x) {
                continue;
            }
            match self.node(x) {
                Node::Add(v) | Node::Mul(v) | Node::Call(_, v) => stack.extend(v.iter()),
                Node::Pow(b, x) => stack.extend([*b, *x]),
                _ => {}
            }
        }
        seen.len()
    }

    /// The expression as plain `.ocp` text.
    pub fn text(&self, e: ExprId) -> String {
        Text::new(self).expr(e)
    }

    /// The expression as LaTeX.
    pub fn latex(&self, e: ExprId) -> String {
        Latex::new(self).expr(e)
    }
}

#[cfg(test)]
mod tests;

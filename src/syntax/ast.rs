//! The abstract syntax tree: statements and expressions with their spans.

use crate::diagnostic::Span;

#[derive(Clone, Debug, PartialEq)]
pub struct Ident {
    pub name: String,
    pub span: Span,
}

#[derive(Clone, Debug, PartialEq)]
pub enum ExprKind {
    Num(f64),
    Name(String),
    /// `f(a, b)`; also `x(tf)` (a state at a time) and `integral(g)`.
    Call(Ident, Vec<Expr>),
    /// `z1''`: the k-th derivative of a name (flat outputs in `flatmap` lines).
    Derivative(Ident, usize),
    Neg(Box<Expr>),
    /// `a + b - c`: the terms in order, each with whether it is subtracted. A chain of `+`
    /// and `-` is one node, so a long sum does not make the tree deep.
    Sum(Vec<(bool, Expr)>),
    /// `a * b / c`: the factors in order, each with whether it divides.
    Product(Vec<(bool, Expr)>),
    Pow(Box<Expr>, Box<Expr>),
}

#[derive(Clone, Debug, PartialEq)]
pub struct Expr {
    pub kind: ExprKind,
    pub span: Span,
}

impl Expr {
    /// The factors of a product, each with whether it divides, and whether the product is
    /// negated (by unary minus on a factor); products inside undivided factors are merged.
    /// Lowering the chain as one product keeps `4*(x + y)/z` and `-(x + y)/z` from
    /// distributing the number over the sum early.
    pub fn product_chain(&self) -> (bool, Vec<(&Expr, bool)>) {
        let mut out = Vec::new();
        let mut negated = false;
        let mut stack = vec![(self, false)];
        while let Some((e, inv)) = stack.pop() {
            match &e.kind {
                ExprKind::Product(fs) if !inv => {
                    stack.extend(fs.iter().rev().map(|(d, f)| (f, *d)));
                }
                ExprKind::Neg(x) => {
                    negated = !negated;
                    stack.push((x, inv));
                }
                _ => out.push((e, inv)),
            }
        }
        (negated, out)
    }
}

/// `name = value` (constants, guesses).
#[derive(Clone, Debug, PartialEq)]
pub struct Def {
    pub name: Ident,
    pub value: Expr,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Interval {
    pub lo: Expr,
    pub hi: Expr,
    pub span: Span,
}

/// A declared state or control, with bounds `name in [lo, hi]` when given.
#[derive(Clone, Debug, PartialEq)]
pub struct Declared {
    pub name: Ident,
    pub bounds: Option<Interval>,
}

#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub enum Relation {
    Le,
    Ge,
    Eq,
}

/// `first rel expr [rel expr]` after `subject to`.
#[derive(Clone, Debug, PartialEq)]
pub struct Constraint {
    pub first: Expr,
    pub rest: Vec<(Relation, Span, Expr)>,
    pub span: Span,
}

impl Constraint {
    /// The constraint as an equation `lhs = rhs`, if that is what it is.
    pub fn as_equation(&self) -> Option<Equation> {
        match &self.rest[..] {
            [(Relation::Eq, _, rhs)] => {
                Some(Equation { lhs: self.first.clone(), rhs: rhs.clone(), span: self.span })
            }
            _ => None,
        }
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct Equation {
    pub lhs: Expr,
    pub rhs: Expr,
    pub span: Span,
}

#[derive(Clone, Debug, PartialEq)]
pub enum StmtKind {
    Problem(Ident),
    Constant(Vec<Def>),
    Time {
        var: Ident,
        interval: Interval,
    },
    Let(Vec<Def>),
    State(Vec<Declared>),
    Control(Vec<Declared>),
    Variable(Vec<Ident>),
    Objective {
        maximize: bool,
        keyword: Span,
        expr: Expr,
    },
    SubjectTo(Vec<Constraint>),
    Guess(Vec<Def>),
    /// `feedback u = law`: a control given by a law of the states, the time and lets.
    Feedback(Vec<Def>),
    /// `flat z1 = x, z2 = y`: flat outputs as expressions of the states and controls.
    Flat(Vec<Def>),
    /// `flatmap theta = atan2(z2', z1')`: a state or control in the flat outputs' derivatives.
    FlatMap(Vec<Def>),
    /// `lyapunov V`: a Lyapunov candidate for the closed loop.
    Lyapunov(Expr),
    Dynamics {
        state: Ident,
        rhs: Expr,
    },
    Equations(Vec<Equation>),
}

#[derive(Clone, Debug, PartialEq)]
pub struct Stmt {
    pub kind: StmtKind,
    pub span: Span,
}

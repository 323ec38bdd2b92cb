//! A flat instruction tape compiled from the expression DAG.

use crate::symbolic::{Arena, ExprId, Func, Node, Sym, apply};
use rustc_hash::FxHashMap;

#[derive(Copy, Clone, Debug)]
enum Op {
    Const(f64),
    Input(u32),
    Add(u32, u32),
    Mul(u32, u32),
    Recip(u32),
    Square(u32),
    Sqrt(u32),
    PowI(u32, i32),
    PowF(u32, u32),
    Call1(Func, u32),
    Call2(Func, u32, u32),
}

/// A symbol that is neither an input nor a known constant.
#[derive(Debug, Clone, PartialEq)]
pub struct TapeError {
    pub symbol: String,
}

/// Straight-line code evaluating several outputs of the same inputs.
#[derive(Clone, Debug)]
pub struct Tape {
    ops: Vec<Op>,
    outputs: Vec<u32>,
    n_inputs: usize,
}

struct Builder<'a> {
    arena: &'a Arena,
    inputs: FxHashMap<Sym, u32>,
    constants: &'a FxHashMap<Sym, f64>,
    ops: Vec<Op>,
    memo: FxHashMap<ExprId, u32>,
    consts: FxHashMap<u64, u32>,
}

impl Builder<'_> {
    fn push(&mut self, op: Op) -> u32 {
        self.ops.push(op);
        (self.ops.len() - 1) as u32
    }

    fn constant(&mut self, v: f64) -> u32 {
        if let Some(&r) = self.consts.get(&v.to_bits()) {
            return r;
        }
        let r = self.push(Op::Const(v));
        self.consts.insert(v.to_bits(), r);
        r
    }

    fn fold(&mut self, regs: Vec<u32>, op: fn(u32, u32) -> Op) -> u32 {
        let mut it = regs.into_iter();
        let first = it.next().unwrap_or(0);
        it.fold(first, |acc, r| self.push(op(acc, r)))
    }

    fn emit(&mut self, e: ExprId) -> Result<u32, TapeError> {
        if let Some(&r) = self.memo.get(&e) {
            return Ok(r);
        }
        let r = match self.arena.node(e) {
            Node::Num(b) => self.constant(f64::from_bits(*b)),
            Node::Sym(s) => match (self.inputs.get(s), self.constants.get(s)) {
                (Some(&i), _) => self.push(Op::Input(i)),
                (None, Some(&v)) => self.constant(v),
                (None, None) => return Err(TapeError { symbol: self.arena.sym_name(*s).to_string() }),
            },
            Node::Add(ts) => {
                let regs = ts.iter().map(|&t| self.emit(t)).collect::<Result<Vec<_>, _>>()?;
                self.fold(regs, Op::Add)
            }
            Node::Mul(fs) => {
                let regs = fs.iter().map(|&f| self.emit(f)).collect::<Result<Vec<_>, _>>()?;
                self.fold(regs, Op::Mul)
            }
            Node::Pow(b, x) => {
                let (b, x) = (*b, *x);
                let rb = self.emit(b)?;
                match self.arena.as_num(x) {
                    Some(-1.0) => self.push(Op::Recip(rb)),
                    Some(2.0) => self.push(Op::Square(rb)),
                    Some(0.5) => self.push(Op::Sqrt(rb)),
                    Some(-0.5) => {
                        let s = self.push(Op::Sqrt(rb));
                        self.push(Op::Recip(s))
                    }
                    Some(v) if v == v.round() && v.abs() <= 64.0 => self.push(Op::PowI(rb, v as i32)),
                    _ => {
                        let rx = self.emit(x)?;
                        self.push(Op::PowF(rb, rx))
                    }
                }
            }
            Node::Call(f, args) => {
                let f = *f;
                let regs = args.iter().map(|&a| self.emit(a)).collect::<Result<Vec<_>, _>>()?;
                match regs[..] {
                    [a] => self.push(Op::Call1(f, a)),
                    [a, b] => self.push(Op::Call2(f, a, b)),
                    _ => self.constant(f64::NAN),
                }
            }
        };
        self.memo.insert(e, r);
        Ok(r)
    }
}

impl Tape {
    /// Compiles `outputs` as functions of `inputs`; other symbols take their value from
    /// `constants`.
    pub fn compile(
        arena: &Arena,
        inputs: &[Sym],
        constants: &FxHashMap<Sym, f64>,
        outputs: &[ExprId],
    ) -> Result<Tape, TapeError> {
        let mut b = Builder {
            arena,
            inputs: inputs.iter().enumerate().map(|(i, &s)| (s, i as u32)).collect(),
            constants,
            ops: Vec::new(),
            memo: FxHashMap::default(),
            consts: FxHashMap::default(),
        };
        let outs = outputs.iter().map(|&e| b.emit(e)).collect::<Result<Vec<_>, _>>()?;
        Ok(Tape { ops: b.ops, outputs: outs, n_inputs: inputs.len() })
    }

    pub fn n_inputs(&self) -> usize {
        self.n_inputs
    }

    pub fn n_outputs(&self) -> usize {
        self.outputs.len()
    }

    /// The size of the register file `eval` needs.
    pub fn n_registers(&self) -> usize {
        self.ops.len()
    }

    /// Evaluates every output. `regs` must hold `n_registers()` values (caller-owned scratch).
    pub fn eval(&self, inputs: &[f64], regs: &mut [f64], out: &mut [f64]) {
        assert!(regs.len() >= self.ops.len() && inputs.len() >= self.n_inputs);
        let regs = &mut regs[..self.ops.len()];
        for (i, op) in self.ops.iter().enumerate() {
            // SAFETY: `compile` only emits operands that refer to earlier instructions
            // (k < i < ops.len() = regs.len()) and inputs below n_inputs (checked above);
            // skipping the bounds checks makes the hot loop about twice as fast.
            let r = |k: u32| unsafe { *regs.get_unchecked(k as usize) };
            let v = match *op {
                Op::Const(c) => c,
                // SAFETY: k < n_inputs <= inputs.len(), asserted above.
                Op::Input(k) => unsafe { *inputs.get_unchecked(k as usize) },
                Op::Add(a, b) => r(a) + r(b),
                Op::Mul(a, b) => r(a) * r(b),
                Op::Recip(a) => 1.0 / r(a),
                Op::Square(a) => r(a) * r(a),
                Op::Sqrt(a) => r(a).sqrt(),
                Op::PowI(a, n) => r(a).powi(n),
                Op::PowF(a, b) => r(a).powf(r(b)),
                Op::Call1(f, a) => apply(f, &[r(a)]),
                Op::Call2(f, a, b) => apply(f, &[r(a), r(b)]),
            };
            regs[i] = v;
        }
        for (o, &k) in out.iter_mut().zip(&self.outputs) {
            *o = regs[k as usize];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::lower_free;
    use crate::symbolic::eval;

    #[test]
    fn tape_matches_tree_evaluation() {
        let mut a = Arena::new();
        let srcs = [
            "x*sin(y)^2 + sqrt(x^2 + 1)/y",
            "exp(-x)*atan2(y, x) - x^-3 + x^1.5",
            "min(x, y)*sign(x - y) + abs(x)",
        ];
        let exprs: Vec<ExprId> = srcs.iter().map(|s| lower_free(s, &mut a).unwrap()).collect();
        let (x, y) = (a.symbol("x"), a.symbol("y"));
        let tape = Tape::compile(&a, &[x, y], &FxHashMap::default(), &exprs).unwrap();
        let mut regs = vec![0.0; tape.n_registers()];
        let mut out = vec![0.0; tape.n_outputs()];
        for pt in [(0.7, 1.3), (2.0, -0.4), (1.1, 1.1)] {
            tape.eval(&[pt.0, pt.1], &mut regs, &mut out);
            for (k, &e) in exprs.iter().enumerate() {
                let v = eval(&a, e, &|s| Some(if s == x { pt.0 } else { pt.1 })).unwrap();
                assert!((v - out[k]).abs() <= 1e-13 * (1.0 + v.abs()), "{}: {v} vs {}", srcs[k], out[k]);
            }
        }
    }

    #[test]
    fn unknown_symbols_are_reported() {
        let mut a = Arena::new();
        let e = lower_free("x + k", &mut a).unwrap();
        let x = a.symbol("x");
        let err = Tape::compile(&a, &[x], &FxHashMap::default(), &[e]).unwrap_err();
        assert_eq!(err.symbol, "k");
    }
}

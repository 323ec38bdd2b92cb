//! A flat instruction tape compiled from the expression DAG.

use crate::symbolic::{Arena, ExprId, Func, Node, Sym, apply};
use rustc_hash::FxHashMap;

/// One instruction over registers of type `R`: builder-side virtual registers while
/// compiling, register-file indices in the finished tape.
#[derive(Copy, Clone, Debug, PartialEq, Eq, Hash)]
enum Op<R> {
    Add(R, R),
    Mul(R, R),
    Recip(R),
    Square(R),
    Sqrt(R),
    PowI(R, i32),
    PowF(R, R),
    Call1(Func, R),
    Call2(Func, R, R),
}

impl<R: Copy> Op<R> {
    fn map<S>(self, mut f: impl FnMut(R) -> S) -> Op<S> {
        match self {
            Op::Add(a, b) => Op::Add(f(a), f(b)),
            Op::Mul(a, b) => Op::Mul(f(a), f(b)),
            Op::Recip(a) => Op::Recip(f(a)),
            Op::Square(a) => Op::Square(f(a)),
            Op::Sqrt(a) => Op::Sqrt(f(a)),
            Op::PowI(a, n) => Op::PowI(f(a), n),
            Op::PowF(a, b) => Op::PowF(f(a), f(b)),
            Op::Call1(g, a) => Op::Call1(g, f(a)),
            Op::Call2(g, a, b) => Op::Call2(g, f(a), f(b)),
        }
    }

    /// The value from operand values `r` (the one definition both evaluators and the
    /// constant folding share).
    #[inline(always)]
    fn apply(self, r: impl Fn(R) -> f64) -> f64 {
        match self {
            Op::Add(a, b) => r(a) + r(b),
            Op::Mul(a, b) => r(a) * r(b),
            Op::Recip(a) => 1.0 / r(a),
            Op::Square(a) => {
                let x = r(a);
                x * x
            }
            Op::Sqrt(a) => r(a).sqrt(),
            Op::PowI(a, n) => r(a).powi(n),
            Op::PowF(a, b) => r(a).powf(r(b)),
            Op::Call1(f, a) => apply(f, &[r(a)]),
            Op::Call2(f, a, b) => apply(f, &[r(a), r(b)]),
        }
    }
}

/// A builder-side register: an input, a constant, or the result of an instruction.
#[derive(Copy, Clone, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
enum V {
    In(u32),
    K(u32),
    Op(u32),
}

/// A symbol that is neither an input nor a known constant.
#[derive(Debug, Clone, PartialEq)]
pub struct TapeError {
    pub symbol: String,
}

/// Straight-line code evaluating several outputs of the same inputs. The register file is
/// `[inputs | constants | instruction results]`: inputs and constants are copied in, not
/// executed, and the instructions are folded and shared at compile time.
#[derive(Clone, Debug)]
pub struct Tape {
    ops: Vec<Op<u32>>,
    consts: Vec<f64>,
    outputs: Vec<u32>,
    n_inputs: usize,
}

/// A [`Tape`] cut by [`Tape::split`].
#[derive(Clone, Debug)]
pub struct Split {
    pub fixed: Tape,
    pub rest: Tape,
}

/// Points evaluated together by [`Tape::eval_lanes`]: each instruction runs over this many
/// values, which amortises its dispatch and lets the arithmetic vectorise.
pub const LANES: usize = 8;

/// One register of [`Tape::eval_lanes`]: a value per lane.
pub type Lanes = [f64; LANES];

/// Caller-owned scratch of [`Tape::eval_points`].
#[derive(Default, Clone, Debug)]
pub struct LaneScratch {
    point: Vec<f64>,
    inputs: Vec<Lanes>,
    regs: Vec<Lanes>,
    out: Vec<Lanes>,
}

struct Builder<'a> {
    arena: &'a Arena,
    inputs: FxHashMap<Sym, u32>,
    constants: &'a FxHashMap<Sym, f64>,
    ops: Vec<Op<V>>,
    consts: Vec<f64>,
    memo: FxHashMap<ExprId, V>,
    const_of: FxHashMap<u64, V>,
    shared: FxHashMap<Op<V>, V>,
}

impl Builder<'_> {
    fn value(&self, v: V) -> Option<f64> {
        match v {
            V::K(c) => Some(self.consts[c as usize]),
            _ => None,
        }
    }

    /// An instruction, folded when its operands are constants and shared when an equal one
    /// exists (operands of sums and products in canonical order).
    fn push(&mut self, op: Op<V>) -> V {
        let op = match op {
            Op::Add(a, b) if b < a => Op::Add(b, a),
            Op::Mul(a, b) if b < a => Op::Mul(b, a),
            op => op,
        };
        let mut all_const = true;
        op.map(|r| all_const &= matches!(r, V::K(_)));
        if all_const {
            let v = op.apply(|r| self.value(r).unwrap_or(f64::NAN));
            return self.constant(v);
        }
        if let Some(&r) = self.shared.get(&op) {
            return r;
        }
        self.ops.push(op);
        let r = V::Op((self.ops.len() - 1) as u32);
        self.shared.insert(op, r);
        r
    }

    fn constant(&mut self, v: f64) -> V {
        if let Some(&r) = self.const_of.get(&v.to_bits()) {
            return r;
        }
        self.consts.push(v);
        let r = V::K((self.consts.len() - 1) as u32);
        self.const_of.insert(v.to_bits(), r);
        r
    }

    /// An n-ary sum or product: its constant operands combined into one (dropped when it is
    /// the operation's identity), the rest folded left to right, the constant applied last.
    fn fold(
        &mut self,
        regs: Vec<V>,
        op: fn(V, V) -> Op<V>,
        combine: fn(f64, f64) -> f64,
        identity: f64,
    ) -> V {
        let mut k: Option<f64> = None;
        let mut rest = Vec::with_capacity(regs.len());
        for r in regs {
            match self.value(r) {
                Some(c) => k = Some(k.map_or(c, |acc| combine(acc, c))),
                None => rest.push(r),
            }
        }
        match k {
            Some(c) if c != identity || rest.is_empty() => {
                // Last, so that products and sums differing only in their constant share
                // the rest.
                let c = self.constant(c);
                rest.push(c);
            }
            _ => {}
        }
        let mut it = rest.into_iter();
        match it.next() {
            Some(first) => it.fold(first, |acc, r| self.push(op(acc, r))),
            None => self.constant(identity),
        }
    }

    fn emit(&mut self, e: ExprId) -> Result<V, TapeError> {
        if let Some(&r) = self.memo.get(&e) {
            return Ok(r);
        }
        let r = match self.arena.node(e) {
            Node::Num(b) => self.constant(f64::from_bits(*b)),
            Node::Sym(s) => match (self.inputs.get(s), self.constants.get(s)) {
                (Some(&i), _) => V::In(i),
                (None, Some(&v)) => self.constant(v),
                (None, None) => return Err(TapeError { symbol: self.arena.sym_name(*s).to_string() }),
            },
            Node::Add(ts) => {
                let regs = ts.iter().map(|&t| self.emit(t)).collect::<Result<Vec<_>, _>>()?;
                self.fold(regs, Op::Add, |a, b| a + b, 0.0)
            }
            Node::Mul(fs) => {
                let regs = fs.iter().map(|&f| self.emit(f)).collect::<Result<Vec<_>, _>>()?;
                self.fold(regs, Op::Mul, |a, b| a * b, 1.0)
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
            consts: Vec::new(),
            memo: FxHashMap::default(),
            const_of: FxHashMap::default(),
            shared: FxHashMap::default(),
        };
        let outs = outputs.iter().map(|&e| b.emit(e)).collect::<Result<Vec<_>, _>>()?;
        let (ni, nc) = (inputs.len() as u32, b.consts.len() as u32);
        let reg = |v: V| match v {
            V::In(i) => i,
            V::K(c) => ni + c,
            V::Op(j) => ni + nc + j,
        };
        Ok(Tape {
            ops: b.ops.iter().map(|op| op.map(reg)).collect(),
            consts: b.consts,
            outputs: outs.into_iter().map(reg).collect(),
            n_inputs: inputs.len(),
        })
    }

    pub fn n_inputs(&self) -> usize {
        self.n_inputs
    }

    pub fn n_outputs(&self) -> usize {
        self.outputs.len()
    }

    /// The size of the register file `eval` needs.
    pub fn n_registers(&self) -> usize {
        self.n_inputs + self.consts.len() + self.ops.len()
    }

    /// How many instructions run per evaluation (inputs and constants are copied, not run).
    pub fn n_instructions(&self) -> usize {
        self.ops.len()
    }

    /// The tape cut in two for many evaluations that differ only in the inputs `varying`:
    /// `fixed` computes, from all the inputs, every value that does not depend on them and
    /// that the rest needs; `rest` takes `[varying inputs (in the order given), fixed's
    /// outputs]` and gives this tape's outputs. Whatever `fixed` computes then costs once,
    /// not once per evaluation.
    pub fn split(&self, varying: &[usize]) -> Split {
        let (ni, nc) = (self.n_inputs, self.consts.len());
        let base = ni + nc;
        // Which registers depend on a varying input.
        let mut moves = vec![false; self.n_registers()];
        for &i in varying {
            moves[i] = true;
        }
        for (j, op) in self.ops.iter().enumerate() {
            let mut any = false;
            op.map(|r| any |= moves[r as usize]);
            moves[base + j] = any;
        }
        // Fixed registers the rest reads (inputs and instruction results; constants stay
        // constants): they become `fixed`'s outputs and `rest`'s inputs after the varying.
        let mut live: Vec<u32> = Vec::new();
        let mut live_at: FxHashMap<u32, u32> = FxHashMap::default();
        let mut need = |r: u32, live: &mut Vec<u32>| {
            let k = r as usize;
            if !moves[k] && !(ni..base).contains(&k) && !live_at.contains_key(&r) {
                live_at.insert(r, (varying.len() + live.len()) as u32);
                live.push(r);
            }
        };
        for (j, op) in self.ops.iter().enumerate() {
            if moves[base + j] {
                op.map(|r| need(r, &mut live));
            }
        }
        for &o in &self.outputs {
            need(o, &mut live);
        }
        // `fixed`: the same register file, the varying instructions left out (their
        // registers are never read by the fixed ones).
        let mut fixed_reg = vec![0u32; self.n_registers()];
        let mut fixed_ops = Vec::new();
        for (k, slot) in fixed_reg.iter_mut().enumerate().take(base) {
            *slot = k as u32;
        }
        for (j, op) in self.ops.iter().enumerate() {
            if !moves[base + j] {
                fixed_reg[base + j] = (base + fixed_ops.len()) as u32;
                fixed_ops.push(op.map(|r| fixed_reg[r as usize]));
            }
        }
        let fixed = Tape {
            ops: fixed_ops,
            consts: self.consts.clone(),
            outputs: live.iter().map(|&r| fixed_reg[r as usize]).collect(),
            n_inputs: ni,
        };
        // `rest`: inputs [varying, live], then the constants it uses, then the varying
        // instructions.
        let rest_inputs = (varying.len() + live.len()) as u32;
        let mut rest_reg: FxHashMap<u32, u32> = live_at;
        for (k, &i) in varying.iter().enumerate() {
            rest_reg.insert(i as u32, k as u32);
        }
        let mut consts = Vec::new();
        let mut use_const = |r: u32, rest_reg: &mut FxHashMap<u32, u32>| {
            if (ni..base).contains(&(r as usize)) && !rest_reg.contains_key(&r) {
                rest_reg.insert(r, rest_inputs + consts.len() as u32);
                consts.push(self.consts[r as usize - ni]);
            }
        };
        for (j, op) in self.ops.iter().enumerate() {
            if moves[base + j] {
                op.map(|r| use_const(r, &mut rest_reg));
            }
        }
        for &o in &self.outputs {
            use_const(o, &mut rest_reg);
        }
        let rest_base = rest_inputs + consts.len() as u32;
        let mut rest_ops = Vec::new();
        for (j, op) in self.ops.iter().enumerate() {
            if moves[base + j] {
                let mapped = op.map(|r| rest_reg[&r]);
                rest_reg.insert((base + j) as u32, rest_base + rest_ops.len() as u32);
                rest_ops.push(mapped);
            }
        }
        let rest = Tape {
            ops: rest_ops,
            consts,
            outputs: self.outputs.iter().map(|r| rest_reg[r]).collect(),
            n_inputs: rest_inputs as usize,
        };
        Split { fixed, rest }
    }

    /// Evaluates every output. `regs` must hold `n_registers()` values (caller-owned scratch).
    pub fn eval(&self, inputs: &[f64], regs: &mut [f64], out: &mut [f64]) {
        let (ni, base) = (self.n_inputs, self.n_inputs + self.consts.len());
        let regs = &mut regs[..base + self.ops.len()];
        regs[..ni].copy_from_slice(&inputs[..ni]);
        regs[ni..base].copy_from_slice(&self.consts);
        for (i, op) in self.ops.iter().enumerate() {
            // SAFETY: `compile` only emits operands that refer to inputs, constants or earlier
            // instructions (below base + i < regs.len()); skipping the bounds checks makes
            // the hot loop about twice as fast.
            let v = op.apply(|k| unsafe { *regs.get_unchecked(k as usize) });
            regs[base + i] = v;
        }
        for (o, &k) in out.iter_mut().zip(&self.outputs) {
            *o = regs[k as usize];
        }
    }

    /// Evaluates every output at `points` independent points, [`LANES`] at a time:
    /// `input(p, buf)` writes point `p`'s inputs into `buf`; its outputs go to
    /// `out[p * n_outputs()..]`.
    pub fn eval_points(
        &self,
        points: usize,
        w: &mut LaneScratch,
        mut input: impl FnMut(usize, &mut [f64]),
        out: &mut [f64],
    ) {
        let no = self.outputs.len();
        let mut point = std::mem::take(&mut w.point);
        point.resize(self.n_inputs, 0.0);
        self.eval_blocks(
            points,
            w,
            |start, len, inputs| {
                for l in 0..len {
                    input(start + l, &mut point);
                    for (lanes, &v) in inputs.iter_mut().zip(&point) {
                        lanes[l] = v;
                    }
                }
            },
            |start, len, lanes_out| {
                for (l, p) in (start..start + len).enumerate() {
                    for (o, lanes) in out[p * no..(p + 1) * no].iter_mut().zip(lanes_out) {
                        *o = lanes[l];
                    }
                }
            },
        );
        w.point = point;
    }

    /// [`Tape::eval_points`] by blocks of [`LANES`] points, without a copy per point:
    /// `input(start, len, inputs)` writes lanes `0..len` of every input for the points
    /// `start..start + len`, `output(start, len, out)` reads the same lanes of every output.
    pub fn eval_blocks(
        &self,
        points: usize,
        w: &mut LaneScratch,
        mut input: impl FnMut(usize, usize, &mut [Lanes]),
        mut output: impl FnMut(usize, usize, &[Lanes]),
    ) {
        let no = self.outputs.len();
        w.inputs.resize(self.n_inputs, [0.0; LANES]);
        w.regs.resize(w.regs.len().max(self.n_registers()), [0.0; LANES]);
        w.out.resize(w.out.len().max(no), [0.0; LANES]);
        for start in (0..points).step_by(LANES) {
            let len = (points - start).min(LANES);
            input(start, len, &mut w.inputs);
            if len < LANES {
                // Unused lanes repeat the last point (a valid input: no spurious NaN work).
                for lanes in &mut w.inputs {
                    let last = lanes[len - 1];
                    lanes[len..].fill(last);
                }
            }
            self.eval_lanes(&w.inputs, &mut w.regs, &mut w.out);
            output(start, len, &w.out[..no]);
        }
    }

    /// Evaluates every output at [`LANES`] points at once: `inputs[j][l]` is input `j` of
    /// point `l`, `out[o][l]` output `o`; `regs` holds `n_registers()` lanes (scratch).
    pub fn eval_lanes(&self, inputs: &[Lanes], regs: &mut [Lanes], out: &mut [Lanes]) {
        let (ni, base) = (self.n_inputs, self.n_inputs + self.consts.len());
        let regs = &mut regs[..base + self.ops.len()];
        regs[..ni].copy_from_slice(&inputs[..ni]);
        for (r, &c) in regs[ni..base].iter_mut().zip(&self.consts) {
            *r = [c; LANES];
        }
        for (i, op) in self.ops.iter().enumerate() {
            // SAFETY: as in `eval`, every operand is below base + i < regs.len().
            let r = |k: u32| unsafe { *regs.get_unchecked(k as usize) };
            let v: Lanes = match *op {
                Op::Add(a, b) => {
                    let (x, y) = (r(a), r(b));
                    std::array::from_fn(|l| x[l] + y[l])
                }
                Op::Mul(a, b) => {
                    let (x, y) = (r(a), r(b));
                    std::array::from_fn(|l| x[l] * y[l])
                }
                Op::Square(a) => {
                    let x = r(a);
                    std::array::from_fn(|l| x[l] * x[l])
                }
                Op::Recip(a) => {
                    let x = r(a);
                    std::array::from_fn(|l| 1.0 / x[l])
                }
                Op::Sqrt(a) => {
                    let x = r(a);
                    std::array::from_fn(|l| x[l].sqrt())
                }
                op => {
                    let regs = &*regs;
                    std::array::from_fn(|l| op.apply(|k| regs[k as usize][l]))
                }
            };
            regs[base + i] = v;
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
    fn constants_fold_and_equal_instructions_are_shared() {
        let mut a = Arena::new();
        let exprs: Vec<ExprId> = ["2*3*x*y", "x*y*z + 1 + 2", "sin(2*0.5)*x"]
            .iter()
            .map(|s| lower_free(s, &mut a).unwrap())
            .collect();
        let syms: Vec<Sym> = ["x", "y", "z"].iter().map(|n| a.symbol(n)).collect();
        let tape = Tape::compile(&a, &syms, &FxHashMap::default(), &exprs).unwrap();
        // x*y once (shared), 6*(x*y), (x*y)*z, +3, sin(1)*x: no instruction on constants alone.
        assert_eq!(tape.n_instructions(), 5, "{tape:?}");
        let mut regs = vec![0.0; tape.n_registers()];
        let mut out = vec![0.0; 3];
        tape.eval(&[1.5, -2.0, 0.25], &mut regs, &mut out);
        let want = [6.0 * 1.5 * -2.0, 1.5 * -2.0 * 0.25 + 3.0, 1f64.sin() * 1.5];
        for (o, w) in out.iter().zip(want) {
            assert!((o - w).abs() < 1e-14, "{out:?} vs {want:?}");
        }
    }

    #[test]
    fn lanes_give_the_pointwise_values() {
        let mut a = Arena::new();
        let srcs =
            ["x*sin(y)^2 + sqrt(x^2 + 1)/y", "exp(-x)*atan2(y, x) - x^-3 + x^1.5", "min(x, y)*sign(x - y)"];
        let exprs: Vec<ExprId> = srcs.iter().map(|s| lower_free(s, &mut a).unwrap()).collect();
        let (x, y) = (a.symbol("x"), a.symbol("y"));
        let tape = Tape::compile(&a, &[x, y], &FxHashMap::default(), &exprs).unwrap();
        let pts: Vec<(f64, f64)> = (0..LANES).map(|l| (0.3 + 0.4 * l as f64, 1.7 - 0.5 * l as f64)).collect();
        let inputs = [std::array::from_fn(|l| pts[l].0), std::array::from_fn(|l| pts[l].1)];
        let mut regs = vec![[0.0; LANES]; tape.n_registers()];
        let mut out = vec![[0.0; LANES]; tape.n_outputs()];
        tape.eval_lanes(&inputs, &mut regs, &mut out);
        let mut sregs = vec![0.0; tape.n_registers()];
        let mut sout = vec![0.0; tape.n_outputs()];
        for (l, &(px, py)) in pts.iter().enumerate() {
            tape.eval(&[px, py], &mut sregs, &mut sout);
            for o in 0..srcs.len() {
                assert!(
                    out[o][l].to_bits() == sout[o].to_bits(),
                    "{} at lane {l}: {} vs {}",
                    srcs[o],
                    out[o][l],
                    sout[o]
                );
            }
        }
    }

    #[test]
    fn a_split_tape_gives_the_whole_tapes_values_and_repeats_only_what_varies() {
        let mut a = Arena::new();
        let srcs = ["x*sin(y)^2 + u*cos(y) + u^2", "exp(y)*2", "u", "x + 1", "3"];
        let exprs: Vec<ExprId> = srcs.iter().map(|s| lower_free(s, &mut a).unwrap()).collect();
        let syms: Vec<Sym> = ["x", "u", "y"].iter().map(|n| a.symbol(n)).collect();
        let tape = Tape::compile(&a, &syms, &FxHashMap::default(), &exprs).unwrap();
        let Split { fixed, rest } = tape.split(&[1]);
        // What varies with u: cos(y)*u, u^2 and the two sums; sin, cos, exp and x + 1 are fixed.
        assert_eq!(rest.n_instructions(), 4, "{rest:?}");
        assert_eq!(fixed.n_instructions() + rest.n_instructions(), tape.n_instructions());
        let (mut r0, mut o0) = (vec![0.0; tape.n_registers()], vec![0.0; srcs.len()]);
        let (mut r1, mut live) = (vec![0.0; fixed.n_registers()], vec![0.0; fixed.n_outputs()]);
        let (mut r2, mut o2) = (vec![0.0; rest.n_registers()], vec![0.0; srcs.len()]);
        for pt in [[0.7, -1.2, 1.3], [2.0, 0.5, -0.4]] {
            tape.eval(&pt, &mut r0, &mut o0);
            fixed.eval(&pt, &mut r1, &mut live);
            let input: Vec<f64> = std::iter::once(pt[1]).chain(live.iter().copied()).collect();
            rest.eval(&input, &mut r2, &mut o2);
            assert_eq!(o0, o2, "at {pt:?}");
        }
    }

    #[test]
    fn points_in_chunks_give_the_pointwise_values() {
        let mut a = Arena::new();
        let exprs: Vec<ExprId> =
            ["x*cos(y) + y^3", "exp(x - y)"].iter().map(|s| lower_free(s, &mut a).unwrap()).collect();
        let (x, y) = (a.symbol("x"), a.symbol("y"));
        let tape = Tape::compile(&a, &[x, y], &FxHashMap::default(), &exprs).unwrap();
        let mut w = LaneScratch::default();
        let (mut regs, mut one) = (vec![0.0; tape.n_registers()], vec![0.0; 2]);
        for points in [1, LANES - 1, LANES, 3 * LANES + 2] {
            let at = |p: usize, buf: &mut [f64]| {
                buf[0] = 0.1 * p as f64;
                buf[1] = 1.0 - 0.05 * p as f64;
            };
            let mut out = vec![f64::NAN; points * 2];
            tape.eval_points(points, &mut w, at, &mut out);
            for p in 0..points {
                tape.eval(&[0.1 * p as f64, 1.0 - 0.05 * p as f64], &mut regs, &mut one);
                assert_eq!(&out[2 * p..2 * p + 2], &one[..], "point {p} of {points}");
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

//! Numeric evaluation of expressions (memoised over the DAG, so shared nodes are computed once).

use super::{Arena, ExprId, Func, Node, Sym};
use rustc_hash::FxHashMap;

/// The value of a function at numeric arguments.
pub fn apply(f: Func, v: &[f64]) -> f64 {
    let a = v[0];
    match f {
        Func::Sin => a.sin(),
        Func::Cos => a.cos(),
        Func::Tan => a.tan(),
        Func::Asin => a.asin(),
        Func::Acos => a.acos(),
        Func::Atan => a.atan(),
        Func::Atan2 => a.atan2(v[1]),
        Func::Sinh => a.sinh(),
        Func::Cosh => a.cosh(),
        Func::Tanh => a.tanh(),
        Func::Exp => a.exp(),
        Func::Log => a.ln(),
        Func::Abs => a.abs(),
        Func::Min => a.min(v[1]),
        Func::Max => a.max(v[1]),
        // Series where the closed forms lose digits (sin x/x is exact for x ≠ 0 except at
        // 0; (x cos x − sin x)/x² cancels: 1e-8 relative at 1e-4).
        Func::Sinc if a.abs() < 1e-4 => 1.0 - a * a / 6.0,
        Func::Sinc => a.sin() / a,
        // Below 0.1 the series to x⁹ (next term < 2e-20); above it the closed form loses
        // at most about 3e-14 relative.
        Func::DSinc if a.abs() < 0.1 => {
            let a2 = a * a;
            a * (-1.0 / 3.0 + a2 * (1.0 / 30.0 + a2 * (-1.0 / 840.0 + a2 * (1.0 / 45360.0 - a2 / 3991680.0))))
        }
        Func::DSinc => (a * a.cos() - a.sin()) / (a * a),
        Func::Wrap => {
            let tau = std::f64::consts::TAU;
            let r = (a + std::f64::consts::PI).rem_euclid(tau) - std::f64::consts::PI;
            if r <= -std::f64::consts::PI { r + tau } else { r }
        }
        Func::Sign => {
            if a > 0.0 {
                1.0
            } else if a < 0.0 {
                -1.0
            } else {
                0.0
            }
        }
    }
}

pub(crate) fn pow(b: f64, x: f64) -> f64 {
    if x == x.round() && x.abs() <= 64.0 { b.powi(x as i32) } else { b.powf(x) }
}

/// Evaluates `e`, asking `env` for the value of each symbol; `None` if a symbol has no value.
pub fn eval(arena: &Arena, e: ExprId, env: &dyn Fn(Sym) -> Option<f64>) -> Option<f64> {
    let mut memo: FxHashMap<ExprId, f64> = FxHashMap::default();
    eval_memo(arena, e, env, &mut memo)
}

fn eval_memo(
    arena: &Arena,
    e: ExprId,
    env: &dyn Fn(Sym) -> Option<f64>,
    memo: &mut FxHashMap<ExprId, f64>,
) -> Option<f64> {
    if let Some(&v) = memo.get(&e) {
        return Some(v);
    }
    let v = match arena.node(e) {
        Node::Num(b) => f64::from_bits(*b),
        Node::Sym(s) => env(*s)?,
        Node::Add(ts) => {
            let mut s = 0.0;
            for &t in ts.iter() {
                s += eval_memo(arena, t, env, memo)?;
            }
            s
        }
        Node::Mul(fs) => {
            let mut p = 1.0;
            for &f in fs.iter() {
                p *= eval_memo(arena, f, env, memo)?;
            }
            p
        }
        Node::Pow(b, x) => {
            let (b, x) = (*b, *x);
            pow(eval_memo(arena, b, env, memo)?, eval_memo(arena, x, env, memo)?)
        }
        Node::Call(f, args) => {
            let f = *f;
            let mut v = [0.0; 2];
            for (i, &a) in args.iter().enumerate() {
                v[i] = eval_memo(arena, a, env, memo)?;
            }
            apply(f, &v[..args.len()])
        }
    };
    memo.insert(e, v);
    Some(v)
}

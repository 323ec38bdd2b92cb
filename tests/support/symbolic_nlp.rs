//! Test problems for the NLP solver written as formulas: exact first and second derivatives
//! from the symbolic core, compiled to tapes (as the direct method will do).

use ocp::model::lower_free;
use ocp::numeric::Tape;
use ocp::solver::nlp::{INFINITY, Problem};
use ocp::symbolic::{Arena, ExprId, Sym};
use rustc_hash::FxHashMap;

pub struct SymbolicNlp {
    n: usize,
    m: usize,
    x_l: Vec<f64>,
    x_u: Vec<f64>,
    g_l: Vec<f64>,
    g_u: Vec<f64>,
    f: Tape,
    grad: Tape,
    g: Tape,
    jac: Tape,
    jac_pattern: Vec<(usize, usize)>,
    hess: Tape,
    hess_pattern: Vec<(usize, usize)>,
    regs: Vec<f64>,
    input: Vec<f64>,
}

/// A constraint `lo ≤ expr ≤ hi` (use `±f64::INFINITY` for a missing side).
pub struct Row<'a>(pub f64, pub &'a str, pub f64);

impl SymbolicNlp {
    /// `vars`: names with bounds; `objective`; `rows`.
    pub fn new(vars: &[(&str, f64, f64)], objective: &str, rows: &[Row<'_>]) -> Self {
        let mut arena = Arena::new();
        let xs: Vec<Sym> = vars.iter().map(|(name, _, _)| arena.symbol(name)).collect();
        let f = lower_free(objective, &mut arena).expect("objective parses");
        let gs: Vec<ExprId> =
            rows.iter().map(|r| lower_free(r.1, &mut arena).expect("constraint parses")).collect();
        let sigma = arena.symbol("__sigma");
        let ys: Vec<Sym> = (0..gs.len()).map(|j| arena.symbol(&format!("__y{j}"))).collect();
        let n = xs.len();
        let m = gs.len();
        let grad: Vec<ExprId> = xs.iter().map(|&x| arena.diff(f, x)).collect();
        let mut jac_pattern = Vec::new();
        let mut jac = Vec::new();
        for (j, &g) in gs.iter().enumerate() {
            for (i, &x) in xs.iter().enumerate() {
                let d = arena.diff(g, x);
                if !arena.is_zero(d) {
                    jac_pattern.push((j, i));
                    jac.push(d);
                }
            }
        }
        // L = σ f + Σ yⱼ gⱼ
        let sigma_e = arena.var(sigma);
        let mut terms = vec![arena.mul(&[sigma_e, f])];
        for (j, &g) in gs.iter().enumerate() {
            let y = arena.var(ys[j]);
            terms.push(arena.mul(&[y, g]));
        }
        let lagrangian = arena.add(&terms);
        let mut hess_pattern = Vec::new();
        let mut hess = Vec::new();
        for i in 0..n {
            let di = arena.diff(lagrangian, xs[i]);
            for (k, &xk) in xs.iter().enumerate().take(i + 1) {
                let d = arena.diff(di, xk);
                if !arena.is_zero(d) {
                    hess_pattern.push((i, k));
                    hess.push(d);
                }
            }
        }
        let mut inputs = xs.clone();
        inputs.push(sigma);
        inputs.extend(&ys);
        let none = FxHashMap::default();
        let compile = |outs: &[ExprId]| Tape::compile(&arena, &inputs, &none, outs).expect("tape compiles");
        let tapes = [compile(&[f]), compile(&grad), compile(&gs), compile(&jac), compile(&hess)];
        let regs = vec![0.0; tapes.iter().map(|t| t.n_registers()).max().unwrap_or(0)];
        let [f, grad, g, jac, hess] = tapes;
        SymbolicNlp {
            n,
            m,
            x_l: vars.iter().map(|v| v.1).collect(),
            x_u: vars.iter().map(|v| v.2).collect(),
            g_l: rows.iter().map(|r| r.0).collect(),
            g_u: rows.iter().map(|r| r.2).collect(),
            f,
            grad,
            g,
            jac,
            jac_pattern,
            hess,
            hess_pattern,
            regs,
            input: vec![0.0; n + 1 + m],
        }
    }

    fn set(&mut self, x: &[f64], sigma: f64, y: Option<&[f64]>) {
        self.input[..self.n].copy_from_slice(x);
        self.input[self.n] = sigma;
        if let Some(y) = y {
            self.input[self.n + 1..].copy_from_slice(y);
        }
    }
}

fn clip(b: f64) -> f64 {
    b.clamp(-INFINITY, INFINITY)
}

impl Problem for SymbolicNlp {
    fn dimensions(&self) -> (usize, usize) {
        (self.n, self.m)
    }
    fn bounds(&self, x_l: &mut [f64], x_u: &mut [f64], g_l: &mut [f64], g_u: &mut [f64]) {
        for i in 0..self.n {
            x_l[i] = clip(self.x_l[i]);
            x_u[i] = clip(self.x_u[i]);
        }
        for j in 0..self.m {
            g_l[j] = clip(self.g_l[j]);
            g_u[j] = clip(self.g_u[j]);
        }
    }
    fn objective(&mut self, x: &[f64]) -> f64 {
        self.set(x, 1.0, None);
        let mut out = [0.0];
        self.f.eval(&self.input, &mut self.regs, &mut out);
        out[0]
    }
    fn gradient(&mut self, x: &[f64], out: &mut [f64]) {
        self.set(x, 1.0, None);
        self.grad.eval(&self.input, &mut self.regs, out);
    }
    fn constraints(&mut self, x: &[f64], out: &mut [f64]) {
        self.set(x, 1.0, None);
        self.g.eval(&self.input, &mut self.regs, out);
    }
    fn jacobian_pattern(&self) -> Vec<(usize, usize)> {
        self.jac_pattern.clone()
    }
    fn jacobian(&mut self, x: &[f64], out: &mut [f64]) {
        self.set(x, 1.0, None);
        self.jac.eval(&self.input, &mut self.regs, out);
    }
    fn hessian_pattern(&self) -> Vec<(usize, usize)> {
        self.hess_pattern.clone()
    }
    fn hessian(&mut self, x: &[f64], sigma: f64, y: &[f64], out: &mut [f64]) {
        self.set(x, sigma, Some(y));
        self.hess.eval(&self.input, &mut self.regs, out);
    }
}

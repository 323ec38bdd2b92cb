//! The numeric half of the flat maps' check: the identities evaluated at random points of
//! the outputs' jet (what simplification could not prove to be zero).

use super::tape::{Tape, TapeError};
use crate::flatness::{FlatDerivation, Identity};
use crate::symbolic::{Arena, Sym};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

/// The relative residual above which an identity fails.
pub const MAP_TOLERANCE: f64 = 1e-8;

/// The check's result.
#[derive(Clone, Debug)]
pub struct MapCheck {
    /// Every identity proved by simplification.
    pub proved: bool,
    /// The largest relative residual `|lhs − rhs| / (1 + max(|lhs|, |rhs|))` over the samples.
    pub max_residual: f64,
    /// Points at which every identity could be evaluated.
    pub samples: usize,
    pub failure: Option<MapFailure>,
}

/// The first point where an identity does not hold.
#[derive(Clone, Debug)]
pub struct MapFailure {
    pub of: Identity,
    pub point: Vec<(String, f64)>,
    pub lhs: f64,
    pub rhs: f64,
}

/// The identities compiled once; `check` samples them.
pub struct MapIdentities {
    tape: Tape,
    inputs: Vec<Sym>,
    names: Vec<String>,
    of: Vec<Identity>,
    proved: bool,
}

impl MapIdentities {
    pub fn new(arena: &Arena, d: &FlatDerivation, time: Sym) -> Result<Self, TapeError> {
        let mut inputs = d.jet_syms();
        inputs.push(time);
        let outs: Vec<_> = d.residuals.iter().flat_map(|r| [r.lhs, r.rhs]).collect();
        let tape = Tape::compile(arena, &inputs, &d.constants, &outs)?;
        let names = inputs.iter().map(|&s| arena.sym_name(s).to_string()).collect();
        Ok(MapIdentities {
            tape,
            inputs,
            names,
            of: d.residuals.iter().map(|r| r.of).collect(),
            proved: d.residuals.iter().all(|r| r.proved),
        })
    }

    /// Evaluates the identities at `samples` random jets (each coordinate uniform in
    /// [−2, 2], the time uniform over `times`), skipping points where a map is undefined.
    pub fn check(&self, times: (f64, f64), samples: usize, seed: u64) -> MapCheck {
        let mut rng = StdRng::seed_from_u64(seed);
        let ni = self.inputs.len();
        let mut x = vec![0.0; ni];
        let mut regs = vec![0.0; self.tape.n_registers()];
        let mut out = vec![0.0; self.tape.n_outputs()];
        let mut done = 0;
        let mut max_residual = 0.0f64;
        let mut failure = None;
        let (t0, t1) = if times.0 < times.1 { times } else { (times.0, times.0 + 1.0) };
        for _ in 0..samples * 4 {
            if done == samples {
                break;
            }
            for v in &mut x[..ni - 1] {
                *v = rng.random_range(-2.0..2.0);
            }
            x[ni - 1] = rng.random_range(t0..=t1);
            self.tape.eval(&x, &mut regs, &mut out);
            if out.iter().any(|v| !v.is_finite()) {
                continue;
            }
            done += 1;
            for (k, pair) in out.chunks_exact(2).enumerate() {
                let (l, r) = (pair[0], pair[1]);
                let rel = (l - r).abs() / (1.0 + l.abs().max(r.abs()));
                max_residual = max_residual.max(rel);
                if rel > MAP_TOLERANCE && failure.is_none() {
                    let point = self.names.iter().cloned().zip(x.iter().copied()).collect();
                    failure = Some(MapFailure { of: self.of[k], point, lhs: l, rhs: r });
                }
            }
        }
        MapCheck { proved: self.proved, max_residual, samples: done, failure }
    }
}

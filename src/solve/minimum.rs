//! Pontryagin's minimum principle, checked on a solution: the control must minimise H over
//! the admissible set at every time, not merely make ∂H/∂u vanish. `∂H/∂u = 0` is also
//! satisfied by maxima and saddles of H, which the BVP cannot tell from the minimum.
//!
//! At each checked node (every node up to [`MAX_SCANNED`], else that many spread evenly):
//! - a scan of H(t, x, p, ·) over the admissible set: a grid on each bounded component's
//!   interval, and on `u* ± R` for an unbounded one, with `R = 10 max(1, max |u|)` over the
//!   trajectory; one or two controls are scanned on the full grid, more coordinate-wise;
//! - the Legendre–Clebsch condition where u* is interior and H is not linear in u:
//!   ∂²H/∂u² (on the interior components) positive definite;
//! - for a component that H is linear in, a switching function ≈ 0 (a singular arc) makes
//!   the node "not checked": every value of that component gives the same H there.

use super::SolveError;
use crate::derive::{Derivation, LawKind};
use crate::model::{FinalTime, Ocp};
use crate::numeric::{LaneScratch, Split, Tape};
use crate::symbolic::{Arena, ExprId, Sym};
use rustc_hash::FxHashMap;

/// At most this many nodes are scanned (spread evenly); Legendre–Clebsch is checked at all.
const MAX_SCANNED: usize = 400;
/// Grid points per component: 1 or 2 controls (full grid), more (coordinate-wise).
const GRID_1D: usize = 81;
const GRID_2D: usize = 25;

/// The outcome of the check.
#[derive(Clone, Debug, Default)]
pub struct MinimumPrinciple {
    /// Nodes where the check ran and passed or failed.
    pub checked: usize,
    /// Nodes on a suspected singular arc (switching function ≈ 0), or where ∂²H/∂u² is
    /// singular: neither passed nor failed.
    pub not_checked: usize,
    /// Nodes where some admissible control gives a lower H, or Legendre–Clebsch fails.
    pub violations: usize,
    /// The largest `H(u*) − min H` found (≤ tolerance when the principle holds).
    pub worst_margin: f64,
    /// Time of the worst margin, and a control value that does better there.
    pub worst_time: Option<f64>,
    pub better_control: Option<Vec<f64>>,
    /// Times of the first and last violation.
    pub violation_span: Option<(f64, f64)>,
    /// Where a switching function ≈ 0: the longest run of consecutive such nodes when it
    /// is a suspected singular arc, else the first and last such node.
    pub singular_span: Option<(f64, f64)>,
    /// Runs of consecutive nodes with a switching function ≈ 0 (each a switch, or an arc).
    pub singular_runs: usize,
    /// Whether one run spans more than 1% of the horizon with no interval longer than 1% of
    /// it (a singular arc is suspected), rather than the neighbourhood of isolated switches.
    pub singular_arc: bool,
    /// What was scanned, in words.
    pub scan: String,
}

impl MinimumPrinciple {
    pub fn holds(&self) -> bool {
        self.violations == 0
    }
}

/// One admissible range per control.
#[derive(Clone, Debug)]
struct Range {
    lo: f64,
    hi: f64,
    bounded: bool,
    /// H is linear in this control (bang-bang): interior points tell nothing more.
    linear: bool,
}

/// H and ∂²H/∂u² as functions of the time, states, costates, all controls and tf.
pub(crate) struct Hamiltonian {
    tape: Tape,
    m: usize,
    regs: Vec<f64>,
    out: Vec<f64>,
    input: Vec<f64>,
    /// Where the controls start in the input.
    u_at: usize,
    /// H alone, cut at the controls: `scan.fixed` runs once per scanned point, `scan.rest`
    /// once per candidate control, from `[u, live]`.
    scan: Split,
    fixed_regs: Vec<f64>,
    live: Vec<f64>,
    /// Scratch of `h_many`: the evaluator's lanes; of `scan`: the candidates and their H.
    lanes: LaneScratch,
    cands: Vec<f64>,
    values: Vec<f64>,
}

impl Hamiltonian {
    pub fn new(
        arena: &Arena,
        p: &Ocp,
        d: &Derivation,
        values: &FxHashMap<Sym, f64>,
    ) -> Result<Self, SolveError> {
        let mut arena = arena.clone();
        let mut inputs = vec![p.time];
        inputs.extend(p.states.iter().map(|s| s.sym));
        inputs.extend(p.states.iter().map(|s| s.costate));
        let u_at = inputs.len();
        inputs.extend(p.controls.iter().map(|c| c.sym));
        if let FinalTime::Free { sym, .. } = &p.tf {
            inputs.push(*sym);
        }
        let mut outs: Vec<ExprId> = vec![d.hamiltonian];
        for c in &d.controls {
            for k in &p.controls {
                outs.push(arena.diff(c.dh_du, k.sym));
            }
        }
        let tape = Tape::compile(&arena, &inputs, values, &outs)?;
        let m = p.controls.len();
        let scan =
            Tape::compile(&arena, &inputs, values, &outs[..1])?.split(&(u_at..u_at + m).collect::<Vec<_>>());
        Ok(Hamiltonian {
            regs: vec![0.0; tape.n_registers()],
            out: vec![0.0; tape.n_outputs()],
            input: vec![0.0; inputs.len()],
            m,
            tape,
            u_at,
            fixed_regs: vec![0.0; scan.fixed.n_registers()],
            live: vec![0.0; scan.fixed.n_outputs()],
            scan,
            lanes: LaneScratch::default(),
            cands: Vec::new(),
            values: Vec::new(),
        })
    }

    /// Sets the point (t, z = [x, p], tf) at which H is then evaluated for several controls.
    fn at(&mut self, t: f64, z: &[f64], tf: Option<f64>) {
        self.input[0] = t;
        self.input[1..1 + z.len()].copy_from_slice(z);
        if let Some(tf) = tf {
            let last = self.input.len() - 1;
            self.input[last] = tf;
        }
    }

    fn h(&mut self, u: &[f64]) -> f64 {
        self.input[self.u_at..self.u_at + self.m].copy_from_slice(u);
        self.tape.eval(&self.input, &mut self.regs, &mut self.out);
        self.out[0]
    }

    /// H at the point set by `at` for every control in `us` (m values each), into `out`, the
    /// candidates evaluated together; `hessian` still refers to the last `h`.
    fn h_many(&mut self, us: &[f64], out: &mut Vec<f64>) {
        // Once per point, here rather than in `at`: beyond MAX_SCANNED most nodes are not
        // scanned. The controls' slots hold the last `h`'s: `fixed` does not read them.
        self.scan.fixed.eval(&self.input, &mut self.fixed_regs, &mut self.live);
        let m = self.m;
        let count = us.len() / m.max(1);
        out.clear();
        out.resize(count, 0.0);
        let live = &self.live;
        // By blocks of lanes: the controls differ per lane, the fixed part is the same in all.
        self.scan.rest.eval_blocks(
            count,
            &mut self.lanes,
            |start, len, inputs| {
                for (k, lanes) in inputs[..m].iter_mut().enumerate() {
                    for (l, v) in lanes[..len].iter_mut().enumerate() {
                        *v = us[(start + l) * m + k];
                    }
                }
                for (lanes, &v) in inputs[m..].iter_mut().zip(live) {
                    *lanes = [v; crate::numeric::LANES];
                }
            },
            |start, len, lanes_out| out[start..start + len].copy_from_slice(&lanes_out[0][..len]),
        );
    }

    /// ∂²H/∂u² at the last point evaluated (row-major m×m).
    fn hessian(&self) -> &[f64] {
        &self.out[1..1 + self.m * self.m]
    }
}

/// How much a lower H found at node `i` with control `u` may exceed H(u*) and still be
/// the estimation error of the costates (direct solutions), beyond the fixed tolerance.
pub(crate) type Allowance<'a> = &'a mut dyn FnMut(usize, &[f64]) -> f64;

/// The nodes of the solution, in physical time, with the reported controls there.
pub(crate) struct Nodes<'a> {
    pub t: &'a [f64],
    /// `[x, p]` at node i.
    pub z: &'a dyn Fn(usize) -> &'a [f64],
    pub controls: &'a [Vec<f64>],
    pub tf: Option<f64>,
}

/// `smoothing`: the scale of the smoothed law that produced the solution, if any; a smoothed
/// control is within about ε·(width of its range) of the exact minimiser in H, and is allowed
/// that much.
pub(crate) fn check(
    p: &Ocp,
    d: &Derivation,
    h: &mut Hamiltonian,
    nodes: &Nodes<'_>,
    smoothing: Option<f64>,
    mut estimated: Option<Allowance<'_>>,
) -> MinimumPrinciple {
    let m = p.controls.len();
    let n = nodes.t.len();
    let mut out = MinimumPrinciple::default();
    if m == 0 || n == 0 {
        out.scan = "no controls".into();
        return out;
    }
    let ranges = ranges(p, d, nodes.controls);
    out.scan = describe(p, &ranges);
    let width: f64 = ranges.iter().filter(|r| r.bounded).map(|r| r.hi - r.lo).sum();
    let allowance = smoothing.map_or(0.0, |eps| 10.0 * eps * (1.0 + width));
    let stride = n.div_ceil(MAX_SCANNED).max(1);
    // Per-node scratch, allocated once (10⁵ nodes are common).
    let (mut interior, mut sub, mut moved) = (Vec::with_capacity(m), Vec::with_capacity(m * m), vec![0.0; m]);
    // The run of singular nodes in progress, and the longest so far.
    let mut run: Option<(f64, f64)> = None;
    let mut longest = run;
    let length = |r: Option<(f64, f64)>| r.map_or(-1.0, |(a, b)| b - a);
    let horizon = nodes.t[n - 1] - nodes.t[0];
    for i in 0..n {
        let t = nodes.t[i];
        let u = &nodes.controls[i];
        if u.iter().any(|v| !v.is_finite()) {
            out.violations += 1;
            extend(&mut out.violation_span, t);
            continue;
        }
        h.at(t, (nodes.z)(i), nodes.tf);
        let h_star = h.h(u);
        let tol = 1e-7 * (1.0 + h_star.abs()) + allowance;
        // Legendre–Clebsch on the interior, non-linear components.
        interior.clear();
        interior.extend((0..m).filter(|&j| {
            !ranges[j].linear && !(ranges[j].bounded && (u[j] <= ranges[j].lo || u[j] >= ranges[j].hi))
        }));
        let lc = legendre_clebsch(h.hessian(), m, &interior, &mut sub);
        // Within the smoothing layer the exact law does not determine a linear control.
        let singular = switching_singular(h, u, &ranges, tol, &mut moved);
        // A run is also broken by a long interval after short ones: two switches an interval
        // apart (a coast between them resolved by one interval, the switches by the refined
        // ones around them) are no singular arc. On a uniform mesh a run goes on.
        let before = if i >= 2 { nodes.t[i - 1] - nodes.t[i - 2] } else { f64::INFINITY };
        if run.is_some_and(|(_, b)| t - b > 0.01 * horizon && t - b > 4.0 * before) {
            run = None;
        }
        if singular {
            if run.is_none() {
                out.singular_runs += 1;
            }
            extend(&mut run, t);
            if length(run) > length(longest) {
                longest = run;
            }
        } else {
            run = None;
        }
        // The scan runs on singular nodes too: a degenerate second order (an inflection of H,
        // say) does not excuse a lower H elsewhere.
        let mut lower = false;
        if i % stride == 0 || i == n - 1 {
            let (best, h_best) = scan(h, u, h_star, &ranges);
            let tol = tol + estimated.as_mut().map_or(0.0, |a| a(i, &best));
            let margin = h_star - h_best;
            if out.worst_time.is_none() || margin > out.worst_margin {
                out.worst_margin = margin;
                out.worst_time = Some(t);
                out.better_control = (margin > tol).then_some(best);
            }
            lower = margin > tol;
        }
        if lower || lc == Definite::No {
            out.checked += 1;
            out.violations += 1;
            extend(&mut out.violation_span, t);
        } else if singular || lc == Definite::Singular {
            out.not_checked += 1;
            if singular {
                extend(&mut out.singular_span, t);
            }
        } else {
            out.checked += 1;
        }
    }
    if let (Some((a, b)), Some(t0), Some(t1)) = (longest, nodes.t.first(), nodes.t.last()) {
        out.singular_arc = b - a > 0.01 * (t1 - t0);
        if out.singular_arc {
            out.singular_span = longest;
        }
    }
    out
}

fn extend(span: &mut Option<(f64, f64)>, t: f64) {
    *span = Some(span.map_or((t, t), |(a, _)| (a, t)));
}

fn ranges(p: &Ocp, d: &Derivation, controls: &[Vec<f64>]) -> Vec<Range> {
    p.controls
        .iter()
        .enumerate()
        .map(|(j, c)| {
            let linear = d.controls[j].kind == LawKind::BangBang;
            match &c.bounds {
                Some(b) => Range { lo: b.lo_value, hi: b.hi_value, bounded: true, linear },
                None => {
                    let scale =
                        controls.iter().map(|u| u[j].abs()).filter(|v| v.is_finite()).fold(1.0, f64::max);
                    Range { lo: -10.0 * scale, hi: 10.0 * scale, bounded: false, linear }
                }
            }
        })
        .collect()
}

fn describe(p: &Ocp, ranges: &[Range]) -> String {
    let parts: Vec<String> = p
        .controls
        .iter()
        .zip(ranges)
        .map(|(c, r)| {
            if r.bounded {
                format!("{} in [{}, {}]", c.name, r.lo, r.hi)
            } else {
                format!("{} in {}* ± {}", c.name, c.name, crate::symbolic::print::fmt_num(round3(r.hi)))
            }
        })
        .collect();
    let how = match ranges.len() {
        1 => format!("{GRID_1D} points"),
        2 => format!("a {GRID_2D}×{GRID_2D} grid"),
        _ => format!("{GRID_1D} points per control, one control at a time"),
    };
    format!("H scanned over {} ({how})", parts.join(", "))
}

/// `v` to 3 significant digits, for messages.
fn round3(v: f64) -> f64 {
    if v == 0.0 || !v.is_finite() {
        return v;
    }
    let scale = 10f64.powi(2 - v.abs().log10().floor() as i32);
    (v * scale).round() / scale
}

/// The grid value `k` of `steps` on a component's range around `center`.
fn grid(r: &Range, center: f64, k: usize, steps: usize) -> f64 {
    let f = k as f64 / (steps - 1) as f64;
    if r.bounded { r.lo + f * (r.hi - r.lo) } else { center + r.lo + f * (r.hi - r.lo) }
}

/// The lowest H found on the grid (or `h_star`, H at `u`), and where.
fn scan(h: &mut Hamiltonian, u: &[f64], h_star: f64, ranges: &[Range]) -> (Vec<f64>, f64) {
    let m = u.len();
    // The candidates in scan order, evaluated together; the first strictly lowest wins.
    let mut cands = std::mem::take(&mut h.cands);
    cands.clear();
    if m == 2 {
        for a in 0..GRID_2D {
            for b in 0..GRID_2D {
                cands.push(grid(&ranges[0], u[0], a, GRID_2D));
                cands.push(grid(&ranges[1], u[1], b, GRID_2D));
            }
        }
    } else {
        for j in 0..m {
            for k in 0..GRID_1D {
                // By element: a copy call per candidate costs more than the 1–3 values.
                for (i, &v) in u.iter().enumerate() {
                    cands.push(if i == j { grid(&ranges[j], u[j], k, GRID_1D) } else { v });
                }
            }
        }
    }
    let mut best = u.to_vec();
    let mut h_best = h_star;
    let mut values = std::mem::take(&mut h.values);
    h.h_many(&cands, &mut values);
    for (c, &hv) in values.iter().enumerate() {
        if hv < h_best {
            h_best = hv;
            best.copy_from_slice(&cands[c * m..(c + 1) * m]);
        }
    }
    h.cands = cands;
    h.values = values;
    (best, h_best)
}

#[derive(Copy, Clone, Debug, PartialEq)]
enum Definite {
    Yes,
    /// Positive semidefinite with a (numerically) zero eigenvalue: second order does not decide.
    Singular,
    No,
}

fn legendre_clebsch(hess: &[f64], m: usize, interior: &[usize], sub: &mut Vec<f64>) -> Definite {
    if interior.is_empty() {
        return Definite::Yes;
    }
    let r = interior.len();
    sub.clear();
    sub.extend(interior.iter().flat_map(|&i| interior.iter().map(move |&k| hess[i * m + k])));
    let sub = &sub[..];
    if sub.iter().any(|v| !v.is_finite()) {
        return Definite::No;
    }
    // One control (the usual case) is its own eigenvalue: no decomposition at every node.
    let smallest = if r == 1 {
        Some(sub[0])
    } else {
        crate::numeric::dense::symmetric_eigenvalues(sub, r).first().copied()
    };
    let scale = sub.iter().fold(1e-300f64, |a, v| a.max(v.abs()));
    match smallest {
        Some(e) if e > 1e-9 * scale => Definite::Yes,
        Some(e) if e >= -1e-9 * scale => Definite::Singular,
        _ => Definite::No,
    }
}

/// Whether a component that H is linear in has a switching function ≈ 0 here: H then takes
/// the same value over its whole range, and the bang-bang law does not determine it.
fn switching_singular(h: &mut Hamiltonian, u: &[f64], ranges: &[Range], tol: f64, v: &mut [f64]) -> bool {
    ranges.iter().enumerate().any(|(j, r)| {
        if !r.linear {
            return false;
        }
        v.copy_from_slice(u);
        v[j] = r.lo;
        let a = h.h(v);
        v[j] = r.hi;
        let b = h.h(v);
        (a - b).abs() <= tol
    })
}

//! Path constraints and state bounds of a direct solution: their multipliers as functions of
//! time and the arcs where they are active.
//!
//! The NLP's multiplier `y_p` of a constraint at collocation point `p` is the continuous
//! multiplier times the point's quadrature weight (ℒ ⊃ ∫ μ·g dt ≈ Σ w_p·T·μ_p·g_p), so
//! `μ(t_p) = y_p / (w_p·T)`, with IPOPT's signs: μ ≥ 0 at an upper bound, μ ≤ 0 at a lower
//! one. Where a state's end value is fixed its bound multiplier would carry the boundary
//! condition's, so it is 0 there and that point does not count for activity.

/// Which bound an arc lies on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Side {
    Lower,
    Upper,
    /// An equality path constraint (active everywhere).
    Equality,
}

impl Side {
    pub fn name(self) -> &'static str {
        match self {
            Side::Lower => "lower",
            Side::Upper => "upper",
            Side::Equality => "equality",
        }
    }
}

/// A time interval (or a single touch point, `from == to`) on which a constraint holds at
/// its bound.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ActiveArc {
    pub from: f64,
    pub to: f64,
    pub side: Side,
}

/// One path constraint or state bound of the solution.
#[derive(Clone, Debug)]
pub struct ConstraintActivity {
    /// As written: `x1 <= 0.1111111111`, or `v in [0, 10]` for a state bound.
    pub constraint: String,
    /// The trajectory column holding its multiplier (`mu[1]`, `mu[v]`).
    pub column: String,
    pub arcs: Vec<ActiveArc>,
    /// The largest |μ(t)| at the collocation points.
    pub largest_multiplier: f64,
}

/// One constraint's data at the collocation points.
pub struct PointData<'a> {
    pub value: &'a [f64],
    pub multiplier: &'a [f64],
    /// Points that do not count (a fixed end value).
    pub skip: &'a dyn Fn(usize) -> bool,
}

/// A point is at a bound when within this of it, relative to the bound's size (at least 1):
/// an interior point at tolerance 1e-8 stays that close to an active bound.
pub const ACTIVE_TOLERANCE: f64 = 1e-6;

/// Between two arcs on one side, a sag of this fraction of the constraint's range over the
/// horizon still counts as on the bound.
pub const SAG: f64 = 1e-3;

/// μ at every point (`weights`: w_p·T) and the active arcs over `times`.
///
/// An arc runs between points at the bound (within [`ACTIVE_TOLERANCE`]); two such arcs on
/// the same side are one when every point between them is within `accuracy` (relative, as
/// above) or [`SAG`] of the range of g of the bound: a discretised boundary arc of a
/// high-order state constraint touches at its ends and sags in between (Bryson–Denham:
/// 2.5e-5 below x = 1/9 on 49 intervals).
pub fn activity(
    constraint: String,
    column: String,
    (lo, hi): (f64, f64),
    accuracy: f64,
    times: &[f64],
    weights: &[f64],
    data: &PointData<'_>,
) -> (ConstraintActivity, Vec<f64>) {
    let mu: Vec<f64> = (0..times.len())
        .map(|p| if (data.skip)(p) || weights[p] <= 0.0 { 0.0 } else { data.multiplier[p] / weights[p] })
        .collect();
    let side_at = |p: usize| -> Option<Side> {
        if (data.skip)(p) {
            return None;
        }
        let g = data.value[p];
        let near = |b: f64| b.is_finite() && (g - b).abs() <= ACTIVE_TOLERANCE * b.abs().max(1.0);
        if lo == hi {
            Some(Side::Equality)
        } else if near(hi) {
            Some(Side::Upper)
        } else if near(lo) {
            Some(Side::Lower)
        } else {
            None
        }
    };
    let mut arcs: Vec<ActiveArc> = Vec::new();
    let mut open: Option<(usize, Side)> = None;
    for p in 0..=times.len() {
        let here = if p < times.len() { side_at(p) } else { None };
        match (open, here) {
            (Some((_, a)), Some(b)) if a == b => {}
            (prev, here) => {
                if let Some((first, side)) = prev {
                    arcs.push(ActiveArc { from: times[first], to: times[p - 1], side });
                }
                open = here.map(|s| (p, s));
            }
        }
    }
    let (gmin, gmax) =
        data.value.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| (a.min(v), b.max(v)));
    let sag = SAG * (gmax - gmin);
    let within = |p: usize, side: Side| {
        let b = if side == Side::Lower { lo } else { hi };
        let allowed = (accuracy.max(ACTIVE_TOLERANCE) * b.abs().max(1.0)).max(sag);
        !(data.skip)(p) && (data.value[p] - b).abs() <= allowed
    };
    let index = |t: f64| times.partition_point(|&s| s < t);
    let mut merged: Vec<ActiveArc> = Vec::with_capacity(arcs.len());
    for a in arcs {
        if let Some(last) = merged.last_mut()
            && last.side == a.side
            && (index(last.to) + 1..index(a.from)).all(|p| within(p, a.side))
        {
            last.to = a.to;
            continue;
        }
        merged.push(a);
    }
    let arcs = merged;
    let largest_multiplier = mu.iter().fold(0.0f64, |a, v| a.max(v.abs()));
    (ConstraintActivity { constraint, column, arcs, largest_multiplier }, mu)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn arcs_group_consecutive_points_by_side() {
        let times = [0.0, 1.0, 2.0, 3.0, 4.0, 5.0];
        let value = [0.0, 1.0, 1.0, 0.5, -1.0, 1.0];
        let multiplier = [0.0, 2.0, 4.0, 0.0, -1.0, 1.0];
        let weights = [1.0, 1.0, 2.0, 1.0, 1.0, 1.0];
        let skip = |p: usize| p == 5;
        let data = PointData { value: &value, multiplier: &multiplier, skip: &skip };
        let (a, mu) = activity("g".into(), "mu[1]".into(), (-1.0, 1.0), 1e-6, &times, &weights, &data);
        assert_eq!(
            a.arcs,
            vec![
                ActiveArc { from: 1.0, to: 2.0, side: Side::Upper },
                ActiveArc { from: 4.0, to: 4.0, side: Side::Lower },
            ]
        );
        assert_eq!(mu, vec![0.0, 2.0, 2.0, 0.0, -1.0, 0.0]);
        assert_eq!(a.largest_multiplier, 2.0);
    }

    #[test]
    fn arcs_on_one_side_merge_across_a_sag_within_the_accuracy() {
        let times = [0.0, 1.0, 2.0, 3.0, 4.0, 5.0];
        let value = [0.0, 1.0, 0.99, 0.98, 1.0, 0.0];
        let zeros = [0.0; 6];
        let weights = [1.0; 6];
        let data = PointData { value: &value, multiplier: &zeros, skip: &|_| false };
        let (a, _) = activity("g".into(), "mu[1]".into(), (-1.0, 1.0), 0.05, &times, &weights, &data);
        assert_eq!(a.arcs, vec![ActiveArc { from: 1.0, to: 4.0, side: Side::Upper }]);
        // Neither --tol nor 1e-3 of the range (1) covers a sag of 0.02.
        let (a, _) = activity("g".into(), "mu[1]".into(), (-1.0, 1.0), 1e-6, &times, &weights, &data);
        assert_eq!(a.arcs.len(), 2);
    }
}

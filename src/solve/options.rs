//! The options of a solve, validated in one place: the CLI (clap's value parsers), the
//! REPL (`:set`, `:solve --…`) and the solver's own [`solver::Options`] all go through here,
//! so there is one set of defaults and one set of rules.

use crate::solver::{self, Order};
use std::fmt;

/// Which family of methods solves an optimal control problem.
#[derive(Copy, Clone, Debug, Default, PartialEq, Eq)]
pub enum Method {
    /// The indirect method from the file's guess when it ends certified; otherwise the
    /// direct method, then an indirect polish from its solution.
    #[default]
    Auto,
    /// Pontryagin's conditions as a BVP, by collocation.
    Indirect,
    /// Transcription to a nonlinear program.
    Direct,
}

impl Method {
    pub const NAMES: [&'static str; 3] = ["auto", "indirect", "direct"];

    pub fn name(self) -> &'static str {
        match self {
            Method::Auto => "auto",
            Method::Indirect => "indirect",
            Method::Direct => "direct",
        }
    }
}

/// An option value that was refused, with the plain reason.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct OptionError(pub String);

impl fmt::Display for OptionError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for OptionError {}

/// Solve options. The fields are private so that every value went through a check.
#[derive(Clone, Debug, PartialEq)]
pub struct SolveOptions {
    method: Method,
    tol: f64,
    nodes: usize,
    max_nodes: usize,
    samples: Option<usize>,
    order: Option<Order>,
    max_newton: usize,
    /// A previous solution to start from (`--init`).
    init: Option<super::init::Initial>,
}

impl SolveOptions {
    pub const DEFAULT_TOL: f64 = 1e-6;
    pub const DEFAULT_NODES: usize = 50;
    pub const DEFAULT_MAX_NODES: usize = 100_000;
    pub const DEFAULT_MAX_NEWTON: usize = 30;
    /// The option names, as `:set` and `--…` spell them.
    pub const KEYS: [&'static str; 7] =
        ["method", "tol", "nodes", "max-nodes", "samples", "order", "max-newton"];

    pub fn method(&self) -> Method {
        self.method
    }
    pub fn tol(&self) -> f64 {
        self.tol
    }
    pub fn nodes(&self) -> usize {
        self.nodes
    }
    pub fn max_nodes(&self) -> usize {
        self.max_nodes
    }
    /// The start given by `--init`, if any.
    pub fn init(&self) -> Option<&super::init::Initial> {
        self.init.as_ref()
    }

    pub fn set_init(&mut self, init: Option<super::init::Initial>) -> &mut Self {
        self.init = init;
        self
    }

    pub fn samples(&self) -> Option<usize> {
        self.samples
    }
    /// Newton iterations per mesh.
    pub fn max_newton(&self) -> usize {
        self.max_newton
    }
    /// The order asked for (`None`: automatic).
    pub fn order_choice(&self) -> Option<Order> {
        self.order
    }
    /// The collocation order used: the one asked for, else order 6 for tight tolerances
    /// (≤ 1e-7), where it needs far fewer nodes, and order 4 otherwise.
    pub fn order(&self) -> Order {
        self.order.unwrap_or(if self.tol <= 1e-7 { Order::Six } else { Order::Four })
    }

    pub fn set_method(&mut self, m: Method) -> &mut Self {
        self.method = m;
        self
    }
    pub fn set_tol(&mut self, tol: f64) -> Result<&mut Self, OptionError> {
        self.tol = check_tol(tol)?;
        Ok(self)
    }
    pub fn set_nodes(&mut self, nodes: usize) -> Result<&mut Self, OptionError> {
        if nodes < 2 {
            return Err(OptionError("nodes must be at least 2".into()));
        }
        if nodes > self.max_nodes {
            return Err(OptionError(format!(
                "nodes ({nodes}) must not exceed max-nodes ({})",
                self.max_nodes
            )));
        }
        self.nodes = nodes;
        Ok(self)
    }
    pub fn set_max_nodes(&mut self, max_nodes: usize) -> Result<&mut Self, OptionError> {
        if max_nodes < self.nodes {
            return Err(OptionError(format!(
                "max-nodes ({max_nodes}) must be at least nodes ({})",
                self.nodes
            )));
        }
        self.max_nodes = max_nodes;
        Ok(self)
    }
    pub fn set_samples(&mut self, samples: Option<usize>) -> Result<&mut Self, OptionError> {
        if samples.is_some_and(|k| k < 2) {
            return Err(OptionError("samples must be at least 2".into()));
        }
        self.samples = samples;
        Ok(self)
    }
    pub fn set_max_newton(&mut self, n: usize) -> Result<&mut Self, OptionError> {
        if !(1..=10_000).contains(&n) {
            return Err(OptionError(format!("max-newton must be between 1 and 10000, not {n}")));
        }
        self.max_newton = n;
        Ok(self)
    }
    pub fn set_order(&mut self, order: Option<Order>) -> &mut Self {
        self.order = order;
        self
    }

    /// Sets one option from text, as `:set KEY VALUE` and `--KEY VALUE` spell it.
    pub fn set(&mut self, key: &str, value: &str) -> Result<(), OptionError> {
        match key {
            "method" => {
                self.set_method(parse_method(value)?);
            }
            "tol" => {
                self.set_tol(parse_tol(value)?)?;
            }
            "nodes" => {
                self.set_nodes(parse_count(value, "nodes")?)?;
            }
            "max-nodes" => {
                self.set_max_nodes(parse_count(value, "max-nodes")?)?;
            }
            "samples" => {
                let s = if value == "mesh" { None } else { Some(parse_count(value, "samples")?) };
                self.set_samples(s)?;
            }
            "order" => {
                self.set_order(parse_order_choice(value)?);
            }
            "max-newton" => {
                self.set_max_newton(parse_count(value, "max-newton")?)?;
            }
            _ => {
                return Err(OptionError(format!(
                    "unknown option `{key}` (options: {})",
                    Self::KEYS.join(", ")
                )));
            }
        }
        Ok(())
    }

    /// The options as `:set` shows them.
    pub fn describe(&self) -> String {
        format!(
            "method {}, tol {:e}, nodes {}, max-nodes {}, samples {}, order {}, max-newton {}",
            self.method.name(),
            self.tol,
            self.nodes,
            self.max_nodes,
            self.samples.map_or("mesh".to_string(), |k| k.to_string()),
            self.order.map_or("auto", Order::name_short),
            self.max_newton
        )
    }

    /// The collocation solver's options for these.
    pub fn solver_options(&self) -> solver::Options {
        solver::Options {
            tol: self.tol,
            bc_tol: self.tol,
            max_nodes: self.max_nodes,
            order: self.order(),
            // A Jacobian for every 2.5 iterations at most: 12 for the default 30.
            max_iterations: self.max_newton,
            max_jacobians: (self.max_newton * 2 / 5).max(1),
            ..solver::Options::default()
        }
    }
}

impl Default for SolveOptions {
    fn default() -> Self {
        SolveOptions {
            method: Method::Auto,
            tol: Self::DEFAULT_TOL,
            nodes: Self::DEFAULT_NODES,
            max_nodes: Self::DEFAULT_MAX_NODES,
            samples: None,
            order: None,
            max_newton: Self::DEFAULT_MAX_NEWTON,
            init: None,
        }
    }
}

fn check_tol(tol: f64) -> Result<f64, OptionError> {
    if tol > 0.0 && tol.is_finite() && tol < 1.0 {
        Ok(tol)
    } else {
        Err(OptionError(format!("tol must be a number between 0 and 1 (exclusive), not {tol:e}")))
    }
}

// The parsers below are shared with clap (`value_parser`), so the CLI and the REPL refuse
// the same values with the same words.

pub fn parse_tol(s: &str) -> Result<f64, OptionError> {
    let v: f64 = s.trim().parse().map_err(|_| OptionError(format!("tol must be a number, not `{s}`")))?;
    check_tol(v)
}

pub fn parse_count(s: &str, what: &str) -> Result<usize, OptionError> {
    s.trim().parse().map_err(|_| OptionError(format!("{what} must be a whole number, not `{s}`")))
}

pub fn parse_method(s: &str) -> Result<Method, OptionError> {
    match s.trim() {
        "auto" => Ok(Method::Auto),
        "indirect" => Ok(Method::Indirect),
        "direct" => Ok(Method::Direct),
        other => Err(OptionError(format!(
            "method is one of {}, not `{other}` (the collocation order is --order 4|6)",
            Method::NAMES.join(", ")
        ))),
    }
}

pub fn parse_order(s: &str) -> Result<Order, OptionError> {
    match s.trim() {
        "4" => Ok(Order::Four),
        "6" => Ok(Order::Six),
        other => Err(OptionError(format!("order is 4 (Lobatto IIIA) or 6 (MIRK6), not `{other}`"))),
    }
}

fn parse_order_choice(s: &str) -> Result<Option<Order>, OptionError> {
    if s.trim() == "auto" { Ok(None) } else { parse_order(s).map(Some) }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn refuses_what_cannot_be_solved() {
        let mut o = SolveOptions::default();
        assert!(o.set("tol", "-1").is_err());
        assert!(o.set("tol", "nan").is_err());
        assert!(o.set("tol", "1e300").is_err_and(|e| e.0.len() < 80));
        assert!(o.set("max-newton", "0").is_err());
        assert!(o.set("order", "5").is_err());
        assert!(o.set("method", "5").is_err());
        assert!(o.set("nodes", "1").is_err());
        assert!(o.set("nodes", "200000").is_err());
        assert!(o.set("samples", "1").is_err());
        assert!(o.set("colour", "red").is_err());
        assert_eq!(o, SolveOptions::default(), "a refused value changes nothing");
    }

    #[test]
    fn order_follows_the_tolerance_unless_chosen() {
        let mut o = SolveOptions::default();
        assert_eq!(o.order(), Order::Four);
        o.set("tol", "1e-8").unwrap();
        assert_eq!(o.order(), Order::Six);
        o.set("order", "4").unwrap();
        assert_eq!(o.order(), Order::Four);
        assert_eq!(o.solver_options().order, Order::Four);
    }
}

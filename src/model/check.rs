//! Name resolution, the rules of the language, and lowering of the AST into the arena.

use super::names::did_you_mean;
use super::*;
use crate::diagnostic::{Diagnostic, Span, has_errors};
use crate::symbolic::{Arena, ExprId, Func, Sym, eval};
use crate::syntax::KEYWORDS;
use crate::syntax::ast::*;
use indexmap::IndexMap;
use rustc_hash::{FxHashMap, FxHashSet};

#[derive(Copy, Clone, Debug, PartialEq)]
enum Kind {
    Const(usize),
    State(usize),
    Control(usize),
    Var(usize),
    Time,
    FinalTime,
    Pi,
}

impl Kind {
    fn describe(self) -> &'static str {
        match self {
            Kind::Const(_) | Kind::Pi => "a constant",
            Kind::State(_) => "a state",
            Kind::Control(_) => "a control",
            Kind::Var(_) => "a variable",
            Kind::Time => "the time variable",
            Kind::FinalTime => "the final time",
        }
    }
}

#[derive(Clone, Debug)]
struct Decl {
    kind: Kind,
    span: Span,
    stmt: usize,
}

/// Where an expression stands, which decides the names it may use.
#[derive(Copy, Clone, Debug, PartialEq)]
enum Ctx {
    /// Constant definitions, bounds, the time interval, boundary values.
    Constant,
    Dynamics,
    /// Inside `integral(…)`.
    Running,
    /// The cost outside `integral(…)`.
    Terminal,
    /// Boundary conditions and terminal manifolds.
    Boundary,
    Guess,
    Static,
}

#[derive(Copy, Clone, Debug, PartialEq)]
enum At {
    T0,
    Tf,
}

struct Checker<'a> {
    src: &'a str,
    arena: &'a mut Arena,
    diags: Vec<Diagnostic>,
    decls: IndexMap<String, Decl>,
    stmt: usize,
    consts: Vec<Constant>,
    const_syms: FxHashSet<Sym>,
    values: FxHashMap<Sym, f64>,
    states: Vec<State>,
    controls: Vec<Control>,
    variables: Vec<(String, Sym, Span)>,
    time: Option<(Sym, String, Span)>,
    time_decl: Option<(String, Span)>,
    t0: Option<(ExprId, f64, String)>,
    tf: Option<FinalTime>,
    tf_free_name: Option<String>,
    dynamics: Vec<Option<(ExprId, Span)>>,
    objective: Option<(ExprId, ExprId, bool, Span)>,
    initial: Vec<Option<Condition>>,
    final_fixed: Vec<Option<Condition>>,
    manifolds: Vec<Condition>,
    constraints: Vec<Condition>,
    guesses: Vec<Guess>,
    boundary_of: FxHashMap<Sym, (usize, At)>,
    used: FxHashSet<Sym>,
    integrals: Vec<(Sym, ExprId)>,
    problem_name: Option<(String, Span)>,
    first_ocp_stmt: Option<Span>,
}

/// Checks a parsed file and lowers it into a [`Problem`]; `None` if there were errors.
pub fn check(src: &str, stmts: &[Stmt], arena: &mut Arena) -> (Option<Problem>, Vec<Diagnostic>) {
    if stmts.is_empty() {
        let d = Diagnostic::error(Span::new(0, 0), "the file is empty")
            .with_label("no statements here")
            .with_hint(
                "a problem needs at least `time`, `state`, one dynamics line per state and `minimize`; see docs/language.md",
            )
            .incomplete();
        return (None, vec![d]);
    }
    let mut c = Checker {
        src,
        arena,
        diags: Vec::new(),
        decls: IndexMap::new(),
        stmt: 0,
        consts: Vec::new(),
        const_syms: FxHashSet::default(),
        values: FxHashMap::default(),
        states: Vec::new(),
        controls: Vec::new(),
        variables: Vec::new(),
        time: None,
        time_decl: None,
        t0: None,
        tf: None,
        tf_free_name: None,
        dynamics: Vec::new(),
        objective: None,
        initial: Vec::new(),
        final_fixed: Vec::new(),
        manifolds: Vec::new(),
        constraints: Vec::new(),
        guesses: Vec::new(),
        boundary_of: FxHashMap::default(),
        used: FxHashSet::default(),
        integrals: Vec::new(),
        problem_name: None,
        first_ocp_stmt: None,
    };
    c.declare_all(stmts);
    if !has_errors(&c.diags) {
        for (i, s) in stmts.iter().enumerate() {
            c.stmt = i;
            c.statement(s);
        }
    }
    let problem = if has_errors(&c.diags) { None } else { c.finish(stmts) };
    let problem = if has_errors(&c.diags) { None } else { problem };
    (problem, c.diags)
}

fn function_names() -> impl Iterator<Item = &'static str> {
    Func::ALL.iter().map(|(_, n, _)| *n).chain(["sqrt", "integral"])
}

impl<'a> Checker<'a> {
    fn err(&mut self, d: Diagnostic) {
        self.diags.push(d);
    }

    fn text(&self, span: Span) -> &str {
        self.src.get(span.start..span.end).unwrap_or("").trim()
    }

    // ----- declarations ----------------------------------------------------------------

    fn declare(&mut self, id: &Ident, kind: Kind, stmt: usize) -> bool {
        let name = id.name.as_str();
        if KEYWORDS.contains(&name) {
            self.err(
                Diagnostic::error(id.span, format!("`{name}` is a keyword and cannot be used as a name"))
                    .with_label("keyword used as a name")
                    .with_hint(format!("choose another name, e.g. `{name}_`")),
            );
            return false;
        }
        if name == "pi" {
            self.err(
                Diagnostic::error(id.span, "`pi` is predefined and cannot be redeclared")
                    .with_label("predefined constant"),
            );
            return false;
        }
        if function_names().any(|f| f == name) {
            self.err(
                Diagnostic::error(id.span, format!("`{name}` is a function and cannot be used as a name"))
                    .with_label("function name"),
            );
            return false;
        }
        if let Some(prev) = self.decls.get(name) {
            let d = Diagnostic::error(id.span, format!("`{name}` is declared twice"))
                .with_label("declared again here")
                .with_secondary(prev.span, format!("first declared here as {}", prev.kind.describe()));
            self.err(d);
            return false;
        }
        self.decls.insert(name.to_string(), Decl { kind, span: id.span, stmt });
        true
    }

    /// First pass: every declared name, its kind and where it is declared. Symbols are
    /// created here in canonical order (constants, costates, states, controls, time), which
    /// is the order in which they appear in printed sums and products.
    fn declare_all(&mut self, stmts: &[Stmt]) {
        let const_names: FxHashSet<&str> = stmts
            .iter()
            .filter_map(|s| match &s.kind {
                StmtKind::Constant(defs) => Some(defs.iter().map(|d| d.name.name.as_str())),
                _ => None,
            })
            .flatten()
            .collect();
        let mut pending_consts = Vec::new();
        let mut pending_states = Vec::new();
        let mut pending_controls = Vec::new();
        let mut pending_vars = Vec::new();
        for (i, s) in stmts.iter().enumerate() {
            match &s.kind {
                StmtKind::Problem(id) => {
                    if let Some((_, prev)) = &self.problem_name {
                        let d = Diagnostic::error(id.span, "the problem is named twice")
                            .with_secondary(*prev, "first named here");
                        self.err(d);
                    } else {
                        self.problem_name = Some((id.name.clone(), id.span));
                    }
                }
                StmtKind::Constant(defs) => {
                    for d in defs {
                        if self.declare(&d.name, Kind::Const(pending_consts.len()), i) {
                            pending_consts.push(d.name.clone());
                        }
                    }
                }
                StmtKind::Time { var, interval } => {
                    if let Some((_, prev)) = &self.time_decl {
                        let d = Diagnostic::error(s.span, "the time interval is declared twice")
                            .with_secondary(*prev, "first declared here");
                        self.err(d);
                        continue;
                    }
                    self.declare(var, Kind::Time, i);
                    self.time_decl = Some((var.name.clone(), s.span));
                    if let ExprKind::Name(n) = &interval.hi.kind
                        && !const_names.contains(n.as_str())
                        && n != "pi"
                    {
                        let id = Ident { name: n.clone(), span: interval.hi.span };
                        if self.declare(&id, Kind::FinalTime, i) {
                            self.tf_free_name = Some(n.clone());
                        }
                    }
                    self.first_ocp_stmt.get_or_insert(s.span);
                }
                StmtKind::State(ids) => {
                    for id in ids {
                        if self.declare(id, Kind::State(pending_states.len()), i) {
                            pending_states.push(id.clone());
                        }
                    }
                    self.first_ocp_stmt.get_or_insert(s.span);
                }
                StmtKind::Control(decls) => {
                    for cd in decls {
                        if self.declare(&cd.name, Kind::Control(pending_controls.len()), i) {
                            pending_controls.push(cd.name.clone());
                        }
                    }
                    self.first_ocp_stmt.get_or_insert(s.span);
                }
                StmtKind::Variable(ids) => {
                    for id in ids {
                        if self.declare(id, Kind::Var(pending_vars.len()), i) {
                            pending_vars.push(id.clone());
                        }
                    }
                }
                _ => {}
            }
        }
        // Costate names must not collide with declared names.
        for st in &pending_states {
            let costate = format!("p_{}", st.name);
            if let Some(d) = self.decls.get(&costate) {
                let d = Diagnostic::error(
                    d.span,
                    format!("`{costate}` is the name of the costate of `{}`", st.name),
                )
                .with_label("clashes with a costate name")
                .with_secondary(st.span, "state declared here")
                .with_hint("costates are named p_<state>; rename this");
                self.err(d);
            }
        }
        let pi = self.arena.symbol("pi");
        self.const_syms.insert(pi);
        self.values.insert(pi, std::f64::consts::PI);
        for id in &pending_consts {
            let sym = self.arena.symbol(&id.name);
            self.const_syms.insert(sym);
        }
        // The free final time is ordered first among unknowns, as in `tf*x2`.
        if let Some(name) = self.tf_free_name.clone() {
            let sym = self.arena.symbol(&name);
            let span = self.decls.get(&name).map_or(Span::default(), |d| d.span);
            self.tf = Some(FinalTime::Free { sym, name, span });
        }
        let costates: Vec<Sym> =
            pending_states.iter().map(|s| self.arena.symbol(&format!("p_{}", s.name))).collect();
        for (k, id) in pending_states.iter().enumerate() {
            let sym = self.arena.symbol(&id.name);
            self.states.push(State {
                name: id.name.clone(),
                sym,
                span: id.span,
                costate: costates[k],
                at_t0: sym,
                at_tf: sym,
                costate_at_t0: sym,
                costate_at_tf: sym,
            });
        }
        for id in &pending_controls {
            let sym = self.arena.symbol(&id.name);
            self.controls.push(Control {
                name: id.name.clone(),
                sym,
                span: id.span,
                bounds: None,
                at_tf: sym,
            });
        }
        for id in &pending_vars {
            let sym = self.arena.symbol(&id.name);
            self.variables.push((id.name.clone(), sym, id.span));
        }
        if let Some((name, span)) = self.time_decl.clone() {
            let sym = self.arena.symbol(&name);
            self.time = Some((sym, name, span));
        }
        self.dynamics = vec![None; self.states.len()];
        self.initial = vec![None; self.states.len()];
        self.final_fixed = vec![None; self.states.len()];
    }

    /// Boundary-value symbols are named after the time they are taken at, e.g. `x1(tf)`.
    fn make_boundary_symbols(&mut self) {
        let t0 = self.t0.as_ref().map_or("0".to_string(), |t| t.2.clone());
        let tf = self.tf.as_ref().map_or("tf".to_string(), |t| t.label().to_string());
        for k in 0..self.states.len() {
            let name = self.states[k].name.clone();
            let s = &mut self.states[k];
            s.at_t0 = self.arena.symbol(&format!("{name}({t0})"));
            s.at_tf = self.arena.symbol(&format!("{name}({tf})"));
            s.costate_at_t0 = self.arena.symbol(&format!("p_{name}({t0})"));
            s.costate_at_tf = self.arena.symbol(&format!("p_{name}({tf})"));
            self.boundary_of.insert(s.at_t0, (k, At::T0));
            self.boundary_of.insert(s.at_tf, (k, At::Tf));
        }
        for c in &mut self.controls {
            c.at_tf = self.arena.symbol(&format!("{}({tf})", c.name));
        }
    }

    // ----- statements ------------------------------------------------------------------

    fn statement(&mut self, s: &Stmt) {
        match &s.kind {
            StmtKind::Problem(_) | StmtKind::State(_) | StmtKind::Variable(_) => {}
            StmtKind::Constant(defs) => {
                for d in defs {
                    self.constant(d);
                }
            }
            StmtKind::Time { interval, .. } => self.time_interval(interval),
            StmtKind::Control(decls) => {
                for cd in decls {
                    self.control_bounds(cd);
                }
            }
            StmtKind::Objective { maximize, keyword, expr } => {
                self.objective(*maximize, *keyword, expr, s.span)
            }
            StmtKind::Dynamics { state, rhs } => self.dynamics_line(state, rhs),
            StmtKind::Equations(eqs) => {
                if !self.variables.is_empty() {
                    let d =
                        Diagnostic::error(s.span, "equations in a static problem are written `subject to …`")
                            .with_hint(format!("write `subject to {}`", self.text(s.span)));
                    self.err(d);
                    return;
                }
                for eq in eqs {
                    self.boundary_condition(eq);
                }
            }
            StmtKind::SubjectTo(eqs) => {
                if self.variables.is_empty() {
                    let d = Diagnostic::error(s.span, "`subject to` is for static problems declared with `variable`")
                        .with_hint("boundary conditions of an optimal control problem are plain equations such as `x1(tf) = 0`");
                    self.err(d);
                    return;
                }
                for eq in eqs {
                    if let Some(h) = self.lower_equation(eq, Ctx::Static) {
                        self.constraints.push(Condition { value: h, span: eq.span });
                    }
                }
            }
            StmtKind::Guess(defs) => {
                for d in defs {
                    self.guess(d);
                }
            }
        }
    }

    fn constant(&mut self, d: &Def) {
        let Some(Decl { kind: Kind::Const(_), .. }) = self.decls.get(&d.name.name).cloned() else { return };
        let Some(expr) = self.lower(&d.value, Ctx::Constant) else { return };
        let Some(value) = self.value_of(expr, d.value.span) else { return };
        let sym = self.arena.symbol(&d.name.name);
        self.values.insert(sym, value);
        self.consts.push(Constant { name: d.name.name.clone(), sym, expr, value, span: d.name.span });
    }

    /// The numeric value of a constant expression, or an error if it is not finite.
    fn value_of(&mut self, e: ExprId, span: Span) -> Option<f64> {
        let values = &self.values;
        match eval(self.arena, e, &|s| values.get(&s).copied()) {
            Some(v) if v.is_finite() => Some(v),
            Some(v) => {
                self.err(
                    Diagnostic::error(span, format!("this value is not finite (it evaluates to {v})"))
                        .with_label("not a finite number"),
                );
                None
            }
            None => {
                self.err(
                    Diagnostic::error(span, "this must be a number or an expression of constants")
                        .with_label("not constant"),
                );
                None
            }
        }
    }

    fn time_interval(&mut self, iv: &Interval) {
        let Some(lo) = self.lower(&iv.lo, Ctx::Constant) else { return };
        let Some(t0) = self.value_of(lo, iv.lo.span) else { return };
        self.t0 = Some((lo, t0, self.text(iv.lo.span).to_string()));
        if self.tf.as_ref().is_some_and(FinalTime::is_free) {
            self.make_boundary_symbols();
            return;
        }
        let Some(hi) = self.lower(&iv.hi, Ctx::Constant) else { return };
        let Some(tf) = self.value_of(hi, iv.hi.span) else { return };
        if tf <= t0 {
            let d = Diagnostic::error(
                iv.hi.span,
                format!("the final time ({tf}) must be after the initial time ({t0})"),
            )
            .with_label("not after t0")
            .with_secondary(iv.lo.span, "initial time");
            self.err(d);
            return;
        }
        self.tf = Some(FinalTime::Fixed { value: tf, expr: hi, label: self.text(iv.hi.span).to_string() });
        self.make_boundary_symbols();
    }

    fn control_bounds(&mut self, cd: &ControlDecl) {
        let Some(iv) = &cd.bounds else { return };
        let Some(Decl { kind: Kind::Control(k), .. }) = self.decls.get(&cd.name.name).cloned() else {
            return;
        };
        let (Some(lo), Some(hi)) = (self.lower(&iv.lo, Ctx::Constant), self.lower(&iv.hi, Ctx::Constant))
        else {
            return;
        };
        let (Some(lv), Some(hv)) = (self.value_of(lo, iv.lo.span), self.value_of(hi, iv.hi.span)) else {
            return;
        };
        if lv >= hv {
            let d = Diagnostic::error(
                iv.span,
                format!("the bounds of `{}` are reversed or empty: {lv} is not below {hv}", cd.name.name),
            )
            .with_label("lower bound must be below upper bound")
            .with_hint(format!(
                "write `control {} in [{}, {}]`",
                cd.name.name,
                self.text(iv.hi.span),
                self.text(iv.lo.span)
            ));
            self.err(d);
            return;
        }
        self.controls[k].bounds = Some(Bounds { lo, hi, lo_value: lv, hi_value: hv });
    }

    fn objective(&mut self, maximize: bool, keyword: Span, e: &Expr, span: Span) {
        if let Some((_, _, _, prev)) = self.objective {
            let d = Diagnostic::error(keyword, "the problem has two objectives")
                .with_label("second objective")
                .with_secondary(prev, "first objective");
            self.err(d);
            return;
        }
        let ctx = if self.variables.is_empty() { Ctx::Terminal } else { Ctx::Static };
        self.integrals.clear();
        let Some(j) = self.lower(e, ctx) else { return };
        let mut running = Vec::new();
        let mut zero_map = FxHashMap::default();
        let zero = self.arena.zero();
        for &(sym, g) in &self.integrals.clone() {
            let c = self.arena.diff(j, sym);
            let fs = self.arena.free_syms(c);
            if fs.iter().any(|s| !self.const_syms.contains(s)) {
                let d =
                    Diagnostic::error(e.span, "the cost must be a terminal part plus integral(...) terms")
                        .with_label("not linear in the integral")
                        .with_hint(
                            "write it as `h(x(tf), tf) + integral(g)`, e.g. `0.5*tf^2 + integral(u^2)`",
                        );
                self.err(d);
                return;
            }
            running.push(self.arena.mul2(c, g));
            zero_map.insert(sym, zero);
        }
        let mut g = self.arena.add(&running);
        let mut h = self.arena.subs(j, &zero_map);
        if maximize {
            g = self.arena.neg(g);
            h = self.arena.neg(h);
        }
        self.objective = Some((g, h, maximize, span));
    }

    fn dynamics_line(&mut self, id: &Ident, rhs: &Expr) {
        let k = match self.resolve(id, Ctx::Dynamics, true) {
            Some(Kind::State(k)) => k,
            Some(other) => {
                let d = Diagnostic::error(
                    id.span,
                    format!("`{}` is {}, not a state; only states have dynamics", id.name, other.describe()),
                )
                .with_label("not a state")
                .with_hint(format!("declare it with `state {}`", id.name));
                self.err(d);
                return;
            }
            None => return,
        };
        let Some(f) = self.lower(rhs, Ctx::Dynamics) else { return };
        let span = id.span.to(rhs.span);
        if let Some((_, prev)) = self.dynamics[k] {
            let d = Diagnostic::error(span, format!("state `{}` has two dynamics equations", id.name))
                .with_label("second equation")
                .with_secondary(prev, "first equation");
            self.err(d);
            return;
        }
        self.dynamics[k] = Some((f, span));
    }

    fn lower_equation(&mut self, eq: &Equation, ctx: Ctx) -> Option<ExprId> {
        let l = self.lower(&eq.lhs, ctx);
        let r = self.lower(&eq.rhs, ctx);
        Some(self.arena.sub(l?, r?))
    }

    fn is_constant_expr(&self, e: ExprId) -> bool {
        self.arena.free_syms(e).iter().all(|s| self.const_syms.contains(s))
    }

    fn boundary_condition(&mut self, eq: &Equation) {
        if self.t0.is_none() || self.tf.is_none() {
            let d = Diagnostic::error(eq.span, "boundary conditions need the time interval first")
                .with_hint("put `time t in [0, tf]` before this line");
            self.err(d);
            return;
        }
        let (Some(l), Some(r)) = (self.lower(&eq.lhs, Ctx::Boundary), self.lower(&eq.rhs, Ctx::Boundary))
        else {
            return;
        };
        let simple = |c: &Self, side: ExprId, other: ExprId| {
            let s = c.arena.as_sym(side)?;
            let (k, at) = *c.boundary_of.get(&s)?;
            c.is_constant_expr(other).then_some((k, at, other))
        };
        if let Some((k, at, value)) = simple(self, l, r).or_else(|| simple(self, r, l)) {
            self.fixed_condition(k, at, value, eq.span);
            return;
        }
        let psi = self.arena.sub(l, r);
        let fs = self.arena.free_syms(psi);
        let at_t0 = fs.iter().any(|s| self.boundary_of.get(s).is_some_and(|b| b.1 == At::T0));
        let tf_sym = match &self.tf {
            Some(FinalTime::Free { sym, .. }) => Some(*sym),
            _ => None,
        };
        let at_tf =
            fs.iter().any(|s| self.boundary_of.get(s).is_some_and(|b| b.1 == At::Tf) || Some(*s) == tf_sym);
        if at_t0 {
            let msg = if at_tf {
                "a boundary condition may not couple initial and final values"
            } else {
                "conditions at the initial time must have the form `x(t0) = value`"
            };
            let d = Diagnostic::error(eq.span, msg)
                .with_label("not supported")
                .with_hint("give each initial state a value, e.g. `x1(0) = 1`; terminal constraints may be general equations");
            self.err(d);
            return;
        }
        if !at_tf {
            let d =
                Diagnostic::error(eq.span, "this equation involves no state at the initial or final time")
                    .with_label("not a boundary condition")
                    .with_hint("boundary conditions look like `x1(0) = 10` or `x1(tf)^2 + x2(tf)^2 = 1`");
            self.err(d);
            return;
        }
        self.manifolds.push(Condition { value: psi, span: eq.span });
    }

    fn fixed_condition(&mut self, k: usize, at: At, value: ExprId, span: Span) {
        let Some(v) = self.value_of(value, span) else { return };
        let name = self.states[k].name.clone();
        let label = match at {
            At::T0 => self.t0.as_ref().map_or("0".into(), |t| t.2.clone()),
            At::Tf => self.tf.as_ref().map_or("tf".into(), |t| t.label().to_string()),
        };
        let slot = match at {
            At::T0 => &self.initial[k],
            At::Tf => &self.final_fixed[k],
        };
        if let Some(prev) = slot.clone() {
            let values = &self.values;
            let pv = eval(self.arena, prev.value, &|s| values.get(&s).copied()).unwrap_or(f64::NAN);
            let d = if pv == v {
                Diagnostic::error(span, format!("repeated boundary condition on `{name}({label})`"))
                    .with_label("repeated")
                    .with_secondary(prev.span, "already given here")
                    .with_hint("remove one of them")
            } else {
                Diagnostic::error(
                    span,
                    format!("contradictory boundary conditions: `{name}({label})` = {pv} and = {v}"),
                )
                .with_label("contradicts the earlier condition")
                .with_secondary(prev.span, "earlier condition")
            };
            self.err(d);
            return;
        }
        let c = Some(Condition { value, span });
        match at {
            At::T0 => self.initial[k] = c,
            At::Tf => self.final_fixed[k] = c,
        }
    }

    fn guess(&mut self, d: &Def) {
        let name = d.name.name.as_str();
        let target = if self.tf_free_name.as_deref() == Some(name) {
            Some(GuessTarget::FinalTime)
        } else if let Some(k) = self.states.iter().position(|s| s.name == name) {
            Some(GuessTarget::State(k))
        } else if let Some(k) = self.states.iter().position(|s| format!("p_{}", s.name) == name) {
            Some(GuessTarget::Costate(k))
        } else {
            self.controls.iter().position(|c| c.name == name).map(GuessTarget::Control)
        };
        let Some(target) = target else {
            let mut cands: Vec<String> =
                self.states.iter().flat_map(|s| [s.name.clone(), format!("p_{}", s.name)]).collect();
            cands.extend(self.controls.iter().map(|c| c.name.clone()));
            cands.extend(self.tf_free_name.clone());
            let mut diag = Diagnostic::error(
                d.name.span,
                format!("cannot guess `{name}`: it is not a state, costate, control or free final time"),
            )
            .with_label("unknown guess target");
            if let Some(s) = did_you_mean(name, cands.iter().map(String::as_str)) {
                diag = diag.with_hint(format!("did you mean `{s}`?"));
            }
            self.err(diag);
            return;
        };
        if let Some(prev) = self.guesses.iter().find(|g| g.target == target) {
            let diag = Diagnostic::error(d.name.span, format!("`{name}` is guessed twice"))
                .with_secondary(prev.span, "first guess");
            self.err(diag);
            return;
        }
        let Some(expr) = self.lower(&d.value, Ctx::Guess) else { return };
        self.guesses.push(Guess { target, expr, span: d.name.span.to(d.value.span) });
    }

    // ----- names and expressions -------------------------------------------------------

    /// Resolves a name used in the current statement.
    fn resolve(&mut self, id: &Ident, _ctx: Ctx, _lhs: bool) -> Option<Kind> {
        let name = id.name.as_str();
        if name == "pi" {
            return Some(Kind::Pi);
        }
        if KEYWORDS.contains(&name) {
            self.err(
                Diagnostic::error(id.span, format!("`{name}` is a keyword and cannot be used as a name"))
                    .with_label("keyword"),
            );
            return None;
        }
        match self.decls.get(name).cloned() {
            Some(d) if d.stmt > self.stmt => {
                let diag = Diagnostic::error(id.span, format!("`{name}` is used before it is declared"))
                    .with_label("used here")
                    .with_secondary(d.span, "declared here, later")
                    .with_hint("move the declaration above its first use");
                self.err(diag);
                None
            }
            Some(d) => Some(d.kind),
            None => {
                let mut diag =
                    Diagnostic::error(id.span, format!("undefined name `{name}`")).with_label("not declared");
                let cands: Vec<String> = self.decls.keys().cloned().chain(["pi".to_string()]).collect();
                if let Some(s) = did_you_mean(name, cands.iter().map(String::as_str)) {
                    diag = diag.with_hint(format!("did you mean `{s}`?"));
                } else {
                    diag = diag.with_hint("declare it with `state`, `control` or `constant`");
                }
                self.err(diag);
                None
            }
        }
    }

    fn lower(&mut self, e: &Expr, ctx: Ctx) -> Option<ExprId> {
        let id = match &e.kind {
            ExprKind::Num(v) => {
                if !v.is_finite() {
                    self.err(
                        Diagnostic::error(e.span, "this number is too large to represent")
                            .with_label("not finite"),
                    );
                    return None;
                }
                self.arena.num(*v)
            }
            ExprKind::Name(n) => {
                let id = Ident { name: n.clone(), span: e.span };
                let kind = self.resolve(&id, ctx, false)?;
                self.name(kind, &id, ctx)?
            }
            ExprKind::Neg(x) => {
                let x = self.lower(x, ctx)?;
                self.arena.neg(x)
            }
            ExprKind::Binary(BinOp::Mul | BinOp::Div, _, _) => {
                let (negated, chain) = e.product_chain();
                let mut factors = if negated { vec![self.arena.num(-1.0)] } else { Vec::new() };
                let mut failed = false;
                for (f, inv) in chain {
                    let Some(x) = self.lower(f, ctx) else {
                        failed = true;
                        continue;
                    };
                    if inv && self.arena.is_zero(x) {
                        self.err(Diagnostic::error(f.span, "division by zero").with_label("this is zero"));
                        failed = true;
                        continue;
                    }
                    factors.push(if inv { self.arena.powi(x, -1) } else { x });
                }
                if failed {
                    return None;
                }
                self.arena.mul(&factors)
            }
            ExprKind::Binary(op, a, b) => {
                let (x, y) = (self.lower(a, ctx), self.lower(b, ctx));
                let (x, y) = (x?, y?);
                match op {
                    BinOp::Add => self.arena.add2(x, y),
                    BinOp::Sub => self.arena.sub(x, y),
                    BinOp::Mul => self.arena.mul2(x, y),
                    BinOp::Div => {
                        if self.arena.is_zero(y) {
                            self.err(
                                Diagnostic::error(b.span, "division by zero").with_label("this is zero"),
                            );
                            return None;
                        }
                        self.arena.div(x, y)
                    }
                    BinOp::Pow => self.arena.pow(x, y),
                }
            }
            ExprKind::Call(f, args) => self.call(f, args, e.span, ctx)?,
        };
        // Constant subexpressions must be finite (catches 1/0, log(0), 10^400 …).
        if !matches!(e.kind, ExprKind::Num(_) | ExprKind::Name(_)) && self.is_constant_expr(id) {
            let values = &self.values;
            if let Some(v) = eval(self.arena, id, &|s| values.get(&s).copied())
                && !v.is_finite()
            {
                self.err(
                    Diagnostic::error(e.span, format!("this evaluates to {v}, which is not a finite number"))
                        .with_label("not finite"),
                );
                return None;
            }
        }
        Some(id)
    }

    fn name(&mut self, kind: Kind, id: &Ident, ctx: Ctx) -> Option<ExprId> {
        let name = id.name.as_str();
        let bare_state_hint = |n: &str| {
            format!(
                "use `{n}(tf)` for its final value or `{n}(0)` for its initial value, or put the term inside integral(...)"
            )
        };
        let ok = match (kind, ctx) {
            (Kind::Pi | Kind::Const(_), _) => true,
            (Kind::State(_) | Kind::Control(_) | Kind::Time, Ctx::Dynamics | Ctx::Running) => true,
            (Kind::FinalTime, Ctx::Terminal | Ctx::Boundary | Ctx::Guess) => true,
            (Kind::Time, Ctx::Guess) => true,
            (Kind::Var(_), Ctx::Static) => true,
            (Kind::State(_), Ctx::Terminal) => {
                let d =
                    Diagnostic::error(id.span, format!("bare state `{name}` outside integral() in the cost"))
                        .with_label("a state needs a time here")
                        .with_hint(bare_state_hint(name));
                self.err(d);
                return None;
            }
            (Kind::Control(_), Ctx::Terminal) => {
                let d = Diagnostic::error(
                    id.span,
                    format!("bare control `{name}` outside integral() in the cost"),
                )
                .with_label("only allowed inside integral(...)")
                .with_hint(format!("write `integral(...{name}...)`"));
                self.err(d);
                return None;
            }
            (Kind::State(_), Ctx::Boundary) => {
                let d = Diagnostic::error(id.span, format!("bare state `{name}` in a boundary condition"))
                    .with_label("at which time?")
                    .with_hint(format!("write `{name}(0)` or `{name}(tf)`"));
                self.err(d);
                return None;
            }
            (Kind::FinalTime, Ctx::Dynamics | Ctx::Running) => {
                let d = Diagnostic::error(
                    id.span,
                    format!("the free final time `{name}` cannot appear in the dynamics or the running cost"),
                )
                .with_label("unknown until solved");
                self.err(d);
                return None;
            }
            _ => false,
        };
        if !ok {
            let place = match ctx {
                Ctx::Constant => "in a constant expression (bounds, time interval, boundary values)",
                Ctx::Dynamics => "in the dynamics",
                Ctx::Running => "inside integral()",
                Ctx::Terminal => "in the terminal cost",
                Ctx::Boundary => "in a boundary condition",
                Ctx::Guess => "in a guess (use the time, the final time and constants)",
                Ctx::Static => "in a static problem",
            };
            let d = Diagnostic::error(
                id.span,
                format!("`{name}` is {} and cannot be used {place}", kind.describe()),
            )
            .with_label("not allowed here");
            self.err(d);
            return None;
        }
        let sym = match kind {
            Kind::Pi => self.arena.symbol("pi"),
            Kind::Const(_)
            | Kind::Var(_)
            | Kind::Control(_)
            | Kind::State(_)
            | Kind::Time
            | Kind::FinalTime => self.arena.symbol(name),
        };
        if matches!(kind, Kind::Const(_) | Kind::Control(_)) {
            self.used.insert(sym);
        }
        if let Kind::Const(_) = kind
            && !self.values.contains_key(&sym)
        {
            // Declared earlier in the same statement but failed to evaluate.
            return None;
        }
        Some(self.arena.var(sym))
    }

    fn call(&mut self, f: &Ident, args: &[Expr], span: Span, ctx: Ctx) -> Option<ExprId> {
        let name = f.name.as_str();
        if name == "integral" {
            if ctx != Ctx::Terminal {
                let msg = match ctx {
                    Ctx::Running => "integral() cannot be nested",
                    Ctx::Static => {
                        "integral() needs an optimal control problem (states and time), not `variable`"
                    }
                    _ => "integral() is only allowed in the cost (`minimize …`)",
                };
                self.err(Diagnostic::error(f.span, msg).with_label("not allowed here"));
                return None;
            }
            if args.len() != 1 {
                self.err(Diagnostic::error(
                    span,
                    format!("integral() takes 1 argument, found {}", args.len()),
                ));
                return None;
            }
            let g = self.lower(&args[0], Ctx::Running)?;
            let sym = self.arena.symbol(&format!("integral#{}", self.integrals.len()));
            self.integrals.push((sym, g));
            return Some(self.arena.var(sym));
        }
        // `x(tf)`: a state at a time.
        if let Some(decl) = self.decls.get(name).cloned() {
            return self.state_at(f, decl, args, span, ctx);
        }
        let func = if name == "sqrt" { None } else { Func::from_name(name) };
        let arity = func.map_or(1, Func::arity);
        if func.is_none() && name != "sqrt" && matches!(ctx, Ctx::Boundary | Ctx::Terminal) && args.len() == 1
        {
            let mut d = Diagnostic::error(f.span, format!("`{name}` is not a declared state"))
                .with_label("undeclared state");
            let states: Vec<&str> = self.states.iter().map(|s| s.name.as_str()).collect();
            d = match did_you_mean(name, states) {
                Some(s) => d.with_hint(format!("did you mean `{s}`?")),
                None => d.with_hint(format!("declare it with `state {name}`")),
            };
            self.err(d);
            return None;
        }
        if func.is_none() && name != "sqrt" {
            let mut d = Diagnostic::error(f.span, format!("unknown function `{name}`"))
                .with_label("unknown function");
            if let Some(s) = did_you_mean(name, function_names()) {
                d = d.with_hint(format!("did you mean `{s}`?"));
            } else {
                d = d.with_hint(format!(
                    "the functions are {}",
                    function_names().filter(|n| *n != "integral").collect::<Vec<_>>().join(", ")
                ));
            }
            self.err(d);
            return None;
        }
        if args.len() != arity {
            let d = Diagnostic::error(
                span,
                format!(
                    "`{name}` takes {arity} argument{}, found {}",
                    if arity == 1 { "" } else { "s" },
                    args.len()
                ),
            )
            .with_label("wrong number of arguments");
            self.err(d);
            return None;
        }
        let lowered: Vec<Option<ExprId>> = args.iter().map(|a| self.lower(a, ctx)).collect();
        let lowered: Vec<ExprId> = lowered.into_iter().collect::<Option<_>>()?;
        Some(match func {
            None => self.arena.sqrt(lowered[0]),
            Some(fun) => self.arena.call(fun, &lowered),
        })
    }

    fn state_at(&mut self, f: &Ident, decl: Decl, args: &[Expr], span: Span, ctx: Ctx) -> Option<ExprId> {
        let name = f.name.as_str();
        let Kind::State(k) = decl.kind else {
            let d =
                Diagnostic::error(f.span, format!("`{name}` is {}, not a function", decl.kind.describe()))
                    .with_label("cannot be called")
                    .with_hint("only states can be evaluated at a time, as in `x1(tf)`");
            self.err(d);
            return None;
        };
        self.resolve(f, ctx, false)?;
        if !matches!(ctx, Ctx::Terminal | Ctx::Boundary) {
            let d = Diagnostic::error(span, format!("`{name}(…)` (a state at a given time) is only allowed in the terminal cost and boundary conditions"))
                .with_label("not allowed here")
                .with_hint(format!("write just `{name}`"));
            self.err(d);
            return None;
        }
        if args.len() != 1 {
            self.err(Diagnostic::error(span, format!("`{name}(…)` takes one time, found {}", args.len())));
            return None;
        }
        let (Some((_, t0, t0_label)), Some(tf)) = (self.t0.clone(), self.tf.clone()) else {
            let d = Diagnostic::error(span, "boundary values need the time interval first")
                .with_hint("put `time t in [0, tf]` before this line");
            self.err(d);
            return None;
        };
        let arg = &args[0];
        let at = match (&arg.kind, &tf) {
            (ExprKind::Name(n), FinalTime::Free { name: tfn, .. }) if n == tfn => At::Tf,
            (ExprKind::Name(n), _) if self.time.as_ref().is_some_and(|t| &t.1 == n) => {
                let d = Diagnostic::error(arg.span, format!("`{name}({n})` is not a boundary value"))
                    .with_label("a time such as t0 or tf is needed")
                    .with_hint(format!("write `{name}({t0_label})` or `{name}({})`", tf.label()));
                self.err(d);
                return None;
            }
            _ => {
                let e = self.lower(arg, Ctx::Constant)?;
                let v = self.value_of(e, arg.span)?;
                let close = |a: f64, b: f64| (a - b).abs() <= 1e-12 * (1.0 + b.abs());
                match &tf {
                    _ if close(v, t0) => At::T0,
                    FinalTime::Fixed { value, .. } if close(v, *value) => At::Tf,
                    _ => {
                        let d = Diagnostic::error(
                            arg.span,
                            format!(
                                "boundary conditions are only taken at t0 = {t0_label} or tf = {}",
                                tf.label()
                            ),
                        )
                        .with_label(format!("{v} is neither"));
                        self.err(d);
                        return None;
                    }
                }
            }
        };
        let st = &self.states[k];
        let sym = if at == At::T0 { st.at_t0 } else { st.at_tf };
        Some(self.arena.var(sym))
    }

    // ----- the whole problem -----------------------------------------------------------

    fn finish(&mut self, stmts: &[Stmt]) -> Option<Problem> {
        let name = self.problem_name.as_ref().map(|(n, _)| n.clone());
        let first_span = stmts.first().map_or(Span::default(), |s| s.span);
        let Some((running, terminal, maximize, objective_span)) = self.objective else {
            let d = Diagnostic::error(first_span, "the problem has no objective")
                .with_label("in this problem")
                .with_hint("add a line such as `minimize integral(u^2)`")
                .incomplete();
            self.err(d);
            return None;
        };
        self.warn_unused_constants();
        if !self.variables.is_empty() {
            if let Some(span) = self.first_ocp_stmt {
                let d = Diagnostic::error(
                    span,
                    "a static problem (`variable`) cannot have states, controls or a time interval",
                )
                .with_label("part of an optimal control problem");
                self.err(d);
                return None;
            }
            if self.constraints.len() > self.variables.len() {
                let extra = self.constraints[self.variables.len()].span;
                let d = Diagnostic::error(
                    extra,
                    format!(
                        "more constraints ({}) than variables ({})",
                        self.constraints.len(),
                        self.variables.len()
                    ),
                )
                .with_label("one constraint too many");
                self.err(d);
                return None;
            }
            let objective = terminal;
            return Some(Problem::Static(StaticProblem {
                name,
                constants: self.consts.clone(),
                variables: self.variables.clone(),
                objective,
                maximize,
                constraints: self.constraints.clone(),
            }));
        }
        let Some((time, time_name, _)) = self.time.clone() else {
            let d = Diagnostic::error(first_span, "the problem has no time interval")
                .with_label("in this problem")
                .with_hint("add `time t in [0, tf]` (free final time) or `time t in [0, 5]` (fixed)")
                .incomplete();
            self.err(d);
            return None;
        };
        if self.states.is_empty() {
            let d = Diagnostic::error(first_span, "the problem has no states")
                .with_hint("declare them with `state x1, x2`")
                .incomplete();
            self.err(d);
            return None;
        }
        let (Some((t0, t0_value, t0_label)), Some(tf)) = (self.t0.clone(), self.tf.clone()) else {
            return None;
        };
        let mut dynamics = Vec::new();
        for (k, st) in self.states.iter().enumerate() {
            match self.dynamics[k] {
                Some((f, _)) => dynamics.push(f),
                None => {
                    let d =
                        Diagnostic::error(st.span, format!("state `{}` has no dynamics equation", st.name))
                            .with_label("no dynamics")
                            .with_hint(format!("add a line `{}' = …`", st.name))
                            .incomplete();
                    self.diags.push(d);
                }
            }
        }
        if dynamics.len() != self.states.len() {
            return None;
        }
        self.check_manifolds(&tf);
        for c in &self.controls {
            if !self.used.contains(&c.sym) {
                let d = Diagnostic::warning(c.span, format!("control `{}` is never used", c.name))
                    .with_label("appears in neither the dynamics nor the cost");
                self.diags.push(d);
            }
        }
        Some(Problem::Ocp(Ocp {
            name,
            constants: self.consts.clone(),
            time,
            time_name,
            t0,
            t0_value,
            t0_label,
            tf,
            states: self.states.clone(),
            controls: self.controls.clone(),
            dynamics,
            running,
            terminal,
            maximize,
            objective_span,
            initial: self.initial.clone(),
            final_fixed: self.final_fixed.clone(),
            manifolds: self.manifolds.clone(),
            guesses: self.guesses.clone(),
        }))
    }

    /// Terminal manifolds must constrain something free, and not more things than are free.
    fn check_manifolds(&mut self, tf: &FinalTime) {
        let mut free: Vec<Sym> = Vec::new();
        for (k, st) in self.states.iter().enumerate() {
            if self.final_fixed[k].is_none() {
                free.push(st.at_tf);
            }
        }
        if let FinalTime::Free { sym, .. } = tf {
            free.push(*sym);
        }
        for m in self.manifolds.clone() {
            if !self.arena.depends_on(m.value, &free) {
                let d = Diagnostic::error(
                    m.span,
                    "this terminal condition only involves final values that are already fixed",
                )
                .with_label("redundant or contradictory")
                .with_hint("remove it, or free one of the final states it uses");
                self.err(d);
            }
        }
        if self.manifolds.len() > free.len() {
            let extra = self.manifolds[free.len()].span;
            let names: Vec<String> = free.iter().map(|&s| self.arena.sym_name(s).to_string()).collect();
            let d = Diagnostic::error(
                extra,
                format!(
                    "too many terminal conditions: {} terminal equations, but only {} free final value{} ({})",
                    self.manifolds.len(),
                    free.len(),
                    if free.len() == 1 { "" } else { "s" },
                    names.join(", ")
                ),
            )
            .with_label("one condition too many")
            .with_hint("the boundary value problem needs exactly as many conditions as unknowns; remove a condition or free a final state");
            self.err(d);
        }
    }

    fn warn_unused_constants(&mut self) {
        for c in &self.consts {
            if !self.used.contains(&c.sym) {
                let d = Diagnostic::warning(c.span, format!("constant `{}` is never used", c.name))
                    .with_label("unused");
                self.diags.push(d);
            }
        }
    }
}

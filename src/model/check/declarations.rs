//! The first pass: every declared name, its kind and its symbol, in canonical order.

use super::*;
use crate::diagnostic::{Diagnostic, Span};

/// The names the first pass found, by kind, in order.
#[derive(Default)]
struct Found {
    constants: Vec<Ident>,
    states: Vec<Ident>,
    controls: Vec<Ident>,
    variables: Vec<Ident>,
    flat: Vec<Ident>,
}

impl Checker<'_> {
    pub(super) fn declare(&mut self, id: &Ident, kind: Kind, stmt: usize) -> bool {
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
    pub(super) fn declare_all(&mut self, stmts: &[Stmt]) {
        let const_names: FxHashSet<&str> = stmts
            .iter()
            .filter_map(|s| match &s.kind {
                StmtKind::Constant(defs) => Some(defs.iter().map(|d| d.name.name.as_str())),
                _ => None,
            })
            .flatten()
            .collect();
        let mut found = Found::default();
        for (i, s) in stmts.iter().enumerate() {
            self.declare_statement(s, i, &const_names, &mut found);
        }
        self.check_costate_names(&found.states);
        self.create_symbols(&found);
    }

    /// The names one statement declares.
    fn declare_statement(&mut self, s: &Stmt, i: usize, const_names: &FxHashSet<&str>, found: &mut Found) {
        match &s.kind {
            StmtKind::Problem(id) => {
                if let Some(prev) = &self.problem_name {
                    let d = Diagnostic::error(id.span, "the problem is named twice")
                        .with_secondary(prev.span, "first named here");
                    self.err(d);
                } else {
                    self.problem_name = Some(Named { name: id.name.clone(), span: id.span });
                }
            }
            StmtKind::Constant(defs) => {
                for d in defs {
                    if self.declare(&d.name, Kind::Const(found.constants.len()), i) {
                        found.constants.push(d.name.clone());
                    }
                }
            }
            StmtKind::Time { var, interval } => {
                if let Some(Named { span: prev, .. }) = &self.time_decl {
                    let d = Diagnostic::error(s.span, "the time interval is declared twice")
                        .with_secondary(*prev, "first declared here");
                    self.err(d);
                    return;
                }
                self.declare(var, Kind::Time, i);
                self.time_decl = Some(Named { name: var.name.clone(), span: s.span });
                // A name as the upper end that is not a constant is a free final time.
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
            StmtKind::State(decls) => {
                for d in decls {
                    if self.declare(&d.name, Kind::State(found.states.len()), i) {
                        found.states.push(d.name.clone());
                    }
                }
                self.first_ocp_stmt.get_or_insert(s.span);
            }
            StmtKind::Control(decls) => {
                for cd in decls {
                    if self.declare(&cd.name, Kind::Control(found.controls.len()), i) {
                        found.controls.push(cd.name.clone());
                    }
                }
                self.first_ocp_stmt.get_or_insert(s.span);
            }
            StmtKind::Let(defs) => {
                for d in defs {
                    if self.declare(&d.name, Kind::Let(self.lets.len()), i) {
                        self.lets.push(None);
                    }
                }
            }
            StmtKind::Flat(defs) => {
                for d in defs {
                    self.declare(&d.name, Kind::Flat(found.flat.len()), i);
                    found.flat.push(d.name.clone());
                }
            }
            StmtKind::Variable(ids) => {
                for id in ids {
                    if self.declare(id, Kind::Var(found.variables.len()), i) {
                        found.variables.push(id.clone());
                    }
                }
            }
            _ => {}
        }
    }

    /// Costate names (`p_x`) must not collide with declared names.
    fn check_costate_names(&mut self, states: &[Ident]) {
        for st in states {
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
    }

    /// The symbols of the declared names, created in canonical order: constants, the free
    /// final time (first among unknowns, as in `tf*x2`), costates, states, controls,
    /// variables, time.
    fn create_symbols(&mut self, found: &Found) {
        let pi = self.arena.symbol("pi");
        self.const_syms.insert(pi);
        self.values.insert(pi, std::f64::consts::PI);
        for id in &found.constants {
            let sym = self.arena.symbol(&id.name);
            self.const_syms.insert(sym);
        }
        if let Some(name) = self.tf_free_name.clone() {
            let sym = self.arena.symbol(&name);
            let span = self.decls.get(&name).map_or(Span::default(), |d| d.span);
            self.tf = Some(FinalTime::Free { sym, name, span });
        }
        let costates: Vec<Sym> =
            found.states.iter().map(|s| self.arena.symbol(&format!("p_{}", s.name))).collect();
        for (k, id) in found.states.iter().enumerate() {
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
                bounds: None,
            });
        }
        for id in &found.controls {
            let sym = self.arena.symbol(&id.name);
            self.controls.push(Control {
                name: id.name.clone(),
                sym,
                span: id.span,
                bounds: None,
                at_t0: sym,
                at_tf: sym,
            });
        }
        for id in &found.variables {
            let sym = self.arena.symbol(&id.name);
            self.variables.push(Variable { name: id.name.clone(), sym, span: id.span });
        }
        if let Some(Named { name, .. }) = self.time_decl.clone() {
            let sym = self.arena.symbol(&name);
            self.time = Some(TimeVar { sym, name });
        }
        self.dynamics = vec![None; self.states.len()];
        self.initial = vec![None; self.states.len()];
        self.final_fixed = vec![None; self.states.len()];
        self.control_initial = vec![None; self.controls.len()];
        self.control_final = vec![None; self.controls.len()];
    }

    /// Boundary-value symbols are named after the time they are taken at, e.g. `x1(tf)`.
    pub(super) fn make_boundary_symbols(&mut self) {
        let t0 = self.t0.as_ref().map_or("0".to_string(), |t| t.label.clone());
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
        for (k, c) in self.controls.iter_mut().enumerate() {
            c.at_t0 = self.arena.symbol(&format!("{}({t0})", c.name));
            c.at_tf = self.arena.symbol(&format!("{}({tf})", c.name));
            self.control_boundary_of.insert(c.at_t0, (k, At::T0));
            self.control_boundary_of.insert(c.at_tf, (k, At::Tf));
        }
    }
}

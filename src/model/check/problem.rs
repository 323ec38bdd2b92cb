//! The rules about the whole problem, and assembling it.

use super::*;
use crate::diagnostic::{Diagnostic, Span};

impl Checker<'_> {
    pub(super) fn finish(&mut self, stmts: &[Stmt]) -> Option<Problem> {
        let name = self.problem_name.as_ref().map(|n| n.name.clone());
        let first_span = stmts.first().map_or(Span::default(), |s| s.span);
        let Some(objective) = self.objective else {
            let d = Diagnostic::error(first_span, "the problem has no objective")
                .with_label("in this problem")
                .with_hint("add a line such as `minimize integral(u^2)`")
                .incomplete();
            self.err(d);
            return None;
        };
        self.warn_unused_constants();
        if self.variables.is_empty() {
            self.finish_ocp(name, objective, first_span)
        } else {
            self.finish_static(name, objective)
        }
    }

    fn finish_static(&mut self, name: Option<String>, objective: Objective) -> Option<Problem> {
        let Objective { terminal, maximize, .. } = objective;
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
        Some(Problem::Static(StaticProblem {
            name,
            constants: self.consts.clone(),
            variables: self.variables.clone(),
            // A static objective has no integral: all of it is the "terminal" part.
            objective: terminal,
            maximize,
            constraints: self.constraints.clone(),
            lets: self.checked_lets(),
        }))
    }

    fn finish_ocp(
        &mut self,
        name: Option<String>,
        objective: Objective,
        first_span: Span,
    ) -> Option<Problem> {
        let Objective { running, terminal, maximize, span: objective_span } = objective;
        let Some(TimeVar { sym: time, name: time_name }) = self.time.clone() else {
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
        let (Some(Start { expr: t0, value: t0_value, label: t0_label }), Some(tf)) =
            (self.t0.clone(), self.tf.clone())
        else {
            return None;
        };
        let mut dynamics = Vec::new();
        for (k, st) in self.states.iter().enumerate() {
            match self.dynamics[k] {
                Some(line) => dynamics.push(line.rhs),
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
            path: self.path.clone(),
            lets: self.checked_lets(),
            guesses: self.guesses.clone(),
        }))
    }

    /// Terminal manifolds must constrain something free, and not more things than are free.
    pub(super) fn check_manifolds(&mut self, tf: &FinalTime) {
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

    pub(super) fn warn_unused_constants(&mut self) {
        for c in &self.consts {
            if !self.used.contains(&c.sym) {
                let d = Diagnostic::warning(c.span, format!("constant `{}` is never used", c.name))
                    .with_label("unused");
                self.diags.push(d);
            }
        }
    }
}

impl Checker<'_> {
    fn checked_lets(&self) -> Vec<Let> {
        self.lets.iter().flatten().map(|l| Let { name: l.name.clone(), expr: l.expr, span: l.span }).collect()
    }
}

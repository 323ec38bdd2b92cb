//! `ocp repl`: an interactive session over the library. [`Session::eval`] takes one complete
//! input (a statement, a `:command` or a calculator expression) and returns its output; the
//! terminal front end (line editing, history, completion) lives in `main.rs`.

use crate::diagnostic::{Diagnostic, Span, render};
use crate::model::{Problem, lower_free};
use crate::output::{self, Format};
use crate::solve::{OcpSolution, SolveOptions, solve_ocp};
use crate::symbolic::{Arena, eval};
use crate::syntax::ast::StmtKind;
use crate::syntax::parse_file;

/// The commands, for `:help` and completion.
pub const COMMANDS: [(&str, &str); 18] = [
    (":help", "this list"),
    (":show", "the problem so far, as .ocp text"),
    (":check", "diagnostics of the problem so far"),
    (":compile", "the full derivation (as `ocp compile`)"),
    (":H", "the Hamiltonian"),
    (":costates", "the costate equations"),
    (":control", "the optimality condition and control law"),
    (":bc", "the boundary conditions"),
    (":latex", "the derivation as LaTeX"),
    (":solve", "solve (as `ocp solve`; options --tol, --nodes, --method)"),
    (":plot", ":plot FILE.svg|png — plot the last solution"),
    (":save", ":save FILE — write the problem as a .ocp file"),
    (":load", ":load FILE — replace the problem by a file's"),
    (":undo", "take back the last change"),
    (":reset", "start from an empty problem"),
    (":set", ":set tol 1e-8 | nodes 100 | max-nodes N | method 4|6"),
    (":quit", "leave"),
    ("diff(e, x) simplify(e) expand(e) subs(e, x = v)", "the symbolic calculator"),
];

/// The reply to one input.
#[derive(Debug, Default)]
pub struct Reply {
    pub text: String,
    pub failed: bool,
    pub quit: bool,
}

impl Reply {
    fn ok(text: impl Into<String>) -> Self {
        Reply { text: text.into(), ..Reply::default() }
    }

    fn err(text: impl Into<String>) -> Self {
        Reply { text: text.into(), failed: true, quit: false }
    }
}

#[derive(Default)]
pub struct Session {
    /// The problem, one entry per statement as typed.
    lines: Vec<String>,
    history: Vec<Vec<String>>,
    pub options: SolveOptions,
    last: Option<OcpSolution>,
}

/// Whether an input needs more lines: an open bracket, or a trailing operator or comma.
pub fn is_incomplete(text: &str) -> bool {
    let mut depth = 0i32;
    for line in text.lines() {
        let code = line.split('#').next().unwrap_or("");
        for c in code.chars() {
            match c {
                '(' | '[' => depth += 1,
                ')' | ']' => depth -= 1,
                _ => {}
            }
        }
    }
    let last = text.lines().last().map(|l| l.split('#').next().unwrap_or("").trim_end()).unwrap_or("");
    depth > 0 || last.ends_with(['+', '-', '*', '/', '^', ',', '='])
}

impl Session {
    pub fn new() -> Self {
        Session::default()
    }

    /// The problem as `.ocp` text.
    pub fn source(&self) -> String {
        let mut s = self.lines.join("\n");
        s.push('\n');
        s
    }

    /// Names in scope (for completion).
    pub fn names(&self) -> Vec<String> {
        let mut out = Vec::new();
        if let Ok(stmts) = parse_file(&self.source()) {
            for s in stmts {
                match s.kind {
                    StmtKind::State(ids) | StmtKind::Variable(ids) => {
                        out.extend(ids.into_iter().map(|i| i.name))
                    }
                    StmtKind::Control(cs) => out.extend(cs.into_iter().map(|c| c.name.name)),
                    StmtKind::Constant(ds) => out.extend(ds.into_iter().map(|d| d.name.name)),
                    StmtKind::Time { var, .. } => out.push(var.name),
                    _ => {}
                }
            }
        }
        out
    }

    pub fn load(&mut self, text: &str) {
        self.history.push(self.lines.clone());
        self.lines = text.lines().map(str::to_string).collect();
        self.last = None;
    }

    /// Evaluates one complete input.
    pub fn eval(&mut self, input: &str) -> Reply {
        let trimmed = input.trim();
        if trimmed.is_empty() || trimmed.starts_with('#') {
            return Reply::ok("");
        }
        if let Some(cmd) = trimmed.strip_prefix(':') {
            return self.command(cmd);
        }
        for f in ["diff(", "simplify(", "expand(", "subs("] {
            if trimmed.starts_with(f) {
                return self.calculator(trimmed);
            }
        }
        // A statement, or else a plain expression for the calculator.
        match parse_file(trimmed) {
            Ok(stmts) if !stmts.is_empty() => self.statement(trimmed, &stmts[0].kind),
            Ok(_) => Reply::ok(""),
            Err(d) => {
                if crate::syntax::parse_expr(trimmed).is_ok() {
                    return self.calculator(trimmed);
                }
                Reply::err(render(&[d], "<input>", trimmed))
            }
        }
    }

    /// Adds (or replaces) a statement, after checking it in the context of the problem.
    fn statement(&mut self, text: &str, kind: &StmtKind) -> Reply {
        let mut lines = self.lines.clone();
        let mut note = String::new();
        // A new dynamics line for x, a new objective or a new time interval replaces the old.
        let same = |old: &str| -> bool {
            let Ok(o) = parse_file(old) else { return false };
            let Some(o) = o.first() else { return false };
            match (&o.kind, kind) {
                (StmtKind::Dynamics { state: a, .. }, StmtKind::Dynamics { state: b, .. }) => {
                    a.name == b.name
                }
                (StmtKind::Objective { .. }, StmtKind::Objective { .. }) => true,
                (StmtKind::Time { .. }, StmtKind::Time { .. }) => true,
                (StmtKind::Problem(_), StmtKind::Problem(_)) => true,
                _ => false,
            }
        };
        let idx = match lines.iter().position(|l| same(l)) {
            Some(i) => {
                note = format!("replaced `{}`", lines[i]);
                lines[i] = text.to_string();
                i
            }
            None => {
                lines.push(text.to_string());
                lines.len() - 1
            }
        };
        // Diagnostics that point into this statement reject it; the others (a problem not yet
        // complete) wait for :check.
        let src = lines.join("\n") + "\n";
        let start = lines[..idx].iter().map(|l| l.len() + 1).sum::<usize>();
        let span = Span::new(start, start + text.len());
        let (_, diags) = crate::check(&src);
        let here: Vec<Diagnostic> = diags
            .into_iter()
            .filter(|d| {
                d.span.start >= span.start && d.span.start <= span.end && d.is_error() && !d.incomplete
            })
            .map(|mut d| {
                d.span = Span::new(d.span.start - start, d.span.end.saturating_sub(start).min(text.len()));
                d.secondary.retain(|l| l.span.start >= span.start && l.span.end <= span.end);
                for l in &mut d.secondary {
                    l.span = Span::new(l.span.start - start, l.span.end - start);
                }
                d
            })
            .collect();
        if !here.is_empty() {
            return Reply::err(render(&here, "<input>", text));
        }
        self.history.push(std::mem::replace(&mut self.lines, lines));
        self.last = None;
        Reply::ok(note)
    }

    fn compiled(&self) -> Result<crate::Compiled, Reply> {
        let src = self.source();
        let (c, diags) = crate::compile(&src);
        match c {
            Some(c) if !crate::diagnostic::has_errors(&diags) => Ok(c),
            _ => Err(Reply::err(render(&diags, "<problem>", &src))),
        }
    }

    fn section(&self, title: &str) -> Reply {
        let c = match self.compiled() {
            Ok(c) => c,
            Err(r) => return r,
        };
        let text = output::text(&c);
        let mut out = String::new();
        let mut on = false;
        for line in text.lines() {
            if !line.starts_with(' ') && !line.is_empty() {
                on = line.starts_with(title);
            }
            if on {
                out.push_str(line);
                out.push('\n');
            }
        }
        Reply::ok(out.trim_end().to_string())
    }

    fn command(&mut self, cmd: &str) -> Reply {
        let (name, rest) = cmd.split_once(char::is_whitespace).unwrap_or((cmd, ""));
        let rest = rest.trim();
        match name {
            "help" => Reply::ok(
                COMMANDS.iter().map(|(c, h)| format!("  {c:<12} {h}")).collect::<Vec<_>>().join("\n"),
            ),
            "show" => Reply::ok(self.lines.join("\n")),
            "check" => {
                let src = self.source();
                let (_, diags) = crate::compile(&src);
                if diags.is_empty() {
                    Reply::ok("ok")
                } else {
                    let failed = crate::diagnostic::has_errors(&diags);
                    Reply { text: render(&diags, "<problem>", &src), failed, quit: false }
                }
            }
            "compile" => {
                self.compiled().map_or_else(|r| r, |c| Reply::ok(output::text(&c).trim_end().to_string()))
            }
            "latex" => self.compiled().map_or_else(|r| r, |c| Reply::ok(output::render(&c, Format::Latex))),
            "H" => self.section("Hamiltonian"),
            "costates" => self.section("Costate"),
            "control" => self.section("Optimality"),
            "bc" => self.section("Boundary"),
            "solve" => self.solve(rest),
            "plot" => self.plot(rest),
            "save" => {
                if rest.is_empty() {
                    return Reply::err(":save needs a file name");
                }
                match std::fs::write(rest, self.source()) {
                    Ok(()) => Reply::ok(format!("saved {rest}")),
                    Err(e) => Reply::err(format!("cannot write {rest}: {e}")),
                }
            }
            "load" => match std::fs::read(rest) {
                Ok(bytes) => {
                    let (text, bad) = crate::decode(&bytes);
                    if let Some(d) = bad {
                        return Reply::err(render(&[d], rest, &text));
                    }
                    self.load(&text);
                    Reply::ok(format!("loaded {rest} ({} lines)", self.lines.len()))
                }
                Err(e) => Reply::err(format!("cannot read {rest}: {e}")),
            },
            "undo" => match self.history.pop() {
                Some(prev) => {
                    self.lines = prev;
                    self.last = None;
                    Reply::ok("undone")
                }
                None => Reply::err("nothing to undo"),
            },
            "reset" => {
                self.history.push(std::mem::take(&mut self.lines));
                self.last = None;
                Reply::ok("empty problem")
            }
            "set" => self.set(rest),
            "quit" | "q" | "exit" => Reply { quit: true, ..Reply::default() },
            other => Reply::err(format!("unknown command `:{other}` (try :help)")),
        }
    }

    fn set(&mut self, rest: &str) -> Reply {
        let mut it = rest.split_whitespace();
        let (Some(key), Some(value)) = (it.next(), it.next()) else {
            return Reply::ok(format!(
                "tol {:e}, nodes {}, max-nodes {}, method {}",
                self.options.tol,
                self.options.nodes,
                self.options.max_nodes,
                self.options.method.map_or("auto".to_string(), |m| m.to_string())
            ));
        };
        let bad = || Reply::err(format!("bad value `{value}` for {key}"));
        match key {
            "tol" => match value.parse::<f64>() {
                Ok(v) if v > 0.0 && v.is_finite() => self.options.tol = v,
                _ => return bad(),
            },
            "nodes" => match value.parse::<usize>() {
                Ok(v) if v >= 2 => self.options.nodes = v,
                _ => return bad(),
            },
            "max-nodes" => match value.parse::<usize>() {
                Ok(v) if v >= 2 => self.options.max_nodes = v,
                _ => return bad(),
            },
            "method" => match value {
                "4" => self.options.method = Some(4),
                "6" => self.options.method = Some(6),
                "auto" => self.options.method = None,
                _ => return bad(),
            },
            _ => return Reply::err(format!("unknown option `{key}` (tol, nodes, max-nodes, method)")),
        }
        Reply::ok(format!("{key} = {value}"))
    }

    fn solve(&mut self, rest: &str) -> Reply {
        let mut opts = self.options.clone();
        let mut words = rest.split_whitespace();
        while let Some(w) = words.next() {
            let v = words.next().unwrap_or("");
            let ok = match w {
                "--tol" => v.parse().map(|x| opts.tol = x).is_ok(),
                "--nodes" => v.parse().map(|x| opts.nodes = x).is_ok(),
                "--method" => v.parse().map(|x| opts.method = Some(x)).is_ok(),
                _ => false,
            };
            if !ok {
                return Reply::err(format!("bad option `{w} {v}` (--tol, --nodes, --method)"));
            }
        }
        let c = match self.compiled() {
            Ok(c) => c,
            Err(r) => return r,
        };
        if let Problem::Static(_) = c.problem {
            return match crate::solve_static::solve_static(&c) {
                Some(s) => Reply::ok(output::solution::static_text(&s).trim_end().to_string()),
                None => Reply::err("the necessary conditions cannot be evaluated"),
            };
        }
        match solve_ocp(&c, &opts) {
            Ok(s) => {
                let text = output::solution::summary_text(&s).trim_end().to_string();
                let failed = s.report.status != crate::solver::Status::Converged;
                self.last = Some(s);
                Reply { text, failed, quit: false }
            }
            Err(e) => Reply::err(e.0),
        }
    }

    fn plot(&mut self, file: &str) -> Reply {
        if file.is_empty() {
            return Reply::err(":plot needs a file name (.svg or .png)");
        }
        if self.last.is_none() {
            let r = self.solve("");
            if r.failed {
                return r;
            }
        }
        match self.last.as_ref().map(|s| output::plot::plot(s, std::path::Path::new(file))) {
            Some(Ok(())) => Reply::ok(format!("plotted {file}")),
            Some(Err(e)) => Reply::err(e),
            None => Reply::err("nothing to plot"),
        }
    }

    /// `diff(e, x)`, `simplify(e)`, `expand(e)`, `subs(e, x = v)`, or an expression: printed
    /// simplified, and evaluated when it is constant (using the problem's constants).
    fn calculator(&self, src: &str) -> Reply {
        let mut arena = Arena::new();
        let mut values = rustc_hash::FxHashMap::default();
        if let (Some((_, p)), _) = crate::check(&self.source()) {
            for c in p.constants() {
                let s = arena.symbol(&c.name);
                values.insert(s, c.value);
            }
        }
        let pi = arena.symbol("pi");
        values.insert(pi, std::f64::consts::PI);
        let (head, inner) = match src.split_once('(') {
            Some((h, rest)) if ["diff", "simplify", "expand", "subs"].contains(&h.trim()) => {
                (h.trim(), rest.strip_suffix(')').unwrap_or(rest))
            }
            _ => ("", src),
        };
        // Split the arguments at top-level commas.
        let mut args = Vec::new();
        let (mut depth, mut startp) = (0i32, 0usize);
        for (i, c) in inner.char_indices() {
            match c {
                '(' | '[' => depth += 1,
                ')' | ']' => depth -= 1,
                ',' if depth == 0 => {
                    args.push(&inner[startp..i]);
                    startp = i + 1;
                }
                _ => {}
            }
        }
        args.push(&inner[startp..]);
        let lower = |arena: &mut Arena, s: &str| {
            lower_free(s.trim(), arena).map_err(|d| Reply::err(render(&[d], "<input>", s.trim())))
        };
        let e = match head {
            "diff" if args.len() == 2 => {
                let e = match lower(&mut arena, args[0]) {
                    Ok(e) => e,
                    Err(r) => return r,
                };
                let var = args[1].trim();
                let s = arena.symbol(var);
                arena.diff(e, s)
            }
            "simplify" if args.len() == 1 => match lower(&mut arena, args[0]) {
                Ok(e) => arena.tidy(e),
                Err(r) => return r,
            },
            "expand" if args.len() == 1 => match lower(&mut arena, args[0]) {
                Ok(e) => arena.expand(e),
                Err(r) => return r,
            },
            "subs" if args.len() >= 2 => {
                let mut e = match lower(&mut arena, args[0]) {
                    Ok(e) => e,
                    Err(r) => return r,
                };
                for a in &args[1..] {
                    let Some((name, value)) = a.split_once('=') else {
                        return Reply::err("subs(e, x = value, …)");
                    };
                    let v = match lower(&mut arena, value) {
                        Ok(v) => v,
                        Err(r) => return r,
                    };
                    let s = arena.symbol(name.trim());
                    e = arena.subs_one(e, s, v);
                }
                e
            }
            "" => match lower(&mut arena, src) {
                Ok(e) => e,
                Err(r) => return r,
            },
            _ => return Reply::err("usage: diff(e, x), simplify(e), expand(e), subs(e, x = value)"),
        };
        let text = arena.text(e);
        match eval(&arena, e, &|s| values.get(&s).copied()) {
            Some(v) if arena.as_num(e).is_none() => Reply::ok(format!("{text} = {v}")),
            _ => Reply::ok(text),
        }
    }
}

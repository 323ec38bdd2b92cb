//! Turning lines into complete inputs: a statement continues on the next line after an open
//! bracket, a trailing operator or a comma; a `:command` is always complete on its line and
//! never a continuation. Shared by the terminal and piped scripts.

use super::Reply;
use crate::diagnostic::render;
use crate::syntax::parse_file;

/// Whether an input needs more lines: an open bracket, or a trailing operator or comma.
pub fn is_incomplete(text: &str) -> bool {
    if text.trim_start().starts_with(':') {
        return false;
    }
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

/// What one line gives.
#[derive(Debug, PartialEq)]
pub enum Line {
    /// Nothing yet: the input goes on.
    More,
    /// A complete input to evaluate.
    Input(String),
    /// An unfinished statement cut short by a `:command`, then that command.
    Cut { unfinished: Reply, command: String },
}

/// Collects lines into complete inputs.
#[derive(Default)]
pub struct Assembler {
    pending: String,
}

impl Assembler {
    pub fn new() -> Self {
        Assembler::default()
    }

    /// Whether a statement is waiting for more lines (the prompt changes).
    pub fn is_pending(&self) -> bool {
        !self.pending.is_empty()
    }

    pub fn push(&mut self, line: &str) -> Line {
        if line.trim_start().starts_with(':') && self.is_pending() {
            let unfinished = self.finish().unwrap_or_default();
            return Line::Cut { unfinished, command: line.to_string() };
        }
        if self.is_pending() {
            self.pending.push('\n');
        }
        self.pending.push_str(line);
        if is_incomplete(&self.pending) { Line::More } else { Line::Input(std::mem::take(&mut self.pending)) }
    }

    /// At the end of input: the diagnostic for a statement left unfinished, if any.
    pub fn finish(&mut self) -> Option<Reply> {
        if !self.is_pending() {
            return None;
        }
        let text = std::mem::take(&mut self.pending);
        let message = match parse_file(&text) {
            Err(d) => render(&[d], "<input>", &text),
            Ok(_) => format!("error: unfinished input `{}`", text.replace('\n', " ")),
        };
        Some(Reply::err(format!(
            "{}\nthe statement above was not finished, so it was not added",
            message.trim_end()
        )))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn brackets_and_operators_continue_commands_do_not() {
        let mut a = Assembler::new();
        assert_eq!(a.push("x' = ("), Line::More);
        assert_eq!(a.push("  u)"), Line::Input("x' = (\n  u)".into()));
        assert_eq!(a.push(":save out/"), Line::Input(":save out/".into()));
        assert_eq!(a.push("x' = u +"), Line::More);
        match a.push(":show") {
            Line::Cut { unfinished, command } => {
                assert!(unfinished.failed);
                assert_eq!(command, ":show");
            }
            other => panic!("{other:?}"),
        }
        assert!(a.finish().is_none());
        assert_eq!(a.push("x' = ("), Line::More);
        assert!(a.finish().is_some_and(|r| r.failed));
    }
}

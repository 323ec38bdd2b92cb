//! Diagnostics: our own plain data type, rendered with codespan-reporting only at the edge.

use codespan_reporting::diagnostic as cs;
use codespan_reporting::files::SimpleFile;
use codespan_reporting::term;
use serde::Serialize;

/// A byte range in the source.
#[derive(Copy, Clone, Debug, PartialEq, Eq, Hash, Default, Serialize)]
pub struct Span {
    pub start: usize,
    pub end: usize,
}

impl Span {
    pub fn new(start: usize, end: usize) -> Self {
        Span { start, end }
    }

    pub fn to(self, other: Span) -> Span {
        Span::new(self.start.min(other.start), self.end.max(other.end))
    }
}

#[derive(Copy, Clone, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Severity {
    Error,
    Warning,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Label {
    pub span: Span,
    pub message: String,
}

/// A message about the input, always tied to a span of it.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Diagnostic {
    pub severity: Severity,
    pub message: String,
    pub span: Span,
    /// Text under the primary span.
    pub label: String,
    pub secondary: Vec<Label>,
    pub hints: Vec<String>,
    /// The problem lacks a part (no objective, no dynamics for a state, …) rather than
    /// having a wrong one: the REPL accepts statements while the problem is incomplete.
    pub incomplete: bool,
}

impl Diagnostic {
    pub fn error(span: Span, message: impl Into<String>) -> Self {
        Diagnostic {
            severity: Severity::Error,
            message: message.into(),
            span,
            label: String::new(),
            secondary: Vec::new(),
            hints: Vec::new(),
            incomplete: false,
        }
    }

    pub fn incomplete(mut self) -> Self {
        self.incomplete = true;
        self
    }

    pub fn warning(span: Span, message: impl Into<String>) -> Self {
        Diagnostic { severity: Severity::Warning, ..Self::error(span, message) }
    }

    pub fn with_label(mut self, label: impl Into<String>) -> Self {
        self.label = label.into();
        self
    }

    pub fn with_secondary(mut self, span: Span, message: impl Into<String>) -> Self {
        self.secondary.push(Label { span, message: message.into() });
        self
    }

    pub fn with_hint(mut self, hint: impl Into<String>) -> Self {
        self.hints.push(hint.into());
        self
    }

    pub fn is_error(&self) -> bool {
        self.severity == Severity::Error
    }
}

pub fn has_errors(diags: &[Diagnostic]) -> bool {
    diags.iter().any(Diagnostic::is_error)
}

/// Line and column (both 1-based) of a byte offset.
pub fn line_col(source: &str, offset: usize) -> (usize, usize) {
    let offset = floor_char_boundary(source, offset);
    let before = &source[..offset];
    let line = before.matches('\n').count() + 1;
    let col = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, col)
}

fn floor_char_boundary(s: &str, mut i: usize) -> usize {
    i = i.min(s.len());
    while !s.is_char_boundary(i) {
        i -= 1;
    }
    i
}

fn clamp(source: &str, span: Span) -> std::ops::Range<usize> {
    let start = floor_char_boundary(source, span.start);
    let end = floor_char_boundary(source, span.end.max(span.start)).max(start);
    start..end
}

fn to_codespan(d: &Diagnostic, source: &str) -> cs::Diagnostic<()> {
    let sev = match d.severity {
        Severity::Error => cs::Severity::Error,
        Severity::Warning => cs::Severity::Warning,
    };
    let mut labels = vec![cs::Label::primary((), clamp(source, d.span)).with_message(&d.label)];
    for l in &d.secondary {
        labels.push(cs::Label::secondary((), clamp(source, l.span)).with_message(&l.message));
    }
    cs::Diagnostic::new(sev)
        .with_message(&d.message)
        .with_labels(labels)
        .with_notes(d.hints.iter().map(|h| format!("hint: {h}")).collect())
}

/// At most this many diagnostics are rendered; the rest are counted in one line.
pub const MAX_SHOWN: usize = 20;

/// The line that stands for the diagnostics not shown.
fn more(diags: &[Diagnostic]) -> Option<String> {
    (diags.len() > MAX_SHOWN)
        .then(|| format!("… and {} more diagnostics (fix the ones above first)\n", diags.len() - MAX_SHOWN))
}

/// Renders diagnostics as text (no colour), as the CLI prints them.
pub fn render(diags: &[Diagnostic], file_name: &str, source: &str) -> String {
    let file = SimpleFile::new(file_name, source);
    let config = term::Config::default();
    let mut out = String::new();
    for d in diags.iter().take(MAX_SHOWN) {
        let _ = term::emit_to_string(&mut out, &config, &file, &to_codespan(d, source));
    }
    out.extend(more(diags));
    out
}

/// Renders diagnostics, in colour when the writer takes it, to a writer the shell owns.
pub fn emit(
    diags: &[Diagnostic],
    file_name: &str,
    source: &str,
    writer: &mut dyn term::termcolor::WriteColor,
) {
    let file = SimpleFile::new(file_name, source);
    let config = term::Config::default();
    for d in diags.iter().take(MAX_SHOWN) {
        let _ = term::emit_to_write_style(writer, &config, &file, &to_codespan(d, source));
    }
    if let Some(line) = more(diags) {
        let _ = writer.write_all(line.as_bytes());
    }
}

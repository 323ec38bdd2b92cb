//! Diagnostics: our own plain data type, rendered with codespan-reporting only at the edge.

use codespan_reporting::diagnostic as cs;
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

fn to_codespan(d: &Diagnostic, view: &View) -> cs::Diagnostic<()> {
    let sev = match d.severity {
        Severity::Error => cs::Severity::Error,
        Severity::Warning => cs::Severity::Warning,
    };
    let mut labels = vec![cs::Label::primary((), view.range(d.span)).with_message(shorten_quoted(&d.label))];
    for l in &d.secondary {
        labels.push(cs::Label::secondary((), view.range(l.span)).with_message(shorten_quoted(&l.message)));
    }
    cs::Diagnostic::new(sev)
        .with_message(shorten_quoted(&d.message))
        .with_labels(labels)
        .with_notes(d.hints.iter().map(|h| format!("hint: {}", shorten_quoted(h))).collect())
}

/// Source lines longer than this are cut around the labels when a diagnostic shows them.
pub const MAX_LINE: usize = 160;
/// Bytes of a long line kept on each side of a label's start and end.
const CONTEXT: usize = 40;
/// Quoted text (names, expressions) longer than this is shortened in messages.
const MAX_QUOTED: usize = 60;

/// `…` in place of the middle of every backtick-quoted part longer than [`MAX_QUOTED`]: a
/// 100,000-character name is not echoed in full.
fn shorten_quoted(s: &str) -> String {
    let mut out = String::with_capacity(s.len().min(4 * MAX_QUOTED));
    for (i, part) in s.split('`').enumerate() {
        if i > 0 {
            out.push('`');
        }
        let n = part.chars().count();
        if i % 2 == 1 && n > MAX_QUOTED {
            let head: String = part.chars().take(MAX_QUOTED / 2).collect();
            let tail: String = part.chars().skip(n - MAX_QUOTED / 4).collect();
            out.push_str(&format!("{head}…{tail}"));
        } else {
            out.push_str(part);
        }
    }
    out
}

/// The source as a diagnostic shows it: long labelled lines cut to windows around the
/// labels' ends (joined by `…`), every other line as it is, so line numbers stay; columns
/// are reported in the original line.
struct View<'a> {
    name: &'a str,
    original: &'a str,
    text: std::borrow::Cow<'a, str>,
    line_starts: Vec<usize>,
    /// (offset in `text`, offset in `original`) where each kept piece starts, ascending.
    pieces: Vec<(usize, usize)>,
}

impl<'a> View<'a> {
    fn new(name: &'a str, source: &'a str, d: &Diagnostic) -> Self {
        let spans: Vec<Span> = std::iter::once(d.span).chain(d.secondary.iter().map(|l| l.span)).collect();
        let ends: Vec<usize> =
            spans.iter().flat_map(|s| [clamp(source, *s).start, clamp(source, *s).end]).collect();
        let long =
            |start: usize, end: usize| end - start > MAX_LINE && ends.iter().any(|&p| p >= start && p <= end);
        let lines = line_ranges(source);
        let text = if lines.iter().any(|r| long(r.start, r.end)) {
            let mut text = String::with_capacity(source.len());
            let mut pieces = Vec::new();
            for r in &lines {
                if !long(r.start, r.end) {
                    pieces.push((text.len(), r.start));
                    text.push_str(&source[r.start..r.end]);
                } else {
                    let mut keep: Vec<(usize, usize)> = ends
                        .iter()
                        .filter(|&&p| p >= r.start && p <= r.end)
                        .map(|&p| {
                            let lo = floor_char_boundary(source, p.saturating_sub(CONTEXT).max(r.start));
                            let hi = floor_char_boundary(source, (p + CONTEXT).min(r.end));
                            (lo, hi)
                        })
                        .collect();
                    keep.sort_unstable();
                    let mut merged: Vec<(usize, usize)> = Vec::new();
                    for (lo, hi) in keep {
                        match merged.last_mut() {
                            Some(last) if lo <= last.1 + 3 => last.1 = last.1.max(hi),
                            _ => merged.push((lo, hi)),
                        }
                    }
                    let mut at = r.start;
                    for (lo, hi) in merged {
                        if lo > at {
                            text.push('…');
                        }
                        pieces.push((text.len(), lo));
                        text.push_str(&source[lo..hi]);
                        at = hi;
                    }
                    if at < r.end {
                        text.push('…');
                    }
                }
                // The line break itself (absent after the last line).
                if r.end < source.len() {
                    let nl = source[r.end..].chars().next().map_or(1, char::len_utf8);
                    pieces.push((text.len(), r.end));
                    text.push_str(&source[r.end..r.end + nl]);
                }
            }
            return View::finish(name, source, std::borrow::Cow::Owned(text), pieces);
        } else {
            std::borrow::Cow::Borrowed(source)
        };
        View::finish(name, source, text, vec![(0, 0)])
    }

    fn finish(
        name: &'a str,
        original: &'a str,
        text: std::borrow::Cow<'a, str>,
        pieces: Vec<(usize, usize)>,
    ) -> Self {
        let line_starts = codespan_reporting::files::line_starts(&text).collect();
        View { name, original, text, line_starts, pieces }
    }

    /// Where an offset of the original stands in the view (the start of the piece holding
    /// it, or the piece after it when it was cut away).
    fn to_view(&self, orig: usize) -> usize {
        let i = self.pieces.partition_point(|&(_, o)| o <= orig).saturating_sub(1);
        let (v, o) = self.pieces[i];
        let next = self.pieces.get(i + 1).map_or(self.text.len(), |p| p.0);
        (v + (orig - o.min(orig))).min(next).min(self.text.len())
    }

    fn to_original(&self, view: usize) -> usize {
        let i = self.pieces.partition_point(|&(v, _)| v <= view).saturating_sub(1);
        let (v, o) = self.pieces[i];
        (o + (view - v)).min(self.original.len())
    }

    fn range(&self, span: Span) -> std::ops::Range<usize> {
        let r = clamp(self.original, span);
        let (start, end) = (self.to_view(r.start), self.to_view(r.end));
        floor_char_boundary(&self.text, start)..floor_char_boundary(&self.text, end.max(start))
    }
}

fn line_ranges(source: &str) -> Vec<std::ops::Range<usize>> {
    let mut out = Vec::new();
    let mut start = 0;
    for (i, c) in source.char_indices() {
        if c == '\n' {
            out.push(start..i);
            start = i + 1;
        }
    }
    out.push(start..source.len());
    out
}

impl<'f> codespan_reporting::files::Files<'f> for View<'_> {
    type FileId = ();
    type Name = &'f str;
    type Source = &'f str;

    fn name(&'f self, (): ()) -> Result<&'f str, codespan_reporting::files::Error> {
        Ok(self.name)
    }

    fn source(&'f self, (): ()) -> Result<&'f str, codespan_reporting::files::Error> {
        Ok(&self.text)
    }

    fn line_index(&'f self, (): (), byte_index: usize) -> Result<usize, codespan_reporting::files::Error> {
        Ok(self.line_starts.partition_point(|&s| s <= byte_index).saturating_sub(1))
    }

    fn line_range(
        &'f self,
        (): (),
        line_index: usize,
    ) -> Result<std::ops::Range<usize>, codespan_reporting::files::Error> {
        let start =
            *self.line_starts.get(line_index).ok_or(codespan_reporting::files::Error::LineTooLarge {
                given: line_index,
                max: self.line_starts.len() - 1,
            })?;
        let end = self.line_starts.get(line_index + 1).copied().unwrap_or(self.text.len());
        Ok(start..end)
    }

    fn column_number(
        &'f self,
        (): (),
        _line: usize,
        byte_index: usize,
    ) -> Result<usize, codespan_reporting::files::Error> {
        Ok(line_col(self.original, self.to_original(byte_index)).1)
    }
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
    let config = term::Config::default();
    let mut out = String::new();
    for d in diags.iter().take(MAX_SHOWN) {
        let view = View::new(file_name, source, d);
        let _ = term::emit_to_string(&mut out, &config, &view, &to_codespan(d, &view));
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
    let config = term::Config::default();
    for d in diags.iter().take(MAX_SHOWN) {
        let view = View::new(file_name, source, d);
        let _ = term::emit_to_write_style(writer, &config, &view, &to_codespan(d, &view));
    }
    if let Some(line) = more(diags) {
        let _ = writer.write_all(line.as_bytes());
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn long_lines_are_cut_around_the_labels_and_columns_stay() {
        let line = format!("x' = {} + y + {}", vec!["x"; 5000].join(" + "), vec!["x"; 5000].join(" + "));
        let src = format!("state x\n{line}\nminimize 1\n");
        let at = src.find("+ y").unwrap() + 2;
        let d = Diagnostic::error(Span::new(at, at + 1), "undefined name `y`").with_label("here");
        let out = render(&[d], "f.ocp", &src);
        assert!(out.len() < 600, "{out}");
        assert!(out.contains(&format!("f.ocp:2:{}", at - 8 + 1)), "{out}");
        assert!(out.contains("… ") || out.contains("…x"), "{out}");
        // Short lines are shown whole.
        let d = Diagnostic::error(Span::new(0, 5), "here");
        assert!(render(&[d], "f.ocp", &src).contains("1 │ state x"));
    }

    #[test]
    fn long_names_are_shortened_in_messages() {
        let name = "b".repeat(100_000);
        let src = format!("{name}' = u\n");
        let d = Diagnostic::error(Span::new(0, name.len()), format!("undefined name `{name}`"));
        let out = render(&[d], "f.ocp", &src);
        assert!(out.len() < 1000, "{} bytes", out.len());
        assert!(out.contains("f.ocp:1:1"));
    }
}

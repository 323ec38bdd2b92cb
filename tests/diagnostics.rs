//! Every file in tests/errors/ states the diagnostics it must produce inline, as
//! `# error: <message part>` or `# warning: <message part>` on the line the diagnostic points
//! at. Each file must produce exactly those (no others), and the rendered output is
//! snapshotted together with the source.

use ocp::diagnostic::{Severity, line_col, render};
use std::path::Path;

struct Expected {
    severity: Severity,
    line: usize,
    text: String,
}

fn expectations(src: &str) -> Vec<Expected> {
    let mut out = Vec::new();
    for (i, line) in src.lines().enumerate() {
        for (tag, severity) in [("# error:", Severity::Error), ("# warning:", Severity::Warning)] {
            if let Some(pos) = line.find(tag) {
                out.push(Expected {
                    severity,
                    line: i + 1,
                    text: line[pos + tag.len()..].trim().to_string(),
                });
            }
        }
    }
    out
}

fn diagnose(bytes: &[u8]) -> (String, Vec<ocp::diagnostic::Diagnostic>) {
    let (src, bad) = ocp::decode(bytes);
    if let Some(d) = bad {
        return (src, vec![d]);
    }
    let diags = ocp::diagnostics(&src);
    (src, diags)
}

fn check(path: &Path) {
    let bytes = std::fs::read(path).unwrap();
    let (src, diags) = diagnose(&bytes);
    let expected = expectations(&src);
    assert!(!expected.is_empty(), "{}: no `# error:` or `# warning:` annotation", path.display());
    let mut unmatched: Vec<bool> = vec![true; diags.len()];
    for e in &expected {
        let hit = diags.iter().enumerate().find(|(i, d)| {
            unmatched[*i]
                && d.severity == e.severity
                && line_col(&src, d.span.start).0 == e.line
                && d.message.contains(&e.text)
        });
        match hit {
            Some((i, _)) => unmatched[i] = false,
            None => panic!(
                "{}:{}: expected {:?} containing {:?}; got:\n{}",
                path.display(),
                e.line,
                e.severity,
                e.text,
                render(&diags, &path.display().to_string(), &src)
            ),
        }
    }
    let extra: Vec<_> = diags.iter().zip(&unmatched).filter(|(_, u)| **u).map(|(d, _)| d.clone()).collect();
    assert!(extra.is_empty(), "{}: unexpected diagnostics:\n{}", path.display(), render(&extra, "", &src));
    let name = path.file_name().unwrap().to_string_lossy().to_string();
    let rendered = render(&diags, &format!("tests/errors/{name}"), &src);
    insta::assert_snapshot!(name.clone(), format!("----- SOURCE\n{src}\n----- DIAGNOSTICS\n{rendered}"));
}

#[test]
fn error_files() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/errors");
    let mut files: Vec<_> = std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().path()).collect();
    files.sort();
    assert!(files.len() >= 30);
    for f in files {
        check(&f);
    }
}

#[test]
fn fuzzish_inputs_never_panic() {
    // Truncations and byte flips of every example must give diagnostics, never a panic.
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples");
    for entry in std::fs::read_dir(dir).unwrap() {
        let bytes = std::fs::read(entry.unwrap().path()).unwrap();
        for cut in (0..bytes.len()).step_by(7) {
            let _ = diagnose(&bytes[..cut]);
            let mut flipped = bytes.clone();
            flipped[cut] = b"()+*^=',x9\n#"[cut % 12];
            let _ = diagnose(&flipped);
        }
    }
}

//! The architecture invariants of ARCHITECTURE.md that a scan of the source can check.

use std::path::{Path, PathBuf};

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

/// The code of a file without comments and without its `#[cfg(test)]` module (tests may do
/// IO). Line comments only: the project does not use block comments.
fn code(path: &Path) -> String {
    let text = std::fs::read_to_string(path).unwrap();
    let text = match text.find("#[cfg(test)]") {
        Some(i) => &text[..i],
        None => &text[..],
    };
    text.lines().map(|l| l.split("//").next().unwrap_or("")).collect::<Vec<_>>().join("\n")
}

fn src() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("src")
}

/// The module of the library a file belongs to (`None`: the binary's shell).
fn module(path: &Path) -> Option<String> {
    let rel = path.strip_prefix(src()).unwrap();
    let first = rel.components().next().unwrap().as_os_str().to_string_lossy().to_string();
    match first.as_str() {
        "main.rs" | "shell" => None,
        f => Some(f.trim_end_matches(".rs").to_string()),
    }
}

/// Only the shell (`main.rs`, `shell/`) does IO: the library takes text and returns values.
#[test]
fn the_library_does_no_io() {
    let mut files = Vec::new();
    rust_files(&src(), &mut files);
    let forbidden =
        ["std::fs", "println!", "eprintln!", "print!(", "eprint!(", "stdin()", "stdout()", "stderr()"];
    let mut found = Vec::new();
    for f in files.iter().filter(|f| module(f).is_some()) {
        let c = code(f);
        for word in forbidden {
            if c.contains(word) {
                found.push(format!("{}: {word}", f.strip_prefix(src()).unwrap().display()));
            }
        }
    }
    assert!(found.is_empty(), "IO in the library:\n{}", found.join("\n"));
}

/// Data flows one way: a stage imports only the stages before it. The symbolic core and the
/// collocation solver import nothing of the crate (they know nothing of the language).
#[test]
fn stages_import_only_earlier_stages() {
    const ORDER: [&str; 15] = [
        "diagnostic",
        "symbolic",
        "syntax",
        "model",
        "derive",
        "direct",
        "closed_loop",
        "tracking",
        "flatness",
        "solver",
        "numeric",
        "pipeline",
        "solve",
        "output",
        "repl",
    ];
    const SELF_CONTAINED: [&str; 2] = ["symbolic", "solver"];
    let mut files = Vec::new();
    rust_files(&src(), &mut files);
    let mut bad = Vec::new();
    for f in &files {
        let Some(m) = module(f) else { continue };
        let Some(rank) = ORDER.iter().position(|s| *s == m) else { continue };
        let c = code(f);
        for (i, _) in c.match_indices("crate::") {
            let used: String =
                c[i + 7..].chars().take_while(|ch| ch.is_alphanumeric() || *ch == '_').collect();
            let Some(used_rank) = ORDER.iter().position(|s| *s == used) else { continue };
            if used_rank > rank || (SELF_CONTAINED.contains(&m.as_str()) && used != m) {
                bad.push(format!("{}: uses crate::{used}", f.strip_prefix(src()).unwrap().display()));
            }
        }
    }
    assert!(bad.is_empty(), "imports against the pipeline:\n{}", bad.join("\n"));
}

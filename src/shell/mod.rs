//! The commands' IO: reading the problem file, rendering diagnostics, exit statuses.

pub mod plan;
pub mod repl;
pub mod simulate;
pub mod solve;

use ocp::diagnostic::{self, Diagnostic, has_errors};
use ocp::output::{self, Format};
use ocp::pipeline::{self, Compiled};
use std::io::IsTerminal;
use std::path::Path;
use std::process::ExitCode;

/// Exit statuses: a diagnostic or a failed solve is 1, a usage or IO problem 2.
pub const FAILED: u8 = 1;
pub const USAGE: u8 = 2;

pub fn report(diags: &[Diagnostic], path: &Path, src: &str) {
    use codespan_reporting::term::termcolor::{ColorChoice, StandardStream};
    let color = if std::io::stderr().is_terminal() { ColorChoice::Auto } else { ColorChoice::Never };
    let stderr = StandardStream::stderr(color);
    diagnostic::emit(diags, &path.display().to_string(), src, &mut stderr.lock());
}

/// The file's text, or the exit status after saying why there is none.
pub fn read(path: &Path) -> Result<String, ExitCode> {
    let bytes = std::fs::read(path).map_err(|e| {
        eprintln!("error: cannot read {}: {e}", path.display());
        ExitCode::from(USAGE)
    })?;
    let (src, bad_utf8) = pipeline::decode(&bytes);
    match bad_utf8 {
        Some(d) => {
            report(&[d], path, &src);
            Err(ExitCode::from(FAILED))
        }
        None => Ok(src),
    }
}

/// Reads and compiles a file, rendering the front end's diagnostics.
pub fn compiled(path: &Path) -> Result<(String, Compiled), ExitCode> {
    let src = read(path)?;
    let (compiled, diags) = pipeline::compile(&src);
    report(&diags, path, &src);
    match compiled {
        Some(c) if !has_errors(&diags) => Ok((src, c)),
        _ => Err(ExitCode::from(FAILED)),
    }
}

pub fn check(path: &Path) -> ExitCode {
    let src = match read(path) {
        Ok(s) => s,
        Err(code) => return code,
    };
    let diags = pipeline::diagnostics(&src);
    report(&diags, path, &src);
    if has_errors(&diags) {
        ExitCode::from(FAILED)
    } else {
        if diags.is_empty() {
            println!("{}: ok", path.display());
        }
        ExitCode::SUCCESS
    }
}

/// `ocp compile`: the derivation on stdout. When the indirect method cannot treat the
/// problem, the problem is still shown, with why, and the status is 1.
pub fn compile(path: &Path, format: Format) -> ExitCode {
    let (src, c) = match compiled(path) {
        Ok(x) => x,
        Err(code) => return code,
    };
    let out = output::render(&c, format);
    print!("{out}");
    if !out.ends_with('\n') {
        println!();
    }
    let why = c.derivation_diagnostics();
    report(why, path, &src);
    if has_errors(why) { ExitCode::from(FAILED) } else { ExitCode::SUCCESS }
}

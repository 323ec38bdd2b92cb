//! The `ocp` command line: a thin shell over the library; the only place that does IO.

use clap::{Parser, Subcommand, ValueEnum};
use ocp::diagnostic::{self, Diagnostic, has_errors};
use ocp::output::{self, Format};
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "ocp",
    version,
    about = "Optimal control problems: from mathematics to the optimal trajectory"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Derive the necessary conditions and the boundary value problem.
    Compile {
        file: PathBuf,
        /// Output format.
        #[arg(long, value_enum, default_value_t = Emit::Text)]
        emit: Emit,
    },
    /// Report diagnostics only.
    Check { file: PathBuf },
}

#[derive(Copy, Clone, ValueEnum)]
enum Emit {
    Text,
    Latex,
    Json,
}

fn read(path: &Path) -> Result<(String, Option<Diagnostic>), String> {
    let bytes = std::fs::read(path).map_err(|e| format!("error: cannot read {}: {e}", path.display()))?;
    Ok(ocp::decode(&bytes))
}

fn report(diags: &[Diagnostic], path: &Path, src: &str) {
    diagnostic::emit_stderr(diags, &path.display().to_string(), src, std::io::stderr().is_terminal());
}

fn run(cli: Cli) -> ExitCode {
    let (file, emit) = match &cli.command {
        Command::Compile { file, emit } => (file, Some(*emit)),
        Command::Check { file } => (file, None),
    };
    let (src, bad_utf8) = match read(file) {
        Ok(x) => x,
        Err(e) => {
            eprintln!("{e}");
            return ExitCode::from(2);
        }
    };
    if let Some(d) = bad_utf8 {
        report(&[d], file, &src);
        return ExitCode::from(1);
    }
    let (compiled, diags) = ocp::compile(&src);
    report(&diags, file, &src);
    let Some(compiled) = compiled.filter(|_| !has_errors(&diags)) else {
        return ExitCode::from(1);
    };
    if let Some(emit) = emit {
        let format = match emit {
            Emit::Text => Format::Text,
            Emit::Latex => Format::Latex,
            Emit::Json => Format::Json,
        };
        let out = output::render(&compiled, format);
        print!("{out}");
        if !out.ends_with('\n') {
            println!();
        }
    } else if diags.is_empty() {
        println!("{}: ok", file.display());
    }
    ExitCode::SUCCESS
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    // A large stack as a backstop for deeply nested input; the parser limits nesting itself.
    let worker = std::thread::Builder::new().stack_size(256 << 20).spawn(move || run(cli));
    match worker.map(|h| h.join()) {
        Ok(Ok(code)) => code,
        _ => {
            eprintln!("error: internal failure (please report this input)");
            ExitCode::from(101)
        }
    }
}

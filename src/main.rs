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
    /// An interactive session (statements, :commands, a calculator); reads a script from
    /// standard input when it is not a terminal.
    Repl { file: Option<PathBuf> },
    /// Solve the boundary value problem and report the optimal trajectory.
    Solve {
        file: PathBuf,
        /// Tolerance on the relative collocation residual (and the boundary residuals).
        #[arg(long, default_value_t = 1e-6)]
        tol: f64,
        /// Nodes of the initial uniform mesh.
        #[arg(long, default_value_t = 50)]
        nodes: usize,
        /// Largest mesh allowed.
        #[arg(long, default_value_t = 100_000)]
        max_nodes: usize,
        /// Write the trajectory (t, states, controls, costates) as CSV or JSON.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Resample the written trajectory at N uniform times (default: the final mesh).
        #[arg(long)]
        samples: Option<usize>,
        /// Plot states, controls and costates against time (.svg or .png).
        #[arg(long)]
        plot: Option<PathBuf>,
        /// Collocation order: 4 (Lobatto IIIA, as solve_bvp) or 6 (MIRK6); default 6 for
        /// --tol <= 1e-7, else 4.
        #[arg(long, value_parser = clap::value_parser!(u8).range(4..=6))]
        method: Option<u8>,
        /// Print the summary as JSON on standard output.
        #[arg(long)]
        json: bool,
        /// Print nothing on success.
        #[arg(long)]
        quiet: bool,
        /// Log every mesh pass and Newton iteration on standard error.
        #[arg(long)]
        verbose: bool,
    },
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
    if let Command::Repl { file } = &cli.command {
        return repl(file.as_deref());
    }
    let (file, emit) = match &cli.command {
        Command::Repl { .. } => return ExitCode::SUCCESS,
        Command::Compile { file, emit } => (file, Some(*emit)),
        Command::Check { file } => (file, None),
        Command::Solve { file, .. } => (file, None),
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
    if let Command::Solve {
        tol, nodes, max_nodes, out, samples, plot, method, json, quiet, verbose, ..
    } = &cli.command
    {
        let opts = ocp::solve::SolveOptions {
            tol: *tol,
            nodes: *nodes,
            max_nodes: *max_nodes,
            verbose: *verbose,
            samples: *samples,
            method: method.map(usize::from),
        };
        if opts.method.is_some_and(|m| m != 4 && m != 6) {
            eprintln!("error: --method is 4 (Lobatto IIIA) or 6 (MIRK6)");
            return ExitCode::from(2);
        }
        return solve(&compiled, &opts, out.as_deref(), plot.as_deref(), *json, *quiet);
    }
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

fn solve(
    compiled: &ocp::Compiled,
    opts: &ocp::solve::SolveOptions,
    out: Option<&Path>,
    plot: Option<&Path>,
    json: bool,
    quiet: bool,
) -> ExitCode {
    use ocp::output::solution;
    if !(opts.tol > 0.0 && opts.tol.is_finite())
        || opts.nodes < 2
        || opts.max_nodes < opts.nodes
        || opts.samples.is_some_and(|k| k < 2)
    {
        eprintln!("error: need --tol > 0, --nodes >= 2, --max-nodes >= --nodes and --samples >= 2");
        return ExitCode::from(2);
    }
    if let Some(p) = plot.filter(|p| !matches!(p.extension().and_then(|e| e.to_str()), Some("svg" | "png"))) {
        eprintln!("error: {}: --plot needs a .svg or .png file", p.display());
        return ExitCode::from(2);
    }
    let result = match &compiled.problem {
        ocp::model::Problem::Ocp(_) => ocp::solve::solve_ocp(compiled, opts),
        ocp::model::Problem::Static(_) => {
            let Some(s) = ocp::solve_static::solve_static(compiled) else {
                eprintln!("error: the necessary conditions cannot be evaluated");
                return ExitCode::from(1);
            };
            if json {
                println!("{}", serde_json::to_string_pretty(&solution::static_json(&s)).unwrap_or_default());
            } else if !quiet || s.candidates.is_empty() {
                print!("{}", solution::static_text(&s));
            }
            return if s.optimum.is_some() { ExitCode::SUCCESS } else { ExitCode::from(1) };
        }
    };
    let s = match result {
        Ok(s) => s,
        Err(e) => {
            eprintln!("error: {}", e.0);
            return ExitCode::from(1);
        }
    };
    if let Some(path) = out {
        let text = match path.extension().and_then(|e| e.to_str()) {
            Some("json") => serde_json::to_string_pretty(&solution::trajectory_json(&s)).unwrap_or_default(),
            _ => solution::trajectory_csv(&s),
        };
        if let Err(e) = std::fs::write(path, text) {
            eprintln!("error: cannot write {}: {e}", path.display());
            return ExitCode::from(2);
        }
    }
    if let Some(path) = plot
        && let Err(e) = ocp::output::plot::plot(&s, path)
    {
        eprintln!("error: cannot plot: {e}");
        return ExitCode::from(2);
    }
    let converged = s.report.status == ocp::solver::Status::Converged;
    if json {
        println!("{}", serde_json::to_string_pretty(&solution::summary_json(&s)).unwrap_or_default());
    } else if !quiet || !converged {
        print!("{}", solution::summary_text(&s));
    }
    if converged { ExitCode::SUCCESS } else { ExitCode::from(1) }
}

/// Completion of keywords, commands and the names in scope.
struct ReplHelper {
    words: Vec<String>,
}

impl rustyline::completion::Completer for ReplHelper {
    type Candidate = String;

    fn complete(
        &self,
        line: &str,
        pos: usize,
        _: &rustyline::Context<'_>,
    ) -> rustyline::Result<(usize, Vec<String>)> {
        let start =
            line[..pos].rfind(|c: char| !(c.is_alphanumeric() || c == '_' || c == ':')).map_or(0, |i| i + 1);
        let word = &line[start..pos];
        let hits = self.words.iter().filter(|w| w.starts_with(word) && !word.is_empty()).cloned().collect();
        Ok((start, hits))
    }
}

impl rustyline::hint::Hinter for ReplHelper {
    type Hint = String;
}
impl rustyline::highlight::Highlighter for ReplHelper {}
impl rustyline::validate::Validator for ReplHelper {}
impl rustyline::Helper for ReplHelper {}

fn completion_words(session: &ocp::repl::Session) -> Vec<String> {
    let mut words: Vec<String> = ocp::syntax::KEYWORDS.iter().map(|s| s.to_string()).collect();
    words.extend(ocp::repl::COMMANDS.iter().filter(|(c, _)| c.starts_with(':')).map(|(c, _)| c.to_string()));
    words
        .extend(["diff", "simplify", "expand", "subs", "sin", "cos", "exp", "log", "sqrt"].map(String::from));
    words.extend(session.names());
    words
}

fn repl(file: Option<&Path>) -> ExitCode {
    use std::io::BufRead;
    let mut session = ocp::repl::Session::new();
    if let Some(f) = file {
        let reply = session.eval(&format!(":load {}", f.display()));
        if reply.failed {
            eprintln!("{}", reply.text);
            return ExitCode::from(1);
        }
    }
    if !std::io::stdin().is_terminal() {
        // A script: no prompts, no echo; non-zero exit if any input failed.
        let mut failed = false;
        let mut pending = String::new();
        for line in std::io::stdin().lock().lines() {
            let Ok(line) = line else { break };
            pending.push_str(&line);
            if ocp::repl::is_incomplete(&pending) {
                pending.push('\n');
                continue;
            }
            let reply =
                match std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| session.eval(&pending))) {
                    Ok(r) => r,
                    Err(_) => ocp::repl::Reply {
                        text: "internal error (please report this input)".into(),
                        failed: true,
                        quit: false,
                    },
                };
            pending.clear();
            if !reply.text.is_empty() {
                println!("{}", reply.text);
            }
            failed |= reply.failed;
            if reply.quit {
                break;
            }
        }
        return if failed { ExitCode::from(1) } else { ExitCode::SUCCESS };
    }
    let Ok(mut editor) = rustyline::Editor::<ReplHelper, rustyline::history::DefaultHistory>::new() else {
        eprintln!("error: cannot open the terminal");
        return ExitCode::from(2);
    };
    let history = std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".ocp_history"));
    if let Some(h) = &history {
        let _ = editor.load_history(h);
    }
    println!("ocp {} — :help for commands, :quit to leave", env!("CARGO_PKG_VERSION"));
    loop {
        editor.set_helper(Some(ReplHelper { words: completion_words(&session) }));
        let mut input = match editor.readline("ocp> ") {
            Ok(l) => l,
            Err(_) => break,
        };
        while ocp::repl::is_incomplete(&input) {
            match editor.readline("...> ") {
                Ok(more) => {
                    input.push('\n');
                    input.push_str(&more);
                }
                Err(_) => break,
            }
        }
        let _ = editor.add_history_entry(input.as_str());
        // Nothing typed may end the session: a bug in a command is reported, not fatal.
        let reply = match std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| session.eval(&input))) {
            Ok(r) => r,
            Err(_) => ocp::repl::Reply {
                text: "internal error (please report this input)".into(),
                failed: true,
                quit: false,
            },
        };
        if !reply.text.is_empty() {
            println!("{}", reply.text);
        }
        if reply.quit {
            break;
        }
    }
    if let Some(h) = &history {
        let _ = editor.save_history(h);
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

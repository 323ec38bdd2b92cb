//! `ocp solve`: options → the library's solve → summary, files, exit status; progress on
//! the terminal.

use super::{FAILED, USAGE, compiled, report};
use ocp::output::{PlotFormat, plot, solution};
use ocp::solve::{self, OcpSolution, Solution, SolveError, SolveOptions};
use ocp::{Event, Observer};
use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

pub struct Files {
    pub out: Option<PathBuf>,
    pub plot: Option<PathBuf>,
}

#[derive(Copy, Clone)]
pub struct Show {
    pub json: bool,
    pub quiet: bool,
    pub verbose: bool,
}

/// Renders solver events: every one with `--verbose`; else a progress line that rewrites
/// itself, only on a terminal and never under `--json` or `--quiet`.
struct Progress {
    verbose: bool,
    live: bool,
    dirty: bool,
}

impl Observer for Progress {
    fn event(&mut self, e: &Event<'_>) {
        if self.verbose {
            match e {
                Event::Newton { iteration, residual, step, damping, nodes, parameters } => {
                    let q: Vec<String> = parameters.iter().map(|v| format!("{v:.6}")).collect();
                    let q =
                        if q.is_empty() { String::new() } else { format!(", parameters [{}]", q.join(", ")) };
                    eprintln!(
                        "  newton {iteration:>2}: |F| = {residual:.3e}, |step| = {step:.3e}, damping {damping}, {nodes} nodes{q}"
                    );
                }
                Event::MeshPass { pass, nodes, max_residual, bc_residual } => eprintln!(
                    "pass {pass}: {nodes} nodes, max residual {max_residual:.2e}, bc residual {bc_residual:.2e}"
                ),
                Event::Stage(s) => eprintln!("{s}"),
                Event::Nlp(it) => {
                    if it.iter == 0 && !it.restoration {
                        eprintln!("{}", ocp::output::nlp_log_header());
                    }
                    eprintln!("{}", ocp::output::nlp_log_line(it));
                }
            }
        } else if self.live {
            let line = match e {
                Event::Newton { iteration, residual, nodes, .. } => {
                    format!("newton {iteration}: |F| = {residual:.2e} on {nodes} nodes")
                }
                Event::MeshPass { pass, nodes, max_residual, .. } => {
                    format!("mesh pass {pass}: {nodes} nodes, residual {max_residual:.2e}")
                }
                Event::Stage(s) => s.to_string(),
                Event::Nlp(it) => format!(
                    "interior point {}: objective {:.6e}, infeasibility {:.1e}, dual {:.1e}",
                    it.iter, it.objective, it.inf_pr, it.inf_du
                ),
            };
            eprint!("\r\x1b[K{line}");
            let _ = std::io::stderr().flush();
            self.dirty = true;
        }
    }
}

impl Progress {
    fn clear(&mut self) {
        if self.dirty {
            eprint!("\r\x1b[K");
            self.dirty = false;
        }
    }
}

pub fn run(path: &Path, opts: &SolveOptions, files: &Files, show: Show) -> ExitCode {
    if let Some(p) = &files.plot
        && PlotFormat::from_path(&p.to_string_lossy()).is_none()
    {
        eprintln!("error: {}: --plot needs a .svg or .png file", p.display());
        return ExitCode::from(USAGE);
    }
    let (src, c) = match compiled(path) {
        Ok(x) => x,
        Err(code) => return code,
    };
    let live = std::io::stderr().is_terminal() && !show.json && !show.quiet;
    let mut progress = Progress { verbose: show.verbose, live, dirty: false };
    let result = solve::solve(&c, opts, &mut progress);
    progress.clear();
    match result {
        Ok(Solution::Static(s)) => {
            if show.json {
                println!("{}", serde_json::to_string_pretty(&solution::static_json(&s)).unwrap_or_default());
            } else if !show.quiet || s.optimum.is_none() {
                print!("{}", solution::static_text(&s));
            }
            if s.optimum.is_some() { ExitCode::SUCCESS } else { ExitCode::from(FAILED) }
        }
        Ok(Solution::Ocp(s)) => finish(&s, files, show),
        Err(SolveError::IndirectUnavailable(why)) => {
            report(&why, path, &src);
            eprintln!(
                "error: the indirect method cannot treat this problem: solve it with --method direct (or auto)"
            );
            ExitCode::from(FAILED)
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(FAILED)
        }
    }
}

fn write(path: &Path, bytes: &[u8]) -> Result<(), ExitCode> {
    std::fs::write(path, bytes).map_err(|e| {
        eprintln!("error: cannot write {}: {e}", path.display());
        ExitCode::from(USAGE)
    })
}

fn finish(s: &OcpSolution, files: &Files, show: Show) -> ExitCode {
    if let Some(path) = &files.out {
        let text = match path.extension().and_then(|e| e.to_str()) {
            Some("json") => serde_json::to_string_pretty(&solution::trajectory_json(s)).unwrap_or_default(),
            _ => solution::trajectory_csv(s),
        };
        if let Err(code) = write(path, text.as_bytes()) {
            return code;
        }
    }
    if let Some(path) = &files.plot {
        let format = PlotFormat::from_path(&path.to_string_lossy()).unwrap_or(PlotFormat::Svg);
        match plot::plot(s, format) {
            Ok(bytes) => {
                if let Err(code) = write(path, &bytes) {
                    return code;
                }
            }
            Err(e) => {
                eprintln!("error: cannot plot: {e}");
                return ExitCode::from(USAGE);
            }
        }
    }
    if show.json {
        println!("{}", serde_json::to_string_pretty(&solution::summary_json(s)).unwrap_or_default());
    } else if !show.quiet || !s.succeeded() {
        print!("{}", solution::summary_text(s));
    }
    if s.succeeded() { ExitCode::SUCCESS } else { ExitCode::from(FAILED) }
}

//! `ocp simulate`: options → the library's simulation → summary, files, exit status.

use super::{FAILED, USAGE, compiled};
use ocp::Compiled;
use ocp::output::{PlotFormat, simulation};
use ocp::solve::{SimulateOptions, simulate_with, track_with};
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

pub fn run(
    path: &Path,
    opts: &SimulateOptions,
    out: Option<&PathBuf>,
    plot: Option<&PathBuf>,
    json: bool,
) -> ExitCode {
    let format = match plot {
        Some(p) => match PlotFormat::from_path(&p.to_string_lossy()) {
            Some(f) => Some(f),
            None => {
                eprintln!("error: {}: --plot needs a .svg or .png file", p.display());
                return ExitCode::from(USAGE);
            }
        },
        None => None,
    };
    let (_, c) = match compiled(path) {
        Ok(x) => x,
        Err(code) => return code,
    };
    if matches!(c, Compiled::Static(_)) {
        eprintln!(
            "error: {}: a static problem has nothing to simulate: `ocp simulate` takes a closed-loop system (`feedback` laws) or an optimal control problem to track",
            path.display()
        );
        return ExitCode::from(FAILED);
    }
    // A bar on a terminal for many runs; nothing under --json or when piped.
    let bar = (!json && std::io::stderr().is_terminal()).then(|| {
        let b = indicatif::ProgressBar::hidden();
        b.set_style(
            indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} runs {elapsed}")
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        b
    });
    let progress = |done: usize, total: usize| {
        if let Some(b) = &bar
            && total > 1
        {
            if b.is_hidden() {
                b.set_draw_target(indicatif::ProgressDrawTarget::stderr());
            }
            b.set_length(total as u64);
            b.set_position(done as u64);
        }
    };
    let result = match &c {
        Compiled::ClosedLoop(c) => {
            if opts.track.is_some() || !opts.plant.is_empty() || opts.noise > 0.0 {
                eprintln!(
                    "error: {}: --track, --plant and --noise follow a nominal: they need an optimal control problem (a cost), and this file is a closed-loop system",
                    path.display()
                );
                return ExitCode::from(USAGE);
            }
            simulate_with(c, opts, &progress)
        }
        Compiled::Ocp(c) => track_with(c, opts, &progress),
        Compiled::Static(_) => return ExitCode::from(FAILED),
        Compiled::Flat(_) => {
            eprintln!(
                "error: {}: a flat system without a cost has no nominal to track; `ocp plan` plans its trajectory",
                path.display()
            );
            return ExitCode::from(FAILED);
        }
    };
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    let s = match result {
        Ok(s) => s,
        Err(e) => {
            eprintln!("error: {e}");
            // An option that does not fit the file is a usage error; anything else a failure.
            let code = if matches!(e, ocp::SolveError::Option(_)) { USAGE } else { FAILED };
            return ExitCode::from(code);
        }
    };
    if let Some(p) = out {
        let text = match p.extension().and_then(|e| e.to_str()) {
            Some("json") => serde_json::to_string_pretty(&simulation::runs_json(&s)).unwrap_or_default(),
            _ => simulation::runs_csv(&s),
        };
        if let Err(e) = std::fs::write(p, text) {
            eprintln!("error: cannot write {}: {e}", p.display());
            return ExitCode::from(USAGE);
        }
    }
    if let (Some(p), Some(format)) = (plot, format) {
        match ocp::output::plot::plot_simulation(&s, format) {
            Ok(bytes) => {
                if let Err(e) = std::fs::write(p, bytes) {
                    eprintln!("error: cannot write {}: {e}", p.display());
                    return ExitCode::from(USAGE);
                }
            }
            Err(e) => {
                eprintln!("error: cannot plot: {e}");
                return ExitCode::from(USAGE);
            }
        }
    }
    if json {
        println!("{}", serde_json::to_string_pretty(&simulation::summary_json(&s)).unwrap_or_default());
    } else {
        print!("{}", simulation::summary_text(&s));
    }
    if s.status.succeeded() { ExitCode::SUCCESS } else { ExitCode::from(FAILED) }
}

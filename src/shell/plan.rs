//! `ocp plan`: options → the library's planner → summary, files, exit status.

use super::{FAILED, USAGE, compiled};
use ocp::output::{PlotFormat, plan as out};
use ocp::solve::{PlanOptions, plan_compiled};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

pub fn run(
    path: &Path,
    opts: &PlanOptions,
    file: Option<&PathBuf>,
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
    let p = match plan_compiled(&c, opts) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("error: {}: {e}", path.display());
            return ExitCode::from(FAILED);
        }
    };
    if let Some(f) = file {
        let text = match f.extension().and_then(|e| e.to_str()) {
            Some("json") => serde_json::to_string_pretty(&out::trajectory_json(&p)).unwrap_or_default(),
            _ => out::trajectory_csv(&p),
        };
        if let Err(e) = std::fs::write(f, text) {
            eprintln!("error: cannot write {}: {e}", f.display());
            return ExitCode::from(USAGE);
        }
    }
    if let (Some(f), Some(format)) = (plot, format) {
        match ocp::output::plot::plot_plan(&p, format) {
            Ok(bytes) => {
                if let Err(e) = std::fs::write(f, bytes) {
                    eprintln!("error: cannot write {}: {e}", f.display());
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
        println!("{}", serde_json::to_string_pretty(&out::summary_json(&p)).unwrap_or_default());
    } else {
        print!("{}", out::summary_text(&p));
    }
    if p.succeeded() { ExitCode::SUCCESS } else { ExitCode::from(FAILED) }
}

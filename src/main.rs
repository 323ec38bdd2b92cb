//! The `ocp` command line: a thin shell over the library, and the only place that does IO
//! (files, terminal, exit status). `shell/` holds the commands that need more than a call.

mod shell;

use clap::{Parser, Subcommand, ValueEnum};
use ocp::solve::{Method, SolveOptions, parse_method, parse_order, parse_tol};
use ocp::{Order, output::Format};
use std::path::PathBuf;
use std::process::ExitCode;

#[global_allocator]
static ALLOCATOR: ocp::alloc::LargePages = ocp::alloc::LargePages;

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
    /// Solve the problem and report the optimal trajectory.
    Solve(SolveArgs),
    /// Plan a trajectory of a flat system from its flat outputs (`flat` lines): a basis,
    /// the boundary values as conditions, the cost (or smoothness) minimised over the rest.
    Plan(PlanArgs),
    /// Integrate a closed-loop system (every control given by `feedback`) from its initial
    /// conditions, and check its Lyapunov candidate.
    Simulate(SimulateArgs),
}

#[derive(clap::Args)]
struct PlanArgs {
    file: PathBuf,
    /// The basis of each flat output: poly (monomials), bezier (Bernstein) or bspline.
    #[arg(long, value_parser = ocp::numeric::basis::BasisKind::parse, default_value = "bezier")]
    basis: ocp::numeric::basis::BasisKind,
    /// Functions per flat output (default 2(q+1) + 4; B-splines 2(q+1) + 10).
    #[arg(long)]
    terms: Option<usize>,
    /// B-spline degree (default q + 1, at least 3).
    #[arg(long)]
    degree: Option<usize>,
    /// Points of the reported trajectory.
    #[arg(long, default_value_t = 201)]
    samples: usize,
    /// Write the trajectory as CSV, or JSON for a .json file.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Plot the states and controls (.svg or .png).
    #[arg(long)]
    plot: Option<PathBuf>,
    /// Print the summary as JSON on standard output.
    #[arg(long)]
    json: bool,
}

#[derive(clap::Args)]
struct SimulateArgs {
    file: PathBuf,
    /// Simulate until this time (default: the file's final time).
    #[arg(long)]
    until: Option<f64>,
    /// An initial condition, e.g. "rho=1, alpha=0.5" (states not named keep the file's
    /// values); may be repeated.
    #[arg(long, value_parser = ocp::solve::parse_assignments)]
    from: Vec<Vec<(String, f64)>>,
    /// N more initial conditions drawn uniformly from the box (see docs/language.md).
    #[arg(long, default_value_t = 0)]
    random: usize,
    /// K evenly spaced values of every state across the box (K^n runs).
    #[arg(long, default_value_t = 0)]
    grid: usize,
    /// Seed of the random initial conditions and Lyapunov samples.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Relative and absolute integration tolerances.
    #[arg(long, default_value_t = 1e-8)]
    rtol: f64,
    #[arg(long, default_value_t = 1e-10)]
    atol: f64,
    /// A run stops when every state is within this of the equilibrium.
    #[arg(long, default_value_t = 1e-6)]
    goal_tol: f64,
    /// Samples of the box for the Lyapunov check.
    #[arg(long, default_value_t = 1000)]
    lyapunov_samples: usize,
    /// Points written per run (uniform in time; 0: every integrator step).
    #[arg(long, default_value_t = 201)]
    samples: usize,
    /// Write every run's trajectory as CSV, or JSON for a .json file.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Plot the states, the x–y path of a planar vehicle and V(t) (.svg or .png).
    #[arg(long)]
    plot: Option<PathBuf>,
    /// Print the summary as JSON on standard output.
    #[arg(long)]
    json: bool,
    /// Tracking (a file with a cost): follow the nominal with TVLQR, the file's
    /// `nominal(...)` laws, or the nominal control alone.
    #[arg(long, value_parser = ocp::solve::TrackMode::parse)]
    track: Option<ocp::solve::TrackMode>,
    /// TVLQR state weights on the diagonal, e.g. "x=10, theta=10".
    #[arg(long)]
    q: Option<String>,
    /// TVLQR control weights, e.g. "u=1".
    #[arg(long)]
    r: Option<String>,
    /// TVLQR final-state weights (default: the terminal cost's, else Q).
    #[arg(long)]
    qf: Option<String>,
    /// Constants of the simulated plant that differ from the model, e.g. "m=2.6, c=0.05".
    #[arg(long)]
    plant: Option<String>,
    /// σ of a random disturbance added to every state derivative, held between breakpoints.
    #[arg(long, default_value_t = 0.0)]
    noise: f64,
    /// How long each disturbance sample is held (default: a hundredth of the horizon).
    #[arg(long)]
    noise_period: Option<f64>,
    /// Disturbance streams per start (with --noise).
    #[arg(long, default_value_t = 1)]
    runs: usize,
    /// How the nominal is solved: auto, indirect or direct.
    #[arg(long, value_parser = ocp::solve::parse_method, default_value = "auto")]
    method: ocp::Method,
}

#[derive(clap::Args)]
struct SolveArgs {
    file: PathBuf,
    /// The method: auto (indirect when it ends certified, else direct with an indirect
    /// polish), indirect (Pontryagin's conditions as a BVP, by collocation) or direct (the
    /// transcribed NLP, by interior point).
    #[arg(long, value_parser = parse_method, default_value = "auto")]
    method: Method,
    /// Tolerance on the relative collocation residual (and the boundary residuals).
    #[arg(long, value_parser = parse_tol, default_value_t = SolveOptions::DEFAULT_TOL)]
    tol: f64,
    /// Nodes of the initial uniform mesh.
    #[arg(long, default_value_t = SolveOptions::DEFAULT_NODES)]
    nodes: usize,
    /// Largest mesh allowed.
    #[arg(long, default_value_t = SolveOptions::DEFAULT_MAX_NODES)]
    max_nodes: usize,
    /// Collocation order: 4 (Lobatto IIIA, as solve_bvp) or 6 (MIRK6); default 6 for
    /// --tol <= 1e-7, else 4.
    #[arg(long, value_parser = parse_order)]
    order: Option<Order>,
    /// Newton iterations per mesh (a Jacobian for at most every 2.5 of them).
    #[arg(long, default_value_t = SolveOptions::DEFAULT_MAX_NEWTON)]
    max_newton: usize,
    /// Write the trajectory (t, states, controls, costates) as CSV, or JSON for a .json file.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Start the direct method from a previous solution's trajectory (the JSON of --out).
    #[arg(long)]
    init: Option<PathBuf>,
    /// Resample the written trajectory at N uniform times (default: the final mesh).
    #[arg(long)]
    samples: Option<usize>,
    /// Plot states, controls and costates against time (.svg or .png).
    #[arg(long)]
    plot: Option<PathBuf>,
    /// Print the summary as JSON on standard output.
    #[arg(long)]
    json: bool,
    /// Print nothing on success.
    #[arg(long)]
    quiet: bool,
    /// Log every mesh pass and Newton iteration on standard error.
    #[arg(long)]
    verbose: bool,
}

impl SolveArgs {
    fn options(&self) -> Result<SolveOptions, ocp::solve::OptionError> {
        let mut o = SolveOptions::default();
        o.set_method(self.method).set_order(self.order);
        o.set_tol(self.tol)?
            .set_max_nodes(self.max_nodes)?
            .set_nodes(self.nodes)?
            .set_samples(self.samples)?
            .set_max_newton(self.max_newton)?;
        Ok(o)
    }
}

#[derive(Copy, Clone, ValueEnum)]
enum Emit {
    Text,
    Latex,
    Json,
}

fn run(cli: Cli) -> ExitCode {
    match cli.command {
        Command::Repl { file } => shell::repl::run(file.as_deref()),
        Command::Check { file } => shell::check(&file),
        Command::Compile { file, emit } => {
            let format = match emit {
                Emit::Text => Format::Text,
                Emit::Latex => Format::Latex,
                Emit::Json => Format::Json,
            };
            shell::compile(&file, format)
        }
        Command::Simulate(args) => simulate(args),
        Command::Plan(args) => {
            if args.samples < 2 {
                eprintln!("error: --samples must be at least 2");
                return ExitCode::from(2);
            }
            let opts = ocp::solve::PlanOptions {
                basis: args.basis,
                terms: args.terms,
                degree: args.degree,
                samples: args.samples,
            };
            shell::plan::run(&args.file, &opts, args.out.as_ref(), args.plot.as_ref(), args.json)
        }
        Command::Solve(args) => {
            let mut opts = match args.options() {
                Ok(o) => o,
                Err(e) => {
                    eprintln!("error: {e}");
                    return ExitCode::from(2);
                }
            };
            if let Some(path) = &args.init {
                let text = match std::fs::read_to_string(path) {
                    Ok(t) => t,
                    Err(e) => {
                        eprintln!("error: cannot read {}: {e}", path.display());
                        return ExitCode::from(2);
                    }
                };
                match ocp::solve::Initial::from_json(&text) {
                    Ok(i) => {
                        opts.set_init(Some(i));
                    }
                    Err(e) => {
                        eprintln!("error: {}: {e}", path.display());
                        return ExitCode::from(2);
                    }
                }
            }
            let files = shell::solve::Files { out: args.out, plot: args.plot };
            let show = shell::solve::Show { json: args.json, quiet: args.quiet, verbose: args.verbose };
            shell::solve::run(&args.file, &opts, &files, show)
        }
    }
}

fn simulate(args: SimulateArgs) -> ExitCode {
    let positive = |v: f64| v.is_finite() && v > 0.0;
    if !(positive(args.rtol) && positive(args.atol) && positive(args.goal_tol))
        || args.until.is_some_and(|t| !t.is_finite())
        || args.samples == 1
    {
        eprintln!(
            "error: --rtol, --atol and --goal-tol must be positive numbers, --until finite, --samples 0 or at least 2"
        );
        return ExitCode::from(2);
    }
    let mut weights = Vec::new();
    for (name, v) in [("--q", &args.q), ("--r", &args.r), ("--qf", &args.qf), ("--plant", &args.plant)] {
        match ocp::solve::parse_assignments(v.as_deref().unwrap_or("")) {
            Ok(w) => weights.push(w),
            Err(e) => {
                eprintln!("error: {name}: {e}");
                return ExitCode::from(2);
            }
        }
    }
    let [q, r, qf, plant] = <[Vec<(String, f64)>; 4]>::try_from(weights).unwrap_or_default();
    let opts = ocp::solve::SimulateOptions {
        until: args.until,
        from: args.from,
        random: args.random,
        grid: args.grid,
        seed: args.seed,
        rtol: args.rtol,
        atol: args.atol,
        goal_tol: args.goal_tol,
        lyapunov_samples: args.lyapunov_samples,
        samples: args.samples,
        trajectories: args.out.is_some() || args.plot.is_some(),
        track: args.track,
        q,
        r,
        qf,
        plant,
        noise: args.noise,
        noise_period: args.noise_period,
        runs: args.runs,
        solve: {
            let mut so = ocp::SolveOptions::default();
            so.set_method(args.method);
            so
        },
    };
    shell::simulate::run(&args.file, &opts, args.out.as_ref(), args.plot.as_ref(), args.json)
}

fn main() -> ExitCode {
    ocp::alloc::huge_heap();
    // `ocp compile big.ocp | head` ends quietly, as command-line tools do, instead of
    // failing on the closed pipe (Rust ignores SIGPIPE by default).
    #[cfg(unix)]
    // SAFETY: restoring the default action of one signal before any thread starts.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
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

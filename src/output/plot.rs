//! `--plot`: panels of states, controls, costates and (direct solutions) path-constraint
//! multipliers with their active arcs shaded, against physical time (SVG or PNG).

use crate::solve::{OcpSolution, Simulation};
use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;

const FONT: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");
const COLORS: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
];

/// A captioned chart over `x × y` on `area`, its mesh drawn with the axes' labels.
fn chart<'a, DB: DrawingBackend>(
    area: &'a DrawingArea<DB, Shift>,
    title: &str,
    (x, y): (std::ops::Range<f64>, std::ops::Range<f64>),
    (x_desc, y_desc): (&str, &str),
) -> Result<ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>, String> {
    let mut chart = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 18))
        .margin(8)
        .x_label_area_size(28)
        .y_label_area_size(60)
        .build_cartesian_2d(x, y)
        .map_err(|e| e.to_string())?;
    chart.configure_mesh().x_desc(x_desc).y_desc(y_desc).draw().map_err(|e| e.to_string())?;
    Ok(chart)
}

fn panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    s: &OcpSolution,
    title: &str,
    cols: std::ops::Range<usize>,
    shade: &[(f64, f64, usize)],
) -> Result<(), String> {
    let tr = &s.trajectory;
    let (t0, t1) = (tr.t[0], tr.t[tr.t.len() - 1]);
    let mut lo = f64::INFINITY;
    let mut hi = f64::NEG_INFINITY;
    for row in &tr.rows {
        for &v in &row[cols.clone()] {
            if v.is_finite() {
                lo = lo.min(v);
                hi = hi.max(v);
            }
        }
    }
    if !lo.is_finite() {
        (lo, hi) = (-1.0, 1.0);
    }
    let pad = 0.05 * (hi - lo).max(1e-9);
    let mut chart = chart(area, title, (t0..t1, (lo - pad)..(hi + pad)), ("t", ""))?;
    // A touch point gets a thin band so that it shows.
    let thin = 2e-3 * (t1 - t0);
    for &(a, b, k) in shade {
        let (a, b) = if b - a < thin { (a - thin / 2.0, b + thin / 2.0) } else { (a, b) };
        let color = COLORS[k % COLORS.len()].mix(0.15).filled();
        chart
            .draw_series([Rectangle::new([(a, lo - pad), (b, hi + pad)], color)])
            .map_err(|e| e.to_string())?;
    }
    for (k, c) in cols.enumerate() {
        let color = COLORS[k % COLORS.len()];
        let points = tr.t.iter().zip(&tr.rows).map(|(&t, r)| (t, r[c]));
        chart
            .draw_series(LineSeries::new(points, color.stroke_width(2)))
            .map_err(|e| e.to_string())?
            .label(tr.names[c].clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], color.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(|e| e.to_string())
}

fn draw<DB: DrawingBackend>(root: DrawingArea<DB, Shift>, s: &OcpSolution) -> Result<(), String> {
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let tr = &s.trajectory;
    let (nx, nu, nm) = (tr.n_states, tr.n_controls, tr.n_multipliers);
    let panels: Vec<(&str, std::ops::Range<usize>)> = [
        ("states", 0..nx),
        ("controls", nx..nx + nu),
        ("costates", nx + nu..2 * nx + nu),
        ("path-constraint multipliers (active arcs shaded)", 2 * nx + nu..2 * nx + nu + nm),
    ]
    .into_iter()
    .filter(|(_, r)| !r.is_empty())
    .collect();
    let areas = root.split_evenly((panels.len(), 1));
    let arcs: Vec<(f64, f64, usize)> = s
        .constraints
        .iter()
        .enumerate()
        .flat_map(|(k, c)| c.arcs.iter().map(move |a| (a.from, a.to, k)))
        .collect();
    for (area, (title, cols)) in areas.iter().zip(panels) {
        let shade = if cols.start >= 2 * nx + nu { arcs.as_slice() } else { &[] };
        panel(area, s, title, cols, shade)?;
    }
    root.present().map_err(|e| e.to_string())
}

/// The ranges of the finite points, each widened by 5% (a unit box when there are none).
fn padded(pts: &mut dyn Iterator<Item = (f64, f64)>) -> (std::ops::Range<f64>, std::ops::Range<f64>) {
    let (mut x0, mut x1, mut y0, mut y1) =
        (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    for (x, y) in pts {
        if x.is_finite() && y.is_finite() {
            (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(y), y1.max(y));
        }
    }
    if !x0.is_finite() {
        (x0, x1, y0, y1) = (0.0, 1.0, -1.0, 1.0);
    }
    let px = 0.05 * (x1 - x0).max(1e-9);
    let py = 0.05 * (y1 - y0).max(1e-9);
    ((x0 - px)..(x1 + px), (y0 - py)..(y1 + py))
}

/// The image formats of `--plot`.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub enum PlotFormat {
    Svg,
    Png,
}

impl PlotFormat {
    /// The format a file name asks for by its extension.
    pub fn from_path(path: &str) -> Option<Self> {
        match std::path::Path::new(path).extension().and_then(|e| e.to_str()) {
            Some("svg") => Some(PlotFormat::Svg),
            Some("png") => Some(PlotFormat::Png),
            _ => None,
        }
    }
}

const WIDTH: u32 = 900;
const HEIGHT: u32 = 900;

/// The plot as the bytes of an SVG or PNG file.
pub fn plot(s: &OcpSolution, format: PlotFormat) -> Result<Vec<u8>, String> {
    if s.trajectory.t.len() < 2 {
        return Err("the solution has fewer than two points to plot".into());
    }
    render(format, |a| draw(a, s), |a| draw(a, s))
}

/// A simulation: the states of every run against time, the x–y path of a planar vehicle
/// (states `x`, `y`; or `rho`, `delta` read as x = −ρ cos δ, y = −ρ sin δ), and V(t).
pub fn plot_simulation(s: &Simulation, format: PlotFormat) -> Result<Vec<u8>, String> {
    if !s.runs.iter().any(|r| r.t.len() >= 2) {
        return Err("no run has two points to plot".into());
    }
    if let Some(t) = &s.tracking {
        return render(format, |a| draw_tracking(a, s, t), |a| draw_tracking(a, s, t));
    }
    render(format, |a| draw_simulation(a, s), |a| draw_simulation(a, s))
}

/// Tracking: a panel per state and per control, each with the nominal (black), the tracked
/// runs (blue) and their open loops (red).
fn draw_tracking<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    s: &Simulation,
    t: &crate::solve::TrackingSummary,
) -> Result<(), String> {
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let names: Vec<&String> = s.state_names.iter().chain(&s.control_names).collect();
    let cols = names.len();
    let areas = root.split_evenly((cols.div_ceil(2), 2));
    let runs: Vec<&crate::solve::Run> = s.runs.iter().filter(|r| r.t.len() >= 2).take(PLOTTED_RUNS).collect();
    let width = if runs.len() > 8 { 1 } else { 2 };
    let (tracked_colour, open_colour) = (COLORS[0], COLORS[3]);
    let nominal = (&t.nominal.t, &t.nominal.rows);
    for (j, area) in areas.iter().enumerate().take(cols) {
        let series = |tt: &[f64], rows: &[Vec<f64>]| -> Vec<(f64, f64)> {
            tt.iter().zip(rows).map(|(&t, r)| (t, r[j])).filter(|p| p.1.is_finite()).collect()
        };
        let nom = series(nominal.0, nominal.1);
        let tracked: Vec<Vec<(f64, f64)>> = runs.iter().map(|r| series(&r.t, &r.rows)).collect();
        let open: Vec<Vec<(f64, f64)>> =
            runs.iter().filter_map(|r| r.open_loop.as_ref()).map(|o| series(&o.t, &o.rows)).collect();
        let all = nom.iter().chain(tracked.iter().flatten()).chain(open.iter().flatten());
        let (mut x0, mut x1, mut y0, mut y1) =
            (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
        for &(x, y) in all {
            (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(y), y1.max(y));
        }
        if !x0.is_finite() {
            (x0, x1, y0, y1) = (0.0, 1.0, -1.0, 1.0);
        }
        let py = 0.05 * (y1 - y0).max(1e-9);
        let mut chart = chart(area, names[j], (x0..x1.max(x0 + 1e-9), (y0 - py)..(y1 + py)), ("t", ""))?;
        for (k, line) in open.iter().enumerate() {
            let drawn = chart
                .draw_series(LineSeries::new(line.iter().copied(), open_colour.stroke_width(width)))
                .map_err(|e| e.to_string())?;
            if k == 0 {
                drawn.label("open loop").legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 16, y)], open_colour.stroke_width(2))
                });
            }
        }
        for (k, line) in tracked.iter().enumerate() {
            let drawn = chart
                .draw_series(LineSeries::new(line.iter().copied(), tracked_colour.stroke_width(width)))
                .map_err(|e| e.to_string())?;
            if k == 0 {
                drawn.label(t.mode.name()).legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 16, y)], tracked_colour.stroke_width(2))
                });
            }
        }
        chart
            .draw_series(LineSeries::new(nom.iter().copied(), BLACK.stroke_width(1)))
            .map_err(|e| e.to_string())?
            .label("nominal")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], BLACK.stroke_width(1)));
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(|e| e.to_string())?;
    }
    root.present().map_err(|e| e.to_string())
}

/// Up to this many runs are drawn (each in its own colour, thin).
const PLOTTED_RUNS: usize = 50;

fn draw_simulation<DB: DrawingBackend>(root: DrawingArea<DB, Shift>, s: &Simulation) -> Result<(), String> {
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let n = s.state_names.len();
    let position = |name: &str| s.state_names.iter().position(|x| x == name);
    let path: Option<(usize, usize, bool)> =
        match (position("x"), position("y"), position("rho"), position("delta")) {
            (Some(x), Some(y), _, _) => Some((x, y, false)),
            (_, _, Some(r), Some(d)) => Some((r, d, true)),
            _ => None,
        };
    let has_v = s.lyapunov.is_some();
    let panels = 1 + usize::from(path.is_some()) + usize::from(has_v);
    let areas = root.split_evenly((panels, 1));
    let runs: Vec<&crate::solve::Run> = s.runs.iter().filter(|r| r.t.len() >= 2).take(PLOTTED_RUNS).collect();
    let style = |k: usize| COLORS[k % COLORS.len()].stroke_width(if runs.len() > 8 { 1 } else { 2 });
    let bounds = padded;
    // States against time: every state of every run (a colour per state).
    {
        let (xr, yr) = bounds(&mut runs.iter().flat_map(|r| {
            r.t.iter().zip(&r.rows).flat_map(|(&t, row)| row[..n].iter().map(move |&v| (t, v)))
        }));
        let mut chart = chart(&areas[0], "states", (xr, yr), ("t", ""))?;
        for i in 0..n {
            for (k, r) in runs.iter().enumerate() {
                let series = chart
                    .draw_series(LineSeries::new(
                        r.t.iter().zip(&r.rows).map(|(&t, row)| (t, row[i])),
                        style(i),
                    ))
                    .map_err(|e| e.to_string())?;
                if k == 0 {
                    let c = COLORS[i % COLORS.len()];
                    series
                        .label(s.state_names[i].clone())
                        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], c.stroke_width(2)));
                }
            }
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(|e| e.to_string())?;
    }
    let mut next = 1;
    if let Some((a, b, polar)) = path {
        let xy = |row: &[f64]| {
            if polar { (-row[a] * row[b].cos(), -row[a] * row[b].sin()) } else { (row[a], row[b]) }
        };
        let (xr, yr) = bounds(&mut runs.iter().flat_map(|r| r.rows.iter().map(|row| xy(row))));
        let title = if polar { "path (x = -rho cos delta, y = -rho sin delta)" } else { "path" };
        let mut chart = chart(&areas[next], title, (xr, yr), ("x", "y"))?;
        for (k, r) in runs.iter().enumerate() {
            chart
                .draw_series(LineSeries::new(r.rows.iter().map(|row| xy(row)), style(k)))
                .map_err(|e| e.to_string())?;
        }
        next += 1;
    }
    if has_v {
        let (xr, yr) = bounds(
            &mut runs.iter().flat_map(|r| r.t.iter().zip(&r.rows).map(|(&t, row)| (t, row[row.len() - 1]))),
        );
        let mut chart = chart(&areas[next], "Lyapunov candidate V(t)", (xr, yr), ("t", ""))?;
        for (k, r) in runs.iter().enumerate() {
            chart
                .draw_series(LineSeries::new(
                    r.t.iter().zip(&r.rows).map(|(&t, row)| (t, row[row.len() - 1])),
                    style(k),
                ))
                .map_err(|e| e.to_string())?;
        }
    }
    root.present().map_err(|e| e.to_string())
}

/// Renders `draw` on an SVG or a PNG canvas (two closures: the backends differ in type).
fn render(
    format: PlotFormat,
    svg_draw: impl FnOnce(DrawingArea<SVGBackend<'_>, Shift>) -> Result<(), String>,
    png_draw: impl FnOnce(DrawingArea<BitMapBackend<'_>, Shift>) -> Result<(), String>,
) -> Result<Vec<u8>, String> {
    // Registering twice fails harmlessly.
    let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    match format {
        PlotFormat::Svg => {
            let mut svg = String::new();
            svg_draw(SVGBackend::with_string(&mut svg, (WIDTH, HEIGHT)).into_drawing_area())?;
            Ok(svg.into_bytes())
        }
        PlotFormat::Png => {
            let mut rgb = vec![0u8; (WIDTH * HEIGHT * 3) as usize];
            png_draw(BitMapBackend::with_buffer(&mut rgb, (WIDTH, HEIGHT)).into_drawing_area())?;
            let mut out = Vec::new();
            let mut encoder = png::Encoder::new(&mut out, WIDTH, HEIGHT);
            encoder.set_color(png::ColorType::Rgb);
            encoder.set_depth(png::BitDepth::Eight);
            let mut writer = encoder.write_header().map_err(|e| e.to_string())?;
            writer.write_image_data(&rgb).map_err(|e| e.to_string())?;
            writer.finish().map_err(|e| e.to_string())?;
            Ok(out)
        }
    }
}

/// A flatness plan: the x–y path when the states include `x` and `y`, then the states and
/// the controls against time.
pub fn plot_plan(p: &crate::solve::Plan, format: PlotFormat) -> Result<Vec<u8>, String> {
    if p.t.len() < 2 {
        return Err("the plan has fewer than two points to plot".into());
    }
    render(format, |a| draw_plan(a, p), |a| draw_plan(a, p))
}

fn draw_plan<DB: DrawingBackend>(root: DrawingArea<DB, Shift>, p: &crate::solve::Plan) -> Result<(), String> {
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let n = p.state_names.len();
    let xy = (p.state_names.iter().position(|s| s == "x"), p.state_names.iter().position(|s| s == "y"));
    let panels: Vec<(String, Vec<usize>)> = vec![
        ("states".into(), (0..n).collect()),
        ("controls".into(), (n..n + p.control_names.len()).collect()),
    ];
    let rows = if xy.0.is_some() && xy.1.is_some() { 3 } else { 2 };
    let areas = root.split_evenly((rows, 1));
    let mut next = 0;
    if let (Some(ix), Some(iy)) = xy {
        let pts: Vec<(f64, f64)> =
            p.rows.iter().map(|r| (r[ix], r[iy])).filter(|q| q.0.is_finite() && q.1.is_finite()).collect();
        let (xr, yr) = padded(&mut pts.iter().copied());
        let mut chart = chart(&areas[0], "path", (xr, yr), ("x", "y"))?;
        chart.draw_series(LineSeries::new(pts, COLORS[0].stroke_width(2))).map_err(|e| e.to_string())?;
        next = 1;
    }
    let names: Vec<&String> = p.state_names.iter().chain(&p.control_names).collect();
    for (k, (title, cols)) in panels.iter().enumerate() {
        let (xr, yr) =
            padded(&mut p.t.iter().zip(&p.rows).flat_map(|(&t, r)| cols.iter().map(move |&c| (t, r[c]))));
        let mut chart = chart(&areas[next + k], title, (xr, yr), ("t", ""))?;
        for (i, &c) in cols.iter().enumerate() {
            let colour = COLORS[i % COLORS.len()];
            let pts: Vec<(f64, f64)> =
                p.t.iter().zip(&p.rows).map(|(&t, r)| (t, r[c])).filter(|q| q.1.is_finite()).collect();
            chart
                .draw_series(LineSeries::new(pts, colour.stroke_width(2)))
                .map_err(|e| e.to_string())?
                .label(names[c].as_str())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], colour.stroke_width(2)));
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(|e| e.to_string())?;
    }
    root.present().map_err(|e| e.to_string())
}

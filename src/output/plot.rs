//! `--plot`: panels of states, controls, costates and (direct solutions) path-constraint
//! multipliers with their active arcs shaded, against physical time (SVG or PNG).

use crate::solve::OcpSolution;
use plotters::coord::Shift;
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
    let mut chart = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 18))
        .margin(8)
        .x_label_area_size(28)
        .y_label_area_size(60)
        .build_cartesian_2d(t0..t1, (lo - pad)..(hi + pad))
        .map_err(|e| e.to_string())?;
    chart.configure_mesh().x_desc("t").draw().map_err(|e| e.to_string())?;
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
    // Registering twice fails harmlessly.
    let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    match format {
        PlotFormat::Svg => {
            let mut svg = String::new();
            draw(SVGBackend::with_string(&mut svg, (WIDTH, HEIGHT)).into_drawing_area(), s)?;
            Ok(svg.into_bytes())
        }
        PlotFormat::Png => {
            let mut rgb = vec![0u8; (WIDTH * HEIGHT * 3) as usize];
            draw(BitMapBackend::with_buffer(&mut rgb, (WIDTH, HEIGHT)).into_drawing_area(), s)?;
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

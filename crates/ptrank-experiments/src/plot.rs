//! Figures: grid-world reward maps with demonstrations drawn on top.

use std::path::Path;

use anyhow::{Context, Result, anyhow};
use plotters::prelude::*;
use plotters::style::FontStyle;

static FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

fn ensure_font() {
    // Registering twice is harmless; the embedded font means no fontconfig is needed.
    let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
}

/// One panel: a reward per cell (`values[x * size + y]`) and paths of cells.
pub struct Panel<'a> {
    /// Title above the panel.
    pub title: String,
    /// Reward per cell.
    pub values: &'a [f64],
}

/// Draws panels side by side for a `size × size` grid, with `paths` in red and `goal` marked.
pub fn grid_panels(
    path: &Path,
    size: usize,
    panels: &[Panel<'_>],
    paths: &[Vec<(usize, usize)>],
    goal: (usize, usize),
) -> Result<()> {
    write_png(path, |tmp| draw(tmp, size, panels, paths, goal))
}

/// Draws into a temporary file beside `path`, then renames it over `path` (no half-written
/// figure is ever left behind).
pub(crate) fn write_png(path: &Path, draw: impl FnOnce(&Path) -> Result<()>) -> Result<()> {
    ensure_font();
    let dir = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    let tmp = dir.join(format!(".{}.tmp.png", path.file_name().and_then(|n| n.to_str()).unwrap_or("figure")));
    if let Err(e) = draw(&tmp) {
        let _ = std::fs::remove_file(&tmp);
        return Err(e);
    }
    std::fs::rename(&tmp, path).with_context(|| format!("{}: cannot write figure", path.display()))
}

fn draw(
    file: &Path,
    size: usize,
    panels: &[Panel<'_>],
    paths: &[Vec<(usize, usize)>],
    goal: (usize, usize),
) -> Result<()> {
    let (w, h) = (420 * panels.len() as u32, 460);
    let root = BitMapBackend::new(file, (w, h)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow!("drawing failed: {e}"))?;
    let areas = root.split_evenly((1, panels.len()));
    for (area, panel) in areas.iter().zip(panels) {
        let lo = panel.values.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = panel.values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let span = if hi > lo { hi - lo } else { 1.0 };
        let mut chart = ChartBuilder::on(area)
            .caption(&panel.title, ("sans-serif", 20))
            .margin(12)
            .x_label_area_size(28)
            .y_label_area_size(28)
            .build_cartesian_2d(-0.5f64..size as f64 - 0.5, -0.5f64..size as f64 - 0.5)
            .map_err(|e| anyhow!("drawing failed: {e}"))?;
        chart
            .configure_mesh()
            .disable_mesh()
            .x_label_formatter(&|v| format!("{v:.0}"))
            .y_label_formatter(&|v| format!("{v:.0}"))
            .label_style(("sans-serif", 12))
            .draw()
            .map_err(|e| anyhow!("drawing failed: {e}"))?;
        chart
            .draw_series((0..size).flat_map(|x| (0..size).map(move |y| (x, y))).map(|(x, y)| {
                let v = (panel.values[x * size + y] - lo) / span;
                let c = ViridisRGB::get_color(v);
                Rectangle::new([(x as f64 - 0.5, y as f64 - 0.5), (x as f64 + 0.5, y as f64 + 0.5)], c.filled())
            }))
            .map_err(|e| anyhow!("drawing failed: {e}"))?;
        for p in paths {
            chart
                .draw_series(LineSeries::new(p.iter().map(|&(x, y)| (x as f64, y as f64)), RED.stroke_width(2)))
                .map_err(|e| anyhow!("drawing failed: {e}"))?;
            if let Some(&(x, y)) = p.first() {
                chart
                    .draw_series(std::iter::once(Circle::new((x as f64, y as f64), 4, RED.filled())))
                    .map_err(|e| anyhow!("drawing failed: {e}"))?;
            }
        }
        chart
            .draw_series(std::iter::once(Cross::new((goal.0 as f64, goal.1 as f64), 7, WHITE.stroke_width(3))))
            .map_err(|e| anyhow!("drawing failed: {e}"))?;
    }
    root.present().map_err(|e| anyhow!("{}: cannot write figure: {e}", file.display()))?;
    Ok(())
}

/// One line of a [`line_plot`]: a name and `(x, y)` points.
pub struct Series {
    /// Legend entry.
    pub name: String,
    /// Points, in x order.
    pub points: Vec<(f64, f64)>,
}

/// Draws lines with markers and a legend (written atomically, like [`grid_panels`]).
pub fn line_plot(path: &Path, title: &str, x_label: &str, y_label: &str, series: &[Series]) -> Result<()> {
    write_png(path, |tmp| draw_lines(tmp, title, x_label, y_label, series))
}

fn draw_lines(file: &Path, title: &str, x_label: &str, y_label: &str, series: &[Series]) -> Result<()> {
    let pts = || series.iter().flat_map(|s| s.points.iter());
    let (x0, x1) = pts().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(p.0), b.max(p.0)));
    let (y0, y1) = pts().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(p.1), b.max(p.1)));
    if !(x0.is_finite() && y0.is_finite()) {
        return Err(anyhow!("nothing to plot"));
    }
    let pad = |a: f64, b: f64| if b > a { 0.05 * (b - a) } else { 0.5 };
    let (px, py) = (pad(x0, x1), pad(y0, y1));
    let root = BitMapBackend::new(file, (720, 480)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow!("drawing failed: {e}"))?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 20))
        .margin(14)
        .x_label_area_size(40)
        .y_label_area_size(50)
        .build_cartesian_2d(x0 - px..x1 + px, y0 - py..y1 + py)
        .map_err(|e| anyhow!("drawing failed: {e}"))?;
    chart
        .configure_mesh()
        .x_desc(x_label)
        .y_desc(y_label)
        .label_style(("sans-serif", 13))
        .draw()
        .map_err(|e| anyhow!("drawing failed: {e}"))?;
    for (k, s) in series.iter().enumerate() {
        let color = Palette99::pick(k).to_rgba();
        chart
            .draw_series(LineSeries::new(s.points.iter().copied(), color.stroke_width(2)))
            .map_err(|e| anyhow!("drawing failed: {e}"))?
            .label(s.name.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2)));
        chart
            .draw_series(s.points.iter().map(|&p| Circle::new(p, 3, color.filled())))
            .map_err(|e| anyhow!("drawing failed: {e}"))?;
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font(("sans-serif", 13))
        .draw()
        .map_err(|e| anyhow!("drawing failed: {e}"))?;
    root.present().map_err(|e| anyhow!("{}: cannot write figure: {e}", file.display()))?;
    Ok(())
}

//! Line plots for `gpurad validate` (the seed paper's figures 10-13 and the convergence
//! plot), drawn with `plotters` into an SVG string and an RGB buffer that `image` encodes as
//! PNG. Text needs a font: a TrueType file is looked for at run time in the usual Debian
//! places ([`FONT_PATHS`]); without one the plots are drawn without any text (a warning says
//! so) and the CSV files next to them carry the numbers.

use crate::{Error, Result};
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// Where a sans-serif TrueType font is looked for (Debian's fonts-dejavu-core and
/// fonts-liberation), in order. `GPURAD_FONT` names another file.
pub const FONT_PATHS: &[&str] = &[
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
    "/usr/share/fonts/truetype/freefont/FreeSans.ttf",
];

/// The font family name the plots ask for (registered under this name).
const FAMILY: &str = "sans-serif";

/// Registers a font once per process; `Some(path)` of the font when one was found.
pub fn font() -> Option<&'static Path> {
    static FONT: OnceLock<Option<PathBuf>> = OnceLock::new();
    FONT.get_or_init(|| {
        let mut candidates: Vec<PathBuf> = Vec::new();
        if let Some(p) = std::env::var_os("GPURAD_FONT") {
            candidates.push(PathBuf::from(p));
        }
        candidates.extend(FONT_PATHS.iter().map(PathBuf::from));
        for p in candidates {
            let Ok(bytes) = std::fs::read(&p) else {
                continue;
            };
            // The font lives as long as the process (plotters keeps a `&'static` to it).
            let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
            if plotters::style::register_font(FAMILY, FontStyle::Normal, bytes).is_ok() {
                log::debug!("plots: font {}", p.display());
                return Some(p);
            }
        }
        log::warn!(
            "no TrueType font found (looked for {} and $GPURAD_FONT): the plots are drawn \
             without text; the CSV files hold the numbers",
            FONT_PATHS.join(", ")
        );
        None
    })
    .as_deref()
}

/// Line style of a series.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Style {
    Solid,
    Dashed,
    /// Markers joined by a thin line (sparse data such as a convergence study).
    Markers,
    /// Markers only (scatter plots).
    Points,
}

/// One curve.
#[derive(Debug, Clone)]
pub struct Series {
    pub label: String,
    pub points: Vec<(f64, f64)>,
    pub color: (u8, u8, u8),
    pub style: Style,
    pub width: u32,
}

impl Series {
    pub fn new(label: &str, points: Vec<(f64, f64)>, color: (u8, u8, u8), style: Style) -> Series {
        Series {
            label: label.to_string(),
            points,
            color,
            style,
            width: 2,
        }
    }
}

/// One chart of a figure.
#[derive(Debug, Clone, Default)]
pub struct Panel {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub series: Vec<Series>,
    /// Both axes logarithmic (base 10); points with a non-positive coordinate are left out.
    pub log_log: bool,
    /// Fixed x range (default: the data's).
    pub x_range: Option<(f64, f64)>,
}

/// Panels side by side.
#[derive(Debug, Clone, Default)]
pub struct Figure {
    pub panels: Vec<Panel>,
    pub width: u32,
    pub height: u32,
}

/// Colours used by the figures (the paper's: red for the meridian, black for the averages).
pub const BLACK: (u8, u8, u8) = (0, 0, 0);
pub const RED: (u8, u8, u8) = (200, 30, 30);
pub const BLUE: (u8, u8, u8) = (30, 80, 200);
pub const GREEN: (u8, u8, u8) = (20, 140, 60);
pub const GREY: (u8, u8, u8) = (130, 130, 130);
pub const ORANGE: (u8, u8, u8) = (230, 130, 0);
pub const PURPLE: (u8, u8, u8) = (130, 50, 170);

fn plot_err(path: &Path, e: impl std::fmt::Display) -> Error {
    Error::Output {
        path: path.to_path_buf(),
        message: format!("plot: {e}"),
    }
}

/// Write `fig` as SVG to `svg` and PNG to `png` (both atomically).
pub fn write(fig: &Figure, png: &Path, svg: &Path) -> Result<()> {
    let text = font().is_some();
    let (w, h) = (fig.width.max(64), fig.height.max(64));
    let mut s = String::new();
    {
        let root = SVGBackend::with_string(&mut s, (w, h)).into_drawing_area();
        draw(fig, &root, text).map_err(|e| plot_err(svg, e))?;
        root.present().map_err(|e| plot_err(svg, e))?;
    }
    crate::output::write_atomic(svg, s.as_bytes())?;
    let mut rgb = vec![255u8; w as usize * h as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, (w, h)).into_drawing_area();
        draw(fig, &root, text).map_err(|e| plot_err(png, e))?;
        root.present().map_err(|e| plot_err(png, e))?;
    }
    crate::output::write_rgb8_png(png, w, h, rgb)
}

type DrawResult<DB> =
    std::result::Result<(), DrawingAreaErrorKind<<DB as DrawingBackend>::ErrorType>>;

fn draw<DB: DrawingBackend>(
    fig: &Figure,
    root: &DrawingArea<DB, Shift>,
    text: bool,
) -> DrawResult<DB> {
    root.fill(&WHITE)?;
    let n = fig.panels.len().max(1);
    let areas = root.split_evenly((1, n));
    for (panel, area) in fig.panels.iter().zip(areas.iter()) {
        draw_panel(panel, area, text)?;
    }
    Ok(())
}

/// The data bounds of a panel, in plot coordinates (log10 for log-log panels).
fn bounds(p: &Panel) -> ((f64, f64), (f64, f64)) {
    let pts = p
        .series
        .iter()
        .flat_map(|s| s.points.iter())
        .filter_map(|&(x, y)| map(p, x, y));
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for (x, y) in pts {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    if let Some((a, b)) = p.x_range {
        (x0, x1) = if p.log_log {
            (a.log10(), b.log10())
        } else {
            (a, b)
        };
    }
    if x0 > x1 {
        (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
    }
    if x1 - x0 < 1e-12 {
        x1 = x0 + 1.0;
    }
    if !p.log_log {
        y0 = y0.min(0.0);
    }
    let pad = ((y1 - y0) * 0.05).max(1e-9);
    let (y0, y1) = if p.log_log {
        (y0 - 0.1, y1 + 0.1)
    } else {
        (y0, y1 + pad)
    };
    let xpad = if p.log_log { 0.05 * (x1 - x0) } else { 0.0 };
    ((x0 - xpad, x1 + xpad), (y0, y1))
}

/// A data point in plot coordinates; None where a log axis cannot show it or it is not finite.
fn map(p: &Panel, x: f64, y: f64) -> Option<(f64, f64)> {
    if !x.is_finite() || !y.is_finite() {
        return None;
    }
    if p.log_log {
        (x > 0.0 && y > 0.0).then(|| (x.log10(), y.log10()))
    } else {
        Some((x, y))
    }
}

/// Runs of consecutive plottable points (a gap in the data breaks the line).
fn runs(p: &Panel, s: &Series) -> Vec<Vec<(f64, f64)>> {
    let mut out: Vec<Vec<(f64, f64)>> = vec![Vec::new()];
    for &(x, y) in &s.points {
        match map(p, x, y) {
            Some(q) => out.last_mut().map_or((), |r| r.push(q)),
            None => out.push(Vec::new()),
        }
    }
    out.retain(|r| !r.is_empty());
    out
}

fn draw_panel<DB: DrawingBackend>(
    p: &Panel,
    area: &DrawingArea<DB, Shift>,
    text: bool,
) -> DrawResult<DB> {
    let ((x0, x1), (y0, y1)) = bounds(p);
    let mut builder = ChartBuilder::on(area);
    builder.margin(12);
    if text {
        builder
            .caption(&p.title, (FAMILY, 18))
            .x_label_area_size(40)
            .y_label_area_size(62);
    }
    let mut chart = builder.build_cartesian_2d(x0..x1, y0..y1)?;
    if text {
        let log = p.log_log;
        let fmt = move |v: &f64| {
            if log {
                let e = 10f64.powf(*v);
                if e >= 10.0 {
                    format!("{e:.0}")
                } else if e >= 0.0999 {
                    format!("{e:.2}")
                } else {
                    format!("{e:.1e}")
                }
            } else {
                format!("{v:.3}")
                    .trim_end_matches('0')
                    .trim_end_matches('.')
                    .to_string()
            }
        };
        chart
            .configure_mesh()
            .x_desc(p.x_label.as_str())
            .y_desc(p.y_label.as_str())
            .x_label_formatter(&fmt)
            .y_label_formatter(&fmt)
            .label_style((FAMILY, 13))
            .light_line_style(RGBColor(235, 235, 235))
            .draw()?;
    } else {
        // Without a font: the frame and grid only (no labels to measure).
        chart
            .configure_mesh()
            .x_labels(0)
            .y_labels(0)
            .light_line_style(RGBColor(235, 235, 235))
            .draw()?;
    }
    for s in &p.series {
        let c = RGBColor(s.color.0, s.color.1, s.color.2);
        let style = c.stroke_width(s.width);
        let mut first = true;
        for run in runs(p, s) {
            let anno = match s.style {
                Style::Solid => chart.draw_series(LineSeries::new(run.clone(), style))?,
                Style::Dashed => {
                    chart.draw_series(DashedLineSeries::new(run.clone(), 8, 5, style))?
                }
                Style::Markers => {
                    chart.draw_series(LineSeries::new(run.clone(), c.stroke_width(1)))?;
                    chart.draw_series(run.iter().map(|&q| Circle::new(q, 4, c.filled())))?
                }
                Style::Points => {
                    let r = s.width.max(1);
                    chart.draw_series(run.iter().map(|&q| Circle::new(q, r, c.filled())))?
                }
            };
            if first && text && !s.label.is_empty() {
                anno.label(s.label.as_str()).legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2))
                });
                first = false;
            }
        }
    }
    if text && p.series.iter().any(|s| !s.label.is_empty()) {
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.85))
            .border_style(RGBColor(180, 180, 180))
            .label_font((FAMILY, 13))
            .draw()?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn figure(log_log: bool) -> Figure {
        let pts: Vec<(f64, f64)> = (1..50).map(|i| (i as f64, (i as f64).sqrt())).collect();
        let mut gap = pts.clone();
        gap[10].1 = f64::NAN;
        Figure {
            panels: vec![Panel {
                title: "t".into(),
                x_label: "x".into(),
                y_label: "y".into(),
                series: vec![
                    Series::new("a", pts, RED, Style::Solid),
                    Series::new("b", gap, BLACK, Style::Dashed),
                ],
                log_log,
                x_range: None,
            }],
            width: 300,
            height: 200,
        }
    }

    #[test]
    fn draws_with_and_without_text() {
        let _ = font();
        for text in [false, font().is_some()] {
            for log in [false, true] {
                let fig = figure(log);
                let mut s = String::new();
                {
                    let root = SVGBackend::with_string(&mut s, (300, 200)).into_drawing_area();
                    draw(&fig, &root, text).unwrap();
                    root.present().unwrap();
                }
                assert!(s.contains("<svg"), "no svg");
                let mut rgb = vec![0u8; 300 * 200 * 3];
                {
                    let root = BitMapBackend::with_buffer(&mut rgb, (300, 200)).into_drawing_area();
                    draw(&fig, &root, text).unwrap();
                    root.present().unwrap();
                }
                // Some red was drawn.
                assert!(rgb.chunks(3).any(|p| p[0] > 150 && p[1] < 80 && p[2] < 80));
            }
        }
    }

    #[test]
    fn gaps_split_lines_and_log_drops_nonpositive() {
        let mut fig = figure(true);
        fig.panels[0].series[0].points[3].1 = 0.0;
        let r = runs(&fig.panels[0], &fig.panels[0].series[1]);
        assert_eq!(r.len(), 2);
        let r = runs(&fig.panels[0], &fig.panels[0].series[0]);
        assert_eq!(r.len(), 2);
    }
}

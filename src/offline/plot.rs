//! SVG figures for the reports (plotters, SVG backend, a bundled font so that no system font
//! library is needed): line panels, grouped bars, and a confusion-matrix heat map.

use std::path::Path;
use std::sync::Once;

use plotters::prelude::*;

/// Why a figure could not be drawn.
#[derive(Debug, thiserror::Error)]
#[error("cannot draw {path}: {message}")]
pub(crate) struct PlotError {
    path: String,
    message: String,
}

static FONT: Once = Once::new();
static FONT_BYTES: &[u8] = include_bytes!("../../assets/fonts/jointwatch-sans.ttf");

fn register_font() {
    FONT.call_once(|| {
        // The bundled font is known to parse; a failure here would only lose text.
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT_BYTES);
    });
}

/// The index of a tick that sits on a whole number (category axes), if it does.
fn at_integer(x: f64) -> Option<usize> {
    let r = x.round();
    ((x - r).abs() < 1e-6 && r >= 0.0).then_some(r as usize)
}

fn err(path: &Path, e: impl std::fmt::Display) -> PlotError {
    PlotError {
        path: path.display().to_string(),
        message: e.to_string(),
    }
}

/// Six distinguishable colours, one per joint.
pub(crate) const JOINT_COLORS: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
];

/// One panel of line series.
pub(crate) struct Panel {
    /// Panel title.
    pub(crate) title: String,
    /// Named series of (x, y) points.
    pub series: Vec<(String, Vec<(f64, f64)>)>,
}

/// A grid of line panels (as the paper's Fig. 6: the six outputs over the test samples of
/// each faulty class). `y_range` is shared by all panels.
pub(crate) fn line_panels(
    path: &Path,
    title: &str,
    cols: usize,
    panels: &[Panel],
    y_range: (f64, f64),
    x_label: &str,
    y_label: &str,
) -> Result<(), PlotError> {
    register_font();
    let rows = panels.len().div_ceil(cols).max(1);
    let root =
        SVGBackend::new(path, (420 * cols as u32, 300 * rows as u32 + 40)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(path, e))?;
    let (top, body) = root.split_vertically(40);
    top.titled(title, ("sans-serif", 22))
        .map_err(|e| err(path, e))?;
    let areas = body.split_evenly((rows, cols));
    for (panel, area) in panels.iter().zip(areas) {
        let x_max = panel
            .series
            .iter()
            .flat_map(|(_, pts)| pts.iter().map(|p| p.0))
            .fold(1.0f64, f64::max);
        let mut chart = ChartBuilder::on(&area)
            .caption(&panel.title, ("sans-serif", 16))
            .margin(8)
            .x_label_area_size(30)
            .y_label_area_size(44)
            .build_cartesian_2d(0.0..x_max, y_range.0..y_range.1)
            .map_err(|e| err(path, e))?;
        chart
            .configure_mesh()
            .x_label_formatter(&|x: &f64| format!("{x:.0}"))
            .x_desc(x_label)
            .y_desc(y_label)
            .label_style(("sans-serif", 11))
            .draw()
            .map_err(|e| err(path, e))?;
        for (i, (name, pts)) in panel.series.iter().enumerate() {
            let color = JOINT_COLORS[i % JOINT_COLORS.len()];
            chart
                .draw_series(LineSeries::new(pts.iter().copied(), color.stroke_width(1)))
                .map_err(|e| err(path, e))?
                .label(name.as_str())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 14, y)], color.stroke_width(2))
                });
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .label_font(("sans-serif", 10))
            .position(SeriesLabelPosition::UpperRight)
            .draw()
            .map_err(|e| err(path, e))?;
    }
    root.present().map_err(|e| err(path, e))
}

/// Where a figure's legend goes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Legend {
    /// Top right (leave headroom above the bars).
    UpperRight,
    /// Bottom right.
    LowerRight,
}

/// Grouped vertical bars: one group per label, one bar per series, the legend bottom right.
pub(crate) fn grouped_bars(
    path: &Path,
    title: &str,
    groups: &[String],
    series: &[(String, Vec<f64>)],
    y_range: (f64, f64),
    y_label: &str,
) -> Result<(), PlotError> {
    grouped_bars_at(
        path,
        title,
        groups,
        series,
        y_range,
        y_label,
        Legend::LowerRight,
    )
}

/// Grouped vertical bars with the legend at `legend`.
pub(crate) fn grouped_bars_at(
    path: &Path,
    title: &str,
    groups: &[String],
    series: &[(String, Vec<f64>)],
    y_range: (f64, f64),
    y_label: &str,
    legend: Legend,
) -> Result<(), PlotError> {
    register_font();
    let root = SVGBackend::new(path, (120 + 90 * groups.len() as u32, 420)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(path, e))?;
    let n = groups.len();
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 18))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(56)
        .build_cartesian_2d(-0.5..n as f64 - 0.5, y_range.0..y_range.1)
        .map_err(|e| err(path, e))?;
    let labels = groups.to_vec();
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(n.max(1))
        .x_label_formatter(&move |x: &f64| {
            at_integer(*x)
                .and_then(|i| labels.get(i).cloned())
                .unwrap_or_default()
        })
        .y_desc(y_label)
        .label_style(("sans-serif", 11))
        .draw()
        .map_err(|e| err(path, e))?;
    let k = series.len().max(1) as f64;
    let w = 0.8 / k;
    for (s, (name, values)) in series.iter().enumerate() {
        let color = JOINT_COLORS[s % JOINT_COLORS.len()];
        chart
            .draw_series(
                values
                    .iter()
                    .enumerate()
                    .filter(|(_, v)| v.is_finite())
                    .map(|(g, &v)| {
                        let x0 = g as f64 - 0.4 + s as f64 * w;
                        let base = 0.0f64.clamp(y_range.0, y_range.1);
                        Rectangle::new(
                            [(x0, base), (x0 + w * 0.9, v.clamp(y_range.0, y_range.1))],
                            color.filled(),
                        )
                    }),
            )
            .map_err(|e| err(path, e))?
            .label(name.as_str())
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 12, y + 5)], color.filled()));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font(("sans-serif", 11))
        .position(match legend {
            Legend::UpperRight => SeriesLabelPosition::UpperRight,
            Legend::LowerRight => SeriesLabelPosition::LowerRight,
        })
        .draw()
        .map_err(|e| err(path, e))?;
    root.present().map_err(|e| err(path, e))
}

/// A confusion matrix as a heat map with counts; rows are true classes.
pub fn confusion(
    path: &Path,
    title: &str,
    names: &[&str],
    m: &[[u64; 7]; 7],
) -> Result<(), PlotError> {
    register_font();
    let root = SVGBackend::new(path, (560, 520)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(path, e))?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 16))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d(-0.5..6.5, -0.5..6.5)
        .map_err(|e| err(path, e))?;
    let xn: Vec<String> = names.iter().map(|s| s.to_string()).collect();
    let yn = xn.clone();
    chart
        .configure_mesh()
        .disable_mesh()
        .x_labels(7)
        .y_labels(7)
        .x_desc("decided class")
        .y_desc("true class")
        .x_label_formatter(&move |x: &f64| {
            at_integer(*x)
                .and_then(|i| xn.get(i).cloned())
                .unwrap_or_default()
        })
        .y_label_formatter(&move |y: &f64| {
            at_integer(*y)
                .filter(|&i| i < 7)
                .map(|i| yn[6 - i].clone())
                .unwrap_or_default()
        })
        .label_style(("sans-serif", 11))
        .draw()
        .map_err(|e| err(path, e))?;
    for (t, row) in m.iter().enumerate() {
        let total: u64 = row.iter().sum::<u64>().max(1);
        for (d, &v) in row.iter().enumerate() {
            let share = v as f64 / total as f64;
            let y = 6.0 - t as f64 - 0.5;
            let shade = 255 - (share * 200.0) as u8;
            chart
                .draw_series(std::iter::once(Rectangle::new(
                    [(d as f64 - 0.5, y), (d as f64 + 0.5, y + 1.0)],
                    RGBColor(shade, shade, 255).filled(),
                )))
                .map_err(|e| err(path, e))?;
            chart
                .draw_series(std::iter::once(Text::new(
                    format!("{v}"),
                    (d as f64 - 0.2, y + 0.6),
                    ("sans-serif", 12),
                )))
                .map_err(|e| err(path, e))?;
        }
    }
    root.present().map_err(|e| err(path, e))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn figures_are_written_as_svg_with_text() {
        let dir = std::env::temp_dir().join(format!("jw-plot-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("lines.svg");
        let panel = Panel {
            title: "a".into(),
            series: vec![("y1".into(), vec![(0.0, 0.1), (1.0, 0.9)])],
        };
        line_panels(&p, "t", 1, &[panel], (0.0, 1.0), "x", "y").unwrap();
        let svg = std::fs::read_to_string(&p).unwrap();
        assert!(svg.starts_with("<svg") && svg.contains("y1"));
        let b = dir.join("bars.svg");
        grouped_bars(
            &b,
            "bars",
            &["g1".into(), "g2".into()],
            &[("s".into(), vec![0.5, f64::NAN])],
            (0.0, 1.0),
            "v",
        )
        .unwrap();
        let c = dir.join("conf.svg");
        let mut m = [[0u64; 7]; 7];
        m[1][1] = 5;
        confusion(&c, "c", &jointwatch_detect::features::CLASS_NAMES, &m).unwrap();
        assert!(
            std::fs::read_to_string(&c)
                .unwrap()
                .contains(">\n5\n</text>")
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

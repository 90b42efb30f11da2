//! Figures, PNG or SVG by the file's extension, drawn with `plotters` in pure
//! Rust (the font travels in the binary: no system packages).
//!
//! One line-chart routine serves every figure of lines (speed and gap over
//! time, the sweep's fuel and emission curves, equilibrium curves); the
//! time-space diagram has its own.

use std::path::Path;
use std::sync::Once;

use plotters::coord::Shift;
use plotters::prelude::*;

/// A figure that could not be drawn or written.
#[derive(Debug, thiserror::Error)]
#[error("cannot draw {path}: {detail}")]
pub struct PlotError {
    /// The figure's file.
    pub path: String,
    /// What went wrong.
    pub detail: String,
}

/// One line of a chart.
#[derive(Debug, Clone)]
pub struct Series {
    /// Legend entry; None leaves the line out of the legend.
    pub label: Option<String>,
    /// Line colour.
    pub color: RGBColor,
    /// `(x, y)` points in x order.
    pub points: Vec<(f64, f64)>,
}

/// One panel of lines.
#[derive(Debug, Clone)]
pub struct Chart {
    /// Panel title.
    pub title: String,
    /// x axis label.
    pub x_label: String,
    /// y axis label.
    pub y_label: String,
    /// The lines.
    pub series: Vec<Series>,
    /// Put the legend top left (where rising curves leave room) instead of top right.
    pub legend_left: bool,
}

/// Colours that stay apart in print (Tableau 10).
pub const PALETTE: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
    RGBColor(0, 0, 0),
];

/// The grey of reference curves (the pure-HV runs).
pub const GREY: RGBColor = RGBColor(150, 150, 150);

static FONT: Once = Once::new();

fn register_font() {
    FONT.call_once(|| {
        let bytes: &'static [u8] = include_bytes!("../assets/DejaVuSans.ttf");
        plotters::style::register_font("sans-serif", FontStyle::Normal, bytes)
            .unwrap_or_else(|_| panic!("the bundled font is valid"));
    });
}

fn error(path: &Path, detail: impl std::fmt::Display) -> PlotError {
    PlotError {
        path: path.display().to_string(),
        detail: detail.to_string(),
    }
}

/// Something drawable on any backend.
trait Figure {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String>;
}

/// Draws `figure` on a PNG or SVG of `size` pixels, chosen by `path`'s extension.
fn render(path: &Path, size: (u32, u32), figure: &impl Figure) -> Result<(), PlotError> {
    register_font();
    let extension = path.extension().and_then(|e| e.to_str()).unwrap_or("");
    match extension {
        "png" => {
            let root = BitMapBackend::new(path, size).into_drawing_area();
            root.fill(&WHITE).map_err(|e| error(path, e))?;
            figure.draw(&root).map_err(|e| error(path, e))?;
            root.present().map_err(|e| error(path, e))
        }
        "svg" => {
            let root = SVGBackend::new(path, size).into_drawing_area();
            root.fill(&WHITE).map_err(|e| error(path, e))?;
            figure.draw(&root).map_err(|e| error(path, e))?;
            root.present().map_err(|e| error(path, e))
        }
        _ => Err(error(path, "the file name must end in .png or .svg")),
    }
}

/// Padded range of values.
fn range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let pad = if hi > lo {
        (hi - lo) * 0.05
    } else {
        lo.abs().max(1.0) * 0.05
    };
    (lo - pad, hi + pad)
}

/// Lines of at most this many points have their points marked.
const MARKED: usize = 12;

fn draw_chart<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    chart: &Chart,
) -> Result<(), String> {
    let (x0, x1) = range(
        chart
            .series
            .iter()
            .flat_map(|s| s.points.iter().map(|p| p.0)),
    );
    let (y0, y1) = range(
        chart
            .series
            .iter()
            .flat_map(|s| s.points.iter().map(|p| p.1)),
    );
    let mut context = ChartBuilder::on(area)
        .caption(&chart.title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(70)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(|e| e.to_string())?;
    context
        .configure_mesh()
        .x_desc(&chart.x_label)
        .y_desc(&chart.y_label)
        .label_style(("sans-serif", 15))
        .axis_desc_style(("sans-serif", 17))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()
        .map_err(|e| e.to_string())?;
    let mut labelled = false;
    for series in &chart.series {
        let style = series.color.stroke_width(2);
        let drawn = context
            .draw_series(LineSeries::new(series.points.iter().copied(), style))
            .map_err(|e| e.to_string())?;
        if let Some(label) = &series.label {
            labelled = true;
            let color = series.color;
            drawn.label(label).legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(3))
            });
        }
        // A line of a few points (a sweep's axis) marks them, so that a
        // single point shows too.
        if series.points.len() <= MARKED {
            context
                .draw_series(
                    series
                        .points
                        .iter()
                        .map(|&p| Circle::new(p, 3, series.color.filled())),
                )
                .map_err(|e| e.to_string())?;
        }
    }
    if labelled {
        context
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 14))
            .position(if chart.legend_left {
                SeriesLabelPosition::UpperLeft
            } else {
                SeriesLabelPosition::UpperRight
            })
            .draw()
            .map_err(|e| e.to_string())?;
    }
    Ok(())
}

/// Draws `charts` as a grid of panels, `columns` wide, in one figure.
pub fn lines(path: &Path, charts: &[Chart], columns: usize) -> Result<(), PlotError> {
    let columns = columns.clamp(1, charts.len().max(1));
    let rows = charts.len().div_ceil(columns).max(1);
    let size = (640 * columns as u32, 440 * rows as u32);
    struct Panels<'a>(&'a [Chart], usize, usize);
    impl Figure for Panels<'_> {
        fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
            for (area, chart) in root.split_evenly((self.1, self.2)).iter().zip(self.0) {
                draw_chart(area, chart)?;
            }
            Ok(())
        }
    }
    render(path, size, &Panels(charts, rows, columns))
}

/// The time-space diagram of a ring: each sample `(t, position on the ring,
/// speed)` a dot coloured by speed from red (standing) to green (`v_max`).
pub(crate) fn space_time(
    path: &Path,
    title: &str,
    samples: &[(f64, f64, f64)],
    marks: &[(f64, f64)],
    ring_length: f64,
    v_max: f64,
) -> Result<(), PlotError> {
    struct SpaceTime<'a> {
        title: &'a str,
        samples: &'a [(f64, f64, f64)],
        /// `(t, x)` drawn in black over the samples (the heads of jams).
        marks: &'a [(f64, f64)],
        ring_length: f64,
        v_max: f64,
    }
    impl Figure for SpaceTime<'_> {
        fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
            let (title, samples, ring_length, v_max) =
                (self.title, self.samples, self.ring_length, self.v_max);
            let (t0, t1) = range(samples.iter().map(|s| s.0));
            let (plot, legend) = root.split_horizontally(root.dim_in_pixel().0 - 150);
            let mut chart = ChartBuilder::on(&plot)
                .caption(title, ("sans-serif", 22))
                .margin(12)
                .x_label_area_size(45)
                .y_label_area_size(70)
                .build_cartesian_2d(t0..t1, 0.0..ring_length)
                .map_err(|e| e.to_string())?;
            chart
                .configure_mesh()
                .x_desc("time (s)")
                .y_desc("position on the ring (m)")
                .label_style(("sans-serif", 15))
                .axis_desc_style(("sans-serif", 17))
                .disable_mesh()
                .draw()
                .map_err(|e| e.to_string())?;
            chart
                .draw_series(
                    samples
                        .iter()
                        .map(|&(t, x, v)| Circle::new((t, x), 1, speed_color(v, v_max).filled())),
                )
                .map_err(|e| e.to_string())?;
            chart
                .draw_series(
                    self.marks
                        .iter()
                        .map(|&(t, x)| Circle::new((t, x), 2, BLACK.filled())),
                )
                .map_err(|e| e.to_string())?;
            speed_bar(&legend, v_max)
        }
    }
    render(
        path,
        (1200, 700),
        &SpaceTime {
            title,
            samples,
            marks,
            ring_length,
            v_max,
        },
    )
}

/// The colour bar of [`speed_color`] from 0 to `v_max`, in `legend`.
fn speed_bar<DB: DrawingBackend>(
    legend: &DrawingArea<DB, Shift>,
    v_max: f64,
) -> Result<(), String> {
    let mut bar = ChartBuilder::on(legend)
        .margin_top(40)
        .margin_bottom(57)
        .margin_right(70)
        .y_label_area_size(10)
        .caption("m/s", ("sans-serif", 15))
        .build_cartesian_2d(0.0..1.0, 0.0..v_max)
        .map_err(|e| e.to_string())?;
    bar.configure_mesh()
        .disable_x_axis()
        .disable_mesh()
        .label_style(("sans-serif", 13))
        .draw()
        .map_err(|e| e.to_string())?;
    let steps = 60;
    bar.draw_series((0..steps).map(|i| {
        let (a, b) = (
            v_max * i as f64 / steps as f64,
            v_max * (i + 1) as f64 / steps as f64,
        );
        Rectangle::new(
            [(0.0, a), (1.0, b)],
            speed_color(0.5 * (a + b), v_max).filled(),
        )
    }))
    .map_err(|e| e.to_string())?;
    Ok(())
}

/// Red (0) through yellow to green (`v_max`).
pub(crate) fn speed_color(v: f64, v_max: f64) -> RGBColor {
    let f = (v / v_max).clamp(0.0, 1.0);
    let (r, g) = if f < 0.5 {
        (1.0, 2.0 * f)
    } else {
        (2.0 * (1.0 - f), 1.0)
    };
    RGBColor((r * 220.0) as u8, (g * 180.0) as u8, 40)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn draws_png_and_svg_and_refuses_other_names() {
        let dir = tempfile::tempdir().unwrap();
        let chart = Chart {
            title: "t".into(),
            x_label: "x (m)".into(),
            y_label: "y (s)".into(),
            series: vec![Series {
                label: Some("a".into()),
                color: PALETTE[0],
                points: vec![(0.0, 1.0), (1.0, 2.0)],
            }],
            legend_left: false,
        };
        for name in ["f.png", "f.svg"] {
            let path = dir.path().join(name);
            lines(&path, &[chart.clone(), chart.clone()], 2).unwrap();
            assert!(std::fs::metadata(&path).unwrap().len() > 1000);
        }
        let svg = std::fs::read_to_string(dir.path().join("f.svg")).unwrap();
        assert!(svg.contains("x (m)") && svg.contains("y (s)"));
        let err = lines(&dir.path().join("f.jpg"), &[chart], 1).unwrap_err();
        assert!(err.to_string().contains(".png or .svg"));
        assert_eq!(speed_color(0.0, 10.0), RGBColor(220, 0, 40));
        assert_eq!(speed_color(10.0, 10.0), RGBColor(0, 180, 40));
    }
}

//! Figures as SVG and PNG (plotters), in the style of the paper's figures: maps with
//! trajectories and uncertainty ellipses (its Figs. 3, 6, 7, 8) and error plots with ±2σ
//! bounds (its Fig. 9).
//!
//! A figure is described as data ([`MapFigure`], [`PanelsFigure`]) and rendered to both
//! formats; files are written atomically. The PNG text uses the `DejaVu Sans` font embedded in
//! the binary, so no system font is needed.

use std::path::Path;
use std::sync::Once;

use plotters::coord::Shift;
use plotters::prelude::*;
use serde::{Deserialize, Serialize};

use crate::io::{OutputError, write_atomic};

static FONT: Once = Once::new();
const FONT_BYTES: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

fn ensure_font() {
    FONT.call_once(|| {
        // The embedded font is valid; an error here would only make text invisible.
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT_BYTES);
    });
}

/// An RGB colour.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Rgb(pub u8, pub u8, pub u8);

impl Rgb {
    /// Black.
    pub const BLACK: Rgb = Rgb(0, 0, 0);
    /// Grey for reference geometry.
    pub const GREY: Rgb = Rgb(150, 150, 150);
    /// Blue (estimates).
    pub const BLUE: Rgb = Rgb(31, 119, 180);
    /// Red (odometry).
    pub const RED: Rgb = Rgb(214, 39, 40);
    /// Green (ground truth).
    pub const GREEN: Rgb = Rgb(44, 160, 44);
    /// Orange (observations).
    pub const ORANGE: Rgb = Rgb(255, 127, 14);
    /// Purple.
    pub const PURPLE: Rgb = Rgb(148, 103, 189);

    fn rgb(self) -> RGBColor {
        RGBColor(self.0, self.1, self.2)
    }
}

/// A marker shape for points.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Marker {
    /// A filled circle.
    Circle,
    /// A cross.
    Cross,
    /// A hollow square.
    Square,
}

/// An ellipse: centre and 2 × 2 covariance `[[cxx, cxy], [cxy, cyy]]`.
pub type EllipseSpec = ((f64, f64), [[f64; 2]; 2]);

/// One layer of a map figure, in world coordinates (m).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub enum Layer {
    /// Line segments.
    Segments {
        /// The segments' endpoints.
        segments: Vec<[(f64, f64); 2]>,
        /// Colour.
        color: Rgb,
        /// Stroke width (px).
        width: u32,
        /// Legend label.
        label: Option<String>,
    },
    /// Points.
    Points {
        /// The points.
        points: Vec<(f64, f64)>,
        /// Colour.
        color: Rgb,
        /// Marker size (px).
        size: u32,
        /// Marker shape.
        marker: Marker,
        /// Legend label.
        label: Option<String>,
    },
    /// A polyline (a trajectory).
    Polyline {
        /// The vertices.
        points: Vec<(f64, f64)>,
        /// Colour.
        color: Rgb,
        /// Stroke width (px).
        width: u32,
        /// Legend label.
        label: Option<String>,
    },
    /// Uncertainty ellipses (the boundary `dᵀ C⁻¹ d = scale²` of each 2 × 2 covariance).
    Ellipses {
        /// Centres and covariances `[[cxx, cxy], [cxy, cyy]]`.
        ellipses: Vec<EllipseSpec>,
        /// Scale in standard deviations (the paper magnifies by 3).
        scale: f64,
        /// Colour.
        color: Rgb,
        /// Legend label.
        label: Option<String>,
    },
}

/// A map figure: layers in world coordinates with equal axis scales.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct MapFigure {
    /// Title.
    pub title: String,
    /// Layers, drawn in order.
    pub layers: Vec<Layer>,
    /// Size in pixels (width, height).
    pub size: (u32, u32),
}

/// One panel of time series (e.g. the x error with its ±2σ bounds).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Panel {
    /// The y axis label.
    pub y_label: String,
    /// Series: label, points (x, y), colour, dashed.
    pub series: Vec<Series>,
}

/// A line series of a panel.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Series {
    /// Legend label.
    pub label: String,
    /// The points.
    pub points: Vec<(f64, f64)>,
    /// Colour.
    pub color: Rgb,
    /// Drawn thin (bounds) rather than thick.
    pub thin: bool,
}

/// Panels stacked vertically sharing the x axis.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct PanelsFigure {
    /// Title.
    pub title: String,
    /// x axis label.
    pub x_label: String,
    /// The panels, top to bottom.
    pub panels: Vec<Panel>,
    /// Size in pixels (width, height).
    pub size: (u32, u32),
}

type DrawResult<T> = Result<T, String>;

fn err<E: std::fmt::Debug>(e: E) -> String {
    format!("{e:?}")
}

fn ellipse_points(c: (f64, f64), cov: [[f64; 2]; 2], scale: f64) -> Vec<(f64, f64)> {
    let (a, b, d) = (cov[0][0], cov[0][1], cov[1][1]);
    let tr = 0.5 * (a + d);
    let disc = (0.25 * (a - d) * (a - d) + b * b).sqrt();
    let l1 = (tr + disc).max(0.0).sqrt() * scale;
    let l2 = (tr - disc).max(0.0).sqrt() * scale;
    let th = 0.5 * (2.0 * b).atan2(a - d);
    let (s, co) = th.sin_cos();
    (0..=48)
        .map(|k| {
            let t = k as f64 / 48.0 * std::f64::consts::TAU;
            let (x, y) = (l1 * t.cos(), l2 * t.sin());
            (c.0 + co * x - s * y, c.1 + s * x + co * y)
        })
        .collect()
}

fn map_bounds(fig: &MapFigure) -> (f64, f64, f64, f64) {
    let mut b = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    let mut add = |p: (f64, f64)| {
        if p.0.is_finite() && p.1.is_finite() {
            b.0 = b.0.min(p.0);
            b.1 = b.1.max(p.0);
            b.2 = b.2.min(p.1);
            b.3 = b.3.max(p.1);
        }
    };
    for l in &fig.layers {
        match l {
            Layer::Segments { segments, .. } => segments.iter().for_each(|s| {
                add(s[0]);
                add(s[1]);
            }),
            Layer::Points { points, .. } | Layer::Polyline { points, .. } => {
                points.iter().for_each(|p| add(*p))
            }
            Layer::Ellipses {
                ellipses, scale, ..
            } => ellipses.iter().for_each(|(c, cov)| {
                ellipse_points(*c, *cov, *scale)
                    .into_iter()
                    .for_each(&mut add)
            }),
        }
    }
    if !b.0.is_finite() {
        return (-1.0, 1.0, -1.0, 1.0);
    }
    b
}

fn draw_map<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, fig: &MapFigure) -> DrawResult<()> {
    root.fill(&WHITE).map_err(err)?;
    let (mut x0, mut x1, mut y0, mut y1) = map_bounds(fig);
    let pad = 0.05 * (x1 - x0).max(y1 - y0).max(1.0);
    x0 -= pad;
    x1 += pad;
    y0 -= pad;
    y1 += pad;
    // Equal scales: widen the shorter range to the plot's aspect ratio.
    let (w, h) = (fig.size.0 as f64 - 80.0, fig.size.1 as f64 - 90.0);
    let sx = (x1 - x0) / w.max(1.0);
    let sy = (y1 - y0) / h.max(1.0);
    if sx > sy {
        let c = 0.5 * (y0 + y1);
        let half = 0.5 * sx * h;
        y0 = c - half;
        y1 = c + half;
    } else {
        let c = 0.5 * (x0 + x1);
        let half = 0.5 * sy * w;
        x0 = c - half;
        x1 = c + half;
    }
    let mut chart = ChartBuilder::on(root)
        .caption(&fig.title, ("sans-serif", 20))
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(45)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc("x (m)")
        .y_desc("y (m)")
        .light_line_style(RGBColor(235, 235, 235))
        .draw()
        .map_err(err)?;
    let mut any_label = false;
    for l in &fig.layers {
        match l {
            Layer::Segments {
                segments,
                color,
                width,
                label,
            } => {
                let style = color.rgb().stroke_width(*width);
                for (k, s) in segments.iter().enumerate() {
                    let a = chart
                        .draw_series(std::iter::once(PathElement::new(vec![s[0], s[1]], style)))
                        .map_err(err)?;
                    if k == 0
                        && let Some(t) = label
                    {
                        {
                            any_label = true;
                            let c = *color;
                            a.label(t.clone()).legend(move |(x, y)| {
                                PathElement::new(vec![(x, y), (x + 18, y)], c.rgb().stroke_width(2))
                            });
                        }
                    }
                }
            }
            Layer::Points {
                points,
                color,
                size,
                marker,
                label,
            } => {
                let c = color.rgb();
                let sz = *size as i32;
                let a = match marker {
                    Marker::Circle => chart
                        .draw_series(points.iter().map(|p| Circle::new(*p, sz, c.filled())))
                        .map_err(err)?,
                    Marker::Cross => chart
                        .draw_series(points.iter().map(|p| Cross::new(*p, sz, c.stroke_width(1))))
                        .map_err(err)?,
                    Marker::Square => chart
                        .draw_series(points.iter().map(|p| {
                            EmptyElement::at(*p)
                                + Rectangle::new([(-sz, -sz), (sz, sz)], c.stroke_width(1))
                        }))
                        .map_err(err)?,
                };
                if let Some(t) = label {
                    any_label = true;
                    let col = *color;
                    a.label(t.clone())
                        .legend(move |(x, y)| Circle::new((x + 9, y), 3, col.rgb().filled()));
                }
            }
            Layer::Polyline {
                points,
                color,
                width,
                label,
            } => {
                let a = chart
                    .draw_series(LineSeries::new(
                        points.iter().copied(),
                        color.rgb().stroke_width(*width),
                    ))
                    .map_err(err)?;
                if let Some(t) = label {
                    any_label = true;
                    let c = *color;
                    a.label(t.clone()).legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 18, y)], c.rgb().stroke_width(2))
                    });
                }
            }
            Layer::Ellipses {
                ellipses,
                scale,
                color,
                label,
            } => {
                for (k, (c, cov)) in ellipses.iter().enumerate() {
                    let a = chart
                        .draw_series(std::iter::once(PathElement::new(
                            ellipse_points(*c, *cov, *scale),
                            color.rgb().stroke_width(1),
                        )))
                        .map_err(err)?;
                    if k == 0
                        && let Some(t) = label
                    {
                        {
                            any_label = true;
                            let col = *color;
                            a.label(t.clone()).legend(move |(x, y)| {
                                PathElement::new(vec![(x, y), (x + 18, y)], col.rgb())
                            });
                        }
                    }
                }
            }
        }
    }
    if any_label {
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .position(SeriesLabelPosition::UpperRight)
            .draw()
            .map_err(err)?;
    }
    root.present().map_err(err)
}

fn draw_panels<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    fig: &PanelsFigure,
) -> DrawResult<()> {
    root.fill(&WHITE).map_err(err)?;
    let root = root.titled(&fig.title, ("sans-serif", 20)).map_err(err)?;
    let n = fig.panels.len().max(1);
    let areas = root.split_evenly((n, 1));
    for (k, (panel, area)) in fig.panels.iter().zip(areas.iter()).enumerate() {
        let mut x0 = f64::INFINITY;
        let mut x1 = f64::NEG_INFINITY;
        let mut ymax: f64 = 0.0;
        for s in &panel.series {
            for p in &s.points {
                if p.0.is_finite() && p.1.is_finite() {
                    x0 = x0.min(p.0);
                    x1 = x1.max(p.0);
                    ymax = ymax.max(p.1.abs());
                }
            }
        }
        if !x0.is_finite() || x1 <= x0 {
            x0 = 0.0;
            x1 = 1.0;
        }
        let ymax = if ymax > 0.0 { ymax * 1.1 } else { 1.0 };
        let mut chart = ChartBuilder::on(area)
            .margin(8)
            .x_label_area_size(if k + 1 == n { 35 } else { 20 })
            .y_label_area_size(60)
            .build_cartesian_2d(x0..x1, -ymax..ymax)
            .map_err(err)?;
        let mut mesh = chart.configure_mesh();
        mesh.y_desc(panel.y_label.as_str())
            .light_line_style(RGBColor(235, 235, 235));
        if k + 1 == n {
            mesh.x_desc(fig.x_label.as_str());
        }
        mesh.draw().map_err(err)?;
        for s in &panel.series {
            let style = s.color.rgb().stroke_width(if s.thin { 1 } else { 2 });
            let c = s.color;
            chart
                .draw_series(LineSeries::new(s.points.iter().copied(), style))
                .map_err(err)?
                .label(s.label.clone())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 18, y)], c.rgb().stroke_width(2))
                });
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .position(SeriesLabelPosition::UpperRight)
            .draw()
            .map_err(err)?;
    }
    root.present().map_err(err)
}

fn render_both(
    stem: &Path,
    size: (u32, u32),
    draw_svg: impl Fn(&DrawingArea<SVGBackend, Shift>) -> DrawResult<()>,
    draw_png: impl Fn(&DrawingArea<BitMapBackend, Shift>) -> DrawResult<()>,
) -> Result<(), OutputError> {
    ensure_font();
    let svg_path = stem.with_extension("svg");
    let png_path = stem.with_extension("png");
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, size).into_drawing_area();
        draw_svg(&root).map_err(|message| OutputError::Plot {
            path: svg_path.clone(),
            message,
        })?;
    }
    let mut buf = vec![255u8; size.0 as usize * size.1 as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut buf, size).into_drawing_area();
        draw_png(&root).map_err(|message| OutputError::Plot {
            path: png_path.clone(),
            message,
        })?;
    }
    let img = image::RgbImage::from_raw(size.0, size.1, buf).ok_or_else(|| OutputError::Plot {
        path: png_path.clone(),
        message: "bitmap size mismatch".into(),
    })?;
    let mut png = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
        .map_err(|e| OutputError::Plot {
            path: png_path.clone(),
            message: e.to_string(),
        })?;
    write_atomic(&svg_path, svg.as_bytes())?;
    write_atomic(&png_path, &png)
}

/// Renders a map figure to `<stem>.svg` and `<stem>.png`.
///
/// # Errors
/// [`OutputError`] naming the file.
pub fn render_map(stem: &Path, fig: &MapFigure) -> Result<(), OutputError> {
    render_both(stem, fig.size, |r| draw_map(r, fig), |r| draw_map(r, fig))
}

/// Renders a panels figure to `<stem>.svg` and `<stem>.png`.
///
/// # Errors
/// [`OutputError`] naming the file.
pub fn render_panels(stem: &Path, fig: &PanelsFigure) -> Result<(), OutputError> {
    render_both(
        stem,
        fig.size,
        |r| draw_panels(r, fig),
        |r| draw_panels(r, fig),
    )
}

/// The paper's Fig. 9: errors in x, y, φ with their ±2σ bounds over the steps.
pub fn error_figure(title: &str, eval: &crate::eval::TrajectoryEvaluation) -> PanelsFigure {
    let names = ["x error (m)", "y error (m)", "φ error (deg)"];
    let panels = (0..3)
        .map(|k| {
            let scale = if k == 2 {
                180.0 / std::f64::consts::PI
            } else {
                1.0
            };
            let e: Vec<(f64, f64)> = eval
                .steps
                .iter()
                .map(|s| (s.step as f64, s.error[k] * scale))
                .collect();
            let up: Vec<(f64, f64)> = eval
                .steps
                .iter()
                .map(|s| (s.step as f64, 2.0 * s.sigma[k] * scale))
                .collect();
            let lo: Vec<(f64, f64)> = up.iter().map(|(x, y)| (*x, -*y)).collect();
            Panel {
                y_label: names[k].into(),
                series: vec![
                    Series {
                        label: "error".into(),
                        points: e,
                        color: Rgb::BLUE,
                        thin: false,
                    },
                    Series {
                        label: "+2σ".into(),
                        points: up,
                        color: Rgb::RED,
                        thin: true,
                    },
                    Series {
                        label: "−2σ".into(),
                        points: lo,
                        color: Rgb::RED,
                        thin: true,
                    },
                ],
            }
        })
        .collect();
    PanelsFigure {
        title: title.into(),
        x_label: "step".into(),
        panels,
        size: (900, 900),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn renders_svg_and_png() {
        let dir = tempfile::tempdir().unwrap();
        let fig = MapFigure {
            title: "test".into(),
            layers: vec![
                Layer::Segments {
                    segments: vec![[(0.0, 0.0), (5.0, 0.0)]],
                    color: Rgb::BLACK,
                    width: 2,
                    label: Some("walls".into()),
                },
                Layer::Polyline {
                    points: vec![(0.0, 1.0), (2.0, 1.5), (4.0, 1.0)],
                    color: Rgb::BLUE,
                    width: 2,
                    label: Some("estimate".into()),
                },
                Layer::Ellipses {
                    ellipses: vec![((2.0, 1.5), [[0.04, 0.01], [0.01, 0.02]])],
                    scale: 3.0,
                    color: Rgb::RED,
                    label: None,
                },
                Layer::Points {
                    points: vec![(1.0, 2.0)],
                    color: Rgb::GREEN,
                    size: 3,
                    marker: Marker::Square,
                    label: None,
                },
            ],
            size: (400, 300),
        };
        render_map(&dir.path().join("map"), &fig).unwrap();
        let svg = std::fs::read_to_string(dir.path().join("map.svg")).unwrap();
        assert!(svg.contains("<svg") && svg.contains("walls"));
        let png = image::open(dir.path().join("map.png")).unwrap();
        assert_eq!(png.width(), 400);
    }

    #[test]
    fn ellipse_has_the_right_axes() {
        let pts = ellipse_points((0.0, 0.0), [[4.0, 0.0], [0.0, 1.0]], 1.0);
        let maxx = pts.iter().map(|p| p.0.abs()).fold(0.0, f64::max);
        let maxy = pts.iter().map(|p| p.1.abs()).fold(0.0, f64::max);
        assert!((maxx - 2.0).abs() < 1e-9 && (maxy - 1.0).abs() < 0.01);
    }
}

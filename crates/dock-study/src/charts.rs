//! The study's SVG figures (plotters' SVG backend: text stays text, no fonts needed).

use std::path::{Path, PathBuf};

use plotters::prelude::*;

use crate::accuracy::{CellResult, Effects, Legs};

/// The incidence (deg) at which σ is plotted against range: one leg needs an oblique view to
/// see its side face, and 30° is inside every approach the paper drove.
pub const SIGMA_PLOT_INCIDENCE_DEG: f64 = 30.0;

/// Why a figure could not be drawn.
#[derive(Debug, thiserror::Error)]
#[error("drawing {path}: {message}")]
pub struct ChartError {
    /// The file.
    pub path: PathBuf,
    /// What plotters said.
    pub message: String,
}

fn err(path: &Path) -> impl Fn(String) -> ChartError + '_ {
    move |message| ChartError {
        path: path.to_owned(),
        message,
    }
}

/// A log-axis tick without binary noise (0.7, not 0.7000000001).
fn tick(v: f64) -> String {
    let s = format!("{v:.3}");
    s.trim_end_matches('0').trim_end_matches('.').to_owned()
}

fn legs_label(l: Legs) -> &'static str {
    match l {
        Legs::Both => "both legs",
        Legs::One => "one leg",
    }
}

const BOTH: RGBColor = RGBColor(31, 119, 180);
const ONE: RGBColor = RGBColor(214, 39, 40);

/// One sigma-vs-range series: its legs, its effects, and per range (sorted) the measured σ
/// and √CRB, in the panel's unit.
type SigmaSeries = (Legs, Effects, Vec<(f64, f64, f64)>);

/// The four series of panel `a` (0 x, 1 y, 2 yaw; lengths times `scale`, the yaw in degrees).
fn panel_series(results: &[CellResult], a: usize, scale: f64) -> [SigmaSeries; 4] {
    let conv = |v: f64| if a == 2 { v.to_degrees() } else { v * scale };
    let pick = |legs: Legs, effects: Effects| -> Vec<(f64, f64, f64)> {
        let mut v: Vec<(f64, f64, f64)> = results
            .iter()
            .filter(|r| {
                r.cell.legs == legs
                    && r.cell.effects == effects
                    && r.cell.incidence_deg == SIGMA_PLOT_INCIDENCE_DEG
            })
            .filter_map(|r| Some((r.cell.range, conv(r.sigma[a]?), conv(r.crb[a]?))))
            .collect();
        v.sort_by(|p, q| p.0.total_cmp(&q.0));
        v
    };
    [
        (Legs::Both, Effects::Clean),
        (Legs::Both, Effects::Real),
        (Legs::One, Effects::Clean),
        (Legs::One, Effects::Real),
    ]
    .map(|(l, f)| (l, f, pick(l, f)))
}

/// The log axis' bounds for `series`: their positive values with a margin, or a default when
/// there are none.
fn log_bounds(series: &[SigmaSeries; 4]) -> (f64, f64) {
    let all: Vec<f64> = series
        .iter()
        .flat_map(|s| s.2.iter().flat_map(|p| [p.1, p.2]))
        .filter(|v| *v > 0.0)
        .collect();
    let lo = all.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = all.iter().copied().fold(0.0, f64::max);
    if lo.is_finite() && hi > lo {
        (lo / 1.5, hi * 1.5)
    } else {
        (0.001, 10.0)
    }
}

/// σ of x, y and yaw per scan against range, with the Cramér-Rao bound, at
/// [`SIGMA_PLOT_INCIDENCE_DEG`].
pub fn sigma_vs_range(results: &[CellResult], path: &Path) -> Result<(), ChartError> {
    let e = err(path);
    let root = SVGBackend::new(path, (1260, 460)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(x.to_string()))?;
    let (title, body) = root.split_vertically(40);
    title
        .titled(
            &format!(
                "Station pose σ per scan vs range at {SIGMA_PLOT_INCIDENCE_DEG}° incidence: \
                 measured (marks) and Cramér-Rao bound (lines)"
            ),
            ("sans-serif", 20),
        )
        .map_err(|x| e(x.to_string()))?;
    let panels = body.split_evenly((1, 3));
    let axes = [
        ("x", 1e3, "σx (mm)"),
        ("y", 1e3, "σy (mm)"),
        ("yaw", 1.0, "σyaw (°)"),
    ];
    for (a, (area, (name, scale, ylabel))) in panels.iter().zip(axes).enumerate() {
        let series = panel_series(results, a, scale);
        let (lo, hi) = log_bounds(&series);
        let xmax = results.iter().map(|r| r.cell.range).fold(1.0, f64::max) + 0.2;
        let mut chart = ChartBuilder::on(area)
            .caption(name, ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(70)
            .build_cartesian_2d(0.3f64..xmax, (lo..hi).log_scale())
            .map_err(|x| e(x.to_string()))?;
        chart
            .configure_mesh()
            .x_desc("range (m)")
            .y_desc(ylabel)
            .y_label_formatter(&|v| tick(*v))
            .light_line_style(RGBColor(242, 242, 242))
            .label_style(("sans-serif", 14))
            .draw()
            .map_err(|x| e(x.to_string()))?;
        for (legs, effects, pts) in &series {
            let colour = if *legs == Legs::Both { BOTH } else { ONE };
            let label = format!("{}, {}", legs_label(*legs), effects.name());
            if *effects == Effects::Clean {
                chart
                    .draw_series(LineSeries::new(
                        pts.iter().map(|p| (p.0, p.2)),
                        colour.stroke_width(2),
                    ))
                    .map_err(|x| e(x.to_string()))?
                    .label(format!("{}: √CRB", legs_label(*legs)))
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
                    });
                chart
                    .draw_series(
                        pts.iter()
                            .map(|p| Circle::new((p.0, p.1), 5, colour.filled())),
                    )
                    .map_err(|x| e(x.to_string()))?
                    .label(label)
                    .legend(move |(x, y)| Circle::new((x + 10, y), 5, colour.filled()));
            } else {
                chart
                    .draw_series(
                        pts.iter()
                            .map(|p| TriangleMarker::new((p.0, p.1), 6, colour.stroke_width(2))),
                    )
                    .map_err(|x| e(x.to_string()))?
                    .label(label)
                    .legend(move |(x, y)| {
                        TriangleMarker::new((x + 10, y), 6, colour.stroke_width(2))
                    });
            }
        }
        if a == 0 {
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::LowerRight)
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .label_font(("sans-serif", 13))
                .draw()
                .map_err(|x| e(x.to_string()))?;
        }
    }
    root.present().map_err(|x| e(x.to_string()))
}

/// Detection rate against range, one line per incidence, for both legs and one leg (sensor
/// effects on).
pub fn detection_rate(results: &[CellResult], path: &Path) -> Result<(), ChartError> {
    let e = err(path);
    let root = SVGBackend::new(path, (1100, 440)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(x.to_string()))?;
    let (title, body) = root.split_vertically(40);
    title
        .titled(
            "Detection rate vs range and incidence (tape bias and mixed pixels on)",
            ("sans-serif", 20),
        )
        .map_err(|x| e(x.to_string()))?;
    let mut incidences: Vec<f64> = results.iter().map(|r| r.cell.incidence_deg).collect();
    incidences.sort_by(f64::total_cmp);
    incidences.dedup();
    let xmax = results.iter().map(|r| r.cell.range).fold(1.0, f64::max) + 0.2;
    for (area, legs) in body
        .split_evenly((1, 2))
        .iter()
        .zip([Legs::Both, Legs::One])
    {
        let mut chart = ChartBuilder::on(area)
            .caption(format!("{} in view", legs_label(legs)), ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(55)
            .build_cartesian_2d(0.3f64..xmax, -0.02f64..1.05)
            .map_err(|x| e(x.to_string()))?;
        chart
            .configure_mesh()
            .x_desc("range (m)")
            .y_desc("detection rate")
            .light_line_style(RGBColor(242, 242, 242))
            .label_style(("sans-serif", 14))
            .draw()
            .map_err(|x| e(x.to_string()))?;
        for (k, inc) in incidences.iter().enumerate() {
            let colour = Palette99::pick(k).to_rgba();
            let mut pts: Vec<(f64, f64)> = results
                .iter()
                .filter(|r| {
                    r.cell.legs == legs
                        && r.cell.effects == Effects::Real
                        && r.cell.incidence_deg == *inc
                })
                .map(|r| (r.cell.range, r.detection_rate()))
                .collect();
            pts.sort_by(|p, q| p.0.total_cmp(&q.0));
            chart
                .draw_series(LineSeries::new(pts.clone(), colour.stroke_width(2)))
                .map_err(|x| e(x.to_string()))?
                .label(format!("{inc}°"))
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
                });
            chart
                .draw_series(pts.iter().map(|p| Circle::new(*p, 4, colour.filled())))
                .map_err(|x| e(x.to_string()))?;
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::LowerLeft)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 13))
            .draw()
            .map_err(|x| e(x.to_string()))?;
    }
    root.present().map_err(|x| e(x.to_string()))
}

//! `dockctl plot --config FILE CAPTURE.pcap [--scan N] -o out.svg` and
//! `dockctl plot --addr HOST:PORT [--scanner NAME] -o out.svg`: one scan as a picture.
//!
//! Both draw a `dockd::json::ScanPicture` with the same [`draw`]. Offline, the capture runs
//! through the very `dockd::pipeline::Pipeline` `dockctl detect` runs (same reassembly, same
//! clock, same moving average), so the station pose, docking pose and correction drawn are
//! those of detect line N, and the picture is built from that line and the same detector's
//! features of the same decoded scan (`ScanPicture::new`). Live, the daemon's `scan` method
//! builds the picture of its scanner's latest scan with the same `ScanPicture::new`.
//!
//! Drawn in base_link (x right, y up, metres, equal scale): the points coloured by
//! reflectivity (ringed when the device set its reflector bit), every straight segment, each
//! coded face cut into its sub-faces with the bits read, the markers with their names, the
//! station frame and its model faces under the fitted pose, the docking pose, the vehicle's
//! outline where it stands and where it should stand, a scale bar and a legend.

use std::cell::RefCell;
use std::net::IpAddr;
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

use anyhow::{Context, bail};
use capture::CaptureReader;
use dock_detect::Pose;
use dockd::json::ScanPicture;
use dockd::pipeline::{Pipeline, to_scan};
use nalgebra::{Isometry2, Point2, Vector2};
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use serde_json::json;
use sick_proto::reassembly::Limits;

use crate::scans::{Warnings, for_each_scan};

/// Arguments of `dockctl plot`: a capture (`--config FILE CAPTURE`) or a daemon (`--addr`).
#[derive(Debug, clap::Args)]
#[command(group(clap::ArgGroup::new("source").required(true).args(["config", "addr"])))]
pub struct Args {
    /// Offline: the dockd configuration (scanners, stations, detector tuning); needs CAPTURE.
    #[arg(long, short = 'c', value_name = "FILE", requires = "capture")]
    pub config: Option<PathBuf>,
    /// Offline: the capture file (pcap or pcapng).
    #[arg(requires = "config")]
    pub capture: Option<PathBuf>,
    /// Offline: which detect line to draw (0-based, in `dockctl detect` order); default: the
    /// last one with a station, else the last one.
    #[arg(long, value_name = "N", conflicts_with = "addr")]
    pub scan: Option<usize>,
    /// Live: a running dockd's API address; draws the latest scan of `--scanner`.
    #[arg(long, value_name = "HOST:PORT")]
    pub addr: Option<String>,
    /// Live: which scanner (needed when the daemon has more than one).
    #[arg(long, value_name = "NAME", requires = "addr")]
    pub scanner: Option<String>,
    /// The SVG file to write.
    #[arg(long, short = 'o', value_name = "FILE")]
    pub out: PathBuf,
    /// Vehicle footprint length along base_link x (m); default: the paper's Formica 3.
    #[arg(long, default_value_t = 0.85)]
    pub vehicle_length: f64,
    /// Vehicle footprint width along base_link y (m).
    #[arg(long, default_value_t = 0.58)]
    pub vehicle_width: f64,
    /// How far (m) beyond the vehicle, the coded faces and the stations scan points still
    /// widen the view (the back wall, the cell around the station); points further out are
    /// not drawn.
    #[arg(long, value_name = "M", default_value_t = 3.0)]
    pub reach: f64,
    /// Margin (m) around everything in view.
    #[arg(long, value_name = "M", default_value_t = 0.25)]
    pub margin: f64,
}

/// Width of the plotting area in pixels; the height follows from the view's aspect.
const PLOT_WIDTH_PX: u32 = 1100;
/// The height is kept within these bounds (px); the view grows to fit.
const PLOT_HEIGHT_PX: (u32, u32) = (500, 1100);
/// Height of the title band above the chart (px).
const TITLE_PX: u32 = 40;
/// Blank border around the chart (px).
const MARGIN_PX: u32 = 10;
/// Room for the x axis' tick labels and name below the plotting area (px).
const X_LABELS_PX: u32 = 35;
/// Room for the y axis' tick labels and name left of the plotting area (px).
const Y_LABELS_PX: u32 = 45;
/// Width of the legend panel (px).
const LEGEND_PX: u32 = 330;
/// View radius around the vehicle when nothing coded was found (m).
const EMPTY_VIEW_M: f64 = 4.0;
/// Most points drawn: a measurement block holds at most 16 382 beams, a bigger count means a
/// bug upstream.
const MAX_POINTS: usize = 16_384;

/// How the picture is drawn, whatever its source.
#[derive(Debug)]
pub struct Style<'a> {
    /// The SVG file to write.
    pub out: &'a Path,
    /// Where the scan came from, first in the title (capture file name, daemon address).
    pub source: String,
    /// Vehicle footprint length (m).
    pub vehicle_length: f64,
    /// Vehicle footprint width (m).
    pub vehicle_width: f64,
    /// How far beyond what matters points widen the view (m).
    pub reach: f64,
    /// View margin (m).
    pub margin: f64,
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let (picture, source, what) = match (&args.config, &args.capture, &args.addr) {
        (Some(config), Some(capture), None) => offline(config, capture, args.scan)?,
        (None, None, Some(addr)) => live(addr, args.scanner.as_deref())?,
        // clap's group and `requires` rule the other combinations out.
        _ => bail!("plot: give either --config FILE CAPTURE or --addr HOST:PORT"),
    };
    let style = Style {
        out: &args.out,
        source,
        vehicle_length: args.vehicle_length,
        vehicle_width: args.vehicle_width,
        reach: args.reach,
        margin: args.margin,
    };
    draw(&style, &picture)?;
    eprintln!(
        "plot: wrote {} ({what}, scanner {}, scan {}, {} station(s))",
        args.out.display(),
        picture.detect.scanner,
        picture.detect.scan_number,
        picture.detect.stations.len()
    );
    Ok(ExitCode::SUCCESS)
}

/// The picture of detect line `scan` (or the default choice) of a capture, the title's source
/// and what was chosen.
fn offline(
    config_path: &Path,
    capture: &Path,
    scan: Option<usize>,
) -> anyhow::Result<(ScanPicture, String, String)> {
    let config = dock_config::load(config_path)?;
    let pipeline = Pipeline::new(&config)
        .with_context(|| format!("plot: configuration {}", config_path.display()))?;
    let path = capture.display().to_string();
    let reader = CaptureReader::open(capture).with_context(|| format!("plot {path}"))?;
    let limits = Limits {
        timeout: config.daemon.reassembly_timeout,
        ..Limits::default()
    };
    let mut index = 0usize;
    let mut chosen: Option<(usize, ScanPicture)> = None;
    // Plot names no faults in the capture, only a cut at its end (below).
    let mut sink = std::io::sink();
    let pipeline = RefCell::new(pipeline);
    let (_, read_error) = for_each_scan(
        reader,
        limits,
        &mut Warnings::new(&mut sink),
        |d, _| {
            Ok(pipeline
                .borrow()
                .scanner_for(d.dst.port(), IpAddr::V4(*d.src.ip())))
        },
        |scanner, _, inst, now, _| {
            let mut pipeline = pipeline.borrow_mut();
            let Ok(line) = pipeline.on_instance(scanner, inst, now) else {
                return Ok(ControlFlow::Continue(()));
            };
            let want = match scan {
                Some(n) => n == index,
                None => {
                    !line.stations.is_empty()
                        || chosen
                            .as_ref()
                            .is_none_or(|(_, c)| c.detect.stations.is_empty())
                }
            };
            if want {
                let sc = &config.scanners[scanner];
                let decoded = to_scan(&sc.name, inst)?;
                let features = pipeline.detector().scan_features(&sc.mount, &decoded);
                let picture =
                    ScanPicture::new(pipeline.detector(), line, &features, decoded.beams.len());
                chosen = Some((index, picture));
                if scan.is_some() {
                    return Ok(ControlFlow::Break(()));
                }
            }
            index += 1;
            Ok(ControlFlow::Continue(()))
        },
    )?;
    match read_error {
        // A capture cut off mid-record still plots up to the cut.
        Some(e @ capture::CaptureError::Truncated { .. }) => eprintln!("warning: {path}: {e}"),
        Some(e) => return Err(anyhow::Error::new(e).context(format!("plot {path}"))),
        None => {}
    }
    let Some((index, picture)) = chosen else {
        match scan {
            Some(n) => bail!("plot {path}: there is no detect line {n} (the capture has {index})"),
            None => bail!("plot {path}: the capture holds no scan of a configured scanner"),
        }
    };
    let source = capture
        .file_name()
        .map_or_else(String::new, |n| n.to_string_lossy().into_owned());
    Ok((picture, source, format!("detect line {index}")))
}

/// The picture of the latest scan of a running daemon's scanner (its `scan` method).
fn live(addr: &str, scanner: Option<&str>) -> anyhow::Result<(ScanPicture, String, String)> {
    let params = match scanner {
        Some(s) => json!({ "scanner": s }),
        None => json!({}),
    };
    let v = crate::client::request(addr, "scan", params, Duration::ZERO)?;
    let picture: ScanPicture =
        serde_json::from_value(v).context("plot: unexpected `scan` reply from dockd")?;
    let what = match picture.age_ms {
        Some(ms) => format!("latest scan, {ms} ms old"),
        None => "latest scan".to_string(),
    };
    Ok((picture, format!("dockd {addr}"), what))
}

fn pose_of(p: &dockd::json::PoseJson) -> Pose {
    Isometry2::new(Vector2::new(p.x, p.y), p.yaw)
}

/// Reflectivity → colour: dark blue (dull) through teal to orange and red (tape).
fn reflectivity_colour(r: u8) -> RGBColor {
    let stops = [
        (0.0, (40, 40, 120)),
        (0.35, (30, 140, 160)),
        (0.7, (240, 160, 30)),
        (1.0, (210, 20, 20)),
    ];
    let t = f64::from(r) / 255.0;
    for w in stops.windows(2) {
        let ((t0, a), (t1, b)) = (w[0], w[1]);
        if t <= t1 {
            let f = ((t - t0) / (t1 - t0)).clamp(0.0, 1.0);
            let mix =
                |x: u8, y: u8| (f64::from(x) + f * (f64::from(y) - f64::from(x))).round() as u8;
            return RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2));
        }
    }
    RGBColor(210, 20, 20)
}

/// The vehicle footprint at `pose` (base_link): the closed outline, then a nose line from the
/// centre to the front that shows which way it faces.
fn footprint(pose: &Pose, length: f64, width: f64) -> Vec<(f64, f64)> {
    let (hx, hy) = (length / 2.0, width / 2.0);
    [(-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy), (-hx, -hy)]
        .iter()
        .map(|&(x, y)| {
            let p = pose * Point2::new(x, y);
            (p.x, p.y)
        })
        .collect()
}

/// The nose line of [`footprint`].
fn nose(pose: &Pose, length: f64) -> Vec<(f64, f64)> {
    let (a, b) = (
        pose * Point2::origin(),
        pose * Point2::new(length / 2.0, 0.0),
    );
    vec![(a.x, a.y), (b.x, b.y)]
}

const INK: RGBColor = RGBColor(30, 30, 30);
const RING: RGBColor = RGBColor(120, 120, 120);
const SEGMENT: RGBColor = RGBColor(150, 150, 150);
const BIT1: RGBColor = RGBColor(255, 140, 0);
const BIT0: RGBColor = RGBColor(70, 70, 70);
const STATION: RGBColor = RGBColor(0, 110, 200);
const DOCK: RGBColor = RGBColor(0, 150, 60);
const VEHICLE: RGBColor = RGBColor(90, 40, 140);

fn pt(p: [f64; 2]) -> Point2<f64> {
    Point2::new(p[0], p[1])
}

/// The chart every layer draws on: base_link metres on both axes.
type Chart<'a, 'b> = ChartContext<
    'a,
    SVGBackend<'b>,
    Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
>;

/// A drawing error as plotters words it; [`draw`] names the file.
fn fail<E: std::fmt::Display>(e: E) -> anyhow::Error {
    anyhow::anyhow!("{e}")
}

fn font(px: u32, c: RGBColor) -> TextStyle<'static> {
    ("sans-serif", px).into_font().color(&c)
}

/// The part of base_link drawn (m), at equal scale, and the plotting area's size (px): the
/// chart's axes span exactly `w` × `h` pixels.
#[derive(Clone, Copy, Debug)]
struct View {
    x0: f64,
    x1: f64,
    y0: f64,
    y1: f64,
    w: u32,
    h: u32,
}

impl View {
    /// What must be in view (the vehicle, the scanner, the coded faces, the stations), the
    /// points within `style.reach` of it, `style.margin` around all that, widened to equal
    /// scale.
    fn of(style: &Style<'_>, pic: &ScanPicture) -> View {
        let line = &pic.detect;
        let mut keep: Vec<Point2<f64>> =
            footprint(&Pose::identity(), style.vehicle_length, style.vehicle_width)
                .into_iter()
                .map(|(x, y)| Point2::new(x, y))
                .collect();
        keep.push(pt(pic.scanner_origin));
        for face in &pic.coded_faces {
            keep.extend([pt(face.from), pt(face.to)]);
        }
        for model in &pic.models {
            for m in &model.markers {
                for mf in &m.faces {
                    keep.extend([pt(mf.from), pt(mf.to)]);
                }
            }
        }
        for s in &line.stations {
            let dock = pose_of(&s.dock_filtered);
            keep.extend(
                footprint(&dock, style.vehicle_length, style.vehicle_width)
                    .into_iter()
                    .map(|(x, y)| Point2::new(x, y)),
            );
        }
        if pic.coded_faces.is_empty() && line.stations.is_empty() {
            keep.push(Point2::new(-EMPTY_VIEW_M, -EMPTY_VIEW_M));
            keep.push(Point2::new(EMPTY_VIEW_M, EMPTY_VIEW_M));
        }
        let (mut x0, mut x1, mut y0, mut y1) = keep.iter().fold(
            (
                f64::INFINITY,
                f64::NEG_INFINITY,
                f64::INFINITY,
                f64::NEG_INFINITY,
            ),
            |(a, b, c, d), p| (a.min(p.x), b.max(p.x), c.min(p.y), d.max(p.y)),
        );
        // The scene around it: walls behind the station, the cell's clutter.
        let r = style.reach.max(0.0);
        let (ax0, ax1, ay0, ay1) = (x0 - r, x1 + r, y0 - r, y1 + r);
        for p in &pic.points {
            if p.x >= ax0 && p.x <= ax1 && p.y >= ay0 && p.y <= ay1 {
                (x0, x1, y0, y1) = (x0.min(p.x), x1.max(p.x), y0.min(p.y), y1.max(p.y));
            }
        }
        let m = style.margin.max(0.05);
        (x0, x1, y0, y1) = (x0 - m, x1 + m, y0 - m, y1 + m);
        // Equal scale: widen the shorter side so that metres per pixel match.
        let w = PLOT_WIDTH_PX;
        let mut h = ((f64::from(w) * (y1 - y0) / (x1 - x0)).round() as u32)
            .clamp(PLOT_HEIGHT_PX.0, PLOT_HEIGHT_PX.1);
        let mpp = ((x1 - x0) / f64::from(w)).max((y1 - y0) / f64::from(h));
        h = ((y1 - y0) / mpp)
            .round()
            .clamp(f64::from(PLOT_HEIGHT_PX.0), f64::from(PLOT_HEIGHT_PX.1)) as u32;
        let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
        let (hw, hh) = (f64::from(w) * mpp / 2.0, f64::from(h) * mpp / 2.0);
        View {
            x0: cx - hw,
            x1: cx + hw,
            y0: cy - hh,
            y1: cy + hh,
            w,
            h,
        }
    }

    fn inside(&self, p: &Point2<f64>) -> bool {
        p.x >= self.x0 && p.x <= self.x1 && p.y >= self.y0 && p.y <= self.y1
    }

    /// The part of the segment a–b in view (Liang–Barsky), if any: the drawing area pins
    /// coordinates outside it to its edges, which would bend a line that leaves the view.
    fn clip(&self, a: Point2<f64>, b: Point2<f64>) -> Option<(Point2<f64>, Point2<f64>)> {
        let d = b - a;
        let (mut t0, mut t1) = (0.0f64, 1.0f64);
        for (p, q) in [
            (-d.x, a.x - self.x0),
            (d.x, self.x1 - a.x),
            (-d.y, a.y - self.y0),
            (d.y, self.y1 - a.y),
        ] {
            if p == 0.0 {
                if q < 0.0 {
                    return None;
                }
            } else if p < 0.0 {
                t0 = t0.max(q / p);
            } else {
                t1 = t1.min(q / p);
            }
        }
        (t0 <= t1).then(|| (a + d * t0, a + d * t1))
    }

    /// Width and height (m).
    fn span(&self) -> (f64, f64) {
        (self.x1 - self.x0, self.y1 - self.y0)
    }
}

/// Draws `pic` as SVG into `style.out`.
pub fn draw(style: &Style<'_>, pic: &ScanPicture) -> anyhow::Result<()> {
    render(style, pic, &View::of(style, pic))
        .with_context(|| format!("plot: drawing {}", style.out.display()))
}

/// Every layer, background first.
fn render(style: &Style<'_>, pic: &ScanPicture, view: &View) -> anyhow::Result<()> {
    let chart_w = Y_LABELS_PX + view.w + 2 * MARGIN_PX;
    let size = (
        chart_w + LEGEND_PX,
        TITLE_PX + view.h + X_LABELS_PX + 2 * MARGIN_PX,
    );
    let root = SVGBackend::new(&style.out, size).into_drawing_area();
    root.fill(&WHITE).map_err(fail)?;
    let (plot_area, legend_area) = root.split_horizontally(chart_w);
    let mut chart = frame(&plot_area, view, &title(style, pic))?;
    vehicles(&mut chart, style, pic)?;
    points(&mut chart, view, pic)?;
    straight_segments(&mut chart, view, pic)?;
    models(&mut chart, pic)?;
    coded_faces(&mut chart, view, pic)?;
    markers(&mut chart, view, pic)?;
    stations(&mut chart, view, pic)?;
    scale_bar(&mut chart, view)?;
    series_legend(&mut chart)?;
    legend_panel(&legend_area, pic)?;
    root.present().map_err(fail)?;
    Ok(())
}

/// The title: source, scanner, scan, time and the first station's correction.
fn title(style: &Style<'_>, pic: &ScanPicture) -> String {
    let line = &pic.detect;
    let mut title = format!(
        "{}  scanner {}  scan {}  {}",
        style.source, line.scanner, line.scan_number, line.timestamp
    );
    if let Some(s) = line.stations.first() {
        title.push_str(&format!(
            "  |  {}: correction dx {:+.1} mm, dy {:+.1} mm, dyaw {:+.2}°",
            s.station,
            s.correction.dx * 1e3,
            s.correction.dy * 1e3,
            s.correction.dyaw.to_degrees()
        ));
    } else {
        title.push_str("  |  no station");
    }
    title
}

/// The chart with its title, axes and grid; its plotting area is `view.w` × `view.h` pixels
/// (the title is drawn here rather than as plotters' caption, whose height plotters guesses).
fn frame<'a, 'b>(
    area: &'a DrawingArea<SVGBackend<'b>, plotters::coord::Shift>,
    view: &View,
    title: &str,
) -> anyhow::Result<Chart<'a, 'b>> {
    let (title_area, chart_area) = area.split_vertically(TITLE_PX);
    let (tw, th) = title_area.dim_in_pixel();
    title_area
        .draw(&Text::new(
            title,
            ((tw / 2) as i32, (th / 2) as i32),
            font(16, INK).pos(Pos::new(HPos::Center, VPos::Center)),
        ))
        .map_err(fail)?;
    let mut chart = ChartBuilder::on(&chart_area)
        .margin(MARGIN_PX)
        .x_label_area_size(X_LABELS_PX)
        .y_label_area_size(Y_LABELS_PX)
        .build_cartesian_2d(view.x0..view.x1, view.y0..view.y1)
        .map_err(fail)?;
    chart
        .configure_mesh()
        .x_desc("base_link x (m)")
        .y_desc("base_link y (m)")
        .light_line_style(RGBColor(235, 235, 235))
        .bold_line_style(RGBColor(215, 215, 215))
        .label_style(("sans-serif", 13))
        .draw()
        .map_err(fail)?;
    Ok(chart)
}

/// Vehicle outlines: where it stands (solid) and where it should stand (dashed, green).
fn vehicles(chart: &mut Chart<'_, '_>, style: &Style<'_>, pic: &ScanPicture) -> anyhow::Result<()> {
    let scanner = pt(pic.scanner_origin);
    chart
        .draw_series([
            PathElement::new(
                footprint(&Pose::identity(), style.vehicle_length, style.vehicle_width),
                VEHICLE.stroke_width(2),
            ),
            PathElement::new(
                nose(&Pose::identity(), style.vehicle_length),
                VEHICLE.stroke_width(1),
            ),
        ])
        .map_err(fail)?
        .label("vehicle (base_link) now")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 22, y)], VEHICLE.stroke_width(2)));
    chart
        .draw_series(std::iter::once(Circle::new(
            (scanner.x, scanner.y),
            5,
            VEHICLE.filled(),
        )))
        .map_err(fail)?;
    for s in &pic.detect.stations {
        let dock = pose_of(&s.dock_filtered);
        chart
            .draw_series(DashedLineSeries::new(
                footprint(&dock, style.vehicle_length, style.vehicle_width),
                8,
                5,
                DOCK.stroke_width(2),
            ))
            .map_err(fail)?;
        chart
            .draw_series(DashedLineSeries::new(
                nose(&dock, style.vehicle_length),
                6,
                4,
                DOCK.stroke_width(1),
            ))
            .map_err(fail)?;
    }
    Ok(())
}

/// Points, coloured by reflectivity; reflector-bit points ringed.
fn points(chart: &mut Chart<'_, '_>, view: &View, pic: &ScanPicture) -> anyhow::Result<()> {
    let pts: Vec<_> = pic
        .points
        .iter()
        .filter(|p| view.inside(&Point2::new(p.x, p.y)))
        .take(MAX_POINTS)
        .collect();
    chart
        .draw_series(
            pts.iter()
                .map(|p| Circle::new((p.x, p.y), 3, reflectivity_colour(p.reflectivity).filled())),
        )
        .map_err(fail)?;
    chart
        .draw_series(
            pts.iter()
                .filter(|p| p.reflector)
                .map(|p| Circle::new((p.x, p.y), 5, RING.stroke_width(1))),
        )
        .map_err(fail)?
        .label("reflector bit set")
        .legend(|(x, y)| Circle::new((x + 11, y), 5, RING.stroke_width(1)));
    Ok(())
}

/// All straight segments.
fn straight_segments(
    chart: &mut Chart<'_, '_>,
    view: &View,
    pic: &ScanPicture,
) -> anyhow::Result<()> {
    chart
        .draw_series(
            pic.straight_segments
                .iter()
                .filter_map(|s| view.clip(pt(s.from), pt(s.to)))
                .map(|(a, b)| {
                    PathElement::new(vec![(a.x, a.y), (b.x, b.y)], SEGMENT.stroke_width(1))
                }),
        )
        .map_err(fail)?
        .label("straight segment")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 22, y)], SEGMENT.stroke_width(1)));
    Ok(())
}

/// Station model faces under the fitted pose (thin, dashed) — the fit against the points.
fn models(chart: &mut Chart<'_, '_>, pic: &ScanPicture) -> anyhow::Result<()> {
    for model in &pic.models {
        for m in &model.markers {
            for mf in &m.faces {
                let (a, b) = (pt(mf.from), pt(mf.to));
                chart
                    .draw_series(DashedLineSeries::new(
                        vec![(a.x, a.y), (b.x, b.y)],
                        4,
                        3,
                        STATION.stroke_width(1),
                    ))
                    .map_err(fail)?;
            }
        }
    }
    Ok(())
}

/// Coded faces: each sub-face in the colour of its bit, the bits and the code beside it.
fn coded_faces(chart: &mut Chart<'_, '_>, view: &View, pic: &ScanPicture) -> anyhow::Result<()> {
    let scanner = pt(pic.scanner_origin);
    let (vw, vh) = view.span();
    for face in &pic.coded_faces {
        let (from, to) = (pt(face.from), pt(face.to));
        let d = to - from;
        let len = d.norm();
        if len <= 0.0 {
            continue;
        }
        // Sub-face k lies between boundaries k and k+1 and carries the k-th bit read.
        for (w, bit) in face.subfaces.windows(2).zip(face.bits.chars()) {
            let (a, b) = (pt(w[0]), pt(w[1]));
            let c = if bit == '1' { BIT1 } else { BIT0 };
            chart
                .draw_series(std::iter::once(PathElement::new(
                    vec![(a.x, a.y), (b.x, b.y)],
                    c.stroke_width(5),
                )))
                .map_err(fail)?;
        }
        // The `from` end (most significant bit) gets a dot.
        chart
            .draw_series(std::iter::once(Circle::new(
                (from.x, from.y),
                4,
                INK.filled(),
            )))
            .map_err(fail)?;
        // Label on the scanner's side of the face, 6 % of the view away.
        let mid = nalgebra::center(&from, &to);
        let mut n = Vector2::new(-d.y, d.x) / len;
        if n.dot(&(scanner - mid)) < 0.0 {
            n = -n;
        }
        let at = mid + n * (0.06 * vw.min(vh));
        let tag = match face.assignment {
            Some(_) => format!("{} = {}", face.bits, face.code),
            None => format!("{} = {} (unpaired)", face.bits, face.code),
        };
        // Anchor the text on the side away from the face so it never covers it.
        let h = if n.x < -0.3 {
            HPos::Right
        } else if n.x > 0.3 {
            HPos::Left
        } else {
            HPos::Center
        };
        let v = if n.y > 0.3 {
            VPos::Bottom
        } else if n.y < -0.3 {
            VPos::Top
        } else {
            VPos::Center
        };
        chart
            .draw_series(std::iter::once(Text::new(
                tag,
                (at.x, at.y),
                font(14, INK).pos(Pos::new(h, v)),
            )))
            .map_err(fail)?;
    }
    Ok(())
}

/// Markers: centre and name.
fn markers(chart: &mut Chart<'_, '_>, view: &View, pic: &ScanPicture) -> anyhow::Result<()> {
    let (vw, vh) = view.span();
    for mk in &pic.detect.markers {
        chart
            .draw_series(std::iter::once(Cross::new(
                (mk.x, mk.y),
                7,
                STATION.stroke_width(3),
            )))
            .map_err(fail)?;
        chart
            .draw_series(std::iter::once(Text::new(
                format!("{}/{}", mk.station, mk.marker),
                (mk.x + 0.01 * vw, mk.y - 0.01 * vh),
                font(15, STATION),
            )))
            .map_err(fail)?;
    }
    Ok(())
}

/// An arrow from `pose`'s origin along its x axis (or y axis), `len` long: shaft, then the
/// two barbs.
fn arrow(pose: &Pose, len: f64, along_y: bool) -> Vec<(f64, f64)> {
    let dir = if along_y {
        Vector2::new(0.0, 1.0)
    } else {
        Vector2::new(1.0, 0.0)
    };
    let side = Vector2::new(-dir.y, dir.x);
    let tip = pose * (Point2::origin() + dir * len);
    let l = pose * (Point2::origin() + dir * (len * 0.8) + side * (len * 0.1));
    let r = pose * (Point2::origin() + dir * (len * 0.8) - side * (len * 0.1));
    let o = pose * Point2::origin();
    vec![
        (o.x, o.y),
        (tip.x, tip.y),
        (l.x, l.y),
        (tip.x, tip.y),
        (r.x, r.y),
    ]
}

/// Station frame (x axis long, y axis short), its name and fit, and the docking pose arrow.
fn stations(chart: &mut Chart<'_, '_>, view: &View, pic: &ScanPicture) -> anyhow::Result<()> {
    let (vw, vh) = view.span();
    let axis = 0.08 * vw.min(vh);
    for s in &pic.detect.stations {
        let pose = pose_of(&s.pose);
        chart
            .draw_series([
                PathElement::new(arrow(&pose, axis, false), STATION.stroke_width(2)),
                PathElement::new(arrow(&pose, axis * 0.6, true), STATION.stroke_width(2)),
            ])
            .map_err(fail)?;
        for (label, at) in [
            ("x", Point2::new(axis * 1.15, 0.0)),
            ("y", Point2::new(0.0, axis * 0.75)),
        ] {
            let p = pose * at;
            chart
                .draw_series(std::iter::once(Text::new(
                    label,
                    (p.x, p.y),
                    font(14, STATION).pos(Pos::new(HPos::Center, VPos::Center)),
                )))
                .map_err(fail)?;
        }
        let o = pose * Point2::new(-axis * 0.3, -axis * 0.3);
        chart
            .draw_series(std::iter::once(Text::new(
                format!(
                    "{} (rms {:.1} mm, {} pts)",
                    s.station,
                    s.rms * 1e3,
                    s.points
                ),
                (o.x, o.y),
                font(15, STATION),
            )))
            .map_err(fail)?;
        let dock = pose_of(&s.dock_filtered);
        chart
            .draw_series(std::iter::once(PathElement::new(
                arrow(&dock, axis, false),
                DOCK.stroke_width(3),
            )))
            .map_err(fail)?;
        let at = dock * Point2::new(axis * 1.1, 0.0);
        chart
            .draw_series(std::iter::once(Text::new(
                "dock",
                (at.x, at.y),
                font(15, DOCK),
            )))
            .map_err(fail)?;
    }
    Ok(())
}

/// Scale bar: a round length near a fifth of the view, bottom left.
fn scale_bar(chart: &mut Chart<'_, '_>, view: &View) -> anyhow::Result<()> {
    let (vw, vh) = view.span();
    let target = vw / 5.0;
    let bar = [0.05, 0.1, 0.2, 0.25, 0.5, 1.0, 2.0, 5.0, 10.0]
        .into_iter()
        .rfind(|b| *b <= target)
        .unwrap_or(0.05);
    let (bx, by) = (view.x0 + 0.04 * vw, view.y0 + 0.05 * vh);
    let tick = 0.01 * vh;
    chart
        .draw_series([
            PathElement::new(vec![(bx, by), (bx + bar, by)], INK.stroke_width(4)),
            PathElement::new(vec![(bx, by - tick), (bx, by + tick)], INK.stroke_width(2)),
            PathElement::new(
                vec![(bx + bar, by - tick), (bx + bar, by + tick)],
                INK.stroke_width(2),
            ),
        ])
        .map_err(fail)?;
    chart
        .draw_series(std::iter::once(Text::new(
            if bar >= 1.0 {
                format!("{bar} m")
            } else {
                format!("{:.0} cm", bar * 100.0)
            },
            (bx, by + 0.025 * vh),
            font(14, INK),
        )))
        .map_err(fail)?;
    Ok(())
}

/// The series legend, with entries for what has no series of its own.
fn series_legend<'a, 'b: 'a>(chart: &mut Chart<'a, 'b>) -> anyhow::Result<()> {
    for (label, c) in [
        ("coded sub-face, bit 1", BIT1),
        ("coded sub-face, bit 0", BIT0),
    ] {
        chart
            .draw_series(std::iter::empty::<PathElement<(f64, f64)>>())
            .map_err(fail)?
            .label(label)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 22, y)], c.stroke_width(5)));
    }
    chart
        .draw_series(std::iter::empty::<PathElement<(f64, f64)>>())
        .map_err(fail)?
        .label("station model under the fit")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 22, y)], STATION.stroke_width(1)));
    chart
        .draw_series(std::iter::empty::<PathElement<(f64, f64)>>())
        .map_err(fail)?
        .label("docking pose (filtered), vehicle there")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 22, y)], DOCK.stroke_width(3)));
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.9))
        .border_style(INK)
        .label_font(("sans-serif", 13))
        .draw()
        .map_err(fail)?;
    Ok(())
}

/// The legend panel: the reflectivity scale, what was found and the poses.
fn legend_panel(
    area: &DrawingArea<SVGBackend<'_>, plotters::coord::Shift>,
    pic: &ScanPicture,
) -> anyhow::Result<()> {
    let line = &pic.detect;
    let lx = 10;
    let mut ly = TITLE_PX as i32;
    area.draw(&Text::new("reflectivity (raw)", (lx, ly), font(15, INK)))
        .map_err(fail)?;
    ly += 22;
    for k in 0..=10u8 {
        let r = k.saturating_mul(25).saturating_add(k / 2);
        area.draw(&Rectangle::new(
            [
                (lx + i32::from(k) * 22, ly),
                (lx + i32::from(k) * 22 + 20, ly + 16),
            ],
            reflectivity_colour(r).filled(),
        ))
        .map_err(fail)?;
    }
    ly += 20;
    area.draw(&Text::new("0", (lx, ly), font(12, INK)))
        .map_err(fail)?;
    area.draw(&Text::new("255", (lx + 220, ly), font(12, INK)))
        .map_err(fail)?;
    ly += 30;
    let threshold = match &pic.threshold {
        None => "threshold: none (no face-length segment)".to_owned(),
        Some(t) => match t.value {
            Some(v) => format!("threshold {v:.1} ({}, {})", t.kind, t.statistic),
            None => format!("threshold: {}", t.kind),
        },
    };
    let mut lines = vec![
        format!(
            "{} points, {} beams, {} segments",
            pic.points.len(),
            pic.beams,
            pic.straight_segments.len()
        ),
        format!("{} coded faces, {}", pic.coded_faces.len(), threshold),
        format!(
            "{} marker(s), {} station(s)",
            line.markers.len(),
            line.stations.len()
        ),
        "bits read most significant first".to_owned(),
        "from the dotted end of each face".to_owned(),
    ];
    for s in &line.stations {
        lines.push(format!(
            "{} pose x {:.3} y {:.3} yaw {:.2}°",
            s.station,
            s.pose.x,
            s.pose.y,
            s.pose.yaw.to_degrees()
        ));
        lines.push(format!(
            "dock (filtered) x {:.3} y {:.3} yaw {:.2}°",
            s.dock_filtered.x,
            s.dock_filtered.y,
            s.dock_filtered.yaw.to_degrees()
        ));
    }
    for l in lines {
        area.draw(&Text::new(l, (lx, ly), font(13, INK)))
            .map_err(fail)?;
        ly += 20;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reflectivity_colours_run_from_blue_to_red() {
        let lo = reflectivity_colour(0);
        let hi = reflectivity_colour(255);
        assert!(lo.2 > lo.0, "dull is blue");
        assert!(hi.0 > hi.2, "tape is red");
        assert_ne!(reflectivity_colour(128), reflectivity_colour(200));
    }

    #[test]
    fn footprint_is_closed_and_faces_forward() {
        let v = footprint(&Pose::identity(), 0.8, 0.6);
        assert_eq!(v.len(), 5);
        assert_eq!(v[0], v[4]);
        let n = nose(&Pose::identity(), 0.8);
        assert!((n[1].0 - 0.4).abs() < 1e-12 && n[1].1.abs() < 1e-12);
    }
}

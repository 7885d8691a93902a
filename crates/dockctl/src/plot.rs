//! `dockctl plot --config FILE CAPTURE.pcap [--scan N] -o out.svg` and
//! `dockctl plot --addr [HOST:PORT] [--scanner NAME] -o out.svg`: one scan as a picture.
//!
//! Both draw a `dock_api::ScanPicture` with the same [`draw`]. Offline, the capture runs
//! through the very `dock_api::pipeline::Pipeline` `dockctl detect` runs (same reassembly, same
//! clock, same moving average), so the station pose, docking pose and correction drawn are
//! those of detect line N, and the picture is built from that line and the same detector's
//! features of the same decoded scan (`ScanPicture::new`). Live, the daemon's `scan` method
//! builds the picture of its scanner's latest scan with the same `ScanPicture::new`.
//!
//! Drawn in base_link (x right, y up, metres, equal scale), bottom up: the vehicle's outline
//! where it stands and where it should stand, every straight segment, each coded face's
//! sub-faces as bars in the colours of the bits read beside the face, the points coloured by
//! reflectivity (over faint rings where the device set its reflector bit), then over them the
//! station model's faces under the fitted pose, the marker centres, the station frame and the
//! docking pose, and last the labels, each placed clear of points, lines and other labels. The
//! view holds the vehicle, the faces and the stations and the points within `--reach` of
//! them (the wall behind the station); the panel beside it holds the reflectivity scale, a
//! scale bar, the key and the numbers.

use std::cell::RefCell;
use std::net::SocketAddr;
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, bail};
use capture::CaptureReader;
use dock_api::ScanPicture;
use dock_api::prelude::ScanPictureExt;
use dock_api::{Pipeline, to_scan};
use dock_detect::Pose;
use nalgebra::{Isometry2, Point2, Vector2};
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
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
    /// Live: a running dockd's API address, HOST:PORT or its Unix socket's path (`--addr`
    /// alone: 127.0.0.1:7070, the API's default); draws the latest scan of `--scanner`.
    #[arg(
        long,
        value_name = "HOST:PORT|PATH",
        num_args = 0..=1,
        default_missing_value = "127.0.0.1:7070"
    )]
    pub addr: Option<String>,
    /// Live: which scanner (needed when the daemon has more than one).
    #[arg(long, value_name = "NAME", requires = "addr")]
    pub scanner: Option<String>,
    /// The SVG file to write; `-` writes it to standard output.
    #[arg(long, short = 'o', value_name = "FILE")]
    pub out: PathBuf,
    /// Length (m) of the vehicle outline drawn, along base_link x.
    #[arg(long, value_name = "M", default_value_t = 0.85)]
    pub vehicle_length: f64,
    /// Width (m) of the vehicle outline drawn, along base_link y.
    #[arg(long, value_name = "M", default_value_t = 0.58)]
    pub vehicle_width: f64,
    /// How far (m) beyond the vehicle, the coded faces and the stations scan points still
    /// widen the view (the back wall, the cell around the station); points further out are
    /// not drawn.
    #[arg(long, value_name = "M", default_value_t = 2.0)]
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
    let written = if to_stdout(&args.out) {
        "standard output".to_string()
    } else {
        args.out.display().to_string()
    };
    eprintln!(
        "plot: wrote {written} ({what}, scanner {}, scan {}, {} station(s))",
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
                .scanner_for(d.dst.port(), SocketAddr::V4(d.src)))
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
    crate::scans::read_outcome(read_error, "plot", &path, &mut std::io::stderr().lock())?;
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
    let picture = crate::client::scan_picture(addr, scanner)?;
    let what = match picture.age_ms {
        Some(ms) => format!("latest scan, {ms} ms old"),
        None => "latest scan".to_string(),
    };
    Ok((picture, format!("dockd {addr}"), what))
}

fn pose_of(p: &dock_api::json::PoseJson) -> Pose {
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

    /// Metres per pixel (the same along both axes).
    fn mpp(&self) -> f64 {
        (self.x1 - self.x0) / f64::from(self.w)
    }
}

/// Whether `-o` names standard output (`-`).
fn to_stdout(out: &Path) -> bool {
    out.as_os_str() == "-"
}

/// Draws `pic` as SVG into `style.out` (standard output for `-`).
pub fn draw(style: &Style<'_>, pic: &ScanPicture) -> anyhow::Result<()> {
    let mut svg = String::new();
    render(style, pic, &View::of(style, pic), &mut svg)
        .with_context(|| format!("plot: drawing {}", style.out.display()))?;
    if to_stdout(style.out) {
        // A closed pipe (`| head`) is an io::Error that `main` ends quietly.
        return crate::out::Out::stdout().line(&svg);
    }
    std::fs::write(style.out, svg).with_context(|| format!("plot: writing {}", style.out.display()))
}

/// Every layer, bottom up: the vehicle outlines and segments, the bits beside the faces, the
/// points, then what was fitted to them, then the labels, placed clear of all that.
fn render(
    style: &Style<'_>,
    pic: &ScanPicture,
    view: &View,
    svg: &mut String,
) -> anyhow::Result<()> {
    let chart_w = Y_LABELS_PX + view.w + 2 * MARGIN_PX;
    let size = (
        chart_w + LEGEND_PX,
        TITLE_PX + view.h + X_LABELS_PX + 2 * MARGIN_PX,
    );
    let root = SVGBackend::with_string(svg, size).into_drawing_area();
    root.fill(&WHITE).map_err(fail)?;
    let (plot_area, legend_area) = root.split_horizontally(chart_w);
    let mut chart = frame(&plot_area, view, &title(style, pic))?;
    let marks = Marks::of(style, view, pic);
    draw_vehicles(&mut chart, &marks)?;
    draw_straight_segments(&mut chart, view, pic)?;
    draw_bits(&mut chart, &marks)?;
    draw_points(&mut chart, view, pic)?;
    draw_models(&mut chart, pic)?;
    draw_poses(&mut chart, &marks)?;
    draw_labels(&mut chart, &labels(view, pic, &marks))?;
    legend_panel(&legend_area, view, pic)?;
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
        .light_line_style(RGBColor(245, 245, 245))
        .bold_line_style(RGBColor(225, 225, 225))
        .label_style(("sans-serif", 13))
        .draw()
        .map_err(fail)?;
    Ok(chart)
}

/// A polyline in base_link (m).
type Line = Vec<(f64, f64)>;

/// The geometry of the vehicle, bit and pose marks, worked out once: the layers draw it and
/// the labels keep clear of it.
#[derive(Debug, Default)]
struct Marks {
    /// The vehicle's outline and nose where it stands.
    vehicle: [Line; 2],
    /// The scanner's origin.
    scanner: Point2<f64>,
    /// Per station: the vehicle's outline and nose at the filtered docking pose.
    docked: Vec<[Line; 2]>,
    /// Each coded sub-face as a bar beside its face (on the scanner's side), with its bit.
    bars: Vec<(Point2<f64>, Point2<f64>, bool)>,
    /// The most significant end of each coded face's bar.
    msb: Vec<Point2<f64>>,
    /// Per station: its x axis, its y axis, the docking pose's arrow.
    arrows: Vec<[Line; 3]>,
    /// Length of a station's x axis arrow (m).
    axis: f64,
}

impl Marks {
    fn of(style: &Style<'_>, view: &View, pic: &ScanPicture) -> Marks {
        let (len, wid) = (style.vehicle_length, style.vehicle_width);
        let here = Pose::identity();
        let scanner = pt(pic.scanner_origin);
        let mut marks = Marks {
            vehicle: [footprint(&here, len, wid), nose(&here, len)],
            scanner,
            axis: axis_length(view, pic),
            ..Marks::default()
        };
        for s in &pic.detect.stations {
            let dock = pose_of(&s.dock_filtered);
            marks
                .docked
                .push([footprint(&dock, len, wid), nose(&dock, len)]);
            let pose = pose_of(&s.pose);
            marks.arrows.push([
                arrow(&pose, marks.axis, false),
                arrow(&pose, marks.axis * 0.6, true),
                arrow(&dock, marks.axis, false),
            ]);
        }
        let offset = BAR_OFFSET_PX * view.mpp();
        for face in &pic.coded_faces {
            let Some(n) = normal_towards(pt(face.from), pt(face.to), scanner) else {
                continue;
            };
            // Sub-face k lies between boundaries k and k+1 and carries the k-th bit read.
            for (w, bit) in face.subfaces.windows(2).zip(face.bits.chars()) {
                marks
                    .bars
                    .push((pt(w[0]) + n * offset, pt(w[1]) + n * offset, bit == '1'));
            }
            if let Some(first) = face.subfaces.first() {
                marks.msb.push(pt(*first) + n * offset);
            }
        }
        marks
    }

    /// Every line drawn, as segments, for the labels to avoid.
    fn segments(&self) -> Vec<(Point2<f64>, Point2<f64>)> {
        let lines = self
            .vehicle
            .iter()
            .chain(self.docked.iter().flatten())
            .chain(self.arrows.iter().flatten());
        let mut out: Vec<_> = lines
            .flat_map(|l| l.windows(2))
            .map(|w| (Point2::new(w[0].0, w[0].1), Point2::new(w[1].0, w[1].1)))
            .collect();
        out.extend(self.bars.iter().map(|&(a, b, _)| (a, b)));
        out
    }
}

/// Length of the station axes' arrows: `AXIS_PX`, but short of the model's faces (3/5 of the
/// way from a station's origin to the nearest face end) so that they point at, not into, them.
fn axis_length(view: &View, pic: &ScanPicture) -> f64 {
    let nearest = pic
        .detect
        .stations
        .iter()
        .flat_map(|s| {
            let o = Point2::new(s.pose.x, s.pose.y);
            pic.models
                .iter()
                .filter(move |m| m.station == s.station)
                .flat_map(|m| &m.markers)
                .flat_map(|m| &m.faces)
                .flat_map(move |f| [(pt(f.from) - o).norm(), (pt(f.to) - o).norm()])
        })
        .fold(f64::INFINITY, f64::min);
    (AXIS_PX * view.mpp()).min(0.6 * nearest)
}

/// The unit normal of the line a–b on the side of `towards` (None for a point).
fn normal_towards(a: Point2<f64>, b: Point2<f64>, towards: Point2<f64>) -> Option<Vector2<f64>> {
    let d = b - a;
    let len = d.norm();
    if len <= 0.0 {
        return None;
    }
    let n = Vector2::new(-d.y, d.x) / len;
    Some(if n.dot(&(towards - nalgebra::center(&a, &b))) < 0.0 {
        -n
    } else {
        n
    })
}

/// Gap between a coded face and the bars of its bits (px).
const BAR_OFFSET_PX: f64 = 7.0;
/// Half-size of a marker centre's cross (px).
const CROSS_PX: f64 = 6.0;
/// Length of a station's x axis arrow (px).
const AXIS_PX: f64 = 60.0;

fn path(l: &[(f64, f64)]) -> Line {
    l.to_vec()
}

/// Vehicle outlines: where it stands (solid) and where it should stand (dashed, green).
fn draw_vehicles(chart: &mut Chart<'_, '_>, marks: &Marks) -> anyhow::Result<()> {
    let [outline, nose] = &marks.vehicle;
    chart
        .draw_series([
            PathElement::new(path(outline), VEHICLE.stroke_width(2)),
            PathElement::new(path(nose), VEHICLE.stroke_width(1)),
        ])
        .map_err(fail)?;
    chart
        .draw_series(std::iter::once(Circle::new(
            (marks.scanner.x, marks.scanner.y),
            4,
            VEHICLE.filled(),
        )))
        .map_err(fail)?;
    for [outline, nose] in &marks.docked {
        chart
            .draw_series(DashedLineSeries::new(
                path(outline),
                8,
                5,
                DOCK.mix(0.8).stroke_width(2),
            ))
            .map_err(fail)?;
        chart
            .draw_series(DashedLineSeries::new(
                path(nose),
                6,
                4,
                DOCK.mix(0.8).stroke_width(1),
            ))
            .map_err(fail)?;
    }
    Ok(())
}

/// All straight segments, thin and light.
fn draw_straight_segments(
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
        .map_err(fail)?;
    Ok(())
}

/// The bits read: each sub-face as a bar in its bit's colour beside the face, so that the
/// face's points stay in sight, and a dot at the most significant end.
fn draw_bits(chart: &mut Chart<'_, '_>, marks: &Marks) -> anyhow::Result<()> {
    chart
        .draw_series(marks.bars.iter().map(|&(a, b, one)| {
            let c = if one { BIT1 } else { BIT0 };
            PathElement::new(vec![(a.x, a.y), (b.x, b.y)], c.mix(0.75).stroke_width(5))
        }))
        .map_err(fail)?;
    chart
        .draw_series(
            marks
                .msb
                .iter()
                .map(|p| Circle::new((p.x, p.y), 3, INK.filled())),
        )
        .map_err(fail)?;
    Ok(())
}

/// Points, coloured by reflectivity, over faint rings where the reflector bit is set.
fn draw_points(chart: &mut Chart<'_, '_>, view: &View, pic: &ScanPicture) -> anyhow::Result<()> {
    let pts: Vec<_> = pic
        .points
        .iter()
        .filter(|p| view.inside(&Point2::new(p.x, p.y)))
        .take(MAX_POINTS)
        .collect();
    chart
        .draw_series(
            pts.iter()
                .filter(|p| p.reflector)
                .map(|p| Circle::new((p.x, p.y), 4, RING.mix(0.45).stroke_width(1))),
        )
        .map_err(fail)?;
    chart
        .draw_series(
            pts.iter()
                .map(|p| Circle::new((p.x, p.y), 2, reflectivity_colour(p.reflectivity).filled())),
        )
        .map_err(fail)?;
    Ok(())
}

/// Over the points: the station model's faces under the fitted pose (dashed) — the fit
/// against the points — and the marker centres found.
fn draw_models(chart: &mut Chart<'_, '_>, pic: &ScanPicture) -> anyhow::Result<()> {
    for model in &pic.models {
        for m in &model.markers {
            for mf in &m.faces {
                chart
                    .draw_series(DashedLineSeries::new(
                        vec![(mf.from[0], mf.from[1]), (mf.to[0], mf.to[1])],
                        6,
                        3,
                        STATION.stroke_width(2),
                    ))
                    .map_err(fail)?;
            }
        }
    }
    chart
        .draw_series(
            pic.detect
                .markers
                .iter()
                .map(|mk| Cross::new((mk.x, mk.y), CROSS_PX as i32, STATION.stroke_width(2))),
        )
        .map_err(fail)?;
    Ok(())
}

/// An arrow from `pose`'s origin along its x axis (or y axis), `len` long: shaft, then the
/// two barbs.
fn arrow(pose: &Pose, len: f64, along_y: bool) -> Line {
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

/// On top: each station's frame (x axis long, y axis short) and its docking pose's arrow.
fn draw_poses(chart: &mut Chart<'_, '_>, marks: &Marks) -> anyhow::Result<()> {
    for [x, y, dock] in &marks.arrows {
        chart
            .draw_series([
                PathElement::new(path(x), STATION.stroke_width(2)),
                PathElement::new(path(y), STATION.stroke_width(2)),
                PathElement::new(path(dock), DOCK.stroke_width(3)),
            ])
            .map_err(fail)?;
    }
    Ok(())
}

/// A text's box in base_link (m): centre and half extents.
#[derive(Clone, Copy, Debug)]
struct TextBox {
    c: Point2<f64>,
    hw: f64,
    hh: f64,
}

/// Average advance of a sans-serif glyph (em), and the em of a plotters font of `px` pixels
/// (its SVG backend writes `font-size` as px / 1.24).
const GLYPH_EM: f64 = 0.6;
const EM_PER_PX: f64 = 1.0 / 1.24;

impl TextBox {
    /// The box `text` in a `px` font takes at `mpp` metres per pixel, centred on the origin.
    fn of(text: &str, px: u32, mpp: f64) -> TextBox {
        let em = f64::from(px) * EM_PER_PX * mpp;
        TextBox {
            c: Point2::origin(),
            hw: text.chars().count() as f64 * GLYPH_EM * em / 2.0,
            hh: 0.6 * em,
        }
    }

    fn grown(self, by: f64) -> TextBox {
        TextBox {
            hw: self.hw + by,
            hh: self.hh + by,
            ..self
        }
    }

    fn contains(&self, p: &Point2<f64>) -> bool {
        (p.x - self.c.x).abs() <= self.hw && (p.y - self.c.y).abs() <= self.hh
    }

    fn overlaps(&self, o: &TextBox) -> bool {
        (self.c.x - o.c.x).abs() < self.hw + o.hw && (self.c.y - o.c.y).abs() < self.hh + o.hh
    }

    /// The box as a view, to clip segments against.
    fn as_view(&self) -> View {
        View {
            x0: self.c.x - self.hw,
            x1: self.c.x + self.hw,
            y0: self.c.y - self.hh,
            y1: self.c.y + self.hh,
            w: 1,
            h: 1,
        }
    }
}

/// A label to draw, centred on `at`.
#[derive(Debug)]
struct Label {
    text: String,
    px: u32,
    colour: RGBColor,
    at: Point2<f64>,
}

/// Where labels may go: clear of the points, of every line drawn, of the labels placed so far
/// and inside the view.
#[derive(Debug)]
struct Layout {
    view: View,
    points: Vec<Point2<f64>>,
    segments: Vec<(Point2<f64>, Point2<f64>)>,
    placed: Vec<TextBox>,
}

/// Distances tried between a label and what it names (px), nearest first.
const LABEL_GAPS_PX: [f64; 8] = [5.0, 10.0, 16.0, 24.0, 36.0, 52.0, 76.0, 110.0];
/// What a label's position costs: per point and per line under it, per label it overlaps, for
/// leaving the view; per pixel from what it names and per degree from the side it prefers.
const COST_POINT: f64 = 40.0;
const COST_LINE: f64 = 400.0;
const COST_LABEL: f64 = 1e4;
const COST_OUTSIDE: f64 = 1e6;
const COST_PER_PX: f64 = 1.0;
const COST_PER_DEGREE: f64 = 0.25;

impl Layout {
    fn new(view: &View, pic: &ScanPicture, marks: &Marks) -> Layout {
        let mut points: Vec<Point2<f64>> = pic
            .points
            .iter()
            .map(|p| Point2::new(p.x, p.y))
            .filter(|p| view.inside(p))
            .take(MAX_POINTS)
            .collect();
        points.extend(&marks.msb);
        points.push(marks.scanner);
        // The marker crosses are kept clear like labels.
        let cross = CROSS_PX * view.mpp();
        let placed = pic
            .detect
            .markers
            .iter()
            .map(|m| TextBox {
                c: Point2::new(m.x, m.y),
                hw: cross,
                hh: cross,
            })
            .collect();
        let mut segments = marks.segments();
        segments.extend(pic.coded_faces.iter().map(|f| (pt(f.from), pt(f.to))));
        for model in &pic.models {
            for m in &model.markers {
                segments.extend(m.faces.iter().map(|f| (pt(f.from), pt(f.to))));
            }
        }
        segments.extend(
            pic.straight_segments
                .iter()
                .filter_map(|s| view.clip(pt(s.from), pt(s.to))),
        );
        Layout {
            view: *view,
            points,
            segments,
            placed,
        }
    }

    /// How bad a label in box `b` would be, before the preferences.
    fn cost(&self, b: &TextBox) -> f64 {
        let v = &self.view;
        let pad = 2.0 * v.mpp();
        let g = b.grown(pad);
        let mut cost = 0.0;
        if g.c.x - g.hw < v.x0 || g.c.x + g.hw > v.x1 || g.c.y - g.hh < v.y0 || g.c.y + g.hh > v.y1
        {
            cost += COST_OUTSIDE;
        }
        let hit = g.grown(pad);
        cost += COST_POINT * self.points.iter().filter(|p| hit.contains(p)).count() as f64;
        // Lines are up to 5 px wide: keep their middle twice the padding away.
        let clip = g.grown(pad).as_view();
        cost += COST_LINE
            * self
                .segments
                .iter()
                .filter(|(p, q)| clip.clip(*p, *q).is_some())
                .count() as f64;
        cost + COST_LABEL * self.placed.iter().filter(|o| o.overlaps(&g)).count() as f64
    }

    /// A label for what is at `at`, beside it towards `prefer` if that side is clear, else
    /// on the clearest side nearby.
    fn place(
        &mut self,
        text: String,
        px: u32,
        colour: RGBColor,
        at: Point2<f64>,
        prefer: Vector2<f64>,
    ) -> Label {
        let mpp = self.view.mpp();
        let size = TextBox::of(&text, px, mpp);
        let base = prefer
            .try_normalize(1e-12)
            .unwrap_or_else(|| Vector2::new(0.0, 1.0));
        let mut best: Option<(f64, TextBox)> = None;
        for gap in LABEL_GAPS_PX {
            for step in -6i32..6 {
                let deg = f64::from(step * 30);
                let (s, c) = deg.to_radians().sin_cos();
                let u = Vector2::new(c * base.x - s * base.y, s * base.x + c * base.y);
                // The box's side (or corner) nearest `at` lies `gap` px from it along u.
                let k = u.x.abs().max(u.y.abs());
                let centre =
                    at + u * (gap * mpp) + Vector2::new(u.x / k * size.hw, u.y / k * size.hh);
                let b = TextBox { c: centre, ..size };
                let score = self.cost(&b) + COST_PER_PX * gap + COST_PER_DEGREE * deg.abs();
                if best.as_ref().is_none_or(|(s, _)| score < *s) {
                    best = Some((score, b));
                }
            }
        }
        let b = best.map_or(TextBox { c: at, ..size }, |(_, b)| b);
        self.placed.push(b);
        Label {
            text,
            px,
            colour,
            at: b.c,
        }
    }
}

/// The mean of a station model's face midpoints: what "outward" is measured from.
fn model_centre(pic: &ScanPicture, station: &str) -> Option<Point2<f64>> {
    let mids: Vec<Point2<f64>> = pic
        .models
        .iter()
        .filter(|m| m.station == station)
        .flat_map(|m| &m.markers)
        .flat_map(|m| &m.faces)
        .map(|f| nalgebra::center(&pt(f.from), &pt(f.to)))
        .collect();
    (!mids.is_empty()).then(|| {
        let sum = mids.iter().fold(Vector2::zeros(), |s, p| s + p.coords);
        Point2::from(sum / mids.len() as f64)
    })
}

/// Every label, placed: the axis letters beyond their arrows' tips, then each coded face's bits and
/// code outward from its station along the face normal (unpaired faces: towards the
/// scanner), the markers' names outward from their station, the stations' fits behind them
/// and "dock" beside the docking pose's arrow.
fn labels(view: &View, pic: &ScanPicture, marks: &Marks) -> Vec<Label> {
    let mut lay = Layout::new(view, pic, marks);
    let mut out = Vec::new();
    let axis = marks.axis;
    for s in &pic.detect.stations {
        let pose = pose_of(&s.pose);
        let (x, y) = (pose.rotation * Vector2::x(), pose.rotation * Vector2::y());
        let o = pose * Point2::origin();
        out.push(lay.place("x".to_owned(), 14, STATION, o + x * axis, x));
        out.push(lay.place("y".to_owned(), 14, STATION, o + y * axis * 0.6, y));
    }
    for face in &pic.coded_faces {
        let (a, b) = (pt(face.from), pt(face.to));
        let Some(n) = normal_towards(a, b, marks.scanner) else {
            continue;
        };
        let mid = nalgebra::center(&a, &b);
        let centre = face
            .assignment
            .as_ref()
            .and_then(|r| model_centre(pic, &r.station));
        let prefer = match centre.map(|c| n.dot(&(mid - c))) {
            Some(k) if k.abs() > 0.01 => n * k.signum(),
            _ => n,
        };
        let tag = match face.assignment {
            Some(_) => format!("{} = {}", face.bits, face.code),
            None => format!("{} = {} (unpaired)", face.bits, face.code),
        };
        out.push(lay.place(tag, 14, INK, mid, prefer));
    }
    for mk in &pic.detect.markers {
        let at = Point2::new(mk.x, mk.y);
        let centre = model_centre(pic, &mk.station).unwrap_or(marks.scanner);
        let name = format!("{}/{}", mk.station, mk.marker);
        out.push(lay.place(name, 15, STATION, at, at - centre));
    }
    for s in &pic.detect.stations {
        let pose = pose_of(&s.pose);
        let fit = format!(
            "{} (rms {:.1} mm, {} pts)",
            s.station,
            s.rms * 1e3,
            s.points
        );
        let behind = pose.rotation * Vector2::new(0.0, 1.0);
        out.push(lay.place(fit, 15, STATION, pose * Point2::origin(), behind));
        let dock = pose_of(&s.dock_filtered);
        let at = dock * Point2::new(axis * 0.5, 0.0);
        let side = dock.rotation * Vector2::new(0.0, 1.0);
        out.push(lay.place("dock".to_owned(), 15, DOCK, at, side));
    }
    out
}

/// The labels, over everything else.
fn draw_labels(chart: &mut Chart<'_, '_>, labels: &[Label]) -> anyhow::Result<()> {
    chart
        .draw_series(labels.iter().map(|l| {
            Text::new(
                l.text.clone(),
                (l.at.x, l.at.y),
                font(l.px, l.colour).pos(Pos::new(HPos::Center, VPos::Center)),
            )
        }))
        .map_err(fail)?;
    Ok(())
}

/// A sample in the legend panel's key.
#[derive(Clone, Copy, Debug)]
enum Mark {
    Line(RGBColor, u32),
    Dashed(RGBColor, u32),
    Dot(RGBColor, u32),
    Ring,
    Cross,
}

/// The key: one sample and what it means per mark of the chart.
const KEY: [(Mark, &str); 12] = [
    (
        Mark::Dot(RGBColor(30, 140, 160), 2),
        "scan point (colour: reflectivity)",
    ),
    (Mark::Ring, "reflector bit set"),
    (Mark::Line(SEGMENT, 1), "straight segment"),
    (
        Mark::Line(BIT1, 5),
        "coded sub-face, bit 1 (beside the face)",
    ),
    (
        Mark::Line(BIT0, 5),
        "coded sub-face, bit 0 (beside the face)",
    ),
    (Mark::Dot(INK, 3), "end read first (most significant bit)"),
    (Mark::Dashed(STATION, 2), "station model under the fit"),
    (Mark::Cross, "marker centre found"),
    (Mark::Line(STATION, 2), "station frame (x long, y short)"),
    (Mark::Line(DOCK, 3), "docking pose (filtered)"),
    (Mark::Dashed(DOCK, 2), "vehicle at the docking pose"),
    (Mark::Line(VEHICLE, 2), "vehicle (base_link) now"),
];

/// Draws `mark` 24 px wide from (x, y), y its middle.
fn key_sample(area: &Panel<'_>, mark: Mark, x: i32, y: i32) -> anyhow::Result<()> {
    match mark {
        Mark::Line(c, w) => area.draw(&PathElement::new(
            vec![(x, y), (x + 24, y)],
            c.stroke_width(w),
        )),
        Mark::Dashed(c, w) => area
            .draw(&PathElement::new(
                vec![(x, y), (x + 8, y)],
                c.stroke_width(w),
            ))
            .and_then(|()| {
                area.draw(&PathElement::new(
                    vec![(x + 12, y), (x + 20, y)],
                    c.stroke_width(w),
                ))
            }),
        Mark::Dot(c, r) => area.draw(&Circle::new((x + 12, y), r, c.filled())),
        Mark::Ring => area
            .draw(&Circle::new((x + 12, y), 4, RING.mix(0.45).stroke_width(1)))
            .and_then(|()| {
                area.draw(&Circle::new(
                    (x + 12, y),
                    2,
                    reflectivity_colour(250).filled(),
                ))
            }),
        Mark::Cross => area.draw(&Cross::new((x + 12, y), 6, STATION.stroke_width(2))),
    }
    .map_err(fail)
}

/// The legend panel beside the chart.
type Panel<'a> = DrawingArea<SVGBackend<'a>, plotters::coord::Shift>;

/// The legend panel: the reflectivity scale, the scale bar, the key, what was found and the
/// poses.
fn legend_panel(area: &Panel<'_>, view: &View, pic: &ScanPicture) -> anyhow::Result<()> {
    let lx = 10;
    let mut ly = (TITLE_PX + MARGIN_PX) as i32;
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
    ly += 34;
    ly = scale_bar(area, view, lx, ly)? + 18;
    for (mark, what) in KEY {
        key_sample(area, mark, lx, ly)?;
        area.draw(&Text::new(
            what,
            (lx + 32, ly),
            font(13, INK).pos(Pos::new(HPos::Left, VPos::Center)),
        ))
        .map_err(fail)?;
        ly += 20;
    }
    ly += 14;
    for l in summary(pic) {
        area.draw(&Text::new(l, (lx, ly), font(13, INK)))
            .map_err(fail)?;
        ly += 20;
    }
    Ok(())
}

/// Scale bar at (x, y) of the panel: a round length the chart draws at most 250 px long;
/// returns the y below it.
fn scale_bar(area: &Panel<'_>, view: &View, x: i32, y: i32) -> anyhow::Result<i32> {
    let mpp = view.mpp();
    let bar = [0.05, 0.1, 0.2, 0.25, 0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 50.0]
        .into_iter()
        .rfind(|b| b / mpp <= 250.0)
        .unwrap_or(0.05);
    let len = (bar / mpp).round() as i32;
    area.draw(&Text::new(
        if bar >= 1.0 {
            format!("{bar} m")
        } else {
            format!("{:.0} cm", bar * 100.0)
        },
        (x, y),
        font(14, INK),
    ))
    .map_err(fail)?;
    let by = y + 26;
    for e in [
        PathElement::new(vec![(x, by), (x + len, by)], INK.stroke_width(4)),
        PathElement::new(vec![(x, by - 6), (x, by + 6)], INK.stroke_width(2)),
        PathElement::new(
            vec![(x + len, by - 6), (x + len, by + 6)],
            INK.stroke_width(2),
        ),
    ] {
        area.draw(&e).map_err(fail)?;
    }
    Ok(by + 8)
}

/// The panel's text: counts, threshold, poses.
fn summary(pic: &ScanPicture) -> Vec<String> {
    let line = &pic.detect;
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
    lines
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

    fn view() -> View {
        View {
            x0: 0.0,
            x1: 10.0,
            y0: 0.0,
            y1: 10.0,
            w: 1000,
            h: 1000,
        }
    }

    #[test]
    fn segments_are_clipped_to_the_view_not_bent() {
        let v = view();
        let (a, b) = v
            .clip(Point2::new(5.0, 5.0), Point2::new(15.0, 10.0))
            .expect("half in view");
        assert_eq!(a, Point2::new(5.0, 5.0));
        assert!((b - Point2::new(10.0, 7.5)).norm() < 1e-12, "{b}");
        assert!(
            v.clip(Point2::new(11.0, 0.0), Point2::new(20.0, 5.0))
                .is_none()
        );
    }

    #[test]
    fn a_label_keeps_off_the_line_it_names_and_off_other_labels() {
        let face = (Point2::new(4.0, 5.0), Point2::new(6.0, 5.0));
        let mut lay = Layout {
            view: view(),
            points: Vec::new(),
            segments: vec![face],
            placed: Vec::new(),
        };
        // Asked to sit along the face (over it), it moves off it.
        let mid = Point2::new(5.0, 5.0);
        let first = lay.place("111 = 7".into(), 14, INK, mid, Vector2::new(1.0, 0.0));
        let second = lay.place("101 = 5".into(), 14, INK, mid, Vector2::new(1.0, 0.0));
        let boxes = [lay.placed[0], lay.placed[1]];
        for b in &boxes {
            assert!(b.as_view().clip(face.0, face.1).is_none(), "{b:?}");
        }
        assert!(!boxes[0].overlaps(&boxes[1]), "{boxes:?}");
        assert_ne!(first.at, second.at);
    }

    #[derive(Debug, clap::Parser)]
    struct Cli {
        #[command(flatten)]
        args: Args,
    }

    fn parse(argv: &[&str]) -> Result<Args, clap::Error> {
        use clap::Parser;
        Cli::try_parse_from(std::iter::once("plot").chain(argv.iter().copied())).map(|c| c.args)
    }

    #[test]
    fn addr_alone_is_the_api_default_and_offline_needs_no_addr() {
        let a = parse(&["--addr", "-o", "x.svg"]).unwrap();
        assert_eq!(a.addr.as_deref(), Some("127.0.0.1:7070"));
        let a = parse(&["-o", "x.svg", "--addr"]).unwrap();
        assert_eq!(a.addr.as_deref(), Some("127.0.0.1:7070"));
        let a = parse(&["--addr", "10.0.0.2:7071", "-o", "x.svg"]).unwrap();
        assert_eq!(a.addr.as_deref(), Some("10.0.0.2:7071"));
        let a = parse(&["-c", "d.toml", "c.pcap", "-o", "x.svg"]).unwrap();
        assert_eq!(a.addr, None);
        assert!(parse(&["-c", "d.toml", "c.pcap", "--addr", "-o", "x.svg"]).is_err());
        assert!(parse(&["-o", "x.svg"]).is_err(), "a source is required");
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

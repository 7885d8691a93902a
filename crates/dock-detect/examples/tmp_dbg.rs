#[path = "../tests/support/mod.rs"]
mod support;
use dock_detect::{Detector, DetectorParams, Mount};
use nalgebra::Point2;
use support::*;
fn main() {
    let det = Detector::new(DetectorParams::default(), 3, vec![paper_station()]).unwrap();
    let model = paper_station();
    let truth = station_at(Point2::origin(), 1.0, 0.0, 30f64.to_radians());
    let mut edges = station_edges(&model, &truth, &[0, 1], 3);
    edges.extend(room(8.0));
    let sensor = Sensor::microscan3(Mount::default());
    let mut r = rng(1030);
    let mut bad = 0;
    for i in 0..500 {
        let scan = render(&edges, &sensor, &Noise::default(), &mut r);
        let f = det.scan_features(&sensor.mount, &scan);
        let Some(ft) = det.fit(&[&f]).into_iter().next() else {
            continue;
        };
        if ft.extra_faces == 0 && ft.markers.len() == 1 {
            bad += 1;
            if bad <= 2 {
                println!("scan {i}: {:?}", f.counts);
                for sg in &f.segments {
                    if sg.length < 0.5 {
                        println!(
                            "   seg len {:.4} n {} pts {:?} rms {:.4}",
                            sg.length,
                            sg.points.len(),
                            sg.points,
                            sg.rms
                        );
                    }
                }
                if let Some(sa) = f
                    .segments
                    .iter()
                    .find(|s| s.length < 0.1 && s.points.len() > 10)
                {
                    let sb = f
                        .segments
                        .iter()
                        .find(|s| s.points.start == sa.points.end)
                        .unwrap();
                    let v: Vec<i64> = f.points[sa.points.clone()]
                        .iter()
                        .map(|q| (sb.line.signed_distance(&q.position) * 1e4).round() as i64)
                        .collect();
                    let w: Vec<i64> = f.points[sa.points.clone()]
                        .iter()
                        .map(|q| (sa.line.signed_distance(&q.position) * 1e4).round() as i64)
                        .collect();
                    println!("   A to B line {v:?}\n   A to A line {w:?}");
                }
            }
        }
    }
    println!("bad {bad}");
}

//! Replay → dockd → `scan`: the reply carries the very beams the scanner sent (every valid one
//! as a point, with its reflectivity and reflector bit), the same markers and stations the
//! daemon reports elsewhere, the coded faces with their bits, and the station model under the
//! fit. Errors name what is wrong.

use serde_json::{Value, json};

use crate::daemon::{Client, PACE, both_legs, cycled, loopback, send_scans, start};

/// The `scan` reply of `scanner` once it shows scan `number` (the worker may still be busy
/// with the last scans when `status` counts them received).
async fn scan_numbered(c: &mut Client, scanner: &str, number: u64) -> Value {
    let deadline = tokio::time::Instant::now() + crate::daemon::PATIENCE;
    loop {
        let v = c.call("scan", json!({ "scanner": scanner })).await;
        if v["result"]["detect"]["scan_number"] == json!(number) {
            return v["result"].clone();
        }
        assert!(
            tokio::time::Instant::now() < deadline,
            "scan {number} never showed: {}",
            v["error"]
        );
        tokio::time::sleep(std::time::Duration::from_millis(20)).await;
    }
}

fn scan_number(frame: &fake_scanner::synth::Frame) -> u64 {
    let inst = sick_proto::Instance::parse(&frame.instance).unwrap();
    u64::from(inst.header().scan_number)
}

fn without(v: &Value, keys: &[&str]) -> Value {
    let mut v = v.clone();
    if let Value::Object(o) = &mut v {
        for k in keys {
            o.remove(*k);
        }
    }
    v
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn scan_returns_the_latest_scan_with_its_points_faces_and_model() {
    let (sc, fr) = both_legs();
    let d = start(&loopback(&sc.config_text)).await;
    let mut c = Client::connect(d.api).await;

    // The scene's configuration has a front and a rear scanner: `scan` needs a name, a wrong
    // one is -32602 naming the configured ones, and one without scans yet its own error.
    let v = c.call("scan", json!({})).await;
    assert_eq!(v["error"]["code"], json!(-32602), "{v}");
    assert_eq!(v["error"]["data"]["scanners"], json!(["front", "rear"]));
    let v = c.call("scan", json!({"scanner": "side"})).await;
    assert_eq!(v["error"]["code"], json!(-32602), "{v}");
    let msg = v["error"]["message"].as_str().unwrap();
    assert!(
        msg.contains("unknown scanner \"side\"") && msg.contains("front, rear"),
        "{msg}"
    );
    let v = c
        .call("scan", json!({"scanner": "front", "beams": 1}))
        .await;
    assert_eq!(v["error"]["code"], json!(-32602), "{v}");
    let v = c.call("scan", json!({"scanner": "front"})).await;
    assert_eq!(v["error"]["code"], json!(-32005), "{v}");
    let msg = v["error"]["message"].as_str().unwrap();
    assert!(
        msg.contains("\"front\"") && msg.contains("no scan"),
        "{msg}"
    );

    let n = 10;
    send_scans(&d.udp, &cycled(fr, n, 7000), PACE).await;
    let last = &fr[(n - 1) % fr.len()];
    let r = scan_numbered(&mut c, "front", scan_number(last)).await;
    // The rear scanner still has none.
    let v = c.call("scan", json!({"scanner": "rear"})).await;
    assert_eq!(v["error"]["code"], json!(-32005), "{v}");

    let det = &r["detect"];
    assert_eq!(det["scanner"], "front");

    // Every beam is accounted for; every point is a valid beam with its reflectivity and bit.
    assert_eq!(r["beams"].as_u64().unwrap() as usize, last.beams.len());
    assert_eq!(last.beams.len(), 2751);
    let points = r["points"].as_array().unwrap();
    let usable = last
        .beams
        .iter()
        .filter(|b| b.status.valid() && !b.status.infinite() && !b.status.glare())
        .count();
    let dropped_range = r["counts"]["beams_range"].as_u64().unwrap() as usize;
    assert_eq!(points.len() + dropped_range, usable);
    assert_eq!(
        r["counts"]["beams_status"].as_u64().unwrap() as usize,
        last.beams.len() - usable
    );
    for p in points {
        let b = &last.beams[p["beam"].as_u64().unwrap() as usize];
        assert!(b.status.valid(), "{p}");
        assert_eq!(
            p["reflectivity"].as_u64().unwrap(),
            u64::from(b.reflectivity)
        );
        assert_eq!(p["reflector"].as_bool().unwrap(), b.status.reflector());
    }

    // The same markers and stations the other methods report.
    let markers = c.result("markers", json!({})).await;
    let from_markers: Vec<Value> = markers["markers"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| without(m, &["scanner", "age_ms"]))
        .collect();
    assert_eq!(det["markers"].as_array().unwrap(), &from_markers);
    assert_eq!(from_markers.len(), 2, "{markers}");
    let stations = c.result("stations", json!({})).await;
    let from_stations: Vec<Value> = stations["stations"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| without(s, &["age_ms"]))
        .collect();
    assert_eq!(det["stations"].as_array().unwrap(), &from_stations);

    // Coded faces: the detect line's segments, each with its bits and sub-face boundaries.
    let faces = r["coded_faces"].as_array().unwrap();
    let segments = det["segments"].as_array().unwrap();
    assert_eq!(faces.len(), segments.len());
    assert_eq!(faces.len(), 4, "both legs, two faces each");
    let bits = r["bits"].as_u64().unwrap() as usize;
    assert_eq!(bits, 3);
    for (f, s) in faces.iter().zip(segments) {
        assert_eq!(f["code"], s["code"]);
        assert_eq!(f["from"], s["from"]);
        assert_eq!(f["to"], s["to"]);
        let code = f["code"].as_u64().unwrap();
        assert_eq!(f["bits"], json!(format!("{code:03b}")));
        // Boundaries: evenly spaced by model_length / bits along the face, centred on it,
        // starting on the `from` side.
        let at = |v: &Value| [v[0].as_f64().unwrap(), v[1].as_f64().unwrap()];
        let dist = |a: [f64; 2], b: [f64; 2]| (a[0] - b[0]).hypot(a[1] - b[1]);
        let b: Vec<[f64; 2]> = f["subfaces"].as_array().unwrap().iter().map(at).collect();
        assert_eq!(b.len(), bits + 1);
        let w = f["model_length"].as_f64().unwrap() / bits as f64;
        for k in 0..bits {
            assert!((dist(b[k], b[k + 1]) - w).abs() < 1e-5, "{f}");
        }
        let (from, to) = (at(&f["from"]), at(&f["to"]));
        assert!(dist(b[0], from) < dist(b[0], to), "{f}");
        let mid = |a: [f64; 2], b: [f64; 2]| [(a[0] + b[0]) / 2.0, (a[1] + b[1]) / 2.0];
        assert!(dist(mid(b[0], b[bits]), mid(from, to)) < 1e-5, "{f}");
        assert_eq!(f["assignment"]["station"], "AS1", "{f}");
    }
    let t = &r["threshold"];
    assert!(
        t["kind"] == "adaptive" || t["kind"] == "fixed" || t["kind"] == "reflector_bit",
        "{t}"
    );
    // Straight segments include the coded faces and more (the walls, the legs' backs).
    assert!(r["straight_segments"].as_array().unwrap().len() >= faces.len());

    // The station model under the fit: both markers, two faces each.
    let models = r["models"].as_array().unwrap();
    assert_eq!(models.len(), 1);
    assert_eq!(models[0]["station"], "AS1");
    let names: Vec<&str> = models[0]["markers"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| m["marker"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["left", "right"]);
    assert!(r["age_ms"].as_u64().is_some());

    // The reply of a 2751-beam scan is one line, far under the cap.
    let line = serde_json::to_vec(&r).unwrap().len();
    assert!(
        line < dock_api::method::scan::MAX_REPLY_BYTES / 10,
        "{line} bytes"
    );
    eprintln!(
        "scan reply: {line} bytes for {} beams, {} points",
        last.beams.len(),
        points.len()
    );
    d.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn scan_after_a_reload_runs_the_detector_that_processed_it() {
    let (sc, fr) = both_legs();
    let text = loopback(&sc.config_text);
    let d = start(&text).await;
    let mut c = Client::connect(d.api).await;
    send_scans(&d.udp, &cycled(fr, 3, 9000), PACE).await;
    scan_numbered(&mut c, "front", scan_number(&fr[2])).await;
    let station_of = |r: &Value| {
        (
            r["models"][0]["station"].clone(),
            r["coded_faces"][0]["assignment"]["station"].clone(),
            r["detect"]["stations"][0]["station"].clone(),
        )
    };
    let r = c.result("scan", json!({"scanner": "front"})).await;
    assert_eq!(station_of(&r), (json!("AS1"), json!("AS1"), json!("AS1")));

    let dir = std::env::temp_dir().join(format!("dockd-scan-reload-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("dockd.toml");
    std::fs::write(&path, text.replace("name = \"AS1\"", "name = \"AS7\"")).unwrap();
    d.reloader.reload_from(&path).await.unwrap();
    std::fs::remove_dir_all(&dir).ok();
    // The stored scan was processed before the reload: its picture still tells of AS1.
    let r = c.result("scan", json!({"scanner": "front"})).await;
    assert_eq!(station_of(&r), (json!("AS1"), json!("AS1"), json!("AS1")));
    // A scan after the reload is processed, and pictured, with the new models.
    send_scans(&d.udp, &cycled(fr, 2, 9100), PACE).await;
    let r = scan_numbered(&mut c, "front", scan_number(&fr[1])).await;
    assert_eq!(station_of(&r), (json!("AS7"), json!("AS7"), json!("AS7")));
    d.stop().await;
}

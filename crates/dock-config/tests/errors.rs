//! Every kind of configuration mistake is refused with the key, the line and a reason.
//!
//! Each case edits a known-good file (`BASE`) in one place and states the dotted key, the line
//! and a piece of the message the error must carry.

use dock_config::{ConfigError, ErrorKind, parse};

/// A valid file: the paper's station seen by one scanner. Line numbers below refer to it.
const BASE: &str = r#"[api]
listen = "127.0.0.1:7070"

[[scanner]]
name = "front"
listen = "127.0.0.1:6060"
mount = { x = 0.40, y = 0.0, yaw_deg = 0.0 }

[codes]
bits = 3

[[station]]
name = "AS1"
dock = { x = 0.0, y = -0.55, yaw_deg = 90.0 }
filter_window = 5

[[station.marker]]
name = "left"
centre = [-0.60, 0.06]
faces = [
  { code = 7, from = [-0.75, 0.0], to = [-0.54, 0.0] },
  { code = 5, from = [-0.54, 0.0], to = [-0.54, 0.21] },
]

[[station.marker]]
name = "right"
centre = [0.60, 0.06]
faces = [
  { code = 7, from = [0.54, 0.0], to = [0.75, 0.0] },
  { code = 2, from = [0.54, 0.0], to = [0.54, 0.21] },
]
"#;

/// One mistake: how to make it, and what the error must say.
struct Case {
    name: &'static str,
    /// (text to find in BASE, its replacement); the text must occur exactly once.
    edit: (&'static str, &'static str),
    key: &'static str,
    /// Expected line (None: the error has no place, e.g. a missing table).
    line: Option<usize>,
    /// A piece of the Display text.
    says: &'static str,
}

fn edited(edit: (&str, &str)) -> String {
    assert_eq!(
        BASE.matches(edit.0).count(),
        1,
        "edit target {:?} must be unique",
        edit.0
    );
    BASE.replacen(edit.0, edit.1, 1)
}

fn fail(text: &str) -> ConfigError {
    match parse(text, "test.toml") {
        Ok(c) => panic!("expected an error, got {c:#?}"),
        Err(e) => e,
    }
}

#[test]
fn base_is_valid() {
    let c = parse(BASE, "test.toml").unwrap();
    assert_eq!(c.stations[0].markers.len(), 2);
}

const CASES: &[Case] = &[
    Case {
        name: "toml syntax",
        edit: ("bits = 3", "bits = = 3"),
        key: "codes.bits",
        line: Some(10),
        says: "TOML syntax",
    },
    Case {
        name: "duplicate key",
        edit: ("bits = 3", "bits = 3\nbits = 4"),
        key: "codes.bits",
        line: Some(11),
        says: "duplicate key",
    },
    Case {
        name: "unknown top-level table",
        edit: ("[codes]", "[codez]"),
        key: "codez",
        line: Some(9),
        says: "unknown field `codez`",
    },
    Case {
        name: "unknown key in a face",
        edit: ("{ code = 2, from", "{ code = 2, colour = 1, from"),
        key: "station[0].marker[1].faces[1].colour",
        line: Some(30),
        says: "unknown field `colour`",
    },
    Case {
        name: "unknown key in a mount",
        edit: ("yaw_deg = 0.0 }", "yaw = 0.0 }"),
        key: "scanner[0].mount.yaw",
        line: Some(7),
        says: "unknown field `yaw`",
    },
    Case {
        name: "wrong type",
        edit: ("filter_window = 5", "filter_window = \"five\""),
        key: "station[0].filter_window",
        line: Some(15),
        says: "invalid type",
    },
    Case {
        name: "negative count",
        edit: ("filter_window = 5", "filter_window = -5"),
        key: "station[0].filter_window",
        line: Some(15),
        says: "-5",
    },
    Case {
        name: "bad socket address",
        edit: ("listen = \"127.0.0.1:6060\"", "listen = \"127.0.0.1\""),
        key: "scanner[0].listen",
        line: Some(6),
        says: "socket address",
    },
    Case {
        name: "point with one coordinate",
        edit: ("centre = [0.60, 0.06]", "centre = [0.60]"),
        key: "station[0].marker[1].centre",
        line: Some(27),
        says: "length 1",
    },
    Case {
        name: "missing key names the key inside its table",
        edit: ("name = \"right\"\n", ""),
        key: "station[0].marker[1].name",
        line: Some(25),
        says: "missing field `name`",
    },
    Case {
        name: "missing codes table",
        edit: ("[codes]\nbits = 3\n", ""),
        key: "codes.bits",
        line: None,
        says: "missing the [codes] table",
    },
    Case {
        name: "bits zero",
        edit: ("bits = 3", "bits = 0"),
        key: "codes.bits",
        line: Some(10),
        says: "1 to 16",
    },
    Case {
        name: "code does not fit",
        edit: ("{ code = 2, from", "{ code = 9, from"),
        key: "station[0].marker[1].faces[1].code",
        line: Some(30),
        says: "test.toml:30:12: station[0].marker[1].faces[1].code: code 9 does not fit in 3 bits (max 7)",
    },
    Case {
        name: "code zero",
        edit: ("{ code = 2, from", "{ code = 0, from"),
        key: "station[0].marker[1].faces[1].code",
        line: Some(30),
        says: "no reflective sub-face",
    },
    Case {
        name: "zero-length face",
        edit: ("to = [0.54, 0.21]", "to = [0.54, 0.0]"),
        key: "station[0].marker[1].faces[1]",
        line: Some(30),
        says: "length 0.0000 m",
    },
    Case {
        name: "face not meeting the others",
        edit: (
            "from = [0.54, 0.0], to = [0.54, 0.21]",
            "from = [0.56, 0.0], to = [0.56, 0.21]",
        ),
        key: "station[0].marker[1].faces[1]",
        line: Some(30),
        says: "does not meet any earlier face",
    },
    Case {
        name: "collinear faces",
        edit: (
            "from = [0.54, 0.0], to = [0.54, 0.21]",
            "from = [0.54, 0.0], to = [0.33, 0.0]",
        ),
        key: "station[0].marker[1].faces[1]",
        line: Some(30),
        says: "angle of 180.0 deg",
    },
    Case {
        name: "single face marker",
        edit: (
            "  { code = 2, from = [0.54, 0.0], to = [0.54, 0.21] },\n",
            "",
        ),
        key: "station[0].marker[1].faces",
        line: Some(28),
        says: "at least 2 faces",
    },
    Case {
        name: "filter window zero",
        edit: ("filter_window = 5", "filter_window = 0"),
        key: "station[0].filter_window",
        line: Some(15),
        says: "1 to 1024 detections",
    },
    Case {
        name: "duplicate marker name",
        edit: ("name = \"right\"", "name = \"left\""),
        key: "station[0].marker[1].name",
        line: Some(26),
        says: "duplicate marker name \"left\" (already used at line 18)",
    },
    Case {
        name: "empty station name",
        edit: ("name = \"AS1\"", "name = \" \""),
        key: "station[0].name",
        line: Some(13),
        says: "must not be empty",
    },
    Case {
        name: "mirrored markers with the same codes",
        edit: ("{ code = 2, from", "{ code = 5, from"),
        key: "station[0].marker[1]",
        line: Some(25),
        says: "markers \"left\" and \"right\" carry the same codes in the same arrangement (mirrored)",
    },
    Case {
        name: "not finite",
        edit: ("x = 0.40", "x = nan"),
        key: "scanner[0].mount.x",
        line: Some(7),
        says: "not a finite number",
    },
    Case {
        name: "no scanner",
        edit: (
            "[[scanner]]\nname = \"front\"\nlisten = \"127.0.0.1:6060\"\nmount = { x = 0.40, y = 0.0, yaw_deg = 0.0 }\n",
            "",
        ),
        key: "scanner",
        line: None,
        says: "at least 1 [[scanner]]",
    },
    Case {
        name: "api cap zero",
        edit: (
            "listen = \"127.0.0.1:7070\"",
            "listen = \"127.0.0.1:7070\"\nmax_clients = 0",
        ),
        key: "api.max_clients",
        line: Some(3),
        says: "1 to 100000",
    },
    Case {
        name: "idle timeout too short",
        edit: (
            "listen = \"127.0.0.1:7070\"",
            "listen = \"127.0.0.1:7070\"\nidle_timeout_ms = 5",
        ),
        key: "api.idle_timeout_ms",
        line: Some(3),
        says: "100 to 3600000 ms",
    },
    Case {
        name: "empty token file",
        edit: (
            "listen = \"127.0.0.1:7070\"",
            "listen = \"127.0.0.1:7070\"\ntoken_file = \" \"",
        ),
        key: "api.token_file",
        line: Some(3),
        says: "file path must not be empty",
    },
    Case {
        name: "unknown daemon key",
        edit: ("[codes]", "[daemon]\nfusion_ms = 3\n\n[codes]"),
        key: "daemon.fusion_ms",
        line: Some(10),
        says: "unknown field `fusion_ms`",
    },
];

#[test]
fn every_mistake_names_key_line_and_reason() {
    let mut failures = Vec::new();
    for case in CASES {
        let err = fail(&edited(case.edit));
        let shown = err.to_string();
        let line = err.location.map(|l| l.line);
        if err.key != case.key || line != case.line || !shown.contains(case.says) {
            failures.push(format!(
                "{}: got key {:?} line {:?} message {shown:?}; want key {:?} line {:?} saying {:?}",
                case.name, err.key, line, case.key, case.line, case.says
            ));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn duplicate_station_and_scanner_names_point_at_the_second() {
    let two_stations =
        format!("{BASE}\n[[station]]\nname = \"AS1\"\ndock = {{ x = 0, y = 0, yaw_deg = 0 }}\n");
    let err = fail(&two_stations);
    assert_eq!(err.key, "station[1].name");
    assert_eq!(err.location.unwrap().line, 34);
    assert!(matches!(
        *err.kind,
        ErrorKind::Duplicate {
            what: "station name",
            first_line: 13,
            ..
        }
    ));

    let two_scanners = BASE.replace(
        "[codes]",
        "[[scanner]]\nname = \"front\"\nlisten = \"127.0.0.1:6061\"\nmount = { x = 0, y = 0, yaw_deg = 180 }\n\n[codes]",
    );
    let err = fail(&two_scanners);
    assert_eq!(err.key, "scanner[1].name");
    assert!(matches!(
        *err.kind,
        ErrorKind::Duplicate {
            what: "scanner name",
            first_line: 5,
            ..
        }
    ));
}

#[test]
fn two_scanners_on_one_port_are_refused_but_port_zero_may_repeat() {
    let second = |listen: &str| {
        BASE.replace(
            "[codes]",
            &format!(
                "[[scanner]]\nname = \"rear\"\nlisten = \"{listen}\"\nmount = {{ x = 0, y = 0, yaw_deg = 180 }}\n\n[codes]"
            ),
        )
    };
    let err = fail(&second("127.0.0.1:6060"));
    assert_eq!(err.key, "scanner[1].listen");
    assert!(matches!(
        *err.kind,
        ErrorKind::Duplicate {
            what: "listen address",
            ..
        }
    ));

    let both_zero = second("127.0.0.1:0").replace("127.0.0.1:6060", "127.0.0.1:0");
    let c = parse(&both_zero, "t").unwrap();
    assert_eq!(c.scanners.len(), 2);
}

#[test]
fn cola2_values_are_checked() {
    let with = |body: &str| {
        BASE.replace(
            "[codes]",
            &format!("[scanner.cola2]\naddress = \"127.0.0.1:2122\"\nhost = \"127.0.0.1\"\n{body}\n[codes]"),
        )
    };
    let c = parse(&with(""), "t").unwrap();
    let cola2 = c.scanners[0].cola2.as_ref().unwrap();
    assert_eq!(cola2.channel, 0);
    assert_eq!(cola2.every_nth, 1);
    assert_eq!(cola2.angle_range, None);

    let c = parse(&with("start_angle_deg = -90\nend_angle_deg = 90\n"), "t").unwrap();
    let (s, e) = c.scanners[0].cola2.as_ref().unwrap().angle_range.unwrap();
    assert!(
        (s + std::f64::consts::FRAC_PI_2).abs() < 1e-12
            && (e - std::f64::consts::FRAC_PI_2).abs() < 1e-12
    );

    for (body, key, says) in [
        ("channel = 4\n", "scanner[0].cola2.channel", "0 to 3"),
        (
            "every_nth = 0\n",
            "scanner[0].cola2.every_nth",
            "1 to 65535",
        ),
        ("start_angle_deg = 10\n", "scanner[0].cola2", "give both"),
        (
            "start_angle_deg = 10\nend_angle_deg = -10\n",
            "scanner[0].cola2.end_angle_deg",
            "greater than",
        ),
        (
            "backoff_initial_ms = 5000\nbackoff_max_ms = 100\n",
            "scanner[0].cola2.backoff_max_ms",
            "less than",
        ),
        (
            "silence_timeout_ms = 0\n",
            "scanner[0].cola2.silence_timeout_ms",
            "1 to 3600000",
        ),
        (
            "port = 1\n",
            "scanner[0].cola2.port",
            "unknown field `port`",
        ),
    ] {
        let err = fail(&with(body));
        assert_eq!(err.key, key, "{body}: {err}");
        assert!(err.to_string().contains(says), "{body}: {err}");
        assert!(err.location.is_some(), "{body}: {err}");
    }
    let err = fail(&with("").replace("host = \"127.0.0.1\"", "host = \"0.0.0.0\""));
    assert_eq!(err.key, "scanner[0].cola2.host");
    let err = fail(&with("").replace("127.0.0.1:2122", "127.0.0.1:0"));
    assert_eq!(err.key, "scanner[0].cola2.address");
    assert!(err.to_string().contains("port 0"), "{err}");
    let err = fail(&with("").replace("host = \"127.0.0.1\"", "host = \"192.168.1.100\""));
    assert_eq!(err.key, "scanner[0].cola2.host");
    assert!(err.to_string().contains("loopback"), "{err}");
}

#[test]
fn defaults_fill_what_the_file_leaves_out() {
    let minimal = BASE
        .replace("[api]\nlisten = \"127.0.0.1:7070\"\n", "")
        .replace("filter_window = 5\n", "");
    let c = parse(&minimal, "t").unwrap();
    assert_eq!(c.api.listen, "127.0.0.1:7070".parse().unwrap());
    assert_eq!(c.api.max_clients, 64);
    assert_eq!(c.api.idle_timeout.as_secs(), 60);
    assert_eq!(c.api.token_file, None);
    assert_eq!(c.api.socket, None, "TCP only unless asked for");
    assert_eq!(
        c.stations[0].filter_window,
        dock_config::DEFAULT_FILTER_WINDOW
    );
    assert_eq!(c.daemon.fusion_window.as_millis(), 60);
    assert!(!c.scanners[0].mount.upside_down);
    assert_eq!(c.scanners[0].source, None);
    assert_eq!(c.scanners[0].source_release.as_millis(), 3000);
}

#[test]
fn source_takes_an_address_with_or_without_its_port() {
    let with = |line: &str| {
        edited((
            "listen = \"127.0.0.1:6060\"\n",
            &format!("listen = \"127.0.0.1:6060\"\n{line}\n"),
        ))
    };
    let ip: std::net::IpAddr = "192.168.1.10".parse().unwrap();
    for (line, want) in [
        ("source = \"192.168.1.10\"", (ip, None)),
        ("source = \"192.168.1.10:6060\"", (ip, Some(6060))),
        (
            "source = \"[fd00::10]:7\"",
            ("fd00::10".parse().unwrap(), Some(7)),
        ),
    ] {
        let c = parse(&with(line), "t").unwrap();
        let s = c.scanners[0].source.unwrap();
        assert_eq!((s.ip, s.port), want, "{line}");
    }
    let c = parse(
        &with("source = \"127.0.0.1:9\"\nsource_release_ms = 500"),
        "t",
    )
    .unwrap();
    let s = &c.scanners[0];
    assert_eq!(s.source_release.as_millis(), 500);
    let f = s.source.unwrap();
    assert_eq!(f.to_string(), "127.0.0.1:9");
    assert!(f.matches("127.0.0.1:9".parse().unwrap()));
    assert!(!f.matches("127.0.0.1:10".parse().unwrap()));
    assert!(f.matches("[::ffff:127.0.0.1]:9".parse().unwrap()));
    let any_port = parse(&with("source = \"127.0.0.1\""), "t")
        .unwrap()
        .scanners[0]
        .source
        .unwrap();
    assert!(any_port.matches("127.0.0.1:10".parse().unwrap()));
    assert!(!any_port.matches("127.0.0.2:10".parse().unwrap()));
    for (line, key, says) in [
        (
            "source = \"scanner.local\"",
            "scanner[0].source",
            "neither an IP address",
        ),
        ("source = \"10.0.0.1:0\"", "scanner[0].source", "port 0"),
        (
            "source = \"10.0.0.1:70000\"",
            "scanner[0].source",
            "neither",
        ),
        (
            "source_release_ms = 50",
            "scanner[0].source_release_ms",
            "100 to 600000",
        ),
    ] {
        let err = fail(&with(line));
        assert_eq!(err.key, key, "{line}: {err}");
        assert!(err.to_string().contains(says), "{line}: {err}");
        assert_eq!(
            err.location.as_ref().map(|l| l.line),
            Some(7),
            "{line}: {err}"
        );
    }
}

#[test]
fn degrees_in_the_file_are_radians_in_the_types() {
    let text = BASE
        .replace("yaw_deg = 0.0 }", "yaw_deg = 180.0 }\nupside_down = true")
        .replace("yaw_deg = 90.0", "yaw_deg = -45.0");
    let c = parse(&text, "t").unwrap();
    let mount = &c.scanners[0].mount;
    assert!(mount.upside_down);
    assert!((mount.pose.rotation.angle().abs() - std::f64::consts::PI).abs() < 1e-12);
    assert!((c.stations[0].dock.rotation.angle() + std::f64::consts::FRAC_PI_4).abs() < 1e-12);
}

#[test]
fn stations_only_ignores_other_tables_but_checks_stations() {
    let text = format!(
        "[scene]\nanything = 1\n\n{}",
        BASE.split("[codes]")
            .nth(1)
            .map(|s| format!("[codes]{s}"))
            .unwrap()
    );
    let set = dock_config::parse_stations(&text, "scene.toml").unwrap();
    assert_eq!(set.bits, 3);
    assert_eq!(set.stations[0].name, "AS1");
    let err = dock_config::parse_stations(&text.replace("code = 2", "code = 8"), "scene.toml")
        .unwrap_err();
    assert_eq!(err.key, "station[0].marker[1].faces[1].code");
    assert!(err.to_string().starts_with("scene.toml:"));
}

#[test]
fn load_names_the_path_of_an_unreadable_file() {
    let err = dock_config::load("/nonexistent/dockd.toml").unwrap_err();
    assert!(matches!(*err.kind, ErrorKind::Read { .. }));
    assert!(
        err.to_string()
            .starts_with("/nonexistent/dockd.toml: cannot read"),
        "{err}"
    );
}

#[test]
fn detector_table_sets_params_and_refuses_bad_values_by_key() {
    let with = |body: &str| BASE.replace("[codes]", &format!("[detector]\n{body}\n[codes]"));
    let c = parse(
        &with("length_tol_m = 0.03\nstatistic = \"mode_mean\"\nmin_fit_points = 20\n"),
        "t",
    )
    .unwrap();
    assert_eq!(c.detector.length_tol_m, 0.03);
    assert_eq!(
        c.detector.statistic,
        dock_detect::ReflectivityStatistic::ModeMean
    );
    assert_eq!(c.detector.min_fit_points, 20);
    assert_eq!(
        c.detector.max_rms_m,
        dock_detect::DetectorParams::default().max_rms_m
    );
    let c = parse(BASE, "t").unwrap();
    assert_eq!(c.detector, dock_detect::DetectorParams::default());
    assert!(
        c.detector.motion_track,
        "the track estimate is on by default"
    );
    let c = parse(
        &with(
            "motion_track = false
",
        ),
        "t",
    )
    .unwrap();
    assert!(!c.detector.motion_track);

    // The [detector] table starts on line 9, so its first key is on line 10.
    for (body, key, says) in [
        (
            "length_tol_m = -0.01\n",
            "detector.length_tol_m",
            "length_tol_m",
        ),
        (
            "subface_guard = 0.7\n",
            "detector.subface_guard",
            "subface_guard",
        ),
        (
            "threshold_mode = \"otsu\"\n",
            "detector.threshold_mode",
            "unknown variant `otsu`",
        ),
        (
            "lenght_tol_m = 0.01\n",
            "detector.lenght_tol_m",
            "unknown field `lenght_tol_m`",
        ),
        ("min_fit_points = -3\n", "detector.min_fit_points", "-3"),
        (
            "motion_track = \"off\"\n",
            "detector.motion_track",
            "expected true or false",
        ),
    ] {
        let err = fail(&with(body));
        assert_eq!(err.key, key, "{body}: {err}");
        assert_eq!(err.location.map(|l| l.line), Some(10), "{body}: {err}");
        assert!(err.to_string().contains(says), "{body}: {err}");
    }
    // A value that is wrong only together with a default has no line of its own.
    let err = fail(&with("min_range_m = 40.0\n"));
    assert_eq!(err.key, "detector.min_range_m");
    assert!(err.to_string().contains("max_range_m"), "{err}");
}

#[test]
fn markers_repeated_across_stations_are_refused_by_the_detector() {
    let second = BASE
        .split("[[station]]")
        .nth(1)
        .unwrap()
        .replace("AS1", "AS2");
    let text = format!("{BASE}\n[[station]]{second}");
    let err = fail(&text);
    assert!(matches!(*err.kind, ErrorKind::Detector(_)), "{err}");
    assert_eq!(err.key, "station[1].marker[0]", "{err}");
    assert!(err.location.is_some());
}

#[test]
fn load_refuses_oversized_and_non_utf8_files_without_reading_them_whole() {
    let dir = std::env::temp_dir().join(format!("dock-config-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let big = dir.join("big.toml");
    std::fs::write(&big, vec![b'#'; dock_config::MAX_CONFIG_BYTES + 1]).unwrap();
    let err = dock_config::load(&big).unwrap_err();
    assert!(
        matches!(*err.kind, ErrorKind::TooLarge { size, max } if size == max as u64 + 1),
        "{err}"
    );
    let binary = dir.join("capture.pcap");
    std::fs::write(&binary, [0xd4, 0xc3, 0xb2, 0xa1, 2, 0, 4, 0, 0xff, 0xfe]).unwrap();
    let err = dock_config::load(&binary).unwrap_err();
    assert!(err.to_string().contains("not UTF-8"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn token_file_is_read_and_defaults_under_the_runtime_directory() {
    let text = BASE.replace(
        "listen = \"127.0.0.1:7070\"",
        "listen = \"127.0.0.1:7070\"\ntoken_file = \"/etc/dockd/api-token\"",
    );
    let c = parse(&text, "t").unwrap();
    assert_eq!(
        c.api.token_file.as_deref(),
        Some(std::path::Path::new("/etc/dockd/api-token"))
    );
    use dock_config::defaults::token_file;
    use std::ffi::OsStr;
    assert_eq!(token_file(None), std::path::Path::new("/run/dockd/token"));
    assert_eq!(
        token_file(Some(OsStr::new("/run/x:/run/y"))),
        std::path::Path::new("/run/x/token"),
        "systemd lists several directories with colons; the first is ours"
    );
    assert_eq!(
        token_file(Some(OsStr::new(""))),
        std::path::Path::new("/run/dockd/token")
    );
}

#[test]
fn api_socket_is_an_absolute_path_that_fits_a_unix_address() {
    let with = |v: &str| {
        BASE.replace(
            "listen = \"127.0.0.1:7070\"",
            &format!("listen = \"127.0.0.1:7070\"\nsocket = {v:?}"),
        )
    };
    let c = parse(&with("/run/dockd/api.sock"), "t").unwrap();
    assert_eq!(
        c.api.socket.as_deref(),
        Some(std::path::Path::new("/run/dockd/api.sock"))
    );
    let longest = format!("/{}", "s".repeat(dock_config::MAX_SOCKET_PATH - 1));
    assert!(parse(&with(&longest), "t").is_ok(), "107 bytes fit");
    for (v, says) in [
        ("api.sock", "absolute"),
        ("", "absolute"),
        ("/run/dockd/", "directory"),
        (&format!("{longest}x"), "108 bytes"),
    ] {
        let err = fail(&with(v));
        assert_eq!(err.key, "api.socket", "{v:?}: {err}");
        let line = err.location.map(|l| l.line);
        assert!(line.is_some(), "{v:?}: the line is named: {err}");
        assert!(err.to_string().contains(says), "{v:?}: {err}");
    }
}

#[test]
fn api_socket_group_is_a_group_name_or_gid_and_needs_the_socket() {
    let with = |v: &str| {
        BASE.replace(
            "listen = \"127.0.0.1:7070\"",
            &format!("listen = \"127.0.0.1:7070\"\nsocket = \"/run/dockd/api.sock\"\nsocket_group = {v:?}"),
        )
    };
    use dock_config::SocketGroup;
    for (v, group) in [
        ("dockd-api", SocketGroup::Name("dockd-api".into())),
        ("_fleet.tools", SocketGroup::Name("_fleet.tools".into())),
        ("4242", SocketGroup::Gid(4242)),
        ("0", SocketGroup::Gid(0)),
    ] {
        let c = parse(&with(v), "t").unwrap_or_else(|e| panic!("{v:?}: {e}"));
        assert_eq!(c.api.socket_group, Some(group), "{v:?}");
    }
    let longest = "g".repeat(dock_config::MAX_GROUP_NAME);
    assert!(parse(&with(&longest), "t").is_ok(), "32 bytes fit");
    for (v, says) in [
        ("", "empty"),
        ("4294967295", "out of range"),
        ("99999999999", "out of range"),
        ("1abc", "digit"),
        ("-abc", "digit or '-'"),
        ("dockd api", "only letters"),
        ("dockd/api", "only letters"),
        (&format!("{longest}g"), "32 bytes"),
    ] {
        let err = fail(&with(v));
        assert_eq!(err.key, "api.socket_group", "{v:?}: {err}");
        assert!(err.location.is_some(), "{v:?}: the line is named: {err}");
        assert!(err.to_string().contains(says), "{v:?}: {err}");
    }
    // Without a socket there is nothing to give to the group: said, not ignored.
    let err = fail(&BASE.replace(
        "listen = \"127.0.0.1:7070\"",
        "listen = \"127.0.0.1:7070\"\nsocket_group = \"dockd-api\"",
    ));
    assert_eq!(err.key, "api.socket_group", "{err}");
    assert!(err.to_string().contains("needs a socket"), "{err}");
    let c = parse(BASE, "t").unwrap();
    assert_eq!(c.api.socket_group, None, "off by default");
}

/// The message as an error-chain printer shows it (anyhow's `{:#}`: each cause after a colon).
fn chain(err: &dyn std::error::Error) -> String {
    let mut text = err.to_string();
    let mut cause = err.source();
    while let Some(c) = cause {
        text = format!("{text}: {c}");
        cause = c.source();
    }
    text
}

#[test]
fn every_error_is_said_once_even_by_an_error_chain_printer() {
    let err = fail(&edited(("bits = 3", "bitz = 3")));
    let text = chain(&err);
    assert_eq!(
        text,
        "test.toml:10:1: codes.bitz: unknown field `bitz`, expected `bits`; did you mean `bits`?"
    );
    let err = dock_config::load("/nonexistent/dockd.toml").unwrap_err();
    let text = chain(&err);
    assert_eq!(
        text,
        "/nonexistent/dockd.toml: cannot read the file: No such file or directory (os error 2)"
    );
}

#[test]
fn a_broken_table_header_is_blamed_on_its_own_table() {
    let err = fail(&edited(("[codes]", "[codes")));
    assert_eq!(err.key, "codes", "{err}");
    assert_eq!(err.location.unwrap().line, 9, "{err}");
    assert!(err.to_string().contains("unclosed table"), "{err}");
    let err = fail(&edited((
        "[[station.marker]]\nname = \"right\"",
        "[[station.marker]\nname = \"right\"",
    )));
    assert_eq!(err.key, "station.marker", "{err}");
}

#[test]
fn a_port_out_of_range_says_what_a_port_may_be_and_names_the_key() {
    let err = fail(&edited((
        "listen = \"127.0.0.1:6060\"",
        "listen = \"127.0.0.1:66060\"",
    )));
    assert_eq!(err.key, "scanner[0].listen");
    let text = err.to_string();
    assert!(text.contains("test.toml:6:"), "{text}");
    assert!(text.contains("a port 0–65535"), "{text}");
    assert!(text.contains("\"127.0.0.1:6060\""), "{text}");
}

#[test]
fn a_cola2_host_the_listen_address_never_receives_is_refused() {
    let with = |listen: &str, host: &str| {
        BASE.replace(
            "listen = \"127.0.0.1:6060\"",
            &format!("listen = \"{listen}\""),
        )
        .replace(
            "[codes]",
            &format!(
                "[scanner.cola2]\naddress = \"192.168.1.10:2122\"\nhost = \"{host}\"\n[codes]"
            ),
        )
    };
    // Loopback listen, scanner on the network: it could never send to 127.0.0.1.
    let err = fail(&with("127.0.0.1:6060", "192.168.1.100"));
    assert_eq!(err.key, "scanner[0].listen");
    assert_eq!(err.location.unwrap().line, 6);
    let text = err.to_string();
    assert!(
        text.contains("send to 192.168.1.100:6060, but dockd listens on 127.0.0.1:6060"),
        "{text}"
    );
    assert!(
        text.contains("set listen = \"192.168.1.100:6060\""),
        "{text}"
    );
    // Another address of the same network: also never received.
    let err = fail(&with("192.168.1.101:6060", "192.168.1.100"));
    assert_eq!(err.key, "scanner[0].listen");
    // The same address, or every address, receives what the scanner sends.
    parse(&with("192.168.1.100:6060", "192.168.1.100"), "t").unwrap();
    parse(&with("0.0.0.0:6060", "192.168.1.100"), "t").unwrap();
}

#[test]
fn http_is_off_when_absent_and_its_caps_default_or_are_checked() {
    assert!(parse(BASE, "t").unwrap().http.is_none());
    let with = |extra: &str| {
        BASE.replacen(
            "[[scanner]]",
            &format!("[http]\nlisten = \"127.0.0.1:7080\"\n{extra}\n[[scanner]]"),
            1,
        )
    };
    let h = parse(&with(""), "t").unwrap().http.unwrap();
    assert_eq!(h.listen, "127.0.0.1:7080".parse().unwrap());
    assert_eq!(h.max_clients, 16);
    assert_eq!(h.max_header_bytes, 16_384);
    assert_eq!(h.request_timeout.as_millis(), 5000);
    let err = fail(&with("max_header_bytes = 1000"));
    assert_eq!(err.key, "http.max_header_bytes");
    assert_eq!(err.location.map(|l| l.line), Some(6), "{err}");
    assert!(err.to_string().contains("8192"), "{err}");
    let err = fail(&with("max_clients = 0"));
    assert_eq!(err.key, "http.max_clients");
    let err = fail(&BASE.replacen("[[scanner]]", "[http]\nmax_clients = 3\n[[scanner]]", 1));
    assert!(err.to_string().contains("listen"), "{err}");
    assert!(h.allowed_hosts.is_empty());
    let h = parse(
        &with("allowed_hosts = [\"AGV-17.plant\", \"[fd00::7]:7080\"]"),
        "t",
    )
    .unwrap()
    .http
    .unwrap();
    assert_eq!(h.allowed_hosts, ["agv-17.plant", "[fd00::7]:7080"]);
    let err = fail(&with("allowed_hosts = [\"ok\", \"evil.example/x\"]"));
    assert_eq!(err.key, "http.allowed_hosts[1]", "{err}");
    assert_eq!(err.location.map(|l| l.line), Some(6), "{err}");
    assert!(err.to_string().contains("is not a host name"), "{err}");
}

/// BASE with an `[mqtt]` table of `body` appended; the table starts on line 33.
fn with_mqtt(body: &str) -> String {
    format!("{BASE}\n[mqtt]\n{body}")
}

#[test]
fn mqtt_table_is_read_with_its_defaults() {
    let c = parse(
        &with_mqtt("broker = \"broker.local:1883\"\nvehicle = \"agv-17\"\n"),
        "t.toml",
    )
    .unwrap();
    let m = c.mqtt.expect("[mqtt] given");
    assert_eq!((m.host.as_str(), m.port), ("broker.local", 1883));
    assert_eq!(m.vehicle, "agv-17");
    assert_eq!(m.rate_hz, 10);
    assert_eq!(m.keep_alive, std::time::Duration::from_secs(15));
    assert_eq!(m.max_age, std::time::Duration::from_millis(150));
    assert_eq!(
        (&m.ca_file, &m.username, &m.password_file),
        (&None, &None, &None)
    );
    assert_eq!(m.broker(), "broker.local:1883");
    assert!(parse(BASE, "t.toml").unwrap().mqtt.is_none());
    let v6 = parse(
        &with_mqtt("broker = \"[::1]:8883\"\nvehicle = \"a\"\nca_file = \"/etc/ca.pem\"\n"),
        "t.toml",
    )
    .unwrap()
    .mqtt
    .unwrap();
    assert_eq!(
        (v6.host.as_str(), v6.port, v6.broker()),
        ("::1", 8883, "[::1]:8883".into())
    );
    assert_eq!(v6.ca_file.unwrap().to_str(), Some("/etc/ca.pem"));
}

#[test]
fn mqtt_mistakes_name_key_line_and_reason() {
    let cases: &[(&str, &str, usize, &str)] = &[
        (
            "broker = \"broker.local\"\nvehicle = \"a\"",
            "mqtt.broker",
            34,
            "no ':PORT'",
        ),
        (
            "broker = \"h:0\"\nvehicle = \"a\"",
            "mqtt.broker",
            34,
            "1 to 65535",
        ),
        (
            "broker = \"h:99999\"\nvehicle = \"a\"",
            "mqtt.broker",
            34,
            "1 to 65535",
        ),
        (
            "broker = \"::1:1883\"\nvehicle = \"a\"",
            "mqtt.broker",
            34,
            "brackets",
        ),
        (
            "broker = \":1883\"\nvehicle = \"a\"",
            "mqtt.broker",
            34,
            "host is empty",
        ),
        (
            "broker = \"h:1\"\nvehicle = \"agv/17\"",
            "mqtt.vehicle",
            35,
            "topic segment",
        ),
        (
            "broker = \"h:1\"\nvehicle = \"agv+\"",
            "mqtt.vehicle",
            35,
            "topic segment",
        ),
        (
            "broker = \"h:1\"\nvehicle = \"\"",
            "mqtt.vehicle",
            35,
            "it is empty",
        ),
        (
            "broker = \"h:1\"\nvehicle = \"a\"\nrate_hz = 0",
            "mqtt.rate_hz",
            36,
            "1 to 40 Hz",
        ),
        (
            "broker = \"h:1\"\nvehicle = \"a\"\nkeep_alive_s = 0",
            "mqtt.keep_alive_s",
            36,
            "1 to 65535 s",
        ),
        (
            "broker = \"h:1\"\nvehicle = \"a\"\nmax_age_ms = 0",
            "mqtt.max_age_ms",
            36,
            "1 to 60000 ms",
        ),
        (
            "broker = \"h:1\"\nvehicle = \"a\"\npassword_file = \"/p\"",
            "mqtt.password_file",
            36,
            "needs a username",
        ),
        (
            "broker = \"h:1\"\nvehicle = \"a\"\nusername = \"u\"\npassword_file = \"\"",
            "mqtt.password_file",
            37,
            "must not be empty",
        ),
        (
            "broker = \"h:1\"\nvehicle = \"a\"\npassword = \"x\"",
            "mqtt.password",
            36,
            "password_file",
        ),
        (
            "vehicle = \"a\"",
            "mqtt.broker",
            33,
            "missing field `broker`",
        ),
    ];
    for (body, key, line, says) in cases {
        let e = fail(&with_mqtt(body));
        let shown = e.to_string();
        assert_eq!(&e.key, key, "{body}: {shown}");
        assert_eq!(e.location.map(|l| l.line), Some(*line), "{body}: {shown}");
        assert!(shown.contains(says), "{body}: {shown} should say {says:?}");
    }
}

#[test]
fn station_names_must_be_topic_segments_only_when_mqtt_is_on() {
    let text = BASE.replace("name = \"AS1\"", "name = \"AS 1/a\"");
    assert!(parse(&text, "t.toml").is_ok(), "no [mqtt]: any name");
    let e = fail(&format!(
        "{text}\n[mqtt]\nbroker = \"h:1\"\nvehicle = \"a\"\n"
    ));
    assert_eq!(e.key, "station[0].name", "{e}");
    assert_eq!(e.location.map(|l| l.line), Some(13), "{e}");
    assert!(
        e.to_string()
            .contains("\"AS 1/a\" cannot be an MQTT topic segment"),
        "{e}"
    );
    assert!(matches!(*e.kind, ErrorKind::BadTopicSegment { .. }));
}

#[test]
fn vehicle_limits_default_and_are_checked() {
    let c = parse(BASE, "t").unwrap();
    let d = dock_config::VehicleConfig::default();
    assert_eq!(c.vehicle, d);
    assert_eq!(d.max_speed, 2.0);
    assert!((d.max_turn_rate - 120f64.to_radians()).abs() < 1e-12);
    let with = |table: &str| BASE.replacen("[codes]", &format!("{table}\n\n[codes]"), 1);
    let c = parse(
        &with("[vehicle]\nmax_speed_m_s = 1.2\nmax_turn_rate_deg_s = 90\nmax_accel_m_s2 = 0.8"),
        "t",
    )
    .unwrap();
    assert_eq!(c.vehicle.max_speed, 1.2);
    assert!((c.vehicle.max_turn_rate - 90f64.to_radians()).abs() < 1e-12);
    assert_eq!(c.vehicle.max_accel, 0.8);
    assert_eq!(c.vehicle.max_angular_accel, d.max_angular_accel);
    // Line 10 is the key's line: `[vehicle]` opens line 9 of the edited file.
    for (table, key, says) in [
        (
            "[vehicle]\nmax_speed_m_s = 0.0",
            "vehicle.max_speed_m_s",
            "above 0 and at most 20 m/s",
        ),
        (
            "[vehicle]\nmax_speed_m_s = 25.0",
            "vehicle.max_speed_m_s",
            "25 is out of range",
        ),
        (
            "[vehicle]\nmax_turn_rate_deg_s = -5.0",
            "vehicle.max_turn_rate_deg_s",
            "at most 720°/s",
        ),
        (
            "[vehicle]\nmax_accel_m_s2 = nan",
            "vehicle.max_accel_m_s2",
            "not a finite number",
        ),
        (
            "[vehicle]\nmax_angular_accel_deg_s2 = 1e9",
            "vehicle.max_angular_accel_deg_s2",
            "at most 3600°/s²",
        ),
        (
            "[vehicle]\nmax_speed = 1.0",
            "vehicle.max_speed",
            "unknown field `max_speed`",
        ),
    ] {
        let err = fail(&with(table));
        let shown = err.to_string();
        assert_eq!(err.key, key, "{shown}");
        assert_eq!(err.location.map(|l| l.line), Some(10), "{shown}");
        assert!(shown.contains(says), "{shown} should say {says:?}");
    }
}

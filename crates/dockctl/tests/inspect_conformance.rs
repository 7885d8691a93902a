//! `dockctl inspect` on captures assembled byte by byte (none of our encoders or writers): a
//! real-layout nanoScan3 telegram (6812 bytes in 5 datagrams, the facts of kookoo9999/NanoScan3
//! and joelevander10/amrslam) inside pcap and pcapng files of the kinds tcpdump and Wireshark
//! write. Checks the documented fields of the JSON line and the summary, and the exit codes for
//! a cut-off file and a file that is no capture.

use std::path::PathBuf;
use std::process::{Command, Output};

use serde_json::Value;

const TOTAL: usize = 6812;
const BEAMS: usize = 1651;

fn put_u16(b: &mut [u8], at: usize, v: u16) {
    b[at..at + 2].copy_from_slice(&v.to_le_bytes());
}
fn put_u32(b: &mut [u8], at: usize, v: u32) {
    b[at..at + 4].copy_from_slice(&v.to_le_bytes());
}

/// Beam `i`: (distance, reflectivity, status). Beam 0 has no echo (40 000 mm, not valid), beam
/// 800 is a reflector hit, the rest are valid.
fn beam(i: usize) -> (u16, u8, u8) {
    match i {
        0 => (40_000, 0, 0x02),
        800 => (2_345, 250, 0x09),
        _ => ((500 + 3 * i) as u16, (i % 200) as u8, 0x01),
    }
}

/// GSS@76/16, derived@96/24, measurement@124/6608, local I/O@6744/64; gaps filled with 0xEE.
fn telegram() -> Vec<u8> {
    let mut b = vec![0xEEu8; TOTAL];
    b[0..4].copy_from_slice(&[b'R', 1, 3, 0]);
    put_u32(&mut b, 4, 21_470_000);
    put_u32(&mut b, 8, 21_470_001);
    b[12..16].fill(0);
    put_u32(&mut b, 16, 123_456);
    put_u32(&mut b, 20, 654_321);
    put_u16(&mut b, 24, 18_071);
    b[26..28].fill(0);
    put_u32(&mut b, 28, 81_588_594);
    let table: [(u16, u16); 6] = [(76, 16), (96, 24), (124, 6608), (0, 0), (0, 0), (6744, 64)];
    for (k, (off, size)) in table.iter().enumerate() {
        put_u16(&mut b, 32 + 4 * k, *off);
        put_u16(&mut b, 34 + 4 * k, *size);
    }
    b[76..92].copy_from_slice(&[1, 1, 0, 0, 2, 0, 0, 0, 0, 8, 1, 2, 3, 4, 0, 2]);
    put_u16(&mut b, 96, 1);
    put_u16(&mut b, 98, BEAMS as u16);
    put_u16(&mut b, 100, 30);
    put_u16(&mut b, 102, 0);
    put_u32(&mut b, 104, (-199_229_440i32) as u32);
    put_u32(&mut b, 108, 699_050);
    put_u32(&mut b, 112, 14);
    put_u32(&mut b, 116, 0);
    put_u32(&mut b, 124, BEAMS as u32);
    for i in 0..BEAMS {
        let (d, r, s) = beam(i);
        put_u16(&mut b, 128 + 4 * i, d);
        b[130 + 4 * i] = r;
        b[131 + 4 * i] = s;
    }
    for k in 0..64 {
        b[6744 + k] = k as u8;
    }
    b
}

/// The five UDP payloads: "MS3 ", "MD", 1.0, total, identification, offset, reserved, data.
fn datagrams(identification: u32) -> Vec<Vec<u8>> {
    let t = telegram();
    t.chunks(1436)
        .enumerate()
        .map(|(k, chunk)| {
            let mut d = b"MS3 MD\x01\x00".to_vec();
            d.extend_from_slice(&(TOTAL as u32).to_le_bytes());
            d.extend_from_slice(&identification.to_le_bytes());
            d.extend_from_slice(&((k * 1436) as u32).to_le_bytes());
            d.extend_from_slice(&[0; 4]);
            d.extend_from_slice(chunk);
            d
        })
        .collect()
}

/// IPv4 (checksum left 0, which readers do not check) + UDP 192.168.1.10:6060 → 192.168.1.100:6060.
fn ipv4_udp(payload: &[u8]) -> Vec<u8> {
    let total = 28 + payload.len();
    let mut p = vec![0x45, 0];
    p.extend_from_slice(&(total as u16).to_be_bytes());
    p.extend_from_slice(&[
        0, 1, 0x40, 0, 64, 17, 0, 0, 192, 168, 1, 10, 192, 168, 1, 100,
    ]);
    p.extend_from_slice(&6060u16.to_be_bytes());
    p.extend_from_slice(&6060u16.to_be_bytes());
    p.extend_from_slice(&((8 + payload.len()) as u16).to_be_bytes());
    p.extend_from_slice(&[0, 0]);
    p.extend_from_slice(payload);
    p
}

fn ethernet_vlan(ip: &[u8]) -> Vec<u8> {
    let mut f = vec![
        0, 0x1B, 0x21, 1, 2, 3, 0, 6, 0x77, 10, 11, 12, 0x81, 0, 0, 42, 8, 0,
    ];
    f.extend_from_slice(ip);
    f
}

fn sll2(ip: &[u8]) -> Vec<u8> {
    let mut f = vec![
        8, 0, 0, 0, 0, 0, 0, 3, 0, 1, 0, 6, 0, 6, 0x77, 10, 11, 12, 0, 0,
    ];
    f.extend_from_slice(ip);
    f
}

/// pcap, big-endian, nanosecond timestamps, Linux cooked v2 (`tcpdump -i any --nano` on a
/// big-endian host).
fn pcap_be_ns_sll2(frames: &[Vec<u8>]) -> Vec<u8> {
    let mut f = vec![0xA1, 0xB2, 0x3C, 0x4D, 0, 2, 0, 4, 0, 0, 0, 0, 0, 0, 0, 0];
    f.extend_from_slice(&262_144u32.to_be_bytes());
    f.extend_from_slice(&276u32.to_be_bytes());
    for (k, fr) in frames.iter().enumerate() {
        f.extend_from_slice(&1_624_487_988u32.to_be_bytes());
        f.extend_from_slice(&(500_000_000 + 100_000 * k as u32).to_be_bytes());
        f.extend_from_slice(&(fr.len() as u32).to_be_bytes());
        f.extend_from_slice(&(fr.len() as u32).to_be_bytes());
        f.extend_from_slice(fr);
    }
    f
}

/// pcapng, little-endian, one Ethernet interface in microseconds, an EPB comment on the first
/// packet and a custom block in between.
fn pcapng_vlan(frames: &[Vec<u8>]) -> Vec<u8> {
    fn block(ty: u32, mut body: Vec<u8>) -> Vec<u8> {
        while !body.len().is_multiple_of(4) {
            body.push(0);
        }
        let total = (12 + body.len()) as u32;
        let mut b = ty.to_le_bytes().to_vec();
        b.extend_from_slice(&total.to_le_bytes());
        b.extend_from_slice(&body);
        b.extend_from_slice(&total.to_le_bytes());
        b
    }
    let mut shb = 0x1A2B_3C4Du32.to_le_bytes().to_vec();
    shb.extend_from_slice(&[1, 0, 0, 0]);
    shb.extend_from_slice(&[0xFF; 8]);
    let mut f = block(0x0A0D_0D0A, shb);
    let mut idb = vec![1, 0, 0, 0];
    idb.extend_from_slice(&262_144u32.to_le_bytes());
    f.extend(block(1, idb));
    for (k, fr) in frames.iter().enumerate() {
        let us: u64 = 1_624_487_988_500_000 + 100 * k as u64;
        let mut body = 0u32.to_le_bytes().to_vec();
        body.extend_from_slice(&((us >> 32) as u32).to_le_bytes());
        body.extend_from_slice(&(us as u32).to_le_bytes());
        body.extend_from_slice(&(fr.len() as u32).to_le_bytes());
        body.extend_from_slice(&(fr.len() as u32).to_le_bytes());
        body.extend_from_slice(fr);
        while !body.len().is_multiple_of(4) {
            body.push(0);
        }
        if k == 0 {
            body.extend_from_slice(&[
                1, 0, 5, 0, b'f', b'i', b'r', b's', b't', 0, 0, 0, 0, 0, 0, 0,
            ]);
        }
        f.extend(block(6, body));
        if k == 2 {
            f.extend(block(0x0000_0BAD, vec![0, 0, 0x7F, 0xFF, 1, 2, 3, 4]));
        }
    }
    f
}

fn temp(name: &str, bytes: &[u8]) -> PathBuf {
    let p = std::env::temp_dir().join(format!("inspect-conf-{}-{name}", std::process::id()));
    std::fs::write(&p, bytes).unwrap();
    p
}

fn inspect(name: &str, bytes: &[u8], beams: bool) -> Output {
    let path = temp(name, bytes);
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_dockctl"));
    cmd.arg("inspect").arg(&path);
    if beams {
        cmd.arg("--beams");
    }
    let out = cmd.output().expect("dockctl runs");
    let _ = std::fs::remove_file(&path);
    out
}

fn check_line(v: &Value, capture_time: f64) {
    assert_eq!(v["source"], "192.168.1.10:6060", "{v}");
    assert_eq!(v["dst_port"], 6060);
    assert_eq!(v["identification"], 77);
    assert_eq!(v["datagrams"], 5);
    assert_eq!(v["length"], 6812);
    let t = v["capture_time"].as_f64().unwrap();
    assert!((t - capture_time).abs() < 1e-6, "{t}");
    assert_eq!(v["version"], "R1.3.0");
    assert_eq!(v["serial_number"], 21_470_000);
    assert_eq!(v["system_plug_serial"], 21_470_001);
    assert_eq!(v["channel"], 0);
    assert_eq!(v["sequence"], 123_456);
    assert_eq!(v["scan_number"], 654_321);
    assert_eq!(v["date_days"], 18_071);
    assert_eq!(v["time_ms"], 81_588_594);
    let b = &v["blocks"];
    for (k, off, size) in [
        ("general_system_state", 76, 16),
        ("derived_values", 96, 24),
        ("measurement_data", 124, 6608),
        ("local_io", 6744, 64),
    ] {
        assert_eq!(
            (b[k]["offset"].as_u64(), b[k]["size"].as_u64()),
            (Some(off), Some(size)),
            "{k}"
        );
    }
    assert!(
        b.get("intrusion_data").is_none() && b.get("application_data").is_none(),
        "{b}"
    );
    let d = &v["derived"];
    assert_eq!(d["multiplication_factor"], 1);
    assert_eq!(d["num_beams"], 1651);
    assert_eq!(d["scan_time_ms"], 30);
    assert_eq!(d["start_angle"], -199_229_440);
    assert_eq!(d["start_angle_deg"].as_f64(), Some(-47.5));
    assert_eq!(d["angular_resolution"], 699_050);
    let res = d["angular_resolution_deg"].as_f64().unwrap();
    assert!((res - 0.16667).abs() < 1e-5, "{res}");
    assert_eq!(d["interbeam_period_us"], 14);
    let s = &v["system_state"];
    assert_eq!(s["run_mode_active"], true);
    assert_eq!(s["device_error"], true);
    assert_eq!(s["application_error"], false);
    assert_eq!(s["monitoring_cases"], serde_json::json!([1, 2, 3, 4]));
    assert_eq!(v["beams"], 1651);
    assert_eq!(v["valid"], 1650);
    assert_eq!(v["reflector"], 1);
}

#[test]
fn inspect_prints_the_documented_fields_of_a_hand_made_nanoscan3_capture() {
    // Arrival out of order, as nothing in the protocol guarantees order.
    let ds = datagrams(77);
    let order = [1usize, 0, 4, 2, 3];
    let cases = [
        (
            "be-ns-sll2.pcap",
            pcap_be_ns_sll2(&order.map(|k| sll2(&ipv4_udp(&ds[k])))),
            1_624_487_988.5,
        ),
        (
            "vlan.pcapng",
            pcapng_vlan(&order.map(|k| ethernet_vlan(&ipv4_udp(&ds[k])))),
            1_624_487_988.5,
        ),
    ];
    for (name, file, t0) in cases {
        let out = inspect(name, &file, false);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "{name}: {stderr}");
        let stdout = String::from_utf8(out.stdout).unwrap();
        let lines: Vec<&str> = stdout.lines().collect();
        assert_eq!(lines.len(), 1, "{name}: {stdout}");
        let v: Value = serde_json::from_str(lines[0]).unwrap();
        check_line(&v, t0);
        assert!(v.get("distance_mm").is_none());
        assert!(
            stderr.contains(
                "summary: datagrams=5 scans=1 incomplete=0 malformed=0 rejected=0 duplicates=0 \
                 evicted=0 invalid=0 skipped=0"
            ),
            "{name}: {stderr}"
        );
    }
}

#[test]
fn inspect_beams_prints_raw_distances_reflectivity_and_status() {
    let ds = datagrams(77);
    let frames: Vec<Vec<u8>> = ds.iter().map(|d| sll2(&ipv4_udp(d))).collect();
    let out = inspect("beams.pcap", &pcap_be_ns_sll2(&frames), true);
    assert!(out.status.success());
    let v: Value =
        serde_json::from_slice(out.stdout.split(|&c| c == b'\n').next().unwrap()).unwrap();
    let d = v["distance_mm"].as_array().unwrap();
    let r = v["reflectivity"].as_array().unwrap();
    let s = v["status"].as_array().unwrap();
    assert_eq!((d.len(), r.len(), s.len()), (1651, 1651, 1651));
    for i in [0, 1, 800, 1650] {
        let (dist, refl, st) = beam(i);
        assert_eq!(d[i], u64::from(dist), "beam {i}");
        assert_eq!(r[i], u64::from(refl), "beam {i}");
        assert_eq!(s[i], u64::from(st), "beam {i}");
    }
}

#[test]
fn inspect_warns_on_a_cut_off_file_and_refuses_a_non_capture() {
    let ds = datagrams(77);
    let frames: Vec<Vec<u8>> = ds.iter().map(|d| sll2(&ipv4_udp(d))).collect();
    let file = pcap_be_ns_sll2(&frames);
    // Cut inside the last record: four datagrams were read, the scan stays incomplete, so
    // there is nothing to show (exit 1), and the cut is said.
    let out = inspect("cut.pcap", &file[..file.len() - 100], false);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("no scan to show"), "{stderr}");
    assert!(out.stdout.is_empty());
    assert!(
        stderr.contains("datagrams=4 scans=0 incomplete=1"),
        "{stderr}"
    );
    assert!(
        stderr.contains("capture ends inside a record after 4 complete records"),
        "{stderr}"
    );

    for (name, bytes, shown) in [
        ("empty.pcap", &b""[..], "(empty file)"),
        (
            "notes.pcap",
            &b"# not a capture\n"[..],
            "23 20 6E 6F 74 20 61 20",
        ),
    ] {
        let out = inspect(name, bytes, false);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{name}: {stderr}");
        assert!(
            stderr.contains(&format!("not a pcap or pcapng file: first bytes {shown}")),
            "{name}: {stderr}"
        );
    }
}

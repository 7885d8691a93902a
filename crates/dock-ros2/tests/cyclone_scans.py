#!/usr/bin/env python3
"""dockd-ros2's scanner topics against an independent DDS implementation (Cyclone DDS).

Run as root; it re-executes itself inside a private network namespace with loopback only
(`unshare -n`):

    target/ci-venv/bin/python crates/dock-ros2/tests/cyclone_scans.py

It starts dockd on fixtures/two-scanners (scanners `front` and `rear`), dockd-ros2, and
fake-scanner's replay of that fixture's capture (looped). It decodes the capture itself (pcap,
datagram reassembly, the data-output header, derived values and measurement blocks, as
sick-protocol.md describes them), independently of dockd's code, and checks with Cyclone DDS
readers using ROS 2's type names:

- `rt/front/scan` and `rt/rear/scan` (`sensor_msgs::msg::dds_::LaserScan_`, read best effort as
  Nav2's costmaps do): every LaserScan's ranges equal its scan's beams in the capture
  (distance × multiplication factor, m) within 1 mm, +inf for an infinite beam or one beyond
  range_max, NaN for an invalid one; intensities are the reflectivities; beam i's angle
  angle_min + i × angle_increment equals the capture's start angle + i × resolution (−90°, in
  rad) within 1e-6 rad; time_increment and scan_time are the derived values'; the frame is
  `<scanner>_laser`; the stamp equals the host_time of the scan's first beam that dockd gives
  on its own API (`beams` topic) within 1 µs, and lies `pose_offset_s` before the detect line's
  host_time (its last beam) within the clock filter's drift over one scan (at most 1000 ppm of
  it, 30 µs, plus the two µs roundings).
- `rt/tf_static` (`tf2_msgs::msg::dds_::TFMessage_`, reliable, transient local), read by a
  participant that joins after the bridge published: base_link → front_laser and → rear_laser
  are the mounts of the fixture's dockd.toml.
- `rt/diagnostics` (`diagnostic_msgs::msg::dds_::DiagnosticArray_`): once a second, both
  scanners OK while the replay streams; after the replay stops, each turns ERROR ("no scan")
  within dockd's silence timeout plus 2 s. Then dockd restarts on fake-scanner's both-legs scene
  rendered with a contamination warning from scan 60 to scan 130 (decoded here from the
  capture's general system state): the scanner's status turns WARN ("contamination warning")
  within 2 s of the arrival of scan 60 on the test's own API client, never before, and drops
  the warning within 2 s of scan 130 (while streaming a scanner may be WARN only for a
  counter that grew, e.g. scans a loaded host made dockd drop).

It prints `N passed, N failed`. Logs: target/ros2-scans/*.log.
"""
import json
import math
import os
import socket
import struct
import subprocess
import sys
import threading
import time
import tomllib
from dataclasses import dataclass

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", "..", ".."))
TARGET = os.path.abspath(os.environ.get("CARGO_TARGET_DIR", os.path.join(ROOT, "target")))
BIN = os.path.join(TARGET, "debug")
FIXTURE = os.path.join(ROOT, "fixtures", "two-scanners")
API = ("127.0.0.1", 7070)
LOGDIR = os.path.join(TARGET, "ros2-scans")
RUNTIME = os.path.join(LOGDIR, "run")
MIN_SCANS = 30
# Every wait is bounded: the whole test takes well under this.
DEADLINE_S = 120.0
# The contamination scene: the scanner reports a contamination warning from this scan (0-based)
# to the one before CLEAR, of SCENE_SCANS.
WARN_FROM, WARN_CLEAR, SCENE_SCANS = 60, 130, 200
RANGE_MIN, RANGE_MAX = 0.1, 40.0
CYCLONE_XML = """<CycloneDDS><Domain Id="any"><General><Interfaces>
<NetworkInterface address="127.0.0.1"/></Interfaces><AllowMulticast>false</AllowMulticast>
</General><Discovery><Peers><Peer address="127.0.0.1"/></Peers>
<ParticipantIndex>auto</ParticipantIndex><MaxAutoParticipantIndex>20</MaxAutoParticipantIndex>
</Discovery></Domain></CycloneDDS>"""

results = {"passed": 0, "failed": 0}


def check(name, ok, detail=""):
    results["passed" if ok else "failed"] += 1
    print(("ok   " if ok else "FAIL ") + name + (f": {detail}" if detail else ""), flush=True)
    return ok


def in_namespace():
    if os.environ.get("DOCKD_ROS2_NETNS") == "1":
        return
    env = dict(os.environ, DOCKD_ROS2_NETNS="1")
    r = subprocess.run(["unshare", "-n", sys.executable, os.path.abspath(__file__)] + sys.argv[1:], env=env)
    sys.exit(r.returncode)


def setup_loopback():
    subprocess.run(["ip", "link", "set", "lo", "up"], check=True)
    subprocess.run(["ip", "link", "set", "lo", "multicast", "on"], check=True)
    out = subprocess.run(["ip", "-o", "link"], capture_output=True, text=True, check=True).stdout
    links = [l.split(":")[1].strip() for l in out.splitlines()]
    assert links == ["lo"], f"namespace has more than loopback: {links}"


# ---------------------------------------------------------------- the capture, decoded here


@dataclass
class CaptureScan:
    scan_number: int
    factor: int
    start_angle: int
    resolution: int
    interbeam_us: int
    scan_time_ms: int
    beams: list  # (distance, reflectivity, status)
    state: int  # the general system state's first byte (0 without the block)


def udp_datagrams(path):
    """(destination port, UDP payload) of every IPv4 UDP frame of a classic pcap file."""
    data = open(path, "rb").read()
    magic = data[:4]
    assert magic in (b"\xd4\xc3\xb2\xa1", b"\x4d\x3c\xb2\xa1"), f"not a little-endian pcap: {magic.hex()}"
    link = struct.unpack_from("<I", data, 20)[0]
    at = 24
    while at + 16 <= len(data):
        _, _, incl, _ = struct.unpack_from("<IIII", data, at)
        frame = data[at + 16:at + 16 + incl]
        at += 16 + incl
        ip = frame[14:] if link == 1 else frame  # Ethernet or raw IP
        if link == 1 and frame[12:14] != b"\x08\x00":
            continue
        if not ip or ip[0] >> 4 != 4 or ip[9] != 17:
            continue
        ihl = (ip[0] & 15) * 4
        udp = ip[ihl:]
        dport = struct.unpack_from(">H", udp, 2)[0]
        length = struct.unpack_from(">H", udp, 4)[0]
        yield dport, udp[8:length]


def capture_scans(path):
    """{(destination port, scan number): CaptureScan}, and the span of the scan numbers (what a
    looped replay adds per loop)."""
    parts = {}
    scans = {}
    for port, d in udp_datagrams(path):
        if len(d) < 24 or d[:4] != b"MS3 ":
            continue
        total, ident, offset = struct.unpack_from("<III", d, 8)
        key = (port, ident)
        frags = parts.setdefault(key, {})
        frags[offset] = d[24:]
        if sum(len(p) for p in frags.values()) != total:
            continue
        inst = b"".join(frags[o] for o in sorted(frags))
        del parts[key]
        scan_number = struct.unpack_from("<I", inst, 20)[0]
        doff, dsize = struct.unpack_from("<HH", inst, 36)
        moff, msize = struct.unpack_from("<HH", inst, 40)
        if not (dsize and msize):
            continue
        factor, nbeams, scan_time = struct.unpack_from("<HHH", inst, doff)
        start, res, interbeam = struct.unpack_from("<iiI", inst, doff + 8)
        n = struct.unpack_from("<I", inst, moff)[0]
        beams = [struct.unpack_from("<HBB", inst, moff + 4 + 4 * i) for i in range(n)]
        goff, gsize = struct.unpack_from("<HH", inst, 32)
        state = inst[goff] if gsize else 0
        scans[(port, scan_number)] = CaptureScan(scan_number, factor, start, res, interbeam, scan_time, beams, state)
    numbers = [k[1] for k in scans]
    return scans, min(numbers), max(numbers) - min(numbers) + 1


def expected_range(distance, status, factor):
    """What the LaserScan must say of a beam (REP 117), or the metres it must equal."""
    m = distance * factor * 1e-3
    if status & 0x02:
        return math.inf
    if not status & 0x01:
        return math.nan
    if m > RANGE_MAX:
        return math.inf
    if m < RANGE_MIN:
        return -math.inf
    return m


# ---------------------------------------------------------------- ROS 2 types for Cyclone


def idl_types():
    from cyclonedds.idl import IdlStruct
    from cyclonedds.idl.types import float32, float64, int32, sequence, uint8, uint32

    @dataclass
    class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
        sec: int32
        nanosec: uint32

    @dataclass
    class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
        stamp: Time
        frame_id: str

    @dataclass
    class LaserScan(IdlStruct, typename="sensor_msgs::msg::dds_::LaserScan_"):
        header: Header
        angle_min: float32
        angle_max: float32
        angle_increment: float32
        time_increment: float32
        scan_time: float32
        range_min: float32
        range_max: float32
        ranges: sequence[float32]
        intensities: sequence[float32]

    @dataclass
    class Vector3(IdlStruct, typename="geometry_msgs::msg::dds_::Vector3_"):
        x: float64
        y: float64
        z: float64

    @dataclass
    class Quaternion(IdlStruct, typename="geometry_msgs::msg::dds_::Quaternion_"):
        x: float64
        y: float64
        z: float64
        w: float64

    @dataclass
    class Transform(IdlStruct, typename="geometry_msgs::msg::dds_::Transform_"):
        translation: Vector3
        rotation: Quaternion

    @dataclass
    class TransformStamped(IdlStruct, typename="geometry_msgs::msg::dds_::TransformStamped_"):
        header: Header
        child_frame_id: str
        transform: Transform

    @dataclass
    class TFMessage(IdlStruct, typename="tf2_msgs::msg::dds_::TFMessage_"):
        transforms: sequence[TransformStamped]

    @dataclass
    class KeyValue(IdlStruct, typename="diagnostic_msgs::msg::dds_::KeyValue_"):
        key: str
        value: str

    @dataclass
    class DiagnosticStatus(IdlStruct, typename="diagnostic_msgs::msg::dds_::DiagnosticStatus_"):
        level: uint8
        name: str
        message: str
        hardware_id: str
        values: sequence[KeyValue]

    @dataclass
    class DiagnosticArray(IdlStruct, typename="diagnostic_msgs::msg::dds_::DiagnosticArray_"):
        header: Header
        status: sequence[DiagnosticStatus]

    return locals()


# ---------------------------------------------------------------- dockd's own API


def parse_time(text):
    """RFC 3339 UTC with microseconds (dockd's host_time) as (whole seconds, microseconds)."""
    whole, frac = text.rstrip("Z").split(".")
    sec = int(time.mktime(time.strptime(whole, "%Y-%m-%dT%H:%M:%S"))) - time.timezone
    return sec, int(frac.ljust(6, "0")[:6])


class Api(threading.Thread):
    """dockd's `beams` (first-beam host_time per scan) and `scans` (detect lines) notifications."""

    def __init__(self):
        super().__init__(daemon=True)
        self.first = {}  # (scanner, sec, usec) -> scan number
        self.lines = {}  # (scanner, scan number) -> (host_time, pose_offset_s)
        self.arrived = {}  # (scanner, scan number) -> when its beams came (monotonic)
        self.lock = threading.Lock()

    def run(self):
        end = time.monotonic() + DEADLINE_S
        while time.monotonic() < end:
            try:
                with socket.create_connection(API, timeout=1.0) as s:
                    s.sendall(b'{"jsonrpc":"2.0","method":"subscribe","params":{"topics":["scans","beams"]},"id":1}\n')
                    s.settimeout(5.0)
                    for text in s.makefile("r"):
                        self.on_line(json.loads(text))
            except OSError:
                time.sleep(0.05)

    def on_line(self, msg):
        p = msg.get("params") or {}
        if "host_time" not in p:
            return
        with self.lock:
            if msg.get("method") == "beams":
                self.first[(p["scanner"],) + parse_time(p["host_time"])] = p["scan_number"]
                self.arrived.setdefault((p["scanner"], p["scan_number"]), time.monotonic())
            elif msg.get("method") == "scan":
                self.lines[(p["scanner"], p["scan_number"])] = (p["host_time"], p["pose_offset_s"])


def spawn(name, args, log):
    env = dict(os.environ, RUNTIME_DIRECTORY=RUNTIME)
    return subprocess.Popen([os.path.join(BIN, name)] + args, stdout=log, stderr=subprocess.STDOUT, env=env)


# ---------------------------------------------------------------- the checks


def verify_scans(got, api, capture, lo, span, ports):
    """Every LaserScan against its scan in the capture."""
    for scanner, samples in got.items():
        check(f"{scanner}: at least {MIN_SCANS} scans", len(samples) >= MIN_SCANS, f"{len(samples)} received")
        bad = []
        worst = {"range": 0.0, "angle": 0.0, "last": 0.0}
        for s in samples:
            problems = verify_one(scanner, s, api, capture, lo, span, ports, worst)
            if problems:
                bad.append(problems)
        check(f"{scanner}: every scan is the capture's beams, angles, times and first-beam stamp",
              not bad and samples,
              f"{len(bad)} bad of {len(samples)}; worst |range - capture| {worst['range'] * 1e3:.4f} mm, "
              f"|angle - capture| {worst['angle']:.2e} rad, "
              f"|stamp - (line host_time - pose_offset_s)| {worst['last'] * 1e6:.2f} us; first: {bad[:1]}")


def verify_one(scanner, s, api, capture, lo, span, ports, worst):
    h = s.header
    with api.lock:
        # The stamp to the µs is a key of dockd's first-beam host_times: equal within 1 µs.
        sn = api.first.get((scanner, h.stamp.sec, h.stamp.nanosec // 1000))
        line = api.lines.get((scanner, sn))
    if sn is None:
        return [f"no beams notification of {scanner} has host_time {h.stamp}"]
    c = capture.get((ports[scanner], lo + (sn - lo) % span))
    if c is None:
        return [f"scan {sn} not in the capture"]
    problems = []
    if h.frame_id != f"{scanner}_laser":
        problems.append(f"frame {h.frame_id!r}")
    if h.stamp.nanosec % 1000:
        problems.append(f"stamp {h.stamp} finer than dockd's µs")
    if len(s.ranges) != len(c.beams) or len(s.intensities) != len(c.beams):
        return problems + [f"{len(s.ranges)} ranges, {len(c.beams)} beams in the capture"]
    for i, (d, refl, status) in enumerate(c.beams):
        want, r = expected_range(d, status, c.factor), s.ranges[i]
        if math.isnan(want) or math.isinf(want):
            ok = (math.isnan(r) and math.isnan(want)) or r == want
        else:
            worst["range"] = max(worst["range"], abs(r - want))
            ok = abs(r - want) <= 1e-3
        if not ok or s.intensities[i] != refl:
            problems.append(f"beam {i}: {r} / {s.intensities[i]}, capture {d} x {c.factor} status {status:#x} reflectivity {refl}")
            break
        a = math.radians((c.start_angle + i * c.resolution) / 4194304.0 - 90.0)
        worst["angle"] = max(worst["angle"], abs(s.angle_min + i * s.angle_increment - a))
    if worst["angle"] > 1e-6:
        problems.append(f"angle off by {worst['angle']:.2e} rad")
    last_a = math.radians((c.start_angle + (len(c.beams) - 1) * c.resolution) / 4194304.0 - 90.0)
    if abs(s.angle_max - last_a) > 1e-6:
        problems.append(f"angle_max {s.angle_max}, capture {last_a}")
    if abs(s.time_increment - c.interbeam_us * 1e-6) > 1e-9 or abs(s.scan_time - c.scan_time_ms * 1e-3) > 1e-7:
        problems.append(f"time_increment {s.time_increment} scan_time {s.scan_time}, capture {c.interbeam_us} us {c.scan_time_ms} ms")
    if abs(s.range_min - RANGE_MIN) > 1e-7 or s.range_max != RANGE_MAX:
        problems.append(f"ranges {s.range_min}..{s.range_max}")
    # The scan was found by its stamp among dockd's `beams` notifications to the microsecond
    # (and the stamp has no finer part): it is that host_time of the first beam within 1 µs.
    if line is None:
        problems.append(f"no detect line of scan {sn}")
    else:
        sec, usec = parse_time(line[0])
        off = abs((sec - h.stamp.sec) + (usec * 1e-6 - h.stamp.nanosec * 1e-9) - line[1])
        worst["last"] = max(worst["last"], off)
        # The filter maps both ends of the scan with its drift estimate, which a looped replay on
        # a loaded host makes a few hundred ppm: allowed up to 1000 ppm over the scan, and the
        # two µs roundings. The last beam instead of the first would be 30 ms off.
        if off > line[1] * 1e-3 + 2e-6:
            problems.append(f"stamp {off * 1e6:.1f} us from the detect line's host_time - pose_offset_s")
    return problems


def verify_tf(dp, T, config):
    """A participant that joins late gets the mounts from tf_static."""
    from cyclonedds.core import Policy, Qos
    from cyclonedds.domain import DomainParticipant
    from cyclonedds.sub import DataReader
    from cyclonedds.topic import Topic
    from cyclonedds.util import duration

    late = DomainParticipant(0)
    qos = Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.Durability.TransientLocal,
              Policy.History.KeepLast(1))
    reader = DataReader(late, Topic(late, "rt/tf_static", T["TFMessage"]), qos=qos)
    got = []
    end = time.monotonic() + 10.0
    while not got and time.monotonic() < end:
        got = reader.take(N=10)
        time.sleep(0.05)
    if not check("tf_static: a late subscriber gets the mounts", bool(got), "" if got else "nothing within 10 s"):
        return
    tf = {t.child_frame_id: t for t in got[-1].transforms}
    problems = []
    for sc in config["scanner"]:
        t = tf.get(sc["name"] + "_laser")
        m = sc["mount"]
        if t is None:
            problems.append(f"no {sc['name']}_laser in {list(tf)}")
            continue
        q, p = t.transform.rotation, t.transform.translation
        yaw = math.radians(m.get("yaw_deg", 0.0))
        if t.header.frame_id != "base_link":
            problems.append(f"{sc['name']}: parent {t.header.frame_id!r}")
        if abs(p.x - m["x"]) > 1e-6 or abs(p.y - m["y"]) > 1e-6 or p.z != 0:
            problems.append(f"{sc['name']}: translation {p}")
        if abs(math.remainder(2 * math.atan2(q.z, q.w) - yaw, 2 * math.pi)) > 1e-6 or q.x != 0 or q.y != 0:
            problems.append(f"{sc['name']}: rotation {q}, mount yaw {yaw}")
    check("tf_static: base_link -> <scanner>_laser are dockd.toml's mounts", not problems, "; ".join(problems))


def diagnostics_levels(reader, seconds):
    """{status name: [levels]} of the DiagnosticArrays received within `seconds`."""
    levels = {}
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        for a in reader.take(N=10):
            for st in a.status:
                levels.setdefault(st.name, []).append((st.level, st.message))
        time.sleep(0.05)
    return levels


def contamination_scene():
    """fake-scanner's both-legs scene with a contamination warning from WARN_FROM to WARN_CLEAR,
    rendered to a capture and its dockd.toml."""
    scenes = os.path.join(ROOT, "fixtures", "scenes")
    text = open(os.path.join(scenes, "both-legs.toml")).read()
    text = text.replace('config = "as1.dockd.toml"', "config = %s" % json.dumps(os.path.join(scenes, "as1.dockd.toml")), 1)
    text += f'\n[[condition]]\nname = "contamination_warning"\nfrom_scan = {WARN_FROM}\nto_scan = {WARN_CLEAR}\n'
    out = os.path.join(LOGDIR, "contamination")
    os.makedirs(out, exist_ok=True)
    scene = os.path.join(out, "scene.toml")
    with open(scene, "w") as f:
        f.write(text)
    subprocess.run([os.path.join(BIN, "fake-scanner"), "synth", scene, "--out", out, "--scans", str(SCENE_SCANS)],
                   check=True, capture_output=True, timeout=120)
    return out


def first_at(levels, want):
    """When the first (level, message) of `levels` (monotonic time, level, message) met `want`."""
    return next((t for t, l, m in levels if want(l, m)), None)


def contamination(diag, api, logs, procs):
    """A contamination warning the scanner reports turns its diagnostics WARN within 2 s of the
    scan that first carries it (as the test's own API client received it), and OK again after
    the scan that clears it."""
    out = contamination_scene()
    capture, _, _ = capture_scans(os.path.join(out, "capture.pcap"))
    config = tomllib.load(open(os.path.join(out, "dockd.toml"), "rb"))
    port = int(config["scanner"][0]["listen"].rsplit(":", 1)[1])
    flagged = sorted(sn for (p, sn), c in capture.items() if p == port and c.state & 0x04)
    numbers = sorted(sn for (p, sn) in capture if p == port)
    check("contamination scene: the capture reports the warning from its scan to the clearing one",
          flagged == numbers[WARN_FROM:WARN_CLEAR], f"{len(flagged)} scans flagged")
    with api.lock:
        api.arrived.clear()  # the first dockd's scans had the same numbers
    dockd = spawn("dockd", ["--config", os.path.join(out, "dockd.toml")], logs["dockd"])
    procs.append(dockd)
    # Until the bridge reads the new dockd: its only scanner waits for a first scan.
    end = time.monotonic() + 15.0
    while time.monotonic() < end:
        names = {st.name: st.level for a in diag.take(N=10) for st in a.status}
        if names.get("dockd: scanner front") == 3 and "dockd: scanner rear" not in names:
            break
        time.sleep(0.05)
    replay = spawn("fake-scanner", ["replay", os.path.join(out, "capture.pcap"), "--map", f"{port}=127.0.0.1:{port}"],
                   logs["replay"])
    procs.append(replay)
    levels = []
    end = time.monotonic() + SCENE_SCANS * 0.0303 + 4.0
    while time.monotonic() < end:
        for a in diag.take(N=10):
            for st in a.status:
                if st.name == "dockd: scanner front":
                    levels.append((time.monotonic(), st.level, st.message))
        time.sleep(0.02)
    with api.lock:
        t_warn = api.arrived.get(("front", numbers[WARN_FROM]))
        t_clear = api.arrived.get(("front", numbers[WARN_CLEAR]))
    said = first_at(levels, lambda l, m: l == 1 and "contamination warning" in m)
    if not check("contamination: the warning's scan and the clearing one reached dockd's API",
                 t_warn is not None and t_clear is not None):
        return
    early = [x for x in levels if x[0] < t_warn and "contamination" in x[2]]
    check("contamination: diagnostics WARN within 2 s of the scan that reports it",
          said is not None and not early and said - t_warn <= 2.0,
          f"WARN {None if said is None else round(said - t_warn, 3)} s after the scan; before it: {early[:1]}")
    cleared = first_at([x for x in levels if x[0] > t_clear], lambda l, m: "contamination" not in m)
    check("contamination: back without the warning within 2 s of the clearing scan",
          cleared is not None and cleared - t_clear <= 2.0,
          f"{None if cleared is None else round(cleared - t_clear, 3)} s; last: {levels[-1:]}")


def main():
    in_namespace()
    setup_loopback()
    os.environ["CYCLONEDDS_URI"] = CYCLONE_XML
    from cyclonedds.core import Policy, Qos
    from cyclonedds.domain import DomainParticipant
    from cyclonedds.sub import DataReader
    from cyclonedds.topic import Topic
    from cyclonedds.util import duration

    T = idl_types()
    os.makedirs(RUNTIME, exist_ok=True)
    logs = {n: open(os.path.join(LOGDIR, n + ".log"), "w") for n in ("dockd", "dockd-ros2", "replay")}
    config_path = os.path.join(FIXTURE, "dockd.toml")
    config = tomllib.load(open(config_path, "rb"))
    ports = {sc["name"]: int(sc["listen"].rsplit(":", 1)[1]) for sc in config["scanner"]}
    capture, lo, span = capture_scans(os.path.join(FIXTURE, "capture.pcap"))
    print(f"capture: {len(capture)} scans of {sorted(ports)}", flush=True)
    procs = []
    try:
        dockd = spawn("dockd", ["--config", config_path], logs["dockd"])
        procs.append(dockd)
        bridge = spawn("dockd-ros2", ["--dockd", "%s:%d" % API], logs["dockd-ros2"])
        procs.append(bridge)
        api = Api()
        api.start()
        dp = DomainParticipant(0)
        sensor = Qos(Policy.Reliability.BestEffort, Policy.Durability.Volatile, Policy.History.KeepLast(5))
        readers = {n: DataReader(dp, Topic(dp, f"rt/{n}/scan", T["LaserScan"]), qos=sensor) for n in ports}
        reliable = Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.Durability.Volatile,
                       Policy.History.KeepLast(10))
        diag = DataReader(dp, Topic(dp, "rt/diagnostics", T["DiagnosticArray"]), qos=reliable)
        time.sleep(2.0)
        maps = []
        for port in sorted(set(ports.values())):
            maps += ["--map", f"{port}=127.0.0.1:{port}"]
        replay = spawn("fake-scanner", ["replay", os.path.join(FIXTURE, "capture.pcap")] + maps + ["--loop", "1000"],
                       logs["replay"])
        procs.append(replay)
        got = {n: [] for n in ports}
        end = time.monotonic() + DEADLINE_S / 4
        while min(len(v) for v in got.values()) < MIN_SCANS and time.monotonic() < end:
            for n, r in readers.items():
                got[n] += r.take(N=20)
            time.sleep(0.005)
        time.sleep(0.5)  # dockd's own notifications of the last scans
        verify_scans(got, api, capture, lo, span, ports)
        verify_tf(dp, T, config)
        diag.take(N=100)
        streaming = diagnostics_levels(diag, 3.0)
        for n in ports:
            lv = streaming.get(f"dockd: scanner {n}", [])
            # A loaded host may make dockd drop a scan now and then: a WARN naming the counter
            # that grew is right then; nothing else may be said of a streaming scanner.
            fine = all(l == 0 or (l == 1 and all(" more " in r for r in m.split("; "))) for l, m in lv)
            check(f"diagnostics: {n} OK (or WARN of a counter that grew) while streaming, about once a second",
                  2 <= len(lv) <= 5 and fine, repr(lv))
        replay.terminate()
        replay.wait(timeout=10)
        stopped = diagnostics_levels(diag, 3.0 + 2.0)
        for n in ports:
            lv = stopped.get(f"dockd: scanner {n}", [])
            check(f"diagnostics: {n} ERROR once its scans stop", any(l == 2 and "no scan" in m for l, m in lv), repr(lv[-3:]))
        dockd.terminate()
        dockd.wait(timeout=10)
        contamination(diag, api, logs, procs)
        check("bridge never exited", bridge.poll() is None)
    finally:
        for p in procs:
            if p.poll() is None:
                p.terminate()
        for p in procs:
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
    print(f"{results['passed']} passed, {results['failed']} failed")
    if results["failed"]:
        for n in logs:
            print(f"--- {n}.log (tail)")
            print("".join(open(logs[n].name).readlines()[-30:]))
    sys.exit(1 if results["failed"] else 0)


if __name__ == "__main__":
    main()

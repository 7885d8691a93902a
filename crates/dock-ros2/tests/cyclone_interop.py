#!/usr/bin/env python3
"""dockd-ros2 against an independent DDS implementation (Cyclone DDS), with ROS 2's type names.

Run as root; it re-executes itself inside a private network namespace with loopback only
(`unshare -n`), so no packet leaves the machine and no other DDS participant can join:

    target/ci-venv/bin/python crates/dock-ros2/tests/cyclone_interop.py

It starts dockd-ros2 first (dockd absent: it must keep retrying), a Cyclone DDS subscriber of
`rt/detected_dock_pose` (`geometry_msgs::msg::dds_::PoseStamped_`), then dockd and
fake-scanner's replay of fixtures/both-legs. Its own JSON-RPC client of dockd records the
docking pose of every scan by `host_time`. Every PoseStamped received must equal the docking
pose dockd reported for the scan with that stamp (within 1e-6), in `base_link`, with a unit
quaternion, stamped within 100 ms of receipt and never going backwards; at least 50 must come.
Then it restarts dockd and checks publishing resumes; publishes `nav_msgs::msg::dds_::Odometry_`
on `rt/odom` at 50 Hz stamped with the host's clock and checks through dockd's `status` that
dockd-ros2 forwarded them (after `auth` with the token file dockd created in
$RUNTIME_DIRECTORY) and dockd accepted them; publishes bad odometry (NaN, and a wrong type on
`rt/odom`) and checks dockd-ros2 logs it, skips it (dockd never sees a NaN) and keeps
publishing.
Binaries come from $CARGO_TARGET_DIR (default target)/debug.

With `--unix` the bridge reaches dockd over its Unix socket instead of TCP: dockd runs on a copy
of the fixture's configuration with `[api] socket` in the runtime directory, and the bridge gets
`--dockd PATH` (dockd removes the socket when it stops and makes it again at the restart).
"""
import json
import math
import os
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", "..", ".."))
# Absolute: dockd refuses a relative `[api] socket`, and the bridge reads a relative one as HOST:PORT.
TARGET = os.path.abspath(os.environ.get("CARGO_TARGET_DIR", os.path.join(ROOT, "target")))
BIN = os.path.join(TARGET, "debug")
FIXTURE = os.path.join(ROOT, "fixtures", "both-legs")
API = ("127.0.0.1", 7070)
RUNTIME = os.path.join(TARGET, "ros2-interop", "run")
# `--unix`: the bridge uses dockd's Unix socket (`[api] socket`); the test's own client stays on TCP.
UNIX = "--unix" in sys.argv[1:]
SOCKET = os.path.join(RUNTIME, "api.sock")
MIN_MESSAGES = 50
# Every wait is bounded: the whole test takes well under this.
DEADLINE_S = 60.0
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
    # RustDDS joins multicast groups on lo when it can; loopback only either way.
    subprocess.run(["ip", "link", "set", "lo", "multicast", "on"], check=True)
    out = subprocess.run(["ip", "-o", "link"], capture_output=True, text=True, check=True).stdout
    links = [l.split(":")[1].strip() for l in out.splitlines()]
    assert links == ["lo"], f"namespace has more than loopback: {links}"


def idl_types():
    from cyclonedds.idl import IdlStruct
    from cyclonedds.idl.types import array, float64, int32, int64, uint8, uint32, uint64

    @dataclass
    class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
        sec: int32
        nanosec: uint32

    @dataclass
    class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
        stamp: Time
        frame_id: str

    @dataclass
    class Point(IdlStruct, typename="geometry_msgs::msg::dds_::Point_"):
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
    class Pose(IdlStruct, typename="geometry_msgs::msg::dds_::Pose_"):
        position: Point
        orientation: Quaternion

    @dataclass
    class PoseStamped(IdlStruct, typename="geometry_msgs::msg::dds_::PoseStamped_"):
        header: Header
        pose: Pose

    @dataclass
    class Vector3(IdlStruct, typename="geometry_msgs::msg::dds_::Vector3_"):
        x: float64
        y: float64
        z: float64

    @dataclass
    class Twist(IdlStruct, typename="geometry_msgs::msg::dds_::Twist_"):
        linear: Vector3
        angular: Vector3

    @dataclass
    class PoseWithCovariance(IdlStruct, typename="geometry_msgs::msg::dds_::PoseWithCovariance_"):
        pose: Pose
        covariance: array[float64, 36]

    @dataclass
    class TwistWithCovariance(IdlStruct, typename="geometry_msgs::msg::dds_::TwistWithCovariance_"):
        twist: Twist
        covariance: array[float64, 36]

    @dataclass
    class Odometry(IdlStruct, typename="nav_msgs::msg::dds_::Odometry_"):
        header: Header
        child_frame_id: str
        pose: PoseWithCovariance
        twist: TwistWithCovariance

    # rmw_cyclonedds's service wire format: a request header (the client's id and a sequence
    # number) before the request or response members.
    @dataclass
    class TriggerRequest(IdlStruct, typename="std_srvs::srv::dds_::Trigger_Request_"):
        guid: uint64
        seq: int64
        structure_needs_at_least_one_member: uint8

    @dataclass
    class TriggerResponse(IdlStruct, typename="std_srvs::srv::dds_::Trigger_Response_"):
        guid: uint64
        seq: int64
        success: bool
        message: str

    @dataclass
    class WrongOdometry(IdlStruct, typename="std_msgs::msg::dds_::String_"):
        data: str

    return locals()


class Api(threading.Thread):
    """dockd's docking poses by host_time, from its own `scans` subscription."""

    def __init__(self):
        super().__init__(daemon=True)
        self.poses = {}
        self.motions = {}
        self.lock = threading.Lock()

    def run(self):
        end = time.monotonic() + DEADLINE_S
        while time.monotonic() < end:
            try:
                with socket.create_connection(API, timeout=1.0) as s:
                    s.sendall(b'{"jsonrpc":"2.0","method":"subscribe","params":{"topics":["scans"]},"id":1}\n')
                    f = s.makefile("r")
                    s.settimeout(5.0)
                    for text in f:
                        self.on_line(json.loads(text))
            except OSError:
                time.sleep(0.05)

    def on_line(self, msg):
        if msg.get("method") != "scan":
            return
        line = msg["params"]
        if "host_time" not in line:
            return
        with self.lock:
            for st in line["stations"]:
                self.poses.setdefault(line["host_time"], []).append(st["dock"])
                m = st.get("motion")
                self.motions[m] = self.motions.get(m, 0) + 1

    def lookup(self, host_time):
        with self.lock:
            return self.poses.get(host_time)


def stamp_text(t):
    """A ROS stamp as dockd writes host_time (RFC 3339 UTC, µs)."""
    whole = time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(t.sec))
    return f"{whole}.{t.nanosec // 1000:06d}Z"


# The ROS domain of the run: the bridge takes it from ROS_DOMAIN_ID (no --domain-id), as a ROS 2
# node does, and the Cyclone participants join it; a bridge on domain 0 is never seen.
DOMAIN = 7


def spawn(name, args, log):
    # dockd creates its API token in $RUNTIME_DIRECTORY, where dockd-ros2 reads it by default.
    env = dict(os.environ, RUNTIME_DIRECTORY=RUNTIME, ROS_DOMAIN_ID=str(DOMAIN))
    return subprocess.Popen([os.path.join(BIN, name)] + args, stdout=log, stderr=subprocess.STDOUT, env=env)


def status():
    """dockd's `status` result (a fresh connection)."""
    with socket.create_connection(API, timeout=2.0) as s:
        s.sendall(b'{"jsonrpc":"2.0","method":"status","id":1}\n')
        f = s.makefile("r")
        for text in f:
            msg = json.loads(text)
            if msg.get("id") == 1:
                return msg["result"]
    return {}


def start_dockd(logs):
    config = os.path.join(FIXTURE, "dockd.toml")
    if UNIX:
        text = open(config).read().replace("[api]\n", "[api]\nsocket = %s\n" % json.dumps(SOCKET), 1)
        config = os.path.join(TARGET, "ros2-interop", "dockd-unix.toml")
        with open(config, "w") as f:
            f.write(text)
    return spawn("dockd", ["--config", config], logs["dockd"])


def bridge_target():
    """What the bridge's --dockd says: the TCP address, or with --unix dockd's socket."""
    return SOCKET if UNIX else "%s:%d" % API


def main():
    in_namespace()
    setup_loopback()
    os.environ["CYCLONEDDS_URI"] = CYCLONE_XML
    from cyclonedds.core import Policy, Qos
    from cyclonedds.domain import DomainParticipant
    from cyclonedds.pub import DataWriter
    from cyclonedds.sub import DataReader
    from cyclonedds.topic import Topic
    from cyclonedds.util import duration

    T = idl_types()
    logdir = os.path.join(TARGET, "ros2-interop")
    os.makedirs(logdir, exist_ok=True)
    logs = {n: open(os.path.join(logdir, n + ".log"), "w") for n in ("dockd", "dockd-ros2", "replay")}
    os.makedirs(RUNTIME, exist_ok=True)
    token = os.path.join(RUNTIME, "token")
    if os.path.exists(token):
        os.remove(token)
    procs = []
    try:
        print("bridge reaches dockd at " + bridge_target(), flush=True)
        bridge = spawn("dockd-ros2", ["--dockd", bridge_target(), "--service-mapping", "cyclone"], logs["dockd-ros2"])
        procs.append(bridge)
        qos = Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.Durability.Volatile,
                  Policy.History.KeepLast(10))
        dp = DomainParticipant(DOMAIN)
        reader = DataReader(dp, Topic(dp, "rt/detected_dock_pose", T["PoseStamped"]), qos=qos)
        time.sleep(2.0)
        check("dockd absent: nothing published", len(reader.take(N=100)) == 0)
        check("dockd absent: bridge alive and retrying", bridge.poll() is None
              and "retrying" in open(logs["dockd-ros2"].name).read())
        dockd = start_dockd(logs)
        procs.append(dockd)
        api = Api()
        api.start()
        time.sleep(1.0)
        replay = spawn("fake-scanner", ["replay", os.path.join(FIXTURE, "capture.pcap"), "--to", "127.0.0.1:6060", "--loop", "100000"],
                       logs["replay"])
        procs.append(replay)
        got = receive(reader, MIN_MESSAGES, api)
        verify(got, api, "first run", MIN_MESSAGES)
        # dockd restarts: the bridge reconnects on its own and publishing resumes.
        dockd.terminate()
        dockd.wait(timeout=10)
        time.sleep(1.0)
        reader.take(N=1000)
        dockd = start_dockd(logs)
        procs.append(dockd)
        got = receive(reader, 20, api)
        verify(got, api, "after dockd restart", 20)
        seen = dict(api.motions)
        good_odometry(dp, T, qos)
        used = api.motions.get("odometry", 0) - seen.get("odometry", 0)
        check("odometry: station objects say motion \"odometry\"", used >= 20, f"{used} station objects")
        bad_odometry(dp, T, qos)
        time.sleep(1.0)
        reader.take(N=1000)
        got = receive(reader, 10, api)
        check("bad odometry: still publishing", len(got) >= 10, f"{len(got)} messages")
        text = open(logs["dockd-ros2"].name).read()
        check("bad odometry: logged", "odom message refused" in text and "not finite" in text)
        o = status().get("odometry", {})
        check("bad odometry: skipped by the bridge, never sent to dockd",
              o.get("rejected_by", {}).get("not_finite") == 0, json.dumps(o))
        services(dp, T, qos, reader, api)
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


def receive(reader, n, api):
    """(sample, receipt time) pairs until n arrived (bounded in time)."""
    got = []
    end = time.monotonic() + DEADLINE_S / 2
    while len(got) < n and time.monotonic() < end:
        for s in reader.take(N=100):
            got.append((s, time.time()))
        time.sleep(0.002)
    # Let dockd's own subscription catch up with the last ones.
    time.sleep(0.3)
    return got


def verify(got, api, what, least):
    check(f"{what}: at least {least} messages", len(got) >= least, f"{len(got)} received")
    bad = []
    last = None
    worst_age = 0.0
    for s, at in got:
        h = s.header
        stamp = h.stamp.sec + h.stamp.nanosec * 1e-9
        q = s.pose.orientation
        yaw = 2 * math.atan2(q.z, q.w)
        poses = api.lookup(stamp_text(h.stamp)) or []
        match = [p for p in poses if abs(p["x"] - s.pose.position.x) <= 1e-6 and abs(p["y"] - s.pose.position.y) <= 1e-6
                 and abs(math.remainder(p["yaw"] - yaw, 2 * math.pi)) <= 1e-6]
        norm = math.sqrt(q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w)
        age = at - stamp
        worst_age = max(worst_age, abs(age))
        problems = []
        if not match:
            problems.append(f"no dockd pose for {stamp_text(h.stamp)} equals {s.pose.position} yaw {yaw} (dockd: {poses})")
        if h.frame_id != "base_link":
            problems.append(f"frame {h.frame_id!r}")
        if abs(norm - 1) > 1e-9 or q.x != 0 or q.y != 0 or s.pose.position.z != 0:
            problems.append(f"not planar unit: {s.pose}")
        if not (-0.001 <= age <= 0.1):
            problems.append(f"stamp {age * 1000:.1f} ms from receipt")
        if last is not None and stamp < last:
            problems.append("stamp went backwards")
        last = stamp
        if problems:
            bad.append(problems)
    check(f"{what}: every pose is dockd's, base_link, unit quaternion, fresh, monotonic",
          not bad and got, f"{len(bad)} bad of {len(got)}; worst |receipt - stamp| {worst_age * 1000:.1f} ms; first: {bad[:1]}")


def call(dp, T, qos, name, seq):
    """Calls a std_srvs/Trigger service the way rmw_cyclonedds does; the response or None."""
    from cyclonedds.pub import DataWriter
    from cyclonedds.sub import DataReader
    from cyclonedds.topic import Topic

    rq = DataWriter(dp, Topic(dp, f"rq/{name}Request", T["TriggerRequest"]), qos=qos)
    rr = DataReader(dp, Topic(dp, f"rr/{name}Reply", T["TriggerResponse"]), qos=qos)
    guid = 0x0102030405060708
    end = time.monotonic() + 10.0
    sent = 0.0
    while time.monotonic() < end:
        if time.monotonic() - sent > 1.0:  # until discovery has matched both ends
            rq.write(T["TriggerRequest"](guid, seq, 0))
            sent = time.monotonic()
        for r in rr.take(N=10):
            if r.seq == seq:
                return r
        time.sleep(0.01)
    return None


def services(dp, T, qos, reader, api):
    """stop_detection stops publishing; start_detection resumes it."""
    r = call(dp, T, qos, "dockd/stop_detection", 1)
    check("stop service answers", r is not None and r.success, repr(r))
    time.sleep(0.5)
    reader.take(N=1000)
    time.sleep(1.0)
    check("stopped: nothing published", len(reader.take(N=1000)) == 0)
    r = call(dp, T, qos, "dockd/start_detection", 2)
    check("start service answers", r is not None and r.success, repr(r))
    got = receive(reader, 10, api)
    check("started: publishing again", len(got) >= 10, f"{len(got)} messages")


def odometry_msg(P, vx, wz, stamp):
    zero = P["Vector3"](0.0, 0.0, 0.0)
    pose = P["Pose"](P["Point"](0.0, 0.0, 0.0), P["Quaternion"](0.0, 0.0, 0.0, 1.0))
    sec = int(stamp)
    return P["Odometry"](
        header=P["Header"](P["Time"](sec, int((stamp - sec) * 1e9)), "odom"), child_frame_id="base_link",
        pose=P["PoseWithCovariance"](pose, [0.0] * 36),
        twist=P["TwistWithCovariance"](P["Twist"](P["Vector3"](vx, 0.0, 0.0), P["Vector3"](0.0, 0.0, wz)), [0.0] * 36))


def good_odometry(dp, T, qos):
    """nav_msgs/Odometry on rt/odom at 50 Hz, stamped now: dockd must accept what the bridge forwards."""
    odom = odom_writer(dp, T, qos)
    before = status().get("odometry", {}).get("accepted", 0)
    # The vehicle of both-legs stands still: its odometry says so. 3 s at 50 Hz, the first
    # ones perhaps before discovery has matched the bridge's reader.
    sent = 0
    for _ in range(150):
        odom.write(odometry_msg(T, 0.0, 0.0, time.time()))
        sent += 1
        time.sleep(0.02)
    time.sleep(0.5)
    o = status().get("odometry", {})
    accepted = o.get("accepted", 0) - before
    check("odometry: forwarded by the bridge and accepted by dockd", accepted >= 50,
          f"{accepted} of {sent} accepted; status.odometry {json.dumps(o)}")
    check("odometry: nothing refused", o.get("rejected", 1) == 0, json.dumps(o))
    check("odometry: fresh at dockd", o.get("last_age_s") is not None and o["last_age_s"] < 1.0, json.dumps(o))


WRITERS = {}


def odom_writer(dp, T, qos):
    """One writer of rt/odom (nav_msgs::msg::dds_::Odometry_) for the whole test."""
    from cyclonedds.pub import DataWriter
    from cyclonedds.topic import Topic

    if "odom" not in WRITERS:
        WRITERS["odom"] = DataWriter(dp, Topic(dp, "rt/odom", T["Odometry"]), qos=qos)
    return WRITERS["odom"]


def bad_odometry(dp, T, qos):
    """A NaN twist on odom, and a peer with the wrong type on rt/odom."""
    from cyclonedds.pub import DataWriter
    from cyclonedds.topic import Topic

    P = T
    odom = odom_writer(dp, T, qos)
    zero = P["Vector3"](0.0, 0.0, 0.0)
    pose = P["Pose"](P["Point"](0.0, 0.0, 0.0), P["Quaternion"](0.0, 0.0, 0.0, 1.0))
    now = time.time()
    msg = P["Odometry"](
        header=P["Header"](P["Time"](int(now), 0), "odom"), child_frame_id="base_link",
        pose=P["PoseWithCovariance"](pose, [0.0] * 36),
        twist=P["TwistWithCovariance"](P["Twist"](P["Vector3"](float("nan"), 0.0, 0.0), zero), [0.0] * 36))
    # A second participant publishes a wrong type on the same topic name.
    from cyclonedds.domain import DomainParticipant
    dp2 = DomainParticipant(DOMAIN)
    try:
        wrong = DataWriter(dp2, Topic(dp2, "rt/odom", P["WrongOdometry"]), qos=qos)
        for _ in range(20):
            wrong.write(P["WrongOdometry"]("not odometry"))
            odom.write(msg)
            time.sleep(0.05)
    except Exception as e:  # Cyclone may refuse a second type on one topic name locally.
        print(f"note: wrong-type writer: {e}")
        for _ in range(20):
            odom.write(msg)
            time.sleep(0.05)


if __name__ == "__main__":
    main()

#!/usr/bin/env python3
"""Writes the reference CDR bytes of the messages dockd-ros2 sends and receives, serialized by
rosbags (an encoder independent of ours) with ROS 2 Jazzy's type definitions.

    target/ci-venv/bin/python crates/dock-ros2/tests/cdr_reference.py > crates/dock-ros2/tests/cdr_reference.txt

Each line: a case name and the hex of the CDR body (the 4-byte encapsulation header cut off,
as RustDDS writes that itself). `msg.rs`'s tests build the same messages and compare; CI runs
this script and checks the committed file is what rosbags writes today.
"""
import math

from rosbags.typesys import Stores, get_types_from_msg, get_typestore

ts = get_typestore(Stores.ROS2_JAZZY)
# rosbags knows messages, not services: Trigger's request and response as the messages ROS's
# IDL generator makes of them (an empty request gets a placeholder byte), registered as
# messages: only the layout matters for the bytes.
ts.register(get_types_from_msg("uint8 structure_needs_at_least_one_member", "std_srvs/msg/Trigger_Request"))
ts.register(get_types_from_msg("bool success\nstring message", "std_srvs/msg/Trigger_Response"))
T = ts.types


def time(sec, nanosec):
    return T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec)


def header(sec, nanosec, frame):
    return T["std_msgs/msg/Header"](stamp=time(sec, nanosec), frame_id=frame)


def pose(x, y, yaw):
    P = T["geometry_msgs/msg/Point"]
    Q = T["geometry_msgs/msg/Quaternion"]
    return T["geometry_msgs/msg/Pose"](
        position=P(x=x, y=y, z=0.0),
        orientation=Q(x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2)),
    )


def vec(x, y, z):
    return T["geometry_msgs/msg/Vector3"](x=x, y=y, z=z)


def cases():
    import numpy as np

    ps = T["geometry_msgs/msg/PoseStamped"](
        header=header(1797156000, 593127000, "base_link"), pose=pose(1.503422, -0.002469, -0.034691)
    )
    yield "pose_stamped", ps, "geometry_msgs/msg/PoseStamped"
    cov = np.arange(36, dtype=np.float64)
    odo = T["nav_msgs/msg/Odometry"](
        header=header(1797156001, 5, "odom"),
        child_frame_id="base_link",
        pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose(1.0, 2.0, 0.5), covariance=cov),
        twist=T["geometry_msgs/msg/TwistWithCovariance"](
            twist=T["geometry_msgs/msg/Twist"](linear=vec(0.25, -0.01, 0.0), angular=vec(0.0, 0.0, 0.1)),
            covariance=cov * 2,
        ),
    )
    yield "odometry", odo, "nav_msgs/msg/Odometry"
    color = T["std_msgs/msg/ColorRGBA"](r=0.1, g=0.9, b=0.2, a=1.0)
    marker = T["visualization_msgs/msg/Marker"](
        header=header(1797156000, 593127000, "base_link"),
        ns="dock",
        id=0,
        type=0,
        action=0,
        pose=pose(1.5, 0.0, 0.25),
        scale=vec(0.3, 0.04, 0.04),
        color=color,
        lifetime=T["builtin_interfaces/msg/Duration"](sec=0, nanosec=200000000),
        frame_locked=False,
        points=[],
        colors=[],
        texture_resource="",
        texture=T["sensor_msgs/msg/CompressedImage"](
            header=header(0, 0, ""), format="", data=np.array([], dtype=np.uint8)
        ),
        uv_coordinates=[],
        text="",
        mesh_resource="",
        mesh_file=T["visualization_msgs/msg/MeshFile"](filename="", data=np.array([], dtype=np.uint8)),
        mesh_use_embedded_materials=False,
    )
    yield "marker_array", T["visualization_msgs/msg/MarkerArray"](markers=[marker]), "visualization_msgs/msg/MarkerArray"
    yield "trigger_response", T["std_srvs/msg/Trigger_Response"](success=True, message="detection started"), "std_srvs/msg/Trigger_Response"
    yield "trigger_request", T["std_srvs/msg/Trigger_Request"](structure_needs_at_least_one_member=0), "std_srvs/msg/Trigger_Request"
    scan = T["sensor_msgs/msg/LaserScan"](
        header=header(1797156000, 562877000, "front_laser"),
        angle_min=-2.3998277,
        angle_max=2.3998277,
        angle_increment=0.0017453293,
        time_increment=1.1e-5,
        scan_time=0.03,
        range_min=0.1,
        range_max=40.0,
        ranges=np.array([1.5, math.inf, math.nan, -math.inf, 12.345], dtype=np.float32),
        intensities=np.array([0.0, 255.0, 17.0, 3.0, 200.0], dtype=np.float32),
    )
    yield "laser_scan", scan, "sensor_msgs/msg/LaserScan"

    def transform(child, x, y, rotation):
        return T["geometry_msgs/msg/TransformStamped"](
            header=header(1797156000, 562877000, "base_link"),
            child_frame_id=child,
            transform=T["geometry_msgs/msg/Transform"](translation=vec(x, y, 0.0), rotation=rotation),
        )

    Q = T["geometry_msgs/msg/Quaternion"]
    tf = T["tf2_msgs/msg/TFMessage"](
        transforms=[
            transform("front_laser", 0.3, 0.0, Q(x=0.0, y=0.0, z=math.sin(0.125), w=math.cos(0.125))),
            transform("rear_laser", -0.3, 0.1, Q(x=0.0, y=1.0, z=0.0, w=0.0)),
        ]
    )
    yield "tf_message", tf, "tf2_msgs/msg/TFMessage"
    KV = T["diagnostic_msgs/msg/KeyValue"]
    S = T["diagnostic_msgs/msg/DiagnosticStatus"]
    diag = T["diagnostic_msgs/msg/DiagnosticArray"](
        header=header(1797156001, 0, ""),
        status=[
            S(level=1, name="dockd: scanner front", message="contamination warning", hardware_id="front",
              values=[KV(key="state", value="streaming"), KV(key="scans", value="1234")]),
            S(level=0, name="dockd: station AS1", message="markers ok", hardware_id="", values=[]),
        ],
    )
    yield "diagnostic_array", diag, "diagnostic_msgs/msg/DiagnosticArray"


for name, msg, typename in cases():
    data = bytes(ts.serialize_cdr(msg, typename))
    assert data[:2] == b"\x00\x01", data[:4]  # CDR, little endian
    print(name, data[4:].hex())

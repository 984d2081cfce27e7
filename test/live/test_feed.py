"""Unit tests of the live view's pure parts: CDR it writes, the arm, the feed's channels."""

from __future__ import annotations

import json
import math
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from foxglove_client import decode
from ilc_ros.core.model.robot import resolve_package_uri
from ilc_ros.live.arm import ArmKinematics, display_urdf, quat_from_rpy, quat_mul
from ilc_ros.live.feed import (
    DESIRED,
    ERROR,
    TRIAL_RMSE,
    LiveFeed,
    cdr_joint_state,
    cdr_string,
    cdr_tf,
)
from ilc_ros.transport import topics

URDF = resolve_package_uri("package://ilc_ros/urdf/open_manipulator_x.urdf")
JOINTS = ["joint1", "joint2", "joint3", "joint4"]


@pytest.mark.parametrize("names", [[], ["a"], ["joint1", "j2", "long_joint_name3"], JOINTS])
def test_joint_state_cdr_reads_back(names: list[str]) -> None:
    q = np.arange(len(names)) * 0.5 - 1.0
    v = np.arange(len(names)) * -2.25
    msg = decode(cdr_joint_state(names, 1_765_000_000_123_456_789, q, v),
                 "sensor_msgs/msg/JointState")
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (1_765_000_000, 123_456_789)
    assert list(msg.name) == names
    np.testing.assert_array_equal(msg.position, q)
    np.testing.assert_array_equal(msg.velocity, v)
    assert len(msg.effort) == 0


def test_tf_and_string_cdr_read_back() -> None:
    tf = [("world", "link1", (0.1, -0.2, 0.3), (0.0, 0.0, math.sin(0.5), math.cos(0.5))),
          ("link1", "a_longer_child", (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))]
    msg = decode(cdr_tf(tf, 2_500_000_001), "tf2_msgs/msg/TFMessage")
    assert [t.child_frame_id for t in msg.transforms] == ["link1", "a_longer_child"]
    assert msg.transforms[0].header.frame_id == "world"
    assert msg.transforms[0].header.stamp.nanosec == 500_000_001
    assert msg.transforms[0].transform.translation.y == -0.2
    assert msg.transforms[0].transform.rotation.w == math.cos(0.5)
    assert decode(cdr_string("<robot/>ü"), "std_msgs/msg/String").data == "<robot/>ü"


def test_quaternions_against_rotation_matrices() -> None:
    def mat(q: tuple[float, ...]) -> np.ndarray:
        x, y, z, w = q
        return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                         [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                         [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])

    r, p, y = 0.3, -0.7, 1.9
    rx = np.array([[1, 0, 0], [0, math.cos(r), -math.sin(r)], [0, math.sin(r), math.cos(r)]])
    ry = np.array([[math.cos(p), 0, math.sin(p)], [0, 1, 0], [-math.sin(p), 0, math.cos(p)]])
    rz = np.array([[math.cos(y), -math.sin(y), 0], [math.sin(y), math.cos(y), 0], [0, 0, 1]])
    np.testing.assert_allclose(mat(quat_from_rpy(r, p, y)), rz @ ry @ rx, atol=1e-12)
    a, b = quat_from_rpy(0.1, 0.2, 0.3), quat_from_rpy(-1.0, 0.5, 2.0)
    np.testing.assert_allclose(mat(quat_mul(a, b)), mat(a) @ mat(b), atol=1e-12)


def test_arm_chain_matches_pinocchio() -> None:
    """The end effector from chaining the transforms equals Pinocchio's forward kinematics."""
    import pinocchio as pin

    arm = ArmKinematics(URDF, JOINTS)
    q = np.array([0.4, -0.3, 0.8, -1.1])
    frames = {c: (p, np.array(xyz), quat) for p, c, xyz, quat in arm.static() + arm.moving(q)}

    def pose(link: str) -> pin.SE3:
        if link not in frames:
            return pin.SE3.Identity()
        parent, xyz, (x, y, z, w) = frames[link]
        return pose(parent) * pin.SE3(pin.Quaternion(w, x, y, z).matrix(), xyz)

    model = pin.buildModelFromUrdf(str(URDF))
    data = model.createData()
    pin.framesForwardKinematics(model, data, q)
    ee = data.oMf[model.getFrameId("end_effector_link")]
    np.testing.assert_allclose(pose("end_effector_link").translation, ee.translation, atol=1e-12)
    np.testing.assert_allclose(pose("end_effector_link").rotation, ee.rotation, atol=1e-12)


def test_display_urdf_adds_visuals_and_keeps_the_chain() -> None:
    root = ET.fromstring(display_urdf(URDF))
    links = {ln.get("name"): ln for ln in root.iter("link")}
    assert links["link2"].find("visual") is not None
    assert links["link5"].find("visual/geometry/cylinder") is not None
    assert len(list(root.iter("joint"))) == len(list(ET.parse(URDF).getroot().iter("joint")))


def _event(kind: str, k: int, **fields: object) -> bytes:
    return cdr_string(json.dumps({"event": kind, "trial": k, **fields}))


def test_feed_derives_desired_error_and_figures() -> None:
    from ilc_ros.core.trajectory import Knots
    from ilc_ros.transport.cdr import JointStateWriter
    from ilc_ros.transport.messages import reference_msg
    from rclpy.serialization import serialize_message

    out: list[tuple[str, bytes, int]] = []
    feed = LiveFeed(JOINTS, URDF, lambda c, d, t: out.append((c, d, t)))
    start, period, n = 10**9, 10**6, 50
    t = np.arange(6) * 0.01
    knots = Knots(np.arange(6, dtype=np.int64) * 10_000_000, np.outer(t, [1, 2, 3, 4]),
                  np.tile([1.0, 2, 3, 4], (6, 1)), np.zeros((6, 4)))
    feed.on_message(topics.REFERENCE, serialize_message(reference_msg(knots, JOINTS, start)),
                    start)
    feed.on_message(topics.EVENTS, _event("prepare", 3, start_ns=start, n_samples=n,
                                          period_ns=period), start)
    w = JointStateWriter(JOINTS)
    q = np.array([0.001, 0.0, -0.001, 0.002])
    feed.on_message(topics.JOINT_STATES, w.state(start + 10 * period, q, np.zeros(4),
                                                 np.zeros(4)), start + 10 * period)
    got = {c: d for c, d, _ in out}
    qd = decode(got[DESIRED], "sensor_msgs/msg/JointState")
    np.testing.assert_allclose(qd.position, 0.01 * np.array([1, 2, 3, 4]), atol=1e-12)
    e = decode(got[ERROR], "sensor_msgs/msg/JointState")
    np.testing.assert_array_equal(e.position, np.asarray(qd.position) - q)
    assert feed.progress()["sample"] == 11 and feed.progress()["of"] == n
    np.testing.assert_allclose(feed.progress()["rmse"], np.abs(e.position), atol=1e-6)
    feed.on_message(topics.EVENTS, _event("end", 3, status="learning", rmse=[1e-3, 2e-3, 0, 4],
                                          samples=n), start + n * period)
    fig = json.loads(dict((c, d) for c, d, _ in out)[TRIAL_RMSE])
    assert fig["trial"] == 3 and fig["rmse"] == [1e-3, 2e-3, 0, 4]
    assert fig["log10_rmse"][0] == pytest.approx(-3.0)


def test_feed_makes_only_what_is_wanted() -> None:
    out: list[str] = []
    feed = LiveFeed(JOINTS, URDF, lambda c, d, t: out.append(c),
                    wanted=lambda c: c == topics.EVENTS)
    assert feed.sources() == {topics.EVENTS}
    feed.on_message(topics.EFFORT_FB, b"\x00\x01\x00\x00", 0)
    feed.on_message(topics.EVENTS, _event("end", 0, status="x", rmse=[1.0]), 0)
    feed.statics()
    assert out == [topics.EVENTS]


def test_layout_is_current_and_plots_only_served_channels() -> None:
    import re
    import subprocess
    import sys
    from pathlib import Path

    from ilc_ros.live.feed import OUTPUTS

    root = Path(__file__).resolve().parents[2]
    res = subprocess.run([sys.executable, str(root / "scripts" / "make_layout.py"), "--check"],
                         capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    text = (root / "foxglove" / "ilc_ros.json").read_text()
    doc = json.loads(text)
    used = set(re.findall(r'"(/[a-z_/]+)[.\[]', text)) | {
        p["topic"] for p in doc["configById"]["3D!arm"]["layers"].values() if p.get("topic")}
    assert used and used <= set(OUTPUTS), used - set(OUTPUTS)

    def panels(node: object) -> set[str]:
        if isinstance(node, str):
            return {node}
        assert isinstance(node, dict)
        return panels(node["first"]) | panels(node["second"])

    shown = panels(doc["layout"])
    for tab in doc["configById"]["Tab!views"]["tabs"]:
        shown |= panels(tab["layout"])
    assert shown == set(doc["configById"])  # every panel placed, none missing


def test_feed_that_missed_the_events_takes_the_grid_from_the_reference() -> None:
    from ilc_ros.core.trajectory import Knots
    from ilc_ros.transport.cdr import JointStateWriter
    from ilc_ros.transport.messages import reference_msg
    from rclpy.serialization import serialize_message

    out: list[tuple[str, bytes, int]] = []
    feed = LiveFeed(JOINTS, URDF, lambda c, d, t: out.append((c, d, t)), period_ns=10**6)
    start, t = 5 * 10**9, np.arange(6) * 0.01
    knots = Knots(np.arange(6, dtype=np.int64) * 10_000_000, np.outer(t, [1, 2, 3, 4]),
                  np.tile([1.0, 2, 3, 4], (6, 1)), np.zeros((6, 4)))
    feed.on_message(topics.REFERENCE, serialize_message(reference_msg(knots, JOINTS, start)),
                    start)
    ns = start + 20 * 10**6
    feed.on_message(topics.JOINT_STATES, JointStateWriter(JOINTS).state(
        ns, np.zeros(4), np.zeros(4), np.zeros(4)), ns)
    qd = decode(dict((c, d) for c, d, _ in out)[DESIRED], "sensor_msgs/msg/JointState")
    np.testing.assert_allclose(qd.position, 0.02 * np.array([1, 2, 3, 4]), atol=1e-12)
    assert feed.progress()["of"] == 51  # knots to 50 ms at 1 ms


def test_feed_leaves_the_run_up_out_of_the_running_rmse() -> None:
    from ilc_ros.core.trajectory import Knots
    from ilc_ros.transport.cdr import JointStateWriter
    from ilc_ros.transport.messages import reference_msg
    from rclpy.serialization import serialize_message

    feed = LiveFeed(JOINTS, URDF, lambda c, d, t: None, scored_from=20)
    start, period, n = 10**9, 10**6, 50
    knots = Knots(np.arange(6, dtype=np.int64) * 10_000_000, np.zeros((6, 4)),
                  np.zeros((6, 4)), np.zeros((6, 4)))
    feed.on_message(topics.REFERENCE, serialize_message(reference_msg(knots, JOINTS, start)),
                    start)
    feed.on_message(topics.EVENTS, _event("prepare", 0, start_ns=start, n_samples=n,
                                          period_ns=period), start)
    w = JointStateWriter(JOINTS)
    for i, err in ((5, 1.0), (19, 1.0), (20, 0.002), (30, 0.004)):  # run-up: 1 rad off
        ns = start + i * period
        feed.on_message(topics.JOINT_STATES, w.state(ns, np.full(4, err), np.zeros(4),
                                                     np.zeros(4)), ns)
    p = feed.progress()
    assert p["sample"] == 31
    # (rounded to 1 µrad; the run-up, 1 rad off, would give ~0.28 rad)
    np.testing.assert_allclose(p["rmse"], np.sqrt((0.002**2 + 0.004**2) / 2), atol=1e-6)

"""The CDR readers and writers of transport.cdr against rclpy's own (de)serialisation."""

from __future__ import annotations

import random

import numpy as np
import pytest
from ilc_ros.core.control.joints import JointMap
from ilc_ros.core.control.safety import StateGuard
from ilc_ros.core.errors import IlcShapeError, IlcValueError
from ilc_ros.transport.cdr import (
    CommandWriter,
    JointStateReader,
    JointStateWriter,
    cdr_stamp_ns,
    parse_float64_array,
    parse_joint_state,
)
from ilc_ros.transport.messages import raw_joint_state
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension


def _random_state(rng: random.Random) -> JointState:
    m = JointState()
    m.header.stamp.sec = rng.randint(-2**31, 2**31 - 1)
    m.header.stamp.nanosec = rng.randint(0, 999_999_999)
    m.header.frame_id = "f" * rng.randint(0, 9)  # shifts every later alignment
    k = rng.randint(0, 6)
    m.name = [("é" if rng.random() < 0.2 else "j") * rng.randint(0, 7) + str(i)
              for i in range(k)]
    for field in ("position", "velocity", "effort"):
        n = rng.choice([0, k, rng.randint(0, 5)])
        setattr(m, field, [rng.uniform(-1e3, 1e3) for _ in range(n)])
    return m


def test_parse_equals_the_message_it_was_serialised_from() -> None:
    rng = random.Random(7)
    reader = JointStateReader()
    for _ in range(2000):
        m = _random_state(rng)
        data = serialize_message(m)
        for _ in range(2):  # the second parse reuses the decoded name block
            r = reader.parse(data)
            assert r.ns == m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
            assert cdr_stamp_ns(data) == r.ns
            assert list(r.name) == list(m.name)
            for field in ("position", "velocity", "effort"):
                assert list(getattr(r, field)) == list(getattr(m, field)), field


def test_a_changed_name_block_is_decoded_again() -> None:
    a, b = JointState(), JointState()
    a.name, b.name = ["joint1", "joint2"], ["joint1", "jointX"]
    reader = JointStateReader()
    assert reader.parse(serialize_message(a)).name == ("joint1", "joint2")
    assert reader.parse(serialize_message(b)).name == ("joint1", "jointX")
    assert reader.parse(serialize_message(a)).name == ("joint1", "joint2")


def test_readers_do_not_share_their_name_memory() -> None:
    # Nodes composed in one process each hold a reader: one's cache is not another's.
    a, b = JointState(), JointState()
    a.name, b.name = ["joint1", "joint2"], ["joint1", "jointX"]
    r1, r2 = JointStateReader(), JointStateReader()
    r1.parse(serialize_message(a))
    assert r2.parse(serialize_message(b)).name == ("joint1", "jointX")
    assert r1.parse(serialize_message(a)).name == ("joint1", "joint2")
    assert r1._last != r2._last


@pytest.mark.parametrize("cut", [3, 11, 20, 30, 50, 58])
def test_truncated_bytes_are_a_named_error(cut: int) -> None:
    # The content ends at byte 60 (rclpy's buffer may carry a few junk bytes past it).
    m = JointState()
    m.name, m.position = ["joint1"], [0.5]
    data = serialize_message(m)
    with pytest.raises(IlcValueError):
        parse_joint_state(data[:cut])


def test_absurd_lengths_are_a_named_error() -> None:
    with pytest.raises(IlcValueError):
        parse_joint_state(b"\x00\x01\x00\x00" + b"\xff" * 40)


def test_guard_treats_parsed_and_rclpy_messages_alike() -> None:
    m = JointState()
    m.header.stamp.sec = 3
    m.name = ["b", "a"]
    m.position, m.velocity = [0.2, 0.1], [0.0, 1.0]
    lim = np.array([2.0, 2.0])
    g1 = StateGuard(["a", "b"], -lim, lim, lim * 10)
    g2 = StateGuard(["a", "b"], -lim, lim, lim * 10)
    ns1, q1, v1 = g1.take(raw_joint_state(m))
    ns2, q2, v2 = g2.take(parse_joint_state(serialize_message(m)))
    assert ns1 == ns2 == 3 * 10**9
    np.testing.assert_array_equal(q1, [0.1, 0.2])
    np.testing.assert_array_equal(q1, q2)
    np.testing.assert_array_equal(v1, v2)
    m.position = [float("nan"), 0.0]
    with pytest.raises(IlcValueError):
        g2.take(parse_joint_state(serialize_message(m)))
    assert JointMap(["a"]).take(("a",), (1.5,), "effort").tolist() == [1.5]


def test_float64_array_parse_equals_rclpy() -> None:
    rng = random.Random(3)
    for _ in range(2000):
        m = Float64MultiArray()
        m.layout.dim = [MultiArrayDimension(label="l" * rng.randint(0, 6),
                                            size=rng.randint(0, 9), stride=rng.randint(0, 99))
                        for _ in range(rng.randint(0, 3))]  # shifts the data's alignment
        m.layout.data_offset = rng.randint(0, 5)
        m.data = [rng.uniform(-1e6, 1e6) for _ in range(rng.randint(0, 7))]
        assert list(parse_float64_array(serialize_message(m))) == list(m.data)
    with pytest.raises(IlcValueError):
        parse_float64_array(b"\x00\x01\x00\x00\x00\x00\x00\x00\x00\x00\x00\x00\x09")
    with pytest.raises(IlcValueError):
        parse_float64_array(b"\x00\x01")


@pytest.mark.parametrize("k", [0, 1, 4, 7])
def test_written_joint_states_deserialise_to_what_was_written(k: int) -> None:
    rng = np.random.default_rng(k)
    names = [("é" if i % 3 else "joint") * (i % 4) + str(i) for i in range(k)]
    w = JointStateWriter(names)
    for _ in range(200):  # the same writer again and again: nothing of one leaks into another
        ns = int(rng.integers(0, 2**31 * 10**9))
        q, v, tau = rng.normal(size=(3, k)) * 1e3
        for state in (True, False):
            data = w.state(ns, q, v, tau) if state else w.effort(ns, tau)
            fields = (q, v, tau) if state else (np.zeros(0), np.zeros(0), tau)
            m = deserialize_message(data, JointState)
            assert m.header.stamp.sec * 10**9 + m.header.stamp.nanosec == ns
            assert m.header.frame_id == "" and list(m.name) == names
            for field, want in zip(("position", "velocity", "effort"), fields, strict=True):
                np.testing.assert_array_equal(np.asarray(getattr(m, field)), want)
            assert w.last == data
            assert parse_joint_state(data).ns == ns == cdr_stamp_ns(data)


def test_written_commands_deserialise_to_what_was_written() -> None:
    rng = np.random.default_rng(3)
    for n in (0, 1, 4, 9):
        w = CommandWriter(n)
        for _ in range(50):
            tau = rng.normal(size=n)
            data = w.command(tau)
            m = deserialize_message(data, Float64MultiArray)
            np.testing.assert_array_equal(np.asarray(m.data), tau)
            assert list(m.layout.dim) == [] and m.layout.data_offset == 0
            assert parse_float64_array(data) == tuple(tau)


def test_a_writer_refuses_the_wrong_number_of_values() -> None:
    with pytest.raises(IlcShapeError, match="expected 4 values, got 3"):
        JointStateWriter(["a", "b", "c", "d"]).effort(0, np.zeros(3))
    with pytest.raises(IlcShapeError):
        CommandWriter(4).command(np.zeros(5))
    with pytest.raises(IlcValueError, match="does not fit"):
        JointStateWriter(["a"]).effort(2**31 * 10**9, np.zeros(1))

"""The loop's CDR bytes (etilc_msgs_py/wire.py) against rclpy's own serializer, layout by layout."""

from __future__ import annotations

import math
from array import array

import pytest
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from etilc_msgs_py import wire
from etilc_msgs_py.convert import forward_command, joint_state, set_stamp

NAME_LISTS = [["joint1", "joint2"], ["a"], ["shoulder", "elbow", "wrist_x"], ["j" * 5, "k" * 6, "l" * 7, "m" * 8],
              [f"panda_joint{i}" for i in range(1, 8)]]
STAMPS = [0, 1_000_000_000, 1_734_000_123_456_789_012, 5_000]


def same_as_rclpy(raw: bytes, msg: object) -> None:
    """`raw` is `msg` as rclpy serializes it: the same message read back, the same bytes but for
    the padding (which rclpy's serializer leaves unset) and what it appends past the data."""
    expected = bytes(serialize_message(msg))
    assert deserialize_message(raw, type(msg)) == msg
    assert len(expected) - 8 <= len(raw) <= len(expected)  # rmw_fastrtps sizes by its bound: up to 8 bytes more
    differ = [i for i, (a, b) in enumerate(zip(raw, expected)) if a != b]
    assert all(raw[i] == 0 for i in differ), differ  # only padding, which we zero


def state(names: list[str], stamp_ns: int, *, frame: str = "", effort: bool = True) -> JointState:
    n = len(names)
    msg = JointState(name=names)
    msg.header.frame_id = frame
    set_stamp(msg.header.stamp, stamp_ns)
    msg.position = array("d", [0.1 * (i + 1) for i in range(n)])
    msg.velocity = array("d", [-0.3 * (i + 1) for i in range(n)])
    msg.effort = array("d", [7.5 * i for i in range(n)] if effort else [])
    return msg


@pytest.mark.parametrize("names", NAME_LISTS, ids=lambda n: f"{len(n)}joints")
@pytest.mark.parametrize("stamp_ns", STAMPS)
def test_the_state_writer_gives_rclpys_bytes(names: list[str], stamp_ns: int) -> None:
    n = len(names)
    msg = state(names, stamp_ns)
    writer = wire.JointStateWriter(names, (n, n, n))
    got = writer.pack(stamp_ns, list(msg.position), list(msg.velocity), list(msg.effort))
    same_as_rclpy(got, msg)
    assert len(got) == writer.size
    command = wire.JointStateWriter(names, (0, 0, n))  # a stamped command: names and efforts only
    expected = JointState(name=names)
    set_stamp(expected.header.stamp, stamp_ns)
    expected.effort = array("d", [1.5, -2.0, 3.25, 0.0, 1e300, -1e-300, 0.5][:n])
    same_as_rclpy(command.pack(stamp_ns, (), (), list(expected.effort)), expected)


@pytest.mark.parametrize("names", NAME_LISTS, ids=lambda n: f"{len(n)}joints")
@pytest.mark.parametrize("frame", ["", "base", "world_frame"])
def test_the_reader_takes_a_learned_layout_and_reads_rclpys_values(names: list[str], frame: str) -> None:
    reader = wire.JointStateReader(names)
    raw = bytes(serialize_message(state(names, 1_000_000_007, frame=frame)))
    assert reader.read(raw) is None  # nothing learned yet
    reader.learn(raw)
    for stamp in STAMPS:
        msg = state(names, stamp, frame=frame)
        msg.position = array("d", [math.pi * i - 1.0 for i in range(len(names))])
        assert reader.read(bytes(serialize_message(msg))) == (stamp, list(msg.position), list(msg.velocity))


def test_a_superset_of_joints_in_another_order_is_read_by_name() -> None:
    reader = wire.JointStateReader(["joint1", "joint2"])
    msg = state(["extra", "joint2", "joint1"], 3_000_000_000)
    raw = bytes(serialize_message(msg))
    reader.learn(raw)
    assert reader.read(raw) == (3_000_000_000, [msg.position[2], msg.position[1]], [msg.velocity[2], msg.velocity[1]])


def test_anything_else_is_left_to_the_checking_path() -> None:
    names = ["joint1", "joint2"]
    reader = wire.JointStateReader(names)
    good = state(names, 2_000_000_000)
    reader.learn(bytes(serialize_message(good)))
    others = {
        "other names": state(["joint1", "joint3"], 2_000_000_000),
        "names reordered": state(["joint2", "joint1"], 2_000_000_000),
        "another frame": state(names, 2_000_000_000, frame="x"),
        "no efforts": state(names, 2_000_000_000, effort=False),
    }
    short = state(names, 2_000_000_000)
    short.velocity = array("d", [1.0])
    others["a short velocity"] = short
    for value in (math.nan, math.inf, -math.inf):
        bad = state(names, 2_000_000_000)
        bad.velocity = array("d", [0.0, value])
        others[f"velocity {value}"] = bad
    for what, msg in others.items():
        assert reader.read(bytes(serialize_message(msg))) is None, what
    assert reader.read(b"") is None
    assert reader.read(bytes(serialize_message(good))[:-8]) is None
    assert reader.read(bytes(serialize_message(good))) is not None  # the layout is still known
    # the layout of a message without velocities is never learned for a state
    reader.learn(bytes(serialize_message(state(["joint1"], 0))))
    assert reader.read(bytes(serialize_message(good))) is None


def test_a_command_reader_takes_the_efforts() -> None:
    names = ["shoulder", "elbow"]
    writer = wire.JointStateWriter(names, (0, 0, 2))
    raw = writer.pack(4_000_000_000, (), (), [1.25, -3.5])
    assert deserialize_message(raw, JointState).effort.tolist() == [1.25, -3.5]
    reader = wire.JointStateReader(names, ("effort",))
    reader.learn(raw)
    assert reader.read(raw) == (4_000_000_000, [1.25, -3.5])
    assert reader.read(writer.pack(1, (), (), [math.nan, 0.0])) is None


@pytest.mark.parametrize("width", [1, 2, 7])
def test_float64_multi_array_bytes_both_ways(width: int) -> None:
    values = [0.5 * i - 1.0 for i in range(width)]
    raw = wire.Float64ArrayWriter(width).pack(values)
    same_as_rclpy(raw, forward_command(values))
    reader = wire.Float64ArrayReader(width)
    assert reader.read(raw) is None
    reader.learn(raw)
    assert reader.read(raw) == values
    assert reader.read(wire.Float64ArrayWriter(width).pack([math.nan] * width)) is None
    plain = Float64MultiArray(data=array("d", values))  # no layout at all: learned as well
    reader.learn(bytes(serialize_message(plain)))
    assert reader.read(bytes(serialize_message(plain))) == values
    assert reader.read(raw) is None
    # the padding before the values is not compared: a serializer may leave it unset
    unset = bytearray(serialize_message(plain))
    unset[16:20] = b"\xab" * 4  # count at 12..16, the values 8-aligned from the header's end at 20
    assert bytes(unset) != bytes(serialize_message(plain)) and reader.read(bytes(unset)) == values
    unset[12] ^= 1  # the count itself is
    assert reader.read(bytes(unset)) is None


def test_clock_bytes() -> None:
    msg = Clock()
    set_stamp(msg.clock, 1_734_000_000_123_456_789)
    same_as_rclpy(wire.clock_bytes(1_734_000_000_123_456_789), msg)
    assert wire.clock_ns(bytes(serialize_message(msg))) == 1_734_000_000_123_456_789


def test_the_states_the_simulator_built_before_equal_the_writers() -> None:
    import numpy as np

    names = ["joint1", "joint2"]
    q, dq, tau = np.array([0.25, -1.0]), np.array([2.0, 1e-9]), np.array([3.0, -4.0])
    msg = joint_state(1_500_000_000, names, q, dq, tau)
    same_as_rclpy(wire.JointStateWriter(names, (2, 2, 2)).pack(1_500_000_000, q.tolist(), dq.tolist(), tau.tolist()),
                  msg)

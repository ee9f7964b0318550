"""The per-sample converters: the 1 kHz fast path gives what the checking path gives, and every
bad message is still refused with its reason."""

from __future__ import annotations

import math

import numpy as np
import pytest
from sensor_msgs.msg import JointState

from etilc_msgs_py.convert import (
    NON_FINITE,
    WRONG_LENGTH,
    WRONG_NAMES,
    JointSelector,
    RejectedMessage,
    effort_command,
    joint_state,
    set_stamp,
    state_from_joint_state,
)

JOINTS = ["joint1", "joint2"]


def message(names: list[str], position: list[float], velocity: list[float],
            stamp_ns: int = 1_700_000_000_123_456_789) -> JointState:
    msg = JointState(name=names)
    msg.position, msg.velocity = position, velocity
    set_stamp(msg.header.stamp, stamp_ns)
    return msg


@pytest.mark.parametrize("names, position, velocity, q, dq", [
    (JOINTS, [0.1, -0.2], [0.3, 0.4], [0.1, -0.2], [0.3, 0.4]),
    (["joint2", "joint1"], [0.1, -0.2], [0.3, 0.4], [-0.2, 0.1], [0.4, 0.3]),  # another order
    (["base", "joint1", "joint2"], [9.0, 0.1, -0.2], [9.0, 0.3, 0.4], [0.1, -0.2], [0.3, 0.4]),  # more joints
    (JOINTS, [1e308, 1e308], [0.0, 0.0], [1e308, 1e308], [0.0, 0.0]),  # a sum that overflows, values finite
])
def test_the_fast_path_gives_the_checked_sample(names, position, velocity, q, dq) -> None:  # type: ignore[no-untyped-def]
    selector = JointSelector(JOINTS)
    msg = message(names, position, velocity)
    for _ in range(2):  # the second call takes the cached name order
        fast = selector.sample(msg)
        checked = state_from_joint_state(msg, JOINTS)
        assert fast.stamp_ns == checked.stamp_ns == 1_700_000_000_123_456_789
        assert fast.q.tolist() == checked.q.tolist() == q and fast.dq.tolist() == checked.dq.tolist() == dq
        assert fast.q.dtype == np.float64


@pytest.mark.parametrize("names, position, velocity, reason", [
    (JOINTS, [0.1, math.nan], [0.0, 0.0], NON_FINITE),
    (JOINTS, [0.1, 0.2], [math.inf, 0.0], NON_FINITE),
    (JOINTS, [math.inf, 0.2], [-math.inf, 0.0], NON_FINITE),  # +inf and -inf: their sum is NaN, not finite
    (JOINTS, [0.1], [0.0], WRONG_LENGTH),
    (JOINTS, [0.1, 0.2], [0.0], WRONG_LENGTH),
    (["joint1", "elbow"], [0.1, 0.2], [0.0, 0.0], WRONG_NAMES),
])
def test_bad_states_are_refused_on_the_fast_path_too(names, position, velocity, reason) -> None:  # type: ignore[no-untyped-def]
    selector = JointSelector(JOINTS)
    selector.sample(message(JOINTS, [0.0, 0.0], [0.0, 0.0]))  # the good names are cached
    with pytest.raises(RejectedMessage) as err:
        selector.sample(message(names, position, velocity))
    assert err.value.reason == reason


def test_outgoing_fields_are_float64_arrays_with_the_values() -> None:
    msg = joint_state(5, JOINTS, np.array([0.5, -0.5]), np.array([1.0, 2.0]), np.array([3.0, 4.0]))
    assert list(msg.position) == [0.5, -0.5] and list(msg.velocity) == [1.0, 2.0] and list(msg.effort) == [3.0, 4.0]
    assert msg.position.typecode == "d"
    cmd = effort_command(1_000_000_007, JOINTS, [1.5, -2.5])
    assert list(cmd.effort) == [1.5, -2.5] and (cmd.header.stamp.sec, cmd.header.stamp.nanosec) == (1, 7)

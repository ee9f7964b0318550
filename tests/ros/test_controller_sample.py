"""The controller's per-sample path, driven by hand in-process (no timing): what it checks on
each torque, and its clip equal to numpy's."""

from __future__ import annotations

import math
import time
from collections.abc import Iterator

import numpy as np
import pytest
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState

from etilc_msgs_py.convert import NON_FINITE, set_stamp
from etilc_ros.nodes.controller import ARMED, IDLE, RUNNING, ControllerNode
from tests.ros.probe import stack_node


@pytest.fixture
def controller(domain_id: int) -> Iterator[ControllerNode]:
    with stack_node(ControllerNode, domain_id) as node:
        yield node


def state(stamp_ns: int, q: list[float]) -> JointState:
    msg = JointState(name=["joint1", "joint2"], position=q, velocity=[0.0, 0.0])
    set_stamp(msg.header.stamp, stamp_ns)
    return msg


@pytest.mark.parametrize("bad", [[math.nan, 1.0], [1.0, math.nan], [1.0, math.inf], [-math.inf, 2.0]])
def test_a_non_finite_torque_in_any_joint_ends_the_iteration(controller: ControllerNode, bad: list[float]) -> None:
    controller.core.phase = ARMED
    controller.core.max_age_ns = math.inf  # by hand, no timing: a state is never too old (state.max_age_samples)
    t0 = time.time_ns()
    controller.on_joint_state(state(t0, [1.0, 0.8]))
    assert controller.core.phase == RUNNING
    controller.law.update = lambda *args: np.array(bad)  # type: ignore[method-assign]
    controller.on_joint_state(state(t0 + 1_000_000, [1.0, 0.8]))
    assert controller.core.phase == IDLE and controller.rejections.counts[NON_FINITE] == 1
    assert list(deserialize_message(controller.last_command, JointState).effort) == [0.0, 0.0]  # zero effort commanded


def test_the_float_clip_is_numpy_clip_twice(controller: ControllerNode) -> None:
    """The node's core clips each sample as `np.clip` twice (effort, then rate from the last
    command), counts a clip, and leaves the law's own torque unclipped for the metrics."""
    core = controller.core
    rng = np.random.default_rng(4)
    limit = core.effort_limit
    core.law.start_iteration(np.array([1.0, 0.8]), np.zeros(2))
    for _ in range(2000):
        last = rng.uniform(-1.2, 1.2, 2) * limit
        tau = rng.uniform(-1.5, 1.5, 2) * limit
        if rng.uniform() < 0.3:
            tau = np.clip(tau, last - 0.5 * core.rate_step, last + 0.5 * core.rate_step)  # often unclipped
        core.last_effort = last.tolist()
        core.law.update = lambda *args, tau=tau: tau  # type: ignore[method-assign]
        before = core.loop.clamped
        want = np.clip(np.clip(tau, -limit, limit), last - core.rate_step, last + core.rate_step)
        got = core.sample(1, np.array([1.0, 0.8]), np.zeros(2))
        assert got == want.tolist() and core.last_effort == got and core.tau == tau.tolist()
        assert core.loop.clamped - before == (0 if np.array_equal(want, tau) else 1)

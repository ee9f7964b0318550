"""Malformed and stale messages are rejected and counted; the loop keeps running."""

from __future__ import annotations

import math
import time
from collections.abc import Iterator

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import JointState

from etilc_msgs_py import names
from etilc_msgs_py.convert import effort_command, joint_state, stamp_to_ns
from etilc_msgs_py.qos import DIAGNOSTICS_QOS, LOOP_QOS
from tests.ros.conftest import Procs, node
from tests.ros.probe import TestNode

JOINTS = ["joint1", "joint2"]


class Probe(TestNode):
    """Reads the loop's topics and /diagnostics, publishes what the test sends."""

    def __init__(self, domain_id: int) -> None:
        super().__init__(domain_id, "probe")
        self.states: list[JointState] = []
        self.commands: list[JointState] = []
        self.diagnostics: dict[str, dict[str, str]] = {}
        self.node.create_subscription(JointState, names.JOINT_STATES, self.states.append, LOOP_QOS)
        self.node.create_subscription(JointState, names.EFFORT_COMMAND, self.commands.append, LOOP_QOS)
        self.node.create_subscription(DiagnosticArray, names.DIAGNOSTICS, self.on_diagnostics, DIAGNOSTICS_QOS)

    def on_diagnostics(self, msg: DiagnosticArray) -> None:
        for s in msg.status:
            self.diagnostics[s.name] = {kv.key: kv.value for kv in s.values}


@pytest.fixture
def probe(domain_id: int) -> Iterator[Probe]:
    p = Probe(domain_id)
    try:
        yield p
    finally:
        p.close()


def counts(probe: Probe, node_name: str) -> dict[str, int]:
    return {k: int(v) for k, v in probe.diagnostics.get(node_name, {}).items() if k.startswith("rejected.") and int(v)}


def test_simulator_rejects_bad_commands(procs: Procs, probe: Probe) -> None:
    procs.start(*node("sim", "-p", "etilc_sim:mode:=lockstep"))
    pub = probe.node.create_publisher(JointState, names.EFFORT_COMMAND, LOOP_QOS)
    assert probe.spin_until(lambda: bool(probe.states) and pub.get_subscription_count() > 0)
    held = stamp_to_ns(probe.states[-1].header.stamp)

    bad = [
        effort_command(held, ["joint1", "elbow"], [0.0, 0.0]),  # wrong names
        effort_command(held, JOINTS, [0.0]),  # wrong length
        effort_command(held, JOINTS, [math.nan, 0.0]),  # NaN
        effort_command(held - 1_000_000, JOINTS, [0.0, 0.0]),  # an old state's stamp
        effort_command(held + 5_000_000, JOINTS, [0.0, 0.0]),  # a state not yet published
    ]
    bad[1].effort = [0.0]
    # one at a time: the loop's subscriptions hold the newest sample only (LOOP_SUBSCRIPTION_QOS)
    for n, msg in enumerate(bad, 1):
        pub.publish(msg)
        assert probe.spin_until(lambda n=n: sum(counts(probe, names.SIM_NODE).values()) == n), probe.diagnostics
    expected = {"rejected.wrong_joint_names": 1, "rejected.wrong_length": 1, "rejected.non_finite": 1,
                "rejected.stale_stamp": 1, "rejected.unexpected": 1}
    assert counts(probe, names.SIM_NODE) == expected, probe.diagnostics
    stamps = {stamp_to_ns(s.header.stamp) for s in probe.states}
    assert stamps == {held}  # nothing moved the arm

    # The loop still runs: a good command answering the held state advances one sample.
    pub.publish(effort_command(held, JOINTS, [0.1, -0.1]))
    assert probe.spin_until(lambda: stamp_to_ns(probe.states[-1].header.stamp) == held + 1_000_000)
    assert list(probe.states[-1].effort) == [0.1, -0.1]


# The controller under test answers states up to 0.2 s old (state.max_age_samples = 200 at 1 kHz):
# a probe's publish beside a host that steals the CPU can take milliseconds.
MAX_AGE = ("-p", "state.max_age_samples:=200")


def test_controller_rejects_bad_states(procs: Procs, probe: Probe) -> None:
    """Each bad state is counted by its kind and answered by nothing; a repeated state gets the
    same answer again; a state older than the last is stale; a state newer than the last but
    older than state.max_age_samples is not answered and counts as expired."""
    procs.start(*node("controller", *MAX_AGE))
    pub = probe.node.create_publisher(JointState, names.JOINT_STATES, LOOP_QOS)
    assert probe.call(names.CONTROLLER_START).success
    assert probe.spin_until(lambda: pub.get_subscription_count() > 0)
    t0 = time.time_ns()  # near the controller's clock (state.max_stamp_skew_s)
    q, dq = [1.05, 0.85], [0.01, 0.02]
    wrong_names = joint_state(t0, ["joint2", "joint3"], q, dq)
    wrong_length = joint_state(t0, JOINTS, q, dq)
    wrong_length.velocity = [0.0]
    not_finite = joint_state(t0, JOINTS, [math.inf, 0.8], dq)
    # one at a time: the loop's subscriptions hold the newest sample only (LOOP_SUBSCRIPTION_QOS)
    for n, msg in enumerate((wrong_names, wrong_length, not_finite), 1):
        pub.publish(msg)
        assert probe.spin_until(lambda n=n: sum(counts(probe, names.CONTROLLER_NODE).values()) == n), probe.diagnostics
    t0 = time.time_ns()  # the good states: fresh
    pub.publish(joint_state(t0, JOINTS, q, dq))  # sample 0 of the iteration
    assert probe.spin_until(lambda: len(probe.commands) == 1)
    assert stamp_to_ns(probe.commands[0].header.stamp) == t0
    assert all(math.isfinite(v) for v in probe.commands[0].effort)
    pub.publish(joint_state(t0, JOINTS, q, dq))  # the same sample again: answered again, the same
    assert probe.spin_until(lambda: len(probe.commands) == 2)
    assert probe.commands[1].effort == probe.commands[0].effort
    assert stamp_to_ns(probe.commands[1].header.stamp) == t0
    t1 = max(time.time_ns(), t0 + 1_000_000)  # a later sample
    pub.publish(joint_state(t1, JOINTS, q, dq))
    assert probe.spin_until(lambda: len(probe.commands) == 3)
    assert stamp_to_ns(probe.commands[2].header.stamp) == t1
    pub.publish(joint_state(t0, JOINTS, q, dq))  # an older sample: stale
    expected = {"rejected.wrong_joint_names": 1, "rejected.wrong_length": 1, "rejected.non_finite": 1,
                "rejected.stale_stamp": 1}
    assert probe.spin_until(lambda: counts(probe, names.CONTROLLER_NODE) == expected), probe.diagnostics
    time.sleep(max(0.0, 0.5 - (time.time_ns() - t1) * 1e-9))
    # newer than the last, but 0.4 s old: expired (older than 0.2 s, within state.max_stamp_skew_s of 1 s)
    pub.publish(joint_state(time.time_ns() - 400_000_000, JOINTS, q, dq))
    assert probe.spin_until(lambda: probe.diagnostics[names.CONTROLLER_NODE].get("expired") == "1"), probe.diagnostics
    t2 = time.time_ns()
    pub.publish(joint_state(t2, JOINTS, q, dq))  # a fresh one is answered
    assert probe.spin_until(lambda: len(probe.commands) == 4)
    assert len(probe.commands) == 4 and stamp_to_ns(probe.commands[3].header.stamp) == t2  # the expired one: none
    assert counts(probe, names.CONTROLLER_NODE) == expected  # expired is not a rejection


def test_unstamped_controller_answers_a_repeated_state_again(procs: Procs, probe: Probe) -> None:
    """ros2_control form (Float64MultiArray): a repeated state gets the same command again."""
    from std_msgs.msg import Float64MultiArray

    procs.start(*node("controller", *MAX_AGE, "-p", "command.stamped:=false",
                      "-p", f"command.topic:={names.FORWARD_COMMAND}"))
    received: list[Float64MultiArray] = []
    probe.node.create_subscription(Float64MultiArray, names.FORWARD_COMMAND, received.append, LOOP_QOS)
    pub = probe.node.create_publisher(JointState, names.JOINT_STATES, LOOP_QOS)
    assert probe.call(names.CONTROLLER_START).success
    assert probe.spin_until(lambda: pub.get_subscription_count() > 0)
    state = joint_state(time.time_ns(), JOINTS, [1.05, 0.85], [0.01, 0.02])
    pub.publish(state)
    assert probe.spin_until(lambda: len(received) == 1)
    pub.publish(state)
    assert probe.spin_until(lambda: len(received) == 2)
    assert list(received[1].data) == list(received[0].data) and len(received[0].data) == 2
    assert all(math.isfinite(v) for v in received[0].data)

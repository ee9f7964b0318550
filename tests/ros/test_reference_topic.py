"""`/etilc/reference`: the trial manager publishes the motion in use once, transient local, so a
subscriber that comes later (`ros2 topic echo`, the recorder) still gets it."""

from __future__ import annotations

import time

import numpy as np
from trajectory_msgs.msg import JointTrajectory

from etilc_msgs_py import names
from etilc_msgs_py.convert import trajectory_arrays
from etilc_msgs_py.qos import REFERENCE_QOS
from etilc_ros.config import load_config
from etilc_ros.laws.reference_points import reference_points
from tests.ros.conftest import REPO, Procs, node
from tests.ros.probe import TestNode


def test_a_late_subscriber_gets_the_motion_in_use(procs: Procs, domain_id: int) -> None:
    manager = procs.start(*node("trial_manager"))
    probe = TestNode(domain_id, "reference_probe")
    try:
        # the trial manager is up and has published before anyone subscribed
        assert probe.spin_until(lambda: names.TRIAL_MANAGER_NODE in probe.node.get_node_names(), timeout=30.0)
        assert probe.spin_until(lambda: probe.node.count_publishers(names.REFERENCE) == 1, timeout=15.0)
        time.sleep(1.0)
        got: list[JointTrajectory] = []
        probe.node.create_subscription(JointTrajectory, names.REFERENCE, got.append, REFERENCE_QOS)
        assert probe.spin_until(lambda: bool(got), timeout=15.0), "no /etilc/reference for a late subscriber"
        probe.spin_until(lambda: len(got) > 1, timeout=1.0)
        assert len(got) == 1  # published once
        msg = got[0]
    finally:
        probe.close()
    assert manager.poll() is None
    shared = load_config([REPO / "config" / "paper.yaml"]).shared
    assert list(msg.joint_names) == ["joint1", "joint2"]
    published = reference_points(shared.reference, shared.grid)
    assert not published.knots and published.t.size == 501
    points = trajectory_arrays(msg, shared.joint_names)
    np.testing.assert_allclose(points.t, np.arange(501) * 0.01, rtol=0, atol=1e-9)  # every 10 ms and T
    q, dq, ddq = shared.reference.sample(np.arange(0, 5001, 10) * shared.grid.dt_s)  # at j dt, j = 0, 10, .., N
    assert (points.q == q).all() and (points.dq == dq).all() and (points.ddq == ddq).all()  # the reference's
    np.testing.assert_allclose(points.q, shared.reference.sample(points.t)[0], rtol=0, atol=1e-8)  # at time_from_start
    assert msg.header.stamp.sec == 0 and msg.header.stamp.nanosec == 0

"""The motion as points (`/etilc/reference`): the knots of a file's motion or the samples of the
cosine, as a JointTrajectory and back, and q_d between the points."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from etilc_msgs_py.convert import RejectedMessage, joint_trajectory, trajectory_arrays
from etilc_ros.config import load_config
from etilc_ros.laws.errors import LawError
from etilc_ros.laws.reference_points import REFERENCE_SAMPLE_S, ReferencePoints, reference_points

REPO = Path(__file__).resolve().parents[1]


class SplineMotion:
    """A motion through knots as a file gives it (what `reference.file` builds): a C2 cubic
    spline, with `knots` -> (t, q)."""

    def __init__(self, t: np.ndarray, q: np.ndarray) -> None:
        self.knots = (t, q)
        self.spline = CubicSpline(t, q, bc_type="clamped")

    def sample(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return self.spline(times), self.spline(times, 1), self.spline(times, 2)


def test_the_cosine_is_published_every_10_ms_and_at_t() -> None:
    shared = load_config([REPO / "config" / "paper.yaml"]).shared
    points = reference_points(shared.reference, shared.grid)
    assert not points.knots
    assert REFERENCE_SAMPLE_S == 0.01 and points.t.size == 501
    np.testing.assert_allclose(points.t, np.arange(501) * 0.01, rtol=0, atol=1e-12)
    q, dq, ddq = shared.reference.sample(points.t)
    assert (points.q == q).all() and (points.dq == dq).all() and (points.ddq == ddq).all()
    # between the points, q_d back from them: the quintic through q_d, dq_d, ddq_d
    times = shared.grid.times()
    want, got = shared.reference.sample(times), points.sample(times)
    for w, g, tol in zip(want, got, (1e-12, 1e-9, 1e-6)):
        np.testing.assert_allclose(g, w, rtol=0, atol=tol)


def test_a_grid_whose_period_is_not_a_whole_number_of_steps_ends_at_t() -> None:
    from etilc_ros.laws.base import TrialGrid

    shared = load_config([REPO / "config" / "paper.yaml"]).shared
    points = reference_points(shared.reference, TrialGrid(period_s=1.005, dt_s=0.001))
    assert points.t[-1] == pytest.approx(1.005) and points.t[-2] == pytest.approx(1.0) and points.t.size == 102


def test_a_motion_with_knots_is_published_at_its_knots_and_drawn_back_exactly() -> None:
    t = np.array([0.0, 0.7, 1.5, 2.6, 4.0])
    q = np.array([[0.0, 0.3], [0.4, -0.2], [0.9, 0.1], [0.2, 0.5], [0.0, 0.3]])
    motion = SplineMotion(t, q)
    shared = load_config([REPO / "config" / "paper.yaml"]).shared
    points = reference_points(motion, shared.grid)
    assert points.knots and (points.t == t).all()
    np.testing.assert_allclose(points.q, q, rtol=0, atol=1e-15)  # the file's points
    times = np.linspace(0.0, 4.0, 4001)
    for w, g in zip(motion.sample(times), points.sample(times)):  # a cubic between knots: the quintic is it
        np.testing.assert_allclose(g, w, rtol=0, atol=1e-10)


def test_points_that_cannot_be_drawn_are_refused() -> None:
    with pytest.raises(LawError, match="strictly increasing"):
        ReferencePoints(np.array([0.0, 1.0, 1.0]), np.zeros((3, 2)), None, None)
    with pytest.raises(LawError, match="dq has shape"):
        ReferencePoints(np.array([0.0, 1.0]), np.zeros((2, 2)), np.zeros((3, 2)), None)


def test_a_trajectory_without_velocities_is_drawn_through_its_positions() -> None:
    points = ReferencePoints(np.array([0.0, 1.0, 2.0]), np.array([[0.0], [1.0], [0.0]]), None, None)
    q, dq, _ = points.sample(np.array([0.5, 1.5]))
    np.testing.assert_allclose(q[:, 0], [0.5, 0.5])
    np.testing.assert_allclose(dq[:, 0], [1.0, -1.0])


def test_the_joint_trajectory_round_trip_goes_by_joint_name() -> None:
    t = np.array([0.0, 0.25, 1.000000001])
    q = np.array([[0.1, 0.2], [0.3, 0.4], [0.5, 0.6]])
    dq, ddq = q * 10.0, q * 100.0
    msg = joint_trajectory(["joint1", "joint2"], t, q, dq, ddq)
    assert list(msg.joint_names) == ["joint1", "joint2"]
    assert [(p.time_from_start.sec, p.time_from_start.nanosec) for p in msg.points] == [(0, 0), (0, 250000000), (1, 1)]
    assert list(msg.points[1].positions) == [0.3, 0.4] and list(msg.points[2].accelerations) == [50.0, 60.0]
    back = trajectory_arrays(msg, ["joint2", "joint1"])  # another order: by name
    np.testing.assert_allclose(back.t, t, rtol=0, atol=1e-12)
    assert (back.q == q[:, ::-1]).all() and (back.dq == dq[:, ::-1]).all() and (back.ddq == ddq[:, ::-1]).all()
    plain = trajectory_arrays(joint_trajectory(["joint1", "joint2", "gripper"], t, np.hstack([q, q[:, :1]])),
                              ["joint1", "joint2"])
    assert (plain.q == q).all() and plain.dq is None and plain.ddq is None  # more joints: ours picked
    with pytest.raises(RejectedMessage, match=r"joints \['joint3'\] are missing"):
        trajectory_arrays(msg, ["joint1", "joint3"])
    msg.points[1].positions = [float("nan"), 0.0]
    with pytest.raises(RejectedMessage, match="point 1 positions is not finite"):
        trajectory_arrays(msg, ["joint1", "joint2"])

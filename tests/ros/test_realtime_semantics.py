"""Realtime mode through the simulator node: a run in which no command is late integrates
exactly what lockstep does.

The node's hold (`etilc_ros.control.hold.ArmHold`, tested without ROS in tests/test_hold.py)
ticks by hand here (no timing noise); the node resets the arm from its parameters and takes the
commands (refusals counted on its diagnostics), which come from the offline law, answering each
published state before the next tick.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest
from rclpy.parameter import Parameter

from etilc_msgs_py.convert import STALE
from etilc_ros.config import load_config, make_law
from etilc_ros.experiment import OfflineExperiment
from etilc_ros.metrics import IterationMetrics
from etilc_ros.nodes.sim import SimNode
from etilc_sim.simulation import ArmSimulation
from tests.ros.conftest import REPO
from tests.ros.probe import stack_node
from tests.test_hold import run_iteration

DT_NS = 1_000_000


@pytest.fixture
def sim(domain_id: int) -> Iterator[SimNode]:
    with stack_node(SimNode, domain_id) as node:
        yield node


def ticks_from(sim: SimNode) -> int:
    """Where the test's ticks start: its own clock, a minute ahead of the wall clock, so that a
    command sent before the next tick is also within one sample of its state's stamp (the arm's
    deadline, taken on the wall clock) however slowly the test itself runs."""
    return sim.get_clock().now().nanoseconds + 60 * 10**9


def reset(sim: SimNode, k: int) -> None:
    sim.set_parameters([Parameter("reset.seed", value=0), Parameter("reset.iteration", value=k)])
    response = sim.on_reset(None, type("R", (), {"success": False, "message": ""})())  # type: ignore[arg-type]
    assert response.success


def test_on_time_realtime_equals_lockstep(sim: SimNode) -> None:
    config = load_config([REPO / "config" / "paper.yaml"])
    offline = OfflineExperiment(config, seed=0)
    expected = [offline.run_iteration().j for _ in range(2)]
    law = make_law(config.controller, config.shared)
    metrics = IterationMetrics(config.shared.reference, config.shared.t_eps_s)
    now = ticks_from(sim)
    for k in range(2):
        reset(sim, k)
        now = run_iteration(sim.hold, sim.accept, law, metrics, now, late_at=set())
        law.end_iteration()
        stats = sim.hold.stats
        assert stats.ticks == sim.hold.n_ticks and stats.late == 0 and stats.stale == 0
        assert stats.answered == sim.hold.n_ticks == len(stats.latencies_s) and stats.unanswered == 0
        assert sim.rejections.total == 0
        assert metrics.j_k == expected[k]  # bit for bit


def test_a_late_command_is_counted_and_the_previous_one_held(sim: SimNode) -> None:
    config = load_config([REPO / "config" / "paper.yaml"])
    law = make_law(config.controller, config.shared)
    metrics = IterationMetrics(config.shared.reference, config.shared.t_eps_s)
    reset(sim, 0)
    run_iteration(sim.hold, sim.accept, law, metrics, ticks_from(sim), late_at={100})
    assert sim.hold.stats.late == 1 and sim.hold.stats.held == 1 and sim.hold.stats.stale == 1
    assert dict(sim.rejections.counts) == {STALE: 1}  # the node counts the hold's refusal
    assert np.array_equal(sim.hold.applied, sim.hold.held_effort)  # step 100 used the command of sample 99
    # the late answer still has its latency; the state published at the late tick has none yet
    t0 = sim.hold.origin_ns
    assert sim.hold.published.latency_of(t0 + 100 * DT_NS) is not None
    assert sim.hold.published.latency_of(t0 + 101 * DT_NS) is None


def test_held_samples_are_ticks_and_late_never_exceeds_ticks(sim: SimNode) -> None:
    """A first command that arrives after the next tick: the sample the arm was still held at is
    late and one of the trial's ticks; a stall of 3 periods adds 3 late ticks; at T, ticks = N."""
    zero = np.zeros(2)
    reset(sim, 0)
    now = ticks_from(sim) + DT_NS
    sim.hold.tick(now)  # the held initial state: sample 0
    t0 = sim.hold.stamp_ns
    now += DT_NS
    sim.hold.tick(now)  # held again: sample 1 is published before sample 0 is answered
    sim.accept(t0, zero)
    for j in range(1, 2 * sim.hold.n_ticks):
        if j == 1000:
            now += 3 * DT_NS  # a stall: the next tick makes four steps, the last three late
        sim.accept(sim.hold.stamp_ns, zero)
        now += DT_NS
        sim.hold.tick(now)
        assert sim.hold.stats.late <= sim.hold.stats.ticks
        if sim.hold.phase == "held":
            break
    stats = sim.hold.stats
    assert sim.hold.trials == 1 and sim.hold.origin_ns == t0
    assert stats.ticks == sim.hold.n_ticks and stats.late == 1 + 3  # the held sample, the stall's three extra
    assert stats.unanswered == 0 and stats.answered == sim.hold.n_ticks - 3  # three states never published
    assert len(stats.latencies_s) == stats.answered


def test_a_newer_command_for_the_same_state_is_the_one_integrated(sim: SimNode) -> None:
    """The step integrated when the first command came is undone when a second one answers the
    same state before the tick: the state published is the second command's."""
    reset(sim, 0)
    now = ticks_from(sim) + DT_NS
    sim.hold.tick(now)
    sim.accept(sim.hold.stamp_ns, np.zeros(2))  # releases the trial at the next tick
    now += DT_NS
    sim.hold.tick(now)
    x0 = sim.hold.sim.x.copy()
    first, second = np.array([5.0, -3.0]), np.array([-2.0, 1.0])
    sim.accept(sim.hold.stamp_ns, first)
    assert not np.array_equal(sim.hold.sim.x, x0)  # integrated at once
    sim.accept(sim.hold.stamp_ns, second)
    now += DT_NS
    sim.hold.tick(now)
    assert sim.hold.applied is second and sim.hold.stats.late == 0
    arm = ArmSimulation(sim.config.arm, sim.config.integrator, sim.config.disturbance)  # the step by hand
    arm.reset(x0[:2], x0[2:])
    arm.tick = 1
    arm.step(second)
    assert np.array_equal(sim.hold.sim.x, arm.x)


def test_a_command_after_its_deadline_but_before_the_step_is_late_and_still_applied(
    sim: SimNode, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Late is the controller's notion (more than one sample after the state's stamp): with the
    wall clock 10 s ahead of the ticks' every command is late, yet each came before its step, so
    none held the previous one and the arm integrated exactly what lockstep does."""
    import time

    config = load_config([REPO / "config" / "paper.yaml"])
    expected = OfflineExperiment(config, seed=0).run_iteration().j
    law = make_law(config.controller, config.shared)
    metrics = IterationMetrics(config.shared.reference, config.shared.t_eps_s)
    reset(sim, 0)
    start = ticks_from(sim)
    wall = time.time_ns
    monkeypatch.setattr(sim.hold, "wall_ns", lambda: wall() + 70 * 10**9)  # 10 s past the ticks' clock
    run_iteration(sim.hold, sim.accept, law, metrics, start, late_at=set())
    stats = sim.hold.stats
    assert stats.ticks == sim.hold.n_ticks and stats.late == sim.hold.n_ticks and stats.held == 0
    assert metrics.j_k == expected  # bit for bit

"""Realtime mode: a run in which no command is late integrates exactly what lockstep does.

The simulator node's wall-clock tick is driven by hand here (no timing noise), and the
commands come from the offline law, answering each published state before the next tick.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest
from rclpy.parameter import Parameter

from etilc_ros.config import load_config, make_law
from etilc_ros.experiment import OfflineExperiment
from etilc_ros.metrics import IterationMetrics
from etilc_ros.nodes.sim import SimNode
from etilc_sim.simulation import ArmSimulation
from tests.ros.conftest import REPO
from tests.ros.probe import stack_node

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


def run_iteration(sim: SimNode, law, metrics: IterationMetrics, now_ns: int, late_at: set[int]) -> int:  # type: ignore[no-untyped-def]
    """Answer every published state before the next tick, except the samples in `late_at`."""
    n = sim.n_ticks
    now_ns += DT_NS
    sim.tick(now_ns)  # publishes the held initial state
    t0 = sim.stamp_ns
    law.start_iteration(sim.sim.q.copy(), sim.sim.dq.copy())
    metrics.reset()
    for j in range(n + 1):
        assert sim.stamp_ns == t0 + j * DT_NS
        q, dq = sim.sim.q.copy(), sim.sim.dq.copy()
        tau = law.update(j * 1e-3, 1e-3, q, dq)
        metrics.observe(j * 1e-3, q, tau)
        if j == n:
            break
        if j in late_at:
            now_ns += DT_NS
            sim.tick(now_ns)  # the tick comes first: this sample is late, the old command is held
            sim.accept(t0 + j * DT_NS, tau)  # ... and the command then arrives for an old state
        else:
            sim.accept(t0 + j * DT_NS, tau)
            now_ns += DT_NS
            sim.tick(now_ns)
        if j in late_at:
            break
    return now_ns


def test_on_time_realtime_equals_lockstep(sim: SimNode) -> None:
    config = load_config([REPO / "config" / "paper.yaml"])
    offline = OfflineExperiment(config, seed=0)
    expected = [offline.run_iteration().j for _ in range(2)]
    law = make_law(config.controller, config.shared)
    metrics = IterationMetrics(config.shared.reference, config.shared.t_eps_s)
    now = ticks_from(sim)
    for k in range(2):
        reset(sim, k)
        now = run_iteration(sim, law, metrics, now, late_at=set())
        law.end_iteration()
        assert sim.stats.ticks == sim.n_ticks and sim.stats.late == 0 and sim.stats.stale == 0
        assert sim.stats.answered == sim.n_ticks == len(sim.stats.latencies_s) and sim.stats.unanswered == 0
        assert metrics.j_k == expected[k]  # bit for bit


def test_a_late_command_is_counted_and_the_previous_one_held(sim: SimNode) -> None:
    config = load_config([REPO / "config" / "paper.yaml"])
    law = make_law(config.controller, config.shared)
    metrics = IterationMetrics(config.shared.reference, config.shared.t_eps_s)
    reset(sim, 0)
    run_iteration(sim, law, metrics, ticks_from(sim), late_at={100})
    assert sim.stats.late == 1 and sim.stats.held == 1 and sim.stats.stale == 1
    assert np.array_equal(sim.applied, sim.held_effort)  # step 100 used the command of sample 99
    # the late answer still has its latency; the state published at the late tick has none yet
    t0 = sim.origin_ns
    assert sim.published.latency_of(t0 + 100 * DT_NS) is not None
    assert sim.published.latency_of(t0 + 101 * DT_NS) is None


def test_held_samples_are_ticks_and_late_never_exceeds_ticks(sim: SimNode) -> None:
    """A first command that arrives after the next tick: the sample the arm was still held at is
    late and one of the trial's ticks; a stall of 3 periods adds 3 late ticks; at T, ticks = N."""
    zero = np.zeros(2)
    reset(sim, 0)
    now = ticks_from(sim) + DT_NS
    sim.tick(now)  # the held initial state: sample 0
    t0 = sim.stamp_ns
    now += DT_NS
    sim.tick(now)  # held again: sample 1 is published before sample 0 is answered
    sim.accept(t0, zero)
    for j in range(1, 2 * sim.n_ticks):
        if j == 1000:
            now += 3 * DT_NS  # a stall: the next tick makes four steps, the last three late
        sim.accept(sim.stamp_ns, zero)
        now += DT_NS
        sim.tick(now)
        assert sim.stats.late <= sim.stats.ticks
        if sim.phase == "held":
            break
    stats = sim.stats
    assert sim.trials == 1 and sim.origin_ns == t0
    assert stats.ticks == sim.n_ticks and stats.late == 1 + 3  # the held sample, the stall's three extra
    assert stats.unanswered == 0 and stats.answered == sim.n_ticks - 3  # three states never published
    assert len(stats.latencies_s) == stats.answered


def test_a_newer_command_for_the_same_state_is_the_one_integrated(sim: SimNode) -> None:
    """The step integrated when the first command came is undone when a second one answers the
    same state before the tick: the state published is the second command's."""
    reset(sim, 0)
    now = ticks_from(sim) + DT_NS
    sim.tick(now)
    sim.accept(sim.stamp_ns, np.zeros(2))  # releases the trial at the next tick
    now += DT_NS
    sim.tick(now)
    x0 = sim.sim.x.copy()
    first, second = np.array([5.0, -3.0]), np.array([-2.0, 1.0])
    sim.accept(sim.stamp_ns, first)
    assert not np.array_equal(sim.sim.x, x0)  # integrated at once
    sim.accept(sim.stamp_ns, second)
    now += DT_NS
    sim.tick(now)
    assert sim.applied is second and sim.stats.late == 0
    arm = ArmSimulation(sim.config.arm, sim.config.integrator, sim.config.disturbance)  # the step by hand
    arm.reset(x0[:2], x0[2:])
    arm.tick = 1
    arm.step(second)
    assert np.array_equal(sim.sim.x, arm.x)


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
    monkeypatch.setattr(time, "time_ns", lambda: wall() + 70 * 10**9)  # 10 s past the ticks' clock
    run_iteration(sim, law, metrics, start, late_at=set())
    assert sim.stats.ticks == sim.n_ticks and sim.stats.late == sim.n_ticks and sim.stats.held == 0
    assert metrics.j_k == expected  # bit for bit

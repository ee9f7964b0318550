"""The simulated arm's command hold without ROS (etilc_ros/control/hold.py): which command each
step holds, realtime and lockstep, on time or late; when a trial is released and held again;
which commands are refused and how they are counted; the lockstep republish timeout.

The ticks and the clocks are driven by hand (no timing noise); the commands come from the
offline law. `run_iteration` also drives the simulator node in tests/ros/test_realtime_semantics.py.
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable

import numpy as np
import pytest

from etilc_msgs_py.convert import BEYOND_LIMITS, STALE, UNEXPECTED, RejectedMessage
from etilc_ros.config import ExperimentConfig, load_config, make_law
from etilc_ros.control.hold import (
    HELD,
    LOCKSTEP_START_NS,
    REPUBLISH_HELD_LINKED_S,
    REPUBLISH_MAX_S,
    REPUBLISH_MIN_S,
    RUNNING,
    ArmHold,
)
from etilc_ros.experiment import OfflineExperiment
from etilc_ros.metrics import IterationMetrics
from etilc_sim.simulation import ArmSimulation

REPO = Path(__file__).resolve().parents[1]
SHORT = {"/**": {"trial.period_s": 0.2, "trial.t_eps_s": 0.1}}
DT_NS = 1_000_000
Accept = Callable[[int | None, np.ndarray], None]


class Clock:
    """A steady clock moved by hand (s)."""

    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


class Arm:
    """An `ArmHold` on the paper's arm, with what it published and handed over recorded."""

    def __init__(self, config: ExperimentConfig, *, lockstep: bool, start_ns: int = 0, linked: bool = False,
                 wall_ns: Callable[[], int] | None = None) -> None:
        self.config = config
        self.clock = Clock()
        self.states: list[tuple[int, list[float], list[float]]] = []  # (stamp, q, applied) of each publish
        self.reports: list[dict[str, object]] = []
        self.refused: list[str] = []  # the reason of each command refused
        sim = ArmSimulation(config.sim.arm, config.sim.integrator, config.sim.disturbance)
        sim.reset(*config.sim.initial_state.draw(0, 0))
        grid = config.shared.grid
        extra = {"wall_ns": wall_ns} if wall_ns is not None else {}
        self.hold = ArmHold(sim, n_ticks=grid.n_ticks, dt_s=grid.dt_s, effort_limit=config.shared.limits.effort_nm,
                            lockstep=lockstep, watchdog_timeout_s=config.sim.watchdog_timeout_s, start_ns=start_ns,
                            linked=linked, publish=self.publish, finished=self.reports.append, clock=self.clock,
                            **extra)

    def publish(self) -> None:
        hold = self.hold
        self.states.append((hold.stamp_ns, hold.sim.q.tolist(), hold.applied.tolist()))
        hold.note_published(self.clock())

    def accept(self, stamp_ns: int | None, effort: np.ndarray) -> None:
        """As the node does: a refused command is counted by its reason."""
        try:
            self.hold.accept(stamp_ns, effort)
        except RejectedMessage as err:
            self.refused.append(err.reason)

    def reset(self, k: int, seed: int = 0) -> None:
        cfg = self.config.sim
        q0, dq0 = cfg.initial_state.draw(seed, k)
        self.hold.reset(q0, dq0, cfg.disturbance.phases(seed, k))


def paper_config() -> ExperimentConfig:
    """The paper's trial (T = 5 s): the law's torques stay within the effort limits unclipped."""
    return load_config([REPO / "config" / "paper.yaml"])


def short_config(**values: object) -> ExperimentConfig:
    return load_config([REPO / "config" / "paper.yaml"], {"/**": {**SHORT["/**"], **values}})


def ticks_from_wall() -> int:
    """Where the hand-driven ticks start: a minute ahead of the wall clock, so that every
    command, sent before the next tick, is also within one sample of its state's stamp (the
    arm's notion of late, taken on the wall clock) however slowly the test itself runs."""
    import time

    return time.time_ns() + 60 * 10**9


def run_iteration(hold: ArmHold, accept: Accept, law, metrics: IterationMetrics, now_ns: int,  # type: ignore[no-untyped-def]
                  late_at: set[int]) -> int:
    """Realtime: answer every published state before the next tick, except the first sample in
    `late_at` (its tick comes first, then its command; the iteration stops there). Returns the
    time of the last tick."""
    n = hold.n_ticks
    now_ns += DT_NS
    hold.tick(now_ns)  # publishes the held initial state
    t0 = hold.stamp_ns
    law.start_iteration(hold.sim.q.copy(), hold.sim.dq.copy())
    metrics.reset()
    for j in range(n + 1):
        assert hold.stamp_ns == t0 + j * DT_NS
        q, dq = hold.sim.q.copy(), hold.sim.dq.copy()
        tau = law.update(j * 1e-3, 1e-3, q, dq)
        metrics.observe(j * 1e-3, q, tau)
        if j == n:
            break
        if j in late_at:
            now_ns += DT_NS
            hold.tick(now_ns)  # the tick comes first: this sample is late, the old command is held
            accept(t0 + j * DT_NS, tau)  # ... and the command then arrives for an old state
            break
        accept(t0 + j * DT_NS, tau)
        now_ns += DT_NS
        hold.tick(now_ns)
    return now_ns


def offline_j(config: ExperimentConfig, iterations: int) -> list[float]:
    offline = OfflineExperiment(config, seed=0)
    return [offline.run_iteration().j for _ in range(iterations)]


# -- realtime ----------------------------------------------------------------------------
def test_on_time_realtime_equals_the_offline_run() -> None:
    config = paper_config()
    arm = Arm(config, lockstep=False)
    law = make_law(config.controller, config.shared)
    metrics = IterationMetrics(config.shared.reference, config.shared.t_eps_s)
    now, expected = ticks_from_wall(), offline_j(config, 2)
    for k in range(2):
        arm.reset(k)
        now = run_iteration(arm.hold, arm.accept, law, metrics, now, late_at=set())
        law.end_iteration()
        stats = arm.hold.stats
        assert stats.ticks == arm.hold.n_ticks and stats.late == 0 and stats.stale == 0 and stats.held == 0
        assert stats.answered == arm.hold.n_ticks == len(stats.latencies_s) and stats.unanswered == 0
        assert metrics.j_k == expected[k]  # bit for bit
        assert arm.hold.phase == HELD and arm.hold.trials == k + 1 and arm.refused == []
        assert arm.reports[-1]["trial"] == k + 1 and arm.reports[-1]["ticks"] == arm.hold.n_ticks


def test_a_late_command_is_refused_as_stale_and_the_previous_one_held() -> None:
    config = paper_config()
    arm = Arm(config, lockstep=False)
    law = make_law(config.controller, config.shared)
    metrics = IterationMetrics(config.shared.reference, config.shared.t_eps_s)
    arm.reset(0)
    run_iteration(arm.hold, arm.accept, law, metrics, ticks_from_wall(), late_at={100})
    hold = arm.hold
    assert hold.stats.late == 1 and hold.stats.held == 1 and hold.stats.stale == 1 and hold.stats.stale_behind_max == 1
    assert arm.refused == [STALE]
    assert np.array_equal(hold.applied, hold.held_effort)  # step 100 used the command of sample 99
    assert arm.states[-1][2] == arm.states[-2][2]  # the state published at the late tick shows it applied
    # the late answer still has its latency; the state published at the late tick has none yet
    assert hold.published.latency_of(hold.origin_ns + 100 * DT_NS) is not None
    assert hold.published.latency_of(hold.origin_ns + 101 * DT_NS) is None


def test_held_samples_are_ticks_and_late_never_exceeds_ticks() -> None:
    """A first command that arrives after the next tick: the sample the arm was still held at is
    late and one of the trial's ticks; a stall of 3 periods adds 3 late ticks; at T, ticks = N."""
    arm = Arm(short_config(), lockstep=False)
    hold, zero = arm.hold, np.zeros(2)
    arm.reset(0)
    now = ticks_from_wall() + DT_NS
    hold.tick(now)  # the held initial state: sample 0
    t0 = hold.stamp_ns
    now += DT_NS
    hold.tick(now)  # held again: sample 1 is published before sample 0 is answered
    assert hold.phase == HELD and hold.stats.ticks == 0
    arm.accept(t0, zero)  # answers a state published since the reset: it fixes the trial's origin
    assert hold.release_origin_ns == t0
    for j in range(1, 2 * hold.n_ticks):
        if j == 100:
            now += 3 * DT_NS  # a stall: the next tick makes four steps, the last three late
        arm.accept(hold.stamp_ns, zero)
        now += DT_NS
        hold.tick(now)
        assert hold.stats.late <= hold.stats.ticks
        if hold.phase == HELD:
            break
    stats = hold.stats
    assert hold.trials == 1 and hold.origin_ns == t0 and arm.refused == []
    assert stats.ticks == hold.n_ticks and stats.late == 1 + 3  # the held sample, the stall's three extra
    assert stats.unanswered == 0 and stats.answered == hold.n_ticks - 3  # three states never published
    assert len(stats.latencies_s) == stats.answered
    assert arm.reports[-1]["late"] == 4 and arm.reports[-1]["sim_late_bins"] != ""


def test_a_newer_command_for_the_same_state_is_the_one_integrated() -> None:
    """The step integrated when the first command came is undone when a second one answers the
    same state before the tick: the state published is the second command's."""
    config = short_config()
    arm = Arm(config, lockstep=False)
    hold = arm.hold
    arm.reset(0)
    now = ticks_from_wall() + DT_NS
    hold.tick(now)
    arm.accept(hold.stamp_ns, np.zeros(2))  # releases the trial at the next tick
    now += DT_NS
    hold.tick(now)
    assert hold.phase == RUNNING
    x0 = hold.sim.x.copy()
    first, second = np.array([5.0, -3.0]), np.array([-2.0, 1.0])
    arm.accept(hold.stamp_ns, first)
    assert not np.array_equal(hold.sim.x, x0)  # integrated at once
    arm.accept(hold.stamp_ns, second)
    now += DT_NS
    hold.tick(now)
    assert hold.applied is second and hold.stats.late == 0
    by_hand = ArmSimulation(config.sim.arm, config.sim.integrator, config.sim.disturbance)
    by_hand.reset(x0[:2], x0[2:])
    by_hand.tick = 1
    by_hand.step(second)
    assert np.array_equal(hold.sim.x, by_hand.x)


def test_a_command_after_its_deadline_but_before_the_step_is_late_and_still_applied() -> None:
    """Late is the controller's notion (more than one sample after the state's stamp): with the
    wall clock 10 s ahead of the ticks' every command is late, yet each came before its step, so
    none held the previous one and the arm integrated exactly what lockstep does."""
    config = paper_config()
    start = ticks_from_wall()
    arm = Arm(config, lockstep=False, wall_ns=lambda: start + 10 * 10**9)
    law = make_law(config.controller, config.shared)
    metrics = IterationMetrics(config.shared.reference, config.shared.t_eps_s)
    arm.reset(0)
    run_iteration(arm.hold, arm.accept, law, metrics, start, late_at=set())
    stats = arm.hold.stats
    assert stats.ticks == arm.hold.n_ticks and stats.late == arm.hold.n_ticks and stats.held == 0
    assert metrics.j_k == offline_j(config, 1)[0]  # bit for bit


def test_the_watchdog_zeroes_the_effort_after_its_timeout() -> None:
    config = short_config()
    arm = Arm(config, lockstep=False)
    hold, push = arm.hold, np.array([3.0, -1.0])
    arm.reset(0)
    now = ticks_from_wall() + DT_NS
    hold.tick(now)
    arm.accept(hold.stamp_ns, push)
    now += DT_NS
    hold.tick(now)  # released
    arm.accept(hold.stamp_ns, push)
    now += DT_NS
    hold.tick(now)
    assert hold.applied is push and hold.stats.watchdog == 0
    arm.clock.now += config.sim.watchdog_timeout_s / 2  # no command, not yet the timeout: held
    now += DT_NS
    hold.tick(now)
    assert hold.applied.tolist() == push.tolist() and hold.stats.watchdog == 0 and hold.stats.held == 1
    arm.clock.now += config.sim.watchdog_timeout_s
    now += DT_NS
    hold.tick(now)
    assert hold.applied.tolist() == [0.0, 0.0] and hold.stats.watchdog == 1 and hold.stats.held == 2
    # a command integrated on arrival whose tick comes past the timeout: undone, zero integrated
    x_before, tick_before = hold.sim.x.copy(), hold.trial_tick()
    arm.accept(hold.stamp_ns, push)
    assert not np.array_equal(hold.sim.x, x_before)
    arm.clock.now += config.sim.watchdog_timeout_s * 1.5
    now += DT_NS
    hold.tick(now)
    by_hand = ArmSimulation(config.sim.arm, config.sim.integrator, config.sim.disturbance)
    by_hand.reset(x_before[:2], x_before[2:], config.sim.disturbance.phases(0, 0))
    by_hand.tick = tick_before
    by_hand.step(np.zeros(2))
    assert np.array_equal(hold.sim.x, by_hand.x) and hold.stats.watchdog == 2


def test_after_a_realtime_reset_only_a_state_published_since_releases_the_trial() -> None:
    """Held after T, then reset: a command answering the last state before the reset is stale
    (refused, no release); one answering a state of the next ticks releases the trial there."""
    arm = Arm(short_config(), lockstep=False)
    hold, zero = arm.hold, np.zeros(2)
    arm.reset(0)
    now = ticks_from_wall() + DT_NS
    hold.tick(now)
    while hold.trials == 0:
        arm.accept(hold.stamp_ns, zero)
        now += DT_NS
        hold.tick(now)
    now += DT_NS
    hold.tick(now)  # held at T: the state is published again
    before = hold.stamp_ns
    assert hold.refuse_reset() == ""
    arm.reset(1)
    assert hold.reset_stamp_ns == before + 1 and hold.phase == HELD
    arm.accept(before, zero)
    assert arm.refused == [STALE] and hold.release_origin_ns is None
    now += DT_NS
    hold.tick(now)  # the new initial state, held
    assert hold.phase == HELD and arm.states[-1][1] == arm.config.sim.initial_state.draw(0, 1)[0].tolist()
    arm.accept(hold.stamp_ns, zero)
    now += DT_NS
    hold.tick(now)
    assert hold.phase == RUNNING and hold.origin_ns == before + DT_NS and hold.stats.late == 0


# -- lockstep ----------------------------------------------------------------------------
def test_lockstep_steps_once_per_answer_and_equals_the_offline_run() -> None:
    config = paper_config()
    arm = Arm(config, lockstep=True)
    hold = arm.hold
    law = make_law(config.controller, config.shared)
    metrics = IterationMetrics(config.shared.reference, config.shared.t_eps_s)
    expected = offline_j(config, 2)
    for k in range(2):
        arm.reset(k)
        t0 = hold.stamp_ns
        assert arm.states[-1][0] == t0 == hold.reset_stamp_ns  # the reset publishes the new state
        law.start_iteration(hold.sim.q.copy(), hold.sim.dq.copy())
        metrics.reset()
        for j in range(hold.n_ticks + 1):
            assert hold.stamp_ns == t0 + j * DT_NS and len(arm.states) == k * (hold.n_ticks + 1) + 1 + j
            q, dq = hold.sim.q.copy(), hold.sim.dq.copy()
            tau = law.update(j * 1e-3, 1e-3, q, dq)
            metrics.observe(j * 1e-3, q, tau)
            if j == hold.n_ticks:
                break
            arm.accept(hold.stamp_ns, tau)
        law.end_iteration()
        assert metrics.j_k == expected[k]  # bit for bit
        assert hold.phase == HELD and hold.trials == k + 1 and hold.stats.ticks == hold.n_ticks
        assert hold.stats.late == 0 and arm.refused == []
    published = len(arm.states)
    arm.accept(hold.stamp_ns, np.zeros(2))  # held at T: kept, nothing steps until the next reset
    assert len(arm.states) == published and hold.phase == HELD
    assert hold.stamp_ns == LOCKSTEP_START_NS + 2 * (hold.n_ticks + 1) * DT_NS


def test_commands_beyond_the_limits_from_the_future_or_for_an_old_state_are_refused() -> None:
    config = short_config()
    arm = Arm(config, lockstep=True)
    hold = arm.hold
    arm.reset(0)
    t0 = hold.stamp_ns
    limit = config.shared.limits.effort_nm
    with pytest.raises(RejectedMessage, match=r"beyond limits.effort_nm") as beyond:
        hold.accept(t0, np.array([limit[0] * 1.01, 0.0]))
    with pytest.raises(RejectedMessage, match=f"stamp {t0 + 1} is in the future") as future:
        hold.accept(t0 + 1, np.zeros(2))
    with pytest.raises(RejectedMessage, match=r"answers an old state") as before_reset:
        hold.accept(t0 - DT_NS, np.zeros(2))  # a state published before the reset
    assert (beyond.value.reason, future.value.reason, before_reset.value.reason) == (BEYOND_LIMITS, UNEXPECTED, STALE)
    with pytest.raises(RejectedMessage, match="beyond"):
        hold.accept(t0, np.array([np.nan, 0.0]))  # NaN is beyond every limit
    assert hold.phase == HELD and hold.stats.stale == 1 and len(arm.states) == 1
    for _ in range(3):
        arm.accept(hold.stamp_ns, np.zeros(2))
    assert hold.phase == RUNNING and hold.trial_tick() == 3 and hold.origin_ns == t0
    assert hold.refuse_reset() == f"a trial is running (sample 3 of {hold.n_ticks}): reset refused"
    arm.accept(t0 + DT_NS, np.zeros(2))  # running: only the last state may be answered
    assert arm.refused == [STALE] and hold.stats.stale_behind_max == 2 and hold.trial_tick() == 3
    arm.accept(None, np.zeros(2))  # unstamped (Float64MultiArray): answers the last state
    assert hold.trial_tick() == 4


def test_lockstep_republishes_a_held_or_unanswered_state_after_its_timeout() -> None:
    for linked, held_after in ((False, REPUBLISH_MAX_S), (True, REPUBLISH_HELD_LINKED_S)):
        arm = Arm(short_config(), lockstep=True, linked=linked)
        hold = arm.hold
        arm.reset(0)
        arm.clock.now += held_after * 0.9
        hold.republish_check()
        assert len(arm.states) == 1
        arm.clock.now += held_after * 0.2
        hold.republish_check()
        assert len(arm.states) == 2 and arm.states[1] == arm.states[0]  # the same state again
        arm.accept(hold.stamp_ns, np.zeros(2))  # running: the timeout follows the round trip
        for _ in range(30):
            arm.clock.now += 0.0005  # round trips of 0.5 ms
            arm.accept(hold.stamp_ns, np.zeros(2))
        published = len(arm.states)
        arm.clock.now += REPUBLISH_MAX_S * 0.9  # a lost command: not yet asked again (no round trips measured)
        hold.republish_check()
        assert len(arm.states) == published and hold.republish_after_s == REPUBLISH_MAX_S
        arm.clock.now += REPUBLISH_MAX_S * 0.2
        hold.republish_check()
        assert len(arm.states) == published + 1
    hold.finish_trial()  # the trial's latencies are measured at T
    assert hold.stats.answered >= 20
    arm.clock.now += REPUBLISH_MAX_S * 1.1
    hold.republish_check()
    assert hold.republish_after_s == REPUBLISH_MIN_S  # 4 x 0.5 ms, within the bounds

"""The controller's per-sample core without ROS (etilc_ros/control): the limiter over a batch axis,
the phase machine and stamp checks, validity, and the rule after each iteration; offline through it."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from etilc_msgs_py.convert import STALE, RejectedMessage
from etilc_ros.config import load_config, make_law
from etilc_ros.control.controller import ARMED, IDLE, RUNNING, ControllerCore
from etilc_ros.control.limits import limit_effort, within_limits
from etilc_ros.control.trial import ABORT, AGAIN, NEXT, after_iteration
from etilc_ros.experiment import OfflineExperiment, TrialAborted

CONFIG = Path(__file__).resolve().parents[1] / "config"
SHORT = {"/**": {"trial.period_s": 0.2, "trial.t_eps_s": 0.1}}


def test_the_limiter_over_a_batch_axis_is_numpy_clip_twice_row_by_row() -> None:
    rng = np.random.default_rng(2)
    limit, step = np.array([80.0, 12.0]), 3.0
    tau = rng.uniform(-100.0, 100.0, (4, 50, 2)) * rng.uniform(0.0, 0.2, (4, 50, 1))
    last = tau + rng.uniform(-4.0, 4.0, tau.shape)
    command, clipped = limit_effort(tau, last, limit, step)
    assert command.shape == tau.shape and clipped.shape == (4, 50) and 0 < clipped.sum() < clipped.size
    for index in np.ndindex(clipped.shape):
        want = np.clip(np.clip(tau[index], -limit, limit), last[index] - step, last[index] + step)
        assert command[index].tolist() == want.tolist()
        assert clipped[index] == (not np.array_equal(want, tau[index]))
        assert within_limits(tau[index].tolist(), last[index].tolist(), limit.tolist(), step) == (not clipped[index])


def test_the_rule_after_an_iteration() -> None:
    clip = "3 commands clipped to the effort limits (first at sample 9: joint2 12.5 -> 12 N m by limits.effort_nm 12)"
    assert after_iteration(4, 0.1, "", False, 0, 3, 50.0).action == NEXT
    j_too_big = after_iteration(4, 51.0, "", False, 0, 3, 50.0)
    assert (j_too_big.action, j_too_big.reason) == (ABORT, "J_4 = 51 rad exceeds abort.max_j_rad = 50")
    clipped = after_iteration(6, 17.3, clip, False, 1, 3, 50.0)  # never run again: it would clip again
    assert clipped.action == ABORT and clipped.reason == (
        "iteration 6 was invalid (a clip repeats when the iteration is run again from the same initial state with "
        "the same memory): " + clip)
    assert [after_iteration(2, 0.1, "a stall", True, runs, 3, 50.0).action for runs in (1, 2, 3)] == [AGAIN] * 3
    assert after_iteration(2, 0.1, "a stall", True, 4, 3, 50.0).reason == \
        "iteration 2 was invalid 4 times (trial.max_retries = 3): a stall"


def core_for(overrides: dict | None = None) -> ControllerCore:
    config = load_config([CONFIG / "paper.yaml"], {**SHORT, **(overrides or {})})
    return ControllerCore(config.shared, make_law(config.controller, config.shared), wall_stamps=False)


def test_the_phase_machine_and_the_stamp_checks() -> None:
    core = core_for()
    q, dq = np.array([1.05, 0.85]), np.array([0.01, 0.02])
    assert core.phase == IDLE and core.arm().startswith("iteration 0 starts") and core.phase == ARMED
    t0, dt_ns = 5_000_000_000, 1_000_000
    first = core.on_state(t0, q, dq, t0)
    assert core.phase == RUNNING and core.sampled and first is not None and core.j == 0
    core.record()
    again = core.on_state(t0, q, dq, t0)  # a repeated state: the same answer, no sample
    assert again == first and not core.sampled and core.loop.resent == 1
    with pytest.raises(RejectedMessage) as older:
        core.on_state(t0 - 1, q, dq, t0)
    assert older.value.reason == STALE and "older than the last one" in older.value.detail
    with pytest.raises(RejectedMessage, match=r"from the controller's clock \(state.max_stamp_skew_s = 1\)"):
        core.on_state(t0 + 5 * dt_ns, q, dq, t0 + 3_000_000_000)
    core.on_state(t0 + 3 * dt_ns, q, dq, t0 + 3 * dt_ns)  # samples 1, 2 got no state
    core.record()
    assert core.j == 3 and core.loop.missing == 2
    for j in range(4, core.n_ticks + 1):
        command = core.on_state(t0 + j * dt_ns, q, dq, t0 + j * dt_ns)
        core.record()
    assert core.finished and command == [0.0, 0.0]  # zero effort at T
    out = core.end_iteration()
    assert core.phase == IDLE and out.k == 0 and out.samples == core.n_ticks - 1
    assert out.valid == (core.loop.clamped == 0) and core.law.iteration == (1 if out.valid else 0)


def test_in_realtime_sample_0_is_a_state_stamped_after_arming_ended() -> None:
    """Armed at wall time A, a state stamped before A (it waited while the law prepared) is passed
    over, counted, and the next state is sample 0; one is passed over at most (a driver whose clock
    is behind still starts); a state stamped after A is sample 0 whatever the transport's delay; in
    lockstep (simulated time) every state is fresh."""
    config = load_config([CONFIG / "paper.yaml"], SHORT)
    q, dq = np.array([1.05, 0.85]), np.array([0.01, 0.02])
    armed, dt_ns = 5_000_000_000, 1_000_000
    cases = ((True, armed - 300_000, armed + 700_000),  # waited: passed over, the next is sample 0
             (True, armed - 300_000, armed - 200_000),  # a clock behind: the second is taken anyway
             (True, armed + 100, None),  # stamped after arming, arrived 0.4 ms later: sample 0
             (False, armed - 300_000, None))  # lockstep
    for wall_stamps, first_stamp, second_stamp in cases:
        core = ControllerCore(config.shared, make_law(config.controller, config.shared), wall_stamps=wall_stamps,
                              wall_clock_ns=lambda: armed)
        core.arm()
        first = core.on_state(first_stamp, q, dq, first_stamp + 400_000)
        if second_stamp is None:
            assert first is not None and core.phase == RUNNING and core.t0_ns == first_stamp
            assert core.loop.start_passed_over == 0
            continue
        assert first is None and core.phase == ARMED and core.loop.start_passed_over == 1
        second = core.on_state(second_stamp, q, dq, second_stamp + 400_000)
        assert second is not None and core.phase == RUNNING and core.j == 0 and core.t0_ns == second_stamp
        assert core.loop.start_passed_over == 1 and core.loop.as_dict()["start_passed_over"] == 1
        core.abort()
        core.arm()  # armed again: the statistics are the new iteration's, and one state may be passed over again
        assert core.loop.start_passed_over == 0
        assert core.on_state(armed - dt_ns, q, dq, armed) is None and core.loop.start_passed_over == 1


def test_a_clipped_iteration_is_not_committed_and_ends_the_offline_trial_as_lockstep_does() -> None:
    config = load_config([CONFIG / "paper.yaml"], {"/**": {**SHORT["/**"], "limits.effort_nm": [30.0, 3.0]}})
    experiment = OfflineExperiment(config, seed=2)
    first = experiment.run_iteration()
    assert not first.valid and first.clamped > 0 and experiment.law.iteration == 0  # not committed
    assert first.reason.startswith(f"{first.clamped} commands clipped to the effort limits (first at sample ")
    second = experiment.run_iteration()  # the same k from the same state with the same memory: the same run
    assert (second.k, second.j, second.reason) == (0, first.j, first.reason)
    np.testing.assert_array_equal(second.q0, first.q0)
    with pytest.raises(TrialAborted, match=r"^iteration 0 was invalid \(a clip repeats .*\): \d+ commands clipped"):
        OfflineExperiment(config, seed=2).run(3)


def test_the_realtime_tick_schedule_keeps_one_grid_through_a_stall() -> None:
    from etilc_ros.control.hold import TickSchedule

    dt = 1_000_000
    schedule = TickSchedule(dt)
    t0 = 7_000_300  # the first tick fixes the grid at its own phase
    assert schedule.advance(t0) == 1 and schedule.stamp_ns == t0
    assert schedule.advance(t0 + dt + 900_000) == 1 and schedule.stamp_ns == t0 + dt  # late within its period
    assert schedule.advance(t0 + 2 * dt + 10) == 1  # the next, on time
    assert schedule.advance(t0 + 7 * dt + 5) == 5 and schedule.stamp_ns == t0 + 7 * dt  # a stall: 4 periods missed
    assert schedule.advance(t0 + 8 * dt) == 1 and schedule.stamp_ns == t0 + 8 * dt  # the same grid after it


def test_the_tick_schedule_follows_the_pacing_loop_and_stamps_the_instants_it_was_due() -> None:
    """With the pacing loop's `due` and `late_ns` (etilc_ros.nodes.sim.pace): the grid is fixed at
    the instant the first tick was due, a tick late by 1.5 periods stands for 2 instants, and the
    next tick, 0.5 period later, for 1: the stamps stay the instants, never ahead of the clock."""
    from etilc_ros.control.hold import TickSchedule

    dt = 1_000_000
    schedule = TickSchedule(dt)
    slot0 = 9_000_000
    assert schedule.advance(slot0 + 700_000, 1, 700_000) == 1 and schedule.stamp_ns == slot0  # late first tick
    assert schedule.advance(slot0 + dt + 20_000, 1, 20_000) == 1 and schedule.stamp_ns == slot0 + dt
    assert schedule.advance(slot0 + 3 * dt + 500_000, 2, 500_000) == 2 and schedule.stamp_ns == slot0 + 3 * dt
    assert schedule.advance(slot0 + 4 * dt + 1_000, 1, 1_000) == 1 and schedule.stamp_ns == slot0 + 4 * dt


def test_pace_runs_no_catch_up_tick_after_a_late_one(monkeypatch: pytest.MonkeyPatch) -> None:
    """A tick 1.5 periods late stands for two instants (`due` 2); the next tick waits for the next
    instant of the grid instead of running at once for one already counted."""
    import etilc_ros.nodes.sim as sim

    period = 0.001
    clock = {"now": 100.0}
    monkeypatch.setattr(sim.time, "monotonic", lambda: clock["now"])
    monkeypatch.setattr(sim.rclpy, "ok", lambda: True)
    ticks: list[tuple[float, int, float]] = []

    class Executor:
        def spin_once(self, timeout_sec: float) -> None:
            clock["now"] += timeout_sec  # nothing to serve: the wait passes

    def on_tick(due: int, late_s: float) -> None:
        ticks.append((clock["now"], due, late_s))
        if len(ticks) == 2:
            clock["now"] += 2.5 * period  # the third tick runs 1.5 periods after its instant

    sim.pace(Executor(), period, on_tick, lambda: len(ticks) >= 5)
    slots = [100.0 + i * period for i in range(6)]
    assert [due for _, due, _ in ticks] == [1, 1, 2, 1, 1]
    assert ticks[2][0] == pytest.approx(slots[3] + 0.5 * period) and ticks[2][2] == pytest.approx(0.5 * period)
    assert ticks[3][0] == pytest.approx(slots[4]) and ticks[4][0] == pytest.approx(slots[5])

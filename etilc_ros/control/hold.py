"""The simulated arm's command hold, without ROS: which command is accepted when, which one each
step holds, when a trial is released and when the arm is held again, in lockstep and realtime
(the simulator node's per-command and per-tick logic), and the realtime tick schedule.

`ArmHold` owns the plant (`ArmSimulation`) and the trial's loop statistics. The node turns
messages into `accept(stamp_ns, effort)`, its timers into `tick(now_ns)` (realtime) and
`republish_check()` (lockstep), its reset service into `reset(q0, dq0, phases)`; the hold calls
back `publish()` whenever a state is to go out (the node packs `stamp_ns`, `sim.q`, `sim.dq` and
`applied`, and calls `note_published` as it sends) and `finished(values)` at `T` with the trial's
loop statistics.

- Realtime: each tick integrates one sample with the newest accepted command held (zero-order
  hold) and publishes the new state. A command is on time when it answers the state published
  at the previous tick; otherwise the step is *late* and the previous command is held. An
  on-time command's step is integrated as soon as it arrives (`prepare`), so the tick only
  publishes. No accepted command for `watchdog_timeout_s` -> zero effort, as a driver does.
- Lockstep: one step per command answering the current state.

After a reset the arm is held at its new initial state (republished) until the first command
answering it releases the trial; after `T` it is held again until the next reset.
"""

from __future__ import annotations

import time
from typing import Callable

import numpy as np

from etilc_msgs_py.convert import BEYOND_LIMITS, STALE, UNEXPECTED, RejectedMessage
from etilc_ros.metrics import (
    LoopStatistics,
    PublishedStates,
    count_by_phase,
    encode_counts,
    percentile_or_nan,
    resident_memory_kb,
)
from etilc_sim.simulation import ArmSimulation

HELD, RUNNING = "held", "running"
LOCKSTEP_START_NS = 1_000_000_000  # sim time of the first state (s = 1)
# Lockstep over a best-effort loop: a held state, or one whose command was lost, is published
# again after a timeout that follows the measured round trip (4x its median, within these bounds:
# a controller that is only slow, on a loaded machine, should rarely be asked twice).
REPUBLISH_MIN_S, REPUBLISH_MAX_S = 0.01, 0.02
# Linked in one process (etilc_ros/nodes/intra.py), a held arm's state (between iterations) is
# republished this often: a controller armed for the next iteration starts it at the next one.
# Over DDS it stays REPUBLISH_MAX_S: a round trip slower than the period would answer the held
# state twice, and the second answer arrives after the release, as a stale command.
REPUBLISH_HELD_LINKED_S = 0.002  # = REPUBLISH_CHECK_S: every check
REPUBLISH_CHECK_S = 0.002  # how often the node checks the timeout (wall time)


class TickSchedule:
    """Ticks on one grid of instants `base + i dt`. The first tick fixes the grid at the instant
    it was due (the pacing loop's own phase). A tick that runs late but within its period is still
    that period's tick (1 step); only a stall past whole periods adds (late) steps, one per period
    missed. The pacing loop (`etilc_ros.nodes.sim.pace`) says how many instants a tick stands
    for (`due`); without it (a timer's tick) the schedule judges by `now_ns`."""

    def __init__(self, dt_ns: int) -> None:
        self.dt_ns = dt_ns
        self.index = 0  # the period of the last tick
        self.base_ns = 0

    def advance(self, now_ns: int, due: int | None = None, late_ns: int = 0) -> int:
        """The tick at `now_ns`, `late_ns` after the last instant it stands for: the steps it owes
        (at least 1)."""
        if self.index == 0:
            self.base_ns = now_ns - late_ns - self.dt_ns
        index = self.index + 1
        if due is not None:
            index = self.index + max(1, due)
        else:
            behind_ns = now_ns - (self.base_ns + index * self.dt_ns)
            if behind_ns >= self.dt_ns:
                index += behind_ns // self.dt_ns
        steps = int(index - self.index)
        self.index = index
        return steps

    @property
    def stamp_ns(self) -> int:
        """The instant of the last tick's period: the stamp of the state it publishes."""
        return self.base_ns + self.index * self.dt_ns


class ArmHold:
    """One simulated arm's hold of commands over a trial of `n_ticks` samples of `dt_s`.

    Args:
        sim: the plant, already at its first initial state.
        n_ticks: samples of a trial (N); the state at sample N holds the arm again.
        dt_s: the sample time.
        effort_limit: `limits.effort_nm`; a command beyond it is refused (`beyond_limits`).
        lockstep: one step per command (else a wall-clock loop of `tick`s).
        watchdog_timeout_s: realtime: no accepted command for this long -> zero effort.
        start_ns: realtime: the ROS time now (the first state's stamp is on its grid of `dt_s`).
        linked: lockstep over an in-process link (a held state is republished at every check).
        publish: sends the state (`stamp_ns`, `sim.q`, `sim.dq`, `applied`) and calls `note_published`.
        finished: at T, takes the trial's loop statistics.
        clock: the steady clock, s (publication and command times, the watchdog).
        wall_ns: the wall clock, ns (a realtime command is late by its state's stamp).
    """

    def __init__(self, sim: ArmSimulation, *, n_ticks: int, dt_s: float, effort_limit: tuple[float, ...],
                 lockstep: bool, watchdog_timeout_s: float, start_ns: int = 0, linked: bool = False,
                 publish: Callable[[], None], finished: Callable[[dict[str, object]], None],
                 clock: Callable[[], float] = time.monotonic, wall_ns: Callable[[], int] = time.time_ns) -> None:
        self.sim = sim
        self.n_ticks = n_ticks
        self.dt_s = dt_s
        self.dt_ns = int(round(dt_s * 1e9))
        self.effort_limit = tuple(effort_limit)
        self.lockstep = lockstep
        self.watchdog_timeout_s = watchdog_timeout_s
        self.publish = publish
        self.finished = finished
        self.clock = clock
        self.wall_ns = wall_ns
        n = len(self.effort_limit)
        self.n_joints = n
        self.stats = LoopStatistics()
        self.trials = 0
        self.states_published = 0  # every state published, republished ones too (liveness)

        self.phase = HELD
        self.can_start = True  # a trial may start (again false from T until the next reset)
        self.release_origin_ns: int | None = None
        self.origin_ns = 0  # stamp of trial time 0
        self.stamp_ns = LOCKSTEP_START_NS  # stamp of the last published state
        # every state of a trial (and some before it): when it left, when its first answer came
        self.published = PublishedStates(n_ticks + 1024, self.dt_ns)
        self.command_s: list[float] = []  # per command of a running trial: its callback's duration
        self.tick_s: list[float] = []  # realtime, per tick of a running trial: integrate and publish
        self.plant_s: list[float] = []  # per step integrated on a command's arrival: the plant alone
        self.pending: tuple[int | None, np.ndarray] | None = None  # newest accepted command
        self.pending_late = False  # it came after its state's stamp + dt (the controller's notion of late)
        # realtime: (effort, state before, tick before) of the step integrated when its command came
        self.prepared: tuple[np.ndarray, np.ndarray, int] | None = None
        self.held_effort = np.zeros(n)
        self.last_command_wall = 0.0
        self.applied = np.zeros(n)
        if lockstep:
            self.republish_after_s = REPUBLISH_MAX_S  # until round trips are measured
            self.republish_held_s = REPUBLISH_HELD_LINKED_S if linked else REPUBLISH_MAX_S
        else:
            self.schedule = TickSchedule(self.dt_ns)
            self.schedule.base_ns = start_ns // self.dt_ns * self.dt_ns
            self.stamp_ns = self.schedule.base_ns
        self.reset_stamp_ns = self.stamp_ns  # held, a command may answer any state stamped from here on

    def note_published(self, now_s: float) -> None:
        """The state stamped `stamp_ns` leaves now (steady clock)."""
        self.published.published(self.stamp_ns, now_s)
        self.states_published += 1

    def command_took(self, seconds: float) -> None:
        """A command callback's duration, kept while a trial runs."""
        if self.phase == RUNNING:
            self.command_s.append(seconds)

    def trial_tick(self) -> int:
        """Trial sample index of the last published state."""
        return (self.stamp_ns - self.origin_ns) // self.dt_ns

    # -- commands --------------------------------------------------------------------------
    def accept(self, stamp_ns: int | None, effort: np.ndarray) -> None:
        """Check a command (`stamp_ns`: of the state it answers; None unstamped) against the
        limits and the published states; keep it, or raise `RejectedMessage` naming why.

        Running, a stamped command must answer the last published state. Held, it may answer
        any state published since the reset (they are all the same state); the first one
        accepted fixes the trial's time origin, so the plant's time is the controller's.
        Lockstep, a kept command steps the plant at once; realtime, one answering the last state
        while the trial runs is integrated at once (`prepare`) and the tick publishes its step.
        """
        now = self.clock()
        for value, limit in zip(effort.tolist(), self.effort_limit):
            if not abs(value) <= limit:
                raise RejectedMessage(
                    BEYOND_LIMITS, f"effort {effort.tolist()} beyond limits.effort_nm {list(self.effort_limit)}")
        if stamp_ns is not None:
            oldest = self.reset_stamp_ns if self.phase == HELD else self.stamp_ns
            if stamp_ns > self.stamp_ns:
                raise RejectedMessage(UNEXPECTED, f"stamp {stamp_ns} is in the future")
            self.published.answered(stamp_ns, now)  # its latency, whether it is late or not
            if stamp_ns < oldest:
                self.stats.stale_answer((self.stamp_ns - stamp_ns) // self.dt_ns)
                raise RejectedMessage(STALE, f"stamp {stamp_ns} answers an old state ({self.stamp_ns})")
        if self.phase == HELD and self.release_origin_ns is None and self.can_start:
            self.release_origin_ns = self.stamp_ns if stamp_ns is None else stamp_ns
        self.last_command_wall = now
        self.pending = (stamp_ns, effort)
        # Late, for the arm as for the controller: the command came more than one sample after
        # the state it answers was stamped (a tick that itself runs late still applies it).
        self.pending_late = self.wall_ns() - self.stamp_ns > self.dt_ns
        if self.lockstep:
            self.lockstep_step()
        elif self.phase == RUNNING and stamp_ns in (None, self.stamp_ns):
            self.prepare(effort)

    def prepare(self, effort: np.ndarray) -> None:
        """Realtime: the command answering the last state is in, so the next state is known now.
        Integrate it at once (the tick then only publishes it, at its deadline, instead of
        integrating first): the plant's time leaves the loop's latency. A newer command for the
        same state undoes it and integrates again; the tick integrates anew whenever the
        prepared step is not the one it takes (a stall's later steps, the watchdog's zero)."""
        if self.prepared is not None:
            self.unprepare()
        self.prepared = (effort, self.sim.x, self.sim.tick)
        started = time.perf_counter()
        self.sim.tick = self.trial_tick()
        self.sim.step(effort)
        self.plant_s.append(time.perf_counter() - started)

    def unprepare(self) -> None:
        assert self.prepared is not None
        _, self.sim.x, self.sim.tick = self.prepared
        self.prepared = None

    # -- the two loops ---------------------------------------------------------------------
    def release(self) -> None:
        """Start the trial at the state the first accepted command answered."""
        assert self.release_origin_ns is not None
        self.phase = RUNNING
        self.can_start = False
        self.origin_ns = self.release_origin_ns
        self.release_origin_ns = None
        self.stats.reset()
        self.command_s, self.tick_s, self.plant_s = [], [], []
        for _ in range(self.trial_tick()):  # samples the controller took while the arm was still held
            self.stats.step(on_time=False)

    def integrate(self, effort: np.ndarray) -> None:
        """One sample with `effort` held (the step prepared for it, if it was)."""
        self.applied = effort
        if self.prepared is not None and self.prepared[0] is effort:
            self.prepared = None  # integrated when the command came
        else:
            if self.prepared is not None:
                self.unprepare()
            self.sim.tick = self.trial_tick()
            self.sim.step(effort)
        self.stamp_ns += self.dt_ns

    def lockstep_step(self) -> None:
        assert self.pending is not None
        _, effort = self.pending
        self.pending = None
        if self.phase == HELD:
            if self.release_origin_ns is None:
                return  # finished, waiting for a reset
            self.release()
        self.stats.step(on_time=True)
        started = time.perf_counter()
        self.integrate(effort)
        self.plant_s.append(time.perf_counter() - started)
        self.publish()
        if self.trial_tick() >= self.n_ticks:
            self.finish_trial()

    def republish_check(self) -> None:
        """Lockstep over a best-effort loop: a held state, or one whose command was lost, is
        published again (same stamp); the controller answers a repeated state again."""
        waited = self.clock() - self.published.last_sent_s
        if waited > self.republish_after_s or (self.phase == HELD and waited > self.republish_held_s):
            self.publish()
            recent = self.stats.latencies_s[-200:]
            if len(recent) >= 20:  # adapt to the link: loopback ~0.3 ms, another host more
                self.republish_after_s = min(max(4.0 * float(np.median(recent)), REPUBLISH_MIN_S), REPUBLISH_MAX_S)

    def tick(self, now_ns: int, due: int | None = None, late_ns: int = 0) -> None:
        """Realtime: one period of the wall-clock loop at ROS time `now_ns` (`due` and `late_ns`:
        `TickSchedule.advance`). A callback that runs late but within its period is still that
        period's tick; only a stall past a whole period adds (late) steps."""
        steps = self.schedule.advance(now_ns, due, late_ns)
        pending, self.pending = self.pending, None
        if self.phase == HELD and self.release_origin_ns is not None:
            self.release()
        if self.phase == RUNNING:
            started = time.perf_counter()
            answered = pending is not None and pending[0] in (None, self.stamp_ns)
            on_time = answered and not self.pending_late
            if pending is not None:
                self.held_effort = pending[1]
            zeroed = self.clock() - self.last_command_wall > self.watchdog_timeout_s
            if zeroed:
                self.held_effort = np.zeros(self.n_joints)
            for step in range(steps):  # each step one sample of the trial: late <= ticks
                self.stats.step(on_time and step == 0, zeroed, applied=answered and step == 0)
                self.integrate(self.held_effort)
                if self.trial_tick() >= self.n_ticks:
                    break
            self.publish()
            self.tick_s.append(time.perf_counter() - started)
            if self.trial_tick() >= self.n_ticks:
                self.finish_trial()
                self.stamp_ns = self.schedule.stamp_ns
            return
        self.stamp_ns = self.schedule.stamp_ns
        self.publish()

    def finish_trial(self) -> None:
        """At T: hold the arm and hand over the loop statistics of the trial."""
        self.phase = HELD
        self.can_start = False
        self.release_origin_ns = None
        self.trials += 1
        self.published.collect(self.stats, self.origin_ns, self.n_ticks)  # answered and unanswered states
        self.finished({"trial": self.trials, **self.stats.as_dict(),
                       "sim_command_p50_s": percentile_or_nan(self.command_s, 50),
                       "sim_tick_p50_s": percentile_or_nan(self.tick_s, 50),
                       "sim_plant_p50_s": percentile_or_nan(self.plant_s, 50),
                       "sim_rss_kb": resident_memory_kb(),
                       "sim_late_bins": encode_counts(count_by_phase(self.stats.late_samples, self.dt_s))})

    # -- reset -----------------------------------------------------------------------------
    def refuse_reset(self) -> str:
        """Why a reset may not happen now ('' when it may): not under a running trial."""
        if self.phase == RUNNING:  # a reset now would teleport the arm under a running iteration
            return f"a trial is running (sample {self.trial_tick()} of {self.n_ticks}): reset refused"
        return ""

    def reset(self, q0: np.ndarray, dq0: np.ndarray, phases: np.ndarray) -> None:
        """Put the arm at (q0, dq0) and hold it there; a trial may start again. From here on
        `reset_stamp_ns` is the oldest stamp a command may answer (lockstep: the new state's,
        published now; realtime: the next ticks' states)."""
        self.sim.reset(q0, dq0, phases)
        self.applied = np.zeros(self.n_joints)
        self.held_effort = np.zeros(self.n_joints)
        self.pending = None
        self.prepared = None
        self.phase = HELD
        self.can_start = True
        self.release_origin_ns = None
        self.stats.reset()  # the last trial's per-sample figures are freed now, not at its release
        self.command_s, self.tick_s, self.plant_s = [], [], []
        if self.lockstep:
            self.stamp_ns += self.dt_ns
            self.publish()
            self.reset_stamp_ns = self.stamp_ns  # the new state, published above
        else:
            self.reset_stamp_ns = self.stamp_ns + 1  # states of the next ticks, not the last one

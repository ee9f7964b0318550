"""Simulator node: the offline physics behind the arm's topic contract.

Publishes `/joint_states` and takes effort commands, as a torque-controlled arm's driver does.

- `realtime`: a wall-clock loop at 1/dt. Each tick integrates one sample with the newest
  accepted command held (zero-order hold) and publishes the new state. A command is on time
  when it answers the state published at the previous tick; otherwise the step is *late* and
  the previous command is held. So a realtime run without late steps integrates exactly what
  lockstep does. An on-time command's step is integrated as soon as it arrives, so the tick
  only publishes (the plant's time is not in the loop's latency); a newer command for the same
  state integrates again. No accepted command for `watchdog_timeout_s` -> zero effort, as a
  driver does.
- `lockstep`: one step per command answering the current state; publishes `/clock`.

After `/etilc_sim/reset` the arm is held at its new initial state (republished) until the
first command answering it releases the trial; after `T` it is held again.
"""

from __future__ import annotations

import math
import time
from typing import Callable, Sequence

import numpy as np
import rclpy
import rclpy.executors
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from etilc_msgs_py import names
from etilc_msgs_py.convert import (
    BEYOND_LIMITS,
    STALE,
    UNEXPECTED,
    RejectedMessage,
    RejectionCounter,
    command_from_forward,
    command_from_joint_state,
    node_diagnostics,
    status,
)
from etilc_msgs_py.wire import Float64ArrayReader, JointStateReader, JointStateWriter, clock_bytes
from etilc_msgs_py.qos import DIAGNOSTICS_QOS, LOOP_SUBSCRIPTION_QOS, REPORT_QOS, clock_qos, loop_qos
from etilc_ros.config import build_shared, build_sim
from etilc_ros.control.hold import TickSchedule
from etilc_ros.metrics import (
    LoopStatistics,
    PublishedStates,
    count_by_phase,
    encode_counts,
    percentile_or_nan,
    resident_memory_kb,
)
from etilc_ros.nodes.common import DIAGNOSTICS_PERIOD_S, declare_table, run_nodes, steady_clock
from etilc_ros.nodes.intra import IntraProcessLink
from etilc_ros.params import LOOP_RELIABLE, SHARED, SHARED_PARAMS, SIM, SIM_PARAMS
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
REPUBLISH_CHECK_S = 0.002  # how often the timeout is checked (wall time)


class SimNode(Node):
    """One simulated arm; its parameters are the `/**` and `etilc_sim` tables."""

    def __init__(self, *, intra: IntraProcessLink | None = None, **kwargs: object) -> None:
        """`intra`: the link of a stack composed in one process (`etilc_ros/nodes/intra.py`)."""
        super().__init__(names.SIM_NODE, **kwargs)  # type: ignore[arg-type]
        self.intra = intra
        self.shared = build_shared(declare_table(self, SHARED_PARAMS, SHARED))
        self.config = build_sim(declare_table(self, SIM_PARAMS, SIM), self.shared)
        self.lockstep = self.config.mode == "lockstep"
        self.joint_names = list(self.shared.joint_names)
        self.n_ticks = self.shared.grid.n_ticks
        self.dt_ns = int(round(self.shared.grid.dt_s * 1e9))
        self.sim = ArmSimulation(self.config.arm, self.config.integrator, self.config.disturbance)
        self.rejections = RejectionCounter(log=self.get_logger().warning)
        self.effort_limit = self.shared.limits.effort_nm  # the arm refuses (and counts) efforts beyond
        self.stats = LoopStatistics()
        self.trials = 0
        self.states_published = 0  # every state published, republished ones too (liveness)

        self.phase = HELD
        self.can_start = True  # a trial may start (again false from T until the next reset)
        self.release_origin_ns: int | None = None
        self.origin_ns = 0  # stamp of trial time 0
        self.stamp_ns = LOCKSTEP_START_NS  # stamp of the last published state
        # every state of a trial (and some before it): when it left, when its first answer came
        self.published = PublishedStates(self.n_ticks + 1024, self.dt_ns)
        self.command_s: list[float] = []  # per command of a running trial: its callback's duration
        self.tick_s: list[float] = []  # realtime, per tick of a running trial: integrate and publish
        self.plant_s: list[float] = []  # per step integrated on a command's arrival: the plant alone
        self.pending: tuple[int | None, np.ndarray] | None = None  # newest accepted command
        self.pending_late = False  # it came after its state's stamp + dt (the controller's notion of late)
        # realtime: (effort, state before, tick before) of the step integrated when its command came
        self.prepared: tuple[np.ndarray, np.ndarray, int] | None = None
        self.held_effort = np.zeros(len(self.joint_names))
        self.last_command_wall = 0.0
        self.applied = np.zeros(len(self.joint_names))
        q0, dq0 = self.config.initial_state.draw(0, 0)
        self.sim.reset(q0, dq0, self.config.disturbance.phases(0, 0))

        # The loop's messages as CDR bytes (etilc_msgs_py/wire.py), as the controller sends them.
        n = len(self.joint_names)
        self.state_writer = JointStateWriter(self.joint_names, (n, n, n))
        self.command_reader = JointStateReader(self.joint_names, ("effort",))
        self.forward_reader = Float64ArrayReader(n)
        arm = self.shared.arm
        recorded = bool(self.get_parameter(LOOP_RELIABLE).value)  # loop.reliable: a recorder gets every sample
        self.state_pub = self.create_publisher(JointState, arm.state_topic, loop_qos(recorded))
        self.stats_pub = self.create_publisher(DiagnosticStatus, names.SIM_LOOP_STATS, REPORT_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, names.DIAGNOSTICS, DIAGNOSTICS_QOS)
        self.clock_pub = self.create_publisher(Clock, names.CLOCK, clock_qos(recorded)) if self.lockstep else None
        on_command = self.on_command_bytes if arm.command_stamped else self.on_forward_bytes
        self.publish_loop = self.state_pub.publish  # the state: on DDS, or by the in-process link
        self.publish_clock = self.clock_pub.publish if self.clock_pub is not None else None
        if intra is not None:
            intra.subscribe(arm.command_topic, on_command)
            self.publish_loop = intra.publisher(arm.state_topic, self.state_pub)
            if self.clock_pub is not None:  # the controller's clock by the link too; DDS for anyone else
                self.publish_clock = intra.publisher(names.CLOCK, self.clock_pub)
            on_command = intra.ignore_dds
        self.create_subscription(JointState if arm.command_stamped else Float64MultiArray, arm.command_topic,
                                 on_command, LOOP_SUBSCRIPTION_QOS, raw=True)
        self.create_service(Trigger, names.SIM_RESET, self.on_reset)
        if self.lockstep:
            self.republish_after_s = REPUBLISH_MAX_S  # until round trips are measured
            self.republish_held_s = REPUBLISH_HELD_LINKED_S if intra is not None else REPUBLISH_MAX_S
            self.create_timer(REPUBLISH_CHECK_S, self.on_republish_timer, clock=steady_clock())
        else:
            self.schedule = TickSchedule(self.dt_ns)
            self.schedule.base_ns = self.get_clock().now().nanoseconds // self.dt_ns * self.dt_ns
            self.stamp_ns = self.schedule.base_ns
            # The loop is paced by `spin_with`; the timer serves an executor spun by others.
            self.tick_timer = self.create_timer(self.shared.grid.dt_s, self.on_tick)
        self.create_timer(DIAGNOSTICS_PERIOD_S, self.publish_diagnostics, clock=steady_clock())
        self.reset_stamp_ns = self.stamp_ns
        self.publish_state()
        self.get_logger().info(
            f"simulated arm ready: {self.config.mode}, dt {self.shared.grid.dt_s:g} s, "
            f"command on {arm.command_topic} ({'stamped' if arm.command_stamped else 'unstamped'})"
        )

    # -- publishing ------------------------------------------------------------------------
    def publish_state(self) -> None:
        if self.publish_clock is not None:
            self.publish_clock(clock_bytes(self.stamp_ns))
        raw = self.state_writer.pack(self.stamp_ns, self.sim.q.tolist(), self.sim.dq.tolist(), self.applied.tolist())
        self.published.published(self.stamp_ns, time.monotonic())
        self.publish_loop(raw)
        self.states_published += 1

    def publish_diagnostics(self) -> None:
        # `published` moves while the arm publishes states, held or running: the trial manager's
        # progress marker (a held arm's stamp stands still, and in lockstep so does a running arm's
        # whose controller is frozen; that is the controller's fault, not the arm's)
        values = {"phase": self.phase, "stamp_ns": self.stamp_ns, "published": self.states_published,
                  "trials": self.trials}
        text = f"{self.phase}, {self.rejections.total} rejected"
        self.diag_pub.publish(node_diagnostics(names.SIM_NODE, self.stamp_ns, text, values, self.rejections))

    def finish_trial(self) -> None:
        """At T: hold the arm and publish the loop statistics of the trial."""
        self.phase = HELD
        self.can_start = False
        self.release_origin_ns = None
        self.trials += 1
        self.published.collect(self.stats, self.origin_ns, self.n_ticks)  # answered and unanswered states
        values = {"trial": self.trials, **self.stats.as_dict(),
                  "sim_command_p50_s": percentile_or_nan(self.command_s, 50),
                  "sim_tick_p50_s": percentile_or_nan(self.tick_s, 50),
                  "sim_plant_p50_s": percentile_or_nan(self.plant_s, 50),
                  "sim_rss_kb": resident_memory_kb(),
                  "sim_late_bins": encode_counts(count_by_phase(self.stats.late_samples, self.shared.grid.dt_s))}
        text = f"trial {self.trials}: {self.stats.ticks} ticks, {self.stats.late} late"
        self.stats_pub.publish(status(names.SIM_NODE, text, values))

    # -- commands --------------------------------------------------------------------------
    def on_command_bytes(self, raw: bytes) -> None:
        """A stamped command (a JointState with names and efforts): read from its bytes in the
        layout seen last, else deserialized and checked the slow way (which names what is wrong)."""
        started = time.perf_counter()
        read = self.command_reader.read(raw)
        if read is not None:
            stamp_ns, effort = read
            self.accept(stamp_ns, np.array(effort))
        else:
            try:
                command = command_from_joint_state(_deserialized(raw, JointState), self.joint_names)
            except RejectedMessage as err:
                self.rejections.reject("command", err)
                return
            self.command_reader.learn(raw)
            self.accept(command.stamp_ns, command.effort)
        if self.phase == RUNNING:
            self.command_s.append(time.perf_counter() - started)

    def on_forward_bytes(self, raw: bytes) -> None:
        """An unstamped command (ros2_control's Float64MultiArray), as `on_command_bytes`."""
        values = self.forward_reader.read(raw)
        if values is not None:
            self.accept(None, np.array(values))
            return
        try:
            command = command_from_forward(_deserialized(raw, Float64MultiArray), len(self.joint_names))
        except RejectedMessage as err:
            self.rejections.reject("command", err)
            return
        self.forward_reader.learn(raw)
        self.accept(None, command.effort)

    def accept(self, stamp_ns: int | None, effort: np.ndarray) -> None:
        """Check a command against the published states; keep it, or count why not.

        Running, a stamped command must answer the last published state. Held, it may answer
        any state published since the reset (they are all the same state); the first one
        accepted fixes the trial's time origin, so the plant's time is the controller's.
        """
        now = time.monotonic()
        for value, limit in zip(effort.tolist(), self.effort_limit):
            if not abs(value) <= limit:
                self.rejections.reject("command", RejectedMessage(
                    BEYOND_LIMITS, f"effort {effort.tolist()} beyond limits.effort_nm {list(self.effort_limit)}"))
                return
        if stamp_ns is not None:
            oldest = self.reset_stamp_ns if self.phase == HELD else self.stamp_ns
            if stamp_ns > self.stamp_ns:
                self.rejections.reject("command", RejectedMessage(UNEXPECTED, f"stamp {stamp_ns} is in the future"))
                return
            self.published.answered(stamp_ns, now)  # its latency, whether it is late or not
            if stamp_ns < oldest:
                self.stats.stale_answer((self.stamp_ns - stamp_ns) // self.dt_ns)
                self.rejections.reject(
                    "command", RejectedMessage(STALE, f"stamp {stamp_ns} answers an old state ({self.stamp_ns})")
                )
                return
        if self.phase == HELD and self.release_origin_ns is None and self.can_start:
            self.release_origin_ns = self.stamp_ns if stamp_ns is None else stamp_ns
        self.last_command_wall = now
        self.pending = (stamp_ns, effort)
        # Late, for the arm as for the controller: the command came more than one sample after
        # the state it answers was stamped (a tick that itself runs late still applies it).
        self.pending_late = time.time_ns() - self.stamp_ns > self.dt_ns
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
    def trial_tick(self) -> int:
        """Trial sample index of the last published state."""
        return (self.stamp_ns - self.origin_ns) // self.dt_ns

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
        self.publish_state()
        if self.trial_tick() >= self.n_ticks:
            self.finish_trial()

    def on_republish_timer(self) -> None:
        """Lockstep over a best-effort loop: a held state, or one whose command was lost, is
        published again (same stamp); the controller answers a repeated state again."""
        waited = time.monotonic() - self.published.last_sent_s
        if waited > self.republish_after_s or (self.phase == HELD and waited > self.republish_held_s):
            self.publish_state()
            recent = self.stats.latencies_s[-200:]
            if len(recent) >= 20:  # adapt to the link: loopback ~0.3 ms, another host more
                self.republish_after_s = min(max(4.0 * float(np.median(recent)), REPUBLISH_MIN_S), REPUBLISH_MAX_S)

    def on_tick(self) -> None:
        self.tick(self.get_clock().now().nanoseconds)

    def spin_with(self, executor: rclpy.executors.Executor, done: Callable[[], bool] = lambda: False) -> None:
        """The realtime loop: serve messages until each tick is due, then tick, until `done()`.

        Pacing by the deadline itself (rather than by a timer event queued behind messages)
        keeps each tick within a few microseconds of its slot. The executor may hold other
        nodes too (`--in-process`).
        """
        drain = self.intra.drain if self.intra is not None else None
        if self.lockstep:
            while rclpy.ok() and not done():
                if drain is not None and drain():  # a batch of samples by the link, then the executor's turn
                    executor.spin_once(timeout_sec=0.0)
                else:
                    executor.spin_once(timeout_sec=0.05)
            return
        self.tick_timer.cancel()
        pace(executor, self.shared.grid.dt_s, self.on_tick, done, drain)

    def tick(self, now_ns: int) -> None:
        """One period of the wall-clock loop at ROS time `now_ns`. A callback that runs late but
        within its period is still that period's tick; only a stall past a whole period adds
        (late) steps."""
        steps = self.schedule.advance(now_ns)
        pending, self.pending = self.pending, None
        if self.phase == HELD and self.release_origin_ns is not None:
            self.release()
        if self.phase == RUNNING:
            started = time.perf_counter()
            answered = pending is not None and pending[0] in (None, self.stamp_ns)
            on_time = answered and not self.pending_late
            if pending is not None:
                self.held_effort = pending[1]
            zeroed = time.monotonic() - self.last_command_wall > self.config.watchdog_timeout_s
            if zeroed:
                self.held_effort = np.zeros(len(self.joint_names))
            for step in range(steps):  # each step one sample of the trial: late <= ticks
                self.stats.step(on_time and step == 0, zeroed, applied=answered and step == 0)
                self.integrate(self.held_effort)
                if self.trial_tick() >= self.n_ticks:
                    break
            self.publish_state()
            self.tick_s.append(time.perf_counter() - started)
            if self.trial_tick() >= self.n_ticks:
                self.finish_trial()
                self.stamp_ns = self.schedule.stamp_ns
            return
        self.stamp_ns = self.schedule.stamp_ns
        self.publish_state()

    # -- reset -----------------------------------------------------------------------------
    def on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        if self.phase == RUNNING:  # a reset now would teleport the arm under a running iteration
            response.success = False
            response.message = f"a trial is running (sample {self.trial_tick()} of {self.n_ticks}): reset refused"
            return response
        mode = self.get_parameter("reset.mode").value
        if mode == "given":
            q0 = np.asarray(self.get_parameter("reset.q_rad").value, dtype=float)
            dq0 = np.asarray(self.get_parameter("reset.dq_radps").value, dtype=float)
            n = len(self.joint_names)
            if q0.shape != (n,) or dq0.shape != (n,) or not (np.all(np.isfinite(q0)) and np.all(np.isfinite(dq0))):
                response.success = False
                response.message = f"reset.q_rad and reset.dq_radps must be {n} finite values each"
                return response
            phases = np.zeros(n)
            what = "given"
        else:
            seed = int(self.get_parameter("reset.seed").value)
            k = int(self.get_parameter("reset.iteration").value)
            q0, dq0 = self.config.initial_state.draw(seed, k)
            phases = self.config.disturbance.phases(seed, k)
            what = f"random seed {seed} iteration {k}"
        self.sim.reset(q0, dq0, phases)
        self.applied = np.zeros(len(self.joint_names))
        self.held_effort = np.zeros(len(self.joint_names))
        self.pending = None
        self.prepared = None
        self.phase = HELD
        self.can_start = True
        self.release_origin_ns = None
        self.stats.reset()  # the last trial's per-sample figures are freed now, not at its release
        self.command_s, self.tick_s, self.plant_s = [], [], []
        if self.lockstep:
            self.stamp_ns += self.dt_ns
            self.publish_state()
            self.reset_stamp_ns = self.stamp_ns  # the new state, published above
        else:
            self.reset_stamp_ns = self.stamp_ns + 1  # states of the next ticks, not the last one
        response.success = True
        response.message = f"{what}: q0={[float(v) for v in q0]} dq0={[float(v) for v in dq0]}"
        return response


def _deserialized(raw: bytes, kind: type) -> object:
    try:
        return deserialize_message(raw, kind)
    except Exception as err:  # noqa: BLE001 - whatever rclpy raises for bytes that are not a `kind`
        raise RejectedMessage(UNEXPECTED, f"not a {kind.__name__} ({len(raw)} bytes): {err}") from err


def pace(executor: rclpy.executors.Executor, period_s: float, on_tick: Callable[[], None],
         done: Callable[[], bool], drain: Callable[[], int] | None = None) -> None:
    """Serve messages until each tick is due, then `on_tick()`, every `period_s`, until `done()`.

    The ticks stay on one grid of instants, `start + i period_s`, whatever happens: a stall past
    whole periods skips those instants (the tick counts the steps it missed), it never moves the
    grid. The states' stamps are on that grid, so a tick on time publishes a state as young as its
    stamp says. (Restarting the schedule at the end of a stall, as this loop once did, shifted the
    ticks by a fraction of a period for good: every state then left up to a period older than
    its stamp, and a controller judging late by the stamp saw runs of hundreds of late samples
    on a quiet machine.) `etilc_ros/floor.py` paces its bare round trip with this same loop.
    """
    next_tick = time.monotonic()
    while rclpy.ok() and not done():
        if drain is not None:
            drain()  # what an in-process link queued: the state's answer comes at once
        remaining = next_tick - time.monotonic()
        if remaining > 0.0:
            executor.spin_once(timeout_sec=remaining)
            continue
        on_tick()
        next_tick += period_s
        behind = time.monotonic() - next_tick
        if behind > period_s:  # skip the instants the stall missed, on the same grid
            next_tick += math.floor(behind / period_s) * period_s


def main(args: Sequence[str] | None = None) -> int:
    return run_nodes([SimNode], args)


if __name__ == "__main__":
    raise SystemExit(main())

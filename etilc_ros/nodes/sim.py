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
first command answering it releases the trial; after `T` it is held again. Before the reset
answers, the new initial state goes out on `/etilc_sim/reset_state` (transient local), stamped
so that the states stamped from then on show it (`ArmHold.reset_stamp_ns`). Which command is held when is
`etilc_ros.control.hold.ArmHold`, without ROS; this node turns messages into its calls.
"""

from __future__ import annotations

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
    UNEXPECTED,
    RejectedMessage,
    RejectionCounter,
    command_from_forward,
    command_from_joint_state,
    joint_state,
    node_diagnostics,
    status,
)
from etilc_msgs_py.wire import Float64ArrayReader, JointStateReader, JointStateWriter, clock_bytes
from etilc_msgs_py.qos import (
    DIAGNOSTICS_QOS,
    LOOP_SUBSCRIPTION_QOS,
    REPORT_QOS,
    RESET_STATE_QOS,
    clock_qos,
    loop_qos,
)
from etilc_ros.config import build_shared, build_sim
from etilc_ros.control.hold import REPUBLISH_CHECK_S, ArmHold
from etilc_ros.nodes.common import DIAGNOSTICS_PERIOD_S, declare_table, run_nodes, steady_clock
from etilc_ros.nodes.intra import IntraProcessLink
from etilc_ros.params import LOOP_RELIABLE, SHARED, SHARED_PARAMS, SIM, SIM_PARAMS
from etilc_sim.simulation import ArmSimulation


class SimNode(Node):
    """One simulated arm; its parameters are the `/**` and `etilc_sim` tables. The hold of
    commands is `etilc_ros.control.hold.ArmHold`; the node turns messages into its calls."""

    def __init__(self, *, intra: IntraProcessLink | None = None, **kwargs: object) -> None:
        """`intra`: the link of a stack composed in one process (`etilc_ros/nodes/intra.py`)."""
        super().__init__(names.SIM_NODE, **kwargs)  # type: ignore[arg-type]
        self.intra = intra
        self.shared = build_shared(declare_table(self, SHARED_PARAMS, SHARED))
        self.config = build_sim(declare_table(self, SIM_PARAMS, SIM), self.shared)
        self.lockstep = self.config.mode == "lockstep"
        self.joint_names = list(self.shared.joint_names)
        sim = ArmSimulation(self.config.arm, self.config.integrator, self.config.disturbance)
        q0, dq0 = self.config.initial_state.draw(0, 0)
        sim.reset(q0, dq0, self.config.disturbance.phases(0, 0))
        self.hold = ArmHold(sim, n_ticks=self.shared.grid.n_ticks, dt_s=self.shared.grid.dt_s,
                            effort_limit=self.shared.limits.effort_nm,  # the arm refuses (and counts) efforts beyond
                            lockstep=self.lockstep, watchdog_timeout_s=self.config.watchdog_timeout_s,
                            start_ns=self.get_clock().now().nanoseconds, linked=intra is not None,
                            publish=self.publish_state, finished=self.publish_loop_stats)
        self.rejections = RejectionCounter(log=self.get_logger().warning)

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
        self.reset_state_pub = self.create_publisher(JointState, names.SIM_RESET_STATE, RESET_STATE_QOS)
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
            self.create_timer(REPUBLISH_CHECK_S, self.hold.republish_check, clock=steady_clock())
        else:
            # The loop is paced by `spin_with`; the timer serves an executor spun by others.
            self.tick_timer = self.create_timer(self.shared.grid.dt_s, self.on_tick)
        self.create_timer(DIAGNOSTICS_PERIOD_S, self.publish_diagnostics, clock=steady_clock())
        self.publish_state()
        self.get_logger().info(
            f"simulated arm ready: {self.config.mode}, dt {self.shared.grid.dt_s:g} s, "
            f"command on {arm.command_topic} ({'stamped' if arm.command_stamped else 'unstamped'})"
        )

    # -- publishing ------------------------------------------------------------------------
    def publish_state(self) -> None:
        hold = self.hold
        if self.publish_clock is not None:
            self.publish_clock(clock_bytes(hold.stamp_ns))
        sim = hold.sim
        raw = self.state_writer.pack(hold.stamp_ns, sim.q.tolist(), sim.dq.tolist(), hold.applied.tolist())
        hold.note_published(time.monotonic())
        self.publish_loop(raw)

    def publish_diagnostics(self) -> None:
        # `published` moves while the arm publishes states, held or running: the trial manager's
        # progress marker (a held arm's stamp stands still, and in lockstep so does a running arm's
        # whose controller is frozen; that is the controller's fault, not the arm's)
        hold = self.hold
        values = {"phase": hold.phase, "stamp_ns": hold.stamp_ns, "published": hold.states_published,
                  "trials": hold.trials}
        text = f"{hold.phase}, {self.rejections.total} rejected"
        self.diag_pub.publish(node_diagnostics(names.SIM_NODE, hold.stamp_ns, text, values, self.rejections))

    def publish_loop_stats(self, values: dict[str, object]) -> None:
        """At T: the loop statistics of the trial."""
        text = f"trial {values['trial']}: {values['ticks']} ticks, {values['late']} late"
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
        self.hold.command_took(time.perf_counter() - started)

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
        """The hold keeps the command, or says why not (counted)."""
        try:
            self.hold.accept(stamp_ns, effort)
        except RejectedMessage as err:
            self.rejections.reject("command", err)

    # -- the loop --------------------------------------------------------------------------
    def on_tick(self, due: int | None = None, late_s: float = 0.0) -> None:
        """A tick of the realtime loop: from `pace` (`due` grid instants passed, `late_s` after the
        last), or from the fallback timer (None: the schedule judges by the clock)."""
        self.hold.tick(self.get_clock().now().nanoseconds, due, int(late_s * 1e9))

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

    # -- reset -----------------------------------------------------------------------------
    def on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        refused = self.hold.refuse_reset()
        if refused:
            response.success = False
            response.message = refused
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
        self.hold.reset(q0, dq0, phases)
        # the new initial state, before the answer: the trial manager waits for a state showing it
        self.reset_state_pub.publish(joint_state(self.hold.reset_stamp_ns, self.joint_names, np.asarray(q0),
                                                 np.asarray(dq0), self.hold.applied))
        response.success = True
        response.message = f"{what}: q0={[float(v) for v in q0]} dq0={[float(v) for v in dq0]}"
        return response


def _deserialized(raw: bytes, kind: type) -> object:
    try:
        return deserialize_message(raw, kind)
    except Exception as err:  # noqa: BLE001 - whatever rclpy raises for bytes that are not a `kind`
        raise RejectedMessage(UNEXPECTED, f"not a {kind.__name__} ({len(raw)} bytes): {err}") from err


def pace(executor: rclpy.executors.Executor, period_s: float, on_tick: Callable[[int, float], None],
         done: Callable[[], bool], drain: Callable[[], int] | None = None) -> None:
    """Serve messages until each tick is due, then `on_tick(due, late_s)`, every `period_s`, until `done()`.

    The ticks stay on one grid of instants, `start + i period_s`, whatever happens, and this loop
    alone decides which of them a tick stands for: `due` instants have passed since the last
    tick (1 on time, or late within a period; more after a stall past whole periods, which
    skips them), and the tick runs `late_s` after the last of them. The next tick is the next
    instant of the grid, never a catch-up tick for an instant already counted. The states'
    stamps are on that grid (`etilc_ros.control.hold.TickSchedule`), so a tick on time
    publishes a state as young as its stamp says. (Restarting the schedule at the end of a
    stall, as this loop once did, shifted the ticks by a fraction of a period for good; and a
    schedule that judged the stall by its own clock while this loop ran the next instant at once
    counted that instant twice: its stamps then ran a period ahead of the wall clock, and every
    state and command looked a period younger than it was.) `etilc_ros/floor.py` paces its
    bare round trip with this same loop.
    """
    next_tick = time.monotonic()
    while rclpy.ok() and not done():
        if drain is not None:
            drain()  # what an in-process link queued: the state's answer comes at once
        now = time.monotonic()
        remaining = next_tick - now
        if remaining > 0.0:
            executor.spin_once(timeout_sec=remaining)
            continue
        due = 1 + int((now - next_tick) // period_s)
        last = next_tick + (due - 1) * period_s
        on_tick(due, now - last)
        next_tick = last + period_s


def main(args: Sequence[str] | None = None) -> int:
    return run_nodes([SimNode], args)


if __name__ == "__main__":
    raise SystemExit(main())

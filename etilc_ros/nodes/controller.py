"""ILC controller node: one of the four laws of the offline core on each joint state.

It knows the arm only through the arm contract (docs/architecture.md): `state.topic` (joints
taken by name), `command.topic` and its own regressor model (link lengths, gravity). The
per-iteration memory lives here. `start_iteration` arms the law (with `arm.reset: homing` it
first drives the arm to `arm.home_q_rad`); the next state received is sample 0 of iteration k.
Sample j is the state whose time since sample 0 is nearest j dt (a later state never takes an
earlier sample); the first state at or after T ends the iteration: the memory is committed,
checkpointed (`checkpoint_dir`), the idle command sent (`arm.idle`: zero effort, or hold: the
URDF's gravity torque plus damping, answering every state while no iteration runs), and the
iteration's result published with the controller's own loop statistics. The idle command is
also sent on abort and when the node shuts down. With `replay` (`etilc launch --replay DIR`) the
memory of `checkpoint_dir` is run with learning off: nothing is committed and no checkpoint is
written (`ControllerCore(learning=False)`).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Sequence

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.clock import ClockType
from rclpy.node import Node
from rclpy.serialization import deserialize_message, serialize_message
from rclpy.time import Time as RosTime
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from etilc_msgs_py import names
from etilc_msgs_py.convert import (
    UNEXPECTED,
    JointSelector,
    RejectedMessage,
    RejectionCounter,
    StateSample,
    node_diagnostics,
    status,
)
from etilc_msgs_py.wire import Float64ArrayWriter, JointStateReader, JointStateWriter, clock_ns
from etilc_msgs_py.qos import DIAGNOSTICS_QOS, LOOP_SUBSCRIPTION_QOS, REPORT_QOS, command_qos
from etilc_ros.config import build_controller, build_shared, make_law
from etilc_ros.control.checkpoint import CheckpointError, load_start_memory, save_checkpoint
from etilc_ros.control.controller import ARMED, HOMING, IDLE, RUNNING, ControllerCore, IterationFailed
from etilc_ros.control.loop_stats import ControllerLoopStats
from etilc_ros.laws import LawError
from etilc_ros.nodes.common import DIAGNOSTICS_PERIOD_S, declare_table, run_nodes, steady_clock
from etilc_ros.nodes.intra import IntraProcessLink
from etilc_ros.nodes.loop_guard import LoopGuard
from etilc_ros.params import CONTROLLER, CONTROLLER_PARAMS, LOOP_RELIABLE, SHARED, SHARED_PARAMS

__all__ = ["ARMED", "HOMING", "IDLE", "RUNNING", "ControllerLoopStats", "ControllerNode", "main"]

class ControllerNode(Node):
    """Parameters: the `/**` and `etilc_controller` tables. The per-sample logic is
    `etilc_ros.control.controller.ControllerCore`; the node reads states, calls it, publishes."""

    def __init__(self, *, intra: IntraProcessLink | None = None, **kwargs: object) -> None:
        """`intra`: the link of a stack composed in one process (`etilc_ros/nodes/intra.py`)."""
        super().__init__(names.CONTROLLER_NODE, **kwargs)  # type: ignore[arg-type]
        self.shared = build_shared(declare_table(self, SHARED_PARAMS, SHARED))
        self.config = build_controller(declare_table(self, CONTROLLER_PARAMS, CONTROLLER), self.shared)
        self.arm = self.shared.arm
        self.law = make_law(self.config, self.shared)
        # With wall-clock stamps, the age of a state when its command is published is measured.
        self.wall_stamps = not bool(self.get_parameter("use_sim_time").value)
        self.checkpoint_dir = Path(self.config.checkpoint_dir) if self.config.checkpoint_dir else None
        if self.config.replay and self.checkpoint_dir is None:
            raise CheckpointError("replay needs checkpoint_dir, the directory of the memory to replay")
        loaded = load_start_memory(self.law, self.shared, None if self.config.replay else self.checkpoint_dir,
                                   self.checkpoint_dir if self.config.replay else None)
        if loaded:
            self.get_logger().info(loaded)
        self.core = ControllerCore(self.shared, self.law, wall_stamps=self.wall_stamps, learning=not self.config.replay)
        self.loop = self.core.loop
        self.joint_names = list(self.shared.joint_names)
        self.selector = JointSelector(self.joint_names)
        self.rejections = RejectionCounter(log=self.get_logger().warning)
        self.states_total = 0  # every valid state received, in any phase: the arm's liveness marker

        # The loop's messages as CDR bytes (etilc_msgs_py/wire.py): rclpy's own conversion of a
        # JointState costs several times what the loop reads and writes of it.
        n = len(self.joint_names)
        self.state_reader = JointStateReader(self.joint_names)
        self.command_writer = JointStateWriter(self.joint_names, (0, 0, n)) if self.arm.command_stamped \
            else Float64ArrayWriter(n)
        self.last_command: bytes | None = None
        qos = command_qos(self.arm.command_reliable, bool(self.get_parameter(LOOP_RELIABLE).value))  # loop.reliable
        command_type = JointState if self.arm.command_stamped else Float64MultiArray
        self.command_pub = self.create_publisher(command_type, self.arm.command_topic, qos)
        self.result_pub = self.create_publisher(DiagnosticStatus, names.CONTROLLER_RESULT, REPORT_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, names.DIAGNOSTICS, DIAGNOSTICS_QOS)
        self.publish_loop = self.command_pub.publish  # the command: on DDS, or by the in-process link
        on_state = self.on_state_bytes
        self.linked_clock_ns: int | None = None  # linked lockstep: the simulator's /clock, by the link
        self._clock_set_ns = 0
        self.composed = intra is not None
        self.link = "ok" if self.composed else "not looked at yet"  # in one process the link is the process
        if intra is not None:
            intra.subscribe(names.CLOCK, self.on_linked_clock)
            intra.subscribe(self.arm.state_topic, self.on_state_bytes)
            self.publish_loop = intra.publisher(self.arm.command_topic, self.command_pub)
            on_state = intra.ignore_dds
        self.state_sub = self.create_subscription(JointState, self.arm.state_topic, on_state, LOOP_SUBSCRIPTION_QOS,
                                                  raw=True)
        self.guard = LoopGuard(self, self.state_sub, self.arm.state_topic, self.arm.command_topic)
        self.create_service(Trigger, names.CONTROLLER_START, self.on_start)
        self.create_service(Trigger, names.CONTROLLER_ABORT, self.on_abort)
        self.create_timer(DIAGNOSTICS_PERIOD_S, self.publish_diagnostics, clock=steady_clock())
        self.get_logger().info(
            f"law {self.law.name} ready at iteration {self.law.iteration}: state {self.arm.state_topic}, "
            f"command {self.arm.command_topic} ({'stamped' if self.arm.command_stamped else 'unstamped'}, "
            f"{'reliable' if self.arm.command_reliable else 'best effort'}), reset {self.arm.reset}"
        )

    # -- services --------------------------------------------------------------------------
    def on_start(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        if self.core.phase != IDLE:
            response.success = False
            response.message = f"a trial is running: iteration {self.core.iteration} is {self.core.phase}"
            return response
        response.success = True
        response.message = self.core.arm()
        return response

    def on_abort(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        was = self.core.phase
        if was == IDLE:
            self.abort("abort requested")
        else:  # a running iteration (or homing) stopped by hand: say so to whoever waits for its result
            self.fail("abort requested")
        response.success = True
        response.message = f"aborted ({was}); {'the gravity hold' if self.core.hold else 'zero effort'} commanded"
        return response

    def fail(self, reason: str) -> None:
        """Stop the iteration (or the homing) on what makes going on unsafe: zero effort, and a
        result saying why."""
        k = self.core.iteration
        self.abort(reason)
        values = {"k": k, "law": self.law.name, "status": "aborted", "reason": reason}
        self.result_pub.publish(status(names.CONTROLLER_NODE, f"iteration {k} aborted: {reason}", values, 2))

    def abort(self, reason: str) -> None:
        self.publish_command(self.core.last_stamp_ns, self.core.abort())
        if self.core.left != IDLE:
            self.get_logger().warning(f"iteration {self.core.iteration} aborted: {reason}")

    def on_shutdown(self) -> None:
        """Leave the arm with the idle command (a forward_command_controller holds the last command):
        zero effort, or with `arm.idle: hold` the gravity torque at the last state."""
        what = "zero effort" if not self.core.hold else "the gravity hold"
        try:
            self.publish_command(self.core.last_stamp_ns, self.core.idle_command(self.core.q, np.zeros(len(self.joint_names))))
        except Exception as err:  # noqa: BLE001 - the context may already be gone
            self.get_logger().error(f"could not command {what} at shutdown: {err}")
            return
        self.get_logger().info(f"shutdown: {what} commanded")
        time.sleep(0.05)  # let a reliable writer hand the sample over before the node goes

    # -- the loop --------------------------------------------------------------------------
    def publish_command(self, stamp_ns: int, tau: list[float]) -> None:
        """Command `tau` answering the state stamped `stamp_ns`."""
        self.publish_loop(self.command(stamp_ns, tau))

    def command(self, stamp_ns: int, values: list[float]) -> bytes:
        """The serialized command for `values` (a JointState stamped `stamp_ns` with efforts only,
        or a Float64MultiArray), ready to publish; it becomes `last_command`."""
        if self.arm.command_stamped:
            self.last_command = self.command_writer.pack(stamp_ns, (), (), values)  # type: ignore[call-arg]
        else:
            self.last_command = self.command_writer.pack(values)  # type: ignore[call-arg]
        return self.last_command

    def on_joint_state(self, msg: JointState) -> None:
        """`on_state_bytes` for a message object (tests drive the callback by hand with these)."""
        self.on_state_bytes(bytes(serialize_message(msg)))

    def on_linked_clock(self, raw: bytes) -> None:
        """Linked lockstep: the simulator's /clock by the link (DDS carries it only for others).
        The stamp check reads it as it comes; the node's ROS clock follows every 10 ms of sim
        time (setting it costs about what reading it does)."""
        now_ns = clock_ns(raw)
        self.linked_clock_ns = now_ns
        if now_ns - self._clock_set_ns >= 10_000_000 or now_ns < self._clock_set_ns:
            self._clock_set_ns = now_ns
            self.get_clock().set_ros_time_override(RosTime(nanoseconds=now_ns, clock_type=ClockType.ROS_TIME))

    def read_state(self, raw: bytes) -> StateSample:
        """The state in `raw`: by the reader's fast path, else deserialized and checked the slow way,
        which names what is wrong (`RejectedMessage`); a state that passes teaches the reader its layout."""
        read = self.state_reader.read(raw)
        if read is not None:
            stamp_ns, q, dq = read
            return StateSample(stamp_ns, np.array(q), np.array(dq))
        try:
            msg = deserialize_message(raw, JointState)
        except Exception as err:  # noqa: BLE001 - whatever rclpy raises for bytes that are not a JointState
            raise RejectedMessage(UNEXPECTED, f"not a sensor_msgs/JointState ({len(raw)} bytes): {err}") from err
        sample = self.selector.sample(msg)
        self.state_reader.learn(raw)
        return sample

    def on_state_bytes(self, raw: bytes) -> None:
        """A state in, a command out. Per sample, in this order: the message's checks (names,
        lengths, finite values, one publisher per loop topic), the core's `on_state` (stamp skew,
        the sample index, the law, the torque's checks, effort and rate limits), the command's
        bytes, `publish`; after it, the core's bookkeeping (`record`). docs/per_sample.md lists
        what each costs."""
        core = self.core
        if core.phase == IDLE:
            self.states_total += 1
            if core.hold:
                self.hold_idle(raw)
            return
        started = time.perf_counter()
        try:
            sample = self.read_state(raw)
        except RejectedMessage as err:
            self.rejections.reject("joint state", err)
            return
        self.states_total += 1
        if self.wall_stamps:
            now_ns = time.time_ns()
        else:
            now_ns = self.linked_clock_ns if self.linked_clock_ns is not None else self.get_clock().now().nanoseconds
        stranger, ends = self.guard.check()
        if stranger:  # nothing of a stranger reaches the law; the iteration ends once it is named
            self.rejections.reject("joint state", RejectedMessage(UNEXPECTED, stranger))
            if ends:
                self.fail(stranger)
            return
        try:
            values = core.on_state(sample.stamp_ns, sample.q, sample.dq, now_ns)
        except RejectedMessage as err:
            self.rejections.reject("joint state", err)
            return
        except LawError as err:
            self.rejections.reject("joint state", RejectedMessage(UNEXPECTED, str(err)))
            return
        except IterationFailed as err:
            if err.kind:
                self.rejections.reject("joint state", RejectedMessage(err.kind, err.reason))
            self.fail(err.reason)
            return
        if values is None:
            return
        command = self.command(sample.stamp_ns, values)
        computed = time.perf_counter()
        self.publish_loop(command)
        if not core.sampled:  # homing, or a repeated state answered again
            return
        published = time.perf_counter()
        # -- after the command left: bookkeeping
        age_ns = time.time_ns() - sample.stamp_ns if self.wall_stamps else None
        core.record(computed - started, age_ns, published - computed, time.perf_counter() - started)
        if core.finished:
            self.end_iteration()

    def hold_idle(self, raw: bytes) -> None:
        """`arm.idle: hold` while no iteration runs: each state answered with the gravity hold."""
        try:
            sample = self.read_state(raw)
        except RejectedMessage:
            return  # counted once an iteration reads such states; the hold keeps the last command
        self.core.q, self.core.dq = sample.q, sample.dq
        self.publish_command(sample.stamp_ns, self.core.idle_command(sample.q, sample.dq))

    def end_iteration(self) -> None:
        """The core commits iteration k (or drops it, when invalid); checkpoint, and the result."""
        out = self.core.end_iteration()
        if out.reason:
            self.get_logger().warning(f"iteration {out.k} invalid, not committed: {out.reason}")
        saved = ""
        if self.checkpoint_dir is not None and out.valid and self.core.learning:
            saved = str(save_checkpoint(self.law, self.checkpoint_dir, self.shared))
        values = {**self.core.result_values(out), "rejected": self.rejections.total, "checkpoint": saved}
        text = f"iteration {out.k}: J={out.j:.6g} rad, max|tau|={out.max_abs_tau:.4g} N m"
        self.result_pub.publish(status(names.CONTROLLER_NODE, text, values))

    def publish_diagnostics(self) -> None:
        if self.core.phase == IDLE and not self.composed:  # the graph query (~90 us) never inside an iteration
            self.link = self.guard.link_problem(self.command_pub) or "ok"
        values = {"phase": self.core.phase, "iteration": self.core.iteration, "sample": self.core.last_j,
                  "states": self.states_total, "expired": self.loop.expired, "link": self.link}
        text = f"{self.core.phase}, iteration {self.core.iteration}"
        self.diag_pub.publish(node_diagnostics(names.CONTROLLER_NODE, self.core.last_stamp_ns, text, values,
                                               self.rejections))


def main(args: Sequence[str] | None = None) -> int:
    return run_nodes([ControllerNode], args)


if __name__ == "__main__":
    raise SystemExit(main())

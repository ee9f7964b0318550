"""ILC controller node: one of the four laws of the offline core on each joint state.

It knows the arm only through the arm contract (docs/architecture.md): `state.topic` (joints
taken by name), `command.topic` and its own regressor model (link lengths, gravity). The
per-iteration memory lives here. `start_iteration` arms the law (with `arm.reset: homing` it
first drives the arm to `arm.home_q_rad`); the next state received is sample 0 of iteration k.
Sample j is the state whose time since sample 0 is nearest j dt (a later state never takes an
earlier sample); the first state at or after T ends the iteration: the memory is committed,
checkpointed (`checkpoint_dir`), zero effort commanded, and the iteration's result published
with the controller's own loop statistics. Zero effort is also commanded on abort and when
the node shuts down.
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Sequence

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.clock import ClockType
from rclpy.expand_topic_name import expand_topic_name
from rclpy.node import Node
from rclpy.serialization import deserialize_message, serialize_message
from rclpy.time import Time as RosTime
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from etilc_msgs_py import names
from etilc_msgs_py.convert import (
    NON_FINITE,
    STALE,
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
from etilc_ros.laws import IterationMemory, LawError
from etilc_ros.metrics import (
    IterationMetrics,
    count_by_phase,
    encode_counts,
    encode_micros,
    max_by_phase,
    percentile_or_nan,
    phase_bin_count,
    proof_figures,
    resident_memory_kb,
)
from etilc_ros.nodes.common import DIAGNOSTICS_PERIOD_S, declare_table, run_nodes, steady_clock
from etilc_ros.nodes.intra import IntraProcessLink
from etilc_ros.params import CONTROLLER, CONTROLLER_PARAMS, LOOP_RELIABLE, SHARED, SHARED_PARAMS

IDLE, ARMED, HOMING, RUNNING = "idle", "armed", "homing", "running"
GRAPH_CHECK_EVERY = 10  # samples between two graph queries of the loop's topics (docs/safety.md)
# How long a stranger's node name is waited for before the iteration ends naming what the graph
# knows (discovery of a node's name can take seconds on a loaded machine); its states, and every
# other on the topic, are rejected meanwhile.
STRANGER_NAME_WAIT_S = 10.0


class ControllerNode(Node):
    """Parameters: the `/**` and `etilc_controller` tables."""

    def __init__(self, *, intra: IntraProcessLink | None = None, **kwargs: object) -> None:
        """`intra`: the link of a stack composed in one process (`etilc_ros/nodes/intra.py`)."""
        super().__init__(names.CONTROLLER_NODE, **kwargs)  # type: ignore[arg-type]
        self.shared = build_shared(declare_table(self, SHARED_PARAMS, SHARED))
        self.config = build_controller(declare_table(self, CONTROLLER_PARAMS, CONTROLLER), self.shared)
        self.arm = self.shared.arm
        self.law = make_law(self.config, self.shared)
        self.metrics = IterationMetrics(self.shared.reference, self.shared.t_eps_s)
        self.joint_names = list(self.shared.joint_names)
        self.selector = JointSelector(self.joint_names)
        self.zero = np.zeros(len(self.joint_names))
        self.effort_limit = np.asarray(self.shared.limits.effort_nm)
        self.rate_step = self.shared.limits.rate_nm_per_s * self.shared.grid.dt_s
        # the limits as floats, for the per-sample clip (a handful of joints: no numpy calls)
        self._limits = [(-float(limit), float(limit)) for limit in self.effort_limit]
        self._last_effort = [0.0] * len(self.joint_names)  # what the arm was last commanded (the rate limit's start)
        self.grid = self.shared.grid
        self.dt = self.grid.dt_s
        self.n_ticks = self.shared.grid.n_ticks
        self.rejections = RejectionCounter(log=self.get_logger().warning)
        self.phase = IDLE
        self.loop = ControllerLoopStats()
        self.states_total = 0  # every valid state received, in any phase: the arm's liveness marker
        # With wall-clock stamps, the age of a state when its command is published is measured.
        self.wall_stamps = not bool(self.get_parameter("use_sim_time").value)
        self.max_skew_ns = self.arm.max_stamp_skew_s * 1e9
        self.max_age_ns = self.arm.max_age_samples * self.dt * 1e9
        self.stranger_since = math.inf  # when a second publisher was first seen in the loop
        self.homing_deadline = 0.0
        self.t0_ns = 0
        self.q0 = self.dq0 = self.zero
        self.last_j = -1
        self.last_stamp_ns = 0
        self.checkpoint_dir = Path(self.config.checkpoint_dir) if self.config.checkpoint_dir else None
        if self.checkpoint_dir is not None:
            self.resume_from_checkpoint()

        # The loop's messages as CDR bytes (etilc_msgs_py/wire.py): rclpy's own conversion of a
        # JointState costs several times what the loop reads and writes of it.
        n = len(self.joint_names)
        self.state_reader = JointStateReader(self.joint_names)
        self.command_writer = JointStateWriter(self.joint_names, (0, 0, n)) if self.arm.command_stamped \
            else Float64ArrayWriter(n)
        self.last_command: bytes | None = None  # answers a repeated state
        qos = command_qos(self.arm.command_reliable, bool(self.get_parameter(LOOP_RELIABLE).value))  # loop.reliable
        command_type = JointState if self.arm.command_stamped else Float64MultiArray
        self.command_pub = self.create_publisher(command_type, self.arm.command_topic, qos)
        self.result_pub = self.create_publisher(DiagnosticStatus, names.CONTROLLER_RESULT, REPORT_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, names.DIAGNOSTICS, DIAGNOSTICS_QOS)
        self.publish_loop = self.command_pub.publish  # the command: on DDS, or by the in-process link
        on_state = self.on_state_bytes
        self.linked_clock_ns: int | None = None  # linked lockstep: the simulator's /clock, by the link
        self._clock_set_ns = 0
        if intra is not None:
            intra.subscribe(names.CLOCK, self.on_linked_clock)
            intra.subscribe(self.arm.state_topic, self.on_state_bytes)
            self.publish_loop = intra.publisher(self.arm.command_topic, self.command_pub)
            on_state = intra.ignore_dds
        self.state_sub = self.create_subscription(JointState, self.arm.state_topic, on_state, LOOP_SUBSCRIPTION_QOS,
                                                  raw=True)
        self.graph_countdown = 0  # samples to the next graph check (more_than_one_publisher)
        # the loop's two topics, fully qualified once (count_publishers expands and validates per call)
        self.loop_topics = tuple(expand_topic_name(topic, self.get_name(), self.get_namespace())
                                 for topic in (self.arm.state_topic, self.arm.command_topic))
        self.create_service(Trigger, names.CONTROLLER_START, self.on_start)
        self.create_service(Trigger, names.CONTROLLER_ABORT, self.on_abort)
        self.create_timer(DIAGNOSTICS_PERIOD_S, self.publish_diagnostics, clock=steady_clock())
        self.get_logger().info(
            f"law {self.law.name} ready at iteration {self.law.iteration}: state {self.arm.state_topic}, "
            f"command {self.arm.command_topic} ({'stamped' if self.arm.command_stamped else 'unstamped'}, "
            f"{'reliable' if self.arm.command_reliable else 'best effort'}), reset {self.arm.reset}"
        )

    # -- memory ----------------------------------------------------------------------------
    def checkpoint_path(self) -> Path:
        assert self.checkpoint_dir is not None
        return self.checkpoint_dir / f"{self.law.name}_memory.npz"

    def resume_from_checkpoint(self) -> None:
        path = self.checkpoint_path()
        if path.exists():
            self.law.load_memory(IterationMemory.load(path))
            self.get_logger().info(f"resumed from {path} at iteration {self.law.iteration}")

    # -- services --------------------------------------------------------------------------
    def on_start(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        if self.phase != IDLE:
            response.success = False
            response.message = f"a trial is running: iteration {self.law.iteration} is {self.phase}"
            return response
        response.success = True
        # Work that would otherwise fall on sample 0: the law's grid-wide preparation, and freeing
        # the last iteration's per-sample statistics (tens of thousands of floats, about 1 ms)
        self.law.prepare_iteration()
        self.metrics.reset()
        self.loop.reset()
        if self.arm.homing is not None:
            self.phase = HOMING
            self.homing_deadline = time.monotonic() + self.arm.homing.timeout_s
            response.message = (f"homing to {list(self.arm.homing.home_q_rad)}; iteration {self.law.iteration} "
                                f"starts at the first state within tolerance")
        else:
            self.phase = ARMED
            response.message = f"iteration {self.law.iteration} starts at the next joint state"
        return response

    def on_abort(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        was = self.phase
        if was == IDLE:
            self.abort("abort requested")
        else:  # a running iteration (or homing) stopped by hand: say so to whoever waits for its result
            self.fail("abort requested")
        response.success = True
        response.message = f"aborted ({was}); zero effort commanded"
        return response

    def fail(self, reason: str) -> None:
        """Stop the iteration (or the homing) on what makes going on unsafe: zero effort, and a
        result saying why."""
        k = self.law.iteration
        self.abort(reason)
        values = {"k": k, "law": self.law.name, "status": "aborted", "reason": reason}
        self.result_pub.publish(status(names.CONTROLLER_NODE, f"iteration {k} aborted: {reason}", values, 2))

    def abort(self, reason: str) -> None:
        if self.law.active:
            self.law.abort_iteration()
        was, self.phase = self.phase, IDLE
        self.publish_command(self.last_stamp_ns, self.zero)
        if was != IDLE:
            self.get_logger().warning(f"iteration {self.law.iteration} aborted: {reason}")

    def on_shutdown(self) -> None:
        """Leave the arm with zero effort (a forward_command_controller holds the last command)."""
        try:
            self.publish_command(self.last_stamp_ns, self.zero)
        except Exception as err:  # noqa: BLE001 - the context may already be gone
            self.get_logger().error(f"could not command zero effort at shutdown: {err}")
            return
        self.get_logger().info("shutdown: zero effort commanded")
        time.sleep(0.05)  # let a reliable writer hand the sample over before the node goes

    # -- the loop --------------------------------------------------------------------------
    def publish_command(self, stamp_ns: int, tau: np.ndarray | list[float]) -> None:
        """Command `tau` answering the state stamped `stamp_ns`."""
        self.publish_loop(self.command(stamp_ns, tau))

    def command(self, stamp_ns: int, tau: np.ndarray | list[float]) -> bytes:
        """The serialized command for `tau` (a JointState stamped `stamp_ns` with efforts only, or
        a Float64MultiArray), ready to publish; it becomes `last_command`."""
        values = tau.tolist() if isinstance(tau, np.ndarray) else tau
        self._last_effort = values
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

    def checked_sample(self, raw: bytes) -> StateSample:
        """A state outside the reader's fast path: deserialized and checked the slow way, which
        names what is wrong (`RejectedMessage`); a state that passes teaches the reader its layout."""
        try:
            msg = deserialize_message(raw, JointState)
        except Exception as err:  # noqa: BLE001 - whatever rclpy raises for bytes that are not a JointState
            raise RejectedMessage(UNEXPECTED, f"not a sensor_msgs/JointState ({len(raw)} bytes): {err}") from err
        sample = self.selector.sample(msg)
        self.state_reader.learn(raw)
        return sample

    def on_state_bytes(self, raw: bytes) -> None:
        """A state in, a command out. Per sample, in this order: the message's checks (names,
        lengths, finite values, stamp skew, one publisher per loop topic), the sample index, the
        law, the torque's checks (finite, abort bound, effort and rate limits), the command's
        bytes, `publish`; after it, the bookkeeping (metrics, loop statistics). docs/per_sample.md
        lists what each costs."""
        if self.phase == IDLE:
            self.states_total += 1
            return
        started = time.perf_counter()
        read = self.state_reader.read(raw)
        if read is not None:
            stamp_ns, q, dq = read
            sample = StateSample(stamp_ns, np.array(q), np.array(dq))
        else:
            try:
                sample = self.checked_sample(raw)
            except RejectedMessage as err:
                self.rejections.reject("joint state", err)
                return
        self.states_total += 1
        if self.wall_stamps:
            now_ns = time.time_ns()
        else:
            now_ns = self.linked_clock_ns if self.linked_clock_ns is not None else self.get_clock().now().nanoseconds
        if abs(sample.stamp_ns - now_ns) > self.max_skew_ns:
            self.rejections.reject("joint state", RejectedMessage(
                STALE, f"stamp {sample.stamp_ns} is {(sample.stamp_ns - now_ns) * 1e-9:+.3f} s from the controller's "
                       f"clock (state.max_stamp_skew_s = {self.arm.max_stamp_skew_s:g})"))
            return
        if self.more_than_one_publisher():
            stranger = self.strangers()
            if stranger:  # nothing of a stranger reaches the law; the iteration ends once it is named
                self.rejections.reject("joint state", RejectedMessage(UNEXPECTED, stranger))
                if "UNKNOWN" not in stranger or time.monotonic() - self.stranger_since > STRANGER_NAME_WAIT_S:
                    self.fail(stranger)
                return
        self.stranger_since = math.inf
        if self.phase == HOMING:
            self.home(sample.stamp_ns, sample.q, sample.dq)
            return
        try:
            if self.phase == ARMED:
                if self.expired(sample.stamp_ns, now_ns):
                    return
                self.law.start_iteration(sample.q, sample.dq)
                self.t0_ns = sample.stamp_ns
                self.q0, self.dq0 = sample.q, sample.dq
                self.last_j = -1
                self.phase = RUNNING
            elif sample.stamp_ns == self.last_stamp_ns:
                self.loop.resent += 1  # the same state again (its command was lost): the same answer
                self.publish_loop(self.last_command)
                return
            elif sample.stamp_ns < self.last_stamp_ns:
                raise RejectedMessage(STALE, f"state {sample.stamp_ns} is older than the last one ({self.last_stamp_ns})")
            elif self.expired(sample.stamp_ns, now_ns):
                return
            j = self.grid.sample_after(sample.stamp_ns - self.t0_ns, self.last_j)
            law_started = time.perf_counter()
            tau = self.law.update(j * self.dt, self.dt, sample.q, sample.dq)
            law_s = time.perf_counter() - law_started
            values = tau.tolist()
            total = sum(values)
            if total - total != 0.0 and not all(map(math.isfinite, values)):  # NaN or inf in any joint
                detail = f"law gave a non-finite torque at sample {j}"
                self.rejections.reject("joint state", RejectedMessage(NON_FINITE, detail))
                self.fail(detail)
                return
            peak = max(map(abs, values))
            if peak > self.shared.max_tau_nm:
                self.last_stamp_ns = sample.stamp_ns
                self.fail(f"|tau| = {peak:.6g} N m at sample {j} exceeds abort.max_tau_nm = {self.shared.max_tau_nm:g}")
                return
        except RejectedMessage as err:
            self.rejections.reject("joint state", err)
            return
        except LawError as err:
            self.rejections.reject("joint state", RejectedMessage(UNEXPECTED, str(err)))
            return
        last_j, last_stamp_ns = self.last_j, self.last_stamp_ns
        self.last_j = j
        self.last_stamp_ns = sample.stamp_ns
        end = j == self.n_ticks
        command = self.command(sample.stamp_ns, self.zero.tolist() if end else self.limited_values(values))
        # (zero effort once the iteration is over)
        computed = time.perf_counter()
        self.publish_loop(command)
        published = time.perf_counter()
        # -- after the command left: bookkeeping
        age_ns = time.time_ns() - sample.stamp_ns if self.wall_stamps else None
        if last_j >= 0:
            self.loop.observe_gap(last_j + 1, j - last_j - 1, sample.stamp_ns - last_stamp_ns)
        self.metrics.observe(j * self.dt, sample.q, values)
        self.loop.observe_sample(j, computed - started, age_ns, age_ns is not None and age_ns > self.dt * 1e9,
                                 law_s=law_s, publish_s=published - computed,
                                 callback_s=time.perf_counter() - started)
        if end:
            self.end_iteration()

    def expired(self, stamp_ns: int, now_ns: int) -> bool:
        """Realtime: a state older than `state.max_age_samples` samples is not answered (counted as
        `expired`; its sample is one without a state). The arm has published a newer one by now,
        which the arm takes as the only current one; after a stall the transport still delivers
        the states it buffered, and answering them one by one would leave the loop behind."""
        if not self.wall_stamps or now_ns - stamp_ns <= self.max_age_ns:
            return False
        self.loop.expired += 1
        return True

    def more_than_one_publisher(self) -> bool:
        """Whether the loop may have a stranger in it (then `strangers` looks closer).

        Every sample: the publishers matched with our `state.topic` subscription, the ones whose
        states could reach the law (about 0.6 us). Every `GRAPH_CHECK_EVERY`-th sample also the
        graph's count on `state.topic` and `command.topic` (any type; a second controller shows
        only there), asked of rcl with the names expanded once (about 3 us; `count_publishers`
        takes about 4 us per topic). docs/safety.md says what the spacing costs."""
        if self.state_sub.get_publisher_count() > 1:
            return True
        self.graph_countdown -= 1
        if self.graph_countdown > 0:
            return False
        self.graph_countdown = GRAPH_CHECK_EVERY
        handle = self.handle
        with handle:
            return any(handle.get_count_publishers(topic) > 1 for topic in self.loop_topics)

    def strangers(self) -> str:
        """'' while the loop has one arm (one publisher on `state.topic`) and one controller (us,
        on `command.topic`); else why not, naming the topic and its publishers' nodes (a matched
        publisher the graph does not list yet is `_NODE_NAME_UNKNOWN_`, as the graph names an
        endpoint whose node it has not heard of)."""
        for topic in (self.arm.state_topic, self.arm.command_topic):
            nodes = sorted(f"{i.node_namespace.rstrip('/')}/{i.node_name}"
                           for i in self.get_publishers_info_by_topic(topic))
            if topic == self.arm.state_topic:
                nodes += ["/_NODE_NAME_UNKNOWN_"] * (self.state_sub.get_publisher_count() - len(nodes))
            if len(nodes) > 1:
                self.stranger_since = min(self.stranger_since, time.monotonic())
                return f"{topic} has {len(nodes)} publishers ({', '.join(nodes)}): the loop takes one arm and one controller"
        return ""

    def limited(self, tau: np.ndarray) -> np.ndarray:
        """`tau` within `limits.effort_nm` and the rate limit from the last command; a clip is
        counted (and makes the iteration invalid)."""
        return np.array(self.limited_values(np.asarray(tau, dtype=float).tolist()))

    def limited_values(self, tau: list[float]) -> list[float]:
        """`limited` on floats (finite values): `min(max(x, -L), L)`, then the same within
        `last +- rate_step`, as `np.clip` twice; `tau` itself when nothing was clipped."""
        step = self.rate_step
        out = []
        for x, (low, high), last in zip(tau, self._limits, self._last_effort):
            if x < low:  # comparisons: a third of min() and max()'s cost, the same result for finite x
                x = low
            elif x > high:
                x = high
            if x < last - step:
                x = last - step
            elif x > last + step:
                x = last + step
            out.append(x)
        if out != tau:
            self.loop.clamped += 1
            if not self.loop.first_clip:
                self.loop.first_clip = self.describe_clip(tau, out)
            return out
        return tau

    def describe_clip(self, tau: list[float], out: list[float]) -> str:
        """Which joint the first clip of an iteration cut, to what, and which limit did it."""
        for name, x, y, (_, high), last in zip(self.joint_names, tau, out, self._limits, self._last_effort):
            if x != y:
                limit = (f"limits.effort_nm {high:g}" if abs(x) > high else
                         f"limits.effort_rate_nm_per_s from the last command {last:.4g}")
                return f"first at sample {self.last_j}: {name} {x:.4g} -> {y:.4g} N m by {limit}"
        return ""

    def home(self, stamp_ns: int, q: np.ndarray, dq: np.ndarray) -> None:
        """arm.reset: homing: a joint-space PD move to the home pose, effort clipped per joint; once
        within tolerance, zero effort, and the next state is sample 0 of the iteration."""
        homing = self.arm.homing
        assert homing is not None
        error = q - np.asarray(homing.home_q_rad)
        self.last_stamp_ns = stamp_ns
        if np.all(np.abs(error) < homing.tolerance_rad) and np.all(np.abs(dq) < homing.tolerance_radps):
            self.publish_command(stamp_ns, self.zero)
            self.phase = ARMED
            return
        if time.monotonic() > self.homing_deadline:
            self.fail(f"homing did not reach arm.home_q_rad within arm.homing.timeout_s = {homing.timeout_s:g} s "
                      f"(|q - home| = {float(np.max(np.abs(error))):.3g} rad, |dq| = {float(np.max(np.abs(dq))):.3g} rad/s)")
            return
        bound = np.minimum(self.effort_limit, homing.max_effort_nm)
        effort = np.clip(-homing.kp * error - homing.kd * dq, -bound, bound)
        self.publish_command(stamp_ns, effort)

    def end_iteration(self) -> None:
        """Commit what iteration k learned, unless the iteration is invalid (a clipped command, or
        a run of bad samples: a stall teaches nothing); then it is dropped and run again."""
        k = self.law.iteration
        reason = self.loop.invalid_reason(self.shared.max_bad_samples)
        proof: dict[str, float | None] = {}
        if reason:
            self.law.abort_iteration()
            self.get_logger().warning(f"iteration {k} invalid, not committed: {reason}")
        else:
            self.law.end_iteration()
            proof = proof_figures(self.law).as_dict()  # what the proof of Theorem 1 tracks
        self.phase = IDLE
        saved = ""
        if self.checkpoint_dir is not None and not reason:
            saved = str(self.law.memory.save(self.checkpoint_path()))
        values = {
            "k": k,
            "law": self.law.name,
            "status": "done",
            "valid": not reason,
            "reason": reason,
            "J": self.metrics.j_k,
            "max_abs_tau": self.metrics.max_abs_tau,
            "samples": self.metrics.samples,
            "stamp0_ns": self.t0_ns,
            "q0": [float(v) for v in self.q0],
            "dq0": [float(v) for v in self.dq0],
            **self.loop.as_dict(),
            **self.loop.phases(self.dt, self.grid.period_s),
            "rejected": self.rejections.total,
            "checkpoint": saved,
            **{key: value for key, value in proof.items() if value is not None},
        }
        text = f"iteration {k}: J={self.metrics.j_k:.6g} rad, max|tau|={self.metrics.max_abs_tau:.4g} N m"
        self.result_pub.publish(status(names.CONTROLLER_NODE, text, values))

    def publish_diagnostics(self) -> None:
        values = {"phase": self.phase, "iteration": self.law.iteration, "sample": self.last_j, "states": self.states_total,
                  "expired": self.loop.expired}
        text = f"{self.phase}, iteration {self.law.iteration}"
        self.diag_pub.publish(node_diagnostics(names.CONTROLLER_NODE, self.last_stamp_ns, text, values, self.rejections))


class ControllerLoopStats:
    """What the controller measures of one iteration's loop, whatever the arm: samples that got
    no state (`missing`), the largest gap between state stamps, states answered again (`resent`),
    its own compute time (state received -> command published) and, with wall-clock stamps, the
    age of each state when its command left (`age`: the driver's stamp to our publish)."""

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self.missing = 0
        self.late = 0  # commands that left more than one sample after their state
        self.clamped = 0
        self.first_clip = ""  # the first clip of the iteration: joint, value, limit
        self.resent = 0
        self.expired = 0  # states older than state.max_age_samples when taken: not answered
        self.gap_max_ns = 0
        self.bad_run = 0  # consecutive samples without a state or answered late, now ...
        self.bad_run_max = 0  # ... and the longest
        self.compute_s: list[float] = []  # state in -> command ready to publish (our own work)
        self.publish_s: list[float] = []  # the publish call (the transport's share, as in the floor)
        self.callback_s: list[float] = []  # the whole callback, the bookkeeping after publish included
        self.law_s: list[float] = []  # the law's update alone
        self.age_ns: list[int] = []
        self.samples: list[int] = []  # the sample index of each answered state
        self.bad_samples: list[int] = []  # samples without a state or answered late (where in the iteration)

    def observe_gap(self, first: int, skipped: int, gap_ns: int) -> None:
        """Samples `first .. first + skipped - 1` got no state; `gap_ns` between the two stamps."""
        self.missing += skipped
        self.bad_run += skipped
        self.bad_samples.extend(range(first, first + skipped))
        if gap_ns > self.gap_max_ns:
            self.gap_max_ns = gap_ns

    def observe_sample(self, j: int, compute_s: float, age_ns: int | None, late: bool, *, law_s: float = math.nan,
                       publish_s: float = math.nan, callback_s: float = math.nan) -> None:
        """Sample `j` was answered: what it cost, its state's age when the command left, whether late."""
        self.samples.append(j)
        self.compute_s.append(compute_s)
        self.law_s.append(law_s)
        self.publish_s.append(publish_s)
        self.callback_s.append(callback_s)
        if age_ns is not None:
            self.age_ns.append(age_ns)
        self.bad_run_max = max(self.bad_run_max, self.bad_run)
        if late:
            self.late += 1
            self.bad_samples.append(j)
            self.bad_run += 1
            self.bad_run_max = max(self.bad_run_max, self.bad_run)
        else:
            self.bad_run = 0

    def invalid_reason(self, max_bad_samples: int) -> str:
        """Why the iteration must not be learned from, or ''."""
        if self.bad_run_max > max_bad_samples:
            expired = f", {self.expired} states expired (state.max_age_samples)" if self.expired else ""
            return (f"the controller saw {self.bad_run_max} consecutive samples without a state or answered late "
                    f"(trial.max_bad_samples = {max_bad_samples}{expired}): a stall, or a link too slow for the "
                    f"sample rate")
        if self.clamped:
            return f"{self.clamped} commands clipped to the effort limits ({self.first_clip})"
        return ""

    def phases(self, dt_s: float, period_s: float) -> dict[str, str]:
        """Where in the iteration the bad samples and the slowest callbacks fell (10 ms bins of
        trial time, `etilc_ros.metrics.PHASE_BIN_S`): the count of bad samples per bin, and the
        slowest callback and the oldest state (its age when the command left) of each bin."""
        n_bins = phase_bin_count(period_s)
        ages = [a * 1e-9 for a in self.age_ns] if len(self.age_ns) == len(self.samples) else []
        return {"bad_bins": encode_counts(count_by_phase(self.bad_samples, dt_s)),
                "callback_max_bins_us": encode_micros(max_by_phase(self.samples, self.callback_s, dt_s, n_bins)),
                "age_max_bins_us": encode_micros(max_by_phase(self.samples, ages, dt_s, n_bins)) if ages else ""}

    def as_dict(self) -> dict[str, float | int]:
        ages = np.asarray(self.age_ns, dtype=float) * 1e-9
        return {
            "states": len(self.compute_s),
            "missing": self.missing,
            "late_commands": self.late,
            "clamped": self.clamped,
            "bad_run_max": self.bad_run_max,
            "resent": self.resent,
            "expired": self.expired,
            "gap_max_s": self.gap_max_ns * 1e-9,
            "compute_p50_s": percentile_or_nan(self.compute_s, 50),
            "compute_p99_s": percentile_or_nan(self.compute_s, 99),
            "law_p50_s": percentile_or_nan(self.law_s, 50),
            "law_p99_s": percentile_or_nan(self.law_s, 99),
            "publish_p50_s": percentile_or_nan(self.publish_s, 50),
            "callback_p50_s": percentile_or_nan(self.callback_s, 50),
            "callback_p99_s": percentile_or_nan(self.callback_s, 99),
            "controller_rss_kb": resident_memory_kb(),
            "age_p50_s": percentile_or_nan(ages, 50),
            "age_p99_s": percentile_or_nan(ages, 99),
        }


def main(args: Sequence[str] | None = None) -> int:
    return run_nodes([ControllerNode], args)


if __name__ == "__main__":
    raise SystemExit(main())

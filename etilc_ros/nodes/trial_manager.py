"""Trial-manager node: runs N iterations and stops the arm when something goes wrong.

It talks to the arm only through the arm contract (docs/architecture.md). At the trial start it
waits for a state carrying `joint_names` on `state.topic`. Per iteration k it resets the arm
(`arm.reset`):
- `sim`: set the simulator's `reset.seed` / `reset.iteration` (its parameter service), call
  `/etilc_sim/reset`, take the new initial state from `/etilc_sim/reset_state` (the latched
  JointState the simulator publishes before it answers, stamped later than any state seen
  before the call), wait until a state stamped from then on shows it;
- `trigger`: call the std_srvs/Trigger `arm.reset_service` (a driver's home service);
- `homing`: nothing here; the controller drives the arm home before sample 0.
Then it calls `/etilc_controller/start_iteration`, waits for the controller's result (and, with
the simulator, its loop statistics), publishes `/etilc/iteration_report`, and goes on.

At start it publishes the motion in use, once, on `/etilc/reference` (a
trajectory_msgs/msg/JointTrajectory, transient local: a late `ros2 topic echo` or recorder gets
it): the reference's knots when it is a file's, else its samples every 10 ms and at T, with q_d,
dq_d, ddq_d (`etilc_ros.laws.reference_points`); `/etilc/trial_status` says which
(`reference_points`: knots or samples).

It aborts (controller abort: zero effort) when J_k passes `abort.max_j_rad`, when the controller
stopped an iteration (|tau| past `abort.max_tau_nm`, a failed homing, an abort by hand), when
the arm's reset fails, or when a node or the arm shows no progress on `/diagnostics` or does
not answer within `timeout_s`; it says why on `/etilc/trial_status`. Nothing here blocks: a
100 Hz timer advances the state machine.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.task import Future
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from etilc_msgs_py import names
from etilc_msgs_py.convert import (
    JointSelector,
    RejectedMessage,
    RejectionCounter,
    StateSample,
    joint_trajectory,
    node_diagnostics,
    parse_number,
    state_from_joint_state,
    status,
    status_values,
)
from etilc_msgs_py.qos import DIAGNOSTICS_QOS, LOOP_SUBSCRIPTION_QOS, REFERENCE_QOS, REPORT_QOS, RESET_STATE_QOS
from etilc_ros.config import build_shared, build_trial
from etilc_ros.control.trial import ABORT, AGAIN, after_iteration
from etilc_ros.laws.reference_points import reference_points
from etilc_ros.metrics import PHASE_BIN_S, decode_counts, decode_micros
from etilc_ros.nodes.common import DIAGNOSTICS_PERIOD_S, declare_table, run_nodes, steady_clock
from etilc_ros.params import SHARED, SHARED_PARAMS, TRIAL, TRIAL_PARAMS

OK, WARN, ERROR = 0, 1, 2
TIMER_PERIOD_S = 0.01  # the state machine's timer
SELF_STALL_S = 0.25  # a timer this much later than its period: the trial manager itself stalled
# A request that may be repeated (the simulator's reset parameters and reset) is sent again when
# not answered this long: rmw_fastrtps drops a response when the server has not matched the
# client's response reader yet ("failed to send response (timeout)"), as on a machine where
# discovery lags; the controller's start and an arm's own reset service are sent once
RESEND_S = 1.0
CONTROLLER_LOOP_KEYS = ("states", "missing", "late_commands", "clamped", "bad_run_max", "resent", "expired",
                        "start_passed_over", "gap_max_s",
                        "compute_p50_s", "compute_p99_s", "age_p50_s", "age_p99_s", "law_p50_s", "law_p99_s",
                        "publish_p50_s", "callback_p50_s", "callback_p99_s", "controller_rss_kb")
PROOF_KEYS = ("s_sq_integral", "theta_norm", "eta_norm")  # etilc_ros.metrics.ProofFigures
# where in the iteration (10 ms bins): the controller's bad samples, slowest callback and oldest state per bin
CONTROLLER_PHASE_KEYS = ("bad_bins", "callback_max_bins_us", "age_max_bins_us")
SIM_PHASE_KEYS = ("sim_late_bins",)  # the simulator's late samples per bin
REPORT_KEYS = ("law", "valid", "reason", "rerun", "J", "max_abs_tau", "samples", "rejected", "stamp0_ns", "q0", "dq0",
               *PROOF_KEYS, *CONTROLLER_LOOP_KEYS, *CONTROLLER_PHASE_KEYS)  # from the controller's result
SIM_LOOP_KEYS = ("ticks", "late", "held", "stale", "stale_behind_max", "watchdog", "answered", "unanswered", "latency_p50_s",
                 "latency_p99_s", "latency_max_s", "sim_command_p50_s", "sim_tick_p50_s", "sim_plant_p50_s", "sim_rss_kb")


def arm_side_lateness(loop: dict[str, str] | None) -> str:
    """What the simulator saw of an invalid iteration: its late samples (the same notion as the
    controller's: a command more than one sample after its state's stamp, seen where it arrives)
    and of them the steps that held the previous command; '' when it saw none late, or for an
    external arm. The controller sees only the way in (a state's age when its command leaves), so
    a link slow on the way back shows only here: when most samples were late, the note says so."""
    if not loop:
        return ""
    try:
        late, ticks = int(loop.get("late", 0)), int(loop.get("ticks", 0))
        held = int(loop["held"]) if loop.get("held", "") != "" else None
    except ValueError:
        return ""
    if ticks <= 0 or late <= 0:
        return ""
    note = f"; {names.SIM_NODE} saw {late} of its {ticks} samples late"
    if held is not None:
        note += f" ({held} of them held the previous command)"
    if late > ticks // 2:
        note += ": a link too slow for the sample rate, or a stalled loop"
    return note


@dataclass
class Pending:
    """A request: sent once its service is ready, answered into `on_done`, or timed out."""

    send: Callable[[], Future]
    ready: Callable[[], bool]
    deadline: float
    node: str
    what: str
    on_done: Callable[[object], None]
    future: Future | None = None
    timeout_reason: str = ""  # what a timeout means, when "<node> stopped answering" would mislead
    repeatable: bool = False  # sent again after RESEND_S without an answer (its answer may be lost)
    sent_at: float = 0.0


@dataclass
class Health:
    """What the trial manager last heard from a node on /diagnostics, and when its marker last moved."""

    heard: float
    moved: float
    marker: str = ""


@dataclass
class IterationState:
    k: int
    started: float
    q0: np.ndarray | None = None  # arm.reset: sim: the state the simulator reported on /etilc_sim/reset_state
    reset_stamp_ns: int = 0  # ... stamped: the states from then on show it
    reset_after_ns: int = -1  # the newest stamp seen before the reset was asked for: its reset state is later
    result: dict[str, str] | None = None
    loop: dict[str, str] | None = None  # the simulator's loop statistics (arm.driver: sim)
    running_since: float | None = None  # start_iteration answered


class TrialManagerNode(Node):
    """Parameters: the `/**` and `etilc_trial_manager` tables."""

    def __init__(self, **kwargs: object) -> None:
        super().__init__(names.TRIAL_MANAGER_NODE, **kwargs)  # type: ignore[arg-type]
        self.shared = build_shared(declare_table(self, SHARED_PARAMS, SHARED))
        self.config = build_trial(declare_table(self, TRIAL_PARAMS, TRIAL))
        self.arm = self.shared.arm
        self.with_sim = self.arm.driver == "sim"
        self.selector = JointSelector(self.shared.joint_names)
        self.state = "idle"
        self.iteration: IterationState | None = None
        self.pending: Pending | None = None
        self.waiting_for: str = ""  # "", "arm" (a first state with our joints), "link" (the controller's
        # link to the arm, both ways) or "reset state" (arm.reset: sim)
        self.state_deadline = 0.0
        self.names_seen: list[str] | None = None  # of the last state that lacked our joints
        self.retries = 0  # invalid runs of the current iteration
        self.reset_state: StateSample | None = None  # the last one on /etilc_sim/reset_state (arm.reset: sim)
        self.newest_stamp_ns = -1  # of the states and reset states seen in this trial
        self.controller_link: str | None = None  # the controller's last word on its link to the arm ("ok", or what is missing)
        # An iteration takes T of wall time when a driver runs the arm on its own clock (the simulator
        # may run in lockstep, as slow as the machine or the link makes it)
        self.wall_clock = self.arm.driver == "external"
        self.last_iteration = self.config.first_iteration + self.config.iterations  # runs k = first .. last - 1

        self.start_client = self.create_client(Trigger, names.CONTROLLER_START)
        self.abort_client = self.create_client(Trigger, names.CONTROLLER_ABORT)
        if self.arm.reset == "sim":
            self.sim_params = AsyncParameterClient(self, names.SIM_NODE)
            self.reset_client = self.create_client(Trigger, names.SIM_RESET)
            self.create_subscription(JointState, names.SIM_RESET_STATE, self.on_reset_state, RESET_STATE_QOS)
        elif self.arm.reset == "trigger":
            self.reset_client = self.create_client(Trigger, self.arm.reset_service)
        self.report_pub = self.create_publisher(DiagnosticStatus, names.ITERATION_REPORT, REPORT_QOS)
        self.status_pub = self.create_publisher(DiagnosticStatus, names.TRIAL_STATUS, REPORT_QOS)
        self.reference = reference_points(self.shared.reference, self.shared.grid)
        self.reference_pub = self.create_publisher(JointTrajectory, names.REFERENCE, REFERENCE_QOS)
        self.reference_pub.publish(joint_trajectory(self.shared.joint_names, self.reference.t, self.reference.q,
                                                    self.reference.dq, self.reference.ddq))
        # state.topic, only while waiting for the arm or a reset state; made now so that it is matched
        # with the arm's publisher before the trial starts
        self.state_sub = self.create_subscription(JointState, self.arm.state_topic, self.on_joint_state,
                                                  LOOP_SUBSCRIPTION_QOS)
        self.create_subscription(DiagnosticStatus, names.CONTROLLER_RESULT, self.on_result, REPORT_QOS)
        if self.with_sim:
            self.create_subscription(DiagnosticStatus, names.SIM_LOOP_STATS, self.on_loop_stats, REPORT_QOS)
        self.create_subscription(DiagnosticArray, names.DIAGNOSTICS, self.on_diagnostics, DIAGNOSTICS_QOS)
        self.health: dict[str, Health] = {}
        self.create_service(Trigger, names.TRIAL_START, self.on_start_trial)
        self.create_service(Trigger, names.TRIAL_ABORT, self.on_abort_trial)
        self.last_timer_s = time.monotonic()
        self.create_timer(TIMER_PERIOD_S, self.on_timer, clock=steady_clock())
        self.rejections = RejectionCounter(log=self.get_logger().warning)  # none so far; on /diagnostics from the start
        self.diag_pub = self.create_publisher(DiagnosticArray, names.DIAGNOSTICS, DIAGNOSTICS_QOS)
        self.create_timer(DIAGNOSTICS_PERIOD_S, self.publish_diagnostics, clock=steady_clock())
        self.publish_status(OK, "idle: call /etilc/start_trial")

    def publish_diagnostics(self) -> None:
        """Liveness for whoever watches the trial manager (the launcher): state, k, retries."""
        k = self.iteration.k if self.iteration else -1
        values = {"state": self.state, "k": k, "retries": self.retries, "beat": time.monotonic_ns()}
        self.diag_pub.publish(node_diagnostics(names.TRIAL_MANAGER_NODE, 0, f"{self.state}, iteration {k}", values,
                                               self.rejections))

    # -- status ----------------------------------------------------------------------------
    def publish_status(self, level: int, message: str, **values: object) -> None:
        k = self.iteration.k if self.iteration else -1
        self.status_pub.publish(
            status(names.TRIAL_MANAGER_NODE, message,
                   {"state": self.state, "k": k, "iterations": self.config.iterations,
                    "reference_points": "knots" if self.reference.knots else "samples", **values}, level)
        )

    # -- services --------------------------------------------------------------------------
    def on_start_trial(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        if self.state == "running":
            response.success = False
            response.message = "a trial is running"
            return response
        self.state = "running"
        self.reset_state, self.newest_stamp_ns = None, -1  # stamps are the arm's: it may have restarted
        self.publish_status(OK, f"waiting for the arm on {self.arm.state_topic}")
        self.wait_for_state("arm")
        response.success = True
        response.message = f"trial of {self.config.iterations} iterations, seed {self.config.seed}"
        return response

    def on_abort_trial(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        running = self.state == "running"
        if running:
            self.abort("abort requested")
        response.success = running
        response.message = "aborted" if running else f"no trial running ({self.state})"
        return response

    # -- the sequence ----------------------------------------------------------------------
    def request(
        self, send: Callable[[], Future], ready: Callable[[], bool], node: str, what: str,
        on_done: Callable[[object], None], timeout_reason: str = "", repeatable: bool = False,
    ) -> None:
        """Send when the server of `node` is discovered (a request sent earlier may be lost); a
        `repeatable` one again while it is not answered (`RESEND_S`), until the deadline."""
        self.pending = Pending(send, ready, time.monotonic() + self.config.timeout_s, node, what, on_done,
                               timeout_reason=timeout_reason, repeatable=repeatable)
        self.send_pending()

    def send_pending(self) -> None:
        pending = self.pending
        if pending is not None and pending.repeatable and pending.future is not None and not pending.future.done() \
                and time.monotonic() - pending.sent_at > RESEND_S:
            pending.future = None  # its answer is lost (or late): the answer to the request sent now is taken
        if pending is not None and pending.future is None and pending.ready():
            pending.sent_at = time.monotonic()
            pending.future = pending.send()
            # the answer is taken as it comes (the 10 ms timer only retries and times out)
            self.pending.future.add_done_callback(lambda _future: self.on_timer())

    def wait_for_state(self, what: str) -> None:
        self.waiting_for = what
        self.names_seen = None
        self.state_deadline = time.monotonic() + self.config.timeout_s
        if self.state_sub is None:
            self.state_sub = self.create_subscription(JointState, self.arm.state_topic, self.on_joint_state,
                                                  LOOP_SUBSCRIPTION_QOS)

    def wait_for_link(self) -> None:
        """The arm is heard here; the trial begins once the controller says it hears the arm and the
        arm takes its commands (`link: ok` on its /diagnostics): nothing is homed or started before."""
        if self.controller_link == "ok":
            if self.waiting_for == "link":
                waited = time.monotonic() - (self.state_deadline - self.config.timeout_s)
                self.get_logger().info(f"{names.CONTROLLER_NODE} linked to the arm after {waited:.2f} s")
            self.waiting_for = ""
            self.begin_iteration(self.config.first_iteration)
        elif self.waiting_for != "link":
            self.waiting_for = "link"
            self.state_deadline = time.monotonic() + self.config.timeout_s
            text = f"waiting for {names.CONTROLLER_NODE}'s link to the arm: {self.controller_link or 'nothing heard from it yet'}"
            self.get_logger().info(text)
            self.publish_status(OK, text)

    def begin_iteration(self, k: int) -> None:
        self.iteration = IterationState(k=k, started=time.monotonic())
        now = time.monotonic()
        watched = (names.SIM_NODE, names.CONTROLLER_NODE) if self.with_sim else (names.CONTROLLER_NODE,)
        self.health = {node: Health(heard=now, moved=now) for node in watched}
        self.publish_status(OK, f"iteration {k + 1}/{self.last_iteration}: resetting ({self.arm.reset})")
        if self.arm.reset == "sim":
            params = [Parameter("reset.mode", value="random"), Parameter("reset.seed", value=self.config.seed),
                      Parameter("reset.iteration", value=k)]
            self.request(lambda: self.sim_params.set_parameters(params), self.sim_params.services_are_ready,
                         names.SIM_NODE, f"{names.SIM_NODE} parameter service", self.after_params, repeatable=True)
        elif self.arm.reset == "trigger":
            service = self.arm.reset_service
            self.request(lambda: self.reset_client.call_async(Trigger.Request()), self.reset_client.service_is_ready,
                         "the arm", service, self.after_trigger,
                         timeout_reason=f"arm.reset_service {service} did not answer within {self.config.timeout_s:g} s"
                                        f" (is it offered?)")
        else:
            self.start_controller()

    def after_params(self, answer: object) -> None:
        failed = [r.reason for r in answer.results if not r.successful]  # type: ignore[attr-defined]
        if failed:
            self.abort(f"{names.SIM_NODE} refused the reset parameters: {failed}")
            return
        assert self.iteration is not None
        self.iteration.reset_after_ns = self.newest_stamp_ns
        self.request(lambda: self.reset_client.call_async(Trigger.Request()), self.reset_client.service_is_ready,
                     names.SIM_NODE, names.SIM_RESET, self.after_reset, repeatable=True)

    def after_reset(self, answer: object) -> None:
        assert self.iteration is not None
        if not answer.success:  # type: ignore[attr-defined]
            self.abort(f"{names.SIM_RESET} failed: {answer.message}")  # type: ignore[attr-defined]
            return
        self.wait_for_state("reset state")  # the simulator holds the arm there: wait to see it
        self.take_reset_state()

    def take_reset_state(self) -> None:
        """The iteration's q0: the reset state published for this reset (a later stamp than any
        seen before it was asked for; an earlier one is a former reset's, latched)."""
        it, reset = self.iteration, self.reset_state
        if it is not None and it.q0 is None and reset is not None and reset.stamp_ns > it.reset_after_ns:
            it.q0, it.reset_stamp_ns = reset.q, reset.stamp_ns

    def after_trigger(self, answer: object) -> None:
        if not answer.success:  # type: ignore[attr-defined]
            self.abort(f"arm.reset_service {self.arm.reset_service} failed: {answer.message}")  # type: ignore[attr-defined]
            return
        self.start_controller()

    def start_controller(self) -> None:
        self.request(lambda: self.start_client.call_async(Trigger.Request()), self.start_client.service_is_ready,
                     names.CONTROLLER_NODE, names.CONTROLLER_START, self.after_start)

    def after_start(self, answer: object) -> None:
        if not answer.success:  # type: ignore[attr-defined]
            self.abort(f"{names.CONTROLLER_START} failed: {answer.message}")  # type: ignore[attr-defined]
            return
        assert self.iteration is not None
        self.iteration.running_since = time.monotonic()
        self.publish_status(OK, f"iteration {self.iteration.k + 1}/{self.last_iteration}: running")

    def finish_iteration(self) -> None:
        it = self.iteration
        assert it is not None and it.result is not None
        values: dict[str, object] = {"k": it.k}
        for key in REPORT_KEYS:
            values[key] = it.result.get(key, "")
        for key in (*SIM_LOOP_KEYS, *SIM_PHASE_KEYS):
            values[key] = it.loop.get(key, "") if it.loop is not None else ""
        values["wall_s"] = time.monotonic() - it.started
        j_k = float(it.result["J"])
        valid = it.result.get("valid", "True") == "True"
        reason = str(it.result.get("reason", ""))
        # a stall may not repeat when the iteration runs again (a clip does), nor may what the arm saw late
        rerun = it.result.get("rerun", "True") == "True"
        if not valid:
            lateness = arm_side_lateness(it.loop)
            reason += lateness
            rerun = rerun or bool(lateness)
            values["reason"], values["rerun"] = reason, rerun
        text = f"iteration {it.k}: J={j_k:.6g} rad, max|tau|={float(it.result['max_abs_tau']):.4g} N m"
        if not valid:
            text += f", invalid: {reason}"
        self.report_pub.publish(status(names.TRIAL_MANAGER_NODE, text, values, OK if valid else WARN))
        self.retries = self.retries + 1 if not valid else 0
        verdict = after_iteration(it.k, j_k, reason if not valid else "", rerun, self.retries, self.shared.max_retries,
                                  self.config.max_j_rad)
        if verdict.action == ABORT:
            self.abort(verdict.reason)
            return
        if verdict.action == AGAIN:
            self.begin_iteration(it.k)  # its memory was not committed: the same k again
            return
        if it.k + 1 < self.last_iteration:
            self.begin_iteration(it.k + 1)
        else:
            self.state = "done"
            self.publish_status(OK, f"done: {self.config.iterations} iterations")

    def abort(self, reason: str) -> None:
        self.state = "aborted"
        self.pending = None
        self.waiting_for = ""
        self.drop_state_subscription()
        self.abort_client.call_async(Trigger.Request())  # the controller commands zero effort
        self.get_logger().error(f"trial aborted: {reason}")
        self.publish_status(ERROR, f"aborted: {reason}", reason=reason)

    # -- inputs ----------------------------------------------------------------------------
    def drop_state_subscription(self) -> None:
        if self.state_sub is not None:
            self.destroy_subscription(self.state_sub)
            self.state_sub = None

    def on_reset_state(self, msg: JointState) -> None:
        """/etilc_sim/reset_state: the state the simulator holds the arm at since its last reset."""
        try:
            sample = state_from_joint_state(msg, self.selector)
        except RejectedMessage as err:
            self.rejections.reject("reset state", err)
            return
        self.reset_state = sample
        self.newest_stamp_ns = max(self.newest_stamp_ns, sample.stamp_ns)
        if self.waiting_for == "reset state":
            self.take_reset_state()

    def on_joint_state(self, msg: JointState) -> None:
        if self.waiting_for in ("", "link") or self.state != "running":
            return
        try:
            sample = state_from_joint_state(msg, self.selector)
        except RejectedMessage:
            self.names_seen = list(msg.name)
            return
        self.newest_stamp_ns = max(self.newest_stamp_ns, sample.stamp_ns)
        if self.waiting_for == "arm":
            self.drop_state_subscription()
            self.wait_for_link()
            return
        it = self.iteration
        assert it is not None
        if it.q0 is None or sample.stamp_ns < it.reset_stamp_ns:
            return  # the reset state is not in yet, or this state left before the reset
        if np.allclose(sample.q, it.q0, rtol=0.0, atol=1e-12):
            self.waiting_for = ""
            self.drop_state_subscription()
            self.start_controller()

    def on_diagnostics(self, msg: DiagnosticArray) -> None:
        """Liveness: each node's /diagnostics, with a marker that moves while it works (the
        simulator's count of states published, held states included; the controller's count of
        states received, which moves while the arm publishes)."""
        now = time.monotonic()
        for s in msg.status:
            if s.name in (names.SIM_NODE, names.CONTROLLER_NODE):
                values = status_values(s)
                if s.name == names.CONTROLLER_NODE and "link" in values:
                    self.controller_link = values["link"]
                    if self.waiting_for == "link" and self.state == "running":
                        self.wait_for_link()
                marker = values.get("published", values.get("states", ""))
                health = self.health.setdefault(s.name, Health(heard=now, moved=now, marker=marker))
                health.heard = now
                if health.marker != marker:
                    health.moved, health.marker = now, marker

    def on_result(self, msg: DiagnosticStatus) -> None:
        if self.state == "running" and self.iteration is not None and self.pending is None:
            values = status_values(msg)
            if values.get("status") == "aborted":
                self.abort(f"{names.CONTROLLER_NODE}: {values.get('reason', msg.message)}")
                return
            if values.get("k") != str(self.iteration.k):
                self.abort(f"{names.CONTROLLER_NODE} ran iteration {values.get('k')}, the trial is at iteration "
                           f"{self.iteration.k}: its memory is not this trial's (first_iteration, checkpoint_dir)")
                return
            self.iteration.result = values
            self.maybe_finish()

    def on_loop_stats(self, msg: DiagnosticStatus) -> None:
        if self.state == "running" and self.iteration is not None and self.pending is None:
            self.iteration.loop = status_values(msg)
            self.maybe_finish()

    def maybe_finish(self) -> None:
        it = self.iteration
        if it is not None and it.result is not None and (it.loop is not None or not self.with_sim):
            self.finish_iteration()

    # -- the clock -------------------------------------------------------------------------
    def on_timer(self) -> None:
        now = time.monotonic()
        asleep = now - self.last_timer_s - TIMER_PERIOD_S
        self.last_timer_s = now
        if self.state != "running":
            return
        if asleep > SELF_STALL_S:
            self.credit(asleep)
        if self.pending is not None:
            self.send_pending()
            if self.pending.future is not None and self.pending.future.done():
                pending, self.pending = self.pending, None
                try:
                    answer = pending.future.result()  # type: ignore[union-attr]
                except Exception as err:  # noqa: BLE001 - a remote failure is reported, not raised
                    self.abort(f"{pending.what} failed: {err}")
                    return
                pending.on_done(answer)
            elif now > self.pending.deadline:
                self.abort(self.pending.timeout_reason or f"{self.pending.node} stopped answering: {self.pending.what} "
                           f"did not answer within {self.config.timeout_s:g} s")
            return
        if self.waiting_for:
            if now > self.state_deadline:
                self.abort(self.no_state_reason())
            return
        if self.iteration is not None:
            self.check_liveness(now)

    def credit(self, asleep_s: float) -> None:
        """The trial manager itself did not run for `asleep_s` (a loaded host, a stop): what the
        others sent meanwhile may still wait in its queue, so that time counts against nobody's
        deadline (else the first node looked at would be blamed for the watchdog's own stall)."""
        for health in self.health.values():
            health.heard += asleep_s
            health.moved += asleep_s
        if self.pending is not None:
            self.pending.deadline += asleep_s
        self.state_deadline += asleep_s
        self.get_logger().warning(f"the trial manager did not run for {asleep_s:.3f} s: deadlines moved by as much")

    def no_state_reason(self) -> str:
        topic, timeout = self.arm.state_topic, self.config.timeout_s
        if self.waiting_for == "link":
            return (f"{names.CONTROLLER_NODE} was not linked to the arm within {timeout:g} s: "
                    f"{self.controller_link or f'nothing from it on {names.DIAGNOSTICS}'}")
        sim = self.health.get(names.SIM_NODE)
        if self.with_sim and (sim is None or time.monotonic() - sim.heard > 2 * DIAGNOSTICS_PERIOD_S):
            return f"{names.SIM_NODE} stopped answering: nothing on {names.DIAGNOSTICS} while waiting for {topic}"
        if self.waiting_for == "reset state":
            if self.iteration is not None and self.iteration.q0 is None:
                return (f"{names.SIM_NODE} did not publish its new initial state on {names.SIM_RESET_STATE} within "
                        f"{timeout:g} s")
            return f"the arm did not report its new initial state on {topic} within {timeout:g} s"
        if self.names_seen is not None:
            return (f"no state on {topic} carries joint_names {list(self.shared.joint_names)} (it has "
                    f"{self.names_seen}): check joint_names")
        return f"no state on {topic} within {timeout:g} s: is the arm's driver running (arm.driver: {self.arm.driver})?"

    def check_liveness(self, now: float) -> None:
        """A node that went silent is blamed before one that only stopped moving: in lockstep a
        frozen controller also stops the simulator's clock, but the simulator still talks. The
        controller's marker is the arm's states: it stops when the arm stops publishing."""
        timeout = self.config.timeout_s
        for node, health in self.health.items():
            if now - health.heard > timeout:
                self.abort(f"{node} stopped answering (the node, or the network to it): nothing on "
                           f"{names.DIAGNOSTICS} for {timeout:g} s")
                return
        for node, health in self.health.items():
            if now - health.moved > timeout:
                if node == names.CONTROLLER_NODE:
                    self.abort(f"the arm stopped publishing {self.arm.state_topic}: no state for {timeout:g} s")
                else:
                    self.abort(f"{node} stopped answering: no progress on {names.DIAGNOSTICS} for {timeout:g} s")
                return
        it = self.iteration
        if self.wall_clock and it is not None and it.running_since is not None and it.result is None:
            limit = self.shared.grid.period_s + (self.arm.homing.timeout_s if self.arm.homing else 0.0) + timeout
            if now - it.running_since > limit:
                self.abort(f"iteration {it.k} did not end within {limit:g} s (T + timeout_s)")


def parse_report(values: dict[str, str]) -> dict[str, object]:
    """An iteration report as JSON-ready numbers (the summary's per-iteration entry)."""
    loop_keys = (*SIM_LOOP_KEYS, *CONTROLLER_LOOP_KEYS)
    out: dict[str, object] = {"k": int(values["k"]), "valid": values.get("valid", "True") == "True",
                              "reason": values.get("reason", ""), "rerun": values.get("rerun", "True") == "True",
                              "J": float(values["J"]),
                              "max_abs_tau": float(values["max_abs_tau"])}
    for key in PROOF_KEYS:  # null where the law has no such signal, as offline
        out[key] = float(values[key]) if values.get(key, "") != "" else None
    for key in ("q0", "dq0"):
        if values.get(key, "").startswith("["):
            out[key] = [float(v) for v in values[key].strip("[]").split(",") if v.strip()]
    out["loop"] = {key: parse_number(values[key]) for key in loop_keys if values.get(key, "") != ""}
    out["phases"] = {"bin_s": PHASE_BIN_S,
                     "bad": decode_counts(values.get("bad_bins", "")),
                     "sim_late": decode_counts(values.get("sim_late_bins", "")),
                     "callback_max_s": decode_micros(values.get("callback_max_bins_us", "")),
                     "age_max_s": decode_micros(values.get("age_max_bins_us", ""))}
    out["wall_s"] = float(values.get("wall_s", "nan"))
    return out


def main(args: Sequence[str] | None = None) -> int:
    return run_nodes([TrialManagerNode], args)


if __name__ == "__main__":
    raise SystemExit(main())

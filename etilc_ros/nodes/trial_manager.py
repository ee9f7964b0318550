"""Trial-manager node: runs N iterations and stops the arm when something goes wrong.

Per iteration k: set the simulator's `reset.seed` / `reset.iteration` (its parameter service),
call `/etilc_sim/reset`, wait until `/joint_states` shows the new initial state, call
`/etilc_controller/start_iteration`, then wait for the controller's result and the
simulator's loop statistics, merge them into `/etilc/iteration_report`, and go on.

It aborts (controller abort: zero effort; the arm's watchdog does the rest) when J_k passes
`abort.max_j_rad`, when the controller stopped an iteration for |tau| past `abort.max_tau_nm`
(checked where the torque is computed, every sample), or when a node shows no progress on
`/diagnostics` or does not answer a request within `timeout_s`; it says why on
`/etilc/trial_status`. Nothing here blocks: a 100 Hz timer advances the state machine.
"""

from __future__ import annotations

import re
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

from etilc_msgs_py import names
from etilc_msgs_py.convert import RejectedMessage, parse_number, state_from_joint_state, status, status_values
from etilc_msgs_py.qos import DIAGNOSTICS_QOS, LOOP_QOS, REPORT_QOS
from etilc_ros.config import build_shared, build_trial
from etilc_ros.nodes.common import declare_table, run_nodes, steady_clock
from etilc_ros.params import SHARED, SHARED_PARAMS, TRIAL, TRIAL_PARAMS

OK, WARN, ERROR = 0, 1, 2
_Q0 = re.compile(r"q0=\[([^\]]*)\]")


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
    q0: np.ndarray | None = None
    result: dict[str, str] | None = None
    loop: dict[str, str] | None = None


class TrialManagerNode(Node):
    """Parameters: the `/**` and `etilc_trial_manager` tables."""

    def __init__(self, **kwargs: object) -> None:
        super().__init__(names.TRIAL_MANAGER_NODE, **kwargs)  # type: ignore[arg-type]
        self.shared = build_shared(declare_table(self, SHARED_PARAMS, SHARED))
        self.config = build_trial(declare_table(self, TRIAL_PARAMS, TRIAL))
        self.joint_names = list(self.shared.joint_names)
        self.state = "idle"
        self.iteration: IterationState | None = None
        self.pending: Pending | None = None
        self.waiting_for_state = False
        self.state_deadline = 0.0

        self.sim_params = AsyncParameterClient(self, names.SIM_NODE)
        self.reset_client = self.create_client(Trigger, names.SIM_RESET)
        self.start_client = self.create_client(Trigger, names.CONTROLLER_START)
        self.abort_client = self.create_client(Trigger, names.CONTROLLER_ABORT)
        self.report_pub = self.create_publisher(DiagnosticStatus, names.ITERATION_REPORT, REPORT_QOS)
        self.status_pub = self.create_publisher(DiagnosticStatus, names.TRIAL_STATUS, REPORT_QOS)
        self.state_sub = None  # /joint_states, only while waiting for a reset state
        self.create_subscription(DiagnosticStatus, names.CONTROLLER_RESULT, self.on_result, REPORT_QOS)
        self.create_subscription(DiagnosticStatus, names.SIM_LOOP_STATS, self.on_loop_stats, REPORT_QOS)
        self.create_subscription(DiagnosticArray, names.DIAGNOSTICS, self.on_diagnostics, DIAGNOSTICS_QOS)
        self.health: dict[str, Health] = {}
        self.create_service(Trigger, names.TRIAL_START, self.on_start_trial)
        self.create_service(Trigger, names.TRIAL_ABORT, self.on_abort_trial)
        self.create_timer(0.01, self.on_timer, clock=steady_clock())
        self.publish_status(OK, "idle: call /etilc/start_trial")

    # -- status ----------------------------------------------------------------------------
    def publish_status(self, level: int, message: str, **values: object) -> None:
        k = self.iteration.k if self.iteration else -1
        self.status_pub.publish(
            status(names.TRIAL_MANAGER_NODE, message,
                   {"state": self.state, "k": k, "iterations": self.config.iterations, **values}, level)
        )

    # -- services --------------------------------------------------------------------------
    def on_start_trial(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        if self.state == "running":
            response.success = False
            response.message = "a trial is running"
            return response
        self.state = "running"
        self.begin_iteration(0)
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
        on_done: Callable[[object], None],
    ) -> None:
        """Send when the server of `node` is discovered (a request sent earlier may be lost)."""
        self.pending = Pending(send, ready, time.monotonic() + self.config.timeout_s, node, what, on_done)
        self.send_pending()

    def send_pending(self) -> None:
        if self.pending is not None and self.pending.future is None and self.pending.ready():
            self.pending.future = self.pending.send()

    def begin_iteration(self, k: int) -> None:
        self.iteration = IterationState(k=k, started=time.monotonic())
        now = time.monotonic()
        self.health = {node: Health(heard=now, moved=now) for node in (names.SIM_NODE, names.CONTROLLER_NODE)}
        self.publish_status(OK, f"iteration {k + 1}/{self.config.iterations}: resetting")
        params = [Parameter("reset.mode", value="random"), Parameter("reset.seed", value=self.config.seed),
                  Parameter("reset.iteration", value=k)]
        self.request(lambda: self.sim_params.set_parameters(params), self.sim_params.services_are_ready,
                     names.SIM_NODE, f"{names.SIM_NODE} parameter service", self.after_params)

    def after_params(self, answer: object) -> None:
        failed = [r.reason for r in answer.results if not r.successful]  # type: ignore[attr-defined]
        if failed:
            self.abort(f"{names.SIM_NODE} refused the reset parameters: {failed}")
            return
        self.request(lambda: self.reset_client.call_async(Trigger.Request()), self.reset_client.service_is_ready,
                     names.SIM_NODE, names.SIM_RESET, self.after_reset)

    def after_reset(self, answer: object) -> None:
        assert self.iteration is not None
        if not answer.success:  # type: ignore[attr-defined]
            self.abort(f"{names.SIM_RESET} failed: {answer.message}")  # type: ignore[attr-defined]
            return
        match = _Q0.search(answer.message)  # type: ignore[attr-defined]
        if match is None:
            self.abort(f"{names.SIM_RESET} did not report q0: {answer.message!r}")  # type: ignore[attr-defined]
            return
        self.iteration.q0 = np.array([float(v) for v in match.group(1).split(",")])
        self.waiting_for_state = True
        self.state_deadline = time.monotonic() + self.config.timeout_s
        if self.state_sub is None:
            self.state_sub = self.create_subscription(JointState, names.JOINT_STATES, self.on_joint_state, LOOP_QOS)

    def arm_reports_initial_state(self) -> None:
        assert self.iteration is not None
        self.waiting_for_state = False
        self.drop_state_subscription()
        self.request(lambda: self.start_client.call_async(Trigger.Request()), self.start_client.service_is_ready,
                     names.CONTROLLER_NODE, names.CONTROLLER_START, self.after_start)

    def after_start(self, answer: object) -> None:
        if not answer.success:  # type: ignore[attr-defined]
            self.abort(f"{names.CONTROLLER_START} failed: {answer.message}")  # type: ignore[attr-defined]
            return
        assert self.iteration is not None
        self.publish_status(OK, f"iteration {self.iteration.k + 1}/{self.config.iterations}: running")

    def finish_iteration(self) -> None:
        it = self.iteration
        assert it is not None and it.result is not None and it.loop is not None
        values: dict[str, object] = {"k": it.k}
        for key in ("law", "J", "max_abs_tau", "samples", "rejected", "compute_p50_s", "compute_p99_s"):
            values[key] = it.result.get(key, "")
        for key in ("ticks", "late", "stale", "watchdog", "latency_p50_s", "latency_p99_s", "latency_max_s"):
            values[key] = it.loop.get(key, "")
        values["wall_s"] = time.monotonic() - it.started
        values["q0"] = [float(v) for v in it.q0] if it.q0 is not None else ""
        j_k = float(it.result["J"])
        text = f"iteration {it.k}: J={j_k:.6g} rad, max|tau|={float(it.result['max_abs_tau']):.4g} N m"
        self.report_pub.publish(status(names.TRIAL_MANAGER_NODE, text, values))
        if not j_k <= self.config.max_j_rad:
            self.abort(f"J_{it.k} = {j_k:.6g} rad exceeds abort.max_j_rad = {self.config.max_j_rad:g}")
            return
        if it.k + 1 < self.config.iterations:
            self.begin_iteration(it.k + 1)
        else:
            self.state = "done"
            self.publish_status(OK, f"done: {self.config.iterations} iterations")

    def abort(self, reason: str) -> None:
        self.state = "aborted"
        self.pending = None
        self.waiting_for_state = False
        self.drop_state_subscription()
        self.abort_client.call_async(Trigger.Request())
        self.get_logger().error(f"trial aborted: {reason}")
        self.publish_status(ERROR, f"aborted: {reason}", reason=reason)

    # -- inputs ----------------------------------------------------------------------------
    def drop_state_subscription(self) -> None:
        if self.state_sub is not None:
            self.destroy_subscription(self.state_sub)
            self.state_sub = None

    def on_joint_state(self, msg: JointState) -> None:
        if not (self.waiting_for_state and self.iteration is not None and self.iteration.q0 is not None):
            return
        try:
            sample = state_from_joint_state(msg, self.joint_names)
        except RejectedMessage:
            return
        if np.allclose(sample.q, self.iteration.q0, rtol=0.0, atol=1e-12):
            self.arm_reports_initial_state()

    def on_diagnostics(self, msg: DiagnosticArray) -> None:
        """Liveness: each node's /diagnostics, with a marker that moves while it works."""
        now = time.monotonic()
        for s in msg.status:
            if s.name in (names.SIM_NODE, names.CONTROLLER_NODE):
                values = status_values(s)
                marker = values.get("stamp_ns", values.get("sample", ""))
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
            self.iteration.result = values
            self.maybe_finish()

    def on_loop_stats(self, msg: DiagnosticStatus) -> None:
        if self.state == "running" and self.iteration is not None and self.pending is None:
            self.iteration.loop = status_values(msg)
            self.maybe_finish()

    def maybe_finish(self) -> None:
        it = self.iteration
        if it is not None and it.result is not None and it.loop is not None:
            self.finish_iteration()

    # -- the clock -------------------------------------------------------------------------
    def on_timer(self) -> None:
        if self.state != "running":
            return
        now = time.monotonic()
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
                self.abort(f"{self.pending.node} stopped answering: {self.pending.what} did not answer within "
                           f"{self.config.timeout_s:g} s")
            return
        if self.waiting_for_state:
            if now > self.state_deadline:
                self.abort(f"the arm did not report its new initial state within {self.config.timeout_s:g} s")
            return
        if self.iteration is not None:
            self.check_liveness(now)

    def check_liveness(self, now: float) -> None:
        """A node that went silent is blamed before one that only stopped moving: in lockstep a
        frozen controller also stops the simulator's clock, but the simulator still talks."""
        nodes = (names.SIM_NODE, names.CONTROLLER_NODE)
        timeout = self.config.timeout_s
        for node in nodes:
            health = self.health.get(node)
            if health is None or now - health.heard > timeout:
                self.abort(f"{node} stopped answering: nothing on {names.DIAGNOSTICS} for {timeout:g} s")
                return
        for node in nodes:
            if now - self.health[node].moved > timeout:
                self.abort(f"{node} stopped answering: no progress on {names.DIAGNOSTICS} for {timeout:g} s")
                return


def parse_report(values: dict[str, str]) -> dict[str, object]:
    """An iteration report as JSON-ready numbers (the summary's per-iteration entry)."""
    loop_keys = ("ticks", "late", "stale", "watchdog", "latency_p50_s", "latency_p99_s", "latency_max_s",
                 "compute_p50_s", "compute_p99_s")
    out: dict[str, object] = {"k": int(values["k"]), "J": float(values["J"]), "max_abs_tau": float(values["max_abs_tau"])}
    out["loop"] = {key: parse_number(values[key]) for key in loop_keys if values.get(key, "") != ""}
    out["wall_s"] = float(values.get("wall_s", "nan"))
    return out


def main(args: Sequence[str] | None = None) -> int:
    return run_nodes([TrialManagerNode], args)


if __name__ == "__main__":
    raise SystemExit(main())

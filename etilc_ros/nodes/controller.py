"""ILC controller node: one of the four laws of the offline core on each joint state.

It knows the arm only through `/joint_states`, its command topic and its own regressor model
(link lengths, gravity). The per-iteration memory lives here: `start_iteration` arms the law,
the next state received is sample 0 of iteration k, sample N ends it: the memory is committed,
checkpointed (`checkpoint_dir`), and the iteration's result published.
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Sequence

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from etilc_msgs_py import names
from etilc_msgs_py.convert import (
    NON_FINITE,
    STALE,
    UNEXPECTED,
    RejectedMessage,
    RejectionCounter,
    effort_command,
    forward_command,
    node_diagnostics,
    state_from_joint_state,
    status,
)
from etilc_msgs_py.qos import DIAGNOSTICS_QOS, LOOP_QOS, REPORT_QOS
from etilc_ros.config import build_controller, build_shared, make_law
from etilc_ros.laws import IterationMemory, LawError
from etilc_ros.metrics import IterationMetrics
from etilc_ros.nodes.common import DIAGNOSTICS_PERIOD_S, declare_table, run_nodes, steady_clock
from etilc_ros.params import CONTROLLER, CONTROLLER_PARAMS, SHARED, SHARED_PARAMS

IDLE, ARMED, RUNNING = "idle", "armed", "running"


class ControllerNode(Node):
    """Parameters: the `/**` and `etilc_controller` tables."""

    def __init__(self, **kwargs: object) -> None:
        super().__init__(names.CONTROLLER_NODE, **kwargs)  # type: ignore[arg-type]
        self.shared = build_shared(declare_table(self, SHARED_PARAMS, SHARED))
        self.config = build_controller(declare_table(self, CONTROLLER_PARAMS, CONTROLLER), self.shared)
        self.law = make_law(self.config, self.shared)
        self.metrics = IterationMetrics(self.shared.reference, self.shared.t_eps_s)
        self.joint_names = list(self.shared.joint_names)
        self.dt = self.shared.grid.dt_s
        self.n_ticks = self.shared.grid.n_ticks
        self.rejections = RejectionCounter(log=self.get_logger().warning)
        self.phase = IDLE
        self.compute_s: list[float] = []  # state received -> command published, per sample (s)
        self.resent = 0  # repeated states answered again with the same command
        self.t0_ns = 0
        self.last_j = -1
        self.last_stamp_ns = 0
        self.checkpoint_dir = Path(self.config.checkpoint_dir) if self.config.checkpoint_dir else None
        if self.checkpoint_dir is not None:
            self.resume_from_checkpoint()

        self.command_msg = JointState(name=self.joint_names)  # reused every sample
        self.last_command: JointState | Float64MultiArray | None = None  # answers a repeated state
        if self.shared.command_stamped:
            self.command_pub = self.create_publisher(JointState, self.shared.command_topic, LOOP_QOS)
        else:
            self.command_pub = self.create_publisher(Float64MultiArray, self.shared.command_topic, LOOP_QOS)
        self.result_pub = self.create_publisher(DiagnosticStatus, names.CONTROLLER_RESULT, REPORT_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, names.DIAGNOSTICS, DIAGNOSTICS_QOS)
        self.create_subscription(JointState, names.JOINT_STATES, self.on_joint_state, LOOP_QOS)
        self.create_service(Trigger, names.CONTROLLER_START, self.on_start)
        self.create_service(Trigger, names.CONTROLLER_ABORT, self.on_abort)
        self.create_timer(DIAGNOSTICS_PERIOD_S, self.publish_diagnostics, clock=steady_clock())
        self.get_logger().info(f"law {self.law.name} ready at iteration {self.law.iteration}")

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
            response.message = f"iteration {self.law.iteration} is {self.phase}"
            return response
        self.phase = ARMED
        response.success = True
        response.message = f"iteration {self.law.iteration} starts at the next joint state"
        return response

    def on_abort(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        was = self.phase
        self.abort("abort requested")
        response.success = True
        response.message = f"aborted ({was}); zero effort commanded"
        return response

    def fail(self, reason: str) -> None:
        """Stop the iteration on an unsafe torque: zero effort, and a result saying why."""
        k = self.law.iteration
        self.abort(reason)
        values = {"k": k, "law": self.law.name, "status": "aborted", "reason": reason}
        self.result_pub.publish(status(names.CONTROLLER_NODE, f"iteration {k} aborted: {reason}", values, 2))

    def abort(self, reason: str) -> None:
        if self.law.active:
            self.law.abort_iteration()
        self.phase = IDLE
        self.publish_command(self.last_stamp_ns, np.zeros(len(self.joint_names)))
        self.get_logger().warning(f"iteration {self.law.iteration} aborted: {reason}")

    # -- the loop --------------------------------------------------------------------------
    def publish_command(self, stamp_ns: int, tau: np.ndarray) -> None:
        if self.shared.command_stamped:
            self.last_command = effort_command(stamp_ns, self.joint_names, tau, reuse=self.command_msg)
        else:
            self.last_command = forward_command(tau)
        self.command_pub.publish(self.last_command)

    def on_joint_state(self, msg: JointState) -> None:
        if self.phase == IDLE:
            return
        started = time.perf_counter()
        try:
            sample = state_from_joint_state(msg, self.joint_names)
            if self.phase == ARMED:
                self.law.start_iteration(sample.q, sample.dq)
                self.metrics.reset()
                self.t0_ns = sample.stamp_ns
                self.last_j = -1
                self.compute_s = []
                self.resent = 0
                self.phase = RUNNING
            offset_ns = sample.stamp_ns - self.t0_ns
            j = int(math.floor(offset_ns / (self.dt * 1e9) + 0.5))
            if j == self.last_j and sample.stamp_ns == self.last_stamp_ns:
                self.resent += 1  # the same state again (its command was lost): the same answer
                self.command_pub.publish(self.last_command)
                return
            if j <= self.last_j:
                raise RejectedMessage(STALE, f"state {sample.stamp_ns} is not after sample {self.last_j}")
            if j > self.n_ticks:
                raise RejectedMessage(UNEXPECTED, f"state {sample.stamp_ns} is past the trial end")
            tau = self.law.update(j * self.dt, self.dt, sample.q, sample.dq)
            peak = max(abs(float(v)) for v in tau)
            if not math.isfinite(peak):  # counted like a rejected message, and the trial cannot go on
                detail = f"law gave a non-finite torque at sample {j}"
                self.rejections.reject("joint state", RejectedMessage(NON_FINITE, detail))
                self.fail(detail)
                return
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
        self.last_j = j
        self.last_stamp_ns = sample.stamp_ns
        self.publish_command(sample.stamp_ns, tau)
        self.compute_s.append(time.perf_counter() - started)
        self.metrics.observe(j * self.dt, sample.q, tau)
        if j == self.n_ticks:
            self.end_iteration()

    def end_iteration(self) -> None:
        k = self.law.iteration
        self.law.end_iteration()
        self.phase = IDLE
        saved = ""
        if self.checkpoint_dir is not None:
            saved = str(self.law.memory.save(self.checkpoint_path()))
        values = {
            "k": k,
            "law": self.law.name,
            "status": "done",
            "J": self.metrics.j_k,
            "max_abs_tau": self.metrics.max_abs_tau,
            "samples": self.metrics.samples,
            "compute_p50_s": float(np.percentile(self.compute_s, 50)) if self.compute_s else float("nan"),
            "compute_p99_s": float(np.percentile(self.compute_s, 99)) if self.compute_s else float("nan"),
            "rejected": self.rejections.total,
            "resent": self.resent,
            "checkpoint": saved,
        }
        text = f"iteration {k}: J={self.metrics.j_k:.6g} rad, max|tau|={self.metrics.max_abs_tau:.4g} N m"
        self.result_pub.publish(status(names.CONTROLLER_NODE, text, values))

    def publish_diagnostics(self) -> None:
        values = {"phase": self.phase, "iteration": self.law.iteration, "sample": self.last_j}
        text = f"{self.phase}, iteration {self.law.iteration}"
        self.diag_pub.publish(node_diagnostics(names.CONTROLLER_NODE, self.last_stamp_ns, text, values, self.rejections))


def main(args: Sequence[str] | None = None) -> int:
    return run_nodes([ControllerNode], args)


if __name__ == "__main__":
    raise SystemExit(main())

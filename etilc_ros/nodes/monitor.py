"""The launcher's own node: waits for the stack, starts the trial, prints progress, collects
the iteration reports for the JSON summary, and notices a node process that died, a trial
manager or a recorder that went silent. With a recorder, a trial that ends (done or aborted)
is finished only once the recorder confirms that its bag lists every report (`flush`)."""

from __future__ import annotations

import signal
import time
from typing import TYPE_CHECKING, Callable, Sequence

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.node import Node
from std_srvs.srv import Trigger

from etilc_msgs_py import names
from etilc_msgs_py.convert import status_values
from etilc_msgs_py.qos import DIAGNOSTICS_QOS, REPORT_QOS
from etilc_ros.config import ExperimentConfig
from etilc_ros.nodes.common import make_executor, steady_clock
from etilc_ros.nodes.trial_manager import parse_report
from etilc_ros.exit_status import EXIT_ABORTED, EXIT_ERROR, EXIT_INTERRUPTED, EXIT_OK

if TYPE_CHECKING:
    from etilc_ros.launch import Processes

RECORDER_SILENCE_S = 3.0  # the recorder beats every 0.5 s; silent this long, it stalled or died
FLUSH_TIMEOUT_S = 15.0  # for the recorder to confirm the final report at the end


class MonitorNode(Node):
    def __init__(
        self,
        config: ExperimentConfig,
        *,
        say: Callable[[str], None],
        processes: Processes | None,
        wait_for_recorder: bool = False,
    ) -> None:
        super().__init__("etilc_launcher")
        from etilc_ros.nodes.recorder import FLUSH_SERVICE, READY_SERVICE

        # With --record the trial starts only once the recorder has matched every publisher.
        self.recorder_client = self.create_client(Trigger, READY_SERVICE) if wait_for_recorder else None
        self.flush_client = self.create_client(Trigger, FLUSH_SERVICE) if wait_for_recorder else None
        self.recorder_heard: float | None = None
        self.recorder_counts: dict[str, int] = {}  # the recorder's last flush answer
        self.flushing: tuple[int, str, float] | None = None  # (status, reason, deadline) of a trial that ended
        self.flush_future = None
        self.recorder_ready = not wait_for_recorder
        self.recorder_future = None
        self.recorder_said = ""
        self.config = config
        self.say = say
        self.processes = processes
        self.iterations: list[dict[str, object]] = []
        self.finished = False
        self.exit_status = EXIT_ERROR
        self.reason = ""
        self.started = time.monotonic()
        self.trial_started: float | None = None
        self.start_future = None
        self.done_seen: float | None = None  # the final report may arrive after "done"
        services = [names.TRIAL_START, names.CONTROLLER_START, names.CONTROLLER_ABORT]
        if config.shared.arm.reset == "sim":
            services.append(names.SIM_RESET)
        self.stack_clients = [self.create_client(Trigger, name) for name in services]
        self.create_subscription(DiagnosticStatus, names.ITERATION_REPORT, self.on_report, REPORT_QOS)
        self.create_subscription(DiagnosticStatus, names.TRIAL_STATUS, self.on_status, REPORT_QOS)
        self.create_subscription(DiagnosticArray, names.DIAGNOSTICS, self.on_diagnostics, DIAGNOSTICS_QOS)
        self.trial_manager_heard: float | None = None  # its last /diagnostics (it watches the others)
        self.create_timer(0.05, self.on_timer, clock=steady_clock())

    def stop(self, status: int, reason: str = "") -> None:
        """End the run; a trial that ended with a recorder first waits for its confirmation."""
        if self.finished or self.flushing is not None and status in (EXIT_OK, EXIT_ABORTED):
            return
        if self.flush_client is not None and self.recorder_ready and status in (EXIT_OK, EXIT_ABORTED):
            self.flushing = (status, reason, time.monotonic() + FLUSH_TIMEOUT_S)
            return
        self.finished = True
        self.exit_status = status
        self.reason = reason

    def interrupt(self, signum: int) -> None:
        """SIGINT or SIGTERM: end now (the recorder closes its bag on its own signal)."""
        self.flushing = None
        if not self.finished:
            self.finished, self.exit_status = True, EXIT_INTERRUPTED
            self.reason = f"interrupted by {signal.Signals(signum).name}"

    def on_diagnostics(self, msg: DiagnosticArray) -> None:
        now = time.monotonic()
        for s in msg.status:
            if s.name == names.TRIAL_MANAGER_NODE:
                self.trial_manager_heard = now
            elif s.name == names.RECORDER_NODE:
                self.recorder_heard = now

    def poll_flush(self) -> None:
        """The end of a recorded run: ask the recorder until its bag lists every report."""
        from etilc_ros.nodes.recorder import parse_counts

        assert self.flushing is not None and self.flush_client is not None
        status, reason, deadline = self.flushing
        if self.flush_future is not None and self.flush_future.done():
            answer = self.flush_future.result()
            self.flush_future = None
            self.recorder_counts = parse_counts(answer.message)
            if answer.success and self.recorder_counts.get("reports", -1) >= len(self.iterations):
                self.flushing = None
                self.finished, self.exit_status, self.reason = True, status, reason
                return
        if time.monotonic() > deadline:
            self.flushing = None
            self.finished, self.exit_status = True, EXIT_ERROR
            self.reason = (f"{names.RECORDER_NODE} did not confirm {len(self.iterations)} reports in its bag within "
                           f"{FLUSH_TIMEOUT_S:g} s (it holds {self.recorder_counts.get('reports', '?')})")
            self.say(f"ERROR: {self.reason}")
            return
        if self.flush_future is None and self.flush_client.service_is_ready():
            self.flush_future = self.flush_client.call_async(Trigger.Request())

    def recorder_silent(self) -> bool:
        if self.flush_client is None or not self.recorder_ready:
            return False
        heard = self.recorder_heard if self.recorder_heard is not None else self.trial_started
        return heard is not None and time.monotonic() - heard > RECORDER_SILENCE_S

    def on_timer(self) -> None:
        if self.finished:
            return
        if self.recorder_silent():
            self.flushing = None
            reason = (f"{names.RECORDER_NODE} stopped answering: nothing on {names.DIAGNOSTICS} for "
                      f"{RECORDER_SILENCE_S:g} s (the bag would be incomplete)")
            self.say(f"ERROR: {reason}")
            self.stop(EXIT_ERROR, reason)
            return
        if self.flushing is not None:
            self.poll_flush()
            return
        valid = sum(1 for it in self.iterations if it.get("valid", True))
        if self.done_seen is not None and (
            valid >= self.config.trial.iterations or time.monotonic() - self.done_seen > 2.0
        ):
            self.stop(EXIT_OK)
            return
        if self.processes is not None:
            for name, code in self.processes.exited().items():
                self.say(f"ERROR: {name} exited with status {code}")
                self.stop(EXIT_ERROR, f"{name} exited with status {code}")
                return
        if self.trial_started is None:
            if not self.recorder_ready:
                self.poll_recorder()
            stack_ready = self.recorder_ready and all(c.service_is_ready() for c in self.stack_clients)
            if stack_ready and self.start_future is None:
                self.start_future = self.stack_clients[0].call_async(Trigger.Request())
                self.trial_started = time.monotonic()
            elif time.monotonic() - self.started > self.config.launcher.startup_timeout_s:
                missing = [c.srv_name for c in self.stack_clients if not c.service_is_ready()]
                if not self.recorder_ready:
                    missing.append(f"recorder: {self.recorder_said or 'no answer'}")
                self.say(f"ERROR: the stack did not come up within {self.config.launcher.startup_timeout_s:g} s "
                         f"(missing {missing})")
                self.stop(EXIT_ERROR, f"startup timeout, missing {missing}")
        elif self.trial_manager_silent():
            reason = (f"{names.TRIAL_MANAGER_NODE} stopped answering: nothing on {names.DIAGNOSTICS} for "
                      f"{self.config.trial.timeout_s:g} s")
            self.say(f"ABORTED: trial aborted: {reason}")
            self.stop(EXIT_ABORTED, reason)
        elif self.start_future is not None and self.start_future.done():
            answer = self.start_future.result()
            self.start_future = None
            if not answer.success:
                self.say(f"ERROR: {names.TRIAL_START} refused: {answer.message}")
                self.stop(EXIT_ERROR, answer.message)

    def trial_manager_silent(self) -> bool:
        heard = self.trial_manager_heard if self.trial_manager_heard is not None else self.trial_started
        return heard is not None and time.monotonic() - heard > self.config.trial.timeout_s

    def poll_recorder(self) -> None:
        assert self.recorder_client is not None
        if self.recorder_future is None:
            if self.recorder_client.service_is_ready():
                self.recorder_future = self.recorder_client.call_async(Trigger.Request())
        elif self.recorder_future.done():
            answer = self.recorder_future.result()
            self.recorder_future = None
            self.recorder_said = answer.message
            self.recorder_ready = bool(answer.success)

    def on_report(self, msg: DiagnosticStatus) -> None:
        entry = parse_report(status_values(msg))
        self.iterations.append(entry)
        n = self.config.trial.first_iteration + self.config.trial.iterations
        wall = time.monotonic() - (self.trial_started or self.started)
        loop = entry.get("loop", {})
        assert isinstance(loop, dict)
        # the simulator counts late steps; with any arm the controller counts samples that got no state
        timing = f"late {loop['late']}" if "late" in loop else f"missing {loop.get('missing', '?')}"
        verdict = "" if entry.get("valid", True) else f"  INVALID, run again: {entry.get('reason', '')}"
        self.say(
            f"{int(entry['k']) + 1:>4}/{n}  J_{entry['k']} = {float(entry['J']):.6f} rad  "  # type: ignore[arg-type]
            f"max|tau| = {float(entry['max_abs_tau']):8.3f} N m  {timing}  wall {wall:7.2f} s{verdict}"  # type: ignore[arg-type]
        )

    def on_status(self, msg: DiagnosticStatus) -> None:
        values = status_values(msg)
        state = values.get("state")
        if state == "done" and self.done_seen is None:
            self.done_seen = time.monotonic()
        elif state == "aborted":
            self.say(f"ABORTED: {msg.message}")
            self.stop(EXIT_ABORTED, values.get("reason", msg.message))


def spin_monitor(monitor: MonitorNode, nodes: Sequence[Node]) -> int:
    """Spin the monitor (and, in-process, the stack's nodes) until the trial ends."""
    executor = make_executor()
    for node in [monitor, *nodes]:
        executor.add_node(node)
    paced = next((node for node in nodes if hasattr(node, "spin_with")), None)
    try:
        if paced is not None:
            paced.spin_with(executor, lambda: monitor.finished)  # type: ignore[attr-defined]
        while not monitor.finished:
            executor.spin_once(timeout_sec=0.05)
        # Let the last messages (a final report) through before tearing down.
        deadline = time.monotonic() + 0.2
        while time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.02)
    finally:
        for node in nodes:
            shutdown = getattr(node, "on_shutdown", None)
            if shutdown is not None:
                shutdown()  # the controller commands zero effort
        executor.shutdown()
        for node in [*nodes, monitor]:
            node.destroy_node()
    return monitor.exit_status

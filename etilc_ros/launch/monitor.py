"""The launcher's own node: waits for the stack, starts the trial, prints progress, collects
the iteration reports for the JSON summary, and notices a node process that died, a trial
manager or a recorder that went silent. With a recorder, a trial that ends (done or aborted)
is finished only once the recorder confirms that its bag lists every report (`flush`).

With a recorder, each progress line also says what the bag lost of its iteration (`bag lost S
states, C commands`): the recorder publishes each part's stats once metadata.yaml lists it
(`/etilc_recorder/part_stats`, transient-local; it closes an iteration's part when the next
iteration's first loop message comes, at most 0.5 s after the report). A line waits for its
iteration's count up to `RECORDER_COUNT_WAIT_S` and then prints `bag ?`; a count that comes later
still goes into the summary's entry (`"recorded"`), which is written at the end."""

from __future__ import annotations

import signal
import time
from typing import Any, Callable, Sequence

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
from etilc_ros.launch.processes import Processes

RECORDER_SILENCE_S = 3.0  # the recorder beats every 0.5 s; silent this long, it stalled or died
FLUSH_TIMEOUT_S = 15.0  # for the recorder to confirm the final report at the end
RECORDER_COUNT_WAIT_S = 1.5  # how long a progress line waits for the bag's count of its iteration
# A question to the recorder not answered this long is asked again: its answer may be lost (rmw_fastrtps
# drops a response, "failed to send response (timeout)", when the server has not yet matched the
# client's response reader, as on a machine where discovery lags); both questions are queries
QUERY_RETRY_S = 2.0


def recorded_counts(values: dict[str, str], state_topic: str, command_topic: str) -> dict[str, int]:
    """A part's stats message (the recorder's `PART_STATS_TOPIC`) as the summary's `"recorded"`
    entry: the part, the loop messages it holds, and those that never reached the bag (sequence gaps)."""
    def number(key: str) -> int:
        try:
            return int(values.get(key, "0") or 0)
        except ValueError:
            return 0

    return {"part": number("part"), "states": number(f"messages.{state_topic}"),
            "commands": number(f"messages.{command_topic}"),
            "states_missing": number(f"sequence_gaps.{state_topic}"),
            "commands_missing": number(f"sequence_gaps.{command_topic}"),
            "clock_missing": number(f"sequence_gaps.{names.CLOCK}")}


def bag_text(recorded: dict[str, int] | None) -> str:
    """The progress line's word on the bag: `bag lost S states, C commands[, K clock]`, or `bag ?`."""
    if recorded is None:
        return "bag ?"
    text = f"bag lost {recorded['states_missing']} states, {recorded['commands_missing']} commands"
    return text + (f", {recorded['clock_missing']} clock" if recorded.get("clock_missing") else "")


class MonitorNode(Node):
    def __init__(
        self,
        config: ExperimentConfig,
        *,
        say: Callable[[str], None],
        processes: Processes | None,
        wait_for_recorder: bool = False,
        **node_kwargs: Any,
    ) -> None:
        super().__init__("etilc_launcher", **node_kwargs)
        from etilc_ros.nodes.recorder import FLUSH_SERVICE, READY_SERVICE

        # With --record the trial starts only once the recorder has matched every publisher.
        self.recorder_client = self.create_client(Trigger, READY_SERVICE) if wait_for_recorder else None
        self.flush_client = self.create_client(Trigger, FLUSH_SERVICE) if wait_for_recorder else None
        self.recorder_heard: float | None = None
        self.recorder_counts: dict[str, int] = {}  # the recorder's last flush answer
        self.flushing: tuple[int, str, float] | None = None  # (status, reason, deadline) of a trial that ended
        self.flush_future = None
        self.flush_asked = 0.0
        self.recorder_ready = not wait_for_recorder
        self.recorder_future = None
        self.recorder_asked = 0.0
        self.recorder_said = ""
        self.flushed_at: float | None = None  # the recorder confirmed every report; waiting for the last counts
        # progress lines waiting for their iteration's count from the recorder: (entry, line, deadline)
        self.pending_lines: list[tuple[dict[str, object], str, float]] = []
        self.unmatched_counts: dict[int, list[dict[str, int]]] = {}  # counts that came before their report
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
        if wait_for_recorder:
            from etilc_ros.recording.core import PART_STATS_TOPIC

            self.create_subscription(DiagnosticStatus, PART_STATS_TOPIC, self.on_part_stats, REPORT_QOS)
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
                self.flushed_at = time.monotonic()
        if self.flushed_at is not None:
            # the last parts' counts are published with the answer: wait briefly for them
            if all("recorded" in it for it in self.iterations) or \
                    time.monotonic() - self.flushed_at > RECORDER_COUNT_WAIT_S:
                self.flushing = None
                self.finished, self.exit_status, self.reason = True, status, reason
                self.print_lines(force=True)
            return
        if time.monotonic() > deadline:
            self.flushing = None
            self.finished, self.exit_status = True, EXIT_ERROR
            self.reason = (f"{names.RECORDER_NODE} did not confirm {len(self.iterations)} reports in its bag within "
                           f"{FLUSH_TIMEOUT_S:g} s (it holds {self.recorder_counts.get('reports', '?')})")
            self.say(f"ERROR: {self.reason}")
            return
        if self.flush_future is not None and time.monotonic() - self.flush_asked > QUERY_RETRY_S:
            self.flush_client.remove_pending_request(self.flush_future)  # its answer was lost: ask again
            self.flush_future = None
        if self.flush_future is None and self.flush_client.service_is_ready():
            self.flush_future = self.flush_client.call_async(Trigger.Request())
            self.flush_asked = time.monotonic()

    def recorder_silent(self) -> bool:
        if self.flush_client is None or not self.recorder_ready:
            return False
        heard = self.recorder_heard if self.recorder_heard is not None else self.trial_started
        return heard is not None and time.monotonic() - heard > RECORDER_SILENCE_S

    def on_timer(self) -> None:
        self.print_lines()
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
        if self.recorder_future is not None and not self.recorder_future.done() \
                and time.monotonic() - self.recorder_asked > QUERY_RETRY_S:
            self.recorder_client.remove_pending_request(self.recorder_future)  # its answer was lost: ask again
            self.recorder_future = None
        if self.recorder_future is None:
            if self.recorder_client.service_is_ready():
                self.recorder_future = self.recorder_client.call_async(Trigger.Request())
                self.recorder_asked = time.monotonic()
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
        again = ", run again" if entry.get("rerun") else ""  # a stall; a clip ends the trial (etilc_ros/control/trial.py)
        verdict = "" if entry.get("valid", True) else f"  INVALID{again}: {entry.get('reason', '')}"
        line = (f"{int(entry['k']) + 1:>4}/{n}  J_{entry['k']} = {float(entry['J']):.6f} rad  "  # type: ignore[arg-type]
                f"max|tau| = {float(entry['max_abs_tau']):8.3f} N m  {timing}  wall {wall:7.2f} s")  # type: ignore[arg-type]
        if self.flush_client is None:
            self.say(line + verdict)
            return
        early = self.unmatched_counts.get(int(entry["k"]), [])  # type: ignore[call-overload]
        if early:
            entry["recorded"] = early.pop(0)
        self.pending_lines.append((entry, line + "  {bag}" + verdict, time.monotonic() + RECORDER_COUNT_WAIT_S))
        self.print_lines()

    def on_part_stats(self, msg: DiagnosticStatus) -> None:
        """A part of the bag was listed: its counts go to the entry of the part's (last) report."""
        values = status_values(msg)
        ks = [int(k) for k in values.get("report_k", "").split(",") if k.strip().lstrip("-").isdigit()]
        if not ks:
            return  # a part without a report: between iterations or after the trial
        arm = self.config.shared.arm
        counts = recorded_counts(values, arm.state_topic, arm.command_topic)
        k = ks[-1]
        entry = next((it for it in self.iterations if it["k"] == k and "recorded" not in it), None)
        if entry is None:
            self.unmatched_counts.setdefault(k, []).append(counts)  # the report is still on its way here
        else:
            entry["recorded"] = counts
        self.print_lines()

    def print_lines(self, force: bool = False) -> None:
        """Print the waiting progress lines, in order, whose count came or whose wait is over."""
        now = time.monotonic()
        while self.pending_lines:
            entry, line, deadline = self.pending_lines[0]
            if "recorded" not in entry and now < deadline and not force:
                return
            self.pending_lines.pop(0)
            self.say(line.replace("{bag}", bag_text(entry.get("recorded"))))  # type: ignore[arg-type]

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
        monitor.print_lines(force=True)  # an interrupted run: what is known of the bag so far
    finally:
        for node in nodes:
            shutdown = getattr(node, "on_shutdown", None)
            if shutdown is not None:
                shutdown()  # the controller commands zero effort
        executor.shutdown()
        for node in [*nodes, monitor]:
            node.destroy_node()
    return monitor.exit_status

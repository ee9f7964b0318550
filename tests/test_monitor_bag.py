"""The bag's count of each iteration reaches the launcher's progress line and the summary's entry
(the monitor's handlers fed directly: no stack, no recorder)."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from tests import domains
from etilc_msgs_py import names

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture
def monitor(monkeypatch: pytest.MonkeyPatch):
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    import rclpy
    from rclpy.context import Context

    from etilc_ros.config import load_config
    from etilc_ros.launch import monitor as module

    monkeypatch.setattr(module, "RECORDER_COUNT_WAIT_S", 0.2)
    context = Context()
    rclpy.init(context=context, domain_id=domains.claim(100, 200))
    lines: list[str] = []
    node = module.MonitorNode(load_config([REPO / "config" / "paper.yaml"]), say=lines.append, processes=None,
                              wait_for_recorder=True, context=context)
    try:
        yield node, lines
    finally:
        node.destroy_node()
        rclpy.shutdown(context=context)


def report(k: int):
    from etilc_msgs_py.convert import status

    return status(names.TRIAL_MANAGER_NODE, f"iteration {k}", {"k": k, "J": 0.01, "max_abs_tau": 20.0, "late": 0})


def part_stats(part: int, ks: str, states_lost: int = 0, commands_lost: int = 0):
    from etilc_msgs_py.convert import status

    values: dict[str, object] = {"part": part, "report_k": ks, f"messages.{names.JOINT_STATES}": 1000 - states_lost,
                                 f"messages.{names.EFFORT_COMMAND}": 1000 - commands_lost}
    if states_lost:
        values[f"sequence_gaps.{names.JOINT_STATES}"] = states_lost
    if commands_lost:
        values[f"sequence_gaps.{names.EFFORT_COMMAND}"] = commands_lost
    return status(names.RECORDER_NODE, f"part {part}", values)


def test_the_bag_count_reaches_the_progress_line_and_the_summary(monitor) -> None:
    node, lines = monitor
    node.on_report(report(0))
    assert lines == []  # waits for the recorder's count of iteration 0
    node.on_part_stats(part_stats(0, "0", states_lost=3))
    assert len(lines) == 1 and lines[0].endswith("bag lost 3 states, 0 commands"), lines
    assert node.iterations[0]["recorded"] == {"part": 0, "states": 997, "commands": 1000, "states_missing": 3,
                                              "commands_missing": 0, "clock_missing": 0}

    # the count before the report (the recorder heard it first), and an iteration run again (same k)
    node.on_part_stats(part_stats(1, "1", commands_lost=2))
    node.on_report(report(1))
    node.on_report(report(1))
    assert lines[1].endswith("bag lost 0 states, 2 commands")
    assert len(lines) == 2  # the second k = 1 waits for its own part
    node.on_part_stats(part_stats(2, "1"))
    assert lines[2].endswith("bag lost 0 states, 0 commands")
    assert [it["recorded"]["part"] for it in node.iterations] == [0, 1, 2]  # type: ignore[index]


def test_a_late_count_prints_bag_unknown_and_amends_the_summary(monitor) -> None:
    node, lines = monitor
    node.on_report(report(0))
    node.on_report(report(1))
    node.on_part_stats(part_stats(1, "1"))
    assert lines == []  # in order: iteration 1's line waits behind iteration 0's
    time.sleep(0.25)
    node.print_lines()
    assert lines[0].endswith("bag ?") and lines[1].endswith("bag lost 0 states, 0 commands"), lines
    node.on_part_stats(part_stats(0, "0", states_lost=5))  # too late for the line, not for the summary
    assert len(lines) == 2 and node.iterations[0]["recorded"]["states_missing"] == 5  # type: ignore[index]
    node.on_part_stats(part_stats(3, ""))  # a part without a report (after the trial): nobody's
    assert all("recorded" in it for it in node.iterations)


class LosingClient:
    """A Trigger client whose first `lost` answers never come (the server's response was dropped)."""

    def __init__(self, lost: int, message: str) -> None:
        self.lost, self.message = lost, message
        self.asked = 0
        self.removed: list[object] = []

    def service_is_ready(self) -> bool:
        return True

    def call_async(self, request):
        from rclpy.task import Future
        from std_srvs.srv import Trigger

        self.asked += 1
        future = Future()
        if self.asked > self.lost:
            future.set_result(Trigger.Response(success=True, message=self.message))
        return future

    def remove_pending_request(self, future) -> None:
        self.removed.append(future)


def test_a_lost_recorder_answer_is_asked_again(monitor, monkeypatch: pytest.MonkeyPatch) -> None:
    from etilc_ros.launch import monitor as module

    monkeypatch.setattr(module, "QUERY_RETRY_S", 0.05)
    node, _ = monitor
    node.recorder_client = client = LosingClient(lost=2, message="recording 7 topics")
    deadline = time.monotonic() + 5.0
    while not node.recorder_ready and time.monotonic() < deadline:
        node.poll_recorder()
        time.sleep(0.01)
    assert node.recorder_ready and node.recorder_said == "recording 7 topics"
    assert client.asked == 3 and len(client.removed) == 2  # two lost answers given up, the third taken

    # the end of a recorded run: the flush question is asked again as well
    node.on_report(report(0))
    node.flush_client = flush = LosingClient(lost=1, message="reports=1 parts=1")
    node.flushing = (0, "done", time.monotonic() + 5.0)
    while node.flushing is not None and time.monotonic() < deadline:
        node.poll_flush()
        time.sleep(0.01)
    assert node.finished and node.reason == "done" and node.recorder_counts.get("reports") == 1
    assert flush.asked == 2 and len(flush.removed) == 1

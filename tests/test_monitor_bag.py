"""The bag's count of each iteration reaches the launcher's progress line and the summary's entry
(the monitor's handlers fed directly: no stack, no recorder)."""

from __future__ import annotations

import os
import time
from pathlib import Path

import pytest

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
    rclpy.init(context=context, domain_id=200 + os.getpid() % 31)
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

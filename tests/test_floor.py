"""The machine's floor: when a bare round trip "holds the rate" (etilc_ros/floor.py), without ROS."""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys
from pathlib import Path

import pytest

from etilc_ros.config import FloorCriterion, load_config
from etilc_ros.floor import FloorFigures, describe, judge, summary_fields
from etilc_ros.params import ConfigError

REPO = Path(__file__).resolve().parents[1]
PAPER = REPO / "config" / "paper.yaml"
DEFAULT = FloorCriterion()  # 2 % late, stall < 0.5 x trial.max_bad_samples


def figures(late: int, run: int, ticks: int = 3000, p99_ms: float = 0.7, max_ms: float = 2.0) -> FloorFigures:
    return FloorFigures(rate_hz=1000.0, ticks=ticks, late=late, late_run_max=run, unanswered=0,
                        latency_p50_s=0.3e-3, latency_p99_s=p99_ms * 1e-3, latency_max_s=max_ms * 1e-3,
                        scheduling="SCHED_FIFO priority 40")


@pytest.mark.parametrize(("late", "run"), [(0, 0), (1, 1), (12, 3), (60, 9)])  # quiet: 0-0.4 % late, short stalls
def test_a_quiet_machine_holds_the_rate(late: int, run: int) -> None:
    verdict = judge(figures(late, run), DEFAULT, max_bad_samples=20)
    assert verdict.holds and verdict.reason == ""


@pytest.mark.parametrize(("late", "run"), [(150, 6), (330, 7), (1620, 40)])  # the stealer's 5-11 %; a busy host's 54 %
def test_a_stolen_machine_does_not(late: int, run: int) -> None:
    verdict = judge(figures(late, run), DEFAULT, max_bad_samples=20)
    assert not verdict.holds
    assert "> 2 % (etilc_launcher.floor.max_late_fraction)" in verdict.reason


def test_a_stall_as_long_as_the_fraction_of_max_bad_samples_does_not_hold() -> None:
    """Few late ticks, but in one stall of 10 samples: not shorter than 0.5 x 20."""
    verdict = judge(figures(10, 10), DEFAULT, max_bad_samples=20)
    assert not verdict.holds
    assert verdict.reason == ("a stall of 10 samples, not shorter than 10 (etilc_launcher.floor.max_stall_fraction 0.5 x "
                              "trial.max_bad_samples 20)")
    assert judge(figures(9, 9), DEFAULT, max_bad_samples=20).holds
    assert judge(figures(10, 10), DEFAULT, max_bad_samples=40).holds  # the trial tolerates longer stalls


def test_the_late_limit_is_inclusive() -> None:
    assert judge(figures(60, 1), DEFAULT, 20).holds  # exactly 2 %
    assert not judge(figures(61, 1), DEFAULT, 20).holds


def test_impossibly_strict_thresholds_never_hold() -> None:
    strict = FloorCriterion(max_late_fraction=0.0, max_stall_fraction=0.0)
    verdict = judge(figures(0, 0), strict, max_bad_samples=20)
    assert not verdict.holds and "a stall of 0 samples, not shorter than 0" in verdict.reason
    assert not judge(figures(0, 0), DEFAULT, max_bad_samples=0).holds
    assert not judge(figures(0, 0, ticks=0), DEFAULT, 20).holds


def test_the_one_line_and_the_summary_fields() -> None:
    measured = figures(12, 3, p99_ms=0.77, max_ms=2.1)
    verdict = judge(measured, DEFAULT, 20)
    assert describe(measured, verdict) == ("machine: bare round trip at 1000 Hz for 3 s: late 0.4 % (12 of 3000), "
                                           "p99 0.77 ms, max 2.10 ms, longest stall 3 samples: holds the rate")
    bad = figures(330, 7, p99_ms=2.6, max_ms=9.0)
    line = describe(bad, judge(bad, DEFAULT, 20))
    assert line.startswith("machine: bare round trip at 1000 Hz for 3 s: late 11 % (330 of 3000), p99 2.60 ms")
    assert line.endswith(": cannot hold the rate (late 11 % > 2 % (etilc_launcher.floor.max_late_fraction))")
    fields = summary_fields(measured, verdict, DEFAULT, 20)
    assert fields["holds"] is True and fields["verdict"] == "holds the rate"
    assert fields["late"] == 12 and fields["ticks"] == 3000 and fields["late_fraction"] == pytest.approx(0.004)
    assert fields["rate_hz"] == 1000.0 and fields["duration_s"] == 3.0 and fields["late_run_max"] == 3
    assert fields["latency_p99_s"] == pytest.approx(0.77e-3) and fields["latency_max_s"] == pytest.approx(2.1e-3)
    assert fields["criterion"] == {"max_late_fraction": 0.02, "max_stall_fraction": 0.5, "max_bad_samples": 20}
    no_answer = FloorFigures(1000.0, 10, 10, 10, 10, math.nan, math.nan, math.nan)
    assert json.loads(json.dumps(summary_fields(no_answer, judge(no_answer, DEFAULT, 20), DEFAULT, 20),
                                 allow_nan=False))["latency_p99_s"] is None  # strict JSON: no NaN


def test_the_thresholds_are_launcher_parameters(tmp_path: Path) -> None:
    assert load_config([PAPER]).launcher.floor == DEFAULT and load_config([PAPER]).launcher.floor_duration_s == 3.0
    overlay = tmp_path / "floor.yaml"
    overlay.write_text("etilc_launcher:\n  ros__parameters:\n    floor: {duration_s: 2, max_late_fraction: 0.05, "
                       "max_stall_fraction: 1}\n", encoding="utf-8")
    launcher = load_config([PAPER, overlay]).launcher
    assert launcher.floor_duration_s == 2.0
    assert launcher.floor == FloorCriterion(max_late_fraction=0.05, max_stall_fraction=1.0)
    for key, value, message in (("duration_s", 0, "floor.duration_s must be in (0, 60], got 0"),
                                ("max_late_fraction", 1.5, "floor.max_late_fraction must be in [0, 1], got 1.5"),
                                ("max_stall_fraction", -0.1, "floor.max_stall_fraction must be in [0, 1], got -0.1")):
        overlay.write_text(f"etilc_launcher:\n  ros__parameters:\n    floor: {{{key}: {value}}}\n", encoding="utf-8")
        with pytest.raises(ConfigError, match="^" + re.escape(f"etilc_launcher: {message}") + "$"):
            load_config([PAPER, overlay])


def test_the_criterion_needs_no_ros() -> None:
    probe = ("import sys, etilc_ros.floor, etilc_ros.config; "
             "bad = sorted(m for m in sys.modules if m.split('.')[0] in ('rclpy', 'rcl_interfaces')); "
             "assert not bad, bad; print('clean')")
    result = subprocess.run([sys.executable, "-c", probe], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert result.returncode == 0 and result.stdout.strip() == "clean", result.stderr

"""The core (simulator, laws, config, offline experiment) runs without ROS 2."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
ROS_ROOTS = ("rclpy", "rosidl_runtime_py", "rcl_interfaces")

PROBE = (
    "import etilc_sim, etilc_ros.laws, etilc_ros.experiment, etilc_ros.config, etilc_ros.metrics, sys; "
    f"bad = sorted(m for m in sys.modules if m.split('.')[0] in {ROS_ROOTS!r}); "
    "assert not bad, bad; print('clean')"
)


def test_importing_the_core_loads_no_ros_module() -> None:
    result = subprocess.run([sys.executable, "-c", PROBE], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "clean"


def test_the_probe_can_fail() -> None:
    """The same check flags a module named like ROS's (a stand-in, so no ROS install is needed)."""
    fake = (
        "import sys, types; sys.modules['rclpy'] = types.ModuleType('rclpy'); "
        + PROBE
    )
    result = subprocess.run([sys.executable, "-c", fake], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert result.returncode != 0 and "rclpy" in result.stderr


@pytest.mark.parametrize("package", ["etilc_sim", "etilc_ros/laws"])
def test_core_sources_do_not_mention_rclpy(package: str) -> None:
    sources = sorted((REPO / package).rglob("*.py"))
    assert sources, package
    offenders = [str(p.relative_to(REPO)) for p in sources if "rclpy" in p.read_text(encoding="utf-8")]
    assert offenders == []

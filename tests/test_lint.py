"""The linter runs as a test (rules in pyproject.toml [tool.ruff])."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def test_ruff_finds_nothing() -> None:
    done = subprocess.run([sys.executable, "-m", "ruff", "check", "--no-cache", str(REPO)], capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0, done.stdout + done.stderr


def test_the_controller_node_stays_thin() -> None:
    """The node only translates messages to core calls and back (etilc_ros/control holds the
    per-sample logic): it grew past its 300 lines once, unnoticed, with the gravity hold."""
    lines = (REPO / "etilc_ros" / "nodes" / "controller.py").read_text().count("\n")
    assert lines < 300, f"etilc_ros/nodes/controller.py has {lines} lines"

"""The trial manager stops the arm and the trial, and says why, when a bound is passed or a
node stops answering; the launcher exits 3 and keeps what was done."""

from __future__ import annotations

import json
import re
import subprocess
import time
from pathlib import Path

import pytest

from tests.ros.conftest import REPO, Procs, etilc
from tests.ros.faults import child_pid, freeze, read_until, resume


def overlay(tmp_path: Path, text: str) -> str:
    path = tmp_path / "overlay.yaml"
    path.write_text(text)
    return str(path)


def launch(tmp_path: Path, env: dict[str, str], domain_id: int, extra: str, iterations: int = 3):
    summary = tmp_path / "summary.json"
    argv = etilc("launch", "--config", "config/paper.yaml", "--config", overlay(tmp_path, extra), "--mode",
                 "lockstep", "--iterations", str(iterations), "--domain-id", str(domain_id), "--json", str(summary))
    done = subprocess.run(argv, env=env, cwd=REPO, capture_output=True, text=True, timeout=180)
    return done, (json.loads(summary.read_text()) if summary.exists() else None)


def test_torque_bound_aborts(tmp_path: Path, ros_env: dict[str, str], domain_id: int) -> None:
    done, summary = launch(tmp_path, ros_env, domain_id, "/**:\n  ros__parameters:\n    abort:\n      max_tau_nm: 5.0\n")
    assert done.returncode == 3, done.stdout + done.stderr
    assert "exceeds abort.max_tau_nm = 5" in done.stdout
    assert summary is not None and summary["aborted"] is True and summary["iterations"] == []
    assert "max_tau_nm" in summary["reason"]


def test_tracking_error_bound_aborts_after_the_iteration(tmp_path: Path, ros_env: dict[str, str], domain_id: int) -> None:
    done, summary = launch(tmp_path, ros_env, domain_id,
                           "etilc_trial_manager:\n  ros__parameters:\n    abort:\n      max_j_rad: 0.06\n")
    assert done.returncode == 3, done.stdout + done.stderr
    assert summary is not None and [it["k"] for it in summary["iterations"]] == [0]  # J_0 = 0.0745 > 0.06
    assert "exceeds abort.max_j_rad = 0.06" in summary["reason"]


@pytest.mark.parametrize(("module", "node"), [("etilc_ros.nodes.controller", "etilc_controller"),
                                             ("etilc_ros.nodes.sim", "etilc_sim"),
                                             ("etilc_ros.nodes.trial_manager", "etilc_trial_manager")])
def test_a_frozen_node_aborts_the_trial_and_is_named(
    procs: Procs, tmp_path: Path, domain_id: int, module: str, node: str
) -> None:
    """SIGSTOP one node mid-trial: the trial manager names that node, not the one it stalls."""
    summary = tmp_path / "summary.json"
    extra = overlay(tmp_path, "etilc_trial_manager:\n  ros__parameters:\n    timeout_s: 2.0\n")
    stack = procs.start(*etilc("launch", "--config", "config/paper.yaml", "--config", extra, "--mode", "lockstep",
                               "--iterations", "20", "--domain-id", str(domain_id), "--json", str(summary)))
    frozen = child_pid(stack, module)
    lines = read_until(stack, "1/20")
    time.sleep(1.0)
    freeze(frozen)
    try:
        out, _ = stack.communicate(timeout=60)
    finally:
        resume(frozen)
    out = "".join(lines) + out
    assert stack.returncode == 3, out
    assert f"trial aborted: {node} stopped answering" in out
    assert json.loads(summary.read_text())["aborted"] is True
    # the launcher continued the stopped node with its SIGINT: it stopped cleanly, not by SIGKILL
    logs = Path(re.search(r"logs in (\S+)", out).group(1))
    if node == "etilc_controller":
        assert "shutdown: zero effort commanded" in (logs / "etilc_controller.log").read_text()

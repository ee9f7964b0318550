"""`etilc launch --mode auto` measures the machine first; one that cannot hold the rate (here:
thresholds no machine meets) runs the paper's experiment in lockstep, equal to offline to 1e-9."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from pathlib import Path

import pytest

from etilc_ros.config import load_config
from etilc_ros.experiment import OfflineExperiment
from tests.ros.conftest import REPO, Procs, etilc
from tests.ros.faults import child_pid

ITERATIONS = 2
SEED = 7
# T = 1 s; a measurement of 1 s that no machine passes (no late tick allowed, and a stall limit of 0 samples).
STRICT = ("/**:\n  ros__parameters:\n    trial: {period_s: 1.0}\n"
          "etilc_launcher:\n  ros__parameters:\n    floor: {duration_s: 1.0, max_late_fraction: 0.0, max_stall_fraction: 0.0}\n")


@pytest.fixture
def strict(tmp_path: Path) -> list[str]:
    path = tmp_path / "strict.yaml"
    path.write_text(STRICT, encoding="utf-8")
    return [str(REPO / "config" / "paper.yaml"), str(path)]


def test_auto_falls_back_to_lockstep_and_equals_offline(strict: list[str], tmp_path: Path, ros_env: dict[str, str],
                                                         domain_id: int) -> None:
    experiment = OfflineExperiment(load_config(strict), seed=SEED)
    want = [experiment.run_iteration().j for _ in range(ITERATIONS)]
    summary = tmp_path / "summary.json"
    argv = etilc("launch", "--config", strict[0], "--config", strict[1], "--mode", "auto", "--iterations", str(ITERATIONS),
                 "--seed", str(SEED), "--domain-id", str(domain_id), "--json", str(summary))
    done = subprocess.run(argv, env=ros_env, cwd=REPO, capture_output=True, text=True, timeout=240)
    assert done.returncode == 0, done.stdout + done.stderr
    lines = done.stdout.splitlines()
    machine = [line for line in lines if line.startswith("machine: bare round trip at 1000 Hz for 1 s: late ")]
    assert len(machine) == 1 and ": cannot hold the rate (" in machine[0], done.stdout
    assert "machine: cannot hold 1000 Hz: running the trial in lockstep instead" in done.stdout
    assert f"iterations, seed {SEED}, lockstep, multi-process" in done.stdout
    data = json.loads(summary.read_text())
    assert data["status"] == "done" and data["mode"] == "lockstep" and data["mode_requested"] == "auto"
    assert data["config"]["mode"] == "lockstep" and data["config"]["etilc_sim"]["mode"] == "lockstep"
    assert [it["J"] for it in data["iterations"]] == pytest.approx(want, rel=0, abs=1e-9)
    floor = data["floor"]
    assert floor["holds"] is False and floor["verdict"].startswith("cannot hold the rate: ")
    assert floor["rate_hz"] == 1000.0 and floor["ticks"] == 1000 and 0 <= floor["late"] <= floor["ticks"]
    assert floor["late_fraction"] == pytest.approx(floor["late"] / floor["ticks"])
    assert 0.0 < floor["latency_p50_s"] <= floor["latency_p99_s"] <= floor["latency_max_s"]
    assert floor["criterion"] == {"max_late_fraction": 0.0, "max_stall_fraction": 0.0, "max_bad_samples": 20}


def test_realtime_is_forced_with_a_warning(strict: list[str], tmp_path: Path, ros_env: dict[str, str],
                                           domain_id: int) -> None:
    summary = tmp_path / "summary.json"
    argv = etilc("launch", "--config", strict[0], "--config", strict[1], "--mode", "realtime", "--iterations", "1",
                 "--domain-id", str(domain_id), "--json", str(summary))
    done = subprocess.run(argv, env=ros_env, cwd=REPO, capture_output=True, text=True, timeout=240)
    assert done.returncode in (0, 3), done.stdout + done.stderr  # a noisy machine may abort the realtime trial
    assert "WARNING: this machine cannot hold 1000 Hz; running realtime as --mode realtime asks" in done.stdout
    assert "iterations, seed 0, realtime, multi-process" in done.stdout
    data = json.loads(summary.read_text())
    assert data["mode"] == "realtime" and data["mode_requested"] == "realtime" and data["floor"]["holds"] is False


def test_sigterm_while_measuring_writes_an_interrupted_summary(tmp_path: Path, procs: Procs) -> None:
    """The measurement runs before the stack's own signal handling: SIGTERM there still ends in
    a summary (`status: interrupted`), exit 143, and the measuring children end with the launcher."""
    long = tmp_path / "long.yaml"
    long.write_text("etilc_launcher:\n  ros__parameters:\n    floor: {duration_s: 30.0}\n", encoding="utf-8")
    summary = tmp_path / "summary.json"
    stack = procs.start(*etilc("launch", "--config", "config/paper.yaml", "--config", str(long), "--iterations", "1",
                               "--domain-id", procs.env["ROS_DOMAIN_ID"], "--json", str(summary)))
    measuring = child_pid(stack, "etilc_ros.floor")
    time.sleep(1.0)
    os.kill(stack.pid, signal.SIGTERM)
    out, _ = stack.communicate(timeout=30)
    assert stack.returncode == 143, out
    data = json.loads(summary.read_text())
    assert data["status"] == "interrupted" and data["reason"] == "interrupted by SIGTERM"
    assert data["mode_requested"] == "auto" and data["floor"] is None and data["iterations"] == []
    time.sleep(0.5)
    assert not Path(f"/proc/{measuring}").exists() or "etilc_ros.floor" not in Path(f"/proc/{measuring}/cmdline").read_text()

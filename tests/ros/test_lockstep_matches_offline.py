"""A lockstep ROS run reproduces the offline run sample by sample: the same J_k to 1e-9."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest

from etilc_ros.config import load_config
from etilc_ros.experiment import OfflineExperiment
from etilc_ros.laws import IterationMemory
from tests.ros.conftest import REPO, etilc

ITERATIONS = 3


@pytest.fixture(scope="module")
def offline() -> OfflineExperiment:
    experiment = OfflineExperiment(load_config([REPO / "config" / "paper.yaml"]), seed=7)
    for _ in range(ITERATIONS):
        experiment.run_iteration()
    return experiment


@pytest.fixture(scope="module")
def offline_rows(offline: OfflineExperiment) -> list[dict[str, object]]:
    experiment = OfflineExperiment(load_config([REPO / "config" / "paper.yaml"]), seed=7)
    return [experiment.run_iteration().as_dict() for _ in range(ITERATIONS)]


@pytest.fixture(scope="module")
def offline_j(offline_rows: list[dict[str, object]]) -> list[float]:
    return [float(row["J"]) for row in offline_rows]  # type: ignore[arg-type]


@pytest.mark.parametrize("in_process", [False, True], ids=["multi-process", "in-process"])
def test_lockstep_reproduces_offline(
    in_process: bool, offline: OfflineExperiment, offline_j: list[float], offline_rows: list[dict[str, object]],
    tmp_path: Path, ros_env: dict[str, str], domain_id: int,
) -> None:
    summary = tmp_path / "summary.json"
    argv = etilc("launch", "--config", "config/paper.yaml", "--mode", "lockstep", "--iterations", str(ITERATIONS),
                 "--seed", "7", "--domain-id", str(domain_id), "--json", str(summary))
    if in_process:
        argv.append("--in-process")
    done = subprocess.run(argv, env=ros_env, cwd=REPO, capture_output=True, text=True, timeout=240)
    assert done.returncode == 0, done.stdout + done.stderr
    assert f"{ITERATIONS}/{ITERATIONS}" in done.stdout  # a progress line per iteration
    data = json.loads(summary.read_text())
    ros_j = [it["J"] for it in data["iterations"]]
    assert [it["k"] for it in data["iterations"]] == list(range(ITERATIONS))
    assert ros_j == pytest.approx(offline_j, rel=0, abs=1e-9)
    for it, row in zip(data["iterations"], offline_rows):  # what the proof tracks, as offline
        for key in ("s_sq_integral", "theta_norm", "eta_norm"):
            assert it[key] == pytest.approx(row[key], rel=1e-12), key
    # The controller's checkpoint after the last iteration is the offline memory, exactly.
    memory = IterationMemory.load(Path(data["checkpoint_dir"]) / "etilc_memory.npz")
    assert memory.iteration == ITERATIONS
    for name, values in offline.law.memory.signals.items():
        assert np.array_equal(memory.signals[name], values), name
    for it in data["iterations"]:
        loop = it["loop"]
        # a stale command in lockstep is a second answer to a state republished after the timeout
        # (a slow round trip on a loaded machine): never more than the states answered again
        assert loop["ticks"] == 5000 and loop["late"] == 0 and loop["stale"] <= loop["resent"]
        assert loop["answered"] == 5000 and loop["unanswered"] == 0  # every state answered, each with a latency
        assert 0.0 < loop["latency_p50_s"] <= loop["latency_p99_s"] <= loop["latency_max_s"]


# A driver that adds the arm's gravity (plant.gravity_compensated) and a controller that subtracts it,
# theta starting from zero instead of the URDF's parameters (theta0)
COMPENSATED = ("/**:\n  ros__parameters:\n    arm: {gravity_compensated: true}\n"
               "etilc_sim:\n  ros__parameters:\n    plant: {gravity_compensated: true}\n"
               "etilc_controller:\n  ros__parameters:\n    theta0: zero\n")


@pytest.mark.parametrize("overlay", ["", COMPENSATED], ids=["uncompensated", "compensated-theta0-zero"])
def test_the_panda_in_lockstep_reproduces_offline(overlay: str, tmp_path: Path, ros_env: dict[str, str],
                                                  domain_id: int) -> None:
    """7 joints from the URDF, gravity, a payload ramp at the flange: the same J_k as offline, 1e-9;
    also with a gravity-compensating driver (arm.gravity_compensated, plant.gravity_compensated)."""
    short = tmp_path / "short.yaml"
    short.write_text("/**:\n  ros__parameters:\n    trial: {period_s: 1.0, t_eps_s: 0.6}\n")
    configs = [str(REPO / "config" / "panda.yaml"), str(short)]
    if overlay:
        extra = tmp_path / "overlay.yaml"
        extra.write_text(overlay)
        configs.append(str(extra))
    experiment = OfflineExperiment(load_config(configs), seed=3)
    want = [experiment.run_iteration().j for _ in range(2)]
    summary = tmp_path / "summary.json"
    argv = etilc("launch", *[arg for path in configs for arg in ("--config", path)], "--mode", "lockstep", "--iterations", "2",
                 "--seed", "3", "--domain-id", str(domain_id), "--json", str(summary))
    done = subprocess.run(argv, env=ros_env, cwd=REPO, capture_output=True, text=True, timeout=240)
    assert done.returncode == 0, done.stdout + done.stderr
    data = json.loads(summary.read_text())
    assert [it["J"] for it in data["iterations"]] == pytest.approx(want, rel=0, abs=1e-9)
    assert all(len(it["q0"]) == 7 for it in data["iterations"])


def test_a_motion_from_a_file_in_lockstep_reproduces_offline(tmp_path: Path, ros_env: dict[str, str],
                                                              domain_id: int) -> None:
    """reference.file (the two-link pick CSV, relative to its overlay): the nodes read the same motion, the
    same J_k as offline to 1e-9, and the launch line names it."""
    configs = [str(REPO / "config" / "paper.yaml"), str(REPO / "config" / "two_link_pick.yaml")]
    experiment = OfflineExperiment(load_config(configs), seed=5)
    want = [experiment.run_iteration().j for _ in range(2)]
    summary = tmp_path / "summary.json"
    argv = etilc("launch", "--config", configs[0], "--config", configs[1], "--mode", "lockstep", "--iterations", "2",
                 "--seed", "5", "--in-process", "--domain-id", str(domain_id), "--json", str(summary))
    done = subprocess.run(argv, env=ros_env, cwd=REPO, capture_output=True, text=True, timeout=240)
    assert done.returncode == 0, done.stdout + done.stderr
    assert f"motion {REPO / 'config' / 'motions' / 'two_link_pick.csv'} (5 points, 4 s)" in done.stdout
    data = json.loads(summary.read_text())
    assert [it["J"] for it in data["iterations"]] == pytest.approx(want, rel=0, abs=1e-9)

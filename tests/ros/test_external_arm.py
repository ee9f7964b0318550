"""The stack drives an arm that is not etilc_sim, through the arm contract alone.

The arm is tests/ros/mock_arm.py, a ros2_control-style driver: reliable QoS, Float64MultiArray on
`/effort_controller/commands`, joints `shoulder`/`elbow` among others, a Trigger home service
that lands near the start pose, a wall-clock 1 kHz loop with jitter and lost states, its own
integrator and friction. `etilc launch` runs with `config/ros2_control.yaml`, as the README's
real-arm section says, in realtime: arm and stack at 250 Hz (`config/250hz.yaml`), a rate a noisy
shared machine holds (at 1 kHz such a machine makes every iteration invalid, which tests the
machine, not the stack).
"""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from tests.ros.conftest import REPO, Procs, etilc
from tests.ros.faults import read_until
from tests.ros.test_mock_arm import MockProcess

OVERLAY = str(REPO / "config" / "ros2_control.yaml")
RATE_250HZ = str(REPO / "config" / "250hz.yaml")
ARM_250HZ = ("--period", "0.004")  # the mock arm's loop at the stack's rate
SAMPLES = 1251  # T / dt + 1 states per iteration at 250 Hz (5 s)
DRIVER_PRIORITY = ("--rt-priority", "40")  # as a real arm's driver runs (ignored without the privilege)
# A loaded machine stalls now and then; such an iteration is invalid and run again (tests/ros/test_safety.py)
PATIENT = "/**:\n  ros__parameters:\n    trial: {max_retries: 10}\n"


def launch(tmp_path: Path, env: dict[str, str], domain_id: int, iterations: int, extra: str = "",
           timeout_s: float = 240.0, *more: str) -> tuple[subprocess.CompletedProcess[str], dict | None]:
    summary = tmp_path / "summary.json"
    argv = etilc("launch", "--config", "config/paper.yaml", "--config", OVERLAY, "--config", RATE_250HZ,
                 "--iterations", str(iterations),
                 "--domain-id", str(domain_id), "--json", str(summary), *more)
    if extra:
        path = tmp_path / "extra.yaml"
        path.write_text(extra)
        argv += ["--config", str(path)]
    done = subprocess.run(argv, env=env, cwd=REPO, capture_output=True, text=True, timeout=timeout_s)
    return done, (json.loads(summary.read_text()) if summary.exists() else None)


def test_trigger_reset_learns_on_a_ros2_control_arm_and_leaves_zero_effort(
    procs: Procs, tmp_path: Path, ros_env: dict[str, str], domain_id: int
) -> None:
    arm = MockProcess(procs, "--drop", "0.01", "--jitter-us", "200", *ARM_250HZ, *DRIVER_PRIORITY)
    arm.wait_started()
    bag = tmp_path / "bag"
    done, summary = launch(tmp_path, ros_env, domain_id, 6, PATIENT, 400.0, "--record", str(bag))
    assert done.returncode == 0, done.stdout + done.stderr
    assert "arm: external driver" in done.stdout and "6/6" in done.stdout
    assert summary is not None
    entries = summary["iterations"]
    valid = [it for it in entries if it["valid"]]
    j = [it["J"] for it in valid]
    assert [it["k"] for it in valid] == list(range(6))
    print("external arm, trigger: J_k", [round(v, 6) for v in j], "runs", len(entries), "missing",
          [it["loop"]["missing"] for it in entries])
    assert j[5] < 0.75 * j[0], j
    for it in entries:
        loop = it["loop"]
        assert "late" not in loop  # nothing came from a simulator
        assert loop["missing"] > 0  # the arm drops 1 % of its states: counted, and the iteration still ends
        assert loop["states"] + loop["missing"] == SAMPLES
        assert 0.0 < loop["age_p50_s"] <= loop["age_p99_s"]
    # q0 is what the arm reported after each home: near (not at) the home pose, never twice the same
    q0 = [tuple(it["q0"]) for it in entries]
    assert len(set(q0)) == len(entries)
    assert all(abs(q - h) <= 0.06 for pose in q0 for q, h in zip(pose, (1.05, 0.85)))
    status, counts = arm.stop()
    assert status == 0
    assert counts["homes"] == len(entries)  # one home before every run of an iteration
    assert counts["final_effort"] == [0.0, 0.0]  # what the arm applies after the trial

    # The bag holds the arm's own topics; the report pairs each unstamped command with its state.
    from etilc_ros.config import load_config
    from etilc_ros.report import read_bag

    config = load_config([REPO / "config" / "paper.yaml", OVERLAY, RATE_250HZ])
    data = read_bag(bag, config.shared.joint_names, "/joint_states", "/effort_controller/commands")
    assert [it.k for it in data.complete] == [it["k"] for it in entries]
    for it, want in zip(data.complete, entries):
        assert float(it.report["J"]) == want["J"]
        assert it.t_cmd.size >= 0.9 * want["loop"]["states"]  # the commands, with the states they answered
        # J from the bag's states that a command answered: the controller reads the newest state
        # only, so the bag may hold states it never saw (superseded before it read them)
        answered = np.isin(np.round(it.t * 1e9).astype(np.int64), np.round(it.t_cmd * 1e9).astype(np.int64))
        if np.count_nonzero(answered) == want["loop"]["states"]:  # the recorder kept every state the controller used
            used = dataclasses.replace(it, t=it.t[answered], q=it.q[answered], dq=it.dq[answered])
            j_bag = used.j_from_states(config.shared.reference, config.shared.t_eps_s, config.shared.grid)
            assert j_bag == pytest.approx(want["J"], rel=1e-6)


def test_homing_reset_drives_the_arm_home_before_each_iteration(
    procs: Procs, tmp_path: Path, ros_env: dict[str, str], domain_id: int
) -> None:
    # Nothing homes the mock in this mode, so its vessel must stop filling to stay the same each iteration.
    arm = MockProcess(procs, "--payload-rate", "0", "--no-home-service", *ARM_250HZ, *DRIVER_PRIORITY)
    arm.wait_started()
    extra = ("/**:\n  ros__parameters:\n    trial: {max_retries: 10}\n    arm:\n      reset: homing\n"
             "      home_q_rad: [1.0, 0.8]\n      homing: {tolerance_rad: 0.01, tolerance_radps: 0.02}\n")
    done, summary = launch(tmp_path, ros_env, domain_id, iterations=3, extra=extra)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "homing to [1.0, 0.8]" in done.stdout
    assert summary is not None
    j = [it["J"] for it in summary["iterations"] if it["valid"]]
    assert len(j) == 3 and j[2] < j[0], j
    for it in summary["iterations"]:
        assert all(abs(q - h) < 0.011 for q, h in zip(it["q0"], (1.0, 0.8))), it["q0"]  # started once home
        assert all(abs(v) < 0.021 for v in it["dq0"]), it["dq0"]
    status, counts = arm.stop()
    assert status == 0 and counts["final_effort"] == [0.0, 0.0]


FAST_TIMEOUT = "etilc_trial_manager:\n  ros__parameters:\n    timeout_s: 4.0\n"


@pytest.mark.parametrize(
    ("mock_args", "extra", "expected"),
    [
        (("--no-home-service",), "", "arm.reset_service /mock_arm/home did not answer within 4 s"),
        (("--home-fails",), "", "arm.reset_service /mock_arm/home failed: home refused"),
        (("--silent",), "", "no state on /joint_states within 4 s"),
        (("--controller", "other_controller"), "",
         "etilc_controller was not linked to the arm within 4 s: no subscriber of /effort_controller/commands "
         "(the arm's) is matched with the controller's publisher yet"),
        ((), "/**:\n  ros__parameters:\n    joint_names: [base, wrist]\n",
         "no state on /joint_states carries joint_names ['base', 'wrist']"),
    ],
    ids=["no-service", "service-fails", "silent-driver", "deaf-driver", "wrong-joints"],
)
def test_a_broken_arm_is_refused_before_anything_moves(
    procs: Procs, tmp_path: Path, ros_env: dict[str, str], domain_id: int, mock_args: tuple[str, ...], extra: str,
    expected: str,
) -> None:
    arm = MockProcess(procs, *mock_args, *ARM_250HZ)
    arm.wait_started()
    done, summary = launch(tmp_path, ros_env, domain_id, iterations=2, extra=FAST_TIMEOUT + extra, timeout_s=90)
    assert done.returncode == 3, done.stdout + done.stderr
    assert expected in done.stdout, done.stdout
    assert summary is not None and summary["iterations"] == [] and expected in summary["reason"]
    status, counts = arm.stop()
    assert status == 0
    assert counts["final_effort"] == [0.0, 0.0]
    if mock_args[:1] in ((), ("--silent",), ("--controller",)):
        assert counts["homes"] == 0  # nothing was reset: the trial never got past its first check


def test_trigger_without_a_service_is_a_config_error(tmp_path: Path, ros_env: dict[str, str], domain_id: int) -> None:
    done, _ = launch(tmp_path, ros_env, domain_id, iterations=1,
                     extra="/**:\n  ros__parameters:\n    arm:\n      reset_service: ''\n", timeout_s=60)
    assert done.returncode == 1
    assert done.stderr.strip().splitlines()[-1] == (
        "ERROR: /**: arm.reset: trigger needs arm.reset_service, the std_srvs/Trigger that homes the arm")


def test_ctrl_c_mid_iteration_leaves_the_arm_at_zero_effort(
    procs: Procs, tmp_path: Path, ros_env: dict[str, str], domain_id: int
) -> None:
    """SIGINT to the launcher while the controller commands the arm: its shutdown commands zero."""
    arm = MockProcess(procs, *ARM_250HZ, *DRIVER_PRIORITY)
    arm.wait_started()
    stack = procs.start(*etilc("launch", "--config", "config/paper.yaml", "--config", OVERLAY, "--config", RATE_250HZ,
                               "--iterations", "5",
                               "--domain-id", str(domain_id)))
    lines = read_until(stack, "1/5")
    time.sleep(2.0)  # iteration 1 runs: tens of N m on the arm
    os.kill(stack.pid, signal.SIGINT)
    out, _ = stack.communicate(timeout=60)
    assert stack.returncode == 130, "".join(lines) + out
    status, counts = arm.stop()
    assert status == 0 and counts["final_effort"] == [0.0, 0.0]

"""The stack on a 7-joint Panda with gravity behind a ros2_control-style driver: the stand-in of
`tests/ros/mock_arm.py --plant panda` (Pinocchio's ABA on franka_description's URDF, 0.1 kg m^2
reflected rotor inertia, a payload ramp to 1.5 kg at the flange, viscous friction 0.5 N m s/rad the
controller does not model; 9 joints in its JointState, 7 efforts on /effort_controller/commands, a
Trigger home near q_d(0)), with or without the driver compensating the arm's own gravity, arm and
stack at 250 Hz (a rate a noisy shared machine holds), `config/panda.yaml` + `config/panda_fci.yaml`.
"""

from __future__ import annotations

import json
import subprocess
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import JointState

from etilc_ros.config import load_config, write_node_parameter_file
from etilc_ros.nodes.controller import ControllerNode
from tests.ros.conftest import REPO, Procs, etilc
from tests.ros.probe import TestNode, stack_node
from tests.ros.test_mock_arm import MockProcess

PANDA_ARM = ("--plant", "panda", "--period", "0.004", "--rt-priority", "40")
CONFIGS = ("config/panda.yaml", "config/panda_fci.yaml")
RATE_250HZ = "/**:\n  ros__parameters:\n    trial: {dt_s: 0.004, max_retries: 10}\n"
COMPENSATED = "/**:\n  ros__parameters:\n    arm: {gravity_compensated: true}\n"
ITERATIONS = 6


def launch(tmp_path: Path, env: dict[str, str], domain_id: int, iterations: int, *extra: str,
           timeout_s: float = 300.0) -> tuple[subprocess.CompletedProcess[str], dict | None]:
    summary = tmp_path / "summary.json"
    argv = etilc("launch", *[a for c in CONFIGS for a in ("--config", c)], "--iterations", str(iterations),
                 "--domain-id", str(domain_id), "--json", str(summary))
    for i, text in enumerate((RATE_250HZ, *extra)):
        path = tmp_path / f"extra{i}.yaml"
        path.write_text(text)
        argv += ["--config", str(path)]
    done = subprocess.run(argv, env=env, cwd=REPO, capture_output=True, text=True, timeout=timeout_s)
    return done, (json.loads(summary.read_text()) if summary.exists() else None)


def learned(procs: Procs, tmp_path: Path, env: dict[str, str], domain_id: int, compensated: bool) -> list[dict]:
    arm = MockProcess(procs, *PANDA_ARM, *(("--gravity-compensated",) if compensated else ()))
    arm.wait_started()
    done, summary = launch(tmp_path, env, domain_id, ITERATIONS, *((COMPENSATED,) if compensated else ()))
    assert done.returncode == 0, done.stdout + done.stderr
    assert summary is not None
    status, counts = arm.stop()
    assert status == 0 and counts["commands_rejected"] == 0, counts
    valid = [it for it in summary["iterations"] if it["valid"]]
    assert [it["k"] for it in valid] == list(range(ITERATIONS))
    return valid


def test_a_compensating_driver_learns_as_one_that_does_not(
    procs: Procs, tmp_path: Path, ros_env: dict[str, str], domain_id: int
) -> None:
    """With arm.gravity_compensated: true the controller keeps gravity in its regressor (theta learns
    the payload's weight) and subtracts the URDF's G(q) from every command: it learns as on the same
    arm without compensation; both start from the URDF's parameters (theta0: model) and stay
    inside the effort limits (87 and 12 N m: no clip, every iteration valid)."""
    rows = {}
    for compensated in (True, False):
        out = tmp_path / ("compensated" if compensated else "plain")
        out.mkdir()
        rows[compensated] = learned(procs, out, ros_env, domain_id, compensated)
    for compensated, valid in rows.items():
        j = [it["J"] for it in valid]
        s_sq = [it["s_sq_integral"] for it in valid]
        peak = max(it["max_abs_tau"] for it in valid)
        print(f"panda, driver {'compensates' if compensated else 'does not compensate'} gravity: J_k",
              [round(v, 5) for v in j], f"best {min(j):.5f} (k = {int(np.argmin(j))}), int s^T s",
              [round(v, 5) for v in s_sq], f"peak |tau| {peak:.1f} N m")
        # Quiet, J_5 <= J_0 / 3 (README's table). J_k is a sup over the iteration, and beside
        # ../shared/tools/steal.py (20-35 of 1250 samples missing per iteration) it is set by the
        # worst stall: over 13 such runs (26 arms) the least J_k of k >= 3 was 0.0062-0.0139
        # against J_0 = 0.026-0.032, so J_0 / 2 failed some. The integral of s^T s ((41), which the
        # proof tracks) fell 4.5-8.9 times by then in every one: a fall of 3 is what noise did not
        # break and what an arm that does not learn cannot show; every J_k must still be below J_0.
        assert min(s_sq[3:]) <= s_sq[0] / 3, s_sq
        assert max(j[1:]) < j[0], j
        assert all(it["loop"]["clamped"] == 0 for it in valid)
    # learned alike: the least integral of s^T s of k >= 3 within 1.5 times of each other (0.90-1.19
    # in those 13 runs; the best J_k of the two arms were 2.1 times apart in one, the integrals 1.1)
    s_on, s_off = [min(it["s_sq_integral"] for it in rows[c][3:]) for c in (True, False)]
    assert s_off / 1.5 <= s_on <= 1.5 * s_off, (s_on, s_off)


def positions(probe: TestNode, seconds: float) -> tuple[np.ndarray, np.ndarray]:
    """The driven joints' positions (panda_joint1..7) at the first state and `seconds` later."""
    got: list[tuple[float, np.ndarray]] = []

    def on_state(msg: JointState) -> None:
        order = [msg.name.index(f"panda_joint{i}") for i in range(1, 8)]
        got.append((time.monotonic(), np.array([msg.position[i] for i in order])))

    probe.node.create_subscription(JointState, "/joint_states", on_state, 10)
    assert probe.spin_until(lambda: bool(got), 10.0)
    start = got[-1][0]
    assert probe.spin_until(lambda: got[-1][0] >= start + seconds, seconds + 10.0)
    return got[0][1], got[-1][1]


@pytest.mark.parametrize("idle", ["hold", "zero"])
def test_between_iterations_hold_keeps_the_arm_and_zero_lets_it_fall(
    idle: str, procs: Procs, tmp_path: Path, domain_id: int
) -> None:
    """An arm whose driver does not compensate gravity, with the controller idle (after an iteration,
    while the trial manager homes the arm, before the first): arm.idle: hold (the default here)
    answers every state with the URDF's gravity torque minus damping, and the arm stays within
    0.01 rad over 2 s; zero effort (the controller answers nothing) lets it fall. The stand-in
    carries no payload here: the hold knows the URDF's links, not a load the arm picked up (its
    weight would make the arm sink at weight / arm.hold.kd)."""
    arm = MockProcess(procs, *PANDA_ARM, "--payload-rate", "0", "--home-velocity-spread", "0")
    arm.wait_started()
    config = load_config([REPO / c for c in CONFIGS], {"/**": {"trial.dt_s": 0.004, "arm.idle": idle}})
    assert config.shared.arm.idle == idle
    parameters = write_node_parameter_file(tmp_path / "controller.yaml", config)
    probe = TestNode(domain_id, "gravity_probe")
    try:
        with stack_node(ControllerNode, domain_id, str(parameters)) as controller:
            executor = SingleThreadedExecutor(context=controller.context)
            executor.add_node(controller)
            spinning = threading.Event()
            spinning.set()

            def spin() -> None:
                while spinning.is_set():
                    executor.spin_once(timeout_sec=0.01)

            thread = threading.Thread(target=spin, daemon=True)
            thread.start()
            try:
                deadline = time.monotonic() + 20.0  # discovery: the controller takes states, the driver its commands
                while time.monotonic() < deadline and not (
                        controller.states_total > 25 and controller.command_pub.get_subscription_count() > 0):
                    time.sleep(0.05)
                assert controller.states_total > 25, "the controller got no states"
                assert probe.call("/mock_arm/home").success  # near q_d(0) again, at rest, under the idle command
                time.sleep(0.2)
                first, last = positions(probe, 2.0)
            finally:
                spinning.clear()
                thread.join(timeout=5.0)
                executor.shutdown()
    finally:
        probe.close()
    status, counts = arm.stop()
    drift = float(np.max(np.abs(last - first)))
    print(f"arm.idle: {idle}: drift over 2 s with the controller idle {drift:.4f} rad; driver: {counts}")
    if idle == "hold":
        assert drift < 0.01
    else:
        assert drift > 0.1  # falling
    assert status == 0 and counts["commands_rejected"] == 0
    assert (counts["commands_taken"] > 400) == (idle == "hold"), counts  # hold answers each state (250 Hz)

"""Bounded torque and stalls that teach nothing: an iteration whose commands were clipped, or
that ran through a stall, is reported invalid and not committed; a stalled one is run again, a
clipped one ends the trial (run again, it would clip again: etilc_ros/control/trial.py)."""

from __future__ import annotations

import json
import re
import sys
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from etilc_ros.config import load_config
from etilc_ros.experiment import OfflineExperiment
from tests.ros.conftest import REPO, Procs, etilc
from tests.ros.faults import child_pid, freeze, read_until


def overlay(tmp_path: Path, text: str) -> str:
    path = tmp_path / "overlay.yaml"
    path.write_text(text)
    return str(path)


def test_a_clipped_iteration_is_invalid_and_ends_the_trial(tmp_path: Path, ros_env: dict[str, str], domain_id: int) -> None:
    extra = overlay(tmp_path, "/**:\n  ros__parameters:\n    limits:\n      effort_nm: [5.0, 5.0]\n"
                              "    trial:\n      max_retries: 1\n")
    summary = tmp_path / "summary.json"
    bag = tmp_path / "bag"
    done = subprocess.run(etilc("launch", "--config", "config/paper.yaml", "--config", extra, "--mode", "lockstep",
                                "--iterations", "3", "--domain-id", str(domain_id), "--json", str(summary),
                                "--checkpoint-dir", str(tmp_path / "ck"), "--record", str(bag)),
                          env=ros_env, cwd=REPO, capture_output=True, text=True, timeout=180)
    assert done.returncode == 3, done.stdout + done.stderr
    assert done.stdout.count("INVALID: ") == 1 and "INVALID, run again" not in done.stdout
    data = json.loads(summary.read_text())
    assert [(it["k"], it["valid"], it["rerun"]) for it in data["iterations"]] == [(0, False, False)]
    for it in data["iterations"]:
        assert it["loop"]["clamped"] > 0 and "clipped to the effort limits" in it["reason"]
        first = re.search(r"\(first at sample (\d+): (joint[12]) (\S+) -> (\S+) N m by limits.effort_nm 5\)", it["reason"])
        assert first is not None, it["reason"]  # where, which joint, what it asked and got, which limit
        assert abs(float(first.group(3))) > 5.0 and abs(float(first.group(4))) == 5.0
        assert it["max_abs_tau"] > 5.0  # what the law asked for; the arm got at most 5 (the simulator checks)
    assert data["status"] == "aborted"
    assert data["reason"] == ("iteration 0 was invalid (a clip repeats when the iteration is run again from the same "
                              "initial state with the same memory): " + data["iterations"][0]["reason"])
    assert not (tmp_path / "ck" / "etilc_memory.npz").exists()  # nothing invalid was committed
    from etilc_ros.report import read_bag

    commanded = np.concatenate([it.tau for it in read_bag(bag, ["joint1", "joint2"]).iterations])
    assert commanded.size > 1000 and np.max(np.abs(commanded)) <= 5.0  # what was sent never passed the limits


RATE_250HZ = str(REPO / "config" / "250hz.yaml")  # a rate a noisy shared machine holds


@pytest.mark.parametrize("stalled", ["controller", "sim"])
def test_after_a_stall_in_realtime_the_loop_recovers(
    procs: Procs, tmp_path: Path, domain_id: int, stalled: str
) -> None:
    """A 1.5 s SIGSTOP of the controller (or the simulator) in iteration 1, realtime at 250 Hz:
    never beyond the limits; that iteration invalid and run again; the first command after the
    stall answers the newest state (after the controller's stall no backlog of old states in any
    queue: the simulator saw no command answer a state more than four samples older than its
    newest); the next valid iteration
    as late as the one before the stall; the valid J_k within 5 % of the offline run."""
    iterations = 3
    extra = overlay(tmp_path, "/**:\n  ros__parameters:\n    limits:\n      effort_nm: [60.0, 30.0]\n"
                              "    trial:\n      max_retries: 10\n")
    summary = tmp_path / "summary.json"
    stack = procs.start(*etilc("launch", "--config", "config/paper.yaml", "--config", RATE_250HZ, "--config", extra,
                               "--mode", "realtime", "--iterations", str(iterations), "--seed", "3",
                               "--domain-id", str(domain_id), "--json", str(summary)))
    pid = child_pid(stack, f"etilc_ros.nodes.{stalled}")
    # wait for iteration 0's line, then stall the node in the middle of iteration 1
    lines = read_until(stack, f"1/{iterations}", skip="INVALID")
    time.sleep(2.0)
    freeze(pid, 1.5)
    out, _ = stack.communicate(timeout=150)
    out = "".join(lines) + out
    assert stack.returncode == 0, out
    data = json.loads(summary.read_text())
    entries = data["iterations"]
    valid = [it for it in entries if it["valid"]]
    assert [it["k"] for it in valid] == list(range(iterations)), out
    invalid = [it for it in entries if not it["valid"]]
    stalled_runs = [it for it in invalid if it["k"] == 1 and "consecutive samples" in it["reason"]]
    print(f"{stalled} stall: per entry (k, valid, late, stale, stale_behind_max, expired)",
          [(it["k"], it["valid"], it["loop"]["late"], it["loop"]["stale"], it["loop"]["stale_behind_max"],
            it["loop"]["expired"]) for it in entries])
    assert stalled_runs, invalid  # the stall was seen, and not learned from
    # No backlog: the controller answers no state older than state.max_age_samples (2) when it
    # takes it, so a stale command is at most that plus what a host stealing the CPU for a few ms
    # adds to one answer (1-2 samples at 250 Hz). A queue worked off one by one leaves the loop as
    # far behind as the queue is deep: 9 with the old depth of 10, 65 seen from the transport's
    # buffers before the controller dropped expired states. (A stalled simulator still receives,
    # after its stall, the answer to its last state before it: one stale command as far behind as
    # the stall is long, rejected.)
    if stalled == "controller":
        assert stalled_runs[0]["loop"]["stale_behind_max"] <= 4, stalled_runs[0]["loop"]
    for it in entries:
        assert it["max_abs_tau"] <= 60.0 or not it["valid"]
    before = next(it for it in valid if it["k"] == 0)["loop"]
    after = next(it for it in valid if it["k"] == 1)["loop"]
    # recovered: as late as before the stall (2x, and at least 1 % of the samples: noise, not a backlog)
    assert after["late"] <= max(2 * before["late"], after["ticks"] // 100), (before, after)
    config = load_config([REPO / "config" / "paper.yaml", RATE_250HZ])
    offline = OfflineExperiment(config, seed=3)
    reference = [offline.run_iteration().j for _ in range(iterations)]
    print("valid J_k", [round(it["J"], 6) for it in valid], "offline", [round(j, 6) for j in reference])
    for it, want in zip(valid, reference):
        assert it["J"] == pytest.approx(want, rel=0.05), (it["J"], want)


def test_a_second_state_publisher_aborts_the_trial_naming_the_topic(
    procs: Procs, tmp_path: Path, domain_id: int
) -> None:
    summary = tmp_path / "summary.json"
    stack = procs.start(*etilc("launch", "--config", "config/paper.yaml", "--mode", "lockstep", "--iterations", "20",
                               "--domain-id", str(domain_id), "--json", str(summary)))
    lines = read_until(stack, "1/20")
    procs.start(sys.executable, "-m", "tests.ros.faults", "--topic", "/joint_states")
    out, _ = stack.communicate(timeout=120)
    out = "".join(lines) + out
    assert stack.returncode == 3, out
    assert "/joint_states has 2 publishers" in out and "/impostor" in out, out
    data = json.loads(summary.read_text())
    offline = OfflineExperiment(load_config([REPO / "config" / "paper.yaml"]))
    for it in data["iterations"]:  # what was learned before the stranger came is the offline run's
        assert it["J"] == pytest.approx(offline.run_iteration().j, rel=0, abs=1e-9)


def test_a_stack_no_lock_shows_is_found_by_the_dds_probe(ros_env: dict[str, str], domain_id: int) -> None:
    """A stack of another host (or container) holds no lock here: the launcher's DDS probe finds
    it in its default time (4 s) and nothing starts. The stranger has been up a while, as a
    running stack is: its first announcements are over, so it answers only at its next periodic
    one (every 3 s), which a 1.5 s probe missed 8 times in 20."""
    from tests.ros.probe import TestNode

    other = TestNode(domain_id, "etilc_controller")
    try:
        time.sleep(1.5)
        env = {k: v for k, v in ros_env.items() if k != "ETILC_STACK_PROBE_S"}
        done = subprocess.run(etilc("launch", "--config", "config/paper.yaml", "--mode", "lockstep", "--iterations",
                                    "1", "--domain-id", str(domain_id)), env=env, cwd=REPO, capture_output=True,
                              text=True, timeout=60)
    finally:
        other.close()
    assert done.returncode == 1, done.stdout + done.stderr
    assert f"ERROR: ROS_DOMAIN_ID={domain_id} already has an etilc stack (etilc_controller): " in done.stderr
    assert "etilc launch: law" not in done.stdout  # nothing started


def test_a_second_stack_on_the_domain_is_refused_and_the_first_finishes(
    procs: Procs, tmp_path: Path, ros_env: dict[str, str], domain_id: int
) -> None:
    summary = tmp_path / "summary.json"
    first = procs.start(*etilc("launch", "--config", "config/paper.yaml", "--mode", "lockstep", "--iterations", "3",
                               "--seed", "7", "--domain-id", str(domain_id), "--json", str(summary)))
    lines = read_until(first, "1/3")
    started = time.monotonic()
    second = subprocess.run(etilc("launch", "--config", "config/paper.yaml", "--mode", "lockstep", "--iterations", "1",
                                  "--domain-id", str(domain_id)), env=ros_env, cwd=REPO, capture_output=True,
                            text=True, timeout=60)
    assert second.returncode == 1, second.stdout + second.stderr
    print(f"second stack refused in {time.monotonic() - started:.2f} s: {second.stderr.strip()}")
    assert time.monotonic() - started < 15.0
    assert f"ERROR: ROS_DOMAIN_ID={domain_id} already has an etilc stack (" in second.stderr
    assert "--domain-id" in second.stderr and "(etilc_" in second.stderr
    out, _ = first.communicate(timeout=120)
    assert first.returncode == 0, "".join(lines) + out
    offline = OfflineExperiment(load_config([REPO / "config" / "paper.yaml"]), seed=7)
    got = [it["J"] for it in json.loads(summary.read_text())["iterations"]]
    assert got == pytest.approx([offline.run_iteration().j for _ in range(3)], rel=0, abs=1e-9)

"""Nothing lost: every exit leaves a summary (and a bag, and a checkpoint) that agree, and a
resumed run is a continuation."""

from __future__ import annotations

import json
import os
import signal
import subprocess
from pathlib import Path

import numpy as np
import pytest

from etilc_ros.config import load_config
from etilc_ros.experiment import OfflineExperiment
from tests.ros.conftest import REPO, Procs, etilc
from tests.ros.faults import child_pid, freeze, read_until, resume


def launch_args(domain_id: int, iterations: int, *more: str) -> list[str]:
    return etilc("launch", "--config", "config/paper.yaml", "--mode", "lockstep", "--iterations", str(iterations),
                 "--seed", "7", "--domain-id", str(domain_id), *more)


def test_three_and_three_resumed_iterations_are_six(tmp_path: Path, ros_env: dict[str, str], domain_id: int) -> None:
    checkpoints = tmp_path / "ck"
    runs = []
    for part in (1, 2):
        summary = tmp_path / f"part{part}.json"
        done = subprocess.run(launch_args(domain_id, 3, "--checkpoint-dir", str(checkpoints), "--json", str(summary),
                                          "--in-process"),  # checkpoints are the controller's, however composed
                              env=ros_env, cwd=REPO, capture_output=True, text=True, timeout=240)
        assert done.returncode == 0, done.stdout + done.stderr
        runs.append((done.stdout, json.loads(summary.read_text())))
    (out1, first), (out2, second) = runs
    assert "resuming" not in out1 and f"resuming at iteration 3 from {checkpoints}" in out2
    assert "   4/6  J_3 = " in out2 and "   6/6  J_5 = " in out2  # progress numbers the iterations k
    assert [it["k"] for it in first["iterations"]] == [0, 1, 2]
    assert [it["k"] for it in second["iterations"]] == [3, 4, 5]
    assert second["first_iteration"] == 3 and second["status"] == "done"
    offline = OfflineExperiment(load_config([REPO / "config" / "paper.yaml"]), seed=7)
    six = [offline.run_iteration() for _ in range(6)]
    got = [it["J"] for it in first["iterations"] + second["iterations"]]
    assert got == pytest.approx([r.j for r in six], rel=0, abs=1e-9)
    assert [it["q0"] for it in second["iterations"]] == [[float(v) for v in r.q0] for r in six[3:]]  # same starts


@pytest.mark.parametrize(("sig", "code"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)], ids=["ctrl-c", "sigterm"])
def test_a_signal_leaves_a_summary_and_a_bag_of_what_was_done(
    procs: Procs, tmp_path: Path, domain_id: int, sig: int, code: int
) -> None:
    summary, bag = tmp_path / "summary.json", tmp_path / "bag"
    stack = procs.start(*launch_args(domain_id, 20, "--json", str(summary), "--record", str(bag)),
                        start_new_session=True)
    lines = read_until(stack, "2/20")
    if sig == signal.SIGINT:
        os.killpg(stack.pid, sig)  # Ctrl-C in a terminal: the whole process group
    else:
        os.kill(stack.pid, sig)
    out, _ = stack.communicate(timeout=60)
    out = "".join(lines) + out
    assert stack.returncode == code, out
    assert "Traceback" not in out, out
    data = json.loads(summary.read_text())
    assert data["status"] == "interrupted" and signal.Signals(sig).name in data["reason"]
    ks = [it["k"] for it in data["iterations"]]
    assert ks[:2] == [0, 1]
    from etilc_ros.report import read_bag

    reports = read_bag(bag, ["joint1", "joint2"]).reports
    assert [int(r["k"]) for r in reports][:2] == [0, 1]
    assert [float(r["J"]) for r in reports[:2]] == [it["J"] for it in data["iterations"][:2]]
    assert not list(bag.glob("*.tmp")) and not list(bag.glob("**/*.tmp"))


def test_a_frozen_recorder_fails_the_run(procs: Procs, tmp_path: Path, domain_id: int) -> None:
    summary, bag = tmp_path / "summary.json", tmp_path / "bag"
    stack = procs.start(*launch_args(domain_id, 4, "--json", str(summary), "--record", str(bag)))
    recorder = child_pid(stack, "etilc_ros.nodes.recorder")
    lines = read_until(stack, "1/4")
    freeze(recorder)
    try:
        out, _ = stack.communicate(timeout=90)
    finally:
        resume(recorder)
    out = "".join(lines) + out
    assert stack.returncode == 1, out
    data = json.loads(summary.read_text())
    assert data["status"] == "failed" and "etilc_recorder" in data["reason"], data["reason"]


def refused_launch(domain_id: int, ros_env: dict[str, str], more: list[str]) -> subprocess.CompletedProcess[str]:
    """A 1-iteration launch with `more` arguments that must be refused: nothing started."""
    done = subprocess.run(launch_args(domain_id, 1, *more), env=ros_env, cwd=REPO, capture_output=True, text=True,
                          timeout=60)
    assert "etilc launch:" not in done.stdout  # nothing started
    return done


def test_what_cannot_work_is_refused_before_anything_starts(
    tmp_path: Path, ros_env: dict[str, str], domain_id: int
) -> None:
    garbage = tmp_path / "ck"
    garbage.mkdir()
    (garbage / "etilc_memory.npz").write_bytes(b"PK\x03\x04 not a checkpoint")
    cases = [
        (["--json", "/proc/1/summary.json"], "--json /proc/1/summary.json cannot be written"),
        (["--checkpoint-dir", str(garbage)], f"{garbage / 'etilc_memory.npz'} is not a checkpoint of law etilc"),
        (["--checkpoint-dir", "/proc/1/ck"], "checkpoint_dir /proc/1/ck is not writable"),
    ]
    for more, expected in cases:
        done = refused_launch(domain_id, ros_env, more)
        assert done.returncode == 1, done.stdout + done.stderr
        lines = done.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("ERROR: ") and expected in lines[0], done.stderr


def test_checkpoint_dir_from_the_config_file_is_honoured(tmp_path: Path, ros_env: dict[str, str], domain_id: int) -> None:
    checkpoints = tmp_path / "from_config"
    overlay = tmp_path / "overlay.yaml"
    overlay.write_text(f"etilc_controller:\n  ros__parameters:\n    checkpoint_dir: {checkpoints}\n")
    done = subprocess.run([*launch_args(domain_id, 1), "--config", str(overlay)], env=ros_env, cwd=REPO,
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stdout + done.stderr
    from etilc_ros.laws import IterationMemory

    memory = IterationMemory.load(checkpoints / "etilc_memory.npz")
    assert memory.iteration == 1 and np.all(np.isfinite(memory.signals["theta"]))


def test_a_replay_runs_the_learned_memory_and_leaves_it_byte_identical(
    tmp_path: Path, ros_env: dict[str, str], domain_id: int
) -> None:
    import hashlib

    checkpoints = tmp_path / "ck"
    learn, replay = tmp_path / "learn.json", tmp_path / "replay.json"
    done = subprocess.run(launch_args(domain_id, 4, "--checkpoint-dir", str(checkpoints), "--json", str(learn),
                                      "--in-process"),
                          env=ros_env, cwd=REPO, capture_output=True, text=True, timeout=240)
    assert done.returncode == 0, done.stdout + done.stderr
    memory = checkpoints / "etilc_memory.npz"
    before = hashlib.sha256(memory.read_bytes()).hexdigest()
    done = subprocess.run(launch_args(domain_id, 2, "--replay", str(checkpoints), "--json", str(replay), "--in-process"),
                          env=ros_env, cwd=REPO, capture_output=True, text=True, timeout=240)
    assert done.returncode == 0, done.stdout + done.stderr
    assert hashlib.sha256(memory.read_bytes()).hexdigest() == before
    assert sorted(p.name for p in checkpoints.iterdir()) == ["etilc_memory.npz"]
    assert (f"replay: the memory of {checkpoints} (learned in iterations 0..3), learning off: iterations 4..5"
            in done.stdout)
    assert "   5/6  J_4 = " in done.stdout and "   6/6  J_5 = " in done.stdout  # as a resumed run numbers them
    learned, replayed = json.loads(learn.read_text()), json.loads(replay.read_text())
    assert learned["replay"] is False and replayed["replay"] is True and replayed["status"] == "done"
    assert [it["k"] for it in replayed["iterations"]] == [4, 5]
    last = learned["iterations"][-1]["J"]
    for it in replayed["iterations"]:
        assert it["J"] == pytest.approx(last, rel=0.10)
    # the same numbers as `etilc offline --replay` on the same seed
    offline = OfflineExperiment(load_config([REPO / "config" / "paper.yaml"]), seed=7, replay=str(checkpoints))
    assert [it["J"] for it in replayed["iterations"]] == pytest.approx([r.j for r in offline.run(2)], rel=0, abs=1e-9)
    assert hashlib.sha256(memory.read_bytes()).hexdigest() == before


def test_a_replay_of_what_is_not_a_checkpoint_is_refused_before_anything_starts(
    tmp_path: Path, ros_env: dict[str, str], domain_id: int
) -> None:
    other = tmp_path / "other"
    other.mkdir()
    (other / "ptype_memory.npz").write_bytes(b"PK\x03\x04")
    cases = [
        (["--replay", str(tmp_path / "none")], f"--replay {tmp_path / 'none'} does not exist"),
        (["--replay", str(other)], f"--replay {other} has no memory of law etilc: no etilc_memory.npz (it has "
                                   f"ptype_memory.npz)"),
        (["--replay", str(other), "--checkpoint-dir", str(other)], "not allowed with argument"),
    ]
    for more, expected in cases:
        done = refused_launch(domain_id, ros_env, more)
        assert done.returncode != 0, done.stdout + done.stderr
        assert expected in done.stderr, done.stderr
    assert not (tmp_path / "none").exists()

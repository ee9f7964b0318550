"""`etilc offline --replay DIR`: the memory learned in DIR, run with learning off and left as it is."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import pytest

from etilc_ros.cli import EXIT_ERROR, main
from etilc_ros.config import load_config
from etilc_ros.control.checkpoint import CheckpointError, memory_path
from etilc_ros.experiment import OfflineExperiment

REPO = Path(__file__).resolve().parents[1]
PAPER = str(REPO / "config" / "paper.yaml")


def overlay(tmp_path: Path, name: str, text: str) -> str:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return str(path)


def digest(directory: Path) -> dict[str, str]:
    """Every file of `directory` by name, with the SHA-256 of its bytes."""
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(directory.iterdir())}


@pytest.fixture(scope="module")
def learned(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[float]]:
    """A checkpoint of 8 iterations of the paper's run, and their J_k."""
    directory = tmp_path_factory.mktemp("learned") / "ck"
    summary = directory.parent / "learn.json"
    assert main(["offline", "--config", PAPER, "--iterations", "8", "--checkpoint-dir", str(directory),
                 "--json", str(summary)]) == 0
    return directory, [row["J"] for row in json.loads(summary.read_text())["iterations"]]


def test_a_replay_leaves_the_memory_byte_identical_and_reports_every_iteration(
    learned: tuple[Path, list[float]], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    directory, learned_j = learned
    before = digest(directory)
    assert list(before) == ["etilc_memory.npz"]
    capsys.readouterr()
    out = tmp_path / "replay.json"
    assert main(["offline", "--config", PAPER, "--iterations", "3", "--replay", str(directory), "--json", str(out)]) == 0
    stdout = capsys.readouterr().out
    assert digest(directory) == before  # nothing written, nothing changed
    assert f"replay: the memory of {directory} (learned in iterations 0..7), learning off: iterations 8..10" in stdout
    data = json.loads(out.read_text())
    assert data["replay"] is True and data["first_iteration"] == 8 and data["checkpoint_dir"] == str(directory)
    assert data["config"]["etilc_controller"]["replay"] is True
    assert data["config"]["etilc_controller"]["checkpoint_dir"] == str(directory)
    rows = data["iterations"]
    assert [row["k"] for row in rows] == [8, 9, 10]
    for row in rows:
        assert f"{row['k']:>4}  {row['J']:12.6f}" in stdout  # every iteration reported with its J
        assert row["J"] == pytest.approx(learned_j[-1], rel=0.10)  # the learned tracking, kept
    # each replayed iteration starts from the same memory: only its initial state (seed, k) differs
    replayed = [row["J"] for row in rows]
    assert max(replayed) - min(replayed) < 0.01 * learned_j[-1]


def test_a_replay_is_the_next_learned_iteration_without_its_commit(learned: tuple[Path, list[float]]) -> None:
    """Learning off: the iteration runs as the law runs it from the replayed memory (its in-iteration
    terms, which are also its feedback, included), and what it learned is dropped."""
    directory, _ = learned
    config = load_config([PAPER])
    replay = OfflineExperiment(config, replay=str(directory))
    resumed = OfflineExperiment(config, checkpoint_dir=None)
    resumed.law.load_memory(replay.law.memory)
    memory_before = {k: v.copy() for k, v in replay.law.memory.signals.items()}
    first = replay.run_iteration()
    again = replay.run_iteration()
    learning = resumed.run_iteration()
    assert (first.k, again.k, learning.k) == (8, 9, 8)
    assert first.j == learning.j  # the same law, the same memory, the same initial state
    assert replay.law.iteration == 8 and resumed.law.iteration == 9
    for name, values in memory_before.items():
        assert (replay.law.memory.signals[name] == values).all()
    assert replay.replay and not resumed.replay


def test_a_replay_writes_no_checkpoint_even_when_asked(learned: tuple[Path, list[float]], tmp_path: Path) -> None:
    directory, _ = learned
    elsewhere = tmp_path / "elsewhere"
    experiment = OfflineExperiment(load_config([PAPER]), checkpoint_dir=str(elsewhere), replay=str(directory))
    experiment.run(1)
    assert not elsewhere.exists()


def test_replay_and_checkpoint_dir_exclude_each_other(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    with pytest.raises(SystemExit):
        main(["offline", "--config", PAPER, "--replay", str(tmp_path), "--checkpoint-dir", str(tmp_path)])
    assert "not allowed with argument" in capsys.readouterr().err


def refusal(capsys: pytest.CaptureFixture[str], *argv: str) -> str:
    """The one line `etilc offline --replay` prints when it refuses, after status 1 and no table."""
    capsys.readouterr()
    assert main(["offline", "--config", PAPER, "--iterations", "1", *argv]) == EXIT_ERROR
    captured = capsys.readouterr()
    assert "J_k" not in captured.out  # nothing ran
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("ERROR: "), captured.err
    return lines[0]


def test_a_missing_or_empty_replay_dir_is_refused(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    missing = tmp_path / "nothing"
    assert refusal(capsys, "--replay", str(missing)) == (
        f"ERROR: --replay {missing} does not exist: give the checkpoint directory of a run that learned "
        f"(its --checkpoint-dir, or runs/<time>/checkpoints)")
    afile = tmp_path / "a_file"
    afile.write_text("x")
    assert refusal(capsys, "--replay", str(afile)).startswith(f"ERROR: --replay {afile} is not a directory")
    empty = tmp_path / "empty"
    empty.mkdir()
    assert refusal(capsys, "--replay", str(empty)) == (
        f"ERROR: --replay {empty} has no memory of law etilc: no etilc_memory.npz")
    (empty / "etilc_memory.npz").write_bytes(b"PK\x03\x04 not a checkpoint")
    assert refusal(capsys, "--replay", str(empty)).startswith(
        f"ERROR: {empty / 'etilc_memory.npz'} is not a checkpoint of law etilc for this arm: ")


def test_a_memory_of_another_law_is_refused(learned: tuple[Path, list[float]], capsys: pytest.CaptureFixture[str],
                                            tmp_path: Path) -> None:
    directory, _ = learned
    assert refusal(capsys, "--replay", str(directory), "--law", "ptype") == (
        f"ERROR: --replay {directory} has no memory of law ptype: no ptype_memory.npz (it has etilc_memory.npz)")
    renamed = tmp_path / "renamed"
    renamed.mkdir()
    (renamed / "ptype_memory.npz").write_bytes((directory / "etilc_memory.npz").read_bytes())
    line = refusal(capsys, "--replay", str(renamed), "--law", "ptype")
    assert line.startswith(f"ERROR: {renamed / 'ptype_memory.npz'} is not a checkpoint of law ptype for this arm: ")
    assert "etilc" in line


def test_a_memory_of_other_joints_or_another_grid_is_refused(
    learned: tuple[Path, list[float]], capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    directory, _ = learned
    path = memory_path(directory, "etilc")
    joints = overlay(tmp_path, "joints.yaml", "/**:\n  ros__parameters:\n    joint_names: [shoulder, elbow]\n")
    assert refusal(capsys, "--replay", str(directory), "--config", joints) == (
        f"ERROR: {path} is not a checkpoint of law etilc for this arm: it was learned with joints joint1,joint2, "
        f"this run has shoulder,elbow")
    shorter = overlay(tmp_path, "short.yaml", "/**:\n  ros__parameters:\n    trial:\n      period_s: 4.0\n")
    assert refusal(capsys, "--replay", str(directory), "--config", shorter) == (
        f"ERROR: {path} is not a checkpoint of law etilc for this arm: it was learned with trial.period_s 5.0, "
        f"this run has 4.0")
    arm = overlay(tmp_path, "arm.yaml", "/**:\n  ros__parameters:\n    robot:\n      link_lengths_m: [1.0, 0.5]\n")
    line = refusal(capsys, "--replay", str(directory), "--config", arm)
    assert line.startswith(f"ERROR: {path} is not a checkpoint of law etilc for this arm: it was learned with arm ")
    assert "l2=0.6 m" in line and "l2=0.5 m" in line


def test_a_memory_without_its_identity_is_checked_by_its_samples(
    learned: tuple[Path, list[float]], capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    """A checkpoint written before the memory said what it was learned on: the grid's sample count decides."""
    import dataclasses

    from etilc_ros.laws import IterationMemory

    directory, _ = learned
    old = tmp_path / "old"
    old.mkdir()
    memory = IterationMemory.load(memory_path(directory, "etilc"))
    dataclasses.replace(memory, meta={}).save(memory_path(old, "etilc"))
    shorter = overlay(tmp_path, "short.yaml", "/**:\n  ros__parameters:\n    trial:\n      period_s: 4.0\n")
    assert refusal(capsys, "--replay", str(old), "--config", shorter) == (
        f"ERROR: {memory_path(old, 'etilc')} is not a checkpoint of law etilc for this arm: it has 5001 samples per "
        f"iteration, this run's grid 4001 (trial.period_s / trial.dt_s + 1)")
    with pytest.raises(CheckpointError):
        OfflineExperiment(load_config([PAPER, shorter]), replay=str(old))


def test_a_memory_of_no_learned_iteration_is_refused(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    from etilc_ros.config import make_law
    from etilc_ros.control.checkpoint import save_checkpoint

    config = load_config([PAPER])
    fresh = tmp_path / "fresh"
    fresh.mkdir()
    save_checkpoint(make_law(config.controller, config.shared), fresh, config.shared)
    assert refusal(capsys, "--replay", str(fresh)) == (
        f"ERROR: --replay {fresh}: etilc_memory.npz holds no learned iteration (iteration 0)")

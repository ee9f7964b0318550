"""The controller's checkpoint: its learned memory in a directory, to resume from or to replay.

`DIR/<law>_memory.npz` holds the memory after the last valid iteration (`IterationMemory`),
with what it was learned on (`identity`: the arm model, its joints, the grid) in its `meta`.
A run with `checkpoint_dir` resumes there and keeps learning (`resume_iteration`); a replay
(`etilc offline|launch --replay DIR`) runs the motion with that memory and learning off
(`replay_memory`, `ControllerCore(learning=False)`) and writes nothing.

No ROS here: `etilc offline`, the launcher and the controller node call the same functions.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from etilc_ros.laws import IterationMemory, LearningLaw
from etilc_ros.laws.errors import MemoryFormatError


class CheckpointError(RuntimeError):
    """A checkpoint directory that cannot be used as asked (one line: the path and why)."""


def memory_path(directory: str | Path, law: str) -> Path:
    """Where a checkpoint directory keeps the memory of `law`."""
    return Path(directory) / f"{law}_memory.npz"


def identity(shared: object) -> dict[str, str]:
    """What a memory is learned on, as text: the arm model (`robot.model`, the URDF's ends), its
    joints by name, and the sample grid (`trial.dt_s`, `trial.period_s`). `shared`: a `SharedConfig`."""
    grid = shared.grid  # type: ignore[attr-defined]
    urdf = shared.urdf  # type: ignore[attr-defined]
    arm = str(shared.robot_model)  # type: ignore[attr-defined]
    if urdf is not None:
        arm += f" {Path(urdf.path).name if urdf.path else 'robot.description'} {urdf.base_link}..{urdf.tip_link}"
    else:
        geometry = shared.geometry  # type: ignore[attr-defined]
        arm += f" l1={geometry.l1_m:g} m l2={geometry.l2_m:g} m"
    return {"arm": arm, "joint_names": ",".join(shared.joint_names),  # type: ignore[attr-defined]
            "trial.dt_s": repr(float(grid.dt_s)), "trial.period_s": repr(float(grid.period_s))}


def save_checkpoint(law: LearningLaw, directory: str | Path, shared: object) -> Path:
    """Write the law's committed memory into `directory`, with its `identity`; the path written."""
    return dataclasses.replace(law.memory, meta=identity(shared)).save(memory_path(directory, law.name))


def _mismatch(memory: IterationMemory, expected: dict[str, str]) -> str:
    """Why `memory` was not learned on `expected` ('' when it was, or when it does not say)."""
    names = {"arm": "arm", "joint_names": "joints", "trial.dt_s": "trial.dt_s", "trial.period_s": "trial.period_s"}
    for key, what in names.items():
        learned = memory.meta.get(key)
        if learned is not None and learned != expected[key]:
            return f"it was learned with {what} {learned}, this run has {expected[key]}"
    return ""


def check_memory(path: Path, memory: IterationMemory, law: LearningLaw, shared: object) -> None:
    """Refuse (`CheckpointError`, one line) a memory of another law, arm, joint count or grid."""
    why = _mismatch(memory, identity(shared))
    if not why:
        try:
            memory.check_fits(law.name, law.memory_shapes())
        except MemoryFormatError as err:
            why = str(err)
            if memory.law == law.name and memory.n_samples != law.grid.n_samples:
                why = (f"it has {memory.n_samples} samples per iteration, this run's grid "
                       f"{law.grid.n_samples} (trial.period_s / trial.dt_s + 1)")
    if why:
        raise CheckpointError(f"{path} is not a checkpoint of law {law.name} for this arm: {why}")


def load_checkpoint(path: Path, law: LearningLaw, shared: object) -> IterationMemory:
    """The memory at `path`, checked against the law, the arm and the grid."""
    try:
        memory = IterationMemory.load(path)
    except MemoryFormatError as err:
        raise CheckpointError(f"{path} is not a checkpoint of law {law.name} for this arm: {err}") from None
    check_memory(path, memory, law, shared)
    return memory


def replay_memory(directory: str | Path, law: LearningLaw, shared: object) -> IterationMemory:
    """`--replay DIR`: the memory learned in DIR for this law, arm and grid; `CheckpointError` (one
    line) when DIR does not exist, holds no memory of the law, or was learned on another arm."""
    folder = Path(directory)
    if not folder.is_dir():
        what = "is not a directory" if folder.exists() else "does not exist"
        raise CheckpointError(f"--replay {directory} {what}: give the checkpoint directory of a run that learned "
                              f"(its --checkpoint-dir, or runs/<time>/checkpoints)")
    path = memory_path(folder, law.name)
    if not path.exists():
        others = sorted(p.name for p in folder.glob("*_memory.npz"))
        found = f" (it has {', '.join(others)})" if others else ""
        raise CheckpointError(f"--replay {directory} has no memory of law {law.name}: no {path.name}{found}")
    memory = load_checkpoint(path, law, shared)
    if memory.iteration == 0:
        raise CheckpointError(f"--replay {directory}: {path.name} holds no learned iteration (iteration 0)")
    return memory


def load_start_memory(law: LearningLaw, shared: object, checkpoint_dir: str | Path | None,
                      replay: str | Path | None) -> str:
    """The memory a run starts from, loaded into `law`: the one learned in `replay` (learning off,
    `replay_memory`), else the checkpoint of `checkpoint_dir` when it holds one (resumed), else
    none. `etilc offline` and the controller node call it. Returns what was loaded, for a log line
    ('' for nothing)."""
    if replay is not None:
        law.load_memory(replay_memory(replay, law, shared))
        return f"replaying the memory of {replay} at iteration {law.iteration}, learning off"
    if checkpoint_dir is not None and memory_path(checkpoint_dir, law.name).exists():
        path = memory_path(checkpoint_dir, law.name)
        law.load_memory(load_checkpoint(path, law, shared))
        return f"resumed from {path} at iteration {law.iteration}"
    return ""

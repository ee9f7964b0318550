"""The per-iteration memory of a learning law: arrays on the sample grid, saved and loaded.

The memory holds what iteration k needs from iteration k-1 (for `etilc`: theta_{k-1}(t) and
eta_{k-1}(t)), plus the index k of the next iteration. Files are `.npz`, written atomically.
"""

from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from etilc_ros.laws.errors import MemoryFormatError


@dataclass
class IterationMemory:
    """Signals learned in the last completed iteration, keyed by name, each `(n_samples, dim)`.

    `iteration` is the index k of the next iteration to run (0 when nothing was learned yet).
    """

    law: str
    n_samples: int
    signals: dict[str, np.ndarray] = field(default_factory=dict)
    iteration: int = 0

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the memory to `path` (`.npz`) atomically: a reader never sees half a file."""
        target = Path(path)
        target.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=target.name, suffix=".tmp")
        try:
            with os.fdopen(fd, "wb") as handle:
                np.savez(
                    handle,
                    __law__=np.array(self.law),
                    __iteration__=np.array(self.iteration),
                    __n_samples__=np.array(self.n_samples),
                    **self.signals,
                )
            os.replace(tmp, target)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        return target

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> IterationMemory:
        """Read a memory written by `save`."""
        try:
            with np.load(Path(path), allow_pickle=False) as data:
                law = str(data["__law__"])
                iteration = int(data["__iteration__"])
                n_samples = int(data["__n_samples__"])
                signals = {k: np.array(data[k]) for k in data.files if not k.startswith("__")}
        except (OSError, KeyError, ValueError) as err:
            raise MemoryFormatError(f"{path}: not an iteration memory ({err})") from err
        return cls(law=law, n_samples=n_samples, signals=signals, iteration=iteration)

    def check_fits(self, law: str, shapes: dict[str, tuple[int, ...]]) -> None:
        """Raise `MemoryFormatError` unless the memory belongs to `law` and has `shapes`."""
        if self.law != law:
            raise MemoryFormatError(f"memory is for law {self.law!r}, not {law!r}")
        for name, shape in shapes.items():
            if name not in self.signals:
                raise MemoryFormatError(f"memory for {law!r} lacks signal {name!r}")
            if self.signals[name].shape != shape:
                raise MemoryFormatError(
                    f"memory signal {name!r} has shape {self.signals[name].shape}, expected {shape}"
                )

"""The per-iteration memory of a learning law: arrays on the sample grid, saved and loaded.

The memory holds what iteration k needs from iteration k-1 (for `etilc`: theta_{k-1}(t) and
eta_{k-1}(t)), plus the index k of the next iteration. Files are `.npz`, written atomically;
`meta` (text keys and values, `__meta__` in the file) says what the memory was learned on (the
arm, its joints, the grid: `etilc_ros.control.checkpoint.identity`); a file without it loads with
an empty `meta`.
"""

from __future__ import annotations

import json
import os
import tempfile
import zipfile
import zlib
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
    meta: dict[str, str] = field(default_factory=dict)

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
                    **({"__meta__": np.array(json.dumps(self.meta, sort_keys=True))} if self.meta else {}),
                    **self.signals,
                )
            os.replace(tmp, target)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        return target

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> IterationMemory:
        """Read a memory written by `save`; anything else raises `MemoryFormatError`, one line."""
        try:
            data = np.load(Path(path), allow_pickle=False)
            if not isinstance(data, np.lib.npyio.NpzFile):  # a bare .npy array, not an archive
                raise MemoryFormatError(f"{path}: not an iteration memory (a single .npy array, not an .npz archive)")
            with data:
                missing = [k for k in ("__law__", "__iteration__", "__n_samples__") if k not in data.files]
                if missing:
                    raise MemoryFormatError(f"{path}: not an iteration memory (an .npz archive without "
                                            f"{', '.join(missing)})")
                law = str(data["__law__"])
                iteration = int(data["__iteration__"])
                n_samples = int(data["__n_samples__"])
                meta = _meta(path, str(data["__meta__"])) if "__meta__" in data.files else {}
                signals = {k: np.array(data[k]) for k in data.files if not k.startswith("__")}
        except MemoryFormatError:
            raise
        except FileNotFoundError:
            raise MemoryFormatError(f"{path}: not an iteration memory (no such file)") from None
        except OSError as err:
            raise MemoryFormatError(f"{path}: not an iteration memory (cannot read it: {err.strerror or err})") from None
        except (zipfile.BadZipFile, EOFError, zlib.error, ValueError, KeyError, TypeError, NotImplementedError,
                RuntimeError, OverflowError) as err:
            # truncated (BadZipFile, EOFError, ValueError of a short array), garbage (numpy's
            # "pickled data" ValueError, as allow_pickle is off), a damaged member (CRC, zlib,
            # a zip header naming a compression or encryption zipfile does not do)
            raise MemoryFormatError(
                f"{path}: not an iteration memory (truncated or not written by etilc: {_one_line(err)})"
            ) from None
        return cls(law=law, n_samples=n_samples, signals=signals, iteration=iteration, meta=meta)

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


def _meta(path: str | os.PathLike[str], text: str) -> dict[str, str]:
    """`__meta__`: a JSON object of strings, else `MemoryFormatError`."""
    try:
        meta = json.loads(text)
    except ValueError:
        meta = None
    if not isinstance(meta, dict) or not all(isinstance(k, str) and isinstance(v, str) for k, v in meta.items()):
        raise MemoryFormatError(f"{path}: not an iteration memory (its __meta__ is not a JSON object of strings)")
    return meta


def _one_line(err: BaseException) -> str:
    """An exception as one short line: numpy's pickle advice is no help for a checkpoint."""
    if isinstance(err, ValueError) and "pickled" in str(err):
        return "not an .npz archive"
    text = " ".join(str(err).split()) or type(err).__name__
    return text if len(text) <= 120 else text[:117] + "..."

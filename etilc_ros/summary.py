"""The JSON summary of a run, shared by `etilc offline` and `etilc launch`.

    {"law": ..., "config": {...}, "iterations": [{"k": 0, "J": ..., "max_abs_tau": ...}, ...]}
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any


class SummaryError(RuntimeError):
    """The JSON summary cannot be written where it was asked for."""


def check_writable(path: str | os.PathLike[str], what: str = "--json") -> Path:
    """Refuse, before anything runs, a summary path that could not be written at the end."""
    target = Path(path)
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=target.parent, prefix=f".{target.name}.", suffix=".probe"):
            pass
    except OSError as err:
        raise SummaryError(f"{what} {path} cannot be written: {err.strerror or err}") from err
    if target.is_dir():
        raise SummaryError(f"{what} {path} is a directory")
    return target


def write_summary(path: str | os.PathLike[str], summary: dict[str, Any]) -> Path:
    """Write atomically: a crashed run leaves the previous summary or none, never half a file."""
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=target.name, suffix=".tmp")
    with os.fdopen(fd, "w", encoding="utf-8") as handle:
        json.dump(summary, handle, indent=2)
        handle.write("\n")
    os.replace(tmp, target)
    return target


def summary(law: str, config: dict[str, Any], iterations: list[dict[str, Any]], **extra: Any) -> dict[str, Any]:
    return {"law": law, "config": config, "iterations": iterations, **extra}

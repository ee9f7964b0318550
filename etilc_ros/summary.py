"""The JSON summary of a run, shared by `etilc offline` and `etilc launch`.

    {"law": ..., "config": {...}, "iterations": [{"k": 0, "J": ..., "max_abs_tau": ...}, ...]}
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any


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

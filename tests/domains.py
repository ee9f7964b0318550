"""ROS domains for tests, unique on this host while they are held: a file lock per domain (as the
launcher's stack locks, etilc_ros/stack_lock.py), so that two test runs side by side (two
checkouts, a test and a benchmark) never share a domain and never hear each other."""

from __future__ import annotations

import fcntl
import os
import random
import tempfile
from pathlib import Path
from typing import IO

LOCK_DIR = Path(tempfile.gettempdir()) / "etilc-test-domains"
_held: dict[int, IO[bytes]] = {}


def claim(low: int, high: int, exclude: tuple[int, ...] = (42,)) -> int:
    """A domain in [low, high) that no other process on this host holds, held until `release`
    (or this process's end)."""
    LOCK_DIR.mkdir(parents=True, exist_ok=True)
    candidates = [d for d in range(low, high) if d not in exclude and d not in _held]
    random.Random(os.getpid() * 1_000_003 + random.randrange(1 << 30)).shuffle(candidates)
    for domain in candidates:
        handle = open(LOCK_DIR / f"{domain}.lock", "wb")  # noqa: SIM115 - held while the domain is in use
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            handle.close()
            continue
        _held[domain] = handle
        return domain
    raise RuntimeError(f"every ROS domain in {low}..{high - 1} is held by another test run on this host")


def release(domain: int) -> None:
    handle = _held.pop(domain, None)
    if handle is not None:
        handle.close()

"""One etilc stack per ROS domain on this host, decided at once by file locks.

The launcher's DDS probe (`launch.etilc_nodes_on_domain`) finds a stack on another host, but on a
loaded machine discovery can take longer than the probe listens. On this host a lock decides
without waiting: each launcher holds an `flock` on a file per node it starts
(`<tmp>/etilc-domain-<id>/<node>.lock`, which names its PID) for its whole life; the kernel
releases it when the launcher exits, however it exits, so no lock is ever left behind.
"""

from __future__ import annotations

import fcntl
import os
import tempfile
from pathlib import Path
from typing import IO, Iterable

LOCK_ROOT_ENV = "ETILC_LOCK_DIR"  # where the lock directories live (default: the temp directory)


class StackLocks:
    """The locks of one launcher's nodes; `release` (or the process's end) frees them."""

    def __init__(self, files: list[IO[str]]) -> None:
        self.files = files

    def release(self) -> None:
        for f in self.files:
            f.close()  # closing the descriptor drops its flock
        self.files = []


def lock_directory(domain_id: int | str) -> Path:
    root = Path(os.environ.get(LOCK_ROOT_ENV) or tempfile.gettempdir())
    return root / f"etilc-domain-{domain_id}"


def holders(domain_id: int | str, node_names: Iterable[str] | None = None) -> dict[str, int]:
    """The nodes (of `node_names`, or any) whose lock another live launcher holds, with its PID."""
    directory = lock_directory(domain_id)
    if not directory.is_dir():
        return {}
    wanted = None if node_names is None else set(node_names)
    held = {}
    for path in sorted(directory.glob("*.lock")):
        name = path.stem
        if wanted is not None and name not in wanted:
            continue
        try:
            with open(path, "r+") as f:
                try:
                    fcntl.flock(f, fcntl.LOCK_SH | fcntl.LOCK_NB)
                except BlockingIOError:
                    text = f.read().strip()
                    held[name] = int(text) if text.isdigit() else -1
        except FileNotFoundError:
            continue
    return held


def claim(domain_id: int | str, node_names: Iterable[str], *, exclusive_domain: bool) -> tuple[StackLocks, dict[str, int]]:
    """Lock each of `node_names` for this process. Returns the locks and what stood in the way:
    a node another launcher holds, or, with `exclusive_domain` (the whole stack), any node held on
    the domain. Nothing is kept locked when something stood in the way."""
    directory = lock_directory(domain_id)
    directory.mkdir(parents=True, exist_ok=True)
    files: list[IO[str]] = []
    blocked: dict[str, int] = {}
    for name in sorted(set(node_names)):
        f = open(directory / f"{name}.lock", "a+")  # noqa: SIM115 - held for the launcher's life
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            f.seek(0)
            text = f.read().strip()
            blocked[name] = int(text) if text.isdigit() else -1
            f.close()
            continue
        f.seek(0)
        f.truncate()
        f.write(str(os.getpid()))
        f.flush()
        files.append(f)
    if exclusive_domain:
        mine = {Path(f.name).stem for f in files}
        blocked.update({n: pid for n, pid in holders(domain_id).items() if n not in mine})
    locks = StackLocks(files)
    if blocked:
        locks.release()
    return locks, blocked

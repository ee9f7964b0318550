"""The fault-injection helper of the end-to-end tests: find a node process the launcher started,
and stop, resume or kill it by PID."""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path


def child_pid(parent: subprocess.Popen[str], module: str, timeout_s: float = 60.0) -> int:
    """PID of the launcher's child running `python -m <module>`."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        for pid in subprocess.run(["pgrep", "-P", str(parent.pid)], capture_output=True, text=True).stdout.split():
            try:
                if module in Path(f"/proc/{pid}/cmdline").read_text().replace("\0", " "):
                    return int(pid)
            except FileNotFoundError:
                continue
        time.sleep(0.2)
    raise AssertionError(f"no child process runs {module}")


def freeze(pid: int, seconds: float | None = None) -> None:
    """SIGSTOP `pid`; with `seconds`, SIGCONT it after that long."""
    os.kill(pid, signal.SIGSTOP)
    if seconds is not None:
        time.sleep(seconds)
        resume(pid)


def resume(pid: int) -> None:
    try:
        os.kill(pid, signal.SIGCONT)
    except ProcessLookupError:
        pass  # the launcher ended it already

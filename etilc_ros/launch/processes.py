"""The launcher's child processes: started with their logs in the run's directory, ended by PID.

Every child dies with the launcher (`die_with_parent`: PR_SET_PDEATHSIG), and `Processes.stop`
ends each one by its PID, never by name.
"""

from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import time
from pathlib import Path
from typing import Callable


def die_with_parent() -> None:  # pragma: no cover - runs in the child
    libc = ctypes.CDLL("libc.so.6", use_errno=True)
    libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG


# The recorder's scheduling priority (nice), when the launcher may raise it: lockstep runs its
# loop flat out, and a recorder starved of CPU on a loaded machine loses best-effort samples in
# the middleware before its queue ever fills (tests/ros/test_record_stack.py beside two busy
# processes lost 3 of 10002). Its work is bounded (about 10-20 % of a core), so it may go first.
RECORDER_NICE = -10


def recorder_child() -> None:  # pragma: no cover - runs in the child
    die_with_parent()
    try:
        os.setpriority(os.PRIO_PROCESS, 0, RECORDER_NICE)
    except OSError:
        pass  # not allowed (no CAP_SYS_NICE): the recorder runs at the normal priority


def is_stopped(pid: int) -> bool:
    """The process is stopped (SIGSTOP, a debugger): it acts on no signal but SIGKILL until continued."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            return f.read().rpartition(b")")[2].split()[0] in (b"T", b"t")
    except (OSError, IndexError):
        return False


class Processes:
    """Child processes started by the launcher, ended by PID."""

    def __init__(self) -> None:
        self.children: dict[str, subprocess.Popen[bytes]] = {}

    def start(self, name: str, argv: list[str], env: dict[str, str], log_dir: Path,
              preexec: Callable[[], None] = die_with_parent) -> None:
        log = open(log_dir / f"{name}.log", "wb")  # noqa: SIM115 - kept open for the child's life
        self.children[name] = subprocess.Popen(
            argv, env=env, stdout=log, stderr=subprocess.STDOUT, preexec_fn=preexec
        )
        log.close()

    def exited(self) -> dict[str, int]:
        return {name: p.returncode for name, p in self.children.items() if p.poll() is not None}

    def stop(self, grace_s: float = 5.0) -> dict[str, int | None]:
        """SIGINT, then SIGTERM, then SIGKILL, each by PID, until every child is gone; returns
        each child's exit status (None if it outlived even SIGKILL's wait). A stopped child is
        continued after the signal, so that it stops as cleanly as the others (the controller's
        last command is zero effort) instead of waiting for SIGKILL."""
        for sig, wait in ((signal.SIGINT, grace_s), (signal.SIGTERM, 2.0), (signal.SIGKILL, 2.0)):
            alive = [p for p in self.children.values() if p.poll() is None]
            if not alive:
                break
            for p in alive:
                try:
                    os.kill(p.pid, sig)
                    if sig != signal.SIGKILL and is_stopped(p.pid):
                        os.kill(p.pid, signal.SIGCONT)
                except ProcessLookupError:
                    pass
            deadline = time.monotonic() + wait
            for p in alive:
                try:
                    p.wait(timeout=max(0.0, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:
                    pass
        return {name: p.poll() for name, p in self.children.items()}

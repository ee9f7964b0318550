"""Fixtures for end-to-end tests: a private ROS domain per test, processes ended by PID."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests import domains

REPO = Path(__file__).resolve().parents[2]
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"


@pytest.fixture
def domain_id() -> Iterator[int]:
    """A domain for this test alone: random in 1..99 (42, `make run`'s, excluded), held by a file
    lock on this host for the test's duration (tests/domains.py)."""
    domain = domains.claim(1, 100)
    try:
        yield domain
    finally:
        domains.release(domain)


@pytest.fixture
def ros_env(domain_id: int) -> dict[str, str]:
    # every test holds its domain by a lock (tests/domains.py), and the launcher's locks find a stack
    # on this host at once: its DDS probe for other hosts (4 s per launch) is left to one test
    # (tests/ros/test_safety.py)
    return {**os.environ, "ROS_DOMAIN_ID": str(domain_id), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
            "PYTHONUNBUFFERED": "1", "ETILC_STACK_PROBE_S": "0"}


class Procs:
    """Processes a test started; `close()` ends each by PID (SIGINT, then SIGKILL)."""

    def __init__(self, env: dict[str, str]) -> None:
        self.env = env
        self.items: list[subprocess.Popen[str]] = []

    def start(self, *argv: str, **kwargs: object) -> subprocess.Popen[str]:
        p = subprocess.Popen(list(argv), env=self.env, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                             text=True, **kwargs)  # type: ignore[call-overload]
        self.items.append(p)
        return p

    def close(self) -> None:
        for p in self.items:
            if p.poll() is None:
                os.kill(p.pid, signal.SIGINT)
        deadline = time.monotonic() + 10.0
        for p in self.items:
            try:
                p.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                os.kill(p.pid, signal.SIGKILL)
                p.wait(timeout=5.0)


@pytest.fixture
def procs(ros_env: dict[str, str]) -> Iterator[Procs]:
    p = Procs(ros_env)
    try:
        yield p
    finally:
        p.close()


def etilc(*args: str) -> list[str]:
    return [sys.executable, "-m", "etilc_ros.cli", *args]


def node(module: str, *ros_args: str) -> list[str]:
    return [sys.executable, "-m", f"etilc_ros.nodes.{module}", "--ros-args", "--params-file",
            str(REPO / "config" / "paper.yaml"), *ros_args]

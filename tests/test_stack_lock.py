"""One etilc stack per domain on this host: the launcher's file locks (etilc_ros/stack_lock.py)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from etilc_ros import stack_lock

STACK = ["etilc_controller", "etilc_launcher", "etilc_sim", "etilc_trial_manager"]


@pytest.fixture(autouse=True)
def lock_root(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    monkeypatch.setenv(stack_lock.LOCK_ROOT_ENV, str(tmp_path))
    return tmp_path


def test_a_second_whole_stack_is_blocked_naming_the_first_pid_until_it_releases() -> None:
    first, blocked = stack_lock.claim(7, STACK, exclusive_domain=True)
    assert blocked == {}
    second, blocked = stack_lock.claim(7, STACK, exclusive_domain=True)
    assert blocked == {name: os.getpid() for name in STACK}
    assert second.files == []  # nothing kept
    assert stack_lock.claim(8, STACK, exclusive_domain=True)[1] == {}  # another domain is free
    first.release()
    third, blocked = stack_lock.claim(7, STACK, exclusive_domain=True)
    assert blocked == {}
    third.release()


def test_two_hosts_sides_share_a_domain_but_not_a_node() -> None:
    arm, blocked = stack_lock.claim(5, ["etilc_sim"], exclusive_domain=False)
    assert blocked == {}
    learner, blocked = stack_lock.claim(5, ["etilc_controller", "etilc_launcher", "etilc_trial_manager"],
                                        exclusive_domain=False)
    assert blocked == {}
    again, blocked = stack_lock.claim(5, ["etilc_sim"], exclusive_domain=False)
    assert list(blocked) == ["etilc_sim"]
    # a whole stack wants the domain to itself: any node held there stands in its way
    whole, blocked = stack_lock.claim(5, STACK, exclusive_domain=True)
    assert sorted(blocked) == STACK
    for locks in (arm, learner):
        locks.release()


def test_a_lock_dies_with_its_process(lock_root: Path) -> None:
    code = (f"import os, sys; sys.path.insert(0, {str(Path(__file__).resolve().parents[1])!r}); "
            "from etilc_ros import stack_lock; locks, held = stack_lock.claim(3, ['etilc_sim'], exclusive_domain=True); "
            "print(os.getpid(), held, flush=True); sys.stdin.readline(); os._exit(9)")
    child = subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
                             env={**os.environ, stack_lock.LOCK_ROOT_ENV: str(lock_root)})
    try:
        assert child.stdout is not None and child.stdin is not None
        pid, held = child.stdout.readline().split(" ", 1)
        assert held.strip() == "{}"
        assert stack_lock.holders(3) == {"etilc_sim": int(pid)}
        child.stdin.write("\n")
        child.stdin.flush()
        assert child.wait(timeout=30) == 9  # killed without releasing anything
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
    assert stack_lock.holders(3) == {}
    locks, blocked = stack_lock.claim(3, ["etilc_sim"], exclusive_domain=True)
    assert blocked == {}
    locks.release()


@pytest.mark.parametrize(("text", "seconds"), [("", 4.0), ("0", 0.0), (" 0.25 ", 0.25)])
def test_the_dds_probe_listens_as_etilc_stack_probe_s_says(monkeypatch: pytest.MonkeyPatch, text: str,
                                                             seconds: float) -> None:
    from etilc_ros.launch import stack_probe_seconds

    monkeypatch.setenv("ETILC_STACK_PROBE_S", text)
    assert stack_probe_seconds() == seconds


@pytest.mark.parametrize("text", ["-1", "soon", "nan", "inf"])
def test_a_bad_etilc_stack_probe_s_is_refused_naming_it(monkeypatch: pytest.MonkeyPatch, text: str) -> None:
    from etilc_ros.launch import LaunchError, stack_probe_seconds

    monkeypatch.setenv("ETILC_STACK_PROBE_S", text)
    with pytest.raises(LaunchError, match=rf"^ETILC_STACK_PROBE_S='{text}' is not a number of seconds >= 0 \(default 4\)$"):
        stack_probe_seconds()

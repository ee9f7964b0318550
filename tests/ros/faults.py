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


def read_until(proc: subprocess.Popen[str], prefix: str, *, skip: str | None = None) -> list[str]:
    """Lines of `proc`'s stdout up to the first that starts with `prefix` (and does not contain
    `skip`): e.g. a progress line, to inject a fault once the trial runs."""
    assert proc.stdout is not None
    lines = []
    for line in proc.stdout:
        lines.append(line)
        if line.strip().startswith(prefix) and (skip is None or skip not in line):
            return lines
    raise AssertionError("no line starting with " + repr(prefix) + ":\n" + "".join(lines))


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


def impostor_main(argv: list[str] | None = None) -> int:
    """`python -m tests.ros.faults --topic /joint_states [--rate HZ]`: a stranger publishing
    plausible joint states (the paper's joints, stamped now) until SIGINT/SIGTERM."""
    import argparse

    import rclpy
    from rclpy.signals import SignalHandlerOptions
    from sensor_msgs.msg import JointState

    parser = argparse.ArgumentParser()
    parser.add_argument("--topic", default="/joint_states")
    parser.add_argument("--rate", type=float, default=100.0)
    parser.add_argument("--joints", default="joint1,joint2")
    args = parser.parse_args(argv)
    stopping: list[int] = []
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda number, _frame: stopping.append(number))
    node = rclpy.create_node("impostor")
    pub = node.create_publisher(JointState, args.topic, 10)
    names = args.joints.split(",")
    print("impostor: publishing", args.topic, flush=True)
    while not stopping:
        msg = JointState(name=names, position=[1.0] * len(names), velocity=[0.0] * len(names))
        msg.header.stamp = node.get_clock().now().to_msg()
        pub.publish(msg)
        time.sleep(1.0 / args.rate)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(impostor_main())

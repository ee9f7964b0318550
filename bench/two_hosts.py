"""Realtime across two hosts: the arm's side and the learning side in two network namespaces
joined by a veth pair (tests/ros/netns.py), with 0, 100 and 200 µs added one way, each way
(an NFQUEUE delayer: `tc netem` is not in this kernel), and the floor (bench/pingpong.py's bare
round trip) across the same link beside each.

    sudo .venv/bin/python bench/two_hosts.py [--iterations 2] [--delays-us 0,100,200] [--floor-ticks 5000]

Needs root, iproute2, iptables (legacy) and the NetfilterQueue package. Prints, per delay, the
stack's late fraction and latency p50/p99 (the simulator's loop statistics, every answered
sample) and the floor's, and their ratios. Traffic stays on the namespaces made here.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "bench"))

from pingpong import run_floor  # noqa: E402

from tests.ros.netns import TwoHosts, missing_tools  # noqa: E402

UDP_SUBNET = {"FASTDDS_BUILTIN_TRANSPORTS": "UDPv4", "ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"}


class Children:
    """Processes started here, ended by PID (the namespaces' delayers and the arm's side)."""

    def __init__(self, env: dict[str, str]) -> None:
        self.env, self.items = env, []

    def start(self, *argv: str) -> subprocess.Popen[str]:
        proc = subprocess.Popen(list(argv), env=self.env, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                text=True)
        self.items.append(proc)
        return proc

    def close(self) -> None:
        for proc in self.items:
            if proc.poll() is None:
                proc.send_signal(2)
        for proc in self.items:
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=5)
        self.items = []


def stack_run(delay_us: float, iterations: int, floor_ticks: int, domain: int) -> dict[str, object]:
    """The stack across the link with `delay_us` each way, then the floor across the same link."""
    hosts = TwoHosts()
    children = Children({**os.environ, **UDP_SUBNET, "PYTHONPATH": str(REPO)})
    try:
        if delay_us:
            hosts.delay(children, delay_us)
        with tempfile.TemporaryDirectory(prefix="etilc-two-hosts-") as tmp:
            overlay = Path(tmp) / "two_hosts.yaml"
            overlay.write_text("etilc_launcher:\n  ros__parameters:\n    discovery: subnet\n"
                               "/**:\n  ros__parameters:\n    trial: {max_retries: 0}\n")
            cfg = ["--config", "config/paper.yaml", "--config", str(overlay), "--mode", "realtime", "--domain-id",
                   str(domain)]
            arm_side = children.start(*hosts.python(hosts.arm, "-m", "etilc_ros.cli", "launch", *cfg, "--nodes", "sim"))
            summary = Path(tmp) / "summary.json"
            subprocess.run(hosts.python(hosts.learner, "-m", "etilc_ros.cli", "launch", *cfg, "--nodes",
                                        "controller,trial_manager", "--iterations", str(iterations), "--json",
                                        str(summary)), env=children.env, cwd=REPO, capture_output=True, text=True,
                           timeout=120 + 10 * iterations)
            data = json.loads(summary.read_text())
            arm_side.send_signal(2)
            arm_side.wait(timeout=30)
        loops = [it["loop"] for it in data["iterations"]]
        ticks = sum(loop["ticks"] for loop in loops)
        figures: dict[str, object] = {
            "status": data["status"], "reason": data["reason"], "iterations": len(loops),
            "valid": sum(1 for it in data["iterations"] if it["valid"]),
            "late": sum(loop["late"] for loop in loops) / max(ticks, 1),
            "p50_ms": sorted(loop["latency_p50_s"] for loop in loops)[len(loops) // 2] * 1e3 if loops else float("nan"),
            "p99_ms": max(loop["latency_p99_s"] for loop in loops) * 1e3 if loops else float("nan"),
        }
        floor = run_floor(floor_ticks, 40, domain, hosts=(hosts.command(hosts.arm), hosts.command(hosts.learner)),
                          env_extra={**UDP_SUBNET})
        figures.update({"floor_late": floor["late"] / max(floor["ticks"], 1),  # type: ignore[operator]
                        "floor_p50_ms": floor["latency_p50_s"] * 1e3, "floor_p99_ms": floor["latency_p99_s"] * 1e3})  # type: ignore[operator]
        return figures
    finally:
        children.close()
        hosts.close()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--iterations", type=int, default=2)
    parser.add_argument("--delays-us", default="0,100,200")
    parser.add_argument("--floor-ticks", type=int, default=5000)
    args = parser.parse_args()
    why = missing_tools()
    if why:
        raise SystemExit(f"bench/two_hosts.py: {why}")
    print("delay (us, each way) | stack late % | p50 ms | p99 ms | floor late % | p50 ms | p99 ms | late ratio | "
          "p99 ratio | outcome")
    for delay in [float(d) for d in args.delays_us.split(",")]:
        f = stack_run(delay, args.iterations, args.floor_ticks, random.randrange(200, 233))
        ratio = f["late"] / f["floor_late"] if f["floor_late"] else float("inf") if f["late"] else 1.0
        print(f"{delay:>6g} | {100 * f['late']:.3f} | {f['p50_ms']:.3f} | {f['p99_ms']:.3f} | "
              f"{100 * f['floor_late']:.3f} | {f['floor_p50_ms']:.3f} | {f['floor_p99_ms']:.3f} | {ratio:.2f} | "
              f"{f['p99_ms'] / max(f['floor_p99_ms'], 1e-9):.2f} | {f['status']} ({f['valid']}/{f['iterations']} valid)"
              f"{': ' + f['reason'] if f['reason'] else ''}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

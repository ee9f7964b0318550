"""Two hosts on one machine: two network namespaces joined by a veth pair, for the two-host tests.

Only loopback and the namespaces made here carry traffic; `close()` removes them (also when a
test fails). Needs root and `ip` (iproute2); packet loss needs `nft` (nftables); delay needs
`iptables-legacy` and the NetfilterQueue package (libnetfilter-queue).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from typing import NoReturn

SUBNET = "10.231.{}.{}"


def missing_tools() -> str:
    """Why the two-host tests cannot run here, or ''."""
    if os.geteuid() != 0:
        return "network namespaces need root"
    if shutil.which("ip") is None:
        return "`ip` (iproute2) is not installed"
    return ""


REQUIRE = "ETILC_REQUIRE_TWO_HOSTS"  # set by .ci/run (root, the network tools installed): no skips


def unavailable(reason: str) -> NoReturn:
    """Skip a two-host test that cannot run here, saying why; fail instead where the two hosts
    are required (CI), so that a missing tool never passes for a test that ran."""
    import pytest

    if os.environ.get(REQUIRE) == "1":
        pytest.fail(f"{reason} ({REQUIRE}=1: this machine must run the two-host tests)", pytrace=False)
    pytest.skip(reason)


def _run(*argv: str) -> None:
    subprocess.run(list(argv), check=True, capture_output=True, text=True, timeout=20)


class TwoHosts:
    """Namespaces `arm` (10.231.N.1) and `learner` (10.231.N.2) joined by veth."""

    def __init__(self) -> None:
        tag = os.getpid() % 100000
        self.net = tag % 250 + 1
        self.arm, self.learner = f"etilc{tag}arm", f"etilc{tag}learn"
        self.arm_if, self.learner_if = f"ea{tag}", f"el{tag}"
        self.made: list[str] = []
        try:
            for ns in (self.arm, self.learner):
                _run("ip", "netns", "add", ns)
                self.made.append(ns)
            _run("ip", "link", "add", self.arm_if, "netns", self.arm, "type", "veth", "peer", "name", self.learner_if,
                 "netns", self.learner)
            for ns, dev, host in ((self.arm, self.arm_if, 1), (self.learner, self.learner_if, 2)):
                _run("ip", "-n", ns, "addr", "add", SUBNET.format(self.net, host) + "/24", "dev", dev)
                _run("ip", "-n", ns, "link", "set", "lo", "up")
                _run("ip", "-n", ns, "link", "set", dev, "up")
                _run("ip", "-n", ns, "route", "add", "224.0.0.0/4", "dev", dev)  # DDS discovery multicast
        except BaseException:
            self.close()
            raise

    def command(self, ns: str, *argv: str) -> list[str]:
        return ["ip", "netns", "exec", ns, *argv]

    def python(self, ns: str, *argv: str) -> list[str]:
        return self.command(ns, sys.executable, *argv)

    def drop(self, percent: int) -> None:
        """Drop `percent` % of the packets each way on the link (nftables in the arm's namespace)."""
        rules = (f"table inet etilc_loss {{\n chain out {{ type filter hook output priority 0; "
                 f"oifname \"{self.arm_if}\" numgen random mod 100 < {percent} drop; }}\n"
                 f" chain in {{ type filter hook input priority 0; "
                 f"iifname \"{self.arm_if}\" numgen random mod 100 < {percent} drop; }}\n}}\n")
        subprocess.run(["ip", "netns", "exec", self.arm, "nft", "-f", "-"], input=rules, check=True, text=True,
                       capture_output=True, timeout=20)

    def delay(self, procs: object, delay_us: float, queue: int = 7) -> object:
        """Delay every packet on the link by `delay_us` each way (an NFQUEUE delayer in the arm's
        namespace, started with `procs`, which ends it)."""
        proc = procs.start(*self.python(self.arm, "-m", "tests.ros.netns", "--queue", str(queue), "--delay-us",  # type: ignore[attr-defined]
                                        str(delay_us)))
        line = proc.stdout.readline()
        assert line.startswith("delayer:"), line
        # iptables' NFQUEUE target (nftables' queue expression is missing from this kernel)
        for chain, side in (("OUTPUT", "-o"), ("INPUT", "-i")):
            _run("ip", "netns", "exec", self.arm, "iptables-legacy", "-A", chain, side, self.arm_if, "-j", "NFQUEUE",
                 "--queue-num", str(queue), "--queue-bypass")
        return proc

    def cut(self) -> None:
        _run("ip", "-n", self.arm, "link", "set", self.arm_if, "down")

    def close(self) -> None:
        for ns in reversed(self.made):
            subprocess.run(["ip", "netns", "del", ns], capture_output=True, timeout=20)
        self.made = []


def delayer_main(argv: list[str] | None = None) -> int:
    """`python -m tests.ros.netns --queue Q --delay-us D`: hold each queued packet D µs, then let it
    go (a one-way delay each way, as `tc netem delay`, which this kernel lacks). Run it inside
    the namespace whose nftables rules queue the packets (`delay_rules`)."""
    import argparse
    import heapq
    import itertools
    import select
    import signal
    import socket
    import time

    from netfilterqueue import NetfilterQueue

    parser = argparse.ArgumentParser()
    parser.add_argument("--queue", type=int, default=0)
    parser.add_argument("--delay-us", type=float, required=True)
    args = parser.parse_args(argv)
    delay = args.delay_us * 1e-6
    held: list[tuple[float, int, object]] = []
    order = itertools.count()

    def on_packet(packet: object) -> None:
        heapq.heappush(held, (time.monotonic() + delay, next(order), packet))

    stopping: list[int] = []
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda number, _frame: stopping.append(number))
    queue = NetfilterQueue()
    queue.bind(args.queue, on_packet, max_len=4096)
    sock = socket.fromfd(queue.get_fd(), socket.AF_UNIX, socket.SOCK_STREAM)
    print(f"delayer: queue {args.queue}, {args.delay_us:g} us", flush=True)
    passed = 0
    try:
        while not stopping:
            timeout = max(0.0, held[0][0] - time.monotonic()) if held else 0.05
            ready, _, _ = select.select([sock], [], [], timeout)
            if ready:
                queue.run(block=False)
            now = time.monotonic()
            while held and held[0][0] <= now:
                heapq.heappop(held)[2].accept()  # type: ignore[attr-defined]
                passed += 1
    finally:
        for _, _, packet in held:
            packet.accept()  # type: ignore[attr-defined]
        queue.unbind()
        print(f"delayer: {passed} packets delayed", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(delayer_main())

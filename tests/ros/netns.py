"""Two hosts on one machine: two network namespaces joined by a veth pair, for the two-host tests.

Only loopback and the namespaces made here carry traffic; `close()` removes them (also when a
test fails). Needs root and `ip` (iproute2); packet loss needs `nft` (nftables).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys

SUBNET = "10.231.{}.{}"


def missing_tools() -> str:
    """Why the two-host tests cannot run here, or ''."""
    if os.geteuid() != 0:
        return "network namespaces need root"
    if shutil.which("ip") is None:
        return "`ip` (iproute2) is not installed"
    return ""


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

    def cut(self) -> None:
        _run("ip", "-n", self.arm, "link", "set", self.arm_if, "down")

    def close(self) -> None:
        for ns in reversed(self.made):
            subprocess.run(["ip", "netns", "del", ns], capture_output=True, timeout=20)
        self.made = []

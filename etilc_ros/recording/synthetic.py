"""A synthetic stand-in for the running stack, to test and benchmark the recorder alone.

    python -m etilc_ros.recording.synthetic --iterations 3 --samples 500 [--rate 1000] [--hold]

Publishes, with the contract's names and QoS, per iteration `samples` JointStates on
/joint_states (q = q_d + a decaying error, stamps dt apart), as many stamped commands on
/etilc/effort_command (stamp of the state they answer), then one /etilc/iteration_report with
the keys of the trial manager's (k, J, max_abs_tau, ticks, late, latency_*, law). `--hold`
publishes only half of the last iteration, no report, and waits to be killed (crash tests).
It waits for `--subscribers` matched subscriptions before starting (the recorder), and for
every sample to be acknowledged before leaving.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from etilc_msgs_py import names
from etilc_msgs_py.convert import effort_command, joint_state, status
from etilc_msgs_py.qos import LOOP_QOS, REPORT_QOS

JOINTS = ("joint1", "joint2")
AMPLITUDE = np.array([0.8, 0.5])
RATE = np.array([1.0, math.pi / 2.0])
T_EPS = 0.6
ITERATION_GAP_NS = 1_000_000_000  # stamps of iteration k start at k * (T + 1 s)


@dataclass(frozen=True)
class Sample:
    stamp_ns: int
    q: np.ndarray
    dq: np.ndarray
    tau: np.ndarray


def iteration_samples(k: int, samples: int, dt_s: float = 0.001) -> list[Sample]:
    """States and torques of iteration k: q = q_d + e, e decaying in t and halving with k."""
    t = np.arange(samples) * dt_s
    e0 = np.array([0.2, 0.3]) * 0.5**k
    residual = np.array([0.02, -0.01]) * 0.5**k
    decay = np.exp(-8.0 * t)[:, None]
    e = e0[None, :] * decay + residual[None, :] * np.sin(3.0 * t)[:, None]
    de = -8.0 * e0[None, :] * decay + 3.0 * residual[None, :] * np.cos(3.0 * t)[:, None]
    qd = AMPLITUDE * np.cos(RATE * t[:, None])
    dqd = -AMPLITUDE * RATE * np.sin(RATE * t[:, None])
    tau = np.stack([5.0 * np.cos(t) + 10.0 * e[:, 0], 2.0 * np.sin(t) + 10.0 * e[:, 1]], axis=1)
    base = k * (int(round(samples * dt_s * 1e9)) + ITERATION_GAP_NS) + 1_000_000_000
    return [Sample(base + int(round(i * dt_s * 1e9)), qd[i] + e[i], dqd[i] + de[i], tau[i]) for i in range(samples)]


def iteration_j(samples: list[Sample], t_eps_s: float = T_EPS) -> float:
    """J_k = max over t >= t_eps of sum_i |q_i - q_d,i|, as the trial manager reports it."""
    t0 = samples[0].stamp_ns
    j = 0.0
    for s in samples:
        t = (s.stamp_ns - t0) * 1e-9
        if t >= t_eps_s - 1e-12:
            j = max(j, float(np.sum(np.abs(s.q - AMPLITUDE * np.cos(RATE * t)))))
    return j


def report_values(k: int, samples: list[Sample], law: str) -> dict[str, object]:
    return {
        "k": k, "law": law, "J": iteration_j(samples),
        "max_abs_tau": float(max(np.max(np.abs(s.tau)) for s in samples)),
        "ticks": len(samples), "samples": len(samples), "late": 0,
        "latency_p50_s": 1.0e-4, "latency_p99_s": 2.0e-4, "latency_max_s": 5.0e-4,
    }


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m etilc_ros.recording.synthetic", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--iterations", type=int, default=3)
    parser.add_argument("--samples", type=int, default=500, help="states per iteration")
    parser.add_argument("--rate", type=float, default=1000.0, help="states per second (0: as fast as possible)")
    parser.add_argument("--dt", type=float, default=0.001, help="stamp step of the states, s (trial time)")
    parser.add_argument("--law", default="etilc")
    parser.add_argument("--hold", action="store_true", help="stop in the middle of the last iteration and wait")
    parser.add_argument("--subscribers", type=int, default=1, help="matched subscriptions to wait for")
    parser.add_argument("--wait-s", type=float, default=20.0, help="how long to wait for them")
    args = parser.parse_args(argv)

    import rclpy
    from rclpy.duration import Duration
    from rclpy.node import Node
    from diagnostic_msgs.msg import DiagnosticStatus
    from sensor_msgs.msg import JointState

    rclpy.init(args=None)
    node = Node("etilc_synthetic")
    states = node.create_publisher(JointState, names.JOINT_STATES, LOOP_QOS)
    commands = node.create_publisher(JointState, names.EFFORT_COMMAND, LOOP_QOS)
    reports = node.create_publisher(DiagnosticStatus, names.ITERATION_REPORT, REPORT_QOS)
    pubs = (states, commands, reports)
    deadline = time.monotonic() + args.wait_s
    while any(p.get_subscription_count() < args.subscribers for p in pubs):
        if time.monotonic() > deadline:
            print("ERROR: no recorder subscribed in time", file=sys.stderr)
            return 1
        time.sleep(0.01)
    time.sleep(0.2)  # let the reliable handshakes settle
    period = 1.0 / args.rate if args.rate > 0 else 0.0
    published = 0
    start = time.monotonic()
    for k in range(args.iterations):
        samples = iteration_samples(k, args.samples, args.dt)
        last = k == args.iterations - 1
        if args.hold and last:
            samples = samples[: len(samples) // 2]
        for s in samples:
            states.publish(joint_state(s.stamp_ns, JOINTS, s.q, s.dq, s.tau))
            commands.publish(effort_command(s.stamp_ns, JOINTS, s.tau))
            published += 1
            if period:
                wait = start + published * period - time.monotonic()
                if wait > 0:
                    time.sleep(wait)
        if args.hold and last:
            print(f"holding after {published} states", flush=True)
            while True:
                time.sleep(1.0)
        values = report_values(k, samples, args.law)
        reports.publish(status("etilc_trial_manager", f"iteration {k} of {args.law}: J = {values['J']:.6f}", values))
    elapsed = time.monotonic() - start
    for p in pubs:
        p.wait_for_all_acked(Duration(seconds=10))
    print(f"published {published} states + {published} commands in {elapsed:.3f} s "
          f"({2 * published / max(elapsed, 1e-9):.0f} msg/s)", flush=True)
    node.destroy_node()
    rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""What `command.reliable` costs per publish: the controller's command, best effort against reliable.

    .venv/bin/python bench/publish_qos.py [--samples 5000] [--rounds 3]

A subscriber process (rclpy, EventsExecutor) takes `std_msgs/Float64MultiArray` on two topics,
one best effort and one reliable (SystemDefaultsQoS, as forward_command_controller subscribes).
This process publishes 2-float commands at 1 kHz on each, in alternating rounds, and times
`publish()` alone. Prints the median and p99 per QoS and the ratio reliable / best effort,
measured in the same run (machines differ several-fold in absolute times).
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time

import numpy as np

SUBSCRIBER = r"""
import rclpy, signal, sys
from rclpy.experimental import EventsExecutor
from std_msgs.msg import Float64MultiArray
from etilc_msgs_py.qos import COMMAND_RELIABLE_QOS, LOOP_QOS
rclpy.init()
node = rclpy.create_node("bench_command_sink")
counts = {"best_effort": 0, "reliable": 0}
def count(key):
    def cb(_msg):
        counts[key] += 1
    return cb
node.create_subscription(Float64MultiArray, "/bench/best_effort", count("best_effort"), LOOP_QOS)
node.create_subscription(Float64MultiArray, "/bench/reliable", count("reliable"), COMMAND_RELIABLE_QOS)
stop = []
signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
executor = EventsExecutor()
executor.add_node(node)
print("ready", flush=True)
while not stop:
    executor.spin_once(timeout_sec=0.05)
print(counts["best_effort"], counts["reliable"], flush=True)
"""


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--samples", type=int, default=5000, help="publishes per QoS and round")
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    os.environ.setdefault("ROS_DOMAIN_ID", str(150 + os.getpid() % 50))
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"

    import rclpy
    from std_msgs.msg import Float64MultiArray

    from etilc_msgs_py.convert import forward_command
    from etilc_msgs_py.qos import COMMAND_RELIABLE_QOS, LOOP_QOS

    sink = subprocess.Popen([sys.executable, "-c", SUBSCRIBER], stdout=subprocess.PIPE, text=True)
    try:
        assert sink.stdout is not None and sink.stdout.readline().strip() == "ready"
        rclpy.init()
        node = rclpy.create_node("bench_command_source")
        pubs = {"best_effort": node.create_publisher(Float64MultiArray, "/bench/best_effort", LOOP_QOS),
                "reliable": node.create_publisher(Float64MultiArray, "/bench/reliable", COMMAND_RELIABLE_QOS)}
        deadline = time.monotonic() + 20.0
        while any(p.get_subscription_count() == 0 for p in pubs.values()) and time.monotonic() < deadline:
            time.sleep(0.05)
        times: dict[str, list[float]] = {k: [] for k in pubs}
        tau = np.array([1.25, -0.5])
        for _ in range(args.rounds):
            for key, pub in pubs.items():
                next_tick = time.perf_counter()
                for _ in range(args.samples):
                    msg = forward_command(tau)
                    started = time.perf_counter()
                    pub.publish(msg)
                    times[key].append(time.perf_counter() - started)
                    next_tick += 1e-3
                    time.sleep(max(0.0, next_tick - time.perf_counter()))
        node.destroy_node()
        rclpy.try_shutdown()
    finally:
        os.kill(sink.pid, signal.SIGTERM)
        out, _ = sink.communicate(timeout=10)
    received = out.split()
    print(f"publish() of a 2-joint Float64MultiArray at 1 kHz, {args.rounds} rounds x {args.samples} per QoS, "
          f"received by the subscriber: best effort {received[0]}, reliable {received[1]}")
    med = {}
    for key, values in times.items():
        v = np.asarray(values) * 1e6
        med[key] = float(np.median(v))
        print(f"  {key:<12} median {med[key]:6.1f} us   p99 {np.percentile(v, 99):6.1f} us   max {v.max():7.1f} us")
    print(f"  ratio reliable / best effort (medians): {med['reliable'] / med['best_effort']:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

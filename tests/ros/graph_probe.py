"""Run as a separate process: prints the ROS graph (topics, services, node parameters) as JSON."""

from __future__ import annotations

import json
import sys
import time

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter_client import AsyncParameterClient

NODES = ("etilc_sim", "etilc_controller", "etilc_trial_manager")


def wait(executor: SingleThreadedExecutor, future, timeout: float = 10.0):  # type: ignore[no-untyped-def]
    executor.spin_until_future_complete(future, timeout_sec=timeout)
    if not future.done():
        raise TimeoutError("no answer")
    return future.result()


def main() -> int:
    rclpy.init()
    node = rclpy.create_node("graph_probe")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    deadline = time.monotonic() + 30.0
    while time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.2)
        topics = dict(node.get_topic_names_and_types())
        if all(n in node.get_node_names() for n in NODES) and "/etilc/iteration_report" in topics:
            break
    time.sleep(1.0)
    for _ in range(5):
        executor.spin_once(timeout_sec=0.1)
    out: dict[str, object] = {
        "nodes": node.get_node_names(),
        "topics": {name: types for name, types in node.get_topic_names_and_types()},
        "services": {name: types for name, types in node.get_service_names_and_types()},
        "parameters": {},
    }
    for remote in NODES:
        client = AsyncParameterClient(node, remote)
        client.wait_for_services(timeout_sec=10.0)
        names = wait(executor, client.list_parameters()).result.names
        described = wait(executor, client.describe_parameters(names)).descriptors
        out["parameters"][remote] = {  # type: ignore[index]
            d.name: {
                "type": d.type,
                "description": d.description,
                "read_only": d.read_only,
                "constraints": d.additional_constraints,
                "float_range": [[r.from_value, r.to_value] for r in d.floating_point_range],
                "int_range": [[r.from_value, r.to_value] for r in d.integer_range],
            }
            for d in described
        }
    print(json.dumps(out))
    node.destroy_node()
    rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())

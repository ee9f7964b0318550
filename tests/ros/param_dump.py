"""Run as a separate process: what `ros2 param dump NODE` reads, for each node named, as JSON.

The same sequence as ros2cli's ros2param (verb/dump.py, api `call_list_parameters` and
`call_get_parameters`): wait for the node, list every parameter name (ListParameters, recursive),
then get all of them in ONE GetParameters request. Prints `{node: {"names": [...], "values":
{name: [type, value]}}}`; a node whose answer leaves some out has fewer values than names.
"""

from __future__ import annotations

import json
import sys
import time

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient


def wait(executor: SingleThreadedExecutor, future, timeout: float = 10.0):  # type: ignore[no-untyped-def]
    executor.spin_until_future_complete(future, timeout_sec=timeout)
    if not future.done():
        raise TimeoutError("no answer")
    return future.result()


def main(nodes: list[str]) -> int:
    rclpy.init()
    node = rclpy.create_node("param_dump_probe")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    deadline = time.monotonic() + 60.0
    while time.monotonic() < deadline and not all(n in node.get_node_names() for n in nodes):
        executor.spin_once(timeout_sec=0.2)
    out: dict[str, object] = {}
    for remote in nodes:
        client = AsyncParameterClient(node, remote)
        if not client.wait_for_services(timeout_sec=20.0):
            raise TimeoutError(f"no parameter services of {remote}")
        names = sorted(wait(executor, client.list_parameters()).result.names)
        values = wait(executor, client.get_parameters(names)).values
        out[remote] = {"names": names, "values": {
            name: [value.type, _plain(parameter_value_to_python(value))] for name, value in zip(names, values)}}
    print(json.dumps(out))
    node.destroy_node()
    rclpy.shutdown()
    return 0


def _plain(value: object) -> object:
    """array('d', ...) and other sequences as lists, for JSON."""
    return list(value) if not isinstance(value, (str, bytes, bool, int, float, type(None))) else value


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

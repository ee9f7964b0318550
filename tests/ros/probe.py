"""A node of the test's own in a private rclpy context on the test's domain, and the nodes of
the stack built in-process the same way (driven by hand, no executor)."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import TypeVar

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from std_srvs.srv import Trigger

from tests.ros.conftest import REPO

N = TypeVar("N", bound=Node)


class TestNode:
    """`node` spun by its own executor: wait for conditions, call Trigger services, close."""

    __test__ = False  # not a pytest class

    def __init__(self, domain_id: int, name: str, *, spin_step_s: float = 0.05) -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.spin_step_s = spin_step_s

    def spin_until(self, condition: Callable[[], bool], timeout: float = 15.0) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=self.spin_step_s)
            if condition():
                return True
        return False

    def call(self, service: str, timeout: float = 15.0) -> Trigger.Response:
        client = self.node.create_client(Trigger, service)
        assert client.wait_for_service(timeout_sec=timeout), service
        future = client.call_async(Trigger.Request())
        self.executor.spin_until_future_complete(future, timeout_sec=10.0)
        assert future.done(), service
        return future.result()

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


@contextmanager
def stack_node(factory: Callable[..., N], domain_id: int, config: str = "config/paper.yaml") -> Iterator[N]:
    """One of the stack's nodes with `config`'s parameters, in a private context on the test's
    domain, destroyed afterwards."""
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id, args=["--ros-args", "--params-file", str(REPO / config)])
    node = factory(context=context)
    try:
        yield node
    finally:
        node.destroy_node()
        rclpy.shutdown(context=context)

"""One arm and one controller per loop: the controller's check of the ROS graph on each state."""

from __future__ import annotations

import math
import time

from rclpy.expand_topic_name import expand_topic_name
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.subscription import Subscription

from etilc_msgs_py import names

GRAPH_CHECK_EVERY = 10  # samples between two graph queries of the loop's topics (docs/safety.md)
# How long a stranger's node name is waited for before the iteration ends naming what the graph
# knows (discovery of a node's name can take seconds on a loaded machine); its states, and every
# other on the topic, are rejected meanwhile.
STRANGER_NAME_WAIT_S = 10.0


class LoopGuard:
    """Watches `state_topic` (through the controller's subscription `state_sub`) and
    `command_topic` for a second publisher."""

    def __init__(self, node: Node, state_sub: Subscription, state_topic: str, command_topic: str) -> None:
        self.node = node
        self.state_sub = state_sub
        self.topics = (state_topic, command_topic)
        # the loop's two topics, fully qualified once (count_publishers expands and validates per call)
        self.loop_topics = tuple(expand_topic_name(topic, node.get_name(), node.get_namespace()) for topic in self.topics)
        self.graph_countdown = 0  # samples to the next graph check (more_than_one_publisher)
        self.stranger_since = math.inf  # when a second publisher was first seen in the loop

    def check(self) -> tuple[str, bool]:
        """Per state: ('', False) while the loop has one arm and one controller; else why not, and
        whether the iteration ends now (once the stranger is named, or named as unknown for
        `STRANGER_NAME_WAIT_S`). Nothing of a stranger's states may reach the law meanwhile."""
        if self.more_than_one_publisher():
            stranger = self.strangers()
            if stranger:
                return stranger, "UNKNOWN" not in stranger or time.monotonic() - self.stranger_since > STRANGER_NAME_WAIT_S
        self.stranger_since = math.inf
        return "", False

    def more_than_one_publisher(self) -> bool:
        """Whether the loop may have a stranger in it (then `strangers` looks closer).

        Every sample: the publishers matched with our `state.topic` subscription, the ones whose
        states could reach the law (about 0.6 us). Every `GRAPH_CHECK_EVERY`-th sample also the
        graph's count on `state.topic` and `command.topic` (any type; a second controller shows
        only there), asked of rcl with the names expanded once (about 3 us; `count_publishers`
        takes about 4 us per topic). docs/safety.md says what the spacing costs."""
        if self.state_sub.get_publisher_count() > 1:
            return True
        self.graph_countdown -= 1
        if self.graph_countdown > 0:
            return False
        self.graph_countdown = GRAPH_CHECK_EVERY
        handle = self.node.handle
        with handle:
            return any(handle.get_count_publishers(topic) > 1 for topic in self.loop_topics)

    def strangers(self) -> str:
        """'' while the loop has one arm (one publisher on `state.topic`) and one controller (us,
        on `command.topic`); else why not, naming the topic and its publishers' nodes (a matched
        publisher the graph does not list yet is `_NODE_NAME_UNKNOWN_`, as the graph names an
        endpoint whose node it has not heard of)."""
        for topic in self.topics:
            nodes = sorted(f"{i.node_namespace.rstrip('/')}/{i.node_name}"
                           for i in self.node.get_publishers_info_by_topic(topic))
            if topic == self.topics[0]:
                nodes += ["/_NODE_NAME_UNKNOWN_"] * (self.state_sub.get_publisher_count() - len(nodes))
            if len(nodes) > 1:
                self.stranger_since = min(self.stranger_since, time.monotonic())
                return f"{topic} has {len(nodes)} publishers ({', '.join(nodes)}): the loop takes one arm and one controller"
        return ""

    def link_problem(self, command_pub: Publisher) -> str:
        """'' once the loop is connected both ways: a publisher of `state.topic` matched with our
        subscription (the controller hears the arm) and a subscriber of `command.topic` other than
        etilc's recorder matched with our publisher (the arm hears the controller); else what is
        missing. Discovery pairs every two processes on its own, so the trial manager hearing the
        arm says nothing of this link: beside steal.py it came 0.2-0.5 s later, and an arm with
        gravity homed and started meanwhile fell at zero effort (docs/safety.md)."""
        state_topic, command_topic = self.topics
        if self.state_sub.get_publisher_count() == 0:
            return f"no publisher of {state_topic} is matched with the controller's subscription yet"
        recorders = sum(1 for i in self.node.get_subscriptions_info_by_topic(command_topic)
                        if i.node_name == names.RECORDER_NODE)
        if command_pub.get_subscription_count() - recorders <= 0:
            return f"no subscriber of {command_topic} (the arm's) is matched with the controller's publisher yet"
        return ""

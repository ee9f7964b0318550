"""Intra-process delivery of the loop's two topics, for a stack composed in one process.

rclcpp has intra-process communication (`use_intra_process_comms`); rclpy has none: between two
nodes of one process every message still goes through DDS and the executor, which costs more
per sample than the law and the plant together (docs/per_sample.md). `etilc launch
--in-process` therefore hands the state and the command from the publishing node to the
subscribing node's callback directly, as their CDR bytes (`etilc_msgs_py/wire.py`), the way
rclcpp does:

- The DDS endpoints stay as they are: `ros2 topic info` lists the same publishers and
  subscriptions, and the controller still counts the publishers matched on `state.topic` every
  sample (a stranger still ends the iteration).
- A message also goes out on DDS whenever someone outside the link subscribes to its topic
  (the recorder, `ros2 topic echo`): the publisher's matched subscriptions outnumber the link's
  (looked at every `LOOK_EVERY_S`, 1 ms).
- What the link's own nodes receive through DDS on a linked topic is not taken into the loop:
  their own messages arrive by the link, and anyone else's is a stranger's.

Deliveries are queued and run by `drain`, called by the loop that spins the executor (the
simulator's `spin_with`), so that a whole iteration does not run as one deep recursion and the
executor still serves services and timers between batches.
"""

from __future__ import annotations

import time
from collections import deque
from typing import Callable

from rclpy.publisher import Publisher

Deliver = Callable[[bytes], None]
# Wall time between two looks at a publisher's matched subscriptions (about 0.6 us each): a
# subscriber that joins misses at most this long of the topic before DDS carries it there too.
LOOK_EVERY_S = 0.001
DRAIN_BATCH = 500  # deliveries between two turns of the executor (lockstep: 250 samples)


class IntraProcessLink:
    """The linked topics of one composed stack: who subscribes to each, and the queue."""

    def __init__(self) -> None:
        self._subscribers: dict[str, list[Deliver]] = {}
        self._queue: deque[tuple[Deliver, bytes]] = deque()
        self.delivered = 0  # messages handed over by the link
        self.also_on_dds = 0  # of them, sent on DDS too (someone outside listened)
        self.ignored_on_dds = 0  # what the linked nodes received by DDS on a linked topic

    def subscribe(self, topic: str, deliver: Deliver) -> None:
        """`deliver(raw)` gets every message published on `topic` through the link."""
        self._subscribers.setdefault(topic, []).append(deliver)

    def publisher(self, topic: str, publisher: Publisher) -> Deliver:
        """A `publish(raw)` for `topic`: to the link's subscribers, and on DDS when anyone else
        subscribes. Subscribers added later are seen too."""
        subscribers = self._subscribers.setdefault(topic, [])
        queue = self._queue
        next_look = [0.0]  # when to look at the publisher's matched subscriptions next
        outside = [False]  # whether anyone outside the link subscribes (as last looked)

        def publish(raw: bytes) -> None:
            for deliver in subscribers:
                queue.append((deliver, raw))
            now = time.monotonic()
            if now >= next_look[0]:
                next_look[0] = now + LOOK_EVERY_S
                outside[0] = publisher.get_subscription_count() > len(subscribers)
            if outside[0]:
                publisher.publish(raw)
                self.also_on_dds += 1

        return publish

    def ignore_dds(self, raw: bytes) -> None:
        """The DDS callback of a linked node on a linked topic: its own messages come by the
        link, and what DDS brings as well is their copy for other subscribers, or a stranger's
        (which the controller's publisher count and graph check catch)."""
        self.ignored_on_dds += 1

    def drain(self, limit: int = DRAIN_BATCH) -> int:
        """Run up to `limit` queued deliveries (the ones they queue in turn included); how many ran."""
        queue = self._queue
        done = 0
        while queue and done < limit:
            deliver, raw = queue.popleft()
            deliver(raw)
            done += 1
        self.delivered += done
        return done

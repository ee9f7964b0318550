"""`etilc_recorder`: records the etilc topics into a rosbag2 bag (rosbags, MCAP or sqlite3).

    python -m etilc_ros.nodes.recorder --out runs/bag [--storage mcap|sqlite3] [--topic NAME[:TYPE]]...

Every topic is subscribed with `raw=True`: the CDR bytes go to the bag untouched, never
deserialized. The bag is split into one closed part per iteration (at each
/etilc/iteration_report), and metadata.yaml is rewritten after every part, so a recorder killed
with SIGKILL leaves a valid bag of every completed iteration. Log time of a message = the time
the middleware received it (system clock, ns). SIGINT/SIGTERM close the bag cleanly.
See docs/recording.md.
"""

from __future__ import annotations

import argparse
import sys
import threading
import time
from pathlib import Path
from typing import Any, Sequence

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.callback_groups import CallbackGroup
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from std_srvs.srv import Trigger

from etilc_msgs_py import names
from etilc_ros.recording.bag import STORAGES, RecorderError, SplitBagWriter
from etilc_ros.recording.core import BagRecorder
from etilc_ros.recording.topics import DEEP_QUEUE, LOOP_TYPES, TopicSpec, offered_qos, parse_topics

READY_LINE = "etilc_recorder: recording"
READY_SERVICE = names.RECORDER_READY  # std_srvs/srv/Trigger: success once matched (see is_ready)
REQUIRED_TOPICS = (names.JOINT_STATES, names.EFFORT_COMMAND)


class _PolledGroup(CallbackGroup):
    """Keeps the recorder's subscriptions out of every rclpy executor's wait set: the node
    drains them itself from one timer, so the executor wakes every `poll_period_s` instead
    of once per message (~10x less CPU at 2-3 kHz; see docs/recording.md)."""

    def can_execute(self, entity: object) -> bool:
        return False

    def beginning_execution(self, entity: object) -> bool:
        return False

    def ending_execution(self, entity: object) -> None:
        pass


def _never_called(_msg: object) -> None:  # pragma: no cover - the subscriptions are polled
    raise AssertionError("recorder subscriptions are drained by the poll timer")


class RecorderNode(Node):
    """Subscribes to `topics` as serialized messages and writes them into the bag at `out`.

    The bag directory is created at construction (an existing one is refused with
    `RecorderError`); `close()` (or `destroy_node()`) finishes it. Spin it in any of rclpy's
    Python executors (single- or multi-threaded, alone or with other nodes): its only callback
    is the poll timer, which takes the queued messages of every topic, orders them by receive
    time and hands them to the writer thread.
    """

    def __init__(
        self,
        out: str | Path,
        *,
        storage: str = "mcap",
        topics: Sequence[str] | None = None,
        split_topic: str | None = names.ITERATION_REPORT,
        split_grace_s: float = 0.5,
        max_part_s: float = 60.0,
        depth: int = DEEP_QUEUE,
        poll_period_s: float = 0.01,
        fsync: bool = True,
        threaded: bool = True,
        **node_kwargs: Any,
    ) -> None:
        specs = parse_topics(topics)  # validate before touching the disk or the graph
        for spec in specs:
            spec.msg_class()
        writer = SplitBagWriter(
            out, storage=storage, fsync=fsync,
            custom_data={"etilc.recorder": names.RECORDER_NODE, "etilc.split": "iteration_report"},
        )
        super().__init__(names.RECORDER_NODE, **node_kwargs)
        self.out = Path(out)
        self.specs = specs
        self.recorder = BagRecorder(
            writer, split_topic=split_topic, split_grace_s=split_grace_s, max_part_s=max_part_s,
            loop_topics={s.name for s in specs if s.type_name in LOOP_TYPES}, log=self.get_logger().error,
            threaded=threaded,
        )
        try:
            self.recorder.start()
        except BaseException:
            super().destroy_node()
            raise
        self.sequence_gaps: dict[str, int] = {s.name: 0 for s in specs}
        self._last_seq: dict[str, int] = {s.name: 0 for s in specs}
        self._declared: set[str] = set()
        self._group = _PolledGroup()
        self._subs = [
            (spec, self.create_subscription(spec.msg_class(), spec.name, _never_called, spec.subscription_qos(depth),
                                            raw=True, callback_group=self._group))
            for spec in specs
        ]
        self._closed = False
        self._drain_lock = threading.Lock()
        # steady time: with use_sim_time the node clock would stop whenever /clock does
        self._poll_timer = self.create_timer(poll_period_s, self.poll, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._ready_srv = self.create_service(Trigger, READY_SERVICE, self._on_ready)
        self.get_logger().info(
            f"recording {len(specs)} topics to {self.out} ({storage}): {', '.join(s.name for s in specs)}"
        )

    def poll(self) -> int:
        """The timer: take every queued message of every topic; returns how many were taken.
        A failed writer (disk full, ...) closes the node and raises SystemExit(1)."""
        if self._closed:
            return 0
        if self.recorder.error is not None:
            self.get_logger().error(f"stopping: {self.recorder.error}")
            try:
                self.close()
            except Exception:  # noqa: BLE001 - the writer's error, already logged
                pass
            raise SystemExit(1)
        return self._drain()

    def _drain(self) -> int:
        with self._drain_lock:  # close() may come from another thread than the executor's
            return self._drain_locked()

    def _drain_locked(self) -> int:
        batch: list[tuple[int, int, str, bytes]] = []
        time_ns = time.time_ns
        order = 0
        for spec, sub in self._subs:
            topic = spec.name
            taken = 0
            last_seq = self._last_seq[topic]
            gaps = 0
            with sub.handle:
                take = sub.handle.take_message
                while True:
                    got = take(sub.msg_type, True)
                    if got is None:
                        break
                    data, info = got
                    seq = info.get("publication_sequence_number") or 0
                    if seq and last_seq and seq > last_seq + 1:
                        gaps += seq - last_seq - 1
                    last_seq = seq
                    batch.append((info.get("received_timestamp") or time_ns(), order, topic, data))
                    order += 1
                    taken += 1
            if taken:
                self._last_seq[topic] = last_seq
                if gaps:
                    self.sequence_gaps[topic] += gaps
                if topic not in self._declared:
                    self._declare(spec)
        if batch:
            batch.sort()
            self.recorder.put_batch([(topic, t, data) for t, _, topic, data in batch])
        else:
            self.recorder.poll()
        return len(batch)

    def matched(self) -> dict[str, tuple[int, int]]:
        """Per topic: (publishers matched to our subscription, publishers in the graph)."""
        return {spec.name: (sub.get_publisher_count(), self.count_publishers(spec.name)) for spec, sub in self._subs}

    def is_ready(self) -> tuple[bool, str]:
        """Ready to record a trial: /joint_states and /etilc/effort_command (when recorded) have a
        matched publisher, and every publisher the graph shows on a recorded topic is matched.
        Start the trial only then, or its first samples may be missed (discovery is not instant)."""
        counts = self.matched()
        ok = all(counts[t][0] > 0 for t in REQUIRED_TOPICS if t in counts)
        ok = ok and all(m >= g for m, g in counts.values())
        return ok, " ".join(f"{t}={m}/{g}" for t, (m, g) in counts.items())

    def _on_ready(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        response.success, response.message = self.is_ready()
        return response

    def _declare(self, spec: TopicSpec) -> None:
        """Fix the topic's offered QoS for the whole bag: the publishers' own, from the graph."""
        try:
            profiles = [p.qos_profile for p in self.get_publishers_info_by_topic(spec.name)]
        except Exception:  # noqa: BLE001 - e.g. after a ROS shutdown: the contract's profile
            profiles = []
        self.recorder.declare(spec.name, spec.type_name, offered_qos(profiles or [spec.contract_qos]))
        self._declared.add(spec.name)

    @property
    def stats(self) -> dict[str, int]:
        s = self.recorder.stats
        return {"received": s.received, "written": s.written, "parts": s.parts, "max_queue": s.max_queue,
                "sequence_gaps": sum(self.sequence_gaps.values())}

    def split(self) -> None:
        """Close the current part now (e.g. before a pause)."""
        self.recorder.request_split()

    def close(self) -> None:
        """Take what is still queued, finish the bag, drop the subscriptions; idempotent."""
        if self._closed:
            return
        try:
            self._drain()  # what the middleware still holds (taking works after a ROS shutdown too)
        except Exception as err:  # noqa: BLE001 - the bag must still be closed
            self.get_logger().error(f"last poll failed: {err!r}")
        finally:
            self._closed = True
            self.recorder.stop()
            for _, sub in self._subs:
                self.destroy_subscription(sub)
            self._subs = []
            self.destroy_service(self._ready_srv)

    def destroy_node(self) -> None:
        try:
            self.close()
        finally:
            super().destroy_node()


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m etilc_ros.nodes.recorder", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", "-o", required=True, metavar="DIR", help="bag directory to create (must not exist)")
    parser.add_argument("--storage", "-s", choices=tuple(STORAGES), default="mcap", help="storage plugin (default mcap)")
    parser.add_argument("--topic", "-t", action="append", dest="topics", metavar="NAME[:pkg/msg/Type]",
                        help="topic to record; repeat (default: the etilc topics)")
    parser.add_argument("--max-part-s", type=float, default=60.0,
                        help="split a part open longer than this even without a report (0: never)")
    parser.add_argument("--split-grace-s", type=float, default=0.5,
                        help="close the iteration's part at most this long after its report")
    parser.add_argument("--no-fsync", action="store_true", help="do not fsync closed parts (faster, not power-safe)")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    ros_args = rclpy.utilities.remove_ros_args(["recorder", *argv])[1:]
    args = build_parser().parse_args(ros_args)
    rclpy.init(args=["recorder", *argv])
    node: RecorderNode | None = None
    status = 0
    try:
        node = RecorderNode(
            args.out, storage=args.storage, topics=args.topics, max_part_s=args.max_part_s,
            split_grace_s=args.split_grace_s, fsync=not args.no_fsync,
        )
        print(f"{READY_LINE} {node.out}", flush=True)
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        executor.spin()
    except RecorderError as err:
        print(f"ERROR: {err}", file=sys.stderr)
        status = 1
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except SystemExit as err:
        status = int(err.code or 0)
    finally:
        if node is not None:
            try:
                node.close()
                stats = node.stats
                print(f"etilc_recorder: closed {node.out}: {stats['written']} messages in {stats['parts']} parts, "
                      f"max queue {stats['max_queue']}, sequence gaps {stats['sequence_gaps']}", flush=True)
            except Exception as err:
                print(f"ERROR: closing the bag failed: {err}", file=sys.stderr)
                status = 1
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return status


if __name__ == "__main__":
    sys.exit(main())

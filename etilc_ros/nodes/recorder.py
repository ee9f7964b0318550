"""`etilc_recorder`: records the etilc topics into a rosbag2 bag (rosbags, MCAP or sqlite3).

    python -m etilc_ros.nodes.recorder --out runs/bag [--storage mcap|sqlite3] [--topic NAME[:TYPE]]...
    python -m etilc_ros.nodes.recorder --recover runs/bag

Every topic is subscribed with `raw=True`: the CDR bytes go to the bag untouched, never
deserialized. The bag is split into one closed part per iteration (at each
/etilc/iteration_report), and metadata.yaml is rewritten after every part, so a recorder killed
with SIGKILL leaves a valid bag of every completed iteration (`--recover` lists a part that was
closed but not yet listed, and removes the leftovers). Log time of a message = the time the
middleware received it (system clock, ns). SIGINT and SIGTERM (also repeated, as a terminal's
Ctrl-C and a launcher send them) close the bag and exit 0.

For a launcher: `/etilc_recorder/ready` (start the trial once it succeeds), `/diagnostics`
(a heartbeat with the counts, every 0.5 s), `/etilc_recorder/flush` (at the end: do you hold
the report of iteration k?), `/etilc_recorder/part_stats` (each listed part's counts: what the bag
lost of that iteration). With `loop.reliable` (a recorded lockstep run) the loop topics are
subscribed reliable and transient-local, to match the publishers: nothing is lost. See
docs/recording.md, "What is lossless when" and "Starting the recorder from a launcher".
"""

from __future__ import annotations

import argparse
import re
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any, Sequence

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.callback_groups import CallbackGroup
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from std_srvs.srv import Trigger

from etilc_msgs_py import names
from etilc_msgs_py.convert import RejectionCounter, node_diagnostics
from etilc_msgs_py.qos import DIAGNOSTICS_QOS, REPORT_QOS
from etilc_ros.params import LOOP_RELIABLE
from etilc_ros.recording.bag import STORAGES, RecorderError, SplitBagWriter, recover_bag
from etilc_ros.recording.core import PART_STATS_TOPIC, BagRecorder
from etilc_ros.recording.topics import DEEP_QUEUE, LOOP_TYPES, TopicSpec, offered_qos, parse_topics

READY_LINE = "etilc_recorder: recording"
CLOSED_LINE = "etilc_recorder: closed"
READY_SERVICE = names.RECORDER_READY  # std_srvs/srv/Trigger: success once matched (see is_ready)
FLUSH_SERVICE = "/etilc_recorder/flush"  # std_srvs/srv/Trigger: close the part holding a report, answer counts
DIAGNOSTICS_PERIOD_S = 0.5
REQUIRED_TOPICS = (names.JOINT_STATES, names.EFFORT_COMMAND)
#: The integer counts every answer and /diagnostics carry (see `RecorderStats`, docs/recording.md).
COUNT_KEYS = ("reports", "last_report_k", "parts", "committed", "received", "written", "lost", "sequence_gaps",
              "unwritten", "queued", "max_queue")


def parse_counts(text: str) -> dict[str, int]:
    """The `key=value` integer counts in a ready/flush answer or the closing line, e.g.
    `parse_counts(response.message)["last_report_k"]`; other words are ignored."""
    return {m.group(1): int(m.group(2)) for m in re.finditer(r"(?<![\w/.])([a-z_]+)=(-?\d+)(?![\w/.])", text)}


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
        loop_reliable: bool | None = None,
        ready_after: Sequence[str] = (),
        **node_kwargs: Any,
    ) -> None:
        """`loop_reliable`: subscribe the loop topics reliable and transient-local, matching publishers
        with `loop.reliable` (None: the node's `loop.reliable` parameter, e.g. from the launcher's
        parameter file; default false). `ready_after`: topics that must also have delivered a message
        before `is_ready` says yes (a publisher that the recorder matched may not have matched the
        recorder yet: what it sends until then is lost unseen, no sequence gap shows it)."""
        specs = parse_topics(topics)  # validate before touching the disk or the graph
        for spec in specs:
            spec.msg_class()
        writer = SplitBagWriter(
            out, storage=storage, fsync=fsync,
            custom_data={"etilc.recorder": names.RECORDER_NODE, "etilc.split": "iteration_report"},
        )
        super().__init__(names.RECORDER_NODE, **node_kwargs)
        if loop_reliable is None:
            loop_reliable = bool(self.declare_parameter(LOOP_RELIABLE, False).value)
        self.loop_reliable = loop_reliable
        self.ready_after = tuple(ready_after)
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
        self._last_seq: dict[str, int] = {s.name: 0 for s in specs}
        self._declared: set[str] = set()
        self._heard: set[str] = set()  # topics that delivered a message
        self._group = _PolledGroup()
        self._subs = [
            (spec, self.create_subscription(spec.msg_class(), spec.name, _never_called,
                                            spec.subscription_qos(depth, loop_reliable), raw=True,
                                            callback_group=self._group))
            for spec in specs
        ]
        self._closed = False
        self._drain_lock = threading.Lock()
        # steady time: with use_sim_time the node clock would stop whenever /clock does
        self._poll_timer = self.create_timer(poll_period_s, self.poll, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._ready_srv = self.create_service(Trigger, READY_SERVICE, self._on_ready)
        self._flush_srv = self.create_service(Trigger, FLUSH_SERVICE, self._on_flush)
        self._diag_pub = self.create_publisher(DiagnosticArray, names.DIAGNOSTICS, DIAGNOSTICS_QOS)
        # each listed part's stats (the iteration's counts, missed messages per topic): transient-local
        self._parts_pub = self.create_publisher(DiagnosticStatus, PART_STATS_TOPIC, REPORT_QOS)
        self._diag_timer = self.create_timer(DIAGNOSTICS_PERIOD_S, self.publish_diagnostics,
                                             clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._storage = storage
        self.get_logger().info(
            f"recording {len(specs)} topics to {self.out} ({storage}, loop topics "
            f"{'reliable' if loop_reliable else 'best effort'}): {', '.join(s.name for s in specs)}"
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
        taken = self._drain()
        self.publish_parts()
        return taken

    def publish_parts(self) -> int:
        """Publish the stats message of every part listed since the last call on
        `PART_STATS_TOPIC` (transient-local); returns how many."""
        parts = self.recorder.take_announced()
        for part in parts:
            try:
                self._parts_pub.publish(part.cdr)  # the bytes written into the bag
            except Exception:  # noqa: BLE001 - after a ROS shutdown: the bag still holds them
                pass
        return len(parts)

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
            with sub.handle:
                take = sub.handle.take_message
                while True:
                    got = take(sub.msg_type, True)
                    if got is None:
                        break
                    data, info = got
                    seq = info.get("publication_sequence_number") or 0
                    gap = seq - last_seq - 1 if seq and last_seq and seq > last_seq + 1 else 0
                    last_seq = seq
                    batch.append((info.get("received_timestamp") or time_ns(), order, topic, data, gap))
                    order += 1
                    taken += 1
            if taken:
                self._heard.add(topic)
                self._last_seq[topic] = last_seq
                if topic not in self._declared:
                    self._declare(spec)
        if batch:
            batch.sort()  # by receive time, then arrival order (unique: the data is never compared)
            self.recorder.put_batch([(topic, t, data, gap) for t, _, topic, data, gap in batch])
        else:
            self.recorder.poll()
        return len(batch)

    def matched(self) -> dict[str, tuple[int, int]]:
        """Per topic: (publishers matched to our subscription, publishers in the graph)."""
        return {spec.name: (sub.get_publisher_count(), self.count_publishers(spec.name)) for spec, sub in self._subs}

    def is_ready(self) -> tuple[bool, str]:
        """Ready to record a trial: /joint_states and /etilc/effort_command (when recorded) have a
        matched publisher, and every publisher the graph shows on a recorded topic is matched.
        Start the trial only then, or its first samples may be missed (discovery is not instant).
        With `ready_after`, those topics must also have delivered a message."""
        counts = self.matched()
        ok = all(counts[t][0] > 0 for t in REQUIRED_TOPICS if t in counts)
        ok = ok and all(m >= g for m, g in counts.values())
        silent = [t for t in self.ready_after if t not in self._heard]
        text = " ".join(f"{t}={m}/{g}" for t, (m, g) in counts.items())
        return ok and not silent, text + "".join(f" {t}=nothing-received" for t in silent)

    def _on_ready(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        response.success, response.message = self.is_ready()
        response.message += " " + self.counts_text()
        return response

    def flush(self, timeout_s: float = 10.0) -> tuple[bool, dict[str, int]]:
        """Take what the middleware holds, write it, close the open part if it holds an iteration
        report; then (done, counts) where counts say what metadata.yaml lists (see `COUNT_KEYS`)."""
        if self._closed:
            return self.recorder.error is None, self.counts()
        self._drain()
        done = self.recorder.flush(timeout_s)
        self.publish_parts()  # before the answer: the launcher has the last iteration's counts with it
        return done, self.counts()

    def _on_flush(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        """`/etilc_recorder/flush`: success = the bag lists every report received so far; message =
        the counts as `key=value` (`parse_counts`). Call it at the end of a trial until
        `last_report_k` is the final k (the report may reach the recorder after the launcher)."""
        response.success, _ = self.flush()
        response.message = self.counts_text()
        if self.recorder.error is not None:
            response.message += f" error={self.recorder.error!r}"
        return response

    def counts(self) -> dict[str, int]:
        values = self.recorder.stats.as_dict()
        values["queued"] = self.recorder.queued
        return {k: int(values[k]) for k in COUNT_KEYS}

    def counts_text(self) -> str:
        return " ".join(f"{k}={v}" for k, v in self.counts().items())

    def publish_diagnostics(self) -> None:
        """The heartbeat: every 0.5 s, the counts (`COUNT_KEYS`, plus state, bag, storage); level
        WARN once something was lost, ERROR when the writer failed."""
        stats = self.recorder.stats
        failed = self.recorder.error is not None
        state = "failed" if failed else ("closed" if self._closed else "recording")
        values: dict[str, object] = {"state": state, **self.counts(), "last_split_ms": round(stats.last_split_ms, 3),
                                     "bag": str(self.out), "storage": self._storage}
        text = (f"{state} {self.out}: {stats.reports} reports (last k={stats.last_report_k}) in {stats.parts} parts, "
                f"{stats.lost} lost")
        msg = node_diagnostics(names.RECORDER_NODE, time.time_ns(), text, values, RejectionCounter())
        msg.status[0].level = bytes([2 if failed else 1 if stats.lost else 0])
        try:
            self._diag_pub.publish(msg)
        except Exception:  # noqa: BLE001 - after a ROS shutdown the heartbeat simply stops
            pass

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
        return self.counts()

    @property
    def sequence_gaps(self) -> dict[str, int]:
        """Publications missed per topic (gaps in the publishers' sequence numbers)."""
        return {s.name: self.recorder.stats.gaps_by_topic.get(s.name, 0) for s in self.specs}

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
            try:
                self.recorder.stop()
                self.publish_parts()
            finally:
                for _, sub in self._subs:
                    self.destroy_subscription(sub)
                self._subs = []
                self.destroy_service(self._ready_srv)
                self.destroy_service(self._flush_srv)

    def destroy_node(self) -> None:
        try:
            self.close()
        finally:
            super().destroy_node()


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m etilc_ros.nodes.recorder", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    target = parser.add_mutually_exclusive_group(required=True)
    target.add_argument("--out", "-o", metavar="DIR", help="bag directory to create (must not exist)")
    target.add_argument("--recover", metavar="DIR",
                        help="list the closed parts a killed recorder left unlisted, remove its temp files, exit")
    parser.add_argument("--storage", "-s", choices=tuple(STORAGES), default="mcap", help="storage plugin (default mcap)")
    parser.add_argument("--topic", "-t", action="append", dest="topics", metavar="NAME[:pkg/msg/Type]",
                        help="topic to record; repeat (default: the etilc topics)")
    parser.add_argument("--max-part-s", type=float, default=60.0,
                        help="split a part open longer than this even without a report (0: never)")
    parser.add_argument("--split-grace-s", type=float, default=0.5,
                        help="close the iteration's part at most this long after its report")
    parser.add_argument("--ready-after", action="append", default=[], metavar="TOPIC",
                        help="ready only once TOPIC delivered a message (the launcher: the state topic); repeat")
    parser.add_argument("--no-fsync", action="store_true", help="do not fsync closed parts (faster, not power-safe)")
    return parser


class _Signals:
    """SIGINT/SIGTERM as requests to stop, however often they come: the first ends the spin, the
    rest are counted while the bag closes (a terminal's Ctrl-C reaches every process of the group,
    and a launcher then signals its children again; a second KeyboardInterrupt inside the close
    would lose the open part)."""

    def __init__(self) -> None:
        self.received: list[int] = []
        self._old = {sig: signal.signal(sig, self._on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}

    def _on_signal(self, signum: int, _frame: object) -> None:
        self.received.append(signum)

    @property
    def stop(self) -> bool:
        return bool(self.received)


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    ros_args = rclpy.utilities.remove_ros_args(["recorder", *argv])[1:]
    args = build_parser().parse_args(ros_args)
    if args.recover:
        try:
            print(f"etilc_recorder: recovered {recover_bag(args.recover, fsync=not args.no_fsync)}", flush=True)
        except RecorderError as err:
            print(f"ERROR: {err}", file=sys.stderr)
            return 1
        return 0
    signals = _Signals()  # before rclpy: its own handlers would raise inside the close
    rclpy.init(args=["recorder", *argv], signal_handler_options=SignalHandlerOptions.NO)
    node: RecorderNode | None = None
    status = 0
    try:
        node = RecorderNode(
            args.out, storage=args.storage, topics=args.topics, max_part_s=args.max_part_s,
            split_grace_s=args.split_grace_s, fsync=not args.no_fsync, ready_after=args.ready_after,
        )
        print(f"{READY_LINE} {node.out}", flush=True)
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while not signals.stop and rclpy.ok():
            executor.spin_once(timeout_sec=0.1)  # the 10 ms poll timer wakes it; a signal is seen within 10 ms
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
            except Exception as err:  # noqa: BLE001 - reported; the closed parts are in the bag
                print(f"ERROR: closing the bag failed: {err}", file=sys.stderr)
                status = 1
            counts = node.counts()
            print(f"{CLOSED_LINE} {node.out}: {counts['committed']} messages and {counts['reports']} reports "
                  f"(last k={counts['last_report_k']}) in {counts['parts']} parts, lost {counts['lost']} (sequence "
                  f"gaps {counts['sequence_gaps']}), max queue {counts['max_queue']} [{node.counts_text()}]", flush=True)
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return status


if __name__ == "__main__":
    sys.exit(main())

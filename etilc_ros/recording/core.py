"""The recorder's message pump, without ROS: order, iteration split rule, writer thread.

`BagRecorder.put(topic, t_ns, data)` is all a subscription callback does (a queue append, well
under a microsecond); one writer thread owns the `SplitBagWriter` and applies the split rule in
arrival order:

* a message on `split_topic` (the iteration report) is written, and when the open part holds
  anything besides reports a split becomes *pending*;
* a pending split is done just before the next message on a loop topic (/joint_states,
  /etilc/effort_command, /clock: the next iteration has begun), or `split_grace_s` after the
  report, whichever comes first; so the statuses published right after the report stay with
  their iteration, and a part is one iteration;
* a part open for longer than `max_part_s` is split anyway (bounds the loss on a crash when no
  reports come, e.g. recording other topics).

Each part ends with one message on `PART_STATS_TOPIC` (diagnostic_msgs/DiagnosticStatus): the
part's messages and publication-sequence gaps per topic, the iteration reports (k) it holds and
the totals so far, so that loss is visible in the bag itself, also in one whose recorder was
killed. Once metadata.yaml lists the part, the same message is offered as a `PartStats`
(`take_announced()`), which the node publishes on `PART_STATS_TOPIC` for the launcher's progress
line and summary. The counts in `stats` that say what the bag holds (`parts`, `reports`,
`last_report_k`, `committed`) grow only once metadata.yaml lists the part: they are the
recorder's promise, kept across a SIGKILL at any later instant.
"""

from __future__ import annotations

import queue
import threading
import time
from dataclasses import dataclass, field
from typing import Callable, Iterable

from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

from etilc_msgs_py import names
from etilc_ros.recording.bag import SplitBagWriter

#: Recorded when no topic list is given (/clock only carries messages in lockstep mode).
DEFAULT_TOPICS: tuple[str, ...] = (
    names.JOINT_STATES,
    names.EFFORT_COMMAND,
    names.CLOCK,
    names.ITERATION_REPORT,
    names.TRIAL_STATUS,
    names.CONTROLLER_RESULT,
    names.SIM_LOOP_STATS,
    names.REFERENCE,
)
#: Topics whose next message after an iteration report closes the iteration's part.
LOOP_TOPICS: frozenset[str] = frozenset({names.JOINT_STATES, names.EFFORT_COMMAND, names.CLOCK})
#: Written by the recorder itself as the last message of every part (never published).
PART_STATS_TOPIC = "/etilc_recorder/part_stats"
STATUS_TYPE = "diagnostic_msgs/msg/DiagnosticStatus"
_INFINITE = QosTime(9223372036, 854775807)
_STATS_QOS = Qos(QosHistory.KEEP_LAST, 1, QosReliability.RELIABLE, QosDurability.VOLATILE, _INFINITE, _INFINITE,
                 QosLiveliness.AUTOMATIC, _INFINITE, False)

_DECLARE = 0
_MESSAGE = 1
_SPLIT = 2
_STOP = 3
_BATCH = 4
_FLUSH = 5


@dataclass(frozen=True)
class PartStats:
    """One closed part (an iteration): what it holds and what never reached the recorder, per
    topic. `gaps` are publications missed (sequence gaps), counted in the part of the message that
    revealed them; `cdr` is the part's stats message (DiagnosticStatus) as written into the bag."""

    part: int
    report_ks: tuple[int, ...]  # the iteration reports in the part (k), in arrival order
    messages: dict[str, int]
    gaps: dict[str, int]
    cdr: bytes

    def missing(self, topic: str) -> int:
        """Publications on `topic` that are not in the part (0 when none were missed)."""
        return self.gaps.get(topic, 0)


@dataclass
class RecorderStats:
    """Counts of one recording. `received`/`written`/`sequence_gaps` as they happen; `parts`,
    `reports`, `last_report_k` and `committed` (messages) only once metadata.yaml lists them."""

    received: int = 0
    written: int = 0
    parts: int = 0
    max_queue: int = 0
    sequence_gaps: int = 0  # messages the publishers sent that never reached the recorder
    unwritten: int = 0  # messages received but not in the bag (writer failed or did not finish)
    reports: int = 0  # iteration reports in listed parts
    last_report_k: int = -1  # k of the last of them
    committed: int = 0  # messages in listed parts
    last_split_ms: float = 0.0
    gaps_by_topic: dict[str, int] = field(default_factory=dict)

    @property
    def lost(self) -> int:
        """Messages that should be in the bag and are not: sequence gaps + received but unwritten."""
        return self.sequence_gaps + self.unwritten

    def as_dict(self) -> dict[str, int | float]:
        return {"received": self.received, "written": self.written, "committed": self.committed,
                "parts": self.parts, "reports": self.reports, "last_report_k": self.last_report_k,
                "lost": self.lost, "sequence_gaps": self.sequence_gaps, "unwritten": self.unwritten,
                "max_queue": self.max_queue, "last_split_ms": round(self.last_split_ms, 3)}


def report_k(data: bytes) -> int | None:
    """The `k` of a serialized iteration report (DiagnosticStatus), or None."""
    from etilc_ros.recording.bag import jazzy_typestore

    try:
        msg = jazzy_typestore().deserialize_cdr(data, STATUS_TYPE)
        values = {kv.key: kv.value for kv in msg.values}
        return int(values["k"])
    except Exception:  # noqa: BLE001 - a report without a k still splits, it just has no number
        return None


class BagRecorder:
    """Feeds a `SplitBagWriter` from any thread; the writer runs on its own thread."""

    def __init__(
        self,
        writer: SplitBagWriter,
        *,
        split_topic: str | None = names.ITERATION_REPORT,
        loop_topics: Iterable[str] = LOOP_TOPICS,
        split_grace_s: float = 0.5,
        max_part_s: float = 60.0,
        log: Callable[[str], None] = print,
        clock: Callable[[], float] = time.monotonic,
        threaded: bool = True,
    ) -> None:
        self.writer = writer
        self.split_topic = split_topic
        self.loop_topics = frozenset(loop_topics)
        self.split_grace_s = split_grace_s
        self.max_part_s = max_part_s
        self.log = log
        self.clock = clock
        self.threaded = threaded
        self.stats = RecorderStats()
        self._queue: queue.SimpleQueue[tuple] = queue.SimpleQueue()
        self._thread: threading.Thread | None = None
        self._pending_split_at: float | None = None
        self._part_opened_at: float | None = None
        self._error: BaseException | None = None
        self._stopped = False
        # the open part's own counts (writer thread only)
        self._part_reports: list[int | None] = []
        self._part_gaps: dict[str, int] = {}
        self._part_written = 0
        self._announced: queue.SimpleQueue[PartStats] = queue.SimpleQueue()

    # -- any thread -------------------------------------------------------------------------
    def start(self) -> None:
        self.writer.open()
        self.writer.add_topic(PART_STATS_TOPIC, STATUS_TYPE, [_STATS_QOS])
        if self.threaded:
            self._thread = threading.Thread(target=self._run, name="etilc_recorder_writer", daemon=True)
            self._thread.start()

    def declare(self, topic: str, msgtype: str, offered_qos: list[Qos]) -> None:
        if self.threaded:
            self._queue.put((_DECLARE, topic, msgtype, offered_qos))
        else:
            self.writer.add_topic(topic, msgtype, offered_qos)

    def put(self, topic: str, t_ns: int, data: bytes) -> None:
        self.stats.received += 1
        if self.threaded:
            self._queue.put((_MESSAGE, topic, t_ns, data))
        else:
            self._message(topic, t_ns, data)
            self._check_timers()

    def put_batch(self, items: list[tuple[str, int, bytes]] | list[tuple[str, int, bytes, int]]) -> None:
        """Several `(topic, t_ns, data)` or `(topic, t_ns, data, gap)` in arrival order, as one queue
        entry; `gap` = publications of that topic missed just before this message (sequence gap)."""
        if not items:
            return
        self.stats.received += len(items)
        if self.threaded:
            self._queue.put((_BATCH, items))
        else:
            for item in items:
                self._message(*item)
            self._check_timers()

    def poll(self) -> None:
        """Inline mode: apply the timed split rules (call it periodically)."""
        if not self.threaded and not self._stopped:
            self._check_timers()

    def request_split(self) -> None:
        if self.threaded:
            self._queue.put((_SPLIT,))
        else:
            self._split()

    def flush(self, timeout_s: float = 10.0) -> bool:
        """Write everything queued so far and close the open part if it holds an iteration report;
        True once done (then `stats` says what the bag lists), False on a timeout or a failed writer."""
        if self._stopped or self._error is not None:
            return self._error is None and self._stopped
        if not self.threaded:
            self._flush()
            return True
        done = threading.Event()
        self._queue.put((_FLUSH, done))
        return done.wait(timeout_s) and self._error is None

    def stop(self, timeout_s: float = 30.0) -> None:
        """Write everything queued, close the bag; idempotent."""
        if self._stopped:
            return
        self._stopped = True
        if not self.threaded:
            self._split()
            self.writer.close()
            self.stats.unwritten = max(0, self.stats.received - self.stats.committed)
            return
        if self._thread is None:
            return
        self._queue.put((_STOP,))
        self._thread.join(timeout_s)
        if self._thread.is_alive():
            self.log(f"writer thread did not finish within {timeout_s:g} s; the bag keeps its closed parts")
        self.stats.unwritten = max(0, self.stats.received - self.stats.committed)
        if self._error is not None:
            raise self._error

    def take_announced(self) -> list[PartStats]:
        """The parts listed in metadata.yaml since the last call (any thread), in part order."""
        out: list[PartStats] = []
        while True:
            try:
                out.append(self._announced.get_nowait())
            except queue.Empty:
                return out

    @property
    def queued(self) -> int:
        return self._queue.qsize()

    @property
    def error(self) -> BaseException | None:
        return self._error

    # -- writer thread ----------------------------------------------------------------------
    def _run(self) -> None:
        try:
            self._loop()
        except BaseException as err:  # keep the closed parts, tell the node
            self._error = err
            self.log(f"recorder writer failed: {err!r}; the bag keeps the parts closed so far")
        finally:
            try:
                self.writer.close()
            except Exception as err:  # pragma: no cover - reported, nothing else to do
                self.log(f"closing the bag failed: {err!r}")
                if self._error is None:
                    self._error = err

    def _loop(self) -> None:
        get = self._queue.get
        while True:
            timeout = self._timeout()
            try:
                item = get(timeout=timeout) if timeout is not None else get()
            except queue.Empty:
                self._check_timers()
                continue
            kind = item[0]
            if kind == _BATCH:
                message = self._message
                for entry in item[1]:
                    message(*entry)
                self._note_queue()
            elif kind == _MESSAGE:
                self._message(item[1], item[2], item[3])
                self._note_queue()
            elif kind == _DECLARE:
                self.writer.add_topic(item[1], item[2], item[3])
            elif kind == _SPLIT:
                self._split()
            elif kind == _FLUSH:
                try:
                    self._flush()
                finally:
                    item[1].set()
            elif kind == _STOP:
                self._split()
                return
            self._check_timers()

    def _note_queue(self) -> None:
        depth = self._queue.qsize()
        if depth > self.stats.max_queue:
            self.stats.max_queue = depth

    def _timeout(self) -> float | None:
        deadlines = []
        if self._pending_split_at is not None:
            deadlines.append(self._pending_split_at)
        if self._part_opened_at is not None and self.max_part_s > 0:
            deadlines.append(self._part_opened_at + self.max_part_s)
        if not deadlines:
            return None
        return max(0.0, min(deadlines) - self.clock())

    def _check_timers(self) -> None:
        now = self.clock()
        if self._pending_split_at is not None and now >= self._pending_split_at:
            self._split()
        elif self._part_opened_at is not None and self.max_part_s > 0 and now >= self._part_opened_at + self.max_part_s:
            self._split()

    def _message(self, topic: str, t_ns: int, data: bytes, gap: int = 0) -> None:
        if self._pending_split_at is not None and topic in self.loop_topics:
            self._split()
        if self._part_opened_at is None:
            self._part_opened_at = self.clock()
        self.writer.write(topic, t_ns, data)
        self.stats.written += 1
        self._part_written += 1
        if gap:
            self._part_gaps[topic] = self._part_gaps.get(topic, 0) + gap
            self.stats.sequence_gaps += gap
            self.stats.gaps_by_topic[topic] = self.stats.gaps_by_topic.get(topic, 0) + gap
        if topic == self.split_topic:
            self._part_reports.append(report_k(bytes(data)))
            others = self.writer.part_message_count - self.writer.part_count(topic)
            if others > 0 and self._pending_split_at is None:
                self._pending_split_at = self.clock() + self.split_grace_s

    def _flush(self) -> None:
        if self._part_reports:
            self._split()

    def _split(self) -> None:
        self._pending_split_at = None
        self._part_opened_at = None
        if self.writer.part_message_count == 0:
            return
        started = time.perf_counter()
        index = self.stats.parts
        reports = [k for k in self._part_reports if k is not None]
        part = self._write_part_stats(index, reports)
        written = self._part_written
        totals = self.stats
        custom = {
            "etilc.parts": str(totals.parts + 1), "etilc.reports": str(totals.reports + len(self._part_reports)),
            "etilc.sequence_gaps": str(totals.sequence_gaps),
            "etilc.last_report_k": str(max(reports, default=totals.last_report_k)),
        }
        if self.writer.split(custom) is None:  # pragma: no cover - a part with messages always closes
            return
        # announced only now: metadata.yaml lists the part
        totals.committed += written
        totals.parts += 1
        totals.reports += len(self._part_reports)
        if reports:
            totals.last_report_k = max(totals.last_report_k, max(reports))
        totals.last_split_ms = (time.perf_counter() - started) * 1e3
        self._part_reports, self._part_gaps, self._part_written = [], {}, 0
        self._announced.put(part)
        self.writer.fault_hook("announced", index)

    def _write_part_stats(self, index: int, reports: list[int]) -> PartStats:
        """The part's last message: what it holds and what went missing, for a bag read without us."""
        from etilc_ros.recording.bag import jazzy_typestore

        ts = jazzy_typestore()
        T = ts.types
        values: dict[str, object] = {
            "part": index, "messages": self._part_written, "sequence_gaps": sum(self._part_gaps.values()),
            "reports": len(self._part_reports), "report_k": ",".join(str(k) for k in reports),
            "total.received": self.stats.received, "total.written": self.stats.written,
            "total.sequence_gaps": self.stats.sequence_gaps, "total.reports": self.stats.reports + len(self._part_reports),
            "queued": self.queued,
        }
        messages: dict[str, int] = {}
        for topic in sorted(self.writer.topics):
            n = self.writer.part_count(topic)
            if n:
                values[f"messages.{topic}"] = messages[topic] = n
        for topic, n in sorted(self._part_gaps.items()):
            values[f"sequence_gaps.{topic}"] = n
        gaps = values["sequence_gaps"]
        text = f"part {index}: {self._part_written} messages, {gaps} missing (sequence gaps)"
        msg = T[STATUS_TYPE](level=0 if not gaps else 1, name=names.RECORDER_NODE, message=text, hardware_id="",
                             values=[T["diagnostic_msgs/msg/KeyValue"](key=k, value=str(v)) for k, v in values.items()])
        # logged at the part's last message: it sorts last and keeps the part's time span
        cdr = bytes(ts.serialize_cdr(msg, STATUS_TYPE))
        self.writer.write(PART_STATS_TOPIC, self.writer.part_end_ns, cdr)
        return PartStats(part=index, report_ks=tuple(reports), messages=messages, gaps=dict(self._part_gaps), cdr=cdr)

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
"""

from __future__ import annotations

import queue
import threading
import time
from dataclasses import dataclass
from typing import Callable, Iterable

from rosbags.interfaces import Qos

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
)
#: Topics whose next message after an iteration report closes the iteration's part.
LOOP_TOPICS: frozenset[str] = frozenset({names.JOINT_STATES, names.EFFORT_COMMAND, names.CLOCK})

_DECLARE = 0
_MESSAGE = 1
_SPLIT = 2
_STOP = 3
_BATCH = 4


@dataclass
class RecorderStats:
    received: int = 0
    written: int = 0
    parts: int = 0
    max_queue: int = 0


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

    # -- any thread -------------------------------------------------------------------------
    def start(self) -> None:
        self.writer.open()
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

    def put_batch(self, items: list[tuple[str, int, bytes]]) -> None:
        """Several `(topic, t_ns, data)` in arrival order, as one queue entry."""
        if not items:
            return
        self.stats.received += len(items)
        if self.threaded:
            self._queue.put((_BATCH, items))
        else:
            for topic, t_ns, data in items:
                self._message(topic, t_ns, data)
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

    def stop(self, timeout_s: float = 30.0) -> None:
        """Write everything queued, close the bag; idempotent."""
        if self._stopped:
            return
        self._stopped = True
        if not self.threaded:
            self._split()
            self.writer.close()
            return
        if self._thread is None:
            return
        self._queue.put((_STOP,))
        self._thread.join(timeout_s)
        if self._thread.is_alive():
            self.log(f"writer thread did not finish within {timeout_s:g} s; the bag keeps its closed parts")
        if self._error is not None:
            raise self._error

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
                for topic, t_ns, data in item[1]:
                    self._message(topic, t_ns, data)
                self._note_queue()
            elif kind == _MESSAGE:
                self._message(item[1], item[2], item[3])
                self._note_queue()
            elif kind == _DECLARE:
                self.writer.add_topic(item[1], item[2], item[3])
            elif kind == _SPLIT:
                self._split()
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

    def _message(self, topic: str, t_ns: int, data: bytes) -> None:
        if self._pending_split_at is not None and topic in self.loop_topics:
            self._split()
        if self._part_opened_at is None:
            self._part_opened_at = self.clock()
        self.writer.write(topic, t_ns, data)
        self.stats.written += 1
        if topic == self.split_topic:
            others = self.writer.part_message_count - self.writer.part_count(topic)
            if others > 0 and self._pending_split_at is None:
                self._pending_split_at = self.clock() + self.split_grace_s

    def _split(self) -> None:
        self._pending_split_at = None
        self._part_opened_at = None
        if self.writer.split() is not None:
            self.stats.parts += 1

"""A rosbag2 writer that stays a valid bag on disk at every instant, split into closed parts.

rosbags' `Writer` produces a bag only in `close()`: its sqlite3 storage commits there, its MCAP
storage buffers ~1 MiB chunks and writes the summary there, and `metadata.yaml` is written
there. A recorder killed with SIGKILL would leave nothing readable. `SplitBagWriter` therefore
writes the bag as a sequence of *parts*:

* the part being recorded is an ordinary rosbags `Writer` bag in `<bag>/.recording/<name>_<i>/`;
* `split()` closes that writer, fsyncs its storage file, moves it atomically into the bag
  directory as `<bag>/<name>_<i>.mcap` (or `.db3`), and rewrites `<bag>/metadata.yaml`
  atomically (temp file, fsync, rename) listing every closed part in `relative_file_paths`
  and `files`, with the merged per-topic message counts;
* `close()` splits one last time and removes `.recording/`.

So the bag directory always holds a complete rosbag2 bag (version 9) of the closed parts, which
rosbags' `Reader`/`AnyReader` and rosbag2's `ros2 bag info|play` read like any split bag; a
crash loses only the open part. See docs/recording.md.
"""

from __future__ import annotations

import os
import shutil
from dataclasses import dataclass, field
from io import StringIO
from pathlib import Path
from typing import Sequence

from rosbags.interfaces import Connection, Qos
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.metadata import dump_qos_v9
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.store import Typestore
from ruamel.yaml import YAML

BAG_VERSION = 9  # rosbag2 metadata version of ROS 2 Jazzy
ROS_DISTRO = "jazzy"
STORAGES = {"mcap": (StoragePlugin.MCAP, ".mcap"), "sqlite3": (StoragePlugin.SQLITE3, ".db3")}
RECORDING_DIR = ".recording"


class RecorderError(RuntimeError):
    """A bag that cannot be created or written (exists already, unknown type, ...)."""


_TYPESTORE: Typestore | None = None


def jazzy_typestore() -> Typestore:
    """rosbags' typestore of ROS 2 Jazzy's standard messages (built once)."""
    global _TYPESTORE
    if _TYPESTORE is None:
        _TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
    return _TYPESTORE


@dataclass
class _Topic:
    name: str
    msgtype: str
    offered_qos: list[Qos]
    digest: str
    count: int = 0


@dataclass
class _PartInfo:
    path: str
    start_ns: int
    end_ns: int
    count: int


@dataclass
class _OpenPart:
    index: int
    writer: Writer
    connections: dict[str, Connection] = field(default_factory=dict)
    counts: dict[str, int] = field(default_factory=dict)
    start_ns: int = 2**63 - 1
    end_ns: int = 0
    count: int = 0


def _fsync_file(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY | os.O_DIRECTORY)
    except OSError:  # pragma: no cover - platforms without directory fds
        return
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


class SplitBagWriter:
    """Write a rosbag2 bag as closed parts; `metadata.yaml` always describes the closed ones.

    Not thread-safe: call it from one thread (the recorder calls it from its writer thread).
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        storage: str = "mcap",
        typestore: Typestore | None = None,
        fsync: bool = True,
        custom_data: dict[str, str] | None = None,
    ) -> None:
        if storage not in STORAGES:
            raise RecorderError(f"storage must be one of {', '.join(STORAGES)}, got {storage!r}")
        self.path = Path(path)
        self.name = self.path.name
        self.storage = storage
        self.plugin, self.suffix = STORAGES[storage]
        self.typestore = typestore or jazzy_typestore()
        self.fsync = fsync
        # never empty: rosbag2 reads custom_data as a map, and a null is best avoided
        self.custom_data = {"etilc.writer": "etilc_ros.recording.SplitBagWriter", **(custom_data or {})}
        self.topics: dict[str, _Topic] = {}
        self.parts: list[_PartInfo] = []
        self._part: _OpenPart | None = None
        self._next_index = 0
        self._open = False

    # -- lifecycle --------------------------------------------------------------------------
    def open(self) -> None:
        """Create the bag directory (never an existing one) with an empty, valid metadata.yaml."""
        if self.path.exists():
            raise RecorderError(f"{self.path} exists already, not overwriting")
        try:
            self.path.mkdir(mode=0o755, parents=True)
        except FileExistsError:
            raise RecorderError(f"{self.path} exists already, not overwriting") from None
        except OSError as err:
            raise RecorderError(f"cannot create bag directory {self.path}: {err.strerror}") from err
        (self.path / RECORDING_DIR).mkdir()
        self._open = True
        self._write_metadata()

    def close(self) -> None:
        """Close the open part (if any), leave the final metadata.yaml, remove `.recording/`."""
        if not self._open:
            return
        self.split()
        shutil.rmtree(self.path / RECORDING_DIR, ignore_errors=True)
        self._open = False

    def __enter__(self) -> SplitBagWriter:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- topics and messages ----------------------------------------------------------------
    def add_topic(self, topic: str, msgtype: str, offered_qos: Sequence[Qos] = ()) -> None:
        """Declare a topic; its type and QoS stay fixed for the whole bag (every part)."""
        if topic in self.topics:
            known = self.topics[topic]
            if known.msgtype != msgtype:
                raise RecorderError(f"{topic}: declared as {known.msgtype}, now {msgtype}")
            return
        if msgtype not in self.typestore.types:
            raise RecorderError(f"{topic}: type {msgtype} is not in the ROS 2 Jazzy typestore")
        self.topics[topic] = _Topic(topic, msgtype, list(offered_qos), self.typestore.hash_rihs01(msgtype))

    def has_topic(self, topic: str) -> bool:
        return topic in self.topics

    @property
    def part_message_count(self) -> int:
        """Messages in the open part (0 when none is open)."""
        return 0 if self._part is None else self._part.count

    def part_count(self, topic: str) -> int:
        return 0 if self._part is None else self._part.counts.get(topic, 0)

    @property
    def message_count(self) -> int:
        """Messages written so far, closed parts and open part together."""
        return sum(p.count for p in self.parts) + self.part_message_count

    def write(self, topic: str, timestamp_ns: int, data: bytes | memoryview) -> None:
        """Append one serialized (CDR) message to the open part, opening one when needed."""
        if not self._open:
            raise RecorderError(f"bag {self.path} is not open")
        part = self._part or self._open_part()
        conn = part.connections.get(topic)
        if conn is None:
            conn = self._add_connection(part, topic)
        part.writer.write(conn, timestamp_ns, data)
        part.counts[topic] = part.counts.get(topic, 0) + 1
        part.count += 1
        if timestamp_ns < part.start_ns:
            part.start_ns = timestamp_ns
        if timestamp_ns > part.end_ns:
            part.end_ns = timestamp_ns

    def split(self) -> Path | None:
        """Close the open part into the bag and rewrite metadata.yaml; returns the new file."""
        part, self._part = self._part, None
        if part is None:
            return None
        part_dir = part.writer.path
        part.writer.close()
        src = part_dir / f"{part_dir.name}{self.suffix}"
        dst = self.path / src.name
        if self.fsync:
            _fsync_file(src)
        os.replace(src, dst)
        if self.fsync:
            _fsync_dir(self.path)
        shutil.rmtree(part_dir, ignore_errors=True)
        self.parts.append(_PartInfo(dst.name, part.start_ns, part.end_ns, part.count))
        for topic, n in part.counts.items():
            self.topics[topic].count += n
        self._write_metadata()
        return dst

    # -- internals --------------------------------------------------------------------------
    def _open_part(self) -> _OpenPart:
        index = self._next_index
        self._next_index += 1
        part_dir = self.path / RECORDING_DIR / f"{self.name}_{index}"
        if part_dir.exists():  # left over by an earlier writer of this bag: never reuse it
            shutil.rmtree(part_dir)
        writer = Writer(part_dir, version=BAG_VERSION, storage_plugin=self.plugin)
        writer.open()
        self._part = _OpenPart(index, writer)
        return self._part

    def _add_connection(self, part: _OpenPart, topic: str) -> Connection:
        info = self.topics.get(topic)
        if info is None:
            raise RecorderError(f"topic {topic} was not declared with add_topic()")
        conn = part.writer.add_connection(
            topic, info.msgtype, typestore=self.typestore, offered_qos_profiles=info.offered_qos
        )
        part.connections[topic] = conn
        return conn

    def metadata(self) -> dict[str, object]:
        """The merged `rosbag2_bagfile_information` of the closed parts."""
        count = sum(p.count for p in self.parts)
        start = min((p.start_ns for p in self.parts if p.count), default=0)
        end = max((p.end_ns for p in self.parts if p.count), default=0)
        return {
            "version": BAG_VERSION,
            "storage_identifier": self.storage,
            "relative_file_paths": [p.path for p in self.parts],
            "duration": {"nanoseconds": max(0, end - start)},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": count,
            "topics_with_message_count": [
                {
                    "topic_metadata": {
                        "name": t.name,
                        "type": t.msgtype,
                        "serialization_format": "cdr",
                        "offered_qos_profiles": dump_qos_v9(t.offered_qos),
                        "type_description_hash": t.digest,
                    },
                    "message_count": t.count,
                }
                for t in self.topics.values()
                if t.count
            ],
            "compression_format": "",
            "compression_mode": "",
            "files": [
                {
                    "path": p.path,
                    "starting_time": {"nanoseconds_since_epoch": p.start_ns},
                    "duration": {"nanoseconds": max(0, p.end_ns - p.start_ns)},
                    "message_count": p.count,
                }
                for p in self.parts
            ],
            "custom_data": dict(self.custom_data),
            "ros_distro": ROS_DISTRO,
        }

    def _write_metadata(self) -> None:
        yaml = YAML(typ="safe")
        yaml.default_flow_style = False
        yaml.width = 4096  # no folded scalars (the type hashes) for yaml-cpp's sake
        text = StringIO()
        yaml.dump({"rosbag2_bagfile_information": self.metadata()}, text)
        target = self.path / "metadata.yaml"
        tmp = self.path / "metadata.yaml.tmp"
        with open(tmp, "w", encoding="utf-8") as handle:
            handle.write(text.getvalue())
            handle.flush()
            if self.fsync:
                os.fsync(handle.fileno())
        os.replace(tmp, target)
        if self.fsync:
            _fsync_dir(self.path)

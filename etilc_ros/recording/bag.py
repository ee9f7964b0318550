"""A rosbag2 writer that stays a valid bag on disk at every instant, split into closed parts.

rosbags' `Writer` produces a bag only in `close()`: its sqlite3 storage commits there, its MCAP
storage buffers ~1 MiB chunks and writes the summary there, and `metadata.yaml` is written
there. A recorder killed with SIGKILL would leave nothing readable. `SplitBagWriter` therefore
writes the bag as a sequence of *parts*:

* the part being recorded is an ordinary rosbags `Writer` bag in `<bag>/.recording/<name>_<i>/`;
* `split()` closes that writer, fsyncs its storage file, moves it atomically into the bag
  directory as `<bag>/<name>_<i>.mcap` (or `.db3`), rewrites `<bag>/metadata.yaml`
  atomically (temp file under `.recording/`, fsync, rename) listing every closed part in
  `relative_file_paths` and `files`, with the merged per-topic message counts, and only then
  removes the part's directory; `split()` returns once the part is listed, so whatever a
  caller announces after it survives a SIGKILL at any later instant;
* `close()` splits one last time and removes `.recording/`.

So the bag directory always holds a complete rosbag2 bag (version 9) of the closed parts, which
rosbags' `Reader`/`AnyReader` and rosbag2's `ros2 bag info|play` read like any split bag; a
crash loses only the open part. A SIGKILL inside a split, after the part's file was closed and
before the new `metadata.yaml` was in place, leaves that complete file unlisted (it was not
announced yet); `recover_bag()` lists it: each storage file carries its own rosbag2 metadata,
written by rosbags when the part closed, so a file is complete exactly when it holds one.
See docs/recording.md.
"""

from __future__ import annotations

import os
import re
import shutil
import signal
import sqlite3
import struct
from dataclasses import dataclass, field
from io import StringIO
from pathlib import Path
from typing import Any, Sequence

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
METADATA = "metadata.yaml"
METADATA_TMP = "metadata.yaml.tmp"  # under .recording/, so a crash never leaves it in the bag directory
MCAP_MAGIC = b"\x89MCAP0\r\n"

#: The points of a split a fault can be injected at (tests): before anything, after the part's
#: writer closed, after its file was moved into the bag, after the new metadata was written to
#: its temp file, after it replaced metadata.yaml, after the part's directory went, and (in
#: `BagRecorder`) after the recorder's counts announced the part.
SPLIT_STEPS = ("begin", "closed", "moved", "metadata_written", "listed", "cleaned", "announced")
#: `STEP` or `STEP@PART`: the writer SIGKILLs its own process at that step of a split (of part
#: PART only, or of every part). For crash tests; unset in normal use.
FAULT_ENV = "ETILC_RECORDER_FAULT"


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


def fault_point(text: str | None) -> tuple[str, int | None] | None:
    """Parse `FAULT_ENV`: `(step, part or None)`, or None when unset; a typo is an error, not a no-op."""
    if not text:
        return None
    step, _, part = text.partition("@")
    if step not in SPLIT_STEPS or (part and not part.isdigit()):
        raise RecorderError(f"{FAULT_ENV}={text!r}: give STEP or STEP@PART, STEP one of {', '.join(SPLIT_STEPS)}")
    return step, int(part) if part else None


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
        self._fault = fault_point(os.environ.get(FAULT_ENV))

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

    @property
    def part_end_ns(self) -> int:
        """Log time of the open part's latest message (0 when none is open)."""
        return 0 if self._part is None else self._part.end_ns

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

    def split(self, custom_data: dict[str, str] | None = None) -> Path | None:
        """Close the open part into the bag and rewrite metadata.yaml; returns the new file.

        Returns once metadata.yaml lists the part (fsynced when `fsync`); `custom_data` updates
        the bag's `custom_data` in that same metadata.yaml (e.g. totals so far).
        """
        if custom_data:
            self.custom_data.update(custom_data)
        part, self._part = self._part, None
        if part is None:
            return None
        self._at("begin", part.index)
        part_dir = part.writer.path
        part.writer.close()
        src = part_dir / f"{part_dir.name}{self.suffix}"
        dst = self.path / src.name
        self._at("closed", part.index)
        if self.fsync:
            _fsync_file(src)
        os.replace(src, dst)
        if self.fsync:
            _fsync_dir(self.path)
        self._at("moved", part.index)
        self.parts.append(_PartInfo(dst.name, part.start_ns, part.end_ns, part.count))
        for topic, n in part.counts.items():
            self.topics[topic].count += n
        self._write_metadata(part.index)
        self._at("listed", part.index)
        shutil.rmtree(part_dir, ignore_errors=True)
        self._at("cleaned", part.index)
        return dst

    def fault_hook(self, step: str, index: int) -> None:
        """`FAULT_ENV`'s hook, for the steps of a split that happen outside the writer."""
        self._at(step, index)

    def _at(self, step: str, index: int) -> None:
        """The fault hook (`FAULT_ENV`): SIGKILL this process at `step` of the split of part `index`."""
        if self._fault is not None and self._fault[0] == step and self._fault[1] in (None, index):
            os.kill(os.getpid(), signal.SIGKILL)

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

    def _write_metadata(self, index: int | None = None) -> None:
        _write_metadata_file(self.path, {"rosbag2_bagfile_information": self.metadata()}, self.fsync,
                             before_rename=None if index is None else lambda: self._at("metadata_written", index))


def _metadata_text(doc: dict[str, Any]) -> str:
    yaml = YAML(typ="safe")
    yaml.default_flow_style = False
    yaml.width = 4096  # no folded scalars (the type hashes) for yaml-cpp's sake
    text = StringIO()
    yaml.dump(doc, text)
    return text.getvalue()


def _write_metadata_file(bag: Path, doc: dict[str, Any], fsync: bool, before_rename: Any = None) -> None:
    """Replace `bag/metadata.yaml` atomically: temp file under `.recording/` (created if need be), fsync, rename."""
    work = bag / RECORDING_DIR
    work.mkdir(exist_ok=True)
    tmp = work / METADATA_TMP
    with open(tmp, "w", encoding="utf-8") as handle:
        handle.write(_metadata_text(doc))
        handle.flush()
        if fsync:
            os.fsync(handle.fileno())
    if before_rename is not None:
        before_rename()
    os.replace(tmp, bag / METADATA)
    if fsync:
        _fsync_dir(bag)


# -- recovery after a crash -----------------------------------------------------------------
@dataclass
class Recovery:
    """What `recover_bag` did: parts it listed, open parts that were lost, stale files it removed."""

    bag: Path
    recovered: list[str] = field(default_factory=list)
    lost: list[str] = field(default_factory=list)
    removed: list[str] = field(default_factory=list)

    def __str__(self) -> str:
        text = f"{self.bag}: listed {len(self.recovered)} more part(s)"
        if self.recovered:
            text += f" ({', '.join(self.recovered)})"
        if self.lost:
            text += f"; lost open part(s) {', '.join(self.lost)} (never closed, left in {RECORDING_DIR}/)"
        if self.removed:
            text += f"; removed {', '.join(self.removed)}"
        return text


def embedded_metadata(path: Path) -> dict[str, Any] | None:
    """The rosbag2 metadata a rosbags writer stores inside a storage file when it closes it, or
    None when there is none (the file was never closed: truncated MCAP, uncommitted sqlite3)."""
    try:
        if path.suffix == ".db3":
            text = _sqlite_metadata(path)
        elif path.suffix == ".mcap":
            text = _mcap_metadata(path)
        else:
            return None
    except (OSError, sqlite3.Error, struct.error, UnicodeDecodeError, ValueError):
        return None
    if not text:
        return None
    try:
        doc = YAML(typ="safe").load(text)
    except Exception:  # noqa: BLE001 - ruamel's error types vary; unreadable is unreadable
        return None
    return doc if isinstance(doc, dict) and "relative_file_paths" in doc else None


def _sqlite_metadata(path: Path) -> str | None:
    conn = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
    try:
        row = conn.execute("SELECT metadata FROM metadata ORDER BY id DESC LIMIT 1").fetchone()
    finally:
        conn.close()
    return None if row is None else str(row[0])


def _mcap_metadata(path: Path) -> str | None:
    """Walk the records of a complete MCAP file (end magic present) to its `rosbag2` Metadata record."""
    with open(path, "rb") as handle:
        data = handle.read()
    if len(data) < 2 * len(MCAP_MAGIC) or not data.startswith(MCAP_MAGIC) or not data.endswith(MCAP_MAGIC):
        return None
    pos, end = len(MCAP_MAGIC), len(data) - len(MCAP_MAGIC)
    while pos + 9 <= end:
        opcode, length = data[pos], struct.unpack_from("<Q", data, pos + 1)[0]
        body = pos + 9
        if body + length > end:
            return None
        if opcode == 0x0C:  # Metadata: name, then a map<string, string> (byte length first)
            name, at = _mcap_string(data, body)
            if name == "rosbag2":
                map_end = at + 4 + struct.unpack_from("<I", data, at)[0]
                at += 4
                while at < map_end:
                    key, at = _mcap_string(data, at)
                    value, at = _mcap_string(data, at)
                    if key == "serialized_metadata":
                        return value
        elif opcode == 0x02:  # Footer
            return None
        pos = body + length
    return None


def _mcap_string(data: bytes, at: int) -> tuple[str, int]:
    n = struct.unpack_from("<I", data, at)[0]
    return data[at + 4: at + 4 + n].decode("utf-8"), at + 4 + n


def recover_bag(path: str | os.PathLike[str], *, fsync: bool = True) -> Recovery:
    """Bring a bag whose recorder was killed into its final shape; idempotent, safe to rerun.

    Every complete part that metadata.yaml does not list (closed, in the bag directory or still
    under `.recording/`) is moved into place and listed, in part order; stale temp files go;
    parts that were never closed stay under `.recording/` and are reported as lost.
    """
    bag = Path(path)
    if not bag.is_dir():
        raise RecorderError(f"{bag}: no bag directory")
    report = Recovery(bag)
    meta_path = bag / METADATA
    info: dict[str, Any]
    if meta_path.exists():
        try:
            info = YAML(typ="safe").load(meta_path.read_text(encoding="utf-8"))["rosbag2_bagfile_information"]
        except Exception as err:  # noqa: BLE001 - atomic writes make this a foreign or damaged file
            raise RecorderError(f"{meta_path}: not a rosbag2 metadata file ({err})") from None
    else:  # killed between creating the directory and writing the first metadata.yaml
        info = _empty_metadata(bag)
    listed = set(info.get("relative_file_paths") or [])
    name = bag.name
    pattern = re.compile(rf"{re.escape(name)}_(\d+)(\.mcap|\.db3)")
    work = bag / RECORDING_DIR
    dir_pattern = re.compile(rf"{re.escape(name)}_(\d+)")
    candidates: dict[int, Path] = {}
    for file in bag.iterdir():
        match = pattern.fullmatch(file.name)
        if match and file.name not in listed:
            candidates[int(match.group(1))] = file
    if work.is_dir():
        for part_dir in work.iterdir():
            match = dir_pattern.fullmatch(part_dir.name)
            if not match or not part_dir.is_dir():
                continue
            for suffix in (".mcap", ".db3"):
                file = part_dir / f"{part_dir.name}{suffix}"
                if file.exists() and f"{part_dir.name}{suffix}" not in listed:
                    candidates.setdefault(int(match.group(1)), file)
    added = []
    for index in sorted(candidates):
        file = candidates[index]
        part = embedded_metadata(file)
        if part is None:
            report.lost.append(file.name)
            continue
        if file.parent != bag:
            if fsync:
                _fsync_file(file)
            os.replace(file, bag / file.name)
        added.append((file.name, part))
        report.recovered.append(file.name)
    if added:
        if fsync:
            _fsync_dir(bag)
        for file_name, part in added:
            _merge_part(info, file_name, part)
        custom = dict(info.get("custom_data") or {})
        custom["etilc.recovered"] = ",".join(filter(None, [custom.get("etilc.recovered", ""), *report.recovered]))
        info["custom_data"] = custom
    if added or not meta_path.exists():
        _write_metadata_file(bag, {"rosbag2_bagfile_information": info}, fsync)
    for stale in (bag / METADATA_TMP, work / METADATA_TMP):
        if stale.exists():
            stale.unlink()
            report.removed.append(str(stale.relative_to(bag)))
    if work.is_dir():
        for part_dir in list(work.iterdir()):
            if part_dir.is_dir() and not any(part_dir.glob(f"{part_dir.name}.*")):
                shutil.rmtree(part_dir, ignore_errors=True)  # a closed part moved out: only its rosbags metadata left
        if not any(work.iterdir()):
            work.rmdir()
    return report


def _empty_metadata(bag: Path) -> dict[str, Any]:
    suffixes = {p.suffix for p in bag.rglob("*") if p.suffix in (".mcap", ".db3")}
    storage = "sqlite3" if suffixes == {".db3"} else "mcap"
    return {
        "version": BAG_VERSION, "storage_identifier": storage, "relative_file_paths": [],
        "duration": {"nanoseconds": 0}, "starting_time": {"nanoseconds_since_epoch": 0}, "message_count": 0,
        "topics_with_message_count": [], "compression_format": "", "compression_mode": "", "files": [],
        "custom_data": {"etilc.writer": "etilc_ros.recording.SplitBagWriter"}, "ros_distro": ROS_DISTRO,
    }


def _merge_part(info: dict[str, Any], file_name: str, part: dict[str, Any]) -> None:
    """Add one part (its embedded rosbags metadata) to the bag's metadata, as `split()` would have."""
    count = int(part.get("message_count", 0))
    start = int(part.get("starting_time", {}).get("nanoseconds_since_epoch", 0))
    duration = int(part.get("duration", {}).get("nanoseconds", 0))
    info["relative_file_paths"] = [*(info.get("relative_file_paths") or []), file_name]
    info["files"] = [*(info.get("files") or []), {
        "path": file_name, "starting_time": {"nanoseconds_since_epoch": start},
        "duration": {"nanoseconds": duration}, "message_count": count,
    }]
    topics = {t["topic_metadata"]["name"]: t for t in info.get("topics_with_message_count") or []}
    for entry in part.get("topics_with_message_count") or []:
        n = int(entry.get("message_count", 0))
        if not n:
            continue
        known = topics.get(entry["topic_metadata"]["name"])
        if known is None:
            topics[entry["topic_metadata"]["name"]] = {"topic_metadata": dict(entry["topic_metadata"]), "message_count": n}
        else:
            known["message_count"] = int(known["message_count"]) + n
    info["topics_with_message_count"] = list(topics.values())
    spans = [(int(f["starting_time"]["nanoseconds_since_epoch"]), int(f["duration"]["nanoseconds"]))
             for f in info["files"] if int(f.get("message_count", 0))]
    info["message_count"] = sum(int(f.get("message_count", 0)) for f in info["files"])
    first = min((s for s, _ in spans), default=0)
    last = max((s + d for s, d in spans), default=0)
    info["starting_time"] = {"nanoseconds_since_epoch": first}
    info["duration"] = {"nanoseconds": max(0, last - first)}

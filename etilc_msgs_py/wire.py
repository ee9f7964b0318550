"""The loop's messages as CDR bytes: what rclpy's raw subscriptions take and `publish(bytes)` sends.

At 1 kHz rclpy's own conversion is most of a message's cost: here, deserializing a 2-joint
`sensor_msgs/JointState` into its Python object takes about 11 us and serializing one about
4 us, against about 1 us for reading the few fields the loop needs straight from the bytes.
So the controller's state subscription and the simulator's command subscription are raw, and
the loop's publishers send bytes packed here. Everything else on the wire is unchanged: the
bytes are the CDR (XCDR1, little endian) that rmw_fastrtps writes for the same message (its
padding bytes aside, which it leaves unset and we write as zeros), so
`ros2 topic echo`, the recorder and any other subscriber read them as usual
(`tests/test_wire.py` checks every layout against rclpy's serializer).

Readers take a fast path for the layout they saw last (the bytes from the frame id to the
names' end compared at once); any other message is left to the checking path of
`etilc_msgs_py.convert` on the deserialized message, which gives a rejection its reason and
teaches the reader the new layout.
"""

from __future__ import annotations

import struct
from typing import Sequence

ENCAPSULATION = b"\x00\x01\x00\x00"  # CDR, little endian (the rmw's choice on this platform)
_ORIGIN = 4  # CDR alignment counts from the end of the encapsulation header
_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")


def _pad(offset: int, alignment: int) -> int:
    """Bytes of padding before a value of `alignment` at buffer `offset`."""
    return -(offset - _ORIGIN) % alignment


class WireError(ValueError):
    """Bytes that are not a serialized message of the expected type."""


class _Reader:
    """Sequential CDR reads from a serialized message (the slow path's layout walk); `spans` are
    the byte ranges read (padding, which serializers may leave unset, is not among them)."""

    def __init__(self, raw: bytes) -> None:
        if raw[:2] != ENCAPSULATION[:2]:
            raise WireError(f"not little-endian CDR (encapsulation {raw[:4].hex()})")
        self.raw = raw
        self.at = _ORIGIN
        self.spans: list[tuple[int, int]] = []

    def align(self, alignment: int) -> None:
        self.at += _pad(self.at, alignment)

    def _take(self, size: int) -> int:
        if self.at + size > len(self.raw):
            raise WireError("the message ends inside a field")
        start = self.at
        if self.spans and self.spans[-1][1] == start:
            self.spans[-1] = (self.spans[-1][0], start + size)
        else:
            self.spans.append((start, start + size))
        self.at += size
        return start

    def u32(self) -> int:
        self.align(4)
        (value,) = _U32.unpack_from(self.raw, self._take(4))
        return value

    def string(self) -> bytes:
        size = self.u32()
        if size == 0:
            raise WireError("a string without its NUL")
        start = self._take(size)
        return self.raw[start:start + size - 1]

    def doubles_at(self) -> tuple[int, int, int]:
        """(offset of the count, offset of the values, count) of a float64 sequence."""
        self.align(4)
        at = self.at
        count = self.u32()
        if count:
            self.align(8)
        start = self._take(8 * count) if count else self.at
        return at, start, count


class JointStateLayout:
    """Where a JointState's arrays sit, for one frame id and one list of names: `key` are the
    byte ranges of the frame id and the names (their padding left out)."""

    def __init__(self, raw: bytes) -> None:
        reader = _Reader(raw)
        reader.at += _STAMP.size
        reader.string()  # frame_id
        names = [reader.string().decode(errors="replace") for _ in range(reader.u32())]
        self.names = names
        self.key = tuple(reader.spans)
        self.position = reader.doubles_at()
        self.velocity = reader.doubles_at()
        self.effort = reader.doubles_at()


def _doubles_struct(count: int) -> struct.Struct:
    return struct.Struct(f"<{count}d")


class JointStateReader:
    """Positions and velocities (or efforts) of `joint_names` from serialized JointStates.

    `read(raw)` gives `(stamp_ns, first, second)` as lists in joint order, or None when the
    message is not in the last layout seen with every value finite: the caller then
    deserializes it and checks it the slow way (which names the reason), and `learn(raw)`
    adopts the layout of a message that passed. `fields` picks the arrays: ("position",
    "velocity") for a state, ("effort",) for a command.
    """

    def __init__(self, joint_names: Sequence[str], fields: Sequence[str] = ("position", "velocity")) -> None:
        self.joint_names = list(joint_names)
        self.fields = tuple(fields)
        self._key: tuple[tuple[int, int, bytes], ...] = ()  # (start, end, bytes) of the frame id and names
        self._size = -1
        self._width = 0
        self._reads: list[tuple[int, struct.Struct]] = []  # (offset of the count, struct) per field
        self._order: list[int] | None = None

    def learn(self, raw: bytes) -> None:
        """Take the layout of `raw` (a message the checking path accepted) for the next ones."""
        try:
            layout = JointStateLayout(raw)
        except WireError:
            self._size = -1
            return
        width = len(layout.names)
        spans = [getattr(layout, f) for f in self.fields]
        if any(count != width for _, _, count in spans) or not set(self.joint_names) <= set(layout.names):
            self._size = -1
            return
        self._key = tuple((a, b, raw[a:b]) for a, b in layout.key)
        self._size = len(raw)  # the publisher's own length for this layout (rmw_fastrtps may add a few bytes)
        # each field read with its count, which must stay the width
        self._reads = [(at, struct.Struct(f"<I{start - at - 4}x{count}d")) for at, start, count in spans]
        self._width = width
        order = [layout.names.index(n) for n in self.joint_names]
        self._order = None if order == list(range(width)) else order

    def read(self, raw: bytes) -> tuple[int, list[float], ...] | None:  # type: ignore[misc]
        if len(raw) != self._size:
            return None
        for a, b, key in self._key:
            if raw[a:b] != key:
                return None
        sec, nanosec = _STAMP.unpack_from(raw, _ORIGIN)
        width = self._width
        values = []
        total = 0.0
        for at, s in self._reads:
            count, *v = s.unpack_from(raw, at)
            if count != width:
                return None
            total += sum(v)
            values.append(v)
        if total - total != 0.0:  # a NaN or an infinity somewhere: the checking path says which
            return None
        order = self._order
        if order is not None:
            values = [[v[i] for i in order] for v in values]
        return (sec * 1_000_000_000 + nanosec, *values)


class JointStateWriter:
    """Serialized JointStates with fixed names and an empty frame id: `pack(stamp_ns, position,
    velocity, effort)`; an empty sequence is passed as `()` (a command carries efforts only)."""

    def __init__(self, joint_names: Sequence[str], widths: tuple[int, int, int]) -> None:
        head = bytearray(ENCAPSULATION)
        head += b"\x00" * _STAMP.size  # the stamp's place: packed per message
        head += _string(b"", len(head))  # frame_id
        head += b"\x00" * _pad(len(head), 4)
        head += _U32.pack(len(joint_names))
        for name in joint_names:
            head += b"\x00" * _pad(len(head), 4)
            head += _string(name.encode(), len(head))
        self._names_block = bytes(head[_ORIGIN + _STAMP.size:])
        fmt = ["<"]
        at = len(head)
        for width in widths:
            pad = _pad(at, 4)
            fmt.append(f"{pad}xI")
            at += pad + 4
            if width:
                pad = _pad(at, 8)
                fmt.append(f"{pad}x{width}d")
                at += pad + 8 * width
        self._tail = struct.Struct("".join(fmt))
        self._widths = widths
        self.size = at

    def pack(self, stamp_ns: int, *arrays: Sequence[float]) -> bytes:
        sec, nanosec = divmod(stamp_ns, 1_000_000_000)
        values: list[float | int] = []
        for width, values_of in zip(self._widths, arrays):
            values.append(width)
            values.extend(values_of)
        return b"".join((ENCAPSULATION, _STAMP.pack(sec, nanosec), self._names_block, self._tail.pack(*values)))


def _string(text: bytes, at: int) -> bytes:
    """A CDR string at buffer offset `at` (4-aligned): length with the NUL, the bytes, the NUL."""
    assert _pad(at, 4) == 0
    return _U32.pack(len(text) + 1) + text + b"\x00"


class Float64ArrayWriter:
    """Serialized `std_msgs/Float64MultiArray` of `width` values, one dimension labelled
    `label` (the ros2_control forward_command_controller's form)."""

    def __init__(self, width: int, label: str = "joints") -> None:
        head = bytearray(ENCAPSULATION)
        head += _U32.pack(1)  # layout.dim: one dimension
        head += _string(label.encode(), len(head))
        head += b"\x00" * _pad(len(head), 4)
        head += _U32.pack(width) + _U32.pack(width)  # size, stride
        head += _U32.pack(0)  # data_offset
        head += _U32.pack(width)  # data's count
        head += b"\x00" * _pad(len(head), 8)
        self._head = bytes(head)
        self._data = _doubles_struct(width)

    def pack(self, values: Sequence[float]) -> bytes:
        return self._head + self._data.pack(*values)


class Float64ArrayReader:
    """The `width` values of a serialized Float64MultiArray in the layout seen last, or None
    (the caller deserializes and checks it; `learn` takes the layout of one that passed).
    The layout is compared on the bytes read, not on the padding (which serializers may leave
    unset), as JointStateReader does."""

    def __init__(self, width: int) -> None:
        self.width = width
        self._key: tuple[tuple[int, int, bytes], ...] = ()  # (start, end, bytes) of the layout and the count
        self._start = 0
        self._size = -1
        self._data = _doubles_struct(width)

    def learn(self, raw: bytes) -> None:
        self._size = -1
        try:
            reader = _Reader(raw)
            for _ in range(reader.u32()):
                reader.string()
                reader.u32()
                reader.u32()
            reader.u32()  # data_offset
            _, start, count = reader.doubles_at()
        except WireError:
            return
        if count != self.width:
            return
        # the spans read before the values: the layout, the data offset and the count
        self._key = tuple((a, min(b, start), raw[a:min(b, start)]) for a, b in reader.spans if a < start)
        self._start, self._size = start, len(raw)

    def read(self, raw: bytes) -> list[float] | None:
        if len(raw) != self._size:
            return None
        for a, b, key in self._key:
            if raw[a:b] != key:
                return None
        values = list(self._data.unpack_from(raw, self._start))
        total = sum(values)
        return values if total - total == 0.0 else None


_CLOCK = struct.Struct("<4siI")


def clock_bytes(stamp_ns: int) -> bytes:
    """A serialized `rosgraph_msgs/Clock` at `stamp_ns`."""
    sec, nanosec = divmod(stamp_ns, 1_000_000_000)
    return _CLOCK.pack(ENCAPSULATION, sec, nanosec)


def clock_ns(raw: bytes) -> int:
    """The time of a serialized `rosgraph_msgs/Clock` (as `clock_bytes` packs it), in ns."""
    _, sec, nanosec = _CLOCK.unpack_from(raw)
    return sec * 1_000_000_000 + nanosec

"""Typed converters between the contract's standard messages and numpy arrays, with validation.

Every `*_from_*` function either returns clean arrays or raises `RejectedMessage` with a short
`reason` (one of `REASONS`), which the nodes count and log; nothing malformed reaches a law.
"""

from __future__ import annotations

import math
from array import array
from collections import Counter
from dataclasses import dataclass, field
from typing import Callable, Mapping, NamedTuple, Sequence

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

WRONG_NAMES = "wrong_joint_names"
WRONG_LENGTH = "wrong_length"
NON_FINITE = "non_finite"
STALE = "stale_stamp"
UNEXPECTED = "unexpected"
BEYOND_LIMITS = "beyond_limits"
REASONS = (WRONG_NAMES, WRONG_LENGTH, NON_FINITE, STALE, UNEXPECTED, BEYOND_LIMITS)


class RejectedMessage(ValueError):
    """A message that breaks the contract; `reason` is one of `REASONS`."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason
        self.detail = detail


@dataclass
class RejectionCounter:
    """Counts rejected messages per reason and logs the first ones, then every `log_every`-th."""

    log: Callable[[str], None] = print
    log_every: int = 1000
    counts: Counter[str] = field(default_factory=Counter)

    def reject(self, where: str, err: RejectedMessage) -> None:
        self.counts[err.reason] += 1
        n = self.counts[err.reason]
        if n <= 3 or n % self.log_every == 0:
            self.log(f"rejected {where} ({n} so far for {err.reason}): {err.detail}")

    @property
    def total(self) -> int:
        return sum(self.counts.values())


# -- time -------------------------------------------------------------------------------
def stamp_to_ns(stamp: Time) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def ns_to_stamp(ns: int) -> Time:
    sec, nanosec = divmod(int(ns), 1_000_000_000)
    return Time(sec=sec, nanosec=nanosec)


# -- joint vectors ----------------------------------------------------------------------
def _order(names: Sequence[str], expected: Sequence[str]) -> list[int] | None:
    """Indices taking `names` into the `expected` order; None when already in order. `names`
    may hold more joints than `expected` (a command must hold exactly those)."""
    if names == expected or list(names) == list(expected):
        return None
    names = list(names)
    if len(set(names)) != len(names):
        raise RejectedMessage(WRONG_NAMES, f"joints {names} are not unique")
    missing = [n for n in expected if n not in names]
    if missing:
        raise RejectedMessage(WRONG_NAMES, f"joints {missing} are missing (the message has {names})")
    return [names.index(n) for n in expected]


def _values(values: Sequence[float], n: int, what: str, order: list[int] | None, n_values: int | None = None) -> list[float]:
    """`n` finite floats in joint order; `n_values` (default `n`) is how many the message must carry.

    A message's `float64[]` field is an `array.array('d')`: `tolist()` and one sum check every
    value (a NaN or an infinity makes `sum - sum` NaN; only then is each value looked at, so a
    sum that merely overflows is not taken for a non-finite value)."""
    if len(values) != (n if n_values is None else n_values):
        raise RejectedMessage(WRONG_LENGTH, f"{what} has {len(values)} values for {n if n_values is None else n_values} joints")
    if order is None:
        v = values.tolist() if isinstance(values, array) else [float(x) for x in values]
    else:
        v = [float(values[i]) for i in order]
    total = sum(v)
    if total - total != 0.0 and not all(map(math.isfinite, v)):
        raise RejectedMessage(NON_FINITE, f"{what} is not finite: {v}")
    return v


def _vector(values: Sequence[float], n: int, what: str, order: list[int] | None, n_values: int | None = None) -> np.ndarray:
    """`_values` as an array."""
    return np.array(_values(values, n, what, order, n_values))


class JointSelector:
    """Picks `joint_names` out of a JointState by name, in any order and among other joints
    (joint_state_broadcaster publishes every joint of the robot). The name-to-slot map is built
    once per distinct name list, as the broadcaster builds its own at activation."""

    def __init__(self, joint_names: Sequence[str]) -> None:
        self.joint_names = list(joint_names)
        self._names: list[str] | None = None
        self._order: list[int] | None = None

    def order(self, names: Sequence[str]) -> list[int] | None:
        if names != self._names:
            order = _order(names, self.joint_names)  # raises before the cache changes
            self._names, self._order = list(names), order
        return self._order

    def sample(self, msg: JointState) -> StateSample:
        """`state_from_joint_state(msg, self)`, the 1 kHz path inlined: when the names are the
        expected ones in order, both fields have that length and one sum shows every value finite,
        the sample is built at once; anything else goes through the checking path, which raises
        the reason."""
        names = msg.name
        if names == self._names and self._order is None:
            position, velocity = msg.position, msg.velocity
            width = len(names)
            if len(position) == width and len(velocity) == width and type(position) is array and type(velocity) is array:
                q, dq = position.tolist(), velocity.tolist()
                total = sum(q) + sum(dq)
                if total - total == 0.0:
                    stamp = msg.header.stamp
                    return StateSample(stamp.sec * 1_000_000_000 + stamp.nanosec, np.array(q), np.array(dq))
        return state_from_joint_state(msg, self)


class StateSample(NamedTuple):
    """A joint state in joint order (a tuple: built at 1 kHz, cheaper than a frozen dataclass)."""

    stamp_ns: int
    q: np.ndarray
    dq: np.ndarray


def state_from_joint_state(msg: JointState, joints: JointSelector | Sequence[str]) -> StateSample:
    """Positions and velocities of `joints` in their order; rejects missing names, lengths, NaN/inf."""
    selector = joints if isinstance(joints, JointSelector) else JointSelector(joints)
    order = selector.order(msg.name)
    n = len(selector.joint_names)
    width = len(msg.name)
    return StateSample(
        stamp_ns=stamp_to_ns(msg.header.stamp),
        q=_vector(msg.position, n, "position", order, width),
        dq=_vector(msg.velocity, n, "velocity", order, width),
    )


def set_stamp(stamp: Time, ns: int) -> None:
    """Write `ns` into an existing Time (the 1 kHz publishers reuse their messages)."""
    stamp.sec, stamp.nanosec = divmod(int(ns), 1_000_000_000)


def joint_state(
    stamp_ns: int,
    joint_names: Sequence[str],
    q: np.ndarray,
    dq: np.ndarray,
    effort: np.ndarray | None = None,
    *,
    reuse: JointState | None = None,
) -> JointState:
    """The state message; `reuse` fills a message made before (names kept) instead of a new one."""
    msg = reuse if reuse is not None else JointState(name=list(joint_names))
    set_stamp(msg.header.stamp, stamp_ns)
    msg.position = _doubles(q)
    msg.velocity = _doubles(dq)
    msg.effort = array("d") if effort is None else _doubles(effort)
    return msg


def _doubles(values: np.ndarray | Sequence[float]) -> array:
    """A `float64[]` field's own type, which its setter takes without checking each value."""
    return array("d", values.tolist() if isinstance(values, np.ndarray) else values)


@dataclass(frozen=True)
class EffortCommand:
    """Effort (N m) answering the state stamped `stamp_ns`; `stamp_ns` is None when the
    transport carries no stamp (Float64MultiArray)."""

    stamp_ns: int | None
    effort: np.ndarray


def effort_command(
    stamp_ns: int, joint_names: Sequence[str], effort: np.ndarray | Sequence[float], *, reuse: JointState | None = None
) -> JointState:
    """The stamped command: a JointState with names and efforts only, stamp of the state.

    The efforts go in as an `array('d')`, the field's own type (the generated setter takes it
    as is; a list is checked value by value)."""
    msg = reuse if reuse is not None else JointState(name=list(joint_names))
    set_stamp(msg.header.stamp, stamp_ns)
    msg.effort = _doubles(effort)
    return msg


def command_from_joint_state(msg: JointState, joint_names: Sequence[str]) -> EffortCommand:
    if len(msg.name) != len(joint_names):
        raise RejectedMessage(WRONG_NAMES, f"joints {list(msg.name)}, expected {list(joint_names)}")
    order = _order(msg.name, joint_names)
    return EffortCommand(stamp_to_ns(msg.header.stamp), _vector(msg.effort, len(joint_names), "effort", order))


def forward_command(effort: np.ndarray | Sequence[float]) -> Float64MultiArray:
    """The ros2_control `forward_command_controller` form: data only, joint order implied."""
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label="joints", size=len(effort), stride=len(effort))]
    msg.data = _doubles(effort)
    return msg


def command_from_forward(msg: Float64MultiArray, n_joints: int) -> EffortCommand:
    return EffortCommand(None, _vector(msg.data, n_joints, "data", None))


# -- the reference ------------------------------------------------------------------------
def joint_trajectory(joint_names: Sequence[str], t_s: np.ndarray, q: np.ndarray, dq: np.ndarray | None = None,
                     ddq: np.ndarray | None = None) -> JointTrajectory:
    """The motion in use (`/etilc/reference`): one point per time `t_s` (s since the trial's sample 0,
    `time_from_start`, to the nanosecond) with positions (K, n) and, when given, velocities and
    accelerations; the header's stamp is zero ("start when received", as a trajectory controller
    reads it): sample 0 of each iteration is the start."""
    msg = JointTrajectory(joint_names=list(joint_names))
    points = []
    for i, t in enumerate(np.asarray(t_s, dtype=float).tolist()):
        sec, nanosec = divmod(int(round(t * 1e9)), 1_000_000_000)
        point = JointTrajectoryPoint(positions=_doubles(q[i]))
        if dq is not None:
            point.velocities = _doubles(dq[i])
        if ddq is not None:
            point.accelerations = _doubles(ddq[i])
        point.time_from_start.sec, point.time_from_start.nanosec = sec, nanosec
        points.append(point)
    msg.points = points
    return msg


class TrajectoryArrays(NamedTuple):
    """A JointTrajectory's points in `joint_names` order: times (K,) s, positions (K, n), and
    velocities, accelerations (K, n) when every point has them (else None)."""

    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray | None
    ddq: np.ndarray | None


def trajectory_arrays(msg: object, joint_names: Sequence[str]) -> TrajectoryArrays:
    """The points of a `trajectory_msgs/msg/JointTrajectory` (rclpy's, or rosbags' from a bag) by
    joint name; `RejectedMessage` when a joint is missing or a point is short or not finite."""
    names = list(msg.joint_names)  # type: ignore[attr-defined]
    order = _order(names, joint_names)
    n, width = len(joint_names), len(names)
    points = list(msg.points)  # type: ignore[attr-defined]
    t = np.array([int(p.time_from_start.sec) + int(p.time_from_start.nanosec) * 1e-9 for p in points])
    q = np.array([_values(p.positions, n, f"point {i} positions", order, width) for i, p in enumerate(points)])

    def optional(field: str) -> np.ndarray | None:
        if not points or any(len(getattr(p, field)) == 0 for p in points):
            return None
        return np.array([_values(getattr(p, field), n, f"point {i} {field}", order, width)
                         for i, p in enumerate(points)])

    return TrajectoryArrays(t, q.reshape(len(points), n), optional("velocities"), optional("accelerations"))


# -- reports ----------------------------------------------------------------------------
def _format(value: object) -> str:
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else str(value)
    return str(value)


def status(name: str, message: str, values: Mapping[str, object], level: int = 0) -> DiagnosticStatus:
    """A DiagnosticStatus whose key/values read well in `ros2 topic echo`; floats keep every digit."""
    msg = DiagnosticStatus()
    msg.level = bytes([level])
    msg.name = name
    msg.message = message
    msg.hardware_id = ""
    msg.values = [KeyValue(key=str(k), value=_format(v)) for k, v in values.items()]
    return msg


def node_diagnostics(
    node: str, stamp_ns: int, message: str, values: Mapping[str, object], rejections: RejectionCounter
) -> DiagnosticArray:
    """A node's `/diagnostics` message: its state `values` and its rejections per reason."""
    msg = DiagnosticArray()
    msg.header.stamp = ns_to_stamp(stamp_ns)
    counts = {f"rejected.{reason}": rejections.counts.get(reason, 0) for reason in REASONS}  # zeros too
    msg.status = [status(node, message, {**values, **counts})]
    return msg


def status_values(msg: DiagnosticStatus) -> dict[str, str]:
    return {kv.key: kv.value for kv in msg.values}


def parse_number(text: str) -> float | int:
    """Read back a value written by `status` (ints stay ints)."""
    try:
        return int(text)
    except ValueError:
        return float(text)

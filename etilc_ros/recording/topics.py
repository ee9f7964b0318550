"""Which topics the recorder takes, with which type and subscription QoS.

The contract's topics (etilc_msgs_py.names) are known by name; any other standard topic can be
given as `NAME:pkg/msg/Type`. The subscription QoS follows the contract (so it always matches
the publishers: reliable, transient-local for the report topic and the reference, which the
trial manager publishes once) with a deep queue, so a
momentary stall of the recorder never loses a sample: the DDS reader keeps up to `depth`
samples while Python is busy, and a KEEP_LAST reader never blocks a publisher.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Iterable, Sequence

from rclpy.qos import HistoryPolicy, QoSProfile
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

from etilc_msgs_py import names
from etilc_msgs_py.qos import CLOCK_QOS, DIAGNOSTICS_QOS, LOOP_QOS, RECORDED_LOOP_QOS, REFERENCE_QOS, REPORT_QOS
from etilc_ros.recording.bag import RecorderError
from etilc_ros.recording.core import DEFAULT_TOPICS, LOOP_TOPICS  # noqa: F401 - re-exported

#: Samples a subscription holds while the recorder is busy: a minute at 1 kHz. Lockstep runs
#: flat out (2-15x real time) and on a loaded 2-CPU machine outran a 5000-sample queue by
#: hundreds of samples in 10 s of sim time; the middleware allocates a sample only when it
#: holds one (4 such subscriptions cost the same 3 MiB as with 5000).
DEEP_QUEUE = 60000

_KNOWN_TYPES: dict[str, str] = {e.name: e.type_name for e in (*names.TOPICS, *names.LOCKSTEP_TOPICS)}
_CONTRACT_QOS: dict[str, QoSProfile] = {
    names.JOINT_STATES: LOOP_QOS,
    names.EFFORT_COMMAND: LOOP_QOS,
    names.FORWARD_COMMAND: LOOP_QOS,
    names.CLOCK: CLOCK_QOS,
    names.ITERATION_REPORT: REPORT_QOS,
    names.DIAGNOSTICS: DIAGNOSTICS_QOS,
    names.REFERENCE: REFERENCE_QOS,
}


#: Types of the 1 kHz loop: subscribed best effort (which matches a reliable publisher too).
LOOP_TYPES = frozenset({names.JOINT_STATE_TYPE, names.FLOAT64_ARRAY_TYPE, names.CLOCK_TYPE})


def arm_topics(state_topic: str, command_topic: str, command_stamped: bool) -> list[str]:
    """The default topics with the arm contract's state and command topics (`state.topic`,
    `command.topic`, `command.stamped`) in place of the simulator's."""
    command_type = names.JOINT_STATE_TYPE if command_stamped else names.FLOAT64_ARRAY_TYPE
    swap = {names.JOINT_STATES: f"{state_topic}:{names.JOINT_STATE_TYPE}",
            names.EFFORT_COMMAND: f"{command_topic}:{command_type}"}
    return [swap.get(t, t) for t in DEFAULT_TOPICS]


@dataclass(frozen=True)
class TopicSpec:
    name: str
    type_name: str  # e.g. sensor_msgs/msg/JointState

    @property
    def contract_qos(self) -> QoSProfile:
        """The QoS the contract's publishers offer (reliable/volatile for the status topics)."""
        return _CONTRACT_QOS.get(self.name, LOOP_QOS if self.type_name in LOOP_TYPES else DIAGNOSTICS_QOS)

    def subscription_qos(self, depth: int = DEEP_QUEUE, loop_reliable: bool = False) -> QoSProfile:
        """The contract's reliability and durability with a deep queue; with `loop_reliable` (the
        publishers' `loop.reliable`) the loop topics' reliable and transient-local, to match
        `RECORDED_LOOP_QOS`: DDS then resends what the recorder missed, and replays the history
        to a recorder the publisher matched late."""
        base = RECORDED_LOOP_QOS if loop_reliable and self.type_name in LOOP_TYPES else self.contract_qos
        return QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=max(depth, base.depth),
            reliability=base.reliability,
            durability=base.durability,
        )

    def msg_class(self) -> type:
        return message_class(self.type_name)


def parse_topic(text: str) -> TopicSpec:
    """`NAME` (a contract topic) or `NAME:pkg/msg/Type`."""
    name, sep, type_name = text.partition(":")
    name = name.strip()
    if not name.startswith("/"):
        raise RecorderError(f"topic {text!r}: give an absolute name such as /joint_states")
    if sep:
        type_name = type_name.strip()
        if type_name.count("/") != 2:
            raise RecorderError(f"topic {text!r}: type must look like pkg/msg/Type")
    else:
        if name not in _KNOWN_TYPES:
            raise RecorderError(f"topic {name} is not in the contract; give its type as {name}:pkg/msg/Type")
        type_name = _KNOWN_TYPES[name]
    return TopicSpec(name, type_name)


def parse_topics(items: Iterable[str] | None) -> list[TopicSpec]:
    specs = [parse_topic(t) for t in (items if items else DEFAULT_TOPICS)]
    seen: set[str] = set()
    unique = []
    for spec in specs:
        if spec.name not in seen:
            seen.add(spec.name)
            unique.append(spec)
    return unique


def message_class(type_name: str) -> type:
    """The rclpy message class of `pkg/msg/Type`."""
    pkg, kind, cls = type_name.split("/")
    try:
        return getattr(importlib.import_module(f"{pkg}.{kind}"), cls)
    except (ImportError, AttributeError) as err:
        raise RecorderError(f"no Python message type {type_name} installed: {err}") from err


def _time(duration: object) -> QosTime:
    ns = int(getattr(duration, "nanoseconds", 0))
    sec, nsec = divmod(ns, 1_000_000_000)
    return QosTime(sec, nsec)


def _enum(enum: type, value: object, fallback: object) -> object:
    try:
        return enum(int(value))  # type: ignore[arg-type, call-arg]
    except (TypeError, ValueError):
        return fallback


def qos_to_rosbags(profile: QoSProfile) -> Qos:
    """An rclpy QoSProfile (e.g. a publisher's offered QoS from the graph) as rosbags' Qos."""
    return Qos(
        _enum(QosHistory, profile.history, QosHistory.UNKNOWN),  # type: ignore[arg-type]
        int(profile.depth),
        _enum(QosReliability, profile.reliability, QosReliability.UNKNOWN),  # type: ignore[arg-type]
        _enum(QosDurability, profile.durability, QosDurability.UNKNOWN),  # type: ignore[arg-type]
        _time(profile.deadline),
        _time(profile.lifespan),
        _enum(QosLiveliness, profile.liveliness, QosLiveliness.UNKNOWN),  # type: ignore[arg-type]
        _time(profile.liveliness_lease_duration),
        bool(profile.avoid_ros_namespace_conventions),
    )


def offered_qos(profiles: Sequence[QoSProfile]) -> list[Qos]:
    """Distinct offered profiles, in the order seen (rosbag2 stores one per publisher)."""
    out: list[Qos] = []
    for p in profiles:
        q = qos_to_rosbags(p)
        if q not in out:
            out.append(q)
    return out

"""A motion of your own (`reference.file`): read, resampled, and checked before anything moves.

Two forms, told apart by the file name (`.csv`) or else read as YAML:

- the YAML that `ros2 topic echo --once <topic>` prints for a `trajectory_msgs/msg/JointTrajectory`
  (rosidl_runtime_py's `message_to_yaml`: `header`, `joint_names`, `points` each with `positions`,
  `velocities`, `accelerations`, `effort` (block lists, `[]` when empty) and
  `time_from_start: {sec, nanosec}`), a trailing `---` allowed;
- CSV with the header `t,<joint names>` (s, rad), one point per row.

Joints are matched to `joint_names` by name, in any order. The points become a
`SplineReference` (scipy, C2; given velocities and accelerations honoured), evaluated on the trial
grid by the laws like the cosine reference.

`check_motion` is the one pre-start check `etilc offline`, `etilc launch` and `etilc sweep` share
(through `etilc_ros.config.config_from_sections`): each failure is one `ConfigError` line naming the
joint, the time and the value. The times are checked where the file is read (a spline needs them).
"""

from __future__ import annotations

import csv
import io
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import yaml

from etilc_ros.laws.errors import LawError
from etilc_ros.laws.reference import SplineReference
from etilc_ros.params import SHARED, ConfigError
from etilc_ros.ros_yaml import load_ros_yaml  # rcl's typing of plain scalars (`1e-3` is a number)
from etilc_sim.model import inverse_dynamics
from etilc_sim.urdf import PACKAGE_PREFIX as SHIPPED_PREFIX, resolve_urdf_path

PACKAGE_PREFIX = "package://"
KEY = "reference.file"
NS_PER_S = 1_000_000_000


def resolve_motion_path(value: str, base_dir: str | os.PathLike[str] | None = None) -> str:
    """`reference.file` as an absolute path: package://etilc_sim/... (shipped with etilc) or
    package://<ament package>/... as is (`motion_file` resolves it), a relative path from `base_dir`
    (the directory of the config file that set it; the working directory when None)."""
    if not value or value.startswith(PACKAGE_PREFIX):
        return value
    return os.path.normpath(os.path.join(os.path.abspath(base_dir or os.getcwd()), os.path.expanduser(value)))


def motion_file(value: str) -> Path:
    """The file `reference.file` names (package:// resolved)."""
    if not value.startswith(PACKAGE_PREFIX):
        return Path(value)
    if value.startswith(SHIPPED_PREFIX):
        return resolve_urdf_path(value)  # the same place as the shipped URDFs: etilc_sim's directory
    package, _, rest = value[len(PACKAGE_PREFIX):].partition("/")
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
    except ImportError:  # pragma: no cover - installed with rclpy
        raise ConfigError(f"{SHARED}: {KEY} {value}: cannot resolve package://{package} (no ament index)") from None
    try:
        return Path(get_package_share_directory(package)) / rest
    except PackageNotFoundError:
        raise ConfigError(f"{SHARED}: {KEY} {value}: no package {package!r} on the ament index") from None
    except OSError:  # AMENT_PREFIX_PATH unset: no ament workspace sourced
        raise ConfigError(f"{SHARED}: {KEY} {value}: cannot resolve package://{package} (AMENT_PREFIX_PATH is not set: "
                          f"source the workspace that installs it, or give a file path)") from None


# -- reading ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class _Points:
    """What a file holds, in its own joint order: names, times (K,), positions (K, m), and per point
    velocities and accelerations (m values, or None where the point gives none)."""

    names: list[str]
    times: list[float]
    q: list[list[float]]
    dq: list[list[float] | None]
    ddq: list[list[float] | None]


def _numbers(value: object, what: str, where: str) -> list[float]:
    if not isinstance(value, list) or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
        raise ConfigError(f"{where}: {what} must be a list of numbers, got {value!r}")
    return [float(v) for v in value]


def _read_echo_yaml(text: str, where: str) -> _Points:
    lines = text.rstrip().splitlines()
    while lines and lines[-1].strip() in ("---", "..."):  # ros2 topic echo ends each message with ---
        lines.pop()
    try:
        doc = load_ros_yaml("\n".join(lines))
    except yaml.composer.ComposerError:
        raise ConfigError(f"{where}: holds more than one message; save one with ros2 topic echo --once") from None
    except yaml.YAMLError as err:
        raise ConfigError(f"{where}: not valid YAML ({' '.join(str(err).split())})") from None
    except ConfigError as err:
        raise ConfigError(f"{where}: {err}") from None
    if not isinstance(doc, dict) or "joint_names" not in doc or "points" not in doc:
        raise ConfigError(f"{where}: expected a trajectory_msgs/msg/JointTrajectory (joint_names, points), "
                          f"as ros2 topic echo --once prints it")
    names = doc["joint_names"]
    if not isinstance(names, list) or not names or not all(isinstance(n, str) for n in names):
        raise ConfigError(f"{where}: joint_names must be a list of joint names, got {names!r}")
    points = doc["points"]
    if not isinstance(points, list) or not all(isinstance(p, dict) for p in points):
        raise ConfigError(f"{where}: points must be a list of trajectory_msgs/msg/JointTrajectoryPoint")
    times: list[float] = []
    q: list[list[float]] = []
    dq: list[list[float] | None] = []
    ddq: list[list[float] | None] = []
    m = len(names)
    for i, point in enumerate(points):
        at = f"{where}: point {i}"
        positions = _numbers(point.get("positions"), "positions", at)
        if len(positions) != m:
            raise ConfigError(f"{at}: positions has {len(positions)} values for {m} joint_names")
        q.append(positions)
        for key, out in (("velocities", dq), ("accelerations", ddq)):
            values = _numbers(point.get(key, []), key, at)
            if values and len(values) != m:
                raise ConfigError(f"{at}: {key} has {len(values)} values for {m} joint_names (or none: [])")
            out.append(values or None)
        stamp = point.get("time_from_start")
        if not isinstance(stamp, dict) or not all(isinstance(stamp.get(k), int) and not isinstance(stamp.get(k), bool)
                                                  for k in ("sec", "nanosec")):
            raise ConfigError(f"{at}: time_from_start must be {{sec: <int>, nanosec: <int>}}, got {stamp!r}")
        if not 0 <= stamp["nanosec"] < NS_PER_S:
            raise ConfigError(f"{at}: time_from_start.nanosec must be in [0, 1e9), got {stamp['nanosec']}")
        times.append(stamp["sec"] + stamp["nanosec"] / NS_PER_S)
    return _Points(list(names), times, q, dq, ddq)


def _read_csv(text: str, where: str) -> _Points:
    rows = [row for row in csv.reader(io.StringIO(text)) if row and not row[0].lstrip().startswith("#")]
    if not rows:
        raise ConfigError(f"{where}: empty; expected a header t,<joint names> and one row per point")
    header = [cell.strip() for cell in rows[0]]
    if len(header) < 2 or header[0] != "t":
        raise ConfigError(f"{where}: the header must be t,<joint names>, got {','.join(header)}")
    times: list[float] = []
    q: list[list[float]] = []
    for number, row in enumerate(rows[1:], start=2):
        if len(row) != len(header):
            raise ConfigError(f"{where}: row {number} has {len(row)} values for the {len(header)} columns of the header")
        try:
            values = [float(cell) for cell in row]
        except ValueError:
            raise ConfigError(f"{where}: row {number} is not numbers: {','.join(row)}") from None
        times.append(values[0])
        q.append(values[1:])
    return _Points(header[1:], times, q, [None] * len(q), [None] * len(q))


def read_motion(value: str, joint_names: Sequence[str]) -> SplineReference:
    """The motion `reference.file` names, its joints in the order of `joint_names`; a bad file is
    one `ConfigError` line (a missing or extra joint named, a time that does not increase)."""
    path = motion_file(value)
    where = f"{SHARED}: {KEY} {value}"
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as err:
        raise ConfigError(f"{where}: cannot read it ({err.strerror})") from None
    points = _read_csv(text, where) if path.suffix.lower() == ".csv" else _read_echo_yaml(text, where)
    duplicate = sorted({n for n in points.names if points.names.count(n) > 1})
    if duplicate:
        raise ConfigError(f"{where}: joint {', '.join(duplicate)} given twice")
    extra = [n for n in points.names if n not in joint_names]
    if extra:
        raise ConfigError(f"{where}: joint {', '.join(extra)} not in joint_names {list(joint_names)}")
    missing = [n for n in joint_names if n not in points.names]
    if missing:
        raise ConfigError(f"{where}: no positions for joint {', '.join(missing)} of joint_names")
    check_times(points.times, where)
    order = [points.names.index(n) for n in joint_names]

    def arranged(rows: list[list[float] | None]) -> np.ndarray:
        return np.array([[math.nan] * len(order) if r is None else [r[i] for i in order] for r in rows], dtype=float)

    q = arranged(points.q)  # type: ignore[arg-type]
    for i, row in enumerate(q):
        for name, x in zip(joint_names, row):
            if not math.isfinite(x):
                raise ConfigError(f"{where}: joint {name} at t = {points.times[i]:g} s has position {x:g}, not finite")
    for label, rows in (("velocity", points.dq), ("acceleration", points.ddq)):
        for i, row in enumerate(rows):
            for name, x in zip(points.names, row or ()):
                if not math.isfinite(x):
                    raise ConfigError(f"{where}: joint {name} at t = {points.times[i]:g} s has {label} {x:g}, not finite")
    try:
        return SplineReference(np.array(points.times), q, arranged(points.dq), arranged(points.ddq), source=value)
    except LawError as err:  # pragma: no cover - every input is checked above
        raise ConfigError(f"{where}: {err}") from err


def check_times(times: Sequence[float], where: str) -> None:
    """At least two points; times finite, strictly increasing, the first at 0."""
    if len(times) < 2:
        raise ConfigError(f"{where}: a motion needs at least 2 points, got {len(times)}")
    for i, t in enumerate(times):
        if not math.isfinite(t):
            raise ConfigError(f"{where}: point {i} has time {t:g}, not finite")
        if i and t <= times[i - 1]:
            raise ConfigError(f"{where}: times must increase strictly: point {i} at t = {t:g} s is not after "
                              f"point {i - 1} at {times[i - 1]:g} s")
    if times[0] != 0.0:
        raise ConfigError(f"{where}: the motion must start at t = 0 (q_d(0) is its first point), "
                          f"its first point is at t = {times[0]:g} s")


def check_period(reference: SplineReference, period_s: float) -> None:
    """A trial runs the motion once, start to end: trial.period_s must be its last time."""
    if abs(reference.duration_s - period_s) > 1e-9:
        raise ConfigError(f"{SHARED}: {KEY} {reference.source} ends at t = {reference.duration_s:g} s but "
                          f"trial.period_s is {period_s:g}: set trial.period_s: {reference.duration_s:g} (a trial runs the "
                          f"motion once, from its first point to its last)")


# -- the pre-start check ---------------------------------------------------------------------
def _peak(ratio: np.ndarray) -> tuple[int, int] | None:
    """(sample, joint) of the largest ratio above 1, or None."""
    if ratio.size == 0 or not float(np.max(ratio)) > 1.0:
        return None
    j, i = np.unravel_index(int(np.argmax(ratio)), ratio.shape)
    return int(j), int(i)


def motion_torques(arm: Any, times: np.ndarray, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray) -> np.ndarray:
    """The torque (N m, (len(times), n)) the arm model needs along the motion with its nominal payload:
    the arm's own `inverse_dynamics` (Pinocchio's RNEA for a serial chain), else eq. (1)'s left-hand side
    from its M, C, F and G (`etilc_sim.model.inverse_dynamics`, the two-link arm of (48))."""
    inverse = getattr(arm, "inverse_dynamics", None)
    if inverse is None:
        return np.array([inverse_dynamics(arm, float(t), q[j], dq[j], ddq[j]) for j, t in enumerate(times)])
    return np.array([inverse(float(t), q[j], dq[j], ddq[j]) for j, t in enumerate(times)])


def check_motion(shared: Any, arm: Any) -> None:
    """Refuse a file motion before anything moves (one `ConfigError` line each): positions inside
    `limits.position_rad` or the URDF's limits, the spline's speed inside the URDF's velocity
    limits, and the torque the arm model needs (inverse dynamics, nominal payload) inside
    `limits.effort_margin` x `limits.effort_nm`. On the trial grid and at the file's points.
    A cosine reference is checked where it is built (`config._check_reference_within_limits`)."""
    reference = shared.reference
    if not isinstance(reference, SplineReference):
        return
    where = f"{SHARED}: {KEY} {reference.source}"
    knot_t, _ = reference.knots
    times = np.union1d(shared.grid.times(), knot_t)
    q, dq, ddq = reference.sample(times)
    names = shared.joint_names
    position_limits = shared.position_limits_rad or tuple((lim.lower_rad, lim.upper_rad) for lim in shared.joint_limits)
    source = "limits.position_rad" if shared.position_limits_rad else "the URDF"
    if position_limits:
        low = np.array([p[0] for p in position_limits])
        high = np.array([p[1] for p in position_limits])
        beyond = np.maximum(low - q, q - high)  # > 0 outside
        if float(np.max(beyond)) > 0.0:
            j, i = np.unravel_index(int(np.argmax(beyond)), beyond.shape)
            raise ConfigError(f"{where}: joint {names[i]} at t = {times[j]:.3f} s is at {q[j, i]:.4g} rad, outside its "
                              f"limits [{low[i]:.4g}, {high[i]:.4g}] rad ({source})")
    if shared.joint_limits:
        v_max = np.array([lim.velocity_radps for lim in shared.joint_limits])
        peak = _peak(np.abs(dq) / v_max)
        if peak is not None:
            j, i = peak
            raise ConfigError(f"{where}: joint {names[i]} at t = {times[j]:.3f} s moves at {dq[j, i]:.4g} rad/s, above its "
                              f"velocity limit {v_max[i]:.4g} rad/s (the URDF)")
    tau = motion_torques(arm, times, q, dq, ddq)
    allowed = shared.limits.margin * np.asarray(shared.limits.effort_nm, dtype=float)
    peak = _peak(np.abs(tau) / allowed)
    if peak is not None:
        j, i = peak
        raise ConfigError(f"{where}: joint {names[i]} at t = {times[j]:.3f} s needs {tau[j, i]:.4g} N m (inverse dynamics, "
                          f"nominal payload), beyond limits.effort_margin {shared.limits.margin:g} x limits.effort_nm "
                          f"{shared.limits.effort_nm[i]:g} = {allowed[i]:.4g} N m")

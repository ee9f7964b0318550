"""`etilc report BAG... --out DIR [--config YAML]`: the paper's figures from recorded bags.

Reads each bag with rosbags (AnyReader, message definitions from the bag) and writes PNGs
(matplotlib, Agg) in the style of section VI, plus `summary.md` with the J_k table:

* per bag, at the last completed iteration: joint positions and velocities against the
  reference q_d, dq_d (drawn from the bag's `/etilc/reference`, the motion the trial manager
  published, with the points of a motion from a file marked on q_d; from the config for a bag
  without it); errors q~ = q - q_d against the desired error trajectory q~d of eqs.
  (4)-(6) built from that iteration's first state; z = q~ - q~d; the commanded torques;
* per bag, J_k against k (log y); with several bags (e.g. the laws etilc, ptype, rectified)
  their J_k curves overlaid, like figs. 15, 18 and 21.

Iterations: the samples of an iteration are the states answered by an effort command (the
controller only commands during a trial, and each command carries the stamp of its state), cut
at each /etilc/iteration_report by receive time: the commands received before report k and
after report k-1 belong to iteration k; what follows the last report is the iteration in
progress (incomplete, not plotted). Without reports, command stamps are cut at gaps (> 5 dt)
or resets (a stamp going back); a command received after its report (resent by DDS) goes back
to the iteration its stamp is in. Trial time t = state stamp - the iteration's first stamp.
Per iteration the states and commands missing from the bag are counted twice: from the bag's
content against the controller's `samples`, and the recorder's own count of publications it
never received (`/etilc_recorder/part_stats`); `etilc report` prints both as a table.
J_k in the table is the trial manager's (the report's "J"); "J from bag" recomputes
max over t >= t_eps of sum_i |q~_i(t)| from the recorded states as a check.
"""

from __future__ import annotations

import argparse
import math
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from etilc_msgs_py import names
from etilc_msgs_py.convert import RejectedMessage, trajectory_arrays
from etilc_ros.exit_status import EXIT_ERROR
from etilc_ros.laws.errors import LawError
from etilc_ros.laws.reference_points import ReferencePoints
from etilc_ros.recording.core import PART_STATS_TOPIC

DEFAULT_CONFIG = Path(__file__).resolve().parents[1] / "config" / "paper.yaml"


class ReportError(RuntimeError):
    """A bag that is missing, unreadable, or holds nothing to report on."""


# -- reading ------------------------------------------------------------------------------
@dataclass
class Iteration:
    """One iteration's samples; times are trial times (s) from the first state."""

    k: int
    t: np.ndarray  # (n,) states
    q: np.ndarray  # (n, joints)
    dq: np.ndarray  # (n, joints)
    t_cmd: np.ndarray  # (m,) commands
    tau: np.ndarray  # (m, joints)
    report: dict[str, str] | None = None
    complete: bool = True

    @property
    def missing_states(self) -> int:
        """Commanded stamps without a recorded state (e.g. a recorder that joined late)."""
        if not self.t_cmd.size:
            return 0
        have = set(np.round(self.t * 1e9).astype(np.int64).tolist())
        return sum(1 for t in np.round(self.t_cmd * 1e9).astype(np.int64).tolist() if t not in have)

    @property
    def samples(self) -> int | None:
        """The controller's sample count of the iteration (its report's `samples`), or None."""
        value = (self.report or {}).get("samples", "")
        return int(value) if value.isdigit() else None

    @property
    def command_stamps(self) -> int:
        """Distinct commanded stamps (a state answered twice counts once)."""
        return len(set(np.round(self.t_cmd * 1e9).astype(np.int64).tolist()))

    @property
    def states_missing(self) -> int:
        """States of the iteration not in the bag: commanded stamps without a state, or fewer states
        than the controller's samples, whichever is more."""
        short = self.samples - self.t.size if self.samples is not None else 0
        return max(self.missing_states, short, 0)

    @property
    def commands_missing(self) -> int:
        """Commands of the iteration not in the bag: the controller's samples less the commanded stamps."""
        return max(self.samples - self.command_stamps, 0) if self.samples is not None else 0

    def sample_times(self, grid: object) -> np.ndarray:
        """The trial time the controller gave each state: j dt with j from the stamps by
        `TrialGrid.sample_after` (the stamps themselves when they sit on the grid)."""
        j, last = np.empty(self.t.size), -1
        for i, offset_ns in enumerate(np.round(self.t * 1e9).astype(np.int64).tolist()):
            last = grid.sample_after(offset_ns, last)  # type: ignore[attr-defined]
            j[i] = last
        return j * grid.dt_s  # type: ignore[attr-defined]

    def j_from_states(self, reference: object, t_eps_s: float, grid: object | None = None) -> float:
        t = self.t if grid is None else self.sample_times(grid)
        mask = t >= t_eps_s - 1e-12
        if not np.any(mask):
            return float("nan")
        qd, _, _ = reference.sample(t[mask])  # type: ignore[attr-defined]
        return float(np.max(np.sum(np.abs(self.q[mask] - qd), axis=1)))


@dataclass
class BagData:
    path: Path
    law: str
    iterations: list[Iteration] = field(default_factory=list)
    reports: list[dict[str, str]] = field(default_factory=list)
    label: str = ""
    parts: list[dict[str, str]] = field(default_factory=list)  # the recorder's part stats messages
    reference: ReferencePoints | None = None  # the last /etilc/reference of the bag, with `knots` as published

    def recorder_lost(self, k: int, topic: str) -> int | None:
        """Publications on `topic` the recorder never received in the part of iteration k's report
        (a gap counts in the part of the message that revealed it), or None without part stats."""
        for values in self.parts:
            ks = [x for x in values.get("report_k", "").split(",") if x.strip()]
            if ks and ks[-1] == str(k):
                return int(values.get(f"sequence_gaps.{topic}", "0") or 0)
        return None

    @property
    def complete(self) -> list[Iteration]:
        return [it for it in self.iterations if it.complete]


def _stamp_ns(stamp: object) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)  # type: ignore[attr-defined]


def _ordered(msg_names: Sequence[str], values: np.ndarray, joint_names: Sequence[str]) -> np.ndarray | None:
    """`joint_names`' values by name (the message may list more joints); unnamed: in order."""
    values = np.asarray(values, dtype=float)
    if not len(msg_names):
        return values if len(values) == len(joint_names) else None
    if len(values) != len(msg_names):
        return None
    if list(msg_names) == list(joint_names):
        return values
    try:
        return values[[list(msg_names).index(n) for n in joint_names]]
    except ValueError:
        return None


def _answered_stamps(command_log_ns: Sequence[int], state_log_ns: Sequence[int], state_stamps: Sequence[int]) -> list[int]:
    """For commands without a stamp (Float64MultiArray): the stamp of the state each answered,
    taken as the newest state received before the command (receive times of one recorder)."""
    order = np.argsort(np.asarray(state_log_ns, dtype=np.int64), kind="stable")
    log_sorted = np.asarray(state_log_ns, dtype=np.int64)[order]
    stamps = np.asarray(state_stamps, dtype=np.int64)[order]
    index = np.searchsorted(log_sorted, np.asarray(command_log_ns, dtype=np.int64), side="right") - 1
    return [int(stamps[i]) if i >= 0 else -1 for i in index.tolist()]


def _law_from(reports: list[dict[str, str]], messages: list[str]) -> str | None:
    for values in reports:
        if values.get("law"):
            return values["law"]
    for text in messages:
        m = re.search(r"\b(etilc|ptype|rectified|robust)\b", text)
        if m:
            return m.group(1)
    return None


def read_bag(path: Path, joint_names: Sequence[str], state_topic: str = names.JOINT_STATES,
             command_topic: str = names.EFFORT_COMMAND) -> BagData:
    """States, commands and reports of one bag, cut into iterations. The command topic may hold
    stamped JointStates or unstamped Float64MultiArrays (a ros2_control arm's)."""
    from rosbags.highlevel import AnyReader, AnyReaderError
    from rosbags.rosbag2 import ReaderError

    path = Path(path)
    if not path.exists():
        raise ReportError(f"bag {path} does not exist")
    if not (path / "metadata.yaml").is_file():
        raise ReportError(f"{path} is not a rosbag2 bag (no metadata.yaml)")
    n = len(joint_names)
    states: list[tuple[int, np.ndarray, np.ndarray]] = []
    commands: list[tuple[int, int, np.ndarray]] = []  # (log time, stamp, effort)
    unstamped: list[tuple[int, np.ndarray]] = []  # (log time, effort)
    state_log: list[int] = []
    reports: list[tuple[int, dict[str, str], str]] = []
    statuses: list[str] = []
    parts: list[dict[str, str]] = []
    trajectory = None  # the last /etilc/reference in our joints
    knots = False  # the trial status says its points are a file's (`reference_points: knots`)
    state_names: list[str] = []  # the joints of the first state in the bag (to name a config mismatch)
    try:
        with AnyReader([path]) as reader:
            wanted = [c for c in reader.connections
                      if c.topic in (state_topic, command_topic, names.ITERATION_REPORT, names.TRIAL_STATUS,
                                     PART_STATS_TOPIC, names.REFERENCE)]
            for conn, log_ns, raw in reader.messages(connections=wanted):
                msg = reader.deserialize(raw, conn.msgtype)
                if conn.topic == state_topic:
                    state_names = state_names or list(msg.name)
                    q = _ordered(msg.name, msg.position, joint_names)
                    dq = _ordered(msg.name, msg.velocity, joint_names)
                    if q is not None and dq is not None:
                        states.append((_stamp_ns(msg.header.stamp), q, dq))
                        state_log.append(log_ns)
                elif conn.topic == command_topic:
                    if conn.msgtype == names.FLOAT64_ARRAY_TYPE:
                        tau = _ordered([], msg.data, joint_names)
                        if tau is not None:
                            unstamped.append((log_ns, tau))
                        continue
                    tau = _ordered(msg.name, msg.effort, joint_names)
                    if tau is not None:
                        commands.append((log_ns, _stamp_ns(msg.header.stamp), tau))
                elif conn.topic == names.ITERATION_REPORT:
                    reports.append((log_ns, {kv.key: kv.value for kv in msg.values}, msg.message))
                elif conn.topic == PART_STATS_TOPIC:
                    parts.append({kv.key: kv.value for kv in msg.values})
                elif conn.topic == names.REFERENCE:
                    try:
                        trajectory = trajectory_arrays(msg, joint_names)
                    except RejectedMessage:
                        pass  # another arm's motion: q_d from the config
                else:
                    statuses.append(msg.message)
                    knots = knots or any(kv.key == "reference_points" and kv.value == "knots" for kv in msg.values)
    except (AnyReaderError, ReaderError, OSError, KeyError, ValueError) as err:
        raise ReportError(f"{path} is not a readable rosbag2 bag: {err}") from err
    if not states and state_names:
        raise ReportError(f"{path} holds {state_topic} messages of the joints {', '.join(state_names)}, none with "
                          f"all of the config's joint_names ({', '.join(joint_names)}): pass the run's parameter "
                          f"files with --config")
    if not states:
        raise ReportError(f"{path} holds no {state_topic} messages")
    if unstamped:
        answered = _answered_stamps([c[0] for c in unstamped], state_log, [st[0] for st in states])
        commands += [(log_ns, stamp, tau) for (log_ns, tau), stamp in zip(unstamped, answered) if stamp >= 0]

    reports.sort(key=lambda r: r[0])
    report_values = [r[1] for r in reports]
    law = _law_from(report_values, [r[2] for r in reports] + statuses) or path.name
    data = BagData(path=path, law=law, reports=report_values, parts=parts,
                   reference=_reference(trajectory, knots) if trajectory is not None else None)
    for k, (cmd_group, report, complete) in enumerate(_cut(commands, reports)):
        it = _iteration(k, cmd_group, states, report, complete, n)
        if it is not None:
            data.iterations.append(it)
    if not data.iterations:  # no commands at all: the states alone, cut at gaps
        for k, group in enumerate(_cut_stamps([s[0] for s in states])):
            st = [states[i] for i in group]
            t0 = st[0][0]
            data.iterations.append(Iteration(
                k, np.array([(s[0] - t0) * 1e-9 for s in st]), np.array([s[1] for s in st]),
                np.array([s[2] for s in st]), np.zeros(0), np.zeros((0, n)),
                report_values[k] if k < len(report_values) else None, k < len(report_values) or not report_values,
            ))
    return data


def _reference(trajectory: object, knots: bool) -> ReferencePoints | None:
    """The recorded motion as points q_d is drawn from (None when it has too few points to)."""
    try:
        return ReferencePoints(trajectory.t, trajectory.q, trajectory.dq, trajectory.ddq, knots=knots)  # type: ignore[attr-defined]
    except LawError:
        return None


def _cut_stamps(stamps: Sequence[int]) -> list[list[int]]:
    """Indices of `stamps` cut where a stamp goes back or jumps by more than 5 typical steps."""
    if not stamps:
        return []
    steps = np.diff(np.asarray(stamps, dtype=np.int64))
    positive = steps[steps > 0]
    dt = float(np.median(positive)) if positive.size else 1.0
    groups: list[list[int]] = [[0]]
    for i, step in enumerate(steps, start=1):
        if step <= 0 or step > 5 * dt:
            groups.append([])
        groups[-1].append(i)
    return groups


def _cut(commands: list[tuple[int, int, np.ndarray]], reports: list[tuple[int, dict[str, str], str]]):
    """(commands, report, complete) per iteration; see the module docstring."""
    commands = sorted(commands, key=lambda c: c[0])
    if not reports:
        for group in _cut_stamps([c[1] for c in commands]):
            yield [commands[i] for i in group], None, True
        return
    i = 0
    groups: list[list[tuple[int, int, np.ndarray]]] = []
    for log_ns, _, _ in reports:
        group = []
        while i < len(commands) and commands[i][0] <= log_ns:
            group.append(commands[i])
            i += 1
        groups.append(group)
    groups.append(commands[i:])  # after the last report: the iteration in progress
    # A command received after its iteration's report (DDS resent it late) goes back by its stamp:
    # stamps before the next iteration's sample 0 (or up to the last one before the report) are k's.
    starts = [int(r[1]["stamp0_ns"]) if r[1].get("stamp0_ns", "").isdigit() else None for r in reports]
    for g in range(1, len(groups)):
        if starts[g - 1] is None or not groups[g]:
            continue
        end = starts[g] if g < len(starts) and starts[g] is not None else None
        last = max((c[1] for c in groups[g - 1]), default=-1)
        late = [c for c in groups[g] if c[1] >= starts[g - 1] and (c[1] < end if end is not None else c[1] <= last)]
        if late:
            groups[g - 1] = sorted(groups[g - 1] + late, key=lambda c: c[0])
            groups[g] = [c for c in groups[g] if not any(c is x for x in late)]
    for group, (_, values, _) in zip(groups, reports):
        yield group, values, True
    if groups[-1]:
        yield groups[-1], None, False


def _iteration(k: int, cmds: list[tuple[int, int, np.ndarray]], states: list[tuple[int, np.ndarray, np.ndarray]],
               report: dict[str, str] | None, complete: bool, n: int) -> Iteration | None:
    start = None
    if report is not None and report.get("stamp0_ns", "").isdigit():
        start = int(report["stamp0_ns"])  # sample 0: what came before it was homing, or idle
        cmds = [c for c in cmds if c[1] >= start]
    if not cmds:
        return None
    stamps = sorted(c[1] for c in cmds)
    first, last = (stamps[0] if start is None else start), stamps[-1]
    by_stamp: dict[int, tuple[int, np.ndarray, np.ndarray]] = {}
    for s in states:
        if first <= s[0] <= last:
            by_stamp.setdefault(s[0], s)  # held states are republished: keep one per stamp
    st = [by_stamp[s] for s in sorted(by_stamp)]
    if not st:
        return None
    t0 = first  # the first command answers the state at t = 0, recorded or not
    cmds = sorted(cmds, key=lambda c: c[1])
    if report is not None and "k" in report:
        try:
            k = int(report["k"])
        except ValueError:
            pass
    return Iteration(
        k=k,
        t=np.array([(s[0] - t0) * 1e-9 for s in st]),
        q=np.array([s[1] for s in st]).reshape(-1, n),
        dq=np.array([s[2] for s in st]).reshape(-1, n),
        t_cmd=np.array([(c[1] - t0) * 1e-9 for c in cmds]),
        tau=np.array([c[2] for c in cmds]).reshape(-1, n),
        report=report,
        complete=complete,
    )


# -- figures ------------------------------------------------------------------------------
def _figure(rows: int = 1):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7.0, 2.4 * rows + 0.6), dpi=110)
    FigureCanvasAgg(fig)
    axes = [fig.add_subplot(rows, 1, r + 1) for r in range(rows)]
    return fig, axes


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, format="png")
    return path


def _joint_plot(path: Path, title: str, t: np.ndarray, series: list[tuple[np.ndarray, str, str]],
                ylabel: str, joint_names: Sequence[str], t_eps_s: float | None = None,
                marks: tuple[np.ndarray, np.ndarray, str] | None = None) -> Path:
    """One panel per joint, tiled in two columns past three joints; each series is
    (values (n, joints), label, style); `marks`: points (times (K,), values (K, joints), label)
    drawn as markers (a motion's knots)."""
    fig, axes = _tiles(len(joint_names))
    for j, ax in enumerate(axes):
        for values, label, style in series:
            tt = t if values.shape[0] == t.shape[0] else np.arange(values.shape[0])
            ax.plot(tt, values[:, j], style, label=label, linewidth=1.2)
        if marks is not None:
            ax.plot(marks[0], marks[1][:, j], "o", label=marks[2], markersize=5, markerfacecolor="none")
        if t_eps_s is not None:
            ax.axvline(t_eps_s, color="0.6", linewidth=0.8, linestyle=":")
        ax.set_ylabel(f"{ylabel} {joint_names[j]}")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    for ax in axes[-2 if len(axes) > 3 else -1:]:
        ax.set_xlabel("t (s)")
    fig.suptitle(title)
    return _save(fig, path)


def _tiles(n: int):
    """A figure with one panel per joint: one column up to three joints, else two."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    cols = 1 if n <= 3 else 2
    rows = math.ceil(n / cols)
    fig = Figure(figsize=(7.0 * cols, 2.4 * rows + 0.6), dpi=110)
    FigureCanvasAgg(fig)
    return fig, [fig.add_subplot(rows, cols, i + 1) for i in range(n)]


def _j_plot(path: Path, title: str, curves: list[tuple[list[int], list[float], str]]) -> Path:
    fig, (ax,) = _figure(1)
    styles = ["o-", "s--", "^-.", "d:", "v-"]
    for i, (ks, js, label) in enumerate(curves):
        pts = [(k, j) for k, j in zip(ks, js) if math.isfinite(j) and j > 0]
        if pts:
            ax.semilogy([p[0] for p in pts], [p[1] for p in pts], styles[i % len(styles)], label=label,
                        markersize=4, linewidth=1.2)
    from matplotlib.ticker import MaxNLocator

    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("iteration k")
    ax.set_ylabel("J_k (rad)")
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.3)
    if curves:
        ax.legend(loc="best", fontsize=8)
    return _save(fig, path)


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("_") or "bag"


def _float(values: dict[str, str] | None, key: str) -> float:
    try:
        return float(values[key]) if values is not None else float("nan")
    except (KeyError, ValueError):
        return float("nan")


def _j_series(data: BagData, reference: object, t_eps_s: float) -> tuple[list[int], list[float]]:
    """J_k per completed iteration: the report's, else recomputed from the states."""
    ks, js = [], []
    for it in data.complete:
        j = _float(it.report, "J")
        ks.append(it.k)
        js.append(j if math.isfinite(j) else it.j_from_states(reference, t_eps_s))
    if not ks and data.reports:  # reports without samples (topics not recorded)
        for i, values in enumerate(data.reports):
            ks.append(int(_float(values, "k")) if math.isfinite(_float(values, "k")) else i)
            js.append(_float(values, "J"))
    return ks, js


def plot_bag(data: BagData, out_dir: Path, config: object) -> list[Path]:
    """The per-bag figures; returns the files written."""
    from etilc_ros.laws import desired_error_trajectory

    shared = config.shared  # type: ignore[attr-defined]
    joints = list(shared.joint_names)
    ref = data.reference if data.reference is not None else shared.reference
    t_eps = shared.t_eps_s
    prefix = _slug(data.label)
    files: list[Path] = []
    done = data.complete
    if done:
        it = done[-1]
        qd, dqd, _ = ref.sample(it.t)
        e = it.q - qd
        de = it.dq - dqd
        desired = desired_error_trajectory(e[0], de[0], t_eps)
        ed = np.array([desired.evaluate(float(t))[0] for t in it.t])
        tag = f"{data.label}, iteration {it.k}"
        knots = data.reference if data.reference is not None and data.reference.knots else None
        marks = None if knots is None else (knots.t, knots.q, "the motion's points")
        files.append(_joint_plot(out_dir / f"{prefix}_positions.png", f"joint positions ({tag})", it.t,
                                 [(it.q, "q", "-"), (qd, "q_d", "--")], "q (rad)", joints, marks=marks))
        files.append(_joint_plot(out_dir / f"{prefix}_velocities.png", f"joint velocities ({tag})", it.t,
                                 [(it.dq, "dq", "-"), (dqd, "dq_d", "--")], "dq (rad/s)", joints))
        files.append(_joint_plot(out_dir / f"{prefix}_errors.png", f"tracking errors ({tag})", it.t,
                                 [(e, "q~ = q - q_d", "-"), (ed, "desired q~d", "--")], "q~ (rad)", joints, t_eps))
        files.append(_joint_plot(out_dir / f"{prefix}_z.png", f"z = q~ - q~d ({tag})", it.t,
                                 [(e - ed, "z", "-")], "z (rad)", joints, t_eps))
        if it.tau.shape[0]:
            files.append(_joint_plot(out_dir / f"{prefix}_torques.png", f"commanded torques ({tag})", it.t_cmd,
                                     [(it.tau, "tau", "-")], "tau (N m)", joints))
    ks, js = _j_series(data, ref, t_eps)
    if ks:
        files.append(_j_plot(out_dir / f"{prefix}_J.png", f"J_k ({data.label})", [(ks, js, data.label)]))
    return files


# -- summary ------------------------------------------------------------------------------
def missing_table(data: BagData, state_topic: str = names.JOINT_STATES,
                  command_topic: str = names.EFFORT_COMMAND) -> list[str]:
    """Per completed iteration: samples, the states and commands in the bag and missing from it
    (from the bag's content against the controller's `samples`), and what the recorder counted as
    never received (its part stats: states / commands / clock; `-` in a bag without them)."""
    lines = [f"{'k':>5} {'samples':>8} {'states':>7} {'commands':>9} {'states missing':>15} "
             f"{'commands missing':>17}  recorder lost (states/commands/clock)"]
    for it in data.complete:
        lost = [data.recorder_lost(it.k, t) for t in (state_topic, command_topic, names.CLOCK)]
        lost_text = "-" if lost[0] is None else "/".join(str(n) for n in lost)
        samples = "-" if it.samples is None else str(it.samples)
        lines.append(f"{it.k:>5} {samples:>8} {it.t.size:>7} {it.command_stamps:>9} {it.states_missing:>15} "
                     f"{it.commands_missing:>17}  {lost_text}")
    return lines


def _ms(values: dict[str, str] | None, key: str) -> str:
    v = _float(values, key)
    return f"{v * 1e3:.3f}" if math.isfinite(v) else "-"


def _cell(values: dict[str, str] | None, key: str) -> str:
    if values is None or values.get(key, "") == "":
        return "-"
    return values[key]


def _bag_reference(data: BagData, shared: object) -> object:
    """The reference of a bag: its `/etilc/reference`, else the config's."""
    return data.reference if data.reference is not None else shared.reference  # type: ignore[attr-defined]


def _reference_line(reference: ReferencePoints | None) -> str:
    if reference is None:
        return f"q_d: from the config (the bag has no {names.REFERENCE} in these joints)."
    what = "points of the motion's file (marked on q_d)" if reference.knots else "samples of the reference"
    return (f"q_d: from the bag's {names.REFERENCE}, {reference.t.size} {what} over "
            f"[{reference.t[0]:g}, {reference.t[-1]:g}] s.")


def _summary(datas: list[BagData], figures: dict[str, list[Path]], compare: Path | None, config: object,
             out_dir: Path) -> str:
    shared = config.shared  # type: ignore[attr-defined]
    lines = ["# etilc report", ""]
    lines.append(f"Config: {', '.join(config.sources) or 'defaults'}; "  # type: ignore[attr-defined]
                 f"t_eps = {shared.t_eps_s:g} s; J_k = max over t in [t_eps, T] of sum_i |q~_i(t)|.")
    lines.append("")
    for data in datas:
        done = data.complete
        partial = len(data.iterations) - len(done)
        reference = _bag_reference(data, shared)
        lines += [f"## {data.label}", "",
                  f"Bag: `{data.path}`; law: {data.law}; completed iterations: {len(done)}"
                  + (f" (+{partial} in progress, not plotted)" if partial else "")
                  + f"; iteration reports: {len(data.reports)}.", "", _reference_line(data.reference), ""]
        lines.append("| k | J_k (rad) | J_k from bag (rad) | max abs tau (N m) | ticks | late | "
                     "latency p50 (ms) | latency p99 (ms) | latency max (ms) | states / commands in bag |")
        lines.append("|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
        rows = 0
        notes: list[str] = []
        for it in done:
            r = it.report
            j_bag = it.j_from_states(reference, shared.t_eps_s, shared.grid)
            lines.append(f"| {it.k} | {_cell(r, 'J')} | {j_bag:.6g} | {_cell(r, 'max_abs_tau')} | {_cell(r, 'ticks')} "
                         f"| {_cell(r, 'late')} | {_ms(r, 'latency_p50_s')} | {_ms(r, 'latency_p99_s')} "
                         f"| {_ms(r, 'latency_max_s')} | {it.t.size} / {it.t_cmd.size} |")
            rows += 1
            if it.states_missing or it.commands_missing:
                notes.append(f"iteration {it.k}: {it.states_missing} states and {it.commands_missing} commands are "
                             "not in the bag (the recorder missed them); its J_k from bag and q~(0) are approximate.")
        if not rows:
            for i, r in enumerate(data.reports):
                lines.append(f"| {_cell(r, 'k') if r.get('k') else i} | {_cell(r, 'J')} | - | {_cell(r, 'max_abs_tau')} "
                             f"| {_cell(r, 'ticks')} | {_cell(r, 'late')} | {_ms(r, 'latency_p50_s')} "
                             f"| {_ms(r, 'latency_p99_s')} | {_ms(r, 'latency_max_s')} | - |")
        lines.append("")
        if notes:
            lines += [f"Note: {n}" for n in notes] + [""]
        if done:
            arm = config.shared.arm  # type: ignore[attr-defined]
            lines += ["Missing from the bag, per iteration:", "", "```",
                      *missing_table(data, arm.state_topic, arm.command_topic), "```", ""]
        if figures.get(data.label):
            lines.append("Figures: " + ", ".join(f"[{p.name}]({p.name})" for p in figures[data.label]))
            lines.append("")
    if compare is not None:
        lines += ["## Comparison", "", f"![J_k of every bag]({compare.name})", ""]
        series = {d.label: dict(zip(*_j_series(d, _bag_reference(d, shared), shared.t_eps_s))) for d in datas}
        ks = sorted({k for s in series.values() for k in s})
        lines.append("| k | " + " | ".join(series) + " |")
        lines.append("|---:|" + "---:|" * len(series))
        for k in ks:
            cells = [f"{s[k]:.6g}" if k in s else "-" for s in series.values()]
            lines.append(f"| {k} | " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)


def write_report(bags: Sequence[Path], out_dir: Path, config: object | None = None,
                 config_paths: Sequence[str | Path] | None = None, say: Callable[[str], None] | None = None) -> Path:
    """Read `bags`, write the figures and `summary.md` into `out_dir`; returns the summary's path.

    `config` is an `ExperimentConfig` (reference, t_eps, joint names); else it is loaded from
    `config_paths` (default config/paper.yaml). `say` gets each bag's table of missing states and
    commands per iteration (`missing_table`), line by line. Raises `ReportError` on a missing or invalid
    bag, `etilc_ros.params.ConfigError` on a bad config.
    """
    if not bags:
        raise ReportError("no bag given")
    if config is None:
        from etilc_ros.config import load_config

        config = load_config([str(p) for p in (config_paths or [DEFAULT_CONFIG])])
    joints = list(config.shared.joint_names)  # type: ignore[attr-defined]
    arm = config.shared.arm  # type: ignore[attr-defined]
    datas = [read_bag(Path(b), joints, arm.state_topic, arm.command_topic) for b in bags]
    seen: dict[str, int] = {}
    for d in datas:
        seen[d.law] = seen.get(d.law, 0) + 1
    for d in datas:
        d.label = d.law if seen[d.law] == 1 else f"{d.law} ({d.path.name})"
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    figures = {d.label: plot_bag(d, out_dir, config) for d in datas}
    compare = None
    if len(datas) > 1:
        t_eps = config.shared.t_eps_s  # type: ignore[attr-defined]
        curves = [(*_j_series(d, _bag_reference(d, config.shared), t_eps), d.label) for d in datas]
        compare = _j_plot(out_dir / "J_compare.png", "J_k of " + ", ".join(d.label for d in datas), curves)
    summary = out_dir / "summary.md"
    summary.write_text(_summary(datas, figures, compare, config, out_dir), encoding="utf-8")
    for d in datas:
        if say is not None and d.complete:
            say(f"{d.label}: states and commands missing from {d.path}, per iteration")
            for line in missing_table(d, arm.state_topic, arm.command_topic):
                say(line)
    return summary


# -- command line -------------------------------------------------------------------------
def cmd_report(args: argparse.Namespace) -> int:
    try:
        path = write_report([Path(b) for b in args.bags], Path(args.out), config_paths=args.config, say=print)
    except ReportError as err:
        print(f"ERROR: {err}", file=sys.stderr)
        return EXIT_ERROR
    print(f"summary: {path}")
    return 0


if __name__ == "__main__":  # `python -m etilc_ros.report BAG... --out DIR` is `etilc report BAG... --out DIR`
    from etilc_ros.cli import main

    sys.exit(main(["report", *sys.argv[1:]]))

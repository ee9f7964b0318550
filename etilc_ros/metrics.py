"""Per-iteration figures computed from what the controller sees: J_k and max |tau|, and what
the convergence proof tracks.

J_k = max over t in [t_eps, T] of sum_i |q~_i(t)| (section VI, after fig. 15).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np

from etilc_ros.laws.base import LearningLaw
from etilc_ros.laws.reference import Reference
from etilc_sim.model import Vector


@dataclass
class IterationMetrics:
    """Accumulates J_k and max |tau| sample by sample; `reset()` at each iteration start."""

    reference: Reference
    t_eps_s: float
    j_k: float = 0.0
    max_abs_tau: float = 0.0
    samples: int = 0

    def reset(self) -> None:
        self.j_k = 0.0
        self.max_abs_tau = 0.0
        self.samples = 0

    def observe(self, t: float, q: Vector | list[float], tau: Vector | list[float]) -> None:
        """Record one sample: its tracking error (counted from t_eps on) and its torque.

        On floats (a handful of joints costs less than the numpy calls around them): q_d(t) is
        `reference.position_values(t)`, the same numbers as `reference.position(t)`."""
        self.samples += 1
        if t >= self.t_eps_s - 1e-12:
            qs = q.tolist() if isinstance(q, np.ndarray) else q
            err = sum([abs(x - y) for x, y in zip(qs, self.reference.position_values(t))])
            if err > self.j_k or err != err:  # a NaN is kept: no later sample hides it
                self.j_k = err
        for value in tau.tolist() if isinstance(tau, np.ndarray) else tau:
            peak = abs(value)
            if peak > self.max_abs_tau or peak != peak:
                self.max_abs_tau = peak

    @property
    def finite(self) -> bool:
        return math.isfinite(self.j_k) and math.isfinite(self.max_abs_tau)


def percentile_or_nan(values: object, q: float) -> float:
    """The q-th percentile of `values`, NaN when there are none."""
    data = np.asarray(values, dtype=float)
    return float(np.percentile(data, q)) if data.size else float("nan")


@dataclass(frozen=True)
class ProofFigures:
    """What the proof of Theorem 1 tracks, for one iteration k:

    - `s_sq_integral`: the integral of s_k^T s_k over [0, T] (rad^2/s), the quantity that (41)
      sends to zero; summed over the held samples, `sum_{j<N} s(t_j)^T s(t_j) dt`;
    - `theta_norm`, `eta_norm`: `max_t |theta_k(t)|` and `max_t |eta_k(t)|` (Euclidean norm on
      the sample grid), which the proof shows bounded (section V, part C).

    None where the law has no such signal (ptype, pdtype, qfiltered have no s, theta, eta;
    rectified has s_r and its lumped theta, no eta).
    """

    s_sq_integral: float | None = None
    theta_norm: float | None = None
    eta_norm: float | None = None

    def as_dict(self) -> dict[str, float | None]:
        return {"s_sq_integral": self.s_sq_integral, "theta_norm": self.theta_norm, "eta_norm": self.eta_norm}


def sup_norm(signal: np.ndarray) -> np.ndarray:
    """`max_j |x(t_j)|` (Euclidean norm) of a signal on the grid: `(n_samples, dim)` gives a 0-d
    array, `(n_samples, B, dim)` (a batch of trials) one norm per trial, `(B,)`; NaN is kept.
    (sqrt is monotone, so it is taken last.)"""
    return np.sqrt(np.max(np.sum(signal * signal, axis=-1), axis=0))


def proof_figures(law: LearningLaw) -> ProofFigures:
    """The figures of the iteration the law last completed (call after `end_iteration`)."""
    signals = law.memory.signals
    theta, eta = signals.get("theta"), signals.get("eta")
    return ProofFigures(
        s_sq_integral=law.s_sq_integral,
        theta_norm=None if theta is None else float(sup_norm(theta)),
        eta_norm=None if eta is None else float(sup_norm(eta)),
    )


class LoopStatistics:
    """What the simulator (or a driver, or `bench/pingpong.py`) measures of one trial's 1 kHz loop.

    Every count is of the trial's samples, so `late <= ticks` and `watchdog <= ticks` hold by
    construction (`step` is the only way to count one):

    - `ticks`: samples of the trial's time axis the arm went through (one per `dt`);
    - `late`: of those, samples whose command did not come within one sample of its state's
      stamp (the controller's notion of late, seen from the arm), the samples held at the start
      included; `held`: of those, the steps that had no command answering the state before them
      at all (the previous command, or zero effort, was used instead); `held <= late`;
    - `watchdog`: of those, samples integrated with zero effort because no command came for
      `watchdog_timeout_s`;
    - `answered`: states of the trial that got a command answering them, on time or not; the
      latency of each (wall time from publishing the state to receiving that first answer, late
      answers included) is in `latencies_s`, so the percentiles are not censored at one period;
    - `unanswered`: states of the trial that got no answer by its end (counted apart: they have
      no latency);
    - `stale`: commands that arrived after a newer state was published (late answers, counted
      as commands; each is also in `answered` if it was the first answer to its state);
      `stale_behind_max`: the most samples such a command's state was behind the newest one
      (after a stall, a loop that answers the newest state is at most one behind; one that
      works off a backlog is as far behind as the backlog is long).
    """

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self.ticks = self.late = self.stale = self.watchdog = 0
        self.stale_behind_max = 0
        self.held = 0
        self.late_samples: list[int] = []  # the sample index of each late one (where in the iteration)
        self.answered = self.unanswered = 0
        self.latencies_s: list[float] = []

    def step(self, on_time: bool, watchdog: bool = False, applied: bool = False) -> None:
        """One sample of the trial: answered on time, or not (late); a late one whose command was
        still `applied` (it came after its deadline, before the step) is not `held`; with zero
        effort or not."""
        if not on_time:
            self.late += 1
            self.late_samples.append(self.ticks)
            if not applied:
                self.held += 1
        self.ticks += 1
        if watchdog:
            self.watchdog += 1

    def stale_answer(self, behind: int) -> None:
        """A command arrived for a state `behind` samples older than the newest one published."""
        self.stale += 1
        if behind > self.stale_behind_max:
            self.stale_behind_max = behind

    def answer(self, latency_s: float) -> None:
        """The first command answering a state of the trial arrived `latency_s` after the state left."""
        self.answered += 1
        self.latencies_s.append(latency_s)

    def as_dict(self) -> dict[str, float | int]:
        lat = np.asarray(self.latencies_s, dtype=float)
        p50, p99, peak = (float(np.percentile(lat, 50)), float(np.percentile(lat, 99)), float(lat.max())) if lat.size else (
            float("nan"), float("nan"), float("nan"))
        return {
            "ticks": self.ticks,
            "late": self.late,
            "stale": self.stale,
            "held": self.held,
            "stale_behind_max": self.stale_behind_max,
            "watchdog": self.watchdog,
            "answered": self.answered,
            "unanswered": self.unanswered,
            "latency_p50_s": p50,
            "latency_p99_s": p99,
            "latency_max_s": peak,
        }


class PublishedStates:
    """The states an arm published, by stamp: when each left, and the latency of its first answer.

    A ring of `capacity` slots indexed by `stamp // period_ns` (stamps on a grid of one period
    take consecutive slots); a republished state (the same stamp) keeps one slot and counts from
    its last publication. Python lists: a slot costs less than a numpy element per sample.
    """

    def __init__(self, capacity: int, period_ns: int) -> None:
        self.capacity = capacity
        self.period_ns = period_ns
        self._stamp = [-1] * capacity
        self._sent = [0.0] * capacity
        self._latency = [-1.0] * capacity  # < 0: not answered yet
        self.last_sent_s = 0.0

    def published(self, stamp_ns: int, now_s: float) -> None:
        slot = (stamp_ns // self.period_ns) % self.capacity
        if self._stamp[slot] != stamp_ns:
            self._stamp[slot] = stamp_ns
            self._latency[slot] = -1.0
        if self._latency[slot] < 0.0:
            self._sent[slot] = now_s
        self.last_sent_s = now_s

    def answered(self, stamp_ns: int, now_s: float) -> bool:
        """Note an answer to the state stamped `stamp_ns` (the first one sets its latency); False
        when no such state was published (or it is older than the ring)."""
        slot = (stamp_ns // self.period_ns) % self.capacity
        if self._stamp[slot] != stamp_ns:
            return False
        if self._latency[slot] < 0.0:
            self._latency[slot] = now_s - self._sent[slot]
        return True

    def latency_of(self, stamp_ns: int) -> float | None:
        """The latency of the first answer to the state stamped `stamp_ns`; None if none came (or
        no such state is remembered)."""
        slot = (stamp_ns // self.period_ns) % self.capacity
        if self._stamp[slot] != stamp_ns or self._latency[slot] < 0.0:
            return None
        return self._latency[slot]

    def collect(self, stats: LoopStatistics, first_stamp_ns: int, count: int) -> None:
        """Add the states `first_stamp_ns + j period_ns`, j < count, to `stats`: each published one
        is answered (with its latency) or unanswered; one never published (a stall integrated
        several steps at once) is neither."""
        stamps, latencies, capacity, period = self._stamp, self._latency, self.capacity, self.period_ns
        for j in range(count):
            stamp = first_stamp_ns + j * period
            slot = (stamp // period) % capacity
            if stamps[slot] != stamp:
                continue
            latency = latencies[slot]
            if latency >= 0.0:
                stats.answer(latency)
            else:
                stats.unanswered += 1


PHASE_BIN_S = 0.01  # where in the iteration something happened: 10 ms bins of trial time


def phase_bin_count(period_s: float, bin_s: float = PHASE_BIN_S) -> int:
    """How many bins of `bin_s` cover [0, T] (the last holds sample N)."""
    return int(math.floor(period_s / bin_s + 1e-9)) + 1


def count_by_phase(samples: list[int], dt_s: float, bin_s: float = PHASE_BIN_S) -> dict[int, int]:
    """How many of `samples` (sample indices, a sample counted once per listing) fall in each bin
    of `bin_s` trial time; bins without any are left out."""
    counts: dict[int, int] = {}
    for j in samples:
        b = int(math.floor(j * dt_s / bin_s + 1e-9))
        counts[b] = counts.get(b, 0) + 1
    return counts


def max_by_phase(samples: list[int], values: list[float], dt_s: float, n_bins: int,
                 bin_s: float = PHASE_BIN_S) -> list[float]:
    """The largest of `values` (one per sample of `samples`) in each of `n_bins` bins; 0 where
    a bin has none."""
    out = [0.0] * n_bins
    for j, value in zip(samples, values):
        b = min(int(math.floor(j * dt_s / bin_s + 1e-9)), n_bins - 1)
        if value > out[b]:
            out[b] = value
    return out


def encode_counts(counts: dict[int, int]) -> str:
    """`{3: 2, 40: 1}` as `"3:2,40:1"` (a diagnostic value; '' for none)."""
    return ",".join(f"{b}:{c}" for b, c in sorted(counts.items()))


def decode_counts(text: str) -> dict[int, int]:
    """The inverse of `encode_counts`."""
    out: dict[int, int] = {}
    for item in text.split(","):
        if item.strip():
            b, c = item.split(":")
            out[int(b)] = int(c)
    return out


def encode_micros(values: list[float]) -> str:
    """Seconds as whole microseconds, comma separated (a diagnostic value)."""
    return ",".join(str(int(round(v * 1e6))) for v in values)


def decode_micros(text: str) -> list[float]:
    """The inverse of `encode_micros`, in seconds."""
    return [int(v) * 1e-6 for v in text.split(",") if v.strip()]


def resident_memory_kb() -> int:
    """This process's resident memory (KiB), from /proc/self/statm (0 where there is none)."""
    try:
        with open("/proc/self/statm", encoding="ascii") as handle:
            pages = int(handle.read().split()[1])
    except (OSError, ValueError, IndexError):
        return 0
    return pages * os.sysconf("SC_PAGE_SIZE") // 1024

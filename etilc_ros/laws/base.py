"""What every learning law shares: the sample grid, the lifecycle and the iteration memory.

Lifecycle, as a ros2_control controller: construct (configure: constants and memory are
allocated), `start_iteration(q0, dq0)` (activate for iteration k), `update(t, dt, q, dq)` once
per sample, `end_iteration()` (commit what was learned as the memory of iteration k).
Per-sample work allocates only small vectors and never blocks.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from functools import cached_property
from typing import ClassVar

import numpy as np

from etilc_ros.laws.errors import LawError
from etilc_ros.laws.memory import IterationMemory
from etilc_ros.laws.reference import Reference
from etilc_ros.params import table_default
from etilc_sim.model import Vector
from etilc_sim import lapack


@dataclass(frozen=True)
class TrialGrid:
    """Samples `t_j = j dt`, `j = 0..n_ticks`, over the trial `[0, T]`."""

    period_s: float = table_default("trial.period_s")
    dt_s: float = table_default("trial.dt_s")

    def __post_init__(self) -> None:
        if not (self.period_s > 0.0 and self.dt_s > 0.0):
            raise LawError(f"period_s and dt_s must be > 0, got {self.period_s}, {self.dt_s}")
        ratio = self.period_s / self.dt_s
        if abs(ratio - round(ratio)) > 1e-6 * ratio:
            raise LawError(f"trial.period_s={self.period_s} is not a whole number of dt_s={self.dt_s}")

    @cached_property
    def n_ticks(self) -> int:
        """Control periods in one trial (the plant is integrated over each)."""
        return int(round(self.period_s / self.dt_s))

    @property
    def n_samples(self) -> int:
        """Sample instants in one trial, both ends included."""
        return self.n_ticks + 1

    def times(self) -> Vector:
        return np.arange(self.n_samples) * self.dt_s

    def index(self, t: float) -> int:
        """The sample index of trial time t (s), tolerant to half a sample of jitter."""
        j = int(math.floor(t / self.dt_s + 0.5))
        if not 0 <= j <= self.n_ticks:
            raise LawError(f"trial time {t:.6f} s is outside [0, {self.period_s}] s")
        return j


    def sample_after(self, offset_ns: int, last_j: int) -> int:
        """The sample a state `offset_ns` after sample 0 takes, when the last one taken was
        `last_j`: the nearest j dt, never one already taken, and the first state at or after T
        takes sample N (so jitter never shifts the grid and a missing state leaves a gap)."""
        nearest = int(math.floor(offset_ns / (self.dt_s * 1e9) + 0.5))
        return min(max(nearest, last_j + 1), self.n_ticks)


def saturate(x: Vector, bound: float) -> Vector:
    """sat of eq. (16): `sign(x) min(|x|, bound)`, elementwise (NaN stays NaN)."""
    return np.minimum(np.maximum(x, -bound), bound)


class LearningLaw(ABC):
    """Base of the four laws; subclasses define the memory signals and the per-sample law."""

    name: ClassVar[str]
    #: True when the law has the error `s` of (7) (or its analogue), whose integral (41) it reports.
    tracks_s: ClassVar[bool] = False

    def __init__(self, *, reference: Reference, grid: TrialGrid, n_joints: int) -> None:
        if reference.n_joints != n_joints:
            raise LawError(f"reference has {reference.n_joints} joints, the model {n_joints}")
        self.reference = reference
        self.grid = grid
        self.n_joints = n_joints
        if n_joints > 2:  # the sampled error solves by LAPACK (etilc_ros.laws.sampling): import it now,
            lapack.dposv()  # not at the loop's first sample (scipy.linalg takes 0.3 s: a stall there)
        # q_d, dq_d, ddq_d at every sample t_j, once: the loop looks them up instead of evaluating
        self._reference_on_grid = reference.sample(grid.times())
        self.memory = IterationMemory(
            law=self.name,
            n_samples=grid.n_samples,
            signals={k: np.zeros(shape) for k, shape in self.memory_shapes().items()},
        )
        self._current: dict[str, np.ndarray] = {}
        self._prepared = False  # prepare_iteration() ran for the next iteration
        self._active = False
        self._last_j = -1
        self._s_sq_integral = 0.0

    # -- what a law defines ----------------------------------------------------------------
    @abstractmethod
    def signal_sizes(self) -> dict[str, int]:
        """Name and width of each signal learned per sample."""

    def _prepare(self) -> None:  # noqa: B027 - a hook: most laws prepare nothing of their own
        """What iteration k needs that does not depend on its initial state (on the whole grid,
        from the memory); `_begin` does the rest at sample 0."""

    @abstractmethod
    def _begin(self, q0: Vector, dq0: Vector) -> None:
        """Prepare iteration k from its measured initial state."""

    @abstractmethod
    def _step(self, j: int, t: float, dt: float, q: Vector, dq: Vector, skipped: int) -> Vector:
        """The law at sample j; `skipped` counts samples missed since the last call."""

    # -- lifecycle -------------------------------------------------------------------------
    def memory_shapes(self) -> dict[str, tuple[int, int]]:
        return {k: (self.grid.n_samples, n) for k, n in self.signal_sizes().items()}

    @property
    def iteration(self) -> int:
        """Index k of the iteration running (or next to run)."""
        return self.memory.iteration

    @property
    def active(self) -> bool:
        return self._active

    def prepare_iteration(self) -> None:
        """Do now what iteration k needs before its first sample and that does not depend on its
        initial state (copies of the memory, arrays on the whole grid): a node calls it when it
        is armed, so that sample 0 costs about what any sample costs. `start_iteration` calls it
        when nobody did; the numbers are the same either way."""
        if self._active:
            raise LawError("prepare_iteration() called during an iteration")
        # A sample the loop misses keeps what the last iteration learned there.
        self._current = {k: v.copy() for k, v in self.memory.signals.items()}
        self._prepare()
        self._prepared = True

    def start_iteration(self, q0: Vector, dq0: Vector) -> None:
        """Begin iteration k at the measured initial state `(q_k(0), dq_k(0))`."""
        q0 = np.asarray(q0, dtype=float)
        dq0 = np.asarray(dq0, dtype=float)
        if q0.shape != (self.n_joints,) or dq0.shape != (self.n_joints,):
            raise LawError(f"initial state must have {self.n_joints} joints, got {q0.shape}, {dq0.shape}")
        if not (np.all(np.isfinite(q0)) and np.all(np.isfinite(dq0))):
            raise LawError("initial state is not finite")
        if not self._prepared:
            self.prepare_iteration()
        self._prepared = False
        self._last_j = -1
        self._s_sq_integral = 0.0
        self._begin(q0, dq0)
        self._active = True

    def update(self, t: float, dt: float, q: Vector, dq: Vector) -> Vector:
        """Torque for the sample at trial time t (s); `dt` must be the grid's sample period."""
        if not self._active:
            raise LawError("update() called outside an iteration: call start_iteration() first")
        if abs(dt - self.grid.dt_s) > 1e-9:
            raise LawError(f"dt={dt} differs from the configured trial.dt_s={self.grid.dt_s}")
        j = self.grid.index(t)
        if j <= self._last_j:
            raise LawError(f"sample {j} (t={t:.6f} s) is not after the last one ({self._last_j})")
        skipped = j - self._last_j - 1
        self._last_j = j
        return self._step(j, j * self.grid.dt_s, dt, q, dq, skipped)

    def end_iteration(self) -> None:
        """Commit what iteration k learned; the next iteration is k + 1."""
        if not self._active:
            raise LawError("end_iteration() called outside an iteration")
        self.memory = IterationMemory(
            law=self.name,
            n_samples=self.grid.n_samples,
            signals=self._current,
            iteration=self.memory.iteration + 1,
        )
        self._current = {}
        self._active = False

    def abort_iteration(self) -> None:
        """Drop what the running (or prepared) iteration learned; the memory stays that of
        iteration k - 1."""
        self._current = {}
        self._active = False
        self._prepared = False

    # -- what the convergence proof tracks -----------------------------------------------------
    @property
    def s_sq_integral(self) -> float | None:
        """Sum over the held samples of `s^T s dt`, the integral of (41), for the iteration running
        or last completed; None for a law without `s`."""
        return self._s_sq_integral if self.tracks_s else None

    def _accumulate_s(self, j: int, s: Vector, dt: float) -> None:
        """Add sample j's `s^T s dt` (samples 0..N-1, each held over dt; t = T is never held)."""
        if j < self.grid.n_ticks:
            total = 0.0
            for v in s.tolist():
                total += v * v
            self._s_sq_integral += total * dt

    def load_memory(self, memory: IterationMemory) -> None:
        """Resume from a saved memory (checks it belongs to this law and grid)."""
        if self._active:
            raise LawError("cannot load a memory during an iteration")
        memory.check_fits(self.name, self.memory_shapes())
        self.memory = memory
        self._prepared = False  # what was prepared came from the memory replaced

"""The offline experiment: simulated arm + learning law, one iteration at a time.

The ROS loop calls the same functions in the same order (reset from `(seed, k)`, then per
sample the controller's core, `ControllerCore.sample` (the law, the torque's checks, the effort
and rate limits) -> `record` (metrics) -> `sim.step` with the limited command; at T the core
commits the iteration or drops it as invalid), and after each iteration the trial manager's
rule (`etilc_ros.control.trial.after_iteration`), so a lockstep ROS run can be compared with
this one number for number, its status and reason too.

`checkpoint_dir` keeps the memory after each valid iteration and resumes from it, as the
controller node does; `replay` runs the memory learned in a checkpoint directory with learning
off (`ControllerCore(learning=False)`: nothing committed, nothing written).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from etilc_msgs_py import names
from etilc_msgs_py.convert import NON_FINITE
from etilc_ros.config import ExperimentConfig, make_law
from etilc_ros.control.checkpoint import load_start_memory, save_checkpoint
from etilc_ros.control.controller import ControllerCore, IterationFailed
from etilc_ros.control.trial import ABORT, AGAIN, after_iteration
from etilc_ros.laws import LearningLaw
from etilc_ros.metrics import ProofFigures
from etilc_sim.model import Vector
from etilc_sim.simulation import ArmSimulation

DIVERGENCE_LIMIT = 1.0e6  # |q|, |dq| or |tau| past this is a diverged run


class DivergenceError(RuntimeError):
    """The closed loop left every sensible bound (non-finite or huge state or torque)."""

    def __init__(self, k: int, t: float, what: str) -> None:
        super().__init__(f"iteration {k} diverged at t = {t:.3f} s: {what}")
        self.k = k
        self.t = t


class TrialAborted(RuntimeError):
    """The trial ended as the trial manager ends it (`status: aborted`), for `reason`."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason

    @classmethod
    def by_controller(cls, reason: str) -> TrialAborted:
        """The controller stopped the iteration (`IterationFailed`), and with it the trial."""
        return cls(f"{names.CONTROLLER_NODE}: {reason}")


@dataclass
class Trace:
    """Samples of one iteration, for plots: times (N+1), q, dq, tau (N+1, n)."""

    times: Vector
    q: np.ndarray
    dq: np.ndarray
    tau: np.ndarray


@dataclass
class IterationResult:
    k: int
    j: float
    max_abs_tau: float
    q0: Vector
    dq0: Vector
    trace: Trace | None = field(default=None, repr=False)
    proof: ProofFigures = field(default_factory=ProofFigures)
    reason: str = ""  # why the iteration is invalid (not committed), '' when valid
    rerun: bool = False  # ... and whether running it again may differ (a stall; never offline)
    clamped: int = 0  # commands clipped to the effort limits

    @property
    def valid(self) -> bool:
        return not self.reason

    def as_dict(self) -> dict[str, object]:
        return {"k": self.k, "valid": self.valid, "reason": self.reason, "J": self.j, "max_abs_tau": self.max_abs_tau,
                "q0": [float(v) for v in self.q0], "dq0": [float(v) for v in self.dq0], "clamped": self.clamped,
                **self.proof.as_dict()}


def check_finite(k: int, t: float, x: Vector | list[float], tau: Vector | list[float] | None) -> None:
    """Raise `DivergenceError` when the state or torque is non-finite or beyond any sense (`tau`
    None: the state alone, where the controller's core has checked the torque)."""
    _check_values(k, t, "state", x)
    if tau is not None:
        _check_values(k, t, "torque", tau)


def _check_values(k: int, t: float, name: str, v: Vector | list[float]) -> None:
    """`check_finite` of one signal."""
    values = v.tolist() if type(v) is np.ndarray else v
    total = sum(values)
    # fast path on floats: no NaN (it would make the sum NaN, and NaN != NaN), all within the limit
    if total == total and max(values) <= DIVERGENCE_LIMIT and min(values) >= -DIVERGENCE_LIMIT:
        return
    peak = float(np.max(np.abs(v)))
    if not math.isfinite(peak):
        raise DivergenceError(k, t, f"{name} is not finite")
    if peak > DIVERGENCE_LIMIT:
        raise DivergenceError(k, t, f"|{name}| reached {peak:.3g}")


class OfflineExperiment:
    """Runs iterations of one law against the simulated arm of the config, through the
    controller's core (`etilc_ros.control.controller`)."""

    def __init__(self, config: ExperimentConfig, *, law: str | None = None, seed: int | None = None,
                 checkpoint_dir: str | None = None, replay: str | None = None) -> None:
        """`checkpoint_dir`: save the memory there after each valid iteration, resuming from the one
        found there; `replay`: run the memory learned in that checkpoint directory, learning off
        (`CheckpointError` for a directory that does not hold one of this law, arm and grid)."""
        self.config = config
        self.seed = config.trial.seed if seed is None else seed
        self.sim = ArmSimulation(config.sim.arm, config.sim.integrator, config.sim.disturbance)
        learning_law = make_law(config.controller, config.shared, law)
        self.checkpoint_dir = None if replay is not None else checkpoint_dir
        load_start_memory(learning_law, config.shared, self.checkpoint_dir, replay)
        self.core = ControllerCore(config.shared, learning_law, learning=replay is None)
        self.metrics = self.core.metrics
        self.first_iteration = self.core.iteration  # 0, or where the checkpoint (resumed or replayed) left off

    @property
    def replay(self) -> bool:
        """Learning off: the memory of `--replay` is run as it is."""
        return not self.core.learning

    @property
    def law(self) -> LearningLaw:
        """The core's law (assigning one replaces it there)."""
        return self.core.law

    @law.setter
    def law(self, law: LearningLaw) -> None:
        self.core.law = law

    def run_iteration(self, *, keep_trace: bool = False) -> IterationResult:
        """Iteration k = `law.iteration`: committed when valid; an invalid one (clipped commands)
        is dropped, and the next call runs the same k again. Raises `DivergenceError`, or
        `TrialAborted` when the controller would stop the trial (|tau| past `abort.max_tau_nm`)."""
        cfg = self.config
        core = self.core
        k = core.iteration
        grid = cfg.shared.grid
        dt = grid.dt_s
        q0, dq0 = cfg.sim.initial_state.draw(self.seed, k)
        self.sim.reset(q0, dq0, cfg.sim.disturbance.phases(self.seed, k))
        core.prepare()
        core.start(0, self.sim.q.copy(), self.sim.dq.copy())
        n = grid.n_ticks
        # the core raises on a non-finite torque and on one past abort.max_tau_nm: below the
        # divergence limit that is the torque's check here as well
        torque_checked = core.max_tau <= DIVERGENCE_LIMIT
        sim, joints = self.sim, self.sim.model.n_joints
        trace = None
        if keep_trace:
            trace = Trace(grid.times(), np.empty((n + 1, joints)), np.empty((n + 1, joints)), np.empty((n + 1, joints)))
        for j in range(n + 1):
            t = j * dt
            x = sim.x  # replaced by every step, never written in place: views of it keep this sample's state
            q, dq = x[:joints], x[joints:]
            try:
                command = core.sample(j, q, dq)
            except IterationFailed as err:
                core.abort()
                if err.kind == NON_FINITE:
                    check_finite(k, t, x, np.array([math.nan]))  # names the state when it is the culprit
                raise TrialAborted.by_controller(err.reason) from err
            check_finite(k, t, x, None if torque_checked else core.tau)
            core.record_sample()
            if trace is not None:
                trace.q[j], trace.dq[j], trace.tau[j] = q, dq, core.tau
            if j < n:
                sim.step(core.tau_array if command is core.tau else np.array(command))  # the law's own array when unclipped
        out = core.end_iteration()
        if self.checkpoint_dir is not None and out.valid:
            save_checkpoint(self.law, self.checkpoint_dir, cfg.shared)
        return IterationResult(k, out.j, out.max_abs_tau, q0, dq0, trace, out.proof, out.reason, out.rerun,
                               core.loop.clamped)

    def run(
        self, iterations: int, on_iteration: Callable[[IterationResult], None] | None = None
    ) -> list[IterationResult]:
        """`iterations` iterations as the trial manager runs them: an invalid one again while the
        rule says so (etilc_ros/control/trial.py); `TrialAborted` when it ends the trial. A run
        resumed or replayed from a checkpoint of k iterations runs k .. k + iterations - 1."""
        results: list[IterationResult] = []
        runs = 0  # invalid runs of the current k
        cfg = self.config
        last = self.first_iteration + iterations
        while self.core.iteration < last:
            result = self.run_iteration()
            results.append(result)
            if on_iteration is not None:
                on_iteration(result)
            runs = runs + 1 if not result.valid else 0
            verdict = after_iteration(result.k, result.j, result.reason, result.rerun, runs, cfg.shared.max_retries,
                                      cfg.trial.max_j_rad)
            if verdict.action == ABORT:
                raise TrialAborted(verdict.reason)
            if verdict.action == AGAIN:
                continue
        return results

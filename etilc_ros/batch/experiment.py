"""B trials of one law on one arm, advanced together: plant, law and metrics on arrays over B.

The loop of `etilc_ros.experiment.OfflineExperiment`, per sample j: the law's torque, the
effort and rate limits of the controller (`etilc_ros.control.limits.clip_effort`, over the
batch axis), then one held step of the plant with the limited command. After the iteration,
each trial gets the verdict its single run gets, from the same functions: the first sample at
which the controller or `check_finite` stops it (|tau| past `abort.max_tau_nm`: `aborted`; a
non-finite or huge torque or state: `diverged`, `DIVERGENCE_LIMIT`), else its J_k and max |tau|,
its clips (`describe_clip`; a clipped iteration is invalid) and the trial manager's rule
(`etilc_ros.control.trial.after_iteration`: an invalid iteration, or J_k past
`abort.max_j_rad`, ends the trial as `aborted`). A trial that ended is held at zero effort from
then on and counts no more; the others run on (no trial touches another's column).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from etilc_ros.batch.errors import BatchError
from etilc_ros.batch.laws import BatchLaw, make_batch_law
from etilc_ros.config import ExperimentConfig, rectified_geometry
from etilc_ros.control.controller import torque_past_bound
from etilc_ros.control.limits import clip_effort, describe_clip
from etilc_ros.control.loop_stats import ControllerLoopStats
from etilc_ros.control.trial import ABORT, after_iteration
from etilc_ros.experiment import DIVERGENCE_LIMIT, DivergenceError, TrialAborted, check_finite
from etilc_sim.simulation import ArmSimulation
from etilc_sim.model import RegressorModel, RobotModel

#: the laws with a vectorized form (all of them)
BATCH_LAWS = ("etilc", "robust", "iteration_domain", "time_domain", "ptype", "pdtype", "qfiltered", "rectified")
PROGRESS_TICKS = 500  # samples between two progress calls
#: a trial's status: still running, or how it ended (the names of `etilc offline --json`'s `status`)
RUNNING, ABORTED, DIVERGED = "running", "aborted", "diverged"
#: ... or ended from outside between two iterations (`BatchExperiment.stop`: a tuner's pruner)
STOPPED = "stopped"


@dataclass
class BatchIterationResult:
    """Iteration k of every trial: arrays over B (None where the law has no such signal).

    `counted[i]`: trial i ran iteration k to T, so it has a J_k (as `etilc offline` has a row for
    it), valid or not; `reason[i]` why it is invalid ('' when valid); `status[i]` and
    `end_reason[i]` the trial's status after iteration k and why it ended ('' while running)."""

    k: int
    j: np.ndarray
    max_abs_tau: np.ndarray
    diverged: np.ndarray
    s_sq_integral: np.ndarray | None
    theta_norm: np.ndarray | None
    eta_norm: np.ndarray | None
    counted: np.ndarray
    clamped: np.ndarray
    reason: list[str]
    status: list[str]
    end_reason: list[str]


def check_batchable(config: ExperimentConfig) -> None:
    """Raise BatchError unless the config's arm has a batch form: its plant `held_step` and its
    regressor `stacked_regressor` take a leading batch axis (the RobotModel and RegressorModel
    protocols of etilc_sim.model; the two-link arm of (48) and any serial chain do)."""
    arm, geometry = config.sim.arm, config.shared.geometry
    if not isinstance(arm, RobotModel) or not isinstance(geometry, RegressorModel):
        raise BatchError(f"the vectorized trials need an arm model with a batch form (etilc_sim.model.RobotModel), "
                         f"not {type(arm).__name__}")


def batch_signature(config: ExperimentConfig, law: str) -> tuple[object, ...]:
    """What trials must share to run in one pass: the arm, grid, reference, simulation, limits
    (every parameter of the shared and simulator sections, as resolved), the law and its
    non-numeric options. Numeric gains, seeds and the trial manager's bounds may differ."""
    controller = config.raw.get("etilc_controller", {})
    options = tuple(sorted((k, v) for k, v in controller.items() if isinstance(v, str) and k != "checkpoint_dir"))
    sections = tuple(repr(sorted(config.raw.get(name, {}).items())) for name in ("/**", "etilc_sim"))
    return (sections, config.shared.grid, config.sim.integrator, config.sim.initial_state, config.sim.disturbance,
            config.shared.limits, law, options)


def sample_stop(k: int, j: int, dt: float, x: np.ndarray, tau: np.ndarray, max_tau: float) -> tuple[str, str]:
    """How the single run stops at sample `j` of iteration `k` (state `x`, the law's torque `tau`),
    where `tau` is non-finite or past `max_tau`, or `tau` or `x` past `DIVERGENCE_LIMIT`: the
    status and reason of `OfflineExperiment.run`, its checks in its order (the controller's core
    first, then `check_finite`)."""
    t = j * dt
    try:
        if not np.all(np.isfinite(tau)):
            check_finite(k, t, x, np.array([np.nan]))  # names the state when it is the culprit
        peak = float(np.max(np.abs(tau)))
        if peak > max_tau:
            return ABORTED, TrialAborted.by_controller(torque_past_bound(j, peak, max_tau)).reason
        check_finite(k, t, x, tau)
    except DivergenceError as err:
        return DIVERGED, str(err)
    raise BatchError(f"sample {j} of iteration {k} passes every check of the single run")


class BatchExperiment:
    """Iterations of `law` for trials `(configs[i], seeds[i])`, all in one vectorized pass."""

    def __init__(self, configs: Sequence[ExperimentConfig], seeds: Sequence[int], law: str | None = None) -> None:
        if not configs or len(configs) != len(seeds):
            raise BatchError(f"need one seed per config, got {len(configs)} configs and {len(seeds)} seeds")
        name = law or configs[0].controller.law
        check_batchable(configs[0])
        signature = batch_signature(configs[0], name)
        for i, config in enumerate(configs):
            if batch_signature(config, law or config.controller.law) != signature:
                raise BatchError(f"trial {i} differs from trial 0 in more than numeric gains and seed")
        if name not in BATCH_LAWS:
            raise BatchError(f"law {name!r} has no vectorized form")
        first = configs[0]
        self.configs = list(configs)
        self.seeds = [int(s) for s in seeds]
        self.law_name = name
        self.n_trials = len(configs)
        grid = first.shared.grid
        self.n_ticks = grid.n_ticks
        self.plant = ArmSimulation(first.sim.arm, first.sim.integrator, first.sim.disturbance)  # over a batch of states
        g = rectified_geometry(first.controller, first.shared).gravity_mps2 if name == "rectified" else 0.0  # (55)
        self.law: BatchLaw = make_batch_law(name, self.configs, g)
        times = grid.times()
        self.j_eps = int(np.argmax(times >= first.shared.t_eps_s - 1e-12))  # J_k counts from t_eps (metrics.py)
        shared = first.shared
        self.dt = grid.dt_s
        self.joint_names = list(shared.joint_names)
        self.effort_limit = np.asarray(shared.limits.effort_nm, dtype=float)  # the controller's (ControllerCore)
        self.rate_step = np.array(shared.limits.rate_nm_per_s * self.dt)  # 0-d: no float converted per call
        self.max_tau = [c.shared.abort_tau_nm for c in self.configs]
        # arm.gravity_compensated: the controller subtracts the URDF's G(q) from every command (ControllerCore)
        self.compensate = shared.nominal_gravity() if shared.arm.gravity_compensated else None
        n_joints, b = len(self.joint_names), self.n_trials
        # per iteration: the states x_0..x_N, the commands held and which joints' were clipped
        self.states = np.empty((self.n_ticks + 1, 2 * n_joints, b))
        self.commands = np.empty((self.n_ticks, b, n_joints))
        self.cuts = np.empty((self.n_ticks, b, n_joints), dtype=bool)
        self.iteration = 0
        self.status = [RUNNING] * b
        self.end_reason = [""] * b

    @property
    def diverged(self) -> np.ndarray:
        return np.array([s == DIVERGED for s in self.status])

    @property
    def running(self) -> np.ndarray:
        return np.array([s == RUNNING for s in self.status])

    def stop(self, i: int, reason: str) -> None:
        """End trial i from outside, between two iterations (e.g. a pruned tuning trial): from the
        next iteration on it is held at zero effort and counts no more, as a trial that ended.
        A trial that ended already keeps its status and reason."""
        if self.status[i] == RUNNING:
            self.status[i], self.end_reason[i] = STOPPED, reason

    def run_iteration(self, on_progress: Callable[[int, int], None] | None = None) -> BatchIterationResult:
        """One iteration of every trial; `on_progress(samples done, samples in all)` now and then.
        A trial that ended before is held at zero effort and not judged again."""
        k = self.iteration
        initial = [c.sim.initial_state.draw(seed, k) for c, seed in zip(self.configs, self.seeds)]
        q0 = np.stack([q for q, _ in initial])
        dq0 = np.stack([dq for _, dq in initial])
        phases = np.stack([c.sim.disturbance.phases(seed, k) for c, seed in zip(self.configs, self.seeds)])
        plant, law = self.plant, self.law
        plant.reset(q0, dq0, phases)
        law.start_iteration(plant.q.T.copy(), plant.dq.T.copy())
        n = self.n_ticks
        running = self.running
        ended = None if running.all() else np.flatnonzero(~running)
        torque, step = law.torque, plant.step
        states, commands, cuts = self.states, self.commands, self.cuts
        limit, rate_step = self.effort_limit, self.rate_step
        n_joints = len(self.joint_names)
        command = np.zeros((self.n_trials, len(self.joint_names)))  # the rate limit starts from zero effort
        with np.errstate(all="ignore"):
            for j in range(n):
                x = plant.x.T  # (2 n, B), what the laws read
                states[j] = x
                tau = torque(j, x)  # (B, n), maybe a view of the law's trace
                if self.compensate is not None:
                    tau = tau - self.compensate.torque(x[:n_joints].T)
                if ended is not None:
                    tau = tau.copy()
                    tau[ended] = 0.0
                command = clip_effort(tau, command, limit, rate_step)
                np.not_equal(command, tau, out=cuts[j])
                commands[j] = command
                step(command)
                if on_progress is not None and j % PROGRESS_TICKS == 0:
                    on_progress(j, n + 1)
            x = plant.x.T
            states[n] = x
            torque(n, x)  # the command at t = T: computed and learned, never held
            law.end_iteration()
            j_k, peak = law.figures(self.j_eps)
            theta_norm, eta_norm = law.norms()
            counted, clamped, reason = self._judge(k, running, j_k)
        self.iteration += 1
        if on_progress is not None:
            on_progress(n + 1, n + 1)
        return BatchIterationResult(k, j_k, peak, self.diverged, law.s_sq_integral if law.tracks_s else None,
                                    theta_norm, eta_norm, counted, clamped, reason, list(self.status),
                                    list(self.end_reason))

    def _judge(self, k: int, running: np.ndarray, j_k: np.ndarray) -> tuple[np.ndarray, np.ndarray, list[str]]:
        """Each running trial's verdict on iteration k, as its single run's: where it stopped within
        the iteration (then no J_k), else its clips and the trial manager's rule. Returns which
        trials have a J_k, their clips, and why their iteration is invalid."""
        law = self.law
        tau = law.tau if law.tau_joint_axis == 2 else law.tau.transpose(0, 2, 1)  # (N + 1, B, n), the law's torque
        peak = np.max(np.abs(tau), axis=2)  # (N + 1, B), NaN kept
        state = np.abs(self.states)
        stops = (~np.isfinite(peak) | (peak > np.asarray(self.max_tau)) | (peak > DIVERGENCE_LIMIT)
                 | ~np.all(np.isfinite(state), axis=1) | np.any(state > DIVERGENCE_LIMIT, axis=1))
        stopped = running & stops.any(axis=0)
        first_stop = np.argmax(stops, axis=0)
        cuts = self.cuts.any(axis=2)  # (N, B): the samples whose command was clipped
        clamped = cuts.sum(axis=0)
        first_cut = np.argmax(cuts, axis=0)
        counted = running & ~stopped
        reason = [""] * self.n_trials
        limits = self.effort_limit.tolist()
        for i in np.flatnonzero(stopped):
            j = int(first_stop[i])
            self.status[i], self.end_reason[i] = sample_stop(k, j, self.dt, self.states[j, :, i], tau[j, i],
                                                             self.max_tau[i])
        for i in np.flatnonzero(counted):
            config = self.configs[i]
            if clamped[i]:
                j = int(first_cut[i])
                before = self.commands[j - 1, i] if j else np.zeros(len(limits))
                loop = ControllerLoopStats()  # the controller's count of the clips and its reason
                loop.clamped = int(clamped[i])
                asked = tau[j, i]  # what the limits saw: the law's torque, less G(q) for a compensating driver
                if self.compensate is not None:
                    asked = asked - self.compensate.torque(self.states[j, :len(limits), i])
                loop.first_clip = describe_clip(j, self.joint_names, asked.tolist(), self.commands[j, i].tolist(),
                                                limits, before.tolist())
                reason[i] = loop.invalid_reason(config.shared.max_bad_samples)
            verdict = after_iteration(k, float(j_k[i]), reason[i], False, 1 if reason[i] else 0,
                                      config.shared.max_retries, config.trial.max_j_rad)
            if verdict.action == ABORT:
                self.status[i], self.end_reason[i] = ABORTED, verdict.reason
        return counted, clamped, reason

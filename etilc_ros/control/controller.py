"""The controller's per-sample logic without ROS: its phase machine, the law on each state, the
torque's checks and limits, the homing PD, the iteration's validity.

Phases: IDLE (no iteration) -> `arm()` -> HOMING (`arm.reset: homing`: a PD move to the home
pose) -> ARMED -> the next state is sample 0 -> RUNNING -> the state that takes sample N ends
the iteration (`finished`; `end_iteration()` commits or drops it) -> IDLE. `abort()` returns to
IDLE from any phase.

Per state, `on_state(stamp_ns, q, dq, now_ns)` returns the command to publish (a list of
floats), or None (nothing to answer), or raises `RejectedMessage` (the state is counted and not
answered) or `IterationFailed` (zero effort, the iteration ends). After the command left,
`record(...)` does the bookkeeping of a law sample. `etilc offline` calls `start`, `sample`,
`record_sample` (the metrics of `record`; it has no loop timing) and `end_iteration` in the same
order, with its own sample index.

With `learning=False` (a replay, `--replay`) the same law runs sample by sample on the memory it
was given, and `end_iteration` never commits: every iteration starts from that memory, and
`iteration` (the index k reported, which draws the initial state) counts on from the memory's.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from etilc_msgs_py.convert import NON_FINITE, STALE, RejectedMessage
from etilc_ros.config import SharedConfig
from etilc_ros.control.limits import describe_clip, limit_effort, within_limits
from etilc_ros.control.loop_stats import ControllerLoopStats
from etilc_ros.laws import LearningLaw
from etilc_ros.metrics import IterationMetrics, ProofFigures, proof_figures

IDLE, ARMED, HOMING, RUNNING = "idle", "armed", "homing", "running"


class IterationFailed(RuntimeError):
    """What makes going on unsafe (a torque past `abort.max_tau_nm`, a failed homing): zero effort,
    the iteration ends, and so does the trial. `kind`: the rejection to count with it, if any."""

    def __init__(self, reason: str, kind: str = "") -> None:
        super().__init__(reason)
        self.reason = reason
        self.kind = kind


def torque_past_bound(j: int, peak: float, max_tau: float) -> str:
    """Why the controller stops at sample `j`: the law's |tau| `peak` past `abort.max_tau_nm`."""
    return f"|tau| = {peak:.6g} N m at sample {j} exceeds abort.max_tau_nm = {max_tau:g}"


@dataclass
class IterationOutcome:
    """An ended iteration: `reason` why it is invalid ('' when its memory was committed), `rerun`
    whether running it again may differ (a stall; etilc_ros/control/trial.py)."""

    k: int
    j: float
    max_abs_tau: float
    samples: int
    reason: str
    rerun: bool
    q0: np.ndarray
    dq0: np.ndarray
    stamp0_ns: int
    proof: ProofFigures = field(default_factory=ProofFigures)

    @property
    def valid(self) -> bool:
        return not self.reason


class ControllerCore:
    """One law on one arm's states. `wall_stamps`: the states are stamped by a wall clock (then a
    state older than `state.max_age_samples` is not answered, and a command's age is measured)."""

    def __init__(self, shared: SharedConfig, law: LearningLaw, *, wall_stamps: bool = False,
                 clock: Callable[[], float] = time.monotonic, wall_clock_ns: Callable[[], int] = time.time_ns,
                 learning: bool = True) -> None:
        self.shared = shared
        self.law = law
        self.learning = learning  # False: a replay, nothing committed
        self.replayed = 0  # valid iterations replayed so far
        self.arm_config = shared.arm
        self.joint_names = list(shared.joint_names)
        self.grid = shared.grid
        self.dt = self.grid.dt_s
        self.n_ticks = self.grid.n_ticks
        self.metrics = IterationMetrics(shared.reference, shared.t_eps_s)
        self.loop = ControllerLoopStats()
        self.clock = clock
        self.wall_clock_ns = wall_clock_ns  # the clock of the stamps in realtime (the node's `now_ns`)
        n = len(self.joint_names)
        self.zero = [0.0] * n
        self.effort_limit = np.asarray(shared.limits.effort_nm, dtype=float)
        self.limit_values = self.effort_limit.tolist()  # for the per-sample check on floats
        self.rate_step = shared.limits.rate_nm_per_s * self.dt
        self.max_tau = shared.abort_tau_nm
        # G(q) of the URDF's links: subtracted from every command where the driver adds it
        # (arm.gravity_compensated), added to the homing PD and the idle hold where it does not
        gravity = shared.nominal_gravity()
        self.compensate = gravity if self.arm_config.gravity_compensated else None
        self.feedforward = None if self.arm_config.gravity_compensated else gravity
        self.hold = self.arm_config.idle == "hold"
        self.dq: np.ndarray = np.zeros(n)  # the last state's velocity (the idle hold's damping)
        # a torque `within_limits` passes is then finite and no larger than abort.max_tau_nm: the
        # per-sample path can skip those two checks (limits of inf, or above the bound, cannot; nor
        # a compensating driver's, whose limits bound the command, not the law's torque)
        self.limits_imply_checks = self.compensate is None and all(
            math.isfinite(x) and x <= self.max_tau for x in self.limit_values)
        self.wall_stamps = wall_stamps
        self.max_skew_ns = self.arm_config.max_stamp_skew_s * 1e9
        self.max_age_ns = self.arm_config.max_age_samples * self.dt * 1e9
        # realtime: when arming ended; a state stamped before it waited (in a queue, or for a loop
        # that shares the controller's thread) while the law prepared, and sample 0 is the next one
        self.armed_ns: int | None = None
        self.phase = IDLE
        self.last_effort = list(self.zero)  # what the arm was last commanded (the rate limit's start)
        self.homing_deadline = 0.0
        self.t0_ns = 0
        self.q0 = self.dq0 = np.zeros(n)
        self.last_j = -1  # the last sample taken, and its state's stamp
        self.last_stamp_ns = 0
        self.j = -1  # the sample of the state answered now (`record`), and the one before
        self.prev_j = -1
        self.prev_stamp_ns = 0
        self.q: np.ndarray = self.q0
        self.tau: list[float] = self.zero  # the law's torque at sample `j` (before the limits)
        self.tau_array = np.zeros(len(self.zero))  # the same, as the law returned it
        self.sampled = False  # the last `on_state` answered a law sample (then `record` it)
        self.finished = False  # ... and it was sample N: `end_iteration`

    @property
    def iteration(self) -> int:
        """Index k of the iteration running (or next to run): the law's, and in a replay the
        iterations replayed since."""
        return self.law.iteration + self.replayed

    # -- lifecycle -------------------------------------------------------------------------
    def arm(self) -> str:
        """Prepare iteration k (the law's grid-wide work, the statistics freed: work that would
        otherwise fall on sample 0); HOMING with `arm.reset: homing`, else ARMED. Says what next."""
        self.prepare()
        homing = self.arm_config.homing
        if homing is not None:
            self.phase = HOMING
            self.homing_deadline = self.clock() + homing.timeout_s
            return (f"homing to {list(homing.home_q_rad)}; iteration {self.iteration} starts at the first state "
                    f"within tolerance")
        self.phase = ARMED
        self.armed_ns = self.wall_clock_ns() if self.wall_stamps else None
        return f"iteration {self.iteration} starts at the next joint state"

    def prepare(self) -> None:
        """Before iteration k: the law's grid-wide work; the last iteration's statistics freed."""
        self.law.prepare_iteration()
        self.metrics.reset()
        self.loop.reset()
        self.finished = False

    def start(self, stamp_ns: int, q: np.ndarray, dq: np.ndarray) -> None:
        """Sample 0 of the iteration: the law starts from the state (q, dq) stamped `stamp_ns`."""
        self.law.start_iteration(q, dq)
        self.t0_ns = stamp_ns
        self.q0, self.dq0 = q, dq
        self.last_j = -1
        self.finished = False
        self.phase = RUNNING

    def abort(self) -> list[float]:
        """Back to IDLE, the iteration dropped; the idle command to send (`idle_command` at the last
        state). Returns the phase it left in `self.left`."""
        if self.law.active:
            self.law.abort_iteration()
        self.left, self.phase = self.phase, IDLE
        return self.idle_command(self.q, self.dq)

    def zero_command(self) -> list[float]:
        self.last_effort = list(self.zero)
        return self.last_effort

    def gravity_feedforward(self, q: np.ndarray) -> np.ndarray | None:
        """The URDF's G(q) the driver does not add (an arm with gravity, not compensated), else None."""
        return None if self.feedforward is None else self.feedforward.torque(q)

    def idle_command(self, q: np.ndarray, dq: np.ndarray) -> list[float]:
        """What the arm gets outside an iteration (`arm.idle`): zero effort, or hold: the gravity the
        driver does not add (`gravity_feedforward`) minus `arm.hold.kd` dq, within the effort limits."""
        if not self.hold:
            return self.zero_command()
        tau = -self.arm_config.hold_kd * np.asarray(dq, dtype=float)
        feedforward = self.gravity_feedforward(q)
        if feedforward is not None:
            tau = tau + feedforward
        self.last_effort = np.clip(tau, -self.effort_limit, self.effort_limit).tolist()
        return self.last_effort

    # -- per sample ------------------------------------------------------------------------
    def on_state(self, stamp_ns: int, q: np.ndarray, dq: np.ndarray, now_ns: int) -> list[float] | None:
        """A state in (not IDLE), the command out: the stamp's checks (skew from `now_ns`, repeated,
        older than the last, expired), the sample index it takes (`TrialGrid.sample_after`), then
        `sample`. A repeated state gets the last command again."""
        self.sampled = False
        if abs(stamp_ns - now_ns) > self.max_skew_ns:
            raise RejectedMessage(STALE, f"stamp {stamp_ns} is {(stamp_ns - now_ns) * 1e-9:+.3f} s from the "
                                         f"controller's clock (state.max_stamp_skew_s = "
                                         f"{self.arm_config.max_stamp_skew_s:g})")
        phase = self.phase
        if phase == HOMING:
            return self.home(stamp_ns, q, dq)
        if phase == ARMED:
            if self.expired(stamp_ns, now_ns):
                return None
            if self.armed_ns is not None:
                older = stamp_ns < self.armed_ns
                self.armed_ns = None  # one state at most is passed over: an arm whose clock is behind still starts
                if older:
                    self.loop.start_passed_over += 1
                    return None
            self.start(stamp_ns, q, dq)
        elif stamp_ns == self.last_stamp_ns:
            self.loop.resent += 1  # the same state again (its command was lost): the same answer
            return self.last_effort
        elif stamp_ns < self.last_stamp_ns:
            raise RejectedMessage(STALE, f"state {stamp_ns} is older than the last one ({self.last_stamp_ns})")
        elif self.expired(stamp_ns, now_ns):
            return None
        j = self.grid.sample_after(stamp_ns - self.t0_ns, self.last_j)
        command = self.sample(j, q, dq, stamp_ns)
        self.prev_j, self.prev_stamp_ns = self.last_j, self.last_stamp_ns
        self.last_j, self.last_stamp_ns = j, stamp_ns
        self.sampled = True
        return command

    def sample(self, j: int, q: np.ndarray, dq: np.ndarray, stamp_ns: int = 0) -> list[float]:
        """Sample j: the law's torque, its checks (finite, `abort.max_tau_nm`), then the effort and
        rate limits (a clip is counted and makes the iteration invalid); zero at sample N."""
        started = time.perf_counter()
        tau = self.law.update(j * self.dt, self.dt, q, dq)
        self.law_s = time.perf_counter() - started
        self.dq = dq
        values = tau.tolist()
        if self.limits_imply_checks and j < self.n_ticks and within_limits(
                values, self.last_effort, self.limit_values, self.rate_step):
            # the common case in one test: inside the effort and rate limits, so finite and within the bound
            self.j, self.q, self.tau, self.tau_array = j, q, values, tau
            self.last_effort = values
            return values
        total = sum(values)
        if total - total != 0.0 and not all(map(math.isfinite, values)):  # NaN or inf in any joint
            raise IterationFailed(f"law gave a non-finite torque at sample {j}", NON_FINITE)
        peak = max(map(abs, values))
        if peak > self.max_tau:
            self.last_stamp_ns = stamp_ns  # the zero command answers this state
            raise IterationFailed(torque_past_bound(j, peak, self.max_tau))
        self.j, self.q, self.tau, self.tau_array = j, q, values, tau
        if self.compensate is not None:  # the driver adds G(q): the command is the law's torque without it
            tau = tau - self.compensate.torque(q)
            values = tau.tolist()
        if j == self.n_ticks:  # the iteration is over: the idle command
            self.finished = True
            command = list(self.idle_command(q, dq))
        elif within_limits(values, self.last_effort, self.limit_values, self.rate_step):
            command = values
        else:
            clipped, cut = limit_effort(tau, np.array(self.last_effort), self.effort_limit, self.rate_step)
            command = clipped.tolist() if cut else values
            self.loop.clamped += int(cut)
            if cut and not self.loop.first_clip:
                self.loop.first_clip = describe_clip(j, self.joint_names, values, command, self.limit_values,
                                                     self.last_effort)
        self.last_effort = command
        return command

    def record(self, compute_s: float = math.nan, age_ns: int | None = None, publish_s: float = math.nan,
               callback_s: float = math.nan) -> None:
        """After the command of a law sample left: the metrics (J_k from q, max |tau| of the law's
        torque) and the loop statistics (gaps in the stamps, the costs, the state's age)."""
        j = self.j
        if self.prev_j >= 0:
            self.loop.observe_gap(self.prev_j + 1, j - self.prev_j - 1, self.last_stamp_ns - self.prev_stamp_ns)
        self.record_sample()
        self.loop.observe_sample(j, compute_s, age_ns, age_ns is not None and age_ns > self.dt * 1e9,
                                 law_s=self.law_s, publish_s=publish_s, callback_s=callback_s)

    def record_sample(self) -> None:
        """The metrics of the law sample just taken (J_k from q, max |tau| of the law's torque):
        `record` without the loop's timing, all `etilc offline` has to record (its samples are
        consecutive and never late, so the loop statistics would stay as they start)."""
        self.metrics.observe(self.j * self.dt, self.q, self.tau)

    def expired(self, stamp_ns: int, now_ns: int) -> bool:
        """Realtime: a state older than `state.max_age_samples` samples is not answered (counted as
        `expired`; its sample is one without a state). The arm has published a newer one by now,
        which the arm takes as the only current one; after a stall the transport still delivers
        the states it buffered, and answering them one by one would leave the loop behind."""
        if not self.wall_stamps or now_ns - stamp_ns <= self.max_age_ns:
            return False
        self.loop.expired += 1
        return True

    def home(self, stamp_ns: int, q: np.ndarray, dq: np.ndarray) -> list[float]:
        """arm.reset: homing: a joint-space PD move to the home pose, effort clipped per joint; once
        within tolerance, zero effort, and the next state is sample 0 of the iteration."""
        homing = self.arm_config.homing
        assert homing is not None
        error = q - np.asarray(homing.home_q_rad)
        self.last_stamp_ns = stamp_ns
        self.q, self.dq = q, dq
        if np.all(np.abs(error) < homing.tolerance_rad) and np.all(np.abs(dq) < homing.tolerance_radps):
            self.phase = ARMED
            return self.idle_command(q, dq)
        if self.clock() > self.homing_deadline:
            raise IterationFailed(
                f"homing did not reach arm.home_q_rad within arm.homing.timeout_s = {homing.timeout_s:g} s "
                f"(|q - home| = {float(np.max(np.abs(error))):.3g} rad, |dq| = {float(np.max(np.abs(dq))):.3g} rad/s)")
        bound = np.minimum(self.effort_limit, homing.max_effort_nm)
        pd = np.clip(-homing.kp * error - homing.kd * dq, -bound, bound)
        feedforward = self.gravity_feedforward(q)  # the arm's weight, which the PD would otherwise sag under
        if feedforward is not None:
            pd = np.clip(pd + feedforward, -self.effort_limit, self.effort_limit)
        self.last_effort = pd.tolist()
        return self.last_effort

    def end_iteration(self) -> IterationOutcome:
        """Commit what iteration k learned, unless the iteration is invalid (a clipped command, or
        a run of bad samples: a stall teaches nothing); then it is dropped. In a replay nothing is
        committed: a valid iteration only counts (`iteration`). Back to IDLE."""
        k = self.iteration
        limit = self.shared.max_bad_samples
        reason = self.loop.invalid_reason(limit)
        proof = ProofFigures()
        if reason:
            self.law.abort_iteration()
        elif self.learning:
            self.law.end_iteration()
            proof = proof_figures(self.law)  # what the proof of Theorem 1 tracks
        else:
            self.law.abort_iteration()  # the memory stays the one replayed
            self.replayed += 1
            proof = proof_figures(self.law)  # this iteration's integral of s^T s, the memory replayed
        self.phase = IDLE
        self.finished = False
        return IterationOutcome(k, self.metrics.j_k, self.metrics.max_abs_tau, self.metrics.samples, reason,
                                self.loop.stalled(limit), self.q0, self.dq0, self.t0_ns, proof)

    def result_values(self, out: IterationOutcome) -> dict[str, object]:
        """The values of the controller's result for the iteration `out` (`names.CONTROLLER_RESULT`):
        the outcome, the loop statistics with their phases, and the proof's figures the law has."""
        return {
            "k": out.k, "law": self.law.name, "status": "done", "valid": out.valid, "reason": out.reason,
            "rerun": out.rerun, "J": out.j, "max_abs_tau": out.max_abs_tau, "samples": out.samples,
            "stamp0_ns": out.stamp0_ns, "q0": [float(v) for v in out.q0], "dq0": [float(v) for v in out.dq0],
            **self.loop.as_dict(),
            **self.loop.phases(self.dt, self.shared.grid.period_s),
            **{key: value for key, value in out.proof.as_dict().items() if value is not None},
        }

"""The parameter tables: one per node, the single source of names, types, ranges and docs.

The ROS nodes declare exactly these (with descriptors and ranges, so `ros2 param describe`
explains them); the offline experiment validates a config file against the same tables.
A config file is a ROS 2 parameter file: sections `/**` (every node), `etilc_sim`,
`etilc_controller`, `etilc_trial_manager` and `etilc_launcher`, each `ros__parameters:`.

Every parameter has a value, so that `ros2 param get` and `ros2 param dump` show each one: where
a parameter may be left to something else, that is a value too (`command.reliable: auto`; `[]`
for `limits.effort_nm` and `arm.home_q_rad`, as `ParamSpec.unset` says). The config dataclasses
take their defaults from these tables (`table_default`), and the law names and the keys each
law reads are listed once, in `LAW_KEYS`.

Nothing here imports anything but the standard library: the laws, the config and the command
line all import this module.
"""

from __future__ import annotations

import array
import math
import numbers
from dataclasses import dataclass
from typing import Any, Union

ParamValue = Union[bool, int, float, str, list[float], list[int], list[str]]


class ConfigError(ValueError):
    """A configuration value is unknown, of the wrong type or out of its allowed range."""


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: dotted name, type, default, unit-bearing description and allowed range.

    `kind` is one of `float`, `int`, `str`, `bool`, `float[]`, `str[]`. Ranges apply to every
    element of an array. `low_open` / `high_open` exclude the bound itself. `unset`: what the
    default means where it is no value of its own (`[]`: "from the URDF"); '' where it is one.
    """

    name: str
    kind: str
    default: ParamValue
    description: str
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    choices: tuple[str, ...] = ()
    length: int | None = None
    read_only: bool = True
    unset: str = ""

    def range_text(self) -> str:
        if self.choices:
            return "one of " + ", ".join(repr(c) for c in self.choices)
        if self.low is None and self.high is None:
            return "any " + self.kind
        fmt = (lambda v: str(int(v))) if self.kind.startswith("int") else (lambda v: f"{v:g}")
        lo = "(-inf" if self.low is None else ("(" if self.low_open else "[") + fmt(self.low)
        hi = "inf)" if self.high is None else fmt(self.high) + (")" if self.high_open else "]")
        return f"{lo}, {hi}"

    def validate(self, value: object, where: str) -> ParamValue:
        """Return the value converted to the kind, or raise `ConfigError` naming key and range.

        The conversions are the ones a ROS parameter can need: an integer where a float is
        declared (also inside a list, `[1, 0.8]`), and the array types rclpy hands over at run
        time (`array.array('d', ...)` from `ros2 param set`) or numpy vectors, and for a string whose
        choices are `true`, `false` and a third word (`command.reliable: auto`) the booleans YAML
        and `-p key:=true` give, as those words. Nothing else is converted: a string is never a
        number, a number never a string.
        """
        key = f"{where}: {self.name}"
        if self.kind.endswith("[]"):
            element = self.kind[:-2]
            if isinstance(value, (str, bytes)) or not isinstance(value, (list, tuple, array.array, _ndarray())):
                raise ConfigError(f"{key} must be a list of {element}, got {_shown(value)}")
            items = list(value)  # type: ignore[call-overload]
            if not items and self.default != []:  # [] only where it means "unset" (`self.unset`)
                raise ConfigError(f"{key} must be a non-empty list of {element} (a ROS parameter file cannot type [])")
            if self.length is not None and len(items) != self.length:
                raise ConfigError(f"{key} must have {self.length} elements, got {len(items)}")
            return [self._scalar(v, element, key) for v in items]  # type: ignore[return-value]
        return self._scalar(value, self.kind, key)

    def _scalar(self, value: object, kind: str, key: str) -> bool | int | float | str:
        value = _python_scalar(value)
        if kind == "bool":
            if not isinstance(value, bool):
                raise ConfigError(f"{key} must be true or false, got {_shown(value)}")
            return value
        if kind == "str":
            if isinstance(value, bool) and {"true", "false"} <= set(self.choices):
                value = "true" if value else "false"
            if not isinstance(value, str):
                raise ConfigError(f"{key} must be a string (quote it in YAML), got {_shown(value)}")
            if self.choices and value not in self.choices:
                raise ConfigError(f"{key} must be {self.range_text()}, got {value!r}")
            return value
        if kind == "int":
            if isinstance(value, bool) or not isinstance(value, int):
                raise ConfigError(f"{key} must be an integer in {self.range_text()}, got {_shown(value)}")
            number: float = value
        elif kind == "float":
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ConfigError(f"{key} must be a number in {self.range_text()}, got {_shown(value)}")
            number = float(value)
            if not math.isfinite(number):
                raise ConfigError(f"{key} must be finite, got {value!r}")
        else:  # pragma: no cover - table error
            raise ConfigError(f"{key}: unknown kind {kind}")
        if self.low is not None and (number < self.low or (self.low_open and number == self.low)):
            raise ConfigError(f"{key} must be in {self.range_text()}, got {value!r}")
        if self.high is not None and (number > self.high or (self.high_open and number == self.high)):
            raise ConfigError(f"{key} must be in {self.range_text()}, got {value!r}")
        return int(number) if kind == "int" else float(number)


def _ndarray() -> type:
    """numpy's array type when numpy is loaded (it always is here), else a type nothing is."""
    import sys

    numpy = sys.modules.get("numpy")
    return numpy.ndarray if numpy is not None else type("_NoArray", (), {})


def _python_scalar(value: object) -> object:
    """numpy scalars (elements of a numpy vector) as the Python bool/int/float they stand for."""
    if isinstance(value, (bool, int, float, str)) or value is None:
        return value
    if type(value).__name__ == "bool_":
        return bool(value)  # type: ignore[arg-type]
    if isinstance(value, numbers.Integral):
        return int(value)
    if isinstance(value, numbers.Real):
        return float(value)
    return value


def _shown(value: object) -> str:
    """A value in an error message: strings say they are strings (a quoted number in YAML)."""
    if isinstance(value, str):
        return f"the string {value!r}"
    if isinstance(value, array.array):
        return f"array({value.typecode!r}, {value.tolist()!r})"
    return repr(value)


def _f(name: str, default: float, description: str, low: float | None = None, high: float | None = None,
       *, low_open: bool = False, high_open: bool = False, read_only: bool = True) -> ParamSpec:
    return ParamSpec(name, "float", default, description, low, high, low_open, high_open, read_only=read_only)


def _fa(name: str, default: list[float], description: str, low: float | None = None,
        high: float | None = None, *, low_open: bool = False, unset: str = "") -> ParamSpec:
    return ParamSpec(name, "float[]", default, description, low, high, low_open, length=None, unset=unset)


SHARED = "/**"
LOOP_RELIABLE = "loop.reliable"  # the one shared key the node shells read directly (publisher QoS)
# The learning laws and the controller keys each reads, listed here once: `LAW_NAMES` (the
# `law` parameter's choices, `--law`, etilc_ros.laws.LAW_NAMES) is this table's keys, in order.
# Every other controller key is common (law, checkpoint_dir, replay), every other section is read by every run.
_SAMPLING = ("sampling.mode", "sampling.inertia_bound_kgm2")
_ETILC = ("gains.lambda", "gains.gamma1", "gains.gamma2", "gains.gamma3", "gains.eta_bar", "theta0", *_SAMPLING)
LAW_KEYS: dict[str, tuple[str, ...]] = {
    # the paper's laws (13)-(15), (50), (51)-(55), (57)-(60)
    "etilc": (*_ETILC, "gains.mu"),
    "ptype": ("ptype.learning_gain",),
    "rectified": ("gains.lambda", "rectified.gamma4", "rectified.gamma5", "rectified.theta_bar",
                  "rectified.reference_velocity", "rectified.gravity_columns", *_SAMPLING),
    "robust": (*_ETILC, "gains.mu", "robust.gamma4", "robust.nu", "robust.d_bar"),
    # its Remark 3 variants of (14)
    "iteration_domain": _ETILC,
    "time_domain": _ETILC,
    # two classical ILC baselines
    "pdtype": ("feedback.kp", "feedback.kd", "pdtype.learning_p", "pdtype.learning_d"),
    "qfiltered": ("feedback.kp", "feedback.kd", "qfiltered.learning_p", "qfiltered.learning_d",
                  "qfiltered.cutoff_hz", "qfiltered.order"),
}
LAW_NAMES: tuple[str, ...] = tuple(LAW_KEYS)
SIM = "etilc_sim"
CONTROLLER = "etilc_controller"
TRIAL = "etilc_trial_manager"
LAUNCHER = "etilc_launcher"

PAPER_EFFORT_LIMITS_NM = (80.0, 12.0)  # limits.effort_nm: []: about 2.6x and 3x the joint peaks of the paper's run
MAX_TAU_PER_LIMIT = 10.0  # abort.max_tau_nm: 0: this many times the largest effort limit
_PAPER = "[" + ", ".join(f"{v:g}" for v in PAPER_EFFORT_LIMITS_NM) + "]"

SHARED_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("joint_names", "str[]", ["joint1", "joint2"], "Joint names, in the order of every vector"),
    _f("trial.period_s", 5.0, "Trial length T (s)", 0.0, 3600.0, low_open=True),
    _f("trial.dt_s", 0.001, "Sample period of the control loop (s)", 0.0, 0.1, low_open=True),
    # Its range (0, T) depends on trial.period_s: checked in etilc_ros.config.build_shared.
    _f("trial.t_eps_s", 0.6, "t_eps: end of the desired error trajectory, start of J_k (s); in (0, T)"),
    ParamSpec("robot.model", "str", "two_link", "two_link: the paper's arm (robot.link_lengths_m, etilc_sim plant.*); "
              "urdf: any serial arm of revolute joints from robot.urdf_path or robot.description",
              choices=("two_link", "urdf")),
    ParamSpec("robot.urdf_path", "str", "", "robot.model urdf: the URDF file; package://etilc_sim/data/... names one "
              "shipped with etilc, a relative path is taken from the working directory"),
    ParamSpec("robot.description", "str", "", "robot.model urdf: URDF text (a robot_description), used instead of "
              "robot.urdf_path when not empty"),
    ParamSpec("robot.base_link", "str", "", "robot.model urdf: the chain's first link, fixed to the ground"),
    ParamSpec("robot.tip_link", "str", "", "robot.model urdf: the chain's last link; the payload sits in its frame"),
    _fa("robot.link_lengths_m", [1.0, 0.6], "Link lengths l1, l2 (m): kinematics known to every node",
        0.0, None, low_open=True),
    _f("robot.gravity_mps2", 0.0, "Gravity (m/s^2): along -y for two_link (the paper's example has none), "
       "along -z of robot.base_link for urdf", 0.0, 100.0),
    _fa("reference.amplitude_rad", [0.8, 0.5], "q_d,i = offset_i + amplitude_i cos(rate_i t): amplitudes (rad)"),
    _fa("reference.angular_rate_radps", [1.0, 1.5707963267948966], "q_d,i angular rates (rad/s)"),
    _fa("reference.offset_rad", [0.0, 0.0], "q_d,i offsets (rad)"),
    ParamSpec("reference.file", "str", "", "A motion of your own instead of the cosines (the reference.amplitude_rad, "
              "angular_rate_radps and offset_rad are then not used): the `ros2 topic echo --once` YAML of a "
              "trajectory_msgs/msg/JointTrajectory, or a CSV with the header t,<joint names> (s, rad); a relative path "
              "is taken from the config file that sets it, package://etilc_sim/... names a file shipped with etilc, "
              "package://<package>/... one in an ament package's share. "
              "trial.period_s must equal the motion's last time (README, \"Your own motion\"); '' (empty): the cosines"),
    ParamSpec("command.stamped", "bool", True, "true: sensor_msgs/JointState efforts stamped with the state "
              "they answer; false: std_msgs/Float64MultiArray, as a ros2_control effort controller takes"),
    ParamSpec("command.topic", "str", "/etilc/effort_command", "Topic of the effort command"),
    ParamSpec("command.reliable", "str", "auto", "Publish commands reliable (true) or best effort (false); auto: "
              "reliable exactly when command.stamped is false, as forward_command_controller subscribes reliable",
              choices=("auto", "true", "false"), unset="auto: reliable exactly when command.stamped is false"),
    ParamSpec("loop.reliable", "bool", False, "Publish the loop's state, command and /clock reliable and "
              "transient-local with a deep history (etilc_msgs_py.qos.RECORDED_LOOP_QOS), so that a reliable subscriber "
              "(the recorder) gets every sample: etilc launch --record sets it in lockstep; realtime keeps best effort"),
    ParamSpec("state.topic", "str", "/joint_states", "Topic of the arm's sensor_msgs/JointState; joints are taken "
              "by name, the message may carry more joints than joint_names"),
    _f("state.max_stamp_skew_s", 1.0, "A state stamped further than this from the controller's clock is rejected "
       "(it can never define sample 0) (s)", 0.0, None, low_open=True),
    ParamSpec("state.max_age_samples", "int", 2, "Realtime (wall-clock stamps): a state older than this many "
              "samples when the controller takes it is not answered (a newer one is on its way; after a stall the "
              "transport still holds old ones) and counts as a sample without a state (`expired`)", 1, 1000000),
    ParamSpec("arm.driver", "str", "sim", "sim: the launcher starts etilc_sim; external: a driver already on the "
              "domain publishes state.topic and takes command.topic", choices=("sim", "external")),
    ParamSpec("arm.reset", "str", "sim", "How the arm returns to a start pose between iterations: sim (the "
              "simulator's reset service), trigger (the std_srvs/Trigger arm.reset_service), homing (the "
              "controller drives the arm to arm.home_q_rad)", choices=("sim", "trigger", "homing")),
    ParamSpec("arm.reset_service", "str", "", "std_srvs/Trigger service that homes the arm (arm.reset: trigger)"),
    ParamSpec("arm.home_q_rad", "float[]", [], "Home pose of arm.reset: homing (rad), one per joint; [] (none) "
              "for the other arm.reset modes", unset="[]: no home pose (arm.reset: sim or trigger)"),
    _f("arm.homing.kp", 100.0, "Homing PD stiffness (N m/rad)", 0.0, None, low_open=True),
    _f("arm.homing.kd", 20.0, "Homing PD damping (N m s/rad)", 0.0, None),
    _f("arm.homing.max_effort_nm", 20.0, "Largest homing effort per joint (N m)", 0.0, None, low_open=True),
    _f("arm.homing.tolerance_rad", 0.01, "Homing ends when every |q - home| is below this (rad)", 0.0, None,
       low_open=True),
    _f("arm.homing.tolerance_radps", 0.02, "... and every |dq| below this (rad/s)", 0.0, None, low_open=True),
    _f("arm.homing.timeout_s", 10.0, "Homing that takes longer aborts the trial (s)", 0.0, None, low_open=True),
    ParamSpec("arm.gravity_compensated", "bool", False, "true: the driver adds the arm's own gravity torque to "
              "every command (as Franka's FCI does); the controller keeps gravity in its regressor (robot.gravity_mps2 > 0) "
              "and subtracts the URDF's nominal gravity torque G(q) (Pinocchio's computeGeneralizedGravity) from each "
              "command; robot.model urdf only"),
    ParamSpec("arm.idle", "str", "auto", "What the controller commands after an iteration, on abort, at shutdown and "
              "while waiting (arm.driver: external): zero effort, or hold: the URDF's gravity torque the driver does "
              "not add, minus arm.hold.kd dq; auto: hold on an external arm with gravity (robot.gravity_mps2 > 0) "
              "that does not compensate it (arm.gravity_compensated false), else zero",
              choices=("auto", "zero", "hold"),
              unset="auto: hold on an external, gravity-loaded arm whose driver does not compensate gravity, else zero"),
    _f("arm.hold.kd", 10.0, "Damping of arm.idle: hold (N m s/rad)", 0.0, None),
    _fa("limits.effort_nm", [], "Effort limit per joint (N m): every command is clipped to it, a clip makes the "
        f"iteration invalid, and the simulator refuses efforts beyond it; [] (unset): the URDF's limits, or {_PAPER} "
        "for the paper's arm (about 2.6x and 3x the joint peaks of its run)", 0.0, None, low_open=True,
        unset=f"[]: the URDF's effort limits, or {_PAPER} N m for the paper's arm"),
    _f("limits.effort_margin", 0.8, "Before a trial starts, the torque the model needs along the motion (inverse "
       "dynamics with the nominal payload) must stay within this fraction of limits.effort_nm", 0.0, 1.0, low_open=True),
    _fa("limits.position_rad", [], "Position limits checked before a trial starts, [lower_1, upper_1, ..., lower_n, "
        "upper_n] (rad); [] (unset): the URDF's limits, or none for the paper's arm",
        unset="[]: the URDF's position limits, or none for the paper's arm"),
    _f("limits.effort_rate_nm_per_s", 1.0e5, "Largest change of a joint's effort between two commands, per second "
       "of sample period (N m/s); a command beyond it is clipped too", 0.0, None, low_open=True),
    ParamSpec("trial.max_bad_samples", "int", 20, "An iteration with a run of more than this many consecutive "
              "samples without a state, or whose command left more than one sample after its state, is invalid: "
              "its memory is not committed and it is run again", 0, 1000000),
    ParamSpec("trial.max_retries", "int", 3, "Runs of an invalid iteration again before the trial aborts", 0, 1000),
    ParamSpec("abort.max_tau_nm", "float", 0.0, "The controller stops (arm.idle's command) and the trial aborts "
              f"when the law's |tau| exceeds this (N m); 0 (unset): {MAX_TAU_PER_LIMIT:g} times the largest effort "
              "limit (limits.effort_nm)", 0.0, None,
              unset=f"0: {MAX_TAU_PER_LIMIT:g} times the largest of limits.effort_nm"),
)

SIM_PARAMS: tuple[ParamSpec, ...] = (
    _f("plant.p1", 3.4, "Constant parameter p1 of eq. (48) (kg m^2)", 0.0, None, low_open=True),
    _f("plant.p2", 0.2, "Constant parameter p2 of eq. (48) (kg m^2)", 0.0, None),
    _f("plant.p3", 0.15, "Constant parameter p3 of eq. (48) (kg m^2)", 0.0, None, low_open=True),
    ParamSpec("plant.gravity_compensated", "bool", False, "robot.model urdf: the simulated arm is a driver that "
              "adds its links' own gravity torque (the URDF's, no payload) to every command, as Franka's FCI does "
              "(run it with arm.gravity_compensated: true)"),
    _fa("plant.armature_kgm2", [0.0, 0.0], "robot.model urdf: each drive's reflected rotor inertia, added to the "
        "diagonal of M (kg m^2); a URDF has none", 0.0, None),
    _f("payload.mass0_kg", 0.0, "Payload mass at t = 0 (kg)", 0.0, None),
    _f("payload.rate_kgps", 0.3, "k1: payload mass rate (kg/s); 0 makes the payload constant", None, None),
    _f("payload.radius_m", 0.1, "R: vessel radius, I_p = m_p R^2 / 2 (m)", 0.0, None),
    ParamSpec("payload.com_m", "float[]", [0.0, 0.0, 0.0], "robot.model urdf: the payload's centre in the tip link's "
              "frame (m); a disc of radius R about the tip's z axis", length=3),
    _fa("initial_state.q_base_rad", [1.0, 0.8], "q_k(0) = q_base + q_spread r, r ~ U(0, 1) (rad)"),
    _fa("initial_state.q_spread_rad", [0.1, 0.1], "Spread of q_k(0) (rad)", 0.0, None),
    _fa("initial_state.dq_base_radps", [0.0, 0.0], "dq_k(0) = dq_base + dq_spread r (rad/s)"),
    _fa("initial_state.dq_spread_radps", [0.05, 0.05], "Spread of dq_k(0) (rad/s)", 0.0, None),
    _fa("disturbance.amplitude_nm", [0.0, 0.0], "d_k,i = a_i sin(2 pi f t + phase_k,i), |d_k| <= a (N m)",
        0.0, None),
    _f("disturbance.frequency_hz", 0.5, "Disturbance frequency f (Hz)", 0.0, 500.0),
    ParamSpec("integrator.substeps", "int", 1, "RK4 sub-steps per sample (torque held)", 1, 1000),
    ParamSpec("mode", "str", "realtime", "realtime: wall-clock 1/dt loop; lockstep: one step per command",
              choices=("realtime", "lockstep")),
    _f("watchdog_timeout_s", 0.02, "Command zero effort when no command came for this long (s)", 0.0, 10.0,
       low_open=True),
    ParamSpec("reset.mode", "str", "random", "What /etilc_sim/reset does: random (the paper's distribution "
              "for reset.seed, reset.iteration) or given (reset.q_rad, reset.dq_radps)",
              choices=("random", "given"), read_only=False),
    ParamSpec("reset.seed", "int", 0, "Seed of the next random reset", 0, 2**31 - 1, read_only=False),
    ParamSpec("reset.iteration", "int", 0, "Iteration k of the next random reset", 0, 2**31 - 1, read_only=False),
    ParamSpec("reset.q_rad", "float[]", [1.0, 0.8], "Positions of the next given reset (rad)", read_only=False),
    ParamSpec("reset.dq_radps", "float[]", [0.0, 0.0], "Velocities of the next given reset (rad/s)",
              read_only=False),
)

CONTROLLER_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("law", "str", "etilc", "Learning law: the paper's etilc (13)-(15), ptype (50), rectified (51)-(55), "
              "robust (57)-(60); Remark 3's iteration_domain (19) and time_domain (20); the classical "
              "baselines pdtype and qfiltered", choices=LAW_NAMES),
    ParamSpec("theta0", "str", "auto", "theta_{-1} of eq. (14) (every law with a theta), where the learning "
              "starts: zero (the paper's), or model: the URDF's nominal inertial parameters of every link (armature "
              "0); auto: model for "
              "robot.model urdf, zero for two_link (the paper's arm)", choices=("auto", "zero", "model"),
              unset="auto: model for robot.model urdf, zero for the paper's two_link arm"),
    _f("gains.lambda", 5.0, "lambda of eq. (7)", 0.0, None, low_open=True),
    _f("gains.gamma1", 5.0, "gamma1 of eq. (13)", 0.0, None, low_open=True),
    _f("gains.gamma2", 2.0, "gamma2 of eq. (14)", 0.0, None, low_open=True),
    _f("gains.gamma3", 2.0, "gamma3 of eq. (15)", 0.0, None, low_open=True),
    _f("gains.mu", 0.9, "mu of eq. (14), in (0, 1)", 0.0, 1.0, low_open=True, high_open=True),
    _f("gains.eta_bar", 30.0, "eta_bar: saturation bound of eq. (15)", 0.0, None, low_open=True),
    _fa("ptype.learning_gain", [0.9, 0.9], "Gamma of eq. (50), diagonal", 0.0, None),
    _f("rectified.gamma4", 5.0, "gamma4 of eq. (51)", 0.0, None, low_open=True),
    _f("rectified.gamma5", 2.0, "gamma5 of eq. (52)", 0.0, None, low_open=True),
    _f("rectified.theta_bar", 30.0, "Saturation bound of eq. (52) (not given by the paper)", 0.0, None,
       low_open=True),
    ParamSpec("rectified.reference_velocity", "str", "literal", "literal: W_r at (dq_r, ddq_r) as eq. (51) "
              "is printed; filtered: at the Slotine-Li reference velocity", choices=("literal", "filtered")),
    ParamSpec("rectified.gravity_columns", "str", "plant", "g/l1 columns of W_r (55): plant: with the plant's "
              "robot.gravity_mps2 (none for the gravity-free (48)); printed: g = 9.81 m/s^2 as (55) is printed",
              choices=("plant", "printed")),
    _fa("feedback.kp", [100.0, 20.0], "Kp: PD feedback of pdtype and qfiltered, diagonal (N m/rad)", 0.0, None),
    _fa("feedback.kd", [20.0, 4.0], "Kd: PD feedback of pdtype and qfiltered, diagonal (N m s/rad)", 0.0, None),
    _fa("pdtype.learning_p", [10.0, 2.0], "Lp: u_{k+1} = u_k + Lp e_k + Ld de_k, diagonal (N m/rad)", 0.0, None),
    _fa("pdtype.learning_d", [2.0, 0.4], "Ld of pdtype, diagonal (N m s/rad)", 0.0, None),
    _fa("qfiltered.learning_p", [20.0, 4.0], "Lp: u_{k+1} = Q[u_k + Lp e_k + Ld de_k], diagonal (N m/rad)",
        0.0, None),
    _fa("qfiltered.learning_d", [4.0, 0.8], "Ld of qfiltered, diagonal (N m s/rad)", 0.0, None),
    _f("qfiltered.cutoff_hz", 3.0, "Cut-off of the zero-phase Butterworth Q filter (Hz), below the Nyquist rate",
       0.0, None, low_open=True),
    ParamSpec("qfiltered.order", "int", 2, "Order of the Butterworth Q filter (run forward and backward)", 1, 8),
    _f("robust.gamma4", 2.0, "gamma4 of eq. (60) (not given by the paper)", 0.0, None, low_open=True),
    _f("robust.nu", 0.05, "nu: boundary layer of eq. (57) (not given by the paper)", 0.0, None, low_open=True),
    _f("robust.d_bar", 5.0, "Saturation bound of eq. (60) (N m, not given by the paper)", 0.0, None,
       low_open=True),
    ParamSpec("sampling.mode", "str", "implicit", "implicit: sampled error s_bar (docs/deviations.md); "
              "literal: the continuous law at the sample as is", choices=("implicit", "literal")),
    _f("sampling.inertia_bound_kgm2", 0.1, "Lower bound of the smallest eigenvalue of M (kg m^2)", 0.0, None,
       low_open=True),
    ParamSpec("checkpoint_dir", "str", "", "Directory for the memory checkpoint after each iteration "
              "('' = none)"),
    ParamSpec("replay", "bool", False, "Run the memory of checkpoint_dir with learning off: nothing committed, no "
              "checkpoint written (etilc launch --replay)"),
)

TRIAL_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("iterations", "int", 20, "Iterations N of the trial", 1, 100000),
    ParamSpec("first_iteration", "int", 0, "Index k of the trial's first iteration: a run resumed from a checkpoint "
              "of iterations 0..k-1 continues at k (etilc launch sets it from the checkpoint)", 0, 2**31 - 1),
    ParamSpec("seed", "int", 0, "Seed of the random initial states", 0, 2**31 - 1),
    _f("abort.max_j_rad", 50.0, "Abort when J_k exceeds this (rad)", 0.0, None, low_open=True),
    _f("timeout_s", 10.0, "Abort when a node does not answer within this (s)", 0.0, None, low_open=True),
)

LAUNCHER_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("domain_id", "int", 42, "ROS_DOMAIN_ID of a simulated trial", 0, 232),
    ParamSpec("discovery", "str", "localhost", "How the stack's processes find each other: localhost (this host "
              "only), subnet (multicast on the local network: two hosts), static (this host and "
              "etilc_launcher.static_peers)", choices=("localhost", "subnet", "static")),
    ParamSpec("static_peers", "str[]", [], "Addresses of the other hosts (discovery: static), as ROS_STATIC_PEERS",
              unset="[]: none (discovery: localhost or subnet)"),
    _f("startup_timeout_s", 30.0, "How long each side waits for the nodes it needs from the other (s)", 0.0, None,
       low_open=True),
    # Before a realtime trial (--mode auto|realtime) the launcher measures the bare round trip at 1/trial.dt_s
    # (etilc_ros/floor.py); with --mode auto a machine that does not hold the rate runs the trial in lockstep.
    _f("floor.duration_s", 3.0, "How long the launcher measures the bare round trip before a realtime trial (s)",
       0.0, 60.0, low_open=True),
    _f("floor.max_late_fraction", 0.02, "The machine holds the rate when at most this fraction of the bare round "
       "trip's ticks is late (quiet: 0-0.4 %; a host stealing 15 % of the CPU in 1-6 ms bursts: 5-14 %) ...",
       0.0, 1.0),
    _f("floor.max_stall_fraction", 0.5, "... and its longest run of late ticks is shorter than this times "
       "trial.max_bad_samples (0: never holds)", 0.0, 1.0),
)

TABLES: dict[str, tuple[ParamSpec, ...]] = {
    SHARED: SHARED_PARAMS,
    SIM: SIM_PARAMS,
    CONTROLLER: CONTROLLER_PARAMS,
    TRIAL: TRIAL_PARAMS,
    LAUNCHER: LAUNCHER_PARAMS,
}


def flatten(tree: dict[str, object], prefix: str = "") -> dict[str, object]:
    """`{'a': {'b': 1}}` -> `{'a.b': 1}`, as ROS 2 parameter files are read."""
    flat: dict[str, object] = {}
    for key, value in tree.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            flat.update(flatten(value, name + "."))
        else:
            flat[name] = value
    return flat


def defaults(section: str) -> dict[str, ParamValue]:
    return {spec.name: spec.default for spec in TABLES[section]}


_BY_NAME: dict[str, ParamSpec] = {spec.name: spec for table in TABLES.values() for spec in table}


def table_default(name: str) -> Any:
    """The default of the parameter `name` (each name is in one table), as the frozen config
    dataclasses hold it: a list as a tuple. Their field defaults are these, never a second copy."""
    value = _BY_NAME[name].default
    return tuple(value) if isinstance(value, list) else value


def validate_section(section: str, values: dict[str, object]) -> dict[str, ParamValue]:
    """Defaults overlaid with `values`, each checked against the table of `section`."""
    table = {spec.name: spec for spec in TABLES[section]}
    out = defaults(section)
    for key, value in values.items():
        if key not in table:
            known = ", ".join(sorted(table))
            raise ConfigError(f"{section}: unknown key {key!r} (known: {known})")
        out[key] = table[key].validate(value, section)
    return out

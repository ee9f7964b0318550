"""A stand-in for a ros2_control arm: a foreign driver for the end-to-end tests.

What it models of a ros2_control robot. A `controller_manager` loop at a fixed wall-clock rate
(1 kHz; ticks on a fixed grid, each integrates one period under the held effort, then publishes)
with a mock hardware system behind it, a `joint_state_broadcaster` and an effort
`forward_command_controller`:
- like `joint_state_broadcaster`, every tick it publishes `sensor_msgs/JointState` on
  `/joint_states` with the default (reliable, keep-last 10, volatile) QoS, stamped with the node's
  clock, listing *every* joint of the robot, in its own order (not the command order), including a
  joint the controller does not drive (`gripper_finger`, position and velocity 0);
  `effort` is the effort the actuators apply now (as mock hardware mirrors a command to its state);
- like `forward_command_controller`, it takes `std_msgs/Float64MultiArray` on
  `/<controller>/commands` (reliable subscription), values in command-joint order; a message of the
  wrong length is ignored, and the last valid command is held forever (no watchdog); unlike it, a
  command with a non-finite value is dropped too (both kinds counted, and printed as warnings);
- like a driver's homing action, a `std_srvs/Trigger` service moves the arm *near* its home pose
  (never exactly, never quite at rest) and answers while the arm goes on moving under the held
  command.

What it does differently from `etilc_sim`, on purpose (it imports nothing of the project):
its own code for the plant of eq. (48) with its own integrator (semi-implicit Euler with
substeps, not RK4), joint friction the controller does not model (viscous plus a smooth
Coulomb term), plant time that follows the wall clock (a stalled loop integrates the periods it
missed), no trial phases (it never holds the arm waiting for a first command, never zeroes the
effort by itself, knows nothing of iterations or sample indices), other joint names, a reliable
state topic, and options for faults: random extra jitter, dropped states, no home service, a
home service that refuses, and a driver that publishes nothing (its publisher still exists).

`--plant panda`: instead of the two-link arm, a 7-joint Franka Panda with gravity, on Pinocchio's ABA
over franka_description's URDF (`--urdf`, the file etilc ships): 0.1 kg m^2 reflected rotor inertia
per joint (`--armature`, as MuJoCo Menagerie models it), a payload at the flange (`panda_link8`,
5 cm along its z) filling at `--payload-rate` up to `--payload-full-s` (0.3 kg/s for 5 s: 1.5 kg),
viscous friction (`--viscous`, 0.5 N m s/rad), gravity 9.81 m/s^2 along -z of panda_link0, and
with `--gravity-compensated` a driver that adds the URDF links' own gravity torque (no payload)
to every command, as Franka's FCI does. Its JointState lists 9 joints (the two finger joints at
0), it takes 7 efforts on `/effort_controller/commands`; the effort limits are not enforced.

Run: `python -m tests.ros.mock_arm [options] [--ros-args ...]`; `--help` lists the options.
stdout: one `mock_arm: start {json}` line with the settings, one `mock_arm: exit {json}` line
with the counts (and `mock_arm: warning ...` lines for rejected commands).
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import os
import random
import signal
import sys
import time
from array import array
from dataclasses import asdict, dataclass, field
from typing import Sequence

import rclpy
import rclpy.executors
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

# rclcpp's SystemDefaultsQoS (joint_state_broadcaster's publisher, forward_command_controller's
# subscription) resolves to reliable and volatile; written out here, with a keep-last depth of 10,
# so that the profile does not depend on the RMW's defaults.
SYSTEM_DEFAULT_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
COULOMB_SMOOTHING_RADPS = 0.01  # tanh(dq / this): the Coulomb term is 76 % of its size at 0.01 rad/s
WARNINGS_SHOWN = 5  # rejected commands: the first few are printed, then every WARNING_EVERY-th
WARNING_EVERY = 1000


class MockArmError(Exception):
    """A bad option value (the message names the option and its allowed range)."""


# -- the plant ------------------------------------------------------------------------------
@dataclass(frozen=True)
class ArmConstants:
    """The two-link arm of section VI (eq. 48, no gravity) and the friction it adds."""

    p1: float = 3.4
    p2: float = 0.2
    p3: float = 0.15
    l1_m: float = 1.0
    l2_m: float = 0.6
    payload_rate_kgps: float = 0.3  # m_p(t) = k1 t, t since the last home
    payload_full_s: float = math.inf  # the vessel stops filling then: m_p = k1 t_full, dm_p = 0
    vessel_radius_m: float = 0.1  # I_p = m_p R^2 / 2
    viscous_nms_per_rad: float = 0.05
    coulomb_nm: float = 0.02


class TwoLinkPlant:
    """State of the arm (q, dq, payload time) and a semi-implicit Euler integrator.

    The dynamics, eq. (48) plus friction the controller does not model:
        M(q, m_p, I_p) ddq + C(q, dq, m_p) dq + F(q, dm_p, dI_p) dq + b dq + c tanh(dq / eps) = tau,
    with m_p = k1 t, I_p = m_p R^2 / 2 (t since the last home; constant once t reaches `payload_full_s`).
    Each period is `substeps` steps of `dq += h ddq(q, dq); q += h dq` (symplectic Euler).
    """

    def __init__(self, arm: ArmConstants, period_s: float, substeps: int) -> None:
        self.arm = arm
        self.h = period_s / substeps
        self.substeps = substeps
        self.q1 = self.q2 = self.dq1 = self.dq2 = 0.0
        self.payload_t = 0.0

    def place(self, q: Sequence[float], dq: Sequence[float]) -> None:
        """Put the arm at (q, dq) with an empty vessel (payload time 0)."""
        self.q1, self.q2 = float(q[0]), float(q[1])
        self.dq1, self.dq2 = float(dq[0]), float(dq[1])
        self.payload_t = 0.0

    def acceleration(self, q2: float, dq1: float, dq2: float, t: float, tau1: float, tau2: float) -> tuple[float, float]:
        """ddq of eq. (48) with friction, at payload time t (q1 does not enter: no gravity)."""
        a = self.arm
        l1, l2 = a.l1_m, a.l2_m
        k1 = a.payload_rate_kgps
        half_r2 = 0.5 * a.vessel_radius_m * a.vessel_radius_m
        if t < a.payload_full_s:
            mass, mass_rate = k1 * t, k1
        else:
            mass, mass_rate = k1 * a.payload_full_s, 0.0
        inertia, inertia_rate = mass * half_r2, mass_rate * half_r2
        cos2, sin2 = math.cos(q2), math.sin(q2)
        v1 = l1 * l1 + l2 * l2 + 2.0 * l1 * l2 * cos2
        v2 = l2 * l2 + l1 * l2 * cos2
        v3 = l2 * l2  # the paper leaves v3 undefined; its F matrix implies l2^2
        m11 = a.p1 + 2.0 * a.p2 * cos2 + v1 * mass + inertia
        m12 = a.p3 + a.p2 * cos2 + v2 * mass + inertia
        m22 = a.p3 + v3 * mass + inertia
        coupling = (a.p2 + l1 * l2 * mass) * sin2
        coriolis1 = -coupling * dq2 * dq1 - coupling * (dq1 + dq2) * dq2
        coriolis2 = coupling * dq1 * dq1
        f11 = v1 * mass_rate + inertia_rate
        f12 = v2 * mass_rate + inertia_rate
        f22 = v3 * mass_rate + inertia_rate
        rate1 = f11 * dq1 + f12 * dq2
        rate2 = f12 * dq1 + f22 * dq2
        friction1 = a.viscous_nms_per_rad * dq1 + a.coulomb_nm * math.tanh(dq1 / COULOMB_SMOOTHING_RADPS)
        friction2 = a.viscous_nms_per_rad * dq2 + a.coulomb_nm * math.tanh(dq2 / COULOMB_SMOOTHING_RADPS)
        rhs1 = tau1 - coriolis1 - rate1 - friction1
        rhs2 = tau2 - coriolis2 - rate2 - friction2
        det = m11 * m22 - m12 * m12
        return (m22 * rhs1 - m12 * rhs2) / det, (m11 * rhs2 - m12 * rhs1) / det

    def advance(self, tau1: float, tau2: float) -> None:
        """Integrate one period under a constant effort."""
        h = self.h
        for _ in range(self.substeps):
            ddq1, ddq2 = self.acceleration(self.q2, self.dq1, self.dq2, self.payload_t, tau1, tau2)
            self.dq1 += h * ddq1
            self.dq2 += h * ddq2
            self.q1 += h * self.dq1
            self.q2 += h * self.dq2
            self.payload_t += h

    @property
    def positions(self) -> list[float]:
        return [self.q1, self.q2]

    @property
    def velocities(self) -> list[float]:
        return [self.dq1, self.dq2]


PANDA_JOINTS = tuple(f"panda_joint{i}" for i in range(1, 8))
PANDA_EXTRA_JOINTS = ("panda_finger_joint1", "panda_finger_joint2")
PANDA_HOME_RAD = (0.4, 0.0, 0.4, -1.7, 0.5, 2.1, 1.3)  # q_d(0) of config/panda.yaml's reference
PANDA_URDF = os.path.join(os.path.dirname(__file__), "..", "..", "etilc_sim", "data", "panda.urdf")
PANDA_FLANGE = "panda_link8"
PAYLOAD_COM_M = (0.0, 0.0, 0.05)  # in the flange's frame
GRAVITY_MPS2 = 9.81


@dataclass(frozen=True)
class PandaConstants:
    """The Panda plant's own constants (the URDF gives kinematics and the links' inertials)."""

    urdf: str = PANDA_URDF
    armature_kgm2: float = 0.1
    viscous_nms_per_rad: float = 0.5
    payload_rate_kgps: float = 0.3
    payload_full_s: float = 5.0
    vessel_radius_m: float = 0.05
    gravity_compensated: bool = False


class PandaPlant:
    """The Panda on Pinocchio: `M(q, m_p) ddq + h(q, dq, m_p) + b dq = tau (+ G_links(q) when the driver
    compensates)`, M with the armature on its diagonal, m_p = k1 t (t since the last home, constant
    from `payload_full_s`); each period `substeps` symplectic Euler steps, the payload's inertia set
    once per period."""

    def __init__(self, arm: PandaConstants, period_s: float, substeps: int) -> None:
        import numpy as np
        import pinocchio as pin

        self.np, self.pin = np, pin
        self.arm = arm
        self.h = period_s / substeps
        self.substeps = substeps
        self.model = pin.buildModelFromUrdf(arm.urdf)
        self.model.gravity = pin.Motion(np.array([0.0, 0.0, -GRAVITY_MPS2]), np.zeros(3))
        self.model.armature = np.full(self.model.nv, arm.armature_kgm2)
        self.data = self.model.createData()
        self.nominal = self.model.copy()  # the driver's model: the URDF's links, no payload
        self.nominal_data = self.nominal.createData()
        self.last_joint = self.model.nv
        self.link_inertia = self.model.inertias[self.last_joint].copy()
        flange = self.model.frames[self.model.getFrameId(PANDA_FLANGE)].placement
        self.payload_placement = flange * pin.SE3(np.eye(3), np.array(PAYLOAD_COM_M))
        self.n = self.model.nv
        self.q = np.zeros(self.n)
        self.dq = np.zeros(self.n)
        self.payload_t = 0.0
        self._mass_set = -1.0

    def place(self, q: Sequence[float], dq: Sequence[float]) -> None:
        """Put the arm at (q, dq) with an empty vessel (payload time 0)."""
        self.q = self.np.array(q, dtype=float)
        self.dq = self.np.array(dq, dtype=float)
        self.payload_t = 0.0

    def payload_mass(self) -> float:
        a = self.arm
        return a.payload_rate_kgps * min(self.payload_t, a.payload_full_s)

    def _set_payload(self) -> None:
        mass = self.payload_mass()
        if mass == self._mass_set:
            return
        pin, np = self.pin, self.np
        r2 = self.arm.vessel_radius_m ** 2
        disc = pin.Inertia(mass, np.zeros(3), np.diag([mass * r2 / 4.0, mass * r2 / 4.0, mass * r2 / 2.0]))
        self.model.inertias[self.last_joint] = self.link_inertia + self.payload_placement.act(disc)
        self._mass_set = mass

    def driver_gravity(self, q: object) -> object:
        """What a compensating driver adds: the URDF links' own G(q)."""
        return self.pin.computeGeneralizedGravity(self.nominal, self.nominal_data, q)

    def advance(self, tau: Sequence[float]) -> None:
        """Integrate one period under a constant effort."""
        self._set_payload()
        pin, h = self.pin, self.h
        command = self.np.asarray(tau, dtype=float)
        for _ in range(self.substeps):
            applied = command + self.driver_gravity(self.q) if self.arm.gravity_compensated else command
            ddq = pin.aba(self.model, self.data, self.q, self.dq, applied - self.arm.viscous_nms_per_rad * self.dq)
            self.dq = self.dq + h * ddq
            self.q = self.q + h * self.dq
            self.payload_t += h

    @property
    def positions(self) -> list[float]:
        return self.q.tolist()

    @property
    def velocities(self) -> list[float]:
        return self.dq.tolist()


# -- settings ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class MockSettings:
    """Everything the command line sets (validated by `settings_from_args`)."""

    joints: tuple[str, ...] = ("shoulder", "elbow")
    extra_joints: tuple[str, ...] = ("gripper_finger",)
    controller: str = "effort_controller"
    state_topic: str = "/joint_states"
    home_service: str = "/mock_arm/home"
    home_q_rad: tuple[float, ...] = (1.05, 0.85)
    home_spread_rad: float = 0.05
    home_velocity_spread_radps: float = 0.05
    period_s: float = 0.001
    substeps: int = 4
    jitter_us: float = 0.0
    drop: float = 0.0
    seed: int = 0
    executor: str = "events"
    rt_priority: int = 0
    home_service_enabled: bool = True
    home_fails: bool = False
    silent: bool = False
    arm: ArmConstants = field(default_factory=ArmConstants)
    plant: str = "two_link"  # two_link | panda
    panda: PandaConstants = field(default_factory=PandaConstants)

    @property
    def command_topic(self) -> str:
        return f"/{self.controller}/commands"

    @property
    def published_names(self) -> list[str]:
        """joint_state_broadcaster's order is its own: extra joints first, then the driven ones reversed."""
        return [*self.extra_joints, *reversed(self.joints)]


def _names(text: str, option: str, allow_empty: bool) -> tuple[str, ...]:
    names = tuple(n.strip() for n in text.split(",") if n.strip())
    if not names and not allow_empty:
        raise MockArmError(f"{option}: give comma-separated joint names, got {text!r}")
    return names


def _floats(text: str, option: str, count: int) -> tuple[float, ...]:
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        values = ()
    if len(values) != count or not all(math.isfinite(v) for v in values):
        raise MockArmError(f"{option}: give {count} comma-separated finite numbers, got {text!r}")
    return values


def _check(ok: bool, option: str, allowed: str, value: object) -> None:
    if not ok:
        raise MockArmError(f"{option}: allowed {allowed}, got {value!r}")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m tests.ros.mock_arm", description=__doc__.splitlines()[0])
    p.add_argument("--plant", choices=("two_link", "panda"), default="two_link",
                   help="the arm: the two-link arm of (48), or the 7-joint Panda with gravity on Pinocchio")
    p.add_argument("--joints", default=None, help="driven joints, in command order (2 names; panda: 7; "
                   "default shoulder,elbow or panda_joint1..7)")
    p.add_argument("--extra-joints", default=None, help="undriven joints also published ('' for none; default "
                   "gripper_finger or panda_finger_joint1,2)")
    p.add_argument("--gravity-compensated", action="store_true", help="panda: the driver adds the URDF links' "
                   "gravity torque to every command (as Franka's FCI)")
    p.add_argument("--armature", type=float, default=0.1, help="panda: reflected rotor inertia per joint (kg m^2)")
    p.add_argument("--urdf", default=PANDA_URDF, help="panda: the URDF file")
    p.add_argument("--controller", default="effort_controller", help="commands on /<controller>/commands")
    p.add_argument("--state-topic", default="/joint_states")
    p.add_argument("--home-service", default="/mock_arm/home", help="std_srvs/Trigger that homes the arm")
    p.add_argument("--home", default=None, help="home pose q (rad), one value per joint (default 1.05,0.85; "
                   "panda: q_d(0) of config/panda.yaml)")
    p.add_argument("--home-spread", type=float, default=0.05, help="home lands at home + U(-x, x) per joint (rad)")
    p.add_argument("--home-velocity-spread", type=float, default=0.05, help="... with dq = U(-x, x) (rad/s)")
    p.add_argument("--period", type=float, default=0.001, help="loop period (s)")
    p.add_argument("--substeps", type=int, default=4, help="integrator steps per period")
    p.add_argument("--jitter-us", type=float, default=0.0, help="extra random delay U(0, x) of each tick (us)")
    p.add_argument("--drop", type=float, default=0.0, help="fraction of states not published (random, seeded)")
    p.add_argument("--seed", type=int, default=0, help="seed of the home draws, drops and jitter")
    p.add_argument("--executor", choices=("events", "single"), default="events",
                   help="rclpy EventsExecutor or SingleThreadedExecutor (both spun from the one loop thread)")
    p.add_argument("--rt-priority", type=int, default=0, help="SCHED_FIFO priority (0: normal; refusal ignored)")
    p.add_argument("--viscous", type=float, default=None, help="viscous friction (N m s/rad; default 0.05, panda 0.5)")
    p.add_argument("--coulomb", type=float, default=0.02, help="smooth Coulomb friction (N m; two_link)")
    p.add_argument("--payload-rate", type=float, default=0.3, help="payload fill rate k1 (kg/s); 0: no payload")
    p.add_argument("--payload-full-s", type=float, default=None,
                   help="the payload stops growing this long after a home (s; default: never, panda 5 s: 1.5 kg)")
    p.add_argument("--no-home-service", action="store_true", help="fault: offer no home service")
    p.add_argument("--home-fails", action="store_true", help="fault: the home service answers success=false")
    p.add_argument("--silent", action="store_true", help="fault: publish no state at all (the publisher exists)")
    return p


def settings_from_args(own: argparse.Namespace) -> MockSettings:
    panda = own.plant == "panda"
    n = len(PANDA_JOINTS) if panda else 2
    joints = _names(own.joints if own.joints is not None else ",".join(PANDA_JOINTS if panda else ("shoulder", "elbow")),
                    "--joints", allow_empty=False)
    extra = _names(own.extra_joints if own.extra_joints is not None else
                   ",".join(PANDA_EXTRA_JOINTS if panda else ("gripper_finger",)), "--extra-joints", allow_empty=True)
    _check(len(joints) == n, "--joints", f"exactly {n} names (the {own.plant} arm's joints)", own.joints)
    _check(not own.gravity_compensated or panda, "--gravity-compensated", "with --plant panda (the two-link arm "
           "has no gravity)", own.gravity_compensated)
    _check(math.isfinite(own.armature) and own.armature >= 0.0, "--armature", ">= 0 (kg m^2)", own.armature)
    _check(not panda or os.path.isfile(own.urdf), "--urdf", "an existing URDF file", own.urdf)
    viscous = own.viscous if own.viscous is not None else (0.5 if panda else 0.05)
    payload_full_s = own.payload_full_s if own.payload_full_s is not None else (5.0 if panda else math.inf)
    _check(len(set(joints + extra)) == len(joints + extra), "--joints/--extra-joints", "distinct names",
           [*joints, *extra])
    _check(bool(own.controller.strip("/")), "--controller", "a non-empty name", own.controller)
    _check(own.state_topic.startswith("/"), "--state-topic", "an absolute topic name", own.state_topic)
    _check(own.home_service.startswith("/"), "--home-service", "an absolute service name", own.home_service)
    home = _floats(own.home if own.home is not None else ",".join(
        str(v) for v in (PANDA_HOME_RAD if panda else (1.05, 0.85))), "--home", n)
    _check(0.0 <= own.home_spread < 1.0, "--home-spread", "[0, 1) rad", own.home_spread)
    _check(0.0 <= own.home_velocity_spread < 1.0, "--home-velocity-spread", "[0, 1) rad/s", own.home_velocity_spread)
    _check(1e-4 <= own.period <= 0.1, "--period", "[0.0001, 0.1] s", own.period)
    _check(1 <= own.substeps <= 100, "--substeps", "1..100", own.substeps)
    _check(0.0 <= own.jitter_us <= 1e6 * own.period, "--jitter-us", "[0, period] (us)", own.jitter_us)
    _check(0.0 <= own.drop < 1.0, "--drop", "[0, 1)", own.drop)
    _check(0 <= own.rt_priority <= 99, "--rt-priority", "0..99", own.rt_priority)
    for option, value in (("--viscous", viscous), ("--coulomb", own.coulomb), ("--payload-rate", own.payload_rate)):
        _check(math.isfinite(value) and value >= 0.0, option, ">= 0", value)
    _check(payload_full_s > 0.0, "--payload-full-s", "> 0 (s)", payload_full_s)
    arm = ArmConstants(viscous_nms_per_rad=viscous, coulomb_nm=own.coulomb, payload_rate_kgps=own.payload_rate,
                       payload_full_s=payload_full_s)
    panda_arm = PandaConstants(urdf=own.urdf, armature_kgm2=own.armature, viscous_nms_per_rad=viscous,
                               payload_rate_kgps=own.payload_rate, payload_full_s=payload_full_s,
                               gravity_compensated=own.gravity_compensated)
    return MockSettings(
        joints=joints, extra_joints=extra, controller=own.controller.strip("/"), state_topic=own.state_topic,
        home_service=own.home_service, home_q_rad=home, home_spread_rad=own.home_spread,
        home_velocity_spread_radps=own.home_velocity_spread, period_s=own.period, substeps=own.substeps,
        jitter_us=own.jitter_us, drop=own.drop, seed=own.seed, executor=own.executor, rt_priority=own.rt_priority,
        home_service_enabled=not own.no_home_service, home_fails=own.home_fails, silent=own.silent, arm=arm,
        plant=own.plant, panda=panda_arm,
    )


# -- the driver node --------------------------------------------------------------------------
@dataclass
class Counts:
    """What the exit line reports."""

    ticks: int = 0  # loop ticks (each integrates >= 1 period and offers one state)
    periods: int = 0  # periods integrated (> ticks after a stall)
    missed_periods: int = 0
    states_published: int = 0
    states_dropped: int = 0
    commands_taken: int = 0
    commands_rejected: int = 0
    rejected_wrong_length: int = 0
    rejected_non_finite: int = 0
    homes: int = 0
    homes_refused: int = 0


class MockArm(Node):
    """The driver: plant, held command, state publisher, command subscription, home service."""

    def __init__(self, settings: MockSettings, context: rclpy.Context) -> None:
        super().__init__("mock_arm", context=context)
        self.settings = settings
        self.counts = Counts()
        self.plant: TwoLinkPlant | PandaPlant = (
            PandaPlant(settings.panda, settings.period_s, settings.substeps) if settings.plant == "panda"
            else TwoLinkPlant(settings.arm, settings.period_s, settings.substeps))
        seeds = random.Random(settings.seed)
        self.home_rng = random.Random(seeds.getrandbits(64))
        self.drop_rng = random.Random(seeds.getrandbits(64))
        self.jitter_rng = random.Random(seeds.getrandbits(64))
        self.effort: tuple[float, ...] = (0.0,) * len(settings.joints)  # held command: the effort applied now
        self.place_near_home()

        self.order = settings.published_names
        # where each published joint's value comes from: 0, 1 (driven joints) or None (extra, 0)
        self.sources = [settings.joints.index(n) if n in settings.joints else None for n in self.order]
        self.msg = JointState(name=self.order)
        self.state_pub = self.create_publisher(JointState, settings.state_topic, SYSTEM_DEFAULT_QOS)
        self.create_subscription(Float64MultiArray, settings.command_topic, self.on_command, SYSTEM_DEFAULT_QOS)
        if settings.home_service_enabled:
            self.create_service(Trigger, settings.home_service, self.on_home)

    def place_near_home(self) -> tuple[list[float], list[float]]:
        s, rng = self.settings, self.home_rng
        q = [h + rng.uniform(-s.home_spread_rad, s.home_spread_rad) for h in s.home_q_rad]
        dq = [rng.uniform(-s.home_velocity_spread_radps, s.home_velocity_spread_radps) for _ in q]
        self.plant.place(q, dq)
        return q, dq

    # -- commands: forward_command_controller -------------------------------------------------
    def on_command(self, msg: Float64MultiArray) -> None:
        values = msg.data
        n = len(self.settings.joints)
        if len(values) != n:
            self.reject("rejected_wrong_length", f"{len(values)} values, expected {n} ({', '.join(self.settings.joints)})")
            return
        if not all(math.isfinite(v) for v in values):
            self.reject("rejected_non_finite", f"non-finite value in {list(values)}")
            return
        self.effort = tuple(float(v) for v in values)
        self.counts.commands_taken += 1

    def reject(self, reason: str, text: str) -> None:
        c = self.counts
        setattr(c, reason, getattr(c, reason) + 1)
        c.commands_rejected += 1
        if c.commands_rejected <= WARNINGS_SHOWN or c.commands_rejected % WARNING_EVERY == 0:
            say(f"warning command dropped ({reason}, {c.commands_rejected} so far): {text}")

    # -- home: a driver's homing service ------------------------------------------------------
    def on_home(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        if self.settings.home_fails:
            self.counts.homes_refused += 1
            response.success = False
            response.message = "home refused: the arm is not in a state that allows homing (mock --home-fails)"
            return response
        q, dq = self.place_near_home()
        self.counts.homes += 1
        response.success = True
        response.message = f"homed near {list(self.settings.home_q_rad)}: q={q} dq={dq}"
        return response

    # -- the loop: controller_manager's read / update / write ---------------------------------
    def tick(self, periods: int) -> None:
        effort = self.effort
        for _ in range(periods):
            if isinstance(self.plant, PandaPlant):
                self.plant.advance(effort)
            else:
                self.plant.advance(*effort)
        c = self.counts
        c.ticks += 1
        c.periods += periods
        c.missed_periods += periods - 1
        if self.settings.silent:
            return
        if self.settings.drop > 0.0 and self.drop_rng.random() < self.settings.drop:
            c.states_dropped += 1
            return
        p = self.plant
        driven_q, driven_dq, driven_effort = p.positions, p.velocities, effort
        msg = self.msg
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.position = [0.0 if i is None else driven_q[i] for i in self.sources]
        msg.velocity = [0.0 if i is None else driven_dq[i] for i in self.sources]
        msg.effort = [0.0 if i is None else driven_effort[i] for i in self.sources]
        self.state_pub.publish(msg)
        c.states_published += 1


def arm_text(arm: ArmConstants) -> dict[str, float | None]:
    """The constants for the start line (strict JSON: a vessel that never fills up is null)."""
    return {k: (None if v == math.inf else v) for k, v in asdict(arm).items()}


def say(text: str) -> None:
    print(f"mock_arm: {text}", flush=True)


def request_realtime(priority: int) -> str:
    if priority <= 0:
        return "normal"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (PermissionError, OSError) as err:
        return f"normal (SCHED_FIFO {priority} refused: {err.strerror or err})"
    return f"SCHED_FIFO {priority}"


def make_executor(kind: str, context: rclpy.Context) -> rclpy.executors.Executor:
    if kind == "events":
        from rclpy.experimental import EventsExecutor

        return EventsExecutor(context=context)
    return rclpy.executors.SingleThreadedExecutor(context=context)


class Lateness:
    """How late each tick ran after its due time on the grid (natural jitter plus --jitter-us)."""

    def __init__(self) -> None:
        self.samples_us = array("d")  # 8 bytes a tick; the first hour is kept

    def add(self, late_s: float) -> None:
        if len(self.samples_us) < 3_600_000:
            self.samples_us.append(late_s * 1e6)

    def summary(self) -> dict[str, float]:
        if not self.samples_us:
            return {}
        s = sorted(self.samples_us)

        def at(fraction: float) -> float:
            return round(s[min(len(s) - 1, int(fraction * len(s)))], 1)

        return {"median_us": at(0.5), "p99_us": at(0.99), "p999_us": at(0.999), "max_us": round(s[-1], 1)}


def run(settings: MockSettings, ros_args: list[str]) -> int:
    scheduling = request_realtime(settings.rt_priority)  # before rclpy starts threads (they inherit it)
    stop: list[int] = []

    def on_signal(signum: int, frame: object) -> None:
        stop.append(signum)

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    context = rclpy.Context()
    rclpy.init(args=["mock_arm", *ros_args], context=context, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    executor = None
    lateness = Lateness()
    started = time.monotonic()
    try:
        node = MockArm(settings, context)
        executor = make_executor(settings.executor, context)
        executor.add_node(node)
        say("start " + json.dumps({
            "node": node.get_fully_qualified_name(),
            "state_topic": settings.state_topic, "state_qos": "reliable, keep_last 10, volatile",
            "published_names": settings.published_names,
            "command_topic": settings.command_topic, "command_qos": "reliable, keep_last 10, volatile",
            "command_names": list(settings.joints),
            "home_service": settings.home_service if settings.home_service_enabled else None,
            "home_fails": settings.home_fails, "silent": settings.silent,
            "home_q_rad": list(settings.home_q_rad), "home_spread_rad": settings.home_spread_rad,
            "home_velocity_spread_radps": settings.home_velocity_spread_radps,
            "period_s": settings.period_s, "substeps": settings.substeps, "integrator": "semi-implicit Euler",
            "jitter_us": settings.jitter_us, "drop": settings.drop, "seed": settings.seed,
            "executor": settings.executor, "scheduling": scheduling, "arm": arm_text(settings.arm),
            "plant": settings.plant, "panda": asdict(settings.panda) if settings.plant == "panda" else None,
            "start_q_rad": node.plant.positions, "start_dq_radps": node.plant.velocities,
        }))
        gc.collect()
        gc.freeze()
        started = time.monotonic()
        period = settings.period_s
        jitter_s = settings.jitter_us * 1e-6
        index = 0  # grid index of the last tick
        due = started + period
        run_at = due + (node.jitter_rng.uniform(0.0, jitter_s) if jitter_s > 0.0 else 0.0)
        while not stop and context.ok():
            remaining = run_at - time.monotonic()
            if remaining > 0.0:
                executor.spin_once(timeout_sec=remaining)
                continue
            now = time.monotonic()
            lateness.add(now - due)
            reached = int((now - started) / period)  # periods of wall time since the start
            periods = max(1, reached - index)
            index += periods
            node.tick(periods)
            due = started + (index + 1) * period
            run_at = due + (node.jitter_rng.uniform(0.0, jitter_s) if jitter_s > 0.0 else 0.0)
    except rclpy.executors.ExternalShutdownException:
        pass
    finally:
        elapsed = time.monotonic() - started
        if node is not None:
            c = node.counts
            say("exit " + json.dumps({
                **asdict(c), "elapsed_s": round(elapsed, 3),
                "states_per_s": round(c.states_published / elapsed, 1) if elapsed > 0 else 0.0,
                "ticks_per_s": round(c.ticks / elapsed, 1) if elapsed > 0 else 0.0,
                "lateness": lateness.summary(), "signal": stop[0] if stop else None,
                "final_q_rad": node.plant.positions, "final_effort": list(node.effort),
            }))
        if executor is not None:
            executor.shutdown()
        if node is not None:
            node.destroy_node()
        if context.ok():
            rclpy.shutdown(context=context)
    return 0


def split_argv(argv: Sequence[str]) -> tuple[list[str], list[str]]:
    argv = list(argv)
    if "--ros-args" in argv:
        i = argv.index("--ros-args")
        return argv[:i], argv[i:]
    return argv, []


def main(argv: Sequence[str] | None = None) -> int:
    own_argv, ros_args = split_argv(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    own = parser.parse_args(own_argv)
    try:
        settings = settings_from_args(own)
    except MockArmError as err:
        print(f"mock_arm: error: {err}", file=sys.stderr, flush=True)
        return 2
    return run(settings, ros_args)


if __name__ == "__main__":
    raise SystemExit(main())

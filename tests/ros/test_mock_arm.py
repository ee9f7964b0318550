"""The stand-in ros2_control arm (tests/ros/mock_arm.py) behaves as its docstring says.

Its plant is checked offline against the simulator's eq. (48); its ROS face by starting it as a
process on the test's domain and talking to it from a probe node of the test's own.
"""

from __future__ import annotations

import json
import math
import os
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator

import numpy as np
import pinocchio as pin
import pytest
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from etilc_ros.config import load_config
from etilc_sim.payload import PayloadProfile
from etilc_sim.two_link import TwoLinkArm
from tests.ros.conftest import REPO, Procs
from tests.ros.probe import TestNode
from tests.ros.mock_arm import PANDA_HOME_RAD, ArmConstants, PandaConstants, PandaPlant, TwoLinkPlant

RELIABLE = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)
COMMANDS = "/effort_controller/commands"
HOME = (1.05, 0.85)


class MockProcess:
    """The mock as a process; a thread keeps reading its stdout (so the pipe never fills)."""

    def __init__(self, procs: Procs, *args: str) -> None:
        self.proc = procs.start(sys.executable, "-m", "tests.ros.mock_arm", *args)
        self.lines: list[str] = []
        self.reader = threading.Thread(target=self._read, daemon=True)
        self.reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.append(line.rstrip("\n"))

    def line(self, tag: str) -> dict[str, object] | None:
        for text in self.lines:
            if text.startswith(f"mock_arm: {tag} "):
                return json.loads(text.split(" ", 2)[2])
        return None

    def wait_started(self, timeout: float = 15.0) -> dict[str, object]:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and self.proc.poll() is None:
            start = self.line("start")
            if start is not None:
                return start
            time.sleep(0.02)
        raise AssertionError("mock_arm did not start:\n" + "\n".join(self.lines))

    def stop(self, sig: int = signal.SIGINT) -> tuple[int, dict[str, object]]:
        """End it by PID; return its exit status and the counts of its exit line."""
        os.kill(self.proc.pid, sig)
        try:
            status = self.proc.wait(timeout=10.0)
        except subprocess.TimeoutExpired:
            os.kill(self.proc.pid, signal.SIGKILL)
            self.proc.wait(timeout=5.0)
            raise AssertionError("mock_arm did not end on signal " + str(sig)) from None
        self.reader.join(timeout=5.0)
        counts = self.line("exit")
        assert counts is not None, "\n".join(self.lines)
        assert not any("Traceback" in text for text in self.lines), "\n".join(self.lines)
        return status, counts


class Probe(TestNode):
    """Reads states, sends commands, calls home."""

    def __init__(self, domain_id: int, state_topic: str = "/joint_states") -> None:
        super().__init__(domain_id, "mock_arm_probe", spin_step_s=0.02)
        self.states: list[JointState] = []
        self.node.create_subscription(JointState, state_topic, self.states.append, RELIABLE)
        self.command_pub = self.node.create_publisher(Float64MultiArray, COMMANDS, RELIABLE)

    def spin_for(self, seconds: float) -> None:
        self.spin_until(lambda: False, timeout=seconds)

    def first_state(self) -> JointState:
        assert self.spin_until(lambda: len(self.states) > 0, timeout=10.0), "no state on /joint_states"
        return self.states[-1]

    def send(self, values: list[float]) -> None:
        assert self.spin_until(lambda: self.command_pub.get_subscription_count() > 0, timeout=10.0), \
            "no subscriber for " + COMMANDS
        self.command_pub.publish(Float64MultiArray(data=values))


@pytest.fixture
def probe(domain_id: int) -> Iterator[Probe]:
    p = Probe(domain_id)
    try:
        yield p
    finally:
        p.close()


def by_name(msg: JointState, field: str) -> dict[str, float]:
    return dict(zip(msg.name, getattr(msg, field)))


# -- offline: the plant ----------------------------------------------------------------------
def test_plant_without_friction_is_eq_48_as_the_simulator_has_it() -> None:
    """Friction off, the mock's acceleration equals etilc_sim's at random states (own code, same model)."""
    plant = TwoLinkPlant(ArmConstants(viscous_nms_per_rad=0.0, coulomb_nm=0.0), 0.001, 4)
    sim_arm = TwoLinkArm()
    rng = np.random.default_rng(7)
    for _ in range(50):
        q1, q2, dq1, dq2, tau1, tau2 = rng.uniform(-3.0, 3.0, 6)
        t = float(rng.uniform(0.0, 5.0))
        mine = plant.acceleration(q2, dq1, dq2, t, tau1, tau2)
        theirs = sim_arm.acceleration(t, np.array([q1, q2]), np.array([dq1, dq2]), np.array([tau1, tau2]))
        np.testing.assert_allclose(mine, theirs, rtol=1e-12, atol=1e-12)


def test_a_full_vessel_is_a_constant_payload() -> None:
    """--payload-full-s: past it, the plant is the simulator's arm with m_p = k1 t_full and no F term."""
    plant = TwoLinkPlant(ArmConstants(viscous_nms_per_rad=0.0, coulomb_nm=0.0, payload_full_s=2.0), 0.001, 4)
    constant = TwoLinkArm(payload=PayloadProfile(mass0_kg=0.6, rate_kgps=0.0))
    growing = TwoLinkArm()
    q, dq, tau = np.array([0.3, 0.9]), np.array([0.4, -0.7]), np.array([1.0, 0.5])
    np.testing.assert_allclose(plant.acceleration(0.9, 0.4, -0.7, 3.5, 1.0, 0.5), constant.acceleration(3.5, q, dq, tau),
                               rtol=1e-12)
    np.testing.assert_allclose(plant.acceleration(0.9, 0.4, -0.7, 1.5, 1.0, 0.5), growing.acceleration(1.5, q, dq, tau),
                               rtol=1e-12)


def test_friction_is_the_viscous_and_smooth_coulomb_torque_the_simulator_lacks() -> None:
    """M (ddq_with - ddq_without) = -(b dq + c tanh(dq / 0.01)), with M the simulator's mass matrix."""
    with_friction = TwoLinkPlant(ArmConstants(viscous_nms_per_rad=0.05, coulomb_nm=0.02), 0.001, 4)
    without = TwoLinkPlant(ArmConstants(viscous_nms_per_rad=0.0, coulomb_nm=0.0), 0.001, 4)
    sim_arm = TwoLinkArm()
    for q2, dq1, dq2, t in ((0.8, 0.3, -0.2, 1.0), (2.0, -0.004, 0.01, 4.0), (-1.0, 0.0, 1.5, 0.0)):
        difference = np.subtract(with_friction.acceleration(q2, dq1, dq2, t, 0.4, -0.1),
                                 without.acceleration(q2, dq1, dq2, t, 0.4, -0.1))
        torque = sim_arm.mass_matrix(np.array([0.0, q2]), t) @ difference
        expected = [-(0.05 * v + 0.02 * math.tanh(v / 0.01)) for v in (dq1, dq2)]
        np.testing.assert_allclose(torque, expected, rtol=1e-9, atol=1e-12)


def test_the_panda_stand_in_is_the_simulators_panda_and_its_driver_adds_the_urdfs_gravity() -> None:
    """--plant panda, its own model from the URDF (Pinocchio directly): no friction, an empty vessel,
    the acceleration is etilc_sim's Panda's (config/panda.yaml); with --gravity-compensated the driver
    adds the URDF's G(q), the controller's nominal gravity, so that zero effort holds the unloaded arm
    still, while the plain stand-in falls."""
    config = load_config([REPO / "config" / "panda.yaml"], {"etilc_sim": {"payload.rate_kgps": 0.0}})
    sim_arm = config.sim.arm
    plant = PandaPlant(PandaConstants(viscous_nms_per_rad=0.0, payload_rate_kgps=0.0), 0.004, 4)
    rng = np.random.default_rng(19)
    for _ in range(5):
        q, dq, tau = rng.uniform(-1.0, 1.0, 7), rng.uniform(-1.0, 1.0, 7), rng.uniform(-5.0, 5.0, 7)
        plant.place(q, dq)
        plant._set_payload()
        mine = pin.aba(plant.model, plant.data, q, dq, tau)
        np.testing.assert_allclose(mine, sim_arm.acceleration(0.0, q, dq, tau), rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(plant.driver_gravity(q), config.shared.nominal_gravity().torque(q), atol=1e-9)
    drift = {}
    for compensated in (True, False):
        arm = PandaPlant(PandaConstants(payload_rate_kgps=0.0, gravity_compensated=compensated), 0.004, 4)
        arm.place(PANDA_HOME_RAD, [0.0] * 7)
        for _ in range(250):  # 1 s at zero effort
            arm.advance([0.0] * 7)
        drift[compensated] = float(np.max(np.abs(np.subtract(arm.positions, PANDA_HOME_RAD))))
    assert drift[True] < 1e-9 and drift[False] > 0.5, drift


def kinetic_energy(plant: TwoLinkPlant) -> float:
    """0.5 dq' M dq with the simulator's M of an arm without payload."""
    dq = np.array([plant.dq1, plant.dq2])
    empty = TwoLinkArm(payload=PayloadProfile(rate_kgps=0.0))
    return 0.5 * float(dq @ empty.mass_matrix(np.array([plant.q1, plant.q2]), plant.payload_t) @ dq)


def test_integrator_keeps_the_energy_of_a_free_arm_and_friction_takes_it() -> None:
    """No payload, no effort: semi-implicit Euler keeps the kinetic energy (to 1e-5 over 2 s);
    friction makes it fall; the payload clock advances one period per `advance`."""
    free = TwoLinkPlant(ArmConstants(viscous_nms_per_rad=0.0, coulomb_nm=0.0, payload_rate_kgps=0.0), 0.001, 4)
    rubbing = TwoLinkPlant(ArmConstants(payload_rate_kgps=0.0), 0.001, 4)
    for p in (free, rubbing):
        p.place((1.0, 0.8), (0.5, -0.3))
    e0 = kinetic_energy(free)
    energies = []
    for _ in range(2000):
        free.advance(0.0, 0.0)
        rubbing.advance(0.0, 0.0)
        energies.append(kinetic_energy(rubbing))
    assert abs(kinetic_energy(free) / e0 - 1.0) < 1e-5
    assert energies[-1] < 0.9 * e0
    assert all(b <= a + 1e-12 for a, b in zip(energies, energies[1:]))
    assert free.payload_t == pytest.approx(2.0)


# -- the process -----------------------------------------------------------------------------
@pytest.mark.ros
def test_names_qos_commands_held_and_bad_commands_dropped(procs: Procs, probe: Probe) -> None:
    mock = MockProcess(procs)
    start = mock.wait_started()
    assert start["published_names"] == ["gripper_finger", "elbow", "shoulder"]
    first = probe.first_state()
    assert list(first.name) == ["gripper_finger", "elbow", "shoulder"]  # every joint, not the command order
    assert by_name(first, "position")["gripper_finger"] == 0.0 and by_name(first, "velocity")["gripper_finger"] == 0.0
    assert by_name(first, "effort") == {"gripper_finger": 0.0, "elbow": 0.0, "shoulder": 0.0}

    publishers = probe.node.get_publishers_info_by_topic("/joint_states")
    subscribers = probe.node.get_subscriptions_info_by_topic(COMMANDS)
    assert [p.qos_profile.reliability for p in publishers] == [ReliabilityPolicy.RELIABLE]
    assert [s.qos_profile.reliability for s in subscribers] == [ReliabilityPolicy.RELIABLE]

    probe.send([0.7, -0.3])  # [shoulder, elbow]
    assert probe.spin_until(lambda: by_name(probe.states[-1], "effort") == {"gripper_finger": 0.0, "elbow": -0.3,
                                                                            "shoulder": 0.7})
    applied_from = len(probe.states)
    probe.spin_for(0.3)
    held = probe.states[applied_from:]
    assert len(held) > 10
    assert all(by_name(m, "effort")["shoulder"] == 0.7 and by_name(m, "effort")["elbow"] == -0.3 for m in held)
    assert by_name(held[-1], "position")["shoulder"] != by_name(first, "position")["shoulder"]  # it moves

    probe.send([math.nan, 1.0])
    probe.send([1.0, 2.0, 3.0])
    probe.send([math.inf, 0.0])
    probe.send([])
    sent_bad_at = len(probe.states)
    probe.spin_for(0.3)
    after = probe.states[sent_bad_at:]
    assert len(after) > 10
    assert all(by_name(m, "effort")["shoulder"] == 0.7 and by_name(m, "effort")["elbow"] == -0.3 for m in after)

    status, counts = mock.stop(signal.SIGINT)
    assert status == 0
    assert counts["commands_taken"] == 1
    assert (counts["rejected_non_finite"], counts["rejected_wrong_length"], counts["commands_rejected"]) == (2, 2, 4)
    assert counts["final_effort"] == [0.7, -0.3]  # held to the end: no watchdog
    assert sum("warning command dropped" in line for line in mock.lines) == 4


@pytest.mark.ros
def test_home_lands_near_not_at_the_home_pose(procs: Procs, probe: Probe) -> None:
    mock = MockProcess(procs, "--seed", "3")
    mock.wait_started()
    probe.first_state()
    poses = []
    for _ in range(2):
        response = probe.call("/mock_arm/home")
        assert response.success, response.message
        found = re.search(r"q=\[([^\]]*)\] dq=\[([^\]]*)\]", response.message)
        assert found, response.message
        q = [float(v) for v in found.group(1).split(",")]
        dq = [float(v) for v in found.group(2).split(",")]
        assert all(abs(a - h) <= 0.05 for a, h in zip(q, HOME)), q
        assert q != list(HOME)
        assert all(abs(v) <= 0.05 for v in dq) and any(v != 0.0 for v in dq), dq
        wanted = len(probe.states) + 6
        assert probe.spin_until(lambda n=wanted: len(probe.states) >= n)
        state = by_name(probe.states[wanted - 1], "position")
        # a few ms later: still within 0.05 of home (plus the drift at <= 0.05 rad/s), not at it
        assert all(abs(state[n] - h) <= 0.055 for n, h in zip(("shoulder", "elbow"), HOME)), state
        assert (state["shoulder"], state["elbow"]) != HOME
        poses.append(q)
    assert poses[0] != poses[1]  # a new draw each time
    status, counts = mock.stop(signal.SIGTERM)
    assert status == 0 and counts["homes"] == 2


@pytest.mark.ros
def test_drop_publishes_fewer_states_than_ticks_and_joints_follow_the_option(procs: Procs, probe: Probe) -> None:
    mock = MockProcess(procs, "--drop", "0.5", "--seed", "1", "--joints", "hip,knee", "--extra-joints", "")
    mock.wait_started()
    first = probe.first_state()
    assert list(first.name) == ["knee", "hip"]
    assert probe.spin_until(lambda: len(probe.states) >= 500, timeout=20.0)
    status, counts = mock.stop()
    assert status == 0
    # Whatever the machine's speed: every tick publishes or drops, and about half are dropped
    # (500 states received means about 1000 ticks: 0.4-0.6 is six standard deviations wide).
    assert counts["states_published"] + counts["states_dropped"] == counts["ticks"]
    assert counts["states_published"] >= 500
    assert 0.4 < counts["states_dropped"] / counts["ticks"] < 0.6
    assert len(probe.states) <= counts["states_published"] < counts["ticks"]


@pytest.mark.ros
def test_fault_options_silent_refusing_home_and_no_home_service(procs: Procs, probe: Probe) -> None:
    silent = MockProcess(procs, "--silent", "--home-fails")
    absent = MockProcess(procs, "--no-home-service", "--state-topic", "/other_states", "--controller", "other",
                         "--ros-args", "-r", "__node:=other_arm")
    silent.wait_started()
    absent.wait_started()
    response = probe.call("/mock_arm/home")
    assert not response.success and "refused" in response.message
    assert probe.spin_until(lambda: ("other_arm", "/") in probe.node.get_node_names_and_namespaces())
    assert probe.spin_until(lambda: bool(probe.node.get_publishers_info_by_topic("/joint_states")))
    probe.spin_for(0.5)
    assert probe.states == []  # a publisher, and never a state
    services = dict(probe.node.get_service_names_and_types_by_node("other_arm", "/"))
    assert "/mock_arm/home" not in services
    assert services  # the node's own parameter services were seen, so the list is not just late
    for mock in (silent, absent):
        status, counts = mock.stop()
        assert status == 0
    assert silent.line("exit")["states_published"] == 0 and silent.line("exit")["homes_refused"] == 1
    assert absent.line("exit")["states_published"] > 0

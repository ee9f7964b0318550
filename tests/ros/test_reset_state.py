"""The reset's new initial state as a message (`/etilc_sim/reset_state`), not in the answer's text.

The simulator latches it (transient local) before its reset answers, stamped so that the
states stamped from then on show it; the trial manager takes q0 from it, ignores a former reset's
(latched, older than any state it saw before asking), and starts the controller only on a state
stamped from then on that shows q0.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from sensor_msgs.msg import JointState

from etilc_msgs_py import names
from etilc_msgs_py.convert import joint_state, stamp_to_ns
from etilc_msgs_py.qos import LOOP_QOS, RESET_STATE_QOS
from etilc_ros.config import load_config
from etilc_ros.nodes.trial_manager import TrialManagerNode
from tests.ros.conftest import REPO, Procs, node
from tests.ros.probe import TestNode, stack_node

JOINTS = ["joint1", "joint2"]
DT_NS = 1_000_000


def test_the_simulator_latches_the_reset_state_before_it_answers(procs: Procs, domain_id: int) -> None:
    procs.start(*node("sim", "-p", "etilc_sim:mode:=lockstep", "-p", "etilc_sim:reset.seed:=3",
                      "-p", "etilc_sim:reset.iteration:=2"))
    probe = TestNode(domain_id, "reset_probe")
    try:
        states: list[JointState] = []
        probe.node.create_subscription(JointState, names.JOINT_STATES, states.append, LOOP_QOS)
        assert probe.spin_until(lambda: bool(states))
        held_ns = stamp_to_ns(states[-1].header.stamp)
        answer = probe.call(names.SIM_RESET)
        assert answer.success
        latched: list[JointState] = []  # a late joiner: subscribed after the answer
        probe.node.create_subscription(JointState, names.SIM_RESET_STATE, latched.append, RESET_STATE_QOS)
        assert probe.spin_until(lambda: bool(latched))
        reset = latched[0]
        q0, dq0 = load_config([REPO / "config" / "paper.yaml"]).sim.initial_state.draw(3, 2)
        assert list(reset.name) == JOINTS
        assert list(reset.position) == q0.tolist() and list(reset.velocity) == dq0.tolist()
        assert list(reset.effort) == [0.0, 0.0]
        stamp_ns = stamp_to_ns(reset.header.stamp)
        assert stamp_ns == held_ns + DT_NS  # lockstep: the new state's own stamp, one sample on
        states.clear()
        assert probe.spin_until(lambda: any(stamp_to_ns(s.header.stamp) >= stamp_ns for s in states))
        shown = next(s for s in states if stamp_to_ns(s.header.stamp) >= stamp_ns)
        assert list(shown.position) == q0.tolist() and stamp_to_ns(shown.header.stamp) == stamp_ns
    finally:
        probe.close()


def state(stamp_ns: int, q: list[float]) -> JointState:
    return joint_state(stamp_ns, JOINTS, np.array(q), np.zeros(2))


def controller_link(link: str) -> DiagnosticArray:
    """The controller's /diagnostics as the trial manager reads them: its link to the arm."""
    values = [KeyValue(key="link", value=link), KeyValue(key="states", value="1")]
    return DiagnosticArray(status=[DiagnosticStatus(name=names.CONTROLLER_NODE, values=values)])


def test_the_trial_manager_takes_q0_from_this_resets_state_only(domain_id: int) -> None:
    """Driven by hand (no executor): the service answers are handed in as the timer would. Nothing
    is reset before the controller says it is linked to the arm both ways."""
    with stack_node(TrialManagerNode, domain_id) as tm:
        old_q, new_q, seen_ns = [0.5, 0.4], [1.1, 0.7], 9_000 * DT_NS
        tm.state = "running"
        tm.wait_for_state("arm")
        tm.on_joint_state(state(seen_ns, old_q))  # the arm is there, but the controller has not said it hears it
        assert tm.waiting_for == "link" and tm.iteration is None and tm.pending is None
        tm.on_diagnostics(controller_link("no publisher of /joint_states is matched with the controller's "
                                          "subscription yet"))
        assert tm.waiting_for == "link" and tm.iteration is None and tm.pending is None
        tm.on_diagnostics(controller_link("ok"))  # linked both ways: iteration k begins with the reset
        assert tm.waiting_for == "" and tm.iteration is not None and tm.pending is not None
        tm.on_reset_state(state(seen_ns - 500 * DT_NS, old_q))  # a former reset's, latched, delivered late
        tm.pending = None
        tm.after_params(SimpleNamespace(results=[SimpleNamespace(successful=True, reason="")] * 3))
        assert tm.pending is not None and tm.pending.what == names.SIM_RESET
        tm.pending = None
        tm.after_reset(SimpleNamespace(success=True, message="given: q0=[9.0, 9.0] dq0=[0.0, 0.0]"))  # not read
        assert tm.waiting_for == "reset state" and tm.iteration.q0 is None
        assert tm.no_state_reason().startswith(f"{names.SIM_NODE} did not publish its new initial state on "
                                               f"{names.SIM_RESET_STATE}")
        tm.on_joint_state(state(seen_ns, old_q))  # the held state before the reset: q0 is not known yet
        assert tm.waiting_for == "reset state"
        tm.on_reset_state(state(seen_ns + DT_NS, new_q))  # this reset's
        assert tm.iteration.q0.tolist() == new_q and tm.iteration.reset_stamp_ns == seen_ns + DT_NS
        tm.on_joint_state(state(seen_ns, new_q))  # stamped before the reset, whatever it shows
        tm.on_joint_state(state(seen_ns + DT_NS, [1.1, 0.7 + 1e-9]))  # not q0
        assert tm.waiting_for == "reset state" and tm.pending is None
        tm.on_joint_state(state(seen_ns + DT_NS, new_q))
        assert tm.waiting_for == "" and tm.pending is not None and tm.pending.what == names.CONTROLLER_START


def test_a_lost_answer_to_the_reset_is_asked_again_and_the_start_is_not(domain_id: int, monkeypatch) -> None:
    """rmw_fastrtps drops a response its server cannot deliver yet: the simulator's reset (which
    may be repeated) is sent again after RESEND_S, the controller's start (which may not) once."""
    import time

    from rclpy.task import Future

    from etilc_ros.nodes import trial_manager as module

    monkeypatch.setattr(module, "RESEND_S", 0.05)
    with stack_node(TrialManagerNode, domain_id) as tm:
        sent: list[Future] = []

        def send() -> Future:
            sent.append(Future())  # never answered
            return sent[-1]

        answers: list[object] = []
        tm.request(send, lambda: True, names.SIM_NODE, names.SIM_RESET, answers.append, repeatable=True)
        assert len(sent) == 1
        tm.send_pending()
        assert len(sent) == 1  # not yet: RESEND_S has not passed
        time.sleep(0.1)
        tm.send_pending()
        assert len(sent) == 2 and tm.pending is not None and tm.pending.future is sent[1]
        sent[1].set_result("answered")
        tm.state = "running"
        tm.on_timer()
        assert answers == ["answered"] and tm.pending is None

        tm.request(send, lambda: True, names.CONTROLLER_NODE, names.CONTROLLER_START, answers.append)
        time.sleep(0.1)
        tm.send_pending()
        assert len(sent) == 3  # the start is sent once
        # the simulator's two requests of a reset are repeatable, the controller's start is not
        tm.iteration = None
        tm.controller_link = "ok"
        tm.wait_for_state("arm")
        tm.on_joint_state(state(5 * DT_NS, [0.5, 0.4]))
        assert tm.pending is not None and tm.pending.repeatable  # the reset parameters
        tm.pending = None
        tm.after_params(SimpleNamespace(results=[SimpleNamespace(successful=True, reason="")] * 3))
        assert tm.pending is not None and tm.pending.what == names.SIM_RESET and tm.pending.repeatable
        tm.pending = None
        tm.start_controller()
        assert tm.pending is not None and not tm.pending.repeatable

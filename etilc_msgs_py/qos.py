"""QoS profiles of the contract.

The 1 kHz loop is best effort with a short queue. Reliable publishing cost about 120 us per
message here (best effort: about 28 us), a large part of the 1 ms budget, and a retransmitted
sample would be late anyway. In lockstep a lost message is recovered: the simulator republishes
an unanswered state after a timeout that follows the round trip (10-20 ms) and the controller
answers a repeated state again. A long queue would only deliver stale samples. Reports are transient-local so that a late joiner
(`ros2 topic echo`, the recorder) still gets the iterations already finished.

A recorded lockstep run (`loop.reliable`, set by `etilc launch --record` in lockstep) publishes the
loop's topics with `RECORDED_LOOP_QOS` instead: reliable, transient-local, a deep history. DDS
then resends what a starved recorder missed (and replays the history to a recorder the
publisher matched late), so the bag is complete; the loop's own best-effort, volatile
subscriptions still match and see no difference. Realtime keeps best effort: a reliable publish
costs several times a best-effort one, and a late sample is useless to the loop.
"""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

LOOP_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.BEST_EFFORT,
    durability=DurabilityPolicy.VOLATILE,
)
# What the loop's own nodes subscribe with: the newest sample only. The loop answers the newest
# state (and applies the newest command); after a stall an older one waiting behind it is
# useless, and answering a backlog one by one at the rate new samples arrive would keep the loop
# behind for good (issue 21: a 1.5 s SIGSTOP of the controller). Depth 1 drops what is
# superseded; the loop counts the samples it never saw (`missing`).
LOOP_SUBSCRIPTION_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.BEST_EFFORT,
    durability=DurabilityPolicy.VOLATILE,
)
CLOCK_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
REPORT_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1000,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
RESET_STATE_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)  # latched: the state the simulator holds the arm at since its last reset
REFERENCE_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)  # latched: the motion in use, published once by the trial manager, for any later subscriber
DIAGNOSTICS_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)

COMMAND_RELIABLE_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)  # rclcpp's SystemDefaultsQoS as forward_command_controller subscribes with it


def command_qos(reliable: bool, recorded: bool = False) -> QoSProfile:
    """The command publisher's QoS: `command.reliable` (a best-effort subscriber matches either);
    `RECORDED_LOOP_QOS` with `loop.reliable` (`recorded`), which a reliable subscriber matches too."""
    if recorded:
        return RECORDED_LOOP_QOS
    return COMMAND_RELIABLE_QOS if reliable else LOOP_QOS


#: Samples a `loop.reliable` publisher keeps for resending: 10 s at 1 kHz (lockstep runs 2-15x
#: real time, so 0.7-5 s of a starved recorder). Allocated as samples are written, not up front.
RECORDED_LOOP_DEPTH = 10000
RECORDED_LOOP_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=RECORDED_LOOP_DEPTH, reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)


def loop_qos(recorded: bool = False) -> QoSProfile:
    """The state publisher's QoS: `LOOP_QOS`, or `RECORDED_LOOP_QOS` with `loop.reliable`."""
    return RECORDED_LOOP_QOS if recorded else LOOP_QOS


def clock_qos(recorded: bool = False) -> QoSProfile:
    """The /clock publisher's QoS: `CLOCK_QOS`, or `RECORDED_LOOP_QOS` with `loop.reliable`."""
    return RECORDED_LOOP_QOS if recorded else CLOCK_QOS

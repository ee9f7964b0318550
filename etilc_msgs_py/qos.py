"""QoS profiles of the contract.

The 1 kHz loop is best effort with a short queue. Reliable publishing cost about 120 us per
message here (best effort: about 28 us), a large part of the 1 ms budget, and a retransmitted
sample would be late anyway. In lockstep a lost message is recovered: the simulator republishes
an unanswered state after a timeout that follows the round trip (10-20 ms) and the controller
answers a repeated state again. A long queue would only deliver stale samples. Reports are transient-local so that a late joiner
(`ros2 topic echo`, the recorder) still gets the iterations already finished.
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
DIAGNOSTICS_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)

COMMAND_RELIABLE_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)  # rclcpp's SystemDefaultsQoS as forward_command_controller subscribes with it


def command_qos(reliable: bool) -> QoSProfile:
    """The command publisher's QoS: `command.reliable` (a best-effort subscriber matches either)."""
    return COMMAND_RELIABLE_QOS if reliable else LOOP_QOS

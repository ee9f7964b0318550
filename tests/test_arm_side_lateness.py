"""An invalid iteration's reason gets the simulator's view when most samples got no command in
time: the controller sees only the way in (the age of a state when its command leaves)."""

from __future__ import annotations

from etilc_ros.nodes.trial_manager import arm_side_lateness


def test_mostly_late_at_the_arm_is_named_as_a_slow_link() -> None:
    note = arm_side_lateness({"late": "4990", "ticks": "5000"})
    assert note == ("; etilc_sim applied no command in time in 4990 of its 5000 samples: a link too slow for the "
                    "sample rate, or a stalled loop")


def test_otherwise_nothing_is_added() -> None:
    assert arm_side_lateness({"late": "2500", "ticks": "5000"}) == ""  # half is not most
    assert arm_side_lateness({"late": "3", "ticks": "5000"}) == ""
    assert arm_side_lateness({"late": "0", "ticks": "0"}) == ""
    assert arm_side_lateness(None) == ""  # an external arm: no simulator's view
    assert arm_side_lateness({"late": "x", "ticks": "5000"}) == ""

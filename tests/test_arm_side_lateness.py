"""An invalid iteration's reason gets the simulator's view: its late samples (the controller's
notion of late, seen where the command arrives) and the steps that held the previous command; a
link slow on the way back shows only there (the controller sees only the way in)."""

from __future__ import annotations

from etilc_ros.nodes.trial_manager import arm_side_lateness


def test_mostly_late_at_the_arm_is_named_as_a_slow_link() -> None:
    note = arm_side_lateness({"late": "4990", "held": "4980", "ticks": "5000"})
    assert note == ("; etilc_sim saw 4990 of its 5000 samples late (4980 of them held the previous command): a link "
                    "too slow for the sample rate, or a stalled loop")


def test_a_few_late_samples_are_named_with_what_the_arm_did() -> None:
    assert arm_side_lateness({"late": "27", "held": "3", "ticks": "5000"}) == (
        "; etilc_sim saw 27 of its 5000 samples late (3 of them held the previous command)")
    assert arm_side_lateness({"late": "2500", "ticks": "5000"}) == "; etilc_sim saw 2500 of its 5000 samples late"


def test_otherwise_nothing_is_added() -> None:
    assert arm_side_lateness({"late": "0", "held": "0", "ticks": "5000"}) == ""
    assert arm_side_lateness({"late": "0", "ticks": "0"}) == ""
    assert arm_side_lateness(None) == ""  # an external arm: no simulator's view
    assert arm_side_lateness({"late": "x", "ticks": "5000"}) == ""

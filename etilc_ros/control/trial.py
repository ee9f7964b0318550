"""What a trial does after each iteration: the trial manager's rule, and `etilc offline`'s.

A valid iteration goes on to k + 1, unless its J_k passes `abort.max_j_rad`. An invalid one
(its memory was not committed) either ends the trial or is run again, by why it was invalid:
- clipped commands (and no stall): the law asked more than `limits.effort_nm` (or the rate
  limit) allows. Run again, the iteration starts from the same initial state with the same
  memory and asks the same (in lockstep and offline exactly: the same J_k every time), so the
  trial ends at once, `aborted`;
- a stall (a run of more than `trial.max_bad_samples` bad samples): the loop's timing, which
  another run may not repeat; it is run again, up to `trial.max_retries` times, then the trial
  ends, `aborted`.
"""

from __future__ import annotations

from dataclasses import dataclass

NEXT, AGAIN, ABORT = "next", "again", "abort"


@dataclass(frozen=True)
class Verdict:
    """`action` NEXT (iteration k + 1, or the trial is done), AGAIN (k once more) or ABORT (`reason`)."""

    action: str
    reason: str = ""


def after_iteration(k: int, j_k: float, reason: str, rerun: bool, runs: int, max_retries: int,
                    max_j_rad: float) -> Verdict:
    """The verdict on iteration `k`: `reason` why it is invalid ('' when valid), `rerun` whether
    running it again may differ (a stall), `runs` how many times it has been invalid so far (this
    one included)."""
    if reason:
        if not rerun:
            return Verdict(ABORT, f"iteration {k} was invalid (a clip repeats when the iteration is run again from "
                                  f"the same initial state with the same memory): {reason}")
        if runs > max_retries:
            return Verdict(ABORT, f"iteration {k} was invalid {runs} times (trial.max_retries = {max_retries}): {reason}")
        return Verdict(AGAIN)
    if not j_k <= max_j_rad:
        return Verdict(ABORT, f"J_{k} = {j_k:.6g} rad exceeds abort.max_j_rad = {max_j_rad:g}")
    return Verdict(NEXT)

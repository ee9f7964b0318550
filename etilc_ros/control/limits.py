"""The effort limiter: `limits.effort_nm` per joint, then `limits.effort_rate_nm_per_s` from the
last command. Written once; the controller, `etilc offline` and a batch of trials call it."""

from __future__ import annotations

from typing import Sequence

import numpy as np


def clip_effort(tau: np.ndarray, last: np.ndarray, limit: np.ndarray, rate_step: float | np.ndarray) -> np.ndarray:
    """The command: `tau` (..., n) within `+-limit` (n,), then within `last +- rate_step` (`last`
    (..., n): the command before, `rate_step`: the rate limit times dt), as `np.clip` twice."""
    # np.clip(x, low, high) is minimum(maximum(x, low), high): the same numbers for finite values,
    # without np.clip's wrapper (a third of the cost on a handful of joints)
    return np.minimum(np.maximum(np.minimum(np.maximum(tau, -limit), limit), last - rate_step), last + rate_step)


def limit_effort(tau: np.ndarray, last: np.ndarray, limit: np.ndarray, rate_step: float) -> tuple[np.ndarray, np.ndarray]:
    """`clip_effort`, and per row (...) whether anything was clipped."""
    tau = np.asarray(tau, dtype=float)
    command = clip_effort(tau, np.asarray(last, dtype=float), limit, rate_step)
    return command, (command != tau).any(axis=-1)


def within_limits(tau: Sequence[float], last: Sequence[float], limit: Sequence[float], rate_step: float) -> bool:
    """Whether `limit_effort` leaves the one row `tau` as it is (the same comparisons as its clips,
    on floats: the per-sample path asks this first, for a fraction of the clips' cost)."""
    for x, high, before in zip(tau, limit, last):
        if not (-high <= x <= high and before - rate_step <= x <= before + rate_step):
            return False
    return True


def describe_clip(j: int, names: Sequence[str], tau: Sequence[float], command: Sequence[float],
                  limit: Sequence[float], last: Sequence[float]) -> str:
    """Which joint a clip at sample `j` cut, to what, and which limit did it."""
    for name, x, y, high, before in zip(names, tau, command, limit, last):
        if x != y:
            which = (f"limits.effort_nm {high:g}" if abs(x) > high else
                     f"limits.effort_rate_nm_per_s from the last command {before:.4g}")
            return f"first at sample {j}: {name} {x:.4g} -> {y:.4g} N m by {which}"
    return ""

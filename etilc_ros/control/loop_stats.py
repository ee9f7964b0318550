"""What the controller measures of one iteration's loop, and whether the iteration is valid."""

from __future__ import annotations

import math

import numpy as np

from etilc_ros.metrics import (
    count_by_phase,
    encode_counts,
    encode_micros,
    max_by_phase,
    percentile_or_nan,
    phase_bin_count,
    resident_memory_kb,
)


class ControllerLoopStats:
    """What the controller measures of one iteration's loop, whatever the arm: samples that got
    no state (`missing`), the largest gap between state stamps, states answered again (`resent`),
    its own compute time (state received -> command published) and, with wall-clock stamps, the
    age of each state when its command left (`age`: the driver's stamp to our publish)."""

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self.missing = 0
        self.late = 0  # commands that left more than one sample after their state
        self.clamped = 0
        self.first_clip = ""  # the first clip of the iteration: joint, value, limit
        self.resent = 0
        self.expired = 0  # states older than state.max_age_samples when taken: not answered
        self.start_passed_over = 0  # armed, a state stamped before arming ended: sample 0 is the next
        self.gap_max_ns = 0
        self.bad_run = 0  # consecutive samples without a state or answered late, now ...
        self.bad_run_max = 0  # ... and the longest
        self.compute_s: list[float] = []  # state in -> command ready to publish (our own work)
        self.publish_s: list[float] = []  # the publish call (the transport's share, as in the floor)
        self.callback_s: list[float] = []  # the whole callback, the bookkeeping after publish included
        self.law_s: list[float] = []  # the law's update alone
        self.age_ns: list[int] = []
        self.samples: list[int] = []  # the sample index of each answered state
        self.bad_samples: list[int] = []  # samples without a state or answered late (where in the iteration)

    def observe_gap(self, first: int, skipped: int, gap_ns: int) -> None:
        """Samples `first .. first + skipped - 1` got no state; `gap_ns` between the two stamps."""
        self.missing += skipped
        self.bad_run += skipped
        self.bad_samples.extend(range(first, first + skipped))
        if gap_ns > self.gap_max_ns:
            self.gap_max_ns = gap_ns

    def observe_sample(self, j: int, compute_s: float, age_ns: int | None, late: bool, *, law_s: float = math.nan,
                       publish_s: float = math.nan, callback_s: float = math.nan) -> None:
        """Sample `j` was answered: what it cost, its state's age when the command left, whether late."""
        self.samples.append(j)
        self.compute_s.append(compute_s)
        self.law_s.append(law_s)
        self.publish_s.append(publish_s)
        self.callback_s.append(callback_s)
        if age_ns is not None:
            self.age_ns.append(age_ns)
        self.bad_run_max = max(self.bad_run_max, self.bad_run)
        if late:
            self.late += 1
            self.bad_samples.append(j)
            self.bad_run += 1
            self.bad_run_max = max(self.bad_run_max, self.bad_run)
        else:
            self.bad_run = 0

    def stalled(self, max_bad_samples: int) -> bool:
        """A run of more than `max_bad_samples` samples without a state or answered late: the loop's
        timing, which running the iteration again may not repeat."""
        return self.bad_run_max > max_bad_samples

    def invalid_reason(self, max_bad_samples: int) -> str:
        """Why the iteration must not be learned from, or ''. A stall is named before clips (a
        stall can cause them)."""
        if self.stalled(max_bad_samples):
            expired = f", {self.expired} states expired (state.max_age_samples)" if self.expired else ""
            return (f"the controller saw {self.bad_run_max} consecutive samples without a state or answered late "
                    f"(trial.max_bad_samples = {max_bad_samples}{expired}): a stall, or a link too slow for the "
                    f"sample rate")
        if self.clamped:
            return f"{self.clamped} commands clipped to the effort limits ({self.first_clip})"
        return ""

    def phases(self, dt_s: float, period_s: float) -> dict[str, str]:
        """Where in the iteration the bad samples and the slowest callbacks fell (10 ms bins of
        trial time, `etilc_ros.metrics.PHASE_BIN_S`): the count of bad samples per bin, and the
        slowest callback and the oldest state (its age when the command left) of each bin."""
        n_bins = phase_bin_count(period_s)
        ages = [a * 1e-9 for a in self.age_ns] if len(self.age_ns) == len(self.samples) else []
        return {"bad_bins": encode_counts(count_by_phase(self.bad_samples, dt_s)),
                "callback_max_bins_us": encode_micros(max_by_phase(self.samples, self.callback_s, dt_s, n_bins)),
                "age_max_bins_us": encode_micros(max_by_phase(self.samples, ages, dt_s, n_bins)) if ages else ""}

    def as_dict(self) -> dict[str, float | int]:
        ages = np.asarray(self.age_ns, dtype=float) * 1e-9
        return {
            "states": len(self.compute_s),
            "missing": self.missing,
            "late_commands": self.late,
            "clamped": self.clamped,
            "bad_run_max": self.bad_run_max,
            "resent": self.resent,
            "expired": self.expired,
            "start_passed_over": self.start_passed_over,
            "gap_max_s": self.gap_max_ns * 1e-9,
            "compute_p50_s": percentile_or_nan(self.compute_s, 50),
            "compute_p99_s": percentile_or_nan(self.compute_s, 99),
            "law_p50_s": percentile_or_nan(self.law_s, 50),
            "law_p99_s": percentile_or_nan(self.law_s, 99),
            "publish_p50_s": percentile_or_nan(self.publish_s, 50),
            "callback_p50_s": percentile_or_nan(self.callback_s, 50),
            "callback_p99_s": percentile_or_nan(self.callback_s, 99),
            "controller_rss_kb": resident_memory_kb(),
            "age_p50_s": percentile_or_nan(ages, 50),
            "age_p99_s": percentile_or_nan(ages, 99),
        }

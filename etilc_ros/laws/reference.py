"""The desired joint trajectory q_d(t) of section VI: q_d = [0.8 cos t, 0.5 cos(pi t / 2)].

For an arm whose joints cannot swing about zero (the Panda's joint 4 lives in [-3.07, -0.07] rad)
each joint may carry an offset: q_d,i = offset_i + amplitude_i cos(rate_i t).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from etilc_ros.laws.errors import LawError
from etilc_ros.params import table_default
from etilc_sim.model import Vector


@dataclass(frozen=True)
class CosineReference:
    """q_d,i(t) = offset_i + amplitude_i cos(rate_i t), with its derivatives; no offset: zeros."""

    amplitude_rad: tuple[float, ...] = table_default("reference.amplitude_rad")
    angular_rate_radps: tuple[float, ...] = table_default("reference.angular_rate_radps")
    offset_rad: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        if len(self.amplitude_rad) != len(self.angular_rate_radps):
            raise LawError(
                "reference.amplitude_rad and reference.angular_rate_radps must have the same length, "
                f"got {len(self.amplitude_rad)} and {len(self.angular_rate_radps)}"
            )
        if self.offset_rad and len(self.offset_rad) != len(self.amplitude_rad):
            raise LawError(f"reference.offset_rad must have {len(self.amplitude_rad)} elements, got {len(self.offset_rad)}")
        # no offset (the paper's q_d): no addition at all, so its numbers stay bit for bit
        object.__setattr__(self, "_offset", np.asarray(self.offset_rad, dtype=float) if any(self.offset_rad) else None)
        # The per-sample arrays, built once (the dataclass is frozen: set them past __setattr__).
        a = np.asarray(self.amplitude_rad, dtype=float)
        w = np.asarray(self.angular_rate_radps, dtype=float)
        object.__setattr__(self, "_a", a)
        object.__setattr__(self, "_w", w)
        object.__setattr__(self, "_neg_aw", -a * w)
        object.__setattr__(self, "_neg_aww", -a * w * w)

    @property
    def n_joints(self) -> int:
        return len(self.amplitude_rad)

    def evaluate(self, t: float) -> tuple[Vector, Vector, Vector]:
        """Return `(q_d, dq_d, ddq_d)` at time t."""
        wt = self._w * t
        c = np.cos(wt)
        if self._offset is not None:
            return self._offset + self._a * c, self._neg_aw * np.sin(wt), self._neg_aww * c
        return self._a * c, self._neg_aw * np.sin(wt), self._neg_aww * c

    def position(self, t: float) -> Vector:
        """q_d(t) alone (the first element of `evaluate`)."""
        if self._offset is not None:
            return self._offset + self._a * np.cos(self._w * t)
        return self._a * np.cos(self._w * t)

    def position_values(self, t: float) -> list[float]:
        """q_d(t) as floats (`math.cos`, no array): what the per-sample metrics compare with."""
        a, w = self.amplitude_rad, self.angular_rate_radps
        if self._offset is not None:
            return [o + ai * math.cos(wi * t) for o, ai, wi in zip(self.offset_rad, a, w)]
        return [ai * math.cos(wi * t) for ai, wi in zip(a, w)]

    def sample(self, times: Vector) -> tuple[Vector, Vector, Vector]:
        """Evaluate on a grid: arrays of shape `(len(times), n_joints)`."""
        a = np.asarray(self.amplitude_rad, dtype=float)[None, :]
        w = np.asarray(self.angular_rate_radps, dtype=float)[None, :]
        wt = w * np.asarray(times, dtype=float)[:, None]
        q = a * np.cos(wt) if self._offset is None else self._offset + a * np.cos(wt)
        return q, -a * w * np.sin(wt), -a * w * w * np.cos(wt)

"""The desired joint trajectory q_d(t) of section VI: q_d = [0.8 cos t, 0.5 cos(pi t / 2)]."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from etilc_ros.laws.errors import LawError
from etilc_sim.model import Vector


@dataclass(frozen=True)
class CosineReference:
    """q_d,i(t) = amplitude_i cos(rate_i t), with its first and second derivatives."""

    amplitude_rad: tuple[float, ...] = (0.8, 0.5)
    angular_rate_radps: tuple[float, ...] = (1.0, np.pi / 2.0)

    def __post_init__(self) -> None:
        if len(self.amplitude_rad) != len(self.angular_rate_radps):
            raise LawError(
                "reference.amplitude_rad and reference.angular_rate_radps must have the same length, "
                f"got {len(self.amplitude_rad)} and {len(self.angular_rate_radps)}"
            )

    @property
    def n_joints(self) -> int:
        return len(self.amplitude_rad)

    def evaluate(self, t: float) -> tuple[Vector, Vector, Vector]:
        """Return `(q_d, dq_d, ddq_d)` at time t."""
        a = np.asarray(self.amplitude_rad, dtype=float)
        w = np.asarray(self.angular_rate_radps, dtype=float)
        c, s = np.cos(w * t), np.sin(w * t)
        return a * c, -a * w * s, -a * w * w * c

    def sample(self, times: Vector) -> tuple[Vector, Vector, Vector]:
        """Evaluate on a grid: arrays of shape `(len(times), n_joints)`."""
        a = np.asarray(self.amplitude_rad, dtype=float)[None, :]
        w = np.asarray(self.angular_rate_radps, dtype=float)[None, :]
        wt = w * np.asarray(times, dtype=float)[:, None]
        return a * np.cos(wt), -a * w * np.sin(wt), -a * w * w * np.cos(wt)

"""The payload signals of section VI: a vessel filling at a constant rate.

m_p(t) = m_0 + k_1 t,  I_p(t) = m_p(t) R^2 / 2  (the paper: m_0 = 0, k_1 = 0.3 kg/s, R = 0.1 m).
A constant payload is `rate_kgps = 0`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from etilc_sim.errors import ModelError
from etilc_sim.model import Vector


@dataclass(frozen=True)
class PayloadProfile:
    """Payload mass ramp and the inertia of a cylindrical vessel of radius `radius_m`."""

    mass0_kg: float = 0.0
    rate_kgps: float = 0.3
    radius_m: float = 0.1

    def __post_init__(self) -> None:
        if self.mass0_kg < 0.0:
            raise ModelError(f"payload mass0_kg must be >= 0, got {self.mass0_kg}")
        if self.radius_m < 0.0:
            raise ModelError(f"payload radius_m must be >= 0, got {self.radius_m}")

    def mass(self, t: float) -> float:
        """m_p(t) in kg."""
        return self.mass0_kg + self.rate_kgps * t

    def eta(self, t: float) -> Vector:
        """eta(t) = [m_p, I_p, dm_p/dt, dI_p/dt] of section VI."""
        half_r2 = 0.5 * self.radius_m * self.radius_m
        m_p = self.mass(t)
        return np.array([m_p, m_p * half_r2, self.rate_kgps, self.rate_kgps * half_r2])

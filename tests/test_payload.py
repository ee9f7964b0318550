"""The payload signals of section VI: m_p = m_0 + k_1 t, I_p = m_p R^2 / 2."""

from __future__ import annotations

import numpy as np
import pytest

from etilc_sim.errors import ModelError
from etilc_sim.payload import PayloadProfile


def test_paper_payload() -> None:
    """m_p = 0.3 t, I_p = 0.01 m_p / 2 (R = 0.1 m), and their rates."""
    payload = PayloadProfile()
    assert payload.mass(2.0) == pytest.approx(0.6, rel=1e-15)
    np.testing.assert_allclose(payload.eta(2.0), [0.6, 0.003, 0.3, 0.0015], rtol=1e-15, atol=0)
    np.testing.assert_allclose(payload.eta(0.0), [0.0, 0.0, 0.3, 0.0015], rtol=1e-15, atol=0)


def test_constant_payload_has_zero_rates() -> None:
    eta = PayloadProfile(mass0_kg=0.75, rate_kgps=0.0).eta(3.0)
    np.testing.assert_allclose(eta, [0.75, 0.75 * 0.005, 0.0, 0.0], rtol=1e-15, atol=0)


def test_rates_are_the_derivatives() -> None:
    payload = PayloadProfile(mass0_kg=0.2, rate_kgps=0.3, radius_m=0.2)
    h = 1e-5
    d = (payload.eta(1.0 + h) - payload.eta(1.0 - h)) / (2 * h)
    np.testing.assert_allclose(d[:2], payload.eta(1.0)[2:], rtol=1e-9, atol=0)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [({"mass0_kg": -1.0}, r"mass0_kg must be >= 0, got -1.0"), ({"radius_m": -0.1}, r"radius_m must be >= 0, got -0.1")],
)
def test_bad_payload(kwargs: dict, message: str) -> None:
    with pytest.raises(ModelError, match=message):
        PayloadProfile(**kwargs)

"""Remark 5, eqs. (57)-(60): one sample of the robust law against a hand evaluation."""

from __future__ import annotations

import numpy as np
import pytest

from etilc_ros.laws import CosineReference, EtilcGains, IterationMemory, RobustGains, RobustLaw, SamplingConfig, TrialGrid
from etilc_sim import TwoLinkGeometry

DT = 1e-3
Q0, DQ0 = np.array([1.05, 0.85]), np.array([0.01, 0.02])
GEOMETRY = TwoLinkGeometry()


@pytest.mark.parametrize("mode", ["literal", "implicit"])
def test_one_sample_is_eqs_57_60(mode: str) -> None:
    gains = EtilcGains(sampling=SamplingConfig(mode=mode))  # type: ignore[arg-type]
    robust = RobustGains(gamma4=2.0, nu=0.05, d_bar=5.0)
    law = RobustLaw(model=GEOMETRY, reference=CosineReference(), grid=TrialGrid(), gains=gains, robust=robust)
    rng = np.random.default_rng(2)
    signals = {k: rng.normal(0.0, 4.0, v.shape) for k, v in law.memory.signals.items()}
    signals["d_hat"] = np.abs(signals["d_hat"]) * 2.0  # some beyond d_bar
    law.load_memory(IterationMemory(law="robust", n_samples=5001, signals=signals, iteration=1))
    law.start_iteration(Q0, DQ0)
    theta = signals["theta"][-1]
    t, j, q, dq = 0.3, 300, np.array([1.0, 0.83]), np.array([-0.05, 0.02])
    tau = law.update(t, DT, q, dq)

    terms = law.tracking_terms(t, q, dq)
    s, phi, w = terms.s, terms.phi, terms.w
    d_prev = np.clip(signals["d_hat"][j], -5.0, 5.0)
    if mode == "implicit":
        gain = 5.0 * np.eye(2) + 2.0 * w @ w.T + np.diag(d_prev / 0.05)
        s = np.linalg.solve(np.eye(2) + DT / 0.1 * gain, s)
    eta = np.clip(signals["eta"][j], -30.0, 30.0) - 2.0 * w.T @ s
    d_hat = d_prev + 2.0 * np.abs(s)
    expected = -5.0 * s + phi @ theta + w @ eta - d_hat * np.clip(s / 0.05, -1.0, 1.0)
    np.testing.assert_allclose(tau, expected, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(law._current["d_hat"][j], d_hat, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(law._current["eta"][j], eta, rtol=1e-12, atol=1e-12)
    assert law.signal_sizes() == {"theta": 3, "eta": 4, "d_hat": 2}

"""q_d = [0.8 cos t, 0.5 cos(pi t / 2)] of section VI."""

from __future__ import annotations

import numpy as np
import pytest

from etilc_ros.laws import CosineReference, LawError


def test_paper_reference() -> None:
    ref = CosineReference()
    for t in (0.0, 0.6, 1.3, 5.0):
        qd, dqd, ddqd = ref.evaluate(t)
        np.testing.assert_allclose(qd, [0.8 * np.cos(t), 0.5 * np.cos(np.pi * t / 2)], rtol=0, atol=1e-15)
        np.testing.assert_allclose(dqd, [-0.8 * np.sin(t), -0.25 * np.pi * np.sin(np.pi * t / 2)], rtol=0, atol=1e-15)
        np.testing.assert_allclose(ddqd, [-0.8 * np.cos(t), -0.125 * np.pi**2 * np.cos(np.pi * t / 2)],
                                   rtol=0, atol=1e-15)


def test_sample_equals_evaluate() -> None:
    ref = CosineReference()
    times = np.linspace(0.0, 5.0, 11)
    grid = ref.sample(times)
    for i, t in enumerate(times):
        for a, b in zip(grid, ref.evaluate(float(t))):
            np.testing.assert_allclose(a[i], b, rtol=0, atol=1e-15)


def test_lengths_must_agree() -> None:
    with pytest.raises(LawError, match=r"must have the same length, got 2 and 1"):
        CosineReference(amplitude_rad=(0.8, 0.5), angular_rate_radps=(1.0,))

"""J_k = max over [t_eps, T] of |q~1| + |q~2|, and max |tau|."""

from __future__ import annotations

import numpy as np

from etilc_ros.laws import CosineReference
from etilc_ros.metrics import IterationMetrics


def test_j_counts_from_t_eps_only() -> None:
    ref = CosineReference()
    m = IterationMetrics(ref, 0.6)
    qd0, _, _ = ref.evaluate(0.0)
    m.observe(0.0, qd0 + 1.0, np.array([1.0, -2.0]))  # large error before t_eps: ignored
    qd, _, _ = ref.evaluate(0.6)
    m.observe(0.6, qd + np.array([0.01, -0.02]), np.array([0.5, 0.5]))
    qd, _, _ = ref.evaluate(1.0)
    m.observe(1.0, qd + np.array([-0.005, 0.001]), np.array([-3.0, 0.0]))
    assert abs(m.j_k - 0.03) < 1e-12
    assert m.max_abs_tau == 3.0 and m.samples == 3 and m.finite
    m.reset()
    assert (m.j_k, m.max_abs_tau, m.samples) == (0.0, 0.0, 0)


def test_nan_is_caught() -> None:
    ref = CosineReference()
    m = IterationMetrics(ref, 0.6)
    m.observe(1.0, np.array([np.nan, 0.0]), np.array([0.0, 0.0]))
    qd, _, _ = ref.evaluate(1.1)
    m.observe(1.1, qd + 0.5, np.array([0.0, 0.0]))  # a later finite sample must not hide the NaN
    assert np.isnan(m.j_k) and not m.finite
    m.reset()
    m.observe(0.0, np.zeros(2), np.array([np.inf, 0.0]))
    assert not m.finite


def test_nan_torque_is_kept() -> None:
    m = IterationMetrics(CosineReference(), 0.6)
    m.observe(0.0, np.zeros(2), np.array([np.nan, 0.0]))
    m.observe(0.001, np.zeros(2), np.array([5.0, 0.0]))
    assert np.isnan(m.max_abs_tau) and not m.finite

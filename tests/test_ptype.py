"""Comparison A, eq. (50): tau_k = tau_{k-1} + Gamma (q_d - q_k)."""

from __future__ import annotations

import numpy as np

from etilc_ros.laws import CosineReference, IterationMemory, PTypeGains, PTypeLaw, TrialGrid

DT = 1e-3


def test_eq50() -> None:
    law = PTypeLaw(n_joints=2, reference=CosineReference(), grid=TrialGrid(), gains=PTypeGains((0.9, 0.5)))
    previous = np.random.default_rng(0).normal(size=(5001, 2))
    law.load_memory(IterationMemory(law="ptype", n_samples=5001, signals={"tau": previous.copy()}, iteration=3))
    law.start_iteration(np.array([1.0, 0.8]), np.zeros(2))
    q = np.array([0.7, 0.2])
    tau = law.update(1.0, DT, q, np.zeros(2))
    qd, _, _ = CosineReference().evaluate(1.0)
    np.testing.assert_allclose(tau, previous[1000] + np.array([0.9, 0.5]) * (qd - q), rtol=1e-14, atol=1e-15)
    law.end_iteration()
    np.testing.assert_allclose(law.memory.signals["tau"][1000], tau, rtol=0, atol=0)
    np.testing.assert_array_equal(law.memory.signals["tau"][:1000], previous[:1000])

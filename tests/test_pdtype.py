"""Baseline pdtype: tau_k = u_k + Kp e + Kd de, u_{k+1} = u_k + Lp e_k + Ld de_k."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from etilc_ros.config import load_config
from etilc_ros.experiment import OfflineExperiment
from etilc_ros.laws import CosineReference, IterationMemory, LawError, PDGains, PDTypeGains, PDTypeLaw, TrialGrid

DT = 1e-3
PAPER = Path(__file__).resolve().parents[1] / "config" / "paper.yaml"
GAINS = PDTypeGains(feedback=PDGains(kp=(100.0, 20.0), kd=(20.0, 4.0)), learning=PDGains(kp=(10.0, 2.0), kd=(2.0, 0.4)))


def test_one_sample_by_hand() -> None:
    law = PDTypeLaw(n_joints=2, reference=CosineReference(), grid=TrialGrid(), gains=GAINS)
    previous = np.random.default_rng(1).normal(size=(5001, 2))
    law.load_memory(IterationMemory(law="pdtype", n_samples=5001, signals={"u_ff": previous.copy()}, iteration=2))
    law.start_iteration(np.array([1.0, 0.8]), np.zeros(2))
    q, dq = np.array([0.7, 0.2]), np.array([-0.3, 0.4])
    tau = law.update(1.0, DT, q, dq)
    # q_d = [0.8 cos 1, 0.5 cos(pi/2)], dq_d = [-0.8 sin 1, -0.25 pi sin(pi/2)]
    e = np.array([0.8 * np.cos(1.0) - 0.7, 0.5 * np.cos(np.pi / 2) - 0.2])
    de = np.array([-0.8 * np.sin(1.0) + 0.3, -0.25 * np.pi - 0.4])
    np.testing.assert_allclose(tau, previous[1000] + [100.0, 20.0] * e + [20.0, 4.0] * de, rtol=1e-13, atol=1e-13)
    law.end_iteration()
    np.testing.assert_allclose(law.memory.signals["u_ff"][1000], previous[1000] + [10.0, 2.0] * e + [2.0, 0.4] * de,
                               rtol=1e-13, atol=1e-13)
    np.testing.assert_array_equal(law.memory.signals["u_ff"][1001:], previous[1001:])  # not reached: kept


def test_a_repeated_initial_error_is_integrated_without_bound() -> None:
    """The initial error is learned as if a torque could remove it: from the same state every
    trial, u_k(0) = k (Lp e(0) + Ld de(0)) exactly, whatever the loop does after t = 0."""
    law = PDTypeLaw(n_joints=2, reference=CosineReference(), grid=TrialGrid(period_s=0.01), gains=GAINS)
    q0, dq0 = np.array([1.0, 0.8]), np.array([0.05, 0.0])
    e0 = np.array([0.8, 0.5]) - q0
    de0 = -dq0
    for k in range(1, 6):
        law.start_iteration(q0, dq0)
        law.update(0.0, DT, q0, dq0)
        law.end_iteration()
        np.testing.assert_allclose(law.memory.signals["u_ff"][0], k * (np.array([10.0, 2.0]) * e0 + [2.0, 0.4] * de0),
                                   rtol=1e-14)


def test_gains_are_checked() -> None:
    bad = PDTypeGains(feedback=PDGains(kp=(1.0,), kd=(1.0, 1.0)), learning=GAINS.learning)
    with pytest.raises(LawError, match=r"feedback\.kp must have 2 elements \(one per joint\), got 1"):
        PDTypeLaw(n_joints=2, reference=CosineReference(), grid=TrialGrid(), gains=bad)


def test_on_the_papers_experiment_it_does_not_converge() -> None:
    """Random initial states, the default gains (measured, seed 0: J_0 = 0.107, least 0.037, J_19 = 0.059):
    J falls for some iterations, then stalls above 0.03 rad; etilc reaches 0.017."""
    config = load_config([PAPER, PAPER.parent / "unbounded.yaml"], {"etilc_controller": {"law": "pdtype"}})
    j = [r.j for r in OfflineExperiment(config).run(20)]
    assert j[0] == pytest.approx(0.1073, abs=1e-4)
    assert min(j) < j[0] / 2.0
    assert min(j[10:]) > 0.03
    assert j[-1] > 1.2 * min(j)

"""Remark 3: (14) split into its iteration-domain part (19) and its time-domain part (20)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from etilc_ros.config import load_config
from etilc_ros.experiment import OfflineExperiment
from etilc_ros.laws import (
    CosineReference,
    EtilcGains,
    EtilcLaw,
    IterationDomainLaw,
    IterationMemory,
    TimeDomainLaw,
    TrialGrid,
    desired_error_trajectory,
)
from etilc_sim import TwoLinkGeometry

DT = 1e-3
PAPER = Path(__file__).resolve().parents[1] / "config" / "paper.yaml"
GEOMETRY = TwoLinkGeometry()
Q0, DQ0 = np.array([1.05, 0.85]), np.array([0.01, 0.02])


def loaded(law_type: type, gains: EtilcGains | None = None) -> EtilcLaw:
    law = law_type(model=GEOMETRY, reference=CosineReference(), grid=TrialGrid(), gains=gains or EtilcGains())
    rng = np.random.default_rng(0)
    signals = {k: rng.normal(0.0, 20.0, v.shape) for k, v in law.memory.signals.items()}
    law.load_memory(IterationMemory(law=law.name, n_samples=5001, signals=signals, iteration=3))
    return law


def terms_by_hand(law: EtilcLaw, t: float, q: np.ndarray, dq: np.ndarray):
    g = law.gains
    qd, dqd, ddqd = law.reference.evaluate(t)
    qd0, dqd0, _ = law.reference.evaluate(0.0)
    e_d, de_d, dde_d = desired_error_trajectory(Q0 - qd0, DQ0 - dqd0, g.t_eps_s).evaluate(t)
    z, dz = q - qd - e_d, dq - dqd - de_d
    phi, w = GEOMETRY.regressors(q, dq, dqd + de_d - g.lam * z, ddqd + dde_d - g.lam * dz)
    return dz + g.lam * z, phi, w


def test_iteration_domain_one_sample_is_eq19_with_15_and_13() -> None:
    law = loaded(IterationDomainLaw)
    g = law.gains
    law.start_iteration(Q0, DQ0)
    t, j, q, dq = 0.3, 300, np.array([0.9, 0.7]), np.array([-0.2, 0.1])
    tau = law.update(t, DT, q, dq)
    s, phi, w = terms_by_hand(law, t, q, dq)
    k = g.gamma1 * np.eye(2) + g.gamma2 * phi @ phi.T + g.gamma3 * w @ w.T  # (19) and (15) act within the sample
    s_bar = np.linalg.solve(np.eye(2) + DT / g.sampling.inertia_bound_kgm2 * k, s)
    theta = law.memory.signals["theta"][j] - g.gamma2 * phi.T @ s_bar  # no saturation in (19)
    eta = np.clip(law.memory.signals["eta"][j], -g.eta_bar, g.eta_bar) - g.gamma3 * w.T @ s_bar
    np.testing.assert_allclose(law._current["theta"][j], theta, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(law._current["eta"][j], eta, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(tau, -g.gamma1 * s_bar + phi @ theta + w @ eta, rtol=1e-12, atol=1e-10)


def test_time_domain_one_sample_is_eq20() -> None:
    law = loaded(TimeDomainLaw)
    g = law.gains
    law.start_iteration(Q0, DQ0)
    theta0 = law.memory.signals["theta"][-1].copy()  # theta_k(0) = theta_{k-1}(T)
    t, j, q, dq = 0.3, 300, np.array([0.9, 0.7]), np.array([-0.2, 0.1])
    tau = law.update(t, DT, q, dq)
    s, phi, w = terms_by_hand(law, t, q, dq)
    s_bar = np.linalg.solve(np.eye(2) + DT / g.sampling.inertia_bound_kgm2 * (g.gamma1 * np.eye(2) + g.gamma3 * w @ w.T), s)
    eta = np.clip(law.memory.signals["eta"][j], -g.eta_bar, g.eta_bar) - g.gamma3 * w.T @ s_bar
    np.testing.assert_allclose(tau, -g.gamma1 * s_bar + phi @ theta0 + w @ eta, rtol=1e-12, atol=1e-10)
    law.update(t + DT, DT, q, dq)
    np.testing.assert_allclose(law._current["theta"][j + 1], theta0 - DT * g.gamma2 * phi.T @ s_bar, rtol=1e-12, atol=1e-12)


def test_time_domain_is_the_limit_of_eq14_as_mu_goes_to_zero() -> None:
    """Over 50 samples, theta of (14) approaches theta of (20) in proportion to mu."""
    def theta_gap(mu: float) -> float:
        combined, alone = loaded(EtilcLaw, EtilcGains(mu=mu)), loaded(TimeDomainLaw)
        for law in (combined, alone):
            law.start_iteration(Q0, DQ0)
        for j in range(50):
            q, dq = Q0 + 0.001 * j, DQ0 - 0.002 * j
            combined.update(j * DT, DT, q, dq)
            alone.update(j * DT, DT, q, dq)
        assert np.linalg.norm(alone._theta - alone.memory.signals["theta"][-1]) > 1e-3  # theta moved
        return float(np.max(np.abs(combined._theta - alone._theta)))

    small, larger = theta_gap(1e-6), theta_gap(1e-4)
    assert small < 1e-5
    assert 50.0 < larger / small < 200.0


@pytest.mark.parametrize("law", ["iteration_domain", "time_domain"])
def test_each_half_of_eq14_converges_on_the_papers_experiment(law: str) -> None:
    """Seed 0, 10 iterations; measured J_0 -> J_9: iteration_domain 0.0751 -> 0.0078, time_domain 0.0911 -> 0.0104,
    etilc 0.0745 -> 0.0283. Both halves fall faster than the combined law at the paper's gains."""
    j = [r.j for r in OfflineExperiment(load_config([PAPER]), law=law).run(10)]
    assert j[-1] < j[0] / 5.0
    assert j[-1] < 0.015


def test_mu_is_not_used_by_either_half() -> None:
    for law_type in (IterationDomainLaw, TimeDomainLaw):
        a, b = loaded(law_type), loaded(law_type, dataclasses.replace(EtilcGains(), mu=0.1))
        a.start_iteration(Q0, DQ0)
        b.start_iteration(Q0, DQ0)
        for j in range(3):
            np.testing.assert_array_equal(a.update(j * DT, DT, Q0, DQ0), b.update(j * DT, DT, Q0, DQ0))

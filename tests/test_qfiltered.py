"""Baseline qfiltered: u_{k+1} = Q[u_k + Lp e_k + Ld de_k], Q a zero-phase Butterworth low-pass."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.signal import sosfreqz

from etilc_ros.config import load_config
from etilc_ros.experiment import OfflineExperiment
from etilc_ros.laws import CosineReference, IterationMemory, LawError, PDGains, QFilteredGains, QFilteredLaw, TrialGrid
from etilc_ros.laws.qfiltered import apply_q_filter, q_filter_sections
from etilc_ros.params import ConfigError

DT = 1e-3
PAPER = Path(__file__).resolve().parents[1] / "config" / "paper.yaml"
GAINS = QFilteredGains(feedback=PDGains(kp=(100.0, 20.0), kd=(20.0, 4.0)), learning=PDGains(kp=(20.0, 4.0), kd=(4.0, 0.8)),
                       cutoff_hz=1.0, order=2)  # a low cut-off for the hand computation


def test_q_is_zero_phase_with_the_squared_butterworth_magnitude() -> None:
    sections = q_filter_sections(5.0, 2, DT)
    t = np.arange(20001) * DT
    for f_hz in (0.2, 5.0, 20.0):
        x = np.sin(2 * np.pi * f_hz * t)
        y = apply_q_filter(sections, x)
        _, h = sosfreqz(sections, worN=[f_hz], fs=1.0 / DT)
        middle = slice(5000, 15000)  # away from the ends
        np.testing.assert_allclose(y[middle], abs(h[0]) ** 2 * x[middle], rtol=0, atol=2e-3)
    # the Butterworth magnitude at the cut-off is 1/sqrt(2): forward and backward, 1/2
    _, h = sosfreqz(sections, worN=[5.0], fs=1.0 / DT)
    assert abs(h[0]) ** 2 == pytest.approx(0.5, rel=1e-9)
    np.testing.assert_allclose(apply_q_filter(sections, np.full((100, 2), 3.0)), 3.0, rtol=1e-12)  # DC passes


def test_one_iteration_by_hand() -> None:
    """The torque of a sample, then u_{k+1} = Q[u_k + L e_k] on the reached samples only."""
    grid = TrialGrid(period_s=1.0)
    law = QFilteredLaw(n_joints=2, reference=CosineReference(), grid=grid, gains=GAINS)
    previous = np.random.default_rng(2).normal(size=(1001, 2))
    law.load_memory(IterationMemory(law="qfiltered", n_samples=1001, signals={"u_ff": previous.copy()}, iteration=1))
    law.start_iteration(np.array([1.0, 0.8]), np.zeros(2))
    ref = CosineReference()
    rng = np.random.default_rng(3)
    expected = previous.copy()
    for j in range(900):  # samples 900..1000 are missed
        q, dq = rng.normal(size=2), rng.normal(size=2)
        qd, dqd, _ = ref.evaluate(j * DT)
        tau = law.update(j * DT, DT, q, dq)
        np.testing.assert_allclose(tau, previous[j] + [100.0, 20.0] * (qd - q) + [20.0, 4.0] * (dqd - dq), rtol=1e-13,
                                   atol=1e-12)
        expected[j] = previous[j] + [20.0, 4.0] * (qd - q) + [4.0, 0.8] * (dqd - dq)
    law.end_iteration()
    filtered = apply_q_filter(q_filter_sections(1.0, 2, DT), expected)
    np.testing.assert_allclose(law.memory.signals["u_ff"][:900], filtered[:900], rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(law.memory.signals["u_ff"][900:], previous[900:])
    assert law.iteration == 2


@pytest.mark.parametrize(("cutoff", "order", "message"), [
    (500.0, 2, r"qfiltered\.cutoff_hz must be in \(0, 500\) Hz \(the Nyquist rate\), got 500"),
    (1.0, 9, r"qfiltered\.order must be in \[1, 8\], got 9"),
])
def test_filter_is_checked(cutoff: float, order: int, message: str) -> None:
    gains = QFilteredGains(feedback=GAINS.feedback, learning=GAINS.learning, cutoff_hz=cutoff, order=order)
    with pytest.raises(LawError, match=message):
        QFilteredLaw(n_joints=2, reference=CosineReference(), grid=TrialGrid(), gains=gains)


def test_a_cutoff_above_nyquist_in_the_config_is_a_config_error() -> None:
    config = load_config([PAPER], {"etilc_controller": {"law": "qfiltered", "qfiltered.cutoff_hz": 600.0}})
    with pytest.raises(ConfigError, match=r"etilc_controller: qfiltered\.cutoff_hz must be in \(0, 500\) Hz"):
        OfflineExperiment(config)


def test_on_the_papers_experiment_q_slows_the_torque_growth_but_the_error_stalls() -> None:
    """Random initial states, seed 0, 20 iterations, measured: J 0.107 -> least 0.040 (k = 8) -> 0.069 with Q at
    3 Hz (the default); 0.074 at 100 Hz (nearly no Q). max |tau| grows to 70 N m with Q, 121 without: Q slows
    the growth of the learned torque, neither removes the non-repeating initial error."""
    def run(cutoff: float) -> tuple[list[float], list[float]]:
        config = load_config([PAPER, PAPER.parent / "unbounded.yaml"],
                             {"etilc_controller": {"law": "qfiltered", "qfiltered.cutoff_hz": cutoff}})
        results = OfflineExperiment(config).run(20)
        return [r.j for r in results], [r.max_abs_tau for r in results]

    (j, tau), (j_open, tau_open) = run(3.0), run(100.0)
    assert j[0] == j_open[0] == pytest.approx(0.1073, abs=1e-4)  # u_0 = 0: the same first trial
    assert min(j) < j[0] / 2.0 and min(j[5:]) > 0.035 and j[-1] > 1.5 * min(j)  # stalls, does not converge
    assert tau[-1] < 0.7 * tau_open[-1]
    assert tau_open[-1] > 4.0 * tau_open[0]

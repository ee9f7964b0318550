"""The points of docs/deviations.md that are measurements: (55) as printed, its g/l1 columns and Comparison B,
what the sampled error s_bar does to the gains at 1 kHz, and which constant payload Comparison B gets."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from etilc_ros.config import load_config, make_law
from etilc_ros.experiment import OfflineExperiment
from etilc_ros.laws import RectifiedLaw, SamplingConfig
from etilc_ros.params import ConfigError
from etilc_sim import PayloadProfile, TwoLinkArm, TwoLinkGeometry

CONFIG = Path(__file__).resolve().parents[1] / "config"
G = 9.81


def w_r_printed(geometry: TwoLinkGeometry, q, dq, db, ddb, *, fix_w_r1: bool = False, fix_w_r2: bool = False):
    """(55) character by character: w_r1 = dq_1r + g/l1 cos q2, w_r2 = dq_1r + ddq_2r, ...; `fix_w_r1` reads
    ddq_1r + g/l1 cos q1, `fix_w_r2` reads ddq_1r + ddq_2r (what etilc uses)."""
    l1 = geometry.l1_m
    c2, s2, c12 = math.cos(q[1]), math.sin(q[1]), math.cos(q[0] + q[1])
    w_r1 = ddb[0] + G / l1 * math.cos(q[0]) if fix_w_r1 else db[0] + G / l1 * c2
    w_r2 = ddb[0] + ddb[1] if fix_w_r2 else db[0] + ddb[1]
    w_r3 = 2 * ddb[0] * c2 + ddb[1] * c2 - dq[1] * db[0] * s2 - (dq[0] + dq[1]) * db[1] * s2 + G / l1 * c12
    w_r6 = dq[0] * db[0] * s2 + ddb[0] * c2 + G / l1 * c12
    return np.array([[w_r1, w_r2, w_r3], [0.0, w_r2, w_r6]])


@pytest.mark.parametrize(("fix_w_r1", "fix_w_r2", "exact"), [
    (False, False, False), (True, False, False), (False, True, False), (True, True, True)])
def test_55_as_printed_is_not_the_regressor_of_the_arm(fix_w_r1: bool, fix_w_r2: bool, exact: bool) -> None:
    """W_r theta_r = M ddq_r + C dq_r + G holds only with both corrections (constant payload, g = 9.81)."""
    geometry = TwoLinkGeometry(gravity_mps2=G)
    arm = TwoLinkArm(geometry=geometry, payload=PayloadProfile(mass0_kg=0.75, rate_kgps=0.0))
    rng = np.random.default_rng(4)
    worst = 0.0
    for _ in range(5):
        q, dq, db, ddb = (rng.normal(0.0, 1.0, 2) for _ in range(4))
        lhs = arm.mass_matrix(q, 0.0) @ ddb + arm.coriolis_matrix(q, dq, 0.0) @ db + arm.gravity(q, 0.0)
        w_r = w_r_printed(geometry, q, dq, db, ddb, fix_w_r1=fix_w_r1, fix_w_r2=fix_w_r2)
        worst = max(worst, float(np.max(np.abs(w_r @ arm.lumped_theta(0.0) - lhs))))
        if exact:
            np.testing.assert_allclose(w_r, geometry.lumped_regressor(q, dq, db, ddb), rtol=1e-13, atol=1e-13)
    assert (worst < 1e-10) if exact else (worst > 0.05), worst


def test_comparison_b_converges_with_the_printed_g_columns() -> None:
    """(55)'s g/l1 columns at g = 9.81 on the gravity-free plant (48), seed 0, 1 kHz, implicit s_bar: measured
    J_0 = 0.0189, least 0.00066 (k = 15), J_19 = 0.0054. Without them (`plant`, the default) J goes
    0.131 -> 0.080 (tests/test_experiment.py::test_rectified_does_not_converge_with_a_time_varying_payload)."""
    config = load_config([CONFIG / "paper.yaml"], {"etilc_controller": {"rectified.gravity_columns": "printed"}})
    assert config.sim.arm.geometry.gravity_mps2 == 0.0  # the plant stays (48)
    law = make_law(config.controller, config.shared, "rectified")
    assert law.model.gravity_mps2 == G  # type: ignore[attr-defined]
    j = [r.j for r in OfflineExperiment(config, law="rectified").run(20)]
    assert j[0] == pytest.approx(0.0189, abs=2e-4)
    assert min(j) < 0.001 and j[-1] < 0.01
    assert j[-1] > 3.0 * min(j)  # and it does not stay there


class PrintedLumpedRegressor:
    """(55) exactly as printed, g = 9.81, as the model of Comparison B."""

    n_joints = 2

    def lumped_regressor(self, q, dq, db, ddb):
        return w_r_printed(TwoLinkGeometry(), q, dq, db, ddb)


def test_comparison_b_with_55_exactly_as_printed_behaves_the_same() -> None:
    """Also dq_1r in w_r1, w_r2 and cos q2 in w_r1: measured J_0 = 0.0221, least 0.0008 (k = 14), J_19 = 0.0082.
    What makes B converge is that W_r has large g/l1 columns, not their physics."""
    config = load_config([CONFIG / "paper.yaml", CONFIG / "unbounded.yaml"])  # its k = 0 clips joint 2 (12 N m)
    exp = OfflineExperiment(config, law="rectified")
    exp.law = RectifiedLaw(model=PrintedLumpedRegressor(), reference=config.shared.reference, grid=config.shared.grid,
                           gains=config.controller.rectified)
    j = [r.j for r in exp.run(20)]
    assert j[0] == pytest.approx(0.0221, abs=2e-4)
    assert min(j) < 0.001 and j[-1] < 0.01


def test_gravity_columns_is_checked() -> None:
    with pytest.raises(ConfigError, match=r"rectified.gravity_columns must be one of 'plant', 'printed', got 'yes'"):
        load_config([CONFIG / "paper.yaml"], {"etilc_controller": {"rectified.gravity_columns": "yes"}})


def test_what_s_bar_does_to_the_gains_at_1khz() -> None:
    """Iteration 0 of the paper's run: on [t_eps, T] the median |s_bar|/|s| is 0.89 and dt lambda_max(K)/m_lb
    reaches 0.44; on [0, t_eps) it reaches 13.3. With W = 0 (gamma1 alone) s_bar = s / 1.05."""
    config = load_config([CONFIG / "paper.yaml"])
    exp = OfflineExperiment(config)
    trace = exp.run_iteration(keep_trace=True).trace
    assert trace is not None
    g, dt = config.controller.gains, config.shared.grid.dt_s
    ratios, spectral = [], []
    for j, t in enumerate(trace.times):
        terms = exp.law.tracking_terms(t, trace.q[j], trace.dq[j])  # type: ignore[attr-defined]
        k = g.gamma1 * np.eye(2) + g.gamma3 * terms.w @ terms.w.T
        s_bar = g.sampling.sampled_error(terms.s, k, dt)
        norm = np.linalg.norm(terms.s)
        ratios.append(np.linalg.norm(s_bar) / norm if norm > 0.0 else 1.0)  # s = 0 at t = 0
        spectral.append(dt * np.linalg.eigvalsh(k).max() / g.sampling.inertia_bound_kgm2)
    ratios, spectral = np.array(ratios), np.array(spectral)
    after = trace.times >= 0.6 - 1e-12
    assert np.median(ratios[after]) == pytest.approx(0.89, abs=0.01)
    assert spectral[after].max() == pytest.approx(0.44, abs=0.01)
    assert spectral[~after].max() == pytest.approx(13.3, abs=0.1)
    s = np.array([0.3, -0.2])
    np.testing.assert_allclose(SamplingConfig().sampled_error(s, 5.0 * np.eye(2), dt), s / 1.05, rtol=1e-15)


def test_the_constant_payload_of_comparison_b_is_075_kg() -> None:
    """config/constant_payload.yaml: m_p = 0.75 kg, the mean of the ramp 0.3 t over [0, 5], not 0."""
    config = load_config([CONFIG / "paper.yaml", CONFIG / "constant_payload.yaml"])
    payload = config.sim.arm.payload
    assert (payload.mass0_kg, payload.rate_kgps) == (0.75, 0.0)
    assert payload.mass0_kg == pytest.approx(np.mean(0.3 * np.linspace(0.0, 5.0, 5001)), rel=1e-12)

"""What the proof tracks: the integral of s^T s (41), max_t |theta_k|, max_t |eta_k|, per iteration."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from etilc_ros.cli import main
from etilc_ros.config import load_config
from etilc_ros.experiment import OfflineExperiment
from etilc_ros.laws import desired_error_trajectory
from etilc_ros.metrics import ProofFigures, proof_figures, sup_norm

PAPER = Path(__file__).resolve().parents[1] / "config" / "paper.yaml"
SHORT = {"/**": {"trial.period_s": 1.0}}


def test_s_integral_is_the_sum_of_s_squared_over_the_held_samples() -> None:
    """Recomputed from the trace with (4)-(7): s = dz + lambda z, z = q - q_d - q~d."""
    exp = OfflineExperiment(load_config([PAPER], SHORT), law="etilc")
    exp.run_iteration()
    result = exp.run_iteration(keep_trace=True)
    trace = result.trace
    assert trace is not None
    ref = exp.config.shared.reference
    qd, dqd, _ = ref.sample(trace.times)
    qd0, dqd0, _ = ref.evaluate(0.0)
    e_d, de_d, _ = desired_error_trajectory(result.q0 - qd0, result.dq0 - dqd0, 0.6).sample(trace.times)
    z, dz = trace.q - qd - e_d, trace.dq - dqd - de_d
    s = dz + 5.0 * z
    expected = float(np.sum(s[:-1] * s[:-1]) * 1e-3)  # t = T is not held
    assert result.proof.s_sq_integral == pytest.approx(expected, rel=1e-12)
    assert result.proof.theta_norm == pytest.approx(float(np.max(np.linalg.norm(exp.law.memory.signals["theta"], axis=1))),
                                                    rel=1e-14)
    assert result.proof.eta_norm == sup_norm(exp.law.memory.signals["eta"]) > 0.0


def test_the_s_integral_falls_with_the_iterations_on_the_papers_experiment() -> None:
    """Measured, seed 0: 0.180, 0.0654, 0.0367, 0.0249, 0.0193, 0.0162 rad^2/s; max_t |theta_k| 0.94 -> 1.41,
    max_t |eta_k| 1.00 -> 2.28."""
    results = OfflineExperiment(load_config([PAPER]), law="etilc").run(6)
    s_sq = [r.proof.s_sq_integral for r in results]
    assert all(b < a for a, b in zip(s_sq, s_sq[1:])), s_sq
    assert s_sq[-1] < s_sq[0] / 5.0
    assert all(0.0 < r.proof.theta_norm < 100.0 and 0.0 < r.proof.eta_norm < 100.0 for r in results)


@pytest.mark.parametrize(("law", "has"), [
    ("ptype", (False, False, False)), ("pdtype", (False, False, False)), ("qfiltered", (False, False, False)),
    ("rectified", (True, True, False)), ("robust", (True, True, True)), ("iteration_domain", (True, True, True)),
    ("time_domain", (True, True, True)),
])
def test_laws_without_the_signals_report_none(law: str, has: tuple[bool, bool, bool]) -> None:
    # T = 0.2 s: the reference is fast, and the bounded arm's limits clip (an invalid iteration has no figures)
    exp = OfflineExperiment(load_config([PAPER, PAPER.parent / "unbounded.yaml"],
                                        {"/**": {"trial.period_s": 0.2, "trial.t_eps_s": 0.1}}), law=law)
    proof = exp.run_iteration().proof
    assert tuple(v is not None for v in (proof.s_sq_integral, proof.theta_norm, proof.eta_norm)) == has
    assert proof_figures(exp.law) == proof


def test_offline_json_carries_them(tmp_path: Path) -> None:
    out = tmp_path / "run.json"
    short = tmp_path / "short.yaml"
    short.write_text("/**:\n  ros__parameters:\n    trial:\n      period_s: 1.0\n", encoding="utf-8")
    assert main(["offline", "--config", str(PAPER), "--config", str(short), "--iterations", "2", "--json", str(out)]) == 0
    rows = json.loads(out.read_text(encoding="utf-8"))["iterations"]
    assert all(isinstance(r["s_sq_integral"], float) and r["s_sq_integral"] > 0.0 for r in rows)
    assert all(isinstance(r["theta_norm"], float) and isinstance(r["eta_norm"], float) for r in rows)
    assert main(["offline", "--config", str(PAPER), "--config", str(short), "--iterations", "1", "--law", "ptype",
                 "--json", str(out)]) == 0
    row = json.loads(out.read_text(encoding="utf-8"))["iterations"][0]
    assert row["s_sq_integral"] is None and row["theta_norm"] is None and row["eta_norm"] is None
    assert ProofFigures().as_dict() == {"s_sq_integral": None, "theta_norm": None, "eta_norm": None}

"""config/tuned.yaml: the paper's experiment with gains found by `etilc sweep` (README, "A tuned configuration")."""

from __future__ import annotations

from pathlib import Path

import pytest

from etilc_ros.batch import BatchExperiment
from etilc_ros.config import load_config, read_parameter_file

CONFIG = Path(__file__).resolve().parents[1] / "config"


def test_the_overlay_changes_only_controller_gains() -> None:
    """Same plant, reference, payload and initial-state spread as paper.yaml."""
    sections = read_parameter_file(CONFIG / "tuned.yaml")
    assert set(sections) == {"etilc_controller"}
    assert all(key.startswith("gains.") for key in sections["etilc_controller"])
    paper = load_config([CONFIG / "paper.yaml"])
    tuned = load_config([CONFIG / "paper.yaml", CONFIG / "tuned.yaml"])
    assert tuned.shared == paper.shared and tuned.sim == paper.sim and tuned.controller.law == "etilc"
    g = tuned.controller.gains
    assert (g.lam, g.gamma1, g.gamma2, g.gamma3, g.mu, g.eta_bar) == (20.0, 20.0, 100.0, 5.0, 0.3, 2.0)


def test_j19_is_below_1e_3_for_seeds_0_to_2() -> None:
    """Measured J_19 = 3.23e-4, 3.25e-4, 3.27e-4 rad (the paper's gains: 0.0173); peak |tau| 27.2 N m.
    Over 100 iterations (README): J_99 = 1.07e-4 for all three, below J_19."""
    config = load_config([CONFIG / "paper.yaml", CONFIG / "tuned.yaml"])
    batch = BatchExperiment([config] * 3, [0, 1, 2])
    results = [batch.run_iteration() for _ in range(20)]
    j19 = results[19].j
    assert not results[19].diverged.any()
    assert all(j < 1e-3 for j in j19)
    assert list(j19) == pytest.approx([3.23e-4, 3.25e-4, 3.27e-4], rel=0.01)
    assert max(float(r.max_abs_tau.max()) for r in results) < 28.0
    assert all(results[0].j > 3e-3)  # J_0 = 3.3e-3: the learning, not the first trial, does it

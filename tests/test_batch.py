"""The vectorized trials against the single ones: the same J_k, max |tau| and proof figures, law by law."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from etilc_ros.batch import BATCH_LAWS, BatchError, BatchExperiment
from etilc_ros.config import load_config
from etilc_ros.experiment import DivergenceError, OfflineExperiment
from etilc_ros.laws import LAW_NAMES

CONFIG = Path(__file__).resolve().parents[1] / "config"
# The batch applies no effort limits (etilc_ros/batch): the single runs get the unbounded arm too
UNBOUNDED = CONFIG / "unbounded.yaml"
SHORT = {"/**": {"trial.period_s": 1.2}}
# one gain per law that differs between the trials of a batch
GAIN = {"etilc": ("gains.gamma3", 20.0), "robust": ("robust.gamma4", 5.0), "iteration_domain": ("gains.gamma2", 4.0),
        "time_domain": ("gains.lambda", 8.0), "ptype": ("ptype.learning_gain", [0.5, 0.7]),
        "pdtype": ("feedback.kp", [150.0, 30.0]), "qfiltered": ("qfiltered.cutoff_hz", 8.0),
        "rectified": ("rectified.gamma5", 5.0)}


def config(law: str, overlays: tuple[str, ...] = (), gain: tuple[str, object] | None = None, extra: dict | None = None):
    over: dict = {"/**": dict(SHORT["/**"]), "etilc_controller": {"law": law}}
    for section, values in (extra or {}).items():
        over.setdefault(section, {}).update(values)
    if gain is not None:
        over["etilc_controller"][gain[0]] = gain[1]
    return load_config([CONFIG / "paper.yaml", *(CONFIG / o for o in overlays), UNBOUNDED], over)


def compare(configs: list, seeds: list[int], iterations: int = 2) -> None:
    batch = BatchExperiment(configs, seeds)
    results = [batch.run_iteration() for _ in range(iterations)]
    for i, (cfg, seed) in enumerate(zip(configs, seeds)):
        single = OfflineExperiment(cfg, seed=seed).run(iterations)
        for k, r in enumerate(single):
            b = results[k]
            assert not b.diverged[i]
            assert b.j[i] == pytest.approx(r.j, rel=1e-9, abs=1e-12), (i, k)
            assert b.max_abs_tau[i] == pytest.approx(r.max_abs_tau, rel=1e-9), (i, k)
            for name in ("s_sq_integral", "theta_norm", "eta_norm"):
                expected, got = getattr(r.proof, name), getattr(b, name)
                assert (got is None) == (expected is None), name
                if expected is not None:
                    assert got[i] == pytest.approx(expected, rel=1e-9), (name, i, k)


def test_every_law_has_a_vectorized_form() -> None:
    assert set(BATCH_LAWS) == set(LAW_NAMES)


@pytest.mark.parametrize("law", BATCH_LAWS)
def test_a_batch_is_the_single_runs(law: str) -> None:
    """Three trials: two seeds at the config's gains, one seed at another gain."""
    base = config(law)
    compare([base, base, config(law, gain=GAIN[law])], [0, 3, 1])


@pytest.mark.parametrize(("law", "overlays", "extra"), [
    ("robust", ("disturbed.yaml",), {}),
    ("rectified", ("constant_payload.yaml",), {"etilc_controller": {"rectified.reference_velocity": "filtered"}}),
    ("etilc", (), {"/**": {"robot.gravity_mps2": 9.81}}),
    ("rectified", (), {"/**": {"robot.gravity_mps2": 9.81}}),
    ("etilc", (), {"etilc_sim": {"integrator.substeps": 2}}),
])
def test_plant_variants(law: str, overlays: tuple[str, ...], extra: dict) -> None:
    """The disturbance of Remark 5, a constant payload, gravity, RK4 sub-steps."""
    c = config(law, overlays, extra=extra)
    compare([c, c], [0, 2])


def test_a_diverging_trial_is_marked_at_the_iteration_the_single_run_stops() -> None:
    """The literal law at 1 kHz diverges (docs/deviations.md); beside it a converging trial runs on."""
    literal = load_config([CONFIG / "paper.yaml", UNBOUNDED], {"etilc_controller": {"sampling.mode": "literal"}})
    implicit = load_config([CONFIG / "paper.yaml", UNBOUNDED])
    single = OfflineExperiment(literal)
    with pytest.raises(DivergenceError) as info:
        for _ in range(5):
            single.run_iteration()
    with pytest.raises(BatchError, match=r"trial 1 differs from trial 0 in more than numeric gains and seed"):
        BatchExperiment([literal, implicit], [0, 0])
    batch = BatchExperiment([literal, literal], [0, 1])
    first = None
    for k in range(info.value.k + 1):
        result = batch.run_iteration()
        if result.diverged[0] and first is None:
            first = k
        if not result.diverged[0]:
            assert np.isfinite(result.j[0])
    assert first == info.value.k


def test_bad_batches() -> None:
    c = config("etilc")
    with pytest.raises(BatchError, match=r"need one seed per config, got 1 configs and 2 seeds"):
        BatchExperiment([c], [0, 1])
    other = config("etilc", extra={"etilc_sim": {"plant.p1": 3.0}})
    with pytest.raises(BatchError, match=r"trial 1 differs from trial 0"):
        BatchExperiment([c, other], [0, 0])


def test_an_arm_without_a_batch_form_is_refused() -> None:
    import dataclasses

    class OtherArm:  # any other arm model (e.g. one built from a URDF)
        pass

    c = config("etilc")
    other = dataclasses.replace(c, sim=dataclasses.replace(c.sim, arm=OtherArm()))
    with pytest.raises(BatchError, match=r"the vectorized trials need an arm model with a batch form .*, not OtherArm"):
        BatchExperiment([other], [0])


@pytest.mark.parametrize("law", ["etilc", "robust", "iteration_domain", "time_domain", "ptype", "pdtype"])
def test_a_panda_batch_is_the_single_runs(law: str) -> None:
    """The 7-joint Panda (config/panda.yaml): a batch of two seeds and another gain equals the single runs."""
    def panda(gain: tuple[str, object] | None = None):
        # the unbounded Panda, as config/unbounded.yaml is for the two-link arm: the batch applies no limits
        over: dict = {"/**": {"trial.period_s": 0.3, "trial.t_eps_s": 0.1, "limits.effort_nm": [1.0e9] * 7,
                              "limits.effort_rate_nm_per_s": 1.0e15, "abort.max_tau_nm": 1.0e15},
                      "etilc_trial_manager": {"abort.max_j_rad": 1.0e9}, "etilc_controller": {"law": law}}
        if gain is not None:
            over["etilc_controller"][gain[0]] = gain[1]
        return load_config([CONFIG / "panda.yaml"], over)
    other = {"etilc": ("gains.gamma3", 20.0), "robust": ("robust.gamma4", 5.0), "iteration_domain": ("gains.gamma2", 4.0),
             "time_domain": ("gains.lambda", 8.0), "ptype": ("ptype.learning_gain", [0.5] * 7),
             "pdtype": ("feedback.kp", [150.0] * 7)}[law]
    compare([panda(), panda(), panda(other)], [0, 3, 1])

"""The vectorized trials against the single ones: the same J_k, max |tau| and proof figures, law by law;
and where the limits bite, the same clips, the same invalid iteration, the same status and reason."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from etilc_ros.batch import BATCH_LAWS, BatchError, BatchExperiment
from etilc_ros.batch.experiment import ABORTED, DIVERGED, RUNNING
from etilc_ros.config import load_config
from etilc_ros.experiment import DivergenceError, IterationResult, OfflineExperiment, TrialAborted
from etilc_ros.laws import LAW_NAMES

CONFIG = Path(__file__).resolve().parents[1] / "config"
# the laws' math without the limits (the tests below with limits: `test_*_as_the_single_run*`)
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
    assert (result.status[0], result.end_reason[0]) == (DIVERGED, str(info.value))  # the same sample, the same words
    assert not result.counted[0]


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
        # the unbounded Panda, as config/unbounded.yaml is for the two-link arm: the laws' math alone (with the
        # limits: test_a_clipped_panda_and_one_past_abort_max_tau_as_the_single_runs)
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


# -- where the limits bite ---------------------------------------------------------------------------
def single_run(config, seed: int, iterations: int) -> tuple[list[IterationResult], str, str]:
    """The rows, status and reason of `etilc offline` (etilc_ros/cli.py's cmd_offline)."""
    rows: list[IterationResult] = []
    try:
        OfflineExperiment(config, seed=seed).run(iterations, rows.append)
    except TrialAborted as err:
        return rows, ABORTED, err.reason
    except DivergenceError as err:
        return rows, DIVERGED, str(err)
    return rows, RUNNING, ""


def compare_verdicts(configs: list, seeds: list[int], iterations: int) -> list[tuple[str, str, int]]:
    """Every trial of the batch against its single run: the iterations it has a J_k for (the single
    run's rows), J_k to 1e-9, max |tau|, the clips and why each iteration is invalid, and the
    status and reason it ends with. Returns (status, reason, rows) per trial."""
    batch = BatchExperiment(configs, seeds)
    results = [batch.run_iteration() for _ in range(iterations)]
    out = []
    for i, (cfg, seed) in enumerate(zip(configs, seeds)):
        rows, status, reason = single_run(cfg, seed, iterations)
        counted = [r for r in results if r.counted[i]]
        assert [r.k for r in counted] == [row.k for row in rows], i
        for b, row in zip(counted, rows):
            assert b.j[i] == pytest.approx(row.j, rel=1e-9, abs=1e-12), (i, row.k)
            assert b.max_abs_tau[i] == pytest.approx(row.max_abs_tau, rel=1e-9), (i, row.k)
            assert (int(b.clamped[i]), b.reason[i]) == (row.clamped, row.reason), (i, row.k)
        assert (results[-1].status[i], results[-1].end_reason[i]) == (status, reason), i
        assert results[-1].diverged[i] == (status == DIVERGED)
        out.append((status, reason, len(rows)))
    return out


def test_a_clipped_panda_and_one_past_abort_max_tau_as_the_single_runs() -> None:
    """config/panda.yaml (the URDF's effort limits, abort.max_tau_nm unset: 10 x 87 N m) with T = 0.3 s: seed 0
    passes |tau| = 870 N m within iteration 1 (no J_1), seed 3 clips in iteration 2 (invalid, its
    J_2 listed); one batch, each trial as its single run, the first stopping while the other runs on."""
    c = load_config([CONFIG / "panda.yaml"], {"/**": {"trial.period_s": 0.3, "trial.t_eps_s": 0.1}})
    (s0, r0, n0), (s3, r3, n3) = compare_verdicts([c, c], [0, 3], 4)
    assert (s0, n0) == (ABORTED, 1)
    assert re.fullmatch(r"etilc_controller: \|tau\| = [\d.]+ N m at sample \d+ exceeds abort.max_tau_nm = 870", r0)
    assert (s3, n3) == (ABORTED, 3)
    assert re.fullmatch(r"iteration 2 was invalid \(a clip repeats .*\): \d+ commands clipped to the effort limits "
                        r"\(first at sample \d+: panda_joint\d .* N m by limits.effort_nm \d+\)", r3)


def test_a_rate_limited_command_as_the_single_run() -> None:
    """pdtype's first command (-26.4 N m on joint 1) past a rate limit of 20 N m per sample: sample 0
    is clipped from zero effort (only it: the next commands are within 20 N m of it), iteration 0 is
    invalid and the trial ends, in the batch as alone."""
    c = config("pdtype", extra={"/**": {"limits.effort_rate_nm_per_s": 2.0e4}})
    outcomes = compare_verdicts([c, c], [0, 1], 2)
    for status, reason, rows in outcomes:
        assert (status, rows) == (ABORTED, 1)
        assert re.search(r"\): 1 commands clipped to the effort limits \(first at sample 0: joint1 -2\d\.\d+ -> -20 N m "
                         r"by limits.effort_rate_nm_per_s from the last command 0\)$", reason), reason


def test_abort_max_j_rad_per_trial_in_one_batch() -> None:
    """ptype (T = 1.2 s, J_1 = 1.145 rad): the trial with abort.max_j_rad = 1 ends after J_1 (listed, as
    offline lists it), its neighbour with the config's 50 runs all four iterations."""
    bounded = load_config([CONFIG / "paper.yaml"], {"/**": dict(SHORT["/**"]), "etilc_controller": {"law": "ptype"},
                                                   "etilc_trial_manager": {"abort.max_j_rad": 1.0}})
    free = load_config([CONFIG / "paper.yaml"], {"/**": dict(SHORT["/**"]), "etilc_controller": {"law": "ptype"}})
    (s_bounded, r_bounded, n_bounded), (s_free, r_free, n_free) = compare_verdicts([bounded, free], [0, 0], 4)
    assert (s_bounded, r_bounded, n_bounded) == (ABORTED, "J_1 = 1.14462 rad exceeds abort.max_j_rad = 1", 2)
    assert (s_free, r_free, n_free) == (RUNNING, "", 4)

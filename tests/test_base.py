"""The lifecycle shared by the learning laws, the sample grid and the saturation (16)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from etilc_ros.config import load_config, make_law
from etilc_ros.laws import LAW_NAMES, CosineReference, LawError, LearningLaw, TrialGrid, saturate
from etilc_ros.laws.etilc import EtilcGains, EtilcLaw
from etilc_sim import TwoLinkGeometry

PAPER = Path(__file__).resolve().parents[1] / "config" / "paper.yaml"
DT = 1e-3
Q0, DQ0 = np.array([1.05, 0.85]), np.array([0.01, 0.02])


def new_law(name: str) -> LearningLaw:
    config = load_config([PAPER])
    return make_law(config.controller, config.shared, name)


@pytest.fixture(params=LAW_NAMES)
def law(request: pytest.FixtureRequest) -> LearningLaw:
    return new_law(request.param)


def test_update_before_start_iteration(law: LearningLaw) -> None:
    with pytest.raises(LawError, match=r"update\(\) called outside an iteration: call start_iteration\(\) first"):
        law.update(0.0, DT, Q0, DQ0)


def test_update_after_end_iteration(law: LearningLaw) -> None:
    law.start_iteration(Q0, DQ0)
    law.update(0.0, DT, Q0, DQ0)
    law.end_iteration()
    with pytest.raises(LawError, match=r"update\(\) called outside an iteration"):
        law.update(DT, DT, Q0, DQ0)


@pytest.mark.parametrize("dt", [2e-3, 1e-4, 0.0])
def test_wrong_dt(law: LearningLaw, dt: float) -> None:
    law.start_iteration(Q0, DQ0)
    with pytest.raises(LawError, match=rf"dt={dt} differs from the configured trial.dt_s=0.001"):
        law.update(0.0, dt, Q0, DQ0)


def test_repeated_tick(law: LearningLaw) -> None:
    law.start_iteration(Q0, DQ0)
    law.update(0.0, DT, Q0, DQ0)
    law.update(DT, DT, Q0, DQ0)
    with pytest.raises(LawError, match=r"sample 1 \(t=0\.001000 s\) is not after the last one \(1\)"):
        law.update(DT, DT, Q0, DQ0)


def test_tick_back_in_time(law: LearningLaw) -> None:
    law.start_iteration(Q0, DQ0)
    law.update(5 * DT, DT, Q0, DQ0)
    with pytest.raises(LawError, match=r"sample 2 \(t=0\.002000 s\) is not after the last one \(5\)"):
        law.update(2 * DT, DT, Q0, DQ0)


@pytest.mark.parametrize("t", [-0.01, 5.01])
def test_time_outside_the_trial(law: LearningLaw, t: float) -> None:
    law.start_iteration(Q0, DQ0)
    with pytest.raises(LawError, match=r"trial time .* s is outside \[0, 5\.0\] s"):
        law.update(t, DT, Q0, DQ0)


def test_end_iteration_outside_an_iteration(law: LearningLaw) -> None:
    with pytest.raises(LawError, match=r"end_iteration\(\) called outside an iteration"):
        law.end_iteration()


def test_bad_initial_state(law: LearningLaw) -> None:
    with pytest.raises(LawError, match=r"initial state must have 2 joints, got \(3,\), \(2,\)"):
        law.start_iteration(np.zeros(3), DQ0)
    with pytest.raises(LawError, match=r"initial state is not finite"):
        law.start_iteration(np.array([np.nan, 0.0]), DQ0)
    assert not law.active


def test_jitter_within_half_a_sample_is_tolerated(law: LearningLaw) -> None:
    law.start_iteration(Q0, DQ0)
    law.update(0.0, DT, Q0, DQ0)
    law.update(DT + 0.4 * DT, DT, Q0, DQ0)  # sample 1
    with pytest.raises(LawError, match=r"sample 1 .* is not after the last one \(1\)"):
        law.update(DT - 0.4 * DT, DT, Q0, DQ0)


def test_iteration_counter_and_memory_commit(law: LearningLaw) -> None:
    assert law.iteration == 0 and not law.active
    law.start_iteration(Q0, DQ0)
    assert law.active
    for j in range(4):
        law.update(j * DT, DT, Q0 + 0.01 * j, DQ0)
    law.end_iteration()
    assert law.iteration == 1 and not law.active
    learned = {k: v[:4].copy() for k, v in law.memory.signals.items()}
    assert any(np.any(v != 0.0) for v in learned.values())
    # samples that were not reached keep what was there (zero for k = 0)
    for values in law.memory.signals.values():
        np.testing.assert_array_equal(values[4:], 0.0)


def test_abort_keeps_the_last_memory(law: LearningLaw) -> None:
    law.start_iteration(Q0, DQ0)
    law.update(0.0, DT, Q0, DQ0)
    law.abort_iteration()
    assert law.iteration == 0 and not law.active
    for values in law.memory.signals.values():
        np.testing.assert_array_equal(values, 0.0)


def test_skipped_samples_keep_the_previous_iterations_values() -> None:
    law = new_law("ptype")
    law.start_iteration(Q0, DQ0)
    for j in range(3):
        law.update(j * DT, DT, Q0, DQ0)
    law.end_iteration()
    first = law.memory.signals["tau"].copy()
    law.start_iteration(Q0, DQ0)
    law.update(0.0, DT, Q0, DQ0)
    law.update(2 * DT, DT, Q0, DQ0)  # sample 1 is missed
    law.end_iteration()
    np.testing.assert_array_equal(law.memory.signals["tau"][1], first[1])
    assert not np.array_equal(law.memory.signals["tau"][2], first[2])


def test_reference_and_model_sizes_must_agree() -> None:
    with pytest.raises(LawError, match=r"reference has 3 joints, the model 2"):
        EtilcLaw(model=TwoLinkGeometry(), reference=CosineReference((0.1, 0.2, 0.3), (1.0, 1.0, 1.0)),
                 grid=TrialGrid(), gains=EtilcGains())


def test_grid() -> None:
    grid = TrialGrid(period_s=5.0, dt_s=1e-3)
    assert grid.n_ticks == 5000 and grid.n_samples == 5001
    times = grid.times()
    assert times.shape == (5001,) and times[0] == 0.0
    assert times[-1] == pytest.approx(5.0, rel=1e-15)
    assert grid.index(0.0) == 0 and grid.index(5.0) == 5000 and grid.index(0.0123) == 12


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"period_s": 0.0}, r"period_s and dt_s must be > 0, got 0\.0, 0\.001"),
        ({"dt_s": -1e-3}, r"period_s and dt_s must be > 0"),
        ({"period_s": 1.0, "dt_s": 3e-3}, r"trial\.period_s=1\.0 is not a whole number of dt_s=0\.003"),
    ],
)
def test_bad_grid(kwargs: dict, message: str) -> None:
    with pytest.raises(LawError, match=message):
        TrialGrid(**kwargs)


def test_saturate_is_eq16() -> None:
    x = np.array([-40.0, -30.0, -1.5, 0.0, 2.0, 30.0, 31.0])
    np.testing.assert_array_equal(saturate(x, 30.0), [-30.0, -30.0, -1.5, 0.0, 2.0, 30.0, 30.0])
    np.testing.assert_array_equal(saturate(x, 30.0), np.sign(x) * np.minimum(np.abs(x), 30.0))


def test_sample_after_takes_the_nearest_sample_once() -> None:
    grid = TrialGrid(period_s=0.01, dt_s=1e-3)  # samples 0..10
    ms = 1_000_000
    assert grid.sample_after(0, -1) == 0
    assert grid.sample_after(int(1.4 * ms), 0) == 1  # jitter: still the nearest
    assert grid.sample_after(int(1.6 * ms), 1) == 2
    assert grid.sample_after(int(2.4 * ms), 2) == 3  # early, but 2 is taken: the next one
    assert grid.sample_after(int(5.2 * ms), 3) == 5  # sample 4 got no state: a gap
    assert grid.sample_after(int(9.6 * ms), 5) == 10  # nearest T: the end
    assert grid.sample_after(int(25 * ms), 5) == 10  # long past T: the first state after T ends it

"""The paper's claims (section VI) with the paper's gains at 1 kHz, 20 iterations, seed 0.

Measured with seed 0 (J in rad):
  etilc                        J_0 = 0.0745, J_19 = 0.0173  converges
  ptype (eq. 50)               grows to J_19 ~ 494          does not converge
  rectified, ramp payload      J_0 = 0.131,  J_19 = 0.080   does not converge
  rectified, constant payload  J_0 = 0.115,  J_19 = 0.108   does not converge (the paper says it does)
  rectified filtered, constant J_0 = 0.094,  J_19 = 0.0158  converges
  robust, disturbed plant      J_0 = 0.0645, J_19 = 0.011   converges
The paper's law taken literally at the sample (sampling.mode: literal) diverges at 1 kHz and
converges at 10 kHz.
"""

from __future__ import annotations

import functools
import math
from pathlib import Path

import numpy as np
import pytest

from etilc_ros.config import load_config
from etilc_ros.experiment import DivergenceError, IterationResult, OfflineExperiment, check_finite

REPO = Path(__file__).resolve().parents[1]
CONFIG = REPO / "config"
ITERATIONS = 20

SCENARIOS: dict[str, tuple[tuple[str, ...], str, dict]] = {
    "etilc": ((), "etilc", {}),
    "ptype": (("unbounded.yaml",), "ptype", {}),  # the bounded arm clips at k = 6 (docs/safety.md)
    "rectified": ((), "rectified", {}),
    "robust_disturbed": (("disturbed.yaml",), "robust", {}),
    "rectified_constant": (("constant_payload.yaml",), "rectified", {}),
    "rectified_filtered_constant": (
        ("constant_payload.yaml",), "rectified", {"etilc_controller": {"rectified.reference_velocity": "filtered"}}
    ),
}


def experiment(overlays: tuple[str, ...], law: str, overrides: dict | None = None) -> OfflineExperiment:
    paths = [CONFIG / "paper.yaml"] + [CONFIG / name for name in overlays]
    return OfflineExperiment(load_config(paths, overrides), law=law)


@functools.lru_cache(maxsize=None)
def outcome(name: str) -> list[IterationResult] | DivergenceError:
    """The 20 iterations of a scenario (run once per test session), or how it diverged."""
    overlays, law, overrides = SCENARIOS[name]
    exp = experiment(overlays, law, overrides)
    results: list[IterationResult] = []
    try:
        for _ in range(ITERATIONS):
            results.append(exp.run_iteration())
    except DivergenceError as err:
        return err
    return results


def converged_run(name: str) -> list[float]:
    result = outcome(name)
    assert not isinstance(result, DivergenceError), str(result)
    j = [r.j for r in result]
    assert len(j) == ITERATIONS and all(math.isfinite(v) for v in j)
    assert all(math.isfinite(r.max_abs_tau) for r in result)
    return j


def test_etilc_converges() -> None:
    j = converged_run("etilc")
    assert j[-1] < j[0] / 3.0
    assert j[-1] < 0.025


def test_etilc_reproduces_the_recorded_run() -> None:
    """A regression anchor: seed 0 gives these figures to round-off (any change is a change of results)."""
    j = converged_run("etilc")
    assert j[0] == pytest.approx(0.07454147370538328, rel=1e-9)
    assert j[-1] == pytest.approx(0.017326855768837024, rel=1e-9)


def test_ptype_does_not_converge() -> None:
    """Comparison A with arbitrary initial errors: the error grows instead (fig. 18)."""
    result = outcome("ptype")
    if isinstance(result, DivergenceError):
        return
    j = [r.j for r in result]
    assert j[-1] > j[0]
    assert j[-1] > 10 * j[0]  # measured: 1.63 -> ~494


def test_rectified_does_not_converge_with_a_time_varying_payload() -> None:
    """Comparison B: its lumped regressor (55) cannot follow m_p = 0.3 t."""
    j = converged_run("rectified")
    assert j[-1] > j[0] / 3.0
    assert j[-1] > 3.0 * converged_run("etilc")[-1]


def test_robust_converges_with_a_disturbance() -> None:
    """Remark 5 with |d_k| <= 0.5 N m, a new phase every iteration."""
    j = converged_run("robust_disturbed")
    assert j[-1] < j[0] / 3.0


def test_rectified_literal_does_not_converge_even_with_a_constant_payload() -> None:
    """Contradicts the paper's statement that Comparison B works for constant parameters: with W_r
    evaluated at (dq_r, ddq_r) as (51) is printed, J stays near J_0 (0.115 -> 0.108)."""
    j = converged_run("rectified_constant")
    assert j[-1] > j[0] / 3.0
    assert j[-1] > 0.5 * j[0]


def test_rectified_filtered_converges_with_a_constant_payload() -> None:
    """With the Slotine-Li reference velocity the same law converges (0.094 -> 0.016)."""
    j = converged_run("rectified_filtered_constant")
    assert j[-1] < j[0] / 3.0
    assert j[-1] < converged_run("rectified_constant")[-1] / 3.0


def test_literal_sampling_diverges_at_1khz() -> None:
    """The paper's law evaluated at the sample as is: the same-sample gain gamma3 W W^T destabilizes
    the held loop at 1 kHz (docs/deviations.md)."""
    exp = experiment(("unbounded.yaml",), "etilc", {"etilc_controller": {"sampling.mode": "literal"}})
    with pytest.raises(DivergenceError, match=r"iteration [0-4] diverged at t = .* s: "):
        for _ in range(5):
            exp.run_iteration()


def test_literal_sampling_converges_at_10khz() -> None:
    """The same literal law at dt = 1e-4 s: J decreases every iteration (measured 0.0689, 0.0498,
    0.0421, 0.0373)."""
    exp = experiment((), "etilc", {"etilc_controller": {"sampling.mode": "literal"}, "/**": {"trial.dt_s": 1e-4}})
    results = exp.run(4)
    j = [r.j for r in results]
    assert all(math.isfinite(v) for v in j)
    assert all(b < a for a, b in zip(j, j[1:])), j
    assert max(r.max_abs_tau for r in results) < 100.0


# -- the loop itself ---------------------------------------------------------------------
SHORT = {"/**": {"trial.period_s": 1.0}}


def test_trace_and_results() -> None:
    exp = experiment((), "etilc", SHORT)
    seen: list[int] = []
    results = exp.run(2, on_iteration=lambda r: seen.append(r.k))
    assert seen == [0, 1] and [r.k for r in results] == [0, 1]
    result = exp.run_iteration(keep_trace=True)
    assert result.k == 2 and result.trace is not None
    trace = result.trace
    assert trace.times.shape == (1001,) and trace.q.shape == trace.dq.shape == trace.tau.shape == (1001, 2)
    np.testing.assert_array_equal(trace.q[0], result.q0)
    np.testing.assert_array_equal(trace.dq[0], result.dq0)
    assert result.max_abs_tau == pytest.approx(float(np.max(np.abs(trace.tau))), rel=0, abs=0)
    qd, _, _ = exp.config.shared.reference.sample(trace.times)
    after = trace.times >= 0.6 - 1e-12
    assert result.j == pytest.approx(float(np.max(np.sum(np.abs(trace.q - qd), axis=1)[after])), rel=1e-15)
    d = result.as_dict()
    assert set(d) == {"k", "valid", "reason", "J", "max_abs_tau", "q0", "dq0", "clamped", "s_sq_integral", "theta_norm",
                      "eta_norm"}
    assert d["k"] == 2 and d["valid"] is True and d["reason"] == "" and d["clamped"] == 0


def test_initial_states_follow_seed_and_iteration() -> None:
    a = experiment((), "ptype", SHORT).run(2)
    b = OfflineExperiment(load_config([CONFIG / "paper.yaml"], SHORT), law="ptype", seed=0).run(2)
    c = OfflineExperiment(load_config([CONFIG / "paper.yaml"], SHORT), law="ptype", seed=1).run(1)
    np.testing.assert_array_equal(a[1].q0, b[1].q0)
    assert a[0].j == b[0].j and a[1].j == b[1].j
    assert not np.array_equal(a[0].q0, a[1].q0)
    assert not np.array_equal(a[0].q0, c[0].q0)


@pytest.mark.parametrize(
    ("x", "tau", "message"),
    [
        (np.array([np.nan, 0.0, 0.0, 0.0]), np.zeros(2), r"iteration 3 diverged at t = 1\.250 s: state is not finite"),
        (np.zeros(4), np.array([0.0, np.inf]), r"iteration 3 diverged at t = 1\.250 s: torque is not finite"),
        (np.zeros(4), np.array([0.0, 2e6]), r"iteration 3 diverged at t = 1\.250 s: \|torque\| reached 2e\+06"),
        (np.array([0.0, 0.0, -5e6, 0.0]), np.zeros(2), r"\|state\| reached 5e\+06"),
    ],
)
def test_check_finite(x: np.ndarray, tau: np.ndarray, message: str) -> None:
    with pytest.raises(DivergenceError, match=message) as info:
        check_finite(3, 1.25, x, tau)
    assert info.value.k == 3 and info.value.t == 1.25


def test_check_finite_accepts_sane_values() -> None:
    check_finite(0, 0.0, np.ones(4), np.full(2, 1e5))

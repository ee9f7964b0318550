"""J_k = max over [t_eps, T] of |q~1| + |q~2|, and max |tau|."""

from __future__ import annotations

import numpy as np

from etilc_ros.laws import CosineReference
from etilc_ros.metrics import IterationMetrics, LoopStatistics, PublishedStates


def test_j_counts_from_t_eps_only() -> None:
    ref = CosineReference()
    m = IterationMetrics(ref, 0.6)
    qd0, _, _ = ref.evaluate(0.0)
    m.observe(0.0, qd0 + 1.0, np.array([1.0, -2.0]))  # large error before t_eps: ignored
    qd, _, _ = ref.evaluate(0.6)
    m.observe(0.6, qd + np.array([0.01, -0.02]), np.array([0.5, 0.5]))
    qd, _, _ = ref.evaluate(1.0)
    m.observe(1.0, qd + np.array([-0.005, 0.001]), np.array([-3.0, 0.0]))
    assert abs(m.j_k - 0.03) < 1e-12
    assert m.max_abs_tau == 3.0 and m.samples == 3 and m.finite
    m.reset()
    assert (m.j_k, m.max_abs_tau, m.samples) == (0.0, 0.0, 0)


def test_nan_is_caught() -> None:
    ref = CosineReference()
    m = IterationMetrics(ref, 0.6)
    m.observe(1.0, np.array([np.nan, 0.0]), np.array([0.0, 0.0]))
    qd, _, _ = ref.evaluate(1.1)
    m.observe(1.1, qd + 0.5, np.array([0.0, 0.0]))  # a later finite sample must not hide the NaN
    assert np.isnan(m.j_k) and not m.finite
    m.reset()
    m.observe(0.0, np.zeros(2), np.array([np.inf, 0.0]))
    assert not m.finite


def test_nan_torque_is_kept() -> None:
    m = IterationMetrics(CosineReference(), 0.6)
    m.observe(0.0, np.zeros(2), np.array([np.nan, 0.0]))
    m.observe(0.001, np.zeros(2), np.array([5.0, 0.0]))
    assert np.isnan(m.max_abs_tau) and not m.finite


def test_loop_statistics_count_late_within_ticks() -> None:
    stats = LoopStatistics()
    for on_time in (True, False, True, False, False):
        stats.step(on_time, watchdog=not on_time)
    assert (stats.ticks, stats.late, stats.watchdog) == (5, 3, 3)
    assert stats.late <= stats.ticks
    stats.reset()
    assert stats.as_dict()["ticks"] == 0 and np.isnan(stats.as_dict()["latency_p99_s"])


def test_every_answer_has_its_latency_late_ones_too() -> None:
    period = 1_000_000
    published = PublishedStates(capacity=16, period_ns=period)
    t0 = 5 * period + 123  # stamps on a grid that is not a multiple of the period
    for j in range(4):
        published.published(t0 + j * period, 10.0 + j * 1e-3)
    assert published.answered(t0, 10.0004)  # on time: 0.4 ms
    assert published.answered(t0 + period, 10.0035)  # after two newer states: 2.5 ms, still recorded
    assert published.answered(t0 + period, 10.009)  # a second answer keeps the first one's latency
    assert not published.answered(t0 + 9 * period, 10.01)  # never published
    published.published(t0 + 3 * period, 10.02)  # a republished state counts from its last publication
    assert published.answered(t0 + 3 * period, 10.0201)
    stats = LoopStatistics()
    published.collect(stats, t0, 4)
    assert stats.answered == 3 and stats.unanswered == 1  # state 2 never got an answer
    assert np.allclose(sorted(stats.latencies_s), [1e-4, 4e-4, 2.5e-3])
    assert published.latency_of(t0 + 2 * period) is None
    figures = stats.as_dict()
    assert figures["latency_max_s"] == max(stats.latencies_s) > 2e-3  # not censored at one period


def test_the_ring_forgets_states_older_than_its_capacity() -> None:
    period = 1_000_000
    published = PublishedStates(capacity=4, period_ns=period)
    for j in range(6):
        published.published(j * period, j * 1e-3)
    assert not published.answered(0, 1.0) and published.answered(5 * period, 0.0052)
    stats = LoopStatistics()
    published.collect(stats, 2 * period, 4)
    assert stats.answered == 1 and stats.unanswered == 3

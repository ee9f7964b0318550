"""The per-sample kernels the single law and the batch share give each trial of a batch the one
arm's numbers bit for bit: (49)'s regressor and the sampled error of two joints (a sweep's
trial is the single run, also where round-off would be amplified: a diverging trial, a
20-iteration high-gain search)."""

from __future__ import annotations

import numpy as np
import pytest

from etilc_ros.laws.sampling import implicit_error
from etilc_sim.two_link import TwoLinkGeometry

B = 16


def states(seed: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [rng.normal(size=(B, 2)) * np.exp(rng.normal(size=(B, 2))) for _ in range(4)]


@pytest.mark.parametrize("gravity", [0.0, 9.81])
def test_the_batch_regressor_is_each_arm_s_bit_for_bit(gravity: float) -> None:
    geometry = TwoLinkGeometry(gravity_mps2=gravity)
    for seed in range(20):
        q, dq, db, ddb = states(seed)
        batch = geometry.stacked_regressor(q, dq, db, ddb)
        assert batch.shape == (B, 2, 7) and batch.flags.c_contiguous
        for i in range(B):
            np.testing.assert_array_equal(batch[i], geometry.stacked_regressor(q[i], dq[i], db[i], ddb[i]))


@pytest.mark.parametrize("gravity", [0.0, 9.81])
def test_the_regressor_is_eq_49(gravity: float) -> None:
    """Against (49) written out directly (a reference, to round-off)."""
    g = TwoLinkGeometry(l1_m=0.9, l2_m=0.7, gravity_mps2=gravity)
    l1, l2 = g.l1_m, g.l2_m
    (q1, q2), (dq1, dq2), (db1, db2), (a1, a2) = (v[0] for v in states(3))
    c2, s2, c1, c12 = np.cos(q2), np.sin(q2), np.cos(q1), np.cos(q1 + q2)
    v1, v2, v3 = l1**2 + l2**2 + 2 * l1 * l2 * c2, l2**2 + l1 * l2 * c2, l2**2
    cor1, cor2 = s2 * (dq2 * db1 + (dq1 + dq2) * db2), s2 * dq1 * db1
    xi1, xi2 = (db1 + dq1) / 2, (db2 + dq2) / 2
    k = gravity / l1
    phi = [[a1 + k * c1, (2 * a1 + a2) * c2 - cor1 + k * c12, a2 - k * c1], [0.0, a1 * c2 + cor2 + k * c12, a1 + a2]]
    w = [[v1 * a1 + v2 * a2 - l1 * l2 * cor1 + gravity * (l1 * c1 + l2 * c12), a1 + a2, v1 * xi1 + v2 * xi2, xi1 + xi2],
         [v2 * a1 + v3 * a2 + l1 * l2 * cor2 + gravity * l2 * c12, a1 + a2, v2 * xi1 + v3 * xi2, xi1 + xi2]]
    got = g.stacked_regressor(np.array([q1, q2]), np.array([dq1, dq2]), np.array([db1, db2]), np.array([a1, a2]))
    np.testing.assert_allclose(got, np.hstack((phi, w)), rtol=1e-13, atol=1e-13)


@pytest.mark.parametrize("diagonal", ["shared", "per_trial", "per_joint"])
@pytest.mark.parametrize("weight", ["shared", "per_trial", "one"])
def test_the_batch_sampled_error_is_each_arm_s_bit_for_bit(diagonal: str, weight: str) -> None:
    rng = np.random.default_rng(7)
    w = rng.normal(size=(B, 2, 4)) * 30.0
    ww = w @ w.transpose(0, 2, 1)
    s = rng.normal(size=(B, 2))
    c = np.array(1e-3 / 0.05)
    gains = {"shared": np.array(5.0), "per_trial": rng.uniform(1.0, 20.0, size=(B, 1)),
             "per_joint": rng.uniform(1.0, 20.0, size=(B, 2)), "one": 1.0}
    d, k = gains[diagonal], gains[weight]
    batch = implicit_error(c, ww, k, d, s)
    for i in range(B):
        d_i = d if np.ndim(d) == 0 else (d[i] if diagonal == "per_joint" else d[i, 0])
        k_i = k if np.ndim(k) == 0 else k[i, 0]
        one = implicit_error(float(c), ww[i], float(k_i), float(d_i) if np.ndim(d_i) == 0 else d_i, s[i])
        np.testing.assert_array_equal(batch[i], one)
    diagonals = np.broadcast_to(d, (B, 2))
    a = np.eye(2) + c * (np.asarray(k, dtype=float).reshape(-1, 1, 1) * ww + diagonals[:, :, None] * np.eye(2))
    np.testing.assert_allclose(batch, np.linalg.solve(a, s[..., None])[..., 0], rtol=1e-12)

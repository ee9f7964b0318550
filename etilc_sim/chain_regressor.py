"""Regressors of a serial chain, linear in the inertial parameters: Property 3 for n joints.

`slotine_li_regressor` returns `Y(q, dq, db, ddb)` of shape `(n, 10 (n + 1))` with

    Y @ parameters.ravel() = M ddb + C(q, dq) db + G,

C the Christoffel-consistent matrix of `chain_dynamics.coriolis_matrix`; block b holds the
columns of body b's `pi` (the last block: the payload in the tip frame). `payload_rate_regressor`
returns the `(n, 10)` columns of `F xi = J^T I(dpi_p) J xi`, linear in the payload's rates
`dpi_p`. Derivation: docs/n_joint_dynamics.md.

Per body, in its own frame, the force that the reference motion asks for is

    f = I a_r + B(v) v_r,  B(v) v_r = (v x* I v_r + v_r x* I v - I (v x v_r)) / 2,

with `v` the body's velocity, `v_r` its reference velocity (joint rates db) and `a_r` its
reference acceleration (`ddb`, the velocity product `v x S db`, gravity). Since `I x = Y(x) pi`
for the 6x10 `inertia_regressor`, `f = [Y(a_r - v x v_r / 2) + (v x* Y(v_r) + v_r x* Y(v)) / 2] pi`.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from etilc_sim.chain import N_PARAMETERS, ChainData, ChainKinematics
from etilc_sim.chain_dynamics import forward_kinematics
from etilc_sim.model import Matrix, Vector
from etilc_sim.spatial import cross_force_matrix, cross_motion, skew


def _inertia_regressor_reference(x: Vector) -> Matrix:
    v, w = x[:3], x[3:]
    y = np.zeros((6, N_PARAMETERS))
    y[:3, 0] = v
    y[:3, 1:4] = skew(w)
    y[3:, 1:4] = -skew(v)
    y[3, [4, 5, 7]] = w
    y[4, [5, 6, 8]] = w
    y[5, [7, 8, 9]] = w
    return y


_INERTIA_REGRESSOR = np.array([_inertia_regressor_reference(e).ravel() for e in np.eye(6)])  # (6, 60)


def inertia_regressor(x: np.ndarray) -> np.ndarray:
    """`Y(x)` with `I x = Y(x) pi`, for a stack of motion vectors `(..., 6)`: `(..., 6, 10)`.

    With `pi = [m, h, I_xx, I_xy, I_yy, I_xz, I_yz, I_zz]` and `x = [v; w]`:
    `I x = [m v + w x h; -v x h + I_o w]` (linear in x: one product with a constant tensor).
    """
    return (x @ _INERTIA_REGRESSOR).reshape(x.shape[:-1] + (6, N_PARAMETERS))


def slotine_li_regressor(
    kinematics: ChainKinematics, data: ChainData, q: Vector, dq: Vector, db: Vector, ddb: Vector, gravity: Vector
) -> Matrix:
    """`Y(q, dq, db, ddb)`, `(n, 10 (n + 1))`: `Y pi = M ddb + C(q, dq) db + G` (Property 3)."""
    forward_kinematics(kinematics, data, q)
    n = kinematics.n_joints
    s = data.subspaces
    s_db = s * np.asarray(db, dtype=float)[:, None]
    v = np.cumsum(s * np.asarray(dq, dtype=float)[:, None], axis=0)
    v_r = np.cumsum(s_db, axis=0)
    a_r = np.cumsum(s * np.asarray(ddb, dtype=float)[:, None] + cross_motion(v, s_db), axis=0)
    a_r[:, :3] -= gravity
    u = a_r - 0.5 * cross_motion(v, v_r)
    # columns [u, v_r, v] of every body; the payload (body n) moves with the last body
    motions = np.stack((u, v_r, v), axis=2)[_with_payload(n)]  # (n + 1, 6, 3)
    xf = data.force_transforms
    body = (xf.transpose(0, 2, 1) @ motions).transpose(0, 2, 1)  # (n + 1, 3, 6), each body's frame
    y = inertia_regressor(body)  # (n + 1, 3, 6, 10)
    crf = cross_force_matrix(body[:, 1:])  # v_r x*, v x*
    blocks = y[:, 0] + 0.5 * (crf[:, 1] @ y[:, 1] + crf[:, 0] @ y[:, 2])
    base = xf @ blocks  # (n + 1, 6, 10) in base coordinates
    out = (s @ base).transpose(1, 0, 2)  # [j, b] = S_j^T base_b
    out *= _ancestor_mask(n)
    return out.reshape(n, (n + 1) * N_PARAMETERS)


@lru_cache(maxsize=None)
def _with_payload(n: int) -> np.ndarray:
    """Body indices 0..n-1 and n-1 again: the payload shares the last body's motion."""
    index = np.minimum(np.arange(n + 1), n - 1)
    index.flags.writeable = False
    return index


@lru_cache(maxsize=None)
def _ancestor_mask(n: int) -> np.ndarray:
    """`(n, n + 1, 1)`: 1 where joint j carries body b (j <= b; every joint carries the payload)."""
    mask = (np.arange(n)[:, None] <= np.arange(n + 1)[None, :]).astype(float)[:, :, None]
    mask.flags.writeable = False
    return mask


def payload_rate_regressor(kinematics: ChainKinematics, data: ChainData, xi: Vector) -> Matrix:
    """`(n, 10)` with `Y_F @ dpi_p = F xi = S I(dpi_p) S^T xi`, `data` filled at `q`.

    `S^T xi` is the tip's twist for joint rates xi; `Y` of it in the tip frame, projected on the joints.
    """
    xf = data.force_transforms[data.n_joints]
    twist = data.subspaces.T @ np.asarray(xi, dtype=float)
    return data.subspaces @ (xf @ inertia_regressor(xf.T @ twist))

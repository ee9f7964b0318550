"""Dynamics of a serial chain: M (CRBA), RNEA, G, the Christoffel C, F and forward dynamics.

Every function is `f(kinematics, data, ...)`: the constant `ChainKinematics`, the caller's
`ChainData` workspace (filled by `forward_kinematics`), the state, and the inertial parameters
as an explicit array `parameters` of shape `(n + 1, 10)`: the n bodies of the chain, then the
payload, a rigid body in the tip frame (zeros for none). The payload changes `parameters(t)`,
never the chain. Derivation: docs/n_joint_dynamics.md.

Everything is written in base coordinates with the base origin as reference point: the body
velocities are `v_i = sum_{j<=i} S_j dq_j`, so the recursions of RNEA and CRBA become cumulative
sums over the joints (one numpy call for all joints instead of a Python loop per joint).
Gravity enters as the base acceleration `a_0 = [-g; 0]` (RNEA's usual device).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from etilc_sim import lapack
from etilc_sim.chain import ChainData, ChainKinematics, spatial_inertia
from etilc_sim.errors import ModelError
from etilc_sim.model import Matrix, Vector
from etilc_sim.spatial import (
    cross3,
    cross_force,
    cross_force_bar_matrix,
    cross_force_matrix,
    cross_motion,
    cross_motion_matrix,
    skew,
)


def forward_kinematics(kinematics: ChainKinematics, data: ChainData, q: Vector) -> None:
    """Poses of the bodies and the tip, their force transforms, and the joints' motion subspaces
    at `q` (into `data`)."""
    q = np.asarray(q, dtype=float)
    # Rodrigues: Rot(u, q) = I + sin q [u]x + (1 - cos q) [u]x^2, after the joint's fixed origin
    turn = _IDENTITY3 + np.sin(q)[:, None, None] * kinematics.axis_skews
    turn += (1.0 - np.cos(q))[:, None, None] * kinematics.axis_skews2
    local = data.local
    np.matmul(kinematics.origins[:, :3, :3], turn, out=local[:, :3, :3])
    local[:, :3, 3] = kinematics.origins[:, :3, 3]
    poses = data.poses
    poses[0] = local[0]
    for i in range(1, kinematics.n_joints):
        np.matmul(poses[i - 1], local[i], out=poses[i])
    n = kinematics.n_joints
    np.matmul(poses[n - 1], kinematics.tip_origin, out=poses[n])
    rot, pos = data.rotations, data.positions
    z = (rot[:n] @ kinematics.axes[:, :, None])[:, :, 0]
    data.subspaces[:, :3] = cross3(pos[:n], z)
    data.subspaces[:, 3:] = z
    xf = data.force_transforms
    xf[:, :3, :3] = rot
    xf[:, 3:, 3:] = rot
    xf[:, 3:, :3] = skew(pos) @ rot
    data.q = q


_IDENTITY3 = np.eye(3)


def spatial_inertias(data: ChainData, parameters: np.ndarray) -> np.ndarray:
    """6x6 spatial inertias `(n + 1, 6, 6)` in base coordinates of bodies given by `pi` in their
    frames: `X* I_body X*^T`."""
    xf = data.force_transforms[: parameters.shape[0]]
    return xf @ spatial_inertia(parameters) @ xf.transpose(0, 2, 1)


def chain_inertias(data: ChainData, parameters: np.ndarray) -> np.ndarray:
    """`(n, 6, 6)`: the bodies' spatial inertias, the payload added to the last body."""
    inertias = spatial_inertias(data, parameters)
    n = data.n_joints
    out = inertias[:n].copy()
    out[n - 1] += inertias[n]
    return out


def _suffix_sum(x: np.ndarray) -> np.ndarray:
    """`out[i] = sum_{j >= i} x[j]` along the first axis (the subtree of a serial chain)."""
    return np.cumsum(x[::-1], axis=0)[::-1]


def _base_acceleration(gravity: Vector) -> Vector:
    return np.concatenate((-np.asarray(gravity, dtype=float), np.zeros(3)))


def rnea(
    kinematics: ChainKinematics, data: ChainData, q: Vector, dq: Vector, ddq: Vector, parameters: np.ndarray,
    gravity: Vector,
) -> Vector:
    """Inverse dynamics `M ddq + C dq + G` (recursive Newton-Euler, `data` filled at `q`).

    `v_i = sum S_j dq_j`, `a_i = sum (S_j ddq_j + v_j x S_j dq_j) - [g; 0]`,
    `f_i = I_i a_i + v_i x* I_i v_i`, `tau_j = S_j^T sum_{i >= j} f_i`.
    """
    forward_kinematics(kinematics, data, q)
    return _rnea_at(data, chain_inertias(data, parameters), dq, ddq, gravity)


def _rnea_at(data: ChainData, inertias: np.ndarray, dq: Vector, ddq: Vector, gravity: Vector) -> Vector:
    s = data.subspaces
    s_dq = s * np.asarray(dq, dtype=float)[:, None]
    v = np.cumsum(s_dq, axis=0)
    a = np.cumsum(s * np.asarray(ddq, dtype=float)[:, None] + cross_motion(v, s_dq), axis=0) + _base_acceleration(gravity)
    f = (inertias @ a[:, :, None])[:, :, 0] + cross_force(v, (inertias @ v[:, :, None])[:, :, 0])
    return (s * _suffix_sum(f)).sum(axis=1)


def crba(kinematics: ChainKinematics, data: ChainData, q: Vector, parameters: np.ndarray) -> Matrix:
    """The mass matrix `M(q)` (composite rigid bodies): `M_ij = S_i^T I^c_max(i,j) S_j`."""
    forward_kinematics(kinematics, data, q)
    return _crba_at(data, chain_inertias(data, parameters))


def _crba_at(data: ChainData, inertias: np.ndarray) -> Matrix:
    s = data.subspaces
    composite = _suffix_sum(inertias)
    projected = (composite @ s[:, :, None])[:, :, 0] @ s.T  # [j, i] = S_i^T I^c_j S_j
    lower = np.tril(projected)
    return lower + np.tril(projected, -1).T


def gravity_torques(
    kinematics: ChainKinematics, data: ChainData, q: Vector, parameters: np.ndarray, gravity: Vector
) -> Vector:
    """`G(q) = -S_j^T I^c_j [g; 0]`: RNEA at rest."""
    forward_kinematics(kinematics, data, q)
    composite = _suffix_sum(chain_inertias(data, parameters))
    return np.einsum("ij,ij->i", data.subspaces, composite @ _base_acceleration(gravity))


def coriolis_matrix(
    kinematics: ChainKinematics, data: ChainData, q: Vector, dq: Vector, parameters: np.ndarray
) -> Matrix:
    """The Christoffel-consistent `C(q, dq)`: `C = sum_i J_i^T (I_i dJ_i + B_i(v_i) J_i)` with
    `B(v) = (v x* I - I v x + (I v) xbar*) / 2` (Echeandia and Wensing 2021; Pinocchio's
    `computeCoriolisMatrix`), so that `dM/dt = C + C^T` and `C(q, v) w = C(q, w) v`."""
    forward_kinematics(kinematics, data, q)
    inertias = chain_inertias(data, parameters)
    s = data.subspaces
    n = s.shape[0]
    v = np.cumsum(s * np.asarray(dq, dtype=float)[:, None], axis=0)
    s_dot = cross_motion(v, s)  # column j of dJ_i/dt for every i >= j
    b = 0.5 * (
        cross_force_matrix(v) @ inertias
        - inertias @ cross_motion_matrix(v)
        + cross_force_bar_matrix(np.einsum("ikl,il->ik", inertias, v))
    )
    k = np.einsum("ikl,jl->ikj", inertias, s_dot) + np.einsum("ikl,jl->ikj", b, s)  # (i, 6, column)
    suffix = _suffix_sum(k)
    projected = np.einsum("ak,mkb->amb", s, suffix)  # [a, m, b] = S_a^T sum_{i >= m} K_i e_b
    index = np.maximum.outer(np.arange(n), np.arange(n))
    return projected[np.arange(n)[:, None], index, np.arange(n)[None, :]]


def payload_rate_matrix(kinematics: ChainKinematics, data: ChainData, q: Vector, payload_rate: Vector) -> Matrix:
    """`F = dM/dt` through the payload alone: `F = S I_tip(dpi_p) S^T`, every joint carrying the tip.

    `payload_rate` is `dpi_p/dt`, the payload's 10 parameters' rates in the tip frame.
    """
    forward_kinematics(kinematics, data, q)
    s = data.subspaces
    return s @ _tip_inertia(data, payload_rate) @ s.T


def _tip_inertia(data: ChainData, pi: Vector) -> Matrix:
    xf = data.force_transforms[data.n_joints]
    return xf @ spatial_inertia(np.asarray(pi, dtype=float)) @ xf.T


def forward_dynamics(
    kinematics: ChainKinematics,
    data: ChainData,
    q: Vector,
    dq: Vector,
    tau: Vector,
    parameters: np.ndarray,
    payload_rate: Vector | None,
    gravity: Vector,
    armature: Vector | None = None,
) -> Vector:
    """`ddq` solving eq. (1), `M ddq + C dq + F dq + G = tau`, by CRBA, RNEA and a Cholesky solve.

    `armature` (kg m^2 per joint, the drives' reflected rotor inertia) adds to the diagonal of M.
    Raises `ModelError` when M is not positive definite (inertial parameters that are not physical).
    """
    forward_kinematics(kinematics, data, q)
    inertias = chain_inertias(data, parameters)
    rhs = np.asarray(tau, dtype=float) - _rnea_at(data, inertias, dq, _zeros(kinematics.n_joints), gravity)
    if payload_rate is not None:
        s = data.subspaces
        rhs -= s @ (_tip_inertia(data, payload_rate) @ (s.T @ np.asarray(dq, dtype=float)))  # F dq
    mass = _crba_at(data, inertias)
    if armature is not None:
        mass.flat[:: kinematics.n_joints + 1] += armature
    _, ddq, info = lapack.dposv()(mass, rhs)
    if info != 0:
        raise ModelError(f"the mass matrix is not positive definite at q = {np.round(data.q, 6).tolist()} (LAPACK info {info})")
    return ddq


@lru_cache(maxsize=None)
def _zeros(n: int) -> Vector:
    out = np.zeros(n)
    out.flags.writeable = False
    return out

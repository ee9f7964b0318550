"""Rotations and the spatial-vector operations of the serial-chain algorithms.

Conventions (Pinocchio's order, Featherstone's algebra):

- a motion vector (twist) is `[v; w]`, linear part first; a force vector (wrench) is `[f; n]`;
- the chain's algorithms work in base coordinates with the reference point at the base origin,
  so a revolute joint with unit axis `z` through the point `o` has the motion subspace
  `S = [o x z; z]` and the velocities of the bodies are sums of `S_j dq_j`;
- `v x` (`cross_motion_matrix`) and `v x*` (`cross_force_matrix`, `= -(v x)^T`) are the spatial
  cross products; `h xbar*` (`cross_force_bar_matrix`) is defined by `(h xbar*) u = u x* h`;
- a body frame with pose `(R, p)` in the base frame has the force transform
  `X* = [R 0; [p]x R  R]` (body to base); motions go base to body by `X*^T`, and a body's
  spatial inertia in base coordinates is `X* I X*^T`.

Each operation is bilinear (or linear) in its arguments, so it is written as one product with a
constant tensor: a few numpy calls for a whole stack of bodies, whatever its length. Every
function takes stacks: the last axis is the 3- or 6-vector, the leading axis the bodies.
"""

from __future__ import annotations

import math

import numpy as np

from etilc_sim.model import Matrix, Vector


def _levi_civita() -> np.ndarray:
    eps = np.zeros((3, 3, 3))
    for i, j, k in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
        eps[i, j, k], eps[i, k, j] = 1.0, -1.0
    return eps


_EPS = _levi_civita()
_SKEW = _EPS.transpose(1, 0, 2).reshape(3, 9)  # skew(a).ravel() = a @ _SKEW


def skew(a: np.ndarray) -> np.ndarray:
    """`[a]x`, with `skew(a) @ b == a x b`; `a` of shape `(..., 3)`, result `(..., 3, 3)`."""
    a = np.asarray(a, dtype=float)
    return (a @ _SKEW).reshape(a.shape[:-1] + (3, 3))


def cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """`a x b` over the last axis of two stacks of 3-vectors of the same shape."""
    return (skew(a) @ b[..., None])[..., 0]


def rpy_to_rotation(roll: float, pitch: float, yaw: float) -> Matrix:
    """URDF's fixed-axis roll-pitch-yaw: `R = Rz(yaw) Ry(pitch) Rx(roll)`."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def homogeneous(rotation: Matrix, translation: Vector) -> Matrix:
    """The 4x4 transform `[R p; 0 1]`."""
    out = np.eye(4)
    out[:3, :3] = rotation
    out[:3, 3] = translation
    return out


# -- spatial cross products as constant tensors ---------------------------------------------
def _motion_cross_reference(v: Vector) -> Matrix:
    sv, sw = skew(v[:3]), skew(v[3:])
    out = np.zeros((6, 6))
    out[:3, :3], out[:3, 3:], out[3:, 3:] = sw, sv, sw
    return out


def _force_bar_reference(h: Vector) -> Matrix:
    sl, sn = skew(h[:3]), skew(h[3:])
    out = np.zeros((6, 6))
    out[:3, 3:], out[3:, :3], out[3:, 3:] = -sl, -sl, -sn
    return out


_UNIT6 = np.eye(6)
_CRM = np.array([_motion_cross_reference(e).ravel() for e in _UNIT6])  # (6, 36): (v x).ravel() = v @ _CRM
_CRF = np.array([(-_motion_cross_reference(e).T).ravel() for e in _UNIT6])  # (v x*).ravel() = v @ _CRF
_CRF_BAR = np.array([_force_bar_reference(e).ravel() for e in _UNIT6])
# (a x b)_i = sum_jk T[j, k, i] a_j b_k, flattened to (36, 6) for one matrix product
_CRM_BILINEAR = _CRM.reshape(6, 6, 6).transpose(0, 2, 1).reshape(36, 6)
_CRF_BILINEAR = _CRF.reshape(6, 6, 6).transpose(0, 2, 1).reshape(36, 6)


def cross_motion_matrix(v: np.ndarray) -> np.ndarray:
    """`v x` for a stack of motion vectors `(k, 6)`: `(k, 6, 6)`, `[[w]x [v]x; 0 [w]x]`."""
    return (v @ _CRM).reshape(v.shape[:-1] + (6, 6))


def cross_force_matrix(v: np.ndarray) -> np.ndarray:
    """`v x*` for a stack of motion vectors `(k, 6)`: `(k, 6, 6)`, `[[w]x 0; [v]x [w]x]`."""
    return (v @ _CRF).reshape(v.shape[:-1] + (6, 6))


def cross_force_bar_matrix(h: np.ndarray) -> np.ndarray:
    """`h xbar*` for a stack of force vectors `(k, 6)`: the matrix with `(h xbar*) u = u x* h`."""
    return (h @ _CRF_BAR).reshape(h.shape[:-1] + (6, 6))


def cross_motion(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """`a x b` for stacks of motion vectors `(k, 6)`."""
    return (a[:, :, None] * b[:, None, :]).reshape(a.shape[0], 36) @ _CRM_BILINEAR


def cross_force(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    """`v x* f` for stacks of motion and force vectors `(k, 6)`."""
    return (v[:, :, None] * f[:, None, :]).reshape(v.shape[0], 36) @ _CRF_BILINEAR


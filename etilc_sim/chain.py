"""A serial chain of revolute joints: the constant model (kinematics, inertias) and its workspace.

As Pinocchio keeps `Model` apart from `Data`, a `SerialChain` is immutable and never changed by
the algorithms; each user holds one `ChainData` from `chain.create_data()` and reuses it.
The kinematics (`ChainKinematics`: joint frames, axes, the tip frame) are what a controller may
know; the inertias (`BodyInertia`, one per moving body) are the plant's, and they reach the
algorithms only as explicit parameter arrays.

Frames. Body i is the child link of the i-th revolute joint, with every link rigidly attached to
it merged in (links behind fixed joints, and side branches with their joints locked at zero).
`ChainJoint.origin` places joint i's frame (= body i's frame at q_i = 0) in body i-1's frame
(the base link's frame for i = 0), fixed joints in between folded in; `tip_origin` places the tip
link in the last body's frame. The joint turns about `axis` (a unit vector in its own frame).

Inertial parameters, per body, in Pinocchio's order about the body frame's origin:
`pi = [m, m c_x, m c_y, m c_z, I_xx, I_xy, I_yy, I_xz, I_yz, I_zz]`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from etilc_sim.errors import ModelError
from etilc_sim.model import Matrix, Vector
from etilc_sim.spatial import skew

N_PARAMETERS = 10  # inertial parameters per rigid body


def frozen(a: object) -> np.ndarray:
    """A read-only float copy: the constants of an immutable model."""
    out = np.array(a, dtype=float)
    out.flags.writeable = False
    return out


def inertia_matrix(six: Vector) -> Matrix:
    """The symmetric 3x3 tensor of `[I_xx, I_xy, I_yy, I_xz, I_yz, I_zz]` (Pinocchio's order)."""
    xx, xy, yy, xz, yz, zz = six
    return np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])


def inertia_six(tensor: Matrix) -> Vector:
    """`[I_xx, I_xy, I_yy, I_xz, I_yz, I_zz]` of a symmetric 3x3 tensor."""
    t = np.asarray(tensor, dtype=float)
    return np.array([t[0, 0], t[0, 1], t[1, 1], t[0, 2], t[1, 2], t[2, 2]])


def parameters_from_com(mass_kg: float, com_m: Vector, inertia_com_kgm2: Matrix) -> Vector:
    """`pi` about the frame origin of a body of mass m, centre of mass c and inertia I_c about c:
    `I_o = I_c + m ([c]x)^T [c]x` (parallel axes)."""
    c = np.asarray(com_m, dtype=float)
    s = skew(c)
    return np.concatenate(([mass_kg], mass_kg * c, inertia_six(np.asarray(inertia_com_kgm2) + mass_kg * s.T @ s)))


def _spatial_inertia_reference(pi: Vector) -> Matrix:
    m, h = pi[0], np.asarray(pi[1:4])
    out = np.zeros((6, 6))
    out[:3, :3] = m * np.eye(3)
    out[:3, 3:] = -skew(h)
    out[3:, :3] = skew(h)
    out[3:, 3:] = inertia_matrix(pi[4:])
    return out


_SPATIAL_INERTIA = np.array([_spatial_inertia_reference(e).ravel() for e in np.eye(N_PARAMETERS)])  # (10, 36)


def spatial_inertia(parameters: np.ndarray) -> np.ndarray:
    """The 6x6 spatial inertia about the body frame's origin, `[m 1, -[h]x; [h]x, I_o]`, of each
    `pi` of a stack `(k, 10)`: `(k, 6, 6)` (linear in `pi`)."""
    p = np.asarray(parameters, dtype=float)
    return (p @ _SPATIAL_INERTIA).reshape(p.shape[:-1] + (6, 6))


def transform_parameters(rotation: Matrix, translation: Vector, pi: Vector) -> Vector:
    """`pi` of a body given in frame A, expressed in frame B, where `x_B = R x_A + p`.

    Linear in `pi` (valid for m = 0): `h_B = R h_A + m p` and
    `I_B = R I_A R^T - m [p]x[p]x - [p]x[R h_A]x - [R h_A]x[p]x`.
    """
    m = float(pi[0])
    h_r = rotation @ np.asarray(pi[1:4], dtype=float)
    sp, sh = skew(translation), skew(h_r)
    i_b = rotation @ inertia_matrix(pi[4:]) @ rotation.T - m * sp @ sp - sp @ sh - sh @ sp
    return np.concatenate(([m], h_r + m * np.asarray(translation, dtype=float), inertia_six(i_b)))


@dataclass(frozen=True)
class JointLimits:
    """Position (rad), velocity (rad/s) and effort (N m) limits of one joint, as in the URDF."""

    lower_rad: float = -math.inf
    upper_rad: float = math.inf
    velocity_radps: float = math.inf
    effort_nm: float = math.inf


@dataclass(frozen=True, eq=False)
class ChainJoint:
    """One revolute joint: its name, links, frame at q = 0 in the previous body's frame, and axis."""

    name: str
    parent_link: str
    child_link: str
    origin: Matrix  # 4x4, previous body frame -> this joint's frame at q = 0
    axis: Vector  # unit 3-vector in this joint's frame


@dataclass(frozen=True, eq=False)
class BodyInertia:
    """The inertial parameters `pi` of one moving body (Pinocchio's order, about its frame origin)."""

    parameters: Vector

    @property
    def mass_kg(self) -> float:
        return float(self.parameters[0])

    @property
    def com_m(self) -> Vector:
        m = self.mass_kg
        return np.asarray(self.parameters[1:4]) / m if m > 0.0 else np.zeros(3)

    @property
    def inertia_com_kgm2(self) -> Matrix:
        """Inertia tensor about the centre of mass, body axes."""
        s = skew(self.com_m)
        return inertia_matrix(self.parameters[4:]) - self.mass_kg * s.T @ s


@dataclass(frozen=True, eq=False)
class ChainKinematics:
    """What every party knows of the arm: the joints' frames and axes, and the tip link's frame."""

    joints: tuple[ChainJoint, ...]
    tip_origin: Matrix  # 4x4, last body frame -> tip link frame
    base_link: str
    tip_link: str
    # constant arrays for the vectorized algorithms, built once
    origins: np.ndarray = field(init=False, repr=False)  # (n, 4, 4)
    axes: np.ndarray = field(init=False, repr=False)  # (n, 3)
    axis_skews: np.ndarray = field(init=False, repr=False)  # (n, 3, 3): [u]x
    axis_skews2: np.ndarray = field(init=False, repr=False)  # (n, 3, 3): [u]x^2

    def __post_init__(self) -> None:
        if not self.joints:
            raise ModelError(f"a chain from {self.base_link!r} to {self.tip_link!r} needs at least one revolute joint")
        axes = np.array([j.axis for j in self.joints], dtype=float)
        k = skew(axes)
        object.__setattr__(self, "origins", frozen([j.origin for j in self.joints]))
        object.__setattr__(self, "axes", frozen(axes))
        object.__setattr__(self, "axis_skews", frozen(k))
        object.__setattr__(self, "axis_skews2", frozen(k @ k))

    @property
    def n_joints(self) -> int:
        return len(self.joints)

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.joints)

    def create_data(self) -> ChainData:
        return ChainData(self.n_joints)


@dataclass(frozen=True, eq=False)
class SerialChain:
    """The arm as a URDF describes it: kinematics, one `BodyInertia` per joint, joint limits."""

    kinematics: ChainKinematics
    bodies: tuple[BodyInertia, ...]
    limits: tuple[JointLimits, ...]
    source: str = ""
    robot_name: str = ""
    locked_joints: tuple[str, ...] = ()  # moving joints off the chain, merged at q = 0

    def __post_init__(self) -> None:
        n = self.kinematics.n_joints
        if len(self.bodies) != n or len(self.limits) != n:
            raise ModelError(f"a chain of {n} joints needs {n} bodies and limits, got {len(self.bodies)}, {len(self.limits)}")

    @property
    def n_joints(self) -> int:
        return self.kinematics.n_joints

    @property
    def joint_names(self) -> tuple[str, ...]:
        return self.kinematics.joint_names

    def link_parameters(self) -> np.ndarray:
        """`(n, 10)`: each body's `pi`; flattened, the constant `theta` of Property 3."""
        return np.array([b.parameters for b in self.bodies])

    def create_data(self) -> ChainData:
        return self.kinematics.create_data()


class ChainData:
    """The per-user workspace of the algorithms: poses and motion subspaces at the last `q`.

    Filled by `forward_kinematics`; every algorithm reads it after calling that first.
    """

    def __init__(self, n_joints: int) -> None:
        n = n_joints
        self.n_joints = n
        self.local = np.zeros((n, 4, 4))  # joint i's frame in body i-1's frame at q_i
        self.local[:, 3, 3] = 1.0
        self.poses = np.zeros((n + 1, 4, 4))  # bodies 0..n-1 and the tip frame (index n), in the base frame
        self.rotations = self.poses[:, :3, :3]  # views
        self.positions = self.poses[:, :3, 3]
        self.subspaces = np.zeros((n, 6))  # S_i = [o_i x z_i; z_i] in base coordinates
        self.force_transforms = np.zeros((n + 1, 6, 6))  # X* of bodies and tip, body to base
        self.q = np.full(n, np.nan)

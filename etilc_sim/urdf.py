"""A `SerialChain` from a URDF: a file, or the text of a `robot_description` parameter.

Only what the dynamics need is read: links' `<inertial>`, joints' `<origin>`, `<axis>` and
`<limit>`; meshes and everything else are ignored. The chain runs from `base_link` to
`tip_link`; on it, `revolute` and `continuous` joints move and `fixed` joints are folded into
the next frame; any other type is refused. Every link off the chain is merged rigidly into the
body it hangs from, with the joints in between locked at zero (listed in `locked_joints`), as a
robot description with a hand or sensors describes masses the arm carries.

Bad input is a one-line `UrdfError` naming the source and the link or joint at fault.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from etilc_sim.chain import (
    BodyInertia,
    ChainJoint,
    ChainKinematics,
    JointLimits,
    SerialChain,
    frozen,
    parameters_from_com,
    transform_parameters,
)
from etilc_sim.errors import ModelError
from etilc_sim.model import Matrix, Vector
from etilc_sim.spatial import homogeneous, rpy_to_rotation

MOVING = ("revolute", "continuous")
KNOWN_TYPES = ("revolute", "continuous", "prismatic", "fixed", "floating", "planar")


class UrdfError(ModelError):
    """A URDF does not parse, or does not describe the chain that was asked for."""


@dataclass(frozen=True, eq=False)
class _Joint:
    name: str
    type: str
    parent: str
    child: str
    origin: Matrix
    axis: Vector
    limits: JointLimits


PACKAGE_PREFIX = "package://etilc_sim/"


def resolve_urdf_path(path: str) -> Path:
    """A file path, or `package://etilc_sim/...` for a file shipped in this package (e.g. data/panda.urdf)."""
    if path.startswith(PACKAGE_PREFIX):
        return Path(__file__).resolve().parent / path[len(PACKAGE_PREFIX):]
    if path.startswith("package://"):
        raise UrdfError(f"cannot resolve {path}: offline, only {PACKAGE_PREFIX}... names a package (give a file path)")
    return Path(path)


def chain_from_urdf_file(
    path: str | Path, base_link: str, tip_link: str, joint_names: Sequence[str] | None = None
) -> SerialChain:
    """Parse the URDF file at `path` into the chain from `base_link` to `tip_link`.

    `joint_names`, when given, must be the chain's moving joints in order.
    """
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as err:
        raise UrdfError(f"cannot read URDF {path}: {err.strerror}") from err
    return chain_from_urdf_text(text, base_link, tip_link, joint_names, source=str(path))


def chain_from_urdf_text(
    text: str,
    base_link: str,
    tip_link: str,
    joint_names: Sequence[str] | None = None,
    *,
    source: str = "robot_description",
) -> SerialChain:
    """Parse URDF text (e.g. the `robot_description` parameter); `source` names it in errors."""
    try:
        root = ET.fromstring(text)
    except ET.ParseError as err:
        raise UrdfError(f"{source}: not a valid URDF ({err})") from err
    if root.tag != "robot":
        raise UrdfError(f"{source}: not a URDF (root element <{root.tag}>, expected <robot>)")
    links = _links(root, source)
    joints = _joints(root, source, links)
    return _build_chain(root.get("name", ""), source, links, joints, base_link, tip_link, joint_names)


# -- elements -------------------------------------------------------------------------------
def _numbers(text: str | None, count: int, what: str, default: float = 0.0) -> list[float]:
    if text is None:
        return [default] * count
    try:
        values = [float(x) for x in text.split()]
    except ValueError:
        raise UrdfError(f"{what} must be {count} numbers, got {text!r}") from None
    if len(values) != count or not all(math.isfinite(v) for v in values):
        raise UrdfError(f"{what} must be {count} finite numbers, got {text!r}")
    return values


def _number(element: ET.Element, attribute: str, what: str, default: float | None = None) -> float:
    text = element.get(attribute)
    if text is None:
        if default is None:
            raise UrdfError(f"{what} has no {attribute!r}")
        return default
    return _numbers(text, 1, f"{what} {attribute}")[0]


def _origin(element: ET.Element | None, what: str) -> Matrix:
    if element is None:
        return np.eye(4)
    xyz = _numbers(element.get("xyz"), 3, f"{what} <origin xyz>")
    rpy = _numbers(element.get("rpy"), 3, f"{what} <origin rpy>")
    return homogeneous(rpy_to_rotation(*rpy), np.array(xyz))


def _links(root: ET.Element, source: str) -> dict[str, ET.Element]:
    links: dict[str, ET.Element] = {}
    for link in root.findall("link"):
        name = link.get("name")
        if not name:
            raise UrdfError(f"{source}: a <link> has no name")
        if name in links:
            raise UrdfError(f"{source}: link {name!r} is defined twice")
        links[name] = link
    return links


def _joints(root: ET.Element, source: str, links: dict[str, ET.Element]) -> dict[str, _Joint]:
    joints: dict[str, _Joint] = {}
    parent_of: dict[str, str] = {}
    for element in root.findall("joint"):
        name = element.get("name")
        if not name:
            raise UrdfError(f"{source}: a <joint> has no name")
        if name in joints:
            raise UrdfError(f"{source}: joint {name!r} is defined twice")
        what = f"{source}: joint {name!r}"
        kind = element.get("type", "")
        if kind not in KNOWN_TYPES:
            raise UrdfError(f"{what} has unknown type {kind!r} (URDF knows {', '.join(KNOWN_TYPES)})")
        parent_el, child_el = element.find("parent"), element.find("child")
        parent = parent_el.get("link", "") if parent_el is not None else ""
        child = child_el.get("link", "") if child_el is not None else ""
        for role, link in (("parent", parent), ("child", child)):
            if link not in links:
                raise UrdfError(f"{what}: {role} link {link!r} is not defined")
        if child in parent_of:
            raise UrdfError(f"{what}: link {child!r} is already the child of joint {parent_of[child]!r}")
        parent_of[child] = name
        axis_el = element.find("axis")
        axis = np.array(_numbers(axis_el.get("xyz") if axis_el is not None else None, 3, f"{what} <axis xyz>"))
        if axis_el is None:
            axis = np.array([1.0, 0.0, 0.0])  # URDF's default axis
        norm = float(np.linalg.norm(axis))
        if kind in MOVING and norm < 1e-12:
            raise UrdfError(f"{what} has a zero <axis>")
        joints[name] = _Joint(name, kind, parent, child, _origin(element.find("origin"), what),
                              axis / norm if norm > 0.0 else axis, _limits(element, kind, what))
    return joints


def _limits(element: ET.Element, kind: str, what: str) -> JointLimits:
    limit = element.find("limit")
    if kind == "revolute":
        if limit is None:
            raise UrdfError(f"{what} is revolute but has no <limit> (URDF requires effort and velocity)")
        lower = _number(limit, "lower", f"{what} <limit>", 0.0)
        upper = _number(limit, "upper", f"{what} <limit>", 0.0)
        if not lower <= upper:
            raise UrdfError(f"{what}: <limit> lower {lower} is above upper {upper}")
    else:
        lower, upper = -math.inf, math.inf
    if limit is None:
        return JointLimits(lower, upper)
    effort = _number(limit, "effort", f"{what} <limit>")
    velocity = _number(limit, "velocity", f"{what} <limit>")
    if not (effort >= 0.0 and velocity >= 0.0):
        raise UrdfError(f"{what}: <limit> effort and velocity must be >= 0, got {effort}, {velocity}")
    return JointLimits(lower, upper, velocity, effort)


def _inertial_parameters(link: ET.Element, source: str) -> Vector | None:
    """`pi` of a link about its own frame, or None when it has no `<inertial>`."""
    inertial = link.find("inertial")
    if inertial is None:
        return None
    what = f"{source}: link {link.get('name')!r} <inertial>"
    frame = _origin(inertial.find("origin"), what)
    mass_el, tensor_el = inertial.find("mass"), inertial.find("inertia")
    if mass_el is None or tensor_el is None:
        raise UrdfError(f"{what} needs <mass> and <inertia>")
    mass = _number(mass_el, "value", f"{what} <mass>")
    if mass < 0.0:
        raise UrdfError(f"{what}: mass must be >= 0, got {mass}")
    xx, xy, xz, yy, yz, zz = (_number(tensor_el, a, f"{what} <inertia>") for a in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz"))
    tensor = np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])
    rotation = frame[:3, :3]
    return parameters_from_com(mass, frame[:3, 3], rotation @ tensor @ rotation.T)


# -- the chain -----------------------------------------------------------------------------
def _build_chain(
    robot_name: str,
    source: str,
    links: dict[str, ET.Element],
    joints: dict[str, _Joint],
    base_link: str,
    tip_link: str,
    joint_names: Sequence[str] | None,
) -> SerialChain:
    for role, link in (("base", base_link), ("tip", tip_link)):
        if link not in links:
            raise UrdfError(f"{source}: {role} link {link!r} is not in the URDF")
    joint_to_child = {j.child: j for j in joints.values()}
    path: list[_Joint] = []
    link = tip_link
    while link != base_link:
        if link not in joint_to_child:
            raise UrdfError(f"{source}: the chain from base link {base_link!r} does not reach tip link {tip_link!r} "
                            f"(walking up from the tip ends at root link {link!r})")
        joint = joint_to_child[link]
        path.append(joint)
        link = joint.parent
    path.reverse()
    for joint in path:
        if joint.type not in MOVING and joint.type != "fixed":
            raise UrdfError(f"{source}: joint {joint.name!r} on the chain from {base_link!r} to {tip_link!r} is "
                            f"{joint.type}; only revolute, continuous and fixed joints are supported")

    moving = [j for j in path if j.type in MOVING]
    if not moving:
        raise UrdfError(f"{source}: the chain from {base_link!r} to {tip_link!r} has no revolute joint")
    _check_joint_names(source, joints, moving, base_link, tip_link, joint_names)

    # joint origins in the previous body's frame, fixed joints folded in
    chain_joints: list[ChainJoint] = []
    pending = np.eye(4)
    body_of_link: dict[str, tuple[int, Matrix]] = {}  # link -> (body index, link frame in body frame)
    for joint in path:
        if joint.type == "fixed":
            pending = pending @ joint.origin
            if chain_joints:
                body_of_link[joint.child] = (len(chain_joints) - 1, pending)
            continue
        chain_joints.append(ChainJoint(joint.name, joint.parent, joint.child, frozen(pending @ joint.origin),
                                       frozen(joint.axis)))
        pending = np.eye(4)
        body_of_link[joint.child] = (len(chain_joints) - 1, np.eye(4))
    tip_origin = pending

    on_chain = {j.name for j in path}
    children: dict[str, list[_Joint]] = {}
    for joint in joints.values():
        children.setdefault(joint.parent, []).append(joint)
    parameters = [np.zeros(10) for _ in chain_joints]
    locked: list[str] = []
    # each link rigidly attached to a body: the chain's own, then their side branches
    stack = list(body_of_link.items())
    while stack:
        name, (body, frame) = stack.pop()
        pi = _inertial_parameters(links[name], source)
        if pi is not None:
            parameters[body] += transform_parameters(frame[:3, :3], frame[:3, 3], pi)
        for joint in children.get(name, []):
            if joint.name in on_chain:
                continue
            if joint.type != "fixed":
                locked.append(joint.name)
            stack.append((joint.child, (body, frame @ joint.origin)))

    for joint in chain_joints:
        if links[joint.child_link].find("inertial") is None:
            raise UrdfError(f"{source}: link {joint.child_link!r} (moved by joint {joint.name!r}) has no <inertial>")

    kinematics = ChainKinematics(tuple(chain_joints), frozen(tip_origin), base_link, tip_link)
    return SerialChain(
        kinematics=kinematics,
        bodies=tuple(BodyInertia(frozen(p)) for p in parameters),
        limits=tuple(j.limits for j in moving),
        source=source,
        robot_name=robot_name,
        locked_joints=tuple(sorted(locked)),
    )


def _check_joint_names(
    source: str,
    joints: dict[str, _Joint],
    moving: list[_Joint],
    base_link: str,
    tip_link: str,
    joint_names: Sequence[str] | None,
) -> None:
    if joint_names is None:
        return
    chain_names = [j.name for j in moving]
    for name in joint_names:
        if name not in joints:
            raise UrdfError(f"{source}: joint {name!r} of joint_names is not in the URDF")
        if name not in chain_names:
            raise UrdfError(f"{source}: joint {name!r} of joint_names is not a moving joint of the chain from "
                            f"{base_link!r} to {tip_link!r} (its moving joints: {', '.join(chain_names)})")
    if list(joint_names) != chain_names:
        raise UrdfError(f"{source}: joint_names must be the chain's moving joints from {base_link!r} to {tip_link!r} "
                        f"in order, {chain_names}, got {list(joint_names)}")

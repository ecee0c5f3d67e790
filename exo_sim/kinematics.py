"""Forward kinematics of a URDF: the transforms ``robot_state_publisher`` would publish.

Pure functions over a parsed URDF (no ROS). :func:`parse_urdf` reads the joints' tree;
:func:`joint_transforms` gives, for joint positions, one ``(parent, child, translation,
rotation)`` per joint, the transform of the child link's frame in the parent link's frame
(what a ``geometry_msgs/TransformStamped`` with ``header.frame_id = parent`` and
``child_frame_id = child`` holds); :func:`link_poses` chains them into each link's pose in
the root frame.

URDF joint semantics (``urdf`` / ``kdl_parser``): the child frame is the joint frame,
``T = Trans(origin.xyz) · Rot(origin.rpy) · M(q)``, with ``Rot(rpy) = Rz(y) Ry(p) Rx(r)``
(fixed axes roll, pitch, yaw) and ``M(q)`` a rotation of ``q`` rad about the unit ``axis``
(revolute, continuous), a translation of ``q`` m along it (prismatic), or the identity
(fixed). Quaternions are ``(x, y, z, w)`` as in ``geometry_msgs/Quaternion``.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from dataclasses import dataclass
from functools import cached_property
from typing import cast

import numpy as np

from exo_sim.errors import ConfigError

Vec3 = tuple[float, float, float]

__all__ = [
    "Joint",
    "KinematicTree",
    "fixed_transforms",
    "joint_transforms",
    "joint_transforms_batch",
    "link_poses",
    "parse_urdf",
    "quaternion_matrix",
]

MOVABLE = ("revolute", "continuous", "prismatic")
JOINT_TYPES = (*MOVABLE, "fixed")


@dataclass(frozen=True)
class Joint:
    """One URDF joint.

    Attributes
    ----------
    name, type, parent, child : str
    xyz : tuple of float
        Origin translation, m.
    rpy : tuple of float
        Origin rotation (roll, pitch, yaw), rad.
    axis : tuple of float
        Unit joint axis in the joint frame.
    lower, upper : float
        Position limits (rad or m); ``-inf, inf`` when the URDF gives none.
    velocity, effort : float
        Speed (rad/s or m/s) and effort (N·m or N) limits; ``inf`` when not given.
    """

    name: str
    type: str
    parent: str
    child: str
    xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)
    axis: tuple[float, float, float] = (1.0, 0.0, 0.0)
    lower: float = -np.inf
    upper: float = np.inf
    velocity: float = np.inf
    effort: float = np.inf


@dataclass(frozen=True)
class KinematicTree:
    """The joints of a URDF, parents before children.

    Attributes
    ----------
    name : str
        ``<robot name>``.
    root : str
        The link that is no joint's child.
    joints : tuple of Joint
        In an order where every joint's parent link is the root or an earlier joint's child.
    """

    name: str
    root: str
    joints: tuple[Joint, ...]

    @property
    def movable(self) -> tuple[Joint, ...]:
        """Joints with a position (revolute, continuous, prismatic)."""
        return tuple(j for j in self.joints if j.type in MOVABLE)

    @property
    def fixed(self) -> tuple[Joint, ...]:
        """Fixed joints (``robot_state_publisher`` sends these on ``/tf_static``)."""
        return tuple(j for j in self.joints if j.type == "fixed")

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Names of the movable joints."""
        return tuple(j.name for j in self.movable)

    @cached_property
    def _constants(self) -> tuple[tuple[Joint, tuple, tuple], ...]:
        """Per joint: the joint, its origin translation and its origin rotation quaternion
        (computed once: :func:`joint_transforms` runs for every recorded joint state)."""
        return tuple((j, tuple(float(v) for v in j.xyz), _quat_rpy(j.rpy)) for j in self.joints)

    def joint(self, name: str) -> Joint:
        """The joint called ``name``."""
        for j in self.joints:
            if j.name == name:
                return j
        raise ConfigError(
            "joint",
            f"= {name!r} is not a joint of {self.name!r}; joints: "
            + ", ".join(j.name for j in self.joints),
        )


def _floats(field: str, text: str | None, default: tuple[float, ...]) -> tuple[float, ...]:
    if text is None:
        return default
    try:
        values = tuple(float(v) for v in text.split())
    except ValueError as exc:
        raise ConfigError(field, f"= {text!r} is not {len(default)} numbers") from exc
    if len(values) != len(default) or not all(np.isfinite(values)):
        raise ConfigError(field, f"= {text!r} must be {len(default)} finite numbers")
    return values


def _limit(field: str, el: ET.Element | None, key: str, default: float) -> float:
    if el is None or el.get(key) is None:
        return default
    try:
        value = float(cast(str, el.get(key)))  # not None: checked above
    except ValueError as exc:
        raise ConfigError(field, f"= {el.get(key)!r} is not a number") from exc
    if np.isnan(value):
        raise ConfigError(field, "is NaN")
    return value


def parse_urdf(text: str) -> KinematicTree:
    """Parse the joint tree of a URDF document.

    Parameters
    ----------
    text : str
        URDF XML.

    Returns
    -------
    KinematicTree

    Raises
    ------
    ConfigError
        Naming the element or attribute: not XML, no ``<robot>``, a joint without parent or
        child, an unknown joint type, a zero axis, a link with two parents, no single root.
    """
    try:
        robot = ET.fromstring(text)
    except ET.ParseError as exc:
        raise ConfigError("robot_description", f"is not XML: {exc}") from exc
    if robot.tag != "robot":
        raise ConfigError("robot_description", f"has root element <{robot.tag}>, not <robot>")
    name = robot.get("name", "")
    links = [link.get("name", "") for link in robot.findall("link")]
    joints: list[Joint] = []
    for el in robot.findall("joint"):
        jname = el.get("name", "")
        where = f"joint[{jname}]"
        jtype = el.get("type", "")
        if jtype not in JOINT_TYPES:
            raise ConfigError(
                f"{where}.type", f"= {jtype!r} is not one of " + ", ".join(JOINT_TYPES)
            )
        parent, child = el.find("parent"), el.find("child")
        if parent is None or child is None or not parent.get("link") or not child.get("link"):
            raise ConfigError(where, "needs <parent link=...> and <child link=...>")
        origin = el.find("origin")
        xyz = _floats(
            f"{where}.origin.xyz", None if origin is None else origin.get("xyz"), (0.0, 0.0, 0.0)
        )
        rpy = _floats(
            f"{where}.origin.rpy", None if origin is None else origin.get("rpy"), (0.0, 0.0, 0.0)
        )
        axis_el = el.find("axis")
        axis = np.array(
            _floats(
                f"{where}.axis.xyz",
                None if axis_el is None else axis_el.get("xyz"),
                (1.0, 0.0, 0.0),
            )
        )
        norm = float(np.linalg.norm(axis))
        if jtype != "fixed" and norm == 0.0:
            raise ConfigError(f"{where}.axis.xyz", "must not be zero")
        axis = axis / norm if norm > 0 else axis
        lim = el.find("limit")
        joints.append(
            Joint(
                jname,
                jtype,
                parent.get("link", ""),
                child.get("link", ""),
                cast(Vec3, xyz),
                cast(Vec3, rpy),  # _floats gave 3 values
                (float(axis[0]), float(axis[1]), float(axis[2])),
                _limit(f"{where}.limit.lower", lim, "lower", -np.inf),
                _limit(f"{where}.limit.upper", lim, "upper", np.inf),
                _limit(f"{where}.limit.velocity", lim, "velocity", np.inf),
                _limit(f"{where}.limit.effort", lim, "effort", np.inf),
            )
        )
    children = [j.child for j in joints]
    for c in set(children):
        if children.count(c) > 1:
            raise ConfigError("robot_description", f"link {c!r} is the child of several joints")
    roots = [link for link in links if link not in children]
    if len(roots) != 1:
        raise ConfigError("robot_description", f"must have exactly one root link, has {roots}")
    ordered: list[Joint] = []
    known = {roots[0]}
    pending = list(joints)
    while pending:  # document order wherever a joint's parent is already placed
        placed = False
        for j in list(pending):
            if j.parent in known:
                ordered.append(j)
                known.add(j.child)
                pending.remove(j)
                placed = True
        if not placed:
            raise ConfigError(
                "robot_description",
                "joints "
                + ", ".join(j.name for j in pending)
                + " do not hang from the root link "
                + repr(roots[0]),
            )
    return KinematicTree(name, roots[0], tuple(ordered))


def _quat_mul(a, b) -> tuple[float, float, float, float]:
    """Hamilton product of quaternions ``(x, y, z, w)`` (plain floats: this runs once per
    joint per recorded joint state, where numpy's per-call overhead dominates)."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    )


def _quat_rpy(rpy) -> tuple[float, float, float, float]:
    """Quaternion of ``Rz(yaw) Ry(pitch) Rx(roll)``."""
    r, p, y = (0.5 * float(v) for v in rpy)
    qx = (math.sin(r), 0.0, 0.0, math.cos(r))
    qy = (0.0, math.sin(p), 0.0, math.cos(p))
    qz = (0.0, 0.0, math.sin(y), math.cos(y))
    return _quat_mul(qz, _quat_mul(qy, qx))


def _rotate(q, v) -> tuple[float, float, float]:
    """``v`` rotated by the unit quaternion ``q``."""
    x, y, z, w = q
    vx, vy, vz = v
    # t = 2 q_vec × v; v' = v + w t + q_vec × t
    tx, ty, tz = 2 * (y * vz - z * vy), 2 * (z * vx - x * vz), 2 * (x * vy - y * vx)
    return (
        vx + w * tx + y * tz - z * ty,
        vy + w * ty + z * tx - x * tz,
        vz + w * tz + x * ty - y * tx,
    )


def quaternion_matrix(q) -> np.ndarray:
    """3×3 rotation matrix of a unit quaternion ``(x, y, z, w)``."""
    x, y, z, w = np.asarray(q, dtype=float)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def _quat_mul_rows(a, b: np.ndarray) -> np.ndarray:
    """Hamilton product of one quaternion ``a`` (4,) with rows ``b`` (n, 4), ``(x, y, z, w)``."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b[:, 0], b[:, 1], b[:, 2], b[:, 3]
    return np.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        axis=1,
    )


def joint_transforms_batch(
    tree: KinematicTree, names, q
) -> list[tuple[str, str, np.ndarray, np.ndarray]]:
    """:func:`joint_transforms` of the movable joints for ``n`` joint-position samples at once.

    Parameters
    ----------
    tree : KinematicTree
    names : sequence of str
        Joint name of each column of ``q`` (extra names are ignored).
    q : array_like (n, len(names))
        Positions, rad or m.

    Returns
    -------
    list of (parent, child, translation (n, 3), rotation (n, 4))
        Movable joints in tree order; rotations as unit quaternions ``(x, y, z, w)``.

    Raises
    ------
    ConfigError
        If a movable joint has no column, or a non-finite position.
    """
    q = np.asarray(q, dtype=float)
    if q.ndim != 2 or q.shape[1] != len(names):
        raise ConfigError("positions", f"has shape {q.shape}, expected (n, {len(names)})")
    col = {name: i for i, name in enumerate(names)}
    n = q.shape[0]
    out = []
    for joint, t, rot in tree._constants:  # the tree's own cache
        if joint.type == "fixed":
            continue
        if joint.name not in col:
            raise ConfigError("positions", f"has no value for joint {joint.name!r}")
        qj = q[:, col[joint.name]]
        if not np.all(np.isfinite(qj)):
            bad = qj[~np.isfinite(qj)][0]
            raise ConfigError(f"positions.{joint.name}", f"= {bad} is not finite")
        axis = np.asarray(joint.axis)
        trans = np.broadcast_to(np.asarray(t), (n, 3))
        rots = np.broadcast_to(np.asarray(rot), (n, 4))
        if joint.type in ("revolute", "continuous"):
            half = 0.5 * qj
            b = np.concatenate([np.sin(half)[:, None] * axis, np.cos(half)[:, None]], axis=1)
            rots = _quat_mul_rows(rot, b)
        elif joint.type == "prismatic":
            trans = trans + (qj[:, None] * np.asarray(_rotate(rot, tuple(axis))))
        out.append((joint.parent, joint.child, trans, rots))
    return out


def joint_transforms(
    tree: KinematicTree, positions: Mapping[str, float], include_fixed: bool = False
) -> list[tuple[str, str, tuple, tuple]]:
    """Transform of each joint's child frame in its parent frame.

    Parameters
    ----------
    tree : KinematicTree
    positions : mapping of str to float
        Position of every movable joint (rad or m). Extra names are ignored.
    include_fixed : bool
        Also the fixed joints (``/tf_static``), after the movable ones.

    Returns
    -------
    list of (parent, child, translation, rotation)
        Movable joints in tree order; translations ``(x, y, z)`` in m, rotations as unit
        quaternions ``(x, y, z, w)``.

    Raises
    ------
    ConfigError
        If a movable joint has no position or a non-finite one.
    """
    names = [j.name for j in tree.movable if j.name in positions]
    try:
        row = [[float(positions[k]) for k in names]]
    except (TypeError, ValueError) as exc:
        raise ConfigError("positions", f"= {dict(positions)!r} must be numbers") from exc
    out = [
        (p, c, tuple(t[0].tolist()), tuple(r[0].tolist()))
        for p, c, t, r in joint_transforms_batch(tree, names, row)
    ]
    return out + fixed_transforms(tree) if include_fixed else out


def fixed_transforms(tree: KinematicTree) -> list[tuple[str, str, tuple, tuple]]:
    """``(parent, child, translation, rotation)`` of every fixed joint (``/tf_static``)."""
    return [(j.parent, j.child, t, rot) for j, t, rot in tree._constants if j.type == "fixed"]


def link_poses(tree: KinematicTree, positions: Mapping[str, float]) -> dict[str, np.ndarray]:
    """Pose of every link in the root link's frame.

    Returns
    -------
    dict of str to ndarray (4, 4)
        Homogeneous transforms (m), the root's being the identity.
    """
    poses = {tree.root: np.eye(4)}
    local = {
        child: (parent, t, r)
        for parent, child, t, r in joint_transforms(tree, positions, include_fixed=True)
    }
    for joint in tree.joints:
        parent, t, r = local[joint.child]
        m = np.eye(4)
        m[:3, :3] = quaternion_matrix(r)
        m[:3, 3] = t
        poses[joint.child] = poses[parent] @ m
    return poses

"""URDF models of the two robots, generated from the plant parameters (no ROS needed).

The link lengths, masses and inertias are those of the plants (``exo_sim.plants.lle``:
``001_…`` Table 2; ``exo_sim.plants.rax1``: ``000_…`` Table 2 with the choices of
``docs/models.md``), and the joint limits are the plants' ``JointLimits`` (range of motion,
speed limit, torque limit). This module is the one place that turns them into a URDF; the
installed files ``exo_ros/urdf/lle.urdf`` and ``exo_ros/urdf/rax1.urdf`` are its output
(a test checks they are current). Regenerate them with::

    python -m exo_sim.urdf --write exo_ros/urdf

Frames follow REP-103 (x forward, y left, z up). Geometry is simple (cylinders and boxes).

LLE (``lle``): ``pelvis`` → ``<side>_hip`` → ``<side>_thigh`` → ``<side>_knee`` →
``<side>_shank`` (→ fixed ``<side>_ankle`` frame at the end of the shank). Both hip and
knee axes are ``0 -1 0``: at q = 0 the leg hangs straight down; a positive hip angle
(flexion) swings the thigh forward (+x); the knee angle is relative to the thigh and
**knee flexion is negative** (the shank swings backward), as in exo_sim and ``001_…``
eqs. 41–44. The hip spacing is a drawing choice (the paper gives none; the legs are
independent in the dynamics).

RAX-1 (``rax1``): ``base_link`` → ``j1`` → ``link1`` → ``j2`` → ``link2`` (→ fixed
``hand`` frame at the end of link 2). ``j1`` (internal/external rotation) turns about the
vertical z axis, so gravity does no work on it; link 1 reaches ``a1`` out along x at the
height ``d1`` (the DH offsets of ``000_…`` Fig. 3). ``j2`` (extension/flexion, also
abduction) turns about ``0 -1 0``; q2 = 0 has link 2 hanging down, q2 = π/2 holds it out
along x, q2 = π straight up, so its potential energy is ``m2 g ac2 (1 − cos q2)`` as in
the plant model.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path
from xml.sax.saxutils import escape

import numpy as np

from exo_sim.errors import check_choice
from exo_sim.plants.base import JointLimits

__all__ = ["URDF_ROBOTS", "URDF_FILES", "HIP_SPACING", "urdf_text", "main"]

#: Robots with a URDF, and the file name of each.
URDF_ROBOTS: tuple[str, ...] = ("lle", "rax1")
URDF_FILES: dict[str, str] = {"lle": "lle.urdf", "rax1": "rax1.urdf"}
#: Distance between the two hip joints, m (drawing only: not in ``001_…``).
HIP_SPACING = 0.30
#: The joint state robots whose URDF is each file (``rax1_linear`` has the RAX-1's joints).
URDF_OF_ROBOT: dict[str, str] = {
    "lle": "lle",
    "lle_leg": "lle",
    "rax1": "rax1",
    "rax1_linear": "rax1",
}


@dataclass(frozen=True)
class _Link:
    name: str
    mass: float | None  # None: no inertial (the fixed root)
    com: tuple[float, float, float] = (0.0, 0.0, 0.0)
    inertia: tuple[float, float, float] = (0.0, 0.0, 0.0)  # ixx, iyy, izz about the COM
    visual: str = ""  # XML of the <visual> elements


def _f(v: float) -> str:
    """Shortest text that reads back as exactly ``v`` (``repr``), without a trailing ``.0``."""
    text = repr(float(v))
    return text[:-2] if text.endswith(".0") else text


def _xyz(v) -> str:
    return " ".join(_f(x) for x in v)


def _cylinder(length: float, radius: float, xyz, rpy=(0.0, 0.0, 0.0), material="grey") -> str:
    return (
        f'    <visual>\n      <origin xyz="{_xyz(xyz)}" rpy="{_xyz(rpy)}"/>\n'
        f'      <geometry><cylinder length="{_f(length)}" radius="{_f(radius)}"/></geometry>\n'
        f'      <material name="{material}"/>\n    </visual>\n'
    )


def _box(size, xyz, material="dark") -> str:
    return (
        f'    <visual>\n      <origin xyz="{_xyz(xyz)}" rpy="0 0 0"/>\n'
        f'      <geometry><box size="{_xyz(size)}"/></geometry>\n'
        f'      <material name="{material}"/>\n    </visual>\n'
    )


def _link_xml(link: _Link) -> str:
    out = f'  <link name="{link.name}">\n'
    if link.mass is not None:
        ixx, iyy, izz = link.inertia
        out += (
            f'    <inertial>\n      <origin xyz="{_xyz(link.com)}" rpy="0 0 0"/>\n'
            f'      <mass value="{_f(link.mass)}"/>\n'
            f'      <inertia ixx="{_f(ixx)}" ixy="0" ixz="0" iyy="{_f(iyy)}" iyz="0" '
            f'izz="{_f(izz)}"/>\n    </inertial>\n'
        )
    out += link.visual
    return out + "  </link>\n"


def _revolute_xml(lim: JointLimits, parent: str, child: str, xyz, axis, comment: str) -> str:
    return (
        f"  <!-- {escape(comment)} -->\n"
        f'  <joint name="{lim.name}" type="revolute">\n'
        f'    <parent link="{parent}"/>\n    <child link="{child}"/>\n'
        f'    <origin xyz="{_xyz(xyz)}" rpy="0 0 0"/>\n    <axis xyz="{_xyz(axis)}"/>\n'
        f'    <limit lower="{_f(lim.q_min)}" upper="{_f(lim.q_max)}" '
        f'velocity="{_f(lim.v_max)}" effort="{_f(lim.tau_max)}"/>\n  </joint>\n'
    )


def _fixed_xml(name: str, parent: str, child: str, xyz) -> str:
    return (
        f'  <joint name="{name}" type="fixed">\n'
        f'    <parent link="{parent}"/>\n    <child link="{child}"/>\n'
        f'    <origin xyz="{_xyz(xyz)}" rpy="0 0 0"/>\n  </joint>\n'
    )


_MATERIALS = (
    '  <material name="grey"><color rgba="0.7 0.7 0.75 1"/></material>\n'
    '  <material name="dark"><color rgba="0.25 0.25 0.3 1"/></material>\n'
    '  <material name="blue"><color rgba="0.2 0.45 0.8 1"/></material>\n'
    '  <material name="orange"><color rgba="0.9 0.5 0.15 1"/></material>\n'
)


def _rod_inertia(mass: float, i_transverse: float, radius: float) -> tuple[float, float, float]:
    """(ixx, iyy, izz) of a link along z: ``i_transverse`` about x and y, a solid cylinder
    of ``radius`` about its own axis."""
    return (i_transverse, i_transverse, 0.5 * mass * radius * radius)


def _lle_urdf() -> str:
    from exo_sim.plants.lle import LLELeg

    parts = []
    head = (
        "<!-- Lower-limb exoskeleton (LLE) of 001_ (Amiri & Ramli 2022), generated by "
        "exo_sim.urdf from the plant parameters (Table 2) and the plant's joint limits.\n"
        "     Do not edit: regenerate with exo_sim.urdf "
        "(python -m exo_sim.urdf, see its help).\n"
        "     Sign conventions (as exo_sim and 001_ eqs. 41-44): q = 0 is the leg hanging "
        "straight down.\n"
        "     Hip: flexion positive (thigh forward, +x). Knee: angle of the shank relative "
        "to the thigh, KNEE FLEXION IS NEGATIVE\n"
        "     (shank backward). Both axes are 0 -1 0. Joint limits = the plant's range of "
        "motion (rad), speed limit (rad/s)\n"
        "     and torque limit (N m). The hip spacing "
        f"({HIP_SPACING:g} m) is a drawing choice; the paper gives none. -->\n"
    )
    parts.append(head)
    parts.append('<robot name="lle">\n' + _MATERIALS)
    parts.append(
        _link_xml(
            _Link("pelvis", None, visual=_box((0.12, HIP_SPACING + 0.08, 0.1), (0.0, 0.0, 0.05)))
        )
    )
    for side, y in (("left", HIP_SPACING / 2), ("right", -HIP_SPACING / 2)):
        leg = LLELeg(side)
        p = leg.param
        l1, l2, d1, d2 = p("l1"), p("l2"), p("d1"), p("d2")
        r1, r2 = 0.035, 0.03
        colour = "blue" if side == "left" else "orange"
        hip, knee = leg.limits
        parts.append(
            _revolute_xml(
                hip,
                "pelvis",
                f"{side}_thigh",
                (0.0, y, 0.0),
                (0.0, -1.0, 0.0),
                f"{hip.name}: flexion positive (thigh forward); limits = exo_sim ROM",
            )
        )
        parts.append(
            _link_xml(
                _Link(
                    f"{side}_thigh",
                    p("m1"),
                    (0.0, 0.0, -d1),
                    _rod_inertia(p("m1"), p("I1"), r1),
                    _cylinder(l1, r1, (0.0, 0.0, -l1 / 2), material=colour),
                )
            )
        )
        parts.append(
            _revolute_xml(
                knee,
                f"{side}_thigh",
                f"{side}_shank",
                (0.0, 0.0, -l1),
                (0.0, -1.0, 0.0),
                f"{knee.name}: knee flexion is NEGATIVE (shank backward); limits = exo_sim ROM",
            )
        )
        parts.append(
            _link_xml(
                _Link(
                    f"{side}_shank",
                    p("m2"),
                    (0.0, 0.0, -d2),
                    _rod_inertia(p("m2"), p("I2"), r2),
                    _cylinder(l2, r2, (0.0, 0.0, -l2 / 2), material=colour)
                    + _box((0.2, 0.08, 0.04), (0.05, 0.0, -l2 - 0.02), material=colour),
                )
            )
        )
        parts.append(
            _fixed_xml(f"{side}_ankle_joint", f"{side}_shank", f"{side}_ankle", (0.0, 0.0, -l2))
        )
        parts.append(_link_xml(_Link(f"{side}_ankle", None)))
    parts.append("</robot>\n")
    return "".join(parts)


def _rax1_urdf() -> str:
    from exo_sim.plants.rax1 import RAX1Nonlinear

    plant = RAX1Nonlinear()
    p = plant.param
    a1, a2, d1, m1, m2 = p("a1"), p("a2"), p("d1"), p("m1"), p("m2")
    j1, j2 = plant.limits
    r1, r2 = 0.04, 0.035
    head = (
        "<!-- RAX-1 shoulder exoskeleton of 000_ (Joyo et al. 2019), generated by "
        "exo_sim.urdf from the plant parameters (Table 2, a1 a2 d1 m1 m2) and the\n"
        "     plant's joint limits. Do not edit: regenerate with exo_sim.urdf "
        "(python -m exo_sim.urdf, see its help).\n"
        "     j1 (internal/external rotation, 160:1) turns about the vertical z axis; "
        "link 1 reaches a1 along x at height d1 (DH of Fig. 3).\n"
        "     j2 (extension/flexion and abduction, 150:1) turns about 0 -1 0: q2 = 0 "
        "has link 2 hanging down, q2 = pi/2 out along x, pi up\n"
        "     (exo_sim's gravity model, docs/models.md). Centres of mass at mid-link, "
        "rod inertias m a^2/12 (docs/models.md).\n"
        "     Joint limits = the plant's range of motion (000_ Table 1, rad), speed "
        "limit (2590 rpm / N, rad/s) and torque limit (N x 444 mN m). -->\n"
    )
    i1, i2 = p("I1"), p("I2")
    link1_vis = _cylinder(d1, r1, (0.0, 0.0, d1 / 2)) + _cylinder(
        a1, r1, (a1 / 2, 0.0, d1), (0.0, np.pi / 2, 0.0), "blue"
    )
    parts = [
        head,
        '<robot name="rax1">\n',
        _MATERIALS,
        _link_xml(_Link("base_link", None, visual=_box((0.15, 0.15, 0.05), (0.0, 0.0, -0.025)))),
        _revolute_xml(
            j1,
            "base_link",
            "link1",
            (0.0, 0.0, 0.0),
            (0.0, 0.0, 1.0),
            "j1: internal/external rotation about the vertical; limits = exo_sim ROM",
        ),
        _link_xml(_Link("link1", m1, (a1 / 2, 0.0, d1), (0.5 * m1 * r1 * r1, i1, i1), link1_vis)),
        _revolute_xml(
            j2,
            "link1",
            "link2",
            (a1, 0.0, d1),
            (0.0, -1.0, 0.0),
            "j2: q2 = 0 hangs down, positive raises link 2 toward +x; limits = exo_sim ROM",
        ),
        _link_xml(
            _Link(
                "link2",
                m2,
                (0.0, 0.0, -a2 / 2),
                _rod_inertia(m2, i2, r2),
                _cylinder(a2, r2, (0.0, 0.0, -a2 / 2), material="orange"),
            )
        ),
        _fixed_xml("hand_joint", "link2", "hand", (0.0, 0.0, -a2)),
        _link_xml(_Link("hand", None)),
        "</robot>\n",
    ]
    return "".join(parts)


def urdf_text(robot: str) -> str:
    """The URDF of ``robot`` (``lle`` or ``rax1``; ``lle_leg`` and ``rax1_linear`` map to
    them), generated from the plant parameters.

    Raises
    ------
    ConfigError
        If ``robot`` has no URDF.
    """
    robot = URDF_OF_ROBOT[check_choice("robot", robot, tuple(URDF_OF_ROBOT))]
    return '<?xml version="1.0"?>\n' + (_lle_urdf() if robot == "lle" else _rax1_urdf())


def main(argv: list[str] | None = None) -> int:
    """``python -m exo_sim.urdf [ROBOT] [--write DIR]``: print or write the URDF files."""
    ap = argparse.ArgumentParser(
        prog="python -m exo_sim.urdf", description=__doc__.split("\n\n")[0]
    )
    ap.add_argument("robot", nargs="?", choices=URDF_ROBOTS, help="print this robot's URDF")
    ap.add_argument(
        "--write",
        type=Path,
        metavar="DIR",
        help="write every URDF file into DIR (e.g. exo_ros/urdf)",
    )
    args = ap.parse_args(argv)
    if args.write is None and args.robot is None:
        ap.error("give a ROBOT to print or --write DIR")
    if args.write is not None:
        args.write.mkdir(parents=True, exist_ok=True)
        for robot in (args.robot,) if args.robot else URDF_ROBOTS:
            path = args.write / URDF_FILES[robot]
            path.write_text(urdf_text(robot), encoding="utf-8")
            print(path)
        return 0
    sys.stdout.write(urdf_text(args.robot))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Ranges of motion (ROM) of the RAX-1 shoulder exercises.

Values from ``000_…`` Table 1 (docs/models.md#shoulder-exercises). Stored in rad (REP-103);
the degree values are the user-facing ones:

================  =====================  ==============  ===========
exercise          movement               ROM (deg)       RAX-1 joint
================  =====================  ==============  ===========
``rotation``      internal/external      −50° … 90°      ``j1``
``abduction``     abduction/adduction    0° … 180°       ``j2``
``flexion``       extension/flexion      0° … 180°       ``j2``
================  =====================  ==============  ===========

Table 1 prints the rotation ROM as "50°/90°"; docs/models.md reads it as −50° (internal)
to +90° (external). ``j1`` is the internal/external rotation joint (160:1); ``j2`` is the
extension/flexion joint (150:1) and, by default, also runs abduction/adduction
(docs/models.md#rax1).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from exo_sim.errors import ConfigError, check_choice

__all__ = [
    "EXERCISES",
    "RAX1_JOINT_ROM",
    "SHOULDER_ROM",
    "START_TOLERANCE",
    "RangeOfMotion",
    "exercise_rom",
    "joint_rom",
]


#: Distance outside the ROM (rad) at which a start position is still accepted and clipped.
START_TOLERANCE = 1e-6


@dataclass(frozen=True)
class RangeOfMotion:
    """Range of motion of one shoulder exercise.

    Attributes
    ----------
    exercise : str
        Exercise name (``'rotation'``, ``'abduction'`` or ``'flexion'``).
    q_min, q_max : float
        Joint angle limits, rad.
    joint : str
        RAX-1 joint the exercise runs on by default (``'j1'`` or ``'j2'``).
    """

    exercise: str
    q_min: float
    q_max: float
    joint: str

    @property
    def q_min_deg(self) -> float:
        """Lower limit, deg."""
        return float(np.rad2deg(self.q_min))

    @property
    def q_max_deg(self) -> float:
        """Upper limit, deg."""
        return float(np.rad2deg(self.q_max))

    def contains(self, q, tol: float = 1e-12) -> bool:
        """True if every element of ``q`` (rad) is inside ``[q_min, q_max]`` (± ``tol``)."""
        q = np.asarray(q, dtype=float)
        return bool(np.all((q >= self.q_min - tol) & (q <= self.q_max + tol)))

    def check(self, field: str, q, tol: float = START_TOLERANCE) -> float:
        """Return ``q`` (rad) clipped onto the ROM if within ``tol`` of it, else raise.

        ``tol`` (rad) absorbs measurement noise on a joint resting at a ROM limit; the
        returned value is always inside ``[q_min, q_max]``.

        Raises
        ------
        ConfigError
            Naming ``field``, the value in rad and deg, and the ROM in deg.
        """
        try:
            qf = float(q)
        except (TypeError, ValueError) as exc:
            raise ConfigError(field, f"= {q!r} is not a number") from exc
        if not (np.isfinite(qf) and self.contains(qf, tol)):
            raise ConfigError(
                field,
                f"= {qf:g} rad ({np.rad2deg(qf):g} deg) is outside the {self.exercise} "
                f"range of motion [{self.q_min_deg:g}, {self.q_max_deg:g}] deg",
            )
        return min(max(qf, self.q_min), self.q_max)


EXERCISES: tuple[str, ...] = ("rotation", "abduction", "flexion")

_ROM_DEG: dict[str, tuple[float, float, str]] = {
    "rotation": (-50.0, 90.0, "j1"),
    "abduction": (0.0, 180.0, "j2"),
    "flexion": (0.0, 180.0, "j2"),
}

#: ROM of each exercise, rad.
SHOULDER_ROM: dict[str, RangeOfMotion] = {
    name: RangeOfMotion(name, float(np.deg2rad(lo)), float(np.deg2rad(hi)), joint)
    for name, (lo, hi, joint) in _ROM_DEG.items()
}

#: Joint-level ROM of the RAX-1 (rad): the union of the exercises run on the joint.
#: ``j1``: −50° … 90°, ``j2``: 0° … 180°.
RAX1_JOINT_ROM: dict[str, tuple[float, float]] = {
    "j1": (float(np.deg2rad(-50.0)), float(np.deg2rad(90.0))),
    "j2": (0.0, float(np.pi)),
}


def exercise_rom(exercise: str) -> RangeOfMotion:
    """Range of motion of a shoulder exercise.

    Parameters
    ----------
    exercise : {'rotation', 'abduction', 'flexion'}

    Returns
    -------
    RangeOfMotion
        Limits in rad and the default RAX-1 joint.

    Raises
    ------
    ConfigError
        If ``exercise`` is not one of the three exercises.
    """
    return SHOULDER_ROM[check_choice("exercise", exercise, EXERCISES)]


def joint_rom(joint: str) -> tuple[float, float]:
    """Joint-level range of motion ``(q_min, q_max)`` of a RAX-1 joint, rad."""
    return RAX1_JOINT_ROM[check_choice("joint", joint, tuple(RAX1_JOINT_ROM))]

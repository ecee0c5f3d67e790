"""Gait references of the lower-limb exoskeleton, ``001_…`` eqs. 41–44.

With ``f`` an angular frequency in rad/s (default π, a 2 s stride)::

    left_hip   = max(−0.17 sin(f t + π), 0.35 sin(f t))      (41)
    left_knee  = min(0, 0.7 sin(f t + π))                    (42)
    right_hip  = max(−0.17 sin(f t), 0.35 sin(f t + π))      (43)
    right_knee = min(0, 0.7 sin(f t))                        (44)

Velocities are the analytic derivatives of the selected branch of each max/min. At a tie
(where the branches cross, ``sin(f t) = 0``) the curves have a kink; the velocity there is
the derivative of the branch chosen by ``np.maximum``/``np.minimum``'s tie rule below
(first branch of ``max`` when equal, the sine branch of ``min`` when it is ``< 0``), i.e.
a one-sided derivative.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from exo_sim.errors import check_range
from exo_sim.references.base import as_time

__all__ = ["GAIT_JOINTS", "GaitReference", "gait_reference"]

GAIT_JOINTS: tuple[str, ...] = ("left_hip", "left_knee", "right_hip", "right_knee")

HIP_FLEXION = 0.35  # rad, amplitude of the swing branch of eqs. 41/43
HIP_EXTENSION = 0.17  # rad, amplitude of the stance branch of eqs. 41/43
KNEE_FLEXION = 0.7  # rad, amplitude of eqs. 42/44

F_MAX = 100.0  # rad/s, upper bound accepted for f


def _max_branch(a, da, b, db):
    """``max(a, b)`` and the derivative of the selected branch (``a`` on ties)."""
    take_a = a >= b
    return np.where(take_a, a, b), np.where(take_a, da, db)


def _min_zero(a, da):
    """``min(0, a)`` and its derivative (``da`` where ``a < 0``, else 0)."""
    neg = a < 0.0
    return np.where(neg, a, 0.0), np.where(neg, da, 0.0)


def gait_reference(t, f: float = np.pi) -> tuple[np.ndarray, np.ndarray]:
    """Gait curves of ``001_…`` eqs. 41–44.

    Parameters
    ----------
    t : float or array_like, shape (n,)
        Time since the start of the gait, s.
    f : float
        Angular frequency, rad/s, in ``(0, 100]``. Default π (stride period 2 s).

    Returns
    -------
    pos : ndarray, shape t.shape + (4,)
        Joint positions, rad, in the order ``left_hip, left_knee, right_hip, right_knee``.
    vel : ndarray, shape t.shape + (4,)
        Analytic joint velocities, rad/s.

    Raises
    ------
    ConfigError
        If ``f`` is not in ``(0, 100]`` rad/s or ``t`` is not finite.
    """
    t = as_time(t)
    f = check_range("f", f, 1e-9, F_MAX)
    ph = f * t
    s, c = np.sin(ph), np.cos(ph)
    s_pi, c_pi = np.sin(ph + np.pi), np.cos(ph + np.pi)

    lh, dlh = _max_branch(
        -HIP_EXTENSION * s_pi, -HIP_EXTENSION * f * c_pi, HIP_FLEXION * s, HIP_FLEXION * f * c
    )
    lk, dlk = _min_zero(KNEE_FLEXION * s_pi, KNEE_FLEXION * f * c_pi)
    rh, drh = _max_branch(
        -HIP_EXTENSION * s, -HIP_EXTENSION * f * c, HIP_FLEXION * s_pi, HIP_FLEXION * f * c_pi
    )
    rk, drk = _min_zero(KNEE_FLEXION * s, KNEE_FLEXION * f * c)

    pos = np.stack([lh, lk, rh, rk], axis=-1)
    vel = np.stack([dlh, dlk, drh, drk], axis=-1)
    return pos, vel


@dataclass(frozen=True)
class GaitReference:
    """Eqs. 41–44 with the :class:`~exo_sim.references.base.Reference` API.

    Attributes
    ----------
    f : float
        Angular frequency, rad/s (default π).
    """

    f: float = np.pi
    joint_names: tuple[str, ...] = GAIT_JOINTS

    def __post_init__(self) -> None:
        object.__setattr__(self, "f", check_range("f", self.f, 1e-9, F_MAX))
        object.__setattr__(self, "joint_names", GAIT_JOINTS)

    def sample(self, t) -> tuple[np.ndarray, np.ndarray]:
        """Positions (rad) and velocities (rad/s) at ``t`` (s); see :func:`gait_reference`."""
        return gait_reference(t, self.f)

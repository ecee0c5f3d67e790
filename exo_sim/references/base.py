"""The reference interface shared by the trajectory node and the offline simulation.

A reference maps time to joint positions and velocities. The trajectory node calls
``sample(t)`` with a scalar ``t`` once per control step; the offline simulation calls the
same ``sample`` with the whole time vector. Both paths run the same arithmetic.

Shapes: scalar ``t`` gives ``pos, vel`` of shape ``(n_joints,)``; ``t`` of shape ``(n,)``
gives ``(n, n_joints)``. Positions in rad, velocities in rad/s, ``t`` in s.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from exo_sim.errors import check_finite

__all__ = ["Reference", "as_time", "reference_array"]


@runtime_checkable
class Reference(Protocol):
    """Anything with ``joint_names`` and ``sample(t) -> (pos, vel)``."""

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Joint names, in the order of ``sample``'s columns (read-only: frozen dataclasses)."""
        ...

    def sample(self, t) -> tuple[np.ndarray, np.ndarray]:
        """Positions (rad) and velocities (rad/s) at time ``t`` (s)."""
        ...


def as_time(t) -> np.ndarray:
    """``t`` as a float64 array (0-d for a scalar), checked finite.

    Raises
    ------
    ConfigError
        If ``t`` holds NaN or inf.
    """
    return np.asarray(check_finite("t", t), dtype=float)


def reference_array(reference: Reference, dt: float, n_steps: int) -> tuple[np.ndarray, ...]:
    """Sample ``reference`` on the control grid ``t_k = k·dt``, ``k = 0 … n_steps−1``.

    Returns
    -------
    t : ndarray, shape (n_steps,)
        Time, s.
    pos, vel : ndarray, shape (n_steps, n_joints)
        Reference positions (rad) and velocities (rad/s), ready for
        :func:`exo_sim.closed_loop.simulate`.
    """
    t = np.arange(int(n_steps), dtype=float) * float(dt)
    pos, vel = reference.sample(t)
    return t, np.asarray(pos, dtype=float), np.asarray(vel, dtype=float)

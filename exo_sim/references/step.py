"""Step references."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from exo_sim.errors import ConfigError, check_finite
from exo_sim.references.base import as_time

__all__ = ["StepReference", "step_reference"]


def step_reference(t, y0, y1, t_step: float = 0.0) -> np.ndarray:
    """Step from ``y0`` to ``y1`` at ``t_step``.

    Parameters
    ----------
    t : float or array_like, shape (n,)
        Time, s.
    y0, y1 : float or array_like, shape (n_joints,)
        Value before and from ``t_step`` on (rad for joint references).
    t_step : float
        Step time, s. ``r(t_step) = y1`` (right-continuous), so with the default
        ``t_step = 0`` the first control sample already sees ``y1``, as in
        :func:`control.step_response`.

    Returns
    -------
    ndarray
        Shape ``t.shape + y0.shape`` (broadcast of ``y0`` and ``y1``).
    """
    t = as_time(t)
    y0 = np.asarray(check_finite("y0", y0), dtype=float)
    y1 = np.asarray(check_finite("y1", y1), dtype=float)
    t_step = check_finite("t_step", t_step)
    y0, y1 = np.broadcast_arrays(y0, y1)
    after = (t >= t_step).reshape(t.shape + (1,) * y0.ndim)
    return np.where(after, y1, y0)


@dataclass(frozen=True)
class StepReference:
    """Multi-joint step reference with the :class:`~exo_sim.references.base.Reference` API.

    Attributes
    ----------
    joint_names : tuple of str
    y0, y1 : tuple of float
        Joint positions before and after the step, rad.
    t_step : float
        Step time, s.

    Notes
    -----
    ``sample`` returns zero velocity everywhere (the derivative of a step is an impulse,
    which is not a usable velocity feed-forward).
    """

    joint_names: tuple[str, ...]
    y0: tuple[float, ...]
    y1: tuple[float, ...]
    t_step: float = 0.0

    def __post_init__(self) -> None:
        n = len(self.joint_names)
        for field in ("y0", "y1"):
            value = np.atleast_1d(check_finite(field, getattr(self, field)))
            if value.shape != (n,):
                raise ConfigError(field, f"has {value.size} values, expected {n} (one per joint)")
            object.__setattr__(self, field, tuple(float(v) for v in value))
        check_finite("t_step", self.t_step)

    def sample(self, t) -> tuple[np.ndarray, np.ndarray]:
        """Positions (rad) and zero velocities (rad/s) at ``t`` (s)."""
        pos = step_reference(t, self.y0, self.y1, self.t_step)
        return pos, np.zeros_like(pos)

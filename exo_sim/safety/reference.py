"""Reference limiting: clamp to the soft range of motion, rate limit to ``v_max``."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from exo_sim.safety.laws import _clamp, _limit_one, _read_only
from exo_sim.safety.limits import JointSafetyLimits


@dataclass(frozen=True)
class LimitedReference:
    """Output of :meth:`ReferenceLimiter.apply`.

    Attributes
    ----------
    pos, vel : np.ndarray
        Limited positions (rad, inside the soft ROM) and velocities (rad/s, within v_max).
    clamped : np.ndarray
        Per joint: the requested position was outside the soft ROM (or not finite).
    rate_limited : np.ndarray
        Per joint: the requested motion was faster than ``v_max``.
    """

    pos: np.ndarray
    vel: np.ndarray
    clamped: np.ndarray
    rate_limited: np.ndarray


class ReferenceLimiter:
    """Clamps references to the soft range of motion and rate-limits them to ``v_max``.

    The rate limit uses the elapsed time between calls (from the times passed in). The
    output always lies inside ``[q_min + soft_margin, q_max - soft_margin]``: the clamp is
    applied after the rate limiter, so the range of motion wins over the velocity limit.

    Parameters
    ----------
    limits : sequence of JointSafetyLimits
        One per joint, in the order of the arrays passed to :meth:`apply`.

    Notes
    -----
    ``lo``, ``hi`` and ``v_max`` are read-only arrays: the limits are fixed at construction.
    :meth:`apply` (arrays, any number of joints) and :meth:`apply_scalar` (one joint, plain
    floats, the per-step call of a PID node) run the same law on the same state.
    """

    def __init__(self, limits: Sequence[JointSafetyLimits]) -> None:
        self.limits = tuple(limits)
        self._lo = [float(lim.soft_min) for lim in self.limits]
        self._hi = [float(lim.soft_max) for lim in self.limits]
        self._vmax = [float(lim.v_max) for lim in self.limits]
        self.lo = _read_only(self._lo)
        self.hi = _read_only(self._hi)
        self.v_max = _read_only(self._vmax)
        self._prev: list[float] | None = None
        self._t_prev: float | None = None
        self.n_clamped = 0
        self.n_rate_limited = 0

    def reset(self, q: np.ndarray | None = None, t: float | None = None) -> None:
        """Start the next reference from ``q`` (rad, e.g. the current position) at ``t`` (s)."""
        if q is None:
            self._prev, self._t_prev = None, None
            return
        qs = np.asarray(q, dtype=float).reshape(self.lo.shape).tolist()
        self._prev = [
            _clamp(x, lo, hi)[0] for x, lo, hi in zip(qs, self._lo, self._hi, strict=True)
        ]
        self._t_prev = t

    def apply(self, t: float, pos, vel=None) -> LimitedReference:
        """Limit one reference sample for time ``t``.

        Parameters
        ----------
        t : float
            Time the reference is for, s.
        pos : array_like
            Requested positions, rad.
        vel : array_like, optional
            Requested velocities, rad/s (zeros if omitted).
        """
        pos_a = np.asarray(pos, dtype=float).reshape(self.lo.shape)
        ps = pos_a.tolist()
        vs = (
            [0.0] * len(ps)
            if vel is None
            else np.asarray(vel, dtype=float).reshape(pos_a.shape).tolist()
        )
        prev = self._prev or [None] * len(ps)  # type: ignore[list-item]  # None: no previous
        res = [
            _limit_one(t, p, v, q, self._t_prev, lo, hi, vm)
            for p, v, q, lo, hi, vm in zip(
                ps, vs, prev, self._lo, self._hi, self._vmax, strict=True
            )
        ]
        out = [r[0] for r in res]
        clamped = [r[2] for r in res]
        rate = [r[3] for r in res]
        self._prev, self._t_prev = out, float(t)
        self.n_clamped += sum(clamped)
        self.n_rate_limited += sum(rate)
        return LimitedReference(
            pos=np.array(out, dtype=float),
            vel=np.array([r[1] for r in res], dtype=float),
            clamped=np.array(clamped, dtype=bool),
            rate_limited=np.array(rate, dtype=bool),
        )

    def apply_scalar(
        self, t: float, pos: float, vel: float = 0.0
    ) -> tuple[float, float, bool, bool]:
        """:meth:`apply` for a one-joint limiter, in plain floats (no numpy, ~1 us).

        Parameters
        ----------
        t : float
            Time the reference is for, s.
        pos : float
            Requested position, rad.
        vel : float
            Requested velocity, rad/s.

        Returns
        -------
        (float, float, bool, bool)
            Limited position (rad), velocity (rad/s), clamped, rate-limited.
        """
        if len(self._lo) != 1:
            raise ValueError(
                f"apply_scalar needs a one-joint limiter, this one has {len(self._lo)}"
            )
        prev = self._prev
        out, v, clamped, rate = _limit_one(
            t,
            float(pos),
            float(vel),
            None if prev is None else prev[0],
            self._t_prev,
            self._lo[0],
            self._hi[0],
            self._vmax[0],
        )
        self._prev, self._t_prev = [out], float(t)
        self.n_clamped += clamped
        self.n_rate_limited += rate
        return out, v, clamped, rate

"""Monitors of the measured state: hard range of motion, velocity, tracking error."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from exo_sim.errors import check_range
from exo_sim.safety.faults import Fault, FaultReason
from exo_sim.safety.laws import _read_only, _track_one
from exo_sim.safety.limits import JointSafetyLimits


class LimitMonitor:
    """Hard range-of-motion and measured-velocity fault detector (stateless).

    Parameters
    ----------
    limits : sequence of JointSafetyLimits
        One per joint.
    """

    def __init__(self, limits: Sequence[JointSafetyLimits]) -> None:
        self.limits = tuple(limits)
        self.names = tuple(lim.name for lim in self.limits)
        self.q_min = np.array([lim.hard_min for lim in self.limits])
        self.q_max = np.array([lim.hard_max for lim in self.limits])
        self.v_fault = np.array([lim.v_fault for lim in self.limits])
        self._lo, self._hi = self.q_min.tolist(), self.q_max.tolist()
        self._vf = self.v_fault.tolist()

    def check(self, t: float, q, dq=None) -> list[Fault]:
        """Return the faults of this sample (the latch deduplicates repeats).

        Non-finite positions or velocities are reported as ``non_finite`` faults.
        """
        # fast path in plain Python (a handful of joints: far cheaper than numpy calls);
        # every comparison with NaN is False, so NaN falls through to the slow path
        for a, x, b in zip(self._lo, q, self._hi, strict=True):
            if not a <= x <= b:
                break
        else:
            if dq is None:
                return []
            for x, b in zip(dq, self._vf, strict=True):
                if not -b <= x <= b:
                    break
            else:
                return []
        q = np.asarray(q, dtype=float)
        dq = None if dq is None else np.asarray(dq, dtype=float)
        faults: list[Fault] = []
        for i, name in enumerate(self.names):
            qi = float(q[i])
            if not math.isfinite(qi):
                faults.append(Fault(name, FaultReason.NON_FINITE, t=t, value=qi, detail="position"))
            elif qi < self.q_min[i] or qi > self.q_max[i]:
                below = qi < self.q_min[i]
                faults.append(
                    Fault(
                        name,
                        FaultReason.HARD_LIMIT,
                        t=t,
                        value=qi,
                        limit=float(self.q_min[i] if below else self.q_max[i]),
                        detail=f"{'below' if below else 'above'} the hard limit",
                    )
                )
        if dq is not None:
            for i, name in enumerate(self.names):
                vi = float(dq[i])
                if not math.isfinite(vi):
                    faults.append(
                        Fault(name, FaultReason.NON_FINITE, t=t, value=vi, detail="velocity")
                    )
                elif abs(vi) > self.v_fault[i]:
                    faults.append(
                        Fault(
                            name,
                            FaultReason.VELOCITY_LIMIT,
                            t=t,
                            value=vi,
                            limit=float(self.v_fault[i]),
                        )
                    )
        return faults


class TrackingErrorMonitor:
    """``|e| > threshold`` for longer than ``window`` (elapsed clock time) is a fault.

    Parameters
    ----------
    names : sequence of str
        Joint names.
    thresholds, windows : array_like
        Per joint, rad and s.
    release : array_like
        Per joint, s (default 0). An exceedance only ends once ``|e|`` has stayed at or
        below the threshold for longer than ``release``; with ``release > 0`` a growing
        oscillation, whose ``|e|`` dips below the threshold at every zero crossing, is
        still seen as one exceedance. 0 gives the strict reading (any dip ends it).

    Notes
    -----
    The monitor remembers, per joint, the time at which the exceedance began; it trips when
    ``t - since > window`` while the exceedance lasts. Samples may arrive at any rate or
    irregularly; only the times matter. A non-finite error counts as above the threshold.
    If time runs backwards (clock reset), every exceedance restarts.

    ``thresholds``, ``windows`` and ``release`` are read-only arrays (fixed at construction);
    ``since``, ``last_above`` and ``peak`` are copies of the per-joint state. :meth:`update`
    (arrays) and :meth:`update_scalar` (one joint, plain floats, the per-step call of a PID
    node) run the same law on the same state.
    """

    def __init__(self, names: Sequence[str], thresholds, windows, release=0.0) -> None:
        self.names = tuple(names)
        n = len(self.names)
        thr = np.broadcast_to(np.asarray(thresholds, dtype=float), (n,)).tolist()
        win = np.broadcast_to(np.asarray(windows, dtype=float), (n,)).tolist()
        rel = np.broadcast_to(np.asarray(release, dtype=float), (n,)).tolist()
        for i, name in enumerate(self.names):
            check_range(f"safety.{name}.tracking_threshold", thr[i], 1e-9, 1e3)
            check_range(f"safety.{name}.tracking_window", win[i], 0.0, 1e4)
            check_range(f"safety.{name}.tracking_release", rel[i], 0.0, 1e4)
        self._thr, self._win, self._rel = thr, win, rel
        self.thresholds = _read_only(thr)
        self.windows = _read_only(win)
        self.release = _read_only(rel)
        self._since = [math.nan] * n
        self._last_above = [math.nan] * n
        self._peak = [0.0] * n
        self._t_last = -math.inf

    @classmethod
    def from_limits(cls, limits: Sequence[JointSafetyLimits]) -> TrackingErrorMonitor:
        """Build from the per-joint tracking settings (threshold, window, release)."""
        return cls(
            [lim.name for lim in limits],
            [lim.tracking_threshold for lim in limits],
            [lim.tracking_window for lim in limits],
            [lim.tracking_release for lim in limits],
        )

    @property
    def since(self) -> np.ndarray:
        """Per joint: start of the current exceedance, s (NaN: none)."""
        return np.array(self._since, dtype=float)

    @property
    def last_above(self) -> np.ndarray:
        """Per joint: last time ``|e|`` was above the threshold, s (NaN: never)."""
        return np.array(self._last_above, dtype=float)

    @property
    def peak(self) -> np.ndarray:
        """Per joint: peak ``|e|`` of the current exceedance, rad (0 outside one)."""
        return np.array(self._peak, dtype=float)

    def reset(self) -> None:
        """Forget every exceedance (after a reset)."""
        n = len(self.names)
        self._since = [math.nan] * n
        self._last_above = [math.nan] * n
        self._peak = [0.0] * n
        self._t_last = -math.inf

    def _fault(self, i: int, t: float) -> Fault:
        return Fault(
            self.names[i],
            FaultReason.TRACKING_ERROR,
            t=t,
            value=self._peak[i],  # peak |e| of the exceedance
            limit=self._thr[i],
            detail=f"for more than {self._win[i]:g} s",
        )

    def update(self, t: float, e) -> list[Fault]:
        """Feed the errors ``e`` (rad) at time ``t`` (s); return the faults of this sample."""
        t = float(t)
        if t < self._t_last:
            self.reset()
        self._t_last = t
        es = np.asarray(e, dtype=float).reshape(self.thresholds.shape).tolist()
        faults = []
        for i, ei in enumerate(es):
            self._since[i], self._last_above[i], self._peak[i], trip = _track_one(
                t,
                ei,
                self._thr[i],
                self._win[i],
                self._rel[i],
                self._since[i],
                self._last_above[i],
                self._peak[i],
            )
            if trip:
                faults.append(self._fault(i, t))
        return faults

    def update_scalar(self, t: float, e: float) -> Fault | None:
        """:meth:`update` for a one-joint monitor, in plain floats (no numpy, ~1 us).

        Parameters
        ----------
        t : float
            Time, s.
        e : float
            Tracking error, rad.

        Returns
        -------
        Fault or None
            The fault of this sample, if the joint trips.
        """
        if len(self._thr) != 1:
            raise ValueError(
                f"update_scalar needs a one-joint monitor, this one has {len(self._thr)}"
            )
        t = float(t)
        if t < self._t_last:
            self.reset()
        self._t_last = t
        self._since[0], self._last_above[0], self._peak[0], trip = _track_one(
            t,
            float(e),
            self._thr[0],
            self._win[0],
            self._rel[0],
            self._since[0],
            self._last_above[0],
            self._peak[0],
        )
        return self._fault(0, t) if trip else None

"""The scalar safety laws of one joint in plain floats, and their array forms.

The array paths (here and in :mod:`exo_sim.safety.reference`, :mod:`exo_sim.safety.monitors`)
loop over these functions, so that each law has one implementation; a PID node's per-step
calls use them directly (no numpy: numpy on 1-element arrays costs ~100 us per step;
tests/test_safety.py proves the results equal the previous numpy implementation bit for bit).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

_INF = math.inf


def _clip(x: float, lo: float, hi: float) -> float:
    """``np.clip(x, lo, hi)`` of one float with array bounds, bit for bit.

    numpy's ``max`` then ``min``, each keeping the bound unless the value is strictly past it
    (so with equal values, e.g. ``-0.0`` against a bound ``0.0``, the bound's sign wins) and
    propagating NaN.
    """
    m = x if (x > lo or x != x) else lo
    return m if (m < hi or m != m) else hi


def _sign(x: float) -> float:
    """``np.sign`` of one float: 1.0, -1.0, 0.0 for either zero, NaN for NaN."""
    if x > 0.0:
        return 1.0
    if x < 0.0:
        return -1.0
    return x if x != x else 0.0


def _clamp(x: float, lo: float, hi: float) -> tuple[float, bool]:
    """Clamp one position to ``[lo, hi]`` (rad); a non-finite one becomes 0 clipped in.

    Returns
    -------
    (float, bool)
        The clamped position (rad) and whether it was changed (or not finite).
    """
    bad = not math.isfinite(x)
    safe = _clip(0.0, lo, hi) if bad else x
    out = _clip(safe, lo, hi)
    return out, bad or out != safe


def _rate_limit(target: float, previous: float, dt: float, v_max: float) -> tuple[float, bool]:
    """Move from ``previous`` towards ``target`` (rad) by at most ``v_max * dt``.

    ``dt`` (s) <= 0 allows no motion. Returns the limited position (rad; the target itself,
    bit-exact, when it is within reach) and whether it was limited.
    """
    step = v_max * max(float(dt), 0.0)
    delta = target - previous
    if abs(delta) > step:
        return previous + _clip(delta, -step, step), True
    return target, False


def _limit_one(
    t: float,
    pos: float,
    vel: float,
    prev: float | None,
    t_prev: float | None,
    lo: float,
    hi: float,
    v_max: float,
) -> tuple[float, float, bool, bool]:
    """The reference-limiter law of one joint for one sample (see :class:`ReferenceLimiter`).

    Parameters
    ----------
    t : float
        Time of the sample, s.
    pos, vel : float
        Requested position (rad) and velocity (rad/s), possibly not finite.
    prev : float or None
        Previous limited position, rad (None: no previous sample, no rate limit).
    t_prev : float or None
        Its time, s (None: no rate limit on this sample).
    lo, hi : float
        Soft range of motion, rad.
    v_max : float
        Velocity limit, rad/s.

    Returns
    -------
    (float, float, bool, bool)
        Limited position (rad), velocity (rad/s), clamped, rate-limited.
    """
    if prev is not None and t_prev is not None and -_INF < pos < _INF and -_INF < vel < _INF:
        # the common case (finite request, a previous sample) with the calls below inlined:
        # the same operations in the same order, so the same bits
        dt = t - t_prev
        step = v_max * (0.0 if 0.0 > dt else dt)  # max(dt, 0.0), NaN included
        delta = pos - prev
        if delta > step or -delta > step:  # abs(delta) > step
            m = delta if delta > -step else -step
            target = prev + (m if m < step else step)
            rate = True
        else:
            target, rate = pos, False
        m = target if target > lo else lo
        out = m if m < hi else hi
        clamped = out != target
        m = vel if vel > -v_max else -v_max
        vel = m if m < v_max else v_max
        if (out >= hi and vel > 0) or (out <= lo and vel < 0):
            vel = 0.0
        if rate and not clamped:
            vel = _sign(out - prev) * v_max
        return out, vel, clamped, rate
    if not math.isfinite(vel):
        vel = 0.0
    rate = False
    target = pos
    if prev is not None:
        safe_target = pos if math.isfinite(pos) else prev
        if t_prev is None:  # reset without a time: no rate limit on this sample
            target = safe_target
        else:  # dt <= 0 (repeated stamp, clock reset) allows no motion
            target, rate = _rate_limit(safe_target, prev, float(t) - t_prev, v_max)
    out, clamped = _clamp(target, lo, hi)
    vel = _clip(vel, -v_max, v_max)
    # at a bound, no velocity pointing outwards; rate-limited joints move at +-v_max
    if (out >= hi and vel > 0) or (out <= lo and vel < 0):
        vel = 0.0
    if rate and not clamped:
        vel = _sign(out - prev) * v_max  # type: ignore[operator]  # rate: prev is set
    return out, vel, clamped or not math.isfinite(pos), rate


def _track_one(
    t: float,
    e: float,
    threshold: float,
    window: float,
    release: float,
    since: float,
    last_above: float,
    peak: float,
) -> tuple[float, float, float, bool]:
    """The tracking-error law of one joint for one sample (see :class:`TrackingErrorMonitor`).

    Parameters
    ----------
    t : float
        Time, s.
    e : float
        Tracking error, rad (non-finite counts as above the threshold).
    threshold, window, release : float
        rad, s, s.
    since, last_above, peak : float
        State: start of the exceedance (s, NaN: none), last time above the threshold (s,
        NaN: never), peak ``|e|`` of the exceedance (rad, 0 outside one).

    Returns
    -------
    (float, float, float, bool)
        The new ``since``, ``last_above``, ``peak``, and whether the joint trips now.
    """
    mag = abs(e) if math.isfinite(e) else math.inf
    above = mag > threshold
    if above:
        last_above = t
    if above or (t - last_above <= release and release > 0):  # NaN compares False
        if since != since:
            since = t
        if mag > peak:
            peak = mag
        return since, last_above, peak, t - since > window
    return math.nan, last_above, 0.0, False


def _ramp_blend(q0, s, r):
    """The ramp-in law ``q0 + s (r - q0)`` (rad); floats or float arrays alike (numpy's
    elementwise float64 arithmetic gives the same bits as Python floats)."""
    return q0 + s * (r - q0)


def _read_only(values: Sequence[float]) -> np.ndarray:
    """A read-only float array of ``values`` (a view of settings kept as floats)."""
    a = np.array(values, dtype=float)
    a.flags.writeable = False
    return a


def clamp_to_rom(pos: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Clamp ``pos`` to ``[lo, hi]`` (rad, broadcast).

    Returns
    -------
    (np.ndarray, np.ndarray)
        Clamped positions and a boolean mask of the entries that were changed. NaN entries
        are replaced by the nearest bound of 0 clipped into the range (and flagged).
    """
    p, lo_, hi_ = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (pos, lo, hi)))
    res = [
        _clamp(x, a, b)
        for x, a, b in zip(
            p.ravel().tolist(), lo_.ravel().tolist(), hi_.ravel().tolist(), strict=True
        )
    ]
    out = np.array([r[0] for r in res], dtype=float).reshape(p.shape)
    return out, np.array([r[1] for r in res], dtype=bool).reshape(p.shape)


def rate_limit(
    target: np.ndarray, previous: np.ndarray, dt: float, v_max: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Move from ``previous`` towards ``target`` (rad) by at most ``v_max * dt`` per joint.

    Returns
    -------
    (np.ndarray, np.ndarray)
        The limited positions (rad) and a boolean mask of the joints that were limited.
    """
    arrs = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (target, previous, v_max)))
    shape = arrs[0].shape
    res = [
        _rate_limit(x, p, dt, v)
        for x, p, v in zip(*(a.ravel().tolist() for a in arrs), strict=True)
    ]
    out = np.array([r[0] for r in res], dtype=float).reshape(shape)
    return out, np.array([r[1] for r in res], dtype=bool).reshape(shape)


def smoothstep(a: float) -> float:
    """C1 ramp ``3a^2 - 2a^3`` on ``[0, 1]`` (0 below, 1 above); zero slope at both ends."""
    a = min(max(a, 0.0), 1.0)
    return a * a * (3.0 - 2.0 * a)

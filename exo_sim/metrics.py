"""Performance metrics of both papers (docs/models.md#metrics), plain functions over arrays.

Conventions
-----------
* Time runs along ``axis`` (default the last axis); every other axis is a batch axis
  (candidates, joints, ...), so ``iae(t, e, axis=1)`` on a closed-loop error of shape
  ``(n_cand, n_steps, n_joints)`` returns ``(n_cand, n_joints)``.
* ``t`` is a 1-D time vector in s, the same for every batch element, measured from the
  instant of the step (the time-weighted integrals use ``t`` as given).
* ``e = r − y``; position errors in rad give ISE in rad²·s, IAE in rad·s, RMSE in rad.
* Step metrics use the normalised response ``z = (y − y0) / (setpoint − y0)``, so they are
  valid for steps in either direction and from any initial value. With ``y0 = 0`` and
  ``setpoint`` equal to the final value they are the definitions of
  :func:`control.step_info`, sample for sample (the default, ``interpolate=False``);
  ``interpolate=True`` interpolates crossings linearly between samples.
* Step metrics (overshoot, rise time, settling time) are defined for a step reference
  only: :func:`step_metrics_reason` says whether a reference is one.
* A response that never reaches the rise level or never settles within the record has a
  rise or settling time of ``inf`` (it is longer than the record); NaN means undefined.
* Integrals use the trapezoidal rule on ``t``.

These are the project's only definitions: the tuner's cost kernel
(:func:`exo_sim.closed_loop.simulate_costs`) accumulates the same sums and crossings on the
fly, and ``exo-bag metrics`` calls these functions (``tests/test_metrics_one_definition.py``
checks both on one run to 1e-12).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from exo_sim.errors import ConfigError, check_finite, check_range

__all__ = [
    "StepInfo",
    "disturbance_overshoot",
    "step_instant",
    "step_metrics_reason",
    "error_settling_time",
    "iae",
    "ise",
    "itae",
    "itse",
    "max_error",
    "mean_abs_error",
    "normalise",
    "normalised_average",
    "overshoot",
    "rise_time",
    "rmse",
    "sensitivity_peak",
    "settling_time",
    "step_info",
    "tracking_overshoot",
]

NORMALISATION_DELTA = 0.99  # 000_… eq. 23


# --------------------------------------------------------------------------- helpers


def _time_last(x, axis: int, field: str = "y") -> np.ndarray:
    x = np.asarray(check_finite(field, x), dtype=float)
    if x.ndim == 0:
        raise ConfigError(field, "must be an array with a time axis")
    return np.moveaxis(x, axis, -1)


def _time(t, n: int) -> np.ndarray:
    t = np.asarray(check_finite("t", t), dtype=float)
    if t.ndim != 1 or t.size != n:
        raise ConfigError("t", f"has shape {t.shape}, expected ({n},) to match the time axis")
    if n > 1 and np.any(np.diff(t) <= 0.0):
        raise ConfigError("t", "must be strictly increasing")
    return t


def _normalised(y, setpoint, y0, axis: int) -> np.ndarray:
    """``z = (y − y0)/(setpoint − y0)`` with time last; ``y0`` defaults to ``y[..., 0]``."""
    y = _time_last(y, axis)
    sp = np.asarray(check_finite("setpoint", setpoint), dtype=float)
    y0 = y[..., 0] if y0 is None else np.asarray(check_finite("y0", y0), dtype=float)
    size = sp - y0
    if np.any(size == 0.0):
        raise ConfigError("setpoint", "equals y0: the step size must be non-zero")
    return (y - y0[..., None]) / size[..., None] if np.ndim(size) else (y - y0) / size


def step_instant(r) -> int | None:
    """Sample index at which a 1-D reference steps, or None if it is not a step.

    A step holds one value, then (optionally) another one to the end: a constant reference
    is a step at sample 0 from wherever the response starts (the tuner's step problems),
    one change of value at sample ``k`` is a step at ``k``.

    Parameters
    ----------
    r : array_like, shape (n,)
        Reference samples.

    Returns
    -------
    int or None
    """
    r = np.asarray(check_finite("r", r), dtype=float)
    if r.ndim != 1 or r.size == 0:
        raise ConfigError("r", f"has shape {r.shape}, expected (n,) with n >= 1")
    changes = np.flatnonzero(r[1:] != r[:-1])
    if changes.size == 0:
        return 0
    if changes.size == 1:
        return int(changes[0]) + 1
    return None


def step_metrics_reason(r) -> str | None:
    """None if overshoot, rise and settling time apply to reference ``r``; else why not.

    Parameters
    ----------
    r : array_like, shape (n,)
        One joint's reference samples.
    """
    if step_instant(r) is None:
        n = len(np.unique(np.asarray(r, dtype=float)))
        return (
            f"not a step reference ({n} distinct values): overshoot, rise time and "
            "settling time are defined for a step only"
        )
    return None


def _first_crossing(t: np.ndarray, z: np.ndarray, level: float, interpolate: bool) -> np.ndarray:
    """First time ``z >= level`` along the last axis (inf if never)."""
    hit = z >= level
    k = np.argmax(hit, axis=-1)
    ever = np.any(hit, axis=-1)
    tk = t[k]
    if interpolate:
        km1 = np.maximum(k - 1, 0)
        zk = np.take_along_axis(z, k[..., None], -1)[..., 0]
        zm = np.take_along_axis(z, km1[..., None], -1)[..., 0]
        dz = zk - zm
        frac = np.where(dz > 0, (level - zm) / np.where(dz > 0, dz, 1.0), 1.0)
        tk = np.where(k > 0, t[km1] + frac * (t[k] - t[km1]), tk)
    return np.where(ever, tk, np.inf)


# --------------------------------------------------------------------------- step metrics


def overshoot(y, setpoint, y0=None, axis: int = -1) -> np.ndarray:
    """Peak over the setpoint, % of the step size (0 if the response never passes it).

    Parameters
    ----------
    y : array_like, shape (..., n)
        Response.
    setpoint : float or array_like
        Step target (broadcast over the batch axes).
    y0 : float or array_like, optional
        Value before the step; default ``y`` at the first sample.
    axis : int
        Time axis of ``y``.

    Returns
    -------
    ndarray or float
        ``100 · max(0, max z − 1)`` with ``z = (y − y0)/(setpoint − y0)``.
    """
    z = _normalised(y, setpoint, y0, axis)
    return 100.0 * np.maximum(np.max(z, axis=-1) - 1.0, 0.0)


def rise_time(
    t, y, setpoint, y0=None, limits=(0.1, 0.9), axis: int = -1, interpolate: bool = False
) -> np.ndarray:
    """Time from the first crossing of 10 % to the first crossing of 90 % of the step, s.

    ``inf`` where the response never reaches the upper limit within the record. Parameters
    as :func:`overshoot`; ``t`` is the 1-D time vector (s), ``limits`` the fractions of the
    step size.
    """
    lo, hi = check_range("limits", np.asarray(limits, dtype=float), 0.0, 1.0)
    z = _normalised(y, setpoint, y0, axis)
    t = _time(t, z.shape[-1])
    t_hi = _first_crossing(t, z, hi, interpolate)
    t_lo = _first_crossing(t, z, lo, interpolate)
    return np.where(np.isinf(t_hi), np.inf, t_hi - np.where(np.isinf(t_lo), 0.0, t_lo))


def settling_time(
    t, y, setpoint, y0=None, threshold: float = 0.02, axis: int = -1, interpolate: bool = False
) -> np.ndarray:
    """Time of the last exit from the band ``|y − setpoint| < threshold·|step|``, s.

    ``t[0]`` if the response never leaves the band, ``inf`` if it is outside at the last
    sample (not settled within the record). With ``interpolate=False`` (default) the result
    is the first sample after the last one outside the band (:func:`control.step_info`).
    """
    threshold = check_range("threshold", threshold, 0.0, 1.0)
    z = _normalised(y, setpoint, y0, axis)
    t = _time(t, z.shape[-1])
    dev = np.abs(z - 1.0)
    out = dev >= threshold
    n = z.shape[-1]
    last = n - 1 - np.argmax(out[..., ::-1], axis=-1)
    anyout = np.any(out, axis=-1)
    nxt = np.minimum(last + 1, n - 1)
    ts = t[nxt]
    if interpolate:
        dl = np.take_along_axis(dev, last[..., None], -1)[..., 0]
        dn = np.take_along_axis(dev, nxt[..., None], -1)[..., 0]
        dd = dl - dn
        frac = np.where(dd > 0, (dl - threshold) / np.where(dd > 0, dd, 1.0), 1.0)
        ts = t[last] + np.clip(frac, 0.0, 1.0) * (t[nxt] - t[last])
    ts = np.where(last >= n - 1, np.inf, ts)
    return np.where(anyout, ts, t[0])


def disturbance_overshoot(t, y, setpoint, t_disturbance: float, scale, axis: int = -1):
    """Peak deviation from the setpoint after a load step, % of ``scale``.

    Parameters
    ----------
    t : array_like, shape (n,)
        Time, s.
    y : array_like, shape (..., n)
        Response, settled at ``setpoint`` before the load step.
    setpoint : float or array_like
    t_disturbance : float
        Time of the step load at the plant input, s.
    scale : float or array_like
        Reference magnitude the percentage refers to (the setpoint step size).

    Returns
    -------
    ndarray or float
        ``100 · max_{t ≥ t_disturbance} |y − setpoint| / |scale|``.
    """
    y = _time_last(y, axis)
    t = _time(t, y.shape[-1])
    t_d = check_range("t_disturbance", t_disturbance, t[0], t[-1])
    sp = np.asarray(check_finite("setpoint", setpoint), dtype=float)
    scale = np.abs(np.asarray(check_finite("scale", scale), dtype=float))
    if np.any(scale == 0.0):
        raise ConfigError("scale", "must be non-zero")
    sp = sp[..., None] if sp.ndim else sp
    dev = np.abs(y[..., t >= t_d] - sp)
    return 100.0 * np.max(dev, axis=-1) / scale


@dataclass(frozen=True)
class StepInfo:
    """Step-response metrics; every field is a float or an array over the batch axes.

    Attributes
    ----------
    overshoot : % of the step size.
    rise_time : s, 10 % → 90 %.
    settling_time : s, last exit from the 2 % band (inf if not settled).
    peak : peak value of ``y`` in the direction of the step.
    peak_time : s, time of ``peak``.
    steady_state_error : ``setpoint − y`` at the last sample.
    """

    overshoot: np.ndarray
    rise_time: np.ndarray
    settling_time: np.ndarray
    peak: np.ndarray
    peak_time: np.ndarray
    steady_state_error: np.ndarray


def step_info(
    t,
    y,
    setpoint,
    y0=None,
    *,
    settling_threshold: float = 0.02,
    rise_limits=(0.1, 0.9),
    axis: int = -1,
    interpolate: bool = False,
) -> StepInfo:
    """Step metrics in one call (cf. :func:`control.step_info`).

    Parameters as :func:`overshoot`, :func:`rise_time`, :func:`settling_time`.
    """
    z = _normalised(y, setpoint, y0, axis)
    yl = _time_last(y, axis)
    t_arr = _time(t, z.shape[-1])
    k_peak = np.argmax(z, axis=-1)
    sp = np.asarray(setpoint, dtype=float)
    return StepInfo(
        overshoot=overshoot(y, setpoint, y0, axis),
        rise_time=rise_time(t, y, setpoint, y0, rise_limits, axis, interpolate),
        settling_time=settling_time(t, y, setpoint, y0, settling_threshold, axis, interpolate),
        peak=np.take_along_axis(yl, k_peak[..., None], -1)[..., 0],
        peak_time=t_arr[k_peak],
        steady_state_error=sp - yl[..., -1],
    )


# --------------------------------------------------------------------------- tracking metrics


def tracking_overshoot(y, r, axis: int = -1) -> np.ndarray:
    """Peak excursion of ``y`` beyond the range of the reference ``r``, % of that range.

    For trajectory tracking (exercise, gait), where a single setpoint does not exist:
    ``100 · max(0, max y − max r, min r − min y) / (max r − min r)``. NaN where the
    reference is constant.

    Parameters
    ----------
    y : array_like, shape (..., n)
        Response.
    r : array_like, broadcastable to ``y``
        Reference.
    axis : int
        Time axis.
    """
    y = _time_last(y, axis)
    r = np.broadcast_to(_time_last(r, axis, "r"), y.shape)
    r_hi, r_lo = np.max(r, axis=-1), np.min(r, axis=-1)
    span = r_hi - r_lo
    exc = np.maximum(np.max(y, axis=-1) - r_hi, r_lo - np.min(y, axis=-1))
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(span > 0.0, 100.0 * np.maximum(exc, 0.0) / span, np.nan)


def error_settling_time(t, e, band, axis: int = -1) -> np.ndarray:
    """Time of the last exit of ``|e|`` from ``[0, band)``, s (sample after the last exit).

    ``t[0]`` if ``|e|`` never reaches ``band``; ``inf`` if ``|e| ≥ band`` at the last sample.
    ``band`` (same units as ``e``, broadcast over the batch axes) is e.g. 2 % of the
    reference range for tracking.
    """
    e = np.abs(_time_last(e, axis, "e"))
    t = _time(t, e.shape[-1])
    band = np.asarray(check_finite("band", band), dtype=float)
    out = e >= (band[..., None] if band.ndim else band)
    n = e.shape[-1]
    last = n - 1 - np.argmax(out[..., ::-1], axis=-1)
    ts = np.where(last >= n - 1, np.inf, t[np.minimum(last + 1, n - 1)])
    return np.where(np.any(out, axis=-1), ts, t[0])


# --------------------------------------------------------------------------- error integrals


def _trapz(t, f, axis: int) -> np.ndarray:
    f = _time_last(f, axis, "e")
    t = _time(t, f.shape[-1])
    return np.trapezoid(f, t, axis=-1)


def ise(t, e, axis: int = -1) -> np.ndarray:
    """Integral of squared error ``∫ e² dt`` (``000_…`` eq. 18)."""
    return _trapz(t, np.square(_time_last(e, axis, "e")), -1)


def iae(t, e, axis: int = -1) -> np.ndarray:
    """Integral of absolute error ``∫ |e| dt`` (eq. 19)."""
    return _trapz(t, np.abs(_time_last(e, axis, "e")), -1)


def itse(t, e, axis: int = -1) -> np.ndarray:
    """Integral of time-weighted squared error ``∫ t e² dt`` (eq. 20)."""
    e = _time_last(e, axis, "e")
    return _trapz(t, _time(t, e.shape[-1]) * np.square(e), -1)


def itae(t, e, axis: int = -1) -> np.ndarray:
    """Integral of time-weighted absolute error ``∫ t |e| dt`` (eq. 21)."""
    e = _time_last(e, axis, "e")
    return _trapz(t, _time(t, e.shape[-1]) * np.abs(e), -1)


# --------------------------------------------------------------------------- sample statistics


def rmse(e, axis: int = -1) -> np.ndarray:
    """Root-mean-square error ``sqrt(Σ e_i² / n)`` over the samples (``001_…`` eq. 14)."""
    e = _time_last(e, axis, "e")
    return np.sqrt(np.mean(np.square(e), axis=-1))


def max_error(e, axis: int = -1) -> np.ndarray:
    """ME, ``max |e|`` over the samples."""
    return np.max(np.abs(_time_last(e, axis, "e")), axis=-1)


def mean_abs_error(e, axis: int = -1) -> np.ndarray:
    """AE, the mean of ``|e|`` over the samples."""
    return np.mean(np.abs(_time_last(e, axis, "e")), axis=-1)


# --------------------------------------------------------------------------- robustness


def sensitivity_peak(L_jw, axis: int = -1) -> np.ndarray:
    """Maximum sensitivity ``Ms = max_ω |1 / (1 + L(jω))|`` (``000_…`` eq. 22).

    Parameters
    ----------
    L_jw : array_like of complex, shape (..., n_freq)
        Loop transfer ``C(jω)P(jω)`` on a frequency grid along ``axis``. The grid must be
        dense enough around the crossover; ``Ms`` is the inverse of the smallest distance
        from ``L(jω)`` to −1 on that grid. 1.2–2.0 counts as robust.

    Returns
    -------
    ndarray or float
        ``Ms`` (``inf`` where the grid passes through −1).
    """
    L = np.asarray(L_jw, dtype=complex)
    if L.ndim == 0:
        raise ConfigError("L_jw", "must be an array with a frequency axis")
    if not np.all(np.isfinite(L)):
        raise ConfigError("L_jw", "must be finite (evaluate L off its poles)")
    dist = np.min(np.abs(1.0 + np.moveaxis(L, axis, -1)), axis=-1)
    with np.errstate(divide="ignore"):
        return 1.0 / dist


# --------------------------------------------------------------------------- normalisation


def normalise(values, delta: float = NORMALISATION_DELTA, axis: int = 0) -> np.ndarray:
    """``000_…`` eq. 23: ``(fit_i − δ·min) / (max − δ·min)`` over ``axis``.

    ``min`` and ``max`` are taken over all entries along ``axis`` (the "overall" set, e.g.
    every controller compared). ``δ = 0.99`` keeps the best entry slightly above 0
    (unless its value is 0). Where ``max − δ·min = 0`` (all entries 0) the result is 0.
    """
    delta = check_range("delta", delta, 0.0, 1.0)
    v = np.asarray(check_finite("values", values), dtype=float)
    lo = np.min(v, axis=axis, keepdims=True) * delta
    den = np.max(v, axis=axis, keepdims=True) - lo
    safe = np.where(den == 0.0, 1.0, den)
    return np.where(den == 0.0, 0.0, (v - lo) / safe)


def normalised_average(table, delta: float = NORMALISATION_DELTA) -> np.ndarray:
    """Normalised average of a table of metrics (``000_…`` eq. 23 and Table 8).

    Parameters
    ----------
    table : array_like, shape (n_controllers, n_metrics)
        One row per controller (all controllers compared together), one column per
        metric where smaller is better (e.g. best cost, overshoot, rise time,
        settling time, disturbance overshoot, Ms).
    delta : float
        δ of eq. 23, default 0.99.

    Returns
    -------
    ndarray, shape (n_controllers,)
        Mean over the metrics of each column normalised over the controllers by eq. 23.

    Notes
    -----
    This reading (eq. 23 per metric column over all the table's PSO/ABC controllers, six
    columns, then the row mean) was checked against the IAE rows of ``000_…`` Table 8,
    joint 1: it gives 0.233 and 0.165 for the printed 0.2326 (PSO) and 0.1643 (ABC).
    """
    table = np.asarray(check_finite("table", table), dtype=float)
    if table.ndim != 2:
        raise ConfigError("table", f"has shape {table.shape}, expected (n_controllers, n_metrics)")
    return np.mean(normalise(table, delta, axis=0), axis=1)


def percentiles(x, q) -> np.ndarray:
    """Percentiles of a 1-D sample, numpy's default (``linear``) definition.

    Equal to ``np.percentile(x, q)`` (method ``linear``: interpolation between the two
    order statistics around rank ``q / 100 * (n - 1)``), from one ``np.partition`` instead
    of a sort per call: about 8x faster on the 2,000-sample windows of the real-time
    diagnostics (30 µs instead of 260 µs for three percentiles), which run between two
    control cycles.

    Parameters
    ----------
    x : array_like
        The sample (1-D, at least one value; NaN is not supported).
    q : float or sequence of float
        Percentiles in [0, 100].

    Returns
    -------
    numpy.ndarray
        One value per percentile, in the order of ``q``.
    """
    a = np.asarray(x, dtype=float).ravel()
    n = a.size
    if n == 0:
        raise ConfigError("x", "is empty: no percentile")
    qs = [float(v) for v in np.atleast_1d(q)]
    if any(not 0.0 <= v <= 100.0 for v in qs):
        raise ConfigError("q", f"= {qs} must lie in [0, 100]")
    # scalar arithmetic in float64, as numpy's: rank (n - 1) * q / 100, then _lerp from
    # the nearer order statistic (bit-identical to np.percentile)
    ranks = [(n - 1) * (v / 100.0) for v in qs]
    kth = sorted({min(int(r) + k, n - 1) for r in ranks for k in (0, 1)})
    part = np.partition(a, kth)
    out = np.empty(len(qs))
    for i, r in enumerate(ranks):
        lo = int(r)
        a_lo, a_hi = float(part[lo]), float(part[min(lo + 1, n - 1)])
        t = r - lo
        d = a_hi - a_lo
        out[i] = a_hi - d * (1.0 - t) if t >= 0.5 else a_lo + d * t
    return out

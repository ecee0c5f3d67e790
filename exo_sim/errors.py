"""Validation helpers shared by every package.

Every bad config, gain, reference or message field raises :class:`ConfigError` with a message
that names the field, the offending value and the allowed range, for example::

    gains.left_hip.kp = -1.0 is outside the allowed range [0, 10000]
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np


class ConfigError(ValueError):
    """A configuration, gain, reference or message value outside its allowed range."""

    def __init__(self, field: str, message: str) -> None:
        self.field = field
        super().__init__(f"{field} {message}")


def _fmt(value: object) -> str:
    if isinstance(value, np.ndarray):
        return np.array2string(value, precision=6, threshold=8)
    return repr(value) if isinstance(value, str) else f"{value}"


def check_finite(field: str, value):
    """Return ``value`` as float (or float array) if every element is finite.

    Raises
    ------
    ConfigError
        If ``value`` is not numeric or holds NaN or inf.
    """
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ConfigError(field, f"= {_fmt(value)} is not a number") from exc
    if not np.all(np.isfinite(arr)):
        raise ConfigError(field, f"= {_fmt(value)} must be finite (no NaN or inf)")
    return float(arr) if arr.ndim == 0 else arr


def check_range(field: str, value, lo: float, hi: float):
    """Return ``value`` if it is finite and ``lo <= value <= hi`` element-wise.

    Raises
    ------
    ConfigError
        Naming ``field``, the value and ``[lo, hi]``.
    """
    v = check_finite(field, value)
    arr = np.asarray(v)
    if np.any(arr < lo) or np.any(arr > hi):
        raise ConfigError(field, f"= {_fmt(v)} is outside the allowed range [{lo:g}, {hi:g}]")
    return v


def check_choice(field: str, value, choices: Iterable[str]) -> str:
    """Return ``value`` if it is one of ``choices``."""
    choices = tuple(choices)
    if value not in choices:
        raise ConfigError(field, f"= {_fmt(value)} is not one of {', '.join(map(str, choices))}")
    return value


def check_shape(field: str, value, shape: tuple[int, ...]) -> np.ndarray:
    """Return ``value`` as a finite float array of exactly ``shape``."""
    arr = np.asarray(check_finite(field, value), dtype=float)
    if arr.shape != tuple(shape):
        raise ConfigError(field, f"has shape {arr.shape}, expected {tuple(shape)}")
    return arr
